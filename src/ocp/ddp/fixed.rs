//! DDP's per-knot loops with stack (fixed-size) matrices, for the common sizes (nv ≤ 7
//! joints: nx = 3·nv, nu = nv): one knot of the Riccati backward pass ([`backward_knot`]), the
//! exact terminal step's two sweeps ([`terminal_sweeps`]) and the linear rollout
//! ([`linear_rollout`]); the same formulas as the dynamic paths of `Run`, with every product
//! unrolled by the compiler and no bounds checks, and the products with `F_x` on its (q, v)
//! block.
//!
//! The backward knot: with `V' = V_x(k+1)`, `V'' = V_xx(k+1)` and the gap `f̄` (FDDP): `V⁺ = V' + V'' f̄`,
//! `Q_x = l_x + g_x + F_xᵀV⁺`, `Q_u = l_u + g_u + F_uᵀV⁺`, `Q_xx = l_xx + F_xᵀV''F_x + diag(h_x)`,
//! `Q_ux = l_ux + F_uᵀV''F_x`, `Q_uu = l_uu + F_uᵀV''F_u + diag(h_u) + r·I` (`g`, `h` the bound
//! pieces of the LQ model, `r` the regularisation), `Q_uu = LLᵀ`, `k = −Q_uu⁻¹Q_u`,
//! `K = −Q_uu⁻¹Q_ux`, `V_x = Q_x + KᵀQ_u`, `V_xx = sym(Q_xx + KᵀQ_ux)`.

use crate::ocp::KnotDerivatives;
use nalgebra::{DMatrix, DVector};

/// The inputs of one knot (column-major slices of the solver's matrices).
pub(crate) struct KnotInputs<'a> {
    pub vx_next: &'a [f64],
    pub vxx_next: &'a [f64],
    /// `None` when every gap is zero (a feasible iterate).
    pub gap: Option<&'a [f64]>,
    pub lx: &'a [f64],
    pub lu: &'a [f64],
    pub lxx: &'a [f64],
    pub lux: &'a [f64],
    pub luu: &'a [f64],
    pub fx: &'a [f64],
    /// The leading block of `F_x` outside which it is zero: rows `..fx_rows`, columns
    /// `..fx_cols` (the dynamic path's `Run::fx_rows`, `Run::fx_cols`).
    pub fx_rows: usize,
    pub fx_cols: usize,
    pub fu: &'a [f64],
    pub gx: &'a [f64],
    pub hx: &'a [f64],
    pub gu: &'a [f64],
    pub hu: &'a [f64],
    pub reg: f64,
}

/// The outputs of one knot: the Cholesky factor of `Q_uu` (lower triangle; the strict upper
/// triangle holds `Q_uu`'s), the gains and the value function at the knot.
pub(crate) struct KnotOutputs<'a> {
    pub chol: &'a mut [f64],
    pub kff: &'a mut [f64],
    pub kfb: &'a mut [f64],
    pub vx: &'a mut [f64],
    pub vxx: &'a mut [f64],
}

/// A column-major stack matrix: `R` rows, `C` columns (`m[j][i]` is row i of column j).
type Mat<const R: usize, const C: usize> = [[f64; R]; C];

fn load<const R: usize, const C: usize>(s: &[f64]) -> Mat<R, C> {
    let mut m = [[0.0; R]; C];
    for (j, col) in m.iter_mut().enumerate() {
        col.copy_from_slice(&s[j * R..(j + 1) * R]);
    }
    m
}

fn store<const R: usize, const C: usize>(m: &Mat<R, C>, s: &mut [f64]) {
    for (j, col) in m.iter().enumerate() {
        s[j * R..(j + 1) * R].copy_from_slice(col);
    }
}

// The products below use the operation order of the dynamic kernels in `linalg` (`gemm_nn`:
// column axpys skipping zero multipliers; `gemm_tn`, `gemv_t`: sequential dot products then
// `d + c`), so that both paths give the same bits: the solver's iterates do not depend on
// which path ran.

/// `C += A B` (`gemm_nn` with α = β = 1; with `zero` first C ← 0, β = 0).
fn mul_nn<const R: usize, const K: usize, const N: usize>(
    c: &mut Mat<R, N>,
    a: &Mat<R, K>,
    b: &Mat<K, N>,
    zero: bool,
) {
    mul_nn_block(c, a, b, zero, R, K, N);
}

/// [`mul_nn`] on leading blocks (`gemm_nn_block`): `C[..m, ..n] += A[..m, ..k] B[..k, ..n]`
/// (with `zero`, columns `..n` of C cleared first); the other entries of C are left.
#[inline(always)]
fn mul_nn_block<const R: usize, const K: usize, const N: usize>(
    c: &mut Mat<R, N>,
    a: &Mat<R, K>,
    b: &Mat<K, N>,
    zero: bool,
    m: usize,
    k: usize,
    n: usize,
) {
    for j in 0..n {
        if zero {
            c[j] = [0.0; R];
        }
        for p in 0..k {
            let s = b[j][p];
            if s != 0.0 {
                for i in 0..m {
                    c[j][i] += s * a[p][i];
                }
            }
        }
    }
}

