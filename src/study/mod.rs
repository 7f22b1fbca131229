//! The reaching study's protocols on a dataset: which demonstrations each fit learns from,
//! which trials each learned cost predicts, and the RMSE tables.
//!
//! - **SDPD** (subject- and posture-dependent): one fit per subject × posture, from `k` (default
//!   3) random demonstrations of that subject and posture; it predicts every trial of that
//!   subject and posture.
//! - **SDPI** (subject-dependent, posture-independent): one fit per subject, from one random
//!   demonstration per posture; it predicts every trial of the subject.
//! - **SIPI** (subject- and posture-independent): one fit from one random demonstration per
//!   subject × posture; it predicts every trial.
//! - **Oracle** (only when the dataset has a ground truth, `truth/profile.json` beside its
//!   manifest, as `moirl simulate` writes and the devset has): no fit; the true profile
//!   ([`StudySettings::truth`]) predicts every trial under the run's DOC. It is the row a learned
//!   cost is measured against (`summary.md`, "Against the truth").
//! - **Baseline**: a subject-dependent fixed-weight (N_w = 1) bilevel fit from one random
//!   demonstration per posture, predicting every trial of the subject (as the study's baseline).
//!   It learns from the same demonstrations as SDPI under the same seed, so the two fits of a
//!   subject differ only in the algorithm and in N_w.
//!
//! A trial's prediction is the DOC of the trial's own problem — the subject's arm model, the
//! trial's recorded start posture, the subject's target, its T_d knots — under the learned
//! weights; its error is the RMSE of q1 and q2 (degrees) over knots 0…T_d against the recording.
//! Trials a fit learned from are reported apart from the held-out ones.
//!
//! The random choices come from one seed, drawn before any fit runs; fits run in parallel
//! (rayon) and their results do not depend on the thread count.

pub mod calibration;
pub mod config;
pub mod export;
mod figures;
mod report;
pub mod results;

pub use calibration::{calibrated_models, end_posture_scale, Calibration};
pub use config::{AlgorithmChoice, StudyConfig, StudyModel, StudyTask};
pub use figures::{trial_figure, write_figures};
pub use report::{
    calibration_markdown, compare_report, history_json, profile_correlation, rmse_csv, run_summary,
    summary_markdown, truth_markdown, truth_rows, weights_json, write_tables, PairedDifference,
    TruthRow,
};
pub use results::{load_run, merge, LoadedRun, Recordings, RunDir, RunManifest, Shard};

use crate::cost::{FeatureSet, WeightSchedule};
use crate::data::Demonstration as Recorded;
use crate::dynamics::{Integrator, Model, RigidBodyDynamics};
use crate::error::IrlError;
use crate::irl::{
    Bilevel, BilevelSettings, Demonstration, GradientIrl, GradientIrlSettings, IrlAlgorithm,
    IrlIteration, MoIrl, MoIrlSettings,
};
use crate::ocp::{Bounds, OcpProblem, OcpSolver, SolveStatus, TerminalConstraint};
use nalgebra::{DMatrix, DVector};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::Arc;

/// One of the study's protocols.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Protocol {
    /// Subject- and posture-dependent.
    Sdpd,
    /// Subject-dependent, posture-independent.
    Sdpi,
    /// Subject- and posture-independent.
    Sipi,
    /// The fixed-weight subject-dependent bilevel baseline.
    Baseline,
    /// A given schedule applied to every trial (`moirl evaluate`; no fit).
    Fixed,
    /// The dataset's true profile applied to every trial (no fit; needs
    /// [`StudySettings::truth`]).
    Oracle,
}

impl Protocol {
    /// Lower-case name (`sdpd`, `sdpi`, `sipi`, `baseline`).
    pub fn name(self) -> &'static str {
        match self {
            Protocol::Sdpd => "sdpd",
            Protocol::Sdpi => "sdpi",
            Protocol::Sipi => "sipi",
            Protocol::Baseline => "baseline",
            Protocol::Fixed => "fixed",
            Protocol::Oracle => "oracle",
        }
    }
}

impl std::str::FromStr for Protocol {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "sdpd" => Ok(Protocol::Sdpd),
            "sdpi" => Ok(Protocol::Sdpi),
            "sipi" => Ok(Protocol::Sipi),
            "baseline" => Ok(Protocol::Baseline),
            "fixed" => Ok(Protocol::Fixed),
            "oracle" => Ok(Protocol::Oracle),
            other => Err(format!(
                "unknown protocol '{other}' (known: sdpd, sdpi, sipi, baseline)"
            )),
        }
    }
}

/// Which IRL algorithm a protocol's fits use.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Algorithm {
    /// MO-IRL with time-varying weights.
    Moirl(MoIrlSettings),
    /// Bilevel IOC.
    Bilevel(BilevelSettings),
    /// Gradient IRL: the merit's exact gradient from the solution sensitivities.
    Gradient(GradientIrlSettings),
}

impl Algorithm {
    fn boxed(&self) -> Box<dyn IrlAlgorithm> {
        match self {
            Algorithm::Moirl(s) => Box::new(MoIrl {
                settings: s.clone(),
            }),
            Algorithm::Bilevel(s) => Box::new(Bilevel {
                settings: s.clone(),
            }),
            Algorithm::Gradient(s) => Box::new(GradientIrl {
                settings: s.clone(),
            }),
        }
    }
}

