//! The study file (`study.toml`): which model, which terminal task, which features, how many
//! weight windows, which solver and which IRL algorithm every study command (`learn`,
//! `evaluate`, `compare`, `demo`) uses. Without a study file, [`StudyConfig::default`] is the
//! reaching study: each subject's planar arm from the manifest's anthropometrics, the hand's
//! world x fixed at the subject's target, the seven candidate costs
//! ([`FeatureSet::reaching_study`]).
//!
//! ```toml
//! [model]
//! human_arm = true            # each subject's arm from the manifest (the default), or
//! # urdf = "robot.urdf"       # one URDF for every subject (relative to the study file)
//! frame = "hand"              # the task's end-effector frame (default "hand")
//! calibration = "end_posture" # human arm only: scale each arm to the recorded end postures (the
//!                             # default; "off": the manifest's lengths as they are)
//! [task]
//! axes = ["x"]                # world coordinates of `frame` fixed at knot T (non-empty subset of x, y, z)
//! rest = false                # also v_T = 0 (`--rest` turns it on as well)
//! [[features]]                # any registered feature with its parameters (default: the study's seven)
//! type = "energy"
//! epsilon = 1e-4
//! [weights]
//! n_windows = 10              # default ⌊min T_d / 2⌋ per fit
//! [solver]
//! name = "ddp"                # or "sqp"
//! max_iterations = 200        # any field of ocp::DdpSettings (ocp::SqpSettings for sqp)
//! [algorithm]
//! name = "moirl"              # moirl | bilevel | gradient
//! variant = "robust"          # MO-IRL only: robust | literal
//! smoothness = 0.0            # MO-IRL only: λ ≥ 0
//! all_samples = false         # MO-IRL only
//! [algorithm.gradient]        # gradient IRL only: any field of irl::GradientIrlSettings,
//! velocity_weight = { duration = 0.3 }   # the others at their defaults; or { fixed = 1.0 }
//! shrinkage = { validated = [1.0, 0.1, 0.01] }   # or { fixed = 0.1 }, or "off"
//! selection = "held_out"      # or "approximate_leave_one_out", or { k_fold = { folds = 5 } }
//! [simulate]                  # URDF studies: what `moirl simulate --study` makes
//! seed = 1
//! trials = 4                  # per condition
//! dt = 0.02                   # s
//! duration = [0.8, 1.2]       # s, T = round(d / dt), d ~ U(lo, hi)
//! profile = "profile.json"    # optional true schedule (default: built for the features)
//! trial_weight_sigma = 0.0
//! noise_deg = 0.1             # on the recorded angles
//! velocity_noise_deg_s = 0.5  # on the recorded velocities
//! solver = "sqp"              # tried first
//! [[simulate.conditions]]
//! id = "C1"
//! q0 = [0.0, -1.2, 1.4, -1.8, -1.57, 0.0]   # the model's n joints (rad)
//! target = [0.25, 0.15, 0.30]               # one value per task axis (m)
//! ```
//!
//! ([`crate::data::simulate::task`] describes the simulation.)
//!
//! Under a URDF, the dataset's joint CSV trials hold the model's n joints (`time,q1…qn[,v1…vn]`).
//!
//! Every key is checked (unknown keys are refused) and every error names the file and the key.
//! The part of the study that decides results — model, frame, axes, features — is
//! [`StudyTask`], recorded in a run's `run.json` (`settings.task`), so a changed study is a
//! different run; the rest (`rest`, `n_windows`, solver, algorithm) lands in the run's settings
//! as the command-line flags do (the solver's settings, when not its defaults, in `run.json`'s
//! `solver_settings`, so a changed setting is another run too). A command-line flag overrides the study file's value.

