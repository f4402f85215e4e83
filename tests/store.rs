//! The store (`agdrp::store`) against both dialects: every case in `cases` runs once on a fresh
//! SQLite file (`sqlite::…`) and once on a fresh PostgreSQL database (`postgres::…`).
//!
//! PostgreSQL comes from `AGDRP_TEST_POSTGRES_URL`, an admin URL (`make test` starts a
//! throwaway server with scripts/start-postgres and sets it). Each test creates its own database
//! `agdrp_test_<random>` and drops it at the end, also when the test fails. Without the variable
//! the PostgreSQL half is skipped with a warning, except under `CI=true`, where it fails.

mod common;

use agdrp::store::*;
use common::db::{on_postgres, on_sqlite, with_database};
use prometheus::Registry;
use sqlx::Connection;
use std::time::{Duration, Instant};

/// Each case, as a test on each dialect.
macro_rules! on_both {
    ($($case:ident),* $(,)?) => { on_both!(cases: $($case),*); };
    ($module:ident: $($case:ident),* $(,)?) => {
        mod sqlite {
            $(
                #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
                async fn $case() {
                    crate::on_sqlite(crate::$module::$case).await
                }
            )*
        }
        mod postgres {
            $(
                #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
                async fn $case() {
                    crate::on_postgres(crate::$module::$case).await
                }
            )*
        }
    };
}

on_both!(
    migrations_apply_and_a_second_run_is_a_no_op,
    a_trip_is_stored_at_attach_and_completed_by_its_first_end,
    decisions_filter_by_vehicle_and_time,
    paging_visits_every_row_exactly_once_while_rows_are_added,
    a_bad_page_token_or_page_size_is_a_clear_error,
    policy_versions_record_loads_and_unloads_in_order,
    the_latest_road_snapshot_comes_back_whole_with_non_finite_values_as_null,
    the_writer_flushes_ten_thousand_accepted_decisions_on_close,
    dropping_every_writer_flushes_and_ends_the_writer,
    a_full_queue_drops_snapshots_but_makes_decisions_wait,
    data_survives_reopening_the_store,
    an_unreachable_database_is_retried_then_counted_as_lost,
    a_row_the_database_refuses_is_lost_alone_and_its_batch_is_written,
);

/// Crash recovery, commits and retention, as `recovery::sqlite::…` and `recovery::postgres::…`.
mod recovery_cases {
    on_both!(
        recovery: a_crash_left_open_trips_and_policies_are_closed_as_interrupted_at_their_last_sign_of_life,
        migration_2_keeps_every_version_1_row_and_allows_interrupted,
        cells_sharing_a_database_reconcile_only_their_own_open_rows,
        a_commit_is_acknowledged_only_once_its_row_can_be_read,
        an_outage_is_retried_until_the_database_answers_and_nothing_is_lost,
        a_dead_database_fails_the_waiting_commits_once_the_drain_timeout_passes,
        rows_the_caller_could_not_queue_are_counted_lost,
        retention_deletes_old_rows_in_chunks_and_never_an_open_trip,
    );
}

// ---- helpers shared by the cases ----

const T0: i64 = 1_760_000_000_000;

async fn migrated(url: &str) -> Store {
    let store = Store::open(url).await.unwrap();
    store.migrate().await.unwrap();
    store
}

fn trip_start(i: usize, vehicle: &str) -> TripStart {
    TripStart {
        session_id: format!("s{i}"),
        vehicle_id: vehicle.into(),
        origin: "I0".into(),
        destination: "I8".into(),
        attached_at_ms: T0 + i as i64 * 1000,
        token_sha256: None,
    }
}

fn decision(i: usize, vehicle: &str) -> DecisionRow {
    DecisionRow {
        session_id: format!("s-{vehicle}"),
        vehicle_id: vehicle.into(),
        slot: i as u64,
        decided_at_ms: T0 + i as i64 * 1000,
        intersection: format!("I{}", i % 9),
        link: format!("L{}", i % 24),
        estimated_link_s: 10.0 + i as f64,
        estimated_remaining_s: 60.0,
        uncertainty_s: 1.5,
        policy: "aoi-aware".into(),
        latency_us: 120,
        fallback: i % 7 == 0,
    }
}

fn snapshot(slot: u64, links: usize) -> Vec<RoadSnapshotRow> {
    (0..links)
        .map(|l| RoadSnapshotRow {
            taken_at_ms: T0 + slot as i64 * 100,
            slot,
            link: format!("L{l:02}"),
            flow: l as f64,
            capacity: 20.0,
            travel_time_s: 12.5,
            aoi_slots: 3.0,
        })
        .collect()
}

fn fast_writer(capacity: usize) -> WriterConfig {
    WriterConfig {
        capacity,
        max_batch: 500,
        flush_interval: Duration::from_millis(5),
    }
}

