//! Simulated datasets of a study's own task (`moirl simulate --study FILE`): any URDF model,
//! any registered features, a frame's position fixed on any subset of world axes.
//!
//! The robot is one "subject" ([`TaskSimulation::subject`], default `R1`) with no
//! anthropometrics. Each condition ([`TaskCondition`], a "posture" in the protocols) is a start
//! posture `q0` (rad, the model's n joints) and a target (m, one value per task axis). Every
//! trial of a condition is the study's DOC: `dt` apart knots, `T = round(d / dt)` knots for a
//! duration `d ~ U(duration)` (s), start at rest at `q0` (`x_0 = (q0, 0, g(q0))`), the study's
//! features, the frame's world coordinates on the task's axes equal to the target at knot T
//! (and `v_T = 0` with `rest`), the URDF's joint, speed and torque bounds, under the weights
//! `W_trial[s, i] = W_0[s, i] · exp(σ z_si)` (`z ~ N(0, 1)`, `σ = trial_weight_sigma`,
//! default 0: every trial under the profile itself). The solve is accepted as in
//! [`super::simulate`]: converged, terminal error below [`ACCEPT_TOLERANCE`], else the other
//! solver, else another duration.
//!
//! The recording of a trial is its movement only, at the knots (`t = k·dt`, `k = 0…T`), as
//! a robot's joint encoders give it: `q_k + N(0, σ_q)` and `v_k + N(0, σ_v)` on every joint and
//! knot (`noise_deg`, default 0.1°; `velocity_noise_deg_s`, default 0.5°/s), a joint CSV
//! `time,q1…qn,v1…vn`; the manifest's `[pipeline]` has `segment = false` (the recording is the
//! movement: the DOC of a demonstration starts from its recorded `q_0, v_0`), no filter and the
//! same `dt`; every trial has its own `target = [...]`.
//!
//! The profile `W_0` is the study's `profile` file or [`default_task_profile`]. Random draws
//! come from the streams of [`super::simulate`] (trial weights, durations, joint noise) seeded
//! from `(seed, condition, trial)`, so a dataset does not depend on the thread count.
//!
//! # On disk
//! ```text
//! DIR/manifest.toml                 segment = false; subject R1; per-trial targets
//! DIR/R1/C1_01.csv                  time,q1…qn,v1…vn
//! DIR/truth/README.md
//! DIR/truth/index.json              TaskTruthIndex: the simulation, trials, failures
//! DIR/truth/profile.json            W_0 (columns: the study's features)
//! DIR/truth/R1/C1_01.weights.json   the trial's schedule
//! DIR/truth/R1/C1_01.trajectory.json  TaskTrajectory: noiseless q, v, u per knot, totals, …
//! ```

use super::{
    config_error, gather, run_parallel, solve_drawing_durations, standard_normal, stream_rng,
    uniform, write_json, write_text, write_whole, Accepted, FailedTrial, Outcome, SimulateOptions,
    SimulationSummary, Stream, TrialDone, TruthTrial, ACCEPT_TOLERANCE, TRUTH_DIR,
    TRUTH_INDEX_FILE,
};
use crate::cost::{FeatureSet, WeightSchedule};
use crate::data::dataset::{write_trial, Manifest, SubjectEntry, TrialEntry, TrialKind};
use crate::data::error::DataError;
use crate::data::mocap::MarkerConfig;
use crate::data::pipeline::{process_recording, PipelineConfig, SpeedSignal};
use crate::data::samples::{JointSamples, Recording};
use crate::data::Subject;
use crate::dynamics::{Data, Dynamics, Integrator, Model, RigidBodyDynamics};
use crate::ocp::{
    axis_name, solver_by_name, Bounds, OcpProblem, OcpSolution, OcpSolver, SolveStatus,
    TargetValue, TerminalConstraint, SOLVER_NAMES,
};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

/// Most knots of one simulated movement (duration / dt), so that a mistyped `dt` is an error,
/// not an allocation of millions of knots.
pub const MAX_KNOTS: usize = 10_000;

/// Smallest distance (m, largest over the task's axes) between a condition's start position
/// of the frame and its target: a reach must have something to do.
pub const MIN_TASK_DISTANCE: f64 = 0.01;

