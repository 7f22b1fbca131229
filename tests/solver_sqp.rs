//! The SQP solver (Clarabel QP subproblems) against the reference optima: every `reference` row
//! of `ocp_solutions.json` and `ocp_active_bounds.json` from the default initial guess, with
//! default settings; an unreachable target; a warm start from an optimum; the observer; the
//! unscreened QP and the settings' serialisation. Run with `--nocapture` for a per-case table
//! of iterations, time and deviations.

mod common;
use common::*;
use moirl::ocp::sqp::{SqpSettings, SqpSolver};
use moirl::ocp::{OcpSolution, OcpSolver, SolveStatus};
use serde_json::Value;
use std::time::Instant;

// Tolerances at ~100× the deviations from the reference optima observed on the build machine
// (release, `--nocapture` prints them per case), so that a small bias fails.
/// Relative cost from the default guess (observed max 2.8e-8, free q0 [0.4, 1.6]; kept at the
/// reference's own precision, 1e-6, about 36× that).
const COST_TOL: f64 = 1e-6;
/// Max |q − q_ref| (rad) from the default guess (observed max 5.7e-9).
const Q_TOL: f64 = 6e-7;
/// Max |v − v_ref| (rad/s) from the default guess (observed max 2.3e-8).
const V_TOL: f64 = 2.5e-6;
/// Max |u − u_ref| (N·m) from the default guess (observed max 2.4e-7, case d).
const U_TOL: f64 = 2.5e-5;

fn reference_rows(file: &str) -> Vec<Value> {
    load_json(file)["results"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["solver"] == "reference")
        .cloned()
        .collect()
}

fn label(row: &Value) -> String {
    match row.get("case") {
        Some(c) => format!(
            "case {} ({})",
            c.as_str().unwrap(),
            row["variant"].as_str().unwrap()
        ),
        None => format!(
            "{} q0 {} {}",
            row["variant"].as_str().unwrap(),
            row["q0"],
            row["weights_label"].as_str().unwrap_or("")
        ),
    }
}

/// Max |q − q_ref|, |v − v_ref| (rad, rad/s) and |u − u_ref| (N·m); the p part of the state
/// (the previous torque) is not compared.
fn deviation(sol: &OcpSolution, row: &Value) -> (f64, f64, f64) {
    let reference = reference_trajectory(row);
    let n = reference.us[0].len();
    let (mut dq, mut dv, mut du) = (0.0f64, 0.0f64, 0.0f64);
    assert_eq!(sol.trajectory.xs.len(), reference.xs.len());
    for (x, xr) in sol.trajectory.xs.iter().zip(&reference.xs) {
        for i in 0..n {
            dq = dq.max((x[i] - xr[i]).abs());
            dv = dv.max((x[n + i] - xr[n + i]).abs());
        }
    }
    for (u, ur) in sol.trajectory.us.iter().zip(&reference.us) {
        du = du.max((u - ur).amax());
    }
    (dq, dv, du)
}

