//! Fuzz target `rest_query`: arbitrary query strings and path parameters sent to every `GET`
//! endpoint of the REST API that reads them (the strict parser of `src/server/http/query.rs`,
//! the vehicle page token, `/roads/{id}` and `/vehicles/{id}`), through the real axum router
//! over a live `tiny` cell with three attached vehicles; and arbitrary text as a store page
//! token (`agdrp::store::read::decode_page_token`). Invariants: nothing panics; every answer is
//! 200, 400 (a problem naming its field), 404 or 503 (no database), never a 5xx of its own;
//! a decoded store token re-encodes to the same cursor.
#![no_main]

use agdrp::server::cell::CellHandle;
use agdrp::server::ServerConfig;
use agdrp::store::read::{decode_page_token, encode_page_token};
use axum::body::Body;
use axum::http::{Request, StatusCode};
use libfuzzer_sys::fuzz_target;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, OnceLock};
use tower::ServiceExt;

/// Endpoints whose query string is parsed (first byte of the input picks one), and those that
/// also take the path parameter the input's text becomes.
const QUERIED: [&str; 7] = [
    "/api/v1/summary",
    "/api/v1/network",
    "/api/v1/roads",
    "/api/v1/vehicles",
    "/api/v1/trips",
    "/api/v1/decisions",
    "/api/v1/policy",
];
const WITH_ID: [&str; 2] = ["/api/v1/roads/", "/api/v1/vehicles/"];

struct Fixture {
    rt: tokio::runtime::Runtime,
    app: axum::Router,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let rt = match tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
        {
            Ok(rt) => rt,
            Err(e) => panic!("fixture runtime: {e}"),
        };
        let app = rt.block_on(async {
            let cfg = ServerConfig::new(agdrp_fuzz::scenario("tiny"));
            let cell = match CellHandle::new(cfg) {
                Ok(c) => c,
                Err(e) => panic!("fixture cell: {e}"),
            };
            for id in ["car-1", "car-2", "ü☃"] {
                if let Err(e) = cell
                    .attach(id, "r0c0", "r1c2", &agdrp::server::identity::Caller::default())
                    .await {
                    panic!("fixture attach: {e}");
                }
            }
            agdrp::server::http::router(cell, Arc::new(AtomicBool::new(true)))
        });
        Fixture { rt, app }
    })
}

/// `text` as a URI component: bytes a URI cannot hold raw are percent-encoded; `%`, `&`,
/// `=` and `+` stay raw (in a query) so the fuzzer reaches the decoder's own edge cases.
fn encode(text: &[u8], in_path: bool) -> String {
    let mut s = String::with_capacity(text.len() * 3);
    for &b in text {
        let raw = b.is_ascii_alphanumeric()
            || b"-._~!$'()*,;:@".contains(&b)
            || (!in_path && b"%&=+/?".contains(&b));
        if raw {
            s.push(char::from(b));
        } else {
            s.push_str(&format!("%{b:02X}"));
        }
    }
    s
}

fn check_store_token(text: &str) {
    for listing in ["trips", "decisions"] {
        if let Ok(id) = decode_page_token(listing, text) {
            assert!(id > 0);
            assert_eq!(
                decode_page_token(listing, &encode_page_token(listing, id)).ok(),
                Some(id)
            );
        }
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&pick, rest)) = data.split_first() else {
        return;
    };
    check_store_token(&agdrp_fuzz::text(rest));
    let pick = usize::from(pick);
    let uri = if pick % 4 == 3 {
        format!(
            "{}{}",
            WITH_ID[pick / 4 % WITH_ID.len()],
            encode(rest, true)
        )
    } else {
        format!(
            "{}?{}",
            QUERIED[pick / 4 % QUERIED.len()],
            encode(rest, false)
        )
    };
    let Ok(req) = Request::get(uri.as_str()).body(Body::empty()) else {
        return;
    };
    let f = fixture();
    let Ok(resp) = f.rt.block_on(f.app.clone().oneshot(req));
    let status = resp.status();
    assert!(
        matches!(
            status,
            StatusCode::OK
                | StatusCode::BAD_REQUEST
                | StatusCode::NOT_FOUND
                | StatusCode::SERVICE_UNAVAILABLE
        ),
        "{uri}: {status}"
    );
    if status == StatusCode::BAD_REQUEST {
        let body =
            f.rt.block_on(axum::body::to_bytes(resp.into_body(), 1 << 20));
        let body = body
            .map(|b| String::from_utf8_lossy(&b).into_owned())
            .unwrap_or_default();
        assert!(
            body.contains("\"field\""),
            "{uri}: a 400 without its field: {body}"
        );
    }
});
