//! Gradient IRL: the merit `M(w) = (1/D) Σ_d (1/T_d) ‖x*_d(w) − x_d‖²` (positions and
//! velocities, as MO-IRL and bilevel) minimised over the non-negative weight schedule with its
//! exact derivatives, from the solution sensitivities of every prediction
//! ([`crate::ocp::sensitivity`]).
//!
//! **Parametrisation.** Scaled weights `w̃ = W·c` (feature i multiplied by its mean demonstration
//! total `c_i`, as in [`super::moirl`]), flattened window-major, `w̃ ≥ 0`. The DOC is invariant to
//! a common factor of the weights, so `Σ w̃ = N_w` is held: every accepted point is rescaled to
//! it (which changes neither the predictions nor the merit).
//!
//! **Step.** With the residuals `r_d = (x*_d − x_d)/√(D T_d)` and their Jacobians
//! `J_d = ∂r_d/∂w̃` (one forward sensitivity per weight; each costs a banded solve once the KKT
//! matrix of the prediction is factorised), the merit's gradient is `g = 2 Σ_d J_dᵀ r_d` and its
//! Gauss–Newton matrix `G = 2 Σ_d J_dᵀ J_d`. A projected Levenberg–Marquardt step on the free
//! weights (those not at 0 with `g > 0`) solves `(G + λ (diag G + ε I)) δ = −g`, projects
//! `w̃ + δ` on `w̃ ≥ 0`, and is accepted when the merit (re-predicted, warm-started) decreases;
//! λ shrinks by [`GradientIrlSettings::damping_decrease`] after an accepted step and grows by
//! [`GradientIrlSettings::damping_increase`] after a rejected one. An optional smoothness prior
//! `ρ Σ_s ‖w̃_{s+1} − w̃_s‖²` (neighbouring windows) joins the merit with its exact quadratic
//! terms.
//!
//! **Stopping.** The projected gradient relative to the merit below
//! [`GradientIrlSettings::gradient_tolerance`], a relative merit decrease below
//! [`GradientIrlSettings::merit_tolerance`], no acceptable step after
//! [`GradientIrlSettings::max_step_trials`] damping increases, or the iteration limit.
//! With one window (N_w = 1) this is an exact-gradient bilevel baseline.

use super::demonstration::{fit_basis, merit, Demonstration, FitBasis};
use super::moirl::InitialWeights;
use super::{IrlAlgorithm, IrlIteration, IrlResult, IterationKind, StopReason};
use crate::cost::WeightSchedule;
use crate::error::IrlError;
use crate::ocp::sensitivity::{Parameter, SensitivitySettings, SolutionSensitivity};
use crate::ocp::{OcpProblem, OcpSolution, OcpSolver, SolveStatus, Trajectory};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Settings of [`GradientIrl`]; every field has a default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GradientIrlSettings {
    /// Outer (Gauss–Newton) iterations at most. Default 30.
    pub max_iterations: usize,
    /// First damping λ (relative to the diagonal of G). Default 1e-3.
    pub initial_damping: f64,
    /// Factor on λ after a rejected trial. Default 10.
    pub damping_increase: f64,
    /// Factor on λ after an accepted step. Default 0.3.
    pub damping_decrease: f64,
    /// Trials (damping increases) per iteration. Default 8.
    pub max_step_trials: usize,
    /// Stop when `‖P g‖∞ · max(w̃) ≤ tolerance · M` (P: projection on the free weights).
    /// Default 1e-4.
    pub gradient_tolerance: f64,
    /// Stop when an accepted step decreases the merit by less than this fraction. Default 1e-5.
    pub merit_tolerance: f64,
    /// Strength ρ of the smoothness prior across windows (scaled units). Default 0.
    pub smoothness: f64,
    /// Where the first weights come from (default: equal contributions, as MO-IRL).
    pub initial_weights: InitialWeights,
    /// Settings of the sensitivities of every prediction.
    pub sensitivity: SensitivitySettings,
}

