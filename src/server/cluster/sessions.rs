//! Who serves a vehicle: its session record in the city's `{name}_sessions` bucket.
//!
//! A handover (docs/CLUSTER.md "Handover") moves a vehicle's session between cells by
//! compare-and-swap on one key, `veh-{hex of the vehicle id}`: the source writes the record
//! `handing` to the target, the target takes it (`owned` by itself) with the revision it read,
//! and a source whose handover timed out takes it back the same way. JetStream accepts one of
//! two writes made on the same revision and refuses the other, so two cells can never both
//! believe they won: that is the whole of "a vehicle is never served by two cells". The record
//! carries what the target needs to go on with the trip (origin, destination, time driven,
//! hops, AoI) and the SHA-256 digests of the vehicle's session token and of the one-time
//! handover token — never a token itself.
//!
//! A record left behind by an ended trip is harmless: the next handover of that vehicle finds
//! another session in it and overwrites it (by its revision); the bucket's max age clears it.

use crate::server::identity::TokenDigest;
use async_nats::jetstream::kv::{Operation, Store};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use thiserror::Error;

/// Whether a session record is being handed over or held.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SessionState {
    /// `owner` serves the vehicle.
    Owned,
    /// `from` has redirected the vehicle to `owner`, which has not taken it yet.
    Handing,
}

/// One vehicle's session as the city knows it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SessionRecord {
    pub vehicle: String,
    pub session: String,
    /// Intersection names, as in the network.
    pub origin: String,
    pub destination: String,
    /// When the trip began (ms since the Unix epoch), on the cell it attached to.
    pub attached_at_ms: i64,
    /// Slots of the trip driven up to the redirect (its travel time goes on from there).
    pub driven_slots: u64,
    /// Next hops answered on the trip.
    pub hops: u32,
    /// The vehicle's AoI (slots) at the redirect: the target goes on ageing it.
    pub aoi_slots: u64,
    /// SHA-256 (hex) of the vehicle's session token.
    pub token_sha256: String,
    /// SHA-256 (hex) of the open handover's one-time token (None once taken or taken back).
    pub handover_sha256: Option<String>,
    pub state: SessionState,
    /// The cell that serves it (`owned`) or is to take it (`handing`).
    pub owner: u32,
    /// The cell that redirected it (`handing`), or last handed it over.
    pub from: u32,
    /// When the redirect was sent (ms since the Unix epoch): the handover's latency counts from
    /// here.
    pub redirected_at_ms: i64,
}

impl SessionRecord {
    /// Whether `token` is the vehicle's session token.
    pub fn token_matches(&self, token: &TokenDigest) -> bool {
        TokenDigest::from_hex(&self.token_sha256).is_some_and(|d| d.matches(token))
    }

    /// Whether `token` is the open handover's token.
    pub fn handover_matches(&self, token: &TokenDigest) -> bool {
        self.handover_sha256
            .as_deref()
            .and_then(TokenDigest::from_hex)
            .is_some_and(|d| d.matches(token))
    }
}

/// Why a session record could not be read or written.
#[derive(Debug, Error)]
pub enum SessionError {
    #[error("sessions bucket: reading {key}")]
    Read {
        key: String,
        #[source]
        source: async_nats::jetstream::kv::EntryError,
    },
    #[error("sessions bucket: the record under {key} is not a session record")]
    Malformed {
        key: String,
        #[source]
        source: serde_json::Error,
    },
    #[error("sessions bucket: encoding a record")]
    Encode(#[source] serde_json::Error),
    /// Another write got there first (or the key exists): read it again.
    #[error("sessions bucket: {key} changed since revision {revision:?}")]
    Conflict { key: String, revision: Option<u64> },
    #[error("sessions bucket: writing {key}: {reason}")]
    Write { key: String, reason: String },
}

/// The record's key for vehicle `id` (hex, since a vehicle id may hold any printable text).
pub fn key(id: &str) -> String {
    let mut k = String::with_capacity(4 + 2 * id.len());
    k.push_str("veh-");
    for b in id.bytes() {
        let _ = write!(k, "{b:02x}");
    }
    k
}

/// The record of vehicle `id` and its revision, if there is one (a deleted key is none).
pub async fn load(store: &Store, id: &str) -> Result<Option<(SessionRecord, u64)>, SessionError> {
    let key = key(id);
    let entry = store
        .entry(key.clone())
        .await
        .map_err(|source| SessionError::Read {
            key: key.clone(),
            source,
        })?;
    let Some(e) = entry.filter(|e| e.operation == Operation::Put) else {
        return Ok(None);
    };
    let rec = serde_json::from_slice(&e.value)
        .map_err(|source| SessionError::Malformed { key, source })?;
    Ok(Some((rec, e.revision)))
}

/// Writes `rec` if the key is still at `revision` (None: if it has no record); returns the new
/// revision, or [`SessionError::Conflict`] when another write came first.
pub async fn swap(
    store: &Store,
    rec: &SessionRecord,
    revision: Option<u64>,
) -> Result<u64, SessionError> {
    let key = key(&rec.vehicle);
    let bytes: bytes::Bytes = serde_json::to_vec(rec)
        .map_err(SessionError::Encode)?
        .into();
    let conflict = || SessionError::Conflict {
        key: key.clone(),
        revision,
    };
    match revision {
        None => store.create(&key, bytes).await.map_err(|e| {
            use async_nats::jetstream::kv::CreateErrorKind as K;
            match e.kind() {
                K::AlreadyExists => conflict(),
                _ => SessionError::Write {
                    key: key.clone(),
                    reason: e.to_string(),
                },
            }
        }),
        Some(r) => store.update(&key, bytes, r).await.map_err(|e| {
            use async_nats::jetstream::kv::UpdateErrorKind as K;
            match e.kind() {
                K::WrongLastRevision => conflict(),
                _ => SessionError::Write {
                    key: key.clone(),
                    reason: e.to_string(),
                },
            }
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn a_key_is_the_vehicle_id_in_hex_so_any_id_makes_a_valid_nats_key() {
        assert_eq!(key("v-1"), "veh-762d31");
        assert_eq!(key("é /"), "veh-c3a9202f");
    }

    proptest! {
        #[test]
        fn every_key_uses_only_the_characters_nats_allows(id in "\\PC{1,64}") {
            let k = key(&id);
            prop_assert!(k.chars().all(|c| c.is_ascii_alphanumeric() || c == '-'));
        }

        #[test]
        fn a_record_that_is_not_json_of_a_session_is_refused(bytes in proptest::collection::vec(any::<u8>(), 0..64)) {
            // Whatever else lies under a key never reads as a record by accident.
            let r: Result<SessionRecord, _> = serde_json::from_slice(&bytes);
            prop_assert!(r.is_err());
        }
    }

    #[test]
    fn tokens_match_only_their_own_digests() {
        let t = TokenDigest::of("session");
        let h = TokenDigest::of("handover");
        let rec = SessionRecord {
            vehicle: "v".into(),
            session: "s".into(),
            origin: "a".into(),
            destination: "b".into(),
            attached_at_ms: 0,
            driven_slots: 0,
            hops: 0,
            aoi_slots: 0,
            token_sha256: t.to_hex(),
            handover_sha256: Some(h.to_hex()),
            state: SessionState::Handing,
            owner: 1,
            from: 0,
            redirected_at_ms: 0,
        };
        assert!(rec.token_matches(&t) && !rec.token_matches(&h));
        assert!(rec.handover_matches(&h) && !rec.handover_matches(&t));
        let taken = SessionRecord {
            handover_sha256: None,
            ..rec
        };
        assert!(!taken.handover_matches(&h));
    }
}
