//! Colour pipeline of the perceptual model (thesis ch. 10 §2.1): display
//! sRGB → linear Rec. 709 RGB → CIE XYZ → LMS cone space (Hunt) →
//! JND-scaled response `l = k_l·ln(y + k_y)` → opponent channels W-K, R-G,
//! B-Y (Poirson & Wandell 1996).
//!
//! Units: linear RGB is relative to the display's peak (1 = peak white);
//! `y` (each of L, M, S) is in cd/m² once multiplied by the peak luminance;
//! responses are in JND (1 unit ≈ a 1 % change, the natural log's
//! derivative times `k_l = 100`).

/// `k_l` of the JND scaling (thesis §2.1).
pub const K_L: f64 = 100.0;
/// `k_y` of the JND scaling, cd/m² (thesis §2.1).
pub const K_Y: f64 = 1.02;

/// Linear Rec. 709 / sRGB primaries (D65) to XYZ, Y = luminance relative
/// to peak white.
pub const RGB_TO_XYZ: [[f64; 3]; 3] = [[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]];
/// XYZ to LMS, Hunt (thesis §2.1).
pub const XYZ_TO_LMS: [[f64; 3]; 3] = [[0.7328, 0.4296, -0.1624], [-0.7036, 1.6975, 0.0061], [0.0030, 0.0136, 0.9834]];
/// JND-scaled L'M'S' to opponent W-K, R-G, B-Y, Poirson & Wandell (thesis §2.1).
pub const LMS_TO_OPPONENT: [[f64; 3]; 3] = [[0.990, -0.106, -0.094], [-0.669, 0.742, -0.027], [-0.212, -0.354, 0.911]];

pub fn mul(m: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|r| m[r][0] * v[0] + m[r][1] * v[1] + m[r][2] * v[2])
}

/// The sRGB transfer function inverted: encoded 0…1 → linear 0…1.
pub fn srgb_to_linear(c: f64) -> f64 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// The JND-scaled response of a cone signal `y` in cd/m².
pub fn jnd_response(y: f64) -> f64 {
    K_L * (y.max(0.0) + K_Y).ln()
}

/// Opponent response (JND) of linear RGB radiance relative to the peak,
/// on a display of `peak_luminance` cd/m².
pub fn opponent(rgb: [f64; 3], peak_luminance: f64) -> [f64; 3] {
    let lms = mul(&XYZ_TO_LMS, mul(&RGB_TO_XYZ, rgb));
    mul(&LMS_TO_OPPONENT, lms.map(|y| jnd_response(y * peak_luminance)))
}

/// The largest W-K contrast a display shows: peak white against black, JND.
pub fn display_contrast(peak_luminance: f64) -> f64 {
    (opponent([1.0; 3], peak_luminance)[0] - opponent([0.0; 3], peak_luminance)[0]).abs()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srgb_decoding_matches_the_standard() {
        assert_eq!(srgb_to_linear(0.0), 0.0);
        assert!((srgb_to_linear(1.0) - 1.0).abs() < 1e-12);
        // 0.5 encoded is 0.21404 linear (IEC 61966-2-1).
        assert!((srgb_to_linear(0.5) - 0.214041).abs() < 1e-6);
        assert!((srgb_to_linear(0.04) - 0.04 / 12.92).abs() < 1e-12);
    }

    #[test]
    fn jnd_scaling_is_one_unit_per_percent() {
        // k_l ln(y + k_y): a 1 % step at 100 cd/m² is ≈ 0.99 JND.
        let d = jnd_response(101.0) - jnd_response(100.0);
        assert!((d - 100.0 * (102.02f64 / 101.02).ln()).abs() < 1e-9 && (d - 0.985).abs() < 0.01, "{d}");
        assert!((jnd_response(0.0) - 100.0 * 1.02f64.ln()).abs() < 1e-12);
    }

    #[test]
    fn white_by_hand() {
        // Peak white at 1000 cd/m²: XYZ = (950.5, 1000, 1089.0) cd/m².
        let xyz = mul(&RGB_TO_XYZ, [1.0; 3]).map(|v| v * 1000.0);
        assert!((xyz[0] - 950.5).abs() < 1e-9 && (xyz[1] - 1000.0).abs() < 1e-9 && (xyz[2] - 1089.0).abs() < 1e-9);
        // L = 0.7328·950.5 + 0.4296·1000 − 0.1624·1089 = 949.27 cd/m².
        let lms = mul(&XYZ_TO_LMS, xyz);
        assert!((lms[0] - (0.7328 * 950.5 + 0.4296 * 1000.0 - 0.1624 * 1089.0)).abs() < 1e-9);
        let resp = lms.map(jnd_response);
        let o = opponent([1.0; 3], 1000.0);
        assert!((o[0] - (0.990 * resp[0] - 0.106 * resp[1] - 0.094 * resp[2])).abs() < 1e-9);
        assert!((o[2] - (-0.212 * resp[0] - 0.354 * resp[1] + 0.911 * resp[2])).abs() < 1e-9);
        // W-K of white against black: 0.990·683.7 − 0.106·692.3 − 0.094·697.2 ≈ 538 JND
        // (L, M, S of white 949, 1035, 1087 cd/m²).
        let c = display_contrast(1000.0);
        assert!((c - 538.0).abs() < 1.0, "{c}");
    }
}
