//! Evaluation of an [`OcpProblem`] as a Markovian optimal control problem over the augmented
//! state `x = (q, v, p)` (nx = 3·nv) and control `u = τ` (nu = nv):
//!
//! - dynamics `F(x, u) = (f(q, v, u), u)`: the rigid-body step and `p⁺ = u`;
//! - running cost `l_k(x, u) = dt · Σ_i W[window(k), i] · φ_i(q, v, u, p)` (the previous torque
//!   `p` is the `u_prev` of the features);
//! - terminal equalities `c(x_T) = 0`: `p_frame(q_T)[axis] − value` and, with `rest`, `v_T`;
//! - bounds on `q`, `v` at knots 1…T (knot 0 is fixed) and on `u` at knots 0…T−1.
//!
//! Lagrangian (the sign convention of the multipliers everywhere in moirl):
//! `L = Σ_k l_k + Σ_k λ_{k+1}ᵀ (F(x_k, u_k) − x_{k+1}) + μᵀ c(x_T) + Σ ν·(bounded variable)`,
//! where a bound multiplier ν is ≥ 0 on an active upper bound and ≤ 0 on an active lower one.

use super::problem::OcpProblem;
use super::{KktResidual, Trajectory};
use crate::cost::KnotContext;
use crate::dynamics::{with_literal_nv, DynamicsData, Tangents};
use crate::error::DynamicsError;
use nalgebra::{DMatrix, DVector};
use std::cell::RefCell;

/// Per-thread buffers for evaluating a problem's knots (no allocation per knot).
pub struct ProblemWorkspace {
    dynamics: DynamicsData,
    x_next_qv: Vec<f64>,
    fx_qv: DMatrix<f64>,
    fu_qv: DMatrix<f64>,
    grad: DVector<f64>,
    hess: DMatrix<f64>,
    frame_scratch: RefCell<(DMatrix<f64>, DMatrix<f64>)>,
    jacobian6: DMatrix<f64>,
    /// ∇²(λᵀf) over (q, v, τ) (3nv square), for [`OcpProblem::lagrangian_hessian`].
    hess_dynamics: DMatrix<f64>,
}

/// Everything about running knot k at `(x_k, u_k)`: cost, its gradient and PSD Hessian
/// approximation (the features' Gauss–Newton/PSD curvature), and the dynamics with Jacobians.
#[derive(Clone, Debug)]
pub struct KnotDerivatives {
    /// `l_k`.
    pub cost: f64,
    /// `∂l/∂x` (nx).
    pub lx: DVector<f64>,
    /// `∂l/∂u` (nu).
    pub lu: DVector<f64>,
    /// `∂²l/∂x²` approximation (nx × nx).
    pub lxx: DMatrix<f64>,
    /// `∂²l/∂u∂x` approximation (nu × nx).
    pub lux: DMatrix<f64>,
    /// `∂²l/∂u²` approximation (nu × nu).
    pub luu: DMatrix<f64>,
    /// `x_{k+1} = F(x_k, u_k)`.
    pub x_next: DVector<f64>,
    /// `∂F/∂x` (nx × nx).
    pub fx: DMatrix<f64>,
    /// `∂F/∂u` (nx × nu).
    pub fu: DMatrix<f64>,
}

impl KnotDerivatives {
    /// Zeroed buffers for a problem.
    pub fn new(problem: &OcpProblem) -> Self {
        Self::zeros(problem.nx(), problem.nu())
    }

    /// Zeroed buffers for a state of dimension `nx` and a control of dimension `nu`.
    pub fn zeros(nx: usize, nu: usize) -> Self {
        Self {
            cost: 0.0,
            lx: DVector::zeros(nx),
            lu: DVector::zeros(nu),
            lxx: DMatrix::zeros(nx, nx),
            lux: DMatrix::zeros(nu, nx),
            luu: DMatrix::zeros(nu, nu),
            x_next: DVector::zeros(nx),
            fx: DMatrix::zeros(nx, nx),
            fu: DMatrix::zeros(nx, nu),
        }
    }

    /// Every entry back to zero (the state of [`KnotDerivatives::new`], the sizes kept).
    pub fn zero(&mut self) {
        self.cost = 0.0;
        for x in [&mut self.lx, &mut self.lu, &mut self.x_next] {
            x.as_mut_slice().fill(0.0);
        }
        for x in [
            &mut self.lxx,
            &mut self.lux,
            &mut self.luu,
            &mut self.fx,
            &mut self.fu,
        ] {
            x.as_mut_slice().fill(0.0);
        }
    }
}

