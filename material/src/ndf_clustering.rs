//! Clustering per-texel NDFs into basis materials (thesis ch. 6 §4.3).
//!
//! Each NDF is resampled to polar coordinates (rings of θ_h up to the
//! half vectors the BTF measures, at most 70°, × bins of φ_h, all three
//! channels) and scaled to unit length (its shape is what is clustered),
//! where a rotation about the normal is a circular shift in φ. The shift
//! aligning NDF f to g is found by phase correlation (Fourier shift
//! theorem): the maximum over s of the inverse transform of
//! Σ_rings,channels F·conj(G), computed with `rustfft`. k-means then
//! aligns every NDF to each centre before measuring the distance (L2 over
//! the polar samples) and averages the aligned members. Texels weigh 1/(e
//! + 0.01)² with e their fit's log-radiance RMS, so fits the
//! meso-structure spoiled (a shoulder whose normal is a few degrees off)
//! pull little. Seeding is greedy: each next centre is the candidate
//! (every n/64-th texel) that most lowers the weighted distances of every
//! n/4096-th texel to their nearest centres; farthest-point seeding
//! picked a handful of outlying fits instead, and the count below then
//! preferred them. The number of clusters is the one of least separation
//! index SI(n) = RMS(member − centre distance) / (least distance between
//! two centres) for n = 2 … `max_clusters`, among the counts whose every
//! cluster carries at least 1 % of the weight (else a few spoiled fits
//! unlike any material, gathered in a cluster of their own, lower the
//! RMS and win); with every SI ≥ 1 (clusters overlap) one cluster. Relaxation labelling removes boundary noise:
//! each texel's probabilities ∝ exp(−d²/2σ²) (d its aligned distance to a
//! centre, σ² the mean of the k-means assignment's), pulled toward the
//! 4-neighbours' for a few rounds. With 1/d probabilities, which barely
//! tell a near centre from a far one, the majority took over every texel.
//! A texel's orientation is its alignment shift to its cluster's centre,
//! refined below a bin by the parabola through the correlation's peak.

use std::sync::Arc;

use rayon::prelude::*;
use rustfft::num_complex::Complex;
use rustfft::{Fft, FftPlanner};

use crate::parabolic_ndf::ParabolicNdf;

/// Polar resampling: rings and azimuth bins.
pub const RINGS: usize = 8;
pub const BINS: usize = 32;
/// Largest θ_h of the rings, degrees (decomposition lowers it to the
/// BTF's measured extent).
pub const MAX_THETA_DEG: f64 = 70.0;
/// Added to a fit's log-radiance RMS in its weight 1/(e + floor)²: an
/// exact fit weighs as much as one 1 % off.
pub const FIT_ERROR_FLOOR: f64 = 0.01;
/// The least share of the texels' total weight a basis material carries;
/// a count with a lighter cluster is not chosen (SI = ∞).
pub const MIN_WEIGHT_SHARE: f64 = 0.01;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClusterSettings {
    pub max_clusters: usize,
    pub iterations: usize,
    pub relaxation_rounds: usize,
    /// Largest θ_h of the polar rings, degrees.
    pub max_theta_deg: f64,
}

impl Default for ClusterSettings {
    fn default() -> Self {
        ClusterSettings { max_clusters: 4, iterations: 12, relaxation_rounds: 12, max_theta_deg: MAX_THETA_DEG }
    }
}

/// An NDF as RINGS × BINS × 3 polar samples.
pub fn to_polar(n: &ParabolicNdf, max_theta_deg: f64) -> Vec<f64> {
    let mut out = vec![0.0; RINGS * BINS * 3];
    for r in 0..RINGS {
        let theta = max_theta_deg.to_radians() * (r as f64 + 0.5) / RINGS as f64;
        for b in 0..BINS {
            let phi = std::f64::consts::TAU * b as f64 / BINS as f64;
            let v = n.lookup([theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos()]);
            for c in 0..3 {
                out[(r * BINS + b) * 3 + c] = v[c];
            }
        }
    }
    out
}

/// `v` turned by `s` bins: out(φ) = v(φ − s).
pub fn rotate(v: &[f64], s: usize) -> Vec<f64> {
    let mut out = vec![0.0; v.len()];
    for r in 0..RINGS {
        for b in 0..BINS {
            let from = (b + BINS - s % BINS) % BINS;
            for c in 0..3 {
                out[(r * BINS + b) * 3 + c] = v[(r * BINS + from) * 3 + c];
            }
        }
    }
    out
}

