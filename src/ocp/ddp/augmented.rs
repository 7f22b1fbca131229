//! The augmented-Lagrangian (Powell–Hestenes–Rockafellar) terms of the constraints that the DDP
//! recursion does not hold itself: the terminal equalities and the box bounds on states and
//! controls.
//!
//! - Terminal equalities `c(x_T) = 0` (multipliers μ, penalty ρ_e):
//!   `ψ_e = μᵀc + (ρ_e/2)|c|²`, gradient `C_xᵀ μ̃` with the first-order estimate `μ̃ = μ + ρ_e c`,
//!   Hessian `ρ_e C_xᵀC_x + Σ_i μ̃_i ∇²c_i`.
//! - A bound `g ≤ 0` (`g = lb − w` or `w − ub` for a state or control entry `w`; multiplier
//!   ν ≥ 0, penalty ρ_b): `ψ_b = (max(0, ν + ρ_b g)² − ν²)/(2ρ_b)`, gradient `ν̃ ∂g/∂w` with
//!   `ν̃ = max(0, ν + ρ_b g)`, Hessian `ρ_b` where `ν + ρ_b g > 0` (else 0). The bounds are linear,
//!   so this piecewise-quadratic term and its derivatives are exact.
//!
//! Updates after an inner solve: `μ ← μ̃`, `ν ← ν̃`. In the sign convention of
//! [`crate::ocp::Multipliers`] the multiplier of an entry is `ν̃_upper − ν̃_lower`.

use nalgebra::{DMatrix, DVector};

/// PHR term of one entry `w` with box `[lo, hi]` (infinite sides absent), multipliers
/// `(n_lo, n_hi) ≥ 0` and penalty `rho`: returns `(ψ, ∂ψ/∂w, ∂²ψ/∂w²)`.
#[inline]
fn box_term(w: f64, lo: f64, hi: f64, n_lo: f64, n_hi: f64, rho: f64) -> (f64, f64, f64) {
    let (mut value, mut grad, mut hess) = (0.0, 0.0, 0.0);
    if lo.is_finite() {
        let t = n_lo + rho * (lo - w);
        if t > 0.0 {
            value += (t * t - n_lo * n_lo) / (2.0 * rho);
            grad -= t;
            hess += rho;
        } else {
            value -= n_lo * n_lo / (2.0 * rho);
        }
    }
    if hi.is_finite() {
        let t = n_hi + rho * (w - hi);
        if t > 0.0 {
            value += (t * t - n_hi * n_hi) / (2.0 * rho);
            grad += t;
            hess += rho;
        } else {
            value -= n_hi * n_hi / (2.0 * rho);
        }
    }
    (value, grad, hess)
}

/// Sides of a box active in the PHR term at `z`: bit 0 lower (`ν_lo + ρ(lo − z) > 0`), bit 1
/// upper (`ν_hi + ρ(z − hi) > 0`).
#[inline]
fn box_sides(z: f64, lo: f64, hi: f64, n_lo: f64, n_hi: f64, rho: f64) -> u8 {
    let mut sides = 0;
    if lo.is_finite() && n_lo + rho * (lo - z) > 0.0 {
        sides |= 1;
    }
    if hi.is_finite() && n_hi + rho * (z - hi) > 0.0 {
        sides |= 2;
    }
    sides
}

/// The quadratic pieces of the PHR term for the active `sides`, expanded at `w`: their
/// `(∂/∂w, ∂²/∂w²)`, `((ν + ρ g(w)) ∂g/∂w, ρ)` summed over the sides.
#[inline]
fn box_piece(w: f64, sides: u8, lo: f64, hi: f64, n_lo: f64, n_hi: f64, rho: f64) -> (f64, f64) {
    let (mut grad, mut hess) = (0.0, 0.0);
    if sides & 1 != 0 {
        grad -= n_lo + rho * (lo - w);
        hess += rho;
    }
    if sides & 2 != 0 {
        grad += n_hi + rho * (w - hi);
        hess += rho;
    }
    (grad, hess)
}

