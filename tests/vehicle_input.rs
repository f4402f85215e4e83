//! What a vehicle sends, as untrusted input (issue #23 §3): property tests of the validated
//! conversions of `agdrp::api::convert` (arbitrary ids, names, link specs, offsets and points
//! are accepted onto the network or refused naming their field, never a panic), and of the
//! cell's report checks (any refused report changes nothing the BS knows: AoI, positions,
//! next hops, sequence numbers, link estimates, and the grant it named stays usable).
//! The fuzz target `api_convert` (fuzz/) runs the same conversions on arbitrary protobuf bytes.

use agdrp::api::convert;
use agdrp::api::pb;
use agdrp::api::pb::report_request::Position as P;
use agdrp::model::{GridSpec, LinkId, Network, Position};
use agdrp::server::cell::Report;
use agdrp::server::identity::Caller;
use agdrp::server::{CellError, CellHandle, ServerConfig};
use proptest::prelude::*;

fn grid() -> Network {
    Network::grid(GridSpec::default()).expect("the default grid")
}

/// Link specs: valid names and indices, near misses and arbitrary text.
fn link_spec(net: &Network) -> impl Strategy<Value = String> {
    let names: Vec<String> = (0..net.num_links())
        .map(|i| convert::link_name(net, LinkId::from_index(i)))
        .collect();
    prop_oneof![
        proptest::sample::select(names),
        (0usize..200).prop_map(|i| i.to_string()),
        "[a-z0-9]{0,4}(->|-)[a-z0-9 ]{0,4}",
        any::<String>(),
    ]
}

/// Offsets: ordinary ones, edge values and any bit pattern.
fn offset() -> impl Strategy<Value = f64> {
    prop_oneof![
        0.0f64..400.0,
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(-0.0),
        Just(f64::MIN_POSITIVE),
        any::<f64>(),
    ]
}

