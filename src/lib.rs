//! agdrp — AoI-guaranteed dynamic route planning for connected vehicles.
//!
//! A base-station-side routing controller: the BS grants radio resource blocks so vehicles can
//! report, knows the roads only as fresh as those reports (their Age of Information), and tells
//! each vehicle where to go at every intersection. See `README.md` and `docs/`.
//!
//! - [`model`]: the pure world model (network, BPR, AoI, BS estimates, RB grants, routing);
//! - [`sim`]: scenarios and the discrete-time simulator;
//! - [`policy`]: the one decision interface and the analytic policies;
//! - [`report`]: experiment summaries and the paper's figures as SVG;
//! - [`cli`]: the command-line front end used by the `agdrp` binary.

pub mod agent;
pub mod cli;
pub mod model;
pub mod policy;
pub mod report;
pub mod sim;
