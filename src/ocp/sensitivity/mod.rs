//! Sensitivities of a converged DOC solution: the derivatives of the whole optimal trajectory
//! `(x_0…x_T, u_0…u_{T−1})` with respect to the raw weights `W[s][i]`, the terminal target
//! value(s) and the start posture `q0`, by the implicit function theorem on the KKT system
//! (the approach of Pontryagin differentiable programming, Jin et al. 2020, and differentiable
//! MPC, Amos et al. 2018, here with the terminal equality and the bounds of the reaching DOC).
//!
//! # The KKT system
//! With `z = (u_0, x_1, u_1, …, x_T)` and the Lagrangian of [`crate::ocp::Multipliers`]
//! (`L = Σ_k l_k + Σ_k λ_{k+1}ᵀ(F(x_k, u_k) − x_{k+1}) + μᵀc(x_T) + Σ ν·(bounded variable)`),
//! a solution satisfies `∇_z L = 0`, `F(x_k, u_k) = x_{k+1}`, `c(x_T) = 0`, and
//! complementarity. The **active set** is read off the solution: a bounded entry within
//! [`SensitivitySettings::active_tolerance`] of its bound is held at it (its variation is 0) —
//! *strongly active* when its multiplier `ν` (recovered below) exceeds
//! [`SensitivitySettings::multiplier_tolerance`], *weakly active* otherwise: there the true
//! derivative is one-sided (the bound may release or bind), so weakly active bounds are
//! **reported** ([`SolutionSensitivity::weakly_active`]) and the derivative given is the one
//! with the bound held. Inactive bounds are dropped. With `F` the free entries of `z`, `J` the
//! Jacobian of the dynamics and terminal equalities over them and `H` the exact Hessian of the
//! Lagrangian over them (block diagonal per knot; analytic, or by differences of the exact
//! Lagrangian gradient where a feature or the integrator has no second derivatives, see
//! `curvature`), a parameter θ moves the solution by
//!
//! ```text
//! [ H  Jᵀ ] [ dz/dθ ]     [ ∂(∇_z L)/∂θ ]
//! [ J  0  ] [ dy/dθ ] = − [ ∂c/∂θ       ]        (y = (λ_1…λ_T, μ))
//! ```
//!
//! - weight `W[s][i]`: `∂(∇_{(x_k,u_k)} L)/∂W[s][i] = dt ∇φ_i(x_k, u_k)` for the knots k of
//!   window s, `∂c/∂W = 0`;
//! - target coordinate a: `c_a = p_frame(q_T)[axis_a] − value_a`, so `∂c_a/∂value_a = −1`;
//! - start posture `q0_m`: `x_0 = (q0, 0, g(q0))` moves by `e = (e_m, 0, ∂g/∂q_m)`, which enters
//!   the first dynamics rows (`F_x(x_0, u_0) e`) and the `u_0` stationarity (`H_{u_0 x_0} e`);
//!   `dx_0/dq0_m = e`.
//!
//! The matrix is ordered knot by knot (`u_k, λ_{k+1}, x_{k+1}`, then μ), which makes it banded
//! with half-bandwidth about `2·nx + nu`, and is factorised once by banded LU
//! (O(T·(nx+nu)·b²)); each parameter is then one banded solve (**forward form**,
//! [`SolutionSensitivity::tangent`]). For a scalar `Φ(x, u)` of the trajectory (e.g. the IRL
//! merit) the **adjoint form** ([`SolutionSensitivity::gradient`]) solves once with the
//! right-hand side `(∇_z Φ, 0)` (the matrix is symmetric) and gives `dΦ/dθ = −ζᵀ r_θ +
//! ∂Φ/∂x_0 · dx_0/dθ` for every θ at once.
//!
//! # Multipliers
//! They are recovered from the trajectory alone, so that any solver's solution can be used: `y`
//! is the least-squares solution of the stationarity over the free entries, `∇_F f + J_Fᵀ y ≈ 0`
//! (the same banded structure with `H = I`), the bound multipliers are
//! `ν = −(∇ f + Jᵀy)` on the held entries, and the residual must be below
//! [`SensitivitySettings::stationarity_tolerance`].
//!
//! A solution that did not converge, a held bound whose multiplier has the wrong sign, or a
//! singular KKT matrix (e.g. a degenerate active set, dependent constraints) gives an error,
//! never numbers that look valid.

mod banded;

