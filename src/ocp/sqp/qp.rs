//! The sparse QP of one SQP iteration, its sparsity pattern and its Clarabel solver.
//!
//! Variables `d = (du_0, dx_1, du_1, dx_2, du_2, …, dx_{T−1}, du_{T−1}, dx_T)` (x_0 is fixed), so
//! every knot's Hessian block `(dx_k, du_k)` is contiguous. Clarabel's standard form is
//! `min ½ dᵀP d + qᵀd  s.t.  A d + s = b,  s ∈ {0}^{n_eq} × ℝ₊^{n_in}`, with dual `z` and
//! stationarity `P d + q + Aᵀz = 0`. Rows:
//! - dynamics k = 0…T−1 (nx rows each): `F_x dx_k + F_u du_k − dx_{k+1} = −σ(F(x_k, u_k) − x_{k+1})`,
//!   so z = λ_{k+1} in moirl's sign convention (σ = 1 unless the QP had to be relaxed);
//! - terminal (n_terminal rows): `C dx_T = −σ c(x_T)`, z = μ;
//! - bounds: `dx_{k,i} ≤ ub_i − x_{k,i}` and `−dx_{k,i} ≤ x_{k,i} − lb_i` for finite bounds of
//!   q, v at knots 1…T and of u at knots 0…T−1; the bound multiplier is ν = z_upper − z_lower.
//!
//! The augmented dynamics `F(x, u) = (f(q, v, u), u)` fix the pattern of `F_x` (only its (q, v)
//! block is non-zero) and of `F_u` (the (q, v) rows, plus the identity on p); `P` holds the full
//! upper triangle of every knot block and `C` is dense.
//!
//! **Bound screening.** With screening on, the QP holds the bound rows of a *working set* only:
//! the bounds whose margin at the current iterate is within a fraction of their range, plus
//! every bound a QP step would cross (then the QP is re-solved). A convex QP whose solution
//! satisfies the left-out bounds is solved by the same point with them, so the step and
//! multipliers are those of the full QP. While the working set is unchanged (in particular
//! near convergence) the pattern is fixed and the Clarabel solver is re-used through
//! `update_P/q/A/b`; a change rebuilds the pattern and the solver.

use super::super::profile::Profiler;
use super::super::OcpProblem;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::{DMatrix, DVector};

/// One candidate bound row of the QP.
#[derive(Clone, Copy, Debug)]
pub(crate) struct BoundRow {
    /// Knot of the bounded variable (1…T for states, 0…T−1 for controls).
    pub knot: usize,
    /// State (`true`) or control component.
    pub state: bool,
    /// Component index.
    pub index: usize,
    /// Upper (`true`, row `+d ≤ ub − w`) or lower bound (row `−d ≤ w − lb`).
    pub upper: bool,
    /// The bound value.
    pub bound: f64,
    /// Its QP column.
    pub col: usize,
    /// `ub − lb` of the component (screening scale).
    range: f64,
}

/// Outcome of a QP solve.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum QpOutcome {
    /// Solved (possibly to reduced accuracy).
    Solved,
    /// The linearised constraints are inconsistent.
    Infeasible,
    /// Clarabel failed (setup error, numerical error, unboundedness, no progress).
    Failed,
}

/// Sparse QP data and its Clarabel solver.
pub(crate) struct QpSubproblem {
    nx: usize,
    nu: usize,
    horizon: usize,
    n_terminal: usize,
    n_var: usize,
    /// Number of equality rows (dynamics and terminal).
    pub n_eq: usize,
    /// Upper triangle of P (CSC).
    pub p: CscMatrix<f64>,
    /// Start of block k's upper-triangle entries in `p.nzval` (entry (i, j), i ≤ j, at
    /// `start + j(j+1)/2 + i`).
    p_block_start: Vec<usize>,
    /// Linear cost term.
    pub q: Vec<f64>,
    eq_rows: Vec<usize>,
    eq_cols: Vec<usize>,
    eq_vals: Vec<f64>,
    /// Triplet of F_x[(i, j)] (i, j < 2n) of knot k ≥ 1.
    t_fx: Vec<usize>,
    /// Triplet of F_u[(i, j)] (i < 2n) of knot k.
    t_fu: Vec<usize>,
    /// Triplet of C[(r, j)].
    t_c: Vec<usize>,
    /// Equality right-hand side at σ = 1.
    b_eq: Vec<f64>,
    sigma: f64,
    /// Every finite bound, by knot.
    pub candidates: Vec<BoundRow>,
    /// Margin of each candidate at the current iterate (`ub − w` or `w − lb`).
    margin: Vec<f64>,
    selected: Vec<bool>,
    /// The candidates in the QP, in row order (row `n_eq + r` is `candidates[rows[r]]`).
    pub rows: Vec<usize>,
    screening: bool,
    /// The pattern must be rebuilt (working set changed).
    dirty: bool,
    a: CscMatrix<f64>,
    /// nzval position of every equality triplet.
    a_pos: Vec<usize>,
    b: Vec<f64>,
    cones: Vec<SupportedConeT<f64>>,
    settings: DefaultSettings<f64>,
    solver: Option<DefaultSolver<f64>>,
    /// Wall time of the QP's set-up and of Clarabel's solve, when profiling.
    pub(crate) prof: Profiler,
}

