//! `moirl infer`: intent inference on every trial (of a run: its held-out ones) cut at given
//! fractions of its duration, by the DOC-based inference with the learned cost
//! ([`moirl::intent::doc`]) and the minimum-jerk and ProMP baselines; `intent.csv`,
//! `intent.md` and `figures/` in `--out`. The true target and duration come from the manifest
//! and serve only to score the estimates.
//!
//! Methods (the `method` column):
//! - `moirl`: the DOC-based least-squares fit, no prior;
//! - `moirl_prior`: the DOC-based MAP estimate with the Gaussian prior over target and duration
//!   of the subject's training trials (their end points — the hand's x at their last sample,
//!   forward kinematics of the subject's model — and their durations);
//! - `prior_mean`: that prior's mean alone (no completion): what the training trials say
//!   before the movement is seen, to read the DOC's contribution against;
//! - `min_jerk`: the minimum-jerk hand path fitted to the observed part;
//! - `promp`: a ProMP learned from the subject's training trials;
//! - `promp_all`: a ProMP learned from every training trial of the run (all subjects).
//!
//! The training trials: with `--run`, those of the protocol's fits (of the trial's subject for
//! `moirl_prior`, `prior_mean` and `promp`); with `--weights`, every other trial of the dataset
//! (leave-one-out; of the same subject likewise). `--calibration end_posture` scales the
//! subject's arm to its training trials (`moirl::study::calibration`) as `moirl learn` does a
//! fit's; it is off by default because it reads the training trials' targets, which on a
//! one-bar-per-subject dataset are the inferred trial's own.

use super::CliResult;
use clap::Args;
use moirl::cost::WeightSchedule;
use moirl::data::Demonstration;
use moirl::intent::doc::{Completion, DocInference, IntentPrior, IntentSettings};
use moirl::intent::promp::ProMp;
use moirl::intent::{frame_coordinate, min_jerk, remainder_rmse_deg, Observation, Prediction};
use moirl::ocp::{solver_by_name, OcpSolver};
use moirl::output::{check_output_dir, write_atomically};
use moirl::plot::{self, CurveSeries, JointTrace};
use moirl::study;
use rayon::prelude::*;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `moirl infer`.
#[derive(Args, Clone, Debug)]
pub struct InferArgs {
    /// The dataset folder (with manifest.toml).
    #[arg(long)]
    pub(crate) dataset: PathBuf,
    /// A run folder of `moirl learn` on this dataset: each held-out trial of a fit of
    /// --protocol is inferred with that fit's schedule (ProMP learns from its training trials).
    #[arg(long, required_unless_present = "weights", conflicts_with = "weights")]
    pub(crate) run: Option<PathBuf>,
    /// One weight schedule file (JSON or TOML `{features, windows}`) for every trial (ProMP
    /// learns from the subject's other trials).
    #[arg(long)]
    pub(crate) weights: Option<PathBuf>,
    /// The run's protocol whose fits are used (sdpd, sdpi, sipi, baseline).
    #[arg(long, default_value = "sipi")]
    pub(crate) protocol: String,
    /// Observed fractions of each trial's duration, each in (0, 1).
    #[arg(long, value_delimiter = ',', default_value = "0.2,0.4,0.6,0.8")]
    pub(crate) fractions: Vec<f64>,
    /// Methods: moirl, moirl_prior, prior_mean, min_jerk, promp, promp_all (module doc).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "moirl,moirl_prior,prior_mean,min_jerk,promp,promp_all"
    )]
    pub(crate) methods: Vec<String>,
    /// Require v_T = 0 in every DOC. With --run, the run's own choice is used (this flag
    /// on a run learned without it is an error).
    #[arg(long)]
    pub(crate) rest: bool,
    /// ddp or sqp.
    #[arg(long, default_value = "ddp")]
    pub(crate) solver: String,
    /// off (the default: the manifest's segment lengths) or end_posture (the subject's arm
    /// scaled by the factor that puts its training trials' end postures on their targets,
    /// `study::calibration`; with --run, the arm the trial's fit learned on: its factor, or
    /// the manifest's arm for a run learned without calibration). The calibration reads the
    /// training trials' targets: where a subject reaches one target in every trial that is
    /// the answer inference is asked for (the prior's mean lands on it), so it is not the
    /// default here.
    #[arg(long, default_value = "off", value_parser = parse_calibration)]
    pub(crate) calibration: study::Calibration,
    /// The DOC methods' completion: `replan` (the optimal continuation from the last observed
    /// sample) or `fit` (the fitted reach from the onset).
    #[arg(long, default_value = "replan", value_parser = parse_completion)]
    pub(crate) completion: Completion,
    /// τ_c (s), the DOC methods' residual correlation time: the observed part counts as
    /// nv·max(1, span/τ_c) independent residuals (`intent::doc` module doc).
    #[arg(long, default_value_t = IntentSettings::default().correlation_time)]
    pub(crate) correlation_time: f64,
    /// Output folder: intent.csv, intent.md, figures/. It must not exist, be empty or hold an
    /// earlier inference (see --force).
    #[arg(long)]
    pub(crate) out: PathBuf,
    /// At most this many trials, evenly spaced over the (held-out) trials in dataset order.
    #[arg(long)]
    pub(crate) max_trials: Option<usize>,
    /// Trials drawn with their completions in figures/ (the first of as many subject ×
    /// posture groups).
    #[arg(long, default_value_t = 3)]
    pub(crate) figure_trials: usize,
    /// Write into a non-empty --out.
    #[arg(long)]
    pub(crate) force: bool,
    /// No report.html in --out (the demo writes the run's own page instead).
    #[arg(skip)]
    pub(crate) no_report: bool,
}

