//! Admission: how many vehicles the cell takes, and how fast one peer may attach them.
//!
//! Three limits keep one client from crowding out the others ([`Limits`], docs/SECURITY.md):
//! a cap on the vehicles attached to the cell, a cap on those attached from one peer address,
//! and a per-peer token bucket on attaches (so a peer cannot churn attach/detach). Past any of
//! them an attach is refused before it changes anything (`RESOURCE_EXHAUSTED`, counted by
//! reason in `agdrp_calls_refused_total`). Memory is bounded: peers with nothing attached and
//! a full bucket carry no information and are forgotten first.

use std::collections::HashMap;
use std::net::IpAddr;
use std::sync::Mutex;
use std::time::Instant;

/// The admission limits (from `ServerConfig`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// Vehicles attached to the cell at most.
    pub max_vehicles: usize,
    /// Vehicles attached from one peer address at most.
    pub max_per_peer: usize,
    /// Attaches per second one peer earns (its bucket holds `max_per_peer`).
    pub attach_rate_per_s: f64,
}

/// Why an attach was not admitted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Refusal {
    CellFull,
    PeerFull,
    PeerRate,
}

impl Refusal {
    /// The `reason` label and the words of the refusal.
    pub fn label(self) -> &'static str {
        match self {
            Refusal::CellFull => "cell_full",
            Refusal::PeerFull => "peer_full",
            Refusal::PeerRate => "peer_attach_rate",
        }
    }
}

/// Peers tracked at most (each is a few dozen bytes).
const MAX_PEERS: usize = 65_536;

#[derive(Clone, Copy, Debug)]
struct Peer {
    attached: usize,
    tokens: f64,
    at: Instant,
}

/// The books: vehicles admitted in all, and per peer.
#[derive(Debug, Default)]
pub struct Admission {
    books: Mutex<Books>,
}

#[derive(Debug, Default)]
struct Books {
    total: usize,
    peers: HashMap<IpAddr, Peer>,
}

impl Admission {
    /// Admits one attach from `peer`, or says why not; an admitted attach counts against the
    /// cell and the peer until [`Admission::release`].
    pub fn admit(&self, lim: &Limits, peer: Option<IpAddr>, now: Instant) -> Result<(), Refusal> {
        let mut books = self.books.lock().unwrap_or_else(|p| p.into_inner());
        if books.total >= lim.max_vehicles {
            return Err(Refusal::CellFull);
        }
        let Some(ip) = peer else {
            books.total += 1;
            return Ok(());
        };
        let peers = &mut books.peers;
        let burst = lim.max_per_peer as f64;
        if peers.len() >= MAX_PEERS && !peers.contains_key(&ip) {
            peers.retain(|_, p| p.attached > 0 || refill(p, lim, now) < burst);
            if peers.len() >= MAX_PEERS {
                return Err(Refusal::PeerRate);
            }
        }
        let p = peers.entry(ip).or_insert(Peer {
            attached: 0,
            tokens: burst,
            at: now,
        });
        p.tokens = refill(p, lim, now);
        p.at = now;
        if p.attached >= lim.max_per_peer {
            return Err(Refusal::PeerFull);
        }
        if p.tokens < 1.0 {
            return Err(Refusal::PeerRate);
        }
        p.tokens -= 1.0;
        p.attached += 1;
        books.total += 1;
        Ok(())
    }

    /// One vehicle admitted from `peer` has left.
    pub fn release(&self, peer: Option<IpAddr>) {
        let mut books = self.books.lock().unwrap_or_else(|p| p.into_inner());
        books.total = books.total.saturating_sub(1);
        if let Some(p) = peer.and_then(|ip| books.peers.get_mut(&ip)) {
            p.attached = p.attached.saturating_sub(1);
        }
    }
}

/// `p`'s bucket at `now`.
fn refill(p: &Peer, lim: &Limits, now: Instant) -> f64 {
    let dt = now.saturating_duration_since(p.at).as_secs_f64();
    (p.tokens + dt * lim.attach_rate_per_s).min(lim.max_per_peer as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    const LIM: Limits = Limits {
        max_vehicles: 10,
        max_per_peer: 3,
        attach_rate_per_s: 1.0,
    };

    fn ip(n: u8) -> Option<IpAddr> {
        Some(IpAddr::from([127, 0, 0, n]))
    }

    #[test]
    fn the_cell_cap_holds_for_every_peer_and_for_callers_without_an_address() {
        let a = Admission::default();
        let t = Instant::now();
        for i in 0..10 {
            assert_eq!(
                a.admit(&LIM, ip(i % 3 + 1).filter(|_| i % 2 == 0), t),
                Ok(()),
                "{i}"
            );
        }
        assert_eq!(a.admit(&LIM, None, t), Err(Refusal::CellFull));
        assert_eq!(a.admit(&LIM, ip(9), t), Err(Refusal::CellFull));
        a.release(None);
        assert_eq!(a.admit(&LIM, None, t), Ok(()));
    }

    #[test]
    fn a_peer_gets_its_cap_then_is_refused_until_one_of_its_vehicles_leaves() {
        let a = Admission::default();
        let t = Instant::now();
        for _ in 0..3 {
            assert_eq!(a.admit(&LIM, ip(1), t), Ok(()));
        }
        assert_eq!(a.admit(&LIM, ip(1), t), Err(Refusal::PeerFull));
        assert_eq!(
            a.admit(&LIM, ip(2), t),
            Ok(()),
            "another peer is not affected"
        );
        a.release(ip(1));
        // Room again, but the bucket is empty until it refills.
        assert_eq!(a.admit(&LIM, ip(1), t), Err(Refusal::PeerRate));
        let later = t + Duration::from_millis(1100);
        assert_eq!(a.admit(&LIM, ip(1), later), Ok(()));
    }

    #[test]
    fn churning_attach_and_detach_is_held_to_the_attach_rate() {
        let a = Admission::default();
        let t = Instant::now();
        let mut admitted = 0;
        for i in 0..100u64 {
            let now = t + Duration::from_millis(100 * i);
            if a.admit(&LIM, ip(7), now).is_ok() {
                admitted += 1;
                a.release(ip(7));
            }
        }
        // The burst (3) plus 1 per second over 9.9 s.
        assert!((11..=13).contains(&admitted), "{admitted} admitted");
    }
}