/// One condition of a task simulation: a start posture and a target.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskCondition {
    /// Label (letters, digits, `_`, `-`; it names files and is the trial's "posture").
    pub id: String,
    /// Start posture `q0` (rad), one angle per joint of the model.
    pub q0: Vec<f64>,
    /// World coordinates (m) of the task frame at knot T, one per task axis, in axis order.
    pub target: Vec<f64>,
}

/// Everything that determines a task dataset (module documentation); serialised, without the
/// model, into `truth/index.json`. Field names are the study file's `[simulate]` keys where
/// there is one, so [`TaskSimulation::validate`]'s fields name them.
#[derive(Clone, Debug, Serialize)]
pub struct TaskSimulation {
    /// The model the reaches are made with.
    #[serde(skip)]
    pub model: Arc<Model>,
    /// Where the model came from (a URDF path), for the record.
    pub urdf: String,
    /// The task frame.
    pub frame: String,
    /// World axes (0 = x, 1 = y, 2 = z) of `frame` fixed at knot T.
    pub axes: Vec<usize>,
    /// Also `v_T = 0`.
    pub rest: bool,
    /// The features, a JSON array of tagged objects (column order).
    pub features: serde_json::Value,
    /// The subject id of the robot.
    pub subject: String,
    /// Seed of every random draw.
    pub seed: u64,
    /// Trials per condition (1…999).
    pub trials: usize,
    /// Knot spacing and sampling interval (s), in (0, 0.1].
    pub dt: f64,
    /// Range `[lo, hi]` of the movement duration `~ U(lo, hi)` (s).
    pub duration: [f64; 2],
    /// Windows of the default profile (used when `profile` is None).
    pub n_windows: usize,
    /// The profile `W_0` (columns: the features); None: [`default_task_profile`].
    pub profile: Option<WeightSchedule>,
    /// σ of the per-trial log-normal factor of every weight (≥ 0).
    pub trial_weight_sigma: f64,
    /// σ of the white noise on the recorded angles (degrees).
    pub noise_deg: f64,
    /// σ of the white noise on the recorded velocities (degrees/s).
    pub velocity_noise_deg_s: f64,
    /// The solver tried first (`sqp` or `ddp`; the other is the fallback).
    pub solver: String,
    /// Most duration draws per trial.
    pub max_duration_draws: usize,
    /// The conditions.
    pub conditions: Vec<TaskCondition>,
}

impl TaskSimulation {
    /// The settings of `moirl simulate --study` before the study's `[simulate]` keys: seed 1,
    /// 4 trials, dt = 0.02 s, durations 0.8–1.2 s, 4 windows, σ_trial = 0, 0.1° and 0.5°/s
    /// noise, SQP first, 3 duration draws, no conditions.
    pub fn new(
        model: Arc<Model>,
        urdf: String,
        frame: String,
        axes: Vec<usize>,
        rest: bool,
        features: serde_json::Value,
    ) -> Self {
        Self {
            model,
            urdf,
            frame,
            axes,
            rest,
            features,
            subject: "R1".into(),
            seed: 1,
            trials: 4,
            dt: 0.02,
            duration: [0.8, 1.2],
            n_windows: 4,
            profile: None,
            trial_weight_sigma: 0.0,
            noise_deg: 0.1,
            velocity_noise_deg_s: 0.5,
            solver: "sqp".into(),
            max_duration_draws: 3,
            conditions: Vec::new(),
        }
    }

    /// The features, freshly built and prepared for the model.
    fn feature_set(&self) -> Result<FeatureSet, String> {
        let mut set = FeatureSet {
            features: serde_json::from_value(self.features.clone()).map_err(|e| e.to_string())?,
        };
        set.prepare(&self.model).map_err(|e| e.to_string())?;
        Ok(set)
    }

