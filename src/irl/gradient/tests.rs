//! Unit tests of gradient IRL: the prior, the normal equations, the merit's gradient against
//! differences, the stages' stops, the selections, the settings' checks and file forms.

use super::fit::{doubled_normal_equations, gram_in_blocks, spread, Fit};
use super::minimise::Record;
use super::prior::Prior;
use super::selection::{
    approximate_loo, choose_by_folds, clearly_worse, one_standard_error, paired_difference,
};
use super::*;
use crate::irl::demonstration::{merit, Demonstration};
use crate::irl::{IrlAlgorithm, IrlIteration, IterationKind, StopReason};
use crate::ocp::sensitivity::SensitivitySettings;
use crate::ocp::{OcpProblem, OcpSolution, OcpSolver, SolveStatus, Trajectory};
use nalgebra::{DMatrix, DVector};
use std::time::Instant;

#[test]
fn the_prior_is_its_documented_quadratic_with_exact_derivatives() {
    let nf = 2;
    let w = DVector::from_vec(vec![0.5, 0.5, 0.8, 0.2, 0.3, 0.7]);
    let prior = Prior {
        reference: Some(spread(&DVector::from_vec(vec![0.6, 0.4]), 3)),
        ridge: 2.0,
        roughness: 0.5,
        smoothness: 0.25,
    };
    let (v, g, h) = prior.terms(&w, nf);
    // by hand: ridge (1/3) Σ (w − r)² + (0.5·3 + 0.25) Σ (Δw)²
    let r = [0.6, 0.4];
    let ridge: f64 = (0..6).map(|j| (w[j] - r[j % 2]).powi(2)).sum::<f64>() * 2.0 / 3.0;
    let rough: f64 = (0..4).map(|j| (w[j + 2] - w[j]).powi(2)).sum::<f64>() * 1.75;
    assert!(
        (v - (ridge + rough)).abs() < 1e-14,
        "{v} vs {}",
        ridge + rough
    );
    let eps = 1e-6;
    for j in 0..6 {
        let mut wp = w.clone();
        wp[j] += eps;
        let mut wm = w.clone();
        wm[j] -= eps;
        let (gp, gm) = (prior.terms(&wp, nf), prior.terms(&wm, nf));
        assert!(((gp.0 - gm.0) / (2.0 * eps) - g[j]).abs() < 1e-8);
        for k in 0..6 {
            assert!(((gp.1[k] - gm.1[k]) / (2.0 * eps) - h[(j, k)]).abs() < 1e-6);
        }
    }
}

/// `doubled_normal_equations` gives the bits of the whole products `2·(Jᵀr)` and
/// `2·(JᵀJ)` (nalgebra's, what the fits used before), for shapes on both sides of the
/// small-dimension switch, with a last block narrower than the others, and with more rows
/// than matrixmultiply's depth blocking (256) and columns beyond one of its panels; and it
/// is symmetric with the mirrored entries the computed ones.
#[test]
fn the_blocked_normal_equations_are_the_whole_products() {
    use rand::{rngs::StdRng, RngExt, SeedableRng};
    let mut rng = StdRng::seed_from_u64(11);
    let mut next = || rng.random_range(-1.0..1.0);
    let mut blocked_shapes = 0;
    for &(rows, n) in &[
        (1, 1),
        (4, 30),
        (30, 4),
        (12, 23),
        (12, 24),
        (12, 26),
        (12, 27),
        (40, 37),
        (320, 280),
        (613, 91),
        (7, 300),
    ] {
        let jac = DMatrix::from_fn(rows, n, |_, _| next());
        let r = DVector::from_fn(rows, |_, _| next());
        let (g, h) = doubled_normal_equations(&r, &jac);
        let mut jt = jac.transpose();
        jt *= 2.0;
        let (g_whole, h_whole) = (&jt * &r, &jt * &jac);
        let bits = |m: &DMatrix<f64>| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            g.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            g_whole.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            "{rows} × {n}: gradient"
        );
        assert_eq!(bits(&h), bits(&h_whole), "{rows} × {n}: Gram matrix");
        assert_eq!(h, h.transpose(), "{rows} × {n}");
        if gram_in_blocks(rows, n) {
            blocked_shapes += 1;
        }
    }
    // the blocked path ran (not only the fallback to the whole product)
    assert!(blocked_shapes >= 5, "{blocked_shapes}");
}