/// `--calibration`: `end_posture` or `off`.
fn parse_calibration(s: &str) -> Result<study::Calibration, String> {
    s.parse()
}

/// `--completion`: `replan` or `fit`.
fn parse_completion(s: &str) -> Result<Completion, String> {
    match s {
        "replan" => Ok(Completion::Replan),
        "fit" => Ok(Completion::Fit),
        _ => Err(format!("'{s}': expected replan or fit")),
    }
}

/// The file that marks an output folder of `moirl infer`.
pub const INTENT_FILE: &str = "intent.csv";

/// The protocols whose fits `--run` can infer with (each fit has training trials; the oracle
/// has none).
const PROTOCOLS: [&str; 4] = ["sdpd", "sdpi", "sipi", "baseline"];

/// The DOC setting a run learned with, which its inference follows.
struct Learned {
    rest: bool,
}

const METHODS: [&str; 6] = [
    "moirl",
    "moirl_prior",
    "prior_mean",
    "min_jerk",
    "promp",
    "promp_all",
];

/// Floors of the prior's deviations: target (m) and duration (knots).
const PRIOR_FLOORS: (f64, f64) = (0.005, 3.0);

/// One trial to infer: its schedule (None: why not), the subject's training trials (prior,
/// `promp`) and every training trial (`promp_all`).
struct Job {
    demo: usize,
    schedule: Result<WeightSchedule, String>,
    training: Vec<usize>,
    all_training: Vec<usize>,
    /// With `--run`: the factor the trial's fit calibrated the subject's arm by (1 for a fit
    /// learned on the manifest's arm); None with `--weights` (fitted to the training trials).
    arm_scale: Option<f64>,
}

