//! Time-varying cost weights: one non-negative weight vector per time window.

use crate::error::CostError;
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// `N_w × N_Φ` non-negative weights. A trajectory of `T` running knots is cut into `N_w` equal
/// windows by phase: knot `k` (0 ≤ k < T) belongs to window `⌊k·N_w/T⌋`, so demonstrations of
/// different durations share the windows of one schedule by normalised time. Weights multiply
/// the raw dt-summed features (`Φ_i = Σ_k dt·φ_i(k)`, in the units of [`super::Feature::unit`]·s).
///
/// Serialised as `{"features": ["hand_velocity", …], "windows": [[…], …]}`; `features` (the
/// column names) may be omitted where the column order is given elsewhere (a problem file's
/// `[[features]]` tables).
///
/// Deserialisation checks the schedule on its own (see [`WeightSchedule::check_shape`]): at least
/// one window, every row of the same length ≥ 1, every weight finite and ≥ 0, and `features`, when
/// given, one name per column. A schedule read from a file is therefore never malformed; whether
/// it fits a particular feature set is checked by [`WeightSchedule::validate`]. (The fields are
/// public, so a schedule built in code is only checked when it is validated.)
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RawWeightSchedule")]
pub struct WeightSchedule {
    /// Column names: the typetag names of the features, in order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub features: Vec<String>,
    /// One row per window, one column per feature.
    pub windows: Vec<Vec<f64>>,
}

/// The serialised form of [`WeightSchedule`], before its checks.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawWeightSchedule {
    #[serde(default)]
    features: Vec<String>,
    windows: Vec<Vec<f64>>,
}

impl TryFrom<RawWeightSchedule> for WeightSchedule {
    type Error = CostError;

    fn try_from(raw: RawWeightSchedule) -> Result<Self, CostError> {
        let schedule = WeightSchedule {
            features: raw.features,
            windows: raw.windows,
        };
        schedule.check_shape()?;
        Ok(schedule)
    }
}

fn parse_error(file: &str, message: impl Into<String>) -> CostError {
    CostError::Parse {
        file: file.into(),
        message: message.into(),
    }
}

impl WeightSchedule {
    /// The same weights `w` in each of `n_windows` windows.
    pub fn constant(features: Vec<String>, w: &[f64], n_windows: usize) -> Self {
        Self {
            features,
            windows: vec![w.to_vec(); n_windows],
        }
    }

    /// Reads the JSON form `{"features": ["hand_velocity", …], "windows": [[…], …]}`
    /// (`features` optional); `file` labels errors, which name the offending field.
    pub fn from_json_str(text: &str, file: &str) -> Result<Self, CostError> {
        serde_json::from_str(text).map_err(|e| parse_error(file, e.to_string()))
    }