/// The value of a counter or gauge sample `name{kind=…}` in `registry`.
fn metric(registry: &Registry, name: &str, kind: Option<&str>) -> f64 {
    for family in registry.gather() {
        if family.name() != name {
            continue;
        }
        for m in family.get_metric() {
            let label = m.get_label().iter().find(|l| l.name() == "kind");
            if kind.is_none() || label.map(|l| l.value()) == kind {
                // The other kind reads 0.
                return m.get_counter().get_value() + m.get_gauge().get_value();
            }
        }
    }
    panic!("no metric {name} {kind:?}");
}

/// A connection holding the write lock of the tables the writer writes, until `release`.
enum WriteLock {
    Sqlite(sqlx::SqliteConnection),
    Postgres(sqlx::PgConnection),
}

impl WriteLock {
    async fn take(url: &str) -> WriteLock {
        if url.starts_with("sqlite:") {
            let mut c = sqlx::SqliteConnection::connect(url).await.unwrap();
            sqlx::query("BEGIN IMMEDIATE")
                .execute(&mut c)
                .await
                .unwrap();
            WriteLock::Sqlite(c)
        } else {
            let mut c = sqlx::PgConnection::connect(url).await.unwrap();
            sqlx::query("BEGIN").execute(&mut c).await.unwrap();
            sqlx::query("LOCK TABLE road_snapshots, route_decisions IN EXCLUSIVE MODE")
                .execute(&mut c)
                .await
                .unwrap();
            WriteLock::Postgres(c)
        }
    }

    async fn release(self) {
        match self {
            WriteLock::Sqlite(mut c) => {
                sqlx::query("COMMIT").execute(&mut c).await.unwrap();
                c.close().await.unwrap();
            }
            WriteLock::Postgres(mut c) => {
                sqlx::query("COMMIT").execute(&mut c).await.unwrap();
                c.close().await.unwrap();
            }
        }
    }
}

async fn eventually(what: &str, mut cond: impl FnMut() -> bool) {
    let start = Instant::now();
    while !cond() {
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "timed out: {what}"
        );
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
}

#[path = "store/cases.rs"]
mod cases;
#[path = "store/recovery.rs"]
mod recovery;

// ---- SQLite paths and URLs (no database server involved) ----

#[tokio::test]
async fn a_missing_directory_is_a_clear_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("no/such/dir/agdrp.db");
    let e = Store::open(&format!("sqlite://{}", path.display()))
        .await
        .unwrap_err();
    assert!(matches!(e, StoreError::MissingDirectory { .. }), "{e:?}");
    let msg = e.to_string();
    assert!(
        msg.contains(&path.display().to_string()) && msg.contains("does not exist"),
        "{msg}"
    );
    assert!(!path.exists());
}

#[tokio::test]
async fn a_read_only_database_file_is_a_clear_error_naming_it() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("agdrp.db");
    let url = format!("sqlite://{}", path.display());
    let store = migrated(&url).await;
    store.close().await;
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o444)).unwrap();
    let e = Store::open(&url).await.unwrap_err();
    assert!(matches!(e, StoreError::ReadOnly { .. }), "{e:?}");
    let msg = e.to_string();
    assert!(
        msg.contains(&path.display().to_string()) && msg.contains("read-only"),
        "{msg}"
    );
}

#[tokio::test]
async fn a_read_only_directory_is_a_clear_error_naming_it() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let ro = dir.path().join("ro");
    std::fs::create_dir(&ro).unwrap();
    std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o555)).unwrap();
    let e = Store::open(&format!("sqlite://{}/agdrp.db", ro.display()))
        .await
        .unwrap_err();
    std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o755)).unwrap();
    let msg = e.to_string();
    assert!(matches!(e, StoreError::ReadOnly { .. }), "{e:?}");
    assert!(msg.contains(&ro.display().to_string()), "{msg}");
}

#[tokio::test]
async fn a_database_opened_read_only_serves_reads_and_refuses_writes_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("agdrp.db");
    migrated(&format!("sqlite://{}", path.display()))
        .await
        .close()
        .await;
    let store = Store::open(&format!("sqlite://{}?mode=ro", path.display()))
        .await
        .unwrap();
    // Reads work; the schema is current, so there is nothing to write.
    assert_eq!(store.counts().await.unwrap(), Counts::default());
    assert!(store.migrate().await.unwrap().is_empty());
    let e = store
        .apply(&[Write::TripStarted(trip_start(1, "v1"))])
        .await
        .unwrap_err()
        .to_string();
    assert!(
        e.contains(&path.display().to_string()) && e.contains("readonly"),
        "{e}"
    );
}

