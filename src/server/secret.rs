//! Values that must never reach a log line, a `Debug` dump or an error message.
//!
//! [`Secret`] holds a credential (the admin token): its `Debug` and `Display` print
//! `[redacted]`, and the value is read only through [`Secret::expose`], so a `{:?}` of a
//! configuration that holds one cannot leak it. [`DatabaseUrl`] holds a database URL: its
//! `Debug` and `Display` show the URL with its password replaced (`crate::store::redact_url`),
//! which keeps the host and database name an operator needs to see. A leaf.

use std::fmt;

/// A credential: shown as `[redacted]`, read with [`Secret::expose`].
#[derive(Clone, PartialEq, Eq)]
pub struct Secret(String);

impl Secret {
    pub fn new(value: impl Into<String>) -> Self {
        Secret(value.into())
    }

    /// The value itself: only for the comparison that checks it.
    pub fn expose(&self) -> &str {
        &self.0
    }
}

impl fmt::Debug for Secret {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("[redacted]")
    }
}

impl fmt::Display for Secret {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("[redacted]")
    }
}

impl From<String> for Secret {
    fn from(s: String) -> Self {
        Secret(s)
    }
}

impl From<&str> for Secret {
    fn from(s: &str) -> Self {
        Secret(s.to_owned())
    }
}

/// A database URL (`sqlite://PATH`, `postgres://user:password@host/db`): shown with its
/// password redacted, read whole with [`DatabaseUrl::expose`].
#[derive(Clone, PartialEq, Eq)]
pub struct DatabaseUrl(String);

impl DatabaseUrl {
    /// The URL itself, password included: only for opening the database.
    pub fn expose(&self) -> &str {
        &self.0
    }

    /// The URL with its password replaced by `***`.
    pub fn redacted(&self) -> String {
        crate::store::redact_url(&self.0)
    }
}

impl fmt::Debug for DatabaseUrl {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:?}", self.redacted())
    }
}

impl fmt::Display for DatabaseUrl {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.redacted())
    }
}

impl From<String> for DatabaseUrl {
    fn from(s: String) -> Self {
        DatabaseUrl(s)
    }
}

impl From<&str> for DatabaseUrl {
    fn from(s: &str) -> Self {
        DatabaseUrl(s.to_owned())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_secret_is_never_printed() {
        let s = Secret::from("a-very-secret-admin-token-0123456789");
        assert_eq!(
            format!("{s:?} {s} {:?}", Some(&s)),
            "[redacted] [redacted] Some([redacted])"
        );
        assert_eq!(s.expose(), "a-very-secret-admin-token-0123456789");
    }

    #[test]
    fn a_database_url_is_printed_without_its_password() {
        let u = DatabaseUrl::from("postgres://agdrp:hunter2@db:5432/agdrp");
        let shown = format!("{u:?} {u}");
        assert!(!shown.contains("hunter2"), "{shown}");
        assert!(shown.contains("db:5432/agdrp"), "{shown}");
        assert_eq!(u.expose(), "postgres://agdrp:hunter2@db:5432/agdrp");
    }
}
