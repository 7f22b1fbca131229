//! The joint-trajectory figure: q1 and q2 (degrees) against time (s), side by side; the first
//! trace is the recording (thick black), the others are predictions in palette colours.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::axis;
use super::canvas::{self, DrawResult, Figure};
use super::legend::{self, Entry, Swatch};
use super::style;
use super::JointTrace;

/// Line width of the recording and of the predictions (pixels).
const RECORDED_W: u32 = 5;
const PREDICTED_W: u32 = 3;

/// The data of a joint figure.
pub(super) struct Joints<'a> {
    pub title: &'a str,
    pub traces: &'a [JointTrace],
}

/// The colour and width of trace `k`.
fn pen(k: usize) -> (RGBColor, u32) {
    if k == 0 {
        (BLACK, RECORDED_W)
    } else {
        (style::colour(k - 1), PREDICTED_W)
    }
}

/// The `(time, angle)` points of joint `j` of a trace (none if its time step is unusable).
fn points(trace: &JointTrace, j: usize) -> Vec<(f64, f64)> {
    if !(axis::usable(trace.dt) && trace.dt > 0.0) {
        return vec![];
    }
    trace
        .q_deg
        .iter()
        .enumerate()
        .map(|(i, q)| (i as f64 * trace.dt, q[j]))
        .collect()
}

impl Figure for Joints<'_> {
    fn size(&self) -> (u32, u32) {
        (1600, 760)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let body = canvas::titled(root, self.title)?;
        if self.traces.is_empty() {
            return canvas::note(&body, "no trajectories to draw");
        }
        let entries = self
            .traces
            .iter()
            .enumerate()
            .map(|(k, t)| {
                let (c, w) = pen(k);
                Entry::new(&t.name, Swatch::Line(c, w))
            })
            .collect::<Vec<_>>();
        let legend_w = legend::width(&body, None, &entries);
        let (plots, legend_area) = body.split_horizontally(body.dim_in_pixel().0 - legend_w);
        legend::draw(&legend_area, None, &entries)?;

        let time = axis::span(
            self.traces
                .iter()
                .flat_map(|t| points(t, 0).into_iter().map(|(x, _)| x)),
        )
        .map(|(_, hi)| hi)
        .filter(|hi| *hi > 0.0)
        .unwrap_or(1.0);
        for (j, area) in plots.split_evenly((1, 2)).iter().enumerate() {
            let angles = self
                .traces
                .iter()
                .flat_map(|t| points(t, j).into_iter().map(|(_, y)| y));
            let y = axis::span(angles)
                .map(|s| axis::padded(s, 0.06))
                .unwrap_or(-1.0..1.0);
            let mut chart = ChartBuilder::on(area)
                .caption(format!("q{}", j + 1), style::text(style::CAPTION))
                .margin(16)
                .margin_right(28)
                .x_label_area_size(70)
                .y_label_area_size(90)
                .build_cartesian_2d(0.0..time, y)?;
            chart
                .configure_mesh()
                .label_style(style::text(style::TICK))
                .axis_desc_style(style::text(style::AXIS_DESC))
                .x_desc("time (s)")
                .y_desc(format!("q{} (deg)", j + 1))
                .x_labels(7)
                .x_label_formatter(&axis::tick)
                .y_label_formatter(&axis::tick)
                .max_light_lines(2)
                .draw()?;
            for (k, trace) in self.traces.iter().enumerate() {
                let (c, w) = pen(k);
                for run in axis::runs(points(trace, j)) {
                    if let [p] = run[..] {
                        // An isolated knot: a dot instead of an invisible line.
                        chart.draw_series(std::iter::once(Circle::new(p, w + 1, c.filled())))?;
                    } else {
                        chart.draw_series(LineSeries::new(
                            run,
                            ShapeStyle::from(&c).stroke_width(w),
                        ))?;
                    }
                }
            }
        }
        Ok(())
    }
}