/// Clarabel's Ruiz equilibration passes over the KKT data of each QP (its default 10). The
/// OCP's QPs are already scaled by their units (rad, rad/s, N·m): with 3 passes the 16 reference
/// DOCs take 6.5 % fewer instructions in SQP (the median ones 4 %, b_strong 8 %) and as many of
/// 993 random reachable problems converge from the default guess (965); 1 or 2 passes, or none,
/// save 6–9 % but lose one to three of them ("Benchmarks", twenty-second step).
const EQUILIBRATION_PASSES: u32 = 3;

/// CSC matrix from triplets (no duplicates) and, for every triplet, its position in `nzval`.
fn csc_from_triplets(
    m: usize,
    n: usize,
    rows: &[usize],
    cols: &[usize],
    vals: &[f64],
) -> (CscMatrix<f64>, Vec<usize>) {
    let mut order: Vec<usize> = (0..rows.len()).collect();
    order.sort_unstable_by_key(|&t| (cols[t], rows[t]));
    let mut colptr = vec![0usize; n + 1];
    for &c in cols {
        colptr[c + 1] += 1;
    }
    for j in 0..n {
        colptr[j + 1] += colptr[j];
    }
    let mut rowval = Vec::with_capacity(rows.len());
    let mut nzval = Vec::with_capacity(rows.len());
    let mut pos = vec![0usize; rows.len()];
    for (i, &t) in order.iter().enumerate() {
        rowval.push(rows[t]);
        nzval.push(vals[t]);
        pos[t] = i;
    }
    (CscMatrix::new(m, n, colptr, rowval, nzval), pos)
}

