//! Frame kinematics: world placement, world-aligned linear velocity and Jacobian of a frame's
//! origin, and the exact derivatives of that velocity (Pinocchio's LOCAL_WORLD_ALIGNED
//! convention, with the true derivative of `d/dt p(q)` — see [`Model::frame_velocity_derivatives`]).
//!
//! All need `data` filled by a kinematics-computing call at the same `q` (and `v` for velocities):
//! [`Model::forward_kinematics`] for placements and Jacobians, [`Model::rnea`] (or any forward
//! dynamics call) for velocities.

use super::data::Data;
use super::model::Model;
use super::spatial::{cast3, mat_vec, Transform};
use nalgebra::{DMatrix, RealField, Vector3};

impl Model {
    /// World placement `oM_f` of frame `frame`.
    pub fn frame_placement<T: RealField + Copy>(
        &self,
        data: &Data<T>,
        frame: usize,
    ) -> Transform<T> {
        let f = &self.frames[frame];
        let local = Transform::cast_from(&f.placement);
        match f.parent {
            Some(b) => data.world_m_body[b].compose(&local),
            None => local,
        }
    }

    /// World position of frame `frame`'s origin (m).
    pub fn frame_position<T: RealField + Copy>(&self, data: &Data<T>, frame: usize) -> Vector3<T> {
        self.frame_placement(data, frame).translation
    }

    /// World-aligned linear velocity of the frame origin, `ṗ = R_b (v_b + ω_b × p_b)` (m/s).
    pub fn frame_linear_velocity<T: RealField + Copy>(
        &self,
        data: &Data<T>,
        frame: usize,
    ) -> Vector3<T> {
        let f = &self.frames[frame];
        match f.parent {
            Some(b) => {
                let vb = &data.v[b];
                let p = cast3(&f.placement.translation);
                mat_vec(
                    &data.world_m_body[b].rotation,
                    &(vb.linear + vb.angular.cross(&p)),
                )
            }
            None => Vector3::zeros(),
        }
    }

    /// Frame Jacobian in LOCAL_WORLD_ALIGNED form into `jac` (6 × nv): rows 0–2 map v to the world
    /// velocity of the frame origin, rows 3–5 to the world angular velocity. Column k is
    /// `(z_k × (p − o_k), z_k)` for a revolute joint and `(z_k, 0)` for a prismatic one, with `z_k`
    /// the joint's world axis and `o_k` its world origin; zero for joints not supporting the frame.
    pub fn frame_jacobian<T: RealField + Copy>(
        &self,
        data: &Data<T>,
        frame: usize,
        jac: &mut DMatrix<T>,
    ) {
        jac.fill(T::zero());
        let p = self.frame_position(data, frame);
        let mut k = self.frames[frame].parent;
        while let Some(j) = k {
            let (z, lin) = self.world_axis_and_point_column(data, j, &p);
            for r in 0..3 {
                jac[(r, j)] = lin[r];
                if data.revolute[j] {
                    jac[(r + 3, j)] = z[r];
                }
            }
            k = self.joints[j].parent;
        }
    }

    /// World axis `z_j` of joint `j` and the column of the point Jacobian for world point `p`.
    #[inline]
    fn world_axis_and_point_column<T: RealField + Copy>(
        &self,
        data: &Data<T>,
        j: usize,
        p: &Vector3<T>,
    ) -> (Vector3<T>, Vector3<T>) {
        let omj = &data.world_m_body[j];
        let s = &data.motion_subspace[j];
        if data.revolute[j] {
            let z = mat_vec(&omj.rotation, &s.angular);
            (z, z.cross(&(p - omj.translation)))
        } else {
            let z = mat_vec(&omj.rotation, &s.linear);
            (z, z)
        }
    }

    /// Exact derivatives of the frame origin's world velocity `ṗ = J(q) v`: `∂ṗ/∂v = J` into
    /// `dv` and `∂ṗ/∂q = ∂(J(q) v)/∂q` into `dq` (both 3 × nv). With `J_k` the point-Jacobian
    /// columns, `∂J_k/∂q_m = z_m × J_k` for a revolute `m` strictly above `k`, and
    /// `z_k × J_m` for a revolute `k` at or above `m`, so
    /// `∂ṗ/∂q_m = [m revolute] z_m × Σ_{k≻m} J_k v_k + ω_m × J_m` (ω_m: world angular velocity of
    /// body m). This includes the ω × ∂p/∂q term that Pinocchio 4's
    /// `getFrameVelocityDerivatives(LOCAL_WORLD_ALIGNED)` omits.
    pub fn frame_velocity_derivatives<T: RealField + Copy>(
        &self,
        data: &Data<T>,
        frame: usize,
        v: &[T],
        dq: &mut DMatrix<T>,
        dv: &mut DMatrix<T>,
    ) {
        dq.as_mut_slice().fill(T::zero());
        dv.as_mut_slice().fill(T::zero());
        let p = self.frame_position(data, frame);
        // Walk from the frame's body to the root; `below` accumulates Σ_{k≻m} J_k v_k.
        let mut below = Vector3::zeros();
        let mut k = self.frames[frame].parent;
        while let Some(m) = k {
            let (z, jm) = self.world_axis_and_point_column(data, m, &p);
            let omega_m = mat_vec(&data.world_m_body[m].rotation, &data.v[m].angular);
            let mut col = omega_m.cross(&jm);
            if data.revolute[m] {
                col += z.cross(&below);
            }
            for r in 0..3 {
                dq[(r, m)] = col[r];
                dv[(r, m)] = jm[r];
            }
            below += jm * v[m];
            k = self.joints[m].parent;
        }
    }
}
