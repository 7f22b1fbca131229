//! The derivative pass of [`super::derivatives`] for **planar serial chains**, in planar spatial
//! algebra: three-component twists and wrenches instead of six.
//!
//! A chain qualifies when joint i's parent is joint i − 1 (joint 0 on the base), every joint is
//! revolute, and every joint axis is parallel (or anti-parallel) to one world direction `n̂` at
//! `q = 0` — then at every `q` too: with `R_i(0) a_i = σ_i n̂` (σ_i = ±1),
//! `R_i(q) = Rot(n̂, Σ_{j≤i} σ_j q_j) R_i(0)`, so the bodies move in planes normal to `n̂`
//! (the human arm of `human_arm`, planar test arms). Offsets along `n̂`, products of inertia
//! and a gravity component along `n̂` are allowed: they change only the wrench components a
//! planar motion does no work against.
//!
//! In a world basis `(e₁, e₂, n̂)` at the world origin, a planar twist is `(ω, v_x, v_y)`
//! (rotation rate about `n̂`, in-plane velocity of the point at the origin), a planar wrench
//! `(n, f_x, f_y)` (moment about `n̂`, in-plane force), and a body's inertia in origin form
//! `(m, h = m c, I_o = I_n + m |c|²)` with `c` the in-plane centre of mass and `I_n = a_iᵀ I_c a_i`
//! the inertia about the axis through it. With `n̂ × (x, y) = (−y, x)`:
//! `(ω₁, v₁) × (ω₂, v₂) = (0, ω₁ n̂×v₂ − ω₂ n̂×v₁)`, `(ω, v) ×* (n, f) = (v × f, ω n̂×f)`,
//! `I (ω, v) = (I_o ω + h × v, m v + ω n̂×h)`, and the rate `İ = v×*I − I v×` of a body moving
//! with twist `(ω, v)` is the origin-form inertia `(0, m v + ω n̂×h, 2 h·v)`. The 3-D
//! derivative pass projected on these components is exactly this pass (the components it drops
//! never meet a planar twist), so the formulas of [`super::derivatives`] carry over unchanged,
//! each product about a quarter of the 3-D cost. The body-twist Jacobians are lifted back to the
//! body frames: the world twist `(ω n̂, x e₁ + y e₂)` is `(ω σ_i a_i, (x − ω o_y) R_iᵀe₁ +
//! (y + ω o_x) R_iᵀe₂)` in body i, `o` the in-plane position of its origin.

use super::data::Data;
use super::model::{JointKind, Model};
use super::spatial::{cast3, mat_t_vec, scalar, Motion, Transform};
use nalgebra::{RealField, Vector3};

/// Where the axis-alignment test of [`PlanarChain::detect`] draws the line:
/// `|σ_i R_i(0) a_i − n̂|` (unit vectors, so about the angle between the axes in rad).
const PARALLEL_TOLERANCE: f64 = 1e-12;

/// The constants of a planar serial chain (see the module doc), in scalar type `T`.
#[derive(Clone, Debug)]
pub(crate) struct PlanarChain<T: RealField + Copy> {
    /// The plane basis `e₁, e₂` (world coordinates; `e₁ × e₂ = n̂`).
    e1: Vector3<T>,
    e2: Vector3<T>,
    /// Per body: `σ_i a_i`, the body-frame coordinates of `n̂`.
    normal_in_body: Vec<Vector3<T>>,
    /// Per body: σ_i = ±1, the sense of joint i's rotation about `n̂`.
    sense: Vec<T>,
    /// Per body: mass (kg), centre of mass in the body frame (m), inertia about the axis
    /// through the centre of mass `a_iᵀ I_c a_i` (kg·m²).
    mass: Vec<T>,
    com: Vec<Vector3<T>>,
    inertia_normal: Vec<T>,
    /// Per-body scratch of the pass.
    bodies: Vec<PlanarBody<T>>,
}

/// A planar twist `(ω, v_x, v_y)` in the world basis at the world origin.
#[derive(Clone, Copy, Debug)]
struct Twist<T> {
    w: T,
    x: T,
    y: T,
}

/// A planar wrench `(n, f_x, f_y)` in the world basis at the world origin.
#[derive(Clone, Copy, Debug)]
struct Wrench<T> {
    n: T,
    x: T,
    y: T,
}

/// A planar inertia in origin form `(m, h_x, h_y, I_o)`.
#[derive(Clone, Copy, Debug)]
struct Inertia<T> {
    m: T,
    hx: T,
    hy: T,
    io: T,
}

/// Per-body quantities of the pass (the planar [`super::data::WorldBody`]).
#[derive(Clone, Copy, Debug)]
struct PlanarBody<T> {
    s: Twist<T>,
    beta: Twist<T>,
    gamma: Twist<T>,
    composite: Inertia<T>,
    rate: Inertia<T>,
    h: Wrench<T>,
    f: Wrench<T>,
    /// `R_iᵀe₁`, `R_iᵀe₂` and the in-plane origin `(o_x, o_y)`: the lift to body i's frame.
    b1: Vector3<T>,
    b2: Vector3<T>,
    ox: T,
    oy: T,
}

