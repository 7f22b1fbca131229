//! Minimum-jerk baseline (Flash & Hogan 1985, "The coordination of arm movements: an
//! experimentally confirmed mathematical model", J. Neurosci. 5(7)): the hand moves on a straight
//! line from `p_0` to `p_f` with the minimum-jerk profile
//!
//! ```text
//! p(t) = p_0 + (p_f − p_0)·s(t/D),   s(τ) = 10τ³ − 15τ⁴ + 6τ⁵,
//! ```
//!
//! starting at the onset at rest. Fitted to the observed hand positions `p_k` (forward kinematics
//! of the observed q, knot k at `t = k·dt`): for each duration `D = T·dt` (T over knots in the
//! search range, T ≥ K) the end point is the linear least-squares solution
//! `p_f − p_0 = Σ s_k (p_k − p_0) / Σ s_k²`; the (p_f, T) of least squared position misfit is the
//! estimate; the target is `p_f`'s constrained coordinate. The completion in joint space follows
//! the predicted hand path by damped Gauss–Newton inverse kinematics knot by knot from the last
//! observed posture (so the elbow keeps its branch); velocities by central differences.

use super::{frame_point, IntentError, Observation, Prediction};
use crate::dynamics::{Data, Model};
use nalgebra::{DMatrix, DVector};

/// The minimum-jerk profile `s(τ) = 10τ³ − 15τ⁴ + 6τ⁵` (τ clamped to [0, 1]).
pub fn profile(tau: f64) -> f64 {
    let t = tau.clamp(0.0, 1.0);
    t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)
}

/// Fits the minimum-jerk hand path (module doc) to `obs`: `frame`/`axis` the constrained
/// coordinate, `horizon_range` the searched T (knots, raised to K). At least 3 samples.
pub fn estimate(
    model: &Model,
    frame: usize,
    axis: usize,
    obs: &Observation,
    horizon_range: (usize, usize),
) -> Result<Prediction, IntentError> {
    let nv = model.nv();
    obs.check(nv, 3)?;
    let k_obs = obs.len();
    let lo = horizon_range.0.max(k_obs);
    if lo > horizon_range.1 {
        return Err(IntentError::HorizonRange {
            reason: format!(
                "{k_obs} samples observed need T ≥ {lo} knots, beyond T_max = {}",
                horizon_range.1
            ),
        });
    }
    let p: Vec<[f64; 3]> = obs.q.iter().map(|q| frame_point(model, frame, q)).collect();
    let p0 = p[0];
    let mut best: Option<(f64, usize, [f64; 3])> = None;
    for t in lo..=horizon_range.1 {
        let s: Vec<f64> = (0..k_obs).map(|k| profile(k as f64 / t as f64)).collect();
        let ss: f64 = s.iter().map(|x| x * x).sum();
        if ss <= 0.0 {
            continue;
        }
        let mut d = [0.0; 3];
        for c in 0..3 {
            d[c] = (0..k_obs).map(|k| s[k] * (p[k][c] - p0[c])).sum::<f64>() / ss;
        }
        let misfit: f64 = (0..k_obs)
            .map(|k| {
                (0..3)
                    .map(|c| (p[k][c] - p0[c] - d[c] * s[k]).powi(2))
                    .sum::<f64>()
            })
            .sum();
        if best.is_none_or(|b| misfit < b.0) {
            best = Some((misfit, t, d));
        }
    }
    let (_, t, d) = best.ok_or_else(|| IntentError::NoFit {
        reason: "the observed hand positions do not move (no minimum-jerk fit)".into(),
    })?;
    let pf = [p0[0] + d[0], p0[1] + d[1], p0[2] + d[2]];
    let mut q = obs.q.clone();
    let mut current = obs.q[k_obs - 1].clone();
    for k in k_obs..=t {
        let s = profile(k as f64 / t as f64);
        let goal = [p0[0] + d[0] * s, p0[1] + d[1] * s, p0[2] + d[2] * s];
        current = inverse_kinematics(model, frame, &goal, &current);
        q.push(current.clone());
    }
    let v = central_velocities(&q, obs.dt, &obs.v);
    Ok(Prediction {
        target: pf[axis],
        target_sigma: f64::NAN,
        horizon: t,
        end_time_s: t as f64 * obs.dt,
        q,
        v,
    })
}

/// Damped Gauss–Newton inverse kinematics of `frame`'s position from `start`, within the joint
/// limits (50 iterations, damping 1e-4, steps capped at 0.1 rad so that near the singular
/// stretched arm the elbow does not jump to the other branch): the closest reachable posture
/// when `goal` is out of reach.
pub fn inverse_kinematics(model: &Model, frame: usize, goal: &[f64; 3], start: &[f64]) -> Vec<f64> {
    let nv = model.nv();
    let (lo, hi) = (model.lower_position_limit(), model.upper_position_limit());
    let mut q = start.to_vec();
    let mut data = Data::<f64>::new(model);
    let mut jac = DMatrix::zeros(6, nv);
    for _ in 0..50 {
        model.forward_kinematics(&mut data, &q);
        let p = model.frame_position(&data, frame);
        let e = DVector::from_iterator(3, (0..3).map(|c| goal[c] - p[c]));
        if e.norm() < 1e-10 {
            break;
        }
        model.frame_jacobian(&data, frame, &mut jac);
        let j = jac.rows(0, 3).into_owned();
        let a = j.transpose() * &j + DMatrix::identity(nv, nv) * 1e-4;
        let Some(dq) = a.lu().solve(&(j.transpose() * e)) else {
            break;
        };
        let scale = (0.1 / dq.amax()).min(1.0);
        for i in 0..nv {
            q[i] = (q[i] + scale * dq[i]).clamp(lo[i], hi[i]);
        }
    }
    q
}

/// Velocities of a posture sequence: the observed ones where given, central differences
/// elsewhere (one-sided at the end).
pub fn central_velocities(q: &[Vec<f64>], dt: f64, observed: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let n = q.len();
    (0..n)
        .map(|k| {
            if let Some(v) = observed.get(k) {
                return v.clone();
            }
            let (a, b) = (k.saturating_sub(1), (k + 1).min(n - 1));
            let h = (b - a).max(1) as f64 * dt;
            q[b].iter().zip(&q[a]).map(|(x, y)| (x - y) / h).collect()
        })
        .collect()
}
