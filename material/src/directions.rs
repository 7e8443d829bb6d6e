//! The hemispherical sampling of a BTF: the Bonn layout's 81 directions
//! (θ = 0°, 15°, …, 75° with 1, 6, 12, 18, 20, 24 azimuths φ = 360°·i/n),
//! and conversions between (θ, φ) in degrees and unit vectors (z up).

/// Polar angles (degrees) and azimuth counts of the Bonn sampling.
pub const BONN_RINGS: [(f64, usize); 6] = [(0.0, 1), (15.0, 6), (30.0, 12), (45.0, 18), (60.0, 20), (75.0, 24)];

/// The 81 directions of the Bonn layout as (θ, φ) in degrees.
pub fn bonn_angles() -> Vec<(f64, f64)> {
    BONN_RINGS.iter().flat_map(|&(t, n)| (0..n).map(move |i| (t, 360.0 * i as f64 / n as f64))).collect()
}

/// Unit vector of (θ, φ) in degrees.
pub fn direction(theta_deg: f64, phi_deg: f64) -> [f64; 3] {
    let (t, p) = (theta_deg.to_radians(), phi_deg.to_radians());
    [t.sin() * p.cos(), t.sin() * p.sin(), t.cos()]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bonn_layout_has_81_distinct_unit_directions() {
        let a = bonn_angles();
        assert_eq!(a.len(), 81);
        let d: Vec<[f64; 3]> = a.iter().map(|&(t, p)| direction(t, p)).collect();
        for (i, x) in d.iter().enumerate() {
            assert!(((x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt() - 1.0).abs() < 1e-12);
            for y in &d[..i] {
                assert!((0..3).map(|k| (x[k] - y[k]).powi(2)).sum::<f64>() > 1e-4);
            }
        }
    }
}
