//! The glTF approximation of a g-BRDF material (for `material.gltf`).
//! glTF's lobe is GGX with α = roughness²; `KHR_materials_anisotropy`
//! widens it along its direction to α_t = α + s²·(1 − α) (s the strength).
//! Fitted by moments: slopes tan θ_h·(cos φ, sin φ) weighted by
//! p(h)·cos θ_h·dω over the sampled hemisphere give a 2 × 2 second
//! moment; along each principal axis α = √(2·E(slope²)) (the small-angle
//! width of a lobe of that spread). The roughness is the narrower axis's
//! √α, the strength solves the extension's mapping for the wider axis, and
//! the direction is the wider axis's angle from the tangent.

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

pub fn approximate(ndf: &ParabolicNdf) -> GltfLobe {
    let (mut w, mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0, 0.0);
    for j in 0..ndf.size {
        for i in 0..ndf.size {
            let Some(h) = ndf.texel_direction(i, j) else { continue };
            if h[2] < 0.05 {
                continue;
            }
            let v = ndf.values[j * ndf.size + i];
            let p = (v[0] + v[1] + v[2]) / 3.0 * h[2] * ndf.texel_solid_angle(i, j);
            let (x, y) = (h[0] / h[2], h[1] / h[2]);
            w += p;
            sxx += p * x * x;
            sxy += p * x * y;
            syy += p * y * y;
        }
    }
    if w <= 0.0 {
        return GltfLobe { roughness: 1.0, anisotropy: 0.0, direction: 0.0 };
    }
    let (a, b, c) = (sxx / w, sxy / w, syy / w);
    // Eigenvalues of [[a, b], [b, c]].
    let mean = (a + c) / 2.0;
    let d = (((a - c) / 2.0).powi(2) + b * b).sqrt();
    let (wide, narrow) = (mean + d, (mean - d).max(0.0));
    let direction = 0.5 * (2.0 * b).atan2(a - c);
    let alpha = |m: f64| (2.0 * m).sqrt().clamp(1e-3, 1.0);
    let (aw, an) = (alpha(wide), alpha(narrow));
    let anisotropy = if an >= 1.0 { 0.0 } else { ((aw - an) / (1.0 - an)).clamp(0.0, 1.0).sqrt() };
    GltfLobe { roughness: an.sqrt(), anisotropy, direction }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::lobe;

    #[test]
    fn an_isotropic_lobe_has_no_anisotropy_and_a_stretched_one_points_its_way() {
        let iso = approximate(&lobe(0.2, 0.2, [1.0; 3]));
        assert!(iso.anisotropy < 0.05 && iso.roughness > 0.3 && iso.roughness < 0.9, "{iso:?}");
        let along_x = approximate(&lobe(0.3, 0.08, [1.0; 3]));
        assert!(along_x.anisotropy > 0.4 && along_x.direction.abs() < 0.05, "{along_x:?}");
        let along_y = approximate(&lobe(0.08, 0.3, [1.0; 3]));
        assert!((along_y.direction.abs() - std::f64::consts::FRAC_PI_2).abs() < 0.05, "{along_y:?}");
        assert!(approximate(&lobe(0.1, 0.1, [1.0; 3])).roughness < iso.roughness);
    }
}