impl QpSubproblem {
    /// Builds the pattern for `problem`; Clarabel stops at `tolerance` (gap and feasibility)
    /// or after `max_iter` interior-point iterations, with iterative refinement of its linear
    /// solves if `refine`; `screening` selects the bound working set (else every bound row is
    /// always in the QP).
    pub fn new(
        problem: &OcpProblem,
        tolerance: f64,
        max_iter: u32,
        refine: bool,
        screening: bool,
    ) -> Self {
        let (nx, nu, horizon) = (problem.nx(), problem.nu(), problem.horizon);
        let n = problem.nv();
        let n_terminal = problem.n_terminal();
        let n_var = horizon * (nx + nu);
        let off = Offsets { nx, nu };

        // P: upper triangles of the knot blocks; blocks are contiguous and disjoint, so the
        // column-major triplet order is the CSC order
        let mut p_block_start = Vec::with_capacity(horizon + 1);
        let mut colptr = vec![0usize];
        let mut rowval = Vec::new();
        for k in 0..=horizon {
            let (start, size) = off.block(k, horizon);
            p_block_start.push(rowval.len());
            for j in 0..size {
                rowval.extend(start..=start + j);
                colptr.push(rowval.len());
            }
        }
        let nnz = rowval.len();
        let p = CscMatrix::new(n_var, n_var, colptr, rowval, vec![0.0; nnz]);

        // equality rows of A
        let (mut er, mut ec, mut ev) = (Vec::new(), Vec::new(), Vec::new());
        let mut t_fx = vec![usize::MAX; horizon * 4 * n * n];
        let mut t_fu = vec![usize::MAX; horizon * 2 * n * nu];
        let mut push = |r: usize, c: usize, v: f64| {
            er.push(r);
            ec.push(c);
            ev.push(v);
            er.len() - 1
        };
        for k in 0..horizon {
            let row0 = k * nx;
            if k >= 1 {
                for i in 0..2 * n {
                    for j in 0..2 * n {
                        t_fx[(k * 2 * n + i) * 2 * n + j] = push(row0 + i, off.x(k) + j, 0.0);
                    }
                }
            }
            for i in 0..2 * n {
                for j in 0..nu {
                    t_fu[(k * 2 * n + i) * nu + j] = push(row0 + i, off.u(k) + j, 0.0);
                }
            }
            for i in 0..n {
                push(row0 + 2 * n + i, off.u(k) + i, 1.0);
            }
            for i in 0..nx {
                push(row0 + i, off.x(k + 1) + i, -1.0);
            }
        }
        let mut t_c = vec![0usize; n_terminal * nx];
        for r in 0..n_terminal {
            for j in 0..nx {
                t_c[r * nx + j] = push(horizon * nx + r, off.x(horizon) + j, 0.0);
            }
        }
        let n_eq = horizon * nx + n_terminal;

        // candidate bound rows: u_k, then x_{k+1}
        let mut candidates = Vec::new();
        let (xl, xu) = problem.state_bounds();
        let (ul, uu) = problem.control_bounds();
        for k in 0..horizon {
            for (state, knot, lo, hi, dim) in
                [(false, k, &ul, &uu, nu), (true, k + 1, &xl, &xu, nx)]
            {
                for i in 0..dim {
                    let col = if state { off.x(knot) } else { off.u(knot) } + i;
                    for (upper, bound) in [(true, hi[i]), (false, lo[i])] {
                        if bound.is_finite() {
                            candidates.push(BoundRow {
                                knot,
                                state,
                                index: i,
                                upper,
                                bound,
                                col,
                                range: hi[i] - lo[i],
                            });
                        }
                    }
                }
            }
        }
        let n_cand = candidates.len();
        let settings = DefaultSettings {
            verbose: false,
            presolve_enable: false,
            input_sparse_dropzeros: false,
            tol_gap_abs: tolerance,
            tol_gap_rel: tolerance,
            tol_feas: tolerance,
            tol_ktratio: tolerance.sqrt().min(1e-6),
            max_iter,
            iterative_refinement_enable: refine,
            equilibrate_max_iter: EQUILIBRATION_PASSES,
            ..DefaultSettings::default()
        };
        Self {
            nx,
            nu,
            horizon,
            n_terminal,
            n_var,
            n_eq,
            p,
            p_block_start,
            q: vec![0.0; n_var],
            eq_rows: er,
            eq_cols: ec,
            eq_vals: ev,
            t_fx,
            t_fu,
            t_c,
            b_eq: vec![0.0; n_eq],
            sigma: 1.0,
            candidates,
            margin: vec![0.0; n_cand],
            selected: vec![!screening; n_cand],
            rows: Vec::new(),
            screening,
            dirty: true,
            a: CscMatrix::zeros((0, 0)),
            a_pos: Vec::new(),
            b: Vec::new(),
            cones: Vec::new(),
            settings,
            solver: None,
            prof: Profiler::default(),
        }
    }

    /// Variable offsets.
    pub fn offsets(&self) -> Offsets {
        Offsets {
            nx: self.nx,
            nu: self.nu,
        }
    }

    /// Writes the Hessian block of running knot k (an (nx+nu)² matrix over `(x_k, u_k)`; at k = 0
    /// only its u block is used).
    pub fn set_running_hessian(&mut self, k: usize, h: &DMatrix<f64>) {
        let (nx, nu) = (self.nx, self.nu);
        let start = self.p_block_start[k];
        let nz = &mut self.p.nzval;
        if k == 0 {
            for j in 0..nu {
                for i in 0..=j {
                    nz[start + j * (j + 1) / 2 + i] = h[(nx + i, nx + j)];
                }
            }
        } else {
            for j in 0..nx + nu {
                for i in 0..=j {
                    nz[start + j * (j + 1) / 2 + i] = h[(i, j)];
                }
            }
        }
    }

    /// Sets the Hessian block of the terminal state to zero.
    pub fn clear_terminal_hessian(&mut self) {
        let start = self.p_block_start[self.horizon];
        let nx = self.nx;
        self.p.nzval[start..start + nx * (nx + 1) / 2].fill(0.0);
    }

    /// Writes the linearised dynamics of knot k: Jacobians and the gap.
    pub fn set_dynamics(&mut self, k: usize, fx: &DMatrix<f64>, fu: &DMatrix<f64>, gap: &[f64]) {
        let (nx, nu) = (self.nx, self.nu);
        let n2 = 2 * nx / 3;
        if k >= 1 {
            for i in 0..n2 {
                for j in 0..n2 {
                    self.eq_vals[self.t_fx[(k * n2 + i) * n2 + j]] = fx[(i, j)];
                }
            }
        }
        for i in 0..n2 {
            for j in 0..nu {
                self.eq_vals[self.t_fu[(k * n2 + i) * nu + j]] = fu[(i, j)];
            }
        }
        for i in 0..nx {
            self.b_eq[k * nx + i] = -gap[i];
        }
    }

