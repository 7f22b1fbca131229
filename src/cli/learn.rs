//! `moirl learn` and `moirl evaluate`: protocols over a dataset, and a fixed schedule applied to
//! every trial.
//!
//! `learn` writes a run folder ([`moirl::study::results`]): `run.json`, `recordings.json`, one
//! `cases/<id>.json` per finished fit (so an interrupted run resumes, and `--shard i/n` runs a
//! part), then, once every case has a result, `rmse.csv`, `weights.json`, `history.json`,
//! `summary.md` (and `compare.md`, `curves.csv` with SDPI and the baseline) and `figures/`.
//! Every file is written atomically.

use super::progress::{Progress, RunControl};
use super::CliResult;
use clap::Args;
use moirl::cost::WeightSchedule;
use moirl::data::{Anthropometrics, Dataset, Demonstration, TrialKind};
use moirl::dynamics::Model;
use moirl::irl::{
    BilevelSettings, GradientIrlSettings, IrlIteration, MoIrlSettings, PartitionSamples,
};
use moirl::output::write_atomically;
use moirl::study::{
    self, Algorithm, CaseResult, FitCase, LoadedRun, Protocol, Recordings, RunDir, RunManifest,
    RunObserver, Shard, StudyConfig, StudySettings, TrialError,
};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Arguments of `moirl learn`.
#[derive(Args, Debug)]
pub struct LearnArgs {
    /// The dataset folder (with manifest.toml).
    #[arg(long)]
    pub dataset: PathBuf,
    /// Protocols, comma-separated: sdpd, sdpi, sipi, baseline.
    #[arg(long, value_delimiter = ',', required = true)]
    pub protocol: Vec<String>,
    /// A study file (study.toml: model, task, features, windows, solver, algorithm); default:
    /// the reaching study. The flags below override its values.
    #[arg(long)]
    pub study: Option<PathBuf>,
    /// gradient (the default: exact-gradient IRL shrunk toward the fixed-weight fit, its
    /// strength chosen on held-out demonstrations), moirl (MO-IRL; `--variant literal` for the
    /// study's algorithm) or bilevel (the baseline is always bilevel with N_w = 1); default: the
    /// study file's, else gradient.
    #[arg(long)]
    pub algorithm: Option<String>,
    /// ddp or sqp; default: the study file's, else ddp.
    #[arg(long)]
    pub solver: Option<String>,
    /// Output folder: run.json, recordings.json, cases/, the tables and figures/.
    #[arg(long)]
    pub out: PathBuf,
    /// Also fit the fixed-weight subject-dependent bilevel baseline (= adding `baseline` to
    /// --protocol).
    #[arg(long)]
    pub baseline: bool,
    /// Number of weight windows N_w (default ⌊min T_d / 2⌋).
    #[arg(long)]
    pub windows: Option<usize>,
    /// Require v_T = 0 in every DOC (default: only the hand's x is constrained).
    #[arg(long)]
    pub rest: bool,
    /// MO-IRL partition sums over every sample instead of each problem's own.
    #[arg(long)]
    pub all_samples: bool,
    /// MO-IRL variant: `robust` (default: coarse-to-fine windows from the best fixed-weight
    /// fit, a fallback step when the MO-IRL step is rejected, N_w chosen on held-out training
    /// demonstrations) or `literal` (the study's algorithm: one stage at N_w, the first failed
    /// line search ends the fit).
    #[arg(long)]
    pub variant: Option<String>,
    /// Smoothness prior λ across neighbouring windows' scaled weights, of MO-IRL or gradient
    /// IRL (default 0; gradient IRL's validated prior has its own smoothness term).
    #[arg(long)]
    pub smoothness: Option<f64>,
    /// end_posture (the default: each fit scales every subject's arm by the factor that puts
    /// its training demonstrations' end postures on the target) or off (the manifest's segment
    /// lengths as they are); default: the study file's `[model] calibration`, else end_posture.
    #[arg(long)]
    pub calibration: Option<String>,
    /// Seed of the random choice of training demonstrations.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Run only shard i of n of the planned cases (1-based, round robin), e.g. for a Slurm
    /// job array `--shard $SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT`; combine with
    /// `moirl merge`.
    #[arg(long)]
    pub shard: Option<Shard>,
    /// Discard an earlier run in --out instead of resuming it.
    #[arg(long)]
    pub force: bool,
    #[command(flatten)]
    pub control: RunControl,
}

