//! Learned policies in the real server: the shipped policy answers next hops, the admin API
//! swaps policies under load without dropping a request, refuses callers without the token,
//! refuses a bad policy file without changing anything, and a policy that misses its latency
//! budget is answered by the fallback router and counted.

mod common;

use agdrp::api::pb;
use agdrp::api::pb::admin_client::AdminClient;
use agdrp::policy::decode::RouteDecoding;
use agdrp::server::ServerConfig;
use common::server::{within, Server};
use common::vehicles::Vehicles;
use std::path::PathBuf;
use std::time::Duration;
use tonic::transport::Channel;
use tonic::{Code, Request};

const TOKEN: &str = "test-admin-token-for-the-policy-server";

fn shipped() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(agdrp::cli::serve::SHIPPED_POLICY)
}

/// `tiny` 10× fast with the shipped policy, its directory as the policy directory and an
/// admin token, edited by `edit`.
async fn start(edit: impl FnOnce(&mut ServerConfig)) -> Server {
    let mut cfg = common::server::tiny();
    cfg.policy = Some(shipped());
    cfg.policy_dir = shipped().parent().map(PathBuf::from);
    cfg.admin_token = Some(TOKEN.into());
    edit(&mut cfg);
    Server::start_with(cfg).await
}

impl Server {
    async fn admin(&self) -> AdminClient<Channel> {
        within(AdminClient::connect(self.url())).await.unwrap()
    }
}

fn authed<T>(msg: T, token: &str) -> Request<T> {
    let mut r = Request::new(msg);
    r.metadata_mut()
        .insert("authorization", format!("Bearer {token}").parse().unwrap());
    r
}

async fn attach(c: &mut Vehicles, id: &str) {
    within(c.attach(pb::AttachRequest {
        vehicle_id: id.into(),
        origin: "r0c0".into(),
        destination: "r1c2".into(),
    }))
    .await
    .unwrap();
}

async fn hop(c: &mut Vehicles, id: &str) -> Result<pb::NextHopResponse, tonic::Status> {
    within(c.next_hop(pb::NextHopRequest {
        vehicle_id: id.into(),
        at: "r0c0".into(),
    }))
    .await
    .map(|r| r.into_inner())
}

async fn set_policy(
    a: &mut AdminClient<Channel>,
    spec: &str,
) -> Result<pb::PolicyInfo, tonic::Status> {
    within(a.set_policy(authed(
        pb::SetPolicyRequest {
            policy: spec.into(),
        },
        TOKEN,
    )))
    .await
    .map(|r| r.into_inner())
}

/// Asks next hops for `id` from `r0c0` on, following each answer, until it arrives; panics
/// after `max_hops`. Returns where it arrived, the hop count and who answered each hop.
async fn drive_home(c: &mut Vehicles, id: &str, max_hops: usize) -> (String, usize, Vec<String>) {
    let mut at = "r0c0".to_string();
    let mut answered = Vec::new();
    loop {
        let h = within(c.next_hop(pb::NextHopRequest {
            vehicle_id: id.into(),
            at: at.clone(),
        }))
        .await
        .unwrap()
        .into_inner();
        if h.arrived {
            return (at, answered.len(), answered);
        }
        answered.push(h.policy);
        at = h.next_intersection;
        assert!(
            answered.len() <= max_hops,
            "still not home after {max_hops} hops, at {at}"
        );
    }
}

#[tokio::test]
async fn the_shipped_policy_answers_next_hops_with_an_adjacent_intersection() {
    let server = start(|_| {}).await;
    let mut c = server.client().await;
    attach(&mut c, "car-1").await;
    let h = hop(&mut c, "car-1").await.unwrap();
    assert_eq!(h.policy, "sac-agdrp-per-vehicle");
    assert!(
        ["r0c1", "r1c0"].contains(&h.next_intersection.as_str()),
        "{h:?}"
    );
    let info = server.cell.policy_info();
    assert_eq!(
        (info.kind, info.fallback.as_str()),
        ("learned", "aoi-aware")
    );
    assert_eq!(info.file_sha256.as_deref().map(str::len), Some(64));
    assert_eq!(info.route_decoding, Some(RouteDecoding::Residual));
    server.shutdown().await;
}

