//! `moirl solve`: solve one DOC problem file and print (or write) the solution as JSON:
//! `status`, `iterations`, `cost`, `kkt` (stationarity, dynamics, constraints), `xs` (rows
//! `[q…, v…]`, knots 0…T), `us` (rows, knots 0…T−1), `time_s` (wall time of the solve).
//!
//! With `--sensitivities`, a converged solution also gets a `sensitivities` object (see
//! [`moirl::ocp::sensitivity`]): `weights.dxs[s][i][k][j] = ∂x_k[j]/∂W[s][i]`,
//! `target.dxs[a][k][j] = ∂x_k[j]/∂value_a`, `q0.dxs[m][k][j] = ∂x_k[j]/∂q0[m]` over the (q, v)
//! entries j of the knots k = 0…T, the `weakly_active` and `strongly_active` bounds, and
//! `time_s`. A solve that does not converge (infeasible, iteration limit, numerical failure)
//! still writes its JSON, then exits non-zero with the status; so does a solution whose
//! sensitivities cannot be computed (the reason on one line, no sensitivities).

use super::CliResult;
use clap::Args;
use moirl::ocp::sensitivity::{Parameter, SensitivitySettings, SolutionSensitivity};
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
    /// Add the derivatives of the solution's states with respect to every weight, the target
    /// and the start posture (`sensitivities` in the JSON).
    #[arg(long)]
    sensitivities: bool,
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
    let mut doc = json!({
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
    let mut sensitivity_failure: Option<String> = None;
    if solution.status == SolveStatus::Converged && args.sensitivities {
        match sensitivities_json(&problem, &solution) {
            Ok(v) => doc["sensitivities"] = v,
            Err(e) => sensitivity_failure = Some(e.to_string()),
        }
    }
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
            "{}: the {} solve ended with status {:?} after {} iterations (KKT: stationarity {:.2e}, dynamics {:.2e}, constraints {:.2e}); its last iterate is written to {written}{}",
            args.problem.display(),
            solver.name(),
            solution.status,
            solution.iterations,
            solution.kkt.stationarity,
            solution.kkt.dynamics,
            solution.kkt.constraints,
            if args.sensitivities { "; no sensitivities" } else { "" },
        )
        .into());
    }
    match sensitivity_failure {
        Some(reason) => Err(format!("{}: {reason}", args.problem.display()).into()),
        None => Ok(()),
    }
}

/// The `sensitivities` object of a converged solution (module doc).
fn sensitivities_json(
    problem: &OcpProblem,
    solution: &moirl::ocp::OcpSolution,
) -> Result<serde_json::Value, moirl::error::SensitivityError> {
    let start = Instant::now();
    let sens = SolutionSensitivity::new(problem, solution, &SensitivitySettings::default())?;
    let n = problem.nv();
    let dxs = |p: Parameter| -> Result<Vec<Vec<f64>>, moirl::error::SensitivityError> {
        Ok(sens
            .tangent(p)?
            .xs
            .iter()
            .map(|x| x.as_slice()[..2 * n].to_vec())
            .collect())
    };
    let weights = (0..problem.weights.n_windows())
        .map(|window| {
            (0..problem.weights.n_features())
                .map(|feature| dxs(Parameter::Weight { window, feature }))
                .collect::<Result<Vec<_>, _>>()
        })
        .collect::<Result<Vec<_>, _>>()?;
    let target = (0..sens.n_target())
        .map(|coordinate| dxs(Parameter::Target { coordinate }))
        .collect::<Result<Vec<_>, _>>()?;
    let q0 = (0..n)
        .map(|joint| dxs(Parameter::StartPosture { joint }))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(json!({
        "weights": {"features": problem.features.names(), "dxs": weights},
        "target": {"dxs": target},
        "q0": {"dxs": q0},
        "weakly_active": sens.weakly_active(),
        "strongly_active": sens.strongly_active(),
        "stationarity": sens.stationarity(),
        "time_s": start.elapsed().as_secs_f64(),
    }))
}
