//! DOC-based intent inference: the optimal reach of a (learned) cost that best explains the
//! observed start of a movement.
//!
//! For a horizon T and a target value `a` let `x_k(a, T)` be the DOC solution (the template's
//! cost, model, start posture and rest flag, horizon T, target `a`). With the observed
//! `y_k = (q_k, v_k)`, k = 1…K−1 (knot 0 is the start posture, fixed in the DOC), the misfit is
//!
//! ```text
//! S(a, T) = Σ_{k=1}^{K−1} ‖q_k(a,T) − q_k^obs‖² + τ²‖v_k(a,T) − v_k^obs‖²      (rad²)
//! ```
//!
//! with τ = [`IntentSettings::velocity_scale`] (s). The residuals of neighbouring samples are
//! not independent (drift, the pipeline's low-pass filter, the model's mismatch): they count as
//! `m_e = min(m, nv·max(1, (K−1)·dt/τ_c))` independent entries, τ_c =
//! [`IntentSettings::correlation_time`], `m = 2·nv·(K−1)`. With the noise variance unknown
//! (Jeffreys prior, integrated out) the negative log-likelihood is `(m_e/2)·ln S`, and the
//! estimate minimises
//!
//! ```text
//! J(a, T) = (m_e/2)·ln S(a, T) + (a − μ_a)²/(2σ_a²) + (T − μ_T)²/(2σ_T²)
//! ```
//!
//! where the last two terms are the optional Gaussian [`IntentPrior`] (e.g. from the training
//! demonstrations of the same subject: the end points and durations of their reaches); without
//! a prior this is the least-squares fit `min S`. For each T, `a` minimises J by Gauss–Newton,
//! `a ← a − g/H` with `g = m_e·Jᵀr/S + (a − μ_a)/σ_a²`, `H = m_e·JᵀJ/S + 1/σ_a²`, the residual
//! `r` and its exact derivative `J = ∂r/∂a` from the target tangent of [`SolutionSensitivity`]
//! (halving a step that does not decrease J; `a` kept in the search range). T is searched over
//! knots in `[max(T_min, K, N_w), T_max]` ([`IntentSettings::horizon_range`]; with a prior,
//! intersected with `μ_T ± 4σ_T` where the two overlap): a coarse grid of
//! stride [`IntentSettings::coarse_stride`] (at most [`IntentSettings::coarse_iterations`] GN
//! steps each), then every knot around the best coarse one (GN to convergence). The estimate
//! is the (a, T) of least J; its uncertainty `σ̂_a = 1/√H` (the Laplace approximation of the
//! posterior over `a` at the chosen T).
//!
//! The completion is the optimal continuation from the last observed sample
//! ([`Completion::Replan`], the default): the same cost, target and end condition over knots
//! K−1…T̂ started at the observed `(q_{K−1}, v_{K−1})`, one more solve per estimate; or the fit's
//! own knots K…T̂ ([`Completion::Fit`]).
//!
//! [`DocInference::posterior`] weighs a discrete set of candidate targets by
//! `P(c) ∝ exp(−min_T J(c, T))`, normalised (the same likelihood and prior).
//!
//! [`StreamingEstimator`] adds one sample at a time. It keeps the fits of the horizons in a
//! window of ± [`IntentSettings::stream_window`] knots around the best one, each with its
//! solution and its target tangent over all knots; a new sample extends every fit's residual
//! and Jacobian by the new knot (the tangent already covers it), one linearised Gauss–Newton
//! step per horizon ranks them, and only the best one is re-solved (warm-started) and its
//! tangent recomputed; a new horizon is solved when the best sits on the window's edge, and
//! [`IntentSettings::stream_refresh`] further solves re-solve the stalest other fits. With
//! [`Completion::Replan`] every update also solves the continuation (one more solve).

use super::{reach_along, resample, IntentError, Observation, Prediction};
use crate::cost::WeightSchedule;
use crate::ocp::sensitivity::{Parameter, SensitivitySettings, SolutionSensitivity};
use crate::ocp::{OcpProblem, OcpSolver, SolveStatus, Trajectory};
use nalgebra::DVector;
use serde::{Deserialize, Serialize};

/// A Gaussian prior over the target `a ~ N(μ_a, σ_a²)` (m) and the horizon `T ~ N(μ_T, σ_T²)`
/// (knots), independent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IntentPrior {
    /// μ_a (m).
    pub target_mean: f64,
    /// σ_a (m), > 0.
    pub target_sd: f64,
    /// μ_T (knots).
    pub horizon_mean: f64,
    /// σ_T (knots), > 0.
    pub horizon_sd: f64,
}

impl IntentPrior {
    /// The prior of a set of reaches, e.g. the training demonstrations of the subject: their
    /// end points `ends` (the target coordinate of the constrained frame at their last sample,
    /// m) and durations `horizons` (knots): sample means and standard deviations (n − 1), the
    /// deviations floored at `target_floor` (m) and `horizon_floor` (knots) — a few trials
    /// would otherwise claim a certainty they do not have. At least 2 reaches.
    pub fn from_reaches(
        ends: &[f64],
        horizons: &[usize],
        target_floor: f64,
        horizon_floor: f64,
    ) -> Result<Self, IntentError> {
        if ends.len() < 2 || ends.len() != horizons.len() || ends.iter().any(|e| !e.is_finite()) {
            return Err(IntentError::Training {
                reason: format!(
                    "a prior needs at least 2 reaches with finite end points ({} end points, {} durations)",
                    ends.len(),
                    horizons.len()
                ),
            });
        }
        let (ma, sa) = mean_sd(ends);
        let t: Vec<f64> = horizons.iter().map(|&t| t as f64).collect();
        let (mt, st) = mean_sd(&t);
        Ok(Self {
            target_mean: ma,
            target_sd: sa.max(target_floor),
            horizon_mean: mt,
            horizon_sd: st.max(horizon_floor),
        })
    }

