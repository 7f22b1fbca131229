//! Small dense kernels of the backward pass that work in preallocated buffers (no allocation).

use nalgebra::{DMatrix, DVector};

/// In-place Cholesky factorisation `A = L Lᵀ` of a symmetric matrix: on success the lower
/// triangle of `a` holds `L` (the strict upper triangle is left as it was) and `true` is returned;
/// `false` if a pivot is not positive and finite (A not positive definite).
pub(crate) fn cholesky_in_place(a: &mut DMatrix<f64>) -> bool {
    let n = a.nrows();
    for j in 0..n {
        let mut d = a[(j, j)];
        for k in 0..j {
            d -= a[(j, k)] * a[(j, k)];
        }
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let d = d.sqrt();
        a[(j, j)] = d;
        for i in j + 1..n {
            let mut s = a[(i, j)];
            for k in 0..j {
                s -= a[(i, k)] * a[(j, k)];
            }
            a[(i, j)] = s / d;
        }
    }
    true
}

/// Solves `L Lᵀ y = b` in place (`b ← y`) with the factor from [`cholesky_in_place`].
pub(crate) fn cholesky_solve(l: &DMatrix<f64>, b: &mut [f64]) {
    let n = l.nrows();
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= l[(i, k)] * b[k];
        }
        b[i] = s / l[(i, i)];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= l[(k, i)] * b[k];
        }
        b[i] = s / l[(i, i)];
    }
}

/// `x ← −(L Lᵀ)⁻¹ b` for a vector.
pub(crate) fn neg_solve_vector(l: &DMatrix<f64>, b: &DVector<f64>, x: &mut DVector<f64>) {
    x.copy_from(b);
    cholesky_solve(l, x.as_mut_slice());
    x.neg_mut();
}

/// `X ← −(L Lᵀ)⁻¹ B` column by column.
pub(crate) fn neg_solve_matrix(l: &DMatrix<f64>, b: &DMatrix<f64>, x: &mut DMatrix<f64>) {
    x.copy_from(b);
    for mut col in x.column_iter_mut() {
        cholesky_solve(l, col.as_mut_slice());
        col.neg_mut();
    }
}

/// `C[..m, ..n] ← α A[..m, ..k] B[..k, ..n] + β C[..m, ..n]` on the leading blocks of
/// column-major matrices (loops sized for the small matrices of the recursion; zero entries of
/// B are skipped).
#[allow(clippy::too_many_arguments)]
pub(crate) fn gemm_nn_block(
    c: &mut DMatrix<f64>,
    alpha: f64,
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    beta: f64,
    m: usize,
    k: usize,
    n: usize,
) {
    assert!(
        m <= a.nrows() && k <= a.ncols() && k <= b.nrows() && n <= b.ncols(),
        "gemm_nn_block: dimensions"
    );
    assert!(m <= c.nrows() && n <= c.ncols(), "gemm_nn_block: output");
    let (lda, ldb, ldc) = (a.nrows(), b.nrows(), c.nrows());
    let (a, b, c) = (a.as_slice(), b.as_slice(), c.as_mut_slice());
    for j in 0..n {
        let cj = &mut c[j * ldc..j * ldc + m];
        if beta == 0.0 {
            cj.fill(0.0);
        } else if beta != 1.0 {
            cj.iter_mut().for_each(|v| *v *= beta);
        }
        for (p, &bpj) in b[j * ldb..j * ldb + k].iter().enumerate() {
            let s = alpha * bpj;
            if s != 0.0 {
                for (ci, &ai) in cj.iter_mut().zip(&a[p * lda..p * lda + m]) {
                    *ci += s * ai;
                }
            }
        }
    }
}

/// `C[..m, ..n] ← α A[..k, ..m]ᵀ B[..k, ..n] + β C[..m, ..n]` on leading blocks.
#[allow(clippy::too_many_arguments)]
pub(crate) fn gemm_tn_block(
    c: &mut DMatrix<f64>,
    alpha: f64,
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    beta: f64,
    m: usize,
    k: usize,
    n: usize,
) {
    assert!(
        k <= a.nrows() && m <= a.ncols() && k <= b.nrows() && n <= b.ncols(),
        "gemm_tn_block: dimensions"
    );
    assert!(m <= c.nrows() && n <= c.ncols(), "gemm_tn_block: output");
    let (lda, ldb, ldc) = (a.nrows(), b.nrows(), c.nrows());
    let (a, b, c) = (a.as_slice(), b.as_slice(), c.as_mut_slice());
    for j in 0..n {
        let bj = &b[j * ldb..j * ldb + k];
        for i in 0..m {
            let ai = &a[i * lda..i * lda + k];
            let d: f64 = ai.iter().zip(bj).map(|(x, y)| x * y).sum();
            let cij = &mut c[j * ldc + i];
            *cij = if beta == 0.0 {
                alpha * d
            } else {
                alpha * d + beta * *cij
            };
        }
    }
}

