//! The cell's tally: its events counted into the Prometheus metrics (an inline observer, so
//! each event is counted once), and the scrape, which refreshes the state gauges from the
//! `BsView`'s own figures — its mean and per-link AoI and its link estimates now (reports of
//! this slot included, as `/api/v1/roads` shows them) — with no pass of its own.

use super::events::{CellEvent, Observer};
use super::CellHandle;
use crate::model::RoadId;
use crate::server::metrics::Metrics;

impl Observer for Metrics {
    fn observe(&self, event: &CellEvent) {
        match event {
            CellEvent::TripStarted(_) => self.trips_started.inc(),
            CellEvent::TripResumed { .. } => self.trips_resumed.inc(),
            CellEvent::ReportAccepted { .. } => self.reports_accepted.inc(),
            CellEvent::ReportRefused { reason, .. } => self
                .reports_refused
                .with_label_values(&[reason.label()])
                .inc(),
            CellEvent::CallRefused { method, reason } => self
                .calls_refused
                .with_label_values(&[method, reason.label()])
                .inc(),
            CellEvent::HopDecided(h) => {
                self.decisions.with_label_values(&[h.policy.as_str()]).inc();
                if let Some(why) = h.fallback {
                    self.policy_fallbacks
                        .with_label_values(&[why.label()])
                        .inc();
                }
            }
            CellEvent::TripEnded(t) => self
                .trips_ended
                .with_label_values(&[t.outcome.as_str()])
                .inc(),
            CellEvent::PolicyLoaded(_) => {}
            CellEvent::PolicySwapped { .. } => self.policy_swaps.inc(),
            CellEvent::HandedOut(_) => self.handovers.with_label_values(&["out", "ok"]).inc(),
            CellEvent::HandedIn(h) if h.rehomed => {
                self.handovers.with_label_values(&["in", "rehomed"]).inc();
            }
            CellEvent::HandedIn(h) => {
                self.handovers.with_label_values(&["in", "ok"]).inc();
                self.handover_duration.observe(h.latency_s.max(0.0));
            }
            CellEvent::HandoverFailed { direction, reason } => {
                self.handovers.with_label_values(&[direction, reason]).inc()
            }
            CellEvent::RoadSlowed(_) => {
                self.road_slowdowns.inc();
                self.roads_slowed.inc();
            }
            CellEvent::RoadCleared(_) => self.roads_slowed.dec(),
            CellEvent::SlotEnded(s) => {
                self.grants.inc_by(u64::from(s.grants));
                self.grants_dropped.inc_by(u64::from(s.dropped));
                if s.grant_error {
                    self.grant_errors.inc();
                }
            }
        }
    }
}

impl CellHandle {
    /// Refreshes the state gauges from what the cell knows and renders every metric in the
    /// Prometheus text format (version 0.0.4).
    pub fn render_metrics(&self) -> String {
        let m = self.metrics();
        m.attached.set(self.attached() as i64);
        m.durable_queue_depth.set(self.0.bus.durable_depth() as i64);
        let net = self.network();
        let mut est = Vec::new();
        if let (Ok(g), Ok(_), Ok(road_aoi)) = (
            self.glance(),
            self.estimates_now(&mut est),
            self.road_aoi_slots(),
        ) {
            m.mean_aoi.set(g.mean_aoi_slots);
            m.aoi_bound
                .set(crate::model::aoi::aoi_bound_slots(g.vehicles, self.rbs()));
            m.rb_utilisation
                .set(g.granted as f64 / self.rbs().max(1) as f64);
            for (r, aoi) in road_aoi.iter().enumerate() {
                let name = net.road_name(RoadId::from_index(r));
                m.road_aoi.with_label_values(&[name]).set(*aoi);
                let links = net.road_links(RoadId::from_index(r));
                let (mut flow, mut tt, mut n) = (0.0, 0.0, 0);
                for e in links.iter().filter_map(|l| est.get(l.index())) {
                    (flow, tt, n) = (flow + e.flow, tt + e.travel_time_s, n + 1);
                }
                if n == links.len() {
                    m.road_flow.with_label_values(&[name]).set(flow);
                    m.road_travel_time
                        .with_label_values(&[name])
                        .set(tt / n as f64);
                }
            }
        }
        m.encode()
    }
}
