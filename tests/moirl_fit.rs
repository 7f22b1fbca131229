//! MO-IRL on noiseless demonstrations made by the DOC from a known schedule: a two-window
//! schedule of the seven study features (the merit falls), and one window of three features
//! (the learned weights and their predicted motions against the truth).

mod common;
use common::*;
use moirl::irl::{Demonstration, IrlAlgorithm, MoIrl, MoIrlSettings, StopReason};
use moirl::ocp::{solver_by_name, OcpProblem, SolveStatus};
use serde_json::json;

const TRUE_WEIGHTS: [[f64; 7]; 2] = [
    [0.1, 0.0332, 0.422, 0.3, 0.00307, 0.221, 0.00449],
    [0.7, 0.0332, 0.1, 0.02, 0.006, 0.1, 0.00449],
];

fn problem(q0: [f64; 2], weights: &[[f64; 7]]) -> OcpProblem {
    reference_problem(&json!({ "q0": q0, "variant": "free", "weights": weights }))
}

#[test]
fn moirl_fits_demonstrations_from_two_postures() {
    let solver = solver_by_name("sqp").unwrap();
    let postures = [[0.0, 0.5], [0.4, 1.6]];
    let demos: Vec<Demonstration> = postures
        .iter()
        .enumerate()
        .map(|(i, q0)| {
            let p = problem(*q0, &TRUE_WEIGHTS);
            let sol = solver.solve(&p, None, &mut |_| {});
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
        .collect();
    let mut problems: Vec<OcpProblem> = postures
        .iter()
        .map(|q0| problem(*q0, &[[1.0; 7]; 2]))
        .collect();
    let mut seen = Vec::new();
    // the study's literal algorithm (the robust default is tested in moirl_robust.rs)
    let result = MoIrl {
        settings: MoIrlSettings::literal(),
    }
    .fit(&demos, &mut problems, solver.as_ref(), &mut |it| {
        seen.push(it.clone())
    })
    .unwrap();
    let merits: Vec<f64> = result.history.iter().map(|h| h.merit).collect();
    eprintln!(
        "merits {merits:?}\nstop {:?}, solves {}\nlearned {:?}",
        result.stop, result.ocp_solves, result.schedule.windows
    );
    assert_eq!(
        seen.len(),
        result.history.len(),
        "the observer sees every iteration"
    );
    // the first entry is the initial prediction: one solve per posture
    assert_eq!(result.history[0].ocp_solves, 2);
    // accepted steps strictly decrease the merit
    for pair in result.history.windows(2) {
        if pair[1].accepted {
            assert!(pair[1].merit < pair[0].merit);
        }
    }
    let first = merits[0];
    let last = *merits.last().unwrap();
    // observed 0.087 → 1.45e-4 (a ratio of 1.7e-3)
    assert!(last < 1e-2 * first, "merit {first} → {last}");
    assert!(result.history.len() >= 2);
    assert_ne!(result.stop, StopReason::MaxIterations);
    assert!(result.schedule.windows.iter().flatten().all(|&w| w >= 0.0));
}

#[test]
fn moirl_recovers_fixed_weights_and_the_motions_from_noiseless_demonstrations() {
    // the bilevel test's truth (tests/bilevel.rs): one window of three features
    let features = ["joint_acceleration", "torque_change", "hand_velocity"];
    let truth = vec![1.0, 2.0e-4, 1.5];
    let solver = solver_by_name("sqp").unwrap();
    let postures: [[f64; 2]; 2] = [[0.0, 0.5], [0.4, 1.6]];
    let recorded: Vec<moirl::ocp::Trajectory> = postures
        .iter()
        .map(|q0| {
            let p = arm_problem(q0, &features, std::slice::from_ref(&truth), 60, false);
            let sol = solver.solve(&p, None, &mut |_| {});
            assert_eq!(sol.status, SolveStatus::Converged);
            sol.trajectory
        })
        .collect();
    let demos: Vec<Demonstration> = recorded
        .iter()
        .enumerate()
        .map(|(i, t)| Demonstration {
            id: format!("P{i}"),
            states: t.xs.iter().map(|x| x.rows(0, 4).into_owned()).collect(),
        })
        .collect();
    let mut problems: Vec<OcpProblem> = postures
        .iter()
        .map(|q0| arm_problem(q0, &features, &[vec![1.0; 3]], 60, false))
        .collect();
    let result = MoIrl::default()
        .fit(&demos, &mut problems, solver.as_ref(), &mut |_| {})
        .unwrap();
    let w = &result.schedule.windows[0];
    let normalised: Vec<f64> = w.iter().map(|x| x / w[0]).collect();
    // each schedule's own predictions against the recorded motions: max |q − q*| (rad)
    let worst_q = |windows: &[Vec<f64>]| -> f64 {
        let mut worst: f64 = 0.0;
        for (q0, rec) in postures.iter().zip(&recorded) {
            let p = arm_problem(q0, &features, windows, 60, false);
            let sol = solver.solve(&p, None, &mut |_| {});
            assert_eq!(sol.status, SolveStatus::Converged);
            for (x, xr) in sol.trajectory.xs.iter().zip(&rec.xs) {
                worst = worst.max((x[0] - xr[0]).abs()).max((x[1] - xr[1]).abs());
            }
        }
        worst
    };
    let (learned, initial) = (
        worst_q(&result.schedule.windows),
        worst_q(&result.initial_schedule.windows),
    );
    eprintln!(
        "learned {normalised:?} (truth {truth:?}), stop {:?}, merit {:e}, {} solves, max |q − q*| {learned:e} rad (initial weights {initial:e})",
        result.stop,
        result.history.last().unwrap().merit,
        result.ocp_solves
    );
    // the weights only matter up to scale: ratios to the first within a factor 1.5 of the truth
    // (observed: 1.66e-4 for 2e-4, 1.17 for 1.5 — MO-IRL stops on a failed line search, 6
    // iterations; the bilevel baseline gets within 2e-7 on this problem, tests/bilevel.rs)
    for i in 1..3 {
        let log_error = (normalised[i] / truth[i]).ln().abs();
        assert!(
            log_error <= 1.5f64.ln(),
            "weight {i}: {} vs truth {}",
            normalised[i],
            truth[i]
        );
    }
    // the motions: observed 3.2e-3 rad (0.19°) against 0.11 rad under the initial weights
    assert!(learned <= 1e-2, "max |q − q*| = {learned} rad");
    assert!(
        learned < 0.2 * initial,
        "{learned} vs {initial} rad initially"
    );
}
