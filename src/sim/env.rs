//! The discrete-time environment: `reset(seed)` and `step(&Action)`.
//!
//! One step is one radio slot. Within slot t, in this order:
//! 1. the policy has seen the [`Observation`] of slot t (BS knowledge: reports up to slot t−1);
//! 2. next hops are applied: each waiting CV told to go enters its link at offset 0 (a waiting CV
//!    with no next hop keeps waiting);
//! 3. mobility: every CV on a link moves `min(cruise, v_ff)·slot_s / (1 + α(F/C)^β)` metres under
//!    the true flow at the start of the move; a CV reaching the end of its link stands at the
//!    intersection (the remainder of the slot is not carried over) and either arrives (its
//!    destination: it leaves the cell) or waits for a next hop in slot t+1;
//! 4. every granted CV still in the cell reports its position at the end of the slot; its AoI is
//!    0 at slot t+1 (eq. 1);
//! 5. the reward is computed from the truth at t+1: `−w·mean_l T_l/τ_T − w′·mean_roads A_l/τ_A`.
//!
//! 6. with continuous demand ([`super::demand`]), the CVs entering at t+1 stand at their
//!    origins, their ids reusing those of CVs that have left.
//!
//! The episode ends when every CV has arrived (and no more may enter) or after `max_steps`.
//! Same seed → same trajectory.

use super::demand::{Demand, Entry};
use super::incidents::{Capacities, Detections, Schedule, DETECT_FACTOR};
use super::journey::{Arrival, Journey};
use super::metrics::{EpisodeMetrics, IncidentMetrics, MetricsAccumulator, TraceRow};
use super::scenario::Scenario;
use super::trips::TripTable;
use crate::model::radio::GrantChecker;
use crate::model::rng::Rng;
use crate::model::{Bpr, BsView, GrantError, IntersectionId, LinkId, Network, Position, VehicleId};
use crate::policy::{Action, Decision, Observation, Truth};
use std::sync::Arc;
use thiserror::Error;

/// An action the environment refuses; the state is unchanged when this is returned.
#[derive(Debug, Error, PartialEq)]
pub enum ActionError {
    #[error("invalid RB grants: {0}")]
    Grant(#[from] GrantError),
    #[error("vehicle {0} is not waiting at an intersection, so it cannot take a next hop")]
    NotWaiting(VehicleId),
    #[error("vehicle {vehicle} is at intersection {at}; {next} is not adjacent")]
    NotAdjacent {
        vehicle: VehicleId,
        at: IntersectionId,
        next: IntersectionId,
    },
    #[error("vehicle {vehicle} came from {from} to {at}; the turn on to {next} is banned")]
    BannedTurn {
        vehicle: VehicleId,
        from: IntersectionId,
        at: IntersectionId,
        next: IntersectionId,
    },
    #[error("vehicle {0} was given two next hops in one slot")]
    DuplicateHop(VehicleId),
    #[error("the episode is over; call reset")]
    Done,
}

#[derive(Clone, Debug)]
struct TrueVehicle {
    pos: Position,
    /// The link it last arrived by (None until it has driven one): its turns.
    came: Option<LinkId>,
    destination: IntersectionId,
    cruise_mps: f64,
    entered: u64,
    active: bool,
    /// It has reported at least once (its AoI counts toward the max from then on).
    reported: bool,
    /// Journeys this id has begun before the current one (continuous demand reuses ids).
    journey: u32,
    /// The current journey's record (for tripinfo).
    log: Journey,
}

/// Per-step diagnostics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepInfo {
    /// The slot the environment is now at (t+1).
    pub slot: u64,
    pub arrived_now: usize,
    pub active: usize,
    pub waiting: usize,
    pub mean_aoi_slots: f64,
    pub mean_road_travel_time_s: f64,
    pub mean_road_aoi_slots: f64,
    /// The AoI part of the step's reward, `−w′·mean_roads A_l/τ_A` (so the travel-time part
    /// is `reward − reward_aoi`): what a learner that credits the two parts to different
    /// outputs needs (the SAC route critic, docs/TRAINING.md).
    pub reward_aoi: f64,
}

/// The result of one step; `observation` is that of the next slot.
pub struct StepResult<'a> {
    pub observation: Observation<'a>,
    pub reward: f64,
    pub done: bool,
    pub info: StepInfo,
}

const FLEET_STREAM: u64 = 0x000F_1EE7;

