//! The "data" half of the model/data split: every buffer a rigid-body algorithm writes, allocated
//! once by [`Data::new`] so that the inner loops of the solvers never allocate.
//!
//! Body quantities are in body (= joint) frames at the body origin, as in Pinocchio's local
//! convention; `a[i]` includes the fictitious base acceleration −g (so gravity enters as an
//! acceleration of the base).

use super::in_plane::InPlane;
use super::model::{JointKind, Model};
use super::planar::PlanarChain;
use super::spatial::{cast3, Force, Motion, OriginInertia, SpatialInertia, Transform};
use nalgebra::{DMatrix, DVector, RealField, Vector3};

/// Per-body scratch of the one-pass derivatives, world frame at the world origin: the joint
/// axis `S_i`, its rate `β_i = v_λ(i) × S_i`, `γ_i = a_λ(i) × S_i + v_λ(i) × β_i`, the body
/// twist and acceleration (with −g); after the backward sweep the subtree's inertia `I^C_i`, its
/// rate `İ^C_i` (mass 0), momentum `H_i`; and the subtree wrench `F_i`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct WorldBody<T: RealField + Copy> {
    pub(crate) s: Motion<T>,
    pub(crate) beta: Motion<T>,
    pub(crate) gamma: Motion<T>,
    pub(crate) v: Motion<T>,
    pub(crate) a: Motion<T>,
    pub(crate) composite: OriginInertia<T>,
    pub(crate) rate: OriginInertia<T>,
    pub(crate) h: Force<T>,
    pub(crate) f: Force<T>,
}

impl<T: RealField + Copy> WorldBody<T> {
    fn zero() -> Self {
        let inertia = OriginInertia::from_inertia(&SpatialInertia::zero());
        Self {
            s: Motion::zero(),
            beta: Motion::zero(),
            gamma: Motion::zero(),
            v: Motion::zero(),
            a: Motion::zero(),
            composite: inertia,
            rate: inertia,
            h: Force::zero(),
            f: Force::zero(),
        }
    }
}

/// Buffers of the rigid-body algorithms for one model, scalar type `T`.
#[derive(Clone, Debug)]
pub struct Data<T: RealField + Copy> {
    /// Joint motion subspaces `S_i` in body frames: `(axis, 0)` revolute, `(0, axis)` prismatic.
    pub motion_subspace: Vec<Motion<T>>,
    /// True for revolute joints.
    pub revolute: Vec<bool>,
    /// Body inertias cast to `T`.
    pub inertia: Vec<SpatialInertia<T>>,
    /// Joint placements `λM_i(0)` cast to `T`.
    pub placement: Vec<Transform<T>>,
    /// Gravity in world coordinates, cast to `T`.
    pub gravity: Vector3<T>,
    /// Pose of body i in its parent body (`λM_i(q)`).
    pub parent_m_body: Vec<Transform<T>>,
    /// Pose of body i in the world (`oM_i(q)`).
    pub world_m_body: Vec<Transform<T>>,
    /// Body twists `v_i` (body frame).
    pub v: Vec<Motion<T>>,
    /// Body spatial accelerations `a_i` including −g (body frame). Like `a_parent`, `h`, `f`
    /// and `composite`, left as it was by [`Model::forward_dynamics`] on a chain it runs in
    /// plane (module `in_plane`); the RNEA and CRBA always fill them.
    pub a: Vec<Motion<T>>,
    /// The parent's acceleration expressed in body i's frame, `λM_i⁻¹ a_λ` (−g for the base).
    pub a_parent: Vec<Motion<T>>,
    /// Body momenta `h_i = I_i v_i` (body frame).
    pub h: Vec<Force<T>>,
    /// After RNEA: the wrench transmitted by joint i, i.e. the net force of body i's subtree.
    pub f: Vec<Force<T>>,
    /// Body inertias in origin form.
    pub inertia_origin: Vec<OriginInertia<T>>,
    /// Composite rigid-body inertias of subtrees (CRBA), origin form.
    pub composite: Vec<OriginInertia<T>>,
    /// Output of RNEA: joint torques τ (N·m or N); after the forward dynamics `M a + b`
    /// (the given τ itself on a chain it runs in plane).
    pub tau: DVector<T>,
    /// Joint-space mass matrix M(q), full symmetric.
    pub mass_matrix: DMatrix<T>,
    /// Lower Cholesky factor L of M = L Lᵀ.
    pub mass_cholesky: DMatrix<T>,
    /// M(q)⁻¹.
    pub mass_inverse: DMatrix<T>,
    /// Nonlinear effects b(q, v) = C(q, v) v + g(q).
    pub nle: DVector<T>,
    /// Joint accelerations from forward dynamics, a = M⁻¹(τ − b).
    pub ddq: DVector<T>,
    /// ∂ID/∂q at the point of the last derivative call ((q, v, ddq) after
    /// `forward_dynamics_derivatives`, (q, v, a) after `rnea_derivatives`).
    pub did_dq: DMatrix<T>,
    /// ∂ID/∂v at the same point.
    pub did_dv: DMatrix<T>,
    /// ∂a/∂q of forward dynamics.
    pub da_dq: DMatrix<T>,
    /// ∂a/∂v of forward dynamics.
    pub da_dv: DMatrix<T>,
    /// Body-twist Jacobians `∂v_i/∂q_j` at index `i·nv + j` (body frames), from the last
    /// derivative pass.
    pub body_twist_dq: Vec<Motion<T>>,
    /// Body-twist Jacobians `∂v_i/∂v_j` at index `i·nv + j`.
    pub body_twist_dv: Vec<Motion<T>>,
    /// ∂(vᵀ M(q) v)/∂q (twice the kinetic energy's configuration gradient).
    pub dkinetic_dq: DVector<T>,
    /// Scratch of [`Model::rnea_add_acceleration`]: the acceleration increments and the
    /// subtree sums of `I δa`.
    pub(crate) da: Vec<Motion<T>>,
    pub(crate) df: Vec<Force<T>>,
    /// Scratch of the derivative pass: per body, world-frame quantities (see [`WorldBody`]).
    pub(crate) world: Vec<WorldBody<T>>,
    /// Scratch vector of length nv.
    pub(crate) tmp: DVector<T>,
    /// The planar-chain constants when the model is one (the derivative pass then runs in
    /// planar algebra, module `planar`); `None` for every other model or after
    /// [`Data::use_general_algorithms`]. Taken from the model when the `Data` is allocated,
    /// like `inertia` and `placement`: editing those afterwards does not update it.
    pub(crate) planar: Option<PlanarChain<T>>,
    /// The in-plane coordinates when the model's body frames all keep the joint axes along one
    /// coordinate axis (module `in_plane`: the forward dynamics then runs the same recursions
    /// on three components instead of six, to the same bits); `None` for every other model or
    /// after [`Data::use_general_algorithms`].
    pub(crate) in_plane: Option<InPlane<T>>,
}

