//! A city fleet following its cells' redirects (`crate::loadgen::city`): a vehicle told on its
//! grants stream that another cell takes it over calls `Resume` there with its session, its
//! token and the handover token, from where it stands, then listens to its grants there. A
//! refused or failed `Resume` leaves it with its old cell, which takes it back when the
//! handover times out (its grants stream there is opened again: `driver::rehome`).

use super::{authed, open_report_streams, Driver};
use crate::api::pb;
use crate::loadgen::city::dialable;
use crate::loadgen::LoadgenError;
use crate::model::{Network, Position};
use tokio::task::JoinSet;

impl Driver {
    /// Follows every redirect heard since the last slot, concurrently; returns when all are
    /// answered.
    pub(super) async fn follow_redirects(&mut self, net: &Network) {
        while self.grant_tasks.try_join_next().is_some() {}
        if self.redirects.is_empty() {
            return;
        }
        let todo = std::mem::take(&mut self.redirects);
        let positions: Vec<(Position, bool)> =
            self.env.true_positions().map(|(_, p, a)| (p, a)).collect();
        let mut set = JoinSet::new();
        for (i, r, heard) in todo {
            let Some(&(pos, active)) = positions.get(i) else {
                continue;
            };
            if !active || r.session_id != self.sessions[i] {
                continue; // arrived meanwhile, or a stale session's
            }
            let cell = match self.cell_at(&r.grpc_address).await {
                Ok(c) => c,
                Err(e) => {
                    tracing::warn!(error = %e, address = %r.grpc_address, "redirect to a cell that cannot be reached");
                    self.out.handovers_failed += 1;
                    self.regrants.push((i, std::time::Instant::now()));
                    continue;
                }
            };
            let position = super::resume_position(net, pos);
            let req = pb::ResumeRequest {
                vehicle_id: self.ids[i].clone(),
                session_id: r.session_id.clone(),
                position: Some(position),
                handover_token: r.handover_token,
            };
            let conns = &self.clients[cell];
            let mut c = conns[i % conns.len()].clone();
            let req = authed(req, &self.bearers[i]);
            set.spawn(async move {
                let r = c.resume(req).await;
                (i, cell, r, heard.elapsed())
            });
        }
        while let Some(done) = set.join_next().await {
            let Ok((i, cell, r, took)) = done else {
                continue;
            };
            match r {
                Ok(_) => {
                    self.home[i] = cell;
                    self.out.handovers += 1;
                    self.lat.entry("handover").or_default().record(took);
                    if self.listen(i).await.is_err() {
                        self.errors.add("Grants", tonic::Code::Unavailable);
                        self.regrants.push((i, std::time::Instant::now()));
                    }
                }
                Err(s) => {
                    // Its old cell takes it back past the handover timeout: listen there.
                    self.out.handovers_failed += 1;
                    self.regrants.push((i, std::time::Instant::now()));
                    self.errors.add("Resume", s.code());
                    tracing::debug!(vehicle = %self.ids[i], status = ?s.code(), message = s.message(), "handover refused");
                }
            }
        }
    }

    /// The index of the cell at `address`, connecting to it when it is new.
    async fn cell_at(&mut self, address: &str) -> Result<usize, LoadgenError> {
        let url = dialable(address);
        if let Some(k) = self.addresses.iter().position(|a| *a == url) {
            return Ok(k);
        }
        let conns = self.clients[0].len();
        let clients = super::super::conn::connect(&url, self.cfg.tls.as_ref(), conns).await?;
        let reports = if self.cfg.open_loop {
            Vec::new()
        } else {
            open_report_streams(&clients, &mut self.report_streams)
        };
        self.reports.push(reports);
        self.clients.push(clients);
        self.addresses.push(url);
        Ok(self.clients.len() - 1)
    }
}