    /// Reads TOML: either a `[weights]` table (as in a problem file; other top-level keys are
    /// ignored) or top-level `features`/`windows` keys (a file of its own):
    /// ```toml
    /// [weights]
    /// features = ["hand_velocity", "torque"]
    /// windows = [[1.0, 0.1], [10.0, 0.1]]
    /// ```
    /// `file` labels errors, which name the offending field.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, CostError> {
        #[derive(Deserialize)]
        struct InWeightsTable {
            weights: WeightSchedule,
        }
        let doc: toml::Table =
            toml::from_str(text).map_err(|e| parse_error(file, e.to_string().trim_end()))?;
        let parsed = if doc.contains_key("weights") {
            if doc.contains_key("windows") {
                return Err(parse_error(
                    file,
                    "both a [weights] table and top-level 'windows': give the schedule once",
                ));
            }
            // parsed again from the text (not from `doc`) so that errors carry line numbers
            toml::from_str::<InWeightsTable>(text).map(|d| d.weights)
        } else {
            toml::from_str::<WeightSchedule>(text)
        };
        parsed.map_err(|e| parse_error(file, e.to_string().trim_end()))
    }

    /// Reads a schedule file, JSON or TOML by its extension (`.json`, `.toml`, any case); errors
    /// name the file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, CostError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let extension = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        let parse: fn(&str, &str) -> Result<Self, CostError> = match extension.as_deref() {
            Some("json") => Self::from_json_str,
            Some("toml") => Self::from_toml_str,
            _ => {
                return Err(parse_error(
                    &file,
                    "unknown weight-schedule format: expected a .json or .toml file",
                ))
            }
        };
        let text = std::fs::read_to_string(path)
            .map_err(|e| parse_error(&file, format!("cannot read: {e}")))?;
        parse(&text, &file)
    }

    /// The schedule on `n_windows` windows by phase ([`resample_windows`]): exact when refining
    /// to a multiple of N_w, an overlap-weighted mean when coarsening.
    pub fn resampled(&self, n_windows: usize) -> Self {
        WeightSchedule {
            features: self.features.clone(),
            windows: resample_windows(&self.windows, n_windows),
        }
    }

    /// Number of windows N_w.
    pub fn n_windows(&self) -> usize {
        self.windows.len()
    }

    /// Number of features N_Φ (the length of the first row).
    pub fn n_features(&self) -> usize {
        self.windows
            .first()
            .map_or(self.features.len(), |w| w.len())
    }

    /// Window of running knot `k` in a horizon of `horizon` running knots: `⌊k·N_w/T⌋`.
    /// An empty horizon (`horizon == 0`, no running knot) gives window 0.
    pub fn window_of(&self, k: usize, horizon: usize) -> usize {
        window_of(k, horizon, self.n_windows())
    }

    /// Weight of feature `i` at running knot `k` of `horizon`.
    ///
    /// # Panics
    /// If `i ≥ N_Φ`, or if the schedule has no window.
    pub fn weight(&self, k: usize, horizon: usize, i: usize) -> f64 {
        self.windows[self.window_of(k, horizon)][i]
    }

    /// Checks the schedule on its own, as deserialisation does: at least one window, every row
    /// of the same length ≥ 1, every weight finite and ≥ 0, and `features`, when not empty, one
    /// name per column. Errors name the field (`windows[1][3]`).
    pub fn check_shape(&self) -> Result<(), CostError> {
        let Some(first) = self.windows.first() else {
            return schedule_error("windows", "at least one window is needed".into());
        };
        let n = first.len();
        if n == 0 {
            return schedule_error(
                "windows[0]",
                "at least one weight (one column per feature) is needed".into(),
            );
        }
        for (s, row) in self.windows.iter().enumerate() {
            if row.len() != n {
                return schedule_error(
                    &format!("windows[{s}]"),
                    format!(
                        "has {} weights, expected {n} (the length of windows[0])",
                        row.len()
                    ),
                );
            }
            for (i, &w) in row.iter().enumerate() {
                if !(w.is_finite() && w >= 0.0) {
                    return schedule_error(
                        &format!("windows[{s}][{i}]"),
                        format!("{w} is not a finite non-negative weight"),
                    );
                }
            }
        }
        if !self.features.is_empty() && self.features.len() != n {
            return schedule_error(
                "features",
                format!(
                    "{} column names for {n} weights per window",
                    self.features.len()
                ),
            );
        }
        Ok(())
    }

    /// Checks the schedule on its own ([`WeightSchedule::check_shape`]) and against the feature
    /// names `names` (in column order; empty: not known): one column per name, and the column
    /// names, when given, equal to `names`.
    pub fn validate(&self, names: &[String]) -> Result<(), CostError> {
        self.check_shape()?;
        if names.is_empty() {
            return Ok(());
        }
        if !self.features.is_empty() && self.features != names {
            return schedule_error(
                "features",
                format!(
                    "columns {:?} do not match the features {:?}",
                    self.features, names
                ),
            );
        }
        let n = names.len();
        for (s, row) in self.windows.iter().enumerate() {
            if row.len() != n {
                return schedule_error(
                    &format!("windows[{s}]"),
                    format!("has {} weights, expected {n} (one per feature)", row.len()),
                );
            }
        }
        Ok(())
    }

    /// The weights as an `N_w × N_Φ` matrix.
    ///
    /// # Panics
    /// If the rows have different lengths (never for a deserialised or validated schedule).
    pub fn matrix(&self) -> DMatrix<f64> {
        DMatrix::from_fn(self.n_windows(), self.n_features(), |s, i| {
            self.windows[s][i]
        })
    }

    /// `W ∘ Φ`, checking the shape of `Φ`.
    fn weighted(&self, totals: &DMatrix<f64>) -> DMatrix<f64> {
        let shape = (self.n_windows(), self.n_features());
        assert!(
            totals.shape() == shape,
            "feature totals of shape {:?} for a weight schedule of shape {shape:?} (windows × features)",
            totals.shape()
        );
        self.matrix().component_mul(totals)
    }

    /// Total cost `Σ_s w_sᵀ Φ_s` of per-window feature totals `Φ` (N_w × N_Φ).
    ///
    /// # Panics
    /// If `totals` is not `N_w × N_Φ`, or if the rows have different lengths.
    pub fn cost(&self, totals: &DMatrix<f64>) -> f64 {
        self.weighted(totals).sum()
    }

    /// Each feature's share of the cost per window: `W_si Φ_si / Σ_j W_sj Φ_sj` (rows sum to 1;
    /// a window without cost gives a zero row).
    ///
    /// # Panics
    /// If `totals` is not `N_w × N_Φ`, or if the rows have different lengths.
    pub fn window_shares(&self, totals: &DMatrix<f64>) -> DMatrix<f64> {
        let mut weighted = self.weighted(totals);
        for mut row in weighted.row_iter_mut() {
            let sum: f64 = row.sum();
            if sum > 0.0 {
                row /= sum;
            }
        }
        weighted
    }

    /// Each feature's share of the total cost, `Σ_s W_si Φ_si / Σ_s w_sᵀ Φ_s` (all zero when
    /// the cost is zero).
    ///
    /// # Panics
    /// If `totals` is not `N_w × N_Φ`, or if the rows have different lengths.
    pub fn shares(&self, totals: &DMatrix<f64>) -> Vec<f64> {
        let weighted = self.weighted(totals);
        let total = weighted.sum();
        (0..weighted.ncols())
            .map(|i| {
                if total > 0.0 {
                    weighted.column(i).sum() / total
                } else {
                    0.0
                }
            })
            .collect()
    }
}

