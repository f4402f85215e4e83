//! The fleet loop of `agdrp loadgen`: attach, follow the clock, route, move, report.

use super::hist::{Errors, Latency};
use super::{LoadgenConfig, LoadgenError, LoadgenReport};
use crate::api::pb;
use crate::api::pb::base_station_client::BaseStationClient;
use crate::api::pb::report_request::Position as PbPosition;
use crate::model::{IntersectionId, Network, Position, VehicleId};
use crate::policy::{Action, NextHop};
use crate::sim::Environment;
use std::collections::{BTreeMap, HashMap};
use std::time::{Duration, Instant};
use tokio::sync::mpsc;
use tokio::task::JoinSet;
use tonic::transport::Channel;
use tonic::{Code, Status, Streaming};

#[path = "follow.rs"]
mod follow;
#[path = "reconnect.rs"]
mod reconnect;
#[path = "rehome.rs"]
mod rehome;

type Client = BaseStationClient<Channel>;
/// An attach task's end: the vehicle, the answer, how long it took.
type AttachDone = (
    usize,
    Result<tonic::Response<pb::AttachResponse>, Status>,
    Duration,
);
/// A vehicle's `authorization` metadata value (`Bearer <session token>`).
type Bearer = tonic::metadata::MetadataValue<tonic::metadata::Ascii>;

/// `msg` as a request carrying the vehicle's session token.
fn authed<T>(msg: T, bearer: &Bearer) -> tonic::Request<T> {
    let mut req = tonic::Request::new(msg);
    req.metadata_mut()
        .insert(crate::server::identity::AUTHORIZATION, bearer.clone());
    req
}
/// What a vehicle's grant stream told: a grant of cell `cell` (an index into the driver's
/// cells) in that cell's slot numbering, or its handover to another cell.
pub(super) enum GrantMsg {
    Grant {
        v: u32,
        cell: usize,
        slot: u64,
        rb: u32,
    },
    Redirect {
        v: u32,
        redirect: pb::Redirect,
    },
}

/// A grant as the fleet takes it: vehicle, cell, slot, RB.
type Granted = (u32, usize, u64, u32);

pub(super) struct Driver {
    cfg: LoadgenConfig,
    env: Environment,
    /// The connections to each cell (one cell unless `--cells`), by cell index.
    clients: Vec<Vec<Client>>,
    /// Each cell's address as dialled (redirects name cells by address).
    addresses: Vec<String>,
    /// The cell serving each vehicle.
    home: Vec<usize>,
    /// Redirects heard and not yet followed: vehicle, where to, when heard.
    redirects: Vec<(usize, pb::Redirect, Instant)>,
    ids: Vec<String>,
    /// Each vehicle's session token, and its `authorization` value.
    tokens: Vec<String>,
    /// Each vehicle's session id.
    sessions: Vec<String>,
    journal: Option<super::journal::Journal>,
    bearers: Vec<Bearer>,
    names: HashMap<String, IntersectionId>,
    grants: mpsc::Receiver<GrantMsg>,
    grants_tx: mpsc::Sender<GrantMsg>,
    grant_tasks: JoinSet<()>,
    /// Arrivals whose last NextHop the server's restart cut off (`--resume`).
    arrivals_cut: Vec<usize>,
    /// City runs: vehicles whose cell was lost, looking for one (`rehome`).
    lost: BTreeMap<usize, rehome::Lost>,
    /// Grants streams to open again (a handover that failed), since when.
    regrants: Vec<(usize, Instant)>,
    /// The server's travel times of the arrivals so far (s).
    server_trips_s: f64,
    clock: Streaming<pb::SlotTick>,
    /// Each cell's report streams, one per connection.
    reports: Vec<Vec<mpsc::Sender<pb::ReportRequest>>>,
    report_streams: JoinSet<Result<pb::ReportStreamResponse, Status>>,
    open_loop_reports: JoinSet<(Result<(), Status>, Duration)>,
    seq: Vec<u64>,
    lat: BTreeMap<&'static str, Latency>,
    errors: Errors,
    out: LoadgenReport,
}