/// Linear residuals `r_e = A_e w − b_e` with a ridge prior: the constrained (Σ w = 1)
/// Newton step from the full fit is the exact leave-one-out fit, so the approximate
/// leave-one-out score must equal the exact one (with the prior's reference fixed, and
/// with it moved per left-out demonstration).
/// Two demonstrations of the 2-joint arm (joint acceleration and torque, two windows) of
/// different horizons (30 and 40 knots): each the DDP optimum under (1, 0.5) in both
/// windows, bent by a smooth offset so that the residuals do not vanish; with their
/// problems and the solver.
fn bent_demonstrations() -> (Vec<Demonstration>, Vec<OcpProblem>, Box<dyn OcpSolver>) {
    let problem = |q0: [f64; 2], horizon: usize| {
        let text = format!(
            "robot = \"{}/tests/data/robots/arm2dof.urdf\"\ndt = 0.01\nhorizon = {horizon}\n\
             q0 = {q0:?}\n[target]\nvalue = 0.6375\nrest = true\n\
             [[features]]\ntype = \"joint_acceleration\"\n[[features]]\ntype = \"torque\"\n\
             [weights]\nwindows = [[1.0, 0.5], [1.0, 0.5]]\n",
            env!("CARGO_MANIFEST_DIR")
        );
        crate::ocp::OcpProblem::from_toml_str(&text, "test problem", std::path::Path::new("."))
            .unwrap()
    };
    let solver = crate::ocp::solver_by_name("ddp").unwrap();
    let setups = [([0.2, 0.4], 30), ([0.1, 0.7], 40)];
    // each demonstration: the optimum under (1, 0.5) in both windows, bent by a smooth
    // offset so that the residuals do not vanish
    let demos: Vec<Demonstration> = setups
        .iter()
        .enumerate()
        .map(|(d, &(q0, horizon))| {
            let truth = solver.solve(&problem(q0, horizon), None, &mut |_| {});
            assert_eq!(truth.status, crate::ocp::SolveStatus::Converged);
            let n = truth.trajectory.xs.len() as f64;
            Demonstration {
                id: format!("demo{d}"),
                states: truth
                    .trajectory
                    .xs
                    .iter()
                    .enumerate()
                    .map(|(k, x)| {
                        let bend = 0.02 * (std::f64::consts::PI * k as f64 / n).sin();
                        let mut s = x.rows(0, 4).into_owned();
                        s[0] += bend;
                        s[1] -= 0.5 * bend;
                        s
                    })
                    .collect(),
            }
        })
        .collect();
    let problems = setups.iter().map(|&(q, h)| problem(q, h)).collect();
    (demos, problems, solver)
}

/// The fit of [`bent_demonstrations`] in two windows, feature scales 2 and 0.25.
fn two_window_fit<'a>(
    demos: &'a [Demonstration],
    problems: &'a mut [OcpProblem],
    solver: &'a dyn OcpSolver,
) -> Fit<'a> {
    Fit {
        demos: demos.iter().collect(),
        problems: problems.iter_mut().collect(),
        solver,
        scale: vec![2.0, 0.25],
        n_windows: 2,
        names: vec!["joint_acceleration".into(), "torque".into()],
        solves: 0,
        velocity_weight: VelocityWeight::Fixed(1.0),
        start_dampings: Default::default(),
        trial_iterations: 0,
        end_dampings: Vec::new(),
    }
}

/// The merit of a prediction by hand: `(1/T_d) Σ_k Σ_i w_i (x*_ki − x_ki)²` with `w_i` = 1
/// on the positions and β on the velocities (the augmented torque ignored).
fn merit_by_hand(demo: &Demonstration, prediction: &Trajectory, beta: f64) -> f64 {
    let mut sum = 0.0;
    for (xd, xp) in demo.states.iter().zip(&prediction.xs) {
        let nq = xd.len() / 2;
        for i in 0..xd.len() {
            let w = if i < nq { 1.0 } else { beta };
            sum += w * (xp[i] - xd[i]).powi(2);
        }
    }
    sum / demo.horizon() as f64
}

/// The data merit's gradient that the fit steps with (`Σ_d 2 J_dᵀ r_d`, the residuals
/// weighted by `1/√(D T_d)`) is the gradient of the merit the fit reports (the mean over the
/// demonstrations of `Σ_k ‖x*_k − x_k‖² / T_d`, `demonstration::merit`): against central
/// differences of re-solved predictions, with two demonstrations of different horizons
/// (30 and 40 knots, so each one's weight matters), two windows and feature scales other
/// than 1.
///
/// For every velocity weight: β = 1 (the merit of MO-IRL and bilevel, `merit`), β = 0
/// (positions only) and `Duration(0.2)`, whose β differs between the two demonstrations
/// (0.3 s and 0.4 s: β = 0.0036 and 0.0064 s²).
#[test]
fn the_merit_gradient_is_the_central_difference_of_the_reported_merit() {
    let (demos, mut problems, solver) = bent_demonstrations();
    let settings = SensitivitySettings::default();
    let w = DVector::from_vec(vec![1.6, 0.2, 2.4, 0.1]);
    let mut gradients = Vec::new();
    for weight in [
        VelocityWeight::Fixed(1.0),
        VelocityWeight::Fixed(0.0),
        VelocityWeight::Duration(0.2),
    ] {
        let mut fit = two_window_fit(&demos, &mut problems, solver.as_ref());
        fit.velocity_weight = weight;
        let at = fit.predict(&w, None).unwrap();
        let by_hand: f64 = demos
            .iter()
            .zip(&at.solutions)
            .zip(&fit.problems)
            .map(|((d, s), p)| {
                let beta = weight.beta(p.horizon as f64 * p.dynamics.dt());
                merit_by_hand(d, &s.trajectory, beta)
            })
            .sum::<f64>()
            / 2.0;
        assert!(
            (at.merit - by_hand).abs() <= 1e-13 * by_hand,
            "{weight:?}: {} against {by_hand}",
            at.merit
        );
        if weight == VelocityWeight::Fixed(1.0) {
            let plain = demos
                .iter()
                .zip(&at.solutions)
                .map(|(d, s)| merit(d, &s.trajectory))
                .sum::<f64>()
                / 2.0;
            assert_eq!(at.merit, plain, "β = 1 is the plain merit, to the bit");
        }
        let (g, gn, skipped) = fit.derivatives(&at, &settings);
        assert_eq!(skipped, 0);
        assert!(gn.is_square() && gn.nrows() == 4);
        for j in 0..4 {
            let h = 1e-4 * w[j];
            let (mut up, mut down) = (w.clone(), w.clone());
            up[j] += h;
            down[j] -= h;
            let mp = fit.predict(&up, Some(&at.solutions)).unwrap().merit;
            let mm = fit.predict(&down, Some(&at.solutions)).unwrap().merit;
            let fd = (mp - mm) / (2.0 * h);
            // observed: 5e-7 … 1.2e-4 of the largest entry (the last: h = 1e-5, where the
            // solves' tolerance shows); a wrong residual weight scales entries by T_d^±2
            assert!(
                (g[j] - fd).abs() <= 2e-3 * g.amax(),
                "{weight:?}: ∂M/∂w̃_{j}: {} against {fd} (gradient {g})",
                g[j]
            );
        }
        gradients.push(g);
    }
    // the weights matter: the gradients differ by more than the differences' tolerance
    for pair in [(0, 1), (0, 2), (1, 2)] {
        let (a, b) = (&gradients[pair.0], &gradients[pair.1]);
        assert!((a - b).amax() > 1e-2 * a.amax().max(b.amax()), "{pair:?}");
    }
}

