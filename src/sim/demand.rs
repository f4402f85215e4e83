//! Continuous demand: vehicles entering the cell through the run (issue #27 §1).
//!
//! The paper's fleet stands at its origins at t = 0 and the episode ends when it has arrived;
//! a city does not empty. With `[demand] per_hour > 0` the environment also lets vehicles in
//! through the run: in every slot a Poisson number of new CVs with mean
//! `per_hour · factor(t) · slot_s / 3600`, each with an origin and a distinct destination drawn
//! uniformly over the intersections and a cruising speed from the fleet's range — the same
//! origin–destination law as the initial fleet, so a run settles into a steady state in which
//! as many CVs leave as enter. `profile = [[at_s, factor], …]` scales the rate piecewise
//! (a rush hour); `until_s` stops the entries (the episode then ends once the cell has emptied).
//!
//! `trips = "FILE.trips.xml"` lets in a SUMO trip file's trips as well, each at the first slot
//! at or after its `depart` ([`super::trips`]): the same trips SUMO drives, for judging the world model against
//! SUMO's (issue #26 §3).
//!
//! The draws come from the episode's seed on a stream of their own: the same seed gives the
//! same entries, and the initial fleet and the incidents are the same with demand on or off.

use super::trips::TripTable;
use crate::model::rng::Rng;
use crate::model::IntersectionId;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::Arc;

/// The `[demand]` section (off while `per_hour` is 0 and no trip file is named).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DemandSection {
    /// Mean CVs entering per hour over the whole network (Poisson).
    pub per_hour: f64,
    /// `[at_s, factor]` pairs in increasing `at_s`: from `at_s` on the rate is
    /// `per_hour · factor` (1 before the first pair).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub profile: Vec<[f64; 2]>,
    /// No entries from this second on (None: until the episode's cap).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub until_s: Option<f64>,
    /// A SUMO trip file whose trips enter too, each at its `depart` ([`super::trips`]);
    /// relative to the scenario file. `until_s` does not apply to them.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub trips: Option<PathBuf>,
}

impl DemandSection {
    /// Whether vehicles enter through the run.
    pub fn is_on(&self) -> bool {
        self.per_hour > 0.0 || self.trips.is_some()
    }

    /// The rate multiplier at `t_s`.
    pub fn factor_at(&self, t_s: f64) -> f64 {
        self.profile
            .iter()
            .take_while(|p| p[0] <= t_s)
            .last()
            .map_or(1.0, |p| p[1])
    }

    /// Mean entries per hour over `[0, horizon_s)` (the profile and `until_s` applied).
    pub fn mean_per_hour(&self, horizon_s: f64) -> f64 {
        if horizon_s <= 0.0 {
            return 0.0;
        }
        let end = self.until_s.map_or(horizon_s, |u| u.min(horizon_s));
        let mut edges: Vec<f64> = vec![0.0];
        edges.extend(self.profile.iter().map(|p| p[0]).filter(|&a| a < end));
        edges.push(end);
        let area: f64 = edges
            .windows(2)
            .map(|w| (w[1] - w[0]).max(0.0) * self.factor_at(w[0]))
            .sum();
        self.per_hour * area / horizon_s
    }

    /// Why the section is out of range: (key, value, allowed).
    pub fn check(&self) -> Result<(), (&'static str, f64, &'static str)> {
        let ok = |x: f64| x.is_finite() && x >= 0.0;
        if !ok(self.per_hour) || self.per_hour > 1e8 {
            return Err(("demand.per_hour", self.per_hour, "0..=100000000"));
        }
        let mut last = f64::NEG_INFINITY;
        for p in &self.profile {
            if !ok(p[0]) || p[0] <= last {
                let allowed = ">= 0 and increasing";
                return Err(("demand.profile at_s", p[0], allowed));
            }
            if !ok(p[1]) || p[1] > 1e4 {
                return Err(("demand.profile factor", p[1], "0..=10000"));
            }
            last = p[0];
        }
        if let Some(u) = self.until_s {
            if !ok(u) {
                return Err(("demand.until_s", u, ">= 0"));
            }
        }
        Ok(())
    }
}

/// One CV entering: where from, where to, how fast it cruises.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Entry {
    pub origin: IntersectionId,
    pub destination: IntersectionId,
    pub cruise_mps: f64,
    /// The trip of the trip file it drives (its index in the [`TripTable`]), if any.
    pub trip: Option<u32>,
}

/// An episode's entries, drawn slot by slot.
#[derive(Clone, Debug)]
pub struct Demand {
    section: DemandSection,
    rng: Rng,
    slot_s: f64,
    intersections: usize,
    speed: (f64, f64),
    trips: Arc<TripTable>,
    /// The next trip of `trips` to enter.
    next_trip: usize,
}

const DEMAND_STREAM: u64 = 0x0DE3_A4D0;

/// A Poisson draw of mean `mean` (Knuth's product of uniforms in chunks of mean ≤ 30, so
/// `e^{-mean}` never underflows).
fn poisson(rng: &mut Rng, mut mean: f64) -> usize {
    let mut n = 0;
    while mean > 0.0 {
        let m = mean.min(30.0);
        mean -= m;
        let limit = (-m).exp();
        let mut p = rng.next_f64();
        while p > limit {
            n += 1;
            p *= rng.next_f64();
        }
    }
    n
}