/// Arguments of `moirl evaluate`.
#[derive(Args, Debug)]
pub struct EvaluateArgs {
    /// The dataset folder (with manifest.toml).
    #[arg(long)]
    dataset: PathBuf,
    /// A weights.json of `moirl learn` (choose its fit with --fit when it holds several) or one
    /// schedule `{"features": [...], "windows": [[...], ...]}`.
    #[arg(long)]
    weights: PathBuf,
    /// The fit of a weights.json to apply, by id (e.g. sdpi/S01); needed when it holds several.
    #[arg(long)]
    fit: Option<String>,
    /// A study file (model, task, features, solver); default: the reaching study.
    #[arg(long)]
    study: Option<PathBuf>,
    /// ddp or sqp; default: the study file's, else ddp.
    #[arg(long)]
    solver: Option<String>,
    /// Output folder: evaluation.json, rmse.csv, predictions.json, predictions.csv, summary.md.
    /// It must not exist, be empty or hold an earlier evaluation (see --force).
    #[arg(long)]
    out: PathBuf,
    /// Require v_T = 0 in every DOC.
    #[arg(long)]
    rest: bool,
    /// end_posture (the default: every subject's arm scaled by the factor that puts all its
    /// recordings' end postures on the target, as the oracle of `moirl learn`) or off; default:
    /// the study file's `[model] calibration`, else end_posture.
    #[arg(long)]
    calibration: Option<String>,
    /// Write into a non-empty --out that is not an evaluation (a run of `moirl learn` in it is
    /// discarded first: its run files, tables and figures, nothing else).
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    control: RunControl,
}

/// The file that marks an output folder of `moirl evaluate` and describes the evaluation.
pub const EVALUATION_FILE: &str = "evaluation.json";

/// Largest distance (m) between a subject's target and the median final fingertip x of its
/// recorded reaches before `load` warns that they disagree.
pub const END_POINT_TOLERANCE: f64 = 0.05;

/// The arm calibration of a study command: `--calibration` (`flag`), else the study file's
/// `[model] calibration`, else [`study::Calibration::EndPosture`] for the human arm and
/// [`study::Calibration::Off`] for a URDF model (which is never scaled; asking for it is an
/// error).
pub fn calibration_choice(
    flag: Option<&str>,
    study: &StudyConfig,
) -> Result<study::Calibration, String> {
    let urdf = !matches!(study.task.model, study::StudyModel::HumanArm);
    match flag {
        Some(name) => {
            let c: study::Calibration = name.parse().map_err(|e| format!("--calibration: {e}"))?;
            if urdf && c != study::Calibration::Off {
                return Err(format!(
                    "--calibration {name}: the study's model is a URDF, used as it is; only the human arm built from the manifest is calibrated"
                ));
            }
            Ok(c)
        }
        None => Ok(study.calibration.unwrap_or(if urdf {
            study::Calibration::Off
        } else {
            study::Calibration::EndPosture
        })),
    }
}

/// The arm model of each subject, by subject id.
pub type SubjectModels = BTreeMap<String, Arc<Model>>;

/// Demonstrations of a dataset and the arm model of each subject. A dataset without trials is
/// an error naming its manifest; a subject without trials, and a subject whose recorded reaches
/// end away from its target (the median final fingertip x of its demonstrations more than
/// [`END_POINT_TOLERANCE`] from `target`), get a warning on stderr.
pub fn load(dir: &Path) -> Result<(Vec<Demonstration>, SubjectModels), Box<dyn std::error::Error>> {
    load_for(dir, &StudyConfig::default())
}

