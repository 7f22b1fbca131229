//! One fit's demonstrations, problems and solver: the predictions of a weight vector (solved in
//! parallel), the merit's residuals and their Jacobians in the scaled weights from the solution
//! sensitivities, and the normal equations `(2Jᵀr, 2JᵀJ)` they give.

use super::settings::VelocityWeight;
use crate::cost::WeightSchedule;
use crate::irl::demonstration::{weighted_merit, Demonstration};
use crate::ocp::sensitivity::{SensitivitySettings, SolutionSensitivity};
use crate::ocp::{OcpProblem, OcpSolution, OcpSolver, SolveStatus, Trajectory};
use nalgebra::{DMatrix, DVector};

/// The predictions of one weight vector.
#[derive(Clone)]
pub(super) struct Predictions {
    pub(super) solutions: Vec<OcpSolution>,
    /// The data merit (without the prior).
    pub(super) merit: f64,
}

/// A fit in progress: its demonstrations and their problems (whose weights each prediction
/// sets), the solver, the feature scales `c_i` of the scaled weights, the current window count
/// N_w, the OCP solves so far, and the Levenberg–Marquardt dampings handed between stages.
pub(super) struct Fit<'a> {
    pub(super) demos: Vec<&'a Demonstration>,
    pub(super) problems: Vec<&'a mut OcpProblem>,
    pub(super) solver: &'a dyn OcpSolver,
    /// [`GradientIrlSettings::trial_iterations`](super::GradientIrlSettings::trial_iterations): the iteration cap of warm-started
    /// predictions (0: none).
    pub(super) trial_iterations: usize,
    pub(super) scale: Vec<f64>,
    pub(super) n_windows: usize,
    pub(super) names: Vec<String>,
    pub(super) solves: usize,
    /// [`GradientIrlSettings::velocity_weight`](super::GradientIrlSettings::velocity_weight).
    pub(super) velocity_weight: VelocityWeight,
    /// The damping μ each next [`GradientIrl::minimise`](super::GradientIrl::minimise) starts from, front first
    /// ([`GradientIrlSettings::initial_damping`](super::GradientIrlSettings::initial_damping) once empty): the final fit's stages start
    /// where the held-out validation's ended.
    pub(super) start_dampings: std::collections::VecDeque<f64>,
    /// The damping μ each [`GradientIrl::minimise`](super::GradientIrl::minimise) of this fit ended with (the one its next
    /// iteration would have tried first), in order.
    pub(super) end_dampings: Vec<f64>,
}

/// The schedule of scaled weights `w̃` (window-major, `n_windows` × `scale.len()`): raw
/// weights `W_si = w̃_si / c_i`.
pub(super) fn schedule_of(
    names: &[String],
    scale: &[f64],
    w: &DVector<f64>,
    n_windows: usize,
) -> WeightSchedule {
    let nf = scale.len();
    WeightSchedule {
        features: names.to_vec(),
        windows: (0..n_windows)
            .map(|s| (0..nf).map(|i| w[s * nf + i] / scale[i]).collect())
            .collect(),
    }
}

