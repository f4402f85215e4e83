//! Opening a pool: SQLite files (checked up front so a bad path is a clear error) and
//! PostgreSQL servers.

use super::{redact_url, StoreError};
use sqlx::postgres::{PgConnectOptions, PgPoolOptions};
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Connection, PgConnection, PgPool, SqlitePool};
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::Duration;

/// How long an SQLite statement waits for another connection's write lock.
pub const SQLITE_BUSY_TIMEOUT: Duration = Duration::from_secs(5);
/// How long a query waits for a free connection (or a new one) before failing.
pub const ACQUIRE_TIMEOUT: Duration = Duration::from_secs(5);
/// Connections per SQLite pool (writes are serialised by SQLite; readers run beside them).
const SQLITE_CONNECTIONS: u32 = 4;
/// Connections per PostgreSQL pool.
const POSTGRES_CONNECTIONS: u32 = 8;

/// The file part and the options of an `sqlite:` URL.
struct SqliteUrl {
    /// `None` for an in-memory database.
    path: Option<PathBuf>,
    read_only: bool,
}

fn parse_sqlite(url: &str) -> Result<SqliteUrl, StoreError> {
    let rest = url.strip_prefix("sqlite:").unwrap_or(url);
    let rest = rest.strip_prefix("//").unwrap_or(rest);
    let (file, query) = rest.split_once('?').unwrap_or((rest, ""));
    let read_only = query
        .split('&')
        .any(|kv| kv == "mode=ro" || kv == "immutable=true" || kv == "immutable=1");
    if file == ":memory:" {
        return Ok(SqliteUrl {
            path: None,
            read_only,
        });
    }
    if file.is_empty() {
        return Err(StoreError::InvalidUrl {
            url: redact_url(url),
            reason: "no file path (use sqlite://agdrp.db, or sqlite:///absolute/path.db)".into(),
        });
    }
    Ok(SqliteUrl {
        path: Some(PathBuf::from(file)),
        read_only,
    })
}

/// Checks that `path` can be created or written before SQLite tries (its own errors do not
/// name the file).
fn check_sqlite_path(path: &Path, read_only: bool) -> Result<(), StoreError> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let meta = std::fs::metadata(&dir).map_err(|_| StoreError::MissingDirectory {
        path: path.to_path_buf(),
        dir: dir.clone(),
    })?;
    if !meta.is_dir() {
        return Err(StoreError::NotADirectory {
            path: path.to_path_buf(),
            dir,
        });
    }
    match std::fs::metadata(path) {
        Ok(m) if m.is_dir() => {
            return Err(StoreError::CannotOpen {
                path: path.to_path_buf(),
                source: sqlx::Error::Configuration("it is a directory, not a file".into()),
            })
        }
        Ok(m) if !read_only && m.permissions().readonly() => {
            return Err(StoreError::ReadOnly {
                path: path.to_path_buf(),
                reason: "the file has no write permission".into(),
            })
        }
        Ok(_) => {}
        Err(_) if read_only => {
            return Err(StoreError::CannotOpen {
                path: path.to_path_buf(),
                source: sqlx::Error::Configuration(
                    "the file does not exist and the URL opens it read-only".into(),
                ),
            })
        }
        Err(_) => {}
    }
    // WAL keeps `-wal` and `-shm` files beside the database, so the directory must be writable
    // even when the file exists.
    if !read_only && meta.permissions().readonly() {
        return Err(StoreError::ReadOnly {
            path: path.to_path_buf(),
            reason: format!(
                "directory {} has no write permission (SQLite needs it for the file and its WAL)",
                dir.display()
            ),
        });
    }
    Ok(())
}

/// SQLite's primary result code of an error, if it is one (`SQLITE_READONLY` = 8, …).
fn sqlite_code(e: &sqlx::Error) -> Option<i64> {
    let code = e.as_database_error()?.code()?;
    code.parse::<i64>().ok().map(|c| c & 0xff)
}

/// Opens an SQLite pool for `url`.
pub(super) async fn sqlite(url: &str, sync_full: bool) -> Result<SqlitePool, StoreError> {
    let parsed = parse_sqlite(url)?;
    if let Some(path) = &parsed.path {
        check_sqlite_path(path, parsed.read_only)?;
    }
    let mut opts = SqliteConnectOptions::from_str(url)
        .map_err(|e| StoreError::InvalidUrl {
            url: redact_url(url),
            reason: e.to_string(),
        })?
        .busy_timeout(SQLITE_BUSY_TIMEOUT)
        .foreign_keys(true);
    if !parsed.read_only {
        // NORMAL with WAL: a commit survives a crash of the process; a power loss may lose the
        // last transactions, never corrupt the file. FULL also syncs the WAL at each commit, so
        // a commit survives a power loss too (`--durability commit`).
        opts = opts
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(if sync_full {
                SqliteSynchronous::Full
            } else {
                SqliteSynchronous::Normal
            });
    }
    let mut pool = SqlitePoolOptions::new()
        .max_connections(SQLITE_CONNECTIONS)
        .acquire_timeout(ACQUIRE_TIMEOUT);
    if parsed.path.is_none() {
        // An in-memory database lives as long as one connection to it.
        pool = pool
            .min_connections(1)
            .idle_timeout(None)
            .max_lifetime(None);
    }
    let name = parsed
        .path
        .clone()
        .unwrap_or_else(|| PathBuf::from(":memory:"));
    pool.connect_with(opts)
        .await
        .map_err(|e| match sqlite_code(&e) {
            Some(8) => StoreError::ReadOnly {
                path: name,
                reason: e.to_string(),
            },
            Some(14) => StoreError::CannotOpen {
                path: name,
                source: e,
            },
            _ => StoreError::Connect {
                url: redact_url(url),
                source: e,
            },
        })
}

/// Opens a PostgreSQL pool for `url`, connecting once first so that a refused connection or a
/// failed login is reported as it is (the pool would retry a refused one until its timeout).
pub(super) async fn postgres(url: &str) -> Result<PgPool, StoreError> {
    let opts = PgConnectOptions::from_str(url).map_err(|e| StoreError::InvalidUrl {
        url: redact_url(url),
        reason: e.to_string(),
    })?;
    let connect_err = |e| StoreError::Connect {
        url: redact_url(url),
        source: e,
    };
    let probe = tokio::time::timeout(ACQUIRE_TIMEOUT, PgConnection::connect_with(&opts))
        .await
        .map_err(|_| {
            connect_err(sqlx::Error::Io(std::io::Error::new(
                std::io::ErrorKind::TimedOut,
                format!("no answer within {ACQUIRE_TIMEOUT:?}"),
            )))
        })?
        .map_err(connect_err)?;
    let _ = probe.close().await;
    PgPoolOptions::new()
        .max_connections(POSTGRES_CONNECTIONS)
        .acquire_timeout(ACQUIRE_TIMEOUT)
        .connect_with(opts)
        .await
        .map_err(connect_err)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sqlite_urls_name_their_file_and_mode() {
        let u = parse_sqlite("sqlite://agdrp.db").unwrap();
        assert_eq!(u.path, Some(PathBuf::from("agdrp.db")));
        assert!(!u.read_only);
        let u = parse_sqlite("sqlite:///var/lib/agdrp/x.db?mode=ro").unwrap();
        assert_eq!(u.path, Some(PathBuf::from("/var/lib/agdrp/x.db")));
        assert!(u.read_only);
        assert_eq!(parse_sqlite("sqlite::memory:").unwrap().path, None);
        assert!(parse_sqlite("sqlite://").is_err());
    }
}
