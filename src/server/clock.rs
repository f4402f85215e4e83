//! The slot clock: one cell tick per `slot_ms / time_scale` of wall time.
//!
//! A tokio interval with [`MissedTickBehavior::Burst`]: a late tick is still run — every slot
//! happens, in order — and a slot whose tick starts more than one period late, or whose work
//! takes longer than a period, is counted in `Counters::slot_overruns` (and logged at debug).
//! Silent vehicles are swept about once a second.

use super::config::CellError;
use super::state::CellHandle;
use std::sync::atomic::Ordering::Relaxed;
use std::time::{Duration, Instant};
use tokio::sync::{oneshot, watch};
use tokio::time::MissedTickBehavior;

/// Runs until `stop` turns true; reports the first tick on `started`.
pub async fn run(
    cell: CellHandle,
    mut stop: watch::Receiver<bool>,
    started: oneshot::Sender<()>,
) -> Result<(), CellError> {
    let period = cell.config().slot_period();
    let mut interval = tokio::time::interval(period);
    interval.set_missed_tick_behavior(MissedTickBehavior::Burst);
    let sweep_every = (Duration::from_secs(1).as_secs_f64() / period.as_secs_f64())
        .ceil()
        .max(1.0) as u64;
    let mut started = Some(started);
    let mut n: u64 = 0;
    loop {
        let deadline = tokio::select! {
            t = interval.tick() => t,
            r = stop.wait_for(|s| *s) => {
                let _ = r;
                return Ok(());
            }
        };
        let begun = Instant::now();
        let slot = cell.tick()?;
        let late = begun.saturating_duration_since(deadline.into_std());
        let took = begun.elapsed();
        cell.metrics().slot_duration.observe(took.as_secs_f64());
        if late > period || took > period {
            cell.counters().slot_overruns.fetch_add(1, Relaxed);
            cell.metrics().slot_overruns.inc();
            tracing::debug!(slot, ?late, ?took, "slot overran its budget");
        }
        if let Some(s) = started.take() {
            let _ = s.send(());
        }
        n += 1;
        if n % sweep_every == 0 {
            for trip in cell.sweep_silent(Instant::now()) {
                cell.record(crate::store::Write::TripEnded(trip)).await;
            }
        }
    }
}
