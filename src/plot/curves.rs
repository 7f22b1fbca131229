//! The curve figure: lines with markers on linear axes, one colour per series (e.g. the median
//! target error of each intent-inference method against the observed fraction).

use plotters::coord::Shift;
use plotters::prelude::*;

use super::axis;
use super::canvas::{self, DrawResult, Figure};
use super::legend::{self, Entry, Swatch};
use super::style;
use super::CurveSeries;

/// The data of a curve figure.
pub(super) struct Curves<'a> {
    pub title: &'a str,
    pub x_label: &'a str,
    pub y_label: &'a str,
    pub series: &'a [CurveSeries],
}

/// The drawable points of a series.
fn points(s: &CurveSeries) -> Vec<(f64, f64)> {
    s.points
        .iter()
        .copied()
        .filter(|&(x, y)| axis::usable(x) && axis::usable(y))
        .collect()
}

impl Figure for Curves<'_> {
    fn size(&self) -> (u32, u32) {
        (1500, 860)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let body = canvas::titled(root, self.title)?;
        let entries = self
            .series
            .iter()
            .enumerate()
            .map(|(i, s)| Entry::new(&s.name, Swatch::LineMarker(style::colour(i))))
            .collect::<Vec<_>>();
        let xs = axis::span(
            self.series
                .iter()
                .flat_map(|s| points(s).into_iter().map(|p| p.0)),
        );
        let ys = axis::span(
            self.series
                .iter()
                .flat_map(|s| points(s).into_iter().map(|p| p.1)),
        );
        let (Some(xs), Some(ys)) = (xs, ys) else {
            return canvas::note(&body, "no finite values to draw");
        };
        let legend_w = legend::width(&body, None, &entries);
        let (plot, legend_area) = body.split_horizontally(body.dim_in_pixel().0 - legend_w);
        legend::draw(&legend_area, None, &entries)?;
        let mut chart = ChartBuilder::on(&plot)
            .margin_top(44)
            .margin_left(10)
            .margin_right(30)
            .x_label_area_size(76)
            .y_label_area_size(100)
            .build_cartesian_2d(
                axis::padded(xs, 0.05),
                axis::padded_top((ys.0.min(0.0), ys.1.max(0.0)), 0.05),
            )?;
        chart
            .configure_mesh()
            .label_style(style::text(style::TICK))
            .axis_desc_style(style::text(style::AXIS_DESC))
            .x_desc(self.x_label)
            .y_desc(self.y_label)
            .x_labels(9)
            .y_labels(9)
            .x_label_formatter(&axis::tick)
            .y_label_formatter(&axis::tick)
            .max_light_lines(2)
            .draw()?;
        for (i, s) in self.series.iter().enumerate() {
            let colour = style::colour(i);
            let pts = points(s);
            chart.draw_series(LineSeries::new(
                pts.iter().copied(),
                ShapeStyle::from(&colour.mix(0.85)).stroke_width(3),
            ))?;
            chart.draw_series(pts.iter().map(|&p| Circle::new(p, 6, colour.filled())))?;
        }
        Ok(())
    }
}
