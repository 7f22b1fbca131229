//! Berret-protocol synthetic datasets with a known ground truth (`moirl simulate`).
//!
//! (A study's own model, task and features — `moirl simulate --study FILE` — are simulated by
//! [`task`], with the same solving, parallel and writing machinery.)
//!
//! The protocol of Berret et al. (2011), as used by the reaching study: seated subjects point
//! with shoulder and elbow flexion only, from five start postures P1–P5, at a vertical bar whose
//! horizontal distance from the shoulder is 85 % of the arm length, 20 trials per posture.
//! [`simulate`] draws subjects, solves the reaching DOC for every trial under a known,
//! time-varying weight schedule, adds measurement noise and writes a dataset that
//! [`Dataset::load`](super::Dataset::load) reads, with the ground truth beside it.
//!
//! # Subjects ([`AnthropometricDistribution`])
//! Per subject, independently: sex male with probability `male_fraction` (default 0.5); stature
//! `H ~ N(μ_H, σ_H)` by sex (default 1.77 ± 0.07 m male, 1.64 ± 0.065 m female: rounded means of
//! young European adults, NCD Risk Factor Collaboration, "A century of trends in adult human
//! height", eLife 5:e13410, 2016, with the usual ≈ 4 % within-sex coefficient of variation);
//! body-mass index `BMI ~ N(22.5, 2.5)` kg/m² (a healthy young adult sample) and body mass
//! `M = BMI · H²`; segment lengths `L_s = c_s · H · (1 + ε_s)` with the stature proportions
//! of Drillis & Contini (1966) as tabulated by Winter, *Biomechanics and Motor Control of Human
//! Movement* (4th ed., 2009, fig. 4.1) — upper arm `c = 0.186`, forearm `0.146`, hand (wrist→
//! fingertip) `0.108` — and independent individual deviations `ε_s ~ N(0, 0.04)`. (For
//! H = 1.75 m these give 0.33 / 0.26 / 0.19 m, close to the shared reference arm
//! `arm2dof.urdf` of a 1.75 m male, L1 = 0.30, L2 = 0.45 m.) Every normal draw is truncated at
//! ±3 σ (redrawn beyond). The inertial parameters then follow from Dumas et al. (2007) through
//! [`human_arm_model`]. The bar is at `target = 0.85 · (upper_arm + forearm + hand)`, so the
//! fingertip frame `hand` reaches `x = target`.
//!
//! Each subject is checked against every start posture ([`check_posture`]): the posture lies
//! within the generated URDF's joint limits (shoulder −1.57…3.14 rad, elbow 0…2.6 rad), the
//! fingertip starts at least [`MIN_REACH_DISTANCE`] short of the bar, and the bar is reachable
//! within the limits. A subject failing a check is redrawn entirely (the count is reported in the
//! truth index); with the default distributions and postures this essentially never happens.
//!
//! # Start postures ([`default_postures`])
//! The study's P1–P5 angles are not published; the defaults are the five start postures of the
//! reference solutions (`shared/reference/ocp_solutions.json`): P1 (0, 0.5), P2 (−0.5, 1.2),
//! P3 (0.4, 1.6), P4 (1.5, 2.0), P5 (2.2, 1.5) rad as (shoulder, elbow) flexion.
//!
//! # Trials
//! A trial is the reaching DOC of [`crate::ocp`] on the subject's arm: `dt = 0.01` s, the seven
//! features of [`FeatureSet::reaching_study`], start at rest at the posture
//! (`x_0 = (q0, 0, g(q0))`), terminal equality `x_hand(T) = target` **and rest** (`v_T = 0`, as real
//! pointing ends), the URDF's joint, speed and torque bounds. The duration is drawn uniformly
//! in `duration_range` (default 0.6–0.9 s) and `T = round(duration / dt)` knots.
//!
//! The ground-truth weights of a trial are `W_trial[s, i] = W_0[s, i] · a_i · b_si`, with
//! `W_0` the profile ([`default_profile`], `N_w = 10` windows by default), a per-subject
//! log-normal factor per feature `a_i = exp(σ_subject z_i)` and a per-trial log-normal factor
//! per weight `b_si = exp(σ_trial z_si)` (`z ~ N(0, 1)`, so every factor has median 1; default
//! σ = 0.15 for both).
//!
//! A solve is accepted when it converged and its terminal error is below
//! [`ACCEPT_TOLERANCE`] (m for the fingertip, rad/s for `v_T`). If not, the other solver is
//! tried from scratch; if that fails too, a new duration is drawn (at most
//! `max_duration_draws` draws). A trial that fails every attempt is left out of the dataset and
//! reported ([`SimulationSummary::failed`], `truth/index.json`); nothing panics.
//!
//! # Recordings and noise ([`NoiseConfig`])
//! The noiseless recording is sampled at the knots (100 Hz for `dt = 0.01` s): `rest_before`
//! (default 0.2 s) at rest at `q0`, the `T + 1` knots of the solution, `rest_after` (default
//! 0.2 s) at rest at `q_T`, so the pipeline's onset/offset detection has something to find.
//! Knot 0 is at `t = rest_before` on the recording's clock. Two recordings are made from it:
//! - **markers** (optical motion capture): shoulder, elbow, wrist and fingertip markers of the
//!   planar arm ([`markers_from_joints`]) with the shoulder at `shoulder_position` (default
//!   (0, 0, 1) m), plus independent white noise `N(0, σ_m)` on every coordinate (default
//!   σ_m = 1 mm);
//! - **joints** (a joint-angle sensor such as an electrogoniometer or IMUs): `q + δ(t) + e(t)`
//!   with white noise `e ~ N(0, σ_w)` (default 0.3°) and a smooth drift per joint, a random
//!   low-frequency sinusoid `δ(t) = A sin(2π f t + φ)` with amplitude `A` (default 1°),
//!   `f ~ U(0.03, 0.12)` Hz and `φ ~ U(0, 2π)`: over a 1–1.3 s recording, an offset of up to
//!   `A` that changes by up to ≈ 0.9 `A`, moving at most `2π f A ≈ 0.013` rad/s, below the
//!   pipeline's onset threshold even for the shortest reach (P3, 5 % of its peak ≈ 0.02 rad/s).
//!
//! Every noisy recording is put through the pipeline ([`process_recording`] with the manifest's
//! `[pipeline]`, [`SimulationConfig::pipeline`]); if it finds no movement onset or offset
//! (white noise on a short reach can stay above 5 % of the peak speed throughout the rest
//! periods: with the defaults, ≈ 2 % of the recordings of P3, the shortest reach, and none of
//! the other postures'), the recording's noise is drawn again, at
//! most [`MAX_NOISE_DRAWS`] times in all. So every written trial loads and yields a
//! demonstration; the redraws are counted per trial ([`TruthTrial::noise_redraws`]) and in
//! [`SimulationSummary::noise_redrawn_trials`].
//!
//! # The realistic preset ([`Preset`], [`SimulationConfig::realistic`])
//! The defaults above make data with the learner's own model. `--preset realistic` (as hard as
//! data made by another optimal-control stack, the conditions of `shared/devset`) changes:
//! - **model mismatch** ([`ModelMismatch`]): the arm that makes a subject's reaches is not the
//!   manifest's; its segment lengths, body masses and radii of gyration are the manifest's
//!   (Dumas) values times `1 + σ z` (σ = 0.03, 0.06, 0.05; `z` truncated like the subjects'
//!   draws), seeded per subject; it is written to `truth/robots/<subject>.urdf` and recorded in
//!   `index.json` ([`TrueArm`]); the bar stays at 0.85 × the manifest's arm length;
//! - the generating DOC's energy smoothing **ε = 1e-4** ([`SimulationConfig::energy_epsilon`];
//!   the learner's default is 1e-2);
//! - **weights**: an 8-window [`default_profile`] times per-trial log-normal factors
//!   (σ = 0.15 per entry) only, so `truth/profile.json` is every trial's median schedule;
//! - **noise**: white 0.3° during the movement, 0.05° during the 0.3 s rests, and a natural
//!   cubic spline drift ([`DriftModel::Spline`]) through `N(0, 1°)` knots every ≈ 0.2 s over the
//!   movement, held during the rests, in the joint recordings and (`noise.marker_drift`) in
//!   the marker ones (the markers of the arm at `q + δ(t)`, plus 1 mm white noise): the
//!   recordings go through the same pipeline as real ones, whose onset and offset fall where
//!   the noisy speed crosses the threshold, not at the true ends, so a demonstration starts
//!   slightly moving, not at exact rest.
//!
//! # On disk
//! ```text
//! DIR/manifest.toml               the dataset (markers, or joints with --format joints)
//! DIR/S01/P1_01.csv               trial files: marker CSV (or joint CSV)
//! DIR/joints/manifest.toml        --format both (default): the same trials as joint CSV
//! DIR/joints/S01/P1_01.csv
//! DIR/truth/README.md             what follows, for the reader of the folder
//! DIR/truth/index.json            TruthIndex: config, subjects, trials, failures, counts
//! DIR/truth/profile.json          W_0 as {"features": [...], "windows": [[...]]}
//! DIR/truth/S01/weights.json      the subject's schedule W_0 · a
//! DIR/truth/S01/P1_01.weights.json     the trial's schedule (WeightSchedule JSON)
//! DIR/truth/S01/P1_01.trajectory.json  TruthTrajectory: noiseless q, v, u per knot, …
//! DIR/truth/robots/S01.urdf       the true arm, under a model mismatch
//! ```
//! Subject ids are `S01`, `S02`, …; trial numbers start at 1. The manifest gives every
//! subject's sex, body mass, segment lengths and bar distance.
//!
//! Results are written whole or not at all: everything goes to a temporary folder beside `DIR`,
//! renamed to `DIR` at the end (an existing non-empty `DIR` is an error unless
//! [`SimulateOptions::overwrite`]).
//!
//! # Determinism
//! Every random draw comes from its own `StdRng` (rand 0.10) seeded from
//! `(seed, stream, subject, posture, trial)` indices through SplitMix64, with separate streams
//! for anthropometrics, subject weights, trial weights, durations and noise. The output is
//! therefore the same for a seed whatever the number of threads, and a smaller dataset (fewer
//! subjects, postures or trials) is a subset of a larger one with the same seed.

