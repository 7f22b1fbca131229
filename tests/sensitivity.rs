//! Solution sensitivities against central finite differences of re-solved problems, on every
//! reference DOC (free, rest, windowed, active bounds), for DDP and SQP solutions; the adjoint
//! gradient of the IRL merit against the forward form; the scale invariance of the weights;
//! refusals (not converged, wrong parameter).
//!
//! Figures: `cargo test --release --test sensitivity -- --nocapture`.

mod common;
use common::*;
use moirl::ocp::ddp::{DdpSettings, DdpSolver};
use moirl::ocp::sensitivity::{Parameter, SensitivitySettings, SolutionSensitivity};
use moirl::ocp::sqp::{SqpSettings, SqpSolver};
use moirl::ocp::{OcpProblem, OcpSolution, OcpSolver, SolveStatus, Trajectory};
use nalgebra::DVector;
use serde_json::Value;

fn ddp(stationarity: f64, max_iterations: usize) -> Box<dyn OcpSolver> {
    Box::new(DdpSolver {
        settings: DdpSettings {
            max_iterations,
            stationarity_tolerance: stationarity,
            constraint_tolerance: stationarity * 0.1,
            dynamics_tolerance: stationarity * 0.1,
            ..DdpSettings::default()
        },
    })
}

fn sqp(stationarity: f64, max_iterations: usize) -> Box<dyn OcpSolver> {
    Box::new(SqpSolver {
        settings: SqpSettings {
            max_iterations,
            stationarity_tolerance: stationarity,
            feasibility_tolerance: stationarity * 0.1,
            complementarity_tolerance: stationarity,
            ..SqpSettings::default()
        },
    })
}

/// The solution to differentiate, per solver: its tightest tolerance that converges.
fn solvers_under_test() -> Vec<Vec<Box<dyn OcpSolver>>> {
    vec![
        vec![ddp(1e-11, 500), ddp(1e-10, 500), ddp(1e-9, 500)],
        vec![sqp(1e-11, 100), sqp(1e-10, 100), sqp(1e-9, 100)],
    ]
}

/// The re-solves of the finite differences: the tightest tolerance either solver reaches
/// (the DDP stalls near 1e-9 on some rest cases, the SQP goes to 1e-11).
fn oracle_solvers() -> Vec<Box<dyn OcpSolver>> {
    // warm-started next to the solution: a few iterations or none. SQP at 1e-10 before DDP:
    // on case c (the weight of feature 1) SQP does not reach 1e-11 in 20 iterations, and DDP's
    // re-solve at 1e-10 stops with a KKT residual of 3e-10 (with its secant correction;
    // 6e-11 without), differences good to 2e-5; SQP's at 1e-10 reaches 2e-11 (2e-7)
    vec![
        sqp(1e-11, 20),
        sqp(1e-10, 40),
        ddp(1e-10, 60),
        ddp(1e-9, 200),
        sqp(3e-9, 100),
    ]
}

/// The reference problem of `row` with parameter `p` moved by `delta` (the start stays at rest
/// with `g(q0)`; the reference problems start at rest).
fn perturbed(row: &Value, p: Parameter, delta: f64) -> OcpProblem {
    let mut q = reference_problem(row);
    match p {
        Parameter::Weight { window, feature } => q.weights.windows[window][feature] += delta,
        Parameter::Target { coordinate } => q.target.values[coordinate] += delta,
        Parameter::StartPosture { joint } => {
            q.q0[joint] += delta;
            let model = q.dynamics.model();
            let mut data = moirl::dynamics::Data::<f64>::new(model);
            q.u_init = model.gravity_torque(&mut data, &q.q0).as_slice().to_vec();
        }
    }
    q
}

