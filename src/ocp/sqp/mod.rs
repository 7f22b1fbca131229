//! Sequential quadratic programming (multiple shooting) with Clarabel QP subproblems.
//!
//! Variables `w = (x_1…x_T, u_0…u_{T−1})` (x_0 fixed), multipliers `y = (λ_1…λ_T, μ)` of the
//! equalities `c(w) = ((F(x_k, u_k) − x_{k+1})_k, c_T(x_T))` and `ν` of the bounds, with the
//! signs of the module doc of `evaluation`. Each iteration:
//!
//! 1. **QP** over the increments `d = (dx_1…dx_T, du_0…du_{T−1})` (`dx_0 = 0`):
//!    `min Σ_k ½ z_kᵀ H_k z_k + l_x·dx_k + l_u·du_k` (`z_k = (dx_k, du_k)`, plus `½ dx_Tᵀ H_T dx_T`)
//!    s.t. `dx_{k+1} = F_x dx_k + F_u du_k + σ (F(x_k, u_k) − x_{k+1})`,
//!    `C dx_T = −σ c_T(x_T)` and `lb ≤ w + d ≤ ub` on q, v (knots 1…T) and u (knots 0…T−1);
//!    σ = 1 unless the QP is infeasible (then σ = ½, ¼, …: Powell's relaxation).
//!    `H_k` is the exact Lagrangian block `∇²_{(x,u)} (l_k + λ_{k+1}ᵀF)` (`H_T = ∇²(μᵀc_T)`),
//!    analytic (`ocp::curvature`: the features' second derivatives and the dynamics' `λᵀ∇²F`
//!    by dual numbers; forward differences of the exact gradient for a plugin feature without
//!    second derivatives or the RK4 integrator), once the iterate is
//!    nearly feasible ([`SqpSettings::exact_curvature_below`]), else the features'
//!    Gauss–Newton block. The exact blocks are indefinite; a backward Riccati recursion turns
//!    them into positive semidefinite blocks that give the *same* QP solution (module
//!    `riccati`; augmented with the terminal equalities and the active bounds, which changes
//!    nothing at the solution, and shifted by a Levenberg δ only where the recursion still finds
//!    a `Q_uu` that is not positive definite). Clarabel solves the QP, re-used through
//!    `update_P/q/A/b` while the sparsity pattern is unchanged; the bound rows are screened to a
//!    working set that yields the same step ([`SqpSettings::bound_screening`], module `qp`).
//!    Its duals give the multiplier estimates `(y⁺, ν⁺)`.
//! 2. **Line search** (Armijo backtracking `φ(α) ≤ φ(0) + η α φ′(0)`) on the
//!    augmented-Lagrangian merit `φ_ρ(w) = J(w) + y⁺ᵀc(w) + ½ρ‖c(w)‖₂²` along `w + α d`, the
//!    multipliers reset to the QP's (or, with [`SqpSettings::merit_multiplier_search`], along
//!    `(w + α d, y + α (y⁺ − y))`), ρ raised until `φ′(0) ≤ −½ dᵀP d`. Bounds are linear: the
//!    start is projected onto them and the iterates stay inside. A solve that does not converge
//!    is repeated once with the multiplier search ([`SqpSettings::retry_with_multiplier_search`]).
//! 3. **Stopping test** at the new iterate with its multipliers: the KKT residual of
//!    [`OcpProblem::kkt_residual`] — `‖∇_w L‖∞ ≤ stationarity_tolerance · max(1, ‖∇_w J‖∞)`,
//!    dynamics gaps and constraint violation `≤ feasibility_tolerance` — and complementarity
//!    `max |ν_i| · (distance to the bound on ν_i's side) ≤ complementarity_tolerance`. The
//!    returned [`OcpSolution::kkt`] is [`OcpProblem::kkt_residual`] itself.
//!
//! Units: the cost J is `Σ_k dt Σ_i W φ_i` in the features' units; gaps and violations are in
//! the state's units (rad, rad/s; N·m for p) and in m for the terminal position.
//!
//! Non-convergence is a status: `Infeasible` when the QP stays inconsistent (relaxation
//! σ ≤ [`SqpSettings::infeasible_relaxation`] for several iterations, or below
//! [`SqpSettings::min_relaxation`]), `NumericalFailure` on a NaN, a failed QP or line search,
//! `MaxIterations` otherwise.

mod hessian;
mod qp;
mod riccati;

use super::curvature::{Curvature, CurvatureScheme};
use super::profile::Profiler;
use super::{
    IterationReport, KktResidual, KnotDerivatives, Multipliers, OcpProblem, OcpSolution, OcpSolver,
    ProblemWorkspace, SolveProfile, SolveStatus, Trajectory,
};
use nalgebra::{DMatrix, DVector};
use qp::{QpOutcome, QpSubproblem};
use riccati::Riccati;
use serde::{Deserialize, Serialize};

