//! Benchmark: DDP and SQP solve times of a UR5 reach — 6 joints, the `tool0` frame's world
//! position fixed on x, y and z at the last of 100 knots (dt = 0.01 s), at rest, under the
//! reaching study's seven features (hand_velocity on `tool0`) with four weight windows. Five
//! reaches between different postures and 3-D points, each solved cold (default initial guess)
//! 5 times; the median time per solve is printed, wall and on-CPU (the thread's time on a CPU,
//! from Linux's `/proc/thread-self/schedstat`: on a shared machine the wall time grows with the
//! load, the on-CPU time much less). Target: DDP ≤ 50 ms per 100-knot solve.
//!
//! Run: `cargo run --release --example bench_ur5`

use moirl::ocp::{solver_by_name, OcpProblem, SolveStatus};
use std::path::Path;
use std::time::Instant;

/// (start posture, rad; target point, m)
const REACHES: [([f64; 6], [f64; 3]); 5] = [
    ([0.0, -1.2, 1.4, -1.8, -1.57, 0.0], [0.35, 0.25, 0.35]),
    ([0.0, -1.2, 1.4, -1.8, -1.57, 0.0], [0.45, -0.10, 0.25]),
    ([0.5, -1.0, 1.2, -1.6, -1.57, 0.0], [0.30, 0.35, 0.45]),
    ([-0.4, -1.4, 1.6, -1.8, -1.57, 0.3], [0.40, 0.00, 0.50]),
    ([0.2, -0.9, 1.0, -1.7, -1.57, 0.0], [0.25, 0.40, 0.20]),
];

fn problem(q0: &[f64; 6], target: &[f64; 3]) -> OcpProblem {
    let features: String = [
        "type = \"hand_velocity\"\nframe = \"tool0\"",
        "type = \"energy\"",
        "type = \"geodesic\"",
        "type = \"joint_acceleration\"",
        "type = \"torque_change\"",
        "type = \"joint_velocity\"",
        "type = \"torque\"",
    ]
    .iter()
    .map(|f| format!("[[features]]\n{f}\n"))
    .collect();
    let row = "[0.3, 0.01, 0.3, 0.02, 1e-4, 0.2, 1e-3]";
    let text = format!(
        "robot = \"robots/ur5_robot.urdf\"\nframe = \"tool0\"\ndt = 0.01\nhorizon = 100\nq0 = {q0:?}\n\
         [target]\naxes = [\"x\", \"y\", \"z\"]\nvalue = {target:?}\nrest = true\n{features}\
         [weights]\nwindows = [{row}, {row}, {row}, {row}]\n"
    );
    OcpProblem::from_toml_str(&text, "bench_ur5", Path::new(env!("CARGO_MANIFEST_DIR")))
        .unwrap_or_else(|e| panic!("{e}"))
}

/// The calling thread's time on a CPU (s), the first field of `/proc/thread-self/schedstat`
/// (ns); NaN where that file does not exist.
fn thread_cpu_seconds() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|t| t.split_whitespace().next()?.parse::<f64>().ok())
        .map_or(f64::NAN, |ns| ns * 1e-9)
}

fn main() {
    println!(
        "{:<44} | {:>6} {:>8} {:>8} | {:>6} {:>8} {:>8}",
        "reach (q0 → tool0 point)", "DDP it", "wall ms", "CPU ms", "SQP it", "wall ms", "CPU ms"
    );
    let mut ddp_times = Vec::new();
    let mut ddp_cpu = Vec::new();
    for (q0, target) in &REACHES {
        let p = problem(q0, target);
        let mut cells = Vec::new();
        for name in ["ddp", "sqp"] {
            let solver = solver_by_name(name).unwrap();
            let mut times = Vec::new();
            let mut cpu = Vec::new();
            let mut last = None;
            for _ in 0..5 {
                let (start, start_cpu) = (Instant::now(), thread_cpu_seconds());
                let sol = solver.solve(&p, None, &mut |_| {});
                times.push(start.elapsed().as_secs_f64() * 1e3);
                cpu.push((thread_cpu_seconds() - start_cpu) * 1e3);
                last = Some(sol);
            }
            times.sort_by(f64::total_cmp);
            cpu.sort_by(f64::total_cmp);
            let sol = last.unwrap();
            let (median, median_cpu) = (times[times.len() / 2], cpu[cpu.len() / 2]);
            if name == "ddp" {
                ddp_times.push(median);
                ddp_cpu.push(median_cpu);
            }
            let status = if sol.status == SolveStatus::Converged {
                String::new()
            } else {
                format!(" ({:?})", sol.status)
            };
            cells.push(format!(
                "{:>6} {:>8.1} {:>8.1}{status}",
                sol.iterations, median, median_cpu
            ));
        }
        println!(
            "{:<44} | {} | {}",
            format!("{:?} → {:?}", &q0[..3], target),
            cells[0],
            cells[1]
        );
    }
    ddp_times.sort_by(f64::total_cmp);
    ddp_cpu.sort_by(f64::total_cmp);
    println!(
        "DDP, 100 knots, 6 joints: median {:.1} ms, worst {:.1} ms per solve wall; median {:.1} ms, worst {:.1} ms on-CPU (target ≤ 50 ms)",
        ddp_times[ddp_times.len() / 2],
        ddp_times[ddp_times.len() - 1],
        ddp_cpu[ddp_cpu.len() / 2],
        ddp_cpu[ddp_cpu.len() - 1]
    );
}