use super::curvature::{Curvature, CurvatureScheme};
use super::{KnotDerivatives, Multipliers, OcpProblem, OcpSolution, SolveStatus, Trajectory};
use crate::dynamics::Data;
use crate::error::SensitivityError;
use banded::BandedLu;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// Settings of [`SolutionSensitivity::new`]; every field has a default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensitivitySettings {
    /// A bounded entry within this distance of its bound (its unit: rad, rad/s, N·m) is held
    /// at it. Default 1e-7.
    pub active_tolerance: f64,
    /// A held bound whose multiplier is at most this times `max(1, ‖∇f‖∞)` is weakly active;
    /// one of the wrong sign beyond it is an error. Default 1e-6.
    pub multiplier_tolerance: f64,
    /// Largest stationarity residual of the recovered multipliers, relative to
    /// `max(1, ‖∇f‖∞)`. Default 1e-5.
    pub stationarity_tolerance: f64,
    /// Largest dynamics gap or constraint violation of the solution. Default 1e-6.
    pub feasibility_tolerance: f64,
    /// Relative step `h_j = step·(1 + |z_j|)` of the differences of the exact Lagrangian
    /// gradient that give the exact Hessian blocks where they are not analytic (a plugin
    /// feature without second derivatives, the RK4 integrator). Default 1e-7: with central differences the
    /// round-off (≈ 1e-16/h) and the truncation error (O(h²) times third derivatives, large in
    /// the smoothed |v·τ| of `energy` at small ε) are both ≈ 1e-9 relative.
    pub hessian_step: f64,
    /// Central differences for the Hessian blocks where they are differenced (default true). Forward differences cost half
    /// as much but their O(h) error (measured ≈ 1e-5 relative in the trajectory derivatives on
    /// the reference DOCs, against ≈ 1e-8 with central ones) is at the level of the tests.
    pub central_differences: bool,
    /// A pivot below this times the largest entry of the KKT matrix makes it singular.
    /// Default 1e-13.
    pub pivot_tolerance: f64,
}

impl SensitivitySettings {
    /// Checks every setting's range: the five tolerances finite and ≥ 0, the Hessian step
    /// finite and > 0. The error is `(field, reason)`.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        for (field, v) in [
            ("active_tolerance", self.active_tolerance),
            ("multiplier_tolerance", self.multiplier_tolerance),
            ("stationarity_tolerance", self.stationarity_tolerance),
            ("feasibility_tolerance", self.feasibility_tolerance),
            ("pivot_tolerance", self.pivot_tolerance),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err((field, format!("{v} is not finite and ≥ 0")));
            }
        }
        if !(self.hessian_step.is_finite() && self.hessian_step > 0.0) {
            return Err((
                "hessian_step",
                format!("{} is not a finite step > 0", self.hessian_step),
            ));
        }
        Ok(())
    }
}

impl Default for SensitivitySettings {
    fn default() -> Self {
        Self {
            active_tolerance: 1e-7,
            multiplier_tolerance: 1e-6,
            stationarity_tolerance: 1e-5,
            feasibility_tolerance: 1e-6,
            hessian_step: 1e-7,
            central_differences: true,
            pivot_tolerance: 1e-13,
        }
    }
}

/// A parameter of the DOC that the solution can be differentiated with respect to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Parameter {
    /// The raw weight `W[window][feature]` (multiplying the dt-summed feature).
    Weight {
        /// Window s.
        window: usize,
        /// Feature i.
        feature: usize,
    },
    /// Target value of terminal coordinate `coordinate` (m).
    Target {
        /// Index among the constrained coordinates.
        coordinate: usize,
    },
    /// Start posture entry `q0[joint]` (rad or m), the start velocity `v0` held and the
    /// previous torque following it, `rnea(q0, v0, 0)` (`g(q0)` at rest).
    StartPosture {
        /// Joint index.
        joint: usize,
    },
}

/// Derivative of a trajectory with respect to one parameter: `xs[k] = dx_k/dθ` (k = 0…T, the
/// augmented state (q, v, p)) and `us[k] = du_k/dθ` (k = 0…T−1).
pub type TrajectoryTangent = Trajectory;

/// Which kind of variable a bound constrains.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BoundedVariable {
    /// Entry of the augmented state `x_k = (q, v, p)`, k = 1…T.
    State,
    /// Entry of the control `u_k`, k = 0…T−1.
    Control,
}

/// Which side of a box bound.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BoundSide {
    /// The lower bound (multiplier ≤ 0).
    Lower,
    /// The upper bound (multiplier ≥ 0).
    Upper,
}

/// A bound held in the sensitivities.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ActiveBound {
    /// The variable kind.
    pub variable: BoundedVariable,
    /// Its knot.
    pub knot: usize,
    /// Its entry (for a state: 0…nv−1 q, nv…2nv−1 v).
    pub index: usize,
    /// Which bound.
    pub side: BoundSide,
    /// Its multiplier ν (sign convention of [`Multipliers`]).
    pub multiplier: f64,
}

/// `dΦ/dθ` of a scalar function Φ of the trajectory for every parameter.
#[derive(Clone, Debug, PartialEq)]
pub struct ParameterGradient {
    /// `dΦ/dW[s][i]` (N_w × N_Φ).
    pub weights: DMatrix<f64>,
    /// `dΦ/dvalue_a` per constrained target coordinate.
    pub target: Vec<f64>,
    /// `dΦ/dq0_m` per joint.
    pub start_posture: Vec<f64>,
}

