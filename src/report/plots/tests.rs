//! Unit tests of the figures: line breaking, binning, and each figure's SVG.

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