/// Resamples per-window rows (`from.len()` windows of equal phase length) onto `n_windows`
/// windows: window `t` of the result covers the phase `[t/N, (t+1)/N)` and takes the
/// overlap-weighted mean of the rows whose phases it meets, `r_t = N Σ_s |I_t ∩ J_s| w_s` with
/// `J_s = [s/M, (s+1)/M)`. Refining (`N` a multiple of `M`) repeats each row exactly, so the
/// schedule's weight at every knot of every horizon is unchanged; coarsening averages. An empty
/// `from` gives an empty result; `n_windows == 0` gives no rows.
pub fn resample_windows(from: &[Vec<f64>], n_windows: usize) -> Vec<Vec<f64>> {
    let m = from.len();
    if m == 0 {
        return Vec::new();
    }
    let width = from[0].len();
    (0..n_windows)
        .map(|t| {
            let (a, b) = (
                t as f64 / n_windows as f64,
                (t + 1) as f64 / n_windows as f64,
            );
            let mut row = vec![0.0; width];
            for (s, w) in from.iter().enumerate() {
                let (c, d) = (s as f64 / m as f64, (s + 1) as f64 / m as f64);
                let overlap = (b.min(d) - a.max(c)).max(0.0) * n_windows as f64;
                if overlap > 0.0 {
                    for (r, v) in row.iter_mut().zip(w) {
                        *r += overlap * v;
                    }
                }
            }
            row
        })
        .collect()
}

