//! Contrast sensitivity (thesis ch. 10 §2.3, table 10.1): the largest
//! sensitivity over temporal frequencies of Burbeck & Kelly's
//! spatio-temporal functions, fitted by sums of Gaussians
//! `C(f) = Σ w_i·exp(−f²/σ_i²)` — three for the achromatic channel (W-K),
//! two for the chromatic ones (R-G, B-Y).
//!
//! Units: `f` in cycles per degree of visual angle; `C` multiplies a JND
//! amplitude: a difference `δ` (JND) at frequency `f` is visible when
//! `δ·C(f) ≥ t_d` (the detection threshold, 1 without masking).
//!
//! [`Csf::largest_frequency_at`] inverts `C` on its falling side by Newton
//! iteration on `ln C` with a fixed number of steps, in f32, the same steps
//! the GPU kernel takes (`shaders/visual_distance.wgsl`).

/// Table 10.1, achromatic: (w_i, σ_i cpd).
pub const ACHROMATIC: [(f64, f64); 3] = [(1.98488, 9.45161), (1.06781, 7.07609), (-1.18094, 3.14760)];
/// Table 10.1, chromatic: (w_i, σ_i cpd).
pub const CHROMATIC: [(f64, f64); 2] = [(0.27519, 7.00112), (0.24116, 3.78524)];

/// Most Newton steps of the inversion (CPU and GPU alike); it stops
/// earlier once a step moves the frequency by at most `CONVERGED` of it.
/// The CPU starts from its table, the GPU from the bracket's end; both
/// converge to the same root.
pub const NEWTON_STEPS: usize = 16;
pub const CONVERGED: f32 = 1e-6;
/// Rounding margin of [`Csf::table_bound`].
pub const TABLE_MARGIN: f32 = 1.0001;

/// Entries of the inverse table ([`Csf::table_frequency`]).
const TABLE: usize = 512;
/// The table covers sensitivities from `e^TABLE_LN_MIN` up to the peak.
const TABLE_LN_MIN: f32 = -18.0;

/// A sum of Gaussians with its peak, padded to three terms (a zero weight
/// for the chromatic one) so CPU and GPU share one shape, and a table of
/// its inverse on the falling side (the CPU's starting guess).
#[derive(Debug, Clone, PartialEq)]
pub struct Csf {
    pub weights: [f32; 3],
    pub sigmas: [f32; 3],
    /// Frequency of the largest sensitivity, cpd.
    pub peak_frequency: f32,
    pub peak: f32,
    /// `Σ max(w_i, 0)` and the largest σ: `C(f) ≤ bound_weight·exp(−f²/bound_sigma²)`.
    pub bound_weight: f32,
    pub bound_sigma: f32,
    /// Falling-side frequency at `ln c = TABLE_LN_MIN + i·table_step`.
    table: Vec<f32>,
    table_step: f32,
}