/// Predicted joint angles of one trial for its figure: (method, fraction, observed samples K,
/// q per knot).
type Completions = Vec<(&'static str, f64, usize, Vec<Vec<f64>>)>;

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

/// Runs `moirl infer` and prints intent.md.
pub fn run(args: InferArgs) -> CliResult {
    let md = execute(&args)?;
    print!("{md}");
    Ok(())
}

/// Runs the inference of `args` and writes intent.csv, intent.md and figures/; returns the
/// markdown of intent.md.
pub(crate) fn execute(args: &InferArgs) -> Result<String, Box<dyn std::error::Error>> {
    for (i, &f) in args.fractions.iter().enumerate() {
        Observation::samples_at_fraction(f, 3).map_err(|e| format!("--fractions: {e}"))?;
        if args.fractions[..i].contains(&f) {
            return Err(format!("--fractions: {f} is given twice").into());
        }
    }
    if !PROTOCOLS.contains(&args.protocol.as_str()) {
        return Err(format!(
            "--protocol: '{}' is not one of {} (the protocols whose fits have training trials)",
            args.protocol,
            PROTOCOLS.join(", ")
        )
        .into());
    }
    if !(args.correlation_time.is_finite() && args.correlation_time >= 0.0) {
        return Err(format!(
            "--correlation-time: {} s is not a non-negative time",
            args.correlation_time
        )
        .into());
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
    if args.max_trials == Some(0) {
        return Err("--max-trials: must be at least 1".into());
    }
    check_output_dir(&args.out, INTENT_FILE, "infer", args.force)?;
    let solver = solver_by_name(&args.solver).map_err(|e| format!("--solver: {e}"))?;
    let (demos, models) = super::learn::load(&args.dataset)?;
    let (mut jobs, learned) = plan(args, &demos)?;
    // the DOC the run learned with: its --rest (a contradicting flag is an error)
    let mut args = args.clone();
    if let Some(learned) = learned {
        let run_dir = args
            .run
            .as_ref()
            .map_or(String::new(), |d| d.display().to_string());
        if args.rest && !learned.rest {
            return Err(format!(
                "--rest: the run {run_dir} was learned without --rest (v_T free): infer with its DOC (drop --rest)"
            )
            .into());
        }
        if learned.rest && !args.rest {
            eprintln!("infer: the run {run_dir} was learned with --rest: inferring with v_T = 0");
            args.rest = true;
        }
    }
    let args = &args;
    if let Some(n) = args.max_trials.filter(|&n| n < jobs.len()) {
        let total = jobs.len();
        let keep: Vec<usize> = (0..n).map(|i| i * total / n).collect();
        jobs = keep.into_iter().map(|i| jobs[i].clone()).collect();
    }
    // the trials drawn: the first of each of the first `figure_trials` subject × posture groups
    let mut drawn: Vec<usize> = Vec::new();
    for (i, job) in jobs.iter().enumerate() {
        let d = &demos[job.demo];
        if drawn.len() < args.figure_trials
            && !drawn.iter().any(|&j| {
                let o = &demos[jobs[j].demo];
                o.subject == d.subject && o.posture == d.posture
            })
        {
            drawn.push(i);
        }
    }
    eprintln!(
        "infer: {} trials × {} fractions × {} methods",
        jobs.len(),
        args.fractions.len(),
        methods.len()
    );
    let results: Vec<(Vec<Row>, Completions)> = jobs
        .par_iter()
        .map(|job| infer_trial(job, &demos, &models, args, &methods, solver.as_ref()))
        .collect();
    let mut rows: Vec<Row> = Vec::new();
    let mut figures: Vec<(usize, Completions)> = Vec::new();
    let mut completions = String::from("subject,posture,trial,fraction,method,observed,knot,t_s");
    for j in 0..demos.first().map_or(0, |d| d.n_joints()) {
        completions.push_str(&format!(",q{}", j + 1));
    }
    completions.push('\n');
    for (i, (r, c)) in results.into_iter().enumerate() {
        rows.extend(r);
        push_completions(&mut completions, &demos[jobs[i].demo], &c);
        if drawn.contains(&i) {
            figures.push((jobs[i].demo, c));
        }
    }
    rows.sort_by(|a, b| {
        (&a.subject, &a.posture, a.trial)
            .cmp(&(&b.subject, &b.posture, b.trial))
            .then(a.fraction.total_cmp(&b.fraction))
            .then(method_rank(a.method).cmp(&method_rank(b.method)))
    });
    std::fs::create_dir_all(&args.out).map_err(|e| format!("{}: {e}", args.out.display()))?;
    if args.out.join(INTENT_FILE).is_file() {
        // an earlier inference's folder (not a folder written into with --force)
        remove_earlier_outputs(&args.out)?;
    }
    let csv = to_csv(&rows);
    let md = summary(&rows, &methods, args);
    draw_figures(
        &args.out.join("figures"),
        &rows,
        &methods,
        args,
        &demos,
        &figures,
    )?;
    write_atomically(&args.out.join("intent.md"), md.as_bytes())?;
    write_atomically(
        &args.out.join(moirl::report::COMPLETIONS_FILE),
        completions.as_bytes(),
    )?;
    write_atomically(&args.out.join(INTENT_FILE), csv.as_bytes())?;
    if let (Some(run_dir), false) = (&args.run, args.no_report) {
        // the run's page with this inference, in the inference's folder
        let report = study::results::load_run(run_dir)
            .map_err(|e| e.to_string())
            .and_then(|run| {
                super::report::write_run_report(
                    run_dir,
                    &run,
                    Some(&args.dataset),
                    Some(&args.out),
                    Some(&args.out.join(moirl::report::REPORT_FILE)),
                )
                .map_err(|e| e.to_string())
            });
        match report {
            Ok((path, _)) => eprintln!("infer: wrote {}", path.display()),
            Err(e) => eprintln!("warning: no {}: {e}", moirl::report::REPORT_FILE),
        }
    }
    Ok(md)
}

/// Removes what an earlier inference into `out` wrote that this one may not write again: its
/// report page (written only with `--run`) and its figures (`figures/intent_*`: another trial
/// selection draws other trials), so that nothing in `out` describes another inference.
fn remove_earlier_outputs(out: &std::path::Path) -> Result<(), String> {
    let remove = |path: &std::path::Path| match std::fs::remove_file(path) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(format!("{}: {e}", path.display())),
    };
    remove(&out.join(moirl::report::REPORT_FILE))?;
    let figures = out.join("figures");
    if let Ok(entries) = std::fs::read_dir(&figures) {
        for e in entries.filter_map(|e| e.ok()) {
            if e.file_name().to_string_lossy().starts_with("intent_") {
                remove(&e.path())?;
            }
        }
    }
    Ok(())
}

/// Appends the completions of one trial to `completions.csv`: per (method, fraction) the
/// predicted knots from the cut (the last observed sample) on, rad.
fn push_completions(out: &mut String, d: &Demonstration, completions: &Completions) {
    for (m, f, k, q) in completions {
        let cut = k.saturating_sub(1);
        for (knot, qk) in q.iter().enumerate().skip(cut) {
            out.push_str(&format!(
                "{},{},{},{f},{m},{k},{knot},{:.4}",
                d.subject,
                d.posture,
                d.trial,
                knot as f64 * d.dt
            ));
            for v in qk {
                out.push_str(&format!(",{v:.6}"));
            }
            out.push('\n');
        }
    }
}

fn method_rank(m: &str) -> usize {
    METHODS.iter().position(|k| *k == m).unwrap_or(usize::MAX)
}

/// The trials to infer, their schedules and training trials.
fn plan(
    args: &InferArgs,
    demos: &[Demonstration],
) -> Result<(Vec<Job>, Option<Learned>), Box<dyn std::error::Error>> {
    if let Some(path) = &args.weights {
        let file = path.display().to_string();
        let raw = WeightSchedule::from_file(path).map_err(|e| format!("{file}: {e}"))?;
        // the columns by feature name, in the reaching study's order (the DOC's)
        let schedule = study::schedule_in_order(
            raw,
            &moirl::cost::FeatureSet::reaching_study().names(),
            &file,
        )?;
        let jobs = (0..demos.len())
            .map(|i| Job {
                demo: i,
                schedule: Ok(schedule.clone()),
                training: (0..demos.len())
                    .filter(|&j| j != i && demos[j].subject == demos[i].subject)
                    .collect(),
                all_training: (0..demos.len()).filter(|&j| j != i).collect(),
                arm_scale: None,
            })
            .collect();
        return Ok((jobs, None));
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
    let digest = study::results::dataset_digest(demos);
    if digest != run.manifest.dataset_digest {
        return Err(format!(
            "{}: dataset_digest {} but the dataset {} gives {digest}: the same trial ids with other recordings or arms (give the run's dataset)",
            dir.join(study::results::RUN_FILE).display(),
            run.manifest.dataset_digest,
            args.dataset.display()
        )
        .into());
    }
    // a run whose fits of this protocol are not all finished (another shard's, or cut off)
    // would leave the trials of the missing fits out of every median
    let unfinished: Vec<String> = run
        .manifest
        .cases
        .iter()
        .filter(|c| c.protocol.name() == args.protocol)
        .filter(|c| !run.cases.iter().any(|r| r.outcome.case.id == c.id))
        .map(|c| c.id.clone())
        .collect();
    if !unfinished.is_empty() {
        return Err(format!(
            "{}: {} fit(s) of protocol '{}' have no result ({}): finish the run (or merge its shards) first",
            dir.display(),
            unfinished.len(),
            args.protocol,
            unfinished.join(", ")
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
    // every training trial of the protocol's fits
    let mut all_training: Vec<usize> = cases
        .iter()
        .flat_map(|c| c.outcome.case.training.iter().copied())
        .collect();
    all_training.sort_unstable();
    all_training.dedup();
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
                training: all_training
                    .iter()
                    .copied()
                    .filter(|&j| demos[j].subject == demos[i].subject)
                    .collect(),
                all_training: all_training.clone(),
                // a fit without a factor learned on the manifest's arm
                arm_scale: Some(
                    c.outcome
                        .arm_scales
                        .get(&demos[i].subject)
                        .copied()
                        .unwrap_or(1.0),
                ),
            });
        }
    }
    jobs.sort_by_key(|j| j.demo);
    let learned = Learned {
        rest: run.manifest.settings.rest,
    };
    Ok((jobs, Some(learned)))
}

impl Clone for Job {
    fn clone(&self) -> Self {
        Job {
            demo: self.demo,
            schedule: self.schedule.clone(),
            training: self.training.clone(),
            all_training: self.all_training.clone(),
            arm_scale: self.arm_scale,
        }
    }
}

/// Joint angles of demonstrations, per knot.
fn angles(demos: &[Demonstration], which: &[usize]) -> Vec<Vec<Vec<f64>>> {
    which
        .iter()
        .map(|&j| demos[j].q.iter().map(|q| q.to_vec()).collect())
        .collect()
}

/// Every fraction × method of one trial, and the predicted angles of every completion.
fn infer_trial(
    job: &Job,
    demos: &[Demonstration],
    models: &super::learn::SubjectModels,
    args: &InferArgs,
    methods: &[&'static str],
    solver: &dyn OcpSolver,
) -> (Vec<Row>, Completions) {
    let d = &demos[job.demo];
    let full = Observation {
        dt: d.dt,
        q: d.q.iter().map(|q| q.to_vec()).collect(),
        v: d.v.iter().map(|v| v.to_vec()).collect(),
    };
    // the longest training reach of the subject (else of every training trial) bounds the
    // durations searched; never this trial's own, which inference is asked for
    let longest = |which: &[usize]| which.iter().map(|&j| demos[j].t_d()).max();
    let t_max = longest(&job.training)
        .or_else(|| longest(&job.all_training))
        .map(|t| (3 * t).div_ceil(2));
    let t_max = t_max.unwrap_or(0);
    // the trial's own target when the manifest gives one, else its subject's (scoring only)
    let target_true =
        study::trial_target(d, &study::StudyTask::default()).map_or(f64::NAN, |t| t[0]);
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
        target_true,
        end_time_est_s: p.map_or(f64::NAN, |p| p.end_time_s),
        end_time_true_s: d.t_d() as f64 * d.dt,
        remainder_rmse_deg: p.map_or(f64::NAN, |p| {
            if p.q.is_empty() {
                f64::NAN
            } else {
                remainder_rmse_deg(&p.q, &full.q, k)
            }
        }),
        latency_ms: ms,
        status,
    };
    let mut rows = Vec::new();
    let mut completions = Vec::new();
    let fail_all = |rows: &mut Vec<Row>, why: String| {
        for &f in &args.fractions {
            for &m in methods {
                rows.push(row(f, m, None, 0, f64::NAN, why.clone()));
            }
        }
    };
    if t_max == 0 {
        fail_all(
            &mut rows,
            "no training trial to bound the reach's duration".into(),
        );
        return (rows, completions);
    }
    let Some(model) = models.get(&d.subject).cloned() else {
        fail_all(&mut rows, "no model for the subject".into());
        return (rows, completions);
    };
    // the arm calibrated from the training trials (their targets are known; this trial's is not)
    let model = if args.calibration == study::Calibration::EndPosture && !job.training.is_empty() {
        // a run's fit: the arm it learned on; otherwise fitted to the training trials
        let training: Vec<&Demonstration> = job.training.iter().map(|&j| &demos[j]).collect();
        let k = match job.arm_scale {
            Some(k) => Ok(k),
            None => study::end_posture_scale(&model, &training, &study::StudyTask::default()),
        };
        match k.and_then(|k| model.scaled(k).map_err(|e| e.to_string())) {
            Ok(m) => std::sync::Arc::new(m),
            Err(e) => {
                fail_all(&mut rows, e);
                return (rows, completions);
            }
        }
    } else {
        model
    };
    let frame = match model.frame_id("hand") {
        Ok(f) => f,
        Err(e) => {
            fail_all(&mut rows, e.to_string());
            return (rows, completions);
        }
    };
    // the template: its target value and horizon are overwritten by every candidate solve
    let template =
        |s: &WeightSchedule| study::trial_problem(d, model.clone(), s.clone(), args.rest);
    let promp = ProMp::learn(&angles(demos, &job.training), 12, 1e-6, 3e-4);
    let promp_all = ProMp::learn(&angles(demos, &job.all_training), 12, 1e-6, 3e-4);
    // the prior of the subject's training reaches: end points (forward kinematics of their
    // last sample) and durations; never the manifest's target
    let prior = IntentPrior::from_reaches(
        &job.training
            .iter()
            .map(|&j| frame_coordinate(&model, frame, 0, &demos[j].q[demos[j].t_d()]))
            .collect::<Vec<_>>(),
        &job.training
            .iter()
            .map(|&j| demos[j].t_d())
            .collect::<Vec<_>>(),
        PRIOR_FLOORS.0,
        PRIOR_FLOORS.1,
    )
    .map_err(|e| e.to_string());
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
            let doc = |prior: Option<IntentPrior>| {
                job.schedule.clone().and_then(|s| {
                    let problem = template(&s).map_err(|e| e.to_string())?;
                    let settings = IntentSettings {
                        target_range: (-10.0, 10.0),
                        horizon_range: (3, t_max),
                        prior,
                        completion: args.completion,
                        correlation_time: args.correlation_time,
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
                })
            };
            let ok = |p: Prediction| (p, "ok".to_string());
            let result: Result<(Prediction, String), String> = match m {
                "moirl" => doc(None),
                "moirl_prior" => prior.clone().and_then(|p| doc(Some(p))),
                "prior_mean" => prior.clone().map(|p| {
                    let horizon = p.horizon_mean.round().max(0.0) as usize;
                    (
                        Prediction {
                            target: p.target_mean,
                            target_sigma: p.target_sd,
                            horizon,
                            end_time_s: p.horizon_mean * d.dt,
                            q: Vec::new(),
                            v: Vec::new(),
                        },
                        "ok (no completion)".into(),
                    )
                }),
                "min_jerk" => min_jerk::estimate(&model, frame, 0, &obs, (3, t_max))
                    .map(ok)
                    .map_err(|e| e.to_string()),
                "promp" | "promp_all" => {
                    let p = if m == "promp" { &promp } else { &promp_all };
                    p.as_ref()
                        .map_err(|e| e.to_string())
                        .and_then(|p| {
                            p.estimate(&model, frame, 0, &obs)
                                .map_err(|e| e.to_string())
                        })
                        .map(ok)
                }
                _ => Err(format!("unknown method {m}")),
            };
            let ms = t0.elapsed().as_secs_f64() * 1e3;
            rows.push(match result {
                Ok((p, status)) => {
                    if !p.q.is_empty() {
                        completions.push((m, fraction, k, p.q.clone()));
                    }
                    row(fraction, m, Some(&p), k, ms, status)
                }
                Err(e) => row(fraction, m, None, k, ms, e),
            });
        }
    }
    (rows, completions)
}