/// Multipliers of a candidate solution (see the module doc for the sign convention).
#[derive(Clone, Debug, Default)]
pub struct Multipliers {
    /// Costates λ_1 … λ_T of the dynamics constraints (nx each).
    pub dynamics: Vec<DVector<f64>>,
    /// μ of the terminal equalities.
    pub terminal: Vec<f64>,
    /// Bound multipliers of the states x_1 … x_T (nx each; zero where inactive).
    pub state_bounds: Vec<DVector<f64>>,
    /// Bound multipliers of the controls u_0 … u_{T−1} (nu each).
    pub control_bounds: Vec<DVector<f64>>,
}

/// Where a z = (q, v, u, u_prev) index of the feature derivatives goes: (is state, index).
#[inline]
fn z_target(a: usize, n: usize) -> (bool, usize) {
    match a / n {
        0 => (true, a),
        1 => (true, a),
        2 => (false, a - 2 * n),
        _ => (true, a - n), // u_prev = p at x[2n..3n]
    }
}

/// The dynamics part of a running knot's [`KnotDerivatives`] from the step's `(q, v)` blocks
/// (`n` joints, `x_qv⁺`, `f_x` 2n × 2n, `f_u` 2n × n): `x⁺ = (x_qv⁺, u)`, `F_x = [[f_x, 0],
/// [0, 0]]` and `F_u = [[f_u], [I]]` (the p = u_prev rows and columns of the augmented state),
/// column by column through slices (nalgebra's element iterators cost ~10 instructions an
/// entry). `#[inline(always)]` for `with_literal_nv!`: copies of literal length.
#[inline(always)]
fn augment_dynamics(
    n: usize,
    x_next_qv: &[f64],
    fx_qv: &DMatrix<f64>,
    fu_qv: &DMatrix<f64>,
    u: &[f64],
    out: &mut KnotDerivatives,
) {
    out.x_next.as_mut_slice()[..2 * n].copy_from_slice(&x_next_qv[..2 * n]);
    out.x_next.as_mut_slice()[2 * n..3 * n].copy_from_slice(&u[..n]);
    let nx = 3 * n;
    let (fx, fu) = (out.fx.as_mut_slice(), out.fu.as_mut_slice());
    let (fx_src, fu_src) = (fx_qv.as_slice(), fu_qv.as_slice());
    for j in 0..2 * n {
        let col = &mut fx[j * nx..(j + 1) * nx];
        col[..2 * n].copy_from_slice(&fx_src[j * 2 * n..(j + 1) * 2 * n]);
        col[2 * n..].fill(0.0);
    }
    fx[2 * n * nx..nx * nx].fill(0.0);
    for j in 0..n {
        let col = &mut fu[j * nx..(j + 1) * nx];
        col[..2 * n].copy_from_slice(&fu_src[j * 2 * n..(j + 1) * 2 * n]);
        col[2 * n..].fill(0.0);
        col[2 * n + j] = 1.0;
    }
}

/// Zeroes the feature gradient (4n) and Hessian (4n × 4n) of the knot variables
/// `z = (q, v, u, u_prev)` before the features accumulate into them.
#[inline(always)]
fn clear_cost_derivatives(n: usize, grad: &mut DVector<f64>, hess: &mut DMatrix<f64>) {
    grad.as_mut_slice()[..4 * n].fill(0.0);
    hess.as_mut_slice()[..16 * n * n].fill(0.0);
}