/// Settings of [`SqpSolver`]. Every field has a documented default (`SqpSettings::default()`,
/// also used for fields missing from a serialised table).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SqpSettings {
    /// Maximum number of SQP iterations. Default 100.
    pub max_iterations: usize,
    /// Bound on `‖∇_{(x,u)} L‖∞ / max(1, ‖∇_{(x,u)} J‖∞)` (the stationarity relative to the
    /// cost gradient's scale, absolute for the study's costs). Default 1e-8.
    pub stationarity_tolerance: f64,
    /// Bound on the dynamics gaps and on the violation of the terminal equalities and bounds
    /// (state units; m). Default 1e-9.
    pub feasibility_tolerance: f64,
    /// Bound on `|ν_i| · margin_i` over the bound multipliers. Default 1e-8.
    pub complementarity_tolerance: f64,

    /// Use the exact Lagrangian curvature once the constraint violation
    /// `max(‖gaps‖∞, ‖c_T‖∞)` is at most this (`f64::INFINITY`: always; negative: never, i.e.
    /// Gauss–Newton only). After an exact step shortened below ¼ by the line search the
    /// iterations use Gauss–Newton until a full step. Default 0.1.
    pub exact_curvature_below: f64,
    /// Relative forward-difference step `h_j = step · (1 + |z_j|)` of the exact curvature where
    /// it is not analytic (a plugin feature without second derivatives, RK4). Default 1e-7.
    pub finite_difference_step: f64,
    /// Relative eigenvalue floor of the Riccati `Q_uu` blocks: an eigenvalue below
    /// `floor · max|eig|` counts as not positive definite. Default 1e-6.
    pub eigenvalue_floor: f64,
    /// Largest Levenberg shift δ with which the exact Hessian is used; beyond it the iteration
    /// uses the Gauss–Newton Hessian (far from a solution the multiplier estimates, hence the
    /// exact curvature, are unreliable). Default 1e-3.
    pub exact_regularization_max: f64,
    /// First Levenberg shift δ (added to every Hessian block) tried when the Riccati recursion
    /// finds a `Q_uu` that is not positive definite. Default 1e-4.
    pub regularization_initial: f64,
    /// Factor by which δ grows after a failed recursion and shrinks after each iteration
    /// (below `regularization_initial` it drops to 0). Default 10.
    pub regularization_factor: f64,
    /// Largest δ tried with the Gauss–Newton Hessian before the solve ends
    /// `NumericalFailure`. Default 1e6.
    pub regularization_max: f64,
    /// First augmentation ρ tried when the recursion fails without: it adds
    /// `½ρ‖C dx_T + σc‖²` (zero on the linearised terminal equalities) and `½ρ(a·d − m)²` for
    /// each bound `a·d ≤ m` active at the last QP solution (zero where it binds) to the QP
    /// objective, which leaves its solution and multipliers unchanged but lets the recursion
    /// see the constrained directions. Augmented bounds that turn out not to bind are dropped
    /// and the QP solved again. Default 1.
    pub augmentation_initial: f64,
    /// Growth (and per-iteration decay) factor of ρ. Default 100.
    pub augmentation_factor: f64,
    /// Largest ρ tried before δ is raised. Default 1e6.
    pub augmentation_max: f64,
    /// Rounds per iteration in which augmented bounds that do not bind at the QP solution are
    /// dropped and the QP solved again; if some still do not bind, the iteration uses the
    /// Gauss–Newton Hessian. Default 3.
    pub augmentation_rounds: usize,

    /// Search the multipliers with the step, along `(d, y⁺ − y)` (`true`, Schittkowski's
    /// augmented-Lagrangian line search), instead of resetting them to the QP's `y⁺` and
    /// searching `J + y⁺ᵀc + ½ρ‖c‖²` along d (`false`; far fewer, fuller steps on hard cases).
    /// Default false.
    pub merit_multiplier_search: bool,
    /// When a solve with the reset merit (`merit_multiplier_search = false`) does not converge,
    /// solve again from the start with the multiplier search and the remaining iterations (so
    /// `max_iterations` bounds both together); the iterations of both attempts are counted and
    /// reported, the first attempt's result is returned unless the second converges.
    /// Default true.
    pub retry_with_multiplier_search: bool,
    /// Initial penalty ρ of the merit function. Default 1.
    pub initial_penalty: f64,
    /// Largest penalty ρ. Default 1e10.
    pub max_penalty: f64,
    /// Armijo sufficient-decrease constant η. Default 1e-4.
    pub armijo: f64,
    /// Backtracking factor of the step length. Default 0.5.
    pub backtracking: f64,
    /// Smallest step length tried before the line search fails. Default 1e-8.
    pub min_step: f64,

    /// Clarabel's gap and feasibility tolerances near convergence. Default 1e-10.
    pub qp_tolerance: f64,
    /// Clarabel's tolerances far from convergence: each QP is solved to
    /// `clamp(0.01 · max(‖∇L‖∞, gaps, violation), qp_tolerance, qp_tolerance_loose)` of the
    /// current iterate, 100× tighter than the last one when that residual fell by less than
    /// half. Default 1e-4.
    pub qp_tolerance_loose: f64,
    /// Iterative refinement of Clarabel's linear solves (more robust, ~1.5× slower).
    /// Default false.
    pub qp_iterative_refinement: bool,
    /// Clarabel's iteration limit per QP. Default 100.
    pub qp_max_iterations: u32,
    /// Bound screening: the QP holds only the bound rows of a working set — the bounds within
    /// `screening_margin` of their range at the iterate (they leave it beyond 2 × that) and,
    /// when a step crosses a left-out bound, every bound within `screening_margin` after that
    /// step (then the QP is solved again). The step and multipliers are those of the QP with
    /// every bound row, at a fraction of the cost. `false`: every finite bound is always a
    /// row. Default true.
    pub bound_screening: bool,
    /// Margin, as a fraction of the bound's range `ub − lb`, below which a bound joins the
    /// working set. Default 0.1.
    pub screening_margin: f64,
    /// A bound joins the working set together with the same bound at the knots within this
    /// distance. Default 3.
    pub screening_pad: usize,
    /// Smallest relaxation σ of the linearised equalities tried on an infeasible QP before the
    /// solve ends `Infeasible`. Default 1e-3.
    pub min_relaxation: f64,
    /// The solve ends `Infeasible` when the QP needs a relaxation σ ≤ this for
    /// `infeasible_iterations` consecutive iterations (the constraints stay inconsistent, e.g.
    /// a target out of reach). Default 1/16.
    pub infeasible_relaxation: f64,
    /// See `infeasible_relaxation`. Default 5.
    pub infeasible_iterations: usize,
}

impl Default for SqpSettings {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            stationarity_tolerance: 1e-8,
            feasibility_tolerance: 1e-9,
            complementarity_tolerance: 1e-8,
            exact_curvature_below: 0.1,
            finite_difference_step: 1e-7,
            eigenvalue_floor: 1e-6,
            exact_regularization_max: 1e-3,
            regularization_initial: 1e-4,
            regularization_factor: 10.0,
            regularization_max: 1e6,
            augmentation_initial: 1.0,
            augmentation_factor: 100.0,
            augmentation_max: 1e6,
            augmentation_rounds: 3,
            merit_multiplier_search: false,
            retry_with_multiplier_search: true,
            initial_penalty: 1.0,
            max_penalty: 1e10,
            armijo: 1e-4,
            backtracking: 0.5,
            min_step: 1e-8,
            qp_tolerance: 1e-10,
            qp_tolerance_loose: 1e-4,
            qp_iterative_refinement: false,
            qp_max_iterations: 100,
            bound_screening: true,
            screening_margin: 0.1,
            screening_pad: 3,
            min_relaxation: 1e-3,
            infeasible_relaxation: 0.0625,
            infeasible_iterations: 5,
        }
    }
}