fn step_of(problem: &OcpProblem, p: Parameter) -> f64 {
    match p {
        Parameter::Weight { window, feature } => {
            std::env::var("SENS_WH").map_or(1e-3, |s| s.parse().unwrap())
                * problem.weights.windows[window][feature]
        }
        Parameter::Target { .. } => 1e-5,
        Parameter::StartPosture { .. } => 1e-5,
    }
}

/// Max-norm over the (q, v) entries of all knots.
fn qv_norm(t: &Trajectory, nv: usize) -> f64 {
    t.xs.iter()
        .flat_map(|x| x.iter().take(2 * nv))
        .fold(0.0f64, |m, v| m.max(v.abs()))
}

fn difference(a: &Trajectory, b: &Trajectory, scale: f64) -> Trajectory {
    Trajectory {
        xs: a
            .xs
            .iter()
            .zip(&b.xs)
            .map(|(x, y)| (x - y) * scale)
            .collect(),
        us: a
            .us
            .iter()
            .zip(&b.us)
            .map(|(x, y)| (x - y) * scale)
            .collect(),
    }
}

/// The held bounds of a solution, as (variable, knot, index, side).
fn active_set(s: &SolutionSensitivity) -> Vec<String> {
    let mut v: Vec<String> = s
        .strongly_active()
        .iter()
        .chain(s.weakly_active())
        .map(|b| format!("{:?} {} {} {:?}", b.variable, b.knot, b.index, b.side))
        .collect();
    v.sort();
    v
}

fn sum(a: &Trajectory, b: &Trajectory) -> Trajectory {
    Trajectory {
        xs: a.xs.iter().zip(&b.xs).map(|(x, y)| x + y).collect(),
        us: a.us.iter().zip(&b.us).map(|(x, y)| x + y).collect(),
    }
}

fn solve(
    label: &str,
    solvers: &[Box<dyn OcpSolver>],
    problem: &OcpProblem,
    warm: Option<&Trajectory>,
) -> OcpSolution {
    let mut sol = solvers[0].solve(problem, warm, &mut |_| {});
    for fallback in &solvers[1..] {
        if sol.status != SolveStatus::Converged {
            sol = fallback.solve(problem, warm, &mut |_| {});
        }
    }
    let name = solvers[0].name();
    assert_eq!(
        sol.status,
        SolveStatus::Converged,
        "{label} {}: {:?}",
        name,
        sol.kkt
    );
    sol
}

/// The merit of a prediction against a fixed "demonstration" and its gradient in x.
fn merit_and_gradient(
    pred: &Trajectory,
    demo: &[DVector<f64>],
    nv: usize,
) -> (f64, Vec<DVector<f64>>) {
    let t = (pred.xs.len() - 1) as f64;
    let mut m = 0.0;
    let grads = pred
        .xs
        .iter()
        .zip(demo)
        .map(|(x, d)| {
            DVector::from_iterator(
                2 * nv,
                (0..2 * nv).map(|i| {
                    let e = x[i] - d[i];
                    m += e * e / t;
                    2.0 * e / t
                }),
            )
        })
        .collect();
    (m, grads)
}

/// Central differences of re-solved problems for every parameter, with the largest
/// stationarity residual the re-solves reached (None: the active set changed within the step,
/// so two-sided differences do not measure the held-set derivative).
fn finite_differences(
    label: &str,
    row: &Value,
    params: &[Parameter],
    base: &OcpSolution,
    settings: &SensitivitySettings,
) -> Vec<Option<(Trajectory, f64)>> {
    let oracle = oracle_solvers();
    let problem = reference_problem(row);
    let reference_set = active_set(&SolutionSensitivity::new(&problem, base, settings).unwrap());
    params
        .iter()
        .map(|&p| {
            let h = step_of(&problem, p);
            let mut ends = Vec::new();
            let mut reached: f64 = 0.0;
            for delta in [h, -h] {
                let q = perturbed(row, p, delta);
                let sol = solve(label, &oracle, &q, Some(&base.trajectory));
                let same = SolutionSensitivity::new(&q, &sol, settings)
                    .map(|o| active_set(&o) == reference_set)
                    .unwrap_or(false);
                if !same {
                    return None;
                }
                reached = reached.max(sol.kkt.stationarity);
                ends.push(sol.trajectory);
            }
            Some((difference(&ends[0], &ends[1], 0.5 / h), reached))
        })
        .collect()
}

