//! Result files of a protocol run: `rmse.csv` (one row per trial), `weights.json` (every fitted
//! schedule with the cases it covers), and a Markdown summary with the study's tables.

use super::results::LoadedRun;
use super::{CaseResult, FitOutcome, Protocol, StudyResult, TrialError};
use crate::cost::resample_windows;
use serde_json::{json, Value};
use std::collections::BTreeMap;

/// `protocol,subject,posture,trial,held_out,rmse_q1_deg,rmse_q2_deg` rows (NaN: prediction failed).
pub fn rmse_csv(errors: &[TrialError]) -> String {
    let mut out = String::from("protocol,subject,posture,trial,held_out,rmse_q1_deg,rmse_q2_deg\n");
    for e in errors {
        out.push_str(&format!(
            "{},{},{},{},{},{:.6},{:.6}\n",
            e.protocol.name(),
            e.subject,
            e.posture,
            e.trial,
            e.held_out,
            e.rmse_q1_deg,
            e.rmse_q2_deg
        ));
    }
    out
}

/// Every fitted schedule with its case (training and covered trials as `subject/posture/trial`).
pub fn weights_json(fits: &[FitOutcome], ids: &[String]) -> Value {
    Value::Array(
        fits.iter()
            .map(|f| {
                json!({
                    "protocol": f.case.protocol.name(),
                    "fit": f.case.id,
                    "training": f.case.training.iter().map(|&i| ids[i].clone()).collect::<Vec<_>>(),
                    "covers": f.case.covered.iter().map(|&i| ids[i].clone()).collect::<Vec<_>>(),
                    "schedule": f.schedule,
                    "error": f.error,
                    "ocp_solves": f.ocp_solves,
                    "time_s": f.time_s,
                })
            })
            .collect(),
    )
}

/// Mean of the finite values, and how many were not finite.
fn mean(values: impl Iterator<Item = f64>) -> (f64, usize) {
    let (mut sum, mut n, mut bad) = (0.0, 0usize, 0usize);
    for v in values {
        if v.is_finite() {
            sum += v;
            n += 1;
        } else {
            bad += 1;
        }
    }
    (if n > 0 { sum / n as f64 } else { f64::NAN }, bad)
}

fn table(errors: &[TrialError], protocols: &[Protocol], held_out_only: bool) -> String {
    let postures: Vec<String> = {
        let mut p: Vec<String> = errors.iter().map(|e| e.posture.clone()).collect();
        p.sort();
        p.dedup();
        p
    };
    let mut out = String::from("| Initial posture |");
    for p in protocols {
        out.push_str(&format!(" {0} q1 | {0} q2 | {0} Avg |", p.name()));
    }
    out.push('\n');
    out.push_str(&format!("|---|{}\n", "---|".repeat(3 * protocols.len())));
    let rows: Vec<Option<&str>> = postures
        .iter()
        .map(|p| Some(p.as_str()))
        .chain([None])
        .collect();
    let mut empty = false;
    for row in rows {
        out.push_str(&format!("| {} |", row.unwrap_or("All")));
        for p in protocols {
            let sel: Vec<&TrialError> = errors
                .iter()
                .filter(|e| {
                    e.protocol == *p
                        && (!held_out_only || e.held_out)
                        && row.is_none_or(|r| e.posture == r)
                })
                .collect();
            if sel.is_empty() {
                // no trials here (held-out: every trial trained the fit); NaN means failures
                out.push_str(&format!(" {NO_TRIALS} | {NO_TRIALS} | {NO_TRIALS} |"));
                empty = true;
                continue;
            }
            let (q1, _) = mean(sel.iter().map(|e| e.rmse_q1_deg));
            let (q2, _) = mean(sel.iter().map(|e| e.rmse_q2_deg));
            let (avg, _) = mean(sel.iter().map(|e| e.mean_deg()));
            out.push_str(&format!(" {q1:.2} | {q2:.2} | **{avg:.2}** |"));
        }
        out.push('\n');
    }
    if empty {
        out.push_str(&format!(
            "\n{NO_TRIALS}: no {} trials (NaN: every prediction failed)\n",
            if held_out_only { "held-out" } else { "such" }
        ));
    }
    out
}

/// A table cell without trials to average.
const NO_TRIALS: &str = "—";

/// The study's tables: RMSE (deg) per posture and overall, q1, q2 and their average, for every
/// protocol present (the baseline's columns beside), over all trials and over held-out trials
/// (one table when every trial is held out); then, when there are fits, per protocol the
/// number of fits, failures, OCP solves and time per fit. A cell without trials (no held-out
/// trials: SDPD trained on all of a posture's trials) shows "—"; NaN means every prediction
/// in it failed.
pub fn summary_markdown(fits: &[FitOutcome], errors: &[TrialError]) -> String {
    let mut protocols: Vec<Protocol> = errors.iter().map(|e| e.protocol).collect();
    protocols.sort();
    protocols.dedup();
    let mut out = String::from("# moirl results\n\nRMSE of predicted vs recorded joint angles (degrees), mean over trials.\n\n");
    if errors.iter().all(|e| e.held_out) {
        // one table: every trial is held out
        out.push_str("## All trials (all held out: none used for fitting)\n\n");
        out.push_str(&table(errors, &protocols, false));
    } else {
        out.push_str("## All trials\n\n");
        out.push_str(&table(errors, &protocols, false));
        out.push_str("\n## Held-out trials (not used for fitting)\n\n");
        out.push_str(&table(errors, &protocols, true));
    }
    if fits.is_empty() {
        return out;
    }
    out.push_str("\n## Fits\n\n| protocol | fits | failed fits | failed predictions | OCP solves per fit | time per fit (s) |\n|---|---|---|---|---|---|\n");
    let mut by: BTreeMap<Protocol, Vec<&FitOutcome>> = BTreeMap::new();
    for f in fits {
        by.entry(f.case.protocol).or_default().push(f);
    }
    for (p, list) in by {
        let failed = list.iter().filter(|f| f.schedule.is_none()).count();
        let bad_predictions = errors
            .iter()
            .filter(|e| {
                e.protocol == p && !(e.rmse_q1_deg.is_finite() && e.rmse_q2_deg.is_finite())
            })
            .count();
        let (solves, _) = mean(list.iter().map(|f| f.ocp_solves as f64));
        let (time, _) = mean(list.iter().map(|f| f.time_s));
        out.push_str(&format!(
            "| {} | {} | {failed} | {bad_predictions} | {solves:.1} | {time:.2} |\n",
            p.name(),
            list.len()
        ));
    }
    out.push_str(&calibration_markdown(fits));
    out
}

