//! Benchmark: time of one knot's discrete dynamics `f(x, u)` with all its Jacobians
//! (`Dynamics::step_derivatives`, semi-implicit Euler and RK4), for the 2-DOF human arm and the
//! UR5. Targets (release): ≤ 0.4 µs per knot for the arm (issue 19), ≤ 5 µs for the UR5
//! (Euler). The arm is a planar serial chain, whose derivative pass runs in planar algebra
//! (`dynamics::planar`); the "arm, general" lines time the same model with the 3-D algorithms
//! (`DynamicsData::use_general_algorithms`), and the last line prints their ratio.
//!
//! Run: `cargo run --release --example bench_dynamics`. For instruction counts (repeatable on a
//! loaded machine): `valgrind --tool=callgrind --toggle-collect='*step_derivatives*'
//! target/release/examples/bench_dynamics --calls 1000` makes 1000 untimed `step_derivatives`
//! calls per robot and integrator (and 1000 `step` calls) instead of the timing; `--only TEXT`
//! keeps the lines whose robot and integrator (e.g. `arm (2 DOF) SemiImplicitEuler`) contain TEXT.

use moirl::dynamics::{load_urdf, Dynamics, Integrator, RigidBodyDynamics};
use nalgebra::DMatrix;
use std::hint::black_box;
use std::sync::Arc;
use std::time::Instant;

fn time_per_call(dynamics: &RigidBodyDynamics, derivatives: bool, general: bool) -> f64 {
    let (nx, nu) = (dynamics.nx(), dynamics.nu());
    let mut data = dynamics.create_data();
    if general {
        data.use_general_algorithms();
    }
    let n = nu;
    let x: Vec<f64> = (0..nx).map(|i| 0.1 + 0.05 * i as f64).collect();
    let u: Vec<f64> = (0..n).map(|i| 0.5 - 0.1 * i as f64).collect();
    let mut xn = vec![0.0; nx];
    let (mut fx, mut fu) = (DMatrix::zeros(nx, nx), DMatrix::zeros(nx, nu));
    let mut xk = x.clone();
    let mut run = |iters: usize| {
        let start = Instant::now();
        for k in 0..iters {
            xk[0] = x[0] + 1e-9 * (k % 1000) as f64;
            if derivatives {
                dynamics
                    .step_derivatives(&mut data, black_box(&xk), &u, &mut xn, &mut fx, &mut fu)
                    .unwrap();
            } else {
                dynamics
                    .step(&mut data, black_box(&xk), &u, &mut xn)
                    .unwrap();
            }
            black_box(&xn);
        }
        start.elapsed().as_secs_f64() / iters as f64
    };
    run(20_000);
    // median of 7 repetitions
    let mut samples: Vec<f64> = (0..7).map(|_| run(50_000)).collect();
    samples.sort_by(f64::total_cmp);
    samples[3]
}

/// `--calls N`: N untimed calls of `step` and of `step_derivatives` (for callgrind).
fn count_calls(dynamics: &RigidBodyDynamics, calls: usize, general: bool) {
    let (nx, nu) = (dynamics.nx(), dynamics.nu());
    let mut data = dynamics.create_data();
    if general {
        data.use_general_algorithms();
    }
    let x: Vec<f64> = (0..nx).map(|i| 0.1 + 0.05 * i as f64).collect();
    let u: Vec<f64> = (0..nu).map(|i| 0.5 - 0.1 * i as f64).collect();
    let mut xn = vec![0.0; nx];
    let (mut fx, mut fu) = (DMatrix::zeros(nx, nx), DMatrix::zeros(nx, nu));
    let mut xk = x.clone();
    for k in 0..calls {
        xk[0] = x[0] + 1e-9 * (k % 1000) as f64;
        dynamics
            .step(&mut data, black_box(&xk), &u, &mut xn)
            .unwrap();
        dynamics
            .step_derivatives(&mut data, black_box(&xk), &u, &mut xn, &mut fx, &mut fu)
            .unwrap();
        black_box((&xn, &fx, &fu));
    }
}

fn main() {
    let root = env!("CARGO_MANIFEST_DIR");
    let args: Vec<String> = std::env::args().collect();
    let calls: Option<usize> = args
        .iter()
        .position(|a| a == "--calls")
        .map(|i| args[i + 1].parse().expect("--calls N"));
    // `--only TEXT`: only the robot/integrator lines whose "label integrator" contains TEXT
    let only: Option<&String> = args
        .iter()
        .position(|a| a == "--only")
        .map(|i| &args[i + 1]);
    // the arm is a planar serial chain: its derivative pass runs in planar algebra; the
    // "general" line forces the 3-D algorithms on the same model, for the ratio
    let robots = [
        (
            "human arm (2 DOF)",
            "robots/human_arm_planar.urdf",
            0.4e-6,
            false,
        ),
        ("arm, general", "robots/human_arm_planar.urdf", 0.4e-6, true),
        ("UR5 (6 DOF)", "robots/ur5_robot.urdf", 5e-6, false),
    ];
    println!(
        "{:<20} {:<20} {:>14} {:>14} {:>10} {:>8}",
        "robot", "integrator", "f(x,u) [µs]", "f + Jac [µs]", "target", "ok"
    );
    let mut arm_full = [f64::NAN; 2];
    for (label, path, target, general) in robots {
        let model = Arc::new(load_urdf(format!("{root}/{path}")).expect("robot"));
        for integrator in [Integrator::SemiImplicitEuler, Integrator::Rk4] {
            if only.is_some_and(|t| !format!("{label} {integrator:?}").contains(t.as_str())) {
                continue;
            }
            let dynamics = RigidBodyDynamics::new(model.clone(), 0.01, integrator).unwrap();
            if let Some(calls) = calls {
                count_calls(&dynamics, calls, general);
                println!("{label:<20} {integrator:?}: {calls} calls");
                continue;
            }
            let plain = time_per_call(&dynamics, false, general);
            let full = time_per_call(&dynamics, true, general);
            let euler = integrator == Integrator::SemiImplicitEuler;
            if euler && path.contains("human_arm") {
                arm_full[usize::from(general)] = full;
            }
            let (target_text, ok) = if euler && !general {
                (
                    format!("{:.2}", target * 1e6),
                    if full <= target { "yes" } else { "NO" },
                )
            } else {
                ("-".to_string(), "")
            };
            println!(
                "{label:<20} {:<20} {:>14.3} {:>14.3} {:>10} {:>8}",
                format!("{integrator:?}"),
                plain * 1e6,
                full * 1e6,
                target_text,
                ok
            );
        }
    }
    if arm_full.iter().all(|t| t.is_finite()) {
        println!(
            "arm, f + Jac (Euler): general / planar derivative pass {:.2}x",
            arm_full[1] / arm_full[0]
        );
    }
}
