//! Recursive rigid-body algorithms (Featherstone, *Rigid Body Dynamics Algorithms*, 2008), in the
//! local-frame form Pinocchio uses; generic over the scalar so dual numbers can run through them.
//!
//! Equation of motion: `M(q) a + b(q, v) = τ`, with `b = C(q, v) v + g(q)` the nonlinear effects.

use super::data::Data;
use super::model::Model;
use super::spatial::{axis_angle, mat_mat, mat_vec, Motion, Transform};
use nalgebra::{RealField, Vector3};

impl Model {
    /// Joint transform `λM_i(q_i) = λM_i(0) · M_J(q_i)`, where `M_J` rotates by `q_i` about the
    /// axis (revolute) or translates by `q_i` along it (prismatic).
    #[inline]
    fn joint_transform<T: RealField + Copy>(
        &self,
        data: &Data<T>,
        i: usize,
        qi: T,
    ) -> Transform<T> {
        let place = &data.placement[i];
        let s = &data.motion_subspace[i];
        if data.revolute[i] {
            Transform::new(
                mat_mat(&place.rotation, &axis_angle(&s.angular, qi)),
                place.translation,
            )
        } else {
            Transform::new(
                place.rotation,
                mat_vec(&place.rotation, &(s.linear * qi)) + place.translation,
            )
        }
    }

    /// Forward kinematics: fills `parent_m_body` and `world_m_body` (`oM_i(q)`) — on a chain
    /// of module `in_plane` from the entries its zero pattern leaves (the same bits).
    pub fn forward_kinematics<T: RealField + Copy>(&self, data: &mut Data<T>, q: &[T]) {
        if self.in_plane_forward_kinematics(data, q) {
            return;
        }
        for i in 0..self.nv() {
            let li = self.joint_transform(data, i, q[i]);
            data.parent_m_body[i] = li;
            data.world_m_body[i] = match self.joints[i].parent {
                Some(p) => data.world_m_body[p].compose(&li),
                None => li,
            };
        }
    }

