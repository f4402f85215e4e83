//! `agdrp loadgen --probe`: one low-rate vehicle on a connection of its own that times the
//! server's answers while something else loads it.
//!
//! A fleet's end-to-end latencies include the fleet generator's own queueing (thousands of
//! calls per slot leaving one process at once). The probe is a single vehicle: it attaches
//! under its own id, opens its `Grants` stream, asks `NextHop` at the intersection where it
//! stands every `interval` (it never moves: a vehicle may ask again where it is), and reports
//! its position on each grant it gets, as a unary `Report`. Each call is timed from its send to
//! its answer; calls are not serialised, so a slow answer does not delay the next probe.

use super::conn::{self, authed};
use super::hist::{Errors, Latency, LatencySummary};
use super::{ClientTls, LoadgenError};
use crate::api::pb;
use crate::api::pb::report_request::Position as PbPosition;
use futures_util::StreamExt as _;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};
use tokio::task::JoinSet;
use tonic::{Code, Status};

/// What the probe does.
#[derive(Clone, Debug)]
pub struct ProbeConfig {
    pub target: String,
    pub scenario: crate::sim::Scenario,
    pub tls: Option<ClientTls>,
    /// The probe vehicle's id (unique: it must not be a fleet vehicle's).
    pub id: String,
    /// One `NextHop` this often.
    pub interval: Duration,
    /// How long it probes.
    pub duration: Duration,
}

impl ProbeConfig {
    pub fn new(target: impl Into<String>, scenario: crate::sim::Scenario) -> Self {
        ProbeConfig {
            target: target.into(),
            scenario,
            tls: None,
            id: format!("probe{}", std::process::id()),
            interval: Duration::from_millis(50),
            duration: Duration::from_secs(30),
        }
    }
}

/// What the probe measured. `--json` prints exactly this.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct ProbeReport {
    pub target: String,
    pub scenario: String,
    pub vehicle_id: String,
    pub at: String,
    pub interval_ms: f64,
    pub duration_s: f64,
    pub next_hops: u64,
    pub grants: u64,
    pub reports_sent: u64,
    pub reports_accepted: u64,
    pub reports_refused: u64,
    /// Per call: `attach`, `next_hop`, `report`, `detach` (send → answer).
    pub latency: BTreeMap<&'static str, LatencySummary>,
    pub errors: u64,
    pub errors_by_status: Errors,
}

impl ProbeReport {
    pub fn render(&self) -> String {
        let mut s = format!(
            "probe {} at {} → {} ({}), every {:.0} ms for {:.1} s\n\
             next hops {}, grants {}, reports {} sent / {} accepted / {} refused\n",
            self.vehicle_id,
            self.at,
            self.target,
            self.scenario,
            self.interval_ms,
            self.duration_s,
            self.next_hops,
            self.grants,
            self.reports_sent,
            self.reports_accepted,
            self.reports_refused,
        );
        s.push_str(&render_latency(&self.latency));
        s.push_str(&render_errors(self.errors, &self.errors_by_status));
        s
    }
}

/// The latency table of a report.
pub(crate) fn render_latency(lat: &BTreeMap<&'static str, LatencySummary>) -> String {
    let mut s = String::from("latency (ms)            count      p50      p99    p99.9      max\n");
    for (call, l) in lat {
        s.push_str(&format!(
            "  {call:<18} {:>9} {:>8.3} {:>8.3} {:>8.3} {:>8.3}\n",
            l.count, l.p50_ms, l.p99_ms, l.p999_ms, l.max_ms
        ));
    }
    s
}

/// The error lines of a report.
pub(crate) fn render_errors(total: u64, by: &Errors) -> String {
    let mut s = format!("errors: {total}\n");
    for (k, v) in &by.0 {
        s.push_str(&format!("  {k}: {v}\n"));
    }
    s
}

enum Done {
    Hop(Result<(), Status>, Duration),
    Report(Result<bool, Status>, Duration),
}

