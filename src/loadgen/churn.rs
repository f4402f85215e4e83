//! `agdrp loadgen --churn`: trip starts and ends as fast as the server answers them — a fleet
//! attaches (`window` calls in flight, round the connections), then detaches — to measure
//! what `--durability commit` costs against `queued` (docs/PERSISTENCE.md).

use super::conn::{self, authed};
use super::hist::{Errors, Latency, LatencySummary};
use super::{ClientTls, LoadgenError};
use crate::api::pb;
use std::time::{Duration, Instant};
use tokio::task::JoinSet;
use tonic::Status;

/// What to run.
#[derive(Clone, Debug)]
pub struct ChurnConfig {
    pub target: String,
    pub scenario: crate::sim::Scenario,
    pub tls: Option<ClientTls>,
    /// Vehicle ids are `{prefix}-{i}`.
    pub id_prefix: String,
    pub vehicles: usize,
    pub connections: usize,
    /// Calls in flight at once.
    pub window: usize,
}

impl ChurnConfig {
    pub fn new(target: impl Into<String>, scenario: crate::sim::Scenario) -> Self {
        ChurnConfig {
            target: target.into(),
            scenario,
            tls: None,
            id_prefix: format!("churn{}", std::process::id()),
            vehicles: 2000,
            connections: 4,
            window: 64,
        }
    }
}

/// One phase (all attaches, or all detaches).
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Phase {
    pub ok: u64,
    pub failed: u64,
    pub duration_s: f64,
    /// Answered calls per second of the phase.
    pub per_s: f64,
    pub latency: LatencySummary,
}

/// What a churn run measured. `--json` prints exactly this.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct ChurnReport {
    pub target: String,
    pub scenario: String,
    pub vehicles: usize,
    pub connections: usize,
    pub window: usize,
    pub attach: Phase,
    pub detach: Phase,
    pub errors_by_status: Errors,
}

impl ChurnReport {
    pub fn render(&self) -> String {
        let mut s = format!(
            "churn → {} ({}): {} vehicles, {} connections, {} in flight\n\
             phase         ok  failed   per s      p50      p99    p99.9      max (ms)\n",
            self.target, self.scenario, self.vehicles, self.connections, self.window
        );
        for (name, p) in [("attach", &self.attach), ("detach", &self.detach)] {
            s.push_str(&format!(
                "  {name:<8} {:>7} {:>7} {:>7.0} {:>8.3} {:>8.3} {:>8.3} {:>8.3}\n",
                p.ok,
                p.failed,
                p.per_s,
                p.latency.p50_ms,
                p.latency.p99_ms,
                p.latency.p999_ms,
                p.latency.max_ms
            ));
        }
        s.push_str(&super::probe::render_errors(
            self.errors_by_status.total(),
            &self.errors_by_status,
        ));
        s
    }
}

type Call = (usize, Result<Option<String>, Status>, Duration);

/// Attaches `vehicles`, then detaches them; each phase timed.
pub async fn run(cfg: ChurnConfig) -> Result<ChurnReport, LoadgenError> {
    if cfg.vehicles == 0 || cfg.window == 0 {
        return Err(LoadgenError::Config(
            "--vehicles and --window must be at least 1".into(),
        ));
    }
    let names = conn::intersection_names(&cfg.scenario)?;
    if names.len() < 2 {
        return Err(LoadgenError::Config(
            "--churn needs a network of two intersections at least".into(),
        ));
    }
    let clients = conn::connect(&cfg.target, cfg.tls.as_ref(), cfg.connections).await?;
    let n = names.len();
    let mut errors = Errors::default();
    let ids: Vec<String> = (0..cfg.vehicles)
        .map(|i| format!("{}-{i}", cfg.id_prefix))
        .collect();
    let mut tokens: Vec<Option<conn::Bearer>> = vec![None; cfg.vehicles];

    // Attach.
    let (mut lat, mut phase, begun) = (Latency::default(), Phase::default(), Instant::now());
    let mut set: JoinSet<Call> = JoinSet::new();
    for (i, id) in ids.iter().enumerate() {
        let (o, d) = (i % n, (i + n / 2) % n);
        let req = pb::AttachRequest {
            vehicle_id: id.clone(),
            origin: names[o].clone(),
            destination: names[if d == o { (o + 1) % n } else { d }].clone(),
        };
        let mut c = clients[i % clients.len()].clone();
        set.spawn(async move {
            let t = Instant::now();
            let r = c
                .attach(req)
                .await
                .map(|r| Some(r.into_inner().session_token));
            (i, r, t.elapsed())
        });
        if set.len() >= cfg.window {
            let d = set.join_next().await;
            attach_done(d, &mut tokens, &mut lat, &mut phase, &mut errors)?;
        }
    }
    while let Some(d) = set.join_next().await {
        attach_done(Some(d), &mut tokens, &mut lat, &mut phase, &mut errors)?;
    }
    let attach = close(phase, lat, begun);

    // Detach.
    let (mut lat, mut phase, begun) = (Latency::default(), Phase::default(), Instant::now());
    for (i, b) in tokens.iter().enumerate() {
        let Some(b) = b else { continue };
        let mut c = clients[i % clients.len()].clone();
        let req = authed(
            pb::DetachRequest {
                vehicle_id: ids[i].clone(),
            },
            b,
        );
        set.spawn(async move {
            let t = Instant::now();
            let r = c.detach(req).await.map(|_| None);
            (i, r, t.elapsed())
        });
        if set.len() >= cfg.window {
            if let Some(Ok(d)) = set.join_next().await {
                detach_done(d, &mut lat, &mut phase, &mut errors);
            }
        }
    }
    while let Some(d) = set.join_next().await {
        if let Ok(d) = d {
            detach_done(d, &mut lat, &mut phase, &mut errors);
        }
    }
    let detach = close(phase, lat, begun);
    Ok(ChurnReport {
        target: cfg.target.clone(),
        scenario: cfg.scenario.name.clone(),
        vehicles: cfg.vehicles,
        connections: clients.len(),
        window: cfg.window,
        attach,
        detach,
        errors_by_status: errors,
    })
}

fn attach_done(
    d: Option<Result<Call, tokio::task::JoinError>>,
    tokens: &mut [Option<conn::Bearer>],
    lat: &mut Latency,
    phase: &mut Phase,
    errors: &mut Errors,
) -> Result<(), LoadgenError> {
    let Some(Ok((i, r, took))) = d else {
        return Ok(());
    };
    match r {
        Ok(token) => {
            tokens[i] = Some(conn::bearer(&token.unwrap_or_default())?);
            lat.record(took);
            phase.ok += 1;
        }
        Err(s) => {
            errors.add("Attach", s.code());
            phase.failed += 1;
        }
    }
    Ok(())
}

fn detach_done((_, r, took): Call, lat: &mut Latency, phase: &mut Phase, errors: &mut Errors) {
    match r {
        Ok(_) => {
            lat.record(took);
            phase.ok += 1;
        }
        Err(s) => {
            errors.add("Detach", s.code());
            phase.failed += 1;
        }
    }
}

fn close(mut phase: Phase, lat: Latency, begun: Instant) -> Phase {
    phase.duration_s = begun.elapsed().as_secs_f64();
    phase.per_s = phase.ok as f64 / phase.duration_s.max(1e-9);
    phase.latency = lat.summary();
    phase
}
