//! The error measure of thesis ch. 4 §6: RMS of 8-bit display values after
//! a global tone mapping, "adaptive exposure followed by gamma 2.2".
//!
//! Adaptive exposure (Reinhard et al. 2002's key): `s = 0.18 / L̄`, with
//! `L̄ = exp(mean(ln(ε + L)))` the log-average luminance of the *reference*
//! image (`L = 0.2126 R + 0.7152 G + 0.0722 B`, ε = 1e−6). Display value:
//! `255 · clamp(s·v, 0, 1)^(1/2.2)` per channel. The same exposure is
//! applied to the reference and to the reconstruction, so the RMS compares
//! what one display shows of both. Units: 8-bit display levels.

use jnd_storage::wide_simd::{lane_sum, wide};

pub const KEY: f64 = 0.18;
const EPS: f64 = 1e-6;

/// The exposure `s` of an RGB image.
pub fn exposure(rgb: &[f32]) -> f32 {
    let n = rgb.len() / 3;
    if n == 0 {
        return 1.0;
    }
    use rayon::prelude::*;
    // Fixed chunks summed in order: the same result for any thread count;
    // logs formed 256 at a time in f32 (`fast_ln`, so the loop vectorizes).
    let partial: Vec<f64> = rgb
        .par_chunks(3 << 14)
        .map(|c| {
            wide(#[inline(always)] move || {
                let mut l = [0f32; 256];
                let mut sum = 0f64;
                for px in c.chunks(3 * 256) {
                    let l = &mut l[..px.len() / 3];
                    for (l, p) in l.iter_mut().zip(px.chunks_exact(3)) {
                        *l = crate::transform::fast_ln(EPS as f32 + 0.2126 * p[0] + 0.7152 * p[1] + 0.0722 * p[2]);
                    }
                    sum += lane_sum(l, |v| v as f64);
                }
                sum
            })
        })
        .collect();
    let mean_log = partial.iter().sum::<f64>() / n as f64;
    (KEY / mean_log.exp()) as f32
}

#[inline(always)]
pub fn display(v: f32, exposure: f32) -> f32 {
    let x = (v * exposure).clamp(0.0, 1.0);
    // x^(1/2.2) as exp(ln x / 2.2), both branch-free: within 1e−3 levels.
    if x > 0.0 {
        255.0 * crate::transform::fast_exp(crate::transform::fast_ln(x) * (1.0 / 2.2))
    } else {
        0.0
    }
}

/// Sum of squared display differences and the sample count, so callers can
/// pool several images. Fixed chunks summed in order (the same result for
/// any thread count); the display values are formed 256 at a time inside
/// [`wide`], since an in-order f64 sum over a per-value closure keeps the
/// whole loop scalar.
pub fn squared_error(reference: &[f32], test: &[f32], exposure: f32) -> (f64, usize) {
    use rayon::prelude::*;
    assert_eq!(reference.len(), test.len());
    let partial: Vec<f64> = reference
        .par_chunks(1 << 14)
        .zip(test.par_chunks(1 << 14))
        .map(|(a, b)| {
            wide(
                #[inline(always)]
                move || {
                    let (mut x, mut y) = ([0f32; 256], [0f32; 256]);
                    let mut sum = 0f64;
                    for (a, b) in a.chunks(256).zip(b.chunks(256)) {
                        let (x, y) = (&mut x[..a.len()], &mut y[..a.len()]);
                        display_slice(a, exposure, x);
                        display_slice(b, exposure, y);
                        for (x, y) in x.iter_mut().zip(y.iter()) {
                            *x -= y;
                        }
                        sum += lane_sum(x, |v| (v as f64) * (v as f64));
                    }
                    sum
                },
            )
        })
        .collect();
    (partial.iter().sum(), reference.len())
}

/// [`display`] of every value of `src` into `out` (inlined: called inside
/// `jnd_storage::wide_simd::wide`, it runs at that width).
#[inline(always)]
pub(crate) fn display_slice(src: &[f32], exposure: f32, out: &mut [f32]) {
    for (o, &v) in out.iter_mut().zip(src) {
        *o = display(v, exposure);
    }
}

/// Tone-mapped RMS of one image against its reference.
pub fn rms(reference: &[f32], test: &[f32]) -> f64 {
    let (se, n) = squared_error(reference, test, exposure(reference));
    (se / n.max(1) as f64).sqrt()
}

/// RGB8 display image (for previews).
pub fn to_srgb8(rgb: &[f32], exposure: f32) -> Vec<u8> {
    rgb.iter().map(|&v| display(v, exposure).round() as u8).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn display_matches_the_gamma_curve() {
        for i in 0..=10_000 {
            let x = i as f32 / 10_000.0;
            assert!((display(x, 1.0) - 255.0 * x.powf(1.0 / 2.2)).abs() < 1e-3, "{x}");
        }
        assert_eq!(display(2.0, 1.0), 255.0);
        assert_eq!(display(-1.0, 1.0), 0.0);
    }

    #[test]
    fn exposure_maps_log_average_to_key() {
        let img = vec![2.0f32; 30];
        let s = exposure(&img);
        assert!((s as f64 * 2.0 - KEY).abs() < 1e-5);
        assert_eq!(rms(&img, &img), 0.0);
        let brighter: Vec<f32> = img.iter().map(|v| v * 1.1).collect();
        assert!(rms(&img, &brighter) > 1.0);
    }
}
