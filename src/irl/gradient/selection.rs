//! How the prior's strength λ is chosen ([`super::Selection`]): the held-out validation (the
//! default), the approximate leave-one-out merit with the one-standard-error rule, and K-fold
//! cross-validation.

use super::fit::{doubled_normal_equations, normalise, schedule_of, spread, Fit, Predictions};
use super::minimise::Record;
use super::prior::Prior;
use super::settings::VelocityWeight;
use super::GradientIrl;
use crate::error::IrlError;
use crate::irl::demonstration::{feature_scale, weighted_merit, Demonstration};
use crate::irl::moirl::{InitialWeights, VALIDATION_TIE};
use crate::irl::{IrlResult, IterationKind, StopReason};
use crate::ocp::{OcpProblem, OcpSolver};
use nalgebra::{DMatrix, DVector};

/// The approximate leave-one-demonstration-out merit at a fit `w` of the objective
/// `F(w) = Σ_e ‖r_e(w)‖² + P(w)` (`terms[e] = (r_e, J_e)` at `w`, [`Fit::residuals`]): for
/// each demonstration d, one Newton step of `F_{−d} = F − ‖r_d‖²` from `w`,
/// `δ_d = −H_{−d}⁻¹ ∇F_{−d}(w)` with the Gauss–Newton `H_{−d} = Σ_{e≠d} 2J_eᵀJ_e + ∇²P`, on the
/// free weights (those not at 0 with the gradient pushing below it), with `Σ δ = 0` (the fits
/// normalise `Σ w̃`; the constrained Newton step); then `d`'s predicted residual
/// `r_d + J_d δ_d`. Returns `Σ_d ‖r_d + J_d δ_d‖²` (the merit of every demonstration as
/// predicted by a fit without it) and the `δ_d`. `priors[d]`, when given, is the prior of the
/// fit without d (the fixed fit it shrinks toward also moves without d); else `prior`.
/// None when a demonstration's sensitivities are missing or a system is singular.
pub(super) fn approximate_loo(
    terms: &[Option<(DVector<f64>, DMatrix<f64>)>],
    w: &DVector<f64>,
    prior: &Prior,
    priors: Option<&[Prior]>,
    nf: usize,
) -> Option<LeaveOneOut> {
    let terms: Vec<&(DVector<f64>, DMatrix<f64>)> =
        terms.iter().map(Option::as_ref).collect::<Option<_>>()?;
    let n = w.len();
    let mut g_all = DVector::zeros(n);
    let mut h_all = DMatrix::zeros(n, n);
    let per: Vec<(DVector<f64>, DMatrix<f64>)> = terms
        .iter()
        .map(|(r, j)| doubled_normal_equations(r, j))
        .collect();
    for (g, h) in &per {
        g_all += g;
        h_all += h;
    }
    let (_, gp, hp) = prior.terms(w, nf);
    let g_full = &g_all + &gp;
    let free: Vec<usize> = (0..n).filter(|&j| w[j] > 0.0 || g_full[j] < 0.0).collect();
    let m = free.len();
    let mut scores = Vec::with_capacity(terms.len());
    let mut shifts = Vec::with_capacity(terms.len());
    for (d, ((r, jac), (gd, hd))) in terms.iter().zip(&per).enumerate() {
        let gp_d = match priors {
            Some(p) => p[d].terms(w, nf).1,
            None => gp.clone(),
        };
        let g = &g_all - gd + gp_d;
        let h = &h_all - hd + &hp;
        // the Newton step with the fits' normalisation Σ w̃ = const linearised: Σ δ = 0
        let diag_max = free.iter().fold(0.0f64, |a, &j| a.max(h[(j, j)]));
        let mut a = DMatrix::zeros(m + 1, m + 1);
        let mut b = DVector::zeros(m + 1);
        for (p, &i) in free.iter().enumerate() {
            b[p] = -g[i];
            for (q, &j) in free.iter().enumerate() {
                a[(p, q)] = h[(i, j)];
            }
            a[(p, p)] += 1e-12 * diag_max.max(1e-300);
            // the constraint row scaled like the Hessian (δ does not depend on the scale)
            a[(p, m)] = diag_max.max(1e-300);
            a[(m, p)] = diag_max.max(1e-300);
        }
        let step = a.lu().solve(&b)?;
        let mut delta = DVector::zeros(n);
        for (p, &i) in free.iter().enumerate() {
            delta[i] = step[p];
        }
        scores.push((r + jac * &delta).norm_squared());
        shifts.push(delta);
    }
    scores
        .iter()
        .all(|s| s.is_finite())
        .then_some(LeaveOneOut { scores, shifts })
}

