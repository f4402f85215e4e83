//! A `agdrp.v1.BaseStation` client that remembers each vehicle's session token.
//!
//! [`Vehicles`] has the generated client's method names and argument types: `attach` keeps
//! the token its answer carries, and every later call presents the token of the vehicle its
//! message names (`authorization: Bearer …`), as a real vehicle does. `raw` is the bare client,
//! for the tests that call without (or with someone else's) credential.

use agdrp::api::pb;
use agdrp::api::pb::base_station_client::BaseStationClient;
use std::collections::HashMap;
use tonic::transport::Channel;
use tonic::{Request, Response, Status, Streaming};

/// A client plus the session tokens of the vehicles it attached.
#[derive(Clone)]
pub struct Vehicles {
    pub raw: BaseStationClient<Channel>,
    tokens: HashMap<String, String>,
}

/// `msg` as a request carrying `token` as its bearer credential.
pub fn with_token<T>(msg: T, token: &str) -> Request<T> {
    let mut r = Request::new(msg);
    r.metadata_mut().insert(
        "authorization",
        format!("Bearer {token}").parse().expect("an ASCII token"),
    );
    r
}

impl Vehicles {
    pub fn new(raw: BaseStationClient<Channel>) -> Self {
        Vehicles {
            raw,
            tokens: HashMap::new(),
        }
    }

    /// The session token of `id` (empty if it never attached through this client).
    pub fn token(&self, id: &str) -> String {
        self.tokens.get(id).cloned().unwrap_or_default()
    }

    /// Remembers `token` as `id`'s (e.g. one attached by another client).
    pub fn set_token(&mut self, id: &str, token: &str) {
        self.tokens.insert(id.to_owned(), token.to_owned());
    }

    fn authed<T>(&self, id: &str, msg: T) -> Request<T> {
        with_token(msg, &self.token(id))
    }

    pub async fn attach(
        &mut self,
        r: pb::AttachRequest,
    ) -> Result<Response<pb::AttachResponse>, Status> {
        let id = r.vehicle_id.clone();
        let resp = self.raw.attach(r).await?;
        self.tokens.insert(id, resp.get_ref().session_token.clone());
        Ok(resp)
    }

    pub async fn grants(
        &mut self,
        r: pb::GrantsRequest,
    ) -> Result<Response<Streaming<pb::Grant>>, Status> {
        let req = self.authed(&r.vehicle_id.clone(), r);
        self.raw.grants(req).await
    }

    pub async fn report(
        &mut self,
        r: pb::ReportRequest,
    ) -> Result<Response<pb::ReportResponse>, Status> {
        let req = self.authed(&r.vehicle_id.clone(), r);
        self.raw.report(req).await
    }

    /// Reports on one stream, each carrying its vehicle's token in `session_token`.
    pub async fn report_stream(
        &mut self,
        reports: Vec<pb::ReportRequest>,
    ) -> Result<Response<pb::ReportStreamResponse>, Status> {
        let reports: Vec<_> = reports
            .into_iter()
            .map(|mut r| {
                if r.session_token.is_empty() {
                    r.session_token = self.token(&r.vehicle_id);
                }
                r
            })
            .collect();
        self.raw.report_stream(tokio_stream::iter(reports)).await
    }

    pub async fn next_hop(
        &mut self,
        r: pb::NextHopRequest,
    ) -> Result<Response<pb::NextHopResponse>, Status> {
        let req = self.authed(&r.vehicle_id.clone(), r);
        self.raw.next_hop(req).await
    }

    pub async fn resume(
        &mut self,
        r: pb::ResumeRequest,
    ) -> Result<Response<pb::ResumeResponse>, Status> {
        let req = self.authed(&r.vehicle_id.clone(), r);
        self.raw.resume(req).await
    }

    pub async fn detach(
        &mut self,
        r: pb::DetachRequest,
    ) -> Result<Response<pb::DetachResponse>, Status> {
        let req = self.authed(&r.vehicle_id.clone(), r);
        self.raw.detach(req).await
    }

    pub async fn clock(
        &mut self,
        r: pb::ClockRequest,
    ) -> Result<Response<Streaming<pb::SlotTick>>, Status> {
        self.raw.clock(r).await
    }
}
