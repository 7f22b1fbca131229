//! Constrained DDP: feasibility-driven DDP (FDDP) with Gauss–Newton curvature, an exact step on
//! the terminal equalities, and an augmented Lagrangian on the bounds.
//!
//! # Problem
//! Over the augmented state `x = (q, v, p)` (nx = 3·nv; `p` the previous torque) and controls
//! `u` (nu = nv) of [`OcpProblem`]: minimise `J = Σ_{k<T} l_k(x_k, u_k)` subject to
//! `x_{k+1} = F(x_k, u_k)`, `x_0 = x̄_0`, the terminal equalities `c(x_T) = 0` (hand coordinate
//! `= value` in m, and with `rest` `v_T = 0` in rad/s), state bounds at knots 1…T and control
//! bounds at knots 0…T−1. The solution is the constrained optimum itself (a KKT point), not
//! the minimiser of a penalised problem.
//!
//! # Merit: augmented Lagrangian
//! `φ(x, u) = J + ψ_e + Σ ψ_b` with
//! - terminal equalities (multipliers μ, penalty ρ_e): `ψ_e = μᵀc + (ρ_e/2)|c|²`;
//! - each bound written `g ≤ 0` (`g = lb − w` or `w − ub` for a state or control entry `w`;
//!   multiplier ν ≥ 0, penalty ρ_b), the Powell–Hestenes–Rockafellar term
//!   `ψ_b = (max(0, ν + ρ_b g)² − ν²)/(2ρ_b)`. It is C¹ and piecewise quadratic, and exact in
//!   its derivatives because the bounds are linear.
//!
//! First-order multiplier estimates `μ̃ = μ + ρ_e c`, `ν̃ = max(0, ν + ρ_b g)` are what
//! [`OcpSolution::terminal_multipliers`] and the KKT residual use.
//!
//! # One iteration
//! 1. **Linearise** every knot ([`OcpProblem::calc_diff`]): `F_x`, `F_u`, `l_x`, `l_u` and the
//!    PSD (Gauss–Newton) blocks `l_xx`, `l_ux`, `l_uu`; the gaps `f̄_{k+1} = F(x_k, u_k) − x_{k+1}`
//!    (`f̄_0 = x̄_0 − x_0`); `c`, `C_x` and the constraint curvature `∇²c_i` (central differences
//!    of `C_x`, step 1e-6 rad). If the Gauss–Newton iteration stalls (five consecutive full
//!    steps contracting the stationarity by less than ½), the blocks become the exact Hessian of
//!    the knot Lagrangian `l_k + λ_{k+1}ᵀF` ([`OcpProblem::lagrangian_hessian`]: analytic, from
//!    the features' exact curvature and the dual-number tangents of the dynamics; by forward
//!    differences of its gradient, 3·nv extra evaluations per knot, where a feature or the
//!    integrator has no second derivatives), until a line search fails. The correction
//!    `E_k = H_k − G_k` (exact minus Gauss–Newton block) is kept: the next exact iterations use their own
//!    Gauss–Newton blocks plus `E_k` (no extra evaluation) until one after the first
//!    contracts the stationarity by less than ½, which differences anew. Warm-started solves of
//!    inverse optimal control (the DOC again with slightly other weights) stall this way after
//!    about five Gauss–Newton steps and then converge in two or three exact ones.
//!    Otherwise, near the solution (stationarity ≤ 1e-2 · s_d and every equality and bound
//!    violated by at most 1e-4), the Gauss–Newton blocks get a **secant correction** `C_k`
//!    (module `secant`, [`DdpSettings::secant_correction`]): after each step, the symmetric
//!    rank-one update that makes `(G_k + C_k) s_k = y_k`, `s_k` the knot's step and `y_k` the
//!    change of its Lagrangian gradient `∇(l_k + λ_{k+1}ᵀF)` along it (costates of the previous
//!    iterate) — the curvature the Gauss–Newton blocks leave out, learnt from the derivatives
//!    the iteration computes anyway. It shortens the linear tail (on the reference DOCs 173 →
//!    150 iterations, −6 % instructions); a step taken with it that is not a full step
//!    contracting the stationarity by ½, or a `Q_uu` it makes indefinite, ends it for the
//!    solve (the step re-solved with the Gauss–Newton blocks), and a failed line search resets
//!    it.
//! 2. **Backward pass** (FDDP Riccati recursion, Levenberg–Marquardt regularisation `r`):
//!    `V_x(T) = C_xᵀμ̃ + ∂ψ_b/∂x_T`,
//!    `V_xx(T) = ρ_e C_xᵀC_x + PSD(Σ μ̃_i ∇²c_i) + ∂²ψ_b/∂x_T²`; for k = T−1…0, with
//!    `V⁺ = V_x' + V_xx' f̄_{k+1}`:
//!    `Q_x = l_x + F_xᵀV⁺`, `Q_u = l_u + F_uᵀV⁺`, `Q_xx = l_xx + F_xᵀV_xx'F_x`,
//!    `Q_ux = l_ux + F_uᵀV_xx'F_x`, `Q_uu = l_uu + F_uᵀV_xx'F_u + r·I` (plus the bound pieces),
//!    `k = −Q_uu⁻¹Q_u`, `K = −Q_uu⁻¹Q_ux`, `V_x = Q_x + KᵀQ_u`, `V_xx = Q_xx + KᵀQ_ux`.
//!    If a `Q_uu` is not positive definite, `r ← 10 r` and the pass is repeated.
//! 3. **Exact terminal step**: the LQ solution is affine in a change δμ of the terminal
//!    multipliers (`∂k_k/∂μ = −Q_uu⁻¹F_uᵀ∂V_x(k+1)/∂μ`, `∂V_x(k)/∂μ = (F_x + F_uK_k)ᵀ∂V_x(k+1)/∂μ`,
//!    `∂V_x(T)/∂μ = C_xᵀ`); one m×m solve makes the step satisfy the linearised equalities
//!    `c + C_x δx_T = 0`, and `μ ← μ + δμ` is the multiplier of that equality-constrained LQ
//!    subproblem (an SQP step for the equalities: no outer loop is needed for them).
//! 4. **Bound active set of the step**: the LQ model uses the quadratic PHR piece of each bound
//!    that is active at the *end* of the step; the step is re-solved while that set changes (a
//!    primal-dual active-set iteration on the piecewise-quadratic model, at most
//!    [`DdpSettings::active_set_refinements`] re-solves; far from the solution it may cycle,
//!    and the last step is used — the line search judges it with the exact PHR terms).
//! 5. **Line search** on φ along the FDDP rollout `x̂_0 = x_0 + α f̄_0`,
//!    `û_k = u_k + α k_k + K_k(x̂_k − x_k)`, `x̂_{k+1} = F(x̂_k, û_k) − (1 − α) f̄_{k+1}`, α = 1, ½, …:
//!    accepted when `φ(α) − φ(0) ≤ armijo · m(α)`, `m(α)` the model change (quadratic part plus
//!    the exact PHR terms). `r ← r/10` after a step α ≥ ½, `r ← 10 r` after α ≤ ⅛ or a failure.
//!
//! # Costates, KKT residual and stopping test
//! The costates are the value gradients `λ_k = V_x(k)` of the backward pass at the iterate (in
//! the sign convention of [`crate::ocp::Multipliers`]); with them the x-stationarity residual
//! is `−K_kᵀQ_u` and the u-stationarity `Q_u`. (Costates from the open-loop recursion
//! `λ_k = l_x + F_xᵀλ_{k+1}` amplify round-off through unstable dynamics.) The solve stops with
//! [`SolveStatus::Converged`] when
//! `‖∇_{x,u}L‖∞ ≤ stationarity_tolerance · s_d` (cost units per unit of the variable, e.g. per
//! N·m; `s_d = max(1, ‖μ̃‖∞/100)` as in IPOPT), every equality and bound holds to
//! `constraint_tolerance` (m, rad, rad/s, N·m) with `|min(−g, ν̃)| ≤ constraint_tolerance`
//! (complementarity), and the gaps are below `dynamics_tolerance`. The returned KKT residual is
//! [`OcpProblem::kkt_residual`] at the returned trajectory and multipliers.
//!
//! # Outer loop (bounds)
//! When the stationarity is below the inner tolerance ω (initially
//! [`DdpSettings::inner_tolerance`]) the multipliers are updated, `μ ← μ̃`, `ν ← ν̃`; if the
//! AL violation measure `max(|c|, |min(−g, ν̃)|)` did not fall by
//! [`DdpSettings::violation_decrease`] since the previous update, `ρ_e, ρ_b ← 10 ρ`; reaching
//! [`DdpSettings::penalty_max`] that way ends with [`SolveStatus::Infeasible`] (e.g. a target
//! out of reach). `ω ← max(0.1 ω, stationarity_tolerance)` after each update.
//!
//! # Warm starts
//! A warm start's controls are used if they fit (T × nu, finite), with its states if they fit
//! too (FDDP closes the gaps), else with the rollout of its controls; a warm start whose
//! controls do not fit is ignored (the default initial guess is used). Its multipliers are
//! estimated by least squares over the u-stationarity conditions: the terminal μ and the ν of
//! the bounds active (within 1e-7) at the warm start, so that a warm start at a solution
//! converges at once.
//!
//! # Retry of a failed cold solve
//! A solve from the default initial guess that ends `Infeasible` or `NumericalFailure` before
//! [`DdpSettings::max_iterations`] is solved once more from the same guess, with both initial
//! penalties raised to [`DdpSettings::retry_penalty`] (default 1e5, 100× the default ones; 0:
//! no retry) and the iterations the first attempt left (`max_iterations` bounds both
//! together, so a `MaxIterations` solve is not retried): a stronger pull toward the target from
//! the first iteration leaves the basins where the augmented Lagrangian settles short of a
//! reachable target. The retry's solution is returned if it converged, else the first
//! attempt's; the iterations reported (and seen by the observer, numbered from 1 again for the
//! retry) are both attempts'. A warm-started solve is not retried (its caller, e.g. an IRL
//! trial, has a better start to fall back on). On 3 000 random 2-DOF problems
//! (`tests/solver_robustness.rs`, seeds 100–129), 53 of the 2 478 reachable ones failed
//! without the retry and 38 with it (none new); a converged solve is the same as without the
//! retry, bit for bit. A run file's DDP settings written before the retry existed read with it
//! on.
//!
//! Non-convergence is a status: [`SolveStatus::MaxIterations`], [`SolveStatus::Infeasible`],
//! [`SolveStatus::NumericalFailure`] (a NaN or a dynamics error, or the regularisation
//! exceeding its maximum); the solver never panics on a valid problem.

