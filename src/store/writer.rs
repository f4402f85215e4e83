//! The store writer: takes writes off the server's hot path through a bounded channel and
//! writes them in batches, one transaction each.
//!
//! The durability rule (docs/PERSISTENCE.md):
//!
//! - **Trips, decisions and policy versions back-pressure.** [`Writer::record`] waits for room
//!   in the queue; it never drops them. (The server never lets a vehicle's call wait here: the
//!   cell's own bounded queue in front of this one is where calls are admitted or shed.)
//! - **Road snapshots may be dropped.** When the queue is full a snapshot is dropped at once
//!   and counted in `agdrp_store_dropped_total{kind="snapshot"}` (in rows).
//! - **A commit can be waited for.** [`Writer::record_acked`] hands a [`CommitAck`] that the
//!   task answers once the write's transaction has committed (or it was lost): group commit,
//!   since every write queued while one transaction commits goes into the next.
//! - **Everything accepted is flushed.** [`Writer::close`] (or dropping every [`Writer`]) makes
//!   the task write all that is queued and exit; its `JoinHandle` returns the [`WriterStats`].
//!   After a close, `record` refuses (and counts under `dropped`) anything more.
//! - **A failed write is retried** with doubling backoff (100 ms to 5 s): by default until it
//!   commits while the writer is open (the queue behind it holds what comes meanwhile), and for
//!   [`RetryPolicy::drain_timeout`] after the close; what is still unwritten then is logged at
//!   `error` and counted as lost (`agdrp_store_lost_total{kind}`). With a finite
//!   [`RetryPolicy::attempts`] a batch is lost after that many tries, and the next batches get
//!   one try each until a write succeeds again. A batch the database refuses for its content
//!   (a constraint, a bad value) is written row by row instead, and only the refused rows are
//!   lost. Those, and rows the caller could not queue and counted with [`Writer::count_lost`],
//!   are the only ways accepted data is lost; the task then ends with
//!   [`StoreError::WritesLost`].

use super::metrics::Metrics;
use super::task::Task;
use super::{
    DecisionRow, HandoverRow, PolicyVersion, RoadSnapshotRow, Store, StoreError, TripEnd, TripStart,
};
use prometheus::Registry;
use serde::Serialize;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::mpsc::error::TrySendError;
use tokio::sync::{mpsc, Notify};
use tokio::task::JoinHandle;

/// One thing to persist.
#[derive(Clone, Debug, PartialEq)]
pub enum Write {
    TripStarted(TripStart),
    TripEnded(TripEnd),
    Decision(DecisionRow),
    PolicyLoaded(PolicyVersion),
    /// Closes the newest open version of the policy `name`.
    PolicyUnloaded {
        name: String,
        unloaded_at_ms: i64,
    },
    /// One periodic snapshot: a row per link.
    Snapshot(Vec<RoadSnapshotRow>),
    /// A vehicle's session moved between cells of a city.
    Handover(HandoverRow),
}

/// The kind of a [`Write`] (the `kind` label of the store's metrics).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum WriteKind {
    TripStarted,
    TripEnded,
    Decision,
    PolicyLoaded,
    PolicyUnloaded,
    Snapshot,
    Handover,
}

impl WriteKind {
    pub const ALL: [WriteKind; 7] = [
        WriteKind::TripStarted,
        WriteKind::TripEnded,
        WriteKind::Decision,
        WriteKind::PolicyLoaded,
        WriteKind::PolicyUnloaded,
        WriteKind::Snapshot,
        WriteKind::Handover,
    ];

    /// The label value.
    pub fn label(self) -> &'static str {
        match self {
            WriteKind::TripStarted => "trip_started",
            WriteKind::TripEnded => "trip_ended",
            WriteKind::Decision => "decision",
            WriteKind::PolicyLoaded => "policy_loaded",
            WriteKind::PolicyUnloaded => "policy_unloaded",
            WriteKind::Snapshot => "snapshot",
            WriteKind::Handover => "handover",
        }
    }

    /// Whether a full queue drops this kind instead of making the caller wait.
    pub fn droppable(self) -> bool {
        self == WriteKind::Snapshot
    }
}

impl Write {
    pub fn kind(&self) -> WriteKind {
        match self {
            Write::TripStarted(_) => WriteKind::TripStarted,
            Write::TripEnded(_) => WriteKind::TripEnded,
            Write::Decision(_) => WriteKind::Decision,
            Write::PolicyLoaded(_) => WriteKind::PolicyLoaded,
            Write::PolicyUnloaded { .. } => WriteKind::PolicyUnloaded,
            Write::Snapshot(_) => WriteKind::Snapshot,
            Write::Handover(_) => WriteKind::Handover,
        }
    }

    /// Database rows this write makes or changes (a snapshot: one per link).
    pub fn rows(&self) -> u64 {
        match self {
            Write::Snapshot(rows) => rows.len() as u64,
            _ => 1,
        }
    }
}

