//! A run's report: one self-contained HTML page (`report.html`), and an animated GIF of one
//! trial with the same drawing.
//!
//! The page holds its CSS, its JavaScript and its data inline (no network fetch; it works from
//! `file://`): the run's summary tables (sortable), per trial the arm drawn from the model's
//! own kinematics with the recorded and predicted reaches animated together, the learned
//! weights and cost shares of the fit that predicted it (linked to the animation's time
//! cursor), the merit curves, and the intent inference results when given.
//!
//! Kinematics are computed here, not in the page: for every recorded and predicted knot the
//! world positions of the model's points ([`Skeleton`]: every joint's origin and the frames
//! away from it, e.g. the planar arm's shoulder, elbow, wrist and hand), embedded as integers
//! in units of [`POSITION_UNIT`] m; joint angles as integers in units of [`ANGLE_UNIT`] rad.
//! A model whose points all stay in the world's x–z plane is drawn in that (sagittal) plane,
//! any other as an orthographic 3-D projection the reader can orbit. When the data would make
//! the page larger than [`MAX_PAGE_BYTES`], every trajectory keeps one knot in `stride`
//! (the first, every stride-th, and the last), the smallest stride that fits.
//!
//! Everything comes from the run folder's files ([`crate::study::results`]) and, for the
//! models and targets, from the run's dataset (checked against the run's `dataset_digest` by
//! the caller); an intent inference from its `intent.csv` and `completions.csv`.

mod gif;
mod intent;

pub use self::gif::{write_gif, GIF_FILE_SUFFIX};
pub use self::intent::{read_intent, IntentResults, COMPLETIONS_FILE};

use crate::data::Demonstration;
use crate::dynamics::{Data, Model};
use crate::study::results::LoadedRun;
use crate::study::{self, Algorithm, Protocol, TrialError};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

/// The report's file name in a run folder.
pub const REPORT_FILE: &str = "report.html";
/// Unit of the embedded positions (m): 0.1 mm.
pub const POSITION_UNIT: f64 = 1e-4;
/// Unit of the embedded joint angles (rad).
pub const ANGLE_UNIT: f64 = 1e-4;
/// Largest page (bytes) before the animation frames are decimated.
pub const MAX_PAGE_BYTES: usize = 9_500_000;
/// The series colours of the page and the GIF (Tableau 10, as the figures): the run's
/// protocols in order, then the features of the weight plots.
pub const COLOURS: [&str; 10] = [
    "#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22",
    "#7f7f7f", "#d62728",
];

/// A report that cannot be made: the file (or input) at fault and why.
#[derive(Debug, thiserror::Error)]
#[error("{file}: {reason}")]
pub struct ReportError {
    /// The file (or run folder, or option) at fault.
    pub file: String,
    /// What is wrong.
    pub reason: String,
}

impl ReportError {
    fn new(file: impl Into<String>, reason: impl Into<String>) -> Self {
        ReportError {
            file: file.into(),
            reason: reason.into(),
        }
    }
}

/// The points of a model that the report draws and the segments between them.
///
/// Points: every joint's origin (its body frame), then every frame attached to a body at a
/// distance > 1 µm from the body's origin (frames at the same place as an earlier one are
/// dropped), then — when a root joint sits away from the world origin — the base at the world
/// origin. Segments: each joint to its parent joint (or the base), each frame to the nearest
/// point of its body closer to the body's origin (so the arm's hand hangs from its wrist).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Skeleton {
    /// Point names: the joint names, the frame names, `base`.
    pub names: Vec<String>,
    /// `joint`, `frame` or `base` per point.
    pub kinds: Vec<&'static str>,
    /// Pairs of point indices.
    pub segments: Vec<[usize; 2]>,
    /// The point of the task's end-effector frame.
    pub end: usize,
    #[serde(skip)]
    sources: Vec<PointSource>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum PointSource {
    Joint(usize),
    Frame(usize),
    Base,
}

const SAME_PLACE: f64 = 1e-6;

