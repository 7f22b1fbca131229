//! Exact derivatives of inverse and forward dynamics, in one forward and one backward pass over
//! the tree in the world frame (after Carpentier & Mansard 2018, "Analytical derivatives of rigid
//! body dynamics algorithms"; derived and written here independently).
//!
//! World frame at the world origin: `S_i` the joint axis (a twist; it does not move with `q_i`
//! itself), `v_i = v_λ(i) + S_i q̇_i` the body twist, `a_i = a_λ(i) + S_i q̈_i + β_i q̇_i` the
//! acceleration (`a` of the base = `(0, −g)`), `β_i = Ṡ_i = v_λ(i) × S_i`,
//! `γ_i = a_λ(i) × S_i + v_λ(i) × β_i`. A change of `q_j` turns j's subtree rigidly about `S_j`
//! (`δX_l = [S_j×] X_l`), so, on j's subtree, `δv_l = S_j × v_l + β_j` and
//! `δa_l = S_j × a_l + γ_j + β_j × v_l`; a change of `q̇_j` gives `δv_l = S_j`,
//! `δa_l = S_j × v_l + 2 β_j`. With the subtree sums `I^C_i` (inertia), `İ^C_i = Σ v_l ×* I_l −
//! I_l v_l×` (its rate; symmetric), `H_i` (momentum) and `F_i` (wrench, `τ_i = S_i·F_i`), and the
//! cancellation `(S_j × S_i)·F_i + S_i·(S_j ×* F_i) = 0`, for j an ancestor of i or i itself:
//!
//! - `∂τ_i/∂q_j = P_i·γ_j + Q_i·β_j`, `∂τ_i/∂q̇_j = Q_i·S_j + 2 P_i·β_j`,
//!   with `P_i = I^C_i S_i`, `Q_i = İ^C_i S_i − S_i ×* H_i`;
//! - `∂τ_j/∂q_i = S_j·W_i`, `∂τ_j/∂q̇_i = S_j·U_i` (j a strict ancestor of i), with
//!   `W_i = S_i ×* F_i + I^C_i γ_i + İ^C_i β_i + β_i ×* H_i`,
//!   `U_i = İ^C_i S_i + S_i ×* H_i + 2 I^C_i β_i`;
//!
//! and zero for joints on different branches. Each pair (i, j) costs two dot products of
//! 6-vectors; the per-body work is O(1), so the pass is O(n·d) (n bodies, tree depth d) with a
//! small constant. Then, at `a = FD(q, v, τ)`, `∂a/∂q = −M⁻¹ ∂ID/∂q`, `∂a/∂v = −M⁻¹ ∂ID/∂v`,
//! `∂a/∂τ = M⁻¹`.

use super::data::Data;
use super::model::Model;
use super::spatial::{mat_vec, Force, Motion};
use nalgebra::{DMatrix, RealField, Vector3};
use num_dual::Dual64;

impl Model {
    /// Forward dynamics and its exact derivatives at `(q, v, τ)`: fills `data.ddq`,
    /// `data.da_dq`, `data.da_dv`, `data.mass_inverse` (= ∂a/∂τ), `data.mass_matrix`,
    /// `data.nle`, `data.did_dq`, `data.did_dv` (at `a = ddq`), `data.dkinetic_dq`, the body-twist
    /// Jacobians, and leaves the RNEA body quantities at `(q, v, ddq)`. Returns false if M(q) is
    /// singular.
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

    /// The derivatives part of [`Model::forward_dynamics_derivatives`], after the forward
    /// dynamics at `(q, v, τ)`.
    fn forward_dynamics_derivatives_tail<T: RealField + Copy>(&self, data: &mut Data<T>, v: &[T]) {
        let ddq = std::mem::replace(&mut data.ddq, nalgebra::DVector::zeros(0));
        self.inverse_dynamics_derivatives_pass(data, v, ddq.as_slice());
        data.ddq = ddq;
        // ∂a/∂(q, v) = −M⁻¹ ∂ID/∂(q, v); plain loops over the column-major slices beat a
        // general GEMM at these sizes.
        let n = self.nv();
        let minv = data.mass_inverse.as_slice();
        let (did_dq, did_dv) = (data.did_dq.as_slice(), data.did_dv.as_slice());
        let (da_dq, da_dv) = (data.da_dq.as_mut_slice(), data.da_dv.as_mut_slice());
        with_literal_nv!(n, negated_products(n, minv, did_dq, did_dv, da_dq, da_dv));
    }