/// The arm calibration of a run's fits (`study::calibration`) as a Markdown section: per
/// subject, the fits that calibrated its arm and the length factor's mean, lowest and highest
/// over them (the oracle's, from every trial, left out). Empty when no fit calibrated an arm.
pub fn calibration_markdown(fits: &[FitOutcome]) -> String {
    let mut by: BTreeMap<&str, Vec<f64>> = BTreeMap::new();
    // the oracle's factors (from every trial) are not a fit's
    for f in fits.iter().filter(|f| f.case.protocol != Protocol::Oracle) {
        for (subject, k) in &f.arm_scales {
            by.entry(subject).or_default().push(*k);
        }
    }
    if by.is_empty() {
        return String::new();
    }
    let mut out = String::from(
        "\n## Arm calibration\n\nEach fit scaled the subject's arm (segment lengths ×k, masses kept) so that its training demonstrations end on the target (the oracle's, from every trial, is not counted).\n\n| subject | fits | mean k | lowest | highest |\n|---|---|---|---|---|\n",
    );
    for (subject, ks) in by {
        let n = ks.len() as f64;
        let lo = ks.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = ks.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        out.push_str(&format!(
            "| {subject} | {} | {:.4} | {lo:.4} | {hi:.4} |\n",
            ks.len(),
            ks.iter().sum::<f64>() / n
        ));
    }
    out
}

/// The comparison of runs on the same cases, `(name, result, wall time s)`: a Markdown table
/// (fits, mean final merit, mean RMSE over all and held-out trials — "—" without such trials —,
/// OCP solves, wall time) and the
/// curves as CSV `algorithm,fit,iteration,ocp_solves,time_s,merit`.
pub fn compare_report(runs: &[(&str, &StudyResult, f64)]) -> (String, String) {
    let mut table = String::from(
        "| algorithm | fits | mean final merit | mean RMSE all (deg) | mean RMSE held-out (deg) | OCP solves | wall time (s) |\n|---|---|---|---|---|---|---|\n",
    );
    let mut curves = String::from("algorithm,fit,iteration,ocp_solves,time_s,merit\n");
    for (name, result, wall) in runs {
        let finals: Vec<f64> = result
            .fits
            .iter()
            .filter_map(|f| f.history.last().map(|h| h.merit))
            .collect();
        let mean = |v: Vec<f64>| {
            let v: Vec<f64> = v.into_iter().filter(|x| x.is_finite()).collect();
            if v.is_empty() {
                f64::NAN
            } else {
                v.iter().sum::<f64>() / v.len() as f64
            }
        };
        let rmse = |held: bool| {
            let rows: Vec<f64> = result
                .errors
                .iter()
                .filter(|e| !held || e.held_out)
                .map(|e| e.mean_deg())
                .collect();
            if rows.is_empty() {
                // no such trials, not failed predictions
                NO_TRIALS.to_string()
            } else {
                format!("{:.2}", mean(rows))
            }
        };
        let solves: usize = result.fits.iter().map(|f| f.ocp_solves).sum();
        table.push_str(&format!(
            "| {name} | {} | {:.4e} | {} | {} | {solves} | {wall:.1} |\n",
            result.fits.len(),
            mean(finals),
            rmse(false),
            rmse(true)
        ));
        for f in &result.fits {
            for (i, h) in f.history.iter().enumerate() {
                curves.push_str(&format!(
                    "{name},{},{i},{},{:.6},{:e}\n",
                    f.case.id, h.ocp_solves, h.time_s, h.merit
                ));
            }
        }
    }
    (table, curves)
}

/// The SDPI and baseline cases of the subjects that have both (the two learn from the same
/// demonstrations, so only such pairs compare), and the subjects left out, each with the
/// protocol it lacks (a partial run). A case's subject is its id's part after `protocol/`.
fn same_subjects(cases: &[CaseResult]) -> (Vec<&CaseResult>, Vec<&CaseResult>, Vec<String>) {
    let subject = |c: &CaseResult| {
        c.outcome
            .case
            .id
            .split_once('/')
            .map(|(_, s)| s.to_string())
    };
    let of = |p: Protocol| -> std::collections::BTreeSet<String> {
        cases
            .iter()
            .filter(|c| c.outcome.case.protocol == p)
            .filter_map(subject)
            .collect()
    };
    let (sdpi, baseline) = (of(Protocol::Sdpi), of(Protocol::Baseline));
    let keep = |p: Protocol| -> Vec<&CaseResult> {
        cases
            .iter()
            .filter(|c| c.outcome.case.protocol == p)
            .filter(|c| subject(c).is_some_and(|s| sdpi.contains(&s) && baseline.contains(&s)))
            .collect()
    };
    let left_out = sdpi
        .symmetric_difference(&baseline)
        .map(|s| {
            let lacks = if sdpi.contains(s) { "baseline" } else { "sdpi" };
            format!("{s} (no {lacks})")
        })
        .collect();
    (keep(Protocol::Sdpi), keep(Protocol::Baseline), left_out)
}

