//! The probe estimator: what the BS learns of a road's speed from the vehicles that report on
//! it (issue #27 §2), blended with the BPR prior when reports are few.
//!
//! Two reports of one CV on the same link, `Δt` apart, give its speed there, `Δoffset / Δt`.
//! The BS compares it with that CV's own free speed — the fastest it has seen that CV go on
//! any link, since the BS knows no CV's cruising speed — so one observation is a congestion
//! factor `φ = v_free / v ≥ 1` (capped at [`MAX_FACTOR`]: a stopped CV). Per link the BS keeps
//! an exponentially age-weighted mean of the factors, `φ̂ = Σ wᵢ φᵢ / Σ wᵢ` with
//! `wᵢ = 2^(−ageᵢ / half_life)`, and its estimate is
//!
//! `T̂ = (1 − β)·T̂_prior + β·ft·φ̂`,  `β = W / (W + n₀)`,  `W = Σ wᵢ`,
//!
//! the prior being the configured BPR estimator (`noisy` or `paper-code`) and `n₀` the prior's
//! weight in reports (`probe_prior_reports`): a road nobody reported from recently keeps the
//! prior, one with many fresh reports follows them. This is the shrinkage of probe-vehicle
//! estimation toward a historical or model prior (Herrera et al., "Evaluation of traffic data
//! obtained via GPS-enabled mobile phones: the Mobile Century field experiment", Transp. Res. C
//! 18(4), 2010; Work et al., "A traffic model for velocity data assimilation", AMRX 2010). A CV
//! that reports once per link gives nothing: fresh reports (low AoI) are what makes a slowed
//! road visible — the paper's claim, made testable.

use super::{LinkId, Position, VehicleId};
use serde::{Deserialize, Serialize};

/// The largest congestion factor one observation may give (a CV that did not move).
pub const MAX_FACTOR: f64 = 50.0;

/// The probe estimator's parameters (off unless the scenario sets them; `serve` takes them
/// from its scenario like every estimator setting).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProbeConfig {
    /// An observation's weight halves every this many seconds.
    pub half_life_s: f64,
    /// n₀: the BPR prior counts as this many observations.
    pub prior_reports: f64,
}

/// Per CV: its last report on a link (link, offset, slot) and the fastest it has gone.
#[derive(Clone, Copy, Debug, Default)]
struct Probe {
    last: Option<(LinkId, f64, u64)>,
    free_mps: f64,
}

/// Per link: decayed Σw and Σwφ as of `slot`.
#[derive(Clone, Copy, Debug, Default)]
struct Road {
    w: f64,
    wf: f64,
    slot: u64,
}

/// What the probe estimator knows.
#[derive(Clone, Debug)]
pub struct ProbeState {
    cfg: ProbeConfig,
    slot_s: f64,
    vehicles: Vec<Probe>,
    links: Vec<Road>,
}

impl ProbeState {
    pub fn new(cfg: ProbeConfig, slot_s: f64, links: usize) -> Self {
        ProbeState {
            cfg,
            slot_s,
            vehicles: Vec::new(),
            links: vec![Road::default(); links],
        }
    }

    /// A CV (new or reusing a record) starts with nothing known of it.
    pub fn forget(&mut self, v: VehicleId) {
        if self.vehicles.len() <= v.index() {
            self.vehicles.resize(v.index() + 1, Probe::default());
        }
        self.vehicles[v.index()] = Probe::default();
    }

    /// `v` reported `pos` in slot `t` (its position at the end of that slot).
    pub fn report(&mut self, v: VehicleId, pos: Position, t: u64) {
        if self.vehicles.len() <= v.index() {
            self.forget(v);
        }
        let p = &mut self.vehicles[v.index()];
        let Position::On { link, offset_m } = pos else {
            p.last = None;
            return;
        };
        let last = p.last.replace((link, offset_m, t));
        let Some((_, o0, t0)) = last.filter(|&(l0, _, t0)| l0 == link && t0 < t) else {
            return;
        };
        let speed = (offset_m - o0).max(0.0) / ((t - t0) as f64 * self.slot_s);
        p.free_mps = p.free_mps.max(speed);
        if p.free_mps <= 0.0 {
            return; // never seen it move: nothing to compare with
        }
        let phi = (p.free_mps / speed.max(p.free_mps / MAX_FACTOR)).clamp(1.0, MAX_FACTOR);
        let decay = self.decay(self.links[link.index()].slot, t);
        let r = &mut self.links[link.index()];
        r.w = r.w * decay + 1.0;
        r.wf = r.wf * decay + phi;
        r.slot = t;
    }

    fn decay(&self, from: u64, to: u64) -> f64 {
        let dt = to.saturating_sub(from) as f64 * self.slot_s;
        (-dt / self.cfg.half_life_s * std::f64::consts::LN_2).exp()
    }

    /// (β, φ̂) of link `l` at slot `t`: the probe's share of the estimate and its factor
    /// (β = 0: no observation, the prior alone).
    pub fn blend(&self, l: LinkId, t: u64) -> (f64, f64) {
        let r = self.links[l.index()];
        if r.w <= 0.0 {
            return (0.0, 1.0);
        }
        let w = r.w * self.decay(r.slot, t);
        (w / (w + self.cfg.prior_reports), r.wf / r.w)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn on(link: u32, offset_m: f64) -> Position {
        Position::On {
            link: LinkId(link),
            offset_m,
        }
    }

    fn state() -> ProbeState {
        let cfg = ProbeConfig {
            half_life_s: 10.0,
            prior_reports: 1.0,
        };
        ProbeState::new(cfg, 0.1, 4)
    }

    #[test]
    fn a_cv_slower_than_it_went_before_raises_its_links_factor_and_fresh_reports_weigh_most() {
        let mut p = state();
        let v = VehicleId(0);
        p.forget(v);
        // 10 m/s on link 0 (two reports one second apart): its free speed, factor 1 there.
        p.report(v, on(0, 0.0), 0);
        p.report(v, on(0, 10.0), 10);
        assert_eq!(p.blend(LinkId(0), 10), (0.5, 1.0));
        // Then 2 m/s on link 1: factor 5.
        p.report(v, on(1, 0.0), 20);
        assert_eq!(
            p.blend(LinkId(1), 20),
            (0.0, 1.0),
            "one report on a link gives nothing"
        );
        p.report(v, on(1, 2.0), 30);
        let (beta, phi) = p.blend(LinkId(1), 30);
        assert!(
            (phi - 5.0).abs() < 1e-9 && (beta - 0.5).abs() < 1e-9,
            "{beta} {phi}"
        );
        // Ten seconds (one half-life) later the probe weighs a third, not a half.
        let (beta, _) = p.blend(LinkId(1), 130);
        assert!((beta - 1.0 / 3.0).abs() < 1e-9, "{beta}");
    }

    #[test]
    fn a_stopped_cv_gives_the_largest_factor_and_an_intersection_report_breaks_the_pair() {
        let mut p = state();
        let v = VehicleId(3);
        p.report(v, on(2, 0.0), 0);
        p.report(v, on(2, 5.0), 5); // 10 m/s
        p.report(v, on(2, 5.0), 15); // did not move
        let (_, phi) = p.blend(LinkId(2), 15);
        let d = 2f64.powf(-0.1); // the first observation, one second (a tenth of a half-life) old
        assert!((phi - (d + MAX_FACTOR) / (d + 1.0)).abs() < 1e-9, "{phi}");
        p.report(v, Position::At(crate::model::IntersectionId(1)), 16);
        p.report(v, on(3, 1.0), 17);
        assert_eq!(p.blend(LinkId(3), 17).0, 0.0);
    }
}
