//! The simulation's random numbers: an independent `StdRng` per stream and per subject, posture
//! and trial indices (seeded through SplitMix64), so the output does not depend on the thread
//! count and a smaller dataset is a subset of a larger one.

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use std::f64::consts::TAU;

/// Independent random streams.
#[derive(Clone, Copy)]
pub(super) enum Stream {
    Subject = 1,
    SubjectWeights = 2,
    TrialWeights = 3,
    Duration = 4,
    MarkerNoise = 5,
    JointNoise = 6,
    Mismatch = 7,
}

pub(super) fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The generator of `stream` for the indices `ids` (subject, posture, trial).
pub(super) fn stream_rng(seed: u64, stream: Stream, ids: &[usize]) -> StdRng {
    let mut h = splitmix64(seed ^ splitmix64(stream as u64));
    for &id in ids {
        h = splitmix64(h ^ splitmix64(id as u64 + 0x1234_5678));
    }
    StdRng::seed_from_u64(h)
}

/// A standard normal draw (Box–Muller).
pub(super) fn standard_normal(rng: &mut StdRng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (TAU * u2).cos()
}

/// A standard normal draw truncated at ±`limit` (redrawn beyond).
pub(super) fn truncated_normal(rng: &mut StdRng, limit: f64) -> f64 {
    loop {
        let z = standard_normal(rng);
        if z.abs() <= limit {
            return z;
        }
    }
}

/// `U(lo, hi)`; `lo` when the range is empty.
pub(super) fn uniform(rng: &mut StdRng, lo: f64, hi: f64) -> f64 {
    if hi > lo {
        rng.random_range(lo..hi)
    } else {
        lo
    }
}
