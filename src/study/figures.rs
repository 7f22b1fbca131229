//! The figures of a run, from its case files alone (see [`crate::plot`] for the drawing).
//!
//! - `weights_<protocol>`: learned weights and cost shares over normalised time, averaged over
//!   the fits of each panel — per posture for SDPD, per subject for SDPI and the baseline (one
//!   "all subjects" panel beyond six subjects), one panel for SIPI. A fit's weights are shown
//!   as `w_si Φ̄_i / max_sj w_sj Φ̄_j`, where `Φ̄_i` is feature i's mean total over the fit's
//!   predictions: the raw weights multiply features of different units, and this scaling makes
//!   them comparable (what window s's weights would cost on a whole typical reach, relative to
//!   the largest). Fits with different N_w are averaged on a common grid of windows.
//! - `weights_truth`: for a simulated dataset (one with `truth/` beside its manifest, found
//!   through run.json's `dataset`), the true weights and shares of its trials per posture,
//!   scaled the same way — what the learned profiles should recover.
//! - `rmse_by_posture`, `rmse_by_subject`: boxplots of the held-out trials' RMSE (mean of q1 and
//!   q2, degrees), one box per protocol that holds out trials (none when no protocol does).
//! - `trial_<subject>_<posture>_<trial>`: the trial held out by the most protocols, recorded
//!   against each protocol's prediction.
//! - `merit`: merit against OCP solves of every fit, coloured by protocol and algorithm.

use super::results::LoadedRun;
use super::{Algorithm, CaseResult, Protocol};
use crate::plot::{self, BoxSeries, JointTrace, MeritCurve, PlotError, ProfilePanel};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Subjects beyond which SDPI / baseline weight figures show one averaged panel.
const MAX_SUBJECT_PANELS: usize = 6;

/// Name prefixes of the figures [`write_figures`] draws.
const FIGURE_PREFIXES: [&str; 4] = ["weights_", "rmse_by_", "trial_", "merit."];

/// Removes earlier figures of ours from `dir` (PNG and SVG files whose names start with one
/// of [`FIGURE_PREFIXES`]), so that a redraw leaves no stale figure; other files stay.
pub(crate) fn remove_old_figures(dir: &Path) -> Result<(), PlotError> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(());
    };
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().to_string();
        let ours = FIGURE_PREFIXES.iter().any(|p| name.starts_with(p))
            && (name.ends_with(".png") || name.ends_with(".svg"));
        if ours {
            std::fs::remove_file(entry.path()).map_err(|e| PlotError {
                file: entry.path().display().to_string(),
                reason: e.to_string(),
            })?;
        }
    }
    Ok(())
}

/// Writes every figure of `run` into `dir` (PNG and SVG), replacing earlier figures of ours
/// there; returns the files written.
pub fn write_figures(dir: &Path, run: &LoadedRun) -> Result<Vec<PathBuf>, PlotError> {
    remove_old_figures(dir)?;
    let mut written = Vec::new();
    let features = run.manifest.settings.task.feature_names();
    let protocols = figure_protocols(run);
    let dataset = Path::new(&run.manifest.dataset);
    let truth = truth_panels(dataset).map_err(|reason| PlotError {
        file: dataset.join("truth").display().to_string(),
        reason,
    })?;
    let has_truth_figure = truth.as_ref().is_some_and(|p| !p.is_empty());
    for &p in &protocols {
        // the oracle's weights are the truth's: drawn as `weights_truth` when the dataset's
        // truth index gives its per-subject detail, else as `weights_oracle`
        if p == Protocol::Oracle && has_truth_figure {
            continue;
        }
        let panels = profile_panels(run, p);
        if panels.is_empty() {
            continue;
        }
        let title = format!(
            "{}: learned weights and cost shares over normalised time",
            label(run, p)
        );
        written.extend(plot::profile_figure(
            &dir.join(format!("weights_{}", p.name())),
            &title,
            &features,
            &panels,
        )?);
    }
    if let Some(panels) = truth.filter(|p| !p.is_empty()) {
        written.extend(plot::profile_figure(
            &dir.join("weights_truth"),
            "ground truth of the simulated dataset: weights and cost shares over normalised time",
            &features,
            &panels,
        )?);
    }
    for (stem, key, what) in [
        ("rmse_by_posture", Key::Posture, "posture"),
        ("rmse_by_subject", Key::Subject, "subject"),
    ] {
        let (groups, series) = rmse_groups(run, &protocols, key);
        if groups.is_empty() || series.is_empty() {
            continue;
        }
        written.extend(plot::box_figure(
            &dir.join(stem),
            &format!("RMSE of held-out trials per {what}"),
            "RMSE, mean of q1 and q2 (deg)",
            &groups,
            &series,
        )?);
    }
    if let Some((trial, traces)) = trial_figure(run) {
        let stem = format!("trial_{}", trial.replace('/', "_"));
        written.extend(plot::joint_figure(
            &dir.join(stem),
            &format!("Trial {trial}: recorded and predicted joint angles"),
            &traces,
        )?);
    }
    let curves = merit_curves(run, &protocols);
    if !curves.is_empty() {
        written.extend(plot::merit_figure(
            &dir.join("merit"),
            "IRL merit against OCP solves, per fit",
            &curves,
        )?);
    }
    Ok(written)
}

