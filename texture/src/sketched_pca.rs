//! The truncated PCA of a reflectance field (thesis ch. 4 §2) in one pass
//! over its rows: the Rayleigh–Ritz approximation in a sketch that a pilot
//! points at the leading components, with its exact error, without storing
//! the matrix or forming all of `G = M̃ᵀM̃`.
//!
//! The exact route (`gram_pca`) costs `rows · N²/2` multiply-adds for G and
//! reads the matrix a second time for the eigenimages `M̃ v_i`. Here the
//! images are read once, band by band, at `2 · rows · N · s`:
//!
//! 1. **Pilot.** `G_p` over a spread of about 1/16 of the rows
//!    ([`PILOT_FRACTION`], whole granules, at least [`MIN_PILOT_STRIPS`]
//!    strips); its `s` leading eigenvectors are the sketch directions `Ω`
//!    (`N × s`, orthonormal), `s` = [`sketch_columns`] of the pilot's term
//!    count.
//! 2. **The pass.** Per block `A` of rows: `Y_A = AΩ` (kept: `Y` is
//!    `rows × s`, term-major, in memory), `C += AᵀY_A` (`N × s`) and the
//!    column energies `‖A e_j‖²`, summed in f64 block by block as
//!    `gram_pca` sums G (the same bits for any thread count). The pilot's
//!    strips are read twice, 1/16 to 1/8 of the images.
//! 3. **Rayleigh–Ritz.** `K = YᵀY = ΩᵀC`. With `D = diag(K)^−½` and the
//!    eigenpairs `DKD = WΛWᵀ` above round-off (rank r), `Z = DWΛ^−½` makes
//!    `Q = YZ` orthonormal, a basis of `range(Y)`, and `B = QᵀM̃ = ZᵀCᵀ`
//!    (`r × N`) needs no second look at the matrix. Its SVD `B = UΣVᵀ`
//!    gives the weights `v_i` and the eigenimages
//!    `e_i = Q u_i σ_i = Y (Z u_i σ_i)`. `Σ_{i≤k} e_i v_iᵀ` is the best
//!    rank-k approximation whose images lie in `range(Y)`; since
//!    `M̃ − QB ⊥ range(Y)`, its squared error is exactly
//!    `‖M̃‖² − Σ_{i≤k} σ_i²`, so `Pca::rms` and the term choice (`--rms`)
//!    hold for it as they do for the exact eigenpairs. It exceeds the exact
//!    truncation's by what `range(Y)` misses of the leading singular
//!    subspace (measured: docs/lightfield.md).
//! 4. **Fallback.** When the terms asked exceed r (a `--rms` target the
//!    sketch cannot reach, a pilot that saw fewer terms), or half the
//!    memory budget holds fewer than [`MIN_OVERSAMPLING`] columns beyond the
//!    terms expected (a sketch that does not fit whole is cut down to what
//!    fits), the exact route runs instead: a pass
//!    for G, its eigenpairs, a pass for `M̃ v_i`.
//!
//! Units: those of the transformed matrix. Memory: one band of every column
//! (at most [`BAND_BYTES`]), the sketch (`rows · s` f32, at most half the
//! budget), `TASKS` accumulators of `N × (s + 1)` f64.

use std::time::Instant;

use faer::{Mat, MatRef, Side};

use crate::field_bands::RowBands;
use crate::field_matrix::FieldError;
use crate::gram_pca::{accumulate_band, blockwise, column_rows, sketch_block, GramSum, Pca, BLOCK_ROWS};

/// Share of the rows the pilot reads.
pub const PILOT_FRACTION: f64 = 1.0 / 16.0;
/// The pilot reads at least this many strips (or every granule).
pub const MIN_PILOT_STRIPS: usize = 8;
/// One band of every column takes at most this many bytes.
pub const BAND_BYTES: usize = 64 << 20;
/// Eigenvalues of the scaled `YᵀY` below this share of the largest are
/// round-off: their directions are dropped from the Ritz basis.
const RANK_TOLERANCE: f64 = 1e-10;

