//! The slot clock: one cell tick per `slot_ms / time_scale` of wall time.
//!
//! A tokio interval with [`MissedTickBehavior::Burst`]: a late tick is still run — every slot
//! happens, in order — and a slot whose tick starts more than one period late, or whose work
//! takes longer than a period, is counted in `agdrp_slot_overruns_total` (and logged at debug).
//! Silent vehicles are swept about once a second; vehicles that never used their grants, after
//! the slot that tells of them.
//!
//! The server runs it with [`spawn`], on an OS thread of its own with a one-thread runtime:
//! a flood of calls fills the request runtime's queues, not the clock's, and the kernel
//! schedules a thread that wakes once a slot ahead of busy workers (docs/OVERLOAD.md).

use super::cell::CellHandle;
use super::config::CellError;
use super::shutdown::Listener;
use std::time::{Duration, Instant};
use tokio::time::MissedTickBehavior;

/// Runs [`run`] on a thread named `agdrp-clock`; the receiver has its result (closed
/// without one if it panicked).
pub fn spawn(
    cell: CellHandle,
    stop: Listener,
) -> std::io::Result<tokio::sync::oneshot::Receiver<Result<(), CellError>>> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let (tx, rx) = tokio::sync::oneshot::channel();
    std::thread::Builder::new()
        .name("agdrp-clock".into())
        .spawn(move || {
            let r = rt.block_on(run(cell, stop));
            let _ = tx.send(r);
        })?;
    Ok(rx)
}

/// Runs until the shutdown signal (every slot it runs ends with the cell's `SlotEnded`).
pub async fn run(cell: CellHandle, mut stop: Listener) -> Result<(), CellError> {
    let period = cell.config().slot_period();
    let mut interval = tokio::time::interval(period);
    interval.set_missed_tick_behavior(MissedTickBehavior::Burst);
    let sweep_every = (Duration::from_secs(1).as_secs_f64() / period.as_secs_f64())
        .ceil()
        .max(1.0) as u64;
    let mut n: u64 = 0;
    loop {
        let deadline = tokio::select! {
            t = interval.tick() => t,
            () = stop.recv() => return Ok(()),
        };
        let begun = Instant::now();
        let slot = cell.tick()?;
        let late = begun.saturating_duration_since(deadline.into_std());
        let took = begun.elapsed();
        cell.metrics().slot_duration.observe(took.as_secs_f64());
        if late > period || took > period {
            cell.metrics().slot_overruns.inc();
            tracing::debug!(slot, ?late, ?took, "slot overran its budget");
        }
        n += 1;
        cell.sweep_unresponsive().await;
        if n % sweep_every == 0 {
            cell.sweep_silent(Instant::now()).await;
            cell.sweep_suspended(Instant::now());
        }
    }
}
