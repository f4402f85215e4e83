//! The offline simulator: scenarios, the environment, metrics and episode runner.
//! Pure: no tokio, tonic, axum, sqlx or tch.

pub mod demand;
pub mod env;
pub mod fcd;
pub mod incidents;
pub mod journey;
pub mod metrics;
pub mod runner;
pub mod scenario;
pub mod seeds;
pub mod tripinfo;
pub mod trips;

pub use env::{ActionError, Environment, StepInfo, StepResult};
pub use metrics::{EpisodeMetrics, TraceRow};
pub use runner::{run_episode, RunError, RunSummary};
pub use scenario::{RewardScales, Scenario, ScenarioError};
pub use seeds::{parse_seeds, Seeds};
