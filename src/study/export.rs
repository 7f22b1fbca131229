//! Long-format CSV exports of a run, for pandas or R, beside the JSON files:
//!
//! - `weights.csv`: `protocol,fit,window,feature,weight,share` — one row per fitted schedule,
//!   window `s` (0-based) and feature: the raw weight `W_si` (it multiplies the dt-summed raw
//!   feature) and the feature's share of the cost in that window, `W_si Φ_si / Σ_j W_sj Φ_sj`,
//!   averaged over the fit's converged predictions (empty when there are none);
//! - `predictions.csv`: `protocol,fit,subject,posture,trial,held_out,knot,t_s,q1,q2,
//!   recorded_q1,recorded_q2` — one row per knot of every converged prediction, the time
//!   `t = knot · dt` from movement onset (s) and the predicted and recorded joint angles (rad).
//!   (Runs store the predicted angles only; velocities and torques are not kept.)

use super::results::LoadedRun;
use super::{CaseResult, Protocol, TrialPrediction};
use std::collections::BTreeMap;
use std::fmt::Write;
use std::path::{Path, PathBuf};

/// The file names of the exports.
pub const EXPORT_FILES: [&str; 2] = ["weights.csv", "predictions.csv"];

/// `weights.csv` of `run` (see the module documentation).
pub fn weights_csv(run: &LoadedRun) -> String {
    let mut out = String::from("protocol,fit,window,feature,weight,share\n");
    for c in &run.cases {
        let Some(schedule) = &c.outcome.schedule else {
            continue;
        };
        for (s, row) in schedule.windows.iter().enumerate() {
            for (i, w) in row.iter().enumerate() {
                let feature = schedule.features.get(i).map_or("", String::as_str);
                let share = c
                    .window_shares
                    .get(s)
                    .and_then(|r| r.get(i))
                    .map_or(String::new(), |v| format!("{v:e}"));
                let _ = writeln!(
                    out,
                    "{},{},{s},{feature},{w:e},{share}",
                    c.outcome.case.protocol.name(),
                    c.outcome.case.id
                );
            }
        }
    }
    out
}

/// The rows of `predictions` of one fit (`protocol`, `fit`), with the recorded angles and knot
/// spacing of each trial from `recorded` (by `subject/posture/trial`) and the held-out flag
/// from `held_out` (same key); appended to `out` in the format of `predictions.csv`.
pub fn push_prediction_rows(
    out: &mut String,
    protocol: Protocol,
    fit: &str,
    predictions: &[TrialPrediction],
    recorded: &BTreeMap<String, (f64, &[Vec<f64>])>,
    held_out: &BTreeMap<String, bool>,
) {
    for p in predictions {
        let id = format!("{}/{}/{}", p.subject, p.posture, p.trial);
        let (dt, q_rec) = recorded.get(&id).copied().unwrap_or((f64::NAN, &[]));
        let held = held_out.get(&id).copied().unwrap_or(true);
        for (k, q) in p.q.iter().enumerate() {
            let (r1, r2) = q_rec.get(k).map_or((String::new(), String::new()), |r| {
                let at = |j: usize| r.get(j).map_or(String::new(), |x| format!("{x:e}"));
                (at(0), at(1))
            });
            let (q1, q2) = (
                q.first().copied().unwrap_or(f64::NAN),
                q.get(1).copied().unwrap_or(f64::NAN),
            );
            let _ = writeln!(
                out,
                "{},{fit},{},{},{},{held},{k},{:.6},{:e},{:e},{r1},{r2}",
                protocol.name(),
                p.subject,
                p.posture,
                p.trial,
                k as f64 * dt,
                q1,
                q2
            );
        }
    }
}

/// The header of `predictions.csv`.
pub const PREDICTIONS_HEADER: &str =
    "protocol,fit,subject,posture,trial,held_out,knot,t_s,q1,q2,recorded_q1,recorded_q2\n";

/// The rows of every case's converged predictions, each fit's held-out flags from its error
/// rows and the recorded angles from `recorded` (by `subject/posture/trial`), appended to
/// `out` in the format of `predictions.csv` (no header).
pub fn push_case_predictions(
    out: &mut String,
    cases: &[CaseResult],
    recorded: &BTreeMap<String, (f64, &[Vec<f64>])>,
) {
    for c in cases {
        let held: BTreeMap<String, bool> = c
            .errors
            .iter()
            .map(|e| {
                (
                    format!("{}/{}/{}", e.subject, e.posture, e.trial),
                    e.held_out,
                )
            })
            .collect();
        push_prediction_rows(
            out,
            c.outcome.case.protocol,
            &c.outcome.case.id,
            &c.predictions,
            recorded,
            &held,
        );
    }
}

/// `predictions.csv` of `run` (see the module documentation).
pub fn predictions_csv(run: &LoadedRun) -> String {
    let recorded: BTreeMap<String, (f64, &[Vec<f64>])> = run
        .recordings
        .trials
        .iter()
        .map(|t| (t.id.clone(), (t.dt, t.q.as_slice())))
        .collect();
    let mut out = String::from(PREDICTIONS_HEADER);
    push_case_predictions(&mut out, &run.cases, &recorded);
    out
}

/// Writes `weights.csv` and `predictions.csv` of `run` into `out`, atomically; returns the
/// paths written.
pub fn write_exports(
    out: &Path,
    run: &LoadedRun,
) -> Result<Vec<PathBuf>, crate::error::ResultsError> {
    let mut written = Vec::new();
    for (name, text) in [
        (EXPORT_FILES[0], weights_csv(run)),
        (EXPORT_FILES[1], predictions_csv(run)),
    ] {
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
