//! Incidents: a road whose capacity drops to a fraction of itself for a while (issue #27 §1).
//!
//! The truth changes at once — from an incident's first slot to its last the environment's
//! BPR uses `C · capacity_factor` on both links of the road (a crash or a lane closure slows
//! both directions past it) — while the BS's estimators keep the nominal capacity: the BS
//! learns of an incident only from what the vehicles on that road report (their flow builds up
//! as they slow down). Two sources feed one [`Schedule`]:
//!
//! - scripted, `[[incident]] road, at_s, for_s, capacity_factor` in the scenario;
//! - random, `[incidents] per_road_hour, mean_duration_s, capacity_factor`: on every road a
//!   Poisson process of `per_road_hour` incidents per hour over the episode, each lasting an
//!   exponential time of mean `mean_duration_s` (at least one slot), drawn from the episode's
//!   seed on a stream of its own — the same seed gives the same incidents, and the fleet's draw
//!   is the same with incidents on or off.
//!
//! Where incidents overlap on one road the lowest factor holds.

use crate::model::rng::Rng;
use crate::model::{Network, RoadId};
use serde::{Deserialize, Serialize};

/// One scripted incident of a scenario file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScriptedIncident {
    /// The road's name (`docs/NETWORK_FORMAT.md`; grid roads are named by their ends).
    pub road: String,
    /// Start, seconds after the episode's start.
    pub at_s: f64,
    /// Duration in seconds.
    pub for_s: f64,
    /// The fraction of its capacity the road keeps, in (0, 1].
    #[serde(default = "d_factor")]
    pub capacity_factor: f64,
}

/// Random incidents (off while `per_road_hour` is 0).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IncidentsSection {
    /// Incidents per road and hour of simulated time.
    pub per_road_hour: f64,
    /// Mean duration in seconds (exponentially distributed).
    pub mean_duration_s: f64,
    /// The fraction of its capacity a road keeps during one, in (0, 1].
    pub capacity_factor: f64,
}

fn d_factor() -> f64 {
    0.2
}

impl Default for IncidentsSection {
    fn default() -> Self {
        IncidentsSection {
            per_road_hour: 0.0,
            mean_duration_s: 600.0,
            capacity_factor: d_factor(),
        }
    }
}

/// One incident in slots: `from_slot` inclusive, `until_slot` exclusive.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Incident {
    pub road: RoadId,
    pub from_slot: u64,
    pub until_slot: u64,
    pub capacity_factor: f64,
}

impl Incident {
    /// Whether it holds during slot `t`.
    pub fn active_at(&self, t: u64) -> bool {
        self.from_slot <= t && t < self.until_slot
    }
}

const INCIDENT_STREAM: u64 = 0x0001_C1DE;

/// The incidents of one episode, in order of their start.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Schedule {
    incidents: Vec<Incident>,
}

impl Schedule {
    /// The episode's incidents: the scripted ones (roads unknown to `net` are skipped: the
    /// scenario checked the names when it built the network) and the random ones drawn from
    /// `seed` over `horizon_slots` slots of `slot_s` seconds.
    pub fn draw(
        net: &Network,
        scripted: &[ScriptedIncident],
        random: &IncidentsSection,
        seed: u64,
        slot_s: f64,
        horizon_slots: u64,
    ) -> Schedule {
        let to_slot = |s: f64| (s / slot_s).round().max(0.0) as u64;
        let mut incidents: Vec<Incident> = scripted
            .iter()
            .filter_map(|s| {
                let road = road_by_name(net, &s.road)?;
                let from_slot = to_slot(s.at_s);
                Some(Incident {
                    road,
                    from_slot,
                    until_slot: from_slot + to_slot(s.for_s).max(1),
                    capacity_factor: s.capacity_factor,
                })
            })
            .collect();
        if random.per_road_hour > 0.0 {
            let mut rng = Rng::new(seed, INCIDENT_STREAM);
            let rate_per_slot = random.per_road_hour / 3600.0 * slot_s;
            let mean_slots = random.mean_duration_s / slot_s;
            for r in 0..net.num_roads() {
                let mut t = 0.0;
                loop {
                    t += exponential(&mut rng, 1.0 / rate_per_slot);
                    if t >= horizon_slots as f64 {
                        break;
                    }
                    let from_slot = t as u64;
                    let len = exponential(&mut rng, mean_slots).round().max(1.0) as u64;
                    incidents.push(Incident {
                        road: RoadId::from_index(r),
                        from_slot,
                        until_slot: from_slot + len,
                        capacity_factor: random.capacity_factor,
                    });
                }
            }
        }
        incidents.sort_by_key(|i| (i.from_slot, i.road.index()));
        Schedule { incidents }
    }

    pub fn incidents(&self) -> &[Incident] {
        &self.incidents
    }

    pub fn is_empty(&self) -> bool {
        self.incidents.is_empty()
    }
}

