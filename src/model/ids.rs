//! Dense, typed identifiers for the world model.
//!
//! Every element of the network and fleet is addressed by a small dense index wrapped in a
//! newtype, so a link index can never be passed where an intersection is expected, and state can
//! live in flat vectors indexed by `id.index()` (the simulator's hot loop depends on that).

use serde::{Deserialize, Serialize};

macro_rules! dense_id {
    ($(#[$doc:meta])* $name:ident) => {
        $(#[$doc])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
        #[serde(transparent)]
        pub struct $name(pub u32);

        impl $name {
            /// The id as a vector index.
            #[inline]
            pub fn index(self) -> usize {
                self.0 as usize
            }

            /// Builds an id from a vector index; panics only if the index exceeds `u32::MAX`,
            /// which the network and fleet builders rule out.
            #[inline]
            pub fn from_index(i: usize) -> Self {
                Self(u32::try_from(i).expect("dense id exceeds u32"))
            }
        }

        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                write!(f, "{}", self.0)
            }
        }
    };
}

dense_id!(
    /// An intersection (paper: m ∈ 𝓜).
    IntersectionId
);
dense_id!(
    /// A directed link: one direction of a road (`Network::road_of`, `Network::road_links`).
    LinkId
);
dense_id!(
    /// A road, one-way (one link) or two-way (two) (paper: l ∈ 𝓛).
    RoadId
);
dense_id!(
    /// A connected vehicle (paper: v ∈ 𝓥).
    VehicleId
);
dense_id!(
    /// A radio resource block within one slot (paper: n ∈ 𝓝).
    RbId
);

/// Compass direction of an outgoing link, used by the 4-way action encoding (N, E, S, W).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Direction {
    North = 0,
    East = 1,
    South = 2,
    West = 3,
}

impl Direction {
    /// All four directions in action-vector order.
    pub const ALL: [Direction; 4] = [
        Direction::North,
        Direction::East,
        Direction::South,
        Direction::West,
    ];

    /// The direction of the vector (dx, dy), y pointing north; ties go clockwise from north.
    pub fn from_vector(dx: f64, dy: f64) -> Direction {
        if dy.abs() >= dx.abs() {
            if dy >= 0.0 {
                Direction::North
            } else {
                Direction::South
            }
        } else if dx > 0.0 {
            Direction::East
        } else {
            Direction::West
        }
    }

    /// Position in the action vector.
    pub fn index(self) -> usize {
        self as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn directions_follow_the_compass() {
        assert_eq!(Direction::from_vector(0.0, 5.0), Direction::North);
        assert_eq!(Direction::from_vector(5.0, 0.0), Direction::East);
        assert_eq!(Direction::from_vector(0.0, -5.0), Direction::South);
        assert_eq!(Direction::from_vector(-5.0, 0.0), Direction::West);
    }
}
