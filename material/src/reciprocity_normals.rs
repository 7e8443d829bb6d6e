//! Meso-structure normals from Helmholtz reciprocity (thesis ch. 6 §4.1):
//! for a reciprocal pair — image A of (light k1, view k2) and image B of
//! (k2, k1) — the radiances of one surface point satisfy L_A/(n·k1) =
//! L_B/(n·k2), whatever its BRDF. Per texel, at its depth δ, the normal
//! minimizes Σ v·(ln L_A − ln L_B − ln(n·k1) + ln(n·k2))² over the pairs
//! that see the point from both directions (v, over the depth estimate),
//! by Levenberg–Marquardt on the surface gradient (g_x, g_y), n ∝ (−g_x,
//! −g_y, 1). Samples are taken where the point appears in each image
//! (the parallax of `depth_graph_cut`); dark samples (below 1 % of the
//! image mean: shadowed) are left out.

use rayon::prelude::*;

use crate::btf_data::BtfData;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalSettings {
    /// Levenberg–Marquardt iterations per texel.
    pub iterations: usize,
    /// Largest |gradient| accepted (slope ≈ 80°).
    pub max_slope: f64,
    /// Pairs whose light or view lies lower than this many degrees from
    /// the sample's normal are left out: at grazing angles a texel's
    /// neighbourhood is walls and shadow edges, and the ratio no longer
    /// follows its normal. With all 81 Bonn directions (to 75°) on a
    /// generated BTF, all pairs gave a median normal error of 2.7° (90th
    /// percentile 18°) and a fused depth RMS of 28 % of the relief; pairs
    /// to 45° gave 0.58° (2.5°) and 5.5 % (docs/gbrdf.md).
    pub max_theta: f64,
}

impl Default for NormalSettings {
    fn default() -> Self {
        NormalSettings { iterations: 30, max_slope: 6.0, max_theta: 50.0 }
    }
}

fn luminance(c: [f32; 3]) -> f64 {
    (c[0] as f64 + c[1] as f64 + c[2] as f64) / 3.0
}

/// One texel's observations: (k1, k2, ln L_A − ln L_B).
fn observations(btf: &BtfData, depth: &[f64], k: usize, means: &[f64], min_z: f64) -> Vec<([f64; 3], [f64; 3], f64)> {
    let (w, h) = (btf.width, btf.height);
    let (x, y) = ((k % w) as f64 + 0.5, (k / w) as f64 + 0.5);
    let d = depth[k];
    let mut out = Vec::new();
    for a in 0..btf.dirs.len() {
        let Some(b) = btf.reciprocal[a] else { continue };
        if b < a {
            continue;
        }
        let (k1, k2) = btf.dirs[a];
        if k1[2] < min_z || k2[2] < min_z {
            continue;
        }
        if !crate::depth_graph_cut::sees(depth, w, h, x, y, d, k1) || !crate::depth_graph_cut::sees(depth, w, h, x, y, d, k2) {
            continue;
        }
        let la = luminance(btf.sample(a, x + d * k2[0] / k2[2], y + d * k2[1] / k2[2]));
        let lb = luminance(btf.sample(b, x + d * k1[0] / k1[2], y + d * k1[1] / k1[2]));
        if la > 0.01 * means[a] && lb > 0.01 * means[b] {
            out.push((k1, k2, la.ln() - lb.ln()));
        }
    }
    btf.trim();
    out
}

fn normal_of(g: [f64; 2]) -> [f64; 3] {
    let l = (g[0] * g[0] + g[1] * g[1] + 1.0).sqrt();
    [-g[0] / l, -g[1] / l, 1.0 / l]
}

/// Residuals of gradient `g` (None where a direction falls below the surface).
fn residuals(obs: &[([f64; 3], [f64; 3], f64)], g: [f64; 2], out: &mut Vec<f64>) -> bool {
    out.clear();
    let n = normal_of(g);
    for &(k1, k2, r) in obs {
        let (c1, c2) = (n[0] * k1[0] + n[1] * k1[1] + n[2] * k1[2], n[0] * k2[0] + n[1] * k2[1] + n[2] * k2[2]);
        if c1 <= 1e-3 || c2 <= 1e-3 {
            return false;
        }
        out.push(r - c1.ln() + c2.ln());
    }
    true
}