impl SqpSettings {
    /// Checks every field: iteration limits ≥ 1; tolerances, steps, shifts, augmentations,
    /// penalties, `screening_margin` and relaxations finite and > 0 (`exact_curvature_below`
    /// any number but NaN); `regularization_initial ≤ regularization_max`,
    /// `augmentation_initial ≤ augmentation_max`, `initial_penalty ≤ max_penalty`,
    /// `qp_tolerance ≤ qp_tolerance_loose`; growth factors > 1; `eigenvalue_floor`, `armijo`,
    /// `backtracking` in (0, 1); `min_step`, `min_relaxation` and `infeasible_relaxation` ≤ 1.
    /// Returns `(field, reason)` on failure.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let fail = |f: &str, r: String| Err((f.to_string(), r));
        for (f, n) in [
            ("max_iterations", self.max_iterations),
            ("qp_max_iterations", self.qp_max_iterations as usize),
            ("infeasible_iterations", self.infeasible_iterations),
        ] {
            if n == 0 {
                return fail(f, "at least 1".into());
            }
        }
        if self.exact_curvature_below.is_nan() {
            return fail("exact_curvature_below", "NaN".into());
        }
        for (f, v) in [
            ("stationarity_tolerance", self.stationarity_tolerance),
            ("feasibility_tolerance", self.feasibility_tolerance),
            ("complementarity_tolerance", self.complementarity_tolerance),
            ("finite_difference_step", self.finite_difference_step),
            ("exact_regularization_max", self.exact_regularization_max),
            ("regularization_initial", self.regularization_initial),
            ("regularization_max", self.regularization_max),
            ("augmentation_initial", self.augmentation_initial),
            ("augmentation_max", self.augmentation_max),
            ("initial_penalty", self.initial_penalty),
            ("max_penalty", self.max_penalty),
            ("min_step", self.min_step),
            ("qp_tolerance", self.qp_tolerance),
            ("qp_tolerance_loose", self.qp_tolerance_loose),
            ("screening_margin", self.screening_margin),
            ("min_relaxation", self.min_relaxation),
            ("infeasible_relaxation", self.infeasible_relaxation),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return fail(f, format!("{v} must be finite and > 0"));
            }
        }
        for (f, v) in [
            ("regularization_factor", self.regularization_factor),
            ("augmentation_factor", self.augmentation_factor),
        ] {
            if !(v.is_finite() && v > 1.0) {
                return fail(f, format!("{v} must be a finite factor > 1"));
            }
        }
        for (f, v) in [
            ("eigenvalue_floor", self.eigenvalue_floor),
            ("armijo", self.armijo),
            ("backtracking", self.backtracking),
        ] {
            if !(v > 0.0 && v < 1.0) {
                return fail(f, format!("{v} must lie strictly between 0 and 1"));
            }
        }
        for (f, v) in [
            ("min_step", self.min_step),
            ("min_relaxation", self.min_relaxation),
            ("infeasible_relaxation", self.infeasible_relaxation),
        ] {
            if v > 1.0 {
                return fail(f, format!("{v} must be at most 1"));
            }
        }
        for (f, lo, hi, other) in [
            (
                "regularization_initial",
                self.regularization_initial,
                self.regularization_max,
                "regularization_max",
            ),
            (
                "augmentation_initial",
                self.augmentation_initial,
                self.augmentation_max,
                "augmentation_max",
            ),
            (
                "initial_penalty",
                self.initial_penalty,
                self.max_penalty,
                "max_penalty",
            ),
            (
                "qp_tolerance",
                self.qp_tolerance,
                self.qp_tolerance_loose,
                "qp_tolerance_loose",
            ),
        ] {
            if lo > hi {
                return fail(f, format!("{lo} exceeds {other} = {hi}"));
            }
        }
        Ok(())
    }
}

/// SQP solver of [`OcpProblem`]s whose QP subproblems Clarabel solves (see the module doc for
/// the QP, the merit function and the stopping test).
#[derive(Clone, Debug, Default)]
pub struct SqpSolver {
    /// Its settings.
    pub settings: SqpSettings,
}

impl SqpSolver {
    /// A solver with the given settings.
    pub fn new(settings: SqpSettings) -> Self {
        Self { settings }
    }
}

impl OcpSolver for SqpSolver {
    fn name(&self) -> &str {
        "sqp"
    }

    /// Solves `problem` from `warm_start` (its `x_0` is replaced by the problem's; a warm start
    /// of the wrong shape or with non-finite entries is replaced by the default initial guess),
    /// projected onto the bounds.
    fn solve(
        &self,
        problem: &OcpProblem,
        warm_start: Option<&Trajectory>,
        observer: &mut dyn FnMut(&IterationReport),
    ) -> OcpSolution {
        self.solve_with(problem, warm_start, observer, &mut None)
    }

    /// A copy with [`SqpSettings::stationarity_tolerance`] = `max(own, tolerance)`.
    fn with_stationarity_tolerance_at_least(
        &self,
        tolerance: f64,
    ) -> Option<Box<dyn OcpSolver + '_>> {
        let mut settings = self.settings.clone();
        settings.stationarity_tolerance = settings.stationarity_tolerance.max(tolerance);
        Some(Box::new(SqpSolver::new(settings)))
    }

    // No `with_max_iterations_at_most`: with gradient IRL's trial cap of 50 iterations the
    // SQP fits of `bench_study` (4 fits) went from 0.87° to 1.26° held out, so SQP's trials
    // keep its own limit (the trait's default).
}

impl SqpSolver {
    /// [`OcpSolver::solve`] with a wall-time profile of the solve by phase (knot derivatives,
    /// Hessian blocks, Riccati convexification, QP set-up and Clarabel's solve, line search;
    /// see [`SolveProfile`]). The solution is the same as `solve`'s.
    pub fn solve_profiled(
        &self,
        problem: &OcpProblem,
        warm_start: Option<&Trajectory>,
    ) -> (OcpSolution, SolveProfile) {
        let start = std::time::Instant::now();
        let mut profile = Some(SolveProfile::default());
        let solution = self.solve_with(problem, warm_start, &mut |_| {}, &mut profile);
        let mut profile = profile.unwrap_or_default();
        profile.total = start.elapsed();
        profile.iterations = solution.iterations;
        (solution, profile)
    }

    /// The solve, adding its phases to `profile` if one is given.
    fn solve_with(
        &self,
        problem: &OcpProblem,
        warm_start: Option<&Trajectory>,
        observer: &mut dyn FnMut(&IterationReport),
        profile: &mut Option<SolveProfile>,
    ) -> OcpSolution {
        let mut run = Run::new(problem, &self.settings, warm_start);
        run.set_profiling(profile.is_some());
        let status = run.iterate(observer);
        let first = run.finish(status, profile);
        let s = &self.settings;
        if first.status == SolveStatus::Converged
            || s.merit_multiplier_search
            || !s.retry_with_multiplier_search
            || first.iterations >= s.max_iterations
        {
            return first;
        }
        // a second attempt with the other merit and the remaining iterations, numbered after
        // the first's
        let settings = SqpSettings {
            merit_multiplier_search: true,
            max_iterations: s.max_iterations - first.iterations,
            ..s.clone()
        };
        let mut run = Run::new(problem, &settings, warm_start);
        run.set_profiling(profile.is_some());
        run.iteration_offset = first.iterations;
        let status = run.iterate(observer);
        let mut second = run.finish(status, profile);
        second.iterations += first.iterations;
        if second.status == SolveStatus::Converged {
            second
        } else {
            OcpSolution {
                iterations: second.iterations,
                ..first
            }
        }
    }
}

