//! Gradient IRL on noiseless demonstrations made by the DOC from a known schedule: it reaches a
//! lower merit than MO-IRL on the same demonstrations, its predictions approach the truth's,
//! and the fixed-weight (N_w = 1) version recovers a fixed truth's weight ratios.

mod common;
use common::*;
use moirl::irl::{Demonstration, GradientIrl, IrlAlgorithm, MoIrl};
use moirl::ocp::{solver_by_name, OcpProblem, OcpSolver, SolveStatus};
use serde_json::json;

const TRUE_WEIGHTS: [[f64; 7]; 2] = [
    [0.1, 0.0332, 0.422, 0.3, 0.00307, 0.221, 0.00449],
    [0.7, 0.0332, 0.1, 0.02, 0.006, 0.1, 0.00449],
];

const POSTURES: [[f64; 2]; 2] = [[0.0, 0.5], [0.4, 1.6]];

fn problem(q0: [f64; 2], weights: &[[f64; 7]]) -> OcpProblem {
    reference_problem(&json!({ "q0": q0, "variant": "free", "weights": weights }))
}

fn demonstrations(solver: &dyn OcpSolver, weights: &[[f64; 7]]) -> Vec<Demonstration> {
    POSTURES
        .iter()
        .enumerate()
        .map(|(i, q0)| {
            let sol = solver.solve(&problem(*q0, weights), None, &mut |_| {});
            assert_eq!(sol.status, SolveStatus::Converged);
            Demonstration {
                id: format!("P{i}"),
                states: sol
                    .trajectory
                    .xs
                    .iter()
                    .map(|x| x.rows(0, 4).into_owned())
                    .collect(),
            }
        })
        .collect()
}

/// Largest joint-angle error (rad) of the predictions of `schedule` against the demonstrations.
fn max_angle_error(solver: &dyn OcpSolver, demos: &[Demonstration], windows: &[Vec<f64>]) -> f64 {
    let w: Vec<[f64; 7]> = windows
        .iter()
        .map(|r| r.clone().try_into().unwrap())
        .collect();
    POSTURES
        .iter()
        .zip(demos)
        .map(|(q0, d)| {
            let sol = solver.solve(&problem(*q0, &w), None, &mut |_| {});
            sol.trajectory
                .xs
                .iter()
                .zip(&d.states)
                .map(|(x, y)| (x[0] - y[0]).abs().max((x[1] - y[1]).abs()))
                .fold(0.0, f64::max)
        })
        .fold(0.0, f64::max)
}

#[test]
fn gradient_irl_beats_moirl_on_the_same_demonstrations() {
    let solver = solver_by_name("ddp").unwrap();
    let demos = demonstrations(solver.as_ref(), &TRUE_WEIGHTS);
    let start = [[1.0; 7]; 2];
    let mut problems: Vec<OcpProblem> = POSTURES.iter().map(|q0| problem(*q0, &start)).collect();
    let mut seen = 0;
    let gradient = GradientIrl::default()
        .fit(&demos, &mut problems, solver.as_ref(), &mut |_| seen += 1)
        .unwrap();
    let mut problems: Vec<OcpProblem> = POSTURES.iter().map(|q0| problem(*q0, &start)).collect();
    let moirl = MoIrl::default()
        .fit(&demos, &mut problems, solver.as_ref(), &mut |_| {})
        .unwrap();
    let last = |r: &moirl::irl::IrlResult| r.history.last().unwrap().merit;
    let first = gradient.history[0].merit;
    eprintln!(
        "gradient: merit {first:.3e} → {:.3e} in {} solves ({:?}); moirl {:.3e} in {} solves",
        last(&gradient),
        gradient.ocp_solves,
        gradient.stop,
        last(&moirl),
        moirl.ocp_solves
    );
    assert_eq!(
        seen,
        gradient.history.len(),
        "the observer sees every iteration"
    );
    for pair in gradient.history.windows(2) {
        if pair[1].accepted {
            assert!(pair[1].merit < pair[0].merit);
        }
    }
    assert!(
        last(&gradient) < last(&moirl),
        "gradient IRL ends above MO-IRL"
    );
    assert!(
        last(&gradient) < 1e-3 * first,
        "merit {first} → {}",
        last(&gradient)
    );
    assert!(gradient
        .schedule
        .windows
        .iter()
        .flatten()
        .all(|&w| w >= 0.0));
    // the learned schedule predicts the demonstrations (noiseless: the truth predicts them
    // exactly) to a fraction of a degree
    let err = max_angle_error(solver.as_ref(), &demos, &gradient.schedule.windows);
    assert!(
        err < 0.5f64.to_radians(),
        "max joint-angle error {:.3}°",
        err.to_degrees()
    );
}

#[test]
fn fixed_weight_gradient_irl_recovers_a_fixed_truth() {
    let solver = solver_by_name("ddp").unwrap();
    let truth = [[0.353, 0.0332, 0.422, 0.0751, 0.00307, 0.221, 0.00449]];
    let demos = demonstrations(solver.as_ref(), &truth);
    let mut problems: Vec<OcpProblem> = POSTURES
        .iter()
        .map(|q0| problem(*q0, &[[1.0; 7]]))
        .collect();
    let fit = GradientIrl::default()
        .fit(&demos, &mut problems, solver.as_ref(), &mut |_| {})
        .unwrap();
    let merit = fit.history.last().unwrap().merit;
    eprintln!(
        "N_w = 1: merit {merit:.3e}, {} solves, learned {:?}",
        fit.ocp_solves, fit.schedule.windows
    );
    assert!(
        merit < 1e-6 * fit.history[0].merit.max(1e-12) || merit < 1e-8,
        "merit {merit:e}"
    );
    let err = max_angle_error(solver.as_ref(), &demos, &fit.schedule.windows);
    assert!(
        err < 0.05f64.to_radians(),
        "max joint-angle error {:.4}°",
        err.to_degrees()
    );
}
