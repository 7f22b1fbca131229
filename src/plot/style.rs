//! Shared look of all figures: the font family, font sizes (pixels), line widths and the
//! colour palette (Tableau 10, with red moved last so that it stays free for mean lines).

use plotters::style::{IntoFont, RGBColor, TextStyle, BLACK};

/// The only font family used (the embedded DejaVu Sans is registered under this name).
pub(super) const FAMILY: &str = "sans-serif";
/// Figure title size.
pub(super) const TITLE: f64 = 36.0;
/// Panel caption size.
pub(super) const CAPTION: f64 = 28.0;
/// Axis description size.
pub(super) const AXIS_DESC: f64 = 25.0;
/// Tick label size.
pub(super) const TICK: f64 = 21.0;
/// Legend entry size.
pub(super) const LEGEND: f64 = 23.0;
/// Height of the title strip on top of every figure (pixels).
pub(super) const TITLE_STRIP: u32 = 64;

/// Tableau 10 in an order that keeps red for last.
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),  // blue
    RGBColor(255, 127, 14),  // orange
    RGBColor(44, 160, 44),   // green
    RGBColor(148, 103, 189), // purple
    RGBColor(140, 86, 75),   // brown
    RGBColor(227, 119, 194), // pink
    RGBColor(23, 190, 207),  // cyan
    RGBColor(188, 189, 34),  // olive
    RGBColor(127, 127, 127), // grey
    RGBColor(214, 39, 40),   // red
];

/// Red of the mean lines in boxplots.
pub(super) const MEAN_RED: RGBColor = RGBColor(214, 39, 40);

/// Opacity of filled areas (boxes, stacked shares, legend patches), over white.
pub(super) const FILL_ALPHA: f64 = 0.82;

/// Light grey of separators and frames.
pub(super) const LIGHT_GREY: RGBColor = RGBColor(200, 200, 200);

/// The colour of item `i` (feature, series or algorithm); cycles after 10 items.
pub(super) fn colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// Black text of the given size in the figure family.
pub(super) fn text(size: f64) -> TextStyle<'static> {
    (FAMILY, size).into_font().color(&BLACK)
}