/// The cost part of a running knot's [`KnotDerivatives`] from the features' gradient and
/// Hessian in `z = (q, v, u, u_prev)` (`n` joints): `z → x = (q, v, p = u_prev)` and `u`, by
/// blocks of n, into `l_x`, `l_u`, `l_xx`, `l_ux`, `l_uu` (copies only).
#[inline(always)]
fn split_cost_derivatives(
    n: usize,
    grad: &DVector<f64>,
    hess: &DMatrix<f64>,
    out: &mut KnotDerivatives,
) {
    let zn = 4 * n;
    let (g, h) = (grad.as_slice(), hess.as_slice());
    let z_of_x = |i: usize| if i < 2 * n { i } else { i + n };
    let (lx, lu) = (out.lx.as_mut_slice(), out.lu.as_mut_slice());
    lx[..2 * n].copy_from_slice(&g[..2 * n]);
    lx[2 * n..3 * n].copy_from_slice(&g[3 * n..4 * n]);
    lu[..n].copy_from_slice(&g[2 * n..3 * n]);
    let (lxx, lux, luu) = (
        out.lxx.as_mut_slice(),
        out.lux.as_mut_slice(),
        out.luu.as_mut_slice(),
    );
    for j in 0..3 * n {
        let hj = &h[z_of_x(j) * zn..(z_of_x(j) + 1) * zn];
        let lxx_j = &mut lxx[j * 3 * n..(j + 1) * 3 * n];
        lxx_j[..2 * n].copy_from_slice(&hj[..2 * n]);
        lxx_j[2 * n..].copy_from_slice(&hj[3 * n..]);
        lux[j * n..(j + 1) * n].copy_from_slice(&hj[2 * n..3 * n]);
    }
    for j in 0..n {
        let hj = &h[(2 * n + j) * zn..(2 * n + j + 1) * zn];
        luu[j * n..(j + 1) * n].copy_from_slice(&hj[2 * n..3 * n]);
    }
}

impl OcpProblem {
    /// Joint coordinates nv.
    pub fn nv(&self) -> usize {
        self.q0.len()
    }

    /// Augmented state dimension `3·nv`: `(q, v, p)`.
    pub fn nx(&self) -> usize {
        3 * self.nv()
    }

    /// Control dimension `nv`.
    pub fn nu(&self) -> usize {
        self.nv()
    }

    /// Number of terminal equalities: one per constrained coordinate, plus nv with `rest`.
    pub fn n_terminal(&self) -> usize {
        self.target.axes.len() + if self.target.rest { self.nv() } else { 0 }
    }

    /// Allocates the buffers one thread needs.
    pub fn create_workspace(&self) -> ProblemWorkspace {
        let n = self.nv();
        ProblemWorkspace {
            dynamics: self.dynamics.create_data(),
            x_next_qv: vec![0.0; 2 * n],
            fx_qv: DMatrix::zeros(2 * n, 2 * n),
            fu_qv: DMatrix::zeros(2 * n, n),
            grad: DVector::zeros(4 * n),
            hess: DMatrix::zeros(4 * n, 4 * n),
            frame_scratch: KnotContext::new_frame_scratch(n),
            jacobian6: DMatrix::zeros(6, n),
            hess_dynamics: DMatrix::zeros(3 * n, 3 * n),
        }
    }

    /// Initial guess of the study: `xs = x0` repeated, `us = g(q0)` repeated.
    pub fn initial_guess(&self) -> Trajectory {
        let x0 = DVector::from_vec(self.initial_state());
        let u = DVector::from_column_slice(&self.u_init);
        Trajectory {
            xs: vec![x0; self.horizon + 1],
            us: vec![u; self.horizon],
        }
    }

    fn cost_weight(&self, k: usize, i: usize) -> f64 {
        self.dynamics.dt() * self.weights.weight(k, self.horizon, i)
    }

    /// Running knot k: writes `F(x, u)` to `x_next` and returns `l_k(x, u)`.
    pub fn calc(
        &self,
        ws: &mut ProblemWorkspace,
        k: usize,
        x: &[f64],
        u: &[f64],
        x_next: &mut [f64],
    ) -> Result<f64, DynamicsError> {
        let n = self.nv();
        self.dynamics
            .step(&mut ws.dynamics, &x[..2 * n], u, &mut ws.x_next_qv)?;
        x_next[..2 * n].copy_from_slice(&ws.x_next_qv);
        x_next[2 * n..].copy_from_slice(u);
        let model = self.dynamics.model();
        let (q, v, p) = (&x[..n], &x[n..2 * n], &x[2 * n..3 * n]);
        let ctx = KnotContext {
            model,
            data: &ws.dynamics.knot,
            q,
            v,
            u,
            u_prev: p,
            dt: self.dynamics.dt(),
            frame_scratch: &ws.frame_scratch,
        };
        let mut cost = 0.0;
        for (i, f) in self.features.features.iter().enumerate() {
            let w = self.cost_weight(k, i);
            if w != 0.0 {
                cost += w * f.value(&ctx);
            }
        }
        Ok(cost)
    }

