//! Signal processing on sampled trajectories: differentiation, movement onset/offset detection
//! and resampling. Filtering is in [`super::filter`].

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Median of `xs` (mean of the two middle values for an even count); `NaN` when empty.
pub fn median(xs: &[f64]) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    // the middle order statistics by selection (linear time), the values a full sort by
    // `total_cmp` puts there
    let mut v = xs.to_vec();
    let n = v.len();
    let (below, &mut upper, _) = v.select_nth_unstable_by(n / 2, f64::total_cmp);
    if n % 2 == 1 {
        upper
    } else {
        let lower = below
            .iter()
            .copied()
            .max_by(f64::total_cmp)
            .expect("an even, non-empty count has a lower half");
        0.5 * (lower + upper)
    }
}

/// [`median`] of the finite values of `xs` (NaN and ±∞ left out); `NaN` when none is finite.
pub fn finite_median(xs: &[f64]) -> f64 {
    let finite: Vec<f64> = xs.iter().copied().filter(|x| x.is_finite()).collect();
    median(&finite)
}

/// Derivative `dx/dt` at every sample by three-point finite differences, exact for quadratics
/// and valid on non-uniform times (`t` strictly increasing, `t.len() == x.len()`).
///
/// Interior samples use the central difference of the parabola through `i−1, i, i+1`:
/// `ẋ_i = [h₋² (x_{i+1} − x_i) + h₊² (x_i − x_{i−1})] / (h₋ h₊ (h₋ + h₊))` with
/// `h₋ = t_i − t_{i−1}`, `h₊ = t_{i+1} − t_i` (for uniform spacing `h`: `(x_{i+1} − x_{i−1})/(2h)`);
/// the end samples use the one-sided derivative of the same parabola through the first (last)
/// three samples (uniform: `(−3x_0 + 4x_1 − x_2)/(2h)`). Second-order accurate everywhere. With
/// two samples the single slope is returned twice; with fewer, zeros.
pub fn central_difference(t: &[f64], x: &[f64]) -> Vec<f64> {
    assert_eq!(
        t.len(),
        x.len(),
        "central_difference: t and x lengths differ"
    );
    let n = x.len();
    match n {
        0 => return Vec::new(),
        1 => return vec![0.0],
        2 => {
            let s = (x[1] - x[0]) / (t[1] - t[0]);
            return vec![s, s];
        }
        _ => {}
    }
    // Derivative at `t_at` of the parabola through three points (Lagrange form).
    let parabola = |i: usize, t_at: f64| -> f64 {
        let (t0, t1, t2) = (t[i], t[i + 1], t[i + 2]);
        let (x0, x1, x2) = (x[i], x[i + 1], x[i + 2]);
        x0 * ((t_at - t1) + (t_at - t2)) / ((t0 - t1) * (t0 - t2))
            + x1 * ((t_at - t0) + (t_at - t2)) / ((t1 - t0) * (t1 - t2))
            + x2 * ((t_at - t0) + (t_at - t1)) / ((t2 - t0) * (t2 - t1))
    };
    let mut d = vec![0.0; n];
    d[0] = parabola(0, t[0]);
    for i in 1..n - 1 {
        let hm = t[i] - t[i - 1];
        let hp = t[i + 1] - t[i];
        d[i] = (hm * hm * (x[i + 1] - x[i]) + hp * hp * (x[i] - x[i - 1])) / (hm * hp * (hm + hp));
    }
    d[n - 1] = parabola(n - 3, t[n - 1]);
    d
}

/// [`central_difference`] of each column of a two-column signal.
pub fn central_difference2(t: &[f64], x: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let c0 = central_difference(t, &x.iter().map(|r| r[0]).collect::<Vec<_>>());
    let c1 = central_difference(t, &x.iter().map(|r| r[1]).collect::<Vec<_>>());
    c0.into_iter().zip(c1).map(|(a, b)| [a, b]).collect()
}

