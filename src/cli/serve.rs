//! `agdrp serve`: run the base-station server until SIGINT or SIGTERM.
//!
//! Builds a tokio runtime here (`main` stays synchronous), binds the gRPC and HTTP listeners
//! (port 0 picks a free one; the bound addresses are logged), and runs `crate::server::run` with a shutdown
//! future on the signals. Logs go to stderr through `tracing` (`RUST_LOG`-style filter in
//! `AGDRP_LOG`, default `info`; `--log-json` for JSON lines). A clean shutdown exits 0.

use super::load_scenario;
use crate::policy::{ROUTERS, SCHEDULERS};
use crate::server::{Listeners, ServerConfig};
use anyhow::Context;
use clap::builder::PossibleValuesParser;
use clap::Args;
use std::net::SocketAddr;
use std::path::Path;
use std::time::Duration;

#[derive(Debug, Args)]
pub struct ServeArgs {
    /// Scenario file, or a built-in name (see `agdrp list`).
    #[arg(long, env = "AGDRP_SCENARIO", default_value = "paper")]
    pub scenario: String,
    /// gRPC listen address (port 0 picks a free port).
    #[arg(long, env = "AGDRP_GRPC", default_value = "127.0.0.1:50051")]
    pub grpc: SocketAddr,
    /// HTTP listen address for `/metrics`, `/healthz` and `/readyz` (port 0 picks a free port).
    #[arg(long, env = "AGDRP_HTTP", default_value = "127.0.0.1:8080")]
    pub http: SocketAddr,
    /// Slot length in ms (default: the scenario's `slot_ms`).
    #[arg(long, env = "AGDRP_SLOT_MS")]
    pub slot_ms: Option<f64>,
    /// Run the slot clock K× faster than real time (physics unchanged).
    #[arg(long, env = "AGDRP_TIME_SCALE", default_value_t = 1.0)]
    pub time_scale: f64,
    /// Next-hop policy: a per-vehicle or per-link policy file (`.safetensors`, TorchScript
    /// `.pt`), an analytic router name, or `auto` (the shipped policy if present — the
    /// per-link one on a network without a compass table — else `aoi-aware`).
    #[arg(long, env = "AGDRP_POLICY", default_value = "auto")]
    pub policy: String,
    /// The analytic router that stands in when a learned policy errors or misses its budget
    /// (default `aoi-aware`; with `--policy NAME` the router is NAME).
    #[arg(long, env = "AGDRP_ROUTER",
          value_parser = PossibleValuesParser::new(ROUTERS))]
    pub router: Option<String>,
    /// Device of a learned policy: auto, cpu (a policy file's actor in plain Rust), cuda or
    /// cuda:N (libtorch).
    #[arg(long, env = "AGDRP_DEVICE", default_value = "cpu")]
    pub device: String,
    /// Override the route guard of the learned policies this server loads (`none`,
    /// `downhill`: only next hops nearer the destination under the decoding's base costs; as
    /// `agdrp evaluate --route-guard`). Needs a residual policy; without it each file's own.
    #[arg(long, env = "AGDRP_ROUTE_GUARD")]
    pub route_guard: Option<crate::policy::decode::RouteGuard>,
    /// Latency budget of one learned decision, in ms; past it the fallback router answers.
    #[arg(long, env = "AGDRP_POLICY_BUDGET_MS", default_value_t = 20.0)]
    pub policy_budget_ms: f64,
    /// Most decisions the learned policy's thread runs as one batch.
    #[arg(long, env = "AGDRP_POLICY_BATCH", default_value_t = 256)]
    pub policy_batch: usize,
    /// Wait up to this many ms after a learned decision is queued for more to batch with it
    /// (0: run what is queued at once).
    #[arg(long, env = "AGDRP_POLICY_BATCH_WINDOW_MS", default_value_t = 0.0)]
    pub policy_batch_window_ms: f64,
    /// RB scheduler run every slot.
    #[arg(long, env = "AGDRP_SCHEDULER", default_value = "round-robin",
          value_parser = PossibleValuesParser::new(SCHEDULERS))]
    pub scheduler: String,
    /// A report's vehicle timestamp must be within this many ms of the server clock.
    #[arg(long, env = "AGDRP_REPORT_WINDOW_MS", default_value_t = 10_000)]
    pub report_window_ms: u64,
    /// Slots after its grant that a report may still use it.
    #[arg(long, env = "AGDRP_GRANT_GRACE_SLOTS", default_value_t = 1)]
    pub grant_grace_slots: u64,
    /// Detach a vehicle not heard from for this many seconds.
    #[arg(long, env = "AGDRP_SILENCE_TIMEOUT_S", default_value_t = 30.0)]
    pub silence_timeout_s: f64,
    /// Seconds in-flight calls get to finish on shutdown.
    #[arg(long, env = "AGDRP_SHUTDOWN_GRACE_S", default_value_t = 5.0)]
    pub shutdown_grace_s: f64,
    /// A reported point (`position.coordinates`) farther than this from every road, in
    /// metres, is refused.
    #[arg(long, env = "AGDRP_SNAP_TOLERANCE_M", default_value_t = 15.0)]
    pub snap_tolerance_m: f64,
    /// Database for trips, decisions, policy versions and road snapshots: `sqlite://PATH`
    /// (created, WAL) or `postgres://…`; `none` keeps nothing.
    #[arg(long, env = "DATABASE_URL", default_value = "sqlite://agdrp.db")]
    pub database: String,
    /// Seconds between two per-link road snapshots in the database.
    #[arg(long, env = "AGDRP_SNAPSHOT_INTERVAL_S", default_value_t = 10.0)]
    pub snapshot_interval_s: f64,
    /// When a trip's start or end is answered: `queued` (once its record is in the server's
    /// bounded queue; the database is never on the answer path) or `commit` (once its row has
    /// committed, by group commit; SQLite then syncs at each commit). docs/PERSISTENCE.md.
    #[arg(long, env = "AGDRP_DURABILITY", default_value = "queued")]
    pub durability: crate::server::durability::Durability,
    /// Records the server's durable queue holds in front of the database writer: what a slow
    /// or unreachable database can absorb before trip starts and ends are refused
    /// (UNAVAILABLE) and decisions' rows counted lost.
    #[arg(long, env = "AGDRP_STORE_QUEUE", default_value_t = 65_536)]
    pub store_queue: usize,
    /// Under `--durability commit`, how long a call waits for its row's commit before it is
    /// answered UNAVAILABLE (an attach is taken back first).
    #[arg(long, env = "AGDRP_COMMIT_TIMEOUT_MS", default_value_t = 2000)]
    pub commit_timeout_ms: u64,
    /// On shutdown, how long the writer goes on retrying an unavailable database before it
    /// counts what it holds as lost (agdrp_store_lost_total).
    #[arg(long, env = "AGDRP_STORE_DRAIN_TIMEOUT_S", default_value_t = 10.0)]
    pub store_drain_timeout_s: f64,
    /// After a restart, seconds a vehicle may `Resume` the trip the last run left open, from
    /// where it stands (0: no resume: open trips are closed as interrupted at the start and a
    /// shutdown ends the live ones). Needs a database.
    #[arg(long, env = "AGDRP_RESUME_WINDOW_S", default_value_t = 60.0)]
    pub resume_window_s: f64,
    /// Route decisions older than this many days are deleted (0: kept for ever).
    #[arg(long, env = "AGDRP_RETAIN_DECISIONS_DAYS", default_value_t = 30.0)]
    pub retain_decisions_days: f64,
    /// Road snapshot rows older than this many days are deleted (0: kept for ever).
    #[arg(long, env = "AGDRP_RETAIN_SNAPSHOTS_DAYS", default_value_t = 7.0)]
    pub retain_snapshots_days: f64,
    /// Ended trips that attached more than this many days ago are deleted (0, the default:
    /// trips are kept for ever; open trips are never deleted).
    #[arg(long, env = "AGDRP_RETAIN_TRIPS_DAYS", default_value_t = 0.0)]
    pub retain_trips_days: f64,
    /// Unloaded policy versions older than this many days are deleted (0, the default: kept).
    #[arg(long, env = "AGDRP_RETAIN_POLICY_VERSIONS_DAYS", default_value_t = 0.0)]
    pub retain_policy_versions_days: f64,
    /// Seconds between two retention passes (the first runs a minute after the start).
    #[arg(long, env = "AGDRP_RETENTION_INTERVAL_S", default_value_t = 3600.0)]
    pub retention_interval_s: f64,
    /// The only directory `SetPolicy` / `PUT /api/v1/policy` may load a policy file from
    /// (default: the directory of the policy file the server starts with; without one, file
    /// swaps are refused and router names still work).
    #[arg(long, env = "AGDRP_POLICY_DIR")]
    pub policy_dir: Option<std::path::PathBuf>,
    /// Largest policy file a swap loads, in bytes.
    #[arg(long, env = "AGDRP_POLICY_MAX_BYTES",
          default_value_t = crate::server::config::DEFAULT_POLICY_MAX_BYTES)]
    pub policy_max_bytes: u64,
    /// Log JSON lines instead of text.
    #[arg(long, env = "AGDRP_LOG_JSON")]
    pub log_json: bool,
    #[command(flatten)]
    pub guard: GuardArgs,
    #[command(flatten)]
    pub transport: super::serve_limits::TransportArgs,
    #[command(flatten)]
    pub cluster: super::serve_cluster::ClusterArgs,
}

