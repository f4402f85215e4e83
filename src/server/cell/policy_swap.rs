//! Policy swap: the next-hop policy changes while the cell runs.
//!
//! A swap names a router (which then also becomes the fallback) or a per-vehicle policy file
//! on the server, read only through `crate::server::policy_dir`'s checks (under the policy
//! directory, a regular file, within the size cap). The file is loaded off the runtime; only a fully loaded policy replaces the
//! old one, and requests in flight finish on the old one (they hold their own `Arc` of it).
//! The cell tells `PolicySwapped` with the version that replaced the old one.

use super::events::CellEvent;
use super::CellHandle;
use crate::server::policy::{load_worker_from, LearnedWorker, PolicyInfo, PolicySpec};
use crate::server::policy_dir::read_policy;
use crate::store::PolicyVersion;
use std::sync::Arc;

/// Why a policy swap was refused (nothing changed).
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum SwapError {
    /// The spec names no router and no loadable per-vehicle policy file.
    #[error("{0}")]
    Invalid(String),
    /// The server is shutting down.
    #[error("the server is shutting down")]
    Unavailable,
    /// The database is behind: the swap's record had no room within 5 s.
    #[error("the database is behind: the swap's record has no room; retry shortly")]
    StoreBehind,
}

impl CellHandle {
    /// The learned policy in use, if any.
    pub(crate) fn learned(&self) -> Option<Arc<LearnedWorker>> {
        match self.0.learned.read() {
            Ok(g) => g.clone(),
            Err(p) => p.into_inner().clone(),
        }
    }

    /// The policy answering next hops now.
    pub fn policy_info(&self) -> PolicyInfo {
        if let Some(w) = self.learned() {
            let mut info = w.info.clone();
            info.fallback = self.router_name();
            return info;
        }
        let name = self.router_name();
        PolicyInfo {
            name: name.clone(),
            kind: "analytic",
            algorithm: None,
            file: None,
            file_sha256: None,
            fallback: name,
            note: None,
            loaded_at_ms: self
                .0
                .router_since_ms
                .load(std::sync::atomic::Ordering::Relaxed),
            budget_ms: None,
            route_decoding: None,
            route_guard: None,
            backend: None,
        }
    }

    /// The analytic router's name (the fallback of a learned policy).
    pub fn router_name(&self) -> String {
        self.cell()
            .map(|c| c.router.name().to_owned())
            .unwrap_or_default()
    }

    /// Swaps the next-hop policy: `spec` is a router name (which then also becomes the
    /// fallback) or a per-vehicle policy file on the server. The file is loaded off the
    /// runtime; only a fully loaded policy replaces the old one, and requests in flight finish
    /// on the old one. Returns the new policy.
    pub async fn swap_policy(&self, spec: &str) -> Result<PolicyInfo, SwapError> {
        let _one_at_a_time = self.0.swapping.lock().await;
        // Not a vehicle's call: it may wait for room, but not for ever (a database down).
        let Ok(mut room) =
            tokio::time::timeout(std::time::Duration::from_secs(5), self.reserve()).await
        else {
            return Err(SwapError::StoreBehind);
        };
        let old = self.policy_info().name;
        if self.is_closed() {
            return Err(SwapError::Unavailable);
        }
        let spec = spec.trim();
        if spec.is_empty() {
            return Err(SwapError::Invalid(
                "`policy` is empty: give a router name or a policy file path".into(),
            ));
        }
        match PolicySpec::parse(spec) {
            PolicySpec::Router(name) => {
                let params = self.0.cfg.scenario.policy.router_params();
                let router = crate::policy::router_by_name(&name, &self.0.network, params)
                    .map_err(|e| SwapError::Invalid(e.to_string()))?;
                if router.needs_truth() {
                    return Err(SwapError::Invalid(format!(
                        "router {name:?} needs the true link state, which a server never has"
                    )));
                }
                let mut c = self.cell().map_err(|e| SwapError::Invalid(e.to_string()))?;
                c.router = router;
                drop(c);
                self.0
                    .router_since_ms
                    .store(crate::api::now_ms(), std::sync::atomic::Ordering::Relaxed);
                self.set_learned(None);
            }
            PolicySpec::File(path) => {
                let (cell, p) = (self.clone(), path.clone());
                let worker = tokio::task::spawn_blocking(move || {
                    let cfg = &cell.0.cfg;
                    let file = read_policy(cfg.policy_dir.as_deref(), &p, cfg.policy_max_bytes)
                        .map_err(|e| SwapError::Invalid(e.to_string()))?;
                    load_worker_from(&file.path, &file.bytes, cfg, &cell.0.network).map_err(|e| {
                        match e {
                            crate::server::ServerError::Config(m) => SwapError::Invalid(m),
                            other => SwapError::Invalid(other.to_string()),
                        }
                    })
                })
                .await
                .map_err(|e| SwapError::Invalid(format!("loading {}: {e}", path.display())))??;
                self.set_learned(Some(Arc::new(worker)));
            }
        }
        let info = self.policy_info();
        tracing::info!(policy = %info.name, kind = info.kind, "policy swapped");
        let swapped = CellEvent::PolicySwapped {
            old,
            at_ms: crate::api::now_ms(),
            new: self.policy_version(),
        };
        // Under the cell mutex, like every event (its order is the order of the changes).
        if let Ok(_c) = self.cell() {
            self.emit(&mut room, swapped);
        }
        Ok(info)
    }

    fn set_learned(&self, w: Option<Arc<LearnedWorker>>) {
        match self.0.learned.write() {
            Ok(mut g) => *g = w,
            Err(p) => *p.into_inner() = w,
        }
    }
}

impl CellHandle {
    /// The policy-version row of the policy in use now.
    pub fn policy_version(&self) -> PolicyVersion {
        let info = self.policy_info();
        PolicyVersion {
            name: info.name,
            algorithm: info.algorithm.unwrap_or_else(|| "analytic".into()),
            file_sha256: info.file_sha256,
            loaded_at_ms: info.loaded_at_ms,
        }
    }
}