mod augmented;
mod fixed;
mod linalg;
mod secant;
mod solver;

#[cfg(doc)]
use super::SolveStatus;
use super::{IterationReport, OcpProblem, OcpSolution, OcpSolver, SolveProfile, Trajectory};
use serde::{Deserialize, Serialize};

/// Settings of [`DdpSolver`]; every field has a default (serde fills missing fields from
/// [`Default`]). Stationarity is in cost units per unit of the variable (per N·m for controls,
/// per rad, rad/s for states); violations in the constraint's unit (m, rad, rad/s, N·m).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DdpSettings {
    /// Maximum number of DDP iterations (backward pass + line search), over all outer updates.
    /// Default 500.
    pub max_iterations: usize,
    /// Stop when `‖∇_{x,u}L‖∞ ≤ stationarity_tolerance · s_d`, `s_d = max(1, ‖μ̃‖∞/100)`.
    /// Default 1e-8.
    pub stationarity_tolerance: f64,
    /// … and the largest violation of an equality or bound, and of complementarity
    /// `|min(−g, ν̃)|`, is below this. Default 1e-9.
    pub constraint_tolerance: f64,
    /// … and the largest dynamics gap `|F(x_k, u_k) − x_{k+1}|` is below this. Default 1e-9.
    pub dynamics_tolerance: f64,
    /// Initial penalty ρ_e of the terminal equalities (cost per m²). Default 1e3.
    pub penalty_equality: f64,
    /// Initial penalty ρ_b of the bounds (cost per unit²). Default 1e3.
    pub penalty_bound: f64,
    /// Factor of a penalty increase. Default 10.
    pub penalty_increase: f64,
    /// Largest penalty; needing to go beyond it with the constraints still violated ends the
    /// solve as Infeasible. Default 1e10.
    pub penalty_max: f64,
    /// Required decrease factor of the AL violation measure between outer updates (else the
    /// penalties grow). Default 0.1.
    pub violation_decrease: f64,
    /// Stationarity tolerance ω_0 of the first inner solve (outer update when reached).
    /// Default 1e-3.
    pub inner_tolerance: f64,
    /// `ω ← ω · inner_tolerance_decrease` after each outer update (floored at
    /// `stationarity_tolerance`). Default 0.1.
    pub inner_tolerance_decrease: f64,
    /// Initial Levenberg–Marquardt regularisation `r` added to every `Q_uu`. Default 1e-9.
    pub regularization_initial: f64,
    /// Smallest regularisation. Default 1e-12.
    pub regularization_min: f64,
    /// Largest regularisation; beyond it the solve ends as NumericalFailure. Default 1e9.
    pub regularization_max: f64,
    /// Factor of a regularisation change. Default 10.
    pub regularization_factor: f64,
    /// Sufficient-decrease fraction of the predicted merit change (Armijo). Default 1e-4.
    pub armijo: f64,
    /// Smallest step of the backtracking line search (halving from 1). Default 2⁻¹⁰.
    pub min_step: f64,
    /// Add the terminal-constraint curvature `PSD(Σ μ̃_i ∇²c_i)` to `V_xx(T)`. Default true.
    pub constraint_curvature: bool,
    /// Solve the linearised terminal equalities exactly in each step (multiplier
    /// sensitivity); if false they are handled by the AL outer loop only. Default true.
    pub exact_terminal_step: bool,
    /// Largest number of re-solves of a step with the bound active set predicted at its end.
    /// Default 10.
    pub active_set_refinements: usize,
    /// Estimate the multipliers of a warm start by least squares. Default true.
    pub estimate_multipliers: bool,
    /// Switch to exact Lagrangian Hessians (analytic, else by differences) when five consecutive full steps
    /// contract the stationarity by less than ½ (a stalled Gauss–Newton iteration), their
    /// correction to the Gauss–Newton blocks kept while the exact steps contract it (module
    /// doc); back to Gauss–Newton after a failed line search. Default true.
    pub exact_hessian_fallback: bool,
    /// A solve from the default initial guess that ends `Infeasible` or `NumericalFailure` is
    /// solved again from it, within the iterations left of `max_iterations`, with both initial
    /// penalties (`penalty_equality`, `penalty_bound`) raised to at least this (module doc,
    /// "Retry of a failed cold solve"); 0: no retry. Default 1e5.
    pub retry_penalty: f64,
    /// Add a secant (SR1) correction of the Gauss–Newton knot blocks near the solution,
    /// learnt from the iteration’s own steps (module doc, step 1), while the
    /// exact-Hessian fallback is not in use. Default true; a settings or run file without it
    /// reads true.
    pub secant_correction: bool,
}

