//! The intent inference results a report shows: `intent.csv` (one row per trial × observed
//! fraction × method, written by `moirl infer`) and `completions.csv` (the predicted joint
//! angles from each cut).

use super::{ReportError, Table, ANGLE_UNIT};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// The file of predicted completions in an inference folder: `subject,posture,trial,fraction,
/// method,observed,knot,t_s,q1…qn` (rad, one row per predicted knot from the cut on;
/// `observed` is the number of recorded samples the estimate saw, `knot` counts from the
/// movement's onset).
pub const COMPLETIONS_FILE: &str = "completions.csv";

/// One estimate of `intent.csv`.
#[derive(Clone, Debug, Serialize)]
pub struct IntentRow {
    /// `subject/posture/trial`.
    pub trial: String,
    /// Observed fraction of the duration.
    pub fraction: f64,
    /// Method name.
    pub method: String,
    /// Estimated target (m).
    pub target_est: Option<f64>,
    /// True target (m).
    pub target_true: Option<f64>,
    /// Estimated end time (s from onset).
    pub end_time_est_s: Option<f64>,
    /// True end time (s).
    pub end_time_true_s: Option<f64>,
    /// RMSE of the completion against the rest of the recording (deg).
    pub remainder_rmse_deg: Option<f64>,
    /// `ok` or why not.
    pub status: String,
}

/// One predicted completion: joint angles from knot `start` on.
#[derive(Clone, Debug, Serialize)]
pub struct Completion {
    /// `subject/posture/trial`.
    pub trial: String,
    /// Method name.
    pub method: String,
    /// Observed fraction.
    pub fraction: f64,
    /// Recorded samples the estimate saw.
    pub observed: usize,
    /// First knot of `q`.
    pub start: usize,
    /// Joint angles per knot from `start`, flattened, in [`ANGLE_UNIT`].
    pub q: Vec<i64>,
}

/// An intent inference for the page.
#[derive(Clone, Debug, Serialize)]
pub struct IntentResults {
    /// The folder it was read from.
    pub source: String,
    /// Methods in file order.
    pub methods: Vec<String>,
    /// Observed fractions, ascending.
    pub fractions: Vec<f64>,
    /// Every row of `intent.csv`.
    pub rows: Vec<IntentRow>,
    /// Every completion of `completions.csv` (none when the file is absent: an inference
    /// written before it existed).
    pub completions: Vec<Completion>,
    /// Median target error (cm) per method × fraction.
    pub table: Table,
}

fn field<'a>(
    rec: &'a csv::StringRecord,
    headers: &csv::StringRecord,
    name: &str,
) -> Option<&'a str> {
    headers
        .iter()
        .position(|h| h == name)
        .and_then(|i| rec.get(i))
}

fn opt_num(s: Option<&str>) -> Option<f64> {
    s.and_then(|s| s.trim().parse::<f64>().ok())
        .filter(|v| v.is_finite())
}

