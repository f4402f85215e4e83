//! `agdrp loadgen`: the simulator's fleet as real gRPC clients of a running server.
//!
//! The fleet is the simulator's own [`crate::sim::Environment`] — same origins, destinations,
//! speeds and BPR mobility for a seed — but every decision comes from the server: each slot of
//! the server's `Clock` stream, the vehicles take the RB grants the server pushed on their
//! `Grants` streams, the waiting ones ask `NextHop` and drive where they are told, everyone
//! moves one slot, and each granted vehicle reports its new position on its grant
//! (`ReportStream` per connection, or unary calls with `--open-loop`). A vehicle reaching its
//! destination says so with a last `NextHop` there, which detaches it. So the AoI and travel
//! times it prints are the ones this server's scheduling and routing gave a real fleet, and
//! with an analytic policy they can be compared with `agdrp simulate` on the same seed
//! (`tests/loadgen.rs`; tolerance in docs/API.md).
//!
//! Latencies are HDR histograms per call. Closed loop (default): a slot's next hops are
//! awaited before the fleet moves, so a slow server slows the fleet. `--open-loop`: reports are
//! fired as unary calls at their scheduled instants without waiting for answers, and latency
//! counts from the scheduled instant, so slow answers cannot hide the tail.
//!
//! Standalone modes, in files of their own: [`probe`] (one low-rate vehicle timing the
//! server apart from the load), [`rate`] (NextHop fired open loop at a fixed rate, for
//! overload) and [`churn`] (trip starts and ends as fast as they are answered).

pub mod churn;
pub mod city;
mod conn;
mod driver;
pub mod hist;
pub mod journal;
pub mod probe;
pub mod rate;

use crate::sim::Scenario;
use std::time::Duration;
use thiserror::Error;

/// What to run.
#[derive(Clone, Debug)]
pub struct LoadgenConfig {
    /// `http://host:port` of the server's gRPC listener.
    pub target: String,
    pub scenario: Scenario,
    /// Fleet size (default: the scenario's).
    pub vehicles: Option<usize>,
    /// Stop after this much wall time (default: when the fleet has arrived or `max_steps`).
    pub duration: Option<Duration>,
    /// Fleet seed (default: the scenario's).
    pub seed: Option<u64>,
    /// gRPC connections (default: one per 100 vehicles, 1..=64).
    pub connections: Option<usize>,
    /// Unary reports fired at their scheduled instants (see the module docs).
    pub open_loop: bool,
    /// Vehicle ids are `{prefix}-{i}`.
    pub id_prefix: String,
    /// Detach every vehicle still attached at the end.
    pub detach_at_end: bool,
    /// Latencies of the first this-many slots go to the `warmup` histograms instead (every
    /// vehicle asks its first next hop in slot 0: a synchronised burst no real fleet makes).
    pub warmup_slots: u64,
    /// TLS to an `https://` target (None: plaintext).
    pub tls: Option<ClientTls>,
    /// Append a line per acknowledged trip start and end here ([`journal`]).
    pub journal: Option<std::path::PathBuf>,
    /// Ride out a server restart: wait for it and `Resume` the fleet (`driver::reconnect`).
    pub resume: bool,
    /// Drive a city of cells instead of one server ([`city`]).
    pub city: Option<city::City>,
}

/// How the load generator speaks TLS (and mutual TLS) to the server.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ClientTls {
    /// PEM of the CA that signed the server's certificate.
    pub ca: std::path::PathBuf,
    /// PEM certificate and key of the fleet (mutual TLS: its SAN names the vehicle ids, so the
    /// ids must match `--id-prefix`).
    pub identity: Option<(std::path::PathBuf, std::path::PathBuf)>,
    /// The server name to verify (default: the target's host).
    pub domain: Option<String>,
}

impl ClientTls {
    /// tonic's client configuration (reads the files; errors name them).
    pub fn client_config(&self) -> Result<tonic::transport::ClientTlsConfig, LoadgenError> {
        use tonic::transport::{Certificate, ClientTlsConfig, Identity};
        let read = |flag: &str, p: &std::path::Path| {
            std::fs::read(p)
                .map_err(|e| LoadgenError::Config(format!("{flag} {}: {e}", p.display())))
        };
        let mut cfg = ClientTlsConfig::new()
            .ca_certificate(Certificate::from_pem(read("--tls-ca", &self.ca)?));
        if let Some((cert, key)) = &self.identity {
            cfg = cfg.identity(Identity::from_pem(
                read("--tls-cert", cert)?,
                read("--tls-key", key)?,
            ));
        }
        if let Some(d) = &self.domain {
            cfg = cfg.domain_name(d.clone());
        }
        Ok(cfg)
    }
}

impl LoadgenConfig {
    pub fn new(target: impl Into<String>, scenario: Scenario) -> Self {
        LoadgenConfig {
            target: target.into(),
            scenario,
            vehicles: None,
            duration: None,
            seed: None,
            connections: None,
            open_loop: false,
            id_prefix: format!("lg{}", std::process::id()),
            detach_at_end: true,
            warmup_slots: 0,
            tls: None,
            journal: None,
            resume: false,
            city: None,
        }
    }
}

