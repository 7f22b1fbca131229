//! The MO-IRL weight-update subproblem, a convex program in the new weights `y = w + Δw`:
//!
//! `min_y  f(y) = Σ_d log(1 + Σ_{i ∈ S_d} exp(−yᵀ D_di)) + β/2 ‖y − w‖²   s.t.  y ≥ 0`,
//!
//! where `D_di = Φ(ξ_i) − Φ*_d` is the (flattened, windowed) feature difference of sample `i` to
//! demonstration `d`. This is the study's `Σ_d log(1 + Σ_i γ_i e^{−C(ξ_i, Δw)}) + β/2‖Δw‖²` with
//! `γ_i = e^{−wᵀD_di}` and `C(ξ_i, Δw) = Δwᵀ D_di`, written without the γ's so that nothing
//! overflows: every log-sum-exp is evaluated shifted by its maximum.
//!
//! Two independent solvers: a projected Newton method (Bertsekas 1982) — the default — and an
//! exponential-cone program solved by Clarabel, used to cross-check it.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSolver, ExponentialConeT, IPSolver, NonnegativeConeT, SolverStatus,
    SupportedConeT,
};
use nalgebra::{DMatrix, DVector};

/// The data of one weight update.
#[derive(Clone, Debug)]
pub struct WeightUpdateProblem {
    /// Current weights w ≥ 0 (flattened N_w × N_Φ, window-major).
    pub w: DVector<f64>,
    /// L2 regularisation β > 0 on Δw.
    pub beta: f64,
    /// Per demonstration d, the feature differences `D_di` of its samples.
    pub differences: Vec<Vec<DVector<f64>>>,
}

/// An optional smoothness prior of the subproblem across windows:
/// `(λ/2) Σ_{s=1}^{N_w−1} ‖y_s − y_{s−1}‖²` over the scaled weights `y_s` of neighbouring windows
/// (a Gaussian random-walk prior on the weight profile; `y` flattened window-major with
/// `n_features` entries per window). Convex, so the subproblem stays convex.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SmoothnessPrior {
    /// λ ≥ 0, in the subproblem's units (log-likelihood per squared scaled weight).
    pub strength: f64,
    /// Entries per window N_Φ (the length of `y` must be a multiple of it).
    pub n_features: usize,
}

impl SmoothnessPrior {
    /// Adds the prior's value to the return, its gradient to `gradient` and its Hessian
    /// `λ (L ⊗ I)` (L the path-graph Laplacian over windows) to `hessian`.
    fn add(
        &self,
        y: &DVector<f64>,
        gradient: &mut DVector<f64>,
        hessian: Option<&mut DMatrix<f64>>,
    ) -> f64 {
        let nf = self.n_features;
        if self.strength <= 0.0 || nf == 0 || y.len() < 2 * nf {
            return 0.0;
        }
        let lambda = self.strength;
        let mut value = 0.0;
        let mut hess = hessian;
        for j in nf..y.len() {
            let (a, b) = (j - nf, j);
            let d = y[b] - y[a];
            value += 0.5 * lambda * d * d;
            gradient[b] += lambda * d;
            gradient[a] -= lambda * d;
            if let Some(h) = hess.as_deref_mut() {
                h[(a, a)] += lambda;
                h[(b, b)] += lambda;
                h[(a, b)] -= lambda;
                h[(b, a)] -= lambda;
            }
        }
        value
    }
}

/// How a subproblem solve ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SubproblemStatus {
    /// The projected-gradient (or interior-point) optimality test holds.
    Solved,
    /// The iteration limit was reached first; the last iterate is returned.
    MaxIterations,
    /// The solver failed (non-finite values, QP/cone solver failure).
    NumericalFailure,
}

/// The optimum of a [`WeightUpdateProblem`].
#[derive(Clone, Debug)]
pub struct WeightUpdate {
    /// The new weights `y = w + Δw ≥ 0`.
    pub weights: DVector<f64>,
    /// `f(y)`.
    pub objective: f64,
    /// How the solve ended.
    pub status: SubproblemStatus,
    /// Iterations used.
    pub iterations: usize,
}

impl WeightUpdateProblem {
    /// Number of weights.
    pub fn dim(&self) -> usize {
        self.w.len()
    }

    /// `f(y)`, its gradient and its Hessian (the Hessian only when `hessian` is given).
    /// Per demonstration, with `z_i = −yᵀD_di` and `p_i = e^{z_i}/(1 + Σ_j e^{z_j})`:
    /// `∇ = −Σ_i p_i D_di`, `∇² = Σ_i p_i D_di D_diᵀ − (Σ_i p_i D_di)(Σ_i p_i D_di)ᵀ`.
    pub fn evaluate(
        &self,
        y: &DVector<f64>,
        gradient: &mut DVector<f64>,
        hessian: Option<&mut DMatrix<f64>>,
    ) -> f64 {
        self.evaluate_with(None, y, gradient, hessian)
    }