/// The state of one solve: iterate, multipliers, derivatives and buffers.
struct Run<'a> {
    problem: &'a OcpProblem,
    settings: &'a SqpSettings,
    ws: ProblemWorkspace,
    nx: usize,
    nu: usize,
    horizon: usize,
    xs: Vec<DVector<f64>>,
    us: Vec<DVector<f64>>,
    /// λ_{k+1} at index k.
    lam: Vec<DVector<f64>>,
    mu: Vec<f64>,
    /// ν of x_{k+1} at index k.
    nu_x: Vec<DVector<f64>>,
    nu_u: Vec<DVector<f64>>,
    kds: Vec<KnotDerivatives>,
    cost: f64,
    /// `F(x_k, u_k) − x_{k+1}` at index k.
    gaps: Vec<DVector<f64>>,
    c_term: Vec<f64>,
    c_jac: DMatrix<f64>,
    xl: DVector<f64>,
    xu: DVector<f64>,
    ul: DVector<f64>,
    uu: DVector<f64>,
    qp: QpSubproblem,
    curvature: Curvature,
    riccati: Riccati,
    h_run: DMatrix<f64>,
    h_term: DMatrix<f64>,
    /// Exact or Gauss–Newton Hessian blocks of the running knots ((x, u) order).
    h_blocks: Vec<DMatrix<f64>>,
    /// Levenberg shift δ to try first at the next iteration, and the one used last.
    delta: f64,
    delta_used: f64,
    /// Augmentation ρ to try first at the next iteration, and the one used last.
    rho_a_start: f64,
    rho_a_used: f64,
    /// Cost gradient over the QP variables.
    grad: Vec<f64>,
    /// Linear term of the Riccati transformation per unit relaxation σ.
    q_corr: Vec<f64>,
    q_block: Vec<f64>,
    // trial point
    xs_t: Vec<DVector<f64>>,
    us_t: Vec<DVector<f64>>,
    next: Vec<f64>,
    c_t: Vec<f64>,
    // multiplier steps (y⁺ − y) and new bound multipliers
    dlam: Vec<DVector<f64>>,
    dmu: Vec<f64>,
    nu_x_new: Vec<DVector<f64>>,
    nu_u_new: Vec<DVector<f64>>,
    /// The QP step d.
    dir: Vec<f64>,
    /// Bound candidates active at the last QP solution (the augmented bounds), and a buffer.
    active: Vec<usize>,
    binding: Vec<usize>,
    /// Bounds to augment exist (`active`, exact Hessian), and the QP's Hessian carries their
    /// augmentation.
    bounds_available: bool,
    bounds_augmented: bool,
    /// Per QP variable: number of active bounds on it, and `−Σ a·m` of their rows `a·d ≤ m`.
    aug_diag: Vec<f64>,
    aug_lin: Vec<f64>,
    /// Linear term of the bound augmentation (`ρ_a · aug_lin`).
    q_aug: Vec<f64>,
    rho: f64,
    iterations: usize,
    /// Added to the iteration numbers reported to the observer.
    iteration_offset: usize,
    /// Wall time per phase, when asked for.
    prof: Profiler,
}

/// Merit parts at a point: cost J, `yᵀc` and `‖c‖₂²`.
#[derive(Clone, Copy, Debug)]
struct MeritParts {
    cost: f64,
    lin: f64,
    sq: f64,
}

impl MeritParts {
    fn value(&self, rho: f64) -> f64 {
        self.cost + self.lin + 0.5 * rho * self.sq
    }
}

impl<'a> Run<'a> {
    fn new(problem: &'a OcpProblem, settings: &'a SqpSettings, warm: Option<&Trajectory>) -> Self {
        let (nx, nu, horizon) = (problem.nx(), problem.nu(), problem.horizon);
        let m = problem.n_terminal();
        let shape_ok = |t: &Trajectory| {
            t.xs.len() == horizon + 1
                && t.us.len() == horizon
                && t.xs
                    .iter()
                    .all(|x| x.len() == nx && x.iter().all(|v| v.is_finite()))
                && t.us
                    .iter()
                    .all(|u| u.len() == nu && u.iter().all(|v| v.is_finite()))
        };
        let mut start = match warm {
            Some(t) if shape_ok(t) => t.clone(),
            _ => problem.initial_guess(),
        };
        start.xs[0] = DVector::from_vec(problem.initial_state());
        let (xl, xu) = problem.state_bounds();
        let (ul, uu) = problem.control_bounds();
        for x in start.xs.iter_mut().skip(1) {
            for i in 0..nx {
                x[i] = x[i].clamp(xl[i], xu[i]);
            }
        }
        for u in start.us.iter_mut() {
            for i in 0..nu {
                u[i] = u[i].clamp(ul[i], uu[i]);
            }
        }
        let zx = DVector::zeros(nx);
        let zu = DVector::zeros(nu);
        let qp = QpSubproblem::new(
            problem,
            settings.qp_tolerance,
            settings.qp_max_iterations,
            settings.qp_iterative_refinement,
            settings.bound_screening,
        );
        let n_var = horizon * (nx + nu);
        Self {
            problem,
            settings,
            ws: problem.create_workspace(),
            nx,
            nu,
            horizon,
            xs_t: start.xs.clone(),
            us_t: start.us.clone(),
            xs: start.xs,
            us: start.us,
            lam: vec![zx.clone(); horizon],
            mu: vec![0.0; m],
            nu_x: vec![zx.clone(); horizon],
            nu_u: vec![zu.clone(); horizon],
            kds: (0..horizon)
                .map(|_| KnotDerivatives::new(problem))
                .collect(),
            cost: f64::NAN,
            gaps: vec![zx.clone(); horizon],
            c_term: vec![0.0; m],
            c_jac: DMatrix::zeros(m, nx),
            xl,
            xu,
            ul,
            uu,
            qp,
            curvature: Curvature::new(
                problem,
                CurvatureScheme {
                    central: false,
                    start_state: false,
                    previous_torque: false,
                },
            ),
            riccati: Riccati::new(nx, nu, horizon),
            h_run: DMatrix::zeros(nx + nu, nx + nu),
            h_term: DMatrix::zeros(nx, nx),
            h_blocks: vec![DMatrix::zeros(nx + nu, nx + nu); horizon],
            delta: 0.0,
            delta_used: 0.0,
            rho_a_start: 0.0,
            rho_a_used: 0.0,
            grad: vec![0.0; n_var],
            q_corr: vec![0.0; n_var],
            q_block: vec![0.0; nx + nu],
            next: vec![0.0; nx],
            c_t: vec![0.0; m],
            dlam: vec![zx.clone(); horizon],
            dmu: vec![0.0; m],
            nu_x_new: vec![zx; horizon],
            nu_u_new: vec![zu; horizon],
            dir: vec![0.0; n_var],
            active: Vec::new(),
            binding: Vec::new(),
            bounds_available: false,
            bounds_augmented: false,
            aug_diag: vec![0.0; n_var],
            aug_lin: vec![0.0; n_var],
            q_aug: vec![0.0; n_var],
            rho: settings.initial_penalty,
            iterations: 0,
            iteration_offset: 0,
            prof: Profiler::default(),
        }
    }

    /// Collect the wall time per phase (this run's and its QP's).
    fn set_profiling(&mut self, on: bool) {
        self.prof = Profiler::new(on);
        self.qp.prof = Profiler::new(on);
    }

    /// Derivatives, cost, gaps and terminal constraint at the current iterate; `false` on a
    /// dynamics error or a non-finite value.
    fn evaluate(&mut self) -> bool {
        let t0 = self.prof.start();
        let ok = self.evaluate_inner();
        self.prof.stop("knot derivatives, gaps, terminal", t0);
        ok
    }

