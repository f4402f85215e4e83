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
//! The durability rule (docs/PERSISTENCE.md, `crate::server::durability`): a call takes room
//! in the cell's bounded durable queue without waiting, before it changes the cell; this task
//! waits for room in the writer's queue (so a slow database fills the cell's queue, where
//! calls are shed, never held); events that found the cell's queue full are counted lost here;
//! snapshots are dropped and counted. Under `--durability commit` an event may carry a commit
//! acknowledgement, handed on to the writer. At open, before anything is written, what a
//! crash left open is reconciled (`Store::reconcile`). On graceful shutdown the cell ends the
//! trips still open, closes its durable queue, and this task hands everything to the writer,
//! closes it and waits for it to flush.

use super::cell::{CellEvent, CellHandle, Durable};
use super::durability::Durability;
use super::shutdown::{Done, Listener};
use super::ServerError;
use crate::api::convert::link_name;
use crate::store::{
    DecisionRow, HandoverRow, RetryPolicy, RoadSnapshotRow, Store, StoreWriter, TripEnd, TripStart,
    Write, WriteKind, Writer, WriterStats,
};
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::mpsc;
use tokio::task::JoinHandle;

/// The open store, and the task that keeps the cell's events in it.
pub struct Persist {
    pub store: Store,
    pub writer: Writer,
    pub task: JoinHandle<Option<WriterStats>>,
}

/// Opens and migrates the database at `url`, starts its writer and subscribes to the cell.
pub async fn open(cell: &CellHandle, url: &str, done: Done) -> Result<Persist, ServerError> {
    let shown = crate::store::redact_url(url);
    let durability = cell.config().durability.clone();
    let commit = durability.mode == Durability::Commit;
    let db_err = |e| ServerError::Config(format!("database: {e}"));
    // One cell of a city writes and reconciles its own rows of a database the city may share.
    let own = cell.cluster().map_or(0, |c| c.config().cell);
    let store = Store::open_with(url, commit)
        .await
        .map_err(db_err)?
        .for_cell(own);
    let applied = store.migrate().await.map_err(db_err)?;
    let resumable = !durability.resume_window.is_zero();
    reconcile(&store, cell, resumable).await?;
    let open = if resumable {
        store.open_trips().await.map_err(db_err)?
    } else {
        Vec::new()
    };
    tracing::info!(database = %shown, migrations_applied = applied.len(), %durability.mode, "database ready");
    let mut cfg = cell.config().writer.clone();
    // The cell's durable queue is where records wait (and where calls are admitted or shed);
    // the writer's own queue is only a hand-off of about one batch.
    cfg.capacity = cfg.capacity.min(cfg.max_batch.max(1));
    if commit {
        // Group commit: a transaction starts as soon as the previous one is done, with every
        // write that came meanwhile; waiting for more would only delay the answers.
        cfg.flush_interval = Duration::ZERO;
    }
    let retry = RetryPolicy {
        drain_timeout: durability.drain_timeout,
        ..RetryPolicy::default()
    };
    let (writer, writer_task) =
        StoreWriter::spawn_with_retry(store.clone(), cfg, retry, cell.metrics().registry());
    let counter = writer.clone();
    let lost: super::cell::OnLost = Arc::new(move |e: &CellEvent| {
        for (kind, rows) in kinds_of(e) {
            counter.count_lost(kind, rows);
        }
    });
    let events = cell
        .subscribe_durable(durability.queue, lost)
        .ok_or_else(|| ServerError::Config("the cell already has a database".into()))?;
    if !open.is_empty() {
        let n = cell.suspend(open);
        tracing::info!(
            suspended = n,
            window = ?durability.resume_window,
            "trips the last run left open may be resumed by their vehicles"
        );
    }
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

/// Closes what a crash left open, before anything is written (sparing the trips their
/// vehicles may resume); counted and logged.
async fn reconcile(store: &Store, cell: &CellHandle, resumable: bool) -> Result<(), ServerError> {
    let r = store
        .reconcile_sparing(resumable)
        .await
        .map_err(|e| ServerError::Config(format!("database: reconciliation: {e}")))?;
    let m = &cell.metrics().reconciled;
    m.with_label_values(&["trip"]).inc_by(r.trips);
    m.with_label_values(&["policy_version"])
        .inc_by(r.policy_versions);
    if r.is_empty() {
        tracing::info!("database reconciled: nothing was left open");
    } else {
        tracing::warn!(
            trips_interrupted = r.trips,
            policy_versions_closed = r.policy_versions,
            "database reconciled: the last run stopped without recording these ends (a crash?)"
        );
    }
    Ok(())
}

/// The writes (kind, rows) a durable event makes: what is lost when it is not kept.
fn kinds_of(e: &CellEvent) -> Vec<(WriteKind, u64)> {
    match e {
        CellEvent::TripStarted(_) => vec![(WriteKind::TripStarted, 1)],
        CellEvent::TripEnded(_) => vec![(WriteKind::TripEnded, 1)],
        CellEvent::HopDecided(_) => vec![(WriteKind::Decision, 1)],
        CellEvent::PolicyLoaded(_) => vec![(WriteKind::PolicyLoaded, 1)],
        CellEvent::PolicySwapped { .. } => {
            vec![(WriteKind::PolicyUnloaded, 1), (WriteKind::PolicyLoaded, 1)]
        }
        CellEvent::HandedOut(_) | CellEvent::HandedIn(_) => vec![(WriteKind::Handover, 1)],
        _ => Vec::new(),
    }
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
            token_sha256: Some(t.token.to_hex()),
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
        CellEvent::HandedOut(h) => Write::Handover(HandoverRow::Out {
            session_id: h.session.to_string(),
            vehicle_id: h.vehicle.to_string(),
            to_cell: h.to,
            left_at_ms: h.at_ms,
            hops: h.hops,
        }),
        CellEvent::HandedIn(h) => Write::Handover(HandoverRow::In {
            trip: TripStart {
                session_id: h.session.to_string(),
                vehicle_id: h.vehicle.to_string(),
                origin: name(h.origin),
                destination: name(h.destination),
                attached_at_ms: h.attached_at_ms,
                token_sha256: Some(h.token.to_hex()),
            },
            hops: h.hops,
            dead_cell: h.rehomed.then_some((h.from, h.at_ms)),
        }),
        // A swap is two rows (`keep` writes them); reports and slots are not kept.
        CellEvent::PolicySwapped { .. }
        | CellEvent::TripResumed { .. }
        | CellEvent::ReportAccepted { .. }
        | CellEvent::ReportRefused { .. }
        | CellEvent::CallRefused { .. }
        | CellEvent::HandoverFailed { .. }
        | CellEvent::RoadSlowed(_)
        | CellEvent::RoadCleared(_)
        | CellEvent::SlotEnded(_) => return None,
    })
}

