//! Truncated PCA of the reflectance-field matrix through its Gram matrix
//! (thesis ch. 4 §2: `M̃ ≈ Σ_{i≤k} σ_i u_i v_iᵀ`, storing `σ_i u_i` as the
//! eigenimage and `v_i` as the weights).
//!
//! `G = M̃ᵀ M̃` (N × N, N = number of images) is accumulated over blocks of
//! [`BLOCK_ROWS`] rows: each block's product (its lower triangle) in f32,
//! summed into f64. The
//! blocks are split into [`TASKS`] fixed contiguous ranges, summed in order
//! inside and across ranges, so the result does not depend on the number of
//! threads. Its eigenvectors are the weights; the eigenimages are `M̃ v_i`,
//! computed in a second streaming pass. No centering: as the thesis notes,
//! the first term then carries the mean image.
//!
//! Cost: `rows · N² / 2` multiply-adds for G, `rows · N · k` for the eigenimages;
//! memory beyond the matrix itself: `TASKS` Gram accumulators (N² f64 each)
//! and one `N × N` f32 block product per thread.
//!
//! Error: the squared Frobenius residual of the rank-k approximation is
//! `‖M̃‖² − Σ_{i≤k} λ_i`, so the log-space RMS for any k is known before a
//! single eigenimage is computed ([`Pca::rms`], [`Pca::terms_for_rms`]).

use std::path::Path;

use faer::linalg::matmul::triangular::{self, BlockStructure};
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par, Side};
use rayon::prelude::*;

use jnd_storage::scratch::{over_budget, ScratchVec};
use jnd_storage::StoreError;

use crate::field_matrix::FieldMatrix;

pub const BLOCK_ROWS: usize = 4096;
pub const TASKS: usize = 16;

/// Eigen-decomposition of the Gram matrix.
#[derive(Debug, Clone)]
pub struct Pca {
    pub rows: usize,
    pub cols: usize,
    /// Eigenvalues λ_i = σ_i², descending, all N of them (negative round-off clamped to 0).
    pub eigenvalues: Vec<f64>,
    /// ‖M̃‖² (the trace of G).
    pub energy: f64,
    /// Unit eigenvectors, `vectors[i][j]` = v_i at image j, in the order of `eigenvalues`.
    pub vectors: Vec<Vec<f64>>,
}

/// `G = M̃ᵀ M̃`, deterministic for any thread count.
pub fn gram(m: &FieldMatrix, budget: Option<u64>) -> Mat<f64> {
    let n = m.cols;
    let blocks = m.rows.div_ceil(BLOCK_ROWS);
    let partials: Vec<Mat<f64>> = (0..TASKS)
        .into_par_iter()
        .map(|t| {
            let mut acc = Mat::<f64>::zeros(n, n);
            let mut prod = Mat::<f32>::zeros(n, n);
            for b in (t * blocks / TASKS)..((t + 1) * blocks / TASKS) {
                let a = m.block(b * BLOCK_ROWS, ((b + 1) * BLOCK_ROWS).min(m.rows));
                // Lower triangle only: G is symmetric, half the work.
                triangular::matmul(
                    prod.as_mut(),
                    BlockStructure::TriangularLower,
                    Accum::Replace,
                    a.transpose(),
                    BlockStructure::Rectangular,
                    a,
                    BlockStructure::Rectangular,
                    1.0f32,
                    Par::Seq,
                );
                crate::simd_state::clear_upper();
                for j in 0..n {
                    for i in j..n {
                        acc[(i, j)] += prod[(i, j)] as f64;
                    }
                }
                if over_budget(budget) {
                    m.release();
                }
            }
            acc
        })
        .collect();
    let mut g = Mat::<f64>::zeros(n, n);
    for p in &partials {
        for j in 0..n {
            for i in j..n {
                g[(i, j)] += p[(i, j)];
            }
        }
    }
    for j in 0..n {
        for i in j + 1..n {
            g[(j, i)] = g[(i, j)];
        }
    }
    g
}