#[test]
fn the_velocity_weight_of_a_duration_is_its_documented_square() {
    assert_eq!(VelocityWeight::Fixed(0.5).beta(3.0), 0.5);
    assert!((VelocityWeight::Duration(0.2).beta(0.75) - 0.0225).abs() < 1e-15);
    assert_eq!(
        GradientIrlSettings::default().velocity_weight,
        VelocityWeight::Duration(0.3)
    );
    assert_eq!(
        GradientIrlSettings::unregularised().velocity_weight,
        VelocityWeight::Fixed(1.0)
    );
    let s: GradientIrlSettings =
        serde_json::from_str(r#"{"velocity_weight": {"duration": 0.3}}"#).unwrap();
    assert_eq!(s.velocity_weight, VelocityWeight::Duration(0.3));
}

/// [`GradientIrl::minimise`] of `irl` from `w0` (its cold prediction) on `merit + prior`,
/// at most 30 iterations: the final weights, the stop reason, the recorded entries and the
/// merit of `w0`.
fn minimise_from(
    irl: &GradientIrl,
    fit: &mut Fit,
    w0: DVector<f64>,
    prior: &Prior,
) -> (DVector<f64>, StopReason, Vec<IrlIteration>, f64) {
    let current = fit.predict(&w0, None).unwrap();
    let first = current.merit;
    let mut history = Vec::new();
    let mut observer = |_: &IrlIteration| {};
    let mut record = Record {
        start: Instant::now(),
        history: &mut history,
        observer: &mut observer,
        offset: 0,
        selection: false,
    };
    let (w, _, stop) = irl.minimise(fit, w0, current, prior, 30, &mut record);
    (w, stop, history, first)
}

/// With a prior much stronger than the data (ridge 1e3 toward `r`, the merit ≈ 1e-4),
/// `minimise` ends at the prior's reference: the minimiser of `merit + prior` on the
/// normalised weights tends to `r` as the prior's strength grows: the data's pull
/// `|∂M/∂w̃| / (2·ridge/N_w) ≈ 0.015 / 1000` leaves it 1.6e-5 from `r` (observed).
#[test]
fn minimise_follows_a_dominant_prior_to_its_reference() {
    let (demos, mut problems, solver) = bent_demonstrations();
    let mut fit = two_window_fit(&demos, &mut problems, solver.as_ref());
    let reference = DVector::from_vec(vec![0.8, 0.2, 0.6, 0.4]);
    let prior = Prior {
        reference: Some(reference.clone()),
        ridge: 1e3,
        roughness: 0.0,
        smoothness: 0.0,
    };
    let w0 = DVector::from_vec(vec![0.3, 0.7, 0.5, 0.5]);
    let (w, stop, _, _) = minimise_from(&GradientIrl::default(), &mut fit, w0, &prior);
    let off = (&w - &reference).amax();
    assert!(off < 1e-4, "ended {off} from the reference ({stop:?}): {w}");
}

/// The default's early stop: a stage fitting D demonstrations ends at the first accepted
/// step that lowers the objective by less than `c / D`
/// ([`GradientIrlSettings::demonstration_tolerance`] c = 0.1, chosen on the learning
/// benchmark: README, "Choosing the learning algorithm"). On the bent demonstrations
/// without a prior, fitted one (10 %) and both (5 %): every accepted step before the last
/// gained at least that, the last less, and the stop says so. (With the former default, a
/// merit tolerance of 1e-4 alone, the two-demonstration fit went on past a step of 0.5 %.)
#[test]
fn the_default_stops_a_stage_at_the_first_step_gaining_less_than_c_over_d() {
    let (demos, mut problems, solver) = bent_demonstrations();
    let irl = GradientIrl::default();
    assert_eq!(irl.settings.demonstration_tolerance, 0.1);
    for d in [1, 2] {
        let mut fit = two_window_fit(&demos[..d], &mut problems[..d], solver.as_ref());
        let w0 = DVector::from_vec(vec![0.3, 0.7, 0.5, 0.5]);
        let (_, stop, history, first) = minimise_from(&irl, &mut fit, w0, &Prior::plain(0.0));
        let mut merits = vec![first];
        merits.extend(history.iter().filter(|h| h.accepted).map(|h| h.merit));
        let gains: Vec<f64> = merits.windows(2).map(|m| (m[0] - m[1]) / m[0]).collect();
        eprintln!("D = {d}: relative decreases {gains:?}, stop {stop:?}");
        let tolerance = 0.1 / d as f64;
        assert_eq!(stop, StopReason::MeritTolerance, "D = {d}: {gains:?}");
        let (last, before) = gains.split_last().unwrap();
        assert!(
            !before.is_empty(),
            "D = {d}: stopped at the first step {gains:?}"
        );
        assert!(*last < tolerance, "D = {d}: {gains:?}");
        assert!(before.iter().all(|&g| g >= tolerance), "D = {d}: {gains:?}");
    }
}

/// The final fit's fixed stage starts with the damping μ the held-out validation's fixed
/// stage ended with, not with [`GradientIrlSettings::initial_damping`]: its first recorded
/// μ (the one its first accepted trial used, or the last one it tried) is that μ times a
/// whole power of the damping increase (10). The validation's stage ended with μ × 0.3
/// after its last accepted step, or with μ × 10 after a stage-ending rejection.
#[test]
fn the_final_fit_starts_from_the_damping_the_validation_ended_with() {
    let (demos, mut problems, solver) = bent_demonstrations();
    let irl = GradientIrl::default();
    let set = &irl.settings;
    let fit = irl
        .fit(&demos, &mut problems, solver.as_ref(), &mut |_| {})
        .unwrap();
    let fixed_steps = |selection: bool| -> Vec<&IrlIteration> {
        fit.history
            .iter()
            .filter(|h| {
                h.selection == selection && h.n_windows == 1 && h.kind == IterationKind::Step
            })
            .collect()
    };
    let validation = fixed_steps(true);
    let last = validation
        .last()
        .expect("the validation's fixed stage took a step");
    let ended = if last.accepted {
        last.step * set.damping_decrease
    } else {
        last.step * set.damping_increase
    };
    let first = fixed_steps(false)[0].step;
    let powers = (first / ended).log10();
    eprintln!("validation ended at μ = {ended:e}, the final fit started at {first:e}");
    assert!(
        powers > -1e-9 && (powers - powers.round()).abs() < 1e-9,
        "μ {first:e} is not {ended:e} × 10^k"
    );
    // not the fresh start the final fit had before
    let fresh = (first / set.initial_damping).log10();
    assert!(
        (fresh - fresh.round()).abs() > 1e-6,
        "μ {first:e} restarted at 1e-3"
    );
}

/// `paired_difference` against a hand computation: differences 1, 2, 3, their sum 6,
/// sample variance 1, so `√D · sd = √3`.
#[test]
fn the_paired_difference_is_the_sum_and_its_standard_error() {
    let (sum, se) = paired_difference(&[1.0, 2.0, 4.0], &[0.0, 0.0, 1.0]);
    assert_eq!(sum, 6.0);
    assert!((se - 3f64.sqrt()).abs() < 1e-15, "{se}");
    // one pair: no spread
    assert_eq!(paired_difference(&[2.0], &[0.5]), (1.5, 0.0));
}

#[test]
fn approximate_leave_one_out_is_exact_for_linear_residuals() {
    let (n, rows, demos) = (4, 6, 4);
    let a: Vec<DMatrix<f64>> = (0..demos)
        .map(|e| {
            DMatrix::from_fn(rows, n, |i, j| {
                ((1 + i + 7 * j + 13 * e) as f64 * 0.37).sin() + if i == j { 1.0 } else { 0.0 }
            })
        })
        .collect();
    let truth = DVector::from_vec(vec![0.2, 0.3, 0.1, 0.4]);
    let b: Vec<DVector<f64>> = (0..demos)
        .map(|e| &a[e] * &truth + DVector::from_fn(rows, |i, _| 0.01 * ((i + 3 * e) as f64).cos()))
        .collect();
    let reference = DVector::from_vec(vec![0.25, 0.25, 0.25, 0.25]);
    let ridge = 0.5;
    // argmin Σ_{e ∈ keep} ‖A_e w − b_e‖² + ridge ‖w − ref‖² subject to Σ w = 1
    let solve = |keep: &[usize], reference: &DVector<f64>| -> DVector<f64> {
        let mut k = DMatrix::zeros(n + 1, n + 1);
        let mut rhs = DVector::zeros(n + 1);
        for &e in keep {
            let h = 2.0 * a[e].transpose() * &a[e];
            let g = 2.0 * a[e].transpose() * &b[e];
            k.view_mut((0, 0), (n, n)).add_assign(&h);
            rhs.rows_mut(0, n).add_assign(&g);
        }
        for j in 0..n {
            k[(j, j)] += 2.0 * ridge;
            rhs[j] += 2.0 * ridge * reference[j];
            k[(j, n)] = 1.0;
            k[(n, j)] = 1.0;
        }
        rhs[n] = 1.0;
        k.lu().solve(&rhs).unwrap().rows(0, n).into_owned()
    };
    use std::ops::AddAssign;
    let all: Vec<usize> = (0..demos).collect();
    let prior_at = |r: &DVector<f64>| Prior {
        reference: Some(r.clone()),
        ridge,
        roughness: 0.0,
        smoothness: 0.0,
    };
    let moved: Vec<DVector<f64>> = (0..demos)
        .map(|d| DVector::from_fn(n, |j, _| 0.25 + 0.02 * ((j + d) as f64).sin()))
        .collect();
    for shifted in [false, true] {
        let w = solve(&all, &reference);
        assert!(w.iter().all(|&x| x > 0.0));
        let terms: Vec<Option<(DVector<f64>, DMatrix<f64>)>> = (0..demos)
            .map(|e| Some((&a[e] * &w - &b[e], a[e].clone())))
            .collect();
        let priors: Vec<Prior> = moved.iter().map(&prior_at).collect();
        let loo = approximate_loo(
            &terms,
            &w,
            &prior_at(&reference),
            shifted.then_some(priors.as_slice()),
            n,
        )
        .unwrap();
        let (score, shifts) = (loo.total(), &loo.shifts);
        let mut exact = 0.0;
        for d in 0..demos {
            let keep: Vec<usize> = all.iter().copied().filter(|&e| e != d).collect();
            let w_d = solve(&keep, if shifted { &moved[d] } else { &reference });
            assert!((&w + &shifts[d] - &w_d).amax() < 1e-10, "shift of {d}");
            exact += (&a[d] * &w_d - &b[d]).norm_squared();
        }
        assert!(
            (score - exact).abs() < 1e-10 * exact,
            "{score} vs exact {exact} (moved: {shifted})"
        );
        // and it is a held-out error: above the in-sample one
        let in_sample: f64 = terms
            .iter()
            .map(|t| t.as_ref().unwrap().0.norm_squared())
            .sum();
        assert!(score > in_sample);
    }
}

#[test]
fn one_standard_error_prefers_the_strongest_prior_within_noise() {
    // candidate 0 (the fixed fit) is worse by 0.3 in all; the paired differences
    // (0.1, 0.1, 0.1) have no spread: outside one standard error → the best (1) wins
    let best = [1.0, 1.0, 1.0];
    let worse = [1.1, 1.1, 1.1];
    assert_eq!(one_standard_error(&[Some(&worse), Some(&best)]), Some(1));
    // the same excess with a spread: differences (0.6, −0.2, −0.1), sd ≈ 0.436,
    // √3·sd ≈ 0.755 ≥ 0.3 → the fixed fit is within noise and wins
    let noisy = [1.6, 0.8, 0.9];
    assert_eq!(one_standard_error(&[Some(&noisy), Some(&best)]), Some(0));
    // an unscored candidate is skipped, and within VALIDATION_TIE counts as a tie
    let tie = [1.005, 1.005, 1.005];
    assert_eq!(
        one_standard_error(&[None, Some(&tie), Some(&best)]),
        Some(1)
    );
    assert_eq!(one_standard_error(&[None, None]), None);
}

#[test]
fn k_fold_chooses_the_lowest_mean_out_of_fold_merit() {
    // candidates: ∞, λ = 1, 0.1, 0.01; five demonstrations each held out once
    let scores = vec![
        vec![1.0, 1.2, 0.9, 1.1, 1.3], // mean 1.10
        vec![0.9, 1.0, 0.8, 1.0, 1.1], // mean 0.96
        vec![0.7, 1.1, 0.6, 0.9, 1.0], // mean 0.86: the lowest
        vec![0.5, 1.6, 0.5, 1.0, 1.2], // mean 0.96
    ];
    assert_eq!(choose_by_folds(&scores, false), 2);
    // not the candidate with the most per-demonstration wins (λ = 0.01 has the lowest on
    // three of five) nor the lowest on one fold: the mean over the demonstrations
    let mut skewed = scores.clone();
    skewed[3] = vec![0.5, 2.0, 0.5, 0.5, 0.9]; // mean 0.88
    assert_eq!(choose_by_folds(&skewed, false), 2);
    skewed[3][1] = 1.5; // mean 0.78: now the lowest, by more than the tie
    assert_eq!(choose_by_folds(&skewed, false), 3);
    // within VALIDATION_TIE of the lowest the stronger prior wins
    let mut tie = scores.clone();
    tie[1] = vec![0.7, 1.1, 0.6, 0.9, 1.01]; // mean 0.862 ≤ 0.86·1.02
    assert_eq!(choose_by_folds(&tie, false), 1);
    // a failed fold (∞) rules a candidate out; all failed: the fixed fit
    let mut failed = scores.clone();
    failed[2][4] = f64::INFINITY;
    assert_eq!(choose_by_folds(&failed, false), 1);
    let none = vec![vec![f64::INFINITY; 5]; 4];
    assert_eq!(choose_by_folds(&none, false), 0);
    // the one-standard-error rule: λ = 1 is 0.5 above the lowest total, its paired
    // differences (0.2, −0.1, 0.2, 0.1, 0.1) give √5·sd = 0.27 < 0.5: out, and so is the
    // fixed fit (1.2 against 0.2); λ = 0.1 wins as with the lowest mean
    assert_eq!(choose_by_folds(&scores, true), 2);
    // with noisy differences the strongest prior within one standard error wins: the
    // fixed fit is 0.3 above in total, √5·sd of (0.5, −0.4, 0.3, −0.3, 0.2) = 0.87
    let noisy = vec![vec![0.9, 1.1, 0.6, 0.9, 1.0], vec![0.4, 1.5, 0.3, 1.2, 0.8]];
    assert_eq!(choose_by_folds(&noisy, false), 1);
    assert_eq!(choose_by_folds(&noisy, true), 0);
}

#[test]
fn k_fold_selection_reads_and_writes_and_old_settings_still_read() {
    let s: GradientIrlSettings = serde_json::from_value(serde_json::json!({
        "shrinkage": {"validated": [1.0, 0.1, 0.01]},
        "selection": {"k_fold": {"folds": 5}},
    }))
    .unwrap();
    assert_eq!(
        s.selection,
        Selection::KFold {
            folds: 5,
            one_standard_error: false,
            min_held: 0,
        }
    );
    let written = serde_json::to_value(&s).unwrap();
    assert_eq!(
        written["selection"],
        serde_json::json!({"k_fold": {"folds": 5, "one_standard_error": false, "min_held": 0}})
    );
    let back: GradientIrlSettings = serde_json::from_value(written).unwrap();
    assert_eq!(back, s);
    // the settings written before K-fold existed
    for (text, selection) in [
        (r#"{"selection": "held_out"}"#, Selection::HeldOut),
        (
            r#"{"selection": "approximate_leave_one_out"}"#,
            Selection::ApproximateLeaveOneOut,
        ),
        ("{}", Selection::HeldOut),
    ] {
        let s: GradientIrlSettings = serde_json::from_str(text).unwrap();
        assert_eq!(s.selection, selection, "{text}");
    }
    // fewer than two folds are refused
    let one = GradientIrlSettings {
        selection: Selection::KFold {
            folds: 1,
            one_standard_error: false,
            min_held: 0,
        },
        ..GradientIrlSettings::default()
    };
    let e = one.check().unwrap_err().to_string();
    assert!(e.contains("selection:"), "{e}");
}

#[test]
fn the_path_stops_past_a_clearly_worse_candidate() {
    let best = [1.0, 1.0, 1.0];
    let worse = [1.1, 1.2, 1.1];
    let worst = [1.3, 1.4, 1.2];
    // improving, or worse within noise of the best: go on
    assert!(!clearly_worse(&[Some(&worse), Some(&best)]));
    assert!(!clearly_worse(&[Some(&best), Some(&[1.6, 0.8, 0.9])]));
    // worse than the previous and than the best beyond one standard error: stop
    assert!(clearly_worse(&[Some(&best), Some(&worse)]));
    assert!(clearly_worse(&[Some(&best), Some(&worse), Some(&worst)]));
    // better than the previous (the path turned down again): go on
    assert!(!clearly_worse(&[Some(&best), Some(&worst), Some(&worse)]));
    // an unscored candidate stops the path; the first never does
    assert!(clearly_worse(&[Some(&best), None]));
    assert!(!clearly_worse(&[Some(&best)]));
}

#[test]
fn settings_out_of_range_are_refused_naming_the_setting() {
    assert!(GradientIrlSettings::default().check().is_ok());
    assert!(GradientIrlSettings::unregularised().check().is_ok());
    let cases = [
        (
            GradientIrlSettings {
                shrinkage: Shrinkage::Validated(vec![1.0, f64::NAN]),
                ..GradientIrlSettings::default()
            },
            "shrinkage[1]",
        ),
        (
            GradientIrlSettings {
                shrinkage: Shrinkage::Fixed(-0.5),
                ..GradientIrlSettings::default()
            },
            "shrinkage",
        ),
        (
            GradientIrlSettings {
                validation_fraction: 1.0,
                ..GradientIrlSettings::default()
            },
            "validation_fraction",
        ),
        (
            GradientIrlSettings {
                damping_increase: 1.0,
                ..GradientIrlSettings::default()
            },
            "damping_increase",
        ),
        (
            GradientIrlSettings {
                length_scale: f64::INFINITY,
                ..GradientIrlSettings::default()
            },
            "length_scale",
        ),
        (
            GradientIrlSettings {
                path_iterations: 0,
                ..GradientIrlSettings::default()
            },
            "path_iterations",
        ),
        (
            GradientIrlSettings {
                velocity_weight: VelocityWeight::Duration(-0.2),
                ..GradientIrlSettings::default()
            },
            "velocity_weight",
        ),
        (
            GradientIrlSettings {
                velocity_weight: VelocityWeight::Fixed(f64::NAN),
                ..GradientIrlSettings::default()
            },
            "velocity_weight",
        ),
    ];
    for (settings, field) in cases {
        let e = settings.check().unwrap_err().to_string();
        assert!(e.contains(&format!("{field}:")), "{field}: {e}");
    }
}

/// Solves of a [`Counting`] solver: cold, warm-started, and those that did not converge.
#[derive(Default)]
struct Counts {
    cold: std::sync::atomic::AtomicUsize,
    warm: std::sync::atomic::AtomicUsize,
    unconverged: std::sync::atomic::AtomicUsize,
}

impl Counts {
    fn cold(&self) -> usize {
        self.cold.load(std::sync::atomic::Ordering::Relaxed)
    }
    fn warm(&self) -> usize {
        self.warm.load(std::sync::atomic::Ordering::Relaxed)
    }
    fn unconverged(&self) -> usize {
        self.unconverged.load(std::sync::atomic::Ordering::Relaxed)
    }
    fn all(&self) -> usize {
        self.cold() + self.warm()
    }
}

/// A solver that counts its solves in `counts` and, when `copies` is set, hands out the
/// inner solver's loosened or capped copies counting theirs there (a copy hands out none),
/// recording what it was asked; a capped copy checks that no solve exceeds its cap.
struct Counting<'a> {
    inner: Box<dyn OcpSolver + 'a>,
    counts: std::sync::Arc<Counts>,
    copies: Option<std::sync::Arc<Counts>>,
    cap: Option<usize>,
    asked_tolerances: std::sync::Mutex<Vec<f64>>,
    asked_caps: std::sync::Mutex<Vec<usize>>,
}

impl<'a> Counting<'a> {
    /// DDP with its default settings, handing out copies.
    fn ddp() -> Self {
        Self::wrapping(
            Box::new(crate::ocp::ddp::DdpSolver::default()),
            Some(Default::default()),
            None,
        )
    }

    fn wrapping(
        inner: Box<dyn OcpSolver + 'a>,
        copies: Option<std::sync::Arc<Counts>>,
        cap: Option<usize>,
    ) -> Self {
        Self {
            inner,
            counts: Default::default(),
            copies,
            cap,
            asked_tolerances: Default::default(),
            asked_caps: Default::default(),
        }
    }

    /// A copy of `inner` counting into `copies` (None when this solver hands out none).
    fn copy<'s>(
        &'s self,
        inner: Option<Box<dyn OcpSolver + 's>>,
        cap: Option<usize>,
    ) -> Option<Box<dyn OcpSolver + 's>> {
        let copies = self.copies.as_ref()?;
        let mut copy = Counting::wrapping(inner?, None, cap);
        copy.counts = copies.clone();
        Some(Box::new(copy))
    }

    fn copies(&self) -> &Counts {
        self.copies.as_deref().expect("a solver handing out copies")
    }
}

