//! Radio resource blocks: grants, the constraints C1/C2, and greedy matching.
//!
//! C1: each CV holds at most one RB per slot. C2: each RB goes to at most one CV per slot.
//! [`GrantChecker`] enforces both on any grant list (the simulator and the server refuse a
//! policy's action that breaks them); [`greedy_matching`] and [`greedy_by_priority`] turn
//! continuous scores into grants that satisfy them by construction (paper §III: "each CV is
//! assigned the RB with the highest output value, while ensuring that each RB is allocated to at
//! most one CV"), using every RB while enough CVs are eligible.

use super::ids::{RbId, VehicleId};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// One RB granted to one CV for one slot.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Grant {
    pub vehicle: VehicleId,
    pub rb: RbId,
}

/// A grant list that breaks the radio constraints.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum GrantError {
    #[error("RB {rb} does not exist (the cell has {rbs} RBs)")]
    UnknownRb { rb: RbId, rbs: usize },
    #[error("vehicle {0} does not exist")]
    UnknownVehicle(VehicleId),
    #[error("vehicle {0} is not active (arrived or detached) and cannot hold an RB")]
    InactiveVehicle(VehicleId),
    #[error("RB {0} granted to two vehicles in one slot (C2)")]
    RbTwice(RbId),
    #[error("vehicle {0} granted two RBs in one slot (C1)")]
    VehicleTwice(VehicleId),
}

/// Checks C1/C2 without allocating per call (epoch-stamped scratch).
#[derive(Clone, Debug, Default)]
pub struct GrantChecker {
    epoch: u32,
    rb_seen: Vec<u32>,
    vehicle_seen: Vec<u32>,
}

impl GrantChecker {
    /// Validates `grants` for a cell of `rbs` RBs and `vehicles` CVs.
    pub fn check(
        &mut self,
        grants: &[Grant],
        rbs: usize,
        vehicles: usize,
        is_active: impl Fn(VehicleId) -> bool,
    ) -> Result<(), GrantError> {
        self.epoch = self.epoch.wrapping_add(1);
        if self.epoch == 0 {
            self.rb_seen.iter_mut().for_each(|e| *e = 0);
            self.vehicle_seen.iter_mut().for_each(|e| *e = 0);
            self.epoch = 1;
        }
        self.rb_seen.resize(rbs.max(self.rb_seen.len()), 0);
        self.vehicle_seen
            .resize(vehicles.max(self.vehicle_seen.len()), 0);
        for g in grants {
            if g.rb.index() >= rbs {
                return Err(GrantError::UnknownRb { rb: g.rb, rbs });
            }
            if g.vehicle.index() >= vehicles {
                return Err(GrantError::UnknownVehicle(g.vehicle));
            }
            if !is_active(g.vehicle) {
                return Err(GrantError::InactiveVehicle(g.vehicle));
            }
            if std::mem::replace(&mut self.rb_seen[g.rb.index()], self.epoch) == self.epoch {
                return Err(GrantError::RbTwice(g.rb));
            }
            if std::mem::replace(&mut self.vehicle_seen[g.vehicle.index()], self.epoch)
                == self.epoch
            {
                return Err(GrantError::VehicleTwice(g.vehicle));
            }
        }
        Ok(())
    }
}

/// Greedy matching on a `vehicles × rbs` score matrix (row-major): repeatedly take the highest
/// remaining (CV, RB) score whose CV and RB are both free. Ineligible CVs (arrived) are skipped.
/// NaN scores rank lowest. Ties go to the lower vehicle, then the lower RB.
pub fn greedy_matching(scores: &[f64], eligible: &[bool], rbs: usize, out: &mut Vec<Grant>) {
    let vehicles = eligible.len();
    assert_eq!(
        scores.len(),
        vehicles * rbs,
        "score matrix must be vehicles × rbs"
    );
    out.clear();
    let mut pairs: Vec<(f64, u32, u32)> = Vec::with_capacity(vehicles * rbs);
    for v in (0..vehicles).filter(|&v| eligible[v]) {
        for n in 0..rbs {
            let s = scores[v * rbs + n];
            pairs.push((
                if s.is_nan() { f64::NEG_INFINITY } else { s },
                v as u32,
                n as u32,
            ));
        }
    }
    pairs.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut v_used = vec![false; vehicles];
    let mut rb_used = vec![false; rbs];
    for (_, v, n) in pairs {
        if out.len() == rbs {
            break;
        }
        if !v_used[v as usize] && !rb_used[n as usize] {
            v_used[v as usize] = true;
            rb_used[n as usize] = true;
            out.push(Grant {
                vehicle: VehicleId(v),
                rb: RbId(n),
            });
        }
    }
}

