//! Link travel times: the BPR function (paper eq. 3) and the BS's estimators of it.
//!
//! The truth uses [`Bpr::travel_time`] with the true flow and capacity. The BS only has its
//! stale picture (see [`super::bs`]) and estimates with one of two [`Estimator`]s:
//!
//! - `noisy` (default): `Ĉ = max(floor, C + ΔC)`, `ΔC ~ N(0, (κ·Ā)²)` with Ā the mean AoI in
//!   seconds of the CVs the BS places on the link, and `T̂ = ft·(1 + α(F̂/Ĉ)^β)`. This keeps the
//!   paper's two ideas (stale flow, AoI-scaled capacity noise) in a form that stays finite; the
//!   paper's footnote form `Ĉ = C_max − F̂` diverges at `F̂ = C_max`.
//! - `paper-code`: reproduces the paper's published code for faithful comparison:
//!   `est_cap = C − F̂ − ΔM·⌊mean road AoI / AoI_max⌋`, `T̂ = ft·(1 + α(F̂/est_cap)^β)` while
//!   `est_cap > 0`, else `T̂ = 5·ft·(1 + 0.15·F̂⁴)`. Deterministic (no noise).

use serde::{Deserialize, Serialize};

/// Bureau of Public Roads link performance function, `T = ft·(1 + α (F/C)^β)`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Bpr {
    pub alpha: f64,
    pub beta: f64,
}

impl Default for Bpr {
    fn default() -> Self {
        Bpr {
            alpha: 0.15,
            beta: 4.0,
        }
    }
}

impl Bpr {
    /// The congestion factor `1 + α (F/C)^β` (≥ 1 for valid parameters).
    #[inline]
    pub fn factor(&self, flow: f64, capacity: f64) -> f64 {
        let x = flow / capacity;
        let p = if self.beta == 4.0 {
            let x2 = x * x;
            x2 * x2
        } else {
            x.powf(self.beta)
        };
        1.0 + self.alpha * p
    }

    /// Travel time of a link with free-flow time `ft`.
    #[inline]
    pub fn travel_time(&self, ft: f64, flow: f64, capacity: f64) -> f64 {
        ft * self.factor(flow, capacity)
    }

    /// ∂T/∂C, used to turn capacity uncertainty into travel-time uncertainty.
    #[inline]
    fn d_time_d_capacity(&self, ft: f64, flow: f64, capacity: f64) -> f64 {
        if flow <= 0.0 {
            return 0.0;
        }
        -ft * self.alpha * self.beta * (flow / capacity).powf(self.beta) / capacity
    }
}

/// Which BS estimator a scenario uses (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum Estimator {
    Noisy {
        /// κ: standard deviation of ΔC per second of mean AoI.
        kappa: f64,
        /// Lower clip of Ĉ, keeps T̂ finite.
        capacity_floor: f64,
    },
    PaperCode {
        /// ΔM (published code: 2).
        delta_m: f64,
        /// AoI_max in slots (published code: 10).
        aoi_max_slots: f64,
    },
}

/// What the BS believes about one link.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LinkEstimate {
    /// F̂: CVs whose last report places them on the link.
    pub flow: f64,
    /// Ĉ.
    pub capacity: f64,
    /// T̂ in seconds, for the nominal vehicle.
    pub travel_time_s: f64,
    /// One standard deviation of T̂ implied by the AoI-scaled capacity noise (0 for paper-code).
    pub travel_time_std_s: f64,
    /// Link AoI as the BS sees it: Σ AoI (slots) of the CVs it places on the link (eq. 2).
    pub aoi_sum_slots: f64,
    /// Mean AoI (seconds) of those CVs; 0 when none.
    pub mean_aoi_s: f64,
}

/// Inputs of one link estimate (plain numbers, so the estimator is testable on its own).
#[derive(Clone, Copy, Debug)]
pub struct EstimateInput {
    pub free_flow_s: f64,
    pub capacity: f64,
    pub flow_hat: f64,
    pub aoi_sum_slots: f64,
    pub slot_s: f64,
    /// Mean over roads of the BS's road AoI (slots); used by `paper-code` only.
    pub mean_road_aoi_slots: f64,
    /// A standard normal draw for this link and slot (used by `noisy` only).
    pub z: f64,
}