/// Runs the probe for `cfg.duration`, then detaches it.
pub async fn run(cfg: ProbeConfig) -> Result<ProbeReport, LoadgenError> {
    if cfg.interval.is_zero() {
        return Err(LoadgenError::Config(
            "--probe-interval must be positive".into(),
        ));
    }
    let names = conn::intersection_names(&cfg.scenario)?;
    if names.len() < 2 {
        return Err(LoadgenError::Config(
            "the probe needs a network of two intersections at least".into(),
        ));
    }
    let (at, destination) = (names[0].clone(), names[names.len() - 1].clone());
    let mut c = conn::connect(&cfg.target, cfg.tls.as_ref(), 1)
        .await?
        .remove(0);
    let mut lat: BTreeMap<&'static str, Latency> = BTreeMap::new();
    let mut errors = Errors::default();
    let t = Instant::now();
    let a = conn::attach_with_backoff(
        &mut c,
        pb::AttachRequest {
            vehicle_id: cfg.id.clone(),
            origin: at.clone(),
            destination,
        },
    )
    .await
    .map_err(|s| LoadgenError::Call {
        call: "Attach",
        status: format!("{:?}: {}", s.code(), s.message()),
    })?;
    lat.entry("attach").or_default().record(t.elapsed());
    let bearer = conn::bearer(&a.session_token)?;
    let mut grants = c
        .grants(authed(
            pb::GrantsRequest {
                vehicle_id: cfg.id.clone(),
            },
            &bearer,
        ))
        .await
        .map_err(|s| LoadgenError::Call {
            call: "Grants",
            status: format!("{:?}: {}", s.code(), s.message()),
        })?
        .into_inner();
    let mut out = ProbeReport {
        target: cfg.target.clone(),
        scenario: cfg.scenario.name.clone(),
        vehicle_id: cfg.id.clone(),
        at: at.clone(),
        interval_ms: conn::ms(cfg.interval),
        ..ProbeReport::default()
    };
    let begun = Instant::now();
    let end = tokio::time::Instant::now() + cfg.duration;
    let mut tick = tokio::time::interval(cfg.interval);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut calls: JoinSet<Done> = JoinSet::new();
    let mut seq = 0u64;
    let mut grants_open = true;
    loop {
        tokio::select! {
            _ = tokio::time::sleep_until(end) => break,
            _ = tick.tick() => {
                let mut c = c.clone();
                let req = authed(pb::NextHopRequest { vehicle_id: cfg.id.clone(), at: at.clone() }, &bearer);
                out.next_hops += 1;
                calls.spawn(async move {
                    let t = Instant::now();
                    let r = c.next_hop(req).await.map(|_| ());
                    Done::Hop(r, t.elapsed())
                });
            }
            g = grants.next(), if grants_open => match g {
                Some(Ok(g)) => {
                    out.grants += 1;
                    seq += 1;
                    let req = authed(pb::ReportRequest {
                        vehicle_id: cfg.id.clone(),
                        position: Some(PbPosition::AtIntersection(pb::AtIntersection { name: at.clone() })),
                        speed_mps: 0.0,
                        vehicle_time_ms: crate::api::now_ms(),
                        slot: g.slot,
                        rb: g.rb,
                        seq,
                        session_token: String::new(),
                    }, &bearer);
                    let mut c = c.clone();
                    out.reports_sent += 1;
                    calls.spawn(async move {
                        let t = Instant::now();
                        let r = c.report(req).await.map(|r| r.into_inner().accepted);
                        Done::Report(r, t.elapsed())
                    });
                }
                Some(Err(s)) => { errors.add("Grants", s.code()); grants_open = false; }
                None => grants_open = false,
            },
            Some(done) = calls.join_next(), if !calls.is_empty() => {
                if let Ok(d) = done { count(d, &mut out, &mut lat, &mut errors); }
            }
        }
    }
    while let Some(done) = calls.join_next().await {
        if let Ok(d) = done {
            count(d, &mut out, &mut lat, &mut errors);
        }
    }
    out.duration_s = begun.elapsed().as_secs_f64();
    let t = Instant::now();
    match c
        .detach(authed(
            pb::DetachRequest {
                vehicle_id: cfg.id.clone(),
            },
            &bearer,
        ))
        .await
    {
        Ok(_) => lat.entry("detach").or_default().record(t.elapsed()),
        Err(s) => errors.add("Detach", s.code()),
    }
    out.latency = lat.iter().map(|(k, v)| (*k, v.summary())).collect();
    out.errors = errors.total();
    out.errors_by_status = errors;
    Ok(out)
}

fn count(
    d: Done,
    out: &mut ProbeReport,
    lat: &mut BTreeMap<&'static str, Latency>,
    errors: &mut Errors,
) {
    match d {
        Done::Hop(r, took) => match r {
            Ok(()) => lat.entry("next_hop").or_default().record(took),
            Err(s) => errors.add("NextHop", s.code()),
        },
        Done::Report(r, took) => match r {
            Ok(accepted) => {
                lat.entry("report").or_default().record(took);
                if accepted {
                    out.reports_accepted += 1;
                } else {
                    out.reports_refused += 1;
                }
            }
            Err(s) if s.code() == Code::FailedPrecondition => {
                lat.entry("report").or_default().record(took);
                out.reports_refused += 1;
            }
            Err(s) => errors.add("Report", s.code()),
        },
    }
}
