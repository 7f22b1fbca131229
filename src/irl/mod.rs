//! Learning cost weights from demonstrations.
//!
//! An IRL algorithm looks for the [`WeightSchedule`] whose optimal trajectories (predicted by
//! an [`OcpSolver`] from each demonstration's own problem — start posture, target, subject
//! model, duration) best reproduce the demonstrations, measured by the merit
//! `(1/D) Σ_d (1/T_d) ‖x*_d − x_d‖²` over positions and velocities.

pub mod bilevel;
mod demonstration;
pub mod gradient;
pub mod moirl;
pub mod subproblem;

pub use bilevel::{Bilevel, BilevelObjective, BilevelSettings};
pub use demonstration::{
    fit_basis, merit, validation_folds, validation_split, Demonstration, FitBasis,
};
pub use gradient::{GradientIrl, GradientIrlSettings, Selection, Shrinkage, VelocityWeight};
pub use moirl::{
    Fallback, InitialWeights, MoIrl, MoIrlSettings, PartitionSamples, Refinement, WindowChoice,
};

use crate::cost::WeightSchedule;
use crate::error::IrlError;
use crate::ocp::{OcpProblem, OcpSolver};

/// One outer iteration of a fit.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct IrlIteration {
    /// Merit after the iteration (NaN when no prediction could be made; `null` in JSON).
    #[serde(with = "crate::output::non_finite_as_null")]
    pub merit: f64,
    /// Step length tried last (MO-IRL: α; gradient IRL: the Levenberg–Marquardt damping, and
    /// for a validation entry the candidate prior strength λ, 0 for the fixed fit). NaN when
    /// not finite (`null` in JSON).
    #[serde(with = "crate::output::non_finite_as_null")]
    pub step: f64,
    /// Whether the step was accepted.
    pub accepted: bool,
    /// Optimal-control solves so far.
    pub ocp_solves: usize,
    /// Wall time so far (s).
    pub time_s: f64,
    /// Number of weight windows of the iteration's weights (0 in files written before it was
    /// recorded).
    #[serde(default)]
    pub n_windows: usize,
    /// What the iteration did.
    #[serde(default)]
    pub kind: IterationKind,
    /// True for the iterations of a fit on part of the demonstrations made only to choose N_w
    /// (MO-IRL's [`moirl::WindowChoice::Validation`]; their merits are over that part, or, for
    /// [`IterationKind::Validation`], over the held-out demonstrations).
    #[serde(default)]
    pub selection: bool,
    /// Demonstrations left out of the iteration's step because their solution sensitivities
    /// could not be computed at its starting point (gradient IRL: a KKT matrix that is
    /// singular or a prediction not stationary enough; the trial predictions still score every
    /// demonstration). 0 for the other algorithms and in files written before it was
    /// recorded; not written when 0.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub sensitivity_failures: usize,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// What one recorded iteration of a fit did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IterationKind {
    /// The prediction of the starting weights (of a fit or of an MO-IRL stage).
    Initial,
    /// The algorithm's own step: an MO-IRL step (not accepted: a failed line search), a
    /// bilevel iteration.
    #[default]
    Step,
    /// MO-IRL's fallback step after a rejected MO-IRL step.
    Fallback,
    /// The merit on held-out demonstrations of one stage's weights (N_w selection).
    Validation,
}

/// The outcome of a fit: the learned schedule and the per-iteration history.
#[derive(Clone, Debug)]
pub struct IrlResult {
    /// The learned weights (multiplying the raw dt-summed features).
    pub schedule: WeightSchedule,
    /// The weights the fit started from.
    pub initial_schedule: WeightSchedule,
    /// One entry per outer iteration (the first: the initial prediction).
    pub history: Vec<IrlIteration>,
    /// Optimal-control solves in all.
    pub ocp_solves: usize,
    /// Why the fit stopped.
    pub stop: StopReason,
}

/// Why a fit stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// No step length (nor, when enabled, MO-IRL's fallback) decreased the merit: the last
    /// stage is stationary to the solver's precision.
    NoAcceptedStep,
    /// The relative merit decrease fell below the tolerance.
    MeritTolerance,
    /// The iteration limit.
    MaxIterations,
    /// The projected gradient of the merit vanished (gradient IRL).
    Stationary,
}

/// An inverse-optimal-control / IRL algorithm (MO-IRL, bilevel, …). Object-safe.
pub trait IrlAlgorithm: Send + Sync {
    /// Short name (`moirl`, `bilevel`).
    fn name(&self) -> &str;
    /// Fits one weight schedule to `demonstrations`, where `problems[d]` is demonstration d's
    /// own problem (start posture, target, subject model, T_d knots; its `weights` are replaced
    /// while fitting; their number of windows N_w is the target — kept, unless the algorithm
    /// chooses N_w itself, as MO-IRL's [`moirl::WindowChoice::Validation`] does, returning at
    /// most that many), predicting with `solver`;
    /// `observer` sees every outer iteration.
    fn fit(
        &self,
        demonstrations: &[Demonstration],
        problems: &mut [OcpProblem],
        solver: &dyn OcpSolver,
        observer: &mut dyn FnMut(&IrlIteration),
    ) -> Result<IrlResult, IrlError>;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_iteration_with_non_finite_numbers_reads_back() {
        let entry = IrlIteration {
            merit: f64::INFINITY,
            step: f64::INFINITY,
            accepted: false,
            ocp_solves: 3,
            time_s: 0.5,
            n_windows: 1,
            kind: IterationKind::Validation,
            selection: true,
            sensitivity_failures: 2,
        };
        let text = serde_json::to_string(&entry).unwrap();
        let back: IrlIteration = serde_json::from_str(&text).unwrap();
        assert!(back.merit.is_nan() && back.step.is_nan());
        assert_eq!(back.ocp_solves, 3);
        assert_eq!(back.sensitivity_failures, 2);
        // an entry without failures does not write the field, and an old file reads as 0
        let quiet = IrlIteration {
            sensitivity_failures: 0,
            ..entry
        };
        let text = serde_json::to_string(&quiet).unwrap();
        assert!(!text.contains("sensitivity_failures"));
        let back: IrlIteration = serde_json::from_str(&text).unwrap();
        assert_eq!(back.sensitivity_failures, 0);
    }
}