/// `sdpd (moirl)`, `baseline (bilevel)`.
fn label(run: &LoadedRun, p: Protocol) -> String {
    let algorithm = match (p, &run.manifest.settings.algorithm) {
        (Protocol::Oracle, _) => "truth",
        (Protocol::Baseline, _) | (_, Algorithm::Bilevel(_)) => "bilevel",
        (_, Algorithm::Moirl(_)) => "moirl",
        (_, Algorithm::Gradient(_)) => "gradient",
    };
    format!("{} ({algorithm})", p.name())
}

/// `(subject, posture)` of a manifest trial id `subject/posture/trial`.
fn subject_posture(id: &str) -> (String, String) {
    let mut parts = id.split('/');
    let s = parts.next().unwrap_or_default().to_string();
    let p = parts.next().unwrap_or_default().to_string();
    (s, p)
}

fn profile_panels(run: &LoadedRun, protocol: Protocol) -> Vec<ProfilePanel> {
    let cases: Vec<&CaseResult> = run
        .cases
        .iter()
        .filter(|c| c.outcome.case.protocol == protocol && c.outcome.schedule.is_some())
        .filter(|c| !c.window_shares.is_empty())
        .collect();
    let first_trial = |c: &CaseResult| {
        c.outcome
            .case
            .covered
            .first()
            .and_then(|&i| run.manifest.trials.get(i))
            .map(|id| subject_posture(id))
            .unwrap_or_default()
    };
    let subjects: std::collections::BTreeSet<String> =
        cases.iter().map(|c| first_trial(c).0).collect();
    let mut groups: BTreeMap<String, Vec<&CaseResult>> = BTreeMap::new();
    for c in cases {
        let (subject, posture) = first_trial(c);
        let key = match protocol {
            Protocol::Sdpd => posture,
            Protocol::Sdpi | Protocol::Baseline if subjects.len() <= MAX_SUBJECT_PANELS => subject,
            _ => "all subjects".to_string(),
        };
        groups.entry(key).or_default().push(c);
    }
    groups
        .into_iter()
        .filter_map(|(title, cases)| {
            let samples: Vec<ProfileSample> = cases
                .iter()
                .filter_map(|c| ProfileSample::of_case(c))
                .collect();
            average_profile(title, &samples)
        })
        .collect()
}

/// What one fit (or one simulated trial) contributes to a profile panel.
struct ProfileSample<'a> {
    /// Weights per window (raw-feature units), N_w × N_Φ.
    windows: &'a [Vec<f64>],
    /// Each feature's whole-trajectory total Φ̄_i (raw units).
    totals: Vec<f64>,
    /// Shares of the cost per window, N_w × N_Φ.
    shares: Vec<Vec<f64>>,
}

impl<'a> ProfileSample<'a> {
    /// The sample of a finished fit (None for a failed one or one without a prediction).
    fn of_case(c: &'a CaseResult) -> Option<Self> {
        let schedule = c.outcome.schedule.as_ref()?;
        Some(ProfileSample {
            windows: &schedule.windows,
            totals: c.feature_totals.clone(),
            shares: c.window_shares.clone(),
        })
    }
}

