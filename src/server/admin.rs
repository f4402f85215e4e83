//! The `agdrp.v1.Admin` gRPC service: read and swap the next-hop policy.
//!
//! Every call goes through the server's admin gate ([`crate::server::admin_auth`], shared with
//! the REST swap): it must carry `authorization: Bearer <AGDRP_ADMIN_TOKEN>`. A server started
//! without a token refuses all admin calls with PERMISSION_DENIED — an unprotected swap
//! endpoint is never the default; a missing or wrong token is UNAUTHENTICATED; a peer refused
//! after repeated failures is RESOURCE_EXHAUSTED with `retry-after` metadata (seconds). A swap
//! that cannot load its policy (a file outside `--policy-dir`, not a regular file, over
//! `--policy-max-bytes`, or not a policy) is INVALID_ARGUMENT with the reason and changes
//! nothing.

use super::admin_auth::{retry_after_secs, AdminGate, Api, Refusal};
use super::cell::policy_swap::SwapError;
use super::cell::CellHandle;
use super::policy::PolicyInfo;
use crate::api::pb;
use crate::api::pb::admin_server::Admin;
use std::sync::Arc;
use tonic::{Request, Response, Status};

/// The admin service; cheap to clone.
#[derive(Clone)]
pub struct AdminService {
    cell: CellHandle,
    gate: Arc<AdminGate>,
}

impl AdminService {
    /// The service of `cell`, admitting calls through `gate`.
    pub fn new(cell: CellHandle, gate: Arc<AdminGate>) -> Self {
        AdminService { cell, gate }
    }

    fn check<T>(&self, method: &str, req: &Request<T>) -> Result<(), Status> {
        let header = req
            .metadata()
            .get("authorization")
            .and_then(|v| v.to_str().ok());
        self.gate
            .admit(Api::Grpc, method, req.remote_addr(), header)
            .map_err(status)
    }
}

/// The gRPC status of a refused admin call.
pub fn status(r: Refusal) -> Status {
    match r {
        Refusal::Disabled => Status::permission_denied(r.to_string()),
        Refusal::Missing | Refusal::Wrong => Status::unauthenticated(r.to_string()),
        Refusal::Throttled { retry_after } => {
            let mut s = Status::resource_exhausted(r.to_string());
            s.metadata_mut()
                .insert("retry-after", retry_after_secs(retry_after).into());
            s
        }
    }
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
        let r = self
            .check("GetPolicy", &req)
            .map(|()| Response::new(to_pb(self.cell.policy_info())));
        self.cell.metrics().counted("GetPolicy", r)
    }

    async fn set_policy(
        &self,
        req: Request<pb::SetPolicyRequest>,
    ) -> Result<Response<pb::PolicyInfo>, Status> {
        let r = async {
            self.check("SetPolicy", &req)?;
            let spec = req.into_inner().policy;
            match self.cell.swap_policy(&spec).await {
                Ok(info) => Ok(Response::new(to_pb(info))),
                Err(e @ SwapError::Invalid(_)) => Err(Status::invalid_argument(e.to_string())),
                Err(e @ (SwapError::Unavailable | SwapError::StoreBehind)) => {
                    Err(Status::unavailable(e.to_string()))
                }
            }
        }
        .await;
        self.cell.metrics().counted("SetPolicy", r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn each_refusal_has_its_status_code() {
        assert_eq!(
            status(Refusal::Disabled).code(),
            tonic::Code::PermissionDenied
        );
        assert_eq!(
            status(Refusal::Missing).code(),
            tonic::Code::Unauthenticated
        );
        assert_eq!(status(Refusal::Wrong).code(), tonic::Code::Unauthenticated);
        let s = status(Refusal::Throttled {
            retry_after: Duration::from_millis(2500),
        });
        assert_eq!(s.code(), tonic::Code::ResourceExhausted);
        assert_eq!(s.metadata().get("retry-after").unwrap(), "3");
    }
}
