//! The experiment's figures phase: each policy's traced episode as CSV in `DIR/traces/`, and
//! Figs. 3–6 of the paper as SVG (and, with a system font, PNG) in `DIR/plots/`.

use super::evaluate::Evaluated;
use super::{write_file, Plan, BASELINE, FIGURES, ORACLE};
use crate::agent::run_dir;
use crate::agent::spec::Objective;
use crate::report::plots::{self, Interval, Reference, RoadSeries, Series};
use crate::report::PolicyKind;
use crate::sim::metrics::write_trace_csv;
use anyhow::Context;
use std::collections::BTreeMap;

/// Writes the traces and the figures of `results`; a failure to rasterise the PNG copies is
/// a note in `notes`, never an error.
pub(super) fn write_all(
    plan: &Plan,
    results: &[Evaluated],
    notes: &mut Vec<String>,
) -> anyhow::Result<()> {
    write_traces(plan, results)?;
    draw(plan, results, notes)
}

/// `DIR/traces/POLICY.csv` per policy and `DIR/traces/road_travel_times.csv` (a column per
/// policy, a row per road).
fn write_traces(plan: &Plan, results: &[Evaluated]) -> anyhow::Result<()> {
    let traces = plan.out.join("traces");
    std::fs::create_dir_all(&traces).with_context(|| format!("creating {}", traces.display()))?;
    for e in results {
        let p = traces.join(format!("{}.csv", e.row.policy));
        let f = std::fs::File::create(&p).with_context(|| format!("writing {}", p.display()))?;
        write_trace_csv(&e.trace, plan.scenario.slot_ms, std::io::BufWriter::new(f))
            .with_context(|| format!("writing {}", p.display()))?;
    }
    {
        let roads = results.iter().map(|e| e.road_tt.len()).max().unwrap_or(0);
        let mut csv = String::from("road");
        for e in results {
            csv.push(',');
            csv.push_str(&e.row.policy);
        }
        csv.push('\n');
        for r in 0..roads {
            csv.push_str(&r.to_string());
            for e in results {
                csv.push(',');
                if let Some(Some(x)) = e.road_tt.get(r) {
                    csv.push_str(&x.to_string());
                }
            }
            csv.push('\n');
        }
        write_file(&plan.out, "traces/road_travel_times.csv", &csv)?;
    }
    Ok(())
}

/// Figs. 3–6 and their PNG copies.
fn draw(plan: &Plan, results: &[Evaluated], notes: &mut Vec<String>) -> anyhow::Result<()> {
    let plots_dir = plan.out.join("plots");
    let by_name = |n: &str| results.iter().find(|e| e.row.policy == n);
    let learned: Vec<&Evaluated> = results
        .iter()
        .filter(|e| e.row.kind == PolicyKind::Learned)
        .collect();
    let mut curves = Vec::new();
    for run in &plan.runs {
        let (name, dir) = (&run.name, plan.run_dir(&run.name));
        let mut by_ep = BTreeMap::new();
        match run_dir::read_metrics(&dir) {
            Ok(logs) => logs.into_iter().for_each(|l| {
                by_ep.insert(l.episode, l.mean_reward);
            }),
            Err(e) => eprintln!("warning: {name}: no training curve: {e}"),
        }
        curves.push(Series {
            label: if run.objective == Objective::TravelTime {
                format!("{name} (w′ = 0)")
            } else {
                name.clone()
            },
            points: by_ep.into_iter().map(|(e, r)| (e as f64, r)).collect(),
            dashed: false,
        });
    }
    plots::reward_curves(&plots_dir.join(FIGURES[0].0), &curves)?;

    let slot_ms = plan.scenario.slot_ms;
    let aoi_series = |e: &Evaluated| Series {
        label: e.row.policy.clone(),
        points: e
            .trace
            .iter()
            .map(|r| (r.time_s, r.mean_aoi_slots * slot_ms))
            .collect(),
        dashed: false,
    };
    let mut fig4: Vec<Series> = learned.iter().map(|e| aoi_series(e)).collect();
    fig4.extend(by_name(BASELINE).map(aoi_series));
    let bound_ms = plan.scenario.aoi_bound_slots() * slot_ms;
    plots::aoi_over_time(&plots_dir.join(FIGURES[1].0), &fig4, Some(bound_ms))?;

    let road_series = |e: &Evaluated, dashed: bool| RoadSeries {
        label: e.row.policy.clone(),
        travel_time_s: e.road_tt.clone(),
        dashed,
    };
    let mut fig5: Vec<RoadSeries> = learned.iter().map(|e| road_series(e, false)).collect();
    fig5.extend(by_name(BASELINE).map(|e| road_series(e, false)));
    fig5.extend(by_name(ORACLE).map(|e| road_series(e, true)));
    plots::road_travel_times(&plots_dir.join(FIGURES[2].0), &fig5)?;

    let fig6: Vec<Interval> = results
        .iter()
        .map(|e| &e.row)
        .map(|r| Interval {
            label: r.policy.clone(),
            mean: r.mean_vehicle_travel_time_s.mean,
            ci95: r.mean_vehicle_travel_time_s.ci95,
        })
        .collect();
    let reference = by_name(ORACLE).map(|e| Reference {
        label: ORACLE.to_string(),
        value: e.row.mean_vehicle_travel_time_s.mean,
    });
    plots::vehicle_travel_times(&plots_dir.join(FIGURES[3].0), &fig6, reference.as_ref())?;
    // PNG copies are a convenience: a failure is a note in the report, never a lost run.
    let pngs = crate::report::png::Rasteriser::new(2.0).and_then(|r| {
        FIGURES
            .iter()
            .try_for_each(|(f, _)| r.convert(&plots_dir.join(f)).map(drop))
    });
    if let Err(e) = pngs {
        eprintln!("warning: {e}");
        notes.push(format!("No PNG copies of the figures: {e}."));
    }
    Ok(())
}