/// Rows by kind.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct KindCounts {
    pub trip_started: u64,
    pub trip_ended: u64,
    pub decision: u64,
    pub policy_loaded: u64,
    pub policy_unloaded: u64,
    pub snapshot: u64,
    pub handover: u64,
}

impl KindCounts {
    fn slot(&mut self, kind: WriteKind) -> &mut u64 {
        match kind {
            WriteKind::TripStarted => &mut self.trip_started,
            WriteKind::TripEnded => &mut self.trip_ended,
            WriteKind::Decision => &mut self.decision,
            WriteKind::PolicyLoaded => &mut self.policy_loaded,
            WriteKind::PolicyUnloaded => &mut self.policy_unloaded,
            WriteKind::Snapshot => &mut self.snapshot,
            WriteKind::Handover => &mut self.handover,
        }
    }

    pub fn get(&self, kind: WriteKind) -> u64 {
        let mut c = *self;
        *c.slot(kind)
    }

    pub fn add(&mut self, kind: WriteKind, n: u64) {
        *self.slot(kind) += n;
    }

    pub fn total(&self) -> u64 {
        WriteKind::ALL.iter().map(|k| self.get(*k)).sum()
    }
}

/// The writer's queue and batching.
#[derive(Clone, Debug, PartialEq)]
pub struct WriterConfig {
    /// Writes the queue holds (at least 1).
    pub capacity: usize,
    /// Most writes per batch (one transaction; at least 1).
    pub max_batch: usize,
    /// How long a batch waits for more writes after its first one (0: write what is queued).
    pub flush_interval: Duration,
}

impl Default for WriterConfig {
    fn default() -> Self {
        WriterConfig {
            capacity: 8192,
            max_batch: 1000,
            flush_interval: Duration::from_millis(50),
        }
    }
}

/// How a failed batch is retried.
#[derive(Clone, Debug, PartialEq)]
pub struct RetryPolicy {
    /// Tries per batch while the writer is open (at least 1); `None` (the default): until it
    /// commits — the queue behind it holds what comes meanwhile, and past the queue's bound the
    /// server sheds or counts, so a database that comes back loses nothing.
    pub attempts: Option<u32>,
    /// Wait after the first failure; doubled after each one.
    pub initial_backoff: Duration,
    /// The longest wait.
    pub max_backoff: Duration,
    /// After [`Writer::close`]: how long the writer goes on trying to write what it holds before
    /// it counts the rest as lost (so a dead database cannot hold a shutdown for long).
    pub drain_timeout: Duration,
}

impl Default for RetryPolicy {
    fn default() -> Self {
        RetryPolicy {
            attempts: None,
            initial_backoff: Duration::from_millis(100),
            max_backoff: Duration::from_secs(5),
            drain_timeout: Duration::from_secs(10),
        }
    }
}

/// Why a write waited for with [`Writer::record_acked`] was not committed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum NotCommitted {
    /// The database stayed unavailable past the retries, or refused the row (counted lost).
    #[error("the write was lost (agdrp_store_lost_total)")]
    Lost,
    /// The writer was closed before the write was queued.
    #[error("the store writer is closed")]
    Closed,
}

/// Answered once by the writer's task: the write committed, or why not.
pub type CommitAck = tokio::sync::oneshot::Sender<Result<(), NotCommitted>>;

/// A write in the queue, with whoever waits for its commit.
pub(super) struct Queued {
    pub(super) write: Write,
    pub(super) ack: Option<CommitAck>,
}

/// What the writer did, in rows by kind (also in the metrics).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct WriterStats {
    /// Committed to the database.
    pub written: KindCounts,
    /// Never accepted: snapshots refused by a full queue, anything recorded after the close.
    pub dropped: KindCounts,
    /// Accepted but not written (the database stayed unreachable, or refused the row).
    pub lost: KindCounts,
    /// Transactions committed.
    pub batches: u64,
    /// Failed write attempts.
    pub write_errors: u64,
}

/// What [`Writer::record`] did with a write.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Recorded {
    /// In the queue: it will be written.
    Queued,
    /// A snapshot dropped because the queue was full (counted).
    Dropped,
    /// Refused: the writer is closed (counted).
    Closed,
}

/// What the writers and the task share.
pub(super) struct Shared {
    pub(super) metrics: Metrics,
    pub(super) dropped: std::sync::Mutex<KindCounts>,
    /// Lost before they reached the queue ([`Writer::count_lost`]).
    pub(super) lost: std::sync::Mutex<KindCounts>,
    pub(super) close: Notify,
    pub(super) closed: AtomicBool,
}

impl Shared {
    pub(super) fn drop_rows(&self, kind: WriteKind, n: u64) {
        Metrics::count(&self.metrics.dropped, kind, n);
        if let Ok(mut d) = self.dropped.lock() {
            d.add(kind, n);
        }
    }
}

