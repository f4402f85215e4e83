//! TLS and mutual TLS on the gRPC port, against the real binary with certificates the test
//! makes (rcgen): with `--tls-cert/--tls-key` a client that trusts the CA attaches and a
//! plaintext one cannot; with `--tls-client-ca` a vehicle's certificate lets it attach as the
//! ids its SANs name and no other, a client without a certificate is turned away, and the load
//! generator drives a fleet through a certificate that names the fleet.

mod common;

use agdrp::api::pb;
use agdrp::api::pb::base_station_client::BaseStationClient;
use common::pki::{Pair, Pki};
use common::serve::Serve;
use common::server::within;
use common::vehicles::Vehicles;
use std::time::Duration;
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Identity};
use tonic::Code;

fn attach_req(id: &str) -> pb::AttachRequest {
    pb::AttachRequest {
        vehicle_id: id.into(),
        origin: "r0c0".into(),
        destination: "r1c2".into(),
    }
}

fn path(p: &std::path::Path) -> &str {
    p.to_str().expect("a UTF-8 path")
}

/// A client of `server` over TLS, trusting `pki`'s CA, presenting `identity` if any.
async fn tls_client(
    server: &Serve,
    pki: &Pki,
    identity: Option<&Pair>,
) -> Result<Vehicles, tonic::transport::Error> {
    let ca = std::fs::read(pki.ca()).expect("ca.pem");
    let mut tls = ClientTlsConfig::new()
        .ca_certificate(Certificate::from_pem(ca))
        .domain_name("localhost");
    if let Some(id) = identity {
        let cert = std::fs::read(&id.cert).expect("cert");
        let key = std::fs::read(&id.key).expect("key");
        tls = tls.identity(Identity::from_pem(cert, key));
    }
    let ch = Channel::from_shared(format!("https://{}", server.grpc))
        .expect("a URL")
        .tls_config(tls)?
        .connect_timeout(Duration::from_secs(10))
        .connect()
        .await?;
    Ok(Vehicles::new(BaseStationClient::new(ch)))
}

/// Whether a client on `c` is kept from attaching: the connection fails, or (TLS 1.3, where
/// the server checks the client's certificate after the client thinks the handshake is done)
/// the first call does — with whichever code the transport's failure maps to.
async fn refused_at_handshake(c: Result<Vehicles, tonic::transport::Error>) -> bool {
    match c {
        Err(_) => true,
        Ok(mut c) => within(c.attach(attach_req("x"))).await.is_err(),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn over_tls_a_client_that_trusts_the_ca_attaches_and_plaintext_is_turned_away() {
    let pki = Pki::new();
    let s = pki.server();
    let server = Serve::start(
        None,
        &["--tls-cert", path(&s.cert), "--tls-key", path(&s.key)],
    );
    let mut c = tls_client(&server, &pki, None).await.expect("TLS connects");
    within(c.attach(attach_req("car-1")))
        .await
        .expect("attached over TLS");
    let hop = pb::NextHopRequest {
        vehicle_id: "car-1".into(),
        at: "r0c0".into(),
    };
    within(c.next_hop(hop))
        .await
        .expect("its next hop, with its token");
    let plain = BaseStationClient::connect(format!("http://{}", server.grpc)).await;
    let plain_refused = match plain {
        Err(_) => true,
        Ok(mut p) => within(p.attach(attach_req("car-2"))).await.is_err(),
    };
    assert!(plain_refused, "a plaintext client must not get through");
    server.stop();
}

/// A new PKI and a server asking every client for a certificate it signed.
fn mutual_tls_server() -> (Pki, Serve) {
    let pki = Pki::new();
    let s = pki.server();
    let server = Serve::start(
        None,
        &[
            "--tls-cert",
            path(&s.cert),
            "--tls-key",
            path(&s.key),
            "--tls-client-ca",
            path(&pki.ca()),
            "--grant-grace-slots",
            "50",
        ],
    );
    (pki, server)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn under_mutual_tls_a_certificate_speaks_only_for_the_vehicles_it_names() {
    let (pki, server) = mutual_tls_server();
    let car1 = pki.client("car-1", &["car-1"]);
    let mut c = tls_client(&server, &pki, Some(&car1))
        .await
        .expect("mTLS connects");
    within(c.attach(attach_req("car-1")))
        .await
        .expect("car-1 attaches as itself");
    let hop = pb::NextHopRequest {
        vehicle_id: "car-1".into(),
        at: "r0c0".into(),
    };
    within(c.next_hop(hop)).await.expect("car-1's next hop");
    let s2 = within(c.attach(attach_req("car-2"))).await.unwrap_err();
    assert_eq!(s2.code(), Code::PermissionDenied, "{}", s2.message());
    assert!(s2.message().contains("certificate"), "{}", s2.message());
    // car-2's own certificate cannot use car-1's session either, even with its token.
    let car2 = pki.client("car-2", &["car-2"]);
    let mut other = tls_client(&server, &pki, Some(&car2)).await.expect("mTLS");
    other.set_token("car-1", &c.token("car-1"));
    let det = within(other.detach(pb::DetachRequest {
        vehicle_id: "car-1".into(),
    }))
    .await
    .unwrap_err();
    assert_eq!(det.code(), Code::PermissionDenied);
    assert!(
        refused_at_handshake(tls_client(&server, &pki, None).await).await,
        "a client without a certificate is turned away"
    );
    server.stop();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_load_generator_drives_a_fleet_over_mutual_tls() {
    let (pki, server) = mutual_tls_server();
    let names: Vec<String> = (0..6).map(|i| format!("fleet-{i}")).collect();
    let refs: Vec<&str> = names.iter().map(String::as_str).collect();
    let fleet = pki.client("fleet", &refs);
    let mut lg = agdrp::loadgen::LoadgenConfig::new(
        format!("https://{}", server.grpc),
        agdrp::cli::load_scenario("tiny").unwrap(),
    );
    lg.id_prefix = "fleet".into();
    lg.duration = Some(Duration::from_secs(60));
    lg.tls = Some(agdrp::loadgen::ClientTls {
        ca: pki.ca(),
        identity: Some((fleet.cert.clone(), fleet.key.clone())),
        domain: Some("localhost".into()),
    });
    let r = agdrp::loadgen::run(lg)
        .await
        .expect("the fleet runs over mTLS");
    assert_eq!(r.arrived, 6, "{r:?}");
    assert_eq!(r.server_arrived, 6);
    assert_eq!(r.errors, 0, "{:?}", r.errors_by_status);
    server.stop();
}
