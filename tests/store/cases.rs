//! The cases `tests/store.rs` runs on each dialect: each takes the URL of a fresh, empty
//! database.

use super::*;
use std::collections::HashSet;

pub async fn migrations_apply_and_a_second_run_is_a_no_op(url: String) {
    let store = Store::open(&url).await.unwrap();
    assert_eq!(store.schema_version().await.ok().flatten(), None);
    let applied = store.migrate().await.unwrap();
    assert_eq!(
        applied,
        vec![
            AppliedMigration {
                version: 1,
                description: "init".into()
            },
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
    assert_eq!(store.schema_version().await.unwrap(), Some(4));
    assert!(store.migrate().await.unwrap().is_empty());
    assert_eq!(store.counts().await.unwrap(), Counts::default());
    // A second store on the same database agrees.
    let again = Store::open(&url).await.unwrap();
    assert!(again.migrate().await.unwrap().is_empty());
}

pub async fn a_trip_is_stored_at_attach_and_completed_by_its_first_end(url: String) {
    let store = migrated(&url).await;
    let start = trip_start(1, "v1");
    store
        .apply(&[Write::TripStarted(start.clone())])
        .await
        .unwrap();
    let open = store.trip("s1").await.unwrap().unwrap();
    assert_eq!(
        (
            open.vehicle_id.as_str(),
            open.origin.as_str(),
            open.destination.as_str()
        ),
        ("v1", "I0", "I8")
    );
    assert_eq!(open.attached_at_ms, start.attached_at_ms);
    assert_eq!((open.ended_at_ms, open.outcome, open.hops), (None, None, 0));
    assert_eq!(store.counts().await.unwrap().open_trips, 1);

    let end = TripEnd {
        session_id: "s1".into(),
        ended_at_ms: start.attached_at_ms + 95_000,
        outcome: TripOutcome::Arrived,
        travel_time_s: Some(95.25),
        hops: 7,
    };
    // A repeated start is ignored, and only the first end counts.
    let late = TripEnd {
        outcome: TripOutcome::Silent,
        ended_at_ms: end.ended_at_ms + 1,
        ..end.clone()
    };
    store
        .apply(&[
            Write::TripStarted(start.clone()),
            Write::TripEnded(end.clone()),
            Write::TripEnded(late),
            Write::TripEnded(TripEnd {
                session_id: "never-started".into(),
                ..end.clone()
            }),
        ])
        .await
        .unwrap();
    let done = store.trip("s1").await.unwrap().unwrap();
    assert_eq!(done.id, open.id);
    assert_eq!(done.ended_at_ms, Some(end.ended_at_ms));
    assert_eq!(done.outcome, Some(TripOutcome::Arrived));
    assert_eq!(done.travel_time_s, Some(95.25));
    assert_eq!(done.hops, 7);
    let counts = store.counts().await.unwrap();
    assert_eq!((counts.trips, counts.open_trips), (1, 0));
    assert_eq!(store.trip("never-started").await.unwrap(), None);
    // A trip started and ended in one batch is complete.
    store
        .apply(&[
            Write::TripEnded(TripEnd {
                session_id: "s2".into(),
                outcome: TripOutcome::Shutdown,
                travel_time_s: None,
                ..end
            }),
            Write::TripStarted(trip_start(2, "v2")),
        ])
        .await
        .unwrap();
    let t2 = store.trip("s2").await.unwrap().unwrap();
    assert_eq!(t2.outcome, Some(TripOutcome::Shutdown));
    assert_eq!(t2.travel_time_s, None);
    let json = serde_json::to_value(&t2).unwrap();
    assert_eq!(json["outcome"], "shutdown");
}

pub async fn decisions_filter_by_vehicle_and_time(url: String) {
    let store = migrated(&url).await;
    let mut batch = Vec::new();
    for i in 0..30 {
        batch.push(Write::Decision(decision(i, ["v1", "v2", "v3"][i % 3])));
    }
    store.apply(&batch).await.unwrap();
    let q = |vehicle: Option<&str>, since: Option<i64>, until: Option<i64>| DecisionQuery {
        vehicle_id: vehicle.map(String::from),
        since_ms: since,
        until_ms: until,
        page_size: 100,
        page_token: None,
    };
    let v1 = store.decisions(&q(Some("v1"), None, None)).await.unwrap();
    assert_eq!(v1.items.len(), 10);
    assert!(v1.items.iter().all(|d| d.vehicle_id == "v1"));
    assert!(
        v1.items.windows(2).all(|w| w[0].id > w[1].id),
        "newest first"
    );
    assert_eq!(v1.next_page_token, None);
    // Slots 10..20 are decided at T0 + 10 s .. T0 + 20 s (until is exclusive).
    let window = store
        .decisions(&q(None, Some(T0 + 10_000), Some(T0 + 20_000)))
        .await
        .unwrap();
    let mut slots: Vec<u64> = window.items.iter().map(|d| d.slot).collect();
    slots.sort();
    assert_eq!(slots, (10..20).collect::<Vec<u64>>());
    let both = store
        .decisions(&q(Some("v2"), Some(T0 + 10_000), Some(T0 + 20_000)))
        .await
        .unwrap();
    let slots: HashSet<u64> = both.items.iter().map(|d| d.slot).collect();
    assert_eq!(slots, HashSet::from([10, 13, 16, 19]));
    assert!(store
        .decisions(&q(Some("nobody"), None, None))
        .await
        .unwrap()
        .items
        .is_empty());
    // Every field comes back as written.
    let d = &both.items.iter().find(|d| d.slot == 13).unwrap();
    let w = decision(13, "v2");
    assert_eq!(
        (
            d.session_id.as_str(),
            d.intersection.as_str(),
            d.link.as_str()
        ),
        (
            w.session_id.as_str(),
            w.intersection.as_str(),
            w.link.as_str()
        )
    );
    assert_eq!(d.decided_at_ms, w.decided_at_ms);
    assert_eq!(d.estimated_link_s, Some(w.estimated_link_s));
    assert_eq!(d.estimated_remaining_s, Some(60.0));
    assert_eq!(d.uncertainty_s, Some(1.5));
    assert_eq!(
        (d.policy.as_str(), d.latency_us, d.fallback),
        ("aoi-aware", 120, false)
    );
    assert!(v1.items.iter().any(|d| d.fallback), "slot 0 fell back");
    // Trips filter the same way on their attach time.
    let trips: Vec<Write> = (0..9)
        .map(|i| Write::TripStarted(trip_start(i, ["a", "b", "c"][i % 3])))
        .collect();
    store.apply(&trips).await.unwrap();
    let page = store
        .trips(&TripQuery {
            vehicle_id: Some("a".into()),
            since_ms: Some(T0 + 1),
            ..Default::default()
        })
        .await
        .unwrap();
    let ids: Vec<&str> = page.items.iter().map(|t| t.session_id.as_str()).collect();
    assert_eq!(ids, ["s6", "s3"]);
}

pub async fn paging_visits_every_row_exactly_once_while_rows_are_added(url: String) {
    let store = migrated(&url).await;
    let batch: Vec<Write> = (0..53)
        .map(|i| Write::Decision(decision(i, if i % 2 == 0 { "even" } else { "odd" })))
        .collect();
    store.apply(&batch).await.unwrap();
    let all_before: HashSet<i64> = store
        .decisions(&DecisionQuery {
            page_size: 1000,
            ..Default::default()
        })
        .await
        .unwrap()
        .items
        .iter()
        .map(|d| d.id)
        .collect();
    assert_eq!(all_before.len(), 53);
    let mut seen = Vec::new();
    let mut token = None;
    let mut pages = 0;
    loop {
        let page = store
            .decisions(&DecisionQuery {
                page_size: 10,
                page_token: token.clone(),
                ..Default::default()
            })
            .await
            .unwrap();
        assert!(page.items.len() <= 10);
        seen.extend(page.items.iter().map(|d| d.id));
        pages += 1;
        // Rows written while paging are not visited (they are newer than the cursor).
        store
            .apply(&[Write::Decision(decision(100 + pages, "even"))])
            .await
            .unwrap();
        match page.next_page_token {
            Some(t) => token = Some(t),
            None => break,
        }
    }
    assert_eq!(pages, 6);
    assert_eq!(seen.len(), 53);
    assert_eq!(seen.iter().copied().collect::<HashSet<i64>>(), all_before);
    assert!(seen.windows(2).all(|w| w[0] > w[1]), "newest first");
    // With a filter, and a page size that divides the rows exactly (no empty last page).
    let mut even = 0;
    let mut token = None;
    loop {
        let page = store
            .decisions(&DecisionQuery {
                vehicle_id: Some("odd".into()),
                page_size: 13,
                page_token: token,
                ..Default::default()
            })
            .await
            .unwrap();
        assert!(!page.items.is_empty());
        assert!(page.items.iter().all(|d| d.vehicle_id == "odd"));
        even += page.items.len();
        token = page.next_page_token;
        if token.is_none() {
            break;
        }
    }
    assert_eq!(even, 26);
    // Trips page the same way.
    let trips: Vec<Write> = (0..25)
        .map(|i| Write::TripStarted(trip_start(i, "v")))
        .collect();
    store.apply(&trips).await.unwrap();
    let mut ids = HashSet::new();
    let mut token = None;
    loop {
        let page = store
            .trips(&TripQuery {
                page_size: 4,
                page_token: token,
                ..Default::default()
            })
            .await
            .unwrap();
        for t in &page.items {
            assert!(ids.insert(t.id), "trip {} visited twice", t.id);
        }
        token = page.next_page_token;
        if token.is_none() {
            break;
        }
    }
    assert_eq!(ids.len(), 25);
}

pub async fn a_bad_page_token_or_page_size_is_a_clear_error(url: String) {
    let store = migrated(&url).await;
    let batch: Vec<Write> = (0..5)
        .map(|i| Write::TripStarted(trip_start(i, "v")))
        .collect();
    store.apply(&batch).await.unwrap();
    let e = store
        .trips(&TripQuery {
            page_token: Some("not-a-token!".into()),
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert!(matches!(e, StoreError::BadPageToken { .. }), "{e:?}");
    let msg = e.to_string();
    assert!(
        msg.contains("page_token") && msg.contains("not-a-token!"),
        "{msg}"
    );
    // A token of another listing is refused too.
    let page = store
        .trips(&TripQuery {
            page_size: 2,
            ..Default::default()
        })
        .await
        .unwrap();
    let token = page.next_page_token.unwrap();
    let e = store
        .decisions(&DecisionQuery {
            page_token: Some(token),
            ..Default::default()
        })
        .await
        .unwrap_err()
        .to_string();
    assert!(e.contains("another listing"), "{e}");
    let e = store
        .decisions(&DecisionQuery {
            page_size: MAX_PAGE_SIZE + 1,
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert!(
        matches!(
            e,
            StoreError::InvalidArgument {
                field: "page_size",
                ..
            }
        ),
        "{e:?}"
    );
}

pub async fn policy_versions_record_loads_and_unloads_in_order(url: String) {
    let store = migrated(&url).await;
    let load = |name: &str, at: i64| {
        Write::PolicyLoaded(PolicyVersion {
            name: name.into(),
            algorithm: "sac".into(),
            file_sha256: Some(format!("{at:064x}")),
            loaded_at_ms: at,
        })
    };
    let unload = |name: &str, at: i64| Write::PolicyUnloaded {
        name: name.into(),
        unloaded_at_ms: at,
    };
    // A swap and back within one batch: each unload closes the version open at that point.
    store
        .apply(&[
            load("p", 1),
            unload("p", 2),
            load("q", 2),
            unload("q", 3),
            load("p", 3),
        ])
        .await
        .unwrap();
    let v = store.policy_versions().await.unwrap();
    let rows: Vec<(&str, i64, Option<i64>)> = v
        .iter()
        .map(|p| (p.name.as_str(), p.loaded_at_ms, p.unloaded_at_ms))
        .collect();
    assert_eq!(
        rows,
        [("p", 3, None), ("q", 2, Some(3)), ("p", 1, Some(2))],
        "newest first"
    );
    assert_eq!(v[0].file_sha256.as_deref(), Some(&*format!("{:064x}", 3)));
    assert_eq!(v[0].algorithm, "sac");
}

pub async fn the_latest_road_snapshot_comes_back_whole_with_non_finite_values_as_null(url: String) {
    let store = migrated(&url).await;
    assert!(store.latest_road_snapshot().await.unwrap().is_empty());
    let mut latest = snapshot(20, 24);
    latest[3].travel_time_s = f64::INFINITY;
    store
        .apply(&[
            Write::Snapshot(snapshot(10, 24)),
            Write::Snapshot(latest.clone()),
        ])
        .await
        .unwrap();
    let rows = store.latest_road_snapshot().await.unwrap();
    assert_eq!(rows.len(), 24);
    assert!(rows
        .iter()
        .all(|r| r.slot == 20 && r.taken_at_ms == latest[0].taken_at_ms));
    assert_eq!(rows[3].link, "L03");
    assert_eq!(rows[3].travel_time_s, None);
    assert_eq!(rows[4].travel_time_s, Some(12.5));
    assert_eq!(
        (rows[5].flow, rows[5].capacity, rows[5].aoi_slots),
        (5.0, 20.0, 3.0)
    );
    assert_eq!(store.counts().await.unwrap().road_snapshot_rows, 48);
    // NaN estimates of a decision are NULL too (JSON has no NaN).
    let mut d = decision(1, "v");
    d.uncertainty_s = f64::NAN;
    store.apply(&[Write::Decision(d)]).await.unwrap();
    let page = store.decisions(&DecisionQuery::default()).await.unwrap();
    assert_eq!(page.items[0].uncertainty_s, None);
}

pub async fn the_writer_flushes_ten_thousand_accepted_decisions_on_close(url: String) {
    let store = migrated(&url).await;
    let registry = Registry::new();
    let (writer, task) = StoreWriter::spawn(store.clone(), fast_writer(256), &registry);
    let mut producers = Vec::new();
    for p in 0..4 {
        let w = writer.clone();
        producers.push(tokio::spawn(async move {
            let vehicle = format!("v{p}");
            assert_eq!(
                w.record(Write::TripStarted(trip_start(p, &vehicle))).await,
                Recorded::Queued
            );
            for i in 0..2500 {
                assert_eq!(
                    w.record(Write::Decision(decision(i, &vehicle))).await,
                    Recorded::Queued
                );
            }
        }));
    }
    for p in producers {
        p.await.unwrap();
    }
    // Close at once: most of the decisions are still queued or in flight.
    writer.clone().close();
    assert_eq!(
        writer.record(Write::Decision(decision(0, "late"))).await,
        Recorded::Closed
    );
    let stats = task.await.unwrap().unwrap();
    assert_eq!(stats.written.decision, 10_000);
    assert_eq!(stats.written.trip_started, 4);
    assert_eq!(stats.lost.total(), 0);
    assert_eq!(
        stats.dropped.decision, 1,
        "the one recorded after the close"
    );
    let counts = store.counts().await.unwrap();
    assert_eq!((counts.decisions, counts.trips), (10_000, 4));
    assert_eq!(
        metric(&registry, "agdrp_store_writes_total", Some("decision")),
        10_000.0
    );
    assert_eq!(metric(&registry, "agdrp_store_queue_depth", None), 0.0);
    assert!(stats.batches >= 10_004 / 500, "{stats:?}");
}

pub async fn dropping_every_writer_flushes_and_ends_the_writer(url: String) {
    let store = migrated(&url).await;
    let (writer, task) = StoreWriter::spawn(
        store.clone(),
        WriterConfig {
            flush_interval: Duration::from_secs(3600),
            ..fast_writer(64)
        },
        &Registry::new(),
    );
    let other = writer.clone();
    for i in 0..10 {
        other.record(Write::Decision(decision(i, "v"))).await;
    }
    drop(other);
    writer.record(Write::Snapshot(snapshot(1, 5))).await;
    drop(writer);
    // No wait for the (hour-long) flush interval: the end of the queue ends the batch.
    let stats = tokio::time::timeout(Duration::from_secs(20), task)
        .await
        .expect("the writer ends when every handle is gone")
        .unwrap()
        .unwrap();
    assert_eq!((stats.written.decision, stats.written.snapshot), (10, 5));
    assert_eq!(store.counts().await.unwrap().decisions, 10);
}

pub async fn a_full_queue_drops_snapshots_but_makes_decisions_wait(url: String) {
    let store = migrated(&url).await;
    let registry = Registry::new();
    let (writer, task) = StoreWriter::spawn(
        store.clone(),
        WriterConfig {
            capacity: 4,
            max_batch: 1,
            flush_interval: Duration::ZERO,
        },
        &registry,
    );
    let lock = WriteLock::take(&url).await;
    // The writer takes the first snapshot and waits on the lock; four more fill the queue.
    assert_eq!(
        writer.record(Write::Snapshot(snapshot(0, 3))).await,
        Recorded::Queued
    );
    eventually("the writer takes the first write", || {
        writer.queue_depth() == 0
    })
    .await;
    for s in 1..=4 {
        assert_eq!(
            writer.record(Write::Snapshot(snapshot(s, 3))).await,
            Recorded::Queued
        );
    }
    for s in 5..=9 {
        assert_eq!(
            writer.record(Write::Snapshot(snapshot(s, 3))).await,
            Recorded::Dropped
        );
    }
    assert_eq!(
        metric(&registry, "agdrp_store_dropped_total", Some("snapshot")),
        15.0
    );
    assert_eq!(writer.queue_depth(), 4);
    // Decisions are never dropped: they wait for room.
    let w = writer.clone();
    let decisions = tokio::spawn(async move {
        for i in 0..20 {
            assert_eq!(
                w.record(Write::Decision(decision(i, "v"))).await,
                Recorded::Queued
            );
        }
    });
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert!(
        !decisions.is_finished(),
        "decisions wait while the queue is full"
    );
    lock.release().await;
    tokio::time::timeout(Duration::from_secs(20), decisions)
        .await
        .expect("decisions go through once the database takes writes")
        .unwrap();
    writer.close();
    let stats = task.await.unwrap().unwrap();
    assert_eq!(stats.written.decision, 20);
    assert_eq!(stats.written.snapshot, 15);
    assert_eq!(stats.dropped.snapshot, 15);
    assert_eq!(stats.dropped.decision, 0);
    let counts = store.counts().await.unwrap();
    assert_eq!((counts.decisions, counts.road_snapshot_rows), (20, 15));
    for name in [
        "agdrp_store_writes_total",
        "agdrp_store_dropped_total",
        "agdrp_store_lost_total",
        "agdrp_store_write_errors_total",
        "agdrp_store_queue_depth",
        "agdrp_store_queue_capacity",
    ] {
        metric(&registry, name, None);
    }
    assert!(registry
        .gather()
        .iter()
        .any(|f| f.name() == "agdrp_store_batch_duration_seconds"));
}

pub async fn data_survives_reopening_the_store(url: String) {
    {
        let store = migrated(&url).await;
        let (writer, task) = StoreWriter::spawn(store.clone(), fast_writer(16), &Registry::new());
        writer.record(Write::TripStarted(trip_start(1, "v1"))).await;
        for i in 0..100 {
            writer.record(Write::Decision(decision(i, "v1"))).await;
        }
        writer
            .record(Write::TripEnded(TripEnd {
                session_id: "s1".into(),
                ended_at_ms: T0 + 200_000,
                outcome: TripOutcome::Detached,
                travel_time_s: None,
                hops: 100,
            }))
            .await;
        writer.close();
        task.await.unwrap().unwrap();
        store.close().await;
    }
    // A new process: open, migrate (nothing to do), read.
    let store = Store::open(&url).await.unwrap();
    assert!(store.migrate().await.unwrap().is_empty());
    let t = store.trip("s1").await.unwrap().unwrap();
    assert_eq!((t.outcome, t.hops), (Some(TripOutcome::Detached), 100));
    assert_eq!(store.counts().await.unwrap().decisions, 100);
    // New rows continue after the old ones.
    store
        .apply(&[Write::Decision(decision(500, "v1"))])
        .await
        .unwrap();
    let page = store.decisions(&DecisionQuery::default()).await.unwrap();
    assert_eq!(page.items[0].slot, 500);
    assert_eq!(page.items.len(), 100, "default page size");
    assert!(page.next_page_token.is_some());
}

pub async fn an_unreachable_database_is_retried_then_counted_as_lost(url: String) {
    let store = migrated(&url).await;
    let registry = Registry::new();
    let retry = RetryPolicy {
        attempts: Some(3),
        initial_backoff: Duration::from_millis(1),
        max_backoff: Duration::from_millis(5),
        ..RetryPolicy::default()
    };
    let (writer, task) =
        StoreWriter::spawn_with_retry(store.clone(), fast_writer(64), retry, &registry);
    // The database goes away under the writer.
    store.close().await;
    for i in 0..10 {
        assert_eq!(
            writer.record(Write::Decision(decision(i, "v"))).await,
            Recorded::Queued
        );
    }
    writer.close();
    let e = task.await.unwrap().unwrap_err();
    let StoreError::WritesLost(stats) = &e else {
        panic!("{e:?}")
    };
    assert_eq!(stats.lost.decision, 10);
    assert_eq!(stats.written.total(), 0);
    assert!(stats.write_errors >= 3, "{stats:?}");
    assert!(e.to_string().contains("lost 10"), "{e}");
    assert_eq!(
        metric(&registry, "agdrp_store_lost_total", Some("decision")),
        10.0
    );
    assert!(metric(&registry, "agdrp_store_write_errors_total", None) >= 3.0);
    let reopened = Store::open(&url).await.unwrap();
    assert_eq!(reopened.counts().await.unwrap().decisions, 0);
}

pub async fn a_row_the_database_refuses_is_lost_alone_and_its_batch_is_written(url: String) {
    let store = migrated(&url).await;
    let registry = Registry::new();
    let (writer, task) = StoreWriter::spawn(
        store.clone(),
        WriterConfig {
            flush_interval: Duration::from_millis(200),
            ..fast_writer(64)
        },
        &registry,
    );
    // SQLite stores NaN as NULL (flow is NOT NULL); PostgreSQL refuses a NUL in text.
    let mut poison = snapshot(1, 1);
    poison[0].flow = f64::NAN;
    poison[0].link = "L\0".into();
    for i in 0..5 {
        writer.record(Write::Decision(decision(i, "v"))).await;
    }
    writer.record(Write::Snapshot(poison)).await;
    for i in 5..10 {
        writer.record(Write::Decision(decision(i, "v"))).await;
    }
    writer.close();
    let e = task.await.unwrap().unwrap_err();
    let StoreError::WritesLost(stats) = e else {
        panic!("{e:?}")
    };
    assert_eq!(stats.lost.total(), 1);
    assert_eq!(stats.lost.snapshot, 1);
    assert_eq!(stats.written.decision, 10);
    assert_eq!(store.counts().await.unwrap().decisions, 10);
    assert_eq!(
        metric(&registry, "agdrp_store_lost_total", Some("snapshot")),
        1.0
    );
}