    fn evaluate_inner(&mut self) -> bool {
        let mut cost = 0.0;
        for k in 0..self.horizon {
            let kd = &mut self.kds[k];
            let (x, u) = (self.xs[k].as_slice(), self.us[k].as_slice());
            if self.problem.calc_diff(&mut self.ws, k, x, u, kd).is_err() {
                return false;
            }
            cost += kd.cost;
            for i in 0..self.nx {
                self.gaps[k][i] = kd.x_next[i] - self.xs[k + 1][i];
            }
        }
        self.cost = cost;
        self.problem.terminal_constraint(
            &mut self.ws,
            self.xs[self.horizon].as_slice(),
            &mut self.c_term,
            Some(&mut self.c_jac),
        );
        let finite = |m: &DMatrix<f64>| m.iter().all(|v| v.is_finite());
        cost.is_finite()
            && self.c_term.iter().all(|v| v.is_finite())
            && finite(&self.c_jac)
            && self.kds.iter().zip(&self.gaps).all(|(kd, g)| {
                kd.lx
                    .iter()
                    .chain(kd.lu.iter())
                    .chain(g.iter())
                    .all(|v| v.is_finite())
                    && finite(&kd.fx)
                    && finite(&kd.fu)
                    && finite(&kd.lxx)
                    && finite(&kd.luu)
                    && finite(&kd.lux)
            })
    }

    /// KKT residual (the formulas of [`OcpProblem::kkt_residual`]) and complementarity at the
    /// current iterate and multipliers, from the stored derivatives.
    fn kkt(&self) -> (KktResidual, f64) {
        let (nx, nu, t) = (self.nx, self.nu, self.horizon);
        let mut stat: f64 = 0.0;
        let mut gaps: f64 = 0.0;
        let mut viol: f64 = 0.0;
        let mut compl: f64 = 0.0;
        let mut compl_of = |nu: f64, w: f64, lo: f64, hi: f64| {
            if nu != 0.0 {
                let margin = if nu > 0.0 { hi - w } else { w - lo };
                let c = if margin.is_finite() {
                    nu.abs() * margin.abs()
                } else {
                    nu.abs()
                };
                compl = compl.max(c);
            }
        };
        for k in 0..t {
            let kd = &self.kds[k];
            let lam = &self.lam[k];
            for j in 0..nu {
                let g = kd.lu[j] + kd.fu.column(j).dot(lam) + self.nu_u[k][j];
                stat = stat.max(g.abs());
                let u = self.us[k][j];
                viol = viol.max(self.ul[j] - u).max(u - self.uu[j]);
                compl_of(self.nu_u[k][j], u, self.ul[j], self.uu[j]);
            }
            if k > 0 {
                for j in 0..nx {
                    let g = kd.lx[j] + kd.fx.column(j).dot(lam) - self.lam[k - 1][j]
                        + self.nu_x[k - 1][j];
                    stat = stat.max(g.abs());
                }
            }
            gaps = gaps.max(self.gaps[k].amax());
            for i in 0..nx {
                let x = self.xs[k + 1][i];
                viol = viol.max(self.xl[i] - x).max(x - self.xu[i]);
                compl_of(self.nu_x[k][i], x, self.xl[i], self.xu[i]);
            }
        }
        for j in 0..nx {
            let cj: f64 = (0..self.mu.len())
                .map(|r| self.c_jac[(r, j)] * self.mu[r])
                .sum();
            let g = cj - self.lam[t - 1][j] + self.nu_x[t - 1][j];
            stat = stat.max(g.abs());
        }
        for c in &self.c_term {
            viol = viol.max(c.abs());
        }
        let kkt = KktResidual {
            stationarity: stat,
            dynamics: gaps,
            constraints: viol.max(0.0),
        };
        (kkt, compl)
    }

    fn converged(&self, kkt: &KktResidual, compl: f64) -> bool {
        let s = self.settings;
        // the cost gradient's scale: max(1, ‖∇J‖∞)
        let scale = self
            .kds
            .iter()
            .map(|kd| kd.lx.amax().max(kd.lu.amax()))
            .fold(1.0, f64::max);
        kkt.stationarity <= s.stationarity_tolerance * scale
            && kkt.dynamics <= s.feasibility_tolerance
            && kkt.constraints <= s.feasibility_tolerance
            && compl <= s.complementarity_tolerance
    }

    /// Largest dynamics gap or terminal violation.
    fn infeasibility(&self) -> f64 {
        let c = self.c_term.iter().fold(0.0, |a: f64, c| a.max(c.abs()));
        self.gaps.iter().fold(c, |a, g| a.max(g.amax()))
    }

    /// Fills the QP at the current iterate (relaxation σ = 1): Hessian blocks (exact or
    /// Gauss–Newton) convexified by the Riccati recursion, linearised constraints, bounds.
    fn assemble(&mut self, exact: bool) -> bool {
        let t0 = self.prof.start();
        let (nx, nu, t) = (self.nx, self.nu, self.horizon);
        let off = self.qp.offsets();
        let step = self.settings.finite_difference_step;
        for k in 0..t {
            let kd = &self.kds[k];
            self.qp
                .set_dynamics(k, &kd.fx, &kd.fu, self.gaps[k].as_slice());
            let uo = off.u(k);
            self.grad[uo..uo + nu].copy_from_slice(kd.lu.as_slice());
            if k > 0 {
                let xo = off.x(k);
                self.grad[xo..xo + nx].copy_from_slice(kd.lx.as_slice());
            }
        }
        let xo = off.x(t);
        self.grad[xo..xo + nx].fill(0.0);
        self.qp.set_terminal(&self.c_term, &self.c_jac);
        self.qp
            .set_iterate(&self.xs, &self.us, self.settings.screening_margin);
        self.build_augmentation(exact);
        self.prof.stop("QP linearisation (dynamics, gradient)", t0);
        let t0 = self.prof.start();
        // Hessian blocks: exact (finite differences) or Gauss–Newton
        if exact {
            self.curvature.terminal(
                self.problem,
                &mut self.ws,
                self.xs[t].as_slice(),
                &self.mu,
                &mut self.h_term,
            );
            for k in 0..t {
                let r = self.curvature.running(
                    self.problem,
                    &mut self.ws,
                    k,
                    self.xs[k].as_slice(),
                    self.us[k].as_slice(),
                    &self.lam[k],
                    &self.kds[k],
                    step,
                    &mut self.h_blocks[k],
                );
                if r.is_err() {
                    return false;
                }
            }
        } else {
            self.h_term.fill(0.0);
            for k in 0..t {
                hessian::gauss_newton_block(&self.kds[k], &mut self.h_blocks[k]);
            }
        }
        let finite = |m: &DMatrix<f64>| m.iter().all(|v| v.is_finite());
        let finite = finite(&self.h_term) && self.h_blocks.iter().all(finite);
        self.prof.stop(
            if exact {
                "Hessian blocks (exact)"
            } else {
                "Hessian blocks (Gauss-Newton)"
            },
            t0,
        );
        if !finite {
            return false;
        }
        let t0 = self.prof.start();
        let ok = self.convexify_search(exact);
        self.prof.stop("Riccati convexification", t0);
        ok
    }