/// Vehicle limits and transport security (docs/SECURITY.md).
#[derive(Debug, Args)]
pub struct GuardArgs {
    /// Vehicles attached to the cell at most (default: 4× the scenario's fleet).
    #[arg(long, env = "AGDRP_MAX_VEHICLES")]
    pub max_vehicles: Option<usize>,
    /// Vehicles attached from one peer address at most (default: the scenario's fleet).
    #[arg(long, env = "AGDRP_MAX_VEHICLES_PER_PEER")]
    pub max_vehicles_per_peer: Option<usize>,
    /// Attaches per second one peer address earns beyond its first --max-vehicles-per-peer.
    #[arg(long, env = "AGDRP_ATTACH_RATE_PER_PEER", default_value_t = 1.0)]
    pub attach_rate_per_peer: f64,
    /// A report's seq may be at most this far above the vehicle's last accepted one.
    #[arg(long, env = "AGDRP_MAX_SEQ_STEP", default_value_t = 1_000_000)]
    pub max_seq_step: u64,
    /// Reported and implied speeds may reach this many times the network's fastest
    /// free-flow speed.
    #[arg(long, env = "AGDRP_SPEED_FACTOR", default_value_t = 2.0)]
    pub speed_factor: f64,
    /// Metres a reported position may lie beyond what that speed allows (GNSS error).
    #[arg(long, env = "AGDRP_POSITION_SLACK_M", default_value_t = 30.0)]
    pub position_slack_m: f64,
    /// Detach a vehicle that never reported after it left this many grants unused (its
    /// stream open) and a silence timeout passed since the first; 0 (default): never.
    #[arg(long, env = "AGDRP_UNUSED_GRANTS_TO_EVICT", default_value_t = 0)]
    pub unused_grants_to_evict: u32,
    /// PEM certificate chain: the gRPC port speaks TLS (with --tls-key).
    #[arg(long, env = "AGDRP_TLS_CERT", requires = "tls_key")]
    pub tls_cert: Option<std::path::PathBuf>,
    /// PEM private key of --tls-cert.
    #[arg(long, env = "AGDRP_TLS_KEY", requires = "tls_cert")]
    pub tls_key: Option<std::path::PathBuf>,
    /// PEM CA of client certificates: mutual TLS, each certificate's SAN names the vehicle
    /// ids it may speak for (needs --tls-cert).
    #[arg(long, env = "AGDRP_TLS_CLIENT_CA", requires = "tls_cert")]
    pub tls_client_ca: Option<std::path::PathBuf>,
}

