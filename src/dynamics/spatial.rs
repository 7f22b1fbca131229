//! Spatial (6-D) algebra after Featherstone, in the convention Pinocchio uses.
//!
//! A [`Motion`] (twist) is `(ω, v)`: angular velocity and the linear velocity of the point at the
//! frame's origin, both in that frame's coordinates (rad/s, m/s). A [`Force`] (wrench) is `(n, f)`:
//! moment about the frame's origin and force (N·m, N). A [`Transform`] `aMb = (R, p)` is the pose of
//! frame `b` in frame `a`: a point with coordinates `x_b` in `b` has `x_a = R x_b + p` in `a`.
//! A [`SpatialInertia`] is a rigid body's `(m, c, I_c)`: mass (kg), centre of mass in the body frame
//! (m) and the rotational inertia about the centre of mass in body-frame axes (kg·m²).
//!
//! Everything is generic over the scalar `T: RealField + Copy` so that dual numbers (automatic
//! differentiation) can run through the same code as `f64`.

use nalgebra::{Matrix3, RealField, Vector3};

/// Converts an `f64` constant into the scalar type `T` (identity for `f64`).
#[inline(always)]
pub fn scalar<T: RealField + Copy>(x: f64) -> T {
    nalgebra::convert(x)
}

/// Casts an `f64` vector into scalar type `T`.
#[inline(always)]
pub fn cast3<T: RealField + Copy>(x: &Vector3<f64>) -> Vector3<T> {
    Vector3::new(scalar(x.x), scalar(x.y), scalar(x.z))
}

/// Casts an `f64` matrix into scalar type `T`.
#[inline(always)]
pub fn cast33<T: RealField + Copy>(m: &Matrix3<f64>) -> Matrix3<T> {
    m.map(scalar)
}

/// `m x` written out, summed in the order of nalgebra's product (`(m_i0 x_0 + m_i1 x_1) +
/// m_i2 x_2`, so the same bits in `f64`) but without the unit factors nalgebra's generic
/// product multiplies by (`1·m_ij·x_j + 1·y`), which dual numbers cannot skip.
#[inline(always)]
pub fn mat_vec<T: RealField + Copy>(m: &Matrix3<T>, x: &Vector3<T>) -> Vector3<T> {
    Vector3::new(
        m[(0, 0)] * x[0] + m[(0, 1)] * x[1] + m[(0, 2)] * x[2],
        m[(1, 0)] * x[0] + m[(1, 1)] * x[1] + m[(1, 2)] * x[2],
        m[(2, 0)] * x[0] + m[(2, 1)] * x[1] + m[(2, 2)] * x[2],
    )
}

/// `mᵀ x` written out (as [`mat_vec`] of the transpose, without forming it).
#[inline(always)]
pub fn mat_t_vec<T: RealField + Copy>(m: &Matrix3<T>, x: &Vector3<T>) -> Vector3<T> {
    Vector3::new(
        m[(0, 0)] * x[0] + m[(1, 0)] * x[1] + m[(2, 0)] * x[2],
        m[(0, 1)] * x[0] + m[(1, 1)] * x[1] + m[(2, 1)] * x[2],
        m[(0, 2)] * x[0] + m[(1, 2)] * x[1] + m[(2, 2)] * x[2],
    )
}

/// The parallel-axis term `m (|d|² 1 − d dᵀ)` (kg·m²) of a rotational inertia moved by `d` (m),
/// written out entry by entry as nalgebra's `(1·|d|² − d dᵀ)·m` computes it (the same bits in
/// `f64`). Not left to nalgebra's outer product: built for x86-64-v3 (`-C target-cpu`) by
/// rustc 1.95 / LLVM 22, that product came out with `d_z²` in place of `d_y d_z` where it was
/// inlined into the model's set-up (the UR5's inertias about the joint origins wrong; with
/// LLVM's SLP vectoriser off it was right): README, "Install".
#[inline(always)]
pub fn parallel_axis<T: RealField + Copy>(d: &Vector3<T>, m: T) -> Matrix3<T> {
    let dd = d.dot(d);
    let entry = |a: usize, b: usize| {
        let diagonal = if a == b { dd } else { T::zero() };
        (diagonal - d[a] * d[b]) * m
    };
    Matrix3::new(
        entry(0, 0),
        entry(0, 1),
        entry(0, 2),
        entry(1, 0),
        entry(1, 1),
        entry(1, 2),
        entry(2, 0),
        entry(2, 1),
        entry(2, 2),
    )
}

