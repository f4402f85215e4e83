//! The next-hop policy of the live cell: an analytic router, or a learned per-vehicle actor
//! on its own thread with the analytic router as its fallback.
//!
//! The analytic router lives in the cell mutex (it reads the `BsView` directly). A learned
//! policy is a [`LearnedWorker`]: a dedicated OS thread owns the libtorch actor (a `Tensor` is
//! `Send`, not `Sync`) and serves requests from a bounded channel. Each request is one encoded
//! decision (the per-vehicle features, built under the cell mutex); the thread takes whatever
//! is queued — up to `max_batch` rows — and runs them as one forward pass (micro-batching), so
//! concurrent next hops share the matrix multiplies. A request that finds the queue full, waits
//! past its latency budget, or gets an error is answered by the fallback router, and counted by
//! reason in `agdrp_policy_fallbacks_total`.
//!
//! Swapping (`server::cell::policy_swap`) replaces the shared `Arc<LearnedWorker>`; a
//! request in flight holds its own clone, so it finishes on the old actor, and the old thread
//! exits once the last clone is gone and its queue is drained. No request is dropped.

use crate::agent::learned::LearnedPolicy;
use crate::agent::spec::EncodingKind;
use crate::policy::decode::{RouteDecoding, RouteGuard};
use crate::policy::slots::SlotLayout;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, oneshot};

/// What to answer next hops with: an analytic router by name, or a policy file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum PolicySpec {
    Router(String),
    File(PathBuf),
}

impl PolicySpec {
    /// A name in [`crate::policy::ROUTERS`] is a router; anything else is a file path.
    pub fn parse(s: &str) -> Self {
        if crate::policy::ROUTERS.contains(&s) {
            PolicySpec::Router(s.to_owned())
        } else {
            PolicySpec::File(PathBuf::from(s))
        }
    }
}

/// The policy in use, as the admin API and `/api/v1/policy` report it.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PolicyInfo {
    pub name: String,
    /// `analytic` or `learned`.
    pub kind: &'static str,
    pub algorithm: Option<String>,
    pub file: Option<String>,
    pub file_sha256: Option<String>,
    /// The analytic router that answers when the learned policy cannot.
    pub fallback: String,
    pub note: Option<String>,
    pub loaded_at_ms: i64,
    /// Latency budget of one learned decision (None for analytic).
    pub budget_ms: Option<f64>,
    /// How a learned policy's direction outputs pick the hop (`residual`, `argmax`): the same
    /// weights route differently under the two, so an operator needs to see which is in use.
    pub route_decoding: Option<RouteDecoding>,
    /// The residual decoding's guard (`downhill`: only hops nearer the destination), for the
    /// same reason; None for analytic and argmax policies.
    pub route_guard: Option<RouteGuard>,
    /// What runs the learned actor: `native-avx2` / `native` (plain Rust on CPU) or
    /// `libtorch` (CUDA, TorchScript); None for analytic.
    pub backend: Option<&'static str>,
}

/// Why a learned decision was answered by the fallback router.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fallback {
    /// The worker's queue was full.
    QueueFull,
    /// No answer within the latency budget.
    Timeout,
    /// The actor failed, or chose no legal direction.
    Error,
}

impl Fallback {
    pub const ALL: [Fallback; 3] = [Fallback::QueueFull, Fallback::Timeout, Fallback::Error];

    /// The `reason` label in `agdrp_policy_fallbacks_total`.
    pub fn label(self) -> &'static str {
        match self {
            Fallback::QueueFull => "queue_full",
            Fallback::Timeout => "timeout",
            Fallback::Error => "error",
        }
    }
}

/// How a learned worker batches and how long a decision may take.
#[derive(Clone, Copy, Debug)]
pub struct WorkerConfig {
    /// Requests the queue holds before new ones fall back.
    pub queue: usize,
    /// Rows per forward pass at most.
    pub max_batch: usize,
    /// A decision not answered within this falls back.
    pub budget: Duration,
    /// After the first queued decision, wait up to this long for more before running the
    /// batch (0: run what is queued at once). Trades latency for larger batches.
    pub batch_window: Duration,
}

impl Default for WorkerConfig {
    fn default() -> Self {
        WorkerConfig {
            queue: 4096,
            max_batch: 256,
            budget: Duration::from_millis(20),
            batch_window: Duration::ZERO,
        }
    }
}

/// One encoded decision ([`LearnedWorker::obs_dim`] features).
type Features = Vec<f32>;
/// The actor's outputs for it: a score per slot, then the RB output.
type Scores = Vec<f32>;

struct Job {
    x: Features,
    reply: oneshot::Sender<Result<Scores, String>>,
}

