//! Reads for the REST API: paged, filtered listings of trips and decisions, policy versions,
//! the latest road snapshot and row counts.
//!
//! Listings are newest first and paged by a keyset cursor on `id`: a page holds the rows with
//! `id` below the cursor, so paging visits every row that existed when it began exactly once,
//! however many rows are written meanwhile (new rows have higher ids and are not visited). The
//! cursor travels as an opaque page token (URL-safe base64 of `LISTING:ID`), checked on the way
//! back in: a token that does not decode, or belongs to another listing, is
//! [`StoreError::BadPageToken`].

use super::{Counts, Trip, TripOutcome, TripQuery};
use super::{Decision, DecisionQuery, LoadedPolicy, Page, RoadSnapshot, Store, StoreError};
use base64::engine::general_purpose::URL_SAFE_NO_PAD;
use base64::Engine;

/// Rows per page when the query asks for 0.
pub const DEFAULT_PAGE_SIZE: u32 = 100;
/// The largest page a query may ask for.
pub const MAX_PAGE_SIZE: u32 = 1000;

const TRIP_COLUMNS: &str = "id, session_id, vehicle_id, origin, destination, attached_at_ms, \
     ended_at_ms, outcome, travel_time_s, hops";
const DECISION_COLUMNS: &str = "id, session_id, vehicle_id, slot, decided_at_ms, intersection, \
     link, estimated_link_s, estimated_remaining_s, uncertainty_s, policy, latency_us, fallback";

/// The token that resumes `listing` after the row `id`.
pub fn encode_page_token(listing: &str, id: i64) -> String {
    URL_SAFE_NO_PAD.encode(format!("{listing}:{id}"))
}

/// The id a token of `listing` resumes after.
pub fn decode_page_token(listing: &str, token: &str) -> Result<i64, StoreError> {
    let bad = |reason| StoreError::BadPageToken {
        token: token.chars().take(64).collect(),
        reason,
    };
    let bytes = URL_SAFE_NO_PAD
        .decode(token)
        .map_err(|_| bad("not a page token"))?;
    let text = String::from_utf8(bytes).map_err(|_| bad("not a page token"))?;
    let (kind, id) = text.split_once(':').ok_or(bad("not a page token"))?;
    if kind != listing {
        return Err(bad("it belongs to another listing"));
    }
    match id.parse::<i64>() {
        Ok(id) if id > 0 => Ok(id),
        _ => Err(bad("not a page token")),
    }
}

/// The checked page size and cursor of a query.
fn paging(
    listing: &str,
    page_size: u32,
    token: Option<&str>,
    since: Option<i64>,
    until: Option<i64>,
) -> Result<(i64, Option<i64>), StoreError> {
    let size = match page_size {
        0 => DEFAULT_PAGE_SIZE,
        n if n > MAX_PAGE_SIZE => {
            return Err(StoreError::InvalidArgument {
                field: "page_size",
                reason: format!("{n} is out of range (allowed: 1..={MAX_PAGE_SIZE})"),
            })
        }
        n => n,
    };
    if let (Some(s), Some(u)) = (since, until) {
        if u <= s {
            return Err(StoreError::InvalidArgument {
                field: "until_ms",
                reason: format!("{u} is not after since_ms = {s}"),
            });
        }
    }
    let after = token.map(|t| decode_page_token(listing, t)).transpose()?;
    Ok((i64::from(size), after))
}

/// Cuts the extra row a query fetched to learn whether there is a next page.
fn page<T>(listing: &str, mut rows: Vec<T>, size: i64, id: impl Fn(&T) -> i64) -> Page<T> {
    let more = rows.len() as i64 > size;
    rows.truncate(size as usize);
    let next_page_token = match rows.last() {
        Some(last) if more => Some(encode_page_token(listing, id(last))),
        _ => None,
    };
    Page {
        items: rows,
        next_page_token,
    }
}

