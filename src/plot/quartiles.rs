//! Boxplot statistics of a sample: quartiles (linear interpolation), mean, Tukey whiskers
//! (the furthest samples within 1.5 IQR of the box) and the outliers beyond them.

/// The statistics drawn for one box.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct BoxStats {
    pub q1: f64,
    pub median: f64,
    pub q3: f64,
    pub mean: f64,
    /// Lowest sample not below `q1 - 1.5 IQR`.
    pub whisker_lo: f64,
    /// Highest sample not above `q3 + 1.5 IQR`.
    pub whisker_hi: f64,
    pub outliers: Vec<f64>,
}

/// The statistics of the usable samples of `values`, or `None` if there are none.
pub(super) fn box_stats(values: &[f64]) -> Option<BoxStats> {
    let mut v: Vec<f64> = values
        .iter()
        .copied()
        .filter(|x| super::axis::usable(*x))
        .collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let q1 = quantile(&v, 0.25);
    let median = quantile(&v, 0.5);
    let q3 = quantile(&v, 0.75);
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    let iqr = q3 - q1;
    let (lo_fence, hi_fence) = (q1 - 1.5 * iqr, q3 + 1.5 * iqr);
    let inside = v
        .iter()
        .copied()
        .filter(|x| (lo_fence..=hi_fence).contains(x));
    let whisker_lo = inside.clone().fold(q1, f64::min);
    let whisker_hi = inside.fold(q3, f64::max);
    let outliers = v
        .iter()
        .copied()
        .filter(|x| !(lo_fence..=hi_fence).contains(x))
        .collect();
    Some(BoxStats {
        q1,
        median,
        q3,
        mean,
        whisker_lo,
        whisker_hi,
        outliers,
    })
}

/// The `p`-quantile of sorted samples, interpolating linearly between order statistics.
fn quantile(sorted: &[f64], p: f64) -> f64 {
    let h = p * (sorted.len() - 1) as f64;
    let (i, frac) = (h.floor() as usize, h - h.floor());
    match sorted.get(i + 1) {
        Some(next) => sorted[i] + frac * (next - sorted[i]),
        None => sorted[i],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quartiles_whiskers_and_outliers() {
        let s = box_stats(&[1.0, 2.0, 3.0, 4.0, 5.0, 100.0, f64::NAN]).unwrap();
        assert_eq!(s.median, 3.5);
        assert_eq!(s.q1, 2.25);
        assert_eq!(s.q3, 4.75);
        assert_eq!(s.whisker_lo, 1.0);
        assert_eq!(s.whisker_hi, 5.0);
        assert_eq!(s.outliers, vec![100.0]);
        let one = box_stats(&[7.0]).unwrap();
        assert_eq!((one.q1, one.q3, one.whisker_hi), (7.0, 7.0, 7.0));
        assert!(box_stats(&[f64::NAN]).is_none());
    }
}
