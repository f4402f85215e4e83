//! Unit tests of the cell's guards: whose token speaks for whom, the admission limits, the
//! report checks (sequence step, speed, plausibility) and how grants avoid silent vehicles.
//! Every refusal must leave the cell as it was.

use super::cell::Report;
use super::identity::Caller;
use super::{CellError, CellHandle, ServerConfig};
use crate::model::Position;

fn cell(edit: impl FnOnce(&mut ServerConfig)) -> CellHandle {
    let mut cfg = ServerConfig::new(crate::cli::load_scenario("tiny").unwrap());
    cfg.grant_grace_slots = 2;
    edit(&mut cfg);
    CellHandle::new(cfg).unwrap()
}

async fn attach(c: &CellHandle, id: &str) -> Caller {
    let a = c
        .attach(id, "r0c0", "r1c2", &Caller::default())
        .await
        .unwrap();
    Caller::bearer(a.token.expose())
}

fn at(c: &CellHandle, name: &str, slot: u64, rb: u32, seq: u64) -> Report {
    Report {
        position: Position::At(c.network().intersection_by_name(name).unwrap()),
        speed_mps: 5.0,
        vehicle_time_ms: crate::api::now_ms(),
        slot,
        rb,
        seq,
    }
}

/// What a refusal must not change: where the BS places the vehicle, its AoI, its last seq.
fn state(c: &CellHandle, id: &str) -> (Position, u64, Option<u64>) {
    let v = c.vehicle(id).unwrap().expect("attached");
    (v.reported, v.aoi_slots, v.last_seq)
}

/// Ticks until `rx` holds a grant.
fn next_grant(
    c: &CellHandle,
    rx: &mut tokio::sync::mpsc::Receiver<super::cell::SlotGrant>,
) -> super::cell::SlotGrant {
    for _ in 0..20 {
        c.tick().unwrap();
        if let Ok(g) = rx.try_recv() {
            return g;
        }
    }
    panic!("no grant in 20 slots");
}

#[tokio::test]
async fn only_the_sessions_own_token_speaks_for_a_vehicle() {
    let c = cell(|_| {});
    let victim = attach(&c, "victim").await;
    let other = attach(&c, "other").await;
    let none = Caller::default();
    let wrong = Caller::bearer("not-a-token");
    for who in [&none, &wrong, &other] {
        let detach = c.detach("victim", who).await;
        let grants = c.subscribe("victim", who).map(|_| ());
        let hop = c.next_hop("victim", "r0c0", who).await.map(|_| ());
        for r in [detach, grants, hop] {
            assert!(
                matches!(
                    r,
                    Err(CellError::Unauthenticated(_)) | Err(CellError::PermissionDenied(_))
                ),
                "{r:?}"
            );
        }
    }
    assert!(matches!(
        c.detach("victim", &none).await,
        Err(CellError::Unauthenticated(_))
    ));
    assert!(matches!(
        c.detach("victim", &other).await,
        Err(CellError::PermissionDenied(_))
    ));
    assert_eq!(c.attached(), 2, "the victim is still attached");
    assert!(c.next_hop("victim", "r0c0", &victim).await.is_ok());
    c.detach("victim", &victim).await.unwrap();
}

#[tokio::test]
async fn a_re_attached_vehicle_gets_a_new_token_and_the_old_one_stops_working() {
    let c = cell(|_| {});
    let old = attach(&c, "car").await;
    c.detach("car", &old).await.unwrap();
    let new = attach(&c, "car").await;
    assert!(matches!(
        c.next_hop("car", "r0c0", &old).await,
        Err(CellError::PermissionDenied(_))
    ));
    assert!(c.next_hop("car", "r0c0", &new).await.is_ok());
}