    /// Running knot k with all derivatives (dynamics Jacobians, cost gradient and PSD Hessian).
    pub fn calc_diff(
        &self,
        ws: &mut ProblemWorkspace,
        k: usize,
        x: &[f64],
        u: &[f64],
        out: &mut KnotDerivatives,
    ) -> Result<(), DynamicsError> {
        let n = self.nv();
        let ProblemWorkspace {
            dynamics,
            x_next_qv,
            fx_qv,
            fu_qv,
            grad,
            hess,
            frame_scratch,
            ..
        } = ws;
        self.dynamics
            .step_derivatives(dynamics, &x[..2 * n], u, x_next_qv, fx_qv, fu_qv)?;
        with_literal_nv!(n, augment_dynamics(n, x_next_qv, fx_qv, fu_qv, u, out));
        let model = self.dynamics.model();
        let (q, v, p) = (&x[..n], &x[n..2 * n], &x[2 * n..3 * n]);
        let ctx = KnotContext {
            model,
            data: &dynamics.knot,
            q,
            v,
            u,
            u_prev: p,
            dt: self.dynamics.dt(),
            frame_scratch,
        };
        with_literal_nv!(n, clear_cost_derivatives(n, grad, hess));
        let mut cost = 0.0;
        for (i, f) in self.features.features.iter().enumerate() {
            let w = self.cost_weight(k, i);
            if w != 0.0 {
                cost += w * f.accumulate_derivatives(&ctx, w, grad, hess);
            }
        }
        out.cost = cost;
        with_literal_nv!(n, split_cost_derivatives(n, grad, hess, out));
        Ok(())
    }

    /// Exact Lagrangian Hessian of running knot k at `(x, u)` into `h` ((nx+nu)², order
    /// (x, u) = (q, v, p, u)): `∇²(l_k + λᵀF)` with `lam = λ_{k+1}` (nx), i.e. the features'
    /// curvature of `base` (the [`OcpProblem::calc_diff`] at `(x, u)`) plus each feature's
    /// [`crate::cost::Feature::accumulate_curvature_correction`] plus the dynamics' `λᵀ∇²F`
    /// ([`crate::dynamics::Dynamics::add_step_hessian`]; the `p⁺ = u` part of F is linear).
    /// Returns `Ok(false)`, `h` unspecified, if a feature or the dynamics have no exact second
    /// derivatives (the caller then differences the gradients).
    #[allow(clippy::too_many_arguments)]
    pub fn lagrangian_hessian(
        &self,
        ws: &mut ProblemWorkspace,
        k: usize,
        x: &[f64],
        u: &[f64],
        lam: &[f64],
        base: &KnotDerivatives,
        h: &mut DMatrix<f64>,
    ) -> Result<bool, DynamicsError> {
        let n = self.nv();
        let ProblemWorkspace {
            dynamics,
            x_next_qv,
            hess,
            frame_scratch,
            hess_dynamics,
            ..
        } = ws;
        hess_dynamics.fill(0.0);
        if !self.dynamics.add_step_hessian(
            dynamics,
            &x[..2 * n],
            u,
            &lam[..2 * n],
            hess_dynamics,
        )? {
            return Ok(false);
        }
        // the f64 knot quantities the features read
        self.dynamics.step(dynamics, &x[..2 * n], u, x_next_qv)?;
        let Some(tangents) = dynamics.tangents.as_ref() else {
            return Ok(false);
        };
        let ctx = KnotContext {
            model: self.dynamics.model(),
            data: &dynamics.knot,
            q: &x[..n],
            v: &x[n..2 * n],
            u,
            u_prev: &x[2 * n..3 * n],
            dt: self.dynamics.dt(),
            frame_scratch,
        };
        hess.fill(0.0);
        for (i, f) in self.features.features.iter().enumerate() {
            let w = self.cost_weight(k, i);
            if w != 0.0 && !f.accumulate_curvature_correction(&ctx, tangents, w, hess) {
                return Ok(false);
            }
        }
        // (x, u) = (q, v, p, u) index → z = (q, v, u, u_prev) index, and → (q, v, τ) of F
        let z_of = |i: usize| match i / n {
            0 | 1 => i,
            2 => i + n,
            _ => i - n,
        };
        let f_of = |i: usize| match i / n {
            0 | 1 => Some(i),
            2 => None,
            _ => Some(i - n),
        };
        let nx = 3 * n;
        for j in 0..4 * n {
            for i in 0..4 * n {
                let curvature = match (i < nx, j < nx) {
                    (true, true) => base.lxx[(i, j)],
                    (false, true) => base.lux[(i - nx, j)],
                    (true, false) => base.lux[(j - nx, i)],
                    (false, false) => base.luu[(i - nx, j - nx)],
                };
                let dynamics = match (f_of(i), f_of(j)) {
                    (Some(a), Some(b)) => hess_dynamics[(a, b)],
                    _ => 0.0,
                };
                h[(i, j)] = curvature + hess[(z_of(i), z_of(j))] + dynamics;
            }
        }
        Ok(true)
    }

