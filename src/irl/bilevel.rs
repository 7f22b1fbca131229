//! Bilevel inverse optimal control: an outer derivative-free search over the weights, each
//! candidate evaluated by solving every demonstration's DOC (the inner level) and measuring how
//! far the predictions are from the demonstrations.
//!
//! **Parametrisation.** The optimum of the DOC does not change when all weights are scaled, so
//! one pivot weight is fixed: in the scaled units of [`super::moirl`] (feature i divided by its
//! mean demonstration total `c_i`), `w̃_pivot = 1` and `w̃_j = exp(θ_j)` for the others, θ free.
//! The search is Nelder–Mead with the adaptive coefficients of Gao & Han (2012) over θ. Weights
//! are fixed in time (N_w = 1) unless the problems have more windows, in which case every
//! (window, feature) pair but the pivot of window 0 gets a θ.
//!
//! **Objective.** The merit `(1/D) Σ_d (1/T_d) ‖x*_d − x_d(w)‖²` over positions and velocities
//! (as MO-IRL), or the joint-angle RMSE `sqrt((1/D) Σ_d mean_k |q*_d,k − q_d,k|²)`. A candidate
//! whose inner solve does not converge scores +∞. The inner solves are warm-started from the
//! last converged prediction of the same demonstration, by the solver's copy with a
//! stationarity tolerance of at least [`BilevelSettings::prediction_tolerance`] (default
//! 1e-6; [`OcpSolver::with_stationarity_tolerance_at_least`]), as gradient IRL's. Near
//! convergence two vertices can then score alike to the looser digits (a warm start already
//! within 1e-6 is returned as it is), which the simplex's spread test may read as converged;
//! on the learning benchmark's six sets the baseline still used its whole budget of 400
//! evaluations and its held-out RMSEs moved by at most 0.01°.

use super::demonstration::{fit_basis, merit, Demonstration, FitBasis};
use super::{IrlAlgorithm, IrlIteration, IrlResult, StopReason};
use crate::cost::WeightSchedule;
use crate::error::IrlError;
use crate::ocp::{OcpProblem, OcpSolver, SolveStatus, Trajectory};
use nalgebra::DVector;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// What the outer search minimises.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BilevelObjective {
    /// The MO-IRL merit over positions and velocities.
    #[default]
    Merit,
    /// The root-mean-square joint-angle error (rad).
    JointRmse,
}

/// Bilevel settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BilevelSettings {
    /// The outer objective (default: the merit).
    pub objective: BilevelObjective,
    /// Index of the feature whose weight is fixed to 1 (scaled units; default 0).
    pub pivot: usize,
    /// Budget of outer objective evaluations (each costs one solve per demonstration; default 400).
    pub max_evaluations: usize,
    /// Initial simplex edge in θ = log-weight units (default 1).
    pub initial_step: f64,
    /// Stop when the simplex's objective values lie within this relative spread (default 1e-10)…
    pub f_tolerance: f64,
    /// … and its vertices within this distance in θ (default 1e-6).
    pub x_tolerance: f64,
    /// Stationarity tolerance of the inner solves: the solver's copy with its tolerance raised
    /// to at least this ([`OcpSolver::with_stationarity_tolerance_at_least`]; 0: the solver
    /// as given). Default 1e-6; 0 for a settings or run file without it (the baseline as it
    /// was).
    #[serde(default)]
    pub prediction_tolerance: f64,
}

impl Default for BilevelSettings {
    fn default() -> Self {
        Self {
            objective: BilevelObjective::Merit,
            pivot: 0,
            max_evaluations: 400,
            initial_step: 1.0,
            f_tolerance: 1e-10,
            x_tolerance: 1e-6,
            prediction_tolerance: 1e-6,
        }
    }
}

impl BilevelSettings {
    /// The defaults with the inner solves by the solver as given (`prediction_tolerance` 0):
    /// the baseline before the prediction tolerance existed.
    pub fn solver_as_given() -> Self {
        Self {
            prediction_tolerance: 0.0,
            ..Self::default()
        }
    }
}

/// The bilevel IOC baseline.
#[derive(Clone, Debug, Default)]
pub struct Bilevel {
    /// Its settings.
    pub settings: BilevelSettings,
}

