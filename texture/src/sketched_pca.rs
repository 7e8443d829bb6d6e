//! The truncated PCA of a reflectance field (thesis ch. 4 §2) in one pass
//! over its rows, exact eigenpairs included, without storing the matrix.
//!
//! The Gram route (`gram_pca`) needs the matrix twice: once for
//! `G = M̃ᵀM̃`, once more for the eigenimages `M̃ v_i`. Stored, the matrix of
//! 253 × 1 MP is 3 GB of scratch, and writing it costs more than decoding
//! the images. Here the images are read once, band by band:
//!
//! 1. **Pilot.** `G_p` over a spread of about 1/16 of the rows
//!    ([`PILOT_FRACTION`], whole granules, at least [`MIN_PILOT_STRIPS`]
//!    strips); its `s` leading eigenvectors are the sketch directions `Ω`
//!    (`N × s`), `s` = [`sketch_columns`] of the pilot's term count.
//! 2. **The pass.** Per band: `G += bandᵀ band` for the rows the pilot did
//!    not sum (exactly as `gram_pca`, deterministic for any thread count)
//!    and `Y = band · Ω` for all (`rows × s`, term-major, in memory). The
//!    pilot strips are thus read twice, 1/16 to 1/8 of the images.
//! 3. **Eigenpairs** of the exact `G` ([`Pca::from_gram`]); the term count
//!    `k` is chosen on them.
//! 4. **Eigenimages.** `M̃ v_i` is replaced by its least-squares projection
//!    onto `range(Y) = M̃·span(Ω)`: `c_i = (ΩᵀGΩ)⁺ ΩᵀG v_i`, `e_i = Y c_i`.
//!    Its error is known exactly from `G`:
//!    `‖M̃ v_i − Y c_i‖² = (v_i − Ωc_i)ᵀ G (v_i − Ωc_i)`, and because the
//!    rows of `M̃(I − VVᵀ)` are orthogonal to `span(V)`, the rank-k
//!    approximation's squared error is exactly the truncation's plus the
//!    sum of these. When that sum exceeds [`MAX_PROJECTION_SHARE`] of the
//!    truncation's (or `k > s`, or the sketch did not fit the memory
//!    budget), a second pass computes `M̃ v_i` exactly.
//!
//! Units: those of the transformed matrix. Memory: one band of every column
//! (at most [`BAND_BYTES`]), the sketch (`rows · s` f32, at most half the
//! budget), `TASKS` Gram accumulators.

use std::time::Instant;

use faer::{Mat, Side};

use crate::field_bands::RowBands;
use crate::field_matrix::FieldError;
use crate::gram_pca::{accumulate_band, column_rows, GramSum, Pca, BLOCK_ROWS};

/// Share of the rows the pilot reads.
pub const PILOT_FRACTION: f64 = 1.0 / 16.0;
/// The pilot reads at least this many strips (or every granule).
pub const MIN_PILOT_STRIPS: usize = 8;
/// The projected eigenimages may add at most this share of the truncation's
/// own squared error `‖M̃‖² − Σ_{i≤k} λ_i` (so the rank-k RMS grows by at
/// most half of it, 0.5 %); beyond it a second pass computes them exactly.
pub const MAX_PROJECTION_SHARE: f64 = 0.01;
/// One band of every column takes at most this many bytes.
pub const BAND_BYTES: usize = 64 << 20;

/// Sketch directions for `k` expected terms.
pub fn sketch_columns(k: usize) -> usize {
    2 * k + 8
}

/// What the pass did, for the report.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct SketchReport {
    pub pilot_rows: usize,
    pub sketch_columns: usize,
    /// `Σ_i ‖e_i − M̃ v_i‖²` of the projected eigenimages (0 when the
    /// second pass computed them), in squared transformed units.
    pub projection_energy: f64,
    /// The same, as a share of the truncation's squared error.
    pub projection_share: f64,
    pub second_pass: bool,
    /// Seconds: reading (decode + transform), Gram + sketch products, pilot,
    /// eigen-decompositions and projection, second pass.
    pub read_seconds: f64,
    pub gram_seconds: f64,
    pub pilot_seconds: f64,
    pub eigen_seconds: f64,
    pub second_pass_seconds: f64,
}

pub struct OnePassPca {
    pub pca: Pca,
    /// Terms kept.
    pub terms: usize,
    /// The eigenimages `M̃ v_i`, term-major (`terms × rows`).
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
    let mut clamped = 0u64;
    let mut buffer = Vec::new();
    let granule = src.granule().max(1);
    let granules = rows.div_ceil(granule);
    // Bands of whole blocks where that fits, so a stored matrix is summed in
    // the very blocks `gram_pca::gram` uses.
    let fit = (BAND_BYTES / (granule * n.max(1) * 4)).max(1);
    let align = BLOCK_ROWS / gcd(granule, BLOCK_ROWS);
    let band_granules = if fit >= align { fit / align * align } else { fit };
    let band_ranges: Vec<(usize, usize)> = (0..granules).step_by(band_granules).map(|g| (g * granule, ((g + band_granules) * granule).min(rows))).collect();