/// Writes the tables of a run into `out`, each atomically: `rmse.csv`, `weights.json`,
/// `history.json` (per fit: protocol, id, history, OCP solves, time), `summary.md`, and, when
/// the run has both SDPI (MO-IRL) and the baseline — which learn from the same demonstrations —
/// `compare.md` and `curves.csv` ([`compare_report`], wall time = summed fit times; otherwise
/// an earlier write's copies are removed). Returns the paths written.
pub fn write_tables(
    out: &std::path::Path,
    run: &super::results::LoadedRun,
) -> Result<Vec<std::path::PathBuf>, crate::error::ResultsError> {
    let result = run.study_result();
    let mut files: Vec<(&str, String)> = vec![
        ("rmse.csv", rmse_csv(&result.errors)),
        (
            "weights.json",
            pretty(&weights_json(&result.fits, &run.manifest.trials)),
        ),
        ("history.json", pretty(&history_json(&result.fits))),
        ("summary.md", run_summary(run)),
    ];
    let (sdpi_cases, baseline_cases, left_out) = same_subjects(&run.cases);
    let of = |cases: &[&CaseResult]| {
        let result = StudyResult::from_cases(cases.iter().copied());
        let time: f64 = result.fits.iter().map(|f| f.time_s).sum();
        (result, time)
    };
    let (sdpi, baseline) = (of(&sdpi_cases), of(&baseline_cases));
    if !sdpi.0.fits.is_empty() && !baseline.0.fits.is_empty() {
        let name = match run.manifest.settings.algorithm {
            super::Algorithm::Moirl(_) => "sdpi (moirl)",
            super::Algorithm::Bilevel(_) => "sdpi (bilevel)",
            super::Algorithm::Gradient(_) => "sdpi (gradient)",
        };
        let runs = [
            (name, &sdpi.0, sdpi.1),
            ("baseline (bilevel, N_w = 1)", &baseline.0, baseline.1),
        ];
        let (table, curves) = compare_report(&runs);
        // a subject with only one of the two fits (a partial run) would compare different
        // demonstrations: left out, and said
        let partial = if left_out.is_empty() {
            String::new()
        } else {
            format!(
                "**Partial: subjects with only one of the two fits are left out** ({}).\n\n",
                left_out.join(", ")
            )
        };
        files.push((
            "compare.md",
            format!(
                "# SDPI against the bilevel baseline (same demonstrations, solver {})\n\n{partial}Wall time: fit times summed over fits. Each final merit is its algorithm's own objective (gradient IRL's weighs the velocity residuals by its `velocity_weight` β, by default (0.3·T_d·dt)²; bilevel and MO-IRL add rad and rad/s as they are): compare the algorithms by the RMSE columns.\n\n{table}",
                run.manifest.solver
            ),
        ));
        files.push(("curves.csv", curves));
    } else {
        // an earlier write's comparison no longer describes these cases (a run merged anew
        // without its SDPI or baseline cases): gone rather than left beside the new tables
        for name in ["compare.md", "curves.csv"] {
            let path = out.join(name);
            if path.exists() {
                std::fs::remove_file(&path).map_err(|e| crate::error::ResultsError::Io {
                    file: path.display().to_string(),
                    reason: e.to_string(),
                })?;
            }
        }
    }
    let mut written = Vec::new();
    for (name, text) in files {
        let path = out.join(name);
        crate::output::write_atomically(&path, text.as_bytes()).map_err(|reason| {
            crate::error::ResultsError::Io {
                file: path.display().to_string(),
                reason,
            }
        })?;
        written.push(path);
    }
    Ok(written)
}

fn pretty(v: &Value) -> String {
    serde_json::to_string_pretty(v).unwrap_or_else(|_| v.to_string())
}

/// Per fit: protocol, id, per-iteration history, OCP solves and time.
pub fn history_json(fits: &[FitOutcome]) -> Value {
    Value::Array(
        fits.iter()
            .map(|f| json!({"protocol": f.case.protocol.name(), "fit": f.case.id, "history": f.history, "ocp_solves": f.ocp_solves, "time_s": f.time_s}))
            .collect(),
    )
}

/// `summary.md` of a run: a line naming the cases without a result when there are any,
/// [`summary_markdown`], then, when the run has an oracle case (a dataset with a ground
/// truth), [`truth_markdown`].
pub fn run_summary(run: &LoadedRun) -> String {
    let result = run.study_result();
    let mut out = String::new();
    let missing = run.missing();
    if !missing.is_empty() {
        // tables over part of the run (`merge --allow-partial`) say so first
        out.push_str(&format!(
            "**Partial results: {} of {} cases have no result** ({}); the tables below are over the others.\n\n",
            missing.len(),
            run.manifest.cases.len(),
            missing.join(", ")
        ));
    }
    out.push_str(&summary_markdown(&result.fits, &result.errors));
    if let Some(truth) = truth_markdown(&run.cases) {
        out.push('\n');
        out.push_str(&truth);
    }
    out
}

/// Mean of `(q1 + q2)/2` RMSE over held-out rows of `protocol` selected by `keep`, and the rows
/// counted (failed predictions are left out).
fn held_mean(
    errors: &[&TrialError],
    protocol: Protocol,
    keep: &dyn Fn(&TrialError) -> bool,
) -> (f64, usize) {
    let v: Vec<f64> = errors
        .iter()
        .filter(|e| e.protocol == protocol && e.held_out && keep(e))
        .map(|e| e.mean_deg())
        .filter(|v| v.is_finite())
        .collect();
    let n = v.len();
    (
        if n > 0 {
            v.iter().sum::<f64>() / n as f64
        } else {
            f64::NAN
        },
        n,
    )
}