/// Appends the common filters, cursor, order and limit of a listing.
macro_rules! push_filters {
    ($b:expr, $time:literal, $vehicle:expr, $since:expr, $until:expr, $after:expr, $size:expr) => {{
        $b.push(" WHERE 1 = 1");
        if let Some(v) = $vehicle {
            $b.push(" AND vehicle_id = ").push_bind(v.clone());
        }
        if let Some(s) = $since {
            $b.push(concat!(" AND ", $time, " >= ")).push_bind(s);
        }
        if let Some(u) = $until {
            $b.push(concat!(" AND ", $time, " < ")).push_bind(u);
        }
        if let Some(a) = $after {
            $b.push(" AND id < ").push_bind(a);
        }
        $b.push(" ORDER BY id DESC LIMIT ").push_bind($size + 1);
    }};
}

/// A `trips` row as the database returns it.
#[derive(sqlx::FromRow)]
struct TripRow {
    id: i64,
    session_id: String,
    vehicle_id: String,
    origin: String,
    destination: String,
    attached_at_ms: i64,
    ended_at_ms: Option<i64>,
    outcome: Option<String>,
    travel_time_s: Option<f64>,
    hops: i64,
}

impl TryFrom<TripRow> for Trip {
    type Error = sqlx::Error;

    fn try_from(r: TripRow) -> Result<Trip, sqlx::Error> {
        let outcome = r
            .outcome
            .map(|o| o.parse::<TripOutcome>())
            .transpose()
            .map_err(|e| sqlx::Error::Decode(e.into()))?;
        Ok(Trip {
            id: r.id,
            session_id: r.session_id,
            vehicle_id: r.vehicle_id,
            origin: r.origin,
            destination: r.destination,
            attached_at_ms: r.attached_at_ms,
            ended_at_ms: r.ended_at_ms,
            outcome,
            travel_time_s: r.travel_time_s,
            hops: u32::try_from(r.hops).map_err(|e| sqlx::Error::Decode(e.into()))?,
        })
    }
}

