//! Cost features and their time-windowed weighting.
//!
//! A feature is a per-knot scalar `φ(x_k, u_k, u_{k−1})`; the cost of a trajectory of `T` running
//! knots under a [`WeightSchedule`] `W` (N_w windows × N_Φ features) is
//! `Σ_k dt · Σ_i W[window(k), i] · φ_i(k)` with `window(k) = ⌊k·N_w/T⌋`, i.e. `Σ_s w_sᵀ Φ_s` with
//! the per-window feature totals `Φ_s = Σ_{k ∈ s} dt·φ(k)`.
//!
//! Features are typetag plugins: a new feature is a type implementing [`Feature`] with
//! `#[typetag::serde(name = "…")]`, usable by name from TOML/JSON (`type = "…"`).

mod context;
mod feature_set;
mod schedule;

#[path = "../../features/mod.rs"]
pub mod features;

pub use context::{KnotContext, KnotVariables};
pub use feature_set::{registered_feature_names, FeatureSet, FeatureTotals};
pub use schedule::{resample_windows, WeightSchedule};

use crate::dynamics::{Model, Tangents};
use crate::error::CostError;
use nalgebra::{DMatrix, DVector};

/// How a feature's [`Feature::accumulate_derivatives`] Hessian relates to the true one.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Curvature {
    /// The exact Hessian (the feature is quadratic in its variables).
    Exact,
    /// Gauss–Newton `2 JᵀJ` of a squared residual `φ = |r|²` (see [`Feature::residual`]).
    GaussNewton,
    /// A positive-semidefinite part of the exact Hessian (negative curvature dropped).
    PsdPart,
}

/// A per-knot cost feature `φ(z)` of the knot variables `z = (q, v, u, u_prev)` (see
/// [`KnotVariables`]), evaluated from what the knot's dynamics already computed ([`KnotContext`]):
/// no feature recomputes forward dynamics or kinematics.
///
/// Derivatives are with respect to `z` (length `4·nv`, blocks in the order q, v, u, u_prev).
/// The Hessian is positive semidefinite; [`Feature::curvature`] says how it approximates the
/// exact one. A knot's cost is `dt · Σ_i w_i φ_i`: features do not include `dt` themselves.
///
/// Object-safe and `f64`-only so that typetag can register implementations.
#[typetag::serde(tag = "type")]
pub trait Feature: Send + Sync + std::fmt::Debug {
    /// Binds the feature to a model (resolve frame names, check dimensions). Called once before
    /// evaluation; errors name the offending parameter.
    fn prepare(&mut self, _model: &Model) -> Result<(), CostError> {
        Ok(())
    }

    /// Physical unit of φ (documentation and reports), e.g. `"(m/s)^2"`.
    fn unit(&self) -> &'static str;

    /// φ at the knot.
    fn value(&self, ctx: &KnotContext) -> f64;

    /// Adds `weight·∇φ` to `gradient` (length 4·nv) and `weight·H` to `hessian` (4·nv square),
    /// `H` the PSD Hessian approximation; returns φ.
    fn accumulate_derivatives(
        &self,
        ctx: &KnotContext,
        weight: f64,
        gradient: &mut DVector<f64>,
        hessian: &mut DMatrix<f64>,
    ) -> f64;

    /// How the Hessian relates to the exact one.
    fn curvature(&self) -> Curvature;

    /// Exact second derivatives: adds `weight · (∇²φ − H)` to `hessian` (4·nv square, z order),
    /// `H` the curvature [`Feature::accumulate_derivatives`] adds, so that the two together are
    /// the exact Hessian `∇²φ` (indefinite in general). `tangents` holds the derivatives of the
    /// knot's rigid-body quantities along each q direction (dual numbers, see [`Tangents`];
    /// `ctx.data` holds their values): the q–v entries are the q directions' derivatives of
    /// the v-Jacobians (to be mirrored), and along v alone only the accelerations have second
    /// derivatives ([`Tangents::acceleration_vv`]). Returns false if the feature has no exact
    /// second derivative; the default returns true (nothing to add) for
    /// [`Curvature::Exact`] features and false for the others, whose Hessian callers then take
    /// by finite differences of the gradients.
    fn accumulate_curvature_correction(
        &self,
        _ctx: &KnotContext,
        _tangents: &Tangents,
        _weight: f64,
        _hessian: &mut DMatrix<f64>,
    ) -> bool {
        self.curvature() == Curvature::Exact
    }

