//! The arm calibration (`study::calibration`): a scaled model is the arm of scaled lengths, the
//! end-posture estimate recovers the arm that made the reaches, the study uses it from each
//! fit's training demonstrations only, and it removes what a wrong segment length costs the
//! oracle.

use moirl::cost::{FeatureSet, WeightSchedule};
use moirl::data::simulate::REFERENCE_UNIFORM_WEIGHTS;
use moirl::data::{Demonstration as Recorded, Movement};
use moirl::dynamics::human_arm::{human_arm_model, ArmAnthropometrics, Sex};
use moirl::dynamics::{load_urdf, Data, Model};
use moirl::ocp::{solver_by_name, SolveStatus};
use moirl::study::{self, Calibration, Protocol, StudySettings, StudyTask};
use std::collections::BTreeMap;
use std::sync::Arc;

fn arm() -> ArmAnthropometrics {
    ArmAnthropometrics {
        sex: Sex::Female,
        body_mass: 61.0,
        upper_arm: 0.29,
        forearm: 0.25,
        hand: 0.17,
    }
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-12)
}

#[test]
fn a_scaled_arm_is_the_arm_of_scaled_lengths() {
    // Dumas et al.: masses from the body mass, centres of mass and radii of gyration in % of
    // the segment's length, so the generator on lengths ×k is the model scaled by k
    let k = 1.06;
    let base = human_arm_model(&arm()).unwrap();
    let scaled = base.scaled(k).unwrap();
    let long = human_arm_model(&ArmAnthropometrics {
        upper_arm: 0.29 * k,
        forearm: 0.25 * k,
        hand: 0.17 * k,
        ..arm()
    })
    .unwrap();
    let (mut ds, mut dl) = (Data::new(&scaled), Data::new(&long));
    let hand = scaled.frame_id("hand").unwrap();
    for (q, v, a) in [
        ([0.3, 1.1], [0.5, -1.2], [2.0, 0.7]),
        ([-0.4, 2.0], [-1.5, 0.3], [-0.9, 3.1]),
        ([1.6, 0.2], [0.0, 0.0], [0.0, 0.0]),
    ] {
        let m_s = scaled.crba(&mut ds, &q).clone();
        let m_l = long.crba(&mut dl, &q).clone();
        for (x, y) in m_s.iter().zip(m_l.iter()) {
            assert!(rel(*x, *y) < 1e-12, "mass matrix {m_s} vs {m_l}");
        }
        let t_s = scaled.rnea(&mut ds, &q, &v, &a).clone();
        let t_l = long.rnea(&mut dl, &q, &v, &a).clone();
        for (x, y) in t_s.iter().zip(t_l.iter()) {
            assert!(
                (x - y).abs() < 1e-12 * (1.0 + y.abs()),
                "rnea {t_s} vs {t_l}"
            );
        }
        scaled.forward_kinematics(&mut ds, &q);
        long.forward_kinematics(&mut dl, &q);
        let (p_s, p_l) = (
            scaled.frame_position(&ds, hand),
            long.frame_position(&dl, hand),
        );
        assert!((p_s - p_l).norm() < 1e-14, "{p_s} vs {p_l}");
    }
    // the masses are kept
    for (js, jb) in scaled.joints.iter().zip(&base.joints) {
        assert_eq!(js.inertia.mass, jb.inertia.mass);
    }
    assert!(base.scaled(0.0).is_err());
    assert!(base.scaled(f64::NAN).is_err());
}