impl Store {
    /// Trips, newest first, filtered by vehicle and attach time.
    pub async fn trips(&self, q: &TripQuery) -> Result<Page<Trip>, StoreError> {
        let (size, after) = paging(
            "trips",
            q.page_size,
            q.page_token.as_deref(),
            q.since_ms,
            q.until_ms,
        )?;
        let rows: Vec<TripRow> = with_pool!(self, pool => {
            let mut b = sqlx::QueryBuilder::new(format!("SELECT {TRIP_COLUMNS} FROM trips"));
            push_filters!(b, "attached_at_ms", &q.vehicle_id, q.since_ms, q.until_ms, after, size);
            b.build_query_as().fetch_all(pool).await
        })
        .map_err(|e| self.err(e))?;
        let rows = rows
            .into_iter()
            .map(Trip::try_from)
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| self.err(e))?;
        Ok(page("trips", rows, size, |t| t.id))
    }

    /// The trip of one session, if recorded.
    pub async fn trip(&self, session_id: &str) -> Result<Option<Trip>, StoreError> {
        let sql = format!("SELECT {TRIP_COLUMNS} FROM trips WHERE session_id = $1");
        let row: Option<TripRow> = with_pool!(self, pool => {
            sqlx::query_as(&sql).bind(session_id).fetch_optional(pool).await
        })
        .map_err(|e| self.err(e))?;
        row.map(Trip::try_from).transpose().map_err(|e| self.err(e))
    }

    /// Route decisions, newest first, filtered by vehicle and decision time.
    pub async fn decisions(&self, q: &DecisionQuery) -> Result<Page<Decision>, StoreError> {
        let (size, after) = paging(
            "decisions",
            q.page_size,
            q.page_token.as_deref(),
            q.since_ms,
            q.until_ms,
        )?;
        let rows: Vec<Decision> = with_pool!(self, pool => {
            let mut b =
                sqlx::QueryBuilder::new(format!("SELECT {DECISION_COLUMNS} FROM route_decisions"));
            push_filters!(b, "decided_at_ms", &q.vehicle_id, q.since_ms, q.until_ms, after, size);
            b.build_query_as().fetch_all(pool).await
        })
        .map_err(|e| self.err(e))?;
        Ok(page("decisions", rows, size, |d| d.id))
    }

    /// Every policy version, newest first (one per load: a short table).
    pub async fn policy_versions(&self) -> Result<Vec<LoadedPolicy>, StoreError> {
        let sql = "SELECT id, name, algorithm, file_sha256, loaded_at_ms, unloaded_at_ms \
                   FROM policy_versions ORDER BY id DESC";
        with_pool!(self, pool => sqlx::query_as(sql).fetch_all(pool).await).map_err(|e| self.err(e))
    }

    /// The rows of the most recent road snapshot (empty if none), by link name.
    pub async fn latest_road_snapshot(&self) -> Result<Vec<RoadSnapshot>, StoreError> {
        let sql = "SELECT id, taken_at_ms, slot, link, flow, capacity, travel_time_s, aoi_slots \
                   FROM road_snapshots \
                   WHERE taken_at_ms = (SELECT MAX(taken_at_ms) FROM road_snapshots) \
                   ORDER BY link, id";
        with_pool!(self, pool => sqlx::query_as(sql).fetch_all(pool).await).map_err(|e| self.err(e))
    }

    /// Rows per table.
    pub async fn counts(&self) -> Result<Counts, StoreError> {
        let sql = "SELECT \
            (SELECT COUNT(*) FROM trips) AS trips, \
            (SELECT COUNT(*) FROM trips WHERE ended_at_ms IS NULL) AS open_trips, \
            (SELECT COUNT(*) FROM route_decisions) AS decisions, \
            (SELECT COUNT(*) FROM policy_versions) AS policy_versions, \
            (SELECT COUNT(*) FROM road_snapshots) AS road_snapshot_rows";
        let n: (i64, i64, i64, i64, i64) =
            with_pool!(self, pool => sqlx::query_as(sql).fetch_one(pool).await)
                .map_err(|e| self.err(e))?;
        let u = |v: i64| u64::try_from(v).unwrap_or(0);
        Ok(Counts {
            trips: u(n.0),
            open_trips: u(n.1),
            decisions: u(n.2),
            policy_versions: u(n.3),
            road_snapshot_rows: u(n.4),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn a_page_token_round_trips_and_a_foreign_one_is_refused() {
        let t = encode_page_token("trips", 42);
        assert_eq!(decode_page_token("trips", &t).unwrap(), 42);
        let e = decode_page_token("decisions", &t).unwrap_err().to_string();
        assert!(e.contains("another listing"), "{e}");
        for bad in ["", "!!", "42", &URL_SAFE_NO_PAD.encode("trips:-1")] {
            let e = decode_page_token("trips", bad).unwrap_err().to_string();
            assert!(
                e.contains("page_token") && e.contains("not a page token"),
                "{e}"
            );
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 1024, ..Default::default() })]

        #[test]
        fn every_cursor_of_every_listing_round_trips_through_its_token(
            listing in "[a-z_]{1,16}", id in 1i64..=i64::MAX,
        ) {
            let t = encode_page_token(&listing, id);
            prop_assert_eq!(decode_page_token(&listing, &t).ok(), Some(id));
            let other = format!("{listing}x");
            prop_assert!(decode_page_token(&other, &t).is_err());
        }

        #[test]
        fn any_text_is_refused_as_a_page_token_or_decodes_to_a_positive_cursor(
            t in prop_oneof![
                "[A-Za-z0-9_-]{0,40}",
                "(trips|decisions):-?[0-9]{0,20}".prop_map(|s| URL_SAFE_NO_PAD.encode(s)),
                any::<String>(),
            ],
        ) {
            match decode_page_token("trips", &t) {
                Ok(id) => {
                    prop_assert!(id > 0);
                    prop_assert_eq!(decode_page_token("trips", &encode_page_token("trips", id)).ok(), Some(id));
                }
                Err(e) => {
                    prop_assert!(matches!(e, StoreError::BadPageToken { .. }), "{e}");
                    prop_assert!(e.to_string().contains("page_token"), "{e}");
                }
            }
        }
    }

    #[test]
    fn a_page_size_beyond_the_maximum_names_the_field() {
        let e = paging("trips", MAX_PAGE_SIZE + 1, None, None, None).unwrap_err();
        assert!(e.to_string().starts_with("page_size:"), "{e}");
        assert_eq!(
            paging("trips", 0, None, None, None).unwrap(),
            (DEFAULT_PAGE_SIZE as i64, None)
        );
        let e = paging("trips", 1, None, Some(5), Some(5)).unwrap_err();
        assert!(e.to_string().starts_with("until_ms:"), "{e}");
    }
}