/// `a b` column by column with [`mat_vec`].
#[inline(always)]
pub fn mat_mat<T: RealField + Copy>(a: &Matrix3<T>, b: &Matrix3<T>) -> Matrix3<T> {
    let c = |j: usize| mat_vec(a, &Vector3::new(b[(0, j)], b[(1, j)], b[(2, j)]));
    Matrix3::from_columns(&[c(0), c(1), c(2)])
}

/// A spatial motion vector (twist) `(ω, v)` expressed in some frame at its origin.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Motion<T: RealField + Copy> {
    /// Angular part ω (rad/s, or rad/s² for accelerations).
    pub angular: Vector3<T>,
    /// Linear part v: velocity of the point at the frame's origin (m/s, or m/s²).
    pub linear: Vector3<T>,
}

/// A spatial force vector (wrench) `(n, f)`: moment about the frame's origin and force.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Force<T: RealField + Copy> {
    /// Moment about the frame's origin (N·m).
    pub angular: Vector3<T>,
    /// Force (N).
    pub linear: Vector3<T>,
}

impl<T: RealField + Copy> Motion<T> {
    /// The zero twist.
    #[inline]
    pub fn zero() -> Self {
        Self {
            angular: Vector3::zeros(),
            linear: Vector3::zeros(),
        }
    }

    /// `(ω, v)`.
    #[inline]
    pub fn new(angular: Vector3<T>, linear: Vector3<T>) -> Self {
        Self { angular, linear }
    }

    /// Motion cross product `self × m = (ω₁×ω₂, ω₁×v₂ + v₁×ω₂)` (the Lie bracket of twists).
    #[inline]
    pub fn cross(&self, m: &Motion<T>) -> Motion<T> {
        Motion {
            angular: self.angular.cross(&m.angular),
            linear: self.angular.cross(&m.linear) + self.linear.cross(&m.angular),
        }
    }

    /// Dual cross product `self ×* f = (ω×n + v×f, ω×f)`.
    #[inline]
    pub fn cross_force(&self, f: &Force<T>) -> Force<T> {
        Force {
            angular: self.angular.cross(&f.angular) + self.linear.cross(&f.linear),
            linear: self.angular.cross(&f.linear),
        }
    }

    /// Power pairing `m · f = ω·n + v·f` (W).
    #[inline]
    pub fn dot(&self, f: &Force<T>) -> T {
        self.angular.dot(&f.angular) + self.linear.dot(&f.linear)
    }

    /// `self · s` for a scalar `s`.
    #[inline]
    pub fn scale(&self, s: T) -> Motion<T> {
        Motion {
            angular: self.angular * s,
            linear: self.linear * s,
        }
    }
}

impl<T: RealField + Copy> std::ops::Add for Motion<T> {
    type Output = Motion<T>;
    #[inline]
    fn add(self, o: Motion<T>) -> Motion<T> {
        Motion {
            angular: self.angular + o.angular,
            linear: self.linear + o.linear,
        }
    }
}

impl<T: RealField + Copy> std::ops::Sub for Motion<T> {
    type Output = Motion<T>;
    #[inline]
    fn sub(self, o: Motion<T>) -> Motion<T> {
        Motion {
            angular: self.angular - o.angular,
            linear: self.linear - o.linear,
        }
    }
}

impl<T: RealField + Copy> std::ops::Neg for Motion<T> {
    type Output = Motion<T>;
    #[inline]
    fn neg(self) -> Motion<T> {
        Motion {
            angular: -self.angular,
            linear: -self.linear,
        }
    }
}

impl<T: RealField + Copy> Force<T> {
    /// The zero wrench.
    #[inline]
    pub fn zero() -> Self {
        Self {
            angular: Vector3::zeros(),
            linear: Vector3::zeros(),
        }
    }
}

