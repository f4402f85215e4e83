//! A sweep figure: one metric against one scenario parameter, a line per policy with 95% CI
//! error bars (issue #27 §4: detection delay against the RBs, travel time against the
//! incident rate; `agdrp sweep`).

use super::*;

/// One policy's points: `(x, mean, ci95)` in x order (NaN mean: no value at that x).
#[derive(Clone, Debug, PartialEq)]
pub struct SweepSeries {
    pub label: String,
    pub points: Vec<(f64, f64, f64)>,
    pub dashed: bool,
}

/// Writes the sweep of `series` with the given title and axis names.
pub fn sweep(
    path: &Path,
    title: &str,
    x_desc: &str,
    y_desc: &str,
    series: &[SweepSeries],
) -> Result<(), PlotError> {
    wrap(path, |root| {
        let ci = |c: f64| if c.is_finite() { c } else { 0.0 };
        let x = axis(
            series.iter().flat_map(|s| s.points.iter().map(|p| p.0)),
            0.05,
        );
        let y = legend_room(
            axis(
                series
                    .iter()
                    .flat_map(|s| s.points.iter())
                    .filter(|p| p.1.is_finite())
                    .flat_map(|p| [p.1 - ci(p.2), p.1 + ci(p.2)]),
                0.05,
            ),
            series.len(),
        );
        let mut chart = base_chart(root, title, x, y, 50)?;
        chart
            .configure_mesh()
            .x_desc(x_desc)
            .y_desc(y_desc)
            .axis_desc_style((FONT, 16))
            .label_style((FONT, 14))
            .draw()?;
        for (i, s) in series.iter().enumerate() {
            let c = color(i);
            let line: Vec<(f64, f64)> = s.points.iter().map(|p| (p.0, p.1)).collect();
            draw_line(
                &mut chart,
                &line,
                c.stroke_width(2),
                s.dashed,
                true,
                Some(&s.label),
            )?;
            let bars = s
                .points
                .iter()
                .filter(|p| p.1.is_finite() && p.2.is_finite() && p.2 > 0.0)
                .map(|&(x, m, h)| ErrorBar::new_vertical(x, m - h, m, m + h, c.stroke_width(1), 8));
            chart.draw_series(bars)?;
        }
        legend(&mut chart)
    })
}