/// Violation and complementarity of one boxed entry under the first-order multiplier estimates:
/// `max(|min(lo − w … )|)`, i.e. `max_side |min(−g, ν̃)|` (0 iff feasible with ν̃·g = 0).
#[inline]
fn box_measure(w: f64, lo: f64, hi: f64, n_lo: f64, n_hi: f64, rho: f64) -> f64 {
    let mut m: f64 = 0.0;
    if lo.is_finite() {
        let g = lo - w;
        let nt = (n_lo + rho * g).max(0.0);
        m = m.max((-g).min(nt).abs());
    }
    if hi.is_finite() {
        let g = w - hi;
        let nt = (n_hi + rho * g).max(0.0);
        m = m.max((-g).min(nt).abs());
    }
    m
}

/// A bound that holds with equality (within a margin) at a trajectory.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct ActiveBound {
    /// A state entry (knot 1…T) or a control entry (knot 0…T−1).
    pub state: bool,
    pub knot: usize,
    pub index: usize,
    /// +1 on an upper bound, −1 on a lower one: the bound's term in the Lagrangian is
    /// `sign · ν · w` with ν ≥ 0.
    pub sign: f64,
}

/// Multipliers, penalties and bounds of the augmented Lagrangian.
#[derive(Clone, Debug)]
pub(crate) struct Augmented {
    nx: usize,
    nu: usize,
    /// State bounds of knots 1…T (nx each).
    xl: Vec<f64>,
    xu: Vec<f64>,
    /// Control bounds (nu each).
    ul: Vec<f64>,
    uu: Vec<f64>,
    /// Terminal-equality multipliers μ.
    pub mu: Vec<f64>,
    /// Lower/upper state-bound multipliers ≥ 0 of knots 1…T, flat: knot k at `(k−1)·nx`.
    pub x_lo: Vec<f64>,
    pub x_hi: Vec<f64>,
    /// Lower/upper control-bound multipliers ≥ 0 of knots 0…T−1, flat: knot k at `k·nu`.
    pub u_lo: Vec<f64>,
    pub u_hi: Vec<f64>,
    /// Penalty ρ_e of the terminal equalities.
    pub rho_eq: f64,
    /// Penalty ρ_b of the bounds.
    pub rho_bound: f64,
}

impl Augmented {
    pub fn new(
        horizon: usize,
        m: usize,
        (xl, xu): (DVector<f64>, DVector<f64>),
        (ul, uu): (DVector<f64>, DVector<f64>),
        rho_eq: f64,
        rho_bound: f64,
    ) -> Self {
        let (nx, nu) = (xl.len(), ul.len());
        Self {
            nx,
            nu,
            xl: xl.as_slice().to_vec(),
            xu: xu.as_slice().to_vec(),
            ul: ul.as_slice().to_vec(),
            uu: uu.as_slice().to_vec(),
            mu: vec![0.0; m],
            x_lo: vec![0.0; horizon * nx],
            x_hi: vec![0.0; horizon * nx],
            u_lo: vec![0.0; horizon * nu],
            u_hi: vec![0.0; horizon * nu],
            rho_eq,
            rho_bound,
        }
    }

    /// State term at knot `k` ∈ 1…T: returns ψ and writes its gradient and (diagonal) Hessian.
    pub fn state_term(&self, k: usize, x: &[f64], grad: &mut [f64], hdiag: &mut [f64]) -> f64 {
        let o = (k - 1) * self.nx;
        let n = self.nx;
        // every slice cut to n first, so that the loops run without bounds checks
        let x = &x[..n];
        let grad = &mut grad[..n];
        let hdiag = &mut hdiag[..n];
        let (lo_b, hi_b) = (&self.xl[..n], &self.xu[..n]);
        let (n_lo, n_hi) = (&self.x_lo[o..o + n], &self.x_hi[o..o + n]);
        let mut value = 0.0;
        for i in 0..n {
            let (v, g, h) = box_term(x[i], lo_b[i], hi_b[i], n_lo[i], n_hi[i], self.rho_bound);
            value += v;
            grad[i] = g;
            hdiag[i] = h;
        }
        value
    }

