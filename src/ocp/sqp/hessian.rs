//! Gauss–Newton curvature blocks and a small symmetric eigensolver for the SQP's convexification;
//! the exact Lagrangian curvature is in [`crate::ocp::curvature`] (the `riccati` module turns its
//! indefinite blocks into a positive semidefinite QP Hessian).

use super::super::KnotDerivatives;
use nalgebra::DMatrix;

/// Gauss–Newton block of running knot k over `(x_k, u_k)` from the feature curvature.
pub(crate) fn gauss_newton_block(kd: &KnotDerivatives, h: &mut DMatrix<f64>) {
    let nx = kd.lx.len();
    let nu = kd.lu.len();
    h.view_mut((0, 0), (nx, nx)).copy_from(&kd.lxx);
    h.view_mut((nx, 0), (nu, nx)).copy_from(&kd.lux);
    h.view_mut((0, nx), (nx, nu)).tr_copy_from(&kd.lux);
    h.view_mut((nx, nx), (nu, nu)).copy_from(&kd.luu);
}

/// Cyclic Jacobi: on return `a` is diagonal (the eigenvalues) and `a_in = V diag(a) Vᵀ`.
pub(crate) fn jacobi_eigen<S1, S2>(
    a: &mut nalgebra::Matrix<f64, nalgebra::Dyn, nalgebra::Dyn, S1>,
    v: &mut nalgebra::Matrix<f64, nalgebra::Dyn, nalgebra::Dyn, S2>,
) where
    S1: nalgebra::StorageMut<f64, nalgebra::Dyn, nalgebra::Dyn>,
    S2: nalgebra::StorageMut<f64, nalgebra::Dyn, nalgebra::Dyn>,
{
    let s = a.nrows();
    v.fill(0.0);
    v.fill_diagonal(1.0);
    let total: f64 = a.iter().map(|x| x * x).sum();
    for _sweep in 0..60 {
        let mut off = 0.0;
        for p in 0..s {
            for q in p + 1..s {
                off += a[(p, q)] * a[(p, q)];
            }
        }
        if off <= 1e-28 * total || off == 0.0 {
            break;
        }
        for p in 0..s {
            for q in p + 1..s {
                let apq = a[(p, q)];
                if apq == 0.0 {
                    continue;
                }
                let theta = (a[(q, q)] - a[(p, p)]) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let c = 1.0 / (t * t + 1.0).sqrt();
                let sn = t * c;
                // A ← Jᵀ A J with J = [[c, s], [−s, c]] in the (p, q) plane
                for r in 0..s {
                    let (arp, arq) = (a[(r, p)], a[(r, q)]);
                    a[(r, p)] = c * arp - sn * arq;
                    a[(r, q)] = sn * arp + c * arq;
                }
                for r in 0..s {
                    let (apr, aqr) = (a[(p, r)], a[(q, r)]);
                    a[(p, r)] = c * apr - sn * aqr;
                    a[(q, r)] = sn * apr + c * aqr;
                }
                a[(p, q)] = 0.0;
                a[(q, p)] = 0.0;
                for r in 0..s {
                    let (vrp, vrq) = (v[(r, p)], v[(r, q)]);
                    v[(r, p)] = c * vrp - sn * vrq;
                    v[(r, q)] = sn * vrp + c * vrq;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jacobi_diagonalises() {
        let s = 6;
        let mut m = DMatrix::from_fn(s, s, |i, j| ((i * 7 + j * 3) % 5) as f64 - 2.0);
        m = &m + m.transpose();
        let mut a = m.clone();
        let mut v = DMatrix::zeros(s, s);
        jacobi_eigen(&mut a, &mut v);
        let rebuilt = &v * DMatrix::from_diagonal(&a.diagonal()) * v.transpose();
        assert!((&rebuilt - &m).amax() < 1e-12, "{rebuilt} vs {m}");
        let want = m.clone().symmetric_eigenvalues();
        let mut got: Vec<f64> = a.diagonal().iter().copied().collect();
        let mut want: Vec<f64> = want.iter().copied().collect();
        got.sort_by(f64::total_cmp);
        want.sort_by(f64::total_cmp);
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-12);
        }
    }
}
