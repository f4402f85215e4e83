//! What the server keeps in the database, and how it gets there (`crate::store`).
//!
//! With `--database URL` the server opens the store and applies the migrations before it
//! serves (a bad, read-only or missing path is a start-up error), then starts the store's
//! batching writer. Handlers record, after answering the cell operation:
//! - a trip start on every attach, and its end on arrival, detach, silence, or shutdown (the
//!   realised travel time is the model time from the attach slot to the arrival slot);
//! - every next-hop decision (policy, fallback, the BS's estimates, latency);
//! - every policy loaded and unloaded;
//! - every `snapshot_interval`, one row per link (F̂, Ĉ, T̂, AoI).
//!
//! The durability rule is the writer's (docs/PERSISTENCE.md): trips, decisions and policies
//! back-pressure — a full queue slows the handler, never drops them — while snapshots are
//! dropped and counted; on graceful shutdown the server writes the ends of the trips still
//! open, closes the writer and waits for it to flush everything it accepted.

use super::state::CellHandle;
use super::ServerError;
use crate::store::{
    PolicyVersion, RoadSnapshotRow, Store, StoreWriter, TripEnd, TripOutcome, Write, Writer,
    WriterStats,
};
use std::sync::Mutex;
use std::time::Duration;
use tokio::task::JoinHandle;

/// The open store and its writer.
pub struct Persist {
    pub store: Store,
    writer: Writer,
    task: Mutex<Option<JoinHandle<Result<WriterStats, crate::store::StoreError>>>>,
}

/// Opens and migrates the database at `url`, and starts its writer.
pub async fn open(cell: &CellHandle, url: &str) -> Result<Persist, ServerError> {
    let shown = crate::store::redact_url(url);
    let store = Store::open(url)
        .await
        .map_err(|e| ServerError::Config(format!("database: {e}")))?;
    let applied = store
        .migrate()
        .await
        .map_err(|e| ServerError::Config(format!("database: {e}")))?;
    tracing::info!(database = %shown, migrations_applied = applied.len(), "database ready");
    let cfg = cell.config().writer.clone();
    let (writer, task) = StoreWriter::spawn(store.clone(), cfg, cell.metrics().registry());
    Ok(Persist {
        store,
        writer,
        task: Mutex::new(Some(task)),
    })
}

/// Milliseconds since the Unix epoch.
pub fn now_ms() -> i64 {
    super::policy::now_ms()
}

impl CellHandle {
    /// Records `w` if the server has a database (trips, decisions and policies wait for room).
    pub async fn record(&self, w: Write) {
        if let Some(p) = self.0.persist.get() {
            p.writer.record(w).await;
        }
    }

    /// The database, if the server has one.
    pub fn store(&self) -> Option<&Store> {
        self.0.persist.get().map(|p| &p.store)
    }

    /// The policy-version row of the policy in use now.
    pub(super) fn policy_version(&self) -> PolicyVersion {
        let info = self.policy_info();
        PolicyVersion {
            name: info.name,
            algorithm: info.algorithm.unwrap_or_else(|| "analytic".into()),
            file_sha256: info.file_sha256,
            loaded_at_ms: info.loaded_at_ms,
        }
    }

    /// One snapshot row per link from this slot's estimates.
    pub(super) fn snapshot_rows(&self) -> Vec<RoadSnapshotRow> {
        let net = self.network();
        let Ok(c) = self.cell() else {
            return Vec::new();
        };
        let taken_at_ms = now_ms();
        let slot = c.bs.slot();
        c.estimates
            .iter()
            .enumerate()
            .map(|(i, e)| RoadSnapshotRow {
                taken_at_ms,
                slot,
                link: crate::api::convert::link_name(net, crate::model::LinkId(i as u32)),
                flow: e.flow,
                capacity: e.capacity,
                travel_time_s: e.travel_time_s,
                aoi_slots: e.aoi_sum_slots,
            })
            .collect()
    }

    /// Ends every open trip with `Shutdown`, records the policy as unloaded, closes the
    /// writer and waits for it to flush (returns what it wrote).
    pub(super) async fn flush_store(&self) -> Option<WriterStats> {
        let p = self.0.persist.get()?;
        let ended_at_ms = now_ms();
        let slot = self.slot().unwrap_or(0);
        let open: Vec<TripEnd> = self
            .0
            .vehicles
            .iter()
            .map(|e| self.trip_end(&e, TripOutcome::Shutdown, slot, ended_at_ms))
            .collect();
        for t in open {
            p.writer.record(Write::TripEnded(t)).await;
        }
        let name = self.policy_info().name;
        p.writer
            .record(Write::PolicyUnloaded {
                name,
                unloaded_at_ms: ended_at_ms,
            })
            .await;
        p.writer.clone().close();
        let task = p.task.lock().ok()?.take()?;
        match task.await {
            Ok(Ok(stats)) => {
                tracing::info!(written = ?stats.written, dropped = ?stats.dropped, "database flushed");
                Some(stats)
            }
            Ok(Err(e)) => {
                tracing::error!(error = %e, "database writer lost accepted data");
                None
            }
            Err(e) => {
                tracing::error!(error = %e, "database writer panicked");
                None
            }
        }
    }

    /// The trip-end row of an attachment leaving the cell at `slot`.
    pub(super) fn trip_end(
        &self,
        e: &super::state::VehicleEntry,
        outcome: TripOutcome,
        slot: u64,
        ended_at_ms: i64,
    ) -> TripEnd {
        let slot_s = self.config().slot_ms / 1000.0;
        TripEnd {
            session_id: e.session.clone(),
            ended_at_ms,
            outcome,
            travel_time_s: (outcome == TripOutcome::Arrived)
                .then(|| slot.saturating_sub(e.attached_slot) as f64 * slot_s),
            hops: e.hops,
        }
    }
}

/// Records a snapshot of every link each `every`, until the cell closes.
pub async fn snapshots(cell: CellHandle, every: Duration) {
    let mut closing = cell.closing();
    let mut tick = tokio::time::interval(every);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    tick.tick().await;
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            _ = closing.wait_for(|c| *c) => return,
        }
        let rows = cell.snapshot_rows();
        if !rows.is_empty() {
            cell.record(Write::Snapshot(rows)).await;
        }
    }
}
