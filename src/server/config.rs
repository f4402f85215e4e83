//! Server configuration and its errors.
//!
//! [`ServerConfig`] is everything the server needs besides its listeners: the scenario (network,
//! radio, estimator, policy parameters), the slot clock, the analytic router and scheduler, and
//! the acceptance windows for reports. [`CellError`] is what a cell operation can refuse with;
//! `crate::server::grpc` maps it onto gRPC status codes.

use super::secret::{DatabaseUrl, Secret};
use crate::sim::Scenario;
use std::path::PathBuf;
use std::time::Duration;
use thiserror::Error;

/// The shortest admin token the server accepts, in bytes (`openssl rand -hex 32` gives 64).
pub const MIN_ADMIN_TOKEN_BYTES: usize = 32;

/// The default largest policy file a swap loads: 64 MiB (the shipped policy is well under 1 MiB).
pub const DEFAULT_POLICY_MAX_BYTES: u64 = 64 * 1024 * 1024;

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
    /// Overrides the route guard of every learned policy the server loads (`--route-guard`,
    /// as `agdrp evaluate --route-guard`); None: each file's own. A policy it cannot apply to
    /// (not a residual decoding) is refused.
    pub route_guard: Option<crate::policy::decode::RouteGuard>,
    /// Bearer token of the admin API (`AGDRP_ADMIN_TOKEN`, at least [`MIN_ADMIN_TOKEN_BYTES`]
    /// visible ASCII bytes); None: admin calls are refused. Never printed (`[redacted]`).
    pub admin_token: Option<Secret>,
    /// When a peer whose admin calls keep failing is refused, and for how long.
    pub admin_guard: super::admin_guard::GuardConfig,
    /// The only directory a policy swap may load a file from (`--policy-dir`); None: file
    /// swaps are refused (router names still work). See `crate::server::policy_dir`.
    pub policy_dir: Option<PathBuf>,
    /// Largest policy file a swap loads, in bytes (`--policy-max-bytes`).
    pub policy_max_bytes: u64,
    /// Database URL (`sqlite://PATH`, `postgres://…`); None: nothing is persisted. Printed
    /// with its password redacted.
    pub database: Option<DatabaseUrl>,
    /// A reported point farther than this from every road is refused (map matching).
    pub snap_tolerance_m: f64,
    /// How often a per-link snapshot is recorded.
    pub snapshot_interval: Duration,
    /// The store writer's queue, batch size and flush interval.
    pub writer: crate::store::WriterConfig,
    /// When an answer waits for its record, and the bounds on what the database may hold up.
    pub durability: super::durability::DurabilityConfig,
    /// How long each table's rows are kept, and how often old ones are deleted.
    pub retention: crate::store::Retention,
    /// Who may attach and how fast (docs/SECURITY.md).
    pub limits: VehicleLimits,
    /// TLS for the gRPC port (None: plaintext, e.g. behind a TLS-terminating proxy).
    pub tls: Option<super::tls::TlsConfig>,
    /// How much the two listeners take on before they shed (docs/OVERLOAD.md).
    pub transport: super::limits::TransportLimits,
}

/// The checks that keep one client from hurting the others (docs/SECURITY.md).
#[derive(Clone, Debug, PartialEq)]
pub struct VehicleLimits {
    /// Vehicles attached to the cell at most (None: 4× the scenario's fleet).
    pub max_vehicles: Option<usize>,
    /// Vehicles attached from one peer address at most (None: the scenario's fleet, so one
    /// load generator can drive it; lower it where each vehicle has its own address).
    pub max_vehicles_per_peer: Option<usize>,
    /// Attaches per second one peer earns, beyond its first `max_vehicles_per_peer`.
    pub attach_rate_per_peer: f64,
    /// A report's speed, and the speed implied by two consecutive positions, may not exceed
    /// this many times the network's fastest free-flow speed.
    pub speed_factor: f64,
    /// Distance (m) any report may be from where the speed limit allows: GNSS error and map
    /// matching.
    pub position_slack_m: f64,
    /// A report's `seq` may be at most this far above the last accepted one (the first
    /// report's: above 0), so one report cannot lock a vehicle out.
    pub max_seq_step: u64,
    /// A vehicle that has never reported is detached after leaving this many grants unused
    /// while its grant stream was open, once a silence timeout has passed since the first
    /// (0: never; the default — under overload it would turn late reports into evictions).
    pub unused_grants_to_evict: u32,
}

impl Default for VehicleLimits {
    fn default() -> Self {
        VehicleLimits {
            max_vehicles: None,
            max_vehicles_per_peer: None,
            attach_rate_per_peer: 1.0,
            speed_factor: 2.0,
            position_slack_m: 30.0,
            max_seq_step: 1_000_000,
            unused_grants_to_evict: 0,
        }
    }
}

impl VehicleLimits {
    /// The cell's cap and the per-peer cap for a scenario fleet of `fleet` vehicles.
    pub fn caps(&self, fleet: usize) -> (usize, usize) {
        let fleet = fleet.max(1);
        (
            self.max_vehicles.unwrap_or(4 * fleet),
            self.max_vehicles_per_peer.unwrap_or(fleet),
        )
    }