impl Default for DdpSettings {
    fn default() -> Self {
        Self {
            max_iterations: 500,
            stationarity_tolerance: 1e-8,
            constraint_tolerance: 1e-9,
            dynamics_tolerance: 1e-9,
            penalty_equality: 1e3,
            penalty_bound: 1e3,
            penalty_increase: 10.0,
            penalty_max: 1e10,
            violation_decrease: 0.1,
            inner_tolerance: 1e-3,
            inner_tolerance_decrease: 0.1,
            regularization_initial: 1e-9,
            regularization_min: 1e-12,
            regularization_max: 1e9,
            regularization_factor: 10.0,
            armijo: 1e-4,
            min_step: 1.0 / 1024.0,
            constraint_curvature: true,
            exact_terminal_step: true,
            active_set_refinements: 10,
            estimate_multipliers: true,
            exact_hessian_fallback: true,
            retry_penalty: 1e5,
            secant_correction: true,
        }
    }
}

impl DdpSettings {
    /// Checks every field: `max_iterations ≥ 1`; tolerances, penalties, regularisations,
    /// `armijo` and `min_step` finite and > 0; `regularization_min ≤ regularization_initial ≤
    /// regularization_max` and `penalty_* ≤ penalty_max`; factors > 1; `violation_decrease`,
    /// `inner_tolerance_decrease` and `armijo` in (0, 1); `min_step ≤ 1`. Returns `(field,
    /// reason)` on failure.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let fail = |f: &str, r: String| Err((f.to_string(), r));
        if self.max_iterations == 0 {
            return fail("max_iterations", "at least 1".into());
        }
        for (f, v) in [
            ("stationarity_tolerance", self.stationarity_tolerance),
            ("constraint_tolerance", self.constraint_tolerance),
            ("dynamics_tolerance", self.dynamics_tolerance),
            ("penalty_equality", self.penalty_equality),
            ("penalty_bound", self.penalty_bound),
            ("penalty_max", self.penalty_max),
            ("inner_tolerance", self.inner_tolerance),
            ("regularization_initial", self.regularization_initial),
            ("regularization_min", self.regularization_min),
            ("regularization_max", self.regularization_max),
            ("armijo", self.armijo),
            ("min_step", self.min_step),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return fail(f, format!("{v} must be finite and > 0"));
            }
        }
        for (f, v) in [
            ("penalty_increase", self.penalty_increase),
            ("regularization_factor", self.regularization_factor),
        ] {
            if !(v.is_finite() && v > 1.0) {
                return fail(f, format!("{v} must be a finite factor > 1"));
            }
        }
        for (f, v) in [
            ("violation_decrease", self.violation_decrease),
            ("inner_tolerance_decrease", self.inner_tolerance_decrease),
            ("armijo", self.armijo),
        ] {
            if !(v > 0.0 && v < 1.0) {
                return fail(f, format!("{v} must lie strictly between 0 and 1"));
            }
        }
        if self.min_step > 1.0 {
            return fail("min_step", format!("{} must be at most 1", self.min_step));
        }
        if !(self.regularization_min <= self.regularization_initial
            && self.regularization_initial <= self.regularization_max)
        {
            return fail(
                "regularization_initial",
                format!(
                    "{} must lie in [regularization_min, regularization_max] = [{}, {}]",
                    self.regularization_initial, self.regularization_min, self.regularization_max
                ),
            );
        }
        if !(self.retry_penalty.is_finite() && self.retry_penalty >= 0.0) {
            return fail(
                "retry_penalty",
                format!(
                    "{} must be finite and ≥ 0 (0: no retry)",
                    self.retry_penalty
                ),
            );
        }
        for (f, v) in [
            ("penalty_equality", self.penalty_equality),
            ("penalty_bound", self.penalty_bound),
            ("retry_penalty", self.retry_penalty),
        ] {
            if v > self.penalty_max {
                return fail(f, format!("{v} exceeds penalty_max = {}", self.penalty_max));
            }
        }
        Ok(())
    }
}

