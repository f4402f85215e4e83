//! The per-peer backoff of the admin API: after repeated failed admin calls from one peer,
//! that peer's admin calls are refused for a while, and for longer each time.
//!
//! A peer is an IPv4 address, or an IPv6 /64 (one host is usually given a whole /64, so keying
//! by the full address would let it rotate addresses for free); an IPv4-mapped IPv6 address is
//! its IPv4 address. The policy ([`GuardConfig`], defaults in brackets):
//!
//! - the `max_failures`-th failure [5] in a row, each within `window` [60 s] of the peer's
//!   previous failure or the end of its last refusal, refuses the peer for `base_backoff` [1 s];
//!   each failure after that doubles the period, up to `max_backoff` [5 min];
//! - while refused, the peer's calls are not checked at all (no token is compared, so no guess
//!   is spent) and do not lengthen the period;
//! - a successful call forgets the peer; so does `window` without a failure after its last
//!   failure or refusal;
//! - at most `max_peers` [4096] peers are remembered: a new one first drops the forgotten ones,
//!   then, if still full, the peer whose last failure or refusal ended longest ago.
//!
//! [`Backoff`] is the state alone, with the time passed in (tests inject it); the admin gate
//! (`crate::server::admin_auth`) holds one behind a mutex for the gRPC and REST admin APIs.

use std::collections::HashMap;
use std::fmt;
use std::net::{IpAddr, Ipv6Addr, SocketAddr};
use std::time::{Duration, Instant};

/// When a peer is refused, and for how long.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GuardConfig {
    /// Failures in a row before the peer is refused.
    pub max_failures: u32,
    /// A failure this long after the previous one (or after the last refusal ended) starts a
    /// new count.
    pub window: Duration,
    /// The first refusal period; each further failure doubles it.
    pub base_backoff: Duration,
    /// The longest refusal period.
    pub max_backoff: Duration,
    /// Peers remembered at most.
    pub max_peers: usize,
}

impl Default for GuardConfig {
    fn default() -> Self {
        GuardConfig {
            max_failures: 5,
            window: Duration::from_secs(60),
            base_backoff: Duration::from_secs(1),
            max_backoff: Duration::from_secs(300),
            max_peers: 4096,
        }
    }
}

/// Who the backoff counts failures of: an IPv4 address, an IPv6 /64, or unknown.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum PeerKey {
    V4(std::net::Ipv4Addr),
    /// The /64 prefix (the rest of the address is zero).
    V6Prefix(Ipv6Addr),
    /// The transport gave no address (every such call shares one record).
    Unknown,
}

impl PeerKey {
    /// The key of a call from `addr`.
    pub fn of(addr: Option<SocketAddr>) -> Self {
        match addr.map(|a| a.ip()) {
            None => PeerKey::Unknown,
            Some(IpAddr::V4(v4)) => PeerKey::V4(v4),
            Some(IpAddr::V6(v6)) => match v6.to_ipv4_mapped() {
                Some(v4) => PeerKey::V4(v4),
                None => PeerKey::V6Prefix(Ipv6Addr::from(u128::from(v6) & (u128::MAX << 64))),
            },
        }
    }
}

impl fmt::Display for PeerKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PeerKey::V4(a) => write!(f, "{a}"),
            PeerKey::V6Prefix(a) => write!(f, "{a}/64"),
            PeerKey::Unknown => f.write_str("unknown"),
        }
    }
}

/// What one peer has done.
#[derive(Clone, Copy, Debug)]
struct Record {
    /// Failures in a row (saturating).
    failures: u32,
    last_failure: Instant,
    /// Refused until then.
    refused_until: Option<Instant>,
}

impl Record {
    /// The last failure, or the end of the last refusal if later.
    fn quiet_since(&self) -> Instant {
        self.refused_until
            .map_or(self.last_failure, |u| u.max(self.last_failure))
    }

    fn forgotten(&self, window: Duration, now: Instant) -> bool {
        now.saturating_duration_since(self.quiet_since()) >= window
    }
}

/// What a failure did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Failure {
    /// The peer's failures in a row, this one included.
    pub in_a_row: u32,
    /// The refusal this failure began, if it began one.
    pub refused_for: Option<Duration>,
}

