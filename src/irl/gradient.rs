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
    feature_scale, fit_basis, validation_folds, validation_split, weighted_merit, Demonstration,
    FitBasis,
};
use super::moirl::{InitialWeights, VALIDATION_TIE};
use super::{IrlAlgorithm, IrlIteration, IrlResult, IterationKind, StopReason};
use crate::cost::WeightSchedule;
use crate::error::IrlError;
use crate::ocp::sensitivity::{SensitivitySettings, SolutionSensitivity};
use crate::ocp::{OcpProblem, OcpSolution, OcpSolver, SolveStatus, Trajectory};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// How a time-varying gradient-IRL fit is regularised toward the fixed-weight fit (module
/// documentation).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Shrinkage {
    /// No prior: one stage at the problems' N_w from the initial weights.
    Off,
    /// The prior with this strength λ ≥ 0.
    Fixed(f64),
    /// λ chosen among these candidates (each ≥ 0; the fixed fit, λ = ∞, is always one) on
    /// held-out training demonstrations.
    Validated(Vec<f64>),
}

/// The velocity residuals' weight β (s²) of the gradient-IRL merit.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VelocityWeight {
    /// This β ≥ 0 for every demonstration (1: rad and rad/s added as they are; 0: positions
    /// only).
    Fixed(f64),
    /// `β_d = (c · T_d · dt)²` for demonstration d of duration `T_d · dt`: a velocity
    /// difference counts as the position difference it makes over the fraction `c` of the
    /// movement, whatever its speed and units (c = 0.3, the default: β ≈ 0.03–0.07 s² for
    /// reaches of 0.6–0.9 s). Velocities estimated from noisy angles are noisier, relative to their range,
    /// than the angles; with β = 1 they (≈ 5× the angles in rad/s) dominate the merit.
    Duration(f64),
}

impl VelocityWeight {
    /// β (s²) of a demonstration lasting `duration` s.
    pub fn beta(&self, duration: f64) -> f64 {
        match *self {
            VelocityWeight::Fixed(beta) => beta,
            VelocityWeight::Duration(c) => (c * duration).powi(2),
        }
    }

    /// β of the demonstration that `problem` predicts (`T · dt`).
    fn of(&self, problem: &OcpProblem) -> f64 {
        self.beta(problem.horizon as f64 * problem.dynamics.dt())
    }
}

/// Settings of [`GradientIrl`]. `Default` is the validated shrinkage; a settings or run file
/// that leaves a field out gets the value of [`GradientIrlSettings::unregularised`] (the
/// algorithm as it was before the prior), so older run files still mean what they ran.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default = "GradientIrlSettings::unregularised", deny_unknown_fields)]
pub struct GradientIrlSettings {
    /// Outer (Gauss–Newton) iterations at most, per stage. Default 30.
    pub max_iterations: usize,
    /// First damping μ (relative to the diagonal of G). Default 1e-3.
    pub initial_damping: f64,
    /// Factor on μ after a rejected trial. Default 10.
    pub damping_increase: f64,
    /// Factor on μ after an accepted step. Default 0.3.
    pub damping_decrease: f64,
    /// Trials (damping increases) per iteration. Default 8.
    pub max_step_trials: usize,
    /// Stop when `‖P g‖∞ · max(w̃) ≤ tolerance · objective` (P: projection on the free
    /// weights). Default 1e-4.
    pub gradient_tolerance: f64,
    /// Stop when an accepted step decreases the objective by less than this fraction (or
    /// than [`GradientIrlSettings::demonstration_tolerance`] / D when that is larger).
    /// Default 1e-5 (unregularised), 1e-4 (default).
    pub merit_tolerance: f64,
    /// `c` of the early stop (module documentation): a stage fitting D demonstrations also
    /// stops when an accepted step decreases the objective by less than the fraction `c / D`.
    /// Default 0 (unregularised: no early stop, also for a settings file without it), 0.1
    /// (default).
    pub demonstration_tolerance: f64,
    /// Stationarity tolerance of the fit's own predictions: they are solved by the solver's
    /// copy with its tolerance raised to at least this
    /// ([`OcpSolver::with_stationarity_tolerance_at_least`]; 0: by the solver as given). The
    /// sensitivities check their own stationarity measure against 1e-5
    /// ([`SensitivitySettings::stationarity_tolerance`]; a demonstration failing it is left
    /// out of that iteration's step), and the merit's differences between accepted trials are
    /// far above what the last digits move;
    /// from 1e-6 to 1e-8 took a quarter of the fits' warm DDP iterations (mean 10.7 → 7.9 on
    /// the realistic set) and 1–2 of a reference DOC's 7–11. The caller's predictions of the fitted weights (a study's RMSE) use its own
    /// solver. Default 1e-6 (default), 0 (unregularised, also for a settings file without it).
    pub prediction_tolerance: f64,
    /// Iterations at most of a warm-started prediction (a Levenberg–Marquardt trial, a hint
    /// tried as a start), by the solver's copy from
    /// [`OcpSolver::with_max_iterations_at_most`]; one that has not converged by then rejects
    /// the try, as a worse merit would (0: the solver's own limit). Default 50 (default), 0
    /// (unregularised, also for a settings file without it).
    pub trial_iterations: usize,
    /// Strength ρ of the plain smoothness prior across windows (scaled units). Default 0.
    pub smoothness: f64,
    /// The weight `β` (s²) of the velocity residuals in the merit, `M = (1/D) Σ_d (1/T_d)
    /// Σ_k (‖q*_k − q_k‖² + β ‖v*_k − v_k‖²)` ([`VelocityWeight`]). A settings file without it:
    /// β = 1 (positions and velocities alike, as MO-IRL and bilevel).
    pub velocity_weight: VelocityWeight,
    /// Where the first weights come from (default: equal contributions, as MO-IRL).
    pub initial_weights: InitialWeights,
    /// Settings of the sensitivities of every prediction.
    pub sensitivity: SensitivitySettings,
    /// The prior toward the fixed fit (default: validated among λ ∈ {1, 0.1, 0.01}).
    pub shrinkage: Shrinkage,
    /// Correlation length ℓ of the prior's smoothness term, in normalised time (default 0.1).
    pub length_scale: f64,
    /// Iterations at most of each candidate λ of the validation path (default 8).
    pub path_iterations: usize,
    /// Share of the demonstrations held out to choose λ (default 0.25; at least one).
    pub validation_fraction: f64,
    /// Seed of the held-out choice (default 1).
    pub validation_seed: u64,
    /// How [`Shrinkage::Validated`] scores a candidate λ (default: held out).
    pub selection: Selection,
}

