//! Exact derivatives against central finite differences, and the arm reference vectors
//! (frame Jacobian, one semi-implicit Euler step) of `arm2dof_vectors.json`.

mod common;
use common::*;
use moirl::dynamics::{load_urdf, Data, Dynamics, Integrator, Model, RigidBodyDynamics};
use nalgebra::DMatrix;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use std::sync::Arc;

const ROBOTS: [&str; 5] = [
    "arm2dof.urdf",
    "ur5_robot.urdf",
    "double_pendulum.urdf",
    "tree_test.urdf",
    "panda_arm.urdf",
];
const H: f64 = 1e-6;

/// A test robot of `tests/data/robots/`, else one of the crate's `robots/`.
fn model(name: &str) -> Model {
    let test = data_path(&format!("robots/{name}"));
    let path = if test.is_file() {
        test
    } else {
        std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("robots/{name}"))
    };
    load_urdf(path).unwrap()
}

fn random_state(model: &Model, rng: &mut StdRng) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let n = model.nv();
    let q = (0..n)
        .map(|i| {
            let j = &model.joints[i];
            let (lo, hi) = (j.limits.lower.max(-3.0), j.limits.upper.min(3.0));
            rng.random_range(lo..hi)
        })
        .collect();
    let v = (0..n).map(|_| rng.random_range(-2.0..2.0)).collect();
    let tau = (0..n).map(|_| rng.random_range(-5.0..5.0)).collect();
    (q, v, tau)
}

/// Central differences of `f: R^n → R^m` at `x`, as an m × n matrix.
fn central_diff(x: &[f64], m: usize, mut f: impl FnMut(&[f64]) -> Vec<f64>) -> DMatrix<f64> {
    let mut jac = DMatrix::zeros(m, x.len());
    let mut xp = x.to_vec();
    for c in 0..x.len() {
        xp[c] = x[c] + H;
        let fp = f(&xp);
        xp[c] = x[c] - H;
        let fm = f(&xp);
        xp[c] = x[c];
        for r in 0..m {
            jac[(r, c)] = (fp[r] - fm[r]) / (2.0 * H);
        }
    }
    jac
}

fn assert_mat_close(what: &str, got: &DMatrix<f64>, want: &DMatrix<f64>, tol: f64) {
    let scale = 1.0 + want.amax();
    let err = (got - want).amax();
    assert!(
        err <= tol * scale,
        "{what}: max error {err:.3e} (scale {scale:.3e})\n got {got}\n want {want}"
    );
}

#[test]
fn forward_dynamics_derivatives_match_finite_differences() {
    let mut rng = StdRng::seed_from_u64(7);
    for name in ROBOTS {
        let model = model(name);
        let n = model.nv();
        let mut data = Data::<f64>::new(&model);
        let mut fd = Data::<f64>::new(&model);
        for _ in 0..5 {
            let (q, v, tau) = random_state(&model, &mut rng);
            assert!(model.forward_dynamics_derivatives(&mut data, &q, &v, &tau));
            let mut aba = |q: &[f64], v: &[f64], t: &[f64]| {
                assert!(model.forward_dynamics(&mut fd, q, v, t));
                fd.ddq.as_slice().to_vec()
            };
            let dq = central_diff(&q, n, |x| aba(x, &v, &tau));
            let dv = central_diff(&v, n, |x| aba(&q, x, &tau));
            let dt = central_diff(&tau, n, |x| aba(&q, &v, x));
            assert_mat_close(&format!("{name} da/dq"), &data.da_dq, &dq, 1e-6);
            assert_mat_close(&format!("{name} da/dv"), &data.da_dv, &dv, 1e-6);
            assert_mat_close(&format!("{name} da/dtau"), &data.mass_inverse, &dt, 1e-6);
            // ∂(vᵀ M v)/∂q
            let mut kin = |q: &[f64]| {
                model.crba(&mut fd, q);
                let vv = nalgebra::DVector::from_column_slice(&v);
                vec![(vv.transpose() * &fd.mass_matrix * &vv)[(0, 0)]]
            };
            let dk = central_diff(&q, 1, &mut kin);
            let got = DMatrix::from_row_slice(1, n, data.dkinetic_dq.as_slice());
            assert_mat_close(&format!("{name} d(vMv)/dq"), &got, &dk, 1e-6);
        }
    }
}