/// Constrained DDP solver (name `ddp`): FDDP with Gauss–Newton curvature, an exact
/// multiplier step on the terminal equalities and an augmented Lagrangian with active-set
/// refinement on the bounds. See the [module documentation](self) for the recursion, the
/// regularisation, the AL terms and updates, and the stopping test.
///
/// The iteration loop does not allocate. The ≈ 50 buffers per knot of a solve whose sizes
/// depend only on the dimensions (nx, nu, T, number of terminal equalities) are kept per
/// thread after it, up to 4 sets of distinct dimensions, and zeroed for the next solve of the
/// same dimensions on that thread — by this or any other `DdpSolver`; a set of another horizon
/// (the other dimensions the same) is cut or extended to the solve's first, as the
/// demonstrations of an IRL fit have many horizons — so that a solve gives the same bits
/// whatever ran before it, and allocates only for knots beyond the kept horizon; only the problem's workspace, the bounds and the
/// returned trajectory and multipliers are allocated per solve. `solve` takes `&self`, so one
/// solver can serve several threads (each of rayon's workers keeps its own sets).
#[derive(Clone, Debug, Default)]
pub struct DdpSolver {
    /// The settings of every solve.
    pub settings: DdpSettings,
}

impl DdpSolver {
    /// A solver with these settings.
    pub fn new(settings: DdpSettings) -> Self {
        Self { settings }
    }

