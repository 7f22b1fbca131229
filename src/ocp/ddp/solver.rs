//! One run of the augmented-Lagrangian FDDP solver: buffers, linearisation, backward and forward
//! passes, and the outer multiplier/penalty loop. See the parent module for the maths.

use super::augmented::Augmented;
use super::fixed::{
    backward_knot_dispatch, linear_rollout_dispatch, terminal_sweeps_dispatch, KnotInputs,
    KnotOutputs,
};
use super::linalg::{
    cholesky_in_place, cholesky_solve, gemm_nn, gemm_nn_block, gemm_tn, gemm_tn_block, gemv_n,
    gemv_t, neg_solve_matrix, neg_solve_vector, psd_part, symmetrize,
};
use super::secant::{add_block_correction, lagrangian_gradient, sr1_update};
use super::DdpSettings;
use crate::ocp::profile::Profiler;
use crate::ocp::{
    IterationReport, KktResidual, KnotDerivatives, Multipliers, OcpProblem, OcpSolution,
    ProblemWorkspace, SolveProfile, SolveStatus, Trajectory,
};
use nalgebra::{DMatrix, DVector};

/// An exact-Hessian iteration reuses the last computed Hessian correction while its steps
/// multiply the stationarity by at most this factor (see `Run::exact_hessians_inner`).
const HESSIAN_REUSE_CONTRACTION: f64 = 0.5;

/// The secant correction ([`super::secant`]) is learnt and used only while the stationarity is
/// at most this (times the stopping test's scale `s_d`): far from the solution the steps and
/// costates change too much between iterations for a secant pair to describe the curvature at
/// the next iterate (used from the first iteration, it doubled the iterations on the reference
/// DOCs).
const SECANT_START: f64 = 1e-2;

/// … and while the largest violation of the terminal equalities and bounds is at most this
/// (m, rad, rad/s, N·m): while the augmented Lagrangian's outer loop still moves the
/// multipliers, a secant pair mixes two subproblems (on 3 000 random problems, without this
/// test one more solve failed than without the correction).
const SECANT_FEASIBILITY: f64 = 1e-4;

/// Everything one solve needs: the problem-specific parts, the iteration state, and the
/// buffers [`Buffers`] whose sizes depend only on the dimensions (kept across solves, see
/// [`take_buffers`]).
pub(crate) struct Run<'a> {
    problem: &'a OcpProblem,
    s: &'a DdpSettings,
    ws: ProblemWorkspace,
    al: Augmented,
    nx: usize,
    nu: usize,
    nv: usize,
    horizon: usize,
    x0: DVector<f64>,
    /// The iterate (given away with the solution, so not among the kept buffers).
    xs: Vec<DVector<f64>>,
    us: Vec<DVector<f64>>,
    /// Whether the last trial filled `b.kd_try` (α = 1 is evaluated with derivatives, so that
    /// an accepted full step needs no second evaluation).
    trial_derivatives: bool,
    /// Leading block `F_x[..fx_rows, ..fx_cols]` outside which every knot's `F_x` is zero (for
    /// the augmented state, the p rows and columns): the recursion skips the zero block.
    fx_rows: usize,
    fx_cols: usize,
    /// Exact Lagrangian Hessians in use, and how many consecutive full
    /// steps contracted the stationarity by less than ½ (the Gauss–Newton stall detector).
    exact_hessian: bool,
    slow_steps: usize,
    /// Whether `b.hessian_correction` holds this solve's last computed correction, whether
    /// the next exact iteration must compute it anew, and the exact iterations since the last
    /// computation.
    correction_valid: bool,
    correction_refresh: bool,
    /// Whether the exact Hessians are still tried analytically
    /// ([`OcpProblem::lagrangian_hessian`]); false once a knot had none (a plugin feature
    /// without second derivatives, RK4), which then differences for the rest of the solve.
    analytic_hessians: bool,
    correction_uses: usize,
    /// Secant correction ([`super::secant`]): how many SR1 updates `b.secant_correction`
    /// holds since it was last reset, and whether the knot blocks include it now.
    secant_updates: usize,
    secant_applied: bool,
    /// Set for the rest of the solve once a step taken with the correction was not a full
    /// step contracting the stationarity by at least ½, or the correction made a `Q_uu`
    /// indefinite.
    secant_off: bool,
    /// μ̃ = μ + ρ_e c (given away with the solution).
    mu_tilde: Vec<f64>,
    /// The buffers of the recursion, line search and multiplier sweeps.
    b: Buffers,
    // state of the iteration
    /// Problem cost Σ l_k of the current iterate, and whether the knot derivatives (and this
    /// cost) belong to the current iterate.
    cost: f64,
    linearized: bool,
    /// Σ of the bound terms ψ_b at the current iterate.
    bound_value: f64,
    /// AL merit: cost + ψ_e + Σ ψ_b.
    merit: f64,
    /// `‖∇_{x,u}L‖∞` with the costates `λ = V_x` and the first-order multiplier estimates.
    stationarity: f64,
    /// `max |gap|`.
    max_gap: f64,
    /// Largest violation of the equalities and bounds.
    violation: f64,
    /// `max |c|` and the largest bound measure `|min(−g, ν̃)|`.
    measure_eq: f64,
    measure_bound: f64,
    reg: f64,
    /// Smooth part of the expected merit change, `α d1 + ½ α² d2` (bound terms exact).
    d1: f64,
    d2: f64,
    /// Wall time per phase, when asked for.
    prof: Profiler,
}

/// The dimensions that fix every size in [`Buffers`]: `(nx, nu, nv, T, m)` (state, control
/// and joint dimensions, horizon, number of terminal equalities).
type Dims = (usize, usize, usize, usize, usize);

fn dims_of(problem: &OcpProblem) -> Dims {
    (
        problem.nx(),
        problem.nu(),
        problem.nv(),
        problem.horizon,
        problem.n_terminal(),
    )
}

/// The buffers of one solve whose sizes depend only on [`Dims`] (≈ 50 per knot: ≈ 5 000
/// allocations for 100 knots). A solve starts from them all zero — freshly allocated, or kept
/// from an earlier solve of the same dimensions (or of another horizon, fitted to this one by
/// [`Buffers::fit_horizon`]) and zeroed ([`Buffers::zero`]) — so that a solve does not depend
/// on what ran before it.
struct Buffers {
    dims: Dims,
    /// The line search's trial trajectory.
    xs_try: Vec<DVector<f64>>,
    us_try: Vec<DVector<f64>>,
    /// Derivatives of running knot k at the current iterate.
    kd: Vec<KnotDerivatives>,
    /// … at the full-step trial.
    kd_try: Vec<KnotDerivatives>,
    /// `gaps[0] = x̄_0 − x_0`, `gaps[k+1] = F(x_k, u_k) − x_{k+1}`.
    gaps: Vec<DVector<f64>>,
    /// True AL bound gradient and Hessian diagonal at the states of knots 0…T (knot 0: zero).
    agx: Vec<DVector<f64>>,
    ahx: Vec<DVector<f64>>,
    /// True AL bound gradient and Hessian diagonal at the controls of knots 0…T−1.
    agu: Vec<DVector<f64>>,
    ahu: Vec<DVector<f64>>,
    /// The bound pieces of the LQ model (active set predicted at the end of the step).
    mgx: Vec<DVector<f64>>,
    mhx: Vec<DVector<f64>>,
    mgu: Vec<DVector<f64>>,
    mhu: Vec<DVector<f64>>,
    /// Active sides of the model pieces (bit 0 lower, bit 1 upper), states of knots 0…T and
    /// controls of knots 0…T−1.
    sides_x: Vec<Vec<u8>>,
    sides_u: Vec<Vec<u8>>,
    /// Zero steps (for the sides at the current iterate).
    zero_x: Vec<f64>,
    /// Scratch of the exact Lagrangian Hessians (and of their differences, where not analytic).
    kd_fd: KnotDerivatives,
    g0: DVector<f64>,
    g1: DVector<f64>,
    hfd: DMatrix<f64>,
    x_fd: DVector<f64>,
    u_fd: DVector<f64>,
    /// Terminal residual c, Jacobian C_x, the row Hessians ∇²c_i (nx × nx, q block filled).
    c: Vec<f64>,
    cx: DMatrix<f64>,
    chess: Vec<DMatrix<f64>>,
    /// Value-function gradient/Hessian at knots 0…T, gains of knots 0…T−1.
    vx: Vec<DVector<f64>>,
    vxx: Vec<DMatrix<f64>>,
    kff: Vec<DVector<f64>>,
    kfb: Vec<DMatrix<f64>>,
    /// Cholesky factors of the regularised `Q_uu`.
    luu: Vec<DMatrix<f64>>,
    /// `∂k_k/∂μ` (nu × m).
    kmu: Vec<DMatrix<f64>>,
    /// The step of the LQ model, δx_0…δx_T and δu_0…δu_{T−1}.
    lin_dx: Vec<DVector<f64>>,
    lin_du: Vec<DVector<f64>>,
    /// Costates λ_k, k = 0…T (λ_0 unused).
    lam: Vec<DVector<f64>>,
    /// Smooth part of the terminal model Hessian (ρ_e C_xᵀC_x + PSD curvature).
    hterm: DMatrix<f64>,
    // scratch
    vplus: DVector<f64>,
    qx: DVector<f64>,
    qu: DVector<f64>,
    qxx: DMatrix<f64>,
    qux: DMatrix<f64>,
    va: DMatrix<f64>,
    vb: DMatrix<f64>,
    vmu: DMatrix<f64>,
    vmu2: DMatrix<f64>,
    qumu: DMatrix<f64>,
    xmu: DMatrix<f64>,
    xmu2: DMatrix<f64>,
    umu: DMatrix<f64>,
    zmat: DMatrix<f64>,
    dmu: Vec<f64>,
    dx: DVector<f64>,
    du: DVector<f64>,
    tx: DVector<f64>,
    tx2: DVector<f64>,
    tu: DVector<f64>,
    next: DVector<f64>,
    ctry: Vec<f64>,
    mu_saved: Vec<f64>,
    jac_p: DMatrix<f64>,
    jac_m: DMatrix<f64>,
    xpert: DVector<f64>,
    /// Per running knot, the exact Lagrangian Hessian minus the Gauss–Newton one
    /// ((nx+nu)², order (x, u), knot k's block at `k·(nx+nu)²`, column-major) of the last
    /// computation, added to the fresh Gauss–Newton blocks of the next exact iterations while
    /// they contract the stationarity ([`HESSIAN_REUSE_CONTRACTION`]). Read only after this
    /// solve wrote it (`Run::correction_valid`), so not zeroed between solves.
    hessian_correction: Vec<f64>,
    /// Per running knot, the secant correction `C_k` ([`super::secant`]; layout as
    /// `hessian_correction`), the knot Lagrangian gradient at the iterate with its costates
    /// (`(nx+nu)` each, recorded before the line search), and scratch.
    secant_correction: Vec<f64>,
    secant_gradient: Vec<f64>,
    secant_s: Vec<f64>,
    secant_y: Vec<f64>,
    secant_r: Vec<f64>,
}