/// How [`Shrinkage::Validated`] scores the candidate λ (module documentation).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Selection {
    /// Fit stages 1–2 on all but a seeded share of the demonstrations
    /// ([`GradientIrlSettings::validation_fraction`], [`GradientIrlSettings::validation_seed`]),
    /// predict that share cold, then refit on all.
    #[default]
    HeldOut,
    /// Fit on every demonstration along the path and score each candidate by its approximate
    /// leave-one-demonstration-out merit (one Newton step of the fit without demonstration d
    /// from the fit with it; no extra solve).
    ApproximateLeaveOneOut,
    /// K-fold cross-validation: the fixed fit on every demonstration, then for each of the
    /// folds of [`super::validation_folds`] (`folds`, [`GradientIrlSettings::validation_seed`])
    /// stages 1–2 on the other demonstrations (the fixed stage from the fit's initial weights)
    /// and every candidate predicting the fold cold; each demonstration is so
    /// predicted once per candidate, by a fit that did not see it. The candidate with the lowest
    /// mean of these out-of-fold merits over the scored demonstrations (every one unless `min_held` stops early) wins (the strongest prior
    /// within [`super::moirl::VALIDATION_TIE`] of it), or, with `one_standard_error`, the
    /// strongest prior within one paired standard error of it; then stage 2 on every
    /// demonstration with that λ (module documentation).
    KFold {
        /// The number of folds K ≥ 2 (`min(K, D)` are used: K ≥ D is leave-one-out).
        folds: usize,
        /// Choose by the one-standard-error rule instead of the lowest mean (default false).
        #[serde(default)]
        one_standard_error: bool,
        /// Score the folds in order only until at least this many demonstrations have been
        /// held out (0, the default: every fold). With D large a few folds hold out enough;
        /// with D small every fold is scored.
        #[serde(default)]
        min_held: usize,
    },
}

impl Default for GradientIrlSettings {
    fn default() -> Self {
        Self::shrunk()
    }
}

impl GradientIrlSettings {
    /// One unregularised stage at the problems' N_w (the algorithm before the prior).
    pub fn unregularised() -> Self {
        Self {
            max_iterations: 30,
            initial_damping: 1e-3,
            damping_increase: 10.0,
            damping_decrease: 0.3,
            max_step_trials: 8,
            gradient_tolerance: 1e-4,
            merit_tolerance: 1e-5,
            demonstration_tolerance: 0.0,
            prediction_tolerance: 0.0,
            trial_iterations: 0,
            smoothness: 0.0,
            velocity_weight: VelocityWeight::Fixed(1.0),
            initial_weights: InitialWeights::EqualContribution,
            sensitivity: SensitivitySettings::default(),
            shrinkage: Shrinkage::Off,
            length_scale: 0.1,
            path_iterations: 8,
            validation_fraction: 0.25,
            validation_seed: 1,
            selection: Selection::HeldOut,
        }
    }