#[test]
fn inverse_dynamics_derivatives_match_finite_differences() {
    let mut rng = StdRng::seed_from_u64(11);
    for name in ROBOTS {
        let model = model(name);
        let n = model.nv();
        let mut data = Data::<f64>::new(&model);
        let mut fd = Data::<f64>::new(&model);
        let (q, v, a) = random_state(&model, &mut rng);
        model.rnea_derivatives(&mut data, &q, &v, &a);
        let mut id = |q: &[f64], v: &[f64]| model.rnea(&mut fd, q, v, &a).as_slice().to_vec();
        let dq = central_diff(&q, n, |x| id(x, &v));
        let dv = central_diff(&v, n, |x| id(&q, x));
        assert_mat_close(&format!("{name} dID/dq"), &data.did_dq, &dq, 1e-6);
        assert_mat_close(&format!("{name} dID/dv"), &data.did_dv, &dv, 1e-6);
    }
}

#[test]
fn frame_jacobian_and_velocity_derivatives_match_finite_differences() {
    let mut rng = StdRng::seed_from_u64(3);
    for name in ROBOTS {
        let model = model(name);
        let n = model.nv();
        let mut data = Data::<f64>::new(&model);
        let mut fd = Data::<f64>::new(&model);
        for frame in 0..model.frames.len() {
            let (q, v, _) = random_state(&model, &mut rng);
            let zero = vec![0.0; n];
            model.rnea(&mut data, &q, &v, &zero);
            let mut jac = DMatrix::zeros(6, n);
            model.frame_jacobian(&data, frame, &mut jac);
            let mut pos = |q: &[f64]| {
                model.forward_kinematics(&mut fd, q);
                model.frame_position(&fd, frame).as_slice().to_vec()
            };
            let jp = central_diff(&q, 3, &mut pos);
            assert_mat_close(
                &format!("{name} frame {frame} J"),
                &jac.rows(0, 3).into_owned(),
                &jp,
                1e-7,
            );
            let (mut dq, mut dv) = (DMatrix::zeros(3, n), DMatrix::zeros(3, n));
            model.frame_velocity_derivatives(&data, frame, &v, &mut dq, &mut dv);
            let mut vel = |q: &[f64], v: &[f64]| {
                model.rnea(&mut fd, q, v, &zero);
                model.frame_linear_velocity(&fd, frame).as_slice().to_vec()
            };
            let vq = central_diff(&q, 3, |x| vel(x, &v));
            let vv = central_diff(&v, 3, |x| vel(&q, x));
            assert_mat_close(&format!("{name} frame {frame} dv/dq"), &dq, &vq, 1e-6);
            assert_mat_close(&format!("{name} frame {frame} dv/dv"), &dv, &vv, 1e-7);
            // the velocity equals J v, and the angular rows give the body's angular velocity
            let jv = jac.rows(0, 3) * nalgebra::DVector::from_column_slice(&v);
            let got = model.frame_linear_velocity(&data, frame);
            assert!((jv - got).amax() < 1e-12, "{name}: J v");
        }
    }
}

#[test]
fn discrete_dynamics_jacobians_match_finite_differences() {
    let mut rng = StdRng::seed_from_u64(5);
    for name in ROBOTS {
        for integrator in [Integrator::SemiImplicitEuler, Integrator::Rk4] {
            let model = Arc::new(model(name));
            let dynamics = RigidBodyDynamics::new(model.clone(), 0.01, integrator).unwrap();
            let (nx, nu) = (dynamics.nx(), dynamics.nu());
            let mut data = dynamics.create_data();
            let mut fd_data = dynamics.create_data();
            let (q, v, u) = random_state(&model, &mut rng);
            let x = [q, v].concat();
            let mut xn = vec![0.0; nx];
            let (mut fx, mut fu) = (DMatrix::zeros(nx, nx), DMatrix::zeros(nx, nu));
            dynamics
                .step_derivatives(&mut data, &x, &u, &mut xn, &mut fx, &mut fu)
                .unwrap();
            let mut step = |x: &[f64], u: &[f64]| {
                let mut out = vec![0.0; nx];
                dynamics.step(&mut fd_data, x, u, &mut out).unwrap();
                out
            };
            let plain = step(&x, &u);
            assert_close("step vs step_derivatives", &plain, &xn, 0.0, 1e-14);
            let dx = central_diff(&x, nx, |z| step(z, &u));
            let du = central_diff(&u, nx, |w| step(&x, w));
            assert_mat_close(&format!("{name} {integrator:?} Fx"), &fx, &dx, 1e-7);
            assert_mat_close(&format!("{name} {integrator:?} Fu"), &fu, &du, 1e-7);
        }
    }
}