fn call_err(call: &'static str, s: &Status) -> LoadgenError {
    LoadgenError::Call {
        call,
        status: format!("{:?}: {}", s.code(), s.message()),
    }
}

/// Attaches, honouring the server's admission limits as a well-behaved client does: a
/// RESOURCE_EXHAUSTED answer (the per-address attach rate) is retried after a growing pause,
/// for up to 60 s in all; any other answer is final.
async fn attach_with_backoff(
    c: &mut Client,
    req: pb::AttachRequest,
) -> Result<tonic::Response<pb::AttachResponse>, Status> {
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut pause = Duration::from_millis(100);
    loop {
        match c.attach(req.clone()).await {
            Err(s) if s.code() == Code::ResourceExhausted && Instant::now() + pause < deadline => {
                tokio::time::sleep(pause).await;
                pause = (pause * 2).min(Duration::from_secs(2));
            }
            r => return r,
        }
    }
}

/// Whether a call failed because the server was not there (restarting), not on its merits.
fn lost_server(code: Code) -> bool {
    matches!(code, Code::Unavailable | Code::Unknown | Code::Cancelled)
}

fn to_pb(net: &Network, p: Position) -> PbPosition {
    match p {
        Position::At(m) => PbPosition::AtIntersection(pb::AtIntersection {
            name: net.intersection(m).name.clone(),
        }),
        Position::On { link, offset_m } => PbPosition::OnLink(pb::OnLink {
            link_id: crate::api::convert::link_name(net, link),
            offset_m,
        }),
    }
}

/// Where a vehicle stands, as a `Resume` names it (the same place as [`to_pb`]'s report).
fn resume_position(net: &Network, p: Position) -> pb::resume_request::Position {
    use pb::resume_request::Position as R;
    match to_pb(net, p) {
        PbPosition::OnLink(o) => R::OnLink(o),
        PbPosition::AtIntersection(a) => R::AtIntersection(a),
        // `to_pb` names a link or an intersection, never a point.
        PbPosition::Coordinates(_) => unreachable!("to_pb gives no coordinates"),
    }
}

/// One `ReportStream` per connection of a cell, the streams' ends joined in `set`.
fn open_report_streams(
    clients: &[Client],
    set: &mut JoinSet<Result<pb::ReportStreamResponse, Status>>,
) -> Vec<mpsc::Sender<pb::ReportRequest>> {
    clients
        .iter()
        .map(|c| {
            let (tx, rx) = mpsc::channel(4096);
            let mut c = c.clone();
            set.spawn(async move {
                c.report_stream(tokio_stream::wrappers::ReceiverStream::new(rx))
                    .await
                    .map(|r| r.into_inner())
            });
            tx
        })
        .collect()
}

impl Driver {
    /// A connection to the cell serving vehicle `i`.
    fn client(&self, i: usize) -> Client {
        let cell = &self.clients[self.home[i]];
        cell[i % cell.len()].clone()
    }

