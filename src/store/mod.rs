//! Persistence: trips, route decisions, policy versions and road snapshots, kept in an SQLite
//! file (the default) or in PostgreSQL, through sqlx.
//!
//! [`Store`] is a cheap, cloneable handle on a connection pool of either dialect. Every query is
//! written once and runs on both: `with_pool!` expands the same code for each pool type, and the
//! SQL sticks to what both dialects accept (`$N` placeholders, `ON CONFLICT`, integer
//! milliseconds for times). The schema is in `migrations/sqlite` and `migrations/postgres` — the
//! same tables, one folder per dialect — embedded in the binary and applied by
//! [`Store::migrate`] (at server start, and by `agdrp migrate`).
//!
//! - [`types`]: what is written ([`TripStart`], [`DecisionRow`], …), what is read back
//!   ([`Trip`], [`Decision`], …) and the queries;
//! - [`write`]: one batch of [`Write`]s in one transaction ([`Store::apply`]);
//! - [`read`]: paged, filtered reads for the REST API ([`Store::trips`], [`Store::decisions`], …);
//! - [`writer`]: the bounded, batching writer that the server's hot path records into (its
//!   task and metrics are in the private `task` and `metrics` modules).
//!
//! The schema, the durability rule and how to run the tests are in docs/PERSISTENCE.md.

/// Runs `$body` with `$pool` bound to the store's concrete pool: the same code, compiled once
/// per dialect.
macro_rules! with_pool {
    ($store:expr, $pool:ident => $body:expr) => {
        match &$store.backend {
            $crate::store::Backend::Sqlite($pool) => $body,
            $crate::store::Backend::Postgres($pool) => $body,
        }
    };
}

mod metrics;
mod open;
pub mod read;
mod reconcile;
mod retention;
mod task;
pub mod types;
pub mod write;
pub mod writer;

pub use read::{DEFAULT_PAGE_SIZE, MAX_PAGE_SIZE};
pub use reconcile::Reconciled;
pub use retention::{Pruned, Retention};
pub use types::*;
pub use writer::{
    CommitAck, KindCounts, NotCommitted, Recorded, RetryPolicy, StoreWriter, Write, WriteKind,
    Writer, WriterConfig, WriterStats,
};

use sqlx::migrate::{Migrate, MigrateError, Migrator};
use sqlx::{PgPool, SqlitePool};
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::sync::Arc;

static SQLITE_MIGRATOR: Migrator = sqlx::migrate!("./migrations/sqlite");
static POSTGRES_MIGRATOR: Migrator = sqlx::migrate!("./migrations/postgres");

/// What can go wrong opening, migrating, reading or writing the store. Every variant that
/// concerns a database names it (URLs with their password replaced by `***`).
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error(
        "database URL {url:?}: unsupported scheme {scheme:?} (use sqlite://PATH or postgres://USER@HOST/DB)"
    )]
    UnsupportedScheme { url: String, scheme: String },
    #[error("database URL {url:?}: {reason}")]
    InvalidUrl { url: String, reason: String },
    #[error("database {path}: directory {dir} does not exist")]
    MissingDirectory { path: PathBuf, dir: PathBuf },
    #[error("database {path}: {dir} is not a directory")]
    NotADirectory { path: PathBuf, dir: PathBuf },
    #[error("database {path} is read-only: {reason}")]
    ReadOnly { path: PathBuf, reason: String },
    #[error("database {path} cannot be opened: {source}")]
    CannotOpen { path: PathBuf, source: sqlx::Error },
    #[error("database {url}: cannot connect: {source}")]
    Connect { url: String, source: sqlx::Error },
    #[error("database {url}: migration failed: {source}")]
    Migrate { url: String, source: MigrateError },
    #[error("database {url}: {source}")]
    Database { url: String, source: sqlx::Error },
    #[error(
        "page_token {token:?} is not valid: {reason} (pass the next_page_token of the previous page, or none for the first page)"
    )]
    BadPageToken { token: String, reason: &'static str },
    #[error("{field}: {reason}")]
    InvalidArgument { field: &'static str, reason: String },
    #[error(
        "store writer lost {} accepted row(s) that could not be written (see agdrp_store_lost_total); written {}",
        .0.lost.total(),
        .0.written.total()
    )]
    WritesLost(Box<WriterStats>),
}

