//! MO-IRL (Minimal Observation IRL) with time-varying weights.
//!
//! # The MO-IRL step (the study's)
//! Weights `w` (N_w windows × N_Φ features, flattened window-major) are improved by
//! `w ← w + αΔw`, where `w + Δw` solves the convex subproblem of [`super::subproblem`] over the
//! samples seen so far, and α starts at 1 and is multiplied by 0.25 (up to 10 times) until the
//! merit `(1/D) Σ_d (1/T_d) ‖x*_d − x_d(w)‖²` (positions and velocities) decreases. Every
//! accepted step adds its predictions — one per demonstration, each from that demonstration's
//! own problem — to the sample set.
//!
//! # Two variants ([`MoIrlSettings::literal`] and the default, [`MoIrlSettings::robust`])
//! **Literal** (the study's algorithm as moirl ran it before issue 13): one stage at the target
//! N_w from equal contributions, and the first failed line search ends the fit.
//!
//! **Robust** (the default). On data the DOC did not make (another arm, noise, drift) the full
//! MO-IRL step seldom lowers the merit, and the literal fit stalls far from what one fixed weight
//! vector reaches. The robust variant changes three things around the same step:
//! 1. *Coarse to fine* ([`Refinement::CoarseToFine`]): the fit runs in stages of
//!    N_w = 1, f, f², …, target windows (f = [`MoIrlSettings::refinement_factor`]), each stage
//!    starting from the previous stage's weights resampled by phase (exact, so the stage's first
//!    prediction is the previous one's last), with every trajectory sampled so far re-measured
//!    in the stage's windows as its sample set. The first stage is the best fixed-weight fit of
//!    the same demonstrations, so a time-varying fit starts where a fixed one ends.
//! 2. *A fallback step* ([`Fallback`]) when no MO-IRL step length lowers the merit: a
//!    Levenberg–Marquardt (Gauss–Newton) step on the merit, which is a sum of squares of state
//!    residuals, in log-weights `w̃ = w̃_0 ∘ exp(θ)`, from the Jacobian `∂x_d/∂θ` of every
//!    demonstration's prediction. Today the Jacobian is by forward finite differences
//!    ([`Fallback::FiniteDifference`], one solve per parameter and demonstration, used when that
//!    fits in [`MoIrlSettings::fallback_budget`] solves); **the plug point for exact
//!    DOC-solution sensitivities is `Fit::trajectory_jacobian`**, the only place that computes
//!    it. Between fresh Jacobians, accepted fallback steps update it by Broyden's rule, so a
//!    run of fallback steps costs about one solve per demonstration each.
//! 3. *A stationarity test*: a stage ends when neither the MO-IRL step nor the fallback finds a
//!    decrease (no descent direction at the solver's precision), when an accepted step lowers
//!    the merit by less than [`MoIrlSettings::merit_tolerance`] (relative), or after
//!    [`MoIrlSettings::max_iterations`] iterations; the fit goes on with the next stage.
//!
//! # Choosing N_w ([`WindowChoice`])
//! With [`WindowChoice::Validation`] (robust default) and at least two demonstrations, a seeded
//! share of them ([`MoIrlSettings::validation_fraction`], at least one; chosen by
//! [`MoIrlSettings::validation_seed`] and the demonstrations' ids, so deterministic) is held
//! out: the coarse-to-fine stages run on the others, each stage's weights predict the held-out
//! demonstrations, and the coarsest N_w whose held-out merit is within [`VALIDATION_TIE`] of the
//! lowest is chosen. Then the fit runs again on every demonstration, coarse to fine up to that
//! N_w, starting from the selection fit's fixed (N_w = 1) weights. The
//! returned schedule may therefore have fewer windows than the problems'. [`WindowChoice::Target`]
//! keeps the problems' N_w (the study's ⌊T_d/2⌋ by default in the protocols).
//!
//! # Smoothness prior
//! [`MoIrlSettings::smoothness`] λ adds `(λ/2) Σ_s ‖w̃_s − w̃_{s−1}‖²` over neighbouring windows'
//! scaled weights to the MO-IRL subproblem ([`super::subproblem::SmoothnessPrior`]): a
//! random-walk prior that keeps the proposed profile smooth. Default 0 in both variants.
//!
//! **Scaling.** Features of different units are made comparable by dividing feature i by
//! `c_i = mean_d Σ_s Φ*_{d,s,i}`, its mean total over the demonstrations; the subproblem works on
//! scaled features `Φ̃ = Φ/c` and scaled weights `w̃ = w·c`. Every schedule returned or written
//! multiplies the raw dt-summed features (`w = w̃/c`).
//!
//! **Initial weights.** By default `w̃ = 1/N_Φ` in every window: every feature contributes about
//! equally to the cost of the demonstrations (and so, roughly, of the first prediction). Or the
//! problems' own weights ([`InitialWeights::FromProblems`], resampled to the first stage's
//! windows).
//!
//! **Windows by phase.** Demonstrations of different durations share one schedule: knot k of
//! demonstration d belongs to window ⌊k·N_w/T_d⌋.

use super::demonstration::{fit_basis, merit, validation_split, Demonstration, FitBasis};
use super::subproblem::{SmoothnessPrior, WeightUpdateProblem};
use super::{IrlAlgorithm, IrlIteration, IrlResult, IterationKind, StopReason};
use crate::cost::{resample_windows, WeightSchedule};
use crate::error::IrlError;
use crate::ocp::{OcpProblem, OcpSolver, SolveStatus, Trajectory};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Which samples enter demonstration d's partition sum.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PartitionSamples {
    /// Only the predictions made from d's own problem (features of reaches from other start
    /// postures are not comparable).
    #[default]
    OwnProblem,
    /// Every sample of every problem (the study's literal form).
    All,
}

