//! What every fit measures first, against hand-computed values: the merit
//! `(1/T_d) Σ_k ‖x*_k − x_k‖²` over (q, v), and the fit basis (each demonstration's per-window
//! feature totals from its recorded states, and the feature scales `c_i`).

mod common;
use common::*;
use moirl::irl::{fit_basis, merit, Demonstration};
use moirl::ocp::{solver_by_name, SolveStatus, Trajectory};
use nalgebra::DVector;

#[test]
fn merit_is_the_squared_state_error_over_t_d() {
    let demo = Demonstration {
        id: "d".into(),
        states: (0..3).map(|k| DVector::from_element(4, k as f64)).collect(),
    };
    // prediction errors: knot 1 (0.1, 0, 0, −0.2), knot 2 (0, 0, 0.3, 0); the previous-torque
    // entries of the augmented state are not part of it
    let offsets = [[0.0; 4], [0.1, 0.0, 0.0, -0.2], [0.0, 0.0, 0.3, 0.0]];
    let prediction = Trajectory {
        xs: (0..3)
            .map(|k| {
                let mut x: Vec<f64> = (0..4).map(|i| k as f64 + offsets[k][i]).collect();
                x.extend([99.0, -99.0]);
                DVector::from_vec(x)
            })
            .collect(),
        us: vec![DVector::zeros(2); 2],
    };
    // (0.01 + 0.04 + 0.09) / T_d = 0.14 / 2
    let m = merit(&demo, &prediction);
    assert!((m - 0.07).abs() < 1e-15, "{m}");
}

#[test]
fn fit_basis_measures_the_recorded_features_and_their_scales() {
    let features = ["joint_acceleration", "torque_change", "hand_velocity"];
    let solver = solver_by_name("ddp").unwrap();
    let weights = vec![vec![1.0, 2e-4, 1.5], vec![0.5, 1e-3, 1.0]];
    let postures = [[0.0, 0.5], [0.4, 1.6]];
    let mut problems = Vec::new();
    let mut demos = Vec::new();
    let mut solutions = Vec::new();
    for (i, q0) in postures.iter().enumerate() {
        let p = arm_problem(q0, &features, &weights, 40, false);
        let sol = solver.solve(&p, None, &mut |_| {});
        assert_eq!(sol.status, SolveStatus::Converged);
        demos.push(Demonstration {
            id: format!("P{i}"),
            states: sol
                .trajectory
                .xs
                .iter()
                .map(|x| x.rows(0, 4).into_owned())
                .collect(),
        });
        solutions.push(sol);
        problems.push(p);
    }
    // a third demonstration standing still at its start posture: no acceleration, no torque
    // change (its torque is the gravity torque of the start, u_{−1}), no hand velocity
    let still_q0 = [0.3, 1.0];
    problems.push(arm_problem(&still_q0, &features, &weights, 40, false));
    demos.push(Demonstration {
        id: "still".into(),
        states: vec![DVector::from_vec(vec![0.3, 1.0, 0.0, 0.0]); 41],
    });
    let basis = fit_basis(&demos, &problems).unwrap();
    assert_eq!(basis.names, features);
    assert_eq!(basis.n_windows, 2);
    // the recorded states of a DOC solution give back its own controls (semi-implicit Euler:
    // RNEA of (q_k, v_k, (v_{k+1} − v_k)/dt) is u_k), so the totals are the solution's
    for (d, (p, sol)) in problems.iter().zip(&solutions).enumerate() {
        let xs: Vec<&[f64]> = sol.trajectory.xs.iter().map(|x| x.as_slice()).collect();
        let us: Vec<&[f64]> = sol.trajectory.us.iter().map(|u| u.as_slice()).collect();
        let want = p
            .features
            .totals(p.dynamics.model(), 0.01, &xs, &us, &p.u_init, 2)
            .unwrap()
            .per_window;
        let got = &basis.demo_totals[d];
        assert_eq!(got.shape(), (2, 3));
        for (g, w) in got.iter().zip(want.iter()) {
            assert!(
                (g - w).abs() <= 1e-7 * w.abs().max(1e-9),
                "demo {d}: {got} vs {want}"
            );
        }
    }
    let still = &basis.demo_totals[2];
    assert!(still.amax() < 1e-20, "{still}");
    // c_i: the mean over the three demonstrations of each feature's total over windows
    for i in 0..3 {
        let mean = basis
            .demo_totals
            .iter()
            .map(|t| t.column(i).sum())
            .sum::<f64>()
            / 3.0;
        assert!(mean > 1e-6);
        assert!((basis.scale[i] - mean).abs() <= 1e-12 * mean, "c_{i}");
    }
    // a feature no demonstration shows gets the scale 1
    let basis = fit_basis(&demos[2..], &problems[2..]).unwrap();
    assert_eq!(basis.scale, [1.0, 1.0, 1.0]);
}
