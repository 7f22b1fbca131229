//! An animated GIF of one trial, drawn as the page draws its arm view: the target, the
//! recorded arm (wide, grey, underneath) and each prediction's arm over it (the page's colour
//! of its protocol), the end effector's path so far, a legend and the time.
//!
//! Frames are drawn with plotters into an RGB buffer and mapped onto a fixed palette (white,
//! greys, the series colours and their tints over white), so the encoding is exact and
//! deterministic. One frame per [`GIF_FRAME_S`] of the recording (at least one knot per
//! frame), the last held for a second; the GIF loops.

use super::{ReportData, ReportError, TrialView, COLOURS};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::collections::HashMap;
use std::path::Path;

/// The file name of a trial's GIF: `trial_<subject>_<posture>_<trial>` + this.
pub const GIF_FILE_SUFFIX: &str = ".gif";
/// Time between frames (s).
pub const GIF_FRAME_S: f64 = 0.04;
/// Size of the GIF (pixels).
const SIZE: (u32, u32) = (560, 420);
/// The fixed view of a 3-D model: azimuth and elevation (rad), as the page's default.
pub(super) const VIEW_3D: (f64, f64) = (-0.9, 0.35);

fn hex(c: &str) -> RGBColor {
    let v = u32::from_str_radix(c.trim_start_matches('#'), 16).unwrap_or(0);
    RGBColor((v >> 16) as u8, (v >> 8) as u8, v as u8)
}

/// The palette: white, 8 greys to black, then each series colour with 3 tints over white.
fn palette() -> Vec<[u8; 3]> {
    let mut p = vec![[255, 255, 255]];
    for g in 0..8u8 {
        let v = 224 - g * 32;
        p.push([v, v, v]);
    }
    p.push([0, 0, 0]);
    for c in COLOURS {
        let RGBColor(r, g, b) = hex(c);
        for a in [1.0, 0.66, 0.33] {
            let mix = |x: u8| (255.0 - a * (255.0 - x as f64)).round() as u8;
            p.push([mix(r), mix(g), mix(b)]);
        }
    }
    p
}

/// Projects a point (m) to the drawing plane: (x, z) in the sagittal plane, else the page's
/// default orthographic view.
pub(super) fn project(p: &[f64], dims: usize) -> (f64, f64) {
    if dims == 2 {
        return (p[0], p[1]);
    }
    let (az, el) = VIEW_3D;
    let (x, y, z) = (p[0], p[1], p[2]);
    let sx = -az.sin() * x + az.cos() * y;
    let depth = az.cos() * x + az.sin() * y;
    let sy = el.cos() * z - el.sin() * depth;
    (sx, sy)
}

/// Writes the GIF of trial `trial_id` (`subject/posture/trial`) of `data` to `path`
/// atomically; an unknown trial is an error listing a few known ones.
pub fn write_gif(path: &Path, data: &ReportData, trial_id: &str) -> Result<(), ReportError> {
    let file = path.display().to_string();
    let trial = data
        .trials
        .iter()
        .find(|t| t.id == trial_id)
        .ok_or_else(|| {
            let some: Vec<&str> = data.trials.iter().take(5).map(|t| t.id.as_str()).collect();
            ReportError::new(
                "--gif",
                format!(
                    "no trial '{trial_id}' in the run (trials are subject/posture/trial, e.g. {})",
                    some.join(", ")
                ),
            )
        })?;
    crate::plot::ensure_font().map_err(|e| ReportError::new(&file, e))?;
    let bytes = encode(data, trial).map_err(|e| ReportError::new(&file, e))?;
    crate::output::write_atomically(path, &bytes).map_err(|e| ReportError::new(&file, e))
}

/// One arm to draw: its colour, its label and its positions (dims per point, per kept knot).
struct Arm<'a> {
    colour: RGBColor,
    label: String,
    width: u32,
    p: &'a [i64],
}

