//! The ground truth beside a simulated dataset (`truth/`): the index of subjects and trials, the
//! noiseless trajectories and their weights, their readers, and the folder's README.

use super::{DriftModel, FailedTrial, SimulationConfig, TrueArm};
use crate::data::error::{DataError, Location};
use crate::dynamics::human_arm::ArmAnthropometrics;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Folder of the ground truth inside a simulated dataset.
pub const TRUTH_DIR: &str = "truth";

/// Folder of the joint-angle copy of the dataset (`--format both`).
pub const JOINTS_DIR: &str = "joints";

/// File of the truth index inside [`TRUTH_DIR`].
pub const TRUTH_INDEX_FILE: &str = "index.json";

/// A subject's ground truth (`truth/index.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TruthSubject {
    /// Subject id.
    pub id: String,
    /// Sex, body mass (kg), segment lengths (m).
    pub arm: ArmAnthropometrics,
    /// Drawn stature (m).
    pub stature: f64,
    /// Drawn body-mass index (kg/m²).
    pub bmi: f64,
    /// Bar distance (m).
    pub target: f64,
    /// Redraws before every posture check passed.
    pub redraws: usize,
    /// The per-feature log-normal factors `a_i`.
    pub weight_factors: Vec<f64>,
    /// The subject's schedule `W_0 · a` (relative to the dataset folder).
    pub weights: String,
    /// The arm that made the subject's reaches, when it differs from the manifest's
    /// ([`SimulationConfig::mismatch`]); absent: the manifest's arm (`arm`) made them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub true_arm: Option<TrueArm>,
}

/// A trial's entry in the truth index.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TruthTrial {
    /// Subject id.
    pub subject: String,
    /// Posture label.
    pub posture: String,
    /// Trial number.
    pub trial: u32,
    /// Marker CSV (relative to the dataset folder), when written.
    pub markers: Option<String>,
    /// Joint CSV (relative to the dataset folder), when written.
    pub joints: Option<String>,
    /// The trial's weight schedule (relative to the dataset folder).
    pub weights: String,
    /// The noiseless trajectory (relative to the dataset folder).
    pub trajectory: String,
    /// Movement duration `T · dt` (s).
    pub duration: f64,
    /// Knots T.
    pub horizon: usize,
    /// The solver whose solution was accepted.
    pub solver: String,
    /// Solver calls made.
    pub solves: usize,
    /// Duration draws made.
    pub duration_draws: usize,
    /// Noise draws rejected because the pipeline found no movement in them (see
    /// [`MAX_NOISE_DRAWS`](super::MAX_NOISE_DRAWS)).
    pub noise_redraws: usize,
}

/// `truth/index.json`: the whole ground truth of a simulated dataset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TruthIndex {
    /// `moirl simulate` and the crate version.
    pub generator: String,
    /// The configuration that made the dataset.
    pub config: SimulationConfig,
    /// Feature names, the columns of every schedule.
    pub features: Vec<String>,
    /// The profile `W_0` file (relative to the dataset folder).
    pub profile: String,
    /// The subjects.
    pub subjects: Vec<TruthSubject>,
    /// The written trials, in manifest order.
    pub trials: Vec<TruthTrial>,
    /// The trials left out.
    pub failed: Vec<FailedTrial>,
}

/// `truth/<subject>/<posture>_<trial>.trajectory.json`: the noiseless solution of a trial.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TruthTrajectory {
    /// Subject id.
    pub subject: String,
    /// Posture label.
    pub posture: String,
    /// Trial number.
    pub trial: u32,
    /// Knot spacing (s).
    pub dt: f64,
    /// Knots T (the trajectory has T + 1 states and T controls).
    pub horizon: usize,
    /// Time of knot 0 on the recordings' clock (s): the true movement onset.
    pub onset: f64,
    /// Start posture (rad).
    pub q0: [f64; 2],
    /// Bar distance (m), the terminal constraint `x_hand(T) = target`.
    pub target: f64,
    /// Recording time of every knot (s), `onset + k·dt`.
    pub time: Vec<f64>,
    /// Joint angles (rad), knots 0…T.
    pub q: Vec<[f64; 2]>,
    /// Joint velocities (rad/s), knots 0…T (`v_0 = v_T = 0`).
    pub v: Vec<[f64; 2]>,
    /// Joint torques (N·m), knots 0…T−1.
    pub u: Vec<[f64; 2]>,
    /// `g(q0)`, the "previous" torque at knot 0 (N·m).
    pub u_init: [f64; 2],
    /// Ground-truth cost `Σ_s w_sᵀ Φ_s`.
    pub cost: f64,
    /// Per-window feature totals `Φ_si = Σ_{k∈s} dt φ_i(k)` (N_w × 7).
    pub feature_totals: Vec<Vec<f64>>,
    /// Each feature's share of the cost.
    pub shares: Vec<f64>,
    /// Fingertip x at knot T (m).
    pub terminal_hand_x: f64,
    /// The solver whose solution was accepted.
    pub solver: String,
    /// Its iterations.
    pub iterations: usize,
}