use crate::cost::{FeatureSet, WeightSchedule};
use crate::data::simulate::{TaskCondition, TaskSimulation};
use crate::data::DataError;
use crate::dynamics::{load_urdf, Model};
use crate::irl::GradientIrlSettings;
use crate::ocp::{axis_name, parse_axes, SolverChoice};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Where the subjects' models come from.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum StudyModel {
    /// Each subject's planar arm, generated from the manifest's anthropometrics.
    #[default]
    HumanArm,
    /// One URDF for every subject.
    Urdf {
        /// Absolute (or as given, relative to the working directory) path of the URDF.
        path: String,
        /// FNV-1a digest (16 hex digits) of the URDF's bytes: an edited model is another run.
        digest: String,
    },
}

/// What decides a study's DOCs beside the dataset and the weights: the model, the task frame,
/// the constrained world axes and the features (in column order). Recorded in `run.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StudyTask {
    /// The subjects' models.
    pub model: StudyModel,
    /// The end-effector frame of the terminal task.
    pub frame: String,
    /// World axes (0 = x, 1 = y, 2 = z) of `frame`'s origin fixed at knot T, in order.
    pub axes: Vec<usize>,
    /// The features as a JSON array of tagged objects (`[{"type": "torque"}, …]`), column
    /// order.
    pub features: serde_json::Value,
}

impl Default for StudyTask {
    /// The reaching study: human arms, the hand's x, the seven candidate costs.
    fn default() -> Self {
        Self {
            model: StudyModel::HumanArm,
            frame: "hand".into(),
            axes: vec![0],
            features: reaching_features_json(),
        }
    }
}

fn reaching_features_json() -> serde_json::Value {
    serde_json::to_value(&FeatureSet::reaching_study().features).unwrap_or_default()
}

impl StudyTask {
    /// True for the reaching study's task (not written into `run.json`, so runs made before
    /// study files existed resume).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// The features, freshly built (not yet prepared for a model).
    pub fn feature_set(&self) -> Result<FeatureSet, String> {
        let features =
            serde_json::from_value(self.features.clone()).map_err(|e| format!("features: {e}"))?;
        Ok(FeatureSet { features })
    }

    /// The feature names in column order (empty if the features cannot be built).
    pub fn feature_names(&self) -> Vec<String> {
        self.feature_set().map(|f| f.names()).unwrap_or_default()
    }