fn encode(data: &ReportData, trial: &TrialView) -> Result<Vec<u8>, String> {
    let dims = data.dims;
    let sk = &data.skeletons[trial.skeleton];
    let n_points = sk.names.len();
    let unit = data.position_unit;
    let mut arms = vec![Arm {
        colour: RGBColor(160, 160, 160),
        label: "recorded".into(),
        width: 9,
        p: &trial.recorded.p,
    }];
    for pred in &trial.predictions {
        let k = data
            .protocols
            .iter()
            .position(|p| *p == pred.protocol)
            .unwrap_or(0);
        arms.push(Arm {
            colour: hex(COLOURS[k % COLOURS.len()]),
            label: format!(
                "{}{}",
                pred.protocol,
                if pred.held_out { " (held out)" } else { "" }
            ),
            width: 3,
            p: &pred.track.p,
        });
    }
    let frames = trial.kept.len();
    let point = |arm: &Arm, f: usize, i: usize| -> (f64, f64) {
        let base = (f * n_points + i) * dims;
        let v: Vec<f64> = arm.p[base..base + dims]
            .iter()
            .map(|&x| x as f64 * unit)
            .collect();
        project(&v, dims)
    };
    // the view: every point of every arm, and the target
    let mut seen: Vec<(f64, f64)> = Vec::new();
    for arm in &arms {
        for f in 0..frames {
            for i in 0..n_points {
                seen.push(point(arm, f, i));
            }
        }
    }
    let target_point = target_world(data, trial);
    if let Some(t) = &target_point {
        seen.push(project(t, dims));
    }
    let fold = |pick: fn(&(f64, f64)) -> f64| {
        seen.iter()
            .map(pick)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(v), b.max(v))
            })
    };
    let ((mut x0, mut x1), (y0, y1)) = (fold(|p| p.0), fold(|p| p.1));
    if let (None, Some(x)) = (&target_point, target_x(data, trial)) {
        x0 = x0.min(x);
        x1 = x1.max(x);
    }
    if !(x0.is_finite() && y0.is_finite()) {
        return Err("the trial has no points to draw".into());
    }
    let (w, h) = SIZE;
    let (legend_h, margin) = (28.0 + 22.0 * arms.len().div_ceil(3) as f64, 20.0);
    let span = ((x1 - x0) / (w as f64 - 2.0 * margin))
        .max((y1 - y0) / (h as f64 - legend_h - 2.0 * margin));
    let scale = 1.0 / span.max(1e-9);
    let cx = 0.5 * (x0 + x1);
    let cy = 0.5 * (y0 + y1);
    let to_px = |(x, y): (f64, f64)| -> (i32, i32) {
        (
            (w as f64 / 2.0 + (x - cx) * scale).round() as i32,
            (legend_h + (h as f64 - legend_h) / 2.0 - (y - cy) * scale).round() as i32,
        )
    };
    let palette = palette();
    let flat: Vec<u8> = palette.iter().flatten().copied().collect();
    let mut out = Vec::new();
    {
        let mut encoder =
            gif::Encoder::new(&mut out, w as u16, h as u16, &flat).map_err(|e| e.to_string())?;
        encoder
            .set_repeat(gif::Repeat::Infinite)
            .map_err(|e| e.to_string())?;
        let dt_kept = trial.dt * data.stride as f64;
        let step = ((GIF_FRAME_S / dt_kept).round() as usize).max(1);
        let mut shown: Vec<usize> = (0..frames).step_by(step).collect();
        if shown.last() != Some(&(frames - 1)) {
            shown.push(frames - 1);
        }
        let mut cache: HashMap<[u8; 3], u8> = HashMap::new();
        let delay = (100.0 * step as f64 * dt_kept).round().max(2.0) as u16;
        for (n, &f) in shown.iter().enumerate() {
            let mut rgb = vec![255u8; (w * h * 3) as usize];
            {
                let root = BitMapBackend::with_buffer(&mut rgb, SIZE).into_drawing_area();
                draw_frame(
                    &root,
                    data,
                    trial,
                    &arms,
                    f,
                    &point,
                    &to_px,
                    target_point.as_deref(),
                    legend_h,
                )
                .map_err(|e| e.to_string())?;
                root.present().map_err(|e| e.to_string())?;
            }
            let pixels: Vec<u8> = rgb
                .chunks(3)
                .map(|c| {
                    let key = [c[0], c[1], c[2]];
                    *cache.entry(key).or_insert_with(|| nearest(&palette, key))
                })
                .collect();
            let mut frame = gif::Frame::from_indexed_pixels(w as u16, h as u16, pixels, None);
            frame.delay = if n + 1 == shown.len() { 100 } else { delay };
            encoder.write_frame(&frame).map_err(|e| e.to_string())?;
        }
    }
    Ok(out)
}