/// Where the first weights come from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InitialWeights {
    /// `w̃ = 1/N_Φ`: equal contributions of the scaled features.
    #[default]
    EqualContribution,
    /// The weights of the problems passed to `fit` (those of the first problem).
    FromProblems,
}

/// How the number of windows evolves over a fit.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Refinement {
    /// One stage at the target N_w (the study's).
    #[default]
    Single,
    /// Stages of 1, f, f², …, target windows, each from the previous one.
    CoarseToFine,
}

/// What is tried when no MO-IRL step length lowers the merit.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Fallback {
    /// Nothing: the stage (the fit, with [`Refinement::Single`]) ends (the study's).
    #[default]
    None,
    /// A Levenberg–Marquardt step on the merit from a forward-difference Jacobian of the
    /// predictions in log-weights (one solve per parameter and demonstration), when that costs
    /// at most [`MoIrlSettings::fallback_budget`] solves.
    FiniteDifference,
    /// The same step from the exact Jacobian of the predictions (the solution sensitivities of
    /// [`crate::ocp::sensitivity`]: one KKT factorisation per demonstration and a banded solve
    /// per parameter, no extra solve); forward differences, within the budget, where a
    /// prediction's sensitivities cannot be computed.
    Exact,
}

/// How the number of windows of the returned schedule is chosen.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WindowChoice {
    /// The problems' N_w.
    #[default]
    Target,
    /// The stage N_w with the lowest merit on held-out training demonstrations (needs
    /// [`Refinement::CoarseToFine`] and at least two demonstrations; otherwise as `Target`).
    Validation,
}

/// MO-IRL settings. `Default` is [`MoIrlSettings::robust`]; a settings file or run file that
/// leaves a field out gets the [`MoIrlSettings::literal`] value, so files written before the
/// robust variant existed still mean the algorithm they ran.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default = "MoIrlSettings::literal", deny_unknown_fields)]
pub struct MoIrlSettings {
    /// L2 regularisation β of Δw (default 1e-9), in scaled units.
    pub beta: f64,
    /// First step length α (default 1).
    pub initial_step: f64,
    /// Factor applied to α after a rejected trial (default 0.25).
    pub step_shrink: f64,
    /// Trials per line search (literal 10, robust 5).
    pub max_step_trials: usize,
    /// Outer iterations at most, per stage (literal 30, robust 15).
    pub max_iterations: usize,
    /// Stop (the stage) when an accepted step decreases the merit by less than this fraction
    /// (literal 1e-4, robust 1e-3).
    pub merit_tolerance: f64,
    /// Partition sums over own-problem samples (default) or all samples.
    pub partition: PartitionSamples,
    /// Initial weights.
    pub initial_weights: InitialWeights,
    /// Projected-gradient tolerance of the subproblem (default 1e-9).
    pub subproblem_tolerance: f64,
    /// Stages of windows (literal: single; robust: coarse to fine).
    pub refinement: Refinement,
    /// Factor f ≥ 2 between the windows of successive stages (default 2).
    pub refinement_factor: usize,
    /// The step tried when MO-IRL's line search fails (literal: none; robust: finite
    /// differences).
    pub fallback: Fallback,
    /// Largest number of solves one fallback Jacobian may take, `N_w·N_Φ·D` (default 150); a
    /// stage with more parameters × demonstrations has no fallback.
    pub fallback_budget: usize,
    /// Forward-difference step in log-weight (literal 1e-3, unused; robust 5e-3, a relative
    /// change of 0.5 %, well above the solver's precision).
    pub fallback_step: f64,
    /// Smoothness prior λ ≥ 0 across windows in the subproblem (default 0).
    pub smoothness: f64,
    /// How N_w is chosen (literal: the target; robust: held-out validation).
    pub window_choice: WindowChoice,
    /// Share of the demonstrations held out to choose N_w (default 0.25; at least one).
    pub validation_fraction: f64,
    /// Seed of the held-out choice (default 1).
    pub validation_seed: u64,
}

impl Default for MoIrlSettings {
    fn default() -> Self {
        Self::robust()
    }
}

impl MoIrlSettings {
    /// The study's algorithm as moirl ran it before issue 13: one stage at the target N_w, no
    /// fallback, the first failed line search (10 trials, α ← α/4) ends the fit, relative merit
    /// tolerance 1e-4, own-problem partition sums (set [`PartitionSamples::All`] for the study's
    /// literal sample pool).
    pub fn literal() -> Self {
        Self {
            beta: 1e-9,
            initial_step: 1.0,
            step_shrink: 0.25,
            max_step_trials: 10,
            max_iterations: 30,
            merit_tolerance: 1e-4,
            partition: PartitionSamples::OwnProblem,
            initial_weights: InitialWeights::EqualContribution,
            subproblem_tolerance: 1e-9,
            refinement: Refinement::Single,
            refinement_factor: 2,
            fallback: Fallback::None,
            fallback_budget: 150,
            fallback_step: 1e-3,
            smoothness: 0.0,
            window_choice: WindowChoice::Target,
            validation_fraction: 0.25,
            validation_seed: 1,
        }
    }