    /// [`OcpSolver::solve`] with a wall-time profile of the solve by phase (linearisation,
    /// backward pass, terminal step, line-search rollouts, …; see [`SolveProfile`]). The
    /// solution is the same as `solve`'s.
    pub fn solve_profiled(
        &self,
        problem: &OcpProblem,
        warm_start: Option<&Trajectory>,
    ) -> (OcpSolution, SolveProfile) {
        let (solution, profile) = solver::Run::new(problem, &self.settings)
            .profiled()
            .solve_profiled(warm_start, &mut |_| {});
        let mut profile = profile.unwrap_or_default();
        let solution = match self.retry_settings(warm_start, &solution) {
            Some(settings) => {
                let (retry, retry_profile) = solver::Run::new(problem, &settings)
                    .profiled()
                    .solve_profiled(None, &mut |_| {});
                profile.merge(&retry_profile.unwrap_or_default());
                Self::after_retry(solution, retry)
            }
            None => solution,
        };
        (solution, profile)
    }

    /// The settings of the retry of a failed cold solve ([`DdpSettings::retry_penalty`]; the
    /// iterations `first` left of `max_iterations`), or None when there is none (converged,
    /// warm-started, retry off, penalties already at least the retry's, or no iterations left).
    fn retry_settings(
        &self,
        warm_start: Option<&Trajectory>,
        first: &OcpSolution,
    ) -> Option<DdpSettings> {
        let s = &self.settings;
        let stronger = s.retry_penalty > s.penalty_equality || s.retry_penalty > s.penalty_bound;
        // max_iterations bounds both attempts together
        let left = s.max_iterations.saturating_sub(first.iterations);
        if warm_start.is_some()
            || first.status == super::SolveStatus::Converged
            || !stronger
            || left == 0
        {
            return None;
        }
        Some(DdpSettings {
            penalty_equality: s.penalty_equality.max(s.retry_penalty),
            penalty_bound: s.penalty_bound.max(s.retry_penalty),
            max_iterations: left,
            ..s.clone()
        })
    }

