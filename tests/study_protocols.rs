//! The protocols on a small simulated dataset with a known schedule: MO-IRL's held-out RMSE is
//! at most 1.3× the RMSE of the true weights' own predictions (the oracle) and strictly below
//! that of the initial weights; SDPI and SIPI fits add one sample per posture.

use moirl::cost::WeightSchedule;
use moirl::data::simulate::{
    default_postures, read_truth_index, simulate, SimulateOptions, SimulationConfig,
};
use moirl::data::Dataset;
use moirl::ocp::solver_by_name;
use moirl::study::{self, Protocol, StudySettings};
use std::collections::BTreeMap;
use std::sync::Arc;

#[test]
fn moirl_beats_the_initial_weights_and_nears_the_oracle_on_held_out_trials() {
    let dir = std::env::temp_dir().join(format!("moirl-study-{}", std::process::id()));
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
        "held-out RMSE (deg): learned {learned:.3}, oracle {oracle:.3}, initial {initial:.3}"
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
    // the default (robust) MO-IRL first chooses N_w with one of the two demonstrations held
    // out: its selection fit starts with one solve; the fit on both then starts at N_w = 1 with
    // one solve per posture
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

#[test]
fn protocol_results_do_not_depend_on_the_thread_count() {
    let dir = std::env::temp_dir().join(format!("moirl-study-threads-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    let config = SimulationConfig {
        subjects: 2,
        postures: default_postures().into_iter().take(2).collect(),
        trials: 2,
        seed: 21,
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
    std::fs::remove_dir_all(&dir).ok();
}
