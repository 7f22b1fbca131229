//! `moirl solve`: solve one DOC problem file and print (or write) the solution as JSON:
//! `status`, `iterations`, `cost`, `kkt` (stationarity, dynamics, constraints), `xs` (rows
//! `[q…, v…]`, knots 0…T), `us` (rows, knots 0…T−1), `time_s` (wall time of the solve). A solve
//! that does not converge (infeasible, iteration limit, numerical failure) still writes its
//! JSON, then exits non-zero with the status.

use super::CliResult;
use clap::Args;
use moirl::ocp::{solver_by_name, OcpProblem, SolveStatus};
use moirl::output::write_atomically;
use serde_json::json;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `moirl solve`.
#[derive(Args, Debug)]
pub struct SolveArgs {
    /// The TOML problem file.
    #[arg(long)]
    problem: PathBuf,
    /// The solver: ddp or sqp.
    #[arg(long, default_value = "sqp")]
    solver: String,
    /// Write the JSON here (atomically) instead of stdout.
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Runs `moirl solve`: one DOC, its solution as JSON.
pub fn run(args: SolveArgs) -> CliResult {
    let problem = OcpProblem::from_toml_file(&args.problem)?;
    for w in &problem.dynamics.model().warnings {
        eprintln!("warning: {w}");
    }
    let solver = solver_by_name(&args.solver).map_err(|e| format!("--solver: {e}"))?;
    let start = Instant::now();
    let solution = solver.solve(&problem, None, &mut |_| {});
    let time_s = start.elapsed().as_secs_f64();
    let n = problem.nv();
    let xs: Vec<Vec<f64>> = solution
        .trajectory
        .xs
        .iter()
        .map(|x| x.as_slice()[..2 * n].to_vec())
        .collect();
    let us: Vec<Vec<f64>> = solution
        .trajectory
        .us
        .iter()
        .map(|u| u.as_slice().to_vec())
        .collect();
    let doc = json!({
        "solver": solver.name(),
        "status": solution.status,
        "iterations": solution.iterations,
        "cost": solution.cost,
        "kkt": solution.kkt,
        "xs": xs,
        "us": us,
        "terminal_multipliers": solution.terminal_multipliers,
        "time_s": time_s,
    });
    let text = serde_json::to_string_pretty(&doc)?;
    let written = match &args.out {
        Some(path) => {
            write_atomically(path, text.as_bytes())?;
            path.display().to_string()
        }
        None => {
            println!("{text}");
            "stdout".to_string()
        }
    };
    if solution.status != SolveStatus::Converged {
        // the JSON is there for inspection; the exit status says it is not a solution
        return Err(format!(
            "{}: the {} solve ended with status {:?} after {} iterations (KKT: stationarity {:.2e}, dynamics {:.2e}, constraints {:.2e}); its last iterate is written to {written}",
            args.problem.display(),
            solver.name(),
            solution.status,
            solution.iterations,
            solution.kkt.stationarity,
            solution.kkt.dynamics,
            solution.kkt.constraints,
        )
        .into());
    }
    Ok(())
}