impl<T: RealField + Copy> Twist<T> {
    fn zero() -> Self {
        let z = T::zero();
        Self { w: z, x: z, y: z }
    }
    #[inline]
    fn add(self, o: Self) -> Self {
        Self {
            w: self.w + o.w,
            x: self.x + o.x,
            y: self.y + o.y,
        }
    }
    #[inline]
    fn scale(self, s: T) -> Self {
        Self {
            w: self.w * s,
            x: self.x * s,
            y: self.y * s,
        }
    }
    /// `self × o = (0, ω₁ n̂×v₂ − ω₂ n̂×v₁)`.
    #[inline]
    fn cross(self, o: Self) -> Self {
        Self {
            w: T::zero(),
            x: o.w * self.y - self.w * o.y,
            y: self.w * o.x - o.w * self.x,
        }
    }
    /// `self ×* f = (v × f, ω n̂×f)`.
    #[inline]
    fn cross_force(self, f: Wrench<T>) -> Wrench<T> {
        Wrench {
            n: self.x * f.y - self.y * f.x,
            x: -self.w * f.y,
            y: self.w * f.x,
        }
    }
    /// `ω n + v·f`.
    #[inline]
    fn dot(self, f: Wrench<T>) -> T {
        self.w * f.n + self.x * f.x + self.y * f.y
    }
}

impl<T: RealField + Copy> Wrench<T> {
    #[inline]
    fn add(self, o: Self) -> Self {
        Self {
            n: self.n + o.n,
            x: self.x + o.x,
            y: self.y + o.y,
        }
    }
    #[inline]
    fn sub(self, o: Self) -> Self {
        Self {
            n: self.n - o.n,
            x: self.x - o.x,
            y: self.y - o.y,
        }
    }
}

impl<T: RealField + Copy> Inertia<T> {
    /// `I (ω, v) = (I_o ω + h × v, m v + ω n̂×h)`.
    #[inline]
    fn mul(self, t: Twist<T>) -> Wrench<T> {
        Wrench {
            n: self.io * t.w + self.hx * t.y - self.hy * t.x,
            x: self.m * t.x - t.w * self.hy,
            y: self.m * t.y + t.w * self.hx,
        }
    }
    /// The rate `v×*I − I v×` of this inertia moving with twist `t`: `(0, m v + ω n̂×h, 2 h·v)`.
    #[inline]
    fn rate(self, t: Twist<T>) -> Self {
        let two = T::one() + T::one();
        Self {
            m: T::zero(),
            hx: self.m * t.x - t.w * self.hy,
            hy: self.m * t.y + t.w * self.hx,
            io: two * (self.hx * t.x + self.hy * t.y),
        }
    }
    #[inline]
    fn add_assign(&mut self, o: &Self) {
        self.m += o.m;
        self.hx += o.hx;
        self.hy += o.hy;
        self.io += o.io;
    }
}

impl PlanarChain<f64> {
    /// The chain's constants if `model` is a planar serial chain (module doc), else `None`.
    pub(crate) fn detect(model: &Model) -> Option<Self> {
        let n = model.nv();
        if n == 0 {
            return None;
        }
        let mut normal: Option<Vector3<f64>> = None;
        let mut world = Transform::<f64>::identity();
        let (mut normal_in_body, mut sense) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for (i, joint) in model.joints.iter().enumerate() {
            let chained = match joint.parent {
                None => i == 0,
                Some(p) => p + 1 == i,
            };
            let axis = match joint.kind {
                JointKind::Revolute { axis } if chained => axis,
                _ => return None,
            };
            world = world.compose(&joint.placement);
            let axis_world = world.rotation * axis;
            let nhat = *normal.get_or_insert_with(|| axis_world.normalize());
            let s = nhat.dot(&axis_world).signum();
            if (axis_world * s - nhat).norm() > PARALLEL_TOLERANCE {
                return None;
            }
            normal_in_body.push(axis * s);
            sense.push(s);
        }
        let nhat = normal?;
        // e₁: the world axis least aligned with n̂, made orthogonal to it
        let k = (0..3)
            .min_by(|&a, &b| nhat[a].abs().total_cmp(&nhat[b].abs()))
            .unwrap_or(0);
        let mut e1 = Vector3::zeros();
        e1[k] = 1.0;
        e1 -= nhat * nhat.dot(&e1);
        e1 /= e1.norm();
        let e2 = nhat.cross(&e1);
        let inertia = |i: usize| &model.joints[i].inertia;
        Some(Self {
            e1,
            e2,
            sense,
            mass: (0..n).map(|i| inertia(i).mass).collect(),
            com: (0..n).map(|i| inertia(i).com).collect(),
            inertia_normal: (0..n)
                .map(|i| {
                    let a = model.joints[i].kind.axis();
                    a.dot(&(inertia(i).inertia_com * a))
                })
                .collect(),
            normal_in_body,
            bodies: Vec::new(),
        })
    }

