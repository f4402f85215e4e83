//! Start-up reconciliation: what a crash left open is closed, once, before the server serves.
//!
//! A trip's row is written at its start and completed at its end; a policy version's at its
//! load and its unload. A server killed between the two (SIGKILL, OOM, power) leaves rows
//! that would stay open forever: the next start closes them (docs/PERSISTENCE.md, "the
//! durability rule"):
//!
//! - an open trip ends as `interrupted`, at its last recorded sign of life — its newest
//!   recorded decision, or its attach when it has none (the crash's own moment is unknown;
//!   this is when the database last knew the trip alive, never later than the truth);
//! - an open policy version is unloaded at the newest time anything was recorded.
//!
//! It runs in one transaction, so a crash during it leaves nothing half done, and a second run
//! finds nothing (it is idempotent). A server that lets vehicles resume their sessions after a
//! restart spares the open trips that kept their token's digest ([`Store::open_trips`] lists
//! them); the cell closes those it is not asked to resume in time.

use super::{OpenTrip, Store, StoreError};
use serde::Serialize;

/// What a reconciliation closed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Reconciled {
    /// Trips closed as `interrupted`.
    pub trips: u64,
    /// Policy versions given an unload time.
    pub policy_versions: u64,
}

impl Reconciled {
    pub fn is_empty(&self) -> bool {
        self.trips == 0 && self.policy_versions == 0
    }
}

const CLOSE_TRIPS: &str = "UPDATE trips SET outcome = 'interrupted', \
     ended_at_ms = COALESCE((SELECT MAX(d.decided_at_ms) FROM route_decisions d \
                             WHERE d.session_id = trips.session_id), attached_at_ms) \
     WHERE ended_at_ms IS NULL AND cell = $1";

/// [`CLOSE_TRIPS`] for the trips that cannot be resumed (no token digest kept).
const CLOSE_UNRESUMABLE: &str = "UPDATE trips SET outcome = 'interrupted', \
     ended_at_ms = COALESCE((SELECT MAX(d.decided_at_ms) FROM route_decisions d \
                             WHERE d.session_id = trips.session_id), attached_at_ms) \
     WHERE ended_at_ms IS NULL AND token_sha256 IS NULL AND cell = $1";

/// An open trip's hops so far are its recorded decisions (the row's `hops` is written at the
/// trip's end).
const OPEN_TRIPS: &str = "SELECT session_id, vehicle_id, origin, destination, attached_at_ms, \
     (SELECT COUNT(*) FROM route_decisions d WHERE d.session_id = trips.session_id), \
     token_sha256 FROM trips WHERE ended_at_ms IS NULL AND token_sha256 IS NOT NULL \
     AND cell = $1 ORDER BY id";

/// The newest time the cell recorded anything (NULL in an empty database).
const LAST_SIGN_OF_LIFE: &str = "SELECT MAX(t) FROM ( \
     SELECT MAX(d.decided_at_ms) AS t FROM route_decisions d \
         JOIN trips s ON s.session_id = d.session_id WHERE s.cell = $1 \
     UNION ALL SELECT MAX(attached_at_ms) FROM trips WHERE cell = $1 \
     UNION ALL SELECT MAX(ended_at_ms) FROM trips WHERE cell = $1 \
     UNION ALL SELECT MAX(taken_at_ms) FROM road_snapshots WHERE cell = $1 \
     UNION ALL SELECT MAX(loaded_at_ms) FROM policy_versions WHERE cell = $1) AS times";

const CLOSE_POLICIES: &str = "UPDATE policy_versions SET unloaded_at_ms = \
     CASE WHEN loaded_at_ms > $1 THEN loaded_at_ms ELSE $1 END \
     WHERE unloaded_at_ms IS NULL AND cell = $2";

impl Store {
    /// Closes the trips and policy versions a crash left open (see the module docs); call it
    /// after [`Store::migrate`] and before anything is written.
    pub async fn reconcile(&self) -> Result<Reconciled, StoreError> {
        self.reconcile_sparing(false).await
    }

    /// [`Store::reconcile`]; with `resumable`, the open trips that kept their token's digest are
    /// left open, for their vehicles to resume.
    pub async fn reconcile_sparing(&self, resumable: bool) -> Result<Reconciled, StoreError> {
        let close_trips = if resumable {
            CLOSE_UNRESUMABLE
        } else {
            CLOSE_TRIPS
        };
        with_pool!(self, pool => {
            let mut tx = pool.begin().await.map_err(|e| self.err(e))?;
            let (last,): (Option<i64>,) = sqlx::query_as(LAST_SIGN_OF_LIFE)
                .bind(self.cell)
                .fetch_one(&mut *tx)
                .await
                .map_err(|e| self.err(e))?;
            let trips = sqlx::query(close_trips)
                .bind(self.cell)
                .execute(&mut *tx)
                .await
                .map_err(|e| self.err(e))?
                .rows_affected();
            let policy_versions = sqlx::query(CLOSE_POLICIES)
                .bind(last.unwrap_or(0))
                .bind(self.cell)
                .execute(&mut *tx)
                .await
                .map_err(|e| self.err(e))?
                .rows_affected();
            tx.commit().await.map_err(|e| self.err(e))?;
            Ok(Reconciled { trips, policy_versions })
        })
    }

    /// The open trips whose vehicles may resume them (their token's digest was kept), oldest
    /// first.
    pub async fn open_trips(&self) -> Result<Vec<OpenTrip>, StoreError> {
        type Row = (String, String, String, String, i64, i64, String);
        let rows: Vec<Row> =
            with_pool!(self, pool => sqlx::query_as(OPEN_TRIPS).bind(self.cell).fetch_all(pool).await)
                .map_err(|e| self.err(e))?;
        Ok(rows
            .into_iter()
            .map(|r| OpenTrip {
                session_id: r.0,
                vehicle_id: r.1,
                origin: r.2,
                destination: r.3,
                attached_at_ms: r.4,
                hops: u32::try_from(r.5).unwrap_or(0),
                token_sha256: r.6,
            })
            .collect())
    }
}
