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
    /// knot's rigid-body quantities along each q and v direction (dual numbers, see
    /// [`Tangents`]; `ctx.data` holds their values). Returns false if the feature has no exact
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
