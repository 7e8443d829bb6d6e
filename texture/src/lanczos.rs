//! The Krylov alternative to the Gram matrix (thesis ch. 4 §2): Golub–Kahan
//! –Lanczos bidiagonalization of `M̃` started from the white image, `m`
//! steps (the thesis: a subspace of dimension 4k gives the first k
//! components accurately), with full reorthogonalization of the light-space
//! vectors (one-sided, Simon & Zha 2000; N-dimensional, cheap) so only two
//! image-sized vectors are held.
//!
//! Step j: `u_{j+1} = M̃ v_j − α_j u_j`, `β_{j+1} = ‖u_{j+1}‖`;
//! `v_{j+1} = M̃ᵀ u_{j+1} − β_{j+1} v_j` reorthogonalized against every v,
//! `α_{j+1} = ‖v_{j+1}‖`. The bidiagonal `B` (α on the diagonal, β below)
//! has singular values → σ_i and right singular vectors `Y`; the weights are
//! the columns of `V Y`. Each step reads the matrix twice (`M̃ v`, `M̃ᵀ u`),
//! so it pays off only when N is large against 8k; `jnd bench lightfield`
//! measures both on the same field, and `jnd lightfield` uses the Gram
//! matrix (docs/lightfield.md has the numbers).

use faer::Mat;
use rayon::prelude::*;

use crate::field_matrix::FieldMatrix;
use crate::gram_pca::{Pca, BLOCK_ROWS};

/// `y = M̃ v` (rows), blocks in parallel.
fn mul(m: &FieldMatrix, v: &[f64]) -> Vec<f64> {
    let mut y = vec![0f64; m.rows];
    y.par_chunks_mut(BLOCK_ROWS).enumerate().for_each(|(b, out)| {
        let a = m.block(b * BLOCK_ROWS, b * BLOCK_ROWS + out.len());
        for (j, &vj) in v.iter().enumerate() {
            let col = a.col(j);
            for (r, o) in out.iter_mut().enumerate() {
                *o += col[r] as f64 * vj;
            }
        }
    });
    y
}

/// `x = M̃ᵀ u` (N), blocks summed in order.
fn mul_t(m: &FieldMatrix, u: &[f64]) -> Vec<f64> {
    let parts: Vec<Vec<f64>> = u
        .par_chunks(BLOCK_ROWS)
        .enumerate()
        .map(|(b, ub)| {
            let a = m.block(b * BLOCK_ROWS, b * BLOCK_ROWS + ub.len());
            (0..m.cols).map(|j| a.col(j).iter().zip(ub).map(|(&x, &y)| x as f64 * y).sum::<f64>()).collect()
        })
        .collect();
    let mut x = vec![0f64; m.cols];
    for p in &parts {
        for (a, b) in x.iter_mut().zip(p) {
            *a += b;
        }
    }
    x
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// The leading `k` components from an `m`-step bidiagonalization (`m` is
/// clamped to N). Returns a [`Pca`] whose eigenvalues and vectors are the
/// `m` Ritz values and vectors, so `eigenimages` works unchanged; `energy`
/// is exact (‖M̃‖², one extra pass).
pub fn lanczos_pca(fm: &FieldMatrix, steps: usize) -> Pca {
    let n = fm.cols;
    let steps = steps.clamp(1, n.max(1));
    let energy: f64 = (0..n).map(|j| fm.column(j).iter().map(|&x| x as f64 * x as f64).sum::<f64>()).sum();
    // u_1: the white image.
    let mut u: Vec<f64> = vec![1.0 / (fm.rows.max(1) as f64).sqrt(); fm.rows];
    let mut vs: Vec<Vec<f64>> = Vec::with_capacity(steps);
    let (mut alpha, mut beta) = (Vec::with_capacity(steps), Vec::with_capacity(steps));
    let mut v = mul_t(fm, &u);
    for j in 0..steps {
        for prev in &vs {
            let d: f64 = v.iter().zip(prev).map(|(a, b)| a * b).sum();
            v.iter_mut().zip(prev).for_each(|(a, b)| *a -= d * b);
        }
        let a = norm(&v);
        if a <= 1e-300 {
            break;
        }
        v.iter_mut().for_each(|x| *x /= a);
        alpha.push(a);
        vs.push(v.clone());
        if j + 1 == steps {
            break;
        }
        let mv = mul(fm, &v);
        let mut next: Vec<f64> = mv.iter().zip(&u).map(|(x, y)| x - a * y).collect();
        let b = norm(&next);
        if b <= 1e-300 {
            break;
        }
        next.iter_mut().for_each(|x| *x /= b);
        beta.push(b);
        u = next;
        v = mul_t(fm, &u).iter().zip(vs.last().unwrap()).map(|(x, y)| x - b * y).collect();
    }
    let s = alpha.len();
    // B: α on the diagonal, β_{j+1} below it (B = Uᵀ M̃ V).
    let bmat = Mat::<f64>::from_fn(s, s, |r, c| if r == c { alpha[r] } else if r == c + 1 { beta[c] } else { 0.0 });
    let svd = bmat.thin_svd().expect("SVD of a small bidiagonal matrix");
    crate::simd_state::clear_upper_everywhere();
    let mut eigenvalues = Vec::with_capacity(s);
    let mut vectors = Vec::with_capacity(s);
    for i in 0..s {
        eigenvalues.push(svd.S()[i] * svd.S()[i]);
        let mut w = vec![0f64; n];
        for (c, vc) in vs.iter().enumerate() {
            let y = svd.V()[(c, i)];
            w.iter_mut().zip(vc).for_each(|(a, b)| *a += y * b);
        }
        let big = w.iter().enumerate().fold(0, |b, (i, x)| if x.abs() > w[b].abs() { i } else { b });
        if w[big] < 0.0 {
            w.iter_mut().for_each(|x| *x = -*x);
        }
        vectors.push(w);
    }
    Pca { rows: fm.rows, cols: n, eigenvalues, energy, vectors }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Transform;

    #[test]
    fn agrees_with_the_gram_path_on_the_leading_terms() {
        let dir = tempfile::tempdir().unwrap();
        let scene = crate::reflectance_gen::Scene::new(24, 20, 5);
        let cols: Vec<Vec<f32>> = crate::reflectance_gen::hemisphere_lights(40).iter().map(|&d| scene.render(d)).collect();
        let m = FieldMatrix::from_columns(dir.path(), &cols, Transform::Log { delta: 1e-4 }).unwrap();
        let gram = Pca::of(&m, None);
        let k = 4;
        let lz = lanczos_pca(&m, 4 * k);
        for i in 0..k {
            let (a, b) = (gram.eigenvalues[i].sqrt(), lz.eigenvalues[i].sqrt());
            assert!((a - b).abs() <= 1e-3 * gram.eigenvalues[0].sqrt(), "σ_{i}: gram {a} lanczos {b}");
            let cos: f64 = gram.vectors[i].iter().zip(&lz.vectors[i]).map(|(x, y)| x * y).sum();
            assert!(cos.abs() > 0.999, "v_{i}: |cos| {cos}");
        }
        assert!((lz.energy - gram.energy).abs() <= 1e-6 * gram.energy);
    }
}