impl Pca {
    /// Decompose `M̃` through its Gram matrix.
    pub fn of(m: &FieldMatrix, budget: Option<u64>) -> Pca {
        Pca::from_gram(&gram(m, budget), m.rows)
    }

    pub fn from_gram(g: &Mat<f64>, rows: usize) -> Pca {
        let n = g.nrows();
        let energy = (0..n).map(|i| g[(i, i)]).sum::<f64>();
        let (mut eigenvalues, mut vectors) = (Vec::with_capacity(n), Vec::with_capacity(n));
        if n > 0 {
            // G is symmetric positive semi-definite by construction; faer's
            // solver returns ascending eigenvalues.
            let e = g.self_adjoint_eigen(Side::Lower).expect("the eigensolver converges on a symmetric matrix");
            crate::simd_state::clear_upper_everywhere();
            for c in (0..n).rev() {
                eigenvalues.push(e.S()[c].max(0.0));
                let mut v: Vec<f64> = (0..n).map(|r| e.U()[(r, c)]).collect();
                // Deterministic sign: the largest component is positive.
                let big = v.iter().enumerate().fold(0, |b, (i, x)| if x.abs() > v[b].abs() { i } else { b });
                if v[big] < 0.0 {
                    v.iter_mut().for_each(|x| *x = -*x);
                }
                vectors.push(v);
            }
        }
        Pca { rows, cols: n, eigenvalues, energy, vectors }
    }

    /// Log-space (transformed-domain) RMS of the rank-k approximation over
    /// all matrix entries.
    pub fn rms(&self, k: usize) -> f64 {
        let kept: f64 = self.eigenvalues.iter().take(k).sum();
        let count = (self.rows * self.cols).max(1) as f64;
        ((self.energy - kept).max(0.0) / count).sqrt()
    }

    /// The fewest terms whose RMS is at most `target` (at most N).
    pub fn terms_for_rms(&self, target: f64) -> usize {
        (1..=self.cols).find(|&k| self.rms(k) <= target).unwrap_or(self.cols)
    }