fn check_file(file: &str) {
    let settings = SensitivitySettings::default();
    let debug = std::env::var("SENS_DEBUG").is_ok();
    println!(
        "{file}: case | solver | params | worst rel. error vs FD | adjoint vs forward | Σ W dx/dW"
    );
    for (label, row) in reference_rows(file) {
        if std::env::var("SENS_CASE").is_ok_and(|c| !label.starts_with(&c)) {
            continue;
        }
        let problem = reference_problem(&row);
        let nv = problem.nv();
        let mut fd: Option<Vec<Option<(Trajectory, f64)>>> = None;
        let mut first_tangents: Option<Vec<Trajectory>> = None;
        for solver in solvers_under_test() {
            let name = solver[0].name().to_string();
            let sol = solve(&label, &solver, &problem, None);
            let sens = match SolutionSensitivity::new(&problem, &sol, &settings) {
                Ok(s) => s,
                Err(e) => panic!("{label} {name}: {e}"),
            };
            if !sens.weakly_active().is_empty() {
                // one-sided derivatives: reported, not compared with two-sided differences
                println!(
                    "  {label:34} {name}: {} weakly active bound(s), skipped",
                    sens.weakly_active().len()
                );
                continue;
            }
            let params = sens.parameters();
            let fd = fd
                .get_or_insert_with(|| finite_differences(&label, &row, &params, &sol, &settings));
            // a "demonstration": the solution shifted, so the merit has a non-zero gradient
            let demo: Vec<DVector<f64>> = sol
                .trajectory
                .xs
                .iter()
                .enumerate()
                .map(|(k, x)| {
                    DVector::from_iterator(
                        2 * nv,
                        (0..2 * nv).map(|i| x[i] + 0.01 * ((k + i) as f64 * 0.3).sin()),
                    )
                })
                .collect();
            let (_, dm_dx) = merit_and_gradient(&sol.trajectory, &demo, nv);
            let adjoint = sens.gradient(&dm_dx, &[]).unwrap();
            let (mut worst, mut worst_adjoint, mut changed) = (0.0f64, 0.0f64, 0);
            let mut scale_sum: Option<Trajectory> = None;
            for (&p, fd) in params.iter().zip(fd.iter()) {
                let tangent = sens.tangent(p).unwrap();
                if let Some((fd, reached)) = fd {
                    let err = qv_norm(&difference(&tangent, fd, 1.0), nv);
                    let rel = err / qv_norm(fd, nv).max(1e-8);
                    worst = worst.max(rel);
                    if debug {
                        println!(
                            "    {label} {name} {p:?}: rel {rel:.2e} abs {err:.2e} norm {:.2e} re-solves {reached:.0e}",
                            qv_norm(fd, nv)
                        );
                    }
                    // The differences are good to ~1e-6 where the re-solves reach a
                    // stationarity of 1e-11 (observed worst 7.7e-6, most ≤ 1e-6). On the rest
                    // cases with active bounds b and d both solvers stall at 4e-10–1e-9 when
                    // warm-started next to the optimum, which puts the differences' own error at
                    // 1e-5–6e-5 there (observed 5.5e-5); DDP- and SQP-derived sensitivities
                    // agree to 1e-5 (checked below) on every case.
                    let noisy = label.starts_with("b ") || label.starts_with("d ");
                    let tolerance = if noisy { 1e-4 } else { 1e-5 };
                    assert!(
                        debug || rel <= tolerance,
                        "{label} {name}: {p:?}: |sens − fd| = {err:.3e}, relative {rel:.3e}"
                    );
                } else {
                    changed += 1;
                }
                // adjoint against forward
                let forward: f64 = tangent
                    .xs
                    .iter()
                    .zip(&dm_dx)
                    .map(|(dx, g)| (0..2 * nv).map(|i| dx[i] * g[i]).sum::<f64>())
                    .sum();
                let adj = match p {
                    Parameter::Weight { window, feature } => adjoint.weights[(window, feature)],
                    Parameter::Target { coordinate } => adjoint.target[coordinate],
                    Parameter::StartPosture { joint } => adjoint.start_posture[joint],
                };
                let arel = (adj - forward).abs() / forward.abs().max(1e-12);
                worst_adjoint = worst_adjoint.max(arel);
                assert!(
                    arel <= 1e-8,
                    "{label} {name}: {p:?}: adjoint {adj:e} forward {forward:e}"
                );
                // Σ W dx/dW = 0: the optimum does not change when all weights are scaled
                if let Parameter::Weight { window, feature } = p {
                    let w = problem.weights.windows[window][feature];
                    let scaled = Trajectory {
                        xs: tangent.xs.iter().map(|x| x * w).collect(),
                        us: tangent.us.iter().map(|u| u * w).collect(),
                    };
                    scale_sum = Some(match scale_sum {
                        None => scaled,
                        Some(s) => sum(&s, &scaled),
                    });
                }
            }
            // DDP and SQP solutions of the same optimum give the same derivatives
            let tangents: Vec<Trajectory> =
                params.iter().map(|&p| sens.tangent(p).unwrap()).collect();
            // every weight at once (block solves): the same numbers as one solve per weight
            let nx = tangents[0].xs[0].len();
            for rows in [2 * nv, nx] {
                let block = sens.weight_state_tangents(rows).unwrap();
                let mut n_weights = 0;
                for (&p, t) in params.iter().zip(&tangents) {
                    if let Parameter::Weight { window, feature } = p {
                        n_weights += 1;
                        let col = window * problem.weights.windows[0].len() + feature;
                        for (k, dx) in t.xs.iter().enumerate() {
                            for i in 0..rows {
                                assert_eq!(
                                    block[(k * rows + i, col)],
                                    dx[i],
                                    "{label} {name}: {p:?}, x_{k}[{i}] of the block solve"
                                );
                            }
                        }
                    }
                }
                assert_eq!(block.shape(), (tangents[0].xs.len() * rows, n_weights));
            }
            assert!(sens.weight_state_tangents(nx + 1).is_err());
            if let Some(first) = &first_tangents {
                for ((a, b), p) in first.iter().zip(&tangents).zip(&params) {
                    let d = qv_norm(&difference(a, b, 1.0), nv) / qv_norm(a, nv).max(1e-8);
                    assert!(
                        d <= 1e-5,
                        "{label}: {p:?}: DDP and SQP sensitivities differ by {d:e}"
                    );
                }
            } else {
                first_tangents = Some(tangents);
            }
            let invariance = qv_norm(scale_sum.as_ref().unwrap(), nv);
            println!(
                "  {label:34} {name} {:3} params ({changed} with an active-set change within ±h, not compared)  fd {worst:.1e}  adjoint {worst_adjoint:.1e}  Σ W dx/dW {invariance:.1e}  held bounds {}",
                params.len(),
                sens.strongly_active().len()
            );
            assert!(invariance <= 1e-7, "{label}: Σ W dx/dW = {invariance:e}");
            assert!(
                changed * 2 <= params.len(),
                "{label}: the active set changes for most parameters"
            );
        }
    }
}

