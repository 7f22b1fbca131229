//! Benchmark: time and iterations per solve of DDP and SQP on every reference problem of
//! `tests/data/ocp_solutions.json` and `ocp_active_bounds.json`, from the default initial guess,
//! side by side with what Crocoddyl 3.2.1 + mim_solvers 0.3.0 achieved on this kind of machine
//! (the `csqp` and `boxfddp` rows of the same files), and the medians and ratios; then a
//! wall-time profile of one DDP and one SQP solve per case by phase
//! ([`moirl::ocp::SolveProfile`]) and the per-knot cost of the evaluations.
//!
//! Every case is solved `--repeats N` times (default 5) per solver in each of `--rounds R`
//! rounds (default 5) over all the cases, so that a slow phase of a shared machine falls on every
//! case instead of a few; printed per case and solver: the median of its R·N solves and the
//! fastest (what the machine gives when nothing else runs: the targets are for an idle
//! machine), and over the cases the median of each.
//!
//! Run: `cargo run --release --example bench_ocp [-- --solver ddp|sqp --case TEXT --repeats N
//! --rounds R --no-profile]`; for instruction counts (repeatable on a loaded machine):
//! `valgrind --tool=callgrind --toggle-collect='*OcpSolver*solve*' target/release/examples/bench_ocp
//! --solver ddp --repeats 1 --rounds 1 --no-profile --case 'free [1.5'`. `--checksum` prints,
//! per solve of the first round, the bits of the cost and KKT residual and a hash of the
//! trajectory's bits (compare two builds' outputs to check bit-identical iterates); `--trace`
//! prints every iteration of the first solve per case and solver (step, cost, KKT residual).

#[path = "common/reference.rs"]
mod reference;

use moirl::ocp::ddp::DdpSolver;
use moirl::ocp::sqp::SqpSolver;
use moirl::ocp::{solver_by_name, KnotDerivatives, OcpProblem, SolveProfile, SolveStatus};
use reference::problem_of;
use serde_json::Value;
use std::hint::black_box;
use std::path::Path;
use std::time::{Duration, Instant};

/// Prints a profile: per phase, ms per iteration and share of the solve time.
fn print_profile(name: &str, p: &SolveProfile, solves: usize) {
    let per_it = |d: Duration| d.as_secs_f64() * 1e3 / p.iterations.max(1) as f64;
    println!(
        "\n{name}: {solves} solves, {} iterations, {:.3} ms per iteration, {:.2} ms per solve",
        p.iterations,
        per_it(p.total),
        p.total.as_secs_f64() * 1e3 / solves.max(1) as f64
    );
    let mut phases = p.phases.clone();
    phases.sort_by_key(|p| std::cmp::Reverse(p.1));
    for (phase, d, count) in
        phases
            .iter()
            .copied()
            .chain(std::iter::once(("other", p.unattributed(), 0)))
    {
        println!(
            "  {phase:<46} {:>8.3} ms/it {:>5.1} %  ({count} calls)",
            per_it(d),
            100.0 * d.as_secs_f64() / p.total.as_secs_f64()
        );
    }
}

