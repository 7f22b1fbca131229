//! A second URDF arm, `robots/panda_arm.urdf` (7 DOF, Franka Emika's kinematics and limits, the
//! inertias of Gaz et al. 2019; fixed flange, hand and tool-centre-point frames): its dynamics
//! are sane (kinematics at the published home posture, mass matrix symmetric positive
//! definite, RNEA ∘ forward dynamics the identity, gravity torques from the potential energy),
//! and `examples/panda_reach/study.toml` runs from the command line — `simulate --study` →
//! `learn --protocol sipi --rest` → held-out RMSE within 1.3× the oracle's, which
//! `evaluate --weights truth/profile.json` reproduces.

use moirl::dynamics::{load_urdf, Data, Model};
use nalgebra::DVector;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn panda() -> Model {
    load_urdf(root().join("robots/panda_arm.urdf")).unwrap()
}

/// The published home posture `q = (0, −π/4, 0, −3π/4, 0, π/2, π/4)`.
const HOME: [f64; 7] = [
    0.0,
    -std::f64::consts::FRAC_PI_4,
    0.0,
    -3.0 * std::f64::consts::FRAC_PI_4,
    0.0,
    std::f64::consts::FRAC_PI_2,
    std::f64::consts::FRAC_PI_4,
];

#[test]
fn the_panda_model_has_seven_joints_its_frames_and_sane_dynamics() {
    let model = panda();
    assert_eq!((model.nq(), model.nv()), (7, 7));
    for f in ["panda_link0", "panda_link8", "panda_hand", "panda_hand_tcp"] {
        model.frame_id(f).unwrap();
    }
    assert_eq!(model.effort_limit()[0], 87.0);
    assert_eq!(model.effort_limit()[6], 12.0);
    // home: the flange at (0.307, 0, 0.590) m, Franka Emika's home pose of the flange; the
    // tool centre point 0.1034 m below it (the flange points down)
    let mut data = Data::<f64>::new(&model);
    model.forward_kinematics(&mut data, &HOME);
    let flange = model.frame_position(&data, model.frame_id("panda_link8").unwrap());
    let tcp = model.frame_position(&data, model.frame_id("panda_hand_tcp").unwrap());
    for (got, want) in flange.iter().zip([0.307, 0.0, 0.590]) {
        assert!((got - want).abs() < 1e-3, "flange {flange}");
    }
    assert!((tcp - flange - nalgebra::Vector3::new(0.0, 0.0, -0.1034)).amax() < 1e-4);
    let mut rng = StdRng::seed_from_u64(3);
    let (lo, hi) = (model.lower_position_limit(), model.upper_position_limit());
    for _ in 0..20 {
        let q: Vec<f64> = (0..7).map(|j| rng.random_range(lo[j]..hi[j])).collect();
        let v: Vec<f64> = (0..7).map(|_| rng.random_range(-2.0..2.0)).collect();
        let tau: Vec<f64> = (0..7).map(|_| rng.random_range(-10.0..10.0)).collect();
        let m = model.crba(&mut data, &q).clone();
        assert!((&m - m.transpose()).amax() < 1e-12, "M not symmetric");
        let eig = m.clone().symmetric_eigen().eigenvalues;
        assert!(eig.min() > 1e-4, "M not positive definite: {eig}");
        // kinetic energy ½ vᵀ M v > 0
        let vv = DVector::from_column_slice(&v);
        assert!((vv.transpose() * &m * &vv)[(0, 0)] > 0.0);
        // RNEA(q, v, FD(q, v, τ)) = τ
        assert!(model.forward_dynamics(&mut data, &q, &v, &tau));
        let a = data.ddq.as_slice().to_vec();
        let back = model.rnea(&mut data, &q, &v, &a).clone();
        for (b, t) in back.iter().zip(&tau) {
            assert!((b - t).abs() < 1e-8 * (1.0 + t.abs()), "{back} vs {tau:?}");
        }
        // gravity torques g(q) = ∂U/∂q with U = −Σ m_i gᵀ c_i (central differences of the
        // potential energy from the composite centre of mass)
        let zero = vec![0.0; 7];
        let g = model.rnea(&mut data, &q, &zero, &zero).clone();
        let potential = |q: &[f64]| {
            let mut d = Data::<f64>::new(&model);
            potential_energy(&model, &mut d, q)
        };
        for j in 0..7 {
            let h = 1e-6;
            let (mut qp, mut qm) = (q.clone(), q.clone());
            qp[j] += h;
            qm[j] -= h;
            let du = (potential(&qp) - potential(&qm)) / (2.0 * h);
            assert!(
                (du - g[j]).abs() < 1e-5 * (1.0 + g[j].abs()),
                "joint {j}: {du} vs {}",
                g[j]
            );
        }
    }
}

