//! The four core traits are object-safe: each is usable as `Box<dyn …>`.

mod common;
use moirl::cost::FeatureSet;
use moirl::dynamics::{load_urdf, Integrator, RigidBodyDynamics};
use moirl::{Dynamics, Feature, IrlAlgorithm, OcpSolver};
use std::sync::Arc;

#[allow(dead_code)]
fn accepts_boxed(_: Option<Box<dyn OcpSolver>>, _: Option<Box<dyn IrlAlgorithm>>) {}

#[test]
fn dynamics_and_features_work_through_trait_objects() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/robots/human_arm_planar.urdf");
    let model = Arc::new(load_urdf(path).unwrap());
    let concrete = RigidBodyDynamics::new(model, 0.01, Integrator::Rk4).unwrap();
    let dynamics: Box<dyn Dynamics> = Box::new(concrete.clone());
    let (mut data, mut data2) = (dynamics.create_data(), concrete.create_data());
    let (mut next, mut next2) = (vec![0.0; dynamics.nx()], vec![0.0; 4]);
    let x = [0.1, 0.2, 0.0, 0.0];
    dynamics
        .step(&mut data, &x, &[0.0, 0.0], &mut next)
        .unwrap();
    concrete
        .step(&mut data2, &x, &[0.0, 0.0], &mut next2)
        .unwrap();
    assert_eq!(next, next2);
    // released from rest without torque, the elbow drops (q2 decreases) under gravity
    assert!(next[3] < 0.0 && next[1] < x[1], "{next:?}");
    let features: Vec<Box<dyn Feature>> = FeatureSet::reaching_study().features;
    assert_eq!(features.len(), 7);
    accepts_boxed(None, None);
}

#[test]
fn dynamics_reject_wrong_lengths_and_bad_time_steps() {
    use moirl::error::DynamicsError;
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/robots/human_arm_planar.urdf");
    let model = Arc::new(load_urdf(path).unwrap());
    assert!(RigidBodyDynamics::new(model.clone(), 0.0, Integrator::Rk4).is_err());
    assert!(RigidBodyDynamics::new(model.clone(), f64::NAN, Integrator::Rk4).is_err());
    let dynamics = RigidBodyDynamics::new(model, 0.01, Integrator::SemiImplicitEuler).unwrap();
    let mut data = dynamics.create_data();
    let mut next = vec![0.0; 4];
    let err = dynamics
        .step(&mut data, &[0.1, 0.2, 0.0], &[0.0, 0.0], &mut next)
        .unwrap_err();
    assert_eq!(
        err,
        DynamicsError::Dimension {
            what: "x",
            expected: 4,
            got: 3
        }
    );
    let err = dynamics
        .step(&mut data, &[0.1, 0.2, 0.0, 0.0], &[0.0], &mut next)
        .unwrap_err();
    assert!(err.to_string().contains("'u'"), "{err}");
    let (mut fx, mut fu) = (
        nalgebra::DMatrix::zeros(4, 4),
        nalgebra::DMatrix::zeros(4, 3),
    );
    let err = dynamics
        .step_derivatives(
            &mut data,
            &[0.1, 0.2, 0.0, 0.0],
            &[0.0, 0.0],
            &mut next,
            &mut fx,
            &mut fu,
        )
        .unwrap_err();
    assert!(err.to_string().contains("fu cols"), "{err}");
}

