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

/// Fig. 3: mean reward per step vs training episode, one line per run. Runs longer than 30
/// episodes are drawn thin per episode with a thick moving average on top.
pub fn reward_curves(path: &Path, runs: &[Series]) -> Result<(), PlotError> {
    wrap(path, |root| {
        let longest = runs.iter().map(|r| r.points.len()).max().unwrap_or(0);
        let window = if longest > 30 {
            (longest / 25).clamp(2, 50)
        } else {
            1
        };
        let mut x = axis(runs.iter().flat_map(|r| r.points.iter().map(|p| p.0)), 0.02);
        if x.end - x.start < 2.0 {
            let c = (x.start + x.end) / 2.0;
            x = (c - 1.0)..(c + 1.0);
        }
        let y = legend_room(
            axis(runs.iter().flat_map(|r| r.points.iter().map(|p| p.1)), 0.05),
            runs.len(),
        );
        let title = if window > 1 {
            format!("Fig. 3: training reward (thin: per episode; thick: {window}-episode moving average)")
        } else {
            "Fig. 3: training reward per episode".to_string()
        };
        let mut chart = base_chart(root, &title, x, y, 50)?;
        chart
            .configure_mesh()
            .x_desc(FIG3_X)
            .y_desc(FIG3_Y)
            .axis_desc_style((FONT, 16))
            .label_style((FONT, 14))
            .x_label_formatter(&integer_label)
            .draw()?;
        for (i, r) in runs.iter().enumerate() {
            let c = color(i);
            if window > 1 {
                draw_line(
                    &mut chart,
                    &r.points,
                    c.mix(0.3).stroke_width(1),
                    r.dashed,
                    false,
                    None,
                )?;
                let ma = moving_average(&r.points, window);
                draw_line(
                    &mut chart,
                    &ma,
                    c.stroke_width(3),
                    r.dashed,
                    false,
                    Some(&r.label),
                )?;
            } else {
                draw_line(
                    &mut chart,
                    &r.points,
                    c.stroke_width(2),
                    r.dashed,
                    true,
                    Some(&r.label),
                )?;
            }
        }
        legend(&mut chart)
    })
}

/// Fig. 4: mean AoI (ms) vs time (s) from per-slot traces, with a dashed line at `bound_ms`.
pub fn aoi_over_time(
    path: &Path,
    series: &[Series],
    bound_ms: Option<f64>,
) -> Result<(), PlotError> {
    wrap(path, |root| {
        let longest = series.iter().map(|s| s.points.len()).max().unwrap_or(0);
        let size = longest.div_ceil(MAX_AOI_BINS).max(1);
        let binned: Vec<Vec<(f64, f64)>> =
            series.iter().map(|s| bin_mean(&s.points, size)).collect();
        let x = axis(binned.iter().flat_map(|p| p.iter().map(|p| p.0)), 0.0);
        let y = legend_room(
            axis(
                binned
                    .iter()
                    .flat_map(|p| p.iter().map(|p| p.1))
                    .chain(bound_ms)
                    .chain([0.0]),
                0.05,
            ),
            series.len() + usize::from(bound_ms.is_some()),
        );
        let dt = series
            .iter()
            .find(|s| s.points.len() >= 2)
            .map(|s| s.points[1].0 - s.points[0].0)
            .unwrap_or(0.0);
        let title = if size > 1 && dt > 0.0 {
            format!(
                "Fig. 4: mean AoI over time (first evaluation seed; {} s bins)",
                short_number(dt * size as f64)
            )
        } else {
            "Fig. 4: mean AoI over time (first evaluation seed)".to_string()
        };
        let mut chart = base_chart(root, &title, x.clone(), y, 50)?;
        chart
            .configure_mesh()
            .x_desc(FIG4_X)
            .y_desc(FIG4_Y)
            .axis_desc_style((FONT, 16))
            .label_style((FONT, 14))
            .draw()?;
        for (i, (s, pts)) in series.iter().zip(&binned).enumerate() {
            let markers = pts.len() <= 30;
            draw_line(
                &mut chart,
                pts,
                color(i).stroke_width(2),
                s.dashed,
                markers,
                Some(&s.label),
            )?;
        }
        if let Some(b) = bound_ms {
            horizontal_reference(
                &mut chart,
                &x,
                b,
                &format!("AoI bound (V/N − 1)/2 = {b:.1} ms"),
            )?;
        }
        legend(&mut chart)
    })
}