/// The shipped policy uses the residual next-hop decoding, which the server decodes itself:
/// following its answers hop by hop takes a vehicle to its destination on a shortest route
/// (r0c0 → r1c2 on `tiny` is three blocks).
#[tokio::test]
async fn following_the_shipped_policys_next_hops_brings_a_vehicle_home() {
    let server = start(|_| {}).await;
    let mut c = server.client().await;
    attach(&mut c, "car-2").await;
    let (at, hops, answered) = drive_home(&mut c, "car-2", 6).await;
    assert!(
        answered.iter().all(|p| p == "sac-agdrp-per-vehicle"),
        "{answered:?}"
    );
    assert_eq!((at.as_str(), hops), ("r1c2", 3));
    server.shutdown().await;
}

#[tokio::test]
async fn admin_calls_need_the_configured_bearer_token() {
    let server = start(|_| {}).await;
    let mut a = server.admin().await;
    let s = within(a.get_policy(pb::GetPolicyRequest {}))
        .await
        .unwrap_err();
    assert_eq!(s.code(), Code::Unauthenticated, "{s:?}");
    let s = within(a.get_policy(authed(pb::GetPolicyRequest {}, "wrong-token")))
        .await
        .unwrap_err();
    assert_eq!(s.code(), Code::Unauthenticated, "{s:?}");
    let p = within(a.get_policy(authed(pb::GetPolicyRequest {}, TOKEN)))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(p.kind, "learned");
    assert_eq!(
        p.route_decoding, "residual",
        "the shipped policy's decoding is shown"
    );
    server.shutdown().await;

    let server = start(|cfg| cfg.admin_token = None).await;
    let mut a = server.admin().await;
    let s = within(a.set_policy(authed(
        pb::SetPolicyRequest {
            policy: "travel-time".into(),
        },
        TOKEN,
    )))
    .await
    .unwrap_err();
    assert_eq!(s.code(), Code::PermissionDenied, "{s:?}");
    assert!(s.message().contains("AGDRP_ADMIN_TOKEN"), "{s:?}");
    assert_eq!(server.cell.policy_info().kind, "learned", "nothing changed");
    server.shutdown().await;
}

#[tokio::test]
async fn a_policy_that_cannot_be_loaded_is_refused_and_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("broken.safetensors");
    std::fs::write(&bad, b"not a policy").unwrap();
    let missing = dir.path().join("no-such-policy.safetensors");
    let server = start(|cfg| cfg.policy_dir = Some(dir.path().into())).await;
    let mut a = server.admin().await;
    for spec in [
        bad.to_str().unwrap(),
        missing.to_str().unwrap(),
        "/no/such/policy.safetensors",
        "oracle",
        "  ",
    ] {
        let s = set_policy(&mut a, spec).await.unwrap_err();
        assert_eq!(s.code(), Code::InvalidArgument, "{spec}: {s:?}");
    }
    let info = server.cell.policy_info();
    assert_eq!(info.name, "sac-agdrp-per-vehicle");
    server.shutdown().await;
}