use super::dataset::{
    write_trial, LengthSource, Manifest, Subject, SubjectEntry, TrialEntry, TrialKind,
    DEFAULT_TARGET_FRACTION,
};
use super::error::{DataError, Location};
use super::kinematics::{hand_position, markers_from_joints, SegmentLengths};
use super::mocap::MarkerConfig;
use super::pipeline::{process_recording, PipelineConfig};
use super::samples::{JointSamples, MarkerSamples, Recording};
use crate::cost::{FeatureSet, WeightSchedule};
use crate::dynamics::human_arm::{human_arm_model, ArmAnthropometrics, Sex};
use crate::dynamics::{Data, Dynamics, Integrator, Model, RigidBodyDynamics};
use crate::ocp::{
    solver_by_name, Bounds, OcpProblem, OcpSolution, OcpSolver, SolveStatus, TerminalConstraint,
    SOLVER_NAMES,
};
mod realism;
pub mod task;
pub use realism::{
    natural_cubic_spline, MismatchFactors, ModelMismatch, Preset, TrueArm, MAX_MISMATCH_SIGMA,
};
pub use task::{default_task_profile, simulate_task, TaskCondition, TaskSimulation};

use crate::cost::features::Energy;
use crate::dynamics::parse_urdf;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::f64::consts::TAU;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// Folder of the ground truth inside a simulated dataset.
pub const TRUTH_DIR: &str = "truth";

/// Folder of the joint-angle copy of the dataset (`--format both`).
pub const JOINTS_DIR: &str = "joints";

/// File of the truth index inside [`TRUTH_DIR`].
pub const TRUTH_INDEX_FILE: &str = "index.json";

/// The reference weights that make every feature contribute about equally (1/7 of the cost)
/// to the reference reach of `ocp_solutions.json` (`uniform_weights`: arm2dof, start posture
/// (0, 0.5), free end, T = 100).
/// Column order of [`FeatureSet::reaching_study`]; they set the scale of [`default_profile`].
pub const REFERENCE_UNIFORM_WEIGHTS: [f64; 7] =
    [0.353, 0.0332, 0.422, 0.0751, 0.00307, 0.221, 0.00449];

/// Smallest horizontal distance (m) between the start fingertip and the bar for a start
/// posture to be usable (a reach must have something to do).
pub const MIN_REACH_DISTANCE: f64 = 0.05;

/// Largest terminal error of an accepted solve: `|x_hand(T) − target|` (m) and `‖v_T‖∞` (rad/s).
pub const ACCEPT_TOLERANCE: f64 = 1e-6;

/// Most draws of one subject before the simulation gives up (see [`check_posture`]).
pub const MAX_SUBJECT_DRAWS: usize = 1000;

/// Most noise draws per recording: a noisy recording in which the pipeline
/// ([`process_recording`] with [`SimulationConfig::pipeline`]) finds no movement onset or
/// offset is drawn again, at most this many times in all.
pub const MAX_NOISE_DRAWS: usize = 20;

/// A start posture: a label (used in file names: letters, digits, `_` and `-`) and the joint
/// angles `q0 = [shoulder, elbow]` flexion (rad, URDF convention of
/// [`super::kinematics`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Posture {
    /// Label, e.g. `P1`.
    pub label: String,
    /// `[q1, q2]` (rad).
    pub q0: [f64; 2],
}

/// The five default start postures P1–P5 (rad): (0, 0.5), (−0.5, 1.2), (0.4, 1.6), (1.5, 2.0),
/// (2.2, 1.5) — those of `shared/reference/ocp_solutions.json` (the study's are not published).
pub fn default_postures() -> Vec<Posture> {
    [[0.0, 0.5], [-0.5, 1.2], [0.4, 1.6], [1.5, 2.0], [2.2, 1.5]]
        .iter()
        .enumerate()
        .map(|(i, q0)| Posture {
            label: format!("P{}", i + 1),
            q0: *q0,
        })
        .collect()
}

/// Stature distribution of one sex: `H ~ N(mean, sd)` (m), truncated at ±`truncation` σ.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StatureDistribution {
    /// Mean stature (m).
    pub mean: f64,
    /// Standard deviation (m).
    pub sd: f64,
}

/// How subjects are drawn (see the module documentation for the sources of the defaults).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AnthropometricDistribution {
    /// Probability of a male subject. Default 0.5.
    pub male_fraction: f64,
    /// Male stature (m). Default 1.77 ± 0.07 (NCD-RisC 2016, rounded).
    pub male_stature: StatureDistribution,
    /// Female stature (m). Default 1.64 ± 0.065 (NCD-RisC 2016, rounded).
    pub female_stature: StatureDistribution,
    /// Mean body-mass index (kg/m²); body mass `M = BMI · H²`. Default 22.5.
    pub bmi_mean: f64,
    /// Standard deviation of the BMI (kg/m²). Default 2.5.
    pub bmi_sd: f64,
    /// Segment lengths as fractions of stature `[upper_arm, forearm, hand]`. Default
    /// `[0.186, 0.146, 0.108]` (Drillis & Contini 1966, in Winter 2009).
    pub length_fractions: [f64; 3],
    /// Standard deviation of the individual relative deviation `ε` of each segment length
    /// (`L = c H (1 + ε)`). Default 0.04.
    pub length_cv: f64,
    /// Every normal draw is truncated at ± this many standard deviations. Default 3.
    pub truncation: f64,
}

impl Default for AnthropometricDistribution {
    fn default() -> Self {
        AnthropometricDistribution {
            male_fraction: 0.5,
            male_stature: StatureDistribution {
                mean: 1.77,
                sd: 0.07,
            },
            female_stature: StatureDistribution {
                mean: 1.64,
                sd: 0.065,
            },
            bmi_mean: 22.5,
            bmi_sd: 2.5,
            length_fractions: [0.186, 0.146, 0.108],
            length_cv: 0.04,
            truncation: 3.0,
        }
    }
}

/// Measurement noise (see the module documentation for the models).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NoiseConfig {
    /// Standard deviation of the white joint-angle noise (degrees). Default 0.3.
    pub joint_white_deg: f64,
    /// Amplitude `A` of the sinusoidal joint-angle drift (degrees). Default 1.
    pub joint_drift_deg: f64,
    /// Range of the drift frequency `f ~ U(lo, hi)` (Hz). Default `[0.03, 0.12]`.
    pub drift_frequency_hz: [f64; 2],
    /// Standard deviation of the white noise on every marker coordinate (mm). Default 1.
    pub marker_mm: f64,
    /// The drift model of the joint angles. Default [`DriftModel::Sinusoid`] (realistic preset
    /// [`DriftModel::Spline`]).
    pub drift: DriftModel,
    /// Knot spacing of the [`DriftModel::Spline`] drift (s): knots evenly spaced over the
    /// movement, `round(duration / spacing)` intervals (at least 1). Default 0.2.
    pub drift_knot_spacing_s: f64,
    /// Standard deviation of the white joint-angle noise during the rests before onset and
    /// after the end (degrees); `None` (the default): `joint_white_deg` throughout (realistic
    /// preset 0.05).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rest_white_deg: Option<f64>,
    /// Whether the joint-angle drift ([`NoiseConfig::drift`]) also moves the markers: the
    /// marker recording is the arm at `q + δ(t)` plus the white marker noise (soft-tissue and
    /// marker-placement error, smooth in time, as the joint recordings have it), so a marker
    /// dataset is as hard as a joint one. Default false: exact markers of `q` plus the white
    /// noise (realistic preset true).
    pub marker_drift: bool,
}

/// The smooth drift `δ(t)` added to each joint angle of a joint recording.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DriftModel {
    /// `δ(t) = A sin(2π f t + φ)`, `f ~ U(drift_frequency_hz)`, `φ ~ U(0, 2π)`,
    /// `A = joint_drift_deg`: slow, below the pipeline's onset threshold.
    #[default]
    Sinusoid,
    /// A natural cubic spline ([`natural_cubic_spline`]) through knots `N(0, A²)`,
    /// `A = joint_drift_deg`, evenly spaced about every `drift_knot_spacing_s` from the
    /// movement's first to its last sample, held constant before and after (the rests are the
    /// movement's noisy end postures plus white noise, the devset's model): faster than the
    /// sinusoid, and with a kink at the true onset and end, so the recording moves slightly at
    /// the detected onset and offset.
    Spline,
}

impl Default for NoiseConfig {
    fn default() -> Self {
        NoiseConfig {
            joint_white_deg: 0.3,
            joint_drift_deg: 1.0,
            drift_frequency_hz: [0.03, 0.12],
            marker_mm: 1.0,
            drift: DriftModel::Sinusoid,
            drift_knot_spacing_s: 0.2,
            rest_white_deg: None,
            marker_drift: false,
        }
    }
}

/// Which recordings are written and which one `DIR/manifest.toml` lists.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OutputFormat {
    /// Marker CSV only.
    Markers,
    /// Joint CSV only (listed by `DIR/manifest.toml`).
    Joints,
    /// Both: markers in `DIR/manifest.toml`, joints in `DIR/joints/manifest.toml`. The default.
    #[default]
    Both,
}