/// The simulator.
pub struct Environment {
    scenario: Scenario,
    net: Arc<Network>,
    bpr: Bpr,
    slot_s: f64,
    scales: super::scenario::RewardScales,
    link_vff: Vec<f64>,
    seed: u64,
    veh: Vec<TrueVehicle>,
    moving: Vec<u32>,
    link_flow: Vec<u32>,
    link_factor: Vec<f64>,
    link_tt: Vec<f64>,
    dirty: Vec<u32>,
    is_dirty: Vec<bool>,
    tt_sum: f64,
    on_link: i64,
    on_link_since_sum: i64,
    bs: BsView,
    decisions: Vec<Decision>,
    checker: GrantChecker,
    hop_stamp: Vec<u64>,
    stamp: u64,
    incidents: Schedule,
    capacities: Capacities,
    detections: Detections,
    changed_roads: Vec<crate::model::RoadId>,
    demand: Demand,
    /// The scenario's trip file, resolved on the network (empty without one).
    trips: Arc<TripTable>,
    entries: Vec<Entry>,
    /// The journeys that ended in the last step.
    arrivals: Vec<Arrival>,
    /// Ids of CVs that have left, for entering CVs to reuse (continuous demand only).
    free: Vec<u32>,
    /// CVs in the episode so far: the fleet plus every entry.
    vehicles_total: usize,
    metrics: MetricsAccumulator,
    trace: bool,
    expose_truth: bool,
    done: bool,
}

impl Environment {
    /// Builds the environment and resets it with the scenario's seed.
    pub fn new(scenario: Scenario) -> Result<Self, super::scenario::ScenarioError> {
        let net = Arc::new(scenario.build_network()?);
        if net.num_intersections() < 2 {
            return Err(super::scenario::ScenarioError::TooFewIntersections {
                vehicles: scenario.fleet.vehicles,
            });
        }
        let trips = Arc::new(scenario.load_trips(&net)?);
        Ok(Self::with_network(scenario, net, trips))
    }

    /// Builds the environment on an already-built network and trip table.
    fn with_network(scenario: Scenario, net: Arc<Network>, trips: Arc<TripTable>) -> Self {
        let links = net.num_links();
        let mut env = Environment {
            bpr: scenario.bpr(),
            slot_s: scenario.slot_s(),
            scales: scenario.reward_scales(&net),
            link_vff: net
                .links()
                .iter()
                .map(|l| l.length_m / l.free_flow_s)
                .collect(),
            seed: scenario.seed,
            veh: Vec::new(),
            moving: Vec::new(),
            link_flow: vec![0; links],
            link_factor: vec![1.0; links],
            link_tt: net.links().iter().map(|l| l.free_flow_s).collect(),
            dirty: Vec::new(),
            is_dirty: vec![false; links],
            tt_sum: 0.0,
            on_link: 0,
            on_link_since_sum: 0,
            bs: BsView::new(&net, scenario.bs_config(scenario.seed)),
            decisions: Vec::new(),
            checker: GrantChecker::default(),
            hop_stamp: Vec::new(),
            stamp: 0,
            incidents: Schedule::default(),
            capacities: Capacities::new(net.num_roads()),
            detections: Detections::default(),
            changed_roads: Vec::new(),
            demand: Demand::new(&scenario.demand, 0, 1.0, 0, (1.0, 1.0), trips.clone()),
            trips,
            entries: Vec::new(),
            arrivals: Vec::new(),
            free: Vec::new(),
            vehicles_total: 0,
            metrics: MetricsAccumulator::new(net.num_roads(), false),
            trace: false,
            expose_truth: false,
            done: false,
            net,
            scenario,
        };
        env.reset(env.seed);
        env
    }

    /// Keep a per-slot trace in the metrics (off by default).
    pub fn set_trace(&mut self, on: bool) {
        self.trace = on;
        self.metrics.trace = on.then(Vec::new);
    }

