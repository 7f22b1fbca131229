//! The reaching DOC: dynamics, features and weights, horizon, start state, terminal equality and
//! bounds; loaded from a TOML problem file.

use crate::cost::{FeatureSet, WeightSchedule};
use crate::dynamics::{load_urdf, Data, Dynamics, Integrator, RigidBodyDynamics};
use crate::error::{CostError, ProblemError};
use serde::Deserialize;
use std::path::Path;
use std::sync::Arc;

/// Terminal equality: for every `a`, world coordinate `axes[a]` (0 = x, 1 = y, 2 = z) of
/// `frame`'s origin at knot T equals `values[a]` (m); with `rest`, also `v_T = 0`.
///
/// The terminal residual is `c = (p(q_T)[axes[0]] − values[0], …, p(q_T)[axes[m−1]] −
/// values[m−1][, v_T])`: the position rows first, in the order of `axes`, then the velocity rows.
/// `axes` is a non-empty list of distinct axes (at most three) of the same length as `values`
/// ([`OcpProblem::new`] checks it).
#[derive(Clone, Debug, PartialEq)]
pub struct TerminalConstraint {
    /// The constrained frame (e.g. `hand`).
    pub frame: String,
    /// Its index in the model.
    pub frame_id: usize,
    /// World axis indices (0 = x, 1 = y, 2 = z), distinct, non-empty.
    pub axes: Vec<usize>,
    /// Required coordinates (m), one per entry of `axes`.
    pub values: Vec<f64>,
    /// Also require the arm to be at rest at knot T.
    pub rest: bool,
}

impl TerminalConstraint {
    /// One world coordinate `axis` of `frame` fixed at `value` (m): the reaching study's task
    /// (the hand's x at the bar).
    pub fn coordinate(
        frame: impl Into<String>,
        frame_id: usize,
        axis: usize,
        value: f64,
        rest: bool,
    ) -> Self {
        Self {
            frame: frame.into(),
            frame_id,
            axes: vec![axis],
            values: vec![value],
            rest,
        }
    }

    /// Number of constrained position coordinates (`axes.len()`).
    pub fn n_coordinates(&self) -> usize {
        self.axes.len()
    }
}

/// The world axis index of `name` (`x` → 0, `y` → 1, `z` → 2), or None.
pub fn axis_index(name: &str) -> Option<usize> {
    match name {
        "x" => Some(0),
        "y" => Some(1),
        "z" => Some(2),
        _ => None,
    }
}

/// The name of world axis `i` (0 → `x`, 1 → `y`, 2 → `z`; `?` otherwise).
pub fn axis_name(i: usize) -> &'static str {
    ["x", "y", "z"].get(i).copied().unwrap_or("?")
}

/// Axis names (`["x", "z"]`) as indices, checked: non-empty, known, distinct. The error is the
/// reason, for the caller to put behind its file and key.
pub fn parse_axes(names: &[String]) -> Result<Vec<usize>, String> {
    if names.is_empty() {
        return Err("no axis: name at least one of x, y, z".into());
    }
    let mut axes = Vec::with_capacity(names.len());
    for (i, n) in names.iter().enumerate() {
        let a = axis_index(n).ok_or_else(|| format!("[{i}] '{n}' is not one of x, y, z"))?;
        if axes.contains(&a) {
            return Err(format!("[{i}] '{n}' is named twice"));
        }
        axes.push(a);
    }
    Ok(axes)
}

/// A target value in a file: one number, or one per constrained axis.
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(untagged)]
pub enum TargetValue {
    /// One coordinate (m).
    Scalar(f64),
    /// One coordinate per axis (m).
    Vector(Vec<f64>),
}

impl TargetValue {
    /// The coordinates as a list.
    pub fn to_vec(&self) -> Vec<f64> {
        match self {
            TargetValue::Scalar(v) => vec![*v],
            TargetValue::Vector(v) => v.clone(),
        }
    }
}

/// Box bounds: `q_lower ≤ q ≤ q_upper` and `|v| ≤ v_max` at every knot, `|u| ≤ tau_max` at
/// running knots (infinite entries: unbounded).
#[derive(Clone, Debug, PartialEq)]
pub struct Bounds {
    /// Lower joint limits (rad or m).
    pub q_lower: Vec<f64>,
    /// Upper joint limits (rad or m).
    pub q_upper: Vec<f64>,
    /// Speed limits (rad/s or m/s).
    pub v_max: Vec<f64>,
    /// Torque limits (N·m or N).
    pub tau_max: Vec<f64>,
}

