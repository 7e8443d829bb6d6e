//! The distance at which a comparison of two vertex looks becomes visible
//! (thesis ch. 10 §2.2–§2.4) — the CPU twin of `shaders/visual_distance.wgsl`,
//! same f32 operations in the same order. For every term `k` (frequency
//! triple) and opponent channel:
//!
//! 1. phase shift `φ = √((α_t ω_t)² + (α_b ω_b)² + (α_n ω_n)²)` (radians:
//!    a rotation by α shifts a component of angular frequency ω by α·ω;
//!    the thesis prints α/ω, read as ω being a period);
//!    `φ_max = min(φ + φ_s, π)` (printed as max, which would always give π)
//!    with `φ_s = 0`: colour and material changes enter as amplitude
//!    differences instead;
//! 2. `δ_max = |a1 − a2| + min(a1, a2)·√(2 − 2 cos φ_max)` — the
//!    triangle-inequality bound on the difference of two shifted
//!    sinusoids, exact when either term vanishes (printed with the two
//!    factors swapped, which would make identical signals differ by
//!    their amplitude). Same class: `a1 = a2 = A` (the largest over light
//!    angles); different classes: `max_θ |a1(θ) − a2(θ)| + min(A1, A2)·√…`.
//!    The DC term also takes the exact colour difference `dc_diff`;
//! 3. spatial frequency `f = max(√(f_min² + f_max² + f_n²), f_pos)` with
//!    `f_min = κ_lo·min(ω_t, ω_b)/2π`, `f_max = κ_hi·max(ω_t, ω_b)/2π`,
//!    `f_n = τ·ω_n/2π` (cycles per unit), and `f_pos` half a cycle over the
//!    collapse's star — a change confined to the star holds no lower
//!    frequency;
//! 4. masker `a_m = max(a_q(band of f), min(A1, A2))` (`a_q = 0` beyond
//!    the last band edge) (no local masking of
//!    the DC term: an absolute level is not a contrast), `C*` from Daly's
//!    function (`masking`), and the largest retinal frequency `u*` with
//!    `C(u*) = C*` (`csf`, achromatic for W-K, chromatic for R-G, B-Y);
//! 5. at distance `D` the term's retinal frequency is at least
//!    `f·D·π/180` cpd, so it is visible up to `D = u*·180/(π·f)`.
//!
//! The comparison's distance is the largest over terms and channels (0: no
//! term is ever visible). Units: object units.

use super::csf::{Csf, NEWTON_STEPS};
use super::masking::{sensitivity_needed, K1};
use jnd_gpu::visual_distance::{CsfParams, VisualComparison, VisualParams, MASK_BANDS};

/// The model's constants and the spectra layout, as the kernel gets them.
pub fn params(terms: usize, lights: usize, band_edges: [f32; MASK_BANDS]) -> VisualParams {
    let pack = |c: &Csf| CsfParams {
        weights: [c.weights[0], c.weights[1], c.weights[2], 0.0],
        sigmas: [c.sigmas[0], c.sigmas[1], c.sigmas[2], 1.0],
        peak: [c.peak_frequency, c.peak, c.bound_weight, c.bound_sigma],
    };
    VisualParams {
        achromatic: pack(Csf::achromatic()),
        chromatic: pack(Csf::chromatic()),
        band_edges,
        terms: terms as u32,
        lights: lights as u32,
        class_stride: ((lights + 1) * terms * 3) as u32,
        comparisons: 0,
        k1: K1,
        newton_steps: NEWTON_STEPS as u32,
        _pad: [0; 2],
    }
}

/// Per CSF (achromatic, chromatic), a difference `δ` below which no term
/// can reach past `best` at any frequency `f ≥ f_pos`: its `C* ≥ 1/δ` then
/// exceeds `C(best/reach)` (the falling side; below the peak frequency
/// only the peak), so its frequency stays under `best/reach`. Shrunk by
/// 0.1 % so that Newton's tolerance and f32 rounding never decide.
struct SkipBelow {
    below: [f32; 2],
}