#[test]
fn rk4_is_fourth_order_and_euler_first_order() {
    // Halving dt divides the global error over a fixed horizon by ~2^4 (RK4) and ~2 (Euler).
    let model = Arc::new(model("arm2dof.urdf"));
    let x = [0.3, 1.2, 1.0, -0.5];
    let u = [2.0, 1.0];
    let horizon = 0.08;
    let simulate = |integrator, steps: usize| {
        let dynamics =
            RigidBodyDynamics::new(model.clone(), horizon / steps as f64, integrator).unwrap();
        let mut data = dynamics.create_data();
        let mut state = x.to_vec();
        let mut next = vec![0.0; 4];
        for _ in 0..steps {
            dynamics.step(&mut data, &state, &u, &mut next).unwrap();
            state.copy_from_slice(&next);
        }
        state
    };
    let truth = simulate(Integrator::Rk4, 4096);
    let err = |integrator, steps| {
        let s = simulate(integrator, steps);
        s.iter()
            .zip(&truth)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
    };
    let rk_ratio = err(Integrator::Rk4, 8) / err(Integrator::Rk4, 16);
    let eu_ratio = err(Integrator::SemiImplicitEuler, 64) / err(Integrator::SemiImplicitEuler, 128);
    assert!(
        (12.0..20.0).contains(&rk_ratio),
        "RK4 global error ratio {rk_ratio}"
    );
    assert!(
        (1.7..2.3).contains(&eu_ratio),
        "Euler global error ratio {eu_ratio}"
    );
}

#[test]
fn arm_reference_vectors_jacobian_and_euler_step() {
    let doc = load_json("arm2dof_vectors.json");
    let model = Arc::new(model("arm2dof.urdf"));
    let dynamics =
        RigidBodyDynamics::new(model.clone(), 0.01, Integrator::SemiImplicitEuler).unwrap();
    let mut data = dynamics.create_data();
    let mut rb = Data::<f64>::new(&model);
    let hand = model.frame_id("hand").unwrap();
    let wrist = model.frame_id("wrist").unwrap();
    for (s, sample) in doc["samples"].as_array().unwrap().iter().enumerate() {
        let (q, v, a, tau) = (
            vec_of(&sample["q"]),
            vec_of(&sample["v"]),
            vec_of(&sample["a"]),
            vec_of(&sample["tau"]),
        );
        model.rnea(&mut rb, &q, &v, &a);
        assert_close(
            &format!("{s} rnea"),
            rb.tau.as_slice(),
            &vec_of(&sample["rnea"]),
            1e-9,
            1e-12,
        );
        assert_close(
            &format!("{s} hand_pos"),
            model.frame_position(&rb, hand).as_slice(),
            &vec_of(&sample["hand_pos"]),
            1e-9,
            1e-12,
        );
        assert_close(
            &format!("{s} wrist_pos"),
            model.frame_position(&rb, wrist).as_slice(),
            &vec_of(&sample["wrist_pos"]),
            1e-9,
            1e-12,
        );
        assert_close(
            &format!("{s} hand_vel"),
            model.frame_linear_velocity(&rb, hand).as_slice(),
            &vec_of(&sample["hand_vel_lwa"]),
            1e-9,
            1e-12,
        );
        let mut jac = DMatrix::zeros(6, 2);
        model.frame_jacobian(&rb, hand, &mut jac);
        let (_, _, want) = mat_of(&sample["hand_jac_lwa_linear"]);
        let got: Vec<f64> = (0..3)
            .flat_map(|r| (0..2).map(move |c| (r, c)))
            .map(|rc| jac[rc])
            .collect();
        assert_close(&format!("{s} hand_jac"), &got, &want, 1e-9, 1e-12);
        let step = &sample["euler_step"];
        assert_eq!(step["dt"].as_f64(), Some(0.01));
        let x = [q.clone(), v.clone()].concat();
        let mut xn = vec![0.0; 4];
        dynamics.step(&mut data, &x, &tau, &mut xn).unwrap();
        assert_close(
            &format!("{s} q_next"),
            &xn[..2],
            &vec_of(&step["q_next"]),
            1e-9,
            1e-12,
        );
        assert_close(
            &format!("{s} v_next"),
            &xn[2..],
            &vec_of(&step["v_next"]),
            1e-9,
            1e-12,
        );
    }
}
