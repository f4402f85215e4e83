//! SUMO trips in (issue #26 §3): a `*.trips.xml` / `*.rou.xml` of `<trip>`s as the demand of a
//! run, so agdrp's own simulator drives the very trips SUMO drives and the two can be judged
//! trip by trip (docs/SUMO.md, "agdrp's world model beside SUMO's").
//!
//! A scenario names the file (`[demand] trips = "grid.trips.xml"`); each trip enters the cell
//! at the first slot at or after its `depart` (SUMO's insertion step), standing at its
//! `fromJunction`, bound for its `toJunction` — agdrp's CVs go junction to junction, so the
//! trips must name junctions (`randomTrips.py --junction-taz`). Its cruising speed is drawn
//! from the fleet's range as for any entry ([`super::demand`]).
//!
//! What is read: the root `<routes>`; every `<trip>` with `id`, `depart` (seconds, a finite
//! number ≥ 0), `fromJunction` and `toJunction`; `<vType>` and `<vTypeDistribution>` are
//! skipped (the model has one vehicle type). Anything else — a `<vehicle>` with its route, a
//! `<flow>`, a `<person>`, a trip between edges, `depart="triggered"` — is refused naming the
//! element, never dropped silently. Trips are taken in order of `depart` (ties in file order).
//!
//! Pure: bytes in (gzip recognised by its magic bytes), trips out; [`resolve`] ties them to a
//! network.

use crate::model::sumo_net::{parse_xml, xml_text, XmlFileError};
use crate::model::{IntersectionId, Network};
use thiserror::Error;

/// Why a trip file could not be used; every variant names the element.
#[derive(Debug, Error)]
pub enum TripsError {
    #[error(transparent)]
    File(#[from] XmlFileError),
    #[error("not a SUMO route file: the root element is <{0}>, expected <routes>")]
    NotRoutes(String),
    #[error("<{element}> (the {}th element) is not read: agdrp takes <trip>s between junctions (randomTrips.py --junction-taz)", index + 1)]
    Unsupported { element: String, index: usize },
    #[error("<trip id={id:?}>: attribute {attribute:?} {problem}")]
    Attribute {
        id: String,
        attribute: &'static str,
        problem: String,
    },
    #[error("trip {0:?} appears twice")]
    DuplicateId(String),
    #[error("the file has no trips")]
    NoTrips,
    #[error("trip {trip:?}: junction {junction:?} is not an intersection of the network")]
    UnknownJunction { trip: String, junction: String },
    #[error("trip {trip:?} starts and ends at junction {junction:?}")]
    SameEnds { trip: String, junction: String },
    #[error("trip {trip:?} departs at {depart_s:e} s, past the last slot a run counts to ({max_s:e} s at {slot_s} s slots)")]
    DepartsTooLate {
        trip: String,
        depart_s: f64,
        slot_s: f64,
        max_s: f64,
    },
}

/// The last slot a departure may fall in: 2⁵³, past which a slot number is no longer exact
/// as the `f64` it is computed from (and a `u64` cast would saturate).
const MAX_SLOT: f64 = 9_007_199_254_740_992.0;

/// One trip as the file gives it.
#[derive(Clone, Debug, PartialEq)]
pub struct Trip {
    pub id: String,
    pub depart_s: f64,
    pub from: String,
    pub to: String,
}

/// A trip tied to a network and a slot length: what [`super::demand::Demand`] lets in.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScheduledTrip {
    /// The slot it enters at.
    pub slot: u64,
    pub origin: IntersectionId,
    pub destination: IntersectionId,
    /// Its index in the trip table (its id: [`TripTable::id`]).
    pub index: u32,
}

/// An episode's trips: their ids (for output) and their schedule, in entry order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TripTable {
    ids: Vec<String>,
    schedule: Vec<ScheduledTrip>,
}

impl TripTable {
    /// The id of trip `index` (as the file named it).
    pub fn id(&self, index: u32) -> &str {
        &self.ids[index as usize]
    }

    /// The trips in entry order (slot, then file order).
    pub fn schedule(&self) -> &[ScheduledTrip] {
        &self.schedule
    }

