//! Ashikhmin's distribution-based BRDF (2006), the g-BRDF's material model
//! (thesis ch. 6 §2):
//!
//! ρ(k1, k2) = c_d/π + c_s·p(h)·F(k1·h) / (k1·n + k2·n − (k1·n)(k2·n))
//!
//! with h = (k1 + k2)/|k1 + k2|, the NDF p(h) (per channel, on a parabolic
//! map: [`crate::parabolic_ndf`]) and Schlick's Fresnel F(c) = r0 + (1 −
//! r0)(1 − c)^5. The reflected radiance of a texel lit with irradiance
//! L_i is L_r = ρ·(k1·n)·L_i. Colours are RGB; c_s and r0 are scalars.

/// Schlick's approximation of the Fresnel term at cos θ = `c`.
pub fn schlick(r0: f64, c: f64) -> f64 {
    r0 + (1.0 - r0) * (1.0 - c.clamp(0.0, 1.0)).powi(5)
}

/// The normalized half vector of `k1` and `k2` (both unit); `None` when
/// they are opposite.
pub fn half_vector(k1: [f64; 3], k2: [f64; 3]) -> Option<[f64; 3]> {
    let h = [k1[0] + k2[0], k1[1] + k2[1], k1[2] + k2[2]];
    let l = (h[0] * h[0] + h[1] * h[1] + h[2] * h[2]).sqrt();
    (l > 1e-12).then(|| h.map(|c| c / l))
}

/// The denominator k1·n + k2·n − (k1·n)(k2·n) (n = +z).
pub fn denominator(k1: [f64; 3], k2: [f64; 3]) -> f64 {
    k1[2] + k2[2] - k1[2] * k2[2]
}

/// One texel's d-BRDF parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DBrdf {
    /// Diffuse albedo, RGB in 0…1.
    pub c_d: [f64; 3],
    /// Specular intensity, 0…1 − max(c_d).
    pub c_s: f64,
    /// Reflectance at normal incidence, 0…1.
    pub r0: f64,
}

impl DBrdf {
    /// ρ(k1, k2) with the NDF value `p_h` = p(h) per channel (both
    /// directions above the surface; 0 otherwise).
    pub fn eval(&self, k1: [f64; 3], k2: [f64; 3], p_h: [f64; 3]) -> [f64; 3] {
        if k1[2] <= 0.0 || k2[2] <= 0.0 {
            return [0.0; 3];
        }
        let spec = match half_vector(k1, k2) {
            Some(h) => self.c_s * schlick(self.r0, k1[0] * h[0] + k1[1] * h[1] + k1[2] * h[2]) / denominator(k1, k2),
            None => 0.0,
        };
        [0, 1, 2].map(|c| self.c_d[c] / std::f64::consts::PI + spec * p_h[c])
    }

    /// The radiance L_r = ρ·(k1·n)·L_i.
    pub fn radiance(&self, k1: [f64; 3], k2: [f64; 3], p_h: [f64; 3], irradiance: f64) -> [f64; 3] {
        let r = self.eval(k1, k2, p_h);
        r.map(|v| v * k1[2].max(0.0) * irradiance)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schlick_and_the_model_match_hand_values() {
        assert_eq!(schlick(0.04, 1.0), 0.04);
        assert!((schlick(0.04, 0.5) - (0.04 + 0.96 / 32.0)).abs() < 1e-15);
        assert_eq!(schlick(0.2, 0.0), 1.0);
        // Light and view at the normal: h = n, denominator 1, F = r0.
        let m = DBrdf { c_d: [0.5, 0.25, 0.0], c_s: 0.3, r0: 0.1 };
        let n = [0.0, 0.0, 1.0];
        let r = m.eval(n, n, [2.0, 2.0, 2.0]);
        let pi = std::f64::consts::PI;
        assert!((r[0] - (0.5 / pi + 0.3 * 2.0 * 0.1)).abs() < 1e-12, "{r:?}");
        assert!((r[2] - 0.06).abs() < 1e-12);
        // Below the horizon nothing is reflected.
        assert_eq!(m.eval([0.0, 0.6, -0.8], n, [1.0; 3]), [0.0; 3]);
        // Reciprocity: ρ(k1, k2) = ρ(k2, k1) (k1·h = k2·h, symmetric denominator).
        let (a, b) = ([0.6, 0.0, 0.8], [0.0, -0.28, 0.96]);
        let (x, y) = (m.eval(a, b, [1.0; 3]), m.eval(b, a, [1.0; 3]));
        assert!((0..3).all(|c| (x[c] - y[c]).abs() < 1e-12));
    }
}
