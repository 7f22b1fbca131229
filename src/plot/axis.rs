//! Axis ranges that plotters can always draw: non-finite (and absurdly large) values are left
//! out, degenerate ranges are widened, and log axes get whole decades with explicit ticks.

use std::ops::Range;

use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint, Ranged};

/// Values beyond this magnitude are treated as missing (plotters' tick search needs finite
/// spans).
const LIMIT: f64 = 1e100;

/// Whether `v` can be plotted on a linear axis.
pub(super) fn usable(v: f64) -> bool {
    v.is_finite() && v.abs() < LIMIT
}

/// The smallest and largest usable value, if any.
pub(super) fn span(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .into_iter()
        .filter(|v| usable(*v))
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

/// `lo..hi` with `pad` (a fraction of the span) added on both ends; a degenerate span is
/// widened around its value first.
pub(super) fn padded((lo, hi): (f64, f64), pad: f64) -> Range<f64> {
    let (lo, hi) = widened(lo, hi);
    let d = (hi - lo) * pad;
    (lo - d)..(hi + d)
}

/// `lo..hi` with `pad` added above only (axes that start at a fixed bottom, e.g. 0).
pub(super) fn padded_top((lo, hi): (f64, f64), pad: f64) -> Range<f64> {
    let (lo, hi) = widened(lo, hi);
    lo..(hi + (hi - lo) * pad)
}

fn widened(lo: f64, hi: f64) -> (f64, f64) {
    let scale = lo.abs().max(hi.abs());
    if hi - lo > scale * 1e-9 && hi - lo > 1e-200 {
        (lo, hi)
    } else if scale > 1e-200 {
        (lo - 0.1 * scale, hi + 0.1 * scale)
    } else {
        (lo - 1.0, hi + 1.0)
    }
}

/// A linear axis with explicit ticks: labelled (`major`) and unlabelled (`minor`) grid lines.
/// Label it with a `*_label_formatter`.
pub(super) struct Ticked {
    pub range: Range<f64>,
    pub major: Vec<f64>,
    pub minor: Vec<f64>,
}

impl Ranged for Ticked {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, v: &f64, limit: (i32, i32)) -> i32 {
        let Range { start, end } = self.range;
        let t = (v - start) / (end - start);
        let px = f64::from(limit.0) + t * f64::from(limit.1 - limit.0);
        // `as` saturates, so far-away (or NaN) values cannot overflow.
        px.round() as i32
    }

    fn key_points<H: KeyPointHint>(&self, hint: H) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            self.minor.clone()
        } else {
            self.major.clone()
        }
    }

    fn range(&self) -> Range<f64> {
        self.range.clone()
    }
}

/// Splits a polyline at unusable points into runs that can be drawn as lines.
pub(super) fn runs(points: impl IntoIterator<Item = (f64, f64)>) -> Vec<Vec<(f64, f64)>> {
    let mut out = vec![];
    let mut current = vec![];
    for (x, y) in points {
        if usable(x) && usable(y) {
            current.push((x, y));
        } else if !current.is_empty() {
            out.push(std::mem::take(&mut current));
        }
    }
    if !current.is_empty() {
        out.push(current);
    }
    out
}

/// A tick label without spurious digits (`25`, `0.3`, `1.5e-5`).
pub(super) fn tick(v: &f64) -> String {
    let v = *v;
    if v.abs() < 1e-12 {
        "0".into()
    } else if v.abs() >= 1e5 || v.abs() < 1e-3 {
        format!("{v:.1e}")
    } else {
        let s = format!("{v:.4}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

/// Whether `v` can be plotted on a log axis.
pub(super) fn log_usable(v: f64) -> bool {
    v.is_finite() && v > 1e-300 && v < 1e300
}

/// A log axis covering `lo..hi` (both positive) with a little room on both ends: the range,
/// the labelled ticks (decades, thinned to at most about 8) and the unlabelled ticks
/// (2..9 × decade). If fewer than two decades fall inside, the range is widened to whole
/// decades.
pub(super) struct Decades {
    pub range: Range<f64>,
    pub major: Vec<f64>,
    pub minor: Vec<f64>,
}

/// See [`Decades`].
pub(super) fn decades(lo: f64, hi: f64) -> Decades {
    // About a tenth of a decade of room.
    let (mut lo, mut hi) = (lo / 1.25, hi * 1.25);
    let mut a = lo.log10().ceil() as i32;
    let mut b = hi.log10().floor() as i32;
    if b <= a {
        // Fewer than two decades inside: use whole decades, so at least two are labelled.
        a = lo.log10().floor() as i32;
        b = (hi.log10().ceil() as i32).max(a + 1);
        (lo, hi) = (10f64.powi(a), 10f64.powi(b));
    }
    let step = ((b - a) as usize).div_ceil(8).max(1);
    let major = (a..=b)
        .step_by(step)
        .map(|k| 10f64.powi(k))
        .collect::<Vec<_>>();
    let minor = if step == 1 {
        (a - 1..=b)
            .flat_map(|k| (2..10).map(move |m| f64::from(m) * 10f64.powi(k)))
            .filter(|v| (lo..=hi).contains(v))
            .collect()
    } else {
        (a..=b)
            .filter(|k| !((k - a) as usize).is_multiple_of(step))
            .map(|k| 10f64.powi(k))
            .collect()
    };
    Decades {
        range: lo..hi,
        major,
        minor,
    }
}

/// `10^k` with a superscript exponent (e.g. `10⁻³`), for labelling decades.
pub(super) fn power_of_ten(v: f64) -> String {
    let k = v.log10().round() as i32;
    let digits: String = k
        .to_string()
        .chars()
        .map(|c| match c {
            '-' => '⁻',
            '0' => '⁰',
            '1' => '¹',
            '2' => '²',
            '3' => '³',
            '4' => '⁴',
            '5' => '⁵',
            '6' => '⁶',
            '7' => '⁷',
            '8' => '⁸',
            _ => '⁹',
        })
        .collect();
    format!("10{digits}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn degenerate_spans_are_widened() {
        let r = padded((2.0, 2.0), 0.0);
        assert!(r.start < 2.0 && r.end > 2.0);
        let r = padded((0.0, 0.0), 0.05);
        assert!(r.start < 0.0 && r.end > 0.0);
        assert_eq!(
            span([f64::NAN, 1.0, f64::INFINITY, -3.0]),
            Some((-3.0, 1.0))
        );
        assert_eq!(span([f64::NAN]), None);
    }

    #[test]
    fn decades_cover_the_data() {
        let d = decades(2e-3, 0.15);
        assert_eq!(d.major, vec![1e-2, 1e-1]);
        assert!(d.range.start < 2e-3 && d.range.end > 0.15);
        let d = decades(2e-2, 3e-2);
        assert_eq!(d.range, 1e-2..1e-1);
        let d = decades(1e-2, 1e-2);
        assert_eq!(d.major, vec![1e-3, 1e-2, 1e-1]);
        assert_eq!(tick(&25.0), "25");
        assert_eq!(tick(&0.30000000000000004), "0.3");
        assert_eq!(tick(&-0.0), "0");
        assert_eq!(power_of_ten(1e-3), "10⁻³");
        assert_eq!(power_of_ten(1.0), "10⁰");
    }

    #[test]
    fn runs_split_at_gaps() {
        let r = runs([(0.0, 1.0), (1.0, f64::NAN), (2.0, 3.0), (3.0, 4.0)]);
        assert_eq!(r.len(), 2);
        assert_eq!(r[1].len(), 2);
    }
}