/// Hands every durable event to the writer (waiting for room), until the cell closes its
/// queue; then closes the writer and waits for it to flush what it accepted.
async fn keep(
    cell: CellHandle,
    mut events: mpsc::Receiver<Durable>,
    writer: Writer,
    writer_task: JoinHandle<Result<WriterStats, crate::store::StoreError>>,
    _done: Done,
) -> Option<WriterStats> {
    while let Some(Durable { event, ack }) = events.recv().await {
        if let CellEvent::PolicySwapped { old, at_ms, new } = event {
            writer
                .record(Write::PolicyUnloaded {
                    name: old,
                    unloaded_at_ms: at_ms,
                })
                .await;
            writer.record_acked(Write::PolicyLoaded(new), ack).await;
        } else if let Some(w) = write_of(&cell, event) {
            writer.record_acked(w, ack).await;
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

/// One snapshot row per link from the slot's estimates (one cell of a city: per link it
/// serves; the others' are their owners' to record).
fn snapshot_rows(cell: &CellHandle) -> Vec<RoadSnapshotRow> {
    let net = cell.network();
    let Ok((slot, est)) = cell.slot_estimates() else {
        return Vec::new();
    };
    let taken_at_ms = crate::api::now_ms();
    let mine = |i: usize| {
        cell.cluster().is_none_or(|c| {
            c.config().plan.owner(crate::model::LinkId::from_index(i)) == c.config().cell
        })
    };
    est.iter()
        .enumerate()
        .filter(|(i, _)| mine(*i))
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

/// Deletes rows older than their table's retention, a minute after the start (or after one
/// interval, if shorter) and every interval after, until shutdown; off the hot path (its own
/// task, chunked deletes). A failed pass is logged and tried again at the next.
pub async fn retention(
    store: Store,
    cell: CellHandle,
    r: crate::store::Retention,
    mut stop: Listener,
) {
    if r.is_off() {
        return;
    }
    let first = r.interval.min(Duration::from_secs(60));
    let mut next = tokio::time::Instant::now() + first;
    loop {
        tokio::select! {
            () = tokio::time::sleep_until(next) => {}
            () = stop.recv() => return,
        }
        next = tokio::time::Instant::now() + r.interval;
        let t = std::time::Instant::now();
        match store.prune(&r, crate::api::now_ms()).await {
            Ok(p) => {
                let m = &cell.metrics().pruned;
                m.with_label_values(&["route_decisions"])
                    .inc_by(p.route_decisions);
                m.with_label_values(&["road_snapshots"])
                    .inc_by(p.road_snapshots);
                m.with_label_values(&["trips"]).inc_by(p.trips);
                m.with_label_values(&["trip_segments"])
                    .inc_by(p.trip_segments);
                m.with_label_values(&["policy_versions"])
                    .inc_by(p.policy_versions);
                tracing::info!(pruned = ?p, took = ?t.elapsed(), "retention pass");
            }
            Err(e) => tracing::warn!(error = %e, "retention pass failed; trying again at the next"),
        }
    }
}