/// [`load`] for a study: every subject's model is the study's URDF when it names one (else
/// the subject's arm), checked against the study's frame and features and against the
/// demonstrations' joints; every trial's target is checked against the task's axes
/// ([`study::check_targets`]). Errors name the study file and key, or the dataset's manifest.
pub fn load_for(
    dir: &Path,
    config: &StudyConfig,
) -> Result<(Vec<Demonstration>, SubjectModels), Box<dyn std::error::Error>> {
    let task = &config.task;
    let label = config.label();
    // a URDF study builds no arm from the manifest: its subjects need no anthropometrics
    let needs = match task.model {
        moirl::study::StudyModel::HumanArm => Anthropometrics::Required,
        _ => Anthropometrics::Optional,
    };
    let dataset = Dataset::load_for(dir, needs)?;
    let manifest = dir.join(moirl::data::dataset::MANIFEST_FILE);
    if dataset.trials.is_empty() {
        return Err(format!(
            "{}: the dataset has no trials ({} subjects, no [[trials]] entry): nothing to learn from or predict",
            manifest.display(),
            dataset.subjects.len()
        )
        .into());
    }
    for s in &dataset.subjects {
        if !dataset.trials.iter().any(|t| t.entry.subject == s.id) {
            eprintln!(
                "warning: {}: subject '{}' has no trials",
                manifest.display(),
                s.id
            );
        }
    }
    let demos = dataset.demonstrations()?;
    study::check_targets(&demos, task).map_err(|e| format!("{}: {e}", manifest.display()))?;
    let one_axis_x = task.axes == [0];
    for s in dataset.subjects.iter().filter(|_| one_axis_x) {
        let mut ends: Vec<f64> = demos
            .iter()
            .filter(|d| d.subject == s.id)
            .map(|d| d.final_hand_x())
            .collect();
        if ends.is_empty() {
            continue;
        }
        ends.sort_by(f64::total_cmp);
        let median = ends[ends.len() / 2];
        if (median - s.target).abs() > END_POINT_TOLERANCE {
            eprintln!(
                "warning: {}: subject '{}': its {} reaches end with the fingertip at x = {median:.3} m (median), {:.3} m from its target {:.3} m (more than {END_POINT_TOLERANCE} m): is the subject's target (or the arm's lengths) right?",
                manifest.display(),
                s.id,
                ends.len(),
                (median - s.target).abs(),
                s.target
            );
        }
    }
    let urdf = task
        .urdf_model()
        .map_err(|e| format!("{label}model.urdf: {e}"))?
        .map(Arc::new);
    let mut models = BTreeMap::new();
    for s in &dataset.subjects {
        let model = match &urdf {
            Some(m) => m.clone(),
            None => Arc::new(s.model()?),
        };
        task.check_model(&model)
            .map_err(|e| format!("{label}{e} (subject {})", s.id))?;
        models.insert(s.id.clone(), model);
    }
    // every recording has the model's joints
    for d in &demos {
        let nv = models.get(&d.subject).map_or(0, |m| m.nv());
        if d.n_joints() != nv {
            return Err(format!(
                "{}: {} joint angle(s) per sample, the model of subject {} has {nv} joints{}",
                d.file.display(),
                d.n_joints(),
                d.subject,
                if urdf.is_some() {
                    let markers = dataset
                        .trials
                        .iter()
                        .any(|t| t.path == d.file && t.entry.kind != TrialKind::Joints);
                    format!(
                        " ({label}model.urdf){}",
                        if markers {
                            ": a marker trial gives the planar arm's two angles; a URDF study reads joint CSV trials of its joints"
                        } else {
                            ""
                        }
                    )
                } else {
                    " (the planar arm: q1, q2)".into()
                }
            )
            .into());
        }
    }
    Ok((demos, models))
}

/// A study run to carry out: `moirl learn`, and the protocol part of `moirl demo`.
pub struct StudyRequest<'a> {
    /// Dataset folder.
    pub dataset: &'a Path,
    /// Protocols in order.
    pub protocols: Vec<Protocol>,
    /// Settings of every fit.
    pub settings: StudySettings,
    /// Solver name.
    pub solver: &'a str,
    /// Output (run) folder.
    pub out: &'a Path,
    /// The part of the cases to run here.
    pub shard: Shard,
    /// Discard an earlier run in `out`.
    pub discard: bool,
    /// Write into `out` although it holds other files and no run (`--force`, or `moirl demo`,
    /// whose folder holds its dataset).
    pub other_files: bool,
    /// Progress flags.
    pub control: RunControl,
    /// The study (its task goes into `settings.task`).
    pub study: StudyConfig,
    /// Set (by another thread) to stop the run: the running fits are cut short and dropped,
    /// the cases finished so far stay in `out` ([`RunObserver::cancelled`]), and
    /// [`run_study`] returns an error saying so. None: the run cannot be cancelled.
    pub cancel: Option<Arc<AtomicBool>>,
}

/// Writes every finished case and reports progress.
struct CaseWriter<'a> {
    dir: &'a RunDir,
    progress: &'a Progress,
    failures: std::sync::Mutex<Vec<String>>,
    cancel: Option<&'a AtomicBool>,
}

impl RunObserver for CaseWriter<'_> {
    fn cancelled(&self) -> bool {
        self.cancel.is_some_and(|c| c.load(Ordering::Relaxed))
    }

    fn iteration(&self, case: &FitCase, it: &IrlIteration) {
        self.progress.message(&format!(
            "{}: merit {:.3e} after {} solves",
            case.id, it.merit, it.ocp_solves
        ));
        let left_out = match it.sensitivity_failures {
            0 => String::new(),
            n => format!(" ({n} demonstrations without sensitivities left out of the step)"),
        };
        self.progress.detail(&format!(
            "{}: merit {:.4e}, step {:.2e}, {}, {} solves{left_out}",
            case.id,
            it.merit,
            it.step,
            if it.accepted { "accepted" } else { "rejected" },
            it.ocp_solves
        ));
    }

    fn finished(&self, result: &CaseResult, _done: usize, _total: usize) {
        if let Err(e) = self.dir.write_case(result) {
            if let Ok(mut f) = self.failures.lock() {
                f.push(e.to_string());
            }
        }
        let o = &result.outcome;
        let what = match &o.error {
            Some(e) => format!("{} failed: {e}", o.case.id),
            None => format!(
                "{}: merit {:.3e}, {} solves, {:.1} s",
                o.case.id,
                o.history.last().map_or(f64::NAN, |h| h.merit),
                o.ocp_solves,
                o.time_s
            ),
        };
        self.progress.inc(&what);
    }
}

