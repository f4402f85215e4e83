//! Abuse of the admin API, against the real binary (`agdrp serve` on 127.0.0.1:0, its stderr
//! captured): a brute force of wrong tokens is throttled on gRPC and REST alike
//! (RESOURCE_EXHAUSTED / 429 + `Retry-After`), every refusal is counted in /metrics and logged
//! with the peer's address and never a token; a short token is refused at start-up; a policy
//! swap reads only regular files under the policy directory within the size cap, and every
//! refused swap changes nothing.

mod common;

use agdrp::api::pb;
use agdrp::api::pb::admin_client::AdminClient;
use common::http::{get, request};
use common::serve::{sample, spawn, Serve, LIMIT};
use common::server::within;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};
use tonic::transport::Channel;
use tonic::{Code, Request};

const TOKEN: &str = "4f1c0e9a7b2d48e6a3c5f7091b2d3e4f5a6b7c8d9e0f1a2b3c4d5e6f7a8b9c0d";
fn authed<T>(msg: T, token: &str) -> Request<T> {
    let mut r = Request::new(msg);
    r.metadata_mut()
        .insert("authorization", format!("Bearer {token}").parse().unwrap());
    r
}

async fn set_policy(
    a: &mut AdminClient<Channel>,
    spec: &str,
) -> Result<pb::PolicyInfo, tonic::Status> {
    let msg = pb::SetPolicyRequest {
        policy: spec.into(),
    };
    within(a.set_policy(authed(msg, TOKEN)))
        .await
        .map(|r| r.into_inner())
}

