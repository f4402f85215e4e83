//! The world model: pure values and functions, no I/O, no async, no tensors.
//!
//! Paper symbols map onto these modules as documented in `docs/MODEL.md`: the road network
//! ([`network`]), BPR and the BS estimators ([`traffic`]), AoI ([`aoi`]), the BS's knowledge
//! ([`bs`]), RB grants ([`radio`]), shortest paths ([`routing`]), the roads the BS believes slowed
//! ([`watch`]), and deterministic randomness ([`rng`]). The simulator (`crate::sim`) and the server both run on these.

pub mod aoi;
pub mod bs;
pub mod cells;
pub mod ids;
pub mod network;
pub mod network_json;
pub mod probe;
pub mod radio;
pub mod rng;
pub mod routing;
pub mod snap;
pub mod sumo_net;
pub mod traffic;
pub mod watch;

pub use bs::{BsConfig, BsVehicle, BsView, Position};
pub use ids::{Direction, IntersectionId, LinkId, RbId, RoadId, VehicleId};
pub use network::{BannedTurn, GridSpec, Network, NetworkError};
pub use radio::{Grant, GrantError};
pub use traffic::{Bpr, Estimator, LinkEstimate};