/// Runs (or resumes) a study into `out`: plans every case of every protocol, skips the cases
/// with a result file of a successful fit (failed fits are retried), fits this shard's
/// remaining cases (writing each result as it finishes), and, once every planned case has a
/// result, writes the tables and figures.
/// Returns the run when it is complete (failed fits included: see [`failed_fits`]).
pub fn run_study(request: &StudyRequest) -> Result<Option<LoadedRun>, Box<dyn std::error::Error>> {
    let choice = request
        .study
        .solver_choice(request.solver)
        .map_err(|e| format!("--solver: {e}"))?;
    let solver = choice.solver();
    if request.discard && request.shard.count() > 1 {
        return Err(format!(
            "--force with --shard {}: discarding would delete the results of the other shards that share the folder; clear {} once before starting the shards",
            request.shard,
            request.out.display()
        )
        .into());
    }
    if !request.out.join(study::results::RUN_FILE).is_file() {
        moirl::output::check_output_dir(
            request.out,
            study::results::RUN_FILE,
            "learn",
            request.discard || request.other_files,
        )?;
    }
    let (demos, models) = load_for(request.dataset, &request.study)?;
    // A dataset with a ground truth gets the oracle case (the true profile's predictions).
    let mut settings = request.settings.clone();
    settings.task = request.study.task.clone();
    let mut protocols = request.protocols.clone();
    settings.truth = match study::truth_profile_for(request.dataset, &settings.task.feature_names())
    {
        Ok(truth) => truth,
        // a study of other features than the truth's has no oracle: said, not fatal
        Err(e) if !settings.task.is_default() => {
            eprintln!("warning: {e}: the run has no oracle under the study's features");
            None
        }
        Err(e) => return Err(e.into()),
    };
    if settings.truth.is_some() && !protocols.contains(&Protocol::Oracle) {
        protocols.push(Protocol::Oracle);
    }
    let mut cases = Vec::new();
    for &p in &protocols {
        cases.extend(study::plan(p, &demos, &settings));
    }
    if let Some(n_w) = settings.n_windows {
        check_windows(n_w, &cases, &demos)?;
    }
    let warnings = plan_warnings(&cases, &demos, &request.settings);
    for w in &warnings {
        eprintln!("warning: {w}");
    }
    let manifest = RunManifest {
        generator: format!("moirl {}", env!("CARGO_PKG_VERSION")),
        dataset: request.dataset.display().to_string(),
        dataset_digest: study::results::dataset_digest(&demos),
        solver: request.solver.to_string(),
        solver_settings: (!choice.is_default()).then_some(choice),
        protocols,
        settings: settings.clone(),
        trials: demos.iter().map(|d| d.id()).collect(),
        cases,
        warnings,
    };
    let dir = RunDir::open(
        request.out,
        &manifest,
        &Recordings::of(&demos),
        request.discard,
    )?;
    let finished = dir.finished(&manifest)?;
    let todo: Vec<FitCase> = manifest
        .cases
        .iter()
        .enumerate()
        .filter(|(k, c)| {
            // failed fits are retried
            let done = finished
                .get(&c.id)
                .is_some_and(|r| r.outcome.error.is_none());
            request.shard.contains(*k) && !done
        })
        .map(|(_, c)| c.clone())
        .collect();
    let mine = (0..manifest.cases.len())
        .filter(|&k| request.shard.contains(k))
        .count();
    let label = if request.shard == Shard::ALL {
        "fits".to_string()
    } else {
        format!("shard {}", request.shard)
    };
    let progress = Progress::new(&label, todo.len(), &request.control);
    if mine > todo.len() {
        progress.note(&format!(
            "{}: resuming, {} of {mine} cases already done",
            request.out.display(),
            mine - todo.len()
        ));
    }
    let writer = CaseWriter {
        dir: &dir,
        progress: &progress,
        failures: std::sync::Mutex::new(Vec::new()),
        cancel: request.cancel.as_deref(),
    };
    let done = study::run_cases(&todo, &demos, &models, &settings, solver.as_ref(), &writer);
    progress.finish();
    let cancelled = writer.cancelled();
    let failures = writer.failures.into_inner().unwrap_or_default();
    if !failures.is_empty() {
        return Err(failures.join("\n").into());
    }
    if cancelled {
        return Err(format!(
            "{}: interrupted; {} of the {} cases to fit finished and are kept (the same run again resumes it)",
            request.out.display(),
            done.fits.len(),
            todo.len()
        )
        .into());
    }
    let run = study::load_run(request.out)?;
    let missing = run.missing();
    if !missing.is_empty() {
        progress.note(&format!(
            "{0}: {1} of {2} cases still without a result (other shards); when every shard has finished, run `moirl merge {0} --out {0}` (with every shard's folder if they differ)",
            request.out.display(),
            missing.len(),
            manifest.cases.len(),
        ));
        return Ok(None);
    }
    finish_run(request.out, &run, &request.control)?;
    Ok(Some(run))
}