/// Pearson correlation of a learned schedule with the truth's, over every (window, feature)
/// entry of their **scaled weights**: the learned windows are resampled by phase onto the
/// truth's windows ([`resample_windows`], an overlap-weighted mean), and every weight is
/// multiplied by `scale_i`, the mean total of feature i over the truth's predictions, so that
/// `w_si · scale_i` is (about) feature i's contribution to the cost in window s in both
/// schedules. A global factor of either schedule — which does not change its optimal
/// trajectories — does not change the correlation. NaN when a schedule is constant or the shapes
/// do not match.
pub fn profile_correlation(learned: &[Vec<f64>], truth: &[Vec<f64>], scale: &[f64]) -> f64 {
    let resampled = resample_windows(learned, truth.len());
    let flat = |rows: &[Vec<f64>]| -> Option<Vec<f64>> {
        let mut out = Vec::new();
        for row in rows {
            if row.len() != scale.len() {
                return None;
            }
            out.extend(row.iter().zip(scale).map(|(w, c)| w * c));
        }
        Some(out)
    };
    let (Some(a), Some(b)) = (flat(&resampled), flat(truth)) else {
        return f64::NAN;
    };
    if a.len() != b.len() || a.is_empty() {
        return f64::NAN;
    }
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(&b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma).powi(2);
        sbb += (y - mb).powi(2);
    }
    if saa <= 0.0 || sbb <= 0.0 {
        return f64::NAN;
    }
    sab / (saa * sbb).sqrt()
}

/// One protocol's figures against the truth ([`truth_rows`]).
#[derive(Clone, Debug, PartialEq)]
pub struct TruthRow {
    /// The protocol (the first row is the oracle's own).
    pub protocol: Protocol,
    /// Mean held-out RMSE (deg, mean over the joints) over the held-out trials it predicted
    /// (NaN when it holds out none or every prediction failed).
    pub held_out_rmse: f64,
    /// The trials it holds out, predicted or not.
    pub held_out_trials: usize,
    /// Of those, the ones without a prediction (a failed solve or a failed fit).
    pub failed_trials: usize,
    /// Its fits that failed (no weights).
    pub failed_fits: usize,
    /// Its ratio to the oracle's RMSE on the trials both predicted.
    pub vs_oracle: f64,
    /// Its ratio to the baseline's on the trials both hold out and predicted (NaN without a
    /// baseline).
    pub vs_baseline: f64,
    /// Mean in-sample RMSE (trials fitted on; NaN for the oracle).
    pub in_sample_rmse: f64,
    /// Mean and lowest [`profile_correlation`] of the protocol's fits (NaN when none).
    pub correlation: (f64, f64),
    /// Mean OCP solves per fit.
    pub solves_per_fit: f64,
    /// OCP solves of all the protocol's fits (SIPI has one fit where the baseline has one per
    /// subject).
    pub solves_in_all: f64,
    /// Mean wall time per fit (s).
    pub time_per_fit_s: f64,
    /// Held-out RMSE per subject, in subject order: None where it holds out no trial of the
    /// subject, NaN where every such prediction failed.
    pub per_subject: Vec<(String, Option<f64>)>,
    /// Per subject, in subject order, the paired comparison with the baseline on the trials
    /// both hold out (empty for the oracle's and the baseline's rows and without a baseline).
    pub paired_vs_baseline: Vec<(String, PairedDifference)>,
}

/// A protocol against the baseline on the same trials: the mean over the `n` trials both hold
/// out of the per-trial difference of held-out RMSE, `d̄ = mean(e_p − e_b)` (deg, mean of the
/// joints; positive: the protocol is worse), and its standard error `s_d / √n` (`s_d` the
/// sample standard deviation of the differences; NaN for n < 2). Trials differ far more from
/// each other than the protocols do on one trial, so pairing takes that spread out of the
/// comparison; `d̄ / se` above 2 is a difference the trials resolve. The standard error treats
/// the trials as independent given the fits (trials of one fit share its weights): it
/// measures which trials were held out, not how much the fits themselves would vary.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairedDifference {
    /// `d̄` (deg; NaN when no trial is held out by both).
    pub mean: f64,
    /// Its standard error (deg).
    pub standard_error: f64,
    /// Trials held out by both with a finite RMSE in both.
    pub n: usize,
}

impl PairedDifference {
    /// The paired difference of `pairs` `(e_p, e_b)`.
    pub fn of(pairs: &[(f64, f64)]) -> Self {
        let n = pairs.len();
        if n == 0 {
            return Self {
                mean: f64::NAN,
                standard_error: f64::NAN,
                n,
            };
        }
        let d: Vec<f64> = pairs.iter().map(|(a, b)| a - b).collect();
        let mean = d.iter().sum::<f64>() / n as f64;
        let standard_error = if n < 2 {
            f64::NAN
        } else {
            let var = d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
            (var / n as f64).sqrt()
        };
        Self {
            mean,
            standard_error,
            n,
        }
    }

    /// Above the baseline: `d̄ > 0`.
    pub fn above(&self) -> bool {
        self.mean > 0.0
    }

    /// Above the baseline by more than two standard errors.
    pub fn resolved_above(&self) -> bool {
        self.mean > 2.0 * self.standard_error
    }
}

