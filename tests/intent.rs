//! Intent inference on noiseless synthetic reaches made by the DOC itself: the DOC-based
//! estimate recovers the target (< 1 mm) and the duration from half of the movement; the
//! posterior picks the right candidate; the streaming estimator follows sample by sample
//! (latency printed: `cargo test --release --test intent -- --nocapture`); bad input is refused.

mod common;
use common::*;
use moirl::intent::doc::{DocInference, IntentSettings, StreamingEstimator};
use moirl::intent::{IntentError, Observation};
use moirl::ocp::{solver_by_name, OcpProblem, SolveStatus};

const FEATURES: [&str; 3] = ["joint_acceleration", "torque_change", "hand_velocity"];
const WEIGHTS: [f64; 3] = [1.0, 2.0e-4, 1.5];
const Q0: [f64; 2] = [0.0, 0.5];

fn problem(horizon: usize, target: f64) -> OcpProblem {
    let mut p = arm_problem(&Q0, &FEATURES, &[WEIGHTS.to_vec()], horizon, true);
    p.target.values[0] = target;
    p
}

/// The DOC's own reach, as an observation of all its knots.
fn reach(horizon: usize, target: f64) -> Observation {
    let p = problem(horizon, target);
    let sol = solver_by_name("ddp").unwrap().solve(&p, None, &mut |_| {});
    assert_eq!(sol.status, SolveStatus::Converged);
    Observation {
        dt: 0.01,
        q: sol.trajectory.xs.iter().map(|x| vec![x[0], x[1]]).collect(),
        v: sol.trajectory.xs.iter().map(|x| vec![x[2], x[3]]).collect(),
    }
}

fn settings() -> IntentSettings {
    IntentSettings {
        target_range: (0.3, 0.9),
        horizon_range: (10, 48),
        ..IntentSettings::default()
    }
}