/// Reads `dir/truth/index.json` of a simulated dataset.
pub fn read_truth_index(dir: &Path) -> Result<TruthIndex, DataError> {
    read_json(&dir.join(TRUTH_DIR).join(TRUTH_INDEX_FILE))
}

/// Reads a truth trajectory file.
pub fn read_truth_trajectory(path: &Path) -> Result<TruthTrajectory, DataError> {
    read_json(path)
}

/// The written trials of a simulated dataset's `truth/index.json`, of either kind (the
/// reaching study's [`TruthIndex`] or a study task's [`task::TaskTruthIndex`](super::task::TaskTruthIndex)).
pub fn read_truth_trials(dir: &Path) -> Result<Vec<TruthTrial>, DataError> {
    #[derive(Deserialize)]
    struct Trials {
        trials: Vec<TruthTrial>,
    }
    read_json::<Trials>(&dir.join(TRUTH_DIR).join(TRUTH_INDEX_FILE)).map(|t| t.trials)
}

/// The per-window feature totals `Φ_si` (N_w × n_f) of a truth trajectory file of either kind
/// ([`TruthTrajectory`], [`task::TaskTrajectory`](super::task::TaskTrajectory)).
pub fn read_feature_totals(path: &Path) -> Result<Vec<Vec<f64>>, DataError> {
    #[derive(Deserialize)]
    struct Totals {
        feature_totals: Vec<Vec<f64>>,
    }
    read_json::<Totals>(path).map(|t| t.feature_totals)
}

pub(super) fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, DataError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| DataError::read(&file, e))?;
    serde_json::from_str(&text)
        .map_err(|e| DataError::invalid(&file, Location::Line(e.line()), "json", e.to_string()))
}

