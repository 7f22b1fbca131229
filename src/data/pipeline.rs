//! From a recording to a demonstration: joint angles (planar IK for markers), zero-phase
//! low-pass filter, velocities, movement onset/offset, trimming and resampling to the model's
//! time step.
//!
//! Steps, for a recording sampled at `f_s = 1 / h` (`h` the median sampling interval):
//! 1. joint angles `q(t)`: the file's own (`joints`), or [`inverse_kinematics`] of the markers;
//! 2. if `filter_order > 0`: `q` (and a joint file's own `v`) through a Butterworth low-pass of
//!    order `filter_order` and cutoff `cutoff_hz` applied forward-backward
//!    ([`Butterworth::filtfilt`]; the recording needs more than `3(order + 1)` samples);
//! 3. velocities `v(t)`: the joint file's own (filtered) `v1…vn` if present, else
//!    [`central_difference`] of each filtered joint angle;
//! 4. the speed signal — fingertip speed `|J(q) v|` of the subject's planar arm (m/s) or joint
//!    speed `‖v‖₂` (rad/s) — and [`detect_movement`] at `onset_threshold` × its peak;
//! 5. `T_d = round((t_off − t_on) / dt)` (at least 2), knots `t_k = t_on + k·dt`, `k = 0…T_d`,
//!    and `q`, `v` interpolated there ([`Interpolation`]; clamped to the recording's range).
//!
//! With `segment = false` step 4 is skipped: the recording is the movement (onset at its first
//! sample, offset at its last), `T_d = ⌊(t_last − t_first) / dt⌋`, and the first knot keeps
//! the recorded velocity, from which the trial's DOC starts
//! ([`Demonstration::starts_at_rest`]).
//!
//! Defaults ([`PipelineConfig::default`]): `dt = 0.01` s, 4th-order Butterworth with a 6 Hz
//! cutoff (Winter's usual choice for marker data; forward-backward, so −6 dB at 6 Hz and
//! effective order 8), onset/offset at 5 % of the peak fingertip speed, not-a-knot cubic spline
//! resampling.

use super::dataset::{Subject, TrialEntry};
use super::error::{DataError, Location};
use super::filter::Butterworth;
use super::kinematics::{hand_velocity, inverse_kinematics};
use super::samples::Recording;
use super::signal::{central_difference, detect_movement, resample, Interpolation, Movement};
use crate::dynamics::human_arm::{
    human_arm_model, human_arm_urdf, ArmAnthropometrics, HumanArmError,
};
use crate::dynamics::{Data, Model};
use nalgebra::DVector;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Smallest peak fingertip speed (m/s) of a recording with a movement in it; below it the
/// recording is flat (a reach peaks at ~1 m/s).
pub const MIN_PEAK_HAND_SPEED: f64 = 0.01;

/// Smallest peak joint speed (rad/s) of a recording with a movement in it (`onset_speed =
/// "joint"`); below it the recording is flat.
pub const MIN_PEAK_JOINT_SPEED: f64 = 0.01;

/// Which speed defines movement onset and offset.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SpeedSignal {
    /// Fingertip speed `|(ẋ, ż)|` of the subject's planar arm (m/s; see
    /// [`hand_velocity`]). The default: the classic definition of a reach's onset.
    #[default]
    Hand,
    /// Joint-space speed `‖v‖₂ = √(v1² + v2²)` (rad/s).
    Joint,
}

/// Settings of the recording → demonstration pipeline (the manifest's `[pipeline]` table; every
/// key optional). See the module documentation for the steps.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PipelineConfig {
    /// Time step of the demonstrations (s), the optimal-control model's `dt`. Default 0.01.
    pub dt: f64,
    /// Butterworth order of one pass; 0 disables filtering. Default 4.
    pub filter_order: usize,
    /// Cutoff of one pass (Hz, −3 dB; −6 dB after the forward-backward pass). Default 6.
    pub cutoff_hz: f64,
    /// Onset/offset threshold as a fraction of the peak speed, in (0, 1). Default 0.05.
    pub onset_threshold: f64,
    /// The speed the threshold applies to. Default: fingertip speed.
    pub onset_speed: SpeedSignal,
    /// Resampling interpolation. Default: not-a-knot cubic spline.
    pub interpolation: Interpolation,
    /// Find the movement's onset and offset in the recording (default true). false: the
    /// recording is the movement already (as published data often are): onset at the first
    /// sample, offset at the last, no speed threshold; the first knot's velocity is the
    /// recorded one (not zero).
    pub segment: bool,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        PipelineConfig {
            dt: 0.01,
            filter_order: 4,
            cutoff_hz: 6.0,
            onset_threshold: 0.05,
            onset_speed: SpeedSignal::Hand,
            interpolation: Interpolation::Cubic,
            segment: true,
        }
    }
}

