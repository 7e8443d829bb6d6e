//! Meso-structure depth by graph-cut stereo over discrete depth layers
//! (thesis ch. 6 §4.1): the reciprocity similarity of every depth
//! hypothesis, then a globally optimal labelling under a linear smoothness
//! cost (Ishikawa's layered graph, cut with [`crate::max_flow`]).
//!
//! Geometry: BTF images are rectified on the sample's top plane, so a
//! point at depth δ below it (texel units) at (x, y) appears in the image
//! of view k at (x, y) + δ·(k_x, k_y)/k_z. For a reciprocal pair — image A
//! of (light k1, view k2) and image B of (k2, k1) — Helmholtz reciprocity
//! makes the two radiances of one surface point differ by the factor
//! (n·k1)/(n·k2), constant over a locally planar window. So at the right
//! depth the log radiances of A around the point's position in A and of B
//! around its position in B correlate; the similarity is their normalized
//! cross correlation over a window (mean removed, which cancels the
//! factor), averaged over the pairs used. Data cost: 1 − similarity
//! (0…2) per texel and layer.
//!
//! Labelling: minimize Σ_x D(x, l_x) + k·Σ_{x~y} |δ_x − δ_y| over 4-
//! neighbours (wrapping) exactly: node (x, l) for l = 1 … L−1, chain arcs
//! source → (x, 1) → … → (x, L−1) → sink of capacities D(x, 0 … L−1),
//! reverse chain arcs of "infinite" capacity (one cut per chain), and
//! arcs of capacity k·(layer spacing) between (x, l) and (y, l). A texel's label is the
//! number of its chain nodes on the source side.

use rayon::prelude::*;

use crate::btf_data::BtfData;
use crate::max_flow::{Graph, Segment};
use crate::wrap_bilinear::corners;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthSettings {
    /// Deepest hypothesis below the top plane, texel units.
    pub max_depth: f64,
    /// Number of depth layers (0 and `max_depth` included).
    pub layers: usize,
    /// Correlation window side (odd; thesis: 5; here 3, which measured
    /// closer on generated BTFs, docs/gbrdf.md).
    pub window: usize,
    /// Smoothness per texel of depth difference between 4-neighbours
    /// (thesis: k = 0.1), against data costs of 0…2.
    pub smoothness: f64,
    /// At most this many reciprocal pairs, spread evenly over their range of
    /// parallax difference.
    pub pairs: usize,
    /// Rounds that recompute the costs with visibility over the last depth.
    pub visibility_rounds: usize,
    /// Pairs whose light or view lies lower than this many degrees from
    /// the normal are left out: grazing views see mostly walls and shadows
    /// (with the 81 Bonn directions up to 75°, depth RMS went from 6 % of
    /// the relief at 60° to 33 % on a generated BTF).
    pub max_pair_theta: f64,
}

impl Default for DepthSettings {
    fn default() -> Self {
        DepthSettings { max_depth: 3.0, layers: 25, window: 3, smoothness: 0.1, pairs: 64, visibility_rounds: 2, max_pair_theta: 50.0 }
    }
}

/// Depths (texel units below the top plane) per texel, and the cost volume's
/// winner-take-all labels for comparison.
#[derive(Debug, Clone)]
pub struct DepthResult {
    pub depth: Vec<f64>,
    pub labels: Vec<usize>,
    pub pairs_used: usize,
}

/// Shift of a point at unit depth in the image of view `k`.
fn parallax(k: [f64; 3]) -> (f64, f64) {
    (k[0] / k[2], k[1] / k[2])
}

/// The reciprocal pairs used (A, B with A < B): of those whose directions
/// lie within `max_theta_deg` of the normal and whose two views see
/// parallax differently, `n` spread evenly from the most to the least
/// different.
pub fn choose_pairs(btf: &BtfData, n: usize, max_theta_deg: f64) -> Vec<(usize, usize)> {
    let min_z = max_theta_deg.to_radians().cos() - 1e-9;
    let mut pairs: Vec<(f64, usize, usize)> = (0..btf.dirs.len())
        .filter_map(|a| btf.reciprocal[a].filter(|&b| b > a).map(|b| (a, b)))
        .filter(|&(a, _)| btf.dirs[a].0[2] >= min_z && btf.dirs[a].1[2] >= min_z)
        .map(|(a, b)| {
            let (pa, pb) = (parallax(btf.dirs[a].1), parallax(btf.dirs[b].1));
            (((pa.0 - pb.0).powi(2) + (pa.1 - pb.1).powi(2)).sqrt(), a, b)
        })
        .filter(|p| p.0 > 1e-6)
        .collect();
    // Ties in the order the images were given (they are held view-major).
    pairs.sort_by(|x, y| y.0.total_cmp(&x.0).then(btf.source[x.1].cmp(&btf.source[y.1])));
    // Spread over the range of parallax (the largest alone are all mirror
    // configurations, which symmetric structures can fool).
    let step = (pairs.len() as f64 / n.max(1) as f64).max(1.0);
    (0..n.min(pairs.len())).map(|i| pairs[(i as f64 * step) as usize]).map(|(_, a, b)| (a, b)).collect()
}

