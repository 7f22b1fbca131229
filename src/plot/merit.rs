//! The merit figure: the IRL merit (log axis) against the number of OCP solves, one line with
//! markers per fit, coloured by algorithm.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::axis;
use super::canvas::{self, DrawResult, Figure};
use super::legend::{self, Entry, Swatch};
use super::style;
use super::MeritCurve;

/// The data of a merit figure.
pub(super) struct Merits<'a> {
    pub title: &'a str,
    pub curves: &'a [MeritCurve],
}

impl Merits<'_> {
    /// Algorithm names in order of first appearance (their index picks the colour).
    fn algorithms(&self) -> Vec<&str> {
        let mut names: Vec<&str> = vec![];
        for c in self.curves {
            if !names.contains(&c.algorithm.as_str()) {
                names.push(&c.algorithm);
            }
        }
        names
    }
}

/// The drawable points of a curve: finite solve counts and positive finite merits.
fn points(curve: &MeritCurve) -> impl Iterator<Item = (f64, f64)> + '_ {
    curve
        .points
        .iter()
        .copied()
        .filter(|&(x, y)| axis::usable(x) && axis::log_usable(y))
}

impl Figure for Merits<'_> {
    fn size(&self) -> (u32, u32) {
        (1500, 860)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let body = canvas::titled(root, self.title)?;
        let algorithms = self.algorithms();
        let entries = algorithms
            .iter()
            .enumerate()
            .map(|(a, name)| Entry::new(*name, Swatch::LineMarker(style::colour(a))))
            .collect::<Vec<_>>();
        let xs = axis::span(self.curves.iter().flat_map(|c| points(c).map(|p| p.0)));
        let ys = axis::span(self.curves.iter().flat_map(|c| points(c).map(|p| p.1)));
        let (Some(xs), Some(ys)) = (xs, ys) else {
            return canvas::note(&body, "no positive merits to draw");
        };
        let legend_w = legend::width(&body, None, &entries);
        let (plot, legend_area) = body.split_horizontally(body.dim_in_pixel().0 - legend_w);
        legend::draw(&legend_area, None, &entries)?;

        let x = axis::padded_top((xs.0.min(0.0), xs.1.max(0.0)), 0.03);
        let decades = axis::decades(ys.0, ys.1);
        let mut chart = ChartBuilder::on(&plot)
            .margin_top(44)
            .margin_left(10)
            .margin_right(30)
            .x_label_area_size(76)
            .y_label_area_size(100)
            .build_cartesian_2d(
                x,
                decades
                    .range
                    .clone()
                    .log_scale()
                    .with_key_points(decades.major.clone())
                    .with_light_points(decades.minor.clone()),
            )?;
        chart
            .configure_mesh()
            .label_style(style::text(style::TICK))
            .axis_desc_style(style::text(style::AXIS_DESC))
            .x_desc("OCP solves")
            .y_desc("IRL merit (–, log scale)")
            .x_labels(9)
            .x_label_formatter(&axis::tick)
            .y_label_formatter(&|v| axis::power_of_ten(*v))
            .max_light_lines(2)
            .draw()?;
        for curve in self.curves {
            let a = algorithms
                .iter()
                .position(|n| *n == curve.algorithm)
                .unwrap_or(0);
            let colour = style::colour(a);
            let pts = points(curve).collect::<Vec<_>>();
            chart.draw_series(LineSeries::new(
                pts.iter().copied(),
                ShapeStyle::from(&colour.mix(0.85)).stroke_width(2),
            ))?;
            let radius = if pts.len() > 40 { 3 } else { 5 };
            chart.draw_series(pts.iter().map(|&p| Circle::new(p, radius, colour.filled())))?;
        }
        Ok(())
    }
}
