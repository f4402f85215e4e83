//! Cases for what survives a crash: the start-up reconciliation, the migration that brought
//! its outcome, commit acknowledgements, retries across an outage, and retention. Each takes
//! the URL of a fresh, empty database.

use super::*;

fn end(session: &str, at_ms: i64, outcome: TripOutcome) -> TripEnd {
    TripEnd {
        session_id: session.into(),
        ended_at_ms: at_ms,
        outcome,
        travel_time_s: None,
        hops: 0,
    }
}

fn policy(name: &str, at_ms: i64) -> PolicyVersion {
    PolicyVersion {
        name: name.into(),
        algorithm: "analytic".into(),
        file_sha256: None,
        loaded_at_ms: at_ms,
    }
}

pub async fn a_crash_left_open_trips_and_policies_are_closed_as_interrupted_at_their_last_sign_of_life(
    url: String,
) {
    let store = migrated(&url).await;
    let mut d = decision(40, "v1");
    d.session_id = "s1".into();
    store
        .apply(&[
            Write::PolicyLoaded(policy("aoi-aware", T0)),
            Write::TripStarted(trip_start(1, "v1")),
            Write::TripStarted(trip_start(2, "v2")),
            Write::TripStarted(trip_start(3, "v3")),
            Write::Decision(d.clone()),
            Write::TripEnded(end("s3", T0 + 9_000, TripOutcome::Arrived)),
        ])
        .await
        .unwrap();
    // The process dies here: s1 and s2 and the policy are open. The next start:
    let r = store.reconcile().await.unwrap();
    assert_eq!(
        r,
        Reconciled {
            trips: 2,
            policy_versions: 1
        }
    );
    let s1 = store.trip("s1").await.unwrap().unwrap();
    assert_eq!(s1.outcome, Some(TripOutcome::Interrupted));
    assert_eq!(s1.ended_at_ms, Some(d.decided_at_ms), "its last decision");
    let s2 = store.trip("s2").await.unwrap().unwrap();
    assert_eq!(
        (s2.outcome, s2.ended_at_ms),
        (Some(TripOutcome::Interrupted), Some(s2.attached_at_ms)),
        "no decision: its attach"
    );
    let s3 = store.trip("s3").await.unwrap().unwrap();
    assert_eq!(
        s3.outcome,
        Some(TripOutcome::Arrived),
        "an ended trip is left alone"
    );
    let v = store.policy_versions().await.unwrap();
    assert_eq!(
        v[0].unloaded_at_ms,
        Some(d.decided_at_ms),
        "the newest record"
    );
    assert_eq!(store.counts().await.unwrap().open_trips, 0);
    // Idempotent: a second start finds nothing; a late end of an interrupted trip is ignored.
    assert!(store.reconcile().await.unwrap().is_empty());
    store
        .apply(&[Write::TripEnded(end(
            "s1",
            T0 + 99_000,
            TripOutcome::Detached,
        ))])
        .await
        .unwrap();
    let s1 = store.trip("s1").await.unwrap().unwrap();
    assert_eq!(s1.outcome, Some(TripOutcome::Interrupted));
}

pub async fn migration_2_keeps_every_version_1_row_and_allows_interrupted(url: String) {
    // A database at schema version 1, with rows, as an older binary left it.
    let dialect = if url.starts_with("sqlite:") {
        "sqlite"
    } else {
        "postgres"
    };
    let only_v1 = tempfile::tempdir().unwrap();
    std::fs::copy(
        format!(
            "{}/migrations/{dialect}/0001_init.sql",
            env!("CARGO_MANIFEST_DIR")
        ),
        only_v1.path().join("0001_init.sql"),
    )
    .unwrap();
    let v1 = sqlx::migrate::Migrator::new(only_v1.path()).await.unwrap();
    {
        let store = Store::open(&url).await.unwrap();
        store.close().await;
    }
    let insert = "INSERT INTO trips (session_id, vehicle_id, origin, destination, attached_at_ms, \
         ended_at_ms, outcome, hops) VALUES ('old-1', 'v', 'I0', 'I8', 5, 9, 'arrived', 3), \
         ('old-2', 'v', 'I0', 'I8', 6, NULL, NULL, 0)";
    if dialect == "sqlite" {
        let pool = sqlx::SqlitePool::connect(&url).await.unwrap();
        v1.run(&pool).await.unwrap();
        sqlx::query(insert).execute(&pool).await.unwrap();
        pool.close().await;
    } else {
        let pool = sqlx::PgPool::connect(&url).await.unwrap();
        v1.run(&pool).await.unwrap();
        sqlx::query(insert).execute(&pool).await.unwrap();
        pool.close().await;
    }
    let store = Store::open(&url).await.unwrap();
    assert_eq!(store.schema_version().await.unwrap(), Some(1));
    let applied = store.migrate().await.unwrap();
    assert_eq!(
        applied,
        vec![
            AppliedMigration {
                version: 2,
                description: "recovery".into()
            },
            AppliedMigration {
                version: 3,
                description: "cells".into()
            },
            AppliedMigration {
                version: 4,
                description: "segments".into()
            }
        ]
    );
    let old = store.trip("old-1").await.unwrap().unwrap();
    assert_eq!(
        (old.id, old.outcome, old.hops),
        (1, Some(TripOutcome::Arrived), 3)
    );
    assert_eq!(store.reconcile().await.unwrap().trips, 1);
    let open = store.trip("old-2").await.unwrap().unwrap();
    assert_eq!((open.id, open.outcome), (2, Some(TripOutcome::Interrupted)));
    // Ids go on after the old ones.
    store
        .apply(&[Write::TripStarted(trip_start(7, "w"))])
        .await
        .unwrap();
    assert_eq!(store.trip("s7").await.unwrap().unwrap().id, 3);
}

