//! What the base station knows: the last report of every CV, its AoI, and its link estimates.
//!
//! The BS never sees the truth. [`BsView`] is fed by reports — from the simulator's granted
//! CVs, or from real vehicles through the server — and answers every question a policy may ask:
//! a CV's AoI and last reported position, the flow F̂ it believes is on each link (stale CVs
//! counted where they last reported), and Ĉ, T̂ and the link AoI via the scenario's
//! [`Estimator`]. All per-link aggregates are maintained incrementally in O(1) per report.

use super::aoi;
use super::ids::{IntersectionId, LinkId, VehicleId};
use super::network::Network;
use super::rng::counter_normal;
use super::traffic::{Bpr, EstimateInput, Estimator, LinkEstimate};

/// Where a CV is (or was, in a report).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Position {
    /// Standing at an intersection (at its origin, or waiting for a next hop).
    At(IntersectionId),
    /// On a link, `offset_m` metres from its start.
    On { link: LinkId, offset_m: f64 },
}

/// The BS's record of one CV.
#[derive(Clone, Debug, PartialEq)]
pub struct BsVehicle {
    pub origin: IntersectionId,
    pub destination: IntersectionId,
    /// Last reported position.
    pub reported: Position,
    /// AoI counts from this slot (see [`aoi`]).
    pub since: i64,
    /// Still in the cell (not arrived or detached).
    pub active: bool,
    /// The next intersection the BS last told this CV to take.
    pub next_hop: Option<IntersectionId>,
    /// The link of that hop.
    pub hop_link: Option<LinkId>,
    /// The link it had arrived by when it was told that hop (its turns then).
    pub hop_came: Option<LinkId>,
    /// The slot that hop was told in.
    pub hop_slot: u64,
}

impl BsVehicle {
    /// The link this CV arrived at `at` by, as far as the BS knows: of its last report on a
    /// link into `at` and the last hop it was told, the later one (a vehicle need not drive the
    /// hop it was told — a SUMO vehicle whose answer came too late took SUMO's way — and its
    /// own report then says how it came); if that hop leaves `at` (it asks again before driving
    /// it), what it had arrived by then; `None` (it may take any out-link) otherwise — at its
    /// origin, or after a handover or resume that placed it at an intersection.
    pub fn came_into(&self, net: &Network, at: IntersectionId) -> Option<LinkId> {
        let reported = match self.reported {
            Position::On { link, .. } if net.link(link).to == at => Some(link),
            _ => None,
        };
        // A report in slot t counts from t + 1 (`aoi::since_after_grant`): later than a hop
        // told in slot t or before.
        let report_is_later = self.since > self.hop_slot as i64;
        match (reported, self.hop_link) {
            (Some(l), None) => Some(l),
            (Some(l), Some(_)) if report_is_later => Some(l),
            (_, Some(h)) if net.link(h).to == at => Some(h),
            (_, Some(h)) if net.link(h).from == at => self.hop_came,
            (r, _) => r,
        }
    }
}

/// Static parameters of the BS estimator.
#[derive(Clone, Copy, Debug)]
pub struct BsConfig {
    pub estimator: Estimator,
    pub bpr: Bpr,
    pub slot_s: f64,
    /// Keys the per-(link, slot) capacity noise.
    pub noise_seed: u64,
    /// The probe estimator blended over the BPR one (`super::probe`); None: BPR alone.
    pub probe: Option<super::probe::ProbeConfig>,
}

/// The BS's knowledge of the cell at the current slot.
#[derive(Clone, Debug)]
pub struct BsView {
    cfg: BsConfig,
    slot: u64,
    vehicles: Vec<BsVehicle>,
    link_flow: Vec<u32>,
    link_since_sum: Vec<i64>,
    on_links: u64,
    on_links_since_sum: i64,
    active: u64,
    active_since_sum: i64,
    num_roads: usize,
    /// CVs that reported in the current slot. Their `since` is t + 1 (age 0 from the next
    /// slot, eq. 1), so the raw sums `count·t − Σ since` count them as −1 until `advance`;
    /// these counters add that back, so mid-slot queries (the server's) see age 0.
    fresh_active: u64,
    fresh_on_links: u64,
    link_fresh: Vec<u32>,
    fresh_links: Vec<u32>,
    probe: Option<super::probe::ProbeState>,
}

const NOISE_STREAM: u64 = 0x00C0_FFEE;