#[test]
fn every_point_of_a_scaled_robot_moves_away_from_the_root_by_k() {
    let ur5 = load_urdf(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/robots/ur5_robot.urdf"
    ))
    .unwrap();
    let k = 0.9;
    let scaled = ur5.scaled(k).unwrap();
    let root = ur5.joints.iter().position(|j| j.parent.is_none()).unwrap();
    let s = ur5.joints[root].placement.translation;
    let (mut d1, mut dk) = (Data::new(&ur5), Data::new(&scaled));
    let q = [0.3, -1.1, 1.4, -0.6, 0.8, 0.2];
    ur5.forward_kinematics(&mut d1, &q);
    scaled.forward_kinematics(&mut dk, &q);
    // the frames on the moving bodies (those fixed to the base stay where they are)
    for f in (0..ur5.frames.len()).filter(|&f| ur5.frames[f].parent.is_some()) {
        let p1 = ur5.frame_position(&d1, f);
        let pk = scaled.frame_position(&dk, f);
        let want = s + (p1 - s) * k;
        assert!((pk - want).norm() < 1e-14, "frame {f}: {pk} vs {want}");
    }
}

/// A recording whose last sample is `q_end` (the others at the start posture), of the planar
/// arm of `arm()` with target `target`.
fn ending_at(subject: &str, trial: u32, q_end: [f64; 2], target: f64) -> Recorded {
    let mut q = vec![vec![0.0, 0.5]; 10];
    q[9] = q_end.to_vec();
    Recorded {
        subject: subject.into(),
        posture: "P1".into(),
        trial,
        file: "none.csv".into(),
        dt: 0.01,
        v: vec![vec![0.0, 0.0]; 10],
        q,
        arm: Some(arm()),
        target,
        trial_target: None,
        movement: Movement {
            onset: 0.0,
            offset: 0.09,
            peak_time: 0.05,
            peak_speed: 1.0,
            threshold: 0.05,
        },
        sample_rate_hz: 100.0,
        starts_at_rest: true,
    }
}

/// The shoulder angle that puts the fingertip of an arm of lengths (l1, l2) at x = `target`
/// with the elbow at `q2`: x = l1 sin q1 + l2 sin(q1 + q2) = R sin(q1 + φ) with
/// R e^{iφ} = l1 + l2 e^{i q2}.
fn shoulder_on_target(q2: f64, target: f64, l1: f64, l2: f64) -> f64 {
    let (a, b) = (l1 + l2 * q2.cos(), l2 * q2.sin());
    (target / a.hypot(b)).asin() - b.atan2(a)
}

#[test]
fn the_end_postures_give_the_length_factor_of_the_arm_that_made_them() {
    let a = arm();
    let (l1, l2) = (a.upper_arm, a.forearm + a.hand);
    let target = 0.85 * (l1 + l2);
    let model = human_arm_model(&a).unwrap();
    let task = StudyTask::default();
    for k in [0.95, 1.0, 1.04] {
        // reaches of the arm with lengths ×k end on the bar at different shoulder angles
        let demos: Vec<Recorded> = [0.1, 0.3, 0.5, 0.7]
            .iter()
            .enumerate()
            .map(|(i, &q2)| {
                let q1 = shoulder_on_target(q2, target, k * l1, k * l2);
                assert!(q1.is_finite());
                ending_at("S01", i as u32 + 1, [q1, q2], target)
            })
            .collect();
        let refs: Vec<&Recorded> = demos.iter().collect();
        let got = study::end_posture_scale(&model, &refs, &task).unwrap();
        assert!((got - k).abs() < 1e-12, "k = {k}: estimated {got}");
        // the closed form is the least-squares factor: check it against the formula by hand
        let x: Vec<f64> = demos.iter().map(|d| d.final_hand_x()).collect();
        let by_hand =
            x.iter().map(|x| target * x).sum::<f64>() / x.iter().map(|x| x * x).sum::<f64>();
        assert!((got - by_hand).abs() < 1e-12);
    }
    // an implausible factor (the target far beyond the arm) is an error naming the subject
    let far: Vec<Recorded> = (0..3)
        .map(|i| ending_at("S07", i + 1, [0.3, 0.4], 1.5 * target))
        .collect();
    let refs: Vec<&Recorded> = far.iter().collect();
    let err = study::end_posture_scale(&model, &refs, &task).unwrap_err();
    assert!(
        err.contains("S07") && err.contains("--calibration off"),
        "{err}"
    );
}