#[tokio::test]
async fn attaches_past_the_cell_cap_or_the_peer_share_are_resource_exhausted() {
    let c = cell(|cfg| {
        cfg.limits.max_vehicles = Some(3);
        cfg.limits.max_vehicles_per_peer = Some(2);
    });
    let peer = |n: u8| Caller {
        peer: Some(std::net::IpAddr::from([10, 0, 0, n])),
        ..Caller::default()
    };
    c.attach("a", "r0c0", "r1c2", &peer(1)).await.unwrap();
    c.attach("b", "r0c0", "r1c2", &peer(1)).await.unwrap();
    let r = c.attach("c", "r0c0", "r1c2", &peer(1)).await;
    assert!(
        matches!(r, Err(CellError::ResourceExhausted(ref w)) if w.contains("address")),
        "{r:?}"
    );
    c.attach("d", "r0c0", "r1c2", &peer(2)).await.unwrap();
    let r = c.attach("e", "r0c0", "r1c2", &peer(3)).await;
    assert!(
        matches!(r, Err(CellError::ResourceExhausted(ref w)) if w.contains("full")),
        "{r:?}"
    );
    assert_eq!(c.attached(), 3);
    let text = c.render_metrics();
    assert!(text.contains(r#"agdrp_calls_refused_total{method="Attach",reason="peer_full"} 1"#));
    assert!(text.contains(r#"agdrp_calls_refused_total{method="Attach",reason="cell_full"} 1"#));
}

#[tokio::test]
async fn huge_sequence_jumps_bad_speeds_and_teleports_are_refused_and_change_nothing() {
    let c = cell(|_| {});
    let who = attach(&c, "v").await;
    let mut rx = c.subscribe("v", &who).unwrap();
    let g = next_grant(&c, &mut rx);
    let before = state(&c, "v");
    // u64::MAX would lock the vehicle out for good.
    let r = c
        .report("v", &at(&c, "r0c0", g.slot, g.rb, u64::MAX), &who)
        .await;
    assert!(
        matches!(r, Err(CellError::FailedPrecondition(ref w)) if w.contains("more than")),
        "{r:?}"
    );
    for speed in [f64::NAN, -1.0, 1e6] {
        let mut bad = at(&c, "r0c0", g.slot, g.rb, 1);
        bad.speed_mps = speed;
        let r = c.report("v", &bad, &who).await;
        assert!(
            matches!(r, Err(CellError::InvalidArgument(ref f)) if f.field == "speed_mps"),
            "{speed}: {r:?}"
        );
    }
    // r1c2 is hundreds of metres from r0c0: not reachable in a slot or two.
    let r = c.report("v", &at(&c, "r1c2", g.slot, g.rb, 1), &who).await;
    assert!(
        matches!(r, Err(CellError::FailedPrecondition(ref w)) if w.starts_with("position")),
        "{r:?}"
    );
    assert_eq!(state(&c, "v"), before, "nothing changed");
    // The grant was not spent by the refusals: a good report still uses it.
    let ok = c
        .report("v", &at(&c, "r0c0", g.slot, g.rb, 1), &who)
        .await
        .unwrap();
    assert_eq!(ok.aoi_slots, 0);
}

#[tokio::test]
async fn grants_go_to_vehicles_that_use_them_and_a_vehicle_that_never_reports_is_evicted() {
    // tiny: 2 RBs. Two real vehicles report on every grant; four silent ones never do.
    let c = cell(|cfg| {
        cfg.grant_grace_slots = 0;
        cfg.limits.unused_grants_to_evict = 3;
        // At once, not a silence timeout after the first ignored grant.
        cfg.silence_timeout = std::time::Duration::ZERO;
    });
    let mut real = Vec::new();
    for id in ["r1", "r2"] {
        let who = attach(&c, id).await;
        let rx = c.subscribe(id, &who).unwrap();
        real.push((id, who, rx, 0u64, 0u32));
    }
    for i in 0..4 {
        let id = format!("sybil{i}");
        let who = attach(&c, &id).await;
        std::mem::forget(c.subscribe(&id, &who).unwrap());
    }
    let mut evicted = 0;
    for _ in 0..30 {
        c.tick().unwrap();
        for (id, who, rx, seq, got) in real.iter_mut() {
            while let Ok(g) = rx.try_recv() {
                *seq += 1;
                *got += 1;
                c.report(id, &at(&c, "r0c0", g.slot, g.rb, *seq), who)
                    .await
                    .unwrap();
            }
        }
        evicted += c.sweep_unresponsive().await;
    }
    assert_eq!(evicted, 4, "every silent vehicle is detached");
    assert_eq!(c.attached(), 2);
    // 60 grants in 30 slots; the silent ones took at most their 3 each.
    let real_grants: u32 = real.iter().map(|r| r.4).sum();
    assert!(
        real_grants >= 60 - 12,
        "the real vehicles got {real_grants} of 60 grants"
    );
}