/// The longest horizon [`OcpProblem::new`] accepts, in running knots: 100 s at 1 kHz. A bound
/// on what the solvers allocate (their buffers grow linearly with T), so that a mistyped
/// horizon is an error naming the field rather than an allocation failure that aborts the
/// process.
pub const MAX_HORIZON: usize = 100_000;

/// A direct optimal control problem over T running knots of `dynamics`.
///
/// The solver state is `(q, v, p)` with `p` the previous torque (`p⁺ = u`,
/// `p_0 = rnea(q0, v0, 0)`, `g(q0)` at rest), so torque change is Markovian;
/// `x_0 = (q0, v0, p_0)`.
#[derive(Debug)]
pub struct OcpProblem {
    /// Discrete dynamics `x⁺ = f(x, u)` of the state `(q, v)`.
    pub dynamics: Arc<dyn Dynamics>,
    /// The cost features (columns of `weights`), prepared for the model.
    pub features: FeatureSet,
    /// Time-windowed weights.
    pub weights: WeightSchedule,
    /// Number of running knots T.
    pub horizon: usize,
    /// Start posture (rad).
    pub q0: Vec<f64>,
    /// Start velocity (rad/s): zero (the arm starts at rest, as in the reaching study) unless
    /// set by [`OcpProblem::with_start_velocity`].
    pub v0: Vec<f64>,
    /// `rnea(q0, v0, 0)` (N·m): the torque that holds the start state without acceleration
    /// (the gravity torque `g(q0)` at rest), the "previous" torque at k = 0.
    pub u_init: Vec<f64>,
    /// Terminal equality.
    pub target: TerminalConstraint,
    /// Box bounds.
    pub bounds: Bounds,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ProblemFile {
    robot: String,
    #[serde(default = "default_frame")]
    frame: String,
    dt: f64,
    horizon: usize,
    q0: Vec<f64>,
    #[serde(default)]
    v0: Option<Vec<f64>>,
    #[serde(default)]
    integrator: Integrator,
    target: TargetFile,
    bounds: Option<BoundsFile>,
    features: toml::Value,
    weights: WeightSchedule,
}

fn default_frame() -> String {
    "hand".into()
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TargetFile {
    axis: Option<String>,
    axes: Option<Vec<String>>,
    value: TargetValue,
    #[serde(default)]
    rest: bool,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct BoundsFile {
    q_lower: Option<Vec<f64>>,
    q_upper: Option<Vec<f64>>,
    v_max: Option<Vec<f64>>,
    tau_max: Option<Vec<f64>>,
}

impl OcpProblem {
    /// Loads a TOML problem file (`robot` relative to the file; see the README for the keys).
    /// Every field is checked: errors name the file and the key.
    pub fn from_toml_file(path: impl AsRef<Path>) -> Result<Self, ProblemError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ProblemError::Io {
            file: file.clone(),
            source,
        })?;
        let dir = path.parent().unwrap_or(Path::new("."));
        Self::from_toml_str(&text, &file, dir)
    }

    /// Parses problem TOML; `file` labels errors and `dir` resolves the relative `robot` path.
    pub fn from_toml_str(text: &str, file: &str, dir: &Path) -> Result<Self, ProblemError> {
        let raw: ProblemFile = toml::from_str(text).map_err(|e| ProblemError::Parse {
            file: file.into(),
            message: e.to_string(),
        })?;
        let field = |field: &str, reason: String| ProblemError::Field {
            file: file.into(),
            field: field.into(),
            reason,
        };
        let robot = dir.join(&raw.robot);
        if !robot.is_file() {
            return Err(field(
                "robot",
                format!(
                    "'{}' does not exist ({}; the path is relative to the problem file's folder)",
                    raw.robot,
                    robot.display()
                ),
            ));
        }
        let model = Arc::new(load_urdf(robot)?);
        if !(raw.dt.is_finite() && raw.dt > 0.0 && raw.dt <= 1.0) {
            return Err(field(
                "dt",
                format!("{} is not a time step in seconds (0 < dt ≤ 1)", raw.dt),
            ));
        }
        let mut features = FeatureSet::from_toml_value(&raw.features, file).map_err(|source| {
            ProblemError::Cost {
                file: file.into(),
                source,
            }
        })?;
        let dynamics: Arc<dyn Dynamics> = Arc::new(
            RigidBodyDynamics::new(model.clone(), raw.dt, raw.integrator)
                .map_err(|e| field("dt", e.to_string()))?,
        );
        let bounds = raw.bounds.unwrap_or_default();
        let n = model.nv();
        let pick = |name: &str,
                    given: Option<Vec<f64>>,
                    default: Vec<f64>|
         -> Result<Vec<f64>, ProblemError> {
            let v = given.unwrap_or(default);
            if v.len() != n {
                return Err(field(
                    &format!("bounds.{name}"),
                    format!("has {} entries, the robot has {n} joints", v.len()),
                ));
            }
            if let Some(i) = v.iter().position(|x| x.is_nan()) {
                return Err(field(&format!("bounds.{name}[{i}]"), "NaN".into()));
            }
            Ok(v)
        };
        let bounds = Bounds {
            q_lower: pick("q_lower", bounds.q_lower, model.lower_position_limit())?,
            q_upper: pick("q_upper", bounds.q_upper, model.upper_position_limit())?,
            v_max: pick("v_max", bounds.v_max, model.velocity_limit())?,
            tau_max: pick("tau_max", bounds.tau_max, model.effort_limit())?,
        };
        let axes = match (&raw.target.axis, &raw.target.axes) {
            (Some(_), Some(_)) => {
                return Err(field(
                    "target.axes",
                    "give either axis or axes, not both".into(),
                ))
            }
            (Some(a), None) => vec![axis_index(a)
                .ok_or_else(|| field("target.axis", format!("'{a}' is not one of x, y, z")))?],
            (None, Some(names)) => {
                parse_axes(names).map_err(|reason| field("target.axes", reason))?
            }
            (None, None) => vec![0],
        };
        let values = raw.target.value.to_vec();
        if values.len() != axes.len() {
            return Err(field(
                "target.value",
                format!(
                    "has {} entries for {} axes ({})",
                    values.len(),
                    axes.len(),
                    axes.iter()
                        .map(|&a| axis_name(a))
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            ));
        }
        let frame_id = model
            .frame_id(&raw.frame)
            .map_err(|e| field("frame", e.to_string()))?;
        let target = TerminalConstraint {
            frame: raw.frame,
            frame_id,
            axes,
            values,
            rest: raw.target.rest,
        };
        features
            .prepare(&model)
            .map_err(|source| ProblemError::Cost {
                file: file.into(),
                source,
            })?;
        let problem = Self::new(
            dynamics,
            features,
            raw.weights,
            raw.horizon,
            raw.q0,
            target,
            bounds,
        )
        .and_then(|p| match raw.v0 {
            Some(v0) => p.with_start_velocity(v0),
            None => Ok(p),
        })
        .map_err(|e| match e {
            ProblemError::Field { field, reason, .. } => ProblemError::Field {
                file: file.into(),
                field,
                reason,
            },
            ProblemError::Cost { source, .. } => ProblemError::Cost {
                file: file.into(),
                source,
            },
            other => other,
        })?;
        Ok(problem)
    }

    /// Builds and validates a problem: `1 ≤ T ≤` [`MAX_HORIZON`], dimensions, finiteness, `q_lower ≤ q0 ≤ q_upper`,
    /// positive speed and torque limits, `1 ≤ N_w ≤ T`, non-negative weights matching the features.
    /// Errors use the file label `<problem>`.
    pub fn new(
        dynamics: Arc<dyn Dynamics>,
        features: FeatureSet,
        weights: WeightSchedule,
        horizon: usize,
        q0: Vec<f64>,
        target: TerminalConstraint,
        bounds: Bounds,
    ) -> Result<Self, ProblemError> {
        let field = |field: &str, reason: String| ProblemError::Field {
            file: "<problem>".into(),
            field: field.into(),
            reason,
        };
        let model = dynamics.model();
        let n = model.nv();
        if horizon == 0 {
            return Err(field(
                "horizon",
                "at least one running knot is needed".into(),
            ));
        }
        if horizon > MAX_HORIZON {
            return Err(field(
                "horizon",
                format!("{horizon} knots: at most {MAX_HORIZON}"),
            ));
        }
        model
            .check_vector("q0", &q0)
            .map_err(|e| field("q0", e.to_string()))?;
        for i in 0..n {
            let (lo, hi) = (bounds.q_lower[i], bounds.q_upper[i]);
            if lo > hi {
                return Err(field(
                    &format!("bounds.q_lower[{i}]"),
                    format!("{lo} exceeds q_upper {hi}"),
                ));
            }
            if !(lo..=hi).contains(&q0[i]) {
                return Err(field(&format!("q0[{i}]"), format!("{} rad lies outside the joint limits [{lo}, {hi}] (degrees given for radians?)", q0[i])));
            }
            for (name, v) in [("v_max", bounds.v_max[i]), ("tau_max", bounds.tau_max[i])] {
                if v.is_nan() || v <= 0.0 {
                    return Err(field(
                        &format!("bounds.{name}[{i}]"),
                        format!("{v} must be positive"),
                    ));
                }
            }
        }
        if target.axes.is_empty() || target.axes.len() != target.values.len() {
            return Err(field(
                "target.value",
                format!(
                    "{} values for {} axes: one value per constrained axis (at least one)",
                    target.values.len(),
                    target.axes.len()
                ),
            ));
        }
        for (i, &a) in target.axes.iter().enumerate() {
            if a > 2 || target.axes[..i].contains(&a) {
                return Err(field(
                    "target.axes",
                    format!("[{i}] = {a}: axes must be distinct, each 0 (x), 1 (y) or 2 (z)"),
                ));
            }
        }
        if let Some(i) = target.values.iter().position(|v| !v.is_finite()) {
            return Err(field(
                &format!("target.value[{i}]"),
                format!("{} is not finite", target.values[i]),
            ));
        }
        if target.frame_id >= model.frames.len() {
            return Err(field(
                "target",
                format!("frame index {} does not exist", target.frame_id),
            ));
        }
        let names = features.names();
        weights
            .validate(&names)
            .map_err(|source| ProblemError::Cost {
                file: "<problem>".into(),
                source,
            })?;
        if weights.n_windows() > horizon {
            return Err(ProblemError::Cost {
                file: "<problem>".into(),
                source: CostError::Schedule {
                    field: "windows".into(),
                    reason: format!(
                        "{} windows for {horizon} knots: at most one window per knot",
                        weights.n_windows()
                    ),
                },
            });
        }
        let mut data = Data::<f64>::new(model);
        let u_init = model.gravity_torque(&mut data, &q0).as_slice().to_vec();
        Ok(Self {
            dynamics,
            features,
            weights,
            horizon,
            v0: vec![0.0; q0.len()],
            q0,
            u_init,
            target,
            bounds,
        })
    }

    /// The problem starting from velocity `v0` (rad/s, one per joint, finite, within the
    /// velocity bounds) instead of rest: `x_0 = (q0, v0, rnea(q0, v0, 0))` — for a recording
    /// that is the movement already, whose first sample is not at rest.
    pub fn with_start_velocity(mut self, v0: Vec<f64>) -> Result<Self, ProblemError> {
        let field = |f: &str, reason: String| ProblemError::Field {
            file: "<problem>".into(),
            field: f.into(),
            reason,
        };
        if v0.len() != self.q0.len() {
            return Err(field(
                "v0",
                format!(
                    "{} values for {} joints: one velocity per joint",
                    v0.len(),
                    self.q0.len()
                ),
            ));
        }
        for (i, &v) in v0.iter().enumerate() {
            if !v.is_finite() {
                return Err(field(&format!("v0[{i}]"), format!("{v} is not finite")));
            }
            if let Some(&limit) = self.bounds.v_max.get(i) {
                if v.abs() > limit {
                    return Err(field(
                        &format!("v0[{i}]"),
                        format!("{v} rad/s exceeds the velocity limit {limit} rad/s"),
                    ));
                }
            }
        }
        let model = self.dynamics.model();
        let mut data = Data::<f64>::new(model);
        let zeros = vec![0.0; v0.len()];
        self.u_init = model
            .rnea(&mut data, &self.q0, &v0, &zeros)
            .as_slice()
            .to_vec();
        self.v0 = v0;
        Ok(self)
    }

    /// The initial state of the augmented system, `x_0 = (q0, v0, u_init)`.
    pub fn initial_state(&self) -> Vec<f64> {
        let mut x = self.q0.clone();
        x.extend_from_slice(&self.v0);
        x.extend_from_slice(&self.u_init);
        x
    }
}