impl Estimator {
    /// Computes the BS's estimate for one link.
    pub fn estimate(&self, bpr: &Bpr, i: &EstimateInput) -> LinkEstimate {
        let mean_aoi_s = if i.flow_hat > 0.0 {
            i.aoi_sum_slots / i.flow_hat * i.slot_s
        } else {
            0.0
        };
        let (capacity, travel_time_s, travel_time_std_s) = match *self {
            Estimator::Noisy {
                kappa,
                capacity_floor,
            } => {
                let sigma = kappa * mean_aoi_s;
                let c = (i.capacity + sigma * i.z).max(capacity_floor);
                let t = bpr.travel_time(i.free_flow_s, i.flow_hat, c);
                let std = (bpr.d_time_d_capacity(i.free_flow_s, i.flow_hat, c) * sigma).abs();
                (c, t, std)
            }
            Estimator::PaperCode {
                delta_m,
                aoi_max_slots,
            } => {
                let c = i.capacity
                    - i.flow_hat
                    - delta_m * (i.mean_road_aoi_slots / aoi_max_slots).floor();
                let t = if c > 0.0 {
                    bpr.travel_time(i.free_flow_s, i.flow_hat, c)
                } else {
                    5.0 * i.free_flow_s * (1.0 + 0.15 * i.flow_hat.powi(4))
                };
                (c, t, 0.0)
            }
        };
        LinkEstimate {
            flow: i.flow_hat,
            capacity,
            travel_time_s,
            travel_time_std_s,
            aoi_sum_slots: i.aoi_sum_slots,
            mean_aoi_s,
        }
    }

    /// Whether the estimate draws noise (lets callers skip the draw).
    pub fn is_noisy(&self) -> bool {
        matches!(self, Estimator::Noisy { kappa, .. } if *kappa > 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn input(flow: f64, aoi: f64, z: f64) -> EstimateInput {
        EstimateInput {
            free_flow_s: 18.0,
            capacity: 4.0,
            flow_hat: flow,
            aoi_sum_slots: aoi,
            slot_s: 0.1,
            mean_road_aoi_slots: 0.0,
            z,
        }
    }

    #[test]
    fn bpr_at_capacity_adds_alpha() {
        let b = Bpr::default();
        assert!((b.travel_time(18.0, 4.0, 4.0) - 18.0 * 1.15).abs() < 1e-12);
        assert_eq!(b.travel_time(18.0, 0.0, 4.0), 18.0);
        let general = Bpr {
            alpha: 0.15,
            beta: 4.000_000_1,
        };
        assert!((general.factor(2.0, 4.0) - b.factor(2.0, 4.0)).abs() < 1e-6);
    }

    proptest! {
        #[test]
        fn bpr_is_monotone_in_flow(f in 0.0f64..100.0, df in 0.0f64..10.0, c in 0.5f64..20.0) {
            let b = Bpr::default();
            prop_assert!(b.travel_time(18.0, f + df, c) >= b.travel_time(18.0, f, c));
        }

        #[test]
        fn the_noisy_estimate_is_finite_and_positive(
            f in 0.0f64..50.0, aoi in 0.0f64..1e4, z in -8.0f64..8.0,
        ) {
            let e = Estimator::Noisy { kappa: 0.5, capacity_floor: 0.5 }
                .estimate(&Bpr::default(), &input(f, aoi * f, z));
            prop_assert!(e.capacity >= 0.5);
            prop_assert!(e.travel_time_s.is_finite() && e.travel_time_s >= 18.0);
            prop_assert!(e.travel_time_std_s.is_finite() && e.travel_time_std_s >= 0.0);
        }
    }

    #[test]
    fn fresh_information_gives_the_exact_capacity() {
        let e = Estimator::Noisy {
            kappa: 0.5,
            capacity_floor: 0.5,
        };
        let est = e.estimate(&Bpr::default(), &input(2.0, 0.0, 3.0));
        assert_eq!(est.capacity, 4.0);
        assert_eq!(est.travel_time_std_s, 0.0);
        let stale = e.estimate(&Bpr::default(), &input(2.0, 200.0, 1.0));
        assert!((stale.mean_aoi_s - 10.0).abs() < 1e-12);
        assert!((stale.capacity - 9.0).abs() < 1e-12);
    }

    #[test]
    fn the_paper_code_estimator_matches_its_published_form() {
        let e = Estimator::PaperCode {
            delta_m: 2.0,
            aoi_max_slots: 10.0,
        };
        let mut i = input(1.0, 0.0, 0.0);
        i.mean_road_aoi_slots = 12.0; // floor(1.2) = 1 → est_cap = 4 − 1 − 2 = 1
        let est = e.estimate(&Bpr::default(), &i);
        assert_eq!(est.capacity, 1.0);
        assert!((est.travel_time_s - 18.0 * 1.15).abs() < 1e-12);
        i.flow_hat = 3.0; // est_cap = 4 − 3 − 2 < 0 → 5·ft·(1 + 0.15·F⁴)
        let est = e.estimate(&Bpr::default(), &i);
        assert!((est.travel_time_s - 5.0 * 18.0 * (1.0 + 0.15 * 81.0)).abs() < 1e-9);
    }
}
