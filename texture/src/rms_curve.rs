//! Tone-mapped RMS of the truncated PCA against the number of terms (thesis
//! figure 4.2): for each captured light sampled, the rank-k reconstruction
//! `T⁻¹(Σ_{i≤k} E_i v_ij)` from unquantized eigenimages, compared after
//! adaptive exposure and gamma 2.2 with the input. Terms are added one at a
//! time, so one pass per light yields every k.

use crate::field_matrix::FieldMatrix;
use crate::gram_pca::Pca;
use crate::tonemap;
use crate::transform::Transform;

/// Pooled tone-mapped RMS (8-bit levels) at each `k` of `ks` (ascending,
/// each ≤ the number of eigenimages given).
pub fn tonemapped_rms_curve(m: &FieldMatrix, pca: &Pca, eigenimages: &[f32], t: Transform, ks: &[usize], lights: &[usize]) -> Vec<f64> {
    let rows = m.rows;
    let mut se = vec![0f64; ks.len()];
    let mut count = 0usize;
    for &j in lights {
        let reference: Vec<f32> = m.column(j).iter().map(|&v| t.inverse(v)).collect();
        let exposure = tonemap::exposure(&reference);
        let mut acc = vec![0f32; rows];
        let mut done = 0;
        for (slot, &k) in ks.iter().enumerate() {
            for i in done..k {
                let w = pca.vectors[i][j] as f32;
                for (a, e) in acc.iter_mut().zip(&eigenimages[i * rows..(i + 1) * rows]) {
                    *a += w * e;
                }
            }
            done = k;
            let img: Vec<f32> = acc.iter().map(|&v| t.inverse(v)).collect();
            se[slot] += tonemap::squared_error(&reference, &img, exposure).0;
        }
        count += rows;
    }
    se.iter().map(|s| (s / count.max(1) as f64).sqrt()).collect()
}