/// `C ← AᵀB + C` (`gemm_tn` with α = β = 1), or `C ← AᵀB` with `zero` (β = 0).
fn mul_tn<const K: usize, const M: usize, const N: usize>(
    c: &mut Mat<M, N>,
    a: &Mat<K, M>,
    b: &Mat<K, N>,
    zero: bool,
) {
    mul_tn_block(c, a, b, zero, M, K, N);
}

/// [`mul_tn`] on leading blocks (`gemm_tn_block`): `C[..m, ..n] ← A[..k, ..m]ᵀ B[..k, ..n]
/// (+ C[..m, ..n])`; the other entries of C are left.
#[inline(always)]
fn mul_tn_block<const K: usize, const M: usize, const N: usize>(
    c: &mut Mat<M, N>,
    a: &Mat<K, M>,
    b: &Mat<K, N>,
    zero: bool,
    m: usize,
    k: usize,
    n: usize,
) {
    for j in 0..n {
        for i in 0..m {
            let d: f64 = a[i][..k].iter().zip(&b[j][..k]).map(|(x, y)| x * y).sum();
            c[j][i] = if zero { d } else { d + c[j][i] };
        }
    }
}

/// In-place Cholesky `A = LLᵀ` of a fixed-size symmetric matrix (the algorithm of
/// `linalg::cholesky_in_place`): false if a pivot is not positive and finite.
fn cholesky<const N: usize>(a: &mut Mat<N, N>) -> bool {
    for j in 0..N {
        let mut d = a[j][j];
        for k in 0..j {
            d -= a[k][j] * a[k][j];
        }
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let d = d.sqrt();
        a[j][j] = d;
        for i in j + 1..N {
            let mut s = a[j][i];
            for k in 0..j {
                s -= a[k][i] * a[k][j];
            }
            a[j][i] = s / d;
        }
    }
    true
}

/// `B ← −(LLᵀ)⁻¹ B` column by column (`L` the lower triangle of `l`; `linalg::cholesky_solve`
/// then negation).
fn neg_solve<const N: usize, const C: usize>(l: &Mat<N, N>, b: &mut Mat<N, C>) {
    for col in b.iter_mut() {
        for i in 0..N {
            let mut s = col[i];
            for k in 0..i {
                s -= l[k][i] * col[k];
            }
            col[i] = s / l[i][i];
        }
        for i in (0..N).rev() {
            let mut s = col[i];
            for k in i + 1..N {
                s -= l[i][k] * col[k];
            }
            col[i] = s / l[i][i];
        }
        for v in col.iter_mut() {
            *v = -*v;
        }
    }
}

/// One knot of the backward pass (see the module doc); false if `Q_uu` is not positive
/// definite or `V_x` is not finite. Slices must have the sizes of `NX`, `NU`. `F_x` is zero
/// outside its leading `NQ × NQ` block (`i.fx_rows`, `i.fx_cols` ≤ NQ; NQ = 2·nv, the (q, v)
/// rows and columns of the augmented state: `p⁺ = u` does not depend on x), and the products
/// with it run on that block, as the dynamic path's block products do: the terms left out
/// are exact zeros, so only the sign of a zero result can differ from the full products.
pub(crate) fn backward_knot<const NX: usize, const NU: usize, const NQ: usize>(
    i: &KnotInputs,
    o: &mut KnotOutputs,
) -> bool {
    let vxx_next: Mat<NX, NX> = load(i.vxx_next);
    let mut vplus: Mat<NX, 1> = load(i.vx_next);
    if let Some(gap) = i.gap {
        let gap: Mat<NX, 1> = load(gap);
        mul_nn(&mut vplus, &vxx_next, &gap, false);
    }
    let fx: Mat<NX, NX> = load(i.fx);
    let fu: Mat<NX, NU> = load(i.fu);
    let mut qx: Mat<NX, 1> = load(i.lx);
    for (q, g) in qx[0].iter_mut().zip(i.gx) {
        *q += g;
    }
    mul_tn_block(&mut qx, &fx, &vplus, false, NQ, NQ, 1);
    let mut qu: Mat<NU, 1> = load(i.lu);
    for (q, g) in qu[0].iter_mut().zip(i.gu) {
        *q += g;
    }
    mul_tn(&mut qu, &fu, &vplus, false);
    let mut va = [[0.0; NX]; NX];
    mul_nn_block(&mut va, &vxx_next, &fx, true, NX, NQ, NQ);
    let mut vb = [[0.0; NX]; NU];
    mul_nn(&mut vb, &vxx_next, &fu, true);
    let mut qxx: Mat<NX, NX> = load(i.lxx);
    mul_tn_block(&mut qxx, &fx, &va, false, NQ, NQ, NQ);
    for a in 0..NX {
        qxx[a][a] += i.hx[a];
    }
    let mut qux: Mat<NU, NX> = load(i.lux);
    mul_tn_block(&mut qux, &fu, &va, false, NU, NX, NQ);
    let mut quu: Mat<NU, NU> = load(i.luu);
    mul_tn(&mut quu, &fu, &vb, false);
    for a in 0..NU {
        quu[a][a] += i.hu[a] + i.reg;
    }
    if !cholesky(&mut quu) {
        return false;
    }
    let mut kff = qu;
    neg_solve(&quu, &mut kff);
    let mut kfb = qux;
    neg_solve(&quu, &mut kfb);
    let mut vx = qx;
    mul_tn(&mut vx, &kfb, &qu, false);
    let mut vxx = qxx;
    mul_tn(&mut vxx, &kfb, &qux, false);
    for a in 0..NX {
        for b in 0..a {
            let m = 0.5 * (vxx[b][a] + vxx[a][b]);
            vxx[b][a] = m;
            vxx[a][b] = m;
        }
    }
    store(&quu, o.chol);
    store(&kff, o.kff);
    store(&kfb, o.kfb);
    store(&vx, o.vx);
    store(&vxx, o.vxx);
    vx[0].iter().all(|v| v.is_finite())
}