    /// Active sides of the state bounds of knot `k` ∈ 1…T at `x + dx` into `sides`; returns
    /// how many entries changed.
    pub fn state_sides(&self, k: usize, x: &[f64], dx: &[f64], sides: &mut [u8]) -> usize {
        let o = (k - 1) * self.nx;
        let n = self.nx;
        // every slice cut to n first, so that the loops run without bounds checks
        let x = &x[..n];
        let dx = &dx[..n];
        let sides = &mut sides[..n];
        let (lo_b, hi_b) = (&self.xl[..n], &self.xu[..n]);
        let (n_lo, n_hi) = (&self.x_lo[o..o + n], &self.x_hi[o..o + n]);
        let mut changed = 0;
        for i in 0..n {
            let sd = box_sides(
                x[i] + dx[i],
                lo_b[i],
                hi_b[i],
                n_lo[i],
                n_hi[i],
                self.rho_bound,
            );
            changed += usize::from(sd != sides[i]);
            sides[i] = sd;
        }
        changed
    }

    /// Active sides of the control bounds of knot `k` at `u + du` (see [`Self::state_sides`]).
    pub fn control_sides(&self, k: usize, u: &[f64], du: &[f64], sides: &mut [u8]) -> usize {
        let o = k * self.nu;
        let n = self.nu;
        // every slice cut to n first, so that the loops run without bounds checks
        let u = &u[..n];
        let du = &du[..n];
        let sides = &mut sides[..n];
        let (lo_b, hi_b) = (&self.ul[..n], &self.uu[..n]);
        let (n_lo, n_hi) = (&self.u_lo[o..o + n], &self.u_hi[o..o + n]);
        let mut changed = 0;
        for i in 0..n {
            let sd = box_sides(
                u[i] + du[i],
                lo_b[i],
                hi_b[i],
                n_lo[i],
                n_hi[i],
                self.rho_bound,
            );
            changed += usize::from(sd != sides[i]);
            sides[i] = sd;
        }
        changed
    }

    /// Gradient and Hessian diagonal of the state pieces with `sides` at knot `k` ∈ 1…T.
    pub fn state_pieces(
        &self,
        k: usize,
        x: &[f64],
        sides: &[u8],
        grad: &mut [f64],
        hdiag: &mut [f64],
    ) {
        let o = (k - 1) * self.nx;
        let n = self.nx;
        // every slice cut to n first, so that the loops run without bounds checks
        let x = &x[..n];
        let sides = &sides[..n];
        let grad = &mut grad[..n];
        let hdiag = &mut hdiag[..n];
        let (lo_b, hi_b) = (&self.xl[..n], &self.xu[..n]);
        let (n_lo, n_hi) = (&self.x_lo[o..o + n], &self.x_hi[o..o + n]);
        for i in 0..n {
            (grad[i], hdiag[i]) = box_piece(
                x[i],
                sides[i],
                lo_b[i],
                hi_b[i],
                n_lo[i],
                n_hi[i],
                self.rho_bound,
            );
        }
    }

    /// Gradient and Hessian diagonal of the control pieces with `sides` at knot `k`.
    pub fn control_pieces(
        &self,
        k: usize,
        u: &[f64],
        sides: &[u8],
        grad: &mut [f64],
        hdiag: &mut [f64],
    ) {
        let o = k * self.nu;
        let n = self.nu;
        // every slice cut to n first, so that the loops run without bounds checks
        let u = &u[..n];
        let sides = &sides[..n];
        let grad = &mut grad[..n];
        let hdiag = &mut hdiag[..n];
        let (lo_b, hi_b) = (&self.ul[..n], &self.uu[..n]);
        let (n_lo, n_hi) = (&self.u_lo[o..o + n], &self.u_hi[o..o + n]);
        for i in 0..n {
            (grad[i], hdiag[i]) = box_piece(
                u[i],
                sides[i],
                lo_b[i],
                hi_b[i],
                n_lo[i],
                n_hi[i],
                self.rho_bound,
            );
        }
    }