    // 1. The pilot. Its strips' Gram contributions are the pass's own: they
    // are summed once, here, and only their sketch rows are read again.
    let t = Instant::now();
    let strips = ((granules as f64 * PILOT_FRACTION).ceil() as usize).max(MIN_PILOT_STRIPS).min(granules);
    let mut is_pilot = vec![false; granules];
    let mut gram = GramSum::new(n);
    for g in crate::pack::spread(granules, strips) {
        is_pilot[g] = true;
        let (r0, r1) = (g * granule, ((g + 1) * granule).min(rows));
        // Negative samples are counted by the pass, which reads every row once.
        src.with_rows(r0, r1, &mut buffer, |band| accumulate_band(band, Some(&mut gram), None, Vec::new()))?;
        src.relieve(budget);
        report.pilot_rows += r1 - r0;
    }
    let pilot = Pca::from_gram(&gram.finish(), report.pilot_rows);
    let expected = choose_terms(&pilot).min(n);
    let fits = |s: usize| budget.is_none_or(|b| (rows * s * 4) as u64 <= b / 2);
    let s = sketch_columns(expected).min(n);
    let s = if fits(s) { s } else { 0 };
    report.sketch_columns = s;
    let omega = pilot.weights_f32(n, s);
    report.pilot_seconds = t.elapsed().as_secs_f64();

    // 2. The pass: the rest of the Gram matrix, and the sketch.
    let mut sketch = vec![0f32; rows * s];
    for (b, &(r0, r1)) in band_ranges.iter().enumerate() {
        let t = Instant::now();
        let mut gram_s = 0.0;
        let ((), c) = src.with_rows(r0, r1, &mut buffer, |band| {
            let t = Instant::now();
            // Runs of granules that are all pilot strips or all not.
            let mut a = r0;
            while a < r1 {
                let pilot_run = is_pilot[a / granule];
                let mut z = a;
                while z < r1 && is_pilot[z / granule] == pilot_run {
                    z = (z + granule).min(r1);
                }
                let sub = band.subrows(a - r0, z - a);
                let g = if pilot_run { None } else { Some(&mut gram) };
                accumulate_band(sub, g, (s > 0).then(|| omega.as_ref()), column_rows(&mut sketch, rows, a, z));
                a = z;
            }
            gram_s = t.elapsed().as_secs_f64();
        })?;
        src.relieve(budget);
        clamped += c;
        report.gram_seconds += gram_s;
        report.read_seconds += t.elapsed().as_secs_f64() - gram_s;
        progress(b + 1, band_ranges.len());
    }

    // 3. Exact eigenpairs; the terms.
    let t = Instant::now();
    let g = gram.finish();
    let pca = Pca::from_gram(&g, rows);
    let k = choose_terms(&pca).clamp(1, n.max(1)).min(n);

    // 4. Eigenimages: projected from the sketch, or a second pass.
    let projected = if s >= k && k > 0 { project(&g, &pca, omega.as_ref(), k) } else { None };
    let truncation = (pca.energy - pca.eigenvalues.iter().take(k).sum::<f64>()).max(0.0);
    let share = |energy: f64| {
        if energy == 0.0 {
            0.0
        } else {
            energy / truncation
        }
    };
    let eigenimages = match projected {
        Some((coefficients, energy)) if share(energy) <= MAX_PROJECTION_SHARE => {
            report.projection_energy = energy;
            report.projection_share = share(energy);
            apply_in_place(&mut sketch, rows, s, coefficients.as_ref());
            sketch.truncate(k * rows);
            report.eigen_seconds = t.elapsed().as_secs_f64();
            sketch
        }
        other => {
            // Kept for the report: what the sketch would have added.
            report.projection_share = other.map_or(f64::INFINITY, |(_, e)| share(e));
            report.eigen_seconds = t.elapsed().as_secs_f64();
            drop(sketch);
            let t = Instant::now();
            report.second_pass = true;
            let v = pca.weights_f32(n, k);
            let mut out = vec![0f32; rows * k];
            for &(r0, r1) in &band_ranges {
                src.with_rows(r0, r1, &mut buffer, |band| accumulate_band(band, None, Some(v.as_ref()), column_rows(&mut out, rows, r0, r1)))?;
                src.relieve(budget);
            }
            report.second_pass_seconds = t.elapsed().as_secs_f64();
            out
        }
    };
    Ok(OnePassPca { pca, terms: k, eigenimages, clamped_negative: clamped, report })
}

pub(crate) fn gcd(mut a: usize, mut b: usize) -> usize {
    while b != 0 {
        (a, b) = (b, a % b);
    }
    a
}

