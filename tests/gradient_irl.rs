//! Gradient IRL on demonstrations made by the DOC from a known schedule. Unregularised
//! (the optimiser itself): on noiseless data it reaches a lower merit than MO-IRL on the same
//! demonstrations, its predictions approach the truth's, and the fixed-weight (N_w = 1) version
//! recovers a fixed truth's weight ratios. The default (shrinkage toward the fixed fit, its
//! strength chosen on held-out demonstrations): on noisy data from a fixed truth it keeps the
//! profile (nearly) constant where the unregularised fit follows the noise, and on noiseless
//! data from a time-varying truth it still learns the time variation.

mod common;
use common::*;
use moirl::irl::{
    Demonstration, GradientIrl, GradientIrlSettings, IrlAlgorithm, IterationKind, MoIrl, Selection,
};
use moirl::ocp::{solver_by_name, OcpProblem, OcpSolver, SolveStatus};
use rand::{rngs::StdRng, RngExt, SeedableRng};
use serde_json::json;

const TRUE_WEIGHTS: [[f64; 7]; 2] = [
    [0.1, 0.0332, 0.422, 0.3, 0.00307, 0.221, 0.00449],
    [0.7, 0.0332, 0.1, 0.02, 0.006, 0.1, 0.00449],
];

const POSTURES: [[f64; 2]; 2] = [[0.0, 0.5], [0.4, 1.6]];

fn problem(q0: [f64; 2], weights: &[[f64; 7]]) -> OcpProblem {
    reference_problem(&json!({ "q0": q0, "variant": "free", "weights": weights }))
}

fn demonstrations(solver: &dyn OcpSolver, weights: &[[f64; 7]]) -> Vec<Demonstration> {
    POSTURES
        .iter()
        .enumerate()
        .map(|(i, q0)| {
            let sol = solver.solve(&problem(*q0, weights), None, &mut |_| {});
            assert_eq!(sol.status, SolveStatus::Converged);
            Demonstration {
                id: format!("P{i}"),
                states: sol
                    .trajectory
                    .xs
                    .iter()
                    .map(|x| x.rows(0, 4).into_owned())
                    .collect(),
            }
        })
        .collect()
}

/// Largest joint-angle error (rad) of the predictions of `schedule` against the demonstrations.
fn max_angle_error(solver: &dyn OcpSolver, demos: &[Demonstration], windows: &[Vec<f64>]) -> f64 {
    let w: Vec<[f64; 7]> = windows
        .iter()
        .map(|r| r.clone().try_into().unwrap())
        .collect();
    POSTURES
        .iter()
        .zip(demos)
        .map(|(q0, d)| {
            let sol = solver.solve(&problem(*q0, &w), None, &mut |_| {});
            sol.trajectory
                .xs
                .iter()
                .zip(&d.states)
                .map(|(x, y)| (x[0] - y[0]).abs().max((x[1] - y[1]).abs()))
                .fold(0.0, f64::max)
        })
        .fold(0.0, f64::max)
}