impl Csf {
    pub fn new(terms: &[(f64, f64)]) -> Csf {
        let mut weights = [0f32; 3];
        let mut sigmas = [1f32; 3];
        for (i, &(w, s)) in terms.iter().enumerate() {
            weights[i] = w as f32;
            sigmas[i] = s as f32;
        }
        let value = |f: f64| terms.iter().map(|&(w, s)| w * (-(f * f) / (s * s)).exp()).sum::<f64>();
        // The peak: a fine scan, then golden-section refinement.
        let (mut best, mut at) = (value(0.0), 0.0);
        for i in 1..=600 {
            let f = i as f64 * 0.05;
            if value(f) > best {
                best = value(f);
                at = f;
            }
        }
        let (mut lo, mut hi) = ((at - 0.05f64).max(0.0), at + 0.05);
        let g = 0.618_033_988_75;
        for _ in 0..60 {
            let (a, b) = (hi - g * (hi - lo), lo + g * (hi - lo));
            if value(a) < value(b) {
                lo = a;
            } else {
                hi = b;
            }
        }
        let at = if at == 0.0 && value(lo) <= value(0.0) { 0.0 } else { (lo + hi) / 2.0 };
        let peak = value(at);
        // The inverse by bisection in f64 on a grid of ln c up to just below the peak.
        let table_step = ((peak * (1.0 - 1e-6)).ln() as f32 - TABLE_LN_MIN) / (TABLE - 1) as f32;
        let table = (0..TABLE)
            .map(|i| {
                let c = ((TABLE_LN_MIN + i as f32 * table_step) as f64).exp().min(peak * (1.0 - 1e-6));
                let (mut lo, mut hi) = (at, 1000.0);
                for _ in 0..80 {
                    let mid = 0.5 * (lo + hi);
                    if value(mid) > c {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                (0.5 * (lo + hi)) as f32
            })
            .collect();
        Csf {
            weights,
            sigmas,
            peak_frequency: at as f32,
            peak: value(at) as f32,
            bound_weight: terms.iter().map(|t| t.0.max(0.0)).sum::<f64>() as f32,
            bound_sigma: terms.iter().map(|t| t.1).fold(0.0, f64::max) as f32,
            table,
            table_step,
        }
    }

    pub fn achromatic() -> &'static Csf {
        static A: std::sync::OnceLock<Csf> = std::sync::OnceLock::new();
        A.get_or_init(|| Csf::new(&ACHROMATIC))
    }

    pub fn chromatic() -> &'static Csf {
        static C: std::sync::OnceLock<Csf> = std::sync::OnceLock::new();
        C.get_or_init(|| Csf::new(&CHROMATIC))
    }

    /// An upper bound of the falling-side frequency where `C = c`: the
    /// table entry at or below `c` (the inverse falls as `c` grows); below
    /// the table, the single-Gaussian bound.
    pub fn table_bound(&self, c: f32) -> f32 {
        let x = (c.ln() - TABLE_LN_MIN) / self.table_step;
        if !(x >= 0.0) {
            return self.frequency_bound(c);
        }
        self.table[(x as usize).min(TABLE - 1)] * TABLE_MARGIN
    }

    /// The falling-side frequency where `C = c` from the table (linear in
    /// ln c; below the table, the single-Gaussian bound): within a small
    /// fraction of a percent, the CPU's start for Newton and a tight bound
    /// for pruning (times [`TABLE_MARGIN`]).
    pub fn table_frequency(&self, c: f32) -> f32 {
        let x = (c.ln() - TABLE_LN_MIN) / self.table_step;
        if !(x >= 0.0) {
            return self.frequency_bound(c);
        }
        let i = (x as usize).min(TABLE - 2);
        let t = (x - i as f32).min(1.0);
        self.table[i] + t * (self.table[i + 1] - self.table[i])
    }

    /// `C(f)`, f in cpd.
    pub fn value(&self, f: f32) -> f32 {
        (0..3).map(|i| self.weights[i] * (-(f * f) / (self.sigmas[i] * self.sigmas[i])).exp()).sum()
    }

    /// `C(f)` and `dC/df` sharing their exponentials.
    pub fn value_and_derivative(&self, f: f32) -> (f32, f32) {
        let (mut v, mut d) = (0f32, 0f32);
        for i in 0..3 {
            let s2 = self.sigmas[i] * self.sigmas[i];
            let e = self.weights[i] * (-(f * f) / s2).exp();
            v += e;
            d += e * (-2.0 * f / s2);
        }
        (v, d)
    }

    /// The largest frequency where `C(f) = c` (`0 < c < peak`), on the
    /// falling side; `None` when `c ≥ peak` (never reached). Safeguarded
    /// Newton on `g(f) = ln C(f) − ln c` inside the bracket
    /// [peak, single-Gaussian bound], bisecting when a step leaves it.
    pub fn largest_frequency_at(&self, c: f32) -> Option<f32> {
        if !(c < self.peak) || c <= 0.0 {
            return None;
        }
        let (mut lo, mut hi) = (self.peak_frequency, self.frequency_bound(c).max(self.peak_frequency));
        let target = c.ln();
        // The table's value is within the bracket and close: one or two steps.
        let mut f = self.table_frequency(c).clamp(lo, hi);
        for _ in 0..NEWTON_STEPS {
            let (v, d) = self.value_and_derivative(f);
            let g = v.max(1e-30).ln() - target;
            if g > 0.0 {
                lo = f;
            } else {
                hi = f;
            }
            let next = f - g * v / d;
            let next = if next > lo && next < hi { next } else { 0.5 * (lo + hi) };
            let done = (next - f).abs() <= CONVERGED * f;
            f = next;
            if done {
                break;
            }
        }
        Some(f)
    }

