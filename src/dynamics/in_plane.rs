//! The body-frame recursions of [`super::algorithms`] (forward kinematics, composite-rigid-body
//! and Newton–Euler) restricted to their in-plane components, for chains whose body frames all
//! keep one coordinate axis `e_k` along the joint axes — **the same bits** as the general
//! algorithms.
//!
//! A chain qualifies ([`InPlane::detect`]) when joint i's parent is joint i − 1 (joint 0 on the
//! base), every joint is revolute about `σ_i e_k` (σ_i = ±1, the same coordinate k for all) and
//! every joint placement's rotation leaves `e_k` fixed: `R_kj = R_jk = 0` for j ≠ k (the human
//! arm of [`super::human_arm`] and its URDF, whose axes are `−e_y`). Then every joint transform
//! `λM_i(q) = (R, p)` has the same zero pattern (a rotation about `e_k` composed with one), and
//! with (a, b, k) a cyclic order of (x, y, z), every twist of the recursions is
//! `(ω_k e_k, v_a e_a + v_b e_b)`: its other three components are exactly zero. The components
//! `(ω_k, v_a, v_b)` of twists and `(n_k, f_a, f_b)` of wrenches are closed under the
//! recursions' operations (frame changes, cross products, inertia products); the other wrench
//! components (nonzero with products of inertia, offsets along `e_k` or gravity along it) never
//! reach them, since every product that would carry them in has an exactly-zero factor.
//!
//! So each in-plane component is computed here by the general code's own expression with the
//! exactly-zero terms left out: `x + 0·y = x` and `x − 0 = x` exactly in IEEE arithmetic for
//! finite y, and what is left of every sum has at most two terms, whose order does not matter.
//! The results equal the general algorithms' bit for bit (up to the sign of a zero) for finite
//! inputs, in `f64` and in dual numbers (whose products are two-term sums of the same kind):
//! the poses, `M(q)`, `b(q, v)`, `τ` and the body twists. The dimensions dropped are those of
//! a 3-D body frame, not a change of algebra. A world-frame formulation of the same forward
//! dynamics reorders the sums and moves the last bits, which was measured to change DDP's
//! outcome on random problems (README, "Benchmarks", ninth step); this does not.

use super::data::Data;
use super::model::{JointKind, Model};
use super::spatial::{Motion, Transform};
use nalgebra::{Matrix3, RealField};

/// A qualifying chain's joint-axis coordinate `k` ([`InPlane::detect`]; the in-plane ones
/// `(a, b)` follow by [`Plane`]) and the recursions' per-body scratch.
#[derive(Clone, Debug)]
pub(crate) struct InPlane<T: RealField + Copy> {
    k: usize,
    /// Per-body scratch of the recursions.
    bodies: Vec<InPlaneBody<T>>,
}

/// One body's in-plane quantities (body frame): twist `(w, x, y) = (ω_k, v_a, v_b)`,
/// acceleration, subtree wrench `(n, fx, fy) = (n_k, f_a, f_b)` and composite inertia
/// `(m, h_a, h_b, I_kk)` (origin form: mass, first moment, rotational inertia about the
/// origin).
#[derive(Clone, Copy, Debug)]
struct InPlaneBody<T> {
    v: [T; 3],
    acc: [T; 3],
    f: [T; 3],
    composite: [T; 4],
}

impl InPlane<f64> {
    /// The in-plane coordinates when `model` qualifies (module doc), else None.
    pub(crate) fn detect(model: &Model) -> Option<Self> {
        let n = model.nv();
        if n == 0 {
            return None;
        }
        let mut k = None;
        for (i, joint) in model.joints.iter().enumerate() {
            if joint.parent != i.checked_sub(1) {
                return None;
            }
            let JointKind::Revolute { axis } = joint.kind else {
                return None;
            };
            let along = (0..3).find(|&c| axis[c] != 0.0)?;
            if axis[along].abs() != 1.0 || (0..3).any(|c| c != along && axis[c] != 0.0) {
                return None;
            }
            if *k.get_or_insert(along) != along {
                return None;
            }
            let r = &joint.placement.rotation;
            if (0..3).any(|j| j != along && (r[(along, j)] != 0.0 || r[(j, along)] != 0.0)) {
                return None;
            }
        }
        let k = k?;
        Some(Self {
            k,
            bodies: Vec::new(),
        })
    }

