//! Hot element-wise loops compiled for the widest vector unit the CPU has.
//!
//! jnd is built for baseline x86-64 (SSE2: 4 f32 lanes) so that one binary
//! runs on any x86-64 machine. [`wide`] runs a closure inside a function
//! compiled with AVX-512 (16 lanes) or AVX2 + FMA (8 lanes) enabled, picked
//! once at run time from what the CPU reports. The closure must be marked
//! `#[inline(always)]` (`wide(#[inline(always)] || …)`): only code inlined
//! into that function is compiled for its features, and LLVM does not
//! inline a large closure there on its own. Small functions it calls inline
//! as usual; one that is not inlined keeps the baseline code.
//!
//! Invariant: the result is the same bits on every path. Rust never fuses
//! `a * b + c` into an FMA nor reorders floating-point sums on its own, so
//! a wider loop computes exactly what the scalar one does.

/// Vector width [`wide`] runs at.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Width {
    /// Baseline (SSE2 on x86-64, or any other architecture).
    Base,
    Avx2,
    Avx512,
}

/// What this CPU offers (checked once; `JND_SIMD=base|avx2` caps it, for
/// comparing paths).
pub fn width() -> Width {
    static WIDTH: std::sync::OnceLock<Width> = std::sync::OnceLock::new();
    *WIDTH.get_or_init(|| {
        let cap = match std::env::var("JND_SIMD").as_deref() {
            Ok("base") => Width::Base,
            Ok("avx2") => Width::Avx2,
            _ => Width::Avx512,
        };
        detected().min_by_rank(cap)
    })
}

impl Width {
    fn rank(self) -> u8 {
        match self {
            Width::Base => 0,
            Width::Avx2 => 1,
            Width::Avx512 => 2,
        }
    }

    fn min_by_rank(self, other: Width) -> Width {
        if self.rank() <= other.rank() {
            self
        } else {
            other
        }
    }
}

#[cfg(target_arch = "x86_64")]
fn detected() -> Width {
    use std::arch::is_x86_feature_detected as has;
    if has!("avx512f") && has!("avx512bw") && has!("avx512dq") && has!("avx512vl") && has!("avx2") && has!("fma") {
        Width::Avx512
    } else if has!("avx2") && has!("fma") {
        Width::Avx2
    } else {
        Width::Base
    }
}

#[cfg(not(target_arch = "x86_64"))]
fn detected() -> Width {
    Width::Base
}

/// Run `f` compiled for [`width`].
#[inline(always)]
pub fn wide<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        match width() {
            // SAFETY: the CPU reported these features (`detected`).
            Width::Avx512 => return unsafe { avx512(f) },
            Width::Avx2 => return unsafe { avx2(f) },
            Width::Base => {}
        }
    }
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx2,avx,fma,sse4.2,popcnt")]
unsafe fn avx512<R>(f: impl FnOnce() -> R) -> R {
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,avx,fma,sse4.2,popcnt")]
unsafe fn avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}

/// `Σ f(x_i)` in f64 over 8 interleaved partial sums (lane `i % 8`, then
/// the lanes in order): the same value on every path and thread count, and
/// a loop that vectorizes, where one running sum is a chain of dependent
/// additions.
#[inline(always)]
pub fn lane_sum(values: &[f32], f: impl Fn(f32) -> f64) -> f64 {
    let mut lanes = [0f64; 8];
    let mut chunks = values.chunks_exact(8);
    for c in &mut chunks {
        for (l, &v) in lanes.iter_mut().zip(c) {
            *l += f(v);
        }
    }
    for (l, &v) in lanes.iter_mut().zip(chunks.remainder()) {
        *l += f(v);
    }
    lanes.iter().sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_width_gives_the_same_bits() {
        let xs: Vec<f32> = (0..10_001).map(|i| (i as f32 * 0.37).sin() * 1e3 + 0.5).collect();
        let body = || xs.iter().map(|&x| x * 1.0001 + 0.25 * x * x).collect::<Vec<f32>>();
        let scalar = body();
        assert_eq!(wide(body), scalar);
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                assert_eq!(unsafe { avx2(body) }, scalar);
            }
        }
        let s = lane_sum(&xs, |v| v as f64);
        let exact: f64 = xs.iter().map(|&v| v as f64).sum();
        assert!((s - exact).abs() <= 1e-9 * exact.abs());
        assert_eq!(wide(|| lane_sum(&xs, |v| v as f64)).to_bits(), s.to_bits());
    }
}
