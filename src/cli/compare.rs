//! `moirl compare`: MO-IRL, gradient IRL (with the run's N_w, and with N_w = 1: the
//! exact-gradient bilevel) and the derivative-free bilevel baseline on the same demonstrations
//! (the same planned fits of a protocol): final merit and RMSE, merit against OCP solves and
//! against wall time, total OCP solves and wall time. Writes `compare.md`, `curves.csv`
//! (`algorithm,fit,iteration,ocp_solves,time_s,merit`), `merit.png`/`merit.svg` (merit against OCP
//! solves per fit, by algorithm), per algorithm `rmse_<algorithm>.csv`, `predictions.csv`
//! (`algorithm,` then the columns of `learn`'s `predictions.csv`, see [`moirl::study::export`]:
//! one row per knot of every converged prediction of every algorithm's fits),
//! and `comparison.json` (what was compared), which marks the folder as a comparison's: a
//! non-empty folder without it is refused unless `--force`.

use super::learn::{check_windows, load_for};
use super::progress::{Progress, RunControl};
use super::CliResult;
use clap::Args;
use moirl::irl::IrlIteration;
use moirl::output::write_atomically;
use moirl::study::{
    self, compare_report, AlgorithmRun, CaseResult, FitCase, Protocol, RunObserver, StudyConfig,
    StudyResult, StudySettings,
};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Arguments of `moirl compare`.
#[derive(Args, Debug)]
pub struct CompareArgs {
    /// The dataset folder (with manifest.toml).
    #[arg(long)]
    dataset: PathBuf,
    /// sdpd, sdpi or sipi.
    #[arg(long)]
    protocol: String,
    /// A study file (model, task, features, windows, solver); default: the reaching study.
    #[arg(long)]
    study: Option<PathBuf>,
    /// ddp or sqp; default: the study file's, else ddp.
    #[arg(long)]
    solver: Option<String>,
    /// Output folder: comparison.json, compare.md, curves.csv, rmse_<algorithm>.csv,
    /// predictions.csv, merit.png/merit.svg. It must
    /// not exist, be empty or hold an earlier comparison (see --force).
    #[arg(long)]
    out: PathBuf,
    /// Write into a non-empty --out that is not a comparison (a run of `moirl learn` in it is
    /// discarded first: its run files, tables and figures, nothing else).
    #[arg(long)]
    force: bool,
    /// Number of weight windows N_w of MO-IRL (default ⌊min T_d / 2⌋; bilevel uses 1).
    #[arg(long)]
    windows: Option<usize>,
    /// end_posture (each fit scales every subject's arm by the factor that puts its training
    /// demonstrations' end postures on the target) or off (the manifest's segment lengths as
    /// they are); default: the study file's `[model] calibration`, else end_posture (as
    /// `learn`).
    #[arg(long)]
    calibration: Option<String>,
    /// Seed of the random choice of training demonstrations.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[command(flatten)]
    control: RunControl,
}

/// The file that marks an output folder of `moirl compare` and describes the comparison.
pub const COMPARISON_FILE: &str = "comparison.json";

/// Progress of the algorithms' fits.
struct Watch<'a> {
    progress: &'a Progress,
}

impl RunObserver for Watch<'_> {
    fn iteration(&self, case: &FitCase, it: &IrlIteration) {
        self.progress.detail(&format!(
            "{}: merit {:.4e} after {} solves",
            case.id, it.merit, it.ocp_solves
        ));
    }
    fn finished(&self, result: &CaseResult, _: usize, _: usize) {
        self.progress.inc(&result.outcome.case.id);
    }
}

/// `predictions.csv` of a comparison: `algorithm,` + [`study::export::PREDICTIONS_HEADER`], the
/// rows of each run's converged predictions (written by [`study::export::push_prediction_rows`]),
/// with `demos`' recorded angles and each fit's held-out flags.
fn predictions_csv(runs: &[AlgorithmRun], demos: &[moirl::data::Demonstration]) -> String {
    let recorded: BTreeMap<String, (f64, &[Vec<f64>])> = demos
        .iter()
        .map(|d| (d.id(), (d.dt, d.q.as_slice())))
        .collect();
    let mut out = format!("algorithm,{}", study::export::PREDICTIONS_HEADER);
    for run in runs {
        let mut text = String::new();
        study::export::push_case_predictions(&mut text, &run.cases, &recorded);
        for line in text.lines() {
            out.push_str(run.name);
            out.push(',');
            out.push_str(line);
            out.push('\n');
        }
    }
    out
}

