//! Exact Lagrangian curvature per knot, shared by the SQP solver (its exact-Hessian steps) and the
//! solution sensitivities: analytic where the features and the dynamics provide second
//! derivatives ([`OcpProblem::lagrangian_hessian`], [`OcpProblem::terminal_hessian`]: every
//! built-in feature, semi-implicit Euler), otherwise by differences of the exact Lagrangian
//! gradient as follows.
//!
//! The Lagrangian (module doc of `evaluation`) is a sum of per-knot terms
//! `l_k(x_k, u_k) + λ_{k+1}ᵀ F(x_k, u_k)` plus `μᵀ c(x_T)` plus terms linear in the variables, so
//! its Hessian is block diagonal with one `(x_k, u_k)` block per running knot and one `x_T`
//! block. Column j of a block is `(g(z + h_j e_j) − g(z)) / h_j` (forward) or
//! `(g(z + h_j e_j) − g(z − h_j e_j)) / 2h_j` (central) with
//! `g = (l_x + F_xᵀλ_{k+1}, l_u + F_uᵀλ_{k+1})` (or `C_xᵀμ` at the terminal knot) and
//! `h_j = step · (1 + |z_j|)`; the block is symmetrised. The blocks are indefinite in general
//! (the dynamics curvature `λᵀ∇²F`).

use super::{KnotDerivatives, OcpProblem, ProblemWorkspace};
use crate::error::DynamicsError;
use nalgebra::{DMatrix, DVector};

/// Which columns of a knot block are differenced, and how.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct CurvatureScheme {
    /// Central instead of forward differences (twice the evaluations, error O(h²)).
    pub central: bool,
    /// Also the `x_0` columns of knot 0 (the SQP solver needs only the u block there: `x_0` is
    /// fixed; the sensitivities to the start posture need the `u_0 x_0` block).
    pub start_state: bool,
    /// Also the previous-torque (`p`) columns. Without, they are taken from the features'
    /// curvature (the augmented dynamics do not depend on p), which is exact for features
    /// quadratic in the previous torque, as `torque_change`, and saves 2·nv evaluations.
    pub previous_torque: bool,
}

/// Scratch buffers for the finite-difference curvature of one problem.
pub(crate) struct Curvature {
    scheme: CurvatureScheme,
    /// Whether the analytic Hessian is still tried (false once a knot had none: a plugin
    /// feature without exact second derivatives, or RK4).
    exact: bool,
    xp: Vec<f64>,
    up: Vec<f64>,
    kd: KnotDerivatives,
    g0: Vec<f64>,
    g1: Vec<f64>,
    g2: Vec<f64>,
}

/// `g = (l_x + F_xᵀλ, l_u + F_uᵀλ)`.
pub(crate) fn lagrangian_gradient(kd: &KnotDerivatives, lam: &DVector<f64>, g: &mut [f64]) {
    let nx = kd.lx.len();
    for j in 0..nx {
        g[j] = kd.lx[j] + kd.fx.column(j).dot(lam);
    }
    for j in 0..kd.lu.len() {
        g[nx + j] = kd.lu[j] + kd.fu.column(j).dot(lam);
    }
}

impl Curvature {
    /// Changes whether the previous-torque columns are differenced (see
    /// [`CurvatureScheme::previous_torque`]), e.g. per knot.
    pub fn set_previous_torque(&mut self, difference: bool) {
        self.scheme.previous_torque = difference;
    }

    /// Buffers for `problem`, differencing as `scheme` says.
    pub fn new(problem: &OcpProblem, scheme: CurvatureScheme) -> Self {
        let (nx, nu) = (problem.nx(), problem.nu());
        let s = nx + nu;
        Self {
            scheme,
            exact: true,
            xp: vec![0.0; nx],
            up: vec![0.0; nu],
            kd: KnotDerivatives::new(problem),
            g0: vec![0.0; s],
            g1: vec![0.0; s],
            g2: vec![0.0; s],
        }
    }

    /// The gradient `g` at `(x, u)` with entry j moved by `delta` (into `g`).
    #[allow(clippy::too_many_arguments)]
    fn shifted_gradient(
        &mut self,
        problem: &OcpProblem,
        ws: &mut ProblemWorkspace,
        k: usize,
        x: &[f64],
        u: &[f64],
        lam: &DVector<f64>,
        j: usize,
        delta: f64,
        second: bool,
    ) -> Result<(), DynamicsError> {
        let nx = x.len();
        self.xp.copy_from_slice(x);
        self.up.copy_from_slice(u);
        if j < nx {
            self.xp[j] += delta;
        } else {
            self.up[j - nx] += delta;
        }
        problem.calc_diff(ws, k, &self.xp, &self.up, &mut self.kd)?;
        let g = if second { &mut self.g2 } else { &mut self.g1 };
        lagrangian_gradient(&self.kd, lam, g);
        Ok(())
    }