    /// `"x"`, `"x, y, z"`: the constrained axes by name.
    pub fn axes_label(&self) -> String {
        self.axes
            .iter()
            .map(|&a| axis_name(a))
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// The URDF model of a [`StudyModel::Urdf`] study (None for human arms).
    pub fn urdf_model(&self) -> Result<Option<Model>, String> {
        match &self.model {
            StudyModel::HumanArm => Ok(None),
            StudyModel::Urdf { path, .. } => load_urdf(path)
                .map(Some)
                .map_err(|e| format!("{path}: {e}")),
        }
    }

    /// Checks the task against one model: the frame exists and every feature prepares for it
    /// (e.g. a `hand_velocity` frame the model lacks). The error is the reason, naming the key
    /// (`model.frame`, `features[i]`).
    pub fn check_model(&self, model: &Model) -> Result<(), String> {
        model.frame_id(&self.frame).map_err(|e| {
            format!(
                "model.frame: {e} (the model's frames: {})",
                model
                    .frames
                    .iter()
                    .map(|f| f.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        })?;
        let mut features = self.feature_set()?;
        features
            .prepare(model)
            .map_err(|e| format!("features: {e}"))?;
        Ok(())
    }
}

/// The IRL algorithm of a study file's `[algorithm]` table, as names (the command line's flags
/// take precedence, key by key).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct AlgorithmChoice {
    /// `moirl`, `bilevel` or `gradient`.
    pub name: Option<String>,
    /// MO-IRL variant `robust` or `literal`.
    pub variant: Option<String>,
    /// MO-IRL smoothness λ ≥ 0.
    pub smoothness: Option<f64>,
    /// MO-IRL partition over every sample.
    pub all_samples: Option<bool>,
    /// `[algorithm.gradient]`: gradient IRL's settings, the table's keys over
    /// [`GradientIrlSettings::default`] (checked).
    pub gradient: Option<GradientIrlSettings>,
}

impl AlgorithmChoice {
    /// Gradient IRL's settings of the study: its `[algorithm.gradient]` table over
    /// [`GradientIrlSettings::default`], or the defaults without one.
    pub fn gradient_settings(&self) -> GradientIrlSettings {
        self.gradient.clone().unwrap_or_default()
    }
}

/// A study file, read and checked ([`StudyConfig::from_file`]); [`Default`] is the reaching
/// study.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct StudyConfig {
    /// The file it was read from (None: the defaults).
    pub file: Option<PathBuf>,
    /// Model, frame, axes, features.
    pub task: StudyTask,
    /// `[task] rest`: v_T = 0 in every DOC.
    pub rest: bool,
    /// `[weights] n_windows`.
    pub n_windows: Option<usize>,
    /// `[solver] name`.
    pub solver: Option<String>,
    /// `[solver]`: the named solver with the table's settings (the others at their defaults).
    pub solver_settings: Option<SolverChoice>,
    /// `[algorithm]`.
    pub algorithm: AlgorithmChoice,
    /// `[simulate]`: what `moirl simulate --study` makes (URDF studies only).
    pub simulate: Option<StudySimulate>,
    /// `[model] calibration` (None: the command's default, [`super::Calibration::EndPosture`]).
    pub calibration: Option<super::Calibration>,
}

/// A study file's `[simulate]` table, checked ([`StudyConfig::task_simulation`] makes the
/// simulation of it). Unset keys take [`TaskSimulation::new`]'s defaults.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct StudySimulate {
    /// `seed`: of every random draw.
    pub seed: Option<u64>,
    /// `trials`: per condition.
    pub trials: Option<usize>,
    /// `duration = [lo, hi]` (s): the movement duration `~ U(lo, hi)`.
    pub duration: Option<[f64; 2]>,
    /// `dt` (s): knot spacing and sampling interval.
    pub dt: Option<f64>,
    /// `profile`: the true schedule read from the file named (relative to the study file);
    /// None: [`crate::data::simulate::default_task_profile`] over `[weights] n_windows` (default 4) windows.
    pub profile: Option<WeightSchedule>,
    /// `trial_weight_sigma`: σ of the per-trial log-normal factor of every weight.
    pub trial_weight_sigma: Option<f64>,
    /// `noise_deg`: σ of the white noise on the recorded angles (°).
    pub noise_deg: Option<f64>,
    /// `velocity_noise_deg_s`: σ of the white noise on the recorded velocities (°/s).
    pub velocity_noise_deg_s: Option<f64>,
    /// `solver`: the solver tried first (the other is the fallback).
    pub solver: Option<String>,
    /// `[[simulate.conditions]]`: start posture and target of each condition.
    pub conditions: Vec<TaskCondition>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct StudyFile {
    model: Option<ModelFile>,
    task: Option<TaskFile>,
    features: Option<toml::Value>,
    weights: Option<WeightsFile>,
    solver: Option<toml::Table>,
    algorithm: Option<AlgorithmFile>,
    simulate: Option<toml::Value>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SimulateFile {
    seed: Option<u64>,
    trials: Option<usize>,
    duration: Option<Vec<f64>>,
    dt: Option<f64>,
    profile: Option<String>,
    trial_weight_sigma: Option<f64>,
    noise_deg: Option<f64>,
    velocity_noise_deg_s: Option<f64>,
    solver: Option<String>,
    conditions: Option<Vec<toml::Value>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelFile {
    urdf: Option<String>,
    human_arm: Option<bool>,
    frame: Option<String>,
    calibration: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TaskFile {
    axes: Option<Vec<String>>,
    rest: Option<bool>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct WeightsFile {
    n_windows: Option<usize>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct AlgorithmFile {
    name: Option<String>,
    variant: Option<String>,
    smoothness: Option<f64>,
    all_samples: Option<bool>,
    gradient: Option<toml::Table>,
}

/// Gradient IRL's settings from an `[algorithm.gradient]` table: its keys replace those of
/// [`GradientIrlSettings::default`] (a nested table such as `sensitivity` as a whole: its
/// missing keys take their own defaults), unknown keys are refused, and the result is checked
/// ([`GradientIrlSettings::check`]). The error names the key (`algorithm.gradient.<key>`).
fn gradient_settings(table: &toml::Table) -> Result<GradientIrlSettings, (String, String)> {
    let prefix = "algorithm.gradient";
    let mut merged = match toml::Value::try_from(GradientIrlSettings::default()) {
        Ok(toml::Value::Table(t)) => t,
        _ => {
            return Err((
                prefix.into(),
                "the default settings do not make a TOML table (a moirl bug)".into(),
            ))
        }
    };
    for (k, v) in table {
        merged.insert(k.clone(), v.clone());
    }
    let settings: GradientIrlSettings = toml::Value::Table(merged)
        .try_into()
        .map_err(|e: toml::de::Error| keyed(prefix, &e))?;
    settings.check().map_err(|e| match e {
        crate::error::IrlError::Settings { field, reason, .. } => {
            (format!("{prefix}.{field}"), reason)
        }
        other => (prefix.to_string(), other.to_string()),
    })?;
    Ok(settings)
}

/// An arm of average anthropometrics: the study file's features and frame are checked on it
/// when the subjects' arms come from the manifest (every generated arm has the same frames).
const REFERENCE_ARM: crate::dynamics::human_arm::ArmAnthropometrics =
    crate::dynamics::human_arm::ArmAnthropometrics {
        sex: crate::dynamics::human_arm::Sex::Male,
        body_mass: 72.0,
        upper_arm: 0.31,
        forearm: 0.27,
        hand: 0.19,
    };

/// FNV-1a (64 bit) of `bytes` as 16 hex digits.
fn fnv1a(bytes: &[u8]) -> String {
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        hash ^= u64::from(*b);
        hash = hash.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{hash:016x}")
}

impl StudyConfig {
    /// Reads and checks a study file (paths in it are relative to its folder). Every error
    /// starts with the file and names the key: `study.toml: task.axes: [1] 'w' is not one of
    /// x, y, z`.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, String> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| format!("{file}: {e}"))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let mut config = Self::from_toml_str(&text, &file, dir)?;
        config.file = Some(path.to_path_buf());
        Ok(config)
    }

    /// The study file read from `path`, or the reaching study's defaults without one.
    pub fn load(path: Option<&Path>) -> Result<Self, String> {
        path.map_or_else(|| Ok(Self::default()), Self::from_file)
    }

    /// Parses study TOML; `file` labels errors, `dir` resolves `model.urdf`.
    pub fn from_toml_str(text: &str, file: &str, dir: &Path) -> Result<Self, String> {
        let raw: StudyFile = toml::from_str(text).map_err(|e| format!("{file}: {e}"))?;
        let key = |key: &str, reason: String| format!("{file}: {key}: {reason}");
        let mut task = StudyTask::default();
        let model = raw.model.unwrap_or(ModelFile {
            urdf: None,
            human_arm: None,
            frame: None,
            calibration: None,
        });
        let mut urdf_model = None;
        match (&model.urdf, model.human_arm) {
            (Some(_), Some(true)) => {
                return Err(key(
                    "model.urdf",
                    "give either urdf or human_arm = true, not both".into(),
                ))
            }
            (None, Some(false)) => {
                return Err(key(
                    "model.human_arm",
                    "false without a model.urdf: name the URDF of the subjects' model".into(),
                ))
            }
            (Some(urdf), _) => {
                let full = dir.join(urdf);
                let bytes = std::fs::read(&full).map_err(|e| {
                    key(
                        "model.urdf",
                        format!(
                            "'{urdf}' cannot be read ({}: {e}; the path is relative to the study file's folder)",
                            full.display()
                        ),
                    )
                })?;
                let loaded = load_urdf(&full).map_err(|e| key("model.urdf", e.to_string()))?;
                task.model = StudyModel::Urdf {
                    path: full.display().to_string(),
                    digest: fnv1a(&bytes),
                };
                urdf_model = Some(loaded);
            }
            (None, _) => {}
        }
        if let Some(frame) = model.frame {
            if frame.is_empty() {
                return Err(key("model.frame", "empty".into()));
            }
            task.frame = frame;
        }
        let calibration = match model.calibration {
            None => None,
            Some(name) => {
                let c: super::Calibration =
                    name.parse().map_err(|r| key("model.calibration", r))?;
                if c != super::Calibration::Off && urdf_model.is_some() {
                    return Err(key(
                        "model.calibration",
                        format!("'{name}' scales the human-arm model built from the manifest; a URDF model is used as it is"),
                    ));
                }
                Some(c)
            }
        };
        // the model the task is checked on: the URDF's, or (human arms) the reference arm,
        // whose frames every generated arm has
        let check_model = match &urdf_model {
            Some(m) => m.clone(),
            None => crate::dynamics::human_arm::human_arm_model(&REFERENCE_ARM)
                .map_err(|e| key("model", e.to_string()))?,
        };
        let mut rest = false;
        if let Some(t) = raw.task {
            if let Some(names) = t.axes {
                task.axes = parse_axes(&names).map_err(|r| key("task.axes", r))?;
            }
            rest = t.rest.unwrap_or(false);
        }
        if let Some(features) = raw.features {
            let set = FeatureSet::from_toml_value(&features, file).map_err(|e| e.to_string())?;
            if set.features.is_empty() {
                return Err(key("features", "no feature: list at least one".into()));
            }
            let names = set.names();
            for (i, n) in names.iter().enumerate() {
                if names[..i].contains(n) {
                    return Err(key(
                        &format!("features[{i}]"),
                        format!(
                            "'{n}' appears twice: a schedule's columns are named by feature type"
                        ),
                    ));
                }
            }
            task.features =
                serde_json::to_value(&set.features).map_err(|e| key("features", e.to_string()))?;
            // the parameters are checked on the parsed features, not on their JSON (which has
            // no NaN or infinity: a non-finite parameter would come back as null)
            let mut set = set;
            set.prepare(&check_model)
                .map_err(|e| key("features", e.to_string()))?;
        }
        task.check_model(&check_model)
            .map_err(|r| format!("{file}: {r}"))?;
        let n_windows = match raw.weights.and_then(|w| w.n_windows) {
            Some(0) => return Err(key("weights.n_windows", "at least one window".into())),
            n => n,
        };
        let solver_settings = match raw.solver {
            Some(table) => Some(
                SolverChoice::from_table(&table)
                    .map_err(|(k, r)| key(&format!("solver.{k}"), r))?,
            ),
            None => None,
        };
        let solver = solver_settings.as_ref().map(|s| s.name().to_string());
        let mut algorithm = AlgorithmChoice::default();
        if let Some(a) = raw.algorithm {
            if let Some(name) = &a.name {
                if !["moirl", "bilevel", "gradient"].contains(&name.as_str()) {
                    return Err(key(
                        "algorithm.name",
                        format!("unknown algorithm '{name}' (known: moirl, bilevel, gradient)"),
                    ));
                }
            }
            // a setting of another algorithm than the named one is refused here; without a
            // name, `moirl learn` checks it against the algorithm that runs (a flag may name it)
            let named = |owners: &[&str]| a.name.as_deref().is_none_or(|n| owners.contains(&n));
            for (k, given, owners, owner) in [
                ("variant", a.variant.is_some(), &["moirl"][..], "MO-IRL"),
                (
                    "all_samples",
                    a.all_samples.is_some(),
                    &["moirl"][..],
                    "MO-IRL",
                ),
                (
                    "smoothness",
                    a.smoothness.is_some(),
                    &["moirl", "gradient"][..],
                    "MO-IRL and gradient IRL",
                ),
            ] {
                if given && !named(owners) {
                    return Err(key(
                        &format!("algorithm.{k}"),
                        format!(
                            "a setting of {owner}, not of algorithm.name = \"{}\"",
                            a.name.as_deref().unwrap_or_default()
                        ),
                    ));
                }
            }
            if let Some(v) = &a.variant {
                if !["robust", "literal"].contains(&v.as_str()) {
                    return Err(key(
                        "algorithm.variant",
                        format!("unknown MO-IRL variant '{v}' (known: robust, literal)"),
                    ));
                }
            }
            if let Some(l) = a.smoothness {
                if !(l.is_finite() && l >= 0.0) {
                    return Err(key(
                        "algorithm.smoothness",
                        format!("{l} is not a finite λ ≥ 0"),
                    ));
                }
            }
            let gradient = match &a.gradient {
                Some(table) => {
                    if a.name.as_deref().is_some_and(|n| n != "gradient") {
                        return Err(key(
                            "algorithm.gradient",
                            "settings of gradient IRL (algorithm.name = \"gradient\")".into(),
                        ));
                    }
                    Some(gradient_settings(table).map_err(|(k, r)| key(&k, r))?)
                }
                None => None,
            };
            algorithm = AlgorithmChoice {
                name: a.name,
                variant: a.variant,
                smoothness: a.smoothness,
                all_samples: a.all_samples,
                gradient,
            };
        }
        let mut config = Self {
            file: None,
            task,
            rest,
            n_windows,
            solver,
            solver_settings,
            algorithm,
            simulate: None,
            calibration,
        };
        if let Some(table) = raw.simulate {
            config.simulate = Some(parse_simulate(table, file, dir)?);
            // every key checked against the model and the task now, not when simulating
            config.task_simulation_in(file)?;
        }
        Ok(config)
    }

    /// The solver called `name` with the study's `[solver]` settings when that table names
    /// the same solver, else with its defaults (a `--solver` flag naming another solver than
    /// the study's takes none of its settings). The error lists the names.
    pub fn solver_choice(&self, name: &str) -> Result<SolverChoice, String> {
        match &self.solver_settings {
            Some(s) if s.name() == name => Ok(s.clone()),
            _ => SolverChoice::named(name),
        }
    }

    /// The simulation of the study's `[simulate]` table (`moirl simulate --study`), checked
    /// ([`TaskSimulation::validate`]); errors name the study file and the key
    /// (`study.toml: simulate.conditions[2].q0: wrong length: …`).
    pub fn task_simulation(&self) -> Result<TaskSimulation, String> {
        let file = self
            .file
            .as_ref()
            .map_or("<study>".to_string(), |f| f.display().to_string());
        self.task_simulation_in(&file)
    }

    fn task_simulation_in(&self, file: &str) -> Result<TaskSimulation, String> {
        let key = |key: &str, reason: String| format!("{file}: {key}: {reason}");
        let Some(s) = &self.simulate else {
            return Err(key(
                "simulate",
                "the study file has no [simulate] table (seed, trials, duration, [[simulate.conditions]] with id, q0, target)".into(),
            ));
        };
        let StudyModel::Urdf { path, .. } = &self.task.model else {
            return Err(key(
                "simulate",
                "a [simulate] table needs model.urdf: the human arm's datasets are made by `moirl simulate` without --study".into(),
            ));
        };
        let model = load_urdf(path).map_err(|e| key("model.urdf", e.to_string()))?;
        let mut sim = TaskSimulation::new(
            std::sync::Arc::new(model),
            path.clone(),
            self.task.frame.clone(),
            self.task.axes.clone(),
            self.rest,
            self.task.features.clone(),
        );
        if let Some(n) = self.n_windows {
            sim.n_windows = n;
        }
        sim.seed = s.seed.unwrap_or(sim.seed);
        sim.trials = s.trials.unwrap_or(sim.trials);
        sim.duration = s.duration.unwrap_or(sim.duration);
        sim.dt = s.dt.unwrap_or(sim.dt);
        sim.profile = s.profile.clone();
        sim.trial_weight_sigma = s.trial_weight_sigma.unwrap_or(sim.trial_weight_sigma);
        sim.noise_deg = s.noise_deg.unwrap_or(sim.noise_deg);
        sim.velocity_noise_deg_s = s.velocity_noise_deg_s.unwrap_or(sim.velocity_noise_deg_s);
        if let Some(name) = &s.solver {
            sim.solver = name.clone();
        }
        sim.conditions = s.conditions.clone();
        sim.validate().map_err(|e| match e {
            DataError::Invalid { field, reason, .. } => key(&format!("simulate.{field}"), reason),
            other => format!("{file}: simulate: {other}"),
        })?;
        Ok(sim)
    }

    /// `"study.toml: "` or `""`: the prefix of errors about the study's content.
    pub fn label(&self) -> String {
        self.file
            .as_ref()
            .map(|f| format!("{}: ", f.display()))
            .unwrap_or_default()
    }
}

/// The key a deserialisation error of table `prefix` is about (`prefix.trials` from toml's
/// "in `trials`" line; `prefix` itself when the error names none) and its bare message.
fn keyed(prefix: &str, e: &toml::de::Error) -> (String, String) {
    let text = e.to_string();
    let path = text
        .lines()
        .filter_map(|l| l.trim().strip_prefix("in `")?.strip_suffix('`'))
        .next_back();
    let key = match path {
        Some(p) if !p.is_empty() => format!("{prefix}.{p}"),
        _ => prefix.to_string(),
    };
    (key, e.message().trim().to_string())
}

/// Parses the `[simulate]` table (every key optional but the conditions'; unknown keys
/// refused); `profile` is read relative to `dir` and must name the study's features. Errors
/// name the file and the key.
fn parse_simulate(table: toml::Value, file: &str, dir: &Path) -> Result<StudySimulate, String> {
    let key = |key: &str, reason: String| format!("{file}: {key}: {reason}");
    let raw: SimulateFile = table.try_into().map_err(|e: toml::de::Error| {
        let (k, reason) = keyed("simulate", &e);
        key(&k, reason)
    })?;
    let duration = match raw.duration {
        None => None,
        Some(d) if d.len() == 2 => Some([d[0], d[1]]),
        Some(d) => {
            return Err(key(
                "simulate.duration",
                format!("{} value(s): give [lo, hi] in s", d.len()),
            ))
        }
    };
    let profile = match raw.profile {
        None => None,
        Some(name) => {
            let full = dir.join(&name);
            let schedule = WeightSchedule::from_file(&full).map_err(|e| {
                key(
                    "simulate.profile",
                    format!("'{name}' (relative to the study file's folder): {e}"),
                )
            })?;
            Some(schedule)
        }
    };
    let conditions = raw
        .conditions
        .unwrap_or_default()
        .into_iter()
        .enumerate()
        .map(|(i, v)| {
            v.try_into().map_err(|e: toml::de::Error| {
                let (k, reason) = keyed(&format!("simulate.conditions[{i}]"), &e);
                key(&k, reason)
            })
        })
        .collect::<Result<Vec<TaskCondition>, _>>()?;
    Ok(StudySimulate {
        seed: raw.seed,
        trials: raw.trials,
        duration,
        dt: raw.dt,
        profile,
        trial_weight_sigma: raw.trial_weight_sigma,
        noise_deg: raw.noise_deg,
        velocity_noise_deg_s: raw.velocity_noise_deg_s,
        solver: raw.solver,
        conditions,
    })
}
