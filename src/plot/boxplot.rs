//! The boxplot figure: one cluster per group, one box per series inside it (box = quartiles,
//! black line = median, red line = mean, whiskers = furthest samples within 1.5 IQR, rings =
//! outliers).

use plotters::coord::Shift;
use plotters::prelude::*;

use super::axis;
use super::canvas::{self, DrawResult, Figure};
use super::legend::{self, Entry, Swatch};
use super::quartiles::{box_stats, BoxStats};
use super::style;
use super::BoxSeries;

/// Fraction of a group's slot filled by its boxes.
const CLUSTER: f64 = 0.8;
/// Fraction of a series' sub-slot filled by its box.
const BOX: f64 = 0.72;

/// The data of a boxplot figure.
pub(super) struct Boxes<'a> {
    pub title: &'a str,
    pub y_label: &'a str,
    pub groups: &'a [String],
    pub series: &'a [BoxSeries],
}

impl Boxes<'_> {
    /// Number of groups: named ones plus any extra sample lists in the data.
    fn n_groups(&self) -> usize {
        let in_data = self
            .series
            .iter()
            .map(|s| s.values.len())
            .max()
            .unwrap_or(0);
        in_data.max(self.groups.len())
    }

    fn group_name(&self, g: usize) -> String {
        self.groups
            .get(g)
            .cloned()
            .unwrap_or_else(|| format!("group {}", g + 1))
    }
}

impl Figure for Boxes<'_> {
    fn size(&self) -> (u32, u32) {
        let slots = (self.n_groups() * (self.series.len().max(1) * 48 + 60)) as u32;
        ((420 + slots).clamp(1200, 3200), 820)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let body = canvas::titled(root, self.title)?;
        let n_groups = self.n_groups();
        if n_groups == 0 || self.series.is_empty() {
            return canvas::note(&body, "no data to draw");
        }
        let mut entries = self
            .series
            .iter()
            .enumerate()
            .map(|(k, s)| Entry::new(&s.name, Swatch::Patch(style::colour(k))))
            .collect::<Vec<_>>();
        entries.push(Entry::new("median", Swatch::Line(BLACK, 3)));
        entries.push(Entry::new("mean", Swatch::Line(style::MEAN_RED, 3)));
        entries.push(Entry::new("outlier", Swatch::Ring(RGBColor(90, 90, 90))));
        let legend_w = legend::width(&body, None, &entries);
        let (plot, legend_area) = body.split_horizontally(body.dim_in_pixel().0 - legend_w);
        legend::draw(&legend_area, None, &entries)?;

        let samples = self
            .series
            .iter()
            .flat_map(|s| s.values.iter().flatten().copied());
        let y = match axis::span(samples) {
            Some((lo, hi)) => axis::padded_top((lo.min(0.0), hi.max(0.0)), 0.08),
            None => 0.0..1.0,
        };
        let centres = (0..n_groups).map(|g| g as f64 + 0.5).collect::<Vec<_>>();
        let mut chart = ChartBuilder::on(&plot)
            .margin_top(44)
            .margin_left(10)
            .margin_right(24)
            .x_label_area_size(54)
            .y_label_area_size(96)
            .build_cartesian_2d(
                axis::Ticked {
                    range: 0.0..n_groups as f64,
                    major: centres,
                    minor: vec![],
                },
                y.clone(),
            )?;
        let group_label = |v: &f64| self.group_name(v.floor().max(0.0) as usize);
        chart
            .configure_mesh()
            .disable_x_mesh()
            .label_style(style::text(style::TICK))
            .x_label_style(style::text(style::AXIS_DESC))
            .axis_desc_style(style::text(style::AXIS_DESC))
            .x_label_formatter(&group_label)
            .y_desc(self.y_label)
            .y_labels(8)
            .y_label_formatter(&axis::tick)
            .max_light_lines(2)
            .draw()?;
        // Separators between groups.
        chart.draw_series((1..n_groups).map(|g| {
            PathElement::new(
                vec![(g as f64, y.start), (g as f64, y.end)],
                style::LIGHT_GREY.stroke_width(1),
            )
        }))?;

        let n_series = self.series.len() as f64;
        let slot = CLUSTER / n_series;
        for (k, series) in self.series.iter().enumerate() {
            for (g, values) in series.values.iter().enumerate() {
                let Some(stats) = box_stats(values) else {
                    continue;
                };
                let centre = g as f64 + (1.0 - CLUSTER) / 2.0 + slot * (k as f64 + 0.5);
                draw_box(
                    &mut chart,
                    &stats,
                    centre,
                    slot * BOX / 2.0,
                    style::colour(k),
                )?;
            }
        }
        Ok(())
    }
}

/// Draws one box centred at `x` with half-width `half` (data units).
fn draw_box<DB: DrawingBackend, X, Y>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<X, Y>>,
    s: &BoxStats,
    x: f64,
    half: f64,
    colour: RGBColor,
) -> DrawResult
where
    DB::ErrorType: 'static,
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    let line = |points: Vec<(f64, f64)>, c: RGBColor, width: u32| {
        PathElement::new(points, ShapeStyle::from(&c).stroke_width(width))
    };
    let cap = half * 0.5;
    chart.draw_series([
        line(vec![(x, s.q1), (x, s.whisker_lo)], BLACK, 2),
        line(vec![(x, s.q3), (x, s.whisker_hi)], BLACK, 2),
        line(
            vec![(x - cap, s.whisker_lo), (x + cap, s.whisker_lo)],
            BLACK,
            2,
        ),
        line(
            vec![(x - cap, s.whisker_hi), (x + cap, s.whisker_hi)],
            BLACK,
            2,
        ),
    ])?;
    chart.draw_series([
        Rectangle::new(
            [(x - half, s.q1), (x + half, s.q3)],
            colour.mix(style::FILL_ALPHA).filled(),
        ),
        Rectangle::new(
            [(x - half, s.q1), (x + half, s.q3)],
            ShapeStyle::from(&BLACK).stroke_width(2),
        ),
    ])?;
    chart.draw_series([
        line(vec![(x - half, s.median), (x + half, s.median)], BLACK, 4),
        line(
            vec![(x - half, s.mean), (x + half, s.mean)],
            style::MEAN_RED,
            3,
        ),
    ])?;
    chart.draw_series(
        s.outliers
            .iter()
            .map(|&v| Circle::new((x, v), 5, ShapeStyle::from(&colour).stroke_width(2))),
    )?;
    Ok(())
}