    pub fn len(&self) -> usize {
        self.schedule.len()
    }

    pub fn is_empty(&self) -> bool {
        self.schedule.is_empty()
    }
}

const SKIPPED: [&str; 2] = ["vType", "vTypeDistribution"];

/// Reads a SUMO route file of trips between junctions (plain or gzip), sorted by `depart`.
pub fn read_sumo_trips(bytes: &[u8]) -> Result<Vec<Trip>, TripsError> {
    let text = xml_text(bytes)?;
    let doc = parse_xml(&text)?;
    let root = doc.root_element();
    if root.tag_name().name() != "routes" {
        return Err(TripsError::NotRoutes(root.tag_name().name().to_owned()));
    }
    let mut trips = Vec::new();
    let mut seen = std::collections::HashSet::new();
    for (index, node) in root.children().filter(|n| n.is_element()).enumerate() {
        let name = node.tag_name().name();
        if SKIPPED.contains(&name) {
            continue;
        }
        if name != "trip" {
            let element = name.to_owned();
            return Err(TripsError::Unsupported { element, index });
        }
        let id = node.attribute("id").unwrap_or("").to_owned();
        let bad = |attribute, problem: &str| TripsError::Attribute {
            id: id.clone(),
            attribute,
            problem: problem.to_owned(),
        };
        if id.is_empty() {
            return Err(bad("id", "is missing or empty"));
        }
        let text_of = |attribute: &'static str| {
            node.attribute(attribute)
                .filter(|v| !v.is_empty())
                .ok_or_else(|| match attribute {
                    "fromJunction" | "toJunction" if node.has_attribute("from") => bad(
                        attribute,
                        "is missing: the trip runs between edges; make trips between junctions (randomTrips.py --junction-taz)",
                    ),
                    _ => bad(attribute, "is missing or empty"),
                })
        };
        let depart = text_of("depart")?;
        let depart_s = depart
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite() && *x >= 0.0)
            .ok_or_else(|| {
                bad(
                    "depart",
                    &format!("is not a number of seconds >= 0: {depart:?}"),
                )
            })?;
        let from = text_of("fromJunction")?.to_owned();
        let to = text_of("toJunction")?.to_owned();
        if !seen.insert(id.clone()) {
            return Err(TripsError::DuplicateId(id));
        }
        trips.push(Trip {
            id,
            depart_s,
            from,
            to,
        });
    }
    if trips.is_empty() {
        return Err(TripsError::NoTrips);
    }
    trips.sort_by(|a, b| a.depart_s.total_cmp(&b.depart_s));
    Ok(trips)
}

/// Ties trips to `net`'s intersections (by name) and to slots of `slot_s` seconds.
pub fn resolve(trips: &[Trip], net: &Network, slot_s: f64) -> Result<TripTable, TripsError> {
    let mut table = TripTable::default();
    for (i, t) in trips.iter().enumerate() {
        let find = |junction: &str| {
            net.intersection_by_name(junction)
                .ok_or_else(|| TripsError::UnknownJunction {
                    trip: t.id.clone(),
                    junction: junction.to_owned(),
                })
        };
        let (origin, destination) = (find(&t.from)?, find(&t.to)?);
        if origin == destination {
            let junction = t.from.clone();
            return Err(TripsError::SameEnds {
                trip: t.id.clone(),
                junction,
            });
        }
        // The first slot at or after the departure, as SUMO inserts at the first step at
        // or after `depart`; the tolerance keeps 0.3 s at 0.1 s slots slot 3, not 4.
        let slot = (t.depart_s / slot_s - 1e-9).ceil().max(0.0);
        if slot.is_nan() || slot > MAX_SLOT {
            return Err(TripsError::DepartsTooLate {
                trip: t.id.clone(),
                depart_s: t.depart_s,
                slot_s,
                max_s: MAX_SLOT * slot_s,
            });
        }
        table.ids.push(t.id.clone());
        table.schedule.push(ScheduledTrip {
            slot: slot as u64,
            origin,
            destination,
            index: i as u32,
        });
    }
    Ok(table)
}

#[cfg(test)]
mod tests;