impl OcpSolver for Counting<'_> {
    fn name(&self) -> &str {
        "ddp"
    }
    fn solve(
        &self,
        problem: &OcpProblem,
        warm_start: Option<&Trajectory>,
        observer: &mut dyn FnMut(&crate::ocp::IterationReport),
    ) -> OcpSolution {
        use std::sync::atomic::Ordering::Relaxed;
        let count = if warm_start.is_some() {
            &self.counts.warm
        } else {
            &self.counts.cold
        };
        count.fetch_add(1, Relaxed);
        let solution = self.inner.solve(problem, warm_start, observer);
        if let Some(cap) = self.cap {
            assert!(solution.iterations <= cap);
        }
        if solution.status != SolveStatus::Converged {
            self.counts.unconverged.fetch_add(1, Relaxed);
        }
        solution
    }
    fn with_stationarity_tolerance_at_least(
        &self,
        tolerance: f64,
    ) -> Option<Box<dyn OcpSolver + '_>> {
        self.copies.as_ref()?;
        self.asked_tolerances.lock().unwrap().push(tolerance);
        self.copy(
            self.inner.with_stationarity_tolerance_at_least(tolerance),
            None,
        )
    }
    fn with_max_iterations_at_most(&self, iterations: usize) -> Option<Box<dyn OcpSolver + '_>> {
        self.copies.as_ref()?;
        self.asked_caps.lock().unwrap().push(iterations);
        self.copy(
            self.inner.with_max_iterations_at_most(iterations),
            Some(iterations),
        )
    }
}

