//! The protocols on a small simulated dataset with a known schedule: the held-out RMSE of MO-IRL
//! and of the default algorithm (gradient IRL) is at most 1.3× the RMSE of the true weights' own
//! predictions (the oracle) and strictly below that of the initial weights; an SDPI fit adds one sample per posture; results do not depend
//! on the thread count. And the splits of every protocol (SDPD, SDPI, SIPI, the baseline)
//! against their definitions on a dataset of known ids.

use moirl::cost::WeightSchedule;
use moirl::data::simulate::{
    default_postures, read_truth_index, simulate, SimulateOptions, SimulationConfig,
};
use moirl::data::Dataset;
use moirl::irl::MoIrlSettings;
use moirl::ocp::solver_by_name;
use moirl::study::{self, Algorithm, Protocol, StudySettings};
use std::collections::BTreeMap;
use std::sync::Arc;

#[test]
fn moirl_beats_the_initial_weights_and_nears_the_oracle_on_held_out_trials() {
    beats_the_initial_weights_and_nears_the_oracle(
        "moirl",
        Algorithm::Moirl(MoIrlSettings::default()),
    );
}

#[test]
fn the_default_algorithm_beats_the_initial_weights_and_nears_the_oracle_on_held_out_trials() {
    let default = StudySettings::default().algorithm;
    assert!(matches!(default, Algorithm::Gradient(_)), "{default:?}");
    beats_the_initial_weights_and_nears_the_oracle("default", default);
}

