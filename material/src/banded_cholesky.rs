//! Cholesky factorization of a symmetric positive definite matrix that is
//! banded but for its last row and column: the first n unknowns couple
//! only within a half-bandwidth `bw`, the last one with all of them. A
//! texel's normal equations have this shape: the NDF's parabolic-map
//! texels couple with their 8 neighbours (bw = size + 1 in row-major
//! order) and c_d with every texel. Factoring costs O(n·bw²) and each
//! right-hand side O(n·bw); the factor has no fill outside the band and
//! the last row.

/// The lower triangle: row i's columns i − bw ..= i, then the last row.
#[derive(Debug, Clone)]
pub struct ArrowBand {
    n: usize,
    bw: usize,
    /// Row-major, `bw + 1` per row; entry (i, j) at `i·(bw + 1) + bw − (i − j)`.
    band: Vec<f64>,
    /// Row n: columns 0 … n − 1, then the diagonal.
    last: Vec<f64>,
}

impl ArrowBand {
    /// The zero matrix of `n + 1` unknowns, the first `n` within `bw`.
    pub fn zeros(n: usize, bw: usize) -> ArrowBand {
        ArrowBand { n, bw, band: vec![0.0; n * (bw + 1)], last: vec![0.0; n + 1] }
    }

    /// Set entry (i, j) of the banded block, j ≤ i < n, i − j ≤ bw.
    pub fn set(&mut self, i: usize, j: usize, v: f64) {
        debug_assert!(j <= i && i - j <= self.bw && i < self.n);
        self.band[i * (self.bw + 1) + self.bw - (i - j)] = v;
    }

    /// Set entry (n, j) of the last row, j ≤ n.
    pub fn set_last(&mut self, j: usize, v: f64) {
        self.last[j] = v;
    }

    fn at(&self, i: usize, j: usize) -> usize {
        i * (self.bw + 1) + self.bw - (i - j)
    }

    /// A = L·Lᵀ in place; `None` when a pivot is not positive (A is not
    /// positive definite, or too close to it for f64).
    pub fn factor(mut self) -> Option<ArrowBand> {
        let (n, bw) = (self.n, self.bw);
        for i in 0..n {
            let lo = i.saturating_sub(bw);
            for j in lo..=i {
                let mut s = self.band[self.at(i, j)];
                // Σ L(i,k)·L(j,k) over k in lo..j: both rows are contiguous
                // there (j − lo ≤ i − lo ≤ bw).
                let (ri, rj) = (self.at(i, lo), self.at(j, lo));
                for t in 0..j - lo {
                    s -= self.band[ri + t] * self.band[rj + t];
                }
                if j == i {
                    if !(s > 0.0) {
                        return None;
                    }
                    let at = self.at(i, i);
                    self.band[at] = s.sqrt();
                } else {
                    let at = self.at(i, j);
                    self.band[at] = s / self.band[self.at(j, j)];
                }
            }
        }
        for j in 0..n {
            let mut s = self.last[j];
            for k in j.saturating_sub(bw)..j {
                s -= self.last[k] * self.band[self.at(j, k)];
            }
            self.last[j] = s / self.band[self.at(j, j)];
        }
        let s = self.last[n] - self.last[..n].iter().map(|v| v * v).sum::<f64>();
        if !(s > 0.0) {
            return None;
        }
        self.last[n] = s.sqrt();
        Some(self)
    }

    /// x with A·x = `rhs` (n + 1 values), for a factored matrix.
    pub fn solve(&self, rhs: &[f64]) -> Vec<f64> {
        let (n, bw) = (self.n, self.bw);
        let mut y = rhs.to_vec();
        for i in 0..n {
            let mut s = y[i];
            for k in i.saturating_sub(bw)..i {
                s -= self.band[self.at(i, k)] * y[k];
            }
            y[i] = s / self.band[self.at(i, i)];
        }
        y[n] = (y[n] - (0..n).map(|k| self.last[k] * y[k]).sum::<f64>()) / self.last[n];
        // Lᵀ·x = y, from the last unknown back.
        y[n] /= self.last[n];
        let xn = y[n];
        for i in (0..n).rev() {
            let mut s = y[i] - self.last[i] * xn;
            for k in i + 1..(i + bw + 1).min(n) {
                s -= self.band[self.at(k, i)] * y[k];
            }
            y[i] = s / self.band[self.at(i, i)];
        }
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Gaussian elimination with partial pivoting, for reference.
    fn dense_solve(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Vec<f64> {
        let m = b.len();
        for c in 0..m {
            let p = (c..m).max_by(|&x, &y| a[x][c].abs().total_cmp(&a[y][c].abs())).unwrap();
            a.swap(c, p);
            b.swap(c, p);
            for r in c + 1..m {
                let f = a[r][c] / a[c][c];
                for k in c..m {
                    a[r][k] -= f * a[c][k];
                }
                b[r] -= f * b[c];
            }
        }
        let mut x = vec![0.0; m];
        for r in (0..m).rev() {
            x[r] = (b[r] - (r + 1..m).map(|k| a[r][k] * x[k]).sum::<f64>()) / a[r][r];
        }
        x
    }

    #[test]
    fn solves_an_arrowhead_banded_system_as_a_dense_solver_does() {
        // A = Bᵀ·B + I over a 5 × 5 grid's 9-point stencil plus one unknown
        // coupled to all: the shape of a texel's normal equations.
        let (size, n) = (5usize, 25usize);
        let bw = size + 1;
        let mut seed = 7u64;
        let mut rand = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let mut dense = vec![vec![0.0; n + 1]; n + 1];
        for _ in 0..200 {
            // One observation: 4 bilinear neighbours and the last unknown.
            let (i, j) = ((rand() + 0.5) * (size - 1) as f64, (rand() + 0.5) * (size - 1) as f64);
            let (i0, j0) = (i.floor() as usize, j.floor() as usize);
            let mut phi = vec![0.0; n + 1];
            for (di, dj) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                phi[(j0 + dj) * size + i0 + di] += rand() + 0.6;
            }
            phi[n] = rand();
            for a in 0..=n {
                for b in 0..=n {
                    dense[a][b] += phi[a] * phi[b];
                }
            }
        }
        for (a, row) in dense.iter_mut().enumerate() {
            row[a] += 1e-3;
        }
        let mut m = ArrowBand::zeros(n, bw);
        for i in 0..n {
            for j in i.saturating_sub(bw)..=i {
                m.set(i, j, dense[i][j]);
            }
        }
        for j in 0..=n {
            m.set_last(j, dense[n][j]);
        }
        let f = m.factor().expect("positive definite");
        let rhs: Vec<f64> = (0..=n).map(|_| rand()).collect();
        let (x, want) = (f.solve(&rhs), dense_solve(dense, rhs));
        for (a, b) in x.iter().zip(&want) {
            assert!((a - b).abs() <= 1e-9 * (1.0 + b.abs()), "{a} against {b}");
        }
    }

    #[test]
    fn an_indefinite_matrix_is_refused() {
        let mut m = ArrowBand::zeros(2, 1);
        m.set(0, 0, 1.0);
        m.set(1, 0, 2.0);
        m.set(1, 1, 1.0);
        m.set_last(2, 1.0);
        assert!(m.factor().is_none());
    }
}
