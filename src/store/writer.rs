//! The store writer: takes writes off the server's hot path through a bounded channel and
//! writes them in batches, one transaction each.
//!
//! The durability rule (docs/PERSISTENCE.md):
//!
//! - **Trips, decisions and policy versions back-pressure.** [`Writer::record`] waits for room
//!   in the queue; it never drops them.
//! - **Road snapshots may be dropped.** When the queue is full a snapshot is dropped at once
//!   and counted in `agdrp_store_dropped_total{kind="snapshot"}` (in rows).
//! - **Everything accepted is flushed.** [`Writer::close`] (or dropping every [`Writer`]) makes
//!   the task write all that is queued and exit; its `JoinHandle` returns the [`WriterStats`].
//!   After a close, `record` refuses (and counts under `dropped`) anything more.
//! - **A failed write is retried**, with doubling backoff, [`RetryPolicy::attempts`] times in
//!   all (11 s of backoff with the defaults, plus up to 5 s per try waiting for a connection).
//!   If the database still cannot be reached the batch is logged at `error` and counted as
//!   lost (`agdrp_store_lost_total{kind}`), and until a write succeeds again the next batches
//!   get one try each, so a dead database cannot stall the server or its shutdown for long.
//!   A batch the database refuses for its content (a constraint, a bad value) is written row
//!   by row instead, and only the refused rows are lost. Those two are the only ways accepted
//!   data is lost; the task then ends with [`StoreError::WritesLost`].

use super::{
    DecisionRow, Dialect, PolicyVersion, RoadSnapshotRow, Store, StoreError, TripEnd, TripStart,
};
use prometheus::{Histogram, HistogramOpts, IntCounter, IntCounterVec, IntGauge, Opts, Registry};
use serde::Serialize;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::mpsc::error::{TryRecvError, TrySendError};
use tokio::sync::{mpsc, Notify};
use tokio::task::JoinHandle;
use tokio::time::Instant;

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
}

impl WriteKind {
    pub const ALL: [WriteKind; 6] = [
        WriteKind::TripStarted,
        WriteKind::TripEnded,
        WriteKind::Decision,
        WriteKind::PolicyLoaded,
        WriteKind::PolicyUnloaded,
        WriteKind::Snapshot,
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
    /// Tries per batch in all (at least 1).
    pub attempts: u32,
    /// Wait after the first failure; doubled after each one.
    pub initial_backoff: Duration,
    /// The longest wait.
    pub max_backoff: Duration,
}

impl Default for RetryPolicy {
    fn default() -> Self {
        RetryPolicy {
            attempts: 8,
            initial_backoff: Duration::from_millis(100),
            max_backoff: Duration::from_secs(5),
        }
    }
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

/// The store's metrics.
struct Metrics {
    writes: IntCounterVec,
    dropped: IntCounterVec,
    lost: IntCounterVec,
    errors: IntCounter,
    depth: IntGauge,
    batch_duration: Histogram,
}

/// Buckets of a batch's transaction time, in seconds: 0.5 ms … 10 s.
pub const BATCH_BUCKETS: [f64; 12] = [
    0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 1.0, 2.5, 10.0,
];

fn register<M: prometheus::core::Collector + Clone + 'static>(r: &Registry, m: M) -> M {
    if let Err(e) = r.register(Box::new(m.clone())) {
        tracing::warn!(error = %e, "store metric not registered (a second writer on one registry?)");
    }
    m
}

impl Metrics {
    fn new(r: &Registry, capacity: usize) -> Metrics {
        let vec = |name: &str, help: &str| {
            let v = IntCounterVec::new(Opts::new(name, help), &["kind"]).expect("valid metric");
            for k in WriteKind::ALL {
                v.with_label_values(&[k.label()]);
            }
            register(r, v)
        };
        let capacity_gauge = IntGauge::new(
            "agdrp_store_queue_capacity",
            "Writes the store writer's queue holds.",
        )
        .expect("valid metric");
        capacity_gauge.set(i64::try_from(capacity).unwrap_or(i64::MAX));
        register(r, capacity_gauge);
        Metrics {
            writes: vec(
                "agdrp_store_writes_total",
                "Rows committed to the database, by kind.",
            ),
            dropped: vec(
                "agdrp_store_dropped_total",
                "Rows never accepted by the store writer, by kind: snapshots refused by a full queue, anything recorded after the writer closed.",
            ),
            lost: vec(
                "agdrp_store_lost_total",
                "Accepted rows that were not written (database unreachable after every retry, or the row refused), by kind. Should stay 0.",
            ),
            errors: register(
                r,
                IntCounter::new(
                    "agdrp_store_write_errors_total",
                    "Failed write attempts (a transaction that did not commit).",
                )
                .expect("valid metric"),
            ),
            depth: register(
                r,
                IntGauge::new(
                    "agdrp_store_queue_depth",
                    "Writes waiting in the store writer's queue.",
                )
                .expect("valid metric"),
            ),
            batch_duration: register(
                r,
                Histogram::with_opts(
                    HistogramOpts::new(
                        "agdrp_store_batch_duration_seconds",
                        "Time to write one batch in one transaction (committed batches).",
                    )
                    .buckets(BATCH_BUCKETS.to_vec()),
                )
                .expect("valid metric"),
            ),
        }
    }

