//! `energy`: φ = √((vᵀτ)² + ε), a smooth absolute mechanical power (W).

use crate::cost::{Curvature, Feature, KnotContext};
use crate::dynamics::{Model, Tangents};
use crate::error::CostError;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

fn default_epsilon() -> f64 {
    1e-2
}

/// Absolute mechanical power `|vᵀτ|`, smoothed: `φ = √(s² + ε)`, `s = vᵀu` (W), ε in W²
/// (default 1e-2, the value of the reference solutions).
///
/// Gradient `(s/φ)(u in the v block, v in the u block)`. Exact Hessian
/// `(ε/φ³) g gᵀ + (s/φ) C` with `g = ∂s/∂z` and `C` the symmetric v–u coupling `[[0, I], [I, 0]]`;
/// the curvature used is its PSD part: the first term plus the positive part of the second,
/// `(|s|/2φ) [[I, σI], [σI, I]]` with `σ = sign(s)`.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Energy {
    /// Smoothing ε (W²), > 0.
    #[serde(default = "default_epsilon")]
    pub epsilon: f64,
}

impl Default for Energy {
    fn default() -> Self {
        Self {
            epsilon: default_epsilon(),
        }
    }
}

#[typetag::serde(name = "energy")]
impl Feature for Energy {
    fn prepare(&mut self, _model: &Model) -> Result<(), CostError> {
        if self.epsilon.is_finite() && self.epsilon > 0.0 {
            Ok(())
        } else {
            Err(CostError::Parameter {
                feature: "energy".into(),
                field: "epsilon".into(),
                reason: format!("{} must be a positive number (W²)", self.epsilon),
            })
        }
    }

    fn unit(&self) -> &'static str {
        "W"
    }

    fn value(&self, ctx: &KnotContext) -> f64 {
        let s: f64 = ctx.v.iter().zip(ctx.u).map(|(v, u)| v * u).sum();
        (s * s + self.epsilon).sqrt()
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
        let s: f64 = ctx.v.iter().zip(ctx.u).map(|(v, u)| v * u).sum();
        let phi = (s * s + self.epsilon).sqrt();
        let d1 = s / phi;
        let d2 = self.epsilon / (phi * phi * phi);
        let half = 0.5 * s.abs() / phi;
        let sigma = s.signum();
        for i in 0..n {
            gradient[z.v() + i] += weight * d1 * ctx.u[i];
            gradient[z.u() + i] += weight * d1 * ctx.v[i];
        }
        // g = (0, u, v, 0): rank-one term over the (v, u) blocks; entry (a, b) of the 2n × 2n
        // (v, u) block, a = block_a·n + i, b = block_b·n + j, gets the PSD diagonal terms
        // where i = j (half within a block, half·σ across)
        let g = |block: usize, i: usize| if block == 0 { ctx.u[i] } else { ctx.v[i] };
        let ld = hessian.nrows();
        let h = hessian.as_mut_slice();
        for block_b in 0..2 {
            for j in 0..n {
                let gb = g(block_b, j);
                let col = &mut h[(z.v() + block_b * n + j) * ld + z.v()..][..2 * n];
                for block_a in 0..2 {
                    for i in 0..n {
                        let mut e = d2 * g(block_a, i) * gb;
                        if i == j {
                            e += if block_a == block_b {
                                half
                            } else {
                                half * sigma
                            };
                        }
                        col[block_a * n + i] += weight * e;
                    }
                }
            }
        }
        phi
    }

    fn curvature(&self) -> Curvature {
        Curvature::PsdPart
    }

    /// Exact minus PSD part: `(s/φ) C − (|s|/2φ) [[I, σI], [σI, I]]`, i.e. `−|s|/2φ` on the v and
    /// u diagonals and `s/2φ` on the v–u coupling diagonals.
    fn accumulate_curvature_correction(
        &self,
        ctx: &KnotContext,
        _tangents: &Tangents,
        weight: f64,
        hessian: &mut DMatrix<f64>,
    ) -> bool {
        let z = ctx.variables();
        let s: f64 = ctx.v.iter().zip(ctx.u).map(|(v, u)| v * u).sum();
        let phi = (s * s + self.epsilon).sqrt();
        let (diagonal, coupling) = (-0.5 * s.abs() / phi, 0.5 * s / phi);
        for i in 0..z.nv {
            let (v, u) = (z.v() + i, z.u() + i);
            hessian[(v, v)] += weight * diagonal;
            hessian[(u, u)] += weight * diagonal;
            hessian[(v, u)] += weight * coupling;
            hessian[(u, v)] += weight * coupling;
        }
        true
    }
}
