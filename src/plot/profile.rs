//! The profile figure: per panel, the learned weights over normalised time (a step per window)
//! above each feature's share of the cost (stacked bars per window).

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::axis;
use super::canvas::{self, DrawResult, Figure};
use super::legend::{self, Entry, Swatch};
use super::style;
use super::ProfilePanel;

/// Width of the strip left of the panels holding the row labels (pixels).
const ROW_LABEL_W: u32 = 46;

/// The data of a profile figure.
pub(super) struct Profile<'a> {
    pub title: &'a str,
    pub features: &'a [String],
    pub panels: &'a [ProfilePanel],
}

impl Profile<'_> {
    /// Number of features: named ones plus any extra columns in the data.
    fn n_features(&self) -> usize {
        let in_data = self
            .panels
            .iter()
            .flat_map(|p| p.weights.iter().chain(&p.shares))
            .map(Vec::len)
            .max()
            .unwrap_or(0);
        in_data.max(self.features.len())
    }

    fn name(&self, i: usize) -> String {
        self.features
            .get(i)
            .cloned()
            .unwrap_or_else(|| format!("feature {}", i + 1))
    }

    /// The shared weight axis over all panels.
    fn weight_range(&self) -> std::ops::Range<f64> {
        let values = self
            .panels
            .iter()
            .flat_map(|p| p.weights.iter().flatten().copied());
        match axis::span(values) {
            Some((lo, hi)) if lo < 0.0 => axis::padded((lo, hi.max(0.0)), 0.06),
            Some((_, hi)) => axis::padded_top((0.0, hi), 0.06),
            None => 0.0..1.0,
        }
    }

    /// The shared share axis: 0..1, or up to the largest stack if shares exceed 1.
    fn share_range(&self) -> std::ops::Range<f64> {
        let top = self
            .panels
            .iter()
            .flat_map(|p| {
                p.shares
                    .iter()
                    .map(|row| row.iter().copied().map(share).sum())
            })
            .fold(1.0, f64::max);
        if top > 1.0 + 1e-6 {
            0.0..top * 1.03
        } else {
            0.0..1.0
        }
    }
}

/// A share as drawn: unusable or negative shares count as zero.
fn share(v: f64) -> f64 {
    if axis::usable(v) {
        v.max(0.0)
    } else {
        0.0
    }
}

impl Figure for Profile<'_> {
    fn size(&self) -> (u32, u32) {
        let n = self.panels.len() as u32;
        ((460 + 300 * n).clamp(1200, 3400), 960)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let body = canvas::titled(root, self.title)?;
        if self.panels.is_empty() {
            return canvas::note(&body, "no panels to draw");
        }
        let entries = (0..self.n_features())
            .map(|i| Entry::new(self.name(i), Swatch::Patch(style::colour(i))))
            .collect::<Vec<_>>();
        let legend_w = legend::width(&body, Some("feature"), &entries);
        let (plots, legend_area) = body.split_horizontally(body.dim_in_pixel().0 - legend_w);
        legend::draw(&legend_area, Some("feature"), &entries)?;

        let (labels, grid) = plots.split_horizontally(ROW_LABEL_W);
        let rows = grid.split_evenly((2, self.panels.len()));
        let (top_row, bottom_row) = rows.split_at(self.panels.len());
        let weights = self.weight_range();
        let shares = self.share_range();
        for (j, panel) in self.panels.iter().enumerate() {
            draw_weights(&top_row[j], panel, weights.clone())?;
            draw_shares(&bottom_row[j], panel, shares.clone())?;
        }

        // Row labels, centred on the plotting area of each row.
        let (_, h) = labels.dim_in_pixel();
        let rotated = style::text(style::AXIS_DESC)
            .transform(FontTransform::Rotate270)
            .pos(Pos::new(HPos::Center, VPos::Center));
        for (text, y) in [
            ("weight (–)", h as f64 * 0.25 + 12.0),
            ("share of cost (–)", h as f64 * 0.75 - 28.0),
        ] {
            labels.draw(&Text::new(
                text,
                (ROW_LABEL_W as i32 / 2 + 2, y as i32),
                rotated.clone(),
            ))?;
        }
        Ok(())
    }
}

/// The normalised-time axis with ticks at 0, 0.5, 1 and light lines at the quarters.
fn time_axis() -> axis::Ticked {
    axis::Ticked {
        range: 0.0..1.0,
        major: vec![0.0, 0.5, 1.0],
        minor: vec![0.25, 0.75],
    }
}

fn time_label(v: &f64) -> String {
    format!("{v}")
}

/// Top row: the weights of each feature as a step over the windows.
fn draw_weights<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &ProfilePanel,
    y: std::ops::Range<f64>,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, style::text(style::CAPTION))
        .margin_top(6)
        .margin_right(18)
        .x_label_area_size(36)
        .y_label_area_size(62)
        .build_cartesian_2d(time_axis(), y)?;
    chart
        .configure_mesh()
        .label_style(style::text(style::TICK))
        .x_label_formatter(&time_label)
        .y_labels(6)
        .y_label_formatter(&axis::tick)
        .max_light_lines(2)
        .draw()?;
    let n_windows = panel.weights.len();
    let n_features = panel.weights.iter().map(Vec::len).max().unwrap_or(0);
    for i in 0..n_features {
        let steps = (0..n_windows).flat_map(|s| {
            let v = panel.weights[s].get(i).copied().unwrap_or(f64::NAN);
            let (a, b) = (
                s as f64 / n_windows as f64,
                (s + 1) as f64 / n_windows as f64,
            );
            [(a, v), (b, v)]
        });
        let colour = style::colour(i);
        for run in axis::runs(steps) {
            chart.draw_series(LineSeries::new(
                run,
                ShapeStyle::from(&colour).stroke_width(3),
            ))?;
        }
    }
    Ok(())
}

/// Bottom row: each feature's share of the cost, stacked per window.
fn draw_shares<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &ProfilePanel,
    y: std::ops::Range<f64>,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let mut chart = ChartBuilder::on(area)
        .margin_top(22)
        .margin_right(18)
        .x_label_area_size(70)
        .y_label_area_size(62)
        .build_cartesian_2d(time_axis(), y.clone())?;
    let n_windows = panel.shares.len();
    for (s, row) in panel.shares.iter().enumerate() {
        let (a, b) = (
            s as f64 / n_windows as f64,
            (s + 1) as f64 / n_windows as f64,
        );
        let mut bottom = 0.0;
        for (i, v) in row.iter().copied().map(share).enumerate() {
            if v > 0.0 {
                chart.draw_series(std::iter::once(Rectangle::new(
                    [(a, bottom), (b, bottom + v)],
                    style::colour(i).mix(style::FILL_ALPHA).filled(),
                )))?;
            }
            bottom += v;
        }
    }
    // Window boundaries.
    chart.draw_series((1..n_windows).map(|s| {
        let x = s as f64 / n_windows as f64;
        PathElement::new(vec![(x, y.start), (x, y.end)], WHITE.stroke_width(1))
    }))?;
    chart
        .configure_mesh()
        .label_style(style::text(style::TICK))
        .axis_desc_style(style::text(style::AXIS_DESC))
        .x_desc("normalised time (–)")
        .x_label_formatter(&time_label)
        .y_labels(6)
        .y_label_formatter(&axis::tick)
        .disable_mesh()
        .draw()?;
    Ok(())
}