    /// [`Self::evaluate`] plus an optional [`SmoothnessPrior`] term.
    pub fn evaluate_with(
        &self,
        prior: Option<&SmoothnessPrior>,
        y: &DVector<f64>,
        gradient: &mut DVector<f64>,
        hessian: Option<&mut DMatrix<f64>>,
    ) -> f64 {
        let n = self.dim();
        let dy = y - &self.w;
        let mut value = 0.5 * self.beta * dy.norm_squared();
        gradient.copy_from(&(&dy * self.beta));
        let mut hess = hessian;
        if let Some(h) = hess.as_deref_mut() {
            h.fill_with_identity();
            *h *= self.beta;
        }
        let mut mean = DVector::zeros(n);
        for group in &self.differences {
            if group.is_empty() {
                continue;
            }
            let z: Vec<f64> = group.iter().map(|d| -y.dot(d)).collect();
            let m = z.iter().copied().fold(0.0, f64::max);
            let denom = (-m).exp() + z.iter().map(|zi| (zi - m).exp()).sum::<f64>();
            value += m + denom.ln();
            mean.fill(0.0);
            for (d, zi) in group.iter().zip(&z) {
                let p = (zi - m).exp() / denom;
                mean.axpy(p, d, 1.0);
                if let Some(h) = hess.as_deref_mut() {
                    h.ger(p, d, d, 1.0);
                }
            }
            *gradient -= &mean;
            if let Some(h) = hess.as_deref_mut() {
                h.ger(-1.0, &mean, &mean, 1.0);
            }
        }
        if let Some(p) = prior {
            value += p.add(y, gradient, hess);
        }
        value
    }

    /// Projected Newton (Bertsekas 1982) on `y ≥ 0`: Newton steps on the variables not held at
    /// their bound (ε-active set: `y_j ≤ ε` with `∂f/∂y_j > 0`), scaled gradient steps on the
    /// others, a projected Armijo line search, and the stopping test
    /// `‖y − max(0, y − ∇f)‖∞ ≤ tol`.
    pub fn solve_projected_newton(&self, tol: f64, max_iterations: usize) -> WeightUpdate {
        self.solve_projected_newton_with(None, tol, max_iterations)
    }

    /// [`Self::solve_projected_newton`] on the objective with an optional [`SmoothnessPrior`]
    /// (`objective` then includes the prior).
    pub fn solve_projected_newton_with(
        &self,
        prior: Option<&SmoothnessPrior>,
        tol: f64,
        max_iterations: usize,
    ) -> WeightUpdate {
        let n = self.dim();
        let mut y = self.w.map(|x| x.max(0.0));
        let mut g = DVector::zeros(n);
        let mut h = DMatrix::zeros(n, n);
        let mut trial_g = DVector::zeros(n);
        let mut f = self.evaluate_with(prior, &y, &mut g, Some(&mut h));
        let projected_gradient = |y: &DVector<f64>, g: &DVector<f64>| {
            y.iter()
                .zip(g.iter())
                .map(|(yj, gj)| (yj - (yj - gj).max(0.0)).abs())
                .fold(0.0, f64::max)
        };
        for iteration in 0..max_iterations {
            let pg = projected_gradient(&y, &g);
            if !f.is_finite() {
                return WeightUpdate {
                    weights: y,
                    objective: f,
                    status: SubproblemStatus::NumericalFailure,
                    iterations: iteration,
                };
            }
            if pg <= tol {
                return WeightUpdate {
                    weights: y,
                    objective: f,
                    status: SubproblemStatus::Solved,
                    iterations: iteration,
                };
            }
            let eps = pg.min(1e-3);
            let active: Vec<bool> = (0..n).map(|j| y[j] <= eps && g[j] > 0.0).collect();
            let free: Vec<usize> = (0..n).filter(|&j| !active[j]).collect();
            let mut d = DVector::zeros(n);
            if !free.is_empty() {
                let hff = DMatrix::from_fn(free.len(), free.len(), |a, b| h[(free[a], free[b])]);
                let gf = DVector::from_iterator(free.len(), free.iter().map(|&j| -g[j]));
                let step = match hff.clone().cholesky() {
                    Some(ch) => ch.solve(&gf),
                    None => {
                        // regularise a numerically indefinite Hessian
                        let shift = 1e-12 * (1.0 + hff.amax());
                        match (hff + DMatrix::identity(free.len(), free.len()) * shift).cholesky() {
                            Some(ch) => ch.solve(&gf),
                            None => gf,
                        }
                    }
                };
                for (a, &j) in free.iter().enumerate() {
                    d[j] = step[a];
                }
            }
            for j in 0..n {
                if active[j] {
                    d[j] = -g[j] / h[(j, j)].max(self.beta);
                }
            }
            // projected Armijo search
            let mut alpha = 1.0;
            let mut accepted = false;
            for _ in 0..60 {
                let trial = (&y + &d * alpha).map(|x| x.max(0.0));
                let decrease: f64 = (0..n)
                    .map(|j| {
                        if active[j] {
                            g[j] * (y[j] - trial[j])
                        } else {
                            -alpha * g[j] * d[j]
                        }
                    })
                    .sum();
                let ft = self.evaluate_with(prior, &trial, &mut trial_g, None);
                if ft.is_finite() && f - ft >= 1e-4 * decrease.max(0.0) && ft <= f {
                    y = trial;
                    accepted = true;
                    break;
                }
                alpha *= 0.5;
            }
            if !accepted {
                // no further decrease is possible at double precision
                let status = if projected_gradient(&y, &g) <= tol.sqrt() {
                    SubproblemStatus::Solved
                } else {
                    SubproblemStatus::MaxIterations
                };
                return WeightUpdate {
                    weights: y,
                    objective: f,
                    status,
                    iterations: iteration,
                };
            }
            f = self.evaluate_with(prior, &y, &mut g, Some(&mut h));
        }
        WeightUpdate {
            weights: y,
            objective: f,
            status: SubproblemStatus::MaxIterations,
            iterations: max_iterations,
        }
    }

