//! BC1 (DXT1) for the eigenimages: the encoder jnd uses and the decoder that
//! reconstruction uses (the CPU twin of `shaders/relight.wgsl`'s decoder).
//!
//! Encoder: `intel_tex_2` (ISPC), chosen by measurement against
//! `block_compression` and `texpresso` (`jnd bench lightfield` prints the
//! table: PSNR and Mpix/s per core on the same eigenimages). Bands of block
//! rows are encoded in parallel; the output is the same for any thread count.
//!
//! Block layout (8 bytes): two RGB565 endpoints (little-endian u16), then 16
//! two-bit indices, row by row, least significant bits first. Decoding
//! expands 565 to 888 by bit replication; when `c0 > c1` the palette is
//! `c0, c1, (2c0 + c1)/3, (c0 + 2c1)/3`, otherwise `c0, c1, (c0 + c1)/2,
//! black`, in integer arithmetic as the D3D reference decoder does.

use rayon::prelude::*;

/// Encode RGBA8 pixels (`w4 × h4`, both multiples of 4) into BC1 blocks,
/// row of blocks by row of blocks.
pub fn encode(rgba: &[u8], w4: usize, h4: usize) -> Vec<u8> {
    assert!(w4 % 4 == 0 && h4 % 4 == 0 && rgba.len() == w4 * h4 * 4);
    let band_rows = 16usize; // rows of pixels per task (4 block rows)
    let band_bytes = (w4 / 4) * (band_rows / 4) * 8;
    let mut out = vec![0u8; (w4 / 4) * (h4 / 4) * 8];
    out.par_chunks_mut(band_bytes.max(1)).zip(rgba.par_chunks(w4 * 4 * band_rows)).for_each(|(dst, src)| {
        let rows = src.len() / (w4 * 4);
        let surface = intel_tex_2::RgbaSurface { width: w4 as u32, height: rows as u32, stride: (w4 * 4) as u32, data: src };
        intel_tex_2::bc1::compress_blocks_into(&surface, dst);
    });
    out
}

#[inline]
fn expand565(c: u16) -> [i32; 3] {
    let r = ((c >> 11) & 31) as i32;
    let g = ((c >> 5) & 63) as i32;
    let b = (c & 31) as i32;
    [(r << 3) | (r >> 2), (g << 2) | (g >> 4), (b << 3) | (b >> 2)]
}

/// The 16 RGB texels of one block, row-major.
pub fn decode_block(block: &[u8]) -> [[u8; 3]; 16] {
    let c0 = u16::from_le_bytes([block[0], block[1]]);
    let c1 = u16::from_le_bytes([block[2], block[3]]);
    let (a, b) = (expand565(c0), expand565(c1));
    let palette: [[i32; 3]; 4] = if c0 > c1 {
        [a, b, [0, 1, 2].map(|i| (2 * a[i] + b[i]) / 3), [0, 1, 2].map(|i| (a[i] + 2 * b[i]) / 3)]
    } else {
        [a, b, [0, 1, 2].map(|i| (a[i] + b[i]) / 2), [0, 0, 0]]
    };
    let bits = u32::from_le_bytes([block[4], block[5], block[6], block[7]]);
    std::array::from_fn(|t| palette[((bits >> (2 * t)) & 3) as usize].map(|v| v as u8))
}

/// Decode BC1 blocks of a `width × height` image (blocks cover it rounded
/// up to multiples of 4) into RGB8, cropped to `width × height`.
pub fn decode(blocks: &[u8], width: usize, height: usize) -> Vec<u8> {
    let bw = width.div_ceil(4);
    assert_eq!(blocks.len(), bw * height.div_ceil(4) * 8);
    let mut out = vec![0u8; width * height * 3];
    for (i, block) in blocks.chunks_exact(8).enumerate() {
        let (bx, by) = (i % bw, i / bw);
        let texels = decode_block(block);
        for (t, rgb) in texels.iter().enumerate() {
            let (x, y) = (bx * 4 + t % 4, by * 4 + t / 4);
            if x < width && y < height {
                out[(y * width + x) * 3..(y * width + x) * 3 + 3].copy_from_slice(rgb);
            }
        }
    }
    out
}

/// PSNR in dB of RGB8 `b` against `a` (over all samples).
pub fn psnr(a: &[u8], b: &[u8]) -> f64 {
    let se: f64 = a.iter().zip(b).map(|(&x, &y)| (x as f64 - y as f64).powi(2)).sum();
    let mse = se / a.len().max(1) as f64;
    if mse == 0.0 {
        f64::INFINITY
    } else {
        10.0 * (255.0f64 * 255.0 / mse).log10()
    }
}

/// RGB8 of an RGBA8 image cropped to `width × height` (`stride` pixels per row).
pub fn rgb_of_rgba(rgba: &[u8], stride: usize, width: usize, height: usize) -> Vec<u8> {
    let mut out = Vec::with_capacity(width * height * 3);
    for y in 0..height {
        for x in 0..width {
            out.extend_from_slice(&rgba[(y * stride + x) * 4..(y * stride + x) * 4 + 3]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn smooth(w: usize, h: usize) -> Vec<u8> {
        let mut v = Vec::with_capacity(w * h * 4);
        for y in 0..h {
            for x in 0..w {
                let (fx, fy) = (x as f32 / w as f32, y as f32 / h as f32);
                v.extend_from_slice(&[
                    (128.0 + 100.0 * (fx * 9.0).sin() * (fy * 4.0).cos()) as u8,
                    (128.0 + 90.0 * (fx * 5.0 + fy * 7.0).sin()) as u8,
                    (110.0 + 60.0 * (fy * 11.0).sin()) as u8,
                    255,
                ]);
            }
        }
        v
    }

    /// Our decoder agrees with an independent one (bcdec_rs) within the
    /// rounding of the interpolated palette entries, and the round trip
    /// reaches the quality BC1 gets on smooth images.
    #[test]
    fn round_trip_and_independent_decoder() {
        let (w, h) = (96usize, 64usize);
        let img = smooth(w, h);
        let blocks = encode(&img, w, h);
        let ours = decode(&blocks, w, h);
        let mut theirs = vec![0u8; w * h * 4];
        for (i, b) in blocks.chunks_exact(8).enumerate() {
            let (bx, by) = (i % (w / 4), i / (w / 4));
            bcdec_rs::bc1(b, &mut theirs[(by * 4 * w + bx * 4) * 4..], w * 4);
        }
        let theirs = rgb_of_rgba(&theirs, w, w, h);
        let worst = ours.iter().zip(&theirs).map(|(&a, &b)| (a as i32 - b as i32).abs()).max().unwrap();
        assert!(worst <= 1, "decoders differ by {worst}");
        let p = psnr(&rgb_of_rgba(&img, w, w, h), &ours);
        assert!(p > 34.8, "PSNR {p:.2} dB");
    }

    #[test]
    fn partial_blocks_crop_and_thread_count_does_not_matter() {
        let (w, h) = (32usize, 40usize);
        let img = smooth(w, h);
        let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap().install(|| encode(&img, w, h));
        let two = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap().install(|| encode(&img, w, h));
        assert_eq!(one, two);
        let d = decode(&one[..8 * 8 * 3], 30, 11);
        assert_eq!(d.len(), 30 * 11 * 3);
    }
}