/// What the plan does not do as asked: SDPD fits with fewer training demonstrations than
/// `settings.sdpd_demonstrations` (their posture has fewer trials). Recorded in `run.json`.
pub fn plan_warnings(
    cases: &[FitCase],
    demos: &[Demonstration],
    settings: &StudySettings,
) -> Vec<String> {
    cases
        .iter()
        .filter(|c| c.protocol == Protocol::Sdpd && c.training.len() < settings.sdpd_demonstrations)
        .map(|c| {
            let d = &demos[c.training[0]];
            format!(
                "{}: trains on {} demonstration(s), fewer than the {} of SDPD: posture {} of subject {} has only {} trial(s)",
                c.id,
                c.training.len(),
                settings.sdpd_demonstrations,
                d.posture,
                d.subject,
                c.covered.len()
            )
        })
        .collect()
}

/// An error listing the failed fits of a complete run (its tables are written, with the
/// fits' trials as failed predictions); failed predictions of successful fits only warn.
pub fn failed_fits(run: &LoadedRun) -> CliResult {
    let failed: Vec<String> = run
        .cases
        .iter()
        .filter_map(|c| {
            let o = &c.outcome;
            o.error.as_ref().map(|e| format!("{}: {e}", o.case.id))
        })
        .collect();
    let bad_predictions = run
        .cases
        .iter()
        .filter(|c| c.outcome.error.is_none())
        .flat_map(|c| &c.errors)
        .filter(|e| !(e.rmse_q1_deg.is_finite() && e.rmse_q2_deg.is_finite()))
        .count();
    if bad_predictions > 0 {
        eprintln!(
            "warning: {bad_predictions} predictions did not converge (NaN in rmse.csv, counted in summary.md)"
        );
    }
    if failed.is_empty() {
        return Ok(());
    }
    Err(format!(
        "{} of {} fits failed (the tables are written; a new run in the same folder retries them):\n  {}",
        failed.len(),
        run.cases.len(),
        failed.join("\n  ")
    )
    .into())
}

/// `--windows N` against the shortest trial (trained on or predicted) of every MO-IRL case
/// (the baseline always has one window): each window needs at least one knot.
pub fn check_windows(n_w: usize, cases: &[FitCase], demos: &[Demonstration]) -> CliResult {
    if n_w == 0 {
        return Err("--windows: at least one window is needed".into());
    }
    for c in cases
        .iter()
        .filter(|c| !matches!(c.protocol, Protocol::Baseline | Protocol::Oracle))
    {
        if let Some(d) = c
            .training
            .iter()
            .chain(&c.covered)
            .map(|&i| &demos[i])
            .min_by_key(|d| d.t_d())
        {
            if n_w > d.t_d() {
                return Err(format!(
                    "--windows: {n_w} windows for trial {} of {} knots (case {}); at most {}",
                    d.id(),
                    d.t_d(),
                    c.id,
                    d.t_d()
                )
                .into());
            }
        }
    }
    Ok(())
}

/// Tables and their CSV exports (`weights.csv`, `predictions.csv`) into `out`, figures into
/// `out/figures`, and the page `out/report.html` (a report that cannot be made — e.g. the
/// dataset has moved — is a warning, not a failure of the run).
pub fn finish_run(out: &Path, run: &LoadedRun, control: &RunControl) -> CliResult {
    let mut tables = study::write_tables(out, run)?;
    tables.extend(study::export::write_exports(out, run)?);
    let figures = study::write_figures(&out.join("figures"), run)?;
    match super::report::write_run_report(out, run, None, None, None) {
        Ok((path, _)) => tables.push(path),
        Err(e) => eprintln!("warning: no {}: {e}", moirl::report::REPORT_FILE),
    }
    if control.verbose {
        for f in tables.iter().chain(&figures) {
            eprintln!("wrote {}", f.display());
        }
    }
    Ok(())
}