/// Where the entries of knot k live in the KKT unknowns.
#[derive(Clone, Debug, Default)]
struct KnotLayout {
    /// KKT index of each entry of u_k (None: held at a bound).
    u: Vec<Option<usize>>,
    /// First KKT index of λ_{k+1} (nx entries).
    lam: usize,
    /// KKT index of each entry of x_{k+1} (None: held).
    x_next: Vec<Option<usize>>,
}

/// The factorised KKT system of a converged solution, ready for forward and adjoint
/// sensitivities (see the module doc).
pub struct SolutionSensitivity {
    nx: usize,
    nu: usize,
    nv: usize,
    horizon: usize,
    n_windows: usize,
    n_features: usize,
    n_target: usize,
    knots: Vec<KnotLayout>,
    mu_offset: usize,
    kkt: BandedLu,
    /// Per running knot, `dt ∇φ_i` over (x_k, u_k): (nx + nu) × N_Φ.
    feature_gradients: Vec<DMatrix<f64>>,
    /// Window of each running knot.
    window: Vec<usize>,
    /// `∂x_0/∂q0`: nx × nv.
    dx0_dq0: DMatrix<f64>,
    /// `F_x` of knot 0 (nx × nx).
    fx0: DMatrix<f64>,
    /// `H_{u_0 x_0}` (nu × nx).
    hux0: DMatrix<f64>,
    multipliers: Multipliers,
    strongly_active: Vec<ActiveBound>,
    weakly_active: Vec<ActiveBound>,
    stationarity: f64,
}

thread_local! {
    /// The knot derivatives of this thread's last [`SolutionSensitivity::at`], kept for the
    /// next one (see [`KeptKnots`]).
    static KEPT_KNOTS: std::cell::RefCell<Vec<KnotDerivatives>> =
        const { std::cell::RefCell::new(Vec::new()) };
}

/// The `T` zeroed [`KnotDerivatives`] one [`SolutionSensitivity::at`] fills: the ones this
/// thread's previous evaluation used, cut or extended to this horizon (new ones only beyond
/// it), given back when dropped. An IRL fit evaluates the sensitivities of every
/// demonstration at every step, whose horizons differ; allocating the ≈ 9 buffers of each knot
/// anew each time was a third of a learning run's allocations.
struct KeptKnots(Vec<KnotDerivatives>);

impl KeptKnots {
    fn take(problem: &OcpProblem) -> Self {
        let (nx, nu, t) = (problem.nx(), problem.nu(), problem.horizon);
        let mut v = KEPT_KNOTS
            .try_with(|k| std::mem::take(&mut *k.borrow_mut()))
            .unwrap_or_default();
        if v.first()
            .is_some_and(|kd| kd.lx.len() != nx || kd.lu.len() != nu)
        {
            v.clear();
        }
        v.truncate(t);
        v.iter_mut().for_each(KnotDerivatives::zero);
        v.resize_with(t, || KnotDerivatives::new(problem));
        Self(v)
    }
}

impl Drop for KeptKnots {
    fn drop(&mut self) {
        let v = std::mem::take(&mut self.0);
        let _ = KEPT_KNOTS.try_with(|k| *k.borrow_mut() = v);
    }
}

impl std::ops::Deref for KeptKnots {
    type Target = [KnotDerivatives];
    fn deref(&self) -> &[KnotDerivatives] {
        &self.0
    }
}

impl std::ops::DerefMut for KeptKnots {
    fn deref_mut(&mut self) -> &mut [KnotDerivatives] {
        &mut self.0
    }
}

/// Entries of a symmetric KKT matrix before it is put into band storage.
struct Triplets {
    entries: Vec<(usize, usize, f64)>,
}

impl Triplets {
    /// Adds `v` at (i, j) and (j, i).
    fn symmetric(&mut self, i: usize, j: usize, v: f64) {
        if v != 0.0 {
            self.entries.push((i, j, v));
            if i != j {
                self.entries.push((j, i, v));
            }
        }
    }

    fn into_banded(self, n: usize) -> BandedLu {
        let b = self
            .entries
            .iter()
            .map(|&(i, j, _)| i.abs_diff(j))
            .max()
            .unwrap_or(0);
        let mut m = BandedLu::zeros(n, b, b);
        for (i, j, v) in self.entries {
            m.add(i, j, v);
        }
        m
    }
}

impl SolutionSensitivity {
    /// Linearises `problem` at `solution` (which must have converged), recovers its multipliers
    /// and active set and factorises the KKT matrix.
    pub fn new(
        problem: &OcpProblem,
        solution: &OcpSolution,
        settings: &SensitivitySettings,
    ) -> Result<Self, SensitivityError> {
        if solution.status != SolveStatus::Converged {
            return Err(SensitivityError::NotConverged {
                status: format!("{:?}", solution.status),
            });
        }
        Self::at(problem, &solution.trajectory, settings)
    }