#[tokio::test]
async fn a_policy_swap_under_load_drops_no_request() {
    let server = start(|_| {}).await;
    let mut load = Vec::new();
    for w in 0..4 {
        let mut c = server.client().await;
        load.push(tokio::spawn(async move {
            let id = format!("car-{w}");
            attach(&mut c, &id).await;
            let mut seen = std::collections::BTreeMap::<String, u32>::new();
            for _ in 0..150 {
                let h = hop(&mut c, &id)
                    .await
                    .expect("no request fails during a swap");
                *seen.entry(h.policy).or_default() += 1;
            }
            seen
        }));
    }
    let mut a = server.admin().await;
    let file = shipped();
    for i in 0..6 {
        let spec = if i % 2 == 0 {
            "travel-time"
        } else {
            file.to_str().unwrap()
        };
        let info = set_policy(&mut a, spec).await.unwrap();
        assert_eq!(info.kind, if i % 2 == 0 { "analytic" } else { "learned" });
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let mut total = std::collections::BTreeMap::<String, u32>::new();
    for t in load {
        for (k, v) in within(t).await.unwrap() {
            *total.entry(k).or_default() += v;
        }
    }
    assert_eq!(total.values().sum::<u32>(), 600, "{total:?}");
    assert!(total.contains_key("sac-agdrp-per-vehicle"), "{total:?}");
    server.shutdown().await;
}

#[tokio::test]
async fn a_policy_over_its_latency_budget_falls_back_to_the_router_and_is_counted() {
    let server = start(|cfg| {
        // The policy thread waits 300 ms to batch; a 5 ms budget always runs out first.
        cfg.worker.batch_window = Duration::from_millis(300);
        cfg.worker.budget = Duration::from_millis(5);
        cfg.router = "travel-time".into();
    })
    .await;
    let mut c = server.client().await;
    attach(&mut c, "car-1").await;
    let mut fell_back = 0;
    for _ in 0..5 {
        let h = hop(&mut c, "car-1").await.unwrap();
        assert_eq!(h.policy, "travel-time", "the fallback answered");
        fell_back += 1;
    }
    let scrape = server.cell.render_metrics();
    let line = scrape
        .lines()
        .find(|l| l.starts_with(r#"agdrp_policy_fallbacks_total{reason="timeout"}"#))
        .unwrap();
    let n: f64 = line.rsplit_once(' ').unwrap().1.parse().unwrap();
    assert_eq!(n, fell_back as f64, "{line}");
    server.shutdown().await;
}

/// Trains a one-episode per-vehicle DDPG policy on `tiny` with `route` as its next-hop
/// decoding, through the real binary, into `dir`.
fn train_tiny_policy(dir: &std::path::Path, route: &str) -> PathBuf {
    train_tiny_policy_with(dir, route, &[])
}

/// [`train_tiny_policy`] with more `agdrp train` arguments.
fn train_tiny_policy_with(dir: &std::path::Path, route: &str, extra: &[&str]) -> PathBuf {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_agdrp"))
        .args([
            "train",
            "--algo",
            "ddpg",
            "--encoding",
            "per-vehicle",
            "--scenario",
            "tiny",
            "--episodes",
            "1",
            "--steps-per-episode",
            "100",
            "--quiet",
            "--device",
            "cpu",
            "--set",
            "ddpg_actor_hidden=[16]",
            "--set",
            "ddpg_critic_hidden=[16]",
            "--set",
            "warmup_steps=20",
            "--route-decoding",
            route,
            "--out",
        ])
        .arg(dir)
        .args(extra)
        .output()
        .expect("run agdrp train");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    dir.join("policy.safetensors")
}

/// A policy whose residual base is `aoi-aware` is swapped in over the shipped (T̂-based) one:
/// the server shows its decoding with its λ and its hops bring a vehicle home; swapping back
/// works too (the server's per-slot route costs follow the policy's decoding).
/// A policy trained with `--route-guard downhill` is shown with its guard (`GetPolicy`) and
/// its hops bring a vehicle home; the shipped policy shows `none`.
#[tokio::test]
async fn a_guarded_policy_is_swapped_in_shown_with_its_guard_and_routes_home() {
    let tmp = tempfile::tempdir().unwrap();
    let file = train_tiny_policy_with(
        &tmp.path().join("guard"),
        "residual",
        &["--route-guard", "downhill"],
    );
    let server = start(|cfg| cfg.policy_dir = Some(tmp.path().into())).await;
    assert_eq!(
        server.cell.policy_info().route_guard,
        Some(agdrp::policy::decode::RouteGuard::None)
    );
    let mut a = server.admin().await;
    let info = set_policy(&mut a, file.to_str().unwrap()).await.unwrap();
    assert_eq!(
        (info.route_decoding.as_str(), info.route_guard.as_str()),
        ("residual", "downhill")
    );
    // On CPU the actor runs in plain Rust (AVX2 where the CPU has it).
    assert!(info.backend.starts_with("native"), "{}", info.backend);
    let mut c = server.client().await;
    attach(&mut c, "car-11").await;
    let (at, _, answered) = drive_home(&mut c, "car-11", 30).await;
    assert_eq!(at, "r1c2");
    assert!(answered.iter().all(|p| *p == info.name), "{answered:?}");
    server.shutdown().await;
}

/// `serve --route-guard downhill` puts the guard on the shipped (unguarded residual) policy:
/// shown, and its hops bring a vehicle home; a swap to a policy it cannot apply to (an
/// `argmax` decoding) is refused naming the flag and changes nothing; without a learned policy
/// the flag is refused at start.
#[tokio::test]
async fn the_servers_route_guard_overrides_the_files_and_is_refused_where_it_means_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let argmax = train_tiny_policy(&tmp.path().join("argmax"), "argmax");
    let server = start(|cfg| {
        cfg.route_guard = Some(agdrp::policy::decode::RouteGuard::Downhill);
        cfg.policy_dir = Some(tmp.path().into());
    })
    .await;
    let info = server.cell.policy_info();
    assert_eq!(info.name, "sac-agdrp-per-vehicle");
    assert_eq!(
        info.route_guard,
        Some(agdrp::policy::decode::RouteGuard::Downhill)
    );
    let mut c = server.client().await;
    attach(&mut c, "car-12").await;
    let (at, _, _) = drive_home(&mut c, "car-12", 30).await;
    assert_eq!(at, "r1c2");
    let mut a = server.admin().await;
    let s = set_policy(&mut a, argmax.to_str().unwrap())
        .await
        .unwrap_err();
    assert_eq!(s.code(), Code::InvalidArgument, "{s:?}");
    assert!(s.message().contains("--route-guard downhill"), "{s:?}");
    assert_eq!(server.cell.policy_info().name, "sac-agdrp-per-vehicle");
    server.shutdown().await;

    let out = std::process::Command::new(env!("CARGO_BIN_EXE_agdrp"))
        .args(["serve", "--scenario", "tiny", "--policy", "aoi-aware"])
        .args(["--route-guard", "downhill", "--grpc", "127.0.0.1:0"])
        .args(["--http", "127.0.0.1:0"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(
            "--route-guard downhill: the server routes with the analytic router aoi-aware"
        ),
        "{err}"
    );
}

#[tokio::test]
async fn a_residual_aoi_aware_policy_is_swapped_in_shown_with_its_penalty_and_routes_home() {
    let tmp = tempfile::tempdir().unwrap();
    let file = train_tiny_policy(&tmp.path().join("aoi"), "residual-aoi-aware:8");
    // Swapped back to at the end: it must be in the policy directory too.
    let home = tmp.path().join("shipped.safetensors");
    std::fs::copy(shipped(), &home).unwrap();
    let server = start(|cfg| cfg.policy_dir = Some(tmp.path().into())).await;
    let mut a = server.admin().await;
    let info = set_policy(&mut a, file.to_str().unwrap()).await.unwrap();
    assert_eq!(
        (info.kind.as_str(), info.route_decoding.as_str()),
        ("learned", "residual-aoi-aware:8")
    );
    let mut c = server.client().await;
    attach(&mut c, "car-9").await;
    let (at, _, answered) = drive_home(&mut c, "car-9", 30).await;
    assert_eq!(at, "r1c2");
    assert!(
        answered.iter().all(|p| *p == info.name),
        "the learned policy answered every hop: {answered:?}"
    );
    let back = set_policy(&mut a, home.to_str().unwrap()).await.unwrap();
    assert_eq!(back.route_decoding, "residual");
    attach(&mut c, "car-10").await;
    let h = hop(&mut c, "car-10").await.unwrap();
    assert_eq!(h.policy, "sac-agdrp-per-vehicle");
    assert!(
        ["r0c1", "r1c0"].contains(&h.next_intersection.as_str()),
        "{h:?}"
    );
    server.shutdown().await;
}
