//! `agdrp loadgen --rate R`: `NextHop` requests fired open loop at a fixed rate, whatever the
//! answers, to see how the server behaves past what it can serve (docs/OVERLOAD.md).
//!
//! A pool of vehicles attaches first (each at its own origin). Then request k is due at
//! `start + k/R`: it goes out on connection `k mod C` for vehicle `k mod pool`, asking the next
//! hop where that vehicle stands, with a deadline (`grpc-timeout`, and the same bound on the
//! client side). Its latency counts from the instant it was due, so a server (or a generator)
//! that falls behind cannot hide it. Each answer is counted as accepted, shed
//! (RESOURCE_EXHAUSTED or UNAVAILABLE: the transport's limits), timed out (DEADLINE_EXCEEDED,
//! or CANCELLED "Timeout expired", tonic's answer when the deadline passes in the server, or
//! no answer by the deadline) or another error.

use super::conn::{self, authed};
use super::hist::{Errors, Latency, LatencySummary};
use super::{ClientTls, LoadgenError};
use crate::api::pb;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};
use tokio::task::JoinSet;
use tonic::Code;

/// What to fire.
#[derive(Clone, Debug)]
pub struct RateConfig {
    pub target: String,
    pub scenario: crate::sim::Scenario,
    pub tls: Option<ClientTls>,
    /// Vehicle ids are `{prefix}-{i}`.
    pub id_prefix: String,
    /// Requests per second.
    pub rate: f64,
    pub connections: usize,
    /// Vehicles attached to ask for (requests go round them).
    pub pool: usize,
    /// Each request's deadline.
    pub deadline: Duration,
    /// How long requests are fired (answers are then awaited up to the deadline).
    pub duration: Duration,
}

impl RateConfig {
    pub fn new(target: impl Into<String>, scenario: crate::sim::Scenario, rate: f64) -> Self {
        RateConfig {
            target: target.into(),
            scenario,
            tls: None,
            id_prefix: format!("rate{}", std::process::id()),
            rate,
            connections: 8,
            pool: 1000,
            deadline: Duration::from_secs(1),
            duration: Duration::from_secs(30),
        }
    }
}

/// What a rate run measured. `--json` prints exactly this.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct RateReport {
    pub target: String,
    pub scenario: String,
    pub rate: f64,
    pub connections: usize,
    pub pool: usize,
    pub deadline_ms: f64,
    pub duration_s: f64,
    pub sent: u64,
    /// Requests sent per second of the firing phase (below `rate` when the generator lagged).
    pub sent_per_s: f64,
    pub accepted: u64,
    pub accepted_per_s: f64,
    pub shed_resource_exhausted: u64,
    pub shed_unavailable: u64,
    pub timed_out: u64,
    /// Every failure by `NextHop:CODE` (shed and timed out included).
    pub errors_by_status: Errors,
    /// `accepted` (due → answer), `accepted_from_send`, `shed` (due → refusal) and
    /// `send_lag` (due → sent: the generator's own lateness).
    pub latency: BTreeMap<&'static str, LatencySummary>,
}

impl RateReport {
    pub fn render(&self) -> String {
        let mut s = format!(
            "rate → {} ({}): {:.0} NextHop/s over {} connections, pool {}, deadline {:.0} ms, {:.1} s\n\
             sent {} ({:.0}/s), accepted {} ({:.0}/s), shed {} RESOURCE_EXHAUSTED + {} UNAVAILABLE, timed out {}\n",
            self.target,
            self.scenario,
            self.rate,
            self.connections,
            self.pool,
            self.deadline_ms,
            self.duration_s,
            self.sent,
            self.sent_per_s,
            self.accepted,
            self.accepted_per_s,
            self.shed_resource_exhausted,
            self.shed_unavailable,
            self.timed_out,
        );
        s.push_str(&super::probe::render_latency(&self.latency));
        s.push_str(&super::probe::render_errors(
            self.errors_by_status.total(),
            &self.errors_by_status,
        ));
        s
    }
}

/// One request's end: its code (None: answered), due → answer, sent → answer.
type Done = (Option<Code>, Duration, Duration);