    /// An upper bound of [`Csf::largest_frequency_at`] without iterating.
    pub fn frequency_bound(&self, c: f32) -> f32 {
        self.bound_sigma * (self.bound_weight / c).ln().max(0.0).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reproduces_table_10_1_by_hand() {
        let a = Csf::achromatic();
        // f = 0: 1.98488 + 1.06781 − 1.18094.
        assert!((a.value(0.0) - 1.87175).abs() < 1e-5);
        // f = 3 cpd: 1.98488·e^(−9/89.333) + 1.06781·e^(−9/50.071) − 1.18094·e^(−9/9.9074)
        let by_hand = 1.98488 * (-9.0f64 / (9.45161 * 9.45161)).exp() + 1.06781 * (-9.0f64 / (7.07609 * 7.07609)).exp() - 1.18094 * (-9.0f64 / (3.14760 * 3.14760)).exp();
        assert!((a.value(3.0) as f64 - by_hand).abs() < 1e-5 && (by_hand - 2.2105).abs() < 1e-3, "{by_hand}");
        // The band-pass peak of figure 10.5: ≈ 2.22 at ≈ 3.5 cpd, then a fall to ~0 by 30 cpd.
        assert!((a.peak_frequency - 3.5).abs() < 0.3 && (a.peak - 2.224).abs() < 0.005, "{a:?}");
        assert!(a.value(30.0) < 2e-4 && a.value(30.0) > 0.0);
        let c = Csf::chromatic();
        // Chromatic: low-pass, largest at 0 with 0.27519 + 0.24116.
        assert_eq!(c.peak_frequency, 0.0);
        assert!((c.peak - 0.51635).abs() < 1e-5);
        assert!(c.value(5.0) < c.value(1.0));
    }

    #[test]
    fn inversion_finds_the_falling_side() {
        for csf in [Csf::achromatic(), Csf::chromatic()] {
            for i in 0..400 {
                let c = (-17.9 + i as f32 * 0.045).exp();
                if let Some(f) = csf.largest_frequency_at(c) {
                    assert!(csf.table_bound(c) >= f, "table bound at {c}: {} vs {f}", csf.table_bound(c));
                    if c < 0.9 * csf.peak {
                        assert!((csf.table_frequency(c) - f).abs() < 0.02 * f + 0.05, "table start at {c}: {} vs {f}", csf.table_frequency(c));
                    }
                }
            }
            for &c in &[1e-5f32, 1e-3, 0.05, 0.3, 0.5] {
                if c >= csf.peak {
                    assert!(csf.largest_frequency_at(c).is_none());
                    continue;
                }
                let f = csf.largest_frequency_at(c).unwrap();
                assert!(f >= csf.peak_frequency && f <= csf.frequency_bound(c) + 1e-3);
                // Against bisection in f64 on the falling side.
                let value = |f: f64| (0..3).map(|i| csf.weights[i] as f64 * (-(f * f) / (csf.sigmas[i] as f64).powi(2)).exp()).sum::<f64>();
                let (mut lo, mut hi) = (csf.peak_frequency as f64, 200.0);
                for _ in 0..200 {
                    let mid = 0.5 * (lo + hi);
                    if value(mid) > c as f64 { lo = mid } else { hi = mid }
                }
                assert!((f as f64 - lo).abs() < 3e-4 * lo.max(1.0), "{f} vs {lo} for {c}");
            }
            assert!(csf.largest_frequency_at(csf.peak * 1.01).is_none());
        }
    }
}
