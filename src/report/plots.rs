//! The paper's figures (§IV, Figs. 3–6) as SVG, drawn with `plotters`.
//!
//! Every function takes plain data and an output path and writes one self-contained SVG.
//! Non-finite values (NaN, ±∞) and `None` are skipped: a line is broken where a value is
//! missing, never drawn through it. Series keep their colour by position, so callers that pass
//! the same policies in the same order get the same colours in every figure.

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::ops::Range;
use std::path::{Path, PathBuf};
use thiserror::Error;

mod figures;
mod sweep;

pub use figures::{aoi_over_time, reward_curves, road_travel_times, vehicle_travel_times};
pub use sweep::{sweep, SweepSeries};

/// A plot could not be written.
#[derive(Debug, Error)]
#[error("plot {path}: {reason}")]
pub struct PlotError {
    pub path: PathBuf,
    pub reason: String,
}

/// One line: `(x, y)` points in x order; `dashed` marks a reference series.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub dashed: bool,
}

/// One policy's realised travel time per road index (`None` where no CV traversed the road).
#[derive(Clone, Debug, PartialEq)]
pub struct RoadSeries {
    pub label: String,
    pub travel_time_s: Vec<Option<f64>>,
    pub dashed: bool,
}

/// A mean with its 95% confidence half-width (NaN where unknown).
#[derive(Clone, Debug, PartialEq)]
pub struct Interval {
    pub label: String,
    pub mean: f64,
    pub ci95: f64,
}

/// A labelled horizontal reference value.
#[derive(Clone, Debug, PartialEq)]
pub struct Reference {
    pub label: String,
    pub value: f64,
}

/// Fig. 3 axis titles.
pub const FIG3_X: &str = "Training episode";
pub const FIG3_Y: &str = "Mean reward per step";
/// Fig. 4 axis titles.
pub const FIG4_X: &str = "Time (s)";
pub const FIG4_Y: &str = "Mean AoI of active CVs (ms)";
/// Fig. 5 axis titles.
pub const FIG5_X: &str = "Road index";
pub const FIG5_Y: &str = "Mean realised road travel time (s)";
/// Fig. 6 axis titles.
pub const FIG6_X: &str = "Policy";
pub const FIG6_Y: &str = "Mean vehicle travel time (s)";

/// Fig. 4 traces are averaged into at most this many time bins (readable, and a small SVG).
pub const MAX_AOI_BINS: usize = 300;

const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

fn color(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

const SIZE: (u32, u32) = (960, 600);
const FONT: &str = "sans-serif";
type Res = Result<(), Box<dyn std::error::Error>>;
type Chart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

fn wrap(
    path: &Path,
    f: impl FnOnce(&DrawingArea<SVGBackend<'_>, Shift>) -> Res,
) -> Result<(), PlotError> {
    let err = |reason: String| PlotError {
        path: path.to_path_buf(),
        reason,
    };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| err(e.to_string()))?;
    }
    let root = SVGBackend::new(path, SIZE).into_drawing_area();
    f(&root).map_err(|e| err(e.to_string()))?;
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}

