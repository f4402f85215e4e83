//! A city fleet riding out a cell that dies (docs/CLUSTER.md "A cell that dies").
//!
//! A vehicle whose call to its cell fails because the cell is not there (UNAVAILABLE and the
//! like, not a refusal on the call's merits) stops asking it and, each slot from then, calls
//! `Resume` — its session id, its session token, where it truly stands, no handover token —
//! at the cells nearest it first, its own among them (restarted, it may hold the session
//! again): the first that takes it serves it from then (its grants stream is opened there;
//! an arrival the outage cut off is asked again). A neighbour refuses while the dead cell's
//! liveness key has not expired (FAILED_PRECONDITION), so the vehicle retries on the next
//! slot; when its own cell answers that it serves it (alive after all: the failure was
//! transient), the vehicle stays. Past [`REHOME_FOR`] it is counted in `rehome_failed` and
//! left alone. A redirect the vehicle could not follow (the target was lost) leaves it with
//! its cell, which takes it back when the handover times out: its grants stream there is
//! opened again as soon as the cell answers it.

use super::reconnect::grant_stream;
use super::{authed, lost_server, Driver};
use crate::api::pb;
use crate::model::{Network, Position, VehicleId};
use futures_util::StreamExt as _;
use std::time::{Duration, Instant};
use tokio::task::JoinSet;
use tonic::Code;

/// How long a vehicle keeps looking for a cell that takes it.
pub const REHOME_FOR: Duration = Duration::from_secs(30);

/// A vehicle looking for a cell: since when, and whether its arrival is to be told.
#[derive(Clone, Copy, Debug)]
pub(super) struct Lost {
    pub since: Instant,
    pub arriving: bool,
}

impl Driver {
    /// Vehicle `i`'s cell was not there for one of its calls (city runs only).
    pub(super) fn cell_lost(&mut self, i: usize, arriving: bool) {
        if self.cfg.city.is_none() {
            return;
        }
        let e = self.lost.entry(i).or_insert(Lost {
            since: Instant::now(),
            arriving,
        });
        e.arriving |= arriving;
    }

    /// Whether vehicle `i` is looking for a cell (its calls would go nowhere).
    pub(super) fn is_lost(&self, i: usize) -> bool {
        self.lost.contains_key(&i)
    }

    /// Tries once, concurrently, to re-home every lost vehicle (see the module docs).
    pub(super) async fn rehome(&mut self, net: &Network) {
        self.regrant().await;
        let Some(city) = self.cfg.city.clone() else {
            return;
        };
        if self.lost.is_empty() {
            return;
        }
        let positions: Vec<(Position, bool)> =
            self.env.true_positions().map(|(_, p, a)| (p, a)).collect();
        let mut set = JoinSet::new();
        for (&i, lost) in &self.lost {
            let at = if lost.arriving {
                Position::At(self.env.bs().vehicle(VehicleId::from_index(i)).destination)
            } else {
                positions[i].0
            };
            let position = super::resume_position(net, at);
            let req = pb::ResumeRequest {
                vehicle_id: self.ids[i].clone(),
                session_id: self.sessions[i].clone(),
                position: Some(position),
                handover_token: String::new(),
            };
            let tries: Vec<_> = city
                .by_distance(net, at)
                .into_iter()
                .filter(|&k| k < self.clients.len())
                .map(|k| (k, self.clients[k][i % self.clients[k].len()].clone()))
                .collect();
            let (home, bearer) = (self.home[i], self.bearers[i].clone());
            set.spawn(async move {
                for (k, mut c) in tries {
                    match c.resume(authed(req.clone(), &bearer)).await {
                        Ok(_) => return (i, Some(k), None),
                        // Its own cell, alive, says it serves it: it was never lost.
                        Err(s) if k == home && !lost_server(s.code()) => {
                            let serves = s.code() == Code::FailedPrecondition;
                            return (i, serves.then_some(home), Some(s.code()));
                        }
                        // A neighbour that answers: the cell is not dead to it yet, nor to
                        // the farther ones: next slot.
                        Err(s) if s.code() == Code::FailedPrecondition => break,
                        Err(_) => {}
                    }
                }
                (i, None, None)
            });
        }
        let mut listen = Vec::new();
        while let Some(done) = set.join_next().await {
            let Ok((i, took, code)) = done else { continue };
            let Some(lost) = self.lost.get(&i).copied() else {
                continue;
            };
            match (took, code) {
                (Some(k), None) => {
                    self.lost.remove(&i);
                    self.home[i] = k;
                    self.out.rehomed += 1;
                    self.lat
                        .entry("rehome")
                        .or_default()
                        .record(lost.since.elapsed());
                    if lost.arriving {
                        self.arrivals_cut.push(i);
                    } else {
                        listen.push(i);
                    }
                }
                // Served all along by its own cell.
                (Some(_), Some(_)) => {
                    self.lost.remove(&i);
                }
                _ if lost.since.elapsed() >= REHOME_FOR => {
                    self.lost.remove(&i);
                    self.out.rehome_failed += 1;
                    if let Some(c) = code {
                        self.errors.add("Resume", c);
                    }
                    tracing::warn!(vehicle = %self.ids[i], "no cell took the vehicle");
                }
                _ => {}
            }
        }
        self.finish_cut_arrivals().await;
        for i in listen {
            if self.listen(i).await.is_err() {
                self.regrants.push((i, Instant::now()));
            }
        }
    }

    /// Opens vehicle `i`'s grants stream at its cell and feeds it to the slot loop.
    pub(super) async fn listen(&mut self, i: usize) -> Result<(), tonic::Code> {
        match grant_stream(self, i).await {
            Ok(mut stream) => {
                let tx = self.grants_tx.clone();
                self.grant_tasks.spawn(async move {
                    while let Some(Ok(m)) = stream.next().await {
                        if tx.send(m).await.is_err() {
                            break;
                        }
                    }
                });
                Ok(())
            }
            Err(e) => {
                tracing::debug!(error = %e, vehicle = %self.ids[i], "grants stream not open");
                Err(Code::Unavailable)
            }
        }
    }

    /// Opens again the grants streams a failed handover ended (the old cell answers them
    /// once it has taken the vehicle back), each until [`REHOME_FOR`].
    async fn regrant(&mut self) {
        let positions: Vec<bool> = self.env.true_positions().map(|(_, _, a)| a).collect();
        for (i, since) in std::mem::take(&mut self.regrants) {
            if !positions.get(i).copied().unwrap_or(false) || self.is_lost(i) {
                continue;
            }
            if self.listen(i).await.is_err() && since.elapsed() < REHOME_FOR {
                self.regrants.push((i, since));
            }
        }
    }
}
