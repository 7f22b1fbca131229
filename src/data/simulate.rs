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
};
use super::error::{DataError, Location};
use super::kinematics::{hand_position, markers_from_joints, SegmentLengths};
use super::mocap::MarkerConfig;
use super::pipeline::process_recording;
use super::samples::{JointSamples, MarkerSamples, Recording};
use crate::cost::{FeatureSet, WeightSchedule};
use crate::dynamics::human_arm::{human_arm_model, ArmAnthropometrics, Sex};
use crate::dynamics::{Data, Dynamics, Integrator, Model, RigidBodyDynamics};
use crate::ocp::{
    solver_by_name, Bounds, OcpProblem, OcpSolution, OcpSolver, SolveStatus, TerminalConstraint,
    SOLVER_NAMES,
};
mod config;
mod random;
mod realism;
pub mod task;
mod truth;
pub(crate) use config::config_error;
pub use config::{
    check_posture, default_postures, default_profile, AnthropometricDistribution, DriftModel,
    NoiseConfig, OutputFormat, Posture, SimulationConfig, StatureDistribution, MIN_REACH_DISTANCE,
    REFERENCE_UNIFORM_WEIGHTS,
};
use random::{standard_normal, stream_rng, truncated_normal, uniform, Stream};
pub use realism::{
    natural_cubic_spline, MismatchFactors, ModelMismatch, Preset, TrueArm, MAX_MISMATCH_SIGMA,
};
pub use task::{default_task_profile, simulate_task, TaskCondition, TaskSimulation};
use truth::truth_readme;
pub use truth::{
    read_feature_totals, read_truth_index, read_truth_trajectory, read_truth_trials, TruthIndex,
    TruthSubject, TruthTrajectory, TruthTrial, JOINTS_DIR, TRUTH_DIR, TRUTH_INDEX_FILE,
};

use crate::cost::features::Energy;
use crate::dynamics::parse_urdf;
use rand::rngs::StdRng;
use rand::RngExt;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::f64::consts::TAU;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// Largest terminal error of an accepted solve: `|x_hand(T) − target|` (m) and `‖v_T‖∞` (rad/s).
pub const ACCEPT_TOLERANCE: f64 = 1e-6;

/// Most draws of one subject before the simulation gives up (see [`check_posture`]).
pub const MAX_SUBJECT_DRAWS: usize = 1000;

/// Most noise draws per recording: a noisy recording in which the pipeline
/// ([`process_recording`] with [`SimulationConfig::pipeline`]) finds no movement onset or
/// offset is drawn again, at most this many times in all.
pub const MAX_NOISE_DRAWS: usize = 20;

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