    /// As [`SolutionSensitivity::new`] for a trajectory that is a KKT point of `problem`
    /// (checked: feasibility and stationarity within the settings' tolerances).
    pub fn at(
        problem: &OcpProblem,
        traj: &Trajectory,
        settings: &SensitivitySettings,
    ) -> Result<Self, SensitivityError> {
        let (nx, nu, nv, t) = (problem.nx(), problem.nu(), problem.nv(), problem.horizon);
        let m = problem.n_terminal();
        if traj.xs.len() != t + 1
            || traj.us.len() != t
            || traj.xs.iter().any(|x| x.len() != nx)
            || traj.us.iter().any(|u| u.len() != nu)
        {
            return Err(SensitivityError::Dimension {
                reason: format!(
                    "the trajectory has {} states and {} controls, the problem T = {t} knots",
                    traj.xs.len(),
                    traj.us.len()
                ),
            });
        }
        if traj
            .xs
            .iter()
            .chain(&traj.us)
            .any(|v| v.iter().any(|e| !e.is_finite()))
        {
            return Err(SensitivityError::Dimension {
                reason: "the trajectory is not finite".into(),
            });
        }
        let mut ws = problem.create_workspace();
        let mut kds = KeptKnots::take(problem);
        // per-feature gradients (the weights' right-hand sides) from the same knot evaluation
        let nf = problem.features.features.len();
        let mut feature_gradients = Vec::with_capacity(t);
        for k in 0..t {
            let (x, u) = (traj.xs[k].as_slice(), traj.us[k].as_slice());
            problem.calc_diff(&mut ws, k, x, u, &mut kds[k])?;
            let mut g = DMatrix::zeros(nx + nu, nf);
            problem.feature_gradients_after_calc_diff(&mut ws, x, u, &mut g);
            feature_gradients.push(g);
        }
        // feasibility
        let x0 = problem.initial_state();
        let mut gap = traj.xs[0]
            .iter()
            .zip(&x0)
            .fold(0.0f64, |g, (a, b)| g.max((a - b).abs()));
        for k in 0..t {
            gap = gap.max((&kds[k].x_next - &traj.xs[k + 1]).amax());
        }
        let mut c = vec![0.0; m];
        let mut cjac = DMatrix::zeros(m, nx);
        problem.terminal_constraint(&mut ws, traj.xs[t].as_slice(), &mut c, Some(&mut cjac));
        let cviol = c.iter().fold(0.0f64, |g, v| g.max(v.abs()));
        if gap.max(cviol) > settings.feasibility_tolerance {
            return Err(SensitivityError::Infeasible {
                dynamics: gap,
                terminal: cviol,
            });
        }

        // active set
        let (xl, xu) = problem.state_bounds();
        let (ul, uu) = problem.control_bounds();
        let tol = settings.active_tolerance;
        let side = |v: f64, lo: f64, hi: f64| -> Option<BoundSide> {
            if v - lo <= tol {
                Some(BoundSide::Lower)
            } else if hi - v <= tol {
                Some(BoundSide::Upper)
            } else {
                None
            }
        };
        let mut held: Vec<ActiveBound> = Vec::new();
        let mut knots: Vec<KnotLayout> = Vec::with_capacity(t);
        let mut next = 0usize;
        for k in 0..t {
            let mut layout = KnotLayout::default();
            for i in 0..nu {
                match side(traj.us[k][i], ul[i], uu[i]) {
                    Some(s) => {
                        held.push(ActiveBound {
                            variable: BoundedVariable::Control,
                            knot: k,
                            index: i,
                            side: s,
                            multiplier: 0.0,
                        });
                        layout.u.push(None);
                    }
                    None => {
                        layout.u.push(Some(next));
                        next += 1;
                    }
                }
            }
            layout.lam = next;
            next += nx;
            for i in 0..nx {
                match side(traj.xs[k + 1][i], xl[i], xu[i]) {
                    Some(s) => {
                        held.push(ActiveBound {
                            variable: BoundedVariable::State,
                            knot: k + 1,
                            index: i,
                            side: s,
                            multiplier: 0.0,
                        });
                        layout.x_next.push(None);
                    }
                    None => {
                        layout.x_next.push(Some(next));
                        next += 1;
                    }
                }
            }
            knots.push(layout);
        }
        let mu_offset = next;
        let n = next + m;

        // the constraint Jacobian J over the free entries (shared by both systems)
        let mut constraint = Triplets {
            entries: Vec::new(),
        };
        for k in 0..t {
            let lay = &knots[k];
            let kd = &kds[k];
            for r in 0..nx {
                let row = lay.lam + r;
                if k > 0 {
                    for (j, at) in knots[k - 1].x_next.iter().enumerate() {
                        if let Some(col) = at {
                            constraint.symmetric(row, *col, kd.fx[(r, j)]);
                        }
                    }
                }
                for (j, at) in lay.u.iter().enumerate() {
                    if let Some(col) = at {
                        constraint.symmetric(row, *col, kd.fu[(r, j)]);
                    }
                }
                if let Some(col) = lay.x_next[r] {
                    constraint.symmetric(row, col, -1.0);
                }
            }
        }
        for r in 0..m {
            for (j, at) in knots[t - 1].x_next.iter().enumerate() {
                if let Some(col) = at {
                    constraint.symmetric(mu_offset + r, *col, cjac[(r, j)]);
                }
            }
        }

        // cost gradient over every entry of z (free and held)
        let grad_u = |k: usize| &kds[k].lu;
        let grad_x = |k: usize| -> DVector<f64> {
            // x_k for k = 1…T; the terminal knot has no cost
            if k < t {
                kds[k].lx.clone()
            } else {
                DVector::zeros(nx)
            }
        };
        let grad_scale = (0..t)
            .map(|k| {
                grad_u(k)
                    .amax()
                    .max(if k > 0 { kds[k].lx.amax() } else { 0.0 })
            })
            .fold(1.0f64, f64::max);

        // multipliers: least squares [I Jᵀ; J 0] [w; y] = [−g; 0]
        let mut ls = Triplets {
            entries: constraint.entries.clone(),
        };
        let mut rhs = vec![0.0; n];
        for k in 0..t {
            let lay = &knots[k];
            for (i, at) in lay.u.iter().enumerate() {
                if let Some(col) = at {
                    ls.symmetric(*col, *col, 1.0);
                    rhs[*col] = -grad_u(k)[i];
                }
            }
            let gx = grad_x(k + 1);
            for (i, at) in lay.x_next.iter().enumerate() {
                if let Some(col) = at {
                    ls.symmetric(*col, *col, 1.0);
                    rhs[*col] = -gx[i];
                }
            }
        }
        let mut least_squares = ls.into_banded(n);
        least_squares
            .factorise(settings.pivot_tolerance)
            .map_err(|e| SensitivityError::SingularKkt {
                what: "constraint Jacobian (dependent constraints at the solution)".into(),
                column: e.column,
                relative_pivot: e.relative_pivot,
            })?;
        least_squares.solve(&mut rhs);
        let stationarity = knots
            .iter()
            .flat_map(|l| l.u.iter().chain(&l.x_next).flatten())
            .fold(0.0f64, |s, &i| s.max(rhs[i].abs()))
            / grad_scale;
        if stationarity > settings.stationarity_tolerance {
            return Err(SensitivityError::NotStationary {
                residual: stationarity,
            });
        }
        let lam: Vec<DVector<f64>> = knots
            .iter()
            .map(|l| DVector::from_column_slice(&rhs[l.lam..l.lam + nx]))
            .collect();
        let mu: Vec<f64> = rhs[mu_offset..n].to_vec();

        // bound multipliers ν = −(∇f + Jᵀy) on the held entries
        let mut state_nu = vec![DVector::zeros(nx); t];
        let mut control_nu = vec![DVector::zeros(nu); t];
        let mut strongly_active = Vec::new();
        let mut weakly_active = Vec::new();
        let mult_tol = settings.multiplier_tolerance * grad_scale;
        for b in &mut held {
            let nu_value = match b.variable {
                BoundedVariable::Control => {
                    let k = b.knot;
                    -(kds[k].lu[b.index] + kds[k].fu.column(b.index).dot(&lam[k]))
                }
                BoundedVariable::State => {
                    let k = b.knot;
                    let mut g = grad_x(k)[b.index] - lam[k - 1][b.index];
                    if k < t {
                        g += kds[k].fx.column(b.index).dot(&lam[k]);
                    } else {
                        g += (0..m).map(|r| cjac[(r, b.index)] * mu[r]).sum::<f64>();
                    }
                    -g
                }
            };
            b.multiplier = nu_value;
            let signed = match b.side {
                BoundSide::Upper => nu_value,
                BoundSide::Lower => -nu_value,
            };
            if signed < -mult_tol {
                return Err(SensitivityError::WrongSignBound {
                    bound: format!(
                        "{:?} {} of knot {} ({:?} bound)",
                        b.variable, b.index, b.knot, b.side
                    ),
                    multiplier: nu_value,
                });
            }
            match b.variable {
                BoundedVariable::Control => control_nu[b.knot][b.index] = nu_value,
                BoundedVariable::State => state_nu[b.knot - 1][b.index] = nu_value,
            }
            if signed > mult_tol {
                strongly_active.push(*b);
            } else {
                weakly_active.push(*b);
            }
        }

        // Which knots need the previous-torque columns of the Hessian differenced: the p columns
        // come exactly from the features' curvature unless a feature whose curvature is not
        // exact depends on the previous torque at that knot (none of the built-in ones: only
        // torque_change, exact, does).
        let inexact: Vec<usize> = problem
            .features
            .features
            .iter()
            .enumerate()
            .filter(|(_, f)| f.curvature() != crate::cost::Curvature::Exact)
            .map(|(i, _)| i)
            .collect();
        let depends_on_p = |k: usize| {
            let g = &feature_gradients[k];
            inexact
                .iter()
                .any(|&i| (2 * nv..3 * nv).any(|r| g[(r, i)] != 0.0))
        };
        // exact Lagrangian Hessian blocks
        let scheme = CurvatureScheme {
            central: settings.central_differences,
            start_state: true,
            previous_torque: true,
        };
        let mut curvature = Curvature::new(problem, scheme);
        let mut kkt = constraint;
        let mut block = DMatrix::zeros(nx + nu, nx + nu);
        let mut hux0 = DMatrix::zeros(nu, nx);
        for k in 0..t {
            curvature.set_previous_torque(depends_on_p(k));
            curvature.running(
                problem,
                &mut ws,
                k,
                traj.xs[k].as_slice(),
                traj.us[k].as_slice(),
                &lam[k],
                &kds[k],
                settings.hessian_step,
                &mut block,
            )?;
            if k == 0 {
                hux0.copy_from(&block.view((nx, 0), (nu, nx)));
            }
            let x_cols: &[Option<usize>] = if k > 0 { &knots[k - 1].x_next } else { &[] };
            let entries: Vec<(usize, usize)> = x_cols
                .iter()
                .enumerate()
                .filter_map(|(i, at)| at.map(|c| (i, c)))
                .chain(
                    knots[k]
                        .u
                        .iter()
                        .enumerate()
                        .filter_map(|(i, at)| at.map(|c| (nx + i, c))),
                )
                .collect();
            for (a, &(ia, ca)) in entries.iter().enumerate() {
                for &(ib, cb) in &entries[a..] {
                    kkt.symmetric(ca, cb, block[(ia, ib)]);
                }
            }
        }
        let mut terminal_block = DMatrix::zeros(nx, nx);
        curvature.terminal(
            problem,
            &mut ws,
            traj.xs[t].as_slice(),
            &mu,
            &mut terminal_block,
        );
        let last: Vec<(usize, usize)> = knots[t - 1]
            .x_next
            .iter()
            .enumerate()
            .filter_map(|(i, at)| at.map(|c| (i, c)))
            .collect();
        for (a, &(ia, ca)) in last.iter().enumerate() {
            for &(ib, cb) in &last[a..] {
                kkt.symmetric(ca, cb, terminal_block[(ia, ib)]);
            }
        }
        let mut kkt = kkt.into_banded(n);
        kkt.factorise(settings.pivot_tolerance)
            .map_err(|e| SensitivityError::SingularKkt {
                what: "KKT matrix (degenerate active set or singular reduced Hessian)".into(),
                column: e.column,
                relative_pivot: e.relative_pivot,
            })?;

        let window = (0..t).map(|k| problem.weights.window_of(k, t)).collect();
        let model = problem.dynamics.model();
        let mut data = Data::<f64>::new(model);
        let zeros = vec![0.0; nv];
        // x_0 = (q0, v0, rnea(q0, v0, 0))
        model.rnea_derivatives(&mut data, &problem.q0, &problem.v0, &zeros);
        let mut dx0_dq0 = DMatrix::zeros(nx, nv);
        for j in 0..nv {
            dx0_dq0[(j, j)] = 1.0;
            for i in 0..nv {
                dx0_dq0[(2 * nv + i, j)] = data.did_dq[(i, j)];
            }
        }
        let multipliers = Multipliers {
            dynamics: lam,
            terminal: mu,
            state_bounds: state_nu,
            control_bounds: control_nu,
        };
        Ok(Self {
            nx,
            nu,
            nv,
            horizon: t,
            n_windows: problem.weights.n_windows(),
            n_features: nf,
            n_target: problem.target.axes.len(),
            knots,
            mu_offset,
            kkt,
            feature_gradients,
            window,
            dx0_dq0,
            fx0: kds[0].fx.clone(),
            hux0,
            multipliers,
            strongly_active,
            weakly_active,
            stationarity,
        })
    }