    /// The same coordinates in scalar type `T`.
    pub(crate) fn cast<T: RealField + Copy>(&self, n: usize) -> InPlane<T> {
        let z = T::zero();
        InPlane {
            k: self.k,
            bodies: vec![
                InPlaneBody {
                    v: [z; 3],
                    acc: [z; 3],
                    f: [z; 3],
                    composite: [z; 4],
                };
                n
            ],
        }
    }
}

impl<T: RealField + Copy> InPlane<T> {
    /// True when every rotation of `transforms` (the placements, or the joint transforms of the
    /// last forward kinematics) keeps the zero pattern (module doc) — always for the model's
    /// own; checked so that a `Data` whose placements were edited falls back to the general
    /// algorithms.
    /// The scratch of `in_plane` when there is one and the joint transforms `parent_m_body`
    /// keep the zero pattern: the recursions after a forward kinematics may run.
    fn posed<'a, P: Plane>(
        in_plane: &'a mut Option<Self>,
        parent_m_body: &[Transform<T>],
    ) -> Option<&'a mut Self> {
        in_plane
            .as_mut()
            .filter(|_| Self::pattern_holds_on::<P>(parent_m_body))
    }

    fn pattern_holds_on<P: Plane>(transforms: &[Transform<T>]) -> bool {
        let (k, a, b, z) = (P::K, P::A, P::B, T::zero());
        transforms.iter().all(|x| {
            let r = &x.rotation;
            r[(k, a)] == z && r[(k, b)] == z && r[(a, k)] == z && r[(b, k)] == z
        })
    }
}

/// The coordinates `(a, b, k)` of a plane as constants, so that the recursions compile to
/// fixed-offset loads (one copy per plane).
pub(crate) trait Plane {
    /// The joint axes' coordinate.
    const K: usize;
    /// The in-plane coordinates, `(a, b, k)` cyclic, so that `(u × w)_k = u_a w_b − u_b w_a` is
    /// nalgebra's own expression.
    const A: usize;
    /// See [`Plane::A`].
    const B: usize;
}

/// Axes along x.
pub(crate) struct PlaneX;
/// Axes along y (the human arm).
pub(crate) struct PlaneY;
/// Axes along z.
pub(crate) struct PlaneZ;

impl Plane for PlaneX {
    const K: usize = 0;
    const A: usize = 1;
    const B: usize = 2;
}
impl Plane for PlaneY {
    const K: usize = 1;
    const A: usize = 2;
    const B: usize = 0;
}
impl Plane for PlaneZ {
    const K: usize = 2;
    const A: usize = 0;
    const B: usize = 1;
}

/// Calls `$f::<P, T>(n, $data, …)` for the plane of `$data`, with `n = nv` (a literal for
/// 1–7, `with_literal_nv!`); false when `$data` runs no in-plane algorithms.
macro_rules! by_plane {
    ($self:ident, $data:ident, $f:ident ( $($arg:expr),* )) => {{
        let n = $self.nv();
        match $data.in_plane.as_ref().map(|p| p.k) {
            Some(0) => with_literal_nv!(n, $self.$f::<PlaneX, T>(n, $data, $($arg),*)),
            Some(1) => with_literal_nv!(n, $self.$f::<PlaneY, T>(n, $data, $($arg),*)),
            Some(_) => with_literal_nv!(n, $self.$f::<PlaneZ, T>(n, $data, $($arg),*)),
            None => false,
        }
    }};
}

impl Model {
    /// [`Model::forward_kinematics`] on the in-plane components (see `in_plane_forward_kinematics_in`).
    pub(crate) fn in_plane_forward_kinematics<T: RealField + Copy>(
        &self,
        data: &mut Data<T>,
        q: &[T],
    ) -> bool {
        by_plane!(self, data, in_plane_forward_kinematics_in(q))
    }

    /// The mass matrix on the in-plane components (see `in_plane_mass_matrix_in`).
    pub(crate) fn in_plane_mass_matrix<T: RealField + Copy>(&self, data: &mut Data<T>) -> bool {
        by_plane!(self, data, in_plane_mass_matrix_in())
    }

    /// The nonlinear effects `b(q, v)` on the in-plane components (see `in_plane_bias_in`).
    pub(crate) fn in_plane_bias<T: RealField + Copy>(&self, data: &mut Data<T>, v: &[T]) -> bool {
        by_plane!(self, data, in_plane_bias_in(v))
    }
}

