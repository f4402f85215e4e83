//! The REST API's contract: every route the OpenAPI document lists is served and only those,
//! unknown routes and methods are RFC 9457 problems, and a policy swap (`PUT /api/v1/policy`)
//! needs the admin token — on the real server in-process (gRPC and HTTP on 127.0.0.1:0).

mod common;

use common::http::{get, request};
use common::rest::{self, TOKEN};
use serde_json::Value;
use std::collections::{BTreeSet, HashSet};

#[tokio::test]
async fn unknown_routes_and_methods_are_problems() {
    let server = rest::start(None).await;
    let p = get(server.http, "/api/v1/nope").await.problem(404, None);
    assert_eq!(p["type"], "urn:agdrp:problem:no-such-route");
    get(server.http, "/nope").await.problem(404, None);
    let r = request(server.http, "POST", "/api/v1/summary", &[], Some("{}")).await;
    let p = r.problem(405, None);
    assert_eq!(p["type"], "urn:agdrp:problem:method-not-allowed");
    get(server.http, "/api/v1/summary?x=1")
        .await
        .problem(400, Some("x"));
    // The operations endpoints are unchanged.
    assert_eq!(get(server.http, "/healthz").await.status, 200);
    let m = get(server.http, "/metrics").await;
    assert_eq!(m.status, 200);
    assert!(m.body.contains("agdrp_attached_vehicles"));
    server.shutdown().await;
}

#[tokio::test]
async fn a_policy_swap_needs_the_admin_token() {
    let body = r#"{"policy": "travel-time"}"#;
    let json = ("Content-Type", "application/json");

    let open = rest::start(None).await;
    let p = request(
        open.http,
        "PUT",
        "/api/v1/policy",
        &[json, ("Authorization", "Bearer whatever-token")],
        Some(body),
    )
    .await
    .problem(403, None);
    assert_eq!(p["type"], "urn:agdrp:problem:admin-disabled");
    open.shutdown().await;

    let server = rest::start(Some(TOKEN)).await;
    let r = request(server.http, "PUT", "/api/v1/policy", &[json], Some(body)).await;
    r.problem(401, Some("Authorization"));
    assert!(r.header("www-authenticate").unwrap().starts_with("Bearer"));
    let wrong = ("Authorization", "Bearer not-the-token");
    request(
        server.http,
        "PUT",
        "/api/v1/policy",
        &[json, wrong],
        Some(body),
    )
    .await
    .problem(401, Some("Authorization"));
    let auth = format!("Bearer {TOKEN}");
    let ok = ("Authorization", auth.as_str());
    for (bad, field) in [
        (r#"{"policy": "no-such-policy.safetensors"}"#, "policy"),
        (r#"{"policy": ""}"#, "policy"),
        (r#"{"polcy": "travel-time"}"#, "policy"),
        ("not json", "policy"),
    ] {
        request(server.http, "PUT", "/api/v1/policy", &[json, ok], Some(bad))
            .await
            .problem(400, Some(field));
    }
    request(
        server.http,
        "PUT",
        "/api/v1/policy",
        &[("Content-Type", "text/plain"), ok],
        Some(body),
    )
    .await
    .problem(400, Some("Content-Type"));
    let huge = format!(r#"{{"policy": "{}"}}"#, "x".repeat(20_000));
    request(
        server.http,
        "PUT",
        "/api/v1/policy",
        &[json, ok],
        Some(&huge),
    )
    .await
    .problem(413, None);
    assert_eq!(
        server.json("/api/v1/policy").await["name"],
        "aoi-aware",
        "refusals change nothing"
    );

    let r = request(
        server.http,
        "PUT",
        "/api/v1/policy",
        &[json, ok],
        Some(body),
    )
    .await;
    assert_eq!(r.status, 200, "{}", r.body);
    let p: Value = serde_json::from_str(&r.body).unwrap();
    assert_eq!(
        (p["name"].as_str(), p["kind"].as_str()),
        (Some("travel-time"), Some("analytic"))
    );
    assert_eq!(server.json("/api/v1/policy").await["name"], "travel-time");
    assert_eq!(
        server.json("/api/v1/summary").await["policy"]["name"],
        "travel-time"
    );
    server.shutdown().await;
}

#[tokio::test]
async fn the_openapi_document_lists_every_route_and_only_those() {
    let server = rest::start(None).await;
    let doc = server.json("/api/v1/openapi.json").await;
    assert!(
        doc["openapi"].as_str().unwrap().starts_with("3."),
        "{}",
        doc["openapi"]
    );
    assert!(doc["components"]["schemas"]["Problem"].is_object());
    assert!(doc["components"]["securitySchemes"]["admin_token"].is_object());
    let mut documented = BTreeSet::new();
    for (path, item) in doc["paths"].as_object().unwrap() {
        for method in ["get", "put", "post", "delete", "patch", "head", "options"] {
            if let Some(op) = item.get(method) {
                documented.insert((method.to_uppercase(), path.clone()));
                assert!(
                    op["responses"]["200"].is_object(),
                    "{method} {path} has no 200"
                );
            }
        }
    }
    let registered: BTreeSet<(String, String)> = agdrp::server::http::ROUTES
        .iter()
        .map(|r| (r.method.to_string(), r.path.to_owned()))
        .collect();
    assert_eq!(
        registered, documented,
        "registered routes vs the OpenAPI document"
    );

    // Every documented route is really served: none falls through to the 404/405 fallback.
    for (method, path) in &documented {
        if path == "/api/v1/events" {
            continue; // a stream: tests/events.rs
        }
        let concrete = path.replace("{id}", "0");
        let r = request(
            server.http,
            method,
            &concrete,
            &[("Content-Type", "application/json")],
            Some("{}"),
        )
        .await;
        let fallback = r.body.contains("no-such-route") || r.body.contains("method-not-allowed");
        assert!(!fallback, "{method} {path}: {} {}", r.status, r.body);
    }
    // Required parameters are documented.
    let params = doc["paths"]["/api/v1/vehicles"]["get"]["parameters"]
        .as_array()
        .unwrap();
    let names: HashSet<&str> = params.iter().filter_map(|p| p["name"].as_str()).collect();
    assert_eq!(names, HashSet::from(["page_size", "page_token"]));
    server.shutdown().await;
}