/// A sketch cut down to fit the memory budget keeps at least this many
/// columns beyond the terms expected (else the exact route runs).
pub const MIN_OVERSAMPLING: usize = 4;

/// Sketch directions for `k` expected terms: `k + ⌈k/2⌉ + 8` (measured
/// against `2k + 8` and `k + 8` in docs/lightfield.md).
pub fn sketch_columns(k: usize) -> usize {
    k + k.div_ceil(2) + 8
}

/// What the pass did, for the report.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct SketchReport {
    pub pilot_rows: usize,
    pub sketch_columns: usize,
    /// Directions of the sketch the Ritz basis kept (r).
    pub ritz_rank: usize,
    /// `‖M̃ − QB‖² / ‖M̃‖²`: the share of the matrix's energy outside the
    /// sketch, which no number of Ritz terms recovers.
    pub outside_share: f64,
    /// The exact route ran instead (terms beyond the sketch, or no room
    /// for it).
    pub exact_fallback: bool,
    /// Seconds: reading (decode + transform), sketch products, pilot,
    /// Rayleigh–Ritz and eigenimages, exact fallback.
    pub read_seconds: f64,
    pub product_seconds: f64,
    pub pilot_seconds: f64,
    pub ritz_seconds: f64,
    pub fallback_seconds: f64,
}

pub struct OnePassPca {
    /// The weights `v_i` and `σ_i²` (Ritz values, or the exact eigenpairs
    /// after a fallback), with `‖M̃‖²`.
    pub pca: Pca,
    /// Terms kept.
    pub terms: usize,
    /// The eigenimages, term-major (`terms × rows`).
    pub eigenimages: Vec<f32>,
    pub clamped_negative: u64,
    pub report: SketchReport,
}

