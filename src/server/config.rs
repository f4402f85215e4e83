//! Server configuration and its errors.
//!
//! [`ServerConfig`] is everything the server needs besides its listeners: the scenario (network,
//! radio, estimator, policy parameters), the slot clock, the analytic router and scheduler, and
//! the acceptance windows for reports. [`CellError`] is what a cell operation can refuse with;
//! `crate::server::grpc` maps it onto gRPC status codes.

use crate::sim::Scenario;
use std::time::Duration;
use thiserror::Error;

/// How the server runs.
#[derive(Clone, Debug)]
pub struct ServerConfig {
    pub scenario: Scenario,
    /// Slot length in model time (ms); defaults to the scenario's `slot_ms`.
    pub slot_ms: f64,
    /// The slot clock runs this many times faster than real time (physics unchanged).
    pub time_scale: f64,
    /// Analytic router for next hops (`crate::policy::ROUTERS`, `oracle` excepted).
    pub router: String,
    /// RB scheduler run every slot (`crate::policy::SCHEDULERS`).
    pub scheduler: String,
    /// A report's `vehicle_time_ms` must be within this of the server's clock.
    pub report_window: Duration,
    /// A grant for slot s may be reported on until slot s + this (transmission delay).
    pub grant_grace_slots: u64,
    /// A vehicle not heard from (attach, report, next hop, grants) for this long is detached.
    pub silence_timeout: Duration,
    /// Capacity of each vehicle's grant stream (grants beyond it are dropped and counted).
    pub grant_buffer: usize,
    /// How long in-flight calls get to finish on shutdown.
    pub shutdown_grace: Duration,
    /// A learned per-vehicle policy file (`.safetensors` or TorchScript `.pt`) answering next
    /// hops, with `router` as its fallback; None: `router` answers them.
    pub policy: Option<std::path::PathBuf>,
    /// Device of the learned policy (`auto`, `cpu`, `cuda`, `cuda:N`): on `cpu` a policy
    /// file's actor runs in plain Rust (`agdrp-mlp`), on CUDA through libtorch.
    pub device: String,
    /// Queue, batch size and latency budget of the learned policy's thread.
    pub worker: super::policy::WorkerConfig,
    /// Bearer token of the admin API (`AGDRP_ADMIN_TOKEN`); None: admin calls are refused.
    pub admin_token: Option<String>,
    /// Database URL (`sqlite://PATH`, `postgres://…`); None: nothing is persisted.
    pub database: Option<String>,
    /// A reported point farther than this from every road is refused (map matching).
    pub snap_tolerance_m: f64,
    /// How often a per-link snapshot is recorded.
    pub snapshot_interval: Duration,
    /// The store writer's queue, batch size and flush interval.
    pub writer: crate::store::WriterConfig,
}

impl ServerConfig {
    /// Defaults for `scenario`: its slot length, real time, `aoi-aware` + `round-robin`.
    pub fn new(scenario: Scenario) -> Self {
        ServerConfig {
            slot_ms: scenario.slot_ms,
            scenario,
            time_scale: 1.0,
            router: "aoi-aware".into(),
            scheduler: "round-robin".into(),
            report_window: Duration::from_secs(10),
            grant_grace_slots: 1,
            silence_timeout: Duration::from_secs(30),
            grant_buffer: 64,
            shutdown_grace: Duration::from_secs(5),
            policy: None,
            device: "cpu".into(),
            worker: super::policy::WorkerConfig::default(),
            admin_token: None,
            database: None,
            snapshot_interval: Duration::from_secs(10),
            snap_tolerance_m: 15.0,
            writer: crate::store::WriterConfig::default(),
        }
    }

    /// The wall-clock period of one slot.
    pub fn slot_period(&self) -> Duration {
        Duration::from_secs_f64(self.slot_ms / 1000.0 / self.time_scale)
    }

    /// Checks the numbers (names are checked when the cell is built).
    pub fn validate(&self) -> Result<(), ServerError> {
        let bad = |what: &str, v: f64| ServerError::Config(format!("{what} = {v} is out of range"));
        if !(self.slot_ms.is_finite() && self.slot_ms > 0.0 && self.slot_ms <= 3_600_000.0) {
            return Err(bad("slot_ms", self.slot_ms));
        }
        if !(self.time_scale.is_finite() && self.time_scale > 0.0 && self.time_scale <= 10_000.0) {
            return Err(bad("time_scale", self.time_scale));
        }
        if self.slot_period() < Duration::from_micros(100) {
            return Err(ServerError::Config(format!(
                "slot_ms / time_scale = {:?} is below the 100 µs the clock can keep",
                self.slot_period()
            )));
        }
        if self.worker.batch_window > Duration::from_secs(1) {
            return Err(ServerError::Config(format!(
                "policy batch window {:?} is above 1 s",
                self.worker.batch_window
            )));
        }
        if self.worker.budget.is_zero() || self.worker.queue == 0 || self.worker.max_batch == 0 {
            return Err(ServerError::Config(format!(
                "policy worker: budget {:?}, queue {}, max_batch {} must all be > 0",
                self.worker.budget, self.worker.queue, self.worker.max_batch
            )));
        }
        if self
            .admin_token
            .as_deref()
            .is_some_and(|t| t.trim().len() < 8)
        {
            return Err(ServerError::Config(
                "AGDRP_ADMIN_TOKEN must be at least 8 characters (or unset to refuse admin calls)"
                    .into(),
            ));
        }
        if !(self.snap_tolerance_m.is_finite() && self.snap_tolerance_m > 0.0) {
            return Err(bad("snap_tolerance_m", self.snap_tolerance_m));
        }
        if self.snapshot_interval < Duration::from_millis(100) {
            return Err(ServerError::Config(format!(
                "snapshot interval {:?} is below 100 ms",
                self.snapshot_interval
            )));
        }
        if self.grant_buffer == 0 {
            return Err(bad("grant_buffer", 0.0));
        }
        Ok(())
    }
}

/// Why the server could not start or stopped with an error.
#[derive(Debug, Error)]
pub enum ServerError {
    #[error("configuration: {0}")]
    Config(String),
    #[error("gRPC transport: {0}")]
    Transport(#[from] tonic::transport::Error),
    #[error("I/O: {0}")]
    Io(#[from] std::io::Error),
}

/// Why a cell operation was refused; each maps to one gRPC status code.
#[derive(Clone, Debug, Error, PartialEq, Eq)]
pub enum CellError {
    /// A malformed field (INVALID_ARGUMENT).
    #[error("{0}")]
    InvalidArgument(#[from] crate::api::convert::FieldError),
    /// No such attached vehicle (NOT_FOUND).
    #[error("vehicle {0:?} is not attached")]
    NotFound(String),
    /// The vehicle id is taken (ALREADY_EXISTS).
    #[error("vehicle {0:?} is already attached")]
    AlreadyExists(String),
    /// Well-formed but refused in the current state (FAILED_PRECONDITION).
    #[error("{0}")]
    FailedPrecondition(String),
    /// The server is shutting down (UNAVAILABLE).
    #[error("the server is shutting down")]
    Unavailable,
    /// A bug or a failing policy; the detail is logged, never sent (INTERNAL).
    #[error("internal error: {0}")]
    Internal(String),
}