    fn count(v: &IntCounterVec, kind: WriteKind, n: u64) {
        v.with_label_values(&[kind.label()]).inc_by(n);
    }
}

/// What the writers and the task share.
struct Shared {
    metrics: Metrics,
    dropped: std::sync::Mutex<KindCounts>,
    close: Notify,
    closed: AtomicBool,
}

impl Shared {
    fn drop_rows(&self, kind: WriteKind, n: u64) {
        Metrics::count(&self.metrics.dropped, kind, n);
        if let Ok(mut d) = self.dropped.lock() {
            d.add(kind, n);
        }
    }
}

/// A cheap, cloneable handle that records writes into the store writer's queue.
#[derive(Clone)]
pub struct Writer {
    tx: mpsc::Sender<Write>,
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
        let (kind, rows) = (w.kind(), w.rows());
        let r = if self.shared.closed.load(Ordering::Acquire) {
            Recorded::Closed
        } else if kind.droppable() {
            match self.tx.try_send(w) {
                Ok(()) => Recorded::Queued,
                Err(TrySendError::Full(_)) => {
                    self.shared.drop_rows(kind, rows);
                    return Recorded::Dropped;
                }
                Err(TrySendError::Closed(_)) => Recorded::Closed,
            }
        } else {
            match self.tx.send(w).await {
                Ok(()) => Recorded::Queued,
                Err(_) => Recorded::Closed,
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
        };
        (Writer { tx, shared }, tokio::spawn(task.run()))
    }
}

struct Task {
    store: Store,
    rx: mpsc::Receiver<Write>,
    shared: Arc<Shared>,
    max_batch: usize,
    flush_interval: Duration,
    retry: RetryPolicy,
    stats: WriterStats,
    /// The last batch was lost to an unreachable database: one attempt per batch until a
    /// write succeeds again.
    degraded: bool,
}

impl Task {
    async fn run(mut self) -> Result<WriterStats, StoreError> {
        let mut batch = Vec::with_capacity(self.max_batch);
        let mut closing = false;
        loop {
            let first = if closing {
                self.rx.recv().await
            } else {
                tokio::select! {
                    w = self.rx.recv() => w,
                    () = self.shared.close.notified() => {
                        // No more sends; what is queued is still received.
                        closing = true;
                        self.rx.close();
                        continue;
                    }
                }
            };
            let Some(first) = first else { break };
            batch.push(first);
            let deadline = Instant::now() + self.flush_interval;
            while batch.len() < self.max_batch {
                match self.rx.try_recv() {
                    Ok(w) => batch.push(w),
                    Err(TryRecvError::Disconnected) => break,
                    Err(TryRecvError::Empty) if closing || self.flush_interval.is_zero() => break,
                    Err(TryRecvError::Empty) => {
                        match tokio::time::timeout_at(deadline, self.rx.recv()).await {
                            Ok(Some(w)) => batch.push(w),
                            _ => break,
                        }
                    }
                }
            }
            self.shared.metrics.depth.set(self.rx.len() as i64);
            self.flush(&batch).await;
            batch.clear();
        }
        self.shared.metrics.depth.set(0);
        let mut stats = self.stats;
        if let Ok(d) = self.shared.dropped.lock() {
            stats.dropped = *d;
        }
        tracing::info!(
            written = stats.written.total(),
            dropped = stats.dropped.total(),
            lost = stats.lost.total(),
            batches = stats.batches,
            "store writer stopped"
        );
        if stats.lost.total() > 0 {
            Err(StoreError::WritesLost(Box::new(stats)))
        } else {
            Ok(stats)
        }
    }

