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
//! with τ = [`IntentSettings::velocity_scale`] (s). For each T, `a` minimises S by Gauss–Newton,
//! `a ← a − (JᵀJ)⁻¹Jᵀr` with the residual `r` and its exact derivative `J = ∂r/∂a` from the
//! target tangent of [`SolutionSensitivity`] (halving a step that does not decrease S; `a`
//! kept in the search range). T is searched over knots in `[max(T_min, K, N_w), T_max]`
//! ([`IntentSettings::horizon_range`]): a coarse grid of stride
//! [`IntentSettings::coarse_stride`], then every knot around the best coarse one. The estimate is
//! the (a, T) of least S; its uncertainty `σ_a = √(σ²/JᵀJ)` with the residual variance
//! `σ² = S/(m − 2)` over the `m` residual entries (two parameters fitted).
//!
//! [`posterior`] weighs a discrete set of candidate targets by the Gaussian likelihood of their
//! profile misfit `S_c = min_T S(c, T)`: `P(c) ∝ exp(−S_c / 2σ²)`, normalised.
//!
//! [`StreamingEstimator`] adds one sample at a time and re-fits warm-started from the previous
//! estimate: T searched only in a window of ± [`IntentSettings::stream_window`] knots around the
//! previous T (moved while the best T is at its edge), GN from the previous target and the
//! previous solution as the solver's warm start.

use super::{reach_along, resample, IntentError, Observation, Prediction};
use crate::ocp::sensitivity::{Parameter, SensitivitySettings, SolutionSensitivity};
use crate::ocp::{OcpProblem, OcpSolver, SolveStatus, Trajectory};
use nalgebra::DVector;
use serde::{Deserialize, Serialize};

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
    /// τ (s): velocities enter the misfit as `τ·v` (rad). Default 0.1 s.
    pub velocity_scale: f64,
    /// Gauss–Newton iterations per horizon. Default 10.
    pub max_iterations: usize,
    /// GN stops when the target step is below this (m). Default 1e-7.
    pub step_tolerance: f64,
    /// Fewest observed samples (onset included). Default 3.
    pub min_samples: usize,
    /// Half-width of the streaming search window over T (knots). Default 2.
    pub stream_window: usize,
    /// Floor of the residual variance σ² (rad²) in the posterior and σ_a, so that a noiseless
    /// fit gives finite numbers. Default 1e-10.
    pub variance_floor: f64,
}

impl Default for IntentSettings {
    fn default() -> Self {
        Self {
            target_range: (0.0, 1.0),
            horizon_range: (2, 200),
            coarse_stride: 4,
            velocity_scale: 0.1,
            max_iterations: 10,
            step_tolerance: 1e-7,
            min_samples: 3,
            stream_window: 2,
            variance_floor: 1e-10,
        }
    }
}

