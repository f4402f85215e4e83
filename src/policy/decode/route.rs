//! Which next-hop decoding a per-vehicle policy uses, and the paper's masked argmax.
//!
//! Paper §III-A ("General Setup"): the actor's continuous direction outputs become a next
//! intersection by an argmax over the candidates, only adjacent intersections being eligible
//! (§II-A). [`RouteDecoding::Argmax`] is that; the residual decodings (`residual`,
//! `residual-aoi-aware:λ`) read the same four scores as a learned correction to an analytic
//! router's route costs instead (`decode::residual`). The decoding is saved in the policy file.
//! Pure: no I/O, no tch.

use crate::model::{Direction, IntersectionId, LinkEstimate, LinkId, Network};
use crate::policy::slots::SlotLayout;
use serde::{Deserialize, Serialize};

/// The `aoi-aware` penalty λ of a `residual-aoi-aware` decoding: finite and > 0 (λ = 0 is
/// `residual`). Compared by value; NaN cannot be built, so equality is total.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
#[serde(try_from = "f64", into = "f64")]
pub struct AoiPenalty(f64);

impl AoiPenalty {
    /// Checks λ: the only way to build one, so a file or flag with a λ that cannot be a
    /// penalty is refused where it is read, not where it routes.
    pub fn new(lambda: f64) -> Result<Self, String> {
        if lambda.is_finite() && lambda > 0.0 {
            Ok(AoiPenalty(lambda))
        } else {
            Err(format!(
                "the residual-aoi-aware penalty must be finite and > 0, got {lambda} (0 is `residual`)"
            ))
        }
    }

    /// λ itself, for the link cost and the decoding's name.
    pub fn get(self) -> f64 {
        self.0
    }
}

impl TryFrom<f64> for AoiPenalty {
    type Error = String;
    fn try_from(v: f64) -> Result<Self, String> {
        AoiPenalty::new(v)
    }
}

impl From<AoiPenalty> for f64 {
    fn from(p: AoiPenalty) -> f64 {
        p.0
    }
}

impl PartialEq for AoiPenalty {
    fn eq(&self, other: &Self) -> bool {
        self.0.to_bits() == other.0.to_bits()
    }
}

impl Eq for AoiPenalty {}

/// Which next-hop decoding a per-vehicle policy uses (saved in its policy file).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RouteDecoding {
    /// The paper's masked argmax over the four scores. Files written before the choice existed
    /// used it.
    #[default]
    Argmax,
    /// `argmin c_l · e^{−o_l}` with `c_l` the T̂ route cost through `l` (module docs).
    Residual,
    /// `residual` with `c_l` the `aoi-aware` route cost at this λ (module docs).
    ResidualAoiAware(AoiPenalty),
}

impl RouteDecoding {
    /// The decoding's family name (`argmax`, `residual`, `residual-aoi-aware`); `Display`
    /// adds the λ.
    pub fn name(self) -> &'static str {
        match self {
            RouteDecoding::Argmax => "argmax",
            RouteDecoding::Residual => "residual",
            RouteDecoding::ResidualAoiAware(_) => "residual-aoi-aware",
        }
    }

    /// Whether the scores correct an analytic router (an output of 0 is that router's hop).
    pub fn is_residual(self) -> bool {
        !matches!(self, RouteDecoding::Argmax)
    }

    /// The link costs the residual decodings route on, from the slot's estimates (`out` is
    /// cleared first; left empty under `argmax`). Negative costs count as 0.
    pub fn link_costs(
        self,
        net: &Network,
        estimates: &[LinkEstimate],
        slot_s: f64,
        out: &mut Vec<f64>,
    ) {
        out.clear();
        match self {
            RouteDecoding::Argmax => {}
            RouteDecoding::Residual => {
                out.extend(estimates.iter().map(|e| e.travel_time_s.max(0.0)));
            }
            RouteDecoding::ResidualAoiAware(lambda) => {
                let lambda = lambda.get();
                out.extend(estimates.iter().zip(net.links()).map(|(e, l)| {
                    crate::policy::routers::aoi_aware_cost(e, l.free_flow_s, lambda, slot_s)
                        .max(0.0)
                }));
            }
        }
    }
}

impl std::fmt::Display for RouteDecoding {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RouteDecoding::ResidualAoiAware(l) => write!(f, "residual-aoi-aware:{}", l.get()),
            other => f.write_str(other.name()),
        }
    }
}

impl std::str::FromStr for RouteDecoding {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "argmax" => Ok(RouteDecoding::Argmax),
            "residual" => Ok(RouteDecoding::Residual),
            "residual-aoi-aware" => Err(
                "residual-aoi-aware needs its penalty: residual-aoi-aware:LAMBDA (e.g. residual-aoi-aware:8)"
                    .into(),
            ),
            _ => match s.strip_prefix("residual-aoi-aware:") {
                Some(l) => {
                    let lambda: f64 = l.parse().map_err(|_| {
                        format!("residual-aoi-aware penalty {l:?} is not a number")
                    })?;
                    AoiPenalty::new(lambda).map(RouteDecoding::ResidualAoiAware)
                }
                None => Err(format!(
                    "unknown route decoding {s:?} (expected argmax, residual or residual-aoi-aware:LAMBDA)"
                )),
            },
        }
    }
}

/// The feasible direction with the highest score at `at` for a CV that came by `came` (NaN
/// scores rank lowest; ties go N, E, S, W; a banned turn is not feasible). `None` only if it
/// has no way on. The compass layout's [`argmax_slots`].
pub fn masked_argmax(
    network: &Network,
    at: IntersectionId,
    came: Option<LinkId>,
    scores: &[f32],
) -> Option<IntersectionId> {
    assert!(scores.len() >= 4, "four direction scores");
    argmax_slots(
        network,
        &SlotLayout::Compass.slots(network, at, came),
        scores,
    )
}

