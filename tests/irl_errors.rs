//! Every `IrlError` variant, from both IRL algorithms where they can raise it, and from the
//! study's trial problem: the error is returned (never a panic) and its message names the
//! demonstration and what is wrong.

mod common;
use common::*;
use moirl::error::IrlError;
use moirl::irl::{Bilevel, BilevelSettings, Demonstration, IrlAlgorithm, MoIrl};
use moirl::ocp::{solver_by_name, OcpProblem, SolveStatus};
use nalgebra::DVector;

const FEATURES: [&str; 3] = ["joint_acceleration", "torque_change", "hand_velocity"];
const T: usize = 30;

fn problem(q0: [f64; 2]) -> OcpProblem {
    arm_problem(&q0, &FEATURES, &[vec![1.0; 3]], T, false)
}

/// A demonstration made by the DOC itself (T knots of `problem`).
fn demonstration(id: &str, q0: [f64; 2]) -> Demonstration {
    let sol = solver_by_name("ddp")
        .unwrap()
        .solve(&problem(q0), None, &mut |_| {});
    assert_eq!(sol.status, SolveStatus::Converged);
    Demonstration {
        id: id.into(),
        states: sol
            .trajectory
            .xs
            .iter()
            .map(|x| x.rows(0, 4).into_owned())
            .collect(),
    }
}

fn algorithms() -> Vec<Box<dyn IrlAlgorithm>> {
    vec![Box::new(MoIrl::default()), Box::new(Bilevel::default())]
}

fn fit_error(
    algorithm: &dyn IrlAlgorithm,
    demos: &[Demonstration],
    problems: &mut [OcpProblem],
) -> IrlError {
    let solver = solver_by_name("ddp").unwrap();
    match algorithm.fit(demos, problems, solver.as_ref(), &mut |_| {}) {
        Ok(_) => panic!("{}: the fit succeeded", algorithm.name()),
        Err(e) => e,
    }
}

/// Asserts a `Demonstration` error of demonstration `demo` whose reason contains `reason`.
fn assert_demonstration_error(what: &str, e: &IrlError, demo: &str, reason: &str) {
    match e {
        IrlError::Demonstration { demo: d, reason: r } => {
            assert_eq!(d, demo, "{what}: {e}");
            assert!(r.contains(reason), "{what}: '{r}' lacks '{reason}'");
            let message = e.to_string();
            assert!(
                message.contains(demo) && message.contains(reason),
                "{what}: {message}"
            );
        }
        other => panic!("{what}: expected a Demonstration error, got {other:?}"),
    }
}

#[test]
fn demonstrations_that_do_not_fit_their_problems_are_refused() {
    let good = demonstration("S1/P1/1", [0.0, 0.5]);
    for algorithm in algorithms() {
        let name = algorithm.name().to_string();
        // counts
        let e = fit_error(
            algorithm.as_ref(),
            &[good.clone(), good.clone()],
            &mut [problem([0.0, 0.5])],
        );
        assert_demonstration_error(&name, &e, "S1/P1/1", "2 demonstrations for 1 problems");
        let e = fit_error(algorithm.as_ref(), &[], &mut []);
        assert_demonstration_error(&name, &e, "", "0 demonstrations for 0 problems");
        // horizon
        let mut short = good.clone();
        short.states.truncate(T - 4);
        let e = fit_error(algorithm.as_ref(), &[short], &mut [problem([0.0, 0.5])]);
        assert_demonstration_error(&name, &e, "S1/P1/1", "its problem has T = 30");
        // state size
        let mut wide = good.clone();
        wide.states[3] = DVector::zeros(5);
        let e = fit_error(algorithm.as_ref(), &[wide], &mut [problem([0.0, 0.5])]);
        assert_demonstration_error(&name, &e, "S1/P1/1", "state 3 has 5 entries");
        // non-finite
        let mut nan = good.clone();
        nan.states[7][2] = f64::NAN;
        let e = fit_error(algorithm.as_ref(), &[nan], &mut [problem([0.0, 0.5])]);
        assert_demonstration_error(&name, &e, "S1/P1/1", "state 7 is not finite");
        // problems of one fit with other features or windows
        let other = demonstration("S1/P2/1", [0.4, 1.6]);
        let mut mixed = [
            problem([0.0, 0.5]),
            arm_problem(
                &[0.4, 1.6],
                &FEATURES,
                &[vec![1.0; 3], vec![1.0; 3]],
                T,
                false,
            ),
        ];
        let e = fit_error(algorithm.as_ref(), &[good.clone(), other], &mut mixed);
        assert_demonstration_error(
            &name,
            &e,
            "S1/P2/1",
            "the same features and number of windows",
        );
        // … with the same windows but another feature (torque for hand velocity)
        let mut other_features = [
            problem([0.0, 0.5]),
            arm_problem(
                &[0.4, 1.6],
                &["joint_acceleration", "torque_change", "torque"],
                &[vec![1.0; 3]],
                T,
                false,
            ),
        ];
        let e = fit_error(
            algorithm.as_ref(),
            &[good.clone(), demonstration("S1/P2/1", [0.4, 1.6])],
            &mut other_features,
        );
        assert_demonstration_error(
            &name,
            &e,
            "S1/P2/1",
            "the same features and number of windows",
        );
    }
    // the bilevel pivot feature must exist
    let bilevel = Bilevel {
        settings: BilevelSettings {
            pivot: 3,
            ..Default::default()
        },
    };
    let e = fit_error(&bilevel, &[good], &mut [problem([0.0, 0.5])]);
    assert_demonstration_error("pivot", &e, "S1/P1/1", "pivot feature 3 out of 3 features");
}