    /// The same problem as an exponential-cone program, solved by Clarabel (interior point):
    /// `min β/2‖y − w‖² + Σ_d t_d` s.t. `Σ_{j ∈ {0} ∪ S_d} u_dj ≤ 1`,
    /// `(z_dj − t_d, 1, u_dj) ∈ K_exp` (i.e. `e^{z_dj − t_d} ≤ u_dj`) with `z_d0 = 0`,
    /// `z_di = −yᵀD_di`, and `y ≥ 0`.
    pub fn solve_exponential_cone(&self) -> WeightUpdate {
        let n = self.dim();
        let groups: Vec<&Vec<DVector<f64>>> =
            self.differences.iter().filter(|g| !g.is_empty()).collect();
        let n_t = groups.len();
        let n_u: usize = groups.iter().map(|g| g.len() + 1).sum();
        let nvar = n + n_t + n_u;
        // rows: y ≥ 0 (n), Σu ≤ 1 (n_t) as nonnegative; then 3 rows per exponential cone
        let (mut ri, mut ci, mut vals) = (Vec::new(), Vec::new(), Vec::new());
        let mut b = Vec::new();
        let mut row = 0;
        for j in 0..n {
            ri.push(row);
            ci.push(j);
            vals.push(-1.0);
            b.push(0.0);
            row += 1;
        }
        let mut u_index = n + n_t;
        let mut u_start = Vec::new();
        for g in &groups {
            u_start.push(u_index);
            for k in 0..=g.len() {
                ri.push(row);
                ci.push(u_index + k);
                vals.push(1.0);
            }
            b.push(1.0);
            row += 1;
            u_index += g.len() + 1;
        }
        let mut cones: Vec<SupportedConeT<f64>> = vec![NonnegativeConeT(n + n_t)];
        for (d, g) in groups.iter().enumerate() {
            let t = n + d;
            for k in 0..=g.len() {
                // s1 = z − t = −(D·y) − t  → A row (D, +1), b 0
                if k > 0 {
                    for (j, &dj) in g[k - 1].iter().enumerate() {
                        if dj != 0.0 {
                            ri.push(row);
                            ci.push(j);
                            vals.push(dj);
                        }
                    }
                }
                ri.push(row);
                ci.push(t);
                vals.push(1.0);
                b.push(0.0);
                // s2 = 1
                b.push(1.0);
                // s3 = u → A row −e_u
                ri.push(row + 2);
                ci.push(u_start[d] + k);
                vals.push(-1.0);
                b.push(0.0);
                row += 3;
                cones.push(ExponentialConeT());
            }
        }
        let a = CscMatrix::new_from_triplets(row, nvar, ri, ci, vals);
        let p = CscMatrix::new_from_triplets(
            n + n_t + n_u,
            nvar,
            (0..n).collect(),
            (0..n).collect(),
            vec![self.beta; n],
        );
        let mut q = vec![0.0; nvar];
        for j in 0..n {
            q[j] = -self.beta * self.w[j];
        }
        for d in 0..n_t {
            q[n + d] = 1.0;
        }
        let settings = DefaultSettings {
            verbose: false,
            tol_gap_abs: 1e-10,
            tol_gap_rel: 1e-10,
            tol_feas: 1e-10,
            max_iter: 500,
            ..DefaultSettings::default()
        };
        let failure = |iterations| WeightUpdate {
            weights: self.w.clone(),
            objective: f64::NAN,
            status: SubproblemStatus::NumericalFailure,
            iterations,
        };
        let Ok(mut solver) = DefaultSolver::new(&p, &q, &a, &b, &cones, settings) else {
            return failure(0);
        };
        solver.solve();
        let sol = &solver.solution;
        let status = match sol.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => SubproblemStatus::Solved,
            SolverStatus::MaxIterations => SubproblemStatus::MaxIterations,
            _ => return failure(sol.iterations as usize),
        };
        let y = DVector::from_iterator(n, sol.x[..n].iter().map(|v| v.max(0.0)));
        let mut g = DVector::zeros(n);
        let objective = self.evaluate(&y, &mut g, None);
        WeightUpdate {
            weights: y,
            objective,
            status,
            iterations: sol.iterations as usize,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn problem() -> WeightUpdateProblem {
        // 3 windows × 2 features, two demonstrations with two samples each
        let d = |v: [f64; 6]| DVector::from_row_slice(&v);
        WeightUpdateProblem {
            w: d([0.5, 0.2, 0.1, 0.4, 0.3, 0.3]),
            beta: 1e-3,
            differences: vec![
                vec![
                    d([0.3, -0.2, 0.5, 0.1, -0.4, 0.2]),
                    d([-0.1, 0.4, 0.2, -0.3, 0.6, 0.1]),
                ],
                vec![
                    d([0.2, 0.1, -0.5, 0.4, 0.3, -0.2]),
                    d([0.6, -0.3, 0.1, 0.2, -0.1, 0.5]),
                ],
            ],
        }
    }

    #[test]
    fn smoothness_prior_gradient_and_hessian_match_finite_differences() {
        let p = problem();
        let prior = SmoothnessPrior {
            strength: 2.5,
            n_features: 2,
        };
        let y = DVector::from_row_slice(&[0.4, 0.3, 0.2, 0.5, 0.1, 0.35]);
        let mut g = DVector::zeros(6);
        let mut h = DMatrix::zeros(6, 6);
        let f = p.evaluate_with(Some(&prior), &y, &mut g, Some(&mut h));
        let mut g0 = DVector::zeros(6);
        let f0 = p.evaluate(&y, &mut g0, None);
        // the prior's value: (λ/2) Σ over neighbouring windows of ‖y_s − y_{s−1}‖²
        let rough = (0.2f64 - 0.4).powi(2)
            + (0.5f64 - 0.3).powi(2)
            + (0.1f64 - 0.2).powi(2)
            + (0.35f64 - 0.5).powi(2);
        assert!((f - f0 - 0.5 * 2.5 * rough).abs() < 1e-12);
        let eps = 1e-6;
        let mut scratch = DVector::zeros(6);
        for j in 0..6 {
            let mut yp = y.clone();
            yp[j] += eps;
            let mut ym = y.clone();
            ym[j] -= eps;
            let fd = (p.evaluate_with(Some(&prior), &yp, &mut scratch, None)
                - p.evaluate_with(Some(&prior), &ym, &mut scratch, None))
                / (2.0 * eps);
            assert!((fd - g[j]).abs() < 1e-6, "gradient {j}: {fd} vs {}", g[j]);
            let mut gp = DVector::zeros(6);
            let mut gm = DVector::zeros(6);
            p.evaluate_with(Some(&prior), &yp, &mut gp, None);
            p.evaluate_with(Some(&prior), &ym, &mut gm, None);
            for i in 0..6 {
                let fd = (gp[i] - gm[i]) / (2.0 * eps);
                assert!((fd - h[(i, j)]).abs() < 1e-5, "hessian ({i},{j})");
            }
        }
    }

    #[test]
    fn a_strong_smoothness_prior_flattens_the_update_across_windows() {
        let p = problem();
        let roughness = |y: &DVector<f64>| (2..6).map(|j| (y[j] - y[j - 2]).powi(2)).sum::<f64>();
        let free = p.solve_projected_newton(1e-10, 500);
        let smooth = p.solve_projected_newton_with(
            Some(&SmoothnessPrior {
                strength: 1e3,
                n_features: 2,
            }),
            1e-10,
            500,
        );
        assert_eq!(free.status, SubproblemStatus::Solved);
        assert_eq!(smooth.status, SubproblemStatus::Solved);
        assert!(roughness(&free.weights) > 1e-2, "{}", free.weights);
        assert!(
            roughness(&smooth.weights) < 1e-3 * roughness(&free.weights),
            "{} vs {}",
            smooth.weights,
            free.weights
        );
    }
}