    /// Lagrangian Hessian of running knot k at `(x, u)` with costate `lam = λ_{k+1}` into `h`
    /// ((nx+nu)², order (x, u)); `base` holds the derivatives at `(x, u)`. At k = 0 without
    /// [`CurvatureScheme::start_state`] only the u block is computed, the rest is zero.
    #[allow(clippy::too_many_arguments)]
    pub fn running(
        &mut self,
        problem: &OcpProblem,
        ws: &mut ProblemWorkspace,
        k: usize,
        x: &[f64],
        u: &[f64],
        lam: &DVector<f64>,
        base: &KnotDerivatives,
        step: f64,
        h: &mut DMatrix<f64>,
    ) -> Result<(), DynamicsError> {
        let nx = x.len();
        let s = nx + u.len();
        let p = 2 * nx / 3..nx;
        let j0 = if k == 0 && !self.scheme.start_state {
            nx
        } else {
            0
        };
        if self.exact {
            if problem.lagrangian_hessian(ws, k, x, u, lam.as_slice(), base, h)? {
                for i in 0..j0 {
                    h.row_mut(i).fill(0.0);
                    h.column_mut(i).fill(0.0);
                }
                symmetrise(h);
                return Ok(());
            }
            self.exact = false;
        }
        lagrangian_gradient(base, lam, &mut self.g0);
        h.fill(0.0);
        for j in j0..s {
            if p.contains(&j) && !self.scheme.previous_torque {
                // ∂²l/∂(x, u)∂p from the feature curvature
                for i in 0..nx {
                    h[(i, j)] = base.lxx[(i, j)];
                }
                for i in 0..s - nx {
                    h[(nx + i, j)] = base.lux[(i, j)];
                }
                continue;
            }
            let z0 = if j < nx { x[j] } else { u[j - nx] };
            // the step as represented in floating point
            let hj = (z0 + step * (1.0 + z0.abs())) - z0;
            self.shifted_gradient(problem, ws, k, x, u, lam, j, hj, false)?;
            if self.scheme.central {
                self.shifted_gradient(problem, ws, k, x, u, lam, j, -hj, true)?;
                for i in j0..s {
                    h[(i, j)] = (self.g1[i] - self.g2[i]) / (2.0 * hj);
                }
            } else {
                for i in j0..s {
                    h[(i, j)] = (self.g1[i] - self.g0[i]) / hj;
                }
            }
        }
        symmetrise(h);
        Ok(())
    }

    /// Hessian of `μᵀc(x)` at the terminal state into `h` (nx × nx), analytic
    /// ([`OcpProblem::terminal_hessian`]).
    pub fn terminal(
        &mut self,
        problem: &OcpProblem,
        ws: &mut ProblemWorkspace,
        x: &[f64],
        mu: &[f64],
        h: &mut DMatrix<f64>,
    ) {
        problem.terminal_hessian(ws, x, mu, h);
        symmetrise(h);
    }
}

/// `h ← (h + hᵀ)/2`.
fn symmetrise(h: &mut DMatrix<f64>) {
    let s = h.nrows();
    for i in 0..s {
        for j in 0..i {
            let m = 0.5 * (h[(i, j)] + h[(j, i)]);
            h[(i, j)] = m;
            h[(j, i)] = m;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DVector;

    fn problem(integrator: &str) -> OcpProblem {
        crate::ocp::arm_test_problem(integrator, 20)
    }

    /// The analytic blocks against the finite-difference fallback (central differences), and
    /// the fallback taken where the dynamics have no second derivatives (RK4).
    #[test]
    fn analytic_blocks_equal_the_difference_fallback() {
        let scheme = CurvatureScheme {
            central: true,
            start_state: true,
            previous_torque: true,
        };
        for integrator in ["semi_implicit_euler", "rk4"] {
            let p = problem(integrator);
            let (nx, nu) = (p.nx(), p.nu());
            let mut ws = p.create_workspace();
            let mut kd = KnotDerivatives::new(&p);
            let us: Vec<DVector<f64>> = (0..p.horizon)
                .map(|k| {
                    let s = (0.3 * k as f64).sin();
                    DVector::from_fn(nu, |i, _| p.u_init[i] + 2.0 * s * (1.0 + i as f64))
                })
                .collect();
            let xs = p.rollout(&mut ws, &us).unwrap();
            let (mut analytic, mut fallback) =
                (Curvature::new(&p, scheme), Curvature::new(&p, scheme));
            fallback.exact = false;
            let (mut h1, mut h2) = (
                DMatrix::zeros(nx + nu, nx + nu),
                DMatrix::zeros(nx + nu, nx + nu),
            );
            for k in [0, 7, 19] {
                let lam = DVector::from_fn(nx, |i, _| ((k + 3 * i) as f64).cos());
                let (x, u) = (xs[k].as_slice(), us[k].as_slice());
                p.calc_diff(&mut ws, k, x, u, &mut kd).unwrap();
                analytic
                    .running(&p, &mut ws, k, x, u, &lam, &kd, 1e-6, &mut h1)
                    .unwrap();
                fallback
                    .running(&p, &mut ws, k, x, u, &lam, &kd, 1e-6, &mut h2)
                    .unwrap();
                let err = (&h1 - &h2).amax();
                assert!(
                    err <= 1e-6 * (1.0 + h2.amax()),
                    "{integrator}, knot {k}: error {err:.2e}\nanalytic {h1}\nfallback {h2}"
                );
                assert!(h1.iter().all(|v| v.is_finite()));
            }
            assert_eq!(analytic.exact, integrator != "rk4", "{integrator}");
        }
    }
}
