//! Command-line interface: argument parsing and dispatch — the `moirl` command as a library
//! entry point.
//!
//! [`main`] is the whole `moirl` command (arguments from the process, errors to stderr, exit
//! status 1 on failure); [`run_args`] runs one command line and returns its error. A program of
//! one's own that defines cost features (typetag plugins, `#[typetag::serde(name = "…")]`
//! impls of [`crate::Feature`]) and calls `moirl::cli::main()` gets every command with those
//! features usable by name — in problem files and in a study file's `[[features]]`
//! (`learn`, `evaluate`, `compare`, `demo`): see `examples/custom_feature_cli.rs`.

mod compare;
mod demo;
mod dynamics;
mod infer;
mod learn;
mod merge;
mod plot;
mod progress;
mod report;
mod robot;
mod simulate;
mod solve;
mod validate;

use clap::{Parser, Subcommand};

pub use learn::{failed_fits, learn, LearnArgs};
pub use progress::{Progress, RunControl};

/// moirl — inverse optimal control and inverse reinforcement learning of human and robot motion.
#[derive(Parser, Debug)]
#[command(name = "moirl", version, about)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// The whole study on a small synthetic dataset: simulate, SDPD/SDPI/SIPI with MO-IRL and
    /// the bilevel baseline, tables and figures in ./moirl-out.
    Demo(demo::DemoArgs),
    /// Rigid-body quantities of a URDF model at given samples, as JSON on stdout.
    Dynamics(dynamics::DynamicsArgs),
    /// Generate robot models.
    #[command(subcommand)]
    Robot(robot::RobotCommand),
    /// Solve a DOC problem file (TOML) with DDP or SQP; the solution as JSON.
    Solve(solve::SolveArgs),
    /// Fit cost weights to a dataset under a protocol (sdpd, sdpi, sipi) and report RMSE tables.
    Learn(learn::LearnArgs),
    /// Predict every trial of a dataset with one weight schedule and report RMSE tables.
    Evaluate(learn::EvaluateArgs),
    /// MO-IRL, gradient IRL, the bilevel baseline and the exact-gradient bilevel on the same demonstrations.
    Compare(compare::CompareArgs),
    /// Write a Berret-protocol synthetic dataset with a known ground truth.
    Simulate(simulate::SimulateArgs),
    /// Combine the run folders of `learn --shard i/n` into one, with tables and figures.
    Merge(merge::MergeArgs),
    /// Redraw the figures of a run folder from its saved results.
    Plot(plot::PlotArgs),
    /// The run's report: one self-contained HTML page (tables, the arm animated recorded
    /// against predicted, weights, merit curves, intent), and a GIF of one trial.
    Report(report::ReportArgs),
    /// Intent inference: the target, duration and completion of each trial from its first
    /// part (learned cost, minimum-jerk, ProMP); intent.csv and intent.md.
    Infer(infer::InferArgs),
    /// Load and check a dataset (every trial through the pipeline) without fitting: one row
    /// per trial.
    Validate(validate::ValidateArgs),
}

/// Errors of the command-line tool: a message that names the file and field at fault.
pub type CliResult = Result<(), Box<dyn std::error::Error>>;

/// The `moirl` command: parses the process's arguments, runs the command, prints an error to
/// stderr and exits with status 1 when it fails (`--help` and argument errors as clap does).
pub fn main() {
    keep_freed_memory();
    let args = Cli::parse();
    if let Err(e) = run(args) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

/// glibc (Linux) gives freed blocks of over 128 KiB (mmap'd) and a heap top of over 128 KiB
/// back to the system, while a fit frees and allocates megabyte matrices (the Jacobians of the
/// residuals, their products, the banded KKT factors) at every iteration: each comes back as
/// fresh pages, faulted in and zeroed by the kernel (≈ 0.6 M page faults and 6 % of the CPU of
/// a `learn` run on the realistic benchmark set). The tool keeps them: blocks up to 32 MiB from
/// the heap, whose top is trimmed beyond 256 MiB only. Measured, 2 threads: `learn --protocol
/// sdpd,sdpi,sipi --rest` of that set, system time 1.6–2.2 → 0.1 s, peak resident memory 42 →
/// 56 MB; `moirl demo`, system time 2.8 → 0.1 s, 0.84 M → 0.02 M page faults; the wall times
/// moved by less than this machine's noise (demo 60.0 → 60.4 s). The process-wide setting is
/// the tool's, not the library's: a program linking moirl keeps its own. Elsewhere a no-op.
fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets glibc's allocator parameters; called before any thread starts
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 256 << 20);
    }
}

/// Runs one command line (`args[0]` is the program name, as in `std::env::args`), returning
/// the command's error instead of exiting; argument errors (and `--help`) are errors too.
pub fn run_args<I, T>(args: I) -> CliResult
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    let cli = Cli::try_parse_from(args)?;
    run(cli)
}

/// Runs one parsed command.
pub fn run(cli: Cli) -> CliResult {
    match cli.command {
        Command::Dynamics(args) => dynamics::run(args),
        Command::Robot(cmd) => robot::run(cmd),
        Command::Solve(args) => solve::run(args),
        Command::Learn(args) => learn::run_learn(args),
        Command::Evaluate(args) => learn::run_evaluate(args),
        Command::Compare(args) => compare::run(args),
        Command::Simulate(args) => simulate::run(args),
        Command::Demo(args) => demo::run(args),
        Command::Merge(args) => merge::run(args),
        Command::Plot(args) => plot::run(args),
        Command::Report(args) => report::run(args),
        Command::Validate(args) => validate::run(args),
        Command::Infer(args) => infer::run(args),
    }
}
