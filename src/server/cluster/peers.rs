//! Which cells of the city are alive, as this cell last heard on the liveness bucket.
//!
//! Every cell puts a [`Heartbeat`] under its key in the liveness bucket each heartbeat
//! interval; the bucket's TTL (`max_age`) removes what is not renewed. NATS 2.9 tells a
//! watcher nothing when a key ages out, so liveness is judged here: a cell is alive while its
//! newest heartbeat is younger than the TTL (by this cell's monotonic clock, from when it was
//! heard), and dead at once when it deleted its key (a clean shutdown). The liveness watcher
//! owns a [`Peers`]; REST and the metrics read it.

use serde::{Deserialize, Serialize};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// What a cell says of itself each heartbeat (JSON in the liveness bucket).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Heartbeat {
    pub cell: u32,
    /// Where its vehicles reach it (`host:port`), as it was told to advertise.
    pub grpc: String,
    pub http: Option<String>,
    pub started_unix_ms: i64,
    pub slot: u64,
    pub vehicles: usize,
    /// Vehicles it handed in and out so far (its dashboard's handovers per second).
    #[serde(default)]
    pub handovers: u64,
}

/// One cell as this one knows it.
#[derive(Clone, Debug)]
pub struct PeerState {
    pub beat: Heartbeat,
    pub heard: Instant,
    /// It deleted its key (shut down cleanly).
    pub left: bool,
}

/// The liveness of every cell of the plan, by id.
#[derive(Debug)]
pub struct Peers {
    ttl: Duration,
    cells: Mutex<Vec<Option<PeerState>>>,
}

impl Peers {
    pub fn new(cells: usize, ttl: Duration) -> Self {
        Peers {
            ttl,
            cells: Mutex::new(vec![None; cells]),
        }
    }

    /// Records a heartbeat (ids outside the plan are ignored: another city's key).
    pub fn heard(&self, beat: Heartbeat, at: Instant) -> bool {
        let Ok(mut c) = self.cells.lock() else {
            return false;
        };
        match c.get_mut(beat.cell as usize) {
            Some(slot) => {
                *slot = Some(PeerState {
                    beat,
                    heard: at,
                    left: false,
                });
                true
            }
            None => false,
        }
    }

    /// Records that cell `id` deleted its key.
    pub fn left(&self, id: u32) {
        if let Ok(mut c) = self.cells.lock() {
            if let Some(Some(p)) = c.get_mut(id as usize) {
                p.left = true;
            }
        }
    }

    /// Whether cell `id` is alive at `now`.
    pub fn alive(&self, id: u32, now: Instant) -> bool {
        self.get(id).is_some_and(|p| is_alive(&p, self.ttl, now))
    }

    /// Cell `id`'s state, if it was ever heard.
    pub fn get(&self, id: u32) -> Option<PeerState> {
        self.cells.lock().ok()?.get(id as usize).cloned().flatten()
    }
}

fn is_alive(p: &PeerState, ttl: Duration, now: Instant) -> bool {
    !p.left && now.saturating_duration_since(p.heard) < ttl
}

#[cfg(test)]
mod tests {
    use super::*;

    fn beat(cell: u32) -> Heartbeat {
        Heartbeat {
            cell,
            grpc: "127.0.0.1:1".into(),
            http: None,
            started_unix_ms: 0,
            slot: 0,
            vehicles: 0,
            handovers: 0,
        }
    }

    #[test]
    fn a_cell_is_alive_until_its_heartbeat_is_older_than_the_ttl_or_it_leaves() {
        let p = Peers::new(3, Duration::from_secs(3));
        let t0 = Instant::now();
        assert!(!p.alive(1, t0), "never heard: not alive");
        assert!(p.heard(beat(1), t0));
        assert!(p.alive(1, t0 + Duration::from_secs(2)));
        assert!(!p.alive(1, t0 + Duration::from_secs(3)));
        p.heard(beat(2), t0);
        assert!(p.alive(1, t0) && p.alive(2, t0), "two cells alive");
        p.left(2);
        assert!(!p.alive(2, t0));
        assert!(!p.heard(beat(7), t0), "not a cell of this plan");
    }
}