/// A movement found in a speed profile: times in the recording's clock (s).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Movement {
    /// Onset: where the speed last rises through `threshold · peak_speed` before the peak (s).
    pub onset: f64,
    /// Offset: where the speed first falls through `threshold · peak_speed` after the peak (s).
    pub offset: f64,
    /// Time of the speed peak (s).
    pub peak_time: f64,
    /// The peak speed (units of the speed signal: m/s for hand speed, rad/s for joint speed).
    pub peak_speed: f64,
    /// The threshold as a fraction of the peak (dimensionless).
    pub threshold: f64,
}

impl Movement {
    /// `offset − onset` (s).
    pub fn duration(&self) -> f64 {
        self.offset - self.onset
    }
}

/// Why no movement was found in a speed profile.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum MovementError {
    /// The speed never rises above zero (or is not finite).
    #[error("the speed is zero (or not finite) throughout: no movement")]
    NoMovement,
    /// The speed stays above the threshold from the first sample to the peak.
    #[error(
        "no movement onset: the speed never falls below {threshold} × its peak {peak} before the \
         peak (the recording starts during the movement)"
    )]
    NoOnset {
        /// The threshold fraction.
        threshold: f64,
        /// The peak speed.
        peak: f64,
    },
    /// The speed stays above the threshold from the peak to the last sample.
    #[error(
        "no movement offset: the speed never falls below {threshold} × its peak {peak} after the \
         peak (the recording ends during the movement)"
    )]
    NoOffset {
        /// The threshold fraction.
        threshold: f64,
        /// The peak speed.
        peak: f64,
    },
}

/// Finds the movement around the global speed peak by a threshold on the speed.
///
/// With `s_max = max speed[i]` at sample `p` and the level `θ = threshold · s_max`: the onset is
/// the last up-crossing of `θ` before `p` (the last sample `i < p` with `speed[i] < θ`, refined by
/// linear interpolation between `t_i` and `t_{i+1}` to where the speed equals `θ`), the offset
/// the first down-crossing after `p` (first `j > p` with `speed[j] < θ`, interpolated between
/// `t_{j−1}` and `t_j`). Sub-sample interpolation keeps the trimmed duration from being
/// quantised to the recording's sampling interval. `threshold` lies in (0, 1); the usual
/// choice is 0.05 (5 % of peak speed).
pub fn detect_movement(
    t: &[f64],
    speed: &[f64],
    threshold: f64,
) -> Result<Movement, MovementError> {
    assert_eq!(
        t.len(),
        speed.len(),
        "detect_movement: t and speed lengths differ"
    );
    let mut p = 0;
    for (i, s) in speed.iter().enumerate() {
        if !s.is_finite() {
            return Err(MovementError::NoMovement);
        }
        if *s > speed[p] {
            p = i;
        }
    }
    let peak = speed.get(p).copied().unwrap_or(0.0);
    if peak <= 0.0 {
        return Err(MovementError::NoMovement);
    }
    let level = threshold * peak;
    // Time where the linear interpolant between samples a and b equals `level`.
    let cross = |a: usize, b: usize| -> f64 {
        let (sa, sb) = (speed[a], speed[b]);
        let f = ((level - sa) / (sb - sa)).clamp(0.0, 1.0);
        t[a] + f * (t[b] - t[a])
    };
    let onset = (0..p)
        .rev()
        .find(|&i| speed[i] < level)
        .map(|i| cross(i, i + 1))
        .ok_or(MovementError::NoOnset { threshold, peak })?;
    let offset = (p + 1..speed.len())
        .find(|&j| speed[j] < level)
        .map(|j| cross(j - 1, j))
        .ok_or(MovementError::NoOffset { threshold, peak })?;
    Ok(Movement {
        onset,
        offset,
        peak_time: t[p],
        peak_speed: peak,
        threshold,
    })
}