/// The mean scaled weights and mean shares of `samples` on a grid of `max N_w` windows.
fn average_profile(title: String, samples: &[ProfileSample]) -> Option<ProfilePanel> {
    let grid = samples.iter().map(|c| c.windows.len()).max()?;
    let n_features = samples.first()?.totals.len();
    let mut weights = vec![vec![0.0; n_features]; grid];
    let mut shares = vec![vec![0.0; n_features]; grid];
    let mut count = 0.0;
    for c in samples {
        let n_w = c.windows.len();
        let fits = |rows: &[Vec<f64>]| rows.iter().all(|r| r.len() == n_features);
        if n_w == 0
            || c.totals.len() != n_features
            || c.shares.len() != n_w
            || !fits(c.windows)
            || !fits(&c.shares)
        {
            continue;
        }
        let scaled: Vec<Vec<f64>> = c
            .windows
            .iter()
            .map(|w| w.iter().zip(&c.totals).map(|(w, t)| w * t).collect())
            .collect();
        let max = scaled.iter().flatten().cloned().fold(0.0, f64::max);
        let scale = if max > 0.0 { 1.0 / max } else { 0.0 };
        for b in 0..grid {
            // the window of this sample that holds the grid window's centre
            let s = (((b as f64 + 0.5) / grid as f64) * n_w as f64) as usize;
            let s = s.min(n_w - 1);
            for i in 0..n_features {
                weights[b][i] += scaled[s][i] * scale;
                shares[b][i] += c.shares[s][i];
            }
        }
        count += 1.0;
    }
    if count == 0.0 {
        return None;
    }
    for row in weights.iter_mut().chain(shares.iter_mut()) {
        for v in row.iter_mut() {
            *v /= count;
        }
    }
    Some(ProfilePanel {
        title: match count as usize {
            1 => format!("{title} (1 fit)"),
            n => format!("{title} ({n} fits)"),
        },
        weights,
        shares,
    })
}

/// The ground truth of a simulated dataset (`truth/index.json` beside its manifest), as
/// profile panels per posture averaged over subjects and trials, scaled as the learned ones;
/// None when the dataset has no ground truth.
fn truth_panels(dataset: &Path) -> Result<Option<Vec<ProfilePanel>>, String> {
    use crate::data::simulate::{read_feature_totals, read_truth_trials};
    if !dataset.join("truth").join("index.json").is_file() {
        return Ok(None);
    }
    let trials = read_truth_trials(dataset).map_err(|e| e.to_string())?;
    // per posture: each trial's schedule and its per-window feature totals
    type Trial = (crate::cost::WeightSchedule, Vec<Vec<f64>>);
    let mut by_posture: BTreeMap<String, Vec<Trial>> = BTreeMap::new();
    for t in &trials {
        let schedule = crate::cost::WeightSchedule::from_file(dataset.join(&t.weights))
            .map_err(|e| e.to_string())?;
        let totals =
            read_feature_totals(&dataset.join(&t.trajectory)).map_err(|e| e.to_string())?;
        by_posture
            .entry(t.posture.clone())
            .or_default()
            .push((schedule, totals));
    }
    let panels = by_posture
        .into_iter()
        .filter_map(|(posture, trials)| {
            let samples: Vec<ProfileSample> = trials
                .iter()
                .filter_map(|(schedule, totals)| {
                    let per_window = nalgebra::DMatrix::from_row_iterator(
                        totals.len(),
                        totals.first()?.len(),
                        totals.iter().flatten().copied(),
                    );
                    if per_window.shape() != (schedule.n_windows(), schedule.features.len()) {
                        return None;
                    }
                    let shares = schedule.window_shares(&per_window);
                    Some(ProfileSample {
                        windows: &schedule.windows,
                        totals: per_window.row_sum().iter().copied().collect(),
                        shares: shares
                            .row_iter()
                            .map(|r| r.iter().copied().collect())
                            .collect(),
                    })
                })
                .collect();
            average_profile(posture, &samples)
        })
        .map(|mut p| {
            p.title = p
                .title
                .replace(" fit)", " trial)")
                .replace(" fits)", " trials)");
            p
        })
        .collect();
    Ok(Some(panels))
}

#[derive(Clone, Copy)]
enum Key {
    Posture,
    Subject,
}