impl Buffers {
    /// Zeroed buffers for `problem`'s dimensions.
    fn new(problem: &OcpProblem) -> Self {
        let dims = dims_of(problem);
        let (nx, nu, _, t, m) = dims;
        let zx = DVector::zeros(nx);
        let zu = DVector::zeros(nu);
        let zxx = DMatrix::zeros(nx, nx);
        Self {
            dims,
            xs_try: vec![zx.clone(); t + 1],
            us_try: vec![zu.clone(); t],
            kd: (0..t).map(|_| KnotDerivatives::new(problem)).collect(),
            kd_try: (0..t).map(|_| KnotDerivatives::new(problem)).collect(),
            gaps: vec![zx.clone(); t + 1],
            agx: vec![zx.clone(); t + 1],
            ahx: vec![zx.clone(); t + 1],
            agu: vec![zu.clone(); t],
            ahu: vec![zu.clone(); t],
            mgx: vec![zx.clone(); t + 1],
            mhx: vec![zx.clone(); t + 1],
            mgu: vec![zu.clone(); t],
            mhu: vec![zu.clone(); t],
            sides_x: vec![vec![0; nx]; t + 1],
            sides_u: vec![vec![0; nu]; t],
            zero_x: vec![0.0; nx],
            kd_fd: KnotDerivatives::new(problem),
            g0: DVector::zeros(nx + nu),
            g1: DVector::zeros(nx + nu),
            hfd: DMatrix::zeros(nx + nu, nx + nu),
            x_fd: DVector::zeros(nx),
            u_fd: DVector::zeros(nu),
            c: vec![0.0; m],
            cx: DMatrix::zeros(m, nx),
            chess: vec![zxx.clone(); m],
            vx: vec![zx.clone(); t + 1],
            vxx: vec![zxx.clone(); t + 1],
            kff: vec![zu.clone(); t],
            kfb: vec![DMatrix::zeros(nu, nx); t],
            luu: vec![DMatrix::zeros(nu, nu); t],
            kmu: vec![DMatrix::zeros(nu, m); t],
            lin_dx: vec![zx.clone(); t + 1],
            lin_du: vec![zu.clone(); t],
            lam: vec![zx.clone(); t + 1],
            hterm: zxx.clone(),
            vplus: zx.clone(),
            qx: zx.clone(),
            qu: zu.clone(),
            qxx: zxx.clone(),
            qux: DMatrix::zeros(nu, nx),
            va: zxx,
            vb: DMatrix::zeros(nx, nu),
            vmu: DMatrix::zeros(nx, m),
            vmu2: DMatrix::zeros(nx, m),
            qumu: DMatrix::zeros(nu, m),
            xmu: DMatrix::zeros(nx, m),
            xmu2: DMatrix::zeros(nx, m),
            umu: DMatrix::zeros(nu, m),
            zmat: DMatrix::zeros(m, m),
            dmu: vec![0.0; m],
            dx: zx.clone(),
            du: zu.clone(),
            tx: zx.clone(),
            tx2: zx.clone(),
            tu: zu,
            next: zx.clone(),
            ctry: vec![0.0; m],
            mu_saved: vec![0.0; m],
            jac_p: DMatrix::zeros(m, nx),
            jac_m: DMatrix::zeros(m, nx),
            xpert: zx,
            hessian_correction: vec![0.0; t * (nx + nu) * (nx + nu)],
            secant_correction: vec![0.0; t * (nx + nu) * (nx + nu)],
            secant_gradient: vec![0.0; t * (nx + nu)],
            secant_s: vec![0.0; nx + nu],
            secant_y: vec![0.0; nx + nu],
            secant_r: vec![0.0; nx + nu],
        }
    }

    /// Fits a set kept for another horizon to `problem`'s: every per-knot list cut or
    /// extended (new entries zero) to the length [`Buffers::new`] gives it, so that only the
    /// knots beyond the kept horizon are allocated. The other dimensions must be the same.
    fn fit_horizon(&mut self, problem: &OcpProblem) {
        let dims = dims_of(problem);
        let (nx, nu, _, t, m) = dims;
        debug_assert_eq!(
            (self.dims.0, self.dims.1, self.dims.2, self.dims.4),
            (nx, nu, dims.2, m)
        );
        if self.dims.3 == t {
            return;
        }
        let b = self;
        for v in [
            &mut b.xs_try,
            &mut b.gaps,
            &mut b.agx,
            &mut b.ahx,
            &mut b.mgx,
            &mut b.mhx,
            &mut b.vx,
            &mut b.lin_dx,
            &mut b.lam,
        ] {
            v.resize_with(t + 1, || DVector::zeros(nx));
        }
        for v in [
            &mut b.us_try,
            &mut b.agu,
            &mut b.ahu,
            &mut b.mgu,
            &mut b.mhu,
            &mut b.kff,
            &mut b.lin_du,
        ] {
            v.resize_with(t, || DVector::zeros(nu));
        }
        for v in [&mut b.kd, &mut b.kd_try] {
            v.resize_with(t, || KnotDerivatives::new(problem));
        }
        b.sides_x.resize_with(t + 1, || vec![0; nx]);
        b.sides_u.resize_with(t, || vec![0; nu]);
        b.vxx.resize_with(t + 1, || DMatrix::zeros(nx, nx));
        b.kfb.resize_with(t, || DMatrix::zeros(nu, nx));
        b.luu.resize_with(t, || DMatrix::zeros(nu, nu));
        b.kmu.resize_with(t, || DMatrix::zeros(nu, m));
        let block = (nx + nu) * (nx + nu);
        for v in [&mut b.hessian_correction, &mut b.secant_correction] {
            v.resize(t * block, 0.0);
        }
        b.secant_gradient.resize(t * (nx + nu), 0.0);
        b.dims = dims;
    }

    /// Every entry back to zero (the state of [`Buffers::new`]; the sizes are those of
    /// `self.dims` already).
    fn zero(&mut self) {
        fn vectors(v: &mut [DVector<f64>]) {
            v.iter_mut().for_each(|x| x.as_mut_slice().fill(0.0));
        }
        fn matrices(v: &mut [DMatrix<f64>]) {
            v.iter_mut().for_each(|x| x.as_mut_slice().fill(0.0));
        }
        fn knots(v: &mut [KnotDerivatives]) {
            v.iter_mut().for_each(KnotDerivatives::zero);
        }
        let b = self;
        for v in [
            &mut b.xs_try,
            &mut b.us_try,
            &mut b.gaps,
            &mut b.agx,
            &mut b.ahx,
            &mut b.agu,
            &mut b.ahu,
            &mut b.mgx,
            &mut b.mhx,
            &mut b.mgu,
            &mut b.mhu,
            &mut b.vx,
            &mut b.kff,
            &mut b.lin_dx,
            &mut b.lin_du,
            &mut b.lam,
        ] {
            vectors(v);
        }
        for v in [
            &mut b.g0,
            &mut b.g1,
            &mut b.x_fd,
            &mut b.u_fd,
            &mut b.vplus,
            &mut b.qx,
            &mut b.qu,
            &mut b.dx,
            &mut b.du,
            &mut b.tx,
            &mut b.tx2,
            &mut b.tu,
            &mut b.next,
            &mut b.xpert,
        ] {
            v.as_mut_slice().fill(0.0);
        }
        for v in [&mut b.chess, &mut b.vxx, &mut b.kfb, &mut b.luu, &mut b.kmu] {
            matrices(v);
        }
        for v in [
            &mut b.hfd,
            &mut b.cx,
            &mut b.hterm,
            &mut b.qxx,
            &mut b.qux,
            &mut b.va,
            &mut b.vb,
            &mut b.vmu,
            &mut b.vmu2,
            &mut b.qumu,
            &mut b.xmu,
            &mut b.xmu2,
            &mut b.umu,
            &mut b.zmat,
            &mut b.jac_p,
            &mut b.jac_m,
        ] {
            v.as_mut_slice().fill(0.0);
        }
        for v in [
            &mut b.zero_x,
            &mut b.c,
            &mut b.dmu,
            &mut b.ctry,
            &mut b.mu_saved,
            &mut b.secant_correction,
            &mut b.secant_gradient,
            &mut b.secant_s,
            &mut b.secant_y,
            &mut b.secant_r,
        ] {
            v.fill(0.0);
        }
        for s in b.sides_x.iter_mut().chain(b.sides_u.iter_mut()) {
            s.fill(0);
        }
        knots(&mut b.kd);
        knots(&mut b.kd_try);
        b.kd_fd.zero();
    }
}

/// Buffer sets kept per thread (the most recently returned last). Per thread, so that the
/// solves of one [`super::DdpSolver`] on rayon's workers never share a set, and outside the
/// solver, so that a solver made per solve (`solver_by_name`, `SolverChoice::solver`) reuses
/// them too and `DdpSolver { settings }` stays a plain struct.
const KEPT_PER_THREAD: usize = 4;