    /// Checks every field against the model and the task; the error's field is the
    /// `[simulate]` key (`conditions[2].q0`, `duration`, `profile`, …): trials in 1…999,
    /// `0 < dt ≤ 0.1`, `0 < lo ≤ hi ≤ 60` s with at least max(2, N_w) knots in the shortest
    /// movement, finite non-negative σs, a known solver, at least one condition with a unique
    /// file-name label, `q0` of the model's n joints within its position limits, a target of
    /// one finite value per task axis at least [`MIN_TASK_DISTANCE`] from the start, and a
    /// profile whose columns are the features.
    pub fn validate(&self) -> Result<(), DataError> {
        let nonneg = |field: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(config_error(field, format!("{v} must be finite and ≥ 0")))
            }
        };
        if !(1..=999).contains(&self.trials) {
            return Err(config_error(
                "trials",
                format!("{} must lie in 1…999", self.trials),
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
        let n_w = self
            .profile
            .as_ref()
            .map_or(self.n_windows, |p| p.n_windows());
        let [lo, hi] = self.duration;
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi && hi <= 60.0) {
            return Err(config_error(
                "duration",
                format!("[{lo}, {hi}] s must satisfy 0 < lo ≤ hi ≤ 60 (positive durations)"),
            ));
        }
        if ((lo / self.dt).round() as usize) < n_w.max(2) {
            return Err(config_error(
                "duration",
                format!(
                    "the shortest movement, {lo} s, has fewer knots of {} s than the profile's {n_w} windows (and at least 2)",
                    self.dt
                ),
            ));
        }
        let longest = (hi / self.dt).round();
        if longest > MAX_KNOTS as f64 {
            return Err(config_error(
                "dt",
                format!(
                    "{} s makes the longest movement, {hi} s, {longest} knots: at most {MAX_KNOTS} per movement",
                    self.dt
                ),
            ));
        }
        nonneg("trial_weight_sigma", self.trial_weight_sigma)?;
        nonneg("noise_deg", self.noise_deg)?;
        nonneg("velocity_noise_deg_s", self.velocity_noise_deg_s)?;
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
        if self.max_duration_draws == 0 {
            return Err(config_error(
                "max_duration_draws",
                "at least one draw is needed",
            ));
        }
        let features = self
            .feature_set()
            .map_err(|e| config_error("features", e))?;
        if let Some(p) = &self.profile {
            p.validate(&features.names())
                .map_err(|e| config_error("profile", e.to_string()))?;
        }
        let model = &self.model;
        let frame = model
            .frame_id(&self.frame)
            .map_err(|e| config_error("frame", e.to_string()))?;
        if self.conditions.is_empty() {
            return Err(config_error(
                "conditions",
                "at least one condition ([[simulate.conditions]] with id, q0, target) is needed",
            ));
        }
        let (q_lo, q_hi) = (model.lower_position_limit(), model.upper_position_limit());
        let mut data = Data::<f64>::new(model);
        for (i, c) in self.conditions.iter().enumerate() {
            let key = |k: &str| format!("conditions[{i}].{k}");
            let ok = !c.id.is_empty()
                && c.id
                    .chars()
                    .all(|ch| ch.is_ascii_alphanumeric() || ch == '_' || ch == '-');
            if !ok {
                return Err(config_error(
                    key("id"),
                    format!(
                        "'{}' must be letters, digits, '_' or '-' (it names files)",
                        c.id
                    ),
                ));
            }
            if self.conditions[..i].iter().any(|o| o.id == c.id) {
                return Err(config_error(
                    key("id"),
                    format!("duplicate condition id '{}'", c.id),
                ));
            }
            if c.q0.len() != model.nq() {
                return Err(config_error(
                    key("q0"),
                    format!(
                        "wrong length: {} angle(s), the model ({}) has {} joints ({})",
                        c.q0.len(),
                        self.urdf,
                        model.nq(),
                        model.joint_names().join(", ")
                    ),
                ));
            }
            for (j, &q) in c.q0.iter().enumerate() {
                if !(q.is_finite() && q >= q_lo[j] && q <= q_hi[j]) {
                    return Err(config_error(
                        key("q0"),
                        format!(
                            "[{j}] = {q} rad lies outside joint {}'s limits [{}, {}]",
                            model.joint_names()[j],
                            q_lo[j],
                            q_hi[j]
                        ),
                    ));
                }
            }
            if c.target.len() != self.axes.len() {
                return Err(config_error(
                    key("target"),
                    format!(
                        "{} value(s), the task fixes {} axis/axes ({})",
                        c.target.len(),
                        self.axes.len(),
                        self.axes_label()
                    ),
                ));
            }
            if !c.target.iter().all(|v| v.is_finite()) {
                return Err(config_error(key("target"), "coordinates must be finite"));
            }
            model.forward_kinematics(&mut data, &c.q0);
            let start = model.frame_position(&data, frame);
            let distance = self
                .axes
                .iter()
                .zip(&c.target)
                .map(|(&a, t)| (start[a] - t).abs())
                .fold(0.0, f64::max);
            if distance < MIN_TASK_DISTANCE {
                return Err(config_error(
                    key("target"),
                    format!(
                        "{} starts {distance:.4} m from the target (less than {MIN_TASK_DISTANCE} m): nothing to reach",
                        self.frame
                    ),
                ));
            }
        }
        Ok(())
    }

    /// `"x, y, z"`.
    fn axes_label(&self) -> String {
        self.axes
            .iter()
            .map(|&a| axis_name(a))
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// The DOC of condition `c` with `weights` over `horizon` knots (module documentation).
    fn problem(
        &self,
        c: &TaskCondition,
        weights: &WeightSchedule,
        horizon: usize,
    ) -> Result<OcpProblem, String> {
        let model = &self.model;
        let dynamics: Arc<dyn Dynamics> = Arc::new(
            RigidBodyDynamics::new(model.clone(), self.dt, Integrator::SemiImplicitEuler)
                .map_err(|e| e.to_string())?,
        );
        let frame_id = model.frame_id(&self.frame).map_err(|e| e.to_string())?;
        let target = TerminalConstraint {
            frame: self.frame.clone(),
            frame_id,
            axes: self.axes.clone(),
            values: c.target.clone(),
            rest: self.rest,
        };
        let bounds = Bounds {
            q_lower: model.lower_position_limit(),
            q_upper: model.upper_position_limit(),
            v_max: model.velocity_limit(),
            tau_max: model.effort_limit(),
        };
        OcpProblem::new(
            dynamics,
            self.feature_set()?,
            weights.clone(),
            horizon,
            c.q0.clone(),
            target,
            bounds,
        )
        .map_err(|e| e.to_string())
    }

    /// The terminal error (m, largest over the axes) and speed (rad/s, ‖v_T‖∞) of a solution,
    /// or why it is rejected: not converged, not finite, or (with `rest`, the speed too) above
    /// [`ACCEPT_TOLERANCE`].
    fn check(&self, problem: &OcpProblem, solution: &OcpSolution) -> Result<(f64, f64), String> {
        if solution.status != SolveStatus::Converged {
            return Err(format!(
                "status {:?} after {} iterations",
                solution.status, solution.iterations
            ));
        }
        let (xs, us) = (&solution.trajectory.xs, &solution.trajectory.us);
        if xs.len() != problem.horizon + 1 || us.len() != problem.horizon {
            return Err("the solution has the wrong number of knots".into());
        }
        if !xs.iter().chain(us).all(|x| x.iter().all(|v| v.is_finite())) {
            return Err("the solution is not finite".into());
        }
        let (err, speed) = self.terminal(problem, xs[problem.horizon].as_slice());
        if err > ACCEPT_TOLERANCE || (self.rest && speed > ACCEPT_TOLERANCE) {
            return Err(format!(
                "terminal error {err:.3e} m, terminal speed {speed:.3e} rad/s"
            ));
        }
        Ok((err, speed))
    }

    /// The terminal error (m) and speed (rad/s) of the state `x_t`.
    fn terminal(&self, problem: &OcpProblem, x_t: &[f64]) -> (f64, f64) {
        let n = self.model.nv();
        let p = self.frame_position(&x_t[..n], problem.target.frame_id);
        let err = self
            .axes
            .iter()
            .zip(&problem.target.values)
            .map(|(&a, t)| (p[a] - t).abs())
            .fold(0.0, f64::max);
        let speed = x_t[n..2 * n].iter().fold(0.0, |m: f64, v| m.max(v.abs()));
        (err, speed)
    }

    fn frame_position(&self, q: &[f64], frame: usize) -> [f64; 3] {
        let mut data = Data::<f64>::new(&self.model);
        self.model.forward_kinematics(&mut data, q);
        let p = self.model.frame_position(&data, frame);
        [p[0], p[1], p[2]]
    }

    /// The manifest's `[pipeline]`: the recordings are the movement (`segment = false`), no
    /// filter, joint speed, `dt`.
    pub fn pipeline(&self) -> PipelineConfig {
        PipelineConfig {
            dt: self.dt,
            filter_order: 0,
            onset_speed: SpeedSignal::Joint,
            segment: false,
            ..PipelineConfig::default()
        }
    }
}

/// The default profile of a task simulation, built for its features (columns in their order)
/// over `n_windows` windows, after the reaching study's shape ([`super::default_profile`]):
/// `W_0[s, i] = w̄_i · m_i(φ_s)` with the window centres `φ_s = (s + ½)/N_w` and
/// - the first feature `m(φ) = 1 + 4 (e^{−(φ/0.15)²} + e^{−((1−φ)/0.15)²})` (dominant at onset
///   and termination), the second `m(φ) = 0.5 + 8 e^{−((φ − ½)/0.2)²}` (mid-movement), the
///   others `m = 0.25`;
/// - the scales `w̄_i = 1 / (n_f Φ_i)` with `Φ_i` feature i's total over the reach of the
///   first condition at the mean duration under unit weights (one window), so that each feature
///   would contribute about `1/n_f` of that reach's cost (`w̄_i = 1` when `Φ_i ≤ 1e-12`).
///
/// An error (field `profile`) when that reference reach cannot be solved: then give a
/// `profile` file.
pub fn default_task_profile(sim: &TaskSimulation) -> Result<WeightSchedule, DataError> {
    let features = sim.feature_set().map_err(|e| config_error("features", e))?;
    let names = features.names();
    let n_f = names.len();
    let c = sim
        .conditions
        .first()
        .ok_or_else(|| config_error("conditions", "the default profile needs a first condition"))?;
    let unit = WeightSchedule {
        features: names.clone(),
        windows: vec![vec![1.0; n_f]],
    };
    let horizon = (((sim.duration[0] + sim.duration[1]) / 2.0 / sim.dt).round() as usize).max(2);
    let problem = sim
        .problem(c, &unit, horizon)
        .map_err(|e| config_error("profile", e))?;
    let solvers = solvers()?;
    let solution = solvers
        .iter()
        .map(|s| s.solve(&problem, None, &mut |_| {}))
        .find(|s| s.status == SolveStatus::Converged)
        .ok_or_else(|| {
            config_error(
                "profile",
                format!(
                    "the reference reach of condition {} under unit weights (which scales the default profile) did not converge with either solver: give a profile file",
                    c.id
                ),
            )
        })?;
    let xs = &solution.trajectory.xs;
    let us = &solution.trajectory.us;
    let totals = problem
        .features
        .totals(&sim.model, sim.dt, xs, us, &problem.u_init, 1)
        .map_err(|e| config_error("profile", e.to_string()))?
        .per_window;
    let scale: Vec<f64> = (0..n_f)
        .map(|i| {
            let phi = totals[(0, i)];
            if phi > 1e-12 {
                1.0 / (n_f as f64 * phi)
            } else {
                1.0
            }
        })
        .collect();
    let n_w = sim.n_windows.max(1);
    let windows = (0..n_w)
        .map(|s| {
            let phi = (s as f64 + 0.5) / n_w as f64;
            let bump = |c: f64, w: f64| (-((phi - c) / w).powi(2)).exp();
            scale
                .iter()
                .enumerate()
                .map(|(i, w)| {
                    w * match i {
                        0 => 1.0 + 4.0 * (bump(0.0, 0.15) + bump(1.0, 0.15)),
                        1 => 0.5 + 8.0 * bump(0.5, 0.2),
                        _ => 0.25,
                    }
                })
                .collect()
        })
        .collect();
    Ok(WeightSchedule {
        features: names,
        windows,
    })
}

fn solvers() -> Result<Vec<Box<dyn OcpSolver>>, DataError> {
    SOLVER_NAMES
        .iter()
        .map(|n| solver_by_name(n).map_err(|e| config_error("solver", e)))
        .collect()
}

/// `truth/R1/C1_01.trajectory.json`: the noiseless solution of a task trial.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TaskTrajectory {
    /// Subject id.
    pub subject: String,
    /// Condition id (the trial's posture).
    pub posture: String,
    /// Trial number.
    pub trial: u32,
    /// Knot spacing (s).
    pub dt: f64,
    /// Knots T.
    pub horizon: usize,
    /// Start posture (rad).
    pub q0: Vec<f64>,
    /// Target (m), one value per task axis.
    pub target: Vec<f64>,
    /// Joint angles (rad), knots 0…T.
    pub q: Vec<Vec<f64>>,
    /// Joint velocities (rad/s), knots 0…T.
    pub v: Vec<Vec<f64>>,
    /// Joint torques (N·m), knots 0…T−1.
    pub u: Vec<Vec<f64>>,
    /// `g(q0)`, the "previous" torque at knot 0 (N·m).
    pub u_init: Vec<f64>,
    /// Ground-truth cost `Σ_s w_sᵀ Φ_s`.
    pub cost: f64,
    /// Per-window feature totals `Φ_si` (N_w × n_f).
    pub feature_totals: Vec<Vec<f64>>,
    /// Each feature's share of the cost.
    pub shares: Vec<f64>,
    /// World position of the task frame at knot T (m).
    pub terminal_position: [f64; 3],
    /// The solver whose solution was accepted.
    pub solver: String,
    /// Its iterations.
    pub iterations: usize,
}

