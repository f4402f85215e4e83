//! Fuzz target `api_convert`: arbitrary bytes decoded with prost as the gRPC vehicle requests
//! (`AttachRequest`, `ReportRequest`, `NextHopRequest`, `DetachRequest`, `GrantsRequest`; the
//! first byte picks which), then every `agdrp::api::convert` check a server runs on them.
//! Invariants: nothing panics; an accepted position lies on the network and round-trips
//! through `position_to_pb`; a refusal names a field of the request.
#![no_main]

use agdrp::api::convert;
use agdrp::api::pb;
use agdrp::model::Position;
use libfuzzer_sys::fuzz_target;
use prost::Message;

fn check_id(id: &str) {
    match convert::vehicle_id("vehicle_id", id) {
        Ok(ok) => assert!(!ok.is_empty() && ok.len() <= 128 && !ok.chars().any(char::is_control)),
        Err(e) => assert_eq!(e.field, "vehicle_id"),
    }
}

fn check_names(fields: &[(&'static str, &str)]) {
    let net = agdrp_fuzz::paper_network();
    for (field, name) in fields {
        match convert::intersection(net, field, name) {
            Ok(m) => assert_eq!(net.intersection(m).name, *name),
            Err(e) => assert_eq!(e.field, *field),
        }
    }
}

fn check_report(r: &pb::ReportRequest) {
    use pb::report_request::Position as P;
    let net = agdrp_fuzz::paper_network();
    check_id(&r.vehicle_id);
    if let Err(e) = convert::non_negative("speed_mps", r.speed_mps) {
        assert_eq!(e.field, "speed_mps");
    }
    match &r.position {
        Some(P::Coordinates(c)) => match convert::point(c) {
            Ok((x, y)) => assert!(x.is_finite() && y.is_finite()),
            Err(e) => assert!(e.field.starts_with("position.coordinates."), "{e}"),
        },
        p => match convert::position(net, p.as_ref()) {
            Ok(pos) => {
                if let Position::On { link, offset_m } = pos {
                    assert!(offset_m.is_finite() && offset_m >= 0.0);
                    assert!(offset_m <= net.link(link).length_m);
                }
                let back = convert::position_to_pb(net, pos);
                assert_eq!(convert::position(net, Some(&back)), Ok(pos));
            }
            Err(e) => assert!(e.field.starts_with("position"), "{e}"),
        },
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&kind, bytes)) = data.split_first() else {
        return;
    };
    match kind % 5 {
        0 => {
            if let Ok(r) = pb::AttachRequest::decode(bytes) {
                check_id(&r.vehicle_id);
                check_names(&[("origin", &r.origin), ("destination", &r.destination)]);
            }
        }
        1 => {
            if let Ok(r) = pb::ReportRequest::decode(bytes) {
                check_report(&r);
            }
        }
        2 => {
            if let Ok(r) = pb::NextHopRequest::decode(bytes) {
                check_id(&r.vehicle_id);
                check_names(&[("at", &r.at)]);
                let net = agdrp_fuzz::paper_network();
                // A link spec (`FROM->TO` or an index), as `on_link.link_id` takes it.
                match convert::link(net, "at", &r.at) {
                    Ok(l) => {
                        assert_eq!(convert::link(net, "at", &convert::link_name(net, l)), Ok(l))
                    }
                    Err(e) => assert_eq!(e.field, "at"),
                }
            }
        }
        3 => {
            if let Ok(r) = pb::DetachRequest::decode(bytes) {
                check_id(&r.vehicle_id);
            }
        }
        _ => {
            if let Ok(r) = pb::GrantsRequest::decode(bytes) {
                check_id(&r.vehicle_id);
            }
        }
    }
});
