//! The bilevel baseline recovers a fixed truth from noiseless demonstrations; OCP solves are
//! counted exactly.

mod common;
use common::*;
use moirl::irl::{
    Bilevel, BilevelObjective, BilevelSettings, Demonstration, IrlAlgorithm, StopReason,
};
use moirl::ocp::{
    solver_by_name, IterationReport, OcpProblem, OcpSolution, OcpSolver, SolveStatus, Trajectory,
};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

const FEATURES: [&str; 3] = ["joint_acceleration", "torque_change", "hand_velocity"];

/// Counts the solves it forwards into `calls` (shared with whoever made it).
struct Counting<'a> {
    inner: Box<dyn OcpSolver + 'a>,
    calls: Arc<AtomicUsize>,
}

impl OcpSolver for Counting<'_> {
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

/// One demonstration per start posture: `solver`'s optimum of the 60-knot arm problem under
/// the fixed weights `truth` (positions and velocities, without noise).
fn noiseless_demonstrations(
    postures: &[[f64; 2]],
    truth: &[f64],
    solver: &dyn OcpSolver,
) -> Vec<Demonstration> {
    postures
        .iter()
        .map(|q0| {
            let problem = arm_problem(q0, &FEATURES, &[truth.to_vec()], 60, false);
            let sol = solver.solve(&problem, None, &mut |_| {});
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
        .collect()
}

#[test]
fn bilevel_recovers_fixed_weights_from_noiseless_demonstrations() {
    let truth = vec![1.0, 2.0e-4, 1.5];
    let solver = Counting {
        inner: solver_by_name("sqp").unwrap(),
        calls: Default::default(),
    };
    let postures: [[f64; 2]; 2] = [[0.0, 0.5], [0.4, 1.6]];
    let demos = noiseless_demonstrations(&postures, &truth, &solver);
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

/// A stand-in "solver" whose prediction depends on the weights in closed form, so that the outer
/// search's objective is a known function of θ: with r = w₁/w₀ and r₀ its value at the first
/// call (θ = 0), t = ln(r/r₀) is the search variable θ (the scales c_i cancel, see the module
/// doc: w̃₁ = exp(θ), w_i = w̃_i / c_i), and the prediction is the demonstration with q₁ at knot
/// 1 offset by t − 0.4. Every t asked for is recorded.
struct Scripted {
    demo: Demonstration,
    first_ratio: Mutex<Option<f64>>,
    asked: Mutex<Vec<f64>>,
}

impl OcpSolver for Scripted {
    fn name(&self) -> &str {
        "scripted"
    }
    fn solve(
        &self,
        p: &OcpProblem,
        _warm: Option<&Trajectory>,
        _obs: &mut dyn FnMut(&IterationReport),
    ) -> OcpSolution {
        let w = &p.weights.windows[0];
        let r = w[1] / w[0];
        let r0 = *self.first_ratio.lock().unwrap().get_or_insert(r);
        let t = (r / r0).ln();
        self.asked.lock().unwrap().push(t);
        let mut xs: Vec<_> = self
            .demo
            .states
            .iter()
            .map(|x| x.clone().resize_vertically(6, 0.0))
            .collect();
        xs[1][0] += t - 0.4;
        OcpSolution {
            status: SolveStatus::Converged,
            iterations: 1,
            cost: 0.0,
            kkt: Default::default(),
            trajectory: Trajectory {
                us: vec![nalgebra::DVector::zeros(2); xs.len() - 1],
                xs,
            },
            terminal_multipliers: Vec::new(),
        }
    }
}

/// One synthetic 2-joint demonstration of T = 30 knots and its problem (two features, so θ has
/// one entry), and the scripted solver for it.
fn scripted_case() -> (Demonstration, OcpProblem, Scripted) {
    let t = 30;
    let demo = Demonstration {
        id: "S1/P1/1".into(),
        states: (0..=t)
            .map(|k| {
                let s = k as f64 / t as f64;
                nalgebra::DVector::from_vec(vec![0.1 * s, 0.5 + 0.2 * s, 0.1, 0.2])
            })
            .collect(),
    };
    let problem = arm_problem(
        &[0.0, 0.5],
        &["joint_velocity", "torque"],
        &[vec![1.0, 1.0]],
        t,
        false,
    );
    let solver = Scripted {
        demo: demo.clone(),
        first_ratio: Mutex::new(None),
        asked: Mutex::new(Vec::new()),
    };
    (demo, problem, solver)
}

/// The Nelder–Mead search in one dimension (m = 1) with Gao & Han's coefficients (reflection 1,
/// expansion 1 + 2/m = 3, contraction 3/4 − 1/(2m) = 1/4, shrink 1 − 1/m = 0) on the objective
/// (t − 0.4)²/T_d, from the simplex {0, 1} (initial step 1), worked by hand:
/// - vertices 0 (0.16), 1 (0.36); reflect the worst through the best: −1 (1.96), worse than
///   the worst → inside contraction 0 − (0 − 1)/4 = 0.25 (0.0225), accepted;
/// - best 0.25, worst 0: reflect 0.5 (0.01), better than the best → expand 0.25 + 3·0.25 = 1
///   (0.36), not better → keep 0.5;
/// - best 0.5, worst 0.25: reflect 0.75 (0.1225), worse than the worst → inside contraction
///   0.5 − 0.25/4 = 0.4375.
///
/// With a budget of 8 evaluations the loop stops before an iteration that could exceed it
/// (6 + m + 2 > 8): 6 evaluations, one solve each, the best vertex 0.5.
#[test]
fn bilevel_nelder_mead_takes_the_documented_steps_and_keeps_its_budget() {
    let (demo, problem, solver) = scripted_case();
    let bilevel = Bilevel {
        settings: BilevelSettings {
            max_evaluations: 8,
            ..Default::default()
        },
    };
    let mut problems = vec![problem];
    let result = bilevel
        .fit(
            std::slice::from_ref(&demo),
            &mut problems,
            &solver,
            &mut |_| {},
        )
        .unwrap();
    let asked = solver.asked.lock().unwrap().clone();
    let want = [0.0, 1.0, -1.0, 0.25, 0.5, 1.0];
    assert_eq!(asked.len(), want.len(), "{asked:?}");
    for (a, w) in asked.iter().zip(want) {
        assert!((a - w).abs() < 1e-12, "asked {asked:?}, want {want:?}");
    }
    assert_eq!(result.ocp_solves, 6);
    assert_eq!(result.stop, StopReason::MaxIterations);
    // the history: the best objective before each iteration, (t − 0.4)²/T_d at 0, 0.25, 0.5
    let merits: Vec<f64> = result.history.iter().map(|h| h.merit).collect();
    let expected = [0.16 / 30.0, 0.0225 / 30.0, 0.01 / 30.0];
    assert_eq!(merits.len(), expected.len(), "{merits:?}");
    for (m, e) in merits.iter().zip(expected) {
        assert!((m - e).abs() < 1e-15, "{merits:?} vs {expected:?}");
    }
    // the learned ratio: the best vertex, t = 0.5
    let ratio = |s: &moirl::cost::WeightSchedule| s.windows[0][1] / s.windows[0][0];
    let t = (ratio(&result.schedule) / ratio(&result.initial_schedule)).ln();
    assert!((t - 0.5).abs() < 1e-12, "{t}");

    // unbounded budget: the next step is the hand-worked 0.75, 0.4375, and the search ends at
    // the minimiser t = 0.4 by its tolerances
    let (demo, problem, solver) = scripted_case();
    let mut problems = vec![problem];
    let result = Bilevel::default()
        .fit(
            std::slice::from_ref(&demo),
            &mut problems,
            &solver,
            &mut |_| {},
        )
        .unwrap();
    let asked = solver.asked.lock().unwrap().clone();
    assert!(
        (asked[6] - 0.75).abs() < 1e-12 && (asked[7] - 0.4375).abs() < 1e-12,
        "{asked:?}"
    );
    assert_eq!(result.stop, StopReason::MeritTolerance);
    let t = (ratio(&result.schedule) / ratio(&result.initial_schedule)).ln();
    assert!((t - 0.4).abs() < 1e-5, "{t}");
    assert!(result.ocp_solves <= 400);
}

/// The joint-RMSE objective `sqrt((1/D) Σ_d mean_k |q*_d,k − q_d,k|²)`, the mean over the
/// (T_d + 1) knots and the n joints: for the scripted prediction, one joint off by t − 0.4 at one
/// knot, it is |t − 0.4| / sqrt(31 · 2), minimised at the same t = 0.4.
#[test]
fn bilevel_joint_rmse_objective_is_the_joint_angle_rmse() {
    let (demo, problem, solver) = scripted_case();
    let bilevel = Bilevel {
        settings: BilevelSettings {
            objective: BilevelObjective::JointRmse,
            ..Default::default()
        },
    };
    let mut problems = vec![problem];
    let result = bilevel
        .fit(
            std::slice::from_ref(&demo),
            &mut problems,
            &solver,
            &mut |_| {},
        )
        .unwrap();
    let first = result.history[0].merit;
    let want = 0.4 / (31.0f64 * 2.0).sqrt();
    assert!((first - want).abs() < 1e-15, "{first} vs {want}");
    let ratio = |s: &moirl::cost::WeightSchedule| s.windows[0][1] / s.windows[0][0];
    let t = (ratio(&result.schedule) / ratio(&result.initial_schedule)).ln();
    assert!((t - 0.4).abs() < 1e-5, "{t}");
    let last = result.history.last().unwrap().merit;
    assert!(last <= 1e-5, "{last}");
}

/// A DDP solver that counts its solves and, asked for a looser tolerance, records it and hands
/// out DDP's copy counting into `copies`.
struct Loosening {
    inner: moirl::ocp::ddp::DdpSolver,
    direct: AtomicUsize,
    copies: Arc<AtomicUsize>,
    asked: Mutex<Vec<f64>>,
}

impl OcpSolver for Loosening {
    fn name(&self) -> &str {
        "ddp"
    }
    fn solve(
        &self,
        p: &OcpProblem,
        warm: Option<&Trajectory>,
        obs: &mut dyn FnMut(&IterationReport),
    ) -> OcpSolution {
        self.direct.fetch_add(1, Ordering::Relaxed);
        self.inner.solve(p, warm, obs)
    }
    fn with_stationarity_tolerance_at_least(
        &self,
        tolerance: f64,
    ) -> Option<Box<dyn OcpSolver + '_>> {
        self.asked.lock().unwrap().push(tolerance);
        Some(Box::new(Counting {
            inner: self.inner.with_stationarity_tolerance_at_least(tolerance)?,
            calls: self.copies.clone(),
        }))
    }
}

/// The baseline's inner solves go to the solver's copy at stationarity 1e-6 by default
/// (`BilevelSettings::prediction_tolerance`), to the solver itself with 0; on the noiseless
/// demonstrations of two postures both searches learn the same weights to 1e-4 (relative);
/// a negative or non-finite tolerance is refused by name.
#[test]
fn bilevel_solves_with_the_solver_loosened_to_the_prediction_tolerance() {
    let truth = vec![1.0, 2.0e-4, 1.5];
    let postures: [[f64; 2]; 2] = [[0.0, 0.5], [0.4, 1.6]];
    let ddp = solver_by_name("ddp").unwrap();
    let demos = noiseless_demonstrations(&postures, &truth, ddp.as_ref());
    let mut learned = Vec::new();
    for tolerance in [1e-6, 0.0] {
        let solver = Loosening {
            inner: Default::default(),
            direct: AtomicUsize::new(0),
            copies: Default::default(),
            asked: Mutex::new(Vec::new()),
        };
        let mut problems: Vec<OcpProblem> = postures
            .iter()
            .map(|q0| arm_problem(q0, &FEATURES, &[vec![1.0; 3]], 60, false))
            .collect();
        let bilevel = Bilevel {
            settings: BilevelSettings {
                max_evaluations: 60,
                prediction_tolerance: tolerance,
                ..Default::default()
            },
        };
        let result = bilevel
            .fit(&demos, &mut problems, &solver, &mut |_| {})
            .unwrap();
        let (direct, copies) = (
            solver.direct.load(Ordering::Relaxed),
            solver.copies.load(Ordering::Relaxed),
        );
        if tolerance > 0.0 {
            assert_eq!(*solver.asked.lock().unwrap(), vec![1e-6]);
            assert_eq!((direct, copies), (0, result.ocp_solves));
        } else {
            assert!(solver.asked.lock().unwrap().is_empty());
            assert_eq!((direct, copies), (result.ocp_solves, 0));
        }
        let w = &result.schedule.windows[0];
        learned.push(w.iter().map(|x| x / w[0]).collect::<Vec<f64>>());
    }
    eprintln!("learned {learned:?}");
    for (a, b) in learned[0].iter().zip(&learned[1]) {
        assert!((a - b).abs() <= 1e-4 * b.abs(), "{learned:?}");
    }
    for bad in [-1e-6, f64::NAN] {
        let bilevel = Bilevel {
            settings: BilevelSettings {
                prediction_tolerance: bad,
                ..Default::default()
            },
        };
        let mut problems: Vec<OcpProblem> = postures
            .iter()
            .map(|q0| arm_problem(q0, &FEATURES, &[vec![1.0; 3]], 60, false))
            .collect();
        let e = bilevel
            .fit(&demos, &mut problems, ddp.as_ref(), &mut |_| {})
            .unwrap_err()
            .to_string();
        assert!(e.contains("prediction_tolerance"), "{e}");
    }
}

/// A run file written before the baseline's settings were recorded ran its inner solves with
/// the solver as given: it reads as `BilevelSettings::solver_as_given`, not as today's default,
/// so it is another run.
#[test]
fn a_run_file_without_the_baseline_settings_ran_the_solver_as_given() {
    let settings = moirl::study::StudySettings::default();
    assert_eq!(settings.baseline, BilevelSettings::default());
    assert_eq!(settings.baseline.prediction_tolerance, 1e-6);
    let mut json = serde_json::to_value(&settings).unwrap();
    json.as_object_mut().unwrap().remove("baseline");
    let old: moirl::study::StudySettings = serde_json::from_value(json).unwrap();
    assert_eq!(old.baseline, BilevelSettings::solver_as_given());
    assert_eq!(old.baseline.prediction_tolerance, 0.0);
    assert_ne!(old, settings);
}