impl<T: RealField + Copy> std::ops::Add for Force<T> {
    type Output = Force<T>;
    #[inline]
    fn add(self, o: Force<T>) -> Force<T> {
        Force {
            angular: self.angular + o.angular,
            linear: self.linear + o.linear,
        }
    }
}

impl<T: RealField + Copy> std::ops::Sub for Force<T> {
    type Output = Force<T>;
    #[inline]
    fn sub(self, o: Force<T>) -> Force<T> {
        Force {
            angular: self.angular - o.angular,
            linear: self.linear - o.linear,
        }
    }
}

impl<T: RealField + Copy> std::ops::AddAssign for Force<T> {
    #[inline]
    fn add_assign(&mut self, o: Force<T>) {
        self.angular += o.angular;
        self.linear += o.linear;
    }
}

/// A rigid transform `aMb = (R, p)`: the pose of frame `b` in frame `a` (`x_a = R x_b + p`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transform<T: RealField + Copy> {
    /// Rotation matrix R (columns: b's axes in a's coordinates).
    pub rotation: Matrix3<T>,
    /// Translation p: b's origin in a's coordinates (m).
    pub translation: Vector3<T>,
}

impl<T: RealField + Copy> Transform<T> {
    /// The identity transform.
    #[inline]
    pub fn identity() -> Self {
        Self {
            rotation: Matrix3::identity(),
            translation: Vector3::zeros(),
        }
    }

    /// `(R, p)`.
    #[inline]
    pub fn new(rotation: Matrix3<T>, translation: Vector3<T>) -> Self {
        Self {
            rotation,
            translation,
        }
    }

    /// Composition `aMc = aMb · bMc`.
    #[inline]
    pub fn compose(&self, other: &Transform<T>) -> Transform<T> {
        Transform {
            rotation: mat_mat(&self.rotation, &other.rotation),
            translation: mat_vec(&self.rotation, &other.translation) + self.translation,
        }
    }

    /// The inverse `bMa = (Rᵀ, −Rᵀp)`.
    #[inline]
    pub fn inverse(&self) -> Transform<T> {
        let rt = self.rotation.transpose();
        Transform {
            rotation: rt,
            translation: -(rt * self.translation),
        }
    }

    /// Maps a point from b's to a's coordinates: `R x + p`.
    #[inline]
    pub fn transform_point(&self, x: &Vector3<T>) -> Vector3<T> {
        mat_vec(&self.rotation, x) + self.translation
    }

    /// Expresses a twist given in b in frame a: `(R ω, R v + p × R ω)`.
    #[inline]
    pub fn act_motion(&self, m: &Motion<T>) -> Motion<T> {
        let w = mat_vec(&self.rotation, &m.angular);
        Motion {
            angular: w,
            linear: mat_vec(&self.rotation, &m.linear) + self.translation.cross(&w),
        }
    }

    /// Expresses a twist given in a in frame b: `(Rᵀ ω, Rᵀ (v − p × ω))`.
    #[inline]
    pub fn act_inv_motion(&self, m: &Motion<T>) -> Motion<T> {
        Motion {
            angular: mat_t_vec(&self.rotation, &m.angular),
            linear: mat_t_vec(
                &self.rotation,
                &(m.linear - self.translation.cross(&m.angular)),
            ),
        }
    }

    /// Expresses a wrench given in b in frame a: `(R n + p × R f, R f)`.
    #[inline]
    pub fn act_force(&self, f: &Force<T>) -> Force<T> {
        let lin = mat_vec(&self.rotation, &f.linear);
        Force {
            angular: mat_vec(&self.rotation, &f.angular) + self.translation.cross(&lin),
            linear: lin,
        }
    }

    /// Casts an `f64` transform into scalar type `T`.
    #[inline]
    pub fn cast_from(t: &Transform<f64>) -> Transform<T> {
        Transform {
            rotation: cast33(&t.rotation),
            translation: cast3(&t.translation),
        }
    }
}