    /// `(a − μ_a)²/(2σ_a²) + (T − μ_T)²/(2σ_T²)`.
    pub fn energy(&self, target: f64, horizon: usize) -> f64 {
        0.5 * ((target - self.target_mean) / self.target_sd).powi(2)
            + 0.5 * ((horizon as f64 - self.horizon_mean) / self.horizon_sd).powi(2)
    }
}

/// Sample mean and standard deviation (n − 1; 0 for one value).
fn mean_sd(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    let v = if x.len() > 1 {
        x.iter().map(|a| (a - m).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (m, v.sqrt())
}

/// Settings of the DOC-based inference.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IntentSettings {
    /// Target search range `[min, max]` (m); it must overlap the model's reach along the axis
    /// and is clipped to it.
    pub target_range: (f64, f64),
    /// Horizon search range `[T_min, T_max]` (knots); `T_min` is raised to K (at least one
    /// unobserved knot) and to the number of weight windows.
    pub horizon_range: (usize, usize),
    /// Stride of the coarse grid over T (knots). Default 4.
    pub coarse_stride: usize,
    /// Gauss–Newton iterations per horizon of the coarse grid. Default 3.
    pub coarse_iterations: usize,
    /// τ (s): velocities enter the misfit as `τ·v` (rad). Default 0.1 s.
    pub velocity_scale: f64,
    /// τ_c (s): the residual's correlation time, which sets the effective number of
    /// independent residual entries `m_e` (module doc); 0 counts every entry. Default 0.2 s:
    /// the time scale of the angle drift of recorded reaches (a spline through knots every
    /// ≈ 0.2 s in `shared/devset` and the realistic simulator); the arm's mismatch is
    /// correlated longer still. Without a prior it does not move the estimate (only σ̂); with
    /// one it weighs the observed part against the prior (`moirl infer --correlation-time`:
    /// 0.1 → 0.2 s moved the realistic set's remainder RMSE at 0.8 from 0.35° to 0.29° and left
    /// the devset's within ±0.06° and ±0.05 cm).
    pub correlation_time: f64,
    /// Optional prior over target and horizon (module doc); None: the least-squares fit.
    pub prior: Option<IntentPrior>,
    /// Gauss–Newton iterations per horizon of the fine search. Default 10.
    pub max_iterations: usize,
    /// GN stops when the target step is below this (m). Default 1e-6.
    pub step_tolerance: f64,
    /// Fewest observed samples (onset included). Default 3.
    pub min_samples: usize,
    /// Half-width of the streaming window over T (knots). Default 2.
    pub stream_window: usize,
    /// Solves per streaming update beyond the best horizon's (module doc): a new horizon when
    /// the best sits on the window's edge (always made), else re-solves of the stalest other
    /// fits. Default 0: one solve per update, two when the window grows.
    pub stream_refresh: usize,
    /// Floor of the misfit per residual entry (rad²), so that a noiseless fit gives finite
    /// numbers: `ln S` is taken of `max(S, m·floor)`. Default 1e-10.
    pub variance_floor: f64,
    /// How the predicted completion (knots K…T) is made from the estimate. Default
    /// [`Completion::Replan`] (one more solve per estimate and per streaming update).
    #[serde(default)]
    pub completion: Completion,
}

/// How the completion of an estimate is predicted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Completion {
    /// The DOC solution at the estimate (target â, horizon T̂) from the start posture, knots
    /// K…T̂ of it: the reach the cost predicts from the onset.
    Fit,
    /// The optimal continuation from where the arm is: the DOC over knots K−1…T̂ (T̂ − K + 1
    /// running knots) started at the last observed sample `(q_{K−1}, v_{K−1})` with the fit's
    /// previous torque `p_{K−1}`, the weights of the estimate's schedule at those knots (one
    /// window per knot, `w_j = W[⌊(K−1+j)·N_w/T̂⌋]`), the same target and end condition. By
    /// Bellman's principle it is the fit's own tail when the observation lies on the fit; it
    /// differs by starting from the observed state (as a conditioned ProMP does). Falls back to
    /// [`Completion::Fit`] when that solve does not converge (e.g. an observed state outside
    /// the model's bounds).
    #[default]
    Replan,
}

impl Default for IntentSettings {
    fn default() -> Self {
        Self {
            target_range: (0.0, 1.0),
            horizon_range: (2, 200),
            coarse_stride: 4,
            coarse_iterations: 3,
            velocity_scale: 0.1,
            correlation_time: 0.2,
            prior: None,
            max_iterations: 10,
            step_tolerance: 1e-6,
            min_samples: 3,
            stream_window: 2,
            stream_refresh: 0,
            variance_floor: 1e-10,
            completion: Completion::Replan,
        }
    }
}

/// How an estimate ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IntentStatus {
    /// GN converged at the chosen horizon, inside both search ranges (streaming: the update's
    /// step was below 100 × the step tolerance).
    Converged,
    /// GN hit its iteration limit at the chosen horizon.
    MaxIterations,
    /// The estimate lies on an edge of the target or horizon range (the optimum may be beyond).
    AtRangeEdge,
}

