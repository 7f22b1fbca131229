//! Intent inference benchmark: median target error (cm) and remainder RMSE (deg) per method ×
//! observed fraction, and the latency of a streaming update of the DOC-based estimator, on the
//! shipped simulator's default dataset and on its realistic preset (the conditions of
//! `shared/devset`), or on a given dataset.
//!
//! ```text
//! cargo run --release --example bench_intent                     # both simulated datasets
//! cargo run --release --example bench_intent -- --dataset /work/shared/devset \
//!     --schedule /work/shared/devset/truth/profile.json --max-trials 24
//! ```
//!
//! Without `--dataset` it simulates 3 subjects × 5 postures × 4 trials of each preset (seed 1)
//! into `moirl-out/bench_intent/{default,realistic}` (reused) and infers with the true profile
//! (`truth/profile.json`), `--rest` (the simulated reaches end at rest). Methods as in
//! `moirl infer --weights` (leave-one-out: the prior and `promp` from the subject's other
//! trials, `promp_all` from every other trial). The true target is read only to score.
//! `moirl` and `moirl_prior` complete the reach by the default replanned continuation from the
//! last observed sample ([`moirl::intent::doc::Completion::Replan`]); the `·fit` rows score the
//! same estimates' own DOC solution from the onset ([`moirl::intent::doc::Completion::Fit`]).
//! `--correlation-time S` sets τ_c of the DOC methods' likelihood (default: `IntentSettings`', 0.2 s).
//! `--calibration off|end_posture`: the manifest's arm (the default, as `moirl infer`) or the
//! subject's arm scaled to its other trials' end postures (which reads their targets: with one
//! bar per subject, the inferred trial's own).
//! Streaming: one update per sample from K = 3 to 80 % of every `--stream-trials` trial; the
//! first estimate (a full search) is timed apart.

use moirl::cost::WeightSchedule;
use moirl::data::simulate::{read_truth_index, simulate, SimulateOptions, SimulationConfig};
use moirl::data::{Dataset, Demonstration};
use moirl::intent::doc::{DocInference, IntentPrior, IntentSettings, StreamingEstimator};
use moirl::intent::promp::ProMp;
use moirl::intent::{frame_coordinate, min_jerk, remainder_rmse_deg, Observation, Prediction};
use moirl::ocp::solver_by_name;
use moirl::study::{end_posture_scale, Calibration, StudyTask};
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

type Error = Box<dyn std::error::Error + Send + Sync>;

const METHODS: [&str; 8] = [
    "moirl",
    "moirl_prior",
    "moirl·fit",
    "moirl_prior·fit",
    "prior_mean",
    "min_jerk",
    "promp",
    "promp_all",
];
const FRACTIONS: [f64; 5] = [0.2, 0.4, 0.5, 0.6, 0.8];

/// The median of the finite values ([`moirl::data::signal::finite_median`]).
fn median(v: Vec<f64>) -> f64 {
    moirl::data::signal::finite_median(&v)
}

fn percentile(v: &[f64], p: f64) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v.get(((v.len() as f64 - 1.0) * p).round() as usize)
        .copied()
        .unwrap_or(f64::NAN)
}

fn flag<T: std::str::FromStr>(args: &[String], name: &str, default: T) -> Result<T, Error>
where
    T::Err: std::fmt::Display,
{
    match args.iter().position(|a| a == name) {
        None => Ok(default),
        Some(i) => args
            .get(i + 1)
            .ok_or_else(|| format!("{name} needs a value"))?
            .parse()
            .map_err(|e| format!("{name}: {e}").into()),
    }
}

/// Simulates (or reuses) a dataset of `config` in `dir`.
fn simulated(dir: &Path, config: SimulationConfig) -> Result<PathBuf, Error> {
    if read_truth_index(dir)
        .map(|i| i.config != config)
        .unwrap_or(true)
    {
        let options = SimulateOptions {
            overwrite: true,
            ..SimulateOptions::default()
        };
        simulate(&config, dir, &options, &mut |_, _| {}).map_err(|e| e.to_string())?;
    }
    Ok(dir.to_path_buf())
}

