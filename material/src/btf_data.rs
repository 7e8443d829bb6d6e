//! A BTF in memory: one linear RGB image per (light, view) pair, all of one
//! size, with the directions as unit vectors (z = the sample's normal,
//! φ from +x toward +y, the texel rows). Sampling is bilinear and wraps
//! (BTF samples tile). Images are held as f32; the caller checks the size
//! against its memory budget before loading ([`BtfData::bytes_for`]).

#[derive(Debug, Clone)]
pub struct BtfData {
    pub width: usize,
    pub height: usize,
    /// (toward the light, toward the viewer) per image.
    pub dirs: Vec<([f64; 3], [f64; 3])>,
    /// Per image, width × height × RGB, rows from the top.
    pub images: Vec<Vec<f32>>,
    /// For each image, its reciprocal (light and view swapped), if any.
    pub reciprocal: Vec<Option<usize>>,
}

impl BtfData {
    /// Memory the images of a `width`×`height` BTF of `n` images take.
    pub fn bytes_for(width: usize, height: usize, n: usize) -> u64 {
        (width * height * 3 * 4) as u64 * n as u64
    }

    /// The largest angle (degrees) between the normal (+z) and the half
    /// vector of an image's light and view directions: how far out the
    /// capture measures an NDF.
    pub fn half_vector_extent_deg(&self) -> f64 {
        let widest = self
            .dirs
            .iter()
            .filter_map(|(l, v)| {
                let h = [l[0] + v[0], l[1] + v[1], l[2] + v[2]];
                let len = (h[0] * h[0] + h[1] * h[1] + h[2] * h[2]).sqrt();
                (len > 1e-9).then(|| (h[2] / len).clamp(-1.0, 1.0).acos())
            })
            .fold(0.0, f64::max);
        widest.to_degrees().clamp(1.0, 90.0)
    }

    /// Channel `c` of image `i` at (x, y) in texel units (pixel centres at
    /// +½), bilinear, wrapping.
    pub fn sample(&self, i: usize, x: f64, y: f64) -> [f32; 3] {
        let (k, ax, ay) = crate::wrap_bilinear::corners(self.width, self.height, x, y);
        let (ax, ay) = (ax as f32, ay as f32);
        let img = &self.images[i];
        let at = |k: usize| [img[3 * k], img[3 * k + 1], img[3 * k + 2]];
        let (p, q, s, t) = (at(k[0]), at(k[1]), at(k[2]), at(k[3]));
        [0, 1, 2].map(|k| (1.0 - ay) * ((1.0 - ax) * p[k] + ax * q[k]) + ay * ((1.0 - ax) * s[k] + ax * t[k]))
    }

    /// Pair up reciprocal images (directions within 0.01°).
    pub fn find_reciprocals(dirs: &[([f64; 3], [f64; 3])]) -> Vec<Option<usize>> {
        let close = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2] > (0.01f64).to_radians().cos();
        (0..dirs.len()).map(|i| (0..dirs.len()).find(|&j| j != i && close(dirs[i].0, dirs[j].1) && close(dirs[i].1, dirs[j].0))).collect()
    }
}