/// Everything that determines a simulated dataset (serialised into `truth/index.json`; as TOML
/// every key is optional). Defaults in the field documentation and the module documentation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimulationConfig {
    /// Number of subjects. Default 15.
    pub subjects: usize,
    /// Start postures. Default [`default_postures`] (P1–P5).
    pub postures: Vec<Posture>,
    /// Trials per subject and posture. Default 20.
    pub trials: usize,
    /// Seed of every random draw. Default 1.
    pub seed: u64,
    /// The solver tried first, `sqp` or `ddp` (the other is the fallback). Default `sqp`.
    pub solver: String,
    /// Knot spacing of the DOC and sampling interval of the recordings (s). Default 0.01.
    pub dt: f64,
    /// Range `[lo, hi]` of the movement duration `~ U(lo, hi)` (s). Default `[0.6, 0.9]`.
    pub duration_range: [f64; 2],
    /// Rest at `q0` recorded before movement onset (s). Default 0.2.
    pub rest_before: f64,
    /// Rest at the final posture recorded after the movement (s). Default 0.2.
    pub rest_after: f64,
    /// Number of weight windows `N_w` of the default profile. Default 10.
    pub n_windows: usize,
    /// The profile `W_0` (`N_w × 7`, the columns of [`FeatureSet::reaching_study`]); default
    /// [`default_profile`]`(n_windows)`. When given, its window count must equal `n_windows`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub profile: Option<WeightSchedule>,
    /// σ of the per-subject log-normal factor of each feature's weights. Default 0.15.
    pub subject_weight_sigma: f64,
    /// σ of the per-trial log-normal factor of each weight. Default 0.15.
    pub trial_weight_sigma: f64,
    /// Bar distance as a fraction of the arm length. Default 0.85.
    pub target_fraction: f64,
    /// World position of the shoulder marker (m). Default `[0, 0, 1]`.
    pub shoulder_position: [f64; 3],
    /// Distributions of the subjects.
    pub anthropometrics: AnthropometricDistribution,
    /// Measurement noise.
    pub noise: NoiseConfig,
    /// The pipeline settings written to the manifests, with which every recording is checked
    /// (its noise redrawn when the pipeline finds no movement). Default
    /// [`PipelineConfig::default`].
    pub pipeline: PipelineConfig,
    /// Recordings written. Default both.
    pub format: OutputFormat,
    /// Most duration draws per trial (each tried with both solvers). Default 3.
    pub max_duration_draws: usize,
    /// Smoothing ε (W²) of the `energy` feature of the generating DOC. Default 0.01, the
    /// learner's default (realistic preset 1e-4: the data are made with another ε than the
    /// learner assumes).
    pub energy_epsilon: f64,
    /// The true arms' departure from the manifest's. Default none (realistic preset: see
    /// [`SimulationConfig::realistic`]).
    pub mismatch: ModelMismatch,
}

impl Default for SimulationConfig {
    fn default() -> Self {
        SimulationConfig {
            subjects: 15,
            postures: default_postures(),
            trials: 20,
            seed: 1,
            solver: "sqp".into(),
            dt: 0.01,
            duration_range: [0.6, 0.9],
            rest_before: 0.2,
            rest_after: 0.2,
            n_windows: 10,
            profile: None,
            subject_weight_sigma: 0.15,
            trial_weight_sigma: 0.15,
            target_fraction: DEFAULT_TARGET_FRACTION,
            shoulder_position: [0.0, 0.0, 1.0],
            anthropometrics: AnthropometricDistribution::default(),
            noise: NoiseConfig::default(),
            pipeline: PipelineConfig::default(),
            format: OutputFormat::Both,
            max_duration_draws: 3,
            energy_epsilon: Energy::default().epsilon,
            mismatch: ModelMismatch::default(),
        }
    }
}

/// The key path at 1-based `line` of TOML `text`: the last table header before it and the key
/// on the line (`noise.marker_mm`); `config` when there is none.
fn key_at_line(text: &str, line: usize) -> String {
    let mut table = String::new();
    let mut key = String::new();
    for (n, l) in text.lines().enumerate().take(line) {
        let l = l.trim();
        if let Some(h) = l.strip_prefix('[') {
            table = h.trim_matches(|c| c == '[' || c == ']').trim().to_string();
        } else if n + 1 == line {
            if let Some((k, _)) = l.split_once('=') {
                key = k.trim().to_string();
            }
        }
    }
    match (table.is_empty(), key.is_empty()) {
        (true, true) => "config".into(),
        (true, false) => key,
        (false, true) => table,
        (false, false) => format!("{table}.{key}"),
    }
}

/// The file label of configuration errors.
const CONFIG_FILE: &str = "<simulation config>";

pub(crate) fn config_error(field: impl Into<String>, reason: impl Into<String>) -> DataError {
    DataError::invalid(CONFIG_FILE, Location::File, field, reason)
}

impl SimulationConfig {
    /// Parses a TOML configuration (every key optional); `file` names it in errors, with the
    /// line and the key (`noise.marker_mm`) at fault.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, DataError> {
        toml::from_str(text).map_err(|e| {
            let line = e
                .span()
                .map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1)
                .unwrap_or(1);
            DataError::invalid(
                file,
                Location::Line(line),
                key_at_line(text, line),
                e.message().trim(),
            )
        })
    }

    /// Parses a TOML configuration over `base` (e.g. a [`Preset`]'s): every key the text gives
    /// replaces `base`'s, tables merged key by key (`[noise]` with only `marker_mm` keeps the
    /// base's other noise settings). Errors as [`SimulationConfig::from_toml_str`].
    pub fn from_toml_str_over(base: &Self, text: &str, file: &str) -> Result<Self, DataError> {
        // Checked alone first, for errors with their line and key.
        Self::from_toml_str(text, file)?;
        fn merge(into: &mut toml::Table, from: toml::Table) {
            for (k, v) in from {
                match (into.get_mut(&k), v) {
                    (Some(toml::Value::Table(a)), toml::Value::Table(b)) => merge(a, b),
                    (_, v) => {
                        into.insert(k, v);
                    }
                }
            }
        }
        let mut table = toml::Table::try_from(base)
            .map_err(|e| DataError::invalid(file, Location::File, "config", e.to_string()))?;
        let given: toml::Table = toml::from_str(text)
            .map_err(|e| DataError::invalid(file, Location::File, "config", e.to_string()))?;
        merge(&mut table, given);
        toml::Value::Table(table)
            .try_into()
            .map_err(|e: toml::de::Error| {
                DataError::invalid(file, Location::File, "config", e.message().trim())
            })
    }

    /// The configuration as TOML text.
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("a simulation config always serialises")
    }

    /// The profile `W_0`: [`SimulationConfig::profile`] or [`default_profile`].
    pub fn profile_schedule(&self) -> WeightSchedule {
        self.profile
            .clone()
            .unwrap_or_else(|| default_profile(self.n_windows))
    }

    /// Checks every field: counts ≥ 1 (at most 999 subjects and trials), unique posture labels
    /// usable in file names with finite angles, a known solver, `0 < dt ≤ 0.1` s,
    /// `0 < lo ≤ hi` durations with `round(lo / dt) ≥ n_windows`, non-negative rests, σs and
    /// noise levels, a bar fraction in (0, 1), a profile matching the seven study features with
    /// `n_windows` windows, plausible distributions, and valid pipeline settings with the same
    /// `dt`. Errors name the field.
    pub fn validate(&self) -> Result<(), DataError> {
        let finite_nonneg = |field: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(config_error(field, format!("{v} must be finite and ≥ 0")))
            }
        };
        if !(1..=999).contains(&self.subjects) {
            return Err(config_error(
                "subjects",
                format!("{} must lie in 1…999", self.subjects),
            ));
        }
        if !(1..=999).contains(&self.trials) {
            return Err(config_error(
                "trials",
                format!("{} must lie in 1…999", self.trials),
            ));
        }
        if self.postures.is_empty() {
            return Err(config_error(
                "postures",
                "at least one start posture is needed",
            ));
        }
        for (i, p) in self.postures.iter().enumerate() {
            let ok = !p.label.is_empty()
                && p.label
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
            if !ok {
                return Err(config_error(
                    format!("postures[{i}].label"),
                    format!(
                        "'{}' must be letters, digits, '_' or '-' (it names files)",
                        p.label
                    ),
                ));
            }
            if self.postures[..i].iter().any(|o| o.label == p.label) {
                return Err(config_error(
                    format!("postures[{i}].label"),
                    format!("duplicate posture label '{}'", p.label),
                ));
            }
            if !p.q0.iter().all(|x| x.is_finite()) {
                return Err(config_error(
                    format!("postures[{i}].q0"),
                    "angles must be finite",
                ));
            }
        }
        if !SOLVER_NAMES.contains(&self.solver.as_str()) {
            return Err(config_error(
                "solver",
                format!(
                    "unknown solver '{}' (known: {})",
                    self.solver,
                    SOLVER_NAMES.join(", ")
                ),
            ));
        }
        if !(self.dt.is_finite() && self.dt > 0.0 && self.dt <= 0.1) {
            return Err(config_error(
                "dt",
                format!("{} s must lie in (0, 0.1]", self.dt),
            ));
        }
        if self.n_windows == 0 {
            return Err(config_error("n_windows", "at least one window is needed"));
        }
        let [lo, hi] = self.duration_range;
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi && hi <= 60.0) {
            return Err(config_error(
                "duration_range",
                format!("[{lo}, {hi}] s must satisfy 0 < lo ≤ hi ≤ 60"),
            ));
        }
        if ((lo / self.dt).round() as usize) < self.n_windows.max(2) {
            return Err(config_error(
                "duration_range",
                format!(
                    "the shortest movement, {lo} s, has fewer knots of {} s than the {} windows",
                    self.dt, self.n_windows
                ),
            ));
        }
        finite_nonneg("rest_before", self.rest_before)?;
        finite_nonneg("rest_after", self.rest_after)?;
        finite_nonneg("subject_weight_sigma", self.subject_weight_sigma)?;
        finite_nonneg("trial_weight_sigma", self.trial_weight_sigma)?;
        if !(self.target_fraction > 0.0 && self.target_fraction < 1.0) {
            return Err(config_error(
                "target_fraction",
                format!("{} must lie strictly between 0 and 1", self.target_fraction),
            ));
        }
        if !self
            .shoulder_position
            .iter()
            .all(|x| x.is_finite() && x.abs() <= 5.0)
        {
            return Err(config_error(
                "shoulder_position",
                "coordinates must be finite metres within ±5 m",
            ));
        }
        if self.max_duration_draws == 0 {
            return Err(config_error(
                "max_duration_draws",
                "at least one draw is needed",
            ));
        }
        let n = &self.noise;
        finite_nonneg("noise.joint_white_deg", n.joint_white_deg)?;
        finite_nonneg("noise.joint_drift_deg", n.joint_drift_deg)?;
        finite_nonneg("noise.marker_mm", n.marker_mm)?;
        if !(n.drift_knot_spacing_s.is_finite() && n.drift_knot_spacing_s >= self.dt) {
            return Err(config_error(
                "noise.drift_knot_spacing_s",
                format!(
                    "{} s must be finite and at least dt = {} s",
                    n.drift_knot_spacing_s, self.dt
                ),
            ));
        }
        if let Some(w) = n.rest_white_deg {
            finite_nonneg("noise.rest_white_deg", w)?;
        }
        if !(self.energy_epsilon.is_finite() && self.energy_epsilon > 0.0) {
            return Err(config_error(
                "energy_epsilon",
                format!("{} W² must be finite and > 0", self.energy_epsilon),
            ));
        }
        self.mismatch.validate()?;
        let widest = self
            .mismatch
            .length_sigma
            .max(self.mismatch.mass_sigma)
            .max(self.mismatch.gyration_sigma);
        if widest * self.anthropometrics.truncation >= 0.9 {
            return Err(config_error(
                "mismatch",
                format!(
                    "a σ of {widest} truncated at ±{} σ allows factors 1 + σ z ≤ 0.1",
                    self.anthropometrics.truncation
                ),
            ));
        }
        let [flo, fhi] = n.drift_frequency_hz;
        if !(flo.is_finite() && fhi.is_finite() && flo >= 0.0 && flo <= fhi) {
            return Err(config_error(
                "noise.drift_frequency_hz",
                format!("[{flo}, {fhi}] Hz must satisfy 0 ≤ lo ≤ hi"),
            ));
        }
        let a = &self.anthropometrics;
        if !(0.0..=1.0).contains(&a.male_fraction) {
            return Err(config_error(
                "anthropometrics.male_fraction",
                format!("{} must lie in [0, 1]", a.male_fraction),
            ));
        }
        for (field, d) in [
            ("anthropometrics.male_stature", a.male_stature),
            ("anthropometrics.female_stature", a.female_stature),
        ] {
            if !(d.mean.is_finite() && (0.5..=2.5).contains(&d.mean)) {
                return Err(config_error(
                    format!("{field}.mean"),
                    format!("{} m is not a plausible stature (0.5–2.5 m)", d.mean),
                ));
            }
            finite_nonneg(&format!("{field}.sd"), d.sd)?;
        }
        if !(a.bmi_mean.is_finite() && (10.0..=60.0).contains(&a.bmi_mean)) {
            return Err(config_error(
                "anthropometrics.bmi_mean",
                format!("{} kg/m² is not a plausible BMI (10–60)", a.bmi_mean),
            ));
        }
        finite_nonneg("anthropometrics.bmi_sd", a.bmi_sd)?;
        if !a
            .length_fractions
            .iter()
            .all(|c| c.is_finite() && *c > 0.0 && *c < 0.5)
        {
            return Err(config_error(
                "anthropometrics.length_fractions",
                "fractions of stature must lie in (0, 0.5)",
            ));
        }
        finite_nonneg("anthropometrics.length_cv", a.length_cv)?;
        if !(a.truncation.is_finite() && a.truncation > 0.0) {
            return Err(config_error(
                "anthropometrics.truncation",
                format!(
                    "{} must be a positive number of standard deviations",
                    a.truncation
                ),
            ));
        }
        self.pipeline
            .validate()
            .map_err(|(field, reason)| config_error(format!("pipeline.{field}"), reason))?;
        if (self.pipeline.dt - self.dt).abs() > 1e-12 {
            return Err(config_error(
                "pipeline.dt",
                format!(
                    "{} s differs from the model's dt {} s (the demonstrations must be on the \
                     DOC's time grid)",
                    self.pipeline.dt, self.dt
                ),
            ));
        }
        let names = FeatureSet::reaching_study().names();
        let profile = self.profile_schedule();
        profile
            .validate(&names)
            .map_err(|e| config_error("profile", e.to_string()))?;
        if profile.n_windows() != self.n_windows {
            return Err(config_error(
                "profile",
                format!(
                    "{} windows, but n_windows is {}",
                    profile.n_windows(),
                    self.n_windows
                ),
            ));
        }
        Ok(())
    }
}