/// Run the pass. `choose_terms` picks k from a decomposition (it is asked
/// of the pilot's too, to size the sketch); `progress(done, total)` counts
/// bands.
pub fn one_pass_pca(
    src: &impl RowBands,
    choose_terms: impl Fn(&Pca) -> usize,
    budget: Option<u64>,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<OnePassPca, FieldError> {
    let (rows, n) = (src.rows(), src.cols());
    let mut report = SketchReport::default();
    let mut buffer = Vec::new();
    let granule = src.granule().max(1);
    let granules = rows.div_ceil(granule);
    // Bands of whole blocks where that fits, so a stored matrix is summed in
    // the very blocks `gram_pca::gram` uses.
    let fit = (BAND_BYTES / (granule * n.max(1) * 4)).max(1);
    let align = BLOCK_ROWS / gcd(granule, BLOCK_ROWS);
    let band_granules = if fit >= align { fit / align * align } else { fit };
    let bands: Vec<(usize, usize)> = (0..granules).step_by(band_granules).map(|g| (g * granule, ((g + band_granules) * granule).min(rows))).collect();

    // 1. The pilot.
    let t = Instant::now();
    let strips = ((granules as f64 * PILOT_FRACTION).ceil() as usize).max(MIN_PILOT_STRIPS).min(granules);
    let mut pilot_gram = GramSum::new(n);
    for g in crate::pack::spread(granules, strips) {
        let (r0, r1) = (g * granule, ((g + 1) * granule).min(rows));
        // Negative samples are counted by the pass, which reads every row once.
        src.with_rows(r0, r1, &mut buffer, |band| accumulate_band(band, Some(&mut pilot_gram), None, Vec::new()))?;
        src.relieve(budget);
        report.pilot_rows += r1 - r0;
    }
    let pilot = Pca::from_gram(&pilot_gram.finish(), report.pilot_rows);
    let expected = choose_terms(&pilot).clamp(1, n.max(1)).min(n);
    // As many columns as half the budget holds, down to MIN_OVERSAMPLING
    // beyond the terms expected.
    let fit = budget.map_or(usize::MAX, |b| (b / 2 / (rows.max(1) as u64 * 4)) as usize);
    let s = sketch_columns(expected).min(fit).min(n);
    report.pilot_seconds = t.elapsed().as_secs_f64();
    if s < (expected + MIN_OVERSAMPLING).min(n) {
        return exact(src, &bands, choose_terms, budget, progress, report);
    }
    report.sketch_columns = s;
    let omega = pilot.weights_f32(n, s);

    // 2. The pass: the sketch, `C = M̃ᵀY` and the column energies.
    let mut sketch = vec![0f32; rows * s];
    let mut sums = GramSum::with_shape(n, s + 1);
    let mut clamped = 0u64;
    for (b, &(r0, r1)) in bands.iter().enumerate() {
        let t = Instant::now();
        let mut product_s = 0.0;
        let ((), c) = src.with_rows(r0, r1, &mut buffer, |band| {
            let t = Instant::now();
            sketch_and_cross(band, omega.as_ref(), &mut sums, column_rows(&mut sketch, rows, r0, r1));
            product_s = t.elapsed().as_secs_f64();
        })?;
        src.relieve(budget);
        clamped += c;
        report.product_seconds += product_s;
        report.read_seconds += t.elapsed().as_secs_f64() - product_s;
        progress(b + 1, bands.len());
    }

    // 3. Rayleigh–Ritz; the terms; the eigenimages.
    let t = Instant::now();
    let ritz = rayleigh_ritz(&sums.total(), omega.as_ref(), rows);
    let k = choose_terms(&ritz.pca).clamp(1, n.max(1)).min(n);
    report.ritz_rank = ritz.pca.eigenvalues.len();
    report.outside_share = ritz.outside / ritz.pca.energy.max(f64::MIN_POSITIVE);
    if k > report.ritz_rank {
        drop(sketch);
        report.ritz_seconds = t.elapsed().as_secs_f64();
        let mut exact = exact(src, &bands, choose_terms, budget, &|_, _| {}, report)?;
        exact.clamped_negative = clamped;
        return Ok(exact);
    }
    apply_in_place(&mut sketch, rows, s, ritz.coefficients.as_ref().subcols(0, k));
    sketch.truncate(k * rows);
    report.ritz_seconds = t.elapsed().as_secs_f64();
    Ok(OnePassPca { pca: ritz.pca, terms: k, eigenimages: sketch, clamped_negative: clamped, report })
}

/// The exact route: G in one pass, its eigenpairs, `M̃ v_i` in another.
fn exact(
    src: &impl RowBands,
    bands: &[(usize, usize)],
    choose_terms: impl Fn(&Pca) -> usize,
    budget: Option<u64>,
    progress: &(dyn Fn(usize, usize) + Sync),
    mut report: SketchReport,
) -> Result<OnePassPca, FieldError> {
    let t = Instant::now();
    report.exact_fallback = true;
    let (rows, n) = (src.rows(), src.cols());
    let mut buffer = Vec::new();
    let mut gram = GramSum::new(n);
    let mut clamped = 0u64;
    for (b, &(r0, r1)) in bands.iter().enumerate() {
        let ((), c) = src.with_rows(r0, r1, &mut buffer, |band| accumulate_band(band, Some(&mut gram), None, Vec::new()))?;
        src.relieve(budget);
        clamped += c;
        progress(b + 1, bands.len());
    }
    let pca = Pca::from_gram(&gram.finish(), rows);
    let k = choose_terms(&pca).clamp(1, n.max(1)).min(n);
    let v = pca.weights_f32(n, k);
    let mut out = vec![0f32; rows * k];
    for &(r0, r1) in bands {
        src.with_rows(r0, r1, &mut buffer, |band| accumulate_band(band, None, Some(v.as_ref()), column_rows(&mut out, rows, r0, r1)))?;
        src.relieve(budget);
    }
    report.fallback_seconds = t.elapsed().as_secs_f64();
    Ok(OnePassPca { pca, terms: k, eigenimages: out, clamped_negative: clamped, report })
}

/// One band: `Y = band · Ω` into `out` (its `s` slices), and into `sums`
/// (`N × (s + 1)`) `bandᵀY` (first s columns) and the column energies (the
/// last), block by block.
fn sketch_and_cross(band: MatRef<'_, f32>, omega: MatRef<'_, f32>, sums: &mut GramSum, out: Vec<&mut [f32]>) {
    let (n, s) = (band.ncols(), omega.ncols());
    blockwise(band, Some(sums), (n, s), s, out, |scratch, a, acc, slices| {
        let acc = acc.expect("sums are given");
        sketch_block(scratch, a, omega, slices);
        let y = scratch.sketch.as_ref().subrows(0, a.nrows());
        faer::linalg::matmul::matmul(scratch.product.as_mut(), faer::Accum::Replace, a.transpose(), y, 1.0f32, faer::Par::Seq);
        crate::simd_state::clear_upper();
        for j in 0..s {
            for i in 0..n {
                acc[(i, j)] += scratch.product[(i, j)] as f64;
            }
        }
        for j in 0..n {
            let col = a.col(j).try_as_col_major().expect("band columns are contiguous").as_slice();
            acc[(j, s)] += jnd_storage::wide_simd::wide(
                #[inline(always)]
                move || sum_of_squares(col),
            );
        }
    });
}

/// `Σ v²` of one block's column: f32 squares in 64 interleaved lanes (at
/// most 64 terms each for a block of [`BLOCK_ROWS`], the rounding of the
/// block products themselves), the lanes summed in f64.
#[inline(always)]
fn sum_of_squares(col: &[f32]) -> f64 {
    let mut lanes = [0f32; 64];
    let mut runs = col.chunks_exact(64);
    for run in &mut runs {
        for (l, &v) in lanes.iter_mut().zip(run) {
            *l += v * v;
        }
    }
    for (l, &v) in lanes.iter_mut().zip(runs.remainder()) {
        *l += v * v;
    }
    lanes.iter().map(|&l| l as f64).sum()
}

/// The Ritz decomposition of the pass's sums.
struct Ritz {
    /// `σ_i²` (r of them, descending), the weights `v_i`, `‖M̃‖²`.
    pca: Pca,
    /// `Z u_i σ_i` (`s × r`): eigenimage i is `Y` times column i.
    coefficients: Mat<f32>,
    /// `‖M̃‖² − ‖B‖²`, the energy outside `range(Y)`.
    outside: f64,
}

/// Step 3 of the module header, from `[C | energies]` (`N × (s + 1)`).
fn rayleigh_ritz(sums: &Mat<f64>, omega: MatRef<'_, f32>, rows: usize) -> Ritz {
    let (n, s) = (omega.nrows(), omega.ncols());
    let c = sums.as_ref().subcols(0, s);
    let energy: f64 = (0..n).map(|j| sums[(j, s)]).sum();
    let om = Mat::<f64>::from_fn(n, s, |r, col| omega[(r, col)] as f64);
    let k = om.transpose() * c;
    let d: Vec<f64> = (0..s).map(|i| if k[(i, i)] > 0.0 { 1.0 / k[(i, i)].sqrt() } else { 0.0 }).collect();
    let scaled = Mat::<f64>::from_fn(s, s, |i, j| 0.5 * (k[(i, j)] + k[(j, i)]) * d[i] * d[j]);
    let e = scaled.self_adjoint_eigen(Side::Lower).expect("the eigensolver converges on a symmetric matrix");
    crate::simd_state::clear_upper_everywhere();
    let top = (0..s).map(|i| e.S()[i]).fold(0.0, f64::max);
    let kept: Vec<usize> = (0..s).filter(|&i| top > 0.0 && e.S()[i] > RANK_TOLERANCE * top).collect();
    let r = kept.len();
    let z = Mat::<f64>::from_fn(s, r, |i, col| d[i] * e.U()[(i, kept[col])] / e.S()[kept[col]].sqrt());
    // Bᵀ = C Z (N × r); its thin SVD Bᵀ = V Σ Uᵀ.
    let bt = c * &z;
    let (mut eigenvalues, mut vectors, mut coefficients) = (Vec::with_capacity(r), Vec::with_capacity(r), Mat::<f32>::zeros(s, r));
    let mut captured = 0.0;
    if r > 0 {
        let svd = bt.thin_svd().expect("the SVD converges");
        crate::simd_state::clear_upper_everywhere();
        let zu = &z * svd.V();
        for i in 0..r {
            let sigma = svd.S()[i];
            let mut v: Vec<f64> = (0..n).map(|j| svd.U()[(j, i)]).collect();
            // Deterministic sign, as `Pca::from_gram`: the largest component is positive.
            let big = v.iter().enumerate().fold(0, |b, (j, x)| if x.abs() > v[b].abs() { j } else { b });
            let sign = if v[big] < 0.0 { -1.0 } else { 1.0 };
            v.iter_mut().for_each(|x| *x *= sign);
            for row in 0..s {
                coefficients[(row, i)] = (zu[(row, i)] * sigma * sign) as f32;
            }
            eigenvalues.push(sigma * sigma);
            captured += sigma * sigma;
            vectors.push(v);
        }
    }
    Ritz { pca: Pca { rows, cols: n, eigenvalues, energy, vectors }, coefficients, outside: (energy - captured).max(0.0) }
}

pub(crate) fn gcd(mut a: usize, mut b: usize) -> usize {
    while b != 0 {
        (a, b) = (b, a % b);
    }
    a
}

/// Overwrite the first `k` columns of the term-major `rows × s` array `y`
/// with `y · c` (`c` is `s × k`, `k ≤ s`), block of rows by block.
fn apply_in_place(y: &mut [f32], rows: usize, s: usize, c: faer::MatRef<'_, f32>) {
    use rayon::prelude::*;
    let k = c.ncols();
    const ROWS: usize = BLOCK_ROWS;
    let blocks = rows.div_ceil(ROWS);
    let mut per_block: Vec<Vec<&mut [f32]>> = (0..blocks).map(|_| Vec::with_capacity(s)).collect();
    for col in y.chunks_mut(rows.max(1)).take(s) {
        for (b, piece) in col.chunks_mut(ROWS).enumerate() {
            per_block[b].push(piece);
        }
    }
    per_block.into_par_iter().for_each_init(
        || (Mat::<f32>::zeros(ROWS, s), Mat::<f32>::zeros(ROWS, k)),
        |(src, dst), mut slices| {
            let len = slices[0].len();
            for (i, piece) in slices.iter().enumerate() {
                src.as_mut().col_mut(i).subrows_mut(0, len).try_as_col_major_mut().expect("contiguous").as_slice_mut().copy_from_slice(piece);
            }
            let mut d = dst.as_mut().subrows_mut(0, len);
            faer::linalg::matmul::matmul(d.as_mut(), faer::Accum::Replace, src.as_ref().subrows(0, len), c, 1.0f32, faer::Par::Seq);
            crate::simd_state::clear_upper();
            for (i, piece) in slices.iter_mut().take(k).enumerate() {
                piece.copy_from_slice(d.as_ref().col(i).try_as_col_major().expect("contiguous").as_slice());
            }
        },
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field_matrix::FieldMatrix;
    use crate::Transform;

    /// A smooth field: a few spatial patterns times smooth functions of the
    /// direction, plus noise, like a relit surface.
    fn field(rows: usize, cols: usize, noise: f32) -> Vec<Vec<f32>> {
        let mut rnd = crate::gram_pca::tests::noise(0x2545_F491);
        let basis: Vec<Vec<f32>> =
            (0..6).map(|b| (0..rows).map(|r| ((r as f32 * 0.001 * (b + 1) as f32).sin() + 1.5) * (1.0 + 0.2 * rnd())).collect()).collect();
        (0..cols)
            .map(|j| {
                let a = j as f32 / cols as f32 * 6.0;
                let w: Vec<f32> = (0..6).map(|b| (a * (b as f32 * 0.5 + 0.3)).cos() / (1.0 + b as f32).powi(2)).collect();
                (0..rows).map(|r| (0..6).map(|b| w[b] * basis[b][r]).sum::<f32>() + 2.0 + noise * rnd()).collect()
            })
            .collect()
    }

    /// The Ritz approximation: near the exact truncation, its reported
    /// error the one measured, the same bits for any thread count.
    #[test]
    fn ritz_is_near_the_exact_truncation_and_reports_its_own_error() {
        let dir = tempfile::tempdir().unwrap();
        let (rows, n) = (3 * 20_000, 40);
        let cols = field(rows, n, 0.01);
        let m = FieldMatrix::from_columns(dir.path(), &cols, Transform::Linear).unwrap();
        let exact = Pca::of(&m, None);
        let k = 4;
        let one = one_pass_pca(&m, |_| k, None, &|_, _| {}).unwrap();
        assert_eq!(one.terms, k);
        assert!(!one.report.exact_fallback);
        assert_eq!(one.report.sketch_columns, sketch_columns(k));
        // Never better than the optimum, and within 1 % of it.
        let (ritz, best) = (one.pca.rms(k), exact.rms(k));
        assert!(ritz >= best * (1.0 - 1e-6) && ritz <= best * 1.01, "Ritz RMS {ritz}, exact {best}");
        // The leading values agree with the exact eigenvalues.
        for i in 0..k {
            let (a, b) = (one.pca.eigenvalues[i], exact.eigenvalues[i]);
            assert!((a - b).abs() <= 1e-4 * b, "σ²_{i}: {a} against λ {b}");
        }
        // The error of Σ e_i v_iᵀ, measured against the matrix.
        let mut se = 0f64;
        for (j, col) in cols.iter().enumerate() {
            for (r, &x) in col.iter().enumerate() {
                let approx: f64 = (0..k).map(|i| one.eigenimages[i * rows + r] as f64 * one.pca.vectors[i][j]).sum();
                se += (approx - x as f64).powi(2);
            }
        }
        let measured = (se / (rows * n) as f64).sqrt();
        assert!((measured - ritz).abs() <= 1e-3 * ritz, "measured {measured}, reported {ritz}");
        // And the same sums for any thread count.
        let again = rayon::ThreadPoolBuilder::new().num_threads(3).build().unwrap().install(|| one_pass_pca(&m, |_| k, None, &|_, _| {}).unwrap());
        assert!(one.pca.eigenvalues.iter().zip(&again.pca.eigenvalues).all(|(a, b)| a.to_bits() == b.to_bits()));
        assert!(one.eigenimages.iter().zip(&again.eigenimages).all(|(a, b)| a.to_bits() == b.to_bits()));
    }

    /// A matrix of zeros (black images, linear): no Ritz basis, so the
    /// exact route, and no NaN anywhere.
    #[test]
    fn a_zero_matrix_takes_the_exact_route_without_nan() {
        let dir = tempfile::tempdir().unwrap();
        let m = FieldMatrix::from_columns(dir.path(), &vec![vec![0f32; 3 * 500]; 5], Transform::Linear).unwrap();
        let one = one_pass_pca(&m, |_| 2, None, &|_, _| {}).unwrap();
        assert!(one.report.exact_fallback);
        assert_eq!(one.terms, 2);
        assert!(one.eigenimages.iter().all(|&v| v == 0.0));
        assert!(one.pca.rms(2) == 0.0 && one.pca.vectors.iter().flatten().all(|v| v.is_finite()));
    }

    /// More terms than the sketch holds take the exact route.
    #[test]
    fn terms_beyond_the_sketch_take_the_exact_route() {
        let dir = tempfile::tempdir().unwrap();
        let (rows, n) = (3 * 30_000, 30);
        let m = FieldMatrix::from_columns(dir.path(), &field(rows, n, 0.05), Transform::Linear).unwrap();
        // The pilot is told 1 term (sketch of 10), the full matrix 20.
        let one = one_pass_pca(&m, |p| if p.rows < rows { 1 } else { 20 }, None, &|_, _| {}).unwrap();
        assert!(one.report.exact_fallback);
        assert_eq!(one.terms, 20);
        let exact = Pca::of(&m, None);
        assert!(one.pca.eigenvalues.iter().zip(&exact.eigenvalues).all(|(a, b)| a.to_bits() == b.to_bits()));
        let images = exact.eigenimages(&m, 20, dir.path(), None).unwrap();
        assert_eq!(one.eigenimages.len(), images.len());
        assert!(one.eigenimages.iter().zip(images.iter()).all(|(a, b)| (a - b).abs() <= 1e-4 * (1.0 + b.abs())));
    }
}