    /// Inverse dynamics at `(q, v, a)` and its derivatives `∂ID/∂q`, `∂ID/∂v` (into
    /// `data.did_dq`, `data.did_dv`; `∂ID/∂a = M`), plus `∂(vᵀMv)/∂q` (into `data.dkinetic_dq`)
    /// and the body-twist Jacobians.
    pub fn rnea_derivatives<T: RealField + Copy>(
        &self,
        data: &mut Data<T>,
        q: &[T],
        v: &[T],
        a: &[T],
    ) {
        self.rnea(data, q, v, a);
        self.inverse_dynamics_derivatives_pass(data, v, a);
    }

    /// The derivative pass of the module doc, after an RNEA at `(q, v, a)` (kinematics, body
    /// twists and subtree wrenches in `data`): `∂ID/∂q`, `∂ID/∂v`, `∂(vᵀMv)/∂q = 2 β_j·H_j` and
    /// the body-twist Jacobians `∂v_i/∂q̇_j = X_i⁻¹ S_j`, `∂v_i/∂q_j = X_i⁻¹ β_j` (body frame i,
    /// j an ancestor of i or i; zero otherwise). A planar serial chain (module `planar`) runs
    /// the same formulas in planar algebra.
    fn inverse_dynamics_derivatives_pass<T: RealField + Copy>(
        &self,
        data: &mut Data<T>,
        v: &[T],
        a: &[T],
    ) {
        if data.planar.is_some() {
            self.planar_derivatives_pass(data, v, a);
            return;
        }
        let n = self.nv();
        let two = T::one() + T::one();
        let base_acc = Motion::new(Vector3::zeros(), -data.gravity);
        let Data {
            world_m_body,
            motion_subspace,
            revolute,
            inertia_origin,
            f,
            world,
            did_dq,
            did_dv,
            dkinetic_dq,
            body_twist_dq,
            body_twist_dv,
            ..
        } = data;
        // forward: world axes, their rates, twists, accelerations, inertias and momenta
        for i in 0..n {
            let (vp, ap) = match self.joints[i].parent {
                Some(p) => (world[p].v, world[p].a),
                None => (Motion::zero(), base_acc),
            };
            let x = &world_m_body[i];
            let sl = &motion_subspace[i];
            let s = if revolute[i] {
                let z = mat_vec(&x.rotation, &sl.angular);
                Motion::new(z, x.translation.cross(&z))
            } else {
                Motion::new(Vector3::zeros(), mat_vec(&x.rotation, &sl.linear))
            };
            let beta = vp.cross(&s);
            let vi = vp + s.scale(v[i]);
            let inertia = inertia_origin[i].transformed(x);
            let body = &mut world[i];
            body.s = s;
            body.beta = beta;
            body.gamma = ap.cross(&s) + vp.cross(&beta);
            body.v = vi;
            body.a = ap + s.scale(a[i]) + beta.scale(v[i]);
            body.h = inertia.mul_motion(&vi);
            body.rate = inertia.rate(&vi);
            body.composite = inertia;
            // f[i] is already the subtree wrench
            body.f = x.act_force(&f[i]);
        }
        // backward: a body's subtree sums are complete when it is reached (children come
        // after their parents); each pair (i, j < i) writes both of its entries
        let (dq, dv) = (did_dq.as_mut_slice(), did_dv.as_mut_slice());
        let zero = Motion::zero();
        for i in (0..n).rev() {
            let (head, tail) = world.split_at_mut(i);
            let b = tail[0];
            let (s, beta, gamma, h) = (b.s, b.beta, b.gamma, b.h);
            let s_h = s.cross_force(&h);
            let ds = b.rate.mul_motion(&s);
            let p = b.composite.mul_motion(&s);
            let q = ds - s_h;
            dkinetic_dq[i] = two * beta.dot(&h);
            dq[i * n + i] = gamma.dot(&p) + beta.dot(&q);
            dv[i * n + i] = s.dot(&q) + two * beta.dot(&p);
            let x = &world_m_body[i];
            let (tq, tv) = (
                &mut body_twist_dq[i * n..i * n + n],
                &mut body_twist_dv[i * n..i * n + n],
            );
            tq[i] = x.act_inv_motion(&beta);
            tv[i] = motion_subspace[i];
            tq[i + 1..].fill(zero);
            tv[i + 1..].fill(zero);
            let parent = self.joints[i].parent;
            let (w, u) = if parent.is_some() {
                (
                    s.cross_force(&b.f)
                        + b.composite.mul_motion(&gamma)
                        + b.rate.mul_motion(&beta)
                        + beta.cross_force(&h),
                    ds + s_h + b.composite.mul_motion(&beta.scale(two)),
                )
            } else {
                (Force::zero(), Force::zero())
            };
            for (j, bj) in head.iter().enumerate() {
                // j < i is an ancestor of i iff i lies in j's subtree
                if parent.is_some() && i < self.subtree_end[j] {
                    dq[j * n + i] = bj.gamma.dot(&p) + bj.beta.dot(&q);
                    dv[j * n + i] = bj.s.dot(&q) + two * bj.beta.dot(&p);
                    dq[i * n + j] = bj.s.dot(&w);
                    dv[i * n + j] = bj.s.dot(&u);
                    tq[j] = x.act_inv_motion(&bj.beta);
                    tv[j] = x.act_inv_motion(&bj.s);
                } else {
                    dq[j * n + i] = T::zero();
                    dv[j * n + i] = T::zero();
                    dq[i * n + j] = T::zero();
                    dv[i * n + j] = T::zero();
                    tq[j] = zero;
                    tv[j] = zero;
                }
            }
            if let Some(pp) = parent {
                let up = &mut head[pp];
                up.composite.add_assign(&b.composite);
                up.rate.add_assign(&b.rate);
                up.h += h;
            }
        }
    }
}

