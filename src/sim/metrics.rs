//! Run metrics (DESIGN.md §3) and the optional per-slot trace.
//!
//! - reward per step, summed and averaged over the episode (Fig. 3);
//! - mean AoI over active CVs per slot, averaged over the slots with any active CV (Fig. 4);
//! - road travel time: the realised time CVs took to traverse each road, averaged per road, then
//!   over roads that had traversals (Fig. 5);
//! - vehicle travel time: departure (first move off the origin) → arrival, averaged over arrived
//!   CVs, and the arrival rate (Fig. 6).

use serde::Serialize;
use std::io::Write;

/// One row of the per-slot trace.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct TraceRow {
    pub slot: u64,
    pub time_s: f64,
    pub active: usize,
    pub arrived: usize,
    /// Mean AoI over active CVs; NaN when none is active.
    pub mean_aoi_slots: f64,
    pub mean_road_travel_time_s: f64,
    pub mean_road_aoi_slots: f64,
    pub rbs_granted: usize,
    pub reward: f64,
}

/// Accumulates an episode's metrics.
#[derive(Clone, Debug, Default)]
pub struct MetricsAccumulator {
    pub steps: u64,
    pub reward_sum: f64,
    aoi_sum: f64,
    aoi_slots: u64,
    road_tt_sum: Vec<f64>,
    road_tt_count: Vec<u64>,
    vehicle_tt_sum: f64,
    arrived: usize,
    grants: u64,
    rb_capacity: u64,
    incident_entries: u64,
    max_aoi_slots: u64,
    pub trace: Option<Vec<TraceRow>>,
}

impl MetricsAccumulator {
    pub fn new(roads: usize, trace: bool) -> Self {
        MetricsAccumulator {
            road_tt_sum: vec![0.0; roads],
            road_tt_count: vec![0; roads],
            trace: trace.then(Vec::new),
            ..Default::default()
        }
    }

    /// Records one step: the mean AoI observed at its start, its reward and grants.
    pub fn step(
        &mut self,
        mean_aoi_slots: f64,
        active: usize,
        reward: f64,
        grants: usize,
        rbs: usize,
    ) {
        self.steps += 1;
        self.reward_sum += reward;
        if active > 0 {
            self.aoi_sum += mean_aoi_slots;
            self.aoi_slots += 1;
        }
        self.grants += grants as u64;
        self.rb_capacity += rbs as u64;
    }

    /// Records one traversal of road `road` that took `seconds`.
    pub fn traversal(&mut self, road: usize, seconds: f64) {
        self.road_tt_sum[road] += seconds;
        self.road_tt_count[road] += 1;
    }

    /// Records an arrival after `seconds` of travel.
    pub fn arrival(&mut self, seconds: f64) {
        self.vehicle_tt_sum += seconds;
        self.arrived += 1;
    }

    /// Records the largest AoI of an active, once-reported CV at the start of a step.
    pub fn max_aoi(&mut self, slots: u64) {
        self.max_aoi_slots = self.max_aoi_slots.max(slots);
    }

    /// Records a CV sent onto a road while an incident holds it.
    pub fn incident_entry(&mut self) {
        self.incident_entries += 1;
    }

    /// CVs sent onto a road while an incident held it, so far.
    pub fn incident_entries(&self) -> u64 {
        self.incident_entries
    }

    pub fn arrived(&self) -> usize {
        self.arrived
    }

    /// Per-road traversals so far (both directions).
    pub fn road_traversals(&self) -> &[u64] {
        &self.road_tt_count
    }

    /// Per-road mean realised travel time (None for roads never traversed).
    pub fn road_travel_times_s(&self) -> Vec<Option<f64>> {
        self.road_tt_sum
            .iter()
            .zip(&self.road_tt_count)
            .map(|(s, &c)| (c > 0).then(|| s / c as f64))
            .collect()
    }

    /// The episode summary (timing fields are filled by the runner).
    pub fn summarize(&self, vehicles: usize, slot_ms: f64, aoi_bound_slots: f64) -> EpisodeMetrics {
        let per_road: Vec<f64> = self.road_travel_times_s().into_iter().flatten().collect();
        let mean_aoi_slots = if self.aoi_slots > 0 {
            self.aoi_sum / self.aoi_slots as f64
        } else {
            0.0
        };
        EpisodeMetrics {
            vehicles,
            arrived: self.arrived,
            arrival_rate: self.arrived as f64 / vehicles.max(1) as f64,
            steps: self.steps,
            slot_ms,
            mean_aoi_slots,
            mean_aoi_ms: mean_aoi_slots * slot_ms,
            max_aoi_slots: self.max_aoi_slots,
            aoi_bound_slots,
            mean_road_travel_time_s: mean_or_nan(&per_road),
            roads_traversed: per_road.len(),
            mean_vehicle_travel_time_s: if self.arrived > 0 {
                self.vehicle_tt_sum / self.arrived as f64
            } else {
                f64::NAN
            },
            total_reward: self.reward_sum,
            mean_reward: if self.steps > 0 {
                self.reward_sum / self.steps as f64
            } else {
                0.0
            },
            rb_utilisation: if self.rb_capacity > 0 {
                self.grants as f64 / self.rb_capacity as f64
            } else {
                0.0
            },
            // The environment's, which knows the schedule and what the BS saw of it.
            incidents: None,
        }
    }
}

