//! How a per-vehicle actor's RB output ranks CVs for the slot's RBs.
//!
//! Paper §III-A ("General Setup"): the continuous RB outputs are mapped to binary channel
//! allocations, each RB to at most one CV and each CV at most one RB (constraints C1/C2 of
//! §II-B). The matching itself is `model::radio::greedy_by_priority` (highest priority first,
//! all RBs used while enough CVs are active); this module only turns one actor output into a
//! CV's priority. Pure: no I/O, no tch.

use serde::{Deserialize, Serialize};

/// How the per-vehicle actor's fifth output `o ∈ [−1, 1]` ranks CVs for RBs (saved in the
/// policy file: the actor was trained against one ranking and must be decoded by it).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RbDecoding {
    /// The paper's: `o` is the priority itself. From scratch a shared actor maps most CVs to
    /// nearly the same priority, and with 100 CVs per RB (`congested`) it starves some of them:
    /// measured mean AoI 2× the round-robin bound after 24,000 SAC updates (docs/RESULTS.md).
    #[default]
    Priority,
    /// `o` scales the CV's staleness: priority = `(A_v + 1)·e^o`. An actor that outputs 0 is
    /// max-age-first — AoI-optimal while the fleet is whole — and the learned part is a
    /// departure from it (a CV ranked as if up to e ≈ 2.7× staler or fresher), e.g. to refresh
    /// CVs on links where a stale picture misleads routing.
    AoiWeighted,
}

impl RbDecoding {
    /// The CLI and file name of the decoding.
    pub fn name(self) -> &'static str {
        match self {
            RbDecoding::Priority => "priority",
            RbDecoding::AoiWeighted => "aoi-weighted",
        }
    }

    /// The RB priority of a CV of AoI `aoi_slots` for actor output `o`: what the greedy
    /// matching ranks CVs by.
    pub fn priority(self, o: f32, aoi_slots: u64) -> f64 {
        match self {
            RbDecoding::Priority => o as f64,
            RbDecoding::AoiWeighted => (aoi_slots as f64 + 1.0) * (o as f64).exp(),
        }
    }
}

impl std::str::FromStr for RbDecoding {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "priority" => Ok(RbDecoding::Priority),
            "aoi-weighted" => Ok(RbDecoding::AoiWeighted),
            _ => Err(format!(
                "unknown RB decoding {s:?} (expected priority or aoi-weighted)"
            )),
        }
    }
}
