//! The height field a g-BRDF's depth map describes, and the two marches
//! over it that rendering and decomposition share: which surface point a
//! pixel of the top plane sees along a view, and whether a surface point
//! sees a light.
//!
//! Frame: texel (column c, row r) is the surface point x = c + ½, y = r +
//! ½ (rows run along +y), z up, heights in texel units, bilinear between
//! texel centres; the sample tiles (coordinates wrap). A view ray leaves
//! the top plane (the highest texel) toward −k2 in steps of 1/4 texel
//! across and is bisected (12 steps) between its last point above the
//! surface and its first below it; a ray that reaches `bottom` stops there.
//! A light ray toward k1 rises in steps of 1/4 texel across from 1/1000
//! texel above its point and is blocked where the surface is above it.

/// A tiling height field, heights in texel units.
pub struct HeightField {
    pub width: usize,
    pub height: usize,
    heights: Vec<f64>,
    top: f64,
    bottom: f64,
}

impl HeightField {
    /// `heights` row-major, `bottom` the lowest a view ray goes.
    pub fn new(width: usize, height: usize, heights: Vec<f64>, bottom: f64) -> HeightField {
        assert_eq!(heights.len(), width * height);
        let top = heights.iter().copied().fold(f64::MIN, f64::max);
        HeightField { width, height, heights, top, bottom }
    }

    /// The height of texel `k`.
    pub fn at(&self, k: usize) -> f64 {
        self.heights[k]
    }

    /// Height at a surface point (bilinear, wrapping).
    pub fn height(&self, x: f64, y: f64) -> f64 {
        let (k, ax, ay) = crate::wrap_bilinear::corners(self.width, self.height, x, y);
        let at = |i: usize| self.heights[k[i]];
        (1.0 - ay) * ((1.0 - ax) * at(0) + ax * at(1)) + ay * ((1.0 - ax) * at(2) + ax * at(3))
    }

    /// The texel a surface point lies in.
    pub fn texel(&self, x: f64, y: f64) -> usize {
        let (w, h) = (self.width as i64, self.height as i64);
        ((y.floor() as i64).rem_euclid(h) * w + (x.floor() as i64).rem_euclid(w)) as usize
    }

    /// The surface point (x, y) seen from the top plane at (x0, y0) along −k2.
    pub fn trace(&self, x0: f64, y0: f64, k2: [f64; 3]) -> (f64, f64) {
        let d = [-k2[0], -k2[1], -k2[2]];
        // Per unit of descent, the ray moves (dx, dy) across.
        let (sx, sy) = (d[0] / -d[2], d[1] / -d[2]);
        let across = (sx * sx + sy * sy).sqrt();
        let step = if across > 1e-9 { 0.25 / across } else { f64::INFINITY };
        let bottom = self.bottom;
        let (mut z_prev, mut z) = (self.top, self.top);
        loop {
            let (x, y) = (x0 + sx * (self.top - z), y0 + sy * (self.top - z));
            if z <= self.height(x, y) || z <= bottom {
                break;
            }
            z_prev = z;
            z = (z - step.min(self.top - bottom + 1e-9)).max(bottom);
        }
        // Bisection between the last point above and the first below.
        let (mut hi, mut lo) = (z_prev, z);
        for _ in 0..12 {
            let mid = 0.5 * (hi + lo);
            let (x, y) = (x0 + sx * (self.top - mid), y0 + sy * (self.top - mid));
            if mid <= self.height(x, y) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let z = 0.5 * (hi + lo);
        (x0 + sx * (self.top - z), y0 + sy * (self.top - z))
    }

    /// Whether the point (x, y) on the surface sees the direction `k1`.
    pub fn lit(&self, x: f64, y: f64, k1: [f64; 3]) -> bool {
        if k1[2] <= 0.0 {
            return false;
        }
        let z0 = self.height(x, y) + 1e-3;
        let (sx, sy) = (k1[0] / k1[2], k1[1] / k1[2]);
        let across = (sx * sx + sy * sy).sqrt();
        if across < 1e-9 {
            return true;
        }
        let step = 0.25 / across;
        let mut z = z0 + step;
        while z < self.top {
            if z < self.height(x + sx * (z - z0), y + sy * (z - z0)) {
                return false;
            }
            z += step;
        }
        true
    }
}
