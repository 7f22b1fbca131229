//! The augmented problem's knot evaluation: derivatives against finite differences, the reference
//! trajectories' dynamics and cost, and first-order optimality of the reference optima.

mod common;
use common::*;
use moirl::ocp::{KnotDerivatives, Multipliers, OcpProblem, Trajectory};
use nalgebra::{DMatrix, DVector};

fn first_reference(file: &str, variant: &str) -> serde_json::Value {
    let doc = load_json(file);
    doc["results"]
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["solver"] == "reference" && r["variant"] == variant)
        .unwrap()
        .clone()
}

/// Checks `calc_diff` at knot `k` of `(x, u)` against `calc` and its central differences
/// (step 1e-6): cost, next state, cost gradient, dynamics Jacobians; and that the curvature
/// blocks form a symmetric PSD matrix.
fn check_knot_derivatives(problem: &OcpProblem, k: usize, x: &[f64], u: &[f64]) {
    let mut ws = problem.create_workspace();
    let (nx, nu) = (problem.nx(), problem.nu());
    let mut kd = KnotDerivatives::new(problem);
    problem.calc_diff(&mut ws, k, x, u, &mut kd).unwrap();
    let mut next = vec![0.0; nx];
    let cost = problem.calc(&mut ws, k, x, u, &mut next).unwrap();
    assert!((cost - kd.cost).abs() < 1e-14 * (1.0 + cost));
    assert_close("x_next", &next, kd.x_next.as_slice(), 0.0, 1e-15);
    let h = 1e-6;
    let mut eval = |x: &[f64], u: &[f64]| {
        let mut n = vec![0.0; nx];
        let c = problem.calc(&mut ws, k, x, u, &mut n).unwrap();
        (c, n)
    };
    for j in 0..nx + nu {
        let (mut xp, mut xm, mut up, mut um) = (x.to_vec(), x.to_vec(), u.to_vec(), u.to_vec());
        if j < nx {
            xp[j] += h;
            xm[j] -= h;
        } else {
            up[j - nx] += h;
            um[j - nx] -= h;
        }
        let ((cp, np), (cm, nm)) = (eval(&xp, &up), eval(&xm, &um));
        let dc = (cp - cm) / (2.0 * h);
        let analytic = if j < nx { kd.lx[j] } else { kd.lu[j - nx] };
        assert!(
            (dc - analytic).abs() <= 1e-6 * (1.0 + dc.abs()),
            "knot {k} dl/dz[{j}]: {analytic} vs {dc}"
        );
        for r in 0..nx {
            let d = (np[r] - nm[r]) / (2.0 * h);
            let a = if j < nx {
                kd.fx[(r, j)]
            } else {
                kd.fu[(r, j - nx)]
            };
            assert!(
                (d - a).abs() <= 1e-6 * (1.0 + d.abs()),
                "knot {k} dF[{r}]/dz[{j}]: {a} vs {d}"
            );
        }
    }
    // the curvature blocks are symmetric PSD as a whole
    let mut full = DMatrix::zeros(nx + nu, nx + nu);
    full.view_mut((0, 0), (nx, nx)).copy_from(&kd.lxx);
    full.view_mut((nx, 0), (nu, nx)).copy_from(&kd.lux);
    full.view_mut((0, nx), (nx, nu))
        .copy_from(&kd.lux.transpose());
    full.view_mut((nx, nx), (nu, nu)).copy_from(&kd.luu);
    assert!((&full - full.transpose()).amax() < 1e-12 * (1.0 + full.amax()));
    assert!(full.symmetric_eigenvalues().min() > -1e-9 * (1.0 + full.amax()));
}

#[test]
fn knot_derivatives_match_finite_differences() {
    let row = first_reference("ocp_solutions.json", "free");
    let problem = reference_problem(&row);
    let traj = reference_trajectory(&row);
    for k in [0, 37, 99] {
        check_knot_derivatives(&problem, k, traj.xs[k].as_slice(), traj.us[k].as_slice());
    }
}

