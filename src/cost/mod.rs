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

use crate::dynamics::{with_literal_nv, Model, Tangents};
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
/// is the residual Jacobian, given by its non-zero column blocks `(offset, block)` (each block's
/// first m rows are used).
pub fn accumulate_gauss_newton(
    residual: &[f64],
    blocks: &[(usize, &DMatrix<f64>)],
    weight: f64,
    gradient: &mut DVector<f64>,
    hessian: &mut DMatrix<f64>,
) {
    // The residual lengths of the features on the arms (3: a frame's velocity; nv ∈ {1, 2, 3,
    // 6, 7}: the joint accelerations) and, when every block is n columns wide (the Jacobians
    // in q, v, u), n as literals, so that the loops unroll; one source, the same operations in
    // the same order: the same bits for every size.
    let m = residual.len();
    let n = blocks.first().map_or(0, |b| b.1.ncols());
    macro_rules! by_length {
        ($width:expr) => {
            match m {
                1 => gauss_newton_kernel(1, $width, residual, blocks, weight, gradient, hessian),
                2 => gauss_newton_kernel(2, $width, residual, blocks, weight, gradient, hessian),
                3 => gauss_newton_kernel(3, $width, residual, blocks, weight, gradient, hessian),
                6 => gauss_newton_kernel(6, $width, residual, blocks, weight, gradient, hessian),
                7 => gauss_newton_kernel(7, $width, residual, blocks, weight, gradient, hessian),
                _ => gauss_newton_kernel(m, $width, residual, blocks, weight, gradient, hessian),
            }
        };
    }
    if (1..=7).contains(&n) && blocks.iter().all(|b| b.1.ncols() == n) {
        with_literal_nv!(n, by_length!(Some(n)))
    } else {
        by_length!(None)
    }
}

/// [`accumulate_gauss_newton`] for residuals of length `m` and blocks of `width` columns each
/// (`None`: each block's own): the gradient's entries block by block, then each pair of blocks
/// (and of columns within a block) once, added to both of its mirror entries; the dot
/// products summed in order. `#[inline(always)]`, so that literal `m` and `width` unroll.
#[inline(always)]
fn gauss_newton_kernel(
    m: usize,
    width: Option<usize>,
    residual: &[f64],
    blocks: &[(usize, &DMatrix<f64>)],
    weight: f64,
    gradient: &mut DVector<f64>,
    hessian: &mut DMatrix<f64>,
) {
    let two_w = 2.0 * weight;
    let r = &residual[..m];
    let ldh = hessian.nrows();
    let h = hessian.as_mut_slice();
    let g = gradient.as_mut_slice();
    let columns = |j: &DMatrix<f64>| width.unwrap_or(j.ncols());
    // column c of a block: its first m rows (column-major storage)
    fn column(j: &DMatrix<f64>, c: usize, m: usize) -> &[f64] {
        let ld = j.nrows();
        &j.as_slice()[c * ld..c * ld + m]
    }
    let dot = |a: &[f64], b: &[f64]| a[..m].iter().zip(&b[..m]).map(|(x, y)| x * y).sum::<f64>();
    for (ia, &(oa, ja)) in blocks.iter().enumerate() {
        for c in 0..columns(ja) {
            g[oa + c] += two_w * dot(column(ja, c, m), r);
        }
        for (ib, &(ob, jb)) in blocks[ia..].iter().enumerate() {
            let same = ib == 0;
            for ca in 0..columns(ja) {
                let col_a = column(ja, ca, m);
                let first = if same { ca } else { 0 };
                for cb in first..columns(jb) {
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

    /// The Gauss–Newton accumulation against nalgebra's `Jᵀr` and `JᵀJ` of the dense Jacobian
    /// assembled from the blocks, for every residual length with a literal path and one
    /// without (4), blocks of one width n = 1…8 (8 on the runtime path) and of several widths,
    /// with row counts above m; and the bits of the literal sizes against sizes hidden from
    /// the compiler (`black_box`).
    #[test]
    fn gauss_newton_matches_dense_products() {
        let val = |i: usize, s: f64| (0.37 * i as f64 + s).sin() * (1.0 + 0.1 * i as f64);
        for m in [1, 2, 3, 4, 6, 7] {
            for (n, widths) in (1..=8)
                .map(|n| (n, [n, n, n]))
                .chain([(7, [7, 7, 3]), (3, [3, 2, 3])])
            {
                let residual: Vec<f64> = (0..m).map(|i| val(i, 0.3)).collect();
                let blocks: Vec<DMatrix<f64>> = widths
                    .iter()
                    .enumerate()
                    .map(|(b, &w)| {
                        DMatrix::from_fn(m + b % 2, w, |r, c| val(r * w + c, 1.1 + b as f64))
                    })
                    .collect();
                // q, v and u blocks of z = (q, v, u, u_prev)
                let offsets = [0, n, 2 * n];
                let pairs: Vec<(usize, &DMatrix<f64>)> =
                    offsets.iter().copied().zip(blocks.iter()).collect();
                let dim = 4 * n;
                let mut jac = DMatrix::zeros(m, dim);
                for (&o, b) in offsets.iter().zip(&blocks) {
                    jac.view_mut((0, o), (m, b.ncols()))
                        .copy_from(&b.rows(0, m));
                }
                let r = DVector::from_column_slice(&residual);
                let start_g = DVector::from_fn(dim, |i, _| val(i, 0.9));
                let start_h = DMatrix::from_fn(dim, dim, |r, c| val(r * dim + c, 0.2));
                let want_g = &start_g + 2.0 * 0.8 * jac.transpose() * &r;
                let want_h = &start_h + 2.0 * 0.8 * jac.transpose() * &jac;
                let (mut g, mut h) = (start_g.clone(), start_h.clone());
                accumulate_gauss_newton(&residual, &pairs, 0.8, &mut g, &mut h);
                let close = |a: &[f64], b: &[f64]| {
                    a.iter()
                        .zip(b)
                        .all(|(x, y)| (x - y).abs() <= 1e-13 * (1.0 + y.abs()))
                };
                assert!(
                    close(g.as_slice(), want_g.as_slice()),
                    "m = {m}, {widths:?}: gradient"
                );
                assert!(
                    close(h.as_slice(), want_h.as_slice()),
                    "m = {m}, {widths:?}: Hessian"
                );
                // the runtime sizes
                let (mut g2, mut h2) = (start_g.clone(), start_h.clone());
                gauss_newton_kernel(
                    std::hint::black_box(m),
                    std::hint::black_box(None),
                    &residual,
                    &pairs,
                    0.8,
                    &mut g2,
                    &mut h2,
                );
                let bits = |x: &[f64]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                assert_eq!(
                    bits(g.as_slice()),
                    bits(g2.as_slice()),
                    "m = {m}, {widths:?}"
                );
                assert_eq!(
                    bits(h.as_slice()),
                    bits(h2.as_slice()),
                    "m = {m}, {widths:?}"
                );
            }
        }
    }
}
