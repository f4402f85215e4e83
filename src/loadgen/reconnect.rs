//! `agdrp loadgen --resume`: a fleet that rides out a server restart as real vehicles would.
//!
//! When the slot clock is lost (the server stopped or was killed), the driver waits for the
//! server to come back (tonic's channels reconnect by themselves; the clock is asked again
//! every 200 ms, for up to [`RECONNECT_FOR`]), then `Resume`s every vehicle still driving with
//! its session id, its token and its true position (mid-link too), finishes the arrivals the
//! outage interrupted, reopens the grant and report streams, and goes on with the new clock.
//! A vehicle whose session the server no longer holds is counted in `resume_refused` and left
//! out (it would have to attach anew). docs/API.md "Restarts".

use super::{authed, call_err, Driver, GrantMsg};
use crate::api::pb;
use crate::loadgen::LoadgenError;
use crate::model::VehicleId;
use futures_util::StreamExt as _;
use std::time::{Duration, Instant};
use tokio::sync::mpsc;
use tokio::task::JoinSet;
use tonic::Code;

/// How long the driver waits for a lost server to come back.
pub const RECONNECT_FOR: Duration = Duration::from_secs(60);

/// Reads the grant streams of `which` vehicles, one task per connection (merged streams).
pub(super) async fn open_grants(
    d: &Driver,
    which: &[usize],
    tx: &mpsc::Sender<GrantMsg>,
) -> Result<JoinSet<()>, LoadgenError> {
    let conns = d.clients[0].len();
    let mut per_conn: Vec<Vec<_>> = (0..conns).map(|_| Vec::new()).collect();
    for &i in which {
        let stream = grant_stream(d, i).await?;
        per_conn[i % conns].push(stream);
    }
    let mut tasks = JoinSet::new();
    for streams in per_conn.into_iter().filter(|s| !s.is_empty()) {
        let tx = tx.clone();
        tasks.spawn(async move {
            let mut merged = futures_util::stream::select_all(streams);
            // A stream that ends or fails (its vehicle detached) just leaves the merge.
            while let Some(item) = merged.next().await {
                if let Ok(g) = item {
                    if tx.send(g).await.is_err() {
                        break;
                    }
                }
            }
        });
    }
    Ok(tasks)
}

/// Vehicle `i`'s grant stream at the cell serving it, as [`GrantMsg`]s.
pub(super) async fn grant_stream(
    d: &Driver,
    i: usize,
) -> Result<futures_util::stream::BoxStream<'static, Result<GrantMsg, tonic::Status>>, LoadgenError>
{
    let req = pb::GrantsRequest {
        vehicle_id: d.ids[i].clone(),
    };
    let stream = d
        .client(i)
        .grants(authed(req, &d.bearers[i]))
        .await
        .map_err(|s| call_err("Grants", &s))?
        .into_inner();
    let (v, cell) = (i as u32, d.home[i]);
    Ok(stream
        .map(move |g| {
            g.map(|g| match g.redirect {
                Some(redirect) => GrantMsg::Redirect { v, redirect },
                None => GrantMsg::Grant {
                    v,
                    cell,
                    slot: g.slot,
                    rb: g.rb,
                },
            })
        })
        .boxed())
}

impl Driver {
    /// Waits for the server to come back and resumes the fleet on it (see the module docs);
    /// an error when it does not come back in time.
    pub(super) async fn reconnect(&mut self, lost: String) -> Result<(), LoadgenError> {
        tracing::warn!(%lost, "server lost; waiting for it to come back");
        self.grant_tasks.abort_all();
        let t = Instant::now();
        self.clock = loop {
            match self.clients[0][0].clone().clock(pb::ClockRequest {}).await {
                Ok(s) => break s.into_inner(),
                Err(s) if t.elapsed() < RECONNECT_FOR => {
                    tracing::debug!(status = ?s.code(), "server not back yet");
                    tokio::time::sleep(Duration::from_millis(200)).await;
                }
                Err(s) => return Err(call_err("Clock", &s)),
            }
        };
        self.out.reconnects += 1;
        let net = self.env.network().clone();
        // Every vehicle still driving, and those whose arrival the outage cut off.
        let mut driving = Vec::new();
        let positions: Vec<_> = self.env.true_positions().map(|(_, p, a)| (p, a)).collect();
        for (i, (pos, active)) in positions.into_iter().enumerate() {
            let arriving = self.arrivals_cut.contains(&i);
            if !(active || arriving) || self.sessions[i].is_empty() {
                continue;
            }
            let at = if arriving {
                let dest = self.env.bs().vehicle(VehicleId::from_index(i)).destination;
                crate::model::Position::At(dest)
            } else {
                pos
            };
            let position = super::resume_position(&net, at);
            let req = pb::ResumeRequest {
                vehicle_id: self.ids[i].clone(),
                session_id: self.sessions[i].clone(),
                position: Some(position),
                handover_token: String::new(),
            };
            let mut c = self.client(i);
            match c.resume(authed(req, &self.bearers[i])).await {
                Ok(_) => {
                    self.out.resumed += 1;
                    if active {
                        driving.push(i);
                    }
                }
                Err(s) => {
                    self.out.resume_refused += 1;
                    self.errors.add("Resume", s.code());
                }
            }
        }
        tracing::info!(
            resumed = self.out.resumed,
            refused = self.out.resume_refused,
            took = ?t.elapsed(),
            "fleet resumed on the restarted server"
        );
        self.finish_cut_arrivals().await;
        self.grant_tasks = open_grants(self, &driving, &self.grants_tx.clone()).await?;
        if !self.cfg.open_loop {
            self.reports = vec![super::open_report_streams(
                &self.clients[0],
                &mut self.report_streams,
            )];
        }
        Ok(())
    }

    /// The arrivals the outage cut off, asked again now that their trips are resumed.
    pub(super) async fn finish_cut_arrivals(&mut self) {
        for i in std::mem::take(&mut self.arrivals_cut) {
            let dest = self.env.bs().vehicle(VehicleId::from_index(i)).destination;
            let req = pb::NextHopRequest {
                vehicle_id: self.ids[i].clone(),
                at: self.env.network().intersection(dest).name.clone(),
            };
            let mut c = self.client(i);
            match c.next_hop(authed(req, &self.bearers[i])).await {
                Ok(h) if h.get_ref().arrived => self.arrived(i, h.get_ref().trip_travel_time_s),
                Ok(_) => {}
                Err(s) if s.code() == Code::NotFound => {}
                Err(s) => self.errors.add("NextHop", s.code()),
            }
        }
    }
}