/// The default ground-truth profile `W_0` over `n_windows` windows (`n_windows ≥ 1`), after the
/// study's finding (joint acceleration dominant, highest at onset and termination; a smaller
/// torque-change contribution mid-movement; small others).
///
/// With the window centres `φ_s = (s + ½)/N_w` (normalised time) and the
/// [`REFERENCE_UNIFORM_WEIGHTS`] `w̄_i` (equal contributions on the reference reach), the weights
/// are `W_0[s, i] = w̄_i · m_i(φ_s)` with
/// - joint acceleration: `m(φ) = 1 + 4 (e^{−(φ/0.15)²} + e^{−((1−φ)/0.15)²})` (≈ 4.6 in the
///   first and last windows of 10, 1 mid-movement);
/// - torque change: `m(φ) = 0.5 + 8 e^{−((φ − ½)/0.2)²}` (≈ 8 mid-movement, ≈ 0.5 at the ends);
/// - hand velocity, energy, geodesic, joint velocity, torque: `m = 0.25`.
///
/// On the default subjects, postures and durations this gives (mean over trials, 10 windows)
/// cost shares of about 83 % joint acceleration overall (86–98 % in the first and last two
/// windows, ≈ 25 % in the middle two), 13 % torque change (≈ 42 % in the middle two windows)
/// and under 2 % for each of the others ([`TruthTrajectory::shares`] records them per trial).
///
/// Columns in the order of [`FeatureSet::reaching_study`], with their names.
pub fn default_profile(n_windows: usize) -> WeightSchedule {
    let names = FeatureSet::reaching_study().names();
    let n_windows = n_windows.max(1);
    let windows = (0..n_windows)
        .map(|s| {
            let phi = (s as f64 + 0.5) / n_windows as f64;
            let bump = |c: f64, w: f64| (-((phi - c) / w).powi(2)).exp();
            names
                .iter()
                .zip(REFERENCE_UNIFORM_WEIGHTS)
                .map(|(name, w)| {
                    let m = match name.as_str() {
                        "joint_acceleration" => 1.0 + 4.0 * (bump(0.0, 0.15) + bump(1.0, 0.15)),
                        "torque_change" => 0.5 + 8.0 * bump(0.5, 0.2),
                        _ => 0.25,
                    };
                    w * m
                })
                .collect()
        })
        .collect();
    WeightSchedule {
        features: names,
        windows,
    }
}

/// Checks that start posture `q0` (rad) suits an arm with `lengths` (m) and a bar at `target`
/// (m) within the joint limits `q_lower ≤ q ≤ q_upper` (rad): `q0` within the limits; the start
/// fingertip `x = L1 sin q1 + L2 sin(q1 + q2)` at least [`MIN_REACH_DISTANCE`] short of the bar;
/// and the bar reachable, `max x ≥ target + 1 cm` over the limits (a 0.005 rad grid). The
/// reason on failure.
pub fn check_posture(
    q0: [f64; 2],
    lengths: &SegmentLengths,
    target: f64,
    q_lower: [f64; 2],
    q_upper: [f64; 2],
) -> Result<(), String> {
    for j in 0..2 {
        if !(q_lower[j]..=q_upper[j]).contains(&q0[j]) {
            return Err(format!(
                "q0[{j}] = {} rad lies outside the joint limits [{}, {}]",
                q0[j], q_lower[j], q_upper[j]
            ));
        }
    }
    let (l1, l2) = (lengths.upper_arm, lengths.l2());
    let start = hand_position(q0, l1, l2)[0];
    if start > target - MIN_REACH_DISTANCE {
        return Err(format!(
            "the fingertip starts at x = {start:.4} m, less than {MIN_REACH_DISTANCE} m short of \
             the bar at {target:.4} m"
        ));
    }
    let reach = max_reach(l1, l2, q_lower, q_upper);
    if reach < target + 0.01 {
        return Err(format!(
            "the bar at {target:.4} m is out of reach within the joint limits (max x = {reach:.4} m)"
        ));
    }
    Ok(())
}

/// Largest fingertip x (m) over the joint box, on a 0.005 rad grid (including the corners).
fn max_reach(l1: f64, l2: f64, lo: [f64; 2], hi: [f64; 2]) -> f64 {
    let grid = |a: f64, b: f64| {
        let n = (((b - a) / 0.005).ceil() as usize).clamp(1, 4000);
        (0..=n).map(move |i| a + (b - a) * i as f64 / n as f64)
    };
    let mut best = f64::NEG_INFINITY;
    for q1 in grid(lo[0], hi[0]) {
        for q2 in grid(lo[1], hi[1]) {
            best = best.max(hand_position([q1, q2], l1, l2)[0]);
        }
    }
    best
}

/// How a simulation runs (none of it changes the output).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct SimulateOptions {
    /// Worker threads; 0 = one per CPU (rayon's default).
    pub jobs: usize,
    /// Replace an existing non-empty output folder (it is replaced only once the new dataset is
    /// complete).
    pub overwrite: bool,
}

/// A trial that could not be simulated.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FailedTrial {
    /// Subject id.
    pub subject: String,
    /// Posture label.
    pub posture: String,
    /// Trial number.
    pub trial: u32,
    /// Solver calls made.
    pub solves: usize,
    /// Why the last attempt failed.
    pub reason: String,
}

/// What a simulation did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimulationSummary {
    /// The dataset folder.
    pub out: PathBuf,
    /// Subjects drawn.
    pub subjects: usize,
    /// Redraws of subjects that failed a posture check ([`check_posture`]).
    pub subject_redraws: usize,
    /// Trials asked for (subjects × postures × trials).
    pub trials_requested: usize,
    /// Trials written.
    pub trials_written: usize,
    /// Solver calls made in total.
    pub solves: usize,
    /// Trials accepted per solver name.
    pub accepted_by: BTreeMap<String, usize>,
    /// Trials that needed the fallback solver.
    pub fallback_trials: usize,
    /// Trials that needed more than one duration draw.
    pub redrawn_trials: usize,
    /// Trials with at least one noise redraw (see [`MAX_NOISE_DRAWS`]).
    pub noise_redrawn_trials: usize,
    /// The trials left out.
    pub failed: Vec<FailedTrial>,
    /// Largest terminal fingertip error `|x_hand(T) − target|` of the written trials (m).
    pub max_terminal_error: f64,
    /// Largest terminal speed `‖v_T‖∞` of the written trials (rad/s).
    pub max_terminal_speed: f64,
    /// Feature names (columns of `mean_shares`).
    pub features: Vec<String>,
    /// Mean share of each feature in the ground-truth cost over the written trials
    /// (`Σ_s W_si Φ_si / Σ W∘Φ`, see [`WeightSchedule::shares`]).
    pub mean_shares: Vec<f64>,
    /// Wall time of the whole simulation (s). Not written to disk (the files are deterministic).
    pub seconds: f64,
    /// Wall time per requested trial (s).
    pub seconds_per_trial: f64,
}

