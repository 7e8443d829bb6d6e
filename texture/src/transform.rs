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
    #[inline]
    pub fn forward(self, m: f32) -> f32 {
        match self {
            Transform::Log { delta } => (delta + m).ln(),
            Transform::Linear => m,
        }
    }

    #[inline]
    pub fn inverse(self, v: f32) -> f32 {
        match self {
            Transform::Log { delta } => (v.exp() - delta).max(0.0),
            Transform::Linear => v.max(0.0),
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

#[cfg(test)]
mod tests {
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
