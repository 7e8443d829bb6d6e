//! The glTF approximation of a g-BRDF material (for `material.gltf`).
//! glTF's lobe is GGX with α = roughness²; `KHR_materials_anisotropy`
//! widens it along its direction to α_t = α + s²·(1 − α) (s the strength).
//!
//! Fitted to the NDF's values where the capture measured them: the texels
//! whose half vector is within the bundle's `ndf_measured_deg` of the
//! normal (beyond it the map is filled in, and on a capture up to 45° its
//! rim holds spikes that moments of the slope would take for a rough
//! lobe). The fit is weighted least squares over the texels' solid angles,
//! `Σ ω (p − k·D_GGX(h; α_w, α_n, φ))²` with the scale k in closed form:
//! a grid over log α (0.01…1) and φ (0…180°), then a pattern search
//! around the best point. The roughness is the narrower axis's √α, the
//! strength solves the extension's mapping for the wider axis, and the
//! direction is the wider axis's angle from the tangent. A lobe with
//! (almost) nothing in the measured part is diffuse-like: roughness 1.

use crate::parabolic_ndf::ParabolicNdf;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GltfLobe {
    /// glTF roughness (√α of the narrower axis), 0…1.
    pub roughness: f64,
    /// `KHR_materials_anisotropy` strength, 0…1.
    pub anisotropy: f64,
    /// Angle of the wide axis from the tangent, radians.
    pub direction: f64,
}

/// The lobe of a material with nothing specular in its measured part.
const DIFFUSE_LIKE: GltfLobe = GltfLobe { roughness: 1.0, anisotropy: 0.0, direction: 0.0 };
/// Below this share of a unit NDF's energy (∫ p cos θ dω) in the measured
/// part a lobe counts as diffuse-like.
const MIN_MEASURED_ENERGY: f64 = 1e-3;
const ALPHA_MIN: f64 = 0.01;

/// Anisotropic GGX, normalized (∫ D cos θ_h dω = 1): widths `aw` along the
/// axis at `phi` from the tangent and `an` across it.
fn ggx(h: [f64; 3], aw: f64, an: f64, phi: f64) -> f64 {
    let (c, s) = (phi.cos(), phi.sin());
    let (x, y) = (h[0] * c + h[1] * s, -h[0] * s + h[1] * c);
    let d = x * x / (aw * aw) + y * y / (an * an) + h[2] * h[2];
    1.0 / (std::f64::consts::PI * aw * an * d * d)
}

/// `Σ ω p D`² / `Σ ω D²`: what the best scale of D explains (to maximize).
fn explained(texels: &[([f64; 3], f64, f64)], aw: f64, an: f64, phi: f64) -> f64 {
    let (mut pd, mut dd) = (0.0, 0.0);
    for &(h, p, w) in texels {
        let d = ggx(h, aw, an, phi);
        pd += w * p * d;
        dd += w * d * d;
    }
    if pd <= 0.0 || dd <= 0.0 {
        0.0
    } else {
        pd * pd / dd
    }
}

