//! The whole `moirl` command with a cost feature of one's own: a binary that links a typetag
//! feature plugin and hands over to [`moirl::cli::main`]. Every command then knows the feature
//! by name — in a problem file for `solve`, and in a study file's `[[features]]` for `learn`,
//! `evaluate`, `compare` and `demo`.
//!
//! The feature: `weighted_joint_velocity`, `φ = Σ_j g_j v_j²` ((rad/s)²) with one non-negative
//! gain `g_j` per joint (`gains = [1.0, 0.5]`); exact Hessian `2·diag(g)` on the v block.
//!
//! ```sh
//! cargo run --release --example custom_feature_cli -- simulate --out data --subjects 1 --postures 2 --trials 2
//! cat > study.toml <<'END'
//! [[features]]
//! type = "weighted_joint_velocity"
//! gains = [1.0, 0.5]
//! [[features]]
//! type = "joint_acceleration"
//! [[features]]
//! type = "torque"
//! END
//! cargo run --release --example custom_feature_cli -- learn --dataset data --protocol sipi --study study.toml --out run
//! cargo run --release --example custom_feature_cli -- evaluate --dataset data --weights run/weights.json --study study.toml --out eval
//! ```
//!
//! (`tests/custom_feature_cli.rs` runs these steps on a small study.)

use moirl::cost::{Curvature, Feature, KnotContext};
use moirl::dynamics::Model;
use moirl::error::CostError;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// `φ = Σ_j g_j v_j²` ((rad/s)²): joint speeds weighted per joint.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WeightedJointVelocity {
    /// One gain per joint, `g_j ≥ 0` (dimensionless).
    pub gains: Vec<f64>,
}

#[typetag::serde(name = "weighted_joint_velocity")]
impl Feature for WeightedJointVelocity {
    fn prepare(&mut self, model: &Model) -> Result<(), CostError> {
        let bad = |reason: String| CostError::Parameter {
            feature: "weighted_joint_velocity".into(),
            field: "gains".into(),
            reason,
        };
        if self.gains.len() != model.nv() {
            return Err(bad(format!(
                "{} gains for a model of {} joints",
                self.gains.len(),
                model.nv()
            )));
        }
        if let Some(j) = self
            .gains
            .iter()
            .position(|g| !(g.is_finite() && *g >= 0.0))
        {
            return Err(bad(format!("gains[{j}] = {} is not ≥ 0", self.gains[j])));
        }
        Ok(())
    }

    fn unit(&self) -> &'static str {
        "(rad/s)^2"
    }

    fn value(&self, ctx: &KnotContext) -> f64 {
        ctx.v.iter().zip(&self.gains).map(|(v, g)| g * v * v).sum()
    }

    fn accumulate_derivatives(
        &self,
        ctx: &KnotContext,
        weight: f64,
        gradient: &mut DVector<f64>,
        hessian: &mut DMatrix<f64>,
    ) -> f64 {
        let at = ctx.variables().v();
        for (j, (v, g)) in ctx.v.iter().zip(&self.gains).enumerate() {
            gradient[at + j] += 2.0 * weight * g * v;
            hessian[(at + j, at + j)] += 2.0 * weight * g;
        }
        self.value(ctx)
    }

    fn curvature(&self) -> Curvature {
        Curvature::Exact
    }
}

/// The `moirl` command, with the plugin above linked in.
#[allow(dead_code)] // a function of `tests/custom_feature_cli.rs`, where it is not called
fn main() {
    moirl::cli::main()
}
