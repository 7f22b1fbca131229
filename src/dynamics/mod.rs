//! Rigid-body dynamics: the model (from URDF), its algorithms with exact derivatives, and the
//! discrete dynamics `x⁺ = f(x, u)` that optimal-control problems are built on.
//!
//! Arrows point one way: `irl → ocp → cost → dynamics`; nothing here knows about costs.

/// Evaluates `$call` with the variable `$n` (a joint count) rebound to a literal when it is
/// 1…7 (the arm's 2, the UR5's 6, a 7-DOF arm), else with its runtime value. An
/// `#[inline(always)]` callee then has its loops over `0..n` unrolled and its bounds checks
/// folded by the compiler. The source is the same, so the operations and their order are the
/// same: the result is bit-identical to the call with the runtime `n`.
macro_rules! with_literal_nv {
    ($n:ident, $call:expr) => {
        match $n {
            1 => {
                let $n = 1usize;
                $call
            }
            2 => {
                let $n = 2usize;
                $call
            }
            3 => {
                let $n = 3usize;
                $call
            }
            4 => {
                let $n = 4usize;
                $call
            }
            5 => {
                let $n = 5usize;
                $call
            }
            6 => {
                let $n = 6usize;
                $call
            }
            7 => {
                let $n = 7usize;
                $call
            }
            _ => $call,
        }
    };
}
pub(crate) use with_literal_nv;

mod algorithms;
mod data;
mod derivatives;
mod frames;
pub mod human_arm;
mod in_plane;
mod integrator;
mod model;
mod planar;
pub mod spatial;
mod urdf;

pub use data::Data;
pub use derivatives::Tangents;
pub use integrator::{DynamicsData, Integrator, RigidBodyDynamics};
pub use model::{check_inertia, Frame, Joint, JointKind, JointLimits, Model};
pub use urdf::{load_urdf, parse_urdf};

use crate::error::DynamicsError;
use nalgebra::DMatrix;

/// Discrete-time dynamics `x⁺ = f(x, u)` over a fixed time step `dt`, with its Jacobians
/// `F_x = ∂f/∂x` (nx × nx) and `F_u = ∂f/∂u` (nx × nu).
///
/// The state of a rigid-body system is `x = (q, v)` (positions, velocities; nx = 2·nv) and the
/// control `u = τ` (joint torques, nu = nv). Implementations keep no mutable state: every buffer
/// lives in a [`DynamicsData`] from [`Dynamics::create_data`], one per thread, so evaluations of
/// different knots can run in parallel. After [`Dynamics::step_derivatives`], `data.knot` holds
/// the rigid-body quantities at the knot itself — `a = FD(q, v, τ)`, `M(q)`, `M⁻¹`, `∂a/∂(q, v)`,
/// body kinematics — so cost features can reuse them without recomputing.
pub trait Dynamics: Send + Sync {
    /// State dimension nx.
    fn nx(&self) -> usize;
    /// Control dimension nu.
    fn nu(&self) -> usize;
    /// Time step (s).
    fn dt(&self) -> f64;
    /// The rigid-body model behind the dynamics.
    fn model(&self) -> &Model;
    /// Allocates the buffers one thread needs.
    fn create_data(&self) -> DynamicsData;
    /// `x_next = f(x, u)`.
    fn step(
        &self,
        data: &mut DynamicsData,
        x: &[f64],
        u: &[f64],
        x_next: &mut [f64],
    ) -> Result<(), DynamicsError>;
    /// `x_next = f(x, u)` with `fx = ∂f/∂x` and `fu = ∂f/∂u`.
    fn step_derivatives(
        &self,
        data: &mut DynamicsData,
        x: &[f64],
        u: &[f64],
        x_next: &mut [f64],
        fx: &mut DMatrix<f64>,
        fu: &mut DMatrix<f64>,
    ) -> Result<(), DynamicsError>;
    /// Exact second derivatives of the step: adds the Hessian of `λᵀ f(x, u)` over
    /// `(x, u) = (q, v, τ)` (3·nv square, blocks in that order) for a fixed `lam` (nx) to `out`,
    /// and leaves in `data.tangents` the [`Tangents`] at `(q, v, τ)` for the cost features' second
    /// derivatives. `Ok(false)`, nothing written, where the dynamics have no exact second
    /// derivatives (the default): callers then difference the Jacobians.
    fn add_step_hessian(
        &self,
        _data: &mut DynamicsData,
        _x: &[f64],
        _u: &[f64],
        _lam: &[f64],
        _out: &mut DMatrix<f64>,
    ) -> Result<bool, DynamicsError> {
        Ok(false)
    }
}