/// Fig. 5: realised travel time per road index, one line with markers per policy (a road no
/// CV traversed is a gap).
pub fn road_travel_times(path: &Path, series: &[RoadSeries]) -> Result<(), PlotError> {
    wrap(path, |root| {
        let roads = series
            .iter()
            .map(|s| s.travel_time_s.len())
            .max()
            .unwrap_or(0);
        let x = -0.5..(roads.max(1) as f64 - 0.5);
        let y = legend_room(
            axis(
                series
                    .iter()
                    .flat_map(|s| s.travel_time_s.iter().flatten().copied())
                    .chain([0.0]),
                0.05,
            ),
            series.len(),
        );
        let mut chart = base_chart(
            root,
            "Fig. 5: realised travel time per road (first evaluation seed)",
            x,
            y,
            50,
        )?;
        let fmt = |v: &f64| {
            let r = v.round();
            if (v - r).abs() < 1e-6 && r >= 0.0 && (r as usize) < roads {
                format!("{r:.0}")
            } else {
                String::new()
            }
        };
        chart
            .configure_mesh()
            .x_desc(FIG5_X)
            .y_desc(FIG5_Y)
            .x_labels(roads.clamp(2, 40))
            .x_label_formatter(&fmt)
            .axis_desc_style((FONT, 16))
            .label_style((FONT, 14))
            .draw()?;
        for (i, s) in series.iter().enumerate() {
            let pts: Vec<(f64, f64)> = s
                .travel_time_s
                .iter()
                .enumerate()
                .map(|(r, v)| (r as f64, v.unwrap_or(f64::NAN)))
                .collect();
            let style = if s.dashed {
                BLACK.stroke_width(2)
            } else {
                color(i).stroke_width(2)
            };
            draw_line(
                &mut chart,
                &pts,
                style,
                s.dashed,
                roads <= 60,
                Some(&s.label),
            )?;
        }
        legend(&mut chart)
    })
}

