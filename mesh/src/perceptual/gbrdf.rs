//! g-BRDF bundles as the perceptual model reads them (DESIGN §5 step 2:
//! "per g-BRDF cluster, per texel class"): a bundle (`jnd btf`, thesis
//! ch. 6) laid over a mesh by its texture coordinates, tiling, and each of
//! its basis materials shaded with the d-BRDF (`jnd_material::dbrdf`).
//!
//! What a vertex takes (interpretations, stated in docs/perceptual.md):
//! the texel nearest its uv (times `uv_scale`, wrapped; v points up, rows
//! are stored from the top) gives its class's basis material — the one of
//! largest weight there — and its tint, the texel's diffuse albedo c_d.
//! A basis material's class is shaded as
//! `(c_d/π + c_s·p(h)·F(r0, k1·h)/(k1·n + k2·n − (k1·n)(k2·n)))·π·(n·k1)`
//! (irradiance π, as `reflectance::shade`: a white Lambert texel facing
//! the light has radiance 1, the display peak) plus the ambient
//! `AMBIENT·(c_d + c_s·r0)`; p is its NDF (bilinear on the parabolic map),
//! c_s its specular intensity and r0 the weighted mean of the texels' r0
//! (by the material's weights). Left out, being below the scale of a
//! vertex: the texel's orientation ψ (a constant turn about the normal
//! shifts only the phases along α_n, never an amplitude), the
//! meso-structure's normals, parallax and self-shadowing (the NDF already
//! holds the roughness they make).

use std::f64::consts::PI;

use jnd_material::dbrdf::DBrdf;
use jnd_material::parabolic_ndf::ParabolicNdf;
use jnd_storage::gbrdf_bundle::GBrdf;

use super::reflectance::AMBIENT;
use super::texture::Texture;
use crate::vec3::{cross, dot};

/// One basis material of a bundle, as its classes are shaded.
#[derive(Debug, Clone, PartialEq)]
pub struct BasisMaterial {
    pub name: String,
    /// The NDF p(h), 1/sr per RGB channel.
    pub ndf: ParabolicNdf,
    /// Specular intensity c_s.
    pub c_s: f64,
    /// Reflectance at normal incidence: the material's weighted mean r0.
    pub r0: f64,
}

/// A bundle laid over a mesh: its basis materials and, per texel, the
/// dominant one and c_d.
#[derive(Debug, Clone, PartialEq)]
pub struct GBrdfMaterials {
    pub basis: Vec<BasisMaterial>,
    pub width: usize,
    pub height: usize,
    /// Per texel (row-major from the top), the basis material of largest weight.
    pub dominant: Vec<u32>,
    /// Per texel, c_d in linear RGB.
    pub diffuse: Vec<[f32; 3]>,
    /// Bundle tiles per unit of texture coordinate.
    pub uv_scale: f64,
}

impl GBrdfMaterials {
    /// From a bundle (valid: `GBrdf::validate` passed, as `read_bundle` checks).
    pub fn from_bundle(g: &GBrdf, uv_scale: f64) -> GBrdfMaterials {
        let m = g.materials();
        let n = g.texels();
        let size = g.ndf_size as usize;
        let basis = (0..m)
            .map(|j| {
                let (mut wr, mut w) = (0.0f64, 0.0f64);
                for k in 0..n {
                    let x = g.weights[k * m + j] as f64;
                    wr += x * g.fresnel[k] as f64;
                    w += x;
                }
                BasisMaterial {
                    name: g.names[j].clone(),
                    ndf: ParabolicNdf { size, values: g.ndfs[j].iter().map(|c| c.map(f64::from)).collect() },
                    c_s: g.specular[j] as f64,
                    r0: if w > 0.0 { wr / w } else { 0.0 },
                }
            })
            .collect();
        let dominant = (0..n)
            .map(|k| {
                let w = &g.weights[k * m..(k + 1) * m];
                (0..m).max_by(|&a, &b| w[a].total_cmp(&w[b]).then(b.cmp(&a))).unwrap_or(0) as u32
            })
            .collect();
        GBrdfMaterials { basis, width: g.width as usize, height: g.height as usize, dominant, diffuse: g.diffuse.clone(), uv_scale }
    }

    /// The texel nearest texture coordinate `uv` (scaled, wrapped, v up);
    /// a coordinate that is not finite takes texel 0.
    pub fn texel_at(&self, uv: [f32; 2]) -> usize {
        let (u, v) = (uv[0] as f64 * self.uv_scale, uv[1] as f64 * self.uv_scale);
        if !(u.is_finite() && v.is_finite()) {
            return 0;
        }
        let wrap = |x: f64, n: usize| ((x.rem_euclid(1.0) * n as f64).floor() as usize).min(n - 1);
        let (c, r) = (wrap(u, self.width), wrap(1.0 - v, self.height));
        r * self.width + c
    }

    /// The class material and tint (c_d) at `uv`.
    pub fn at(&self, uv: [f32; 2]) -> (u32, [f32; 3]) {
        let k = self.texel_at(uv);
        (self.dominant[k], self.diffuse[k])
    }

    /// The basis material most texels take.
    pub fn most_common(&self) -> u32 {
        let mut count = vec![0usize; self.basis.len()];
        self.dominant.iter().for_each(|&j| count[j as usize] += 1);
        (0..count.len()).max_by(|&a, &b| count[a].cmp(&count[b]).then(b.cmp(&a))).unwrap_or(0) as u32
    }

    /// The c_d map as a texture (for the global-masking renders, which
    /// sample it at `uv · uv_scale`).
    pub fn diffuse_texture(&self) -> Texture {
        Texture { width: self.width, height: self.height, rgb: self.diffuse.iter().flatten().copied().collect() }
    }
}