/// How samples are interpolated onto new times.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Interpolation {
    /// Piecewise linear between neighbouring samples.
    Linear,
    /// Cubic spline through all samples with not-a-knot end conditions (C² and exact for
    /// cubic polynomials); linear below four samples. The default.
    #[default]
    Cubic,
}

/// A 1-D interpolant of samples `(t_i, y_i)`, `t` strictly increasing. Evaluation outside
/// `[t_0, t_{n−1}]` is clamped to the end values.
#[derive(Clone, Debug, PartialEq)]
pub struct Interpolant {
    t: Vec<f64>,
    y: Vec<f64>,
    /// Spline second derivatives `M_i = y''(t_i)`; empty for linear interpolation.
    m: Vec<f64>,
}

impl Interpolant {
    /// Builds the interpolant of `method` through `(t, y)` (same lengths, `t` strictly
    /// increasing, at least one sample).
    ///
    /// Cubic: on `[t_i, t_{i+1}]` with `h_i = t_{i+1} − t_i`, `δ_i = (y_{i+1} − y_i)/h_i`, the
    /// spline's second derivatives solve `h_{i−1} M_{i−1} + 2(h_{i−1} + h_i) M_i + h_i M_{i+1} =
    /// 6(δ_i − δ_{i−1})` for `i = 1…n−2`, closed by not-a-knot conditions (the third derivative is
    /// continuous at `t_1` and `t_{n−2}`), which eliminate `M_0` and `M_{n−1}` and leave a
    /// tridiagonal system solved by the Thomas algorithm.
    pub fn new(t: &[f64], y: &[f64], method: Interpolation) -> Self {
        assert_eq!(t.len(), y.len(), "Interpolant: t and y lengths differ");
        assert!(!t.is_empty(), "Interpolant: no samples");
        let n = t.len();
        let m = if method == Interpolation::Cubic && n >= 4 {
            not_a_knot_second_derivatives(t, y)
        } else {
            Vec::new()
        };
        Interpolant {
            t: t.to_vec(),
            y: y.to_vec(),
            m,
        }
    }

    /// The interpolated value at `t` (clamped to the sampled range).
    pub fn eval(&self, t: f64) -> f64 {
        let n = self.t.len();
        if n == 1 || t <= self.t[0] {
            return self.y[0];
        }
        if t >= self.t[n - 1] {
            return self.y[n - 1];
        }
        // Interval i with t_i ≤ t < t_{i+1}.
        let i = self.t.partition_point(|&ti| ti <= t) - 1;
        let (t0, t1) = (self.t[i], self.t[i + 1]);
        let (y0, y1) = (self.y[i], self.y[i + 1]);
        let h = t1 - t0;
        let a = (t1 - t) / h;
        let b = (t - t0) / h;
        if self.m.is_empty() {
            return a * y0 + b * y1;
        }
        let (m0, m1) = (self.m[i], self.m[i + 1]);
        a * y0 + b * y1 + ((a * a * a - a) * m0 + (b * b * b - b) * m1) * h * h / 6.0
    }
}

