//! Time integration of rigid-body dynamics into a discrete [`Dynamics`].
//!
//! Continuous dynamics `ẋ = F(x, u) = (v, FD(q, v, u))`; two integrators with zero-order-hold
//! controls:
//! - semi-implicit (symplectic) Euler, Crocoddyl's `IntegratedActionModelEuler`:
//!   `a = FD(q, v, u)`, `v⁺ = v + a·dt`, `q⁺ = q + v⁺·dt`;
//! - classical fourth-order Runge–Kutta on `F`.

use super::data::Data;
use super::derivatives::Tangents;
use super::model::Model;
use super::Dynamics;
use crate::error::{DynamicsError, ModelError};
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// The time-integration scheme.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Integrator {
    /// `v⁺ = v + FD(q, v, u)·dt`, `q⁺ = q + v⁺·dt` (first order, symplectic).
    #[default]
    SemiImplicitEuler,
    /// Classical RK4 on `ẋ = (v, FD(q, v, u))` (fourth order).
    Rk4,
}

/// Per-thread buffers of a [`RigidBodyDynamics`].
#[derive(Clone, Debug)]
pub struct DynamicsData {
    /// Rigid-body quantities at the knot `(q, v, u)` after the last step.
    pub knot: Data<f64>,
    /// Dual-number tangents at the knot after [`Dynamics::add_step_hessian`] (allocated by its
    /// first call).
    pub tangents: Option<Tangents>,
    stage: Data<f64>,
    xs: Vec<f64>,
    k: [Vec<f64>; 4],
    kx: [DMatrix<f64>; 4],
    ku: [DMatrix<f64>; 4],
    dxs: DMatrix<f64>,
    dus: DMatrix<f64>,
    /// Set by [`DynamicsData::use_general_algorithms`] (applied to `tangents` when allocated).
    general: bool,
}

impl DynamicsData {
    /// Makes every evaluation with these buffers (steps, Jacobians and the tangents of
    /// [`Dynamics::add_step_hessian`]) use the general (3-D) rigid-body algorithms, also where
    /// the model is a planar serial chain ([`Data::use_general_algorithms`]): the same results
    /// to round-off, for comparisons and benchmarks.
    pub fn use_general_algorithms(&mut self) {
        self.general = true;
        self.knot.use_general_algorithms();
        self.stage.use_general_algorithms();
        if let Some(t) = self.tangents.as_mut() {
            t.use_general_algorithms();
        }
    }
}

/// Discrete rigid-body dynamics: a model, a time step `dt` (s) and an integrator.
/// State `x = (q, v)`, control `u = τ`.
#[derive(Clone, Debug)]
pub struct RigidBodyDynamics {
    /// The rigid-body model.
    pub model: Arc<Model>,
    /// Time step (s).
    pub dt: f64,
    /// The integration scheme.
    pub integrator: Integrator,
}

