//! Clearing the upper halves of the vector registers after faer's kernels.
//!
//! faer's matrix products run AVX/AVX-512 code and can leave the upper
//! register state dirty; jnd's own loops are compiled for baseline x86-64
//! (SSE), and on Intel cores every SSE instruction then pays a merge
//! penalty. Measured on this project's 2-core Xeon: reconstructing one
//! 1 MP image from 16 terms takes 0.06 s before a faer product and 0.25 s
//! after it, on the same thread. `vzeroupper` on every thread that ran faer
//! restores the speed. A no-op where AVX does not exist.

/// `vzeroupper` on the calling thread.
pub fn clear_upper() {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx") {
            // SAFETY: AVX is present (checked above); vzeroupper only
            // zeroes the upper register halves, which no live value uses here.
            unsafe { zeroupper() }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn zeroupper() {
    std::arch::x86_64::_mm256_zeroupper();
}

/// [`clear_upper`] on the calling thread and on every thread of rayon's pool.
pub fn clear_upper_everywhere() {
    rayon::broadcast(|_| clear_upper());
    clear_upper();
}