impl Demand {
    /// The entries of the episode of `seed` on a network of `intersections` (≥ 2), with the
    /// trip file's `trips` (resolved on the same network; empty without one).
    pub fn new(
        section: &DemandSection,
        seed: u64,
        slot_s: f64,
        intersections: usize,
        speed: (f64, f64),
        trips: Arc<TripTable>,
    ) -> Self {
        Demand {
            section: section.clone(),
            rng: Rng::new(seed, DEMAND_STREAM),
            slot_s,
            intersections,
            speed,
            trips,
            next_trip: 0,
        }
    }

    /// Whether any CV may still enter at or after slot `t`.
    pub fn open_at(&self, t: u64) -> bool {
        self.random_open_at(t) || self.next_trip < self.trips.len()
    }

    fn random_open_at(&self, t: u64) -> bool {
        self.section.per_hour > 0.0
            && self
                .section
                .until_s
                .is_none_or(|u| (t as f64) * self.slot_s < u)
    }

    /// The CVs entering at slot `t` (call once per slot, in order), appended to `out`: the
    /// trip file's due trips first, then the random entries.
    pub fn draw(&mut self, t: u64, out: &mut Vec<Entry>) {
        let schedule = self.trips.schedule();
        while let Some(s) = schedule.get(self.next_trip).filter(|s| s.slot <= t) {
            out.push(Entry {
                origin: s.origin,
                destination: s.destination,
                cruise_mps: self.rng.uniform(self.speed.0, self.speed.1),
                trip: Some(s.index),
            });
            self.next_trip += 1;
        }
        if !self.random_open_at(t) || self.intersections < 2 {
            return;
        }
        let t_s = t as f64 * self.slot_s;
        let mean = self.section.per_hour * self.section.factor_at(t_s) * self.slot_s / 3600.0;
        let m = self.intersections;
        for _ in 0..poisson(&mut self.rng, mean) {
            let origin = self.rng.below(m);
            let mut dest = self.rng.below(m - 1);
            if dest >= origin {
                dest += 1;
            }
            out.push(Entry {
                origin: IntersectionId::from_index(origin),
                destination: IntersectionId::from_index(dest),
                cruise_mps: self.rng.uniform(self.speed.0, self.speed.1),
                trip: None,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn section(per_hour: f64) -> DemandSection {
        DemandSection {
            per_hour,
            ..DemandSection::default()
        }
    }

    #[test]
    fn entries_come_at_the_configured_rate() {
        let mut d = Demand::new(&section(3600.0), 7, 0.1, 16, (5.0, 10.0), Arc::default());
        let mut out = Vec::new();
        for t in 0..100_000 {
            d.draw(t, &mut out);
        }
        // 10,000 s at 1 CV/s: 10,000 ± 3σ (σ = 100).
        assert!((9_700..=10_300).contains(&out.len()), "{}", out.len());
        assert!(out.iter().all(|e| e.origin != e.destination));
    }

    #[test]
    fn the_same_seed_draws_the_same_entries() {
        let run = |seed| {
            let mut d = Demand::new(
                &section(20_000.0),
                seed,
                0.1,
                16,
                (5.0, 10.0),
                Arc::default(),
            );
            let mut out = Vec::new();
            for t in 0..2_000 {
                d.draw(t, &mut out);
            }
            out
        };
        assert_eq!(run(3), run(3));
        assert_ne!(run(3), run(4));
    }

    #[test]
    fn a_profile_scales_the_rate_and_until_stops_it() {
        let s = DemandSection {
            per_hour: 3600.0,
            profile: vec![[100.0, 0.0], [200.0, 2.0]],
            until_s: Some(300.0),
            trips: None,
        };
        assert_eq!(s.factor_at(50.0), 1.0);
        assert_eq!(s.factor_at(150.0), 0.0);
        assert_eq!(s.factor_at(250.0), 2.0);
        // (100·1 + 100·0 + 100·2) CV-seconds at 1/s over 400 s → 0.75/s.
        assert!((s.mean_per_hour(400.0) - 2700.0).abs() < 1e-9);
        let mut d = Demand::new(&s, 1, 1.0, 4, (5.0, 10.0), Arc::default());
        let mut quiet = Vec::new();
        for t in 100..200 {
            d.draw(t, &mut quiet);
        }
        assert!(quiet.is_empty());
        assert!(!d.open_at(300));
    }

    #[test]
    fn a_large_mean_does_not_underflow() {
        let mut rng = Rng::new(1, 2);
        let n: usize = (0..100).map(|_| poisson(&mut rng, 1000.0)).sum();
        assert!((97_000..=103_000).contains(&n), "{n}");
    }

    #[test]
    fn bad_sections_name_the_key() {
        let bad = [
            (section(-1.0), "demand.per_hour"),
            (section(f64::NAN), "demand.per_hour"),
            (
                DemandSection {
                    per_hour: 1.0,
                    profile: vec![[10.0, 1.0], [5.0, 1.0]],
                    until_s: None,
                    trips: None,
                },
                "demand.profile at_s",
            ),
            (
                DemandSection {
                    per_hour: 1.0,
                    profile: vec![[10.0, -1.0]],
                    until_s: None,
                    trips: None,
                },
                "demand.profile factor",
            ),
            (
                DemandSection {
                    until_s: Some(-3.0),
                    ..section(1.0)
                },
                "demand.until_s",
            ),
        ];
        for (s, key) in bad {
            assert_eq!(s.check().map_err(|e| e.0), Err(key));
        }
        assert!(section(0.0).check().is_ok());
    }
}
