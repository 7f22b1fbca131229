//! Probabilistic Movement Primitive baseline (Paraschos, Daniel, Peters & Neumann 2013,
//! "Probabilistic Movement Primitives", NeurIPS), with the phase estimation and conditioning on
//! an observed start used for intention prediction by Dermy, Paraschos, Ewerton, Peters, Charpillet
//! & Ivaldi (2017, "Prediction of intention during interaction with iCub with Probabilistic
//! Movement Primitives", Frontiers in Robotics and AI).
//!
//! **Model.** Over the phase `z = k/T ∈ [0, 1]` of a movement of T knots, joint j follows
//! `q_j(z) = b(z)ᵀ w_j + ε`, with N normalised Gaussian basis functions
//! `b_i(z) = g_i(z)/Σ_l g_l(z)`, `g_i(z) = exp(−(z − c_i)²/(2h²))`, centres `c_i` evenly on
//! [0, 1] and width `h = 1/(N−1)`. The stacked weights `w = (w_1…w_nv)` are Gaussian,
//! `w ~ N(μ_w, Σ_w)`, learned from the training demonstrations: per demonstration the ridge
//! fit `w_j = (BᵀB + λI)⁻¹Bᵀq_j`, then the sample mean and covariance (plus `λ·I`, keeping Σ_w
//! invertible). Durations are modelled as `T ~ N(μ_T, σ_T²)` from the demonstrations.
//!
//! **Phase estimation.** For the observed `Y = (q_0…q_{K−1})` and each candidate `T ≥ K` in
//! `[K, ⌈μ_T + 3σ_T⌉]`, the marginal likelihood
//! `p(Y | T) = N(Y; Ψ_T μ_w, Ψ_T Σ_w Ψ_Tᵀ + σ_y² I)` (Ψ_T the basis at `z_k = k/T`) times the
//! duration prior; the most probable T is taken (evaluated through the Woodbury identity and the
//! matrix determinant lemma in the nv·N weight space).
//!
//! **Conditioning.** `μ_w' = μ_w + Σ_wΨᵀ(ΨΣ_wΨᵀ + σ_y²I)⁻¹(Y − Ψμ_w)`; the completion is
//! `q(z) = Φ(z)μ_w'` at `z = k/T`, the target the constrained coordinate of the predicted end
//! posture (forward kinematics at z = 1).

use super::{frame_coordinate, min_jerk::central_velocities, IntentError, Observation, Prediction};
use crate::dynamics::Model;
use nalgebra::{DMatrix, DVector};

/// A learned joint-space ProMP.
#[derive(Clone, Debug)]
pub struct ProMp {
    nv: usize,
    n_basis: usize,
    mean: DVector<f64>,
    covariance: DMatrix<f64>,
    precision: DMatrix<f64>,
    duration_mean: f64,
    duration_sd: f64,
    /// Observation noise variance σ_y² (rad²).
    pub noise: f64,
}

/// Normalised Gaussian basis at phase z (N entries).
pub fn basis(z: f64, n: usize) -> Vec<f64> {
    let h = 1.0 / (n.max(2) - 1) as f64;
    let g: Vec<f64> = (0..n)
        .map(|i| {
            let c = i as f64 * h;
            (-(z - c).powi(2) / (2.0 * h * h)).exp()
        })
        .collect();
    let s: f64 = g.iter().sum();
    g.iter().map(|x| x / s).collect()
}

impl ProMp {
    /// Learns from training demonstrations (joint angles per knot, nv each, knot 0 the onset):
    /// at least 2, each of at least 3 knots. `n_basis` N ≥ 2, `ridge` λ > 0, `noise` σ_y² > 0
    /// (rad²).
    pub fn learn(
        demos: &[Vec<Vec<f64>>],
        n_basis: usize,
        ridge: f64,
        noise: f64,
    ) -> Result<Self, IntentError> {
        let bad = |reason: String| IntentError::Training { reason };
        if demos.len() < 2 {
            return Err(bad(format!(
                "{} demonstration(s); a ProMP needs at least 2",
                demos.len()
            )));
        }
        if n_basis < 2 || ridge.is_nan() || ridge <= 0.0 || noise.is_nan() || noise <= 0.0 {
            return Err(bad("n_basis ≥ 2, ridge > 0 and noise > 0 are needed".into()));
        }
        let nv = demos[0].first().map_or(0, Vec::len);
        let mut ws = Vec::new();
        let mut durations = Vec::new();
        for (i, d) in demos.iter().enumerate() {
            if d.len() < 3
                || d.iter()
                    .any(|q| q.len() != nv || q.iter().any(|x| !x.is_finite()))
            {
                return Err(bad(format!(
                    "demonstration {i}: fewer than 3 knots, or not {nv} finite angles per knot"
                )));
            }
            let t = d.len() - 1;
            durations.push(t as f64);
            let b = DMatrix::from_fn(d.len(), n_basis, |k, i| {
                basis(k as f64 / t as f64, n_basis)[i]
            });
            let a = b.transpose() * &b + DMatrix::identity(n_basis, n_basis) * ridge;
            let lu = a.lu();
            let mut w = DVector::zeros(nv * n_basis);
            for j in 0..nv {
                let y = DVector::from_iterator(d.len(), d.iter().map(|q| q[j]));
                let wj = lu
                    .solve(&(b.transpose() * y))
                    .ok_or_else(|| bad("singular basis fit".into()))?;
                w.rows_mut(j * n_basis, n_basis).copy_from(&wj);
            }
            ws.push(w);
        }
        let n = ws.len() as f64;
        let dim = nv * n_basis;
        let mean = ws.iter().fold(DVector::zeros(dim), |a, w| a + w) / n;
        let mut covariance = ws.iter().fold(DMatrix::zeros(dim, dim), |a, w| {
            let d = w - &mean;
            a + &d * d.transpose()
        }) / (n - 1.0);
        covariance += DMatrix::identity(dim, dim) * ridge;
        let precision = covariance
            .clone()
            .try_inverse()
            .ok_or_else(|| bad("singular weight covariance".into()))?;
        let duration_mean = durations.iter().sum::<f64>() / n;
        let duration_sd = (durations
            .iter()
            .map(|t| (t - duration_mean).powi(2))
            .sum::<f64>()
            / (n - 1.0))
            .sqrt()
            .max(1.0);
        Ok(Self {
            nv,
            n_basis,
            mean,
            covariance,
            precision,
            duration_mean,
            duration_sd,
            noise,
        })
    }