/// Fig. 6: mean vehicle travel time with 95% CI whiskers per policy, and a dashed horizontal
/// line at `reference`. Policies with no finite mean get a name but no point.
pub fn vehicle_travel_times(
    path: &Path,
    policies: &[Interval],
    reference: Option<&Reference>,
) -> Result<(), PlotError> {
    wrap(path, |root| {
        let n = policies.len().max(1);
        let longest = policies
            .iter()
            .map(|p| p.label.chars().count())
            .max()
            .unwrap_or(4);
        let x = -0.5..(n as f64 - 0.5);
        let ci = |p: &Interval| if p.ci95.is_finite() { p.ci95 } else { 0.0 };
        let y = legend_room(
            axis(
                policies
                    .iter()
                    .flat_map(|p| [p.mean - ci(p), p.mean + ci(p)])
                    .chain(reference.map(|r| r.value))
                    .chain([0.0]),
                0.05,
            ),
            usize::from(reference.is_some()),
        );
        let y_lo = y.start;
        let label_area = (longest as u32 * 6 + 40).clamp(60, 300);
        let mut chart = base_chart(
            root,
            "Fig. 6: mean vehicle travel time (95% CI over evaluation seeds)",
            x,
            y,
            label_area,
        )?;
        // The mesh draws rotated labels centred on their tick (into the plot), so the policy
        // names are drawn here, rotated, ending just below their tick.
        chart
            .configure_mesh()
            .x_desc(FIG6_X)
            .y_desc(FIG6_Y)
            .x_labels(n + 1)
            .x_label_formatter(&|_| String::new())
            .axis_desc_style((FONT, 16))
            .label_style((FONT, 14))
            .disable_x_mesh()
            .draw()?;
        let name_style = (FONT, 14)
            .into_font()
            .transform(FontTransform::Rotate270)
            .into_text_style(root)
            .pos(Pos::new(HPos::Right, VPos::Center));
        for (i, p) in policies.iter().enumerate() {
            let (px, py) = chart.backend_coord(&(i as f64, y_lo));
            root.draw(&Text::new(
                p.label.clone(),
                (px, py + 8),
                name_style.clone(),
            ))?;
        }
        for (i, p) in policies.iter().enumerate() {
            if !p.mean.is_finite() {
                continue;
            }
            let c = color(i);
            let x = i as f64;
            if p.ci95.is_finite() {
                chart.draw_series([ErrorBar::new_vertical(
                    x,
                    p.mean - p.ci95,
                    p.mean,
                    p.mean + p.ci95,
                    c.stroke_width(2),
                    12,
                )])?;
            }
            chart.draw_series([Circle::new((x, p.mean), 5, c.filled())])?;
        }
        if let Some(r) = reference {
            let x = -0.5..(n as f64 - 0.5);
            horizontal_reference(
                &mut chart,
                &x,
                r.value,
                &format!("{} = {:.2} s", r.label, r.value),
            )?;
            legend(&mut chart)?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn svg(path: &Path) -> String {
        let s = std::fs::read_to_string(path).unwrap();
        assert!(!s.is_empty(), "{} is empty", path.display());
        let t = s.trim_start();
        assert!(
            t.starts_with("<svg") || (t.starts_with("<?xml") && t.contains("<svg")),
            "not an SVG: {}",
            &s[..s.len().min(200)]
        );
        assert!(t.trim_end().ends_with("</svg>"));
        s
    }

    fn series(label: &str, pts: &[(f64, f64)], dashed: bool) -> Series {
        Series {
            label: label.into(),
            points: pts.to_vec(),
            dashed,
        }
    }

    #[test]
    fn a_missing_value_breaks_a_line_into_finite_runs() {
        let r = finite_runs(&[
            (0.0, 1.0),
            (1.0, f64::NAN),
            (2.0, 3.0),
            (3.0, 4.0),
            (4.0, f64::INFINITY),
        ]);
        assert_eq!(r, vec![vec![(0.0, 1.0)], vec![(2.0, 3.0), (3.0, 4.0)]]);
        assert!(finite_runs(&[(0.0, f64::NAN)]).is_empty());
    }

    #[test]
    fn binning_averages_long_traces_and_skips_nan() {
        let pts: Vec<(f64, f64)> = (0..10)
            .map(|i| (i as f64, if i == 1 { f64::NAN } else { i as f64 }))
            .collect();
        let same = bin_mean(&pts, 1);
        assert_eq!(same.len(), pts.len());
        assert!(same[1].1.is_nan() && same[2] == pts[2]);
        let b = bin_mean(&pts, 2);
        assert_eq!(b.len(), 5);
        assert_eq!(b[0], (0.0, 0.0));
        assert_eq!(b[1], (2.5, 2.5));
    }

    #[test]
    fn the_moving_average_trails_and_ignores_nan() {
        let pts = [(1.0, 1.0), (2.0, 3.0), (3.0, f64::NAN), (4.0, 5.0)];
        let m = moving_average(&pts, 2);
        assert_eq!(m[0], (1.0, 1.0));
        assert_eq!(m[1], (2.0, 2.0));
        assert_eq!(m[2], (3.0, 3.0));
        assert_eq!(m[3], (4.0, 5.0));
    }

    #[test]
    fn the_reward_curves_are_an_svg_with_axis_titles_and_legend() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("plots/fig3.svg");
        let long: Vec<(f64, f64)> = (1..=200)
            .map(|e| (e as f64, -1.0 + (e as f64).ln() / 10.0))
            .collect();
        reward_curves(
            &p,
            &[
                series("sac-agdrp", &long, false),
                series(
                    "ddpg-agdrp",
                    &[(1.0, -0.9), (2.0, f64::NAN), (3.0, -0.8)],
                    false,
                ),
            ],
        )
        .unwrap();
        let s = svg(&p);
        for t in [FIG3_X, FIG3_Y, "sac-agdrp", "ddpg-agdrp", "moving average"] {
            assert!(s.contains(t), "missing {t}");
        }
        assert!(!s.contains("NaN"), "a NaN reached the SVG");
    }

    #[test]
    fn the_aoi_plot_draws_the_bound_and_survives_empty_series() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("fig4.svg");
        let long: Vec<(f64, f64)> = (0..10_000)
            .map(|i| (i as f64 * 0.1, 50.0 + (i % 7) as f64))
            .collect();
        aoi_over_time(
            &p,
            &[
                series("sac-agdrp", &long, false),
                series("empty", &[], false),
            ],
            Some(45.0),
        )
        .unwrap();
        let s = svg(&p);
        for t in [FIG4_X, FIG4_Y, "AoI bound", "sac-agdrp"] {
            assert!(s.contains(t), "missing {t}");
        }
        assert!(s.len() < 400_000, "trace not binned: {} bytes", s.len());
        let p2 = dir.path().join("fig4-empty.svg");
        aoi_over_time(&p2, &[], None).unwrap();
        assert!(svg(&p2).contains(FIG4_Y));
    }

    #[test]
    fn the_road_plot_skips_untraversed_roads() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("fig5.svg");
        let a = RoadSeries {
            label: "sac-agdrp".into(),
            travel_time_s: vec![Some(30.0), None, Some(42.0), Some(f64::NAN), Some(35.0)],
            dashed: false,
        };
        let o = RoadSeries {
            label: "oracle+round-robin".into(),
            travel_time_s: vec![Some(31.0), Some(33.0), None, Some(40.0), Some(36.0)],
            dashed: true,
        };
        road_travel_times(&p, &[a, o]).unwrap();
        let s = svg(&p);
        for t in [FIG5_X, FIG5_Y, "sac-agdrp", "oracle+round-robin"] {
            assert!(s.contains(t), "missing {t}");
        }
        assert!(!s.contains("NaN"));
    }

    #[test]
    fn the_vehicle_plot_names_every_policy_and_the_reference() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("fig6.svg");
        let iv = |l: &str, m: f64, c: f64| Interval {
            label: l.into(),
            mean: m,
            ci95: c,
        };
        let pol = [
            iv("sac-agdrp", 80.0, 3.0),
            iv("ddpg-agdrp", 90.0, f64::NAN),
            iv("nobody-arrived", f64::NAN, f64::NAN),
            iv("shortest-free-flow+max-age-first", 85.0, 1.0),
        ];
        let r = Reference {
            label: "oracle+round-robin".into(),
            value: 78.0,
        };
        vehicle_travel_times(&p, &pol, Some(&r)).unwrap();
        let s = svg(&p);
        for t in [
            FIG6_X,
            FIG6_Y,
            "sac-agdrp",
            "ddpg-agdrp",
            "nobody-arrived",
            "shortest-free-flow+max-age-first",
            "oracle+round-robin",
        ] {
            assert!(s.contains(t), "missing {t}");
        }
        assert!(!s.contains("NaN"));
    }
}
