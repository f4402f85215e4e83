//! RFC 9457 problems: every error of the HTTP API (`application/problem+json`: `type`,
//! `title`, `status`, `detail`, and `field` naming the offending parameter when there is one).
//! A leaf: it knows the cell's refusals, nothing of the routes.

use crate::server::config::CellError;
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// The media type of every error body.
pub const PROBLEM_CONTENT_TYPE: &str = "application/problem+json";

/// An RFC 9457 problem.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Problem {
    /// A URI naming the kind of problem (`urn:agdrp:problem:…`, listed in docs/REST.md).
    #[serde(rename = "type")]
    #[schema(example = "urn:agdrp:problem:invalid-parameter")]
    pub kind: String,
    /// Short, fixed per kind.
    #[schema(example = "Invalid parameter")]
    pub title: String,
    /// The HTTP status code.
    #[schema(example = 400)]
    pub status: u16,
    /// What was wrong with this request.
    #[schema(example = "`page_size` must be an integer from 1 to 1000, got \"0\"")]
    pub detail: String,
    /// The offending parameter (query, path or body field), when there is one.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(example = "page_size")]
    pub field: Option<String>,
}

/// The kinds of problem this API answers with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    InvalidParameter,
    NotFound,
    NoSuchRoute,
    MethodNotAllowed,
    Unauthorized,
    AdminDisabled,
    PayloadTooLarge,
    TooManyRequests,
    Unavailable,
    Internal,
}

impl Kind {
    fn parts(self) -> (&'static str, &'static str, StatusCode) {
        use Kind::*;
        match self {
            InvalidParameter => (
                "urn:agdrp:problem:invalid-parameter",
                "Invalid parameter",
                StatusCode::BAD_REQUEST,
            ),
            NotFound => (
                "urn:agdrp:problem:not-found",
                "Not found",
                StatusCode::NOT_FOUND,
            ),
            NoSuchRoute => (
                "urn:agdrp:problem:no-such-route",
                "No such route",
                StatusCode::NOT_FOUND,
            ),
            MethodNotAllowed => (
                "urn:agdrp:problem:method-not-allowed",
                "Method not allowed",
                StatusCode::METHOD_NOT_ALLOWED,
            ),
            Unauthorized => (
                "urn:agdrp:problem:unauthorized",
                "Unauthorized",
                StatusCode::UNAUTHORIZED,
            ),
            AdminDisabled => (
                "urn:agdrp:problem:admin-disabled",
                "Admin API disabled",
                StatusCode::FORBIDDEN,
            ),
            PayloadTooLarge => (
                "urn:agdrp:problem:payload-too-large",
                "Payload too large",
                StatusCode::PAYLOAD_TOO_LARGE,
            ),
            TooManyRequests => (
                "urn:agdrp:problem:too-many-requests",
                "Too many requests",
                StatusCode::TOO_MANY_REQUESTS,
            ),
            Unavailable => (
                "urn:agdrp:problem:unavailable",
                "Service unavailable",
                StatusCode::SERVICE_UNAVAILABLE,
            ),
            Internal => (
                "urn:agdrp:problem:internal",
                "Internal error",
                StatusCode::INTERNAL_SERVER_ERROR,
            ),
        }
    }
}

impl Problem {
    pub fn new(kind: Kind, detail: impl Into<String>) -> Self {
        let (uri, title, status) = kind.parts();
        Problem {
            kind: uri.to_owned(),
            title: title.to_owned(),
            status: status.as_u16(),
            detail: detail.into(),
            field: None,
        }
    }

    /// A 400 naming `field`.
    pub fn invalid(field: &str, detail: impl Into<String>) -> Self {
        Problem::new(Kind::InvalidParameter, detail).with_field(field)
    }

    pub fn with_field(mut self, field: &str) -> Self {
        self.field = Some(field.to_owned());
        self
    }

    /// A 500 whose detail stays in the log.
    pub fn internal(what: &str, err: &dyn std::fmt::Display) -> Self {
        tracing::error!(error = %err, "{what}");
        Problem::new(
            Kind::Internal,
            "the server could not answer; the error is in its log",
        )
    }
}

impl IntoResponse for Problem {
    fn into_response(self) -> Response {
        let status = StatusCode::from_u16(self.status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
        let body = serde_json::to_string(&self).unwrap_or_else(|_| {
            r#"{"type":"urn:agdrp:problem:internal","title":"Internal error","status":500,"detail":""}"#
                .to_owned()
        });
        let mut r = (
            status,
            [(
                header::CONTENT_TYPE,
                HeaderValue::from_static(PROBLEM_CONTENT_TYPE),
            )],
            body,
        )
            .into_response();
        if status == StatusCode::UNAUTHORIZED {
            r.headers_mut().insert(
                header::WWW_AUTHENTICATE,
                HeaderValue::from_static("Bearer realm=\"agdrp-admin\""),
            );
        }
        r
    }
}

impl From<CellError> for Problem {
    fn from(e: CellError) -> Self {
        match e {
            CellError::InvalidArgument(f) => Problem::invalid(f.field, f.reason),
            CellError::NotFound(id) => {
                Problem::new(Kind::NotFound, format!("vehicle {id:?} is not attached"))
            }
            CellError::Unavailable => {
                Problem::new(Kind::Unavailable, "the server is shutting down")
            }
            CellError::StoreBehind(m) => Problem::new(Kind::Unavailable, m),
            other @ (CellError::AlreadyExists(_)
            | CellError::FailedPrecondition(_)
            | CellError::Unauthenticated(_)
            | CellError::PermissionDenied(_)
            | CellError::ResourceExhausted(_)
            | CellError::Internal(_)) => Problem::internal("cell read failed", &other),
        }
    }
}

/// A JSON 200.
pub fn json<T: Serialize>(v: &T) -> Response {
    match serde_json::to_string(v) {
        Ok(body) => (
            [(
                header::CONTENT_TYPE,
                HeaderValue::from_static("application/json"),
            )],
            body,
        )
            .into_response(),
        Err(e) => Problem::internal("could not encode a response", &e).into_response(),
    }
}

/// What a handler answers.
pub type ApiResult = Result<Response, Problem>;