/// d-BRDF shading of one sample in the view frame (view = +z; `n`, `t`
/// unit and orthogonal, `l` toward the light): linear RGB radiance
/// relative to the display peak (see the module header).
pub fn shade(b: &BasisMaterial, c_d: [f64; 3], n: [f64; 3], t: [f64; 3], l: [f64; 3]) -> [f64; 3] {
    let v = [0.0, 0.0, 1.0];
    let ambient = c_d.map(|c| AMBIENT * (c + b.c_s * b.r0));
    let bt = cross(n, t);
    let local = |x: [f64; 3]| [dot(x, t), dot(x, bt), dot(x, n)];
    let (k1, k2) = (local(l), local(v));
    if k1[2] <= 0.0 || k2[2] <= 0.0 {
        return ambient;
    }
    let h = [k1[0] + k2[0], k1[1] + k2[1], k1[2] + k2[2]];
    let len = dot(h, h).sqrt().max(1e-12);
    let p = b.ndf.lookup(h.map(|x| x / len));
    let rho = DBrdf { c_d, c_s: b.c_s, r0: b.r0 }.eval(k1, k2, p);
    [0, 1, 2].map(|c| (rho[c] * PI * k1[2]).min(1e3) + ambient[c])
}

#[cfg(test)]
mod tests {
    use super::*;
    use jnd_material::dbrdf::schlick;
    use jnd_material::synthetic::{lobe, synthetic_gbrdf};

    #[test]
    fn a_vertex_takes_the_texel_at_its_uv() {
        let g = synthetic_gbrdf(32, 32, 3);
        let gm = GBrdfMaterials::from_bundle(&g, 1.0);
        // v up, rows from the top: (0, 1 − ε) is the top-left texel, (1 − ε, 0) the bottom right.
        assert_eq!(gm.texel_at([0.01, 0.99]), 0);
        assert_eq!(gm.texel_at([0.99, 0.01]), 32 * 32 - 1);
        // Texel (5, 2)'s centre, one tile over, and at twice the scale.
        let centre = [(5.5 / 32.0) as f32, (1.0 - 2.5 / 32.0) as f32];
        assert_eq!(gm.texel_at(centre), 2 * 32 + 5);
        assert_eq!(gm.texel_at([centre[0] + 1.0, centre[1] - 2.0]), 2 * 32 + 5);
        let twice = GBrdfMaterials { uv_scale: 2.0, ..gm.clone() };
        assert_eq!(twice.texel_at([centre[0] / 2.0, centre[1] / 2.0]), 2 * 32 + 5);
        assert_eq!(gm.texel_at([f32::NAN, 0.5]), 0);
        // The generated bundle's weights are one-hot: dominant = that
        // material; grooves run along the tile borders (felt, 1), tiles
        // inside them (lacquer, 0).
        for k in 0..g.texels() {
            assert_eq!(g.weights[2 * k + gm.dominant[k] as usize], 1.0);
        }
        assert_eq!(gm.dominant[0], 1);
        assert_eq!(gm.at([(3.5 / 32.0) as f32, (1.0 - 3.5 / 32.0) as f32]), (0, g.diffuse[3 * 32 + 3]));
        // r0 is the mean over each material's texels (0.06 lacquer, 0.03 felt).
        assert!((gm.basis[0].r0 - 0.06).abs() < 1e-6 && (gm.basis[1].r0 - 0.03).abs() < 1e-6);
        assert_eq!(gm.basis[0].c_s, g.specular[0] as f64);
        assert_eq!(gm.diffuse_texture().rgb.len(), 32 * 32 * 3);
        assert_eq!(gm.most_common(), 0);
    }

    #[test]
    fn shading_by_hand() {
        let b = BasisMaterial { name: "x".into(), ndf: lobe(0.2, 0.2, [1.0; 3]), c_s: 0.3, r0: 0.05 };
        let c_d = [0.4, 0.2, 0.1];
        let n = [0.0, 0.0, 1.0];
        // Light and view along the normal: h = n, denominator 1, F = r0.
        let r = shade(&b, c_d, n, [1.0, 0.0, 0.0], n);
        let p = b.ndf.lookup(n);
        assert!(p[0] > 1.0, "a peaked lobe: {p:?}");
        for c in 0..3 {
            let want = (c_d[c] / PI + 0.3 * p[c] * 0.05) * PI + AMBIENT * (c_d[c] + 0.3 * 0.05);
            assert!((r[c] - want).abs() < 1e-12, "{r:?}");
        }
        // Light behind the surface: ambient only.
        let back = shade(&b, c_d, n, [1.0, 0.0, 0.0], [0.0, 0.6, -0.8]);
        assert!((0..3).all(|c| (back[c] - AMBIENT * (c_d[c] + 0.015)).abs() < 1e-15));
        // The frame: a normal tilted by a, the light the view mirrored
        // about it: h = n again, n·k1 = n·k2 = cos a.
        let a: f64 = 0.3;
        let tilted = shade(&b, c_d, [a.sin(), 0.0, a.cos()], [a.cos(), 0.0, -a.sin()], [(2.0 * a).sin(), 0.0, (2.0 * a).cos()]);
        for c in 0..3 {
            let rho = c_d[c] / PI + 0.3 * p[c] * schlick(0.05, a.cos()) / (2.0 * a.cos() - a.cos() * a.cos());
            let want = rho * PI * a.cos() + AMBIENT * (c_d[c] + 0.3 * 0.05);
            assert!((tilted[c] - want).abs() < 1e-9, "{tilted:?}");
        }
    }
}
