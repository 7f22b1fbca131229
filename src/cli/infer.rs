//! `moirl infer`: intent inference on every trial (of a run: its held-out ones) cut at given
//! fractions of its duration, by the DOC-based inference with the learned cost
//! ([`moirl::intent::doc`]) and the minimum-jerk and ProMP baselines; `intent.csv` and
//! `intent.md` in `--out`. The true target and duration come from the manifest and serve only
//! to score the estimates.

use super::CliResult;
use clap::Args;
use moirl::cost::WeightSchedule;
use moirl::data::Demonstration;
use moirl::intent::doc::{DocInference, IntentSettings};
use moirl::intent::promp::ProMp;
use moirl::intent::{min_jerk, remainder_rmse_deg, Observation, Prediction};
use moirl::ocp::{solver_by_name, OcpSolver};
use moirl::output::{check_output_dir, write_atomically};
use moirl::study;
use rayon::prelude::*;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `moirl infer`.
#[derive(Args, Debug)]
pub struct InferArgs {
    /// The dataset folder (with manifest.toml).
    #[arg(long)]
    dataset: PathBuf,
    /// A run folder of `moirl learn` on this dataset: each held-out trial of a fit of
    /// --protocol is inferred with that fit's schedule (ProMP learns from its training trials).
    #[arg(long, required_unless_present = "weights", conflicts_with = "weights")]
    run: Option<PathBuf>,
    /// One weight schedule file (JSON or TOML `{features, windows}`) for every trial (ProMP
    /// learns from the subject's other trials).
    #[arg(long)]
    weights: Option<PathBuf>,
    /// The run's protocol whose fits are used (sdpd, sdpi, sipi, baseline).
    #[arg(long, default_value = "sipi")]
    protocol: String,
    /// Observed fractions of each trial's duration, each in (0, 1).
    #[arg(long, value_delimiter = ',', default_value = "0.2,0.4,0.6,0.8")]
    fractions: Vec<f64>,
    /// Methods: moirl (the DOC-based inference), min_jerk, promp.
    #[arg(long, value_delimiter = ',', default_value = "moirl,min_jerk,promp")]
    methods: Vec<String>,
    /// Require v_T = 0 in every DOC.
    #[arg(long)]
    rest: bool,
    /// ddp or sqp.
    #[arg(long, default_value = "ddp")]
    solver: String,
    /// Output folder: intent.csv, intent.md. It must not exist, be empty or hold an earlier
    /// inference (see --force).
    #[arg(long)]
    out: PathBuf,
    /// Write into a non-empty --out.
    #[arg(long)]
    force: bool,
}

/// The file that marks an output folder of `moirl infer`.
pub const INTENT_FILE: &str = "intent.csv";

const METHODS: [&str; 3] = ["moirl", "min_jerk", "promp"];

/// One trial to infer: its schedule (None: why not) and the trials ProMP learns from.
struct Job {
    demo: usize,
    schedule: Result<WeightSchedule, String>,
    training: Vec<usize>,
}

/// One row of intent.csv.
struct Row {
    subject: String,
    posture: String,
    trial: u32,
    fraction: f64,
    method: &'static str,
    target_est: f64,
    target_true: f64,
    end_time_est_s: f64,
    end_time_true_s: f64,
    remainder_rmse_deg: f64,
    latency_ms: f64,
    status: String,
}

/// Runs `moirl infer`.
pub fn run(args: InferArgs) -> CliResult {
    for &f in &args.fractions {
        Observation::samples_at_fraction(f, 3).map_err(|e| format!("--fractions: {e}"))?;
    }
    let mut methods: Vec<&'static str> = Vec::new();
    for m in &args.methods {
        let known = METHODS
            .iter()
            .find(|k| **k == m.as_str())
            .ok_or_else(|| format!("--methods: '{m}' is not one of {}", METHODS.join(", ")))?;
        if !methods.contains(known) {
            methods.push(known);
        }
    }
    check_output_dir(&args.out, INTENT_FILE, "infer", args.force)?;
    let solver = solver_by_name(&args.solver).map_err(|e| format!("--solver: {e}"))?;
    let (demos, models) = super::learn::load(&args.dataset)?;
    let jobs = plan(&args, &demos)?;
    eprintln!(
        "infer: {} trials × {} fractions × {} methods",
        jobs.len(),
        args.fractions.len(),
        methods.len()
    );
    let mut rows: Vec<Row> = jobs
        .par_iter()
        .flat_map_iter(|job| infer_trial(job, &demos, &models, &args, &methods, solver.as_ref()))
        .collect();
    rows.sort_by(|a, b| {
        (&a.subject, &a.posture, a.trial)
            .cmp(&(&b.subject, &b.posture, b.trial))
            .then(a.fraction.total_cmp(&b.fraction))
            .then(method_rank(a.method).cmp(&method_rank(b.method)))
    });
    std::fs::create_dir_all(&args.out).map_err(|e| format!("{}: {e}", args.out.display()))?;
    let csv = to_csv(&rows);
    let md = summary(&rows, &methods, &args);
    write_atomically(&args.out.join("intent.md"), md.as_bytes())?;
    write_atomically(&args.out.join(INTENT_FILE), csv.as_bytes())?;
    print!("{md}");
    Ok(())
}