fn nearest(palette: &[[u8; 3]], c: [u8; 3]) -> u8 {
    let d = |p: &[u8; 3]| {
        (0..3)
            .map(|i| (p[i] as i32 - c[i] as i32).pow(2))
            .sum::<i32>()
    };
    palette
        .iter()
        .enumerate()
        .min_by_key(|(_, p)| d(p))
        .map_or(0, |(i, _)| i as u8)
}

/// A point target (m, world x, y, z) when the task fixes every coordinate the view shows.
fn target_world(data: &ReportData, trial: &TrialView) -> Option<Vec<f64>> {
    let mut p = [f64::NAN; 3];
    for (a, v) in data.target_axes.iter().zip(&trial.target) {
        p[*a] = *v;
    }
    if data.dims == 2 {
        (p[0].is_finite() && p[2].is_finite()).then(|| vec![p[0], p[2]])
    } else {
        p.iter().all(|v| v.is_finite()).then(|| p.to_vec())
    }
}

/// The target's x (m) when the task fixes x only (the reaching study's bar).
fn target_x(data: &ReportData, trial: &TrialView) -> Option<f64> {
    (data.target_axes == [0]).then(|| trial.target[0])
}

#[allow(clippy::too_many_arguments)]
fn draw_frame<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    data: &ReportData,
    trial: &TrialView,
    arms: &[Arm],
    f: usize,
    point: &dyn Fn(&Arm, usize, usize) -> (f64, f64),
    to_px: &dyn Fn((f64, f64)) -> (i32, i32),
    target: Option<&[f64]>,
    legend_h: f64,
) -> Result<(), Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let (w, h) = root.dim_in_pixel();
    let sk = &data.skeletons[trial.skeleton];
    let grey = RGBColor(150, 150, 150);
    // the target: the bar (x fixed) as a vertical line, a point target as a ring
    if let Some(t) = target {
        let c = to_px(project(t, data.dims));
        root.draw(&Circle::new(c, 9, grey.stroke_width(3)))?;
    } else if let Some(x) = target_x(data, trial) {
        let (px, _) = to_px((x, 0.0));
        root.draw(&PathElement::new(
            vec![(px, legend_h as i32), (px, h as i32)],
            grey.stroke_width(3),
        ))?;
    }
    // the recording underneath, wide and pale; the predictions over it
    for arm in arms {
        // end effector's path so far
        let path: Vec<(i32, i32)> = (0..=f).map(|g| to_px(point(arm, g, sk.end))).collect();
        root.draw(&PathElement::new(
            path,
            arm.colour.mix(0.33).stroke_width(1),
        ))?;
        for s in &sk.segments {
            let a = to_px(point(arm, f, s[0]));
            let b = to_px(point(arm, f, s[1]));
            root.draw(&PathElement::new(
                vec![a, b],
                arm.colour.stroke_width(arm.width),
            ))?;
        }
        for (i, kind) in sk.kinds.iter().enumerate() {
            let r = match (*kind, arm.width > 5) {
                ("joint", true) => 8,
                ("joint", false) => 5,
                (_, true) => 5,
                _ => 3,
            };
            root.draw(&Circle::new(
                to_px(point(arm, f, i)),
                r,
                arm.colour.filled(),
            ))?;
        }
    }
    // legend and time
    let text = ("sans-serif", 17.0).into_font().color(&BLACK);
    let knot = trial.kept[f];
    let t = knot as f64 * trial.dt;
    let duration = (trial.knots.saturating_sub(1)) as f64 * trial.dt;
    root.draw(&Text::new(
        format!("{}   t = {t:.2} s of {duration:.2} s", trial.id),
        (10, 8),
        text.clone().pos(Pos::new(HPos::Left, VPos::Top)),
    ))?;
    let col_w = (w as i32 - 20) / 3;
    for (k, arm) in arms.iter().enumerate() {
        let x = 10 + (k as i32 % 3) * col_w;
        let y = 34 + (k as i32 / 3) * 22;
        root.draw(&PathElement::new(
            vec![(x, y + 8), (x + 22, y + 8)],
            arm.colour.stroke_width(arm.width),
        ))?;
        root.draw(&Text::new(
            arm.label.clone(),
            (x + 28, y),
            ("sans-serif", 15.0)
                .into_font()
                .color(&BLACK)
                .pos(Pos::new(HPos::Left, VPos::Top)),
        ))?;
    }
    Ok(())
}