impl std::fmt::Debug for dyn Dynamics {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Dynamics(nx = {}, nu = {}, dt = {})",
            self.nx(),
            self.nu(),
            self.dt()
        )
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::DMatrix;
    use std::hint::black_box;

    /// The small dense kernels, for every size `with_literal_nv!` specialises and one above:
    /// their results equal nalgebra's own products and inverse (`L Lᵀ = M`, `M M⁻¹ = I`,
    /// `a = M⁻¹(τ − b)`, `−M⁻¹ G`, the Euler step and its Jacobians), and the literal sizes
    /// (unrolled) give the bits of a runtime size the compiler cannot see (`black_box`).
    #[test]
    fn the_small_kernels_are_right_and_literal_sizes_keep_the_bits() {
        let val = |i: usize, s: f64| (0.37 * i as f64 + s).sin() * (1.0 + 0.1 * i as f64);
        for size in 1..=8usize {
            let n = size;
            // an SPD matrix A Aᵀ + n I, and other entries
            let a: Vec<f64> = (0..n * n).map(|i| val(i, 0.4)).collect();
            let mut m = vec![0.0; n * n];
            for r in 0..n {
                for c in 0..n {
                    m[c * n + r] = (0..n).map(|k| a[k * n + r] * a[k * n + c]).sum::<f64>()
                        + if r == c { n as f64 } else { 0.0 };
                }
            }
            let (gq, gv): (Vec<f64>, Vec<f64>) = (
                (0..n * n).map(|i| val(i, 1.3)).collect(),
                (0..n * n).map(|i| val(i, -2.1)).collect(),
            );
            let (tau, nle): (Vec<f64>, Vec<f64>) = (
                (0..n).map(|i| val(i, 0.9)).collect(),
                (0..n).map(|i| val(i, 3.3)).collect(),
            );
            let x: Vec<f64> = (0..2 * n).map(|i| val(i, 0.2)).collect();
            let dt = 0.01;
            let run = |n: usize, literal: bool| {
                let (mut l, mut inv) = (vec![0.0; n * n], vec![0.0; n * n]);
                let (mut tmp, mut ddq) = (vec![0.0; n], vec![0.0; n]);
                let (mut oq, mut ov) = (vec![0.0; n * n], vec![0.0; n * n]);
                let (mut xn, mut fx, mut fu) =
                    (vec![0.0; 2 * n], vec![0.0; 4 * n * n], vec![0.0; 2 * n * n]);
                let mut go = |n: usize| {
                    assert!(super::algorithms::cholesky_and_inverse(
                        n, &m, &mut l, &mut inv
                    ));
                    super::algorithms::solve_acceleration(n, &inv, &tau, &nle, &mut tmp, &mut ddq);
                    super::derivatives::negated_products(n, &inv, &gq, &gv, &mut oq, &mut ov);
                    let jac = super::integrator::EulerJacobians {
                        da_dq: &oq,
                        da_dv: &ov,
                        minv: &inv,
                        fx: &mut fx,
                        fu: &mut fu,
                    };
                    super::integrator::euler_step(n, dt, &x, &ddq, &mut xn, Some(jac));
                };
                if literal {
                    with_literal_nv!(n, go(n));
                } else {
                    go(black_box(n));
                }
                [l, inv, tmp, ddq, oq, ov, xn, fx, fu]
            };
            let (literal, runtime) = (run(size, true), run(size, false));
            for (p, q) in literal.iter().zip(&runtime) {
                let bits = |v: &Vec<f64>| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(p), bits(q), "n = {size}");
            }
            // against nalgebra
            let mat = |v: &[f64], r: usize, c: usize| DMatrix::from_column_slice(r, c, v);
            let [l, inv, _, ddq, oq, ov, xn, fx, fu] = literal;
            let (mm, ll, mi) = (
                mat(&m, n, n),
                mat(&l, n, n).lower_triangle(),
                mat(&inv, n, n),
            );
            let close = |p: &DMatrix<f64>, q: &DMatrix<f64>, what: &str| {
                let err = (p - q).amax();
                assert!(
                    err <= 1e-12 * (1.0 + q.amax()),
                    "{what}, n = {size}: {err:e}"
                );
            };
            close(&(&ll * ll.transpose()), &mm, "L Lᵀ");
            close(&(&mm * &mi), &DMatrix::identity(n, n), "M M⁻¹");
            let rhs = mat(&tau, n, 1) - mat(&nle, n, 1);
            close(&mat(&ddq, n, 1), &(&mi * &rhs), "a");
            let (aq, av) = (-&mi * mat(&gq, n, n), -&mi * mat(&gv, n, n));
            close(&mat(&oq, n, n), &aq, "∂a/∂q");
            close(&mat(&ov, n, n), &av, "∂a/∂v");
            let (q, v) = (mat(&x[..n], n, 1), mat(&x[n..], n, 1));
            let v_next = &v + mat(&ddq, n, 1) * dt;
            let q_next = &q + &v_next * dt;
            close(&mat(&xn[..n], n, 1), &q_next, "q⁺");
            close(&mat(&xn[n..], n, 1), &v_next, "v⁺");
            let eye = DMatrix::<f64>::identity(n, n);
            let (dvq, dvv, dvu) = (&aq * dt, &eye + &av * dt, &mi * dt);
            let mut fx_ref = DMatrix::zeros(2 * n, 2 * n);
            fx_ref
                .view_mut((0, 0), (n, n))
                .copy_from(&(&eye + &dvq * dt));
            fx_ref.view_mut((n, 0), (n, n)).copy_from(&dvq);
            fx_ref.view_mut((0, n), (n, n)).copy_from(&(&dvv * dt));
            fx_ref.view_mut((n, n), (n, n)).copy_from(&dvv);
            let mut fu_ref = DMatrix::zeros(2 * n, n);
            fu_ref.view_mut((0, 0), (n, n)).copy_from(&(&dvu * dt));
            fu_ref.view_mut((n, 0), (n, n)).copy_from(&dvu);
            close(&mat(&fx, 2 * n, 2 * n), &fx_ref, "F_x");
            close(&mat(&fu, 2 * n, n), &fu_ref, "F_u");
        }
    }
}