    /// The chain in scalar type `T`, with its scratch allocated.
    pub(crate) fn cast<T: RealField + Copy>(&self) -> PlanarChain<T> {
        let z = T::zero();
        let (tw, wr) = (Twist::zero(), Wrench { n: z, x: z, y: z });
        let inertia = Inertia {
            m: z,
            hx: z,
            hy: z,
            io: z,
        };
        let body = PlanarBody {
            s: tw,
            beta: tw,
            gamma: tw,
            composite: inertia,
            rate: inertia,
            h: wr,
            f: wr,
            b1: Vector3::zeros(),
            b2: Vector3::zeros(),
            ox: z,
            oy: z,
        };
        PlanarChain {
            e1: cast3(&self.e1),
            e2: cast3(&self.e2),
            normal_in_body: self.normal_in_body.iter().map(cast3).collect(),
            sense: self.sense.iter().map(|&s| scalar(s)).collect(),
            mass: self.mass.iter().map(|&m| scalar(m)).collect(),
            com: self.com.iter().map(cast3).collect(),
            inertia_normal: self.inertia_normal.iter().map(|&i| scalar(i)).collect(),
            bodies: vec![body; self.mass.len()],
        }
    }
}

impl<T: RealField + Copy> PlanarChain<T> {
    /// Body i's frame coordinates of the world twist `t` (module doc).
    #[inline]
    fn lift(&self, i: usize, t: Twist<T>) -> Motion<T> {
        let b = &self.bodies[i];
        let (lx, ly) = (t.x - t.w * b.oy, t.y + t.w * b.ox);
        Motion::new(self.normal_in_body[i] * t.w, b.b1 * lx + b.b2 * ly)
    }

    /// Body i's geometry at the configuration of `world_m_body`: `R_iᵀe₁`, `R_iᵀe₂`, the
    /// in-plane origin, and the planar inertia at the world origin.
    #[inline(always)]
    fn geometry(&self, i: usize, x: &Transform<T>) -> (Vector3<T>, Vector3<T>, T, T, Inertia<T>) {
        let (b1, b2) = (
            mat_t_vec(&x.rotation, &self.e1),
            mat_t_vec(&x.rotation, &self.e2),
        );
        let (ox, oy) = (self.e1.dot(&x.translation), self.e2.dot(&x.translation));
        let (m, com) = (self.mass[i], self.com[i]);
        let (cx, cy) = (ox + b1.dot(&com), oy + b2.dot(&com));
        let inertia = Inertia {
            m,
            hx: m * cx,
            hy: m * cy,
            io: self.inertia_normal[i] + m * (cx * cx + cy * cy),
        };
        (b1, b2, ox, oy, inertia)
    }

    /// Body i's lift geometry and axis at the configuration of `x` (its `world_m_body`) into
    /// the pass's scratch (`s`, `b1`, `b2`, `ox`, `oy` of `bodies[i]`, so that [`Self::lift`]
    /// works for body i); returns the axis `S_i` and the planar inertia at the world origin.
    #[inline]
    fn place(&mut self, i: usize, x: &Transform<T>) -> (Twist<T>, Inertia<T>) {
        let (b1, b2, ox, oy, inertia) = self.geometry(i, x);
        let s = self.axis(i, ox, oy);
        let body = &mut self.bodies[i];
        (body.s, body.b1, body.b2, body.ox, body.oy) = (s, b1, b2, ox, oy);
        (s, inertia)
    }

    /// Joint i's axis `S_i = σ_i (1, o_y, −o_x)` (rotation about its origin).
    #[inline]
    fn axis(&self, i: usize, ox: T, oy: T) -> Twist<T> {
        let sg = self.sense[i];
        Twist {
            w: sg,
            x: sg * oy,
            y: -sg * ox,
        }
    }
}

impl PlanarChain<f64> {
    /// [`Model::planar_kinetic_gauss_newton`] for `n` bodies (a literal where the caller
    /// dispatches on it).
    #[inline(always)]
    fn kinetic_gauss_newton_n(
        &self,
        n: usize,
        weight: f64,
        gradient: &mut [f64],
        hessian: &mut [f64],
        ld: usize,
    ) {
        let two_w = 2.0 * weight;
        // direction a < n: q_a (twist β_a), else q̇_(a−n) (twist S_(a−n)); its joint
        let direction = |a: usize| {
            if a < n {
                (self.bodies[a].beta, a)
            } else {
                (self.bodies[a - n].s, a - n)
            }
        };
        for a in 0..2 * n {
            let (ta, ja) = direction(a);
            gradient[a] += two_w * ta.dot(self.bodies[ja].h);
            for b in a..2 * n {
                let (tb, jb) = direction(b);
                let v = two_w * ta.dot(self.bodies[ja.max(jb)].composite.mul(tb));
                hessian[a * ld + b] += v;
                if a != b {
                    hessian[b * ld + a] += v;
                }
            }
        }
    }
}