/// Directional derivatives of every rigid-body quantity at a knot `(q, v, τ)`, for exact second
/// derivatives: `data[d]` is [`Data`] after [`Model::forward_dynamics_derivatives`] in dual
/// numbers at `(q + ε e_d, v, τ)`, one per configuration direction `d = 0…nv−1`. The real parts
/// are the `f64` quantities, the `eps` parts their derivatives along `q_d`: e.g.
/// `data[d].da_dq[(r, c)].eps = ∂²a_r/∂q_c∂q_d` and `data[d].da_dv[(r, c)].eps = ∂²a_r/∂v_c∂q_d`.
///
/// No v or τ directions are needed. A second derivative with one v or τ and one q is the
/// q direction's derivative of a first derivative (the Hessians are symmetric), so
/// `∂²/∂q_d∂v_c` and `∂²/∂q_d∂τ_c` come from `data[d]` (`da_dv`, `mass_inverse`,
/// `body_twist_dv`, a frame velocity's `∂/∂v`). Along v and τ alone: every kinematic velocity
/// (body twists, frame velocities) is linear in v and independent of τ, `a` is affine in τ, and
/// `a = M⁻¹(τ − b)` with `b(q, v) = g(q) + Q(q, v)`, Q a quadratic form in v (the zero-gravity,
/// zero-acceleration RNEA), so the only non-zero second derivative along v alone is
/// `∂²a_r/∂v_c∂v_d = −(M⁻¹ ∂²Q/∂v_c∂v_d)_r`, in [`Tangents::acceleration_vv`]:
/// `∂²Q/∂v_c∂v_d = Q(e_c + e_d) − Q(e_c) − Q(e_d)` for c ≠ d and `2 Q(e_c)` for c = d
/// (`nv(nv+1)/2` RNEA passes in `f64`).
///
/// For a planar serial chain (module `planar`, unless [`Tangents::use_general_algorithms`])
/// the mass matrix of each q direction and the velocity part of each direction's forward
/// dynamics run in planar algebra: `M`, its factor and inverse, `a`, `b`, `τ`, the body twists
/// `v` and everything the derivative pass gives are filled as above, but not the 6-D
/// composite inertias of the q directions (`composite`) nor the RNEA's body accelerations,
/// momenta and wrenches (`a`, `a_parent`, `h`, `f`), which no exact Hessian reads.
#[derive(Clone, Debug)]
pub struct Tangents {
    /// The dual-number data per configuration direction (nv entries).
    pub data: Vec<Data<Dual64>>,
    /// `∂²a_r/∂v_c∂v_d` at entry `r + nv·(c + nv·d)` (symmetric in c, d; rad/s² per (rad/s)²).
    pub acceleration_vv: Vec<f64>,
    /// Scratch for the `f64` passes of `acceleration_vv`.
    position: Data<f64>,
    vv_scratch: Vec<f64>,
    /// The knot's velocity v in dual numbers (zero `eps`: no v directions).
    pub v: Vec<Dual64>,
    q: Vec<Dual64>,
    tau: Vec<Dual64>,
    /// Two 3 × nv dual scratch matrices for frame-based features.
    pub frame_scratch: std::cell::RefCell<(DMatrix<Dual64>, DMatrix<Dual64>)>,
    /// A 6 × nv dual scratch matrix (frame Jacobians).
    pub jacobian6: DMatrix<Dual64>,
}

