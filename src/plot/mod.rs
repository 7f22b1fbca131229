//! Figures of a study run, drawn with plotters into PNG and SVG (no system libraries: the
//! DejaVu Sans font is embedded and registered once as "sans-serif").
//!
//! Each `*_figure` function takes plain data (already reduced from the results) and writes
//! `<stem>.png` and `<stem>.svg`, returning both paths; the two files are drawn by the same
//! code on the two backends and written atomically (temporary file + rename).
//!
//! - [`profile_figure`]: learned weights over normalised time, one line per feature, and each
//!   feature's share of the cost over normalised time (stacked), one column per panel (e.g. per
//!   posture), as in the study's weight figures.
//! - [`box_figure`]: RMSE boxplots (box = quartiles, whiskers = 1.5 IQR, dots = outliers, red
//!   line = mean), one cluster per group (posture or subject), one box per series (protocol or
//!   baseline).
//! - [`joint_figure`]: recorded against predicted joint angles of one trial (q1 and q2, degrees,
//!   against time in seconds).
//! - [`merit_figure`]: the IRL merit against the number of OCP solves (log scale), one line per
//!   fit, coloured by algorithm.
//! - [`curve_figure`]: lines with markers on linear axes, one per series (e.g. the median target
//!   error of each intent-inference method against the observed fraction).

use std::path::{Path, PathBuf};

mod axis;
mod boxplot;
mod canvas;
mod curves;
mod joint;
mod legend;
mod merit;
mod profile;
mod quartiles;
mod style;

pub(crate) use canvas::ensure_font;

/// An error while drawing or writing a figure; names the file.
#[derive(Debug, thiserror::Error)]
#[error("{file}: {reason}")]
pub struct PlotError {
    /// The figure file.
    pub file: String,
    /// What went wrong.
    pub reason: String,
}

/// One column of a [`profile_figure`]: per-window weights and shares of a fit (or an average of
/// fits). `weights[s][i]` and `shares[s][i]` are window `s`, feature `i`; windows split the
/// normalised time [0, 1] equally.
#[derive(Clone, Debug, PartialEq)]
pub struct ProfilePanel {
    /// Panel title (e.g. `P1`).
    pub title: String,
    /// Weights, dimensionless (scaled by the caller, e.g. to a maximum of 1).
    pub weights: Vec<Vec<f64>>,
    /// Shares of the cost per window; each row sums to 1 (or is all zero).
    pub shares: Vec<Vec<f64>>,
}

/// One series of a [`box_figure`]: `values[g]` are the samples of group `g`.
#[derive(Clone, Debug, PartialEq)]
pub struct BoxSeries {
    /// Series name (e.g. `sdpd`, `baseline`).
    pub name: String,
    /// Samples per group (non-finite samples are left out).
    pub values: Vec<Vec<f64>>,
}

/// One predicted trajectory of a [`joint_figure`].
#[derive(Clone, Debug, PartialEq)]
pub struct JointTrace {
    /// Legend name (e.g. `recorded`, `sdpd`).
    pub name: String,
    /// Time step (s).
    pub dt: f64,
    /// Joint angles (degrees) per knot.
    pub q_deg: Vec<[f64; 2]>,
}

/// One fit's history in a [`merit_figure`].
#[derive(Clone, Debug, PartialEq)]
pub struct MeritCurve {
    /// Algorithm name (curves of one algorithm share a colour).
    pub algorithm: String,
    /// `(OCP solves so far, merit)` per outer iteration.
    pub points: Vec<(f64, f64)>,
}

/// One series of a [`curve_figure`].
#[derive(Clone, Debug, PartialEq)]
pub struct CurveSeries {
    /// Legend name (e.g. a method).
    pub name: String,
    /// `(x, y)` points in drawing order; non-finite points are left out.
    pub points: Vec<(f64, f64)>,
}

/// Writes the profile figure `<stem>.png|svg`: two rows (weights, shares) × one column per panel.
///
/// Top row: each feature's weight (dimensionless, one y axis shared by all panels) as a step
/// over the windows of normalised time [0, 1]. Bottom row: each feature's share of the cost
/// (dimensionless, 0..1) stacked per window. One colour per feature (in `features` order) in
/// all panels, one shared legend at the right. Non-finite values are left out; zero panels
/// give a figure saying so. Returns `[png, svg]`.
pub fn profile_figure(
    stem: &Path,
    title: &str,
    features: &[String],
    panels: &[ProfilePanel],
) -> Result<Vec<PathBuf>, PlotError> {
    canvas::render(
        stem,
        &profile::Profile {
            title,
            features,
            panels,
        },
    )
}

/// Writes the boxplot figure `<stem>.png|svg`: clusters by `groups`, a box per series.
///
/// The y axis (labelled `y_label`, e.g. `RMSE (deg)`) starts at 0. Each box spans the
/// quartiles, with a black median line and a red mean line; whiskers reach the furthest
/// samples within 1.5 IQR of the box, and samples beyond are drawn as rings. Boxes are
/// coloured by series (legend at the right); a group without samples for a series leaves its
/// slot empty. Returns `[png, svg]`.
pub fn box_figure(
    stem: &Path,
    title: &str,
    y_label: &str,
    groups: &[String],
    series: &[BoxSeries],
) -> Result<Vec<PathBuf>, PlotError> {
    canvas::render(
        stem,
        &boxplot::Boxes {
            title,
            y_label,
            groups,
            series,
        },
    )
}

/// Writes the joint-trajectory figure `<stem>.png|svg`: q1 and q2 panels; the first trace is
/// drawn as the recording (thick black), the others as predictions.
///
/// Each panel shows a joint angle (degrees) against time (s, knot index × `dt`), with a
/// shared legend at the right. Non-finite angles break the line; traces with an unusable
/// `dt` are left out of the panels. Returns `[png, svg]`.
pub fn joint_figure(
    stem: &Path,
    title: &str,
    traces: &[JointTrace],
) -> Result<Vec<PathBuf>, PlotError> {
    canvas::render(stem, &joint::Joints { title, traces })
}

/// Writes the merit figure `<stem>.png|svg`: merit (log) against OCP solves.
///
/// The IRL merit (dimensionless, log y axis over decades) against the cumulative number of
/// OCP solves (linear x axis from 0): one line with markers per curve, coloured by algorithm,
/// and a legend with one entry per algorithm. Non-positive or non-finite merits are skipped.
/// Returns `[png, svg]`.
pub fn merit_figure(
    stem: &Path,
    title: &str,
    curves: &[MeritCurve],
) -> Result<Vec<PathBuf>, PlotError> {
    canvas::render(stem, &merit::Merits { title, curves })
}

/// Writes the curve figure `<stem>.png|svg`: one line with markers per series, coloured in
/// series order, legend at the right.
///
/// Linear axes labelled `x_label` and `y_label` (with their units); the y axis starts at 0 (or
/// below, for negative values). Non-finite points are skipped; no finite point gives a figure
/// saying so. Returns `[png, svg]`.
pub fn curve_figure(
    stem: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[CurveSeries],
) -> Result<Vec<PathBuf>, PlotError> {
    canvas::render(
        stem,
        &curves::Curves {
            title,
            x_label,
            y_label,
            series,
        },
    )
}