impl Model {
    /// The joint-space mass matrix of a planar serial chain in planar algebra, at the
    /// configuration of the last [`Model::forward_kinematics`]: `M_ji = M_ij = S_j·(I^C_i S_i)`
    /// for `j ≤ i`, with `I^C_i = Σ_{l≥i} I_l` the subtree's inertia at the world origin, into
    /// `data.mass_matrix`. Unlike the composite-rigid-body pass it leaves `data.composite` as it
    /// was (the dual-number [`super::Tangents`] use it). Returns false (nothing done) unless
    /// `data` runs the planar algorithms.
    pub(crate) fn planar_mass_matrix<T: RealField + Copy>(&self, data: &mut Data<T>) -> bool {
        let n = self.nv();
        let Data {
            world_m_body,
            planar,
            mass_matrix,
            ..
        } = data;
        let Some(chain) = planar.as_mut() else {
            return false;
        };
        for i in 0..n {
            let (_, inertia) = chain.place(i, &world_m_body[i]);
            chain.bodies[i].composite = inertia;
        }
        for i in (1..n).rev() {
            let c = chain.bodies[i].composite;
            chain.bodies[i - 1].composite.add_assign(&c);
        }
        for i in 0..n {
            let p = chain.bodies[i].composite.mul(chain.bodies[i].s);
            for j in 0..=i {
                let m = chain.bodies[j].s.dot(p);
                mass_matrix[(j, i)] = m;
                mass_matrix[(i, j)] = m;
            }
        }
        true
    }

    /// The velocity part of the forward dynamics for a planar serial chain, in planar algebra,
    /// after [`Model::forward_dynamics_position`] at the same `q`: the nonlinear effects
    /// `b(q, v) = ID(q, v, 0)` (planar RNEA: `v_i = v_{i−1} + S_i q̇_i`,
    /// `a_i = a_{i−1} + β_i q̇_i`, `f_i = I_i a_i + v_i ×* I_i v_i`, `b_i = S_i·Σ_{l≥i} f_l`)
    /// into `data.nle`, `a = M⁻¹(τ − b)` into `data.ddq`, `τ` into `data.tau` and the body
    /// twists `v_i` (body frames) into `data.v`. Unlike [`Model::forward_dynamics`] it leaves
    /// the other RNEA body quantities (accelerations, momenta, wrenches) as they were: the
    /// dual-number [`super::Tangents`] use it, whose readers (the exact Hessians) need `a`, the
    /// twists and the derivative pass only. Returns false (nothing done) unless `data` runs
    /// the planar algorithms.
    pub(crate) fn planar_forward_dynamics_velocity<T: RealField + Copy>(
        &self,
        data: &mut Data<T>,
        v: &[T],
        tau: &[T],
    ) -> bool {
        let n = self.nv();
        let Data {
            world_m_body,
            gravity,
            planar,
            nle,
            ddq,
            v: twists,
            tau: data_tau,
            mass_inverse,
            ..
        } = data;
        let Some(chain) = planar.as_mut() else {
            return false;
        };
        let (mut vp, mut ap) = (
            Twist::zero(),
            Twist {
                w: T::zero(),
                x: -chain.e1.dot(gravity),
                y: -chain.e2.dot(gravity),
            },
        );
        for i in 0..n {
            let (s, inertia) = chain.place(i, &world_m_body[i]);
            let vi = vp.add(s.scale(v[i]));
            let ai = ap.add(vp.cross(s).scale(v[i]));
            chain.bodies[i].f = inertia.mul(ai).add(vi.cross_force(inertia.mul(vi)));
            twists[i] = chain.lift(i, vi);
            (vp, ap) = (vi, ai);
        }
        for i in (0..n).rev() {
            let f = chain.bodies[i].f;
            nle[i] = chain.bodies[i].s.dot(f);
            if i > 0 {
                let up = &mut chain.bodies[i - 1];
                up.f = up.f.add(f);
            }
        }
        for i in 0..n {
            let mut a = T::zero();
            for k in 0..n {
                a += mass_inverse[(i, k)] * (tau[k] - nle[k]);
            }
            ddq[i] = a;
            data_tau[i] = tau[i];
        }
        true
    }

