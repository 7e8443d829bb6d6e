//! Morton (Z-order) vertex order: a cheap spatial baseline for sequencing.
//!
//! Positions are quantized to 21 bits per axis inside the bounding box (the
//! longest side sets the scale, so cells are cubes) and their bits
//! interleaved into a 63-bit key; ties keep input order.

use rayon::prelude::*;

/// Spread the low 21 bits of `x` to every third bit.
fn spread(mut x: u64) -> u64 {
    x &= 0x1f_ffff;
    x = (x | x << 32) & 0x1f00000000ffff;
    x = (x | x << 16) & 0x1f0000ff0000ff;
    x = (x | x << 8) & 0x100f00f00f00f00f;
    x = (x | x << 4) & 0x10c30c30c30c30c3;
    x = (x | x << 2) & 0x1249249249249249;
    x
}

pub fn morton_key(p: [f32; 3], lo: [f32; 3], inv_extent: f64) -> u64 {
    let q = |k: usize| (((p[k] as f64 - lo[k] as f64) * inv_extent).clamp(0.0, 1.0) * 2_097_151.0) as u64;
    spread(q(0)) | spread(q(1)) << 1 | spread(q(2)) << 2
}

/// `order[new] = old` for vertices sorted by Morton key.
pub fn morton_order(positions: &[[f32; 3]], bbox: [[f32; 3]; 2]) -> Vec<u32> {
    let extent = (0..3).map(|k| bbox[1][k] as f64 - bbox[0][k] as f64).fold(0.0, f64::max);
    let inv = if extent > 0.0 { 1.0 / extent } else { 0.0 };
    let mut keyed: Vec<(u64, u32)> = positions.par_iter().enumerate().map(|(i, &p)| (morton_key(p, bbox[0], inv), i as u32)).collect();
    keyed.par_sort_unstable();
    keyed.into_iter().map(|(_, i)| i).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_interleaves() {
        assert_eq!(spread(0b111), 0b1001001);
        let k = morton_key([1.0, 0.0, 0.0], [0.0; 3], 1.0);
        assert_eq!(k, spread(2_097_151));
    }

    #[test]
    fn octants_are_contiguous() {
        let pts = [[0.9, 0.9, 0.9], [0.1, 0.1, 0.1], [0.9, 0.1, 0.1], [0.1, 0.2, 0.1]];
        let o = morton_order(&pts, [[0.0; 3], [1.0; 3]]);
        assert_eq!(o, vec![1, 3, 2, 0]);
    }
}
