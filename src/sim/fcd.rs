//! SUMO floating car data out (issue #26 §4): a run's true vehicle states in the format of
//! SUMO's `--fcd-output` (`fcd_file.xsd`), so SUMO's tools (`traceExporter.py`, `sumo-gui`,
//! `plot_trajectories.py`) read agdrp's runs.
//!
//! One `<timestep time="…">` per written slot, one `<vehicle>` per CV in the cell: `x`, `y`
//! (metres, the network's coordinates: y grows northwards, as in SUMO), `angle` (SUMO's:
//! degrees clockwise from north), `speed` (m/s, the mobility rule's), and on a link its
//! `edge` (the API's link name `FROM->TO`), `lane` (`EDGE_0`: the model has one lane a
//! link) and `pos` (metres from the link's start). A CV waiting at an intersection is written
//! there at speed 0 with no edge. FCD names a journey ([`Environment::journey_name`]): a trip
//! file's trip by its id, else CV `i`'s first journey `cv{i}` and the one after k earlier ones
//! `cv{i}.{k}` (continuous demand reuses ids). Pure: writes to any [`Write`].

use super::env::Environment;
use crate::model::bs::Position;
use crate::model::snap::xy;
use crate::model::Network;
use std::io::{self, Write};

/// Writes an episode's floating car data, a slot at a time.
pub struct FcdWriter<W: Write> {
    out: W,
    /// Write every `period`-th slot (SUMO's `--device.fcd.period`, in slots).
    period: u64,
}

impl<W: Write> FcdWriter<W> {
    /// Starts the document. `period` (≥ 1) is in slots.
    pub fn new(mut out: W, period: u64) -> io::Result<Self> {
        out.write_all(HEADER.as_bytes())?;
        Ok(FcdWriter {
            out,
            period: period.max(1),
        })
    }

    /// Writes the environment's current slot as a timestep if it is a `period`-th slot. Call
    /// it after `reset` and after every `step`.
    pub fn slot(&mut self, env: &Environment) -> io::Result<()> {
        let slot = env.slot();
        if slot % self.period != 0 {
            return Ok(());
        }
        let net = env.network();
        timestep(&mut self.out, slot as f64 * env.scenario().slot_ms / 1000.0)?;
        for (v, pos, _) in env.true_positions().filter(|(_, _, active)| *active) {
            let id = env.journey_name(v);
            vehicle(&mut self.out, net, &id, pos, Some(env.true_speed_mps(v)))?;
        }
        self.out.write_all(TIMESTEP_END.as_bytes())
    }

    /// Closes the document and hands the sink back (flushed).
    pub fn finish(mut self) -> io::Result<W> {
        self.out.write_all(FOOTER.as_bytes())?;
        self.out.flush()?;
        Ok(self.out)
    }
}

/// The document's start: the XML declaration and `<fcd-export>` naming SUMO's schema.
pub const HEADER: &str = concat!(
    "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n",
    "<fcd-export xmlns:xsi=\"http://www.w3.org/2001/XMLSchema-instance\" ",
    "xsi:noNamespaceSchemaLocation=\"http://sumo.dlr.de/xsd/fcd_file.xsd\">\n"
);
/// What closes a timestep.
pub const TIMESTEP_END: &str = "    </timestep>\n";
/// What closes the document.
pub const FOOTER: &str = "</fcd-export>\n";

/// Opens the timestep at `time_s` (seconds, SUMO's two decimals).
pub fn timestep(out: &mut impl Write, time_s: f64) -> io::Result<()> {
    writeln!(out, r#"    <timestep time="{:.2}">"#, time_s.max(0.0))
}

/// Writes one `<vehicle>` element of a timestep: `id` (escaped here) at `pos` on `net`,
/// with `speed` when known. The one encoding of a position as FCD, for the simulator's
/// truth and the server's reported positions alike.
pub fn vehicle(
    out: &mut impl Write,
    net: &Network,
    id: &str,
    pos: Position,
    speed: Option<f64>,
) -> io::Result<()> {
    // SUMO's own attribute order: its tools parse FCD by pattern (sumolib's `parse_fast`), so
    // the order matters to them (plot_trajectories.py draws nothing otherwise).
    let id = xml_escape(id);
    let (x, y) = xy(net, pos);
    let on = match pos {
        Position::On { link, offset_m } => Some((link, net.link(link), offset_m)),
        Position::At(_) => None,
    };
    write!(out, r#"        <vehicle id="{id}" x="{x:.2}" y="{y:.2}""#)?;
    if let Some((_, l, _)) = on {
        let (a, b) = (net.intersection(l.from), net.intersection(l.to));
        write!(
            out,
            r#" angle="{:.2}""#,
            sumo_angle(b.x_m - a.x_m, b.y_m - a.y_m)
        )?;
    }
    write!(out, r#" type="DEFAULT_VEHTYPE""#)?;
    if let Some(s) = speed {
        write!(out, r#" speed="{:.2}""#, s.max(0.0))?;
    }
    if let Some((link, l, offset_m)) = on {
        let edge = xml_escape(&net.link_name(link));
        let pos_m = offset_m.clamp(0.0, l.length_m);
        write!(out, r#" pos="{pos_m:.2}" lane="{edge}_0" edge="{edge}""#)?;
    }
    writeln!(out, "/>")
}

/// `seconds` as a whole number (≥ 1) of slots of `slot_ms`, or None when it is not one: the
/// period of an FCD file (`simulate --fcd-period`) and of a served window alike.
pub fn whole_slots(seconds: f64, slot_ms: f64) -> Option<u64> {
    let n = seconds * 1000.0 / slot_ms;
    let ok =
        seconds.is_finite() && seconds > 0.0 && (n - n.round()).abs() <= 1e-6 && n.round() >= 1.0;
    ok.then(|| n.round() as u64)
}

/// SUMO's heading of a move `(dx, dy)`: degrees clockwise from north, in `[0, 360)`.
pub fn sumo_angle(dx: f64, dy: f64) -> f64 {
    let a = dx.atan2(dy).to_degrees();
    if a < 0.0 {
        a + 360.0
    } else {
        a
    }
}

/// `s` with XML's five special characters escaped, for an attribute value.
pub fn xml_escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c => out.push(c),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sumo_headings_run_clockwise_from_north() {
        assert_eq!(sumo_angle(0.0, 1.0), 0.0);
        assert_eq!(sumo_angle(1.0, 0.0), 90.0);
        assert_eq!(sumo_angle(0.0, -1.0), 180.0);
        assert_eq!(sumo_angle(-1.0, 0.0), 270.0);
    }

    #[test]
    fn a_period_is_a_whole_number_of_slots_or_none() {
        assert_eq!(whole_slots(0.5, 100.0), Some(5));
        assert_eq!(whole_slots(0.9, 300.0), Some(3));
        for bad in [0.15, 0.0, -1.0, f64::NAN, f64::INFINITY, 0.01] {
            assert_eq!(whole_slots(bad, 100.0), None, "{bad}");
        }
    }

    #[test]
    fn attribute_values_escape_what_xml_reserves() {
        assert_eq!(xml_escape(r#"a->b&"c'<"#), "a-&gt;b&amp;&quot;c&apos;&lt;");
    }
}