impl Model {
    /// [`Model::forward_kinematics`] in its in-plane components (module doc): every joint
    /// transform `λM_i(q) = (P_i J(q_i), p_i)` and pose `oM_i = oM_{i−1} λM_i` from the entries
    /// the zero pattern leaves, with `J(q) = axis_angle(σ e_k, q)`: `J_aa = J_bb = cos q`,
    /// `J_ab = −(σ sin q)`, `J_ba = σ sin q`, `J_kk = cos q + (1 − cos q)σσ` (the general
    /// formula's terms with a zero factor left out) — the same bits. Returns false (nothing
    /// done) unless `data` runs the in-plane algorithms.
    #[inline(always)]
    fn in_plane_forward_kinematics_in<P: Plane, T: RealField + Copy>(
        &self,
        n: usize,
        data: &mut Data<T>,
        q: &[T],
    ) -> bool {
        if data.in_plane.is_none() || !InPlane::pattern_holds_on::<P>(&data.placement) {
            return false;
        }
        let (k, a, b) = (P::K, P::A, P::B);
        for i in 0..n {
            let place = &data.placement[i];
            let sigma = data.motion_subspace[i].angular[k];
            let (s, c) = q[i].sin_cos();
            let t = T::one() - c;
            let (jab, jba, jkk) = (-(s * sigma), s * sigma, c + t * sigma * sigma);
            let p = &place.rotation;
            // P J: two terms per in-plane entry
            let mut rotation = Matrix3::zeros();
            rotation[(a, a)] = p[(a, a)] * c + p[(a, b)] * jba;
            rotation[(a, b)] = p[(a, a)] * jab + p[(a, b)] * c;
            rotation[(b, a)] = p[(b, a)] * c + p[(b, b)] * jba;
            rotation[(b, b)] = p[(b, a)] * jab + p[(b, b)] * c;
            rotation[(k, k)] = p[(k, k)] * jkk;
            let local = Transform::new(rotation, place.translation);
            data.parent_m_body[i] = local;
            data.world_m_body[i] = if i == 0 {
                local
            } else {
                compose::<P, T>(&data.world_m_body[i - 1], &local)
            };
        }
        true
    }

    /// The composite-rigid-body mass matrix of [`Model::crba`] in its in-plane components (module
    /// doc) at the configuration of the last [`Model::forward_kinematics`], into
    /// `data.mass_matrix`: `I^C_i = I_i + Σ_children λX_c* I^C_c λX_c⁻¹`,
    /// `M_ji = S_j · (λX_{…}* I^C_i S_i)`. The same bits as the general pass; `data.composite` is
    /// left as it was. Returns false (nothing done) unless `data` runs the in-plane algorithms.
    #[inline(always)]
    fn in_plane_mass_matrix_in<P: Plane, T: RealField + Copy>(
        &self,
        n: usize,
        data: &mut Data<T>,
    ) -> bool {
        let Some(ip) = InPlane::posed::<P>(&mut data.in_plane, &data.parent_m_body) else {
            return false;
        };
        let (k, a, b) = (P::K, P::A, P::B);
        for i in 0..n {
            let o = &data.inertia_origin[i];
            ip.bodies[i].composite = [
                o.mass,
                o.first_moment[a],
                o.first_moment[b],
                o.inertia_origin[(k, k)],
            ];
        }
        // OriginInertia::add_transformed_to, components (m, h_a, h_b, I_kk)
        for i in (1..n).rev() {
            let [m, ha, hb, ikk] = ip.bodies[i].composite;
            let x = &data.parent_m_body[i];
            let (r, p) = (&x.rotation, &x.translation);
            // rh = R h; the (k, k) entries of R I_o Rᵀ, [Rh]×[p]×, [p]×[Rh]× and [p]×[p]×
            let (ra, rb) = (
                r[(a, a)] * ha + r[(a, b)] * hb,
                r[(b, a)] * ha + r[(b, b)] * hb,
            );
            let (pa, pb) = (p[a], p[b]);
            let rirt = (r[(k, k)] * ikk) * r[(k, k)];
            let srh_sp = ra * (-pa) + (-rb) * pb;
            let sp_srh = pa * (-ra) + (-pb) * rb;
            let sp_sp = pa * (-pa) + (-pb) * pb;
            let up = &mut ip.bodies[i - 1].composite;
            up[0] += m;
            up[1] += ra + pa * m;
            up[2] += rb + pb * m;
            up[3] += rirt - ((srh_sp + sp_srh) + sp_sp * m);
        }
        for i in 0..n {
            // OriginInertia::mul_motion(S_i): (I_kk σ_i; −h_b σ_i, h_a σ_i)
            let [_, ha, hb, ikk] = ip.bodies[i].composite;
            let sigma = data.motion_subspace[i].angular[k];
            let (mut fn_, mut fa, mut fb) = (ikk * sigma, -(hb * sigma), ha * sigma);
            data.mass_matrix[(i, i)] = sigma * fn_;
            for j in (0..i).rev() {
                let x = &data.parent_m_body[j + 1];
                (fn_, fa, fb) = act_force::<P, T>(x, (fn_, fa, fb));
                let mji = data.motion_subspace[j].angular[k] * fn_;
                data.mass_matrix[(j, i)] = mji;
                data.mass_matrix[(i, j)] = mji;
            }
        }
        true
    }

