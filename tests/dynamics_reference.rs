//! Rigid-body quantities against Pinocchio 4.0.0 (`tests/data/*_dynamics.json`), within 1e-9
//! relative / 1e-12 absolute.

mod common;
use common::*;
use moirl::dynamics::{load_urdf, Data, Model};

const REL: f64 = 1e-9;
const ABS: f64 = 1e-12;

fn row_major(m: &nalgebra::DMatrix<f64>) -> Vec<f64> {
    let mut out = Vec::with_capacity(m.len());
    for r in 0..m.nrows() {
        for c in 0..m.ncols() {
            out.push(m[(r, c)]);
        }
    }
    out
}

fn check_robot(reference: &str) {
    let doc = load_json(reference);
    let urdf = doc["urdf"].as_str().unwrap();
    let model: Model = load_urdf(data_path(&format!("robots/{urdf}"))).unwrap();
    let names: Vec<&str> = doc["joint_names"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_str().unwrap())
        .collect();
    assert_eq!(model.joint_names(), names, "{reference}: joint order");
    let mut data = Data::<f64>::new(&model);
    for (s, sample) in doc["samples"].as_array().unwrap().iter().enumerate() {
        let tag = |what: &str| format!("{reference} sample {s} {what}");
        let (q, v, a, tau) = (
            vec_of(&sample["q"]),
            vec_of(&sample["v"]),
            vec_of(&sample["a"]),
            vec_of(&sample["tau"]),
        );
        model.crba(&mut data, &q);
        assert_close(
            &tag("mass_matrix"),
            &row_major(&data.mass_matrix),
            &mat_of(&sample["mass_matrix"]).2,
            REL,
            ABS,
        );
        let rnea = model.rnea(&mut data, &q, &v, &a).as_slice().to_vec();
        assert_close(&tag("rnea"), &rnea, &vec_of(&sample["rnea"]), REL, ABS);
        for (name, frame) in sample["frames"].as_object().unwrap() {
            let id = model.frame_id(name).unwrap();
            assert_close(
                &tag(&format!("{name} position")),
                model.frame_position(&data, id).as_slice(),
                &vec_of(&frame["position"]),
                REL,
                ABS,
            );
            assert_close(
                &tag(&format!("{name} velocity")),
                model.frame_linear_velocity(&data, id).as_slice(),
                &vec_of(&frame["linear_velocity"]),
                REL,
                ABS,
            );
        }
        let nle = model
            .nonlinear_effects(&mut data, &q, &v)
            .as_slice()
            .to_vec();
        assert_close(&tag("nle"), &nle, &vec_of(&sample["nle"]), REL, ABS);
        let g = model.gravity_torque(&mut data, &q).as_slice().to_vec();
        assert_close(
            &tag("gravity_torque"),
            &g,
            &vec_of(&sample["gravity_torque"]),
            REL,
            ABS,
        );
        assert!(model.forward_dynamics_derivatives(&mut data, &q, &v, &tau));
        assert_close(
            &tag("aba"),
            data.ddq.as_slice(),
            &vec_of(&sample["aba"]),
            REL,
            ABS,
        );
        assert_close(
            &tag("daba_dq"),
            &row_major(&data.da_dq),
            &mat_of(&sample["daba_dq"]).2,
            REL,
            ABS,
        );
        assert_close(
            &tag("daba_dv"),
            &row_major(&data.da_dv),
            &mat_of(&sample["daba_dv"]).2,
            REL,
            ABS,
        );
        assert_close(
            &tag("daba_dtau"),
            &row_major(&data.mass_inverse),
            &mat_of(&sample["daba_dtau"]).2,
            REL,
            ABS,
        );
    }
}

#[test]
fn arm2dof_matches_pinocchio() {
    check_robot("arm2dof_dynamics.json");
}

#[test]
fn ur5_matches_pinocchio() {
    check_robot("ur5_dynamics.json");
}

#[test]
fn double_pendulum_matches_pinocchio() {
    check_robot("double_pendulum_dynamics.json");
}

#[test]
fn tree_test_matches_pinocchio() {
    check_robot("tree_test_dynamics.json");
}

/// The inertias about the joint origins that `Data::new` sets up (the derivative pass's
/// `I_o = I_c + m(|c|² 1 − c cᵀ)`, kg·m²) equal that formula summed in plain loops, on every
/// test robot and the human arm. (Built for x86-64-v3 by rustc 1.95, nalgebra's outer product
/// `c cᵀ` there came out with `c_z²` in place of `c_y c_z`: README, "Benchmarks", twenty-third
/// step; this names the quantity that was wrong.)
#[test]
fn origin_inertias_are_the_parallel_axis_formula() {
    let human_arm = concat!(env!("CARGO_MANIFEST_DIR"), "/robots/human_arm_planar.urdf");
    for file in [
        data_path("robots/arm2dof.urdf"),
        data_path("robots/ur5_robot.urdf"),
        data_path("robots/tree_test.urdf"),
        human_arm.into(),
    ] {
        let model = load_urdf(&file).unwrap();
        let data = Data::<f64>::new(&model);
        for (i, (body, origin)) in data.inertia.iter().zip(&data.inertia_origin).enumerate() {
            let c = body.com;
            let cc: f64 = (0..3).map(|k| c[k] * c[k]).sum();
            for a in 0..3 {
                for b in 0..3 {
                    let delta = if a == b { 1.0 } else { 0.0 };
                    let want = body.inertia_com[(a, b)] + body.mass * (delta * cc - c[a] * c[b]);
                    let got = origin.inertia_origin[(a, b)];
                    assert!(
                        (got - want).abs() <= 1e-12 * (1.0 + want.abs()),
                        "{}: body {i} entry ({a}, {b}): {got} against {want}",
                        file.display()
                    );
                }
            }
        }
    }
}