    /// Bounds held with a multiplier above the tolerance.
    pub fn strongly_active(&self) -> &[ActiveBound] {
        &self.strongly_active
    }

    /// Bounds held with a multiplier ≈ 0: the derivative is one-sided there (given with the
    /// bound held).
    pub fn weakly_active(&self) -> &[ActiveBound] {
        &self.weakly_active
    }

    /// The recovered multipliers (costates λ_1…λ_T, μ, bound ν).
    pub fn multipliers(&self) -> &Multipliers {
        &self.multipliers
    }

    /// Stationarity residual of the recovered multipliers relative to `max(1, ‖∇f‖∞)`.
    pub fn stationarity(&self) -> f64 {
        self.stationarity
    }

    /// Number of unknowns of the KKT system.
    pub fn kkt_order(&self) -> usize {
        self.kkt.order()
    }

    /// Number of constrained target coordinates.
    pub fn n_target(&self) -> usize {
        self.n_target
    }

    /// Every parameter, in the order weights (window-major), targets, start posture.
    pub fn parameters(&self) -> Vec<Parameter> {
        let mut p = Vec::new();
        for window in 0..self.n_windows {
            for feature in 0..self.n_features {
                p.push(Parameter::Weight { window, feature });
            }
        }
        p.extend((0..self.n_target).map(|coordinate| Parameter::Target { coordinate }));
        p.extend((0..self.nv).map(|joint| Parameter::StartPosture { joint }));
        p
    }