#[test]
fn gradient_irl_beats_moirl_on_the_same_demonstrations() {
    let solver = solver_by_name("ddp").unwrap();
    let demos = demonstrations(solver.as_ref(), &TRUE_WEIGHTS);
    let start = [[1.0; 7]; 2];
    let mut problems: Vec<OcpProblem> = POSTURES.iter().map(|q0| problem(*q0, &start)).collect();
    let mut seen = 0;
    let gradient = GradientIrl {
        settings: GradientIrlSettings::unregularised(),
    }
    .fit(&demos, &mut problems, solver.as_ref(), &mut |_| seen += 1)
    .unwrap();
    let mut problems: Vec<OcpProblem> = POSTURES.iter().map(|q0| problem(*q0, &start)).collect();
    let moirl = MoIrl::default()
        .fit(&demos, &mut problems, solver.as_ref(), &mut |_| {})
        .unwrap();
    let last = |r: &moirl::irl::IrlResult| r.history.last().unwrap().merit;
    let first = gradient.history[0].merit;
    eprintln!(
        "gradient: merit {first:.3e} → {:.3e} in {} solves ({:?}); moirl {:.3e} in {} solves",
        last(&gradient),
        gradient.ocp_solves,
        gradient.stop,
        last(&moirl),
        moirl.ocp_solves
    );
    assert_eq!(
        seen,
        gradient.history.len(),
        "the observer sees every iteration"
    );
    for pair in gradient.history.windows(2) {
        if pair[1].accepted {
            assert!(pair[1].merit < pair[0].merit);
        }
    }
    assert!(
        last(&gradient) < last(&moirl),
        "gradient IRL ends above MO-IRL"
    );
    assert!(
        last(&gradient) < 1e-3 * first,
        "merit {first} → {}",
        last(&gradient)
    );
    assert!(gradient
        .schedule
        .windows
        .iter()
        .flatten()
        .all(|&w| w >= 0.0));
    // the learned schedule predicts the demonstrations (noiseless: the truth predicts them
    // exactly) to a fraction of a degree
    let err = max_angle_error(solver.as_ref(), &demos, &gradient.schedule.windows);
    assert!(
        err < 0.5f64.to_radians(),
        "max joint-angle error {:.3}°",
        err.to_degrees()
    );
}

#[test]
fn fixed_weight_gradient_irl_recovers_a_fixed_truth() {
    let solver = solver_by_name("ddp").unwrap();
    let truth = [[0.353, 0.0332, 0.422, 0.0751, 0.00307, 0.221, 0.00449]];
    let demos = demonstrations(solver.as_ref(), &truth);
    let mut problems: Vec<OcpProblem> = POSTURES
        .iter()
        .map(|q0| problem(*q0, &[[1.0; 7]]))
        .collect();
    let fit = GradientIrl::default()
        .fit(&demos, &mut problems, solver.as_ref(), &mut |_| {})
        .unwrap();
    let merit = fit.history.last().unwrap().merit;
    eprintln!(
        "N_w = 1: merit {merit:.3e}, {} solves, learned {:?}",
        fit.ocp_solves, fit.schedule.windows
    );
    assert!(
        merit < 1e-6 * fit.history[0].merit.max(1e-12) || merit < 1e-8,
        "merit {merit:e}"
    );
    let err = max_angle_error(solver.as_ref(), &demos, &fit.schedule.windows);
    assert!(
        err < 0.05f64.to_radians(),
        "max joint-angle error {:.4}°",
        err.to_degrees()
    );
}

/// Four start postures for the default's tests (its validation holds one demonstration out).
const FOUR_POSTURES: [[f64; 2]; 4] = [[0.0, 0.5], [0.4, 1.6], [0.2, 1.0], [0.6, 0.8]];

/// The demonstrations of `weights` from [`FOUR_POSTURES`], with white noise of `sigma_q` rad on
/// q and 10·`sigma_q` rad/s on v (seeded).
fn noisy_demonstrations(
    solver: &dyn OcpSolver,
    weights: &[[f64; 7]],
    sigma_q: f64,
) -> Vec<Demonstration> {
    let mut rng = StdRng::seed_from_u64(11);
    let mut normal = move || {
        // Box–Muller
        let (u, v): (f64, f64) = (rng.random::<f64>().max(1e-300), rng.random::<f64>());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    };
    FOUR_POSTURES
        .iter()
        .enumerate()
        .map(|(i, q0)| {
            let sol = solver.solve(&problem(*q0, weights), None, &mut |_| {});
            assert_eq!(sol.status, SolveStatus::Converged);
            Demonstration {
                id: format!("P{i}"),
                states: sol
                    .trajectory
                    .xs
                    .iter()
                    .map(|x| {
                        let mut s = x.rows(0, 4).into_owned();
                        for j in 0..4 {
                            s[j] += sigma_q * if j < 2 { 1.0 } else { 10.0 } * normal();
                        }
                        s
                    })
                    .collect(),
            }
        })
        .collect()
}