impl BsView {
    /// An empty cell over `network` at slot 0.
    pub fn new(network: &Network, cfg: BsConfig) -> Self {
        BsView {
            cfg,
            slot: 0,
            vehicles: Vec::new(),
            link_flow: vec![0; network.num_links()],
            link_since_sum: vec![0; network.num_links()],
            on_links: 0,
            on_links_since_sum: 0,
            active: 0,
            active_since_sum: 0,
            num_roads: network.num_roads(),
            fresh_active: 0,
            fresh_on_links: 0,
            link_fresh: vec![0; network.num_links()],
            fresh_links: Vec::new(),
            probe: cfg
                .probe
                .map(|p| super::probe::ProbeState::new(p, cfg.slot_s, network.num_links())),
        }
    }

    pub fn config(&self) -> &BsConfig {
        &self.cfg
    }
    /// The current slot t.
    pub fn slot(&self) -> u64 {
        self.slot
    }
    /// Every CV ever attached, by id (inactive ones included).
    pub fn vehicles(&self) -> &[BsVehicle] {
        &self.vehicles
    }
    pub fn vehicle(&self, v: VehicleId) -> &BsVehicle {
        &self.vehicles[v.index()]
    }
    /// CVs still in the cell.
    pub fn active_count(&self) -> usize {
        self.active as usize
    }

    /// Registers a CV standing at `origin` with initial AoI `a0` slots; returns its id.
    pub fn attach(
        &mut self,
        origin: IntersectionId,
        destination: IntersectionId,
        a0: u64,
    ) -> VehicleId {
        let v = self.enter(origin, destination, a0);
        self.vehicles.push(v);
        let id = VehicleId::from_index(self.vehicles.len() - 1);
        if let Some(p) = &mut self.probe {
            p.forget(id);
        }
        id
    }

    /// Registers a CV like [`BsView::attach`] but in the record of `v`, a CV that has left
    /// (so a long-running server's tables do not grow with every trip ever made). Returns
    /// false, changing nothing, when `v` is still active or unknown.
    pub fn reattach(
        &mut self,
        v: VehicleId,
        origin: IntersectionId,
        destination: IntersectionId,
        a0: u64,
    ) -> bool {
        if self.vehicles.get(v.index()).is_none_or(|x| x.active) {
            return false;
        }
        self.vehicles[v.index()] = self.enter(origin, destination, a0);
        if let Some(p) = &mut self.probe {
            p.forget(v);
        }
        true
    }

    /// A new CV's record at `origin` with initial AoI `a0`, counted as active.
    fn enter(&mut self, origin: IntersectionId, destination: IntersectionId, a0: u64) -> BsVehicle {
        let since = aoi::since_initial(self.slot, a0);
        self.active += 1;
        self.active_since_sum += since;
        BsVehicle {
            origin,
            destination,
            reported: Position::At(origin),
            since,
            active: true,
            next_hop: None,
            hop_link: None,
            hop_came: None,
            hop_slot: 0,
        }
    }

    /// Removes a CV from the cell (arrival or detach); a no-op if already gone.
    pub fn detach(&mut self, v: VehicleId) {
        let veh = &self.vehicles[v.index()];
        if !veh.active {
            return;
        }
        let (since, pos) = (veh.since, veh.reported);
        self.unplace(pos, since);
        if self.is_fresh(since) {
            self.fresh_active -= 1;
        }
        self.active -= 1;
        self.active_since_sum -= since;
        self.vehicles[v.index()].active = false;
    }

    /// A report from `v` received in the current slot: its position becomes `pos` and its AoI
    /// is 0 from the next slot on (eq. 1). Reports from inactive CVs are ignored.
    pub fn report(&mut self, v: VehicleId, pos: Position) {
        let veh = &self.vehicles[v.index()];
        if !veh.active {
            return;
        }
        let (old_since, old_pos) = (veh.since, veh.reported);
        let since = aoi::since_after_grant(self.slot);
        self.unplace(old_pos, old_since);
        self.place(pos, since);
        if !self.is_fresh(old_since) {
            self.fresh_active += 1;
        }
        self.active_since_sum += since - old_since;
        let veh = &mut self.vehicles[v.index()];
        veh.since = since;
        veh.reported = pos;
        if let Some(p) = &mut self.probe {
            p.report(v, pos, self.slot);
        }
    }

