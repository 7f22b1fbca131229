//! MO-IRL on noiseless demonstrations made by the DOC from a known two-window schedule.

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
    assert!(last < 0.05 * first, "merit {first} → {last}");
    assert!(result.history.len() >= 2);
    assert_ne!(result.stop, StopReason::MaxIterations);
    assert!(result.schedule.windows.iter().flatten().all(|&w| w >= 0.0));
}
