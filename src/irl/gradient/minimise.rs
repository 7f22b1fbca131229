//! The projected Levenberg–Marquardt iteration on `merit + prior`, one stage from a starting
//! schedule, and the two stages (fixed weights, then time-varying along the λ path) that the
//! held-out and K-fold selections and the final fit run (the approximate leave-one-out selection
//! runs its own path of stages); the history entries they record.

use super::fit::{normalise, spread, Fit, Predictions};
use super::prior::Prior;
use super::GradientIrl;
use crate::error::IrlError;
use crate::irl::{IrlIteration, IterationKind, StopReason};
use nalgebra::{DMatrix, DVector};
use std::time::Instant;

/// Where the history entries of a stage go and how they are marked.
pub(super) struct Record<'h, 'o> {
    pub(super) start: Instant,
    pub(super) history: &'h mut Vec<IrlIteration>,
    pub(super) observer: &'o mut dyn FnMut(&IrlIteration),
    /// Solves of earlier fits of the same call (a validation fit's), added to the entries'.
    pub(super) offset: usize,
    pub(super) selection: bool,
}

impl Record<'_, '_> {
    pub(super) fn push(
        &mut self,
        fit: &Fit,
        merit: f64,
        step: f64,
        accepted: bool,
        kind: IterationKind,
    ) {
        self.push_step(fit, merit, step, accepted, kind, 0);
    }

    /// [`Record::push`] of an entry whose step left out `sensitivity_failures` demonstrations.
    pub(super) fn push_step(
        &mut self,
        fit: &Fit,
        merit: f64,
        step: f64,
        accepted: bool,
        kind: IterationKind,
        sensitivity_failures: usize,
    ) {
        let entry = IrlIteration {
            merit,
            step,
            accepted,
            ocp_solves: self.offset + fit.solves,
            time_s: self.start.elapsed().as_secs_f64(),
            n_windows: fit.n_windows,
            kind,
            selection: self.selection,
            sensitivity_failures,
        };
        (self.observer)(&entry);
        self.history.push(entry);
    }
}

impl GradientIrl {
    /// Projected Levenberg–Marquardt on `merit + prior` from `w` (whose predictions are
    /// `current`), at most `max_iterations` iterations: the final weights, their predictions
    /// and why it stopped.
    pub(super) fn minimise(
        &self,
        fit: &mut Fit,
        mut w: DVector<f64>,
        mut current: Predictions,
        prior: &Prior,
        max_iterations: usize,
        record: &mut Record,
    ) -> (DVector<f64>, Predictions, StopReason) {
        let set = &self.settings;
        let nf = fit.scale.len();
        let n = w.len();
        let n_windows = fit.n_windows;
        let objective = |pred: &Predictions, w: &DVector<f64>| pred.merit + prior.value(w, nf);
        let mut lambda = fit
            .start_dampings
            .pop_front()
            .unwrap_or(set.initial_damping);
        let mut stop = StopReason::MaxIterations;
        for _ in 0..max_iterations {
            // the problems hold the weights of `current` (the last accepted prediction)
            fit.set_weights(&w);
            let (mut g, mut gn, skipped) = fit.derivatives(&current, &set.sensitivity);
            if skipped == fit.demos.len() {
                // no demonstration's sensitivities: no step direction (a zero gradient here
                // is not stationarity)
                record.push_step(fit, current.merit, 0.0, false, IterationKind::Step, skipped);
                stop = StopReason::NoAcceptedStep;
                break;
            }
            let (_, gs, hs) = prior.terms(&w, nf);
            g += gs;
            gn += hs;
            let f0 = objective(&current, &w);
            // free weights: not at the bound with the gradient pushing below it
            let free: Vec<usize> = (0..n).filter(|&j| w[j] > 0.0 || g[j] < 0.0).collect();
            let projected = free.iter().fold(0.0f64, |m, &j| m.max(g[j].abs()));
            if projected * w.amax() <= set.gradient_tolerance * f0.max(f64::MIN_POSITIVE) {
                stop = StopReason::Stationary;
                break;
            }
            let mut accepted = None;
            let mut tried = 0.0;
            for _ in 0..set.max_step_trials {
                let m = free.len();
                let diag_scale = free.iter().fold(0.0f64, |s, &j| s.max(gn[(j, j)]));
                let mut a = DMatrix::zeros(m, m);
                let mut b = DVector::zeros(m);
                for (p, &i) in free.iter().enumerate() {
                    b[p] = -g[i];
                    for (q, &j) in free.iter().enumerate() {
                        a[(p, q)] = gn[(i, j)];
                    }
                    a[(p, p)] += lambda * (gn[(i, i)] + 1e-9 * diag_scale.max(1e-300));
                }
                let Some(delta) = a.cholesky().map(|c| c.solve(&b)) else {
                    lambda *= set.damping_increase;
                    continue;
                };
                let mut trial = w.clone();
                for (p, &i) in free.iter().enumerate() {
                    trial[i] = (trial[i] + delta[p]).max(0.0);
                }
                normalise(&mut trial, n_windows);
                tried = lambda;
                if let Some(pred) = fit.predict(&trial, Some(&current.solutions)) {
                    if objective(&pred, &trial) < f0 {
                        accepted = Some((trial, pred));
                        break;
                    }
                }
                lambda *= set.damping_increase;
            }
            let Some((trial, pred)) = accepted else {
                record.push_step(
                    fit,
                    current.merit,
                    tried,
                    false,
                    IterationKind::Step,
                    skipped,
                );
                stop = StopReason::NoAcceptedStep;
                break;
            };
            let f1 = objective(&pred, &trial);
            let decrease = (f0 - f1) / f0.max(f64::MIN_POSITIVE);
            w = trial;
            current = pred;
            record.push_step(
                fit,
                current.merit,
                lambda,
                true,
                IterationKind::Step,
                skipped,
            );
            lambda *= set.damping_decrease;
            let tolerance = set
                .merit_tolerance
                .max(set.demonstration_tolerance / fit.demos.len().max(1) as f64);
            if decrease < tolerance {
                stop = StopReason::MeritTolerance;
                break;
            }
        }
        fit.end_dampings.push(lambda);
        (w, current, stop)
    }

