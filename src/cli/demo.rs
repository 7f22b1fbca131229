//! `moirl demo`: the whole study in one command, on a small synthetic dataset.
//!
//! 1. Simulates a Berret-protocol dataset into `OUT/data` (reused when it exists with the same
//!    configuration; a demo of another configuration in `OUT` is refused without `--force`: a
//!    different configuration is a different run).
//! 2. Runs SDPD, SDPI and SIPI with MO-IRL and the fixed-weight bilevel baseline into the run
//!    folder `OUT` (resumable: an interrupted demo picks up the finished fits).
//! 3. Writes the tables (`summary.md`, `compare.md`, `rmse.csv`, …) and `OUT/figures/`, and
//!    prints the summary.
//! 4. Intent inference with the SIPI schedule ([`super::infer`]) on
//!    [`INTENT_TRIALS`] held-out trials (evenly spaced) cut at [`INTENT_FRACTIONS`] of their
//!    duration, every method: `OUT/intent/` (intent.csv, intent.md, figures/) and a section
//!    "Intent inference" at the end of `summary.md`. A few trials and fractions only, to keep
//!    the demo short (each DOC-based estimate searches the duration: ~1–2 s); `moirl infer
//!    --run OUT --dataset OUT/data` does all of them.
//! 5. Writes the run's page `OUT/report.html` ([`moirl::report`], with the inference) and ends
//!    by printing its path.

use super::infer::{execute as infer, InferArgs};
use super::learn::{failed_fits, run_study, StudyRequest};
use super::progress::{Progress, RunControl};
use super::CliResult;
use clap::Args;
use moirl::data::simulate::{
    default_postures, read_truth_index, simulate, SimulateOptions, SimulationConfig,
};
use moirl::study::{self, Protocol, Shard, StudySettings};
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `moirl demo`.
#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Output folder: data/ (the dataset), the run's tables and figures/.
    #[arg(long, default_value = "moirl-out")]
    out: PathBuf,
    /// Simulated subjects.
    #[arg(long, default_value_t = 5)]
    subjects: usize,
    /// Start postures (the first N of P1…P5).
    #[arg(long, default_value_t = 5)]
    postures: usize,
    /// Trials per subject and posture (SDPD learns from 3 of them).
    #[arg(long, default_value_t = 6)]
    trials: usize,
    /// ddp or sqp.
    #[arg(long, default_value = "ddp")]
    solver: String,
    /// Seed of the dataset and of the choice of training demonstrations.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Require v_T = 0 in every DOC (the simulated reaches end at rest; the study's DOC
    /// constrains only the hand's x).
    #[arg(long)]
    rest: bool,
    /// A study file (features, task, windows, rest) to learn the simulated arm data with;
    /// default: the reaching study.
    #[arg(long)]
    study: Option<PathBuf>,
    /// Start afresh: re-simulate the dataset and discard finished fits (without it, a folder
    /// holding a demo of another configuration, or other files, is refused).
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    control: RunControl,
}

/// Held-out trials the demo's intent inference covers.
pub const INTENT_TRIALS: usize = 6;
/// Observed fractions of the demo's intent inference.
pub const INTENT_FRACTIONS: [f64; 3] = [0.3, 0.5, 0.7];
/// The heading of the intent section of `summary.md`.
const INTENT_HEADING: &str = "## Intent inference";

/// `summary` without an earlier intent section, then `section` (a `# Intent inference`
/// markdown whose title becomes [`INTENT_HEADING`]).
fn with_intent_section(summary: &str, section: &str) -> String {
    let base = match summary.find(&format!("\n{INTENT_HEADING}")) {
        Some(i) => &summary[..i],
        None => summary,
    };
    let body = section
        .strip_prefix("# Intent inference")
        .unwrap_or(section)
        .trim_start_matches('\n');
    format!(
        "{}\n\n{INTENT_HEADING}\n\nWith the SIPI schedule on {INTENT_TRIALS} held-out trials (evenly spaced) cut at {:?} of their duration; `intent/` has the rows and figures, `moirl infer --run . --dataset data` does every trial.\n\n{body}",
        base.trim_end(),
        INTENT_FRACTIONS
    )
}

/// The simulation settings that differ between the demo in the folder (`was`) and the requested
/// one (`now`): `subjects 2 → 1, postures 5 → 2` (lists by their length).
fn config_differences(was: &SimulationConfig, now: &SimulationConfig) -> String {
    let (Ok(serde_json::Value::Object(a)), Ok(serde_json::Value::Object(b))) =
        (serde_json::to_value(was), serde_json::to_value(now))
    else {
        return "its settings differ".into();
    };
    let show = |v: Option<&serde_json::Value>| match v {
        Some(serde_json::Value::Array(list)) => list.len().to_string(),
        Some(v) => v.to_string(),
        None => "–".into(),
    };
    let diffs: Vec<String> = a
        .keys()
        .chain(b.keys().filter(|k| !a.contains_key(*k)))
        .filter(|k| a.get(*k) != b.get(*k))
        .map(|k| format!("{k} {} → {}", show(a.get(k)), show(b.get(k))))
        .collect();
    if diffs.is_empty() {
        "its settings differ".into()
    } else {
        diffs.join(", ")
    }
}