    /// The Gauss–Newton derivatives of the kinetic metric `φ = vᵀM(q)v = Σ_i v_i·(I_i v_i)` of a
    /// planar serial chain, from the last [`Model::planar_derivatives_pass`] on `data` (at the
    /// knot's `(q, v)`): in the world basis the twist Jacobians are `∂v_i/∂q_j = β_j` and
    /// `∂v_i/∂q̇_j = S_j` for every body i of joint j's subtree (zero otherwise), so with the
    /// subtree inertias `I^C_j = Σ_{l≥j} I_l` and momenta `H_j = Σ_{l≥j} I_l v_l` of the pass,
    /// the gradient is `2 β_j·H_j` (q_j) and `2 S_j·H_j` (q̇_j), and the Gauss–Newton matrix
    /// `2 Σ_i J_iᵀ I_i J_i` has the entry `2 t_a·(I^C_k t_b)` for directions a, b (twists
    /// `t_a`, `t_b` of joints `j_a`, `j_b`) with `k = max(j_a, j_b)`. Adds `weight` times them
    /// to `gradient[..2n]` and to the leading 2n × 2n block of `hessian` (column-major, leading
    /// dimension `ld`), both triangles the same numbers. Returns false (nothing added) unless
    /// `data` runs the planar algorithms.
    pub(crate) fn planar_kinetic_gauss_newton(
        &self,
        data: &Data<f64>,
        weight: f64,
        gradient: &mut [f64],
        hessian: &mut [f64],
        ld: usize,
    ) -> bool {
        let Some(chain) = data.planar.as_ref() else {
            return false;
        };
        let n = self.nv();
        with_literal_nv!(
            n,
            chain.kinetic_gauss_newton_n(n, weight, gradient, hessian, ld)
        );
        true
    }

    /// The derivative pass of [`super::derivatives`] (`∂ID/∂q`, `∂ID/∂v`, `∂(vᵀMv)/∂q` and the
    /// body-twist Jacobians at `(q, v, a)`, `q` that of the last forward kinematics) for a
    /// planar serial chain, in planar algebra (module doc), from `world_m_body`, the joint
    /// axes, gravity and the chain's constants.
    pub(crate) fn planar_derivatives_pass<T: RealField + Copy>(
        &self,
        data: &mut Data<T>,
        v: &[T],
        a: &[T],
    ) {
        let n = self.nv();
        with_literal_nv!(n, self.planar_derivatives_pass_n(n, data, v, a));
    }