#[test]
fn sensitivities_equal_finite_differences_on_the_reference_optima() {
    check_file("ocp_solutions.json");
}

#[test]
fn sensitivities_equal_finite_differences_with_active_bounds() {
    check_file("ocp_active_bounds.json");
}

#[test]
fn kept_knot_buffers_give_the_bits_of_fresh_ones() {
    // One thread evaluates the sensitivities of reference optima at horizons 100, 80, 120 and
    // 100, so that each evaluation reuses the knot buffers of one at another horizon (cut,
    // extended); each must equal, bit for bit, the same evaluation on a new thread.
    let rows = reference_rows("ocp_solutions.json");
    let bits = |row: &Value, t: usize| -> Vec<u64> {
        let problem = reference_problem_with_horizon(row, t);
        let sol = ddp(1e-10, 200).solve(&problem, None, &mut |_| {});
        assert_eq!(sol.status, SolveStatus::Converged, "T = {t}");
        let s = SolutionSensitivity::new(&problem, &sol, &SensitivitySettings::default()).unwrap();
        let tangents = s.weight_state_tangents(2 * problem.nv()).unwrap();
        let mut out: Vec<u64> = tangents.iter().map(|v| v.to_bits()).collect();
        out.push(s.stationarity().to_bits());
        out
    };
    for (k, t) in [100, 80, 120, 100].into_iter().enumerate() {
        let row = rows[k % rows.len()].1.clone();
        let here = bits(&row, t);
        let fresh = std::thread::spawn(move || bits(&row, t)).join().unwrap();
        assert_eq!(here, fresh, "T = {t}");
    }
}