/// Median time (µs) per knot of `calc` (dynamics + cost), `calc_diff` (all derivatives) and
/// the dynamics with Jacobians alone, over the knots of `problem`'s solution.
fn knot_costs(problem: &OcpProblem) -> (f64, f64, f64) {
    let sol = DdpSolver::default().solve_profiled(problem, None).0;
    let traj = &sol.trajectory;
    let mut ws = problem.create_workspace();
    let mut kd = KnotDerivatives::new(problem);
    let mut next = vec![0.0; problem.nx()];
    let nv = problem.nv();
    let mut data = problem.dynamics.create_data();
    let (mut xn, mut fx, mut fu) = (
        vec![0.0; 2 * nv],
        nalgebra::DMatrix::zeros(2 * nv, 2 * nv),
        nalgebra::DMatrix::zeros(2 * nv, nv),
    );
    let median = |f: &mut dyn FnMut(usize)| {
        let mut samples: Vec<f64> = (0..15)
            .map(|_| {
                let start = Instant::now();
                for _ in 0..20 {
                    for k in 0..problem.horizon {
                        f(k);
                    }
                }
                start.elapsed().as_secs_f64() * 1e6 / (20 * problem.horizon) as f64
            })
            .collect();
        samples.sort_by(f64::total_cmp);
        samples[7]
    };
    let calc = median(&mut |k| {
        let l = problem
            .calc(
                &mut ws,
                k,
                traj.xs[k].as_slice(),
                traj.us[k].as_slice(),
                &mut next,
            )
            .unwrap();
        black_box(l);
    });
    let calc_diff = median(&mut |k| {
        problem
            .calc_diff(
                &mut ws,
                k,
                traj.xs[k].as_slice(),
                traj.us[k].as_slice(),
                &mut kd,
            )
            .unwrap();
        black_box(&kd);
    });
    let dynamics = median(&mut |k| {
        problem
            .dynamics
            .step_derivatives(
                &mut data,
                &traj.xs[k].as_slice()[..2 * nv],
                traj.us[k].as_slice(),
                &mut xn,
                &mut fx,
                &mut fu,
            )
            .unwrap();
        black_box(&xn);
    });
    (calc, calc_diff, dynamics)
}