/// A cheap, cloneable handle that records writes into the store writer's queue.
#[derive(Clone)]
pub struct Writer {
    tx: mpsc::Sender<Queued>,
    shared: Arc<Shared>,
}

impl std::fmt::Debug for Writer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Writer")
            .field("queued", &self.queue_depth())
            .field("capacity", &self.tx.max_capacity())
            .finish()
    }
}

impl Writer {
    /// Queues `w`. Trips, decisions and policy versions wait for room (back-pressure); a
    /// snapshot is dropped and counted if the queue is full. After [`Writer::close`] every
    /// write is refused and counted.
    pub async fn record(&self, w: Write) -> Recorded {
        self.record_acked(w, None).await
    }

    /// [`Writer::record`], and `ack` is answered once the write has committed or was lost
    /// (at once with [`NotCommitted::Closed`] if it is refused; dropped with a dropped
    /// snapshot).
    pub async fn record_acked(&self, w: Write, ack: Option<CommitAck>) -> Recorded {
        let (kind, rows) = (w.kind(), w.rows());
        let q = Queued { write: w, ack };
        let r = if self.shared.closed.load(Ordering::Acquire) {
            if let Some(a) = q.ack {
                let _ = a.send(Err(NotCommitted::Closed));
            }
            Recorded::Closed
        } else if kind.droppable() {
            match self.tx.try_send(q) {
                Ok(()) => Recorded::Queued,
                Err(TrySendError::Full(_)) => {
                    self.shared.drop_rows(kind, rows);
                    return Recorded::Dropped;
                }
                Err(TrySendError::Closed(_)) => Recorded::Closed,
            }
        } else {
            match self.tx.send(q).await {
                Ok(()) => Recorded::Queued,
                Err(mpsc::error::SendError(q)) => {
                    if let Some(a) = q.ack {
                        let _ = a.send(Err(NotCommitted::Closed));
                    }
                    Recorded::Closed
                }
            }
        };
        match r {
            Recorded::Queued => self.shared.metrics.depth.set(self.queue_depth() as i64),
            _ => {
                self.shared.drop_rows(kind, rows);
                if kind.droppable() {
                    tracing::warn!(kind = kind.label(), "store writer closed; write dropped");
                } else {
                    tracing::error!(kind = kind.label(), "store writer closed; write dropped");
                }
            }
        }
        r
    }

    /// Counts `rows` of `kind` that were accepted but could not be queued (the server's own
    /// queue in front of this one was full) as lost, with those the task loses.
    pub fn count_lost(&self, kind: WriteKind, rows: u64) {
        Metrics::count(&self.shared.metrics.lost, kind, rows);
        if let Ok(mut l) = self.shared.lost.lock() {
            l.add(kind, rows);
        }
    }

    /// Stops accepting writes (from every clone) and lets the task flush what it accepted and
    /// exit; await its `JoinHandle` for the stats.
    pub fn close(self) {
        self.shared.closed.store(true, Ordering::Release);
        self.shared.close.notify_one();
    }

    /// Whether the writer was closed.
    pub fn is_closed(&self) -> bool {
        self.shared.closed.load(Ordering::Acquire) || self.tx.is_closed()
    }

    /// Writes waiting in the queue now.
    pub fn queue_depth(&self) -> usize {
        self.tx.max_capacity() - self.tx.capacity()
    }
}

/// Starts the store writer task.
pub struct StoreWriter;

impl StoreWriter {
    /// Spawns the writer on the current tokio runtime with the default [`RetryPolicy`] and
    /// registers its metrics in `registry`.
    pub fn spawn(
        store: Store,
        config: WriterConfig,
        registry: &Registry,
    ) -> (Writer, JoinHandle<Result<WriterStats, StoreError>>) {
        Self::spawn_with_retry(store, config, RetryPolicy::default(), registry)
    }

    /// [`StoreWriter::spawn`] with a given retry policy.
    pub fn spawn_with_retry(
        store: Store,
        config: WriterConfig,
        retry: RetryPolicy,
        registry: &Registry,
    ) -> (Writer, JoinHandle<Result<WriterStats, StoreError>>) {
        let capacity = config.capacity.max(1);
        let (tx, rx) = mpsc::channel(capacity);
        let shared = Arc::new(Shared {
            metrics: Metrics::new(registry, capacity),
            dropped: Default::default(),
            lost: Default::default(),
            close: Notify::new(),
            closed: AtomicBool::new(false),
        });
        let task = Task {
            store,
            rx,
            shared: shared.clone(),
            max_batch: config.max_batch.max(1),
            flush_interval: config.flush_interval,
            retry,
            stats: WriterStats::default(),
            degraded: false,
            drain_deadline: None,
        };
        (Writer { tx, shared }, tokio::spawn(task.run()))
    }
}