/// Attaches the pool, fires for `duration`, awaits the last answers, detaches the pool.
pub async fn run(cfg: RateConfig) -> Result<RateReport, LoadgenError> {
    if !(cfg.rate.is_finite() && cfg.rate > 0.0) {
        return Err(LoadgenError::Config(
            "--rate must be a positive number".into(),
        ));
    }
    if cfg.pool == 0 {
        return Err(LoadgenError::Config("--pool must be at least 1".into()));
    }
    let names = conn::intersection_names(&cfg.scenario)?;
    if names.len() < 2 {
        return Err(LoadgenError::Config(
            "--rate needs a network of two intersections at least".into(),
        ));
    }
    let clients = conn::connect(&cfg.target, cfg.tls.as_ref(), cfg.connections).await?;
    let pool = attach_pool(&cfg, &clients, &names).await?;
    let mut out = RateReport {
        target: cfg.target.clone(),
        scenario: cfg.scenario.name.clone(),
        rate: cfg.rate,
        connections: clients.len(),
        pool: cfg.pool,
        deadline_ms: conn::ms(cfg.deadline),
        ..RateReport::default()
    };
    let mut lat: BTreeMap<&'static str, Latency> = BTreeMap::new();
    let mut calls: JoinSet<Done> = JoinSet::new();
    let start = Instant::now() + Duration::from_millis(50);
    let end = start + cfg.duration;
    let mut k: u64 = 0;
    tokio::time::sleep_until(start.into()).await;
    loop {
        let now = Instant::now();
        if now >= end {
            break;
        }
        let due_now = ((now - start).as_secs_f64() * cfg.rate).floor() as u64 + 1;
        while k < due_now {
            let due = start + Duration::from_secs_f64(k as f64 / cfg.rate);
            let (id, at, bearer) = &pool[(k % pool.len() as u64) as usize];
            let mut c = clients[(k % clients.len() as u64) as usize].clone();
            let mut req = authed(
                pb::NextHopRequest {
                    vehicle_id: id.clone(),
                    at: at.clone(),
                },
                bearer,
            );
            req.set_timeout(cfg.deadline);
            let deadline = cfg.deadline;
            lat.entry("send_lag")
                .or_default()
                .record(now.saturating_duration_since(due));
            calls.spawn(async move {
                let sent = Instant::now();
                let code = match tokio::time::timeout(deadline, c.next_hop(req)).await {
                    Ok(Ok(_)) => None,
                    Ok(Err(s)) => Some(s.code()),
                    Err(_) => Some(Code::DeadlineExceeded),
                };
                (code, due.elapsed(), sent.elapsed())
            });
            k += 1;
        }
        while let Some(r) = calls.try_join_next() {
            if let Ok(d) = r {
                count(d, &mut out, &mut lat);
            }
        }
        // Wake for the next due request (tokio's timer has a 1 ms grain: a batch per wake).
        let next = start + Duration::from_secs_f64(k as f64 / cfg.rate);
        tokio::time::sleep_until(next.min(end).into()).await;
    }
    let fired = start
        .elapsed()
        .as_secs_f64()
        .min(cfg.duration.as_secs_f64());
    while let Some(r) = calls.join_next().await {
        if let Ok(d) = r {
            count(d, &mut out, &mut lat);
        }
    }
    out.duration_s = fired;
    out.sent = k;
    out.sent_per_s = k as f64 / fired.max(1e-9);
    out.accepted_per_s = out.accepted as f64 / fired.max(1e-9);
    out.latency = lat.iter().map(|(k, v)| (*k, v.summary())).collect();
    detach_pool(&clients, &pool).await;
    Ok(out)
}

