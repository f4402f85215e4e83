//! Overload is shed, not queued (docs/OVERLOAD.md): the transport limits of both listeners,
//! against the real server on free ports.
//!
//! Connections that never finish their headers are closed within the header timeout while
//! gRPC keeps answering; event streams are capped per client address (429) and in all (503);
//! `Clock` and `ReportStream` streams past their caps are RESOURCE_EXHAUSTED; every shed is
//! counted by reason; reflection answers as `v1alpha` too. (The running-call caps and the
//! request timeouts, which need a call that stays busy, are tested on the layers themselves:
//! `src/server/shed.rs`, `src/server/http/guard.rs`.)

mod common;

use agdrp::api::pb;
use common::http::{get, request, EventStream};
use common::serve::sample;
use common::server::{tiny, within, Server};
use std::net::{IpAddr, SocketAddr};
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpSocket, TcpStream};
use tonic::transport::Channel;

async fn scrape(server: &Server) -> String {
    let r = get(server.http, "/metrics").await;
    assert_eq!(r.status, 200);
    r.body
}

/// Waits (bounded) until the scrape's `series` reads `want`.
async fn until_sample(server: &Server, series: &str, want: f64) {
    within(async {
        while sample(&scrape(server).await, series) != want {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    })
    .await
}

async fn channel(server: &Server) -> Channel {
    within(Channel::from_shared(server.url()).unwrap().connect())
        .await
        .expect("connected")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn connections_that_never_finish_their_headers_are_closed_within_the_header_timeout_while_grpc_keeps_answering(
) {
    let mut cfg = tiny();
    cfg.transport.http_header_timeout = Duration::from_secs(1);
    let server = Server::start_with(cfg).await;
    server.ready().await;
    let started = Instant::now();
    let mut slow = Vec::new();
    for _ in 0..200 {
        let mut s = within(TcpStream::connect(server.http)).await.unwrap();
        // A header that never ends: no blank line, ever.
        s.write_all(b"GET /api/v1/summary HTTP/1.1\r\nHost: x\r\nX-Slow: ")
            .await
            .unwrap();
        slow.push(s);
    }
    // While they hang, gRPC answers: health and a vehicle's next hop.
    let ch = channel(&server).await;
    let mut health = tonic_health::pb::health_client::HealthClient::new(ch.clone());
    let check = tonic_health::pb::HealthCheckRequest {
        service: "agdrp.v1.BaseStation".into(),
    };
    within(health.check(check)).await.expect("health answers");
    let mut c = server.client().await;
    within(c.attach(pb::AttachRequest {
        vehicle_id: "car-1".into(),
        origin: "r0c0".into(),
        destination: "r1c2".into(),
    }))
    .await
    .expect("attached");
    let hop = within(c.next_hop(pb::NextHopRequest {
        vehicle_id: "car-1".into(),
        at: "r0c0".into(),
    }))
    .await
    .expect("a next hop while 200 HTTP connections hang");
    assert!(!hop.into_inner().next_intersection.is_empty());
    // Every one is closed, well before twice the timeout plus scheduling slack.
    for s in &mut slow {
        let mut buf = Vec::new();
        let r = tokio::time::timeout(Duration::from_secs(5), s.read_to_end(&mut buf)).await;
        assert!(r.is_ok(), "a slow connection was still open after 5 s");
    }
    let took = started.elapsed();
    assert!(took < Duration::from_secs(5), "closed after {took:?}");
    let m = scrape(&server).await;
    assert_eq!(
        sample(&m, r#"agdrp_http_shed_total{reason="header_timeout"}"#),
        200.0
    );
    // The listener itself is fine.
    assert_eq!(get(server.http, "/api/v1/summary").await.status, 200);
    server.shutdown().await;
}

/// `GET path` over a fresh connection from `ip` (a loopback address); status and whole answer.
async fn get_from(ip: IpAddr, addr: SocketAddr, path: &str) -> (u16, String) {
    within(async {
        let sock = TcpSocket::new_v4().unwrap();
        sock.bind(SocketAddr::new(ip, 0)).unwrap();
        let mut s = sock.connect(addr).await.unwrap();
        let req = format!("GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n");
        s.write_all(req.as_bytes()).await.unwrap();
        let mut raw = vec![0u8; 4096];
        let n = s.read(&mut raw).await.unwrap();
        let head = String::from_utf8_lossy(&raw[..n]).into_owned();
        let status = head
            .split(' ')
            .nth(1)
            .and_then(|c| c.parse().ok())
            .unwrap_or_else(|| panic!("no status in {head:?}"));
        (status, head)
    })
    .await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn event_streams_past_the_per_address_cap_are_429_and_past_the_total_cap_503() {
    let mut cfg = tiny();
    cfg.transport.max_event_streams_per_ip = 2;
    cfg.transport.max_event_streams = 3;
    let server = Server::start_with(cfg).await;
    server.ready().await;
    let here: IpAddr = "127.0.0.1".parse().unwrap();
    let a = EventStream::open(server.http, "/api/v1/events").await;
    let _b = EventStream::open(server.http, "/api/v1/events").await;
    let third = request(server.http, "GET", "/api/v1/events", &[], None).await;
    let p = third.problem(429, None);
    assert!(third.header("retry-after").is_some(), "{p}");
    // Another address still gets one, up to the total.
    let (s, head) = get_from("127.0.0.2".parse().unwrap(), server.http, "/api/v1/events").await;
    assert_eq!(s, 200, "{head}");
    let (s, head) = get_from("127.0.0.3".parse().unwrap(), server.http, "/api/v1/events").await;
    assert_eq!(s, 503, "{head}");
    let m = scrape(&server).await;
    assert_eq!(
        sample(&m, r#"agdrp_http_shed_total{reason="events_per_ip"}"#),
        1.0
    );
    assert_eq!(
        sample(&m, r#"agdrp_http_shed_total{reason="events_total"}"#),
        1.0
    );
    // A closed stream gives its place back (once the server notices, at its next frame).
    drop(a);
    within(async {
        loop {
            let (s, _) = get_from(here, server.http, "/api/v1/events").await;
            if s == 200 {
                break;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    })
    .await;
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_clock_stream_past_the_cap_is_resource_exhausted_and_counted() {
    let mut cfg = tiny();
    cfg.transport.max_clock_streams = Some(2);
    let server = Server::start_with(cfg).await;
    server.ready().await;
    let mut c = server.client().await;
    let mut open = Vec::new();
    for _ in 0..2 {
        let mut s = within(c.clock(pb::ClockRequest {}))
            .await
            .expect("a clock stream under the cap")
            .into_inner();
        within(s.message()).await.unwrap().expect("a tick");
        open.push(s);
    }
    let e = within(c.clock(pb::ClockRequest {})).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::ResourceExhausted, "{e:?}");
    let m = scrape(&server).await;
    assert_eq!(
        sample(&m, r#"agdrp_grpc_shed_total{reason="clock_streams"}"#),
        1.0
    );
    assert_eq!(
        sample(
            &m,
            r#"agdrp_grpc_requests_total{code="RESOURCE_EXHAUSTED",method="Clock"}"#
        ),
        1.0
    );
    assert_eq!(
        sample(&m, r#"agdrp_grpc_streams_open{method="Clock"}"#),
        2.0
    );
    // One ends: its place is free again.
    open.pop();
    until_sample(&server, r#"agdrp_grpc_streams_open{method="Clock"}"#, 1.0).await;
    let mut s = within(c.clock(pb::ClockRequest {}))
        .await
        .expect("a place was given back")
        .into_inner();
    within(s.message()).await.unwrap().expect("a tick");
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_report_stream_past_the_cap_is_resource_exhausted_and_the_open_one_is_not_timed_out() {
    let mut cfg = tiny();
    cfg.transport.max_report_streams = Some(1);
    // Far shorter than the open stream lives: streams are not cut by the request timeout.
    cfg.transport.grpc_request_timeout = Duration::from_millis(200);
    let server = Server::start_with(cfg).await;
    server.ready().await;
    let c = server.client().await;
    let (tx, rx) = tokio::sync::mpsc::channel::<pb::ReportRequest>(1);
    let mut first = c.raw.clone();
    let open = tokio::spawn(async move {
        first
            .report_stream(tokio_stream::wrappers::ReceiverStream::new(rx))
            .await
    });
    until_sample(
        &server,
        r#"agdrp_grpc_streams_open{method="ReportStream"}"#,
        1.0,
    )
    .await;
    let mut second = c.raw.clone();
    let e = within(second.report_stream(tokio_stream::iter(Vec::<pb::ReportRequest>::new())))
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::ResourceExhausted, "{e:?}");
    tokio::time::sleep(Duration::from_millis(500)).await;
    drop(tx); // the client ends its stream: the answer comes, OK
    let r = within(open)
        .await
        .unwrap()
        .expect("the open stream ends OK");
    assert_eq!((r.get_ref().accepted, r.get_ref().refused), (0, 0));
    let m = scrape(&server).await;
    assert_eq!(
        sample(&m, r#"agdrp_grpc_shed_total{reason="report_streams"}"#),
        1.0
    );
    assert_eq!(
        sample(&m, r#"agdrp_grpc_shed_total{reason="timeout"}"#),
        0.0
    );
    server.shutdown().await;
}

#[tokio::test]
async fn reflection_answers_as_v1alpha_too_and_lists_the_services() {
    use tonic_reflection::pb::v1alpha::server_reflection_client::ServerReflectionClient;
    use tonic_reflection::pb::v1alpha::server_reflection_request::MessageRequest;
    use tonic_reflection::pb::v1alpha::server_reflection_response::MessageResponse;
    use tonic_reflection::pb::v1alpha::ServerReflectionRequest;
    let server = Server::start_with(tiny()).await;
    let mut refl = ServerReflectionClient::new(channel(&server).await);
    let ask = ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::ListServices(String::new())),
    };
    let mut answers = within(refl.server_reflection_info(tokio_stream::iter(vec![ask])))
        .await
        .expect("v1alpha reflection is served")
        .into_inner();
    let a = within(answers.message()).await.unwrap().unwrap();
    let Some(MessageResponse::ListServicesResponse(list)) = a.message_response else {
        panic!("{a:?}")
    };
    let names: Vec<_> = list.service.iter().map(|s| s.name.as_str()).collect();
    for want in [
        "agdrp.v1.BaseStation",
        "agdrp.v1.Admin",
        "grpc.health.v1.Health",
    ] {
        assert!(names.contains(&want), "{want} missing from {names:?}");
    }
    server.shutdown().await;
}

#[tokio::test]
async fn a_connection_past_the_http_connection_cap_is_closed_at_once_and_counted() {
    let mut cfg = tiny();
    cfg.transport.http_max_connections = 2;
    let server = Server::start_with(cfg).await;
    let held: Vec<TcpStream> = vec![
        within(TcpStream::connect(server.http)).await.unwrap(),
        within(TcpStream::connect(server.http)).await.unwrap(),
    ];
    // Accepted in order: once the two are counted, a third is closed without an answer.
    tokio::time::sleep(Duration::from_millis(200)).await;
    let mut third = within(TcpStream::connect(server.http)).await.unwrap();
    let _ = third
        .write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
        .await;
    let mut buf = Vec::new();
    let _ = within(third.read_to_end(&mut buf)).await;
    assert!(buf.is_empty(), "{}", String::from_utf8_lossy(&buf));
    drop(held);
    // With the two gone (their tasks end at the EOF) the listener answers again, and the
    // refusal was counted.
    within(async {
        loop {
            let mut s = TcpStream::connect(server.http).await.unwrap();
            let _ = s
                .write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
                .await;
            let mut buf = Vec::new();
            let _ = s.read_to_end(&mut buf).await;
            if buf.starts_with(b"HTTP/1.1 200") {
                break;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
    .await;
    let m = scrape(&server).await;
    assert!(sample(&m, r#"agdrp_http_shed_total{reason="connections"}"#) >= 1.0);
    server.shutdown().await;
}