/// Runs `moirl compare`: MO-IRL, gradient IRL, bilevel and the exact-gradient bilevel on the same planned fits.
pub fn run(args: CompareArgs) -> CliResult {
    args.control.init_threads()?;
    let protocol: Protocol = args
        .protocol
        .parse()
        .map_err(|e| format!("--protocol: {e}"))?;
    if matches!(protocol, Protocol::Baseline | Protocol::Fixed) {
        return Err(format!(
            "--protocol {}: compare fits MO-IRL, gradient IRL and bilevel on the demonstrations of sdpd, sdpi or sipi; the baseline is the bilevel fit of sdpi's demonstrations (`moirl learn --protocol sdpi,baseline` writes compare.md)",
            protocol.name()
        )
        .into());
    }
    moirl::output::check_output_dir(&args.out, COMPARISON_FILE, "compare", args.force)?;
    let study = StudyConfig::load(args.study.as_deref())?;
    let solver_name = args
        .solver
        .clone()
        .or_else(|| study.solver.clone())
        .unwrap_or_else(|| "ddp".into());
    let choice = study
        .solver_choice(&solver_name)
        .map_err(|e| format!("--solver: {e}"))?;
    let solver = choice.solver();
    let (demos, models) = load_for(&args.dataset, &study)?;
    let base = StudySettings {
        // the study file's gradient-IRL settings for the gradient rows
        algorithm: study::Algorithm::Gradient(study.algorithm.gradient_settings()),
        n_windows: args.windows.or(study.n_windows),
        rest: study.rest,
        seed: args.seed,
        task: study.task.clone(),
        calibration: super::learn::calibration_choice(args.calibration.as_deref(), &study)?,
        ..Default::default()
    };
    let cases = study::plan(protocol, &demos, &base);
    if let Some(n_w) = args.windows {
        check_windows(n_w, &cases, &demos)?;
    }
    let progress = Progress::new("fits", 4 * cases.len(), &args.control);
    let watch = Watch {
        progress: &progress,
    };
    let runs = study::compare_algorithms(&cases, &demos, &models, &base, solver.as_ref(), &watch);
    progress.finish();
    let predictions = predictions_csv(&runs, &demos);
    if args.force && args.out.join(study::results::RUN_FILE).is_file() {
        study::results::discard_run(&args.out)?;
    }
    let description = serde_json::json!({
        "generator": format!("moirl {}", env!("CARGO_PKG_VERSION")),
        "dataset": args.dataset.display().to_string(),
        "dataset_digest": study::results::dataset_digest(&demos),
        "protocol": protocol.name(),
        "solver": solver_name,
        "solver_settings": (!choice.is_default()).then_some(&choice),
        "windows": base.n_windows,
        "rest": base.rest,
        "task": (!study.task.is_default()).then_some(&study.task),
        "seed": args.seed,
        "calibration": base.calibration,
        "algorithms": runs.iter().map(|r| r.name).collect::<Vec<_>>(),
    });
    // first: it marks the folder as a comparison's
    write_atomically(
        &args.out.join(COMPARISON_FILE),
        serde_json::to_string_pretty(&description)?.as_bytes(),
    )?;
    for run in &runs {
        write_atomically(
            &args.out.join(format!("rmse_{}.csv", run.name)),
            study::rmse_csv(&run.result.errors).as_bytes(),
        )?;
    }
    let refs: Vec<(&str, &StudyResult, f64)> =
        runs.iter().map(|r| (r.name, &r.result, r.wall_s)).collect();
    let (table, curves) = compare_report(&refs);
    let text = format!(
        "# MO-IRL, gradient IRL and bilevel ({}, {} fits, solver {})\n\n{table}",
        protocol.name(),
        cases.len(),
        solver_name
    );
    write_atomically(&args.out.join("compare.md"), text.as_bytes())?;
    write_atomically(&args.out.join("curves.csv"), curves.as_bytes())?;
    write_atomically(&args.out.join("predictions.csv"), predictions.as_bytes())?;
    // the figure: merit against OCP solves, one curve per fit, coloured by algorithm
    let merit_curves: Vec<moirl::plot::MeritCurve> = runs
        .iter()
        .flat_map(|r| {
            r.result.fits.iter().map(move |f| moirl::plot::MeritCurve {
                algorithm: r.name.to_string(),
                points: f
                    .history
                    .iter()
                    .filter(|h| !h.selection)
                    .map(|h| (h.ocp_solves as f64, h.merit))
                    .collect(),
            })
        })
        .collect();
    moirl::plot::merit_figure(
        &args.out.join("merit"),
        &format!(
            "IRL merit against OCP solves ({}, per fit)",
            protocol.name()
        ),
        &merit_curves,
    )?;
    if !args.control.quiet {
        println!("{text}");
    }
    Ok(())
}
