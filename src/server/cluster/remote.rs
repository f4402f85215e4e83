//! The other cells' road estimates as this cell plans with them.
//!
//! The estimates watcher (`cluster::tasks`) is the one owner of what has arrived: it keeps
//! each cell's newest [`EstimateBatch`] and hands the cell a fresh snapshot through a
//! `tokio::sync::watch` channel; the cell reads it, without waiting, when it refreshes its
//! estimates each slot ([`RemoteFeed::overlay`]). Links the cell serves itself are never
//! overwritten; links of a cell never heard from keep this cell's own estimate.
//!
//! **A remote road's age** is its owner's AoI plus the time the batch took to arrive and has
//! waited since — `now − published` on the wall clock (cells' clocks must agree, as NTP
//! keeps them, to well under a slot). It is added to the link's mean AoI, and to its AoI sum
//! (eq. 2) once per vehicle on it, counting at least one: information about an empty road
//! ages too. A dead cell's batches stop, so its roads' age keeps growing and AoI-aware routes
//! trust them less and less (docs/CLUSTER.md).

use super::codec::EstimateBatch;
use crate::model::LinkEstimate;
use std::sync::Arc;
use tokio::sync::watch;

/// The newest batch of every cell, by cell id (`None`: nothing heard yet), and how late it
/// arrived (published → received, s).
#[derive(Clone, Debug, Default)]
pub struct RemoteRoads {
    pub by_cell: Vec<Option<Arc<EstimateBatch>>>,
    pub lag_s: Vec<Option<f64>>,
}

/// The cell's end of the estimates watcher.
#[derive(Clone, Debug)]
pub struct RemoteFeed {
    own: u32,
    rx: watch::Receiver<Arc<RemoteRoads>>,
}

impl RemoteFeed {
    pub fn new(own: u32, rx: watch::Receiver<Arc<RemoteRoads>>) -> Self {
        RemoteFeed { own, rx }
    }

    /// Writes every other cell's newest estimates over `est`, aged to `now_unix_ms`.
    pub fn overlay(&self, est: &mut [LinkEstimate], slot_s: f64, now_unix_ms: i64) {
        let roads = self.rx.borrow().clone();
        for batch in roads.by_cell.iter().flatten() {
            if batch.cell != self.own {
                overlay_batch(est, batch, slot_s, now_unix_ms);
            }
        }
    }
}

/// Writes one batch over `est` with its age added (see the module header).
pub fn overlay_batch(
    est: &mut [LinkEstimate],
    batch: &EstimateBatch,
    slot_s: f64,
    now_unix_ms: i64,
) {
    let lag_s = (now_unix_ms - batch.published_unix_ms).max(0) as f64 / 1000.0;
    let lag_slots = if slot_s > 0.0 { lag_s / slot_s } else { 0.0 };
    for (l, e) in &batch.links {
        if let Some(slot) = est.get_mut(l.index()) {
            *slot = LinkEstimate {
                aoi_sum_slots: e.aoi_sum_slots + e.flow.max(1.0) * lag_slots,
                mean_aoi_s: e.mean_aoi_s + lag_s,
                ..*e
            };
        }
    }
}

/// The current wall clock in ms since the Unix epoch.
pub fn unix_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::LinkId;

    fn est(flow: f64, aoi: f64) -> LinkEstimate {
        LinkEstimate {
            flow,
            capacity: 4.0,
            travel_time_s: 30.0,
            travel_time_std_s: 0.0,
            aoi_sum_slots: aoi,
            mean_aoi_s: 0.1,
        }
    }

    fn batch(cell: u32, at: i64, links: Vec<(LinkId, LinkEstimate)>) -> Arc<EstimateBatch> {
        Arc::new(EstimateBatch {
            cell,
            slot: 1,
            published_unix_ms: at,
            links,
        })
    }

    #[test]
    fn a_remote_road_ages_by_the_time_since_it_was_published_even_when_empty() {
        let mut mine = vec![est(0.0, 0.0); 4];
        let b = batch(
            1,
            1_000,
            vec![(LinkId(2), est(3.0, 6.0)), (LinkId(3), est(0.0, 0.0))],
        );
        overlay_batch(&mut mine, &b, 0.1, 1_500);
        assert_eq!(mine[2].flow, 3.0);
        assert!((mine[2].aoi_sum_slots - (6.0 + 3.0 * 5.0)).abs() < 1e-9);
        assert!((mine[2].mean_aoi_s - 0.6).abs() < 1e-9);
        assert!(
            (mine[3].aoi_sum_slots - 5.0).abs() < 1e-9,
            "an empty road ages once"
        );
        assert_eq!(mine[0], est(0.0, 0.0));
    }

    #[test]
    fn a_cell_never_overwrites_its_own_roads_with_what_the_bus_says() {
        let roads = RemoteRoads {
            by_cell: vec![
                Some(batch(0, 0, vec![(LinkId(0), est(9.0, 9.0))])),
                Some(batch(1, 0, vec![(LinkId(1), est(2.0, 2.0))])),
            ],
            lag_s: vec![None, None],
        };
        let (_tx, rx) = watch::channel(Arc::new(roads));
        let feed = RemoteFeed::new(0, rx);
        let mut mine = vec![est(0.0, 0.0); 2];
        feed.overlay(&mut mine, 0.1, 0);
        assert_eq!(mine[0], est(0.0, 0.0));
        assert_eq!(mine[1].flow, 2.0);
    }
}