    /// ψ of the state term at knot `k` ∈ 1…T.
    pub fn state_value(&self, k: usize, x: &[f64]) -> f64 {
        let o = (k - 1) * self.nx;
        let n = self.nx;
        // every slice cut to n first, so that the loops run without bounds checks
        let x = &x[..n];
        let (lo_b, hi_b) = (&self.xl[..n], &self.xu[..n]);
        let (n_lo, n_hi) = (&self.x_lo[o..o + n], &self.x_hi[o..o + n]);
        (0..n)
            .map(|i| box_term(x[i], lo_b[i], hi_b[i], n_lo[i], n_hi[i], self.rho_bound).0)
            .sum()
    }

    /// Control term at knot `k` ∈ 0…T−1: returns ψ and writes its gradient and diagonal Hessian.
    pub fn control_term(&self, k: usize, u: &[f64], grad: &mut [f64], hdiag: &mut [f64]) -> f64 {
        let o = k * self.nu;
        let n = self.nu;
        // every slice cut to n first, so that the loops run without bounds checks
        let u = &u[..n];
        let grad = &mut grad[..n];
        let hdiag = &mut hdiag[..n];
        let (lo_b, hi_b) = (&self.ul[..n], &self.uu[..n]);
        let (n_lo, n_hi) = (&self.u_lo[o..o + n], &self.u_hi[o..o + n]);
        let mut value = 0.0;
        for i in 0..n {
            let (v, g, h) = box_term(u[i], lo_b[i], hi_b[i], n_lo[i], n_hi[i], self.rho_bound);
            value += v;
            grad[i] = g;
            hdiag[i] = h;
        }
        value
    }

    /// ψ of the control term at knot `k`.
    pub fn control_value(&self, k: usize, u: &[f64]) -> f64 {
        let o = k * self.nu;
        let n = self.nu;
        // every slice cut to n first, so that the loops run without bounds checks
        let u = &u[..n];
        let (lo_b, hi_b) = (&self.ul[..n], &self.uu[..n]);
        let (n_lo, n_hi) = (&self.u_lo[o..o + n], &self.u_hi[o..o + n]);
        (0..n)
            .map(|i| box_term(u[i], lo_b[i], hi_b[i], n_lo[i], n_hi[i], self.rho_bound).0)
            .sum()
    }

    /// ψ_e of the terminal equalities with residual `c`.
    pub fn terminal_value(&self, c: &[f64]) -> f64 {
        c.iter()
            .zip(&self.mu)
            .map(|(c, m)| m * c + 0.5 * self.rho_eq * c * c)
            .sum()
    }

    /// First-order estimate `μ̃ = μ + ρ_e c` into `out`.
    pub fn terminal_estimate(&self, c: &[f64], out: &mut [f64]) {
        for ((o, c), m) in out.iter_mut().zip(c).zip(&self.mu) {
            *o = m + self.rho_eq * c;
        }
    }

    /// `(max |c|, max bound measure)` at `(xs, us)`: the equality residual and the largest
    /// `|min(−g, ν̃)|` over the bounds (violation or complementarity gap).
    pub fn measures(&self, xs: &[DVector<f64>], us: &[DVector<f64>], c: &[f64]) -> (f64, f64) {
        let eq = c.iter().fold(0.0_f64, |m, c| m.max(c.abs()));
        let mut b: f64 = 0.0;
        for (k, u) in us.iter().enumerate() {
            let o = k * self.nu;
            for i in 0..self.nu {
                b = b.max(box_measure(
                    u[i],
                    self.ul[i],
                    self.uu[i],
                    self.u_lo[o + i],
                    self.u_hi[o + i],
                    self.rho_bound,
                ));
            }
        }
        for (k, x) in xs.iter().enumerate().skip(1) {
            let o = (k - 1) * self.nx;
            for i in 0..self.nx {
                b = b.max(box_measure(
                    x[i],
                    self.xl[i],
                    self.xu[i],
                    self.x_lo[o + i],
                    self.x_hi[o + i],
                    self.rho_bound,
                ));
            }
        }
        (eq, b)
    }