/// Noiseless reaches of the arm `arm()` scaled by `k` (the manifest says `arm()`): the DOC with
/// rest under the uniform weights from three start postures, `trials` each (T = 40, 45, …).
fn reaches_of_a_longer_arm(k: f64, trials: usize) -> Vec<Recorded> {
    let a = arm();
    let manifest = Arc::new(human_arm_model(&a).unwrap());
    let truth = Arc::new(manifest.scaled(k).unwrap());
    let target = 0.85 * (a.upper_arm + a.forearm + a.hand);
    let names = FeatureSet::reaching_study().names();
    let weights = WeightSchedule::constant(names, &REFERENCE_UNIFORM_WEIGHTS, 1);
    let solver = solver_by_name("ddp").unwrap();
    let mut out = Vec::new();
    for (p, q0) in [[0.0, 0.5], [-0.5, 1.2], [0.4, 1.6]].iter().enumerate() {
        for t in 0..trials {
            let knots = 40 + 5 * t;
            let mut d = ending_at("S01", t as u32 + 1, *q0, target);
            d.posture = format!("P{}", p + 1);
            d.q = vec![q0.to_vec(); knots + 1];
            d.v = vec![vec![0.0, 0.0]; knots + 1];
            let problem = study::task_problem(
                &d,
                truth.clone(),
                weights.clone(),
                true,
                &StudyTask::default(),
            )
            .unwrap();
            let sol = solver.solve(&problem, None, &mut |_| {});
            assert_eq!(sol.status, SolveStatus::Converged);
            d.q = sol.trajectory.xs.iter().map(|x| vec![x[0], x[1]]).collect();
            d.v = sol.trajectory.xs.iter().map(|x| vec![x[2], x[3]]).collect();
            out.push(d);
        }
    }
    out
}

#[test]
fn calibration_gives_the_oracle_the_arm_that_made_the_data() {
    let k = 1.05;
    let demos = reaches_of_a_longer_arm(k, 1);
    let models: BTreeMap<String, Arc<Model>> =
        [("S01".to_string(), Arc::new(demos[0].model().unwrap()))].into();
    let names = FeatureSet::reaching_study().names();
    let truth = WeightSchedule::constant(names, &REFERENCE_UNIFORM_WEIGHTS, 1);
    let solver = solver_by_name("ddp").unwrap();
    let oracle = |calibration| {
        let settings = StudySettings {
            rest: true,
            truth: Some(truth.clone()),
            calibration,
            ..StudySettings::default()
        };
        let cases = study::plan(Protocol::Oracle, &demos, &settings);
        let result = study::fit_cases(&cases, &demos, &models, &settings, solver.as_ref(), &());
        let rmse: Vec<f64> = result[0].errors.iter().map(|e| e.mean_deg()).collect();
        (rmse, result[0].outcome.arm_scales.clone())
    };
    let (off, no_scales) = oracle(Calibration::Off);
    let (on, scales) = oracle(Calibration::EndPosture);
    assert!(no_scales.is_empty());
    eprintln!("oracle RMSE (deg) off {off:?}, calibrated {on:?}, k {scales:?}");
    // the solves reach the end constraint to ~1e-9 m: the factor to ~1e-8
    assert!((scales["S01"] - k).abs() < 1e-7, "{scales:?}");
    // with the arm that made them, the true weights reproduce the reaches (observed 0: the same
    // model to the last bit, k = 1.05 exactly)
    assert!(
        on.iter().all(|r| *r < 1e-3),
        "calibrated oracle RMSE {on:?}"
    );
    // on the manifest's arm, 5 % of length costs degrees (observed 2.2–4.6°)
    assert!(
        off.iter().all(|r| *r > 0.5),
        "uncalibrated oracle RMSE {off:?}"
    );
}