    /// Connects, builds the fleet, attaches every vehicle and opens its grant stream.
    pub(super) async fn start(cfg: LoadgenConfig) -> Result<Self, LoadgenError> {
        let mut sc = cfg.scenario.clone();
        if let Some(v) = cfg.vehicles {
            if v == 0 {
                return Err(LoadgenError::Config("--vehicles must be at least 1".into()));
            }
            sc.fleet.vehicles = v;
        }
        if let Some(seed) = cfg.seed {
            sc.seed = seed;
        }
        sc.validate()
            .map_err(|e| LoadgenError::Config(e.to_string()))?;
        if sc.demand.is_on() {
            return Err(LoadgenError::Config(format!(
                "scenario {:?} has continuous demand ([demand] per_hour > 0 or trips); the load \
                 generator drives a fixed fleet: drop [demand] (or run it in `agdrp simulate`)",
                sc.name
            )));
        }
        let vehicles = sc.fleet.vehicles;
        let mut env =
            Environment::new(sc.clone()).map_err(|e| LoadgenError::Config(e.to_string()))?;
        env.reset(sc.seed);
        let conns = cfg
            .connections
            .unwrap_or(vehicles.div_ceil(100))
            .clamp(1, 256);
        let targets = match &cfg.city {
            Some(city) if city.targets.is_empty() => {
                return Err(LoadgenError::Config("--cells names no cell".into()))
            }
            Some(city) => city.targets.clone(),
            None => vec![cfg.target.clone()],
        };
        if cfg.city.is_some() && cfg.resume {
            return Err(LoadgenError::Config(
                "--resume drives one server; a city's cells hand vehicles over instead".into(),
            ));
        }
        let mut clients = Vec::with_capacity(targets.len());
        for t in &targets {
            clients.push(super::conn::connect(t, cfg.tls.as_ref(), conns).await?);
        }
        let addresses: Vec<String> = targets.iter().map(|t| super::city::dialable(t)).collect();
        let net = env.network().clone();
        let names = (0..net.num_intersections())
            .map(|i| {
                let m = IntersectionId::from_index(i);
                (net.intersection(m).name.clone(), m)
            })
            .collect();
        let ids: Vec<String> = (0..vehicles)
            .map(|i| format!("{}-{i}", cfg.id_prefix))
            .collect();
        let mut lat: BTreeMap<&'static str, Latency> = BTreeMap::new();
        // Attach in id order (so the server's indices follow the fleet's), several at a time
        // for large fleets.
        let window = if vehicles <= 1000 { 1 } else { 256 };
        let mut attach = Latency::default();
        let mut tokens = vec![String::new(); vehicles];
        let mut sessions = vec![String::new(); vehicles];
        let mut journal = match &cfg.journal {
            Some(p) => Some(
                super::journal::Journal::open(p)
                    .map_err(|e| LoadgenError::Config(format!("--journal {}: {e}", p.display())))?,
            ),
            None => None,
        };
        let mut set = JoinSet::new();
        let home: Vec<usize> = (0..vehicles)
            .map(|i| {
                let origin = env.bs().vehicle(VehicleId::from_index(i)).origin;
                cfg.city.as_ref().map_or(0, |c| c.home_of(&net, origin))
            })
            .collect();
        for (i, id) in ids.iter().enumerate() {
            let bv = env.bs().vehicle(VehicleId::from_index(i));
            let req = pb::AttachRequest {
                vehicle_id: id.clone(),
                origin: net.intersection(bv.origin).name.clone(),
                destination: net.intersection(bv.destination).name.clone(),
            };
            let mut c = clients[home[i]][i % conns].clone();
            set.spawn(async move {
                let t = Instant::now();
                let r = attach_with_backoff(&mut c, req).await;
                (i, r, t.elapsed())
            });
            if set.len() >= window {
                Self::attached(
                    &mut set,
                    &mut attach,
                    (&mut tokens, &mut sessions),
                    (&ids, &mut journal),
                )
                .await?;
            }
        }
        while !set.is_empty() {
            Self::attached(
                &mut set,
                &mut attach,
                (&mut tokens, &mut sessions),
                (&ids, &mut journal),
            )
            .await?;
        }
        let bearers = tokens
            .iter()
            .map(|t| {
                format!("Bearer {t}").parse::<Bearer>().map_err(|_| {
                    LoadgenError::Config("the server's session token is not ASCII".into())
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        lat.insert("attach", attach);
        let clock = clients[0][0]
            .clone()
            .clock(pb::ClockRequest {})
            .await
            .map_err(|s| call_err("Clock", &s))?
            .into_inner();
        let (gtx, grants) = mpsc::channel(65_536);
        let mut report_streams = JoinSet::new();
        let reports = if cfg.open_loop {
            vec![Vec::new(); clients.len()]
        } else {
            clients
                .iter()
                .map(|cell| open_report_streams(cell, &mut report_streams))
                .collect()
        };
        let out = LoadgenReport {
            target: targets.join(","),
            scenario: sc.name.clone(),
            vehicles,
            connections: conns,
            open_loop: cfg.open_loop,
            ..LoadgenReport::default()
        };
        let mut d = Driver {
            seq: vec![0; vehicles],
            cfg,
            env,
            clients,
            addresses,
            home,
            redirects: Vec::new(),
            ids,
            tokens,
            sessions,
            journal,
            bearers,
            names,
            grants,
            grants_tx: gtx,
            grant_tasks: JoinSet::new(),
            arrivals_cut: Vec::new(),
            lost: BTreeMap::new(),
            regrants: Vec::new(),
            server_trips_s: 0.0,
            clock,
            reports,
            report_streams,
            open_loop_reports: JoinSet::new(),
            lat,
            errors: Errors::default(),
            out,
        };
        let all: Vec<usize> = (0..vehicles).collect();
        d.grant_tasks = reconnect::open_grants(&d, &all, &d.grants_tx.clone()).await?;
        Ok(d)
    }

    /// Counts an arrival the server confirmed, with its travel time.
    fn arrived(&mut self, i: usize, trip_travel_time_s: f64) {
        self.out.server_arrived += 1;
        self.server_trips_s += trip_travel_time_s;
        if let Some(j) = &mut self.journal {
            j.log(
                super::journal::Acked::Arrived,
                &self.ids[i],
                &self.sessions[i],
            );
        }
    }

    async fn attached(
        set: &mut JoinSet<AttachDone>,
        lat: &mut Latency,
        (tokens, sessions): (&mut [String], &mut [String]),
        (ids, journal): (&[String], &mut Option<super::journal::Journal>),
    ) -> Result<(), LoadgenError> {
        if let Some(r) = set.join_next().await {
            let (i, r, took) = r.map_err(|e| LoadgenError::Config(format!("attach task: {e}")))?;
            let a = r.map_err(|s| call_err("Attach", &s))?.into_inner();
            if let Some(j) = journal {
                j.log(super::journal::Acked::Attach, &ids[i], &a.session_id);
            }
            tokens[i] = a.session_token;
            sessions[i] = a.session_id;
            lat.record(took);
        }
        Ok(())
    }

    /// The grants of `slot` of cell 0's clock: `expected` of them, waiting at most `wait` for
    /// stragglers, with every other cell's grant heard meanwhile (and redirects kept for
    /// [`Driver::follow_redirects`]).
    async fn grants_of(
        &mut self,
        slot: u64,
        expected: usize,
        wait: Duration,
        stash: &mut HashMap<u64, Vec<Granted>>,
    ) -> Vec<Granted> {
        let mut got = stash.remove(&slot).unwrap_or_default();
        let mut clocked = got.len();
        let deadline = tokio::time::Instant::now() + wait;
        loop {
            let msg = if clocked < expected {
                match tokio::time::timeout_at(deadline, self.grants.recv()).await {
                    Ok(Some(m)) => m,
                    Ok(None) | Err(_) => break,
                }
            } else {
                // The clock cell's are in: take what the others have sent, without waiting.
                match self.grants.try_recv() {
                    Ok(m) => m,
                    Err(_) => break,
                }
            };
            match msg {
                GrantMsg::Grant {
                    v,
                    cell: 0,
                    slot: s,
                    rb,
                } if s == slot => {
                    got.push((v, 0, s, rb));
                    clocked += 1;
                }
                GrantMsg::Grant {
                    v,
                    cell: 0,
                    slot: s,
                    rb,
                } if s > slot => stash.entry(s).or_default().push((v, 0, s, rb)),
                GrantMsg::Grant { cell: 0, .. } => self.out.grants_late += 1,
                GrantMsg::Grant { v, cell, slot, rb } => got.push((v, cell, slot, rb)),
                GrantMsg::Redirect { v, redirect } => {
                    self.redirects.push((v as usize, redirect, Instant::now()))
                }
            }
        }
        stash.retain(|s, _| *s > slot);
        got
    }

    /// Runs until the fleet has arrived, `max_steps`, or the configured duration.
    pub(super) async fn run(mut self) -> Result<LoadgenReport, LoadgenError> {
        let begun = Instant::now();
        let net = self.env.network().clone();
        let mut stash = HashMap::new();
        let mut last: Option<u64> = None;
        let mut hops = Latency::default();
        let mut decided: BTreeMap<String, u64> = BTreeMap::new();
        let mut action = Action::default();
        while !self.env.is_done() {
            if self.cfg.duration.is_some_and(|d| begun.elapsed() >= d) {
                break;
            }
            let tick = match self.clock.message().await {
                Ok(Some(t)) => t,
                Ok(None) if self.cfg.resume => {
                    self.reconnect("the clock stream ended".into()).await?;
                    (last, stash) = (None, HashMap::new());
                    continue;
                }
                Err(s) if self.cfg.resume => {
                    self.reconnect(format!("{:?}: {}", s.code(), s.message()))
                        .await?;
                    (last, stash) = (None, HashMap::new());
                    continue;
                }
                Ok(None) => return Err(LoadgenError::ClockEnded),
                Err(s) => return Err(call_err("Clock", &s)),
            };
            if let Some(l) = last {
                self.out.slots_skipped += tick.slot.saturating_sub(l + 1);
            }
            last = Some(tick.slot);
            let period = Duration::from_micros(tick.period_us);
            let wait = (period / 2).clamp(Duration::from_millis(2), Duration::from_millis(50));
            let grants = self
                .grants_of(tick.slot, tick.grants as usize, wait, &mut stash)
                .await;
            self.follow_redirects(&net).await;
            self.rehome(&net).await;

            // Next hops for the waiting vehicles, concurrently.
            action.clear();
            let mut set = JoinSet::new();
            for d in self.env.observation().decisions {
                let i = d.vehicle.index();
                if self.is_lost(i) {
                    continue; // its cell is gone: it asks none until one takes it
                }
                let req = pb::NextHopRequest {
                    vehicle_id: self.ids[i].clone(),
                    at: net.intersection(d.at).name.clone(),
                };
                let mut c = self.client(i);
                let v = d.vehicle;
                let req = authed(req, &self.bearers[i]);
                set.spawn(async move {
                    let t = Instant::now();
                    let r = c.next_hop(req).await;
                    (v, r, t.elapsed())
                });
            }
            let warm = self.out.slots < self.cfg.warmup_slots;
            while let Some(r) = set.join_next().await {
                let Ok((v, r, took)) = r else { continue };
                if warm {
                    self.lat.entry("next_hop_warmup").or_default().record(took);
                } else {
                    hops.record(took);
                }
                self.out.next_hop_requests += 1;
                match r {
                    Ok(h) => {
                        let h = h.into_inner();
                        *decided.entry(h.policy).or_default() += 1;
                        if let Some(&next) = self.names.get(&h.next_intersection) {
                            action.next_hops.push(NextHop { vehicle: v, next });
                        }
                    }
                    Err(s) => {
                        if lost_server(s.code()) {
                            self.cell_lost(v.index(), false);
                        }
                        self.errors.add("NextHop", s.code())
                    }
                }
            }
            let rbs = self.env.scenario().radio.rbs;
            let mut used = vec![false; rbs];
            // The real (cell, slot, RB) of each of the action's grants, which a city run
            // numbers 0.. in the fleet's own model (cells reuse RB numbers).
            let mut granted: Vec<(usize, u64, u32)> = Vec::new();
            // (More than one cell once a redirect was followed, even without --cells.)
            let city = self.clients.len() > 1;
            // One grant per vehicle and move (C1): another cell's clock may have put two of
            // its slots in one of ours; the newest is reported on.
            // A grant of a cell the vehicle has left since is not reported on.
            let mut grants: Vec<Granted> = grants
                .into_iter()
                .filter(|&(v, cell, _, _)| self.home.get(v as usize) == Some(&cell))
                .collect();
            if city {
                grants.sort_by_key(|&(v, _, slot, _)| (v, std::cmp::Reverse(slot)));
            }
            // Grants the fleet's model cannot take this step (a vehicle's older one, or more
            // than its RBs when the cells' slots fell unevenly into ours) are answered all
            // the same, as a real vehicle answers every grant: unanswered, its cell would
            // take the vehicle for unresponsive and grant it less.
            let mut answered_too: Vec<Granted> = Vec::new();
            for (v, cell, slot, rb) in grants {
                let vid = VehicleId::from_index(v as usize);
                let live = self
                    .env
                    .bs()
                    .vehicles()
                    .get(v as usize)
                    .is_some_and(|b| b.active);
                let model_rb = if city { granted.len() } else { rb as usize };
                let again = city && action.grants.last().is_some_and(|g| g.vehicle == vid);
                if live
                    && !again
                    && model_rb < used.len()
                    && !std::mem::replace(&mut used[model_rb], true)
                {
                    action.grants.push(crate::model::Grant {
                        vehicle: vid,
                        rb: crate::model::RbId(model_rb as u32),
                    });
                    granted.push((cell, slot, rb));
                } else if live && city {
                    answered_too.push((v, cell, slot, rb));
                }
            }
            let active_before: Vec<bool> =
                self.env.bs().vehicles().iter().map(|b| b.active).collect();
            if let Err(e) = self.env.step(&action) {
                tracing::warn!(error = %e, "server's answer not applicable; moving without it");
                action.next_hops.clear();
                self.env
                    .step(&action)
                    .map_err(|e| LoadgenError::Config(format!("fleet step: {e}")))?;
            }
            self.out.slots += 1;

            // Arrivals: a last NextHop at the destination detaches the vehicle.
            let mut arrivals = JoinSet::new();
            for (i, was) in active_before.iter().enumerate() {
                let bv = self.env.bs().vehicle(VehicleId::from_index(i));
                if *was && !bv.active {
                    let req = pb::NextHopRequest {
                        vehicle_id: self.ids[i].clone(),
                        at: net.intersection(bv.destination).name.clone(),
                    };
                    let mut c = self.client(i);
                    let req = authed(req, &self.bearers[i]);
                    arrivals
                        .spawn(async move { (i, c.next_hop(req).await.map(|r| r.into_inner())) });
                }
            }
            // Reports on this slot's grants, from the new positions.
            let positions: Vec<(Position, bool)> =
                self.env.true_positions().map(|(_, p, a)| (p, a)).collect();
            // A vehicle's older grants first: its reports go in slot order.
            answered_too.sort_by_key(|&(v, _, slot, _)| (v, slot));
            let model = action
                .grants
                .iter()
                .zip(&granted)
                .map(|(g, &(cell, slot, rb))| (g.vehicle.index() as u32, cell, slot, rb));
            let to_report: Vec<Granted> = answered_too.into_iter().chain(model).collect();
            for (v, cell, slot, rb) in to_report {
                let i = v as usize;
                let (pos, active) = positions[i];
                if !active {
                    continue;
                }
                self.seq[i] += 1;
                let req = pb::ReportRequest {
                    vehicle_id: self.ids[i].clone(),
                    position: Some(to_pb(&net, pos)),
                    speed_mps: self.env.scenario().fleet.speed_max_mps,
                    vehicle_time_ms: crate::api::now_ms(),
                    slot,
                    rb,
                    seq: self.seq[i],
                    // A fleet stream names each report's session; unary calls use metadata.
                    session_token: if self.cfg.open_loop {
                        String::new()
                    } else {
                        self.tokens[i].clone()
                    },
                };
                self.out.reports_sent += 1;
                if self.cfg.open_loop {
                    let mut c = self.client(i);
                    let req = authed(req, &self.bearers[i]);
                    let scheduled = Instant::now();
                    self.open_loop_reports.spawn(async move {
                        let r = c.report(req).await.map(|_| ());
                        (r, scheduled.elapsed())
                    });
                } else {
                    let streams = &self.reports[cell];
                    if streams[i % streams.len()].send(req).await.is_err() {
                        self.errors.add("ReportStream", Code::Unavailable);
                    }
                }
            }
            while let Some(r) = arrivals.join_next().await {
                match r {
                    Ok((i, Ok(h))) if h.arrived => self.arrived(i, h.trip_travel_time_s),
                    Ok((_, Ok(_))) | Err(_) => {}
                    // The server went away before the arrival was told: ask again on resume.
                    Ok((i, Err(s))) if self.cfg.resume && lost_server(s.code()) => {
                        self.arrivals_cut.push(i);
                        self.errors.add("NextHop", s.code());
                    }
                    Ok((i, Err(s))) => {
                        if lost_server(s.code()) {
                            self.cell_lost(i, true);
                        }
                        self.errors.add("NextHop", s.code())
                    }
                }
            }
            while let Some(r) = self.open_loop_reports.try_join_next() {
                self.count_unary_report(r);
            }
        }
        if self.out.server_arrived > 0 {
            self.out.server_mean_travel_time_s =
                Some(self.server_trips_s / self.out.server_arrived as f64);
        }
        self.finish(begun, hops, decided).await
    }

    fn count_unary_report(
        &mut self,
        r: Result<(Result<(), Status>, Duration), tokio::task::JoinError>,
    ) {
        let Ok((r, took)) = r else { return };
        self.lat.entry("report").or_default().record(took);
        match r {
            Ok(()) => self.out.reports_accepted += 1,
            Err(s) if s.code() == Code::FailedPrecondition => self.out.reports_refused += 1,
            Err(s) => self.errors.add("Report", s.code()),
        }
    }

    async fn finish(
        mut self,
        begun: Instant,
        hops: Latency,
        decided: BTreeMap<String, u64>,
    ) -> Result<LoadgenReport, LoadgenError> {
        self.reports.clear();
        while let Some(r) = self.report_streams.join_next().await {
            match r {
                Ok(Ok(counts)) => {
                    self.out.reports_accepted += counts.accepted;
                    self.out.reports_refused += counts.refused;
                }
                Ok(Err(s)) => self.errors.add("ReportStream", s.code()),
                Err(_) => self.errors.add("ReportStream", Code::Internal),
            }
        }
        while let Some(r) = self.open_loop_reports.join_next().await {
            self.count_unary_report(r);
        }
        let elapsed = begun.elapsed().as_secs_f64();
        if self.cfg.detach_at_end {
            let mut set = JoinSet::new();
            for (i, b) in self.env.bs().vehicles().iter().enumerate() {
                if b.active {
                    let mut c = self.client(i);
                    let req = authed(
                        pb::DetachRequest {
                            vehicle_id: self.ids[i].clone(),
                        },
                        &self.bearers[i],
                    );
                    set.spawn(async move { (i, c.detach(req).await) });
                }
            }
            while let Some(r) = set.join_next().await {
                match r {
                    Ok((i, Ok(_))) => {
                        if let Some(j) = &mut self.journal {
                            j.log(
                                super::journal::Acked::Detached,
                                &self.ids[i],
                                &self.sessions[i],
                            );
                        }
                    }
                    Ok((_, Err(s))) if s.code() != Code::NotFound => {
                        self.errors.add("Detach", s.code())
                    }
                    _ => {}
                }
            }
        }
        self.grant_tasks.abort_all();
        let m = self.env.metrics();
        let mut out = self.out;
        out.duration_s = elapsed;
        out.warmup_slots = self.cfg.warmup_slots.min(out.slots);
        out.reports_per_s = out.reports_accepted as f64 / elapsed.max(1e-9);
        let h = hops.summary();
        out.next_hop_p50_ms = h.p50_ms;
        out.next_hop_p99_ms = h.p99_ms;
        out.next_hop_p999_ms = h.p999_ms;
        self.lat.insert("next_hop", hops);
        out.latency = self.lat.iter().map(|(k, v)| (*k, v.summary())).collect();
        out.errors = self.errors.total();
        out.errors_by_status = self.errors;
        out.arrived = m.arrived;
        out.mean_aoi_slots = m.mean_aoi_slots;
        out.aoi_bound_slots = m.aoi_bound_slots;
        out.mean_vehicle_travel_time_s = m.mean_vehicle_travel_time_s;
        out.mean_road_travel_time_s = m.mean_road_travel_time_s;
        out.decided_by = decided;
        Ok(out)
    }
}
