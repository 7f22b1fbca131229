//! Structured secant (SR1) correction of the Gauss–Newton knot blocks.
//!
//! The Gauss–Newton blocks `G_k` of a knot leave out the curvature of the knot Lagrangian
//! `L_k(z) = l_k(z) + λ_{k+1}ᵀF(z)`, `z = (x, u)`, that is not a product of first derivatives:
//! `Σ_i λ_i ∇²F_i` (the dynamics) and the second-order terms of the features. Near a solution
//! with non-zero costates the iteration then converges linearly (on the reference DOCs by
//! ≈ 0.1–0.2 per iteration over its last five or six). A correction `C_k ≈ ∇²L_k − G_k` is
//! learnt from the steps the solver takes (Dennis, Gay & Welsch 1981, the structured secant
//! idea of NL2SOL): after a step `s = z⁺ − z` with the costates λ of the previous iterate,
//! `y = ∇L(z⁺; λ) − ∇L(z; λ)` is what the exact Hessian does along s, and `C_k` receives the
//! symmetric rank-one update that makes `(G_k⁺ + C_k⁺) s = y`:
//! `r = y − (G_k⁺ + C_k) s`, `C_k⁺ = C_k + r rᵀ / (rᵀs)`, skipped when
//! `|rᵀs| < SR1_SKIP ‖r‖ ‖s‖` (Nocedal & Wright 2006, §6.2). No evaluation beyond the
//! iteration's own derivatives is needed (≈ 3 (nx+nu)² flops per knot).
//!
//! Blocks are stored per knot column-major over `(x, u)`, `(nx+nu)²` entries.

use crate::ocp::KnotDerivatives;
use nalgebra::DVector;

/// The SR1 update is skipped when `|rᵀs| < SR1_SKIP · ‖r‖ · ‖s‖`.
const SR1_SKIP: f64 = 1e-8;

/// The gradient of the knot Lagrangian `∇_{(x,u)}(l_k + λᵀF)`: `(l_x + F_xᵀλ, l_u + F_uᵀλ)`
/// into `out` (nx + nu).
pub(crate) fn lagrangian_gradient(kd: &KnotDerivatives, lam: &DVector<f64>, out: &mut [f64]) {
    let nx = kd.lx.len();
    for (i, o) in out[..nx].iter_mut().enumerate() {
        *o = kd.lx[i] + kd.fx.column(i).dot(lam);
    }
    for (i, o) in out[nx..].iter_mut().enumerate() {
        *o = kd.lu[i] + kd.fu.column(i).dot(lam);
    }
}

/// Adds `sign · E` to the knot's blocks `l_xx`, `l_ux`, `l_uu` (`E` column-major over
/// `(x, u)`, `(nx+nu)²`).
pub(crate) fn add_block_correction(kd: &mut KnotDerivatives, e: &[f64], sign: f64) {
    let (nx, nu) = (kd.lx.len(), kd.lu.len());
    let n = nx + nu;
    let e = |i: usize, j: usize| e[i + j * n];
    for b in 0..nx {
        for a in 0..nx {
            kd.lxx[(a, b)] += sign * e(a, b);
        }
        for a in 0..nu {
            kd.lux[(a, b)] += sign * e(nx + a, b);
        }
    }
    for b in 0..nu {
        for a in 0..nu {
            kd.luu[(a, b)] += sign * e(nx + a, nx + b);
        }
    }
}

