//! LU factorisation with partial pivoting of a square band matrix, for the KKT systems of the
//! sensitivities: their knot-by-knot ordering makes them banded, so factorising costs
//! O(n·b²) and each solve O(n·b) for n unknowns and half-bandwidth b (LAPACK's `gbtrf`/`gbtrs`
//! scheme: row interchanges within the band, U's band widened by the lower bandwidth).

/// A square matrix with `kl` sub- and `ku` super-diagonals, factorised in place as
/// `P_{n−1} L_{n−1} … P_0 L_0 A = U` by [`BandedLu::factorise`].
#[derive(Clone, Debug)]
pub(crate) struct BandedLu {
    n: usize,
    kl: usize,
    ku: usize,
    /// Row i holds columns `i − kl … i + ku + kl` (the extra kl for the fill-in of pivoting).
    width: usize,
    a: Vec<f64>,
    pivots: Vec<usize>,
    /// The multipliers of L by column (`kl` per column, row c+1+i at c·kl + i): the forward
    /// substitution reads them contiguously.
    lower: Vec<f64>,
    /// Per row of U, one past its last non-zero column: the back substitution stops there
    /// (the zeros beyond change no sum).
    upper_end: Vec<usize>,
    factorised: bool,
}

/// Why a factorisation failed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct SingularPivot {
    /// The column whose pivot vanished.
    pub column: usize,
    /// The largest |pivot| found there, relative to the largest |entry| of the matrix.
    pub relative_pivot: f64,
}

impl BandedLu {
    /// A zero n × n matrix with bandwidths `kl`, `ku`.
    pub fn zeros(n: usize, kl: usize, ku: usize) -> Self {
        let width = 2 * kl + ku + 1;
        Self {
            n,
            kl,
            ku,
            width,
            a: vec![0.0; n * width],
            pivots: vec![0; n],
            lower: vec![0.0; n * kl],
            upper_end: vec![0; n],
            factorised: false,
        }
    }

    /// Order n.
    pub fn order(&self) -> usize {
        self.n
    }

    #[inline]
    fn index(&self, i: usize, j: usize) -> usize {
        debug_assert!(j + self.kl >= i && j <= i + self.ku + self.kl);
        i * self.width + (j + self.kl - i)
    }

    /// Adds `value` to entry (i, j), which must lie within the bands.
    pub fn add(&mut self, i: usize, j: usize, value: f64) {
        assert!(
            j + self.kl >= i && j <= i + self.ku,
            "entry ({i}, {j}) outside the bands ({}, {})",
            self.kl,
            self.ku
        );
        let at = self.index(i, j);
        self.a[at] += value;
    }

    /// Gaussian elimination with partial pivoting; an error names the first column whose pivot
    /// is below `tolerance` times the largest entry.
    pub fn factorise(&mut self, tolerance: f64) -> Result<(), SingularPivot> {
        let (n, kl, ku) = (self.n, self.kl, self.ku);
        let scale = self
            .a
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs()))
            .max(f64::MIN_POSITIVE);
        for c in 0..n {
            let last_row = (c + kl).min(n - 1);
            let mut p = c;
            let mut best = self.a[self.index(c, c)].abs();
            for r in c + 1..=last_row {
                let v = self.a[self.index(r, c)].abs();
                if v > best {
                    best = v;
                    p = r;
                }
            }
            // (a NaN pivot fails too)
            if best.is_nan() || best <= tolerance * scale {
                return Err(SingularPivot {
                    column: c,
                    relative_pivot: best / scale,
                });
            }
            self.pivots[c] = p;
            let last_col = (c + ku + kl).min(n - 1);
            if p != c {
                for j in c..=last_col {
                    let (ic, ip) = (self.index(c, j), self.index(p, j));
                    self.a.swap(ic, ip);
                }
            }
            let pivot = self.a[self.index(c, c)];
            // row c's columns c+1…last_col, and the rows below it, as slices (row r's column j
            // is at r·width + j + kl − r): the update is a contiguous axpy per row
            let m = last_col - c;
            let w = self.width;
            let (upper, lower) = self.a.split_at_mut((c + 1) * w);
            let row_c = &upper[c * w + kl + 1..c * w + kl + 1 + m];
            for r in c + 1..=last_row {
                let start = (r - c - 1) * w + c + kl - r;
                let row_r = &mut lower[start..start + m + 1];
                let l = row_r[0] / pivot;
                row_r[0] = l;
                self.lower[c * kl + r - c - 1] = l;
                if l == 0.0 {
                    continue;
                }
                for (x, u) in row_r[1..].iter_mut().zip(row_c) {
                    *x -= l * u;
                }
            }
        }
        for i in 0..n {
            let row = &self.a
                [i * self.width + kl..i * self.width + kl + 1 + ((i + ku + kl).min(n - 1) - i)];
            self.upper_end[i] = i + 1 + row.iter().rposition(|&v| v != 0.0).unwrap_or(0);
        }
        self.factorised = true;
        Ok(())
    }

    /// Solves `A x = b` in place (after [`BandedLu::factorise`]).
    pub fn solve(&self, b: &mut [f64]) {
        assert!(self.factorised && b.len() == self.n);
        let (n, kl) = (self.n, self.kl);
        for c in 0..n {
            let p = self.pivots[c];
            if p != c {
                b.swap(c, p);
            }
            let bc = b[c];
            if bc != 0.0 {
                let last = (c + kl).min(n - 1);
                let l = &self.lower[c * kl..c * kl + (last - c)];
                for (br, l) in b[c + 1..=last].iter_mut().zip(l) {
                    *br -= l * bc;
                }
            }
        }
        for i in (0..n).rev() {
            let row = i * self.width;
            let end = self.upper_end[i];
            let u = &self.a[row + kl + 1..row + kl + (end - i)];
            let s = u
                .iter()
                .zip(&b[i + 1..end])
                .fold(b[i], |s, (a, x)| s - a * x);
            b[i] = s / self.a[row + kl];
        }
    }
}

