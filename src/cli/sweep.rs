//! `agdrp sweep`: policies over seeds while one scenario parameter takes several values, as
//! one JSON file and figures (issue #27 §4: detection delay against the RBs, travel time
//! against the incident rate).
//!
//! For every value of `--vary KEY` the scenario is copied with KEY set and validated (a value
//! out of range is refused naming the key, before anything runs); every policy of
//! `--policies` (`ROUTER+SCHEDULER` or a policy file, as `agdrp evaluate --policy`) runs on
//! the same `--seeds`. `DIR/sweep.json` keeps every evaluation whole (`agdrp evaluate --json`'s
//! object) beside the row the figures are drawn from; `DIR/travel_time.svg` and `DIR/aoi.svg`
//! (and with incidents `DIR/detection_delay.svg`, `DIR/detected_share.svg`) draw the means
//! with their 95% CIs over the seeds, PNG copies beside them.

use super::evaluate::{evaluate, load_policy};
use super::load_scenario;
use crate::report::plots::{self, SweepSeries};
use crate::sim::runner::mean_ci95;
use crate::sim::{Environment, Scenario, Seeds};
use anyhow::{bail, Context};
use clap::Args;
use serde::Serialize;
use std::path::PathBuf;

/// The parameters a sweep may vary.
pub const KEYS: [&str; 6] = [
    "radio.rbs",
    "fleet.vehicles",
    "incidents.per_road_hour",
    "incidents.capacity_factor",
    "incidents.mean_duration_s",
    "demand.per_hour",
];

#[derive(Debug, Args)]
pub struct SweepArgs {
    /// Scenario file or built-in name.
    #[arg(long, default_value = "incidents-probe")]
    pub scenario: String,
    /// The parameter to vary.
    #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(KEYS))]
    pub vary: String,
    /// Its values, comma-separated.
    #[arg(long, value_delimiter = ',', required = true)]
    pub values: Vec<f64>,
    /// Policies, comma-separated (`ROUTER+SCHEDULER` or policy files).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "travel-time+round-robin,travel-time+aoi-guaranteed,oracle+round-robin"
    )]
    pub policies: Vec<String>,
    /// Seeds: `A..B` (inclusive) or a comma list.
    #[arg(long, default_value = "1..20", value_parser = super::evaluate::parse_seeds)]
    pub seeds: Seeds,
    /// Output directory (sweep.json and the figures).
    #[arg(long, default_value = "target/sweep")]
    pub out: PathBuf,
    /// Compute device for learned policies.
    #[arg(long, default_value = "cpu")]
    pub device: String,
}

/// One (value, policy) of a sweep: the figures' numbers.
#[derive(Clone, Debug, Serialize)]
pub struct SweepRow {
    pub value: f64,
    pub policy: String,
    pub mean_vehicle_travel_time_s: f64,
    pub mean_vehicle_travel_time_s_ci95: f64,
    pub mean_aoi_slots: f64,
    pub mean_aoi_slots_ci95: f64,
    /// The largest AoI of any CV on any seed.
    pub max_aoi_slots: u64,
    /// Over all seeds (absent without incidents).
    pub incidents_started: Option<usize>,
    pub incidents_detected: Option<usize>,
    /// Detected / started, over all seeds.
    pub detected_share: Option<f64>,
    /// Mean over the seeds that detected any, and its 95% CI.
    pub mean_detection_delay_s: Option<f64>,
    pub mean_detection_delay_s_ci95: Option<f64>,
    /// Next hops onto a blocked road, per episode.
    pub incident_entries_per_episode: Option<f64>,
}