/// The same on the 6-joint UR5 (every buffer sized by n_v = 6, not the arm's 2), at a state and
/// control off any optimum: x = (q, v, τ) of the augmented problem, u = τ̇.
#[test]
fn knot_derivatives_of_a_six_joint_robot_match_finite_differences() {
    let text = format!(
        "robot = \"{}/robots/ur5_robot.urdf\"\nframe = \"tool0\"\ndt = 0.02\nhorizon = 10\n\
         q0 = [0.1, -1.2, 1.4, -0.9, -1.5, 0.2]\n\
         [target]\naxes = [\"x\", \"y\", \"z\"]\nvalue = [0.4, 0.1, 0.3]\nrest = true\n\
         [[features]]\ntype = \"joint_acceleration\"\n[[features]]\ntype = \"torque\"\n\
         [[features]]\ntype = \"energy\"\n[[features]]\ntype = \"hand_velocity\"\nframe = \"tool0\"\n\
         [weights]\nwindows = [[1.0, 2e-3, 1e-2, 0.2], [0.1, 2e-3, 1e-2, 2.0]]\n",
        env!("CARGO_MANIFEST_DIR")
    );
    let problem = OcpProblem::from_toml_str(&text, "ur5 problem", std::path::Path::new("."))
        .unwrap_or_else(|e| panic!("{e}\n{text}"));
    assert_eq!((problem.nv(), problem.nx(), problem.nu()), (6, 18, 6));
    let x: Vec<f64> = (0..18).map(|i| 0.3 * ((i as f64) * 0.7).sin()).collect();
    let u: Vec<f64> = (0..6).map(|i| 0.5 * ((i as f64) * 1.3).cos()).collect();
    for k in [0, 7] {
        check_knot_derivatives(&problem, k, &x, &u);
    }
}

/// `(l_x + F_xᵀλ, l_u + F_uᵀλ)` at `(x, u)`.
fn lagrangian_gradient(
    problem: &OcpProblem,
    k: usize,
    x: &[f64],
    u: &[f64],
    lam: &DVector<f64>,
) -> Vec<f64> {
    let mut ws = problem.create_workspace();
    let mut kd = KnotDerivatives::new(problem);
    problem.calc_diff(&mut ws, k, x, u, &mut kd).unwrap();
    let gx = &kd.lx + kd.fx.transpose() * lam;
    let gu = &kd.lu + kd.fu.transpose() * lam;
    gx.iter().chain(gu.iter()).copied().collect()
}

#[test]
fn exact_lagrangian_hessians_match_differences_of_the_exact_gradient() {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand::rngs::StdRng::seed_from_u64(3);
    let row = first_reference("ocp_solutions.json", "rest");
    let traj = reference_trajectory(&row);
    let all = reference_problem(&row);
    let owned = all.features.names();
    let names: Vec<&str> = owned.iter().map(String::as_str).collect();
    // every feature alone (λ = 0), then all of them with random costates
    let mut cases: Vec<(String, OcpProblem, bool)> = names
        .iter()
        .enumerate()
        .map(|(i, name)| {
            let w: Vec<f64> = (0..names.len())
                .map(|j| if i == j { 1.0 } else { 0.0 })
                .collect();
            let problem = arm_problem(&all.q0, &names, &[w], 100, true);
            (name.to_string(), problem, false)
        })
        .collect();
    cases.push(("all features, random λ".into(), all, true));
    for (tag, problem, with_lam) in &cases {
        let (nx, nu) = (problem.nx(), problem.nu());
        let mut ws = problem.create_workspace();
        let mut kd = KnotDerivatives::new(problem);
        let mut h = DMatrix::zeros(nx + nu, nx + nu);
        for k in [0, 37, 99] {
            let (x, u) = (traj.xs[k].as_slice(), traj.us[k].as_slice());
            let lam = if *with_lam {
                DVector::from_fn(nx, |_, _| rng.random_range(-3.0..3.0))
            } else {
                DVector::zeros(nx)
            };
            problem.calc_diff(&mut ws, k, x, u, &mut kd).unwrap();
            assert!(problem
                .lagrangian_hessian(&mut ws, k, x, u, lam.as_slice(), &kd, &mut h)
                .unwrap());
            let z: Vec<f64> = x.iter().chain(u).copied().collect();
            let step = 1e-6;
            let mut fd = DMatrix::zeros(nx + nu, nx + nu);
            for j in 0..nx + nu {
                let (mut zp, mut zm) = (z.clone(), z.clone());
                zp[j] += step;
                zm[j] -= step;
                let gp = lagrangian_gradient(problem, k, &zp[..nx], &zp[nx..], &lam);
                let gm = lagrangian_gradient(problem, k, &zm[..nx], &zm[nx..], &lam);
                for i in 0..nx + nu {
                    fd[(i, j)] = (gp[i] - gm[i]) / (2.0 * step);
                }
            }
            let err = (&h - &fd).amax();
            assert!(
                err <= 1e-6 * (1.0 + fd.amax()),
                "{tag}, knot {k}: error {err:.2e}\nexact {h}\ndifferences {fd}"
            );
        }
    }
    // the terminal μᵀc(x_T): target rows (and v_T rows, linear)
    let problem = &cases.last().unwrap().1;
    let (nx, m) = (problem.nx(), problem.n_terminal());
    let mut ws = problem.create_workspace();
    let mu: Vec<f64> = (0..m).map(|_| rng.random_range(-3.0..3.0)).collect();
    let x = traj.xs[100].as_slice();
    let mut h = DMatrix::zeros(nx, nx);
    problem.terminal_hessian(&mut ws, x, &mu, &mut h);
    let weighted_jacobian = |ws: &mut _, x: &[f64]| {
        let (mut c, mut jac) = (vec![0.0; m], DMatrix::zeros(m, nx));
        problem.terminal_constraint(ws, x, &mut c, Some(&mut jac));
        jac.transpose() * DVector::from_column_slice(&mu)
    };
    let step = 1e-6;
    for j in 0..nx {
        let (mut xp, mut xm) = (x.to_vec(), x.to_vec());
        xp[j] += step;
        xm[j] -= step;
        let d = (weighted_jacobian(&mut ws, &xp) - weighted_jacobian(&mut ws, &xm)) / (2.0 * step);
        for i in 0..nx {
            assert!(
                (h[(i, j)] - d[i]).abs() <= 1e-7 * (1.0 + d.amax()),
                "terminal Hessian ({i}, {j}): {} vs {}",
                h[(i, j)],
                d[i]
            );
        }
    }
}