/// Settings of a protocol run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StudySettings {
    /// The algorithm of the protocol's fits (the baseline is always bilevel with N_w = 1).
    /// Default: gradient IRL with validated shrinkage toward the fixed-weight fit
    /// ([`GradientIrlSettings::default`]), chosen by `examples/bench_learning.rs` on the
    /// realistic simulated dataset and the development set (README, "Choosing the learning
    /// algorithm").
    pub algorithm: Algorithm,
    /// Number of weight windows N_w; default ⌊min_d T_d / 2⌋ over each fit's demonstrations.
    pub n_windows: Option<usize>,
    /// DOC variant: false (the study's) constrains only the hand's x at knot T; true adds v_T = 0.
    pub rest: bool,
    /// Seed of the random choice of training demonstrations.
    pub seed: u64,
    /// Demonstrations per SDPD fit (default 3).
    pub sdpd_demonstrations: usize,
    /// The dataset's true weight profile (`truth/profile.json`, raw-feature units, columns in
    /// [`FeatureSet::reaching_study`]'s order), which the [`Protocol::Oracle`] case predicts with;
    /// None for a dataset without a ground truth.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub truth: Option<WeightSchedule>,
    /// The study's model, task frame and axes, and features ([`StudyConfig`]); the reaching
    /// study's by default (then left out of `run.json`).
    #[serde(default, skip_serializing_if = "StudyTask::is_default")]
    pub task: StudyTask,
    /// How each subject's arm is fitted to its recordings before the DOCs are built
    /// ([`calibration`]); default [`Calibration::EndPosture`] (from each fit's training
    /// demonstrations). A run file without it ran uncalibrated ([`Calibration::Off`]).
    #[serde(default)]
    pub calibration: Calibration,
    /// The settings of the [`Protocol::Baseline`] fits (bilevel IOC with N_w = 1; also the
    /// `bilevel` row of [`compare_algorithms`]). Default [`BilevelSettings::default`]; a run
    /// file without it ran the baseline's inner solves with the solver as given
    /// ([`BilevelSettings::solver_as_given`]), so it is another run.
    #[serde(default = "BilevelSettings::solver_as_given")]
    pub baseline: BilevelSettings,
}

impl Default for StudySettings {
    fn default() -> Self {
        Self {
            algorithm: Algorithm::Gradient(GradientIrlSettings::default()),
            n_windows: None,
            rest: false,
            seed: 1,
            sdpd_demonstrations: 3,
            truth: None,
            task: StudyTask::default(),
            calibration: Calibration::EndPosture,
            baseline: BilevelSettings::default(),
        }
    }
}

/// One fit of a protocol: its training demonstrations and the trials it predicts (indices into
/// the dataset's demonstrations).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FitCase {
    /// The protocol.
    pub protocol: Protocol,
    /// `sdpd/S01/P1`, `sdpi/S01`, `sipi`, `baseline/S01`.
    pub id: String,
    /// Training demonstrations.
    pub training: Vec<usize>,
    /// Trials it predicts.
    pub covered: Vec<usize>,
}