    /// `−r_θ`: the right-hand side of the forward system for θ, and `dx_0/dθ`.
    fn forward_rhs(&self, p: Parameter, rhs: &mut [f64]) -> Result<DVector<f64>, SensitivityError> {
        rhs.fill(0.0);
        let mut dx0 = DVector::zeros(self.nx);
        match p {
            Parameter::Weight { window, feature } => {
                if window >= self.n_windows || feature >= self.n_features {
                    return Err(self.unknown(p));
                }
                self.weight_rhs(window, |c, g| rhs[c] -= g[feature]);
            }
            Parameter::Target { coordinate } => {
                if coordinate >= self.n_target {
                    return Err(self.unknown(p));
                }
                rhs[self.mu_offset + coordinate] = 1.0;
            }
            Parameter::StartPosture { joint } => {
                if joint >= self.nv {
                    return Err(self.unknown(p));
                }
                dx0.copy_from(&self.dx0_dq0.column(joint));
                let hu = &self.hux0 * &dx0;
                for (i, at) in self.knots[0].u.iter().enumerate() {
                    if let Some(c) = at {
                        rhs[*c] = -hu[i];
                    }
                }
                let fx = &self.fx0 * &dx0;
                for r in 0..self.nx {
                    rhs[self.knots[0].lam + r] = -fx[r];
                }
            }
        }
        Ok(dx0)
    }