/// Rotation by `angle` (rad) about the unit `axis`, by Rodrigues' formula.
#[inline]
pub fn axis_angle<T: RealField + Copy>(axis: &Vector3<T>, angle: T) -> Matrix3<T> {
    // R = c·1 + s·[k]× + (1 − c)·k kᵀ
    let (s, c) = angle.sin_cos();
    let t = T::one() - c;
    let (x, y, z) = (axis.x, axis.y, axis.z);
    Matrix3::new(
        c + t * x * x,
        t * x * y - s * z,
        t * x * z + s * y,
        t * x * y + s * z,
        c + t * y * y,
        t * y * z - s * x,
        t * x * z - s * y,
        t * y * z + s * x,
        c + t * z * z,
    )
}

/// The skew-symmetric matrix `[a]×` with `[a]× b = a × b`.
#[inline]
pub fn skew<T: RealField + Copy>(a: &Vector3<T>) -> Matrix3<T> {
    let z = T::zero();
    Matrix3::new(z, -a.z, a.y, a.z, z, -a.x, -a.y, a.x, z)
}

/// A rigid body's spatial inertia `(m, c, I_c)` in its own frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpatialInertia<T: RealField + Copy> {
    /// Mass m (kg).
    pub mass: T,
    /// Centre of mass c in the body frame (m).
    pub com: Vector3<T>,
    /// Rotational inertia about the centre of mass, body-frame axes (kg·m²).
    pub inertia_com: Matrix3<T>,
}

impl<T: RealField + Copy> SpatialInertia<T> {
    /// A massless body.
    pub fn zero() -> Self {
        Self {
            mass: T::zero(),
            com: Vector3::zeros(),
            inertia_com: Matrix3::zeros(),
        }
    }

    /// Momentum of the body moving with twist `m` (same frame):
    /// `f = m (v − c × ω)`, `n = I_c ω + c × f`.
    #[inline]
    pub fn mul_motion(&self, m: &Motion<T>) -> Force<T> {
        let lin = (m.linear - self.com.cross(&m.angular)) * self.mass;
        Force {
            angular: mat_vec(&self.inertia_com, &m.angular) + self.com.cross(&lin),
            linear: lin,
        }
    }

    /// The same body expressed in frame a, given `aMb` with this inertia in b.
    pub fn transformed(&self, a_m_b: &Transform<T>) -> SpatialInertia<T> {
        let r = &a_m_b.rotation;
        SpatialInertia {
            mass: self.mass,
            com: a_m_b.transform_point(&self.com),
            inertia_com: r * self.inertia_com * r.transpose(),
        }
    }

    /// The composite of two bodies expressed in the same frame (parallel-axis theorem):
    /// `m = m₁ + m₂`, `c = (m₁c₁ + m₂c₂)/m`, `I_c = Σ I_cᵢ + mᵢ(|dᵢ|² 1 − dᵢdᵢᵀ)`, `dᵢ = cᵢ − c`.
    pub fn add(&self, other: &SpatialInertia<T>) -> SpatialInertia<T> {
        let mass = self.mass + other.mass;
        if mass <= T::zero() {
            return SpatialInertia {
                mass,
                com: Vector3::zeros(),
                inertia_com: self.inertia_com + other.inertia_com,
            };
        }
        let com = (self.com * self.mass + other.com * other.mass) / mass;
        SpatialInertia {
            mass,
            com,
            inertia_com: self.inertia_com
                + other.inertia_com
                + parallel_axis(&(self.com - com), self.mass)
                + parallel_axis(&(other.com - com), other.mass),
        }
    }

    /// Rotational inertia about the frame's origin: `I_o = I_c + m(|c|² 1 − c cᵀ)`.
    pub fn inertia_about_origin(&self) -> Matrix3<T> {
        self.inertia_com + parallel_axis(&self.com, self.mass)
    }

    /// Casts an `f64` inertia into scalar type `T`.
    #[inline]
    pub fn cast_from(i: &SpatialInertia<f64>) -> SpatialInertia<T> {
        SpatialInertia {
            mass: scalar(i.mass),
            com: cast3(&i.com),
            inertia_com: cast33(&i.inertia_com),
        }
    }
}