    /// The default: coarse-to-fine stages from N_w = 1, the finite-difference fallback, a
    /// stationarity stop per stage, N_w chosen on held-out demonstrations (see the module
    /// documentation); per stage at most 15 iterations, 5 line-search trials, a relative merit
    /// tolerance of 1e-3; forward-difference step 5e-3.
    pub fn robust() -> Self {
        Self {
            max_step_trials: 5,
            max_iterations: 15,
            fallback_step: 5e-3,
            merit_tolerance: 1e-3,
            refinement: Refinement::CoarseToFine,
            fallback: Fallback::FiniteDifference,
            window_choice: WindowChoice::Validation,
            ..Self::literal()
        }
    }

    /// The N_w of every stage for a target of `target` windows.
    pub fn stages(&self, target: usize) -> Vec<usize> {
        let target = target.max(1);
        match self.refinement {
            Refinement::Single => vec![target],
            Refinement::CoarseToFine => {
                let f = self.refinement_factor.max(2);
                let mut stages = vec![1];
                let mut n = f;
                while n < target {
                    stages.push(n);
                    n *= f;
                }
                if target > 1 {
                    stages.push(target);
                }
                stages
            }
        }
    }
}

/// Relative margin within which a coarser N_w's held-out merit counts as a tie with the lowest
/// (2 %): fewer windows win ties.
pub const VALIDATION_TIE: f64 = 0.02;

/// The MO-IRL algorithm.
#[derive(Clone, Debug, Default)]
pub struct MoIrl {
    /// Its settings.
    pub settings: MoIrlSettings,
}

/// Predictions of every demonstration for one weight vector.
struct Predictions {
    trajectories: Vec<Trajectory>,
    /// Scaled, flattened feature totals per demonstration (in the stage's windows).
    features: Vec<DVector<f64>>,
    merit: f64,
}

struct Fit<'a> {
    demos: Vec<&'a Demonstration>,
    problems: Vec<&'a mut OcpProblem>,
    solver: &'a dyn OcpSolver,
    scale: Vec<f64>,
    n_windows: usize,
    names: Vec<String>,
    solves: usize,
    /// The fallback's last Jacobian `∂r/∂θ` and the weights it is at (kept up to date by
    /// Broyden updates across accepted fallback steps; dropped when anything else moves the
    /// weights or the windows change).
    jacobian: Option<(DMatrix<f64>, DVector<f64>)>,
    /// The fallback's Levenberg–Marquardt damping μ (from 1e-3 at every fallback step).
    damping: f64,
}

