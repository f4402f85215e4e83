//! The REST tests' set-up: the real server on `tiny` (see [`super::server::tiny`]), with or
//! without an admin token, once `/readyz` answers; its JSON views; and the gRPC vehicles that
//! feed its cell.

use super::http;
use super::server::{grants, now_ms, within, Server};
use super::vehicles::Vehicles;
use agdrp::api::pb;
use agdrp::api::pb::report_request::Position;
use agdrp::server::ServerConfig;
use serde_json::Value;

/// The admin token of the servers that have one.
pub const TOKEN: &str = "s3cret-admin-token-for-the-rest-tests";

/// `tiny` (see [`super::server::tiny`]) with `token` as its admin token.
pub fn config(token: Option<&str>) -> ServerConfig {
    let mut cfg = super::server::tiny();
    cfg.admin_token = token.map(Into::into);
    cfg
}

/// A server on [`config`]`(token)`, once `/readyz` answers 200.
pub async fn start(token: Option<&str>) -> Server {
    let s = Server::start_with(config(token)).await;
    s.ready().await;
    s
}

impl Server {
    /// `GET path`'s JSON body; it must answer 200 with `application/json`.
    pub async fn json(&self, path: &str) -> Value {
        let r = http::get(self.http, path).await;
        assert_eq!(r.status, 200, "GET {path}: {}", r.body);
        assert_eq!(r.header("content-type"), Some("application/json"), "{path}");
        serde_json::from_str(&r.body).unwrap()
    }
}

/// Attaches `id` at `from` bound for `to`; it must succeed.
pub async fn attach(c: &mut Vehicles, id: &str, from: &str, to: &str) {
    within(c.attach(pb::AttachRequest {
        vehicle_id: id.into(),
        origin: from.into(),
        destination: to.into(),
    }))
    .await
    .unwrap();
}

/// Reports `id` at `p` with sequence number `seq` on its next grant; it must be accepted.
pub async fn report_on_next_grant(c: &mut Vehicles, id: &str, seq: u64, p: Position) {
    let mut s = grants(c, id).await;
    let g = within(s.message()).await.unwrap().expect("a grant");
    within(c.report(pb::ReportRequest {
        vehicle_id: id.into(),
        position: Some(p),
        speed_mps: 10.0,
        vehicle_time_ms: now_ms(),
        slot: g.slot,
        rb: g.rb,
        session_token: String::new(),
        seq,
    }))
    .await
    .unwrap();
}

/// `offset_m` metres along `link`.
pub fn on_link(link: &str, offset_m: f64) -> Position {
    Position::OnLink(pb::OnLink {
        link_id: link.into(),
        offset_m,
    })
}

/// At the intersection `name`.
pub fn at(name: &str) -> Position {
    Position::AtIntersection(pb::AtIntersection { name: name.into() })
}