impl PipelineConfig {
    /// Checks the settings on their own: `0 < dt ≤ 0.1` s, `filter_order ≤ 12`,
    /// `cutoff_hz > 0` (finite) when filtering, `0 < onset_threshold < 1`. (The cutoff is also
    /// checked against each recording's Nyquist frequency when it is filtered.) Returns
    /// `(field, reason)` on failure.
    pub fn validate(&self) -> Result<(), (String, String)> {
        if !(self.dt.is_finite() && self.dt > 0.0 && self.dt <= 0.1) {
            return Err(("dt".into(), format!("{} s must lie in (0, 0.1] s", self.dt)));
        }
        if self.filter_order > super::filter::MAX_ORDER {
            return Err((
                "filter_order".into(),
                format!(
                    "{} must lie in 0…{} (0 = no filter)",
                    self.filter_order,
                    super::filter::MAX_ORDER
                ),
            ));
        }
        if self.filter_order > 0 && !(self.cutoff_hz.is_finite() && self.cutoff_hz > 0.0) {
            return Err((
                "cutoff_hz".into(),
                format!("{} Hz must be positive", self.cutoff_hz),
            ));
        }
        if !(self.onset_threshold > 0.0 && self.onset_threshold < 1.0) {
            return Err((
                "onset_threshold".into(),
                format!(
                    "{} must lie strictly between 0 and 1 (a fraction of the peak speed)",
                    self.onset_threshold
                ),
            ));
        }
        Ok(())
    }
}

/// One processed movement: the states of the subject's arm at `T_d + 1` knots `dt` apart, from
/// movement onset to offset, with everything needed to build its optimal-control problem.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Demonstration {
    /// Subject id.
    pub subject: String,
    /// Start-posture label (`P1`…`P5` or any).
    pub posture: String,
    /// Trial number.
    pub trial: u32,
    /// The trial file it came from.
    pub file: PathBuf,
    /// Knot spacing (s).
    pub dt: f64,
    /// Joint angles `[q1, …, qn]` (rad) at knots `0…T_d` (the planar arm's `[q1, q2]`: see
    /// [`super::kinematics`] for the convention; a URDF's joints in its order otherwise).
    pub q: Vec<Vec<f64>>,
    /// Joint velocities `[v1, …, vn]` (rad/s) at knots `0…T_d`.
    pub v: Vec<Vec<f64>>,
    /// The subject's arm (sex, body mass, segment lengths), for the URDF / model; `None` for a
    /// subject without anthropometrics (a URDF study's dataset).
    pub arm: Option<ArmAnthropometrics>,
    /// Horizontal shoulder→bar distance (m): the terminal constraint `x_hand(T) = target`.
    pub target: f64,
    /// The trial's own target from the manifest (m; one value per constrained axis), which
    /// replaces `target` when present.
    pub trial_target: Option<Vec<f64>>,
    /// Onset/offset found in the recording (its clock, s); knot `k` is at `onset + k·dt`.
    pub movement: Movement,
    /// Sampling rate of the recording (Hz).
    pub sample_rate_hz: f64,
    /// True when the pipeline found the movement's onset in the recording (`segment = true`):
    /// the DOC starts at rest. False for a recording that is the movement already
    /// (`segment = false`): the DOC starts from the recorded velocity `v[0]`.
    pub starts_at_rest: bool,
}

impl Demonstration {
    /// Number of intervals `T_d` (there are `T_d + 1` knots).
    pub fn t_d(&self) -> usize {
        self.q.len().saturating_sub(1)
    }

    /// Duration `T_d · dt` (s).
    pub fn duration(&self) -> f64 {
        self.t_d() as f64 * self.dt
    }

    /// An identifier `subject/posture/trial`.
    pub fn id(&self) -> String {
        format!("{}/{}/{}", self.subject, self.posture, self.trial)
    }

    /// The fingertip's x (m, forward from the shoulder) at the last knot `T_d`, by the planar
    /// arm's forward kinematics (`L1 sin q1 + L2 sin(q1 + q2)`, `L2 = forearm + hand`): where the
    /// recorded reach ends, to compare with `target`.
    /// NaN unless the demonstration holds the planar arm's two joints and the subject's arm.
    pub fn final_hand_x(&self) -> f64 {
        match (self.q.last().map(|q| q.as_slice()), &self.arm) {
            (Some(&[q1, q2]), Some(arm)) => {
                super::kinematics::hand_position([q1, q2], arm.upper_arm, arm.forearm + arm.hand)[0]
            }
            _ => f64::NAN,
        }
    }

    /// Number of joints n (columns of `q`).
    pub fn n_joints(&self) -> usize {
        self.q.first().map_or(0, |q| q.len())
    }

