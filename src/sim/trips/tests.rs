//! Tests of the SUMO trip reader: what it reads, what it refuses (naming the element), and
//! that no input makes it panic.

use super::*;
use crate::model::network::GridSpec;

fn routes(body: &str) -> String {
    format!("<?xml version=\"1.0\"?>\n<routes>\n{body}\n</routes>\n")
}

fn grid() -> Network {
    Network::grid(GridSpec {
        rows: 2,
        cols: 3,
        ..GridSpec::default()
    })
    .expect("grid")
}

#[test]
fn trips_between_junctions_are_read_in_order_of_departure() {
    let text = routes(
        r#"<vType id="car" accel="2.6"/>
        <trip id="b" depart="5.00" fromJunction="r0c0" toJunction="r1c2"/>
        <trip id="a" depart="1.25" fromJunction="r1c1" toJunction="r0c0"/>
        <trip id="c" depart="5.00" fromJunction="r0c1" toJunction="r0c2"/>"#,
    );
    let trips = read_sumo_trips(text.as_bytes()).expect("trips");
    let ids: Vec<&str> = trips.iter().map(|t| t.id.as_str()).collect();
    assert_eq!(ids, ["a", "b", "c"], "by depart, ties in file order");
    assert_eq!(trips[0].depart_s, 1.25);
    let table = resolve(&trips, &grid(), 0.1).expect("resolved");
    let s = table.schedule();
    assert_eq!((s[0].slot, s[1].slot, s[2].slot), (13, 50, 50));
    assert_eq!(s[0].origin.index(), 4);
    assert_eq!(s[0].destination.index(), 0);
    assert_eq!(table.id(s[1].index), "b");
}

#[test]
fn a_gzipped_trip_file_reads_like_the_plain_one() {
    use std::io::Write;
    let text = routes(r#"<trip id="0" depart="0" fromJunction="r0c0" toJunction="r0c1"/>"#);
    let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    gz.write_all(text.as_bytes()).expect("gzip");
    let bytes = gz.finish().expect("gzip");
    assert_eq!(
        read_sumo_trips(&bytes).expect("gz"),
        read_sumo_trips(text.as_bytes()).expect("plain")
    );
}

fn error(text: &str) -> String {
    match read_sumo_trips(text.as_bytes()) {
        Ok(t) => panic!("accepted {t:?}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn bad_trip_files_are_refused_naming_what_is_wrong() {
    assert!(error("not xml").starts_with("not XML"));
    assert!(error("<net/>").contains("root element is <net>"));
    assert!(error(&routes("")).contains("no trips"));
    let veh = routes(r#"<vehicle id="v" depart="0"><route edges="a b"/></vehicle>"#);
    assert!(error(&veh).contains("<vehicle>"), "{}", error(&veh));
    let flow = routes(r#"<vType id="t"/><flow id="f" begin="0" end="9"/>"#);
    assert!(error(&flow).contains("<flow> (the 2th element)"));
    let edges = routes(r#"<trip id="e" depart="0" from="E1" to="E2"/>"#);
    assert!(error(&edges).contains("between edges"), "{}", error(&edges));
    let trig = routes(r#"<trip id="t" depart="triggered" fromJunction="a" toJunction="b"/>"#);
    assert!(error(&trig).contains(r#"<trip id="t">: attribute "depart""#));
    let neg = routes(r#"<trip id="n" depart="-1" fromJunction="a" toJunction="b"/>"#);
    assert!(error(&neg).contains(">= 0"));
    let noid = routes(r#"<trip depart="0" fromJunction="a" toJunction="b"/>"#);
    assert!(error(&noid).contains("\"id\""));
    let twice = routes(
        r#"<trip id="x" depart="0" fromJunction="a" toJunction="b"/>
        <trip id="x" depart="1" fromJunction="a" toJunction="b"/>"#,
    );
    assert!(error(&twice).contains("\"x\" appears twice"));
}

#[test]
fn trips_naming_junctions_the_network_lacks_or_going_nowhere_are_refused() {
    let net = grid();
    let t = |from: &str, to: &str| Trip {
        id: "t1".into(),
        depart_s: 0.0,
        from: from.into(),
        to: to.into(),
    };
    let e = resolve(&[t("r0c0", "r9c9")], &net, 0.1).expect_err("unknown");
    assert_eq!(
        e.to_string(),
        "trip \"t1\": junction \"r9c9\" is not an intersection of the network"
    );
    let e = resolve(&[t("r0c1", "r0c1")], &net, 0.1).expect_err("same");
    assert!(e
        .to_string()
        .contains("starts and ends at junction \"r0c1\""));
}

/// A departure no slot counter reaches (found by the `sumo_trips` fuzz target: 2.4 × 10¹¹⁸ s,
/// whose slot saturated the cast) is refused, naming the trip; one within 2⁵³ slots is taken.
#[test]
fn a_departure_past_the_last_countable_slot_is_refused() {
    let net = grid();
    let t = |depart_s: f64| Trip {
        id: "late".into(),
        depart_s,
        from: "r0c0".into(),
        to: "r1c2".into(),
    };
    let e = resolve(&[t(2.4e118)], &net, 0.1).expect_err("too late");
    let msg = e.to_string();
    assert!(
        msg.starts_with("trip \"late\" departs at 2.4e118 s, past the last slot"),
        "{msg}"
    );
    let table = resolve(&[t(9.0e14)], &net, 0.1).expect("within 2^53 slots");
    assert!(table.schedule()[0].slot as f64 * 0.1 >= 9.0e14 - 1.0);
}

proptest::proptest! {
    #[test]
    fn any_bytes_read_as_trips_or_an_error(bytes in proptest::collection::vec(proptest::num::u8::ANY, 0..300)) {
        let _ = read_sumo_trips(&bytes);
    }

    #[test]
    fn any_departure_text_is_a_trip_at_that_time_or_an_error_naming_depart(depart in "\\PC{0,12}") {
        let escaped = depart.replace('&', "&amp;").replace('<', "&lt;").replace('"', "&quot;");
        let text = routes(&format!(r#"<trip id="p" depart="{escaped}" fromJunction="r0c0" toJunction="r0c1"/>"#));
        let direct = depart.parse::<f64>().ok().filter(|x| x.is_finite() && *x >= 0.0);
        match read_sumo_trips(text.as_bytes()) {
            Ok(trips) => {
                let s = trips[0].depart_s;
                proptest::prop_assert!(s.is_finite() && s >= 0.0);
                if let Some(x) = direct {
                    proptest::prop_assert_eq!(s, x);
                }
            }
            Err(e) => {
                proptest::prop_assert!(direct.is_none(), "{} refused: {}", depart, e);
                let msg = e.to_string();
                proptest::prop_assert!(msg.contains("depart") || msg.starts_with("not XML"), "{}", msg);
            }
        }
    }

    #[test]
    fn resolved_trips_enter_at_the_first_slot_at_or_after_their_departure(departs in proptest::collection::vec(0.0f64..10_000.0, 1..20)) {
        let trips: Vec<Trip> = departs.iter().enumerate().map(|(i, &d)| Trip {
            id: format!("t{i}"), depart_s: d, from: "r0c0".into(), to: "r1c2".into(),
        }).collect();
        let table = resolve(&trips, &grid(), 0.1).expect("resolved");
        for s in table.schedule() {
            let d = trips[s.index as usize].depart_s;
            proptest::prop_assert!((s.slot as f64 - 1.0) * 0.1 < d + 1e-6 && d <= (s.slot as f64) * 0.1 + 1e-6);
        }
    }
}