/// The DOC-based estimate.
#[derive(Clone, Debug)]
pub struct IntentEstimate {
    /// Target, duration and completion (the DOC solution at the estimate).
    pub prediction: Prediction,
    /// Misfit S at the estimate (rad²).
    pub misfit: f64,
    /// Objective J at the estimate (module doc; nats).
    pub objective: f64,
    /// Residual variance per entry S/m (rad²), floored.
    pub residual_variance: f64,
    /// How it ended.
    pub status: IntentStatus,
    /// DOC solves spent.
    pub solves: usize,
    /// The DOC solution at the estimate (full state (q, v, p) and controls).
    pub trajectory: Trajectory,
}

/// The problem template and solver of the inference. The template is an [`OcpProblem`] whose
/// horizon and target value are overwritten for each candidate; its start posture must be the
/// observed one (knot 0).
pub struct DocInference<'a> {
    problem: OcpProblem,
    solver: &'a dyn OcpSolver,
    settings: IntentSettings,
    sensitivity: SensitivitySettings,
}

/// One Gauss–Newton fit at a fixed horizon.
#[derive(Clone)]
struct Fit {
    horizon: usize,
    target: f64,
    misfit: f64,
    /// J at (target, horizon).
    objective: f64,
    /// GN curvature H of J in the target.
    hessian: f64,
    converged: bool,
    trajectory: Trajectory,
    /// ∂r/∂a over knots 1…T (2·nv entries per knot, the residual's layout), at `trajectory`.
    jacobian: Vec<f64>,
}