/// The default fit solves every prediction with the solver's copy at stationarity 1e-6
/// ([`GradientIrlSettings::prediction_tolerance`]), none with the solver as given; with
/// the setting at 0 every prediction is the given solver's. The two fits of the bent
/// demonstrations learn the same weights to 1e-3 (relative to the largest).
#[test]
fn the_fit_predicts_with_the_solver_loosened_to_the_prediction_tolerance() {
    let (demos, mut problems, _) = bent_demonstrations();
    let mut learned = Vec::new();
    for tolerance in [1e-6, 0.0] {
        let solver = Counting::ddp();
        let irl = GradientIrl {
            settings: GradientIrlSettings {
                prediction_tolerance: tolerance,
                // the trial cap's copies apart (its own test below)
                trial_iterations: 0,
                ..GradientIrlSettings::default()
            },
        };
        let fit = irl
            .fit(&demos, &mut problems, &solver, &mut |_| {})
            .unwrap();
        let (direct, copies) = (solver.counts.all(), solver.copies().all());
        eprintln!("tolerance {tolerance}: {direct} direct, {copies} loosened solves");
        if tolerance > 0.0 {
            assert_eq!(*solver.asked_tolerances.lock().unwrap(), vec![1e-6]);
            assert_eq!((direct, copies), (0, fit.ocp_solves));
        } else {
            assert!(solver.asked_tolerances.lock().unwrap().is_empty());
            assert_eq!((direct, copies), (fit.ocp_solves, 0));
        }
        learned.push(fit.schedule.windows.concat());
    }
    let largest = learned[1].iter().fold(0.0f64, |m, w| m.max(w.abs()));
    for (a, b) in learned[0].iter().zip(&learned[1]) {
        assert!((a - b).abs() <= 1e-3 * largest, "{:?}", learned);
    }
}