/// `U(q) = −Σ_i m_i gᵀ c_i(q)` (J): the bodies' masses at their world centres of mass, from
/// the spatial inertias the model holds.
fn potential_energy(model: &Model, data: &mut Data<f64>, q: &[f64]) -> f64 {
    model.forward_kinematics(data, q);
    let g = model.gravity;
    let mut u = 0.0;
    for (inertia, world) in data.inertia.iter().zip(&data.world_m_body) {
        let c = world.transform_point(&inertia.com);
        u -= inertia.mass * g.dot(&c);
    }
    u
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn moirl(args: &[&str]) -> Output {
    let out = Command::new(env!("CARGO_BIN_EXE_moirl"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "moirl {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn panda_reaches_are_simulated_and_learned_back_with_sipi() {
    let tmp = std::env::temp_dir().join(format!("moirl-panda-study-{}", std::process::id()));
    std::fs::remove_dir_all(&tmp).ok();
    let (data, run, eval) = (tmp.join("data"), tmp.join("run"), tmp.join("oracle"));
    let study = root().join("examples/panda_reach/study.toml");
    let start = std::time::Instant::now();
    moirl(&[
        "simulate",
        "--study",
        s(&study),
        "--out",
        s(&data),
        "--quiet",
    ]);
    let header = std::fs::read_to_string(data.join("R1/C1_01.csv")).unwrap();
    assert!(
        header.starts_with("time,q1,q2,q3,q4,q5,q6,q7,v1,"),
        "{}",
        &header[..60]
    );
    // the default profile: built for the three features over the study's 4 windows, the
    // first feature heaviest at the ends, the second mid-movement
    let truth = json(&data.join("truth/profile.json"));
    let w = |s: usize, i: usize| truth["windows"][s][i].as_f64().unwrap();
    assert!(w(0, 0) > w(1, 0) && w(1, 1) > w(0, 1), "{truth}");
    moirl(&[
        "learn",
        "--dataset",
        s(&data),
        "--protocol",
        "sipi",
        "--rest",
        "--study",
        s(&study),
        "--out",
        s(&run),
        "--quiet",
    ]);
    moirl(&[
        "evaluate",
        "--dataset",
        s(&data),
        "--weights",
        s(&data.join("truth/profile.json")),
        "--study",
        s(&study),
        "--out",
        s(&eval),
        "--quiet",
    ]);
    let wall = start.elapsed().as_secs_f64();
    // held-out RMSE over the seven joints (the case files hold every joint's)
    let held_out_mean = |c: &serde_json::Value| {
        let rows: Vec<f64> = c["errors"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|e| e["held_out"] == true)
            .map(|e| {
                let all = e["rmse_joints_deg"].as_array().unwrap();
                assert_eq!(all.len(), 7);
                all.iter().map(|v| v.as_f64().unwrap()).sum::<f64>() / 7.0
            })
            .collect();
        assert!(!rows.is_empty());
        rows.iter().sum::<f64>() / rows.len() as f64
    };
    let sipi = json(&run.join("cases/sipi.json"));
    let oracle = json(&run.join("cases/oracle.json"));
    let (learned, best) = (held_out_mean(&sipi), held_out_mean(&oracle));
    println!(
        "Panda SIPI: held-out RMSE {learned:.3}° against the oracle's {best:.3}° ({:.2}×), {} OCP solves, fit {:.1} s, all three commands {wall:.1} s",
        learned / best,
        sipi["outcome"]["ocp_solves"],
        sipi["outcome"]["time_s"].as_f64().unwrap()
    );
    assert!(learned <= 1.3 * best, "{learned} vs oracle {best}");
    // `evaluate --weights` the truth predicts every trial as the run's oracle (q1, q2 columns)
    let rows = |csv: String, prefix: &str| -> Vec<String> {
        csv.lines()
            .filter(|l| l.starts_with(prefix))
            .map(|l| l.split_once(',').unwrap().1.to_string())
            .collect()
    };
    let evaluated = rows(
        std::fs::read_to_string(eval.join("rmse.csv")).unwrap(),
        "fixed,",
    );
    let in_run = rows(
        std::fs::read_to_string(run.join("rmse.csv")).unwrap(),
        "oracle,",
    );
    assert_eq!(evaluated.len(), 6);
    assert_eq!(evaluated, in_run);
    std::fs::remove_dir_all(&tmp).ok();
}