fn count(
    (code, from_due, from_send): Done,
    out: &mut RateReport,
    lat: &mut BTreeMap<&'static str, Latency>,
) {
    match code {
        None => {
            out.accepted += 1;
            lat.entry("accepted").or_default().record(from_due);
            lat.entry("accepted_from_send")
                .or_default()
                .record(from_send);
        }
        Some(c) => {
            out.errors_by_status.add("NextHop", c);
            match c {
                Code::ResourceExhausted | Code::Unavailable => {
                    if c == Code::ResourceExhausted {
                        out.shed_resource_exhausted += 1;
                    } else {
                        out.shed_unavailable += 1;
                    }
                    lat.entry("shed").or_default().record(from_due);
                }
                // tonic answers a call whose grpc-timeout expired in the server CANCELLED
                // ("Timeout expired").
                Code::DeadlineExceeded | Code::Cancelled => out.timed_out += 1,
                _ => {}
            }
        }
    }
}

/// (id, where it stands, its credential) of each pool vehicle.
type Member = (String, String, conn::Bearer);

async fn attach_pool(
    cfg: &RateConfig,
    clients: &[conn::Client],
    names: &[String],
) -> Result<Vec<Member>, LoadgenError> {
    let n = names.len();
    let mut set = JoinSet::new();
    let mut pool = Vec::with_capacity(cfg.pool);
    for i in 0..cfg.pool {
        let (o, d) = (i % n, (i + n / 2) % n);
        let req = pb::AttachRequest {
            vehicle_id: format!("{}-{i}", cfg.id_prefix),
            origin: names[o].clone(),
            destination: names[if d == o { (o + 1) % n } else { d }].clone(),
        };
        let mut c = clients[i % clients.len()].clone();
        set.spawn(async move {
            let r = conn::attach_with_backoff(&mut c, req.clone()).await;
            (req, r)
        });
        if set.len() >= 64 {
            pool.push(attached(&mut set).await?);
        }
    }
    while !set.is_empty() {
        pool.push(attached(&mut set).await?);
    }
    Ok(pool)
}

type AttachDone = (pb::AttachRequest, Result<pb::AttachResponse, tonic::Status>);

async fn attached(set: &mut JoinSet<AttachDone>) -> Result<Member, LoadgenError> {
    let r = set.join_next().await.expect("a running attach");
    let (req, r) = r.map_err(|e| LoadgenError::Config(format!("attach task: {e}")))?;
    let a = r.map_err(|s| LoadgenError::Call {
        call: "Attach",
        status: format!("{:?}: {}", s.code(), s.message()),
    })?;
    Ok((req.vehicle_id, req.origin, conn::bearer(&a.session_token)?))
}

async fn detach_pool(clients: &[conn::Client], pool: &[Member]) {
    let mut set = JoinSet::new();
    for (i, (id, _, bearer)) in pool.iter().enumerate() {
        let mut c = clients[i % clients.len()].clone();
        let req = authed(
            pb::DetachRequest {
                vehicle_id: id.clone(),
            },
            bearer,
        );
        set.spawn(async move { c.detach(req).await.map(|_| ()) });
        if set.len() >= 64 {
            set.join_next().await;
        }
    }
    while set.join_next().await.is_some() {}
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn answers_are_counted_as_accepted_shed_or_timed_out() {
        let (mut out, mut lat) = (RateReport::default(), BTreeMap::new());
        let ms = Duration::from_millis;
        for code in [
            None,
            None,
            Some(Code::ResourceExhausted),
            Some(Code::Unavailable),
            Some(Code::Unavailable),
            Some(Code::DeadlineExceeded),
            Some(Code::NotFound),
        ] {
            count((code, ms(3), ms(2)), &mut out, &mut lat);
        }
        assert_eq!(out.accepted, 2);
        assert_eq!(out.shed_resource_exhausted, 1);
        assert_eq!(out.shed_unavailable, 2);
        assert_eq!(out.timed_out, 1);
        assert_eq!(out.errors_by_status.total(), 5, "every failure, by code");
        assert_eq!(out.errors_by_status.0["NextHop:NotFound"], 1);
        assert_eq!(lat["accepted"].count(), 2);
        assert_eq!(lat["shed"].count(), 3);
        assert!(
            (lat["accepted"].quantile_ms(0.5) - 3.0).abs() < 0.01,
            "from the due instant"
        );
        assert!((lat["accepted_from_send"].quantile_ms(0.5) - 2.0).abs() < 0.01);
    }
}