fn method_rank(m: &str) -> usize {
    METHODS.iter().position(|k| *k == m).unwrap_or(usize::MAX)
}

/// The trials to infer and their schedules.
fn plan(args: &InferArgs, demos: &[Demonstration]) -> Result<Vec<Job>, Box<dyn std::error::Error>> {
    if let Some(path) = &args.weights {
        let schedule =
            WeightSchedule::from_file(path).map_err(|e| format!("{}: {e}", path.display()))?;
        return Ok((0..demos.len())
            .map(|i| Job {
                demo: i,
                schedule: Ok(schedule.clone()),
                training: (0..demos.len())
                    .filter(|&j| j != i && demos[j].subject == demos[i].subject)
                    .collect(),
            })
            .collect());
    }
    let dir = args.run.as_ref().ok_or("give --run or --weights")?;
    let run = study::results::load_run(dir)?;
    let ids: Vec<String> = demos.iter().map(|d| d.id()).collect();
    if ids != run.manifest.trials {
        return Err(format!(
            "{}: the run was made on other trials than those of {} (give the run's dataset)",
            dir.display(),
            args.dataset.display()
        )
        .into());
    }
    let cases: Vec<_> = run
        .cases
        .iter()
        .filter(|c| c.outcome.case.protocol.name() == args.protocol)
        .collect();
    if cases.is_empty() {
        let have: std::collections::BTreeSet<&str> = run
            .cases
            .iter()
            .map(|c| c.outcome.case.protocol.name())
            .collect();
        return Err(format!(
            "{}: no finished fit of protocol '{}' (the run has: {})",
            dir.display(),
            args.protocol,
            have.into_iter().collect::<Vec<_>>().join(", ")
        )
        .into());
    }
    let mut jobs = Vec::new();
    for c in cases {
        let case = &c.outcome.case;
        let schedule = c.outcome.schedule.clone().ok_or_else(|| {
            format!(
                "fit {} failed: {}",
                case.id,
                c.outcome.error.as_deref().unwrap_or("no schedule")
            )
        });
        for &i in case.covered.iter().filter(|i| !case.training.contains(i)) {
            jobs.push(Job {
                demo: i,
                schedule: schedule.clone(),
                training: case.training.clone(),
            });
        }
    }
    Ok(jobs)
}

