//! Benchmark: what the solution sensitivities cost against one solve, on every reference DOC
//! (DDP solutions): the set-up (multipliers, exact Hessian blocks, factorisation of the KKT
//! matrix), the forward form for every weight (N_w × 7 trajectory derivatives), and the adjoint
//! gradient of the IRL merit with respect to every parameter. Target: all N_w × 7 weight
//! sensitivities of a 100-knot arm DOC in less time than one solve.
//!
//! Run: `cargo run --release --example bench_sensitivity [-- --case TEXT --repeats N
//! --setup-only]`. For instruction counts (repeatable on a loaded machine), `--setup-only` runs
//! one solve and N set-ups per case and prints nothing but the labels:
//! `valgrind --tool=callgrind --toggle-collect='*SolutionSensitivity*new*'
//! target/release/examples/bench_sensitivity --setup-only --repeats 1 --case 'free [1.5'`.

#[path = "common/reference.rs"]
mod reference;

use moirl::ocp::sensitivity::{Parameter, SensitivitySettings, SolutionSensitivity};
use moirl::ocp::{solver_by_name, SolveStatus};
use nalgebra::DVector;
use reference::{problem_of, reference_rows};
use std::path::Path;
use std::time::Instant;

/// Median of `runs` timings (ms) of `f`.
fn median_ms(runs: usize, mut f: impl FnMut()) -> f64 {
    let mut t: Vec<f64> = (0..runs)
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[runs / 2]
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
    let setup_only = args.iter().any(|a| a == "--setup-only");
    let settings = SensitivitySettings::default();
    let solver = solver_by_name("ddp").unwrap();
    println!(
        "{:<30} | {:>8} | {:>8} {:>8} {:>9} {:>8} | {:>6} | {:>8}",
        "case", "solve ms", "setup ms", "per θ ms", "weights ms", "adjoint", "KKT n", "ratio"
    );
    let mut ratios = Vec::new();
    for file in ["ocp_solutions.json", "ocp_active_bounds.json"] {
        for (label, row) in reference_rows(root, file) {
            if case_filter
                .as_ref()
                .is_some_and(|c| !label.contains(c.as_str()))
            {
                continue;
            }
            let problem = problem_of(&row, root);
            let sol = solver.solve(&problem, None, &mut |_| {});
            if sol.status != SolveStatus::Converged {
                println!("{label:<30} | not converged");
                continue;
            }
            if setup_only {
                for _ in 0..repeats {
                    SolutionSensitivity::new(&problem, &sol, &settings).unwrap();
                }
                println!("{label}");
                continue;
            }
            let solve_ms = median_ms(repeats, || {
                solver.solve(&problem, None, &mut |_| {});
            });
            let setup_ms = median_ms(repeats, || {
                SolutionSensitivity::new(&problem, &sol, &settings).unwrap();
            });
            let sens = SolutionSensitivity::new(&problem, &sol, &settings).unwrap();
            let weights: Vec<Parameter> = sens
                .parameters()
                .into_iter()
                .filter(|p| matches!(p, Parameter::Weight { .. }))
                .collect();
            let forward_ms = median_ms(repeats, || {
                for &p in &weights {
                    sens.tangent(p).unwrap();
                }
            });
            let dm: Vec<DVector<f64>> = sol
                .trajectory
                .xs
                .iter()
                .map(|x| x.rows(0, 2 * problem.nv()).into_owned())
                .collect();
            let adjoint_ms = median_ms(repeats, || {
                sens.gradient(&dm, &[]).unwrap();
            });
            // every weight's trajectory derivative, set-up included, against one solve
            let ratio = (setup_ms + forward_ms) / solve_ms;
            ratios.push(ratio);
            println!(
                "{label:<30} | {solve_ms:>8.2} | {setup_ms:>8.2} {:>8.3} {:>9.2} {adjoint_ms:>8.3} | {:>6} | {ratio:>8.2}",
                forward_ms / weights.len() as f64,
                setup_ms + forward_ms,
                sens.kkt_order(),
            );
        }
    }
    if ratios.is_empty() {
        return;
    }
    ratios.sort_by(f64::total_cmp);
    println!(
        "\n(set-up + all weights) / one solve: median {:.2}, worst {:.2} (target < 1)",
        ratios[ratios.len() / 2],
        ratios[ratios.len() - 1]
    );
}