    /// Recursive Newton–Euler inverse dynamics `τ = ID(q, v, a) = M(q) a + b(q, v)`, written to
    /// `data.tau` (also returned). Fills body kinematics, twists `v_i`, accelerations `a_i` (with
    /// −g), momenta `h_i` and subtree wrenches `f_i`.
    pub fn rnea<'d, T: RealField + Copy>(
        &self,
        data: &'d mut Data<T>,
        q: &[T],
        v: &[T],
        a: &[T],
    ) -> &'d nalgebra::DVector<T> {
        self.forward_kinematics(data, q);
        self.rnea_pass(data, v, a)
    }

    /// The RNEA recursion at the configuration of the last [`Model::forward_kinematics`] call.
    pub(crate) fn rnea_pass<'d, T: RealField + Copy>(
        &self,
        data: &'d mut Data<T>,
        v: &[T],
        a: &[T],
    ) -> &'d nalgebra::DVector<T> {
        let base_acc = Motion::new(Vector3::zeros(), -data.gravity);
        for i in 0..self.nv() {
            let li = data.parent_m_body[i];
            let s = data.motion_subspace[i];
            let (vp, ap) = match self.joints[i].parent {
                Some(p) => (li.act_inv_motion(&data.v[p]), li.act_inv_motion(&data.a[p])),
                None => (Motion::zero(), li.act_inv_motion(&base_acc)),
            };
            let vi = vp + s.scale(v[i]);
            data.a_parent[i] = ap;
            let ai = ap + s.scale(a[i]) + vi.cross(&s).scale(v[i]);
            let inertia = &data.inertia[i];
            let hi = inertia.mul_motion(&vi);
            data.v[i] = vi;
            data.a[i] = ai;
            data.h[i] = hi;
            data.f[i] = inertia.mul_motion(&ai) + vi.cross_force(&hi);
        }
        for i in (0..self.nv()).rev() {
            data.tau[i] = data.motion_subspace[i].dot(&data.f[i]);
            if let Some(p) = self.joints[i].parent {
                let fi = data.parent_m_body[i].act_force(&data.f[i]);
                data.f[p] += fi;
            }
        }
        &data.tau
    }

    /// Completes a [`Model::rnea_pass`] made with `a = 0` into the one at `a = ddq`, by
    /// linearity in the acceleration: `δa_i = λX_i δa_λ + S_i q̈_i`, `f_i += I_i δa_i` and the
    /// subtree sums of `I δa` added to the subtree wrenches; `τ = b + M q̈`.
    pub(crate) fn rnea_add_acceleration<T: RealField + Copy>(&self, data: &mut Data<T>, ddq: &[T]) {
        let n = self.nv();
        for i in 0..n {
            let s = data.motion_subspace[i];
            let da = match self.joints[i].parent {
                Some(p) => {
                    let dap = data.parent_m_body[i].act_inv_motion(&data.da[p]);
                    data.a_parent[i] = data.a_parent[i] + dap;
                    dap + s.scale(ddq[i])
                }
                None => s.scale(ddq[i]),
            };
            data.da[i] = da;
            data.a[i] = data.a[i] + da;
            data.df[i] = data.inertia[i].mul_motion(&da);
        }
        for i in (0..n).rev() {
            data.f[i] += data.df[i];
            data.tau[i] = data.motion_subspace[i].dot(&data.f[i]);
            if let Some(p) = self.joints[i].parent {
                let fi = data.parent_m_body[i].act_force(&data.df[i]);
                data.df[p] += fi;
            }
        }
    }

    /// Nonlinear effects `b(q, v) = ID(q, v, 0)`, written to `data.nle`.
    pub fn nonlinear_effects<'d, T: RealField + Copy>(
        &self,
        data: &'d mut Data<T>,
        q: &[T],
        v: &[T],
    ) -> &'d nalgebra::DVector<T> {
        self.forward_kinematics(data, q);
        self.nonlinear_effects_pass(data, v)
    }

    fn nonlinear_effects_pass<'d, T: RealField + Copy>(
        &self,
        data: &'d mut Data<T>,
        v: &[T],
    ) -> &'d nalgebra::DVector<T> {
        data.tmp.fill(T::zero());
        let zero = std::mem::take(&mut data.tmp);
        self.rnea_pass(data, v, zero.as_slice());
        data.tmp = zero;
        data.nle.copy_from(&data.tau);
        &data.nle
    }

    /// Gravity torque `g(q) = ID(q, 0, 0)` (the torque that holds the posture static), returned in
    /// `data.tau`.
    pub fn gravity_torque<'d, T: RealField + Copy>(
        &self,
        data: &'d mut Data<T>,
        q: &[T],
    ) -> &'d nalgebra::DVector<T> {
        data.tmp.fill(T::zero());
        let zero = std::mem::take(&mut data.tmp);
        self.rnea(data, q, zero.as_slice(), zero.as_slice());
        data.tmp = zero;
        &data.tau
    }

    /// Composite-rigid-body algorithm: the joint-space mass matrix `M(q)` (full symmetric) in
    /// `data.mass_matrix`. Also runs forward kinematics.
    pub fn crba<'d, T: RealField + Copy>(
        &self,
        data: &'d mut Data<T>,
        q: &[T],
    ) -> &'d nalgebra::DMatrix<T> {
        self.forward_kinematics(data, q);
        self.crba_pass(data)
    }

    fn crba_pass<'d, T: RealField + Copy>(
        &self,
        data: &'d mut Data<T>,
    ) -> &'d nalgebra::DMatrix<T> {
        let n = self.nv();
        data.composite.copy_from_slice(&data.inertia_origin);
        for i in (0..n).rev() {
            if let Some(p) = self.joints[i].parent {
                let (head, tail) = data.composite.split_at_mut(i);
                tail[0].add_transformed_to(&data.parent_m_body[i], &mut head[p]);
            }
        }
        for i in 0..n {
            let mut force = data.composite[i].mul_motion(&data.motion_subspace[i]);
            data.mass_matrix[(i, i)] = data.motion_subspace[i].dot(&force);
            let mut j = i;
            while let Some(p) = self.joints[j].parent {
                force = data.parent_m_body[j].act_force(&force);
                j = p;
                let mji = data.motion_subspace[j].dot(&force);
                data.mass_matrix[(j, i)] = mji;
                data.mass_matrix[(i, j)] = mji;
            }
        }
        &data.mass_matrix
    }

    /// Factorises `data.mass_matrix = L Lᵀ` into `data.mass_cholesky` and forms
    /// `data.mass_inverse = M⁻¹`. Returns false if M is not positive definite (a body chain
    /// without inertia).
    pub fn invert_mass_matrix<T: RealField + Copy>(&self, data: &mut Data<T>) -> bool {
        let n = self.nv();
        let (m, l, inv) = (
            data.mass_matrix.as_slice(),
            data.mass_cholesky.as_mut_slice(),
            data.mass_inverse.as_mut_slice(),
        );
        with_literal_nv!(n, cholesky_and_inverse(n, m, l, inv))
    }

    /// Forward dynamics `a = M(q)⁻¹ (τ − b(q, v))` into `data.ddq` (equal to ABA's result), with
    /// `M`, its factor and inverse, and `b` left in `data`, and the RNEA body quantities
    /// (`v`, `a`, `h`, `f`, `tau`) at `(q, v, ddq)`. Returns false if M is singular.
    ///
    /// For a chain whose body frames all keep the joint axes along one coordinate axis (module
    /// `in_plane`, e.g. the human arm) `M`, `b`, `a` and the twists `v` are computed on the
    /// recursions' three in-plane components, to the same bits; `tau` is then the given τ and
    /// `a`, `a_parent`, `h`, `f` and `composite` are left as they were
    /// ([`Data::use_general_algorithms`] restores the general algorithms).
    pub fn forward_dynamics<T: RealField + Copy>(
        &self,
        data: &mut Data<T>,
        q: &[T],
        v: &[T],
        tau: &[T],
    ) -> bool {
        if !self.forward_dynamics_position(data, q) {
            return false;
        }
        self.forward_dynamics_velocity(data, v, tau);
        true
    }

    /// The part of [`Model::forward_dynamics`] that depends on `q` alone: forward kinematics,
    /// `M(q)`, its factor and inverse (`parent_m_body`, `world_m_body`, `composite` (not for
    /// an in-plane chain), `mass_matrix`, `mass_cholesky`, `mass_inverse`). Returns false if M
    /// is singular.
    pub(crate) fn forward_dynamics_position<T: RealField + Copy>(
        &self,
        data: &mut Data<T>,
        q: &[T],
    ) -> bool {
        self.forward_kinematics(data, q);
        if !self.in_plane_mass_matrix(data) {
            self.crba_pass(data);
        }
        self.invert_mass_matrix(data)
    }

    /// The rest of [`Model::forward_dynamics`] after [`Model::forward_dynamics_position`] at
    /// the same `q`: `b(q, v)`, `a = M⁻¹(τ − b)` and the RNEA body quantities at `(q, v, a)`.
    pub(crate) fn forward_dynamics_velocity<T: RealField + Copy>(
        &self,
        data: &mut Data<T>,
        v: &[T],
        tau: &[T],
    ) {
        let n = self.nv();
        let in_plane = self.in_plane_bias(data, v);
        if in_plane {
            data.nle.copy_from(&data.tau);
        } else {
            self.nonlinear_effects_pass(data, v);
        }
        let (minv, nle) = (data.mass_inverse.as_slice(), data.nle.as_slice());
        let (tmp, ddq) = (data.tmp.as_mut_slice(), data.ddq.as_mut_slice());
        with_literal_nv!(n, solve_acceleration(n, minv, tau, nle, tmp, ddq));
        if in_plane {
            // the body quantities at a = ddq are not formed (module `in_plane`)
            data.tau.copy_from_slice(tau);
            return;
        }
        // bring the RNEA body quantities from a = 0 to a = ddq
        let ddq = std::mem::replace(&mut data.ddq, nalgebra::DVector::zeros(0));
        self.rnea_add_acceleration(data, ddq.as_slice());
        data.ddq = ddq;
    }
}