    /// The multiplier update `μ ← μ + ρ_e c`, `ν ← max(0, ν + ρ_b g)`.
    pub fn update(&mut self, xs: &[DVector<f64>], us: &[DVector<f64>], c: &[f64]) {
        for (m, c) in self.mu.iter_mut().zip(c) {
            *m += self.rho_eq * c;
        }
        let rho = self.rho_bound;
        for (k, u) in us.iter().enumerate() {
            let o = k * self.nu;
            for i in 0..self.nu {
                if self.ul[i].is_finite() {
                    self.u_lo[o + i] = (self.u_lo[o + i] + rho * (self.ul[i] - u[i])).max(0.0);
                }
                if self.uu[i].is_finite() {
                    self.u_hi[o + i] = (self.u_hi[o + i] + rho * (u[i] - self.uu[i])).max(0.0);
                }
            }
        }
        for (k, x) in xs.iter().enumerate().skip(1) {
            let o = (k - 1) * self.nx;
            for i in 0..self.nx {
                if self.xl[i].is_finite() {
                    self.x_lo[o + i] = (self.x_lo[o + i] + rho * (self.xl[i] - x[i])).max(0.0);
                }
                if self.xu[i].is_finite() {
                    self.x_hi[o + i] = (self.x_hi[o + i] + rho * (x[i] - self.xu[i])).max(0.0);
                }
            }
        }
    }

    /// The bounds within `margin` of holding with equality at `(xs, us)`.
    pub fn active_bounds(
        &self,
        xs: &[DVector<f64>],
        us: &[DVector<f64>],
        margin: f64,
    ) -> Vec<ActiveBound> {
        let mut out = Vec::new();
        let mut check = |state: bool, knot: usize, index: usize, w: f64, lo: f64, hi: f64| {
            if lo.is_finite() && w - lo <= margin {
                out.push(ActiveBound {
                    state,
                    knot,
                    index,
                    sign: -1.0,
                });
            } else if hi.is_finite() && hi - w <= margin {
                out.push(ActiveBound {
                    state,
                    knot,
                    index,
                    sign: 1.0,
                });
            }
        };
        for (k, u) in us.iter().enumerate() {
            for i in 0..self.nu {
                check(false, k, i, u[i], self.ul[i], self.uu[i]);
            }
        }
        for (k, x) in xs.iter().enumerate().skip(1) {
            for i in 0..self.nx {
                check(true, k, i, x[i], self.xl[i], self.xu[i]);
            }
        }
        out
    }

    /// Sets the multiplier `ν ≥ 0` of an active bound.
    pub fn set_bound_multiplier(&mut self, b: &ActiveBound, nu: f64) {
        let nu = nu.max(0.0);
        let slot = match (b.state, b.sign > 0.0) {
            (true, false) => &mut self.x_lo[(b.knot - 1) * self.nx + b.index],
            (true, true) => &mut self.x_hi[(b.knot - 1) * self.nx + b.index],
            (false, false) => &mut self.u_lo[b.knot * self.nu + b.index],
            (false, true) => &mut self.u_hi[b.knot * self.nu + b.index],
        };
        *slot = nu;
    }

    /// Adds the terminal Hessian `ρ_e C_xᵀ C_x` to `vxx`.
    pub fn add_terminal_gauss_newton(&self, cx: &DMatrix<f64>, vxx: &mut DMatrix<f64>) {
        vxx.gemm_tr(self.rho_eq, cx, cx, 1.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_term_matches_finite_differences() {
        for &(w, nlo, nhi) in &[
            (0.3, 0.0, 0.0),
            (-1.2, 0.5, 0.0),
            (1.05, 0.0, 0.2),
            (0.99, 0.0, 0.3),
        ] {
            let (lo, hi, rho) = (-1.0, 1.0, 10.0);
            let (_, g, _) = box_term(w, lo, hi, nlo, nhi, rho);
            let h = 1e-7;
            let fd = (box_term(w + h, lo, hi, nlo, nhi, rho).0
                - box_term(w - h, lo, hi, nlo, nhi, rho).0)
                / (2.0 * h);
            assert!((g - fd).abs() < 1e-6, "{w}: {g} vs {fd}");
        }
    }
}