#[test]
fn reference_trajectories_are_rollouts_with_the_recorded_cost() {
    for file in ["ocp_solutions.json", "ocp_active_bounds.json"] {
        let doc = load_json(file);
        for row in doc["results"].as_array().unwrap() {
            let problem = reference_problem(row);
            let traj = reference_trajectory(row);
            let mut ws = problem.create_workspace();
            let xs = problem.rollout(&mut ws, &traj.us).unwrap();
            let gap = xs
                .iter()
                .zip(&traj.xs)
                .map(|(a, b)| (a - b).amax())
                .fold(0.0, f64::max);
            // CSQP/BoxFDDP rows carry their own dynamics gaps (up to ~1e-4); the reference rows none
            let tol = if row["solver"] == "reference" {
                1e-9
            } else {
                1e-3
            };
            assert!(
                gap < tol,
                "{file} {} {}: rollout gap {gap}",
                row["solver"],
                row["variant"]
            );
            let cost = problem.total_cost(&mut ws, &traj).unwrap();
            let want = row["cost_recomputed"].as_f64().unwrap();
            assert!(
                (cost - want).abs() <= 1e-9 * want,
                "{file}: cost {cost} vs {want}"
            );
        }
    }
}

/// Costates by the backward recursion of x-stationarity, `λ_T = C_xᵀ μ`,
/// `λ_k = l_x + F_xᵀ λ_{k+1}` — exact where no state bound is active.
fn costates(problem: &OcpProblem, traj: &Trajectory, mu: &[f64]) -> Vec<DVector<f64>> {
    let mut ws = problem.create_workspace();
    let (nx, t) = (problem.nx(), problem.horizon);
    let m = problem.n_terminal();
    let mut c = vec![0.0; m];
    let mut jac = DMatrix::zeros(m, nx);
    problem.terminal_constraint(&mut ws, traj.xs[t].as_slice(), &mut c, Some(&mut jac));
    let mut lam = vec![DVector::zeros(nx); t];
    lam[t - 1] = jac.transpose() * DVector::from_column_slice(mu);
    let mut kd = KnotDerivatives::new(problem);
    for k in (1..t).rev() {
        problem
            .calc_diff(
                &mut ws,
                k,
                traj.xs[k].as_slice(),
                traj.us[k].as_slice(),
                &mut kd,
            )
            .unwrap();
        lam[k - 1] = &kd.lx + kd.fx.transpose() * &lam[k];
    }
    lam
}