/// Mean over features of the coefficient of variation of its weight across windows (0 for a
/// constant profile or one window).
fn variation_across_windows(windows: &[Vec<f64>]) -> f64 {
    let n = windows.len() as f64;
    let nf = windows[0].len();
    (0..nf)
        .map(|i| {
            let m = windows.iter().map(|w| w[i]).sum::<f64>() / n;
            let var = windows.iter().map(|w| (w[i] - m).powi(2)).sum::<f64>() / n;
            if m > 0.0 {
                var.sqrt() / m
            } else {
                0.0
            }
        })
        .sum::<f64>()
        / nf as f64
}

/// The fit of `settings` on demonstrations of [`FOUR_POSTURES`], from problems with six windows
/// of unit weights.
fn fit_four_postures(
    demos: &[Demonstration],
    solver: &dyn OcpSolver,
    settings: GradientIrlSettings,
) -> moirl::irl::IrlResult {
    let mut problems: Vec<OcpProblem> = FOUR_POSTURES
        .iter()
        .map(|q0| problem(*q0, &[[1.0; 7]; 6]))
        .collect();
    GradientIrl { settings }
        .fit(demos, &mut problems, solver, &mut |_| {})
        .unwrap()
}

#[test]
fn the_default_keeps_a_fixed_truth_fixed_on_noisy_data() {
    let solver = solver_by_name("ddp").unwrap();
    let truth = [[0.353, 0.0332, 0.422, 0.0751, 0.00307, 0.221, 0.00449]];
    let demos = noisy_demonstrations(solver.as_ref(), &truth, 0.3f64.to_radians());
    let fit = |settings: GradientIrlSettings| fit_four_postures(&demos, solver.as_ref(), settings);
    let shrunk = fit(GradientIrlSettings::default());
    let free = fit(GradientIrlSettings::unregularised());
    let loo = fit(GradientIrlSettings {
        selection: Selection::ApproximateLeaveOneOut,
        ..GradientIrlSettings::default()
    });
    let (vs, vf) = (
        variation_across_windows(&shrunk.schedule.windows),
        variation_across_windows(&free.schedule.windows),
    );
    let validation: Vec<(usize, f64, f64)> = shrunk
        .history
        .iter()
        .filter(|h| h.kind == IterationKind::Validation)
        .map(|h| (h.n_windows, h.step, h.merit))
        .collect();
    eprintln!(
        "variation across windows: default {vs:.3} ({} windows, {} solves), unregularised {vf:.3} ({} solves); validation (N_w, λ, held-out merit): {validation:?}",
        shrunk.schedule.windows.len(),
        shrunk.ocp_solves,
        free.ocp_solves
    );
    // the fixed fit and three candidate λ were checked on the held-out demonstration
    assert_eq!(validation.len(), 4, "{validation:?}");
    assert!(shrunk.history.iter().any(|h| h.selection));
    // the noise has no time structure: the default stays (nearly) constant, the unregularised
    // fit does not; so does the leave-one-out selection
    let vl = variation_across_windows(&loo.schedule.windows);
    assert!(vf > 0.1, "unregularised variation {vf}");
    assert!(vs < 0.25 * vf, "default {vs} vs unregularised {vf}");
    assert!(
        vl < 0.25 * vf,
        "leave-one-out selection {vl} vs unregularised {vf}"
    );
    // leave-one-out: every fit is on every demonstration (its only selection entries are the
    // scores), the fixed fit and at least one λ scored, every score finite
    let scores: Vec<f64> = loo
        .history
        .iter()
        .filter(|h| h.selection)
        .map(|h| {
            assert_eq!(h.kind, IterationKind::Validation);
            h.merit
        })
        .collect();
    assert!(
        scores.len() >= 2 && scores.iter().all(|m| m.is_finite()),
        "{scores:?}"
    );
    eprintln!(
        "leave-one-out: scores {scores:?}, {} solves",
        loo.ocp_solves
    );
}