    /// Put the true link travel times in observations (for the `oracle` reference router).
    pub fn set_expose_truth(&mut self, on: bool) {
        self.expose_truth = on;
    }

    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }
    pub fn network(&self) -> &Arc<Network> {
        &self.net
    }
    pub fn bs(&self) -> &BsView {
        &self.bs
    }
    pub fn seed(&self) -> u64 {
        self.seed
    }
    pub fn is_done(&self) -> bool {
        self.done
    }
    pub fn slot(&self) -> u64 {
        self.bs.slot()
    }

    /// Starts a new episode: a fresh fleet drawn from `seed` standing at their origins.
    pub fn reset(&mut self, seed: u64) -> Observation<'_> {
        self.seed = seed;
        let mut rng = Rng::new(seed, FLEET_STREAM);
        let m = self.net.num_intersections();
        let f = &self.scenario.fleet;
        self.bs = BsView::new(&self.net, self.scenario.bs_config(seed));
        self.veh.clear();
        self.decisions.clear();
        for _ in 0..f.vehicles {
            let origin = IntersectionId::from_index(rng.below(m));
            let mut dest = rng.below(m - 1);
            if dest >= origin.index() {
                dest += 1;
            }
            let destination = IntersectionId::from_index(dest);
            let cruise_mps = rng.uniform(f.speed_min_mps, f.speed_max_mps);
            let v = self.bs.attach(origin, destination, f.initial_aoi_slots);
            self.veh.push(TrueVehicle {
                pos: Position::At(origin),
                came: None,
                destination,
                cruise_mps,
                entered: 0,
                active: true,
                reported: false,
                journey: 0,
                log: Journey::new(0, None),
            });
            self.decisions.push(Decision {
                vehicle: v,
                at: origin,
                destination,
                came: None,
            });
        }
        self.moving.clear();
        self.link_flow.iter_mut().for_each(|x| *x = 0);
        for (i, l) in self.net.links().iter().enumerate() {
            self.link_factor[i] = 1.0;
            self.link_tt[i] = l.free_flow_s;
        }
        self.tt_sum = self.link_tt.iter().sum();
        self.on_link = 0;
        self.on_link_since_sum = 0;
        self.hop_stamp = vec![0; f.vehicles];
        self.metrics = MetricsAccumulator::new(self.net.num_roads(), self.trace);
        let sc = &self.scenario;
        self.incidents = Schedule::draw(
            &self.net,
            &sc.incident,
            &sc.incidents,
            seed,
            self.slot_s,
            sc.max_steps,
        );
        self.capacities = Capacities::new(self.net.num_roads());
        self.detections = Detections::new(&self.incidents);
        self.demand = Demand::new(
            &sc.demand,
            seed,
            self.slot_s,
            m,
            (f.speed_min_mps, f.speed_max_mps),
            self.trips.clone(),
        );
        self.free.clear();
        self.arrivals.clear();
        self.vehicles_total = f.vehicles;
        if !self.trips.is_empty() {
            // A trip file's trips may depart at 0 s: they stand at their origins from the start.
            self.enter(0);
        }
        self.done = false;
        self.observation()
    }

    /// The observation of the current slot.
    pub fn observation(&self) -> Observation<'_> {
        Observation {
            network: &self.net,
            bs: &self.bs,
            rbs: self.scenario.radio.rbs,
            decisions: &self.decisions,
            truth: self.expose_truth.then_some(Truth {
                link_travel_time_s: &self.link_tt,
            }),
            estimates: None,
        }
    }

    fn validate(&mut self, action: &Action) -> Result<(), ActionError> {
        if self.done {
            return Err(ActionError::Done);
        }
        let veh = &self.veh;
        self.checker
            .check(&action.grants, self.scenario.radio.rbs, veh.len(), |v| {
                veh[v.index()].active
            })?;
        self.stamp += 1;
        for h in &action.next_hops {
            let i = h.vehicle.index();
            let (at, came) = match veh.get(i) {
                Some(TrueVehicle {
                    pos: Position::At(at),
                    active: true,
                    came,
                    ..
                }) => (*at, *came),
                _ => return Err(ActionError::NotWaiting(h.vehicle)),
            };
            let Some(l) = self.net.link_between(at, h.next) else {
                return Err(ActionError::NotAdjacent {
                    vehicle: h.vehicle,
                    at,
                    next: h.next,
                });
            };
            if let Some(c) = came.filter(|&c| !self.net.turn_allowed(c, l)) {
                return Err(ActionError::BannedTurn {
                    vehicle: h.vehicle,
                    from: self.net.link(c).from,
                    at,
                    next: h.next,
                });
            }
            if std::mem::replace(&mut self.hop_stamp[i], self.stamp) == self.stamp {
                return Err(ActionError::DuplicateHop(h.vehicle));
            }
        }
        Ok(())
    }

    fn set_flow(&mut self, l: LinkId, delta: i32) {
        let i = l.index();
        self.link_flow[i] = (self.link_flow[i] as i32 + delta) as u32;
        if !self.is_dirty[i] {
            self.is_dirty[i] = true;
            self.dirty.push(l.0);
        }
    }

    fn flush_flows(&mut self) {
        if self.dirty.is_empty() {
            return;
        }
        for &l in &self.dirty {
            let i = l as usize;
            let link = self.net.link(LinkId(l));
            let capacity = link.capacity * self.capacities.factor(self.net.road_of(LinkId(l)));
            self.link_factor[i] = self.bpr.factor(self.link_flow[i] as f64, capacity);
            self.link_tt[i] = link.free_flow_s * self.link_factor[i];
            self.is_dirty[i] = false;
        }
        self.dirty.clear();
        self.tt_sum = self.link_tt.iter().sum();
    }

    /// Advances one slot. On an invalid action nothing changes and the error names the problem.
    pub fn step(&mut self, action: &Action) -> Result<StepResult<'_>, ActionError> {
        self.validate(action)?;
        let t = self.bs.slot();
        let slot_s = self.slot_s;
        let aoi_before = self.bs.mean_aoi_slots();
        let active_before = self.bs.active_count();
        self.arrivals.clear();

        // Incidents starting or ending at t change the truth at once (the BS is not told).
        if !self.incidents.is_empty() {
            let mut changed = std::mem::take(&mut self.changed_roads);
            changed.clear();
            self.capacities.advance(&self.incidents, t, &mut changed);
            for r in &changed {
                let net = Arc::clone(&self.net);
                for &l in net.road_links(*r) {
                    self.set_flow(l, 0);
                }
            }
            self.changed_roads = changed;
        }

        // 2. next hops.
        for h in &action.next_hops {
            let v = h.vehicle;
            let Position::At(at) = self.veh[v.index()].pos else {
                unreachable!("validated")
            };
            let l = self.net.link_between(at, h.next).expect("validated");
            let tv = &mut self.veh[v.index()];
            let came = tv.came;
            tv.pos = Position::On {
                link: l,
                offset_m: 0.0,
            };
            let ideal_mps = tv.cruise_mps.min(self.link_vff[l.index()]);
            let link = self.net.link(l);
            tv.log.hop(t, l, link.length_m, link.free_flow_s, ideal_mps);
            tv.entered = t;
            self.moving.push(v.0);
            self.on_link += 1;
            self.on_link_since_sum += self.bs.vehicle(v).since;
            self.bs.set_next_hop(&self.net, v, came, l);
            self.set_flow(l, 1);
            if self.capacities.blocked(self.net.road_of(l)) {
                self.metrics.incident_entry();
            }
        }
        self.decisions
            .retain(|d| self.veh[d.vehicle.index()].pos == Position::At(d.at));
        self.flush_flows();

        // 3. mobility.
        let mut arrived_now = 0;
        let mut k = 0;
        while k < self.moving.len() {
            let vi = self.moving[k] as usize;
            let Position::On { link, offset_m } = self.veh[vi].pos else {
                unreachable!("moving")
            };
            let li = link.index();
            let speed = self.veh[vi].cruise_mps.min(self.link_vff[li]) / self.link_factor[li];
            let offset = offset_m + speed * slot_s;
            let l = self.net.link(link);
            if offset < l.length_m {
                self.veh[vi].pos = Position::On {
                    link,
                    offset_m: offset,
                };
                k += 1;
                continue;
            }
            self.moving.swap_remove(k);
            let to = l.to;
            self.set_flow(link, -1);
            self.on_link -= 1;
            let v = VehicleId::from_index(vi);
            self.on_link_since_sum -= self.bs.vehicle(v).since;
            self.metrics.traversal(
                self.net.road_of(link).index(),
                (t + 1 - self.veh[vi].entered) as f64 * slot_s,
            );
            let tv = &mut self.veh[vi];
            tv.pos = Position::At(to);
            tv.came = Some(link);
            tv.log.stand(t + 1);
            if to == tv.destination {
                tv.active = false;
                if tv.reported {
                    // Its AoI peaks here, at this slot's start (the max's last chance).
                    self.metrics.max_aoi(self.bs.aoi(v));
                }
                let tv = &self.veh[vi];
                let dep = tv.log.departed.unwrap_or(0);
                self.metrics.arrival((t + 1 - dep) as f64 * slot_s);
                self.arrivals.push(Arrival {
                    vehicle: v,
                    journey_no: tv.journey,
                    arrived: t + 1,
                    arrival_speed_mps: speed,
                    cruise_mps: tv.cruise_mps,
                    journey: tv.log,
                });
                self.bs.detach(v);
                if self.demand.open_at(t + 1) {
                    self.free.push(vi as u32);
                }
                arrived_now += 1;
            } else {
                self.decisions.push(Decision {
                    vehicle: v,
                    at: to,
                    destination: tv.destination,
                    came: Some(link),
                });
            }
        }
        self.flush_flows();

        // 4. reports on granted RBs.
        for g in &action.grants {
            let v = g.vehicle;
            let tv = &mut self.veh[v.index()];
            if !tv.active {
                continue;
            }
            // An AoI peaks just before a report: the max is taken there (O(N) a slot, not
            // O(V)), at arrivals, and for the CVs still out when the metrics are read.
            if std::mem::replace(&mut tv.reported, true) {
                self.metrics.max_aoi(self.bs.aoi(v));
            }
            let tv = &self.veh[v.index()];
            let old = self.bs.vehicle(v).since;
            self.bs.report(v, tv.pos);
            if matches!(tv.pos, Position::On { .. }) {
                self.on_link_since_sum += self.bs.vehicle(v).since - old;
            }
        }
        self.bs.advance();
        if !self.incidents.is_empty() {
            // What the BS makes of its reports so far, against the incidents holding at t.
            let (net, bs) = (&self.net, &self.bs);
            self.detections.check(&self.incidents, t, |r| {
                net.road_links(r).iter().any(|&l| {
                    bs.estimate(net, l).travel_time_s >= DETECT_FACTOR * net.link(l).free_flow_s
                })
            });
        }

        // 6. entries at t+1.
        if self.demand.open_at(t + 1) {
            self.enter(t + 1);
        }

        // 5. reward from the truth at t+1.
        let t1 = self.bs.slot() as i64;
        let mean_tt = self.tt_sum / self.net.num_links() as f64;
        let mean_road_aoi =
            (self.on_link * t1 - self.on_link_since_sum) as f64 / self.net.num_roads() as f64;
        let r = &self.scenario.reward;
        let reward_aoi = -r.w_aoi * mean_road_aoi / self.scales.aoi_slots;
        let reward = -r.w * mean_tt / self.scales.time_s + reward_aoi;

        self.metrics.step(
            aoi_before,
            active_before,
            reward,
            action.grants.len(),
            self.scenario.radio.rbs,
        );
        let active = self.bs.active_count();
        let arrived = self.metrics.arrived();
        if let Some(tr) = self.metrics.trace.as_mut() {
            tr.push(TraceRow {
                slot: t,
                time_s: t as f64 * slot_s,
                active: active_before,
                arrived,
                // Undefined (NaN, skipped by plots) once no CV is left.
                mean_aoi_slots: if active_before > 0 {
                    aoi_before
                } else {
                    f64::NAN
                },
                mean_road_travel_time_s: mean_tt,
                mean_road_aoi_slots: mean_road_aoi,
                rbs_granted: action.grants.len(),
                reward,
            });
        }
        self.done = (active == 0 && !self.demand.open_at(self.bs.slot()))
            || self.bs.slot() >= self.scenario.max_steps;
        let info = StepInfo {
            slot: self.bs.slot(),
            arrived_now,
            active,
            waiting: self.decisions.len(),
            mean_aoi_slots: self.bs.mean_aoi_slots(),
            mean_road_travel_time_s: mean_tt,
            mean_road_aoi_slots: mean_road_aoi,
            reward_aoi,
        };
        Ok(StepResult {
            observation: self.observation(),
            reward,
            done: self.done,
            info,
        })
    }

    /// Lets in the CVs of continuous demand entering at slot `t` (the BS's current slot).
    fn enter(&mut self, t: u64) {
        let mut entries = std::mem::take(&mut self.entries);
        entries.clear();
        self.demand.draw(t, &mut entries);
        let a0 = self.scenario.fleet.initial_aoi_slots;
        for e in &entries {
            let mut fresh = TrueVehicle {
                pos: Position::At(e.origin),
                came: None,
                destination: e.destination,
                cruise_mps: e.cruise_mps,
                entered: t,
                active: true,
                reported: false,
                journey: 0,
                log: Journey::new(t, e.trip),
            };
            let v = match self.free.pop() {
                Some(i) => {
                    let v = VehicleId(i);
                    let reused = self.bs.reattach(v, e.origin, e.destination, a0);
                    debug_assert!(reused, "a freed id is inactive");
                    fresh.journey = self.veh[v.index()].journey + 1;
                    self.veh[v.index()] = fresh;
                    v
                }
                None => {
                    let v = self.bs.attach(e.origin, e.destination, a0);
                    self.veh.push(fresh);
                    self.hop_stamp.push(0);
                    v
                }
            };
            self.decisions.push(Decision {
                vehicle: v,
                at: e.origin,
                destination: e.destination,
                came: None,
            });
        }
        self.vehicles_total += entries.len();
        self.entries = entries;
    }

    /// The episode's metrics so far.
    pub fn metrics(&self) -> EpisodeMetrics {
        let mut m = self.metrics.summarize(
            self.vehicles_total,
            self.scenario.slot_ms,
            self.scenario.aoi_bound_slots(),
        );
        // The CVs still out: their AoI at the last slot's start, one less than now.
        let bs = &self.bs;
        let tail = (self.veh.iter().enumerate())
            .filter(|(_, v)| v.active && v.reported)
            .map(|(i, _)| bs.aoi(VehicleId::from_index(i)).saturating_sub(1))
            .max()
            .unwrap_or(0);
        m.max_aoi_slots = m.max_aoi_slots.max(tail);
        if !self.incidents.is_empty() {
            let d = self.detections.summary(&self.incidents, self.slot_s);
            m.incidents = Some(IncidentMetrics {
                incidents: self.incidents.incidents().len(),
                incident_entries: self.metrics.incident_entries(),
                incidents_started: d.started,
                incidents_detected: d.detected,
                mean_detection_delay_s: d.mean_delay_s,
            });
        }
        m
    }

    /// Per-road realised travel times so far (None where never traversed).
    pub fn road_travel_times_s(&self) -> Vec<Option<f64>> {
        self.metrics.road_travel_times_s()
    }

    /// Per-road traversals so far (both directions), beside [`Self::road_travel_times_s`].
    pub fn road_traversals(&self) -> &[u64] {
        self.metrics.road_traversals()
    }

    /// The per-slot trace, if enabled.
    pub fn trace(&self) -> Option<&[TraceRow]> {
        self.metrics.trace.as_deref()
    }

    /// True positions of all CVs (for tests and invariant checks).
    pub fn true_positions(&self) -> impl Iterator<Item = (VehicleId, Position, bool)> + '_ {
        self.veh
            .iter()
            .enumerate()
            .map(|(i, v)| (VehicleId::from_index(i), v.pos, v.active))
    }

    /// A CV's true speed now (m/s): on a link, its cruise speed capped at the link's free-flow
    /// speed and slowed by the link's congestion factor, exactly the step's mobility rule; 0
    /// at an intersection. What floating car data reports ([`super::fcd`]).
    pub fn true_speed_mps(&self, v: VehicleId) -> f64 {
        let tv = &self.veh[v.index()];
        match tv.pos {
            Position::On { link, .. } => {
                let li = link.index();
                tv.cruise_mps.min(self.link_vff[li]) / self.link_factor[li]
            }
            Position::At(_) => 0.0,
        }
    }

    /// The name of CV `v`'s current journey in FCD and tripinfo: its trip's id when it drives
    /// one of the trip file's trips, else `cv{i}` for its first journey and `cv{i}.{k}` after
    /// k earlier ones (under continuous demand an id serves several journeys; SUMO's own ids
    /// for repeated flows are `flow.k`).
    pub fn journey_name(&self, v: VehicleId) -> String {
        let tv = &self.veh[v.index()];
        super::journey::name(&self.trips, v, tv.log.trip, tv.journey)
    }

    /// The journeys that ended at their destinations in the last step (empty after reset).
    pub fn arrivals(&self) -> &[Arrival] {
        &self.arrivals
    }

    /// The scenario's trip file, resolved on the network (empty without one).
    pub fn trips(&self) -> &TripTable {
        &self.trips
    }

    /// The episode's incidents (drawn at reset).
    pub fn incidents(&self) -> &Schedule {
        &self.incidents
    }

    /// True flow on each link.
    pub fn true_flows(&self) -> &[u32] {
        &self.link_flow
    }
}