impl Fit<'_> {
    fn nf(&self) -> usize {
        self.scale.len()
    }

    /// Raw schedule of scaled flattened weights.
    fn schedule(&self, w: &DVector<f64>) -> WeightSchedule {
        let nf = self.nf();
        WeightSchedule {
            features: self.names.clone(),
            windows: (0..self.n_windows)
                .map(|s| (0..nf).map(|i| w[s * nf + i] / self.scale[i]).collect())
                .collect(),
        }
    }

    fn flatten_scaled(&self, totals: &DMatrix<f64>) -> DVector<f64> {
        let nf = self.nf();
        DVector::from_fn(self.n_windows * nf, |j, _| {
            totals[(j / nf, j % nf)] / self.scale[j % nf]
        })
    }

    /// Scaled flattened feature totals of demonstration d's trajectory `traj` in the current
    /// windows.
    fn trajectory_features(&self, d: usize, traj: &Trajectory) -> Option<DVector<f64>> {
        let problem = &self.problems[d];
        let totals = problem
            .features
            .totals(
                problem.dynamics.model(),
                problem.dynamics.dt(),
                &traj.xs,
                &traj.us,
                &problem.u_init,
                self.n_windows,
            )
            .ok()?;
        Some(self.flatten_scaled(&totals.per_window))
    }

    /// Solves every demonstration's problem under `w` (warm-started from `warm`); None if a solve
    /// does not converge.
    fn predict(&mut self, w: &DVector<f64>, warm: Option<&[Trajectory]>) -> Option<Predictions> {
        let schedule = self.schedule(w);
        let mut trajectories = Vec::with_capacity(self.demos.len());
        let mut features = Vec::with_capacity(self.demos.len());
        let mut total = 0.0;
        for d in 0..self.demos.len() {
            self.problems[d].weights = schedule.clone();
            let solution = self
                .solver
                .solve(&*self.problems[d], warm.map(|w| &w[d]), &mut |_| {});
            self.solves += 1;
            if solution.status != SolveStatus::Converged {
                return None;
            }
            let traj = solution.trajectory;
            features.push(self.trajectory_features(d, &traj)?);
            total += merit(self.demos[d], &traj);
            trajectories.push(traj);
        }
        Some(Predictions {
            trajectories,
            features,
            merit: total / self.demos.len() as f64,
        })
    }

    /// The merit's residual vector `r = (x*_d − x_d)/√(T_d D)` over positions and velocities of
    /// every knot of every demonstration, so that `‖r‖²` is the merit.
    fn residuals(&self, trajectories: &[Trajectory]) -> DVector<f64> {
        let mut r = Vec::new();
        let n_demos = self.demos.len() as f64;
        for (demo, traj) in self.demos.iter().zip(trajectories) {
            let s = 1.0 / (demo.horizon().max(1) as f64 * n_demos).sqrt();
            for (x_demo, x_pred) in demo.states.iter().zip(&traj.xs) {
                for i in 0..x_demo.len() {
                    r.push(s * (x_demo[i] - x_pred[i]));
                }
            }
        }
        DVector::from_vec(r)
    }

    /// **The plug point for exact sensitivities.** The Jacobian `∂r/∂θ` of the merit residuals
    /// ([`Fit::residuals`]) with respect to log-weights `θ` (`w̃ = base ∘ exp(θ)`, at θ = 0,
    /// where the predictions are `current`), one column per flattened (window, feature) entry.
    /// Today by forward differences of step `h` (one solve per column and demonstration,
    /// warm-started from `current`); a column whose perturbed solve fails is zero. None when no
    /// column could be computed.
    fn trajectory_jacobian(
        &mut self,
        w: &DVector<f64>,
        base: &DVector<f64>,
        current: &Predictions,
        settings: &MoIrlSettings,
    ) -> Option<DMatrix<f64>> {
        if settings.fallback == Fallback::Exact {
            if let Some(jac) = self.exact_jacobian(w, base, current) {
                return Some(jac);
            }
            if base.len() * self.demos.len() > settings.fallback_budget {
                return None;
            }
        }
        let h = settings.fallback_step;
        let r0 = self.residuals(&current.trajectories);
        let n = base.len();
        let mut jac = DMatrix::zeros(r0.len(), n);
        let mut any = false;
        for j in 0..n {
            let mut w = base.clone();
            w[j] *= h.exp();
            if let Some(p) = self.predict(&w, Some(&current.trajectories)) {
                let r = self.residuals(&p.trajectories);
                jac.set_column(j, &((r - &r0) / h));
                any = true;
            }
        }
        any.then_some(jac)
    }

    /// `∂r/∂θ` as [`Fit::trajectory_jacobian`] from the solution sensitivities of the current
    /// predictions (made under the weights `w`): `∂r/∂θ_j = −s_d ∂x*_d/∂W_j · base_j / c_i`
    /// (`W_j = w̃_j / c_i`, `w̃ = base ∘ exp(θ)`). None if a prediction's sensitivities cannot be
    /// computed.
    fn exact_jacobian(
        &mut self,
        w: &DVector<f64>,
        base: &DVector<f64>,
        current: &Predictions,
    ) -> Option<DMatrix<f64>> {
        let schedule = self.schedule(w);
        let nf = self.nf();
        let n = base.len();
        let rows: usize = self
            .demos
            .iter()
            .map(|d| d.states.len() * d.states.first().map_or(0, |x| x.len()))
            .sum();
        let mut jac = DMatrix::zeros(rows, n);
        let n_demos = self.demos.len() as f64;
        let mut row0 = 0;
        let settings = crate::ocp::sensitivity::SensitivitySettings::default();
        for d in 0..self.demos.len() {
            // the sensitivities are those of the problem the prediction solved
            self.problems[d].weights = schedule.clone();
            let sens = crate::ocp::sensitivity::SolutionSensitivity::at(
                &*self.problems[d],
                &current.trajectories[d],
                &settings,
            )
            .ok()?;
            let demo = self.demos[d];
            let nqv = demo.states.first().map_or(0, |x| x.len());
            let s = 1.0 / (demo.horizon().max(1) as f64 * n_demos).sqrt();
            for j in 0..n {
                let tangent = sens
                    .tangent(crate::ocp::sensitivity::Parameter::Weight {
                        window: j / nf,
                        feature: j % nf,
                    })
                    .ok()?;
                let f = -s * base[j] / self.scale[j % nf];
                for (k, dx) in tangent.xs.iter().take(demo.states.len()).enumerate() {
                    for i in 0..nqv {
                        jac[(row0 + k * nqv + i, j)] = f * dx[i];
                    }
                }
            }
            row0 += demo.states.len() * nqv;
        }
        Some(jac)
    }

    /// The fallback step when MO-IRL's line search failed: Levenberg–Marquardt on `‖r(θ)‖²`
    /// with damping `μ·diag(JᵀJ)` (μ from 1e-3, ×10 after a rejected trial, at most 5 trials),
    /// every step capped at 3 in log-weight; weights below 1 % of the mean weight move from that
    /// floor. The Jacobian is the last one, Broyden-updated, when it is at `w`; a fresh one
    /// from [`Fit::trajectory_jacobian`] otherwise, or when the updated one gives no decrease.
    /// Returns the accepted weights and their predictions.
    fn fallback_step(
        &mut self,
        w: &DVector<f64>,
        current: &Predictions,
        settings: &MoIrlSettings,
    ) -> Option<(DVector<f64>, Predictions)> {
        if settings.fallback == Fallback::None {
            return None;
        }
        let n = w.len();
        if settings.fallback == Fallback::FiniteDifference
            && n * self.demos.len() > settings.fallback_budget
        {
            return None;
        }
        let top = w.amax();
        if top.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
            return None;
        }
        // log-parametrisation around w; entries at (or near) 0 start from 1 % of the mean
        // weight, so that a weight an MO-IRL step projected to 0 can come back
        let floor = 1e-2 * w.mean();
        let base = w.map(|x| x.max(floor));
        let r0 = self.residuals(&current.trajectories);
        let kept = self
            .jacobian
            .take()
            .filter(|(j, at)| at == w && j.ncols() == n && j.nrows() == r0.len())
            .map(|(j, _)| j);
        let tries: [bool; 2] = [kept.is_some(), false];
        let mut kept = kept;
        for reuse in tries {
            let jac = if reuse {
                kept.take()?
            } else {
                self.trajectory_jacobian(w, &base, current, settings)?
            };
            if let Some((trial, pred, delta)) = self.levenberg_marquardt(&jac, &base, &r0, current)
            {
                // Broyden: J ← J + (Δr − J δ) δᵀ / δᵀδ
                let dr = self.residuals(&pred.trajectories) - &r0;
                let jd = &jac * &delta;
                let dd = delta.norm_squared();
                let mut updated = jac;
                if dd > 0.0 {
                    updated += (dr - jd) * delta.transpose() / dd;
                }
                self.jacobian = Some((updated, trial.clone()));
                return Some((trial, pred));
            }
        }
        None
    }

    /// Levenberg–Marquardt trials from `base` with the Jacobian `jac` of the residuals `r0`;
    /// the accepted weights, their predictions and the log-weight step.
    fn levenberg_marquardt(
        &mut self,
        jac: &DMatrix<f64>,
        base: &DVector<f64>,
        r0: &DVector<f64>,
        current: &Predictions,
    ) -> Option<(DVector<f64>, Predictions, DVector<f64>)> {
        let n = base.len();
        let jtj = jac.transpose() * jac;
        let g = jac.transpose() * r0;
        let diag_max = (0..n).map(|j| jtj[(j, j)]).fold(0.0, f64::max);
        if diag_max.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
            return None;
        }
        self.damping = 1e-3;
        for _ in 0..5 {
            let mu = self.damping;
            let mut a = jtj.clone();
            for j in 0..n {
                a[(j, j)] += mu * jtj[(j, j)].max(1e-9 * diag_max);
            }
            let Some(ch) = a.cholesky() else {
                self.damping = (mu * 10.0).min(1e8);
                continue;
            };
            let delta = -ch.solve(&g);
            let cap = delta.amax();
            let delta = if cap > 3.0 {
                delta * (3.0 / cap)
            } else {
                delta
            };
            let trial = DVector::from_fn(n, |j, _| base[j] * delta[j].exp());
            if let Some(pred) = self.predict(&trial, Some(&current.trajectories)) {
                if pred.merit < current.merit {
                    self.damping = (mu / 10.0).max(1e-6);
                    return Some((trial, pred, delta));
                }
            }
            self.damping = (mu * 10.0).min(1e8);
        }
        None
    }
}