struct Inner<'a> {
    demos: &'a [Demonstration],
    problems: &'a mut [OcpProblem],
    solver: &'a dyn OcpSolver,
    scale: Vec<f64>,
    names: Vec<String>,
    n_windows: usize,
    pivot: usize,
    objective: BilevelObjective,
    warm: Vec<Option<Trajectory>>,
    solves: usize,
    evaluations: usize,
}

impl Inner<'_> {
    fn n_params(&self) -> usize {
        self.n_windows * self.scale.len() - 1
    }

    /// Raw weights of θ.
    fn schedule(&self, theta: &DVector<f64>) -> WeightSchedule {
        let nf = self.scale.len();
        let mut it = theta.iter();
        let windows = (0..self.n_windows)
            .map(|s| {
                (0..nf)
                    .map(|i| {
                        let scaled = if s == 0 && i == self.pivot {
                            1.0
                        } else {
                            it.next().map_or(1.0, |t| t.exp())
                        };
                        scaled / self.scale[i]
                    })
                    .collect()
            })
            .collect();
        WeightSchedule {
            features: self.names.clone(),
            windows,
        }
    }

    fn evaluate(&mut self, theta: &DVector<f64>) -> f64 {
        self.evaluations += 1;
        let schedule = self.schedule(theta);
        let mut total = 0.0;
        for d in 0..self.demos.len() {
            let problem = &mut self.problems[d];
            problem.weights = schedule.clone();
            let solution = self
                .solver
                .solve(problem, self.warm[d].as_ref(), &mut |_| {});
            self.solves += 1;
            if solution.status != SolveStatus::Converged {
                return f64::INFINITY;
            }
            total += match self.objective {
                BilevelObjective::Merit => merit(&self.demos[d], &solution.trajectory),
                BilevelObjective::JointRmse => joint_mse(&self.demos[d], &solution.trajectory),
            };
            self.warm[d] = Some(solution.trajectory);
        }
        let mean = total / self.demos.len() as f64;
        match self.objective {
            BilevelObjective::Merit => mean,
            BilevelObjective::JointRmse => mean.sqrt(),
        }
    }
}

/// Mean squared joint-angle error over knots 0…T_d.
fn joint_mse(demo: &Demonstration, prediction: &Trajectory) -> f64 {
    let n = demo.states.first().map_or(0, |x| x.len() / 2);
    let mut sum = 0.0;
    for (a, b) in demo.states.iter().zip(&prediction.xs) {
        for i in 0..n {
            sum += (a[i] - b[i]).powi(2);
        }
    }
    sum / (demo.states.len() * n.max(1)) as f64
}

