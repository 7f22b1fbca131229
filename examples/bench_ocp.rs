//! Benchmark: time and iterations per solve of DDP and SQP on every reference problem of
//! `tests/data/ocp_solutions.json` and `ocp_active_bounds.json`, from the default initial guess,
//! side by side with what Crocoddyl 3.2.1 + mim_solvers 0.3.0 achieved on this kind of machine
//! (the `csqp` and `boxfddp` rows of the same files). Targets: every case converged, DDP ≤ 10 ms
//! and SQP ≤ 50 ms per solve (release).
//!
//! Run: `cargo run --release --example bench_ocp`

#[path = "common/reference.rs"]
mod reference;

use moirl::ocp::{solver_by_name, SolveStatus};
use reference::problem_of;
use serde_json::Value;
use std::path::Path;
use std::time::Instant;

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    println!(
        "{:<30} | {:>9} {:>9} | {:>9} {:>9} | {:>13} {:>13}",
        "case", "DDP it", "DDP ms", "SQP it", "SQP ms", "CSQP it/ms", "BoxFDDP it/ms"
    );
    let (mut worst_ddp, mut worst_sqp, mut all_converged) = (0.0f64, 0.0f64, true);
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
            let problem = problem_of(row, root);
            let peer = |solver: &str| {
                rows.iter()
                    .find(|r| {
                        r["solver"] == solver
                            && r["q0"] == row["q0"]
                            && r["variant"] == row["variant"]
                            && r["weights"] == row["weights"]
                            && r.get("case") == row.get("case")
                    })
                    .map(|r| {
                        format!(
                            "{}/{:.0}",
                            r["iterations"],
                            r["time_s_median"].as_f64().unwrap_or(f64::NAN) * 1e3
                        )
                    })
                    .unwrap_or_else(|| "-".into())
            };
            let mut cells = Vec::new();
            for name in ["ddp", "sqp"] {
                let solver = solver_by_name(name).unwrap();
                let mut times = Vec::new();
                let mut iterations = 0;
                for _ in 0..5 {
                    let start = Instant::now();
                    let sol = solver.solve(&problem, None, &mut |_| {});
                    times.push(start.elapsed().as_secs_f64() * 1e3);
                    iterations = sol.iterations;
                    all_converged &= sol.status == SolveStatus::Converged;
                }
                times.sort_by(f64::total_cmp);
                let median = times[2];
                if name == "ddp" {
                    worst_ddp = worst_ddp.max(median);
                } else {
                    worst_sqp = worst_sqp.max(median);
                }
                cells.push((iterations, median));
            }
            println!(
                "{label:<30} | {:>9} {:>9.2} | {:>9} {:>9.2} | {:>13} {:>13}",
                cells[0].0,
                cells[0].1,
                cells[1].0,
                cells[1].1,
                peer("csqp"),
                peer("boxfddp")
            );
        }
    }
    println!(
        "\nall converged: {all_converged}; slowest DDP {worst_ddp:.2} ms (target 10), slowest SQP {worst_sqp:.2} ms (target 50)"
    );
}
