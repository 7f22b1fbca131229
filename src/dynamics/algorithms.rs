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

    /// Forward kinematics: fills `parent_m_body` and `world_m_body` (`oM_i(q)`).
    pub fn forward_kinematics<T: RealField + Copy>(&self, data: &mut Data<T>, q: &[T]) {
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
        // column-major slices: entry (r, c) at c·n + r (the same operations, in the same order,
        // as indexing the matrices, without the per-entry bounds checks)
        let (m, l) = (
            data.mass_matrix.as_slice(),
            data.mass_cholesky.as_mut_slice(),
        );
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
        // M⁻¹ = L⁻ᵀ L⁻¹: solve column by column.
        let inv = data.mass_inverse.as_mut_slice();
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

    /// Forward dynamics `a = M(q)⁻¹ (τ − b(q, v))` into `data.ddq` (equal to ABA's result), with
    /// `M`, its factor and inverse, and `b` left in `data`, and the body twists `data.v` (body
    /// frames). Computed in the world frame (see [`Model::forward_dynamics_position`] and
    /// [`Model::forward_dynamics_velocity`]); the local RNEA quantities `data.a`, `data.h`,
    /// `data.f`, `data.tau` are not written (call [`Model::rnea`] for them). Returns false if M
    /// is singular.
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

    /// The part of [`Model::forward_dynamics`] that depends on `q` alone: forward kinematics
    /// (`parent_m_body`, `world_m_body`), the world-frame joint axes, body and subtree inertias,
    /// `M(q)` from them ([`Model::world_mass_matrix`]), its factor and inverse
    /// (`mass_matrix`, `mass_cholesky`, `mass_inverse`). Returns false if M is singular.
    pub(crate) fn forward_dynamics_position<T: RealField + Copy>(
        &self,
        data: &mut Data<T>,
        q: &[T],
    ) -> bool {
        self.forward_kinematics(data, q);
        self.world_mass_matrix(data);
        self.invert_mass_matrix(data)
    }

    /// After [`Model::forward_kinematics`]: in the world frame at the world origin, the joint axes
    /// `S_i = oX_i S_i^body`, the body inertias `I_i = oX_i* I_i^body oX_i⁻¹`, the subtree inertias
    /// `I^C_i = Σ_{l ∈ subtree(i)} I_l` (plain sums: one frame), `P_i = I^C_i S_i`, and the
    /// joint-space mass matrix `M_ij = M_ji = S_j·P_i` for j an ancestor of i or i (zero across
    /// branches), in `data.mass_matrix` — the composite-rigid-body algorithm without any change
    /// of frame in its sums.
    pub(crate) fn world_mass_matrix<T: RealField + Copy>(&self, data: &mut Data<T>) {
        let n = self.nv();
        let Data {
            world_m_body,
            motion_subspace,
            revolute,
            inertia_origin,
            world,
            mass_matrix,
            ..
        } = data;
        for i in 0..n {
            let x = &world_m_body[i];
            let sl = &motion_subspace[i];
            let body = &mut world[i];
            body.s = if revolute[i] {
                let z = mat_vec(&x.rotation, &sl.angular);
                Motion::new(z, x.translation.cross(&z))
            } else {
                Motion::new(Vector3::zeros(), mat_vec(&x.rotation, &sl.linear))
            };
            body.inertia = inertia_origin[i].transformed(x);
            body.composite = body.inertia;
        }
        for i in (1..n).rev() {
            if let Some(p) = self.joints[i].parent {
                let c = world[i].composite;
                world[p].composite.add_assign(&c);
            }
        }
        let m = mass_matrix.as_mut_slice();
        for i in 0..n {
            let (head, tail) = world.split_at_mut(i);
            let body = &mut tail[0];
            let p = body.composite.mul_motion(&body.s);
            body.p = p;
            m[i * n + i] = body.s.dot(&p);
            for (j, bj) in head.iter().enumerate() {
                // j < i is an ancestor of i iff i lies in j's subtree
                let mij = if i < self.subtree_end[j] {
                    bj.s.dot(&p)
                } else {
                    T::zero()
                };
                m[j * n + i] = mij;
                m[i * n + j] = mij;
            }
        }
    }

    /// The rest of [`Model::forward_dynamics`] after [`Model::forward_dynamics_position`] at
    /// the same `q`: the bias pass of [`Model::world_bias`] (`b(q, v)`) and `a = M⁻¹(τ − b)`.
    pub(crate) fn forward_dynamics_velocity<T: RealField + Copy>(
        &self,
        data: &mut Data<T>,
        v: &[T],
        tau: &[T],
    ) {
        self.world_bias(data, v);
        let n = self.nv();
        let minv = data.mass_inverse.as_slice();
        for i in 0..n {
            data.tmp[i] = tau[i] - data.nle[i];
        }
        for i in 0..n {
            let mut s = T::zero();
            for k in 0..n {
                s += minv[k * n + i] * data.tmp[k];
            }
            data.ddq[i] = s;
        }
    }

    /// After [`Model::world_mass_matrix`], the recursive Newton–Euler pass at `q̈ = 0` in the
    /// world frame: body twists `v_i = v_λ(i) + S_i q̇_i` (also into `data.v` in body frames),
    /// axis rates `β_i = v_λ(i) × S_i`, accelerations `a⁰_i = a⁰_λ(i) + β_i q̇_i` (base: −g),
    /// momenta `h_i = I_i v_i`, wrenches `f⁰_i = I_i a⁰_i + v_i ×* h_i` summed over subtrees, and
    /// the nonlinear effects `b_i = S_i·F⁰_i` into `data.nle`.
    pub(crate) fn world_bias<T: RealField + Copy>(&self, data: &mut Data<T>, v: &[T]) {
        let n = self.nv();
        let base_acc = Motion::new(Vector3::zeros(), -data.gravity);
        let Data {
            world_m_body,
            world,
            v: body_v,
            nle,
            ..
        } = data;
        for i in 0..n {
            let parent = self.joints[i].parent;
            let (vp, ap) = match parent {
                Some(p) => (world[p].v, world[p].a),
                None => (Motion::zero(), base_acc),
            };
            let body = &mut world[i];
            let s = body.s;
            let (vi, ai, beta) = if parent.is_some() {
                let beta = vp.cross(&s);
                (vp + s.scale(v[i]), ap + beta.scale(v[i]), beta)
            } else {
                (s.scale(v[i]), ap, Motion::zero())
            };
            let h = body.inertia.mul_motion(&vi);
            body.beta = beta;
            body.v = vi;
            body.a = ai;
            body.h = h;
            body.f = body.inertia.mul_motion(&ai) + vi.cross_force(&h);
            body_v[i] = world_m_body[i].act_inv_motion(&vi);
        }
        for i in (0..n).rev() {
            let fi = world[i].f;
            nle[i] = world[i].s.dot(&fi);
            if let Some(p) = self.joints[i].parent {
                world[p].f += fi;
            }
        }
    }
}