/// `C ← α A B + β C`.
pub(crate) fn gemm_nn(
    c: &mut DMatrix<f64>,
    alpha: f64,
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    beta: f64,
) {
    assert!(c.shape() == (a.nrows(), b.ncols()), "gemm_nn: output");
    let (m, k, n) = (a.nrows(), a.ncols(), b.ncols());
    gemm_nn_block(c, alpha, a, b, beta, m, k, n);
}

/// `C ← α Aᵀ B + β C`.
pub(crate) fn gemm_tn(
    c: &mut DMatrix<f64>,
    alpha: f64,
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    beta: f64,
) {
    assert!(c.shape() == (a.ncols(), b.ncols()), "gemm_tn: output");
    let (m, k, n) = (a.ncols(), a.nrows(), b.ncols());
    gemm_tn_block(c, alpha, a, b, beta, m, k, n);
}

/// `y ← α A[..m, ..k] x + β y` with `m = y.len()`, `k = x.len()` (a leading block of A).
/// The lengths of the DDP's knot vectors (nv, 2·nv, 3·nv for nv ∈ {1, 2, 3, 6, 7}) run on a
/// fixed-size column axpy, the same operations in the same order (unit test: bit-identical).
pub(crate) fn gemv_n(y: &mut [f64], alpha: f64, a: &DMatrix<f64>, x: &[f64], beta: f64) {
    match y.len() {
        1 => gemv_n_fixed::<1>(y, alpha, a, x, beta),
        2 => gemv_n_fixed::<2>(y, alpha, a, x, beta),
        3 => gemv_n_fixed::<3>(y, alpha, a, x, beta),
        4 => gemv_n_fixed::<4>(y, alpha, a, x, beta),
        6 => gemv_n_fixed::<6>(y, alpha, a, x, beta),
        7 => gemv_n_fixed::<7>(y, alpha, a, x, beta),
        9 => gemv_n_fixed::<9>(y, alpha, a, x, beta),
        12 => gemv_n_fixed::<12>(y, alpha, a, x, beta),
        14 => gemv_n_fixed::<14>(y, alpha, a, x, beta),
        18 => gemv_n_fixed::<18>(y, alpha, a, x, beta),
        21 => gemv_n_fixed::<21>(y, alpha, a, x, beta),
        _ => gemv_n_dynamic(y, alpha, a, x, beta),
    }
}

fn gemv_n_dynamic(y: &mut [f64], alpha: f64, a: &DMatrix<f64>, x: &[f64], beta: f64) {
    let (m, k, lda) = (y.len(), x.len(), a.nrows());
    assert!(m <= lda && k <= a.ncols(), "gemv_n: dimensions");
    let a = a.as_slice();
    if beta == 0.0 {
        y.fill(0.0);
    } else if beta != 1.0 {
        y.iter_mut().for_each(|v| *v *= beta);
    }
    for (p, &xp) in x.iter().enumerate() {
        let s = alpha * xp;
        if s != 0.0 {
            for (yi, &ai) in y.iter_mut().zip(&a[p * lda..p * lda + m]) {
                *yi += s * ai;
            }
        }
    }
}

/// [`gemv_n_dynamic`] with `y.len() == M`.
fn gemv_n_fixed<const M: usize>(y: &mut [f64], alpha: f64, a: &DMatrix<f64>, x: &[f64], beta: f64) {
    let (k, lda) = (x.len(), a.nrows());
    assert!(M <= lda && k <= a.ncols(), "gemv_n: dimensions");
    let y: &mut [f64; M] = y.try_into().expect("y of length M");
    let a = a.as_slice();
    if beta == 0.0 {
        *y = [0.0; M];
    } else if beta != 1.0 {
        y.iter_mut().for_each(|v| *v *= beta);
    }
    for (p, &xp) in x.iter().enumerate() {
        let s = alpha * xp;
        if s != 0.0 {
            let col: &[f64; M] = a[p * lda..p * lda + M].try_into().expect("M rows");
            for (yi, &ai) in y.iter_mut().zip(col) {
                *yi += s * ai;
            }
        }
    }
}