    /// The retry's solution if it converged, else the first attempt's; with both attempts'
    /// iterations.
    fn after_retry(first: OcpSolution, retry: OcpSolution) -> OcpSolution {
        let iterations = first.iterations + retry.iterations;
        let mut chosen = if retry.status == super::SolveStatus::Converged {
            retry
        } else {
            first
        };
        chosen.iterations = iterations;
        chosen
    }
}

impl OcpSolver for DdpSolver {
    fn name(&self) -> &str {
        "ddp"
    }

    /// Solves `problem` from `warm_start` (else [`OcpProblem::initial_guess`], retried once
    /// with stronger penalties if it ends `Infeasible` or `NumericalFailure` with iterations
    /// left: module doc); `observer` is called once per DDP iteration of either attempt with
    /// the cost, the KKT residual of the new iterate and the accepted step (0 after a failed
    /// line search).
    fn solve(
        &self,
        problem: &OcpProblem,
        warm_start: Option<&Trajectory>,
        observer: &mut dyn FnMut(&IterationReport),
    ) -> OcpSolution {
        let first = solver::Run::new(problem, &self.settings).solve(warm_start, observer);
        match self.retry_settings(warm_start, &first) {
            // the observer sees the retry's iterations numbered from 1 again
            Some(settings) => {
                let retry = solver::Run::new(problem, &settings).solve(None, observer);
                Self::after_retry(first, retry)
            }
            None => first,
        }
    }

    /// A copy with [`DdpSettings::stationarity_tolerance`] = `max(own, tolerance)`.
    fn with_stationarity_tolerance_at_least(
        &self,
        tolerance: f64,
    ) -> Option<Box<dyn OcpSolver + '_>> {
        let mut settings = self.settings.clone();
        settings.stationarity_tolerance = settings.stationarity_tolerance.max(tolerance);
        Some(Box::new(DdpSolver::new(settings)))
    }

    /// A copy with [`DdpSettings::max_iterations`] = `min(own, iterations)` (at least 1).
    fn with_max_iterations_at_most(&self, iterations: usize) -> Option<Box<dyn OcpSolver + '_>> {
        let mut settings = self.settings.clone();
        settings.max_iterations = settings.max_iterations.min(iterations).max(1);
        Some(Box::new(DdpSolver::new(settings)))
    }
}