    /// Convexification: the Riccati recursion on `H + δI` with the augmentation ρ (terminal
    /// `ρCᵀC` and the bounds active at the last QP solution), ρ then δ raised from their start
    /// values until every `Q_uu` is positive definite; `false` if δ would exceed its limit
    /// (`exact_regularization_max` for the exact Hessian, `regularization_max` otherwise).
    fn convexify_search(&mut self, exact: bool) -> bool {
        let st = self.settings;
        let limit = if exact {
            st.exact_regularization_max
        } else {
            st.regularization_max
        };
        let mut delta = self.delta;
        loop {
            // the terminal augmentation alone first, then with the active bounds
            for with_bounds in [false, true] {
                if with_bounds && !self.bounds_available {
                    continue;
                }
                self.bounds_augmented = with_bounds;
                let mut rho = self.rho_a_start;
                loop {
                    if self.convexify(delta, rho) {
                        self.delta_used = delta;
                        self.rho_a_used = rho;
                        self.bounds_augmented &= rho > 0.0;
                        return true;
                    }
                    if rho >= st.augmentation_max {
                        break;
                    }
                    rho = if rho == 0.0 {
                        st.augmentation_initial
                    } else {
                        (rho * st.augmentation_factor).min(st.augmentation_max)
                    };
                }
            }
            delta = if delta == 0.0 {
                st.regularization_initial
            } else {
                delta * st.regularization_factor
            };
            if delta > limit {
                return false;
            }
        }
    }

    /// Start values of δ and ρ for the next iteration: the last ones divided by their factors
    /// (0 below the initial values).
    fn relax_convexification(&mut self) {
        let st = self.settings;
        let shrink = |v: f64, factor: f64, initial: f64| {
            if v / factor < initial {
                0.0
            } else {
                v / factor
            }
        };
        self.delta = shrink(
            self.delta_used,
            st.regularization_factor,
            st.regularization_initial,
        );
        self.rho_a_start = shrink(
            self.rho_a_used,
            st.augmentation_factor,
            st.augmentation_initial,
        );
    }

    /// Per QP variable, the augmentation `½(a·d − m)²` of the bounds in `active` (rows
    /// `a·d ≤ m`): its count in `aug_diag` and `−Σ a·m` in `aug_lin`; none unless `on`.
    fn build_augmentation(&mut self, on: bool) {
        self.aug_diag.fill(0.0);
        self.aug_lin.fill(0.0);
        self.bounds_available = on && !self.active.is_empty();
        self.bounds_augmented = false;
        if !self.bounds_available {
            return;
        }
        for &c in &self.active {
            let b = self.qp.candidates[c];
            let a = if b.upper { 1.0 } else { -1.0 };
            self.aug_diag[b.col] += 1.0;
            self.aug_lin[b.col] -= a * self.qp.margin(c);
        }
    }

    /// Drops from the augmented bounds those not binding at the last QP solution; `true` if
    /// none was dropped (the augmentation was exact).
    fn drop_unbound_augmentation(&mut self) -> bool {
        self.qp.active_set(&mut self.binding);
        let before = self.active.len();
        let binding = &self.binding;
        self.active.retain(|c| binding.contains(c));
        self.active.len() == before
    }

    /// Backward Riccati recursion on the blocks `H_k + δI` (module `riccati`): writes the
    /// convexified blocks into P and the linear correction into `q_corr`; `false` if some
    /// `Q_uu` is not positive definite.
    fn convexify(&mut self, delta: f64, rho_a: f64) -> bool {
        let (nx, nu, t) = (self.nx, self.nu, self.horizon);
        let s = nx + nu;
        let off = self.qp.offsets();
        let m = self.c_term.len();
        self.q_corr.fill(0.0);
        // the bound augmentation only when switched on
        let rho_b = if self.bounds_augmented { rho_a } else { 0.0 };
        for (q, l) in self.q_aug.iter_mut().zip(&self.aug_lin) {
            *q = rho_b * l;
        }
        {
            let st = &mut self.riccati.s[t];
            st.copy_from(&self.h_term);
            for j in 0..nx {
                st[(j, j)] += delta + rho_b * self.aug_diag[off.x(t) + j];
                for i in 0..nx {
                    st[(i, j)] += rho_a
                        * (0..m)
                            .map(|r| self.c_jac[(r, i)] * self.c_jac[(r, j)])
                            .sum::<f64>();
                }
                self.q_corr[off.x(t) + j] = rho_a
                    * (0..m)
                        .map(|r| self.c_jac[(r, j)] * self.c_term[r])
                        .sum::<f64>();
            }
        }
        self.riccati.modified = 0;
        for k in (0..t).rev() {
            self.h_run.copy_from(&self.h_blocks[k]);
            // block variables: (x_k, u_k) from x_k's offset, or u_0 at 0 (x_0 fixed)
            let (start, j0) = if k == 0 { (0, nx) } else { (off.x(k), 0) };
            for i in 0..s {
                self.h_run[(i, i)] += delta;
                if i >= j0 {
                    self.h_run[(i, i)] += rho_b * self.aug_diag[start + i - j0];
                }
            }
            self.q_block.fill(0.0);
            let kd = &self.kds[k];
            self.riccati.step(
                k,
                &mut self.h_run,
                &kd.fx,
                &kd.fu,
                self.gaps[k].as_slice(),
                &mut self.q_block,
                self.settings.eigenvalue_floor,
            );
            if self.riccati.modified > 0 || !self.h_run.iter().all(|v| v.is_finite()) {
                return false;
            }
            self.qp.set_running_hessian(k, &self.h_run);
            if k == 0 {
                self.q_corr[..nu].copy_from_slice(&self.q_block[nx..]);
            } else {
                let xo = off.x(k);
                self.q_corr[xo..xo + s].copy_from_slice(&self.q_block);
            }
        }
        // the terminal block becomes H_T + δI + ρ_c CᵀC − S_T = 0
        self.qp.clear_terminal_hessian();
        true
    }

    /// Scales the constant terms of the linearised equalities by σ (and the matching linear
    /// term of the Riccati transformation).
    fn set_relaxation(&mut self, sigma: f64) {
        for (i, q) in self.qp.q.iter_mut().enumerate() {
            *q = self.grad[i] + sigma * self.q_corr[i] + self.q_aug[i];
        }
        self.qp.set_relaxation(sigma);
    }

    /// Solves the QP, relaxing the equalities (σ = `first`, then halved) while it is
    /// infeasible; returns σ, or `Err(status)`.
    fn solve_qp(&mut self, first: f64) -> Result<f64, SolveStatus> {
        let mut sigma = first;
        self.set_relaxation(sigma);
        loop {
            match self.qp.solve() {
                QpOutcome::Solved => {
                    // a left-out bound crossed by the step joins the working set: solve again
                    self.dir.copy_from_slice(self.qp.solution().0);
                    let (fraction, pad) =
                        (self.settings.screening_margin, self.settings.screening_pad);
                    if !self.qp.add_crossed(&self.dir, fraction, pad) {
                        return Ok(sigma);
                    }
                }
                QpOutcome::Failed => return Err(SolveStatus::NumericalFailure),
                QpOutcome::Infeasible => {
                    sigma *= 0.5;
                    if sigma < self.settings.min_relaxation {
                        return Err(SolveStatus::Infeasible);
                    }
                    self.set_relaxation(sigma);
                }
            }
        }
    }