/// An exponential draw of the given mean.
fn exponential(rng: &mut Rng, mean: f64) -> f64 {
    // 1 − u is in (0, 1]: the logarithm stays finite.
    -mean * (1.0 - rng.uniform(0.0, 1.0)).ln()
}

/// The road named `name`, if there is one.
pub fn road_by_name(net: &Network, name: &str) -> Option<RoadId> {
    (0..net.num_roads())
        .map(RoadId::from_index)
        .find(|&r| net.road_name(r) == name)
}

/// The roads' capacity factors slot by slot, as a [`Schedule`] sets them.
#[derive(Clone, Debug)]
pub struct Capacities {
    factor: Vec<f64>,
    active: Vec<Incident>,
    next: usize,
}

impl Capacities {
    /// Every road at full capacity, before the schedule's first slot.
    pub fn new(roads: usize) -> Self {
        Capacities {
            factor: vec![1.0; roads],
            active: Vec::new(),
            next: 0,
        }
    }

    /// Moves to slot `t` (slots only ever increase), pushing into `changed` every road whose
    /// factor changed.
    pub fn advance(&mut self, schedule: &Schedule, t: u64, changed: &mut Vec<RoadId>) {
        // Roads an incident started or ended on go into `changed` first; those whose factor
        // came out the same are dropped again below.
        let from = changed.len();
        let touched = changed;
        let all = schedule.incidents();
        while self.next < all.len() && all[self.next].from_slot <= t {
            let i = all[self.next];
            self.next += 1;
            if i.until_slot > t {
                self.active.push(i);
                touched.push(i.road);
            }
        }
        self.active.retain(|i| {
            let keep = i.until_slot > t;
            if !keep {
                touched.push(i.road);
            }
            keep
        });
        touched[from..].sort_unstable();
        let mut k = from;
        for n in from..touched.len() {
            let r = touched[n];
            if n > from && touched[n - 1] == r {
                continue; // one road, several incidents: once
            }
            let f = self
                .active
                .iter()
                .filter(|i| i.road == r)
                .map(|i| i.capacity_factor)
                .fold(1.0, f64::min);
            if f != self.factor[r.index()] {
                self.factor[r.index()] = f;
                touched[k] = r;
                k += 1;
            }
        }
        touched.truncate(k);
    }

    /// The fraction of its capacity road `r` has now.
    pub fn factor(&self, r: RoadId) -> f64 {
        self.factor[r.index()]
    }

    /// Whether road `r` is under an incident now.
    pub fn blocked(&self, r: RoadId) -> bool {
        self.factor[r.index()] < 1.0
    }
}

/// The BS has seen an incident once its estimate of a link of the road reaches this multiple
/// of the link's free-flow time while the incident holds (an unblocked road of the shipped
/// scenarios rarely looks like that: BPR reaches 2× at F/C ≈ 1.65).
pub const DETECT_FACTOR: f64 = crate::model::watch::SLOW_FACTOR;

/// When the BS first saw each incident of a [`Schedule`] (by [`DETECT_FACTOR`]).
#[derive(Clone, Debug, Default)]
pub struct Detections {
    at: Vec<Option<u64>>,
    started: usize,
}

/// What became of an episode's incidents by its end.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DetectionSummary {
    /// Incidents that had started.
    pub started: usize,
    /// Of those, the ones the BS saw while they held.
    pub detected: usize,
    /// Mean seconds from start to detection over the detected ones (None: none).
    pub mean_delay_s: Option<f64>,
}

impl Detections {
    pub fn new(schedule: &Schedule) -> Self {
        Detections {
            at: vec![None; schedule.incidents().len()],
            started: 0,
        }
    }

    /// At slot `t`: marks the incidents holding now that the BS was not yet seen to know of,
    /// and now does (`looks_blocked(road)`).
    pub fn check(
        &mut self,
        schedule: &Schedule,
        t: u64,
        mut looks_blocked: impl FnMut(RoadId) -> bool,
    ) {
        let all = schedule.incidents();
        while self.started < all.len() && all[self.started].from_slot <= t {
            self.started += 1;
        }
        for (i, inc) in all[..self.started].iter().enumerate() {
            if self.at[i].is_none() && inc.active_at(t) && looks_blocked(inc.road) {
                self.at[i] = Some(t);
            }
        }
    }