    /// Writes the linearised terminal equalities `C dx_T = −c`.
    pub fn set_terminal(&mut self, c: &[f64], jac: &DMatrix<f64>) {
        let nx = self.nx;
        for r in 0..self.n_terminal {
            for j in 0..nx {
                self.eq_vals[self.t_c[r * nx + j]] = jac[(r, j)];
            }
            self.b_eq[self.horizon * nx + r] = -c[r];
        }
    }

    /// Scales the constant terms of the equalities by σ.
    pub fn set_relaxation(&mut self, sigma: f64) {
        self.sigma = sigma;
    }

    /// Bound margins at the iterate `(xs, us)`; with screening, a bound joins the working set
    /// when its margin is at most `fraction` of its range and leaves it beyond 2 × `fraction`.
    pub fn set_iterate(&mut self, xs: &[DVector<f64>], us: &[DVector<f64>], fraction: f64) {
        for (c, b) in self.candidates.iter().enumerate() {
            let w = if b.state {
                xs[b.knot][b.index]
            } else {
                us[b.knot][b.index]
            };
            let m = if b.upper { b.bound - w } else { w - b.bound };
            self.margin[c] = m;
            // hysteresis: join within `fraction` of the range, leave beyond 2 × `fraction`
            if self.screening {
                let keep = if self.selected[c] {
                    m <= 2.0 * fraction * b.range
                } else {
                    m <= fraction * b.range
                };
                if keep != self.selected[c] {
                    self.selected[c] = keep;
                    self.dirty = true;
                }
            }
        }
    }

    /// If the step `d` crosses a left-out bound, adds to the working set every left-out bound
    /// whose margin after the step is below `fraction` of its range, with the same bound at the
    /// knots within `pad`; returns whether a bound was crossed (the QP must be solved again).
    pub fn add_crossed(&mut self, d: &[f64], fraction: f64, pad: usize) -> bool {
        if !self.screening {
            return false;
        }
        let after = |b: &BoundRow, margin: f64| margin - if b.upper { d[b.col] } else { -d[b.col] };
        let crossed = self
            .candidates
            .iter()
            .enumerate()
            .any(|(c, b)| !self.selected[c] && after(b, self.margin[c]) < 0.0);
        if !crossed {
            return false;
        }
        for c in 0..self.candidates.len() {
            let b = self.candidates[c];
            if self.selected[c] || after(&b, self.margin[c]) > fraction * b.range {
                continue;
            }
            for (o, other) in self.candidates.iter().enumerate() {
                if other.state == b.state
                    && other.index == b.index
                    && other.upper == b.upper
                    && other.knot.abs_diff(b.knot) <= pad
                {
                    self.selected[o] = true;
                }
            }
        }
        self.dirty = true;
        true
    }

    /// Rebuilds A, b and the cones for the current working set.
    fn rebuild(&mut self) {
        self.rows.clear();
        self.rows
            .extend((0..self.candidates.len()).filter(|&c| self.selected[c]));
        let n_in = self.rows.len();
        let mut rows = self.eq_rows.clone();
        let mut cols = self.eq_cols.clone();
        let mut vals = self.eq_vals.clone();
        for (r, &c) in self.rows.iter().enumerate() {
            let b = &self.candidates[c];
            rows.push(self.n_eq + r);
            cols.push(b.col);
            vals.push(if b.upper { 1.0 } else { -1.0 });
        }
        let (a, pos) = csc_from_triplets(self.n_eq + n_in, self.n_var, &rows, &cols, &vals);
        self.a = a;
        self.a_pos = pos;
        self.a_pos.truncate(self.eq_vals.len());
        self.b = vec![0.0; self.n_eq + n_in];
        self.cones = vec![SupportedConeT::ZeroConeT(self.n_eq)];
        if n_in > 0 {
            self.cones.push(SupportedConeT::NonnegativeConeT(n_in));
        }
        self.solver = None;
        self.dirty = false;
    }

    /// Sets Clarabel's gap and feasibility tolerances (kept by a re-used solver).
    pub fn set_tolerance(&mut self, tolerance: f64) {
        if self.settings.tol_feas == tolerance {
            return;
        }
        self.settings.tol_gap_abs = tolerance;
        self.settings.tol_gap_rel = tolerance;
        self.settings.tol_feas = tolerance;
        if let Some(s) = &mut self.solver {
            if s.update_settings(self.settings.clone()).is_err() {
                self.solver = None;
            }
        }
    }