/// Runs `moirl demo`.
pub fn run(args: DemoArgs) -> CliResult {
    args.control.init_threads()?;
    let study = moirl::study::StudyConfig::load(args.study.as_deref())?;
    let start = Instant::now();
    let all = default_postures();
    if !(1..=all.len()).contains(&args.postures) {
        return Err(format!("--postures: {} must lie in 1…{}", args.postures, all.len()).into());
    }
    let config = SimulationConfig {
        subjects: args.subjects,
        postures: all[..args.postures].to_vec(),
        trials: args.trials,
        seed: args.seed,
        ..SimulationConfig::default()
    };
    config.validate()?;
    let data = args.out.join("data");
    let reuse = if args.force {
        false
    } else {
        match read_truth_index(&data) {
            Ok(index) if index.config == config => true,
            Ok(index) => {
                return Err(format!(
                    "demo: {} holds the demo of another configuration ({}): a different configuration is a different run; choose another --out, or --force to replace it",
                    args.out.display(),
                    config_differences(&index.config, &config)
                )
                .into())
            }
            Err(_) => {
                // a folder without a demo's dataset must be new or empty
                moirl::output::check_output_dir(
                    &args.out,
                    "data/truth/index.json",
                    "demo",
                    false,
                )?;
                false
            }
        }
    };
    if reuse {
        if !args.control.quiet {
            eprintln!("demo: reusing the dataset in {}", data.display());
        }
    } else {
        let total = config.subjects * config.postures.len() * config.trials;
        let progress = Progress::new("simulate", total, &args.control);
        let mut seen = 0;
        let options = SimulateOptions {
            jobs: args.control.jobs.unwrap_or(0),
            overwrite: true,
        };
        let summary = simulate(&config, &data, &options, &mut |done, _| {
            while seen < done {
                seen += 1;
                progress.inc("");
            }
        })?;
        progress.finish();
        for f in &summary.failed {
            eprintln!(
                "warning: {}/{}/{} left out: {}",
                f.subject, f.posture, f.trial, f.reason
            );
        }
    }
    let request = StudyRequest {
        dataset: &data,
        protocols: vec![
            Protocol::Sdpd,
            Protocol::Sdpi,
            Protocol::Sipi,
            Protocol::Baseline,
        ],
        settings: StudySettings {
            // the default algorithm, with the study file's [algorithm.gradient] keys
            algorithm: study::Algorithm::Gradient(study.algorithm.gradient_settings()),
            seed: args.seed,
            rest: args.rest || study.rest,
            n_windows: study.n_windows,
            calibration: super::learn::calibration_choice(None, &study)?,
            ..StudySettings::default()
        },
        study,
        solver: &args.solver,
        out: &args.out,
        shard: Shard::ALL,
        // --force starts afresh; otherwise a run in the folder must be this run
        discard: args.force,
        // the folder holds the demo's own dataset
        other_files: true,
        control: args.control,
        cancel: None,
    };
    let run = run_study(&request)?.ok_or("demo: some fits have no result")?;
    let intent = InferArgs {
        dataset: data.clone(),
        run: Some(args.out.clone()),
        weights: None,
        protocol: "sipi".into(),
        fractions: INTENT_FRACTIONS.to_vec(),
        methods: vec![
            "moirl".into(),
            "moirl_prior".into(),
            "prior_mean".into(),
            "min_jerk".into(),
            "promp".into(),
            "promp_all".into(),
        ],
        rest: args.rest,
        solver: args.solver.clone(),
        // the training trials' targets are the inferred ones' (one bar per subject)
        calibration: moirl::study::Calibration::Off,
        completion: moirl::intent::doc::Completion::Replan,
        correlation_time: moirl::intent::doc::IntentSettings::default().correlation_time,
        out: args.out.join("intent"),
        max_trials: Some(INTENT_TRIALS),
        figure_trials: 3,
        force: false,
        // the run's own page (below) shows the inference
        no_report: true,
    };
    let section = infer(&intent)?;
    let summary_path = args.out.join("summary.md");
    let summary = std::fs::read_to_string(&summary_path)
        .map_err(|e| format!("{}: {e}", summary_path.display()))?;
    moirl::output::write_atomically(
        &summary_path,
        with_intent_section(&summary, &section).as_bytes(),
    )?;
    // the page again, now with the intent inference (OUT/intent)
    let report = super::report::write_run_report(&args.out, &run, None, None, None);
    if !args.control.quiet {
        let result = run.study_result();
        println!("{}", study::summary_markdown(&result.fits, &result.errors));
        if let Ok(compare) = std::fs::read_to_string(args.out.join("compare.md")) {
            println!("{compare}");
        }
        println!("{section}");
        println!(
            "Tables in {0}/ (summary.md, compare.md, rmse.csv, weights.json, history.json), figures in {0}/figures/; {1:.0} s in all.",
            args.out.display(),
            start.elapsed().as_secs_f64()
        );
    }
    match report {
        Ok((path, size)) => {
            if !args.control.quiet {
                println!(
                    "Report: {} ({:.1} MB; open it in a browser)",
                    path.display(),
                    size as f64 / 1e6
                );
            }
        }
        Err(e) => eprintln!("warning: no {}: {e}", moirl::report::REPORT_FILE),
    }
    failed_fits(&run)
}
