//! Rendering a g-BRDF (thesis ch. 6 §3, figure 6.5) on the CPU: parallax
//! occlusion mapping with a shadow ray and the d-BRDF. An image is what a
//! BTF image is: the sample seen along `k2` (orthographic), rectified onto
//! the top plane of its height field, one pixel per texel.
//!
//! Frame and marches: [`crate::height_field`]. Pixel (c, r) shows the
//! first point of the height field along the ray from (c + ½, r + ½, top)
//! toward −k2, with the parameters of the texel that point lies in. That
//! point is lit when the ray toward k1 leaves the top plane without
//! passing under the height field; an unlit point reflects nothing (the
//! d-BRDF has no ambient term). The
//! local frame there: the normal from the height map's Sobel gradient, the
//! tangent the x axis projected onto the tangent plane and turned by the
//! orientation map's ψ about the normal. ρ blends the texel's materials by
//! their weights: c_d/π + Σ_j w_j·c_s,j·p_j(h)·F(k1·h)/D.

use jnd_storage::gbrdf_bundle::GBrdf;
use rayon::prelude::*;

use crate::dbrdf::{denominator, half_vector, schlick};
use crate::height_field::HeightField;
use crate::parabolic_ndf::ParabolicNdf;

/// A bundle made ready to render: NDFs as tables, normals precomputed.
pub struct Scene<'a> {
    pub g: &'a GBrdf,
    ndfs: Vec<ParabolicNdf>,
    pub(crate) normals: Vec<[f64; 3]>,
    /// The depth map's height field (`g.height_at` per texel).
    pub field: HeightField,
}

fn normalize(v: [f64; 3]) -> [f64; 3] {
    let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-300);
    v.map(|c| c / l)
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// Unit normals of a height field (texel units) by the Sobel gradient,
/// wrapping at the edges.
pub fn sobel_normals(width: usize, height: usize, h: impl Fn(usize) -> f64) -> Vec<[f64; 3]> {
    let at = |c: i64, r: i64| h((r.rem_euclid(height as i64) as usize) * width + c.rem_euclid(width as i64) as usize);
    (0..width * height)
        .map(|k| {
            let (c, r) = ((k % width) as i64, (k / width) as i64);
            let gx = (at(c + 1, r - 1) + 2.0 * at(c + 1, r) + at(c + 1, r + 1) - at(c - 1, r - 1) - 2.0 * at(c - 1, r) - at(c - 1, r + 1)) / 8.0;
            let gy = (at(c - 1, r + 1) + 2.0 * at(c, r + 1) + at(c + 1, r + 1) - at(c - 1, r - 1) - 2.0 * at(c, r - 1) - at(c + 1, r - 1)) / 8.0;
            normalize([-gx, -gy, 1.0])
        })
        .collect()
}

/// The tangent frame (t, b, n) at a normal with the tangent turned by ψ.
pub fn tangent_frame(n: [f64; 3], psi: f64) -> [[f64; 3]; 3] {
    let x = [1.0, 0.0, 0.0];
    let t0 = normalize([x[0] - n[0] * n[0], x[1] - n[1] * n[0], x[2] - n[2] * n[0]]);
    let b0 = cross(n, t0);
    let (s, c) = psi.sin_cos();
    let t = [0, 1, 2].map(|k| c * t0[k] + s * b0[k]);
    [t, cross(n, t), n]
}

impl<'a> Scene<'a> {
    pub fn new(g: &'a GBrdf) -> Scene<'a> {
        let ndfs = g.ndfs.iter().map(|v| ParabolicNdf { size: g.ndf_size as usize, values: v.iter().map(|c| c.map(|x| x as f64)).collect() }).collect();
        let heights: Vec<f64> = (0..g.texels()).map(|k| g.height_at(k) as f64).collect();
        let normals = sobel_normals(g.width as usize, g.height as usize, |k| heights[k]);
        let field = HeightField::new(g.width as usize, g.height as usize, heights, g.depth_range[0].min(g.depth_range[1]) as f64);
        Scene { g, ndfs, normals, field }
    }

    /// ρ(k1, k2)·(n·k1) at texel k for world directions, in the local frame.
    pub fn reflectance(&self, k: usize, k1: [f64; 3], k2: [f64; 3]) -> [f64; 3] {
        let g = self.g;
        let f = tangent_frame(self.normals[k], g.orientation[k] as f64);
        let local = |v: [f64; 3]| [dot(v, f[0]), dot(v, f[1]), dot(v, f[2])];
        let (l1, l2) = (local(k1), local(k2));
        if l1[2] <= 0.0 || l2[2] <= 0.0 {
            return [0.0; 3];
        }
        let m = g.materials();
        let cd = g.diffuse[k];
        let mut spec = [0.0; 3];
        if let Some(h) = half_vector(l1, l2) {
            let fr = schlick(g.fresnel[k] as f64, dot(l1, h)) / denominator(l1, l2);
            for j in 0..m {
                let w = g.weights[k * m + j] as f64;
                if w > 0.0 {
                    let p = self.ndfs[j].lookup(h);
                    for c in 0..3 {
                        spec[c] += w * g.specular[j] as f64 * p[c] * fr;
                    }
                }
            }
        }
        [0, 1, 2].map(|c| (cd[c] as f64 / std::f64::consts::PI + spec[c]) * l1[2])
    }

    /// Radiance seen at pixel (c, r) for light `k1` and view `k2` (unit,
    /// world frame), with irradiance L_i.
    pub fn pixel(&self, c: usize, r: usize, k1: [f64; 3], k2: [f64; 3]) -> [f64; 3] {
        let (x, y) = self.field.trace(c as f64 + 0.5, r as f64 + 0.5, k2);
        if !self.field.lit(x, y, k1) {
            return [0.0; 3];
        }
        let li = self.g.irradiance as f64;
        self.reflectance(self.field.texel(x, y), k1, k2).map(|v| v * li)
    }

    /// The whole image, RGB f32, rows from the top.
    pub fn render(&self, k1: [f64; 3], k2: [f64; 3]) -> Vec<f32> {
        let w = self.g.width as usize;
        let mut out = vec![0f32; self.g.texels() * 3];
        out.par_chunks_mut(w * 3).enumerate().for_each(|(r, row)| {
            for c in 0..w {
                let v = self.pixel(c, r, k1, k2);
                row[3 * c..3 * c + 3].copy_from_slice(&v.map(|x| x as f32));
            }
        });
        out
    }
}