impl Fit<'_> {
    pub(super) fn schedule(&self, w: &DVector<f64>) -> WeightSchedule {
        schedule_of(&self.names, &self.scale, w, self.n_windows)
    }

    /// Every demonstration's prediction under `w` (warm-started from `warm`, else cold), the
    /// demonstrations solved in parallel (rayon; the result does not depend on the thread
    /// count); None if a solve does not converge.
    ///
    /// A solve that does not converge decides the outcome, so the demonstrations after the
    /// first one that fails (in demonstration order) are not solved once that failure is
    /// known: those before it always are, so the first failure found is the same on any
    /// number of threads. [`Fit::solves`] counts the solves up to and including that first
    /// failure (all D when none fails) — what one thread runs; on more threads a few later
    /// ones may have started before the failure was known and are not counted.
    pub(super) fn predict(
        &mut self,
        w: &DVector<f64>,
        warm: Option<&[OcpSolution]>,
    ) -> Option<Predictions> {
        use rayon::prelude::*;
        let schedule = self.schedule(w);
        // a warm-started prediction is a try whose failure the caller handles: capped
        let capped = match warm {
            Some(_) if self.trial_iterations > 0 => self
                .solver
                .with_max_iterations_at_most(self.trial_iterations),
            _ => None,
        };
        let solver: &dyn OcpSolver = capped.as_deref().unwrap_or(self.solver);
        let velocity_weight = self.velocity_weight;
        // the lowest index of a demonstration whose solve failed (usize::MAX: none so far)
        let first_failure = std::sync::atomic::AtomicUsize::new(usize::MAX);
        let solved: Vec<Option<(OcpSolution, f64)>> = self
            .problems
            .par_iter_mut()
            .zip(self.demos.par_iter())
            .enumerate()
            .map(|(d, (problem, demo))| {
                problem.weights = schedule.clone();
                if d > first_failure.load(std::sync::atomic::Ordering::Relaxed) {
                    return None; // an earlier demonstration's failure decides the outcome
                }
                let start: Option<&Trajectory> = warm.map(|w| &w[d].trajectory);
                let solution = solver.solve(problem, start, &mut |_| {});
                let converged = (solution.status == SolveStatus::Converged).then(|| {
                    let m = weighted_merit(demo, &solution.trajectory, velocity_weight.of(problem));
                    (solution, m)
                });
                if converged.is_none() {
                    first_failure.fetch_min(d, std::sync::atomic::Ordering::Relaxed);
                }
                converged
            })
            .collect();
        let first_failure = first_failure.into_inner();
        if first_failure != usize::MAX {
            self.solves += first_failure + 1;
            return None;
        }
        self.solves += solved.len();
        let mut solutions = Vec::with_capacity(solved.len());
        let mut total = 0.0;
        for s in solved {
            let (solution, m) = s?;
            total += m;
            solutions.push(solution);
        }
        Some(Predictions {
            solutions,
            merit: total / self.demos.len() as f64,
        })
    }

    /// Gradient and Gauss–Newton matrix of the data merit in w̃ at the predictions (the
    /// problems' weights are those of the predictions), the demonstrations' terms computed in
    /// parallel and summed in order. Demonstrations whose sensitivities cannot be computed are
    /// left out (counted in the second value).
    pub(super) fn derivatives(
        &self,
        pred: &Predictions,
        settings: &SensitivitySettings,
    ) -> (DVector<f64>, DMatrix<f64>, usize) {
        use rayon::prelude::*;
        let n = self.n_windows * self.scale.len();
        let terms: Vec<Option<(DVector<f64>, DMatrix<f64>)>> = self
            .residuals(pred, settings)
            .into_par_iter()
            .map(|t| t.map(|(r, jac)| doubled_normal_equations(&r, &jac)))
            .collect();
        let mut g = DVector::zeros(n);
        let mut gn = DMatrix::zeros(n, n);
        let mut skipped = 0;
        for t in terms {
            match t {
                Some((gd, gnd)) => {
                    g += gd;
                    gn += gnd;
                }
                None => skipped += 1,
            }
        }
        (g, gn, skipped)
    }

    /// Per demonstration d, its weighted residual `r_d = S_d (x*_d − x_d)/√(D T_d)` (flattened
    /// over knots and (q, v); `S_d`: 1 on the positions, √β_d on the velocities) and its Jacobian `J_d = ∂r_d/∂w̃` at the predictions (the problems'
    /// weights are those of the predictions); None where the sensitivities cannot be computed.
    /// Computed in parallel over the demonstrations.
    pub(super) fn residuals(
        &self,
        pred: &Predictions,
        settings: &SensitivitySettings,
    ) -> Vec<Option<(DVector<f64>, DMatrix<f64>)>> {
        use rayon::prelude::*;
        let nf = self.scale.len();
        let n = self.n_windows * nf;
        let dcount = self.demos.len() as f64;
        pred.solutions
            .par_iter()
            .enumerate()
            .map(|(d, sol)| {
                let problem = &*self.problems[d];
                let sens = SolutionSensitivity::new(problem, sol, settings).ok()?;
                let demo = self.demos[d];
                let nqv = demo.states[0].len();
                let weight = 1.0 / (dcount * demo.horizon().max(1) as f64).sqrt();
                // the rows of (q, v): 1 for the positions, √β for the velocities
                let beta = self.velocity_weight.of(problem);
                let (q_weight, v_weight) = (weight, weight * beta.sqrt());
                let row_weight = move |i: usize| if i < nqv / 2 { q_weight } else { v_weight };
                // r (flattened over knots and (q, v)) and its Jacobian in w̃
                let r: Vec<f64> = sol
                    .trajectory
                    .xs
                    .iter()
                    .zip(&demo.states)
                    .flat_map(|(x, xd)| (0..nqv).map(move |i| row_weight(i) * (x[i] - xd[i])))
                    .collect();
                // ∂x/∂w̃ = ∂x/∂W / c
                let mut jac = sens.weight_state_tangents(nqv).ok()?;
                debug_assert_eq!((jac.nrows(), jac.ncols()), (r.len(), n));
                for (col, mut column) in jac.column_iter_mut().enumerate() {
                    column *= weight / self.scale[col % nf];
                }
                if beta != 1.0 {
                    let root = beta.sqrt();
                    for (row, mut line) in jac.row_iter_mut().enumerate() {
                        if row % nqv >= nqv / 2 {
                            line *= root;
                        }
                    }
                }
                Some((DVector::from_vec(r), jac))
            })
            .collect()
    }

    /// Sets every problem's weights to those of `w`.
    pub(super) fn set_weights(&mut self, w: &DVector<f64>) {
        let schedule = self.schedule(w);
        for p in self.problems.iter_mut() {
            p.weights = schedule.clone();
        }
    }
}