/// A spatial inertia in origin form `(m, h = m c, I_o)`, `I_o` the rotational inertia about the
/// frame's origin: sums of bodies are plain sums, and a change of frame needs no division —
/// what the composite-rigid-body algorithm wants.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OriginInertia<T: RealField + Copy> {
    /// Mass m (kg).
    pub mass: T,
    /// First mass moment h = m c (kg·m).
    pub first_moment: Vector3<T>,
    /// Rotational inertia about the origin, `I_o = I_c − m [c]×²` (kg·m²).
    pub inertia_origin: Matrix3<T>,
}

impl<T: RealField + Copy> OriginInertia<T> {
    /// From `(m, c, I_c)`.
    pub fn from_inertia(i: &SpatialInertia<T>) -> Self {
        Self {
            mass: i.mass,
            first_moment: i.com * i.mass,
            inertia_origin: i.inertia_about_origin(),
        }
    }

    /// Momentum `(n, f) = (I_o ω + h × v, m v − h × ω)`.
    #[inline]
    pub fn mul_motion(&self, m: &Motion<T>) -> Force<T> {
        Force {
            angular: mat_vec(&self.inertia_origin, &m.angular) + self.first_moment.cross(&m.linear),
            linear: m.linear * self.mass - self.first_moment.cross(&m.angular),
        }
    }

    /// This body, given in frame b, expressed in frame a (`aMb = (R, p)`): `m' = m`,
    /// `h' = R h + m p`, `I_o' = R I_o Rᵀ − ([Rh]×[p]× + [p]×[Rh]× + m [p]×²)` — the terms of
    /// [`OriginInertia::add_transformed_to`], with the skew products written as
    /// `[a]×[b]× = b aᵀ − (a·b) 1` and `R I_o Rᵀ` formed as a symmetric matrix (upper triangle).
    #[inline]
    pub fn transformed(&self, a_m_b: &Transform<T>) -> OriginInertia<T> {
        let r = &a_m_b.rotation;
        let p = &a_m_b.translation;
        let m = self.mass;
        let rh = mat_vec(r, &self.first_moment);
        let ri = mat_mat(r, &self.inertia_origin);
        // (R I_o Rᵀ)_{ab} = Σ_k (R I_o)_{ak} R_{bk}
        let rirt = |a: usize, b: usize| {
            ri[(a, 0)] * r[(b, 0)] + ri[(a, 1)] * r[(b, 1)] + ri[(a, 2)] * r[(b, 2)]
        };
        let diag = (rh.dot(p) + rh.dot(p)) + m * p.dot(p);
        let entry = |a: usize, b: usize| {
            let e = rirt(a, b) - (p[a] * rh[b] + rh[a] * p[b]) - m * p[a] * p[b];
            if a == b {
                e + diag
            } else {
                e
            }
        };
        OriginInertia {
            mass: m,
            first_moment: rh + p * m,
            inertia_origin: symmetric_from(entry),
        }
    }

    /// The time derivative `İ = v ×* I − I v×` of this inertia (given in a fixed frame) when its
    /// body moves with twist `v = (ω, v_o)` in that frame, as an origin-form inertia of mass 0
    /// (so [`OriginInertia::mul_motion`] applies it): `ḣ = ω × h + m v_o`,
    /// `İ_o = [ω]× I_o − I_o [ω]× − ([v_o]×[h]× + [h]×[v_o]×)`
    /// `= A + Aᵀ − (h v_oᵀ + v_o hᵀ) + 2 (v_o·h) 1` with `A = [ω]× I_o`. Symmetric.
    #[inline]
    pub fn rate(&self, v: &Motion<T>) -> OriginInertia<T> {
        let (w, vo, h) = (&v.angular, &v.linear, &self.first_moment);
        let io = &self.inertia_origin;
        let cols = [
            w.cross(&io.column(0).into_owned()),
            w.cross(&io.column(1).into_owned()),
            w.cross(&io.column(2).into_owned()),
        ];
        // A_{ab} = cols[b][a]
        let vh = vo.dot(h);
        let diag = vh + vh;
        let entry = |a: usize, b: usize| {
            let e = cols[b][a] + cols[a][b] - (h[a] * vo[b] + vo[a] * h[b]);
            if a == b {
                e + diag
            } else {
                e
            }
        };
        OriginInertia {
            mass: T::zero(),
            first_moment: w.cross(h) + vo * self.mass,
            inertia_origin: symmetric_from(entry),
        }
    }