#[tokio::test]
async fn a_live_sqlite_database_backs_up_to_a_file_that_opens() {
    let dir = tempfile::tempdir().unwrap();
    let store = migrated(&format!("sqlite://{}/agdrp.db", dir.path().display())).await;
    store
        .apply(&[Write::TripStarted(trip_start(1, "v1"))])
        .await
        .unwrap();
    let copy = dir.path().join("backup.db");
    store.backup_sqlite(&copy).await.unwrap();
    let restored = Store::open(&format!("sqlite://{}", copy.display()))
        .await
        .unwrap();
    assert!(restored.migrate().await.unwrap().is_empty());
    assert_eq!(restored.counts().await.unwrap().trips, 1);
    // Not over an existing file.
    assert!(store.backup_sqlite(&copy).await.is_err());
}

#[tokio::test]
async fn an_unsupported_scheme_is_named() {
    let e = Store::open("mysql://root@localhost/agdrp")
        .await
        .unwrap_err()
        .to_string();
    assert!(e.contains("\"mysql\"") && e.contains("sqlite://"), "{e}");
    let e = Store::open("agdrp.db").await.unwrap_err().to_string();
    assert!(e.contains("unsupported scheme"), "{e}");
}

#[tokio::test]
async fn an_unreachable_postgres_server_is_a_clear_error_without_its_password() {
    let start = Instant::now();
    let e = Store::open("postgres://agdrp:s3cret@127.0.0.1:1/agdrp")
        .await
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("127.0.0.1:1") && e.contains("cannot connect") && !e.contains("s3cret"),
        "{e}"
    );
    assert!(
        start.elapsed() < Duration::from_secs(8),
        "{:?}",
        start.elapsed()
    );
}

#[test]
fn the_test_database_url_keeps_the_admin_host() {
    assert_eq!(
        with_database("postgres://postgres@127.0.0.1:55432/postgres", "x"),
        "postgres://postgres@127.0.0.1:55432/x"
    );
    assert_eq!(
        with_database("postgres://postgres@127.0.0.1:55432", "x"),
        "postgres://postgres@127.0.0.1:55432/x"
    );
    assert_eq!(
        with_database("postgres://u@h/postgres?sslmode=disable", "x"),
        "postgres://u@h/x?sslmode=disable"
    );
}

/// Unmounts the tmpfs of the full-disk test, whatever happens.
struct Unmount(std::path::PathBuf);
impl Drop for Unmount {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount")
            .arg("-l")
            .arg(&self.0)
            .status();
    }
}

/// SQLite on a disk that fills up (a 4 MiB tmpfs; mounting it needs root, which this
/// project's test machines and CI have; elsewhere it says it is skipped): the writes that hit
/// SQLITE_FULL fail, and once space is back the next batch commits at once and for real. It
/// does not reproduce the lock `benches/sqlite-full-disk` found under load (a failed
/// transaction's connection kept the write lock; src/store/write.rs now closes it): that one
/// needs the writer's concurrent load, and the bench is its check.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_write_that_hit_a_full_disk_leaves_no_lock_once_space_is_back() {
    let dir = tempfile::tempdir().unwrap();
    let mounted = std::process::Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=4m", "tmpfs"])
        .arg(dir.path())
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !mounted {
        eprintln!("skipped: mounting a tmpfs needs root");
        return;
    }
    let _unmount = Unmount(dir.path().to_path_buf());
    let url = format!("sqlite://{}/agdrp.db", dir.path().display());
    let store = migrated(&url).await;
    // Several pooled connections, so a later batch need not get the failed one back.
    let (a, b, c) = tokio::join!(store.counts(), store.counts(), store.counts());
    a.and(b).and(c).unwrap();
    let filler = dir.path().join("filler");
    {
        use std::io::Write as _;
        let mut f = std::fs::File::create(&filler).unwrap();
        while f.write_all(&[0u8; 64 * 1024]).is_ok() {}
        let _ = f.sync_all();
    }
    // Small batches, as the writer's are under load: they fit SQLite's page cache, so it is
    // the commit that finds the disk full (a failed COMMIT leaves the transaction open).
    let big: Vec<Write> = (0..20)
        .map(|i| Write::Decision(decision(i, &format!("v{i}"))))
        .collect();
    let mut failed = false;
    for _ in 0..2_000 {
        if store.apply(&big).await.is_err() {
            failed = true;
            break;
        }
    }
    assert!(failed, "a full disk fails the writes");
    std::fs::remove_file(&filler).unwrap();
    let t = Instant::now();
    store
        .apply(&[Write::TripStarted(trip_start(2, "v2"))])
        .await
        .expect("once space is back, the next batch commits");
    assert!(
        t.elapsed() < Duration::from_secs(4),
        "waited {:?}: a connection held the lock",
        t.elapsed()
    );
    for _ in 0..3 {
        store
            .apply(&big[..10])
            .await
            .expect("and the ones after it");
    }
    let other = Store::open(&url).await.unwrap();
    assert!(
        other.trip("s2").await.unwrap().is_some(),
        "committed, seen by another handle"
    );
    other.close().await;
    store.close().await;
}
