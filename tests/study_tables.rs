//! The study's numbers against hand-computed fixtures: the joint RMSE of a prediction, the
//! cells of `summary_markdown` (per posture, overall, held-out, the fits table) and of
//! `compare_report` (table and curves). The expected values are worked out by hand in the
//! comments, not with the code under test.

use moirl::cost::WeightSchedule;
use moirl::irl::IrlIteration;
use moirl::study::{
    self, compare_report, summary_markdown, FitCase, FitOutcome, Protocol, StudyResult, TrialError,
};
use nalgebra::DVector;

/// Expected value of a cell that shows `—`: no trials to average (not a failure).
const NO_TRIALS: f64 = f64::NEG_INFINITY;

/// A recorded trial with the given joint angles (rad); the other fields are not read.
fn recording(q: Vec<[f64; 2]>) -> moirl::data::Demonstration {
    let n = q.len();
    moirl::data::Demonstration {
        subject: "S1".into(),
        posture: "P1".into(),
        trial: 1,
        file: "S1_P1_1.csv".into(),
        dt: 0.01,
        q: q.iter().map(|q| q.to_vec()).collect(),
        v: vec![vec![0.0, 0.0]; n],
        arm: Some(moirl::dynamics::human_arm::ArmAnthropometrics {
            sex: moirl::dynamics::human_arm::Sex::Female,
            body_mass: 60.0,
            upper_arm: 0.3,
            forearm: 0.25,
            hand: 0.18,
        }),
        target: 0.5,
        trial_target: None,
        movement: moirl::data::signal::Movement {
            onset: 0.0,
            offset: 0.03,
            peak_time: 0.01,
            peak_speed: 1.0,
            threshold: 0.05,
        },
        sample_rate_hz: 100.0,
        starts_at_rest: true,
    }
}

#[test]
fn joint_rmse_is_the_root_mean_square_over_every_knot_in_degrees() {
    let deg = std::f64::consts::PI / 180.0;
    let recorded = vec![[0.1, 0.5], [0.2, 0.7], [0.4, 0.9], [0.8, 1.1]];
    // prediction errors (deg): q1 +3, −4, 0, 0; q2 +2, −2, +2, −2; the velocities and the
    // previous-torque part of the state differ too but are not part of the RMSE
    let e1 = [3.0, -4.0, 0.0, 0.0];
    let e2 = [2.0, -2.0, 2.0, -2.0];
    let xs: Vec<DVector<f64>> = recorded
        .iter()
        .enumerate()
        .map(|(k, q)| {
            DVector::from_vec(vec![
                q[0] + e1[k] * deg,
                q[1] + e2[k] * deg,
                5.0,
                -5.0,
                1.0,
                2.0,
            ])
        })
        .collect();
    let rmse = study::joint_rmse_deg(&recording(recorded), &xs);
    // q1: √((9 + 16 + 0 + 0)/4) = √6.25 = 2.5°; q2: √((4·4)/4) = 2°
    assert!((rmse[0] - 2.5).abs() < 1e-12, "q1 RMSE {}", rmse[0]);
    assert!((rmse[1] - 2.0).abs() < 1e-12, "q2 RMSE {}", rmse[1]);
    // a perfect prediction has no error
    let exact: Vec<DVector<f64>> = [[0.3, 1.0], [0.5, 1.2]]
        .iter()
        .map(|q| DVector::from_vec(vec![q[0], q[1], 0.0, 0.0]))
        .collect();
    assert_eq!(
        study::joint_rmse_deg(&recording(vec![[0.3, 1.0], [0.5, 1.2]]), &exact),
        [0.0, 0.0]
    );
}

fn row(protocol: Protocol, posture: &str, held_out: bool, q1: f64, q2: f64) -> TrialError {
    TrialError {
        protocol,
        fit: format!("{}/S1", protocol.name()),
        subject: "S1".into(),
        posture: posture.into(),
        trial: 1,
        held_out,
        rmse_q1_deg: q1,
        rmse_q2_deg: q2,
        rmse_joints_deg: Vec::new(),
    }
}

fn iteration(merit: f64, ocp_solves: usize, time_s: f64) -> IrlIteration {
    IrlIteration {
        merit,
        step: 1.0,
        accepted: true,
        ocp_solves,
        time_s,
        n_windows: 1,
        kind: moirl::irl::IterationKind::Step,
        selection: false,
        sensitivity_failures: 0,
    }
}

fn fit(
    protocol: Protocol,
    id: &str,
    ok: bool,
    history: Vec<IrlIteration>,
    ocp_solves: usize,
    time_s: f64,
) -> FitOutcome {
    let schedule = WeightSchedule::constant(vec!["torque".into()], &[1.0], 1);
    FitOutcome {
        case: FitCase {
            protocol,
            id: id.into(),
            training: vec![0],
            covered: vec![0],
        },
        schedule: ok.then(|| schedule.clone()),
        initial_schedule: ok.then_some(schedule),
        error: (!ok).then(|| "failed".to_string()),
        history,
        ocp_solves,
        time_s,
        arm_scales: Default::default(),
    }
}