/// One candidate λ of [`GradientIrl::fit_by_loo`](super::GradientIrl::fit_by_loo)'s path: its weights, their predictions,
/// why its fit stopped and its leave-one-out scores.
pub(super) struct PathEnd {
    lambda: f64,
    weights: DVector<f64>,
    predictions: Predictions,
    stop: StopReason,
    loo: Option<LeaveOneOut>,
}

/// What [`approximate_loo`] found: per demonstration d, its predicted merit term
/// `‖r_d + J_d δ_d‖²` by the fit without it, and that fit's weight change `δ_d`.
pub(super) struct LeaveOneOut {
    pub(super) scores: Vec<f64>,
    pub(super) shifts: Vec<DVector<f64>>,
}

impl LeaveOneOut {
    /// The leave-one-out merit: `Σ_d ‖r_d + J_d δ_d‖²`.
    pub(super) fn total(&self) -> f64 {
        self.scores.iter().sum()
    }
}

/// The paired standard error of the difference of two candidates' leave-one-out totals
/// (`√D · sd_d(a_d − b_d)`) and that difference `Σ a − Σ b`.
pub(super) fn paired_difference(a: &[f64], b: &[f64]) -> (f64, f64) {
    let diff: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
    let d = diff.len() as f64;
    let mean = diff.iter().sum::<f64>() / d;
    let var = if diff.len() > 1 {
        diff.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (d - 1.0)
    } else {
        0.0
    };
    (diff.iter().sum(), (d * var).sqrt())
}

/// Whether the last of `candidates` (as in [`one_standard_error`]) is clearly worse: unscored,
/// or above both the previous candidate's total and the lowest total so far by more than one
/// paired standard error.
pub(super) fn clearly_worse(candidates: &[Option<&[f64]>]) -> bool {
    let Some((last, before)) = candidates.split_last() else {
        return false;
    };
    let Some(last) = last else {
        return true;
    };
    let Some(Some(previous)) = before.last() else {
        return false;
    };
    let Some(best) = before
        .iter()
        .flatten()
        .min_by(|a, b| a.iter().sum::<f64>().total_cmp(&b.iter().sum::<f64>()))
    else {
        return false;
    };
    let (over_best, se_best) = paired_difference(last, best);
    let (over_previous, _) = paired_difference(last, previous);
    over_previous > 0.0 && over_best > se_best
}

/// The one-standard-error rule on leave-one-out scores: among `candidates` (in order of
/// preference: strongest prior first; per demonstration scores, None when not scored), the
/// first whose total exceeds the lowest total by at most the standard error of that
/// difference (paired over demonstrations: `√D · sd_d(s_c,d − s_best,d)`) or by
/// [`VALIDATION_TIE`] of it. None when no candidate was scored.
pub(super) fn one_standard_error(candidates: &[Option<&[f64]>]) -> Option<usize> {
    let totals: Vec<f64> = candidates
        .iter()
        .map(|c| c.map_or(f64::INFINITY, |s| s.iter().sum()))
        .collect();
    let best = (0..totals.len())
        .filter(|&i| totals[i].is_finite())
        .min_by(|&a, &b| totals[a].total_cmp(&totals[b]))?;
    let best_scores = candidates[best]?;
    candidates.iter().enumerate().find_map(|(i, c)| {
        let (excess, se) = paired_difference((*c)?, best_scores);
        (excess <= se || excess <= VALIDATION_TIE * totals[best]).then_some(i)
    })
}

