//! The `agdrp.v1.Admin` gRPC service: read and swap the next-hop policy.
//!
//! Every call must carry `authorization: Bearer <token>` matching the server's
//! `AGDRP_ADMIN_TOKEN` (compared in constant time). A server started without a token refuses
//! all admin calls with PERMISSION_DENIED — an unprotected swap endpoint is never the default;
//! a missing or wrong token is UNAUTHENTICATED. A swap that cannot load its policy is
//! INVALID_ARGUMENT with the reason and changes nothing.

use super::cell::policy_swap::SwapError;
use super::cell::CellHandle;
use super::policy::PolicyInfo;
use crate::api::pb;
use crate::api::pb::admin_server::Admin;
use tonic::{Request, Response, Status};

/// The admin service; cheap to clone.
#[derive(Clone)]
pub struct AdminService {
    cell: CellHandle,
}

impl AdminService {
    pub fn new(cell: CellHandle) -> Self {
        AdminService { cell }
    }
}

/// Equal-length byte comparison that does not stop at the first difference.
fn same(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// Why an admin request is not authorised, if it is not. `header` is the request's
/// `authorization` value.
pub fn authorise(configured: Option<&str>, header: Option<&str>) -> Result<(), AuthError> {
    let Some(token) = configured else {
        return Err(AuthError::Disabled);
    };
    let given = header
        .and_then(|h| h.strip_prefix("Bearer "))
        .ok_or(AuthError::Missing)?;
    if same(given.trim().as_bytes(), token.as_bytes()) {
        Ok(())
    } else {
        Err(AuthError::Wrong)
    }
}

/// An admin request that is not authorised.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum AuthError {
    #[error("admin calls are disabled: the server was started without AGDRP_ADMIN_TOKEN")]
    Disabled,
    #[error("admin calls need `authorization: Bearer <AGDRP_ADMIN_TOKEN>`")]
    Missing,
    #[error("the admin token is wrong")]
    Wrong,
}

fn check<T>(cell: &CellHandle, req: &Request<T>) -> Result<(), Status> {
    let header = req
        .metadata()
        .get("authorization")
        .and_then(|v| v.to_str().ok());
    authorise(cell.config().admin_token.as_deref(), header).map_err(|e| match e {
        AuthError::Disabled => Status::permission_denied(e.to_string()),
        AuthError::Missing | AuthError::Wrong => Status::unauthenticated(e.to_string()),
    })
}

/// The wire form of a [`PolicyInfo`].
pub fn to_pb(i: PolicyInfo) -> pb::PolicyInfo {
    pb::PolicyInfo {
        name: i.name,
        kind: i.kind.to_owned(),
        algorithm: i.algorithm.unwrap_or_default(),
        file: i.file.unwrap_or_default(),
        file_sha256: i.file_sha256.unwrap_or_default(),
        fallback: i.fallback,
        note: i.note.unwrap_or_default(),
        loaded_at_ms: i.loaded_at_ms,
        budget_ms: i.budget_ms.unwrap_or(0.0),
        route_decoding: i.route_decoding.map_or_else(String::new, |r| r.to_string()),
        route_guard: i.route_guard.map_or_else(String::new, |g| g.to_string()),
        backend: i.backend.unwrap_or_default().to_owned(),
    }
}

#[tonic::async_trait]
impl Admin for AdminService {
    async fn get_policy(
        &self,
        req: Request<pb::GetPolicyRequest>,
    ) -> Result<Response<pb::PolicyInfo>, Status> {
        let r = check(&self.cell, &req).map(|()| Response::new(to_pb(self.cell.policy_info())));
        self.cell.metrics().counted("GetPolicy", r)
    }

    async fn set_policy(
        &self,
        req: Request<pb::SetPolicyRequest>,
    ) -> Result<Response<pb::PolicyInfo>, Status> {
        let r = async {
            check(&self.cell, &req)?;
            let spec = req.into_inner().policy;
            match self.cell.swap_policy(&spec).await {
                Ok(info) => Ok(Response::new(to_pb(info))),
                Err(e @ SwapError::Invalid(_)) => Err(Status::invalid_argument(e.to_string())),
                Err(e @ SwapError::Unavailable) => Err(Status::unavailable(e.to_string())),
            }
        }
        .await;
        self.cell.metrics().counted("SetPolicy", r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn admin_calls_are_refused_when_no_token_is_configured() {
        assert_eq!(
            authorise(None, Some("Bearer anything")),
            Err(AuthError::Disabled)
        );
    }

    #[test]
    fn only_the_configured_bearer_token_is_accepted() {
        let t = Some("s3cret-token");
        assert_eq!(authorise(t, Some("Bearer s3cret-token")), Ok(()));
        assert_eq!(
            authorise(t, Some("Bearer s3cret-tokeN")),
            Err(AuthError::Wrong)
        );
        assert_eq!(authorise(t, Some("Bearer s3cret")), Err(AuthError::Wrong));
        assert_eq!(authorise(t, Some("s3cret-token")), Err(AuthError::Missing));
        assert_eq!(authorise(t, None), Err(AuthError::Missing));
    }
}