fn beats_the_initial_weights_and_nears_the_oracle(name: &str, algorithm: Algorithm) {
    let dir = std::env::temp_dir().join(format!("moirl-study-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    let config = SimulationConfig {
        subjects: 1,
        postures: default_postures().into_iter().take(2).collect(),
        trials: 4,
        seed: 11,
        ..SimulationConfig::default()
    };
    simulate(&config, &dir, &SimulateOptions::default(), &mut |_, _| {}).unwrap();
    let dataset = Dataset::load(&dir).unwrap();
    let demos = dataset.demonstrations().unwrap();
    let models: BTreeMap<String, Arc<moirl::dynamics::Model>> = dataset
        .subjects
        .iter()
        .map(|s| (s.id.clone(), Arc::new(s.model().unwrap())))
        .collect();
    let solver = solver_by_name("ddp").unwrap();
    // the simulated reaches end at rest: learn and predict with the same DOC variant
    let settings = StudySettings {
        algorithm,
        rest: true,
        n_windows: Some(10),
        seed: 3,
        ..Default::default()
    };
    let result = study::run_protocol(
        Protocol::Sdpd,
        &demos,
        &models,
        &settings,
        solver.as_ref(),
        &(),
    );
    assert_eq!(result.fits.len(), 2, "one fit per subject × posture");
    for f in &result.fits {
        assert!(f.error.is_none(), "{:?}", f.error);
        assert_eq!(f.case.training.len(), 3);
        assert_eq!(f.case.covered.len(), 4);
    }
    let held: Vec<_> = result.errors.iter().filter(|e| e.held_out).collect();
    assert_eq!(held.len(), 2);
    let avg = |q1: f64, q2: f64| 0.5 * (q1 + q2);
    let learned: f64 = held
        .iter()
        .map(|e| avg(e.rmse_q1_deg, e.rmse_q2_deg))
        .sum::<f64>()
        / held.len() as f64;
    // the oracle: each held-out trial predicted with its own true weights
    let truth = read_truth_index(&dir).unwrap();
    let mut oracle = 0.0;
    let mut initial = 0.0;
    for e in &held {
        let d = demos
            .iter()
            .find(|d| d.subject == e.subject && d.posture == e.posture && d.trial == e.trial)
            .unwrap();
        let t = truth
            .trials
            .iter()
            .find(|t| t.subject == e.subject && t.posture == e.posture && t.trial == e.trial)
            .unwrap();
        let w = WeightSchedule::from_file(dir.join(&t.weights)).unwrap();
        let fit = result.fits.iter().find(|f| f.case.id == e.fit).unwrap();
        // the row's own RMSE, recomputed here from the learned schedule's prediction (the same
        // DOC — on the subject's arm scaled by the fit's calibration factor, which the
        // simulation's exact arm puts within 1 % of 1 — and solver, hence the same trajectory):
        // per joint j, √(Σ_{k=0…T_d} (q_kj − q̂_kj)² / (T_d + 1)), in degrees; no per-joint
        // list for 2 joints
        let k = fit.arm_scales[&d.subject];
        assert!((k - 1.0).abs() < 0.01, "{k}");
        let p = study::trial_problem(
            d,
            Arc::new(models[&d.subject].scaled(k).unwrap()),
            fit.schedule.clone().unwrap(),
            true,
        )
        .unwrap();
        let sol = solver.solve(&p, None, &mut |_| {});
        assert_eq!(sol.trajectory.xs.len(), d.q.len());
        for (j, got) in [e.rmse_q1_deg, e.rmse_q2_deg].into_iter().enumerate() {
            let ss: f64 =
                d.q.iter()
                    .zip(&sol.trajectory.xs)
                    .map(|(q, x)| (q[j] - x[j]).powi(2))
                    .sum();
            let want = (ss / d.q.len() as f64).sqrt() * 180.0 / std::f64::consts::PI;
            assert!(
                (got - want).abs() <= 1e-9 * want.max(1e-3),
                "{} q{}: {got} vs {want}",
                e.fit,
                j + 1
            );
        }
        assert!(e.rmse_joints_deg.is_empty());
        for (schedule, sum) in [
            (w, &mut oracle),
            (fit.initial_schedule.clone().unwrap(), &mut initial),
        ] {
            let p = study::trial_problem(d, models[&d.subject].clone(), schedule, true).unwrap();
            let sol = solver.solve(&p, None, &mut |_| {});
            let r = study::joint_rmse_deg(d, &sol.trajectory.xs);
            *sum += avg(r[0], r[1]) / held.len() as f64;
        }
    }
    eprintln!(
        "{name}: held-out RMSE (deg): learned {learned:.3}, oracle {oracle:.3}, initial {initial:.3}"
    );
    assert!(
        learned <= 1.3 * oracle,
        "learned {learned} vs oracle {oracle}"
    );
    assert!(learned < initial, "learned {learned} vs initial {initial}");
    // SDPI: one fit for the subject, one demonstration per posture, one sample per posture per
    // prediction round
    let sdpi = study::run_protocol(
        Protocol::Sdpi,
        &demos,
        &models,
        &settings,
        solver.as_ref(),
        &(),
    );
    assert_eq!(sdpi.fits.len(), 1);
    let fit = &sdpi.fits[0];
    assert_eq!(fit.case.training.len(), 2);
    let postures: std::collections::BTreeSet<&str> = fit
        .case
        .training
        .iter()
        .map(|&i| demos[i].posture.as_str())
        .collect();
    assert_eq!(postures.len(), 2, "one demonstration per posture");
    // both (robust MO-IRL choosing N_w, gradient IRL choosing its prior's strength) first
    // validate with one of the two demonstrations held out: the selection fit starts with one
    // solve; the fit on both then starts at N_w = 1 with one solve per posture
    assert!(fit.history[0].selection);
    assert_eq!(fit.history[0].ocp_solves, 1, "one training demonstration");
    let k = fit.history.iter().position(|h| !h.selection).unwrap();
    assert_eq!(fit.history[k].n_windows, 1);
    assert_eq!(
        fit.history[k].ocp_solves,
        fit.history[k - 1].ocp_solves + 2,
        "the initial prediction: one solve per posture"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// A small simulated study in `dir` (2 subjects × 2 postures × 2 trials, seed 21): its
/// recorded trials and each subject's arm.
fn small_study(
    dir: &std::path::Path,
) -> (
    Vec<moirl::data::Demonstration>,
    BTreeMap<String, Arc<moirl::dynamics::Model>>,
) {
    let config = SimulationConfig {
        subjects: 2,
        postures: default_postures().into_iter().take(2).collect(),
        trials: 2,
        seed: 21,
        ..SimulationConfig::default()
    };
    simulate(&config, dir, &SimulateOptions::default(), &mut |_, _| {}).unwrap();
    let dataset = Dataset::load(dir).unwrap();
    let demos = dataset.demonstrations().unwrap();
    let models = dataset
        .subjects
        .iter()
        .map(|s| (s.id.clone(), Arc::new(s.model().unwrap())))
        .collect();
    (demos, models)
}

#[test]
fn protocol_results_do_not_depend_on_the_thread_count() {
    let dir = std::env::temp_dir().join(format!("moirl-study-threads-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    let (demos, models) = small_study(&dir);
    let solver = solver_by_name("ddp").unwrap();
    let settings = StudySettings {
        n_windows: Some(4),
        seed: 9,
        ..Default::default()
    };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            study::run_protocol(
                Protocol::Sdpi,
                &demos,
                &models,
                &settings,
                solver.as_ref(),
                &(),
            )
        })
    };
    let (one, two) = (run(1), run(2));
    assert_eq!(one.errors, two.errors);
    let schedules = |r: &study::StudyResult| {
        r.fits
            .iter()
            .map(|f| f.schedule.clone())
            .collect::<Vec<_>>()
    };
    assert_eq!(schedules(&one), schedules(&two));
    // every case's whole result: the predictions of its covered trials (solved in parallel)
    // and their cost shares, gathered in the order of the case's trials
    let cases = study::plan(Protocol::Sdpi, &demos, &settings);
    let whole = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| study::fit_cases(&cases, &demos, &models, &settings, solver.as_ref(), &()))
    };
    let (one, two) = (whole(1), whole(2));
    assert_eq!(one.len(), cases.len());
    for (a, b) in one.iter().zip(&two) {
        assert!(!a.predictions.is_empty());
        assert_eq!(a.errors, b.errors);
        assert_eq!(a.predictions, b.predictions);
        assert_eq!(a.window_shares, b.window_shares);
        assert_eq!(a.feature_totals, b.feature_totals);
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// A run its observer cancels during the first fit stops there: the interrupted fit is
/// dropped (no result, `finished` not called), the other case never starts, and no OCP solve
/// reaches the solver after the cancellation.
#[test]
fn a_cancelled_run_drops_the_interrupted_fit_and_skips_the_rest() {
    use moirl::ocp::{IterationReport, OcpProblem, OcpSolution, OcpSolver, Trajectory};
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
    let dir = std::env::temp_dir().join(format!("moirl-study-cancel-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    let (demos, models) = small_study(&dir);
    struct Counting<'a> {
        inner: Box<dyn OcpSolver + 'a>,
        solves: AtomicUsize,
        copies: AtomicUsize,
        total: Option<&'a AtomicUsize>,
    }
    impl OcpSolver for Counting<'_> {
        fn name(&self) -> &str {
            self.inner.name()
        }
        fn solve(
            &self,
            problem: &OcpProblem,
            warm: Option<&Trajectory>,
            observer: &mut dyn FnMut(&IterationReport),
        ) -> OcpSolution {
            self.total_counter().fetch_add(1, Ordering::Relaxed);
            self.inner.solve(problem, warm, observer)
        }
        // the fits' loosened and capped copies count into the same total, so that a copy
        // that bypassed the cancellation would show
        fn with_stationarity_tolerance_at_least(
            &self,
            tolerance: f64,
        ) -> Option<Box<dyn OcpSolver + '_>> {
            self.copies.fetch_add(1, Ordering::Relaxed);
            Some(Box::new(Counting {
                inner: self.inner.with_stationarity_tolerance_at_least(tolerance)?,
                solves: AtomicUsize::new(0),
                copies: AtomicUsize::new(0),
                total: Some(self.total_counter()),
            }))
        }
        fn with_max_iterations_at_most(
            &self,
            iterations: usize,
        ) -> Option<Box<dyn OcpSolver + '_>> {
            self.copies.fetch_add(1, Ordering::Relaxed);
            Some(Box::new(Counting {
                inner: self.inner.with_max_iterations_at_most(iterations)?,
                solves: AtomicUsize::new(0),
                copies: AtomicUsize::new(0),
                total: Some(self.total_counter()),
            }))
        }
    }
    impl Counting<'_> {
        /// The counter every solve of this solver and its copies adds to.
        fn total_counter(&self) -> &AtomicUsize {
            self.total.unwrap_or(&self.solves)
        }
    }
    struct Cancelling<'a> {
        solver: &'a Counting<'a>,
        cancel: AtomicBool,
        solves_at_cancel: AtomicUsize,
        finished: AtomicUsize,
    }
    impl study::RunObserver for Cancelling<'_> {
        fn iteration(&self, _: &study::FitCase, _: &moirl::irl::IrlIteration) {
            if !self.cancel.swap(true, Ordering::Relaxed) {
                let n = self.solver.solves.load(Ordering::Relaxed);
                self.solves_at_cancel.store(n, Ordering::Relaxed);
            }
        }
        fn finished(&self, _: &study::CaseResult, _: usize, _: usize) {
            self.finished.fetch_add(1, Ordering::Relaxed);
        }
        fn cancelled(&self) -> bool {
            self.cancel.load(Ordering::Relaxed)
        }
    }
    let solver = Counting {
        inner: solver_by_name("ddp").unwrap(),
        solves: AtomicUsize::new(0),
        copies: AtomicUsize::new(0),
        total: None,
    };
    let observer = Cancelling {
        solver: &solver,
        cancel: AtomicBool::new(false),
        solves_at_cancel: AtomicUsize::new(0),
        finished: AtomicUsize::new(0),
    };
    let settings = StudySettings {
        n_windows: Some(4),
        ..Default::default()
    };
    let cases = study::plan(Protocol::Sdpi, &demos, &settings);
    assert_eq!(cases.len(), 2);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let results =
        pool.install(|| study::fit_cases(&cases, &demos, &models, &settings, &solver, &observer));
    assert!(
        observer.cancel.load(Ordering::Relaxed),
        "the fit reported an iteration"
    );
    assert!(results.is_empty(), "{} results", results.len());
    assert_eq!(observer.finished.load(Ordering::Relaxed), 0);
    let at_cancel = observer.solves_at_cancel.load(Ordering::Relaxed);
    assert!(at_cancel > 0);
    assert_eq!(solver.solves.load(Ordering::Relaxed), at_cancel);
    assert!(
        solver.copies.load(Ordering::Relaxed) > 0,
        "the fit solved through copies"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// A recorded trial with only the fields the protocol split reads (subject, posture, trial).
fn labelled(subject: &str, posture: &str, trial: u32) -> moirl::data::Demonstration {
    moirl::data::Demonstration {
        subject: subject.into(),
        posture: posture.into(),
        trial,
        file: format!("{subject}_{posture}_{trial}.csv").into(),
        dt: 0.01,
        q: vec![vec![0.0, 0.5]; 3],
        v: vec![vec![0.0, 0.0]; 3],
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
            offset: 0.02,
            peak_time: 0.01,
            peak_speed: 1.0,
            threshold: 0.05,
        },
        sample_rate_hz: 100.0,
        starts_at_rest: true,
    }
}