    /// The Newton–Euler recursion of [`Model::rnea`] at `(v, q̈ = 0)` in its in-plane
    /// components (module doc), at the configuration of the last [`Model::forward_kinematics`]:
    /// the nonlinear effects `b(q, v) = ID(q, v, 0)` into `data.tau` and the body twists `v_i`
    /// into `data.v` — the same bits as the general pass (whose `S q̈` terms are `+ 0`). Unlike
    /// it, the other body quantities (accelerations, momenta, wrenches) are left as they were.
    /// Returns false (nothing done) unless `data` runs the in-plane algorithms.
    #[inline(always)]
    fn in_plane_bias_in<P: Plane, T: RealField + Copy>(
        &self,
        n: usize,
        data: &mut Data<T>,
        v: &[T],
    ) -> bool {
        let Some(ip) = InPlane::posed::<P>(&mut data.in_plane, &data.parent_m_body) else {
            return false;
        };
        let (k, a, b) = (P::K, P::A, P::B);
        let z = T::zero();
        for i in 0..n {
            let x = &data.parent_m_body[i];
            let sigma = data.motion_subspace[i].angular[k];
            // λX_i⁻¹ of the parent's twist and acceleration (the base: (0, −g))
            let (vp, ap) = if i > 0 {
                let up = &ip.bodies[i - 1];
                (
                    act_inv_motion::<P, T>(x, up.v),
                    act_inv_motion::<P, T>(x, up.acc),
                )
            } else {
                let (g, r) = (&data.gravity, &x.rotation);
                // Rᵀ(−g − p × 0), and −g − 0 = −g
                let (ga, gb) = (-g[a], -g[b]);
                (
                    [z; 3],
                    [
                        z,
                        r[(a, a)] * ga + r[(b, a)] * gb,
                        r[(a, b)] * ga + r[(b, b)] * gb,
                    ],
                )
            };
            // v_i = v_p + S q̇; a_i = a_p + (v_i × S) q̇ with v_i × S = (0; v_b σ, −(v_a σ))
            let vi = [vp[0] + sigma * v[i], vp[1], vp[2]];
            let ai = [
                ap[0],
                ap[1] + (vi[2] * sigma) * v[i],
                ap[2] + (-(vi[1] * sigma)) * v[i],
            ];
            let inertia = &data.inertia[i];
            let (m, c, ic) = (inertia.mass, &inertia.com, &inertia.inertia_com);
            // SpatialInertia::mul_motion: lin = (v − c × ω) m, n_k = (I_c ω)_k + (c × lin)_k
            let mul = |t: [T; 3]| -> [T; 3] {
                let la = (t[1] - c[b] * t[0]) * m;
                let lb = (t[2] + c[a] * t[0]) * m;
                [ic[(k, k)] * t[0] + (c[a] * lb - c[b] * la), la, lb]
            };
            let h = mul(vi);
            let ia = mul(ai);
            // v ×* h = (v_a h_b − v_b h_a; −(ω h_b), ω h_a)
            ip.bodies[i].v = vi;
            ip.bodies[i].acc = ai;
            ip.bodies[i].f = [
                ia[0] + (vi[1] * h[2] - vi[2] * h[1]),
                ia[1] + (-(vi[0] * h[2])),
                ia[2] + vi[0] * h[1],
            ];
            let mut twist = Motion::zero();
            twist.angular[k] = vi[0];
            twist.linear[a] = vi[1];
            twist.linear[b] = vi[2];
            data.v[i] = twist;
        }
        for i in (0..n).rev() {
            let f = ip.bodies[i].f;
            data.tau[i] = data.motion_subspace[i].angular[k] * f[0];
            if i > 0 {
                let x = &data.parent_m_body[i];
                let (fn_, fa, fb) = act_force::<P, T>(x, (f[0], f[1], f[2]));
                let up = &mut ip.bodies[i - 1].f;
                up[0] += fn_;
                up[1] += fa;
                up[2] += fb;
            }
        }
        true
    }
}