impl GuardArgs {
    /// Writes these flags into `cfg` (whose scenario gives the defaults).
    pub fn apply(&self, cfg: &mut ServerConfig) {
        let l = &mut cfg.limits;
        l.max_vehicles = self.max_vehicles;
        l.max_vehicles_per_peer = self.max_vehicles_per_peer;
        l.attach_rate_per_peer = self.attach_rate_per_peer;
        l.max_seq_step = self.max_seq_step;
        l.speed_factor = self.speed_factor;
        l.position_slack_m = self.position_slack_m;
        l.unused_grants_to_evict = self.unused_grants_to_evict;
        cfg.tls = match (&self.tls_cert, &self.tls_key) {
            (Some(cert), Some(key)) => Some(crate::server::tls::TlsConfig {
                cert: cert.clone(),
                key: key.clone(),
                client_ca: self.tls_client_ca.clone(),
            }),
            _ => None,
        };
    }
}

/// The policy shipped with the repository, used by `--policy auto` when present.
pub const SHIPPED_POLICY: &str = "policies/sac-agdrp-per-vehicle-paper.safetensors";

/// The per-link policy shipped with the repository: `--policy auto` on a network the
/// per-vehicle one cannot act on (a junction with two roads in one compass direction).
pub const SHIPPED_PER_LINK_POLICY: &str = "policies/sac-agdrp-per-link-paper.safetensors";