/// The protocols of `--protocol` (and `--baseline`), in order, without repeats; at least one.
pub fn parse_protocols(names: &[String], baseline: bool) -> Result<Vec<Protocol>, String> {
    let mut protocols: Vec<Protocol> = Vec::new();
    for n in names {
        let p: Protocol = n.trim().parse().map_err(|e| format!("--protocol: {e}"))?;
        if p == Protocol::Fixed {
            return Err("--protocol: 'fixed' is `moirl evaluate`".into());
        }
        if p == Protocol::Oracle {
            return Err(
                "--protocol: 'oracle' is added by itself when the dataset has truth/profile.json"
                    .into(),
            );
        }
        if !protocols.contains(&p) {
            protocols.push(p);
        }
    }
    if baseline && !protocols.contains(&Protocol::Baseline) {
        protocols.push(Protocol::Baseline);
    }
    if protocols.is_empty() {
        return Err("--protocol: name at least one of sdpd, sdpi, sipi, baseline".into());
    }
    Ok(protocols)
}

/// Runs `moirl learn`: the protocols' fits into a run folder, then its tables and figures.
pub fn run_learn(args: LearnArgs) -> CliResult {
    args.control.init_threads()?;
    if let Some(run) = learn(&args, None)? {
        if !args.control.quiet {
            println!("{}", study::run_summary(&run));
        }
        match args.shard {
            // a shard's task does not fail for a failed fit (its own or another shard's
            // that shares the folder): the merge job reports them (README, "On a cluster")
            Some(shard) if shard != Shard::ALL => {
                if let Err(e) = failed_fits(&run) {
                    eprintln!("warning: {e}");
                }
            }
            _ => failed_fits(&run)?,
        }
    }
    Ok(())
}

/// `moirl learn` as a library call (the Python front's `moirl.learn`): resolves the flags over
/// the study file (a flag wins; defaults: algorithm gradient, solver ddp, variant robust) and
/// runs [`run_study`] with progress on stderr per `args.control` (whose `jobs` is not applied
/// here: run it inside a rayon pool of that size). Returns the complete run (failed fits
/// included: see [`failed_fits`]), or None when other shards' cases are missing; `cancel`
/// stops it (see [`StudyRequest::cancel`]).
pub fn learn(
    args: &LearnArgs,
    cancel: Option<Arc<AtomicBool>>,
) -> Result<Option<LoadedRun>, Box<dyn std::error::Error>> {
    let protocols = parse_protocols(&args.protocol, args.baseline)?;
    let study = StudyConfig::load(args.study.as_deref())?;
    let choice = &study.algorithm;
    // a flag wins over the study file; the study file's keys are named in its errors
    let source = |flag: bool, key: &str| {
        if flag {
            format!("--{}", key.replace('_', "-"))
        } else {
            format!("{}algorithm.{key}", study.label())
        }
    };
    let variant_name = args
        .variant
        .clone()
        .or_else(|| choice.variant.clone())
        .unwrap_or_else(|| "robust".into());
    let variant = match variant_name.as_str() {
        "robust" => MoIrlSettings::robust(),
        "literal" => MoIrlSettings::literal(),
        other => {
            return Err(format!(
                "{}: unknown MO-IRL variant '{other}' (known: robust, literal)",
                source(args.variant.is_some(), "variant")
            )
            .into())
        }
    };
    let smoothness = args
        .smoothness
        .or(choice.smoothness)
        .unwrap_or(variant.smoothness);
    if !(smoothness.is_finite() && smoothness >= 0.0) {
        return Err(format!(
            "{}: {smoothness} is not a finite λ ≥ 0",
            source(args.smoothness.is_some(), "smoothness")
        )
        .into());
    }
    let all_samples = args.all_samples || choice.all_samples.unwrap_or(false);
    let algorithm_name = args
        .algorithm
        .clone()
        .or_else(|| choice.name.clone())
        .unwrap_or_else(|| "gradient".into());
    // settings of another algorithm than the one that runs are refused, not ignored
    let not_for = |key: &str, flag: bool, owner: &str| -> Box<dyn std::error::Error> {
        format!(
            "{}: a setting of {owner}, but the algorithm is {algorithm_name} ({}; the default algorithm is gradient)",
            source(flag, key),
            if args.algorithm.is_some() {
                "--algorithm".to_string()
            } else if choice.name.is_some() {
                format!("{}algorithm.name", study.label())
            } else {
                "neither --algorithm nor algorithm.name given".to_string()
            }
        )
        .into()
    };
    if algorithm_name != "moirl" {
        if args.variant.is_some() || choice.variant.is_some() {
            return Err(not_for("variant", args.variant.is_some(), "MO-IRL"));
        }
        if args.all_samples || choice.all_samples.is_some() {
            return Err(not_for("all_samples", args.all_samples, "MO-IRL"));
        }
    }
    if algorithm_name == "bilevel" && (args.smoothness.is_some() || choice.smoothness.is_some()) {
        return Err(not_for(
            "smoothness",
            args.smoothness.is_some(),
            "MO-IRL and gradient IRL",
        ));
    }
    if algorithm_name != "gradient" && choice.gradient.is_some() {
        return Err(not_for("gradient", false, "gradient IRL"));
    }
    let algorithm = match algorithm_name.as_str() {
        "moirl" => Algorithm::Moirl(MoIrlSettings {
            partition: if all_samples {
                PartitionSamples::All
            } else {
                PartitionSamples::OwnProblem
            },
            smoothness,
            ..variant
        }),
        "bilevel" => Algorithm::Bilevel(BilevelSettings::default()),
        "gradient" => {
            // the study file's [algorithm.gradient] table; --smoothness (or the file's
            // algorithm.smoothness) over its smoothness
            let base = choice.gradient_settings();
            let given = args.smoothness.is_some() || choice.smoothness.is_some();
            Algorithm::Gradient(GradientIrlSettings {
                smoothness: if given { smoothness } else { base.smoothness },
                ..base
            })
        }
        other => {
            return Err(format!(
                "{}: unknown algorithm '{other}' (known: moirl, bilevel, gradient)",
                if args.algorithm.is_some() {
                    "--algorithm".to_string()
                } else {
                    format!("{}algorithm.name", study.label())
                }
            )
            .into())
        }
    };
    let settings = StudySettings {
        algorithm,
        n_windows: args.windows.or(study.n_windows),
        rest: args.rest || study.rest,
        seed: args.seed,
        calibration: calibration_choice(args.calibration.as_deref(), &study)?,
        ..Default::default()
    };
    let solver = args
        .solver
        .clone()
        .or_else(|| study.solver.clone())
        .unwrap_or_else(|| "ddp".into());
    let request = StudyRequest {
        dataset: &args.dataset,
        protocols,
        settings,
        study,
        solver: &solver,
        out: &args.out,
        shard: args.shard.unwrap_or(Shard::ALL),
        discard: args.force,
        other_files: args.force,
        control: args.control,
        cancel,
    };
    run_study(&request)
}