/// [`backward_knot`] for the sizes with a stack kernel (`nx = 3·nv`, `nu = nv`, nv ∈ {1, 2,
/// 3, 6, 7}); `None` for other sizes (the caller uses the dynamic path).
pub(crate) fn backward_knot_dispatch(
    nx: usize,
    nu: usize,
    i: &KnotInputs,
    o: &mut KnotOutputs,
) -> Option<bool> {
    // the products on F_x's (q, v) block when its non-zero entries lie there (always, for
    // the augmented state), else on all of it
    macro_rules! run {
        ($nx:literal, $nu:literal, $nq:literal) => {
            if i.fx_rows <= $nq && i.fx_cols <= $nq {
                backward_knot::<$nx, $nu, $nq>(i, o)
            } else {
                backward_knot::<$nx, $nu, $nx>(i, o)
            }
        };
    }
    Some(match (nx, nu) {
        (3, 1) => run!(3, 1, 2),
        (6, 2) => run!(6, 2, 4),
        (9, 3) => run!(9, 3, 6),
        (18, 6) => run!(18, 6, 12),
        (21, 7) => run!(21, 7, 14),
        _ => return None,
    })
}

/// The two sweeps of the exact terminal step (`Run::terminal_step`) with stack matrices: backward
/// `∂V_x(T)/∂μ = C_xᵀ`, `∂k_k/∂μ = −Q_uu⁻¹F_uᵀ∂V_x(k+1)/∂μ` (into `kmu[k]`),
/// `∂V_x(k)/∂μ = F_xᵀ∂V_x(k+1)/∂μ + K_kᵀF_uᵀ∂V_x(k+1)/∂μ`; forward `δx_0 = f̄_0`,
/// `δu_k = k_k + K_kδx_k`, `δx_{k+1} = F_xδx_k + F_uδu_k + f̄_{k+1}` and its μ-derivative
/// `X_{k+1} = F_xX_k + F_u(∂k_k/∂μ + K_kX_k)`, `X_0 = 0`. Writes `δx_T` into `dx` and `X_T`
/// (nx × m) into `xmu`. The products with `F_x` run on its leading `NQ × NQ` block, as in
/// [`backward_knot`].
#[allow(clippy::too_many_arguments)]
pub(crate) fn terminal_sweeps<const NX: usize, const NU: usize, const M: usize, const NQ: usize>(
    kd: &[KnotDerivatives],
    chol: &[DMatrix<f64>],
    kff: &[DVector<f64>],
    kfb: &[DMatrix<f64>],
    gaps: &[DVector<f64>],
    cx: &DMatrix<f64>,
    kmu: &mut [DMatrix<f64>],
    dx: &mut [f64],
    xmu: &mut [f64],
) {
    let t = kd.len();
    let mut vmu = [[0.0; NX]; M];
    for (r, col) in vmu.iter_mut().enumerate() {
        for (j, v) in col.iter_mut().enumerate() {
            *v = cx[(r, j)];
        }
    }
    for k in (0..t).rev() {
        let fu: Mat<NX, NU> = load(kd[k].fu.as_slice());
        let fx: Mat<NX, NX> = load(kd[k].fx.as_slice());
        let l: Mat<NU, NU> = load(chol[k].as_slice());
        let gain: Mat<NU, NX> = load(kfb[k].as_slice());
        let mut qumu = [[0.0; NU]; M];
        mul_tn(&mut qumu, &fu, &vmu, true);
        let mut km = qumu;
        neg_solve(&l, &mut km);
        store(&km, kmu[k].as_mut_slice());
        let mut next = [[0.0; NX]; M];
        mul_tn_block(&mut next, &fx, &vmu, true, NQ, NQ, M);
        mul_tn(&mut next, &gain, &qumu, false);
        vmu = next;
    }
    let mut x: Mat<NX, 1> = load(gaps[0].as_slice());
    let mut xm = [[0.0; NX]; M];
    for k in 0..t {
        let fu: Mat<NX, NU> = load(kd[k].fu.as_slice());
        let fx: Mat<NX, NX> = load(kd[k].fx.as_slice());
        let gain: Mat<NU, NX> = load(kfb[k].as_slice());
        let mut du: Mat<NU, 1> = load(kff[k].as_slice());
        mul_nn(&mut du, &gain, &x, false);
        let mut um: Mat<NU, M> = load(kmu[k].as_slice());
        mul_nn(&mut um, &gain, &xm, false);
        let mut next: Mat<NX, 1> = load(gaps[k + 1].as_slice());
        mul_nn_block(&mut next, &fx, &x, false, NQ, NQ, 1);
        mul_nn(&mut next, &fu, &du, false);
        x = next;
        let mut xm2 = [[0.0; NX]; M];
        mul_nn_block(&mut xm2, &fx, &xm, true, NQ, NQ, M);
        mul_nn(&mut xm2, &fu, &um, false);
        xm = xm2;
    }
    store(&x, dx);
    store(&xm, xmu);
}