/// Right-hand sides solved together by [`BandedLu::solve_block`]: one row of the system holds
/// this many columns side by side, so the substitutions run over contiguous lanes.
pub(crate) const BLOCK: usize = 8;

impl BandedLu {
    /// Solves `A X = B` in place for up to [`BLOCK`] right-hand sides at once, row `i` of `B`
    /// in `b[i]` (unused lanes may hold anything; they do not touch the others). Every
    /// row of `B` before `first` must be zero: the forward substitution starts at column
    /// `first − kl`, since no row interchange or elimination of an earlier column touches a
    /// non-zero entry. Each lane gets the operations of [`BandedLu::solve`] in the same
    /// order, so the same numbers (equal as `f64`, the sign of a zero aside: `solve` skips the
    /// eliminations of a zero entry, which here run when another lane's entry is not zero).
    pub fn solve_block(&self, b: &mut [[f64; BLOCK]], first: usize) {
        assert!(self.factorised && b.len() == self.n);
        let (n, kl) = (self.n, self.kl);
        for c in first.saturating_sub(kl)..n {
            let p = self.pivots[c];
            if p != c {
                b.swap(c, p);
            }
            let bc = b[c];
            if bc.iter().all(|&v| v == 0.0) {
                continue;
            }
            let last = (c + kl).min(n - 1);
            let l = &self.lower[c * kl..c * kl + (last - c)];
            for (br, &l) in b[c + 1..=last].iter_mut().zip(l) {
                for (x, y) in br.iter_mut().zip(&bc) {
                    *x -= l * y;
                }
            }
        }
        for i in (0..n).rev() {
            let row = i * self.width;
            let end = self.upper_end[i];
            let u = &self.a[row + kl + 1..row + kl + (end - i)];
            let mut s = b[i];
            for (&a, x) in u.iter().zip(&b[i + 1..end]) {
                for (s, y) in s.iter_mut().zip(x) {
                    *s -= a * y;
                }
            }
            let pivot = self.a[row + kl];
            for v in s.iter_mut() {
                *v /= pivot;
            }
            b[i] = s;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};

    fn banded_matrix(n: usize, kl: usize, ku: usize, seed: u64) -> DMatrix<f64> {
        let mut s = seed;
        let mut next = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        DMatrix::from_fn(n, n, |i, j| {
            if j + kl >= i && j <= i + ku {
                // small diagonal: pivoting is needed
                if i == j {
                    0.01 * next()
                } else {
                    next()
                }
            } else {
                0.0
            }
        })
    }

    /// `a` in band storage (its entries outside the bands must be zero).
    fn band_of(a: &DMatrix<f64>, kl: usize, ku: usize) -> BandedLu {
        let n = a.nrows();
        let mut lu = BandedLu::zeros(n, kl, ku);
        for i in 0..n {
            for j in 0..n {
                if a[(i, j)] != 0.0 {
                    lu.add(i, j, a[(i, j)]);
                }
            }
        }
        lu
    }

    #[test]
    fn solves_like_dense_lu() {
        for (n, kl, ku) in [(1, 0, 0), (7, 2, 3), (40, 5, 5), (33, 1, 4), (25, 6, 2)] {
            let a = banded_matrix(n, kl, ku, n as u64 + 17);
            let mut lu = band_of(&a, kl, ku);
            lu.factorise(1e-14).unwrap();
            let b = DVector::from_fn(n, |i, _| (i as f64 * 0.37).sin());
            let mut x = b.as_slice().to_vec();
            lu.solve(&mut x);
            let want = a.clone().lu().solve(&b).unwrap();
            let err = (DVector::from_vec(x) - &want).amax();
            assert!(err < 1e-9 * (1.0 + want.amax()), "n={n}: {err}");
        }
    }

    /// The substitutions over the whole band, reading L in place (the solve before the
    /// contiguous multipliers and the trimmed rows of U).
    fn solve_full_band(lu: &BandedLu, b: &mut [f64]) {
        let (n, kl, ku) = (lu.n, lu.kl, lu.ku);
        for c in 0..n {
            b.swap(c, lu.pivots[c]);
            let bc = b[c];
            for r in c + 1..=(c + kl).min(n - 1) {
                b[r] -= lu.a[lu.index(r, c)] * bc;
            }
        }
        for i in (0..n).rev() {
            let mut s = b[i];
            for j in i + 1..=(i + ku + kl).min(n - 1) {
                s -= lu.a[lu.index(i, j)] * b[j];
            }
            b[i] = s / lu.a[lu.index(i, i)];
        }
    }

    /// Skipping the zeros of U and reading L by column changes no bit of the solution.
    #[test]
    fn solve_equals_the_full_band_substitutions_bitwise() {
        for (n, kl, ku) in [(7, 2, 3), (40, 5, 5), (33, 1, 4), (25, 6, 2), (60, 3, 3)] {
            let a = banded_matrix(n, kl, ku, 3 * n as u64 + 1);
            let mut lu = band_of(&a, kl, ku);
            lu.factorise(1e-14).unwrap();
            let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.61).cos()).collect();
            let (mut x, mut y) = (b.clone(), b);
            lu.solve(&mut x);
            solve_full_band(&lu, &mut y);
            let bits = |v: &[f64]| v.iter().map(|e| e.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&x), bits(&y), "n={n}, kl={kl}, ku={ku}");
        }
    }

    /// The block solve gives every lane the single solve's numbers, with rows before `first`
    /// zero, for every lane count.
    #[test]
    fn block_solve_equals_single_solves() {
        for (n, kl, ku) in [(7, 2, 3), (40, 5, 5), (33, 1, 4), (25, 6, 2), (60, 3, 3)] {
            let a = banded_matrix(n, kl, ku, 5 * n as u64 + 3);
            let mut lu = band_of(&a, kl, ku);
            lu.factorise(1e-14).unwrap();
            for first in [0, 1, n / 2, n - 1] {
                let mut block = vec![[0.0; BLOCK]; n];
                let mut singles = Vec::new();
                for lane in 0..BLOCK {
                    // lane 3 all zero; the others zero before `first` and at a few rows
                    let b: Vec<f64> = (0..n)
                        .map(|i| {
                            if i < first || lane == 3 || (i + lane) % 5 == 0 {
                                0.0
                            } else {
                                ((i * (lane + 1)) as f64 * 0.43).sin()
                            }
                        })
                        .collect();
                    for (row, v) in block.iter_mut().zip(&b) {
                        row[lane] = *v;
                    }
                    let mut x = b;
                    lu.solve(&mut x);
                    singles.push(x);
                }
                lu.solve_block(&mut block, first);
                for (lane, x) in singles.iter().enumerate() {
                    for i in 0..n {
                        assert_eq!(
                            block[i][lane], x[i],
                            "n={n} first={first} lane={lane} row={i}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn reports_a_singular_matrix() {
        let mut lu = BandedLu::zeros(3, 1, 1);
        for (i, j, v) in [
            (0, 0, 1.0),
            (0, 1, 2.0),
            (1, 0, 2.0),
            (1, 1, 4.0),
            (2, 2, 1.0),
        ] {
            lu.add(i, j, v);
        }
        let err = lu.factorise(1e-12).unwrap_err();
        assert_eq!(err.column, 1);
    }
}