    /// Exact Hessian of `μᵀc(x)` at the terminal state into `h` (nx × nx): the target rows
    /// give `∇²(Σ_r μ_r p_{axis_r}(q))` on the q block (dual-number derivatives of the frame
    /// Jacobian), the `v_T = 0` rows are linear.
    pub fn terminal_hessian(
        &self,
        ws: &mut ProblemWorkspace,
        x: &[f64],
        mu: &[f64],
        h: &mut DMatrix<f64>,
    ) {
        let n = self.nv();
        let model = self.dynamics.model();
        let mut w = [0.0; 3];
        for (&axis, m) in self.target.axes.iter().zip(mu) {
            w[axis] += m;
        }
        h.fill(0.0);
        let tangents = ws
            .dynamics
            .tangents
            .get_or_insert_with(|| Tangents::new(model));
        // the q block of h is its top-left n × n
        model.add_frame_position_hessian(tangents, &x[..n], self.target.frame_id, &w, h);
    }

    /// Per-feature gradients of a running knot: column i of `out` ((nx + nu) × N_Φ, rows in the
    /// order (x, u)) is `dt · ∇φ_i(x, u)`, the derivative of the knot's gradient with respect to
    /// the raw weight `W[window(k), i]` (the cost is `dt Σ_i W φ_i`, linear in the weights).
    /// Call it right after [`OcpProblem::calc_diff`] at the same `(x, u)` with the same
    /// workspace: it reads the knot's dynamics quantities and derivatives `calc_diff` left there.
    pub(crate) fn feature_gradients_after_calc_diff(
        &self,
        ws: &mut ProblemWorkspace,
        x: &[f64],
        u: &[f64],
        out: &mut DMatrix<f64>,
    ) {
        let n = self.nv();
        let ProblemWorkspace {
            dynamics,
            grad,
            hess,
            frame_scratch,
            ..
        } = ws;
        let ctx = KnotContext {
            model: self.dynamics.model(),
            data: &dynamics.knot,
            q: &x[..n],
            v: &x[n..2 * n],
            u,
            u_prev: &x[2 * n..3 * n],
            dt: self.dynamics.dt(),
            frame_scratch,
        };
        out.fill(0.0);
        for (i, f) in self.features.features.iter().enumerate() {
            grad.fill(0.0);
            f.accumulate_derivatives(&ctx, self.dynamics.dt(), grad, hess);
            for a in 0..4 * n {
                let (is_state, at) = z_target(a, n);
                let row = if is_state { at } else { 3 * n + at };
                out[(row, i)] += grad[a];
            }
        }
    }

    /// Terminal equalities `c(x_T)` into `c` (length [`OcpProblem::n_terminal`]) and, if asked,
    /// their Jacobian (n_terminal × nx).
    pub fn terminal_constraint(
        &self,
        ws: &mut ProblemWorkspace,
        x: &[f64],
        c: &mut [f64],
        jacobian: Option<&mut DMatrix<f64>>,
    ) {
        let n = self.nv();
        let model = self.dynamics.model();
        let data = &mut ws.dynamics.knot;
        model.forward_kinematics(data, &x[..n]);
        let p = model.frame_position(data, self.target.frame_id);
        let m = self.target.axes.len();
        for (r, (&axis, &value)) in self.target.axes.iter().zip(&self.target.values).enumerate() {
            c[r] = p[axis] - value;
        }
        if self.target.rest {
            c[m..m + n].copy_from_slice(&x[n..2 * n]);
        }
        if let Some(jac) = jacobian {
            jac.fill(0.0);
            model.frame_jacobian(data, self.target.frame_id, &mut ws.jacobian6);
            for (r, &axis) in self.target.axes.iter().enumerate() {
                for j in 0..n {
                    jac[(r, j)] = ws.jacobian6[(axis, j)];
                }
            }
            if self.target.rest {
                for i in 0..n {
                    jac[(m + i, n + i)] = 1.0;
                }
            }
        }
    }