/// The shipped policy `--policy auto` serves on `scenario`'s network: the per-vehicle one where
/// the network has a compass table (the published figures' policy), else the per-link one.
fn shipped_for(scenario: &crate::sim::Scenario) -> &'static str {
    match scenario.build_network() {
        Ok(net) if net.compass().is_err() => SHIPPED_PER_LINK_POLICY,
        _ => SHIPPED_POLICY,
    }
}

fn seconds(name: &str, s: f64) -> anyhow::Result<Duration> {
    Duration::try_from_secs_f64(s).map_err(|_| anyhow::anyhow!("--{name} = {s} is out of range"))
}

/// The server configuration these flags describe.
pub fn config(args: &ServeArgs) -> anyhow::Result<ServerConfig> {
    let scenario = load_scenario(&args.scenario)?;
    let mut cfg = ServerConfig::new(scenario);
    if let Some(ms) = args.slot_ms {
        cfg.slot_ms = ms;
    }
    cfg.time_scale = args.time_scale;
    let fallback = args.router.clone();
    let chosen = match (args.policy.as_str(), &cfg.scenario.policy.serve) {
        ("auto", Some(p)) => {
            tracing::info!(policy = %p, "--policy auto: the scenario's policy.serve");
            p.clone()
        }
        (p, _) => p.to_owned(),
    };
    let shipped = shipped_for(&cfg.scenario);
    match chosen.as_str() {
        "auto" if std::path::Path::new(shipped).exists() => {
            cfg.policy = Some(shipped.into());
            cfg.router = fallback.unwrap_or_else(|| "aoi-aware".into());
        }
        "auto" => cfg.router = fallback.unwrap_or_else(|| "aoi-aware".into()),
        p => match crate::server::policy::PolicySpec::parse(p) {
            crate::server::policy::PolicySpec::Router(name) => {
                if let Some(r) = fallback.filter(|r| *r != name) {
                    anyhow::bail!("--policy {name} and --router {r} disagree: give one of them");
                }
                cfg.router = name;
            }
            crate::server::policy::PolicySpec::File(path) => {
                if !path.exists() {
                    anyhow::bail!(
                        "--policy {p:?}: no such file, and not a router name (routers: {})",
                        ROUTERS.join(", ")
                    );
                }
                cfg.policy = Some(path);
                cfg.router = fallback.unwrap_or_else(|| "aoi-aware".into());
            }
        },
    }
    if let (Some(g), None) = (args.route_guard, &cfg.policy) {
        anyhow::bail!(
            "--route-guard {g}: the server routes with the analytic router {} (a route guard needs a learned policy with a residual decoding)",
            cfg.router
        );
    }
    cfg.policy_dir = match &args.policy_dir {
        Some(dir) => Some(dir.clone()),
        // The directory of the policy file it starts with (`.` for a bare file name).
        None => cfg.policy.as_deref().and_then(Path::parent).map(|d| {
            if d.as_os_str().is_empty() {
                Path::new(".").to_path_buf()
            } else {
                d.to_path_buf()
            }
        }),
    };
    cfg.policy_max_bytes = args.policy_max_bytes;
    cfg.database = (args.database != "none").then(|| args.database.as_str().into());
    cfg.snapshot_interval = seconds("snapshot-interval-s", args.snapshot_interval_s)?;
    cfg.durability = crate::server::durability::DurabilityConfig {
        mode: args.durability,
        queue: args.store_queue,
        commit_timeout: Duration::from_millis(args.commit_timeout_ms),
        drain_timeout: seconds("store-drain-timeout-s", args.store_drain_timeout_s)?,
        resume_window: seconds("resume-window-s", args.resume_window_s)?,
    };
    let days = |flag: &str, d: f64| -> anyhow::Result<Option<Duration>> {
        if !(d.is_finite() && d >= 0.0) {
            anyhow::bail!("--{flag} = {d} must be a number of days >= 0 (0: keep for ever)");
        }
        Ok((d > 0.0).then(|| Duration::from_secs_f64(d * 86_400.0)))
    };
    cfg.retention = crate::store::Retention {
        decisions: days("retain-decisions-days", args.retain_decisions_days)?,
        snapshots: days("retain-snapshots-days", args.retain_snapshots_days)?,
        trips: days("retain-trips-days", args.retain_trips_days)?,
        policy_versions: days(
            "retain-policy-versions-days",
            args.retain_policy_versions_days,
        )?,
        interval: seconds("retention-interval-s", args.retention_interval_s)?,
        ..crate::store::Retention::default()
    };
    cfg.snap_tolerance_m = args.snap_tolerance_m;
    cfg.device = args.device.clone();
    cfg.route_guard = args.route_guard;
    cfg.worker.budget = Duration::try_from_secs_f64(args.policy_budget_ms / 1000.0)
        .ok()
        .filter(|d| !d.is_zero())
        .ok_or_else(|| {
            anyhow::anyhow!("--policy-budget-ms = {} must be > 0", args.policy_budget_ms)
        })?;
    cfg.worker.max_batch = args.policy_batch;
    cfg.worker.batch_window = Duration::try_from_secs_f64(args.policy_batch_window_ms / 1000.0)
        .map_err(|_| {
            anyhow::anyhow!(
                "--policy-batch-window-ms = {} is out of range",
                args.policy_batch_window_ms
            )
        })?;
    // Surrounding whitespace (a `.env` line, a file read by `$(cat …)`) is not part of it.
    cfg.admin_token = std::env::var("AGDRP_ADMIN_TOKEN")
        .ok()
        .map(|t| t.trim().to_owned())
        .filter(|t| !t.is_empty())
        .map(Into::into);
    cfg.scheduler = args.scheduler.clone();
    cfg.report_window = Duration::from_millis(args.report_window_ms);
    cfg.grant_grace_slots = args.grant_grace_slots;
    cfg.silence_timeout = seconds("silence-timeout-s", args.silence_timeout_s)?;
    cfg.shutdown_grace = seconds("shutdown-grace-s", args.shutdown_grace_s)?;
    args.guard.apply(&mut cfg);
    cfg.transport = args.transport.limits()?;
    cfg.validate()?;
    Ok(cfg)
}

