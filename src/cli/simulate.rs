//! `moirl simulate`: write a Berret-protocol dataset with a known ground truth
//! ([`moirl::data::simulate`]). Progress goes to stderr, a JSON summary to stdout unless
//! `--quiet` (`out`,
//! counts of trials, solves, fallbacks, redraws and failures, the largest terminal errors, the
//! mean cost shares of the features, wall time).
//!
//! Settings come from the preset (`--preset default`, [`SimulationConfig::default`], or
//! `--preset realistic`, [`SimulationConfig::realistic`]: model mismatch, ε = 1e-4, an
//! 8-window profile with per-trial factors, spline drift, 0.3 s rests), then `--config FILE`
//! (TOML, every key optional, merged over the preset), then the flags given on the command line.

use super::progress::{Progress, RunControl};
use super::CliResult;
use clap::{Args, ValueEnum};
use moirl::data::simulate::{
    default_postures, simulate, simulate_task, DriftModel, OutputFormat, Preset, SimulateOptions,
    SimulationConfig,
};
use moirl::study::StudyConfig;
use std::path::PathBuf;

#[derive(ValueEnum, Clone, Copy, Debug)]
enum PresetArg {
    /// Today's defaults: the learner's own model and DOC, sinusoidal drift (`moirl demo`).
    Default,
    /// As hard as real data: model mismatch (lengths 3 %, masses 6 %, radii of gyration 5 %),
    /// energy ε = 1e-4, 8 windows, per-trial weight factors σ = 0.15 only, 0.3 s rests, white
    /// noise 0.3° (0.05° at rest) and a spline drift through N(0, 1°) knots every 0.2 s.
    Realistic,
}

#[derive(ValueEnum, Clone, Copy, Debug)]
enum DriftArg {
    /// A · sin(2π f t + φ), slow.
    Sinusoid,
    /// A natural cubic spline through N(0, A²) knots every ≈ 0.2 s.
    Spline,
}

#[derive(ValueEnum, Clone, Copy, Debug)]
enum FormatArg {
    /// Marker CSV only.
    Markers,
    /// Joint CSV only.
    Joints,
    /// Both: markers in DIR/manifest.toml, joints in DIR/joints/manifest.toml.
    Both,
}

/// Arguments of `moirl simulate`.
#[derive(Args, Debug)]
pub struct SimulateArgs {
    /// Output folder; it must not exist or be empty (see --force). Written whole or not at all.
    #[arg(long, required_unless_present = "print_config")]
    out: Option<PathBuf>,
    /// A study file with a [simulate] table: a dataset of the study's own model, task and
    /// features (conditions, trials, durations, true profile from the file; --seed, --trials
    /// and --solver override it). The Berret-protocol options below do not apply.
    #[arg(long, conflicts_with_all = [
        "preset", "config", "subjects", "postures", "format", "windows", "energy_epsilon",
        "length_sigma", "mass_sigma", "gyration_sigma", "trial_sigma", "subject_sigma", "drift",
        "print_config",
    ])]
    study: Option<PathBuf>,
    /// The starting configuration [default: default]; `--config` and the flags override it.
    #[arg(long, value_enum)]
    preset: Option<PresetArg>,
    /// A TOML simulation config (keys of moirl::data::simulate::SimulationConfig, all optional,
    /// merged over the preset).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Number of subjects [default: 15].
    #[arg(long)]
    subjects: Option<usize>,
    /// Number of start postures, the first N of P1…P5 [default: 5].
    #[arg(long)]
    postures: Option<usize>,
    /// Trials per subject and posture [default: 20].
    #[arg(long)]
    trials: Option<usize>,
    /// Seed of every random draw [default: 1].
    #[arg(long)]
    seed: Option<u64>,
    /// Solver tried first, sqp or ddp (the other is the fallback) [default: sqp].
    #[arg(long)]
    solver: Option<String>,
    /// Recordings to write [default: both].
    #[arg(long, value_enum)]
    format: Option<FormatArg>,
    /// Number of weight windows of the default profile [default: 10].
    #[arg(long)]
    windows: Option<usize>,
    /// Smoothing ε (W²) of the energy feature of the generating DOC [default: 0.01; realistic
    /// preset 1e-4].
    #[arg(long)]
    energy_epsilon: Option<f64>,
    /// Relative σ of the true arm's segment lengths over the manifest's [default: 0; realistic
    /// 0.03] (mismatch.length_sigma).
    #[arg(long)]
    length_sigma: Option<f64>,
    /// Relative σ of the true arm's body masses [default: 0; realistic 0.06]
    /// (mismatch.mass_sigma).
    #[arg(long)]
    mass_sigma: Option<f64>,
    /// Relative σ of the true arm's radii of gyration [default: 0; realistic 0.05]
    /// (mismatch.gyration_sigma).
    #[arg(long)]
    gyration_sigma: Option<f64>,
    /// σ of the per-trial log-normal factor of every weight [default: 0.15]
    /// (trial_weight_sigma).
    #[arg(long)]
    trial_sigma: Option<f64>,
    /// σ of the per-subject log-normal factor of every feature [default: 0.15; realistic 0]
    /// (subject_weight_sigma).
    #[arg(long)]
    subject_sigma: Option<f64>,
    /// Joint-angle drift model [default: sinusoid; realistic spline] (noise.drift).
    #[arg(long, value_enum)]
    drift: Option<DriftArg>,
    /// Replace a non-empty output folder (only once the new dataset is complete).
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    control: RunControl,
    /// Print the effective configuration as TOML and exit.
    #[arg(long)]
    print_config: bool,
}