/// The glTF lobe of `ndf`, fitted where half vectors up to `measured_deg`
/// from the normal were measured.
pub fn approximate(ndf: &ParabolicNdf, measured_deg: f64) -> GltfLobe {
    let cos_max = measured_deg.clamp(1.0, 90.0).to_radians().cos();
    let mut texels: Vec<([f64; 3], f64, f64)> = Vec::new();
    let mut energy = 0.0;
    for j in 0..ndf.size {
        for i in 0..ndf.size {
            let Some(h) = ndf.texel_direction(i, j) else { continue };
            if h[2] < cos_max.max(0.05) {
                continue;
            }
            let v = ndf.values[j * ndf.size + i];
            let (p, w) = ((v[0] + v[1] + v[2]) / 3.0, ndf.texel_solid_angle(i, j));
            energy += p * h[2] * w;
            texels.push((h, p, w));
        }
    }
    if texels.len() < 3 || energy < MIN_MEASURED_ENERGY {
        return DIFFUSE_LIKE;
    }
    // Grid: log-spaced widths, the wide one no narrower; φ only matters
    // when they differ.
    let steps = 24;
    let alpha = |k: usize| ALPHA_MIN * (1.0 / ALPHA_MIN).powf(k as f64 / (steps - 1) as f64);
    let mut best = (f64::NEG_INFINITY, 1.0, 1.0, 0.0);
    for kn in 0..steps {
        for kw in kn..steps {
            let phis = if kw == kn { 1 } else { 30 };
            for kp in 0..phis {
                let (aw, an, phi) = (alpha(kw), alpha(kn), kp as f64 * std::f64::consts::PI / 30.0);
                let e = explained(&texels, aw, an, phi);
                if e > best.0 {
                    best = (e, aw, an, phi);
                }
            }
        }
    }
    // Pattern search in (ln α_w, ln α_n, φ), halving the steps.
    let (mut step_a, mut step_p) = ((1.0 / ALPHA_MIN).ln() / (steps - 1) as f64, std::f64::consts::PI / 30.0);
    for _ in 0..12 {
        let mut moved = false;
        for (da, db, dp) in [(1.0, 0.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, 1.0), (0.0, 0.0, -1.0)] {
            let aw = (best.1.ln() + da * step_a).exp().clamp(ALPHA_MIN, 1.0);
            let an = (best.2.ln() + db * step_a).exp().clamp(ALPHA_MIN, 1.0);
            let phi = best.3 + dp * step_p;
            let e = explained(&texels, aw, an, phi);
            if e > best.0 {
                best = (e, aw, an, phi);
                moved = true;
            }
        }
        if !moved {
            step_a /= 2.0;
            step_p /= 2.0;
        }
    }
    let (_, mut aw, mut an, mut direction) = best;
    if an > aw {
        std::mem::swap(&mut aw, &mut an);
        direction += std::f64::consts::FRAC_PI_2;
    }
    // The wide axis's angle from the tangent, in (−π/2, π/2].
    direction = (direction + std::f64::consts::FRAC_PI_2).rem_euclid(std::f64::consts::PI) - std::f64::consts::FRAC_PI_2;
    let anisotropy = if an >= 1.0 { 0.0 } else { ((aw - an) / (1.0 - an)).clamp(0.0, 1.0).sqrt() };
    GltfLobe { roughness: an.sqrt(), anisotropy, direction }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::lobe;

    #[test]
    fn an_isotropic_lobe_has_no_anisotropy_and_a_stretched_one_points_its_way() {
        let iso = approximate(&lobe(0.2, 0.2, [1.0; 3]), 90.0);
        assert!(iso.anisotropy < 0.05 && iso.roughness > 0.3 && iso.roughness < 0.9, "{iso:?}");
        let along_x = approximate(&lobe(0.3, 0.08, [1.0; 3]), 90.0);
        assert!(along_x.anisotropy > 0.4 && along_x.direction.abs() < 0.05, "{along_x:?}");
        let along_y = approximate(&lobe(0.08, 0.3, [1.0; 3]), 90.0);
        assert!((along_y.direction.abs() - std::f64::consts::FRAC_PI_2).abs() < 0.05, "{along_y:?}");
        assert!(approximate(&lobe(0.1, 0.1, [1.0; 3]), 90.0).roughness < iso.roughness);
    }

    #[test]
    fn a_ggx_lobe_is_recovered() {
        let truth = (0.3f64, 0.12f64, 0.5f64);
        let ndf = ParabolicNdf::from_fn(16, |h| [ggx(h, truth.0, truth.1, truth.2); 3]);
        let l = approximate(&ndf, 90.0);
        assert!((l.roughness - truth.1.sqrt()).abs() < 0.02, "{l:?}");
        assert!((l.direction - truth.2).abs() < 0.05, "{l:?}");
        let strength = ((truth.0 - truth.1) / (1.0 - truth.1)).sqrt();
        assert!((l.anisotropy - strength).abs() < 0.03, "{l:?}");
    }

    #[test]
    fn what_lies_beyond_the_measured_part_does_not_matter() {
        // A lobe measured up to 45°, its rim filled with spikes (as a fill
        // beyond the capture can leave it): the fit is that of the clean lobe.
        let clean = lobe(0.2, 0.1, [1.0; 3]);
        let mut spiked = clean.clone();
        for j in 0..spiked.size {
            for i in 0..spiked.size {
                if let Some(h) = spiked.texel_direction(i, j) {
                    if h[2] < 45f64.to_radians().cos() && (i + 2 * j) % 3 == 0 {
                        spiked.values[j * spiked.size + i] = [2.5; 3];
                    }
                }
            }
        }
        let (a, b) = (approximate(&clean, 90.0), approximate(&spiked, 45.0));
        assert!(a.roughness > 0.2 && a.anisotropy > 0.2, "{a:?}");
        assert!((a.roughness - b.roughness).abs() < 0.03 && (a.anisotropy - b.anisotropy).abs() < 0.05 && (a.direction - b.direction).abs() < 0.05, "{a:?} {b:?}");
    }

    #[test]
    fn a_lobe_empty_where_measured_is_diffuse_like() {
        let mut ndf = ParabolicNdf::zeros(16);
        ndf.values[9 * 16 + 2] = [3.0; 3];
        assert_eq!(approximate(&ndf, 45.0), DIFFUSE_LIKE);
    }
}