/// The fits of `protocol` over `demos`, with training demonstrations drawn from `seed`.
/// Groups without enough demonstrations use what they have (at least one).
pub fn plan(protocol: Protocol, demos: &[Recorded], settings: &StudySettings) -> Vec<FitCase> {
    // The baseline draws as SDPI does: the same demonstrations per subject.
    let stream = match protocol {
        Protocol::Baseline => Protocol::Sdpi,
        p => p,
    };
    let mut rng =
        StdRng::seed_from_u64(settings.seed ^ (stream as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let mut by_subject: BTreeMap<&str, BTreeMap<&str, Vec<usize>>> = BTreeMap::new();
    for (i, d) in demos.iter().enumerate() {
        by_subject
            .entry(&d.subject)
            .or_default()
            .entry(&d.posture)
            .or_default()
            .push(i);
    }
    let pick = |pool: &[usize], k: usize, rng: &mut StdRng| -> Vec<usize> {
        let mut pool = pool.to_vec();
        let mut chosen = Vec::new();
        while chosen.len() < k && !pool.is_empty() {
            let j = rng.random_range(0..pool.len());
            chosen.push(pool.swap_remove(j));
        }
        chosen.sort_unstable();
        chosen
    };
    let mut cases = Vec::new();
    match protocol {
        Protocol::Sdpd => {
            for (s, postures) in &by_subject {
                for (p, trials) in postures {
                    cases.push(FitCase {
                        protocol,
                        id: format!("sdpd/{s}/{p}"),
                        training: pick(trials, settings.sdpd_demonstrations, &mut rng),
                        covered: trials.clone(),
                    });
                }
            }
        }
        Protocol::Sdpi | Protocol::Baseline => {
            for (s, postures) in &by_subject {
                let training = postures
                    .values()
                    .flat_map(|t| pick(t, 1, &mut rng))
                    .collect();
                let covered = postures.values().flatten().copied().collect();
                cases.push(FitCase {
                    protocol,
                    id: format!("{}/{s}", protocol.name()),
                    training,
                    covered,
                });
            }
        }
        Protocol::Fixed => {}
        Protocol::Oracle => {
            if settings.truth.is_some() {
                cases.push(FitCase {
                    protocol,
                    id: "oracle".into(),
                    training: Vec::new(),
                    covered: (0..demos.len()).collect(),
                });
            }
        }
        Protocol::Sipi => {
            let training = by_subject
                .values()
                .flat_map(|p| p.values())
                .flat_map(|t| pick(t, 1, &mut rng))
                .collect();
            cases.push(FitCase {
                protocol,
                id: "sipi".into(),
                training,
                covered: (0..demos.len()).collect(),
            });
        }
    }
    cases
}

/// The true weight profile of a dataset with a ground truth: `DIR/truth/profile.json`
/// (`{"features": [...], "windows": [[...]]}`, as `moirl simulate` writes it and as the devset
/// has it), its columns put in [`FeatureSet::reaching_study`]'s order by name. None when the
/// file does not exist; an error naming the file when it cannot be read or lacks a feature.
pub fn truth_profile(dataset: &std::path::Path) -> Result<Option<WeightSchedule>, String> {
    truth_profile_for(dataset, &FeatureSet::reaching_study().names())
}

/// [`truth_profile`] with its columns put in the order of `names` (a study's features).
pub fn truth_profile_for(
    dataset: &std::path::Path,
    names: &[String],
) -> Result<Option<WeightSchedule>, String> {
    let path = dataset.join("truth").join("profile.json");
    if !path.is_file() {
        return Ok(None);
    }
    let file = path.display().to_string();
    let raw = WeightSchedule::from_file(&path).map_err(|e| e.to_string())?;
    schedule_in_order(raw, names, &file).map(Some)
}

/// `raw` (read from `file`) with its columns put in the order of `names` (a study's features):
/// a schedule without feature names must have exactly those columns; one with names must name
/// each of `names` (the error names the file and the missing column).
pub fn schedule_in_order(
    raw: WeightSchedule,
    names: &[String],
    file: &str,
) -> Result<WeightSchedule, String> {
    let names = names.to_vec();
    if raw.features.is_empty() {
        raw.validate(&names).map_err(|e| format!("{file}: {e}"))?;
        return Ok(WeightSchedule {
            features: names,
            windows: raw.windows,
        });
    }
    let columns: Vec<usize> = names
        .iter()
        .map(|n| {
            raw.features.iter().position(|f| f == n).ok_or_else(|| {
                format!("{file}: features: no column '{n}' (has {:?})", raw.features)
            })
        })
        .collect::<Result<_, _>>()?;
    Ok(WeightSchedule {
        windows: raw
            .windows
            .iter()
            .map(|row| columns.iter().map(|&c| row[c]).collect())
            .collect(),
        features: names,
    })
}

/// The DOC of a recorded trial: the subject's arm, the recorded start posture, the subject's
/// target for the fingertip's x at knot T_d, the URDF bounds, the study's seven features, and
/// `weights` (the reaching study's task: [`task_problem`] with [`StudyTask::default`]).
pub fn trial_problem(
    demo: &Recorded,
    model: Arc<Model>,
    weights: WeightSchedule,
    rest: bool,
) -> Result<OcpProblem, IrlError> {
    task_problem(demo, model, weights, rest, &StudyTask::default())
}

/// The target coordinates (m) of a trial under `task`: the trial's own `target` from the
/// manifest (one value per axis of the task), else the subject's (one-axis tasks; NaN for a
/// subject with neither a target nor anthropometrics is refused). The error says what is
/// missing or of the wrong length.
pub fn trial_target(demo: &Recorded, task: &StudyTask) -> Result<Vec<f64>, String> {
    let m = task.axes.len();
    match &demo.trial_target {
        Some(v) if v.len() == m => Ok(v.clone()),
        Some(v) => Err(format!(
            "its target has {} value(s), the study's task fixes {m} axis/axes ({})",
            v.len(),
            task.axes_label()
        )),
        None if m == 1 && demo.target.is_finite() => Ok(vec![demo.target]),
        None if m == 1 => Err(
            "no target: the trial has no `target` and its subject neither a `target` nor the anthropometrics to derive one from".into(),
        ),
        None => Err(format!(
            "no target of its own: the study's task fixes {m} axes ({}), so the trial needs `target = [...]` with {m} values in the manifest (the subject's target is one coordinate)",
            task.axes_label()
        )),
    }
}

/// Every trial's target under `task` ([`trial_target`]), checked before anything is fitted;
/// the error lists the trials at fault (at most 5).
pub fn check_targets(demos: &[Recorded], task: &StudyTask) -> Result<(), String> {
    let bad: Vec<String> = demos
        .iter()
        .filter_map(|d| {
            trial_target(d, task)
                .err()
                .map(|e| format!("{}: {e}", d.id()))
        })
        .collect();
    if bad.is_empty() {
        return Ok(());
    }
    let more = if bad.len() > 5 {
        format!(" (and {} more)", bad.len() - 5)
    } else {
        String::new()
    };
    Err(format!(
        "{} trial(s) without a usable target: {}{more}",
        bad.len(),
        bad[..bad.len().min(5)].join("; ")
    ))
}

/// The DOC of a recorded trial under a study's `task`: the subject's model, the recorded start
/// posture (at rest, or, for a recording that is the movement already — `segment = false` —
/// moving with its first sample's velocity), the trial's target ([`trial_target`]) for `task.frame`'s world
/// coordinates `task.axes` at knot T_d (with `rest`, also v_T = 0), the URDF bounds, the
/// task's features and `weights`.
pub fn task_problem(
    demo: &Recorded,
    model: Arc<Model>,
    weights: WeightSchedule,
    rest: bool,
    task: &StudyTask,
) -> Result<OcpProblem, IrlError> {
    let err = |reason: String| IrlError::Demonstration {
        demo: demo.id(),
        reason,
    };
    let dynamics = Arc::new(
        RigidBodyDynamics::new(model.clone(), demo.dt, Integrator::SemiImplicitEuler)
            .map_err(|e| err(e.to_string()))?,
    );
    let mut features = task.feature_set().map_err(err)?;
    features.prepare(&model).map_err(|e| err(e.to_string()))?;
    let frame_id = model
        .frame_id(&task.frame)
        .map_err(|e| err(e.to_string()))?;
    let target = TerminalConstraint {
        frame: task.frame.clone(),
        frame_id,
        axes: task.axes.clone(),
        values: trial_target(demo, task).map_err(err)?,
        rest,
    };
    let bounds = Bounds {
        q_lower: model.lower_position_limit(),
        q_upper: model.upper_position_limit(),
        v_max: model.velocity_limit(),
        tau_max: model.effort_limit(),
    };
    let q0 = demo
        .q
        .first()
        .map(|q| q.to_vec())
        .ok_or_else(|| err("no samples".into()))?;
    let problem = OcpProblem::new(dynamics, features, weights, demo.t_d(), q0, target, bounds)
        .map_err(|e| err(e.to_string()))?;
    match demo.v.first() {
        Some(v0) if !demo.starts_at_rest => problem
            .with_start_velocity(v0.clone())
            .map_err(|e| err(format!("its first sample's velocity: {e}"))),
        _ => Ok(problem),
    }
}

/// A recorded trial as an IRL demonstration (states `(q, v)` per knot, 2n entries).
pub fn irl_demonstration(demo: &Recorded) -> Demonstration {
    Demonstration {
        id: demo.id(),
        states: demo.states(),
    }
}

/// The outcome of one fit.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FitOutcome {
    /// The case.
    pub case: FitCase,
    /// The learned schedule (raw-feature units), or None if the fit failed.
    pub schedule: Option<WeightSchedule>,
    /// The schedule the fit started from.
    pub initial_schedule: Option<WeightSchedule>,
    /// The error of a failed fit.
    pub error: Option<String>,
    /// Per-iteration history.
    pub history: Vec<IrlIteration>,
    /// OCP solves of the fit (excluding evaluation).
    pub ocp_solves: usize,
    /// Wall time of the fit (s).
    pub time_s: f64,
    /// The length factor each subject's arm was calibrated by ([`calibration`]; empty when
    /// uncalibrated).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub arm_scales: BTreeMap<String, f64>,
}

impl FitOutcome {
    /// A fit of `case` that failed with `error` after `time_s` seconds: no schedule, no
    /// history, no OCP solves, no calibration.
    pub fn failed(case: &FitCase, error: String, time_s: f64) -> Self {
        Self {
            case: case.clone(),
            schedule: None,
            initial_schedule: None,
            error: Some(error),
            history: Vec::new(),
            ocp_solves: 0,
            time_s,
            arm_scales: BTreeMap::new(),
        }
    }
}

/// The error of one trial's prediction under a fit.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct TrialError {
    /// Protocol of the fit.
    pub protocol: Protocol,
    /// Fit id.
    pub fit: String,
    /// Subject id.
    pub subject: String,
    /// Posture label.
    pub posture: String,
    /// Trial number.
    pub trial: u32,
    /// True when the fit did not learn from this trial.
    pub held_out: bool,
    /// RMSE of q1 over knots 0…T_d (deg); NaN if the prediction failed (`null` in JSON).
    #[serde(with = "crate::output::non_finite_as_null")]
    pub rmse_q1_deg: f64,
    /// RMSE of q2 (deg; 0 for a one-joint model).
    #[serde(with = "crate::output::non_finite_as_null")]
    pub rmse_q2_deg: f64,
    /// RMSE of every joint (deg) for a model of other than 2 joints (empty for the planar arm,
    /// whose two are above).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub rmse_joints_deg: Vec<f64>,
}