/// One SR1 update of the correction `c` (column-major, `(nx+nu)²`) from the step `s` and the
/// Lagrangian gradient change `y` along it, with `kd`'s blocks the Gauss–Newton ones at the
/// end of the step (without `c`); `r` is scratch (nx + nu). Returns whether it was updated.
pub(crate) fn sr1_update(
    c: &mut [f64],
    kd: &KnotDerivatives,
    s: &[f64],
    y: &[f64],
    r: &mut [f64],
) -> bool {
    let (nx, nu) = (kd.lx.len(), kd.lu.len());
    let n = nx + nu;
    // r = y − (G + C) s
    r.copy_from_slice(y);
    for j in 0..n {
        let sj = s[j];
        if sj == 0.0 {
            continue;
        }
        for (i, ri) in r.iter_mut().enumerate() {
            let g = match (i < nx, j < nx) {
                (true, true) => kd.lxx[(i, j)],
                (false, true) => kd.lux[(i - nx, j)],
                (true, false) => kd.lux[(j - nx, i)],
                (false, false) => kd.luu[(i - nx, j - nx)],
            };
            *ri -= (g + c[i + j * n]) * sj;
        }
    }
    let rs: f64 = r.iter().zip(s).map(|(a, b)| a * b).sum();
    let rr = r.iter().map(|a| a * a).sum::<f64>().sqrt();
    let ss = s.iter().map(|a| a * a).sum::<f64>().sqrt();
    // (a NaN fails every comparison: skipped too)
    let usable = rs.is_finite() && rr > 0.0 && rs.abs() >= SR1_SKIP * rr * ss;
    if !usable {
        return false;
    }
    for j in 0..n {
        let f = r[j] / rs;
        for i in 0..n {
            c[i + j * n] += r[i] * f;
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;
    use rand::rngs::StdRng;
    use rand::{RngExt, SeedableRng};

    const NX: usize = 3;
    const NU: usize = 2;
    const N: usize = NX + NU;

    /// A knot whose Gauss–Newton blocks are those of the symmetric `g` ((nx+nu)², (x, u)).
    fn knot(g: &DMatrix<f64>, rng: &mut StdRng) -> KnotDerivatives {
        let mut r = |rows, cols| DMatrix::from_fn(rows, cols, |_, _| rng.random_range(-1.0..1.0));
        KnotDerivatives {
            cost: 0.0,
            lx: DVector::from_fn(NX, |i, _| i as f64 - 1.0),
            lu: DVector::from_fn(NU, |i, _| 0.5 * i as f64),
            lxx: g.view((0, 0), (NX, NX)).into_owned(),
            lux: g.view((NX, 0), (NU, NX)).into_owned(),
            luu: g.view((NX, NX), (NU, NU)).into_owned(),
            x_next: DVector::zeros(NX),
            fx: r(NX, NX),
            fu: r(NX, NU),
        }
    }

    fn symmetric(rng: &mut StdRng) -> DMatrix<f64> {
        let a = DMatrix::from_fn(N, N, |_, _| rng.random_range(-1.0..1.0));
        &a + a.transpose()
    }

    fn blocks(kd: &KnotDerivatives) -> DMatrix<f64> {
        let mut h = DMatrix::zeros(N, N);
        h.view_mut((0, 0), (NX, NX)).copy_from(&kd.lxx);
        h.view_mut((NX, 0), (NU, NX)).copy_from(&kd.lux);
        h.view_mut((0, NX), (NX, NU)).copy_from(&kd.lux.transpose());
        h.view_mut((NX, NX), (NU, NU)).copy_from(&kd.luu);
        h
    }

    #[test]
    fn the_lagrangian_gradient_is_l_plus_f_transpose_lambda() {
        let mut rng = StdRng::seed_from_u64(1);
        let g = symmetric(&mut rng);
        let kd = knot(&g, &mut rng);
        let lam = DVector::from_vec(vec![0.3, -1.2, 2.0]);
        let mut out = vec![0.0; N];
        lagrangian_gradient(&kd, &lam, &mut out);
        let x = &kd.lx + kd.fx.transpose() * &lam;
        let u = &kd.lu + kd.fu.transpose() * &lam;
        for i in 0..NX {
            assert!((out[i] - x[i]).abs() < 1e-14);
        }
        for i in 0..NU {
            assert!((out[NX + i] - u[i]).abs() < 1e-14);
        }
    }

    #[test]
    fn an_update_satisfies_the_secant_equation_and_stays_symmetric() {
        let mut rng = StdRng::seed_from_u64(2);
        let g = symmetric(&mut rng);
        let kd = knot(&g, &mut rng);
        let mut c: Vec<f64> = symmetric(&mut rng).as_slice().to_vec();
        let s: Vec<f64> = (0..N).map(|_| rng.random_range(-1.0..1.0)).collect();
        let y: Vec<f64> = (0..N).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut r = vec![0.0; N];
        assert!(sr1_update(&mut c, &kd, &s, &y, &mut r));
        let b = &g + DMatrix::from_column_slice(N, N, &c);
        let bs = &b * DVector::from_column_slice(&s);
        for i in 0..N {
            assert!(
                (bs[i] - y[i]).abs() < 1e-12,
                "(G + C⁺) s = y: {bs} against {y:?}"
            );
            for j in 0..N {
                assert_eq!(c[i + j * N], c[j + i * N], "C⁺ symmetric");
            }
        }
    }

    #[test]
    fn on_a_quadratic_n_independent_steps_give_the_exact_correction() {
        // L(z) = ½ zᵀHz: y = H s for every step, and SR1 is exact after n independent steps
        // (Nocedal & Wright 2006, Thm. 6.1) — here C → H − G
        let mut rng = StdRng::seed_from_u64(3);
        let g = symmetric(&mut rng);
        let h = &g + symmetric(&mut rng);
        let kd = knot(&g, &mut rng);
        let mut c = vec![0.0; N * N];
        let mut r = vec![0.0; N];
        for _ in 0..N {
            let s = DVector::from_fn(N, |_, _| rng.random_range(-1.0..1.0));
            let y = &h * &s;
            assert!(sr1_update(&mut c, &kd, s.as_slice(), y.as_slice(), &mut r));
        }
        let err = (&g + DMatrix::from_column_slice(N, N, &c) - &h).amax();
        assert!(err < 1e-9, "G + C = H to {err:e}");
        // a further step is then already satisfied: an update leaves it (to round-off)
        let s = DVector::from_fn(N, |_, _| rng.random_range(-1.0..1.0));
        let y = &h * &s;
        sr1_update(&mut c, &kd, s.as_slice(), y.as_slice(), &mut r);
        let err = (&g + DMatrix::from_column_slice(N, N, &c) - &h).amax();
        assert!(err < 1e-9, "G + C = H to {err:e} after one more step");
    }

    #[test]
    fn an_update_with_r_orthogonal_to_s_is_skipped() {
        let mut rng = StdRng::seed_from_u64(4);
        let g = symmetric(&mut rng);
        let kd = knot(&g, &mut rng);
        let mut c = vec![0.0; N * N];
        let mut r = vec![0.0; N];
        let s = DVector::from_vec(vec![1.0, 0.0, 0.0, 0.0, 0.0]);
        // y = G s + e₂: r = e₂ ⟂ s
        let mut y = &g * &s;
        y[1] += 1.0;
        assert!(!sr1_update(&mut c, &kd, s.as_slice(), y.as_slice(), &mut r));
        assert!(c.iter().all(|&v| v == 0.0));
    }

    #[test]
    fn adding_and_taking_out_a_correction_restores_the_blocks() {
        let mut rng = StdRng::seed_from_u64(5);
        let g = symmetric(&mut rng);
        let mut kd = knot(&g, &mut rng);
        let e = symmetric(&mut rng);
        add_block_correction(&mut kd, e.as_slice(), 1.0);
        assert!((blocks(&kd) - (&g + &e)).amax() < 1e-14);
        add_block_correction(&mut kd, e.as_slice(), -1.0);
        assert!((blocks(&kd) - &g).amax() < 1e-14);
    }
}