/// A solver that fails (status `NumericalFailure`) every solve of a problem of `horizon`
/// knots and records the horizon of every problem it is asked to solve.
struct FailingOn {
    horizon: usize,
    inner: Box<dyn OcpSolver>,
    asked: std::sync::Mutex<Vec<usize>>,
}

impl OcpSolver for FailingOn {
    fn name(&self) -> &str {
        "ddp"
    }
    fn solve(
        &self,
        problem: &OcpProblem,
        warm_start: Option<&Trajectory>,
        observer: &mut dyn FnMut(&crate::ocp::IterationReport),
    ) -> OcpSolution {
        self.asked.lock().unwrap().push(problem.horizon);
        let mut solution = self.inner.solve(problem, warm_start, observer);
        if problem.horizon == self.horizon {
            solution.status = SolveStatus::NumericalFailure;
        }
        solution
    }
}

/// A prediction set stops at its first failed solve in demonstration order: on one thread
/// the demonstrations after it are not solved, and the solves counted are those up to it
/// on any number of threads; a failure of the last demonstration, or none, leaves every
/// demonstration solved and counted.
#[test]
fn a_prediction_set_stops_at_its_first_failed_solve() {
    let (demos, mut problems, _) = bent_demonstrations();
    let w = DVector::from_vec(vec![2.0, 0.125, 2.0, 0.125]);
    // horizons: demo0 30 knots, demo1 40; 0: no failure
    for (fail, threads, asked, counted, some) in [
        (30, 1, vec![30], 1, false),
        (40, 1, vec![30, 40], 2, false),
        (0, 1, vec![30, 40], 2, true),
        (30, 2, vec![], 1, false),
    ] {
        let solver = FailingOn {
            horizon: fail,
            inner: crate::ocp::solver_by_name("ddp").unwrap(),
            asked: Default::default(),
        };
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let mut fit = two_window_fit(&demos, &mut problems, &solver);
        let predicted = pool.install(|| fit.predict(&w, None));
        assert_eq!(
            predicted.is_some(),
            some,
            "failing on {fail}, {threads} threads"
        );
        assert_eq!(fit.solves, counted, "failing on {fail}, {threads} threads");
        let mut seen = solver.asked.lock().unwrap().clone();
        seen.sort_unstable();
        if threads == 1 {
            assert_eq!(seen, asked, "failing on {fail}");
        } else {
            // the first demonstration is always solved; the second may have started
            assert_eq!(seen[0], 30);
        }
        // every problem holds the schedule asked for, solved or not
        for p in fit.problems.iter() {
            assert_eq!(p.weights.windows, vec![vec![1.0, 0.5], vec![1.0, 0.5]]);
        }
    }
}