    /// The state `x_k = (q, v)` at knot `k` (2n entries).
    pub fn state(&self, k: usize) -> Vec<f64> {
        self.q[k].iter().chain(&self.v[k]).copied().collect()
    }

    /// The window of knot `k` in a shared schedule of `n_w` windows, by phase:
    /// `⌊k·n_w / T_d⌋`, clamped to `n_w − 1` (so the terminal knot `k = T_d` falls in the last
    /// window). `n_w ≥ 1`.
    pub fn window(&self, k: usize, n_w: usize) -> usize {
        let t_d = self.t_d().max(1);
        (k * n_w / t_d).min(n_w.saturating_sub(1))
    }

    /// The subject's URDF from the anthropometric generator; an error without anthropometrics.
    pub fn urdf(&self) -> Result<String, HumanArmError> {
        human_arm_urdf(&self.require_arm()?)
    }

    /// The subject's rigid-body model from the anthropometric generator; an error without
    /// anthropometrics.
    pub fn model(&self) -> Result<Model, HumanArmError> {
        human_arm_model(&self.require_arm()?)
    }

    fn require_arm(&self) -> Result<ArmAnthropometrics, HumanArmError> {
        self.arm.ok_or_else(|| HumanArmError::Missing {
            subject: self.subject.clone(),
        })
    }

    /// The states `x_k = (q, v)` for `k = 0…T_d` as vectors, the form IRL
    /// demonstrations hold (`moirl::irl::Demonstration { id: d.id(), states: d.states() }`).
    pub fn states(&self) -> Vec<DVector<f64>> {
        (0..self.q.len())
            .map(|k| DVector::from_vec(self.state(k)))
            .collect()
    }

    /// Joint torques by inverse dynamics on `model` (normally [`Demonstration::model`]),
    /// consistent with the semi-implicit Euler integrator: `a_k = (v_{k+1} − v_k)/dt`,
    /// `τ_k = RNEA(q_k, v_k, a_k)` (N·m) for `k = 0…T_d − 1`. The model must have the
    /// demonstration's joints.
    pub fn torques(&self, model: &Model) -> Vec<DVector<f64>> {
        let mut data = Data::new(model);
        (0..self.t_d())
            .map(|k| {
                let a: Vec<f64> = self.v[k + 1]
                    .iter()
                    .zip(&self.v[k])
                    .map(|(b, a)| (b - a) / self.dt)
                    .collect();
                model.rnea(&mut data, &self.q[k], &self.v[k], &a).clone()
            })
            .collect()
    }
}

/// `f` applied to each column of `rows` (one row per sample, the same length each): the
/// per-joint signal operations (filter, difference, resampling) on n-joint samples. The result
/// has as many rows as `f` returns samples.
fn by_column(rows: &[Vec<f64>], f: impl Fn(&[f64]) -> Vec<f64>) -> Vec<Vec<f64>> {
    let n = rows.first().map_or(0, |r| r.len());
    let columns: Vec<Vec<f64>> = (0..n)
        .map(|j| f(&rows.iter().map(|r| r[j]).collect::<Vec<_>>()))
        .collect();
    let len = columns.first().map_or(rows.len(), |c| c.len());
    (0..len)
        .map(|i| columns.iter().map(|c| c[i]).collect())
        .collect()
}

/// The movement of a recording that is the movement already (`segment = false`): onset at the
/// first sample, offset at the last, the peak where the speed is largest.
fn whole_recording(t: &[f64], speed: &[f64], peak: f64) -> Movement {
    let k = speed
        .iter()
        .position(|&s| s == peak)
        .unwrap_or(0)
        .min(t.len().saturating_sub(1));
    Movement {
        onset: t.first().copied().unwrap_or(0.0),
        offset: t.last().copied().unwrap_or(0.0),
        peak_time: t.get(k).copied().unwrap_or(0.0),
        peak_speed: peak,
        threshold: 0.0,
    }
}