/// [`terminal_sweeps`] for the arm's sizes (nx = 6, nu = 2) with m = 1 (hand coordinate) or
/// m = 3 (and v_T = 0), and nv = 6 with m ≤ 3 or 9; false for other sizes (the caller uses the
/// dynamic path). `F_x` is zero outside rows `..fx_rows` and columns `..fx_cols`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn terminal_sweeps_dispatch(
    fx_rows: usize,
    fx_cols: usize,
    kd: &[KnotDerivatives],
    chol: &[DMatrix<f64>],
    kff: &[DVector<f64>],
    kfb: &[DMatrix<f64>],
    gaps: &[DVector<f64>],
    cx: &DMatrix<f64>,
    kmu: &mut [DMatrix<f64>],
    dx: &mut [f64],
    xmu: &mut [f64],
) -> bool {
    let (nx, nu, m) = (cx.ncols(), kff.first().map_or(0, |k| k.len()), cx.nrows());
    macro_rules! run {
        ($nx:literal, $nu:literal, $m:literal) => {
            if fx_rows <= 2 * $nu && fx_cols <= 2 * $nu {
                terminal_sweeps::<$nx, $nu, $m, { 2 * $nu }>(
                    kd, chol, kff, kfb, gaps, cx, kmu, dx, xmu,
                )
            } else {
                terminal_sweeps::<$nx, $nu, $m, $nx>(kd, chol, kff, kfb, gaps, cx, kmu, dx, xmu)
            }
        };
    }
    match (nx, nu, m) {
        (6, 2, 1) => run!(6, 2, 1),
        (6, 2, 2) => run!(6, 2, 2),
        (6, 2, 3) => run!(6, 2, 3),
        (6, 2, 4) => run!(6, 2, 4),
        (18, 6, 1) => run!(18, 6, 1),
        (18, 6, 2) => run!(18, 6, 2),
        (18, 6, 3) => run!(18, 6, 3),
        (18, 6, 9) => run!(18, 6, 9),
        _ => return false,
    }
    true
}

/// `aᵀb` in the order of nalgebra's `Matrix::dot` on dynamic vectors (eight partial sums over
/// the chunks of eight, combined as `(s₀ + s₄) + (s₁ + s₅) + …`, then the remaining products in
/// order), so that a stack kernel gives the dynamic path's bits.
#[inline(always)]
fn nalgebra_dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let mut res = 0.0;
    let mut acc = [0.0; 8];
    let mut i = 0;
    while n - i >= 8 {
        for (l, s) in acc.iter_mut().enumerate() {
            *s += a[i + l] * b[i + l];
        }
        i += 8;
    }
    res += acc[0] + acc[4];
    res += acc[1] + acc[5];
    res += acc[2] + acc[6];
    res += acc[3] + acc[7];
    for k in i..n {
        res += a[k] * b[k];
    }
    res
}

