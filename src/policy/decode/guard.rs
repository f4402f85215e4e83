//! Which directions a residual next-hop decoding may pick.
//!
//! Not in the paper: §III-A only restricts a next hop to the adjacent intersections (§II-A);
//! this narrows that candidate set further, for the residual decodings only.
//!
//! A residual decoding (`decode::residual`) scales each direction's route cost by
//! `e^{−o}`, so a learned correction can make a direction up to e² ≈ 7.4× dearer than another
//! look cheaper. Near its destination, where the best direction costs one link and a U-turn
//! three, that is enough for a deterministic actor to send a CV round the same block for the
//! rest of the episode. Trained SAC-AGDRP checkpoints on `paper` strand 0.6–2.9% of the CVs,
//! and this guard brings all of them home (docs/RESULTS.md, "A guard against circling"; their
//! paths were not traced). The `downhill` guard admits only
//! directions whose end is strictly nearer the destination under the decoding's own link
//! costs (its base router's cost-to-go). The base router's hop is always admitted (its link
//! costs are positive, as every T̂ is), so an actor that outputs 0 routes exactly as without
//! the guard, and while the costs hold every hop lowers the cost-to-go, so no CV can circle.
//! Where no direction qualifies (the destination unreachable under the costs) every feasible
//! one is admitted.
//!
//! Pure: no I/O.

use super::costs::DirectionCosts;
use serde::{Deserialize, Serialize};

/// The guard a residual decoding applies (saved in the policy file; `none` for files written
/// before it existed).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RouteGuard {
    /// Every feasible direction.
    #[default]
    None,
    /// Only directions that lower the base router's cost-to-go (module docs).
    Downhill,
}

impl RouteGuard {
    /// The CLI and file name of the guard.
    pub fn name(self) -> &'static str {
        match self {
            RouteGuard::None => "none",
            RouteGuard::Downhill => "downhill",
        }
    }

    /// Whether it is `none` (serde skips it then, so files without a guard read as before).
    pub fn is_none(&self) -> bool {
        *self == RouteGuard::None
    }

    /// Which directions (N, E, S, W) may be picked, given the costs out of the decision
    /// point; a direction without a link is left to the caller, who never picks it.
    pub fn admitted(self, c: &DirectionCosts) -> Vec<bool> {
        let all = vec![true; c.through.len()];
        match self {
            RouteGuard::None => all,
            RouteGuard::Downhill => {
                let downhill: Vec<bool> = c
                    .through
                    .iter()
                    .zip(&c.rest)
                    .map(|(t, r)| t.is_finite() && *r < c.here)
                    .collect();
                if downhill.contains(&true) {
                    downhill
                } else {
                    all
                }
            }
        }
    }
}

impl std::fmt::Display for RouteGuard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for RouteGuard {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "none" => Ok(RouteGuard::None),
            "downhill" => Ok(RouteGuard::Downhill),
            _ => Err(format!(
                "unknown route guard {s:?} (expected none or downhill)"
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn costs(through: [f64; 4], rest: [f64; 4], here: f64) -> DirectionCosts {
        DirectionCosts {
            through: through.to_vec(),
            rest: rest.to_vec(),
            here,
        }
    }

    #[test]
    fn downhill_admits_only_directions_nearer_the_destination() {
        let inf = f64::INFINITY;
        // North leads away (rest 30 > here 10), east reaches the destination, south and west
        // have no link.
        let c = costs([40.0, 10.0, inf, inf], [30.0, 0.0, inf, inf], 10.0);
        assert_eq!(
            RouteGuard::Downhill.admitted(&c),
            [false, true, false, false].to_vec()
        );
        assert_eq!(RouteGuard::None.admitted(&c), [true; 4].to_vec());
    }

    #[test]
    fn downhill_admits_every_direction_where_none_is_nearer() {
        let inf = f64::INFINITY;
        let c = costs([inf, 20.0, 30.0, inf], [inf, inf, inf, inf], inf);
        assert_eq!(RouteGuard::Downhill.admitted(&c), [true; 4].to_vec());
    }

    #[test]
    fn names_round_trip_as_text_and_json_and_an_unknown_one_is_named() {
        for g in [RouteGuard::None, RouteGuard::Downhill] {
            assert_eq!(g.to_string().parse::<RouteGuard>(), Ok(g));
            let json = serde_json::to_string(&g).unwrap();
            assert_eq!(json, format!("\"{g}\""));
            assert_eq!(serde_json::from_str::<RouteGuard>(&json).unwrap(), g);
        }
        let err = "uphill".parse::<RouteGuard>().unwrap_err();
        assert!(
            err.contains("\"uphill\"") && err.contains("none or downhill"),
            "{err}"
        );
    }
}