impl Default for GradientIrlSettings {
    fn default() -> Self {
        Self {
            max_iterations: 30,
            initial_damping: 1e-3,
            damping_increase: 10.0,
            damping_decrease: 0.3,
            max_step_trials: 8,
            gradient_tolerance: 1e-4,
            merit_tolerance: 1e-5,
            smoothness: 0.0,
            initial_weights: InitialWeights::EqualContribution,
            sensitivity: SensitivitySettings::default(),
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
struct Predictions {
    solutions: Vec<OcpSolution>,
    /// The data merit (without the prior).
    merit: f64,
}

struct Fit<'a> {
    demos: &'a [Demonstration],
    problems: &'a mut [OcpProblem],
    solver: &'a dyn OcpSolver,
    scale: Vec<f64>,
    n_windows: usize,
    names: Vec<String>,
    solves: usize,
}

impl Fit<'_> {
    fn schedule(&self, w: &DVector<f64>) -> WeightSchedule {
        let nf = self.scale.len();
        WeightSchedule {
            features: self.names.clone(),
            windows: (0..self.n_windows)
                .map(|s| (0..nf).map(|i| w[s * nf + i] / self.scale[i]).collect())
                .collect(),
        }
    }

    /// Every demonstration's prediction under `w`; None if a solve does not converge.
    fn predict(&mut self, w: &DVector<f64>, warm: Option<&[OcpSolution]>) -> Option<Predictions> {
        let schedule = self.schedule(w);
        let mut solutions = Vec::with_capacity(self.demos.len());
        let mut total = 0.0;
        for d in 0..self.demos.len() {
            let problem = &mut self.problems[d];
            problem.weights = schedule.clone();
            let start: Option<&Trajectory> = warm.map(|w| &w[d].trajectory);
            let solution = self.solver.solve(problem, start, &mut |_| {});
            self.solves += 1;
            if solution.status != SolveStatus::Converged {
                return None;
            }
            total += merit(&self.demos[d], &solution.trajectory);
            solutions.push(solution);
        }
        Some(Predictions {
            solutions,
            merit: total / self.demos.len() as f64,
        })
    }

    /// Gradient and Gauss–Newton matrix of the data merit in w̃ at the predictions (the
    /// problems' weights are those of the predictions). Demonstrations whose sensitivities
    /// cannot be computed are left out (counted in the second value).
    fn derivatives(
        &self,
        pred: &Predictions,
        settings: &SensitivitySettings,
    ) -> (DVector<f64>, DMatrix<f64>, usize) {
        let nf = self.scale.len();
        let n = self.n_windows * nf;
        let mut g = DVector::zeros(n);
        let mut gn = DMatrix::zeros(n, n);
        let mut skipped = 0;
        let dcount = self.demos.len() as f64;
        for (d, sol) in pred.solutions.iter().enumerate() {
            let problem = &self.problems[d];
            let Ok(sens) = SolutionSensitivity::new(problem, sol, settings) else {
                skipped += 1;
                continue;
            };
            let demo = &self.demos[d];
            let nqv = demo.states[0].len();
            let weight = 1.0 / (dcount * demo.horizon().max(1) as f64).sqrt();
            // r (flattened over knots and (q, v)) and its Jacobian in w̃
            let r: Vec<f64> = sol
                .trajectory
                .xs
                .iter()
                .zip(&demo.states)
                .flat_map(|(x, xd)| (0..nqv).map(move |i| weight * (x[i] - xd[i])))
                .collect();
            let mut jac = DMatrix::zeros(r.len(), n);
            for s in 0..self.n_windows {
                for i in 0..nf {
                    let Ok(t) = sens.tangent(Parameter::Weight {
                        window: s,
                        feature: i,
                    }) else {
                        continue;
                    };
                    let col = s * nf + i;
                    // ∂x/∂w̃ = ∂x/∂W / c
                    let f = weight / self.scale[i];
                    for (k, dx) in t.xs.iter().enumerate() {
                        for j in 0..nqv {
                            jac[(k * nqv + j, col)] = f * dx[j];
                        }
                    }
                }
            }
            let rv = DVector::from_vec(r);
            g += 2.0 * jac.transpose() * &rv;
            gn += 2.0 * jac.transpose() * &jac;
        }
        (g, gn, skipped)
    }
}

/// `ρ Σ_s ‖w_{s+1} − w_s‖²`, its gradient and Hessian (flattened window-major, nf per window).
fn smoothness_terms(w: &DVector<f64>, nf: usize, rho: f64) -> (f64, DVector<f64>, DMatrix<f64>) {
    let n = w.len();
    let mut g = DVector::zeros(n);
    let mut h = DMatrix::zeros(n, n);
    let mut value = 0.0;
    if rho == 0.0 {
        return (value, g, h);
    }
    for s in 0..n / nf - 1 {
        for i in 0..nf {
            let (a, b) = (s * nf + i, (s + 1) * nf + i);
            let d = w[b] - w[a];
            value += rho * d * d;
            g[b] += 2.0 * rho * d;
            g[a] -= 2.0 * rho * d;
            h[(a, a)] += 2.0 * rho;
            h[(b, b)] += 2.0 * rho;
            h[(a, b)] -= 2.0 * rho;
            h[(b, a)] -= 2.0 * rho;
        }
    }
    (value, g, h)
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
        let FitBasis {
            names,
            n_windows,
            scale,
            ..
        } = fit_basis(demonstrations, problems)?;
        let nf = names.len();
        let n = n_windows * nf;
        let initial_raw = problems[0].weights.clone();
        let mut fit = Fit {
            demos: demonstrations,
            problems,
            solver,
            scale,
            n_windows,
            names,
            solves: 0,
        };
        let normalise = |w: &mut DVector<f64>| {
            let total = w.sum();
            if total > 0.0 {
                *w *= n_windows as f64 / total;
            }
        };
        let mut w = match set.initial_weights {
            InitialWeights::EqualContribution => DVector::from_element(n, 1.0 / nf as f64),
            InitialWeights::FromProblems => DVector::from_fn(n, |j, _| {
                initial_raw.windows[j / nf][j % nf] * fit.scale[j % nf]
            }),
        };
        normalise(&mut w);
        let initial_schedule = fit.schedule(&w);
        let Some(mut current) = fit.predict(&w, None) else {
            return Err(IrlError::InitialPrediction {
                demo: demonstrations[0].id.clone(),
                status: "a prediction of the initial weights did not converge".into(),
            });
        };
        let objective = |pred: &Predictions, w: &DVector<f64>| {
            pred.merit + smoothness_terms(w, nf, set.smoothness).0
        };
        let mut history = vec![IrlIteration {
            merit: current.merit,
            step: 0.0,
            accepted: true,
            ocp_solves: fit.solves,
            time_s: start.elapsed().as_secs_f64(),
            n_windows,
            kind: IterationKind::Initial,
            selection: false,
        }];
        observer(&history[0]);
        let mut lambda = set.initial_damping;
        let mut stop = StopReason::MaxIterations;
        'outer: for _ in 0..set.max_iterations {
            // the problems hold the weights of `current` (the last accepted prediction)
            let schedule = fit.schedule(&w);
            for p in fit.problems.iter_mut() {
                p.weights = schedule.clone();
            }
            let (mut g, mut gn, _skipped) = fit.derivatives(&current, &set.sensitivity);
            let (_, gs, hs) = smoothness_terms(&w, nf, set.smoothness);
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
                normalise(&mut trial);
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
                let entry = IrlIteration {
                    merit: current.merit,
                    step: tried,
                    accepted: false,
                    ocp_solves: fit.solves,
                    time_s: start.elapsed().as_secs_f64(),
                    n_windows,
                    kind: IterationKind::Step,
                    selection: false,
                };
                observer(&entry);
                history.push(entry);
                stop = StopReason::NoAcceptedStep;
                break 'outer;
            };
            let f1 = objective(&pred, &trial);
            let decrease = (f0 - f1) / f0.max(f64::MIN_POSITIVE);
            w = trial;
            current = pred;
            let entry = IrlIteration {
                merit: current.merit,
                step: lambda,
                accepted: true,
                ocp_solves: fit.solves,
                time_s: start.elapsed().as_secs_f64(),
                n_windows,
                kind: IterationKind::Step,
                selection: false,
            };
            observer(&entry);
            history.push(entry);
            lambda *= set.damping_decrease;
            if decrease < set.merit_tolerance {
                stop = StopReason::MeritTolerance;
                break;
            }
        }
        Ok(IrlResult {
            schedule: fit.schedule(&w),
            initial_schedule,
            history,
            ocp_solves: fit.solves,
            stop,
        })
    }
}
