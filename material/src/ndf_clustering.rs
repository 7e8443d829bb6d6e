//! Clustering per-texel NDFs into basis materials (thesis ch. 6 §4.3).
//!
//! Each NDF is resampled to polar coordinates (rings of θ_h × bins of
//! φ_h, all three channels) and scaled to unit length (its shape is what
//! is clustered), where a rotation about the normal is a circular shift
//! in φ. The shift aligning NDF f to g is found by phase
//! correlation (Fourier shift theorem): the maximum over s of the inverse
//! transform of Σ_rings,channels F·conj(G), computed with `rustfft`.
//! k-means then aligns every NDF to each centre before measuring the
//! distance (L2 over the polar samples) and averages the aligned members.
//! The number of clusters is the one of least separation index SI(n) =
//! RMS(member − centre distance) / (least distance between two centres)
//! for n = 2 … `max_clusters`; with every SI ≥ 1 (clusters overlap) one
//! cluster. Relaxation labelling (probabilities ∝ 1/distance, pulled
//! toward the 4-neighbours' for a few rounds) removes boundary noise. A
//! texel's orientation is its alignment shift to its cluster's centre,
//! refined below a bin by the parabola through the correlation's peak.

use std::sync::Arc;

use rayon::prelude::*;
use rustfft::num_complex::Complex;
use rustfft::{Fft, FftPlanner};

use crate::parabolic_ndf::ParabolicNdf;

/// Polar resampling: rings and azimuth bins.
pub const RINGS: usize = 8;
pub const BINS: usize = 32;
/// Largest θ_h of the rings, degrees.
pub const MAX_THETA_DEG: f64 = 70.0;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClusterSettings {
    pub max_clusters: usize,
    pub iterations: usize,
    pub relaxation_rounds: usize,
}

impl Default for ClusterSettings {
    fn default() -> Self {
        ClusterSettings { max_clusters: 4, iterations: 12, relaxation_rounds: 12 }
    }
}

/// An NDF as RINGS × BINS × 3 polar samples.
pub fn to_polar(n: &ParabolicNdf) -> Vec<f64> {
    let mut out = vec![0.0; RINGS * BINS * 3];
    for r in 0..RINGS {
        let theta = MAX_THETA_DEG.to_radians() * (r as f64 + 0.5) / RINGS as f64;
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

fn kmeans(data: &[Vec<f64>], spectra: &[Vec<Vec<Complex<f64>>>], k: usize, iterations: usize, al: &Aligner) -> (Vec<usize>, Vec<usize>, Vec<Vec<f64>>, f64) {
    let n = data.len();
    // Farthest-point seeding from the texel nearest the mean.
    let mean: Vec<f64> = (0..data[0].len()).map(|i| data.iter().map(|d| d[i]).sum::<f64>() / n as f64).collect();
    let first = (0..n).min_by(|&a, &b| distance2(&data[a], &mean).total_cmp(&distance2(&data[b], &mean))).unwrap_or(0);
    let mut centers = vec![data[first].clone()];
    while centers.len() < k {
        // Each texel's distance to its nearest centre, aligned to it.
        let cs: Vec<Vec<Vec<Complex<f64>>>> = centers.iter().map(|c| al.spectra(c)).collect();
        let near: Vec<f64> = (0..n).into_par_iter().map(|a| centers.iter().zip(&cs).map(|(c, sc)| distance2(&rotate(c, al.shift(&spectra[a], sc)), &data[a])).fold(f64::INFINITY, f64::min)).collect();
        let far = (0..n).max_by(|&a, &b| near[a].total_cmp(&near[b])).unwrap_or(0);
        centers.push(data[far].clone());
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
        for (i, best) in assigned.iter().enumerate() {
            total += best.0;
            labels[i] = best.1;
            shifts[i] = best.2;
        }
        for (j, c) in centers.iter_mut().enumerate() {
            let members: Vec<usize> = (0..n).filter(|&i| labels[i] == j).collect();
            if members.is_empty() {
                continue;
            }
            let mut acc = vec![0.0; c.len()];
            for &i in &members {
                // Turn the member back into the centre's frame.
                for (a, v) in acc.iter_mut().zip(rotate(&data[i], BINS - shifts[i])) {
                    *a += v / members.len() as f64;
                }
            }
            *c = acc;
        }
    }
    (labels, shifts, centers, (total / n as f64).sqrt())
}

/// Cluster `ndfs` (one per texel of a `width`×`height` grid).
pub fn cluster(ndfs: &[ParabolicNdf], width: usize, height: usize, s: &ClusterSettings) -> Clustering {
    let al = Aligner::new();
    // Shapes only: each polar NDF scaled to unit length (a texel fit's
    // scale trades against its Fresnel term and says little of the material).
    let data: Vec<Vec<f64>> = ndfs
        .par_iter()
        .map(|n| {
            let v = to_polar(n);
            let l = v.iter().map(|x| x * x).sum::<f64>().sqrt();
            if l > 0.0 { v.into_iter().map(|x| x / l).collect() } else { v }
        })
        .collect();
    let spectra: Vec<Vec<Vec<Complex<f64>>>> = data.par_iter().map(|d| al.spectra(d)).collect();
    let mut best: Option<(f64, (Vec<usize>, Vec<usize>, Vec<Vec<f64>>, f64))> = None;
    let mut separation = Vec::new();
    for k in 2..=s.max_clusters.max(2).min(data.len().max(2)) {
        let r = kmeans(&data, &spectra, k, s.iterations, &al);
        let mut closest = f64::INFINITY;
        for a in 0..r.2.len() {
            for b in a + 1..r.2.len() {
                let sb = al.shift(&al.spectra(&r.2[a]), &al.spectra(&r.2[b]));
                closest = closest.min(distance2(&rotate(&r.2[b], sb), &r.2[a]).sqrt());
            }
        }
        let si = if closest > 0.0 { r.3 / closest } else { f64::INFINITY };
        separation.push((k, si));
        if best.as_ref().is_none_or(|b| si < b.0) {
            best = Some((si, r));
        }
    }
    let (si, (mut labels, mut shifts, mut centers, _)) = best.expect("at least one count tried");
    if !(si < 1.0) {
        let r = kmeans(&data, &spectra, 1, s.iterations, &al);
        (labels, shifts, centers) = (r.0, r.1, r.2);
    }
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
    let mut p = vec![0.0; n * k];
    let mut sh = vec![0usize; n * k];
    p.par_chunks_mut(k).zip(sh.par_chunks_mut(k)).enumerate().for_each(|(i, (p, sh))| {
        let mut sum = 0.0;
        for j in 0..k {
            let s = al.shift(&spectra[i], &cs[j]);
            sh[j] = s;
            let d = distance2(&rotate(&centers[j], s), &data[i]).sqrt();
            p[j] = 1.0 / (d + 1e-12);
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
        }));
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
        let c = cluster(&ndfs, w, h, &ClusterSettings::default());
        assert_eq!(c.centers.len(), 2, "{:?}", c.separation);
        for i in 0..w * h {
            assert_eq!(c.labels[i] == c.labels[0], i % w < 4, "texel {i}");
        }
        // The two orientations of the anisotropic half differ by 90°.
        let d = (c.orientation[w] - c.orientation[0]).rem_euclid(std::f64::consts::PI);
        assert!((d - std::f64::consts::FRAC_PI_2).abs() < 0.2, "{d}");
    }
}