/// Column blocks of [`doubled_normal_equations`]'s Gram matrix.
pub(super) const GRAM_BLOCKS: usize = 4;

/// `(2Jᵀr, 2JᵀJ)`, the gradient and Gauss–Newton matrix of `‖r‖²` for the residual `r` and
/// its Jacobian `J` (rows × n). `2JᵀJ` is symmetric, so its upper block triangle is computed —
/// [`GRAM_BLOCKS`] column blocks, block b's columns against the columns up to its end — and
/// mirrored: about 5/8 of the full product's work. Doubling is exact and an entry and its
/// mirror are the same products (`(2a)·b = (2b)·a`), and each block runs through the same
/// matrix-multiply kernel as the full product (nalgebra hands both to `matrixmultiply` when
/// every dimension exceeds 5; blocks only then), whose every entry is the same sequence of
/// operations over the rows of `J` wherever it lies: so the bits of `2·(Jᵀr)` and `2·(JᵀJ)`
/// computed whole.
pub(super) fn doubled_normal_equations(
    r: &DVector<f64>,
    jac: &DMatrix<f64>,
) -> (DVector<f64>, DMatrix<f64>) {
    let mut jt = jac.transpose();
    jt *= 2.0;
    let g = &jt * r;
    let n = jac.ncols();
    let width = n.div_ceil(GRAM_BLOCKS);
    if !gram_in_blocks(jac.nrows(), n) {
        let h = &jt * jac;
        return (g, h);
    }
    let mut h = DMatrix::zeros(n, n);
    for c0 in (0..n).step_by(width) {
        let c1 = (c0 + width).min(n);
        // rows 0…c1 of the columns c0…c1 (the diagonal block whole), and their mirror left of
        // the diagonal block
        let block = jt.rows(0, c1) * jac.columns(c0, c1 - c0);
        h.view_mut((0, c0), (c1, c1 - c0)).copy_from(&block);
        h.view_mut((c0, 0), (c1 - c0, c0))
            .copy_from(&block.rows(0, c0).transpose());
    }
    (g, h)
}

/// Whether [`doubled_normal_equations`] splits the Gram matrix of a `rows × n` Jacobian into
/// column blocks: only when every product dimension exceeds 5 (below that nalgebra runs its own
/// loops, not matrixmultiply, so blocks would not keep the bits); the last block is the
/// narrowest.
pub(super) fn gram_in_blocks(rows: usize, n: usize) -> bool {
    const SMALL: usize = 5;
    let width = n.div_ceil(GRAM_BLOCKS);
    rows > SMALL && width > SMALL && n - (n - 1) / width * width > SMALL
}

/// Rescales `w` to `Σ w = n_windows` (the DOC is invariant to a common factor).
pub(super) fn normalise(w: &mut DVector<f64>, n_windows: usize) {
    let total = w.sum();
    if total > 0.0 {
        *w *= n_windows as f64 / total;
    }
}

/// The fixed (one-window) weights `w1` repeated in `n_windows` windows: the same schedule.
pub(super) fn spread(w1: &DVector<f64>, n_windows: usize) -> DVector<f64> {
    let nf = w1.len();
    DVector::from_fn(n_windows * nf, |j, _| w1[j % nf])
}
