//! Recorded samples as they come from a trial file, before any processing: joint angles or
//! marker positions against time, in SI units (s, rad, rad/s, m), with the world frame of the
//! study (x forward, y lateral, z up).
//!
//! The readers check every sample while parsing (see [`check_time`] and the plausibility limits
//! below), so a [`Recording`] returned by a reader is complete and plausible.

use super::error::{DataError, Location};
use super::signal::median;
use crate::dynamics::human_arm::SEGMENT_LENGTH_RANGE;
use serde::{Deserialize, Serialize};

/// Fewest samples a trial file may hold.
pub const MIN_SAMPLES: usize = 4;

/// Largest plausible sampling interval (s): motion capture below 10 Hz cannot resolve a reach
/// of under a second. A larger median interval is reported with a hint that time may be in
/// milliseconds.
pub const MAX_SAMPLE_INTERVAL: f64 = 0.1;

/// A sampling interval longer than `GAP_FACTOR ×` the median interval is a gap (missing
/// samples); one shorter than `median / GAP_FACTOR` is irregular sampling. Both are errors.
pub const GAP_FACTOR: f64 = 1.5;

/// Largest plausible marker coordinate magnitude (m). Laboratories are a few metres across, so
/// a coordinate beyond 10 m means the file is in millimetres (or corrupt).
pub const MAX_COORDINATE: f64 = 10.0;

/// Largest plausible joint-angle magnitude (rad): `2π`. A larger angle means degrees.
pub const MAX_JOINT_ANGLE: f64 = std::f64::consts::TAU;

/// Largest plausible joint speed (rad/s). Human reaching stays below ~10 rad/s; a larger value
/// means deg/s.
pub const MAX_JOINT_SPEED: f64 = 30.0;

/// The four anatomical markers of the planar arm.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Marker {
    /// Shoulder joint centre (acromion marker): the origin of the arm model.
    Shoulder,
    /// Elbow joint centre (lateral epicondyle marker).
    Elbow,
    /// Wrist joint centre (styloid markers' midpoint); the model's `wrist` frame.
    Wrist,
    /// Tip of the 3rd finger; the model's `hand` frame. Optional.
    Finger,
}

impl Marker {
    /// The markers every marker recording must have, in order.
    pub const REQUIRED: [Marker; 3] = [Marker::Shoulder, Marker::Elbow, Marker::Wrist];
    /// All four markers, in order.
    pub const ALL: [Marker; 4] = [
        Marker::Shoulder,
        Marker::Elbow,
        Marker::Wrist,
        Marker::Finger,
    ];

    /// The marker's name, also the prefix of its CSV columns (`shoulder` → `shoulder_x` …).
    pub fn name(self) -> &'static str {
        match self {
            Marker::Shoulder => "shoulder",
            Marker::Elbow => "elbow",
            Marker::Wrist => "wrist",
            Marker::Finger => "finger",
        }
    }
}

/// Joint angles against time, as in a joint CSV file (`time,q1…qn[,v1…vn]`).
///
/// `time[i]` (s) strictly increasing and uniformly sampled; `q[i] = [q1, q2]` (rad): shoulder
/// flexion (0 with the upper arm hanging along −z, positive towards +x) and elbow flexion
/// relative to the upper arm (same sign rule); `v[i] = [v1, v2]` (rad/s) when the file has
/// velocities.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointSamples {
    /// Sample times (s).
    pub time: Vec<f64>,
    /// Joint angles `[q1, …, qn]` (rad), one row per sample (n = 2 for the planar arm; the
    /// model's joints for a URDF study).
    pub q: Vec<Vec<f64>>,
    /// Joint velocities `[v1, …, vn]` (rad/s), one row per sample, when recorded.
    pub v: Option<Vec<Vec<f64>>>,
}

impl JointSamples {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.time.len()
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.time.is_empty()
    }
}

/// Marker positions against time, in metres in the study's world frame (x forward, y lateral,
/// z up), as in a marker CSV file (C3D and TRC files are converted to this on reading).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MarkerSamples {
    /// Sample times (s).
    pub time: Vec<f64>,
    /// Shoulder marker `[x, y, z]` (m), one per sample.
    pub shoulder: Vec<[f64; 3]>,
    /// Elbow marker (m).
    pub elbow: Vec<[f64; 3]>,
    /// Wrist marker (m).
    pub wrist: Vec<[f64; 3]>,
    /// Fingertip marker (m), when recorded.
    pub finger: Option<Vec<[f64; 3]>>,
}