    /// Calls `add(c, g)` for every free entry `c` of the knots of `window` (the `x_k` of
    /// knots k > 0, which sit in the previous knot's layout, and the `u_k`), `g` the row of
    /// `dt ∇φ` over the features at that entry: `∂(∇_z L)/∂W[window][i] = g[i]` there.
    fn weight_rhs(&self, window: usize, mut add: impl FnMut(usize, &[f64])) {
        let nf = self.n_features;
        let mut row = vec![0.0; nf];
        for k in (0..self.horizon).filter(|&k| self.window[k] == window) {
            let g = &self.feature_gradients[k];
            let mut put = |r: usize, c: usize| {
                for (f, v) in row.iter_mut().enumerate() {
                    *v = g[(r, f)];
                }
                add(c, &row);
            };
            if k > 0 {
                for (i, at) in self.knots[k - 1].x_next.iter().enumerate() {
                    if let Some(c) = at {
                        put(i, *c);
                    }
                }
            }
            for (i, at) in self.knots[k].u.iter().enumerate() {
                if let Some(c) = at {
                    put(self.nx + i, *c);
                }
            }
        }
    }

    /// The forward form for every weight at once: `∂x_k[i]/∂W[s][f]` for the first `rows`
    /// entries of each state `x_0 … x_T` (e.g. 2·nv for (q, v)), at row `k·rows + i` and
    /// column `s·N_Φ + f` (window-major, as [`SolutionSensitivity::parameters`]); the rows of
    /// `x_0` are zero. The same numbers as [`SolutionSensitivity::tangent`] per weight, from
    /// block solves of [`banded::BLOCK`] weights each that skip the rows before the window.
    pub fn weight_state_tangents(&self, rows: usize) -> Result<DMatrix<f64>, SensitivityError> {
        if rows > self.nx {
            return Err(SensitivityError::Dimension {
                reason: format!("{rows} state rows asked of states of {}", self.nx),
            });
        }
        let nf = self.n_features;
        let n = self.kkt.order();
        let mut out = DMatrix::zeros((self.horizon + 1) * rows, self.n_windows * nf);
        let mut block = vec![[0.0; banded::BLOCK]; n];
        for window in 0..self.n_windows {
            for lanes in (0..nf).step_by(banded::BLOCK) {
                let width = (nf - lanes).min(banded::BLOCK);
                block.fill([0.0; banded::BLOCK]);
                let mut first = n;
                self.weight_rhs(window, |c, g| {
                    first = first.min(c);
                    for (lane, v) in block[c][..width].iter_mut().enumerate() {
                        *v -= g[lanes + lane];
                    }
                });
                if first == n {
                    continue;
                }
                self.kkt.solve_block(&mut block, first);
                for (k, lay) in self.knots.iter().enumerate() {
                    for (i, at) in lay.x_next[..rows].iter().enumerate() {
                        if let Some(c) = at {
                            for lane in 0..width {
                                out[((k + 1) * rows + i, window * nf + lanes + lane)] =
                                    block[*c][lane];
                            }
                        }
                    }
                }
            }
        }
        Ok(out)
    }