    /// Merit parts at the trial point (`xs_t`, `us_t`) with multipliers `y + α (y⁺ − y)`;
    /// `None` if the dynamics fail or a value is not finite.
    fn trial_merit(&mut self, alpha: f64) -> Option<MeritParts> {
        let (nx, t) = (self.nx, self.horizon);
        let mut cost = 0.0;
        let mut lin = 0.0;
        let mut sq = 0.0;
        for k in 0..t {
            let (x, u) = (self.xs_t[k].as_slice(), self.us_t[k].as_slice());
            cost += self
                .problem
                .calc(&mut self.ws, k, x, u, &mut self.next)
                .ok()?;
            for i in 0..nx {
                let g = self.next[i] - self.xs_t[k + 1][i];
                lin += (self.lam[k][i] + alpha * self.dlam[k][i]) * g;
                sq += g * g;
            }
        }
        self.problem.terminal_constraint(
            &mut self.ws,
            self.xs_t[t].as_slice(),
            &mut self.c_t,
            None,
        );
        for (r, c) in self.c_t.iter().enumerate() {
            lin += (self.mu[r] + alpha * self.dmu[r]) * c;
            sq += c * c;
        }
        let parts = MeritParts { cost, lin, sq };
        (cost.is_finite() && lin.is_finite() && sq.is_finite()).then_some(parts)
    }

    /// Merit parts at the current iterate.
    fn current_merit(&self) -> MeritParts {
        let mut lin = 0.0;
        let mut sq = 0.0;
        for (lam, g) in self.lam.iter().zip(&self.gaps) {
            lin += lam.dot(g);
            sq += g.norm_squared();
        }
        for (mu, c) in self.mu.iter().zip(&self.c_term) {
            lin += mu * c;
            sq += c * c;
        }
        MeritParts {
            cost: self.cost,
            lin,
            sq,
        }
    }

    /// Reads the QP solution: step d into `dir`, multiplier steps, new bound multipliers;
    /// returns `(∇Jᵀd, dᵀP d, (y⁺ − y)ᵀc)`.
    fn read_solution(&mut self) -> (f64, f64, f64) {
        let (nx, t) = (self.nx, self.horizon);
        let off = self.qp.offsets();
        let n_eq = self.qp.n_eq;
        let (d, z) = self.qp.solution();
        self.dir.copy_from_slice(d);
        let g_d: f64 = self.grad.iter().zip(d).map(|(g, d)| g * d).sum();
        let d_p_d = quad_form_upper(&self.qp.p, d);
        let mut dy_c = 0.0;
        for k in 0..t {
            // λ_{k+1} = z_k + S_{k+1} dx_{k+1}
            let xo = off.x(k + 1);
            let sk = &self.riccati.s[k + 1];
            for i in 0..nx {
                let mut y_new = z[k * nx + i];
                for j in 0..nx {
                    y_new += sk[(i, j)] * d[xo + j];
                }
                self.dlam[k][i] = y_new - self.lam[k][i];
                dy_c += self.dlam[k][i] * self.gaps[k][i];
            }
        }
        for r in 0..self.mu.len() {
            self.dmu[r] = z[t * nx + r] - self.mu[r];
            dy_c += self.dmu[r] * self.c_term[r];
        }
        for v in self.nu_x_new.iter_mut().chain(self.nu_u_new.iter_mut()) {
            v.fill(0.0);
        }
        for (r, &c) in self.qp.rows.iter().enumerate() {
            let b = &self.qp.candidates[c];
            let zr = if b.upper { z[n_eq + r] } else { -z[n_eq + r] };
            if b.state {
                self.nu_x_new[b.knot - 1][b.index] += zr;
            } else {
                self.nu_u_new[b.knot][b.index] += zr;
            }
        }
        // the augmentation ½ρ(a·d − m)² of a bound acts as the multiplier a·ρ(a·d − m)
        // (zero where the bound is binding)
        let rho = self.rho_a_used;
        if rho > 0.0 && self.bounds_augmented {
            for &c in &self.active {
                let b = &self.qp.candidates[c];
                let a = if b.upper { 1.0 } else { -1.0 };
                let force = a * rho * (a * d[b.col] - self.qp.margin(c));
                if b.state {
                    self.nu_x_new[b.knot - 1][b.index] += force;
                } else {
                    self.nu_u_new[b.knot][b.index] += force;
                }
            }
        }
        (g_d, d_p_d, dy_c)
    }

    /// Writes `w + α d` (projected onto the bounds) into the trial buffers.
    fn set_trial(&mut self, alpha: f64) {
        let off = self.qp.offsets();
        let d = &self.dir;
        for k in 1..=self.horizon {
            let xo = off.x(k);
            for i in 0..self.nx {
                let v = self.xs[k][i] + alpha * d[xo + i];
                self.xs_t[k][i] = v.clamp(self.xl[i], self.xu[i]);
            }
        }
        for k in 0..self.horizon {
            let uo = off.u(k);
            for i in 0..self.nu {
                let v = self.us[k][i] + alpha * d[uo + i];
                self.us_t[k][i] = v.clamp(self.ul[i], self.uu[i]);
            }
        }
    }

    /// Accepts the trial point and moves the multipliers by `alpha` towards the QP's.
    fn accept(&mut self, alpha: f64) {
        std::mem::swap(&mut self.xs, &mut self.xs_t);
        std::mem::swap(&mut self.us, &mut self.us_t);
        for k in 0..self.horizon {
            self.lam[k].axpy(alpha, &self.dlam[k], 1.0);
            let (a, b) = (&mut self.nu_x[k], &self.nu_x_new[k]);
            for i in 0..self.nx {
                a[i] += alpha * (b[i] - a[i]);
            }
            let (a, b) = (&mut self.nu_u[k], &self.nu_u_new[k]);
            for i in 0..self.nu {
                a[i] += alpha * (b[i] - a[i]);
            }
        }
        for r in 0..self.mu.len() {
            self.mu[r] += alpha * self.dmu[r];
        }
    }

    /// Line search from the current iterate along the QP step (relaxation σ, `∇Jᵀd = g_d`,
    /// `dᵀPd = d_p_d`, `(y⁺ − y)ᵀc = dy_c`): raises ρ until `φ′(0) ≤ −½ dᵀPd`, then backtracks
    /// until the Armijo condition holds. Returns the step length, the trial point left in the
    /// trial buffers; `None` if no step down to `min_step` is accepted.
    fn line_search(&mut self, sigma: f64, g_d: f64, d_p_d: f64, dy_c: f64) -> Option<f64> {
        let s = self.settings;
        let search = s.merit_multiplier_search;
        let mut m0 = self.current_merit();
        // φ′(0) = ∇Jᵀd − σ yᵀc + (y⁺ − y)ᵀc − ρσ‖c‖² with y the merit's multipliers at α = 0
        // (the current ones when searching, y⁺ after a reset)
        let dy_c = if search {
            dy_c
        } else {
            m0.lin += dy_c;
            0.0
        };
        let need = g_d - sigma * m0.lin + dy_c + 0.5 * d_p_d;
        // rounding, and the interior-point step may raise the merit by up to the QP's
        // complementarity gap
        let noise =
            1e-12 * (1.0 + m0.cost.abs() + m0.lin.abs()) + 2.0 * self.qp.complementarity_gap();
        if need > noise && need > self.rho * sigma * m0.sq {
            self.rho = (2.0 * need / (sigma * m0.sq))
                .max(2.0 * self.rho)
                .min(s.max_penalty);
        }
        let dphi = (g_d - sigma * m0.lin + dy_c - self.rho * sigma * m0.sq).min(0.0);
        let phi0 = m0.value(self.rho);
        let mut alpha = 1.0;
        loop {
            self.set_trial(alpha);
            if let Some(m) = self.trial_merit(if search { alpha } else { 1.0 }) {
                if m.value(self.rho) <= phi0 + s.armijo * alpha * dphi + noise {
                    return Some(alpha);
                }
            }
            alpha *= s.backtracking;
            if alpha < s.min_step {
                return None;
            }
        }
    }

