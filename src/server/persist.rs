//! What the server keeps in the database: the cell's durable events, and periodic snapshots.
//!
//! With `--database URL` the server opens the store and applies the migrations before it
//! serves (a bad, read-only or missing path is a start-up error), starts the store's batching
//! writer, and subscribes to the cell's durable events (`server::cell::events`):
//! - a trip start on every attach, and its end on arrival, detach, silence, or shutdown (the
//!   realised travel time is the model time from the attach slot to the arrival slot);
//! - every next-hop decision (policy, fallback, the BS's estimates, latency);
//! - every policy loaded and unloaded;
//!
//! and every `snapshot_interval` records one row per link (F̂, Ĉ, T̂, AoI) from the slot's
//! estimates. The gRPC layer decides nothing about what is recorded.
//!
//! The durability rule is the writer's (docs/PERSISTENCE.md): trips, decisions and policies
//! back-pressure — a call waits for room in the cell's durable queue before it changes the
//! cell, and this task waits for room in the writer's — while snapshots are dropped and
//! counted. On graceful shutdown the cell ends the trips still open, closes its durable queue,
//! and this task hands everything to the writer, closes it and waits for it to flush.

use super::cell::{CellEvent, CellHandle};
use super::shutdown::{Done, Listener};
use super::ServerError;
use crate::api::convert::link_name;
use crate::store::{
    DecisionRow, RoadSnapshotRow, Store, StoreWriter, TripEnd, TripStart, Write, Writer,
    WriterStats,
};
use std::time::Duration;
use tokio::sync::mpsc;
use tokio::task::JoinHandle;

/// Durable events the cell's queue holds before calls wait.
pub const DURABLE_QUEUE: usize = 1024;

/// The open store, and the task that keeps the cell's events in it.
pub struct Persist {
    pub store: Store,
    pub writer: Writer,
    pub task: JoinHandle<Option<WriterStats>>,
}

/// Opens and migrates the database at `url`, starts its writer and subscribes to the cell.
pub async fn open(cell: &CellHandle, url: &str, done: Done) -> Result<Persist, ServerError> {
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
    let (writer, writer_task) = StoreWriter::spawn(store.clone(), cfg, cell.metrics().registry());
    let events = cell
        .subscribe_durable(DURABLE_QUEUE)
        .ok_or_else(|| ServerError::Config("the cell already has a database".into()))?;
    let task = tokio::spawn(keep(
        cell.clone(),
        events,
        writer.clone(),
        writer_task,
        done,
    ));
    Ok(Persist {
        store,
        writer,
        task,
    })
}

/// The row `e` makes, if it makes one.
fn write_of(cell: &CellHandle, e: CellEvent) -> Option<Write> {
    let net = cell.network();
    let name = |m: crate::model::IntersectionId| net.intersection(m).name.clone();
    Some(match e {
        CellEvent::TripStarted(t) => Write::TripStarted(TripStart {
            session_id: t.session.to_string(),
            vehicle_id: t.vehicle.to_string(),
            origin: name(t.origin),
            destination: name(t.destination),
            attached_at_ms: t.at_ms,
        }),
        CellEvent::TripEnded(t) => Write::TripEnded(TripEnd {
            session_id: t.session.to_string(),
            ended_at_ms: t.at_ms,
            outcome: t.outcome,
            travel_time_s: t.travel_time_s,
            hops: t.hops,
        }),
        CellEvent::HopDecided(h) => Write::Decision(DecisionRow {
            session_id: h.session.to_string(),
            vehicle_id: h.vehicle.to_string(),
            slot: h.slot,
            decided_at_ms: h.at_ms,
            intersection: name(h.at),
            link: link_name(net, h.link),
            estimated_link_s: h.estimated_link_s,
            estimated_remaining_s: h.estimated_remaining_s,
            uncertainty_s: h.uncertainty_s,
            policy: h.policy,
            latency_us: h.latency_us,
            fallback: h.fallback.is_some(),
        }),
        CellEvent::PolicyLoaded(v) => Write::PolicyLoaded(v),
        // A swap is two rows (`keep` writes them); reports and slots are not kept.
        CellEvent::PolicySwapped { .. }
        | CellEvent::ReportAccepted { .. }
        | CellEvent::ReportRefused { .. }
        | CellEvent::CallRefused { .. }
        | CellEvent::SlotEnded(_) => return None,
    })
}

/// Hands every durable event to the writer (waiting for room), until the cell closes its
/// queue; then closes the writer and waits for it to flush what it accepted.
async fn keep(
    cell: CellHandle,
    mut events: mpsc::Receiver<CellEvent>,
    writer: Writer,
    writer_task: JoinHandle<Result<WriterStats, crate::store::StoreError>>,
    _done: Done,
) -> Option<WriterStats> {
    while let Some(e) = events.recv().await {
        if let CellEvent::PolicySwapped { old, at_ms, new } = e {
            writer
                .record(Write::PolicyUnloaded {
                    name: old,
                    unloaded_at_ms: at_ms,
                })
                .await;
            writer.record(Write::PolicyLoaded(new)).await;
        } else if let Some(w) = write_of(&cell, e) {
            writer.record(w).await;
        }
    }
    // The cell is done: the policy in use stops with it.
    let name = cell.policy_info().name;
    writer
        .record(Write::PolicyUnloaded {
            name,
            unloaded_at_ms: crate::api::now_ms(),
        })
        .await;
    drop(cell);
    writer.close();
    match writer_task.await {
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

/// One snapshot row per link from the slot's estimates.
fn snapshot_rows(cell: &CellHandle) -> Vec<RoadSnapshotRow> {
    let net = cell.network();
    let Ok((slot, est)) = cell.slot_estimates() else {
        return Vec::new();
    };
    let taken_at_ms = crate::api::now_ms();
    est.iter()
        .enumerate()
        .map(|(i, e)| RoadSnapshotRow {
            taken_at_ms,
            slot,
            link: link_name(net, crate::model::LinkId::from_index(i)),
            flow: e.flow,
            capacity: e.capacity,
            travel_time_s: e.travel_time_s,
            aoi_slots: e.aoi_sum_slots,
        })
        .collect()
}

/// Records a snapshot of every link each `every`, until shutdown.
pub async fn snapshots(cell: CellHandle, writer: Writer, every: Duration, mut stop: Listener) {
    let mut tick = tokio::time::interval(every);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    tick.tick().await;
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            () = stop.recv() => return,
        }
        let rows = snapshot_rows(&cell);
        if !rows.is_empty() {
            writer.record(Write::Snapshot(rows)).await;
        }
    }
}