fn mean_or_nan(xs: &[f64]) -> f64 {
    if xs.is_empty() {
        f64::NAN
    } else {
        xs.iter().sum::<f64>() / xs.len() as f64
    }
}

/// An episode's results; the JSON keys of `agdrp simulate --json` (see `docs/CLI.md`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EpisodeMetrics {
    pub vehicles: usize,
    pub arrived: usize,
    pub arrival_rate: f64,
    pub steps: u64,
    pub slot_ms: f64,
    pub mean_aoi_slots: f64,
    pub mean_aoi_ms: f64,
    /// The largest AoI an active CV had at the start of a slot after its first report (its
    /// initial AoI, before the BS ever heard from it, aside): what a scheduler's guarantee
    /// bounds (`policy.aoi_guarantee_slots`).
    pub max_aoi_slots: u64,
    pub aoi_bound_slots: f64,
    /// NaN (JSON null) if no road was traversed.
    pub mean_road_travel_time_s: f64,
    pub roads_traversed: usize,
    /// NaN (JSON null) if no CV arrived.
    pub mean_vehicle_travel_time_s: f64,
    pub total_reward: f64,
    pub mean_reward: f64,
    pub rb_utilisation: f64,
    /// What the episode's incidents did (issue #27); absent, and no keys in the JSON, for an
    /// episode without incidents.
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub incidents: Option<IncidentMetrics>,
}

/// The incident keys of an episode's results.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct IncidentMetrics {
    /// Incidents in the episode's schedule.
    pub incidents: usize,
    /// Next hops that sent a CV onto a road while an incident held it.
    pub incident_entries: u64,
    /// Incidents that had started by the episode's end …
    pub incidents_started: usize,
    /// … and those the BS saw while they held: its estimate of a link of the road at least
    /// `incidents::DETECT_FACTOR` × free flow.
    pub incidents_detected: usize,
    /// Mean seconds from an incident's start to its detection (None, null: none detected).
    pub mean_detection_delay_s: Option<f64>,
}

/// Writes a trace as CSV with a header row.
pub fn write_trace_csv(rows: &[TraceRow], slot_ms: f64, mut w: impl Write) -> std::io::Result<()> {
    writeln!(
        w,
        "slot,time_s,active,arrived,mean_aoi_slots,mean_aoi_ms,mean_road_travel_time_s,mean_road_aoi_slots,rbs_granted,reward"
    )?;
    for r in rows {
        writeln!(
            w,
            "{},{:.3},{},{},{:.6},{:.6},{:.6},{:.6},{},{:.9}",
            r.slot,
            r.time_s,
            r.active,
            r.arrived,
            r.mean_aoi_slots,
            r.mean_aoi_slots * slot_ms,
            r.mean_road_travel_time_s,
            r.mean_road_aoi_slots,
            r.rbs_granted,
            r.reward
        )?;
    }
    w.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn road_travel_time_averages_per_road_then_over_traversed_roads() {
        let mut m = MetricsAccumulator::new(3, false);
        m.traversal(0, 10.0);
        m.traversal(0, 20.0);
        m.traversal(2, 40.0);
        m.arrival(100.0);
        m.step(1.0, 2, -1.0, 1, 2);
        m.step(3.0, 0, -3.0, 0, 2);
        let s = m.summarize(4, 100.0, 1.5);
        assert_eq!(s.mean_road_travel_time_s, 27.5);
        assert_eq!(s.roads_traversed, 2);
        assert_eq!(s.mean_vehicle_travel_time_s, 100.0);
        assert_eq!(s.arrival_rate, 0.25);
        assert_eq!(
            s.mean_aoi_slots, 1.0,
            "slots with no active CV are not averaged"
        );
        assert_eq!(s.mean_aoi_ms, 100.0);
        assert_eq!(s.mean_reward, -2.0);
        assert_eq!(s.rb_utilisation, 0.25);
    }

    #[test]
    fn the_trace_is_csv_with_a_header() {
        let row = TraceRow {
            slot: 0,
            time_s: 0.0,
            active: 1,
            arrived: 0,
            mean_aoi_slots: 5.0,
            mean_road_travel_time_s: 18.0,
            mean_road_aoi_slots: 0.0,
            rbs_granted: 1,
            reward: -1.0,
        };
        let mut buf = Vec::new();
        write_trace_csv(&[row], 100.0, &mut buf).unwrap();
        let text = String::from_utf8(buf).unwrap();
        let lines: Vec<_> = text.lines().collect();
        assert_eq!(lines.len(), 2);
        assert!(lines[0].starts_with("slot,time_s"));
        assert_eq!(lines[1].split(',').count(), lines[0].split(',').count());
    }
}