impl SkipBelow {
    fn new(vd: &VisualDistance, best: f32, reach: f32) -> SkipBelow {
        let at = best / reach;
        let least = |csf: &Csf| {
            let c = if at > csf.peak_frequency { csf.value(at) } else { csf.peak };
            if c > 0.0 { 0.999 / c } else { f32::INFINITY }
        };
        SkipBelow { below: [least(vd.achromatic), least(vd.chromatic)] }
    }
}

/// The CPU twin: the kernel's constants and term frequencies.
pub struct VisualDistance<'a> {
    pub params: VisualParams,
    pub omegas: &'a [[f32; 4]],
    achromatic: &'static Csf,
    chromatic: &'static Csf,
}

impl<'a> VisualDistance<'a> {
    pub fn new(params: VisualParams, omegas: &'a [[f32; 4]]) -> VisualDistance<'a> {
        VisualDistance { params, omegas, achromatic: Csf::achromatic(), chromatic: Csf::chromatic() }
    }

    /// The distance of one comparison whose two looks have the spectrum
    /// slots `slot_a` and `slot_b` (`class_stride` f32 each; the classes
    /// are equal when `c.class_a == c.class_b`): every term, as the kernel.
    pub fn distance(&self, c: &VisualComparison, slot_a: &[f32], slot_b: &[f32]) -> f32 {
        let mut best = 0f32;
        for k in 0..self.params.terms as usize {
            for ch in 0..3 {
                best = self.term(c, k, ch, slot_a, slot_b, best);
            }
        }
        best
    }

    /// A slot's terms that can ever be visible, by how far they could be
    /// (see [`VisualDistance::distance_ranked`]): `(3k + channel, key)`,
    /// largest key first, the DC term left out.
    pub fn rank(&self, slot: &[f32]) -> Vec<(u32, f32)> {
        let max_at = self.max_at();
        let mut out: Vec<(u32, f32)> = slot[max_at..]
            .iter()
            .enumerate()
            .skip(3)
            .filter_map(|(i, &a)| {
                let csf = if i % 3 == 0 { self.achromatic } else { self.chromatic };
                (3.0 * a * csf.peak > 1.0).then(|| (i as u32, csf.table_bound(1.0 / (3.0 * a))))
            })
            .collect();
        out.sort_unstable_by(|x, y| y.1.total_cmp(&x.1).then(x.0.cmp(&y.0)));
        out
    }

    /// The larger of `start` and [`VisualDistance::distance`], over the
    /// ranked terms of both slots, stopping once no term left could be
    /// farther than the best (a collapse's comparisons share one). Exact:
    /// a term's `δ ≤ 3·max(A1, A2)` (`|a1 − a2| ≤ max`, the shift ≤ 2), so
    /// `C* ≥ 1/δ`, its frequency at most the key, and `f ≥ f_pos`; a term
    /// in neither list has `3·max(A1, A2)·C_peak ≤ 1` and is never visible.
    /// Before a term is evaluated, its own bound `δ ≤ gap + min(A1, A2)·min(2, φ)`
    /// (`gap = 0` within a class, else `max(A1, A2)`) is held against the
    /// least difference that could still beat the best at `f_pos`,
    /// `1/C(best/reach)` (see [`SkipBelow`]): the shift `√(2 − 2 cos φ)` is
    /// at most `φ`, so most terms are passed over for a few multiplications.
    pub fn distance_ranked(&self, c: &VisualComparison, slot_a: &[f32], slot_b: &[f32], rank_a: &[(u32, f32)], rank_b: &[(u32, f32)], start: f32) -> f32 {
        let mut best = start;
        for ch in 0..3 {
            best = self.term(c, 0, ch, slot_a, slot_b, best);
        }
        let reach = 180.0 / (std::f32::consts::PI * c.f_pos);
        let max_at = self.max_at();
        let same = c.class_a == c.class_b;
        let mut skip = SkipBelow::new(self, best, reach);
        let ranks: &[&[(u32, f32)]] = if same { &[rank_a] } else { &[rank_a, rank_b] };
        for rank in ranks {
            for &(i, key) in rank.iter() {
                if key * reach <= best {
                    break;
                }
                let (k, ch) = (i as usize / 3, i as usize % 3);
                // f32 cosine near 1 loses bits: the computed shift may pass
                // φ by about 5e-4; the margin covers it.
                let shift = (self.phase_shift(c, k) * 1.001 + 1e-3).min(2.0);
                let (a1, a2) = (slot_a[max_at + i as usize], slot_b[max_at + i as usize]);
                let bound = if same { a1 * shift } else { a1.max(a2) + a1.min(a2) * shift };
                if bound < skip.below[(ch != 0) as usize] {
                    continue;
                }
                let was = best;
                best = self.term(c, k, ch, slot_a, slot_b, best);
                if best != was {
                    skip = SkipBelow::new(self, best, reach);
                }
            }
        }
        best
    }

    /// Where a slot's largest amplitudes over light angles begin (after
    /// the `lights × terms × 3` per-light ones).
    fn max_at(&self) -> usize {
        self.params.lights as usize * self.params.terms as usize * 3
    }

    /// Term `k`'s phase shift `φ` under the comparison's rotation (radians).
    fn phase_shift(&self, c: &VisualComparison, k: usize) -> f32 {
        let om = self.omegas[k];
        let (p0, p1, p2) = (c.alpha[0] * om[0], c.alpha[1] * om[1], c.alpha[2] * om[2]);
        (p0 * p0 + p1 * p1 + p2 * p2).sqrt()
    }

    /// The larger of `best` and term `k`'s distance in channel `ch`.
    fn term(&self, c: &VisualComparison, k: usize, ch: usize, slot_a: &[f32], slot_b: &[f32], best: f32) -> f32 {
        let p = &self.params;
        let (terms, lights) = (p.terms as usize, p.lights as usize);
        let max_at = self.max_at();
        let two_pi = std::f32::consts::TAU;
        let om = self.omegas[k];
        let phi = self.phase_shift(c, k);
        let phi_max = phi.min(std::f32::consts::PI);
        let shift = (2.0 - 2.0 * phi_max.cos()).max(0.0).sqrt();
        let (w_lo, w_hi) = (om[0].min(om[1]), om[0].max(om[1]));
        let f_min = c.kappa[0] * w_lo / two_pi;
        let f_max = c.kappa[1] * w_hi / two_pi;
        let f_n = c.kappa[2] * om[2] / two_pi;
        let f = (f_min * f_min + f_max * f_max + f_n * f_n).sqrt().max(c.f_pos);
        if !(f > 0.0) {
            return best;
        }
        // The band whose upper edge is the first at or above f; beyond the
        // last edge nothing masks.
        let global = (0..MASK_BANDS).find(|&b| f <= p.band_edges[b]).map_or(0.0, |b| c.global_mask[b]);
        let (a1, a2) = (slot_a[max_at + k * 3 + ch], slot_b[max_at + k * 3 + ch]);
        let mut delta = if c.class_a == c.class_b {
            a1 * shift
        } else {
            let mut diff = 0f32;
            for t in 0..lights {
                diff = diff.max((slot_a[(t * terms + k) * 3 + ch] - slot_b[(t * terms + k) * 3 + ch]).abs());
            }
            diff + a1.min(a2) * shift
        };
        let local = if k == 0 {
            delta = delta.max(c.dc_diff[ch]);
            0.0
        } else {
            a1.min(a2)
        };
        let csf = if ch == 0 { self.achromatic } else { self.chromatic };
        if delta * csf.peak <= 1.0 {
            return best;
        }
        let masker = global.max(local);
        let Some(needed) = sensitivity_needed(delta, masker) else { return best };
        let scale = 180.0 / (std::f32::consts::PI * f);
        if csf.table_bound(needed) * scale <= best {
            return best;
        }
        match csf.largest_frequency_at(needed) {
            Some(u) => best.max(u * scale),
            None => best,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One class whose only non-zero term is `k` with amplitude `a` (all
    /// light angles), and the DC term at `dc`.
    fn one_term(terms: usize, lights: usize, k: usize, a: f32, dc: f32) -> Vec<f32> {
        let mut s = vec![0f32; (lights + 1) * terms * 3];
        for t in 0..=lights {
            s[(t * terms + k) * 3] = a;
            s[(t * terms) * 3] = dc;
        }
        s
    }

    #[test]
    fn a_single_term_by_hand() {
        let (terms, lights) = (2, 1);
        let omegas = [[0.0, 0.0, 0.0, 0.0], [2.0, 2.0, 0.0, 0.0]];
        let spectra = one_term(terms, lights, 1, 50.0, 600.0);
        let vd = VisualDistance::new(params(terms, lights, [f32::INFINITY; 4]), &omegas);
        let d = |c: &VisualComparison| vd.distance(c, &spectra, &spectra);
        // α_t = 0.1 rad: φ = 0.2, δ = 50·√(2 − 2cos 0.2) = 9.983.
        let c = VisualComparison { alpha: [0.1, 0.0, 0.0], f_pos: 10.0, ..Default::default() };
        let delta = 50.0 * (2.0 - 2.0 * 0.2f32.cos()).sqrt();
        // Local masking by min(a1, a2) = 50: C* = (δ⁴ − (k1·50)⁴)^(−1/4).
        let needed = (delta.powi(4) - (K1 * 50.0).powi(4)).powf(-0.25);
        let u = Csf::achromatic().largest_frequency_at(needed).unwrap();
        let want = u * 180.0 / (std::f32::consts::PI * 10.0);
        let got = d(&c);
        assert!((got - want).abs() < 1e-4 * want, "{got} vs {want}");
        // No rotation, same class: nothing differs.
        assert_eq!(d(&VisualComparison { f_pos: 10.0, ..Default::default() }), 0.0);
    }

    #[test]
    fn distances_grow_with_the_deviation_and_shrink_with_frequency() {
        let (terms, lights) = (2, 1);
        let omegas = [[0.0, 0.0, 0.0, 0.0], [3.0, 4.0, 0.0, 0.0]];
        let spectra = one_term(terms, lights, 1, 80.0, 600.0);
        let vd = VisualDistance::new(params(terms, lights, [f32::INFINITY; 4]), &omegas);
        let d = |c: &VisualComparison| vd.distance(c, &spectra, &spectra);
        let mut last = 0.0;
        for i in 1..40 {
            let now = d(&VisualComparison { alpha: [0.01 * i as f32, 0.0, 0.0], f_pos: 5.0, ..Default::default() });
            assert!(now >= last, "step {i}: {now} < {last}");
            last = now;
        }
        assert!(last > 0.0);
        let near = d(&VisualComparison { alpha: [0.2, 0.0, 0.0], f_pos: 5.0, ..Default::default() });
        let fine = d(&VisualComparison { alpha: [0.2, 0.0, 0.0], f_pos: 10.0, ..Default::default() });
        assert!((fine - near / 2.0).abs() < 1e-3 * near, "twice the frequency, half the distance: {near} {fine}");
    }

    #[test]
    fn colour_differences_show_through_the_dc_term() {
        let (terms, lights) = (1, 1);
        let omegas = [[0.0; 4]];
        let spectra = one_term(terms, lights, 0, 0.0, 600.0);
        let vd = VisualDistance::new(params(terms, lights, [f32::INFINITY; 4]), &omegas);
        let d = |c: &VisualComparison| vd.distance(c, &spectra, &spectra);
        let c = |dc: f32| VisualComparison { dc_diff: [dc, 0.0, 0.0], f_pos: 1.0, ..Default::default() };
        assert_eq!(d(&c(0.4)), 0.0, "below threshold at every frequency (0.4·2.22 < 1)");
        assert!(d(&c(5.0)) > d(&c(1.0)) && d(&c(1.0)) > 0.0);
        // Global masking in the term's band lowers the distance.
        let mut masked = c(5.0);
        masked.global_mask = [300.0; 4];
        assert!(d(&masked) < d(&c(5.0)));
    }
}
