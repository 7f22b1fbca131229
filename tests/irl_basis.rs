//! What every fit measures first, against hand-computed values: the merit
//! `(1/T_d) Σ_k ‖x*_k − x_k‖²` over (q, v), and the fit basis (each demonstration's per-window
//! feature totals from its recorded states, and the feature scales `c_i`).

mod common;
use common::*;
use moirl::irl::{fit_basis, merit, validation_folds, validation_split, Demonstration};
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

/// Vigna's SplitMix64 step (state `z` → output), written from its published definition; checked
/// below against the reference outputs of seed 1234567.
fn splitmix64(z: u64) -> u64 {
    let mut z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[test]
fn validation_split_holds_out_round_fraction_d_by_its_documented_keys() {
    // the test's SplitMix64 against the reference stream of seed 1234567 (state advanced by γ
    // per output)
    let reference: [u64; 5] = [
        6457827717110365317,
        3203168211198807973,
        9817491932198370423,
        4593380528125082431,
        16408922859458223821,
    ];
    for (i, want) in reference.iter().enumerate() {
        let state = 1234567u64.wrapping_add((i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        assert_eq!(splitmix64(state), *want, "output {i}");
    }
    let demos = |ids: &[&str]| -> Vec<Demonstration> {
        ids.iter()
            .map(|id| Demonstration {
                id: id.to_string(),
                states: Vec::new(),
            })
            .collect()
    };
    // the documented selection: keys h_0 = mix(seed), h_{j+1} = mix(h_j ^ b_j); the k smallest
    let expected = |ids: &[&str], k: usize, seed: u64| -> Vec<usize> {
        let key = |id: &str| {
            id.bytes()
                .fold(splitmix64(seed), |h, b| splitmix64(h ^ u64::from(b)))
        };
        let mut order: Vec<usize> = (0..ids.len()).collect();
        order.sort_by_key(|&i| (key(ids[i]), i));
        let mut chosen: Vec<usize> = order.into_iter().take(k).collect();
        chosen.sort_unstable();
        chosen
    };
    let ids = [
        "S1/P1/1", "S1/P1/2", "S1/P2/1", "S2/P1/1", "S2/P2/3", "S3/P1/1", "S3/P2/2", "S4/P1/1",
        "S4/P2/1", "S5/P3/2",
    ];
    let set = demos(&ids);
    // k = round(fraction · D), clamped to 1…D − 1 (2.5 rounds away from zero)
    for (fraction, k) in [(0.25, 3), (0.2, 2), (0.0, 1), (0.04, 1), (1.0, 9), (0.5, 5)] {
        for seed in [0, 1, 7, u64::MAX] {
            let got = validation_split(&set, fraction, seed);
            assert_eq!(
                got,
                expected(&ids, k, seed),
                "fraction {fraction}, seed {seed}"
            );
        }
    }
    // the seed matters: two seeds hold out different sets here
    assert_ne!(
        validation_split(&set, 0.3, 1),
        validation_split(&set, 0.3, 2)
    );
    // independent of the order: the same ids held out from the reversed list
    let reversed: Vec<&str> = ids.iter().rev().copied().collect();
    let held = |ids: &[&str], idx: Vec<usize>| -> Vec<String> {
        let mut v: Vec<String> = idx.into_iter().map(|i| ids[i].to_string()).collect();
        v.sort();
        v
    };
    assert_eq!(
        held(&ids, validation_split(&set, 0.3, 5)),
        held(&reversed, validation_split(&demos(&reversed), 0.3, 5))
    );
    // D < 2: nothing held out; D = 2: one of the two
    assert!(validation_split(&demos(&[]), 0.5, 1).is_empty());
    assert!(validation_split(&demos(&["a"]), 0.5, 1).is_empty());
    for seed in 0..4 {
        let got = validation_split(&demos(&["a", "b"]), 0.5, seed);
        assert_eq!(got, expected(&["a", "b"], 1, seed), "seed {seed}");
    }
}

#[test]
fn validation_folds_partition_the_demonstrations_by_their_documented_keys() {
    let demos = |ids: &[&str]| -> Vec<Demonstration> {
        ids.iter()
            .map(|id| Demonstration {
                id: id.to_string(),
                states: Vec::new(),
            })
            .collect()
    };
    // the documented folds: the (key, index) order of validation_split's keys cut into K
    // contiguous blocks at ⌊f·D/K⌋
    let expected = |ids: &[&str], k: usize, seed: u64| -> Vec<Vec<usize>> {
        let key = |id: &str| {
            id.bytes()
                .fold(splitmix64(seed), |h, b| splitmix64(h ^ u64::from(b)))
        };
        let mut order: Vec<usize> = (0..ids.len()).collect();
        order.sort_by_key(|&i| (key(ids[i]), i));
        let d = ids.len();
        (0..k)
            .map(|f| {
                let mut fold = order[f * d / k..(f + 1) * d / k].to_vec();
                fold.sort_unstable();
                fold
            })
            .collect()
    };
    let ids = [
        "S1/P1/1", "S1/P1/2", "S1/P2/1", "S2/P1/1", "S2/P2/3", "S3/P1/1", "S3/P2/2", "S4/P1/1",
        "S4/P2/1", "S5/P3/2",
    ];
    let set = demos(&ids);
    for (folds, k) in [(2, 2), (3, 3), (4, 4), (5, 5), (10, 10), (25, 10)] {
        for seed in [0, 1, 7, u64::MAX] {
            let got = validation_folds(&set, folds, seed);
            assert_eq!(got, expected(&ids, k, seed), "folds {folds}, seed {seed}");
            // a partition: every demonstration in exactly one fold, none empty, sizes ⌊D/K⌋
            // or ⌈D/K⌉
            let mut all: Vec<usize> = got.iter().flatten().copied().collect();
            all.sort_unstable();
            assert_eq!(all, (0..ids.len()).collect::<Vec<_>>());
            for fold in &got {
                assert!(fold.len() == ids.len() / k || fold.len() == ids.len().div_ceil(k));
            }
        }
    }
    // fold 0 is what validation_split holds out when round(f·D) = ⌊D/K⌋ (D = 10, K = 5, f = 0.2)
    for seed in [0, 3, 9] {
        assert_eq!(
            validation_folds(&set, 5, seed)[0],
            validation_split(&set, 0.2, seed)
        );
    }
    // K = D is leave-one-out
    assert!(validation_folds(&set, 10, 1).iter().all(|f| f.len() == 1));
    // the seed matters; the order of the demonstrations does not
    assert_ne!(validation_folds(&set, 3, 1), validation_folds(&set, 3, 2));
    let reversed: Vec<&str> = ids.iter().rev().copied().collect();
    let named = |ids: &[&str], folds: Vec<Vec<usize>>| -> Vec<Vec<String>> {
        folds
            .into_iter()
            .map(|f| {
                let mut v: Vec<String> = f.into_iter().map(|i| ids[i].to_string()).collect();
                v.sort();
                v
            })
            .collect()
    };
    assert_eq!(
        named(&ids, validation_folds(&set, 4, 5)),
        named(&reversed, validation_folds(&demos(&reversed), 4, 5))
    );
    // fewer than two demonstrations or folds: no folds
    assert!(validation_folds(&demos(&[]), 4, 1).is_empty());
    assert!(validation_folds(&demos(&["a"]), 4, 1).is_empty());
    assert!(validation_folds(&set, 1, 1).is_empty());
    assert_eq!(validation_folds(&demos(&["a", "b"]), 4, 1).len(), 2);
}