    /// Places `v` at `pos` with AoI `a` slots (not a report: a CV handed over from another
    /// cell keeps the age of what is known of it). Ignored for inactive CVs.
    pub fn place_aged(&mut self, v: VehicleId, pos: Position, a: u64) {
        let veh = &self.vehicles[v.index()];
        if !veh.active {
            return;
        }
        let (old_since, old_pos) = (veh.since, veh.reported);
        let since = aoi::since_initial(self.slot, a);
        let (was, is) = (self.is_fresh(old_since), self.is_fresh(since));
        self.unplace(old_pos, old_since);
        self.place(pos, since);
        match (was, is) {
            (true, false) => self.fresh_active -= 1,
            (false, true) => self.fresh_active += 1,
            _ => {}
        }
        self.active_since_sum += since - old_since;
        let veh = &mut self.vehicles[v.index()];
        veh.since = since;
        veh.reported = pos;
        if let Some(p) = &mut self.probe {
            p.forget(v); // what another cell saw of it is not a report here
        }
    }

    /// Records the next hop (a link out of where `v` stands, which it had arrived at by
    /// `came`) the BS told `v`.
    pub fn set_next_hop(&mut self, net: &Network, v: VehicleId, came: Option<LinkId>, l: LinkId) {
        let veh = &mut self.vehicles[v.index()];
        veh.next_hop = Some(net.link(l).to);
        veh.hop_link = Some(l);
        veh.hop_came = came;
        veh.hop_slot = self.slot;
    }

    /// Whether a CV whose age counts from `since` reported in the current slot.
    #[inline]
    fn is_fresh(&self, since: i64) -> bool {
        since == aoi::since_after_grant(self.slot)
    }

    fn place(&mut self, pos: Position, since: i64) {
        if let Position::On { link, .. } = pos {
            let i = link.index();
            self.link_flow[i] += 1;
            self.link_since_sum[i] += since;
            self.on_links += 1;
            self.on_links_since_sum += since;
            if self.is_fresh(since) {
                if self.link_fresh[i] == 0 {
                    self.fresh_links.push(link.0);
                }
                self.link_fresh[i] += 1;
                self.fresh_on_links += 1;
            }
        }
    }

    fn unplace(&mut self, pos: Position, since: i64) {
        if let Position::On { link, .. } = pos {
            let i = link.index();
            self.link_flow[i] -= 1;
            self.link_since_sum[i] -= since;
            self.on_links -= 1;
            self.on_links_since_sum -= since;
            if self.is_fresh(since) {
                self.link_fresh[i] -= 1;
                self.fresh_on_links -= 1;
            }
        }
    }

    /// Moves the clock to the next slot.
    pub fn advance(&mut self) {
        self.slot += 1;
        for &l in &self.fresh_links {
            self.link_fresh[l as usize] = 0;
        }
        self.fresh_links.clear();
        self.fresh_active = 0;
        self.fresh_on_links = 0;
    }

    /// A CV's AoI in slots.
    #[inline]
    pub fn aoi(&self, v: VehicleId) -> u64 {
        aoi::age(self.slot, self.vehicles[v.index()].since)
    }

    /// Mean AoI over active CVs, in slots (0 when none).
    pub fn mean_aoi_slots(&self) -> f64 {
        if self.active == 0 {
            return 0.0;
        }
        (self.active as i64 * self.slot as i64 - self.active_since_sum + self.fresh_active as i64)
            as f64
            / self.active as f64
    }

    /// F̂ of a link.
    #[inline]
    pub fn flow(&self, l: LinkId) -> u32 {
        self.link_flow[l.index()]
    }

    /// The link AoI the BS sees: Σ AoI of the CVs it places on `l` (eq. 2, slots).
    #[inline]
    pub fn link_aoi_slots(&self, l: LinkId) -> f64 {
        let i = l.index();
        (self.link_flow[i] as i64 * self.slot as i64 - self.link_since_sum[i]
            + self.link_fresh[i] as i64) as f64
    }

    /// Mean over roads of the BS's road AoI, in slots.
    pub fn mean_road_aoi_slots(&self) -> f64 {
        let total = self.on_links as i64 * self.slot as i64 - self.on_links_since_sum
            + self.fresh_on_links as i64;
        total as f64 / self.num_roads.max(1) as f64
    }

    /// The BS's estimate of link `l` at the current slot.
    pub fn estimate(&self, network: &Network, l: LinkId) -> LinkEstimate {
        self.estimate_with(network, l, self.mean_road_aoi_slots())
    }