thread_local! {
    static KEPT: std::cell::RefCell<Vec<Buffers>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Zeroed buffers for `problem`: a set of the same [`Dims`] kept by this thread, else one
/// kept for another horizon (the same other dimensions) fitted to this one
/// ([`Buffers::fit_horizon`]: the demonstrations of a fit have as many horizons as trials, more
/// than [`KEPT_PER_THREAD`]), else new ones.
fn take_buffers(problem: &OcpProblem) -> Buffers {
    let dims = dims_of(problem);
    let same_but_horizon = |b: &Buffers| {
        let d = b.dims;
        (d.0, d.1, d.2, d.4) == (dims.0, dims.1, dims.2, dims.4)
    };
    let kept = KEPT
        .try_with(|kept| {
            let mut kept = kept.borrow_mut();
            let i = kept
                .iter()
                .rposition(|b| b.dims == dims)
                .or_else(|| kept.iter().rposition(same_but_horizon))?;
            Some(kept.remove(i))
        })
        .ok()
        .flatten();
    match kept {
        Some(mut b) => {
            b.fit_horizon(problem);
            b.zero();
            b
        }
        None => Buffers::new(problem),
    }
}

/// Keeps `b` for this thread's next solve of its dimensions (dropping the least recently
/// returned set beyond [`KEPT_PER_THREAD`]).
fn return_buffers(b: Buffers) {
    let _ = KEPT.try_with(|kept| {
        let mut kept = kept.borrow_mut();
        if kept.len() >= KEPT_PER_THREAD {
            kept.remove(0);
        }
        kept.push(b);
    });
}

/// A NaN, an infinite cost or a dynamics error while linearising.
struct Failed;

impl<'a> Run<'a> {
    pub fn new(problem: &'a OcpProblem, s: &'a DdpSettings) -> Self {
        let (nx, nu, nv, t, m) = dims_of(problem);
        let al = Augmented::new(
            t,
            m,
            problem.state_bounds(),
            problem.control_bounds(),
            s.penalty_equality,
            s.penalty_bound,
        );
        Self {
            problem,
            s,
            ws: problem.create_workspace(),
            al,
            nx,
            nu,
            nv,
            horizon: t,
            x0: DVector::from_vec(problem.initial_state()),
            // set by `set_start`
            xs: Vec::new(),
            us: Vec::new(),
            trial_derivatives: false,
            fx_rows: nx,
            fx_cols: nx,
            exact_hessian: false,
            slow_steps: 0,
            correction_valid: false,
            correction_refresh: true,
            analytic_hessians: true,
            correction_uses: 0,
            secant_updates: 0,
            secant_applied: false,
            secant_off: false,
            mu_tilde: vec![0.0; m],
            b: take_buffers(problem),
            cost: 0.0,
            linearized: false,
            bound_value: 0.0,
            merit: 0.0,
            stationarity: f64::INFINITY,
            max_gap: 0.0,
            violation: f64::INFINITY,
            measure_eq: f64::INFINITY,
            measure_bound: f64::INFINITY,
            reg: s.regularization_initial,
            d1: 0.0,
            d2: 0.0,
            prof: Profiler::default(),
        }
    }

    /// Collect a [`SolveProfile`] of this run (see [`Run::solve_profiled`]).
    pub fn profiled(mut self) -> Self {
        self.prof = Profiler::new(true);
        self
    }

    /// Sets the starting trajectory: `warm` if its controls fit (length T, nu each, finite) —
    /// with its states if they fit too (FDDP accepts gaps), else the rollout of its controls —
    /// and otherwise the problem's default initial guess. False if that rollout fails.
    fn set_start(&mut self, warm: Option<&Trajectory>) -> bool {
        let (nx, nu, t) = (self.nx, self.nu, self.horizon);
        let fits_u = |tr: &Trajectory| {
            tr.us.len() == t
                && tr
                    .us
                    .iter()
                    .all(|u| u.len() == nu && u.iter().all(|v| v.is_finite()))
        };
        let fits_x = |tr: &Trajectory| {
            tr.xs.len() == t + 1
                && tr
                    .xs
                    .iter()
                    .all(|x| x.len() == nx && x.iter().all(|v| v.is_finite()))
        };
        // the warm start's vectors are copied, the default guess's taken over
        let xs = match warm {
            Some(w) if fits_u(w) => {
                self.us = w.us.clone();
                fits_x(w).then(|| w.xs.clone())
            }
            _ => {
                let guess = self.problem.initial_guess();
                self.us = guess.us;
                fits_x_owned(guess.xs, nx, t)
            }
        };
        match xs {
            Some(xs) => {
                self.xs = xs;
                true
            }
            None => match self.problem.rollout(&mut self.ws, &self.us) {
                Ok(xs) => {
                    self.xs = xs;
                    true
                }
                Err(_) => {
                    // as returned with the failure: zero states
                    self.xs = vec![DVector::zeros(nx); t + 1];
                    false
                }
            },
        }
    }

    /// Derivatives of every knot (taken from the trial buffers if `from_trial`: the iterate is
    /// the full-step trial just evaluated with derivatives), the gaps, the terminal residual,
    /// Jacobian and curvature, and the cost at the current iterate.
    fn linearize(&mut self, from_trial: bool) -> Result<(), Failed> {
        let t0 = self.prof.start();
        let r = self.linearize_inner(from_trial);
        self.prof.stop("linearise (knot derivatives, terminal)", t0);
        r
    }

    fn linearize_inner(&mut self, from_trial: bool) -> Result<(), Failed> {
        self.linearized = false;
        let p = self.problem;
        let mut cost = 0.0;
        self.b.gaps[0].copy_from(&self.x0);
        self.b.gaps[0] -= &self.xs[0];
        if from_trial {
            std::mem::swap(&mut self.b.kd, &mut self.b.kd_try);
        }
        for k in 0..self.horizon {
            if !from_trial {
                p.calc_diff(
                    &mut self.ws,
                    k,
                    self.xs[k].as_slice(),
                    self.us[k].as_slice(),
                    &mut self.b.kd[k],
                )
                .map_err(|_| Failed)?;
            }
            cost += self.b.kd[k].cost;
            self.b.gaps[k + 1].copy_from(&self.b.kd[k].x_next);
            self.b.gaps[k + 1] -= &self.xs[k + 1];
        }
        if !cost.is_finite() {
            return Err(Failed);
        }
        self.cost = cost;
        let (mut rows, mut cols) = (0, 0);
        for kd in &self.b.kd {
            for (j, col) in kd.fx.as_slice().chunks_exact(self.nx).enumerate() {
                if let Some(last) = col.iter().rposition(|&v| v != 0.0) {
                    rows = rows.max(last + 1);
                    cols = cols.max(j + 1);
                }
            }
        }
        (self.fx_rows, self.fx_cols) = (rows, cols);
        self.max_gap = self.b.gaps.iter().fold(0.0, |m, g| m.max(g.amax()));
        if !self.max_gap.is_finite() {
            return Err(Failed);
        }
        let xt = self.xs[self.horizon].as_slice();
        p.terminal_constraint(&mut self.ws, xt, &mut self.b.c, Some(&mut self.b.cx));
        if self.s.constraint_curvature {
            // ∇²c_i by central differences (h = 1e-6 rad) of the Jacobian in the q block; c is
            // linear in v.
            let h = 1e-6;
            for j in 0..self.nv {
                self.b.xpert.copy_from(&self.xs[self.horizon]);
                self.b.xpert[j] += h;
                p.terminal_constraint(
                    &mut self.ws,
                    self.b.xpert.as_slice(),
                    &mut self.b.ctry,
                    Some(&mut self.b.jac_p),
                );
                self.b.xpert[j] -= 2.0 * h;
                p.terminal_constraint(
                    &mut self.ws,
                    self.b.xpert.as_slice(),
                    &mut self.b.ctry,
                    Some(&mut self.b.jac_m),
                );
                for (i, h_i) in self.b.chess.iter_mut().enumerate() {
                    for a in 0..self.nv {
                        h_i[(a, j)] = (self.b.jac_p[(i, a)] - self.b.jac_m[(i, a)]) / (2.0 * h);
                    }
                }
            }
            for h_i in self.b.chess.iter_mut() {
                symmetrize(h_i);
            }
        }
        if self.b.c.iter().any(|c| !c.is_finite()) {
            return Err(Failed);
        }
        self.linearized = true;
        Ok(())
    }

    /// True AL bound pieces at the current iterate, the merit, `μ̃`, the AL measures and the
    /// violation.
    fn augment(&mut self) {
        let t0 = self.prof.start();
        self.augment_inner();
        self.prof.stop("bound terms, merit", t0);
    }

    fn augment_inner(&mut self) {
        let t = self.horizon;
        let mut bounds = 0.0;
        for k in 1..=t {
            bounds += self.al.state_term(
                k,
                self.xs[k].as_slice(),
                self.b.agx[k].as_mut_slice(),
                self.b.ahx[k].as_mut_slice(),
            );
        }
        for k in 0..t {
            bounds += self.al.control_term(
                k,
                self.us[k].as_slice(),
                self.b.agu[k].as_mut_slice(),
                self.b.ahu[k].as_mut_slice(),
            );
        }
        self.bound_value = bounds;
        self.merit = self.cost + bounds + self.al.terminal_value(&self.b.c);
        self.al.terminal_estimate(&self.b.c, &mut self.mu_tilde);
        let (eq, bound) = self.al.measures(&self.xs, &self.us, &self.b.c);
        self.measure_eq = eq;
        self.measure_bound = bound;
        self.violation = self.true_violation();
    }

    /// Costates `λ_k = V_x(k)` (the value gradients of the backward pass just run with the true
    /// bound pieces) and the stationarity with them,
    /// `max_k max(‖l_u + ν̃_u + F_uᵀλ_{k+1}‖∞, ‖l_x + ν̃_x + F_xᵀλ_{k+1} − λ_k‖∞)`: the x part is
    /// `−K_kᵀQ_u`. The closed-loop value gradients are well conditioned; costates from the
    /// open-loop recursion `λ_k = l_x + F_xᵀλ_{k+1}` amplify round-off backward through unstable
    /// dynamics (an arm starting upright).
    fn value_stationarity(&mut self) {
        let t = self.horizon;
        for (l, v) in self.b.lam.iter_mut().zip(&self.b.vx) {
            l.copy_from(v);
        }
        let mut stat: f64 = 0.0;
        for k in 0..t {
            let kd = &self.b.kd[k];
            let lam_next = &self.b.lam[k + 1];
            self.b.tu.copy_from(&kd.lu);
            self.b.tu += &self.b.agu[k];
            gemv_t(
                self.b.tu.as_mut_slice(),
                1.0,
                &kd.fu,
                lam_next.as_slice(),
                1.0,
            );
            stat = stat.max(self.b.tu.amax());
            if k >= 1 {
                self.b.tx.copy_from(&kd.lx);
                self.b.tx += &self.b.agx[k];
                self.b.tx -= &self.b.lam[k];
                gemv_t(
                    &mut self.b.tx.as_mut_slice()[..self.fx_cols],
                    1.0,
                    &kd.fx,
                    &lam_next.as_slice()[..self.fx_rows],
                    1.0,
                );
                stat = stat.max(self.b.tx.amax());
            }
        }
        self.stationarity = stat;
    }

    /// Replaces the Gauss–Newton blocks of every knot by the Hessian of the knot Lagrangian
    /// `l_k + λ_{k+1}ᵀF(x, u)` (λ the costates of the previous iterate): analytic
    /// ([`OcpProblem::lagrangian_hessian`]) where the features and the dynamics have second
    /// derivatives, else by forward differences ([`Run::difference_hessian`]). Used only when
    /// the Gauss–Newton iteration stalls.
    fn exact_hessians(&mut self) -> Result<(), Failed> {
        let t0 = self.prof.start();
        let computed = !self.correction_valid || self.correction_refresh;
        let r = self.exact_hessians_inner();
        let phase = if computed {
            "exact Lagrangian Hessians (computed)"
        } else {
            "exact Lagrangian Hessians (kept correction)"
        };
        self.prof.stop(phase, t0);
        r
    }

    fn exact_hessians_inner(&mut self) -> Result<(), Failed> {
        let (nx, nu) = (self.nx, self.nu);
        let n = nx + nu;
        if self.correction_valid && !self.correction_refresh {
            let kept = self.b.hessian_correction.chunks_exact(n * n);
            for (kd, e) in self.b.kd.iter_mut().zip(kept) {
                add_block_correction(kd, e, 1.0);
            }
            return Ok(());
        }
        let p = self.problem;
        for k in 0..self.horizon {
            let lam = &self.b.lam[k + 1];
            // analytic where the features and the dynamics have exact second derivatives
            // (every built-in feature, semi-implicit Euler), else forward differences
            let analytic = self.analytic_hessians
                && p.lagrangian_hessian(
                    &mut self.ws,
                    k,
                    self.xs[k].as_slice(),
                    self.us[k].as_slice(),
                    lam.as_slice(),
                    &self.b.kd[k],
                    &mut self.b.hfd,
                )
                .map_err(|_| Failed)?;
            if !analytic {
                self.analytic_hessians = false;
                self.difference_hessian(k)?;
            }
            symmetrize(&mut self.b.hfd);
            if self.b.hfd.iter().any(|v| !v.is_finite()) {
                return Err(Failed);
            }
            let kd = &mut self.b.kd[k];
            let h = &self.b.hfd;
            let e = &mut self.b.hessian_correction[k * n * n..(k + 1) * n * n];
            for a in 0..nx {
                for b in 0..nx {
                    e[a + b * n] = h[(a, b)] - kd.lxx[(a, b)];
                    kd.lxx[(a, b)] = h[(a, b)];
                }
            }
            for a in 0..nu {
                for b in 0..nx {
                    e[nx + a + b * n] = h[(nx + a, b)] - kd.lux[(a, b)];
                    kd.lux[(a, b)] = h[(nx + a, b)];
                }
                for b in 0..nu {
                    e[nx + a + (nx + b) * n] = h[(nx + a, nx + b)] - kd.luu[(a, b)];
                    kd.luu[(a, b)] = h[(nx + a, nx + b)];
                }
            }
        }
        self.correction_valid = true;
        self.correction_refresh = false;
        self.correction_uses = 0;
        Ok(())
    }

    /// The Lagrangian Hessian of knot k into `b.hfd` (unsymmetrised) by forward differences of
    /// its gradient `(l_x + F_xᵀλ, l_u + F_uᵀλ)` in the q, v and u directions (step
    /// `1e-7 (1 + |z_j|)`, 3·nv evaluations); the p rows and columns keep the features' exact
    /// torque-change curvature from the Gauss–Newton blocks.
    fn difference_hessian(&mut self, k: usize) -> Result<(), Failed> {
        let (nx, nu, nv) = (self.nx, self.nu, self.nv);
        let p = self.problem;
        {
            let lam = &self.b.lam[k + 1];
            lagrangian_gradient(&self.b.kd[k], lam, self.b.g0.as_mut_slice());
            {
                let kd = &self.b.kd[k];
                let h = &mut self.b.hfd;
                for a in 0..nx {
                    for b in 0..nx {
                        h[(a, b)] = kd.lxx[(a, b)];
                    }
                }
                for a in 0..nu {
                    for b in 0..nx {
                        h[(nx + a, b)] = kd.lux[(a, b)];
                        h[(b, nx + a)] = kd.lux[(a, b)];
                    }
                    for b in 0..nu {
                        h[(nx + a, nx + b)] = kd.luu[(a, b)];
                    }
                }
            }
            for j in (0..2 * nv).chain(nx..nx + nu) {
                self.b.x_fd.copy_from(&self.xs[k]);
                self.b.u_fd.copy_from(&self.us[k]);
                let z = if j < nx {
                    &mut self.b.x_fd[j]
                } else {
                    &mut self.b.u_fd[j - nx]
                };
                let step = 1e-7 * (1.0 + z.abs());
                *z += step;
                p.calc_diff(
                    &mut self.ws,
                    k,
                    self.b.x_fd.as_slice(),
                    self.b.u_fd.as_slice(),
                    &mut self.b.kd_fd,
                )
                .map_err(|_| Failed)?;
                lagrangian_gradient(&self.b.kd_fd, lam, self.b.g1.as_mut_slice());
                for i in 0..nx + nu {
                    self.b.hfd[(i, j)] = (self.b.g1[i] - self.b.g0[i]) / step;
                }
            }
        }
        Ok(())
    }

    /// Records every knot's Lagrangian gradient `∇L_k(z_k; λ_{k+1})` at the iterate with its
    /// costates, for the secant update after the step ([`super::secant`]).
    fn secant_record(&mut self) {
        let n = self.nx + self.nu;
        let grads = self.b.secant_gradient.chunks_exact_mut(n);
        for (k, g) in grads.enumerate() {
            lagrangian_gradient(&self.b.kd[k], &self.b.lam[k + 1], g);
        }
    }

    /// After an accepted step (the new iterate linearised, the previous one in the trial
    /// buffers, the costates still the previous iterate's): the SR1 update of every knot's
    /// correction from its step and Lagrangian gradient change, then the correction added to
    /// the fresh Gauss–Newton blocks.
    fn secant_update_and_apply(&mut self) {
        let t0 = self.prof.start();
        let (nx, nu) = (self.nx, self.nu);
        let n = nx + nu;
        let b = &mut self.b;
        for k in 0..self.horizon {
            let kd = &b.kd[k];
            lagrangian_gradient(kd, &b.lam[k + 1], &mut b.secant_y);
            for (y, g0) in b
                .secant_y
                .iter_mut()
                .zip(&b.secant_gradient[k * n..(k + 1) * n])
            {
                *y -= g0;
            }
            for i in 0..nx {
                b.secant_s[i] = self.xs[k][i] - b.xs_try[k][i];
            }
            for i in 0..nu {
                b.secant_s[nx + i] = self.us[k][i] - b.us_try[k][i];
            }
            let c = &mut b.secant_correction[k * n * n..(k + 1) * n * n];
            sr1_update(c, kd, &b.secant_s, &b.secant_y, &mut b.secant_r);
        }
        self.secant_updates += 1;
        for (kd, c) in b.kd.iter_mut().zip(b.secant_correction.chunks_exact(n * n)) {
            add_block_correction(kd, c, 1.0);
        }
        self.secant_applied = true;
        self.prof.stop("secant correction", t0);
    }

    /// Forgets the secant correction (after a failed line search, or once it no longer applies
    /// or is ended), taking it out of the knot blocks if they include it.
    fn secant_reset(&mut self) {
        let n = self.nx + self.nu;
        if self.secant_applied {
            let b = &mut self.b;
            for (kd, c) in b.kd.iter_mut().zip(b.secant_correction.chunks_exact(n * n)) {
                add_block_correction(kd, c, -1.0);
            }
            self.secant_applied = false;
        }
        self.b.secant_correction.fill(0.0);
        self.secant_updates = 0;
    }

    /// Largest violation of the terminal equalities and of the bounds.
    fn true_violation(&self) -> f64 {
        let b = &self.problem.bounds;
        let mut v = self.b.c.iter().fold(0.0_f64, |m, c| m.max(c.abs()));
        let n = self.nv;
        for x in self.xs.iter().skip(1) {
            for i in 0..n {
                v = v
                    .max(b.q_lower[i] - x[i])
                    .max(x[i] - b.q_upper[i])
                    .max(x[n + i].abs() - b.v_max[i]);
            }
        }
        for u in &self.us {
            for i in 0..n {
                v = v.max(u[i].abs() - b.tau_max[i]);
            }
        }
        v.max(0.0)
    }

    /// Model sides ← those active at the current iterate, and their pieces.
    fn reset_model(&mut self) {
        for k in 1..=self.horizon {
            self.al.state_sides(
                k,
                self.xs[k].as_slice(),
                &self.b.zero_x,
                &mut self.b.sides_x[k],
            );
        }
        for k in 0..self.horizon {
            self.al.control_sides(
                k,
                self.us[k].as_slice(),
                &self.b.zero_x[..self.nu],
                &mut self.b.sides_u[k],
            );
        }
        self.model_pieces();
    }

    /// Model pieces of the current sides.
    fn model_pieces(&mut self) {
        for k in 1..=self.horizon {
            self.al.state_pieces(
                k,
                self.xs[k].as_slice(),
                &self.b.sides_x[k],
                self.b.mgx[k].as_mut_slice(),
                self.b.mhx[k].as_mut_slice(),
            );
        }
        for k in 0..self.horizon {
            self.al.control_pieces(
                k,
                self.us[k].as_slice(),
                &self.b.sides_u[k],
                self.b.mgu[k].as_mut_slice(),
                self.b.mhu[k].as_mut_slice(),
            );
        }
    }

    /// Model sides ← those active at the end of the LQ step, and their pieces; returns how
    /// many changed.
    fn refine_model(&mut self) -> usize {
        let mut changed = 0;
        for k in 1..=self.horizon {
            changed += self.al.state_sides(
                k,
                self.xs[k].as_slice(),
                self.b.lin_dx[k].as_slice(),
                &mut self.b.sides_x[k],
            );
        }
        for k in 0..self.horizon {
            changed += self.al.control_sides(
                k,
                self.us[k].as_slice(),
                self.b.lin_du[k].as_slice(),
                &mut self.b.sides_u[k],
            );
        }
        if changed > 0 {
            self.model_pieces();
        }
        changed
    }

    /// Riccati backward pass of the LQ model with the gaps (FDDP) and `reg·I` added to `Q_uu`:
    /// `V⁺ = V_x' + V_xx' f̄_{k+1}`, `Q_x = l_x + F_xᵀV⁺`, `Q_u = l_u + F_uᵀV⁺`,
    /// `Q_xx = l_xx + F_xᵀV_xx'F_x`, `Q_ux = l_ux + F_uᵀV_xx'F_x`, `Q_uu = l_uu + F_uᵀV_xx'F_u + reg·I`
    /// (bound pieces added), `k = −Q_uu⁻¹Q_u`, `K = −Q_uu⁻¹Q_ux`, `V_x = Q_x + KᵀQ_u`,
    /// `V_xx = Q_xx + KᵀQ_ux`. False if a `Q_uu` is not positive definite.
    fn backward(&mut self) -> bool {
        let t = self.horizon;
        // terminal: V_x = C_xᵀμ̃ + ν̃_T, V_xx = ρ_e C_xᵀC_x + PSD(Σ μ̃_i ∇²c_i) + diag(bound)
        self.b.hterm.fill(0.0);
        self.al
            .add_terminal_gauss_newton(&self.b.cx, &mut self.b.hterm);
        if self.s.constraint_curvature {
            let nv = self.nv;
            self.b.qxx.fill(0.0);
            for (h, m) in self.b.chess.iter().zip(&self.mu_tilde) {
                for a in 0..nv {
                    for b in 0..nv {
                        self.b.qxx[(a, b)] += m * h[(a, b)];
                    }
                }
            }
            psd_part(
                &mut self.b.qxx,
                nv,
                &mut self.b.va,
                self.b.tx.as_mut_slice(),
            );
            for a in 0..nv {
                for b in 0..nv {
                    self.b.hterm[(a, b)] += self.b.qxx[(a, b)];
                }
            }
        }
        let vx_t = &mut self.b.vx[t];
        vx_t.copy_from(&self.b.mgx[t]);
        vx_t.gemv_tr(1.0, &self.b.cx, &col(&self.mu_tilde), 1.0);
        let vxx_t = &mut self.b.vxx[t];
        vxx_t.copy_from(&self.b.hterm);
        for i in 0..self.nx {
            vxx_t[(i, i)] += self.b.mhx[t][i];
        }
        let feasible = self.max_gap == 0.0;
        let (r, c, nx) = (self.fx_rows, self.fx_cols, self.nx);
        for k in (0..t).rev() {
            let (vx_head, vx_tail) = self.b.vx.split_at_mut(k + 1);
            let (vxx_head, vxx_tail) = self.b.vxx.split_at_mut(k + 1);
            let (vx_next, vxx_next) = (&vx_tail[0], &vxx_tail[0]);
            let kd = &self.b.kd[k];
            {
                // the stack kernel for the common sizes, else the dynamic path below
                let inputs = KnotInputs {
                    vx_next: vx_next.as_slice(),
                    vxx_next: vxx_next.as_slice(),
                    gap: (!feasible).then(|| self.b.gaps[k + 1].as_slice()),
                    lx: kd.lx.as_slice(),
                    lu: kd.lu.as_slice(),
                    lxx: kd.lxx.as_slice(),
                    lux: kd.lux.as_slice(),
                    luu: kd.luu.as_slice(),
                    fx: kd.fx.as_slice(),
                    fx_rows: r,
                    fx_cols: c,
                    fu: kd.fu.as_slice(),
                    gx: self.b.mgx[k].as_slice(),
                    hx: self.b.mhx[k].as_slice(),
                    gu: self.b.mgu[k].as_slice(),
                    hu: self.b.mhu[k].as_slice(),
                    reg: self.reg,
                };
                let mut outputs = KnotOutputs {
                    chol: self.b.luu[k].as_mut_slice(),
                    kff: self.b.kff[k].as_mut_slice(),
                    kfb: self.b.kfb[k].as_mut_slice(),
                    vx: vx_head[k].as_mut_slice(),
                    vxx: vxx_head[k].as_mut_slice(),
                };
                match backward_knot_dispatch(nx, self.nu, &inputs, &mut outputs) {
                    Some(true) => continue,
                    Some(false) => return false,
                    None => {}
                }
            }
            self.b.vplus.copy_from(vx_next);
            if !feasible {
                gemv_n(
                    self.b.vplus.as_mut_slice(),
                    1.0,
                    vxx_next,
                    self.b.gaps[k + 1].as_slice(),
                    1.0,
                );
            }
            self.b.qx.copy_from(&kd.lx);
            self.b.qx += &self.b.mgx[k];
            gemv_t(
                &mut self.b.qx.as_mut_slice()[..c],
                1.0,
                &kd.fx,
                &self.b.vplus.as_slice()[..r],
                1.0,
            );
            self.b.qu.copy_from(&kd.lu);
            self.b.qu += &self.b.mgu[k];
            gemv_t(
                self.b.qu.as_mut_slice(),
                1.0,
                &kd.fu,
                self.b.vplus.as_slice(),
                1.0,
            );
            // V_xx' F_x: only the leading r × c block of F_x is non-zero
            gemm_nn_block(&mut self.b.va, 1.0, vxx_next, &kd.fx, 0.0, nx, r, c);
            gemm_nn(&mut self.b.vb, 1.0, vxx_next, &kd.fu, 0.0);
            self.b.qxx.copy_from(&kd.lxx);
            gemm_tn_block(&mut self.b.qxx, 1.0, &kd.fx, &self.b.va, 1.0, c, r, c);
            for i in 0..self.nx {
                self.b.qxx[(i, i)] += self.b.mhx[k][i];
            }
            self.b.qux.copy_from(&kd.lux);
            gemm_tn_block(
                &mut self.b.qux,
                1.0,
                &kd.fu,
                &self.b.va,
                1.0,
                self.nu,
                nx,
                c,
            );
            let quu = &mut self.b.luu[k];
            quu.copy_from(&kd.luu);
            gemm_tn(quu, 1.0, &kd.fu, &self.b.vb, 1.0);
            for i in 0..self.nu {
                quu[(i, i)] += self.b.mhu[k][i] + self.reg;
            }
            if !cholesky_in_place(quu) {
                return false;
            }
            neg_solve_vector(quu, &self.b.qu, &mut self.b.kff[k]);
            neg_solve_matrix(quu, &self.b.qux, &mut self.b.kfb[k]);
            let vx = &mut vx_head[k];
            vx.copy_from(&self.b.qx);
            gemv_t(
                vx.as_mut_slice(),
                1.0,
                &self.b.kfb[k],
                self.b.qu.as_slice(),
                1.0,
            );
            let vxx = &mut vxx_head[k];
            vxx.copy_from(&self.b.qxx);
            gemm_tn(vxx, 1.0, &self.b.kfb[k], &self.b.qux, 1.0);
            symmetrize(vxx);
            if !vx.iter().all(|v| v.is_finite()) {
                return false;
            }
        }
        true
    }

    /// Exact step on the linearised terminal equalities (writes `dmu`, adds `∂k/∂μ · δμ` to the
    /// feedforwards). The LQ solution is affine in a change δμ of the terminal multipliers:
    /// `∂V_x(T)/∂μ = C_xᵀ`, `∂k_k/∂μ = −Q_uu⁻¹F_uᵀ ∂V_x(k+1)/∂μ`,
    /// `∂V_x(k)/∂μ = F_xᵀ∂V_x(k+1)/∂μ + K_kᵀF_uᵀ∂V_x(k+1)/∂μ`; rolling both forward gives
    /// `δx_T = δx_T⁰ + (∂δx_T/∂μ) δμ`, and `−Z δμ = c + C_x δx_T⁰` with `Z = C_x ∂δx_T/∂μ`
    /// (negative definite) makes the step satisfy `c + C_x δx_T = 0`. Skipped (δμ = 0, the plain
    /// AL step) when a pivot of `−ρ_e Z` is below 1e-2: the constraints barely respond.
    fn terminal_step(&mut self) {
        self.b.dmu.fill(0.0);
        let fixed = terminal_sweeps_dispatch(
            self.fx_rows,
            self.fx_cols,
            &self.b.kd,
            &self.b.luu,
            &self.b.kff,
            &self.b.kfb,
            &self.b.gaps,
            &self.b.cx,
            &mut self.b.kmu,
            self.b.dx.as_mut_slice(),
            self.b.xmu.as_mut_slice(),
        );
        if !fixed {
            self.terminal_sweeps_dynamic();
        }
        self.terminal_solve();
    }

    /// The two sweeps of [`Run::terminal_step`] on dynamic matrices (sizes without a stack
    /// kernel): `kmu`, `δx_T` into `dx` and `∂δx_T/∂μ` into `xmu`.
    fn terminal_sweeps_dynamic(&mut self) {
        let (t, m) = (self.horizon, self.b.c.len());
        let (r, c) = (self.fx_rows, self.fx_cols);
        self.b.vmu.tr_copy_from(&self.b.cx);
        for k in (0..t).rev() {
            let kd = &self.b.kd[k];
            gemm_tn(&mut self.b.qumu, 1.0, &kd.fu, &self.b.vmu, 0.0);
            neg_solve_matrix(&self.b.luu[k], &self.b.qumu, &mut self.b.kmu[k]);
            self.b.vmu2.fill(0.0);
            gemm_tn_block(&mut self.b.vmu2, 1.0, &kd.fx, &self.b.vmu, 0.0, c, r, m);
            gemm_tn(&mut self.b.vmu2, 1.0, &self.b.kfb[k], &self.b.qumu, 1.0);
            std::mem::swap(&mut self.b.vmu, &mut self.b.vmu2);
        }
        self.b.dx.copy_from(&self.b.gaps[0]);
        self.b.xmu.fill(0.0);
        for k in 0..t {
            let kd = &self.b.kd[k];
            self.b.du.copy_from(&self.b.kff[k]);
            gemv_n(
                self.b.du.as_mut_slice(),
                1.0,
                &self.b.kfb[k],
                self.b.dx.as_slice(),
                1.0,
            );
            self.b.umu.copy_from(&self.b.kmu[k]);
            gemm_nn(&mut self.b.umu, 1.0, &self.b.kfb[k], &self.b.xmu, 1.0);
            self.b.tx2.copy_from(&self.b.gaps[k + 1]);
            gemv_n(
                &mut self.b.tx2.as_mut_slice()[..r],
                1.0,
                &kd.fx,
                &self.b.dx.as_slice()[..c],
                1.0,
            );
            gemv_n(
                self.b.tx2.as_mut_slice(),
                1.0,
                &kd.fu,
                self.b.du.as_slice(),
                1.0,
            );
            self.b.dx.copy_from(&self.b.tx2);
            self.b.xmu2.fill(0.0);
            gemm_nn_block(&mut self.b.xmu2, 1.0, &kd.fx, &self.b.xmu, 0.0, r, c, m);
            gemm_nn(&mut self.b.xmu2, 1.0, &kd.fu, &self.b.umu, 1.0);
            std::mem::swap(&mut self.b.xmu, &mut self.b.xmu2);
        }
    }

    /// The m × m solve of [`Run::terminal_step`] from `dx`, `xmu` and `kmu`: `δμ`, and
    /// `∂k/∂μ · δμ` added to the feedforwards.
    fn terminal_solve(&mut self) {
        let (t, m) = (self.horizon, self.b.c.len());
        gemm_nn(&mut self.b.zmat, -1.0, &self.b.cx, &self.b.xmu, 0.0);
        symmetrize(&mut self.b.zmat);
        let mut r = std::mem::take(&mut self.b.dmu);
        for (i, r) in r.iter_mut().enumerate() {
            *r = self.b.c[i]
                + (0..self.nx)
                    .map(|j| self.b.cx[(i, j)] * self.b.dx[j])
                    .sum::<f64>();
        }
        let rho = self.al.rho_eq;
        // a NaN pivot counts as degenerate
        let degenerate = (0..m).any(|i| {
            matches!(
                (self.b.zmat[(i, i)] * rho).partial_cmp(&1e-2),
                Some(std::cmp::Ordering::Less) | None
            )
        });
        if degenerate || !cholesky_in_place(&mut self.b.zmat) {
            r.fill(0.0);
        } else {
            cholesky_solve(&self.b.zmat, &mut r);
            if r.iter().any(|d| !d.is_finite()) {
                r.fill(0.0);
            }
        }
        self.b.dmu = r;
        for k in 0..t {
            gemv_n(
                self.b.kff[k].as_mut_slice(),
                1.0,
                &self.b.kmu[k],
                &self.b.dmu,
                1.0,
            );
        }
    }

    /// Rolls the LQ policy through the linearised dynamics with the gaps, `δx_0 = f̄_0`,
    /// `δu_k = k_k + K_k δx_k`, `δx_{k+1} = F_x δx_k + F_u δu_k + f̄_{k+1}`, into `lin_dx`,
    /// `lin_du`, and sums the smooth part of the merit model: `d1 = Σ (l_xᵀδx + l_uᵀδu) +
    /// (C_xᵀ(μ + δμ + ρ_e c))ᵀδx_T`, `d2 = Σ δzᵀ∇²l δz + δx_Tᵀ H_T δx_T` (unregularised).
    fn rollout_linear(&mut self) {
        let t = self.horizon;
        // the stack kernel for the common sizes, else the dynamic path below
        let fixed = linear_rollout_dispatch(
            self.fx_rows,
            self.fx_cols,
            &self.b.kd,
            &self.b.kff,
            &self.b.kfb,
            &self.b.gaps,
            &mut self.b.lin_dx,
            &mut self.b.lin_du,
        );
        let (mut d1, mut d2) = fixed.unwrap_or((0.0, 0.0));
        if fixed.is_none() {
            self.b.lin_dx[0].copy_from(&self.b.gaps[0]);
            for k in 0..t {
                let kd = &self.b.kd[k];
                let (dxh, dxt) = self.b.lin_dx.split_at_mut(k + 1);
                let dx = &dxh[k];
                let du = &mut self.b.lin_du[k];
                du.copy_from(&self.b.kff[k]);
                gemv_n(du.as_mut_slice(), 1.0, &self.b.kfb[k], dx.as_slice(), 1.0);
                d1 += kd.lx.dot(dx) + kd.lu.dot(du);
                gemv_n(self.b.tx.as_mut_slice(), 1.0, &kd.lxx, dx.as_slice(), 0.0);
                d2 += dx.dot(&self.b.tx);
                gemv_n(self.b.tu.as_mut_slice(), 1.0, &kd.lux, dx.as_slice(), 0.0);
                d2 += 2.0 * du.dot(&self.b.tu);
                gemv_n(self.b.tu.as_mut_slice(), 1.0, &kd.luu, du.as_slice(), 0.0);
                d2 += du.dot(&self.b.tu);
                let xn = &mut dxt[0];
                xn.copy_from(&self.b.gaps[k + 1]);
                gemv_n(
                    &mut xn.as_mut_slice()[..self.fx_rows],
                    1.0,
                    &kd.fx,
                    &dx.as_slice()[..self.fx_cols],
                    1.0,
                );
                gemv_n(xn.as_mut_slice(), 1.0, &kd.fu, du.as_slice(), 1.0);
            }
        }
        let dxt = &self.b.lin_dx[t];
        for (i, ci) in self.b.c.iter().enumerate() {
            let w = self.al.mu[i] + self.b.dmu[i] + self.al.rho_eq * ci;
            d1 += w
                * (0..self.nx)
                    .map(|j| self.b.cx[(i, j)] * dxt[j])
                    .sum::<f64>();
        }
        self.b.tx.gemv(1.0, &self.b.hterm, dxt, 0.0);
        d2 += dxt.dot(&self.b.tx);
        self.d1 = d1;
        self.d2 = d2;
    }

    /// Predicted merit change of step α: `α d1 + ½α² d2 + Σ [ψ_b(w + α δw) − ψ_b(w)]`.
    fn model_change(&mut self, alpha: f64) -> f64 {
        let mut b = 0.0;
        for k in 1..=self.horizon {
            self.b.tx.copy_from(&self.xs[k]);
            self.b.tx.axpy(alpha, &self.b.lin_dx[k], 1.0);
            b += self.al.state_value(k, self.b.tx.as_slice());
        }
        for k in 0..self.horizon {
            self.b.tu.copy_from(&self.us[k]);
            self.b.tu.axpy(alpha, &self.b.lin_du[k], 1.0);
            b += self.al.control_value(k, self.b.tu.as_slice());
        }
        alpha * (self.d1 + 0.5 * alpha * self.d2) + b - self.bound_value
    }

    /// Nonlinear FDDP rollout with step `α` into the trial buffers:
    /// `x̂_0 = x_0 + α f̄_0`, `û_k = u_k + α k_k + K_k (x̂_k − x_k)`,
    /// `x̂_{k+1} = F(x̂_k, û_k) − (1 − α) f̄_{k+1}`. Returns the trial merit (NaN on failure).
    fn try_step(&mut self, alpha: f64) -> f64 {
        let p = self.problem;
        let t = self.horizon;
        let derivatives = alpha == 1.0;
        self.trial_derivatives = false;
        self.b.xs_try[0].copy_from(&self.xs[0]);
        self.b.xs_try[0].axpy(alpha, &self.b.gaps[0], 1.0);
        let mut merit = 0.0;
        for k in 0..t {
            self.b.dx.copy_from(&self.b.xs_try[k]);
            self.b.dx -= &self.xs[k];
            let u = &mut self.b.us_try[k];
            u.copy_from(&self.us[k]);
            u.axpy(alpha, &self.b.kff[k], 1.0);
            u.gemv(1.0, &self.b.kfb[k], &self.b.dx, 1.0);
            let l = if derivatives {
                let kd = &mut self.b.kd_try[k];
                if p.calc_diff(
                    &mut self.ws,
                    k,
                    self.b.xs_try[k].as_slice(),
                    u.as_slice(),
                    kd,
                )
                .is_err()
                {
                    return f64::NAN;
                }
                self.b.next.copy_from(&kd.x_next);
                kd.cost
            } else {
                match p.calc(
                    &mut self.ws,
                    k,
                    self.b.xs_try[k].as_slice(),
                    u.as_slice(),
                    self.b.next.as_mut_slice(),
                ) {
                    Ok(l) => l,
                    Err(_) => return f64::NAN,
                }
            };
            merit += l + self.al.control_value(k, u.as_slice());
            if k >= 1 {
                merit += self.al.state_value(k, self.b.xs_try[k].as_slice());
            }
            let xn = &mut self.b.xs_try[k + 1];
            xn.copy_from(&self.b.next);
            if alpha != 1.0 {
                xn.axpy(-(1.0 - alpha), &self.b.gaps[k + 1], 1.0);
            }
        }
        let xt = self.b.xs_try[t].as_slice();
        merit += self.al.state_value(t, xt);
        p.terminal_constraint(&mut self.ws, xt, &mut self.b.ctry, None);
        self.trial_derivatives = derivatives;
        merit + self.al.terminal_value(&self.b.ctry)
    }

    /// Backtracking line search on the AL merit from α = 1, halving down to `min_step`. A trial
    /// `Δ = φ(α) − φ(0)` is accepted when `Δ ≤ armijo · m(α)` for a predicted decrease
    /// `m(α) < 0`; with gaps (infeasible start), also when `m(α) ≥ 0` and `Δ ≤ 2 m(α)`
    /// (closing gaps may cost); and when both are at round-off level (|m|, Δ ≤ 1e-13 (1 + |φ|):
    /// a sum of ≈ 100 knot costs is exact to about that, and with 1e-14 a step at the
    /// round-off floor could be refused for the noise of the sum).
    /// Returns the accepted α and the ratio of the actual to the predicted change, with the
    /// trial trajectory in the trial buffers.
    fn line_search(&mut self) -> Option<(f64, f64)> {
        let s = self.s;
        let infeasible = self.max_gap > 0.0;
        let mut alpha = 1.0;
        while alpha >= s.min_step {
            let t0 = self.prof.start();
            let trial = self.try_step(alpha);
            self.prof.stop(
                if alpha == 1.0 {
                    "line search: full step with knot derivatives"
                } else {
                    "line search: shorter steps"
                },
                t0,
            );
            let t0 = self.prof.start();
            let expected = self.model_change(alpha);
            self.prof.stop("line search: model", t0);
            if trial.is_finite() {
                let change = trial - self.merit;
                let tiny = 1e-13 * (1.0 + self.merit.abs());
                let ok = if -expected <= tiny && change <= tiny {
                    true
                } else if expected < 0.0 {
                    change <= s.armijo * expected
                } else {
                    infeasible && change <= 2.0 * expected
                };
                if ok {
                    let ratio = if expected < 0.0 {
                        change / expected
                    } else {
                        1.0
                    };
                    return Some((alpha, ratio));
                }
            }
            alpha *= 0.5;
        }
        None
    }

    fn report(&self, iteration: usize, step: f64) -> IterationReport {
        IterationReport {
            iteration,
            cost: self.cost,
            kkt: KktResidual {
                stationarity: self.stationarity,
                dynamics: self.max_gap,
                constraints: self.violation,
            },
            step,
        }
    }

    /// Backward pass (raising the regularisation until every `Q_uu` is positive definite) —
    /// the first one also gives the costates and the stationarity — then the exact terminal
    /// step and the linear rollout, repeated while the bound active set predicted at the end of
    /// the step changes (at most `active_set_refinements` times; far from the solution the
    /// active-set iteration may cycle, and the last step is used). False on failure.
    fn compute_step(&mut self) -> bool {
        let s = self.s;
        let t0 = self.prof.start();
        self.reset_model();
        self.prof.stop("bound active set", t0);
        for refinement in 0..=s.active_set_refinements {
            let t0 = self.prof.start();
            let mut ok = self.backward();
            if !ok && self.secant_applied {
                // an indefinite correction: the Gauss–Newton blocks at the same regularisation
                self.secant_off = true;
                self.secant_reset();
                ok = self.backward();
            }
            while !ok && self.reg < s.regularization_max {
                self.reg = (self.reg * s.regularization_factor).max(s.regularization_min);
                ok = self.backward();
            }
            self.prof.stop("backward pass", t0);
            if !ok {
                return false;
            }
            let t0 = self.prof.start();
            if refinement == 0 {
                self.value_stationarity();
            }
            self.prof.stop("costates, stationarity", t0);
            let t0 = self.prof.start();
            if s.exact_terminal_step {
                self.terminal_step();
            } else {
                self.b.dmu.fill(0.0);
            }
            self.prof.stop("terminal step", t0);
            let t0 = self.prof.start();
            self.rollout_linear();
            self.prof.stop("linear rollout", t0);
            if refinement == s.active_set_refinements {
                break;
            }
            let t0 = self.prof.start();
            let changed = self.refine_model();
            self.prof.stop("bound active set", t0);
            if changed == 0 {
                break;
            }
        }
        true
    }

    /// First-order multiplier estimate at a warm start: the least-squares solution
    /// `θ = (μ, ν_A)` of `min ‖r⁰ + G θ‖²` over the u-stationarity residuals
    /// `r_k = l_u + F_uᵀλ_{k+1} (+ σ ν for an active control bound)`, where the costates follow
    /// `λ_T = C_xᵀμ + Σ σν e_i`, `λ_k = l_x + F_xᵀλ_{k+1} + Σ σν e_i` over the bounds `A` active
    /// (within 1e-7) at the warm start; each column of G is one unit multiplier propagated
    /// backward. Exact at a KKT point; negative ν are clipped to 0. Runs once per solve.
    fn estimate_multipliers(&mut self) {
        let (t, m, nx, nu) = (self.horizon, self.b.c.len(), self.nx, self.nu);
        let active = self.al.active_bounds(&self.xs, &self.us, 1e-7);
        let n = m + active.len();
        let rows = t * nu;
        let mut g = DMatrix::<f64>::zeros(rows, n);
        let mut r0 = DVector::<f64>::zeros(rows);
        let mut lam = DVector::<f64>::zeros(nx);
        let mut next = DVector::<f64>::zeros(nx);
        // r⁰: costates of the cost alone
        for k in (0..t).rev() {
            let kd = &self.b.kd[k];
            let mut rk = r0.rows_mut(k * nu, nu);
            rk.copy_from(&kd.lu);
            rk.gemv_tr(1.0, &kd.fu, &lam, 1.0);
            next.copy_from(&kd.lx);
            next.gemv_tr(1.0, &kd.fx, &lam, 1.0);
            std::mem::swap(&mut lam, &mut next);
        }
        // a unit costate injected at knot k0, propagated to the residuals of knots < k0
        let propagate = |g: &mut DMatrix<f64>, col: usize, k0: usize, lam0: &DVector<f64>| {
            let mut lam = lam0.clone();
            let mut next = DVector::zeros(nx);
            for k in (0..k0).rev() {
                let kd = &self.b.kd[k];
                // F_uᵀλ straight into G (nalgebra's `tr_mul`, without its temporary)
                let mut gk = g.view_mut((k * nu, col), (nu, 1));
                kd.fu.tr_mul_to(&lam, &mut gk);
                next.gemv_tr(1.0, &kd.fx, &lam, 0.0);
                std::mem::swap(&mut lam, &mut next);
            }
        };
        for j in 0..m {
            let lam_t = self.b.cx.row(j).transpose();
            propagate(&mut g, j, t, &lam_t);
        }
        for (a, b) in active.iter().enumerate() {
            if b.state {
                let mut e = DVector::zeros(nx);
                e[b.index] = b.sign;
                propagate(&mut g, m + a, b.knot, &e);
            } else {
                g[(b.knot * nu + b.index, m + a)] = b.sign;
            }
        }
        let mut normal = g.tr_mul(&g);
        let scale = (0..n).fold(0.0_f64, |s, i| s.max(normal[(i, i)]));
        for i in 0..n {
            normal[(i, i)] += 1e-12 * scale + 1e-300;
        }
        let rhs = -g.tr_mul(&r0);
        let Some(theta) = normal.cholesky().map(|ch| ch.solve(&rhs)) else {
            return;
        };
        if theta.iter().any(|v| !v.is_finite()) {
            return;
        }
        self.al.mu.copy_from_slice(&theta.as_slice()[..m]);
        for (a, b) in active.iter().enumerate() {
            self.al.set_bound_multiplier(b, theta[m + a]);
        }
    }

    /// The whole solve.
    pub fn solve(
        self,
        warm: Option<&Trajectory>,
        observer: &mut dyn FnMut(&IterationReport),
    ) -> OcpSolution {
        self.solve_profiled(warm, observer).0
    }

    /// The whole solve, with its profile if [`Run::profiled`] asked for one.
    pub fn solve_profiled(
        mut self,
        warm: Option<&Trajectory>,
        observer: &mut dyn FnMut(&IterationReport),
    ) -> (OcpSolution, Option<SolveProfile>) {
        let start = self.prof.start();
        let s = self.s;
        let t0 = self.prof.start();
        let started = self.set_start(warm);
        self.prof.stop("start trajectory", t0);
        if !started || self.linearize(false).is_err() {
            return self.finish(SolveStatus::NumericalFailure, 0, start);
        }
        if warm.is_some() && s.estimate_multipliers {
            let t0 = self.prof.start();
            self.estimate_multipliers();
            self.prof.stop("warm-start multipliers", t0);
        }
        self.augment();
        let mut omega = s.inner_tolerance.max(s.stationarity_tolerance);
        let mut last_measure = f64::INFINITY;
        let mut iteration = 0;
        let mut updates_in_a_row = 0;
        if !self.compute_step() {
            return self.finish(SolveStatus::NumericalFailure, 0, start);
        }
        let status = loop {
            let feasible = self.violation <= s.constraint_tolerance
                && self.measure_bound <= s.constraint_tolerance
                && self.max_gap <= s.dynamics_tolerance;
            // stationarity scaled as in IPOPT: large multipliers (an out-of-reach target) make
            // an absolute test unreachable in floating point
            let scale = self
                .mu_tilde
                .iter()
                .fold(1.0_f64, |m, v| m.max(v.abs() / 100.0));
            if self.stationarity <= s.stationarity_tolerance * scale && feasible {
                break SolveStatus::Converged;
            }
            if self.stationarity <= omega * scale && self.max_gap <= s.dynamics_tolerance {
                // inner problem solved: outer augmented-Lagrangian update
                updates_in_a_row += 1;
                if updates_in_a_row > 100 {
                    break SolveStatus::NumericalFailure;
                }
                let measure = self.measure_eq.max(self.measure_bound);
                self.al.update(&self.xs, &self.us, &self.b.c);
                if measure > s.violation_decrease * last_measure {
                    if self.al.rho_eq.max(self.al.rho_bound) >= s.penalty_max {
                        break SolveStatus::Infeasible;
                    }
                    self.al.rho_eq = (self.al.rho_eq * s.penalty_increase).min(s.penalty_max);
                    self.al.rho_bound = (self.al.rho_bound * s.penalty_increase).min(s.penalty_max);
                }
                last_measure = measure;
                omega = (omega * s.inner_tolerance_decrease).max(s.stationarity_tolerance);
                self.augment();
                if !self.compute_step() {
                    break SolveStatus::NumericalFailure;
                }
                continue;
            }
            if iteration >= s.max_iterations {
                break SolveStatus::MaxIterations;
            }
            iteration += 1;
            updates_in_a_row = 0;
            let stationarity_before = self.stationarity;
            // μ ← μ + δμ changes the merit at the current point
            self.b.mu_saved.copy_from_slice(&self.al.mu);
            for (mu, d) in self.al.mu.iter_mut().zip(&self.b.dmu) {
                *mu += d;
            }
            self.merit = self.cost + self.bound_value + self.al.terminal_value(&self.b.c);
            // the secant correction: learnt from this step if near enough the solution (its
            // pair needs the Lagrangian gradients at the iterate, recorded now)
            let secant_step = self.secant_applied;
            let secant = s.secant_correction
                && !self.secant_off
                && !self.exact_hessian
                && self.stationarity <= SECANT_START * scale
                && self.violation <= SECANT_FEASIBILITY;
            if !secant && self.secant_updates > 0 {
                self.secant_reset();
            }
            if secant {
                self.secant_record();
            }
            let step = self.line_search();
            match step {
                Some((a, ratio)) => {
                    std::mem::swap(&mut self.xs, &mut self.b.xs_try);
                    std::mem::swap(&mut self.us, &mut self.b.us_try);
                    if self.linearize(self.trial_derivatives).is_err() {
                        break SolveStatus::NumericalFailure;
                    }
                    self.secant_applied = false;
                    if secant {
                        self.secant_update_and_apply();
                    }
                    if self.exact_hessian && self.exact_hessians().is_err() {
                        break SolveStatus::NumericalFailure;
                    }
                    self.augment();
                    // Levenberg–Marquardt: trust the model more after a long step it predicted
                    // well, less after a short step or a poor prediction
                    if a >= 0.5 && ratio >= 0.5 {
                        self.reg = (self.reg / s.regularization_factor).max(s.regularization_min);
                    } else if a <= 0.125 || ratio < 0.1 {
                        self.reg = (self.reg * s.regularization_factor)
                            .clamp(s.regularization_min, s.regularization_max);
                    }
                }
                None => {
                    self.al.mu.copy_from_slice(&self.b.mu_saved);
                    self.secant_reset();
                    if self.exact_hessian {
                        // back to the (positive semidefinite) Gauss–Newton model
                        self.exact_hessian = false;
                        self.slow_steps = 0;
                        self.correction_valid = false;
                        if self.linearize(false).is_err() {
                            break SolveStatus::NumericalFailure;
                        }
                    }
                    self.augment();
                    self.reg = (self.reg * s.regularization_factor).max(s.regularization_min);
                    if self.reg > s.regularization_max {
                        observer(&self.report(iteration, 0.0));
                        break SolveStatus::NumericalFailure;
                    }
                }
            }
            // the costates and stationarity of the new iterate come with its step
            if !self.compute_step() {
                observer(&self.report(iteration, step.map_or(0.0, |(a, _)| a)));
                break SolveStatus::NumericalFailure;
            }
            // a step taken with the correction that is not a full step contracting the
            // stationarity by ½ ends the correction for this solve (the step of the new
            // iterate again without it)
            if secant_step
                && !(matches!(step, Some((a, _)) if a == 1.0)
                    && self.stationarity <= 0.5 * stationarity_before)
            {
                self.secant_off = true;
                if self.secant_applied {
                    self.secant_reset();
                    if !self.compute_step() {
                        observer(&self.report(iteration, step.map_or(0.0, |(a, _)| a)));
                        break SolveStatus::NumericalFailure;
                    }
                } else {
                    self.secant_reset();
                }
            }
            // Gauss–Newton stall: full steps that contract the stationarity by less than ½,
            // five times in a row, switch to the exact Hessians
            if matches!(step, Some((a, _)) if a == 1.0)
                && self.stationarity > 0.5 * stationarity_before
            {
                self.slow_steps += 1;
            } else {
                self.slow_steps = 0;
            }
            // a kept Hessian correction is computed anew once an exact step after the
            // first since the last computation contracts the stationarity by less than
            // HESSIAN_REUSE_CONTRACTION (the first exact step often does not: the multipliers
            // move with it)
            if self.exact_hessian {
                self.correction_uses += 1;
                let contracted = step.is_some()
                    && self.stationarity <= HESSIAN_REUSE_CONTRACTION * stationarity_before;
                if self.correction_uses > 1 && !contracted {
                    self.correction_refresh = true;
                }
            }
            if s.exact_hessian_fallback && !self.exact_hessian && self.slow_steps >= 5 {
                self.exact_hessian = true;
                self.correction_refresh = true;
            }
            observer(&self.report(iteration, step.map_or(0.0, |(a, _)| a)));
        };
        self.finish(status, iteration, start)
    }

    /// The solution, with the KKT residual of [`OcpProblem::kkt_residual`] at the returned
    /// point and multipliers (costates λ, μ̃, and the bound estimates ν̃).
    fn finish(
        mut self,
        status: SolveStatus,
        iterations: usize,
        start: Option<std::time::Instant>,
    ) -> (OcpSolution, Option<SolveProfile>) {
        let t0 = self.prof.start();
        let traj = Trajectory {
            xs: std::mem::take(&mut self.xs),
            us: std::mem::take(&mut self.us),
        };
        // the multipliers lent from the buffers (λ_1…λ_T, ν̃ of the states of knots 1…T and of
        // the controls) for the residual, and given back to them below
        let mut lam = std::mem::take(&mut self.b.lam);
        let lam_0 = lam.remove(0);
        let mut agx = std::mem::take(&mut self.b.agx);
        let agx_0 = agx.remove(0);
        let multipliers = Multipliers {
            dynamics: lam,
            terminal: std::mem::take(&mut self.mu_tilde),
            state_bounds: agx,
            control_bounds: std::mem::take(&mut self.b.agu),
        };
        let nan = KktResidual {
            stationarity: f64::NAN,
            dynamics: f64::NAN,
            constraints: f64::NAN,
        };
        // the knot derivatives of the returned point, when they are at hand
        let kkt = if self.linearized {
            self.problem
                .kkt_residual_from_knots(&mut self.ws, &traj, &multipliers, &self.b.kd)
        } else {
            self.problem.kkt_residual(&mut self.ws, &traj, &multipliers)
        }
        .unwrap_or(nan);
        let cost = if self.linearized {
            self.cost
        } else {
            self.problem
                .total_cost(&mut self.ws, &traj)
                .unwrap_or(f64::NAN)
        };
        let Multipliers {
            dynamics: mut lam,
            terminal,
            state_bounds: mut agx,
            control_bounds,
        } = multipliers;
        lam.insert(0, lam_0);
        agx.insert(0, agx_0);
        (self.b.lam, self.b.agx, self.b.agu) = (lam, agx, control_bounds);
        return_buffers(self.b);
        self.prof.stop("final KKT residual", t0);
        let profile = self.prof.0.take().map(|mut p| {
            p.total = start.map_or_else(Default::default, |t| t.elapsed());
            p.iterations = iterations;
            p
        });
        let solution = OcpSolution {
            status,
            iterations,
            cost,
            kkt,
            trajectory: traj,
            terminal_multipliers: terminal,
        };
        (solution, profile)
    }
}

/// `xs` if it holds T + 1 finite states of length nx.
fn fits_x_owned(xs: Vec<DVector<f64>>, nx: usize, t: usize) -> Option<Vec<DVector<f64>>> {
    let fits = xs.len() == t + 1
        && xs
            .iter()
            .all(|x| x.len() == nx && x.iter().all(|v| v.is_finite()));
    fits.then_some(xs)
}

/// A slice as a column vector (multipliers are stored as `Vec<f64>`).
fn col(v: &[f64]) -> nalgebra::DVectorView<'_, f64> {
    nalgebra::DVectorView::from_slice(v, v.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn problem() -> OcpProblem {
        crate::ocp::arm_test_problem("semi_implicit_euler", 30)
    }

    type Blocks = Vec<(DMatrix<f64>, DMatrix<f64>, DMatrix<f64>)>;

    fn blocks(run: &Run) -> Blocks {
        run.b
            .kd
            .iter()
            .map(|kd| (kd.lxx.clone(), kd.lux.clone(), kd.luu.clone()))
            .collect()
    }

    fn largest_difference(a: &Blocks, b: &Blocks) -> (f64, f64) {
        let (mut diff, mut scale) = (0.0f64, 0.0f64);
        for (x, y) in a.iter().zip(b) {
            for (m, n) in [(&x.0, &y.0), (&x.1, &y.1), (&x.2, &y.2)] {
                diff = diff.max((m - n).amax());
                scale = scale.max(n.amax());
            }
        }
        (diff, scale)
    }

    /// At the point where it was computed, the Gauss–Newton blocks plus the kept correction
    /// are the exact blocks; at another point they are that point's Gauss–Newton blocks
    /// plus the same correction; a refresh computes them anew.
    #[test]
    fn a_kept_hessian_correction_is_the_exact_minus_the_gauss_newton_blocks() {
        let p = problem();
        let settings = DdpSettings::default();
        let mut run = Run::new(&p, &settings);
        assert!(run.set_start(None));
        assert!(run.linearize(false).is_ok());
        run.augment();
        assert!(run.compute_step());
        let gauss_newton = blocks(&run);
        assert!(run.exact_hessians().is_ok());
        let exact = blocks(&run);
        let (moved, scale) = largest_difference(&exact, &gauss_newton);
        assert!(moved > 1e-6 * scale, "no curvature correction: {moved:e}");
        // the same point: G + (H − G) = H
        assert!(run.linearize(false).is_ok());
        assert_eq!(largest_difference(&blocks(&run), &gauss_newton).0, 0.0);
        assert!(run.correction_valid && !run.correction_refresh);
        assert!(run.exact_hessians().is_ok());
        let (err, _) = largest_difference(&blocks(&run), &exact);
        assert!(err <= 1e-12 * scale, "kept correction off by {err:e}");
        // another point: its own Gauss–Newton blocks plus the same correction
        for u in run.us.iter_mut() {
            u.iter_mut().for_each(|v| *v *= 1.1);
        }
        let xs = p.rollout(&mut run.ws, &run.us).unwrap();
        for (x, y) in run.xs.iter_mut().zip(&xs) {
            x.copy_from(y);
        }
        assert!(run.linearize(false).is_ok());
        let there = blocks(&run);
        assert!(run.exact_hessians().is_ok());
        let kept = blocks(&run);
        for ((k, g), (h, g0)) in kept.iter().zip(&there).zip(exact.iter().zip(&gauss_newton)) {
            let want = (
                &g.0 + (&h.0 - &g0.0),
                &g.1 + (&h.1 - &g0.1),
                &g.2 + (&h.2 - &g0.2),
            );
            for (m, n) in [(&k.0, &want.0), (&k.1, &want.1), (&k.2, &want.2)] {
                assert!((m - n).amax() <= 1e-12 * scale);
            }
        }
        // a refresh computes them at the new point: not the kept blocks
        assert!(run.linearize(false).is_ok());
        run.correction_refresh = true;
        assert!(run.exact_hessians().is_ok());
        let fresh = blocks(&run);
        assert!(largest_difference(&fresh, &kept).0 > 1e-9 * scale);
        assert!(run.correction_valid && !run.correction_refresh);
    }

    /// The analytic exact Hessian blocks (the default: every built-in feature, semi-implicit
    /// Euler) equal the forward differences of the Lagrangian gradient to the differences'
    /// accuracy (1e-5 of the largest entry; the features' second-order terms alone are 1e-2 of
    /// it), on the arm test problem (all seven study features weighted) at a rolled-out point
    /// away from the default guess, with non-zero costates; with an RK4 integrator (no second derivatives) they
    /// are differenced.
    #[test]
    fn analytic_exact_hessians_equal_the_differenced_ones() {
        for (integrator, analytic) in [("semi_implicit_euler", true), ("rk4", false)] {
            let p = crate::ocp::arm_test_problem(integrator, 30);
            let settings = DdpSettings::default();
            let blocks_of = |differenced: bool| {
                let mut run = Run::new(&p, &settings);
                assert!(run.set_start(None));
                // away from the default guess, where the features' second-order terms count
                for (k, u) in run.us.iter_mut().enumerate() {
                    for (i, v) in u.iter_mut().enumerate() {
                        *v = *v * 1.5 + 3.0 * (0.3 * k as f64 + i as f64).sin();
                    }
                }
                let xs = p.rollout(&mut run.ws, &run.us).unwrap();
                for (x, y) in run.xs.iter_mut().zip(&xs) {
                    x.copy_from(y);
                }
                assert!(run.linearize(false).is_ok());
                run.augment();
                assert!(run.compute_step());
                assert!(run.b.lam.iter().any(|l| l.amax() > 0.0));
                run.analytic_hessians = !differenced;
                let gauss_newton = blocks(&run);
                assert!(run.exact_hessians().is_ok());
                (blocks(&run), gauss_newton, run.analytic_hessians)
            };
            let (exact, gauss_newton, kept_analytic) = blocks_of(false);
            let (differenced, _, _) = blocks_of(true);
            assert_eq!(kept_analytic, analytic, "{integrator}");
            let (moved, scale) = largest_difference(&exact, &gauss_newton);
            assert!(
                moved > 1e-4 * scale,
                "{integrator}: no curvature: {moved:e}"
            );
            let (err, size) = largest_difference(&exact, &differenced);
            if analytic {
                assert!(err <= 1e-5 * size, "{integrator}: {err:e} of {size:e}");
                assert!(err > 0.0, "{integrator}: the same bits: not analytic");
            } else {
                assert_eq!(err, 0.0, "{integrator}");
            }
        }
    }
}