/// `with_stationarity_tolerance_at_least`: DDP's and SQP's copies solve six ocp_solutions
/// reference problems to the looser stationarity (1e-6) in no more iterations than the solver
/// itself (DDP's within it, and in fewer on some), while a tolerance below the solver's own (1e-10 < 1e-8) leaves
/// the solve as it is (the same iterations and cost bits); a solver without such a setting
/// (the trait's default) has no copy.
#[test]
fn a_solver_copy_with_a_looser_stationarity_tolerance() {
    use moirl::ocp::ddp::DdpSolver;
    use moirl::ocp::sqp::SqpSolver;
    use moirl::ocp::{IterationReport, OcpProblem, OcpSolution, SolveStatus, Trajectory};
    let solvers: [Box<dyn OcpSolver>; 2] = [
        Box::new(DdpSolver::default()),
        Box::new(SqpSolver::default()),
    ];
    let rows = common::reference_rows("ocp_solutions.json");
    for solver in &solvers {
        let loose = solver.with_stationarity_tolerance_at_least(1e-6).unwrap();
        let same = solver.with_stationarity_tolerance_at_least(1e-10).unwrap();
        let mut fewer = 0;
        for (label, row) in rows.iter().take(6) {
            let problem = common::reference_problem(row);
            let tight = solver.solve(&problem, None, &mut |_| {});
            let copy = loose.solve(&problem, None, &mut |_| {});
            let unchanged = same.solve(&problem, None, &mut |_| {});
            let name = solver.name();
            assert_eq!(tight.status, SolveStatus::Converged, "{name} {label}");
            assert_eq!(copy.status, SolveStatus::Converged, "{name} {label}");
            assert!(copy.iterations <= tight.iterations, "{name} {label}");
            if name == "ddp" {
                // DDP's measure: ‖∇L‖∞ ≤ tolerance · max(1, ‖μ̃‖∞ / 100)
                let s_d = copy
                    .terminal_multipliers
                    .iter()
                    .fold(1.0f64, |m, y| m.max(y.abs() / 100.0));
                assert!(copy.kkt.stationarity <= 1e-6 * s_d, "{name} {label}");
            }
            assert_eq!(
                (unchanged.iterations, unchanged.cost.to_bits()),
                (tight.iterations, tight.cost.to_bits()),
                "{name} {label}"
            );
            fewer += usize::from(copy.iterations < tight.iterations);
            eprintln!(
                "{name} {label}: {} → {} iterations, stationarity {:.1e} → {:.1e}",
                tight.iterations, copy.iterations, tight.kkt.stationarity, copy.kkt.stationarity
            );
        }
        // SQP's exact curvature converges quadratically: its last iteration takes the
        // stationarity from above 1e-6 to below 1e-8, and the copy saves nothing here
        if solver.name() == "ddp" {
            assert!(fewer > 0, "ddp: the looser tolerance saved nothing");
        }
    }
    struct Plain;
    impl OcpSolver for Plain {
        fn name(&self) -> &str {
            "plain"
        }
        fn solve(
            &self,
            _: &OcpProblem,
            _: Option<&Trajectory>,
            _: &mut dyn FnMut(&IterationReport),
        ) -> OcpSolution {
            unreachable!()
        }
    }
    assert!(Plain.with_stationarity_tolerance_at_least(1e-6).is_none());
    assert!(Plain.with_max_iterations_at_most(50).is_none());
}

/// `with_max_iterations_at_most`: DDP's copy capped at 2 iterations stops a reference solve
/// that needs more with `MaxIterations` after 2, and a cap above the solver's own limit
/// leaves the solve as it is (the same iterations and cost bits); SQP has no capped copy
/// (its IRL trials keep its own limit).
#[test]
fn a_solver_copy_with_fewer_iterations() {
    use moirl::ocp::ddp::DdpSolver;
    use moirl::ocp::sqp::SqpSolver;
    use moirl::ocp::SolveStatus;
    assert!(SqpSolver::default()
        .with_max_iterations_at_most(50)
        .is_none());
    let solvers: [Box<dyn OcpSolver>; 1] = [Box::new(DdpSolver::default())];
    let rows = common::reference_rows("ocp_solutions.json");
    let problem = common::reference_problem(&rows[0].1);
    for solver in &solvers {
        let name = solver.name();
        let full = solver.solve(&problem, None, &mut |_| {});
        assert_eq!(full.status, SolveStatus::Converged, "{name}");
        assert!(full.iterations > 2, "{name}");
        let capped = solver.with_max_iterations_at_most(2).unwrap();
        let short = capped.solve(&problem, None, &mut |_| {});
        assert_eq!(
            (short.status, short.iterations),
            (SolveStatus::MaxIterations, 2),
            "{name}"
        );
        let same = solver.with_max_iterations_at_most(100_000).unwrap();
        let unchanged = same.solve(&problem, None, &mut |_| {});
        assert_eq!(
            (unchanged.iterations, unchanged.cost.to_bits()),
            (full.iterations, full.cost.to_bits()),
            "{name}"
        );
    }
}