#[test]
fn protocol_splits_follow_their_definitions() {
    use std::collections::BTreeSet;
    // 3 subjects × 4 postures × 5 trials, except S2/P3 with only 2 trials and S3 without P4;
    // listed in an interleaved order so that a split cannot rely on the file order
    let mut demos = Vec::new();
    for trial in 1..=5u32 {
        for posture in ["P1", "P2", "P3", "P4"] {
            for subject in ["S3", "S1", "S2"] {
                if (subject, posture) == ("S2", "P3") && trial > 2 {
                    continue;
                }
                if (subject, posture) == ("S3", "P4") {
                    continue;
                }
                demos.push(labelled(subject, posture, trial));
            }
        }
    }
    let group = |i: usize| (demos[i].subject.as_str(), demos[i].posture.as_str());
    let of = |s: &str, p: Option<&str>| -> Vec<usize> {
        (0..demos.len())
            .filter(|&i| demos[i].subject == s && p.is_none_or(|p| demos[i].posture == p))
            .collect()
    };
    let subjects = ["S1", "S2", "S3"];
    let postures_of = |s: &str| -> BTreeSet<&str> {
        of(s, None)
            .into_iter()
            .map(|i| demos[i].posture.as_str())
            .collect()
    };
    let sorted = |v: &[usize]| {
        let mut v = v.to_vec();
        v.sort_unstable();
        v
    };
    let distinct = |v: &[usize]| v.iter().collect::<BTreeSet<_>>().len() == v.len();
    let mut sdpi_first_picks = BTreeSet::new();
    for seed in 0..12 {
        for k in [3, 2] {
            let settings = StudySettings {
                seed,
                sdpd_demonstrations: k,
                ..Default::default()
            };
            // SDPD: one fit per subject × posture, k distinct demonstrations of that group (all
            // of them when it has fewer), predicting exactly the group's trials
            let sdpd = study::plan(Protocol::Sdpd, &demos, &settings);
            let groups: BTreeSet<(&str, &str)> = (0..demos.len()).map(group).collect();
            assert_eq!(
                sdpd.len(),
                groups.len(),
                "one SDPD fit per subject × posture"
            );
            for ((s, p), case) in groups.iter().zip(&sdpd) {
                assert_eq!(case.protocol, Protocol::Sdpd);
                assert_eq!(case.id, format!("sdpd/{s}/{p}"));
                let members = of(s, Some(p));
                assert_eq!(case.training.len(), k.min(members.len()), "{}", case.id);
                assert!(distinct(&case.training), "{}: {:?}", case.id, case.training);
                assert!(
                    case.training.iter().all(|i| members.contains(i)),
                    "{}",
                    case.id
                );
                assert_eq!(sorted(&case.covered), members, "{}", case.id);
            }
            // SDPI: one fit per subject, exactly one demonstration of each of its postures,
            // predicting every trial of the subject
            let sdpi = study::plan(Protocol::Sdpi, &demos, &settings);
            let baseline = study::plan(Protocol::Baseline, &demos, &settings);
            assert_eq!(sdpi.len(), subjects.len(), "one SDPI fit per subject");
            assert_eq!(
                baseline.len(),
                subjects.len(),
                "one baseline fit per subject"
            );
            for ((s, case), base) in subjects.iter().zip(&sdpi).zip(&baseline) {
                assert_eq!(case.id, format!("sdpi/{s}"));
                assert_eq!(case.protocol, Protocol::Sdpi);
                let picked: Vec<&str> = case
                    .training
                    .iter()
                    .map(|&i| {
                        assert_eq!(demos[i].subject, *s, "{}", case.id);
                        demos[i].posture.as_str()
                    })
                    .collect();
                assert_eq!(
                    picked.len(),
                    postures_of(s).len(),
                    "{}: {picked:?}",
                    case.id
                );
                assert_eq!(
                    picked.iter().copied().collect::<BTreeSet<_>>(),
                    postures_of(s),
                    "{}: one demonstration per posture",
                    case.id
                );
                assert_eq!(sorted(&case.covered), of(s, None), "{}", case.id);
                // the baseline learns from the same demonstrations as SDPI
                assert_eq!(base.id, format!("baseline/{s}"));
                assert_eq!(base.protocol, Protocol::Baseline);
                assert_eq!(
                    sorted(&base.training),
                    sorted(&case.training),
                    "seed {seed}: baseline and SDPI of {s} share their demonstrations"
                );
                assert_eq!(sorted(&base.covered), sorted(&case.covered));
            }
            sdpi_first_picks.insert(sdpi[0].training.clone());
            // SIPI: one fit, one demonstration per subject × posture, predicting every trial
            let sipi = study::plan(Protocol::Sipi, &demos, &settings);
            assert_eq!(sipi.len(), 1, "one SIPI fit");
            let case = &sipi[0];
            assert_eq!((case.id.as_str(), case.protocol), ("sipi", Protocol::Sipi));
            let picked: Vec<(&str, &str)> = case.training.iter().map(|&i| group(i)).collect();
            assert_eq!(picked.len(), groups.len(), "{picked:?}");
            assert_eq!(picked.iter().copied().collect::<BTreeSet<_>>(), groups);
            assert_eq!(sorted(&case.covered), (0..demos.len()).collect::<Vec<_>>());
            // the draw is a function of the seed
            assert_eq!(study::plan(Protocol::Sipi, &demos, &settings), sipi);
            assert!(study::plan(Protocol::Fixed, &demos, &settings).is_empty());
        }
    }
    // the demonstrations are drawn at random, not the first of each group
    assert!(sdpi_first_picks.len() > 1, "{sdpi_first_picks:?}");
}

