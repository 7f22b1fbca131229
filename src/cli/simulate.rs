//! `moirl simulate`: write a Berret-protocol dataset with a known ground truth
//! ([`moirl::data::simulate`]). Progress goes to stderr, a JSON summary to stdout unless
//! `--quiet` (`out`,
//! counts of trials, solves, fallbacks, redraws and failures, the largest terminal errors, the
//! mean cost shares of the features, wall time).
//!
//! Settings come from the defaults of [`SimulationConfig`], then `--config FILE` (TOML, every
//! key optional), then the flags given on the command line.

use super::progress::{Progress, RunControl};
use super::CliResult;
use clap::{Args, ValueEnum};
use moirl::data::simulate::{
    default_postures, simulate, OutputFormat, SimulateOptions, SimulationConfig,
};
use std::path::PathBuf;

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
    /// A TOML simulation config (keys of moirl::data::simulate::SimulationConfig, all optional).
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
    let mut config = match &args.config {
        Some(path) => {
            let file = path.display().to_string();
            let text =
                std::fs::read_to_string(path).map_err(|e| format!("{file}: cannot read: {e}"))?;
            SimulationConfig::from_toml_str(&text, &file)?
        }
        None => SimulationConfig::default(),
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
    config.validate()?;
    Ok(config)
}

/// Runs `moirl simulate`.
pub fn run(args: SimulateArgs) -> super::CliResult {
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
    for f in &summary.failed {
        eprintln!(
            "warning: {}/{}/{} left out after {} solves: {}",
            f.subject, f.posture, f.trial, f.solves, f.reason
        );
    }
    if !args.control.quiet {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    }
    finish(&summary)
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
