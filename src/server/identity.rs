//! Who is calling: a vehicle's session token, and what its client certificate names.
//!
//! `Attach` hands each attachment an unguessable [`SessionToken`] (256 bits from the OS);
//! every later vehicle call carries it as `authorization: Bearer <token>` (a fleet's
//! `ReportStream` may instead carry each report's own token in `session_token`). The cell keeps
//! only its SHA-256 [`TokenDigest`] and compares digests in constant time; the token itself is
//! never logged, shown by REST, counted in a metric label or stored. With mutual TLS, the
//! client certificate's SAN names (DNS names, or URIs `urn:agdrp:vehicle:<id>`) are the vehicle
//! ids that connection may speak for. [`Caller`] is what a call brings: its token, its peer
//! address and, under mTLS, its certificate's names (docs/SECURITY.md).

use sha2::{Digest, Sha256};
use std::net::IpAddr;
use std::sync::Arc;

/// The metadata key a vehicle's credential travels in.
pub const AUTHORIZATION: &str = "authorization";

/// The URI SAN prefix that names a vehicle in a client certificate.
pub const VEHICLE_URI_PREFIX: &str = "urn:agdrp:vehicle:";

/// A session's credential as `Attach` hands it out (base64url of 32 random bytes). Its
/// `Debug` is redacted, so it cannot leak through a `{:?}`.
#[derive(Clone, PartialEq, Eq)]
pub struct SessionToken(String);

impl SessionToken {
    /// A fresh token from the operating system's random source.
    pub fn generate() -> Result<Self, getrandom::Error> {
        use base64::Engine as _;
        let mut bytes = [0u8; 32];
        getrandom::fill(&mut bytes)?;
        Ok(SessionToken(
            base64::engine::general_purpose::URL_SAFE_NO_PAD.encode(bytes),
        ))
    }

    /// The token's text, for the `AttachResponse` only.
    pub fn expose(&self) -> &str {
        &self.0
    }

    /// What the cell keeps of it.
    pub fn digest(&self) -> TokenDigest {
        TokenDigest::of(&self.0)
    }
}

impl std::fmt::Debug for SessionToken {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SessionToken([redacted])")
    }
}

/// SHA-256 of a token: what the cell stores and compares.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct TokenDigest([u8; 32]);

impl TokenDigest {
    /// The digest of a presented token's text.
    pub fn of(token: &str) -> Self {
        TokenDigest(Sha256::digest(token.as_bytes()).into())
    }

    /// Lower-case hex, as the database keeps it (for a restarted server to check a `Resume`).
    pub fn to_hex(&self) -> String {
        self.0.iter().map(|b| format!("{b:02x}")).collect()
    }

    /// The digest kept as hex by [`TokenDigest::to_hex`] (None if it is not 64 hex digits).
    pub fn from_hex(hex: &str) -> Option<Self> {
        if hex.len() != 64 || !hex.is_ascii() {
            return None;
        }
        let mut d = [0u8; 32];
        for (i, b) in d.iter_mut().enumerate() {
            *b = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).ok()?;
        }
        Some(TokenDigest(d))
    }

    /// Equality that takes the same time wherever the digests differ.
    pub fn matches(&self, other: &TokenDigest) -> bool {
        self.0
            .iter()
            .zip(other.0.iter())
            .fold(0u8, |acc, (a, b)| acc | (a ^ b))
            == 0
    }
}

impl std::fmt::Debug for TokenDigest {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("TokenDigest(..)")
    }
}

/// The credential and origin of one vehicle call.
#[derive(Clone, Debug, Default)]
pub struct Caller {
    /// The digest of the bearer token it presented, if any.
    pub token: Option<TokenDigest>,
    /// The peer's IP address (per-peer limits), if known.
    pub peer: Option<IpAddr>,
    /// Under mutual TLS: the vehicle ids its client certificate names.
    pub names: Option<Arc<[String]>>,
}

impl Caller {
    /// A caller presenting `token` (tests and in-process callers).
    pub fn bearer(token: &str) -> Self {
        Caller {
            token: Some(TokenDigest::of(token)),
            ..Caller::default()
        }
    }

    /// The same caller presenting `token` instead, when it is not empty (a fleet stream's
    /// per-report credential).
    pub fn with_token(&self, token: &str) -> Caller {
        if token.is_empty() {
            return self.clone();
        }
        Caller {
            token: Some(TokenDigest::of(token)),
            ..self.clone()
        }
    }

    /// Whether the connection's certificate (if mutual TLS is on) may speak for `id`.
    pub fn may_speak_for(&self, id: &str) -> bool {
        self.names
            .as_ref()
            .is_none_or(|names| names.iter().any(|n| n == id))
    }
}

/// The token of an `authorization: Bearer <token>` value (None: absent or another scheme).
pub fn bearer_token(header: &str) -> Option<&str> {
    let (scheme, rest) = header.split_once(' ')?;
    let token = rest.trim();
    (scheme.eq_ignore_ascii_case("bearer") && !token.is_empty()).then_some(token)
}

/// The vehicle ids an end-entity certificate (DER) names: its SAN DNS names, and the ids of
/// its `urn:agdrp:vehicle:` URIs. Empty when the certificate cannot be parsed.
pub fn certificate_names(der: &[u8]) -> Vec<String> {
    let der = rustls_pki_types::CertificateDer::from(der);
    let Ok(cert) = webpki::EndEntityCert::try_from(&der) else {
        return Vec::new();
    };
    let dns = cert.valid_dns_names().map(str::to_owned);
    let uris = cert
        .valid_uri_names()
        .filter_map(|u| u.strip_prefix(VEHICLE_URI_PREFIX).map(str::to_owned));
    dns.chain(uris).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn tokens_are_long_distinct_and_redacted_in_debug() {
        let a = SessionToken::generate().expect("OS randomness");
        let b = SessionToken::generate().expect("OS randomness");
        assert_ne!(a, b);
        assert_eq!(a.expose().len(), 43, "32 bytes in unpadded base64url");
        assert!(!format!("{a:?}").contains(a.expose()));
        assert!(a.digest().matches(&TokenDigest::of(a.expose())));
        assert!(!a.digest().matches(&b.digest()));
    }

    #[test]
    fn a_bearer_header_gives_its_token_and_nothing_else_does() {
        assert_eq!(bearer_token("Bearer abc"), Some("abc"));
        assert_eq!(bearer_token("bearer  abc "), Some("abc"));
        assert_eq!(bearer_token("Basic abc"), None);
        assert_eq!(bearer_token("Bearer "), None);
        assert_eq!(bearer_token("Bearer"), None);
    }

    #[test]
    fn without_a_certificate_a_caller_may_speak_for_any_id_and_with_one_only_for_its_names() {
        assert!(Caller::default().may_speak_for("car-1"));
        let c = Caller {
            names: Some(vec!["car-1".to_owned()].into()),
            ..Caller::default()
        };
        assert!(c.may_speak_for("car-1"));
        assert!(!c.may_speak_for("car-2"));
    }

    proptest! {
        #[test]
        fn any_authorization_header_parses_without_panicking(h in "\\PC{0,64}") {
            if let Some(t) = bearer_token(&h) {
                prop_assert!(!t.is_empty());
                prop_assert!(h.to_ascii_lowercase().starts_with("bearer "));
            }
        }

        #[test]
        fn any_certificate_bytes_give_names_or_none_without_panicking(
            der in proptest::collection::vec(any::<u8>(), 0..512)
        ) {
            let _ = certificate_names(&der);
        }
    }
}