    /// For [`Curvature::GaussNewton`] features `φ = |r|²`: writes the residual `r` into `out`
    /// (cleared first). Others leave `out` empty.
    fn residual(&self, _ctx: &KnotContext, out: &mut Vec<f64>) {
        out.clear();
    }
}

/// Adds `weight · 2 Jᵀ r` to the gradient and `weight · 2 JᵀJ` to the Hessian, where `J` (m × 4nv)
/// is the residual Jacobian, given by its non-zero column blocks `(offset, block)`.
pub fn accumulate_gauss_newton(
    residual: &[f64],
    blocks: &[(usize, &DMatrix<f64>)],
    weight: f64,
    gradient: &mut DVector<f64>,
    hessian: &mut DMatrix<f64>,
) {
    // residual lengths of the features on the arms (3: a frame's velocity; nv ∈ {1, 2, 3, 6, 7}:
    // the joint accelerations) on a fixed-size dot product, the same sums in the same order
    match residual.len() {
        1 => gauss_newton_fixed::<1>(residual, blocks, weight, gradient, hessian),
        2 => gauss_newton_fixed::<2>(residual, blocks, weight, gradient, hessian),
        3 => gauss_newton_fixed::<3>(residual, blocks, weight, gradient, hessian),
        6 => gauss_newton_fixed::<6>(residual, blocks, weight, gradient, hessian),
        7 => gauss_newton_fixed::<7>(residual, blocks, weight, gradient, hessian),
        _ => gauss_newton_dynamic(residual, blocks, weight, gradient, hessian),
    }
}

/// [`accumulate_gauss_newton`] for any residual length.
fn gauss_newton_dynamic(
    residual: &[f64],
    blocks: &[(usize, &DMatrix<f64>)],
    weight: f64,
    gradient: &mut DVector<f64>,
    hessian: &mut DMatrix<f64>,
) {
    let two_w = 2.0 * weight;
    let m = residual.len();
    let ldh = hessian.nrows();
    let h = hessian.as_mut_slice();
    // column c of a block: its first m rows (column-major storage)
    fn column(j: &DMatrix<f64>, c: usize, m: usize) -> &[f64] {
        let ld = j.nrows();
        &j.as_slice()[c * ld..c * ld + m]
    }
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    for (ia, &(oa, ja)) in blocks.iter().enumerate() {
        for c in 0..ja.ncols() {
            gradient[oa + c] += two_w * dot(column(ja, c, m), residual);
        }
        // JᵀJ is symmetric: each pair of blocks (and of columns within a block) once, added
        // to both of its mirror entries
        for (ib, &(ob, jb)) in blocks[ia..].iter().enumerate() {
            let same = ib == 0;
            for ca in 0..ja.ncols() {
                let col_a = column(ja, ca, m);
                let first = if same { ca } else { 0 };
                for cb in first..jb.ncols() {
                    let v = two_w * dot(col_a, column(jb, cb, m));
                    let (i, j) = (oa + ca, ob + cb);
                    h[j * ldh + i] += v;
                    if i != j || !same {
                        h[i * ldh + j] += v;
                    }
                }
            }
        }
    }
}

