//! Validated conversions between the generated `agdrp.v1` types and the world model.
//!
//! Every value a client sends passes through here before it reaches the cell: names become dense
//! ids, positions are checked against the network (finite, non-negative, within the link), and a
//! failure is a [`FieldError`] naming the offending field in the request's own terms (e.g.
//! `position.on_link.offset_m`). Nothing beyond this module and the gRPC service sees prost types.

use super::pb;
use crate::model::{IntersectionId, LinkId, Network, Position};
use thiserror::Error;

/// A request field that is missing or invalid.
#[derive(Clone, Debug, Error, PartialEq, Eq)]
#[error("`{field}`: {reason}")]
pub struct FieldError {
    /// The field's path in the request, e.g. `position.on_link.offset_m`.
    pub field: &'static str,
    pub reason: String,
}

impl FieldError {
    pub fn new(field: &'static str, reason: impl Into<String>) -> Self {
        FieldError {
            field,
            reason: reason.into(),
        }
    }
}

/// A vehicle id: non-empty, at most 128 bytes, no control characters.
pub fn vehicle_id<'a>(field: &'static str, id: &'a str) -> Result<&'a str, FieldError> {
    if id.is_empty() {
        return Err(FieldError::new(field, "must not be empty"));
    }
    if id.len() > 128 {
        return Err(FieldError::new(field, "longer than 128 bytes"));
    }
    if id.chars().any(char::is_control) {
        return Err(FieldError::new(field, "contains control characters"));
    }
    Ok(id)
}

/// An intersection by its network name.
pub fn intersection(
    net: &Network,
    field: &'static str,
    name: &str,
) -> Result<IntersectionId, FieldError> {
    if name.is_empty() {
        return Err(FieldError::new(field, "must name an intersection"));
    }
    net.intersection_by_name(name)
        .ok_or_else(|| FieldError::new(field, format!("unknown intersection {name:?}")))
}

/// A link by `"FROM->TO"` (intersection names) or by its decimal index.
pub fn link(net: &Network, field: &'static str, spec: &str) -> Result<LinkId, FieldError> {
    if let Some((a, b)) = spec.split_once("->") {
        let unknown = || FieldError::new(field, format!("unknown link {spec:?}"));
        let a = net.intersection_by_name(a.trim()).ok_or_else(unknown)?;
        let b = net.intersection_by_name(b.trim()).ok_or_else(unknown)?;
        return net.link_between(a, b).ok_or_else(unknown);
    }
    match spec.parse::<usize>() {
        Ok(i) if i < net.num_links() => Ok(LinkId::from_index(i)),
        Ok(i) => Err(FieldError::new(
            field,
            format!(
                "link index {i} out of range (the network has {})",
                net.num_links()
            ),
        )),
        Err(_) => Err(FieldError::new(
            field,
            format!("unknown link {spec:?} (expected \"FROM->TO\" or a link index)"),
        )),
    }
}

/// The external name of a link, `"FROM->TO"` ([`Network::link_name`]).
pub fn link_name(net: &Network, l: LinkId) -> String {
    net.link_name(l)
}

/// A finite, non-negative number.
pub fn non_negative(field: &'static str, x: f64) -> Result<f64, FieldError> {
    if !x.is_finite() {
        return Err(FieldError::new(field, format!("must be finite, got {x}")));
    }
    if x < 0.0 {
        return Err(FieldError::new(field, format!("must be ≥ 0, got {x}")));
    }
    Ok(x)
}

/// A report's position on the network.
pub fn position(
    net: &Network,
    p: Option<&pb::report_request::Position>,
) -> Result<Position, FieldError> {
    use pb::report_request::Position as P;
    match p {
        None => Err(FieldError::new(
            "position",
            "missing (set on_link or at_intersection)",
        )),
        Some(P::AtIntersection(a)) => Ok(Position::At(intersection(
            net,
            "position.at_intersection.name",
            &a.name,
        )?)),
        Some(P::OnLink(o)) => {
            let l = link(net, "position.on_link.link_id", &o.link_id)?;
            let offset_m = non_negative("position.on_link.offset_m", o.offset_m)?;
            let length = net.link(l).length_m;
            if offset_m > length {
                return Err(FieldError::new(
                    "position.on_link.offset_m",
                    format!("{offset_m} m is beyond the end of the link ({length} m)"),
                ));
            }
            Ok(Position::On { link: l, offset_m })
        }
        Some(P::Coordinates(_)) => Err(FieldError::new(
            "position.coordinates",
            "a point is matched to the network by the cell (it needs the vehicle's last place)",
        )),
    }
}

/// A reported point's coordinates, checked finite.
pub fn point(c: &pb::Coordinates) -> Result<(f64, f64), FieldError> {
    for (field, v) in [
        ("position.coordinates.x_m", c.x_m),
        ("position.coordinates.y_m", c.y_m),
    ] {
        if !v.is_finite() {
            return Err(FieldError::new(
                field,
                format!("{v} is not a finite number"),
            ));
        }
    }
    Ok((c.x_m, c.y_m))
}

/// The prost form of a model position (for clients and tests built on this crate).
pub fn position_to_pb(net: &Network, p: Position) -> pb::report_request::Position {
    use pb::report_request::Position as P;
    match p {
        Position::At(m) => P::AtIntersection(pb::AtIntersection {
            name: net.intersection(m).name.clone(),
        }),
        Position::On { link, offset_m } => P::OnLink(pb::OnLink {
            link_id: link_name(net, link),
            offset_m,
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::GridSpec;
    use pb::report_request::Position as P;

    fn net() -> Network {
        Network::grid(GridSpec::default()).unwrap()
    }

    fn on(link_id: &str, offset_m: f64) -> P {
        P::OnLink(pb::OnLink {
            link_id: link_id.into(),
            offset_m,
        })
    }

    #[test]
    fn a_link_is_found_by_name_or_index_and_names_round_trip() {
        let n = net();
        for i in 0..n.num_links() {
            let l = LinkId::from_index(i);
            assert_eq!(link(&n, "f", &link_name(&n, l)), Ok(l));
            assert_eq!(link(&n, "f", &i.to_string()), Ok(l));
            let p = Position::On {
                link: l,
                offset_m: 1.5,
            };
            assert_eq!(position(&n, Some(&position_to_pb(&n, p))), Ok(p));
        }
    }

    #[test]
    fn bad_offsets_are_refused_with_the_field_named() {
        let n = net();
        let l = link_name(&n, LinkId(0));
        for x in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, -1.0, 1e9] {
            let e = position(&n, Some(&on(&l, x))).unwrap_err();
            assert_eq!(e.field, "position.on_link.offset_m", "{x}: {e}");
        }
    }

    #[test]
    fn unknown_names_and_missing_positions_name_their_field() {
        let n = net();
        assert_eq!(
            position(&n, Some(&on("nowhere->r0c0", 0.0)))
                .unwrap_err()
                .field,
            "position.on_link.link_id"
        );
        assert_eq!(
            position(&n, Some(&on("99999", 0.0))).unwrap_err().field,
            "position.on_link.link_id"
        );
        let at = P::AtIntersection(pb::AtIntersection { name: "x".into() });
        assert_eq!(
            position(&n, Some(&at)).unwrap_err().field,
            "position.at_intersection.name"
        );
        assert_eq!(position(&n, None).unwrap_err().field, "position");
        assert!(intersection(&n, "origin", "").is_err());
        assert!(vehicle_id("vehicle_id", "").is_err());
        assert!(vehicle_id("vehicle_id", "car-1").is_ok());
    }
}
