//! The bilevel baseline recovers a fixed truth from noiseless demonstrations; OCP solves are
//! counted exactly.

mod common;
use common::*;
use moirl::irl::{Bilevel, BilevelSettings, Demonstration, IrlAlgorithm};
use moirl::ocp::{
    solver_by_name, IterationReport, OcpProblem, OcpSolution, OcpSolver, SolveStatus, Trajectory,
};
use std::sync::atomic::{AtomicUsize, Ordering};

const FEATURES: [&str; 3] = ["joint_acceleration", "torque_change", "hand_velocity"];

/// Counts the solves it forwards.
struct Counting {
    inner: Box<dyn OcpSolver>,
    calls: AtomicUsize,
}

impl OcpSolver for Counting {
    fn name(&self) -> &str {
        "counting"
    }
    fn solve(
        &self,
        p: &OcpProblem,
        warm: Option<&Trajectory>,
        obs: &mut dyn FnMut(&IterationReport),
    ) -> OcpSolution {
        self.calls.fetch_add(1, Ordering::Relaxed);
        self.inner.solve(p, warm, obs)
    }
}

#[test]
fn bilevel_recovers_fixed_weights_from_noiseless_demonstrations() {
    let truth = vec![1.0, 2.0e-4, 1.5];
    let solver = Counting {
        inner: solver_by_name("sqp").unwrap(),
        calls: AtomicUsize::new(0),
    };
    let postures: [[f64; 2]; 2] = [[0.0, 0.5], [0.4, 1.6]];
    let demos: Vec<Demonstration> = postures
        .iter()
        .map(|q0| {
            let sol = solver.solve(
                &arm_problem(q0, &FEATURES, std::slice::from_ref(&truth), 60, false),
                None,
                &mut |_| {},
            );
            assert_eq!(sol.status, SolveStatus::Converged);
            Demonstration {
                id: format!("{q0:?}"),
                states: sol
                    .trajectory
                    .xs
                    .iter()
                    .map(|x| x.rows(0, 4).into_owned())
                    .collect(),
            }
        })
        .collect();
    let before = solver.calls.load(Ordering::Relaxed);
    let mut problems: Vec<OcpProblem> = postures
        .iter()
        .map(|q0| arm_problem(q0, &FEATURES, &[vec![1.0; 3]], 60, false))
        .collect();
    let bilevel = Bilevel {
        settings: BilevelSettings {
            max_evaluations: 300,
            ..Default::default()
        },
    };
    let result = bilevel
        .fit(&demos, &mut problems, &solver, &mut |_| {})
        .unwrap();
    let used = solver.calls.load(Ordering::Relaxed) - before;
    assert_eq!(result.ocp_solves, used, "solves are counted exactly");
    assert_eq!(
        used % demos.len(),
        0,
        "one solve per demonstration per evaluation"
    );
    let w = &result.schedule.windows[0];
    let normalised: Vec<f64> = w.iter().map(|x| x / w[0]).collect();
    eprintln!(
        "learned {normalised:?} (truth {truth:?}), {used} solves, final merit {:e}",
        result.history.last().unwrap().merit
    );
    for i in 1..3 {
        let rel = (normalised[i] - truth[i]).abs() / truth[i];
        assert!(
            // observed 1.5e-7 (2e-4 weight) and 1.1e-7 (1.5 weight)
            rel < 2e-5,
            "weight {i}: {} vs {} (relative error {rel:.1e})",
            normalised[i],
            truth[i]
        );
    }
}