impl RigidBodyDynamics {
    /// Wraps `model` with time step `dt` (s, finite and > 0) and `integrator`.
    pub fn new(model: Arc<Model>, dt: f64, integrator: Integrator) -> Result<Self, ModelError> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(ModelError::invalid(
                "dynamics",
                "dt",
                format!("{dt} is not a positive time step (s)"),
            ));
        }
        Ok(Self {
            model,
            dt,
            integrator,
        })
    }

    /// Lengths of every argument of a step (an error names the wrong one).
    fn check_dimensions(
        &self,
        x: &[f64],
        u: &[f64],
        x_next: &[f64],
        jac: Option<(&DMatrix<f64>, &DMatrix<f64>)>,
    ) -> Result<(), DynamicsError> {
        let n = self.model.nv();
        let check = |what, expected, got| {
            if expected == got {
                Ok(())
            } else {
                Err(DynamicsError::Dimension {
                    what,
                    expected,
                    got,
                })
            }
        };
        check("x", 2 * n, x.len())?;
        check("u", n, u.len())?;
        check("x_next", 2 * n, x_next.len())?;
        if let Some((fx, fu)) = jac {
            check("fx rows", 2 * n, fx.nrows())?;
            check("fx cols", 2 * n, fx.ncols())?;
            check("fu rows", 2 * n, fu.nrows())?;
            check("fu cols", n, fu.ncols())?;
        }
        Ok(())
    }

    fn forward(
        &self,
        data: &mut Data<f64>,
        x: &[f64],
        u: &[f64],
        derivatives: bool,
    ) -> Result<(), DynamicsError> {
        let n = self.model.nv();
        let (q, v) = x.split_at(n);
        let ok = if derivatives {
            self.model.forward_dynamics_derivatives(data, q, v, u)
        } else {
            self.model.forward_dynamics(data, q, v, u)
        };
        if ok {
            Ok(())
        } else {
            Err(DynamicsError::SingularMassMatrix)
        }
    }

    /// One RK4 stage: `k = F(x_s, u)` and, with derivatives, `K_x = F_x(x_s)·dx_s/dx`,
    /// `K_u = F_x(x_s)·dx_s/du + F_u(x_s)` where `F_x = [[0, I], [∂a/∂q, ∂a/∂v]]`,
    /// `F_u = [[0], [M⁻¹]]`.
    #[allow(clippy::too_many_arguments)]
    fn rk4_stage(
        &self,
        rb: &mut Data<f64>,
        xs: &[f64],
        u: &[f64],
        k: &mut [f64],
        dxs: &DMatrix<f64>,
        dus: &DMatrix<f64>,
        kx: &mut DMatrix<f64>,
        ku: &mut DMatrix<f64>,
        derivatives: bool,
    ) -> Result<(), DynamicsError> {
        let n = self.model.nv();
        self.forward(rb, xs, u, derivatives)?;
        k[..n].copy_from_slice(&xs[n..]);
        k[n..].copy_from_slice(rb.ddq.as_slice());
        if derivatives {
            let nx = 2 * n;
            for c in 0..nx {
                for r in 0..n {
                    kx[(r, c)] = dxs[(n + r, c)];
                    let mut s = 0.0;
                    for m in 0..n {
                        s += rb.da_dq[(r, m)] * dxs[(m, c)] + rb.da_dv[(r, m)] * dxs[(n + m, c)];
                    }
                    kx[(n + r, c)] = s;
                }
            }
            for c in 0..n {
                for r in 0..n {
                    ku[(r, c)] = dus[(n + r, c)];
                    let mut s = rb.mass_inverse[(r, c)];
                    for m in 0..n {
                        s += rb.da_dq[(r, m)] * dus[(m, c)] + rb.da_dv[(r, m)] * dus[(n + m, c)];
                    }
                    ku[(n + r, c)] = s;
                }
            }
        }
        Ok(())
    }

    fn integrate(
        &self,
        data: &mut DynamicsData,
        x: &[f64],
        u: &[f64],
        x_next: &mut [f64],
        jac: Option<(&mut DMatrix<f64>, &mut DMatrix<f64>)>,
    ) -> Result<(), DynamicsError> {
        self.check_dimensions(x, u, x_next, jac.as_ref().map(|(fx, fu)| (&**fx, &**fu)))?;
        let n = self.model.nv();
        let dt = self.dt;
        let derivatives = jac.is_some();
        match self.integrator {
            Integrator::SemiImplicitEuler => {
                self.forward(&mut data.knot, x, u, derivatives)?;
                let rb = &data.knot;
                let a = rb.ddq.as_slice();
                match jac {
                    Some((fx, fu)) => {
                        let jacobians = EulerJacobians {
                            da_dq: rb.da_dq.as_slice(),
                            da_dv: rb.da_dv.as_slice(),
                            minv: rb.mass_inverse.as_slice(),
                            fx: fx.as_mut_slice(),
                            fu: fu.as_mut_slice(),
                        };
                        with_literal_nv!(n, euler_step(n, dt, x, a, x_next, Some(jacobians)))
                    }
                    None => with_literal_nv!(n, euler_step(n, dt, x, a, x_next, None)),
                }
            }
            Integrator::Rk4 => {
                let nx = 2 * n;
                let DynamicsData {
                    knot,
                    stage,
                    xs,
                    k,
                    kx,
                    ku,
                    dxs,
                    dus,
                    ..
                } = data;
                dxs.fill_with_identity();
                dus.fill(0.0);
                let coeffs = [0.0, 0.5, 0.5, 1.0];
                for s in 0..4 {
                    let c = coeffs[s] * dt;
                    if s == 0 {
                        xs.copy_from_slice(x);
                    } else {
                        for i in 0..nx {
                            xs[i] = x[i] + c * k[s - 1][i];
                        }
                        if derivatives {
                            dxs.copy_from(&kx[s - 1]);
                            *dxs *= c;
                            for i in 0..nx {
                                dxs[(i, i)] += 1.0;
                            }
                            dus.copy_from(&ku[s - 1]);
                            *dus *= c;
                        }
                    }
                    let rb = if s == 0 { &mut *knot } else { &mut *stage };
                    self.rk4_stage(
                        rb,
                        xs,
                        u,
                        &mut k[s],
                        dxs,
                        dus,
                        &mut kx[s],
                        &mut ku[s],
                        derivatives,
                    )?;
                }
                for i in 0..nx {
                    x_next[i] =
                        x[i] + dt / 6.0 * (k[0][i] + 2.0 * k[1][i] + 2.0 * k[2][i] + k[3][i]);
                }
                if let Some((fx, fu)) = jac {
                    for r in 0..nx {
                        for c in 0..nx {
                            let sum = kx[0][(r, c)]
                                + 2.0 * kx[1][(r, c)]
                                + 2.0 * kx[2][(r, c)]
                                + kx[3][(r, c)];
                            fx[(r, c)] = if r == c { 1.0 } else { 0.0 } + dt / 6.0 * sum;
                        }
                        for c in 0..n {
                            let sum = ku[0][(r, c)]
                                + 2.0 * ku[1][(r, c)]
                                + 2.0 * ku[2][(r, c)]
                                + ku[3][(r, c)];
                            fu[(r, c)] = dt / 6.0 * sum;
                        }
                    }
                }
            }
        }
        if x_next.iter().all(|v| v.is_finite()) {
            Ok(())
        } else {
            Err(DynamicsError::NonFinite)
        }
    }
}

