//! Which pixels of a BTF image show which texel, per view direction. Each
//! pixel's ray is marched over the reconstructed height field with the
//! renderer's march ([`crate::height_field`]), and the texel its surface
//! point lies in is recorded; inverted, that gives per texel the pixels
//! that show it (none where the texel is hidden, or foreshortened between
//! pixel centres). Decomposition reads a texel's radiance in an image as
//! the mean of those pixels: the image formation the renderer uses, so a
//! texel's samples carry neither its neighbours' normals nor their colours.
//!
//! Memory: two u32 per texel and view direction (81 directions at 256²:
//! 42 MB).

use rayon::prelude::*;

use crate::height_field::HeightField;

/// Per view direction, the pixels showing each texel (CSR: `offsets[v]`
/// has one entry per texel and one more, into `pixels[v]`).
pub struct TexelViews {
    offsets: Vec<Vec<u32>>,
    pixels: Vec<Vec<u32>>,
}

impl TexelViews {
    /// The views along `views` (unit, z > 0; a direction with `used` false
    /// gets no pixels: it is never looked along).
    pub fn new(field: &HeightField, views: &[[f64; 3]], used: &[bool]) -> TexelViews {
        let (w, h) = (field.width, field.height);
        let n = w * h;
        let (offsets, pixels) = views
            .par_iter()
            .zip(used)
            .map(|(&v, &used)| {
                if !used || v[2] <= 0.0 {
                    return (vec![0u32; n + 1], Vec::new());
                }
                let shows: Vec<u32> = (0..n)
                    .map(|p| {
                        let (x, y) = field.trace((p % w) as f64 + 0.5, (p / w) as f64 + 0.5, v);
                        field.texel(x, y) as u32
                    })
                    .collect();
                // Counting sort of the pixels by the texel they show.
                let mut offsets = vec![0u32; n + 1];
                for &k in &shows {
                    offsets[k as usize + 1] += 1;
                }
                for k in 0..n {
                    offsets[k + 1] += offsets[k];
                }
                let mut next = offsets.clone();
                let mut pixels = vec![0u32; n];
                for (p, &k) in shows.iter().enumerate() {
                    pixels[next[k as usize] as usize] = p as u32;
                    next[k as usize] += 1;
                }
                (offsets, pixels)
            })
            .unzip();
        TexelViews { offsets, pixels }
    }

    /// The pixels that show texel `k` seen along view direction `view`.
    pub fn pixels(&self, view: usize, k: usize) -> &[u32] {
        let o = &self.offsets[view];
        &self.pixels[view][o[k] as usize..o[k + 1] as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::directions::direction;

    #[test]
    fn a_flat_field_shows_each_texel_at_its_own_pixel_and_a_wall_hides_the_floor_behind_it() {
        let (w, h) = (16usize, 8usize);
        // Flat (every texel at the top): from above and at 45° alike each
        // pixel shows its own texel.
        let flat = HeightField::new(w, h, vec![1.0; w * h], 0.0);
        let views = [direction(0.0, 0.0), direction(45.0, 0.0)];
        let tv = TexelViews::new(&flat, &views, &[true, true]);
        for v in 0..2 {
            for k in 0..w * h {
                assert_eq!(tv.pixels(v, k), &[k as u32], "view {v} texel {k}");
            }
        }
        // A wall: columns 8..16 are 2 texels high, columns 0..8 the floor
        // (heights bilinear between texel centres). Seen from +x at 45°, a
        // ray descends toward −x one texel per unit: pixel 3 + i (i < 5)
        // reaches the floor at texel 1 + i, pixels 1 and 2 both land on
        // texel 0, and the floor just behind the wall (texels 6, 7) is
        // shown by no pixel; the wall's top shows itself.
        let heights: Vec<f64> = (0..w * h).map(|k| if k % w >= 8 { 2.0 } else { 0.0 }).collect();
        let wall = HeightField::new(w, h, heights, 0.0);
        let s = 0.5f64.sqrt();
        let tv = TexelViews::new(&wall, &[[s, 0.0, s]], &[true]);
        for r in 0..h {
            let at = |c: usize| (r * w + c) as u32;
            assert!(tv.pixels(0, at(6) as usize).is_empty() && tv.pixels(0, at(7) as usize).is_empty(), "row {r}: hidden behind the wall");
            assert_eq!(tv.pixels(0, at(0) as usize), &[at(1), at(2)]);
            for i in 0..5 {
                assert_eq!(tv.pixels(0, at(1 + i) as usize), &[at(3 + i)]);
            }
            assert_eq!(tv.pixels(0, at(12) as usize), &[at(12)]);
        }
        let total: usize = (0..w * h).map(|k| tv.pixels(0, k).len()).sum();
        assert_eq!(total, w * h, "every pixel shows one texel");
    }
}