/// The state of the backoff: one record per peer that failed recently.
#[derive(Debug)]
pub struct Backoff {
    cfg: GuardConfig,
    peers: HashMap<PeerKey, Record>,
}

impl Backoff {
    pub fn new(cfg: GuardConfig) -> Self {
        Backoff {
            cfg,
            peers: HashMap::new(),
        }
    }

    /// `Err(retry_after)` while `peer` is refused at `now`.
    pub fn check(&self, peer: PeerKey, now: Instant) -> Result<(), Duration> {
        match self.peers.get(&peer).and_then(|r| r.refused_until) {
            Some(until) if until > now => Err(until - now),
            _ => Ok(()),
        }
    }

    /// Counts a failed call of `peer` at `now`.
    pub fn failure(&mut self, peer: PeerKey, now: Instant) -> Failure {
        let (window, max_failures) = (self.cfg.window, self.cfg.max_failures.max(1));
        if !self.peers.contains_key(&peer) {
            self.make_room(now);
        }
        let fresh = Record {
            failures: 0,
            last_failure: now,
            refused_until: None,
        };
        let r = self.peers.entry(peer).or_insert(fresh);
        if r.forgotten(window, now) {
            *r = fresh;
        }
        r.failures = r.failures.saturating_add(1);
        r.last_failure = now;
        let refused_for = (r.failures >= max_failures).then(|| {
            let doublings = r.failures - max_failures;
            let d = 2u32
                .checked_pow(doublings)
                .and_then(|k| self.cfg.base_backoff.checked_mul(k))
                .map_or(self.cfg.max_backoff, |d| d.min(self.cfg.max_backoff));
            r.refused_until = Some(now + d);
            d
        });
        Failure {
            in_a_row: r.failures,
            refused_for,
        }
    }

    /// A successful call of `peer`: its failures are forgotten.
    pub fn success(&mut self, peer: PeerKey) {
        self.peers.remove(&peer);
    }

    /// Peers remembered now.
    pub fn len(&self) -> usize {
        self.peers.len()
    }

    pub fn is_empty(&self) -> bool {
        self.peers.is_empty()
    }