    /// Lower and upper bounds of the augmented state at knots 1…T (p unbounded).
    pub fn state_bounds(&self) -> (DVector<f64>, DVector<f64>) {
        let n = self.nv();
        let b = &self.bounds;
        let lower = DVector::from_iterator(
            3 * n,
            b.q_lower
                .iter()
                .copied()
                .chain(b.v_max.iter().map(|v| -v))
                .chain(std::iter::repeat_n(f64::NEG_INFINITY, n)),
        );
        let upper = DVector::from_iterator(
            3 * n,
            b.q_upper
                .iter()
                .copied()
                .chain(b.v_max.iter().copied())
                .chain(std::iter::repeat_n(f64::INFINITY, n)),
        );
        (lower, upper)
    }

    /// Lower and upper control bounds `∓tau_max`.
    pub fn control_bounds(&self) -> (DVector<f64>, DVector<f64>) {
        let t = DVector::from_column_slice(&self.bounds.tau_max);
        (-t.clone(), t)
    }

    /// States from `x_0` under the controls `us` (`xs[k+1] = F(xs[k], us[k])`).
    pub fn rollout(
        &self,
        ws: &mut ProblemWorkspace,
        us: &[DVector<f64>],
    ) -> Result<Vec<DVector<f64>>, DynamicsError> {
        let mut xs = Vec::with_capacity(us.len() + 1);
        xs.push(DVector::from_vec(self.initial_state()));
        let mut next = DVector::zeros(self.nx());
        for (k, u) in us.iter().enumerate() {
            self.calc(ws, k, xs[k].as_slice(), u.as_slice(), next.as_mut_slice())?;
            xs.push(next.clone());
        }
        Ok(xs)
    }

    /// Total cost `Σ_k l_k(x_k, u_k)` of a trajectory (no terminal cost).
    pub fn total_cost(
        &self,
        ws: &mut ProblemWorkspace,
        traj: &Trajectory,
    ) -> Result<f64, DynamicsError> {
        let mut next = vec![0.0; self.nx()];
        let mut total = 0.0;
        for k in 0..self.horizon {
            total += self.calc(
                ws,
                k,
                traj.xs[k].as_slice(),
                traj.us[k].as_slice(),
                &mut next,
            )?;
        }
        Ok(total)
    }

    /// KKT residual of a candidate `(traj, multipliers)`: ∞-norms of the Lagrangian gradient
    /// w.r.t. `(x_1…x_T, u_0…u_{T−1})`, of the dynamics gaps `F(x_k, u_k) − x_{k+1}` (and
    /// `x_0 − x̄_0`), and of the violation of the terminal equalities and bounds.
    pub fn kkt_residual(
        &self,
        ws: &mut ProblemWorkspace,
        traj: &Trajectory,
        multipliers: &Multipliers,
    ) -> Result<KktResidual, DynamicsError> {
        self.kkt_residual_inner(ws, traj, multipliers, None)
    }

    /// [`OcpProblem::kkt_residual`] from knot derivatives already evaluated at `traj`:
    /// `knots[k]` the [`OcpProblem::calc_diff`] of knot k at `(x_k, u_k)` (only `x_next`, `l_x`,
    /// `l_u`, `F_x`, `F_u` are read), so no knot is evaluated again; the same residual to the
    /// bit, `calc_diff` being deterministic.
    pub fn kkt_residual_from_knots(
        &self,
        ws: &mut ProblemWorkspace,
        traj: &Trajectory,
        multipliers: &Multipliers,
        knots: &[KnotDerivatives],
    ) -> Result<KktResidual, DynamicsError> {
        assert_eq!(
            knots.len(),
            self.horizon,
            "one KnotDerivatives per running knot"
        );
        self.kkt_residual_inner(ws, traj, multipliers, Some(knots))
    }