impl TrialError {
    /// The mean RMSE over the joints (deg): `(q1 + q2)/2` for the planar arm, the mean of
    /// [`TrialError::rmse_joints_deg`] otherwise; NaN for a failed prediction.
    pub fn mean_deg(&self) -> f64 {
        if self.rmse_joints_deg.is_empty() {
            0.5 * (self.rmse_q1_deg + self.rmse_q2_deg)
        } else {
            self.rmse_joints_deg.iter().sum::<f64>() / self.rmse_joints_deg.len() as f64
        }
    }
}

/// The error fields of a prediction from its per-joint RMSE (deg; NaN entries for a failed
/// prediction): `(q1, q2, all joints when not 2)`.
fn rmse_fields(per_joint: &[f64]) -> (f64, f64, Vec<f64>) {
    let q1 = per_joint.first().copied().unwrap_or(f64::NAN);
    let q2 = match per_joint.len() {
        1 => 0.0,
        _ => per_joint.get(1).copied().unwrap_or(f64::NAN),
    };
    let all = if per_joint.len() == 2 {
        Vec::new()
    } else {
        per_joint.to_vec()
    };
    (q1, q2, all)
}

/// A converged prediction of one trial under a fit: the joint angles `q[k] = (q1, q2)` (rad)
/// at knots 0…T_d.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct TrialPrediction {
    /// Subject id.
    pub subject: String,
    /// Posture label.
    pub posture: String,
    /// Trial number.
    pub trial: u32,
    /// Joint angles per knot (rad; n joints each).
    pub q: Vec<Vec<f64>>,
}

/// Everything one fit case produced: the unit a run stores (one file per case), resumes,
/// shards and merges.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CaseResult {
    /// The fit.
    pub outcome: FitOutcome,
    /// One row per covered trial.
    pub errors: Vec<TrialError>,
    /// The converged predictions of the covered trials.
    pub predictions: Vec<TrialPrediction>,
    /// Each feature's share of the cost per window, `W_si Φ_si / Σ_j W_sj Φ_sj`, averaged over
    /// the converged predictions (N_w rows of N_Φ; empty when there is none).
    pub window_shares: Vec<Vec<f64>>,
    /// Each feature's total `Σ_k dt φ_i(k)` (raw units), averaged over the converged
    /// predictions: the scale that makes the learned weights comparable across features.
    pub feature_totals: Vec<f64>,
}

/// Everything a protocol run produced.
#[derive(Clone, Debug, Serialize)]
pub struct StudyResult {
    /// One entry per fit.
    pub fits: Vec<FitOutcome>,
    /// One row per (fit, covered trial).
    pub errors: Vec<TrialError>,
}

impl StudyResult {
    /// The fits and error rows of `cases`, in order.
    pub fn from_cases<'a>(cases: impl IntoIterator<Item = &'a CaseResult>) -> Self {
        let mut fits = Vec::new();
        let mut errors = Vec::new();
        for c in cases {
            fits.push(c.outcome.clone());
            errors.extend(c.errors.iter().cloned());
        }
        StudyResult { fits, errors }
    }
}

/// Sees a protocol run as it goes; every method defaults to doing nothing. Methods are called
/// from the worker threads.
pub trait RunObserver: Sync {
    /// After each outer IRL iteration of `case`.
    fn iteration(&self, case: &FitCase, iteration: &IrlIteration) {
        let _ = (case, iteration);
    }
    /// After each finished case: `done` of `total` cases have finished.
    fn finished(&self, result: &CaseResult, done: usize, total: usize) {
        let _ = (result, done, total);
    }
    /// True once the run is to stop (a front end's Ctrl-C, say); checked before every OCP solve
    /// of [`fit_cases`]. From then on cases not started are skipped, the OCP solves of the
    /// running ones return at once without solving (status [`SolveStatus::NumericalFailure`],
    /// the problem's initial guess), and a case cut short this way is dropped: it is neither
    /// passed to [`RunObserver::finished`] nor returned. Cases finished before are kept.
    /// Default: never.
    fn cancelled(&self) -> bool {
        false
    }
}

/// The observer that watches nothing.
impl RunObserver for () {}

/// RMSE (deg) of q1 and q2 of a prediction against a recording (the first two joints; NaN for
/// a joint the recording does not have).
pub fn joint_rmse_deg(demo: &Recorded, xs: &[DVector<f64>]) -> [f64; 2] {
    let all = joints_rmse_deg(demo, xs);
    [0, 1].map(|j| all.get(j).copied().unwrap_or(f64::NAN))
}

