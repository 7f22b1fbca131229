//! One knot of the Riccati backward pass with stack (fixed-size) matrices, for the common
//! sizes (nv ≤ 7 joints: nx = 3·nv, nu = nv): the same formulas as the dynamic path of
//! `Run::backward`, with every product unrolled by the compiler and no bounds checks.
//!
//! With `V' = V_x(k+1)`, `V'' = V_xx(k+1)` and the gap `f̄` (FDDP): `V⁺ = V' + V'' f̄`,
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
    for j in 0..N {
        if zero {
            c[j] = [0.0; R];
        }
        for p in 0..K {
            let s = b[j][p];
            if s != 0.0 {
                for i in 0..R {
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
    for j in 0..N {
        for i in 0..M {
            let d: f64 = a[i].iter().zip(&b[j]).map(|(x, y)| x * y).sum();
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
/// definite or `V_x` is not finite. Slices must have the sizes of `NX`, `NU`.
pub(crate) fn backward_knot<const NX: usize, const NU: usize>(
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
    mul_tn(&mut qx, &fx, &vplus, false);
    let mut qu: Mat<NU, 1> = load(i.lu);
    for (q, g) in qu[0].iter_mut().zip(i.gu) {
        *q += g;
    }
    mul_tn(&mut qu, &fu, &vplus, false);
    let mut va = [[0.0; NX]; NX];
    mul_nn(&mut va, &vxx_next, &fx, true);
    let mut vb = [[0.0; NX]; NU];
    mul_nn(&mut vb, &vxx_next, &fu, true);
    let mut qxx: Mat<NX, NX> = load(i.lxx);
    mul_tn(&mut qxx, &fx, &va, false);
    for a in 0..NX {
        qxx[a][a] += i.hx[a];
    }
    let mut qux: Mat<NU, NX> = load(i.lux);
    mul_tn(&mut qux, &fu, &va, false);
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
    Some(match (nx, nu) {
        (3, 1) => backward_knot::<3, 1>(i, o),
        (6, 2) => backward_knot::<6, 2>(i, o),
        (9, 3) => backward_knot::<9, 3>(i, o),
        (18, 6) => backward_knot::<18, 6>(i, o),
        (21, 7) => backward_knot::<21, 7>(i, o),
        _ => return None,
    })
}

/// The two sweeps of the exact terminal step (`Run::terminal_step`) with stack matrices: backward
/// `∂V_x(T)/∂μ = C_xᵀ`, `∂k_k/∂μ = −Q_uu⁻¹F_uᵀ∂V_x(k+1)/∂μ` (into `kmu[k]`),
/// `∂V_x(k)/∂μ = F_xᵀ∂V_x(k+1)/∂μ + K_kᵀF_uᵀ∂V_x(k+1)/∂μ`; forward `δx_0 = f̄_0`,
/// `δu_k = k_k + K_kδx_k`, `δx_{k+1} = F_xδx_k + F_uδu_k + f̄_{k+1}` and its μ-derivative
/// `X_{k+1} = F_xX_k + F_u(∂k_k/∂μ + K_kX_k)`, `X_0 = 0`. Writes `δx_T` into `dx` and `X_T`
/// (nx × m) into `xmu`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn terminal_sweeps<const NX: usize, const NU: usize, const M: usize>(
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
        mul_tn(&mut next, &fx, &vmu, true);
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
        mul_nn(&mut next, &fx, &x, false);
        mul_nn(&mut next, &fu, &du, false);
        x = next;
        let mut xm2 = [[0.0; NX]; M];
        mul_nn(&mut xm2, &fx, &xm, true);
        mul_nn(&mut xm2, &fu, &um, false);
        xm = xm2;
    }
    store(&x, dx);
    store(&xm, xmu);
}

/// [`terminal_sweeps`] for the arm's sizes (nx = 6, nu = 2) with m = 1 (hand coordinate) or
/// m = 3 (and v_T = 0), and nv = 6 with m ≤ 3 or 9; false for other sizes (the caller uses the
/// dynamic path).
#[allow(clippy::too_many_arguments)]
pub(crate) fn terminal_sweeps_dispatch(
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
            terminal_sweeps::<$nx, $nu, $m>(kd, chol, kff, kfb, gaps, cx, kmu, dx, xmu)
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

#[cfg(test)]
mod tests {
    use super::*;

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
        let mut seed = 7u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        let mut mat = |r: usize, c: usize| DMatrix::from_fn(r, c, |_, _| rnd());
        let spd = |a: DMatrix<f64>| &a * a.transpose() + DMatrix::identity(a.nrows(), a.nrows());
        for with_gap in [false, true] {
            let m = vec![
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
                fu: m[8].as_slice(),
                gx: m[9].as_slice(),
                hx: m[10].as_slice(),
                gu: m[11].as_slice(),
                hu: m[12].as_slice(),
                reg: 1e-3,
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
                Some(true)
            );
            let close = |a: &[f64], b: &[f64]| {
                a.iter()
                    .zip(b)
                    .all(|(x, y)| (x - y).abs() <= 1e-12 * (1.0 + y.abs()))
            };
            assert!(close(&kff, want.0.as_slice()), "k {kff:?} vs {}", want.0);
            assert!(close(&kfb, want.1.as_slice()), "K");
            assert!(close(&vx, want.2.as_slice()), "V_x");
            assert!(close(&vxx, want.3.as_slice()), "V_xx");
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
}