/// Runs the pipeline (module documentation) on one recording of `subject`, described by
/// `trial`; `file` names the trial file in errors. `config` must be valid
/// ([`PipelineConfig::validate`]).
pub fn process_recording(
    recording: &Recording,
    subject: &Subject,
    trial: &TrialEntry,
    file: &str,
    config: &PipelineConfig,
) -> Result<Demonstration, DataError> {
    let t = recording.time();
    let n = t.len();
    let h = recording.sample_interval();
    let fs = 1.0 / h;
    let (q_raw, v_raw) = match recording {
        Recording::Joints(j) => (j.q.clone(), j.v.clone()),
        Recording::Markers(m) => (
            inverse_kinematics(m).iter().map(|q| q.to_vec()).collect(),
            None,
        ),
    };
    let nq = q_raw.first().map_or(0, |q| q.len());
    let (q, v_given) = if config.filter_order > 0 {
        let filter =
            Butterworth::lowpass(config.filter_order, config.cutoff_hz, fs).map_err(|e| {
                DataError::invalid(
                    file,
                    Location::File,
                    "pipeline.cutoff_hz",
                    format!("at this file's sampling rate {fs} Hz: {e}"),
                )
            })?;
        if n <= filter.padlen() {
            return Err(DataError::invalid(
                file,
                Location::File,
                "time",
                format!(
                    "{n} samples: the order-{} forward-backward filter needs more than {}",
                    config.filter_order,
                    filter.padlen()
                ),
            ));
        }
        (
            by_column(&q_raw, |x| filter.filtfilt(x)),
            v_raw.map(|v| by_column(&v, |x| filter.filtfilt(x))),
        )
    } else {
        (q_raw, v_raw)
    };
    let v = v_given.unwrap_or_else(|| by_column(&q, |x| central_difference(t, x)));
    let lengths = subject.lengths();
    if config.segment && config.onset_speed == SpeedSignal::Hand && nq == 2 && lengths.is_none() {
        return Err(DataError::invalid(
            file,
            Location::File,
            "pipeline.onset_speed",
            format!(
                "'hand' speed needs the planar arm's segment lengths, and subject '{}' has none in the manifest: set onset_speed = \"joint\" (or segment = false) in the manifest's [pipeline]",
                subject.id
            ),
        ));
    }
    if config.segment && config.onset_speed == SpeedSignal::Hand && nq != 2 {
        return Err(DataError::invalid(
            file,
            Location::File,
            "pipeline.onset_speed",
            format!(
                "'hand' speed is the planar arm's (2 joints); this recording has {nq}: set onset_speed = \"joint\" (or segment = false) in the manifest's [pipeline]"
            ),
        ));
    }
    let speed: Vec<f64> = match (config.onset_speed, lengths) {
        (SpeedSignal::Hand, Some(lengths)) if nq == 2 => q
            .iter()
            .zip(&v)
            .map(|(q, v)| {
                let [x, z] =
                    hand_velocity([q[0], q[1]], [v[0], v[1]], lengths.upper_arm, lengths.l2());
                x.hypot(z)
            })
            .collect(),
        _ => v
            .iter()
            .map(|v| v.iter().map(|x| x * x).sum::<f64>().sqrt())
            .collect(),
    };
    let peak = speed
        .iter()
        .copied()
        .filter(|s| s.is_finite())
        .fold(0.0, f64::max);
    let (floor, unit, signal) = match config.onset_speed {
        SpeedSignal::Hand => (MIN_PEAK_HAND_SPEED, "m/s", "hand speed"),
        SpeedSignal::Joint => (MIN_PEAK_JOINT_SPEED, "rad/s", "joint speed"),
    };
    if config.segment && peak < floor {
        return Err(DataError::invalid(
            file,
            Location::File,
            signal,
            format!(
                "no movement: the {signal} peaks at {peak:.3e} {unit} (a reach reaches more than \
                 {floor} {unit}): the recording is flat (the arm does not move)"
            ),
        ));
    }
    let movement = if config.segment {
        detect_movement(t, &speed, config.onset_threshold).map_err(|e| {
            let signal = match config.onset_speed {
                SpeedSignal::Hand => "hand speed",
                SpeedSignal::Joint => "joint speed",
            };
            DataError::invalid(file, Location::File, signal, e.to_string())
        })?
    } else {
        whole_recording(t, &speed, peak)
    };
    // without segmentation the knots must stay inside the recording: the last one at or
    // before its last sample (to rounding)
    let t_d = if config.segment {
        (movement.duration() / config.dt).round() as usize
    } else {
        (movement.duration() / config.dt + 1e-6).floor() as usize
    };
    if t_d < 2 {
        return Err(DataError::invalid(
            file,
            Location::File,
            "time",
            format!(
                "the movement lasts {} s (onset {} s, offset {} s): fewer than 2 knots of {} s",
                movement.duration(),
                movement.onset,
                movement.offset,
                config.dt
            ),
        ));
    }
    let times: Vec<f64> = (0..=t_d)
        .map(|k| movement.onset + k as f64 * config.dt)
        .collect();
    Ok(Demonstration {
        subject: trial.subject.clone(),
        posture: trial.posture.clone(),
        trial: trial.trial,
        file: PathBuf::from(file),
        dt: config.dt,
        q: by_column(&q, |x| resample(t, x, &times, config.interpolation)),
        v: by_column(&v, |x| resample(t, x, &times, config.interpolation)),
        arm: subject.arm,
        target: subject.target,
        trial_target: trial.target.as_ref().map(|t| t.to_vec()),
        movement,
        sample_rate_hz: fs,
        starts_at_rest: config.segment,
    })
}
