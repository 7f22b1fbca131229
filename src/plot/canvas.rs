//! The drawing canvas: font registration, the PNG and SVG backends, and atomic writing of the
//! two files of a figure. A figure implements [`Figure`] once, generically over the backend.

use std::error::Error;
use std::ffi::OsString;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::style::{self, FAMILY};
use super::PlotError;

/// What drawing returns: any plotters error, boxed.
pub(super) type DrawResult = Result<(), Box<dyn Error>>;

/// A figure drawn by one generic function on any backend.
pub(super) trait Figure {
    /// Canvas size: pixels in the PNG, user units in the SVG.
    fn size(&self) -> (u32, u32);

    /// Draws the whole figure on `root` (background included).
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static;
}

/// The embedded DejaVu Sans.
static FONT_BYTES: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/assets/fonts/DejaVuSans.ttf"
));

/// Registers the embedded font as the "sans-serif" family (once per process).
pub(crate) fn ensure_font() -> Result<(), String> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            plotters::style::register_font(FAMILY, FontStyle::Normal, FONT_BYTES)
                .map_err(|_| "the embedded font could not be loaded".to_string())
        })
        .clone()
}

/// `<stem>.<ext>` (appended, so dots inside the stem are kept).
fn with_suffix(stem: &Path, ext: &str) -> PathBuf {
    let mut name = OsString::from(stem.as_os_str());
    name.push(".");
    name.push(ext);
    PathBuf::from(name)
}

fn error(path: &Path, reason: impl Into<String>) -> PlotError {
    PlotError {
        file: path.display().to_string(),
        reason: reason.into(),
    }
}

/// Runs a drawing closure; errors and (as a last resort) panics become messages.
fn guarded<T>(f: impl FnOnce() -> Result<T, Box<dyn Error>>) -> Result<T, String> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(value)) => Ok(value),
        Ok(Err(e)) => Err(format!("drawing failed: {e}")),
        Err(panic) => {
            let message = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "unknown panic".into());
            Err(format!("drawing failed: {message}"))
        }
    }
}

/// Draws `figure` into `<stem>.png` and `<stem>.svg` (each written atomically) and returns
/// both paths, PNG first.
pub(super) fn render<F: Figure>(stem: &Path, figure: &F) -> Result<Vec<PathBuf>, PlotError> {
    let png = with_suffix(stem, "png");
    let svg = with_suffix(stem, "svg");
    ensure_font().map_err(|r| error(&png, r))?;
    let size = figure.size();

    let text = guarded(|| {
        let mut text = String::new();
        {
            let root = SVGBackend::with_string(&mut text, size).into_drawing_area();
            figure.draw(&root)?;
            root.present()?;
        }
        Ok(text)
    })
    .map_err(|r| error(&svg, r))?;
    crate::output::write_atomically(&svg, text.as_bytes()).map_err(|r| error(&svg, r))?;

    write_png(&png, size, figure)?;
    Ok(vec![png, svg])
}

/// Draws the PNG into a temporary file next to `path` (ending in `.png`, so the encoder picks
/// PNG) and renames it into place.
fn write_png<F: Figure>(path: &Path, size: (u32, u32), figure: &F) -> Result<(), PlotError> {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| error(path, format!("{}: {e}", dir.display())))?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_else(|| "figure".into());
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let tmp = dir.join(format!(".{name}.tmp-{}-{n}.png", std::process::id()));

    let result = guarded(|| {
        let root = BitMapBackend::new(&tmp, size).into_drawing_area();
        figure.draw(&root)?;
        root.present()?;
        Ok(())
    })
    .and_then(|()| {
        std::fs::File::open(&tmp)
            .and_then(|f| f.sync_all())
            .and_then(|()| std::fs::rename(&tmp, path))
            .map_err(|e| e.to_string())
    });
    if result.is_err() {
        std::fs::remove_file(&tmp).ok();
    }
    result.map_err(|r| error(path, r))
}

/// Fills the background white and draws `title` centred in a strip on top; returns the area
/// below the strip.
pub(super) fn titled<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
) -> Result<DrawingArea<DB, Shift>, Box<dyn Error>>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let (top, body) = root.split_vertically(style::TITLE_STRIP);
    let (w, h) = top.dim_in_pixel();
    top.draw(&Text::new(
        title.to_string(),
        (w as i32 / 2, h as i32 / 2 + 4),
        style::text(style::TITLE).pos(Pos::new(HPos::Center, VPos::Center)),
    ))?;
    Ok(body)
}

/// Writes a centred note (e.g. "no data") in `area`.
pub(super) fn note<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, message: &str) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let (w, h) = area.dim_in_pixel();
    area.draw(&Text::new(
        message.to_string(),
        (w as i32 / 2, h as i32 / 2),
        style::text(style::CAPTION)
            .color(&RGBColor(110, 110, 110))
            .pos(Pos::new(HPos::Center, VPos::Center)),
    ))?;
    Ok(())
}
