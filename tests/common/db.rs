//! Fresh databases for tests: a SQLite file in a temporary directory, or a PostgreSQL
//! database created on the test server of `AGDRP_TEST_POSTGRES_URL` (an admin URL; `make test`
//! starts one with scripts/start-postgres and sets it) and dropped afterwards, also when the
//! test fails. Without the variable PostgreSQL cases are skipped with a warning, except under
//! `CI=true`, where they fail.
#![allow(dead_code)]

use sqlx::Connection;
use std::future::Future;

/// The admin URL of the test server, `None` (with a loud warning) when there is none.
pub fn postgres_admin_url() -> Option<String> {
    match std::env::var("AGDRP_TEST_POSTGRES_URL") {
        Ok(u) if !u.is_empty() => Some(u),
        _ if std::env::var("CI").is_ok_and(|v| v == "true") => panic!(
            "AGDRP_TEST_POSTGRES_URL is not set and CI=true: the PostgreSQL tests must run \
             (scripts/start-postgres prints the URL; `make test` sets it)"
        ),
        _ => {
            // Straight to stderr, past the test harness's capture, once per run.
            static WARNED: std::sync::Once = std::sync::Once::new();
            WARNED.call_once(|| {
                use std::io::Write as _;
                let _ = writeln!(
                    std::io::stderr(),
                    "\n*** SKIPPING the PostgreSQL cases: \
                     AGDRP_TEST_POSTGRES_URL is not set (run scripts/start-postgres, or `make test`) ***\n"
                );
            });
            None
        }
    }
}

/// A name no other test uses.
pub fn unique_name() -> String {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    format!(
        "agdrp_test_{:x}_{:x}_{}",
        std::process::id(),
        nanos & 0xffff_ffff_ffff,
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// `admin` with its database replaced by `db`.
pub fn with_database(admin: &str, db: &str) -> String {
    let (base, query) = admin.split_once('?').unwrap_or((admin, ""));
    let host = match base.rsplit_once('/') {
        Some((h, _)) if h.contains("://") && h.len() > h.find("://").unwrap() + 3 => h,
        _ => base,
    };
    let q = if query.is_empty() {
        String::new()
    } else {
        format!("?{query}")
    };
    format!("{host}/{db}{q}")
}

/// Runs `case` on a fresh SQLite file in a temporary directory.
pub async fn on_sqlite<F, Fut>(case: F)
where
    F: FnOnce(String) -> Fut,
    Fut: Future<Output = ()>,
{
    let dir = tempfile::tempdir().unwrap();
    case(format!("sqlite://{}/agdrp.db", dir.path().display())).await;
}

/// Runs `case` on a fresh PostgreSQL database, dropped afterwards whatever happens.
pub async fn on_postgres<F, Fut>(case: F)
where
    F: FnOnce(String) -> Fut,
    Fut: Future<Output = ()> + Send + 'static,
{
    let Some(admin) = postgres_admin_url() else {
        return;
    };
    let name = unique_name();
    let mut conn = sqlx::PgConnection::connect(&admin)
        .await
        .unwrap_or_else(|e| panic!("cannot connect to AGDRP_TEST_POSTGRES_URL {admin}: {e}"));
    sqlx::query(&format!("CREATE DATABASE {name}"))
        .execute(&mut conn)
        .await
        .unwrap();
    let outcome = tokio::spawn(case(with_database(&admin, &name))).await;
    let dropped = sqlx::query(&format!("DROP DATABASE IF EXISTS {name} WITH (FORCE)"))
        .execute(&mut conn)
        .await;
    let _ = conn.close().await;
    if let Err(e) = outcome {
        std::panic::resume_unwind(e.into_panic());
    }
    dropped.unwrap();
}

/// Every trip in `store`, newest first, through the paged listing.
pub async fn all_trips(store: &agdrp::store::Store) -> Vec<agdrp::store::Trip> {
    let mut q = agdrp::store::TripQuery {
        page_size: 1000,
        ..Default::default()
    };
    let mut all = Vec::new();
    loop {
        let page = store.trips(&q).await.expect("a page of trips");
        all.extend(page.items);
        match page.next_page_token {
            Some(t) => q.page_token = Some(t),
            None => return all,
        }
    }
}