/// Solves every reference row of `file` with `solver` from the default initial guess and
/// checks status, cost, q, v and u against [`COST_TOL`], [`Q_TOL`], [`V_TOL`], [`U_TOL`], one observer call per
/// iteration and the reported KKT residual; prints a line per case.
fn check_reference_file(solver: &SqpSolver, file: &str, expected_rows: usize) {
    let rows = reference_rows(file);
    assert_eq!(rows.len(), expected_rows, "{file}");
    let mut failures = Vec::new();
    for row in &rows {
        let problem = reference_problem(row);
        let mut reports = Vec::new();
        let start = Instant::now();
        let sol = solver.solve(&problem, None, &mut |r| reports.push(*r));
        let ms = 1e3 * start.elapsed().as_secs_f64();
        let want = row["cost_recomputed"].as_f64().unwrap();
        let rel = (sol.cost - want) / want;
        let (dq, dv, du) = deviation(&sol, row);
        let tag = label(row);
        println!(
            "sqp {tag:34} {:?} {:3} it {ms:6.1} ms  cost {:.10} (rel {rel:+.1e})  max|dq| {dq:.1e} max|dv| {dv:.1e} max|du| {du:.1e}  kkt {:.1e} {:.1e} {:.1e}",
            sol.status,
            sol.iterations,
            sol.cost,
            sol.kkt.stationarity,
            sol.kkt.dynamics,
            sol.kkt.constraints
        );
        assert_eq!(
            reports.len(),
            sol.iterations,
            "{tag}: one report per iteration"
        );
        for (i, r) in reports.iter().enumerate() {
            assert_eq!(r.iteration, i + 1, "{tag}");
            assert!(
                r.cost.is_finite() && r.step > 0.0 && r.step <= 1.0,
                "{tag}: {r:?}"
            );
        }
        // b_strong's reference is a strict local minimum: a lower cost is acceptable too
        let strict_minimum = row.get("case").and_then(Value::as_str) == Some("b_strong");
        let lower = strict_minimum && rel < -1e-6;
        let ok = sol.status == SolveStatus::Converged
            && (rel.abs() <= COST_TOL || lower)
            && ((dq <= Q_TOL && dv <= V_TOL && du <= U_TOL) || lower)
            // the reported residual is OcpProblem::kkt_residual, the one the stopping test uses
            && sol.kkt.stationarity <= 1.5 * solver.settings.stationarity_tolerance
            && sol.kkt.dynamics <= 1.5 * solver.settings.feasibility_tolerance
            && sol.kkt.constraints <= 1.5 * solver.settings.feasibility_tolerance;
        if !ok {
            failures.push(format!(
                "{tag}: {:?}, rel cost {rel:.2e}, dq {dq:.2e}, dv {dv:.2e}, du {du:.2e}, {:?}",
                sol.status, sol.kkt
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn reaches_the_reference_optima_without_active_bounds() {
    check_reference_file(&SqpSolver::default(), "ocp_solutions.json", 11);
}

#[test]
fn reaches_the_reference_optima_with_active_bounds() {
    check_reference_file(&SqpSolver::default(), "ocp_active_bounds.json", 5);
}

#[test]
fn every_bound_row_in_the_qp_gives_the_same_optima() {
    // the unscreened QP (every finite bound a row, one sparsity pattern for the whole solve)
    let solver = SqpSolver::new(SqpSettings {
        bound_screening: false,
        ..SqpSettings::default()
    });
    check_reference_file(&solver, "ocp_active_bounds.json", 5);
}

#[test]
fn unreachable_target_is_not_converged() {
    let row = &reference_rows("ocp_solutions.json")[0];
    let solver = SqpSolver::default();
    for rest in [false, true] {
        let mut problem = reference_problem(row);
        problem.target.values[0] = 2.0; // the arm is 0.75 m long
        problem.target.rest = rest;
        let mut calls = 0;
        let start = Instant::now();
        let sol = solver.solve(&problem, None, &mut |_| calls += 1);
        println!(
            "sqp unreachable target (rest {rest}): {:?} after {} iterations, {:.0} ms",
            sol.status,
            sol.iterations,
            1e3 * start.elapsed().as_secs_f64()
        );
        assert_eq!(sol.status, SolveStatus::Infeasible);
        assert_eq!(calls, sol.iterations);
        assert!(sol.kkt.constraints > 1.0, "{:?}", sol.kkt);
        assert_eq!(sol.trajectory.xs.len(), problem.horizon + 1);
    }
}

#[test]
fn warm_start_from_an_optimum_converges_at_once() {
    let solver = SqpSolver::default();
    let mut rows = reference_rows("ocp_solutions.json");
    rows.extend(reference_rows("ocp_active_bounds.json"));
    for row in &rows {
        let problem = reference_problem(row);
        let warm = reference_trajectory(row);
        let sol = solver.solve(&problem, Some(&warm), &mut |_| {});
        let (dq, dv, du) = deviation(&sol, row);
        let tag = label(row);
        let want = row["cost_recomputed"].as_f64().unwrap();
        let rel = (sol.cost - want) / want;
        println!(
            "sqp warm {tag:34} {:?} {} it  rel cost {:+.1e}  dq {dq:.1e} dv {dv:.1e} du {du:.1e}",
            sol.status, sol.iterations, rel
        );
        assert_eq!(sol.status, SolveStatus::Converged, "{tag}");
        // one QP for the multipliers, at most two more to polish
        assert!(sol.iterations <= 3, "{tag}: {} iterations", sol.iterations);
        // observed max: rel cost 4.8e-11, dq 3.9e-10, dv 7.6e-10, du 7.7e-9
        assert!(
            rel.abs() <= 5e-9 && dq <= 4e-8 && dv <= 8e-8 && du <= 8e-7,
            "{tag}: rel cost {rel:e}, dq {dq:e}, dv {dv:e}, du {du:e}"
        );
    }
}

#[test]
fn malformed_warm_start_falls_back_to_the_default_guess() {
    let row = &reference_rows("ocp_solutions.json")[2];
    let problem = reference_problem(row);
    let mut warm = reference_trajectory(row);
    warm.us.pop();
    let sol = SqpSolver::default().solve(&problem, Some(&warm), &mut |_| {});
    assert_eq!(sol.status, SolveStatus::Converged);
    let (dq, dv, du) = deviation(&sol, row);
    println!("sqp malformed warm start: dq {dq:.1e} dv {dv:.1e} du {du:.1e}");
    assert!(dq <= Q_TOL && dv <= V_TOL && du <= U_TOL, "{dq} {dv} {du}");
}

#[test]
fn iteration_limit_is_a_status() {
    let row = &reference_rows("ocp_solutions.json")[0];
    let problem = reference_problem(row);
    let solver = SqpSolver::new(SqpSettings {
        max_iterations: 2,
        ..SqpSettings::default()
    });
    let mut calls = 0;
    let sol = solver.solve(&problem, None, &mut |_| calls += 1);
    assert_eq!(sol.status, SolveStatus::MaxIterations);
    assert_eq!((sol.iterations, calls), (2, 2));
    assert_eq!(solver.name(), "sqp");
}

#[test]
fn settings_round_trip_and_default_missing_fields() {
    let settings = SqpSettings::default();
    let json = serde_json::to_string(&settings).unwrap();
    let back: SqpSettings = serde_json::from_str(&json).unwrap();
    assert_eq!(back, settings);
    let partial: SqpSettings = serde_json::from_str(r#"{"max_iterations": 7}"#).unwrap();
    assert_eq!(partial.max_iterations, 7);
    assert_eq!(partial.qp_tolerance, settings.qp_tolerance);
    assert!(serde_json::from_str::<SqpSettings>(r#"{"max_iteration": 7}"#).is_err());
}

/// Timing table (release, one thread): `cargo test --release --test solver_sqp -- --ignored
/// --nocapture`. Best of 10 solves per case.
#[test]
#[ignore]
fn timing_table() {
    let solver = SqpSolver::default();
    let mut rows = reference_rows("ocp_solutions.json");
    rows.extend(reference_rows("ocp_active_bounds.json"));
    for row in &rows {
        let problem = reference_problem(row);
        let mut best = f64::INFINITY;
        let mut last = None;
        for _ in 0..10 {
            let start = Instant::now();
            let sol = solver.solve(&problem, None, &mut |_| {});
            best = best.min(1e3 * start.elapsed().as_secs_f64());
            last = Some(sol);
        }
        let sol = last.unwrap();
        let want = row["cost_recomputed"].as_f64().unwrap();
        let (dq, dv, du) = deviation(&sol, row);
        println!(
            "| {:34} | {:?} | {:3} | {best:6.1} | {:+.1e} | {dq:.1e} | {dv:.1e} | {du:.1e} |",
            label(row),
            sol.status,
            sol.iterations,
            (sol.cost - want) / want
        );
    }
}

/// Robustness on random problems (start postures within the joint limits, 1–10 windows of
/// weights spread over four decades, free or rest, URDF bounds): every solve ends with a
/// status, nearly all converge. `cargo test --release --test solver_sqp -- --ignored
/// --nocapture random_problems`.
#[test]
#[ignore]
fn random_problems_end_with_a_status() {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    let features = [
        "hand_velocity",
        "energy",
        "geodesic",
        "joint_acceleration",
        "torque_change",
        "joint_velocity",
        "torque",
    ];
    let base = [0.353, 0.0332, 0.422, 0.0751, 0.00307, 0.221, 0.00449];
    let mut counts = std::collections::BTreeMap::new();
    let (mut total, mut worst) = (0.0, 0.0f64);
    let n = 1000;
    for _ in 0..n {
        let q0 = [rng.random_range(-1.5..3.1), rng.random_range(0.0..2.6)];
        let n_windows = rng.random_range(1..=10usize);
        let weights: Vec<Vec<f64>> = (0..n_windows)
            .map(|_| {
                base.iter()
                    .map(|b| b * 10f64.powf(rng.random_range(-2.0..2.0)))
                    .collect()
            })
            .collect();
        let rest = rng.random_range(0..2) == 1;
        let problem = arm_problem(&q0, &features, &weights, 100, rest);
        let start = Instant::now();
        let sol = SqpSolver::default().solve(&problem, None, &mut |_| {});
        let ms = 1e3 * start.elapsed().as_secs_f64();
        total += ms;
        worst = worst.max(ms);
        *counts.entry(format!("{:?}", sol.status)).or_insert(0) += 1;
    }
    println!(
        "{counts:?}, mean {:.1} ms, worst {worst:.0} ms",
        total / n as f64
    );
    assert!(
        counts.get("Converged").copied().unwrap_or(0) >= 990,
        "{counts:?}"
    );
}
