//! Convexification of the QP Hessian by a backward Riccati recursion, exact on the linearised
//! dynamics.
//!
//! Clarabel needs a positive semidefinite P, but the exact Lagrangian blocks `H_k` are
//! indefinite (the dynamics curvature `λᵀ∇²F`). For any symmetric `S_{k+1}` the term
//! `Δ_k(d) = ½ e_kᵀ S_{k+1} e_k − ½ dx_{k+1}ᵀ S_{k+1} dx_{k+1}`, `e_k = M_k z_k + g_k`,
//! `M_k = [F_x F_u]`, `z_k = (dx_k, du_k)`, `g_k` the gap, vanishes wherever the linearised
//! dynamics hold, so adding `Σ_k Δ_k` to the QP objective changes neither its minimiser nor the
//! bound and terminal multipliers; the dynamics multipliers become `λ_{k+1} = z_k + S_{k+1}
//! dx_{k+1}` (z the QP dual). It adds `M_kᵀ S_{k+1} M_k` to block k, `−S_{k+1}` to the state
//! part of block k+1 and `M_kᵀ S_{k+1} g_k` to the linear term of block k.
//!
//! With `S_T` the terminal block (`H_T`, plus the solver's shift and augmentations) and the
//! Riccati recursion `Q_k = H_k + M_kᵀ S_{k+1} M_k`, `S_k = Q_xx − Q_xu Q̃_uu⁻¹ Q_ux`, block k
//! becomes `[[Q_xu Q̃_uu⁻¹ Q_ux, Q_xu], [Q_ux, Q̃_uu]] ⪰ 0` (block T becomes 0), where `Q̃_uu` is
//! `Q_uu` with eigenvalues below `floor · max|eig|` replaced by `max(|eig|, floor · max|eig|)`
//! (counted in [`Riccati::modified`]). When no eigenvalue is modified the QP is exactly the
//! exact-Hessian SQP subproblem — the solver accepts only such recursions, raising its
//! augmentation or Levenberg shift otherwise; a modified one would be the subproblem of the
//! Hessian changed by `Q̃_uu − Q_uu ⪰ 0` in the u block of knot k.

use super::hessian::jacobi_eigen;
use nalgebra::{DMatrix, DVector};

/// Evaluates `$call` with `$nx`, `$nu` rebound to literals for the rigid-body sizes
/// `nu = n`, `nx = 2n` or `3n` (n = 1…7), else with their runtime values: an
/// `#[inline(always)]` callee's loops unroll and its bounds checks fold, with the same
/// operations in the same order (the same bits).
macro_rules! with_literal_sizes {
    ($nx:ident, $nu:ident, $call:expr) => {
        with_literal_sizes!(@arms $nx, $nu, $call;
            (2, 1) (3, 1) (4, 2) (6, 2) (6, 3) (9, 3) (8, 4) (12, 4) (10, 5) (15, 5)
            (12, 6) (18, 6) (14, 7) (21, 7))
    };
    (@arms $nx:ident, $nu:ident, $call:expr; $(($a:literal, $b:literal))*) => {
        match ($nx, $nu) {
            $(($a, $b) => {
                let ($nx, $nu) = ($a as usize, $b as usize);
                $call
            })*
            _ => $call,
        }
    };
}

/// Buffers and the value-function Hessians `S_k` of one recursion.
pub(crate) struct Riccati {
    nx: usize,
    nu: usize,
    /// `S_k` for k = 0…T (nx × nx; `S_0` unused).
    pub s: Vec<DMatrix<f64>>,
    m: DMatrix<f64>,
    sm: DMatrix<f64>,
    sg: DVector<f64>,
    quu: DMatrix<f64>,
    vecs: DMatrix<f64>,
    inv: DMatrix<f64>,
    k: DMatrix<f64>,
    /// Number of knots whose `Q_uu` was modified in the last recursion.
    pub modified: usize,
}

