//! `geodesic`: φ = vᵀ M(q) v, the squared speed in the kinetic-energy metric (twice the
//! kinetic energy, J).

use crate::cost::{Curvature, Feature, KnotContext};
use crate::dynamics::spatial::{Force, Motion};
use crate::dynamics::Tangents;
use nalgebra::{DMatrix, DVector, Matrix6, Vector6};
use serde::{Deserialize, Serialize};

/// `φ = vᵀ M(q) v = Σ_i v_iᵀ I_i v_i` (J): the body twists `v_i(q, v)` weighted by the body
/// spatial inertias. Gradient `2 Σ_i J_iᵀ I_i v_i = (∂(vᵀMv)/∂q, 2Mv)`, with `J_i = ∂v_i/∂(q, v)`
/// the body-twist Jacobians of the derivative pass. Gauss–Newton curvature `2 Σ_i J_iᵀ I_i J_i`,
/// i.e. of the residual `r = (I_i^{1/2} v_i)_i`. On a planar serial chain (the arm) the same
/// gradient and curvature come from the derivative pass's subtree inertias in planar algebra
/// (`Model::planar_kinetic_gauss_newton`), equal to round-off.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Geodesic {}

/// The 6 × 6 matrix of a body's spatial inertia acting on `(ω, v)`:
/// `[[I_o, [h]×], [−[h]×, m 1]]`.
fn spatial_matrix(ctx: &KnotContext, i: usize) -> Matrix6<f64> {
    let body = &ctx.data.inertia_origin[i];
    let mut m = Matrix6::zeros();
    for a in 0..6 {
        let mut e = Vector6::zeros();
        e[a] = 1.0;
        let f: Force<f64> = body.mul_motion(&Motion::new(
            e.fixed_rows::<3>(0).into(),
            e.fixed_rows::<3>(3).into(),
        ));
        for r in 0..3 {
            m[(r, a)] = f.angular[r];
            m[(r + 3, a)] = f.linear[r];
        }
    }
    m
}

#[typetag::serde(name = "geodesic")]
impl Feature for Geodesic {
    fn unit(&self) -> &'static str {
        "J"
    }

    fn value(&self, ctx: &KnotContext) -> f64 {
        let m = &ctx.data.mass_matrix;
        let n = ctx.v.len();
        let mut s = 0.0;
        for r in 0..n {
            for c in 0..n {
                s += ctx.v[r] * m[(r, c)] * ctx.v[c];
            }
        }
        s
    }

    fn accumulate_derivatives(
        &self,
        ctx: &KnotContext,
        weight: f64,
        gradient: &mut DVector<f64>,
        hessian: &mut DMatrix<f64>,
    ) -> f64 {
        let z = ctx.variables();
        let n = z.nv;
        let d = ctx.data;
        let ld = hessian.nrows();
        // a planar chain (the arm): the same sums in planar algebra over subtree inertias
        if ctx.model.planar_kinetic_gauss_newton(
            d,
            weight,
            gradient.as_mut_slice(),
            hessian.as_mut_slice(),
            ld,
        ) {
            return self.value(ctx);
        }
        // column a < n: ∂/∂q_a, a ≥ n: ∂/∂v_(a−n); z.q() = 0 and z.v() = n, so z-index = a
        let twist = |i: usize, a: usize| {
            if a < n {
                d.body_twist_dq[i * n + a]
            } else {
                d.body_twist_dv[i * n + a - n]
            }
        };
        // v_i depends on q_j, v_j only for j an ancestor of i or i itself (j ≤ i < the end of
        // j's subtree); the other twist Jacobians are exact zeros, whose terms (±0) would leave
        // the sums unchanged — they start at +0 and a sum of finite floats is never −0 — so they
        // are skipped: per body, the directions that move it are gathered first.
        const MAX_DIRECTIONS: usize = 16;
        let (g, hs) = (gradient.as_mut_slice(), hessian.as_mut_slice());
        let mut dirs = [(0usize, Motion::zero()); MAX_DIRECTIONS];
        for i in 0..n {
            let body = &d.inertia_origin[i];
            let h = body.mul_motion(&d.v[i]);
            let mut count = 0;
            for a in 0..2 * n {
                let j = if a < n { a } else { a - n };
                if j <= i && i < ctx.model.subtree_end[j] {
                    if count == MAX_DIRECTIONS {
                        // (more than 8 ancestors) every direction, zeros included
                        count = 0;
                        break;
                    }
                    dirs[count] = (a, twist(i, a));
                    count += 1;
                }
            }
            let dense: Vec<(usize, Motion<f64>)>;
            let dirs = if count > 0 {
                &dirs[..count]
            } else {
                dense = (0..2 * n).map(|a| (a, twist(i, a))).collect();
                &dense[..]
            };
            for &(a, ta) in dirs {
                g[a] += 2.0 * weight * ta.dot(&h);
                let ia = body.mul_motion(&ta);
                let col = &mut hs[a * ld..a * ld + 2 * n];
                for &(b, tb) in dirs {
                    col[b] += 2.0 * weight * tb.dot(&ia);
                }
            }
        }
        self.value(ctx)
    }

    fn curvature(&self) -> Curvature {
        Curvature::GaussNewton
    }

    /// The second-order term of `∇²φ = 2 Σ_i (J_iᵀ I_i J_i + (I_i v_i)·∇²v_i)`: entry (a, q_b)
    /// is `2 Σ_i (I_i v_i)·∂J_i[:, a]/∂q_b`, the twist Jacobians' derivatives along each q
    /// direction b from the dual-number tangents; the v rows mirrored into row q_b (the q–v
    /// block), and the v–v block zero (the twists are linear in v).
    fn accumulate_curvature_correction(
        &self,
        ctx: &KnotContext,
        tangents: &Tangents,
        weight: f64,
        hessian: &mut DMatrix<f64>,
    ) -> bool {
        let n = ctx.model.nv();
        let d = ctx.data;
        for (b, t) in tangents.data.iter().enumerate() {
            for i in 0..n {
                let h = d.inertia_origin[i].mul_motion(&d.v[i]);
                for a in 0..2 * n {
                    let ta = if a < n {
                        t.body_twist_dq[i * n + a]
                    } else {
                        t.body_twist_dv[i * n + a - n]
                    };
                    let eps = Motion::new(ta.angular.map(|x| x.eps), ta.linear.map(|x| x.eps));
                    let term = 2.0 * weight * eps.dot(&h);
                    hessian[(a, b)] += term;
                    if a >= n {
                        hessian[(b, a)] += term;
                    }
                }
            }
        }
        true
    }

    fn residual(&self, ctx: &KnotContext, out: &mut Vec<f64>) {
        out.clear();
        for i in 0..ctx.model.nv() {
            let eig = spatial_matrix(ctx, i).symmetric_eigen();
            let sqrt = eig.eigenvectors
                * Matrix6::from_diagonal(&eig.eigenvalues.map(|e| e.max(0.0).sqrt()))
                * eig.eigenvectors.transpose();
            let v = &ctx.data.v[i];
            let twist = Vector6::new(
                v.angular.x,
                v.angular.y,
                v.angular.z,
                v.linear.x,
                v.linear.y,
                v.linear.z,
            );
            out.extend((sqrt * twist).iter());
        }
    }
}