    fn estimate_with(&self, network: &Network, l: LinkId, mean_road_aoi: f64) -> LinkEstimate {
        let link = network.link(l);
        let z = if self.cfg.estimator.is_noisy() && self.link_flow[l.index()] > 0 {
            counter_normal(self.cfg.noise_seed, NOISE_STREAM, l.0 as u64, self.slot)
        } else {
            0.0
        };
        let mut e = self.cfg.estimator.estimate(
            &self.cfg.bpr,
            &EstimateInput {
                free_flow_s: link.free_flow_s,
                capacity: link.capacity,
                flow_hat: self.link_flow[l.index()] as f64,
                aoi_sum_slots: self.link_aoi_slots(l),
                slot_s: self.cfg.slot_s,
                mean_road_aoi_slots: mean_road_aoi,
                z,
            },
        );
        if let Some(p) = &self.probe {
            let (beta, phi) = p.blend(l, self.slot);
            if beta > 0.0 {
                e.travel_time_s = (1.0 - beta) * e.travel_time_s + beta * link.free_flow_s * phi;
                e.travel_time_std_s *= 1.0 - beta;
            }
        }
        e
    }

    /// Estimates of every link, written into `out` (reused to avoid allocation).
    pub fn estimate_all(&self, network: &Network, out: &mut Vec<LinkEstimate>) {
        let m = self.mean_road_aoi_slots();
        out.clear();
        out.extend(
            (0..network.num_links()).map(|i| self.estimate_with(network, LinkId::from_index(i), m)),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_link_a_cv_came_by_is_its_last_hop_then_its_report_then_none() {
        let (net, mut bs) = view();
        let (a, b) = (IntersectionId(0), IntersectionId(1));
        let v = bs.attach(a, IntersectionId(5), 0);
        assert_eq!(bs.vehicle(v).came_into(&net, a), None, "at its origin");
        let ab = net.link_between(a, b).unwrap();
        bs.set_next_hop(&net, v, None, ab);
        assert_eq!(
            bs.vehicle(v).came_into(&net, b),
            Some(ab),
            "the hop it drove"
        );
        let north = net.link_between(b, IntersectionId(5)).unwrap();
        bs.set_next_hop(&net, v, Some(ab), north);
        // Asked again at b (it reported there) before driving on: still came by a → b.
        bs.report(v, Position::At(b));
        assert_eq!(bs.vehicle(v).came_into(&net, b), Some(ab));
        // Elsewhere, only a report on a link into it says how it came.
        let (c, d) = (IntersectionId(2), IntersectionId(3));
        let cd = net.link_between(c, d).unwrap();
        assert_eq!(bs.vehicle(v).came_into(&net, d), None);
        bs.report(
            v,
            Position::On {
                link: cd,
                offset_m: 5.0,
            },
        );
        assert_eq!(bs.vehicle(v).came_into(&net, d), Some(cd));
        // Told a → b, it reports on c → b instead: its report says how it came.
        let c_b = net.link_between(c, b).unwrap();
        bs.set_next_hop(&net, v, None, ab);
        bs.report(
            v,
            Position::On {
                link: c_b,
                offset_m: 5.0,
            },
        );
        assert_eq!(bs.vehicle(v).came_into(&net, b), Some(c_b));
        // Told a → b two slots after that report: the hop is the later word.
        bs.advance();
        bs.advance();
        bs.set_next_hop(&net, v, None, ab);
        assert_eq!(bs.vehicle(v).came_into(&net, b), Some(ab));
    }
    use crate::model::network::GridSpec;

    fn view() -> (Network, BsView) {
        let net = Network::grid(GridSpec::default()).unwrap();
        let cfg = BsConfig {
            estimator: Estimator::Noisy {
                kappa: 0.5,
                capacity_floor: 0.5,
            },
            bpr: Bpr::default(),
            slot_s: 0.1,
            noise_seed: 1,
            probe: None,
        };
        let bs = BsView::new(&net, cfg);
        (net, bs)
    }

    #[test]
    fn a_vehicle_placed_with_its_age_keeps_that_age_and_counts_on_its_link() {
        let (net, mut bs) = view();
        let v = bs.attach(IntersectionId(0), IntersectionId(5), 0);
        let l = net.outgoing(IntersectionId(0))[0];
        bs.advance();
        bs.report(v, Position::At(IntersectionId(0)));
        let on = Position::On {
            link: l,
            offset_m: 3.0,
        };
        bs.place_aged(v, on, 7);
        assert_eq!((bs.aoi(v), bs.flow(l)), (7, 1));
        assert_eq!(bs.link_aoi_slots(l), 7.0);
        assert_eq!(bs.mean_aoi_slots(), 7.0);
        bs.advance();
        assert_eq!(bs.aoi(v), 8);
        bs.detach(v);
        assert_eq!((bs.flow(l), bs.active_count()), (0, 0));
    }

    #[test]
    fn a_report_resets_aoi_from_the_next_slot_and_moves_the_flow() {
        let (net, mut bs) = view();
        let v = bs.attach(IntersectionId(0), IntersectionId(5), 5);
        assert_eq!(bs.aoi(v), 5);
        let l = net.outgoing(IntersectionId(0))[0];
        bs.report(
            v,
            Position::On {
                link: l,
                offset_m: 3.0,
            },
        );
        assert_eq!(bs.flow(l), 1);
        bs.advance();
        assert_eq!(bs.aoi(v), 0);
        bs.advance();
        bs.advance();
        assert_eq!(bs.aoi(v), 2);
        assert_eq!(bs.link_aoi_slots(l), 2.0);
        assert_eq!(bs.mean_aoi_slots(), 2.0);
        let l2 = net.outgoing(IntersectionId(1))[0];
        bs.report(
            v,
            Position::On {
                link: l2,
                offset_m: 0.0,
            },
        );
        assert_eq!((bs.flow(l), bs.flow(l2)), (0, 1));
        bs.detach(v);
        assert_eq!((bs.flow(l2), bs.active_count()), (0, 0));
        assert_eq!(bs.mean_aoi_slots(), 0.0);
    }

    #[test]
    fn mid_slot_reports_count_as_age_zero_in_every_sum() {
        let (net, mut bs) = view();
        let l = net.outgoing(IntersectionId(0))[0];
        let a = bs.attach(IntersectionId(0), IntersectionId(5), 5);
        let b = bs.attach(IntersectionId(0), IntersectionId(6), 5);
        bs.report(
            a,
            Position::On {
                link: l,
                offset_m: 1.0,
            },
        );
        bs.report(
            b,
            Position::On {
                link: l,
                offset_m: 2.0,
            },
        );
        for _ in 0..3 {
            bs.advance();
        }
        // Slot 3: a reports mid-slot (the server's case), b is 2 slots old.
        bs.report(
            a,
            Position::On {
                link: l,
                offset_m: 9.0,
            },
        );
        assert_eq!((bs.aoi(a), bs.aoi(b)), (0, 2));
        assert_eq!(bs.link_aoi_slots(l), 2.0);
        assert_eq!(bs.mean_aoi_slots(), 1.0);
        assert_eq!(bs.mean_road_aoi_slots(), 2.0 / net.num_roads() as f64);
        // Reporting twice in a slot, moving links, and detaching keep the sums exact.
        let l2 = net.outgoing(IntersectionId(1))[0];
        bs.report(
            a,
            Position::On {
                link: l2,
                offset_m: 0.0,
            },
        );
        assert_eq!((bs.link_aoi_slots(l), bs.link_aoi_slots(l2)), (2.0, 0.0));
        bs.detach(a);
        assert_eq!(bs.mean_aoi_slots(), 2.0);
        bs.advance();
        assert_eq!(
            (bs.aoi(b), bs.mean_aoi_slots(), bs.link_aoi_slots(l)),
            (3, 3.0, 3.0)
        );
    }

    #[test]
    fn estimates_do_not_depend_on_whether_they_were_asked_before() {
        let (net, mut bs) = view();
        let v = bs.attach(IntersectionId(0), IntersectionId(5), 5);
        let l = net.outgoing(IntersectionId(0))[0];
        bs.report(
            v,
            Position::On {
                link: l,
                offset_m: 0.0,
            },
        );
        for _ in 0..30 {
            bs.advance();
        }
        let a = bs.estimate(&net, l);
        let mut all = Vec::new();
        bs.estimate_all(&net, &mut all);
        assert_eq!(a, all[l.index()]);
        assert_eq!(a, bs.estimate(&net, l));
        assert!(a.travel_time_std_s > 0.0);
    }
}