/// `y ← α A[..k, ..m]ᵀ x + β y` with `m = y.len()`, `k = x.len()`; the dot products of the
/// DDP's knot lengths (as [`gemv_n`]) on fixed-size slices, the same sums in the same order.
pub(crate) fn gemv_t(y: &mut [f64], alpha: f64, a: &DMatrix<f64>, x: &[f64], beta: f64) {
    match x.len() {
        1 => gemv_t_fixed::<1>(y, alpha, a, x, beta),
        2 => gemv_t_fixed::<2>(y, alpha, a, x, beta),
        3 => gemv_t_fixed::<3>(y, alpha, a, x, beta),
        4 => gemv_t_fixed::<4>(y, alpha, a, x, beta),
        6 => gemv_t_fixed::<6>(y, alpha, a, x, beta),
        7 => gemv_t_fixed::<7>(y, alpha, a, x, beta),
        9 => gemv_t_fixed::<9>(y, alpha, a, x, beta),
        12 => gemv_t_fixed::<12>(y, alpha, a, x, beta),
        14 => gemv_t_fixed::<14>(y, alpha, a, x, beta),
        18 => gemv_t_fixed::<18>(y, alpha, a, x, beta),
        21 => gemv_t_fixed::<21>(y, alpha, a, x, beta),
        _ => gemv_t_dynamic(y, alpha, a, x, beta),
    }
}

fn gemv_t_dynamic(y: &mut [f64], alpha: f64, a: &DMatrix<f64>, x: &[f64], beta: f64) {
    let (m, k, lda) = (y.len(), x.len(), a.nrows());
    assert!(k <= lda && m <= a.ncols(), "gemv_t: dimensions");
    let a = a.as_slice();
    for (i, yi) in y.iter_mut().enumerate() {
        let d: f64 = a[i * lda..i * lda + k]
            .iter()
            .zip(x)
            .map(|(p, q)| p * q)
            .sum();
        *yi = if beta == 0.0 {
            alpha * d
        } else {
            alpha * d + beta * *yi
        };
    }
}

/// [`gemv_t_dynamic`] with `x.len() == K`.
fn gemv_t_fixed<const K: usize>(y: &mut [f64], alpha: f64, a: &DMatrix<f64>, x: &[f64], beta: f64) {
    let (m, lda) = (y.len(), a.nrows());
    assert!(K <= lda && m <= a.ncols(), "gemv_t: dimensions");
    let x: &[f64; K] = x.try_into().expect("x of length K");
    let a = a.as_slice();
    for (i, yi) in y.iter_mut().enumerate() {
        let col: &[f64; K] = a[i * lda..i * lda + K].try_into().expect("K rows");
        let d: f64 = col.iter().zip(x).map(|(p, q)| p * q).sum();
        *yi = if beta == 0.0 {
            alpha * d
        } else {
            alpha * d + beta * *yi
        };
    }
}

/// `A ← (A + Aᵀ)/2`.
pub(crate) fn symmetrize(a: &mut DMatrix<f64>) {
    let n = a.nrows();
    for i in 0..n {
        for j in 0..i {
            let m = 0.5 * (a[(i, j)] + a[(j, i)]);
            a[(i, j)] = m;
            a[(j, i)] = m;
        }
    }
}