/// RMSE (deg) of every joint of a prediction against a recording, over knots 0…T_d (the
/// prediction's states `(q, v, …)` hold the recording's n joints first).
pub fn joints_rmse_deg(demo: &Recorded, xs: &[DVector<f64>]) -> Vec<f64> {
    let nq = demo.n_joints();
    let mut sum = vec![0.0; nq];
    for (q, x) in demo.q.iter().zip(xs) {
        for i in 0..nq.min(x.len()) {
            sum[i] += (q[i] - x[i]).powi(2);
        }
    }
    let n = demo.q.len().max(1) as f64;
    sum.iter().map(|s| (s / n).sqrt().to_degrees()).collect()
}

/// Runs `protocol` on `demos`: plans the fits, fits each (in parallel), and predicts every
/// covered trial. `models[subject]` is the subject's arm model.
pub fn run_protocol(
    protocol: Protocol,
    demos: &[Recorded],
    models: &BTreeMap<String, Arc<Model>>,
    settings: &StudySettings,
    solver: &dyn OcpSolver,
    observer: &dyn RunObserver,
) -> StudyResult {
    let cases = plan(protocol, demos, settings);
    run_cases(&cases, demos, models, settings, solver, observer)
}

/// Fits and evaluates planned cases in parallel (see [`run_protocol`] and [`fit_case`]); the
/// result lists them in the order of `cases`. Worker threads (rayon's pool) take the cases
/// largest first (by training demonstrations, then covered trials), so one long fit — SIPI's —
/// does not start last.
pub fn run_cases(
    cases: &[FitCase],
    demos: &[Recorded],
    models: &BTreeMap<String, Arc<Model>>,
    settings: &StudySettings,
    solver: &dyn OcpSolver,
    observer: &dyn RunObserver,
) -> StudyResult {
    StudyResult::from_cases(&fit_cases(cases, demos, models, settings, solver, observer))
}

/// [`run_cases`] with every case's whole [`CaseResult`] (predictions, shares, feature totals),
/// in the order of `cases`.
pub fn fit_cases(
    cases: &[FitCase],
    demos: &[Recorded],
    models: &BTreeMap<String, Arc<Model>>,
    settings: &StudySettings,
    solver: &dyn OcpSolver,
    observer: &dyn RunObserver,
) -> Vec<CaseResult> {
    use std::sync::atomic::{AtomicUsize, Ordering};
    let mut order: Vec<usize> = (0..cases.len()).collect();
    order.sort_by_key(|&k| std::cmp::Reverse((cases[k].training.len(), cases[k].covered.len())));
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let slots: Vec<std::sync::Mutex<Option<CaseResult>>> =
        cases.iter().map(|_| std::sync::Mutex::new(None)).collect();
    let workers = rayon::current_num_threads().min(cases.len()).max(1);
    rayon::scope(|scope| {
        for _ in 0..workers {
            scope.spawn(|_| loop {
                if observer.cancelled() {
                    break;
                }
                let j = next.fetch_add(1, Ordering::Relaxed);
                let Some(&k) = order.get(j) else { break };
                let guarded = Interruptible::new(solver, observer);
                let out = fit_case(&cases[k], demos, models, settings, &guarded, observer);
                if guarded.interrupted() {
                    // cut short by the observer: not a result
                    continue;
                }
                let n = done.fetch_add(1, Ordering::Relaxed) + 1;
                observer.finished(&out, n, cases.len());
                if let Ok(mut slot) = slots[k].lock() {
                    *slot = Some(out);
                }
            });
        }
    });
    slots
        .into_iter()
        .filter_map(|m| m.into_inner().ok().flatten())
        .collect()
}

/// The solver of one case of [`fit_cases`] under an observer that may cancel the run
/// ([`RunObserver::cancelled`]): once cancelled, every solve returns at once, unsolved, and the
/// case is marked interrupted.
struct Interruptible<'a> {
    inner: &'a dyn OcpSolver,
    observer: &'a dyn RunObserver,
    interrupted: std::sync::atomic::AtomicBool,
}

impl<'a> Interruptible<'a> {
    fn new(inner: &'a dyn OcpSolver, observer: &'a dyn RunObserver) -> Self {
        Self {
            inner,
            observer,
            interrupted: std::sync::atomic::AtomicBool::new(false),
        }
    }

    /// Whether a solve was skipped because the run was cancelled.
    fn interrupted(&self) -> bool {
        self.interrupted.load(std::sync::atomic::Ordering::Relaxed)
    }
}

impl OcpSolver for Interruptible<'_> {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn solve(
        &self,
        problem: &OcpProblem,
        warm_start: Option<&crate::ocp::Trajectory>,
        observer: &mut dyn FnMut(&crate::ocp::IterationReport),
    ) -> crate::ocp::OcpSolution {
        self.solve_unless_cancelled(self.inner, problem, warm_start, observer)
    }

    /// The inner solver's copy (if it has one), under the same cancellation.
    fn with_stationarity_tolerance_at_least(
        &self,
        tolerance: f64,
    ) -> Option<Box<dyn OcpSolver + '_>> {
        self.cancelled_with(self.inner.with_stationarity_tolerance_at_least(tolerance))
    }

    /// The inner solver's copy (if it has one), under the same cancellation.
    fn with_max_iterations_at_most(&self, iterations: usize) -> Option<Box<dyn OcpSolver + '_>> {
        self.cancelled_with(self.inner.with_max_iterations_at_most(iterations))
    }
}

/// A solver made from an [`Interruptible`]'s inner one
/// ([`OcpSolver::with_stationarity_tolerance_at_least`],
/// [`OcpSolver::with_max_iterations_at_most`]), cancelled with it.
struct InterruptibleCopy<'a> {
    inner: Box<dyn OcpSolver + 'a>,
    parent: &'a Interruptible<'a>,
}

impl OcpSolver for InterruptibleCopy<'_> {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn solve(
        &self,
        problem: &OcpProblem,
        warm_start: Option<&crate::ocp::Trajectory>,
        observer: &mut dyn FnMut(&crate::ocp::IterationReport),
    ) -> crate::ocp::OcpSolution {
        self.parent
            .solve_unless_cancelled(self.inner.as_ref(), problem, warm_start, observer)
    }

    fn with_stationarity_tolerance_at_least(
        &self,
        tolerance: f64,
    ) -> Option<Box<dyn OcpSolver + '_>> {
        self.parent
            .cancelled_with(self.inner.with_stationarity_tolerance_at_least(tolerance))
    }

    fn with_max_iterations_at_most(&self, iterations: usize) -> Option<Box<dyn OcpSolver + '_>> {
        self.parent
            .cancelled_with(self.inner.with_max_iterations_at_most(iterations))
    }
}