/// Per trial: (method, fraction index, target error cm, remainder RMSE deg); streaming
/// latencies (ms) of (first estimate, later updates) per variant.
struct TrialResult {
    scores: Vec<(&'static str, usize, f64, f64)>,
    stream: Vec<(&'static str, f64, Vec<f64>)>,
}

fn angles(demos: &[&Demonstration]) -> Vec<Vec<Vec<f64>>> {
    demos
        .iter()
        .map(|o| o.q.iter().map(|q| q.to_vec()).collect())
        .collect()
}

/// What every dataset's benchmark shares: trials scored, trials streamed, τ_c (s).
struct Options {
    max_trials: usize,
    stream_trials: usize,
    correlation_time: f64,
    calibration: Calibration,
}

fn bench(
    label: &str,
    data: &Path,
    schedule: &Path,
    rest: bool,
    options: &Options,
) -> Result<(), Error> {
    let (max_trials, stream_trials) = (options.max_trials, options.stream_trials);
    let dataset = Dataset::load(data).map_err(|e| e.to_string())?;
    let demos = dataset.demonstrations().map_err(|e| e.to_string())?;
    let schedule = WeightSchedule::from_file(schedule).map_err(|e| e.to_string())?;
    let mut models = BTreeMap::new();
    for s in &dataset.subjects {
        models.insert(
            s.id.clone(),
            Arc::new(s.model().map_err(|e| e.to_string())?),
        );
    }
    let n = max_trials.min(demos.len()).max(1);
    let chosen: Vec<usize> = (0..n).map(|i| i * demos.len() / n).collect();
    let start = Instant::now();
    let one = |i: usize, do_scores: bool, do_stream: bool| -> Result<TrialResult, Error> {
        let solver = solver_by_name("ddp").map_err(|e| e.to_string())?;
        let d = &demos[i];
        let others: Vec<&Demonstration> = demos
            .iter()
            .enumerate()
            .filter(|(j, o)| *j != i && o.subject == d.subject)
            .map(|(_, o)| o)
            .collect();
        // the arm calibrated from the subject's other trials with --calibration end_posture
        let model = match options.calibration {
            Calibration::EndPosture => {
                let uncalibrated = &models[&d.subject];
                let k = end_posture_scale(uncalibrated, &others, &StudyTask::default())?;
                Arc::new(uncalibrated.scaled(k).map_err(|e| e.to_string())?)
            }
            Calibration::Off => models[&d.subject].clone(),
        };
        let frame = model.frame_id("hand").map_err(|e| e.to_string())?;
        let everyone: Vec<&Demonstration> = demos
            .iter()
            .enumerate()
            .filter(|(j, _)| *j != i)
            .map(|(_, o)| o)
            .collect();
        let t_max = others.iter().map(|o| o.t_d()).max().unwrap_or(2 * d.t_d()) * 3 / 2;
        let promp = ProMp::learn(&angles(&others), 12, 1e-6, 3e-4)?;
        let promp_all = ProMp::learn(&angles(&everyone), 12, 1e-6, 3e-4)?;
        let prior = IntentPrior::from_reaches(
            &others
                .iter()
                .map(|o| frame_coordinate(&model, frame, 0, &o.q[o.t_d()]))
                .collect::<Vec<_>>(),
            &others.iter().map(|o| o.t_d()).collect::<Vec<_>>(),
            0.005,
            3.0,
        )?;
        let full = Observation {
            dt: d.dt,
            q: d.q.iter().map(|q| q.to_vec()).collect(),
            v: d.v.iter().map(|v| v.to_vec()).collect(),
        };
        let settings = |prior: Option<IntentPrior>| IntentSettings {
            target_range: (-10.0, 10.0),
            horizon_range: (3, t_max),
            prior,
            correlation_time: options.correlation_time,
            ..IntentSettings::default()
        };
        let template = || {
            moirl::study::trial_problem(d, model.clone(), schedule.clone(), rest)
                .map_err(|e| e.to_string())
        };
        let mut scores = Vec::new();
        for (fi, &f) in FRACTIONS.iter().enumerate().filter(|_| do_scores) {
            let k = Observation::samples_at_fraction(f, full.len())?;
            let obs = full.prefix(k);
            for m in METHODS.into_iter().filter(|m| !m.ends_with("·fit")) {
                let p: Option<Prediction> = match m {
                    "moirl" | "moirl_prior" => {
                        let pr = (m == "moirl_prior").then(|| prior.clone());
                        let e = DocInference::new(template()?, solver.as_ref(), settings(pr))?
                            .estimate(&obs)
                            .ok();
                        // the same estimate with the fit's own completion (Completion::Fit)
                        let fit_rmse = e.as_ref().map_or(f64::NAN, |e| {
                            let nv = d.q[0].len();
                            let q: Vec<Vec<f64>> = e
                                .trajectory
                                .xs
                                .iter()
                                .map(|x| x.as_slice()[..nv].to_vec())
                                .collect();
                            remainder_rmse_deg(&q, &full.q, k)
                        });
                        let te = e
                            .as_ref()
                            .map_or(f64::NAN, |e| 100.0 * (e.prediction.target - d.target).abs());
                        let fit_name = if m == "moirl" {
                            "moirl·fit"
                        } else {
                            "moirl_prior·fit"
                        };
                        scores.push((fit_name, fi, te, fit_rmse));
                        e.map(|e| e.prediction)
                    }
                    "prior_mean" => Some(Prediction {
                        target: prior.target_mean,
                        target_sigma: prior.target_sd,
                        horizon: prior.horizon_mean.round() as usize,
                        end_time_s: prior.horizon_mean * d.dt,
                        q: Vec::new(),
                        v: Vec::new(),
                    }),
                    "min_jerk" => min_jerk::estimate(&model, frame, 0, &obs, (3, t_max)).ok(),
                    "promp" => promp.estimate(&model, frame, 0, &obs).ok(),
                    _ => promp_all.estimate(&model, frame, 0, &obs).ok(),
                };
                let te = p
                    .as_ref()
                    .map_or(f64::NAN, |p| 100.0 * (p.target - d.target).abs());
                let rr = p.map_or(f64::NAN, |p| {
                    if p.q.is_empty() {
                        f64::NAN
                    } else {
                        remainder_rmse_deg(&p.q, &full.q, k)
                    }
                });
                scores.push((m, fi, te, rr));
            }
        }
        let mut stream = Vec::new();
        if do_stream {
            for (name, pr) in [("moirl", None), ("moirl_prior", Some(prior.clone()))] {
                let mut s = StreamingEstimator::new(DocInference::new(
                    template()?,
                    solver.as_ref(),
                    settings(pr),
                )?);
                let end = Observation::samples_at_fraction(0.8, full.len())?;
                let (mut first, mut updates) = (f64::NAN, Vec::new());
                for k in 1..end {
                    let t0 = Instant::now();
                    let before = s.last().is_none();
                    s.push(&full.q[k], &full.v[k])?;
                    let ms = t0.elapsed().as_secs_f64() * 1e3;
                    if before && s.last().is_some() {
                        first = ms;
                    } else if !before {
                        updates.push(ms);
                    }
                }
                stream.push((name, first, updates));
            }
        }
        Ok(TrialResult { scores, stream })
    };
    let mut results: Vec<TrialResult> = chosen
        .par_iter()
        .map(|&i| one(i, true, false))
        .collect::<Result<_, _>>()?;
    let scored = start.elapsed().as_secs_f64();
    // streaming alone, one trial after the other (latency without a second busy thread)
    let m = stream_trials.min(n);
    for c in 0..m {
        results.push(one(chosen[c * n / m], false, true)?);
    }
    println!(
        "\n## {label}: {} ({n} trials, {scored:.0} s on 2 threads)\n",
        data.display()
    );
    print!("| method |");
    for f in FRACTIONS {
        print!(" {f} |");
    }
    println!(" (median target error cm / remainder RMSE deg)");
    println!("|---|{}", "---|".repeat(FRACTIONS.len()));
    for m in METHODS {
        print!("| {m} |");
        for fi in 0..FRACTIONS.len() {
            let sel = results
                .iter()
                .flat_map(|r| &r.scores)
                .filter(|s| s.0 == m && s.1 == fi);
            let te = median(sel.clone().map(|s| s.2).collect());
            let rr = median(sel.map(|s| s.3).collect());
            if rr.is_finite() {
                print!(" {te:.2} / {rr:.2} |");
            } else {
                print!(" {te:.2} / — |");
            }
        }
        println!();
    }
    for name in ["moirl", "moirl_prior"] {
        let runs: Vec<&(&str, f64, Vec<f64>)> = results
            .iter()
            .flat_map(|r| &r.stream)
            .filter(|s| s.0 == name)
            .collect();
        let first: Vec<f64> = runs.iter().map(|s| s.1).collect();
        let updates: Vec<f64> = runs.iter().flat_map(|s| s.2.iter().copied()).collect();
        if !updates.is_empty() {
            println!(
                "\nstreaming {name} ({} trials, one thread): update median {:.1} ms, 90th percentile {:.1} ms, max {:.1} ms over {} updates; first estimate (full search) median {:.0} ms",
                runs.len(),
                percentile(&updates, 0.5),
                percentile(&updates, 0.9),
                percentile(&updates, 1.0),
                updates.len(),
                median(first)
            );
        }
    }
    Ok(())
}

fn main() -> Result<(), Error> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let options = Options {
        max_trials: flag(&args, "--max-trials", 60)?,
        stream_trials: flag(&args, "--stream-trials", 6)?,
        correlation_time: flag(
            &args,
            "--correlation-time",
            IntentSettings::default().correlation_time,
        )?,
        calibration: flag(&args, "--calibration", Calibration::Off)?,
    };
    if let Some(i) = args.iter().position(|a| a == "--dataset") {
        let data = PathBuf::from(args.get(i + 1).ok_or("--dataset needs a folder")?);
        let schedule: PathBuf = flag(&args, "--schedule", data.join("truth/profile.json"))?;
        let rest = !args.iter().any(|a| a == "--free-end");
        return bench("dataset", &data, &schedule, rest, &options);
    }
    let base = Path::new("moirl-out/bench_intent");
    for (label, config) in [
        ("default", SimulationConfig::default()),
        ("realistic", SimulationConfig::realistic()),
    ] {
        let config = SimulationConfig {
            subjects: 3,
            trials: 4,
            seed: 1,
            ..config
        };
        let dir = simulated(&base.join(label), config)?;
        bench(label, &dir, &dir.join("truth/profile.json"), true, &options)?;
    }
    Ok(())
}
