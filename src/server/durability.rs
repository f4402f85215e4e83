//! When a vehicle's answer may be sent, relative to its record reaching the database.
//!
//! Two modes (`--durability`, docs/PERSISTENCE.md "The durability rule"):
//!
//! - **`queued`** (the default): a trip start or end, a decision or a policy version is
//!   *accepted* when the live cell has put it into its bounded durable queue — in memory, in
//!   front of the store writer — and the vehicle is answered at once: the database is never on
//!   its answer path. A crash loses what was queued and not yet committed: with a healthy
//!   database, what was accepted in the last flush interval (50 ms) and one batch's commit.
//! - **`commit`**: `Attach`, `Detach` and an arriving `NextHop`/`Report` (the calls that start
//!   or end a trip) are answered only after their row has committed — group commit, so every
//!   call that arrives while one transaction commits shares the next (PostgreSQL's
//!   `synchronous_commit`, etcd's "acknowledged means in the log"). SQLite then also syncs its
//!   log at each commit. A commit not done within `commit_timeout` is answered UNAVAILABLE
//!   (an attach is taken back first, so a retry finds the vehicle free). Decisions keep the
//!   `queued` rule.
//!
//! In both, a call that would start or end a trip while the durable queue is full is refused
//! with UNAVAILABLE before it changes anything (`agdrp_calls_refused_total{reason=
//! "store_behind"}`), and a decision that finds it full is answered and its row counted in
//! `agdrp_store_lost_total{kind="decision"}`.

use std::time::Duration;

/// When an answer may be sent (see the module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Durability {
    /// Answer once the record is queued in memory.
    #[default]
    Queued,
    /// Answer trip starts and ends once their rows have committed.
    Commit,
}

impl std::str::FromStr for Durability {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "queued" => Ok(Durability::Queued),
            "commit" => Ok(Durability::Commit),
            _ => Err(format!(
                "unknown durability {s:?} (expected queued or commit)"
            )),
        }
    }
}

impl std::fmt::Display for Durability {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Durability::Queued => "queued",
            Durability::Commit => "commit",
        })
    }
}

/// The durability mode and the bounds that go with it.
#[derive(Clone, Debug, PartialEq)]
pub struct DurabilityConfig {
    pub mode: Durability,
    /// Durable events the cell's queue holds (in front of the store writer's own queue): what
    /// a database outage can absorb before trip calls are shed and decisions counted lost.
    pub queue: usize,
    /// How long a `commit`-mode call waits for its row's commit.
    pub commit_timeout: Duration,
    /// After shutdown begins, how long the writer goes on trying an unavailable database
    /// before it counts what it holds as lost.
    pub drain_timeout: Duration,
    /// After a restart, how long a vehicle may `Resume` the trip the last run left open
    /// (zero: no resume; open trips are closed at the start and a shutdown ends the live ones
    /// as `shutdown`). Needs a database.
    pub resume_window: Duration,
}

impl Default for DurabilityConfig {
    fn default() -> Self {
        DurabilityConfig {
            mode: Durability::Queued,
            queue: 65_536,
            commit_timeout: Duration::from_secs(2),
            drain_timeout: Duration::from_secs(10),
            resume_window: Duration::from_secs(60),
        }
    }
}

impl DurabilityConfig {
    /// Checks the numbers.
    pub fn validate(&self) -> Result<(), super::ServerError> {
        if self.queue < 2 {
            return Err(super::ServerError::Config(format!(
                "--store-queue = {} is out of range (at least 2)",
                self.queue
            )));
        }
        if self.commit_timeout.is_zero() {
            return Err(super::ServerError::Config(
                "--commit-timeout-ms must be positive".into(),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durability_modes_parse_by_name_and_unknown_ones_are_named() {
        assert_eq!("queued".parse::<Durability>(), Ok(Durability::Queued));
        assert_eq!("commit".parse::<Durability>(), Ok(Durability::Commit));
        let e = "fsync".parse::<Durability>().unwrap_err();
        assert!(e.contains("fsync") && e.contains("commit"), "{e}");
        assert_eq!(Durability::Commit.to_string(), "commit");
    }
}