impl<T: RealField + Copy> Data<T> {
    /// Allocates every buffer for `model`.
    pub fn new(model: &Model) -> Self {
        let n = model.nv();
        let motion_subspace = model
            .joints
            .iter()
            .map(|j| match j.kind {
                JointKind::Revolute { axis } => Motion::new(cast3(&axis), Vector3::zeros()),
                JointKind::Prismatic { axis } => Motion::new(Vector3::zeros(), cast3(&axis)),
            })
            .collect();
        let revolute = model
            .joints
            .iter()
            .map(|j| matches!(j.kind, JointKind::Revolute { .. }))
            .collect();
        let inertia: Vec<SpatialInertia<T>> = model
            .joints
            .iter()
            .map(|j| SpatialInertia::cast_from(&j.inertia))
            .collect();
        Self {
            inertia_origin: inertia.iter().map(OriginInertia::from_inertia).collect(),
            composite: inertia.iter().map(OriginInertia::from_inertia).collect(),
            inertia,
            motion_subspace,
            revolute,
            placement: model
                .joints
                .iter()
                .map(|j| Transform::cast_from(&j.placement))
                .collect(),
            gravity: cast3(&model.gravity),
            parent_m_body: vec![Transform::identity(); n],
            world_m_body: vec![Transform::identity(); n],
            v: vec![Motion::zero(); n],
            a: vec![Motion::zero(); n],
            a_parent: vec![Motion::zero(); n],
            h: vec![Force::zero(); n],
            f: vec![Force::zero(); n],
            tau: DVector::zeros(n),
            mass_matrix: DMatrix::zeros(n, n),
            mass_cholesky: DMatrix::zeros(n, n),
            mass_inverse: DMatrix::zeros(n, n),
            nle: DVector::zeros(n),
            ddq: DVector::zeros(n),
            did_dq: DMatrix::zeros(n, n),
            did_dv: DMatrix::zeros(n, n),
            da_dq: DMatrix::zeros(n, n),
            da_dv: DMatrix::zeros(n, n),
            dkinetic_dq: DVector::zeros(n),
            body_twist_dq: vec![Motion::zero(); n * n],
            body_twist_dv: vec![Motion::zero(); n * n],
            da: vec![Motion::zero(); n],
            df: vec![Force::zero(); n],
            world: vec![WorldBody::zero(); n],
            tmp: DVector::zeros(n),
            planar: PlanarChain::detect(model).map(|c| c.cast()),
            in_plane: InPlane::detect(model).map(|c| c.cast(n)),
        }
    }

    /// Makes the derivative pass and the forward dynamics use the general (3-D) algorithms even
    /// where the model is a planar serial chain: the same quantities to round-off (the forward
    /// dynamics' to the bit), for comparisons and benchmarks.
    pub fn use_general_algorithms(&mut self) {
        self.planar = None;
        self.in_plane = None;
    }

    /// True when the derivative pass runs in planar algebra (a planar serial chain).
    pub fn uses_planar_algorithms(&self) -> bool {
        self.planar.is_some()
    }
}
