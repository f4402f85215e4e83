//! Who may call the admin API (gRPC `agdrp.v1.Admin`, REST `PUT /api/v1/policy`): one gate
//! for both.
//!
//! A call must carry `authorization: Bearer <AGDRP_ADMIN_TOKEN>` (the scheme in any case,
//! RFC 9110 §11.1); the token is compared with the configured one in constant time (their
//! SHA-256 digests, so not even the length leaks). A server started without a token refuses
//! every admin call. A peer whose calls keep failing is refused for a while before its token is
//! even looked at ([`crate::server::admin_guard`]). Every refusal is logged (warn) with the
//! peer's address, the API, the method and the reason — never a token, the given one or the
//! configured one — and counted in `agdrp_admin_auth_failures_total{api, reason}`.

use super::admin_guard::{Backoff, GuardConfig, PeerKey};
use super::secret::Secret;
use prometheus::IntCounterVec;
use std::net::SocketAddr;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Which admin API a call came through (the `api` label).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Api {
    Grpc,
    Rest,
}

impl Api {
    pub fn label(self) -> &'static str {
        match self {
            Api::Grpc => "grpc",
            Api::Rest => "rest",
        }
    }
}

/// Why an admin call was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum Refusal {
    #[error("admin calls are disabled: the server was started without AGDRP_ADMIN_TOKEN")]
    Disabled,
    #[error("admin calls need `authorization: Bearer <AGDRP_ADMIN_TOKEN>`")]
    Missing,
    #[error("the admin token is wrong")]
    Wrong,
    #[error(
        "too many failed admin calls from this address: refused for {}s more",
        retry_after_secs(*.retry_after)
    )]
    Throttled { retry_after: Duration },
}

impl Refusal {
    /// The `reason` label.
    pub fn reason(&self) -> &'static str {
        match self {
            Refusal::Missing => "missing",
            Refusal::Wrong => "wrong",
            Refusal::Disabled => "disabled",
            Refusal::Throttled { .. } => "throttled",
        }
    }
}

/// Whole seconds to wait (rounded up, at least 1): what `Retry-After` says.
pub fn retry_after_secs(d: Duration) -> u64 {
    let s = d.as_secs() + u64::from(d.subsec_nanos() > 0);
    s.max(1)
}

/// The token of an `Authorization` value, if it is `Bearer <token>` (scheme in any case,
/// spaces around and between allowed); `None` for anything else.
pub fn bearer(header: &str) -> Option<&str> {
    let (scheme, token) = header.trim_matches(' ').split_once(' ')?;
    let token = token.trim_start_matches(' ');
    (scheme.eq_ignore_ascii_case("bearer") && !token.is_empty()).then_some(token)
}

/// Whether `header` (the call's `authorization` value) carries the configured token.
pub fn authorise(configured: Option<&Secret>, header: Option<&str>) -> Result<(), Refusal> {
    let token = configured.ok_or(Refusal::Disabled)?;
    let given = header.and_then(bearer).ok_or(Refusal::Missing)?;
    if same(given.as_bytes(), token.expose().as_bytes()) {
        Ok(())
    } else {
        Err(Refusal::Wrong)
    }
}

/// Constant-time equality of two byte strings of any lengths (compares their digests).
fn same(a: &[u8], b: &[u8]) -> bool {
    use sha2::Digest;
    let (x, y) = (sha2::Sha256::digest(a), sha2::Sha256::digest(b));
    x.iter()
        .zip(y.iter())
        .fold(0u8, |acc, (p, q)| acc | (p ^ q))
        == 0
}

/// The gate every admin call goes through; one per server, shared by gRPC and REST.
pub struct AdminGate {
    token: Option<Secret>,
    backoff: Mutex<Backoff>,
    failures: IntCounterVec,
}

impl AdminGate {
    /// A gate for `token` (None: admin calls are disabled) counting refusals in `failures`
    /// (`agdrp_admin_auth_failures_total`).
    pub fn new(token: Option<Secret>, cfg: GuardConfig, failures: IntCounterVec) -> Self {
        AdminGate {
            token,
            backoff: Mutex::new(Backoff::new(cfg)),
            failures,
        }
    }

    /// The gate of `cell`'s server: its configured token and backoff, its metrics' counter.
    pub fn for_cell(cell: &super::CellHandle) -> Self {
        let cfg = cell.config();
        AdminGate::new(
            cfg.admin_token.clone(),
            cfg.admin_guard,
            cell.metrics().admin_auth_failures.clone(),
        )
    }