fn distance2(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum()
}

struct Aligner {
    fwd: Arc<dyn Fft<f64>>,
    inv: Arc<dyn Fft<f64>>,
}

impl Aligner {
    fn new() -> Aligner {
        let mut p = FftPlanner::new();
        Aligner { fwd: p.plan_fft_forward(BINS), inv: p.plan_fft_inverse(BINS) }
    }

    fn spectra(&self, v: &[f64]) -> Vec<Vec<Complex<f64>>> {
        (0..RINGS * 3)
            .map(|rc| {
                let (r, c) = (rc / 3, rc % 3);
                let mut buf: Vec<Complex<f64>> = (0..BINS).map(|b| Complex::new(v[(r * BINS + b) * 3 + c], 0.0)).collect();
                self.fwd.process(&mut buf);
                buf
            })
            .collect()
    }

    /// The correlation of `f` with `g` turned by every shift.
    fn correlation(&self, f: &[Vec<Complex<f64>>], g: &[Vec<Complex<f64>>]) -> Vec<f64> {
        let mut h = vec![Complex::new(0.0, 0.0); BINS];
        for (a, b) in f.iter().zip(g) {
            for k in 0..BINS {
                h[k] += a[k] * b[k].conj();
            }
        }
        self.inv.process(&mut h);
        h.iter().map(|c| c.re).collect()
    }

    /// The shift s (bins) that best aligns `f` to `g` (rotate(g, s) ≈ f),
    /// from their spectra.
    fn shift(&self, f: &[Vec<Complex<f64>>], g: &[Vec<Complex<f64>>]) -> usize {
        let h = self.correlation(f, g);
        (0..BINS).max_by(|&x, &y| h[x].total_cmp(&h[y])).unwrap_or(0)
    }

    /// The same shift to a fraction of a bin: the parabola through the
    /// peak and its two neighbours.
    fn fine_shift(&self, f: &[Vec<Complex<f64>>], g: &[Vec<Complex<f64>>]) -> f64 {
        let h = self.correlation(f, g);
        let s = (0..BINS).max_by(|&x, &y| h[x].total_cmp(&h[y])).unwrap_or(0);
        let (a, b, c) = (h[(s + BINS - 1) % BINS], h[s], h[(s + 1) % BINS]);
        let den = a - 2.0 * b + c;
        let off = if den < 0.0 { (0.5 * (a - c) / den).clamp(-0.5, 0.5) } else { 0.0 };
        s as f64 + off
    }
}

/// The shift (bins) that best aligns `f` to `g`.
pub fn align(f: &[f64], g: &[f64]) -> usize {
    let a = Aligner::new();
    a.shift(&a.spectra(f), &a.spectra(g))
}

#[derive(Debug, Clone)]
pub struct Clustering {
    /// Cluster of each texel.
    pub labels: Vec<usize>,
    /// Rotation of each texel's NDF from its centre, radians.
    pub orientation: Vec<f64>,
    /// Centres (polar), in their own frames.
    pub centers: Vec<Vec<f64>>,
    /// SI(n) for n = 2 … max (what chose the count).
    pub separation: Vec<(usize, f64)>,
}