impl<'a> DocInference<'a> {
    /// Checks the settings against the template: the target range finite, non-empty and
    /// overlapping the reach of the constrained frame along its axis (it is clipped to it), the
    /// horizon range non-empty.
    pub fn new(
        problem: OcpProblem,
        solver: &'a dyn OcpSolver,
        mut settings: IntentSettings,
    ) -> Result<Self, IntentError> {
        let (lo, hi) = settings.target_range;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(IntentError::TargetRange {
                reason: format!("[{lo}, {hi}] m is not a finite, non-empty interval"),
            });
        }
        if problem.target.axes.len() != 1 || problem.target.values.len() != 1 {
            return Err(IntentError::TargetRange {
                reason: format!(
                    "the DOC fixes {} target coordinates: intent inference searches one",
                    problem.target.axes.len()
                ),
            });
        }
        let model = problem.dynamics.model();
        let (rmin, rmax) = reach_along(model, problem.target.frame_id, problem.target.axes[0]);
        if hi <= rmin || lo >= rmax {
            return Err(IntentError::TargetRange {
                reason: format!(
                    "[{lo}, {hi}] m lies outside the reach of frame '{}' along axis {} ([{rmin:.3}, {rmax:.3}] m)",
                    problem.target.frame, problem.target.axes[0]
                ),
            });
        }
        settings.target_range = (lo.max(rmin), hi.min(rmax));
        let (tmin, tmax) = settings.horizon_range;
        if tmin > tmax || tmax == 0 {
            return Err(IntentError::HorizonRange {
                reason: format!("[{tmin}, {tmax}] knots is empty"),
            });
        }
        if settings.min_samples < 2 {
            settings.min_samples = 2;
        }
        if !(settings.correlation_time >= 0.0 && settings.correlation_time.is_finite()) {
            return Err(IntentError::Observation {
                reason: format!(
                    "correlation_time = {} s is not a non-negative time",
                    settings.correlation_time
                ),
            });
        }
        if let Some(p) = &settings.prior {
            let ok = [p.target_mean, p.horizon_mean]
                .iter()
                .all(|x| x.is_finite())
                && p.target_sd > 0.0
                && p.horizon_sd > 0.0
                && p.target_sd.is_finite()
                && p.horizon_sd.is_finite();
            if !ok {
                return Err(IntentError::Training {
                    reason: format!("prior {p:?}: finite means and positive deviations needed"),
                });
            }
        }
        Ok(Self {
            problem,
            solver,
            settings,
            sensitivity: SensitivitySettings::default(),
        })
    }

    /// The settings in use (target range clipped to the reach).
    pub fn settings(&self) -> &IntentSettings {
        &self.settings
    }

    /// The template problem.
    pub fn problem(&self) -> &OcpProblem {
        &self.problem
    }

    fn horizons(&self, obs: &Observation) -> Result<(usize, usize), IntentError> {
        let nv = self.problem.q0.len();
        obs.check(nv, self.settings.min_samples)?;
        if obs.q[0]
            .iter()
            .zip(&self.problem.q0)
            .any(|(a, b)| (a - b).abs() > 1e-9)
        {
            return Err(IntentError::Observation {
                reason: "the first sample is not the template's start posture q0".into(),
            });
        }
        if (obs.dt - self.problem.dynamics.dt()).abs() > 1e-9 * obs.dt {
            return Err(IntentError::Observation {
                reason: format!(
                    "dt = {} s differs from the model's {} s",
                    obs.dt,
                    self.problem.dynamics.dt()
                ),
            });
        }
        let (tmin, mut tmax) = self.settings.horizon_range;
        if let Some(p) = &self.settings.prior {
            // beyond 4 σ_T the prior costs more than 8 nats: not searched
            let (a, b) = (
                p.horizon_mean - 4.0 * p.horizon_sd,
                p.horizon_mean + 4.0 * p.horizon_sd,
            );
            let (a, b) = (a.max(0.0).floor() as usize, b.max(0.0).ceil() as usize);
            if a <= tmax && b >= tmin {
                tmax = tmax.min(b.max(obs.len()));
                let lo = tmin.max(a);
                return self.horizon_bounds(obs, lo, tmax);
            }
        }
        self.horizon_bounds(obs, tmin, tmax)
    }

    /// `[max(T_min, K, N_w), T_max]`, or an error when empty.
    fn horizon_bounds(
        &self,
        obs: &Observation,
        tmin: usize,
        tmax: usize,
    ) -> Result<(usize, usize), IntentError> {
        let lo = tmin.max(obs.len()).max(self.problem.weights.n_windows());
        if lo > tmax {
            return Err(IntentError::HorizonRange {
                reason: format!(
                    "{} samples observed need T ≥ {lo} knots, beyond T_max = {tmax}",
                    obs.len()
                ),
            });
        }
        Ok((lo, tmax))
    }

    /// Residual r of the first K knots of `xs` against `obs` (2·nv entries per knot 1…K−1).
    fn residual(&self, xs: &[DVector<f64>], obs: &Observation) -> Vec<f64> {
        let nv = self.problem.q0.len();
        let tau = self.settings.velocity_scale;
        let mut r = Vec::with_capacity(2 * nv * obs.len());
        for k in 1..obs.len() {
            for j in 0..nv {
                r.push(xs[k][j] - obs.q[k][j]);
            }
            for j in 0..nv {
                r.push(tau * (xs[k][nv + j] - obs.v[k][j]));
            }
        }
        r
    }

    /// Effective number of independent residual entries m_e of K samples (module doc).
    fn effective_count(&self, k_obs: usize) -> f64 {
        let nv = self.problem.q0.len() as f64;
        let m = 2.0 * nv * k_obs.saturating_sub(1) as f64;
        let tc = self.settings.correlation_time;
        if tc <= 0.0 {
            return m.max(1.0);
        }
        let span = k_obs.saturating_sub(1) as f64 * self.problem.dynamics.dt();
        (nv * (span / tc).max(1.0)).min(m).max(1.0)
    }

    /// J(a, T) of a misfit S over K samples (module doc).
    fn objective(&self, misfit: f64, target: f64, horizon: usize, k_obs: usize) -> f64 {
        let nv = self.problem.q0.len() as f64;
        let m = 2.0 * nv * k_obs.saturating_sub(1) as f64;
        let floor = m.max(1.0) * self.settings.variance_floor;
        let data = 0.5 * self.effective_count(k_obs) * misfit.max(floor).ln();
        data + self
            .settings
            .prior
            .as_ref()
            .map_or(0.0, |p| p.energy(target, horizon))
    }

    /// Gradient g and GN curvature H of J in the target from r, J (first m entries) and S.
    fn gn_terms(&self, jac: &[f64], r: &[f64], misfit: f64, target: f64) -> (f64, f64) {
        let k_obs = r.len() / (2 * self.problem.q0.len()) + 1;
        let floor = (r.len().max(1) as f64) * self.settings.variance_floor;
        let w = self.effective_count(k_obs) / misfit.max(floor);
        let jtj: f64 = jac.iter().take(r.len()).map(|x| x * x).sum();
        let jtr: f64 = jac.iter().zip(r).map(|(a, b)| a * b).sum();
        let (mut g, mut h) = (w * jtr, w * jtj);
        if let Some(p) = &self.settings.prior {
            g += (target - p.target_mean) / p.target_sd.powi(2);
            h += 1.0 / p.target_sd.powi(2);
        }
        (g, h)
    }

    /// Solves the DOC at (target, T); None unless converged.
    fn solve(
        &mut self,
        horizon: usize,
        target: f64,
        warm: Option<&Trajectory>,
        solves: &mut usize,
    ) -> Option<Trajectory> {
        self.problem.horizon = horizon;
        self.problem.target.values[0] = target;
        let warm = warm.map(|w| {
            if w.us.len() == horizon {
                w.clone()
            } else {
                let mut t = Trajectory {
                    xs: resample(&w.xs, horizon + 1),
                    us: resample(&w.us, horizon),
                };
                t.xs[0] = DVector::from_vec(self.problem.initial_state());
                t
            }
        });
        *solves += 1;
        let sol = self.solver.solve(&self.problem, warm.as_ref(), &mut |_| {});
        if sol.status == SolveStatus::Converged {
            return Some(sol.trajectory);
        }
        if warm.is_some() {
            // a poor warm start must not lose the candidate: once more from the default guess
            *solves += 1;
            let sol = self.solver.solve(&self.problem, None, &mut |_| {});
            if sol.status == SolveStatus::Converged {
                return Some(sol.trajectory);
            }
        }
        None
    }

    /// ∂r/∂a over knots 1…T at the solution (the residual's layout, 2·nv entries per knot):
    /// the exact target tangent, or a central difference of two re-solves when the sensitivity
    /// is unavailable (e.g. a weakly active bound made the KKT singular).
    fn jacobian(
        &mut self,
        horizon: usize,
        target: f64,
        traj: &Trajectory,
        solves: &mut usize,
    ) -> Option<Vec<f64>> {
        self.problem.horizon = horizon;
        self.problem.target.values[0] = target;
        let nv = self.problem.q0.len();
        let tau = self.settings.velocity_scale;
        let layout = |xs: &dyn Fn(usize, usize) -> f64| -> Vec<f64> {
            let mut j = Vec::with_capacity(2 * nv * horizon);
            for k in 1..=horizon {
                for i in 0..nv {
                    j.push(xs(k, i));
                }
                for i in 0..nv {
                    j.push(tau * xs(k, nv + i));
                }
            }
            j
        };
        let solution = crate::ocp::OcpSolution {
            status: SolveStatus::Converged,
            iterations: 0,
            cost: 0.0,
            kkt: Default::default(),
            trajectory: traj.clone(),
            terminal_multipliers: Vec::new(),
        };
        let exact = SolutionSensitivity::new(&self.problem, &solution, &self.sensitivity)
            .and_then(|s| s.tangent(Parameter::Target { coordinate: 0 }));
        if let Ok(t) = exact {
            return Some(layout(&|k, i| t.xs[k][i]));
        }
        let h = 1e-4;
        let plus = self.solve(horizon, target + h, Some(traj), solves)?;
        let minus = self.solve(horizon, target - h, Some(traj), solves)?;
        Some(layout(&|k, i| (plus.xs[k][i] - minus.xs[k][i]) / (2.0 * h)))
    }

    /// Gauss–Newton on J over the target at a fixed horizon, from `target0`, at most
    /// `iterations` steps.
    fn fit_at(
        &mut self,
        horizon: usize,
        target0: f64,
        warm: Option<&Trajectory>,
        obs: &Observation,
        iterations: usize,
        solves: &mut usize,
    ) -> Option<Fit> {
        let (lo, hi) = self.settings.target_range;
        let k_obs = obs.len();
        let mut a = target0.clamp(lo, hi);
        let mut traj = self.solve(horizon, a, warm, solves)?;
        let mut r = self.residual(&traj.xs, obs);
        let mut s: f64 = r.iter().map(|x| x * x).sum();
        let mut j_obj = self.objective(s, a, horizon, k_obs);
        let mut jac = self.jacobian(horizon, a, &traj, solves)?;
        let mut hess = 0.0;
        let mut converged = false;
        for _ in 0..iterations.max(1) {
            let (g, h) = self.gn_terms(&jac, &r, s, a);
            hess = h;
            if h <= 0.0 || !h.is_finite() {
                break;
            }
            let full = -g / h;
            if full.abs() < self.settings.step_tolerance {
                converged = true;
                break;
            }
            let mut step = full;
            let mut accepted = false;
            for _ in 0..6 {
                let trial = (a + step).clamp(lo, hi);
                if (trial - a).abs() < self.settings.step_tolerance {
                    break;
                }
                if let Some(t) = self.solve(horizon, trial, Some(&traj), solves) {
                    let rt = self.residual(&t.xs, obs);
                    let st: f64 = rt.iter().map(|x| x * x).sum();
                    let jt = self.objective(st, trial, horizon, k_obs);
                    if jt <= j_obj {
                        a = trial;
                        traj = t;
                        r = rt;
                        s = st;
                        j_obj = jt;
                        accepted = true;
                        break;
                    }
                }
                step *= 0.5;
            }
            if !accepted {
                converged = true;
                break;
            }
            jac = self.jacobian(horizon, a, &traj, solves)?;
        }
        if !converged {
            // the curvature at the final point
            hess = self.gn_terms(&jac, &r, s, a).1;
        }
        Some(Fit {
            horizon,
            target: a,
            misfit: s,
            objective: j_obj,
            hessian: hess,
            converged,
            trajectory: traj,
            jacobian: jac,
        })
    }

    /// Fits every horizon in `list` (GN from the best target so far), keeping the best by J.
    #[allow(clippy::too_many_arguments)]
    fn scan(
        &mut self,
        list: impl IntoIterator<Item = usize>,
        target0: f64,
        mut warm: Option<Trajectory>,
        obs: &Observation,
        iterations: usize,
        best: &mut Option<Fit>,
        solves: &mut usize,
    ) {
        let mut a0 = target0;
        for t in list {
            if best.as_ref().is_some_and(|b| b.horizon == t) {
                continue;
            }
            if let Some(fit) = self.fit_at(t, a0, warm.as_ref(), obs, iterations, solves) {
                a0 = fit.target;
                warm = Some(fit.trajectory.clone());
                if best.as_ref().is_none_or(|b| fit.objective < b.objective) {
                    *best = Some(fit);
                }
            }
        }
    }

    /// The optimal continuation of `fit` from the last observed sample ([`Completion::Replan`]):
    /// the states at knots K−1…T̂ (the first is the observed one), or None when the solve fails.
    fn replan(
        &mut self,
        fit: &Fit,
        obs: &Observation,
        solves: &mut usize,
    ) -> Option<Vec<DVector<f64>>> {
        let nv = self.problem.q0.len();
        let k = obs.len().checked_sub(1)?;
        let t = fit.horizon;
        if k == 0 || k >= t || fit.trajectory.xs.len() != t + 1 {
            return None;
        }
        let full = self.problem.weights.clone();
        let windows = (0..t - k)
            .map(|j| full.windows[full.window_of(k + j, t)].clone())
            .collect();
        let saved = (
            std::mem::replace(
                &mut self.problem.weights,
                WeightSchedule {
                    features: full.features.clone(),
                    windows,
                },
            ),
            std::mem::replace(&mut self.problem.q0, obs.q[k].clone()),
            std::mem::replace(&mut self.problem.v0, obs.v[k].clone()),
            std::mem::replace(
                &mut self.problem.u_init,
                fit.trajectory.xs[k].as_slice()[2 * nv..3 * nv].to_vec(),
            ),
        );
        self.problem.horizon = t - k;
        self.problem.target.values[0] = fit.target;
        let mut warm = Trajectory {
            xs: fit.trajectory.xs[k..].to_vec(),
            us: fit.trajectory.us[k..].to_vec(),
        };
        warm.xs[0] = DVector::from_vec(self.problem.initial_state());
        *solves += 1;
        let mut sol = self.solver.solve(&self.problem, Some(&warm), &mut |_| {});
        if sol.status != SolveStatus::Converged {
            // a poor warm start must not lose the continuation: once more from the default guess
            *solves += 1;
            sol = self.solver.solve(&self.problem, None, &mut |_| {});
        }
        (
            self.problem.weights,
            self.problem.q0,
            self.problem.v0,
            self.problem.u_init,
        ) = saved;
        self.problem.horizon = t;
        (sol.status == SolveStatus::Converged).then_some(sol.trajectory.xs)
    }

    fn finish(
        &mut self,
        fit: Fit,
        obs: &Observation,
        range: (usize, usize),
        mut solves: usize,
    ) -> IntentEstimate {
        let nv = self.problem.q0.len();
        let m = 2 * nv * (obs.len() - 1);
        let variance = (fit.misfit / m.max(1) as f64).max(self.settings.variance_floor);
        let sigma = if fit.hessian > 0.0 && fit.hessian.is_finite() {
            1.0 / fit.hessian.sqrt()
        } else {
            f64::INFINITY
        };
        let (lo, hi) = self.settings.target_range;
        let tol = 1e-6;
        let edge = fit.target <= lo + tol
            || fit.target >= hi - tol
            || (fit.horizon == range.1 && range.0 < range.1);
        let status = if edge {
            IntentStatus::AtRangeEdge
        } else if fit.converged {
            IntentStatus::Converged
        } else {
            IntentStatus::MaxIterations
        };
        let mut q: Vec<Vec<f64>> = fit
            .trajectory
            .xs
            .iter()
            .map(|x| x.as_slice()[..nv].to_vec())
            .collect();
        let mut v: Vec<Vec<f64>> = fit
            .trajectory
            .xs
            .iter()
            .map(|x| x.as_slice()[nv..2 * nv].to_vec())
            .collect();
        if self.settings.completion == Completion::Replan {
            if let Some(tail) = self.replan(&fit, obs, &mut solves) {
                let k = obs.len() - 1;
                q.truncate(k);
                v.truncate(k);
                q.extend(tail.iter().map(|x| x.as_slice()[..nv].to_vec()));
                v.extend(tail.iter().map(|x| x.as_slice()[nv..2 * nv].to_vec()));
            }
        }
        IntentEstimate {
            prediction: Prediction {
                target: fit.target,
                target_sigma: sigma,
                horizon: fit.horizon,
                end_time_s: fit.horizon as f64 * obs.dt,
                q,
                v,
            },
            misfit: fit.misfit,
            objective: fit.objective,
            residual_variance: variance,
            status,
            solves,
            trajectory: fit.trajectory,
        }
    }

    /// The starting target of a search: the prior's mean, else the middle of the range.
    fn initial_target(&self) -> f64 {
        let (lo, hi) = self.settings.target_range;
        self.settings
            .prior
            .as_ref()
            .map_or(0.5 * (lo + hi), |p| p.target_mean.clamp(lo, hi))
    }

    /// Coarse grid then every knot around the best coarse horizon; returns the best fit and
    /// every fine-search fit (for the streaming window).
    fn search(
        &mut self,
        obs: &Observation,
        range: (usize, usize),
        solves: &mut usize,
    ) -> Option<(Fit, Vec<Fit>)> {
        let stride = self.settings.coarse_stride.max(1);
        let mut best = None;
        let coarse: Vec<usize> = (range.0..=range.1)
            .step_by(stride)
            .chain([range.1])
            .collect();
        let a0 = self.initial_target();
        let it = self.settings.coarse_iterations;
        self.scan(coarse, a0, None, obs, it, &mut best, solves);
        let centre = best.as_ref()?.clone();
        // the fine search re-fits the centre to convergence, then outward from it
        let it = self.settings.max_iterations;
        let c = self.fit_at(
            centre.horizon,
            centre.target,
            Some(&centre.trajectory),
            obs,
            it,
            solves,
        )?;
        let mut fits = vec![c.clone()];
        let half = (stride - 1).max(self.settings.stream_window);
        let lo = c.horizon.saturating_sub(half).max(range.0);
        let hi = (c.horizon + half).min(range.1);
        for side in [
            (lo..c.horizon).rev().collect::<Vec<_>>(),
            (c.horizon + 1..=hi).collect(),
        ] {
            let mut prev = c.clone();
            for t in side {
                if let Some(f) =
                    self.fit_at(t, prev.target, Some(&prev.trajectory), obs, it, solves)
                {
                    fits.push(f.clone());
                    prev = f;
                }
            }
        }
        let best = fits
            .iter()
            .min_by(|a, b| a.objective.total_cmp(&b.objective))?
            .clone();
        Some((best, fits))
    }

    /// Estimates target, duration and completion from the observed samples (module doc).
    pub fn estimate(&mut self, obs: &Observation) -> Result<IntentEstimate, IntentError> {
        self.estimate_with_fits(obs).map(|(e, _)| e)
    }

    fn estimate_with_fits(
        &mut self,
        obs: &Observation,
    ) -> Result<(IntentEstimate, Vec<Fit>), IntentError> {
        let range = self.horizons(obs)?;
        let (lo, hi) = self.settings.target_range;
        let mut solves = 0;
        let (best, fits) =
            self.search(obs, range, &mut solves)
                .ok_or_else(|| IntentError::NoFit {
                    reason: format!(
                    "no DOC solve converged for T in [{}, {}] knots and targets in [{lo:.3}, {hi:.3}] m ({solves} solves)",
                    range.0, range.1
                ),
                })?;
        Ok((self.finish(best, obs, range, solves), fits))
    }

    /// Profile objective `min_T J(c, T)` of a fixed target `c` (coarse-then-fine search over T).
    fn profile_objective(
        &mut self,
        obs: &Observation,
        range: (usize, usize),
        c: f64,
    ) -> Option<f64> {
        let stride = self.settings.coarse_stride.max(1);
        let mut solves = 0;
        let k_obs = obs.len();
        let mut eval = |this: &mut Self, t: usize, warm: Option<&Trajectory>| {
            this.solve(t, c, warm, &mut solves).map(|tr| {
                let s: f64 = this.residual(&tr.xs, obs).iter().map(|x| x * x).sum();
                (this.objective(s, c, t, k_obs), tr)
            })
        };
        let mut best: Option<(usize, f64, Trajectory)> = None;
        let mut warm: Option<Trajectory> = None;
        for t in (range.0..=range.1).step_by(stride).chain([range.1]) {
            if let Some((s, tr)) = eval(self, t, warm.as_ref()) {
                warm = Some(tr.clone());
                if best.as_ref().is_none_or(|b| s < b.1) {
                    best = Some((t, s, tr));
                }
            }
        }
        let (tc, _, trc) = best.clone()?;
        let lo = tc.saturating_sub(stride - 1).max(range.0);
        let hi = (tc + stride - 1).min(range.1);
        for t in lo..=hi {
            if t == tc {
                continue;
            }
            if let Some((s, tr)) = eval(self, t, Some(&trc)) {
                if best.as_ref().is_none_or(|b| s < b.1) {
                    best = Some((t, s, tr));
                }
            }
        }
        best.map(|b| b.1)
    }

    /// Posterior over candidate targets, `P(c) ∝ exp(−min_T J(c, T))` (module doc; with the
    /// settings' prior, if any, and the effective count m_e). A candidate whose DOC solves never
    /// converge gets probability 0; if none converges, an error.
    pub fn posterior(
        &mut self,
        obs: &Observation,
        candidates: &[f64],
    ) -> Result<Vec<f64>, IntentError> {
        let range = self.horizons(obs)?;
        if candidates.is_empty() || candidates.iter().any(|c| !c.is_finite()) {
            return Err(IntentError::TargetRange {
                reason: "the candidate targets must be a non-empty list of finite values".into(),
            });
        }
        let logs: Vec<Option<f64>> = candidates
            .iter()
            .map(|&c| self.profile_objective(obs, range, c).map(|j| -j))
            .collect();
        let max = logs
            .iter()
            .flatten()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        if !max.is_finite() {
            return Err(IntentError::NoFit {
                reason: "no candidate target gave a converged DOC solution".into(),
            });
        }
        let w: Vec<f64> = logs
            .iter()
            .map(|l| l.map_or(0.0, |l| (l - max).exp()))
            .collect();
        let total: f64 = w.iter().sum();
        Ok(w.iter().map(|x| x / total).collect())
    }
}