/// [`super::spatial::Transform::compose`] of two transforms with the zero pattern:
/// `(R₁R₂, R₁p₂ + p₁)`, two terms per in-plane entry, `(R₁p₂)_k = R₁,kk p₂,k`.
#[inline(always)]
fn compose<P: Plane, T: RealField + Copy>(x: &Transform<T>, y: &Transform<T>) -> Transform<T> {
    let (k, a, b) = (P::K, P::A, P::B);
    let (r, s) = (&x.rotation, &y.rotation);
    let mut rotation = Matrix3::zeros();
    rotation[(a, a)] = r[(a, a)] * s[(a, a)] + r[(a, b)] * s[(b, a)];
    rotation[(a, b)] = r[(a, a)] * s[(a, b)] + r[(a, b)] * s[(b, b)];
    rotation[(b, a)] = r[(b, a)] * s[(a, a)] + r[(b, b)] * s[(b, a)];
    rotation[(b, b)] = r[(b, a)] * s[(a, b)] + r[(b, b)] * s[(b, b)];
    rotation[(k, k)] = r[(k, k)] * s[(k, k)];
    let p = &y.translation;
    let mut translation = x.translation;
    translation[a] = (r[(a, a)] * p[a] + r[(a, b)] * p[b]) + translation[a];
    translation[b] = (r[(b, a)] * p[a] + r[(b, b)] * p[b]) + translation[b];
    translation[k] = r[(k, k)] * p[k] + translation[k];
    Transform::new(rotation, translation)
}

/// [`super::spatial::Transform::act_force`] in-plane: `f' = R f`, `n'_k = R_kk n_k + (p × f')_k`.
#[inline(always)]
fn act_force<P: Plane, T: RealField + Copy>(x: &Transform<T>, (n, fa, fb): (T, T, T)) -> (T, T, T) {
    let (k, a, b) = (P::K, P::A, P::B);
    let (r, p) = (&x.rotation, &x.translation);
    let la = r[(a, a)] * fa + r[(a, b)] * fb;
    let lb = r[(b, a)] * fa + r[(b, b)] * fb;
    (r[(k, k)] * n + (p[a] * lb - p[b] * la), la, lb)
}