#[test]
fn a_demonstration_whose_features_cannot_be_evaluated_is_named() {
    // finite states whose velocities overflow the dynamics (v² = ∞): no finite torque
    let mut wild = demonstration("S2/P1/4", [0.0, 0.5]);
    for x in wild.states.iter_mut().skip(1) {
        x[2] = 1e200;
    }
    for algorithm in algorithms() {
        let e = fit_error(
            algorithm.as_ref(),
            &[wild.clone()],
            &mut [problem([0.0, 0.5])],
        );
        match &e {
            IrlError::Features { demo, source } => {
                assert_eq!(demo, "S2/P1/4");
                let message = e.to_string();
                assert!(
                    message.contains("S2/P1/4") && message.contains(&source.to_string()),
                    "{message}"
                );
            }
            other => panic!(
                "{}: expected a Features error, got {other:?}",
                algorithm.name()
            ),
        }
    }
}

#[test]
fn a_fit_whose_initial_prediction_fails_says_so() {
    // a demonstration of a reachable target, its problem's target out of reach (2 m): no
    // prediction of the initial weights converges
    let demo = demonstration("S3/P2/2", [0.0, 0.5]);
    for algorithm in algorithms() {
        let mut unreachable = problem([0.0, 0.5]);
        unreachable.target.values[0] = 2.0;
        let e = fit_error(
            algorithm.as_ref(),
            std::slice::from_ref(&demo),
            &mut [unreachable],
        );
        match &e {
            IrlError::InitialPrediction { demo, status } => {
                assert_eq!(demo, "S3/P2/2");
                assert!(status.contains("did not converge"), "{status}");
                let message = e.to_string();
                assert!(
                    message.contains("initial prediction failed") && message.contains("S3/P2/2"),
                    "{message}"
                );
            }
            other => panic!(
                "{}: expected InitialPrediction, got {other:?}",
                algorithm.name()
            ),
        }
    }
}

#[test]
fn a_recorded_trial_without_samples_has_no_problem() {
    let model =
        std::sync::Arc::new(moirl::dynamics::load_urdf(data_path("robots/arm2dof.urdf")).unwrap());
    let recorded = moirl::data::Demonstration {
        subject: "S4".into(),
        posture: "P3".into(),
        trial: 9,
        file: "S4_P3_9.csv".into(),
        dt: 0.01,
        q: vec![],
        v: vec![],
        arm: Some(moirl::dynamics::human_arm::ArmAnthropometrics {
            sex: moirl::dynamics::human_arm::Sex::Male,
            body_mass: 70.0,
            upper_arm: 0.3,
            forearm: 0.27,
            hand: 0.19,
        }),
        target: 0.5,
        trial_target: None,
        movement: moirl::data::signal::Movement {
            onset: 0.0,
            offset: 0.0,
            peak_time: 0.0,
            peak_speed: 1.0,
            threshold: 0.05,
        },
        sample_rate_hz: 100.0,
        starts_at_rest: true,
    };
    let schedule = moirl::cost::WeightSchedule::constant(
        moirl::cost::FeatureSet::reaching_study().names(),
        &[1.0; 7],
        1,
    );
    let e = moirl::study::trial_problem(&recorded, model, schedule, false).unwrap_err();
    assert_demonstration_error("trial_problem", &e, "S4/P3/9", "no samples");
}
