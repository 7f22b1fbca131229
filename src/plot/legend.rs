//! A legend drawn in its own area beside the plots (so it never covers data): a framed column
//! of swatches and labels.

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::canvas::DrawResult;
use super::style;

/// How an entry is marked.
#[derive(Clone, Copy, Debug)]
pub(super) enum Swatch {
    /// A filled square (areas, boxes).
    Patch(RGBColor),
    /// A line of the given width (pixels).
    Line(RGBColor, u32),
    /// A line with a dot in the middle (lines with markers).
    LineMarker(RGBColor),
    /// A hollow circle (outliers).
    Ring(RGBColor),
}

/// One legend entry.
#[derive(Clone, Debug)]
pub(super) struct Entry {
    pub label: String,
    pub swatch: Swatch,
}

impl Entry {
    pub(super) fn new(label: impl Into<String>, swatch: Swatch) -> Self {
        Self {
            label: label.into(),
            swatch,
        }
    }
}

const SWATCH_W: i32 = 40;
const PAD: i32 = 14;
/// Distance from the top of the legend area to the frame (about the top of the plots).
const TOP: i32 = 44;

/// The width (pixels) a legend with `title` and `entries` needs, at most a third of `area`.
pub(super) fn width<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: Option<&str>,
    entries: &[Entry],
) -> u32 {
    let font = style::text(style::LEGEND);
    let text_w = |s: &str| {
        area.estimate_text_size(s, &font)
            .map(|(w, _)| w)
            .unwrap_or(0)
    };
    let entries_w = entries
        .iter()
        .map(|e| text_w(&e.label) as i32 + SWATCH_W + PAD)
        .max()
        .unwrap_or(0);
    let title_w = title.map(|t| text_w(t) as i32).unwrap_or(0);
    let w = (entries_w.max(title_w) + 3 * PAD + 10).max(120) as u32;
    w.min(area.dim_in_pixel().0 / 3)
}

/// Draws the legend into `area` (as wide as [`width`] returned).
pub(super) fn draw<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    title: Option<&str>,
    entries: &[Entry],
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    if entries.is_empty() {
        return Ok(());
    }
    let (w, h) = area.dim_in_pixel();
    let (w, h) = (w as i32, h as i32);
    let rows = entries.len() as i32 + i32::from(title.is_some());
    let row_h = ((style::LEGEND * 1.75) as i32).min(((h - TOP - 2 * PAD) / rows).max(8));
    let font = style::text(style::LEGEND).pos(Pos::new(HPos::Left, VPos::Center));
    let x0 = PAD;
    let x1 = w - PAD;
    let y0 = TOP;
    let y1 = (y0 + rows * row_h + PAD).min(h - 1);
    area.draw(&Rectangle::new(
        [(x0, y0), (x1, y1)],
        ShapeStyle::from(&style::LIGHT_GREY).stroke_width(1),
    ))?;

    let mut y = y0 + PAD / 2 + row_h / 2;
    if let Some(title) = title {
        area.draw(&Text::new(
            title.to_string(),
            (x0 + PAD, y),
            font.clone().color(&RGBColor(80, 80, 80)),
        ))?;
        y += row_h;
    }
    for entry in entries {
        let sx = x0 + PAD;
        swatch(area, entry.swatch, (sx, y))?;
        area.draw(&Text::new(
            entry.label.clone(),
            (sx + SWATCH_W + PAD / 2, y),
            font.clone(),
        ))?;
        y += row_h;
    }
    Ok(())
}

/// Draws one swatch with its left edge at `x`, centred vertically on `y`.
fn swatch<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    swatch: Swatch,
    (x, y): (i32, i32),
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let half = (style::LEGEND * 0.42) as i32;
    let line = |c: RGBColor, width: u32| {
        PathElement::new(
            vec![(x, y), (x + SWATCH_W, y)],
            ShapeStyle::from(&c).stroke_width(width),
        )
    };
    match swatch {
        Swatch::Patch(c) => {
            let x0 = x + SWATCH_W / 2 - half - 4;
            let x1 = x + SWATCH_W / 2 + half + 4;
            area.draw(&Rectangle::new(
                [(x0, y - half), (x1, y + half)],
                c.mix(style::FILL_ALPHA).filled(),
            ))?;
            area.draw(&Rectangle::new(
                [(x0, y - half), (x1, y + half)],
                ShapeStyle::from(&BLACK.mix(0.6)).stroke_width(1),
            ))?;
        }
        Swatch::Line(c, width) => area.draw(&line(c, width))?,
        Swatch::LineMarker(c) => {
            area.draw(&line(c, 3))?;
            area.draw(&Circle::new((x + SWATCH_W / 2, y), 5, c.filled()))?;
        }
        Swatch::Ring(c) => {
            area.draw(&Circle::new(
                (x + SWATCH_W / 2, y),
                5,
                ShapeStyle::from(&c).stroke_width(2),
            ))?;
        }
    }
    Ok(())
}
