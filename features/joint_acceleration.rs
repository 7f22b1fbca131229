//! `joint_acceleration`: φ = aᵀa with a = FD(q, v, τ) the knot's joint acceleration.

use crate::cost::{accumulate_gauss_newton, Curvature, Feature, KnotContext};
use crate::dynamics::Tangents;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// `φ = aᵀa` ((rad/s²)²), `a = M⁻¹(τ − b)` from the knot's dynamics. Gauss–Newton curvature with
/// residual `r = a`, `∂r/∂(q, v, u) = (∂a/∂q, ∂a/∂v, M⁻¹)`.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointAcceleration {}

#[typetag::serde(name = "joint_acceleration")]
impl Feature for JointAcceleration {
    fn unit(&self) -> &'static str {
        "(rad/s^2)^2"
    }

    fn value(&self, ctx: &KnotContext) -> f64 {
        ctx.data.ddq.norm_squared()
    }

    fn accumulate_derivatives(
        &self,
        ctx: &KnotContext,
        weight: f64,
        gradient: &mut DVector<f64>,
        hessian: &mut DMatrix<f64>,
    ) -> f64 {
        let z = ctx.variables();
        let d = ctx.data;
        let blocks = [
            (z.q(), &d.da_dq),
            (z.v(), &d.da_dv),
            (z.u(), &d.mass_inverse),
        ];
        accumulate_gauss_newton(d.ddq.as_slice(), &blocks, weight, gradient, hessian);
        d.ddq.norm_squared()
    }

    fn curvature(&self) -> Curvature {
        Curvature::GaussNewton
    }

    /// The second-order term of `∇²(aᵀa) = 2 JᵀJ + 2 Σ_r a_r ∇²a_r` over (q, v, u), from the
    /// dual-number tangents of the forward dynamics.
    fn accumulate_curvature_correction(
        &self,
        ctx: &KnotContext,
        tangents: &Tangents,
        weight: f64,
        hessian: &mut DMatrix<f64>,
    ) -> bool {
        let z = ctx.variables();
        ctx.model.add_acceleration_hessian(
            tangents,
            ctx.data.ddq.as_slice(),
            2.0 * weight,
            z.u(),
            hessian,
        );
        true
    }

    fn residual(&self, ctx: &KnotContext, out: &mut Vec<f64>) {
        out.clear();
        out.extend_from_slice(ctx.data.ddq.as_slice());
    }
}