impl StoreError {
    /// The underlying sqlx error of a query, if this is one.
    pub fn sqlx(&self) -> Option<&sqlx::Error> {
        match self {
            StoreError::Database { source, .. }
            | StoreError::Connect { source, .. }
            | StoreError::CannotOpen { source, .. } => Some(source),
            _ => None,
        }
    }
}

/// The pool of one dialect.
#[derive(Clone, Debug)]
pub(crate) enum Backend {
    Sqlite(SqlitePool),
    Postgres(PgPool),
}

/// The database dialect a [`Store`] talks to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dialect {
    Sqlite,
    Postgres,
}

/// A migration [`Store::migrate`] applied.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct AppliedMigration {
    pub version: i64,
    pub description: String,
}

/// A cheap, cloneable handle on the database (a connection pool).
#[derive(Clone, Debug)]
pub struct Store {
    pub(crate) backend: Backend,
    /// The URL, password redacted, for messages.
    url: Arc<str>,
    /// The cell whose rows this handle writes and reconciles (0: a single cell).
    cell: i64,
}

impl Store {
    /// Opens `url` (without applying migrations; see [`Store::migrate`]):
    ///
    /// - `sqlite://PATH` (relative to the working directory; `sqlite:///abs/path.db` for an
    ///   absolute one) creates the file if missing and uses WAL with a busy timeout. A missing
    ///   directory, a read-only file or directory, or a path that is a directory is an error that
    ///   names the path. `sqlite::memory:` is a private in-memory database (for tests).
    /// - `postgres://USER[:PASSWORD]@HOST[:PORT]/DB` (or `postgresql://`) connects at once, so an
    ///   unreachable server or a wrong password is reported here.
    ///
    /// Any other scheme is an error naming it.
    pub async fn open(url: &str) -> Result<Store, StoreError> {
        Self::open_with(url, false).await
    }

    /// [`Store::open`]; with `sync_every_commit`, SQLite syncs its log at every commit
    /// (`synchronous = FULL`: a commit survives a power loss, not only a crash of the process).
    /// PostgreSQL commits are synced by the server's own settings (`synchronous_commit`).
    pub async fn open_with(url: &str, sync_every_commit: bool) -> Result<Store, StoreError> {
        let scheme = url.split_once(':').map(|(s, _)| s).unwrap_or("");
        let backend = match scheme {
            "sqlite" => Backend::Sqlite(open::sqlite(url, sync_every_commit).await?),
            "postgres" | "postgresql" => Backend::Postgres(open::postgres(url).await?),
            _ => {
                return Err(StoreError::UnsupportedScheme {
                    url: redact_url(url),
                    scheme: scheme.to_string(),
                })
            }
        };
        Ok(Store {
            backend,
            url: redact_url(url).into(),
            cell: 0,
        })
    }

    /// This handle as cell `cell` of a city sharing the database: its trips, policy versions
    /// and snapshots carry the id, and its reconciliation closes only its own open rows.
    pub fn for_cell(mut self, cell: u32) -> Store {
        self.cell = i64::from(cell);
        self
    }

    /// The dialect of this store.
    pub fn dialect(&self) -> Dialect {
        match self.backend {
            Backend::Sqlite(_) => Dialect::Sqlite,
            Backend::Postgres(_) => Dialect::Postgres,
        }
    }

    /// The database URL with any password replaced by `***`.
    pub fn url(&self) -> &str {
        &self.url
    }

    /// Applies the embedded migrations of this dialect that the database has not had yet, in
    /// order, each in its own transaction; returns those it applied (none when up to date).
    /// A database that has a migration this binary does not know, or an applied migration whose
    /// file changed, is an error.
    pub async fn migrate(&self) -> Result<Vec<AppliedMigration>, StoreError> {
        let migrator = match self.backend {
            Backend::Sqlite(_) => &SQLITE_MIGRATOR,
            Backend::Postgres(_) => &POSTGRES_MIGRATOR,
        };
        let err = |source| StoreError::Migrate {
            url: self.url.to_string(),
            source,
        };
        let before: HashSet<i64> = with_pool!(self, pool => {
            let mut conn = pool.acquire().await.map_err(|e| err(MigrateError::Execute(e)))?;
            conn.ensure_migrations_table().await.map_err(err)?;
            let applied = conn.list_applied_migrations().await.map_err(err)?;
            applied.iter().map(|m| m.version).collect()
        });
        with_pool!(self, pool => migrator.run(pool).await.map_err(err)?);
        Ok(migrator
            .iter()
            .filter(|m| m.migration_type.is_up_migration() && !before.contains(&m.version))
            .map(|m| AppliedMigration {
                version: m.version,
                description: m.description.to_string(),
            })
            .collect())
    }