/// The filled slot with the highest score (NaN ranks lowest; ties go to the earlier slot):
/// the paper's masked argmax over any decision's candidate out-links (`policy::slots`).
pub fn argmax_slots(
    network: &Network,
    slots: &[Option<LinkId>],
    scores: &[f32],
) -> Option<IntersectionId> {
    assert!(scores.len() >= slots.len(), "a score per slot");
    min_slot(network, slots, |k| {
        let s = scores[k];
        if s.is_nan() {
            f64::INFINITY
        } else {
            -f64::from(s)
        }
    })
}

/// The feasible direction out of `at` with the lowest `key` (ties go N, E, S, W): the loop
/// behind [`masked_argmax`], public so that any key ranks directions by the same tie rule.
/// `None` only if a CV that came by `came` has no way on.
pub fn min_direction(
    network: &Network,
    at: IntersectionId,
    came: Option<LinkId>,
    mut key: impl FnMut(Direction) -> f64,
) -> Option<IntersectionId> {
    let slots = SlotLayout::Compass.slots(network, at, came);
    min_slot(network, &slots, |k| key(Direction::ALL[k]))
}

/// The filled slot with the lowest `key(k)` (ties go to the earlier slot), as the
/// intersection it leads to.
pub fn min_slot(
    network: &Network,
    slots: &[Option<LinkId>],
    mut key: impl FnMut(usize) -> f64,
) -> Option<IntersectionId> {
    let mut best: Option<(f64, LinkId)> = None;
    for (k, l) in slots.iter().enumerate() {
        if let Some(l) = *l {
            let v = key(k);
            if best.is_none_or(|(b, _)| v < b) {
                best = Some((v, l));
            }
        }
    }
    best.map(|(_, l)| network.link(l).to)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::decode::test_grid::{estimates, grid};

    #[test]
    fn masked_argmax_never_picks_a_missing_direction() {
        let e = crate::policy::decode::test_grid::env();
        let net = e.network();
        // Intersection 0 is the south-west corner: only North and East exist.
        let at = IntersectionId(0);
        let pick = masked_argmax(net, at, None, &[0.0, 0.1, 9.0, 9.0]).unwrap();
        assert_eq!(
            pick,
            net.link(net.outgoing_in(at, Direction::East).unwrap()).to
        );
        let pick = masked_argmax(net, at, None, &[f32::NAN, f32::NAN, 9.0, 9.0]).unwrap();
        assert!(net.link_between(at, pick).is_some());
    }

    #[test]
    fn names_round_trip_and_an_unknown_one_is_named() {
        let aoi = RouteDecoding::ResidualAoiAware(AoiPenalty::new(8.0).unwrap());
        for k in [RouteDecoding::Argmax, RouteDecoding::Residual, aoi] {
            assert_eq!(k.to_string().parse::<RouteDecoding>(), Ok(k));
        }
        assert_eq!(aoi.to_string(), "residual-aoi-aware:8");
        let err = "dijkstra".parse::<RouteDecoding>().unwrap_err();
        assert!(err.contains("\"dijkstra\""), "{err}");
    }

    #[test]
    fn a_residual_aoi_aware_decoding_without_a_usable_penalty_is_refused_by_name() {
        for (s, says) in [
            ("residual-aoi-aware", "needs its penalty"),
            ("residual-aoi-aware:x", "\"x\" is not a number"),
            ("residual-aoi-aware:0", "> 0"),
            ("residual-aoi-aware:-2", "> 0"),
            ("residual-aoi-aware:NaN", "finite"),
            ("residual-aoi-aware:inf", "finite"),
        ] {
            let err = s.parse::<RouteDecoding>().unwrap_err();
            assert!(err.contains(says), "{s}: {err}");
        }
    }

    #[test]
    fn the_decoding_is_stored_as_json_old_names_still_read_and_a_bad_penalty_is_refused() {
        let aoi = RouteDecoding::ResidualAoiAware(AoiPenalty::new(2.5).unwrap());
        let json = serde_json::to_string(&aoi).unwrap();
        assert_eq!(json, r#"{"residual-aoi-aware":2.5}"#);
        assert_eq!(serde_json::from_str::<RouteDecoding>(&json).unwrap(), aoi);
        assert_eq!(
            serde_json::from_str::<RouteDecoding>(r#""residual""#).unwrap(),
            RouteDecoding::Residual
        );
        let err = serde_json::from_str::<RouteDecoding>(r#"{"residual-aoi-aware":-1.0}"#)
            .unwrap_err()
            .to_string();
        assert!(err.contains("> 0"), "{err}");
    }

    #[test]
    fn the_aoi_aware_cost_is_the_estimate_scaled_by_its_links_relative_unseen_time() {
        let net = grid();
        let mut est = estimates(&net, &vec![10.0; net.num_links()]);
        est[3].aoi_sum_slots = 50.0; // 5 s unseen at 0.1 s slots
        let ft = net.links()[3].free_flow_s;
        let mut cost = Vec::new();
        RouteDecoding::ResidualAoiAware(AoiPenalty::new(2.0).unwrap())
            .link_costs(&net, &est, 0.1, &mut cost);
        assert!((cost[3] - 10.0 * (1.0 + 2.0 * 5.0 / ft)).abs() < 1e-9);
        assert!(cost.iter().enumerate().all(|(i, &c)| i == 3 || c == 10.0));
        RouteDecoding::Residual.link_costs(&net, &est, 0.1, &mut cost);
        assert!(cost.iter().all(|&c| c == 10.0));
        RouteDecoding::Argmax.link_costs(&net, &est, 0.1, &mut cost);
        assert!(cost.is_empty());
    }
}