/// How an estimate ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IntentStatus {
    /// GN converged at the chosen horizon, inside both search ranges.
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
    /// Residual variance σ² = S/(m − 2) (rad²).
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
    jtj: f64,
    converged: bool,
    trajectory: Trajectory,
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
        let (tmin, tmax) = self.settings.horizon_range;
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

    /// Residual r (m entries) of the first K knots of `xs` against `obs`.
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

    /// dr/da at the solution: exact target tangent, or a central difference of two re-solves
    /// when the sensitivity is unavailable (e.g. a weakly active bound made the KKT singular).
    fn jacobian(
        &mut self,
        horizon: usize,
        target: f64,
        traj: &Trajectory,
        obs: &Observation,
        solves: &mut usize,
    ) -> Option<Vec<f64>> {
        self.problem.horizon = horizon;
        self.problem.target.values[0] = target;
        let nv = self.problem.q0.len();
        let tau = self.settings.velocity_scale;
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
            let mut j = Vec::new();
            for k in 1..obs.len() {
                for i in 0..nv {
                    j.push(t.xs[k][i]);
                }
                for i in 0..nv {
                    j.push(tau * t.xs[k][nv + i]);
                }
            }
            return Some(j);
        }
        let h = 1e-4;
        let plus = self.solve(horizon, target + h, Some(traj), solves)?;
        let minus = self.solve(horizon, target - h, Some(traj), solves)?;
        let (rp, rm) = (self.residual(&plus.xs, obs), self.residual(&minus.xs, obs));
        Some(
            rp.iter()
                .zip(&rm)
                .map(|(a, b)| (a - b) / (2.0 * h))
                .collect(),
        )
    }

    /// Gauss–Newton over the target at a fixed horizon, from `target0`.
    fn fit_at(
        &mut self,
        horizon: usize,
        target0: f64,
        warm: Option<&Trajectory>,
        obs: &Observation,
        solves: &mut usize,
    ) -> Option<Fit> {
        let (lo, hi) = self.settings.target_range;
        let mut a = target0.clamp(lo, hi);
        let mut traj = self.solve(horizon, a, warm, solves)?;
        let mut r = self.residual(&traj.xs, obs);
        let mut s: f64 = r.iter().map(|x| x * x).sum();
        let mut jtj = 0.0;
        let mut converged = false;
        for _ in 0..self.settings.max_iterations {
            let j = self.jacobian(horizon, a, &traj, obs, solves)?;
            jtj = j.iter().map(|x| x * x).sum::<f64>();
            let jtr: f64 = j.iter().zip(&r).map(|(a, b)| a * b).sum();
            if jtj <= 0.0 || !jtj.is_finite() {
                break;
            }
            let full = -jtr / jtj;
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
                    if st <= s {
                        a = trial;
                        traj = t;
                        r = rt;
                        s = st;
                        accepted = true;
                        break;
                    }
                }
                step *= 0.5;
            }
            if !accepted || full.abs() < self.settings.step_tolerance {
                converged = true;
                break;
            }
        }
        Some(Fit {
            horizon,
            target: a,
            misfit: s,
            jtj,
            converged,
            trajectory: traj,
        })
    }

    /// Fits every horizon in `list` (GN from the best target so far), keeping the best.
    fn scan(
        &mut self,
        list: impl IntoIterator<Item = usize>,
        target0: f64,
        mut warm: Option<Trajectory>,
        obs: &Observation,
        best: &mut Option<Fit>,
        solves: &mut usize,
    ) {
        let mut a0 = target0;
        for t in list {
            if best.as_ref().is_some_and(|b| b.horizon == t) {
                continue;
            }
            if let Some(fit) = self.fit_at(t, a0, warm.as_ref(), obs, solves) {
                a0 = fit.target;
                warm = Some(fit.trajectory.clone());
                if best.as_ref().is_none_or(|b| fit.misfit < b.misfit) {
                    *best = Some(fit);
                }
            }
        }
    }

    fn finish(
        &self,
        fit: Fit,
        obs: &Observation,
        range: (usize, usize),
        solves: usize,
    ) -> IntentEstimate {
        let nv = self.problem.q0.len();
        let m = 2 * nv * (obs.len() - 1);
        let variance =
            (fit.misfit / (m.saturating_sub(2).max(1)) as f64).max(self.settings.variance_floor);
        let sigma = if fit.jtj > 0.0 {
            (variance / fit.jtj).sqrt()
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
        let xs = &fit.trajectory.xs;
        IntentEstimate {
            prediction: Prediction {
                target: fit.target,
                target_sigma: sigma,
                horizon: fit.horizon,
                end_time_s: fit.horizon as f64 * obs.dt,
                q: xs.iter().map(|x| x.as_slice()[..nv].to_vec()).collect(),
                v: xs
                    .iter()
                    .map(|x| x.as_slice()[nv..2 * nv].to_vec())
                    .collect(),
            },
            misfit: fit.misfit,
            residual_variance: variance,
            status,
            solves,
            trajectory: fit.trajectory,
        }
    }

    /// Coarse grid then every knot around the best coarse horizon.
    fn search(
        &mut self,
        obs: &Observation,
        range: (usize, usize),
        target0: f64,
        solves: &mut usize,
    ) -> Option<Fit> {
        let stride = self.settings.coarse_stride.max(1);
        let mut best = None;
        let coarse: Vec<usize> = (range.0..=range.1)
            .step_by(stride)
            .chain([range.1])
            .collect();
        self.scan(coarse, target0, None, obs, &mut best, solves);
        let centre = best.as_ref()?.clone();
        let lo = centre.horizon.saturating_sub(stride - 1).max(range.0);
        let hi = (centre.horizon + stride - 1).min(range.1);
        // outward from the centre, each side warm-started from it
        let warm = Some(centre.trajectory.clone());
        self.scan(
            (lo..centre.horizon).rev(),
            centre.target,
            warm.clone(),
            obs,
            &mut best,
            solves,
        );
        self.scan(
            centre.horizon + 1..=hi,
            centre.target,
            warm,
            obs,
            &mut best,
            solves,
        );
        best
    }

    /// Estimates target, duration and completion from the observed samples (module doc).
    pub fn estimate(&mut self, obs: &Observation) -> Result<IntentEstimate, IntentError> {
        let range = self.horizons(obs)?;
        let (lo, hi) = self.settings.target_range;
        let mut solves = 0;
        let best = self
            .search(obs, range, 0.5 * (lo + hi), &mut solves)
            .ok_or_else(|| IntentError::NoFit {
                reason: format!(
                    "no DOC solve converged for T in [{}, {}] knots and targets in [{lo:.3}, {hi:.3}] m ({solves} solves)",
                    range.0, range.1
                ),
            })?;
        Ok(self.finish(best, obs, range, solves))
    }

    /// Profile misfit `min_T S(c, T)` of a fixed target `c` (coarse-then-fine search over T).
    fn profile_misfit(&mut self, obs: &Observation, range: (usize, usize), c: f64) -> Option<f64> {
        let stride = self.settings.coarse_stride.max(1);
        let mut solves = 0;
        let mut eval = |this: &mut Self, t: usize, warm: Option<&Trajectory>| {
            this.solve(t, c, warm, &mut solves).map(|tr| {
                let s: f64 = this.residual(&tr.xs, obs).iter().map(|x| x * x).sum();
                (s, tr)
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

    /// Posterior over candidate targets (module doc), with σ² the residual variance of
    /// `estimate` (floored by [`IntentSettings::variance_floor`]). A candidate whose DOC solves
    /// never converge gets probability 0; if none converges, an error.
    pub fn posterior(
        &mut self,
        obs: &Observation,
        candidates: &[f64],
        residual_variance: f64,
    ) -> Result<Vec<f64>, IntentError> {
        let range = self.horizons(obs)?;
        if candidates.is_empty() || candidates.iter().any(|c| !c.is_finite()) {
            return Err(IntentError::TargetRange {
                reason: "the candidate targets must be a non-empty list of finite values".into(),
            });
        }
        let var = residual_variance.max(self.settings.variance_floor);
        let logs: Vec<Option<f64>> = candidates
            .iter()
            .map(|&c| self.profile_misfit(obs, range, c).map(|s| -s / (2.0 * var)))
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

/// One-sample-at-a-time DOC inference, warm-started from the previous estimate (module doc).
pub struct StreamingEstimator<'a> {
    inference: DocInference<'a>,
    observed: Observation,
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

    /// Adds sample `(q, v)` and updates the estimate: None while fewer than
    /// [`IntentSettings::min_samples`] are in; the first estimate is a full search, later ones a
    /// local window around the previous T (moved while the optimum is at its edge) with GN
    /// from the previous target and solution.
    pub fn push(&mut self, q: &[f64], v: &[f64]) -> Result<Option<&IntentEstimate>, IntentError> {
        self.observed.q.push(q.to_vec());
        self.observed.v.push(v.to_vec());
        let inf = &mut self.inference;
        if self.observed.len() < inf.settings.min_samples {
            let nv = inf.problem.q0.len();
            self.observed.check(nv, 1)?;
            return Ok(None);
        }
        let obs = &self.observed;
        let range = inf.horizons(obs)?;
        let Some(prev) = self.last.as_ref() else {
            self.last = Some(inf.estimate(obs)?);
            return Ok(self.last.as_ref());
        };
        let w = inf.settings.stream_window.max(1);
        let mut solves = 0;
        let mut best: Option<Fit> = None;
        let t_prev = prev.prediction.horizon.clamp(range.0, range.1);
        let (mut lo, mut hi) = (
            t_prev.saturating_sub(w).max(range.0),
            (t_prev + w).min(range.1),
        );
        let a0 = prev.prediction.target;
        let warm = Some(prev.trajectory.clone());
        inf.scan([t_prev], a0, warm, obs, &mut best, &mut solves);
        let Some(centre) = best.clone() else {
            self.last = Some(inf.estimate(obs)?);
            return Ok(self.last.as_ref());
        };
        let cw = Some(centre.trajectory.clone());
        inf.scan(
            (lo..t_prev).rev(),
            centre.target,
            cw.clone(),
            obs,
            &mut best,
            &mut solves,
        );
        inf.scan(
            t_prev + 1..=hi,
            centre.target,
            cw,
            obs,
            &mut best,
            &mut solves,
        );
        // move the window while the best horizon sits on its edge
        loop {
            let b = best.clone().expect("centre fit exists");
            if b.horizon == hi && hi < range.1 {
                hi += 1;
                inf.scan(
                    [hi],
                    b.target,
                    Some(b.trajectory),
                    obs,
                    &mut best,
                    &mut solves,
                );
            } else if b.horizon == lo && lo > range.0 {
                lo -= 1;
                inf.scan(
                    [lo],
                    b.target,
                    Some(b.trajectory),
                    obs,
                    &mut best,
                    &mut solves,
                );
            } else {
                break;
            }
            if best.as_ref().map(|x| x.horizon) == Some(b.horizon) {
                break;
            }
        }
        let fit = best.expect("centre fit exists");
        self.last = Some(inf.finish(fit, obs, range, solves));
        Ok(self.last.as_ref())
    }
}