    /// The newest migration applied to the database (`None` before any).
    pub async fn schema_version(&self) -> Result<Option<i64>, StoreError> {
        let sql = "SELECT MAX(version) FROM _sqlx_migrations WHERE success";
        let (v,): (Option<i64>,) =
            with_pool!(self, pool => sqlx::query_as(sql).fetch_one(pool).await)
                .map_err(|e| self.err(e))?;
        Ok(v)
    }

    /// Writes a consistent copy of an SQLite database to `path` (`VACUUM INTO`), while the
    /// server runs; `path` must not exist. PostgreSQL is backed up with `pg_dump` instead.
    pub async fn backup_sqlite(&self, path: &Path) -> Result<(), StoreError> {
        let Backend::Sqlite(pool) = &self.backend else {
            return Err(StoreError::InvalidArgument {
                field: "database",
                reason: "backup_sqlite needs an SQLite database (back PostgreSQL up with pg_dump)"
                    .into(),
            });
        };
        let target = path.to_str().ok_or_else(|| StoreError::InvalidArgument {
            field: "path",
            reason: format!("{} is not valid UTF-8", path.display()),
        })?;
        sqlx::query("VACUUM INTO $1")
            .bind(target)
            .execute(pool)
            .await
            .map_err(|e| self.err(e))?;
        Ok(())
    }

    /// Closes the pool: waits for connections in use to be returned, then closes them all.
    /// Every later query fails.
    pub async fn close(&self) {
        with_pool!(self, pool => pool.close().await)
    }

    /// Wraps a query error with the database's name.
    pub(crate) fn err(&self, source: sqlx::Error) -> StoreError {
        StoreError::Database {
            url: self.url.to_string(),
            source,
        }
    }
}

/// `url` with the password of its user info (and any `password=` parameter) replaced by `***`.
pub fn redact_url(url: &str) -> String {
    let mut out = match url.split_once("://") {
        // Everything before the last `@` is user information, whatever it holds (a
        // hand-written password may hold `/`, `?` or `#`); over-redacting is the safe failure.
        Some((scheme, rest)) => match rest.rsplit_once('@') {
            Some((userinfo, host)) => match userinfo.split_once(':') {
                Some((user, _)) => format!("{scheme}://{user}:***@{host}"),
                None => url.to_string(),
            },
            None => url.to_string(),
        },
        None => url.to_string(),
    };
    // `password=` in the query, in any case, every occurrence.
    let mut from = 0;
    while let Some(i) = out[from..].to_ascii_lowercase().find("password=") {
        let start = from + i + "password=".len();
        let end = out[start..].find('&').map_or(out.len(), |j| start + j);
        out.replace_range(start..end, "***");
        from = start + "***".len();
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_password_never_appears_in_a_redacted_url() {
        assert_eq!(
            redact_url("postgres://agdrp:s3cret@db:5432/agdrp?sslmode=disable"),
            "postgres://agdrp:***@db:5432/agdrp?sslmode=disable"
        );
        assert_eq!(
            redact_url("postgres://db/agdrp?user=a&password=s3cret&x=1"),
            "postgres://db/agdrp?user=a&password=***&x=1"
        );
        assert_eq!(
            redact_url("postgres://agdrp@db/agdrp"),
            "postgres://agdrp@db/agdrp"
        );
        assert_eq!(redact_url("sqlite://agdrp.db"), "sqlite://agdrp.db");
        for url in [
            "postgres://agdrp:hunter/2?x#y@db/agdrp",
            "postgres://agdrp:hunter@2@db/agdrp",
            "postgres://db/agdrp?user=a&PASSWORD=hunter/2&password=hunter2",
        ] {
            let shown = redact_url(url);
            assert!(!shown.contains("hunter"), "{url} -> {shown}");
        }
    }
}
