//! The settings of gradient IRL ([`super::GradientIrl`]): the stages' iteration limits and
//! tolerances, the merit's velocity weight, the prior toward the fixed fit and how its
//! strength is chosen (module documentation of [`super`]).

use crate::error::IrlError;
use crate::irl::moirl::InitialWeights;
use crate::ocp::sensitivity::SensitivitySettings;
use crate::ocp::OcpProblem;
use serde::{Deserialize, Serialize};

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
    pub(super) fn of(&self, problem: &OcpProblem) -> f64 {
        self.beta(problem.horizon as f64 * problem.dynamics.dt())
    }
}

/// Settings of [`GradientIrl`](super::GradientIrl). `Default` is the validated shrinkage; a settings or run file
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
    /// ([`OcpSolver::with_stationarity_tolerance_at_least`](crate::ocp::OcpSolver::with_stationarity_tolerance_at_least); 0: by the solver as given). The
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
    /// [`OcpSolver::with_max_iterations_at_most`](crate::ocp::OcpSolver::with_max_iterations_at_most); one that has not converged by then rejects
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
    /// folds of [`validation_folds`](crate::irl::validation_folds) (`folds`, [`GradientIrlSettings::validation_seed`])
    /// stages 1–2 on the other demonstrations (the fixed stage from the fit's initial weights)
    /// and every candidate predicting the fold cold; each demonstration is so
    /// predicted once per candidate, by a fit that did not see it. The candidate with the lowest
    /// mean of these out-of-fold merits over the scored demonstrations (every one unless `min_held` stops early) wins (the strongest prior
    /// within [`VALIDATION_TIE`](crate::irl::moirl::VALIDATION_TIE) of it), or, with `one_standard_error`, the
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
