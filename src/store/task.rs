//! The writer task: collects a batch from the queue, writes it in one transaction, retries,
//! and counts what could not be written (the durability rule is in [`super::writer`]'s docs).

use super::metrics::Metrics;
use super::writer::{
    KindCounts, NotCommitted, Queued, RetryPolicy, Shared, Write, WriteKind, WriterStats,
};
use super::{Dialect, Store, StoreError};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::mpsc;
use tokio::sync::mpsc::error::TryRecvError;
use tokio::time::Instant;

pub(super) struct Task {
    pub(super) store: Store,
    pub(super) rx: mpsc::Receiver<Queued>,
    pub(super) shared: Arc<Shared>,
    pub(super) max_batch: usize,
    pub(super) flush_interval: Duration,
    pub(super) retry: RetryPolicy,
    pub(super) stats: WriterStats,
    /// The last batch was lost to an unreachable database: one attempt per batch until a
    /// write succeeds again.
    pub(super) degraded: bool,
    /// Set at the close: past it, what is left unwritten is counted as lost.
    pub(super) drain_deadline: Option<Instant>,
}

/// Whether the retry loop goes on after a failed try.
enum Next {
    Retry,
    GiveUp,
}

impl Task {
    /// Whether the writer was closed; the first time it is seen, the drain deadline starts
    /// and the queue stops taking sends (what is queued is still received).
    fn closing(&mut self) -> bool {
        if self.drain_deadline.is_some() {
            return true;
        }
        if !self.shared.closed.load(Ordering::Acquire) {
            return false;
        }
        self.drain_deadline = Some(Instant::now() + self.retry.drain_timeout);
        self.rx.close();
        true
    }

    pub(super) async fn run(mut self) -> Result<WriterStats, StoreError> {
        let mut batch = Vec::with_capacity(self.max_batch);
        let mut acks = Vec::new();
        loop {
            let first = if self.closing() {
                self.rx.recv().await
            } else {
                tokio::select! {
                    w = self.rx.recv() => w,
                    () = self.shared.close.notified() => continue,
                }
            };
            let Some(first) = first else { break };
            let mut take = |q: Queued, batch: &mut Vec<Write>| {
                if let Some(a) = q.ack {
                    acks.push((batch.len(), a));
                }
                batch.push(q.write);
            };
            take(first, &mut batch);
            let deadline = Instant::now() + self.flush_interval;
            let closing = self.drain_deadline.is_some();
            while batch.len() < self.max_batch {
                match self.rx.try_recv() {
                    Ok(q) => take(q, &mut batch),
                    Err(TryRecvError::Disconnected) => break,
                    Err(TryRecvError::Empty) if closing || self.flush_interval.is_zero() => break,
                    Err(TryRecvError::Empty) => {
                        match tokio::time::timeout_at(deadline, self.rx.recv()).await {
                            Ok(Some(q)) => take(q, &mut batch),
                            _ => break,
                        }
                    }
                }
            }
            self.shared.metrics.depth.set(self.rx.len() as i64);
            let committed = self.flush(&batch).await;
            for (i, a) in acks.drain(..) {
                let _ = a.send(if committed[i] {
                    Ok(())
                } else {
                    Err(NotCommitted::Lost)
                });
            }
            batch.clear();
        }
        self.shared.metrics.depth.set(0);
        let mut stats = self.stats;
        if let Ok(d) = self.shared.dropped.lock() {
            stats.dropped = *d;
        }
        if let Ok(l) = self.shared.lost.lock() {
            for k in WriteKind::ALL {
                stats.lost.add(k, l.get(k));
            }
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
    /// content, and counted as lost when neither works; which of its writes committed.
    async fn flush(&mut self, batch: &[Write]) -> Vec<bool> {
        let rows: u64 = batch.iter().map(Write::rows).sum();
        let attempts = match self.retry.attempts {
            Some(_) if self.degraded => Some(1),
            a => a.map(|a| a.max(1)),
        };
        let mut backoff = self.retry.initial_backoff;
        let mut attempt = 0u32;
        loop {
            attempt += 1;
            if self.past_drain() {
                tracing::error!(
                    rows, attempt,
                    "store writer closed and the drain timeout passed; the batch is LOST (agdrp_store_lost_total)"
                );
                return self.lose_all(batch);
            }
            let t = Instant::now();
            match self.store.apply(batch).await {
                Ok(written) => {
                    self.committed(written, t.elapsed());
                    if self.degraded {
                        tracing::info!("store writes succeed again");
                        self.degraded = false;
                    }
                    return vec![true; batch.len()];
                }
                Err(e) => {
                    self.failed();
                    if refused_content(self.store.dialect(), &e) {
                        tracing::warn!(error = %e, rows, "store batch refused; writing it row by row");
                        return self.row_by_row(batch).await;
                    }
                    if attempts.is_some_and(|a| attempt >= a) {
                        tracing::error!(
                            error = %e, rows, attempt,
                            "store write failed on every attempt; the batch is LOST (agdrp_store_lost_total)"
                        );
                        self.degraded = true;
                        return self.lose_all(batch);
                    }
                    tracing::warn!(error = %e, rows, attempt, ?backoff, "store write failed; retrying");
                    if let Next::GiveUp = self.pause(backoff).await {
                        continue;
                    }
                    backoff = (backoff * 2).min(self.retry.max_backoff);
                }
            }
        }
    }

    /// Whether the writer is closing and its drain timeout has passed.
    fn past_drain(&mut self) -> bool {
        self.closing() && self.drain_deadline.is_some_and(|d| Instant::now() >= d)
    }

    /// Waits `backoff` before the next try, cut short by the drain deadline.
    async fn pause(&mut self, backoff: Duration) -> Next {
        let until = Instant::now() + backoff;
        let until = match (self.closing(), self.drain_deadline) {
            (true, Some(d)) => until.min(d),
            _ => until,
        };
        tokio::select! {
            () = tokio::time::sleep_until(until) => {}
            // A close during the wait starts the drain deadline at once.
            () = self.shared.close.notified() => {}
        }
        if self.past_drain() {
            Next::GiveUp
        } else {
            Next::Retry
        }
    }

    fn lose_all(&mut self, batch: &[Write]) -> Vec<bool> {
        for w in batch {
            self.lose(w);
        }
        vec![false; batch.len()]
    }

    /// Writes each write of a refused batch alone; only those refused again are lost.
    async fn row_by_row(&mut self, batch: &[Write]) -> Vec<bool> {
        let mut ok = Vec::with_capacity(batch.len());
        for w in batch {
            let t = Instant::now();
            match self.store.apply(std::slice::from_ref(w)).await {
                Ok(written) => {
                    self.committed(written, t.elapsed());
                    ok.push(true);
                }
                Err(e) => {
                    self.failed();
                    tracing::error!(
                        error = %e, kind = w.kind().label(), write = ?w,
                        "store write refused by the database; it is LOST (agdrp_store_lost_total)"
                    );
                    self.lose(w);
                    ok.push(false);
                }
            }
        }
        ok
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