impl MarkerSamples {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.time.len()
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.time.is_empty()
    }

    /// The positions of one marker (`None` for an absent finger marker).
    pub fn marker(&self, m: Marker) -> Option<&[[f64; 3]]> {
        match m {
            Marker::Shoulder => Some(&self.shoulder),
            Marker::Elbow => Some(&self.elbow),
            Marker::Wrist => Some(&self.wrist),
            Marker::Finger => self.finger.as_deref(),
        }
    }

    /// Median 3-D distances over all samples: shoulder–elbow (upper arm), elbow–wrist
    /// (forearm) and, with a finger marker, wrist–finger (hand), in m.
    pub fn median_segment_lengths(&self) -> (f64, f64, Option<f64>) {
        let d = |a: &[[f64; 3]], b: &[[f64; 3]]| -> f64 {
            median(&a.iter().zip(b).map(|(p, q)| dist(p, q)).collect::<Vec<_>>())
        };
        (
            d(&self.shoulder, &self.elbow),
            d(&self.elbow, &self.wrist),
            self.finger.as_ref().map(|f| d(&self.wrist, f)),
        )
    }

    /// Checks that every marker has one position per time sample (a message on failure).
    pub(crate) fn check_lengths(&self) -> Result<(), String> {
        let n = self.time.len();
        for m in Marker::ALL {
            if let Some(p) = self.marker(m) {
                if p.len() != n {
                    return Err(format!(
                        "marker '{}' has {} samples, time has {n}",
                        m.name(),
                        p.len()
                    ));
                }
            }
        }
        Ok(())
    }
}

/// Euclidean distance (m).
pub(crate) fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// The samples of one trial file: joint angles (`kind = joints`) or marker positions
/// (`markers`, `c3d`, `trc`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Recording {
    /// Joint angles (and maybe velocities).
    Joints(JointSamples),
    /// Marker positions.
    Markers(MarkerSamples),
}

impl Recording {
    /// Sample times (s).
    pub fn time(&self) -> &[f64] {
        match self {
            Recording::Joints(j) => &j.time,
            Recording::Markers(m) => &m.time,
        }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.time().len()
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.time().is_empty()
    }

    /// Median sampling interval (s); `NaN` with fewer than two samples.
    pub fn sample_interval(&self) -> f64 {
        let t = self.time();
        median(&t.windows(2).map(|w| w[1] - w[0]).collect::<Vec<_>>())
    }
}

/// Checks a time column and returns its median sampling interval `h` (s).
///
/// `time` must hold at least [`MIN_SAMPLES`] finite values, strictly increasing; `h` must not
/// exceed [`MAX_SAMPLE_INTERVAL`] (else time is probably in milliseconds); every interval must
/// lie in `[h / GAP_FACTOR, GAP_FACTOR·h]` (a longer one is a gap of missing samples).
/// `locations[i]` is where sample `i` lies in `file`; `field` names the time column.
pub fn check_time(
    time: &[f64],
    locations: &[Location],
    file: &str,
    field: &str,
) -> Result<f64, DataError> {
    let loc = |i: usize| locations.get(i).copied().unwrap_or(Location::File);
    if time.len() < MIN_SAMPLES {
        return Err(DataError::invalid(
            file,
            Location::File,
            field,
            format!(
                "{} samples: a trial needs at least {MIN_SAMPLES}",
                time.len()
            ),
        ));
    }
    for (i, t) in time.iter().enumerate() {
        if !t.is_finite() {
            return Err(DataError::invalid(
                file,
                loc(i),
                field,
                format!("{t} is not a finite number"),
            ));
        }
    }
    for i in 1..time.len() {
        if time[i] <= time[i - 1] {
            return Err(DataError::invalid(
                file,
                loc(i),
                field,
                format!(
                    "time {} s is not after the previous sample's {} s (time must increase strictly)",
                    time[i],
                    time[i - 1]
                ),
            ));
        }
    }
    let intervals: Vec<f64> = time.windows(2).map(|w| w[1] - w[0]).collect();
    let h = median(&intervals);
    if h > MAX_SAMPLE_INTERVAL {
        return Err(DataError::invalid(
            file,
            Location::File,
            field,
            format!(
                "median sampling interval {h} s ({:.3} Hz) is implausible for motion capture: \
                 time must be in seconds (is it in milliseconds?)",
                1.0 / h
            ),
        ));
    }
    for (i, d) in intervals.iter().enumerate() {
        if *d > GAP_FACTOR * h {
            return Err(DataError::invalid(
                file,
                loc(i + 1),
                field,
                format!(
                    "gap: {d} s since the previous sample, {:.2} × the sampling interval {h} s \
                     (missing samples)",
                    d / h
                ),
            ));
        }
        if *d < h / GAP_FACTOR {
            return Err(DataError::invalid(
                file,
                loc(i + 1),
                field,
                format!(
                    "irregular sampling: {d} s since the previous sample, the sampling interval \
                     is {h} s"
                ),
            ));
        }
    }
    Ok(h)
}

