//! The `agdrp.v1.BaseStation` gRPC service over the live cell.
//!
//! Each call converts its request (`crate::api::convert`, which names the offending field),
//! takes who is calling ([`Caller`]: the bearer token of its `authorization` metadata, its
//! peer address, and under mutual TLS the vehicle ids its certificate names), runs one cell
//! operation, which checks that credential, and maps the outcome onto a status:
//! INVALID_ARGUMENT, UNAUTHENTICATED, PERMISSION_DENIED, NOT_FOUND, ALREADY_EXISTS,
//! RESOURCE_EXHAUSTED, FAILED_PRECONDITION (with the reason), UNAVAILABLE while shutting
//! down. Internal errors are logged and answered with a fixed message, never their detail.
//! Every call is counted by method and final status code in `agdrp_grpc_requests_total`. What
//! is recorded is not decided here: the cell tells its subscribers (persistence among them)
//! what each call changed.

use super::cell::{CellHandle, Report};
use super::config::CellError;
use crate::api::convert;
use crate::api::pb;
use crate::api::pb::base_station_server::BaseStation;
use crate::server::identity::{bearer_token, certificate_names, Caller, TokenDigest};
use std::pin::Pin;
use tokio_stream::{Stream, StreamExt};
use tonic::{Request, Response, Status, Streaming};

/// The service; cheap to clone.
#[derive(Clone)]
pub struct Service {
    cell: CellHandle,
}

impl Service {
    pub fn new(cell: CellHandle) -> Self {
        Service { cell }
    }

    /// Counts a call's outcome in `agdrp_grpc_requests_total`.
    fn counted<T>(&self, method: &'static str, r: Result<T, Status>) -> Result<T, Status> {
        self.cell.metrics().counted(method, r)
    }
}

/// Maps a cell refusal onto a gRPC status.
pub fn status(e: CellError) -> Status {
    match e {
        CellError::InvalidArgument(f) => Status::invalid_argument(f.to_string()),
        CellError::NotFound(_) => Status::not_found(e.to_string()),
        CellError::AlreadyExists(_) => Status::already_exists(e.to_string()),
        CellError::FailedPrecondition(reason) => Status::failed_precondition(reason),
        CellError::Unauthenticated(why) => Status::unauthenticated(why),
        CellError::PermissionDenied(why) => Status::permission_denied(why),
        CellError::ResourceExhausted(why) => Status::resource_exhausted(why),
        CellError::Unavailable | CellError::StoreBehind(_) => Status::unavailable(e.to_string()),
        CellError::Internal(detail) => {
            tracing::error!(%detail, "internal error");
            Status::internal("internal error")
        }
    }
}