impl Tangents {
    /// Buffers for `model` (nv dual [`Data`]).
    pub fn new(model: &Model) -> Self {
        let n = model.nv();
        let zero = Dual64::from_re(0.0);
        Self {
            data: (0..n).map(|_| Data::new(model)).collect(),
            acceleration_vv: vec![0.0; n * n * n],
            position: Data::new(model),
            vv_scratch: Vec::new(),
            v: vec![zero; n],
            q: vec![zero; n],
            tau: vec![zero; n],
            frame_scratch: std::cell::RefCell::new((
                DMatrix::from_element(3, n, zero),
                DMatrix::from_element(3, n, zero),
            )),
            jacobian6: DMatrix::from_element(6, n, zero),
        }
    }

    /// Makes these tangents use the general (3-D) derivative pass also where the model is a
    /// planar serial chain ([`Data::use_general_algorithms`]).
    pub fn use_general_algorithms(&mut self) {
        for d in &mut self.data {
            d.use_general_algorithms();
        }
        self.position.use_general_algorithms();
    }
}

impl Model {
    /// Fills `t` at `(q, v, τ)` (see [`Tangents`]). Returns false if M(q) is singular.
    pub fn tangents(&self, t: &mut Tangents, q: &[f64], v: &[f64], tau: &[f64]) -> bool {
        let n = self.nv();
        for i in 0..n {
            t.tau[i] = Dual64::from_re(tau[i]);
        }
        for i in 0..n {
            t.v[i] = Dual64::from_re(v[i]);
        }
        for d in 0..n {
            for i in 0..n {
                t.q[i] = Dual64::new(q[i], if i == d { 1.0 } else { 0.0 });
            }
            let data = &mut t.data[d];
            if data.uses_planar_algorithms() {
                self.forward_kinematics(data, &t.q);
                self.planar_mass_matrix(data);
                if !self.invert_mass_matrix(data) {
                    return false;
                }
                self.planar_forward_dynamics_velocity(data, &t.v, &t.tau);
                self.forward_dynamics_derivatives_tail(data, &t.v);
            } else if !self.forward_dynamics_derivatives(data, &t.q, &t.v, &t.tau) {
                return false;
            }
        }
        self.acceleration_vv(t, q);
        true
    }

    /// [`Tangents::acceleration_vv`] at `q` from the quadratic form `Q(q, v)` of the
    /// zero-gravity, zero-acceleration RNEA (see [`Tangents`]), after the q directions (whose
    /// `M⁻¹` it uses).
    fn acceleration_vv(&self, t: &mut Tangents, q: &[f64]) {
        let n = self.nv();
        let Tangents {
            data,
            acceleration_vv,
            position: pos,
            vv_scratch,
            ..
        } = t;
        let Some(first) = data.first() else {
            return;
        };
        self.forward_kinematics(pos, q);
        let gravity = pos.gravity;
        pos.gravity = Vector3::zeros();
        // scratch: ∂²Q/∂v_c∂v_d (n³), Q(e_c) (n²), the velocity e and a zero acceleration
        vv_scratch.clear();
        vv_scratch.resize(n * n * n + n * n + 2 * n, 0.0);
        let (quad, rest) = vv_scratch.split_at_mut(n * n * n);
        let (single, rest) = rest.split_at_mut(n * n);
        let (e, zero) = rest.split_at_mut(n);
        for c in 0..n {
            e[c] = 1.0;
            let tau = self.bias_rnea(pos, e, zero);
            single[c * n..(c + 1) * n].copy_from_slice(tau.as_slice());
            e[c] = 0.0;
        }
        for c in 0..n {
            for r in 0..n {
                quad[r + n * (c + n * c)] = 2.0 * single[c * n + r];
            }
            for d in c + 1..n {
                e[c] = 1.0;
                e[d] = 1.0;
                let tau = self.bias_rnea(pos, e, zero);
                for r in 0..n {
                    let m = tau[r] - single[c * n + r] - single[d * n + r];
                    quad[r + n * (c + n * d)] = m;
                    quad[r + n * (d + n * c)] = m;
                }
                e[c] = 0.0;
                e[d] = 0.0;
            }
        }
        pos.gravity = gravity;
        // ∂²a/∂v_c∂v_d = −M⁻¹ ∂²Q/∂v_c∂v_d (M⁻¹ the real part of a q direction's)
        let minv = first.mass_inverse.as_slice();
        for cd in 0..n * n {
            let col = &quad[cd * n..(cd + 1) * n];
            for r in 0..n {
                let mut s = 0.0;
                for k in 0..n {
                    s += minv[k * n + r].re * col[k];
                }
                acceleration_vv[cd * n + r] = -s;
            }
        }
    }