/// [`super::spatial::Transform::act_inv_motion`] in-plane: `ω' = R_kk ω`,
/// `v' = Rᵀ(v − p × ω)` with `(p × ω)_a = p_b ω`, `(p × ω)_b = −(p_a ω)`.
#[inline(always)]
fn act_inv_motion<P: Plane, T: RealField + Copy>(x: &Transform<T>, [w, va, vb]: [T; 3]) -> [T; 3] {
    let (k, a, b) = (P::K, P::A, P::B);
    let (r, p) = (&x.rotation, &x.translation);
    let ua = va - p[b] * w;
    let ub = vb - (-(p[a] * w));
    [
        r[(k, k)] * w,
        r[(a, a)] * ua + r[(b, a)] * ub,
        r[(a, b)] * ua + r[(b, b)] * ub,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::planar::tests::states;
    use crate::dynamics::{load_urdf, parse_urdf};
    use num_dual::Dual64;

    /// A four-link chain about z: placements rotated about z (one by a generic angle), joint 3
    /// anti-parallel, offsets and centres of mass along z, inertial frames tilted (products of
    /// inertia), and gravity set with components in and out of the plane.
    fn aligned_chain() -> Model {
        let link = |name: &str, xyz: &str, m: f64| {
            format!(
                r#"<link name="{name}"><inertial><origin xyz="{xyz}" rpy="0.2 -0.1 0.3"/>
                <mass value="{m}"/><inertia ixx="0.021" ixy="0.003" ixz="-0.002" iyy="0.034"
                iyz="0.001" izz="0.017"/></inertial></link>"#
            )
        };
        let joint = |name: &str, parent: &str, child: &str, xyz: &str, yaw: f64, axis: &str| {
            format!(
                r#"<joint name="{name}" type="revolute"><parent link="{parent}"/>
                <child link="{child}"/><origin xyz="{xyz}" rpy="0 0 {yaw}"/><axis xyz="{axis}"/>
                <limit lower="-3" upper="3" velocity="10" effort="80"/></joint>"#
            )
        };
        let urdf = format!(
            r#"<robot name="aligned"><link name="base"/>{}{}{}{}{}{}{}{}</robot>"#,
            link("l1", "0.12 0.03 0.05", 1.7),
            link("l2", "0.2 -0.04 -0.06", 1.1),
            link("l3", "0.05 0.02 0.1", 0.6),
            link("l4", "0.1 0.01 -0.03", 0.4),
            joint("j1", "base", "l1", "0.1 -0.2 0.3", 0.0, "0 0 1"),
            joint("j2", "l1", "l2", "0.3 0.05 0.08", 0.7, "0 0 1"),
            joint("j3", "l2", "l3", "0.25 -0.07 0.02", -1.3, "0 0 -1"),
            joint("j4", "l3", "l4", "0.2 0.0 -0.04", 0.0, "0 0 1"),
        );
        let mut model = parse_urdf(&urdf, "aligned").unwrap();
        model.gravity = nalgebra::Vector3::new(1.3, -9.2, 2.4);
        model
    }

    fn models() -> Vec<Model> {
        let root = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/robots/");
        let arm = concat!(env!("CARGO_MANIFEST_DIR"), "/robots/human_arm_planar.urdf");
        vec![
            load_urdf(arm).unwrap(),
            load_urdf(format!("{root}arm2dof.urdf")).unwrap(),
            aligned_chain(),
        ]
    }

    /// The arms and the aligned chain qualify, with the axis coordinate they use; the UR5, a
    /// branching tree and a chain whose planes are tilted (planar in the sense of
    /// `super::planar`, but not in its body frames' coordinates) do not.
    #[test]
    fn chains_with_axes_along_one_coordinate_are_recognised() {
        let root = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/robots/");
        let k = |m: &Model| InPlane::detect(m).map(|p| p.k);
        let [arm, arm2, aligned] = <[Model; 3]>::try_from(models()).unwrap();
        assert_eq!(k(&arm), Some(1));
        assert_eq!(k(&arm2), Some(1));
        assert_eq!(k(&aligned), Some(2));
        for other in ["ur5_robot.urdf", "tree_test.urdf"] {
            assert_eq!(
                k(&load_urdf(format!("{root}{other}")).unwrap()),
                None,
                "{other}"
            );
        }
        let tilted = aligned_chain_urdf_with("0.4 -0.3 0.7");
        assert_eq!(k(&parse_urdf(&tilted, "tilted").unwrap()), None);
    }

    /// The aligned chain's URDF with the first joint's placement `rpy`.
    fn aligned_chain_urdf_with(rpy: &str) -> String {
        format!(
            r#"<robot name="t"><link name="base"/><link name="l1"><inertial>
            <mass value="1.0"/><inertia ixx="0.02" ixy="0" ixz="0" iyy="0.03" iyz="0"
            izz="0.01"/></inertial></link><joint name="j1" type="revolute"><parent link="base"/>
            <child link="l1"/><origin xyz="0.1 0 0" rpy="{rpy}"/><axis xyz="0 0 1"/>
            <limit lower="-3" upper="3" velocity="10" effort="80"/></joint></robot>"#
        )
    }

    /// Bit equality up to the sign of a zero.
    fn same(a: f64, b: f64) -> bool {
        a == b || (a.is_nan() && b.is_nan())
    }

    /// `forward_dynamics_derivatives` in `f64` with the in-plane recursions gives exactly the
    /// bits of the general ones (the same planar derivative pass after them): the poses, `M`,
    /// its factor and inverse, `b`, `a`, the body twists and every derivative; the same in dual
    /// numbers (poses, `M⁻¹`, `b`, `a`: values and derivatives along q_0 and v_1), on the
    /// two arms and the aligned chain.
    #[test]
    fn the_in_plane_forward_dynamics_has_the_bits_of_the_general_one() {
        for model in &models() {
            let n = model.nv();
            for s in 0..60 {
                let [q, v, tau] = states(n, s);
                let (mut fast, mut general) = (Data::<f64>::new(model), Data::<f64>::new(model));
                general.in_plane = None;
                // the in-plane recursions run (their zero pattern holds at q)
                assert!(model.in_plane_forward_kinematics(&mut fast, &q));
                assert!(model.in_plane_mass_matrix(&mut fast), "{}", model.name);
                assert!(model.in_plane_bias(&mut fast, &v), "{}", model.name);
                assert!(model.forward_dynamics_derivatives(&mut fast, &q, &v, &tau));
                assert!(model.forward_dynamics_derivatives(&mut general, &q, &v, &tau));
                let matrices = [
                    ("mass_matrix", &fast.mass_matrix, &general.mass_matrix),
                    ("mass_cholesky", &fast.mass_cholesky, &general.mass_cholesky),
                    ("mass_inverse", &fast.mass_inverse, &general.mass_inverse),
                    ("da_dq", &fast.da_dq, &general.da_dq),
                    ("da_dv", &fast.da_dv, &general.da_dv),
                    ("did_dq", &fast.did_dq, &general.did_dq),
                    ("did_dv", &fast.did_dv, &general.did_dv),
                ];
                for (what, a, b) in matrices {
                    for (x, y) in a.iter().zip(b.iter()) {
                        assert!(same(*x, *y), "{} {what}: {x:e} vs {y:e}", model.name);
                    }
                }
                for (what, a, b) in [
                    ("nle", &fast.nle, &general.nle),
                    ("ddq", &fast.ddq, &general.ddq),
                    ("dkinetic_dq", &fast.dkinetic_dq, &general.dkinetic_dq),
                ] {
                    for (x, y) in a.iter().zip(b.iter()) {
                        assert!(same(*x, *y), "{} {what}: {x:e} vs {y:e}", model.name);
                    }
                }
                for (a, b) in fast
                    .parent_m_body
                    .iter()
                    .zip(&general.parent_m_body)
                    .chain(fast.world_m_body.iter().zip(&general.world_m_body))
                {
                    for (x, y) in a
                        .rotation
                        .iter()
                        .chain(&a.translation)
                        .zip(b.rotation.iter().chain(&b.translation))
                    {
                        assert!(same(*x, *y), "{} pose: {x:e} vs {y:e}", model.name);
                    }
                }
                for (a, b) in fast.v.iter().zip(&general.v) {
                    for (x, y) in a
                        .angular
                        .iter()
                        .chain(&a.linear)
                        .zip(b.angular.iter().chain(&b.linear))
                    {
                        assert!(same(*x, *y), "{} twist: {x:e} vs {y:e}", model.name);
                    }
                }
                assert_eq!(fast.tau.as_slice(), tau.as_slice());
                // dual numbers
                let dual = |x: &[f64], d: usize| -> Vec<Dual64> {
                    x.iter()
                        .enumerate()
                        .map(|(i, &x)| Dual64::new(x, if i == d { 1.0 } else { 0.0 }))
                        .collect()
                };
                let (qd, vd, td) = (dual(&q, 0), dual(&v, 1), dual(&tau, n));
                let (mut fast, mut general) =
                    (Data::<Dual64>::new(model), Data::<Dual64>::new(model));
                general.in_plane = None;
                assert!(model.forward_dynamics(&mut fast, &qd, &vd, &td));
                assert!(model.forward_dynamics(&mut general, &qd, &vd, &td));
                let poses = |d: &Data<Dual64>| -> Vec<Dual64> {
                    d.world_m_body
                        .iter()
                        .flat_map(|x| {
                            x.rotation
                                .iter()
                                .chain(&x.translation)
                                .copied()
                                .collect::<Vec<_>>()
                        })
                        .collect()
                };
                let (pf, pg) = (poses(&fast), poses(&general));
                for (what, a, b) in [
                    ("world_m_body", &pf[..], &pg[..]),
                    (
                        "mass_inverse",
                        fast.mass_inverse.as_slice(),
                        general.mass_inverse.as_slice(),
                    ),
                    ("nle", fast.nle.as_slice(), general.nle.as_slice()),
                    ("ddq", fast.ddq.as_slice(), general.ddq.as_slice()),
                ] {
                    for (x, y) in a.iter().zip(b) {
                        assert!(
                            same(x.re, y.re) && same(x.eps, y.eps),
                            "{} dual {what}: {x:?} vs {y:?}",
                            model.name
                        );
                    }
                }
            }
        }
    }
}