/// Grants RBs 0, 1, … to the eligible CVs of highest priority (one score per CV, as the
/// per-vehicle encoding outputs). Ties go to the higher `tiebreak` (the decoders pass each CV's
/// AoI, so a saturated priority — tanh outputs exactly ±1 in f32 far from 0 — serves the
/// stalest CVs first instead of always the same low ids), then to the lower vehicle id.
pub fn greedy_by_priority(
    priority: &[f64],
    tiebreak: &[f64],
    eligible: &[bool],
    rbs: usize,
    out: &mut Vec<Grant>,
) {
    assert_eq!(priority.len(), eligible.len());
    assert_eq!(tiebreak.len(), eligible.len());
    out.clear();
    let mut idx: Vec<u32> = (0..priority.len() as u32)
        .filter(|&v| eligible[v as usize])
        .collect();
    let key = |x: f64| if x.is_nan() { f64::NEG_INFINITY } else { x };
    let order = |a: &u32, b: &u32| {
        let (a, b) = (*a as usize, *b as usize);
        key(priority[b])
            .total_cmp(&key(priority[a]))
            .then(key(tiebreak[b]).total_cmp(&key(tiebreak[a])))
            .then(a.cmp(&b))
    };
    let k = rbs.min(idx.len());
    if k < idx.len() && k > 0 {
        idx.select_nth_unstable_by(k - 1, order);
    }
    let top = &mut idx[..k];
    top.sort_by(order);
    out.extend(top.iter().enumerate().map(|(n, &v)| Grant {
        vehicle: VehicleId(v),
        rb: RbId::from_index(n),
    }));
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn holds_c1_c2(grants: &[Grant], rbs: usize, vehicles: usize, eligible: &[bool]) -> bool {
        GrantChecker::default()
            .check(grants, rbs, vehicles, |v| eligible[v.index()])
            .is_ok()
    }

    proptest! {
        #[test]
        fn greedy_matching_satisfies_c1_and_c2_for_any_scores(
            (v, n, scores, eligible) in (1usize..12, 1usize..8).prop_flat_map(|(v, n)| (
                Just(v), Just(n),
                proptest::collection::vec(prop_oneof![any::<f64>(), -1e3f64..1e3], v * n),
                proptest::collection::vec(any::<bool>(), v),
            ))
        ) {
            let mut out = Vec::new();
            greedy_matching(&scores, &eligible, n, &mut out);
            prop_assert!(holds_c1_c2(&out, n, v, &eligible));
            let active = eligible.iter().filter(|&&e| e).count();
            prop_assert_eq!(out.len(), active.min(n), "all RBs used while enough CVs are active");
        }

        #[test]
        fn priority_grants_satisfy_c1_c2_and_pick_the_top_cvs(
            prio in proptest::collection::vec(-1e3f64..1e3, 1..40), n in 1usize..12,
        ) {
            let eligible = vec![true; prio.len()];
            let mut out = Vec::new();
            greedy_by_priority(&prio, &vec![0.0; prio.len()], &eligible, n, &mut out);
            prop_assert!(holds_c1_c2(&out, n, prio.len(), &eligible));
            prop_assert_eq!(out.len(), n.min(prio.len()));
            let worst_granted = out.iter().map(|g| prio[g.vehicle.index()]).fold(f64::INFINITY, f64::min);
            let granted: Vec<_> = out.iter().map(|g| g.vehicle.index()).collect();
            for (v, &p) in prio.iter().enumerate() {
                if !granted.contains(&v) { prop_assert!(p <= worst_granted); }
            }
        }
    }

    #[test]
    fn the_checker_names_each_violation() {
        let g = |v, n| Grant {
            vehicle: VehicleId(v),
            rb: RbId(n),
        };
        let mut c = GrantChecker::default();
        let ok = |_: VehicleId| true;
        assert_eq!(
            c.check(&[g(0, 0), g(1, 0)], 2, 3, ok),
            Err(GrantError::RbTwice(RbId(0)))
        );
        assert_eq!(
            c.check(&[g(0, 0), g(0, 1)], 2, 3, ok),
            Err(GrantError::VehicleTwice(VehicleId(0)))
        );
        assert!(matches!(
            c.check(&[g(0, 5)], 2, 3, ok),
            Err(GrantError::UnknownRb { .. })
        ));
        assert_eq!(
            c.check(&[g(9, 0)], 2, 3, ok),
            Err(GrantError::UnknownVehicle(VehicleId(9)))
        );
        assert_eq!(
            c.check(&[g(1, 0)], 2, 3, |v| v.0 != 1),
            Err(GrantError::InactiveVehicle(VehicleId(1)))
        );
        assert_eq!(c.check(&[g(0, 0), g(1, 1)], 2, 3, ok), Ok(()));
    }

    #[test]
    fn equal_priorities_go_to_the_stalest_cvs_then_the_lowest_ids() {
        let prio = [1.0, 1.0, 1.0, 1.0, 0.5];
        let age = [3.0, 9.0, 1.0, 9.0, 99.0];
        let mut out = Vec::new();
        greedy_by_priority(&prio, &age, &[true; 5], 3, &mut out);
        let got: Vec<u32> = out.iter().map(|g| g.vehicle.0).collect();
        assert_eq!(got, vec![1, 3, 0], "priority first, then AoI, then id");
    }
}