/// [`gauss_newton_dynamic`] for residuals of length `M`: the columns gathered once as
/// `&[f64; M]` (flat, block by block), so that the dot products unroll. The same products summed
/// in the same order, each Hessian entry updated by the same `+=`s in the same order (the loops
/// run over the blocks as in the dynamic path): bit-identical (unit test). More than
/// `MAX_COLUMNS` columns or `MAX_BLOCKS` blocks take the dynamic path.
fn gauss_newton_fixed<const M: usize>(
    residual: &[f64],
    blocks: &[(usize, &DMatrix<f64>)],
    weight: f64,
    gradient: &mut DVector<f64>,
    hessian: &mut DMatrix<f64>,
) {
    const MAX_COLUMNS: usize = 32;
    const MAX_BLOCKS: usize = 8;
    let total: usize = blocks.iter().map(|b| b.1.ncols()).sum();
    if total > MAX_COLUMNS || blocks.len() > MAX_BLOCKS || blocks.iter().any(|b| b.1.nrows() < M) {
        return gauss_newton_dynamic(residual, blocks, weight, gradient, hessian);
    }
    let two_w = 2.0 * weight;
    let r: &[f64; M] = residual.try_into().expect("residual of length M");
    let zero = [0.0; M];
    let mut cols: [&[f64; M]; MAX_COLUMNS] = [&zero; MAX_COLUMNS];
    let mut index = [0usize; MAX_COLUMNS];
    // columns of block b: start[b]..start[b + 1]
    let mut start = [0usize; MAX_BLOCKS + 1];
    let mut c = 0;
    for (b, &(o, j)) in blocks.iter().enumerate() {
        let ld = j.nrows();
        for (jc, col) in j.as_slice().chunks_exact(ld).enumerate() {
            cols[c] = col[..M].try_into().expect("M rows");
            index[c] = o + jc;
            c += 1;
        }
        start[b + 1] = c;
    }
    fn dot<const M: usize>(a: &[f64; M], b: &[f64; M]) -> f64 {
        a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>()
    }
    let ldh = hessian.nrows();
    let h = hessian.as_mut_slice();
    let g = gradient.as_mut_slice();
    let nb = blocks.len();
    for ia in 0..nb {
        for ca in start[ia]..start[ia + 1] {
            g[index[ca]] += two_w * dot(cols[ca], r);
        }
        for ib in ia..nb {
            let same = ib == ia;
            for ca in start[ia]..start[ia + 1] {
                let (col_a, i) = (cols[ca], index[ca]);
                let first = if same { ca } else { start[ib] };
                for cb in first..start[ib + 1] {
                    let v = two_w * dot(col_a, cols[cb]);
                    let j = index[cb];
                    h[j * ldh + i] += v;
                    // the dynamic path's `i != j || !same`: another column of the block, or
                    // another block
                    if cb != ca {
                        h[i * ldh + j] += v;
                    }
                }
            }
        }
    }
}

/// For `φ = |x|²` of one block of the knot variables starting at `offset`: adds `weight·2x` to
/// the gradient and `weight·2I` to the Hessian (exact); returns φ.
pub fn accumulate_squared_block(
    x: &[f64],
    offset: usize,
    weight: f64,
    gradient: &mut DVector<f64>,
    hessian: &mut DMatrix<f64>,
) -> f64 {
    for (i, xi) in x.iter().enumerate() {
        gradient[offset + i] += 2.0 * weight * xi;
        hessian[(offset + i, offset + i)] += 2.0 * weight;
    }
    x.iter().map(|x| x * x).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fixed-size Gauss–Newton accumulation equals the dynamic one bit for bit, for every
    /// residual length it serves, with blocks of several widths and row counts above `m`.
    #[test]
    fn gauss_newton_fixed_equals_dynamic_bitwise() {
        let val = |i: usize, s: f64| (0.37 * i as f64 + s).sin() * (1.0 + 0.1 * i as f64);
        for m in [1, 2, 3, 6, 7] {
            let n = 7;
            let residual: Vec<f64> = (0..m).map(|i| val(i, 0.3)).collect();
            let a = DMatrix::from_fn(m + 1, n, |r, c| val(r * n + c, 1.1));
            let b = DMatrix::from_fn(m, n, |r, c| val(r * n + c, 2.3));
            let c = DMatrix::from_fn(m, 3, |r, c| val(r * 3 + c, -0.7));
            let blocks = [(0, &a), (n, &b), (2 * n, &c)];
            let dim = 3 * n + 3;
            let start_g = DVector::from_fn(dim, |i, _| val(i, 0.9));
            let start_h = DMatrix::from_fn(dim, dim, |r, c| val(r * dim + c, 0.2));
            let (mut g1, mut h1) = (start_g.clone(), start_h.clone());
            let (mut g2, mut h2) = (start_g.clone(), start_h.clone());
            gauss_newton_dynamic(&residual, &blocks, 0.8, &mut g1, &mut h1);
            accumulate_gauss_newton(&residual, &blocks, 0.8, &mut g2, &mut h2);
            let bits = |x: &[f64]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(
                bits(g1.as_slice()),
                bits(g2.as_slice()),
                "m = {m}: gradient"
            );
            assert_eq!(bits(h1.as_slice()), bits(h2.as_slice()), "m = {m}: Hessian");
            assert_ne!(h1, start_h, "m = {m}: the Hessian was updated");
        }
    }
}
