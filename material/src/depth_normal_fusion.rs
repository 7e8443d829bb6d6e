//! Depth and normals combined (Nehab et al. 2005, as the thesis uses it:
//! the normals are trusted, only depths are optimized). The depths δ
//! (texel units below the top plane) minimize
//! λ·Σ_x (δ_x − δ0_x)² + Σ_{x~y} (δ_y − δ_x − e_xy)²
//! over right and down neighbours (wrapping), where e_xy = −(g_x + g_y)/2
//! along the edge's axis is the depth change the two texels' surface
//! gradients predict (height = top − δ, so dδ = −g). The normal equations
//! (λ·I + graph Laplacian)·δ = λ·δ0 + divergence of e are solved by
//! conjugate gradients (the matrix is symmetric positive definite for
//! λ > 0). Thesis constant: λ = 0.2.

/// Fused depths.
pub fn fuse(depth: &[f64], gradients: &[[f64; 2]], width: usize, height: usize, lambda: f64) -> Vec<f64> {
    let n = width * height;
    let right = |k: usize| (k / width) * width + (k % width + 1) % width;
    let down = |k: usize| ((k / width + 1) % height) * width + k % width;
    // Right-hand side.
    let mut b: Vec<f64> = depth.iter().map(|d| lambda * d).collect();
    for k in 0..n {
        let (r, d) = (right(k), down(k));
        let er = -(gradients[k][0] + gradients[r][0]) / 2.0;
        let ed = -(gradients[k][1] + gradients[d][1]) / 2.0;
        // Edge (k → r): (δ_r − δ_k − e)² adds e to r's row, −e to k's.
        if r != k {
            b[r] += er;
            b[k] -= er;
        }
        if d != k {
            b[d] += ed;
            b[k] -= ed;
        }
    }
    let mul = |x: &[f64], out: &mut [f64]| {
        for k in 0..n {
            out[k] = lambda * x[k];
        }
        for k in 0..n {
            for m in [right(k), down(k)] {
                if m != k {
                    let diff = x[k] - x[m];
                    out[k] += diff;
                    out[m] -= diff;
                }
            }
        }
    };
    let scale = b.iter().map(|v| v * v).sum::<f64>().max(1e-300);
    let start: f64 = {
        let mut ax = vec![0.0; n];
        mul(depth, &mut ax);
        (0..n).map(|i| (b[i] - ax[i]).powi(2)).sum::<f64>().max(1e-300)
    };
    crate::conjugate_gradients::solve(&mul, &b, Some(depth), 4 * n.max(16), 1e-20 * scale / start)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_gradients_and_a_noisy_depth_fuse_to_the_surface() {
        // A periodic surface δ = 1 + 0.5 sin(2πx/16) cos(2πy/16), depth
        // estimates quantized to 0.25, gradients exact at the texels.
        let (w, h) = (32usize, 32usize);
        let f = |x: f64, y: f64| 1.0 + 0.5 * (std::f64::consts::TAU * x / 16.0).sin() * (std::f64::consts::TAU * y / 16.0).cos();
        let truth: Vec<f64> = (0..w * h).map(|k| f((k % w) as f64, (k / w) as f64)).collect();
        let coarse: Vec<f64> = truth.iter().map(|d| (d * 4.0).round() / 4.0).collect();
        // Height = top − δ, so its gradient is −∇δ; central differences of
        // the exact surface.
        let g: Vec<[f64; 2]> = (0..w * h).map(|k| {
            let (x, y) = ((k % w) as f64, (k / w) as f64);
            [-(f(x + 0.5, y) - f(x - 0.5, y)), -(f(x, y + 0.5) - f(x, y - 0.5))]
        }).collect();
        let fused = fuse(&coarse, &g, w, h, 0.2);
        let rms = |a: &[f64]| (a.iter().zip(&truth).map(|(x, y)| (x - y).powi(2)).sum::<f64>() / truth.len() as f64).sqrt();
        assert!(rms(&fused) < 0.3 * rms(&coarse), "fused {} against coarse {}", rms(&fused), rms(&coarse));
    }
}