/// [`GradientIrlSettings::trial_iterations`]: every warm-started prediction of the default
/// fit (trials, hints) goes to the solver's copy capped at 50 iterations, every cold one
/// to the solver itself. With a cap of 1 iteration most trials cannot converge: they are
/// rejected like worse trials, and the fit still ends with a result (never an error). On
/// one thread the solves counted are exactly the solver's (on more, a prediction set that
/// fails may have started solves past its first failure that it does not count).
#[test]
fn warm_started_predictions_are_capped_and_a_capped_failure_rejects_the_trial() {
    let (demos, mut problems, _) = bent_demonstrations();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    for cap in [50, 1] {
        let solver = Counting::ddp();
        let irl = GradientIrl {
            settings: GradientIrlSettings {
                prediction_tolerance: 0.0,
                trial_iterations: cap,
                ..GradientIrlSettings::default()
            },
        };
        let fit = pool
            .install(|| irl.fit(&demos, &mut problems, &solver, &mut |_| {}))
            .unwrap();
        let (cold, warm) = (solver.counts.cold(), solver.counts.warm());
        let (capped_warm, capped_cold) = (solver.copies().warm(), solver.copies().cold());
        eprintln!(
            "cap {cap}: {cold} cold, {warm} warm by the solver, {capped_warm} warm by the capped copy, stop {:?}",
            fit.stop
        );
        assert_eq!((warm, capped_cold), (0, 0));
        assert!(capped_warm > 0 && cold > 0);
        assert_eq!(cold + capped_warm, fit.ocp_solves);
        assert!(solver.asked_caps.lock().unwrap().iter().all(|&n| n == cap));
        assert!(solver.asked_tolerances.lock().unwrap().is_empty());
        let accepted = fit
            .history
            .iter()
            .filter(|h| h.kind == IterationKind::Step && h.accepted)
            .count();
        let unconverged = solver.copies().unconverged();
        if cap == 50 {
            assert!(accepted > 0);
        } else {
            // the capped trials that could not converge were there, and were rejected
            assert!(unconverged > 0, "cap {cap}: every capped trial converged");
        }
        assert!(fit.schedule.windows.iter().flatten().all(|w| w.is_finite()));
    }
}