#[test]
fn a_solution_that_did_not_converge_has_no_sensitivities() {
    let (_, row) = reference_rows("ocp_solutions.json").remove(0);
    let problem = reference_problem(&row);
    let solver = DdpSolver {
        settings: DdpSettings {
            max_iterations: 2,
            ..DdpSettings::default()
        },
    };
    let sol = solver.solve(&problem, None, &mut |_| {});
    assert_ne!(sol.status, SolveStatus::Converged);
    let err = SolutionSensitivity::new(&problem, &sol, &SensitivitySettings::default())
        .err()
        .expect("refused");
    assert!(err.to_string().contains("did not converge"), "{err}");
    // the same trajectory claimed converged is refused as not a KKT point
    let claimed = OcpSolution {
        status: SolveStatus::Converged,
        ..sol
    };
    let err = SolutionSensitivity::new(&problem, &claimed, &SensitivitySettings::default())
        .err()
        .expect("refused");
    assert!(
        err.to_string().contains("not a KKT point") || err.to_string().contains("not feasible"),
        "{err}"
    );
}

#[test]
fn unknown_parameters_and_wrong_gradient_sizes_are_errors() {
    let (_, row) = reference_rows("ocp_solutions.json").remove(0);
    let problem = reference_problem(&row);
    let sol = DdpSolver::default().solve(&problem, None, &mut |_| {});
    let sens = SolutionSensitivity::new(&problem, &sol, &SensitivitySettings::default()).unwrap();
    assert!(sens
        .tangent(Parameter::Weight {
            window: 1,
            feature: 0
        })
        .is_err());
    assert!(sens.tangent(Parameter::StartPosture { joint: 2 }).is_err());
    assert!(sens.gradient(&[DVector::zeros(4)], &[]).is_err());
}

/// A problem file with `frame`'s world position fixed on `axes` at `values` (m).
fn target_problem(
    robot: &str,
    frame: &str,
    q0: &[f64],
    horizon: usize,
    axes: &[&str],
    values: &[f64],
    rest: bool,
) -> OcpProblem {
    let text = format!(
        "robot = \"{}\"\nframe = \"{frame}\"\ndt = 0.02\nhorizon = {horizon}\nq0 = {q0:?}\n\
         [target]\naxes = {axes:?}\nvalue = {values:?}\nrest = {rest}\n\
         [[features]]\ntype = \"joint_acceleration\"\n[[features]]\ntype = \"torque\"\n\
         [[features]]\ntype = \"hand_velocity\"\nframe = \"{frame}\"\n\
         [weights]\nwindows = [[1.0, 1e-3, 0.5], [0.2, 2e-3, 1.0]]\n",
        data_path(robot).display()
    );
    OcpProblem::from_toml_str(&text, "target problem", std::path::Path::new("."))
        .unwrap_or_else(|e| panic!("{e}\n{text}"))
}