impl Skeleton {
    /// The skeleton of `model` with `frame` (a frame name) as its end effector; an unknown
    /// frame is an error naming it.
    pub fn of(model: &Model, frame: &str) -> Result<Self, String> {
        let task_frame = model.frame_id(frame).map_err(|e| e.to_string())?;
        let mut sources: Vec<PointSource> =
            (0..model.joints.len()).map(PointSource::Joint).collect();
        let mut names: Vec<String> = model.joints.iter().map(|j| j.name.clone()).collect();
        let mut kinds = vec!["joint"; model.joints.len()];
        let mut segments = Vec::new();
        // frames per body, nearest to the body's origin first
        let mut frame_point = vec![None; model.frames.len()];
        let mut order: Vec<usize> = (0..model.frames.len()).collect();
        order.sort_by(|&a, &b| {
            let na = model.frames[a].placement.translation.norm();
            let nb = model.frames[b].placement.translation.norm();
            na.total_cmp(&nb)
        });
        for f in order {
            let fr = &model.frames[f];
            let Some(body) = fr.parent else { continue };
            let t = fr.placement.translation;
            if t.norm() <= SAME_PLACE {
                frame_point[f] = Some(body);
                continue;
            }
            // an earlier frame of the same body at the same place
            let same = (0..model.frames.len()).find(|&g| {
                frame_point[g].is_some()
                    && model.frames[g].parent == Some(body)
                    && (model.frames[g].placement.translation - t).norm() <= SAME_PLACE
            });
            if let Some(g) = same {
                frame_point[f] = frame_point[g];
                continue;
            }
            // hang it from the nearest point of its body that is closer to the body's origin
            let mut from = body;
            let mut best = t.norm();
            for (g, p) in frame_point.iter().enumerate() {
                let (Some(p), gf) = (p, &model.frames[g]) else {
                    continue;
                };
                if gf.parent != Some(body) || *p == body {
                    continue;
                }
                let d = (gf.placement.translation - t).norm();
                if gf.placement.translation.norm() < t.norm() && d < best {
                    best = d;
                    from = *p;
                }
            }
            let k = sources.len();
            sources.push(PointSource::Frame(f));
            names.push(fr.name.clone());
            kinds.push("frame");
            segments.push([from, k]);
            frame_point[f] = Some(k);
        }
        let mut base = None;
        for (j, joint) in model.joints.iter().enumerate() {
            let away = joint.placement.translation.norm() > SAME_PLACE;
            match joint.parent {
                Some(p) if away => segments.push([p, j]),
                None if away => {
                    let b = *base.get_or_insert_with(|| {
                        sources.push(PointSource::Base);
                        names.push("base".into());
                        kinds.push("base");
                        sources.len() - 1
                    });
                    segments.push([b, j]);
                }
                _ => {}
            }
        }
        let end = match frame_point[task_frame] {
            Some(p) => p,
            // a frame on the fixed base: its own point
            None => {
                sources.push(PointSource::Frame(task_frame));
                names.push(model.frames[task_frame].name.clone());
                kinds.push("frame");
                sources.len() - 1
            }
        };
        segments.sort_unstable();
        Ok(Skeleton {
            names,
            kinds,
            segments,
            end,
            sources,
        })
    }

    /// World positions (m) of the points at posture `q` (forward kinematics of `model`).
    pub fn positions(&self, model: &Model, data: &mut Data<f64>, q: &[f64]) -> Vec<[f64; 3]> {
        model.forward_kinematics(data, q);
        self.sources
            .iter()
            .map(|s| match *s {
                PointSource::Joint(j) => {
                    let t = data.world_m_body[j].translation;
                    [t[0], t[1], t[2]]
                }
                PointSource::Frame(f) => {
                    let t = model.frame_position(data, f);
                    [t[0], t[1], t[2]]
                }
                PointSource::Base => [0.0; 3],
            })
            .collect()
    }
}

/// One trajectory (recorded or predicted) as the page draws it.
#[derive(Clone, Debug, Serialize)]
pub struct Track {
    /// Joint angles per kept knot, flattened (`n_joints` per knot), in [`ANGLE_UNIT`].
    pub q: Vec<i64>,
    /// Point positions per kept knot, flattened (`dims` per point), in [`POSITION_UNIT`].
    pub p: Vec<i64>,
}

