//! Benchmark: N solves of one problem file from the default guess, each timed on its own; prints
//! one JSON line `{"solver", "solves", "min_s", "median_s", "iterations", "cost"}`. The Rust side
//! of `python/examples/bench_solve.py`, which times the same solves called from Python.
//!
//! Run: `cargo run --release --example bench_solve -- examples/reach.toml 200 ddp`

use moirl::ocp::{solver_by_name, OcpProblem};
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let path = args.get(1).map_or("examples/reach.toml", |s| s.as_str());
    let n: usize = args.get(2).map_or(Ok(200), |s| s.parse())?;
    let solver = solver_by_name(args.get(3).map_or("ddp", |s| s.as_str()))?;
    let problem = OcpProblem::from_toml_file(path)?;
    let mut times = Vec::with_capacity(n);
    let mut last = None;
    for _ in 0..n.max(1) {
        let start = Instant::now();
        let solution = solver.solve(&problem, None, &mut |_| {});
        times.push(start.elapsed().as_secs_f64());
        last = Some(solution);
    }
    times.sort_by(f64::total_cmp);
    let solution = last.ok_or("no solve")?;
    println!(
        "{}",
        serde_json::json!({
            "solver": solver.name(),
            "solves": times.len(),
            "min_s": times[0],
            "median_s": times[times.len() / 2],
            "iterations": solution.iterations,
            "cost": solution.cost,
        })
    );
    Ok(())
}
