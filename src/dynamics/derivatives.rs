//! Exact derivatives of inverse and forward dynamics by tangent propagation through RNEA.
//!
//! For a direction `q_j` (or `v_j`), the tangents of every body twist, acceleration and wrench are
//! propagated through the RNEA recursion, using that the joint transform moves as
//! `∂λM_j/∂q_j = λM_j · [S_j]` (so `∂(λM_j⁻¹ m)/∂q_j = −S_j × (λM_j⁻¹ m)` and
//! `∂(λM_j f)/∂q_j = λM_j (S_j ×* f)`). Only the subtree of `j` and its ancestors are touched, so
//! the cost is O(n·d) per direction (n bodies, tree depth d). Then, at `a = FD(q, v, τ)`,
//! `∂a/∂q = −M⁻¹ ∂ID/∂q`, `∂a/∂v = −M⁻¹ ∂ID/∂v`, `∂a/∂τ = M⁻¹`.

use super::data::Data;
use super::model::Model;
use super::spatial::{Motion, OriginInertia, Transform};
use nalgebra::{DMatrix, RealField};
use num_dual::Dual64;

impl Model {
    /// Forward dynamics and its exact derivatives at `(q, v, τ)`: fills `data.ddq`,
    /// `data.da_dq`, `data.da_dv`, `data.mass_inverse` (= ∂a/∂τ), `data.mass_matrix`,
    /// `data.nle`, `data.did_dq`, `data.did_dv` (at `a = ddq`), `data.dkinetic_dq`, and leaves the
    /// RNEA body quantities at `(q, v, ddq)`. Returns false if M(q) is singular.
    pub fn forward_dynamics_derivatives<T: RealField + Copy>(
        &self,
        data: &mut Data<T>,
        q: &[T],
        v: &[T],
        tau: &[T],
    ) -> bool {
        if !self.forward_dynamics(data, q, v, tau) {
            return false;
        }
        self.forward_dynamics_derivatives_tail(data, v);
        true
    }

    /// [`Model::forward_dynamics_derivatives`] after [`Model::forward_dynamics_position`] at
    /// the same `q` (its q-only quantities already in `data`).
    fn forward_dynamics_derivatives_at_position<T: RealField + Copy>(
        &self,
        data: &mut Data<T>,
        v: &[T],
        tau: &[T],
    ) {
        self.forward_dynamics_velocity(data, v, tau);
        self.forward_dynamics_derivatives_tail(data, v);
    }

    /// The derivatives part of [`Model::forward_dynamics_derivatives`], after the forward
    /// dynamics at `(q, v, τ)`.
    fn forward_dynamics_derivatives_tail<T: RealField + Copy>(&self, data: &mut Data<T>, v: &[T]) {
        self.inverse_dynamics_tangents(data, v);
        // ∂a/∂(q, v) = −M⁻¹ ∂ID/∂(q, v); plain loops beat a general GEMM at these sizes.
        let n = self.nv();
        for c in 0..n {
            for r in 0..n {
                let (mut sq, mut sv) = (T::zero(), T::zero());
                for k in 0..n {
                    let minv = data.mass_inverse[(r, k)];
                    sq += minv * data.did_dq[(k, c)];
                    sv += minv * data.did_dv[(k, c)];
                }
                data.da_dq[(r, c)] = -sq;
                data.da_dv[(r, c)] = -sv;
            }
        }
    }

    /// Inverse dynamics at `(q, v, a)` and its derivatives `∂ID/∂q`, `∂ID/∂v` (into
    /// `data.did_dq`, `data.did_dv`; `∂ID/∂a = M`), plus `∂(vᵀMv)/∂q` (into `data.dkinetic_dq`).
    pub fn rnea_derivatives<T: RealField + Copy>(
        &self,
        data: &mut Data<T>,
        q: &[T],
        v: &[T],
        a: &[T],
    ) {
        self.rnea(data, q, v, a);
        self.inverse_dynamics_tangents(data, v);
    }

