//! Synthetic reflectance fields with a known ground truth: a glossy,
//! textured relief seen orthographically from +z, rendered under
//! directional lights. `jnd gen reflectance-field` writes them as a test set;
//! tests compare relit packs against [`Scene::render`] at directions that
//! were not captured.
//!
//! Scene: a plane (height 0) carrying spherical bumps of random radius on a
//! jittered grid, in a unit square of `width × height` pixels (pixel size
//! `1 / max(width, height)`). Albedo: a smooth colour field times a checker.
//! Shading per pixel, light `l`, view `v = +z`, `h = (l + v)/|l + v|`:
//! `L = V · (n·l)⁺ · (ρ + K_S · (n·h)⁺^S) + L_A`, with cast shadows `V ∈ {0, 1}`
//! marched through the height map, `K_S` = [`SPECULAR`], `S` = [`SHININESS`],
//! ambient `L_A` = [`AMBIENT`] × ρ. The ratio of the brightest highlight to
//! shadowed dark albedo exceeds 10⁴:1.

use rayon::prelude::*;

pub const SPECULAR: f32 = 6.0;
pub const SHININESS: f32 = 60.0;
pub const AMBIENT: f32 = 3e-4;

pub struct Scene {
    pub width: usize,
    pub height: usize,
    pixel: f32,
    heights: Vec<f32>,
    normals: Vec<[f32; 3]>,
    albedo: Vec<[f32; 3]>,
    max_height: f32,
}

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 40) as f32 / (1u64 << 24) as f32
    }
}

impl Scene {
    pub fn new(width: usize, height: usize, seed: u64) -> Scene {
        let mut rng = Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1);
        let pixel = 1.0 / width.max(height) as f32;
        let cells = 3usize;
        let cell = 1.0 / cells as f32;
        let bumps: Vec<([f32; 2], f32)> = (0..cells * cells)
            .map(|i| {
                let (cx, cy) = ((i % cells) as f32 + 0.5, (i / cells) as f32 + 0.5);
                let r = cell * (0.2 + 0.25 * rng.next());
                ([(cx + 0.3 * (rng.next() - 0.5)) * cell, (cy + 0.3 * (rng.next() - 0.5)) * cell], r)
            })
            .collect();
        let n = width * height;
        let (mut heights, mut normals, mut albedo) = (vec![0f32; n], vec![[0f32, 0.0, 1.0]; n], vec![[0f32; 3]; n]);
        for y in 0..height {
            for x in 0..width {
                let p = [(x as f32 + 0.5) * pixel, (y as f32 + 0.5) * pixel];
                let i = y * width + x;
                for &(c, r) in &bumps {
                    let (dx, dy) = (p[0] - c[0], p[1] - c[1]);
                    let d2 = dx * dx + dy * dy;
                    if d2 < r * r {
                        let h = (r * r - d2).sqrt();
                        if h > heights[i] {
                            heights[i] = h;
                            normals[i] = [dx / r, dy / r, h / r];
                        }
                    }
                }
                let checker = if ((p[0] * 16.0) as i32 + (p[1] * 16.0) as i32) % 2 == 0 { 1.0 } else { 0.35 };
                albedo[i] = [
                    checker * (0.55 + 0.4 * (p[0] * 6.0).sin()),
                    checker * (0.45 + 0.35 * (p[1] * 5.0 + 1.0).cos()),
                    checker * (0.3 + 0.25 * ((p[0] + p[1]) * 7.0).sin()),
                ];
            }
        }
        let max_height = heights.iter().copied().fold(0.0, f32::max);
        Scene { width, height, pixel, heights, normals, albedo, max_height }
    }

    fn shadowed(&self, x: usize, y: usize, l: [f32; 3]) -> bool {
        if l[2] <= 0.0 {
            return true;
        }
        let horizontal = (l[0] * l[0] + l[1] * l[1]).sqrt();
        if horizontal < 1e-6 {
            return false;
        }
        let step = 1.5 * self.pixel;
        let rise = step * l[2] / horizontal;
        let (dx, dy) = (l[0] / horizontal * step, l[1] / horizontal * step);
        let mut p = [(x as f32 + 0.5) * self.pixel, (y as f32 + 0.5) * self.pixel];
        let mut h = self.heights[y * self.width + x] + 0.5 * self.pixel;
        while h < self.max_height {
            p[0] += dx;
            p[1] += dy;
            h += rise;
            let (px, py) = ((p[0] / self.pixel) as isize, (p[1] / self.pixel) as isize);
            if px < 0 || py < 0 || px >= self.width as isize || py >= self.height as isize {
                return false;
            }
            if self.heights[py as usize * self.width + px as usize] > h {
                return true;
            }
        }
        false
    }

    /// Linear RGB radiance under a directional light of unit intensity from `l`.
    pub fn render(&self, l: [f32; 3]) -> Vec<f32> {
        let n = (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt();
        let l = [l[0] / n, l[1] / n, l[2] / n];
        let hv = [l[0], l[1], l[2] + 1.0];
        let hn = (hv[0] * hv[0] + hv[1] * hv[1] + hv[2] * hv[2]).sqrt().max(1e-12);
        let h = [hv[0] / hn, hv[1] / hn, hv[2] / hn];
        let mut out = vec![0f32; self.width * self.height * 3];
        out.par_chunks_mut(self.width * 3).enumerate().for_each(|(y, row)| {
            for x in 0..self.width {
                let i = y * self.width + x;
                let (nn, a) = (self.normals[i], self.albedo[i]);
                let ndl = nn[0] * l[0] + nn[1] * l[1] + nn[2] * l[2];
                let lit = ndl > 0.0 && !self.shadowed(x, y, l);
                let spec = if lit { SPECULAR * (nn[0] * h[0] + nn[1] * h[1] + nn[2] * h[2]).max(0.0).powf(SHININESS) } else { 0.0 };
                for c in 0..3 {
                    row[x * 3 + c] = if lit { ndl * (a[c] + spec) } else { 0.0 } + AMBIENT * a[c];
                }
            }
        });
        out
    }
}

/// `n` unit directions on a Fibonacci spiral with z from `z_top` down to
/// `z_bottom` (1 and −1: the whole sphere, evenly).
pub fn fibonacci_spiral(n: usize, z_top: f64, z_bottom: f64) -> Vec<[f32; 3]> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let z = z_top - (z_top - z_bottom) * (i as f64 + 0.5) / n as f64;
            let r = (1.0 - z * z).sqrt();
            let a = golden * i as f64;
            [(r * a.cos()) as f32, (r * a.sin()) as f32, z as f32]
        })
        .collect()
}

/// `n` light directions over the upper hemisphere (z ≥ 0.05): the
/// light-stage layout without the lights under the floor.
pub fn hemisphere_lights(n: usize) -> Vec<[f32; 3]> {
    fibonacci_spiral(n, 1.0, 0.05)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_are_hdr_and_shadowed() {
        let s = Scene::new(64, 48, 3);
        let grazing = s.render([1.0, 0.2, 0.25]);
        let top = s.render([0.0, 0.0, 1.0]);
        let (lo, hi) = top.iter().chain(&grazing).fold((f32::INFINITY, 0f32), |(a, b), &v| (a.min(v), b.max(v)));
        assert!(lo > 0.0 && hi / lo > 1e4, "range {lo} … {hi}");
        let dark = |img: &[f32]| img.chunks(3).filter(|p| p[1] < 10.0 * AMBIENT).count();
        assert!(dark(&grazing) > dark(&top) + 100, "grazing light casts shadows");
        assert!(top.iter().all(|v| v.is_finite()));
    }
}
