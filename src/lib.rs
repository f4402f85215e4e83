//! agdrp — AoI-guaranteed dynamic route planning for connected vehicles.
//!
//! A base-station-side routing controller: the BS grants radio resource blocks so vehicles can
//! report, knows the roads only as fresh as those reports (their Age of Information), and tells
//! each vehicle where to go at every intersection. See `README.md` and `docs/`.
//!
//! - [`model`]: the pure world model (network, BPR, AoI, BS estimates, RB grants, routing);
//! - [`sim`]: scenarios and the discrete-time simulator;
//! - [`policy`]: the one decision interface, the analytic policies and the learned outputs'
//!   encoding and decoding;
//! - [`agent`]: the learned policies — DDPG and SAC training on tch, policy files, the
//!   checkpointed run directory, checkpoint selection;
//! - [`report`]: experiment summaries and the paper's figures as SVG;
//! - [`api`]: the gRPC API (`agdrp.v1`) and its validated conversions;
//! - [`server`]: the base-station server — the live cell (`server::cell`, the one owner of
//!   its state, telling the rest through one event stream), the slot clock, gRPC, REST, the
//!   dashboard, metrics, persistence;
//! - [`store`]: persistence (SQLite or PostgreSQL via sqlx) and the batching store writer;
//! - [`loadgen`]: the simulator's fleet as real gRPC clients of a running server;
//! - [`cli`]: the command-line front end used by the `agdrp` binary.

pub mod agent;
pub mod api;
pub mod cli;
pub mod loadgen;
pub mod model;
pub mod policy;
pub mod report;
pub mod server;
pub mod sim;
pub mod store;