/// figures/intent_error (median target error per method against the fraction) and
/// figures/intent_<subject>_<posture>_<trial> (recording and completions).
fn draw_figures(
    dir: &std::path::Path,
    rows: &[Row],
    methods: &[&'static str],
    args: &InferArgs,
    demos: &[Demonstration],
    trials: &[(usize, Completions)],
) -> Result<(), Box<dyn std::error::Error>> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut fractions = args.fractions.clone();
    fractions.sort_by(f64::total_cmp);
    fractions.dedup();
    let series: Vec<CurveSeries> = methods
        .iter()
        .map(|&m| CurveSeries {
            name: m.to_string(),
            points: fractions
                .iter()
                .map(|&f| {
                    let e = median(
                        rows.iter()
                            .filter(|r| r.method == m && r.fraction == f)
                            .map(|r| 100.0 * (r.target_est - r.target_true).abs())
                            .collect(),
                    );
                    (f, e)
                })
                .collect(),
        })
        .collect();
    plot::curve_figure(
        &dir.join("intent_error"),
        "Intent inference: median target error",
        "observed fraction of the movement",
        "median target error (cm)",
        &series,
    )?;
    // the DOC-based method drawn at every fraction, the baselines at the middle one
    let doc = ["moirl_prior", "moirl"]
        .into_iter()
        .find(|m| methods.contains(m));
    let middle = fractions.get(fractions.len() / 2).copied();
    let deg = |q: &[f64]| [q[0].to_degrees(), q[1].to_degrees()];
    for (demo, completions) in trials {
        let d = &demos[*demo];
        let mut traces = vec![JointTrace {
            name: "recorded".into(),
            dt: d.dt,
            q_deg: d.q.iter().map(|q| deg(q)).collect(),
        }];
        for (m, f, k, q) in completions {
            let show = Some(*m) == doc || (Some(*f) == middle && !m.starts_with("moirl"));
            if !show {
                continue;
            }
            // the completion from the cut (the recording is the observed part)
            let cut = k.saturating_sub(1);
            traces.push(JointTrace {
                name: format!("{m} @ {f}"),
                dt: d.dt,
                q_deg: q
                    .iter()
                    .enumerate()
                    .map(|(i, q)| if i < cut { [f64::NAN; 2] } else { deg(q) })
                    .collect(),
            });
        }
        plot::joint_figure(
            &dir.join(format!("intent_{}_{}_{}", d.subject, d.posture, d.trial)),
            &format!(
                "Intent inference {}: recording and completions from each cut",
                d.id()
            ),
            &traces,
        )?;
    }
    Ok(())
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

/// The median of the finite values ([`moirl::data::signal::finite_median`]).
fn median(v: Vec<f64>) -> f64 {
    moirl::data::signal::finite_median(&v)
}

/// `x ≤ limit`, false when either is NaN.
fn at_most(x: f64, limit: f64) -> bool {
    matches!(
        x.partial_cmp(&limit),
        Some(std::cmp::Ordering::Less | std::cmp::Ordering::Equal)
    )
}

fn summary(rows: &[Row], methods: &[&'static str], args: &InferArgs) -> String {
    let source = match (&args.run, &args.weights) {
        (Some(r), _) => format!("run {} (protocol {})", r.display(), args.protocol),
        (_, Some(w)) => format!("weights {}", w.display()),
        _ => String::new(),
    };
    let trials: std::collections::BTreeSet<(&str, &str, u32)> = rows
        .iter()
        .map(|r| (r.subject.as_str(), r.posture.as_str(), r.trial))
        .collect();
    let mut s = format!(
        "# Intent inference\n\nDataset {}, {source}{}, {} trials. Medians over the trials; a failed estimate is counted in `failed` and left out of the medians. \
         `moirl`: the DOC-based least-squares fit (no prior); `moirl_prior`: its MAP estimate with the prior over target and duration from the subject's training trials; \
         their completion: {}; \
         `prior_mean`: that prior's mean alone (no completion); `min_jerk`: minimum-jerk hand path; `promp`: ProMP of the subject's training trials; \
         `promp_all`: ProMP of every training trial (all subjects). The true target is read only to score.\n\n",
        args.dataset.display(),
        if args.rest { ", rest at T" } else { "" },
        trials.len(),
        match args.completion {
            Completion::Replan => "the optimal continuation from the last observed sample",
            Completion::Fit => "the fitted reach from the onset",
        }
    );
    s.push_str("| method | fraction | target error (cm) | end-time error (s) | remainder RMSE (deg) | latency (ms) | failed |\n|---|---|---|---|---|---|---|\n");
    // the medians of a method at a fraction over the trials it estimated
    let cell = |m: &str, f: f64| -> (f64, f64) {
        let sel: Vec<&Row> = rows
            .iter()
            .filter(|r| r.method == m && r.fraction == f)
            .collect();
        (
            median(
                sel.iter()
                    .map(|r| 100.0 * (r.target_est - r.target_true).abs())
                    .collect(),
            ),
            median(sel.iter().map(|r| r.remainder_rmse_deg).collect()),
        )
    };
    // for the verdicts: the medians over every trial, a failed estimate counted as the worst
    // (so two methods are compared on the same trials, and failing does not help)
    let verdict_cell = |m: &str, f: f64| -> (f64, f64) {
        let worst = |v: f64| if v.is_finite() { v } else { f64::INFINITY };
        let sel: Vec<&Row> = rows
            .iter()
            .filter(|r| r.method == m && r.fraction == f)
            .collect();
        (
            moirl::data::signal::median(
                &sel.iter()
                    .map(|r| worst(100.0 * (r.target_est - r.target_true).abs()))
                    .collect::<Vec<_>>(),
            ),
            moirl::data::signal::median(
                &sel.iter()
                    .map(|r| worst(r.remainder_rmse_deg))
                    .collect::<Vec<_>>(),
            ),
        )
    };
    for &m in methods {
        for &f in &args.fractions {
            let sel: Vec<&Row> = rows
                .iter()
                .filter(|r| r.method == m && r.fraction == f)
                .collect();
            let failed = sel.iter().filter(|r| !r.target_est.is_finite()).count();
            let (te, rr) = cell(m, f);
            let de = median(
                sel.iter()
                    .map(|r| (r.end_time_est_s - r.end_time_true_s).abs())
                    .collect(),
            );
            let lt = median(sel.iter().map(|r| r.latency_ms).collect());
            let show = |x: f64, p: usize| {
                if x.is_finite() {
                    format!("{x:.p$}")
                } else {
                    "—".into()
                }
            };
            s.push_str(&format!(
                "| {m} | {f} | {} | {} | {} | {} | {failed}/{} |\n",
                show(te, 2),
                show(de, 3),
                show(rr, 2),
                show(lt, 1),
                sel.len()
            ));
        }
    }
    // the targets, stated per DOC-based method and fraction
    let baselines: Vec<&str> = ["min_jerk", "promp", "promp_all"]
        .into_iter()
        .filter(|b| methods.contains(b))
        .collect();
    for doc in ["moirl", "moirl_prior"]
        .into_iter()
        .filter(|m| methods.contains(m))
    {
        if baselines.is_empty() {
            break;
        }
        s.push_str(&format!("\n**{doc} against the baselines** (median target error ≤ 2 cm, ≤ half of min_jerk's, at most the ProMPs'; remainder RMSE below every baseline; the medians over every trial, a failed estimate counted as the worst):\n\n"));
        for &f in &args.fractions {
            let (te, rr) = verdict_cell(doc, f);
            let mut fails = Vec::new();
            if !at_most(te, 2.0) {
                fails.push(format!("target error {te:.2} cm > 2 cm"));
            }
            for &b in &baselines {
                let (bt, br) = verdict_cell(b, f);
                let limit = if b == "min_jerk" { 0.5 * bt } else { bt };
                if !at_most(te, limit) {
                    fails.push(format!(
                        "target error {te:.2} cm not {} {b}'s {bt:.2}",
                        if b == "min_jerk" {
                            "≤ half of"
                        } else {
                            "at most"
                        }
                    ));
                }
                if !matches!(rr.partial_cmp(&br), Some(std::cmp::Ordering::Less)) {
                    fails.push(format!("remainder RMSE {rr:.2}° not below {b}'s {br:.2}°"));
                }
            }
            if fails.is_empty() {
                s.push_str(&format!("- fraction {f}: met\n"));
            } else {
                s.push_str(&format!("- fraction {f}: NOT met — {}\n", fails.join("; ")));
            }
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    /// `moirl infer`'s arguments as the command line gives them.
    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        infer: InferArgs,
    }

    fn row(trial: u32, method: &'static str, target_error: f64, remainder: f64) -> Row {
        Row {
            subject: "S01".into(),
            posture: "P1".into(),
            trial,
            fraction: 0.5,
            method,
            target_est: 0.6 + target_error,
            target_true: 0.6,
            end_time_est_s: 0.7,
            end_time_true_s: 0.7,
            remainder_rmse_deg: remainder,
            latency_ms: 1.0,
            status: String::new(),
        }
    }

    /// The verdict compares the medians over every trial, a failed estimate counted as the
    /// worst: a DOC method that failed on the trials where it would have lost is not "met".
    #[test]
    fn a_failed_estimate_counts_as_the_worst_in_the_verdict() {
        let args = Cli::parse_from([
            "infer",
            "--dataset",
            "d",
            "--weights",
            "w.json",
            "--out",
            "o",
            "--fractions",
            "0.5",
        ])
        .infer;
        let methods = ["moirl", "min_jerk"];
        let mut rows = vec![
            // moirl: 0.5 cm on trial 1, failed on trials 2 and 3
            row(1, "moirl", 0.005, 1.0),
            row(2, "moirl", f64::NAN, f64::NAN),
            row(3, "moirl", f64::NAN, f64::NAN),
            // min_jerk: 5 cm everywhere
            row(1, "min_jerk", 0.05, 3.0),
            row(2, "min_jerk", 0.05, 3.0),
            row(3, "min_jerk", 0.05, 3.0),
        ];
        rows[1].target_est = f64::NAN;
        rows[2].target_est = f64::NAN;
        let md = summary(&rows, &methods, &args);
        // the table's medians are over the estimates made (moirl's 0.50 cm, 2 of 3 failed) ...
        assert!(md.contains("| moirl | 0.5 | 0.50 |"), "{md}");
        assert!(md.contains("| 2/3 |"), "{md}");
        // ... but the verdict's over every trial: moirl's median is a failure's
        assert!(md.contains("- fraction 0.5: NOT met"), "{md}");
        assert!(md.contains("target error inf cm > 2 cm"), "{md}");
        // with every estimate made it is met
        let made: Vec<Row> = (1..=3)
            .map(|t| row(t, "moirl", 0.005, 1.0))
            .chain((1..=3).map(|t| row(t, "min_jerk", 0.05, 3.0)))
            .collect();
        assert!(summary(&made, &methods, &args).contains("- fraction 0.5: met"));
    }
}