/// Reads the inference in `dir` (`intent.csv`, and `completions.csv` when present); None when
/// `dir` has no `intent.csv`. A malformed file is an error naming it, its line and field.
pub fn read_intent(dir: &Path) -> Result<Option<IntentResults>, ReportError> {
    let file = dir.join("intent.csv");
    if !file.is_file() {
        return Ok(None);
    }
    let label = file.display().to_string();
    let mut reader =
        csv::Reader::from_path(&file).map_err(|e| ReportError::new(&label, e.to_string()))?;
    let headers = reader
        .headers()
        .map_err(|e| ReportError::new(&label, e.to_string()))?
        .clone();
    for need in [
        "subject", "posture", "trial", "fraction", "method", "status",
    ] {
        if !headers.iter().any(|h| h == need) {
            return Err(ReportError::new(&label, format!("no column '{need}'")));
        }
    }
    let mut rows = Vec::new();
    for (n, rec) in reader.records().enumerate() {
        let line = n + 2;
        let rec = rec.map_err(|e| ReportError::new(&label, format!("line {line}: {e}")))?;
        let get = |name: &str| field(&rec, &headers, name).unwrap_or("");
        let fraction: f64 = get("fraction").trim().parse().map_err(|_| {
            ReportError::new(
                &label,
                format!(
                    "line {line}: fraction '{}' is not a number",
                    get("fraction")
                ),
            )
        })?;
        rows.push(IntentRow {
            trial: format!("{}/{}/{}", get("subject"), get("posture"), get("trial")),
            fraction,
            method: get("method").to_string(),
            target_est: opt_num(field(&rec, &headers, "target_est")),
            target_true: opt_num(field(&rec, &headers, "target_true")),
            end_time_est_s: opt_num(field(&rec, &headers, "end_time_est_s")),
            end_time_true_s: opt_num(field(&rec, &headers, "end_time_true_s")),
            remainder_rmse_deg: opt_num(field(&rec, &headers, "remainder_rmse_deg")),
            status: get("status").to_string(),
        });
    }
    let mut methods: Vec<String> = Vec::new();
    for r in &rows {
        if !methods.contains(&r.method) {
            methods.push(r.method.clone());
        }
    }
    let mut fractions: Vec<f64> = rows.iter().map(|r| r.fraction).collect();
    fractions.sort_by(f64::total_cmp);
    fractions.dedup();
    let completions = read_completions(&dir.join(COMPLETIONS_FILE))?;
    // the median of the finite values, None when there are none
    let median = |v: Vec<f64>| -> Option<f64> {
        Some(crate::data::signal::finite_median(&v)).filter(|m| !m.is_nan())
    };
    let table = Table {
        id: "intent".into(),
        title: "Intent inference: median target error (cm) per method and observed fraction".into(),
        columns: std::iter::once("method".to_string())
            .chain(fractions.iter().map(|f| format!("{f}")))
            .collect(),
        digits: std::iter::once(None)
            .chain(fractions.iter().map(|_| Some(2)))
            .collect(),
        rows: methods
            .iter()
            .map(|m| {
                std::iter::once(serde_json::json!(m))
                    .chain(fractions.iter().map(|&f| {
                        let errs = rows
                            .iter()
                            .filter(|r| &r.method == m && r.fraction == f)
                            .filter_map(|r| Some(100.0 * (r.target_est? - r.target_true?).abs()))
                            .collect();
                        median(errs).map_or(serde_json::Value::Null, |v| serde_json::json!(v))
                    }))
                    .collect()
            })
            .collect(),
        note: format!("From {}; the true targets serve only to score.", label),
    };
    Ok(Some(IntentResults {
        source: dir.display().to_string(),
        methods,
        fractions,
        rows,
        completions,
        table,
    }))
}

/// Reads `completions.csv` (none when absent).
fn read_completions(file: &Path) -> Result<Vec<Completion>, ReportError> {
    if !file.is_file() {
        return Ok(Vec::new());
    }
    let label = file.display().to_string();
    let mut reader =
        csv::Reader::from_path(file).map_err(|e| ReportError::new(&label, e.to_string()))?;
    let headers = reader
        .headers()
        .map_err(|e| ReportError::new(&label, e.to_string()))?
        .clone();
    let fixed = [
        "subject", "posture", "trial", "fraction", "method", "observed", "knot", "t_s",
    ];
    for (i, need) in fixed.iter().enumerate() {
        if headers.get(i) != Some(*need) {
            return Err(ReportError::new(
                &label,
                format!("column {} must be '{need}'", i + 1),
            ));
        }
    }
    let nq = headers.len() - fixed.len();
    if nq == 0 {
        return Err(ReportError::new(&label, "no joint columns q1…qn"));
    }
    let mut out: BTreeMap<(String, String, u64), Completion> = BTreeMap::new();
    let mut order = Vec::new();
    for (n, rec) in reader.records().enumerate() {
        let line = n + 2;
        let rec = rec.map_err(|e| ReportError::new(&label, format!("line {line}: {e}")))?;
        let bad =
            |what: &str| ReportError::new(&label, format!("line {line}: {what} is not a number"));
        let fraction: f64 = rec[3].trim().parse().map_err(|_| bad("fraction"))?;
        let observed: usize = rec[5].trim().parse().map_err(|_| bad("observed"))?;
        let knot: usize = rec[6].trim().parse().map_err(|_| bad("knot"))?;
        let trial = format!("{}/{}/{}", &rec[0], &rec[1], &rec[2]);
        let key = (trial.clone(), rec[4].to_string(), fraction.to_bits());
        let c = out.entry(key.clone()).or_insert_with(|| {
            order.push(key.clone());
            Completion {
                trial,
                method: rec[4].to_string(),
                fraction,
                observed,
                start: knot,
                q: Vec::new(),
            }
        });
        if knot != c.start + c.q.len() / nq {
            return Err(ReportError::new(
                &label,
                format!("line {line}: knot {knot} does not follow the completion's previous knot"),
            ));
        }
        for j in 0..nq {
            let v: f64 = rec[fixed.len() + j]
                .trim()
                .parse()
                .map_err(|_| bad(&format!("q{}", j + 1)))?;
            c.q.push((v / ANGLE_UNIT).round() as i64);
        }
    }
    Ok(order.into_iter().filter_map(|k| out.remove(&k)).collect())
}
