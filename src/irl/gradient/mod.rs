//! Gradient IRL: the merit `M(w) = (1/D) Σ_d (1/T_d) Σ_k (‖q*_dk(w) − q_dk‖² + β_d ‖v*_dk(w) −
//! v_dk‖²)` minimised over the non-negative weight schedule with its exact derivatives, from
//! the solution sensitivities of every prediction ([`crate::ocp::sensitivity`]).
//!
//! **Velocity weight** ([`VelocityWeight`]). MO-IRL and bilevel add positions (rad) and
//! velocities (rad/s) as they are (β = 1); then the velocities, ≈ 5× the angles' numbers in a
//! reach and estimated from noisy angles, dominate the merit. The default weighs a velocity
//! difference as the position difference it makes over 0.3 of the movement,
//! `β_d = (0.3 T_d dt)²` (≈ 0.03–0.07 s² for 0.6–0.9 s reaches): on four realistic test sets
//! (three simulated, the devset) it took the sum of the twelve protocol rows' held-out RMSE
//! from 18.95° to 18.04° with `--rest` and from 18.87° to 18.36° with the free end (README,
//! "Choosing the learning algorithm").
//!
//! **Parametrisation.** Scaled weights `w̃ = W·c` (feature i multiplied by its mean demonstration
//! total `c_i`, as in [`super::moirl`]), flattened window-major, `w̃ ≥ 0`. The DOC is invariant to
//! a common factor of the weights, so `Σ w̃ = N_w` is held: every accepted point is rescaled to
//! it (which changes neither the predictions nor the merit).
//!
//! **Step.** With the residuals `r_d = S_d (x*_d − x_d)/√(D T_d)` (`S_d`: 1 on the positions,
//! √β_d on the velocities) and their Jacobians
//! `J_d = ∂r_d/∂w̃` (one forward sensitivity per weight; each costs a banded solve once the KKT
//! matrix of the prediction is factorised), the merit's gradient is `g = 2 Σ_d J_dᵀ r_d` and its
//! Gauss–Newton matrix `G = 2 Σ_d J_dᵀ J_d`. A projected Levenberg–Marquardt step on the free
//! weights (those not at 0 with `g > 0`) solves `(G + μ (diag G + ε I)) δ = −g`, projects
//! `w̃ + δ` on `w̃ ≥ 0`, and is accepted when the objective (merit + prior, re-predicted,
//! warm-started) decreases; μ shrinks by [`GradientIrlSettings::damping_decrease`] after an
//! accepted step and grows by [`GradientIrlSettings::damping_increase`] after a rejected one.
//! Priors are quadratic: their exact gradient and Hessian join `g` and `G`.
//!
//! **Stopping** (each stage). The projected gradient relative to the objective below
//! [`GradientIrlSettings::gradient_tolerance`], a relative decrease below
//! [`GradientIrlSettings::merit_tolerance`] or below `c / D` for a stage fitting D
//! demonstrations ([`GradientIrlSettings::demonstration_tolerance`] c), no acceptable step
//! after [`GradientIrlSettings::max_step_trials`] damping increases, or the iteration limit.
//!
//! **Early stop** (the default, c = 0.1). A fit's last steps lower the training merit by
//! fractions of a percent, of the order of what fitting the noise of a few demonstrations
//! gains (the gap between a least-squares fit's training and held-out merit falls as 1/D):
//! the default stops a stage of D demonstrations once a step gains less than 0.1/D of the
//! objective (SDPD's final fit of three demonstrations 3.3 %, SDPI's of five 2 %, SIPI's of
//! twenty 0.5 %), instead of 1e-4 of it. On the learning benchmark's six realistic test sets
//! (`--rest`, eighteen protocol rows) it took the held-out sum from 26.94° to 26.69° in
//! 1.8–2.4× fewer OCP solves per fit (per-protocol means; README, "Choosing the learning
//! algorithm").
//!
//! **Prediction tolerance** (the default, 1e-6). Every prediction of a fit is solved to a
//! stationarity of at least [`GradientIrlSettings::prediction_tolerance`] (the solver's copy
//! from [`OcpSolver::with_stationarity_tolerance_at_least`]) instead of the solver's 1e-8: the
//! sensitivities check their own stationarity measure against 1e-5, and DDP's Gauss–Newton iterations spend their last 2–3 iterations
//! (and the stall that switches to exact Hessians) on those digits. The caller's predictions
//! of the fitted weights (a study's RMSE tables) keep the solver as it is.
//!
//! **Trial cap** (the default, 50 iterations). A warm-started prediction — a
//! Levenberg–Marquardt trial, a hint tried as a start — is solved with at most
//! [`GradientIrlSettings::trial_iterations`] iterations (the solver's copy from
//! [`OcpSolver::with_max_iterations_at_most`]); one that has not converged by then rejects the
//! try, as a worse objective would, and the damping grows. On the demo's data 3 % of the warm
//! solves ran for 50–500 iterations at the weights of a too long step (cold solves there are as
//! slow), holding 40 % of all DDP iterations; the cold predictions keep the solver's limit.
//!
//! **A failed prediction set stops.** One unconverged solve rejects a whole set of
//! predictions (a trial, a hint, a held-out scoring), so the demonstrations after the first
//! one that fails, in demonstration order, are not solved once it is known to have failed;
//! those before it always are, so which failure decides, and the solves counted (up to and
//! including it), are the same on any number of threads. The fits are the same bits as when
//! every demonstration was solved.
//!
//! # Shrinkage toward the fixed-weight fit (the default, [`Shrinkage::Validated`])
//! On recorded data — noise, drift, another arm than the model — an unregularised
//! time-varying fit of N_w·N_Φ weights to a few demonstrations fits the noise (in-sample RMSE
//! near the noise floor, held-out RMSE well above it), and most directions of the weights are
//! not identifiable from joint angles. The default therefore fits in two stages:
//! 1. **Fixed weights** (N_w = 1) from equal contributions (`w̃ = 1/N_Φ`): the exact-gradient
//!    bilevel fit, reference `r` (scaled, `Σ_i r_i = 1`).
//! 2. **Time-varying weights** at the problems' N_w, from `r` in every window, with the prior
//!    `P(w̃) = κ [ (1/N_w) Σ_s ‖w̃_s − r‖² + ℓ² N_w Σ_s ‖w̃_{s+1} − w̃_s‖² ]`,
//!    the discretisation of `κ ∫₀¹ (‖w̃(t) − r‖² + ℓ² ‖w̃'(t)‖²) dt` over normalised time
//!    (so it means the same for any N_w): shrinkage toward the fixed fit plus a smoothness
//!    term with correlation length ℓ = [`GradientIrlSettings::length_scale`]. Its strength is
//!    `κ = λ · M(r) / Σ_i r_i²`: with λ = 1, doubling every weight of every window costs as
//!    much as the whole merit of the fixed fit.
//!
//! λ is chosen among the candidates and λ = ∞ (the fixed fit itself) by how well each predicts
//! demonstrations it did not see ([`Shrinkage::Validated`]), in one of three ways
//! ([`Selection`]):
//! - **Held out** (the default, [`Selection::HeldOut`]): a seeded share of the demonstrations
//!   ([`super::validation_split`]) is held out, stages 1–2 run on the others along the
//!   candidates (largest λ first, each from the previous one's weights, at most
//!   [`GradientIrlSettings::path_iterations`] each: a regularisation path), every candidate
//!   predicts the held-out demonstrations cold (as the protocols predict a trial), the largest
//!   λ within [`super::moirl::VALIDATION_TIE`] of the lowest held-out merit wins, and both
//!   stages run again on every demonstration with that λ (λ = ∞: the fixed fit is the result,
//!   one window), the fixed stage from the validation's fixed weights and the time-varying one
//!   from the validation's weights of that λ when they are lower in objective than the fixed
//!   weights, each with the Levenberg–Marquardt damping μ its validation stage ended with
//!   (instead of [`GradientIrlSettings::initial_damping`]: the refit is the same problem with
//!   a quarter more demonstrations, and restarting at 1e-3 cost it 2–4 rejected trials of D
//!   predictions each).
//! - **Approximate leave-one-out** ([`Selection::ApproximateLeaveOneOut`]): stages 1–2 run once
//!   on every demonstration along the same path (cut after a candidate clearly worse than the
//!   best so far). At the fixed fit and at each candidate's weights, demonstration d's merit
//!   under the fit *without* d is predicted by one constrained Gauss–Newton step of that fit
//!   from the fit with d (`δ_d = −H_{−d}⁻¹ ∇F_{−d}`, `Σ δ_d = 0`; exact for linear residuals,
//!   the approximate leave-one-out of Rad & Maleki 2020, and the fixed fit it shrinks toward
//!   moved by its own `δ_d`) — no solve beyond the fits. The **one-standard-error rule**
//!   (Breiman et al. 1984) picks the strongest prior whose leave-one-out merit is within one
//!   standard error (paired over demonstrations) of the lowest, or within
//!   [`super::moirl::VALIDATION_TIE`]; its fit continues to convergence. On the learning
//!   benchmark (`examples/bench_learning.rs`, realistic set and devset, both DOCs, 12
//!   protocol rows, before the early stop) it needs 2 % more to 23 % fewer OCP solves per fit than the held-out
//!   selection (median −13 %) for held-out RMSEs higher by 0.035° on average (up to 0.12°;
//!   higher in 8 rows, equal in 3, lower in 1), so it is not the default.
//! - **K-fold** ([`Selection::KFold`]): the single held-out share of a few demonstrations
//!   (SDPI's five: one) makes the held-out choice noisy; K-fold scores every demonstration.
//!   The fixed fit on every demonstration first (its entries are the fit's, not selection
//!   entries); then for each of the `min(K, D)` folds of [`super::validation_folds`] (seeded by
//!   [`GradientIrlSettings::validation_seed`]) stages 1–2 run on the other demonstrations
//!   along the path as in the held-out selection — the fixed stage from the same initial
//!   weights as the fit of every demonstration (not from that fit, which saw the fold: a fit
//!   started at it can stop there on the relative tolerances), each λ from the previous one's
//!   fold weights, so never from weights fitted to the fold's own demonstrations — and every
//!   candidate predicts the fold cold; the fold's feature scales `c_i` are its training
//!   demonstrations' ([`super::demonstration::feature_scale`]), so nothing of a fold's fit
//!   depends on the demonstrations it holds out. Each demonstration d so gets
//!   one out-of-fold merit `m_{c,d}` per candidate c; the candidate with the lowest mean
//!   `(1/D) Σ_d m_{c,d}` (over the scored demonstrations) wins (the strongest prior within [`super::moirl::VALIDATION_TIE`] of
//!   it), or with `one_standard_error` the strongest within one paired standard error of it
//!   (as above). With `min_held` > 0 the folds are scored in order only until that many
//!   demonstrations were held out, and the means are over those (SIPI's 20 demonstrations
//!   in folds of 4 with `min_held` 5: two folds; SDPD's 3 and SDPI's 5: every fold). Stage 2
//!   then runs on every demonstration with that λ (at most
//!   [`GradientIrlSettings::max_iterations`]) from the fixed fit, or from the mean of the
//!   folds' weights of that λ when that is lower in objective. About as many solves as the
//!   held-out selection times the number of folds scored. On the learning benchmark (5
//!   folds, `min_held` 5; 12 protocol rows; before the early stop) it lowers the held-out RMSE on the realistic set
//!   (SDPI 0.75° → 0.68°) but not on the development set (sum of its six rows 9.21° against
//!   9.09°) in 1.6–4.0× the solves, so it is not the default (README, "Choosing the learning
//!   algorithm").
//!
//! With one demonstration no demonstration can be left out and the largest candidate is used.
//! [`Shrinkage::Fixed`] sets λ; [`Shrinkage::Off`] is the single unregularised stage at the
//! problems' N_w (the algorithm before this prior existed).
//!
//! The optional [`GradientIrlSettings::smoothness`] ρ adds `ρ Σ_s ‖w̃_{s+1} − w̃_s‖²` in every
//! variant. With one window (N_w = 1) and `VelocityWeight::Fixed(1.0)` (bilevel's merit) this
//! is an exact-gradient bilevel baseline.

