//! Uniform 8-bit quantization (thesis ch. 4 §3): per eigenimage, each
//! channel's `[min, max]` maps to `[0, 255]`; per term, the weights of all
//! directions map the same way to one 8-bit luminance value each.
//!
//! Invariant: `|dequantize(quantize(v)) − v| ≤ (max − min) / 510` for every
//! `v` in range (round to nearest). A constant channel (max = min) stores 0
//! and dequantizes exactly.

/// A closed interval per channel.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Range {
    pub min: f32,
    pub max: f32,
}

impl Range {
    pub fn of(values: impl Iterator<Item = f32>) -> Range {
        let (min, max) = values.fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
        if min > max {
            Range { min: 0.0, max: 0.0 }
        } else {
            Range { min, max }
        }
    }

    #[inline(always)]
    pub fn quantize(&self, v: f32) -> u8 {
        let span = self.max - self.min;
        if span <= 0.0 {
            return 0;
        }
        // Nearest (ties to even) by adding and removing 1.5 · 2²³, the
        // integer read from the bits: `round` is a library call and a
        // saturating `as u8` a scalar one, either keeps loops scalar. NaN
        // becomes 0 (`max`).
        const SHIFT: f32 = 12_582_912.0;
        let x = ((v - self.min) / span * 255.0).max(0.0).min(255.0);
        ((x + SHIFT).to_bits() - SHIFT.to_bits()) as u8
    }

    /// The step of one code: `(max − min) / 255`.
    #[inline]
    pub fn step(&self) -> f32 {
        (self.max - self.min) / 255.0
    }

    #[inline]
    pub fn dequantize(&self, q: u8) -> f32 {
        self.min + q as f32 * self.step()
    }
}

/// Ranges of the three channels of interleaved RGB values.
pub fn rgb_ranges(rgb: &[f32]) -> [Range; 3] {
    // Per-lane extremes over runs of PERIOD samples (whole pixels, whole
    // vectors), then per channel: min and max are exact in any order.
    const PERIOD: usize = 48;
    let (lo, hi) = jnd_storage::wide_simd::wide(
        #[inline(always)]
        move || {
            let (mut lo, mut hi) = ([f32::INFINITY; PERIOD], [f32::NEG_INFINITY; PERIOD]);
            let mut runs = rgb.chunks_exact(PERIOD);
            for run in &mut runs {
                for j in 0..PERIOD {
                    lo[j] = lo[j].min(run[j]);
                    hi[j] = hi[j].max(run[j]);
                }
            }
            for (j, &v) in runs.remainder().iter().enumerate() {
                lo[j] = lo[j].min(v);
                hi[j] = hi[j].max(v);
            }
            (lo, hi)
        },
    );
    [0, 1, 2].map(|c| {
        let min = (c..PERIOD).step_by(3).map(|j| lo[j]).fold(f32::INFINITY, f32::min);
        let max = (c..PERIOD).step_by(3).map(|j| hi[j]).fold(f32::NEG_INFINITY, f32::max);
        if min > max {
            Range { min: 0.0, max: 0.0 }
        } else {
            Range { min, max }
        }
    })
}

/// Quantize an RGB image to RGBA8 padded to whole 4 × 4 blocks by repeating
/// the last column and row (BC1's input); alpha is 255. Returns the padded
/// pixels and the padded width and height.
pub fn quantize_rgb_padded(rgb: &[f32], width: usize, height: usize, ranges: &[Range; 3]) -> (Vec<u8>, usize, usize) {
    let (w4, h4) = (width.next_multiple_of(4), height.next_multiple_of(4));
    let mut out = vec![255u8; w4 * h4 * 4];
    if width == 0 || height == 0 {
        return (out, w4, h4);
    }
    for (y, row) in out.chunks_exact_mut(w4 * 4).enumerate() {
        let src = &rgb[y.min(height - 1) * width * 3..][..width * 3];
        let inside = &mut row[..width * 4];
        jnd_storage::wide_simd::wide(
            #[inline(always)]
            move || {
                for (o, p) in inside.chunks_exact_mut(4).zip(src.chunks_exact(3)) {
                    for c in 0..3 {
                        o[c] = ranges[c].quantize(p[c]);
                    }
                }
            },
        );
        // Columns beyond the image repeat its last one.
        let (inside, pad) = row.split_at_mut(width * 4);
        for o in pad.chunks_exact_mut(4) {
            o.copy_from_slice(&inside[(width - 1) * 4..width * 4]);
        }
    }
    (out, w4, h4)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_is_at_most_half_a_step() {
        let vals: Vec<f32> = (0..10_000).map(|i| ((i as f32) * 0.618).sin() * 7.3 - 2.0).collect();
        let r = Range::of(vals.iter().copied());
        for &v in &vals {
            let e = (r.dequantize(r.quantize(v)) - v).abs();
            assert!(e <= (r.max - r.min) / 510.0 * 1.0001, "{v}: error {e}");
        }
        assert_eq!(r.quantize(r.min), 0);
        assert_eq!(r.quantize(r.max), 255);
        let c = Range::of([3.5f32; 4].into_iter());
        assert_eq!(c.dequantize(c.quantize(3.5)), 3.5);
    }

    #[test]
    fn padding_repeats_edges() {
        let rgb: Vec<f32> = (0..5 * 3 * 3).map(|i| i as f32).collect();
        let r = rgb_ranges(&rgb);
        let (q, w4, h4) = quantize_rgb_padded(&rgb, 5, 3, &r);
        assert_eq!((w4, h4), (8, 4));
        let px = |x: usize, y: usize| &q[(y * 8 + x) * 4..(y * 8 + x) * 4 + 4];
        assert_eq!(px(7, 3), px(4, 2));
        assert_eq!(px(0, 3), px(0, 2));
        assert_eq!(px(0, 0)[3], 255);
    }
}