    /// Runs the iterations; returns the status.
    fn iterate(&mut self, observer: &mut dyn FnMut(&IterationReport)) -> SolveStatus {
        let s = self.settings;
        if !self.evaluate() {
            return SolveStatus::NumericalFailure;
        }
        let (kkt, compl) = self.kkt();
        if self.converged(&kkt, compl) {
            return SolveStatus::Converged;
        }
        // no multipliers yet: the first QP's accuracy follows the infeasibility alone
        let mut measure = kkt.dynamics.max(kkt.constraints);
        let mut measure_prev = f64::INFINITY;
        let mut qp_tol = s.qp_tolerance_loose;
        let mut exact_allowed = true;
        let mut sigma_prev: f64 = 1.0;
        let mut relaxed = 0;
        while self.iterations < s.max_iterations {
            // the QP's accuracy follows the KKT residual, and is raised when progress stalls
            qp_tol = if measure > 0.5 * measure_prev {
                (0.01 * qp_tol).min(0.01 * measure)
            } else {
                0.01 * measure
            }
            .clamp(s.qp_tolerance, s.qp_tolerance_loose);
            self.qp.set_tolerance(qp_tol);
            let exact = exact_allowed && self.infeasibility() <= s.exact_curvature_below;
            // if no small shift makes the exact Hessian convex: Gauss–Newton this time
            let mut exact = exact && self.assemble(true);
            if !exact && !self.assemble(false) {
                return SolveStatus::NumericalFailure;
            }
            // after a relaxed QP, start from 4σ (at most 1)
            let mut sigma = match self.solve_qp((4.0 * sigma_prev).min(1.0)) {
                Ok(sigma) => sigma,
                Err(status) => return status,
            };
            // the bound augmentation is exact only for bounds binding at the QP solution: drop
            // the others and solve again (a few rounds), else Gauss–Newton for this iteration
            if self.bounds_augmented && self.rho_a_used > 0.0 {
                let mut consistent = self.drop_unbound_augmentation();
                for _ in 0..s.augmentation_rounds {
                    if consistent {
                        break;
                    }
                    self.build_augmentation(true);
                    if !self.convexify_search(true) {
                        break;
                    }
                    sigma = match self.solve_qp(sigma) {
                        Ok(sigma) => sigma,
                        Err(status) => return status,
                    };
                    consistent = !self.bounds_augmented || self.drop_unbound_augmentation();
                }
                if !consistent {
                    exact = false;
                    if !self.assemble(false) {
                        return SolveStatus::NumericalFailure;
                    }
                    sigma = match self.solve_qp(sigma) {
                        Ok(sigma) => sigma,
                        Err(status) => return status,
                    };
                }
            }
            self.relax_convexification();
            sigma_prev = sigma;
            relaxed = if sigma <= s.infeasible_relaxation {
                relaxed + 1
            } else {
                0
            };
            if relaxed >= s.infeasible_iterations {
                // the linearised constraints stay inconsistent: no feasible point nearby
                return SolveStatus::Infeasible;
            }
            let t0 = self.prof.start();
            let (g_d, d_p_d, dy_c) = self.read_solution();
            self.qp.active_set(&mut self.active);
            let step = self.line_search(sigma, g_d, d_p_d, dy_c);
            self.prof.stop("line search (rollouts)", t0);
            let Some(alpha) = step else {
                return SolveStatus::NumericalFailure;
            };
            self.accept(if s.merit_multiplier_search {
                alpha
            } else {
                1.0
            });
            self.iterations += 1;
            // a strongly damped exact step: the multipliers are not yet good enough for the
            // exact curvature; Gauss–Newton until a full step
            if exact && alpha < 0.25 {
                exact_allowed = false;
            } else if !exact && alpha == 1.0 {
                exact_allowed = true;
            }
            if !self.evaluate() {
                return SolveStatus::NumericalFailure;
            }
            let t0 = self.prof.start();
            let (kkt, compl) = self.kkt();
            self.prof.stop("KKT residual", t0);
            observer(&IterationReport {
                iteration: self.iteration_offset + self.iterations,
                cost: self.cost,
                kkt,
                step: alpha,
            });
            if self.converged(&kkt, compl) {
                return SolveStatus::Converged;
            }
            measure_prev = measure;
            measure = kkt.stationarity.max(kkt.dynamics).max(kkt.constraints);
        }
        SolveStatus::MaxIterations
    }

    /// The solution at the current iterate; its KKT residual from [`OcpProblem::kkt_residual`].
    fn finish(mut self, status: SolveStatus, profile: &mut Option<SolveProfile>) -> OcpSolution {
        let t0 = self.prof.start();
        let trajectory = Trajectory {
            xs: self.xs,
            us: self.us,
        };
        let multipliers = Multipliers {
            dynamics: self.lam,
            terminal: self.mu,
            state_bounds: self.nu_x,
            control_bounds: self.nu_u,
        };
        let nan = KktResidual {
            stationarity: f64::NAN,
            dynamics: f64::NAN,
            constraints: f64::NAN,
        };
        let kkt = self
            .problem
            .kkt_residual(&mut self.ws, &trajectory, &multipliers)
            .unwrap_or(nan);
        let cost = self
            .problem
            .total_cost(&mut self.ws, &trajectory)
            .unwrap_or(f64::NAN);
        self.prof.stop("final KKT residual", t0);
        if let Some(p) = profile.as_mut() {
            for part in [self.prof.0.take(), self.qp.prof.0.take()].iter().flatten() {
                p.merge(part);
            }
        }
        OcpSolution {
            status,
            iterations: self.iterations,
            cost,
            kkt,
            trajectory,
            terminal_multipliers: multipliers.terminal,
        }
    }
}

/// `dᵀP d` for P given by its upper triangle.
fn quad_form_upper(p: &clarabel::algebra::CscMatrix<f64>, d: &[f64]) -> f64 {
    let mut acc = 0.0;
    for j in 0..p.n {
        for idx in p.colptr[j]..p.colptr[j + 1] {
            let i = p.rowval[idx];
            let v = p.nzval[idx] * d[i] * d[j];
            acc += if i == j { v } else { 2.0 * v };
        }
    }
    acc
}