    fn inverse_dynamics_tangents<T: RealField + Copy>(&self, data: &mut Data<T>, v: &[T]) {
        let two = T::one() + T::one();
        for j in 0..self.nv() {
            let dke = self.propagate_direction(data, v, j);
            data.dkinetic_dq[j] = dke * two;
        }
    }

    /// Propagates the tangents of directions `q_j` and `v_j` together; writes column j of ∂ID/∂q
    /// and ∂ID/∂v and returns `Σ_i ∂v_i/∂q_j · h_i` (half of ∂(vᵀMv)/∂q_j).
    fn propagate_direction<T: RealField + Copy>(&self, data: &mut Data<T>, v: &[T], j: usize) -> T {
        let end = self.subtree_end[j];
        let n = self.nv();
        let mut dke = T::zero();
        for i in (0..j).chain(end..n) {
            data.body_twist_dq[i * n + j] = Motion::zero();
            data.body_twist_dv[i * n + j] = Motion::zero();
        }
        for i in j..end {
            let li = data.parent_m_body[i];
            let s = data.motion_subspace[i];
            let vi = data.v[i];
            let (dvq, daq, dvv, dav) = if i == j {
                let ap = data.a_parent[i];
                let dvq = vi.cross(&s);
                (dvq, ap.cross(&s) + dvq.cross(&s).scale(v[i]), s, dvq)
            } else {
                let p = self.joints[i].parent.expect("subtree member has a parent");
                let dvq = li.act_inv_motion(&data.dv[p]);
                let dvv = li.act_inv_motion(&data.dv_v[p]);
                (
                    dvq,
                    li.act_inv_motion(&data.da[p]) + dvq.cross(&s).scale(v[i]),
                    dvv,
                    li.act_inv_motion(&data.da_v[p]) + dvv.cross(&s).scale(v[i]),
                )
            };
            let inertia = &data.inertia[i];
            let hi = data.h[i];
            dke += dvq.dot(&hi);
            data.body_twist_dq[i * n + j] = dvq;
            data.body_twist_dv[i * n + j] = dvv;
            data.dv[i] = dvq;
            data.da[i] = daq;
            data.dv_v[i] = dvv;
            data.da_v[i] = dav;
            data.df[i] = inertia.mul_motion(&daq)
                + dvq.cross_force(&hi)
                + vi.cross_force(&inertia.mul_motion(&dvq));
            data.df_v[i] = inertia.mul_motion(&dav)
                + dvv.cross_force(&hi)
                + vi.cross_force(&inertia.mul_motion(&dvv));
        }
        for k in 0..j {
            data.did_dq[(k, j)] = T::zero();
            data.did_dv[(k, j)] = T::zero();
        }
        for k in end..n {
            data.did_dq[(k, j)] = T::zero();
            data.did_dv[(k, j)] = T::zero();
        }
        for i in (j..end).rev() {
            let s = data.motion_subspace[i];
            data.did_dq[(i, j)] = s.dot(&data.df[i]);
            data.did_dv[(i, j)] = s.dot(&data.df_v[i]);
            if i > j {
                let p = self.joints[i].parent.expect("subtree member has a parent");
                let li = data.parent_m_body[i];
                let fq = li.act_force(&data.df[i]);
                let fv = li.act_force(&data.df_v[i]);
                data.df[p] += fq;
                data.df_v[p] += fv;
            }
        }
        // Up the ancestors of j: only the tangent wrench coming from j's subtree, plus, for q_j,
        // the motion of the joint transform itself.
        let lj: Transform<T> = data.parent_m_body[j];
        let mut gq = lj.act_force(&(data.df[j] + data.motion_subspace[j].cross_force(&data.f[j])));
        let mut gv = lj.act_force(&data.df_v[j]);
        let mut k = self.joints[j].parent;
        while let Some(kk) = k {
            let s = data.motion_subspace[kk];
            data.did_dq[(kk, j)] = s.dot(&gq);
            data.did_dv[(kk, j)] = s.dot(&gv);
            let lk = data.parent_m_body[kk];
            gq = lk.act_force(&gq);
            gv = lk.act_force(&gv);
            k = self.joints[kk].parent;
        }
        dke
    }
}