impl Dynamics for RigidBodyDynamics {
    fn nx(&self) -> usize {
        2 * self.model.nv()
    }

    fn nu(&self) -> usize {
        self.model.nv()
    }

    fn dt(&self) -> f64 {
        self.dt
    }

    fn model(&self) -> &Model {
        &self.model
    }

    fn create_data(&self) -> DynamicsData {
        let n = self.model.nv();
        let nx = 2 * n;
        let mat = |r, c| DMatrix::zeros(r, c);
        DynamicsData {
            knot: Data::new(&self.model),
            tangents: None,
            stage: Data::new(&self.model),
            xs: vec![0.0; nx],
            k: std::array::from_fn(|_| vec![0.0; nx]),
            kx: std::array::from_fn(|_| mat(nx, nx)),
            ku: std::array::from_fn(|_| mat(nx, n)),
            dxs: mat(nx, nx),
            dus: mat(nx, n),
            general: false,
        }
    }

    fn step(
        &self,
        data: &mut DynamicsData,
        x: &[f64],
        u: &[f64],
        x_next: &mut [f64],
    ) -> Result<(), DynamicsError> {
        self.integrate(data, x, u, x_next, None)
    }

    fn step_derivatives(
        &self,
        data: &mut DynamicsData,
        x: &[f64],
        u: &[f64],
        x_next: &mut [f64],
        fx: &mut DMatrix<f64>,
        fu: &mut DMatrix<f64>,
    ) -> Result<(), DynamicsError> {
        self.integrate(data, x, u, x_next, Some((fx, fu)))
    }