#[test]
fn a_fit_calibrates_from_its_training_demonstrations_only() {
    let mut demos = reaches_of_a_longer_arm(1.04, 3);
    let models: BTreeMap<String, Arc<Model>> =
        [("S01".to_string(), Arc::new(demos[0].model().unwrap()))].into();
    let settings = StudySettings {
        rest: true,
        sdpd_demonstrations: 1,
        algorithm: study::Algorithm::Gradient(moirl::irl::GradientIrlSettings {
            max_iterations: 1,
            ..moirl::irl::GradientIrlSettings::unregularised()
        }),
        n_windows: Some(1),
        ..StudySettings::default()
    };
    let case = study::plan(Protocol::Sdpd, &demos, &settings)[0].clone();
    let solver = solver_by_name("ddp").unwrap();
    let scale = |demos: &[Recorded]| {
        let r = study::fit_case(&case, demos, &models, &settings, solver.as_ref(), &());
        assert!(r.outcome.error.is_none(), "{:?}", r.outcome.error);
        r.outcome.arm_scales["S01"]
    };
    let first = scale(&demos);
    assert!((first - 1.04).abs() < 1e-7, "{first}");
    // moving a held-out trial's end changes nothing; moving the training one's does
    let held = *case
        .covered
        .iter()
        .find(|i| !case.training.contains(i))
        .unwrap();
    let trained = case.training[0];
    demos[held].q.last_mut().unwrap()[1] += 0.1;
    assert_eq!(scale(&demos), first);
    demos[trained].q.last_mut().unwrap()[1] += 0.1;
    assert!((scale(&demos) - first).abs() > 1e-3);
}

#[test]
fn a_run_file_without_the_calibration_ran_uncalibrated() {
    let settings = StudySettings::default();
    assert_eq!(settings.calibration, Calibration::EndPosture);
    let mut json = serde_json::to_value(&settings).unwrap();
    assert_eq!(json["calibration"], "end_posture");
    json.as_object_mut().unwrap().remove("calibration");
    let old: StudySettings = serde_json::from_value(json).unwrap();
    assert_eq!(old.calibration, Calibration::Off);
    assert_eq!(
        "end_posture".parse::<Calibration>(),
        Ok(Calibration::EndPosture)
    );
    assert!("tape".parse::<Calibration>().unwrap_err().contains("tape"));
}

/// The target the calibration (and every DOC) reads, `study::trial_target`: the trial's own
/// when it has one of the task's length, else the subject's for a one-axis task; a one-axis
/// trial with neither is refused as having no target at all (not as lacking a multi-axis
/// target of its own), a two-axis trial without its own target as lacking one.
#[test]
fn a_trial_target_is_its_own_else_its_subjects_else_a_named_error() {
    let one_axis = StudyTask::default();
    let mut demo = ending_at("S01", 1, [0.3, 1.2], 0.55);
    assert_eq!(study::trial_target(&demo, &one_axis), Ok(vec![0.55]));
    demo.trial_target = Some(vec![0.6]);
    assert_eq!(study::trial_target(&demo, &one_axis), Ok(vec![0.6]));
    demo.trial_target = None;
    demo.target = f64::NAN;
    let e = study::trial_target(&demo, &one_axis).unwrap_err();
    assert!(e.starts_with("no target: the trial has no `target`"), "{e}");
    let two_axes = StudyTask {
        axes: vec![0, 2],
        ..StudyTask::default()
    };
    demo.target = 0.55;
    let e = study::trial_target(&demo, &two_axes).unwrap_err();
    assert!(
        e.starts_with("no target of its own") && e.contains("x, z"),
        "{e}"
    );
    demo.trial_target = Some(vec![0.6]);
    let e = study::trial_target(&demo, &two_axes).unwrap_err();
    assert!(e.contains("1 value(s)") && e.contains("x, z"), "{e}");
}