#[test]
fn a_step_without_any_sensitivities_is_recorded_and_not_taken_for_stationarity() {
    let (demos, mut problems, _) = bent_demonstrations();
    let solver = crate::ocp::ddp::DdpSolver::default();
    // no solution passes a stationarity check of 0: every demonstration's sensitivities
    // fail, so no step direction exists at any point
    let irl = GradientIrl {
        settings: GradientIrlSettings {
            sensitivity: SensitivitySettings {
                stationarity_tolerance: 0.0,
                ..SensitivitySettings::default()
            },
            ..GradientIrlSettings::default()
        },
    };
    let fit = irl
        .fit(&demos, &mut problems, &solver, &mut |_| {})
        .unwrap();
    assert_ne!(fit.stop, StopReason::Stationary);
    let steps: Vec<_> = fit
        .history
        .iter()
        .filter(|h| h.kind == IterationKind::Step)
        .collect();
    assert!(!steps.is_empty());
    for h in steps {
        assert!(!h.accepted);
        assert!(h.sensitivity_failures > 0 && h.sensitivity_failures <= demos.len());
    }
    // with sensitivities the same fit records none
    let fit = GradientIrl::default()
        .fit(&demos, &mut problems, &solver, &mut |_| {})
        .unwrap();
    assert!(fit.history.iter().all(|h| h.sensitivity_failures == 0));
    assert!(fit
        .history
        .iter()
        .any(|h| h.kind == IterationKind::Step && h.accepted));
}

#[test]
fn missing_fields_read_as_the_unregularised_algorithm() {
    let s: GradientIrlSettings = serde_json::from_str("{}").unwrap();
    assert_eq!(s, GradientIrlSettings::unregularised());
    assert_ne!(GradientIrlSettings::default(), s);
}