/// One-sample-at-a-time DOC inference (module doc): a window of fits around the best horizon,
/// updated by linearised Gauss–Newton steps and a few warm-started solves per sample.
pub struct StreamingEstimator<'a> {
    inference: DocInference<'a>,
    observed: Observation,
    /// The window's fits and the samples since each was last solved.
    window: Vec<(Fit, usize)>,
    last: Option<IntentEstimate>,
}

impl<'a> StreamingEstimator<'a> {
    /// Starts from the onset sample `(q0, 0)` of the template.
    pub fn new(inference: DocInference<'a>) -> Self {
        let q0 = inference.problem.q0.clone();
        let nv = q0.len();
        let dt = inference.problem.dynamics.dt();
        Self {
            inference,
            observed: Observation {
                dt,
                q: vec![q0],
                v: vec![vec![0.0; nv]],
            },
            window: Vec::new(),
            last: None,
        }
    }

    /// The samples so far.
    pub fn observed(&self) -> &Observation {
        &self.observed
    }

    /// The latest estimate.
    pub fn last(&self) -> Option<&IntentEstimate> {
        self.last.as_ref()
    }

    /// The horizons of the current window (knots), ascending.
    pub fn window_horizons(&self) -> Vec<usize> {
        let mut t: Vec<usize> = self.window.iter().map(|(f, _)| f.horizon).collect();
        t.sort_unstable();
        t
    }