/// A fit's samples: every trajectory sampled per demonstration (so that a new stage can
/// re-measure them in its windows), with their scaled features in the current windows.
struct Samples {
    trajectories: Vec<Vec<Trajectory>>,
    features: Vec<Vec<DVector<f64>>>,
}

impl Samples {
    fn new(n: usize) -> Self {
        Self {
            trajectories: vec![Vec::new(); n],
            features: vec![Vec::new(); n],
        }
    }

    fn push(&mut self, pred: &Predictions) {
        for (d, (t, f)) in pred.trajectories.iter().zip(&pred.features).enumerate() {
            self.trajectories[d].push(t.clone());
            self.features[d].push(f.clone());
        }
    }

    /// Re-measures every sample in `fit`'s current windows (a sample whose features cannot be
    /// evaluated is dropped).
    fn remeasure(&mut self, fit: &Fit) {
        for d in 0..self.trajectories.len() {
            let keep: Vec<(Trajectory, DVector<f64>)> = self.trajectories[d]
                .drain(..)
                .filter_map(|t| fit.trajectory_features(d, &t).map(|f| (t, f)))
                .collect();
            let (t, f) = keep.into_iter().unzip();
            self.trajectories[d] = t;
            self.features[d] = f;
        }
    }
}

/// The outcome of a sequence of stages.
struct StagesOutcome {
    /// `(N_w, scaled weights)` at the end of every stage.
    ends: Vec<(usize, DVector<f64>)>,
    stop: StopReason,
}