    /// Φ(z): nv × nv·N block-diagonal basis.
    fn phi(&self, z: f64) -> DMatrix<f64> {
        let b = basis(z, self.n_basis);
        let mut m = DMatrix::zeros(self.nv, self.nv * self.n_basis);
        for j in 0..self.nv {
            for i in 0..self.n_basis {
                m[(j, j * self.n_basis + i)] = b[i];
            }
        }
        m
    }

    /// Ψ for knots 0…K−1 of a T-knot movement, and the stacked observation Y.
    fn stacked(&self, obs: &Observation, t: usize) -> (DMatrix<f64>, DVector<f64>) {
        let k_obs = obs.len();
        let mut psi = DMatrix::zeros(k_obs * self.nv, self.nv * self.n_basis);
        let mut y = DVector::zeros(k_obs * self.nv);
        for k in 0..k_obs {
            let p = self.phi(k as f64 / t as f64);
            psi.rows_mut(k * self.nv, self.nv).copy_from(&p);
            for j in 0..self.nv {
                y[k * self.nv + j] = obs.q[k][j];
            }
        }
        (psi, y)
    }

    /// Log marginal likelihood of Y under T plus the log duration prior, and the conditioned
    /// weight mean (module doc).
    fn score(&self, obs: &Observation, t: usize) -> Option<(f64, DVector<f64>)> {
        let (psi, y) = self.stacked(obs, t);
        let r = &y - &psi * &self.mean;
        let s2 = self.noise;
        // (σ²Σ⁻¹ + ΨᵀΨ) and the Woodbury/determinant-lemma forms
        let a = &self.precision * s2 + psi.transpose() * &psi;
        let chol = a.clone().cholesky()?;
        let ptr = psi.transpose() * &r;
        let sol = chol.solve(&ptr);
        let quad = (r.dot(&r) - ptr.dot(&sol)) / s2;
        let m = y.len() as f64;
        // log|ΨΣΨᵀ + σ²I| = log|σ²Σ⁻¹ + ΨᵀΨ| + log|Σ| − dim·log σ² + m·log σ²
        let dim = self.mean.len() as f64;
        let log_det_a: f64 = 2.0 * chol.l().diagonal().iter().map(|d| d.ln()).sum::<f64>();
        let log_det_sigma: f64 = 2.0
            * self
                .covariance
                .clone()
                .cholesky()?
                .l()
                .diagonal()
                .iter()
                .map(|d| d.ln())
                .sum::<f64>();
        let log_det = log_det_a + log_det_sigma + (m - dim) * s2.ln();
        let prior = -0.5 * ((t as f64 - self.duration_mean) / self.duration_sd).powi(2);
        let ll = -0.5 * (quad + log_det) + prior;
        // Σ Ψᵀ (ΨΣΨᵀ + σ²I)⁻¹ r = (σ²Σ⁻¹ + ΨᵀΨ)⁻¹ Ψᵀ r
        let mean = &self.mean + sol;
        ll.is_finite().then_some((ll, mean))
    }

    /// Phase estimation and conditioning on `obs` (module doc); the target is coordinate `axis`
    /// of `frame` at the predicted end posture. At least 3 samples.
    pub fn estimate(
        &self,
        model: &Model,
        frame: usize,
        axis: usize,
        obs: &Observation,
    ) -> Result<Prediction, IntentError> {
        obs.check(self.nv, 3)?;
        let lo = obs.len();
        let hi = (self.duration_mean + 3.0 * self.duration_sd).ceil() as usize;
        let hi = hi.max(lo);
        let mut best: Option<(f64, usize, DVector<f64>)> = None;
        for t in lo..=hi {
            if let Some((ll, mean)) = self.score(obs, t) {
                if best.as_ref().is_none_or(|b| ll > b.0) {
                    best = Some((ll, t, mean));
                }
            }
        }
        let (_, t, mean) = best.ok_or_else(|| IntentError::NoFit {
            reason: "the ProMP likelihood is degenerate for every duration".into(),
        })?;
        let mut q: Vec<Vec<f64>> = obs.q.clone();
        for k in obs.len()..=t {
            q.push((self.phi(k as f64 / t as f64) * &mean).as_slice().to_vec());
        }
        let v = central_velocities(&q, obs.dt, &obs.v);
        let end = self.phi(1.0) * &mean;
        Ok(Prediction {
            target: frame_coordinate(model, frame, axis, end.as_slice()),
            target_sigma: f64::NAN,
            horizon: t,
            end_time_s: t as f64 * obs.dt,
            q,
            v,
        })
    }
}
