//! Truncated PCA of the reflectance-field matrix through its Gram matrix
//! (thesis ch. 4 §2: `M̃ ≈ Σ_{i≤k} σ_i u_i v_iᵀ`, storing `σ_i u_i` as the
//! eigenimage and `v_i` as the weights).
//!
//! `G = M̃ᵀ M̃` (N × N, N = number of images) is accumulated over blocks of
//! [`BLOCK_ROWS`] rows: each block's product (its lower triangle) in f32,
//! summed into f64. Block `b` goes to accumulator `b % TASKS` ([`TASKS`]
//! of them), each summed in increasing `b` and all in order, so the result
//! does not depend on the number of threads. [`blockwise`] is that block
//! loop; [`accumulate_band`] runs it for the Gram matrix and the products
//! `band · Ω` of one band of rows, for a stored matrix ([`gram`]) or one
//! streamed from the images (`sketched_pca`'s pilot and exact route,
//! which also runs its Ritz products through [`blockwise`]). G's
//! eigenvectors are the weights; the eigenimages are `M̃ v_i`, from a
//! second pass ([`Pca::eigenimages`]). No centering: as the thesis notes,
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
use faer::{Accum, Mat, MatRef, Par, Side};
use rayon::prelude::*;

use jnd_storage::scratch::{over_budget, ScratchVec};
use jnd_storage::StoreError;

use crate::field_matrix::FieldMatrix;

/// Eigen-decomposition of the Gram matrix.
#[derive(Debug, Clone)]
pub struct Pca {
    pub rows: usize,
    pub cols: usize,
    /// λ_i = σ_i², descending: all N eigenvalues of G (negative round-off
    /// clamped to 0), or the r Ritz values of `sketched_pca`.
    pub eigenvalues: Vec<f64>,
    /// ‖M̃‖² (the trace of G).
    pub energy: f64,
    /// Unit eigenvectors, `vectors[i][j]` = v_i at image j, in the order of `eigenvalues`.
    pub vectors: Vec<Vec<f64>>,
}

/// Rows per block product: each block's Gram contribution is one f32
/// product, summed into f64.
pub const BLOCK_ROWS: usize = 4096;
/// Gram accumulators: block `b` (counted over the whole pass) is summed
/// into accumulator `b % TASKS`, in increasing `b`, and the accumulators
/// in order, so the result is the same for any thread count.
pub const TASKS: usize = 16;
/// Rows per band when a stored matrix is streamed.
const MATRIX_BAND_ROWS: usize = 64 * BLOCK_ROWS;

/// The `TASKS` partial sums of a Gram matrix (or any block product) being
/// accumulated.
pub struct GramSum {
    partials: Vec<Mat<f64>>,
    /// Blocks summed so far (the next block's index).
    blocks: usize,
}

impl GramSum {
    /// For an `n × n` Gram matrix (its lower triangle).
    pub fn new(n: usize) -> GramSum {
        GramSum::with_shape(n, n)
    }

    /// For an `n × m` block product.
    pub fn with_shape(n: usize, m: usize) -> GramSum {
        GramSum { partials: (0..TASKS).map(|_| Mat::zeros(n, m)).collect(), blocks: 0 }
    }