/// `M = L Lᵀ` of the column-major `n × n` slice `m` into `l` (lower triangle) and
/// `M⁻¹ = L⁻ᵀ L⁻¹` into `inv`, column by column (entry (r, c) at c·n + r: the same operations, in
/// the same order, as indexing the matrices). False if M is not positive definite.
#[inline(always)]
pub(super) fn cholesky_and_inverse<T: RealField + Copy>(
    n: usize,
    m: &[T],
    l: &mut [T],
    inv: &mut [T],
) -> bool {
    let (m, l, inv) = (&m[..n * n], &mut l[..n * n], &mut inv[..n * n]);
    for j in 0..n {
        let mut d = m[j * n + j];
        for k in 0..j {
            let ljk = l[k * n + j];
            d -= ljk * ljk;
        }
        if d <= T::zero() {
            return false;
        }
        let d = d.sqrt();
        l[j * n + j] = d;
        for i in j + 1..n {
            let mut s = m[j * n + i];
            for k in 0..j {
                s -= l[k * n + i] * l[k * n + j];
            }
            l[j * n + i] = s / d;
        }
    }
    for c in 0..n {
        let col = &mut inv[c * n..c * n + n];
        for i in 0..n {
            let mut s = if i == c { T::one() } else { T::zero() };
            for k in 0..i {
                s -= l[k * n + i] * col[k];
            }
            col[i] = s / l[i * n + i];
        }
        for i in (0..n).rev() {
            let mut s = col[i];
            for k in i + 1..n {
                s -= l[i * n + k] * col[k];
            }
            col[i] = s / l[i * n + i];
        }
    }
    true
}

/// `a = M⁻¹(τ − b)`: `tmp ← τ − b`, then `a_i = Σ_k (M⁻¹)_{ik} tmp_k` summed in k order
/// (`minv` column-major, n × n).
#[inline(always)]
pub(super) fn solve_acceleration<T: RealField + Copy>(
    n: usize,
    minv: &[T],
    tau: &[T],
    nle: &[T],
    tmp: &mut [T],
    ddq: &mut [T],
) {
    let (minv, tau, nle) = (&minv[..n * n], &tau[..n], &nle[..n]);
    let (tmp, ddq) = (&mut tmp[..n], &mut ddq[..n]);
    for i in 0..n {
        tmp[i] = tau[i] - nle[i];
    }
    for i in 0..n {
        let mut s = T::zero();
        for k in 0..n {
            s += minv[k * n + i] * tmp[k];
        }
        ddq[i] = s;
    }
}