/// The K-fold choice among candidates (in order of preference: the fixed fit, λ = ∞, then
/// descending λ) from `scores[c][d]`, demonstration d's out-of-fold merit under candidate c
/// (∞ where its fold's fit or prediction failed): the first candidate whose mean over the
/// demonstrations is at most `(1 + VALIDATION_TIE)` times the lowest mean, or with
/// `one_standard_error` the [`one_standard_error`] rule on the scores (a candidate with an
/// infinite score unscored). 0 (the fixed fit) when no candidate has a finite mean.
pub(super) fn choose_by_folds(scores: &[Vec<f64>], one_standard_error_rule: bool) -> usize {
    if one_standard_error_rule {
        let candidates: Vec<Option<&[f64]>> = scores
            .iter()
            .map(|s| s.iter().all(|m| m.is_finite()).then_some(s.as_slice()))
            .collect();
        return one_standard_error(&candidates).unwrap_or(0);
    }
    let means: Vec<f64> = scores
        .iter()
        .map(|s| s.iter().sum::<f64>() / s.len().max(1) as f64)
        .collect();
    let lowest = means.iter().copied().fold(f64::INFINITY, f64::min);
    if !lowest.is_finite() {
        return 0;
    }
    means
        .iter()
        .position(|&m| m <= lowest * (1.0 + VALIDATION_TIE))
        .unwrap_or(0)
}

/// What [`GradientIrl::validate`](super::GradientIrl::validate) found.
pub(super) struct Validation {
    /// The damping μ the validation's fixed stage ended with, then the chosen λ's (none for
    /// the fixed fit).
    pub(super) dampings: Vec<f64>,
    /// The chosen λ (None: the fixed fit).
    pub(super) lambda: Option<f64>,
    /// The fixed fit of the training part.
    pub(super) fixed: DVector<f64>,
    /// The chosen λ's weights (None for the fixed fit).
    pub(super) chosen: Option<DVector<f64>>,
}