/// Reads one schedule: either `{"features", "windows"}` (`features` required: the column
/// order) or, from a `weights.json` written by `moirl learn`, the fitted schedule of fit `fit`
/// (which may be left out when the file holds one). Returns the schedule and the fit's id.
fn read_schedule(
    path: &Path,
    fit: Option<&str>,
) -> Result<(WeightSchedule, Option<String>), Box<dyn std::error::Error>> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| format!("{file}: {e}"))?;
    let value: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| format!("{file}: {e}"))?;
    let (schedule, id) = match &value {
        serde_json::Value::Array(fits) => {
            let id_of = |f: &serde_json::Value| {
                f.get("fit")
                    .and_then(|v| v.as_str())
                    .unwrap_or("?")
                    .to_string()
            };
            let fitted: Vec<&serde_json::Value> = fits
                .iter()
                .filter(|f| f.get("schedule").is_some_and(|s| !s.is_null()))
                .collect();
            let choices = || {
                fitted
                    .iter()
                    .map(|f| id_of(f))
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            let chosen = match fit {
                Some(id) => match fits.iter().find(|f| id_of(f) == id) {
                    Some(f) if fitted.iter().any(|g| std::ptr::eq(*g, f)) => f,
                    Some(_) => {
                        return Err(format!(
                        "--fit {id}: that fit of {file} failed and has no schedule (fitted: {})",
                        choices()
                    )
                        .into())
                    }
                    None => {
                        return Err(format!(
                            "--fit {id}: no such fit in {file} (fitted: {})",
                            choices()
                        )
                        .into())
                    }
                },
                None => match fitted.as_slice() {
                    [] => {
                        return Err(
                            format!("{file}: no fitted schedule in this weights.json").into()
                        )
                    }
                    [only] => only,
                    _ => {
                        return Err(format!(
                            "{file} holds {} fitted schedules: choose one with --fit ID ({})",
                            fitted.len(),
                            choices()
                        )
                        .into())
                    }
                },
            };
            (chosen["schedule"].clone(), Some(id_of(chosen)))
        }
        other => {
            if let Some(id) = fit {
                return Err(format!(
                    "--fit {id}: {file} is one schedule, not a weights.json of `moirl learn`"
                )
                .into());
            }
            (other.clone(), None)
        }
    };
    let schedule = WeightSchedule::from_json_str(&schedule.to_string(), &file)?;
    if schedule.features.is_empty() {
        let names = moirl::cost::FeatureSet::reaching_study().names();
        return Err(format!(
            "{file}: the schedule has no \"features\": name its columns in order, e.g. {{\"features\": {:?}, \"windows\": [[…]]}}",
            names
        )
        .into());
    }
    Ok((schedule, id))
}