    pub fn summary(&self, schedule: &Schedule, slot_s: f64) -> DetectionSummary {
        let delays: Vec<f64> = schedule.incidents()[..self.started]
            .iter()
            .zip(&self.at)
            .filter_map(|(inc, at)| at.map(|t| (t - inc.from_slot) as f64 * slot_s))
            .collect();
        DetectionSummary {
            started: self.started,
            detected: delays.len(),
            mean_delay_s: (!delays.is_empty())
                .then(|| delays.iter().sum::<f64>() / delays.len() as f64),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::network::GridSpec;

    fn grid() -> Network {
        Network::grid(GridSpec::default()).unwrap()
    }

    #[test]
    fn a_scripted_incident_holds_from_its_start_slot_to_before_its_end() {
        let net = grid();
        let name = net.road_name(RoadId(3)).to_string();
        let s = [ScriptedIncident {
            road: name,
            at_s: 1.0,
            for_s: 0.5,
            capacity_factor: 0.25,
        }];
        let sched = Schedule::draw(&net, &s, &IncidentsSection::default(), 1, 0.1, 1000);
        assert_eq!(
            sched.incidents(),
            &[Incident {
                road: RoadId(3),
                from_slot: 10,
                until_slot: 15,
                capacity_factor: 0.25
            }]
        );
        let mut caps = Capacities::new(net.num_roads());
        let mut changed = Vec::new();
        let mut seen = Vec::new();
        for t in 0..20 {
            changed.clear();
            caps.advance(&sched, t, &mut changed);
            seen.push((t, caps.factor(RoadId(3)), changed.clone()));
        }
        assert_eq!(seen[9].1, 1.0);
        assert_eq!((seen[10].1, &seen[10].2), (0.25, &vec![RoadId(3)]));
        assert_eq!(seen[14].1, 0.25);
        assert_eq!((seen[15].1, &seen[15].2), (1.0, &vec![RoadId(3)]));
        assert!(seen.iter().filter(|s| !s.2.is_empty()).count() == 2);
    }

    #[test]
    fn overlapping_incidents_keep_the_lowest_factor_until_each_ends() {
        let net = grid();
        let name = net.road_name(RoadId(0)).to_string();
        let inc = |at_s, for_s, capacity_factor| ScriptedIncident {
            road: name.clone(),
            at_s,
            for_s,
            capacity_factor,
        };
        let s = [inc(0.0, 2.0, 0.5), inc(0.5, 0.5, 0.1)];
        let sched = Schedule::draw(&net, &s, &IncidentsSection::default(), 1, 0.1, 100);
        let mut caps = Capacities::new(net.num_roads());
        let mut f = Vec::new();
        for t in 0..25 {
            caps.advance(&sched, t, &mut Vec::new());
            f.push(caps.factor(RoadId(0)));
        }
        assert_eq!(
            (f[0], f[4], f[5], f[9], f[10], f[19], f[20]),
            (0.5, 0.5, 0.1, 0.1, 0.5, 0.5, 1.0)
        );
    }

    #[test]
    fn random_incidents_are_the_same_for_the_same_seed_and_about_as_many_as_the_rate_says() {
        let net = grid();
        let random = IncidentsSection {
            per_road_hour: 2.0,
            mean_duration_s: 60.0,
            capacity_factor: 0.2,
        };
        // Ten hours of 0.1 s slots.
        let draw = |seed| Schedule::draw(&net, &[], &random, seed, 0.1, 360_000);
        let (a, b, c) = (draw(7), draw(7), draw(8));
        assert_eq!(a, b);
        assert_ne!(a, c);
        let expected = 2.0 * 10.0 * net.num_roads() as f64;
        let n = a.incidents().len() as f64;
        assert!(
            (n - expected).abs() < 4.0 * expected.sqrt(),
            "{n} vs {expected}"
        );
        let mean_slots = a
            .incidents()
            .iter()
            .map(|i| (i.until_slot - i.from_slot) as f64)
            .sum::<f64>()
            / n;
        assert!((mean_slots - 600.0).abs() < 60.0, "{mean_slots}");
        assert!(a
            .incidents()
            .windows(2)
            .all(|w| w[0].from_slot <= w[1].from_slot));
    }

    #[test]
    fn an_unknown_road_is_skipped_and_no_rate_draws_nothing() {
        let net = grid();
        let s = [ScriptedIncident {
            road: "nowhere".into(),
            at_s: 0.0,
            for_s: 1.0,
            capacity_factor: 0.5,
        }];
        assert!(Schedule::draw(&net, &s, &IncidentsSection::default(), 1, 0.1, 100).is_empty());
    }

    #[test]
    fn an_incident_is_detected_at_the_first_slot_it_looks_blocked_while_it_holds() {
        let net = grid();
        let name = net.road_name(RoadId(2)).to_string();
        let inc = |at_s| ScriptedIncident {
            road: name.clone(),
            at_s,
            for_s: 1.0,
            capacity_factor: 0.1,
        };
        let sched = Schedule::draw(
            &net,
            &[inc(0.5), inc(5.0)],
            &IncidentsSection::default(),
            1,
            0.1,
            100,
        );
        let mut d = Detections::new(&sched);
        // The road looks blocked at slots 8 and 20..: the first incident (5..15) at 8, the
        // second (50..60) never (nothing looks blocked then), slots before 50 are not its.
        for t in 0..70 {
            d.check(&sched, t, |_| t == 8 || (20..30).contains(&t));
        }
        let s = d.summary(&sched, 0.1);
        assert_eq!((s.started, s.detected), (2, 1));
        let delay = s.mean_delay_s.expect("one detected");
        assert!((delay - 0.3).abs() < 1e-9, "{delay}");
    }
}