impl GradientIrl {
    /// [`Shrinkage::Validated`](super::Shrinkage::Validated) with [`Selection::ApproximateLeaveOneOut`](super::Selection::ApproximateLeaveOneOut): the fixed fit on
    /// every demonstration from `w_start`, then the time-varying fits along `path` (descending
    /// λ, each from the previous one's weights, at most `path_iterations` each); every candidate
    /// — the fixed fit (λ = ∞) and each λ — is scored by [`approximate_loo`] (for a λ, with the
    /// prior's reference moved by the fixed fit's own leave-one-out shift; the path stops
    /// after a [`clearly_worse`] candidate), the [`one_standard_error`] rule chooses (λ = ∞
    /// first), and the chosen fit continues to convergence (at most `max_iterations` in all). The scores are recorded as
    /// [`IterationKind::Validation`] entries (selection entries: `step` is the λ, 0 for ∞).
    #[allow(clippy::too_many_arguments)]
    pub(super) fn fit_by_loo(
        &self,
        demonstrations: &[Demonstration],
        problems: &mut [OcpProblem],
        solver: &dyn OcpSolver,
        path: &[f64],
        target: usize,
        scale: &[f64],
        names: &[String],
        w_start: DVector<f64>,
        record: &mut Record,
    ) -> Result<IrlResult, IrlError> {
        let set = &self.settings;
        let nf = scale.len();
        let mut fit = Fit {
            demos: demonstrations.iter().collect(),
            problems: problems.iter_mut().collect(),
            solver,
            scale: scale.to_vec(),
            n_windows: 1,
            names: names.to_vec(),
            solves: 0,
            velocity_weight: self.settings.velocity_weight,
            start_dampings: Default::default(),
            trial_iterations: self.settings.trial_iterations,
            end_dampings: Vec::new(),
        };
        let (w1, fixed, stop1) = self.stage_from(
            &mut fit,
            w_start.clone(),
            &Prior::plain(0.0),
            set.max_iterations,
            record,
        )?;
        let m1 = fixed.merit;
        let score = |fit: &mut Fit,
                     record: &mut Record,
                     w: &DVector<f64>,
                     pred: &Predictions,
                     prior: &Prior,
                     priors: Option<&[Prior]>,
                     lambda: f64| {
            fit.set_weights(w);
            let terms = fit.residuals(pred, &set.sensitivity);
            let loo = approximate_loo(&terms, w, prior, priors, nf);
            let value = loo.as_ref().map_or(f64::INFINITY, LeaveOneOut::total);
            let was = std::mem::replace(&mut record.selection, true);
            record.push(fit, value, lambda, true, IterationKind::Validation);
            record.selection = was;
            loo
        };
        let fixed_loo = score(&mut fit, record, &w1, &fixed, &Prior::plain(0.0), None, 0.0);
        // the candidates after the fixed fit: (λ, weights, predictions, stop, scores)
        let mut ends: Vec<PathEnd> = Vec::new();
        fit.n_windows = target;
        let mut w = spread(&w1, target);
        let mut current = fixed;
        for &lambda in path {
            let prior = self.shrinkage_prior(&w1, m1, target, lambda);
            let (wl, pred, stop) =
                self.minimise(&mut fit, w, current, &prior, set.path_iterations, record);
            // the prior of the fit without d shrinks toward the fixed fit without d
            let moved: Option<Vec<Prior>> = fixed_loo.as_ref().map(|l| {
                l.shifts
                    .iter()
                    .map(|s| Prior {
                        reference: Some(spread(&(&w1 + s), target)),
                        ..prior.clone()
                    })
                    .collect()
            });
            let loo = score(
                &mut fit,
                record,
                &wl,
                &pred,
                &prior,
                moved.as_deref(),
                lambda,
            );
            w = wl.clone();
            current = pred.clone();
            ends.push(PathEnd {
                lambda,
                weights: wl,
                predictions: pred,
                stop,
                loo,
            });
            // weaker priors past one clearly worse than the best so far are not fitted: the
            // leave-one-out merit along the path is U-shaped and the rule prefers strong priors
            let scored: Vec<Option<&[f64]>> = std::iter::once(&fixed_loo)
                .chain(ends.iter().map(|e| &e.loo))
                .map(|l| l.as_ref().map(|l| l.scores.as_slice()))
                .collect();
            if clearly_worse(&scored) {
                break;
            }
        }
        let candidates: Vec<Option<&[f64]>> = std::iter::once(&fixed_loo)
            .chain(ends.iter().map(|e| &e.loo))
            .map(|l| l.as_ref().map(|l| l.scores.as_slice()))
            .collect();
        let chosen = one_standard_error(&candidates).unwrap_or(0);
        let (schedule, stop) = match chosen.checked_sub(1).map(|i| ends.swap_remove(i)) {
            None => {
                fit.n_windows = 1;
                (fit.schedule(&w1), stop1)
            }
            Some(PathEnd {
                lambda,
                weights: wl,
                predictions: pred,
                stop,
                ..
            }) => {
                let remaining = set.max_iterations.saturating_sub(set.path_iterations);
                if remaining > 0 && stop == StopReason::MaxIterations {
                    let prior = self.shrinkage_prior(&w1, m1, target, lambda);
                    let (wf, _, stop) =
                        self.minimise(&mut fit, wl, pred, &prior, remaining, record);
                    (fit.schedule(&wf), stop)
                } else {
                    (fit.schedule(&wl), stop)
                }
            }
        };
        Ok(IrlResult {
            schedule,
            initial_schedule: schedule_of(names, scale, &w_start, 1),
            history: std::mem::take(record.history),
            ocp_solves: fit.solves,
            stop,
        })
    }

