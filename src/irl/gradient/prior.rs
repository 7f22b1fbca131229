//! The quadratic prior of the time-varying stage on the flattened scaled weights: shrinkage
//! toward a reference schedule plus smoothness across windows, with its exact gradient and
//! Hessian.

use nalgebra::{DMatrix, DVector};

/// A quadratic prior on the flattened scaled weights: `ridge (1/N_w) Σ_s ‖w̃_s − r_s‖²
/// + roughness N_w Σ_s ‖w̃_{s+1} − w̃_s‖² + ρ Σ_s ‖w̃_{s+1} − w̃_s‖²`.
#[derive(Clone)]
pub(super) struct Prior {
    pub(super) reference: Option<DVector<f64>>,
    pub(super) ridge: f64,
    pub(super) roughness: f64,
    pub(super) smoothness: f64,
}

impl Prior {
    pub(super) fn plain(smoothness: f64) -> Self {
        Self {
            reference: None,
            ridge: 0.0,
            roughness: 0.0,
            smoothness,
        }
    }

    /// The window count of `w` (N_w windows of `nf` features, at least 1).
    pub(super) fn windows(w: &DVector<f64>, nf: usize) -> usize {
        (w.len() / nf.max(1)).max(1)
    }

    /// The value at `w` (N_w windows of `nf` features): the sums of [`Prior::terms`] without
    /// its gradient and Hessian (the same terms in the same order, so the same bits).
    pub(super) fn value(&self, w: &DVector<f64>, nf: usize) -> f64 {
        let n = w.len();
        let n_w = Self::windows(w, nf);
        let mut value = 0.0;
        if let Some(r) = self.reference.as_ref().filter(|_| self.ridge > 0.0) {
            let c = self.ridge / n_w as f64;
            for j in 0..n {
                let d = w[j] - r[j];
                value += c * d * d;
            }
        }
        let c = self.roughness * n_w as f64 + self.smoothness;
        if c > 0.0 {
            for s in 0..n_w - 1 {
                for i in 0..nf {
                    let d = w[(s + 1) * nf + i] - w[s * nf + i];
                    value += c * d * d;
                }
            }
        }
        value
    }

    /// Value, gradient and Hessian at `w` (N_w windows of `nf` features).
    pub(super) fn terms(&self, w: &DVector<f64>, nf: usize) -> (f64, DVector<f64>, DMatrix<f64>) {
        let n = w.len();
        let n_w = Self::windows(w, nf);
        let mut g = DVector::zeros(n);
        let mut h = DMatrix::zeros(n, n);
        if let Some(r) = self.reference.as_ref().filter(|_| self.ridge > 0.0) {
            let c = self.ridge / n_w as f64;
            for j in 0..n {
                let d = w[j] - r[j];
                g[j] += 2.0 * c * d;
                h[(j, j)] += 2.0 * c;
            }
        }
        let c = self.roughness * n_w as f64 + self.smoothness;
        if c > 0.0 {
            for s in 0..n_w - 1 {
                for i in 0..nf {
                    let (a, b) = (s * nf + i, (s + 1) * nf + i);
                    let d = w[b] - w[a];
                    g[b] += 2.0 * c * d;
                    g[a] -= 2.0 * c * d;
                    h[(a, a)] += 2.0 * c;
                    h[(b, b)] += 2.0 * c;
                    h[(a, b)] -= 2.0 * c;
                    h[(b, a)] -= 2.0 * c;
                }
            }
        }
        (self.value(w, nf), g, h)
    }
}
