//! The geometric-projection bound (thesis ch. 10 §1.1): a deviation `d`
//! seen from distance `D` subtends `α = 2·arctan(d/(2D))`, inducing a
//! frequency of `1/(2α)` cpd; the deviation is visible while that
//! frequency is — taken here (interpretation: "its contrast sensitivity is
//! not zero" needs a contrast to mean anything) as while a step of the
//! display's full W-K contrast `c_max` (peak white against black) is
//! visible at it, `c_max·C_a(1/(2α)) ≥ 1`, with `sin θ_r = 1` (the largest
//! projection, as the thesis uses for an upper bound).
//!
//! So `α_min = 1/(2·u_g)` degrees with `C_a(u_g) = 1/c_max`, and
//! `D = d / (2·tan(α_min/2))`: linear in `d`. At 1000 cd/m² that is
//! `α_min ≈ 0.0198°` (`D ≈ 2 900·d`), against the 1/30° of the
//! geometric-only files (`D ≈ 1 720·d`).

use super::color::display_contrast;
use super::csf::Csf;

/// Distance per unit of deviation: `D = factor · d`.
pub fn distance_per_deviation(peak_luminance: f64) -> f64 {
    let c_max = display_contrast(peak_luminance);
    let csf = Csf::achromatic();
    let u = csf.largest_frequency_at((1.0 / c_max) as f32).map_or(csf.peak_frequency as f64, |u| u as f64);
    let alpha = (1.0 / (2.0 * u)).to_radians();
    1.0 / (2.0 * (alpha / 2.0).tan())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn by_hand_at_1000_nits() {
        let k = distance_per_deviation(1000.0);
        // C_a(u) = 1/538 ⇒ u ≈ 25.3 cpd ⇒ α ≈ 0.0198° ⇒ D/d = 1/(2 tan(α/2)) ≈ 2 900.
        let u = 1.0 / (2.0 * (1.0 / k).atan().to_degrees());
        assert!((Csf::achromatic().value(u as f32) * 538.0 - 1.0).abs() < 0.01, "{u}");
        assert!((k - 2900.0).abs() < 60.0, "{k}");
        // Brighter displays show finer steps.
        assert!(distance_per_deviation(4000.0) > k);
    }
}