/// A trial's DOC starts at rest when the pipeline segmented the recording, and from the
/// recorded first velocity when the recording is the movement already (`segment = false`);
/// a recorded velocity beyond the model's limit is refused naming the trial.
#[test]
fn a_trial_that_is_the_movement_already_starts_with_its_recorded_velocity() {
    let arm = moirl::dynamics::human_arm::ArmAnthropometrics {
        sex: moirl::dynamics::human_arm::Sex::Male,
        body_mass: 70.0,
        upper_arm: 0.3,
        forearm: 0.27,
        hand: 0.19,
    };
    let model = Arc::new(moirl::dynamics::human_arm::human_arm_model(&arm).unwrap());
    let weights = WeightSchedule::constant(
        moirl::cost::FeatureSet::reaching_study().names(),
        &[0.3, 0.03, 0.4, 0.07, 0.003, 0.2, 0.004],
        1,
    );
    let mut demo = labelled("S1", "P1", 1);
    demo.v[0] = vec![0.2, -0.1];
    let at_rest = study::trial_problem(&demo, model.clone(), weights.clone(), false).unwrap();
    assert_eq!(at_rest.v0, vec![0.0, 0.0]);
    demo.starts_at_rest = false;
    let moving = study::trial_problem(&demo, model.clone(), weights.clone(), false).unwrap();
    assert_eq!(moving.v0, vec![0.2, -0.1]);
    assert_eq!(&moving.initial_state()[2..4], &[0.2, -0.1]);
    assert_ne!(moving.u_init, at_rest.u_init);
    demo.v[0] = vec![1e4, 0.0];
    let e = study::trial_problem(&demo, model, weights, false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("S1") && e.contains("v0[0]"), "{e}");
}
