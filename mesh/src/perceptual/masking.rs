//! Visual masking (thesis ch. 10 §2.4): Daly's (1993) threshold elevation
//! `T_e = (1 + (k1·(k2·m)^s)^b)^(1/b)` raised by the masker, with the masker
//! amplitude `a_m = max(a_q(f), min(a1, a2))` (global masking from renders,
//! local from the two signals).
//!
//! Units and interpretation: `k2·m` is the masker's contrast in threshold
//! units (k2 = 392.498 is Daly's contrast-to-threshold scale); in jnd's
//! units that is the JND amplitude times the sensitivity, `a_m·C(f)`. With
//! the learning slope `s = 1` (Daly's range is 0.65…1) and `b = 4`, the
//! condition `δ·C ≥ T_e(a_m·C)` has a closed form in `C`:
//! `C ≥ C* = (δ⁴ − (k1·a_m)⁴)^(−1/4)`, and no `C` makes the difference
//! visible when `δ ≤ k1·a_m` (fully masked).

/// Daly's `k1`.
pub const K1: f32 = 0.0153;
/// Daly's `b`.
pub const B: f32 = 4.0;

/// Threshold elevation for a masker of `thresholds = a_m·C(f)` threshold units (s = 1).
pub fn threshold_elevation(thresholds: f32) -> f32 {
    (1.0 + (K1 * thresholds).powf(B)).powf(1.0 / B)
}

/// The least sensitivity at which a difference of `delta` JND shows through
/// a masker of `masker` JND: `C*`, or `None` when it never shows. (Two
/// square roots, not `powf(-0.25)`: the perceptual bunny took 6.25 s mean
/// against 6.50 s over three alternating runs.)
pub fn sensitivity_needed(delta: f32, masker: f32) -> Option<f32> {
    let d4 = delta * delta * delta * delta;
    let m = K1 * masker;
    let rest = d4 - m * m * m * m;
    (delta > 0.0 && rest > 0.0).then(|| 1.0 / rest.sqrt().sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unmasked_threshold_is_one() {
        assert_eq!(threshold_elevation(0.0), 1.0);
        assert!((sensitivity_needed(4.0, 0.0).unwrap() - 0.25).abs() < 1e-6);
        assert!(sensitivity_needed(0.0, 0.0).is_none());
    }

    #[test]
    fn strong_maskers_raise_the_threshold_linearly() {
        // k1·x ≫ 1: T_e ≈ k1·x (the slope s = 1); at k1·x = 1: 2^(1/4).
        assert!((threshold_elevation(1.0 / K1) - 2f32.powf(0.25)).abs() < 1e-5);
        let x = 1000.0 / K1;
        assert!((threshold_elevation(x) / 1000.0 - 1.0).abs() < 1e-4);
    }

    #[test]
    fn closed_form_solves_the_masked_condition() {
        for &(delta, masker) in &[(5.0f32, 100.0f32), (30.0, 1000.0), (2.0, 50.0)] {
            let c = sensitivity_needed(delta, masker).unwrap();
            let lhs = delta * c;
            let rhs = threshold_elevation(masker * c);
            assert!((lhs - rhs).abs() / rhs < 1e-4, "{delta} {masker}: {lhs} vs {rhs}");
            // More masking needs more sensitivity.
            assert!(sensitivity_needed(delta, masker * 1.5).is_none_or(|c2| c2 > c));
        }
        // Fully masked: δ ≤ k1·a_m.
        assert!(sensitivity_needed(1.0, 1.01 / K1).is_none());
    }
}