/// A moving start (`OcpProblem::with_start_velocity`): `x_0 = (q0, v0, rnea(q0, v0, 0))`, the
/// DOC's first velocity is `v0`, and the start-posture sensitivity (the previous torque moving
/// with q0 at fixed v0) equals central differences of re-solved problems; bad velocities are
/// refused naming the entry.
#[test]
fn a_moving_start_has_its_velocity_and_exact_start_sensitivities() {
    let settings = SensitivitySettings::default();
    let q0 = vec![0.2, 1.2];
    let v0 = vec![0.3, -0.2];
    let build = |q0: &[f64]| {
        target_problem(
            "robots/arm2dof.urdf",
            "hand",
            q0,
            40,
            &["x"],
            &[0.55],
            false,
        )
        .with_start_velocity(v0.clone())
        .unwrap()
    };
    let problem = build(&q0);
    let nv = problem.nv();
    let x0 = problem.initial_state();
    let model = problem.dynamics.model();
    let mut data = moirl::dynamics::Data::<f64>::new(model);
    let tau0 = model.rnea(&mut data, &q0, &v0, &[0.0, 0.0]).clone();
    assert_eq!(&x0[..2], &q0[..]);
    assert_eq!(&x0[2..4], &v0[..]);
    for i in 0..nv {
        assert!((x0[4 + i] - tau0[i]).abs() < 1e-12, "{x0:?} vs {tau0}");
    }
    let sol = solve("moving start", &solvers_under_test()[1], &problem, None);
    assert_eq!(sol.trajectory.xs[0].rows(0, 4).as_slice(), &x0[..4]);
    let sens = SolutionSensitivity::new(&problem, &sol, &settings).unwrap();
    let oracle = oracle_solvers();
    let h = 1e-5;
    for joint in 0..nv {
        let tangent = sens.tangent(Parameter::StartPosture { joint }).unwrap();
        let ends: Vec<Trajectory> = [h, -h]
            .iter()
            .map(|&delta| {
                let mut moved = q0.clone();
                moved[joint] += delta;
                solve(
                    "moving start",
                    &oracle,
                    &build(&moved),
                    Some(&sol.trajectory),
                )
                .trajectory
            })
            .collect();
        let fd = difference(&ends[0], &ends[1], 0.5 / h);
        let rel = qv_norm(&difference(&tangent, &fd, 1.0), nv) / qv_norm(&fd, nv).max(1e-8);
        println!("moving start: q0[{joint}]: rel. error vs FD {rel:.2e}");
        assert!(rel <= 1e-5, "q0[{joint}]: relative {rel:.3e}");
    }
    let plain = || {
        target_problem(
            "robots/arm2dof.urdf",
            "hand",
            &q0,
            40,
            &["x"],
            &[0.55],
            false,
        )
    };
    for (v, field) in [
        (vec![0.1], "v0"),
        (vec![0.1, f64::NAN], "v0[1]"),
        (vec![1e3, 0.0], "v0[0]"),
    ] {
        let e = plain().with_start_velocity(v).unwrap_err().to_string();
        assert!(e.contains(field), "{e}");
    }
}

