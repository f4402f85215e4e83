//! Map matching: a reported point `(x, y)` to a place on the road network.
//!
//! Links are straight segments between their intersections' coordinates; a link whose
//! declared `length_m` differs from that distance has its offset scaled to `length_m`. A point
//! within `at_tolerance_m` of an intersection is at it; otherwise every link passing within
//! `tolerance_m` is a candidate. A road's two links share their segment, so the caller picks
//! the direction (e.g. the one the vehicle was last placed on or sent along).

use super::{IntersectionId, LinkId, Network, Position};

/// One link near a point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Candidate {
    pub link: LinkId,
    pub offset_m: f64,
    /// Distance from the point to the link's segment, metres.
    pub distance_m: f64,
}

/// Where a point lies.
#[derive(Clone, Debug, PartialEq)]
pub enum Snap {
    /// Within the intersection tolerance of this intersection.
    At(IntersectionId),
    /// On these links (nearest first, a road's two directions next to each other).
    On(Vec<Candidate>),
    /// Further than the tolerance from every link; the distance to the nearest one.
    Off { nearest_m: f64 },
}

/// Matches `(x, y)` against `net` (see the module docs).
pub fn snap(net: &Network, x: f64, y: f64, tolerance_m: f64, at_tolerance_m: f64) -> Snap {
    let mut nearest_node = (f64::INFINITY, None);
    for i in 0..net.num_intersections() {
        let m = IntersectionId::from_index(i);
        let p = net.intersection(m);
        let d = (p.x_m - x).hypot(p.y_m - y);
        if d < nearest_node.0 {
            nearest_node = (d, Some(m));
        }
    }
    if let (d, Some(m)) = nearest_node {
        if d <= at_tolerance_m {
            return Snap::At(m);
        }
    }
    let mut out = Vec::new();
    let mut nearest = f64::INFINITY;
    for (i, l) in net.links().iter().enumerate() {
        let (a, b) = (net.intersection(l.from), net.intersection(l.to));
        let (dx, dy) = (b.x_m - a.x_m, b.y_m - a.y_m);
        let len2 = dx * dx + dy * dy;
        let t = if len2 > 0.0 {
            (((x - a.x_m) * dx + (y - a.y_m) * dy) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let d = (a.x_m + t * dx - x).hypot(a.y_m + t * dy - y);
        nearest = nearest.min(d);
        if d <= tolerance_m {
            out.push(Candidate {
                link: LinkId::from_index(i),
                offset_m: t * l.length_m,
                distance_m: d,
            });
        }
    }
    if out.is_empty() {
        return Snap::Off { nearest_m: nearest };
    }
    out.sort_by(|p, q| p.distance_m.total_cmp(&q.distance_m));
    Snap::On(out)
}

/// The candidate a vehicle last placed at `last`, and told to go to `next_hop`, is most
/// plausibly on: the link it was on, else the link from where it stood toward its next hop,
/// else one leaving its last intersection or reported link's end, else the nearest.
pub fn choose(
    net: &Network,
    cands: &[Candidate],
    last: Position,
    next_hop: Option<IntersectionId>,
) -> Candidate {
    let from = match last {
        Position::At(m) => m,
        Position::On { link, .. } => net.link(link).to,
    };
    let score = |c: &Candidate| {
        let l = net.link(c.link);
        match last {
            Position::On { link, .. } if link == c.link => 0,
            _ if next_hop.is_some_and(|n| l.to == n) => 1,
            _ if l.from == from => 2,
            _ => 3,
        }
    };
    *cands
        .iter()
        .min_by(|p, q| {
            score(p)
                .cmp(&score(q))
                .then(p.distance_m.total_cmp(&q.distance_m))
        })
        .expect("at least one candidate")
}

/// Where a position is on the map: the inverse of [`snap`] (a point at an intersection, or
/// `offset_m` along a link's straight line).
pub fn xy(net: &Network, p: Position) -> (f64, f64) {
    match p {
        Position::At(m) => {
            let i = net.intersection(m);
            (i.x_m, i.y_m)
        }
        Position::On { link, offset_m } => {
            let l = net.link(link);
            let (a, b) = (net.intersection(l.from), net.intersection(l.to));
            let f = if l.length_m > 0.0 {
                (offset_m / l.length_m).clamp(0.0, 1.0)
            } else {
                0.0
            };
            (a.x_m + (b.x_m - a.x_m) * f, a.y_m + (b.y_m - a.y_m) * f)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::GridSpec;

    fn grid() -> Network {
        Network::grid(GridSpec {
            rows: 2,
            cols: 3,
            block_x_m: 433.0,
            block_y_m: 250.0,
            free_flow_mps: 13.9,
            capacity: 4.0,
        })
        .unwrap()
    }

    #[test]
    fn a_point_near_an_intersection_is_at_it() {
        let net = grid();
        let m = net.intersection_by_name("r0c1").unwrap();
        let p = net.intersection(m);
        assert_eq!(snap(&net, p.x_m + 2.0, p.y_m - 1.0, 15.0, 5.0), Snap::At(m));
    }

    #[test]
    fn a_point_on_a_road_gives_both_directions_at_the_same_offset_from_their_starts() {
        let net = grid();
        let (a, b) = (
            net.intersection_by_name("r0c0").unwrap(),
            net.intersection_by_name("r0c1").unwrap(),
        );
        let (pa, pb) = (net.intersection(a), net.intersection(b));
        let x = pa.x_m + 0.25 * (pb.x_m - pa.x_m);
        let y = pa.y_m + 0.25 * (pb.y_m - pa.y_m) + 3.0;
        let Snap::On(c) = snap(&net, x, y, 15.0, 5.0) else {
            panic!("on the road")
        };
        assert_eq!(c.len(), 2);
        let ab = net.link_between(a, b).unwrap();
        let fwd = c.iter().find(|c| c.link == ab).unwrap();
        assert!((fwd.offset_m - 0.25 * net.link(ab).length_m).abs() < 1e-6);
        assert!((fwd.distance_m - 3.0).abs() < 1e-9);
        let back = c.iter().find(|c| c.link != ab).unwrap();
        assert!((back.offset_m - 0.75 * net.link(back.link).length_m).abs() < 1e-6);
        // Told to go to r0c1 from r0c0: the forward link.
        assert_eq!(choose(&net, &c, Position::At(a), Some(b)).link, ab);
        // Standing at r0c1 and sent to r0c0: the other one.
        assert_eq!(choose(&net, &c, Position::At(b), Some(a)).link, back.link);
    }

    #[test]
    fn a_point_far_from_every_road_is_off_the_network() {
        let net = grid();
        match snap(&net, 216.0, 125.0, 15.0, 5.0) {
            Snap::Off { nearest_m } => assert!(nearest_m > 100.0, "{nearest_m}"),
            s => panic!("{s:?}"),
        }
    }
}