impl MoIrl {
    /// Runs the stages `stages` of MO-IRL on `fit`'s demonstrations from the scaled weights
    /// `w0` (of `from_windows` windows), appending to `history`.
    #[allow(clippy::too_many_arguments)]
    fn run_stages(
        &self,
        fit: &mut Fit,
        stages: &[usize],
        w0: &DVector<f64>,
        from_windows: usize,
        kind_offset: bool,
        start: Instant,
        history: &mut Vec<IrlIteration>,
        observer: &mut dyn FnMut(&IrlIteration),
    ) -> Result<StagesOutcome, IrlError> {
        let set = &self.settings;
        let nf = fit.nf();
        let mut w = w0.clone();
        let mut w_windows = from_windows;
        let mut samples = Samples::new(fit.demos.len());
        let mut ends = Vec::new();
        let mut stop = StopReason::MaxIterations;
        let mut last: Option<Predictions> = None;
        let record = |fit: &Fit,
                      merit: f64,
                      step: f64,
                      accepted: bool,
                      kind: IterationKind,
                      history: &mut Vec<IrlIteration>,
                      observer: &mut dyn FnMut(&IrlIteration)| {
            let entry = IrlIteration {
                merit,
                step,
                accepted,
                ocp_solves: fit.solves,
                time_s: start.elapsed().as_secs_f64(),
                n_windows: fit.n_windows,
                kind,
                selection: kind_offset,
                sensitivity_failures: 0,
            };
            observer(&entry);
            history.push(entry);
        };
        for (stage_index, &n_w) in stages.iter().enumerate() {
            // the previous stage's weights on this stage's windows
            let rows: Vec<Vec<f64>> = (0..w_windows)
                .map(|s| w.rows(s * nf, nf).iter().copied().collect())
                .collect();
            w = DVector::from_iterator(
                n_w * nf,
                resample_windows(&rows, n_w).into_iter().flatten(),
            );
            let prev_windows = w_windows;
            w_windows = n_w;
            fit.n_windows = n_w;
            fit.jacobian = None;
            fit.damping = 1e-3;
            samples.remeasure(fit);
            let demo_features: Vec<DVector<f64>> = fit
                .demos
                .iter()
                .enumerate()
                .map(|(d, demo)| {
                    demo.features_in(fit.problems[d], n_w)
                        .map(|t| fit.flatten_scaled(&t.per_window))
                })
                .collect::<Result<_, _>>()?;
            // Refining to a multiple of the previous windows keeps every knot's weight, hence
            // the previous stage's last predictions: re-measure them instead of solving again.
            let reused = match (&last, n_w % prev_windows == 0) {
                (Some(p), true) => p
                    .trajectories
                    .iter()
                    .enumerate()
                    .map(|(d, t)| fit.trajectory_features(d, t))
                    .collect::<Option<Vec<_>>>()
                    .map(|features| Predictions {
                        trajectories: p.trajectories.clone(),
                        features,
                        merit: p.merit,
                    }),
                _ => None,
            };
            let fresh = reused.is_none();
            let predicted = match reused {
                Some(p) => Some(p),
                None => fit.predict(&w, last.as_ref().map(|p| p.trajectories.as_slice())),
            };
            let Some(mut current) = predicted else {
                if stage_index == 0 {
                    return Err(IrlError::InitialPrediction {
                        demo: fit.demos[0].id.clone(),
                        status: "a prediction of the initial weights did not converge".into(),
                    });
                }
                // the previous stage's prediction converged with the same weights: keep it
                stop = StopReason::NoAcceptedStep;
                break;
            };
            if fresh {
                samples.push(&current);
            }
            record(
                fit,
                current.merit,
                0.0,
                true,
                IterationKind::Initial,
                history,
                observer,
            );
            let prior = SmoothnessPrior {
                strength: set.smoothness,
                n_features: nf,
            };
            // With a fallback, an MO-IRL step must lower the merit by the relative tolerance
            // (else the fallback is tried), and only a fallback step too small ends the stage:
            // tiny MO-IRL steps are not stationarity.
            let sufficient = if set.fallback == Fallback::None {
                0.0
            } else {
                set.merit_tolerance
            };
            stop = StopReason::MaxIterations;
            for _ in 0..set.max_iterations {
                let differences: Vec<Vec<DVector<f64>>> = (0..fit.demos.len())
                    .map(|d| {
                        let pool: Vec<&DVector<f64>> = match set.partition {
                            PartitionSamples::OwnProblem => samples.features[d].iter().collect(),
                            PartitionSamples::All => samples.features.iter().flatten().collect(),
                        };
                        pool.into_iter().map(|s| s - &demo_features[d]).collect()
                    })
                    .collect();
                let update = WeightUpdateProblem {
                    w: w.clone(),
                    beta: set.beta,
                    differences,
                }
                .solve_projected_newton_with(
                    (set.smoothness > 0.0).then_some(&prior),
                    set.subproblem_tolerance,
                    500,
                );
                let direction = &update.weights - &w;
                let mut alpha = set.initial_step;
                let mut accepted = None;
                for _ in 0..set.max_step_trials {
                    let trial = (&w + &direction * alpha).map(|x| x.max(0.0));
                    if let Some(pred) = fit.predict(&trial, Some(&current.trajectories)) {
                        if pred.merit < current.merit * (1.0 - sufficient) {
                            accepted = Some((trial, pred, alpha, IterationKind::Step));
                            break;
                        }
                    }
                    alpha *= set.step_shrink;
                }
                if accepted.is_none() {
                    // the MO-IRL step is rejected: the fallback (see `Fit::fallback_step`)
                    accepted = fit
                        .fallback_step(&w, &current, set)
                        .map(|(trial, pred)| (trial, pred, 1.0, IterationKind::Fallback));
                }
                let Some((trial, pred, step, kind)) = accepted else {
                    record(
                        fit,
                        current.merit,
                        alpha / set.step_shrink,
                        false,
                        IterationKind::Step,
                        history,
                        observer,
                    );
                    stop = StopReason::NoAcceptedStep;
                    break;
                };
                if kind != IterationKind::Fallback {
                    fit.jacobian = None;
                }
                let decrease = (current.merit - pred.merit) / current.merit.max(f64::MIN_POSITIVE);
                samples.push(&pred);
                w = trial;
                current = pred;
                record(fit, current.merit, step, true, kind, history, observer);
                if decrease < set.merit_tolerance
                    && (set.fallback == Fallback::None || kind == IterationKind::Fallback)
                {
                    stop = StopReason::MeritTolerance;
                    break;
                }
            }
            ends.push((n_w, w.clone()));
            last = Some(current);
        }
        if ends.is_empty() {
            ends.push((w_windows, w));
        }
        Ok(StagesOutcome { ends, stop })
    }
}