/// The linear rollout of `Run::rollout_linear` with stack matrices: `δx_0 = f̄_0`,
/// `δu_k = k_k + K_k δx_k`, `δx_{k+1} = F_x δx_k + F_u δu_k + f̄_{k+1}` (the products with F_x on
/// its leading `NQ × NQ` block, as in [`backward_knot`]) into `dx`, `du`; returns the smooth
/// part of the merit model's sums over the knots, `d1 = Σ (l_xᵀδx + l_uᵀδu)` and
/// `d2 = Σ (δxᵀl_xxδx + 2δuᵀl_uxδx + δuᵀl_uuδu)`, in the dynamic path's order.
pub(crate) fn linear_rollout<const NX: usize, const NU: usize, const NQ: usize>(
    kd: &[KnotDerivatives],
    kff: &[DVector<f64>],
    kfb: &[DMatrix<f64>],
    gaps: &[DVector<f64>],
    dx: &mut [DVector<f64>],
    du: &mut [DVector<f64>],
) -> (f64, f64) {
    let (mut d1, mut d2) = (0.0, 0.0);
    let mut x: Mat<NX, 1> = load(gaps[0].as_slice());
    store(&x, dx[0].as_mut_slice());
    for k in 0..kd.len() {
        let knot = &kd[k];
        let gain: Mat<NU, NX> = load(kfb[k].as_slice());
        let mut u: Mat<NU, 1> = load(kff[k].as_slice());
        mul_nn(&mut u, &gain, &x, false);
        d1 += nalgebra_dot(knot.lx.as_slice(), &x[0]) + nalgebra_dot(knot.lu.as_slice(), &u[0]);
        let lxx: Mat<NX, NX> = load(knot.lxx.as_slice());
        let mut tx = [[0.0; NX]; 1];
        mul_nn(&mut tx, &lxx, &x, true);
        d2 += nalgebra_dot(&x[0], &tx[0]);
        let lux: Mat<NU, NX> = load(knot.lux.as_slice());
        let mut tu = [[0.0; NU]; 1];
        mul_nn(&mut tu, &lux, &x, true);
        d2 += 2.0 * nalgebra_dot(&u[0], &tu[0]);
        let luu: Mat<NU, NU> = load(knot.luu.as_slice());
        mul_nn(&mut tu, &luu, &u, true);
        d2 += nalgebra_dot(&u[0], &tu[0]);
        let fx: Mat<NX, NX> = load(knot.fx.as_slice());
        let fu: Mat<NX, NU> = load(knot.fu.as_slice());
        let mut next: Mat<NX, 1> = load(gaps[k + 1].as_slice());
        mul_nn_block(&mut next, &fx, &x, false, NQ, NQ, 1);
        mul_nn(&mut next, &fu, &u, false);
        store(&u, du[k].as_mut_slice());
        store(&next, dx[k + 1].as_mut_slice());
        x = next;
    }
    (d1, d2)
}