    /// Checks every setting's range: at least one iteration (and path iteration), damping
    /// μ > 0 growing by a factor > 1 and shrinking by one in (0, 1], finite non-negative
    /// tolerances, smoothness, length scale and λ (each candidate), a validation fraction in
    /// (0, 1), the sensitivity settings ([`SensitivitySettings::check`]). The error names the
    /// setting.
    pub fn check(&self) -> Result<(), IrlError> {
        let bad = |field: &str, reason: String| {
            Err(IrlError::Settings {
                algorithm: "gradient IRL".into(),
                field: field.into(),
                reason,
            })
        };
        let non_negative = |v: f64| v.is_finite() && v >= 0.0;
        if self.max_iterations == 0 {
            return bad("max_iterations", "at least 1".into());
        }
        if self.path_iterations == 0 {
            return bad("path_iterations", "at least 1".into());
        }
        if self.max_step_trials == 0 {
            return bad("max_step_trials", "at least 1".into());
        }
        if !(self.initial_damping.is_finite() && self.initial_damping > 0.0) {
            return bad(
                "initial_damping",
                format!("{} is not a finite μ > 0", self.initial_damping),
            );
        }
        if !(self.damping_increase.is_finite() && self.damping_increase > 1.0) {
            return bad(
                "damping_increase",
                format!("{} is not a finite factor > 1", self.damping_increase),
            );
        }
        if !(self.damping_decrease > 0.0 && self.damping_decrease <= 1.0) {
            return bad(
                "damping_decrease",
                format!("{} is not a factor in (0, 1]", self.damping_decrease),
            );
        }
        for (field, v) in [
            ("gradient_tolerance", self.gradient_tolerance),
            ("merit_tolerance", self.merit_tolerance),
            ("demonstration_tolerance", self.demonstration_tolerance),
            ("prediction_tolerance", self.prediction_tolerance),
            ("smoothness", self.smoothness),
            ("length_scale", self.length_scale),
        ] {
            if !non_negative(v) {
                return bad(field, format!("{v} is not finite and ≥ 0"));
            }
        }
        let (VelocityWeight::Fixed(v) | VelocityWeight::Duration(v)) = self.velocity_weight;
        if !non_negative(v) {
            return bad("velocity_weight", format!("{v} is not finite and ≥ 0"));
        }
        match &self.shrinkage {
            Shrinkage::Off => {}
            Shrinkage::Fixed(l) if !non_negative(*l) => {
                return bad("shrinkage", format!("λ = {l} is not finite and ≥ 0"));
            }
            Shrinkage::Fixed(_) => {}
            Shrinkage::Validated(candidates) => {
                if let Some(i) = candidates.iter().position(|l| !non_negative(*l)) {
                    return bad(
                        &format!("shrinkage[{i}]"),
                        format!("λ = {} is not finite and ≥ 0", candidates[i]),
                    );
                }
            }
        }
        if let Selection::KFold { folds, .. } = self.selection {
            if folds < 2 {
                return bad("selection", format!("{folds} folds: at least 2"));
            }
        }
        if !(self.validation_fraction > 0.0 && self.validation_fraction < 1.0) {
            return bad(
                "validation_fraction",
                format!("{} is not in (0, 1)", self.validation_fraction),
            );
        }
        if let Err((field, reason)) = self.sensitivity.check() {
            return bad(&format!("sensitivity.{field}"), reason);
        }
        Ok(())
    }

    /// The default: the fixed fit, then the time-varying fit shrunk toward it with λ chosen on
    /// held-out demonstrations among {1, 0.1, 0.01} (module documentation).
    pub fn shrunk() -> Self {
        Self {
            merit_tolerance: 1e-4,
            demonstration_tolerance: 0.1,
            prediction_tolerance: 1e-6,
            trial_iterations: 50,
            shrinkage: Shrinkage::Validated(vec![1.0, 0.1, 0.01]),
            velocity_weight: VelocityWeight::Duration(0.3),
            ..Self::unregularised()
        }
    }
}

/// The gradient IRL algorithm (module doc).
#[derive(Clone, Debug, Default)]
pub struct GradientIrl {
    /// Its settings.
    pub settings: GradientIrlSettings,
}

/// The predictions of one weight vector.
#[derive(Clone)]
struct Predictions {
    solutions: Vec<OcpSolution>,
    /// The data merit (without the prior).
    merit: f64,
}

/// A quadratic prior on the flattened scaled weights: `ridge (1/N_w) Σ_s ‖w̃_s − r_s‖²
/// + roughness N_w Σ_s ‖w̃_{s+1} − w̃_s‖² + ρ Σ_s ‖w̃_{s+1} − w̃_s‖²`.
#[derive(Clone)]
struct Prior {
    reference: Option<DVector<f64>>,
    ridge: f64,
    roughness: f64,
    smoothness: f64,
}

impl Prior {
    fn plain(smoothness: f64) -> Self {
        Self {
            reference: None,
            ridge: 0.0,
            roughness: 0.0,
            smoothness,
        }
    }

    /// The window count of `w` (N_w windows of `nf` features, at least 1).
    fn windows(w: &DVector<f64>, nf: usize) -> usize {
        (w.len() / nf.max(1)).max(1)
    }

    /// The value at `w` (N_w windows of `nf` features): the sums of [`Prior::terms`] without
    /// its gradient and Hessian (the same terms in the same order, so the same bits).
    fn value(&self, w: &DVector<f64>, nf: usize) -> f64 {
        let n = w.len();
        let n_w = Self::windows(w, nf);
        let mut value = 0.0;
        if let Some(r) = self.reference.as_ref().filter(|_| self.ridge > 0.0) {
            let c = self.ridge / n_w as f64;
            for j in 0..n {
                let d = w[j] - r[j];
                value += c * d * d;
            }
        }
        let c = self.roughness * n_w as f64 + self.smoothness;
        if c > 0.0 {
            for s in 0..n_w - 1 {
                for i in 0..nf {
                    let d = w[(s + 1) * nf + i] - w[s * nf + i];
                    value += c * d * d;
                }
            }
        }
        value
    }

