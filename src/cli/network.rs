//! `agdrp network import FILE.net.xml[.gz] --out FILE.json`: a SUMO network written in the
//! project's own JSON format (docs/NETWORK_FORMAT.md, docs/SUMO.md), checked by building it.

use crate::model::network_json::{build_network, NetworkDefaults};
use crate::model::sumo_net::read_sumo_net;
use anyhow::Context;
use clap::{Args, Subcommand};
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct NetworkArgs {
    #[command(subcommand)]
    pub command: NetworkCommand,
}

#[derive(Debug, Subcommand)]
pub enum NetworkCommand {
    /// Convert a SUMO `.net.xml` (or `.net.xml.gz`) to the JSON network format.
    Import(ImportArgs),
}

#[derive(Debug, Args)]
pub struct ImportArgs {
    /// The SUMO network (`netconvert` / `netgenerate` output).
    pub file: PathBuf,
    /// Where to write the JSON network.
    #[arg(long, value_name = "FILE.json")]
    pub out: PathBuf,
    /// BPR capacity C of one lane (a road's capacity is its lanes × this). The scenarios'
    /// default `network.capacity`.
    #[arg(long, default_value_t = 4.0)]
    pub capacity_per_lane: f64,
}

pub fn run(args: NetworkArgs) -> anyhow::Result<()> {
    match args.command {
        NetworkCommand::Import(a) => import(a),
    }
}

fn import(a: ImportArgs) -> anyhow::Result<()> {
    if !(a.capacity_per_lane.is_finite() && a.capacity_per_lane > 0.0) {
        anyhow::bail!(
            "--capacity-per-lane must be positive, got {}",
            a.capacity_per_lane
        );
    }
    let bytes = std::fs::read(&a.file).with_context(|| format!("reading {}", a.file.display()))?;
    let import = read_sumo_net(&bytes, a.capacity_per_lane)
        .with_context(|| format!("SUMO network {}", a.file.display()))?;
    // Every file written loads: the same validation a scenario applies.
    let d = NetworkDefaults {
        free_flow_mps: 13.9,
        capacity: a.capacity_per_lane,
    };
    let net = build_network(&import.network, d)
        .with_context(|| format!("SUMO network {}", a.file.display()))?;
    let json = serde_json::to_string_pretty(&import.network)?;
    std::fs::write(&a.out, json + "\n").with_context(|| format!("writing {}", a.out.display()))?;
    eprintln!(
        "{}: {} intersections, {} roads ({} one-way) from {} SUMO edges -> {}",
        a.file.display(),
        net.num_intersections(),
        net.num_roads(),
        import.one_way_roads,
        import.edges,
        a.out.display()
    );
    for (n, what) in [
        (import.edges_not_for_cars, "edges no car may use, left out"),
        (
            import.loops,
            "loops (an edge back to its own junction), left out",
        ),
        (
            import.edges_merged,
            "edges merged into a parallel one (same junctions, same direction)",
        ),
        (
            import.edges_unreachable,
            "car edges outside the largest part every edge of which reaches every other by SUMO's connections, left out",
        ),
        (
            import.junctions_unreachable,
            "junctions outside that part, left out",
        ),
    ] {
        if n > 0 {
            eprintln!("note: {n} {what}");
        }
    }
    if import.turns_banned > 0 {
        eprintln!(
            "note: {} turns have no SUMO connection for cars and are banned (\"banned_turns\")",
            import.turns_banned
        );
    }
    if let Err(e) = net.compass() {
        eprintln!("note: the per-vehicle learned policies' 4-way action cannot act on this network ({e}); per-link policies and the analytic routers can");
    }
    Ok(())
}
