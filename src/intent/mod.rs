//! Intent inference: where a reach is going, and how it will end, from its first part.
//!
//! Given the first K samples `(q_k, v_k)`, k = 0…K−1, of a movement (knot 0 is its onset, the
//! arm at rest in the start posture, samples `dt` apart) the methods here estimate the task's
//! target (the terminal coordinate of the DOC's [`crate::ocp::TerminalConstraint`], m), the
//! duration (the horizon T in knots, end time `T·dt` s after the onset) and the completion of the
//! movement (q, v at knots K…T):
//! - [`doc`]: the optimal reach of a (learned) cost that best explains the observed part:
//!   Gauss–Newton over the target with the exact target sensitivities of
//!   [`crate::ocp::sensitivity`], a 1-D search over T, optionally the MAP estimate under a
//!   Gaussian prior over target and duration ([`doc::IntentPrior`], e.g. from the subject's
//!   training reaches); a posterior over candidate targets; the streaming estimator
//!   [`doc::StreamingEstimator`].
//! - [`min_jerk`]: the minimum-jerk hand path of Flash & Hogan (1985) fitted to the observed
//!   hand positions (baseline).
//! - [`promp`]: a joint-space Probabilistic Movement Primitive (Paraschos et al. 2013) with
//!   phase estimation, conditioned on the observed part (baseline; as used for intention
//!   prediction by Dermy et al. 2017).
//!
//! None of them reads the true target or duration: the caller passes only the observed samples.
//!
//! Arrows: `intent` → [`crate::ocp`] → [`crate::cost`] → [`crate::dynamics`].

pub mod doc;
pub mod min_jerk;
pub mod promp;

use crate::dynamics::{Data, Model};
use nalgebra::DVector;
use serde::{Deserialize, Serialize};

/// Errors of intent inference: bad input, never a panic or a NaN.
#[derive(Debug, thiserror::Error)]
pub enum IntentError {
    /// The observed fraction is not in (0, 1).
    #[error("observed fraction {fraction} is not in (0, 1)")]
    Fraction {
        /// The fraction given.
        fraction: f64,
    },
    /// Too few samples to fit.
    #[error("the observed part has {samples} sample(s); at least {needed} are needed (the onset and {} more)", needed - 1)]
    TooShort {
        /// Samples given.
        samples: usize,
        /// Samples needed.
        needed: usize,
    },
    /// Inconsistent observation (lengths, dimensions, non-finite values).
    #[error("observation: {reason}")]
    Observation {
        /// What is wrong.
        reason: String,
    },
    /// The target search range is empty, not finite or outside the model's reach.
    #[error("target search range: {reason}")]
    TargetRange {
        /// What is wrong.
        reason: String,
    },
    /// The duration search range is empty.
    #[error("duration search range: {reason}")]
    HorizonRange {
        /// What is wrong.
        reason: String,
    },
    /// No candidate (target, T) gave a converged DOC solution.
    #[error("no fit: {reason}")]
    NoFit {
        /// What happened.
        reason: String,
    },
    /// Training demonstrations unusable (ProMP).
    #[error("training demonstrations: {reason}")]
    Training {
        /// What is wrong.
        reason: String,
    },
}

/// The observed first part of a movement: joint angles `q[k]` (rad) and velocities `v[k]`
/// (rad/s) at knots k = 0…K−1, `dt` seconds apart; knot 0 is the onset (start posture).
#[derive(Clone, Debug, PartialEq)]
pub struct Observation {
    /// Knot spacing (s).
    pub dt: f64,
    /// Joint angles per knot (nv each).
    pub q: Vec<Vec<f64>>,
    /// Joint velocities per knot (nv each).
    pub v: Vec<Vec<f64>>,
}

impl Observation {
    /// Number of samples K.
    pub fn len(&self) -> usize {
        self.q.len()
    }

    /// True without samples.
    pub fn is_empty(&self) -> bool {
        self.q.is_empty()
    }

    /// Checks dimensions (nv per sample, as many v as q), finiteness, `dt > 0` and at least
    /// `needed` samples.
    pub fn check(&self, nv: usize, needed: usize) -> Result<(), IntentError> {
        let bad = |reason: String| IntentError::Observation { reason };
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(bad(format!("dt = {} is not a positive time step", self.dt)));
        }
        if self.q.len() != self.v.len() {
            return Err(bad(format!(
                "{} joint-angle samples but {} velocity samples",
                self.q.len(),
                self.v.len()
            )));
        }
        for (k, (q, v)) in self.q.iter().zip(&self.v).enumerate() {
            if q.len() != nv || v.len() != nv {
                return Err(bad(format!(
                    "sample {k} has {} angles and {} velocities, the model has {nv} joints",
                    q.len(),
                    v.len()
                )));
            }
            if q.iter().chain(v).any(|x| !x.is_finite()) {
                return Err(bad(format!("sample {k} is not finite")));
            }
        }
        if self.len() < needed {
            return Err(IntentError::TooShort {
                samples: self.len(),
                needed,
            });
        }
        Ok(())
    }

    /// The first K samples of a recording of `n_knots` knots observed up to `fraction` of its
    /// duration: `K = ⌊fraction·T_d⌋ + 1` with `T_d = n_knots − 1`.
    pub fn samples_at_fraction(fraction: f64, n_knots: usize) -> Result<usize, IntentError> {
        if !(fraction.is_finite() && fraction > 0.0 && fraction < 1.0) {
            return Err(IntentError::Fraction { fraction });
        }
        let t_d = n_knots.saturating_sub(1);
        Ok(((fraction * t_d as f64).floor() as usize + 1).min(n_knots))
    }

    /// The first `k` samples.
    pub fn prefix(&self, k: usize) -> Observation {
        Observation {
            dt: self.dt,
            q: self.q[..k.min(self.len())].to_vec(),
            v: self.v[..k.min(self.len())].to_vec(),
        }
    }
}

