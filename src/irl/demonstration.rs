//! Demonstrations and what MO-IRL measures on them.

use crate::cost::FeatureTotals;
use crate::dynamics::Data;
use crate::error::{CostError, IrlError};
use crate::ocp::{OcpProblem, Trajectory};
use nalgebra::DVector;

/// One recorded movement sampled at the model's dt: states `(q, v)` at knots 0…T_d.
#[derive(Clone, Debug)]
pub struct Demonstration {
    /// Identifier (subject, posture, trial).
    pub id: String,
    /// Joint positions and velocities `(q, v)` at knots 0…T_d (rad, rad/s).
    pub states: Vec<DVector<f64>>,
}

impl Demonstration {
    /// Number of running knots T_d.
    pub fn horizon(&self) -> usize {
        self.states.len().saturating_sub(1)
    }

    /// Checks that the demonstration fits `problem` (same T_d, `(q, v)` of the model's size,
    /// finite values).
    pub fn check(&self, problem: &OcpProblem) -> Result<(), IrlError> {
        let bad = |reason: String| {
            Err(IrlError::Demonstration {
                demo: self.id.clone(),
                reason,
            })
        };
        let n = problem.nv();
        if self.horizon() != problem.horizon {
            return bad(format!(
                "{} knots, its problem has T = {}",
                self.horizon(),
                problem.horizon
            ));
        }
        for (k, x) in self.states.iter().enumerate() {
            if x.len() != 2 * n {
                return bad(format!(
                    "state {k} has {} entries, expected (q, v) = {}",
                    x.len(),
                    2 * n
                ));
            }
            if x.iter().any(|v| !v.is_finite()) {
                return bad(format!("state {k} is not finite"));
            }
        }
        Ok(())
    }

    /// The demonstration as a trajectory of the DOC's dynamics, from the recording itself:
    /// `a_k = (v_{k+1} − v_k)/dt` (the semi-implicit Euler acceleration) and
    /// `τ_k = RNEA(q_k, v_k, a_k)` of the subject's model; the previous torque at k = 0 is
    /// `g(q_0)`, as in the DOC.
    pub fn torques(&self, problem: &OcpProblem) -> Vec<DVector<f64>> {
        let model = problem.dynamics.model();
        let n = model.nv();
        let dt = problem.dynamics.dt();
        let mut data = Data::<f64>::new(model);
        (0..self.horizon())
            .map(|k| {
                let (x, xn) = (&self.states[k], &self.states[k + 1]);
                let a: Vec<f64> = (0..n).map(|i| (xn[n + i] - x[n + i]) / dt).collect();
                let tau = model.rnea(&mut data, &x.as_slice()[..n], &x.as_slice()[n..2 * n], &a);
                DVector::from_column_slice(tau.as_slice())
            })
            .collect()
    }

    /// Per-window feature totals Φ*_d of the recording under `problem`'s features and windows.
    pub fn features(&self, problem: &OcpProblem) -> Result<FeatureTotals, IrlError> {
        self.features_in(problem, problem.weights.n_windows())
    }

    /// Per-window feature totals Φ*_d of the recording under `problem`'s features, cut into
    /// `n_windows` windows by phase (whatever the problem's own schedule has).
    pub fn features_in(
        &self,
        problem: &OcpProblem,
        n_windows: usize,
    ) -> Result<FeatureTotals, IrlError> {
        let us = self.torques(problem);
        let model = problem.dynamics.model();
        let xs: Vec<&[f64]> = self.states.iter().map(|x| x.as_slice()).collect();
        let us_ref: Vec<&[f64]> = us.iter().map(|u| u.as_slice()).collect();
        problem
            .features
            .totals(
                model,
                problem.dynamics.dt(),
                &xs,
                &us_ref,
                &problem.u_init,
                n_windows,
            )
            .map_err(|source: CostError| IrlError::Features {
                demo: self.id.clone(),
                source,
            })
    }
}

/// `(1/T_d) ‖x*_d − x‖²` over positions and velocities at knots 0…T_d (the prediction's
/// augmented previous-torque part is ignored).
pub fn merit(demo: &Demonstration, prediction: &Trajectory) -> f64 {
    weighted_merit(demo, prediction, 1.0)
}

/// `(1/T_d) Σ_k (‖q*_k − q_k‖² + β ‖v*_k − v_k‖²)` at knots 0…T_d (`β = velocity_weight`,
/// s²; the states are `(q, v)`, the prediction's augmented part ignored); β = 1 is
/// [`merit`] (`1·d·d` is `d·d` to the bit).
pub fn weighted_merit(demo: &Demonstration, prediction: &Trajectory, velocity_weight: f64) -> f64 {
    let mut sum = 0.0;
    for (x_demo, x_pred) in demo.states.iter().zip(&prediction.xs) {
        let nq = x_demo.len() / 2;
        for i in 0..x_demo.len() {
            let d = x_demo[i] - x_pred[i];
            sum += if i < nq {
                d * d
            } else {
                velocity_weight * d * d
            };
        }
    }
    sum / demo.horizon().max(1) as f64
}

/// Each feature's scale `c_i = mean_d Σ_s Φ*_{d,s,i}` over the demonstrations' per-window
/// totals `demo_totals` (N_w × N_Φ each; 1 where the mean is at most 1e-12): the scale of
/// [`FitBasis::scale`], and of a fit on a subset of its demonstrations (a K-fold fold's).
pub fn feature_scale(demo_totals: &[&nalgebra::DMatrix<f64>]) -> Vec<f64> {
    let nf = demo_totals.first().map_or(0, |t| t.ncols());
    (0..nf)
        .map(|i| {
            let mean = demo_totals.iter().map(|t| t.column(i).sum()).sum::<f64>()
                / demo_totals.len() as f64;
            if mean > 1e-12 {
                mean
            } else {
                1.0
            }
        })
        .collect()
}