/// Whether a point at (x, y), depth δ below the top plane, sees direction
/// `k` over the surface whose depths are `surface` (texel-major): the ray
/// toward k stays above it until it leaves through the top plane.
pub fn sees(surface: &[f64], w: usize, h: usize, x: f64, y: f64, delta: f64, k: [f64; 3]) -> bool {
    if delta <= 0.0 {
        return true;
    }
    let (sx, sy) = (k[0] / k[2], k[1] / k[2]);
    let across = (sx * sx + sy * sy).sqrt();
    if across < 1e-9 {
        return true;
    }
    let depth_at = |x: f64, y: f64| {
        let (k, ax, ay) = corners(w, h, x, y);
        let at = |i: usize| surface[k[i]];
        (1.0 - ay) * ((1.0 - ax) * at(0) + ax * at(1)) + ay * ((1.0 - ax) * at(2) + ax * at(3))
    };
    // Rise in steps of half a texel across; blocked where the surface is
    // above the ray (smaller depth) by more than a quarter texel.
    let step = 0.5 / across;
    let mut t = step;
    while t < delta {
        if depth_at(x + sx * t, y + sy * t) < delta - t - 0.25 {
            return false;
        }
        t += step;
    }
    true
}

/// Data cost D(x, l) = 1 − mean NCC, texel-major (x · layers + l). With a
/// `surface` estimate (depth per texel), a pair counts at a hypothesis only
/// where the point sees both of its directions over that surface (the
/// thesis' visibility v(x, k1, k2)); with none seen, the cost is 1.
pub fn cost_volume(btf: &BtfData, s: &DepthSettings, surface: Option<&[f64]>) -> (Vec<f32>, usize) {
    let pairs = choose_pairs(btf, s.pairs, s.max_pair_theta);
    let (w, h, l) = (btf.width, btf.height, s.layers.max(2));
    // Log luminance of the pairs' images, with a floor so black (shadowed)
    // pixels stay finite; `slot` numbers those images.
    let mut used: Vec<usize> = pairs.iter().flat_map(|&(a, b)| [a, b]).collect();
    used.sort_unstable();
    used.dedup();
    let mut slot = vec![usize::MAX; btf.images()];
    for (j, &i) in used.iter().enumerate() {
        slot[i] = j;
    }
    let logs: Vec<Vec<f32>> = btf
        .images_of(&used)
        .into_par_iter()
        .map(|img| {
            let mean = img.iter().sum::<f32>() / img.len().max(1) as f32;
            let floor = (1e-3 * mean).max(1e-8);
            img.chunks_exact(3).map(|c| ((c[0] + c[1] + c[2]) / 3.0 + floor).ln()).collect()
        })
        .collect();
    let sample = |i: usize, x: f64, y: f64| -> f32 {
        let (k, ax, ay) = corners(w, h, x, y);
        let (ax, ay) = (ax as f32, ay as f32);
        let at = |j: usize| logs[slot[i]][k[j]];
        (1.0 - ay) * ((1.0 - ax) * at(0) + ax * at(1)) + ay * ((1.0 - ax) * at(2) + ax * at(3))
    };
    let half = (s.window / 2) as i64;
    let mut cost = vec![0f32; w * h * l];
    cost.par_chunks_mut(l).enumerate().for_each(|(k, out)| {
        let (cx, cy) = ((k % w) as f64 + 0.5, (k / w) as f64 + 0.5);
        let mut a = Vec::with_capacity(s.window * s.window);
        let mut b = Vec::with_capacity(s.window * s.window);
        for (li, o) in out.iter_mut().enumerate() {
            let delta = s.max_depth * li as f64 / (l - 1) as f64;
            let (mut sum, mut used) = (0.0f64, 0usize);
            for &(ia, ib) in &pairs {
                if let Some(surf) = surface {
                    let (k1, k2) = btf.dirs[ia];
                    if !sees(surf, w, h, cx, cy, delta, k1) || !sees(surf, w, h, cx, cy, delta, k2) {
                        continue;
                    }
                }
                used += 1;
                let (pa, pb) = (parallax(btf.dirs[ia].1), parallax(btf.dirs[ib].1));
                a.clear();
                b.clear();
                for dy in -half..=half {
                    for dx in -half..=half {
                        let (x, y) = (cx + dx as f64, cy + dy as f64);
                        a.push(sample(ia, x + delta * pa.0, y + delta * pa.1));
                        b.push(sample(ib, x + delta * pb.0, y + delta * pb.1));
                    }
                }
                sum += ncc(&a, &b);
            }
            *o = if used == 0 { 1.0 } else { (1.0 - sum / used as f64) as f32 };
        }
    });
    (cost, pairs.len())
}