impl SimulationSummary {
    /// A summary of nothing done yet: `subjects` subjects, `requested` trials asked for, the
    /// `features`' shares at zero.
    fn empty(out: &Path, subjects: usize, requested: usize, features: &[String]) -> Self {
        SimulationSummary {
            out: out.to_path_buf(),
            subjects,
            subject_redraws: 0,
            trials_requested: requested,
            trials_written: 0,
            solves: 0,
            accepted_by: BTreeMap::new(),
            fallback_trials: 0,
            redrawn_trials: 0,
            noise_redrawn_trials: 0,
            failed: Vec::new(),
            max_terminal_error: 0.0,
            max_terminal_speed: 0.0,
            features: features.to_vec(),
            mean_shares: vec![0.0; features.len()],
            seconds: 0.0,
            seconds_per_trial: 0.0,
        }
    }
}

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
    /// [`MAX_NOISE_DRAWS`]).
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
/// reaching study's [`TruthIndex`] or a study task's [`task::TaskTruthIndex`]).
pub fn read_truth_trials(dir: &Path) -> Result<Vec<TruthTrial>, DataError> {
    #[derive(Deserialize)]
    struct Trials {
        trials: Vec<TruthTrial>,
    }
    read_json::<Trials>(&dir.join(TRUTH_DIR).join(TRUTH_INDEX_FILE)).map(|t| t.trials)
}

/// The per-window feature totals `Φ_si` (N_w × n_f) of a truth trajectory file of either kind
/// ([`TruthTrajectory`], [`task::TaskTrajectory`]).
pub fn read_feature_totals(path: &Path) -> Result<Vec<Vec<f64>>, DataError> {
    #[derive(Deserialize)]
    struct Totals {
        feature_totals: Vec<Vec<f64>>,
    }
    read_json::<Totals>(path).map(|t| t.feature_totals)
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, DataError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| DataError::read(&file, e))?;
    serde_json::from_str(&text)
        .map_err(|e| DataError::invalid(&file, Location::Line(e.line()), "json", e.to_string()))
}

// ---------------------------------------------------------------------------------------------
// Random numbers

/// Independent random streams.
#[derive(Clone, Copy)]
enum Stream {
    Subject = 1,
    SubjectWeights = 2,
    TrialWeights = 3,
    Duration = 4,
    MarkerNoise = 5,
    JointNoise = 6,
    Mismatch = 7,
}

fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The generator of `stream` for the indices `ids` (subject, posture, trial).
fn stream_rng(seed: u64, stream: Stream, ids: &[usize]) -> StdRng {
    let mut h = splitmix64(seed ^ splitmix64(stream as u64));
    for &id in ids {
        h = splitmix64(h ^ splitmix64(id as u64 + 0x1234_5678));
    }
    StdRng::seed_from_u64(h)
}

/// A standard normal draw (Box–Muller).
fn standard_normal(rng: &mut StdRng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (TAU * u2).cos()
}

/// A standard normal draw truncated at ±`limit` (redrawn beyond).
fn truncated_normal(rng: &mut StdRng, limit: f64) -> f64 {
    loop {
        let z = standard_normal(rng);
        if z.abs() <= limit {
            return z;
        }
    }
}

/// `U(lo, hi)`; `lo` when the range is empty.
fn uniform(rng: &mut StdRng, lo: f64, hi: f64) -> f64 {
    if hi > lo {
        rng.random_range(lo..hi)
    } else {
        lo
    }
}

// ---------------------------------------------------------------------------------------------
// Subjects

struct SubjectDraw {
    truth: TruthSubject,
    /// The arm that makes the reaches: the true arm under a mismatch, else the manifest's.
    model: Arc<Model>,
    /// Segment lengths of `model` (markers and the fingertip are where the true arm puts them).
    lengths: SegmentLengths,
    /// The true arm's URDF text, written to `truth/robots/<id>.urdf` (under a mismatch).
    urdf: Option<String>,
    schedule: WeightSchedule,
}

fn subject_id(s: usize, n: usize) -> String {
    let width = n.to_string().len().max(2);
    format!("S{:0width$}", s + 1)
}

fn draw_subject(
    config: &SimulationConfig,
    s: usize,
    limits: ([f64; 2], [f64; 2]),
    profile: &WeightSchedule,
) -> Result<SubjectDraw, DataError> {
    let id = subject_id(s, config.subjects);
    let d = &config.anthropometrics;
    let mut rng = stream_rng(config.seed, Stream::Subject, &[s]);
    let mut mrng = stream_rng(config.seed, Stream::Mismatch, &[s]);
    let mut last = String::new();
    for redraws in 0..MAX_SUBJECT_DRAWS {
        let male = rng.random::<f64>() < d.male_fraction;
        let (sex, st) = if male {
            (Sex::Male, d.male_stature)
        } else {
            (Sex::Female, d.female_stature)
        };
        let stature = st.mean + st.sd * truncated_normal(&mut rng, d.truncation);
        let bmi = d.bmi_mean + d.bmi_sd * truncated_normal(&mut rng, d.truncation);
        let mut len = [0.0; 3];
        for (l, c) in len.iter_mut().zip(d.length_fractions) {
            *l = c * stature * (1.0 + d.length_cv * truncated_normal(&mut rng, d.truncation));
        }
        let arm = ArmAnthropometrics {
            sex,
            body_mass: bmi * stature * stature,
            upper_arm: len[0],
            forearm: len[1],
            hand: len[2],
        };
        if let Err(e) = arm.validate() {
            last = e.to_string();
            continue;
        }
        let lengths = SegmentLengths {
            upper_arm: len[0],
            forearm: len[1],
            hand: len[2],
        };
        // The bar is placed from the manifest's (measured) arm; the true arm must reach it too.
        let target = config.target_fraction * lengths.total();
        let mismatch = if config.mismatch.is_active() {
            let factors = config
                .mismatch
                .draw(|| truncated_normal(&mut mrng, d.truncation));
            Some(TrueArm::build(&id, &arm, factors)?)
        } else {
            None
        };
        let true_lengths = match &mismatch {
            Some((t, _)) => SegmentLengths {
                upper_arm: t.lengths[0],
                forearm: t.lengths[1],
                hand: t.lengths[2],
            },
            None => lengths,
        };
        let check = config.postures.iter().find_map(|p| {
            check_posture(p.q0, &lengths, target, limits.0, limits.1)
                .and_then(|()| check_posture(p.q0, &true_lengths, target, limits.0, limits.1))
                .err()
                .map(|e| format!("posture {}: {e}", p.label))
        });
        if let Some(reason) = check {
            last = reason;
            continue;
        }
        let (model, true_arm, urdf) = match mismatch {
            Some((truth, params)) => {
                let text = TrueArm::urdf_text(&id, &params);
                let model = parse_urdf(&text, &truth.urdf)
                    .map_err(|e| config_error("mismatch", e.to_string()))?;
                (model, Some(truth), Some(text))
            }
            None => (
                human_arm_model(&arm)
                    .map_err(|e| config_error("anthropometrics", e.to_string()))?,
                None,
                None,
            ),
        };
        let mut wrng = stream_rng(config.seed, Stream::SubjectWeights, &[s]);
        let factors: Vec<f64> = (0..profile.n_features())
            .map(|_| (config.subject_weight_sigma * standard_normal(&mut wrng)).exp())
            .collect();
        let schedule = WeightSchedule {
            features: profile.features.clone(),
            windows: profile
                .windows
                .iter()
                .map(|row| row.iter().zip(&factors).map(|(w, a)| w * a).collect())
                .collect(),
        };
        return Ok(SubjectDraw {
            truth: TruthSubject {
                id: id.clone(),
                arm,
                stature,
                bmi,
                target,
                redraws,
                weight_factors: factors,
                weights: format!("{TRUTH_DIR}/{id}/weights.json"),
                true_arm,
            },
            model: Arc::new(model),
            lengths: true_lengths,
            urdf,
            schedule,
        });
    }
    Err(config_error(
        "anthropometrics",
        format!(
            "subject {id}: no draw in {MAX_SUBJECT_DRAWS} suits every start posture (last: {last})"
        ),
    ))
}

// ---------------------------------------------------------------------------------------------
// Trials

/// Shared, read-only state of the trial workers.
struct Shared<'a> {
    config: &'a SimulationConfig,
    dir: &'a Path,
    subjects: Vec<SubjectDraw>,
    solvers: Vec<Box<dyn OcpSolver>>,
}

struct TrialDone {
    truth: TruthTrial,
    terminal_error: f64,
    terminal_speed: f64,
    shares: Vec<f64>,
    fallback: bool,
}

enum Outcome {
    Done(Box<TrialDone>),
    Failed(FailedTrial),
    Io(DataError),
}

/// The reaching DOC of one trial on the subject's model.
fn build_problem(
    model: &Arc<Model>,
    dt: f64,
    q0: [f64; 2],
    target: f64,
    weights: &WeightSchedule,
    horizon: usize,
    energy_epsilon: f64,
) -> Result<OcpProblem, String> {
    let dynamics: Arc<dyn Dynamics> = Arc::new(
        RigidBodyDynamics::new(model.clone(), dt, Integrator::SemiImplicitEuler)
            .map_err(|e| e.to_string())?,
    );
    let mut features = FeatureSet::reaching_study();
    if let Some(i) = features.names().iter().position(|n| n == "energy") {
        features.features[i] = Box::new(Energy {
            epsilon: energy_epsilon,
        });
    }
    features.prepare(model).map_err(|e| e.to_string())?;
    let frame_id = model.frame_id("hand").map_err(|e| e.to_string())?;
    let target = TerminalConstraint::coordinate("hand", frame_id, 0, target, true);
    let bounds = Bounds {
        q_lower: model.lower_position_limit(),
        q_upper: model.upper_position_limit(),
        v_max: model.velocity_limit(),
        tau_max: model.effort_limit(),
    };
    OcpProblem::new(
        dynamics,
        features,
        weights.clone(),
        horizon,
        q0.to_vec(),
        target,
        bounds,
    )
    .map_err(|e| e.to_string())
}