fn failures(scrape: &str, api: &str, reason: &str) -> f64 {
    sample(
        scrape,
        &format!(r#"agdrp_admin_auth_failures_total{{api="{api}",reason="{reason}"}}"#),
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_brute_force_is_throttled_counted_and_logged_without_any_token() {
    let server = Serve::start(Some(TOKEN), &["--policy", "aoi-aware"]);
    let json = ("Content-Type", "application/json");
    let body = Some(r#"{"policy": "travel-time"}"#);
    let r = request(server.http, "PUT", "/api/v1/policy", &[json], body).await;
    r.problem(401, Some("Authorization"));
    let mut a = server.admin().await;
    let guesses: Vec<String> = (0..4)
        .map(|i| format!("guess-{i}-{}", "z".repeat(40)))
        .collect();
    for g in &guesses {
        let s = within(a.get_policy(authed(pb::GetPolicyRequest {}, g)))
            .await
            .unwrap_err();
        assert_eq!(s.code(), Code::Unauthenticated, "{s:?}");
    }
    // Five failures from 127.0.0.1: now even the right token is refused, on both APIs.
    let s = within(a.get_policy(authed(pb::GetPolicyRequest {}, TOKEN)))
        .await
        .unwrap_err();
    assert_eq!(s.code(), Code::ResourceExhausted, "{s:?}");
    let retry: u64 = s
        .metadata()
        .get("retry-after")
        .unwrap()
        .to_str()
        .unwrap()
        .parse()
        .unwrap();
    assert!((1..=300).contains(&retry), "{retry}");
    let auth = format!("Bearer {TOKEN}");
    let ok = ("Authorization", auth.as_str());
    let r = request(server.http, "PUT", "/api/v1/policy", &[json, ok], body).await;
    let p = r.problem(429, None);
    assert_eq!(p["type"], "urn:agdrp:problem:too-many-requests");
    assert!(r.header("retry-after").unwrap().parse::<u64>().unwrap() >= 1);
    assert_eq!(
        get(server.http, "/api/v1/policy").await.json()["name"],
        "aoi-aware"
    );

    let scrape = get(server.http, "/metrics").await.body;
    assert_eq!(failures(&scrape, "rest", "missing"), 1.0);
    assert_eq!(failures(&scrape, "grpc", "wrong"), 4.0);
    assert_eq!(failures(&scrape, "grpc", "throttled"), 1.0);
    assert_eq!(failures(&scrape, "rest", "throttled"), 1.0);
    assert_eq!(failures(&scrape, "grpc", "disabled"), 0.0);

    // Once the period is over the right token works again, and resets the count.
    tokio::time::sleep(Duration::from_secs(retry) + Duration::from_millis(100)).await;
    let p = within(a.get_policy(authed(pb::GetPolicyRequest {}, TOKEN)))
        .await
        .unwrap();
    assert_eq!(p.into_inner().name, "aoi-aware");
    drop(a);

    let log = server.stop();
    let refused: Vec<&String> = log
        .iter()
        .filter(|l| l.contains("admin call refused"))
        .collect();
    assert_eq!(refused.len(), 7, "{refused:#?}");
    for l in &refused {
        assert!(l.contains("peer=127.0.0.1:"), "no peer address: {l}");
    }
    assert!(refused
        .iter()
        .any(|l| l.contains("throttled") && l.contains("rest")));
    for secret in guesses.iter().map(String::as_str).chain([TOKEN]) {
        assert!(
            log.iter().all(|l| !l.contains(secret)),
            "a token is in the log: {log:#?}"
        );
    }
}

#[test]
fn an_admin_token_shorter_than_32_bytes_is_refused_at_start_up() {
    let short = "only-31-bytes-long-admin-token!";
    assert_eq!(short.len(), 31);
    let (mut child, _rx, log) = spawn(Some(short), &["--policy", "aoi-aware"]);
    let deadline = Instant::now() + LIMIT;
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(Instant::now() < deadline, "serve did not refuse to start");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(!status.success());
    std::thread::sleep(Duration::from_millis(100));
    let log = log.lock().unwrap().join("\n");
    assert!(
        log.contains("AGDRP_ADMIN_TOKEN is 31 bytes; it must be at least 32"),
        "{log}"
    );
    assert!(!log.contains(short), "{log}");
}

/// A policy directory holding a copy of the shipped policy (`ok.safetensors`), one over the
/// size cap (`big.safetensors`), a FIFO, a symlink out of it and a subdirectory; beside it a
/// valid policy (`outside.safetensors`). Returns (the temp dir, the policy dir, the cap).
fn policy_tree() -> (tempfile::TempDir, PathBuf, u64) {
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join(agdrp::cli::serve::SHIPPED_POLICY);
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("policies");
    std::fs::create_dir_all(dir.join("sub")).unwrap();
    std::fs::copy(&shipped, dir.join("ok.safetensors")).unwrap();
    std::fs::copy(&shipped, tmp.path().join("outside.safetensors")).unwrap();
    let size = std::fs::metadata(&shipped).unwrap().len();
    let mut big = std::fs::read(&shipped).unwrap();
    big.extend(std::iter::repeat_n(0u8, 4096));
    std::fs::write(dir.join("big.safetensors"), big).unwrap();
    let made = Command::new("mkfifo")
        .arg(dir.join("fifo.safetensors"))
        .status()
        .unwrap();
    assert!(made.success());
    std::os::unix::fs::symlink(
        tmp.path().join("outside.safetensors"),
        dir.join("link.safetensors"),
    )
    .unwrap();
    (tmp, dir, size + 1024)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_policy_swap_reads_only_regular_files_under_the_policy_dir_within_the_cap() {
    let (tmp, dir, cap) = policy_tree();
    let cap_s = cap.to_string();
    let dir_s = dir.to_str().unwrap();
    let server = Serve::start(
        Some(TOKEN),
        &[
            "--policy",
            "aoi-aware",
            "--policy-dir",
            dir_s,
            "--policy-max-bytes",
            &cap_s,
        ],
    );
    let before = get(server.http, "/api/v1/policy").await.json();
    let mut a = server.admin().await;
    let p = |s: &str| dir.join(s).to_str().unwrap().to_owned();
    let outside = tmp
        .path()
        .join("outside.safetensors")
        .to_str()
        .unwrap()
        .to_owned();
    let refused = [
        ("/dev/zero".to_owned(), "outside the policy directory"),
        (p("fifo.safetensors"), "not a regular file (it is a FIFO)"),
        (p("sub"), "not a regular file (it is a directory)"),
        (outside.clone(), "outside the policy directory"),
        (p("../outside.safetensors"), "outside the policy directory"),
        (
            p("sub/../../outside.safetensors"),
            "outside the policy directory",
        ),
        (p("link.safetensors"), "outside the policy directory"),
        (p("big.safetensors"), "over the limit"),
        (p("none.safetensors"), "No such file"),
    ];
    for (spec, why) in &refused {
        let s = set_policy(&mut a, spec).await.unwrap_err();
        assert_eq!(s.code(), Code::InvalidArgument, "{spec}: {s:?}");
        assert!(s.message().contains(why), "{spec}: {}", s.message());
    }
    let json = ("Content-Type", "application/json");
    let auth = format!("Bearer {TOKEN}");
    for spec in [
        "/dev/zero",
        &p("fifo.safetensors"),
        &outside,
        &p("big.safetensors"),
    ] {
        let body = serde_json::json!({ "policy": spec }).to_string();
        let ok = ("Authorization", auth.as_str());
        let r = request(
            server.http,
            "PUT",
            "/api/v1/policy",
            &[json, ok],
            Some(&body),
        )
        .await;
        r.problem(400, Some("policy"));
    }
    assert_eq!(
        get(server.http, "/api/v1/policy").await.json(),
        before,
        "nothing changed"
    );
    // The directory works: a policy in it is swapped in.
    let info = set_policy(&mut a, &p("ok.safetensors")).await.unwrap();
    assert_eq!(info.kind, "learned");
    drop(a);
    let log = server.stop();
    assert!(log.iter().all(|l| !l.contains(TOKEN)));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn without_a_policy_dir_file_swaps_are_refused_and_routers_still_swap() {
    let (_tmp, dir, _) = policy_tree();
    let server = Serve::start(Some(TOKEN), &["--policy", "aoi-aware"]);
    let mut a = server.admin().await;
    let s = set_policy(&mut a, dir.join("ok.safetensors").to_str().unwrap())
        .await
        .unwrap_err();
    assert_eq!(s.code(), Code::InvalidArgument, "{s:?}");
    assert!(
        s.message().contains("no policy directory"),
        "{}",
        s.message()
    );
    assert_eq!(
        set_policy(&mut a, "travel-time").await.unwrap().name,
        "travel-time"
    );
    drop(a);
    server.stop();
}
