//! `agdrp serve` flags of the multi-cell mode (docs/CLUSTER.md): `--cell ID --nats URL
//! --cells PLAN` makes this server one cell of a city. Without `--nats` it is a single cell,
//! as before.

use crate::model::cells::CellPlan;
use crate::server::cluster::ClusterConfig;
use clap::Args;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

#[derive(Debug, Args)]
pub struct ClusterArgs {
    /// This server's cell id in `--cells` (a StatefulSet's pod ordinal); needs `--nats`.
    #[arg(long, env = "AGDRP_CELL", requires_all = ["nats", "cells"])]
    pub cell: Option<u32>,
    /// NATS server URL (JetStream on) the city's cells share estimates and liveness through.
    #[arg(long, env = "AGDRP_NATS", requires = "cell")]
    pub nats: Option<String>,
    /// How the city is split: `RxC` (e.g. `2x2`), a built-in (`city-20x20-4`,
    /// `city-20x20-16`) or a cells TOML file.
    #[arg(long, env = "AGDRP_CELLS", requires = "cell")]
    pub cells: Option<String>,
    /// Prefix of the city's JetStream buckets (one NATS can carry several cities).
    #[arg(long, env = "AGDRP_CLUSTER_NAME", default_value = "agdrp")]
    pub cluster_name: String,
    /// A cell is dead to the others once its heartbeat is this many seconds old.
    #[arg(long, env = "AGDRP_CELL_TTL_S", default_value_t = 3.0)]
    pub cell_ttl_s: f64,
    /// How often the cell renews its heartbeat, in ms (below the TTL).
    #[arg(long, env = "AGDRP_CELL_HEARTBEAT_MS", default_value_t = 1000)]
    pub cell_heartbeat_ms: u64,
    /// The gRPC address other cells tell vehicles to reach this one at (default: the bound
    /// gRPC address).
    #[arg(long, env = "AGDRP_ADVERTISE")]
    pub advertise: Option<String>,
    /// How long a handover waits for the target cell to take the vehicle, in ms; past it the
    /// vehicle stays with this cell (docs/CLUSTER.md "Handover"). 0: no handovers.
    #[arg(long, env = "AGDRP_HANDOVER_TIMEOUT_MS", default_value_t = 2000)]
    pub handover_timeout_ms: u64,
}

impl ClusterArgs {
    /// The cluster settings, or `None` for a single cell; `rbs` is the scenario's.
    pub fn plan(
        &self,
        network: &crate::model::Network,
        rbs: usize,
    ) -> anyhow::Result<Option<(u32, CellPlan)>> {
        let (Some(cell), Some(spec)) = (self.cell, &self.cells) else {
            return Ok(None);
        };
        let plan = super::cells::load_cells(spec, network, rbs)?;
        if plan.cell(cell).is_none() {
            anyhow::bail!("--cell {cell}: the plan has cells 0..{}", plan.len());
        }
        if !(self.cell_ttl_s.is_finite() && self.cell_ttl_s > 0.0) {
            anyhow::bail!(
                "--cell-ttl-s {}: must be a positive number of seconds",
                self.cell_ttl_s
            );
        }
        Ok(Some((cell, plan)))
    }

    /// The cluster config once the listeners are bound.
    pub fn config(
        &self,
        cell: u32,
        plan: CellPlan,
        grpc: SocketAddr,
        http: Option<SocketAddr>,
    ) -> Option<ClusterConfig> {
        Some(ClusterConfig {
            url: self.nats.clone()?,
            name: self.cluster_name.clone(),
            cell,
            plan: Arc::new(plan),
            ttl: Duration::from_secs_f64(self.cell_ttl_s),
            heartbeat: Duration::from_millis(self.cell_heartbeat_ms),
            advertise_grpc: self.advertise.clone().unwrap_or_else(|| grpc.to_string()),
            advertise_http: http.map(|a| a.to_string()),
            handover_timeout: Duration::from_millis(self.handover_timeout_ms),
        })
    }
}