/// A learned per-vehicle (or `per-link`) actor on its own thread.
pub struct LearnedWorker {
    tx: mpsc::Sender<Job>,
    pub info: PolicyInfo,
    budget: Duration,
    encoding: EncodingKind,
    layout: SlotLayout,
    obs_dim: usize,
    /// Forward passes and rows run (for the batching figures).
    pub stats: Arc<WorkerStats>,
}

/// Counters of a worker.
#[derive(Debug, Default)]
pub struct WorkerStats {
    pub batches: std::sync::atomic::AtomicU64,
    pub rows: std::sync::atomic::AtomicU64,
}

/// SHA-256 of a file, hex.
pub fn file_sha256(path: &Path) -> std::io::Result<String> {
    Ok(sha256_hex(&std::fs::read(path)?))
}

/// SHA-256 of `bytes`, hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

impl LearnedWorker {
    /// How the actor's direction outputs become a next hop (decoded by the caller, under the
    /// cell lock, from the scores [`LearnedWorker::infer`] returns).
    pub fn route_decoding(&self) -> RouteDecoding {
        self.info.route_decoding.unwrap_or_default()
    }

    /// The guard the residual decoding applies (`none` under `argmax`).
    pub fn route_guard(&self) -> RouteGuard {
        self.info.route_guard.unwrap_or_default()
    }

    /// Which encoding a decision is encoded in for [`LearnedWorker::infer`].
    pub fn encoding(&self) -> EncodingKind {
        self.encoding
    }

    /// Which candidate out-link each score is (`per-link`: the network's slots).
    pub fn layout(&self) -> SlotLayout {
        self.layout
    }

    /// Features per encoded decision.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Starts the thread that owns `policy` (which must use the per-vehicle encoding: a
    /// central actor is sized for one fleet and cannot answer one vehicle). `info`'s
    /// `route_decoding`, `route_guard` and `backend` are set from the policy.
    pub fn spawn(
        policy: LearnedPolicy,
        info: PolicyInfo,
        cfg: WorkerConfig,
    ) -> Result<Self, String> {
        if !policy.encoding().is_per_cv() {
            return Err(format!(
                "{} uses the {} encoding; the server needs a per-vehicle or per-link policy",
                info.name,
                policy.encoding().name()
            ));
        }
        let info = PolicyInfo {
            route_decoding: Some(policy.route_decoding()),
            // Only a residual decoding has a guard to show.
            route_guard: policy
                .route_decoding()
                .is_residual()
                .then(|| policy.route_guard()),
            backend: Some(policy.backend()),
            ..info
        };
        let (encoding, layout, obs_dim) = (policy.encoding(), policy.layout(), policy.obs_dim());
        let (tx, rx) = mpsc::channel(cfg.queue.max(1));
        let stats = Arc::new(WorkerStats::default());
        let st = stats.clone();
        let max_batch = cfg.max_batch.max(1);
        std::thread::Builder::new()
            .name(format!("agdrp-policy-{}", info.name))
            .spawn(move || serve(policy, rx, max_batch, cfg.batch_window, &st))
            .map_err(|e| format!("cannot start the policy thread: {e}"))?;
        Ok(LearnedWorker {
            tx,
            info,
            budget: cfg.budget,
            encoding,
            layout,
            obs_dim,
            stats,
        })
    }

    /// The actor's outputs for one encoded decision (5 per-vehicle; a score per slot and the
    /// RB output per-link), within the budget.
    pub async fn infer(&self, x: Features) -> Result<Scores, Fallback> {
        let (reply, rx) = oneshot::channel();
        self.tx
            .try_send(Job { x, reply })
            .map_err(|_| Fallback::QueueFull)?;
        match tokio::time::timeout(self.budget, rx).await {
            Ok(Ok(Ok(y))) => Ok(y),
            Ok(Ok(Err(reason))) => {
                tracing::warn!(policy = %self.info.name, %reason, "learned policy failed");
                Err(Fallback::Error)
            }
            Ok(Err(_)) => Err(Fallback::Error),
            Err(_) => Err(Fallback::Timeout),
        }
    }
}