/// Terminal fingertip error (m) and speed (rad/s) of a solution, or why it is rejected.
fn check_solution(
    model: &Model,
    problem: &OcpProblem,
    solution: &OcpSolution,
) -> Result<(f64, f64), String> {
    if solution.status != SolveStatus::Converged {
        return Err(format!(
            "status {:?} after {} iterations",
            solution.status, solution.iterations
        ));
    }
    let xs = &solution.trajectory.xs;
    let us = &solution.trajectory.us;
    if xs.len() != problem.horizon + 1 || us.len() != problem.horizon {
        return Err("the solution has the wrong number of knots".into());
    }
    let finite = xs.iter().chain(us).all(|x| x.iter().all(|v| v.is_finite()));
    if !finite {
        return Err("the solution is not finite".into());
    }
    let x_t = xs[problem.horizon].as_slice();
    let mut data = Data::<f64>::new(model);
    model.forward_kinematics(&mut data, &x_t[..2]);
    let hand_x = model.frame_position(&data, problem.target.frame_id)[0];
    let err = (hand_x - problem.target.values[0]).abs();
    let speed = x_t[2].abs().max(x_t[3].abs());
    if !(err <= ACCEPT_TOLERANCE && speed <= ACCEPT_TOLERANCE) {
        return Err(format!(
            "terminal error {err:.3e} m, terminal speed {speed:.3e} rad/s"
        ));
    }
    Ok((err, speed))
}

/// An accepted solve of [`solve_drawing_durations`].
struct Accepted {
    problem: OcpProblem,
    solution: OcpSolution,
    /// Index of the accepting solver.
    solver: usize,
    /// True when the first solver failed and the other one was accepted.
    fallback: bool,
    /// Duration draws made.
    draws: usize,
    terminal_error: f64,
    terminal_speed: f64,
    /// Solver calls made.
    solves: usize,
}

/// The solve of one trial: at most `max_draws` durations drawn by `duration` (s), each made
/// into `T = max(round(duration / dt), min_knots)` knots and a problem by `build`, each problem
/// tried with the solver named `primary` and then the other one; the first solution `check`
/// accepts (returning its terminal error and speed) is kept. On failure: the solver calls made
/// and why the last draw failed.
#[allow(clippy::too_many_arguments)]
fn solve_drawing_durations(
    solvers: &[Box<dyn OcpSolver>],
    primary: &str,
    max_draws: usize,
    mut duration: impl FnMut() -> f64,
    dt: f64,
    min_knots: usize,
    build: impl Fn(usize) -> Result<OcpProblem, String>,
    check: impl Fn(&OcpProblem, &OcpSolution) -> Result<(f64, f64), String>,
) -> Result<Accepted, (usize, String)> {
    let first = solvers
        .iter()
        .position(|x| x.name() == primary)
        .unwrap_or(0);
    let order: Vec<usize> = std::iter::once(first)
        .chain((0..solvers.len()).filter(|&i| i != first))
        .collect();
    let mut solves = 0;
    let mut reason = String::from("no duration drawn");
    for draw in 0..max_draws {
        let horizon = ((duration() / dt).round() as usize).max(min_knots);
        let problem = match build(horizon) {
            Ok(p) => p,
            Err(e) => {
                reason = format!("problem: {e}");
                continue;
            }
        };
        let mut failures = Vec::new();
        for (attempt, &si) in order.iter().enumerate() {
            let solver = &solvers[si];
            solves += 1;
            let solution = solver.solve(&problem, None, &mut |_| {});
            match check(&problem, &solution) {
                Ok((terminal_error, terminal_speed)) => {
                    return Ok(Accepted {
                        problem,
                        solution,
                        solver: si,
                        fallback: attempt > 0,
                        draws: draw + 1,
                        terminal_error,
                        terminal_speed,
                        solves,
                    })
                }
                Err(e) => failures.push(format!("{}: {e}", solver.name())),
            }
        }
        reason = format!(
            "on a {:.2} s movement (T = {horizon}), {}",
            horizon as f64 * dt,
            failures.join("; ")
        );
    }
    Err((solves, reason))
}

fn trial_file(subject: &str, posture: &str, trial: u32, width: usize) -> String {
    format!("{subject}/{posture}_{trial:0width$}")
}

/// Simulates one trial and writes its files; never panics on a solver failure.
fn run_trial(shared: &Shared, s: usize, p: usize, t: usize) -> Outcome {
    let config = shared.config;
    let subject = &shared.subjects[s];
    let posture = &config.postures[p];
    let id = &subject.truth.id;
    let trial = (t + 1) as u32;
    let width = config.trials.to_string().len().max(2);
    let stem = trial_file(id, &posture.label, trial, width);

    // Ground-truth weights: the subject's schedule times per-weight log-normal factors.
    let mut wrng = stream_rng(config.seed, Stream::TrialWeights, &[s, p, t]);
    let weights = WeightSchedule {
        features: subject.schedule.features.clone(),
        windows: subject
            .schedule
            .windows
            .iter()
            .map(|row| {
                row.iter()
                    .map(|w| w * (config.trial_weight_sigma * standard_normal(&mut wrng)).exp())
                    .collect()
            })
            .collect(),
    };

    let mut drng = stream_rng(config.seed, Stream::Duration, &[s, p, t]);
    let [lo, hi] = config.duration_range;
    let attempt = solve_drawing_durations(
        &shared.solvers,
        &config.solver,
        config.max_duration_draws,
        || uniform(&mut drng, lo, hi),
        config.dt,
        config.n_windows,
        |horizon| {
            build_problem(
                &subject.model,
                config.dt,
                posture.q0,
                subject.truth.target,
                &weights,
                horizon,
                config.energy_epsilon,
            )
        },
        |problem, solution| check_solution(&subject.model, problem, solution),
    );
    let Accepted {
        problem,
        solution,
        solver: si,
        fallback,
        draws,
        terminal_error,
        terminal_speed,
        solves,
    } = match attempt {
        Ok(a) => a,
        Err((solves, reason)) => {
            return Outcome::Failed(FailedTrial {
                subject: id.clone(),
                posture: posture.label.clone(),
                trial,
                solves,
                reason,
            })
        }
    };

    // The noiseless trajectory.
    let horizon = problem.horizon;
    let dt = config.dt;
    let xs: Vec<Vec<f64>> = solution
        .trajectory
        .xs
        .iter()
        .map(|x| x.as_slice().to_vec())
        .collect();
    let us: Vec<Vec<f64>> = solution
        .trajectory
        .us
        .iter()
        .map(|u| u.as_slice().to_vec())
        .collect();
    let q: Vec<[f64; 2]> = xs.iter().map(|x| [x[0], x[1]]).collect();
    let v: Vec<[f64; 2]> = xs.iter().map(|x| [x[2], x[3]]).collect();
    let u: Vec<[f64; 2]> = us.iter().map(|u| [u[0], u[1]]).collect();
    let n_pre = (config.rest_before / dt).round() as usize;
    let n_post = (config.rest_after / dt).round() as usize;
    let clock = |i: usize| (i as f64 * dt * 1e9).round() / 1e9;
    let totals = match problem.features.totals(
        &subject.model,
        dt,
        &xs,
        &us,
        &problem.u_init,
        weights.n_windows(),
    ) {
        Ok(t) => t.per_window,
        Err(e) => {
            return Outcome::Failed(FailedTrial {
                subject: id.clone(),
                posture: posture.label.clone(),
                trial,
                solves,
                reason: format!("feature totals: {e}"),
            })
        }
    };
    let shares = weights.shares(&totals);
    let truth_traj = TruthTrajectory {
        subject: id.clone(),
        posture: posture.label.clone(),
        trial,
        dt,
        horizon,
        onset: clock(n_pre),
        q0: posture.q0,
        target: subject.truth.target,
        time: (0..=horizon).map(|k| clock(n_pre + k)).collect(),
        q: q.clone(),
        v,
        u,
        u_init: [problem.u_init[0], problem.u_init[1]],
        cost: weights.cost(&totals),
        feature_totals: totals
            .row_iter()
            .map(|r| r.iter().copied().collect())
            .collect(),
        shares: shares.clone(),
        terminal_hand_x: {
            let l = &subject.lengths;
            hand_position(q[horizon], l.upper_arm, l.l2())[0]
        },
        solver: shared.solvers[si].name().to_string(),
        iterations: solution.iterations,
    };

    // The recordings: rest, movement, rest; then noise.
    let mut q_true: Vec<[f64; 2]> = Vec::with_capacity(n_pre + horizon + 1 + n_post);
    q_true.extend(std::iter::repeat_n(q[0], n_pre));
    q_true.extend_from_slice(&q);
    q_true.extend(std::iter::repeat_n(q[horizon], n_post));
    let time: Vec<f64> = (0..q_true.len()).map(clock).collect();
    let lengths = subject.lengths;
    let rest = (n_pre, n_pre + horizon);
    let (write_markers, write_joints) = match config.format {
        OutputFormat::Markers => (true, false),
        OutputFormat::Joints => (false, true),
        OutputFormat::Both => (true, true),
    };
    let entry = |file: String, kind| TrialEntry {
        subject: id.clone(),
        posture: posture.label.clone(),
        trial,
        file,
        kind,
        target: None,
    };
    // Each recording's noise is redrawn until the pipeline finds the movement in it.
    let pipeline_subject = Subject {
        id: id.clone(),
        arm: Some(subject.truth.arm),
        target: subject.truth.target,
        sources: [LengthSource::Manifest; 4],
    };
    let mut noise_draws = 0;
    let mut passes = |rec: &Recording, kind: TrialKind| {
        noise_draws += 1;
        let e = entry(format!("{stem}.csv"), kind);
        process_recording(rec, &pipeline_subject, &e, &e.file, &config.pipeline).map(|_| ())
    };
    let mut markers = None;
    let mut joints = None;
    let mut last_error = None;
    for attempt in 0..MAX_NOISE_DRAWS {
        if !write_markers || markers.is_some() {
            break;
        }
        let mut rng = stream_rng(config.seed, Stream::MarkerNoise, &[s, p, t, attempt]);
        let q_markers = if config.noise.marker_drift {
            let drift = joint_drift(&time, rest, &config.noise, &mut rng);
            q_true
                .iter()
                .enumerate()
                .map(|(i, q)| [q[0] + drift[0][i], q[1] + drift[1][i]])
                .collect()
        } else {
            q_true.clone()
        };
        let rec = Recording::Markers(noisy_markers(
            &time,
            &q_markers,
            &lengths,
            config.shoulder_position,
            config.noise.marker_mm / 1000.0,
            &mut rng,
        ));
        match passes(&rec, TrialKind::Markers) {
            Ok(()) => markers = Some(rec),
            Err(e) => last_error = Some(e),
        }
    }
    for attempt in 0..MAX_NOISE_DRAWS {
        if !write_joints || joints.is_some() {
            break;
        }
        let mut rng = stream_rng(config.seed, Stream::JointNoise, &[s, p, t, attempt]);
        let rec = Recording::Joints(noisy_joints(&time, &q_true, rest, &config.noise, &mut rng));
        match passes(&rec, TrialKind::Joints) {
            Ok(()) => joints = Some(rec),
            Err(e) => last_error = Some(e),
        }
    }
    if (write_markers && markers.is_none()) || (write_joints && joints.is_none()) {
        return Outcome::Failed(FailedTrial {
            subject: id.clone(),
            posture: posture.label.clone(),
            trial,
            solves,
            reason: format!(
                "the pipeline found no movement in {MAX_NOISE_DRAWS} noise draws: {}",
                last_error.map(|e| e.to_string()).unwrap_or_default()
            ),
        });
    }
    let noise_redraws = noise_draws - write_markers as usize - write_joints as usize;

    // Files.
    let markers_cfg = MarkerConfig::default();
    let mut truth = TruthTrial {
        subject: id.clone(),
        posture: posture.label.clone(),
        trial,
        markers: None,
        joints: None,
        weights: format!("{TRUTH_DIR}/{stem}.weights.json"),
        trajectory: format!("{TRUTH_DIR}/{stem}.trajectory.json"),
        duration: horizon as f64 * dt,
        horizon,
        solver: shared.solvers[si].name().to_string(),
        solves,
        duration_draws: draws,
        noise_redraws,
    };
    let result = (|| -> Result<(), DataError> {
        if let Some(rec) = &markers {
            let e = entry(format!("{stem}.csv"), TrialKind::Markers);
            write_trial(shared.dir, &e, rec, &markers_cfg)?;
            truth.markers = Some(e.file);
        }
        if let Some(rec) = &joints {
            let (base, rel) = match config.format {
                OutputFormat::Joints => (shared.dir.to_path_buf(), String::new()),
                _ => (shared.dir.join(JOINTS_DIR), format!("{JOINTS_DIR}/")),
            };
            let e = entry(format!("{stem}.csv"), TrialKind::Joints);
            write_trial(&base, &e, rec, &markers_cfg)?;
            truth.joints = Some(format!("{rel}{}", e.file));
        }
        write_json(&shared.dir.join(&truth.weights), &weights)?;
        write_json(&shared.dir.join(&truth.trajectory), &truth_traj)?;
        Ok(())
    })();
    match result {
        Ok(()) => Outcome::Done(Box::new(TrialDone {
            truth,
            terminal_error,
            terminal_speed,
            shares,
            fallback,
        })),
        Err(e) => Outcome::Io(e),
    }
}

