//! Trip statistics, from the cell's `TripEnded` (and, in a city, `HandedIn`/`HandedOut`)
//! events: the figures the dashboard and `/api/v1/summary` show.
//!
//! An arrival's realised travel time is the cell's own (model time from the attach slot to the
//! arrival slot, the one the database keeps); its estimate is the T̂ shortest-path cost from
//! origin to destination when it attached. Trips that end any other way are not arrivals and
//! are not counted here.

use super::events::{CellEvent, Observer};
use crate::store::TripOutcome;
use serde::Serialize;
use std::collections::VecDeque;
use std::sync::Mutex;
use utoipa::ToSchema;

/// Trip statistics the server has observed (see `GET /api/v1/summary`).
#[derive(Clone, Debug, PartialEq, Serialize, ToSchema)]
pub struct TripSummary {
    /// Arrivals observed since the server started.
    pub arrivals: u64,
    /// Mean estimated trip travel time of those arrivals: the T̂ shortest-path cost from
    /// origin to destination when the vehicle attached, in model seconds.
    pub mean_estimated_travel_time_s: Option<f64>,
    /// Mean realised trip travel time (attach slot to arrival slot, as the database keeps it),
    /// in model seconds.
    pub mean_realised_travel_time_s: Option<f64>,
    /// How many of the latest arrivals the `recent_*` means cover (at most 100).
    pub recent: usize,
    pub recent_mean_estimated_travel_time_s: Option<f64>,
    pub recent_mean_realised_travel_time_s: Option<f64>,
    /// Vehicles this cell took over from another cell of its city (handed over, or
    /// re-homed from a dead cell), and those it handed over to another (0 for a single cell).
    pub handed_in: u64,
    pub handed_out: u64,
}

/// How many of the latest arrivals the `recent` figures average.
pub const RECENT_TRIPS: usize = 100;

/// Arrivals and their travel times (estimated at attach, realised).
#[derive(Clone, Debug, Default)]
pub struct TripStats {
    arrivals: u64,
    sum_estimated_s: f64,
    sum_realised_s: f64,
    recent: VecDeque<(f64, f64)>,
    handed_in: u64,
    handed_out: u64,
}

impl TripStats {
    fn record(&mut self, estimated_s: f64, realised_s: f64) {
        self.arrivals += 1;
        self.sum_estimated_s += estimated_s;
        self.sum_realised_s += realised_s;
        if self.recent.len() == RECENT_TRIPS {
            self.recent.pop_front();
        }
        self.recent.push_back((estimated_s, realised_s));
    }

    /// The view in `/api/v1/summary`.
    pub fn summary(&self) -> TripSummary {
        let n = self.arrivals as f64;
        let r = self.recent.len() as f64;
        let mean = |s: f64, n: f64| (n > 0.0).then(|| s / n);
        TripSummary {
            arrivals: self.arrivals,
            mean_estimated_travel_time_s: mean(self.sum_estimated_s, n),
            mean_realised_travel_time_s: mean(self.sum_realised_s, n),
            recent: self.recent.len(),
            recent_mean_estimated_travel_time_s: mean(
                self.recent.iter().map(|t| t.0).sum::<f64>(),
                r,
            ),
            recent_mean_realised_travel_time_s: mean(
                self.recent.iter().map(|t| t.1).sum::<f64>(),
                r,
            ),
            handed_in: self.handed_in,
            handed_out: self.handed_out,
        }
    }

    /// Handovers in and out so far (a city's heartbeat carries their sum).
    pub fn handovers(&self) -> u64 {
        self.handed_in + self.handed_out
    }
}

/// The observer that keeps [`TripStats`].
#[derive(Debug, Default)]
pub struct TripTally(Mutex<TripStats>);

impl TripTally {
    /// A copy of the statistics now.
    pub fn stats(&self) -> TripStats {
        self.0.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }
}

impl Observer for TripTally {
    fn observe(&self, event: &CellEvent) {
        let stats = || self.0.lock().unwrap_or_else(|p| p.into_inner());
        match event {
            CellEvent::TripEnded(t) => {
                if let (TripOutcome::Arrived, Some(realised)) = (t.outcome, t.travel_time_s) {
                    stats().record(t.estimated_s, realised);
                }
            }
            CellEvent::HandedIn(_) => stats().handed_in += 1,
            CellEvent::HandedOut(_) => stats().handed_out += 1,
            _ => {}
        }
    }
}
