//! `agdrp select`: checkpoint selection after the fact, for a run trained without
//! `--select-seeds` or to select on other seeds or by another metric (`agent::select`).

use crate::agent::run_dir;
use crate::agent::select;
use crate::agent::spec::{SelectConfig, SelectMetric};
use crate::agent::torch::parse_device;
use crate::sim::{parse_seeds, Seeds};
use anyhow::Context;
use clap::Args;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

#[derive(Debug, Args)]
pub struct SelectArgs {
    /// A training run's directory (`agdrp train --out DIR`).
    #[arg(long, value_name = "DIR")]
    pub run: PathBuf,
    /// Held-out seeds every checkpoint is evaluated on (`A..B` or `a,b,c`; none may be a
    /// training seed of the run).
    #[arg(long, value_parser = parse_seeds)]
    pub seeds: Seeds,
    /// What is kept: the highest mean `return` under the run's objective, or the lowest mean
    /// vehicle `travel-time` (either way, a higher arrival rate first).
    #[arg(long, value_enum, default_value = "return")]
    pub metric: SelectMetric,
    /// Compute device of the policies.
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Print `selection.json` instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Evaluates every `DIR/policies/ep-*.safetensors` not yet in `DIR/selection.json` and writes
/// the selection and `DIR/best.safetensors`. Ctrl-C keeps the evaluations already done.
pub fn run(args: SelectArgs) -> anyhow::Result<()> {
    let dir = &args.run;
    let cfg = run_dir::read_config(dir).with_context(|| format!("run {}", dir.display()))?;
    let sel = SelectConfig {
        seeds: args.seeds.0.clone(),
        metric: args.metric,
    };
    sel.validate(&cfg)
        .map_err(|e| anyhow::anyhow!("--seeds {}: {e}", args.seeds))?;
    let device = parse_device(&args.device)?;
    let episodes = run_dir::checkpoint_episodes(dir)?;
    if episodes.is_empty() {
        anyhow::bail!("{}: no checkpoint policies in policies/", dir.display());
    }
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))
            .context("installing the Ctrl-C handler")?;
    }
    let quiet = args.json;
    let selection = select::update(dir, &cfg, &sel, &episodes, device, &stop, |e, best| {
        if !quiet {
            eprintln!("{}", super::train::selection_line(e, best));
        }
    })?;
    let Some(s) = selection else {
        eprintln!(
            "interrupted; the evaluations done are in {}",
            dir.join("selection.json").display()
        );
        std::process::exit(130);
    };
    if args.json {
        println!("{}", serde_json::to_string(&s)?);
        return Ok(());
    }
    println!(
        "{} checkpoints of {} on seeds {} by {}:",
        s.evaluations.len(),
        dir.display(),
        args.seeds,
        s.metric.name()
    );
    println!(
        "  {:>8} {:>12} {:>16} {:>10} {:>8}",
        "episode", "return", "travel time s", "AoI slots", "arrived"
    );
    let best = s.best.as_ref().map(|b| b.episode);
    for e in &s.evaluations {
        println!(
            "  {:>8} {:>12.1} {:>9.1} ± {:>4.1} {:>10.2} {:>7.1}%{}",
            e.episode,
            e.mean_return,
            e.mean_vehicle_travel_time_s,
            e.mean_vehicle_travel_time_s_ci95,
            e.mean_aoi_slots,
            100.0 * e.arrival_rate,
            if Some(e.episode) == best {
                "  best"
            } else {
                ""
            }
        );
    }
    if let Some(b) = &s.best {
        println!(
            "best: episode {} → {}",
            b.episode,
            dir.join("best.safetensors").display()
        );
    }
    Ok(())
}