/// Checks joint angles and velocities: `|q| ≤` [`MAX_JOINT_ANGLE`] (else degrees) and
/// `|v| ≤` [`MAX_JOINT_SPEED`] (else deg/s). `locations[i]` is where sample `i` lies.
pub fn check_joint_values(
    samples: &JointSamples,
    locations: &[Location],
    file: &str,
) -> Result<(), DataError> {
    let loc = |i: usize| locations.get(i).copied().unwrap_or(Location::File);
    for (i, q) in samples.q.iter().enumerate() {
        for (j, x) in q.iter().enumerate() {
            if x.abs() > MAX_JOINT_ANGLE {
                return Err(DataError::invalid(
                    file,
                    loc(i),
                    format!("q{}", j + 1),
                    format!(
                        "{x} rad exceeds 2π: angles must be in radians (is it in degrees? \
                         {x}° = {} rad)",
                        x.to_radians()
                    ),
                ));
            }
        }
    }
    if let Some(v) = &samples.v {
        for (i, v) in v.iter().enumerate() {
            for (j, x) in v.iter().enumerate() {
                if x.abs() > MAX_JOINT_SPEED {
                    return Err(DataError::invalid(
                        file,
                        loc(i),
                        format!("v{}", j + 1),
                        format!(
                            "{x} rad/s exceeds {MAX_JOINT_SPEED} rad/s: velocities must be in \
                             rad/s (is it in deg/s?)"
                        ),
                    ));
                }
            }
        }
    }
    Ok(())
}

/// Checks marker positions (m): every coordinate `|c| ≤` [`MAX_COORDINATE`], and the median
/// shoulder–elbow, elbow–wrist and wrist–finger distances within the plausible segment length
/// range `SEGMENT_LENGTH_RANGE` (0.05–0.8 m) of the arm generator. Values that fit once divided
/// by 1000 are reported as millimetres. `locations[i]` is where sample `i` lies; `columns(m, axis)`
/// names the field of marker `m`'s coordinate `axis` (0, 1, 2) in the file.
pub fn check_marker_values(
    samples: &MarkerSamples,
    locations: &[Location],
    file: &str,
    columns: &dyn Fn(Marker, usize) -> String,
) -> Result<(), DataError> {
    let loc = |i: usize| locations.get(i).copied().unwrap_or(Location::File);
    for m in Marker::ALL {
        let Some(p) = samples.marker(m) else { continue };
        for (i, p) in p.iter().enumerate() {
            for (a, c) in p.iter().enumerate() {
                if !c.is_finite() {
                    return Err(DataError::invalid(
                        file,
                        loc(i),
                        columns(m, a),
                        format!("{c} is not a finite number (missing marker sample)"),
                    ));
                }
                if c.abs() > MAX_COORDINATE {
                    return Err(DataError::invalid(
                        file,
                        loc(i),
                        columns(m, a),
                        format!(
                            "coordinate {c} m is more than {MAX_COORDINATE} m from the origin: \
                             positions must be in metres (is the file in millimetres?)"
                        ),
                    ));
                }
            }
        }
    }
    let (upper, fore, hand) = samples.median_segment_lengths();
    let (lo, hi) = SEGMENT_LENGTH_RANGE;
    let segments = [
        ("shoulder-elbow distance", Some(upper)),
        ("elbow-wrist distance", Some(fore)),
        ("wrist-finger distance", hand),
    ];
    for (name, d) in segments {
        let Some(d) = d else { continue };
        if !(lo..=hi).contains(&d) {
            let hint = if d > hi && (lo..=hi).contains(&(d / 1000.0)) {
                " (it looks like millimetres: positions must be in metres)"
            } else if d > hi && (lo..=hi).contains(&(d / 100.0)) {
                " (it looks like centimetres: positions must be in metres)"
            } else if d < lo {
                " (are two markers swapped or labelled wrongly?)"
            } else {
                ""
            };
            return Err(DataError::invalid(
                file,
                Location::File,
                name,
                format!(
                    "median {d} m is outside the plausible segment length range {lo}–{hi} m{hint}"
                ),
            ));
        }
    }
    Ok(())
}
