//! The OpenAPI 3.1 document of the HTTP listener, generated from the handlers' annotations
//! (utoipa) and served at `/api/v1/openapi.json`.
//!
//! It lists every route of [`super::ROUTES`] and nothing else; `tests/rest_contract.rs` checks
//! that both ways against the live server.

use axum::http::{header, HeaderValue};
use axum::response::{IntoResponse, Response};
use std::sync::OnceLock;
use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
use utoipa::{Modify, OpenApi};

struct AdminToken;

impl Modify for AdminToken {
    fn modify(&self, doc: &mut utoipa::openapi::OpenApi) {
        let components = doc.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            "admin_token",
            SecurityScheme::Http(
                HttpBuilder::new()
                    .scheme(HttpAuthScheme::Bearer)
                    .description(Some("The server's AGDRP_ADMIN_TOKEN"))
                    .build(),
            ),
        );
    }
}

#[derive(OpenApi)]
#[openapi(
    info(
        title = "agdrp base station HTTP API",
        description = "Live state of the cell (summary, network, roads, vehicles), its history \
            (trips, decisions), the next-hop policy, live frames for the dashboard, and \
            operations endpoints. Errors are RFC 9457 problems (application/problem+json). \
            See docs/REST.md.",
        license(name = "MIT"),
    ),
    paths(
        super::dashboard_page,
        super::dashboard_js,
        super::dashboard_css,
        super::metrics,
        super::healthz,
        super::readyz,
        super::rest::summary,
        super::cells::cells,
        super::rest::network,
        super::rest::roads,
        super::rest::road,
        super::incidents::incidents,
        super::fcd::fcd,
        super::rest::vehicles,
        super::rest::vehicle,
        super::rest::trips,
        super::rest::decisions,
        super::rest::get_policy,
        super::rest::put_policy,
        super::rest::events,
        document,
    ),
    components(schemas(super::problem::Problem)),
    modifiers(&AdminToken),
    tags(
        (name = "cell", description = "The live cell as the base station sees it"),
        (name = "history", description = "Trips and route decisions from the database"),
        (name = "policy", description = "The next-hop policy"),
        (name = "live", description = "Server-sent events for the dashboard"),
        (name = "dashboard", description = "The embedded dashboard"),
        (name = "operations", description = "Health, readiness, metrics, this document"),
    )
)]
pub struct ApiDoc;

/// The document as served (built once).
pub fn document_json() -> &'static str {
    static DOC: OnceLock<String> = OnceLock::new();
    DOC.get_or_init(|| {
        let mut doc = ApiDoc::openapi();
        doc.info.version = env!("CARGO_PKG_VERSION").to_owned();
        doc.to_json().unwrap_or_else(|e| {
            tracing::error!(error = %e, "could not encode the OpenAPI document");
            "{}".to_owned()
        })
    })
}

#[utoipa::path(
    get,
    path = "/api/v1/openapi.json",
    tag = "operations",
    summary = "This OpenAPI document",
    responses((status = 200, description = "OpenAPI 3.1", body = Object, content_type = "application/json"))
)]
pub(crate) async fn document() -> Response {
    (
        [(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/json"),
        )],
        document_json(),
    )
        .into_response()
}