    /// [`Model::planar_derivatives_pass`] for `n = self.nv()` (a literal where the caller
    /// dispatches on it).
    #[inline(always)]
    fn planar_derivatives_pass_n<T: RealField + Copy>(
        &self,
        n: usize,
        data: &mut Data<T>,
        v: &[T],
        a: &[T],
    ) {
        let two = T::one() + T::one();
        let Data {
            world_m_body,
            motion_subspace,
            gravity,
            did_dq,
            did_dv,
            dkinetic_dq,
            body_twist_dq,
            body_twist_dv,
            planar,
            ..
        } = data;
        let Some(chain) = planar.as_mut() else {
            return;
        };
        // forward: axes, their rates, twists, accelerations, inertias, momenta, own wrenches
        let base = Twist {
            w: T::zero(),
            x: -chain.e1.dot(gravity),
            y: -chain.e2.dot(gravity),
        };
        let (mut vp, mut ap) = (Twist::zero(), base);
        for i in 0..n {
            let (b1, b2, ox, oy, inertia) = chain.geometry(i, &world_m_body[i]);
            let s = chain.axis(i, ox, oy);
            let beta = vp.cross(s);
            let vi = vp.add(s.scale(v[i]));
            let ai = ap.add(s.scale(a[i])).add(beta.scale(v[i]));
            let h = inertia.mul(vi);
            chain.bodies[i] = PlanarBody {
                s,
                beta,
                gamma: ap.cross(s).add(vp.cross(beta)),
                composite: inertia,
                rate: inertia.rate(vi),
                h,
                f: inertia.mul(ai).add(vi.cross_force(h)),
                b1,
                b2,
                ox,
                oy,
            };
            (vp, ap) = (vi, ai);
        }
        // backward: subtree sums complete when a body is reached; every j < i is an ancestor
        let (dq, dv) = (did_dq.as_mut_slice(), did_dv.as_mut_slice());
        let zero = Motion::zero();
        for i in (0..n).rev() {
            let b = chain.bodies[i];
            let (s, beta, gamma, h) = (b.s, b.beta, b.gamma, b.h);
            let s_h = s.cross_force(h);
            let ds = b.rate.mul(s);
            let p = b.composite.mul(s);
            let q = ds.sub(s_h);
            dkinetic_dq[i] = two * beta.dot(h);
            dq[i * n + i] = gamma.dot(p) + beta.dot(q);
            dv[i * n + i] = s.dot(q) + two * beta.dot(p);
            let (tq, tv) = (
                &mut body_twist_dq[i * n..i * n + n],
                &mut body_twist_dv[i * n..i * n + n],
            );
            tq[i] = chain.lift(i, beta);
            tv[i] = motion_subspace[i];
            tq[i + 1..].fill(zero);
            tv[i + 1..].fill(zero);
            if i > 0 {
                let w = s
                    .cross_force(b.f)
                    .add(b.composite.mul(gamma))
                    .add(b.rate.mul(beta))
                    .add(beta.cross_force(h));
                let u = ds.add(s_h).add(b.composite.mul(beta.scale(two)));
                for j in 0..i {
                    let bj = chain.bodies[j];
                    dq[j * n + i] = bj.gamma.dot(p) + bj.beta.dot(q);
                    dv[j * n + i] = bj.s.dot(q) + two * bj.beta.dot(p);
                    dq[i * n + j] = bj.s.dot(w);
                    dv[i * n + j] = bj.s.dot(u);
                    tq[j] = chain.lift(i, bj.beta);
                    tv[j] = chain.lift(i, bj.s);
                }
                let up = &mut chain.bodies[i - 1];
                up.composite.add_assign(&b.composite);
                up.rate.add_assign(&b.rate);
                up.h = up.h.add(h);
                up.f = up.f.add(b.f);
            }
        }
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use crate::dynamics::{load_urdf, parse_urdf};
    use num_dual::Dual64;

    /// A three-link chain in a tilted plane: a rotated base, joint 2 anti-parallel to joint 1,
    /// offsets along the normal, products of inertia and centres of mass off the plane, so that
    /// gravity has components in and out of the plane. `third_axis` is joint 3's axis.
    fn tilted_chain(third_axis: &str) -> String {
        let link = |name: &str, xyz: &str, m: f64, products: (f64, f64, f64)| {
            format!(
                r#"<link name="{name}"><inertial><origin xyz="{xyz}" rpy="0.2 -0.1 0.3"/>
                <mass value="{m}"/><inertia ixx="0.021" ixy="{}" ixz="{}" iyy="0.034" iyz="{}"
                izz="0.017"/></inertial></link>"#,
                products.0, products.1, products.2
            )
        };
        let joint = |name: &str, parent: &str, child: &str, xyz: &str, rpy: &str, axis: &str| {
            format!(
                r#"<joint name="{name}" type="revolute"><parent link="{parent}"/>
                <child link="{child}"/><origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>
                <limit lower="-3" upper="3" velocity="10" effort="80"/></joint>"#
            )
        };
        format!(
            r#"<robot name="tilted"><link name="base"/>{}{}{}{}{}{}</robot>"#,
            link("l1", "0.12 0.03 0.05", 1.7, (0.003, -0.002, 0.001)),
            link("l2", "0.2 -0.04 -0.06", 1.1, (-0.001, 0.002, 0.0015)),
            link("l3", "0.05 0.02 0.1", 0.6, (0.0005, 0.0, -0.001)),
            joint("j1", "base", "l1", "0.1 -0.2 0.3", "0.4 -0.3 0.7", "0 0 1"),
            joint(
                "j2",
                "l1",
                "l2",
                "0.3 0.05 0.08",
                "1.5707963267948966 0 0",
                "0 -1 0"
            ),
            joint(
                "j3",
                "l2",
                "l3",
                "0.25 -0.07 0.02",
                "0 0 -1.5707963267948966",
                third_axis
            ),
        )
    }

    /// Deterministic test states `(q, v, x)` of `n` coordinates, the k-th of a sequence.
    pub(in crate::dynamics) fn states(n: usize, k: usize) -> [Vec<f64>; 3] {
        let z = |i: usize, s: f64| -> Vec<f64> {
            (0..n)
                .map(|j| s * (0.37 + 1.3 * (i + 3 * k + j) as f64).sin())
                .collect()
        };
        [z(0, 2.0), z(1, 1.5), z(2, 3.0)]
    }

    /// Which models are planar chains: the arms and the tilted chain are; the UR5, a branching
    /// tree (with a prismatic joint) and the tilted chain with a third axis off the normal, by
    /// 90° or by 1e-6 rad, are not.
    #[test]
    fn planar_chains_are_recognised_and_others_are_not() {
        let root = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/robots/");
        let arm = concat!(env!("CARGO_MANIFEST_DIR"), "/robots/human_arm_planar.urdf");
        let planar = |m: &Model| PlanarChain::detect(m).is_some();
        assert!(planar(&load_urdf(arm).unwrap()));
        assert!(planar(&load_urdf(format!("{root}arm2dof.urdf")).unwrap()));
        assert!(planar(
            &parse_urdf(&tilted_chain("1 0 0"), "tilted").unwrap()
        ));
        assert!(!planar(
            &parse_urdf(&tilted_chain("0 1 0"), "tilted").unwrap()
        ));
        // an axis a micro-radian off the others: not planar
        assert!(!planar(
            &parse_urdf(&tilted_chain("1 0.000001 0"), "tilted").unwrap()
        ));
        assert!(!planar(
            &load_urdf(format!("{root}ur5_robot.urdf")).unwrap()
        ));
        assert!(!planar(
            &load_urdf(format!("{root}tree_test.urdf")).unwrap()
        ));
        let tilted = PlanarChain::detect(&parse_urdf(&tilted_chain("1 0 0"), "t").unwrap());
        assert_eq!(tilted.unwrap().sense, vec![1.0, -1.0, -1.0]);
    }

    /// The planar pass gives the general pass's `∂ID/∂q`, `∂ID/∂v`, `∂(vᵀMv)/∂q`, body-twist
    /// Jacobians and `∂a/∂(q, v)` to round-off (1e-12 relative), through both
    /// `rnea_derivatives` and `forward_dynamics_derivatives` in `f64`, and `∂a/∂q` with its
    /// derivative along `q_0` in dual numbers, on the human arm, the 2-DOF test arm and the
    /// tilted chain.
    #[test]
    fn the_planar_pass_equals_the_general_pass() {
        let root = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/robots/");
        let arm = concat!(env!("CARGO_MANIFEST_DIR"), "/robots/human_arm_planar.urdf");
        let models = [
            load_urdf(arm).unwrap(),
            load_urdf(format!("{root}arm2dof.urdf")).unwrap(),
            parse_urdf(&tilted_chain("1 0 0"), "tilted").unwrap(),
        ];
        let close = |x: f64, y: f64, scale: f64| (x - y).abs() <= 1e-12 * (1.0 + scale);
        for model in &models {
            let n = model.nv();
            for k in 0..5 {
                let [q, v, x] = states(n, k);
                let (mut fast, mut general) = (Data::<f64>::new(model), Data::<f64>::new(model));
                general.use_general_algorithms();
                assert!(fast.uses_planar_algorithms() && !general.uses_planar_algorithms());
                for forward in [false, true] {
                    for d in [&mut fast, &mut general] {
                        if forward {
                            assert!(model.forward_dynamics_derivatives(d, &q, &v, &x));
                        } else {
                            model.rnea_derivatives(d, &q, &v, &x);
                        }
                    }
                    let scale = general.did_dq.amax() + general.did_dv.amax();
                    let pairs = [
                        (&fast.did_dq, &general.did_dq),
                        (&fast.did_dv, &general.did_dv),
                        (&fast.da_dq, &general.da_dq),
                        (&fast.da_dv, &general.da_dv),
                    ];
                    for (what, (a, b)) in ["did_dq", "did_dv", "da_dq", "da_dv"].iter().zip(pairs) {
                        if !forward && what.starts_with("da") {
                            continue;
                        }
                        let scale = if what.starts_with("da") {
                            b.amax()
                        } else {
                            scale
                        };
                        for (a, b) in a.iter().zip(b.iter()) {
                            assert!(close(*a, *b, scale), "{}: {what} {a} vs {b}", model.name);
                        }
                    }
                    for (a, b) in fast.dkinetic_dq.iter().zip(general.dkinetic_dq.iter()) {
                        assert!(close(*a, *b, general.dkinetic_dq.amax()), "{}", model.name);
                    }
                    for (a, b) in fast
                        .body_twist_dq
                        .iter()
                        .chain(&fast.body_twist_dv)
                        .zip(general.body_twist_dq.iter().chain(&general.body_twist_dv))
                    {
                        let d = (a.angular - b.angular).norm() + (a.linear - b.linear).norm();
                        let s = b.angular.norm() + b.linear.norm();
                        assert!(
                            d <= 1e-12 * (1.0 + s),
                            "{}: twist {a:?} vs {b:?}",
                            model.name
                        );
                    }
                }
                // dual numbers: values and derivatives along q_0
                let dual = |x: &[f64], e: bool| -> Vec<Dual64> {
                    x.iter()
                        .enumerate()
                        .map(|(i, &x)| Dual64::new(x, if e && i == 0 { 1.0 } else { 0.0 }))
                        .collect()
                };
                let (qd, vd, xd) = (dual(&q, true), dual(&v, false), dual(&x, false));
                let mut fast = Data::<Dual64>::new(model);
                let mut general = Data::<Dual64>::new(model);
                general.use_general_algorithms();
                assert!(model.forward_dynamics_derivatives(&mut fast, &qd, &vd, &xd));
                assert!(model.forward_dynamics_derivatives(&mut general, &qd, &vd, &xd));
                for (a, b) in fast.da_dq.iter().zip(general.da_dq.iter()) {
                    let s = general.da_dq.iter().map(|d| d.re.abs() + d.eps.abs()).sum();
                    assert!(
                        close(a.re, b.re, s) && close(a.eps, b.eps, s),
                        "{}",
                        model.name
                    );
                }
            }
        }
    }

    /// The dual-number tangents of a planar chain (the q directions' mass matrix by
    /// `planar_mass_matrix`, every direction's velocity part by
    /// `planar_forward_dynamics_velocity`) equal those of the general algorithms, along every q
    /// direction (and their v–v accelerations), to round-off (1e-12 relative, values and derivatives): `a`, `∂a/∂(q,
    /// v)`, `M`, `M⁻¹`, `b`, `τ`, `∂ID/∂(q, v)`, `∂(vᵀMv)/∂q`, the body twists and their Jacobians,
    /// on the human arm, the 2-DOF test arm and the tilted chain (gravity out of the plane).
    #[test]
    fn the_tangents_equal_those_of_the_general_algorithms() {
        use crate::dynamics::Tangents;
        let root = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/robots/");
        let arm = concat!(env!("CARGO_MANIFEST_DIR"), "/robots/human_arm_planar.urdf");
        let models = [
            load_urdf(arm).unwrap(),
            load_urdf(format!("{root}arm2dof.urdf")).unwrap(),
            parse_urdf(&tilted_chain("1 0 0"), "tilted").unwrap(),
        ];
        for model in &models {
            let n = model.nv();
            for k in 0..3 {
                let [q, v, tau] = states(n, k);
                let (mut fast, mut general) = (Tangents::new(model), Tangents::new(model));
                general.use_general_algorithms();
                assert!(model.tangents(&mut fast, &q, &v, &tau));
                assert!(model.tangents(&mut general, &q, &v, &tau));
                let close = |x: &Dual64, y: &Dual64| {
                    (x.re - y.re).abs() <= 1e-12 * (1.0 + y.re.abs())
                        && (x.eps - y.eps).abs() <= 1e-12 * (1.0 + y.eps.abs())
                };
                let motions = |m: &[Motion<Dual64>]| -> Vec<Dual64> {
                    m.iter()
                        .flat_map(|m| m.angular.iter().chain(m.linear.iter()).copied())
                        .collect()
                };
                // the tangents' fields (all but the RNEA accelerations, momenta, wrenches and
                // composite inertias), each flattened
                let fields = |d: &Data<Dual64>| -> Vec<(&'static str, Vec<Dual64>)> {
                    let m = |x: &nalgebra::DMatrix<Dual64>| x.as_slice().to_vec();
                    let c = |x: &nalgebra::DVector<Dual64>| x.as_slice().to_vec();
                    vec![
                        ("ddq", c(&d.ddq)),
                        ("da_dq", m(&d.da_dq)),
                        ("da_dv", m(&d.da_dv)),
                        ("mass_matrix", m(&d.mass_matrix)),
                        ("mass_inverse", m(&d.mass_inverse)),
                        ("nle", c(&d.nle)),
                        ("tau", c(&d.tau)),
                        ("did_dq", m(&d.did_dq)),
                        ("did_dv", m(&d.did_dv)),
                        ("dkinetic_dq", c(&d.dkinetic_dq)),
                        ("v", motions(&d.v)),
                        ("body_twist_dq", motions(&d.body_twist_dq)),
                        ("body_twist_dv", motions(&d.body_twist_dv)),
                    ]
                };
                // the fields with a non-zero derivative along some direction
                let mut moving = std::collections::BTreeSet::new();
                for d in 0..n {
                    let (a, b) = (&fast.data[d], &general.data[d]);
                    assert!(a.uses_planar_algorithms() && !b.uses_planar_algorithms());
                    for ((what, x), (_, y)) in fields(a).into_iter().zip(fields(b)) {
                        assert_eq!(x.len(), y.len());
                        for (x, y) in x.iter().zip(&y) {
                            assert!(
                                close(x, y),
                                "{}, state {k}, direction {d}: {what}: {x:?} vs {y:?}",
                                model.name
                            );
                        }
                        if y.iter().any(|y| y.eps != 0.0) {
                            moving.insert(what);
                        }
                    }
                }
                // every field but τ (an input) moves along some direction
                moving.insert("tau");
                assert_eq!(moving.len(), 13, "{}: {moving:?}", model.name);
                for (x, y) in fast.acceleration_vv.iter().zip(&general.acceleration_vv) {
                    assert!((x - y).abs() <= 1e-12 * (1.0 + y.abs()), "{}", model.name);
                }
            }
        }
    }

    /// `DynamicsData::use_general_algorithms` reaches the tangents of `add_step_hessian` too
    /// (allocated on its first call), and the exact step Hessian is the same to round-off with
    /// either pass.
    #[test]
    fn the_step_hessian_is_the_same_with_the_general_pass() {
        use crate::dynamics::{Dynamics, Integrator, RigidBodyDynamics};
        use nalgebra::DMatrix;
        let arm = concat!(env!("CARGO_MANIFEST_DIR"), "/robots/human_arm_planar.urdf");
        let model = std::sync::Arc::new(load_urdf(arm).unwrap());
        let dynamics = RigidBodyDynamics::new(model, 0.01, Integrator::SemiImplicitEuler).unwrap();
        let (mut fast, mut general) = (dynamics.create_data(), dynamics.create_data());
        general.use_general_algorithms();
        let [q, v, u] = states(2, 1);
        let x = [q, v].concat();
        let lam = [0.3, -1.2, 0.7, 2.1];
        let (mut a, mut b) = (DMatrix::zeros(6, 6), DMatrix::zeros(6, 6));
        assert!(dynamics
            .add_step_hessian(&mut fast, &x, &u, &lam, &mut a)
            .unwrap());
        assert!(dynamics
            .add_step_hessian(&mut general, &x, &u, &lam, &mut b)
            .unwrap());
        let planar = |d: &crate::dynamics::DynamicsData| {
            d.tangents.as_ref().unwrap().data[0].uses_planar_algorithms()
        };
        assert!(planar(&fast) && !planar(&general));
        for (a, b) in a.iter().zip(b.iter()) {
            assert!((a - b).abs() <= 1e-12 * (1.0 + b.abs()), "{a} vs {b}");
        }
        assert!(b.amax() > 0.0);
    }
}
