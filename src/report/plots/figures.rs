//! The four figures themselves (Figs. 3–6), each from plain data to one SVG file, on the
//! shared axes, legend and line helpers of [`super`].

use super::*;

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