fn kmeans(data: &[Vec<f64>], spectra: &[Vec<Vec<Complex<f64>>>], weight: &[f64], k: usize, iterations: usize, al: &Aligner) -> (Vec<usize>, Vec<usize>, Vec<Vec<f64>>, f64) {
    let n = data.len();
    // The first centre: the texel nearest the mean.
    let mean: Vec<f64> = (0..data[0].len()).map(|i| data.iter().map(|d| d[i]).sum::<f64>() / n as f64).collect();
    let first = (0..n).min_by(|&a, &b| distance2(&data[a], &mean).total_cmp(&distance2(&data[b], &mean))).unwrap_or(0);
    let mut centers = vec![data[first].clone()];
    // Greedy seeding: the next centre is the candidate that most lowers
    // the weighted sum of every texel's distance to its nearest centre.
    // Candidates and the texels that judge them are spread over the
    // sample (every n/64-th and every n/4096-th texel), so a few outlying
    // fits cannot win the way they win farthest-point seeding.
    let candidates: Vec<usize> = (0..n).step_by((n / 64).max(1)).collect();
    let judges: Vec<usize> = (0..n).step_by((n / 4096).max(1)).collect();
    let aligned = |a: usize, c: &[f64], sc: &[Vec<Complex<f64>>]| distance2(&rotate(c, al.shift(&spectra[a], sc)), &data[a]);
    let mut near: Vec<f64> = {
        let s0 = al.spectra(&centers[0]);
        judges.par_iter().map(|&a| aligned(a, &centers[0], &s0)).collect()
    };
    while centers.len() < k {
        let gains: Vec<f64> = candidates
            .par_iter()
            .map(|&c| judges.iter().zip(&near).map(|(&a, &d)| weight[a] * (d - aligned(a, &data[c], &spectra[c])).max(0.0)).sum())
            .collect();
        let best = (0..candidates.len()).max_by(|&a, &b| gains[a].total_cmp(&gains[b])).unwrap_or(0);
        let c = candidates[best];
        centers.push(data[c].clone());
        near = judges.par_iter().zip(&near).map(|(&a, &d)| d.min(aligned(a, &data[c], &spectra[c]))).collect();
    }
    let (mut labels, mut shifts) = (vec![0usize; n], vec![0usize; n]);
    let mut total = 0.0;
    for _ in 0..iterations.max(1) {
        let cs: Vec<Vec<Vec<Complex<f64>>>> = centers.iter().map(|c| al.spectra(c)).collect();
        let assigned: Vec<(f64, usize, usize)> = (0..n)
            .into_par_iter()
            .map(|i| {
                let mut best = (f64::INFINITY, 0, 0);
                for (j, c) in centers.iter().enumerate() {
                    let s = al.shift(&spectra[i], &cs[j]);
                    let d = distance2(&rotate(c, s), &data[i]);
                    if d < best.0 {
                        best = (d, j, s);
                    }
                }
                best
            })
            .collect();
        total = 0.0;
        let wsum: f64 = weight.iter().sum();
        for (i, best) in assigned.iter().enumerate() {
            total += weight[i] * best.0 * n as f64 / wsum;
            labels[i] = best.1;
            shifts[i] = best.2;
        }
        for (j, c) in centers.iter_mut().enumerate() {
            let members: Vec<usize> = (0..n).filter(|&i| labels[i] == j).collect();
            if members.is_empty() {
                continue;
            }
            let mut acc = vec![0.0; c.len()];
            let mw: f64 = members.iter().map(|&i| weight[i]).sum();
            for &i in &members {
                // Turn the member back into the centre's frame.
                for (a, v) in acc.iter_mut().zip(rotate(&data[i], BINS - shifts[i])) {
                    *a += weight[i] * v / mw;
                }
            }
            *c = acc;
        }
    }
    (labels, shifts, centers, (total / n as f64).sqrt())
}