    fn kkt_residual_inner(
        &self,
        ws: &mut ProblemWorkspace,
        traj: &Trajectory,
        multipliers: &Multipliers,
        knots: Option<&[KnotDerivatives]>,
    ) -> Result<KktResidual, DynamicsError> {
        let (nx, horizon) = (self.nx(), self.horizon);
        let mut own = None;
        let mut stationarity: f64 = 0.0;
        let mut gaps: f64 = 0.0;
        let x0 = self.initial_state();
        for (a, b) in traj.xs[0].iter().zip(&x0) {
            gaps = gaps.max((a - b).abs());
        }
        let (xl, xu) = self.state_bounds();
        let (ul, uu) = self.control_bounds();
        let mut violation: f64 = 0.0;
        let nu = self.nu();
        let zero_x = DVector::zeros(nx);
        fn get(v: &[DVector<f64>], k: usize, n: usize) -> Option<&[f64]> {
            v.get(k).map(|x| &x.as_slice()[..n])
        }
        let mut gx = vec![0.0; nx];
        let mut gu = vec![0.0; nu];
        for k in 0..horizon {
            let kd: &KnotDerivatives = match knots {
                Some(knots) => &knots[k],
                None => {
                    let kd = own.get_or_insert_with(|| KnotDerivatives::new(self));
                    self.calc_diff(ws, k, traj.xs[k].as_slice(), traj.us[k].as_slice(), kd)?;
                    kd
                }
            };
            let lam_next = get(&multipliers.dynamics, k, nx).unwrap_or(zero_x.as_slice());
            for (i, x) in traj.xs[k + 1].iter().enumerate() {
                gaps = gaps.max((kd.x_next[i] - x).abs());
            }
            // ∂L/∂u_k = l_u + F_uᵀ λ_{k+1} + ν_u
            for (j, g) in gu.iter_mut().enumerate() {
                *g = kd.lu[j]
                    + kd.fu
                        .column(j)
                        .iter()
                        .zip(lam_next)
                        .map(|(a, b)| a * b)
                        .sum::<f64>();
            }
            if let Some(nu_u) = get(&multipliers.control_bounds, k, nu) {
                gu.iter_mut().zip(nu_u).for_each(|(g, n)| *g += n);
            }
            stationarity = gu.iter().fold(stationarity, |s, g| s.max(g.abs()));
            if k > 0 {
                // ∂L/∂x_k = l_x + F_xᵀ λ_{k+1} − λ_k + ν_x
                for (j, g) in gx.iter_mut().enumerate() {
                    *g = kd.lx[j]
                        + kd.fx
                            .column(j)
                            .iter()
                            .zip(lam_next)
                            .map(|(a, b)| a * b)
                            .sum::<f64>();
                }
                if let Some(lam) = get(&multipliers.dynamics, k - 1, nx) {
                    gx.iter_mut().zip(lam).for_each(|(g, l)| *g -= l);
                }
                if let Some(nu_x) = get(&multipliers.state_bounds, k - 1, nx) {
                    gx.iter_mut().zip(nu_x).for_each(|(g, n)| *g += n);
                }
                stationarity = gx.iter().fold(stationarity, |s, g| s.max(g.abs()));
            }
            for i in 0..self.nu() {
                let u = traj.us[k][i];
                violation = violation.max(ul[i] - u).max(u - uu[i]);
            }
        }
        for k in 1..=horizon {
            for i in 0..nx {
                let x = traj.xs[k][i];
                violation = violation.max(xl[i] - x).max(x - xu[i]);
            }
        }
        // ∂L/∂x_T = −λ_T + C_xᵀ μ + ν_x,T
        let m = self.n_terminal();
        let mut c = vec![0.0; m];
        let mut jac = DMatrix::zeros(m, nx);
        self.terminal_constraint(ws, traj.xs[horizon].as_slice(), &mut c, Some(&mut jac));
        let mu = DVector::from_iterator(
            m,
            (0..m).map(|i| multipliers.terminal.get(i).copied().unwrap_or(0.0)),
        );
        let mut gx = jac.transpose() * mu;
        if let Some(lam) = get(&multipliers.dynamics, horizon - 1, nx) {
            gx.iter_mut().zip(lam).for_each(|(g, l)| *g -= l);
        }
        if let Some(nu_x) = get(&multipliers.state_bounds, horizon - 1, nx) {
            gx.iter_mut().zip(nu_x).for_each(|(g, n)| *g += n);
        }
        stationarity = stationarity.max(gx.amax());
        violation = c.iter().fold(violation, |v, ci| v.max(ci.abs()));
        Ok(KktResidual {
            stationarity,
            dynamics: gaps,
            constraints: violation.max(0.0),
        })
    }
}
