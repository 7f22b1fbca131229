//! Helpers shared by the `data_*` integration tests: scratch folders, a subject, and a
//! synthetic minimum-jerk reach.
#![allow(dead_code)]

use moirl::data::kinematics::{markers_from_joints, SegmentLengths};
use moirl::data::{JointSamples, MarkerSamples};
use std::path::PathBuf;

/// A fresh, empty scratch folder for one test.
pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("moirl-data-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The segment lengths of the test subject (m).
pub const LENGTHS: SegmentLengths = SegmentLengths {
    upper_arm: 0.31,
    forearm: 0.27,
    hand: 0.19,
};

/// Minimum-jerk profile `s(τ) = 10τ³ − 15τ⁴ + 6τ⁵` and its derivative `ds/dτ`, τ clamped to [0, 1].
pub fn min_jerk(tau: f64) -> (f64, f64) {
    let t = tau.clamp(0.0, 1.0);
    (
        10.0 * t.powi(3) - 15.0 * t.powi(4) + 6.0 * t.powi(5),
        30.0 * t * t - 60.0 * t.powi(3) + 30.0 * t.powi(4),
    )
}

/// A minimum-jerk reach from `q0` to `qf` (rad) lasting `duration` s, starting at `start` s,
/// sampled at `rate` Hz over `[0, total]` s (rest before and after).
pub struct Reach {
    pub q0: [f64; 2],
    pub qf: [f64; 2],
    pub start: f64,
    pub duration: f64,
}

impl Reach {
    pub fn standard() -> Self {
        Reach {
            q0: [0.2, 1.6],
            qf: [0.9, 0.7],
            start: 0.3,
            duration: 0.8,
        }
    }

    /// Joint angles and velocities at time `t` (s).
    pub fn at(&self, t: f64) -> ([f64; 2], [f64; 2]) {
        let (s, ds) = min_jerk((t - self.start) / self.duration);
        let mut q = [0.0; 2];
        let mut v = [0.0; 2];
        for j in 0..2 {
            q[j] = self.q0[j] + (self.qf[j] - self.q0[j]) * s;
            v[j] = (self.qf[j] - self.q0[j]) * ds / self.duration;
        }
        (q, v)
    }

    pub fn times(rate: f64, total: f64) -> Vec<f64> {
        let n = (total * rate).round() as usize;
        (0..=n).map(|i| i as f64 / rate).collect()
    }

    pub fn joints(&self, rate: f64, total: f64, with_v: bool) -> JointSamples {
        let time = Self::times(rate, total);
        let (q, v): (Vec<_>, Vec<_>) = time.iter().map(|&t| self.at(t)).unzip();
        JointSamples {
            time,
            q: q.iter().map(|q: &[f64; 2]| q.to_vec()).collect(),
            v: with_v.then(|| v.iter().map(|v: &[f64; 2]| v.to_vec()).collect()),
        }
    }

    pub fn markers(&self, rate: f64, total: f64, shoulder: [f64; 3]) -> MarkerSamples {
        let j = self.joints(rate, total, false);
        let q: Vec<[f64; 2]> = j.q.iter().map(|q| [q[0], q[1]]).collect();
        markers_from_joints(&j.time, &q, &LENGTHS, shoulder)
    }
}

/// The manifest text of one male subject (lengths given) plus `trials` (TOML `[[trials]]`
/// tables).
pub fn manifest_with(subject_extra: &str, trials: &str) -> String {
    format!(
        "[[subjects]]\nid = \"S01\"\nsex = \"male\"\nbody_mass = 72.0\n{subject_extra}\n{trials}"
    )
}