    /// Value, gradient and Hessian at `w` (N_w windows of `nf` features).
    fn terms(&self, w: &DVector<f64>, nf: usize) -> (f64, DVector<f64>, DMatrix<f64>) {
        let n = w.len();
        let n_w = Self::windows(w, nf);
        let mut g = DVector::zeros(n);
        let mut h = DMatrix::zeros(n, n);
        if let Some(r) = self.reference.as_ref().filter(|_| self.ridge > 0.0) {
            let c = self.ridge / n_w as f64;
            for j in 0..n {
                let d = w[j] - r[j];
                g[j] += 2.0 * c * d;
                h[(j, j)] += 2.0 * c;
            }
        }
        let c = self.roughness * n_w as f64 + self.smoothness;
        if c > 0.0 {
            for s in 0..n_w - 1 {
                for i in 0..nf {
                    let (a, b) = (s * nf + i, (s + 1) * nf + i);
                    let d = w[b] - w[a];
                    g[b] += 2.0 * c * d;
                    g[a] -= 2.0 * c * d;
                    h[(a, a)] += 2.0 * c;
                    h[(b, b)] += 2.0 * c;
                    h[(a, b)] -= 2.0 * c;
                    h[(b, a)] -= 2.0 * c;
                }
            }
        }
        (self.value(w, nf), g, h)
    }
}

struct Fit<'a> {
    demos: Vec<&'a Demonstration>,
    problems: Vec<&'a mut OcpProblem>,
    solver: &'a dyn OcpSolver,
    /// [`GradientIrlSettings::trial_iterations`]: the iteration cap of warm-started
    /// predictions (0: none).
    trial_iterations: usize,
    scale: Vec<f64>,
    n_windows: usize,
    names: Vec<String>,
    solves: usize,
    /// [`GradientIrlSettings::velocity_weight`].
    velocity_weight: VelocityWeight,
    /// The damping μ each next [`GradientIrl::minimise`] starts from, front first
    /// ([`GradientIrlSettings::initial_damping`] once empty): the final fit's stages start
    /// where the held-out validation's ended.
    start_dampings: std::collections::VecDeque<f64>,
    /// The damping μ each [`GradientIrl::minimise`] of this fit ended with (the one its next
    /// iteration would have tried first), in order.
    end_dampings: Vec<f64>,
}

/// The schedule of scaled weights `w̃` (window-major, `n_windows` × `scale.len()`): raw
/// weights `W_si = w̃_si / c_i`.
fn schedule_of(
    names: &[String],
    scale: &[f64],
    w: &DVector<f64>,
    n_windows: usize,
) -> WeightSchedule {
    let nf = scale.len();
    WeightSchedule {
        features: names.to_vec(),
        windows: (0..n_windows)
            .map(|s| (0..nf).map(|i| w[s * nf + i] / scale[i]).collect())
            .collect(),
    }
}