#[test]
fn k_fold_selection_keeps_a_fixed_truth_fixed_and_takes_the_lowest_mean() {
    let solver = solver_by_name("ddp").unwrap();
    let truth = [[0.353, 0.0332, 0.422, 0.0751, 0.00307, 0.221, 0.00449]];
    let demos = noisy_demonstrations(solver.as_ref(), &truth, 0.3f64.to_radians());
    let fit = |settings: GradientIrlSettings| fit_four_postures(&demos, solver.as_ref(), settings);
    let free = fit(GradientIrlSettings::unregularised());
    let vf = variation_across_windows(&free.schedule.windows);
    let mut every_fold = 0;
    for one_standard_error in [false, true] {
        let kfold = fit(GradientIrlSettings {
            selection: Selection::KFold {
                folds: 5,
                one_standard_error,
                min_held: 0,
            },
            ..GradientIrlSettings::default()
        });
        let vk = variation_across_windows(&kfold.schedule.windows);
        // the mean out-of-fold merits: the fixed fit (1 window, λ recorded as 0) and the three
        // candidates, in that order, after every fold (4 demonstrations, 5 folds asked: 4 used)
        let means: Vec<(usize, f64, f64)> = kfold
            .history
            .iter()
            .filter(|h| h.kind == IterationKind::Validation)
            .map(|h| (h.n_windows, h.step, h.merit))
            .collect();
        eprintln!(
            "k-fold (1se {one_standard_error}): variation {vk:.3} (unregularised {vf:.3}), {} windows, {} solves; means (N_w, λ, merit) {means:?}",
            kfold.schedule.windows.len(),
            kfold.ocp_solves
        );
        assert_eq!(
            means.iter().map(|m| m.1).collect::<Vec<_>>(),
            vec![0.0, 1.0, 0.1, 0.01]
        );
        assert_eq!(means[0].0, 1);
        assert!(means.iter().all(|m| m.2.is_finite() && m.2 > 0.0));
        // the fixed fit on every demonstration comes first; a chosen λ's fit on every
        // demonstration last (the fixed fit chosen: the mean merits are the last entries)
        assert!(!kfold.history[0].selection);
        assert_eq!(
            kfold.history.last().unwrap().selection,
            kfold.schedule.windows.len() == 1
        );
        assert!(kfold.history.iter().filter(|h| h.selection).count() > 4 * 4);
        // the ocp solves are counted across the folds: non-decreasing over the history
        for pair in kfold.history.windows(2) {
            assert!(pair[1].ocp_solves >= pair[0].ocp_solves);
        }
        assert_eq!(
            kfold
                .history
                .last()
                .unwrap()
                .ocp_solves
                .max(kfold.ocp_solves),
            kfold.ocp_solves
        );
        if !one_standard_error {
            // the lowest mean (the strongest prior within VALIDATION_TIE of it) was taken:
            // the fixed fit gives one window, a λ the problems' six
            let lowest = means.iter().map(|m| m.2).fold(f64::INFINITY, f64::min);
            let chosen = means.iter().position(|m| m.2 <= lowest * 1.02).unwrap();
            let windows = if chosen == 0 { 1 } else { 6 };
            assert_eq!(kfold.schedule.windows.len(), windows, "{means:?}");
        }
        // the noise has no time structure: the profile stays (nearly) constant
        assert!(vk < 0.25 * vf, "k-fold {vk} vs unregularised {vf}");
        every_fold = kfold.ocp_solves;
    }
    // min_held = 2: two of the four leave-one-out folds scored, far fewer solves (the fixed
    // fit of every demonstration and the final fit are the same)
    let partial = fit(GradientIrlSettings {
        selection: Selection::KFold {
            folds: 5,
            one_standard_error: false,
            min_held: 2,
        },
        ..GradientIrlSettings::default()
    });
    let entries = partial
        .history
        .iter()
        .filter(|h| h.kind == IterationKind::Validation)
        .count();
    eprintln!(
        "k-fold, 2 of 4 folds: {} solves (every fold {every_fold})",
        partial.ocp_solves
    );
    assert_eq!(entries, 4);
    assert!(
        partial.ocp_solves < every_fold * 3 / 4,
        "{} vs {every_fold}",
        partial.ocp_solves
    );
}

