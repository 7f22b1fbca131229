//! Result files of a protocol run: `rmse.csv` (one row per trial), `weights.json` (every fitted
//! schedule with the cases it covers), and a Markdown summary with the study's tables.

use super::{FitOutcome, Protocol, StudyResult, TrialError};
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
            let (avg, _) = mean(sel.iter().map(|e| 0.5 * (e.rmse_q1_deg + e.rmse_q2_deg)));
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
                .map(|e| 0.5 * (e.rmse_q1_deg + e.rmse_q2_deg))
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

/// Writes the tables of a run into `out`, each atomically: `rmse.csv`, `weights.json`,
/// `history.json` (per fit: protocol, id, history, OCP solves, time), `summary.md`, and, when
/// the run has both SDPI (MO-IRL) and the baseline — which learn from the same demonstrations —
/// `compare.md` and `curves.csv` ([`compare_report`], wall time = summed fit times). Returns
/// the paths written.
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
        ("summary.md", summary_markdown(&result.fits, &result.errors)),
    ];
    let of = |p: Protocol| {
        let cases: Vec<_> = run
            .cases
            .iter()
            .filter(|c| c.outcome.case.protocol == p)
            .collect();
        let result = StudyResult::from_cases(cases.iter().copied());
        let time: f64 = result.fits.iter().map(|f| f.time_s).sum();
        (result, time)
    };
    let (sdpi, baseline) = (of(Protocol::Sdpi), of(Protocol::Baseline));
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
        files.push((
            "compare.md",
            format!(
                "# SDPI against the bilevel baseline (same demonstrations, solver {})\n\nWall time: fit times summed over fits.\n\n{table}",
                run.manifest.solver
            ),
        ));
        files.push(("curves.csv", curves));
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
