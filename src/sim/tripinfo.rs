//! SUMO trip information out (issue #26 §3): one `<tripinfo>` per journey that reached its
//! destination, in the format of SUMO's `--tripinfo-output` (`tripinfo_file.xsd`), so a run of
//! agdrp's own simulator and a SUMO run of the same trips ([`super::trips`]) are read by the same
//! tools and compared trip by trip (`scripts/sumo-vs-model`).
//!
//! What each attribute holds (SUMO's meaning, on agdrp's world model):
//! - `depart`: when it left its origin (its first hop); `departDelay`: from entering the cell
//!   (a trip's `depart` slot) to that; `arrival`: when it stood at its destination; `duration`:
//!   the difference, the figure `vehicle_travel_time_s` averages.
//! - `departLane` / `arrivalLane`: the first and last link (`EDGE_0`, the model has one lane a
//!   link); `departPos` 0 and `departSpeed` 0 (it starts from the junction at rest),
//!   `arrivalPos` the last link's length, `arrivalSpeed` its speed on the last move.
//! - `routeLength`: the links' lengths; `waitingTime` / `waitingCount`: the slots stood at
//!   intersections waiting for a next hop after departing, and how many such stands;
//!   `timeLoss`: `duration` less the time its links take at `min(cruise, v_ff)` with the
//!   roads empty (SUMO's: time lost driving below the ideal speed).
//! - `speedFactor`: its cruising speed over the route's mean free-flow speed (SUMO's desired
//!   speed is the factor times the limit); `stopTime` 0, `rerouteNo` 0, `vType`
//!   `DEFAULT_VEHTYPE`, `devices` `tripinfo_ID`, as SUMO writes them.
//!
//! Journeys still out when the run ends are not written (SUMO writes them only with
//! `--tripinfo-output.write-unfinished`). Pure: writes to any [`Write`].

use super::env::Environment;
use super::fcd::xml_escape;
use super::journey::{name, Arrival};
use std::io::{self, Write};

/// Writes an episode's tripinfo, the arrivals of each step as they happen.
pub struct TripinfoWriter<W: Write> {
    out: W,
}

/// The document's start: the XML declaration and `<tripinfos>` naming SUMO's schema.
pub const HEADER: &str = concat!(
    "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n",
    "<tripinfos xmlns:xsi=\"http://www.w3.org/2001/XMLSchema-instance\" ",
    "xsi:noNamespaceSchemaLocation=\"http://sumo.dlr.de/xsd/tripinfo_file.xsd\">\n"
);
/// What closes the document.
pub const FOOTER: &str = "</tripinfos>\n";

impl<W: Write> TripinfoWriter<W> {
    /// Starts the document.
    pub fn new(mut out: W) -> io::Result<Self> {
        out.write_all(HEADER.as_bytes())?;
        Ok(TripinfoWriter { out })
    }

    /// Writes the journeys that ended in the environment's last step. Call it after `reset`
    /// and after every `step`.
    pub fn slot(&mut self, env: &Environment) -> io::Result<()> {
        let slot_s = env.scenario().slot_ms / 1000.0;
        for a in env.arrivals() {
            tripinfo(&mut self.out, env, a, slot_s)?;
        }
        Ok(())
    }

    /// Closes the document and hands the sink back (flushed).
    pub fn finish(mut self) -> io::Result<W> {
        self.out.write_all(FOOTER.as_bytes())?;
        self.out.flush()?;
        Ok(self.out)
    }
}

/// One `<tripinfo>` element, in SUMO's attribute order (its tools parse by pattern).
fn tripinfo(out: &mut impl Write, env: &Environment, a: &Arrival, slot_s: f64) -> io::Result<()> {
    let net = env.network();
    let j = &a.journey;
    let (Some(first), Some(last), Some(departed)) = (j.first_link, j.last_link, j.departed) else {
        return Ok(()); // an arrival has entered at least one link
    };
    let id = xml_escape(&name(env.trips(), a.vehicle, j.trip, a.journey_no));
    let depart = departed as f64 * slot_s;
    let arrival = a.arrived as f64 * slot_s;
    let duration = arrival - depart;
    let delay = departed.saturating_sub(j.born) as f64 * slot_s;
    let lane = |l| format!("{}_0", xml_escape(&net.link_name(l)));
    let arrival_pos = net.link(last).length_m;
    let time_loss = (duration - j.ideal_s).max(0.0);
    let speed_factor = if j.route_m > 0.0 {
        a.cruise_mps * j.free_flow_s / j.route_m
    } else {
        1.0
    };
    writeln!(
        out,
        concat!(
            r#"    <tripinfo id="{id}" depart="{depart:.2}" departLane="{dl}" departPos="0.00" "#,
            r#"departSpeed="0.00" departDelay="{delay:.2}" arrival="{arrival:.2}" "#,
            r#"arrivalLane="{al}" arrivalPos="{ap:.2}" arrivalSpeed="{asp:.2}" "#,
            r#"duration="{duration:.2}" routeLength="{rl:.2}" waitingTime="{wt:.2}" "#,
            r#"waitingCount="{wc}" stopTime="0.00" timeLoss="{tl:.2}" rerouteNo="0" "#,
            r#"devices="tripinfo_{id}" vType="DEFAULT_VEHTYPE" speedFactor="{sf:.2}" vaporized=""/>"#
        ),
        id = id,
        depart = depart,
        dl = lane(first),
        delay = delay,
        arrival = arrival,
        al = lane(last),
        ap = arrival_pos,
        asp = a.arrival_speed_mps.max(0.0),
        duration = duration,
        rl = j.route_m,
        wt = j.wait_slots as f64 * slot_s,
        wc = j.waits,
        tl = time_loss,
        sf = speed_factor.max(0.01),
    )
}