impl Interruptible<'_> {
    /// `copy` (a solver's copy, if it has one) cancelled with this run.
    fn cancelled_with<'s>(
        &'s self,
        copy: Option<Box<dyn OcpSolver + 's>>,
    ) -> Option<Box<dyn OcpSolver + 's>> {
        Some(Box::new(InterruptibleCopy {
            inner: copy?,
            parent: self,
        }))
    }

    /// `solver`'s solve, or, once the run is cancelled, an unsolved failure at once (and the
    /// case marked interrupted).
    fn solve_unless_cancelled(
        &self,
        solver: &dyn OcpSolver,
        problem: &OcpProblem,
        warm_start: Option<&crate::ocp::Trajectory>,
        observer: &mut dyn FnMut(&crate::ocp::IterationReport),
    ) -> crate::ocp::OcpSolution {
        if !self.observer.cancelled() {
            return solver.solve(problem, warm_start, observer);
        }
        self.interrupted
            .store(true, std::sync::atomic::Ordering::Relaxed);
        let n_terminal =
            problem.target.n_coordinates() + if problem.target.rest { problem.nv() } else { 0 };
        crate::ocp::OcpSolution {
            status: SolveStatus::NumericalFailure,
            iterations: 0,
            cost: f64::NAN,
            kkt: crate::ocp::KktResidual {
                stationarity: f64::INFINITY,
                dynamics: f64::INFINITY,
                constraints: f64::INFINITY,
            },
            trajectory: problem.initial_guess(),
            terminal_multipliers: vec![0.0; n_terminal],
        }
    }
}

/// One algorithm's fits in [`compare_algorithms`].
#[derive(Clone, Debug)]
pub struct AlgorithmRun {
    /// `moirl`, `gradient`, `bilevel` or `gradient_fixed`.
    pub name: &'static str,
    /// Its fits and error rows.
    pub result: StudyResult,
    /// Every case's whole result (predictions included), in the order of the cases.
    pub cases: Vec<CaseResult>,
    /// Wall time of all its fits (s).
    pub wall_s: f64,
}

/// MO-IRL and gradient IRL (with `base`'s N_w, and its settings for the algorithm it names,
/// else the defaults), the derivative-free bilevel baseline (N_w = 1) and gradient IRL with
/// N_w = 1 and bilevel's merit (velocity weight β = 1: the exact-gradient bilevel) on the same
/// `cases`, one after the other, so that their OCP solves and wall times compare;
/// [`compare_report`] turns the runs into a table and curves.
pub fn compare_algorithms(
    cases: &[FitCase],
    demos: &[Recorded],
    models: &BTreeMap<String, Arc<Model>>,
    base: &StudySettings,
    solver: &dyn OcpSolver,
    observer: &dyn RunObserver,
) -> Vec<AlgorithmRun> {
    let moirl = match &base.algorithm {
        Algorithm::Moirl(s) => s.clone(),
        _ => MoIrlSettings::default(),
    };
    let gradient = match &base.algorithm {
        Algorithm::Gradient(s) => s.clone(),
        _ => GradientIrlSettings::default(),
    };
    [
        ("moirl", Algorithm::Moirl(moirl), base.n_windows),
        (
            "gradient",
            Algorithm::Gradient(gradient.clone()),
            base.n_windows,
        ),
        (
            "bilevel",
            Algorithm::Bilevel(base.baseline.clone()),
            Some(1),
        ),
        (
            "gradient_fixed",
            Algorithm::Gradient(GradientIrlSettings {
                velocity_weight: crate::irl::VelocityWeight::Fixed(1.0),
                ..gradient
            }),
            Some(1),
        ),
    ]
    .into_iter()
    .map(|(name, algorithm, n_windows)| {
        let settings = StudySettings {
            algorithm,
            n_windows,
            ..base.clone()
        };
        let start = std::time::Instant::now();
        let results = fit_cases(cases, demos, models, &settings, solver, observer);
        AlgorithmRun {
            name,
            result: StudyResult::from_cases(&results),
            cases: results,
            wall_s: start.elapsed().as_secs_f64(),
        }
    })
    .collect()
}

/// One case: fits its training demonstrations, then predicts every covered trial with the
/// learned schedule (RMSE, predicted angles, cost shares per window). A failed fit is an
/// outcome with `error` set, never a panic.
pub fn fit_case(
    case: &FitCase,
    demos: &[Recorded],
    models: &BTreeMap<String, Arc<Model>>,
    settings: &StudySettings,
    solver: &dyn OcpSolver,
    observer: &dyn RunObserver,
) -> CaseResult {
    let start = std::time::Instant::now();
    if case.protocol == Protocol::Oracle {
        return oracle_case(case, demos, models, settings, solver, start);
    }
    let (algorithm, n_windows) = match case.protocol {
        Protocol::Baseline => (Algorithm::Bilevel(settings.baseline.clone()), Some(1)),
        _ => (settings.algorithm.clone(), settings.n_windows),
    };
    let train: Vec<&Recorded> = case.training.iter().map(|&i| &demos[i]).collect();
    // the arms are calibrated from the training demonstrations only
    let calibrated = calibrated_models(models, &train, &settings.task, settings.calibration);
    let n_w =
        n_windows.unwrap_or_else(|| (train.iter().map(|d| d.t_d()).min().unwrap_or(2) / 2).max(1));
    let names = settings.task.feature_names();
    let initial = WeightSchedule::constant(names.clone(), &vec![1.0; names.len()], n_w);
    let row = |i: usize, rmse: [f64; 2]| {
        let d = &demos[i];
        let (_, _, all) = rmse_fields(&vec![f64::NAN; d.n_joints()]);
        TrialError {
            protocol: case.protocol,
            fit: case.id.clone(),
            subject: d.subject.clone(),
            posture: d.posture.clone(),
            trial: d.trial,
            held_out: !case.training.contains(&i),
            rmse_q1_deg: rmse[0],
            rmse_q2_deg: rmse[1],
            rmse_joints_deg: all,
        }
    };
    // A failed fit still reports its covered trials, as failed predictions (NaN).
    let failed = |error: String| CaseResult {
        outcome: FitOutcome::failed(case, error, start.elapsed().as_secs_f64()),
        errors: case
            .covered
            .iter()
            .map(|&i| row(i, [f64::NAN; 2]))
            .collect(),
        predictions: Vec::new(),
        window_shares: Vec::new(),
        feature_totals: Vec::new(),
    };
    let (models, arm_scales) = match calibrated {
        Ok(m) => m,
        Err(e) => return failed(e),
    };
    let models = &models;
    let model_of = |d: &Recorded| models.get(&d.subject).cloned();
    let mut problems = Vec::with_capacity(train.len());
    for d in &train {
        let Some(model) = model_of(d) else {
            return failed(format!("no model for subject {}", d.subject));
        };
        match task_problem(d, model, initial.clone(), settings.rest, &settings.task) {
            Ok(p) => problems.push(p),
            Err(e) => return failed(e.to_string()),
        }
    }
    let irl_demos: Vec<Demonstration> = train.iter().map(|d| irl_demonstration(d)).collect();
    let fit = algorithm
        .boxed()
        .fit(&irl_demos, &mut problems, solver, &mut |it| {
            observer.iteration(case, it)
        });
    let result = match fit {
        Ok(r) => r,
        Err(e) => return failed(e.to_string()),
    };
    let time_s = start.elapsed().as_secs_f64();
    let (errors, predictions, window_shares, feature_totals) =
        predict_covered(case, demos, models, settings, solver, &result.schedule);
    CaseResult {
        outcome: FitOutcome {
            case: case.clone(),
            schedule: Some(result.schedule),
            initial_schedule: Some(result.initial_schedule),
            error: None,
            history: result.history,
            ocp_solves: result.ocp_solves,
            time_s,
            arm_scales,
        },
        errors,
        predictions,
        window_shares,
        feature_totals,
    }
}