fn position_request(net: &Network) -> impl Strategy<Value = Option<P>> {
    let names: Vec<String> = net.intersections().iter().map(|m| m.name.clone()).collect();
    prop_oneof![
        Just(None),
        (link_spec(net), offset())
            .prop_map(|(link_id, offset_m)| Some(P::OnLink(pb::OnLink { link_id, offset_m }))),
        prop_oneof![proptest::sample::select(names), any::<String>()]
            .prop_map(|name| Some(P::AtIntersection(pb::AtIntersection { name }))),
        (offset(), offset())
            .prop_map(|(x_m, y_m)| Some(P::Coordinates(pb::Coordinates { x_m, y_m }))),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn a_vehicle_id_is_accepted_exactly_when_short_non_empty_and_free_of_control_characters(
        id in prop_oneof!["\\PC{0,140}", ".{0,8}", "[\\x00-\\x1f\\x7f]{1,3}"],
    ) {
        let valid = !id.is_empty() && id.len() <= 128 && !id.chars().any(char::is_control);
        match convert::vehicle_id("vehicle_id", &id) {
            Ok(ok) => {
                prop_assert!(valid, "{id:?} was accepted");
                prop_assert_eq!(ok, id.as_str());
            }
            Err(e) => {
                prop_assert!(!valid, "{id:?} was refused: {e}");
                prop_assert_eq!(e.field, "vehicle_id");
            }
        }
    }

    #[test]
    fn any_position_request_is_a_place_on_the_network_or_an_error_naming_its_field(
        p in position_request(&grid()),
    ) {
        let net = grid();
        match convert::position(&net, p.as_ref()) {
            Ok(pos) => {
                if let Position::On { link, offset_m } = pos {
                    prop_assert!(offset_m.is_finite() && (0.0..=net.link(link).length_m).contains(&offset_m));
                }
                let back = convert::position_to_pb(&net, pos);
                prop_assert_eq!(convert::position(&net, Some(&back)), Ok(pos));
            }
            Err(e) => {
                let want = match &p {
                    None => "position",
                    Some(P::OnLink(_)) => "position.on_link.",
                    Some(P::AtIntersection(_)) => "position.at_intersection.name",
                    Some(P::Coordinates(_)) => "position.coordinates",
                };
                prop_assert!(e.field.starts_with(want), "{p:?}: {e}");
            }
        }
        if let Some(P::Coordinates(c)) = &p {
            match convert::point(c) {
                Ok((x, y)) => prop_assert!(x.is_finite() && y.is_finite()),
                Err(e) => prop_assert!(e.field.starts_with("position.coordinates."), "{e}"),
            }
        }
    }

    #[test]
    fn every_place_on_the_network_round_trips_through_its_protobuf_form(
        link in 0usize..1000, frac in 0.0f64..=1.0, at in 0usize..1000, on in any::<bool>(),
    ) {
        let net = grid();
        let pos = if on {
            let l = LinkId::from_index(link % net.num_links());
            Position::On { link: l, offset_m: frac * net.link(l).length_m }
        } else {
            Position::At(agdrp::model::IntersectionId::from_index(at % net.num_intersections()))
        };
        let pb = convert::position_to_pb(&net, pos);
        prop_assert_eq!(convert::position(&net, Some(&pb)), Ok(pos));
    }

    #[test]
    fn a_link_spec_resolves_to_the_link_it_names_or_is_refused_naming_the_field(
        spec in link_spec(&grid()),
    ) {
        let net = grid();
        match convert::link(&net, "f", &spec) {
            Ok(l) => prop_assert_eq!(convert::link(&net, "f", &convert::link_name(&net, l)), Ok(l)),
            Err(e) => prop_assert_eq!(e.field, "f"),
        }
        match convert::intersection(&net, "origin", &spec) {
            Ok(m) => prop_assert_eq!(&net.intersection(m).name, &spec),
            Err(e) => prop_assert_eq!(e.field, "origin"),
        }
    }

    #[test]
    fn a_number_is_accepted_exactly_when_finite_and_not_negative(x in offset()) {
        match convert::non_negative("speed_mps", x) {
            Ok(y) => prop_assert!(x.is_finite() && x >= 0.0 && y.to_bits() == x.to_bits()),
            Err(e) => {
                prop_assert!(!(x.is_finite() && x >= 0.0));
                prop_assert_eq!(e.field, "speed_mps");
            }
        }
    }
}

/// How a report is spoiled so that the cell must refuse it.
#[derive(Clone, Debug)]
enum Spoil {
    /// Not a finite, non-negative speed.
    Speed(f64),
    /// A finite speed above the cell's limit.
    TooFast(f64),
    /// A sequence number more than the allowed step above the last accepted one.
    SeqJump(u64),
    /// A position the vehicle cannot have reached since its last accepted one.
    Teleport,
    /// No session token, or one that is not v's (another vehicle's, or made up).
    NoToken,
    OthersToken,
    MadeUpToken(String),
    /// A sequence number at or below the last accepted one (which is `LAST_SEQ`).
    StaleSeq(u64),
    /// A vehicle timestamp this many ms (at least a second) outside the window, either side.
    Clock(i64, bool),
    /// A slot after the current one.
    FutureSlot(u64),
    /// A slot whose grants have expired (slot k, or the newest expired one).
    ExpiredSlot(u64),
    /// An RB the cell does not have.
    NoSuchRb(u32),
    /// The RB of this slot granted to the other vehicle.
    OthersRb,
    /// The grant the earlier, accepted report already used.
    UsedGrant,
    /// As another, unattached vehicle.
    Stranger(String),
}

const LAST_SEQ: u64 = 5;

fn spoil() -> impl Strategy<Value = Spoil> {
    prop_oneof![
        prop_oneof![
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(f64::NEG_INFINITY),
            -1e9f64..-1e-9
        ]
        .prop_map(Spoil::Speed),
        (1e3f64..1e300).prop_map(Spoil::TooFast),
        (1_000_001u64..=u64::MAX - LAST_SEQ).prop_map(Spoil::SeqJump),
        Just(Spoil::Teleport),
        Just(Spoil::NoToken),
        Just(Spoil::OthersToken),
        "[A-Za-z0-9_-]{0,64}".prop_map(Spoil::MadeUpToken),
        (0..=LAST_SEQ).prop_map(Spoil::StaleSeq),
        (1_000i64..1_000_000_000, any::<bool>()).prop_map(|(ms, ahead)| Spoil::Clock(ms, ahead)),
        (1u64..u64::MAX / 2).prop_map(Spoil::FutureSlot),
        (0u64..3).prop_map(Spoil::ExpiredSlot),
        (2u32..=u32::MAX).prop_map(Spoil::NoSuchRb),
        Just(Spoil::OthersRb),
        Just(Spoil::UsedGrant),
        "[a-z]{1,8}".prop_map(Spoil::Stranger),
    ]
}

/// Everything the BS knows that a report could change, as text to compare.
fn snapshot(c: &CellHandle) -> String {
    let rows = c.vehicles_after(None, 100).expect("vehicles");
    let rows: Vec<_> = rows
        .0
        .iter()
        .map(|v| {
            (
                v.id.clone(),
                v.reported,
                v.aoi_slots,
                v.next_hop,
                v.last_seq,
            )
        })
        .collect();
    let g = c.glance().expect("glance");
    let mut est = Vec::new();
    let slot = c.estimates_now(&mut est).expect("estimates");
    let p = c.positions(100).expect("positions");
    format!(
        "{rows:?}\n{} {} {} {} {}\n{slot} {est:?}\n{:?} {:?}\n{:?} {:?}",
        g.slot,
        g.vehicles,
        g.mean_aoi_slots,
        g.granted,
        g.records,
        p.sample,
        p.at_intersection,
        c.road_aoi_slots().expect("road AoI"),
        c.trips().summary(),
    )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn refused_reports_change_nothing_the_cell_knows_and_leave_the_grant_usable(
        spoils in proptest::collection::vec(spoil(), 1..12),
    ) {
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().expect("runtime");
        rt.block_on(async {
            let cfg = ServerConfig::new(agdrp::cli::load_scenario("tiny").expect("tiny"));
            let grace = cfg.grant_grace_slots;
            let window = i64::try_from(cfg.report_window.as_millis()).expect("window");
            let c = CellHandle::new(cfg).expect("cell");
            let rbs = u32::try_from(c.rbs()).expect("rbs");
            prop_assert_eq!(rbs, 2, "tiny has 2 RBs: each slot grants one to each vehicle");
            let at = Position::At(c.network().intersection_by_name("r0c0").expect("r0c0"));
            let mut callers = std::collections::HashMap::new();
            for id in ["v", "w"] {
                let a = c.attach(id, "r0c0", "r1c2", &Caller::default()).await.expect("attach");
                callers.insert(id, Caller::bearer(a.token.expose()));
            }
            let v = callers["v"].clone();
            let mut rx = c.subscribe("v", &v).expect("grants");
            // Slots 0..=grace+3, so that expired slots exist; v's grants of every slot kept.
            let mut grants = Vec::new();
            for _ in 0..grace + 4 {
                c.tick().expect("tick");
                while let Ok(g) = rx.try_recv() {
                    grants.push(g);
                }
            }
            let current = c.slot().expect("slot");
            let last = match grants.last() {
                Some(l) if l.slot == current => l.clone(),
                _ => return Err(TestCaseError::fail(format!("v got no grant this slot: {grants:?}"))),
            };
            let valid = |slot: u64, rb: u32, seq: u64| Report {
                position: at,
                speed_mps: 0.0,
                vehicle_time_ms: agdrp::api::now_ms(),
                slot,
                rb,
                seq,
            };
            // An earlier grant of this slot used (the `UsedGrant` spoil), LAST_SEQ accepted.
            let prev = grants.iter().rev().find(|g| g.slot + 1 == current).cloned();
            let Some(prev) = prev else {
                return Err(TestCaseError::fail(format!("v got no grant last slot: {grants:?}")));
            };
            c.report("v", &valid(prev.slot, prev.rb, LAST_SEQ), &v).await.expect("a valid report");
            let before = snapshot(&c);
            let refused_before = c.metrics().reports_refused_total();
            for s in &spoils {
                let mut r = valid(last.slot, last.rb, LAST_SEQ + 1);
                let mut id = "v".to_owned();
                let mut who = v.clone();
                match s {
                    Spoil::Speed(x) | Spoil::TooFast(x) => r.speed_mps = *x,
                    Spoil::SeqJump(d) => r.seq = LAST_SEQ + d,
                    Spoil::Teleport => {
                        r.position =
                            Position::At(c.network().intersection_by_name("r1c2").expect("r1c2"));
                    }
                    Spoil::NoToken => who = Caller::default(),
                    Spoil::OthersToken => who = callers["w"].clone(),
                    Spoil::MadeUpToken(t) => who = Caller::bearer(t),
                    Spoil::StaleSeq(q) => r.seq = *q,
                    Spoil::Clock(ms, ahead) => {
                        let off = window + ms;
                        r.vehicle_time_ms += if *ahead { off } else { -off };
                    }
                    Spoil::FutureSlot(d) => r.slot = current.saturating_add(*d),
                    Spoil::ExpiredSlot(k) => r.slot = (*k).min(current - grace - 1),
                    Spoil::NoSuchRb(rb) => r.rb = *rb,
                    Spoil::OthersRb => r.rb = 1 - last.rb,
                    Spoil::UsedGrant => { r.slot = prev.slot; r.rb = prev.rb; }
                    Spoil::Stranger(name) => id = format!("stranger-{name}"),
                }
                match c.report(&id, &r, &who).await {
                    Ok(a) => return Err(TestCaseError::fail(format!("{s:?}: accepted {r:?}: {a:?}"))),
                    Err(CellError::Internal(e)) => return Err(TestCaseError::fail(format!("{s:?}: internal {e}"))),
                    Err(_) => {}
                }
                prop_assert_eq!(&snapshot(&c), &before, "{:?} changed the cell", s);
            }
            prop_assert!(c.metrics().reports_refused_total() >= refused_before);
            // The grant the spoiled reports named is still v's to use, once.
            let ok = c.report("v", &valid(last.slot, last.rb, LAST_SEQ + 1), &v).await;
            prop_assert!(ok.is_ok(), "{:?}", ok);
            prop_assert_ne!(&snapshot(&c), &before);
            Ok(())
        })?;
    }
}
