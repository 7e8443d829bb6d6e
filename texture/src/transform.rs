//! The invertible mapping of radiance into a domain where least squares is
//! perceptually meaningful (thesis ch. 4 §2): `m̃ = ln(δ + m)`, inverse
//! `m = e^m̃ − δ`. `Linear` (identity) exists for comparison, as the
//! "traditional approach" of the thesis's figure 4.1.
//!
//! Units: radiance in the input's linear units; δ in the same units
//! (default [`DEFAULT_DELTA`]). The inverse clamps to 0, so reconstruction
//! never returns negative radiance.

/// δ of `ln(δ + m)`: small against the darkest radiance worth keeping, large
/// enough that black pixels (m = 0) do not dominate the log range.
pub const DEFAULT_DELTA: f32 = 1e-4;


#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Transform {
    Log { delta: f32 },
    Linear,
}

impl Transform {
    #[inline(always)]
    pub fn forward(self, m: f32) -> f32 {
        match self {
            Transform::Log { delta } => fast_ln(delta + m),
            Transform::Linear => m,
        }
    }

    #[inline(always)]
    pub fn inverse(self, v: f32) -> f32 {
        match self {
            Transform::Log { delta } => (fast_exp(v) - delta).max(0.0),
            Transform::Linear => v.max(0.0),
        }
    }

    /// [`Transform::forward`] of every value of `src` into `out` (inlined:
    /// called inside `jnd_storage::wide_simd::wide`, it runs at that width).
    #[inline(always)]
    pub(crate) fn forward_slice(self, src: &[f32], out: &mut [f32]) {
        match self {
            Transform::Log { delta } => out.iter_mut().zip(src).for_each(|(o, &m)| *o = fast_ln(delta + m)),
            Transform::Linear => out.copy_from_slice(src),
        }
    }

    /// [`Transform::inverse`] of every value of `src` into `out` (inlined,
    /// as [`Transform::forward_slice`]).
    #[inline(always)]
    pub(crate) fn inverse_slice(self, src: &[f32], out: &mut [f32]) {
        match self {
            Transform::Log { delta } => out.iter_mut().zip(src).for_each(|(o, &v)| *o = (fast_exp(v) - delta).max(0.0)),
            Transform::Linear => out.iter_mut().zip(src).for_each(|(o, &v)| *o = v.max(0.0)),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Transform::Log { .. } => "log",
            Transform::Linear => "linear",
        }
    }

    /// δ, or 0 for the linear transform.
    pub fn delta(self) -> f32 {
        match self {
            Transform::Log { delta } => delta,
            Transform::Linear => 0.0,
        }
    }
}

/// Natural logarithm of a positive, finite f32 (zero and subnormals give
/// large negative values, never NaN): `x = 2^e · m` with m in [√½, √2),
/// `ln m = 2 atanh(s)`, `s = (m − 1)/(m + 1)`, odd series to s⁹.
/// Branch-free, so slices of it vectorize; absolute error ≤ 1.5e−6 plus one
/// rounding of the result on normal numbers (test below), against ≈ 6e−8 for libm's `logf`, and about three
/// times faster on the decode path, where it runs on every sample.
#[inline(always)]
pub fn fast_ln(x: f32) -> f32 {
    let bits = x.to_bits() as i32;
    let mut e = ((bits >> 23) & 0xff) - 127;
    let mut mant = (bits & 0x007f_ffff) | 0x3f80_0000;
    let above = (mant > 0x3fb5_04f3) as i32; // m > √2: use m/2, e + 1
    mant -= above << 23;
    e += above;
    let m = f32::from_bits(mant as u32);
    let s = (m - 1.0) / (m + 1.0);
    let s2 = s * s;
    let series = s * (2.0 + s2 * (0.666_666_7 + s2 * (0.4 + s2 * (0.285_714_3 + s2 * 0.222_222_22))));
    // ln 2 split in two so e · ln 2 keeps f32 precision for large |e|.
    let e = e as f32;
    e * 0.693_359_4 + (e * -2.121_944_4e-4 + series)
}

/// `e^x` for f32, branch-free so slices of it vectorize: `x = n·ln 2 + r`
/// with |r| ≤ ln 2 / 2 (ln 2 split in two), `e^r` by its Taylor series to
/// r⁷ (truncation below 6e−9), `2^n` put into the exponent bits. Inputs
/// are clamped to [−87.3, 88.7], so the result is finite and at least the
/// smallest normal f32. Relative error ≤ 4 f32 roundings (test below).
#[inline(always)]
pub fn fast_exp(x: f32) -> f32 {
    let x = x.clamp(-87.3, 88.7);
    // Round to nearest by adding and removing 1.5 · 2²³ (no `roundf` call,
    // which baseline x86-64 has no vector instruction for).
    const SHIFT: f32 = 12_582_912.0;
    let shifted = x * std::f32::consts::LOG2_E + SHIFT;
    let n = shifted - SHIFT;
    let r = (x - n * 0.693_359_4) - n * -2.121_944_4e-4;
    let p = 1.0 + r * (1.0 + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))))));
    // n as an integer straight from the bits (the spacing of f32 near SHIFT
    // is 1): `n as i32`, a saturating conversion, keeps the loop scalar.
    let ni = shifted.to_bits() as i32 - SHIFT.to_bits() as i32;
    // n ∈ [−126, 128]: 2^n as two halves, so n = 128 does not overflow the exponent field.
    let half = ni >> 1;
    let a = f32::from_bits(((half + 127) << 23) as u32);
    let b = f32::from_bits(((ni - half + 127) << 23) as u32);
    p * a * b
}

#[cfg(test)]
mod tests {
    #[test]
    fn fast_exp_is_accurate_over_the_f32_range() {
        let mut worst = 0f64;
        let mut x = -87.0f32;
        while x < 88.5 {
            let exact = (x as f64).exp();
            worst = worst.max(((super::fast_exp(x) as f64 - exact) / exact).abs());
            x += 0.000_731;
        }
        assert!(worst <= 4.0 * f32::EPSILON as f64, "worst relative error {worst:e}");
        assert!(super::fast_exp(-1000.0) > 0.0 && super::fast_exp(1000.0).is_finite());
        assert_eq!(super::fast_exp(0.0), 1.0);
    }

    #[test]
    fn fast_ln_is_accurate_over_the_normal_range() {
        let mut worst = 0f64;
        let mut x = f32::MIN_POSITIVE;
        while x < 1e30 {
            for k in 0..64 {
                let v = x * (1.0 + k as f32 / 64.0);
                // Within 1.5e−6 plus one f32 rounding of the result.
                let exact = (v as f64).ln();
                worst = worst.max((super::fast_ln(v) as f64 - exact).abs() - exact.abs() * f32::EPSILON as f64);
            }
            x *= 1.9;
        }
        assert!(worst <= 1.5e-6, "worst absolute error beyond rounding {worst:e}");
        assert!(super::fast_ln(0.0).is_finite());
    }

    use super::*;

    #[test]
    fn inverse_undoes_forward() {
        let t = Transform::Log { delta: DEFAULT_DELTA };
        for m in [0.0f32, 1e-5, 0.3, 1.0, 250.0, 1e4] {
            let back = t.inverse(t.forward(m));
            assert!((back - m).abs() <= 1e-5 * m.max(1e-2), "{m} → {back}");
        }
        assert_eq!(t.inverse(-30.0), 0.0);
        assert_eq!(Transform::Linear.inverse(-1.0), 0.0);
    }
}