/// Replaces the leading `n × n` block of the symmetric `a` by its positive-semidefinite part
/// `Σ max(λ_i, 0) v_i v_iᵀ` (cyclic Jacobi eigen-decomposition in the scratch `v`, `n × n` or
/// larger, and `w`, length ≥ n; no allocation).
pub(crate) fn psd_part(a: &mut DMatrix<f64>, n: usize, v: &mut DMatrix<f64>, w: &mut [f64]) {
    v.fill(0.0);
    for i in 0..n {
        v[(i, i)] = 1.0;
    }
    for _sweep in 0..50 {
        let mut off = 0.0;
        let mut diag = 0.0;
        for i in 0..n {
            diag += a[(i, i)] * a[(i, i)];
            for j in 0..i {
                off += a[(i, j)] * a[(i, j)];
            }
        }
        if off <= 1e-30 * diag || off == 0.0 {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                let apq = a[(p, q)];
                if apq == 0.0 {
                    continue;
                }
                let theta = (a[(q, q)] - a[(p, p)]) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..n {
                    let (akp, akq) = (a[(k, p)], a[(k, q)]);
                    a[(k, p)] = c * akp - s * akq;
                    a[(k, q)] = s * akp + c * akq;
                }
                for k in 0..n {
                    let (apk, aqk) = (a[(p, k)], a[(q, k)]);
                    a[(p, k)] = c * apk - s * aqk;
                    a[(q, k)] = s * apk + c * aqk;
                }
                for k in 0..n {
                    let (vkp, vkq) = (v[(k, p)], v[(k, q)]);
                    v[(k, p)] = c * vkp - s * vkq;
                    v[(k, q)] = s * vkp + c * vkq;
                }
            }
        }
    }
    // a is now (nearly) diagonal: a ← V max(Λ, 0) Vᵀ
    for k in 0..n {
        w[k] = a[(k, k)].max(0.0);
    }
    for i in 0..n {
        for j in 0..n {
            let mut s = 0.0;
            for k in 0..n {
                s += v[(i, k)] * w[k] * v[(j, k)];
            }
            a[(i, j)] = s;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fixed-size `gemv_n`/`gemv_t` kernels equal the dynamic ones bit for bit, for every
    /// length they serve, on leading blocks of a larger matrix, with β ∈ {0, 1, other} and
    /// zero entries of x (skipped by the axpys).
    #[test]
    fn fixed_gemv_equal_dynamic_bitwise() {
        let val = |i: usize, s: f64| (0.41 * i as f64 + s).sin() * (1.0 + 0.05 * i as f64);
        let bits = |x: &[f64]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        for len in [1, 2, 3, 4, 6, 7, 9, 12, 14, 18, 21] {
            let a = DMatrix::from_fn(len + 2, len + 3, |r, c| val(r * 31 + c, 0.2));
            for other in [1, len, len + 2] {
                for beta in [0.0, 1.0, -0.7] {
                    for alpha in [1.0, 2.5] {
                        // gemv_n: y of length len, x of length other
                        let mut x: Vec<f64> = (0..other).map(|i| val(i, 1.3)).collect();
                        x[0] = 0.0;
                        let y0: Vec<f64> = (0..len).map(|i| val(i, -0.4)).collect();
                        let (mut y1, mut y2) = (y0.clone(), y0.clone());
                        gemv_n_dynamic(&mut y1, alpha, &a, &x, beta);
                        gemv_n(&mut y2, alpha, &a, &x, beta);
                        assert_eq!(bits(&y1), bits(&y2), "gemv_n {len} {other} {beta}");
                        // gemv_t: x of length len, y of length other
                        let x: Vec<f64> = (0..len).map(|i| val(i, 0.8)).collect();
                        let y0: Vec<f64> = (0..other).map(|i| val(i, 2.1)).collect();
                        let (mut y1, mut y2) = (y0.clone(), y0.clone());
                        gemv_t_dynamic(&mut y1, alpha, &a, &x, beta);
                        gemv_t(&mut y2, alpha, &a, &x, beta);
                        assert_eq!(bits(&y1), bits(&y2), "gemv_t {len} {other} {beta}");
                    }
                }
            }
        }
    }

    #[test]
    fn cholesky_solves_a_spd_system() {
        let a = DMatrix::from_row_slice(3, 3, &[4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0]);
        let b = DVector::from_vec(vec![1.0, -2.0, 0.5]);
        let mut l = a.clone();
        assert!(cholesky_in_place(&mut l));
        let mut x = DVector::zeros(3);
        neg_solve_vector(&l, &b, &mut x);
        assert!((&a * &x + &b).amax() < 1e-14);
        let mut m = DMatrix::from_row_slice(3, 3, &[1.0, 2.0, 0.0, 2.0, 1.0, 0.5, 0.0, 0.5, -1.0]);
        let eig = m.clone().symmetric_eigen();
        let mut v = DMatrix::zeros(3, 3);
        let mut w = [0.0; 3];
        psd_part(&mut m, 3, &mut v, &mut w);
        let mut want = DMatrix::zeros(3, 3);
        for k in 0..3 {
            let e = eig.eigenvalues[k].max(0.0);
            want += e * eig.eigenvectors.column(k) * eig.eigenvectors.column(k).transpose();
        }
        assert!((&m - &want).amax() < 1e-12, "{m} vs {want}");
        let a = DMatrix::from_fn(3, 4, |i, j| (i * 4 + j) as f64 - 5.0);
        let b = DMatrix::from_fn(4, 2, |i, j| (i + 2 * j) as f64 * 0.5);
        let mut c = DMatrix::from_element(3, 2, 1.0);
        gemm_nn(&mut c, 2.0, &a, &b, 0.5);
        assert!((&c - (2.0 * &a * &b + DMatrix::from_element(3, 2, 0.5))).amax() < 1e-12);
        let mut c = DMatrix::from_element(4, 4, 1.0);
        gemm_tn(&mut c, -1.0, &a, &a, 1.0);
        assert!((&c - (DMatrix::from_element(4, 4, 1.0) - a.transpose() * &a)).amax() < 1e-12);
        let x = DVector::from_vec(vec![1.0, -2.0, 0.5, 3.0]);
        let mut y = DVector::from_element(3, 1.0);
        gemv_n(y.as_mut_slice(), 1.5, &a, x.as_slice(), -1.0);
        assert!((&y - (1.5 * &a * &x - DVector::from_element(3, 1.0))).amax() < 1e-12);
        let z = DVector::from_vec(vec![1.0, 0.0, -1.0]);
        let mut w = DVector::zeros(4);
        gemv_t(w.as_mut_slice(), 1.0, &a, z.as_slice(), 0.0);
        assert!((&w - a.transpose() * &z).amax() < 1e-12);
        let mut bad = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        assert!(!cholesky_in_place(&mut bad));
    }
}