    /// A stage from `w0`: its cold prediction (recorded as the initial entry; an error when a
    /// solve does not converge) then [`GradientIrl::minimise`](super::GradientIrl::minimise) on `merit + prior` at the fit's
    /// current N_w, at most `max_iterations` iterations.
    pub(super) fn stage_from(
        &self,
        fit: &mut Fit,
        w0: DVector<f64>,
        prior: &Prior,
        max_iterations: usize,
        record: &mut Record,
    ) -> Result<(DVector<f64>, Predictions, StopReason), IrlError> {
        let Some(first) = fit.predict(&w0, None) else {
            return Err(IrlError::InitialPrediction {
                demo: fit.demos[0].id.clone(),
                status: "a prediction of the initial weights did not converge".into(),
            });
        };
        record.push(fit, first.merit, 0.0, true, IterationKind::Initial);
        Ok(self.minimise(fit, w0, first, prior, max_iterations, record))
    }

    /// The prior of strength λ toward the fixed weights `w1` (merit `m1`) in `n_windows`
    /// windows (module documentation).
    pub(super) fn shrinkage_prior(
        &self,
        w1: &DVector<f64>,
        m1: f64,
        n_windows: usize,
        lambda: f64,
    ) -> Prior {
        let norm = w1.norm_squared().max(f64::MIN_POSITIVE);
        let ridge = lambda * m1 / norm;
        Prior {
            reference: Some(spread(w1, n_windows)),
            ridge,
            roughness: ridge * self.settings.length_scale.powi(2),
            smoothness: self.settings.smoothness,
        }
    }

    /// Stage 1 (fixed weights from `w1`) then, for each λ of `path` in turn (each from the
    /// previous one's weights), stage 2 at `target` windows, its first λ starting from `hint`
    /// instead of the fixed weights when that is lower in objective (one prediction). Returns
    /// the fixed weights with their merit and stop reason, and per λ the time-varying weights
    /// and stop reason.
    #[allow(clippy::type_complexity, clippy::too_many_arguments)]
    pub(super) fn stages(
        &self,
        fit: &mut Fit,
        w1: DVector<f64>,
        target: usize,
        path: &[f64],
        path_iterations: usize,
        hint: Option<&DVector<f64>>,
        record: &mut Record,
    ) -> Result<
        (
            DVector<f64>,
            f64,
            StopReason,
            Vec<(f64, DVector<f64>, StopReason)>,
        ),
        IrlError,
    > {
        let set = &self.settings;
        fit.n_windows = 1;
        let (w1, fixed, stop1) =
            self.stage_from(fit, w1, &Prior::plain(0.0), set.max_iterations, record)?;
        let m1 = fixed.merit;
        let mut out = Vec::new();
        if target > 1 && !path.is_empty() {
            fit.n_windows = target;
            let mut w = spread(&w1, target);
            let mut current = fixed;
            if let (Some(h), Some(&first_lambda)) = (hint, path.first()) {
                let prior = self.shrinkage_prior(&w1, m1, target, first_lambda);
                let nf = fit.scale.len();
                if let Some(pred) = fit.predict(h, Some(&current.solutions)) {
                    // the fixed weights sit at the prior's reference: objective m1
                    if pred.merit + prior.value(h, nf) < m1 {
                        w = h.clone();
                        current = pred;
                    }
                }
            }
            for &lambda in path {
                let prior = self.shrinkage_prior(&w1, m1, target, lambda);
                let (wl, pred, stop) =
                    self.minimise(fit, w, current, &prior, path_iterations, record);
                out.push((lambda, wl.clone(), stop));
                w = wl;
                current = pred;
            }
        }
        Ok((w1, m1, stop1, out))
    }
}