/// The configuration: defaults, then `--config`, then the flags.
fn config_of(args: &SimulateArgs) -> Result<SimulationConfig, Box<dyn std::error::Error>> {
    let base = match args.preset.unwrap_or(PresetArg::Default) {
        PresetArg::Default => Preset::Default,
        PresetArg::Realistic => Preset::Realistic,
    }
    .config();
    let mut config = match &args.config {
        Some(path) => {
            let file = path.display().to_string();
            let text =
                std::fs::read_to_string(path).map_err(|e| format!("{file}: cannot read: {e}"))?;
            SimulationConfig::from_toml_str_over(&base, &text, &file)?
        }
        None => base,
    };
    if let Some(n) = args.subjects {
        config.subjects = n;
    }
    if let Some(n) = args.postures {
        let all = default_postures();
        if !(1..=all.len()).contains(&n) {
            return Err(format!("--postures: {n} must lie in 1…{}", all.len()).into());
        }
        config.postures = all[..n].to_vec();
    }
    if let Some(n) = args.trials {
        config.trials = n;
    }
    if let Some(seed) = args.seed {
        config.seed = seed;
    }
    if let Some(solver) = &args.solver {
        config.solver = solver.clone();
    }
    if let Some(f) = args.format {
        config.format = match f {
            FormatArg::Markers => OutputFormat::Markers,
            FormatArg::Joints => OutputFormat::Joints,
            FormatArg::Both => OutputFormat::Both,
        };
    }
    if let Some(n) = args.windows {
        config.n_windows = n;
    }
    if let Some(e) = args.energy_epsilon {
        config.energy_epsilon = e;
    }
    if let Some(v) = args.length_sigma {
        config.mismatch.length_sigma = v;
    }
    if let Some(v) = args.mass_sigma {
        config.mismatch.mass_sigma = v;
    }
    if let Some(v) = args.gyration_sigma {
        config.mismatch.gyration_sigma = v;
    }
    if let Some(v) = args.trial_sigma {
        config.trial_weight_sigma = v;
    }
    if let Some(v) = args.subject_sigma {
        config.subject_weight_sigma = v;
    }
    if let Some(d) = args.drift {
        config.noise.drift = match d {
            DriftArg::Sinusoid => DriftModel::Sinusoid,
            DriftArg::Spline => DriftModel::Spline,
        };
    }
    config.validate()?;
    Ok(config)
}

/// Runs `moirl simulate`.
pub fn run(args: SimulateArgs) -> super::CliResult {
    if let Some(study) = &args.study {
        return run_study(&args, study);
    }
    let config = config_of(&args)?;
    if args.print_config {
        print!("{}", config.to_toml_string());
        return Ok(());
    }
    let out = args.out.clone().ok_or("--out is required")?;
    let options = SimulateOptions {
        jobs: args.control.jobs.unwrap_or(0),
        overwrite: args.force,
    };
    let total = config.subjects * config.postures.len() * config.trials;
    let bar = Progress::new("simulate", total, &args.control);
    let mut seen = 0;
    let mut progress = |done: usize, _total: usize| {
        while seen < done {
            seen += 1;
            bar.inc("");
        }
    };
    let summary = simulate(&config, &out, &options, &mut progress)?;
    bar.finish();
    report(&summary, &args)
}

/// `moirl simulate --study FILE`: the study's `[simulate]` table
/// ([`StudyConfig::task_simulation`]) with `--seed`, `--trials` and `--solver` over it, made by
/// [`simulate_task`].
fn run_study(args: &SimulateArgs, study: &std::path::Path) -> CliResult {
    let config = StudyConfig::from_file(study)?;
    let mut sim = config.task_simulation()?;
    if let Some(seed) = args.seed {
        sim.seed = seed;
    }
    if let Some(n) = args.trials {
        sim.trials = n;
    }
    if let Some(solver) = &args.solver {
        sim.solver = solver.clone();
    }
    sim.validate().map_err(|e| match e {
        moirl::data::DataError::Invalid { field, reason, .. } => {
            format!("--{field}: {reason}")
        }
        other => other.to_string(),
    })?;
    let out = args.out.clone().ok_or("--out is required")?;
    let options = SimulateOptions {
        jobs: args.control.jobs.unwrap_or(0),
        overwrite: args.force,
    };
    let bar = Progress::new("simulate", sim.conditions.len() * sim.trials, &args.control);
    let mut seen = 0;
    let mut progress = |done: usize, _total: usize| {
        while seen < done {
            seen += 1;
            bar.inc("");
        }
    };
    let summary = simulate_task(&sim, &out, &options, &mut progress)?;
    bar.finish();
    report(&summary, args)
}

/// The failed trials on stderr, the summary on stdout (unless `--quiet`).
fn report(summary: &moirl::data::SimulationSummary, args: &SimulateArgs) -> CliResult {
    for f in &summary.failed {
        eprintln!(
            "warning: {}/{}/{} left out after {} solves: {}",
            f.subject, f.posture, f.trial, f.solves, f.reason
        );
    }
    if !args.control.quiet {
        println!("{}", serde_json::to_string_pretty(summary)?);
    }
    finish(summary)
}

/// Success, with a note on stderr when trials were left out.
fn finish(summary: &moirl::data::SimulationSummary) -> CliResult {
    if !summary.failed.is_empty() {
        eprintln!(
            "simulate: {} of {} trials written ({} left out, listed in truth/index.json)",
            summary.trials_written,
            summary.trials_requested,
            summary.failed.len()
        );
    }
    Ok(())
}