    /// A full search (the first estimate, or when the window has no horizon left).
    fn restart(&mut self) -> Result<Option<&IntentEstimate>, IntentError> {
        let (est, fits) = self.inference.estimate_with_fits(&self.observed)?;
        let w = self.inference.settings.stream_window.max(1);
        let t = est.prediction.horizon;
        self.window = fits
            .into_iter()
            .filter(|f| f.horizon.abs_diff(t) <= w)
            .map(|f| (f, 0))
            .collect();
        self.last = Some(est);
        Ok(self.last.as_ref())
    }

    /// The linearised GN step of a fit on the current observation: the new target and the
    /// predicted objective there (the tangent covers the new knots).
    fn linearised(&self, fit: &Fit) -> (f64, f64) {
        let inf = &self.inference;
        let obs = &self.observed;
        let k_obs = obs.len();
        let r = inf.residual(&fit.trajectory.xs, obs);
        let s: f64 = r.iter().map(|x| x * x).sum();
        let here = inf.objective(s, fit.target, fit.horizon, k_obs);
        let (g, h) = inf.gn_terms(&fit.jacobian, &r, s, fit.target);
        if !(h > 0.0 && h.is_finite()) {
            return (fit.target, here);
        }
        let (lo, hi) = inf.settings.target_range;
        let a = (fit.target - g / h).clamp(lo, hi);
        let d = a - fit.target;
        let s_new: f64 = r
            .iter()
            .zip(&fit.jacobian)
            .map(|(ri, ji)| (ri + ji * d).powi(2))
            .sum();
        let there = inf.objective(s_new, a, fit.horizon, k_obs);
        if there < here {
            (a, there)
        } else {
            (fit.target, here)
        }
    }