pub async fn a_commit_is_acknowledged_only_once_its_row_can_be_read(url: String) {
    let store = migrated(&url).await;
    let (writer, task) = StoreWriter::spawn(store.clone(), fast_writer(64), &Registry::new());
    let mut acks = Vec::new();
    for i in 0..20 {
        let (tx, rx) = tokio::sync::oneshot::channel();
        writer
            .record_acked(Write::TripStarted(trip_start(i, "v")), Some(tx))
            .await;
        acks.push((i, rx));
    }
    for (i, rx) in acks {
        assert_eq!(rx.await.unwrap(), Ok(()));
        assert!(store.trip(&format!("s{i}")).await.unwrap().is_some());
    }
    writer.close();
    task.await.unwrap().unwrap();
    // After the close, an acknowledged write is refused at once.
    let (writer, task) = StoreWriter::spawn(store.clone(), fast_writer(64), &Registry::new());
    writer.clone().close();
    let (tx, rx) = tokio::sync::oneshot::channel();
    assert_eq!(
        writer
            .record_acked(Write::TripStarted(trip_start(99, "v")), Some(tx))
            .await,
        Recorded::Closed
    );
    assert_eq!(rx.await.unwrap(), Err(NotCommitted::Closed));
    task.await.unwrap().unwrap();
}

pub async fn an_outage_is_retried_until_the_database_answers_and_nothing_is_lost(url: String) {
    let store = migrated(&url).await;
    let registry = Registry::new();
    let retry = RetryPolicy {
        initial_backoff: Duration::from_millis(10),
        max_backoff: Duration::from_millis(50),
        ..RetryPolicy::default()
    };
    let (writer, task) =
        StoreWriter::spawn_with_retry(store.clone(), fast_writer(64), retry, &registry);
    let lock = WriteLock::take(&url).await;
    let (tx, rx) = tokio::sync::oneshot::channel();
    writer
        .record_acked(Write::Decision(decision(0, "v")), Some(tx))
        .await;
    for i in 1..30 {
        writer.record(Write::Decision(decision(i, "v"))).await;
    }
    // Longer than SQLite's 5 s busy timeout: at least one try fails there and is retried.
    tokio::time::sleep(Duration::from_millis(5_500)).await;
    lock.release().await;
    assert_eq!(rx.await.unwrap(), Ok(()));
    writer.close();
    let stats = task.await.unwrap().unwrap();
    assert_eq!(stats.written.decision, 30);
    assert_eq!(stats.lost.total(), 0);
    assert_eq!(store.counts().await.unwrap().decisions, 30);
}

pub async fn a_dead_database_fails_the_waiting_commits_once_the_drain_timeout_passes(url: String) {
    let store = migrated(&url).await;
    let registry = Registry::new();
    let retry = RetryPolicy {
        initial_backoff: Duration::from_millis(10),
        max_backoff: Duration::from_millis(50),
        drain_timeout: Duration::from_millis(300),
        ..RetryPolicy::default()
    };
    let (writer, task) =
        StoreWriter::spawn_with_retry(store.clone(), fast_writer(64), retry, &registry);
    store.close().await;
    let (tx, rx) = tokio::sync::oneshot::channel();
    writer
        .record_acked(Write::TripStarted(trip_start(1, "v")), Some(tx))
        .await;
    // Retried while the writer is open, whatever the count.
    tokio::time::sleep(Duration::from_millis(400)).await;
    assert!(metric(&registry, "agdrp_store_write_errors_total", None) >= 3.0);
    assert_eq!(
        metric(&registry, "agdrp_store_lost_total", Some("trip_started")),
        0.0
    );
    let closed_at = Instant::now();
    writer.close();
    assert_eq!(rx.await.unwrap(), Err(NotCommitted::Lost));
    assert!(
        closed_at.elapsed() < Duration::from_secs(8),
        "{:?}",
        closed_at.elapsed()
    );
    let e = task.await.unwrap().unwrap_err();
    assert!(matches!(e, StoreError::WritesLost(_)), "{e:?}");
    assert_eq!(
        metric(&registry, "agdrp_store_lost_total", Some("trip_started")),
        1.0
    );
}