#[test]
fn recovers_target_and_duration_from_half_a_noiseless_reach() {
    let solver = solver_by_name("ddp").unwrap();
    for (horizon, target) in [(36, 0.55), (30, 0.62)] {
        let full = reach(horizon, target);
        let obs = full.prefix(horizon / 2 + 1);
        // the template's target value is not the truth: it is overwritten by the search
        let mut inf =
            DocInference::new(problem(horizon, 0.7), solver.as_ref(), settings()).unwrap();
        let t0 = std::time::Instant::now();
        let est = inf.estimate(&obs).unwrap();
        println!(
            "T {horizon} target {target}: est {:.6} ± {:.2e} m, T̂ {}, S {:.2e}, {} solves, {:.0} ms",
            est.prediction.target,
            est.prediction.target_sigma,
            est.prediction.horizon,
            est.misfit,
            est.solves,
            t0.elapsed().as_secs_f64() * 1e3
        );
        assert!(
            (est.prediction.target - target).abs() < 1e-3,
            "{}",
            est.prediction.target
        );
        assert_eq!(est.prediction.horizon, horizon);
        assert!((est.prediction.end_time_s - horizon as f64 * 0.01).abs() < 1e-12);
        assert_eq!(est.prediction.q.len(), horizon + 1);
        let rmse = moirl::intent::remainder_rmse_deg(&est.prediction.q, &full.q, obs.len());
        assert!(rmse < 0.1, "remainder RMSE {rmse} deg");
        // posterior over candidates: the true one dominates
        let post = inf
            .posterior(&obs, &[target - 0.1, target, target + 0.1])
            .unwrap();
        println!("posterior {post:?}");
        assert!(post[1] > 0.99, "{post:?}");
        assert!((post.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }
}

#[test]
fn streaming_updates_follow_the_reach() {
    let solver = solver_by_name("ddp").unwrap();
    let (horizon, target) = (30, 0.6);
    let full = reach(horizon, target);
    let inf = DocInference::new(problem(horizon, 0.45), solver.as_ref(), settings()).unwrap();
    let mut stream = StreamingEstimator::new(inf);
    let mut latencies = Vec::new();
    for k in 1..=20 {
        let t0 = std::time::Instant::now();
        let est = stream.push(&full.q[k], &full.v[k]).unwrap().cloned();
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        if let Some(e) = est {
            if k > 3 {
                latencies.push(ms);
                // an update re-solves the best horizon, and a new one when the window grows:
                // at most two solves (four if a tangent falls back to differences), never a
                // new search
                assert!(
                    e.solves <= 4,
                    "update at K {} took {} solves",
                    k + 1,
                    e.solves
                );
            }
            println!(
                "K {:2}: target {:.5} T̂ {} {:?} {} solves {ms:.1} ms",
                k + 1,
                e.prediction.target,
                e.prediction.horizon,
                e.status,
                e.solves
            );
        }
    }
    latencies.sort_by(f64::total_cmp);
    println!(
        "streaming update latency: median {:.1} ms, max {:.1} ms",
        latencies[latencies.len() / 2],
        latencies[latencies.len() - 1]
    );
    let last = stream.last().unwrap();
    assert!((last.prediction.target - target).abs() < 1e-3);
    assert_eq!(last.prediction.horizon, horizon);
}

#[test]
fn a_prior_from_earlier_reaches_corrects_a_drifting_observation() {
    use moirl::intent::doc::IntentPrior;
    let solver = solver_by_name("ddp").unwrap();
    let (horizon, target) = (36, 0.55);
    let full = reach(horizon, target);
    // a fifth of the reach, with a slow drift of the shoulder angle (1° over the part)
    let mut obs = full.prefix(horizon / 5 + 1);
    let n = obs.len() as f64;
    for (k, q) in obs.q.iter_mut().enumerate() {
        q[0] += (1.0f64).to_radians() * k as f64 / n;
    }
    for v in obs.v.iter_mut().skip(1) {
        v[0] += (1.0f64).to_radians() / (n * 0.01);
    }
    let mut free = DocInference::new(problem(horizon, 0.7), solver.as_ref(), settings()).unwrap();
    let e_free = free.estimate(&obs).unwrap();
    // earlier reaches of the subject ended near the same bar, in 32–40 knots
    let prior =
        IntentPrior::from_reaches(&[0.545, 0.552, 0.556], &[32, 36, 40], 0.005, 3.0).unwrap();
    assert!((prior.target_mean - 0.551).abs() < 1e-12);
    assert!((prior.horizon_sd - 4.0).abs() < 1e-12);
    let prior_sd = prior.target_sd;
    let with = IntentSettings {
        prior: Some(prior),
        ..settings()
    };
    let mut map = DocInference::new(problem(horizon, 0.7), solver.as_ref(), with).unwrap();
    let e_map = map.estimate(&obs).unwrap();
    let (err_free, err_map) = (
        (e_free.prediction.target - target).abs(),
        (e_map.prediction.target - target).abs(),
    );
    println!(
        "drifting fifth of a reach: least squares {:.4} m (T̂ {}), with the prior {:.4} m (T̂ {}, σ {:.4})",
        e_free.prediction.target,
        e_free.prediction.horizon,
        e_map.prediction.target,
        e_map.prediction.horizon,
        e_map.prediction.target_sigma
    );
    assert!(err_map < 0.01, "{err_map}");
    assert!(err_map < err_free, "{err_map} vs {err_free}");
    // the posterior is narrower than the prior
    assert!(e_map.prediction.target_sigma < prior_sd);
    assert!(IntentPrior::from_reaches(&[0.5], &[30], 0.005, 3.0).is_err());
}

#[test]
fn bad_input_is_refused() {
    let solver = solver_by_name("ddp").unwrap();
    assert!(matches!(
        Observation::samples_at_fraction(1.0, 30),
        Err(IntentError::Fraction { .. })
    ));
    assert!(matches!(
        Observation::samples_at_fraction(0.0, 30),
        Err(IntentError::Fraction { .. })
    ));
    assert_eq!(Observation::samples_at_fraction(0.5, 31).unwrap(), 16);
    let out_of_reach = IntentSettings {
        target_range: (5.0, 6.0),
        ..settings()
    };
    let e = DocInference::new(problem(30, 0.6), solver.as_ref(), out_of_reach)
        .err()
        .unwrap();
    assert!(e.to_string().contains("outside the reach"), "{e}");
    let mut inf = DocInference::new(problem(30, 0.6), solver.as_ref(), settings()).unwrap();
    let full = reach(30, 0.6);
    let e = inf.estimate(&full.prefix(2)).err().unwrap();
    assert!(
        matches!(
            e,
            IntentError::TooShort {
                samples: 2,
                needed: 3
            }
        ),
        "{e}"
    );
    let mut wrong_start = full.prefix(10);
    wrong_start.q[0][0] += 0.1;
    assert!(inf.estimate(&wrong_start).is_err());
    let mut nan = full.prefix(10);
    nan.v[4][1] = f64::NAN;
    assert!(matches!(
        inf.estimate(&nan),
        Err(IntentError::Observation { .. })
    ));
}

#[test]
fn min_jerk_recovers_the_end_of_a_minimum_jerk_hand_path() {
    use moirl::intent::{frame_point, min_jerk};
    let p = problem(30, 0.6);
    let model = p.dynamics.model();
    let frame = p.target.frame_id;
    let p0 = frame_point(model, frame, &Q0);
    let pf = frame_point(model, frame, &[0.7, 0.9]);
    let t = 34;
    let mut q = vec![Q0.to_vec()];
    for k in 1..=t {
        let s = min_jerk::profile(k as f64 / t as f64);
        let goal = [0, 1, 2].map(|c| p0[c] + (pf[c] - p0[c]) * s);
        let next = min_jerk::inverse_kinematics(model, frame, &goal, q.last().unwrap());
        q.push(next);
    }
    let v = min_jerk::central_velocities(&q, 0.01, &[]);
    let obs = Observation {
        dt: 0.01,
        q: q[..18].to_vec(),
        v: v[..18].to_vec(),
    };
    let est = min_jerk::estimate(model, frame, 0, &obs, (10, 60)).unwrap();
    println!(
        "min-jerk: target {:.6} (true {:.6}), T̂ {}",
        est.target, pf[0], est.horizon
    );
    assert!((est.target - pf[0]).abs() < 1e-6);
    assert_eq!(est.horizon, t);
    assert!(moirl::intent::remainder_rmse_deg(&est.q, &q, 18) < 1e-3);
}

#[test]
fn promp_conditioned_on_the_start_predicts_the_end() {
    use moirl::intent::{frame_coordinate, min_jerk::profile, promp::ProMp};
    let p = problem(30, 0.6);
    let model = p.dynamics.model();
    let family = |a: f64, t: usize| -> Vec<Vec<f64>> {
        (0..=t)
            .map(|k| {
                let s = profile(k as f64 / t as f64);
                vec![Q0[0] + a * s, Q0[1] + (0.8 - 0.5 * a) * s]
            })
            .collect()
    };
    let demos: Vec<Vec<Vec<f64>>> = (0..8)
        .map(|i| family(0.3 + 0.08 * i as f64, 28 + i))
        .collect();
    let promp = ProMp::learn(&demos, 12, 1e-6, 1e-6).unwrap();
    let truth = family(0.5, 31);
    let v = moirl::intent::min_jerk::central_velocities(&truth, 0.01, &[]);
    let obs = Observation {
        dt: 0.01,
        q: truth[..16].to_vec(),
        v: v[..16].to_vec(),
    };
    let est = promp.estimate(model, p.target.frame_id, 0, &obs).unwrap();
    let want = frame_coordinate(model, p.target.frame_id, 0, truth.last().unwrap());
    println!(
        "ProMP: target {:.5} (true {want:.5}), T̂ {}",
        est.target, est.horizon
    );
    assert!((est.target - want).abs() < 0.01, "{} vs {want}", est.target);
    assert!((est.horizon as i64 - 31).abs() <= 2, "{}", est.horizon);
    assert!(ProMp::learn(&demos[..1], 12, 1e-6, 1e-6).is_err());
}

/// A three-window schedule (so that the continuation's per-knot weights must come from the
/// right windows of the full horizon).
fn windowed_problem(horizon: usize, target: f64) -> OcpProblem {
    let rows = vec![
        WEIGHTS.to_vec(),
        vec![0.2, 1.0e-3, 3.0],
        vec![2.0, 5.0e-5, 0.5],
    ];
    let mut p = arm_problem(&Q0, &FEATURES, &rows, horizon, true);
    p.target.values[0] = target;
    p
}

#[test]
fn the_replanned_completion_is_the_fits_tail_on_it_and_starts_at_the_observed_state_off_it() {
    use moirl::intent::doc::Completion;
    use moirl::intent::frame_coordinate;
    let solver = solver_by_name("ddp").unwrap();
    let (horizon, target) = (36, 0.58);
    let p = windowed_problem(horizon, target);
    let sol = solver.solve(&p, None, &mut |_| {});
    assert_eq!(sol.status, SolveStatus::Converged);
    let full = Observation {
        dt: 0.01,
        q: sol.trajectory.xs.iter().map(|x| vec![x[0], x[1]]).collect(),
        v: sol.trajectory.xs.iter().map(|x| vec![x[2], x[3]]).collect(),
    };
    let with = |completion| IntentSettings {
        completion,
        ..settings()
    };
    let estimate = |obs: &Observation, completion| {
        DocInference::new(
            windowed_problem(horizon, 0.7),
            solver.as_ref(),
            with(completion),
        )
        .unwrap()
        .estimate(obs)
        .unwrap()
    };
    // on the DOC's own reach the continuation from knot K−1 is the fit's tail (Bellman)
    let obs = full.prefix(horizon / 2 + 1);
    let k = obs.len() - 1;
    let fit = estimate(&obs, Completion::Fit);
    let replan = estimate(&obs, Completion::Replan);
    assert_eq!(fit.prediction.horizon, replan.prediction.horizon);
    assert_eq!(replan.prediction.q.len(), replan.prediction.horizon + 1);
    assert_eq!(replan.solves, fit.solves + 1, "one more solve");
    let gap = fit
        .prediction
        .q
        .iter()
        .zip(&replan.prediction.q)
        .flat_map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs()))
        .fold(0.0, f64::max);
    println!("continuation vs fit's tail: {gap:.1e} rad");
    // observed: 1.7e-7 rad (the solves' stationarity tolerance)
    assert!(
        gap < 1e-5,
        "continuation differs from the fit's tail by {gap} rad"
    );
    // off the fit (the shoulder 1.5° off over the observed part): the continuation starts at
    // the last observed state and still ends at the estimated target, at rest
    let mut off = obs.clone();
    for q in off.q.iter_mut().skip(1) {
        q[0] += 1.5f64.to_radians();
    }
    let fit = estimate(&off, Completion::Fit);
    let replan = estimate(&off, Completion::Replan);
    let pr = &replan.prediction;
    assert_eq!(pr.q[k], off.q[k]);
    assert_eq!(pr.v[k], off.v[k]);
    let start_gap = (fit.prediction.q[k][0] - off.q[k][0]).abs();
    assert!(
        start_gap > 1e-3,
        "the fit passes the offset sample ({start_gap} rad)"
    );
    let model = p.dynamics.model();
    let end = frame_coordinate(
        model,
        p.target.frame_id,
        p.target.axes[0],
        &pr.q[pr.horizon],
    );
    assert!(
        (end - pr.target).abs() < 1e-6,
        "ends at {end}, target {}",
        pr.target
    );
    assert!(
        pr.v[pr.horizon].iter().all(|v| v.abs() < 1e-6),
        "{:?}",
        pr.v[pr.horizon]
    );
    // and it is closer to the (offset) recording's remainder just after the cut than the fit's
    let shifted: Vec<Vec<f64>> = full
        .q
        .iter()
        .map(|q| vec![q[0] + 1.5f64.to_radians(), q[1]])
        .collect();
    let near =
        |q: &[Vec<f64>]| moirl::intent::remainder_rmse_deg(&q[..k + 4], &shifted[..k + 4], k);
    assert!(
        near(&pr.q) < near(&fit.prediction.q),
        "replan {} vs fit {} deg",
        near(&pr.q),
        near(&fit.prediction.q)
    );
}
