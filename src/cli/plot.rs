//! `moirl plot RUN_DIR`: redraws the figures of a run folder from its saved results.

use super::CliResult;
use clap::Args;
use moirl::study;
use std::path::PathBuf;

/// Arguments of `moirl plot`.
#[derive(Args, Debug)]
pub struct PlotArgs {
    /// A run folder of `moirl learn`, `moirl merge` or `moirl demo`.
    dir: PathBuf,
    /// Figure folder [default: RUN_DIR/figures]. Earlier moirl figures there (weights_*,
    /// rmse_by_*, trial_*, merit.*; PNG and SVG) are replaced; other files stay.
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Runs `moirl plot`.
pub fn run(args: PlotArgs) -> CliResult {
    if !args.dir.join(study::results::RUN_FILE).is_file() {
        let hint = if args.dir.join("evaluation.json").is_file()
            || args.dir.join("comparison.json").is_file()
        {
            " (an output of `moirl evaluate` or `moirl compare`, which draw no figures)"
        } else if args.dir.join(moirl::data::dataset::MANIFEST_FILE).is_file() {
            " (a dataset)"
        } else {
            ""
        };
        return Err(format!(
            "{}: not a run folder{hint}: plot redraws the figures of a folder written by `moirl learn`, `merge` or `demo`, which holds run.json",
            args.dir.display()
        )
        .into());
    }
    let run = study::load_run(&args.dir)?;
    let missing = run.missing();
    if !missing.is_empty() {
        eprintln!(
            "warning: {}: {} of {} cases have no result yet; drawing the finished ones",
            args.dir.display(),
            missing.len(),
            run.manifest.cases.len()
        );
    }
    let out = args.out.unwrap_or_else(|| args.dir.join("figures"));
    for f in study::write_figures(&out, &run)? {
        println!("{}", f.display());
    }
    Ok(())
}