/// Normalized cross correlation of two windows (0 when either is flat).
fn ncc(a: &[f32], b: &[f32]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().map(|&v| v as f64).sum::<f64>() / n, b.iter().map(|&v| v as f64).sum::<f64>() / n);
    let (mut ab, mut aa, mut bb) = (0.0, 0.0, 0.0);
    for (&x, &y) in a.iter().zip(b) {
        let (x, y) = (x as f64 - ma, y as f64 - mb);
        ab += x * y;
        aa += x * x;
        bb += y * y;
    }
    if aa < 1e-12 || bb < 1e-12 {
        0.0
    } else {
        ab / (aa * bb).sqrt()
    }
}

/// The labelling minimizing data plus `smoothness`·|Δlabel| over 4-neighbours.
pub fn label_by_graph_cut(cost: &[f32], width: usize, height: usize, layers: usize, smoothness: f64) -> Vec<usize> {
    let n = width * height;
    let per = layers - 1;
    let node = |x: usize, l: usize| x * per + (l - 1);
    let mut g = Graph::new(n * per);
    let big = 1e9;
    for x in 0..n {
        let d = |l: usize| cost[x * layers + l] as f64;
        g.add_terminal(node(x, 1), d(0), 0.0);
        for l in 1..per {
            g.add_edge(node(x, l), node(x, l + 1), d(l), big);
        }
        g.add_terminal(node(x, per), 0.0, d(layers - 1));
        let (c, r) = (x % width, x / width);
        for y in [r * width + (c + 1) % width, ((r + 1) % height) * width + c] {
            if y != x {
                for l in 1..=per {
                    g.add_edge(node(x, l), node(y, l), smoothness, smoothness);
                }
            }
        }
    }
    g.max_flow();
    (0..n).map(|x| (1..=per).take_while(|&l| g.segment(node(x, l)) == Segment::Source).count()).collect()
}

/// Depth per texel: cost volume, graph cut, then `s.visibility_rounds`
/// times again with the pairs each hypothesis cannot see left out (over
/// the last estimate).
pub fn reconstruct_depth(btf: &BtfData, s: &DepthSettings) -> DepthResult {
    let l = s.layers.max(2);
    let mut surface: Option<Vec<f64>> = None;
    let mut result = None;
    for _ in 0..=s.visibility_rounds {
        let (cost, pairs_used) = cost_volume(btf, s, surface.as_deref());
        // Smoothness is per texel of depth difference: k·Δδ per layer step.
        let labels = label_by_graph_cut(&cost, btf.width, btf.height, l, s.smoothness * s.max_depth / (l - 1) as f64);
        let depth: Vec<f64> = labels.iter().map(|&k| s.max_depth * k as f64 / (l - 1) as f64).collect();
        surface = Some(depth.clone());
        result = Some(DepthResult { depth, labels, pairs_used });
    }
    result.expect("at least one round")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_graph_cut_is_the_exact_minimum_of_a_small_labelling() {
        // 3 × 2 texels, 4 labels: compare with brute force over all 4^6.
        let (w, h, l) = (3usize, 2usize, 4usize);
        let cost: Vec<f32> = (0..w * h * l).map(|i| ((i * 7919) % 13) as f32 / 6.0).collect();
        let k = 0.4;
        let energy = |lab: &[usize]| {
            let mut e: f64 = (0..w * h).map(|x| cost[x * l + lab[x]] as f64).sum();
            for x in 0..w * h {
                let (c, r) = (x % w, x / w);
                for y in [r * w + (c + 1) % w, ((r + 1) % h) * w + c] {
                    if y != x {
                        e += k * (lab[x] as f64 - lab[y] as f64).abs();
                    }
                }
            }
            e
        };
        let best = (0..l.pow((w * h) as u32)).map(|code| {
            let lab: Vec<usize> = (0..w * h).map(|x| (code / l.pow(x as u32)) % l).collect();
            energy(&lab)
        }).fold(f64::INFINITY, f64::min);
        let got = label_by_graph_cut(&cost, w, h, l, k);
        assert!((energy(&got) - best).abs() < 1e-9, "{} against {best}", energy(&got));
    }
}