/// `scenario` with `key` = `value` (validated).
pub fn with_value(scenario: &Scenario, key: &str, value: f64) -> anyhow::Result<Scenario> {
    let mut s = scenario.clone();
    let whole = || -> anyhow::Result<usize> {
        if value.fract() != 0.0 || value < 0.0 || !value.is_finite() {
            bail!("--values: {key} takes whole numbers, not {value}");
        }
        Ok(value as usize)
    };
    match key {
        "radio.rbs" => s.radio.rbs = whole()?,
        "fleet.vehicles" => s.fleet.vehicles = whole()?,
        "incidents.per_road_hour" => s.incidents.per_road_hour = value,
        "incidents.capacity_factor" => s.incidents.capacity_factor = value,
        "incidents.mean_duration_s" => s.incidents.mean_duration_s = value,
        "demand.per_hour" => s.demand.per_hour = value,
        _ => bail!("--vary {key}: not one of {}", KEYS.join(", ")),
    }
    s.name = format!("{}[{key}={value}]", scenario.name);
    s.validate()
        .with_context(|| format!("--values: {key} = {value}"))?;
    Ok(s)
}

/// The figures' row of one evaluation.
fn row(value: f64, e: &crate::agent::evaluation::Evaluation) -> SweepRow {
    let inc: Vec<_> = e
        .per_seed
        .iter()
        .filter_map(|r| r.metrics.incidents)
        .collect();
    let any = !inc.is_empty();
    let started: usize = inc.iter().map(|i| i.incidents_started).sum();
    let detected: usize = inc.iter().map(|i| i.incidents_detected).sum();
    let delays: Vec<f64> = inc
        .iter()
        .filter_map(|i| i.mean_detection_delay_s)
        .collect();
    let (delay, delay_ci) = mean_ci95(&delays);
    let entries =
        inc.iter().map(|i| i.incident_entries as f64).sum::<f64>() / inc.len().max(1) as f64;
    SweepRow {
        value,
        policy: e.policy.clone(),
        mean_vehicle_travel_time_s: e.mean_vehicle_travel_time_s,
        mean_vehicle_travel_time_s_ci95: e.mean_vehicle_travel_time_s_ci95,
        mean_aoi_slots: e.mean_aoi_slots,
        mean_aoi_slots_ci95: e.mean_aoi_slots_ci95,
        max_aoi_slots: e.max_aoi_slots,
        incidents_started: any.then_some(started),
        incidents_detected: any.then_some(detected),
        detected_share: (any && started > 0).then(|| detected as f64 / started as f64),
        mean_detection_delay_s: (!delays.is_empty()).then_some(delay),
        mean_detection_delay_s_ci95: (!delays.is_empty()).then_some(delay_ci),
        incident_entries_per_episode: any.then_some(entries),
    }
}

/// One figure's series: per policy, `(value, mean, ci)` taken by `f`.
fn series(
    rows: &[SweepRow],
    policies: &[String],
    f: impl Fn(&SweepRow) -> (f64, f64),
) -> Vec<SweepSeries> {
    policies
        .iter()
        .map(|p| SweepSeries {
            label: p.clone(),
            points: rows
                .iter()
                .filter(|r| &r.policy == p)
                .map(|r| {
                    let (m, c) = f(r);
                    (r.value, m, c)
                })
                .collect(),
            dashed: p.starts_with("oracle"),
        })
        .collect()
}