/// Marker samples of the planar arm following `q` with the shoulder at `shoulder` (m), plus
/// `N(0, sigma)` (m) on every coordinate of every marker.
fn noisy_markers(
    time: &[f64],
    q: &[[f64; 2]],
    lengths: &SegmentLengths,
    shoulder: [f64; 3],
    sigma: f64,
    rng: &mut StdRng,
) -> MarkerSamples {
    let mut m = markers_from_joints(time, q, lengths, shoulder);
    let mut jitter = |pts: &mut Vec<[f64; 3]>| {
        for pt in pts.iter_mut() {
            for c in pt.iter_mut() {
                *c += sigma * standard_normal(rng);
            }
        }
    };
    jitter(&mut m.shoulder);
    jitter(&mut m.elbow);
    jitter(&mut m.wrist);
    if let Some(f) = m.finger.as_mut() {
        jitter(f);
    }
    m
}

/// Joint angles `q + δ(t) + e(t)` per joint (see [`NoiseConfig`]): the drift `δ` of
/// [`NoiseConfig::drift`] and white noise `e ~ N(0, σ_w)`, with `σ_w` =
/// [`NoiseConfig::rest_white_deg`] (when given) at the samples outside `rest = (first, last)`
/// (the movement's first and last sample), `joint_white_deg` elsewhere. Degrees converted to
/// radians. The sinusoid draws `(f, φ)` per joint, then the white noise sample by sample; the
/// spline draws its knots per joint first.
fn noisy_joints(
    time: &[f64],
    q: &[[f64; 2]],
    rest: (usize, usize),
    noise: &NoiseConfig,
    rng: &mut StdRng,
) -> JointSamples {
    let white = noise.joint_white_deg.to_radians();
    let rest_white = noise.rest_white_deg.map_or(white, f64::to_radians);
    let drift = joint_drift(time, rest, noise, rng);
    let q = q
        .iter()
        .enumerate()
        .map(|(i, qi)| {
            let sd = if i < rest.0 || i > rest.1 {
                rest_white
            } else {
                white
            };
            let mut out = *qi;
            for (j, o) in out.iter_mut().enumerate() {
                *o += drift[j][i] + sd * standard_normal(rng);
            }
            out.to_vec()
        })
        .collect();
    JointSamples {
        time: time.to_vec(),
        q,
        v: None,
    }
}

/// The drift `δ(t)` of [`NoiseConfig::drift`] per joint at every sample of `time` (rad;
/// `rest = (first, last)`: the movement's first and last sample). The sinusoid draws `(f, φ)`
/// per joint; the spline draws its knots per joint.
fn joint_drift(
    time: &[f64],
    rest: (usize, usize),
    noise: &NoiseConfig,
    rng: &mut StdRng,
) -> [Vec<f64>; 2] {
    let amp = noise.joint_drift_deg.to_radians();
    match noise.drift {
        DriftModel::Sinusoid => {
            let [flo, fhi] = noise.drift_frequency_hz;
            let params: Vec<(f64, f64)> = (0..2)
                .map(|_| (uniform(rng, flo, fhi), uniform(rng, 0.0, TAU)))
                .collect();
            std::array::from_fn(|j| {
                let (f, phase) = params[j];
                time.iter()
                    .map(|&t| amp * (TAU * f * t + phase).sin())
                    .collect()
            })
        }
        DriftModel::Spline => {
            // Over the movement only: the rests hold the drift of its first and last sample.
            let at = |i: usize| time.get(i.min(time.len().saturating_sub(1))).copied();
            let (t0, t1) = (at(rest.0).unwrap_or(0.0), at(rest.1).unwrap_or(0.0));
            let intervals = (((t1 - t0) / noise.drift_knot_spacing_s).round() as usize).max(1);
            let knots: Vec<f64> = (0..=intervals)
                .map(|i| t0 + (t1 - t0) * i as f64 / intervals as f64)
                .collect();
            if t1 > t0 {
                std::array::from_fn(|_| {
                    let y: Vec<f64> = knots.iter().map(|_| amp * standard_normal(rng)).collect();
                    natural_cubic_spline(&knots, &y, time)
                })
            } else {
                std::array::from_fn(|_| vec![amp * standard_normal(rng); time.len()])
            }
        }
    }
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), DataError> {
    let file = path.display().to_string();
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|e| DataError::write(&file, e))?;
    }
    let mut text = serde_json::to_string_pretty(value)
        .map_err(|e| DataError::write(&file, std::io::Error::other(e.to_string())))?;
    text.push('\n');
    std::fs::write(path, text).map_err(|e| DataError::write(&file, e))
}

fn write_text(path: &Path, text: &str) -> Result<(), DataError> {
    let file = path.display().to_string();
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|e| DataError::write(&file, e))?;
    }
    std::fs::write(path, text).map_err(|e| DataError::write(&file, e))
}

// ---------------------------------------------------------------------------------------------
// The simulation

/// Simulates a Berret-protocol dataset (module documentation) into `out`, calling
/// `progress(done, total)` on the calling thread after each trial.
///
/// `config` is validated first. `out` must not exist, or be an empty folder, unless
/// `options.overwrite`; the dataset is built in a temporary folder beside `out` and renamed to
/// `out` only when complete, so `out` holds a whole dataset or nothing new. Trials run in
/// parallel on `options.jobs` threads; the files do not depend on the thread count. Trials
/// whose solves all fail are left out and reported in the summary; it is an error only when
/// no trial succeeds.
pub fn simulate(
    config: &SimulationConfig,
    out: &Path,
    options: &SimulateOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<SimulationSummary, DataError> {
    let start = Instant::now();
    config.validate()?;
    write_whole(out, options, start, |tmp| {
        generate(config, tmp, options, progress)
    })
}

/// Builds a dataset with `build` in a temporary folder beside `out` and renames it to `out`
/// when complete (`out` must not exist or be empty unless `options.overwrite`; an existing
/// folder is moved aside and removed only once the new one is in place). The summary's `out`
/// and wall times are set from `start`.
fn write_whole(
    out: &Path,
    options: &SimulateOptions,
    start: Instant,
    build: impl FnOnce(&Path) -> Result<SimulationSummary, DataError>,
) -> Result<SimulationSummary, DataError> {
    let out_file = out.display().to_string();
    if out.exists() {
        if !out.is_dir() {
            return Err(DataError::invalid(
                &out_file,
                Location::File,
                "out",
                "exists and is not a folder",
            ));
        }
        let empty = out
            .read_dir()
            .map(|mut d| d.next().is_none())
            .map_err(|e| DataError::read(&out_file, e))?;
        if !empty && !options.overwrite {
            return Err(DataError::invalid(
                &out_file,
                Location::File,
                "out",
                "exists and is not an empty folder (use --force to replace it)",
            ));
        }
    }
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .ok_or_else(|| DataError::invalid(&out_file, Location::File, "out", "not a folder name"))?;
    let parent = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&parent)
        .map_err(|e| DataError::write(parent.display().to_string(), e))?;
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    let tmp = parent.join(format!(".{name}.tmp-{}-{stamp}", std::process::id()));
    std::fs::create_dir(&tmp).map_err(|e| DataError::write(tmp.display().to_string(), e))?;

    let result = build(&tmp);
    let mut summary = match result {
        Ok(s) => s,
        Err(e) => {
            let _ = std::fs::remove_dir_all(&tmp);
            return Err(e);
        }
    };
    // Install: an existing folder is moved aside first and removed once the new one is in place.
    let old = parent.join(format!(".{name}.old-{}-{stamp}", std::process::id()));
    let had_old = out.exists();
    let install = (|| -> std::io::Result<()> {
        if had_old {
            std::fs::rename(out, &old)?;
        }
        if let Err(e) = std::fs::rename(&tmp, out) {
            if had_old {
                let _ = std::fs::rename(&old, out);
            }
            return Err(e);
        }
        if had_old {
            let _ = std::fs::remove_dir_all(&old);
        }
        Ok(())
    })();
    if let Err(e) = install {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(DataError::write(&out_file, e));
    }
    summary.out = out.to_path_buf();
    summary.seconds = start.elapsed().as_secs_f64();
    summary.seconds_per_trial = summary.seconds / summary.trials_requested.max(1) as f64;
    Ok(summary)
}