/// [`linear_rollout`] for the sizes with a stack kernel (those of [`backward_knot_dispatch`]);
/// `None` for other sizes (the caller uses the dynamic path). `F_x` is zero outside rows
/// `..fx_rows` and columns `..fx_cols`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn linear_rollout_dispatch(
    fx_rows: usize,
    fx_cols: usize,
    kd: &[KnotDerivatives],
    kff: &[DVector<f64>],
    kfb: &[DMatrix<f64>],
    gaps: &[DVector<f64>],
    dx: &mut [DVector<f64>],
    du: &mut [DVector<f64>],
) -> Option<(f64, f64)> {
    let (nx, nu) = (gaps.first()?.len(), kff.first()?.len());
    macro_rules! run {
        ($nx:literal, $nu:literal, $nq:literal) => {
            if fx_rows <= $nq && fx_cols <= $nq {
                linear_rollout::<$nx, $nu, $nq>(kd, kff, kfb, gaps, dx, du)
            } else {
                linear_rollout::<$nx, $nu, $nx>(kd, kff, kfb, gaps, dx, du)
            }
        };
    }
    Some(match (nx, nu) {
        (3, 1) => run!(3, 1, 2),
        (6, 2) => run!(6, 2, 4),
        (9, 3) => run!(9, 3, 6),
        (18, 6) => run!(18, 6, 12),
        (21, 7) => run!(21, 7, 14),
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Matrices of uniform entries in [−0.5, 0.5) from a seeded linear congruential generator.
    fn random_matrices(mut seed: u64) -> impl FnMut(usize, usize) -> DMatrix<f64> {
        move |r, c| {
            DMatrix::from_fn(r, c, |_, _| {
                seed = seed
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
            })
        }
    }

    /// Gives `fx`, `fu` the augmented state's structure: `F_x = [[f_x, 0], [0, 0]]` (zero
    /// outside its leading `nq × nq` block) and `F_u = [[f_u], [I]]`.
    fn make_augmented(fx: &mut DMatrix<f64>, fu: &mut DMatrix<f64>, nq: usize) {
        for r in nq..fx.nrows() {
            fx.row_mut(r).fill(0.0);
            fx.column_mut(r).fill(0.0);
            fu.row_mut(r).fill(0.0);
            fu[(r, r - nq)] = 1.0;
        }
    }

    /// The formulas of the module doc with dynamic nalgebra matrices.
    #[allow(clippy::type_complexity)]
    fn reference(
        nx: usize,
        nu: usize,
        m: &[DMatrix<f64>],
        gap: Option<&DVector<f64>>,
        reg: f64,
    ) -> Option<(DVector<f64>, DMatrix<f64>, DVector<f64>, DMatrix<f64>)> {
        let (vx1, vxx1, lx, lu, lxx, lux, luu, fx, fu, gx, hx, gu, hu) = (
            m[0].column(0).into_owned(),
            &m[1],
            m[2].column(0).into_owned(),
            m[3].column(0).into_owned(),
            &m[4],
            &m[5],
            &m[6],
            &m[7],
            &m[8],
            m[9].column(0).into_owned(),
            m[10].column(0).into_owned(),
            m[11].column(0).into_owned(),
            m[12].column(0).into_owned(),
        );
        let vplus = match gap {
            Some(g) => &vx1 + vxx1 * g,
            None => vx1,
        };
        let qx = &lx + &gx + fx.transpose() * &vplus;
        let qu = &lu + &gu + fu.transpose() * &vplus;
        let qxx = lxx + fx.transpose() * vxx1 * fx + DMatrix::from_diagonal(&hx);
        let qux = lux + fu.transpose() * vxx1 * fx;
        let quu = luu
            + fu.transpose() * vxx1 * fu
            + DMatrix::from_diagonal(&hu)
            + reg * DMatrix::identity(nu, nu);
        let inv = quu.cholesky()?.inverse();
        let k = -&inv * &qu;
        let kk = -&inv * &qux;
        let vx = &qx + kk.transpose() * &qu;
        let vxx = &qxx + kk.transpose() * &qux;
        let vxx = 0.5 * (&vxx + vxx.transpose());
        assert_eq!(vx.len(), nx);
        Some((k, kk, vx, vxx))
    }

    #[test]
    fn stack_kernel_matches_the_dynamic_formulas() {
        let (nx, nu) = (6, 2);
        let mut mat = random_matrices(7);
        let spd = |a: DMatrix<f64>| &a * a.transpose() + DMatrix::identity(a.nrows(), a.nrows());
        for (with_gap, structured) in [(false, false), (true, false), (false, true), (true, true)] {
            let mut m = vec![
                mat(nx, 1),
                spd(mat(nx, nx)),
                mat(nx, 1),
                mat(nu, 1),
                spd(mat(nx, nx)),
                mat(nu, nx),
                spd(mat(nu, nu)),
                mat(nx, nx),
                mat(nx, nu),
                mat(nx, 1),
                mat(nx, 1).abs(),
                mat(nu, 1),
                mat(nu, 1).abs(),
            ];
            let nq = 2 * nu;
            if structured {
                let (head, tail) = m.split_at_mut(8);
                make_augmented(&mut head[7], &mut tail[0], nq);
            }
            let gap = mat(nx, 1).column(0).into_owned();
            let gap = with_gap.then_some(&gap);
            let want = reference(nx, nu, &m, gap, 1e-3).expect("positive definite");
            let inputs = KnotInputs {
                vx_next: m[0].as_slice(),
                vxx_next: m[1].as_slice(),
                gap: gap.map(|g| g.as_slice()),
                lx: m[2].as_slice(),
                lu: m[3].as_slice(),
                lxx: m[4].as_slice(),
                lux: m[5].as_slice(),
                luu: m[6].as_slice(),
                fx: m[7].as_slice(),
                fx_rows: if structured { nq } else { nx },
                fx_cols: if structured { nq } else { nx },
                fu: m[8].as_slice(),
                gx: m[9].as_slice(),
                hx: m[10].as_slice(),
                gu: m[11].as_slice(),
                hu: m[12].as_slice(),
                reg: 1e-3,
            };
            let run = |inputs: &KnotInputs, block: bool| {
                let (mut chol, mut kff, mut kfb, mut vx, mut vxx) = (
                    vec![0.0; nu * nu],
                    vec![0.0; nu],
                    vec![0.0; nu * nx],
                    vec![0.0; nx],
                    vec![0.0; nx * nx],
                );
                let mut outputs = KnotOutputs {
                    chol: &mut chol,
                    kff: &mut kff,
                    kfb: &mut kfb,
                    vx: &mut vx,
                    vxx: &mut vxx,
                };
                let ok = if block {
                    backward_knot_dispatch(nx, nu, inputs, &mut outputs)
                } else {
                    Some(backward_knot::<6, 2, 6>(inputs, &mut outputs))
                };
                assert_eq!(ok, Some(true));
                (chol, kff, kfb, vx, vxx)
            };
            let (chol, kff, kfb, vx, vxx) = run(&inputs, true);
            let close = |a: &[f64], b: &[f64]| {
                a.iter()
                    .zip(b)
                    .all(|(x, y)| (x - y).abs() <= 1e-12 * (1.0 + y.abs()))
            };
            assert!(close(&kff, want.0.as_slice()), "k {kff:?} vs {}", want.0);
            assert!(close(&kfb, want.1.as_slice()), "K");
            assert!(close(&vx, want.2.as_slice()), "V_x");
            assert!(close(&vxx, want.3.as_slice()), "V_xx");
            // on F_x's (q, v) block, the same numbers as the products over all of it (the
            // terms left out are exact zeros: at most the sign of a zero differs, which `==`
            // does not see)
            let full = run(&inputs, false);
            assert!(
                chol == full.0 && kff == full.1 && kfb == full.2,
                "gains, structured {structured}"
            );
            assert!(
                vx == full.3 && vxx == full.4,
                "value function, structured {structured}"
            );
        }
        // an indefinite Q_uu is refused
        let mut m = vec![DMatrix::zeros(nx, 1); 13];
        m[1] = DMatrix::zeros(nx, nx);
        m[4] = DMatrix::zeros(nx, nx);
        m[5] = DMatrix::zeros(nu, nx);
        m[6] = -DMatrix::identity(nu, nu);
        m[7] = DMatrix::identity(nx, nx);
        m[8] = DMatrix::zeros(nx, nu);
        m[11] = DMatrix::zeros(nu, 1);
        m[12] = DMatrix::zeros(nu, 1);
        let inputs = KnotInputs {
            vx_next: m[0].as_slice(),
            vxx_next: m[1].as_slice(),
            gap: None,
            lx: m[2].as_slice(),
            lu: m[11].as_slice(),
            lxx: m[4].as_slice(),
            lux: m[5].as_slice(),
            luu: m[6].as_slice(),
            fx: m[7].as_slice(),
            fx_rows: nx,
            fx_cols: nx,
            fu: m[8].as_slice(),
            gx: m[9].as_slice(),
            hx: m[10].as_slice(),
            gu: m[11].as_slice(),
            hu: m[12].as_slice(),
            reg: 0.0,
        };
        let (mut chol, mut kff, mut kfb, mut vx, mut vxx) = (
            vec![0.0; nu * nu],
            vec![0.0; nu],
            vec![0.0; nu * nx],
            vec![0.0; nx],
            vec![0.0; nx * nx],
        );
        let mut outputs = KnotOutputs {
            chol: &mut chol,
            kff: &mut kff,
            kfb: &mut kfb,
            vx: &mut vx,
            vxx: &mut vxx,
        };
        assert_eq!(
            backward_knot_dispatch(nx, nu, &inputs, &mut outputs),
            Some(false)
        );
        assert_eq!(backward_knot_dispatch(5, 2, &inputs, &mut outputs), None);
    }

    /// The terminal sweeps against the formulas of their doc on nalgebra matrices, for the
    /// augmented state's structure (F_x zero outside its (q, v) block, F_u's p rows I), on
    /// the block and on all of F_x (the same numbers, up to the sign of zeros).
    #[test]
    fn terminal_sweeps_match_the_formulas() {
        let (nx, nu, m, t) = (6, 2, 3, 5);
        let nq = 2 * nu;
        let mut mat = random_matrices(11);
        let mut kd = Vec::new();
        let (mut chol, mut kff, mut kfb, mut gaps) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for _ in 0..t {
            let (mut fx, mut fu) = (mat(nx, nx), mat(nx, nu));
            make_augmented(&mut fx, &mut fu, nq);
            kd.push(KnotDerivatives {
                fx,
                fu,
                ..KnotDerivatives::zeros(nx, nu)
            });
            // a lower-triangular Cholesky factor with a positive diagonal
            let mut l = mat(nu, nu);
            for i in 0..nu {
                l[(i, i)] = 1.0 + l[(i, i)].abs();
                for j in i + 1..nu {
                    l[(i, j)] = 0.0;
                }
            }
            chol.push(l);
            kff.push(mat(nu, 1).column(0).into_owned());
            kfb.push(mat(nu, nx));
        }
        for _ in 0..=t {
            gaps.push(mat(nx, 1).column(0).into_owned());
        }
        let cx = mat(m, nx);
        // the formulas
        let mut vmu = cx.transpose();
        let mut kmu_want = vec![DMatrix::zeros(nu, m); t];
        for k in (0..t).rev() {
            let quu_inv = (&chol[k] * chol[k].transpose())
                .try_inverse()
                .expect("invertible");
            let qumu = kd[k].fu.transpose() * &vmu;
            kmu_want[k] = -&quu_inv * &qumu;
            vmu = kd[k].fx.transpose() * &vmu + kfb[k].transpose() * &qumu;
        }
        let mut x = gaps[0].clone();
        let mut xm = DMatrix::zeros(nx, m);
        for k in 0..t {
            let du = &kff[k] + &kfb[k] * &x;
            let um = &kmu_want[k] + &kfb[k] * &xm;
            x = &gaps[k + 1] + &kd[k].fx * &x + &kd[k].fu * du;
            xm = &kd[k].fx * &xm + &kd[k].fu * um;
        }
        let sweep = |rows: usize| {
            let mut kmu = vec![DMatrix::zeros(nu, m); t];
            let (mut dx, mut xmu) = (vec![0.0; nx], vec![0.0; nx * m]);
            assert!(terminal_sweeps_dispatch(
                rows, rows, &kd, &chol, &kff, &kfb, &gaps, &cx, &mut kmu, &mut dx, &mut xmu
            ));
            (kmu, dx, xmu)
        };
        let close = |a: &[f64], b: &[f64]| {
            a.iter()
                .zip(b)
                .all(|(x, y)| (x - y).abs() <= 1e-11 * (1.0 + y.abs()))
        };
        let (kmu, dx, xmu) = sweep(nq);
        for k in 0..t {
            assert!(
                close(kmu[k].as_slice(), kmu_want[k].as_slice()),
                "dk/dmu at {k}"
            );
        }
        assert!(close(&dx, x.as_slice()), "dx_T {dx:?} vs {x}");
        assert!(close(&xmu, xm.as_slice()), "dx_T/dmu");
        let full = sweep(nx);
        assert!(
            kmu == full.0 && dx == full.1 && xmu == full.2,
            "block against full"
        );
    }

    /// The dot product in nalgebra's order gives nalgebra's own bits for every length, on
    /// both sides of its chunks of eight.
    #[test]
    fn nalgebra_dot_has_nalgebras_bits() {
        for n in 0..=20 {
            let a = DVector::from_fn(n, |i, _| {
                (0.7 * i as f64 + 0.3).sin() * 1e3_f64.powf((i % 3) as f64 - 1.0)
            });
            let b = DVector::from_fn(n, |i, _| (1.3 * i as f64 - 0.2).cos());
            assert_eq!(
                nalgebra_dot(a.as_slice(), b.as_slice()).to_bits(),
                a.dot(&b).to_bits(),
                "n = {n}"
            );
        }
    }

    /// The linear rollout against its formulas on nalgebra matrices, for the augmented
    /// state's structure, on F_x's block and on all of it (the same numbers).
    #[test]
    fn linear_rollout_matches_the_formulas() {
        let (nx, nu, t) = (6, 2, 5);
        let nq = 2 * nu;
        let mut mat = random_matrices(5);
        let mut kd = Vec::new();
        let (mut kff, mut kfb, mut gaps) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..t {
            let (mut fx, mut fu) = (mat(nx, nx), mat(nx, nu));
            make_augmented(&mut fx, &mut fu, nq);
            kd.push(KnotDerivatives {
                cost: 0.0,
                lx: mat(nx, 1).column(0).into_owned(),
                lu: mat(nu, 1).column(0).into_owned(),
                lxx: mat(nx, nx),
                lux: mat(nu, nx),
                luu: mat(nu, nu),
                x_next: DVector::zeros(nx),
                fx,
                fu,
            });
            kff.push(mat(nu, 1).column(0).into_owned());
            kfb.push(mat(nu, nx));
        }
        for _ in 0..=t {
            gaps.push(mat(nx, 1).column(0).into_owned());
        }
        let (mut d1, mut d2) = (0.0, 0.0);
        let mut x = gaps[0].clone();
        let (mut xs, mut us) = (vec![x.clone()], Vec::new());
        for k in 0..t {
            let u = &kff[k] + &kfb[k] * &x;
            d1 += kd[k].lx.dot(&x) + kd[k].lu.dot(&u);
            d2 += x.dot(&(&kd[k].lxx * &x))
                + 2.0 * u.dot(&(&kd[k].lux * &x))
                + u.dot(&(&kd[k].luu * &u));
            x = &gaps[k + 1] + &kd[k].fx * &x + &kd[k].fu * &u;
            us.push(u);
            xs.push(x.clone());
        }
        let roll = |rows: usize| {
            let (mut dx, mut du) = (vec![DVector::zeros(nx); t + 1], vec![DVector::zeros(nu); t]);
            let d = linear_rollout_dispatch(rows, rows, &kd, &kff, &kfb, &gaps, &mut dx, &mut du)
                .expect("a stack size");
            (d, dx, du)
        };
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-11 * (1.0 + b.abs());
        let ((r1, r2), dx, du) = roll(nq);
        assert!(
            close(r1, d1) && close(r2, d2),
            "d1, d2: {r1}, {r2} vs {d1}, {d2}"
        );
        for k in 0..=t {
            assert!(
                dx[k].iter().zip(xs[k].iter()).all(|(a, b)| close(*a, *b)),
                "dx at {k}"
            );
        }
        for k in 0..t {
            assert!(
                du[k].iter().zip(us[k].iter()).all(|(a, b)| close(*a, *b)),
                "du at {k}"
            );
        }
        let full = roll(nx);
        assert!(
            (r1, r2) == full.0 && dx == full.1 && du == full.2,
            "block against full"
        );
    }
}