/// The cost and KKT residual of a solution as bit patterns, and an FNV-1a hash of the bits of
/// every state and control of its trajectory and of its terminal multipliers.
fn solution_checksum(sol: &moirl::ocp::OcpSolution) -> String {
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    let values = sol
        .trajectory
        .xs
        .iter()
        .chain(&sol.trajectory.us)
        .flat_map(|v| v.iter().copied())
        .chain(sol.terminal_multipliers.iter().copied());
    for v in values {
        for byte in v.to_bits().to_le_bytes() {
            hash = (hash ^ u64::from(byte)).wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    format!(
        "cost {:016x} kkt {:016x} {:016x} {:016x} trajectory {hash:016x}",
        sol.cost.to_bits(),
        sol.kkt.stationarity.to_bits(),
        sol.kkt.dynamics.to_bits(),
        sol.kkt.constraints.to_bits()
    )
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let args: Vec<String> = std::env::args().collect();
    let arg = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1).cloned())
    };
    let repeats: usize = arg("--repeats").map_or(5, |r| r.parse().expect("--repeats N"));
    let case_filter = arg("--case");
    // --no-profile: only the timed solves (for callgrind: one solve per case with --repeats 1
    // --rounds 1)
    let profile = !args.iter().any(|a| a == "--no-profile");
    // --checksum: a line per solve of the first round with the bits of the cost, the KKT
    // residual and a hash of the trajectory's bits (to check that a change left the iterates
    // bit-identical)
    let checksum = args.iter().any(|a| a == "--checksum");
    // --trace: every iteration of the first solve per case and solver (step, cost, KKT)
    let trace = args.iter().any(|a| a == "--trace");
    let solvers: Vec<String> = arg("--solver").map_or(vec!["ddp".into(), "sqp".into()], |s| {
        s.split(',').map(String::from).collect()
    });
    let rounds: usize = arg("--rounds").map_or(5, |r| r.parse().expect("--rounds N"));
    // the cases, each with its recorded Crocoddyl / mim_solvers rows
    struct Case {
        label: String,
        problem: OcpProblem,
        csqp: String,
        boxfddp: String,
        csqp_ms: f64,
    }
    let mut cases = Vec::new();
    for file in ["ocp_solutions.json", "ocp_active_bounds.json"] {
        let doc: Value = serde_json::from_str(
            &std::fs::read_to_string(root.join("tests/data").join(file)).unwrap(),
        )
        .unwrap();
        let rows = doc["results"].as_array().unwrap();
        for row in rows.iter().filter(|r| r["solver"] == "reference") {
            let label = format!(
                "{} {} {}{}",
                row.get("case").and_then(|c| c.as_str()).unwrap_or(""),
                row["variant"].as_str().unwrap(),
                row["q0"],
                if row["weights"].as_array().unwrap().len() > 1 {
                    " Nw4"
                } else {
                    ""
                }
            );
            if case_filter
                .as_ref()
                .is_some_and(|f| !label.contains(f.as_str()))
            {
                continue;
            }
            let peer = |solver: &str| {
                rows.iter().find(|r| {
                    r["solver"] == solver
                        && r["q0"] == row["q0"]
                        && r["variant"] == row["variant"]
                        && r["weights"] == row["weights"]
                        && r.get("case") == row.get("case")
                })
            };
            let cell = |solver: &str| {
                peer(solver).map_or_else(
                    || "-".into(),
                    |r| {
                        format!(
                            "{}/{:.0}",
                            r["iterations"],
                            r["time_s_median"].as_f64().unwrap_or(f64::NAN) * 1e3
                        )
                    },
                )
            };
            cases.push(Case {
                label,
                problem: problem_of(row, root),
                csqp: cell("csqp"),
                boxfddp: cell("boxfddp"),
                csqp_ms: peer("csqp")
                    .and_then(|r| r["time_s_median"].as_f64())
                    .map_or(f64::NAN, |t| t * 1e3),
            });
        }
    }
    // Every case is solved `repeats` times per solver in each of `rounds` rounds over all the
    // cases, so that a slow phase of a shared machine falls on every case rather than on a
    // few: per case and solver the median of all its solves and the fastest one (the machine's
    // uncontended speed, what an idle machine gives).
    let names = ["ddp", "sqp"];
    let mut times = vec![[Vec::new(), Vec::new()]; cases.len()];
    let mut iterations = vec![[0usize; 2]; cases.len()];
    let mut all_converged = true;
    for round in 0..rounds {
        for (c, case) in cases.iter().enumerate() {
            for (s, name) in names.iter().enumerate() {
                if !solvers.iter().any(|x| x == name) {
                    continue;
                }
                let solver = solver_by_name(name).unwrap();
                for repeat in 0..repeats {
                    let first = round == 0 && repeat == 0;
                    let start = Instant::now();
                    let sol = solver.solve(&case.problem, None, &mut |it| {
                        if trace && first {
                            println!(
                                "trace {} {name}: iteration {:>3} step {:.3e} cost {:.6e} stationarity {:.2e} constraints {:.2e} dynamics {:.2e}",
                                case.label,
                                it.iteration,
                                it.step,
                                it.cost,
                                it.kkt.stationarity,
                                it.kkt.constraints,
                                it.kkt.dynamics
                            );
                        }
                    });
                    times[c][s].push(start.elapsed().as_secs_f64() * 1e3);
                    iterations[c][s] = sol.iterations;
                    all_converged &= sol.status == SolveStatus::Converged;
                    if checksum && round == 0 {
                        println!(
                            "checksum {} {name}: {}",
                            case.label,
                            solution_checksum(&sol)
                        );
                    }
                }
            }
        }
    }
    // the median (of an even count, the mean of the two middle values)
    let median = |mut v: Vec<f64>| {
        v.retain(|x| x.is_finite());
        v.sort_by(f64::total_cmp);
        match v.len() {
            0 => f64::NAN,
            n if n % 2 == 1 => v[n / 2],
            n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
        }
    };
    let fastest = |v: &[f64]| v.iter().copied().fold(f64::NAN, f64::min);
    println!(
        "{:<30} | {:>5} {:>7} {:>7} | {:>5} {:>7} {:>7} | {:>13} {:>13}",
        "case",
        "DDP",
        "median",
        "fastest",
        "SQP",
        "median",
        "fastest",
        "CSQP it/ms",
        "BoxFDDP it/ms"
    );
    println!(
        "{:<30} | {:>5} {:>7} {:>7} | {:>5} {:>7} {:>7} |",
        "", "it", "ms", "ms", "it", "ms", "ms"
    );
    // per case, per solver (DDP, SQP): the median and the fastest solve (ms)
    struct Timing {
        median: [f64; 2],
        fastest: [f64; 2],
    }
    let mut per_case = Vec::new();
    for (c, case) in cases.iter().enumerate() {
        let m = [median(times[c][0].clone()), median(times[c][1].clone())];
        let f = [fastest(&times[c][0]), fastest(&times[c][1])];
        println!(
            "{:<30} | {:>5} {:>7.2} {:>7.2} | {:>5} {:>7.2} {:>7.2} | {:>13} {:>13}",
            case.label,
            iterations[c][0],
            m[0],
            f[0],
            iterations[c][1],
            m[1],
            f[1],
            case.csqp,
            case.boxfddp
        );
        per_case.push(Timing {
            median: m,
            fastest: f,
        });
    }
    let worst = |of: &dyn Fn(&Timing) -> f64| per_case.iter().map(of).fold(f64::NAN, f64::max);
    println!(
        "\nall converged: {all_converged}; {rounds} rounds × {repeats} solves per case and solver; \
         slowest DDP {:.2} ms median, {:.2} ms fastest (target 10); slowest SQP {:.2} ms median, \
         {:.2} ms fastest (target 50)",
        worst(&|p| p.median[0]),
        worst(&|p| p.fastest[0]),
        worst(&|p| p.median[1]),
        worst(&|p| p.fastest[1]),
    );
    let over_cases = |of: &dyn Fn(usize) -> f64| median((0..cases.len()).map(of).collect());
    println!(
        "median over the cases, per solve: DDP {:.2} ms, each case's fastest {:.2} ms (target 1.5); \
         SQP {:.2} ms, each case's fastest {:.2} ms (target 7); DDP per iteration {:.3} ms (median \
         over cases); CSQP (mim_solvers, recorded) / DDP: median {:.0}×, CSQP / SQP: median {:.0}×",
        over_cases(&|c| per_case[c].median[0]),
        over_cases(&|c| per_case[c].fastest[0]),
        over_cases(&|c| per_case[c].median[1]),
        over_cases(&|c| per_case[c].fastest[1]),
        over_cases(&|c| per_case[c].median[0] / iterations[c][0].max(1) as f64),
        over_cases(&|c| cases[c].csqp_ms / per_case[c].median[0]),
        over_cases(&|c| cases[c].csqp_ms / per_case[c].median[1]),
    );
    if profile {
        let (mut ddp_profile, mut sqp_profile) = (SolveProfile::default(), SolveProfile::default());
        for case in &cases {
            if solvers.iter().any(|s| s == "ddp") {
                ddp_profile.merge(&DdpSolver::default().solve_profiled(&case.problem, None).1);
            }
            if solvers.iter().any(|s| s == "sqp") {
                sqp_profile.merge(&SqpSolver::default().solve_profiled(&case.problem, None).1);
            }
        }
        print_profiles(&solvers, &ddp_profile, &sqp_profile, cases.len());
        if let Some(case) = cases.first() {
            print_knot_costs(&case.problem);
        }
    }
}

/// The wall-time profiles of one DDP and one SQP solve per case, phases summed over the cases.
fn print_profiles(solvers: &[String], ddp: &SolveProfile, sqp: &SolveProfile, cases: usize) {
    // where an iteration goes: one profiled solve per case, phases summed over the cases
    println!("\nprofile (one solve per case, phases summed over the cases; wall time)");
    if solvers.iter().any(|s| s == "ddp") {
        print_profile("DDP", ddp, cases);
    }
    if solvers.iter().any(|s| s == "sqp") {
        print_profile("SQP", sqp, cases);
    }
}

/// The per-knot cost of the evaluations on `problem`'s solution.
fn print_knot_costs(problem: &OcpProblem) {
    let (calc, calc_diff, dynamics) = knot_costs(problem);
    println!(
        "\nper knot (first case, median): calc {calc:.2} µs, calc_diff {calc_diff:.2} µs \
         (of which dynamics with Jacobians {dynamics:.2} µs, cost derivatives and \
         assembly {:.2} µs)",
        calc_diff - dynamics
    );
}