    /// `b(q, v) = ID(q, v, 0)` at the configuration of the last forward kinematics, into
    /// `data.tau`: the in-plane recursion where `data` runs it (module `in_plane`, the same
    /// bits), else the general RNEA pass at the acceleration `zero` (nv zeros).
    fn bias_rnea<'d>(
        &self,
        data: &'d mut Data<f64>,
        v: &[f64],
        zero: &[f64],
    ) -> &'d nalgebra::DVector<f64> {
        if self.in_plane_bias(data, v) {
            &data.tau
        } else {
            self.rnea_pass(data, v, zero)
        }
    }

    /// Adds `scale · ∇²(wᵀa)` to `out`, with `a = FD(q, v, τ)` and `w` (nv) fixed, the Hessian
    /// over `(q, v, τ)` taken from the tangents `t` at the knot; the q, v and τ blocks of `out`
    /// start at rows/columns 0, nv and `tau_offset`. Symmetric; its τ–τ and v–τ blocks are
    /// zero.
    pub fn add_acceleration_hessian(
        &self,
        t: &Tangents,
        w: &[f64],
        scale: f64,
        tau_offset: usize,
        out: &mut DMatrix<f64>,
    ) {
        let n = self.nv();
        // column q_d of ∇²(wᵀa): rows q_c, v_c, τ_c are Σ_r w_r ∂/∂q_d of
        // (∂a_r/∂q_c, ∂a_r/∂v_c, M⁻¹_{rc}); the v_c and τ_c rows mirrored into row q_d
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
                out[(d, n + c)] += scale * hv;
                out[(tau_offset + c, d)] += scale * ht;
                out[(d, tau_offset + c)] += scale * ht;
            }
        }
        // the v–v block
        for d in 0..n {
            for c in 0..n {
                let col = &t.acceleration_vv[n * (c + n * d)..n * (c + n * d) + n];
                let h: f64 = w.iter().zip(col).map(|(wr, a)| wr * a).sum();
                out[(n + c, n + d)] += scale * h;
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

/// `oq = −M⁻¹ gq`, `ov = −M⁻¹ gv` for column-major n × n slices (`minv` = M⁻¹), each entry
/// summed in k order.
#[inline(always)]
pub(super) fn negated_products<T: RealField + Copy>(
    n: usize,
    minv: &[T],
    gq: &[T],
    gv: &[T],
    oq: &mut [T],
    ov: &mut [T],
) {
    let (minv, gq, gv) = (&minv[..n * n], &gq[..n * n], &gv[..n * n]);
    let (oq, ov) = (&mut oq[..n * n], &mut ov[..n * n]);
    for c in 0..n {
        let (gq, gv) = (&gq[c * n..c * n + n], &gv[c * n..c * n + n]);
        let (oq, ov) = (&mut oq[c * n..c * n + n], &mut ov[c * n..c * n + n]);
        for r in 0..n {
            let (mut sq, mut sv) = (T::zero(), T::zero());
            for k in 0..n {
                let m = minv[k * n + r];
                sq += m * gq[k];
                sv += m * gv[k];
            }
            oq[r] = -sq;
            ov[r] = -sv;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::load_urdf;

    /// The former algorithm, kept as the reference: tangent propagation through RNEA, one pass
    /// per direction `q_j` / `v_j` (the joint transform moves as `∂λM_j/∂q_j = λM_j · [S_j]`,
    /// so `∂(λM_j⁻¹ m)/∂q_j = −S_j × (λM_j⁻¹ m)` and `∂(λM_j f)/∂q_j = λM_j (S_j ×* f)`), after
    /// an RNEA at `(q, v, a)`. Returns `(∂ID/∂q, ∂ID/∂v, ∂(vᵀMv)/∂q, ∂v_i/∂q_j, ∂v_i/∂v_j)`.
    #[allow(clippy::type_complexity)]
    fn tangent_reference(
        model: &Model,
        data: &Data<f64>,
        v: &[f64],
    ) -> (
        DMatrix<f64>,
        DMatrix<f64>,
        Vec<f64>,
        Vec<Motion<f64>>,
        Vec<Motion<f64>>,
    ) {
        let n = model.nv();
        let (mut did_dq, mut did_dv) = (DMatrix::zeros(n, n), DMatrix::zeros(n, n));
        let mut dkinetic = vec![0.0; n];
        let mut twist_dq = vec![Motion::zero(); n * n];
        let mut twist_dv = vec![Motion::zero(); n * n];
        let (mut dvq, mut daq, mut dvv, mut dav) = (
            vec![Motion::zero(); n],
            vec![Motion::zero(); n],
            vec![Motion::zero(); n],
            vec![Motion::zero(); n],
        );
        let (mut dfq, mut dfv) = (vec![Force::zero(); n], vec![Force::zero(); n]);
        for j in 0..n {
            let end = model.subtree_end[j];
            let mut dke = 0.0;
            for i in j..end {
                let li = data.parent_m_body[i];
                let s = data.motion_subspace[i];
                let vi = data.v[i];
                let (tq, aq, tv, av) = if i == j {
                    let ap = data.a_parent[i];
                    let tq = vi.cross(&s);
                    (tq, ap.cross(&s) + tq.cross(&s).scale(v[i]), s, tq)
                } else {
                    let p = model.joints[i].parent.unwrap();
                    let tq = li.act_inv_motion(&dvq[p]);
                    let tv = li.act_inv_motion(&dvv[p]);
                    (
                        tq,
                        li.act_inv_motion(&daq[p]) + tq.cross(&s).scale(v[i]),
                        tv,
                        li.act_inv_motion(&dav[p]) + tv.cross(&s).scale(v[i]),
                    )
                };
                let inertia = &data.inertia[i];
                let hi = data.h[i];
                dke += tq.dot(&hi);
                twist_dq[i * n + j] = tq;
                twist_dv[i * n + j] = tv;
                (dvq[i], daq[i], dvv[i], dav[i]) = (tq, aq, tv, av);
                dfq[i] = inertia.mul_motion(&aq)
                    + tq.cross_force(&hi)
                    + vi.cross_force(&inertia.mul_motion(&tq));
                dfv[i] = inertia.mul_motion(&av)
                    + tv.cross_force(&hi)
                    + vi.cross_force(&inertia.mul_motion(&tv));
            }
            for i in (j..end).rev() {
                let s = data.motion_subspace[i];
                did_dq[(i, j)] = s.dot(&dfq[i]);
                did_dv[(i, j)] = s.dot(&dfv[i]);
                if i > j {
                    let p = model.joints[i].parent.unwrap();
                    let li = data.parent_m_body[i];
                    let (fq, fv) = (li.act_force(&dfq[i]), li.act_force(&dfv[i]));
                    dfq[p] += fq;
                    dfv[p] += fv;
                }
            }
            let lj = data.parent_m_body[j];
            let mut gq = lj.act_force(&(dfq[j] + data.motion_subspace[j].cross_force(&data.f[j])));
            let mut gv = lj.act_force(&dfv[j]);
            let mut k = model.joints[j].parent;
            while let Some(kk) = k {
                let s = data.motion_subspace[kk];
                did_dq[(kk, j)] = s.dot(&gq);
                did_dv[(kk, j)] = s.dot(&gv);
                let lk = data.parent_m_body[kk];
                gq = lk.act_force(&gq);
                gv = lk.act_force(&gv);
                k = model.joints[kk].parent;
            }
            dkinetic[j] = 2.0 * dke;
        }
        (did_dq, did_dv, dkinetic, twist_dq, twist_dv)
    }

    /// The one-pass derivatives equal the former per-direction tangent propagation (to 1e-12
    /// relative) and central differences of RNEA and of the forward dynamics (to 1e-6), at
    /// random states of the 2-DOF arm, the UR5, a branching tree with a prismatic joint and the
    /// human arm; both `rnea_derivatives` at a random acceleration and
    /// `forward_dynamics_derivatives`, and the body-twist Jacobians and `∂(vᵀMv)/∂q`.
    #[test]
    fn one_pass_derivatives_equal_tangent_reference_and_differences() {
        let root = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/robots/");
        let arm = concat!(env!("CARGO_MANIFEST_DIR"), "/robots/human_arm_planar.urdf");
        let files = [
            format!("{root}arm2dof.urdf"),
            format!("{root}ur5_robot.urdf"),
            format!("{root}tree_test.urdf"),
            arm.to_string(),
        ];
        let mut seed = 12345u64;
        let mut uniform = |lo: f64, hi: f64| {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            lo + (hi - lo) * ((seed >> 11) as f64 / (1u64 << 53) as f64)
        };
        for file in &files {
            let model = load_urdf(file).unwrap();
            let n = model.nv();
            for _ in 0..4 {
                let mut z = |s: f64| -> Vec<f64> { (0..n).map(|_| uniform(-s, s)).collect() };
                let (q, v, a, tau) = (z(2.0), z(2.0), z(3.0), z(5.0));
                let close = |x: f64, y: f64, tol: f64| (x - y).abs() <= tol * (1.0 + y.abs());
                // inverse dynamics: one pass against the reference and differences
                let mut data = Data::<f64>::new(&model);
                model.rnea_derivatives(&mut data, &q, &v, &a);
                let (rq, rv, rk, tq, tv) = tangent_reference(&model, &data, &v);
                for (what, x, y) in [
                    ("did_dq", data.did_dq.as_slice(), rq.as_slice()),
                    ("did_dv", data.did_dv.as_slice(), rv.as_slice()),
                    ("dkinetic_dq", data.dkinetic_dq.as_slice(), &rk[..]),
                ] {
                    for (x, y) in x.iter().zip(y) {
                        assert!(close(*x, *y, 1e-12), "{file}: {what} {x} vs {y}");
                    }
                }
                for (x, y) in data
                    .body_twist_dq
                    .iter()
                    .chain(&data.body_twist_dv)
                    .zip(tq.iter().chain(&tv))
                {
                    let d = (x.angular - y.angular).norm() + (x.linear - y.linear).norm();
                    assert!(
                        d <= 1e-12 * (1.0 + y.angular.norm() + y.linear.norm()),
                        "{file}"
                    );
                }
                let h = 1e-6;
                let mut fd = Data::<f64>::new(&model);
                for c in 0..n {
                    let mut diff = |dq: f64, dv: f64| -> Vec<f64> {
                        let (mut qp, mut vp) = (q.clone(), v.clone());
                        qp[c] += dq;
                        vp[c] += dv;
                        let tp = model.rnea(&mut fd, &qp, &vp, &a).as_slice().to_vec();
                        qp[c] -= 2.0 * dq;
                        vp[c] -= 2.0 * dv;
                        let tm = model.rnea(&mut fd, &qp, &vp, &a);
                        tp.iter()
                            .zip(tm.iter())
                            .map(|(p, m)| (p - m) / (2.0 * h))
                            .collect()
                    };
                    let (cq, cv) = (diff(h, 0.0), diff(0.0, h));
                    for r in 0..n {
                        assert!(close(data.did_dq[(r, c)], cq[r], 1e-6), "{file}: dID/dq");
                        assert!(close(data.did_dv[(r, c)], cv[r], 1e-6), "{file}: dID/dv");
                    }
                }
                // forward dynamics: the reference at a = ddq, and differences of FD
                assert!(model.forward_dynamics_derivatives(&mut data, &q, &v, &tau));
                // the reference reads the RNEA body quantities at (q, v, ddq), which the
                // in-plane forward dynamics does not fill
                let mut at_ddq = Data::<f64>::new(&model);
                model.rnea(&mut at_ddq, &q, &v, data.ddq.as_slice());
                let (rq, rv, _, _, _) = tangent_reference(&model, &at_ddq, &v);
                let want_q = -(&data.mass_inverse * &rq);
                let want_v = -(&data.mass_inverse * &rv);
                for (x, y) in data
                    .da_dq
                    .iter()
                    .chain(data.da_dv.iter())
                    .zip(want_q.iter().chain(want_v.iter()))
                {
                    assert!(close(*x, *y, 1e-11), "{file}: da {x} vs {y}");
                }
                for c in 0..n {
                    let mut diff = |dq: f64, dv: f64| -> Vec<f64> {
                        let (mut qp, mut vp) = (q.clone(), v.clone());
                        qp[c] += dq;
                        vp[c] += dv;
                        assert!(model.forward_dynamics(&mut fd, &qp, &vp, &tau));
                        let ap = fd.ddq.as_slice().to_vec();
                        qp[c] -= 2.0 * dq;
                        vp[c] -= 2.0 * dv;
                        assert!(model.forward_dynamics(&mut fd, &qp, &vp, &tau));
                        ap.iter()
                            .zip(fd.ddq.iter())
                            .map(|(p, m)| (p - m) / (2.0 * h))
                            .collect()
                    };
                    let (cq, cv) = (diff(h, 0.0), diff(0.0, h));
                    for r in 0..n {
                        assert!(close(data.da_dq[(r, c)], cq[r], 1e-6), "{file}: da/dq");
                        assert!(close(data.da_dv[(r, c)], cv[r], 1e-6), "{file}: da/dv");
                    }
                }
            }
        }
    }

    /// What the q-direction tangents leave out equals full dual-number passes of
    /// [`Model::forward_dynamics_derivatives`] along each v direction `v_d` (the former
    /// tangents) to round-off, on the 2-DOF arm, the UR5 and a branching tree: the v–v second
    /// derivatives of `a` (`acceleration_vv` against `∂(∂a/∂v)/∂v_d`, by the quadratic form of
    /// the zero-gravity RNEA), and by symmetry the q–v ones from the q directions
    /// (`∂(∂a/∂q_c)/∂v_d` against `∂(∂a/∂v_d)/∂q_c`, and the same for the body-twist
    /// Jacobians); the twists' v–v second derivatives vanish.
    #[test]
    fn the_q_directions_give_every_second_derivative_of_the_v_directions() {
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
            assert_eq!(t.data.len(), n);
            let scale = t.acceleration_vv.iter().fold(1.0f64, |m, x| m.max(x.abs()));
            let close = |x: f64, y: f64, s: f64| (x - y).abs() <= 1e-11 * s.max(1.0);
            let qd: Vec<Dual64> = q.iter().map(|&x| Dual64::from_re(x)).collect();
            let td: Vec<Dual64> = tau.iter().map(|&x| Dual64::from_re(x)).collect();
            for d in 0..n {
                let vd: Vec<Dual64> = (0..n)
                    .map(|i| Dual64::new(v[i], if i == d { 1.0 } else { 0.0 }))
                    .collect();
                let mut full = Data::new(&model);
                full.use_general_algorithms();
                assert!(model.forward_dynamics_derivatives(&mut full, &qd, &vd, &td));
                for c in 0..n {
                    for r in 0..n {
                        let vv = t.acceleration_vv[r + n * (c + n * d)];
                        let want = full.da_dv[(r, c)].eps;
                        assert!(
                            close(vv, want, scale),
                            "{file}: a_vv[{r},{c},{d}] {vv} vs {want}"
                        );
                        let qv = t.data[c].da_dv[(r, d)].eps;
                        let want = full.da_dq[(r, c)].eps;
                        assert!(
                            close(qv, want, want.abs()),
                            "{file}: a_qv[{r},{c},{d}] {qv} vs {want}"
                        );
                        assert_eq!(full.mass_inverse[(r, c)].eps, 0.0);
                    }
                    for i in 0..n {
                        let (x, y) = (
                            t.data[c].body_twist_dv[i * n + d],
                            full.body_twist_dq[i * n + c],
                        );
                        let (xv, yv) = (
                            x.angular.iter().chain(x.linear.iter()),
                            y.angular.iter().chain(y.linear.iter()),
                        );
                        for (a, b) in xv.zip(yv) {
                            assert!(
                                close(a.eps, b.eps, b.eps.abs()),
                                "{file}: twist_qv body {i}, {c}, {d}"
                            );
                        }
                        let w = full.body_twist_dv[i * n + c];
                        assert!(w
                            .angular
                            .iter()
                            .chain(w.linear.iter())
                            .all(|x| x.eps == 0.0));
                    }
                }
            }
        }
    }
}