/// Second derivatives of the not-a-knot cubic spline (n ≥ 4).
fn not_a_knot_second_derivatives(t: &[f64], y: &[f64]) -> Vec<f64> {
    let n = t.len();
    let h: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    let delta: Vec<f64> = (0..n - 1).map(|i| (y[i + 1] - y[i]) / h[i]).collect();
    // Unknowns M_1 … M_{n−2}: k = n − 2 rows, row r ↔ i = r + 1.
    let k = n - 2;
    let mut sub = vec![0.0; k];
    let mut diag = vec![0.0; k];
    let mut sup = vec![0.0; k];
    let mut rhs = vec![0.0; k];
    for r in 0..k {
        let i = r + 1;
        sub[r] = h[i - 1];
        diag[r] = 2.0 * (h[i - 1] + h[i]);
        sup[r] = h[i];
        rhs[r] = 6.0 * (delta[i] - delta[i - 1]);
    }
    // Not-a-knot at t_1: M_0 = ((h0 + h1) M_1 − h0 M_2) / h1, substituted into row 0.
    let (h0, h1) = (h[0], h[1]);
    diag[0] += h0 * (h0 + h1) / h1;
    sup[0] -= h0 * h0 / h1;
    // At t_{n−2}: M_{n−1} = ((h_{n−2} + h_{n−3}) M_{n−2} − h_{n−2} M_{n−3}) / h_{n−3}.
    let (ha, hb) = (h[n - 3], h[n - 2]);
    diag[k - 1] += hb * (hb + ha) / ha;
    sub[k - 1] -= hb * hb / ha;
    // Thomas algorithm.
    for r in 1..k {
        let w = sub[r] / diag[r - 1];
        diag[r] -= w * sup[r - 1];
        rhs[r] -= w * rhs[r - 1];
    }
    let mut inner = vec![0.0; k];
    inner[k - 1] = rhs[k - 1] / diag[k - 1];
    for r in (0..k - 1).rev() {
        inner[r] = (rhs[r] - sup[r] * inner[r + 1]) / diag[r];
    }
    let mut m = vec![0.0; n];
    m[1..n - 1].copy_from_slice(&inner);
    m[0] = ((h0 + h1) * m[1] - h0 * m[2]) / h1;
    m[n - 1] = ((hb + ha) * m[n - 2] - hb * m[n - 3]) / ha;
    m
}

/// Resamples `y(t)` at `times` with `method` (see [`Interpolant`]; clamped outside the range).
pub fn resample(t: &[f64], y: &[f64], times: &[f64], method: Interpolation) -> Vec<f64> {
    let f = Interpolant::new(t, y, method);
    times.iter().map(|&s| f.eval(s)).collect()
}

/// [`resample`] of each column of a two-column signal.
pub fn resample2(t: &[f64], y: &[[f64; 2]], times: &[f64], method: Interpolation) -> Vec<[f64; 2]> {
    let c0 = resample(
        t,
        &y.iter().map(|r| r[0]).collect::<Vec<_>>(),
        times,
        method,
    );
    let c1 = resample(
        t,
        &y.iter().map(|r| r[1]).collect::<Vec<_>>(),
        times,
        method,
    );
    c0.into_iter().zip(c1).map(|(a, b)| [a, b]).collect()
}

#[cfg(test)]
mod tests {
    use super::median;
    use rand::rngs::StdRng;
    use rand::{RngExt, SeedableRng};

    /// The median of the full sort by `total_cmp`, which the selection replaces.
    fn sorted_median(xs: &[f64]) -> f64 {
        let mut v = xs.to_vec();
        v.sort_by(f64::total_cmp);
        let n = v.len();
        if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        }
    }

    #[test]
    fn the_median_by_selection_is_the_sorted_median_to_the_bit() {
        let mut rng = StdRng::seed_from_u64(5);
        for n in 1..60 {
            for _ in 0..20 {
                // coarse values, so that ties and repeated middles occur
                let xs: Vec<f64> = (0..n)
                    .map(|_| f64::from(rng.random_range(-20..20_i32)) * 0.25)
                    .collect();
                assert_eq!(
                    median(&xs).to_bits(),
                    sorted_median(&xs).to_bits(),
                    "{xs:?}"
                );
                let ys: Vec<f64> = (0..n).map(|_| rng.random::<f64>() - 0.5).collect();
                assert_eq!(
                    median(&ys).to_bits(),
                    sorted_median(&ys).to_bits(),
                    "{ys:?}"
                );
            }
        }
        assert!(median(&[]).is_nan());
        assert_eq!(median(&[3.0, 1.0]), 2.0);
        assert_eq!(
            super::finite_median(&[f64::NAN, 3.0, f64::INFINITY, 1.0]),
            2.0
        );
        assert!(super::finite_median(&[f64::NAN, f64::NEG_INFINITY]).is_nan());
    }
}