fn init_tracing(json: bool) {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_env("AGDRP_LOG").unwrap_or_else(|_| EnvFilter::new("info"));
    let b = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_writer(std::io::stderr);
    // A second initialisation (tests calling `run` twice) keeps the first subscriber.
    let _ = if json {
        b.json().try_init()
    } else {
        b.try_init()
    };
}

async fn shutdown_signal() {
    let ctrl_c = async {
        if let Err(e) = tokio::signal::ctrl_c().await {
            tracing::error!(error = %e, "cannot listen for SIGINT");
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let term = async {
        use tokio::signal::unix::{signal, SignalKind};
        match signal(SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(e) => {
                tracing::error!(error = %e, "cannot listen for SIGTERM");
                std::future::pending::<()>().await;
            }
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        () = ctrl_c => tracing::info!("SIGINT"),
        () = term => tracing::info!("SIGTERM"),
    }
}

pub fn run(args: ServeArgs) -> anyhow::Result<()> {
    init_tracing(args.log_json);
    let mut cfg = config(&args)?;
    let network = cfg.scenario.build_network()?;
    let plan = args.cluster.plan(&network, cfg.scenario.radio.rbs)?;
    if let Some((id, plan)) = &plan {
        // One cell of a city schedules its own share of the RBs.
        cfg.scenario.radio.rbs = plan.cell(*id).map_or(cfg.scenario.radio.rbs, |c| c.rbs);
    }
    // Build the cell first: a bad router, scheduler or network fails before anything is bound.
    let cell = crate::server::CellHandle::new(cfg.clone())?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .thread_name("agdrp-serve")
        .build()
        .context("starting the tokio runtime")?;
    rt.block_on(async move {
        let grpc = tokio::net::TcpListener::bind(args.grpc)
            .await
            .with_context(|| format!("binding gRPC on {}", args.grpc))?;
        let http = tokio::net::TcpListener::bind(args.http)
            .await
            .with_context(|| format!("binding HTTP on {}", args.http))?;
        let listeners = Listeners {
            grpc,
            http: Some(http),
        };
        let addr = listeners.grpc_addr()?;
        let http_addr = listeners.http_addr()?.unwrap_or(args.http);
        if let Some((id, plan)) = plan {
            let cells = plan.len();
            if let Some(c) = args.cluster.config(id, plan, addr, Some(http_addr)) {
                let (cluster, feed) = crate::server::cluster::Cluster::new(c, &cell)?;
                cell.join_cluster(cluster, feed)?;
                tracing::info!(cell = id, cells, "one cell of a city (NATS)");
            }
        }
        tracing::info!(
            grpc = %addr,
            http = %http_addr,
            scenario = %cfg.scenario.name,
            slot_ms = cfg.slot_ms,
            time_scale = cfg.time_scale,
            policy = %cell.policy_info().name,
            fallback = %cfg.router,
            admin = cfg.admin_token.is_some(),
            policy_dir = %cfg.policy_dir.as_deref().map_or("none".into(), |d| d.display().to_string()),
            database = %cfg.database.as_ref().map_or("none".into(), |d| d.redacted()),
            scheduler = %cfg.scheduler,
            "agdrp serve"
        );
        crate::server::run_cell(cell, listeners, shutdown_signal()).await?;
        anyhow::Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn policy_auto_picks_the_per_link_policy_where_a_junction_has_two_roads_one_way() {
        let grid = load_scenario("paper").expect("built-in");
        assert_eq!(shipped_for(&grid), SHIPPED_POLICY);
        let dir = tempfile::tempdir().expect("temp dir");
        // Both of the hub's roads head north.
        std::fs::write(
            dir.path().join("fork.json"),
            r#"{"intersections": [{"id": "hub", "x_m": 0, "y_m": 0},
                {"id": "a", "x_m": 100, "y_m": 600}, {"id": "b", "x_m": 500, "y_m": 600}],
               "roads": [{"id": "ha", "from": "hub", "to": "a", "length_m": 610},
                {"id": "hb", "from": "hub", "to": "b", "length_m": 790},
                {"id": "ab", "from": "a", "to": "b", "length_m": 400}]}"#,
        )
        .expect("network file");
        let fork = crate::sim::Scenario::from_toml(
            "name = \"fork\"\n[network]\nfile = \"fork.json\"\n",
            dir.path(),
        )
        .expect("scenario");
        assert_eq!(shipped_for(&fork), SHIPPED_PER_LINK_POLICY);
    }
}