#[test]
fn the_default_learns_a_time_varying_truth() {
    let solver = solver_by_name("ddp").unwrap();
    let demos = noisy_demonstrations(solver.as_ref(), &TRUE_WEIGHTS, 0.0);
    let mut problems: Vec<OcpProblem> = FOUR_POSTURES
        .iter()
        .map(|q0| problem(*q0, &[[1.0; 7]; 2]))
        .collect();
    let fit = GradientIrl::default()
        .fit(&demos, &mut problems, solver.as_ref(), &mut |_| {})
        .unwrap();
    // the fixed fit of every demonstration (the last one-window entry of the final fit)
    let fixed = fit
        .history
        .iter()
        .rfind(|h| !h.selection && h.n_windows == 1)
        .unwrap()
        .merit;
    // the last merit of the fit (not a leave-one-out score)
    let last = fit.history.iter().rfind(|h| !h.selection).unwrap().merit;
    eprintln!(
        "fixed fit {fixed:.3e} → time-varying {last:.3e} in {} solves ({} windows)",
        fit.ocp_solves,
        fit.schedule.windows.len()
    );
    assert_eq!(fit.schedule.windows.len(), 2);
    assert!(last < 0.2 * fixed, "merit {fixed:e} → {last:e}");
}

/// K-fold's fold fits never see the fold: with only the first leave-one-out fold scored
/// (`min_held` 1), changing the states of the demonstration it holds out changes nothing in
/// that fold's fit — neither its start (not the fit of every demonstration) nor its feature
/// scales (its training demonstrations') — so its selection entries (merits, steps, windows)
/// are the same bits, though the fit of every demonstration, which comes first, does change.
#[test]
fn a_k_fold_fit_does_not_depend_on_the_demonstrations_it_holds_out() {
    let solver = solver_by_name("ddp").unwrap();
    let truth = [[0.353, 0.0332, 0.422, 0.0751, 0.00307, 0.221, 0.00449]];
    let demos = noisy_demonstrations(solver.as_ref(), &truth, 0.3f64.to_radians());
    let settings = GradientIrlSettings {
        selection: Selection::KFold {
            folds: 4,
            one_standard_error: false,
            min_held: 1,
        },
        ..GradientIrlSettings::default()
    };
    let held = moirl::irl::validation_folds(&demos, 4, settings.validation_seed)[0].clone();
    assert_eq!(held.len(), 1);
    let mut bent = demos.clone();
    let n = bent[held[0]].states.len() as f64;
    for (k, s) in bent[held[0]].states.iter_mut().enumerate() {
        s[0] += 0.03 * (std::f64::consts::PI * k as f64 / n).sin();
    }
    // (merit, step, accepted, N_w) of the fold fit's entries, and the first (all-data) merit
    let run = |demos: &[Demonstration]| {
        let result = fit_four_postures(demos, solver.as_ref(), settings.clone());
        let fold: Vec<(u64, u64, bool, usize)> = result
            .history
            .iter()
            .filter(|h| h.selection && h.kind != IterationKind::Validation)
            .map(|h| (h.merit.to_bits(), h.step.to_bits(), h.accepted, h.n_windows))
            .collect();
        (fold, result.history[0].merit)
    };
    let (fold, all) = run(&demos);
    let (fold_bent, all_bent) = run(&bent);
    assert_ne!(
        all, all_bent,
        "the bend changes the fit of every demonstration"
    );
    assert!(fold.len() > 2, "{} fold entries", fold.len());
    assert_eq!(
        fold, fold_bent,
        "the fold's fit saw the demonstration it holds out"
    );
}