/// The worker thread: block for one job, take every queued one (waiting up to `window` for
/// more) up to `max_batch`, run them as one batch, answer each. Ends when every sender is gone and the queue is empty.
fn serve(
    policy: LearnedPolicy,
    mut rx: mpsc::Receiver<Job>,
    max_batch: usize,
    window: Duration,
    st: &WorkerStats,
) {
    use std::sync::atomic::Ordering::Relaxed;
    let mut batch: Vec<Job> = Vec::with_capacity(max_batch);
    let (od, ad) = (policy.obs_dim(), policy.act_dim());
    let mut x: Vec<f32> = Vec::with_capacity(max_batch * od);
    while let Some(job) = rx.blocking_recv() {
        batch.push(job);
        let until = Instant::now() + window;
        while batch.len() < max_batch {
            match rx.try_recv() {
                Ok(j) => batch.push(j),
                Err(mpsc::error::TryRecvError::Empty) if Instant::now() < until => {
                    std::thread::sleep(Duration::from_micros(50));
                }
                Err(_) => break,
            }
        }
        // A caller that gave up (budget) is not worth a row.
        batch.retain(|j| !j.reply.is_closed());
        if batch.is_empty() {
            continue;
        }
        x.clear();
        // A job of the wrong size (a caller's bug) is refused alone, not the batch.
        batch.retain_mut(|j| {
            let fits = j.x.len() == od;
            if fits {
                x.extend_from_slice(&j.x);
            }
            fits
        });
        if batch.is_empty() {
            continue;
        }
        let begun = Instant::now();
        let y = policy.forward(&x, batch.len());
        st.batches.fetch_add(1, Relaxed);
        st.rows.fetch_add(batch.len() as u64, Relaxed);
        tracing::trace!(rows = batch.len(), took = ?begun.elapsed(), "policy batch");
        match y {
            Ok(y) if y.len() == batch.len() * ad => {
                for (j, out) in batch.drain(..).zip(y.chunks_exact(ad)) {
                    let _ = j.reply.send(Ok(out.to_vec()));
                }
            }
            Ok(y) => {
                let reason = format!("actor gave {} values for {} rows", y.len(), batch.len());
                for j in batch.drain(..) {
                    let _ = j.reply.send(Err(reason.clone()));
                }
            }
            Err(e) => {
                let reason = e.to_string();
                for j in batch.drain(..) {
                    let _ = j.reply.send(Err(reason.clone()));
                }
            }
        }
    }
    tracing::debug!("policy thread stopped");
}

/// Loads the policy file at `path` for the server's scenario and starts its thread. Blocking
/// (file I/O, libtorch): call it off the async runtime.
pub fn load_worker(
    path: &Path,
    cfg: &super::ServerConfig,
    network: &crate::model::Network,
) -> Result<LearnedWorker, super::ServerError> {
    let bytes = std::fs::read(path)
        .map_err(|e| super::ServerError::Config(format!("policy {}: {e}", path.display())))?;
    load_worker_from(path, &bytes, cfg, network)
}

/// [`load_worker`] from the file's bytes, already read (the policy swap reads them through
/// `crate::server::policy_dir`'s checks); `path` names the policy.
pub fn load_worker_from(
    path: &Path,
    bytes: &[u8],
    cfg: &super::ServerConfig,
    network: &crate::model::Network,
) -> Result<LearnedWorker, super::ServerError> {
    use super::ServerError::Config;
    let shown = path.display().to_string();
    let device = crate::agent::torch::parse_device(&cfg.device)
        .map_err(|e| Config(format!("policy {shown}: {e}")))?;
    let sha = sha256_hex(bytes);
    let mut policy = LearnedPolicy::load_bytes(path, bytes, &cfg.scenario, network, device)
        .map_err(|e| Config(format!("policy {shown}: {e}")))?;
    if let Some(note) = &policy.note {
        tracing::info!(policy = %shown, %note, "policy trained on another scenario");
    }
    if let Some(g) = cfg.route_guard {
        let file = policy.route_guard();
        policy
            .set_route_guard(g)
            .map_err(|e| Config(format!("policy {shown}: {e}")))?;
        tracing::info!(policy = %shown, guard = %g, file = %file, "route guard set by --route-guard");
    }
    tracing::info!(policy = %shown, backend = policy.backend(), "policy loaded");
    let info = PolicyInfo {
        name: crate::policy::Policy::name(&policy),
        kind: "learned",
        algorithm: Some(policy.algorithm()),
        file: Some(shown.clone()),
        file_sha256: Some(sha),
        fallback: cfg.router.clone(),
        note: policy.note.clone(),
        loaded_at_ms: crate::api::now_ms(),
        budget_ms: Some(cfg.worker.budget.as_secs_f64() * 1e3),
        // Filled in by `LearnedWorker::spawn`, from the policy itself.
        route_decoding: None,
        route_guard: None,
        backend: None,
    };
    LearnedWorker::spawn(policy, info, cfg.worker)
        .map_err(|e| Config(format!("policy {shown}: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_router_name_is_a_router_and_anything_else_a_file() {
        assert_eq!(
            PolicySpec::parse("aoi-aware"),
            PolicySpec::Router("aoi-aware".into())
        );
        assert_eq!(
            PolicySpec::parse("policies/x.safetensors"),
            PolicySpec::File("policies/x.safetensors".into())
        );
    }
}
