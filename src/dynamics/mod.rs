//! Rigid-body dynamics: the model (from URDF), its algorithms with exact derivatives, and the
//! discrete dynamics `x⁺ = f(x, u)` that optimal-control problems are built on.
//!
//! Arrows point one way: `irl → ocp → cost → dynamics`; nothing here knows about costs.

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