/// Cluster `ndfs` (one per texel of a `width`×`height` grid), each fitted
/// with log-radiance RMS `fit_error`.
pub fn cluster(ndfs: &[ParabolicNdf], fit_error: &[f64], width: usize, height: usize, s: &ClusterSettings) -> Clustering {
    let al = Aligner::new();
    // Shapes only: each polar NDF scaled to unit length (a texel fit's
    // scale trades against its Fresnel term and says little of the material).
    let data: Vec<Vec<f64>> = ndfs
        .par_iter()
        .map(|n| {
            let v = to_polar(n, s.max_theta_deg);
            let l = v.iter().map(|x| x * x).sum::<f64>().sqrt();
            if l > 0.0 { v.into_iter().map(|x| x / l).collect() } else { v }
        })
        .collect();
    let spectra: Vec<Vec<Vec<Complex<f64>>>> = data.par_iter().map(|d| al.spectra(d)).collect();
    let weight: Vec<f64> = fit_error.iter().map(|e| 1.0 / (e + FIT_ERROR_FLOOR).powi(2)).collect();
    let mut best: Option<(f64, (Vec<usize>, Vec<usize>, Vec<Vec<f64>>, f64))> = None;
    let mut separation = Vec::new();
    for k in 2..=s.max_clusters.max(2).min(data.len().max(2)) {
        let r = kmeans(&data, &spectra, &weight, k, s.iterations, &al);
        let mut closest = f64::INFINITY;
        for a in 0..r.2.len() {
            for b in a + 1..r.2.len() {
                let sb = al.shift(&al.spectra(&r.2[a]), &al.spectra(&r.2[b]));
                closest = closest.min(distance2(&rotate(&r.2[b], sb), &r.2[a]).sqrt());
            }
        }
        // A basis material carries at least MIN_WEIGHT_SHARE of the weight.
        let total: f64 = weight.iter().sum();
        let lightest = (0..k).map(|j| (0..data.len()).filter(|&i| r.0[i] == j).map(|i| weight[i]).sum::<f64>()).fold(f64::INFINITY, f64::min);
        let si = if closest > 0.0 && lightest >= MIN_WEIGHT_SHARE * total { r.3 / closest } else { f64::INFINITY };
        separation.push((k, si));
        if best.as_ref().is_none_or(|b| si < b.0) {
            best = Some((si, r));
        }
    }
    let (si, (_, _, mut centers, _)) = best.expect("at least one count tried");
    if !(si < 1.0) {
        let r = kmeans(&data, &spectra, &weight, 1, s.iterations, &al);
        centers = r.2;
    }
    let cs: Vec<Vec<Vec<Complex<f64>>>> = centers.iter().map(|c| al.spectra(c)).collect();
    let (mut labels, mut shifts): (Vec<usize>, Vec<usize>) = (0..data.len())
        .into_par_iter()
        .map(|i| {
            let mut best = (f64::INFINITY, 0, 0);
            for (j, c) in centers.iter().enumerate() {
                let s = al.shift(&spectra[i], &cs[j]);
                let d = distance2(&rotate(c, s), &data[i]);
                if d < best.0 {
                    best = (d, j, s);
                }
            }
            (best.1, best.2)
        })
        .unzip();
    relax(&data, &spectra, &centers, &al, width, height, s.relaxation_rounds, &mut labels, &mut shifts);
    let cs: Vec<Vec<Vec<Complex<f64>>>> = centers.iter().map(|c| al.spectra(c)).collect();
    let orientation = (0..data.len()).into_par_iter().map(|i| std::f64::consts::TAU * al.fine_shift(&spectra[i], &cs[labels[i]]) / BINS as f64).collect();
    Clustering { labels, orientation, centers, separation }
}