impl Riccati {
    /// Buffers for dimensions nx, nu and horizon T.
    pub fn new(nx: usize, nu: usize, horizon: usize) -> Self {
        let s = nx + nu;
        Self {
            nx,
            nu,
            s: vec![DMatrix::zeros(nx, nx); horizon + 1],
            m: DMatrix::zeros(nx, s),
            sm: DMatrix::zeros(nx, s),
            sg: DVector::zeros(nx),
            quu: DMatrix::zeros(nu, nu),
            vecs: DMatrix::zeros(nu, nu),
            inv: DMatrix::zeros(nu, nu),
            k: DMatrix::zeros(nu, nx),
            modified: 0,
        }
    }

    /// One backward step at knot k: `h` (the (x, u) Hessian block, overwritten with the
    /// convexified block), Jacobians `fx`, `fu`, gap `g`; adds `M_kᵀ S_{k+1} g_k` to `q`
    /// (length nx + nu, order (x, u)) and stores `S_k`.
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &mut self,
        k: usize,
        h: &mut DMatrix<f64>,
        fx: &DMatrix<f64>,
        fu: &DMatrix<f64>,
        g: &[f64],
        q: &mut [f64],
        floor: f64,
    ) {
        let (nx, nu) = (self.nx, self.nu);
        self.m.view_mut((0, 0), (nx, nx)).copy_from(fx);
        self.m.view_mut((0, nx), (nx, nu)).copy_from(fu);
        with_literal_sizes!(nx, nu, self.propagate(nx, nu, k, h.as_mut_slice(), g, q));
        let changed = self.floor_eigenvalues(h, floor);
        with_literal_sizes!(nx, nu, self.close(nx, nu, k, h.as_mut_slice(), changed));
    }

    /// The eigen-decomposition `Q_uu = V Λ Vᵀ` of the u block of `h` (Λ into `quu`'s
    /// diagonal, V into `vecs`), the eigenvalues below `floor · max|λ|` replaced by
    /// `max(|λ|, floor · max|λ|)`; true (and [`Riccati::modified`] counted) if one was.
    fn floor_eigenvalues(&mut self, h: &DMatrix<f64>, floor: f64) -> bool {
        let (nx, nu) = (self.nx, self.nu);
        self.quu.copy_from(&h.view((nx, nx), (nu, nu)));
        jacobi_eigen(&mut self.quu, &mut self.vecs);
        let scale = (0..nu).map(|i| self.quu[(i, i)].abs()).fold(0.0, f64::max);
        let lo = (floor * scale).max(f64::MIN_POSITIVE);
        let mut changed = false;
        for i in 0..nu {
            let l = self.quu[(i, i)];
            if l < lo {
                self.quu[(i, i)] = l.abs().max(lo);
                changed = true;
            }
        }
        if changed {
            self.modified += 1;
        }
        changed
    }

    /// The first part of [`Riccati::step`] on column-major slices (entry (i, j) of an r-row
    /// matrix at j·r + i; the same operations in the same order as indexing the matrices):
    /// `SM = S_{k+1} M`, `Sg = S_{k+1} g`, `Q = sym(H) + Mᵀ SM` into `h`, `q += Mᵀ Sg`.
    #[inline(always)]
    fn propagate(
        &mut self,
        nx: usize,
        nu: usize,
        k: usize,
        h: &mut [f64],
        g: &[f64],
        q: &mut [f64],
    ) {
        let s = nx + nu;
        let snext = &self.s[k + 1].as_slice()[..nx * nx];
        let m = &self.m.as_slice()[..nx * s];
        let sm = &mut self.sm.as_mut_slice()[..nx * s];
        let sg = &mut self.sg.as_mut_slice()[..nx];
        let (h, g, q) = (&mut h[..s * s], &g[..nx], &mut q[..s]);
        for j in 0..s {
            for i in 0..nx {
                let mut acc = 0.0;
                for r in 0..nx {
                    acc += snext[r * nx + i] * m[j * nx + r];
                }
                sm[j * nx + i] = acc;
            }
        }
        for i in 0..nx {
            let mut acc = 0.0;
            for r in 0..nx {
                acc += snext[r * nx + i] * g[r];
            }
            sg[i] = acc;
        }
        for j in 0..s {
            for i in 0..=j {
                let mut acc = 0.0;
                for r in 0..nx {
                    acc += m[i * nx + r] * sm[j * nx + r];
                }
                let v = 0.5 * (h[j * s + i] + h[i * s + j]) + acc;
                h[j * s + i] = v;
                h[i * s + j] = v;
            }
            let mut acc = 0.0;
            for r in 0..nx {
                acc += m[j * nx + r] * sg[r];
            }
            q[j] += acc;
        }
    }

    /// The last part of [`Riccati::step`] after the eigenvalues of `Q_uu` (in `quu`'s
    /// diagonal, vectors in `vecs`): `Q̃_uu` into the u block of `h` where `changed`, its
    /// inverse, `K = Q̃_uu⁻¹ Q_ux`, the xx block `Q_xu K` and `S_k = Q_xx − Q_xu K`.
    #[inline(always)]
    fn close(&mut self, nx: usize, nu: usize, k: usize, h: &mut [f64], changed: bool) {
        let s = nx + nu;
        let h = &mut h[..s * s];
        let quu = &self.quu.as_slice()[..nu * nu];
        let vecs = &self.vecs.as_slice()[..nu * nu];
        let inv = &mut self.inv.as_mut_slice()[..nu * nu];
        for j in 0..nu {
            for i in 0..=j {
                let (mut a, mut b) = (0.0, 0.0);
                for r in 0..nu {
                    let vv = vecs[r * nu + i] * vecs[r * nu + j];
                    a += vv * quu[r * nu + r];
                    b += vv / quu[r * nu + r];
                }
                if changed {
                    h[(nx + j) * s + nx + i] = a;
                    h[(nx + i) * s + nx + j] = a;
                }
                inv[j * nu + i] = b;
                inv[i * nu + j] = b;
            }
        }
        let kk = &mut self.k.as_mut_slice()[..nu * nx];
        for j in 0..nx {
            for i in 0..nu {
                let mut acc = 0.0;
                for r in 0..nu {
                    acc += inv[r * nu + i] * h[j * s + nx + r];
                }
                kk[j * nu + i] = acc;
            }
        }
        let sk = &mut self.s[k].as_mut_slice()[..nx * nx];
        for j in 0..nx {
            for i in 0..=j {
                let mut acc = 0.0;
                for r in 0..nu {
                    acc += h[i * s + nx + r] * kk[j * nu + r];
                }
                let v = h[j * s + i] - acc;
                sk[j * nx + i] = v;
                sk[i * nx + j] = v;
                h[j * s + i] = acc;
                h[i * s + j] = acc;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// [`Riccati::step`] as first written, on nalgebra indexing (its eigenvalue floor the
    /// shared [`Riccati::floor_eigenvalues`]): the oracle of the slice kernels.
    #[allow(clippy::too_many_arguments)]
    fn indexed_step(
        r: &mut Riccati,
        k: usize,
        h: &mut DMatrix<f64>,
        fx: &DMatrix<f64>,
        fu: &DMatrix<f64>,
        g: &[f64],
        q: &mut [f64],
        floor: f64,
    ) {
        let (nx, nu) = (r.nx, r.nu);
        let s = nx + nu;
        r.m.view_mut((0, 0), (nx, nx)).copy_from(fx);
        r.m.view_mut((0, nx), (nx, nu)).copy_from(fu);
        let snext = r.s[k + 1].clone();
        for j in 0..s {
            for i in 0..nx {
                let mut acc = 0.0;
                for t in 0..nx {
                    acc += snext[(i, t)] * r.m[(t, j)];
                }
                r.sm[(i, j)] = acc;
            }
        }
        for i in 0..nx {
            let mut acc = 0.0;
            for t in 0..nx {
                acc += snext[(i, t)] * g[t];
            }
            r.sg[i] = acc;
        }
        for j in 0..s {
            for i in 0..=j {
                let mut acc = 0.0;
                for t in 0..nx {
                    acc += r.m[(t, i)] * r.sm[(t, j)];
                }
                let v = 0.5 * (h[(i, j)] + h[(j, i)]) + acc;
                h[(i, j)] = v;
                h[(j, i)] = v;
            }
            let mut acc = 0.0;
            for t in 0..nx {
                acc += r.m[(t, j)] * r.sg[t];
            }
            q[j] += acc;
        }
        // the eigenvalue floor is shared: the oracle checks the index arithmetic around it
        let changed = r.floor_eigenvalues(h, floor);
        for j in 0..nu {
            for i in 0..=j {
                let (mut a, mut b) = (0.0, 0.0);
                for t in 0..nu {
                    let vv = r.vecs[(i, t)] * r.vecs[(j, t)];
                    a += vv * r.quu[(t, t)];
                    b += vv / r.quu[(t, t)];
                }
                if changed {
                    h[(nx + i, nx + j)] = a;
                    h[(nx + j, nx + i)] = a;
                }
                r.inv[(i, j)] = b;
                r.inv[(j, i)] = b;
            }
        }
        for j in 0..nx {
            for i in 0..nu {
                let mut acc = 0.0;
                for t in 0..nu {
                    acc += r.inv[(i, t)] * h[(nx + t, j)];
                }
                r.k[(i, j)] = acc;
            }
        }
        for j in 0..nx {
            for i in 0..=j {
                let mut acc = 0.0;
                for t in 0..nu {
                    acc += h[(nx + t, i)] * r.k[(t, j)];
                }
                let sk = h[(i, j)] - acc;
                r.s[k][(i, j)] = sk;
                r.s[k][(j, i)] = sk;
                h[(i, j)] = acc;
                h[(j, i)] = acc;
            }
        }
    }

    /// The slice kernels of `Riccati::step` (literal sizes for (4, 2) and (6, 2), runtime ones
    /// for (5, 3)) give the indexed recursion's bits over a few knots, with and without a
    /// modified (indefinite) `Q_uu`.
    #[test]
    fn the_slice_kernels_have_the_bits_of_the_indexed_recursion() {
        let val = |i: usize, s: f64| (0.37 * i as f64 + s).sin() * (1.0 + 0.1 * i as f64);
        let mut modified = Vec::new();
        for (nx, nu) in [(4, 2), (6, 2), (5, 3)] {
            let horizon = 3;
            let s = nx + nu;
            for indefinite in [false, true] {
                let (mut a, mut b) = (Riccati::new(nx, nu, horizon), Riccati::new(nx, nu, horizon));
                let st = DMatrix::from_fn(nx, nx, |i, j| {
                    val(i + j, 0.5) + if i == j { 3.0 } else { 0.0 }
                });
                a.s[horizon].copy_from(&st);
                b.s[horizon].copy_from(&st);
                for k in (0..horizon).rev() {
                    let shift = if indefinite { -30.0 } else { 2.0 };
                    let h = DMatrix::from_fn(s, s, |i, j| {
                        val(i * s + j + k, 1.1) + if i == j { shift } else { 0.0 }
                    });
                    let fx = DMatrix::from_fn(nx, nx, |i, j| val(i * nx + j + k, -0.3));
                    let fu = DMatrix::from_fn(nx, nu, |i, j| val(i * nu + j + k, 2.2));
                    let g: Vec<f64> = (0..nx).map(|i| val(i + k, 0.8)).collect();
                    let (mut ha, mut hb) = (h.clone(), h);
                    let (mut qa, mut qb) = (vec![0.1; s], vec![0.1; s]);
                    a.step(k, &mut ha, &fx, &fu, &g, &mut qa, 1e-8);
                    indexed_step(&mut b, k, &mut hb, &fx, &fu, &g, &mut qb, 1e-8);
                    let bits = |m: &[f64]| m.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                    assert_eq!(
                        bits(ha.as_slice()),
                        bits(hb.as_slice()),
                        "{nx}, {nu}, k {k}"
                    );
                    assert_eq!(bits(&qa), bits(&qb));
                    assert_eq!(bits(a.s[k].as_slice()), bits(b.s[k].as_slice()));
                }
                assert_eq!(a.modified, b.modified);
                modified.push(a.modified > 0);
            }
        }
        // both branches of the eigenvalue floor were exercised
        assert!(modified.contains(&true) && modified.contains(&false));
    }
}