/// Who is calling: the request's bearer token, its peer, and (mutual TLS) its certificate's
/// names — an empty list when the server asks for certificates and none came, so that such a
/// call speaks for nobody.
fn caller<T>(cell: &CellHandle, req: &Request<T>) -> Caller {
    let token = req
        .metadata()
        .get(crate::server::identity::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(bearer_token)
        .map(TokenDigest::of);
    let mutual = cell.config().tls.as_ref().is_some_and(|t| t.is_mutual());
    let names = mutual.then(|| {
        req.peer_certs()
            .and_then(|certs| certs.first().map(|c| certificate_names(c.as_ref())))
            .unwrap_or_default()
            .into()
    });
    Caller {
        token,
        peer: req.remote_addr().map(|a| a.ip()),
        names,
    }
}

fn report_of(cell: &CellHandle, r: &pb::ReportRequest) -> Result<Report, CellError> {
    let position = match &r.position {
        Some(pb::report_request::Position::Coordinates(c)) => {
            let (x, y) = convert::point(c)?;
            cell.snap_point(&r.vehicle_id, x, y)?
        }
        p => convert::position(cell.network(), p.as_ref())?,
    };
    Ok(Report {
        position,
        speed_mps: r.speed_mps,
        vehicle_time_ms: r.vehicle_time_ms,
        slot: r.slot,
        rb: r.rb,
        seq: r.seq,
    })
}

async fn one_report(
    cell: &CellHandle,
    r: &pb::ReportRequest,
    caller: &Caller,
) -> Result<pb::ReportResponse, CellError> {
    convert::vehicle_id("vehicle_id", &r.vehicle_id)?;
    let report = report_of(cell, r)?;
    let caller = caller.with_token(&r.session_token);
    let a = cell.report(&r.vehicle_id, &report, &caller).await?;
    Ok(pb::ReportResponse {
        accepted: true,
        aoi_slots: a.aoi_slots,
        arrived: a.arrived,
        trip_travel_time_s: a.trip_travel_time_s.unwrap_or(0.0),
    })
}

type GrantStream = Pin<Box<dyn Stream<Item = Result<pb::Grant, Status>> + Send + 'static>>;
type ClockStream = Pin<Box<dyn Stream<Item = Result<pb::SlotTick, Status>> + Send + 'static>>;

impl Service {
    async fn attach_call(
        &self,
        req: Request<pb::AttachRequest>,
    ) -> Result<Response<pb::AttachResponse>, Status> {
        let who = caller(&self.cell, &req);
        let r = req.into_inner();
        let a = self
            .cell
            .attach(&r.vehicle_id, &r.origin, &r.destination, &who)
            .await
            .map_err(status)?;
        Ok(Response::new(pb::AttachResponse {
            session_token: a.token.expose().to_owned(),
            session_id: a.session_id,
            vehicle_index: a.vehicle_index,
            slot_ms: self.cell.config().slot_ms,
            current_slot: a.current_slot,
        }))
    }

    async fn resume_call(
        &self,
        req: Request<pb::ResumeRequest>,
    ) -> Result<Response<pb::ResumeResponse>, Status> {
        use pb::report_request::Position as P;
        use pb::resume_request::Position as R;
        let who = caller(&self.cell, &req);
        let r = req.into_inner();
        convert::vehicle_id("vehicle_id", &r.vehicle_id).map_err(|e| status(e.into()))?;
        let p = r.position.map(|p| match p {
            R::OnLink(o) => P::OnLink(o),
            R::AtIntersection(a) => P::AtIntersection(a),
        });
        let at =
            convert::position(self.cell.network(), p.as_ref()).map_err(|e| status(e.into()))?;
        let a = if r.handover_token.is_empty() {
            match self.cell.resume(&r.vehicle_id, &r.session_id, at, &who) {
                // Not suspended here: in a city, perhaps a dead cell's vehicle re-homing.
                Err(CellError::NotFound(_)) if self.cell.cluster().is_some() => {
                    self.cell
                        .rehome(&r.vehicle_id, &r.session_id, at, &who)
                        .await
                }
                done => done,
            }
        } else {
            let handover = TokenDigest::of(&r.handover_token);
            self.cell
                .take_over(&r.vehicle_id, &r.session_id, at, &handover, &who)
                .await
        }
        .map_err(status)?;
        Ok(Response::new(pb::ResumeResponse {
            session_id: a.session_id,
            vehicle_index: a.vehicle_index,
            slot_ms: self.cell.config().slot_ms,
            current_slot: a.current_slot,
            hops: a.hops,
        }))
    }

    async fn grants_call(
        &self,
        req: Request<pb::GrantsRequest>,
    ) -> Result<Response<GrantStream>, Status> {
        let who = caller(&self.cell, &req);
        let id = req.into_inner().vehicle_id;
        let rx = self.cell.subscribe(&id, &who).map_err(status)?;
        let stream = tokio_stream::wrappers::ReceiverStream::new(rx).map(|g| {
            Ok(pb::Grant {
                slot: g.slot,
                rb: g.rb,
                aoi_slots: g.aoi_slots,
                redirect: g.redirect.map(|r| pb::Redirect {
                    cell: r.cell,
                    grpc_address: r.grpc_address.clone(),
                    handover_token: r.handover_token.clone(),
                    session_id: r.session_id.clone(),
                    timeout_ms: r.timeout_ms,
                }),
            })
        });
        Ok(Response::new(Box::pin(stream)))
    }

    async fn report_call(
        &self,
        req: Request<pb::ReportRequest>,
    ) -> Result<Response<pb::ReportResponse>, Status> {
        let who = caller(&self.cell, &req);
        let resp = one_report(&self.cell, req.get_ref(), &who)
            .await
            .map_err(status)?;
        Ok(Response::new(resp))
    }

    async fn report_stream_call(
        &self,
        req: Request<Streaming<pb::ReportRequest>>,
    ) -> Result<Response<pb::ReportStreamResponse>, Status> {
        let who = caller(&self.cell, &req);
        let mut stream = req.into_inner();
        let (mut accepted, mut refused) = (0u64, 0u64);
        while let Some(msg) = stream.next().await {
            let r = msg?;
            match one_report(&self.cell, &r, &who).await {
                Ok(_) => accepted += 1,
                Err(CellError::Internal(detail)) => {
                    return Err(status(CellError::Internal(detail)));
                }
                Err(e) => {
                    refused += 1;
                    tracing::debug!(vehicle = %r.vehicle_id, reason = %e, "report refused");
                }
            }
        }
        Ok(Response::new(pb::ReportStreamResponse {
            accepted,
            refused,
        }))
    }

    async fn next_hop_call(
        &self,
        req: Request<pb::NextHopRequest>,
    ) -> Result<Response<pb::NextHopResponse>, Status> {
        let who = caller(&self.cell, &req);
        let r = req.into_inner();
        let hop = self
            .cell
            .next_hop(&r.vehicle_id, &r.at, &who)
            .await
            .map_err(status)?;
        let net = self.cell.network();
        let (next_intersection, link) = match hop.next {
            Some((m, l)) => (net.intersection(m).name.clone(), convert::link_name(net, l)),
            None => (String::new(), String::new()),
        };
        Ok(Response::new(pb::NextHopResponse {
            next_intersection,
            link,
            estimated_link_travel_time_s: hop.link_travel_time_s,
            estimated_remaining_travel_time_s: hop.remaining_travel_time_s,
            uncertainty_s: hop.uncertainty_s,
            policy: hop.policy,
            arrived: hop.arrived,
            trip_travel_time_s: hop.trip_travel_time_s.unwrap_or(0.0),
        }))
    }

    async fn clock_call(&self) -> Result<Response<ClockStream>, Status> {
        let mut rx = self
            .cell
            .subscribe_slots()
            .ok_or_else(|| status(CellError::Unavailable))?;
        let slot_ms = self.cell.config().slot_ms;
        let period_us = self.cell.config().slot_period().as_micros() as u64;
        let (tx, out) = tokio::sync::mpsc::channel(64);
        tokio::spawn(async move {
            use tokio::sync::broadcast::error::RecvError;
            loop {
                let t = match rx.recv().await {
                    Ok(t) => t,
                    // A client that fell behind skips the slots it missed.
                    Err(RecvError::Lagged(_)) => continue,
                    // The cell closed (shutdown): the stream ends.
                    Err(RecvError::Closed) => break,
                };
                let tick = pb::SlotTick {
                    slot: t.slot,
                    grants: t.grants,
                    slot_ms,
                    period_us,
                };
                if tx.send(Ok(tick)).await.is_err() {
                    break;
                }
            }
        });
        Ok(Response::new(Box::pin(
            tokio_stream::wrappers::ReceiverStream::new(out),
        )))
    }

    async fn detach_call(
        &self,
        req: Request<pb::DetachRequest>,
    ) -> Result<Response<pb::DetachResponse>, Status> {
        let who = caller(&self.cell, &req);
        let id = req.into_inner().vehicle_id;
        self.cell.detach(&id, &who).await.map_err(status)?;
        Ok(Response::new(pb::DetachResponse {}))
    }
}

#[tonic::async_trait]
impl BaseStation for Service {
    async fn attach(
        &self,
        req: Request<pb::AttachRequest>,
    ) -> Result<Response<pb::AttachResponse>, Status> {
        let r = self.attach_call(req).await;
        self.counted("Attach", r)
    }

    async fn resume(
        &self,
        req: Request<pb::ResumeRequest>,
    ) -> Result<Response<pb::ResumeResponse>, Status> {
        let r = self.resume_call(req).await;
        self.counted("Resume", r)
    }

    type GrantsStream = GrantStream;

    async fn grants(
        &self,
        req: Request<pb::GrantsRequest>,
    ) -> Result<Response<Self::GrantsStream>, Status> {
        let r = self.grants_call(req).await;
        self.counted("Grants", r)
    }

    async fn report(
        &self,
        req: Request<pb::ReportRequest>,
    ) -> Result<Response<pb::ReportResponse>, Status> {
        let r = self.report_call(req).await;
        self.counted("Report", r)
    }

    async fn report_stream(
        &self,
        req: Request<Streaming<pb::ReportRequest>>,
    ) -> Result<Response<pb::ReportStreamResponse>, Status> {
        let r = self.report_stream_call(req).await;
        self.counted("ReportStream", r)
    }

    async fn next_hop(
        &self,
        req: Request<pb::NextHopRequest>,
    ) -> Result<Response<pb::NextHopResponse>, Status> {
        let r = self.next_hop_call(req).await;
        self.counted("NextHop", r)
    }

    type ClockStream = ClockStream;

    async fn clock(
        &self,
        _req: Request<pb::ClockRequest>,
    ) -> Result<Response<Self::ClockStream>, Status> {
        let r = self.clock_call().await;
        self.counted("Clock", r)
    }

    async fn detach(
        &self,
        req: Request<pb::DetachRequest>,
    ) -> Result<Response<pb::DetachResponse>, Status> {
        let r = self.detach_call(req).await;
        self.counted("Detach", r)
    }
}