/// The rows of a Markdown table (after the `|---|` line): the first cell, and every cell by the
/// header's column name; bold markers are dropped.
fn cells(table: &str) -> Vec<(String, std::collections::BTreeMap<String, String>)> {
    let split = |line: &str| -> Vec<String> {
        line.trim()
            .trim_matches('|')
            .split('|')
            .map(|c| c.trim().trim_matches('*').to_string())
            .collect()
    };
    let mut lines = table.lines().filter(|l| l.trim_start().starts_with('|'));
    let header = split(lines.next().expect("a header"));
    lines
        .filter(|l| !l.contains("---"))
        .map(|l| {
            let row = split(l);
            (row[0].clone(), header.iter().cloned().zip(row).collect())
        })
        .collect()
}

/// The Markdown table that follows the heading starting with `heading`.
fn section<'a>(text: &'a str, heading: &str) -> &'a str {
    let start = text
        .find(heading)
        .unwrap_or_else(|| panic!("no '{heading}' in\n{text}"));
    let rest = &text[start + heading.len()..];
    let end = rest.find("\n## ").unwrap_or(rest.len());
    &rest[..end]
}

/// Checks the numeric cells of the row whose first cell is `first` (NaN matches NaN).
fn check_row(table: &str, first: &str, want: &[(&str, f64)]) {
    let rows = cells(table);
    let (_, row) = rows
        .iter()
        .find(|(name, _)| name == first)
        .unwrap_or_else(|| panic!("no row '{first}' in\n{table}"));
    for (column, value) in want {
        let cell = row
            .get(*column)
            .unwrap_or_else(|| panic!("no column '{column}' in\n{table}"));
        if *cell == "—" {
            // no trials in that cell (NaN is kept for failed predictions)
            assert!(
                *value == NO_TRIALS,
                "row {first}, {column}: '—' (no trials), want {value}\n{table}"
            );
            continue;
        }
        let got: f64 = cell
            .parse()
            .unwrap_or_else(|_| panic!("row {first}, {column}: '{cell}' is not a number"));
        assert!(
            (got.is_nan() && value.is_nan()) || (got - value).abs() <= 1e-9 * value.abs().max(1.0),
            "row {first}, {column}: {got} (cell '{cell}'), want {value}\n{table}"
        );
    }
}

#[test]
fn summary_tables_hold_the_hand_computed_means() {
    let nan = f64::NAN;
    let errors = vec![
        row(Protocol::Sdpi, "P1", true, 1.0, 3.0),
        row(Protocol::Sdpi, "P1", false, 2.0, 5.0),
        row(Protocol::Sdpi, "P2", true, 4.0, 2.0),
        row(Protocol::Sdpi, "P2", true, nan, nan), // a failed prediction
        row(Protocol::Baseline, "P1", true, 6.0, 8.0),
        row(Protocol::Baseline, "P2", false, 1.0, 1.0),
    ];
    let fits = vec![
        fit(Protocol::Sdpi, "sdpi/S1", true, vec![], 100, 2.0),
        fit(Protocol::Sdpi, "sdpi/S2", false, vec![], 0, 1.0),
        fit(Protocol::Baseline, "baseline/S1", true, vec![], 300, 4.0),
    ];
    let text = summary_markdown(&fits, &errors);
    let all = section(&text, "## All trials");
    // SDPI, all trials: P1 q1 (1+2)/2 = 1.5, q2 (3+5)/2 = 4, Avg (2 + 3.5)/2 = 2.75;
    // P2 without the failed row: 4, 2, 3; All: q1 (1+2+4)/3 = 2.33, q2 (3+5+2)/3 = 3.33,
    // Avg (2 + 3.5 + 3)/3 = 2.83 (two decimals in the table)
    check_row(
        all,
        "P1",
        &[
            ("sdpi q1", 1.5),
            ("sdpi q2", 4.0),
            ("sdpi Avg", 2.75),
            ("baseline q1", 6.0),
            ("baseline q2", 8.0),
            ("baseline Avg", 7.0),
        ],
    );
    check_row(
        all,
        "P2",
        &[
            ("sdpi q1", 4.0),
            ("sdpi q2", 2.0),
            ("sdpi Avg", 3.0),
            ("baseline q1", 1.0),
            ("baseline q2", 1.0),
            ("baseline Avg", 1.0),
        ],
    );
    check_row(
        all,
        "All",
        &[
            ("sdpi q1", 2.33),
            ("sdpi q2", 3.33),
            ("sdpi Avg", 2.83),
            ("baseline q1", 3.5),
            ("baseline q2", 4.5),
            ("baseline Avg", 4.0),
        ],
    );
    // held-out only: SDPI P1 is its first row alone; the baseline has no held-out P2 trial
    let held = section(&text, "## Held-out trials");
    check_row(
        held,
        "P1",
        &[
            ("sdpi q1", 1.0),
            ("sdpi q2", 3.0),
            ("sdpi Avg", 2.0),
            ("baseline Avg", 7.0),
        ],
    );
    check_row(
        held,
        "P2",
        &[
            ("sdpi Avg", 3.0),
            ("baseline q1", NO_TRIALS),
            ("baseline Avg", NO_TRIALS),
        ],
    );
    check_row(
        held,
        "All",
        &[
            ("sdpi q1", 2.5),
            ("sdpi q2", 2.5),
            ("sdpi Avg", 2.5),
            ("baseline q1", 6.0),
            ("baseline q2", 8.0),
        ],
    );
    // fits: SDPI 2 fits, 1 failed, 1 failed prediction, (100 + 0)/2 = 50 solves and
    // (2 + 1)/2 = 1.5 s per fit; the baseline 1 fit, 300 solves, 4 s
    let fits_table = section(&text, "## Fits");
    check_row(
        fits_table,
        "sdpi",
        &[
            ("fits", 2.0),
            ("failed fits", 1.0),
            ("failed predictions", 1.0),
            ("OCP solves per fit", 50.0),
            ("time per fit (s)", 1.5),
        ],
    );
    check_row(
        fits_table,
        "baseline",
        &[
            ("fits", 1.0),
            ("failed fits", 0.0),
            ("failed predictions", 0.0),
            ("OCP solves per fit", 300.0),
            ("time per fit (s)", 4.0),
        ],
    );
}