/// One prediction of a trial.
#[derive(Clone, Debug, Serialize)]
pub struct PredictionTrack {
    /// Protocol name.
    pub protocol: String,
    /// Fit id (index into [`ReportData::fits`] by `fit_index`).
    pub fit: String,
    /// Index of the fit in [`ReportData::fits`].
    pub fit_index: usize,
    /// Whether the fit did not learn from this trial.
    pub held_out: bool,
    /// RMSE of the joint angles (deg, mean over joints).
    pub rmse_deg: Option<f64>,
    /// The trajectory.
    pub track: Track,
}

/// One trial of the page.
#[derive(Clone, Debug, Serialize)]
pub struct TrialView {
    /// `subject/posture/trial`.
    pub id: String,
    /// Subject id.
    pub subject: String,
    /// Posture label.
    pub posture: String,
    /// Trial number.
    pub trial: u32,
    /// Knot spacing (s) of the recording.
    pub dt: f64,
    /// Knots of the recording (0…T_d: T_d + 1).
    pub knots: usize,
    /// The kept knots (indices into 0…knots−1), shared by every track of the trial.
    pub kept: Vec<usize>,
    /// Index of the subject's skeleton in [`ReportData::skeletons`].
    pub skeleton: usize,
    /// The task's target coordinates (m), one per axis of [`ReportData::target_axes`].
    pub target: Vec<f64>,
    /// The recorded reach.
    pub recorded: Track,
    /// Every converged prediction of it, in the run's protocol order.
    pub predictions: Vec<PredictionTrack>,
}

/// One fit's learned profile and its history.
#[derive(Clone, Debug, Serialize)]
pub struct FitView {
    /// Case id.
    pub id: String,
    /// Protocol name.
    pub protocol: String,
    /// `sdpi (gradient)`, `baseline (bilevel)`, `oracle (truth)`.
    pub label: String,
    /// Scaled weights per window, `w_si Φ̄_i / max_sj w_sj Φ̄_j` (as the figures); empty for a
    /// failed fit.
    pub weights: Vec<Vec<f64>>,
    /// Each feature's share of the window's cost (rows sum to 1); may be empty.
    pub shares: Vec<Vec<f64>>,
    /// `(OCP solves so far, merit)` per iteration of the fit proper (the N_w-selection
    /// iterations left out, as in the merit figure).
    pub merit: Vec<(usize, f64)>,
    /// OCP solves of the fit.
    pub ocp_solves: usize,
    /// Wall time of the fit (s).
    pub time_s: f64,
    /// Why the fit failed, if it did.
    pub error: Option<String>,
}

/// A sortable table of the page: `columns` and rows of cells (`null` for no value).
#[derive(Clone, Debug, Serialize)]
pub struct Table {
    /// Short id (HTML id of the table).
    pub id: String,
    /// Caption.
    pub title: String,
    /// Column headers.
    pub columns: Vec<String>,
    /// Digits after the point of each numeric column (`null`: text).
    pub digits: Vec<Option<u8>>,
    /// Rows: strings or numbers.
    pub rows: Vec<Vec<serde_json::Value>>,
    /// A note under the table.
    pub note: String,
}

/// Everything the page shows, embedded in it as JSON.
#[derive(Clone, Debug, Serialize)]
pub struct ReportData {
    /// Page title.
    pub title: String,
    /// `moirl <version>` of the run.
    pub generator: String,
    /// The run's dataset folder, as recorded.
    pub dataset: String,
    /// Solver name.
    pub solver: String,
    /// The learning algorithm (`gradient`, `moirl`, `bilevel`).
    pub algorithm: String,
    /// Protocol names in run order.
    pub protocols: Vec<String>,
    /// Feature names (column order of the weights).
    pub features: Vec<String>,
    /// Joint names of the model (the first subject's).
    pub joints: Vec<String>,
    /// 2 (the world's x–z plane: every point has y = 0) or 3.
    pub dims: usize,
    /// World axes (0 x, 1 y, 2 z) of the task's target.
    pub target_axes: Vec<usize>,
    /// [`POSITION_UNIT`].
    pub position_unit: f64,
    /// [`ANGLE_UNIT`].
    pub angle_unit: f64,
    /// One knot kept in `stride` (1: every knot).
    pub stride: usize,
    /// Skeletons (one per distinct subject topology; usually one).
    pub skeletons: Vec<Skeleton>,
    /// Every trial of the run, in run order.
    pub trials: Vec<TrialView>,
    /// Every fit of the run, in run order.
    pub fits: Vec<FitView>,
    /// Summary tables.
    pub tables: Vec<Table>,
    /// Warnings of the run (and of building the report).
    pub warnings: Vec<String>,
    /// The intent inference, when given.
    pub intent: Option<IntentResults>,
    /// [`COLOURS`].
    pub colours: Vec<String>,
}