impl IrlAlgorithm for MoIrl {
    fn name(&self) -> &str {
        "moirl"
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
        let FitBasis {
            names,
            n_windows: target,
            demo_totals: _,
            scale,
        } = fit_basis(demonstrations, problems)?;
        let nf = names.len();
        let stages = set.stages(target);
        let first = stages[0];
        let initial_rows: Vec<Vec<f64>> = match set.initial_weights {
            InitialWeights::EqualContribution => vec![vec![1.0 / nf as f64; nf]; first],
            InitialWeights::FromProblems => resample_windows(
                &problems[0]
                    .weights
                    .windows
                    .iter()
                    .map(|row| row.iter().zip(&scale).map(|(w, c)| w * c).collect())
                    .collect::<Vec<Vec<f64>>>(),
                first,
            ),
        };
        let w0 = DVector::from_iterator(first * nf, initial_rows.into_iter().flatten());
        let mut history = Vec::new();
        let mut solves = 0;
        let mut stages_to_run = stages.clone();
        let mut refit_start = w0.clone();
        let validate = set.window_choice == WindowChoice::Validation
            && stages.len() > 1
            && demonstrations.len() >= 2;
        if validate {
            let held =
                validation_split(demonstrations, set.validation_fraction, set.validation_seed);
            let train: Vec<usize> = (0..demonstrations.len())
                .filter(|i| !held.contains(i))
                .collect();
            let mut train_problems = Vec::new();
            let mut held_problems = Vec::new();
            for (i, p) in problems.iter_mut().enumerate() {
                if held.contains(&i) {
                    held_problems.push(p);
                } else {
                    train_problems.push(p);
                }
            }
            let mut fit = Fit {
                demos: train.iter().map(|&i| &demonstrations[i]).collect(),
                problems: train_problems,
                solver,
                scale: scale.clone(),
                n_windows: first,
                names: names.clone(),
                solves: 0,
                jacobian: None,
                damping: 1e-3,
            };
            let outcome = self.run_stages(
                &mut fit,
                &stages,
                &w0,
                first,
                true,
                start,
                &mut history,
                observer,
            )?;
            solves += fit.solves;
            let mut check = Fit {
                demos: held.iter().map(|&i| &demonstrations[i]).collect(),
                problems: held_problems,
                solver,
                scale: scale.clone(),
                n_windows: first,
                names: names.clone(),
                solves: 0,
                jacobian: None,
                damping: 1e-3,
            };
            // cold-started, as the protocols predict a trial
            let mut checked: Vec<(f64, usize)> = Vec::new();
            for (n_w, w) in &outcome.ends {
                check.n_windows = *n_w;
                let pred = check.predict(w, None);
                let m = pred.as_ref().map_or(f64::INFINITY, |p| p.merit);
                let entry = IrlIteration {
                    merit: m,
                    step: 0.0,
                    accepted: checked.iter().all(|(b, _)| m < *b),
                    ocp_solves: solves + check.solves,
                    time_s: start.elapsed().as_secs_f64(),
                    n_windows: *n_w,
                    kind: IterationKind::Validation,
                    selection: true,
                    sensitivity_failures: 0,
                };
                observer(&entry);
                history.push(entry);
                checked.push((m, *n_w));
            }
            solves += check.solves;
            // the refit starts from the selection fit's fixed weights (its first stage)
            if let Some((1, w1)) = outcome.ends.first() {
                refit_start = w1.clone();
            }
            // the coarsest N_w within VALIDATION_TIE of the lowest held-out merit; the fit on
            // every demonstration then runs coarse to fine up to it
            let lowest = checked.iter().map(|c| c.0).fold(f64::INFINITY, f64::min);
            if let Some(&(_, n_best)) = checked
                .iter()
                .find(|(m, _)| *m <= lowest * (1.0 + VALIDATION_TIE))
            {
                stages_to_run.retain(|&n| n <= n_best);
            }
        }
        let mut fit = Fit {
            demos: demonstrations.iter().collect(),
            problems: problems.iter_mut().collect(),
            solver,
            scale,
            n_windows: first,
            names,
            solves,
            jacobian: None,
            damping: 1e-3,
        };
        let outcome = self.run_stages(
            &mut fit,
            &stages_to_run,
            &refit_start,
            first,
            false,
            start,
            &mut history,
            observer,
        )?;
        let (n_final, w_final) = outcome.ends.last().cloned().unwrap_or((first, w0.clone()));
        fit.n_windows = first;
        let initial_schedule = fit.schedule(&w0);
        fit.n_windows = n_final;
        Ok(IrlResult {
            schedule: fit.schedule(&w_final),
            initial_schedule,
            history,
            ocp_solves: fit.solves,
            stop: outcome.stop,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stages_refine_by_the_factor_up_to_the_target() {
        let robust = MoIrlSettings::robust();
        assert_eq!(robust.stages(37), vec![1, 2, 4, 8, 16, 32, 37]);
        assert_eq!(robust.stages(8), vec![1, 2, 4, 8]);
        assert_eq!(robust.stages(1), vec![1]);
        assert_eq!(MoIrlSettings::literal().stages(37), vec![37]);
    }

    /// After an accepted fallback step the kept Jacobian is the Broyden update of the one the
    /// step used: at the accepted weights, it satisfies the secant condition
    /// `J₊ δ = r(w₊) − r(w)` for the step's log-weight change `δ = ln(w₊ / w)`, which the
    /// step's own (fresh, forward-difference) Jacobian does not.
    #[test]
    fn an_accepted_fallback_step_keeps_the_broyden_updated_jacobian() {
        let problem = || {
            let text = format!(
                "robot = \"{}/tests/data/robots/arm2dof.urdf\"\ndt = 0.01\nhorizon = 40\n\
                 q0 = [0.2, 0.4]\n[target]\nvalue = 0.6375\nrest = true\n\
                 [[features]]\ntype = \"joint_acceleration\"\n[[features]]\ntype = \"torque\"\n\
                 [weights]\nwindows = [[1.0, 0.5]]\n",
                env!("CARGO_MANIFEST_DIR")
            );
            crate::ocp::OcpProblem::from_toml_str(&text, "test problem", std::path::Path::new("."))
                .unwrap()
        };
        let solver = crate::ocp::solver_by_name("ddp").unwrap();
        // the demonstration: the DOC's optimum under the weights (1, 0.5), its (q, v)
        let truth = solver.solve(&problem(), None, &mut |_| {});
        assert_eq!(truth.status, crate::ocp::SolveStatus::Converged);
        let demo = Demonstration {
            id: "truth".into(),
            states: truth
                .trajectory
                .xs
                .iter()
                .map(|x| x.rows(0, 4).into_owned())
                .collect(),
        };
        let mut p = problem();
        let mut fit = Fit {
            demos: vec![&demo],
            problems: vec![&mut p],
            solver: solver.as_ref(),
            scale: vec![1.0, 1.0],
            n_windows: 1,
            names: vec!["joint_acceleration".into(), "torque".into()],
            solves: 0,
            jacobian: None,
            damping: 1e-3,
        };
        let settings = MoIrlSettings::robust();
        assert_eq!(settings.fallback, Fallback::FiniteDifference);
        let w = DVector::from_vec(vec![1.0, 0.02]);
        let current = fit.predict(&w, None).unwrap();
        let (accepted, pred) = fit.fallback_step(&w, &current, &settings).unwrap();
        assert!(pred.merit < current.merit);
        let (kept, at) = fit.jacobian.clone().unwrap();
        assert_eq!(at, accepted);
        // no weight is below the floor (1 % of the mean): the step is from w itself
        let used = fit
            .trajectory_jacobian(&w, &w, &current, &settings)
            .unwrap();
        let delta = accepted.zip_map(&w, |a, b| (a / b).ln());
        let dr = fit.residuals(&pred.trajectories) - fit.residuals(&current.trajectories);
        let secant = (&kept * &delta - &dr).norm();
        assert!(
            secant <= 1e-9 * dr.norm(),
            "secant residual {secant} of {}",
            dr.norm()
        );
        let before = (&used * &delta - &dr).norm();
        assert!(
            before > 1e-6 * dr.norm(),
            "the fresh Jacobian is already secant: {before}"
        );
    }

    /// The exact fallback Jacobian `∂r/∂θ` (solution sensitivities, `w̃ = base ∘ exp(θ)`) against
    /// central differences of the residuals of re-solved predictions, with feature scales other
    /// than 1 (so `W_j = w̃_j / c_i` is exercised) and two demonstrations (the rows of each).
    #[test]
    fn the_exact_jacobian_is_the_central_difference_of_the_residuals() {
        let problem = |q0: [f64; 2]| {
            let text = format!(
                "robot = \"{}/tests/data/robots/arm2dof.urdf\"\ndt = 0.01\nhorizon = 30\n\
                 q0 = {q0:?}\n[target]\nvalue = 0.6375\nrest = true\n\
                 [[features]]\ntype = \"joint_acceleration\"\n[[features]]\ntype = \"torque\"\n\
                 [weights]\nwindows = [[1.0, 0.5]]\n",
                env!("CARGO_MANIFEST_DIR")
            );
            crate::ocp::OcpProblem::from_toml_str(&text, "test problem", std::path::Path::new("."))
                .unwrap()
        };
        let solver = crate::ocp::solver_by_name("ddp").unwrap();
        let postures = [[0.2, 0.4], [0.0, 0.9]];
        let demos: Vec<Demonstration> = postures
            .iter()
            .map(|&q0| {
                let truth = solver.solve(&problem(q0), None, &mut |_| {});
                assert_eq!(truth.status, crate::ocp::SolveStatus::Converged);
                Demonstration {
                    id: format!("{q0:?}"),
                    states: truth
                        .trajectory
                        .xs
                        .iter()
                        .map(|x| x.rows(0, 4).into_owned())
                        .collect(),
                }
            })
            .collect();
        let (mut p0, mut p1) = (problem(postures[0]), problem(postures[1]));
        let mut fit = Fit {
            demos: demos.iter().collect(),
            problems: vec![&mut p0, &mut p1],
            solver: solver.as_ref(),
            scale: vec![2.0, 0.25],
            n_windows: 1,
            names: vec!["joint_acceleration".into(), "torque".into()],
            solves: 0,
            jacobian: None,
            damping: 1e-3,
        };
        // away from the truth (1, 0.5) in scaled units w̃ = (2, 0.125)
        let w = DVector::from_vec(vec![2.0, 0.04]);
        let current = fit.predict(&w, None).unwrap();
        let exact = fit.exact_jacobian(&w, &w, &current).unwrap();
        // central differences: truncation ∝ h² (2e-8 at h = 1e-2, 3e-9 at 3e-3), solver noise
        // ∝ 1/h below (5e-7 at 1e-3, 2e-6 at 1e-4)
        let h: f64 = 3e-3;
        let mut fd = DMatrix::zeros(exact.nrows(), exact.ncols());
        for j in 0..2 {
            let mut r = Vec::new();
            for sign in [1.0f64, -1.0] {
                let mut wj = w.clone();
                wj[j] *= (sign * h).exp();
                let p = fit.predict(&wj, Some(&current.trajectories)).unwrap();
                r.push(fit.residuals(&p.trajectories));
            }
            fd.set_column(j, &((&r[0] - &r[1]) / (2.0 * h)));
        }
        assert_eq!(exact.nrows(), 2 * 31 * 4);
        let error = (&exact - &fd).amax();
        assert!(
            // observed 2.8e-9 of 1.5e-3 (1.8e-6 relative)
            error <= 2e-4 * fd.amax(),
            "exact vs central differences: {error:e} of {:e}",
            fd.amax()
        );
    }

    #[test]
    fn missing_fields_read_as_the_literal_variant() {
        let s: MoIrlSettings = serde_json::from_str(r#"{"beta": 1e-9}"#).unwrap();
        assert_eq!(s, MoIrlSettings::literal());
        assert_ne!(MoIrlSettings::default(), MoIrlSettings::literal());
    }
}