    /// Adds `o` (same frame) entry by entry: the inertia of the union of the two bodies (or the
    /// sum of two inertia rates).
    #[inline]
    pub fn add_assign(&mut self, o: &OriginInertia<T>) {
        self.mass += o.mass;
        self.first_moment += o.first_moment;
        self.inertia_origin += o.inertia_origin;
    }

    /// Adds this body, given in frame b, to `acc` given in frame a (`aMb = (R, p)`):
    /// `h' = R h + m p`, `I_o' = R I_o Rᵀ − ([Rh]×[p]× + [p]×[Rh]× + m [p]×²)`.
    #[inline]
    pub fn add_transformed_to(&self, a_m_b: &Transform<T>, acc: &mut OriginInertia<T>) {
        let r = &a_m_b.rotation;
        let p = &a_m_b.translation;
        let rh = mat_vec(r, &self.first_moment);
        let (sp, srh) = (skew(p), skew(&rh));
        acc.mass += self.mass;
        acc.first_moment += rh + p * self.mass;
        acc.inertia_origin += mat_mat(&mat_mat(r, &self.inertia_origin), &r.transpose())
            - (mat_mat(&srh, &sp) + mat_mat(&sp, &srh) + mat_mat(&sp, &sp) * self.mass);
    }
}

/// The symmetric 3 × 3 matrix whose upper triangle is `entry(a, b)`, a ≤ b (each entry
/// evaluated once, in the order (0,0), (0,1), (0,2), (1,1), (1,2), (2,2)).
fn symmetric_from<T: RealField + Copy>(entry: impl Fn(usize, usize) -> T) -> Matrix3<T> {
    let (i00, i01, i02, i11, i12, i22) = (
        entry(0, 0),
        entry(0, 1),
        entry(0, 2),
        entry(1, 1),
        entry(1, 2),
        entry(2, 2),
    );
    Matrix3::new(i00, i01, i02, i01, i11, i12, i02, i12, i22)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The written-out products (and the parallel-axis term) are nalgebra's to the bit in `f64`
    /// (so replacing them changed no result), on random matrices and vectors over several
    /// magnitudes.
    #[test]
    fn written_out_products_equal_nalgebra_bitwise() {
        let mut seed = 7u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let u = (seed >> 11) as f64 / (1u64 << 53) as f64;
            (2.0 * u - 1.0) * 10f64.powi(((seed >> 3) % 7) as i32 - 3)
        };
        for _ in 0..2000 {
            let a = Matrix3::from_fn(|_, _| next());
            let b = Matrix3::from_fn(|_, _| next());
            let x = Vector3::from_fn(|_, _| next());
            let bits = |m: &[f64]| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(mat_vec(&a, &x).as_slice()), bits((a * x).as_slice()));
            assert_eq!(
                bits(mat_t_vec(&a, &x).as_slice()),
                bits((a.transpose() * x).as_slice())
            );
            assert_eq!(bits(mat_mat(&a, &b).as_slice()), bits((a * b).as_slice()));
            // the parallel-axis term, also with zero components (a centre of mass on an axis)
            let m = next().abs();
            for d in [
                x,
                Vector3::new(0.0, 0.0, x[2]),
                Vector3::new(-0.0, x[1], 0.0),
            ] {
                let nalgebra = (Matrix3::identity() * d.dot(&d) - d * d.transpose()) * m;
                assert_eq!(
                    bits(parallel_axis(&d, m).as_slice()),
                    bits(nalgebra.as_slice())
                );
            }
        }
    }

    /// `transformed` equals `add_transformed_to` onto a zero inertia, and `rate` is
    /// `İ m = v ×* (I m) − I (v × m)` on random motions `m`.
    #[test]
    fn transformed_inertia_and_its_rate() {
        let body = SpatialInertia {
            mass: 1.3,
            com: Vector3::new(0.1, -0.25, 0.4),
            inertia_com: Matrix3::new(0.05, 0.01, -0.004, 0.01, 0.03, 0.002, -0.004, 0.002, 0.02),
        };
        let t = Transform::new(
            axis_angle(&Vector3::new(0.4, -1.0, 0.3).normalize(), 1.1),
            Vector3::new(-0.3, 0.2, 0.7),
        );
        let local = OriginInertia::from_inertia(&body);
        let mut want = OriginInertia {
            mass: 0.0f64,
            first_moment: Vector3::zeros(),
            inertia_origin: Matrix3::zeros(),
        };
        local.add_transformed_to(&t, &mut want);
        let got = local.transformed(&t);
        assert!((got.mass - want.mass).abs() < 1e-15);
        assert!((got.first_moment - want.first_moment).norm() < 1e-14);
        assert!((got.inertia_origin - want.inertia_origin).norm() < 1e-14);
        let v = Motion::new(Vector3::new(0.7, -1.2, 0.4), Vector3::new(0.3, 0.9, -0.5));
        let rate = got.rate(&v);
        assert!((rate.inertia_origin - rate.inertia_origin.transpose()).norm() < 1e-15);
        for m in [
            Motion::new(Vector3::new(1.0, 0.2, -0.3), Vector3::new(0.0, 0.5, 0.1)),
            Motion::new(Vector3::new(-0.4, 0.0, 0.8), Vector3::new(1.5, -0.2, 0.3)),
        ] {
            let b = rate.mul_motion(&m);
            let w = v.cross_force(&got.mul_motion(&m)) - got.mul_motion(&v.cross(&m));
            assert!((b.angular - w.angular).norm() < 1e-14);
            assert!((b.linear - w.linear).norm() < 1e-14);
        }
    }

    #[test]
    fn act_and_act_inv_are_inverse() {
        let r = axis_angle(&Vector3::new(0.3, -0.4, 0.5).normalize(), 0.7);
        let t = Transform::new(r, Vector3::new(0.1, 0.2, -0.3));
        let m = Motion::new(Vector3::new(1.0, 2.0, 3.0), Vector3::new(-1.0, 0.5, 0.2));
        let back = t.act_inv_motion(&t.act_motion(&m));
        assert!((back.angular - m.angular).norm() < 1e-14);
        assert!((back.linear - m.linear).norm() < 1e-14);
        // power is frame invariant: (X m)·(X* f) = m·f
        let f = Force {
            angular: Vector3::new(0.3, 0.1, -2.0),
            linear: Vector3::new(4.0, 1.0, 0.5),
        };
        let p1: f64 = m.dot(&f);
        let p2 = t.act_motion(&m).dot(&t.act_force(&f));
        assert!((p1 - p2).abs() < 1e-12);
    }

    #[test]
    fn composite_inertia_matches_sum_of_momenta() {
        let a = SpatialInertia {
            mass: 1.5,
            com: Vector3::new(0.1, 0.0, -0.2),
            inertia_com: Matrix3::from_diagonal(&Vector3::new(0.02, 0.03, 0.01)),
        };
        let b = SpatialInertia {
            mass: 0.5,
            com: Vector3::new(-0.1, 0.3, 0.0),
            inertia_com: Matrix3::from_diagonal(&Vector3::new(0.01, 0.01, 0.02)),
        };
        let m = Motion::new(Vector3::new(0.3, -1.0, 2.0), Vector3::new(0.5, 0.4, -0.2));
        let h1 = a.mul_motion(&m) + b.mul_motion(&m);
        let h2 = a.add(&b).mul_motion(&m);
        assert!((h1.angular - h2.angular).norm() < 1e-14);
        assert!((h1.linear - h2.linear).norm() < 1e-14);
        // origin form: the same momenta, also after a change of frame
        let t = Transform::new(
            axis_angle(&Vector3::new(1.0, 2.0, -0.5).normalize(), 0.9),
            Vector3::new(0.2, -0.1, 0.4),
        );
        let mut acc = OriginInertia::from_inertia(&a);
        OriginInertia::from_inertia(&b).add_transformed_to(&t, &mut acc);
        let want = a.add(&b.transformed(&t)).mul_motion(&m);
        let got = acc.mul_motion(&m);
        assert!((want.angular - got.angular).norm() < 1e-14);
        assert!((want.linear - got.linear).norm() < 1e-14);
    }
}