/// One prediction of a trial while building: its fit's index, its error row, its q per knot.
type Prediction<'a> = (usize, &'a TrialError, &'a Vec<Vec<f64>>);

/// `sdpd (gradient)`, `baseline (bilevel)`, `oracle (truth)`.
pub fn protocol_label(run: &LoadedRun, p: Protocol) -> String {
    let algorithm = match (p, &run.manifest.settings.algorithm) {
        (Protocol::Oracle, _) => "truth",
        (Protocol::Fixed, _) => "fixed",
        (Protocol::Baseline, _) | (_, Algorithm::Bilevel(_)) => "bilevel",
        (_, Algorithm::Moirl(_)) => "moirl",
        (_, Algorithm::Gradient(_)) => "gradient",
    };
    format!("{} ({algorithm})", p.name())
}

fn algorithm_name(a: &Algorithm) -> &'static str {
    match a {
        Algorithm::Moirl(_) => "moirl",
        Algorithm::Bilevel(_) => "bilevel",
        Algorithm::Gradient(_) => "gradient",
    }
}

/// The knots kept with `stride`: 0, stride, 2·stride, …, and the last.
fn kept_knots(knots: usize, stride: usize) -> Vec<usize> {
    let mut kept: Vec<usize> = (0..knots).step_by(stride.max(1)).collect();
    if knots > 0 && kept.last() != Some(&(knots - 1)) {
        kept.push(knots - 1);
    }
    kept
}

fn quantise(x: f64, unit: f64) -> i64 {
    (x / unit).round() as i64
}