    /// [`Shrinkage::Validated`](super::Shrinkage::Validated) with [`Selection::KFold`](super::Selection::KFold): the fixed fit on every demonstration
    /// from `w_start` (its entries first, not selection entries); then per fold of `folds`
    /// (a partition of the demonstrations; in order, only until `min_held` demonstrations were
    /// held out when `min_held` > 0) the stages on the other demonstrations along `path`
    /// (descending λ; the fixed stage from `w_start`, as the fit of every demonstration, each λ from
    /// the previous one's weights, at most `path_iterations` each), each candidate — the fixed
    /// fit (λ = ∞) and each λ — predicting the fold's demonstrations cold (a fold whose fit
    /// fails scores ∞ for every candidate); [`choose_by_folds`] picks from the
    /// per-demonstration out-of-fold merits; the chosen λ's stage 2 runs on every demonstration
    /// (at most `max_iterations`) from the fixed fit, or from the mean of the folds' weights of
    /// that λ when that is lower in objective (one prediction). The mean out-of-fold merit of
    /// each candidate is recorded as an [`IterationKind::Validation`] entry (`step`: λ, 0 for
    /// ∞; accepted: lowest so far); every fold fit's entries are selection entries.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn fit_by_folds(
        &self,
        demonstrations: &[Demonstration],
        problems: &mut [OcpProblem],
        solver: &dyn OcpSolver,
        folds: &[Vec<usize>],
        path: &[f64],
        target: usize,
        scale: &[f64],
        demo_totals: &[DMatrix<f64>],
        names: &[String],
        w_start: DVector<f64>,
        one_standard_error: bool,
        min_held: usize,
        record: &mut Record,
    ) -> Result<IrlResult, IrlError> {
        let set = &self.settings;
        let nf = scale.len();
        let d_all = demonstrations.len();
        fn fit_on<'a>(
            demos: Vec<&'a Demonstration>,
            problems: Vec<&'a mut OcpProblem>,
            n_windows: usize,
            solver: &'a dyn OcpSolver,
            scale: &[f64],
            names: &[String],
            velocity_weight: VelocityWeight,
            trial_iterations: usize,
        ) -> Fit<'a> {
            Fit {
                demos,
                problems,
                solver,
                scale: scale.to_vec(),
                n_windows,
                names: names.to_vec(),
                solves: 0,
                velocity_weight,
                start_dampings: Default::default(),
                trial_iterations,
                end_dampings: Vec::new(),
            }
        }
        // the fixed fit of every demonstration
        record.offset = 0;
        record.selection = false;
        let mut fit = fit_on(
            demonstrations.iter().collect(),
            problems.iter_mut().collect(),
            1,
            solver,
            scale,
            names,
            set.velocity_weight,
            set.trial_iterations,
        );
        let (w1, fixed, stop1) = self.stage_from(
            &mut fit,
            w_start.clone(),
            &Prior::plain(0.0),
            set.max_iterations,
            record,
        )?;
        let mut solves = fit.solves;
        drop(fit);
        let m1 = fixed.merit;
        // scores[c][d]: demonstration d's merit under candidate c (∞, then path) of its fold
        let n_candidates = 1 + path.len();
        let mut scores = vec![vec![f64::INFINITY; d_all]; n_candidates];
        // per λ: the sum of the folds' weights and how many folds reached it
        let mut weight_sums: Vec<(DVector<f64>, usize)> = path
            .iter()
            .map(|_| (DVector::zeros(target * nf), 0))
            .collect();
        record.selection = true;
        // the demonstrations of the folds scored so far
        let mut scored: Vec<usize> = Vec::new();
        for fold in folds {
            if min_held > 0 && scored.len() >= min_held {
                break;
            }
            scored.extend(fold);
            let mut train = (Vec::new(), Vec::new());
            let mut held = (Vec::new(), Vec::new(), Vec::new());
            for (i, (d, p)) in demonstrations.iter().zip(problems.iter_mut()).enumerate() {
                if fold.contains(&i) {
                    held.0.push(d);
                    held.1.push(p);
                    held.2.push(i);
                } else {
                    train.0.push(d);
                    train.1.push(p);
                }
            }
            // the fold's own feature scales, and the initial weights in them (the same raw
            // weights up to a common factor): nothing of the fold's fit depends on the fold
            let fold_scale = feature_scale(
                &(0..d_all)
                    .filter(|i| !fold.contains(i))
                    .map(|i| &demo_totals[i])
                    .collect::<Vec<_>>(),
            );
            let mut w_fold = w_start.clone();
            if self.settings.initial_weights == InitialWeights::FromProblems {
                for (j, w) in w_fold.iter_mut().enumerate() {
                    *w *= fold_scale[j % nf] / scale[j % nf];
                }
                normalise(&mut w_fold, 1);
            }
            let mut fit = fit_on(
                train.0,
                train.1,
                1,
                solver,
                &fold_scale,
                names,
                set.velocity_weight,
                set.trial_iterations,
            );
            record.offset = solves;
            // from the initial weights, not from w1: w1 saw this fold
            let stages = self.stages(
                &mut fit,
                w_fold,
                target,
                path,
                set.path_iterations,
                None,
                record,
            );
            solves += fit.solves;
            let Ok((w1f, _, _, ends)) = stages else {
                continue;
            };
            let mut check = fit_on(
                held.0,
                held.1,
                1,
                solver,
                &fold_scale,
                names,
                set.velocity_weight,
                set.trial_iterations,
            );
            let candidates =
                std::iter::once((1, &w1f)).chain(ends.iter().map(|(_, w, _)| (target, w)));
            for (c, (n_w, w)) in candidates.enumerate() {
                check.n_windows = n_w;
                if let Some(p) = check.predict(w, None) {
                    for (k, &i) in held.2.iter().enumerate() {
                        scores[c][i] = weighted_merit(
                            check.demos[k],
                            &p.solutions[k].trajectory,
                            check.velocity_weight.of(&*check.problems[k]),
                        );
                    }
                }
            }
            solves += check.solves;
            // the fold's weights in the scales of every demonstration (the same raw weights up
            // to a common factor)
            for (sum, (_, w, _)) in weight_sums.iter_mut().zip(&ends) {
                let mut w =
                    DVector::from_fn(w.len(), |j, _| w[j] * scale[j % nf] / fold_scale[j % nf]);
                normalise(&mut w, target);
                sum.0 += w;
                sum.1 += 1;
            }
        }
        scored.sort_unstable();
        let scores: Vec<Vec<f64>> = scores
            .iter()
            .map(|s| scored.iter().map(|&i| s[i]).collect())
            .collect();
        let chosen = choose_by_folds(&scores, one_standard_error);
        // the mean out-of-fold merits as validation entries
        {
            let mut fit = fit_on(
                Vec::new(),
                Vec::new(),
                1,
                solver,
                scale,
                names,
                set.velocity_weight,
                set.trial_iterations,
            );
            record.offset = solves;
            let mut lowest = f64::INFINITY;
            for (c, s) in scores.iter().enumerate() {
                let mean = s.iter().sum::<f64>() / s.len().max(1) as f64;
                let lambda = if c == 0 { 0.0 } else { path[c - 1] };
                fit.n_windows = if c == 0 { 1 } else { target };
                record.push(&fit, mean, lambda, mean < lowest, IterationKind::Validation);
                lowest = lowest.min(mean);
            }
        }
        record.selection = false;
        record.offset = solves;
        let (schedule, stop, more) = match chosen.checked_sub(1) {
            None => (schedule_of(names, scale, &w1, 1), stop1, 0),
            Some(i) => {
                let lambda = path[i];
                let mut fit = fit_on(
                    demonstrations.iter().collect(),
                    problems.iter_mut().collect(),
                    target,
                    solver,
                    scale,
                    names,
                    set.velocity_weight,
                    set.trial_iterations,
                );
                let prior = self.shrinkage_prior(&w1, m1, target, lambda);
                let mut w = spread(&w1, target);
                let mut current = fixed;
                let (sum, n) = &weight_sums[i];
                if *n > 0 {
                    let mut hint = sum / *n as f64;
                    normalise(&mut hint, target);
                    if let Some(pred) = fit.predict(&hint, Some(&current.solutions)) {
                        // the fixed weights sit at the prior's reference: objective m1
                        if pred.merit + prior.value(&hint, nf) < m1 {
                            w = hint;
                            current = pred;
                        }
                    }
                }
                let (wf, _, stop) =
                    self.minimise(&mut fit, w, current, &prior, set.max_iterations, record);
                (fit.schedule(&wf), stop, fit.solves)
            }
        };
        Ok(IrlResult {
            schedule,
            initial_schedule: schedule_of(names, scale, &w_start, 1),
            history: std::mem::take(record.history),
            ocp_solves: solves + more,
            stop,
        })
    }

    /// The validation of [`Shrinkage::Validated`](super::Shrinkage::Validated): the stages on the demonstrations not in
    /// `held` along `path` (descending λ), each candidate's weights (and the fixed fit's,
    /// λ = ∞) predicting the `held` ones cold. Returns the chosen λ (None: the fixed fit), the
    /// fixed fit of the training part and the chosen λ's weights (None for the fixed fit).
    #[allow(clippy::too_many_arguments)]
    pub(super) fn validate(
        &self,
        demonstrations: &[Demonstration],
        problems: &mut [OcpProblem],
        solver: &dyn OcpSolver,
        held: &[usize],
        path: &[f64],
        target: usize,
        scale: &[f64],
        names: &[String],
        w_start: DVector<f64>,
        record: &mut Record,
    ) -> Result<Validation, IrlError> {
        let mut train_demos = Vec::new();
        let mut held_demos = Vec::new();
        let mut train_problems = Vec::new();
        let mut held_problems = Vec::new();
        for (i, (d, p)) in demonstrations.iter().zip(problems.iter_mut()).enumerate() {
            if held.contains(&i) {
                held_demos.push(d);
                held_problems.push(p);
            } else {
                train_demos.push(d);
                train_problems.push(p);
            }
        }
        let mut fit = Fit {
            demos: train_demos,
            problems: train_problems,
            solver,
            scale: scale.to_vec(),
            n_windows: 1,
            names: names.to_vec(),
            solves: 0,
            velocity_weight: self.settings.velocity_weight,
            start_dampings: Default::default(),
            trial_iterations: self.settings.trial_iterations,
            end_dampings: Vec::new(),
        };
        let (w1, _, _, ends) = self.stages(
            &mut fit,
            w_start,
            target,
            path,
            self.settings.path_iterations,
            None,
            record,
        )?;
        let mut check = Fit {
            demos: held_demos,
            problems: held_problems,
            solver,
            scale: scale.to_vec(),
            n_windows: 1,
            names: names.to_vec(),
            solves: 0,
            velocity_weight: self.settings.velocity_weight,
            start_dampings: Default::default(),
            trial_iterations: self.settings.trial_iterations,
            end_dampings: Vec::new(),
        };
        record.offset = fit.solves;
        let mut scores: Vec<(Option<f64>, f64)> = Vec::new();
        let candidates = std::iter::once((None, 1, &w1))
            .chain(ends.iter().map(|(l, w, _)| (Some(*l), target, w)));
        for (lambda, n_w, w) in candidates {
            check.n_windows = n_w;
            let m = check.predict(w, None).map_or(f64::INFINITY, |p| p.merit);
            let best = scores.iter().all(|(_, b)| m < *b);
            record.push(
                &check,
                m,
                lambda.unwrap_or(0.0),
                best,
                IterationKind::Validation,
            );
            scores.push((lambda, m));
        }
        let lowest = scores.iter().map(|s| s.1).fold(f64::INFINITY, f64::min);
        let chosen = scores
            .iter()
            .find(|(_, m)| *m <= lowest * (1.0 + VALIDATION_TIE))
            .and_then(|(l, _)| *l);
        let weights = chosen.and_then(|l| {
            ends.iter()
                .find(|(c, _, _)| *c == l)
                .map(|(_, w, _)| w.clone())
        });
        let mut dampings = vec![fit
            .end_dampings
            .first()
            .copied()
            .unwrap_or(self.settings.initial_damping)];
        if let Some(l) = chosen {
            if let Some(i) = ends.iter().position(|(c, _, _)| *c == l) {
                if let Some(&d) = fit.end_dampings.get(1 + i) {
                    dampings.push(d);
                }
            }
        }
        Ok(Validation {
            dampings,
            lambda: chosen,
            fixed: w1,
            chosen: weights,
        })
    }
}