impl Fit<'_> {
    fn schedule(&self, w: &DVector<f64>) -> WeightSchedule {
        schedule_of(&self.names, &self.scale, w, self.n_windows)
    }

    /// Every demonstration's prediction under `w` (warm-started from `warm`, else cold), the
    /// demonstrations solved in parallel (rayon; the result does not depend on the thread
    /// count); None if a solve does not converge.
    ///
    /// A solve that does not converge decides the outcome, so the demonstrations after the
    /// first one that fails (in demonstration order) are not solved once that failure is
    /// known: those before it always are, so the first failure found is the same on any
    /// number of threads. [`Fit::solves`] counts the solves up to and including that first
    /// failure (all D when none fails) — what one thread runs; on more threads a few later
    /// ones may have started before the failure was known and are not counted.
    fn predict(&mut self, w: &DVector<f64>, warm: Option<&[OcpSolution]>) -> Option<Predictions> {
        use rayon::prelude::*;
        let schedule = self.schedule(w);
        // a warm-started prediction is a try whose failure the caller handles: capped
        let capped = match warm {
            Some(_) if self.trial_iterations > 0 => self
                .solver
                .with_max_iterations_at_most(self.trial_iterations),
            _ => None,
        };
        let solver: &dyn OcpSolver = capped.as_deref().unwrap_or(self.solver);
        let velocity_weight = self.velocity_weight;
        // the lowest index of a demonstration whose solve failed (usize::MAX: none so far)
        let first_failure = std::sync::atomic::AtomicUsize::new(usize::MAX);
        let solved: Vec<Option<(OcpSolution, f64)>> = self
            .problems
            .par_iter_mut()
            .zip(self.demos.par_iter())
            .enumerate()
            .map(|(d, (problem, demo))| {
                problem.weights = schedule.clone();
                if d > first_failure.load(std::sync::atomic::Ordering::Relaxed) {
                    return None; // an earlier demonstration's failure decides the outcome
                }
                let start: Option<&Trajectory> = warm.map(|w| &w[d].trajectory);
                let solution = solver.solve(problem, start, &mut |_| {});
                let converged = (solution.status == SolveStatus::Converged).then(|| {
                    let m = weighted_merit(demo, &solution.trajectory, velocity_weight.of(problem));
                    (solution, m)
                });
                if converged.is_none() {
                    first_failure.fetch_min(d, std::sync::atomic::Ordering::Relaxed);
                }
                converged
            })
            .collect();
        let first_failure = first_failure.into_inner();
        if first_failure != usize::MAX {
            self.solves += first_failure + 1;
            return None;
        }
        self.solves += solved.len();
        let mut solutions = Vec::with_capacity(solved.len());
        let mut total = 0.0;
        for s in solved {
            let (solution, m) = s?;
            total += m;
            solutions.push(solution);
        }
        Some(Predictions {
            solutions,
            merit: total / self.demos.len() as f64,
        })
    }

    /// Gradient and Gauss–Newton matrix of the data merit in w̃ at the predictions (the
    /// problems' weights are those of the predictions), the demonstrations' terms computed in
    /// parallel and summed in order. Demonstrations whose sensitivities cannot be computed are
    /// left out (counted in the second value).
    fn derivatives(
        &self,
        pred: &Predictions,
        settings: &SensitivitySettings,
    ) -> (DVector<f64>, DMatrix<f64>, usize) {
        use rayon::prelude::*;
        let n = self.n_windows * self.scale.len();
        let terms: Vec<Option<(DVector<f64>, DMatrix<f64>)>> = self
            .residuals(pred, settings)
            .into_par_iter()
            .map(|t| t.map(|(r, jac)| doubled_normal_equations(&r, &jac)))
            .collect();
        let mut g = DVector::zeros(n);
        let mut gn = DMatrix::zeros(n, n);
        let mut skipped = 0;
        for t in terms {
            match t {
                Some((gd, gnd)) => {
                    g += gd;
                    gn += gnd;
                }
                None => skipped += 1,
            }
        }
        (g, gn, skipped)
    }

    /// Per demonstration d, its weighted residual `r_d = S_d (x*_d − x_d)/√(D T_d)` (flattened
    /// over knots and (q, v); `S_d`: 1 on the positions, √β_d on the velocities) and its Jacobian `J_d = ∂r_d/∂w̃` at the predictions (the problems'
    /// weights are those of the predictions); None where the sensitivities cannot be computed.
    /// Computed in parallel over the demonstrations.
    fn residuals(
        &self,
        pred: &Predictions,
        settings: &SensitivitySettings,
    ) -> Vec<Option<(DVector<f64>, DMatrix<f64>)>> {
        use rayon::prelude::*;
        let nf = self.scale.len();
        let n = self.n_windows * nf;
        let dcount = self.demos.len() as f64;
        pred.solutions
            .par_iter()
            .enumerate()
            .map(|(d, sol)| {
                let problem = &*self.problems[d];
                let sens = SolutionSensitivity::new(problem, sol, settings).ok()?;
                let demo = self.demos[d];
                let nqv = demo.states[0].len();
                let weight = 1.0 / (dcount * demo.horizon().max(1) as f64).sqrt();
                // the rows of (q, v): 1 for the positions, √β for the velocities
                let beta = self.velocity_weight.of(problem);
                let (q_weight, v_weight) = (weight, weight * beta.sqrt());
                let row_weight = move |i: usize| if i < nqv / 2 { q_weight } else { v_weight };
                // r (flattened over knots and (q, v)) and its Jacobian in w̃
                let r: Vec<f64> = sol
                    .trajectory
                    .xs
                    .iter()
                    .zip(&demo.states)
                    .flat_map(|(x, xd)| (0..nqv).map(move |i| row_weight(i) * (x[i] - xd[i])))
                    .collect();
                // ∂x/∂w̃ = ∂x/∂W / c
                let mut jac = sens.weight_state_tangents(nqv).ok()?;
                debug_assert_eq!((jac.nrows(), jac.ncols()), (r.len(), n));
                for (col, mut column) in jac.column_iter_mut().enumerate() {
                    column *= weight / self.scale[col % nf];
                }
                if beta != 1.0 {
                    let root = beta.sqrt();
                    for (row, mut line) in jac.row_iter_mut().enumerate() {
                        if row % nqv >= nqv / 2 {
                            line *= root;
                        }
                    }
                }
                Some((DVector::from_vec(r), jac))
            })
            .collect()
    }

    /// Sets every problem's weights to those of `w`.
    fn set_weights(&mut self, w: &DVector<f64>) {
        let schedule = self.schedule(w);
        for p in self.problems.iter_mut() {
            p.weights = schedule.clone();
        }
    }
}

/// Column blocks of [`doubled_normal_equations`]'s Gram matrix.
const GRAM_BLOCKS: usize = 4;