/// The maximal runs of consecutive finite points (a missing value breaks a line).
pub fn finite_runs(points: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
    let mut out = Vec::new();
    let mut cur = Vec::new();
    for &(x, y) in points {
        if x.is_finite() && y.is_finite() {
            cur.push((x, y));
        } else if !cur.is_empty() {
            out.push(std::mem::take(&mut cur));
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

/// Averages `points` in consecutive bins of `size` points (x and y both averaged, non-finite
/// points skipped; a bin with no finite point becomes a gap). `size <= 1` leaves them as they are.
pub fn bin_mean(points: &[(f64, f64)], size: usize) -> Vec<(f64, f64)> {
    if size <= 1 {
        return points.to_vec();
    }
    points
        .chunks(size)
        .map(|c| {
            let f: Vec<_> = c
                .iter()
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .collect();
            if f.is_empty() {
                (f64::NAN, f64::NAN)
            } else {
                let n = f.len() as f64;
                (
                    f.iter().map(|p| p.0).sum::<f64>() / n,
                    f.iter().map(|p| p.1).sum::<f64>() / n,
                )
            }
        })
        .collect()
}

/// Grows `y` upwards so the top `entries` legend rows (about 22 px each of a ~470 px plot)
/// cover no data.
fn legend_room(y: Range<f64>, entries: usize) -> Range<f64> {
    let f = ((entries as f64 * 22.0 + 14.0) / 470.0).min(0.6);
    y.start..(y.start + (y.end - y.start) / (1.0 - f))
}

/// `x` with about three significant digits.
fn short_number(x: f64) -> String {
    if x >= 100.0 {
        format!("{x:.0}")
    } else if x >= 10.0 {
        format!("{x:.1}")
    } else {
        format!("{x:.2}")
    }
}

/// Integer tick labels only (episode and road indices); other ticks stay blank.
fn integer_label(v: &f64) -> String {
    let r = v.round();
    if (v - r).abs() < 1e-6 {
        format!("{r:.0}")
    } else {
        String::new()
    }
}

/// Trailing moving average over `w` points (finite values only; NaN where none).
pub fn moving_average(points: &[(f64, f64)], w: usize) -> Vec<(f64, f64)> {
    let w = w.max(1);
    (0..points.len())
        .map(|i| {
            let win = &points[(i + 1).saturating_sub(w)..=i];
            let ys: Vec<f64> = win.iter().map(|p| p.1).filter(|y| y.is_finite()).collect();
            let y = if ys.is_empty() {
                f64::NAN
            } else {
                ys.iter().sum::<f64>() / ys.len() as f64
            };
            (points[i].0, y)
        })
        .collect()
}

/// A padded axis range covering the finite `values` (0..1 when there are none).
fn axis(values: impl IntoIterator<Item = f64>, pad_frac: f64) -> Range<f64> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.into_iter().filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return 0.0..1.0;
    }
    if hi - lo < 1e-12 {
        let d = if lo.abs() > 1e-12 {
            lo.abs() * 0.1
        } else {
            1.0
        };
        return (lo - d)..(hi + d);
    }
    let p = (hi - lo) * pad_frac;
    (lo - p)..(hi + p)
}

fn base_chart<'a, 'b>(
    root: &'a DrawingArea<SVGBackend<'b>, Shift>,
    title: &str,
    x: Range<f64>,
    y: Range<f64>,
    x_label_area: u32,
) -> Result<Chart<'a, 'b>, Box<dyn std::error::Error>> {
    root.fill(&WHITE)?;
    Ok(ChartBuilder::on(root)
        .caption(title, (FONT, 22))
        .margin(18)
        .x_label_area_size(x_label_area)
        .y_label_area_size(80)
        .build_cartesian_2d(x, y)?)
}

fn legend<'a, 'b: 'a>(chart: &mut Chart<'a, 'b>) -> Res {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, 14))
        .draw()?;
    Ok(())
}

/// Draws `pts` (already finite) as a solid or dashed line with markers when sparse; registers
/// the legend entry when `label` is given.
fn draw_line<'a, 'b: 'a>(
    chart: &mut Chart<'a, 'b>,
    pts: &[(f64, f64)],
    style: ShapeStyle,
    dashed: bool,
    markers: bool,
    label: Option<&str>,
) -> Res {
    let mut first = true;
    for run in finite_runs(pts) {
        let anno = if dashed {
            chart.draw_series(DashedLineSeries::new(run.clone(), 8, 5, style))?
        } else {
            chart.draw_series(LineSeries::new(run.clone(), style))?
        };
        if let (true, Some(l)) = (first, label) {
            if dashed {
                anno.label(l).legend(move |(x, y)| {
                    DashedPathElement::new(vec![(x, y), (x + 24, y)], 5, 3, style)
                });
            } else {
                anno.label(l)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], style));
            }
        }
        first = false;
        if markers {
            chart.draw_series(run.iter().map(|&p| Circle::new(p, 3, style.filled())))?;
        }
    }
    Ok(())
}

fn horizontal_reference(chart: &mut Chart<'_, '_>, x: &Range<f64>, value: f64, label: &str) -> Res {
    if value.is_finite() {
        let style = BLACK.stroke_width(2);
        chart
            .draw_series(DashedLineSeries::new(
                vec![(x.start, value), (x.end, value)],
                8,
                5,
                style,
            ))?
            .label(label)
            .legend(move |(x, y)| DashedPathElement::new(vec![(x, y), (x + 24, y)], 5, 3, style));
    }
    Ok(())
}

#[cfg(test)]
mod tests;