/// What every fit first checks and measures: the feature names and number of windows shared by
/// all problems, each demonstration's per-window feature totals Φ*_d, and each feature's scale
/// `c_i = mean_d Σ_s Φ*_{d,s,i}` (1 where that mean vanishes).
pub struct FitBasis {
    /// Feature names, in the problems' order.
    pub names: Vec<String>,
    /// Number of weight windows N_w.
    pub n_windows: usize,
    /// Per demonstration, the N_w × N_Φ matrix Φ*_d of dt-summed feature totals per window.
    pub demo_totals: Vec<nalgebra::DMatrix<f64>>,
    /// Per feature, the scale c_i (same units as the feature's total).
    pub scale: Vec<f64>,
}

/// Checks that demonstrations and problems pair up (counts, horizons, sizes, the same features
/// and windows) and computes the [`FitBasis`].
pub fn fit_basis(
    demonstrations: &[Demonstration],
    problems: &[OcpProblem],
) -> Result<FitBasis, IrlError> {
    if demonstrations.len() != problems.len() || demonstrations.is_empty() {
        return Err(IrlError::Demonstration {
            demo: demonstrations
                .first()
                .map(|d| d.id.clone())
                .unwrap_or_default(),
            reason: format!(
                "{} demonstrations for {} problems",
                demonstrations.len(),
                problems.len()
            ),
        });
    }
    let names = problems[0].features.names();
    let n_windows = problems[0].weights.n_windows();
    for (demo, problem) in demonstrations.iter().zip(problems.iter()) {
        demo.check(problem)?;
        if problem.features.names() != names || problem.weights.n_windows() != n_windows {
            return Err(IrlError::Demonstration {
                demo: demo.id.clone(),
                reason: "all problems of one fit need the same features and number of windows"
                    .into(),
            });
        }
    }
    let demo_totals: Vec<nalgebra::DMatrix<f64>> = demonstrations
        .iter()
        .zip(problems.iter())
        .map(|(d, p)| d.features(p).map(|t| t.per_window))
        .collect::<Result<_, _>>()?;
    let scale = feature_scale(&demo_totals.iter().collect::<Vec<_>>());
    Ok(FitBasis {
        names,
        n_windows,
        demo_totals,
        scale,
    })
}

/// The held-out demonstrations of a validation split: `round(fraction·D)` of them (at least
/// one, at most D − 1; none when D < 2), drawn by a SplitMix64 stream of `seed` and the
/// demonstrations' ids — so independent of their order and of the thread count. Sorted indices.
///
/// Exactly: with `mix(z)` the SplitMix64 output of state `z` (Vigna's `splitmix64`: `z + γ`,
/// `γ = 0x9E3779B97F4A7C15`, then its finaliser; wrapping u64 arithmetic), each id's key is
/// `h_n` for `h_0 = mix(seed)`, `h_{j+1} = mix(h_j XOR b_j)` over its bytes `b_0…b_{n−1}`; the
/// demonstrations sorted by (key, index) and the first `k` taken.
pub fn validation_split(demos: &[Demonstration], fraction: f64, seed: u64) -> Vec<usize> {
    let d = demos.len();
    if d < 2 {
        return Vec::new();
    }
    let k = ((fraction * d as f64).round() as usize).clamp(1, d - 1);
    let mut chosen: Vec<usize> = key_order(demos, seed).into_iter().take(k).collect();
    chosen.sort_unstable();
    chosen
}

/// The folds of a K-fold cross-validation: `K = min(folds, D)` disjoint sets of demonstration
/// indices that together hold every demonstration once (none when D < 2 or `folds` < 2).
/// With the demonstrations in [`validation_split`]'s order — sorted by (key of the id under
/// `seed`, index) — fold `f` (f = 0…K−1) holds the positions `⌊f·D/K⌋ … ⌊(f+1)·D/K⌋ − 1` of
/// that order (contiguous blocks; sizes ⌊D/K⌋ or ⌈D/K⌉). So the folds are a
/// function of the ids and the seed only (not of the order of the demonstrations nor of the
/// thread count), fold 0 is the first ⌊D/K⌋ demonstrations of that order — what
/// `validation_split(demos, f, seed)` holds out when `round(f·D) = ⌊D/K⌋`, e.g. f = 1/K with
/// K dividing D —, and K = D is leave-one-out. Each fold's indices sorted.
pub fn validation_folds(demos: &[Demonstration], folds: usize, seed: u64) -> Vec<Vec<usize>> {
    let d = demos.len();
    if d < 2 || folds < 2 {
        return Vec::new();
    }
    let k = folds.min(d);
    let order = key_order(demos, seed);
    (0..k)
        .map(|f| {
            let mut fold = order[f * d / k..(f + 1) * d / k].to_vec();
            fold.sort_unstable();
            fold
        })
        .collect()
}

/// The demonstrations' indices sorted by (key of the id under `seed`, index): the keys of
/// [`validation_split`]'s documentation.
fn key_order(demos: &[Demonstration], seed: u64) -> Vec<usize> {
    let mix = |mut z: u64| {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    };
    let key = |id: &str| id.bytes().fold(mix(seed), |h, b| mix(h ^ u64::from(b)));
    let mut order: Vec<usize> = (0..demos.len()).collect();
    order.sort_by_key(|&i| (key(&demos[i].id), i));
    order
}