/// `(2Jᵀr, 2JᵀJ)`, the gradient and Gauss–Newton matrix of `‖r‖²` for the residual `r` and
/// its Jacobian `J` (rows × n). `2JᵀJ` is symmetric, so its upper block triangle is computed —
/// [`GRAM_BLOCKS`] column blocks, block b's columns against the columns up to its end — and
/// mirrored: about 5/8 of the full product's work. Doubling is exact and an entry and its
/// mirror are the same products (`(2a)·b = (2b)·a`), and each block runs through the same
/// matrix-multiply kernel as the full product (nalgebra hands both to `matrixmultiply` when
/// every dimension exceeds 5; blocks only then), whose every entry is the same sequence of
/// operations over the rows of `J` wherever it lies: so the bits of `2·(Jᵀr)` and `2·(JᵀJ)`
/// computed whole.
fn doubled_normal_equations(r: &DVector<f64>, jac: &DMatrix<f64>) -> (DVector<f64>, DMatrix<f64>) {
    let mut jt = jac.transpose();
    jt *= 2.0;
    let g = &jt * r;
    let n = jac.ncols();
    let width = n.div_ceil(GRAM_BLOCKS);
    if !gram_in_blocks(jac.nrows(), n) {
        let h = &jt * jac;
        return (g, h);
    }
    let mut h = DMatrix::zeros(n, n);
    for c0 in (0..n).step_by(width) {
        let c1 = (c0 + width).min(n);
        // rows 0…c1 of the columns c0…c1 (the diagonal block whole), and their mirror left of
        // the diagonal block
        let block = jt.rows(0, c1) * jac.columns(c0, c1 - c0);
        h.view_mut((0, c0), (c1, c1 - c0)).copy_from(&block);
        h.view_mut((c0, 0), (c1 - c0, c0))
            .copy_from(&block.rows(0, c0).transpose());
    }
    (g, h)
}

/// Whether [`doubled_normal_equations`] splits the Gram matrix of a `rows × n` Jacobian into
/// column blocks: only when every product dimension exceeds 5 (below that nalgebra runs its own
/// loops, not matrixmultiply, so blocks would not keep the bits); the last block is the
/// narrowest.
fn gram_in_blocks(rows: usize, n: usize) -> bool {
    const SMALL: usize = 5;
    let width = n.div_ceil(GRAM_BLOCKS);
    rows > SMALL && width > SMALL && n - (n - 1) / width * width > SMALL
}

/// Rescales `w` to `Σ w = n_windows` (the DOC is invariant to a common factor).
fn normalise(w: &mut DVector<f64>, n_windows: usize) {
    let total = w.sum();
    if total > 0.0 {
        *w *= n_windows as f64 / total;
    }
}

