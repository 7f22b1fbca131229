//! `hand_velocity`: φ = |ṗ|², ṗ = J(q) v the world-aligned velocity of a frame's origin (m/s).

use crate::cost::{accumulate_gauss_newton, Curvature, Feature, KnotContext};
use crate::dynamics::{Model, Tangents};
use crate::error::CostError;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

fn default_frame() -> String {
    "hand".into()
}

/// Squared Cartesian speed of a frame (default `hand`, the fingertip): `φ = |ṗ|²` in (m/s)².
/// Gauss–Newton curvature with residual `r = ṗ` and `∂r/∂(q, v) = (∂(Jv)/∂q, J)`.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HandVelocity {
    /// The frame whose origin's speed is penalised.
    #[serde(default = "default_frame")]
    pub frame: String,
    #[serde(skip)]
    frame_id: Option<usize>,
}

impl Default for HandVelocity {
    fn default() -> Self {
        Self {
            frame: default_frame(),
            frame_id: None,
        }
    }
}

impl HandVelocity {
    /// Penalises the speed of `frame`.
    pub fn new(frame: impl Into<String>) -> Self {
        Self {
            frame: frame.into(),
            frame_id: None,
        }
    }

    /// The frame index: cached by `prepare`, else looked up (None if the model has no such frame).
    fn id(&self, model: &Model) -> Option<usize> {
        self.frame_id.or_else(|| model.frame_id(&self.frame).ok())
    }
}

#[typetag::serde(name = "hand_velocity")]
impl Feature for HandVelocity {
    fn prepare(&mut self, model: &Model) -> Result<(), CostError> {
        let id = model
            .frame_id(&self.frame)
            .map_err(|e| CostError::Parameter {
                feature: "hand_velocity".into(),
                field: "frame".into(),
                reason: e.to_string(),
            })?;
        self.frame_id = Some(id);
        Ok(())
    }

    fn unit(&self) -> &'static str {
        "(m/s)^2"
    }

    fn value(&self, ctx: &KnotContext) -> f64 {
        match self.id(ctx.model) {
            Some(id) => ctx.model.frame_linear_velocity(ctx.data, id).norm_squared(),
            None => f64::NAN,
        }
    }

    fn accumulate_derivatives(
        &self,
        ctx: &KnotContext,
        weight: f64,
        gradient: &mut DVector<f64>,
        hessian: &mut DMatrix<f64>,
    ) -> f64 {
        let Some(id) = self.id(ctx.model) else {
            return f64::NAN;
        };
        let vel = ctx.model.frame_linear_velocity(ctx.data, id);
        let mut scratch = ctx.frame_scratch.borrow_mut();
        let (dq, dv) = &mut *scratch;
        ctx.model
            .frame_velocity_derivatives(ctx.data, id, ctx.v, dq, dv);
        let z = ctx.variables();
        accumulate_gauss_newton(
            vel.as_slice(),
            &[(z.q(), &*dq), (z.v(), &*dv)],
            weight,
            gradient,
            hessian,
        );
        vel.norm_squared()
    }

    fn curvature(&self) -> Curvature {
        Curvature::GaussNewton
    }

    /// The second-order term of `∇²|ṗ|² = 2 JᵀJ + 2 Σ_c ṗ_c ∇²ṗ_c` over (q, v): column q_b is
    /// `2 ṗᵀ ∂(∂ṗ/∂q, ∂ṗ/∂v)/∂q_b`, from the frame-velocity derivatives evaluated on the
    /// dual-number tangents along each q direction b; its v rows mirrored into row q_b (the
    /// q–v block), and the v–v block zero (ṗ is linear in v).
    fn accumulate_curvature_correction(
        &self,
        ctx: &KnotContext,
        tangents: &Tangents,
        weight: f64,
        hessian: &mut DMatrix<f64>,
    ) -> bool {
        let Some(id) = self.id(ctx.model) else {
            return false;
        };
        let n = ctx.model.nv();
        let vel = ctx.model.frame_linear_velocity(ctx.data, id);
        let mut scratch = tangents.frame_scratch.borrow_mut();
        let (dq, dv) = &mut *scratch;
        for (b, t) in tangents.data.iter().enumerate() {
            ctx.model
                .frame_velocity_derivatives(t, id, &tangents.v, dq, dv);
            for a in 0..n {
                let (mut hq, mut hv) = (0.0, 0.0);
                for c in 0..3 {
                    hq += vel[c] * dq[(c, a)].eps;
                    hv += vel[c] * dv[(c, a)].eps;
                }
                hessian[(a, b)] += 2.0 * weight * hq;
                hessian[(n + a, b)] += 2.0 * weight * hv;
                hessian[(b, n + a)] += 2.0 * weight * hv;
            }
        }
        true
    }

    fn residual(&self, ctx: &KnotContext, out: &mut Vec<f64>) {
        out.clear();
        if let Some(id) = self.id(ctx.model) {
            out.extend_from_slice(ctx.model.frame_linear_velocity(ctx.data, id).as_slice());
        }
    }
}
