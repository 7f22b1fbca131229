//! Calibration of each subject's arm to the reaches before any DOC is built.
//!
//! A manifest's segment lengths are the experimenter's tape measures (or a generator's draw);
//! the arm that made the recordings is another by a few percent, and no weight vector makes a
//! DOC on the wrong arm end where the recorded hand ended: with the hand's x fixed at the bar,
//! the model's end posture along the bar is all a cost can move. The task itself measures the
//! arm: every reach ends with the fingertip on the target. With the subject's model scaled by
//! a factor k about its root joint ([`Model::scaled`]: lengths ×k, masses kept, inertias ×k²),
//! the constrained coordinates of the task frame at a recorded end posture `q_T` are
//! `s + k (p(q_T) − s)` (s: the root joint's origin), so the least-squares k over a set of
//! recordings is
//!
//! `k = Σ_d (t_d − s)·(p_d − s) / Σ_d ‖p_d − s‖²`
//!
//! over the constrained axes only, with `p_d` the frame's position at recording d's last
//! sample under the manifest's arm and `t_d` its target ([`super::trial_target`]). On the
//! development set (`shared/devset`) it gives 1.004, 1.029, 0.971, 1.002 for subjects whose
//! true length factors are 1, 1.03, 0.97, 1.
//!
//! [`Calibration::EndPosture`] (the default of [`super::StudySettings`]) applies it per fit
//! from the fit's training demonstrations only (a held-out trial's end posture is never
//! seen), and from every trial for the oracle and `moirl evaluate`, which learn nothing. It
//! calibrates the human-arm model built from the manifest's anthropometrics; a URDF model
//! ([`super::StudyModel::Urdf`]: a robot's CAD geometry) is used as it is.

use super::{trial_target, StudyModel, StudyTask};
use crate::data::Demonstration as Recorded;
use crate::dynamics::{Data, Model};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::Arc;

/// Length factors outside this range are refused: the target or the manifest is wrong, not
/// the tape measure.
pub const PLAUSIBLE_SCALE: (f64, f64) = (0.8, 1.25);

/// How each subject's arm model is fitted to its recordings before the DOCs are built (module
/// documentation).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Calibration {
    /// The model as the manifest (or URDF) gives it.
    #[default]
    Off,
    /// The human-arm model scaled by the least-squares length factor of the recorded end
    /// postures against the targets.
    EndPosture,
}

impl Calibration {
    /// `off` or `end_posture`.
    pub fn name(self) -> &'static str {
        match self {
            Calibration::Off => "off",
            Calibration::EndPosture => "end_posture",
        }
    }
}

impl std::str::FromStr for Calibration {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "off" => Ok(Calibration::Off),
            "end_posture" | "end-posture" => Ok(Calibration::EndPosture),
            other => Err(format!(
                "unknown calibration '{other}' (known: end_posture, off)"
            )),
        }
    }
}

/// The least-squares length factor k of `model` for `demos` (module documentation): the task
/// frame at each recording's last sample against its target, on the task's axes, about the
/// root joint's origin. An error names the subject when a recording does not fit the model, a
/// target is missing, the model has no single root joint, or k is outside
/// [`PLAUSIBLE_SCALE`].
pub fn end_posture_scale(
    model: &Model,
    demos: &[&Recorded],
    task: &StudyTask,
) -> Result<f64, String> {
    let Some(subject) = demos.first().map(|d| d.subject.as_str()) else {
        return Err("calibrating an arm: no recordings to calibrate it from".into());
    };
    let fail = |reason: String| Err(format!("calibrating subject {subject}'s arm: {reason}"));
    let roots: Vec<usize> = (0..model.joints.len())
        .filter(|&j| model.joints[j].parent.is_none())
        .collect();
    let [root] = roots[..] else {
        return fail(format!(
            "the model has {} root joints; a uniform scale needs one",
            roots.len()
        ));
    };
    let s = model.joints[root].placement.translation;
    let frame = match model.frame_id(&task.frame) {
        Ok(f) => f,
        Err(e) => return fail(e.to_string()),
    };
    let mut data = Data::new(model);
    let (mut num, mut den) = (0.0, 0.0);
    for d in demos {
        let Some(q) = d.q.last() else {
            return fail(format!("{} has no samples", d.id()));
        };
        if q.len() != model.nq() {
            return fail(format!(
                "{} has {} joint angles, the model {}",
                d.id(),
                q.len(),
                model.nq()
            ));
        }
        let target = match trial_target(d, task) {
            Ok(t) => t,
            Err(e) => return fail(format!("{}: {e}", d.id())),
        };
        model.forward_kinematics(&mut data, q.as_slice());
        let p = model.frame_position(&data, frame);
        for (&axis, t) in task.axes.iter().zip(&target) {
            num += (t - s[axis]) * (p[axis] - s[axis]);
            den += (p[axis] - s[axis]).powi(2);
        }
    }
    if den.is_nan() || den <= 0.0 {
        return fail("the recorded end postures put the task frame on the root joint".into());
    }
    let k = num / den;
    let (lo, hi) = PLAUSIBLE_SCALE;
    if !(k >= lo && k <= hi) {
        return fail(format!(
            "the recorded end postures reach the targets with the arm's lengths ×{k:.3}, outside [{lo}, {hi}]: check the manifest's segment lengths and target (or use --calibration off)"
        ));
    }
    Ok(k)
}

/// Each subject's model (by subject id) and the length factor applied to it.
pub type CalibratedModels = (BTreeMap<String, Arc<Model>>, BTreeMap<String, f64>);

/// The models of a fit (or of an evaluation) under `calibration`: each subject that has
/// demonstrations in `demos` gets its model scaled by [`end_posture_scale`] of them; the other
/// subjects, every subject under [`Calibration::Off`] and every URDF model keep theirs. Returns
/// the models and the factors applied (by subject).
pub fn calibrated_models(
    models: &BTreeMap<String, Arc<Model>>,
    demos: &[&Recorded],
    task: &StudyTask,
    calibration: Calibration,
) -> Result<CalibratedModels, String> {
    let mut out = models.clone();
    let mut scales = BTreeMap::new();
    if calibration == Calibration::Off || !matches!(task.model, StudyModel::HumanArm) {
        return Ok((out, scales));
    }
    let mut by_subject: BTreeMap<&str, Vec<&Recorded>> = BTreeMap::new();
    for d in demos {
        by_subject.entry(d.subject.as_str()).or_default().push(d);
    }
    for (subject, recorded) in by_subject {
        let Some(model) = models.get(subject) else {
            continue;
        };
        let k = end_posture_scale(model, &recorded, task)?;
        let scaled = model
            .scaled(k)
            .map_err(|e| format!("calibrating subject {subject}'s arm: {e}"))?;
        out.insert(subject.to_string(), Arc::new(scaled));
        scales.insert(subject.to_string(), k);
    }
    Ok((out, scales))
}