    /// Checks the numbers.
    pub fn validate(&self) -> Result<(), ServerError> {
        let bad =
            |what: &str, v: f64| Err(ServerError::Config(format!("{what} = {v} is out of range")));
        if self.max_vehicles == Some(0) {
            return bad("max_vehicles", 0.0);
        }
        if self.max_vehicles_per_peer == Some(0) {
            return bad("max_vehicles_per_peer", 0.0);
        }
        if !(self.attach_rate_per_peer.is_finite() && self.attach_rate_per_peer >= 0.0) {
            return bad("attach_rate_per_peer", self.attach_rate_per_peer);
        }
        if !(self.speed_factor.is_finite() && self.speed_factor >= 1.0) {
            return bad("speed_factor", self.speed_factor);
        }
        if !(self.position_slack_m.is_finite() && self.position_slack_m >= 0.0) {
            return bad("position_slack_m", self.position_slack_m);
        }
        if self.max_seq_step == 0 {
            return bad("max_seq_step", 0.0);
        }
        Ok(())
    }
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
            route_guard: None,
            worker: super::policy::WorkerConfig::default(),
            admin_token: None,
            admin_guard: super::admin_guard::GuardConfig::default(),
            policy_dir: None,
            policy_max_bytes: DEFAULT_POLICY_MAX_BYTES,
            database: None,
            snapshot_interval: Duration::from_secs(10),
            snap_tolerance_m: 15.0,
            writer: crate::store::WriterConfig::default(),
            durability: Default::default(),
            retention: Default::default(),
            limits: VehicleLimits::default(),
            tls: None,
            transport: super::limits::TransportLimits::default(),
        }
    }

    /// The most vehicles the cell admits (`VehicleLimits::caps` of the scenario's fleet).
    pub fn max_vehicles(&self) -> usize {
        self.limits.caps(self.scenario.fleet.vehicles).0
    }

    /// The gRPC caps, their vehicle-derived defaults filled in.
    pub fn grpc_caps(&self) -> super::limits::GrpcCaps {
        self.transport.grpc_caps(self.max_vehicles())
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
        if let Some(t) = &self.admin_token {
            check_admin_token(t.expose())?;
        }
        if self.policy_max_bytes == 0 {
            return Err(bad("policy_max_bytes", 0.0));
        }
        if let Some(dir) = &self.policy_dir {
            if !dir.is_dir() {
                return Err(ServerError::Config(format!(
                    "the policy directory {dir:?} is not a directory (--policy-dir)"
                )));
            }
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
        self.durability.validate()?;
        self.transport.validate()?;
        self.limits.validate()
    }
}

/// An admin token the server accepts: at least [`MIN_ADMIN_TOKEN_BYTES`] bytes, all visible
/// ASCII (what an `authorization` header can carry). The message never shows the token.
fn check_admin_token(t: &str) -> Result<(), ServerError> {
    if t.len() < MIN_ADMIN_TOKEN_BYTES {
        return Err(ServerError::Config(format!(
            "AGDRP_ADMIN_TOKEN is {} bytes; it must be at least {MIN_ADMIN_TOKEN_BYTES} \
             (e.g. `openssl rand -hex 32`), or unset to refuse admin calls",
            t.len()
        )));
    }
    if !t.bytes().all(|b| b.is_ascii_graphic()) {
        return Err(ServerError::Config(
            "AGDRP_ADMIN_TOKEN must be visible ASCII only (no spaces or control characters), \
             as an `Authorization: Bearer` header carries it"
                .into(),
        ));
    }
    Ok(())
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
    /// The call carries no session token (UNAUTHENTICATED).
    #[error("{0}")]
    Unauthenticated(String),
    /// The credential does not speak for this vehicle (PERMISSION_DENIED).
    #[error("{0}")]
    PermissionDenied(String),
    /// A limit was reached (RESOURCE_EXHAUSTED).
    #[error("{0}")]
    ResourceExhausted(String),
    /// The server is shutting down (UNAVAILABLE).
    #[error("the server is shutting down")]
    Unavailable,
    /// The call's record cannot be kept or was not committed in time; nothing changed, or
    /// what changed was taken back (UNAVAILABLE: retry).
    #[error("{0}")]
    StoreBehind(String),
    /// A bug or a failing policy; the detail is logged, never sent (INTERNAL).
    #[error("internal error: {0}")]
    Internal(String),
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> ServerConfig {
        ServerConfig::new(crate::cli::load_scenario("tiny").expect("the built-in tiny scenario"))
    }

    #[test]
    fn admin_tokens_shorter_than_32_bytes_or_not_visible_ascii_are_refused() {
        let mut cfg = config();
        for bad in [
            "short-token",
            &"x".repeat(31),
            &format!("{} x", "y".repeat(40)),
        ] {
            cfg.admin_token = Some(bad.into());
            let e = cfg.validate().unwrap_err().to_string();
            assert!(e.contains("AGDRP_ADMIN_TOKEN"), "{e}");
            assert!(!e.contains(bad), "the message shows no token: {e}");
        }
        cfg.admin_token = Some("x".repeat(32).into());
        cfg.validate().unwrap();
    }

    #[test]
    fn debug_shows_neither_the_token_nor_the_database_password() {
        let mut cfg = config();
        cfg.admin_token = Some("the-admin-token-0123456789abcdef0123".into());
        cfg.database = Some("postgres://agdrp:hunter2@db:5432/agdrp".into());
        let shown = format!("{cfg:?}");
        assert!(!shown.contains("the-admin-token"), "{shown}");
        assert!(!shown.contains("hunter2"), "{shown}");
        assert!(
            shown.contains("[redacted]") && shown.contains("db:5432"),
            "{shown}"
        );
    }

    #[test]
    fn the_policy_directory_must_be_a_directory_and_the_cap_positive() {
        let mut cfg = config();
        cfg.policy_dir = Some("/no/such/dir".into());
        assert!(cfg
            .validate()
            .unwrap_err()
            .to_string()
            .contains("--policy-dir"));
        cfg.policy_dir = Some(std::env::temp_dir());
        cfg.validate().unwrap();
        cfg.policy_max_bytes = 0;
        assert!(cfg.validate().is_err());
    }
}