/// Directional derivatives of every rigid-body quantity at a knot `(q, v, τ)`, for exact second
/// derivatives: `data[d]` is [`Data`] after [`Model::forward_dynamics_derivatives`] in dual
/// numbers at `(q, v, τ) + ε e_d` for the directions `d = 0…n−1` (`q_d`) and `d = n…2n−1`
/// (`v_{d−n}`). The real parts are the `f64` quantities, the `eps` parts their derivatives along
/// `e_d`: e.g. `data[d].da_dq[(r, c)].eps = ∂²a_r/∂q_c∂z_d`. No τ directions are needed: `a` is
/// affine in τ and nothing else depends on it, so `∂²a/∂τ² = 0` and
/// `∂²a/∂τ_c∂z_d = ∂(M⁻¹)_{·c}/∂z_d` (from `data[d].mass_inverse`).
///
/// Along a v direction the quantities of q alone (kinematics, `M(q)`, its factor and inverse)
/// have zero derivative: [`Model::tangents`] computes them once in `f64` and copies them into
/// the n v-direction data (with `eps = 0`) instead of n dual passes of them.
#[derive(Clone, Debug)]
pub struct Tangents {
    /// The dual-number data per direction (2·nv entries).
    pub data: Vec<Data<Dual64>>,
    /// The q-only quantities at the knot, in `f64`.
    position: Data<f64>,
    /// The dual velocities of each direction (`v + ε e_d` for the v directions).
    pub v: Vec<Vec<Dual64>>,
    q: Vec<Dual64>,
    tau: Vec<Dual64>,
    /// Two 3 × nv dual scratch matrices for frame-based features.
    pub frame_scratch: std::cell::RefCell<(DMatrix<Dual64>, DMatrix<Dual64>)>,
    /// A 6 × nv dual scratch matrix (frame Jacobians).
    pub jacobian6: DMatrix<Dual64>,
}

impl Tangents {
    /// Buffers for `model` (2·nv dual [`Data`]).
    pub fn new(model: &Model) -> Self {
        let n = model.nv();
        let zero = Dual64::from_re(0.0);
        Self {
            data: (0..2 * n).map(|_| Data::new(model)).collect(),
            position: Data::new(model),
            v: vec![vec![zero; n]; 2 * n],
            q: vec![zero; n],
            tau: vec![zero; n],
            frame_scratch: std::cell::RefCell::new((
                DMatrix::from_element(3, n, zero),
                DMatrix::from_element(3, n, zero),
            )),
            jacobian6: DMatrix::from_element(6, n, zero),
        }
    }
}

impl Model {
    /// Fills `t` at `(q, v, τ)` (see [`Tangents`]). Returns false if M(q) is singular.
    pub fn tangents(&self, t: &mut Tangents, q: &[f64], v: &[f64], tau: &[f64]) -> bool {
        let n = self.nv();
        for i in 0..n {
            t.tau[i] = Dual64::from_re(tau[i]);
        }
        for d in 0..2 * n {
            for i in 0..n {
                t.v[d][i] = Dual64::new(v[i], if n + i == d { 1.0 } else { 0.0 });
            }
        }
        for d in 0..n {
            for i in 0..n {
                t.q[i] = Dual64::new(q[i], if i == d { 1.0 } else { 0.0 });
            }
            if !self.forward_dynamics_derivatives(&mut t.data[d], &t.q, &t.v[d], &t.tau) {
                return false;
            }
        }
        // v directions: q is real, the q-only part from one f64 pass
        if !self.forward_dynamics_position(&mut t.position, q) {
            return false;
        }
        let real = |x: f64| Dual64::from_re(x);
        let pos = &t.position;
        for d in n..2 * n {
            let data = &mut t.data[d];
            for i in 0..n {
                let (pm, wm, c) = (
                    &pos.parent_m_body[i],
                    &pos.world_m_body[i],
                    &pos.composite[i],
                );
                data.parent_m_body[i] =
                    Transform::new(pm.rotation.map(real), pm.translation.map(real));
                data.world_m_body[i] =
                    Transform::new(wm.rotation.map(real), wm.translation.map(real));
                data.composite[i] = OriginInertia {
                    mass: real(c.mass),
                    first_moment: c.first_moment.map(real),
                    inertia_origin: c.inertia_origin.map(real),
                };
            }
            for (dst, src) in [
                (&mut data.mass_matrix, &pos.mass_matrix),
                (&mut data.mass_cholesky, &pos.mass_cholesky),
                (&mut data.mass_inverse, &pos.mass_inverse),
            ] {
                for (a, b) in dst.iter_mut().zip(src.iter()) {
                    *a = real(*b);
                }
            }
            self.forward_dynamics_derivatives_at_position(data, &t.v[d], &t.tau);
        }
        true
    }

