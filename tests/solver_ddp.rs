//! The constrained DDP solver against the reference optima (`ocp_solutions.json`,
//! `ocp_active_bounds.json`), from the default initial guess and from warm starts; an
//! unreachable target; the observer; no allocation in the iteration loop; buffers kept across
//! solves (the same bits as fresh ones, fewer allocations); random problems.
//!
//! Per-case iterations and times: `cargo test --release --test solver_ddp -- --nocapture`.

mod common;
use common::*;
use moirl::ocp::ddp::{DdpSettings, DdpSolver};
use moirl::ocp::{OcpProblem, OcpSolution, OcpSolver, SolveStatus, Trajectory};
use serde_json::Value;
use std::cell::Cell;

// Allocations counted per thread, so that tests running in parallel do not disturb each other.
struct CountingAllocator;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

unsafe impl std::alloc::GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: std::alloc::Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        unsafe { std::alloc::System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: std::alloc::Layout) {
        unsafe { std::alloc::System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

// Tolerances at ~100× the deviations from the reference optima observed on the build machine
// (release, `--nocapture` prints them per case), so that a small bias fails.
/// Relative cost from the default guess (observed max 4.8e-11, case c).
const COST_TOL: f64 = 5e-9;
/// Max |q − q_ref|, |v − v_ref| (rad, rad/s) from the default guess (observed max 5.4e-8).
const QV_TOL: f64 = 5e-6;
/// Max |u − u_ref| (N·m) from the default guess (observed max 1.1e-7).
const U_TOL: f64 = 1e-5;

fn allocations() -> usize {
    ALLOCATIONS.with(|c| c.get())
}

/// Largest deviations from the reference: (relative cost, max |q, v|, max |u|).
fn deviations(
    sol: &OcpSolution,
    row: &Value,
    reference: &Trajectory,
    nv: usize,
) -> (f64, f64, f64) {
    let cost_ref = row["cost_recomputed"].as_f64().unwrap();
    let mut dqv: f64 = 0.0;
    for (a, b) in sol.trajectory.xs.iter().zip(&reference.xs) {
        for i in 0..2 * nv {
            dqv = dqv.max((a[i] - b[i]).abs());
        }
    }
    let du = sol
        .trajectory
        .us
        .iter()
        .zip(&reference.us)
        .fold(0.0_f64, |m, (a, b)| m.max((a - b).amax()));
    ((sol.cost - cost_ref) / cost_ref, dqv, du)
}

/// Solves with the default settings from the default guess; the best time of 5 runs (s).
fn timed_solve(problem: &OcpProblem) -> (OcpSolution, f64) {
    let solver = DdpSolver::default();
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let t = std::time::Instant::now();
        let _ = solver.solve(problem, None, &mut |_| {});
        best = best.min(t.elapsed().as_secs_f64());
    }
    let mut calls = 0;
    let sol = solver.solve(problem, None, &mut |_| calls += 1);
    assert_eq!(
        calls, sol.iterations,
        "the observer is called once per iteration"
    );
    (sol, best)
}

fn check_reference_rows(file: &str, strict_minimum_cases: &[&str]) {
    println!("{file}: case | status | iterations | time (best of 5) | rel. cost | max|q,v| | max|u| | KKT (stat, dyn, cons)");
    let mut total = 0.0;
    for (label, row) in reference_rows(file) {
        let problem = reference_problem(&row);
        let reference = reference_trajectory(&row);
        let (sol, time) = timed_solve(&problem);
        total += time;
        let (dcost, dqv, du) = deviations(&sol, &row, &reference, problem.nv());
        println!(
            "  {label:34} {:?} {:3} it {:6.2} ms  cost {dcost:+.1e}  q,v {dqv:.1e}  u {du:.1e}  kkt {:.1e} {:.1e} {:.1e}",
            sol.status,
            sol.iterations,
            time * 1e3,
            sol.kkt.stationarity,
            sol.kkt.dynamics,
            sol.kkt.constraints
        );
        assert_eq!(sol.status, SolveStatus::Converged, "{label}");
        // the KKT residual of OcpProblem::kkt_residual at the returned point and multipliers
        assert!(sol.kkt.stationarity < 1e-7, "{label}: {:?}", sol.kkt);
        assert!(
            sol.kkt.dynamics < 1e-9 && sol.kkt.constraints < 1e-8,
            "{label}: {:?}",
            sol.kkt
        );
        let case = row.get("case").and_then(|c| c.as_str()).unwrap_or("");
        if strict_minimum_cases.contains(&case) && dcost < -1e-6 {
            // a strict local minimum as reference: a lower-cost optimum is acceptable
            println!("  {label}: lower-cost optimum than the reference ({dcost:+.2e})");
            continue;
        }
        assert!(
            dcost.abs() <= COST_TOL,
            "{label}: relative cost error {dcost:e}"
        );
        assert!(
            dqv <= QV_TOL,
            "{label}: max |q − q_ref|, |v − v_ref| = {dqv:e}"
        );
        assert!(du <= U_TOL, "{label}: max |u − u_ref| = {du:e} N·m");
    }
    println!("  total {:.1} ms", total * 1e3);
}

#[test]
fn reaches_the_reference_optima() {
    check_reference_rows("ocp_solutions.json", &[]);
}

#[test]
fn reaches_the_reference_optima_with_active_bounds() {
    check_reference_rows("ocp_active_bounds.json", &["b_strong"]);
}

/// The secant correction of the Gauss–Newton blocks (`DdpSettings::secant_correction`, on by
/// default) shortens the linear tail of the iteration: on every reference DOC it reaches the
/// reference optimum in at most the iterations of the solve without it, and in fewer over all
/// (observed 150 against 173: b_strong 26 → 22, free (1.5, 2.0) 9 → 7).
#[test]
fn the_secant_correction_reaches_the_optima_in_fewer_iterations() {
    let with = DdpSolver::default();
    assert!(with.settings.secant_correction);
    let without = DdpSolver::new(DdpSettings {
        secant_correction: false,
        ..DdpSettings::default()
    });
    let (mut total_with, mut total_without) = (0, 0);
    for file in ["ocp_solutions.json", "ocp_active_bounds.json"] {
        for (label, row) in reference_rows(file) {
            let problem = reference_problem(&row);
            let reference = reference_trajectory(&row);
            let a = with.solve(&problem, None, &mut |_| {});
            let b = without.solve(&problem, None, &mut |_| {});
            println!(
                "  {label:34} {} it with the secant correction, {} without",
                a.iterations, b.iterations
            );
            assert_eq!(a.status, SolveStatus::Converged, "{label}");
            assert_eq!(b.status, SolveStatus::Converged, "{label}");
            assert!(a.iterations <= b.iterations, "{label}");
            let (dcost, dqv, du) = deviations(&a, &row, &reference, problem.nv());
            let lower =
                row.get("case").and_then(|c| c.as_str()) == Some("b_strong") && dcost < -1e-6;
            assert!(
                lower || (dcost.abs() <= COST_TOL && dqv <= QV_TOL && du <= U_TOL),
                "{label}: cost {dcost:e}, q,v {dqv:e}, u {du:e}"
            );
            let (_, dqv_ab, du_ab) = deviations(&a, &row, &b.trajectory, problem.nv());
            assert!(
                dqv_ab <= 1e-6 && du_ab <= 1e-5,
                "{label}: the two optima differ"
            );
            total_with += a.iterations;
            total_without += b.iterations;
        }
    }
    println!("  total {total_with} iterations with, {total_without} without");
    assert!(total_with < total_without);
}

#[test]
fn warm_start_at_the_reference_converges_at_once() {
    let solver = DdpSolver::default();
    for file in ["ocp_solutions.json", "ocp_active_bounds.json"] {
        for (label, row) in reference_rows(file) {
            let problem = reference_problem(&row);
            let reference = reference_trajectory(&row);
            let sol = solver.solve(&problem, Some(&reference), &mut |_| {});
            let (dcost, dqv, du) = deviations(&sol, &row, &reference, problem.nv());
            println!(
                "  warm {label:34} {:?} {} it  cost {dcost:+.1e}  q,v {dqv:.1e}  u {du:.1e}",
                sol.status, sol.iterations
            );
            assert_eq!(sol.status, SolveStatus::Converged, "{label}");
            assert!(
                sol.iterations <= 2,
                "{label}: {} iterations",
                sol.iterations
            );
            // observed max: cost 1.9e-12, q,v 8.3e-12, u 1.1e-11
            assert!(
                dcost.abs() <= 2e-10 && dqv <= 1e-9 && du <= 1e-9,
                "{label}: cost {dcost:e}, q,v {dqv:e}, u {du:e}"
            );
        }
    }
}

#[test]
fn warm_start_with_gaps_and_a_misfit_warm_start() {
    let (_, row) = reference_rows("ocp_solutions.json").remove(5); // rest (0, 0.5)
    let problem = reference_problem(&row);
    let reference = reference_trajectory(&row);
    let solver = DdpSolver::default();
    // states that are not a rollout of the controls: FDDP closes the gaps
    let mut gappy = reference.clone();
    for (k, x) in gappy.xs.iter_mut().enumerate().skip(1) {
        x[0] += 0.05 * (k as f64 * 0.1).sin();
        x[3] -= 0.1;
    }
    for u in gappy.us.iter_mut() {
        u[1] += 0.3;
    }
    let sol = solver.solve(&problem, Some(&gappy), &mut |_| {});
    let (dcost, dqv, du) = deviations(&sol, &row, &reference, problem.nv());
    println!("  gappy warm start: cost {dcost:+.1e}  q,v {dqv:.1e}  u {du:.1e}");
    assert_eq!(sol.status, SolveStatus::Converged);
    assert!(
        // observed: cost 5.3e-12, q,v 9.6e-10, u 7.1e-10
        dcost.abs() <= 5e-10 && dqv <= 1e-7 && du <= 1e-7,
        "{dcost} {dqv} {du}"
    );
    assert!(sol.kkt.dynamics < 1e-9);
    // a warm start of the wrong size is ignored
    let misfit = Trajectory {
        xs: reference.xs[..10].to_vec(),
        us: reference.us[..10].to_vec(),
    };
    let sol = solver.solve(&problem, Some(&misfit), &mut |_| {});
    assert_eq!(sol.status, SolveStatus::Converged);
    // states of the wrong size: the controls are rolled out
    let no_states = Trajectory {
        xs: vec![],
        us: reference.us.clone(),
    };
    let sol = solver.solve(&problem, Some(&no_states), &mut |_| {});
    assert_eq!(sol.status, SolveStatus::Converged);
    assert!(sol.iterations <= 2);
}

#[test]
fn target_out_of_reach_is_infeasible() {
    let (_, row) = reference_rows("ocp_solutions.json").remove(0);
    for rest in [false, true] {
        let mut row = row.clone();
        row["variant"] = Value::from(if rest { "rest" } else { "free" });
        let mut problem = reference_problem(&row);
        problem.target.values[0] = 2.0; // the arm is 0.75 m long
        let mut calls = 0;
        let sol = DdpSolver::default().solve(&problem, None, &mut |_| calls += 1);
        println!(
            "  hand x = 2 m, rest = {rest}: {:?} after {} iterations, violation {:.3} m",
            sol.status, sol.iterations, sol.kkt.constraints
        );
        assert_eq!(sol.status, SolveStatus::Infeasible);
        assert_eq!(calls, sol.iterations);
        assert!(sol.kkt.constraints > 1.0);
        assert!(sol
            .trajectory
            .us
            .iter()
            .all(|u| u.iter().all(|v| v.is_finite())));
    }
}

#[test]
fn observer_sees_every_iteration_in_order() {
    let (_, row) = reference_rows("ocp_active_bounds.json").remove(0); // case a
    let problem = reference_problem(&row);
    let mut reports = vec![];
    let sol = DdpSolver::default().solve(&problem, None, &mut |r| reports.push(*r));
    assert_eq!(reports.len(), sol.iterations);
    for (i, r) in reports.iter().enumerate() {
        assert_eq!(r.iteration, i + 1);
        assert!(r.cost.is_finite() && (0.0..=1.0).contains(&r.step));
    }
    let last = reports.last().unwrap();
    assert!((last.cost - sol.cost).abs() <= 1e-12 * sol.cost);
    assert!(last.kkt.stationarity < 1e-7 && last.kkt.constraints < 1e-8);
    // limited iterations: a status, the observer still called every time
    let short = DdpSolver::new(DdpSettings {
        max_iterations: 3,
        ..Default::default()
    });
    let mut calls = 0;
    let sol = short.solve(&problem, None, &mut |_| calls += 1);
    assert_eq!(sol.status, SolveStatus::MaxIterations);
    assert_eq!((sol.iterations, calls), (3, 3));
}

#[test]
fn iteration_loop_does_not_allocate() {
    // allocations happen while setting up and finishing a solve, not per iteration
    for (label, row) in reference_rows("ocp_active_bounds.json") {
        let problem = reference_problem(&row);
        // a first solve leaves this thread a buffer set of the problem's dimensions
        let _ = DdpSolver::default().solve(&problem, None, &mut |_| {});
        let counts: Vec<usize> = [2, 4, 6]
            .iter()
            .map(|&max_iterations| {
                let solver = DdpSolver::new(DdpSettings {
                    max_iterations,
                    ..Default::default()
                });
                let before = allocations();
                let sol = solver.solve(&problem, None, &mut |_| {});
                assert_eq!(sol.iterations, max_iterations);
                allocations() - before
            })
            .collect();
        assert!(
            counts.windows(2).all(|w| w[0] == w[1]),
            "{label}: allocations after 2, 4, 6 iterations: {counts:?}"
        );
    }
}

/// Every bit of a solution: status, iterations, cost, KKT residual, trajectory, terminal
/// multipliers.
fn solution_bits(sol: &OcpSolution) -> (SolveStatus, Vec<u64>) {
    let mut bits = vec![sol.iterations as u64];
    bits.extend(
        [
            sol.cost,
            sol.kkt.stationarity,
            sol.kkt.dynamics,
            sol.kkt.constraints,
        ]
        .map(f64::to_bits),
    );
    let t = &sol.trajectory;
    bits.extend(
        t.xs.iter()
            .chain(&t.us)
            .flat_map(|v| v.iter())
            .chain(&sol.terminal_multipliers)
            .map(|v| v.to_bits()),
    );
    (sol.status, bits)
}

#[test]
fn kept_buffers_give_the_bits_of_fresh_ones() {
    // One solver, one thread: every reference problem (free: one terminal equality, rest:
    // three, so the kept buffer sets of two dimensions alternate), a warm start from the
    // previous problem's solution and a solve stopped after 3 iterations in between, so that
    // each solve starts from buffers an unlike solve left. Each must equal, bit for bit, the
    // same solve on a new thread (whose first solve allocates its buffers).
    let rows: Vec<(String, Value)> = ["ocp_solutions.json", "ocp_active_bounds.json"]
        .iter()
        .flat_map(|f| reference_rows(f))
        .collect();
    let problems: Vec<OcpProblem> = rows.iter().map(|(_, r)| reference_problem(r)).collect();
    let short = DdpSettings {
        max_iterations: 3,
        ..Default::default()
    };
    let fresh = |i: usize, warm: Option<Trajectory>, settings: DdpSettings| {
        let problem = reference_problem(&rows[i].1);
        std::thread::spawn(move || {
            solution_bits(&DdpSolver::new(settings).solve(&problem, warm.as_ref(), &mut |_| {}))
        })
        .join()
        .unwrap()
    };
    let solver = DdpSolver::default();
    let short_solver = DdpSolver::new(short.clone());
    let mut previous: Option<OcpSolution> = None;
    for (i, (label, _)) in rows.iter().enumerate() {
        let cold = solver.solve(&problems[i], None, &mut |_| {});
        assert_eq!(
            solution_bits(&cold),
            fresh(i, None, DdpSettings::default()),
            "{label}"
        );
        let stopped = short_solver.solve(&problems[i], None, &mut |_| {});
        assert_eq!(
            solution_bits(&stopped),
            fresh(i, None, short.clone()),
            "{label}, 3 it"
        );
        if let Some(prev) = previous {
            let warm = solver.solve(&problems[i], Some(&prev.trajectory), &mut |_| {});
            assert_eq!(
                solution_bits(&warm),
                fresh(i, Some(prev.trajectory.clone()), DdpSettings::default()),
                "{label}, warm"
            );
        }
        previous = Some(cold);
    }
}

#[test]
fn a_second_solve_of_the_same_dimensions_reuses_the_buffers() {
    // on a new thread (no kept buffers): the first solve allocates its ≈ 50 buffers per knot,
    // the second of the same dimensions (another start posture) keeps them
    let rows = reference_rows("ocp_solutions.json");
    let (a, b) = (reference_problem(&rows[0].1), reference_problem(&rows[1].1));
    assert_eq!((a.horizon, a.n_terminal()), (b.horizon, b.n_terminal()));
    let (first, second) = std::thread::spawn(move || {
        let solver = DdpSolver::default();
        let before = allocations();
        let sa = solver.solve(&a, None, &mut |_| {});
        let first = allocations() - before;
        let before = allocations();
        let sb = solver.solve(&b, None, &mut |_| {});
        let second = allocations() - before;
        assert_eq!(
            (sa.status, sb.status),
            (SolveStatus::Converged, SolveStatus::Converged)
        );
        (first, second)
    })
    .join()
    .unwrap();
    println!("allocations: first solve {first}, second {second}");
    assert!(
        second * 4 < first,
        "allocations: first solve {first}, second {second}"
    );
}

#[test]
fn buffers_kept_for_another_horizon_give_the_bits_of_fresh_ones() {
    // One thread solves reference problems at horizons 100, 80, 120, 90 and 100 in turn, so
    // that each solve fits a set kept for another horizon (cut, extended, ...); each must
    // equal, bit for bit, the same solve on a new thread. Then, on a new thread, a solve after
    // one of another horizon allocates far less than the first.
    let rows = reference_rows("ocp_solutions.json");
    let solver = DdpSolver::default();
    for (k, t) in [100, 80, 120, 90, 100].into_iter().enumerate() {
        let row = rows[k % rows.len()].1.clone();
        let here = solver.solve(&reference_problem_with_horizon(&row, t), None, &mut |_| {});
        assert_eq!(here.status, SolveStatus::Converged, "T = {t}");
        let fresh = std::thread::spawn(move || {
            let problem = reference_problem_with_horizon(&row, t);
            solution_bits(&DdpSolver::default().solve(&problem, None, &mut |_| {}))
        })
        .join()
        .unwrap();
        assert_eq!(solution_bits(&here), fresh, "T = {t}");
    }
    let (a, b) = (
        reference_problem_with_horizon(&rows[0].1, 100),
        reference_problem_with_horizon(&rows[1].1, 90),
    );
    let (first, second) = std::thread::spawn(move || {
        let solver = DdpSolver::default();
        let before = allocations();
        solver.solve(&a, None, &mut |_| {});
        let first = allocations() - before;
        let before = allocations();
        solver.solve(&b, None, &mut |_| {});
        (first, allocations() - before)
    })
    .join()
    .unwrap();
    println!("allocations: first solve (T = 100) {first}, second (T = 90) {second}");
    assert!(
        second * 4 < first,
        "allocations: first solve {first}, second {second}"
    );
}

/// A random problem: start posture within (−1.5, 3.0) × (0.05, 2.5) rad, free or rest, 1–4
/// windows of the uniform weights each scaled by 10^U(−1.5, 1.5).
fn random_problem(rng: &mut impl rand::RngExt, base: &Value) -> OcpProblem {
    let w0 = vec_of(&base["weights"][0]);
    let mut row = base.clone();
    row["q0"] = serde_json::json!([rng.random_range(-1.5..3.0), rng.random_range(0.05..2.5)]);
    row["variant"] = Value::from(if rng.random_bool(0.5) { "rest" } else { "free" });
    let windows = rng.random_range(1..=4);
    let weights: Vec<Vec<f64>> = (0..windows)
        .map(|_| {
            w0.iter()
                .map(|w| w * 10f64.powf(rng.random_range(-1.5..1.5)))
                .collect()
        })
        .collect();
    row["weights"] = serde_json::json!(weights);
    reference_problem(&row)
}

fn random_problems(n: usize) {
    use rand::SeedableRng;
    let (_, base) = reference_rows("ocp_solutions.json").remove(0);
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    let solver = DdpSolver::default();
    let mut converged = 0;
    let mut iterations = vec![];
    let start = std::time::Instant::now();
    for _ in 0..n {
        let problem = random_problem(&mut rng, &base);
        let sol = solver.solve(&problem, None, &mut |_| {});
        assert!(sol.iterations <= DdpSettings::default().max_iterations);
        converged += usize::from(sol.status == SolveStatus::Converged);
        iterations.push(sol.iterations);
    }
    iterations.sort_unstable();
    println!(
        "  {n} random problems: {converged} converged, iterations median {} / max {}, {:.2} s",
        iterations[n / 2],
        iterations[n - 1],
        start.elapsed().as_secs_f64()
    );
    assert!(converged * 100 >= 97 * n, "{converged} of {n} converged");
}

#[test]
fn random_start_postures_and_weights_end_with_a_status() {
    random_problems(100);
}

/// The issue's 1,000 random problems (about 8 s in release):
/// `cargo test --release --test solver_ddp -- --ignored`.
#[test]
#[ignore]
fn thousand_random_problems_end_with_a_status() {
    random_problems(1000);
}

#[test]
fn settings_defaults_and_serde() {
    let solver = DdpSolver::default();
    assert_eq!(solver.name(), "ddp");
    let defaults = DdpSettings::default();
    assert_eq!(defaults.stationarity_tolerance, 1e-8);
    let partial: DdpSettings = serde_json::from_str(r#"{"max_iterations": 50}"#).unwrap();
    assert_eq!(partial.max_iterations, 50);
    assert_eq!(partial.penalty_bound, defaults.penalty_bound);
    let text = serde_json::to_string(&defaults).unwrap();
    assert_eq!(
        serde_json::from_str::<DdpSettings>(&text).unwrap(),
        defaults
    );
    assert!(serde_json::from_str::<DdpSettings>(r#"{"max_iteration": 5}"#).is_err());
}