/// The fixed (one-window) weights `w1` repeated in `n_windows` windows: the same schedule.
fn spread(w1: &DVector<f64>, n_windows: usize) -> DVector<f64> {
    let nf = w1.len();
    DVector::from_fn(n_windows * nf, |j, _| w1[j % nf])
}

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
fn approximate_loo(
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

/// One candidate λ of [`GradientIrl::fit_by_loo`]'s path: its weights, their predictions,
/// why its fit stopped and its leave-one-out scores.
struct PathEnd {
    lambda: f64,
    weights: DVector<f64>,
    predictions: Predictions,
    stop: StopReason,
    loo: Option<LeaveOneOut>,
}

/// What [`approximate_loo`] found: per demonstration d, its predicted merit term
/// `‖r_d + J_d δ_d‖²` by the fit without it, and that fit's weight change `δ_d`.
struct LeaveOneOut {
    scores: Vec<f64>,
    shifts: Vec<DVector<f64>>,
}

impl LeaveOneOut {
    /// The leave-one-out merit: `Σ_d ‖r_d + J_d δ_d‖²`.
    fn total(&self) -> f64 {
        self.scores.iter().sum()
    }
}

/// The paired standard error of the difference of two candidates' leave-one-out totals
/// (`√D · sd_d(a_d − b_d)`) and that difference `Σ a − Σ b`.
fn paired_difference(a: &[f64], b: &[f64]) -> (f64, f64) {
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
fn clearly_worse(candidates: &[Option<&[f64]>]) -> bool {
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
fn one_standard_error(candidates: &[Option<&[f64]>]) -> Option<usize> {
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
fn choose_by_folds(scores: &[Vec<f64>], one_standard_error_rule: bool) -> usize {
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

/// What [`GradientIrl::validate`] found.
struct Validation {
    /// The damping μ the validation's fixed stage ended with, then the chosen λ's (none for
    /// the fixed fit).
    dampings: Vec<f64>,
    /// The chosen λ (None: the fixed fit).
    lambda: Option<f64>,
    /// The fixed fit of the training part.
    fixed: DVector<f64>,
    /// The chosen λ's weights (None for the fixed fit).
    chosen: Option<DVector<f64>>,
}

/// Where the history entries of a stage go and how they are marked.
struct Record<'h, 'o> {
    start: Instant,
    history: &'h mut Vec<IrlIteration>,
    observer: &'o mut dyn FnMut(&IrlIteration),
    /// Solves of earlier fits of the same call (a validation fit's), added to the entries'.
    offset: usize,
    selection: bool,
}

impl Record<'_, '_> {
    fn push(&mut self, fit: &Fit, merit: f64, step: f64, accepted: bool, kind: IterationKind) {
        self.push_step(fit, merit, step, accepted, kind, 0);
    }

    /// [`Record::push`] of an entry whose step left out `sensitivity_failures` demonstrations.
    fn push_step(
        &mut self,
        fit: &Fit,
        merit: f64,
        step: f64,
        accepted: bool,
        kind: IterationKind,
        sensitivity_failures: usize,
    ) {
        let entry = IrlIteration {
            merit,
            step,
            accepted,
            ocp_solves: self.offset + fit.solves,
            time_s: self.start.elapsed().as_secs_f64(),
            n_windows: fit.n_windows,
            kind,
            selection: self.selection,
            sensitivity_failures,
        };
        (self.observer)(&entry);
        self.history.push(entry);
    }
}

impl GradientIrl {
    /// Projected Levenberg–Marquardt on `merit + prior` from `w` (whose predictions are
    /// `current`), at most `max_iterations` iterations: the final weights, their predictions
    /// and why it stopped.
    fn minimise(
        &self,
        fit: &mut Fit,
        mut w: DVector<f64>,
        mut current: Predictions,
        prior: &Prior,
        max_iterations: usize,
        record: &mut Record,
    ) -> (DVector<f64>, Predictions, StopReason) {
        let set = &self.settings;
        let nf = fit.scale.len();
        let n = w.len();
        let n_windows = fit.n_windows;
        let objective = |pred: &Predictions, w: &DVector<f64>| pred.merit + prior.value(w, nf);
        let mut lambda = fit
            .start_dampings
            .pop_front()
            .unwrap_or(set.initial_damping);
        let mut stop = StopReason::MaxIterations;
        for _ in 0..max_iterations {
            // the problems hold the weights of `current` (the last accepted prediction)
            fit.set_weights(&w);
            let (mut g, mut gn, skipped) = fit.derivatives(&current, &set.sensitivity);
            if skipped == fit.demos.len() {
                // no demonstration's sensitivities: no step direction (a zero gradient here
                // is not stationarity)
                record.push_step(fit, current.merit, 0.0, false, IterationKind::Step, skipped);
                stop = StopReason::NoAcceptedStep;
                break;
            }
            let (_, gs, hs) = prior.terms(&w, nf);
            g += gs;
            gn += hs;
            let f0 = objective(&current, &w);
            // free weights: not at the bound with the gradient pushing below it
            let free: Vec<usize> = (0..n).filter(|&j| w[j] > 0.0 || g[j] < 0.0).collect();
            let projected = free.iter().fold(0.0f64, |m, &j| m.max(g[j].abs()));
            if projected * w.amax() <= set.gradient_tolerance * f0.max(f64::MIN_POSITIVE) {
                stop = StopReason::Stationary;
                break;
            }
            let mut accepted = None;
            let mut tried = 0.0;
            for _ in 0..set.max_step_trials {
                let m = free.len();
                let diag_scale = free.iter().fold(0.0f64, |s, &j| s.max(gn[(j, j)]));
                let mut a = DMatrix::zeros(m, m);
                let mut b = DVector::zeros(m);
                for (p, &i) in free.iter().enumerate() {
                    b[p] = -g[i];
                    for (q, &j) in free.iter().enumerate() {
                        a[(p, q)] = gn[(i, j)];
                    }
                    a[(p, p)] += lambda * (gn[(i, i)] + 1e-9 * diag_scale.max(1e-300));
                }
                let Some(delta) = a.cholesky().map(|c| c.solve(&b)) else {
                    lambda *= set.damping_increase;
                    continue;
                };
                let mut trial = w.clone();
                for (p, &i) in free.iter().enumerate() {
                    trial[i] = (trial[i] + delta[p]).max(0.0);
                }
                normalise(&mut trial, n_windows);
                tried = lambda;
                if let Some(pred) = fit.predict(&trial, Some(&current.solutions)) {
                    if objective(&pred, &trial) < f0 {
                        accepted = Some((trial, pred));
                        break;
                    }
                }
                lambda *= set.damping_increase;
            }
            let Some((trial, pred)) = accepted else {
                record.push_step(
                    fit,
                    current.merit,
                    tried,
                    false,
                    IterationKind::Step,
                    skipped,
                );
                stop = StopReason::NoAcceptedStep;
                break;
            };
            let f1 = objective(&pred, &trial);
            let decrease = (f0 - f1) / f0.max(f64::MIN_POSITIVE);
            w = trial;
            current = pred;
            record.push_step(
                fit,
                current.merit,
                lambda,
                true,
                IterationKind::Step,
                skipped,
            );
            lambda *= set.damping_decrease;
            let tolerance = set
                .merit_tolerance
                .max(set.demonstration_tolerance / fit.demos.len().max(1) as f64);
            if decrease < tolerance {
                stop = StopReason::MeritTolerance;
                break;
            }
        }
        fit.end_dampings.push(lambda);
        (w, current, stop)
    }

    /// A stage from `w0`: its cold prediction (recorded as the initial entry; an error when a
    /// solve does not converge) then [`GradientIrl::minimise`] on `merit + prior` at the fit's
    /// current N_w, at most `max_iterations` iterations.
    fn stage_from(
        &self,
        fit: &mut Fit,
        w0: DVector<f64>,
        prior: &Prior,
        max_iterations: usize,
        record: &mut Record,
    ) -> Result<(DVector<f64>, Predictions, StopReason), IrlError> {
        let Some(first) = fit.predict(&w0, None) else {
            return Err(IrlError::InitialPrediction {
                demo: fit.demos[0].id.clone(),
                status: "a prediction of the initial weights did not converge".into(),
            });
        };
        record.push(fit, first.merit, 0.0, true, IterationKind::Initial);
        Ok(self.minimise(fit, w0, first, prior, max_iterations, record))
    }

    /// The prior of strength λ toward the fixed weights `w1` (merit `m1`) in `n_windows`
    /// windows (module documentation).
    fn shrinkage_prior(&self, w1: &DVector<f64>, m1: f64, n_windows: usize, lambda: f64) -> Prior {
        let norm = w1.norm_squared().max(f64::MIN_POSITIVE);
        let ridge = lambda * m1 / norm;
        Prior {
            reference: Some(spread(w1, n_windows)),
            ridge,
            roughness: ridge * self.settings.length_scale.powi(2),
            smoothness: self.settings.smoothness,
        }
    }

    /// Stage 1 (fixed weights from `w1`) then, for each λ of `path` in turn (each from the
    /// previous one's weights), stage 2 at `target` windows, its first λ starting from `hint`
    /// instead of the fixed weights when that is lower in objective (one prediction). Returns
    /// the fixed weights with their merit and stop reason, and per λ the time-varying weights
    /// and stop reason.
    #[allow(clippy::type_complexity, clippy::too_many_arguments)]
    fn stages(
        &self,
        fit: &mut Fit,
        w1: DVector<f64>,
        target: usize,
        path: &[f64],
        path_iterations: usize,
        hint: Option<&DVector<f64>>,
        record: &mut Record,
    ) -> Result<
        (
            DVector<f64>,
            f64,
            StopReason,
            Vec<(f64, DVector<f64>, StopReason)>,
        ),
        IrlError,
    > {
        let set = &self.settings;
        fit.n_windows = 1;
        let (w1, fixed, stop1) =
            self.stage_from(fit, w1, &Prior::plain(0.0), set.max_iterations, record)?;
        let m1 = fixed.merit;
        let mut out = Vec::new();
        if target > 1 && !path.is_empty() {
            fit.n_windows = target;
            let mut w = spread(&w1, target);
            let mut current = fixed;
            if let (Some(h), Some(&first_lambda)) = (hint, path.first()) {
                let prior = self.shrinkage_prior(&w1, m1, target, first_lambda);
                let nf = fit.scale.len();
                if let Some(pred) = fit.predict(h, Some(&current.solutions)) {
                    // the fixed weights sit at the prior's reference: objective m1
                    if pred.merit + prior.value(h, nf) < m1 {
                        w = h.clone();
                        current = pred;
                    }
                }
            }
            for &lambda in path {
                let prior = self.shrinkage_prior(&w1, m1, target, lambda);
                let (wl, pred, stop) =
                    self.minimise(fit, w, current, &prior, path_iterations, record);
                out.push((lambda, wl.clone(), stop));
                w = wl;
                current = pred;
            }
        }
        Ok((w1, m1, stop1, out))
    }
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

impl GradientIrl {
    /// [`Shrinkage::Validated`] with [`Selection::ApproximateLeaveOneOut`]: the fixed fit on
    /// every demonstration from `w_start`, then the time-varying fits along `path` (descending
    /// λ, each from the previous one's weights, at most `path_iterations` each); every candidate
    /// — the fixed fit (λ = ∞) and each λ — is scored by [`approximate_loo`] (for a λ, with the
    /// prior's reference moved by the fixed fit's own leave-one-out shift; the path stops
    /// after a [`clearly_worse`] candidate), the [`one_standard_error`] rule chooses (λ = ∞
    /// first), and the chosen fit continues to convergence (at most `max_iterations` in all). The scores are recorded as
    /// [`IterationKind::Validation`] entries (selection entries: `step` is the λ, 0 for ∞).
    #[allow(clippy::too_many_arguments)]
    fn fit_by_loo(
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

    /// [`Shrinkage::Validated`] with [`Selection::KFold`]: the fixed fit on every demonstration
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
    fn fit_by_folds(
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

    /// The validation of [`Shrinkage::Validated`]: the stages on the demonstrations not in
    /// `held` along `path` (descending λ), each candidate's weights (and the fixed fit's,
    /// λ = ∞) predicting the `held` ones cold. Returns the chosen λ (None: the fixed fit), the
    /// fixed fit of the training part and the chosen λ's weights (None for the fixed fit).
    #[allow(clippy::too_many_arguments)]
    fn validate(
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::irl::demonstration::merit;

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
            .map(|e| {
                &a[e] * &truth + DVector::from_fn(rows, |i, _| 0.01 * ((i + 3 * e) as f64).cos())
            })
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
        fn with_max_iterations_at_most(
            &self,
            iterations: usize,
        ) -> Option<Box<dyn OcpSolver + '_>> {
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
}