fn rmse_groups(run: &LoadedRun, protocols: &[Protocol], key: Key) -> (Vec<String>, Vec<BoxSeries>) {
    let result = run.study_result();
    let key_of = |e: &super::TrialError| match key {
        Key::Posture => e.posture.clone(),
        Key::Subject => e.subject.clone(),
    };
    let mut groups: Vec<String> = result.errors.iter().map(key_of).collect();
    groups.sort();
    groups.dedup();
    // a protocol without held-out trials (SDPD with every trial trained on) has no box
    let series = protocols
        .iter()
        .filter(|&&p| result.errors.iter().any(|e| e.protocol == p && e.held_out))
        .map(|&p| BoxSeries {
            name: label(run, p),
            values: groups
                .iter()
                .map(|g| {
                    result
                        .errors
                        .iter()
                        .filter(|e| e.protocol == p && e.held_out && &key_of(e) == g)
                        .map(|e| e.mean_deg())
                        .filter(|v| v.is_finite())
                        .collect()
                })
                .collect(),
        })
        .collect();
    (groups, series)
}

/// The recorded trial that the most protocols hold out (the first such, in dataset order),
/// with every protocol's prediction of it; a prediction of a trial the fit learned from is
/// labelled so.
/// The trial the trial figure shows and its traces (degrees, q1 and q2): the trial with the
/// most protocols predicting it held out (then with the most predictions), its recording first,
/// then one trace per protocol of the run but the fixed-weight one (in the run's order: the
/// learning protocols, the baseline, the oracle) that predicts that trial, each the protocol's
/// prediction of exactly that `subject/posture/trial` — the first fit covering it — named
/// `sdpd (moirl)`, or `… (trained on it)` when the fit trained on it.
/// `None` when no trial has a prediction.
pub fn trial_figure(run: &LoadedRun) -> Option<(String, Vec<JointTrace>)> {
    trial_traces(run, &figure_protocols(run))
}

/// The protocols the figures show: the run's, in its order, but the fixed-weight one.
fn figure_protocols(run: &LoadedRun) -> Vec<Protocol> {
    run.manifest
        .protocols
        .iter()
        .copied()
        .filter(|p| *p != Protocol::Fixed)
        .collect()
}

fn trial_traces(run: &LoadedRun, protocols: &[Protocol]) -> Option<(String, Vec<JointTrace>)> {
    let mut best: Option<(usize, usize, String, Vec<JointTrace>)> = None;
    for rec in &run.recordings.trials {
        let mut traces = vec![JointTrace {
            name: "recorded".into(),
            dt: rec.dt,
            q_deg: degrees(&rec.q),
        }];
        let mut held = 0;
        for &p in protocols {
            let found = run
                .cases
                .iter()
                .filter(|c| c.outcome.case.protocol == p)
                .find_map(|c| {
                    let pred = c.predictions.iter().find(|t| {
                        t.subject == rec.subject && t.posture == rec.posture && t.trial == rec.trial
                    })?;
                    let held_out = c.errors.iter().any(|e| {
                        e.held_out
                            && e.subject == rec.subject
                            && e.posture == rec.posture
                            && e.trial == rec.trial
                    });
                    Some((pred, held_out))
                });
            if let Some((t, held_out)) = found {
                held += usize::from(held_out);
                let name = if held_out {
                    label(run, p)
                } else {
                    format!("{} (trained on it)", label(run, p))
                };
                traces.push(JointTrace {
                    name,
                    dt: rec.dt,
                    q_deg: degrees(&t.q),
                });
            }
        }
        let key = (held, traces.len());
        if traces.len() > 1 && best.as_ref().is_none_or(|b| key > (b.0, b.1)) {
            best = Some((held, traces.len(), rec.id.clone(), traces));
        }
    }
    best.map(|(_, _, id, traces)| (id, traces))
}

/// The first two joint angles in degrees (the trial figures show q1 and q2; a missing joint
/// is NaN).
fn degrees(q: &[Vec<f64>]) -> Vec<[f64; 2]> {
    q.iter()
        .map(|q| [0, 1].map(|j| q.get(j).copied().unwrap_or(f64::NAN).to_degrees()))
        .collect()
}

fn merit_curves(run: &LoadedRun, protocols: &[Protocol]) -> Vec<MeritCurve> {
    run.cases
        .iter()
        .filter(|c| protocols.contains(&c.outcome.case.protocol))
        .filter(|c| !c.outcome.history.is_empty())
        .map(|c| MeritCurve {
            algorithm: label(run, c.outcome.case.protocol),
            points: c
                .outcome
                .history
                .iter()
                // the N_w-selection fit's merits are over other demonstrations
                .filter(|h| !h.selection)
                .map(|h| (h.ocp_solves as f64, h.merit))
                .collect(),
        })
        .collect()
}
