//! `moirl merge`: combines the run folders of one run's shards (`moirl learn --shard i/n`) into
//! one run folder with the tables and figures, as an unsharded run would have written them.

use super::learn::{failed_fits, finish_run};
use super::progress::RunControl;
use super::CliResult;
use clap::Args;
use moirl::error::ResultsError;
use moirl::study;
use std::path::PathBuf;

/// Arguments of `moirl merge`.
#[derive(Args, Debug)]
pub struct MergeArgs {
    /// The shards' run folders (one folder if every shard wrote into the same one).
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    /// Output run folder (may be one of the inputs).
    #[arg(long)]
    out: PathBuf,
    /// Write the tables over the cases finished so far instead of failing on missing ones.
    #[arg(long)]
    allow_partial: bool,
    /// Replace another run in --out instead of refusing it.
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    control: RunControl,
}

/// Runs `moirl merge`.
pub fn run(args: MergeArgs) -> CliResult {
    args.control.init_threads()?;
    let is_input = args.dirs.iter().any(|d| {
        d == &args.out
            || (d.canonicalize().ok()).is_some_and(|c| args.out.canonicalize().ok() == Some(c))
    });
    let mut run = study::merge(&args.dirs)?;
    // an --out that already holds this run (a merge run again after a retry wrote into it) is
    // merged too, so that its cases are kept, a successful one over a failed copy; one that
    // holds another run is refused (unless --force)
    if !is_input && !args.force && study::results::holds_run(&args.out, &run.manifest)? {
        let mut dirs = args.dirs.clone();
        dirs.push(args.out.clone());
        run = study::merge(&dirs)?;
    }
    let missing = run.missing();
    if !missing.is_empty() {
        let error = ResultsError::Incomplete {
            dir: args
                .dirs
                .iter()
                .map(|d| d.display().to_string())
                .collect::<Vec<_>>()
                .join(", "),
            total: run.manifest.cases.len(),
            missing,
        };
        if !args.allow_partial {
            return Err(error.into());
        }
        if !args.control.quiet {
            eprintln!("warning: {error}");
        }
    }
    if !is_input {
        moirl::output::check_output_dir(&args.out, study::results::RUN_FILE, "merge", args.force)?;
    }
    study::results::write_run(&args.out, &run, args.force)?;
    finish_run(&args.out, &run, &args.control)?;
    if !args.control.quiet {
        let result = run.study_result();
        println!("{}", study::summary_markdown(&result.fits, &result.errors));
    }
    failed_fits(&run)
}