    /// Semi-implicit Euler: `v⁺ = v + dt·a`, `q⁺ = q + dt·v⁺ = q + dt·v + dt²·a`, so
    /// `λᵀ∇²f = ∇²(wᵀa)` with `w = dt·λ_v + dt²·λ_q`; `a`'s Hessian from the dual-number
    /// [`Tangents`]. RK4: `Ok(false)`.
    fn add_step_hessian(
        &self,
        data: &mut DynamicsData,
        x: &[f64],
        u: &[f64],
        lam: &[f64],
        out: &mut DMatrix<f64>,
    ) -> Result<bool, DynamicsError> {
        if self.integrator != Integrator::SemiImplicitEuler {
            return Ok(false);
        }
        let n = self.model.nv();
        let general = data.general;
        let t = data.tangents.get_or_insert_with(|| {
            let mut t = Tangents::new(&self.model);
            if general {
                t.use_general_algorithms();
            }
            t
        });
        if !self.model.tangents(t, &x[..n], &x[n..2 * n], u) {
            return Err(DynamicsError::SingularMassMatrix);
        }
        let dt = self.dt;
        // w on the stack for the common sizes
        let (mut stack, mut heap): ([f64; 8], Vec<f64>);
        let w: &mut [f64] = if n <= 8 {
            stack = [0.0; 8];
            &mut stack[..n]
        } else {
            heap = vec![0.0; n];
            &mut heap[..]
        };
        for i in 0..n {
            w[i] = dt * lam[n + i] + dt * dt * lam[i];
        }
        self.model.add_acceleration_hessian(t, w, 1.0, 2 * n, out);
        Ok(true)
    }
}

/// The slices of [`euler_step`]'s Jacobians: the knot's `∂a/∂q`, `∂a/∂v`, `M⁻¹` (n × n) and
/// the outputs `F_x` (2n × 2n), `F_u` (2n × n), all column-major.
pub(super) struct EulerJacobians<'a> {
    pub(super) da_dq: &'a [f64],
    pub(super) da_dv: &'a [f64],
    pub(super) minv: &'a [f64],
    pub(super) fx: &'a mut [f64],
    pub(super) fu: &'a mut [f64],
}

/// The semi-implicit Euler step `v⁺ = v + a·dt`, `q⁺ = q + v⁺·dt`, and with `jac` its
/// Jacobians `∂v⁺/∂(q, v, τ) = (dt ∂a/∂q, I + dt ∂a/∂v, dt M⁻¹)`, `∂q⁺/∂· = dt ∂v⁺/∂·`
/// (plus I on `∂q⁺/∂q`).
#[inline(always)]
pub(super) fn euler_step(
    n: usize,
    dt: f64,
    x: &[f64],
    a: &[f64],
    x_next: &mut [f64],
    jac: Option<EulerJacobians>,
) {
    let (x, a, x_next) = (&x[..2 * n], &a[..n], &mut x_next[..2 * n]);
    for i in 0..n {
        let v_next = x[n + i] + a[i] * dt;
        x_next[n + i] = v_next;
        x_next[i] = x[i] + v_next * dt;
    }
    let Some(j) = jac else {
        return;
    };
    let nx = 2 * n;
    let (da_dq, da_dv, minv) = (&j.da_dq[..n * n], &j.da_dv[..n * n], &j.minv[..n * n]);
    let (fx, fu) = (&mut j.fx[..nx * nx], &mut j.fu[..nx * n]);
    for c in 0..n {
        let (av, mi) = (&da_dv[c * n..c * n + n], &minv[c * n..c * n + n]);
        let fvc = &mut fx[(n + c) * nx..(n + c) * nx + nx];
        for r in 0..n {
            let eye = if r == c { 1.0 } else { 0.0 };
            let dvv = dt * av[r] + eye;
            fvc[n + r] = dvv;
            fvc[r] = dt * dvv;
        }
        let fuc = &mut fu[c * nx..c * nx + nx];
        for r in 0..n {
            let dvu = dt * mi[r];
            fuc[n + r] = dvu;
            fuc[r] = dt * dvu;
        }
    }
    for c in 0..n {
        let aq = &da_dq[c * n..c * n + n];
        let fqc = &mut fx[c * nx..c * nx + nx];
        for r in 0..n {
            let eye = if r == c { 1.0 } else { 0.0 };
            let dvq = dt * aq[r];
            fqc[n + r] = dvq;
            fqc[r] = eye + dt * dvq;
        }
    }
}