    /// Adds `scale · ∇²(wᵀa)` to `out`, with `a = FD(q, v, τ)` and `w` (nv) fixed, the Hessian
    /// over `(q, v, τ)` taken from the tangents `t` at the knot; the q, v and τ blocks of `out`
    /// start at rows/columns 0, nv and `tau_offset`. Symmetric; its τ–τ block is zero.
    pub fn add_acceleration_hessian(
        &self,
        t: &Tangents,
        w: &[f64],
        scale: f64,
        tau_offset: usize,
        out: &mut DMatrix<f64>,
    ) {
        let n = self.nv();
        // column d ∈ (q, v) of ∇²(wᵀa): rows q_c, v_c, τ_c are Σ_r w_r ∂/∂z_d of
        // (∂a_r/∂q_c, ∂a_r/∂v_c, M⁻¹_{rc})
        for (d, data) in t.data.iter().enumerate() {
            for c in 0..n {
                let (mut hq, mut hv, mut ht) = (0.0, 0.0, 0.0);
                for (r, wr) in w.iter().enumerate() {
                    hq += wr * data.da_dq[(r, c)].eps;
                    hv += wr * data.da_dv[(r, c)].eps;
                    ht += wr * data.mass_inverse[(r, c)].eps;
                }
                out[(c, d)] += scale * hq;
                out[(n + c, d)] += scale * hv;
                out[(tau_offset + c, d)] += scale * ht;
                // the τ rows' mirror: the (z_d, τ_c) entry
                out[(d, tau_offset + c)] += scale * ht;
            }
        }
    }