/// The text of `truth/README.md`.
pub(super) fn truth_readme(config: &SimulationConfig, index: &TruthIndex) -> String {
    let postures: Vec<String> = config
        .postures
        .iter()
        .map(|p| format!("{} ({}, {})", p.label, p.q0[0], p.q0[1]))
        .collect();
    let n = &config.noise;
    let redrawn = index.trials.iter().filter(|t| t.noise_redraws > 0).count();
    let lines = [
        "# Ground truth of a simulated Berret-protocol dataset".to_string(),
        String::new(),
        format!(
            "Made by `{}` with seed {}: {} subjects; start postures {} (rad, shoulder and \
             elbow flexion); {} trials per subject and posture. {} trials written, {} left out \
             (`index.json`, `failed`).",
            index.generator,
            config.seed,
            config.subjects,
            postures.join(", "),
            config.trials,
            index.trials.len(),
            index.failed.len()
        ),
        String::new(),
        format!(
            "Each trial is the reaching DOC on the subject's arm (Dumas et al. 2007 inertias): \
             dt = {} s, T = duration / dt knots with the duration drawn uniformly in [{}, {}] s, \
             the features {:?} with the energy's smoothing epsilon = {} W^2 (moirl learn's \
             default is 0.01), start at rest at the posture, fingertip frame `hand` at \
             x = target (m) at knot T and v_T = 0, URDF bounds; cost sum_s w_s . Phi_s over {} \
             windows by phase (window(k) = floor(k N_w / T)).",
            config.dt,
            config.duration_range[0],
            config.duration_range[1],
            index.features,
            config.energy_epsilon,
            config.n_windows
        ),
        String::new(),
        if config.mismatch.is_active() {
            format!(
                "Model mismatch: the arm that made a subject's reaches is \
                 `truth/robots/<subject>.urdf`, not the manifest's. Its segment lengths \
                 (upper arm, forearm, hand) are the manifest's times 1 + {} z, its two bodies' \
                 masses (upper arm, forearm + hand; Dumas on the true lengths and the manifest's \
                 body mass) times 1 + {} z, their radii of gyration times 1 + {} z (inertia = \
                 mass x radius^2), z ~ N(0, 1) truncated at +-{} per factor and subject; the \
                 factors and the true parameters are `index.json`, `subjects[].true_arm`. The bar \
                 is 0.85 x the manifest's arm length (the experimenter's measure).",
                config.mismatch.length_sigma,
                config.mismatch.mass_sigma,
                config.mismatch.gyration_sigma,
                config.anthropometrics.truncation
            )
        } else {
            "No model mismatch: the manifest's arm (Dumas et al. 2007 from its anthropometrics) \
             made the reaches."
                .to_string()
        },
        String::new(),
        "Files (paths relative to the dataset folder):".to_string(),
        "- `truth/index.json`: the configuration; the subjects (sex, body mass, segment lengths, \
         stature, BMI, bar distance, per-feature weight factors); every trial (its files, \
         duration, knots, solver, noise redraws); `failed`: trials no solver could do."
            .to_string(),
        format!(
            "- `truth/profile.json`: the profile W_0 (`{{\"features\": [...], \"windows\": \
             [[...]]}}`, one row per window). `truth/<subject>/weights.json`: W_0 times the \
             subject's per-feature log-normal factors (sigma {}). \
             `truth/<subject>/<posture>_<trial>.weights.json`: the trial's schedule, the \
             subject's times per-weight log-normal factors (sigma {}). All read with \
             `moirl::cost::WeightSchedule::from_file`.",
            config.subject_weight_sigma, config.trial_weight_sigma
        ),
        format!(
            "- `truth/<subject>/<posture>_<trial>.trajectory.json`: the noiseless solution: `q` \
             and `v` at knots 0..T (rad, rad/s), `u` at knots 0..T-1 (N m), the `time` of each \
             knot on the recordings' clock (knot 0 at `onset` = {} s), per-window feature \
             totals, cost shares, solver.",
            config.rest_before
        ),
        String::new(),
        format!(
            "Recordings: {} s at rest before onset and {} s after the end, sampled every {} s. \
             Marker CSV: {} planar-arm markers of the true arm (shoulder at {:?} m) plus \
             N(0, {} mm) on every coordinate. Joint CSV: q plus N(0, {} deg) white noise ({}) \
             plus {} per joint. The recordings go through the same pipeline as real ones \
             (filter, onset/offset detection on the recorded speed, the manifest's \
             `[pipeline]`): the demonstrations start and end where the noisy speed crosses \
             the threshold, not at the true onset (`onset` of each trajectory file). A \
             recording in which the pipeline finds no movement onset or offset is drawn again \
             ({} trials had a redraw).",
            config.rest_before,
            config.rest_after,
            config.dt,
            if n.marker_drift {
                "the joint drift below moves the"
            } else {
                "exact"
            },
            config.shoulder_position,
            n.marker_mm,
            n.joint_white_deg,
            match n.rest_white_deg {
                Some(w) => format!("N(0, {w} deg) during the rests"),
                None => "the same during the rests".to_string(),
            },
            match n.drift {
                DriftModel::Sinusoid => format!(
                    "a drift A sin(2 pi f t + phi), A = {} deg, f ~ U({}, {}) Hz, \
                     phi ~ U(0, 2 pi)",
                    n.joint_drift_deg, n.drift_frequency_hz[0], n.drift_frequency_hz[1]
                ),
                DriftModel::Spline => format!(
                    "a drift: the natural cubic spline through N(0, ({} deg)^2) knots evenly \
                     spaced about every {} s from the movement's first to its last sample, \
                     held constant during the rests",
                    n.joint_drift_deg, n.drift_knot_spacing_s
                ),
            },
            redrawn
        ),
        String::new(),
        format!(
            "Options (`moirl simulate --print-config` prints them all; `--preset realistic` \
             sets the hard ones): energy_epsilon = {}; mismatch.length_sigma = {}, \
             mismatch.mass_sigma = {}, mismatch.gyration_sigma = {}; n_windows = {}; \
             subject_weight_sigma = {}, trial_weight_sigma = {}; rest_before = {}, \
             rest_after = {}; noise.drift = {}, noise.joint_drift_deg = {}, \
             noise.drift_knot_spacing_s = {}, noise.joint_white_deg = {}, \
             noise.rest_white_deg = {}, noise.marker_drift = {}. The realistic preset: \
             mismatch 0.03 / 0.06 / 0.05, epsilon 1e-4, 8 windows, per-trial factors only \
             (sigma 0.15, so `truth/profile.json` is every subject's oracle), 0.3 s rests, \
             white 0.3 deg (0.05 deg at rest) and a spline drift of 1 deg every 0.2 s, in the \
             joints and the markers.",
            config.energy_epsilon,
            config.mismatch.length_sigma,
            config.mismatch.mass_sigma,
            config.mismatch.gyration_sigma,
            config.n_windows,
            config.subject_weight_sigma,
            config.trial_weight_sigma,
            config.rest_before,
            config.rest_after,
            match n.drift {
                DriftModel::Sinusoid => "sinusoid",
                DriftModel::Spline => "spline",
            },
            n.joint_drift_deg,
            n.drift_knot_spacing_s,
            n.joint_white_deg,
            n.rest_white_deg
                .map_or("none (= joint_white_deg)".to_string(), |w| w.to_string()),
            n.marker_drift
        ),
    ];
    let mut text = lines.join("\n");
    text.push('\n');
    text
}