/// Runs `run(i)` for every job `i < n` on `threads` worker threads (0: one per CPU), calling
/// `progress(done, n)` on the calling thread after each job; a job that panics becomes
/// `panicked(i, message)`. The outcomes in job order (independent of the thread count).
fn run_parallel<O: Send>(
    n: usize,
    threads: usize,
    progress: &mut dyn FnMut(usize, usize),
    run: impl Fn(usize) -> O + Sync,
    panicked: impl Fn(usize, String) -> O + Sync,
) -> Result<Vec<O>, DataError> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| config_error("jobs", e.to_string()))?;
    let (tx, rx) = std::sync::mpsc::channel::<()>();
    std::thread::scope(|scope| {
        let (run, panicked, pool) = (&run, &panicked, &pool);
        let worker = scope.spawn(move || {
            pool.install(|| {
                (0..n)
                    .into_par_iter()
                    .map_with(tx, |tx, i| {
                        let outcome =
                            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run(i)))
                                .unwrap_or_else(|panic| {
                                    let what = panic
                                        .downcast_ref::<&str>()
                                        .map(|s| s.to_string())
                                        .or_else(|| panic.downcast_ref::<String>().cloned())
                                        .unwrap_or_else(|| "unknown panic".into());
                                    panicked(i, what)
                                });
                        let _ = tx.send(());
                        outcome
                    })
                    .collect::<Vec<_>>()
            })
        });
        let mut done = 0;
        for () in rx.iter() {
            done += 1;
            progress(done, n);
        }
        worker.join()
    })
    .map_err(|_| config_error("simulate", "a worker thread failed"))
}

/// Folds the trial outcomes (in job order) into `summary` (counts, largest terminal errors,
/// mean cost shares, failures): the summary and the written trials. An I/O error of a trial is
/// returned; it is an error too when no trial was simulated.
fn gather(
    outcomes: Vec<Outcome>,
    mut summary: SimulationSummary,
) -> Result<(SimulationSummary, Vec<TruthTrial>), DataError> {
    let mut trials = Vec::new();
    let mut failed = Vec::new();
    for outcome in outcomes {
        match outcome {
            Outcome::Io(e) => return Err(e),
            Outcome::Failed(f) => {
                summary.solves += f.solves;
                failed.push(f);
            }
            Outcome::Done(d) => {
                summary.solves += d.truth.solves;
                *summary
                    .accepted_by
                    .entry(d.truth.solver.clone())
                    .or_insert(0) += 1;
                summary.fallback_trials += d.fallback as usize;
                summary.redrawn_trials += (d.truth.duration_draws > 1) as usize;
                summary.noise_redrawn_trials += (d.truth.noise_redraws > 0) as usize;
                summary.max_terminal_error = summary.max_terminal_error.max(d.terminal_error);
                summary.max_terminal_speed = summary.max_terminal_speed.max(d.terminal_speed);
                for (m, s) in summary.mean_shares.iter_mut().zip(&d.shares) {
                    *m += s;
                }
                trials.push(d.truth);
            }
        }
    }
    summary.trials_written = trials.len();
    if trials.is_empty() {
        let first = failed.first().map(|f| f.reason.clone()).unwrap_or_default();
        return Err(config_error(
            "simulate",
            format!("no trial could be simulated (first failure: {first})"),
        ));
    }
    for m in summary.mean_shares.iter_mut() {
        *m /= trials.len() as f64;
    }
    summary.failed = failed;
    Ok((summary, trials))
}

/// Draws the subjects, runs the trials and writes everything into `dir`.
fn generate(
    config: &SimulationConfig,
    dir: &Path,
    options: &SimulateOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<SimulationSummary, DataError> {
    let profile = config.profile_schedule();
    let features = FeatureSet::reaching_study().names();
    // The joint limits of the generated arm do not depend on the anthropometrics.
    let reference = human_arm_model(&ArmAnthropometrics {
        sex: Sex::Male,
        body_mass: 70.0,
        upper_arm: 0.3,
        forearm: 0.26,
        hand: 0.19,
    })
    .map_err(|e| config_error("anthropometrics", e.to_string()))?;
    let (lo, hi) = (
        reference.lower_position_limit(),
        reference.upper_position_limit(),
    );
    let limits = ([lo[0], lo[1]], [hi[0], hi[1]]);
    let subjects = (0..config.subjects)
        .map(|s| draw_subject(config, s, limits, &profile))
        .collect::<Result<Vec<_>, _>>()?;
    let mut solvers = Vec::new();
    for name in SOLVER_NAMES {
        solvers.push(solver_by_name(name).map_err(|e| config_error("solver", e))?);
    }
    let shared = Shared {
        config,
        dir,
        subjects,
        solvers,
    };

    let jobs: Vec<(usize, usize, usize)> = (0..config.subjects)
        .flat_map(|s| {
            (0..config.postures.len()).flat_map(move |p| (0..config.trials).map(move |t| (s, p, t)))
        })
        .collect();
    let total = jobs.len();
    let outcomes = run_parallel(
        total,
        options.jobs,
        progress,
        |i| {
            let (s, p, t) = jobs[i];
            run_trial(&shared, s, p, t)
        },
        |i, what| {
            let (s, p, t) = jobs[i];
            Outcome::Failed(FailedTrial {
                subject: shared.subjects[s].truth.id.clone(),
                posture: shared.config.postures[p].label.clone(),
                trial: (t + 1) as u32,
                solves: 0,
                reason: format!("internal error: {what}"),
            })
        },
    )?;

    // Gather, in job order.
    let (summary, trials) = gather(
        outcomes,
        SimulationSummary {
            subject_redraws: shared.subjects.iter().map(|s| s.truth.redraws).sum(),
            ..SimulationSummary::empty(dir, config.subjects, total, &features)
        },
    )?;
    let failed = summary.failed.clone();

    // Manifests.
    let subject_entries: Vec<SubjectEntry> = shared
        .subjects
        .iter()
        .map(|s| SubjectEntry {
            id: s.truth.id.clone(),
            sex: Some(s.truth.arm.sex),
            body_mass: Some(s.truth.arm.body_mass),
            upper_arm: Some(s.truth.arm.upper_arm),
            forearm: Some(s.truth.arm.forearm),
            hand: Some(s.truth.arm.hand),
            target: Some(s.truth.target),
        })
        .collect();
    let manifest_of = |kind: TrialKind, prefix: &str| Manifest {
        pipeline: config.pipeline.clone(),
        subjects: subject_entries.clone(),
        trials: trials
            .iter()
            .filter_map(|t| {
                let file = match kind {
                    TrialKind::Markers => t.markers.clone()?,
                    _ => t.joints.clone()?,
                };
                Some(TrialEntry {
                    subject: t.subject.clone(),
                    posture: t.posture.clone(),
                    trial: t.trial,
                    file: file.strip_prefix(prefix).unwrap_or(&file).to_string(),
                    kind,
                    target: None,
                })
            })
            .collect(),
        ..Default::default()
    };

    let manifests: Vec<(Manifest, PathBuf)> = match config.format {
        OutputFormat::Markers => vec![(manifest_of(TrialKind::Markers, ""), dir.to_path_buf())],
        OutputFormat::Joints => vec![(manifest_of(TrialKind::Joints, ""), dir.to_path_buf())],
        OutputFormat::Both => vec![
            (
                manifest_of(TrialKind::Joints, &format!("{JOINTS_DIR}/")),
                dir.join(JOINTS_DIR),
            ),
            (manifest_of(TrialKind::Markers, ""), dir.to_path_buf()),
        ],
    };

    // Truth.
    let truth_dir = dir.join(TRUTH_DIR);
    write_json(&truth_dir.join("profile.json"), &profile)?;
    for s in &shared.subjects {
        write_json(&dir.join(&s.truth.weights), &s.schedule)?;
        if let (Some(t), Some(text)) = (&s.truth.true_arm, &s.urdf) {
            write_text(&dir.join(&t.urdf), text)?;
        }
    }
    let index = TruthIndex {
        generator: format!("moirl simulate {}", env!("CARGO_PKG_VERSION")),
        config: config.clone(),
        features,
        profile: format!("{TRUTH_DIR}/profile.json"),
        subjects: shared.subjects.iter().map(|s| s.truth.clone()).collect(),
        trials,
        failed,
    };
    write_json(&truth_dir.join(TRUTH_INDEX_FILE), &index)?;
    write_text(&truth_dir.join("README.md"), &truth_readme(config, &index))?;

    // The manifests last: a dataset folder with a manifest is complete.
    for (manifest, at) in manifests {
        manifest.save(&at)?;
    }
    Ok(summary)
}

/// The text of `truth/README.md`.
fn truth_readme(config: &SimulationConfig, index: &TruthIndex) -> String {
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
