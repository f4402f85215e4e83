//! What the standalone modes ([`super::probe`], [`super::rate`], [`super::churn`]) share: a
//! connection, a vehicle's credential, attaching with backoff. (The fleet driver has its own
//! copies; these are kept apart so that the modes need no change to it.)

use super::{ClientTls, LoadgenError};
use crate::api::pb;
use crate::api::pb::base_station_client::BaseStationClient;
use std::time::{Duration, Instant};
use tonic::transport::Channel;
use tonic::{Code, Status};

pub(crate) type Client = BaseStationClient<Channel>;
/// A vehicle's `authorization` metadata value (`Bearer <session token>`).
pub(crate) type Bearer = tonic::metadata::MetadataValue<tonic::metadata::Ascii>;

/// `msg` as a request carrying the vehicle's session token.
pub(crate) fn authed<T>(msg: T, bearer: &Bearer) -> tonic::Request<T> {
    let mut req = tonic::Request::new(msg);
    req.metadata_mut()
        .insert(crate::server::identity::AUTHORIZATION, bearer.clone());
    req
}

/// The `authorization` value of a session token.
pub(crate) fn bearer(token: &str) -> Result<Bearer, LoadgenError> {
    format!("Bearer {token}")
        .parse::<Bearer>()
        .map_err(|_| LoadgenError::Config("the server's session token is not ASCII".into()))
}

/// `conns` HTTP/2 connections of their own to `target`.
pub(crate) async fn connect(
    target: &str,
    tls: Option<&ClientTls>,
    conns: usize,
) -> Result<Vec<Client>, LoadgenError> {
    let err = |reason: String| LoadgenError::Connect {
        target: target.to_owned(),
        reason,
    };
    let mut endpoint = Channel::from_shared(target.to_owned()).map_err(|e| err(e.to_string()))?;
    if let Some(tls) = tls {
        endpoint = endpoint
            .tls_config(tls.client_config()?)
            .map_err(|e| err(format!("TLS: {e}")))?;
    }
    let mut clients = Vec::with_capacity(conns);
    for _ in 0..conns.max(1) {
        let ch = endpoint
            .clone()
            .tcp_nodelay(true)
            .connect()
            .await
            .map_err(|e| err(format!("{e} ({:?})", std::error::Error::source(&e))))?;
        clients.push(BaseStationClient::new(ch));
    }
    Ok(clients)
}

/// Attaches, retrying RESOURCE_EXHAUSTED (the per-address attach rate, a connection's running
/// calls) and UNAVAILABLE (the server's running calls: docs/OVERLOAD.md) after a growing pause
/// for up to 60 s; any other answer is final.
pub(crate) async fn attach_with_backoff(
    c: &mut Client,
    req: pb::AttachRequest,
) -> Result<pb::AttachResponse, Status> {
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut pause = Duration::from_millis(100);
    loop {
        match c.attach(req.clone()).await {
            Err(s)
                if matches!(s.code(), Code::ResourceExhausted | Code::Unavailable)
                    && Instant::now() + pause < deadline =>
            {
                tokio::time::sleep(pause).await;
                pause = (pause * 2).min(Duration::from_secs(2));
            }
            r => return r.map(|r| r.into_inner()),
        }
    }
}

/// The names of a scenario's intersections, by index.
pub(crate) fn intersection_names(sc: &crate::sim::Scenario) -> Result<Vec<String>, LoadgenError> {
    let net = sc
        .build_network()
        .map_err(|e| LoadgenError::Config(e.to_string()))?;
    Ok((0..net.num_intersections())
        .map(|i| {
            net.intersection(crate::model::IntersectionId::from_index(i))
                .name
                .clone()
        })
        .collect())
}

/// Milliseconds of a duration, for the reports.
pub(crate) fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}