    /// The sum, symmetric (from the lower triangles).
    pub fn finish(&self) -> Mat<f64> {
        let n = self.partials[0].nrows();
        let mut g = Mat::<f64>::zeros(n, n);
        for p in &self.partials {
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

    /// The sum of the whole partial matrices, in order.
    pub fn total(&self) -> Mat<f64> {
        let mut t = Mat::<f64>::zeros(self.partials[0].nrows(), self.partials[0].ncols());
        for p in &self.partials {
            t += p;
        }
        t
    }
}

/// Per-thread work space of [`blockwise`]: an `N × m` product and a block
/// of sketch rows.
pub(crate) struct BlockScratch {
    pub product: Mat<f32>,
    pub sketch: Mat<f32>,
}

/// Run `work` on every block of [`BLOCK_ROWS`] rows of `band`, in
/// parallel: with the block, the accumulator it goes into (block `b`
/// counted over the whole pass into accumulator `b % TASKS`, in increasing
/// `b`, when `sums` is given) and the block's pieces of the `out` slices
/// (each `band.nrows()` long). `shape` is the scratch product's `N × m`.
pub(crate) fn blockwise(
    band: MatRef<'_, f32>,
    mut sums: Option<&mut GramSum>,
    shape: (usize, usize),
    sketch_columns: usize,
    out: Vec<&mut [f32]>,
    work: impl Fn(&mut BlockScratch, MatRef<'_, f32>, Option<&mut Mat<f64>>, &mut [&mut [f32]]) + Sync,
) {
    let rows = band.nrows();
    let blocks = rows.div_ceil(BLOCK_ROWS);
    let mut per_block: Vec<Vec<&mut [f32]>> = (0..blocks).map(|_| Vec::with_capacity(out.len())).collect();
    for col in out {
        assert_eq!(col.len(), rows, "output slices cover the band");
        for (b, piece) in col.chunks_mut(BLOCK_ROWS).enumerate() {
            per_block[b].push(piece);
        }
    }
    let first = sums.as_ref().map_or(0, |g| g.blocks);
    let mut groups: Vec<Vec<(usize, Vec<&mut [f32]>)>> = (0..TASKS).map(|_| Vec::new()).collect();
    for (b, slices) in per_block.into_iter().enumerate() {
        groups[(first + b) % TASKS].push((b, slices));
    }
    let accs: Vec<Option<&mut Mat<f64>>> = match sums.as_mut() {
        Some(g) => g.partials.iter_mut().map(Some).collect(),
        None => (0..TASKS).map(|_| None).collect(),
    };
    accs.into_par_iter().zip(groups).for_each_init(
        || BlockScratch { product: Mat::zeros(shape.0, shape.1), sketch: Mat::zeros(BLOCK_ROWS, sketch_columns) },
        |scratch, (mut acc, group)| {
            for (b, mut slices) in group {
                let r0 = b * BLOCK_ROWS;
                let r1 = (r0 + BLOCK_ROWS).min(rows);
                work(scratch, band.subrows(r0, r1 - r0), acc.as_deref_mut(), &mut slices);
            }
        },
    );
    if let Some(g) = sums {
        g.blocks += blocks;
    }
}

/// `block · omega` into the scratch's first rows, copied to the block's
/// `slices` (one per column of omega).
pub(crate) fn sketch_block(scratch: &mut BlockScratch, a: MatRef<'_, f32>, omega: MatRef<'_, f32>, slices: &mut [&mut [f32]]) {
    let mut dst = scratch.sketch.as_mut().subrows_mut(0, a.nrows());
    matmul(dst.as_mut(), Accum::Replace, a, omega, 1.0f32, Par::Seq);
    crate::simd_state::clear_upper();
    for (i, out) in slices.iter_mut().enumerate() {
        out.copy_from_slice(dst.as_ref().col(i).try_as_col_major().expect("a column of an owned matrix is contiguous").as_slice());
    }
}

/// One band of rows (`band`, `rows × N`) of the matrix: add `bandᵀ band` to
/// `gram` (when given) and store `band · omega` (when given; `N × s`) into
/// `out`, whose `s` slices are the band's rows of the output columns.
/// Blocks of [`BLOCK_ROWS`] run in parallel.
pub fn accumulate_band(band: MatRef<'_, f32>, gram: Option<&mut GramSum>, omega: Option<MatRef<'_, f32>>, out: Vec<&mut [f32]>) {
    let n = band.ncols();
    let s = omega.map_or(0, |o| o.ncols());
    assert_eq!(out.len(), s, "one output slice per column of omega");
    let shape = if gram.is_some() { (n, n) } else { (0, 0) };
    blockwise(band, gram, shape, s, out, |scratch, a, acc, slices| {
        if let Some(acc) = acc {
            // Lower triangle only: G is symmetric, half the work.
            triangular::matmul(
                scratch.product.as_mut(),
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
                    acc[(i, j)] += scratch.product[(i, j)] as f64;
                }
            }
        }
        if let Some(omega) = omega {
            sketch_block(scratch, a, omega, slices);
        }
    });
}

/// `out[c]`'s rows `r0..r1`, for every column `c` of a term-major array of
/// `rows`-long columns.
pub fn column_rows(out: &mut [f32], rows: usize, r0: usize, r1: usize) -> Vec<&mut [f32]> {
    out.chunks_mut(rows.max(1)).map(|c| &mut c[r0..r1]).collect()
}

/// `G = M̃ᵀ M̃` of a stored matrix, deterministic for any thread count.
pub fn gram(m: &FieldMatrix, budget: Option<u64>) -> Mat<f64> {
    let mut sum = GramSum::new(m.cols);
    for r0 in (0..m.rows).step_by(MATRIX_BAND_ROWS) {
        let r1 = (r0 + MATRIX_BAND_ROWS).min(m.rows);
        accumulate_band(m.block(r0, r1), Some(&mut sum), None, Vec::new());
        if over_budget(budget) {
            m.release();
        }
    }
    sum.finish()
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
        let v = self.weights_f32(n, k);
        for r0 in (0..rows).step_by(MATRIX_BAND_ROWS) {
            let r1 = (r0 + MATRIX_BAND_ROWS).min(rows);
            accumulate_band(m.block(r0, r1), None, Some(v.as_ref()), column_rows(&mut out, rows, r0, r1));
            if over_budget(budget) {
                m.release();
            }
        }
        Ok(out)
    }

    /// The first `k` eigenvectors as the columns of an `n × k` f32 matrix.
    pub fn weights_f32(&self, n: usize, k: usize) -> Mat<f32> {
        Mat::<f32>::from_fn(n, k, |j, i| self.vectors[i][j] as f32)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::Transform;

    /// Uniform noise in [−0.5, 0.5] from a xorshift generator (tests).
    pub(crate) fn noise(seed: u32) -> impl FnMut() -> f32 {
        let mut s = seed;
        move || {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            (s as f32 / u32::MAX as f32) - 0.5
        }
    }

    /// A rank-3 matrix plus small noise, as columns.
    fn low_rank(rows: usize, cols: usize, noise: f32) -> Vec<Vec<f32>> {
        let mut rnd = self::noise(0x9E37_79B9);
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