/// The gradient (g_x, g_y) of one texel by Levenberg–Marquardt from `start`.
pub fn fit_gradient(obs: &[([f64; 3], [f64; 3], f64)], start: [f64; 2], s: &NormalSettings) -> [f64; 2] {
    if obs.len() < 3 {
        return start;
    }
    let mut g = start;
    let mut r = Vec::new();
    if !residuals(obs, g, &mut r) {
        g = [0.0, 0.0];
        if !residuals(obs, g, &mut r) {
            return start;
        }
    }
    let mut cost: f64 = r.iter().map(|v| v * v).sum();
    let mut mu = 1e-3;
    let (mut rx, mut ry) = (Vec::new(), Vec::new());
    let eps = 1e-6;
    for _ in 0..s.iterations {
        // Jacobian by central differences.
        if !residuals(obs, [g[0] + eps, g[1]], &mut rx) || !residuals(obs, [g[0], g[1] + eps], &mut ry) {
            break;
        }
        let (mut jxx, mut jxy, mut jyy, mut bx, mut by) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for i in 0..r.len() {
            let (dx, dy) = ((rx[i] - r[i]) / eps, (ry[i] - r[i]) / eps);
            jxx += dx * dx;
            jxy += dx * dy;
            jyy += dy * dy;
            bx += dx * r[i];
            by += dy * r[i];
        }
        let mut improved = false;
        for _ in 0..10 {
            let (a, b, c) = (jxx * (1.0 + mu), jxy, jyy * (1.0 + mu));
            let det = a * c - b * b;
            if det.abs() < 1e-300 {
                break;
            }
            let step = [-(c * bx - b * by) / det, -(a * by - b * bx) / det];
            let trial = [(g[0] + step[0]).clamp(-s.max_slope, s.max_slope), (g[1] + step[1]).clamp(-s.max_slope, s.max_slope)];
            let mut rt = Vec::new();
            if residuals(obs, trial, &mut rt) {
                let ct: f64 = rt.iter().map(|v| v * v).sum();
                if ct < cost {
                    g = trial;
                    r = rt;
                    cost = ct;
                    mu = (mu * 0.3).max(1e-9);
                    improved = true;
                    break;
                }
            }
            mu *= 10.0;
        }
        if !improved {
            break;
        }
    }
    g
}

/// Surface gradients per texel (texel units), from the reciprocal pairs
/// at the given depths (δ below the top plane), starting at `start`.
pub fn reciprocity_gradients(btf: &BtfData, depth: &[f64], start: &[[f64; 2]], s: &NormalSettings) -> Vec<[f64; 2]> {
    let means = btf.mean_luminances();
    let min_z = s.max_theta.to_radians().cos() - 1e-9;
    (0..btf.width * btf.height).into_par_iter().map(|k| fit_gradient(&observations(btf, depth, k, &means, min_z), start[k], s)).collect()
}

/// Unit normal of a surface gradient.
pub fn normal_from_gradient(g: [f64; 2]) -> [f64; 3] {
    normal_of(g)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lm_recovers_a_synthetic_normal_from_reciprocal_ratios() {
        // Any BRDF: ln L_A − ln L_B = ln(n·k1) − ln(n·k2) exactly.
        let truth = [0.35, -0.2];
        let n = normal_of(truth);
        let dirs: Vec<[f64; 3]> = crate::directions::bonn_angles().into_iter().filter(|a| a.0 <= 45.0).map(|(t, p)| crate::directions::direction(t, p)).collect();
        let mut obs = Vec::new();
        for (i, &k1) in dirs.iter().enumerate() {
            for &k2 in &dirs[i + 1..] {
                let (c1, c2) = (n[0] * k1[0] + n[1] * k1[1] + n[2] * k1[2], n[0] * k2[0] + n[1] * k2[1] + n[2] * k2[2]);
                if c1 > 0.0 && c2 > 0.0 {
                    obs.push((k1, k2, c1.ln() - c2.ln()));
                }
            }
        }
        let g = fit_gradient(&obs, [0.0, 0.0], &NormalSettings::default());
        assert!((g[0] - truth[0]).abs() < 1e-6 && (g[1] - truth[1]).abs() < 1e-6, "{g:?}");
    }
}