/// Runs `moirl evaluate`: every trial predicted with one schedule; writes `evaluation.json`
/// (what was evaluated), `rmse.csv`, `predictions.json` (`{"fit", "predictions": [{subject,
/// posture, trial, q}]}`, the converged predictions as in a run's case files), the same as
/// `predictions.csv` ([`moirl::study::export`]) and `summary.md`.
pub fn run_evaluate(args: EvaluateArgs) -> CliResult {
    args.control.init_threads()?;
    moirl::output::check_output_dir(&args.out, EVALUATION_FILE, "evaluate", args.force)?;
    let (schedule, fit) = read_schedule(&args.weights, args.fit.as_deref())?;
    let study = StudyConfig::load(args.study.as_deref())?;
    let names = study.task.feature_names();
    schedule.validate(&names).map_err(|e| {
        format!(
            "{}: {e} (the study's features: {})",
            args.weights.display(),
            names.join(", ")
        )
    })?;
    let solver_name = args
        .solver
        .clone()
        .or_else(|| study.solver.clone())
        .unwrap_or_else(|| "ddp".into());
    let choice = study
        .solver_choice(&solver_name)
        .map_err(|e| format!("--solver: {e}"))?;
    let solver = choice.solver();
    let rest = args.rest || study.rest;
    let (demos, models) = load_for(&args.dataset, &study)?;
    let progress = Progress::new("trials", demos.len(), &args.control);
    let calibration = calibration_choice(args.calibration.as_deref(), &study)?;
    let (errors, predictions, arm_scales) = study::evaluate_schedule(
        &schedule,
        &demos,
        &models,
        rest,
        &study.task,
        calibration,
        solver.as_ref(),
        &|e: &TrialError| {
            progress.inc(&format!(
                "{}/{}/{}: {:.2}°, {:.2}°",
                e.subject, e.posture, e.trial, e.rmse_q1_deg, e.rmse_q2_deg
            ))
        },
    )?;
    progress.finish();
    if args.force && args.out.join(study::results::RUN_FILE).is_file() {
        study::results::discard_run(&args.out)?;
    }
    let summary = study::summary_markdown(&[], &errors);
    let description = serde_json::json!({
        "generator": format!("moirl {}", env!("CARGO_PKG_VERSION")),
        "dataset": args.dataset.display().to_string(),
        "dataset_digest": study::results::dataset_digest(&demos),
        "weights": args.weights.display().to_string(),
        "fit": fit,
        "schedule": schedule,
        "solver": solver_name,
        "solver_settings": (!choice.is_default()).then_some(&choice),
        "rest": rest,
        "calibration": calibration,
        "arm_scales": arm_scales,
        "task": (!study.task.is_default()).then_some(&study.task),
        "trials": demos.iter().map(|d| d.id()).collect::<Vec<_>>(),
    });
    let recorded: BTreeMap<String, (f64, &[Vec<f64>])> = demos
        .iter()
        .map(|d| (d.id(), (d.dt, d.q.as_slice())))
        .collect();
    let mut predictions_csv = study::export::PREDICTIONS_HEADER.to_string();
    study::export::push_prediction_rows(
        &mut predictions_csv,
        study::Protocol::Fixed,
        fit.as_deref().unwrap_or("evaluate"),
        &predictions,
        &recorded,
        &BTreeMap::new(),
    );
    let predictions = serde_json::json!({ "fit": fit, "predictions": predictions });
    let pretty = |v: &serde_json::Value| serde_json::to_string_pretty(v).unwrap_or_default();
    for (name, text) in [
        // first: it marks the folder as an evaluation's
        (EVALUATION_FILE, pretty(&description)),
        ("rmse.csv", study::rmse_csv(&errors)),
        ("predictions.json", pretty(&predictions)),
        ("predictions.csv", predictions_csv),
        ("summary.md", summary.clone()),
    ] {
        write_atomically(&args.out.join(name), text.as_bytes())?;
    }
    if !args.control.quiet {
        println!("{summary}");
    }
    let failed = errors
        .iter()
        .filter(|e| !(e.rmse_q1_deg.is_finite() && e.rmse_q2_deg.is_finite()))
        .count();
    if failed > 0 {
        eprintln!(
            "warning: {failed} of {} predictions did not converge (NaN in rmse.csv)",
            errors.len()
        );
    }
    Ok(())
}