/// The report's data of `run` (read from `run_dir`), with `demos` the run's trials (as the
/// dataset gives them, in run order: targets) and `models` each subject's model;
/// `intent` an inference to show. Every trial's joint count must be its model's.
pub fn build(
    run_dir: &Path,
    run: &LoadedRun,
    demos: &[Demonstration],
    models: &BTreeMap<String, Arc<Model>>,
    intent: Option<IntentResults>,
) -> Result<ReportData, ReportError> {
    let recordings_file = run_dir.join(study::results::RECORDINGS_FILE);
    let rec_label = recordings_file.display().to_string();
    let task = &run.manifest.settings.task;
    let recs = &run.recordings.trials;
    if recs.len() != run.manifest.trials.len() {
        return Err(ReportError::new(
            &rec_label,
            format!(
                "trials: {} recordings for the {} trials of run.json",
                recs.len(),
                run.manifest.trials.len()
            ),
        ));
    }
    if demos.len() != recs.len() {
        return Err(ReportError::new(
            &rec_label,
            format!(
                "{} trials, the dataset {} has {}",
                recs.len(),
                run.manifest.dataset,
                demos.len()
            ),
        ));
    }
    // skeletons per subject (shared when equal)
    let mut skeletons: Vec<Skeleton> = Vec::new();
    let mut skeleton_of: BTreeMap<String, usize> = BTreeMap::new();
    for (s, m) in models {
        let sk = Skeleton::of(m, &task.frame)
            .map_err(|e| ReportError::new(format!("model of subject {s}"), e))?;
        let k = match skeletons.iter().position(|x| *x == sk) {
            Some(k) => k,
            None => {
                skeletons.push(sk);
                skeletons.len() - 1
            }
        };
        skeleton_of.insert(s.clone(), k);
    }
    // fits, and the factor each fit calibrated each subject's arm by (its predictions are drawn
    // on that arm)
    let mut fits = Vec::new();
    let mut fit_scales: Vec<BTreeMap<String, f64>> = Vec::new();
    let mut fit_index: BTreeMap<String, usize> = BTreeMap::new();
    for c in &run.cases {
        let o = &c.outcome;
        let weights = o.schedule.as_ref().map_or_else(Vec::new, |s| {
            let totals: Vec<f64> = if c.feature_totals.len() == s.n_features() {
                c.feature_totals.clone()
            } else {
                vec![1.0; s.n_features()]
            };
            let scaled: Vec<Vec<f64>> = s
                .windows
                .iter()
                .map(|w| w.iter().zip(&totals).map(|(w, t)| w * t).collect())
                .collect();
            let max = scaled
                .iter()
                .flatten()
                .copied()
                .filter(|v| v.is_finite())
                .fold(0.0, f64::max);
            scaled
                .into_iter()
                .map(|r| {
                    r.into_iter()
                        .map(|v| if max > 0.0 { v / max } else { v })
                        .collect()
                })
                .collect()
        });
        fit_index.insert(o.case.id.clone(), fits.len());
        fit_scales.push(o.arm_scales.clone());
        fits.push(FitView {
            id: o.case.id.clone(),
            protocol: o.case.protocol.name().to_string(),
            label: protocol_label(run, o.case.protocol),
            weights,
            shares: c.window_shares.clone(),
            merit: o
                .history
                .iter()
                .filter(|h| !h.selection && h.merit.is_finite())
                .map(|h| (h.ocp_solves, h.merit))
                .collect(),
            ocp_solves: o.ocp_solves,
            time_s: o.time_s,
            error: o.error.clone(),
        });
    }
    // predictions and errors per trial id
    let index: BTreeMap<&str, usize> = run
        .manifest
        .trials
        .iter()
        .enumerate()
        .map(|(i, t)| (t.as_str(), i))
        .collect();
    // per trial: (fit index, its error row, its predicted q)
    let mut predictions: Vec<Vec<Prediction>> = vec![Vec::new(); recs.len()];
    let order = |p: &str| {
        run.manifest
            .protocols
            .iter()
            .position(|q| q.name() == p)
            .unwrap_or(usize::MAX)
    };
    for c in &run.cases {
        let fit = fit_index[&c.outcome.case.id];
        for p in &c.predictions {
            let id = format!("{}/{}/{}", p.subject, p.posture, p.trial);
            let Some(&t) = index.get(id.as_str()) else {
                return Err(ReportError::new(
                    run_dir
                        .join(study::results::CASES_DIR)
                        .join(study::results::case_file_name(&c.outcome.case.id))
                        .display()
                        .to_string(),
                    format!("predictions: trial {id} is not a trial of run.json"),
                ));
            };
            let Some(e) = c
                .errors
                .iter()
                .find(|e| e.subject == p.subject && e.posture == p.posture && e.trial == p.trial)
            else {
                continue;
            };
            predictions[t].push((fit, e, &p.q));
        }
    }
    for list in &mut predictions {
        list.sort_by_key(|(fit, _, _)| (order(&fits[*fit].protocol), *fit));
    }
    let planar_check = |stride: usize| -> Result<(Vec<TrialView>, bool), ReportError> {
        let mut planar = true;
        let mut views = Vec::with_capacity(recs.len());
        for (t, r) in recs.iter().enumerate() {
            let d = &demos[t];
            if d.id() != r.id {
                return Err(ReportError::new(
                    &rec_label,
                    format!(
                        "trials[{t}]: {} but the dataset's trial {t} is {}",
                        r.id,
                        d.id()
                    ),
                ));
            }
            let model = models.get(&r.subject).ok_or_else(|| {
                ReportError::new(
                    &rec_label,
                    format!("trials[{t}]: no model for subject {}", r.subject),
                )
            })?;
            let sk = &skeletons[skeleton_of[&r.subject]];
            let kept = kept_knots(r.q.len(), stride);
            let mut track = |q: &[Vec<f64>],
                             what: &str,
                             model: &crate::dynamics::Model|
             -> Result<Track, ReportError> {
                // a model's data holds its joint placements: one per (scaled) model
                let mut data = Data::<f64>::new(model);
                let mut out = Track {
                    q: Vec::with_capacity(kept.len() * model.nq()),
                    p: Vec::with_capacity(kept.len() * sk.names.len() * 3),
                };
                for &k in &kept {
                    // a prediction shorter than the recording keeps its last knot
                    let Some(qk) = q.get(k).or(q.last()) else {
                        return Err(ReportError::new(&rec_label, format!("{what}: no knots")));
                    };
                    if qk.len() != model.nq() || qk.iter().any(|v| !v.is_finite()) {
                        return Err(ReportError::new(
                            &rec_label,
                            format!(
                                "{what}, knot {k}: {} joint angle(s), the model of subject {} has {} (or a value is not finite)",
                                qk.len(),
                                r.subject,
                                model.nq()
                            ),
                        ));
                    }
                    out.q.extend(qk.iter().map(|v| quantise(*v, ANGLE_UNIT)));
                    for x in sk.positions(model, &mut data, qk) {
                        if x[1].abs() > 1e-9 {
                            planar = false;
                        }
                        out.p.extend(x.iter().map(|v| quantise(*v, POSITION_UNIT)));
                    }
                }
                Ok(out)
            };
            let recorded = track(&r.q, &format!("trials[{t}] ({}).q", r.id), model)?;
            let mut preds = Vec::new();
            for (fit, e, q) in &predictions[t] {
                let f = &fits[*fit];
                let mean = e.mean_deg();
                let calibrated = match fit_scales[*fit].get(&r.subject) {
                    Some(&k) => Some(model.scaled(k).map_err(|e| {
                        ReportError::new(&f.id, format!("arm_scales[{}]: {e}", r.subject))
                    })?),
                    None => None,
                };
                let arm = calibrated.as_ref().unwrap_or(model);
                preds.push(PredictionTrack {
                    protocol: f.protocol.clone(),
                    fit: f.id.clone(),
                    fit_index: *fit,
                    held_out: e.held_out,
                    rmse_deg: mean.is_finite().then_some(mean),
                    track: track(q, &format!("prediction of {} by {}", r.id, f.id), arm)?,
                });
            }
            let target = study::trial_target(d, task).map_err(|e| {
                ReportError::new(&run.manifest.dataset, format!("trial {}: {e}", r.id))
            })?;
            views.push(TrialView {
                id: r.id.clone(),
                subject: r.subject.clone(),
                posture: r.posture.clone(),
                trial: r.trial,
                dt: r.dt,
                knots: r.q.len(),
                kept,
                skeleton: skeleton_of[&r.subject],
                target,
                recorded,
                predictions: preds,
            });
        }
        Ok((views, planar))
    };
    let features = task.feature_names();
    let joints = models
        .values()
        .next()
        .map(|m| m.joints.iter().map(|j| j.name.clone()).collect())
        .unwrap_or_default();
    let mut warnings = run.manifest.warnings.clone();
    let missing = run.missing();
    if !missing.is_empty() {
        warnings.push(format!(
            "{} of {} cases have no result yet: {}",
            missing.len(),
            run.manifest.cases.len(),
            missing.join(", ")
        ));
    }
    let mut data = ReportData {
        title: format!("moirl report — {}", run_dir.display()),
        generator: run.manifest.generator.clone(),
        dataset: run.manifest.dataset.clone(),
        solver: run.manifest.solver.clone(),
        algorithm: algorithm_name(&run.manifest.settings.algorithm).to_string(),
        protocols: run
            .manifest
            .protocols
            .iter()
            .map(|p| p.name().to_string())
            .collect(),
        features,
        joints,
        dims: 3,
        target_axes: task.axes.clone(),
        position_unit: POSITION_UNIT,
        angle_unit: ANGLE_UNIT,
        stride: 1,
        skeletons: skeletons.clone(),
        trials: Vec::new(),
        fits: fits.clone(),
        tables: tables(run),
        warnings,
        intent,
        colours: COLOURS.iter().map(|c| c.to_string()).collect(),
    };
    // the smallest stride that keeps the page within MAX_PAGE_BYTES
    let mut stride = 1;
    loop {
        let (views, planar) = planar_check(stride)?;
        data.trials = views;
        data.dims = if planar { 2 } else { 3 };
        if planar {
            for v in &mut data.trials {
                drop_y(&mut v.recorded);
                for p in &mut v.predictions {
                    drop_y(&mut p.track);
                }
            }
        }
        data.stride = stride;
        let size = serde_json::to_string(&data).map(|s| s.len()).unwrap_or(0);
        if size <= MAX_PAGE_BYTES || stride >= 64 {
            if size > MAX_PAGE_BYTES {
                data.warnings.push(format!(
                    "the page holds {size} bytes of data even with one knot in {stride}"
                ));
            }
            break;
        }
        stride = (stride * size).div_ceil(MAX_PAGE_BYTES).max(stride + 1);
    }
    Ok(data)
}