#[test]
fn compare_report_holds_the_hand_computed_means_and_curves() {
    let nan = f64::NAN;
    let a = StudyResult {
        fits: vec![
            fit(
                Protocol::Sdpi,
                "sdpi/S1",
                true,
                vec![iteration(0.5, 2, 0.1), iteration(0.25, 10, 0.4)],
                10,
                0.4,
            ),
            fit(
                Protocol::Sdpi,
                "sdpi/S2",
                true,
                vec![iteration(0.75, 2, 0.2)],
                30,
                0.3,
            ),
            // a failed fit: no history, no merit to average
            fit(Protocol::Sdpi, "sdpi/S3", false, vec![], 0, 0.1),
        ],
        errors: vec![
            row(Protocol::Sdpi, "P1", true, 1.0, 3.0),
            row(Protocol::Sdpi, "P1", false, 5.0, 7.0),
            row(Protocol::Sdpi, "P2", true, nan, nan),
        ],
    };
    let b = StudyResult {
        fits: vec![fit(
            Protocol::Baseline,
            "baseline/S1",
            true,
            vec![iteration(2.0, 2, 1.0), iteration(1.0, 400, 9.5)],
            400,
            9.5,
        )],
        errors: vec![
            row(Protocol::Baseline, "P1", true, 2.0, 2.0),
            row(Protocol::Baseline, "P2", false, 4.0, 6.0),
        ],
    };
    let (table, curves) = compare_report(&[("moirl", &a, 12.5), ("bilevel", &b, 3.0)]);
    // moirl: 3 fits, final merits 0.25 and 0.75 → 0.5; RMSE all (2 + 6)/2 = 4, held-out 2;
    // 10 + 30 + 0 = 40 solves. bilevel: 1 fit, merit 1, RMSE all (2 + 5)/2 = 3.5, held-out 2
    check_row(
        &table,
        "moirl",
        &[
            ("fits", 3.0),
            ("mean final merit", 0.5),
            ("mean RMSE all (deg)", 4.0),
            ("mean RMSE held-out (deg)", 2.0),
            ("OCP solves", 40.0),
            ("wall time (s)", 12.5),
        ],
    );
    check_row(
        &table,
        "bilevel",
        &[
            ("fits", 1.0),
            ("mean final merit", 1.0),
            ("mean RMSE all (deg)", 3.5),
            ("mean RMSE held-out (deg)", 2.0),
            ("OCP solves", 400.0),
            ("wall time (s)", 3.0),
        ],
    );
    // one curve row per iteration of every fit: algorithm, fit, iteration, solves, time, merit
    let lines: Vec<Vec<&str>> = curves.lines().map(|l| l.split(',').collect()).collect();
    assert_eq!(
        lines[0],
        [
            "algorithm",
            "fit",
            "iteration",
            "ocp_solves",
            "time_s",
            "merit"
        ]
    );
    let want = [
        ("moirl", "sdpi/S1", 0.0, 2.0, 0.1, 0.5),
        ("moirl", "sdpi/S1", 1.0, 10.0, 0.4, 0.25),
        ("moirl", "sdpi/S2", 0.0, 2.0, 0.2, 0.75),
        ("bilevel", "baseline/S1", 0.0, 2.0, 1.0, 2.0),
        ("bilevel", "baseline/S1", 1.0, 400.0, 9.5, 1.0),
    ];
    assert_eq!(lines.len(), 1 + want.len(), "{curves}");
    for (line, (alg, fit, it, solves, time, merit)) in lines[1..].iter().zip(want) {
        assert_eq!((line[0], line[1]), (alg, fit), "{curves}");
        let nums: Vec<f64> = line[2..].iter().map(|x| x.parse().unwrap()).collect();
        assert_eq!(nums, [it, solves, time, merit], "{curves}");
    }
}