/// The projection coefficients `C = (ΩᵀGΩ)⁺ ΩᵀG V_k` (`s × k`) and the
/// squared error they leave, `Σ_i (v_i − Ωc_i)ᵀG(v_i − Ωc_i)` (`None` when
/// the pseudo-inverse is empty).
fn project(g: &Mat<f64>, pca: &Pca, omega: faer::MatRef<'_, f32>, k: usize) -> Option<(Mat<f32>, f64)> {
    let (n, s) = (omega.nrows(), omega.ncols());
    let om = Mat::<f64>::from_fn(n, s, |r, c| omega[(r, c)] as f64);
    let v = Mat::<f64>::from_fn(n, k, |j, i| pca.vectors[i][j]);
    let g_om = g * &om;
    let a = om.transpose() * &g_om;
    let e = a.self_adjoint_eigen(Side::Lower).ok()?;
    crate::simd_state::clear_upper_everywhere();
    let top = (0..s).map(|i| e.S()[i]).fold(0.0, f64::max);
    if top <= 0.0 {
        return None;
    }
    // A⁺ = Q diag(1/λ) Qᵀ over the eigenvalues above round-off.
    let inv = Mat::<f64>::from_fn(s, s, |r, c| (0..s).filter(|&i| e.S()[i] > 1e-12 * top).map(|i| e.U()[(r, i)] * e.U()[(c, i)] / e.S()[i]).sum::<f64>());
    let c = &inv * (g_om.transpose() * &v);
    let residual = &v - &om * &c;
    let gr = g * &residual;
    crate::simd_state::clear_upper_everywhere();
    let energy: f64 = (0..k).map(|i| (0..n).map(|j| residual[(j, i)] * gr[(j, i)]).sum::<f64>().max(0.0)).sum();
    Some((Mat::<f32>::from_fn(s, k, |r, c2| c[(r, c2)] as f32), energy))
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

    /// The one pass gives the stored-matrix route's eigenvalues (the same
    /// blocks, summed in another order) and its eigenimages within the
    /// reported projection error.
    #[test]
    fn one_pass_matches_the_two_pass_gram_route() {
        let dir = tempfile::tempdir().unwrap();
        let (rows, n) = (3 * 20_000, 40);
        let m = FieldMatrix::from_columns(dir.path(), &field(rows, n, 0.01), Transform::Linear).unwrap();
        let two = Pca::of(&m, None);
        let k = 4;
        let one = one_pass_pca(&m, |_| k, None, &|_, _| {}).unwrap();
        assert_eq!(one.terms, k);
        for i in 0..n {
            let (a, b) = (one.pca.eigenvalues[i], two.eigenvalues[i]);
            assert!((a - b).abs() <= 1e-9 * two.eigenvalues[0], "λ_{i}: {a} against {b}");
        }
        // And the same sums for any thread count.
        let again = rayon::ThreadPoolBuilder::new().num_threads(3).build().unwrap().install(|| one_pass_pca(&m, |_| k, None, &|_, _| {}).unwrap());
        assert!(one.pca.eigenvalues.iter().zip(&again.pca.eigenvalues).all(|(a, b)| a.to_bits() == b.to_bits()));
        assert!(one.eigenimages.iter().zip(&again.eigenimages).all(|(a, b)| a.to_bits() == b.to_bits()));
        assert!(!one.report.second_pass, "projection share {}", one.report.projection_share);
        assert!(one.report.projection_share <= MAX_PROJECTION_SHARE);
        let exact = two.eigenimages(&m, k, dir.path(), None).unwrap();
        // The squared difference to the exact eigenimages is the reported
        // energy, up to f32 rounding of the two routes.
        let diff: f64 = one.eigenimages.iter().zip(exact.iter()).map(|(x, y)| ((x - y) as f64).powi(2)).sum();
        let norm: f64 = exact.iter().map(|&y| (y as f64).powi(2)).sum();
        let e = one.report.projection_energy;
        assert!((diff - e).abs() <= 0.05 * e + 1e-10 * norm, "measured {diff}, reported {e}");
    }

    /// A sketch too small for the terms asked falls back to the exact
    /// second pass.
    #[test]
    fn too_many_terms_for_the_sketch_take_a_second_pass() {
        let dir = tempfile::tempdir().unwrap();
        let (rows, n) = (3 * 30_000, 30);
        let m = FieldMatrix::from_columns(dir.path(), &field(rows, n, 0.05), Transform::Linear).unwrap();
        // The pilot is told 1 term (sketch of 10), the full matrix 20.
        let one = one_pass_pca(&m, |p| if p.rows < rows { 1 } else { 20 }, None, &|_, _| {}).unwrap();
        assert!(one.report.second_pass);
        let exact = Pca::of(&m, None).eigenimages(&m, 20, dir.path(), None).unwrap();
        assert_eq!(one.eigenimages.len(), exact.len());
        assert!(one.eigenimages.iter().zip(exact.iter()).all(|(a, b)| (a - b).abs() <= 1e-4 * (1.0 + b.abs())));
    }
}