/// The [`Protocol::Oracle`] case: the true profile predicts every covered trial (no fit; 0
/// OCP solves of fitting). A run without [`StudySettings::truth`] gets a failed case.
fn oracle_case(
    case: &FitCase,
    demos: &[Recorded],
    models: &BTreeMap<String, Arc<Model>>,
    settings: &StudySettings,
    solver: &dyn OcpSolver,
    start: std::time::Instant,
) -> CaseResult {
    let Some(truth) = settings.truth.clone() else {
        return CaseResult {
            outcome: FitOutcome::failed(
                case,
                "the oracle needs the dataset's truth/profile.json".into(),
                0.0,
            ),
            errors: Vec::new(),
            predictions: Vec::new(),
            window_shares: Vec::new(),
            feature_totals: Vec::new(),
        };
    };
    // a failed calibration still reports the covered trials, as failed predictions (NaN)
    let failed = |error: String| {
        let (errors, predictions, window_shares, feature_totals) =
            predict_covered(case, demos, &BTreeMap::new(), settings, solver, &truth);
        CaseResult {
            outcome: FitOutcome::failed(case, error, start.elapsed().as_secs_f64()),
            errors,
            predictions,
            window_shares,
            feature_totals,
        }
    };
    // the oracle learns nothing: its arms are calibrated from every trial it predicts
    let covered: Vec<&Recorded> = case.covered.iter().map(|&i| &demos[i]).collect();
    let (models, arm_scales) =
        match calibrated_models(models, &covered, &settings.task, settings.calibration) {
            Ok(m) => m,
            Err(e) => return failed(e),
        };
    let (errors, predictions, window_shares, feature_totals) =
        predict_covered(case, demos, &models, settings, solver, &truth);
    CaseResult {
        outcome: FitOutcome {
            case: case.clone(),
            schedule: Some(truth.clone()),
            initial_schedule: Some(truth),
            error: None,
            history: Vec::new(),
            ocp_solves: 0,
            time_s: start.elapsed().as_secs_f64(),
            arm_scales,
        },
        errors,
        predictions,
        window_shares,
        feature_totals,
    }
}

/// Predictions of a case's covered trials under `schedule` (cold-started solves): one error
/// row per trial (NaN when the solve fails), the converged predictions, and the mean cost
/// shares per window and feature totals over them. The solves are independent (cold, one per
/// trial) and run in parallel; their rows and shares are gathered in the order of
/// `case.covered`, so the result is the same on any number of threads.
#[allow(clippy::type_complexity)]
fn predict_covered(
    case: &FitCase,
    demos: &[Recorded],
    models: &BTreeMap<String, Arc<Model>>,
    settings: &StudySettings,
    solver: &dyn OcpSolver,
    schedule: &WeightSchedule,
) -> (
    Vec<TrialError>,
    Vec<TrialPrediction>,
    Vec<Vec<f64>>,
    Vec<f64>,
) {
    use rayon::prelude::*;
    let names = settings.task.feature_names();
    let shape = (schedule.n_windows(), names.len());
    let model_of = |d: &Recorded| models.get(&d.subject).cloned();
    // per covered trial: its joints' RMSE (NaN unless converged), its prediction and its
    // cost-share term
    let solved: Vec<(Vec<f64>, Option<TrialPrediction>, Option<ShareTerm>)> = case
        .covered
        .par_iter()
        .map(|&i| {
            let d = &demos[i];
            let mut rmse = vec![f64::NAN; d.n_joints()];
            let problem = model_of(d).and_then(|m| {
                task_problem(d, m, schedule.clone(), settings.rest, &settings.task).ok()
            });
            let Some(p) = problem else {
                return (rmse, None, None);
            };
            let sol = solver.solve(&p, None, &mut |_| {});
            if sol.status != SolveStatus::Converged {
                return (rmse, None, None);
            }
            rmse = joints_rmse_deg(d, &sol.trajectory.xs);
            let term = ShareTerm::of(&p, &sol.trajectory.xs, &sol.trajectory.us, shape);
            let prediction = TrialPrediction {
                subject: d.subject.clone(),
                posture: d.posture.clone(),
                trial: d.trial,
                q: joint_angles(&sol.trajectory.xs, p.nv()),
            };
            (rmse, Some(prediction), term)
        })
        .collect();
    let mut errors = Vec::with_capacity(case.covered.len());
    let mut predictions = Vec::new();
    let mut shares = CostShares::new(shape.0, shape.1);
    for (&i, (rmse, prediction, term)) in case.covered.iter().zip(solved) {
        let d = &demos[i];
        if let Some(prediction) = prediction {
            if let Some(term) = term {
                shares.add(term);
            }
            predictions.push(prediction);
        }
        errors.push(TrialError {
            protocol: case.protocol,
            fit: case.id.clone(),
            subject: d.subject.clone(),
            posture: d.posture.clone(),
            trial: d.trial,
            held_out: !case.training.contains(&i),
            rmse_q1_deg: rmse_fields(&rmse).0,
            rmse_q2_deg: rmse_fields(&rmse).1,
            rmse_joints_deg: rmse_fields(&rmse).2,
        });
    }
    let (window_shares, feature_totals) = shares.means();
    (errors, predictions, window_shares, feature_totals)
}