    /// Adds `∇²(wᵀp(q))` (nv × nv) to `out`, `p` the world position of frame `frame`'s origin
    /// and `w` fixed world-axis weights: column d is `Σ_r w_r ∂J_{r·}/∂q_d` with `J` the frame's
    /// point Jacobian, differentiated by dual numbers (forward kinematics in `t.data[d]`).
    pub fn add_frame_position_hessian(
        &self,
        t: &mut Tangents,
        q: &[f64],
        frame: usize,
        w: &[f64; 3],
        out: &mut DMatrix<f64>,
    ) {
        let n = self.nv();
        for d in 0..n {
            for i in 0..n {
                t.q[i] = Dual64::new(q[i], if i == d { 1.0 } else { 0.0 });
            }
            self.forward_kinematics(&mut t.data[d], &t.q);
            self.frame_jacobian(&t.data[d], frame, &mut t.jacobian6);
            for c in 0..n {
                out[(c, d)] += (0..3).map(|r| w[r] * t.jacobian6[(r, c)].eps).sum::<f64>();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::load_urdf;

    /// The v-direction tangents, with their q-only part copied from one `f64` pass, equal full
    /// dual-number passes of [`Model::forward_dynamics_derivatives`] to round-off (values and
    /// derivatives, 1e-13 relative), on the 2-DOF arm, the UR5 and a branching tree.
    #[test]
    fn v_directions_equal_full_dual_passes() {
        let root = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/robots/");
        for file in ["arm2dof.urdf", "ur5_robot.urdf", "tree_test.urdf"] {
            let model = load_urdf(format!("{root}{file}")).unwrap();
            let n = model.nv();
            let z = |i: usize, s: f64| -> Vec<f64> {
                (0..n)
                    .map(|k| s * (0.3 + 0.7 * (i + k) as f64).sin())
                    .collect()
            };
            let (q, v, tau) = (z(0, 1.2), z(1, 0.8), z(2, 3.0));
            let mut t = Tangents::new(&model);
            assert!(model.tangents(&mut t, &q, &v, &tau));
            // equal to round-off: the dual numbers divide by multiplying with the reciprocal,
            // so their real parts are not the f64 quotients to the last bit
            let close = |x: f64, y: f64| (x - y).abs() <= 1e-13 * (1.0 + y.abs());
            let same = |a: &[Dual64], b: &[Dual64]| {
                a.len() == b.len()
                    && a.iter()
                        .zip(b)
                        .all(|(x, y)| close(x.re, y.re) && close(x.eps, y.eps))
            };
            let motions = |m: &[Motion<Dual64>]| -> Vec<Dual64> {
                m.iter()
                    .flat_map(|m| m.angular.iter().chain(m.linear.iter()).copied())
                    .collect()
            };
            let transforms = |m: &[Transform<Dual64>]| -> Vec<Dual64> {
                m.iter()
                    .flat_map(|m| m.rotation.iter().chain(m.translation.iter()).copied())
                    .collect()
            };
            let qd: Vec<Dual64> = q.iter().map(|&x| Dual64::from_re(x)).collect();
            let td: Vec<Dual64> = tau.iter().map(|&x| Dual64::from_re(x)).collect();
            for d in n..2 * n {
                let vd: Vec<Dual64> = (0..n)
                    .map(|i| Dual64::new(v[i], if n + i == d { 1.0 } else { 0.0 }))
                    .collect();
                let mut full = Data::new(&model);
                assert!(model.forward_dynamics_derivatives(&mut full, &qd, &vd, &td));
                let a = &t.data[d];
                for (what, x, y) in [
                    ("da_dq", a.da_dq.as_slice(), full.da_dq.as_slice()),
                    ("da_dv", a.da_dv.as_slice(), full.da_dv.as_slice()),
                    (
                        "mass_inverse",
                        a.mass_inverse.as_slice(),
                        full.mass_inverse.as_slice(),
                    ),
                    (
                        "mass_matrix",
                        a.mass_matrix.as_slice(),
                        full.mass_matrix.as_slice(),
                    ),
                    ("ddq", a.ddq.as_slice(), full.ddq.as_slice()),
                    ("nle", a.nle.as_slice(), full.nle.as_slice()),
                    ("tau", a.tau.as_slice(), full.tau.as_slice()),
                    ("did_dq", a.did_dq.as_slice(), full.did_dq.as_slice()),
                    (
                        "dkinetic_dq",
                        a.dkinetic_dq.as_slice(),
                        full.dkinetic_dq.as_slice(),
                    ),
                ] {
                    assert!(same(x, y), "{file}, direction {d}: {what}\n{x:?}\n{y:?}");
                }
                for (what, x, y) in [
                    ("v", motions(&a.v), motions(&full.v)),
                    ("a", motions(&a.a), motions(&full.a)),
                    (
                        "body_twist_dq",
                        motions(&a.body_twist_dq),
                        motions(&full.body_twist_dq),
                    ),
                    (
                        "body_twist_dv",
                        motions(&a.body_twist_dv),
                        motions(&full.body_twist_dv),
                    ),
                    (
                        "world_m_body",
                        transforms(&a.world_m_body),
                        transforms(&full.world_m_body),
                    ),
                ] {
                    assert!(same(&x, &y), "{file}, direction {d}: {what}");
                }
            }
        }
    }
}