pub async fn rows_the_caller_could_not_queue_are_counted_lost(url: String) {
    let store = migrated(&url).await;
    let registry = Registry::new();
    let (writer, task) = StoreWriter::spawn(store, fast_writer(8), &registry);
    writer.count_lost(WriteKind::Decision, 3);
    writer.close();
    let StoreError::WritesLost(stats) = task.await.unwrap().unwrap_err() else {
        panic!("expected lost writes")
    };
    assert_eq!(stats.lost.decision, 3);
    assert_eq!(
        metric(&registry, "agdrp_store_lost_total", Some("decision")),
        3.0
    );
}

pub async fn retention_deletes_old_rows_in_chunks_and_never_an_open_trip(url: String) {
    let store = migrated(&url).await;
    let day = 86_400_000i64;
    let now = T0 + 40 * day;
    let mut writes = Vec::new();
    // Decisions and snapshots from day 0 to day 39; trips started on days 0..9, odd ones open.
    for i in 0..40usize {
        let mut d = decision(i, "v");
        d.decided_at_ms = T0 + i as i64 * day;
        writes.push(Write::Decision(d));
        let mut s = snapshot(i as u64, 3);
        for r in &mut s {
            r.taken_at_ms = T0 + i as i64 * day;
        }
        writes.push(Write::Snapshot(s));
    }
    for i in 0..10usize {
        let mut t = trip_start(i, "v");
        t.attached_at_ms = T0 + i as i64 * day;
        writes.push(Write::TripStarted(t));
        if i % 2 == 0 {
            writes.push(Write::TripEnded(end(
                &format!("s{i}"),
                T0 + i as i64 * day + 1,
                TripOutcome::Arrived,
            )));
        }
    }
    writes.push(Write::PolicyLoaded(policy("a", T0)));
    writes.push(Write::PolicyUnloaded {
        name: "a".into(),
        unloaded_at_ms: T0 + day,
    });
    writes.push(Write::PolicyLoaded(policy("b", T0 + day)));
    store.apply(&writes).await.unwrap();

    // The defaults keep trips and policy versions.
    let r = Retention {
        chunk: 4,
        ..Retention::default()
    };
    let p = store.prune(&r, now).await.unwrap();
    // Older than 30 days: days 0..=9 (the cutoff, day 10, is kept); 7 days: days 0..=32.
    assert_eq!(p.route_decisions, 10);
    assert_eq!(p.road_snapshots, 33 * 3);
    assert_eq!((p.trips, p.policy_versions), (0, 0));
    let c = store.counts().await.unwrap();
    assert_eq!(
        (c.decisions, c.road_snapshot_rows, c.trips),
        (30, 7 * 3, 10)
    );
    // Asked for: trips older than 35 days, only the ended ones; unloaded policies.
    let r = Retention {
        trips: Some(Duration::from_secs(35 * 86_400)),
        policy_versions: Some(Duration::from_secs(30 * 86_400)),
        chunk: 1,
        ..Retention::default()
    };
    let p = store.prune(&r, now).await.unwrap();
    assert_eq!(p.trips, 3, "s0, s2 and s4 ended before day 5");
    assert_eq!(p.policy_versions, 1, "the unloaded one");
    for open in ["s1", "s3"] {
        assert!(
            store.trip(open).await.unwrap().is_some(),
            "{open} is open and kept"
        );
    }
    assert_eq!(
        store.prune(&r, now).await.unwrap().total(),
        0,
        "nothing left to do"
    );
}

pub async fn cells_sharing_a_database_reconcile_only_their_own_open_rows(url: String) {
    let zero = migrated(&url).await;
    let one = Store::open(&url).await.unwrap().for_cell(1);
    let mut resumable = trip_start(2, "v2");
    resumable.token_sha256 = Some("ab".repeat(32));
    zero.apply(&[
        Write::PolicyLoaded(policy("aoi-aware", T0)),
        Write::TripStarted(trip_start(1, "v1")),
    ])
    .await
    .unwrap();
    one.apply(&[
        Write::PolicyLoaded(policy("aoi-aware", T0)),
        Write::TripStarted(resumable),
        Write::TripStarted(trip_start(3, "v3")),
    ])
    .await
    .unwrap();
    // Cell 1 restarts: only its own rows are looked at.
    assert_eq!(
        one.open_trips().await.unwrap().len(),
        1,
        "its resumable trip"
    );
    assert!(
        zero.open_trips().await.unwrap().is_empty(),
        "cell 0 kept no digest"
    );
    let r = one.reconcile().await.unwrap();
    assert_eq!(
        r,
        Reconciled {
            trips: 2,
            policy_versions: 1
        }
    );
    let s1 = zero.trip("s1").await.unwrap().unwrap();
    assert_eq!(s1.ended_at_ms, None, "cell 0's live trip is untouched");
    assert_eq!(
        one.trip("s3").await.unwrap().unwrap().outcome,
        Some(TripOutcome::Interrupted)
    );
    // Cell 0's policy is still loaded: its own reconciliation closes it and its trip.
    let r = zero.reconcile().await.unwrap();
    assert_eq!(
        r,
        Reconciled {
            trips: 1,
            policy_versions: 1
        }
    );
    assert_eq!(one.reconcile().await.unwrap(), Reconciled::default());
}