fn schedule_error(field: &str, reason: String) -> Result<(), CostError> {
    Err(CostError::Schedule {
        field: field.into(),
        reason,
    })
}

/// Window of running knot `k` among `horizon` knots cut into `n_windows`: `⌊k·N_w/T⌋`, and 0 for
/// an empty horizon (`horizon == 0`).
pub fn window_of(k: usize, horizon: usize, n_windows: usize) -> usize {
    if horizon == 0 {
        return 0;
    }
    debug_assert!(k < horizon, "knot {k} outside a horizon of {horizon}");
    (k * n_windows) / horizon
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resampling_refines_exactly_and_coarsens_by_overlap() {
        let rows = vec![vec![1.0, 10.0], vec![3.0, 30.0]];
        let fine = resample_windows(&rows, 4);
        assert_eq!(
            fine,
            vec![
                rows[0].clone(),
                rows[0].clone(),
                rows[1].clone(),
                rows[1].clone()
            ]
        );
        let s = WeightSchedule {
            features: vec![],
            windows: fine.clone(),
        };
        for k in 0..37 {
            assert_eq!(
                s.weight(k, 37, 1),
                if k * 2 / 37 == 0 { 10.0 } else { 30.0 }
            );
        }
        assert_eq!(resample_windows(&fine, 2), rows);
        assert_eq!(resample_windows(&rows, 1), vec![vec![2.0, 20.0]]);
        // 3 → 2 windows: [0, 1/2) meets the first window fully and half of the second
        let three = vec![vec![3.0], vec![6.0], vec![9.0]];
        let two = resample_windows(&three, 2);
        assert!((two[0][0] - (3.0 * 2.0 / 3.0 + 6.0 / 3.0)).abs() < 1e-12);
        assert!((two[1][0] - (6.0 / 3.0 + 9.0 * 2.0 / 3.0)).abs() < 1e-12);
    }

    #[test]
    fn windows_cut_the_horizon_by_phase() {
        let s = WeightSchedule::constant(vec![], &[1.0], 4);
        let w: Vec<usize> = (0..10).map(|k| s.window_of(k, 10)).collect();
        assert_eq!(w, [0, 0, 0, 1, 1, 2, 2, 2, 3, 3]);
        // every window is non-empty when N_w ≤ T
        for t in 1..40 {
            for nw in 1..=t {
                let mut seen = vec![false; nw];
                for k in 0..t {
                    seen[window_of(k, t, nw)] = true;
                }
                assert!(seen.iter().all(|&x| x), "T={t} N_w={nw}");
            }
        }
    }

    #[test]
    fn validation_names_the_field() {
        let s = WeightSchedule {
            features: vec![],
            windows: vec![vec![1.0, 2.0], vec![1.0, -1.0]],
        };
        let e = s.validate(&[]).unwrap_err().to_string();
        assert!(e.contains("windows[1][1]"), "{e}");
        let s = WeightSchedule {
            features: vec![],
            windows: vec![vec![1.0, 2.0], vec![1.0]],
        };
        assert!(s
            .validate(&[])
            .unwrap_err()
            .to_string()
            .contains("windows[1]"));
    }

    #[test]
    fn shares_sum_to_one() {
        let s = WeightSchedule {
            features: vec![],
            windows: vec![vec![1.0, 2.0], vec![0.5, 0.0]],
        };
        let totals = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 2.0, 3.0]);
        assert!((s.cost(&totals) - 4.0).abs() < 1e-15);
        let shares = s.shares(&totals);
        assert!((shares[0] - 0.5).abs() < 1e-15 && (shares[1] - 0.5).abs() < 1e-15);
        let ws = s.window_shares(&totals);
        assert!((ws[(0, 1)] - 2.0 / 3.0).abs() < 1e-15 && (ws[(1, 0)] - 1.0).abs() < 1e-15);
    }
}
