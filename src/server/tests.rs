//! Unit tests of the live cell without the network: slot ticks, grant bookkeeping, silence,
//! and the checks of a vehicle's credential and reports.

use super::cell::Report;
use super::identity::Caller;
use super::{CellError, CellHandle, ServerConfig};
use crate::model::Position;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

fn cell(edit: impl FnOnce(&mut ServerConfig)) -> CellHandle {
    let mut cfg = ServerConfig::new(crate::cli::load_scenario("tiny").unwrap());
    edit(&mut cfg);
    CellHandle::new(cfg).unwrap()
}

fn report_on(slot: u64, rb: u32, seq: u64, cell: &CellHandle) -> Report {
    Report {
        position: Position::At(cell.network().intersection_by_name("r0c0").unwrap()),
        speed_mps: 0.0,
        vehicle_time_ms: SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .unwrap()
            .as_millis() as i64,
        slot,
        rb,
        seq,
    }
}

/// Attaches `id` and returns the caller that speaks for it (its session token).
async fn attach(c: &CellHandle, id: &str, from: &str, to: &str) -> Caller {
    let a = c.attach(id, from, to, &Caller::default()).await.unwrap();
    Caller::bearer(a.token.expose())
}

#[tokio::test]
async fn each_slot_grants_every_rb_to_distinct_attached_vehicles() {
    let c = cell(|_| {});
    let mut rx = Vec::new();
    for i in 0..5 {
        let who = attach(&c, &format!("v{i}"), "r0c0", "r1c2").await;
        rx.push(c.subscribe(&format!("v{i}"), &who).unwrap());
    }
    for slot in 0..10 {
        assert_eq!(c.tick().unwrap(), slot);
        let got: Vec<_> = rx.iter_mut().filter_map(|r| r.try_recv().ok()).collect();
        assert_eq!(got.len(), 2, "tiny has 2 RBs");
        assert_ne!(got[0].rb, got[1].rb);
        assert!(got.iter().all(|g| g.slot == slot));
    }
}

#[tokio::test]
async fn a_grant_carries_one_report_and_expires_after_the_grace() {
    let c = cell(|cfg| cfg.grant_grace_slots = 2);
    let who = attach(&c, "v", "r0c0", "r1c2").await;
    let mut rx = c.subscribe("v", &who).unwrap();
    c.tick().unwrap();
    let g = rx.try_recv().unwrap();
    let ok = c
        .report("v", &report_on(g.slot, g.rb, 1, &c), &who)
        .await
        .unwrap();
    assert_eq!(ok.aoi_slots, 0);
    let again = c.report("v", &report_on(g.slot, g.rb, 2, &c), &who).await;
    assert!(matches!(again, Err(CellError::FailedPrecondition(r)) if r.contains("already")));
    for _ in 0..3 {
        c.tick().unwrap();
    }
    let late = c.report("v", &report_on(g.slot, g.rb, 3, &c), &who).await;
    assert!(matches!(late, Err(CellError::FailedPrecondition(r)) if r.contains("expired")));
    assert_eq!(c.metrics().reports_refused_total(), 2);
}

#[tokio::test]
async fn a_vehicle_silent_past_the_timeout_is_detached() {
    let c = cell(|cfg| cfg.silence_timeout = Duration::from_millis(50));
    let quiet = attach(&c, "quiet", "r0c0", "r1c2").await;
    let chatty = attach(&c, "chatty", "r0c0", "r1c2").await;
    assert_eq!(c.sweep_silent(Instant::now()).await, 0);
    let later = Instant::now() + Duration::from_millis(100);
    // An authenticated call is hearing from it; a refused one is not.
    let _stream = c.subscribe("chatty", &chatty).unwrap();
    assert!(c.subscribe("quiet", &chatty).is_err());
    // Both look silent from `later` unless heard from after it; only a re-check saves one.
    assert_eq!(c.sweep_silent(later).await, 2);
    assert_eq!(c.attached(), 0);
    assert!(matches!(
        c.detach("quiet", &quiet).await,
        Err(CellError::NotFound(_))
    ));
}

#[test]
fn a_router_that_needs_the_truth_or_an_unknown_name_is_a_configuration_error() {
    for (router, scheduler) in [
        ("oracle", "round-robin"),
        ("nope", "round-robin"),
        ("aoi-aware", "nope"),
    ] {
        let mut cfg = ServerConfig::new(crate::cli::load_scenario("tiny").unwrap());
        cfg.router = router.into();
        cfg.scheduler = scheduler.into();
        assert!(CellHandle::new(cfg).is_err(), "{router} {scheduler}");
    }
}

#[tokio::test]
async fn a_departed_vehicles_record_is_reused_only_after_its_grants_expired() {
    let c = cell(|cfg| cfg.grant_grace_slots = 1);
    c.tick().unwrap();
    let none = Caller::default();
    let first = c.attach("a", "r0c0", "r1c2", &none).await.unwrap();
    let a = Caller::bearer(first.token.expose());
    let first = first.vehicle_index;
    c.detach("a", &a).await.unwrap();
    // Within the quarantine (grace + 2 slots) a new vehicle gets a new record.
    let second = c.attach("b", "r0c0", "r1c2", &none).await.unwrap();
    assert_ne!(second.vehicle_index, first);
    for _ in 0..3 {
        c.tick().unwrap();
    }
    let third = c.attach("c", "r0c1", "r1c2", &none).await.unwrap();
    let cc = Caller::bearer(third.token.expose());
    let third = third.vehicle_index;
    assert_eq!(third, first, "the record of `a` is reused");
    assert_eq!(c.attached(), 2);
    // The reused record is a fresh vehicle: at its own origin, no next hop, its own grants.
    let mut rx = c.subscribe("c", &cc).unwrap();
    let mut got = None;
    for _ in 0..4 {
        c.tick().unwrap();
        if let Ok(g) = rx.try_recv() {
            got = Some(g);
            break;
        }
    }
    let g = got.expect("c is granted an RB within 4 slots");
    let r = report_on(g.slot, g.rb, 1, &c);
    let mut r = r;
    r.position = Position::At(c.network().intersection_by_name("r0c1").unwrap());
    assert_eq!(c.report("c", &r, &cc).await.unwrap().aoi_slots, 0);
}
