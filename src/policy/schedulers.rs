//! RB schedulers that need no training: `round-robin`, `max-age-first`, `random` (and
//! `aoi-guaranteed`, in `super::guaranteed`).
//!
//! Each grants `min(N, active CVs)` RBs per slot, one per CV (C1) and one CV per RB (C2).
//! Round-robin and max-age-first reach the AoI lower bound `(V/N − 1)/2` while the fleet is
//! constant; random does not (its mean AoI is about V/N − 1, geometric inter-grant times).

use super::{Observation, Scheduler};
use crate::model::rng::Rng;
use crate::model::{Grant, RbId, VehicleId};

/// Grants RBs to active CVs in id order, continuing where the last slot stopped.
#[derive(Clone, Debug, Default)]
pub struct RoundRobin {
    cursor: usize,
}

impl Scheduler for RoundRobin {
    fn name(&self) -> &'static str {
        "round-robin"
    }
    fn reset(&mut self, _seed: u64) {
        self.cursor = 0;
    }
    fn schedule(&mut self, obs: &Observation<'_>, out: &mut Vec<Grant>) {
        let vehicles = obs.bs.vehicles();
        let total = vehicles.len();
        let want = obs.rbs.min(obs.bs.active_count());
        let mut scanned = 0;
        while out.len() < want && scanned < total {
            let v = self.cursor % total;
            self.cursor = (v + 1) % total;
            scanned += 1;
            if vehicles[v].active {
                out.push(Grant {
                    vehicle: VehicleId::from_index(v),
                    rb: RbId::from_index(out.len()),
                });
            }
        }
    }
}

/// Grants RBs to the CVs with the largest AoI (ties: lower id first).
#[derive(Clone, Debug, Default)]
pub struct MaxAgeFirst {
    scratch: Vec<(u64, u32)>,
}

impl Scheduler for MaxAgeFirst {
    fn name(&self) -> &'static str {
        "max-age-first"
    }
    fn schedule(&mut self, obs: &Observation<'_>, out: &mut Vec<Grant>) {
        self.scratch.clear();
        let bs = obs.bs;
        self.scratch.extend(
            bs.vehicles()
                .iter()
                .enumerate()
                .filter(|(_, v)| v.active)
                .map(|(i, _)| (bs.aoi(VehicleId::from_index(i)), i as u32)),
        );
        let k = obs.rbs.min(self.scratch.len());
        if k == 0 {
            return;
        }
        let order = |a: &(u64, u32), b: &(u64, u32)| b.0.cmp(&a.0).then(a.1.cmp(&b.1));
        if k < self.scratch.len() {
            self.scratch.select_nth_unstable_by(k - 1, order);
        }
        let top = &mut self.scratch[..k];
        top.sort_unstable_by(order);
        out.extend(top.iter().enumerate().map(|(n, &(_, v))| Grant {
            vehicle: VehicleId(v),
            rb: RbId::from_index(n),
        }));
    }
}

const SCHED_STREAM: u64 = 0x0005_C4ED;

/// Grants RBs to a uniformly random set of active CVs each slot (seeded).
#[derive(Clone, Debug)]
pub struct RandomScheduler {
    rng: Rng,
    scratch: Vec<u32>,
}

impl RandomScheduler {
    pub fn new(seed: u64) -> Self {
        RandomScheduler {
            rng: Rng::new(seed, SCHED_STREAM),
            scratch: Vec::new(),
        }
    }
}

impl Scheduler for RandomScheduler {
    fn name(&self) -> &'static str {
        "random"
    }
    fn reset(&mut self, seed: u64) {
        self.rng = Rng::new(seed, SCHED_STREAM);
    }
    fn schedule(&mut self, obs: &Observation<'_>, out: &mut Vec<Grant>) {
        self.scratch.clear();
        self.scratch.extend(
            obs.bs
                .vehicles()
                .iter()
                .enumerate()
                .filter(|(_, v)| v.active)
                .map(|(i, _)| i as u32),
        );
        let k = obs.rbs.min(self.scratch.len());
        for n in 0..k {
            let j = n + self.rng.below(self.scratch.len() - n);
            self.scratch.swap(n, j);
            out.push(Grant {
                vehicle: VehicleId(self.scratch[n]),
                rb: RbId::from_index(n),
            });
        }
    }
}
