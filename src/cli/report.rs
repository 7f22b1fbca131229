//! `moirl report RUN`: the run's page, `report.html` ([`moirl::report`]), and optionally an
//! animated GIF of one trial. `learn`, `merge` and `demo` write the page at the end of a
//! complete run, `infer --run` into its output folder.
//!
//! The page's data are the run folder's files; the models (each subject's arm, or the study's
//! URDF) and the targets come from the run's dataset (`run.json`'s `dataset`, or `--dataset`),
//! which must be the run's (same `dataset_digest`).

use super::CliResult;
use clap::Args;
use moirl::data::{Anthropometrics, Dataset, Demonstration};
use moirl::report::{self, ReportData, REPORT_FILE};
use moirl::study::{self, LoadedRun, StudyModel};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Arguments of `moirl report`.
#[derive(Args, Debug)]
pub struct ReportArgs {
    /// A run folder of `moirl learn`, `merge` or `demo`.
    dir: PathBuf,
    /// The page [default: RUN/report.html].
    #[arg(long)]
    out: Option<PathBuf>,
    /// The run's dataset [default: run.json's `dataset`] (for the models and targets).
    #[arg(long)]
    dataset: Option<PathBuf>,
    /// An intent inference folder of `moirl infer` (intent.csv) to show [default: RUN/intent
    /// when it holds one].
    #[arg(long)]
    intent: Option<PathBuf>,
    /// Also write an animated GIF of this trial (`subject/posture/trial`, e.g. S01/P1/1) as
    /// `trial_<subject>_<posture>_<trial>.gif` beside the page.
    #[arg(long)]
    gif: Option<String>,
}

/// The run's models and trials from its dataset: `dataset` or run.json's `dataset`, checked
/// against the run's `dataset_digest` and trial ids.
fn load_dataset(
    dir: &Path,
    run: &LoadedRun,
    dataset: Option<&Path>,
) -> Result<(Vec<Demonstration>, super::learn::SubjectModels), Box<dyn std::error::Error>> {
    let run_file = dir.join(study::results::RUN_FILE);
    let path = dataset.map_or_else(|| PathBuf::from(&run.manifest.dataset), Path::to_path_buf);
    let task = &run.manifest.settings.task;
    let needs = match task.model {
        StudyModel::HumanArm => Anthropometrics::Required,
        _ => Anthropometrics::Optional,
    };
    let data = Dataset::load_for(&path, needs).map_err(|e| {
        format!(
            "{e}\n(the report reads the models and targets from the run's dataset, {} in {}; give --dataset if it has moved)",
            path.display(),
            run_file.display()
        )
    })?;
    let demos = data.demonstrations()?;
    let digest = study::results::dataset_digest(&demos);
    if digest != run.manifest.dataset_digest
        || demos.iter().map(|d| d.id()).collect::<Vec<_>>() != run.manifest.trials
    {
        return Err(format!(
            "{}: dataset_digest {} but the dataset {} gives {digest}: not the run's dataset (give the run's with --dataset)",
            run_file.display(),
            run.manifest.dataset_digest,
            path.display()
        )
        .into());
    }
    let urdf = task
        .urdf_model()
        .map_err(|e| format!("{}: settings.task.model: {e}", run_file.display()))?
        .map(Arc::new);
    let mut models = super::learn::SubjectModels::new();
    for s in &data.subjects {
        let model = match &urdf {
            Some(m) => m.clone(),
            None => Arc::new(s.model()?),
        };
        models.insert(s.id.clone(), model);
    }
    Ok((demos, models))
}

/// The report data of the run in `dir`, with the intent inference of `intent` (default:
/// `dir/intent` when it holds one).
pub(crate) fn report_data(
    dir: &Path,
    run: &LoadedRun,
    dataset: Option<&Path>,
    intent: Option<&Path>,
) -> Result<ReportData, Box<dyn std::error::Error>> {
    let (demos, models) = load_dataset(dir, run, dataset)?;
    let intent_dir = intent.map_or_else(|| dir.join("intent"), Path::to_path_buf);
    let intent = report::read_intent(&intent_dir)?;
    Ok(report::build(dir, run, &demos, &models, intent)?)
}

/// Writes the page of the run in `dir` (its dataset: `dataset`, else run.json's) to `out`
/// (default `dir/report.html`); returns its path and size (bytes).
pub(crate) fn write_run_report(
    dir: &Path,
    run: &LoadedRun,
    dataset: Option<&Path>,
    intent: Option<&Path>,
    out: Option<&Path>,
) -> Result<(PathBuf, usize), Box<dyn std::error::Error>> {
    let data = report_data(dir, run, dataset, intent)?;
    let path = out.map_or_else(|| dir.join(REPORT_FILE), Path::to_path_buf);
    let size = report::write_report(&path, &data)?;
    Ok((path, size))
}

/// Runs `moirl report`.
pub fn run(args: ReportArgs) -> CliResult {
    if !args.dir.join(study::results::RUN_FILE).is_file() {
        return Err(format!(
            "{}: not a run folder (no {}): report reads a folder written by `moirl learn`, `merge` or `demo`",
            args.dir.display(),
            study::results::RUN_FILE
        )
        .into());
    }
    let run = study::load_run(&args.dir)?;
    if let Some(dir) = &args.intent {
        if !dir.join("intent.csv").is_file() {
            return Err(format!("--intent: {} holds no intent.csv", dir.display()).into());
        }
    }
    let data = report_data(
        &args.dir,
        &run,
        args.dataset.as_deref(),
        args.intent.as_deref(),
    )?;
    let path = args.out.unwrap_or_else(|| args.dir.join(REPORT_FILE));
    let size = report::write_report(&path, &data)?;
    println!("{} ({:.1} MB)", path.display(), size as f64 / 1e6);
    if let Some(trial) = &args.gif {
        let name = format!(
            "trial_{}{}",
            trial.replace('/', "_"),
            report::GIF_FILE_SUFFIX
        );
        let gif = path.parent().unwrap_or(Path::new(".")).join(name);
        report::write_gif(&gif, &data, trial)?;
        println!("{}", gif.display());
    }
    Ok(())
}