/// "Against the truth" as numbers: for a run with an oracle case, the oracle's row then, per
/// protocol, the held-out RMSE, its ratio to the oracle's RMSE on the same trials and to the
/// baseline's (trials held out by both), the in-sample RMSE (trials fitted on), the mean (and
/// lowest) correlation of its fits' profiles with the truth ([`profile_correlation`], the
/// scale `c_i` from the oracle's predictions), OCP solves and time per fit, the held-out
/// RMSE per subject, and per subject the [`PairedDifference`] against the baseline on the
/// trials both hold out. None without an oracle case.
pub fn truth_rows(cases: &[CaseResult]) -> Option<Vec<TruthRow>> {
    let oracle = cases
        .iter()
        .find(|c| c.outcome.case.protocol == Protocol::Oracle)?;
    let truth = oracle.outcome.schedule.as_ref()?;
    let scale: Vec<f64> = if oracle.feature_totals.len() == truth.n_features() {
        oracle.feature_totals.clone()
    } else {
        vec![1.0; truth.n_features()]
    };
    let errors: Vec<&TrialError> = cases.iter().flat_map(|c| &c.errors).collect();
    let key = |e: &TrialError| (e.subject.clone(), e.posture.clone(), e.trial);
    let held_by = |p: Protocol| -> std::collections::BTreeSet<(String, String, u32)> {
        errors
            .iter()
            .filter(|e| e.protocol == p && e.held_out)
            .map(|e| key(e))
            .collect()
    };
    let mut protocols: Vec<Protocol> = cases.iter().map(|c| c.outcome.case.protocol).collect();
    protocols.sort_by_key(|p| (*p != Protocol::Oracle, *p));
    protocols.dedup();
    let mut subjects: Vec<String> = errors.iter().map(|e| e.subject.clone()).collect();
    subjects.sort();
    subjects.dedup();
    // the trials a protocol holds out and predicted (a failed prediction or fit has none)
    let predicted_by = |p: Protocol| -> std::collections::BTreeSet<(String, String, u32)> {
        errors
            .iter()
            .filter(|e| e.protocol == p && e.held_out && e.mean_deg().is_finite())
            .map(|e| key(e))
            .collect()
    };
    let oracle_predicted = predicted_by(Protocol::Oracle);
    let baseline_predicted = predicted_by(Protocol::Baseline);
    // the baseline's held-out RMSE by trial, for the paired comparisons
    let baseline_by_trial: std::collections::BTreeMap<(String, String, u32), f64> = errors
        .iter()
        .filter(|e| e.protocol == Protocol::Baseline && e.held_out && e.mean_deg().is_finite())
        .map(|e| (key(e), e.mean_deg()))
        .collect();
    // the ratio of `p`'s mean to `other`'s over the trials both predicted (NaN when none)
    let ratio_on = |p: Protocol, other: Protocol, both: &std::collections::BTreeSet<_>| {
        if both.is_empty() {
            return f64::NAN;
        }
        let (a, _) = held_mean(&errors, p, &|e| both.contains(&key(e)));
        let (b, _) = held_mean(&errors, other, &|e| both.contains(&key(e)));
        a / b
    };
    let rows = protocols
        .iter()
        .map(|&p| {
            let held = held_by(p);
            let predicted = predicted_by(p);
            let (rmse, _) = held_mean(&errors, p, &|_| true);
            let vs_oracle = ratio_on(
                p,
                Protocol::Oracle,
                &predicted.intersection(&oracle_predicted).cloned().collect(),
            );
            let vs_baseline = ratio_on(
                p,
                Protocol::Baseline,
                &predicted
                    .intersection(&baseline_predicted)
                    .cloned()
                    .collect(),
            );
            let (in_sample, _) = mean(
                errors
                    .iter()
                    .filter(|e| e.protocol == p && !e.held_out)
                    .map(|e| e.mean_deg())
                    .filter(|v| v.is_finite()),
            );
            let fits: Vec<&CaseResult> = cases
                .iter()
                .filter(|c| c.outcome.case.protocol == p)
                .collect();
            let corr: Vec<f64> = fits
                .iter()
                .filter_map(|c| c.outcome.schedule.as_ref())
                .map(|s| profile_correlation(&s.windows, &truth.windows, &scale))
                .filter(|v| v.is_finite())
                .collect();
            let correlation = if corr.is_empty() {
                (f64::NAN, f64::NAN)
            } else {
                (
                    corr.iter().sum::<f64>() / corr.len() as f64,
                    corr.iter().copied().fold(f64::INFINITY, f64::min),
                )
            };
            let (solves, _) = mean(fits.iter().map(|c| c.outcome.ocp_solves as f64));
            let solves_in_all = fits.iter().map(|c| c.outcome.ocp_solves as f64).sum();
            let (time, _) = mean(fits.iter().map(|c| c.outcome.time_s));
            TruthRow {
                protocol: p,
                held_out_rmse: rmse,
                held_out_trials: held.len(),
                failed_trials: held.len() - predicted.len(),
                failed_fits: fits.iter().filter(|c| c.outcome.schedule.is_none()).count(),
                vs_oracle,
                vs_baseline,
                in_sample_rmse: if p == Protocol::Oracle {
                    f64::NAN
                } else {
                    in_sample
                },
                correlation,
                solves_per_fit: solves,
                solves_in_all,
                time_per_fit_s: time,
                per_subject: subjects
                    .iter()
                    .map(|s| {
                        let held = errors
                            .iter()
                            .filter(|e| e.protocol == p && e.held_out && &e.subject == s)
                            .count();
                        let mean = held_mean(&errors, p, &|e| &e.subject == s).0;
                        (s.clone(), if held == 0 { None } else { Some(mean) })
                    })
                    .collect(),
                paired_vs_baseline: if p == Protocol::Oracle
                    || p == Protocol::Baseline
                    || baseline_by_trial.is_empty()
                {
                    Vec::new()
                } else {
                    subjects
                        .iter()
                        .map(|s| {
                            let pairs: Vec<(f64, f64)> = errors
                                .iter()
                                .filter(|e| e.protocol == p && e.held_out && &e.subject == s)
                                .filter(|e| e.mean_deg().is_finite())
                                .filter_map(|e| {
                                    baseline_by_trial.get(&key(e)).map(|&b| (e.mean_deg(), b))
                                })
                                .collect();
                            (s.clone(), PairedDifference::of(&pairs))
                        })
                        .collect()
                },
            }
        })
        .collect();
    Some(rows)
}

