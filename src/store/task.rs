//! The writer task: collects a batch from the queue, writes it in one transaction, retries,
//! and counts what could not be written (the durability rule is in [`super::writer`]'s docs).

use super::metrics::Metrics;
use super::writer::{KindCounts, RetryPolicy, Shared, Write, WriteKind, WriterStats};
use super::{Dialect, Store, StoreError};
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::mpsc;
use tokio::sync::mpsc::error::TryRecvError;
use tokio::time::Instant;

pub(super) struct Task {
    pub(super) store: Store,
    pub(super) rx: mpsc::Receiver<Write>,
    pub(super) shared: Arc<Shared>,
    pub(super) max_batch: usize,
    pub(super) flush_interval: Duration,
    pub(super) retry: RetryPolicy,
    pub(super) stats: WriterStats,
    /// The last batch was lost to an unreachable database: one attempt per batch until a
    /// write succeeds again.
    pub(super) degraded: bool,
}

impl Task {
    pub(super) async fn run(mut self) -> Result<WriterStats, StoreError> {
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

    fn committed(&mut self, written: KindCounts, took: Duration) {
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
