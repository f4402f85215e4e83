//! Unit tests of the summary table, the report and its reading.

use super::*;

fn row(policy: &str, kind: PolicyKind, reward: f64, tt: f64, aoi_ms: f64) -> PolicyRow {
    let (router, scheduler) = match policy.split_once('+') {
        Some((r, s)) => (Some(r.to_string()), Some(s.to_string())),
        None => (None, None),
    };
    PolicyRow {
        policy: policy.into(),
        kind,
        algo: (kind == PolicyKind::Learned).then(|| "sac".into()),
        objective: (kind == PolicyKind::Learned).then(|| "agdrp".into()),
        router,
        scheduler,
        mean_aoi_slots: Estimate::new(aoi_ms / 100.0, 0.01),
        mean_aoi_ms: Estimate::new(aoi_ms, 1.0),
        mean_road_travel_time_s: Estimate::new(30.0, 1.0),
        mean_vehicle_travel_time_s: Estimate::new(tt, 2.0),
        arrival_rate: Estimate::new(1.0, f64::NAN),
        mean_reward: Estimate::new(reward, 0.01),
    }
}

fn rows() -> Vec<PolicyRow> {
    vec![
        row("sac-agdrp", PolicyKind::Learned, -0.9, 80.0, 40.0),
        row("ddpg-agdrp", PolicyKind::Learned, -1.2, f64::NAN, 60.0),
        row(
            "travel-time+round-robin",
            PolicyKind::Analytic,
            -1.0,
            85.0,
            50.0,
        ),
        row("oracle+round-robin", PolicyKind::Analytic, -0.5, 70.0, 50.0),
    ]
}

#[test]
fn an_estimate_prints_its_ci_only_when_known() {
    assert_eq!(Estimate::new(1.23456, 0.1).display(2), "1.23 ± 0.10");
    assert_eq!(Estimate::new(1.0, f64::NAN).display(1), "1.0");
    assert_eq!(Estimate::new(f64::NAN, 1.0).display(1), "n/a");
}

#[test]
fn the_csv_has_a_header_and_one_row_per_policy_with_empty_unknowns() {
    let csv = summary_csv(&rows());
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 5);
    assert_eq!(lines[0], CSV_HEADER);
    let cols = CSV_HEADER.split(',').count();
    assert!(lines.iter().all(|l| l.split(',').count() == cols));
    assert!(lines[2].starts_with("ddpg-agdrp,learned,sac,agdrp,,,"));
    assert!(!csv.contains("NaN"));
}

#[test]
fn the_reading_compares_the_best_learned_with_the_best_deployable_analytic() {
    let r = reading(&rows());
    assert_eq!(r.len(), 3);
    assert!(r[0].contains("best learned `sac-agdrp`"), "{}", r[0]);
    assert!(r[0].contains("best deployable analytic `travel-time+round-robin`"));
    assert!(
        r[0].contains("The learned policy is ahead by 0.1000"),
        "{}",
        r[0]
    );
    assert!(r[0].contains("do not overlap"));
    assert!(r[0].contains("Reference `oracle+round-robin`"));
    assert!(r[1].contains("ahead by 5.00 s"), "{}", r[1]);
    assert!(r[1].contains("overlap") && r[1].contains("Arrival rates: 100.0% and 100.0%"));
    assert!(!r[0].contains("Arrival rates"));
    let mut low = rows();
    low[0].arrival_rate.mean = 0.5;
    assert!(reading(&low)[0].contains("Arrival rates: 50.0% and 100.0%"));
    assert!(r[2].contains("ahead by 10.00 ms"), "{}", r[2]);
}

#[test]
fn the_report_has_the_table_and_names_every_policy() {
    let info = ReportInfo {
        title: "AGDRP experiment: tiny".into(),
        command: "agdrp experiment --scenario tiny".into(),
        scenario: "tiny".into(),
        scenario_description: "2x3 grid".into(),
        training: "3 episodes".into(),
        seeds: vec![1, 2],
        seeds_text: "1..2".into(),
        slot_ms: 100.0,
        aoi_bound_slots: 1.0,
        plots: vec![("Fig. 3".into(), "plots/fig3_reward.svg".into())],
        notes: vec![],
    };
    let md = report_markdown(&info, &rows());
    assert!(md.contains("| policy | kind | reward / step"));
    for r in rows() {
        assert!(md.contains(&format!("`{}`", r.policy)));
    }
    assert!(md.contains("n/a"));
    assert!(md.contains("100.00 ms"));
    assert!(md.contains("(plots/fig3_reward.svg)"));
    assert!(!md.contains("NaN"));
}