    fn unknown(&self, p: Parameter) -> SensitivityError {
        SensitivityError::Dimension {
            reason: format!(
                "no parameter {p:?} (N_w = {}, N_Φ = {}, {} target coordinate(s), nv = {})",
                self.n_windows, self.n_features, self.n_target, self.nv
            ),
        }
    }

    /// Forward form: `dx_k/dθ`, `du_k/dθ` for one parameter (one banded solve).
    pub fn tangent(&self, p: Parameter) -> Result<TrajectoryTangent, SensitivityError> {
        let mut sol = vec![0.0; self.kkt.order()];
        let dx0 = self.forward_rhs(p, &mut sol)?;
        self.kkt.solve(&mut sol);
        let mut xs = vec![dx0];
        let mut us = Vec::with_capacity(self.horizon);
        for lay in &self.knots {
            us.push(DVector::from_iterator(
                self.nu,
                lay.u.iter().map(|at| at.map_or(0.0, |c| sol[c])),
            ));
            xs.push(DVector::from_iterator(
                self.nx,
                lay.x_next.iter().map(|at| at.map_or(0.0, |c| sol[c])),
            ));
        }
        Ok(Trajectory { xs, us })
    }

    /// Adjoint form: for a scalar Φ of the trajectory with gradients `dphi_dx[k] = ∂Φ/∂x_k`
    /// (k = 0…T, nx entries each, or 2·nv for the (q, v) part alone) and `dphi_du[k] =
    /// ∂Φ/∂u_k` (empty: Φ does not depend on the controls), `dΦ/dθ` for every parameter with one
    /// banded solve.
    pub fn gradient(
        &self,
        dphi_dx: &[DVector<f64>],
        dphi_du: &[DVector<f64>],
    ) -> Result<ParameterGradient, SensitivityError> {
        let (nx, nu, t) = (self.nx, self.nu, self.horizon);
        if dphi_dx.len() != t + 1
            || dphi_dx
                .iter()
                .any(|g| g.len() != nx && g.len() != 2 * self.nv)
            || !(dphi_du.is_empty()
                || (dphi_du.len() == t && dphi_du.iter().all(|g| g.len() == nu)))
        {
            return Err(SensitivityError::Dimension {
                reason: format!(
                    "the gradient needs {} state rows of {nx} (or {}) entries and none or {t} control rows of {nu}",
                    t + 1,
                    2 * self.nv
                ),
            });
        }
        let gx = |k: usize, i: usize| dphi_dx[k].get(i).copied().unwrap_or(0.0);
        let mut zeta = vec![0.0; self.kkt.order()];
        for (k, lay) in self.knots.iter().enumerate() {
            if !dphi_du.is_empty() {
                for (i, at) in lay.u.iter().enumerate() {
                    if let Some(c) = at {
                        zeta[*c] = dphi_du[k][i];
                    }
                }
            }
            for (i, at) in lay.x_next.iter().enumerate() {
                if let Some(c) = at {
                    zeta[*c] = gx(k + 1, i);
                }
            }
        }
        self.kkt.solve(&mut zeta);
        // weights: dΦ/dW[s][i] = −Σ_{k ∈ s} ζ_kᵀ dt∇φ_i
        let mut weights = DMatrix::zeros(self.n_windows, self.n_features);
        for k in 0..t {
            let g = &self.feature_gradients[k];
            let s = self.window[k];
            for f in 0..self.n_features {
                let mut d = 0.0;
                if k > 0 {
                    for (i, at) in self.knots[k - 1].x_next.iter().enumerate() {
                        if let Some(c) = at {
                            d += zeta[*c] * g[(i, f)];
                        }
                    }
                }
                for (i, at) in self.knots[k].u.iter().enumerate() {
                    if let Some(c) = at {
                        d += zeta[*c] * g[(nx + i, f)];
                    }
                }
                weights[(s, f)] -= d;
            }
        }
        let target = (0..self.n_target)
            .map(|a| zeta[self.mu_offset + a])
            .collect();
        // q0: −ζᵀ r + ∂Φ/∂x_0 · e, with r = (H_{u0x0} e on u_0, F_x(0) e on λ_1)
        let start_posture = (0..self.nv)
            .map(|j| {
                let e = self.dx0_dq0.column(j);
                let hu = &self.hux0 * e;
                let fx = &self.fx0 * e;
                let mut d = 0.0;
                for (i, at) in self.knots[0].u.iter().enumerate() {
                    if let Some(c) = at {
                        d -= zeta[*c] * hu[i];
                    }
                }
                for r in 0..nx {
                    d -= zeta[self.knots[0].lam + r] * fx[r];
                }
                d + (0..nx).map(|i| gx(0, i) * e[i]).sum::<f64>()
            })
            .collect();
        Ok(ParameterGradient {
            weights,
            target,
            start_posture,
        })
    }
}