#[test]
fn reference_optima_satisfy_the_kkt_conditions() {
    let doc = load_json("ocp_solutions.json");
    let mut checked = 0;
    for row in doc["results"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["solver"] == "reference")
    {
        let problem = reference_problem(row);
        let traj = reference_trajectory(row);
        let mu = vec_of(&row["multipliers_terminal_equalities"]);
        assert_eq!(mu.len(), problem.n_terminal());
        let multipliers = Multipliers {
            dynamics: costates(&problem, &traj, &mu),
            terminal: mu,
            ..Default::default()
        };
        let mut ws = problem.create_workspace();
        let kkt = problem.kkt_residual(&mut ws, &traj, &multipliers).unwrap();
        let tag = format!("{} q0 {}", row["variant"], row["q0"]);
        assert!(
            kkt.stationarity < 1e-7,
            "{tag}: stationarity {}",
            kkt.stationarity
        );
        assert!(
            kkt.dynamics < 1e-9 && kkt.constraints < 1e-9,
            "{tag}: {kkt:?}"
        );
        // and a perturbed trajectory is not stationary
        let mut bad = traj.clone();
        bad.us[50][0] += 0.01;
        let worse = problem.kkt_residual(&mut ws, &bad, &multipliers).unwrap();
        assert!(
            worse.stationarity > 1e-4 && worse.dynamics > 1e-8,
            "{tag}: {worse:?}"
        );
        checked += 1;
    }
    assert_eq!(checked, 11);
}

/// Issue 19: DDP's final KKT residual comes from the knot derivatives it already holds
/// ([`OcpProblem::kkt_residual_from_knots`]); it is [`OcpProblem::kkt_residual`]'s to the bit, at
/// the reference optima (costates of the recursion) and at a perturbed trajectory with other
/// multipliers, including state and control bound multipliers.
#[test]
fn kkt_residual_from_knots_equals_the_fresh_evaluation_bitwise() {
    let doc = load_json("ocp_solutions.json");
    let mut checked = 0;
    for row in doc["results"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["solver"] == "reference")
        .take(4)
    {
        let problem = reference_problem(row);
        let (nx, nu, t) = (problem.nx(), problem.nu(), problem.horizon);
        let mut traj = reference_trajectory(row);
        let mu = vec_of(&row["multipliers_terminal_equalities"]);
        for perturbed in [false, true] {
            let mut multipliers = Multipliers {
                dynamics: costates(&problem, &traj, &mu),
                terminal: mu.clone(),
                ..Default::default()
            };
            if perturbed {
                traj.us[50][0] += 0.01;
                traj.xs[30][1] -= 0.002;
                let wave = |k: usize, i: usize| (0.1 * (k * 7 + i) as f64).sin();
                multipliers.state_bounds = (0..t)
                    .map(|k| DVector::from_fn(nx, |i, _| wave(k, i)))
                    .collect();
                multipliers.control_bounds = (0..t)
                    .map(|k| DVector::from_fn(nu, |i, _| wave(k, i + 3)))
                    .collect();
            }
            let mut ws = problem.create_workspace();
            let knots: Vec<KnotDerivatives> = (0..t)
                .map(|k| {
                    let mut kd = KnotDerivatives::new(&problem);
                    problem
                        .calc_diff(
                            &mut ws,
                            k,
                            traj.xs[k].as_slice(),
                            traj.us[k].as_slice(),
                            &mut kd,
                        )
                        .unwrap();
                    kd
                })
                .collect();
            let fresh = problem.kkt_residual(&mut ws, &traj, &multipliers).unwrap();
            let reused = problem
                .kkt_residual_from_knots(&mut ws, &traj, &multipliers, &knots)
                .unwrap();
            let bits = |k: &moirl::ocp::KktResidual| {
                [k.stationarity, k.dynamics, k.constraints].map(f64::to_bits)
            };
            assert_eq!(bits(&fresh), bits(&reused), "{} {perturbed}", row["q0"]);
            assert!(fresh.stationarity > 0.0 && fresh.stationarity.is_finite());
        }
        checked += 1;
    }
    assert_eq!(checked, 4);
}