/// Several constrained coordinates (the planar arm's hand on x and z, the UR5's tool on x, y, z
/// with rest): one `Parameter::Target` per coordinate, each equal to central differences of
/// re-solved problems, the adjoint equal to the forward form, and a coordinate past the last
/// refused.
#[test]
fn multi_coordinate_targets_match_finite_differences() {
    let settings = SensitivitySettings::default();
    let arm = ("robots/arm2dof.urdf", "hand", vec![0.2, 1.2], 40);
    let ur5 = (
        "robots/ur5_robot.urdf",
        "tool0",
        vec![0.0, -1.2, 1.4, -1.8, -1.57, 0.0],
        30,
    );
    let cases = [
        ("arm x,z", &arm, vec!["x", "z"], vec![0.55, -0.05], false),
        (
            "arm z,x rest",
            &arm,
            vec!["z", "x"],
            vec![-0.05, 0.55],
            true,
        ),
        (
            "ur5 x,y,z rest",
            &ur5,
            vec!["x", "y", "z"],
            vec![0.35, 0.25, 0.35],
            true,
        ),
    ];
    let base = &solvers_under_test()[1];
    let oracle = oracle_solvers();
    for (label, (robot, frame, q0, horizon), axes, values, rest) in cases {
        let build =
            |values: &[f64]| target_problem(robot, frame, q0, *horizon, &axes, values, rest);
        let problem = build(&values);
        let nv = problem.nv();
        let m = problem.target.axes.len();
        let sol = solve(label, base, &problem, None);
        let sens = SolutionSensitivity::new(&problem, &sol, &settings).unwrap();
        assert_eq!(sens.n_target(), m, "{label}");
        assert!(
            sens.weakly_active().is_empty(),
            "{label}: a weakly active bound"
        );
        assert!(sens.tangent(Parameter::Target { coordinate: m }).is_err());
        let demo: Vec<DVector<f64>> = sol
            .trajectory
            .xs
            .iter()
            .enumerate()
            .map(|(k, x)| {
                DVector::from_iterator(
                    2 * nv,
                    (0..2 * nv).map(|i| x[i] + 0.01 * ((k + i) as f64 * 0.3).sin()),
                )
            })
            .collect();
        let (_, dm_dx) = merit_and_gradient(&sol.trajectory, &demo, nv);
        let adjoint = sens.gradient(&dm_dx, &[]).unwrap();
        assert_eq!(adjoint.target.len(), m);
        let h = 1e-5;
        for coordinate in 0..m {
            let tangent = sens.tangent(Parameter::Target { coordinate }).unwrap();
            let mut ends = Vec::new();
            for delta in [h, -h] {
                let mut moved = values.clone();
                moved[coordinate] += delta;
                let s = solve(label, &oracle, &build(&moved), Some(&sol.trajectory));
                ends.push(s.trajectory);
            }
            let fd = difference(&ends[0], &ends[1], 0.5 / h);
            let rel = qv_norm(&difference(&tangent, &fd, 1.0), nv) / qv_norm(&fd, nv).max(1e-8);
            println!("{label}: target {coordinate}: rel. error vs FD {rel:.2e}");
            assert!(
                rel <= 1e-5,
                "{label}: coordinate {coordinate}: relative {rel:.3e}"
            );
            let forward: f64 = tangent
                .xs
                .iter()
                .zip(&dm_dx)
                .map(|(dx, g)| (0..2 * nv).map(|i| dx[i] * g[i]).sum::<f64>())
                .sum();
            let a = adjoint.target[coordinate];
            assert!(
                (a - forward).abs() <= 1e-8 * forward.abs().max(1.0),
                "{label}: adjoint {a} vs forward {forward}"
            );
        }
        // the terminal residuals hold on every constrained axis
        let model = problem.dynamics.model();
        let mut data = moirl::dynamics::Data::<f64>::new(model);
        model.forward_kinematics(
            &mut data,
            &sol.trajectory.xs[problem.horizon].as_slice()[..nv],
        );
        let p = model.frame_position(&data, problem.target.frame_id);
        for (&a, &v) in problem.target.axes.iter().zip(&problem.target.values) {
            assert!(
                (p[a] - v).abs() < 1e-8,
                "{label}: axis {a}: {} vs {v}",
                p[a]
            );
        }
    }
}
