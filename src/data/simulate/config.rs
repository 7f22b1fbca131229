//! The configuration of `moirl simulate` ([`SimulationConfig`], a TOML file or the presets): the
//! subjects' distributions, the start postures, the weight profile, the noise, the pipeline
//! settings written to the manifest, and the checks of a subject against its postures.

use super::ModelMismatch;
use crate::cost::features::Energy;
use crate::cost::{FeatureSet, WeightSchedule};
use crate::data::dataset::DEFAULT_TARGET_FRACTION;
use crate::data::error::{DataError, Location};
use crate::data::kinematics::{hand_position, SegmentLengths};
use crate::data::pipeline::PipelineConfig;
use crate::ocp::SOLVER_NAMES;
use serde::{Deserialize, Serialize};

/// The reference weights that make every feature contribute about equally (1/7 of the cost)
/// to the reference reach of `ocp_solutions.json` (`uniform_weights`: arm2dof, start posture
/// (0, 0.5), free end, T = 100).
/// Column order of [`FeatureSet::reaching_study`]; they set the scale of [`default_profile`].
pub const REFERENCE_UNIFORM_WEIGHTS: [f64; 7] =
    [0.353, 0.0332, 0.422, 0.0751, 0.00307, 0.221, 0.00449];

/// Smallest horizontal distance (m) between the start fingertip and the bar for a start
/// posture to be usable (a reach must have something to do).
pub const MIN_REACH_DISTANCE: f64 = 0.05;

/// A start posture: a label (used in file names: letters, digits, `_` and `-`) and the joint
/// angles `q0 = [shoulder, elbow]` flexion (rad, URDF convention of
/// [`crate::data::kinematics`]).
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
    /// A natural cubic spline ([`natural_cubic_spline`](super::natural_cubic_spline)) through knots `N(0, A²)`,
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
pub(super) fn key_at_line(text: &str, line: usize) -> String {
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
pub(super) const CONFIG_FILE: &str = "<simulation config>";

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

    /// Parses a TOML configuration over `base` (e.g. a [`Preset`](super::Preset)'s): every key the text gives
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
/// and under 2 % for each of the others ([`TruthTrajectory::shares`](super::TruthTrajectory::shares) records them per trial).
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
pub(super) fn max_reach(l1: f64, l2: f64, lo: [f64; 2], hi: [f64; 2]) -> f64 {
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