use super::demonstration::{
    fit_basis, validation_folds, validation_split, Demonstration, FitBasis,
};
use super::moirl::InitialWeights;
use super::{IrlAlgorithm, IrlIteration, IrlResult};
use crate::error::IrlError;
use crate::ocp::{OcpProblem, OcpSolver};
use nalgebra::DVector;
use std::time::Instant;

mod fit;
mod minimise;
mod prior;
mod selection;
mod settings;
#[cfg(test)]
mod tests;

use fit::{normalise, schedule_of, Fit};
use minimise::Record;
use prior::Prior;
use selection::Validation;
pub use settings::{GradientIrlSettings, Selection, Shrinkage, VelocityWeight};

/// The gradient IRL algorithm (module doc).
#[derive(Clone, Debug, Default)]
pub struct GradientIrl {
    /// Its settings.
    pub settings: GradientIrlSettings,
}

impl IrlAlgorithm for GradientIrl {
    fn name(&self) -> &str {
        "gradient"
    }

    fn fit(
        &self,
        demonstrations: &[Demonstration],
        problems: &mut [OcpProblem],
        solver: &dyn OcpSolver,
        observer: &mut dyn FnMut(&IrlIteration),
    ) -> Result<IrlResult, IrlError> {
        let start = Instant::now();
        let set = &self.settings;
        set.check()?;
        let loosened = if set.prediction_tolerance > 0.0 {
            solver.with_stationarity_tolerance_at_least(set.prediction_tolerance)
        } else {
            None
        };
        let solver: &dyn OcpSolver = loosened.as_deref().unwrap_or(solver);
        let FitBasis {
            names,
            n_windows: target,
            scale,
            demo_totals,
        } = fit_basis(demonstrations, problems)?;
        let nf = names.len();
        let mut history = Vec::new();
        let initial_raw = problems[0].weights.clone();
        let initial = |n_w: usize| {
            let mut w = match set.initial_weights {
                InitialWeights::EqualContribution => DVector::from_element(n_w * nf, 1.0),
                InitialWeights::FromProblems => {
                    let rows = crate::cost::resample_windows(&initial_raw.windows, n_w);
                    DVector::from_fn(n_w * nf, |j, _| rows[j / nf][j % nf] * scale[j % nf])
                }
            };
            normalise(&mut w, n_w);
            w
        };
        let schedule_of = |w: &DVector<f64>, n_w: usize| schedule_of(&names, &scale, w, n_w);

        // the validation's fixed fit and chosen time-varying weights start the final fit
        let mut fixed_start = None;
        let mut hint = None;
        let mut carried: Vec<f64> = Vec::new();
        let lambda = match &set.shrinkage {
            Shrinkage::Off => {
                // one unregularised stage at the target N_w
                let w0 = initial(target);
                let mut fit = Fit {
                    demos: demonstrations.iter().collect(),
                    problems: problems.iter_mut().collect(),
                    solver,
                    scale: scale.clone(),
                    n_windows: target,
                    names: names.clone(),
                    solves: 0,
                    velocity_weight: set.velocity_weight,
                    start_dampings: Default::default(),
                    trial_iterations: self.settings.trial_iterations,
                    end_dampings: Vec::new(),
                };
                let mut record = Record {
                    start,
                    history: &mut history,
                    observer: &mut *observer,
                    offset: 0,
                    selection: false,
                };
                let prior = Prior::plain(set.smoothness);
                let (w, _, stop) = self.stage_from(
                    &mut fit,
                    w0.clone(),
                    &prior,
                    set.max_iterations,
                    &mut record,
                )?;
                return Ok(IrlResult {
                    schedule: schedule_of(&w, target),
                    initial_schedule: schedule_of(&w0, target),
                    history,
                    ocp_solves: fit.solves,
                    stop,
                });
            }
            Shrinkage::Fixed(l) => Some(*l),
            Shrinkage::Validated(candidates) => {
                let mut path: Vec<f64> = candidates.clone();
                path.sort_by(|a, b| b.total_cmp(a));
                path.dedup();
                let held =
                    validation_split(demonstrations, set.validation_fraction, set.validation_seed);
                if target == 1 || path.is_empty() {
                    None
                } else if held.is_empty() {
                    Some(path[0])
                } else if let Selection::KFold {
                    folds,
                    one_standard_error,
                    min_held,
                } = set.selection
                {
                    return self.fit_by_folds(
                        demonstrations,
                        problems,
                        solver,
                        &validation_folds(demonstrations, folds, set.validation_seed),
                        &path,
                        target,
                        &scale,
                        &demo_totals,
                        &names,
                        initial(1),
                        one_standard_error,
                        min_held,
                        &mut Record {
                            start,
                            history: &mut history,
                            observer: &mut *observer,
                            offset: 0,
                            selection: false,
                        },
                    );
                } else if set.selection == Selection::ApproximateLeaveOneOut {
                    return self.fit_by_loo(
                        demonstrations,
                        problems,
                        solver,
                        &path,
                        target,
                        &scale,
                        &names,
                        initial(1),
                        &mut Record {
                            start,
                            history: &mut history,
                            observer: &mut *observer,
                            offset: 0,
                            selection: false,
                        },
                    );
                } else {
                    let Validation {
                        dampings,
                        lambda,
                        fixed: w1,
                        chosen,
                    } = self.validate(
                        demonstrations,
                        problems,
                        solver,
                        &held,
                        &path,
                        target,
                        &scale,
                        &names,
                        initial(1),
                        &mut Record {
                            start,
                            history: &mut history,
                            observer: &mut *observer,
                            offset: 0,
                            selection: true,
                        },
                    )?;
                    fixed_start = Some(w1);
                    hint = chosen;
                    carried = dampings;
                    lambda
                }
            }
        };
        let offset = history.last().map_or(0, |h| h.ocp_solves);
        let mut fit = Fit {
            demos: demonstrations.iter().collect(),
            problems: problems.iter_mut().collect(),
            solver,
            scale: scale.clone(),
            n_windows: 1,
            names: names.clone(),
            solves: 0,
            velocity_weight: set.velocity_weight,
            start_dampings: carried.into_iter().collect(),
            trial_iterations: self.settings.trial_iterations,
            end_dampings: Vec::new(),
        };
        let mut record = Record {
            start,
            history: &mut history,
            observer,
            offset,
            selection: false,
        };
        let path: Vec<f64> = lambda.filter(|_| target > 1).into_iter().collect();
        let w_start = initial(1);
        let (w1, _, stop1, ends) = self.stages(
            &mut fit,
            fixed_start.unwrap_or_else(|| w_start.clone()),
            target,
            &path,
            set.max_iterations,
            hint.as_ref(),
            &mut record,
        )?;
        let (schedule, stop) = match ends.last() {
            Some((_, w, stop)) => (schedule_of(w, target), *stop),
            None => (schedule_of(&w1, 1), stop1),
        };
        Ok(IrlResult {
            schedule,
            initial_schedule: schedule_of(&w_start, 1),
            history,
            ocp_solves: offset + fit.solves,
            stop,
        })
    }
}