/// Why a run could not start or went wrong.
#[derive(Debug, Error)]
pub enum LoadgenError {
    #[error("cannot connect to {target}: {reason}")]
    Connect { target: String, reason: String },
    #[error("bad configuration: {0}")]
    Config(String),
    #[error("{call} failed: {status}")]
    Call { call: &'static str, status: String },
    #[error("the server's clock stream ended (server shutting down?)")]
    ClockEnded,
}

/// What a run measured. `--json` prints exactly this.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct LoadgenReport {
    pub target: String,
    pub scenario: String,
    pub vehicles: usize,
    pub connections: usize,
    pub open_loop: bool,
    pub duration_s: f64,
    pub slots: u64,
    /// Slots the fleet skipped because it fell behind the server's clock.
    pub slots_skipped: u64,
    /// Grants that arrived after their slot had been processed (not used).
    pub grants_late: u64,
    pub reports_sent: u64,
    pub reports_accepted: u64,
    pub reports_refused: u64,
    pub reports_per_s: f64,
    pub next_hop_requests: u64,
    pub next_hop_p50_ms: f64,
    pub next_hop_p99_ms: f64,
    pub next_hop_p999_ms: f64,
    /// Slots whose latencies were kept apart (`warmup_slots`).
    pub warmup_slots: u64,
    pub latency: std::collections::BTreeMap<&'static str, hist::LatencySummary>,
    /// Failed calls.
    pub errors: u64,
    pub errors_by_status: hist::Errors,
    pub arrived: usize,
    /// The fleet's mean AoI under the server's grants (as `agdrp simulate` computes it).
    pub mean_aoi_slots: f64,
    pub aoi_bound_slots: f64,
    /// The fleet's mean travel time in its own model time (from its first step, as `agdrp
    /// simulate` computes it).
    pub mean_vehicle_travel_time_s: f64,
    pub mean_road_travel_time_s: f64,
    /// Arrivals the server confirmed, and their mean realised travel time as the server
    /// measured it (from the attach slot to the arrival slot: the figure of its dashboard,
    /// `/api/v1/summary` and database). It counts from the attach, which comes before the
    /// fleet's first step, so it is the larger of the two.
    pub server_arrived: usize,
    /// Times the server was lost and came back (`--resume`).
    pub reconnects: u64,
    /// Vehicles resumed after a restart, and those the server refused to resume.
    pub resumed: u64,
    pub resume_refused: u64,
    /// City runs: redirects followed to another cell (`Resume` there answered), and those
    /// that failed (the vehicle stayed with its cell).
    pub handovers: u64,
    pub handovers_failed: u64,
    /// City runs: vehicles whose cell stopped answering that resumed their session at
    /// another (or their restarted) cell, and those that found none within the re-home
    /// window (`crate::loadgen::rehome`).
    pub rehomed: u64,
    pub rehome_failed: u64,
    pub server_mean_travel_time_s: Option<f64>,
    /// Policies that answered the next hops, by name.
    pub decided_by: std::collections::BTreeMap<String, u64>,
}

impl LoadgenReport {
    /// The human-readable summary.
    pub fn render(&self) -> String {
        let mut s = format!(
            "loadgen → {} ({}, {} vehicles, {} connections{})\n\
             {:.1} s, {} slots ({} skipped), arrived {}/{}\n\
             reports: {} sent, {} accepted, {} refused, {:.0} accepted/s\n\
             mean AoI {:.3} slots (bound {:.3}); vehicle travel time {:.2} s; road {:.2} s\n\
             server trips: {} arrived, mean travel time {} (from attach)\n",
            self.target,
            self.scenario,
            self.vehicles,
            self.connections,
            if self.open_loop { ", open loop" } else { "" },
            self.duration_s,
            self.slots,
            self.slots_skipped,
            self.arrived,
            self.vehicles,
            self.reports_sent,
            self.reports_accepted,
            self.reports_refused,
            self.reports_per_s,
            self.mean_aoi_slots,
            self.aoi_bound_slots,
            self.mean_vehicle_travel_time_s,
            self.mean_road_travel_time_s,
            self.server_arrived,
            self.server_mean_travel_time_s
                .map_or_else(|| "-".to_owned(), |t| format!("{t:.2} s")),
        );
        s.push_str("latency (ms)      count      p50      p99    p99.9      max\n");
        for (call, l) in &self.latency {
            s.push_str(&format!(
                "  {call:<12} {:>9} {:>8.3} {:>8.3} {:>8.3} {:>8.3}\n",
                l.count, l.p50_ms, l.p99_ms, l.p999_ms, l.max_ms
            ));
        }
        if self.handovers + self.handovers_failed > 0 {
            s.push_str(&format!(
                "handovers: {} followed, {} failed\n",
                self.handovers, self.handovers_failed
            ));
        }
        if self.rehomed + self.rehome_failed > 0 {
            s.push_str(&format!(
                "re-homed after a cell was lost: {}, failed {}\n",
                self.rehomed, self.rehome_failed
            ));
        }
        if !self.decided_by.is_empty() {
            let by: Vec<String> = self
                .decided_by
                .iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect();
            s.push_str(&format!("next hops decided by: {}\n", by.join(", ")));
        }
        if self.errors > 0 {
            s.push_str(&format!("errors: {}\n", self.errors));
            for (k, v) in &self.errors_by_status.0 {
                s.push_str(&format!("  {k}: {v}\n"));
            }
        } else {
            s.push_str("errors: 0\n");
        }
        s
    }
}

/// Runs the fleet against the server until it has arrived, `max_steps`, or `duration`.
pub async fn run(cfg: LoadgenConfig) -> Result<LoadgenReport, LoadgenError> {
    driver::Driver::start(cfg).await?.run().await
}