/// "Against the truth" ([`truth_rows`]) as Markdown: the table of protocols against the oracle
/// and the baseline, then the held-out RMSE per subject (a `*` marks a time-varying protocol
/// above the baseline for that subject), then (with a baseline) each protocol's
/// [`PairedDifference`] against it per subject (`*`: above by more than two standard errors).
/// None without an oracle case.
pub fn truth_markdown(cases: &[CaseResult]) -> Option<String> {
    let Some(rows) = truth_rows(cases) else {
        // an oracle case without weights (its calibration or its truth failed): say so
        let oracle = cases
            .iter()
            .find(|c| c.outcome.case.protocol == Protocol::Oracle)?;
        return Some(format!(
            "## Against the truth\n\nThe oracle case has no result ({}): nothing to compare with the truth.\n",
            oracle.outcome.error.as_deref().unwrap_or("no weights")
        ));
    };
    let cell = |v: f64| {
        if v.is_finite() {
            format!("{v:.2}")
        } else {
            String::new()
        }
    };
    // a protocol without held-out trials has "—", one whose every prediction failed NaN
    let held_cell = |r: &TruthRow, v: f64| {
        if r.held_out_trials == 0 {
            NO_TRIALS.to_string()
        } else {
            format!("{v:.2}")
        }
    };
    let mut out = String::from(
        "## Against the truth\n\nThe oracle predicts every trial with the dataset's true profile (truth/profile.json) under the run's DOC. RMSE: mean over the joints (deg) over held-out trials; \"/ oracle\": ratio to the oracle's RMSE on the same trials; \"/ baseline\": ratio to the baseline's on the trials both hold out (each ratio over the trials both sides predicted). Profile correlation: Pearson over (window, feature) entries of the scaled weights w_si·c_i (c_i: feature i's mean total over the oracle's predictions), the learned profile resampled by phase onto the truth's windows; mean (lowest) over the protocol's fits.\n\n| protocol | held-out RMSE | / oracle | / baseline | in-sample RMSE | profile correlation | OCP solves per fit | time per fit (s) |\n|---|---|---|---|---|---|---|---|\n",
    );
    for r in &rows {
        if r.protocol == Protocol::Oracle {
            out.push_str(&format!(
                "| oracle | {} | 1.00 | {} | | 1.00 | 0 | |\n",
                held_cell(r, r.held_out_rmse),
                cell(
                    1.0 / rows
                        .iter()
                        .find(|b| b.protocol == Protocol::Baseline)
                        .map_or(f64::NAN, |b| b.vs_oracle)
                )
            ));
            continue;
        }
        let corr = if r.correlation.0.is_finite() {
            format!("{:.2} ({:.2})", r.correlation.0, r.correlation.1)
        } else {
            String::from("–")
        };
        out.push_str(&format!(
            "| {} | {} | {} | {} | {:.2} | {corr} | {:.0} | {:.1} |\n",
            r.protocol.name(),
            held_cell(r, r.held_out_rmse),
            held_cell(r, r.vs_oracle),
            cell(r.vs_baseline),
            r.in_sample_rmse,
            r.solves_per_fit,
            r.time_per_fit_s
        ));
    }
    let failures: Vec<String> = rows
        .iter()
        .filter(|r| r.failed_trials > 0 || r.failed_fits > 0)
        .map(|r| {
            format!(
                "{}: {} of {} held-out trials without a prediction{}",
                r.protocol.name(),
                r.failed_trials,
                r.held_out_trials,
                if r.failed_fits > 0 {
                    format!(", {} failed fit(s)", r.failed_fits)
                } else {
                    String::new()
                }
            )
        })
        .collect();
    if !failures.is_empty() {
        out.push_str(&format!(
            "\nFailures ({}): the RMSE is over the trials predicted, each ratio over the trials both sides predicted, the profile correlation over the fits with weights.\n",
            failures.join("; ")
        ));
    }
    let oracle = cases
        .iter()
        .find(|c| c.outcome.case.protocol == Protocol::Oracle);
    let truth_features = oracle
        .and_then(|c| c.outcome.schedule.as_ref())
        .map_or(0, |s| s.n_features());
    if oracle.is_some_and(|c| c.feature_totals.len() != truth_features) {
        out.push_str("\nThe oracle's predictions gave no feature totals: the profile correlation is over the weights unscaled.\n");
    }
    let protocols: Vec<&TruthRow> = rows
        .iter()
        .filter(|r| r.protocol != Protocol::Oracle)
        .collect();
    out.push_str(
        "\n### Held-out RMSE per subject (deg; `*`: above the baseline, each over its own held-out trials)\n\n| subject | oracle |",
    );
    for p in &protocols {
        out.push_str(&format!(" {} |", p.protocol.name()));
    }
    out.push_str(&format!("\n|---|---|{}\n", "---|".repeat(protocols.len())));
    let baseline = rows.iter().find(|r| r.protocol == Protocol::Baseline);
    let subject_cell = |v: Option<f64>| v.map_or(NO_TRIALS.to_string(), |v| format!("{v:.2}"));
    for (i, (s, o)) in rows[0].per_subject.iter().enumerate() {
        out.push_str(&format!("| {s} | {} |", subject_cell(*o)));
        let b = baseline.and_then(|b| b.per_subject[i].1);
        for p in &protocols {
            let v = p.per_subject[i].1;
            let above = matches!((v, b), (Some(v), Some(b)) if b.is_finite() && v > b);
            let mark = if p.protocol != Protocol::Baseline && above {
                "*"
            } else {
                ""
            };
            out.push_str(&format!(" {}{mark} |", subject_cell(v)));
        }
        out.push('\n');
    }
    let paired: Vec<&TruthRow> = protocols
        .iter()
        .copied()
        .filter(|r| !r.paired_vs_baseline.is_empty())
        .collect();
    if !paired.is_empty() {
        out.push_str("\n### Against the baseline per subject, on the same trials\n\nMean over the trials both hold out of the protocol's held-out RMSE minus the baseline's (deg; negative: better than the baseline) ± its standard error, and the number of those trials; `*`: above the baseline by more than two standard errors.\n\n| subject |");
        for p in &paired {
            out.push_str(&format!(" {} |", p.protocol.name()));
        }
        out.push_str(&format!("\n|---|{}\n", "---|".repeat(paired.len())));
        for (i, (s, _)) in paired[0].paired_vs_baseline.iter().enumerate() {
            out.push_str(&format!("| {s} |"));
            for p in &paired {
                let d = p.paired_vs_baseline[i].1;
                if d.n == 0 {
                    out.push_str(" |");
                } else {
                    let mark = if d.resolved_above() { "*" } else { "" };
                    let se = if d.standard_error.is_finite() {
                        format!(" ± {:.2}", d.standard_error)
                    } else {
                        String::new()
                    };
                    out.push_str(&format!(" {:+.2}{se} ({}){mark} |", d.mean, d.n));
                }
            }
            out.push('\n');
        }
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cost::WeightSchedule;
    use crate::study::{FitCase, FitOutcome};

    #[test]
    fn profile_correlation_resamples_scales_and_ignores_a_global_factor() {
        let truth = vec![vec![1.0, 10.0], vec![3.0, 20.0]];
        let scale = [2.0, 0.1];
        // the same profile on 4 windows, times 7: correlation 1
        let fine: Vec<Vec<f64>> = [0, 0, 1, 1]
            .iter()
            .map(|&s| truth[s].iter().map(|w| 7.0 * w).collect())
            .collect();
        assert!((profile_correlation(&fine, &truth, &scale) - 1.0).abs() < 1e-12);
        // scaled truth is (2, 1), (6, 2): a reversed profile correlates negatively
        let reversed = vec![vec![3.0, 20.0], vec![1.0, 10.0]];
        let r = profile_correlation(&reversed, &truth, &scale);
        let (a, b) = ([6.0, 2.0, 2.0, 1.0], [2.0, 1.0, 6.0, 2.0]);
        let mean = |v: &[f64]| v.iter().sum::<f64>() / 4.0;
        let (ma, mb) = (mean(&a), mean(&b));
        let cov: f64 = a.iter().zip(&b).map(|(x, y)| (x - ma) * (y - mb)).sum();
        let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
        let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
        assert!((r - cov / (va * vb).sqrt()).abs() < 1e-12, "{r}");
        // a constant profile has no correlation
        assert!(profile_correlation(&[vec![1.0, 1.0 / 0.05]], &truth, &scale).is_nan());
    }

    fn case(protocol: Protocol, id: &str, rows: &[(&str, u32, bool, f64)]) -> CaseResult {
        let truth = WeightSchedule {
            features: vec!["a".into(), "b".into()],
            windows: vec![vec![1.0, 2.0], vec![2.0, 1.0]],
        };
        CaseResult {
            outcome: FitOutcome {
                case: FitCase {
                    protocol,
                    id: id.into(),
                    training: vec![],
                    covered: vec![],
                },
                schedule: Some(truth.clone()),
                initial_schedule: None,
                error: None,
                history: vec![],
                ocp_solves: 10,
                time_s: 1.0,
                arm_scales: Default::default(),
            },
            errors: rows
                .iter()
                .map(|&(subject, trial, held_out, rmse)| TrialError {
                    protocol,
                    fit: id.into(),
                    subject: subject.into(),
                    posture: "P1".into(),
                    trial,
                    held_out,
                    rmse_q1_deg: rmse,
                    rmse_q2_deg: rmse,
                    rmse_joints_deg: Vec::new(),
                })
                .collect(),
            predictions: vec![],
            window_shares: vec![],
            feature_totals: if protocol == Protocol::Oracle {
                vec![1.0, 1.0]
            } else {
                vec![]
            },
        }
    }

    #[test]
    fn truth_section_has_an_oracle_row_ratios_and_per_subject_marks() {
        assert!(truth_markdown(&[case(Protocol::Sdpi, "sdpi/S1", &[])]).is_none());
        let cases = [
            case(
                Protocol::Oracle,
                "oracle",
                &[
                    ("S1", 1, true, 1.0),
                    ("S1", 2, true, 2.0),
                    ("S2", 1, true, 1.0),
                ],
            ),
            case(
                Protocol::Sdpi,
                "sdpi/S1",
                &[
                    ("S1", 1, false, 0.5),
                    ("S1", 2, true, 3.0),
                    ("S2", 1, true, 1.0),
                ],
            ),
            case(
                Protocol::Baseline,
                "baseline/S1",
                &[
                    ("S1", 1, false, 0.5),
                    ("S1", 2, true, 2.5),
                    ("S2", 1, true, 2.0),
                ],
            ),
        ];
        let md = truth_markdown(&cases).unwrap();
        // sdpi holds out S1/2 and S2/1: 2.0 against the oracle's 1.5 on them, against the
        // baseline's 2.25; in sample 0.5; the truth's own profile correlates 1
        assert!(
            md.contains("| sdpi | 2.00 | 1.33 | 0.89 | 0.50 | 1.00 (1.00) | 10 | 1.0 |"),
            "{md}"
        );
        assert!(md.contains("| oracle | 1.33 | 1.00 | 0.67 |"), "{md}");
        // per subject: S1 sdpi 3.00 above the baseline's 2.50, S2 below
        assert!(md.contains("| S1 | 1.50 | 3.00* | 2.50 |"), "{md}");
        assert!(md.contains("| S2 | 1.00 | 1.00 | 2.00 |"), "{md}");
        // paired on the trials both hold out: S1/2 (3.0 against 2.5), S2/1 (1.0 against 2.0),
        // one trial each: no standard error
        let rows = truth_rows(&cases).unwrap();
        let sdpi = rows.iter().find(|r| r.protocol == Protocol::Sdpi).unwrap();
        assert_eq!(sdpi.paired_vs_baseline[0].0, "S1");
        assert_eq!(sdpi.paired_vs_baseline[0].1.mean, 0.5);
        assert_eq!(sdpi.paired_vs_baseline[0].1.n, 1);
        assert!(sdpi.paired_vs_baseline[0].1.standard_error.is_nan());
        assert_eq!(sdpi.paired_vs_baseline[1].1.mean, -1.0);
        assert!(rows[0].paired_vs_baseline.is_empty());
        assert!(md.contains("| S1 | +0.50 (1) |"), "{md}");
        assert!(md.contains("| S2 | -1.00 (1) |"), "{md}");
    }

    #[test]
    fn truth_ratios_are_over_the_trials_both_sides_predicted() {
        let cases = [
            case(
                Protocol::Oracle,
                "oracle",
                &[("S1", 1, true, 1.0), ("S1", 2, true, 4.0)],
            ),
            // SDPI's prediction of S1/2 failed
            case(
                Protocol::Sdpi,
                "sdpi/S1",
                &[("S1", 1, true, 2.0), ("S1", 2, true, f64::NAN)],
            ),
            // SIPI predicted both, the baseline only S1/1
            case(
                Protocol::Sipi,
                "sipi",
                &[("S1", 1, true, 2.0), ("S1", 2, true, 3.0)],
            ),
            case(
                Protocol::Baseline,
                "baseline/S1",
                &[("S1", 1, true, 1.0), ("S1", 2, true, f64::NAN)],
            ),
        ];
        let rows = truth_rows(&cases).unwrap();
        let row = |p: Protocol| rows.iter().find(|r| r.protocol == p).unwrap();
        // SDPI against the oracle on S1/1 only: 2.0 / 1.0 (not 2.0 / 2.5 over both trials)
        assert_eq!(row(Protocol::Sdpi).vs_oracle, 2.0);
        assert_eq!(row(Protocol::Sdpi).held_out_trials, 2);
        assert_eq!(row(Protocol::Sdpi).failed_trials, 1);
        // SIPI against the baseline on S1/1 only: 2.0 / 1.0 (not 2.5 / 1.0)
        assert_eq!(row(Protocol::Sipi).vs_baseline, 2.0);
        assert_eq!(row(Protocol::Sipi).vs_oracle, 2.5 / 2.5);
        let md = truth_markdown(&cases).unwrap();
        assert!(
            md.contains("Failures (sdpi: 1 of 2 held-out trials without a prediction; baseline: 1 of 2 held-out trials without a prediction)"),
            "{md}"
        );
    }

    #[test]
    fn a_protocol_without_held_out_trials_shows_a_dash_and_a_failed_oracle_is_said() {
        let cases = [
            case(Protocol::Oracle, "oracle", &[("S1", 1, true, 1.0)]),
            // SDPD trained on the only trial: nothing held out
            case(Protocol::Sdpd, "sdpd/S1/P1", &[("S1", 1, false, 0.5)]),
        ];
        let md = truth_markdown(&cases).unwrap();
        assert!(md.contains("| sdpd | — | — |  | 0.50 |"), "{md}");
        assert!(md.contains("| S1 | 1.00 | — |"), "{md}");
        assert!(!md.contains("NaN"), "{md}");
        let mut failed = case(Protocol::Oracle, "oracle", &[]);
        failed.outcome.schedule = None;
        failed.outcome.error = Some("calibration: no end posture".into());
        let md = truth_markdown(&[failed, cases[1].clone()]).unwrap();
        assert!(
            md.contains("The oracle case has no result (calibration: no end posture)"),
            "{md}"
        );
    }

    #[test]
    fn the_comparison_keeps_the_subjects_with_both_fits() {
        let cases = [
            case(Protocol::Sdpi, "sdpi/S1", &[]),
            case(Protocol::Sdpi, "sdpi/S2", &[]),
            case(Protocol::Baseline, "baseline/S2", &[]),
            case(Protocol::Baseline, "baseline/S3", &[]),
            case(Protocol::Sipi, "sipi", &[]),
        ];
        let (sdpi, baseline, left_out) = same_subjects(&cases);
        let ids = |v: &[&CaseResult]| -> Vec<String> {
            v.iter().map(|c| c.outcome.case.id.clone()).collect()
        };
        assert_eq!(ids(&sdpi), ["sdpi/S2"]);
        assert_eq!(ids(&baseline), ["baseline/S2"]);
        assert_eq!(left_out, ["S1 (no baseline)", "S3 (no sdpi)"]);
    }

    #[test]
    fn a_paired_difference_has_the_mean_and_standard_error_of_the_differences() {
        // differences 0.5, 0.3, 0.4, 0.6: mean 0.45, sample sd sqrt(0.05/3), se sd/2
        let d = PairedDifference::of(&[(1.5, 1.0), (1.3, 1.0), (2.4, 2.0), (1.6, 1.0)]);
        assert_eq!(d.n, 4);
        assert!((d.mean - 0.45).abs() < 1e-12);
        assert!((d.standard_error - (0.05f64 / 3.0).sqrt() / 2.0).abs() < 1e-12);
        assert!(d.above());
        // 0.45 > 2 · 0.065
        assert!(d.resolved_above());
        // differences 0.5, -0.1, 0.2, 0.6: mean 0.3, se sqrt(0.30/3)/2 = 0.158: not resolved
        let noisy = PairedDifference::of(&[(1.5, 1.0), (0.9, 1.0), (2.2, 2.0), (1.6, 1.0)]);
        assert!((noisy.standard_error - 0.1f64.sqrt() / 2.0).abs() < 1e-12);
        assert!(noisy.above() && !noisy.resolved_above());
        let close = PairedDifference::of(&[(1.5, 1.0), (0.5, 1.0), (1.1, 1.0)]);
        assert!(close.above() && !close.resolved_above());
        let none = PairedDifference::of(&[]);
        assert!(none.mean.is_nan() && none.n == 0 && !none.above());
    }

    #[test]
    fn calibration_section_lists_each_subjects_factors_over_fits() {
        let mut a = case(Protocol::Sdpd, "sdpd/S1/P1", &[]).outcome;
        let mut b = case(Protocol::Sdpd, "sdpd/S1/P2", &[]).outcome;
        let c = case(Protocol::Sdpi, "sdpi/S2", &[]).outcome;
        assert_eq!(calibration_markdown(&[a.clone(), c.clone()]), "");
        a.arm_scales.insert("S1".into(), 1.02);
        b.arm_scales.insert("S1".into(), 1.04);
        b.arm_scales.insert("S2".into(), 0.97);
        let md = calibration_markdown(&[a, b, c]);
        assert!(md.contains("| S1 | 2 | 1.0300 | 1.0200 | 1.0400 |"), "{md}");
        assert!(md.contains("| S2 | 1 | 0.9700 | 0.9700 | 0.9700 |"), "{md}");
    }
}
