//! Diffuse textures as the perceptual model reads them: linear RGB texels
//! (row 0 at the top, as images are stored), sampled bilinearly at a
//! texture coordinate with `v` pointing up (the store's convention, OBJ's)
//! and wrapping (glTF's default `REPEAT`).

/// A decoded texture, linear RGB f32.
#[derive(Debug, Clone, PartialEq)]
pub struct Texture {
    pub width: usize,
    pub height: usize,
    /// `width × height × 3`, row-major from the top left.
    pub rgb: Vec<f32>,
}

impl Texture {
    /// Bilinear sample at `uv` (texel centres at half-integers), wrapped.
    pub fn sample(&self, uv: [f32; 2]) -> [f32; 3] {
        if self.width == 0 || self.height == 0 || !(uv[0].is_finite() && uv[1].is_finite()) {
            return [1.0; 3];
        }
        let x = uv[0] * self.width as f32 - 0.5;
        let y = (1.0 - uv[1]) * self.height as f32 - 0.5;
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let wrap = |i: f32, n: usize| (i as i64).rem_euclid(n as i64) as usize;
        let texel = |xi: f32, yi: f32| {
            let at = (wrap(yi, self.height) * self.width + wrap(xi, self.width)) * 3;
            [self.rgb[at], self.rgb[at + 1], self.rgb[at + 2]]
        };
        let (a, b, c, d) = (texel(x0, y0), texel(x0 + 1.0, y0), texel(x0, y0 + 1.0), texel(x0 + 1.0, y0 + 1.0));
        [0, 1, 2].map(|k| (a[k] * (1.0 - fx) + b[k] * fx) * (1.0 - fy) + (c[k] * (1.0 - fx) + d[k] * fx) * fy)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_texel_centres_and_wraps() {
        // 2 × 2: top row red, green; bottom row blue, white.
        let t = Texture { width: 2, height: 2, rgb: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0] };
        // v up: (0.25, 0.75) is the top-left texel's centre.
        assert_eq!(t.sample([0.25, 0.75]), [1.0, 0.0, 0.0]);
        assert_eq!(t.sample([0.75, 0.25]), [1.0, 1.0, 1.0]);
        // Halfway between the top two texels.
        assert_eq!(t.sample([0.5, 0.75]), [0.5, 0.5, 0.0]);
        // Wrapping: one period over is the same texel.
        assert_eq!(t.sample([1.25, 1.75]), [1.0, 0.0, 0.0]);
        assert_eq!(t.sample([-0.75, -0.25]), [1.0, 0.0, 0.0]);
    }
}