/// Keeps x and z of every point (the planar case).
fn drop_y(t: &mut Track) {
    t.p = t.p.chunks(3).flat_map(|c| [c[0], c[2]]).collect();
}

fn num(v: f64) -> serde_json::Value {
    if v.is_finite() {
        serde_json::json!(v)
    } else {
        serde_json::Value::Null
    }
}

fn mean_of(v: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for x in v.filter(|x| x.is_finite()) {
        s += x;
        n += 1;
    }
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

/// The summary tables: per protocol; held-out RMSE per posture; against the truth (with an
/// oracle); every trial's RMSE per protocol.
fn tables(run: &LoadedRun) -> Vec<Table> {
    let errors: Vec<&TrialError> = run.cases.iter().flat_map(|c| &c.errors).collect();
    let mut protocols: Vec<Protocol> = run.manifest.protocols.clone();
    protocols.retain(|p| errors.iter().any(|e| e.protocol == *p));
    let mut out = Vec::new();
    let rows = protocols
        .iter()
        .map(|&p| {
            let cases: Vec<_> = run
                .cases
                .iter()
                .filter(|c| c.outcome.case.protocol == p)
                .collect();
            let mine: Vec<&&TrialError> = errors.iter().filter(|e| e.protocol == p).collect();
            let held: Vec<&&TrialError> = mine.iter().copied().filter(|e| e.held_out).collect();
            vec![
                serde_json::json!(protocol_label(run, p)),
                serde_json::json!(cases.len()),
                serde_json::json!(cases.iter().filter(|c| c.outcome.error.is_some()).count()),
                serde_json::json!(held.len()),
                num(mean_of(held.iter().map(|e| e.rmse_q1_deg))),
                num(mean_of(held.iter().map(|e| e.rmse_q2_deg))),
                num(mean_of(held.iter().map(|e| e.mean_deg()))),
                num(mean_of(
                    mine.iter().filter(|e| !e.held_out).map(|e| e.mean_deg()),
                )),
                num(mean_of(cases.iter().map(|c| c.outcome.ocp_solves as f64))),
                num(mean_of(cases.iter().map(|c| c.outcome.time_s))),
            ]
        })
        .collect();
    out.push(Table {
        id: "protocols".into(),
        title: "Protocols: RMSE of predicted against recorded joint angles (deg)".into(),
        columns: [
            "protocol",
            "fits",
            "failed fits",
            "held-out trials",
            "held-out q1",
            "held-out q2",
            "held-out mean",
            "in-sample mean",
            "OCP solves per fit",
            "time per fit (s)",
        ]
        .map(String::from)
        .to_vec(),
        digits: vec![None, Some(0), Some(0), Some(0), Some(2), Some(2), Some(2), Some(2), Some(0), Some(2)],
        rows,
        note: "Held out: trials the fit did not learn from; in-sample: trials it learned from (none for the oracle, which fits nothing).".into(),
    });
    let mut postures: Vec<String> = errors.iter().map(|e| e.posture.clone()).collect();
    postures.sort();
    postures.dedup();
    out.push(Table {
        id: "postures".into(),
        title: "Held-out RMSE per posture (deg, mean of the joints)".into(),
        columns: std::iter::once("posture".to_string())
            .chain(protocols.iter().map(|p| p.name().to_string()))
            .collect(),
        digits: std::iter::once(None)
            .chain(protocols.iter().map(|_| Some(2)))
            .collect(),
        rows: postures
            .iter()
            .map(|post| {
                std::iter::once(serde_json::json!(post))
                    .chain(protocols.iter().map(|&p| {
                        num(mean_of(
                            errors
                                .iter()
                                .filter(|e| e.protocol == p && e.held_out && &e.posture == post)
                                .map(|e| e.mean_deg()),
                        ))
                    }))
                    .collect()
            })
            .collect(),
        note: String::new(),
    });
    if let Some(rows) = crate::study::truth_rows(&run.cases) {
        out.push(Table {
            id: "truth".into(),
            title: "Against the truth (the oracle: the true profile's predictions)".into(),
            columns: [
                "protocol",
                "held-out RMSE",
                "/ oracle",
                "/ baseline",
                "in-sample RMSE",
                "profile r (mean)",
                "profile r (lowest)",
                "OCP solves per fit",
                "time per fit (s)",
            ]
            .map(String::from)
            .to_vec(),
            digits: vec![None, Some(2), Some(2), Some(2), Some(2), Some(2), Some(2), Some(0), Some(2)],
            rows: rows
                .iter()
                .map(|r| {
                    vec![
                        serde_json::json!(protocol_label(run, r.protocol)),
                        num(r.held_out_rmse),
                        num(r.vs_oracle),
                        num(r.vs_baseline),
                        num(r.in_sample_rmse),
                        num(r.correlation.0),
                        num(r.correlation.1),
                        num(r.solves_per_fit),
                        num(r.time_per_fit_s),
                    ]
                })
                .collect(),
            note: "RMSE in degrees, mean of the joints; ratios on the trials both hold out; r: correlation of the learned profile with the truth.".into(),
        });
    }
    out.push(Table {
        id: "trials".into(),
        title: "Every prediction (click a row to show its trial)".into(),
        columns: [
            "trial", "subject", "posture", "#", "protocol", "fit", "held out", "q1", "q2", "mean",
        ]
        .map(String::from)
        .to_vec(),
        digits: vec![
            None,
            None,
            None,
            Some(0),
            None,
            None,
            None,
            Some(2),
            Some(2),
            Some(2),
        ],
        rows: errors
            .iter()
            .map(|e| {
                vec![
                    serde_json::json!(format!("{}/{}/{}", e.subject, e.posture, e.trial)),
                    serde_json::json!(e.subject),
                    serde_json::json!(e.posture),
                    serde_json::json!(e.trial),
                    serde_json::json!(e.protocol.name()),
                    serde_json::json!(e.fit),
                    serde_json::json!(if e.held_out { "yes" } else { "no" }),
                    num(e.rmse_q1_deg),
                    num(e.rmse_q2_deg),
                    num(e.mean_deg()),
                ]
            })
            .collect(),
        note: "RMSE in degrees; empty: the prediction failed.".into(),
    });
    out
}

/// JSON for an inline `<script type="application/json">`: `<`, `>` and `&` escaped as
/// `\u003c`… so that no `</script>` or comment can end the element.
fn inline_json(data: &ReportData) -> Result<String, String> {
    let json = serde_json::to_string(data).map_err(|e| e.to_string())?;
    Ok(json
        .replace('<', "\\u003c")
        .replace('>', "\\u003e")
        .replace('&', "\\u0026"))
}

fn escape_html(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

const PAGE: &str = include_str!("page.html");
const STYLE: &str = include_str!("page.css");
const SCRIPT: &str = include_str!("page.js");

/// The page: [`PAGE`] with the title, the CSS, the data and the script inlined.
pub fn render_html(data: &ReportData) -> Result<String, String> {
    let json = inline_json(data)?;
    Ok(PAGE
        .replacen("{{TITLE}}", &escape_html(&data.title), 1)
        .replacen("{{STYLE}}", STYLE, 1)
        .replacen("{{SCRIPT}}", SCRIPT, 1)
        .replacen("{{DATA}}", &json, 1))
}

/// Writes the page of `data` to `path` atomically ([`crate::output::write_atomically`]);
/// returns its size in bytes.
pub fn write_report(path: &Path, data: &ReportData) -> Result<usize, ReportError> {
    let html = render_html(data).map_err(|e| ReportError::new(path.display().to_string(), e))?;
    crate::output::write_atomically(path, html.as_bytes())
        .map_err(|e| ReportError::new(path.display().to_string(), e))?;
    Ok(html.len())
}