    /// Room for one more peer: drop the forgotten ones, then the one quiet for longest.
    fn make_room(&mut self, now: Instant) {
        let cap = self.cfg.max_peers.max(1);
        if self.peers.len() < cap {
            return;
        }
        let window = self.cfg.window;
        self.peers.retain(|_, r| !r.forgotten(window, now));
        while self.peers.len() >= cap {
            let oldest = self
                .peers
                .iter()
                .min_by_key(|(_, r)| r.quiet_since())
                .map(|(k, _)| *k);
            match oldest {
                Some(k) => self.peers.remove(&k),
                None => break,
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: Duration = Duration::from_secs(1);

    fn peer(last: u8) -> PeerKey {
        PeerKey::of(Some(SocketAddr::from(([203, 0, 113, last], 40000))))
    }

    /// A default backoff, now, and one peer.
    fn fresh() -> (Backoff, Instant, PeerKey) {
        (
            Backoff::new(GuardConfig::default()),
            Instant::now(),
            peer(1),
        )
    }

    fn fail_n(b: &mut Backoff, p: PeerKey, n: u32, now: Instant) -> Failure {
        (0..n).map(|_| b.failure(p, now)).last().expect("n > 0")
    }

    #[test]
    fn the_fifth_failure_in_a_row_refuses_the_peer_for_the_base_period() {
        let (mut b, t0, p) = fresh();
        let f = fail_n(&mut b, p, 4, t0);
        assert_eq!(
            f,
            Failure {
                in_a_row: 4,
                refused_for: None
            }
        );
        assert_eq!(b.check(p, t0), Ok(()));
        let f = b.failure(p, t0);
        assert_eq!(
            f,
            Failure {
                in_a_row: 5,
                refused_for: Some(S)
            }
        );
        assert_eq!(b.check(p, t0), Err(S));
        assert_eq!(b.check(p, t0 + S / 2), Err(S / 2));
        assert_eq!(b.check(p, t0 + S), Ok(()), "the period is over");
        assert_eq!(b.check(peer(2), t0), Ok(()), "other peers are not affected");
    }

    #[test]
    fn each_further_failure_doubles_the_period_up_to_the_cap() {
        let (mut b, mut t, p) = fresh();
        fail_n(&mut b, p, 4, t);
        let mut periods = Vec::new();
        for _ in 0..12 {
            let d = b.failure(p, t).refused_for.expect("refused");
            periods.push(d.as_secs());
            t += d; // the next try comes as soon as it is allowed
        }
        assert_eq!(periods, [1, 2, 4, 8, 16, 32, 64, 128, 256, 300, 300, 300]);
        // Far past any exponent: still the cap, no overflow.
        let f = fail_n(&mut b, p, 100, t);
        assert_eq!(f.refused_for, Some(Duration::from_secs(300)));
    }

    #[test]
    fn a_success_forgets_the_peer() {
        let (mut b, t0, p) = fresh();
        fail_n(&mut b, p, 4, t0);
        b.success(p);
        assert!(b.is_empty());
        assert_eq!(b.failure(p, t0).in_a_row, 1);
    }

    #[test]
    fn a_quiet_window_after_the_last_failure_or_refusal_starts_a_new_count() {
        let (mut b, t0, p) = fresh();
        let w = GuardConfig::default().window;
        fail_n(&mut b, p, 4, t0);
        assert_eq!(b.failure(p, t0 + w - S).in_a_row, 5, "within the window");
        // Refused until t0 + w; a failure a window after that counts from 1 again...
        assert_eq!(b.failure(p, t0 + w + w).in_a_row, 1);
        // ...but one within a window of the refusal's end keeps counting.
        let t1 = t0 + 3 * w;
        let d = fail_n(&mut b, p, 5, t1).refused_for.expect("refused");
        assert_eq!(b.failure(p, t1 + d + w - S).in_a_row, 6);
    }

    #[test]
    fn calls_while_refused_do_not_lengthen_the_refusal() {
        let (mut b, t0, p) = fresh();
        fail_n(&mut b, p, 5, t0);
        for _ in 0..100 {
            assert!(b.check(p, t0).is_err()); // refused calls are only checked
        }
        assert_eq!(b.check(p, t0 + S), Ok(()));
    }

    #[test]
    fn memory_is_bounded_and_the_longest_quiet_peer_goes_first() {
        let cfg = GuardConfig {
            max_peers: 3,
            ..GuardConfig::default()
        };
        let (mut b, t0) = (Backoff::new(cfg), Instant::now());
        for (i, last) in [1u8, 2, 3].into_iter().enumerate() {
            fail_n(&mut b, peer(last), 5, t0 + S * i as u32);
        }
        b.failure(peer(4), t0 + 3 * S);
        assert_eq!(b.len(), 3);
        assert_eq!(b.check(peer(1), t0), Ok(()), "the oldest peer was dropped");
        assert!(b.check(peer(3), t0 + 2 * S).is_err(), "a newer one is kept");
        // Forgotten peers go before any remembered one.
        let later = t0 + GuardConfig::default().window + 10 * S;
        b.failure(peer(5), later);
        assert_eq!(b.len(), 1);
        for last in 10..=200 {
            b.failure(peer(last), later);
        }
        assert_eq!(b.len(), 3);
    }

    #[test]
    fn an_ipv6_host_is_one_peer_across_its_slash_64() {
        let a: SocketAddr = "[2001:db8:1:2:aaaa::1]:5000".parse().unwrap();
        let b: SocketAddr = "[2001:db8:1:2:bbbb::9]:6000".parse().unwrap();
        let c: SocketAddr = "[2001:db8:1:3::1]:5000".parse().unwrap();
        assert_eq!(PeerKey::of(Some(a)), PeerKey::of(Some(b)));
        assert_ne!(PeerKey::of(Some(a)), PeerKey::of(Some(c)));
        assert_eq!(PeerKey::of(Some(a)).to_string(), "2001:db8:1:2::/64");
        let mapped: SocketAddr = "[::ffff:203.0.113.1]:1".parse().unwrap();
        assert_eq!(PeerKey::of(Some(mapped)), peer(1), "IPv4-mapped is IPv4");
        assert_eq!(PeerKey::of(None).to_string(), "unknown");
    }
}
