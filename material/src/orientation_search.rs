//! A texel's orientation ψ (the turn of its tangent about the normal) by
//! direct search: the ψ at which its samples fit its material's lobe best.
//! The clustering's alignment (`ndf_clustering`, FFT phase correlation of
//! the texels' own NDFs) starts it; on generated BTFs sampled to 45° those
//! NDFs are too sparse for it alone (docs/gbrdf.md: median error 23° on the
//! anisotropic material, which tiles at ±29°).
//!
//! Samples are taken and prepared once in the frame of ψ = 0; a turn
//! about the normal moves only their half vectors (in the frame of ψ a
//! direction (x, y, z) reads (x cos ψ + y sin ψ, −x sin ψ + y cos ψ, z), as
//! `render::tangent_frame` turns the tangent). The error is the weighted
//! log-radiance error left with c_d fitted in closed form at the texel's
//! r0 (`als_fit::TurnSums`). Search: every `STEPS`-th of
//! a turn and the start, scored on every `SCAN_STRIDE`-th sample (the scan
//! only picks a basin; a texel sampled at the Bonn directions has hundreds
//! to thousands), then golden-section refinement on all samples within
//! one step of the best. Measured on the 64 × 64 generated BTF to 45°
//! (`material/tests/decompose.rs`): the scan on every 4th sample took the
//! material fit from 16.4 s to 10.2 s, the anisotropic material's median
//! orientation error from 10.3° to 10.9° (90th percentile 37.5° to 35.3°),
//! 3.33 JND either way; searching only near the first round's orientation
//! in the second round saved 0.8 s more but left 13.0° (54.6°) and 3.35
//! JND, so each round searches the whole turn. Then every 8th sample and
//! 6 golden steps instead of 10 (a 20° bracket to 1.1°, well inside the
//! orientation error): material fit 5.1 s to 3.7 s, 3.33 to 3.32 JND,
//! median 11.0° to 10.5° (90th percentile 35.4° to 34.8°). Radians
//! throughout.

use crate::als_fit::{FitSettings, Sample, TurnSums};
use crate::parabolic_ndf::ParabolicNdf;

/// Candidates per turn of the coarse search.
pub const STEPS: usize = 36;
/// Golden-section steps of the refinement (±one coarse step to ~1.1°).
const REFINE: usize = 6;

/// Samples scored by the coarse scan: every this many.
pub const SCAN_STRIDE: usize = 8;

/// The orientation in [0, 2π) at which `samples` (in the frame of ψ = 0)
/// fit the lobe c_s·`ndf` best at reflectance `r0`, searched from `start`.
pub fn best_orientation(samples: &[Sample], settings: &FitSettings, ndf: &ParabolicNdf, cs: f64, r0: f64, start: f64) -> f64 {
    if samples.is_empty() {
        return start.rem_euclid(std::f64::consts::TAU);
    }
    let all = TurnSums::new(samples, settings, r0);
    let err = |psi: f64| all.error(ndf, cs, psi);
    let step = std::f64::consts::TAU / STEPS as f64;
    let few: Vec<Sample> = samples.iter().step_by(SCAN_STRIDE).copied().collect();
    let scan = TurnSums::new(&few, settings, r0);
    let scored = |psi: f64| scan.error(ndf, cs, psi);
    let mut centre = (start, scored(start));
    for i in 0..STEPS {
        let psi = i as f64 * step;
        let e = scored(psi);
        if e < centre.1 {
            centre = (psi, e);
        }
    }
    let best = (centre.0, err(centre.0));
    let phi = (5f64.sqrt() - 1.0) / 2.0;
    let (mut lo, mut hi) = (best.0 - step, best.0 + step);
    let (mut x1, mut x2) = (hi - phi * (hi - lo), lo + phi * (hi - lo));
    let (mut f1, mut f2) = (err(x1), err(x2));
    for _ in 0..REFINE {
        if f1 <= f2 {
            (hi, x2, f2) = (x2, x1, f1);
            x1 = hi - phi * (hi - lo);
            f1 = err(x1);
        } else {
            (lo, x1, f1) = (x1, x2, f2);
            x2 = lo + phi * (hi - lo);
            f2 = err(x2);
        }
    }
    let (psi, e) = if f1 <= f2 { (x1, f1) } else { (x2, f2) };
    let psi = if e < best.1 { psi } else { best.0 };
    psi.rem_euclid(std::f64::consts::TAU)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dbrdf::DBrdf;
    use crate::synthetic::lobe;

    #[test]
    fn the_search_finds_a_known_turn_of_an_anisotropic_lobe() {
        // A texel of an anisotropic material turned by 0.7 rad, sampled at
        // the Bonn directions to 45°; its samples in the frame of ψ = 0.
        let p = lobe(0.2, 0.08, [1.0, 0.9, 0.8]);
        let b = DBrdf { c_d: [0.3, 0.2, 0.1], c_s: 0.4, r0: 0.1 };
        let truth = 0.7f64;
        let dirs: Vec<[f64; 3]> = crate::directions::bonn_angles().into_iter().filter(|a| a.0 <= 45.0).map(|(t, f)| crate::directions::direction(t, f)).collect();
        let mut samples = Vec::new();
        for &k1 in &dirs {
            for &k2 in &dirs {
                // The sample in the texel's own frame (turned by the truth).
                let own = crate::als_fit::turned_samples(&[Sample { k1, k2, radiance: [0.0; 3] }], truth)[0];
                let h = crate::dbrdf::half_vector(own.k1, own.k2).unwrap();
                let radiance = b.radiance(own.k1, own.k2, p.lookup(h), 3.0);
                samples.push(Sample { k1, k2, radiance });
            }
        }
        let found = best_orientation(&samples, &FitSettings::default(), &p, b.c_s, b.r0, 0.0);
        // The lobe is symmetric under a half turn: either solution.
        let d = (found - truth).rem_euclid(std::f64::consts::PI);
        let d = d.min(std::f64::consts::PI - d);
        assert!(d < 0.01, "found {found}, truth {truth}");
    }
}