    /// Admits or refuses a call of `method` through `api` from `peer` with `header` (its
    /// `authorization` value); a refusal is logged and counted.
    pub fn admit(
        &self,
        api: Api,
        method: &str,
        peer: Option<SocketAddr>,
        header: Option<&str>,
    ) -> Result<(), Refusal> {
        self.admit_at(api, method, peer, header, Instant::now())
    }

    /// [`AdminGate::admit`] at `now`.
    pub fn admit_at(
        &self,
        api: Api,
        method: &str,
        peer: Option<SocketAddr>,
        header: Option<&str>,
        now: Instant,
    ) -> Result<(), Refusal> {
        let key = PeerKey::of(peer);
        let mut backoff = match self.backoff.lock() {
            Ok(g) => g,
            Err(poisoned) => poisoned.into_inner(),
        };
        let refusal = match backoff.check(key, now) {
            Err(retry_after) => Refusal::Throttled { retry_after },
            Ok(()) => match authorise(self.token.as_ref(), header) {
                Ok(()) => {
                    backoff.success(key);
                    return Ok(());
                }
                Err(r) => r,
            },
        };
        // Nothing to guess when admin calls are disabled, and a refused call is not a try.
        let failure =
            matches!(refusal, Refusal::Missing | Refusal::Wrong).then(|| backoff.failure(key, now));
        drop(backoff);
        self.failures
            .with_label_values(&[api.label(), refusal.reason()])
            .inc();
        let shown = peer.map_or_else(|| "unknown".to_owned(), |a| a.to_string());
        let in_a_row = failure.map(|f| f.in_a_row);
        let refused_for_s = failure.and_then(|f| f.refused_for).map(retry_after_secs);
        tracing::warn!(
            api = api.label(),
            method,
            peer = %shown,
            reason = refusal.reason(),
            failures_in_a_row = in_a_row,
            refused_for_s,
            "admin call refused"
        );
        Err(refusal)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const TOKEN: &str = "0123456789abcdef0123456789abcdef-admin";

    fn secret() -> Option<Secret> {
        Some(Secret::from(TOKEN))
    }

    fn gate(token: Option<Secret>) -> AdminGate {
        let c = IntCounterVec::new(prometheus::Opts::new("f", "f"), &["api", "reason"]).unwrap();
        AdminGate::new(token, GuardConfig::default(), c)
    }

    fn count(g: &AdminGate, api: Api, reason: &str) -> u64 {
        g.failures.with_label_values(&[api.label(), reason]).get()
    }

    #[test]
    fn only_the_configured_bearer_token_is_accepted() {
        let t = secret();
        let ok = format!("Bearer {TOKEN}");
        assert_eq!(authorise(t.as_ref(), Some(&ok)), Ok(()));
        assert_eq!(
            authorise(t.as_ref(), Some(&format!("bearer   {TOKEN} "))),
            Ok(())
        );
        assert_eq!(
            authorise(t.as_ref(), Some(&ok[..ok.len() - 1])),
            Err(Refusal::Wrong)
        );
        assert_eq!(
            authorise(t.as_ref(), Some(&format!("{ok}x"))),
            Err(Refusal::Wrong)
        );
        assert_eq!(authorise(t.as_ref(), Some(TOKEN)), Err(Refusal::Missing));
        assert_eq!(
            authorise(t.as_ref(), Some("Basic abc")),
            Err(Refusal::Missing)
        );
        assert_eq!(
            authorise(t.as_ref(), Some("Bearer ")),
            Err(Refusal::Missing)
        );
        assert_eq!(authorise(t.as_ref(), None), Err(Refusal::Missing));
        assert_eq!(authorise(None, Some(&ok)), Err(Refusal::Disabled));
    }

    #[test]
    fn repeated_failures_throttle_the_peer_and_every_refusal_is_counted() {
        let g = gate(secret());
        let (peer, t0) = (
            Some(SocketAddr::from(([192, 0, 2, 7], 1234))),
            Instant::now(),
        );
        let ok = format!("Bearer {TOKEN}");
        for i in 0..5 {
            let h = format!("Bearer guess-{i}");
            assert_eq!(
                g.admit_at(Api::Grpc, "SetPolicy", peer, Some(&h), t0),
                Err(Refusal::Wrong)
            );
        }
        // Even the right token is refused while throttled.
        let r = g.admit_at(Api::Rest, "PUT /api/v1/policy", peer, Some(&ok), t0);
        assert_eq!(
            r,
            Err(Refusal::Throttled {
                retry_after: Duration::from_secs(1)
            })
        );
        assert_eq!(count(&g, Api::Grpc, "wrong"), 5);
        assert_eq!(count(&g, Api::Rest, "throttled"), 1);
        let other = Some(SocketAddr::from(([192, 0, 2, 8], 1234)));
        assert_eq!(
            g.admit_at(Api::Grpc, "GetPolicy", other, Some(&ok), t0),
            Ok(())
        );
        // After the period the right token works, and resets the count.
        let t1 = t0 + Duration::from_secs(1);
        assert_eq!(
            g.admit_at(Api::Grpc, "GetPolicy", peer, Some(&ok), t1),
            Ok(())
        );
        assert_eq!(
            g.admit_at(Api::Grpc, "GetPolicy", peer, None, t1),
            Err(Refusal::Missing)
        );
        assert_eq!(
            g.admit_at(Api::Grpc, "GetPolicy", peer, Some(&ok), t1),
            Ok(())
        );
        assert_eq!(count(&g, Api::Grpc, "missing"), 1);
    }

    #[test]
    fn a_disabled_admin_api_refuses_every_call_without_throttling() {
        let g = gate(None);
        let t0 = Instant::now();
        for _ in 0..20 {
            let r = g.admit_at(Api::Rest, "PUT /api/v1/policy", None, Some("Bearer x"), t0);
            assert_eq!(r, Err(Refusal::Disabled));
        }
        assert_eq!(count(&g, Api::Rest, "disabled"), 20);
    }

    #[test]
    fn every_label_is_pre_created_in_the_metrics() {
        use crate::server::metrics::{ADMIN_APIS, ADMIN_AUTH_REASONS};
        let throttled = Refusal::Throttled {
            retry_after: Duration::ZERO,
        };
        for r in [
            Refusal::Missing,
            Refusal::Wrong,
            Refusal::Disabled,
            throttled,
        ] {
            assert!(ADMIN_AUTH_REASONS.contains(&r.reason()), "{r:?}");
        }
        for a in [Api::Grpc, Api::Rest] {
            assert!(ADMIN_APIS.contains(&a.label()), "{a:?}");
        }
    }

    #[test]
    fn retry_after_rounds_up_to_whole_seconds() {
        assert_eq!(retry_after_secs(Duration::from_millis(1)), 1);
        assert_eq!(retry_after_secs(Duration::from_millis(1500)), 2);
        assert_eq!(retry_after_secs(Duration::from_secs(4)), 4);
        assert_eq!(retry_after_secs(Duration::ZERO), 1);
    }

    proptest! {
        #[test]
        fn the_header_parser_never_panics(h in "\\PC*") {
            let _ = bearer(&h);
            let _ = authorise(secret().as_ref(), Some(&h));
        }

        #[test]
        fn any_bearer_token_is_read_back(
            scheme in "[bB][eE][aA][rR][eE][rR]",
            pad in " {1,3}",
            token in "[!-~]{1,64}",
        ) {
            let h = format!("{scheme}{pad}{token}  ");
            prop_assert_eq!(bearer(&h), Some(token.as_str()));
        }

        #[test]
        fn another_scheme_or_no_token_is_missing(
            scheme in "[A-Za-z]{1,10}",
            token in "[!-~]{0,40}",
        ) {
            prop_assume!(!scheme.eq_ignore_ascii_case("bearer"));
            let h = format!("{scheme} {token}");
            prop_assert_eq!(bearer(&h), None);
            prop_assert_eq!(bearer(&scheme), None);
            prop_assert_eq!(bearer("Bearer   "), None);
        }

        #[test]
        fn only_the_exact_token_is_accepted(token in "[!-~]{32,64}", other in "[!-~]{1,64}") {
            let t = Some(Secret::from(token.as_str()));
            prop_assert_eq!(authorise(t.as_ref(), Some(&format!("Bearer {token}"))), Ok(()));
            let r = authorise(t.as_ref(), Some(&format!("Bearer {other}")));
            prop_assert_eq!(r.is_ok(), other == token);
        }
    }
}