/// An estimate of a movement's goal and completion, common to every method.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Prediction {
    /// Estimated target coordinate (m).
    pub target: f64,
    /// Its standard deviation (m); NaN where the method gives none.
    pub target_sigma: f64,
    /// Estimated horizon T (knots): the movement ends at knot T.
    pub horizon: usize,
    /// Estimated end time `T·dt` (s after the onset).
    pub end_time_s: f64,
    /// Predicted joint angles at knots 0…T (rad).
    pub q: Vec<Vec<f64>>,
    /// Predicted joint velocities at knots 0…T (rad/s).
    pub v: Vec<Vec<f64>>,
}

/// World coordinate `axis` of `frame`'s origin at posture `q` (m), by forward kinematics.
pub fn frame_coordinate(model: &Model, frame: usize, axis: usize, q: &[f64]) -> f64 {
    frame_point(model, frame, q)[axis]
}

/// World position of `frame`'s origin at posture `q` (m).
pub fn frame_point(model: &Model, frame: usize, q: &[f64]) -> [f64; 3] {
    let mut data = Data::<f64>::new(model);
    model.forward_kinematics(&mut data, q);
    let p = model.frame_position(&data, frame);
    [p[0], p[1], p[2]]
}

/// Range `[min, max]` (m) of world coordinate `axis` of `frame` over the joint limits, sampled on
/// a grid of at most ≈ 4000 postures (41 per joint for two joints); infinite limits are taken as
/// ±π. An estimate of the model's reach along the axis, to refuse target ranges out of it.
pub fn reach_along(model: &Model, frame: usize, axis: usize) -> (f64, f64) {
    let nv = model.nv();
    let (lo, hi) = (model.lower_position_limit(), model.upper_position_limit());
    let per = ((4000f64).powf(1.0 / nv.max(1) as f64).floor() as usize).max(2);
    let clamp = |x: f64, d: f64| if x.is_finite() { x } else { d };
    let mut data = Data::<f64>::new(model);
    let mut q = vec![0.0; nv];
    let mut index = vec![0usize; nv];
    let (mut min, mut max) = (f64::INFINITY, f64::NEG_INFINITY);
    loop {
        for j in 0..nv {
            let (a, b) = (
                clamp(lo[j], -std::f64::consts::PI),
                clamp(hi[j], std::f64::consts::PI),
            );
            q[j] = a + (b - a) * index[j] as f64 / (per - 1) as f64;
        }
        model.forward_kinematics(&mut data, &q);
        let p = model.frame_position(&data, frame)[axis];
        min = min.min(p);
        max = max.max(p);
        let mut j = 0;
        while j < nv {
            index[j] += 1;
            if index[j] < per {
                break;
            }
            index[j] = 0;
            j += 1;
        }
        if j == nv {
            break;
        }
    }
    (min, max)
}

/// Linear resampling of a sequence of vectors to `n` entries over normalised time (the first
/// and last entries are kept).
pub fn resample(seq: &[DVector<f64>], n: usize) -> Vec<DVector<f64>> {
    if seq.len() == n || seq.len() < 2 {
        return (0..n).map(|i| seq[i.min(seq.len() - 1)].clone()).collect();
    }
    (0..n)
        .map(|i| {
            let s = if n > 1 {
                i as f64 * (seq.len() - 1) as f64 / (n - 1) as f64
            } else {
                0.0
            };
            let a = (s.floor() as usize).min(seq.len() - 2);
            let w = s - a as f64;
            &seq[a] * (1.0 - w) + &seq[a + 1] * w
        })
        .collect()
}

/// Root-mean-square difference (deg) of the joint angles of a prediction from a recording over
/// knots `from…max(T̂, T_d)`, both sequences held at their last posture beyond their end (the
/// arm rests once a reach is over); all joints pooled. NaN when the range is empty.
pub fn remainder_rmse_deg(predicted: &[Vec<f64>], recorded: &[Vec<f64>], from: usize) -> f64 {
    let n = predicted.len().max(recorded.len());
    if predicted.is_empty() || recorded.is_empty() || from >= n {
        return f64::NAN;
    }
    let (mut sum, mut count) = (0.0, 0usize);
    for k in from..n {
        let p = &predicted[k.min(predicted.len() - 1)];
        let r = &recorded[k.min(recorded.len() - 1)];
        for (a, b) in p.iter().zip(r) {
            sum += (a - b).powi(2);
            count += 1;
        }
    }
    (sum / count as f64).sqrt().to_degrees()
}