    /// Solves the QP with the current data, re-using the Clarabel solver while the working set
    /// (hence the pattern) is unchanged.
    pub fn solve(&mut self) -> QpOutcome {
        let t0 = self.prof.start();
        if self.dirty {
            self.rebuild();
        }
        for (t, &v) in self.eq_vals.iter().enumerate() {
            self.a.nzval[self.a_pos[t]] = v;
        }
        for (b, b1) in self.b.iter_mut().zip(&self.b_eq) {
            *b = self.sigma * b1;
        }
        for (r, &c) in self.rows.iter().enumerate() {
            self.b[self.n_eq + r] = self.margin[c];
        }
        if let Some(s) = &mut self.solver {
            let ok = s.is_data_update_allowed()
                && s.update_P(&self.p.nzval).is_ok()
                && s.update_q(&self.q).is_ok()
                && s.update_A(&self.a.nzval).is_ok()
                && s.update_b(&self.b).is_ok();
            if !ok {
                self.solver = None;
            }
        }
        if self.solver.is_none() {
            match DefaultSolver::new(
                &self.p,
                &self.q,
                &self.a,
                &self.b,
                &self.cones,
                self.settings.clone(),
            ) {
                Ok(s) => self.solver = Some(s),
                Err(_) => {
                    self.prof
                        .stop("QP: pattern, data update, Clarabel set-up", t0);
                    return QpOutcome::Failed;
                }
            }
        }
        self.prof
            .stop("QP: pattern, data update, Clarabel set-up", t0);
        let t0 = self.prof.start();
        let s = self.solver.as_mut().expect("solver");
        s.solve();
        self.prof.stop("QP: Clarabel solve", t0);
        let sol = &s.solution;
        let finite = sol.x.iter().chain(&sol.z).all(|v| v.is_finite());
        match sol.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved if finite => QpOutcome::Solved,
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                QpOutcome::Infeasible
            }
            // the best iterate of a stalled solve is still a usable direction: the line search
            // decides
            SolverStatus::MaxIterations | SolverStatus::InsufficientProgress if finite => {
                QpOutcome::Solved
            }
            _ => QpOutcome::Failed,
        }
    }

    /// Margin of candidate `c` at the current iterate (`ub − w` or `w − lb`).
    pub fn margin(&self, c: usize) -> f64 {
        self.margin[c]
    }

    /// Candidate bounds active at the last solution (rows whose dual exceeds their slack).
    pub fn active_set(&self, out: &mut Vec<usize>) {
        out.clear();
        let s = self.solver.as_ref().expect("solved");
        let (z, sl) = (&s.solution.z[self.n_eq..], &s.solution.s[self.n_eq..]);
        for (r, &c) in self.rows.iter().enumerate() {
            if z[r] > sl[r] {
                out.push(c);
            }
        }
    }

    /// Primal solution `d` and dual `z` of the last solve.
    pub fn solution(&self) -> (&[f64], &[f64]) {
        let s = self.solver.as_ref().expect("solved");
        (&s.solution.x, &s.solution.z)
    }

    /// `Σ z_i s_i` over the inequality rows of the last solve (its complementarity gap).
    pub fn complementarity_gap(&self) -> f64 {
        let s = self.solver.as_ref().expect("solved");
        let (z, sl) = (&s.solution.z[self.n_eq..], &s.solution.s[self.n_eq..]);
        z.iter().zip(sl).map(|(z, s)| (z * s).abs()).sum()
    }
}

/// Offsets of the QP variables: `du_0` at 0, then `(dx_k, du_k)` per knot, `dx_T` last.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Offsets {
    nx: usize,
    nu: usize,
}

impl Offsets {
    /// Offset of `dx_k`, k ≥ 1.
    #[inline]
    pub fn x(&self, k: usize) -> usize {
        self.nu + (k - 1) * (self.nx + self.nu)
    }

    /// Offset of `du_k`.
    #[inline]
    pub fn u(&self, k: usize) -> usize {
        if k == 0 {
            0
        } else {
            self.x(k) + self.nx
        }
    }

    /// (start, size) of Hessian block k: `du_0`; `(dx_k, du_k)`; `dx_T`.
    #[inline]
    pub fn block(&self, k: usize, horizon: usize) -> (usize, usize) {
        if k == 0 {
            (0, self.nu)
        } else if k == horizon {
            (self.x(k), self.nx)
        } else {
            (self.x(k), self.nx + self.nu)
        }
    }
}