    fn committed(&mut self, written: super::KindCounts, took: Duration) {
        let m = &self.shared.metrics;
        m.batch_duration.observe(took.as_secs_f64());
        for k in WriteKind::ALL {
            let n = written.get(k);
            if n > 0 {
                Metrics::count(&m.writes, k, n);
                self.stats.written.add(k, n);
            }
        }
        self.stats.batches += 1;
    }

    fn lose(&mut self, w: &Write) {
        Metrics::count(&self.shared.metrics.lost, w.kind(), w.rows());
        self.stats.lost.add(w.kind(), w.rows());
    }

    fn failed(&mut self) {
        self.shared.metrics.errors.inc();
        self.stats.write_errors += 1;
    }

    /// Writes one batch: retried on a transient error, row by row if the database refuses its
    /// content, and counted as lost when neither works.
    async fn flush(&mut self, batch: &[Write]) {
        let rows: u64 = batch.iter().map(Write::rows).sum();
        let attempts = if self.degraded {
            1
        } else {
            self.retry.attempts.max(1)
        };
        let mut backoff = self.retry.initial_backoff;
        for attempt in 1..=attempts {
            let t = Instant::now();
            match self.store.apply(batch).await {
                Ok(written) => {
                    self.committed(written, t.elapsed());
                    if self.degraded {
                        tracing::info!("store writes succeed again");
                        self.degraded = false;
                    }
                    return;
                }
                Err(e) => {
                    self.failed();
                    if refused_content(self.store.dialect(), &e) {
                        tracing::warn!(error = %e, rows, "store batch refused; writing it row by row");
                        self.row_by_row(batch).await;
                        return;
                    }
                    if attempt == attempts {
                        tracing::error!(
                            error = %e, rows, attempts,
                            "store write failed on every attempt; the batch is LOST (agdrp_store_lost_total)"
                        );
                        for w in batch {
                            self.lose(w);
                        }
                        self.degraded = true;
                        return;
                    }
                    tracing::warn!(error = %e, rows, attempt, attempts, ?backoff, "store write failed; retrying");
                    tokio::time::sleep(backoff).await;
                    backoff = (backoff * 2).min(self.retry.max_backoff);
                }
            }
        }
    }

    /// Writes each write of a refused batch alone; only those refused again are lost.
    async fn row_by_row(&mut self, batch: &[Write]) {
        for w in batch {
            let t = Instant::now();
            match self.store.apply(std::slice::from_ref(w)).await {
                Ok(written) => self.committed(written, t.elapsed()),
                Err(e) => {
                    self.failed();
                    tracing::error!(
                        error = %e, kind = w.kind().label(), write = ?w,
                        "store write refused by the database; it is LOST (agdrp_store_lost_total)"
                    );
                    self.lose(w);
                }
            }
        }
    }
}

/// Whether the database refused a write for its content (retrying cannot help), as opposed to
/// being unreachable, busy or failing.
fn refused_content(dialect: Dialect, e: &StoreError) -> bool {
    use sqlx::error::ErrorKind;
    match e.sqlx() {
        Some(sqlx::Error::Encode(_)) => true,
        Some(sqlx::Error::Database(db)) => match db.kind() {
            ErrorKind::UniqueViolation
            | ErrorKind::ForeignKeyViolation
            | ErrorKind::NotNullViolation
            | ErrorKind::CheckViolation => true,
            _ => {
                let code = db.code().unwrap_or_default();
                match dialect {
                    // SQLSTATE classes 22 (data exception) and 23 (integrity constraint).
                    Dialect::Postgres => code.starts_with("22") || code.starts_with("23"),
                    // SQLITE_TOOBIG, SQLITE_CONSTRAINT, SQLITE_MISMATCH.
                    Dialect::Sqlite => code
                        .parse::<i64>()
                        .is_ok_and(|c| matches!(c & 0xff, 18..=20)),
                }
            }
        },
        _ => false,
    }
}
