//! Every registered feature: gradient and Hessian against finite differences at random states
//! of the 2-DOF arm and the UR5, curvature checks, serde round trip; feature totals of the
//! reference trajectories; configuration errors.

mod common;
use common::*;
use moirl::cost::{
    registered_feature_names, Curvature, Feature, FeatureSet, KnotContext, WeightSchedule,
};
use moirl::dynamics::{load_urdf, Data, Model, Tangents};
use nalgebra::{DMatrix, DVector};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

const DT: f64 = 0.01;

fn feature(name: &str) -> Box<dyn Feature> {
    let frame = if name == "hand_velocity" {
        Some("tool0")
    } else {
        None
    };
    let mut json = serde_json::json!({ "type": name });
    if let Some(f) = frame {
        json["frame"] = f.into();
    }
    serde_json::from_value(json).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// Evaluates `f(ctx)` at knot variables z = (q, v, u, u_prev).
fn with_context<R>(model: &Model, z: &[f64], f: impl FnOnce(&KnotContext) -> R) -> R {
    let n = model.nv();
    let mut data = Data::<f64>::new(model);
    let (q, v, u, up) = (&z[..n], &z[n..2 * n], &z[2 * n..3 * n], &z[3 * n..]);
    assert!(model.forward_dynamics_derivatives(&mut data, q, v, u));
    let scratch = KnotContext::new_frame_scratch(n);
    let ctx = KnotContext {
        model,
        data: &data,
        q,
        v,
        u,
        u_prev: up,
        dt: DT,
        frame_scratch: &scratch,
    };
    f(&ctx)
}

fn derivatives(model: &Model, feat: &dyn Feature, z: &[f64]) -> (f64, DVector<f64>, DMatrix<f64>) {
    let m = z.len();
    with_context(model, z, |ctx| {
        let (mut g, mut h) = (DVector::zeros(m), DMatrix::zeros(m, m));
        let v = feat.accumulate_derivatives(ctx, 1.0, &mut g, &mut h);
        (v, g, h)
    })
}

fn fd_jacobian(z: &[f64], rows: usize, mut f: impl FnMut(&[f64]) -> Vec<f64>) -> DMatrix<f64> {
    let h = 1e-6;
    let mut jac = DMatrix::zeros(rows, z.len());
    let mut zp = z.to_vec();
    for c in 0..z.len() {
        zp[c] = z[c] + h;
        let fp = f(&zp);
        zp[c] = z[c] - h;
        let fm = f(&zp);
        zp[c] = z[c];
        for r in 0..rows {
            jac[(r, c)] = (fp[r] - fm[r]) / (2.0 * h);
        }
    }
    jac
}

fn assert_close_mat(what: &str, got: &DMatrix<f64>, want: &DMatrix<f64>, tol: f64) {
    let err = (got - want).amax();
    let scale = 1.0 + want.amax();
    assert!(
        err <= tol * scale,
        "{what}: error {err:.3e} (scale {scale:.2e})\ngot {got}\nwant {want}"
    );
}

fn random_z(model: &Model, rng: &mut StdRng) -> Vec<f64> {
    let n = model.nv();
    let mut z = Vec::with_capacity(4 * n);
    for j in &model.joints {
        z.push(rng.random_range(j.limits.lower.max(-2.5)..j.limits.upper.min(2.5)));
    }
    z.extend((0..n).map(|_| rng.random_range(-2.0..2.0)));
    z.extend((0..2 * n).map(|_| rng.random_range(-6.0..6.0)));
    z
}

#[test]
fn the_seven_study_features_are_registered() {
    let names = registered_feature_names();
    for n in FeatureSet::reaching_study().names() {
        assert!(names.contains(&n), "{n} not in {names:?}");
    }
}

#[test]
fn every_registered_feature_has_correct_derivatives() {
    let mut rng = StdRng::seed_from_u64(42);
    let names = registered_feature_names();
    assert!(names.len() >= 7);
    for robot in ["arm2dof.urdf", "ur5_robot.urdf"] {
        let model = load_urdf(data_path(&format!("robots/{robot}"))).unwrap();
        for name in &names {
            let mut feat = feature(name);
            if robot == "arm2dof.urdf" && name == "hand_velocity" {
                feat = serde_json::from_value(serde_json::json!({"type": name})).unwrap();
            }
            feat.prepare(&model)
                .unwrap_or_else(|e| panic!("{robot} {name}: {e}"));
            for trial in 0..4 {
                let tag = format!("{robot} {name} #{trial}");
                let z = random_z(&model, &mut rng);
                let (value, grad, hess) = derivatives(&model, feat.as_ref(), &z);
                let plain = with_context(&model, &z, |ctx| feat.value(ctx));
                assert!(
                    (value - plain).abs() <= 1e-12 * (1.0 + plain.abs()),
                    "{tag}: value"
                );
                // gradient against central differences of the value
                let fd = fd_jacobian(&z, 1, |zz| {
                    vec![with_context(&model, zz, |ctx| feat.value(ctx))]
                });
                assert_close_mat(
                    &format!("{tag} gradient"),
                    &DMatrix::from_row_slice(1, z.len(), grad.as_slice()),
                    &fd,
                    1e-6,
                );
                // symmetric positive semidefinite curvature
                assert_close_mat(&format!("{tag} symmetry"), &hess, &hess.transpose(), 1e-14);
                let min_eig = hess.clone().symmetric_eigenvalues().min();
                assert!(
                    min_eig >= -1e-9 * (1.0 + hess.amax()),
                    "{tag}: Hessian not PSD ({min_eig})"
                );
                match feat.curvature() {
                    Curvature::Exact => {
                        let fd_h = fd_jacobian(&z, z.len(), |zz| {
                            derivatives(&model, feat.as_ref(), zz).1.as_slice().to_vec()
                        });
                        assert_close_mat(&format!("{tag} exact Hessian"), &hess, &fd_h, 1e-6);
                    }
                    Curvature::GaussNewton => {
                        let mut r = Vec::new();
                        with_context(&model, &z, |ctx| feat.residual(ctx, &mut r));
                        assert!(
                            !r.is_empty(),
                            "{tag}: Gauss–Newton feature without residual"
                        );
                        let rr: f64 = r.iter().map(|x| x * x).sum();
                        assert!(
                            (rr - value).abs() <= 1e-12 * (1.0 + value),
                            "{tag}: φ = |r|²"
                        );
                        let jr = fd_jacobian(&z, r.len(), |zz| {
                            let mut out = Vec::new();
                            with_context(&model, zz, |ctx| feat.residual(ctx, &mut out));
                            out
                        });
                        assert_close_mat(
                            &format!("{tag} Gauss–Newton 2JᵀJ"),
                            &hess,
                            &(jr.transpose() * &jr * 2.0),
                            1e-6,
                        );
                    }
                    Curvature::PsdPart => {
                        // H_psd − H_exact is PSD: only negative curvature was dropped
                        let dropped = &hess - fd_hessian(&model, feat.as_ref(), &z);
                        let min = dropped.symmetric_eigenvalues().min();
                        assert!(
                            min >= -1e-5 * (1.0 + hess.amax()),
                            "{tag}: dropped curvature has eigenvalue {min}"
                        );
                    }
                }
                // serde round trip keeps the type and the parameters
                let json = serde_json::to_string(&feat).unwrap();
                let mut back: Box<dyn Feature> = serde_json::from_str(&json).unwrap();
                back.prepare(&model).unwrap();
                assert_eq!(back.typetag_name(), feat.typetag_name());
                let again = with_context(&model, &z, |ctx| back.value(ctx));
                assert_eq!(again, plain, "{tag}: round trip");
            }
        }
    }
}

#[test]
fn every_registered_feature_has_an_exact_hessian_equal_to_differences_of_its_gradient() {
    let mut rng = StdRng::seed_from_u64(7);
    for robot in ["arm2dof.urdf", "ur5_robot.urdf"] {
        let model = load_urdf(data_path(&format!("robots/{robot}"))).unwrap();
        let n = model.nv();
        let mut tangents = Tangents::new(&model);
        for name in registered_feature_names() {
            let mut feat = feature(&name);
            if robot == "arm2dof.urdf" && name == "hand_velocity" {
                feat = serde_json::from_value(serde_json::json!({"type": name})).unwrap();
            }
            feat.prepare(&model).unwrap();
            for trial in 0..4 {
                let tag = format!("{robot} {name} #{trial}");
                let z = random_z(&model, &mut rng);
                assert!(model.tangents(&mut tangents, &z[..n], &z[n..2 * n], &z[2 * n..3 * n]));
                let (_, _, mut exact) = derivatives(&model, feat.as_ref(), &z);
                let supported = with_context(&model, &z, |ctx| {
                    feat.accumulate_curvature_correction(ctx, &tangents, 1.0, &mut exact)
                });
                assert!(supported, "{tag}: built-in feature without exact Hessian");
                assert_close_mat(
                    &format!("{tag} exact Hessian"),
                    &exact,
                    &fd_hessian(&model, feat.as_ref(), &z),
                    1e-6,
                );
            }
        }
    }
}

fn fd_hessian(model: &Model, feat: &dyn Feature, z: &[f64]) -> DMatrix<f64> {
    let m = fd_jacobian(z, z.len(), |zz| {
        derivatives(model, feat, zz).1.as_slice().to_vec()
    });
    (&m + m.transpose()) * 0.5
}

#[test]
fn energy_drops_negative_curvature_that_matters() {
    // where vᵀu < 0, the PSD part must differ from the positive-coupling one: the v–u block sign
    let model = load_urdf(data_path("robots/arm2dof.urdf")).unwrap();
    let energy = feature("energy");
    let z = [0.3, 0.8, 1.0, -0.5, -2.0, 1.0, 0.0, 0.0];
    let (_, _, h) = derivatives(&model, energy.as_ref(), &z);
    assert!(
        h[(2, 4)] < 0.0 && h[(3, 5)] < 0.0,
        "coupling sign follows sign(vᵀu): {h}"
    );
}

/// The curvature `energy` documents: over the (v, u) blocks, `(ε/φ³) g gᵀ + (|s|/2φ) [[I, σI],
/// [σI, I]]` with `s = vᵀu`, `φ = √(s² + ε)`, `g = (u, v)`, `σ = sign(s)`; zero elsewhere.
fn energy_documented_curvature(z: &[f64], n: usize, epsilon: f64) -> DMatrix<f64> {
    let (v, u) = (&z[n..2 * n], &z[2 * n..3 * n]);
    let s: f64 = v.iter().zip(u).map(|(a, b)| a * b).sum();
    let phi = (s * s + epsilon).sqrt();
    let sigma = if s > 0.0 { 1.0 } else { -1.0 };
    let mut g = DVector::zeros(z.len());
    for i in 0..n {
        g[n + i] = u[i];
        g[2 * n + i] = v[i];
    }
    let mut h = &g * g.transpose() * (epsilon / phi.powi(3));
    for i in 0..n {
        h[(n + i, n + i)] += s.abs() / (2.0 * phi);
        h[(2 * n + i, 2 * n + i)] += s.abs() / (2.0 * phi);
        h[(n + i, 2 * n + i)] += sigma * s.abs() / (2.0 * phi);
        h[(2 * n + i, n + i)] += sigma * s.abs() / (2.0 * phi);
    }
    h
}

#[test]
fn energy_curvature_is_its_documented_formula() {
    // both signs of the power vᵀu, near-zero power, and the default and another ε; on the 2-DOF
    // arm and the 6-DOF UR5
    let cases: [(&str, f64, [f64; 2]); 3] = [
        ("arm2dof.urdf", 1e-2, [1.0, 1.0]),
        ("arm2dof.urdf", 0.3, [1.0, -1.0]),
        ("ur5_robot.urdf", 1e-2, [1.0, -1.0]),
    ];
    let mut rng = StdRng::seed_from_u64(5);
    for (robot, epsilon, signs) in cases {
        let model = load_urdf(data_path(&format!("robots/{robot}"))).unwrap();
        let n = model.nv();
        let mut energy: Box<dyn Feature> =
            serde_json::from_value(serde_json::json!({"type": "energy", "epsilon": epsilon}))
                .unwrap();
        energy.prepare(&model).unwrap();
        for (k, sign) in signs.into_iter().chain([0.0]).enumerate() {
            let mut z = random_z(&model, &mut rng);
            // v and u parallel (sign > 0), anti-parallel (< 0), or orthogonal-ish (s ≈ 0.01)
            if sign != 0.0 {
                for i in 0..n {
                    z[2 * n + i] = sign * 3.0 * z[n + i];
                }
            } else {
                for i in 0..n {
                    z[n + i] = 0.0;
                    z[2 * n + i] = 1.0;
                }
                z[n] = 0.01;
            }
            let tag = format!("{robot} ε {epsilon} #{k}");
            let weight = 1.7;
            let used = with_context(&model, &z, |ctx| {
                let (mut g, mut h) = (DVector::zeros(z.len()), DMatrix::zeros(z.len(), z.len()));
                energy.accumulate_derivatives(ctx, weight, &mut g, &mut h);
                h
            });
            let want = energy_documented_curvature(&z, n, epsilon) * weight;
            assert_close_mat(&format!("{tag}: documented curvature"), &used, &want, 1e-12);
            // two-sided against the exact Hessian: what is dropped is exactly the negative part
            // of the v–u coupling, (|s|/2φ)·[[I, −σI], [−σI, I]]
            let s: f64 = (0..n).map(|i| z[n + i] * z[2 * n + i]).sum();
            let phi = (s * s + epsilon).sqrt();
            let sigma = if s > 0.0 { 1.0 } else { -1.0 };
            let mut dropped = DMatrix::zeros(z.len(), z.len());
            for i in 0..n {
                dropped[(n + i, n + i)] = s.abs() / (2.0 * phi);
                dropped[(2 * n + i, 2 * n + i)] = s.abs() / (2.0 * phi);
                dropped[(n + i, 2 * n + i)] = -sigma * s.abs() / (2.0 * phi);
                dropped[(2 * n + i, n + i)] = -sigma * s.abs() / (2.0 * phi);
            }
            let exact = fd_hessian(&model, energy.as_ref(), &z);
            assert_close_mat(
                &format!("{tag}: curvature − exact Hessian"),
                &(&used / weight - exact),
                &dropped,
                1e-6,
            );
        }
    }
}

#[test]
fn accumulation_is_linear_in_the_weight() {
    let model = load_urdf(data_path("robots/arm2dof.urdf")).unwrap();
    let mut set = FeatureSet::reaching_study();
    set.prepare(&model).unwrap();
    let z = random_z(&model, &mut StdRng::seed_from_u64(1));
    for feat in &set.features {
        let (_, g1, h1) = derivatives(&model, feat.as_ref(), &z);
        let (g3, h3) = with_context(&model, &z, |ctx| {
            let (mut g, mut h) = (
                DVector::from_element(8, 1.0),
                DMatrix::from_element(8, 8, 1.0),
            );
            feat.accumulate_derivatives(ctx, 3.0, &mut g, &mut h);
            (g, h)
        });
        assert!((g3 - DVector::from_element(8, 1.0) - g1 * 3.0).amax() < 1e-9);
        assert!((h3 - DMatrix::from_element(8, 8, 1.0) - h1 * 3.0).amax() < 1e-9);
    }
}

#[test]
fn feature_totals_of_the_reference_trajectories_match() {
    assert_eq!(check_reference_totals("ocp_solutions.json"), 28);
    assert!(check_reference_totals("ocp_active_bounds.json") >= 10);
}

/// Checks every row of a reference file; returns the number of rows checked.
fn check_reference_totals(file: &str) -> usize {
    let doc = load_json(file);
    let model = load_urdf(data_path("robots/arm2dof.urdf")).unwrap();
    let mut set = FeatureSet::reaching_study();
    set.prepare(&model).unwrap();
    let json_names = [
        "hand_vel",
        "energy",
        "geodesic",
        "joint_acc",
        "torque_change",
        "joint_vel",
        "torque",
    ];
    let mut data = Data::<f64>::new(&model);
    let mut checked = 0;
    for row in doc["results"].as_array().unwrap() {
        let xs: Vec<Vec<f64>> = row["xs"].as_array().unwrap().iter().map(vec_of).collect();
        let us: Vec<Vec<f64>> = row["us"].as_array().unwrap().iter().map(vec_of).collect();
        let q0 = vec_of(&row["q0"]);
        let g0 = model.gravity_torque(&mut data, &q0).as_slice().to_vec();
        // the augmented state's p_0 is g(q0)
        assert_close("p0", &xs[0][4..6], &g0, 1e-9, 1e-12);
        let weights: Vec<Vec<f64>> = row["weights"]
            .as_array()
            .unwrap()
            .iter()
            .map(vec_of)
            .collect();
        let schedule = WeightSchedule {
            features: set.names(),
            windows: weights,
        };
        schedule.validate(&set.names()).unwrap();
        let totals = set
            .totals(&model, 0.01, &xs, &us, &g0, schedule.n_windows())
            .unwrap();
        let overall: Vec<f64> = (0..7).map(|i| totals.per_window.column(i).sum()).collect();
        let want: Vec<f64> = json_names
            .iter()
            .map(|n| row["feature_integrals"][n].as_f64().unwrap())
            .collect();
        assert_close(
            &format!("{} {} feature integrals", row["solver"], row["variant"]),
            &overall,
            &want,
            1e-9,
            1e-12,
        );
        let cost = schedule.cost(&totals.per_window);
        let want_cost = row["cost_recomputed"].as_f64().unwrap();
        assert!(
            (cost - want_cost).abs() <= 1e-9 * want_cost,
            "cost {cost} vs {want_cost}"
        );
        let shares = schedule.shares(&totals.per_window);
        let want_shares: Vec<f64> = json_names
            .iter()
            .map(|n| row["weighted_feature_integrals"][n].as_f64().unwrap() / want_cost)
            .collect();
        assert_close("shares", &shares, &want_shares, 1e-9, 1e-12);
        checked += 1;
    }
    checked
}

#[test]
fn toml_configuration_loads_and_errors_name_the_field() {
    let text = r#"
        [[features]]
        type = "hand_velocity"
        frame = "wrist"
        [[features]]
        type = "energy"
        epsilon = 0.02
        [[features]]
        type = "torque"
    "#;
    let set = FeatureSet::from_toml_str(text, "features.toml").unwrap();
    assert_eq!(set.names(), ["hand_velocity", "energy", "torque"]);
    let json = serde_json::to_value(&set).unwrap();
    assert_eq!(json["features"][0]["frame"], "wrist");
    assert_eq!(json["features"][1]["epsilon"], 0.02);
    let again = FeatureSet::from_json_str(&json.to_string(), "set.json").unwrap();
    assert_eq!(again.names(), set.names());

    let unknown = FeatureSet::from_toml_str("[[features]]\ntype = \"jerk\"\n", "p.toml")
        .unwrap_err()
        .to_string();
    assert!(
        unknown.contains("p.toml") && unknown.contains("features[0]") && unknown.contains("jerk"),
        "{unknown}"
    );
    assert!(
        unknown.contains("joint_acceleration") && unknown.contains("torque_change"),
        "known types listed: {unknown}"
    );
    let bad = FeatureSet::from_toml_str(
        "[[features]]\ntype = \"energy\"\nepsilon = \"big\"\n",
        "p.toml",
    )
    .unwrap_err()
    .to_string();
    assert!(
        bad.contains("features[0]") && bad.contains("invalid type"),
        "{bad}"
    );
    let typo =
        FeatureSet::from_toml_str("[[features]]\ntype = \"energy\"\nepsilom = 0.1\n", "p.toml")
            .unwrap_err()
            .to_string();
    assert!(typo.contains("epsilom"), "{typo}");

    let model = load_urdf(data_path("robots/arm2dof.urdf")).unwrap();
    let mut set = FeatureSet::from_toml_str(
        "[[features]]\ntype = \"hand_velocity\"\nframe = \"thumb\"\n",
        "p.toml",
    )
    .unwrap();
    let e = set.prepare(&model).unwrap_err().to_string();
    assert!(
        e.contains("frame") && e.contains("thumb") && e.contains("hand"),
        "{e}"
    );
    let mut set = FeatureSet::from_toml_str(
        "[[features]]\ntype = \"energy\"\nepsilon = -1.0\n",
        "p.toml",
    )
    .unwrap();
    assert!(set
        .prepare(&model)
        .unwrap_err()
        .to_string()
        .contains("epsilon"));
}

/// Bit patterns of a matrix's entries (for bit-for-bit comparisons).
fn bits(m: &[f64]) -> Vec<u64> {
    m.iter().map(|x| x.to_bits()).collect()
}

/// Issue 19: `geodesic` skips the twist Jacobians that are structurally zero (directions of
/// joints that are neither the body's nor its ancestors'). Its gradient and Hessian are the
/// dense sum over every body and direction pair (the former loop, written out here) to the
/// bit, starting from zero buffers and from buffers holding other features' sums, on a chain
/// (the UR5) and a branching tree; on a planar chain (the arm), which sums over subtree
/// inertias in planar algebra instead (`Model::planar_kinetic_gauss_newton`), to round-off
/// (1e-13 of the largest entry), its Hessian exactly symmetric.
#[test]
fn geodesic_accumulation_equals_the_dense_sum() {
    let mut rng = StdRng::seed_from_u64(19);
    let geodesic = feature("geodesic");
    for robot in ["arm2dof.urdf", "ur5_robot.urdf", "tree_test.urdf"] {
        let model = load_urdf(data_path(&format!("robots/{robot}"))).unwrap();
        let n = model.nv();
        for trial in 0..4 {
            let z = random_z(&model, &mut rng);
            let m = z.len();
            // trial 0, 1: zero start; 2, 3: a start as left by the features before
            let (g0, h0) = if trial < 2 {
                (DVector::zeros(m), DMatrix::zeros(m, m))
            } else {
                let g = DVector::from_fn(m, |_, _| rng.random_range(-3.0..3.0));
                let a = DMatrix::from_fn(m, m, |_, _| rng.random_range(-1.0..1.0));
                (g, &a * a.transpose())
            };
            let weight = 0.37 + trial as f64;
            let (got_g, got_h, want_g, want_h) = with_context(&model, &z, |ctx| {
                let (mut g, mut h) = (g0.clone(), h0.clone());
                geodesic.accumulate_derivatives(ctx, weight, &mut g, &mut h);
                let (mut wg, mut wh) = (g0.clone(), h0.clone());
                let d = ctx.data;
                let twist = |i: usize, a: usize| {
                    if a < n {
                        d.body_twist_dq[i * n + a]
                    } else {
                        d.body_twist_dv[i * n + a - n]
                    }
                };
                for i in 0..n {
                    let body = &d.inertia_origin[i];
                    let hm = body.mul_motion(&d.v[i]);
                    for a in 0..2 * n {
                        let ta = twist(i, a);
                        wg[a] += 2.0 * weight * ta.dot(&hm);
                        let ia = body.mul_motion(&ta);
                        for b in 0..2 * n {
                            wh[(b, a)] += 2.0 * weight * twist(i, b).dot(&ia);
                        }
                    }
                }
                (g, h, wg, wh)
            });
            let tag = format!("{robot} #{trial}");
            if Data::<f64>::new(&model).uses_planar_algorithms() {
                let scale = want_h.amax().max(want_g.amax());
                assert!(
                    (&got_g - &want_g).amax() <= 1e-13 * scale,
                    "{tag}: gradient {got_g} against {want_g}"
                );
                assert!(
                    (&got_h - &want_h).amax() <= 1e-13 * scale,
                    "{tag}: Hessian {got_h} against {want_h}"
                );
                assert_eq!(got_h, got_h.transpose(), "{tag}: symmetry");
                // the planar path ran: its sums are not the dense loop's bits
                assert_ne!(bits(got_h.as_slice()), bits(want_h.as_slice()), "{tag}");
                continue;
            }
            assert_eq!(
                bits(got_g.as_slice()),
                bits(want_g.as_slice()),
                "{tag}: gradient"
            );
            assert_eq!(
                bits(got_h.as_slice()),
                bits(want_h.as_slice()),
                "{tag}: Hessian"
            );
        }
    }
}

/// Issue 19: `energy` fills its (v, u) Hessian block by blocks through a slice; equal to the
/// former loop over the 2n × 2n entries with `a % n == b % n` (written out here) to the bit.
#[test]
fn energy_block_accumulation_equals_the_former_loop_bitwise() {
    let mut rng = StdRng::seed_from_u64(23);
    let energy = feature("energy");
    let epsilon = 1e-2;
    for robot in ["arm2dof.urdf", "ur5_robot.urdf"] {
        let model = load_urdf(data_path(&format!("robots/{robot}"))).unwrap();
        let n = model.nv();
        for trial in 0..4 {
            let z = random_z(&model, &mut rng);
            let m = z.len();
            let h0 = DMatrix::from_fn(m, m, |_, _| rng.random_range(-1.0..1.0));
            let weight = 0.7 + trial as f64;
            let got = with_context(&model, &z, |ctx| {
                let (mut g, mut h) = (DVector::zeros(m), h0.clone());
                energy.accumulate_derivatives(ctx, weight, &mut g, &mut h);
                h
            });
            let (v, u) = (&z[n..2 * n], &z[2 * n..3 * n]);
            let s: f64 = v.iter().zip(u).map(|(v, u)| v * u).sum();
            let phi = (s * s + epsilon).sqrt();
            let d2 = epsilon / (phi * phi * phi);
            let half = 0.5 * s.abs() / phi;
            let sigma = s.signum();
            let g = |k: usize| if k < n { u[k] } else { v[k - n] };
            let mut want = h0.clone();
            for a in 0..2 * n {
                for b in 0..2 * n {
                    let mut h = d2 * g(a) * g(b);
                    if a % n == b % n {
                        h += if (a < n) == (b < n) {
                            half
                        } else {
                            half * sigma
                        };
                    }
                    want[(n + a, n + b)] += weight * h;
                }
            }
            assert_eq!(
                bits(got.as_slice()),
                bits(want.as_slice()),
                "{robot} #{trial}"
            );
        }
    }
}