    /// Solves at (target, horizon) warm-started from `warm` and computes the fit's tangent.
    fn solve_fit(
        &mut self,
        horizon: usize,
        target: f64,
        warm: &Trajectory,
        previous: f64,
        solves: &mut usize,
    ) -> Option<Fit> {
        let inf = &mut self.inference;
        let traj = inf.solve(horizon, target, Some(warm), solves)?;
        let jacobian = inf.jacobian(horizon, target, &traj, solves)?;
        let r = inf.residual(&traj.xs, &self.observed);
        let s: f64 = r.iter().map(|x| x * x).sum();
        let objective = inf.objective(s, target, horizon, self.observed.len());
        let hessian = inf.gn_terms(&jacobian, &r, s, target).1;
        Some(Fit {
            horizon,
            target,
            misfit: s,
            objective,
            hessian,
            converged: (target - previous).abs() <= 100.0 * inf.settings.step_tolerance,
            trajectory: traj,
            jacobian,
        })
    }

    /// Adds sample `(q, v)` and updates the estimate (module doc): None while fewer than
    /// [`IntentSettings::min_samples`] are in; the first estimate is a full search.
    pub fn push(&mut self, q: &[f64], v: &[f64]) -> Result<Option<&IntentEstimate>, IntentError> {
        self.observed.q.push(q.to_vec());
        self.observed.v.push(v.to_vec());
        let nv = self.inference.problem.q0.len();
        if self.observed.len() < self.inference.settings.min_samples {
            self.observed.check(nv, 1)?;
            return Ok(None);
        }
        let range = self.inference.horizons(&self.observed)?;
        self.window
            .retain(|(f, _)| f.horizon >= range.0 && f.horizon <= range.1);
        if self.window.is_empty() {
            return self.restart();
        }
        let steps: Vec<(f64, f64)> = self
            .window
            .iter()
            .map(|(f, _)| self.linearised(f))
            .collect();
        let best = (0..steps.len())
            .min_by(|&i, &j| steps[i].1.total_cmp(&steps[j].1))
            .expect("non-empty window");
        let mut solves = 0;
        for (_, age) in &mut self.window {
            *age += 1;
        }
        let (old, _) = self.window[best].clone();
        match self.solve_fit(
            old.horizon,
            steps[best].0,
            &old.trajectory,
            old.target,
            &mut solves,
        ) {
            Some(f) => self.window[best] = (f, 0),
            None => return self.restart(),
        }
        let (lo_t, hi_t) = {
            let t = self.window_horizons();
            (t[0], t[t.len() - 1])
        };
        // the window grows when its best horizon sits on its edge
        let centre = self.window[best].0.clone();
        let grow = if centre.horizon == hi_t && hi_t < range.1 {
            Some(hi_t + 1)
        } else if centre.horizon == lo_t && lo_t > range.0 {
            Some(lo_t - 1)
        } else {
            None
        };
        let mut budget = self.inference.settings.stream_refresh;
        if let Some(t) = grow.filter(|t| !self.window.iter().any(|(f, _)| f.horizon == *t)) {
            if let Some(f) =
                self.solve_fit(t, centre.target, &centre.trajectory, f64::NAN, &mut solves)
            {
                self.window.push((f, 0));
            }
            budget = budget.saturating_sub(1);
        }
        // then the stalest other fits, at their linearised targets
        for _ in 0..budget {
            let stale = (0..self.window.len())
                .filter(|&i| self.window[i].1 > 0)
                .max_by_key(|&i| self.window[i].1);
            let Some(i) = stale else { break };
            let (f, _) = self.window[i].clone();
            let (a, _) = self.linearised(&f);
            match self.solve_fit(f.horizon, a, &f.trajectory, f.target, &mut solves) {
                Some(g) => self.window[i] = (g, 0),
                None => self.window[i].1 = 0,
            }
        }
        // the best freshly solved fit is the estimate; the window follows it
        let chosen = self
            .window
            .iter()
            .filter(|(_, age)| *age == 0)
            .min_by(|a, b| a.0.objective.total_cmp(&b.0.objective))
            .map(|(f, _)| f.clone())
            .expect("the best fit was solved");
        let w = self.inference.settings.stream_window.max(1);
        self.window
            .retain(|(f, _)| f.horizon.abs_diff(chosen.horizon) <= w);
        self.last = Some(self.inference.finish(chosen, &self.observed, range, solves));
        Ok(self.last.as_ref())
    }
}