/// The joint angles (the first `nq` entries of each state) of a trajectory.
fn joint_angles(xs: &[DVector<f64>], nq: usize) -> Vec<Vec<f64>> {
    xs.iter()
        .map(|x| x.iter().take(nq).copied().collect())
        .collect()
}

/// One prediction's part of [`CostShares`]: its per-window cost shares (windows × features,
/// [`WeightSchedule::window_shares`]) and its per-feature cost totals summed over the windows.
struct ShareTerm {
    shares: DMatrix<f64>,
    totals: Vec<f64>,
}

impl ShareTerm {
    /// The term of one prediction `(xs, us)` of `problem`; None when its features cannot be
    /// evaluated or their windows × features are not `shape`.
    fn of(
        problem: &OcpProblem,
        xs: &[DVector<f64>],
        us: &[DVector<f64>],
        shape: (usize, usize),
    ) -> Option<ShareTerm> {
        let xs: Vec<&[f64]> = xs.iter().map(|x| x.as_slice()).collect();
        let us: Vec<&[f64]> = us.iter().map(|u| u.as_slice()).collect();
        let totals = problem
            .features
            .totals(
                problem.dynamics.model(),
                problem.dynamics.dt(),
                &xs,
                &us,
                &problem.u_init,
                problem.weights.n_windows(),
            )
            .ok()?;
        if totals.per_window.shape() != shape {
            return None;
        }
        Some(ShareTerm {
            shares: problem.weights.window_shares(&totals.per_window),
            totals: (0..shape.1)
                .map(|i| totals.per_window.column(i).sum())
                .collect(),
        })
    }
}

/// Running sums of per-window cost shares and feature totals over predictions.
struct CostShares {
    shares: DMatrix<f64>,
    totals: DVector<f64>,
    count: usize,
}

impl CostShares {
    fn new(n_windows: usize, n_features: usize) -> Self {
        Self {
            shares: DMatrix::zeros(n_windows, n_features),
            totals: DVector::zeros(n_features),
            count: 0,
        }
    }

    /// Adds one prediction's term.
    fn add(&mut self, term: ShareTerm) {
        self.shares += term.shares;
        for (t, v) in self.totals.iter_mut().zip(&term.totals) {
            *t += v;
        }
        self.count += 1;
    }

    /// Means as rows (empty when nothing was added).
    fn means(&self) -> (Vec<Vec<f64>>, Vec<f64>) {
        if self.count == 0 {
            return (Vec::new(), Vec::new());
        }
        let n = self.count as f64;
        let rows = self
            .shares
            .row_iter()
            .map(|r| r.iter().map(|v| v / n).collect())
            .collect();
        (rows, self.totals.iter().map(|v| v / n).collect())
    }
}

/// Predicts every demonstration with one fixed schedule (no fitting): `moirl evaluate`.
/// Returns one error row per demonstration (NaN when its prediction failed) and the converged
/// predictions, both in dataset order, and the arms' calibration factors. Each trial's DOC is
/// [`task_problem`] under `task`, on its subject's arm calibrated from every trial of the
/// subject (`calibration`: nothing is learned, as for the oracle). `progress` sees each
/// trial's row as it is computed (from the worker threads). An error when a calibration fails.
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
pub fn evaluate_schedule(
    schedule: &WeightSchedule,
    demos: &[Recorded],
    models: &BTreeMap<String, Arc<Model>>,
    rest: bool,
    task: &StudyTask,
    calibration: Calibration,
    solver: &dyn OcpSolver,
    progress: &(dyn Fn(&TrialError) + Sync),
) -> Result<(Vec<TrialError>, Vec<TrialPrediction>, BTreeMap<String, f64>), String> {
    let all: Vec<&Recorded> = demos.iter().collect();
    let (models, scales) = calibrated_models(models, &all, task, calibration)?;
    let models = &models;
    let rows: Vec<(TrialError, Option<TrialPrediction>)> = demos
        .par_iter()
        .map(|d| {
            let solution = models
                .get(&d.subject)
                .and_then(|m| task_problem(d, m.clone(), schedule.clone(), rest, task).ok())
                .map(|p| solver.solve(&p, None, &mut |_| {}))
                .filter(|sol| sol.status == SolveStatus::Converged);
            let rmse = solution
                .as_ref()
                .map_or(vec![f64::NAN; d.n_joints()], |sol| {
                    joints_rmse_deg(d, &sol.trajectory.xs)
                });
            let (q1, q2, all) = rmse_fields(&rmse);
            let prediction = solution.map(|sol| TrialPrediction {
                subject: d.subject.clone(),
                posture: d.posture.clone(),
                trial: d.trial,
                q: joint_angles(&sol.trajectory.xs, d.n_joints()),
            });
            let row = TrialError {
                protocol: Protocol::Fixed,
                fit: "evaluate".into(),
                subject: d.subject.clone(),
                posture: d.posture.clone(),
                trial: d.trial,
                held_out: true,
                rmse_q1_deg: q1,
                rmse_q2_deg: q2,
                rmse_joints_deg: all,
            };
            progress(&row);
            (row, prediction)
        })
        .collect();
    let mut errors = Vec::with_capacity(rows.len());
    let mut predictions = Vec::new();
    for (e, p) in rows {
        errors.push(e);
        predictions.extend(p);
    }
    Ok((errors, predictions, scales))
}