    /// The first `k` eigenimages `M̃ v_i` (= σ_i u_i), term-major: term i
    /// occupies `[i · rows, (i + 1) · rows)` of the returned scratch array.
    pub fn eigenimages(&self, m: &FieldMatrix, k: usize, dir: &Path, budget: Option<u64>) -> Result<ScratchVec<f32>, StoreError> {
        let (rows, n) = (m.rows, m.cols);
        let k = k.min(self.vectors.len());
        let mut out: ScratchVec<f32> = ScratchVec::filled(dir, "eigenimages.f32", rows * k, 0.0)?;
        let v = Mat::<f32>::from_fn(n, k, |j, i| self.vectors[i][j] as f32);
        // For each block of rows, the k output slices it fills.
        let blocks = rows.div_ceil(BLOCK_ROWS);
        let mut per_block: Vec<Vec<&mut [f32]>> = (0..blocks).map(|_| Vec::with_capacity(k)).collect();
        for term in out.chunks_mut(rows.max(1)).take(k) {
            for (b, piece) in term.chunks_mut(BLOCK_ROWS).enumerate() {
                per_block[b].push(piece);
            }
        }
        per_block.into_par_iter().enumerate().for_each_init(
            || Mat::<f32>::zeros(BLOCK_ROWS, k),
            |e, (b, mut slices)| {
                let r0 = b * BLOCK_ROWS;
                let r1 = (r0 + BLOCK_ROWS).min(rows);
                let a = m.block(r0, r1);
                let mut dst = e.as_mut().subrows_mut(0, r1 - r0);
                matmul(dst.as_mut(), Accum::Replace, a, v.as_ref(), 1.0f32, Par::Seq);
                crate::simd_state::clear_upper();
                for (i, s) in slices.iter_mut().enumerate() {
                    for (r, x) in s.iter_mut().enumerate() {
                        *x = dst[(r, i)];
                    }
                }
                if over_budget(budget) {
                    m.release();
                }
            },
        );
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Transform;

    /// A rank-3 matrix plus small noise, as columns.
    fn low_rank(rows: usize, cols: usize, noise: f32) -> Vec<Vec<f32>> {
        let mut s = 0x9E37_79B9u32;
        let mut rnd = move || {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            (s as f32 / u32::MAX as f32) - 0.5
        };
        let basis: Vec<Vec<f32>> = (0..3).map(|_| (0..rows).map(|_| rnd()).collect()).collect();
        (0..cols)
            .map(|j| {
                let w = [1.0 + j as f32 * 0.1, (j as f32 * 0.7).sin(), (j as f32 * 0.3).cos() * 0.5];
                (0..rows).map(|r| (0..3).map(|b| w[b] * basis[b][r]).sum::<f32>() + noise * rnd()).collect()
            })
            .collect()
    }

    fn dense(cols: &[Vec<f32>]) -> Mat<f64> {
        Mat::from_fn(cols[0].len(), cols.len(), |r, c| cols[c][r] as f64)
    }

    /// Against a dense SVD: the same singular values, a small subspace angle,
    /// and the reconstruction error the eigenvalues predict.
    #[test]
    fn matches_dense_svd() {
        let dir = tempfile::tempdir().unwrap();
        let (rows, n) = (3 * 1000 + 7, 24);
        let cols = low_rank(rows, n, 0.01);
        let m = FieldMatrix::from_columns(dir.path(), &cols, Transform::Linear).unwrap();
        let pca = Pca::of(&m, None);
        let a = dense(&cols);
        let svd = a.thin_svd().unwrap();
        // The signal's singular values to 1e-4; the noise's ones (squared
        // in G, so they keep fewer digits) to 1 %.
        for i in 0..6 {
            let s = svd.S()[i];
            let tol = if i < 3 { 1e-4 * s.max(1.0) } else { 0.01 * s };
            assert!((pca.eigenvalues[i].sqrt() - s).abs() <= tol, "σ_{i}: {} vs {s}", pca.eigenvalues[i].sqrt());
        }
        // Subspace of the top 3 right singular vectors: |V_svdᵀ V_pca| has all
        // singular values ≈ 1 (cos of the principal angles).
        let k = 3;
        let vp = Mat::<f64>::from_fn(n, k, |j, i| pca.vectors[i][j]);
        let vs = svd.V().subcols(0, k).to_owned();
        let c = vs.transpose() * &vp;
        let cos = c.thin_svd().unwrap();
        for i in 0..k {
            assert!(cos.S()[i] > 1.0 - 1e-6, "principal angle cos {}", cos.S()[i]);
        }
        // Reconstruction through the eigenimages.
        let e = pca.eigenimages(&m, k, dir.path(), None).unwrap();
        let mut se = 0.0f64;
        for j in 0..n {
            for r in 0..rows {
                let approx: f64 = (0..k).map(|i| e[i * rows + r] as f64 * pca.vectors[i][j]).sum();
                se += (approx - a[(r, j)]).powi(2);
            }
        }
        let rms = (se / (rows * n) as f64).sqrt();
        assert!((rms - pca.rms(k)).abs() <= 0.02 * pca.rms(k) + 1e-6, "measured {rms} predicted {}", pca.rms(k));
        assert!(pca.rms(k) < 0.0035, "noise level 0.01/√12 ≈ 0.0029: {}", pca.rms(k));
        assert_eq!(pca.terms_for_rms(0.01), 3);
    }

    #[test]
    fn gram_is_deterministic_across_thread_counts() {
        let dir = tempfile::tempdir().unwrap();
        let cols = low_rank(3 * 5000, 9, 0.1);
        let m = FieldMatrix::from_columns(dir.path(), &cols, Transform::Linear).unwrap();
        let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap().install(|| gram(&m, None));
        let two = rayon::ThreadPoolBuilder::new().num_threads(3).build().unwrap().install(|| gram(&m, None));
        assert!((0..9).all(|i| (0..9).all(|j| one[(i, j)].to_bits() == two[(i, j)].to_bits())));
    }
}