pub fn run(args: SweepArgs) -> anyhow::Result<()> {
    let base = load_scenario(&args.scenario)?;
    let scenarios: Vec<Scenario> = args
        .values
        .iter()
        .map(|&v| with_value(&base, &args.vary, v))
        .collect::<anyhow::Result<_>>()?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let (mut rows, mut evaluations, mut names) = (Vec::new(), Vec::new(), Vec::new());
    for (sc, &value) in scenarios.iter().zip(&args.values) {
        let mut env = Environment::new(sc.clone()).context("building the environment")?;
        for spec in &args.policies {
            let (mut policy, note) = load_policy(spec, sc, &env, &args.device, None)?;
            let e = evaluate(&mut env, policy.as_mut(), &args.seeds.0, note, None)?;
            let r = row(value, &e);
            eprintln!(
                "{} = {value:<8} {:<32} TT {:8.2} ± {:6.2} s  AoI {:7.2} (max {}) slots{}",
                args.vary,
                e.policy,
                r.mean_vehicle_travel_time_s,
                r.mean_vehicle_travel_time_s_ci95,
                r.mean_aoi_slots,
                r.max_aoi_slots,
                match (r.detected_share, r.mean_detection_delay_s) {
                    (Some(s), Some(d)) => format!("  seen {:.0} % after {d:.1} s", 100.0 * s),
                    (Some(s), None) => format!("  seen {:.0} %", 100.0 * s),
                    _ => String::new(),
                }
            );
            if !names.contains(&e.policy) {
                names.push(e.policy.clone());
            }
            rows.push(r);
            evaluations.push(e.to_json());
        }
    }
    let json = serde_json::json!({
        "scenario": base.name,
        "vary": args.vary,
        "values": args.values,
        "seeds": args.seeds.0,
        "rows": rows,
        "evaluations": evaluations,
    });
    let path = args.out.join("sweep.json");
    std::fs::write(&path, serde_json::to_string_pretty(&json)?)
        .with_context(|| format!("writing {}", path.display()))?;
    let x = args.vary.as_str();
    let title = |what: &str| {
        format!(
            "{what} against {x} ({}, 95% CI over {} seeds)",
            base.name,
            args.seeds.0.len()
        )
    };
    let mut figures = vec![
        (
            "travel_time.svg",
            title("Mean vehicle travel time"),
            "Mean vehicle travel time (s)",
            series(&rows, &names, |r| {
                (
                    r.mean_vehicle_travel_time_s,
                    r.mean_vehicle_travel_time_s_ci95,
                )
            }),
        ),
        (
            "aoi.svg",
            title("Mean AoI"),
            "Mean AoI of active CVs (slots)",
            series(&rows, &names, |r| (r.mean_aoi_slots, r.mean_aoi_slots_ci95)),
        ),
    ];
    if rows.iter().any(|r| r.detected_share.is_some()) {
        let nan = f64::NAN;
        figures.push((
            "detection_delay.svg",
            title("Detection delay"),
            "Incident start to the BS seeing it (s)",
            series(&rows, &names, |r| {
                (
                    r.mean_detection_delay_s.unwrap_or(nan),
                    r.mean_detection_delay_s_ci95.unwrap_or(nan),
                )
            }),
        ));
        figures.push((
            "detected_share.svg",
            title("Incidents seen"),
            "Incidents the BS saw while they held (%)",
            series(&rows, &names, |r| {
                (100.0 * r.detected_share.unwrap_or(nan), nan)
            }),
        ));
    }
    for (file, title, y, s) in &figures {
        plots::sweep(&args.out.join(file), title, x, y, s)?;
    }
    match crate::report::png::Rasteriser::new(2.0) {
        Ok(r) => {
            for (file, ..) in &figures {
                if let Err(e) = r.convert(&args.out.join(file)) {
                    eprintln!("warning: {e}");
                }
            }
        }
        Err(e) => eprintln!("warning: {e}"),
    }
    eprintln!("wrote {} and {} figures", path.display(), figures.len());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_value_is_set_and_validated_naming_the_key() {
        let s = load_scenario("incidents").unwrap();
        assert_eq!(with_value(&s, "radio.rbs", 2.0).unwrap().radio.rbs, 2);
        let e = with_value(&s, "radio.rbs", 2.5).unwrap_err().to_string();
        assert!(e.contains("radio.rbs") && e.contains("whole"), "{e}");
        let e = format!("{:#}", with_value(&s, "radio.rbs", 0.0).unwrap_err());
        assert!(e.contains("radio.rbs"), "{e}");
        let e = format!(
            "{:#}",
            with_value(&s, "incidents.capacity_factor", 1.5).unwrap_err()
        );
        assert!(e.contains("incidents.capacity_factor"), "{e}");
        let r = with_value(&s, "incidents.per_road_hour", 0.5).unwrap();
        assert_eq!(r.incidents.per_road_hour, 0.5);
        assert!(r.name.contains("per_road_hour=0.5"));
    }
}