/// Every fraction × method of one trial.
fn infer_trial(
    job: &Job,
    demos: &[Demonstration],
    models: &super::learn::SubjectModels,
    args: &InferArgs,
    methods: &[&'static str],
    solver: &dyn OcpSolver,
) -> Vec<Row> {
    let d = &demos[job.demo];
    let full = Observation {
        dt: d.dt,
        q: d.q.iter().map(|q| q.to_vec()).collect(),
        v: d.v.iter().map(|v| v.to_vec()).collect(),
    };
    let t_max = job
        .training
        .iter()
        .map(|&j| demos[j].t_d())
        .max()
        .map_or(3 * d.t_d(), |t| (3 * t).div_ceil(2));
    let row = |fraction: f64,
               method: &'static str,
               p: Option<&Prediction>,
               k: usize,
               ms: f64,
               status: String| Row {
        subject: d.subject.clone(),
        posture: d.posture.clone(),
        trial: d.trial,
        fraction,
        method,
        target_est: p.map_or(f64::NAN, |p| p.target),
        target_true: d.target,
        end_time_est_s: p.map_or(f64::NAN, |p| p.end_time_s),
        end_time_true_s: d.t_d() as f64 * d.dt,
        remainder_rmse_deg: p.map_or(f64::NAN, |p| remainder_rmse_deg(&p.q, &full.q, k)),
        latency_ms: ms,
        status,
    };
    let mut rows = Vec::new();
    let model = match models.get(&d.subject) {
        Some(m) => m.clone(),
        None => {
            for &f in &args.fractions {
                for &m in methods {
                    rows.push(row(
                        f,
                        m,
                        None,
                        0,
                        f64::NAN,
                        "no model for the subject".into(),
                    ));
                }
            }
            return rows;
        }
    };
    // the template: its target value and horizon are overwritten by every candidate solve
    let template =
        |s: &WeightSchedule| study::trial_problem(d, model.clone(), s.clone(), args.rest);
    let promp = ProMp::learn(
        &job.training
            .iter()
            .map(|&j| demos[j].q.iter().map(|q| q.to_vec()).collect())
            .collect::<Vec<_>>(),
        12,
        1e-6,
        3e-4,
    );
    let frame = match model.frame_id("hand") {
        Ok(f) => f,
        Err(e) => {
            for &f in &args.fractions {
                for &m in methods {
                    rows.push(row(f, m, None, 0, f64::NAN, e.to_string()));
                }
            }
            return rows;
        }
    };
    for &fraction in &args.fractions {
        let k = match Observation::samples_at_fraction(fraction, full.len()) {
            Ok(k) => k,
            Err(e) => {
                for &m in methods {
                    rows.push(row(fraction, m, None, 0, f64::NAN, e.to_string()));
                }
                continue;
            }
        };
        let obs = full.prefix(k);
        for &m in methods {
            let t0 = Instant::now();
            let result: Result<(Prediction, String), String> = match m {
                "moirl" => job.schedule.clone().and_then(|s| {
                    let problem = template(&s).map_err(|e| e.to_string())?;
                    let settings = IntentSettings {
                        target_range: (-10.0, 10.0),
                        horizon_range: (3, t_max),
                        ..IntentSettings::default()
                    };
                    let mut inf =
                        DocInference::new(problem, solver, settings).map_err(|e| e.to_string())?;
                    let est = inf.estimate(&obs).map_err(|e| e.to_string())?;
                    let status = serde_json::to_value(est.status)
                        .ok()
                        .and_then(|v| v.as_str().map(str::to_string))
                        .unwrap_or_default();
                    Ok((est.prediction, status))
                }),
                "min_jerk" => min_jerk::estimate(&model, frame, 0, &obs, (3, t_max))
                    .map(|p| (p, "ok".into()))
                    .map_err(|e| e.to_string()),
                _ => promp
                    .as_ref()
                    .map_err(|e| e.to_string())
                    .and_then(|p| {
                        p.estimate(&model, frame, 0, &obs)
                            .map_err(|e| e.to_string())
                    })
                    .map(|p| (p, "ok".into())),
            };
            let ms = t0.elapsed().as_secs_f64() * 1e3;
            rows.push(match result {
                Ok((p, status)) => row(fraction, m, Some(&p), k, ms, status),
                Err(e) => row(fraction, m, None, k, ms, e),
            });
        }
    }
    rows
}

fn num(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.6}")
    } else {
        String::new()
    }
}

fn to_csv(rows: &[Row]) -> String {
    let mut s = String::from("subject,posture,trial,fraction,method,target_est,target_true,target_error,end_time_est_s,end_time_true_s,remainder_rmse_deg,latency_ms,status\n");
    for r in rows {
        let status = r.status.replace(['"', '\n'], "'");
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},\"{status}\"\n",
            r.subject,
            r.posture,
            r.trial,
            r.fraction,
            r.method,
            num(r.target_est),
            num(r.target_true),
            num((r.target_est - r.target_true).abs()),
            num(r.end_time_est_s),
            num(r.end_time_true_s),
            num(r.remainder_rmse_deg),
            num(r.latency_ms),
        ));
    }
    s
}

fn median(mut v: Vec<f64>) -> f64 {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn summary(rows: &[Row], methods: &[&'static str], args: &InferArgs) -> String {
    let source = match (&args.run, &args.weights) {
        (Some(r), _) => format!("run {} (protocol {})", r.display(), args.protocol),
        (_, Some(w)) => format!("weights {}", w.display()),
        _ => String::new(),
    };
    let mut s = format!(
        "# Intent inference\n\nDataset {}, {source}{}. Medians over the trials; a failed estimate is counted in `failed` and left out of the medians.\n\n",
        args.dataset.display(),
        if args.rest { ", rest at T" } else { "" }
    );
    s.push_str("| method | fraction | target error (cm) | end-time error (s) | remainder RMSE (deg) | latency (ms) | failed |\n|---|---|---|---|---|---|---|\n");
    for &m in methods {
        for &f in &args.fractions {
            let sel: Vec<&Row> = rows
                .iter()
                .filter(|r| r.method == m && r.fraction == f)
                .collect();
            let failed = sel.iter().filter(|r| !r.target_est.is_finite()).count();
            let te = median(
                sel.iter()
                    .map(|r| 100.0 * (r.target_est - r.target_true).abs())
                    .collect(),
            );
            let de = median(
                sel.iter()
                    .map(|r| (r.end_time_est_s - r.end_time_true_s).abs())
                    .collect(),
            );
            let rr = median(sel.iter().map(|r| r.remainder_rmse_deg).collect());
            let lt = median(sel.iter().map(|r| r.latency_ms).collect());
            s.push_str(&format!(
                "| {m} | {f} | {te:.2} | {de:.3} | {rr:.2} | {lt:.1} | {failed}/{} |\n",
                sel.len()
            ));
        }
    }
    s
}