/// Relaxation labelling over the 4-neighbours (wrapping).
#[allow(clippy::too_many_arguments)]
fn relax(data: &[Vec<f64>], spectra: &[Vec<Vec<Complex<f64>>>], centers: &[Vec<f64>], al: &Aligner, w: usize, h: usize, rounds: usize, labels: &mut [usize], shifts: &mut [usize]) {
    let k = centers.len();
    if k < 2 || rounds == 0 {
        return;
    }
    let cs: Vec<Vec<Vec<Complex<f64>>>> = centers.iter().map(|c| al.spectra(c)).collect();
    let n = data.len();
    let sigma2 = {
        let d: f64 = (0..n).map(|i| distance2(&rotate(&centers[labels[i]], shifts[i]), &data[i])).sum::<f64>() / n as f64;
        d.max(1e-300)
    };
    let mut p = vec![0.0; n * k];
    let mut sh = vec![0usize; n * k];
    p.par_chunks_mut(k).zip(sh.par_chunks_mut(k)).enumerate().for_each(|(i, (p, sh))| {
        let mut sum = 0.0;
        for j in 0..k {
            let s = al.shift(&spectra[i], &cs[j]);
            sh[j] = s;
            let d = distance2(&rotate(&centers[j], s), &data[i]).sqrt();
            p[j] = (-d * d / (2.0 * sigma2)).exp() + 1e-300;
            sum += p[j];
        }
        for v in p.iter_mut() {
            *v /= sum;
        }
    });
    for _ in 0..rounds {
        let mut next = p.clone();
        for i in 0..n {
            let (c, r) = (i % w, i / w);
            let nb = [r * w + (c + 1) % w, r * w + (c + w - 1) % w, ((r + 1) % h) * w + c, ((r + h - 1) % h) * w + c];
            let mut sum = 0.0;
            for j in 0..k {
                let q: f64 = nb.iter().map(|&m| p[m * k + j]).sum::<f64>() / 4.0;
                next[i * k + j] = p[i * k + j] * (1.0 + q);
                sum += next[i * k + j];
            }
            for j in 0..k {
                next[i * k + j] /= sum;
            }
        }
        p = next;
    }
    for i in 0..n {
        let j = (0..k).max_by(|&a, &b| p[i * k + a].total_cmp(&p[i * k + b])).unwrap_or(0);
        labels[i] = j;
        shifts[i] = sh[i * k + j];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::lobe;

    #[test]
    fn phase_correlation_recovers_a_known_rotation() {
        // Off-centre, so no rotation but the identity maps it to itself.
        let f = to_polar(&ParabolicNdf::from_fn(16, |h| {
            let (u, v) = crate::parabolic_ndf::to_parabolic(h);
            let g = (-((u - 0.25).powi(2) / 0.02) - v * v / 0.005).exp();
            [g, 0.8 * g, 0.6 * g]
        }), MAX_THETA_DEG);
        for s in [0usize, 3, 7, 16, 29] {
            let g = rotate(&f, s);
            assert_eq!(align(&g, &f), s, "rotated by {s} bins");
        }
    }

    #[test]
    fn two_materials_in_two_orientations_make_two_clusters() {
        // A 8 × 8 grid: left half an anisotropic lobe turned by 0 or 8 bins
        // (alternating rows), right half a broad one.
        let (w, h) = (8usize, 8usize);
        let aniso = lobe(0.3, 0.08, [1.0, 0.9, 0.8]);
        let broad = lobe(0.5, 0.45, [0.6, 0.7, 1.0]);
        let turned = {
            // The anisotropic lobe turned by 90° (8 bins): swap its axes.
            lobe(0.08, 0.3, [1.0, 0.9, 0.8])
        };
        let ndfs: Vec<ParabolicNdf> = (0..w * h).map(|i| if i % w < 4 { if (i / w) % 2 == 0 { aniso.clone() } else { turned.clone() } } else { broad.clone() }).collect();
        let c = cluster(&ndfs, &vec![0.0; w * h], w, h, &ClusterSettings::default());
        assert_eq!(c.centers.len(), 2, "{:?}", c.separation);
        for i in 0..w * h {
            assert_eq!(c.labels[i] == c.labels[0], i % w < 4, "texel {i}");
        }
        // The two orientations of the anisotropic half differ by 90°.
        let d = (c.orientation[w] - c.orientation[0]).rem_euclid(std::f64::consts::PI);
        assert!((d - std::f64::consts::FRAC_PI_2).abs() < 0.2, "{d}");
    }

    #[test]
    fn a_few_spoiled_fits_neither_make_a_material_nor_move_the_boundary() {
        // 32 × 32: left half a glossy lobe, right half a broad one; every
        // 37th texel's fit is spoiled (an off-centre highlight, as a tilted
        // normal gives, each off in its own way) and says so by its fit
        // error.
        let (w, h) = (32usize, 32usize);
        // Each texel's lobe a little wider or narrower (±6 %).
        let scale = |i: usize| 1.0 + 0.06 * ((i as f64 * 0.7).sin());
        let glossy = |i: usize| lobe(0.2 * scale(i), 0.1 * scale(i + 1), [1.0, 0.85, 0.7]);
        let broad = |i: usize| lobe(0.45 * scale(i), 0.38 * scale(i + 1), [0.9, 0.95, 1.0]);
        let spoiled = |i: usize| {
            let (a, r, width) = (i as f64 * 2.4, 0.2 + 0.05 * (i % 4) as f64, 0.005 + 0.002 * (i % 5) as f64);
            ParabolicNdf::from_fn(16, |h| {
                let (u, v) = crate::parabolic_ndf::to_parabolic(h);
                let g = (-((u - r * a.cos()).powi(2) + (v - r * a.sin()).powi(2)) / width).exp();
                [g, 0.9 * g, 0.8 * g]
            })
        };
        let bad = |i: usize| i % 37 == 5;
        let ndfs: Vec<ParabolicNdf> = (0..w * h).map(|i| if bad(i) { spoiled(i) } else if i % w < 16 { glossy(i) } else { broad(i) }).collect();
        let errors: Vec<f64> = (0..w * h).map(|i| if bad(i) { 0.08 } else { 0.01 }).collect();
        let c = cluster(&ndfs, &errors, w, h, &ClusterSettings::default());
        assert_eq!(c.centers.len(), 2, "{:?}", c.separation);
        for i in 0..w * h {
            // Relaxation gives each spoiled texel its neighbours' label.
            assert_eq!(c.labels[i] == c.labels[0], i % w < 16, "texel {i} (spoiled: {})", bad(i));
        }
    }
}