impl IrlAlgorithm for Bilevel {
    fn name(&self) -> &str {
        "bilevel"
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
        if !(set.prediction_tolerance.is_finite() && set.prediction_tolerance >= 0.0) {
            return Err(IrlError::Settings {
                algorithm: "bilevel".into(),
                field: "prediction_tolerance".into(),
                reason: format!("{} is not finite and ≥ 0", set.prediction_tolerance),
            });
        }
        let loosened = if set.prediction_tolerance > 0.0 {
            solver.with_stationarity_tolerance_at_least(set.prediction_tolerance)
        } else {
            None
        };
        let solver: &dyn OcpSolver = loosened.as_deref().unwrap_or(solver);
        let FitBasis {
            names,
            n_windows,
            demo_totals: _,
            scale,
        } = fit_basis(demonstrations, problems)?;
        if set.pivot >= names.len() {
            return Err(IrlError::Demonstration {
                demo: demonstrations[0].id.clone(),
                reason: format!(
                    "pivot feature {} out of {} features",
                    set.pivot,
                    names.len()
                ),
            });
        }
        let mut inner = Inner {
            demos: demonstrations,
            warm: vec![None; demonstrations.len()],
            problems,
            solver,
            scale,
            names,
            n_windows,
            pivot: set.pivot,
            objective: set.objective,
            solves: 0,
            evaluations: 0,
        };
        let m = inner.n_params();
        let theta0 = DVector::zeros(m);
        let initial_schedule = inner.schedule(&theta0);
        let mut history = Vec::new();
        let record = |inner: &Inner,
                      best: f64,
                      history: &mut Vec<IrlIteration>,
                      observer: &mut dyn FnMut(&IrlIteration)| {
            let entry = IrlIteration {
                merit: best,
                step: 0.0,
                accepted: true,
                ocp_solves: inner.solves,
                time_s: start.elapsed().as_secs_f64(),
                n_windows: inner.n_windows,
                kind: super::IterationKind::Step,
                selection: false,
                sensitivity_failures: 0,
            };
            observer(&entry);
            history.push(entry);
        };
        if m == 0 {
            let f = inner.evaluate(&theta0);
            record(&inner, f, &mut history, observer);
            return Ok(IrlResult {
                schedule: initial_schedule.clone(),
                initial_schedule,
                history,
                ocp_solves: inner.solves,
                stop: StopReason::MeritTolerance,
            });
        }
        // adaptive Nelder–Mead coefficients (Gao & Han 2012)
        let nd = m as f64;
        let (reflect, expand, contract, shrink) =
            (1.0, 1.0 + 2.0 / nd, 0.75 - 1.0 / (2.0 * nd), 1.0 - 1.0 / nd);
        let mut simplex: Vec<DVector<f64>> = vec![theta0.clone()];
        for j in 0..m {
            let mut v = theta0.clone();
            v[j] += set.initial_step;
            simplex.push(v);
        }
        let mut values: Vec<f64> = Vec::with_capacity(m + 1);
        for v in &simplex {
            values.push(inner.evaluate(v));
        }
        if !values[0].is_finite() {
            return Err(IrlError::InitialPrediction {
                demo: demonstrations[0].id.clone(),
                status: "a prediction of the initial weights did not converge".into(),
            });
        }
        let mut stop = StopReason::MaxIterations;
        loop {
            // order the vertices
            let mut order: Vec<usize> = (0..=m).collect();
            order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
            simplex = order.iter().map(|&i| simplex[i].clone()).collect();
            values = order.iter().map(|&i| values[i]).collect();
            record(&inner, values[0], &mut history, observer);
            let spread = (values[m] - values[0]).abs() / values[0].abs().max(1e-300);
            let size = simplex
                .iter()
                .skip(1)
                .map(|v| (v - &simplex[0]).amax())
                .fold(0.0, f64::max);
            if spread <= set.f_tolerance || size <= set.x_tolerance {
                stop = StopReason::MeritTolerance;
                break;
            }
            if inner.evaluations + m + 2 > set.max_evaluations {
                break;
            }
            let centroid = simplex[..m]
                .iter()
                .fold(DVector::zeros(m), |acc, v| acc + v)
                / nd;
            let worst = simplex[m].clone();
            let xr = &centroid + (&centroid - &worst) * reflect;
            let fr = inner.evaluate(&xr);
            if fr < values[0] {
                let xe = &centroid + (&xr - &centroid) * expand;
                let fe = inner.evaluate(&xe);
                if fe < fr {
                    simplex[m] = xe;
                    values[m] = fe;
                } else {
                    simplex[m] = xr;
                    values[m] = fr;
                }
            } else if fr < values[m - 1] {
                simplex[m] = xr;
                values[m] = fr;
            } else {
                let (xc, fc) = if fr < values[m] {
                    let xc = &centroid + (&xr - &centroid) * contract;
                    let fc = inner.evaluate(&xc);
                    (xc, fc)
                } else {
                    let xc = &centroid - (&centroid - &worst) * contract;
                    let fc = inner.evaluate(&xc);
                    (xc, fc)
                };
                if fc < values[m].min(fr) {
                    simplex[m] = xc;
                    values[m] = fc;
                } else {
                    for j in 1..=m {
                        simplex[j] = &simplex[0] + (&simplex[j] - &simplex[0]) * shrink;
                        values[j] = inner.evaluate(&simplex[j]);
                    }
                }
            }
        }
        let best = simplex[0].clone();
        Ok(IrlResult {
            schedule: inner.schedule(&best),
            initial_schedule,
            history,
            ocp_solves: inner.solves,
            stop,
        })
    }
}
