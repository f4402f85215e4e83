//! Learned decoding: how an actor's continuous outputs become a slot's decisions, one path for
//! the simulator and the server (DESIGN.md §2: one decision interface, learned and analytic
//! alike).
//!
//! Paper §III-A ("General Setup"): the next hop is the argmax over the feasible adjacent
//! directions, RBs go by a greedy matching that keeps C1/C2 (§II-B). We add alternatives a
//! policy file can name: an RB ranking relative to the CV's staleness ([`RbDecoding`]), a
//! next-hop decoding that corrects an analytic router ([`RouteDecoding`], `residual`) and a
//! guard that narrows it ([`RouteGuard`]).
//!
//! - [`rb`] — a CV's RB priority from its output;
//! - [`route`] — which next-hop decoding, and the paper's masked argmax;
//! - [`costs`] — [`DirectionCosts`], the base router's costs out of an intersection;
//! - [`residual`] — the residual pick and its per-slot base router;
//! - [`guard`] — [`RouteGuard`];
//! - [`slot`] — [`SlotDecoder`] and [`PreparedDecision`]: prepare under the server's cell lock,
//!   pick off it; the simulator makes the same calls;
//! - [`actions`] — whole-slot decoding of per-vehicle and central outputs into an `Action`.
//!
//! Pure: no I/O, no tch.

pub mod actions;
pub mod costs;
pub mod guard;
pub mod rb;
pub mod residual;
pub mod route;
pub mod slot;

pub use actions::{decode_central, decode_per_vehicle, PerVehicleDecoding};
pub use costs::DirectionCosts;
pub use guard::RouteGuard;
pub use rb::RbDecoding;
pub use residual::residual_pick;
pub use route::{masked_argmax, min_direction, AoiPenalty, RouteDecoding};
pub use slot::{PreparedDecision, SlotDecoder};

/// Networks and estimates the decoding tests share.
#[cfg(test)]
pub(crate) mod test_grid {
    use crate::model::network::GridSpec;
    use crate::model::{LinkEstimate, Network};
    use crate::sim::{Environment, Scenario};

    /// 5 × 5 with square blocks: 25 intersections, 80 links; id = row · 5 + column, north is
    /// the next row.
    pub fn grid() -> Network {
        Network::grid(GridSpec {
            rows: 5,
            cols: 5,
            block_x_m: 250.0,
            block_y_m: 250.0,
            ..GridSpec::default()
        })
        .expect("grid")
    }

    /// Estimates with travel time `t[l]` on link `l`, no flow and fresh.
    pub fn estimates(net: &Network, t: &[f64]) -> Vec<LinkEstimate> {
        net.links()
            .iter()
            .zip(t)
            .map(|(l, &tt)| LinkEstimate {
                flow: 0.0,
                capacity: l.capacity,
                travel_time_s: tt,
                travel_time_std_s: 0.0,
                aoi_sum_slots: 0.0,
                mean_aoi_s: 0.0,
            })
            .collect()
    }

    /// The default scenario's environment (the paper's 4 × 4 grid, 40 CVs).
    pub fn env() -> Environment {
        Environment::new(Scenario::from_toml("name = \"e\"", std::path::Path::new(".")).unwrap())
            .unwrap()
    }
}