/// `truth/index.json` of a task dataset.
#[derive(Clone, Debug, Serialize)]
pub struct TaskTruthIndex {
    /// `moirl simulate --study` and the crate version.
    pub generator: String,
    /// The simulation (the model as its URDF path).
    pub config: TaskSimulation,
    /// Feature names, the columns of every schedule.
    pub features: Vec<String>,
    /// The profile `W_0` file (relative to the dataset folder).
    pub profile: String,
    /// The written trials, in manifest order.
    pub trials: Vec<TruthTrial>,
    /// The trials left out.
    pub failed: Vec<FailedTrial>,
}

struct TaskShared<'a> {
    sim: &'a TaskSimulation,
    dir: &'a Path,
    profile: WeightSchedule,
    solvers: Vec<Box<dyn OcpSolver>>,
}

/// Simulates a task dataset (module documentation) into `out`, written whole or not at all as
/// [`super::simulate`] does, calling `progress(done, total)` after each trial. `sim` is
/// validated first; trials whose solves all fail are left out and reported.
pub fn simulate_task(
    sim: &TaskSimulation,
    out: &Path,
    options: &SimulateOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<SimulationSummary, DataError> {
    let start = Instant::now();
    sim.validate()?;
    let profile = match &sim.profile {
        Some(p) => p.clone(),
        None => default_task_profile(sim)?,
    };
    write_whole(out, options, start, |dir| {
        generate_task(sim, profile, dir, options, progress)
    })
}

fn generate_task(
    sim: &TaskSimulation,
    profile: WeightSchedule,
    dir: &Path,
    options: &SimulateOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<SimulationSummary, DataError> {
    let features = profile.features.clone();
    let shared = TaskShared {
        sim,
        dir,
        profile,
        solvers: solvers()?,
    };
    let jobs: Vec<(usize, usize)> = (0..sim.conditions.len())
        .flat_map(|c| (0..sim.trials).map(move |t| (c, t)))
        .collect();
    let total = jobs.len();
    let outcomes = run_parallel(
        total,
        options.jobs,
        progress,
        |i| run_task_trial(&shared, jobs[i].0, jobs[i].1),
        |i, what| {
            let (c, t) = jobs[i];
            Outcome::Failed(FailedTrial {
                subject: sim.subject.clone(),
                posture: sim.conditions[c].id.clone(),
                trial: (t + 1) as u32,
                solves: 0,
                reason: format!("internal error: {what}"),
            })
        },
    )?;
    let (summary, trials) = gather(outcomes, SimulationSummary::empty(dir, 1, total, &features))?;
    let target_of: BTreeMap<&str, &TaskCondition> =
        sim.conditions.iter().map(|c| (c.id.as_str(), c)).collect();
    let manifest = Manifest {
        pipeline: sim.pipeline(),
        subjects: vec![SubjectEntry {
            id: sim.subject.clone(),
            sex: None,
            body_mass: None,
            upper_arm: None,
            forearm: None,
            hand: None,
            target: None,
        }],
        trials: trials
            .iter()
            .filter_map(|t| {
                Some(TrialEntry {
                    subject: t.subject.clone(),
                    posture: t.posture.clone(),
                    trial: t.trial,
                    file: t.joints.clone()?,
                    kind: TrialKind::Joints,
                    target: Some(TargetValue::Vector(
                        target_of.get(t.posture.as_str())?.target.clone(),
                    )),
                })
            })
            .collect(),
        ..Default::default()
    };
    let truth_dir = dir.join(TRUTH_DIR);
    write_json(&truth_dir.join("profile.json"), &shared.profile)?;
    let index = TaskTruthIndex {
        generator: format!("moirl simulate --study {}", env!("CARGO_PKG_VERSION")),
        config: sim.clone(),
        features,
        profile: format!("{TRUTH_DIR}/profile.json"),
        trials,
        failed: summary.failed.clone(),
    };
    write_json(&truth_dir.join(TRUTH_INDEX_FILE), &index)?;
    write_text(&truth_dir.join("README.md"), &task_readme(sim, &index))?;
    // the manifest last: a dataset folder with a manifest is complete
    manifest.save(dir)?;
    Ok(summary)
}

/// Simulates one trial of condition `c` and writes its files; never panics on a solver failure.
fn run_task_trial(shared: &TaskShared, c: usize, t: usize) -> Outcome {
    let sim = shared.sim;
    let cond = &sim.conditions[c];
    let trial = (t + 1) as u32;
    let width = sim.trials.to_string().len().max(2);
    let stem = format!("{}/{}_{trial:0width$}", sim.subject, cond.id);
    let failed = |solves: usize, reason: String| {
        Outcome::Failed(FailedTrial {
            subject: sim.subject.clone(),
            posture: cond.id.clone(),
            trial,
            solves,
            reason,
        })
    };
    // stream index 0 for the one subject, as the reaching study's subject 0
    let mut wrng = stream_rng(sim.seed, Stream::TrialWeights, &[0, c, t]);
    let weights = WeightSchedule {
        features: shared.profile.features.clone(),
        windows: shared
            .profile
            .windows
            .iter()
            .map(|row| {
                row.iter()
                    .map(|w| w * (sim.trial_weight_sigma * standard_normal(&mut wrng)).exp())
                    .collect()
            })
            .collect(),
    };
    let mut drng = stream_rng(sim.seed, Stream::Duration, &[0, c, t]);
    let [lo, hi] = sim.duration;
    let attempt = solve_drawing_durations(
        &shared.solvers,
        &sim.solver,
        sim.max_duration_draws,
        || uniform(&mut drng, lo, hi),
        sim.dt,
        weights.n_windows().max(2),
        |horizon| sim.problem(cond, &weights, horizon),
        |problem, solution| sim.check(problem, solution),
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
        Err((solves, reason)) => return failed(solves, reason),
    };
    let n = sim.model.nv();
    let horizon = problem.horizon;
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
    let totals = match problem.features.totals(
        &sim.model,
        sim.dt,
        &xs,
        &us,
        &problem.u_init,
        weights.n_windows(),
    ) {
        Ok(t) => t.per_window,
        Err(e) => return failed(solves, format!("feature totals: {e}")),
    };
    let shares = weights.shares(&totals);
    let q: Vec<Vec<f64>> = xs.iter().map(|x| x[..n].to_vec()).collect();
    let v: Vec<Vec<f64>> = xs.iter().map(|x| x[n..2 * n].to_vec()).collect();
    let clock = |k: usize| (k as f64 * sim.dt * 1e9).round() / 1e9;
    let trajectory = TaskTrajectory {
        subject: sim.subject.clone(),
        posture: cond.id.clone(),
        trial,
        dt: sim.dt,
        horizon,
        q0: cond.q0.clone(),
        target: cond.target.clone(),
        q: q.clone(),
        v: v.clone(),
        u: us.iter().map(|u| u[..n].to_vec()).collect(),
        u_init: problem.u_init.to_vec(),
        cost: weights.cost(&totals),
        feature_totals: totals
            .row_iter()
            .map(|r| r.iter().copied().collect())
            .collect(),
        shares: shares.clone(),
        terminal_position: sim.frame_position(&q[horizon], problem.target.frame_id),
        solver: shared.solvers[si].name().to_string(),
        iterations: solution.iterations,
    };
    // the recording: every knot, with white noise on the angles and the velocities
    let mut rng = stream_rng(sim.seed, Stream::JointNoise, &[0, c, t]);
    let (sq, sv) = (
        sim.noise_deg.to_radians(),
        sim.velocity_noise_deg_s.to_radians(),
    );
    let mut jitter = |rows: &[Vec<f64>], sd: f64| -> Vec<Vec<f64>> {
        rows.iter()
            .map(|r| {
                r.iter()
                    .map(|x| x + sd * standard_normal(&mut rng))
                    .collect()
            })
            .collect()
    };
    let recording = Recording::Joints(JointSamples {
        time: (0..=horizon).map(clock).collect(),
        q: jitter(&q, sq),
        v: Some(jitter(&v, sv)),
    });
    let entry = TrialEntry {
        subject: sim.subject.clone(),
        posture: cond.id.clone(),
        trial,
        file: format!("{stem}.csv"),
        kind: TrialKind::Joints,
        target: Some(TargetValue::Vector(cond.target.clone())),
    };
    // the recording must make a demonstration of the pipeline (as a load would)
    let subject = Subject {
        id: sim.subject.clone(),
        arm: None,
        target: f64::NAN,
        sources: [crate::data::dataset::LengthSource::Manifest; 4],
    };
    if let Err(e) = process_recording(&recording, &subject, &entry, &entry.file, &sim.pipeline()) {
        return failed(solves, format!("the pipeline refuses the recording: {e}"));
    }
    let truth = TruthTrial {
        subject: sim.subject.clone(),
        posture: cond.id.clone(),
        trial,
        markers: None,
        joints: Some(entry.file.clone()),
        weights: format!("{TRUTH_DIR}/{stem}.weights.json"),
        trajectory: format!("{TRUTH_DIR}/{stem}.trajectory.json"),
        duration: horizon as f64 * sim.dt,
        horizon,
        solver: shared.solvers[si].name().to_string(),
        solves,
        duration_draws: draws,
        noise_redraws: 0,
    };
    let written = (|| -> Result<(), DataError> {
        write_trial(shared.dir, &entry, &recording, &MarkerConfig::default())?;
        write_json(&shared.dir.join(&truth.weights), &weights)?;
        write_json(&shared.dir.join(&truth.trajectory), &trajectory)?;
        Ok(())
    })();
    match written {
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

/// The text of a task dataset's `truth/README.md`.
fn task_readme(sim: &TaskSimulation, index: &TaskTruthIndex) -> String {
    let conditions: Vec<String> = sim
        .conditions
        .iter()
        .map(|c| format!("{} (q0 {:?} rad, target {:?} m)", c.id, c.q0, c.target))
        .collect();
    let lines = [
        "# Ground truth of a simulated task dataset".to_string(),
        String::new(),
        format!(
            "Made by `{}` with seed {}: the model {} (subject {}), conditions {}; {} trials per \
             condition. {} trials written, {} left out (`index.json`, `failed`).",
            index.generator,
            sim.seed,
            sim.urdf,
            sim.subject,
            conditions.join(", "),
            sim.trials,
            index.trials.len(),
            index.failed.len()
        ),
        String::new(),
        format!(
            "Each trial is the study's DOC: dt = {} s, T = duration / dt knots with the duration \
             drawn uniformly in [{}, {}] s, the features {:?}, start at rest at q0, frame `{}` at \
             the target on the world axes {} at knot T{}, URDF bounds; cost sum_s w_s . Phi_s \
             over the profile's windows by phase, the weights the profile times exp({} z) per \
             entry.",
            sim.dt,
            sim.duration[0],
            sim.duration[1],
            index.features,
            sim.frame,
            sim.axes_label(),
            if sim.rest { " and v_T = 0" } else { "" },
            sim.trial_weight_sigma
        ),
        String::new(),
        format!(
            "Recordings: the movement only (manifest `segment = false`), every knot, joint CSV \
             time,q1..qn,v1..vn with N(0, {} deg) on the angles and N(0, {} deg/s) on the \
             velocities.",
            sim.noise_deg, sim.velocity_noise_deg_s
        ),
        String::new(),
        "Files: `truth/profile.json` the profile W_0; `truth/<subject>/<condition>_<trial>.weights.json` \
         the trial's schedule; `…trajectory.json` the noiseless q, v (knots 0..T), u (0..T-1), \
         per-window feature totals, shares, the frame's terminal position."
            .to_string(),
    ];
    let mut text = lines.join("\n");
    text.push('\n');
    text
}
