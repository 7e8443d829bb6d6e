//! Local reflectance signals and their spectra (thesis ch. 10 §2.2, §3):
//! a material is shaded over hemispherical view × light samples — the
//! normal tilted by (α_t, α_b) against the view, the surface turned by α_n
//! about its normal, the light at angle θ_i from the view — converted to
//! opponent JND responses (`color`), transformed with spherical harmonics
//! over (α_t, α_b) (`sh_transform`) and a discrete Fourier transform along
//! α_n. The result is one amplitude per frequency triple
//! (l, m, n), light angle and opponent channel. Spectra depend on the
//! material alone, so they are computed once per material class.
//!
//! Shading (interpretation, the thesis renders "the same shader as the
//! viewer"): a g-BRDF basis material by the d-BRDF (`gbrdf`), else glTF
//! metallic-roughness — Lambert `(1 − metallic)·base/π` plus
//! GGX specular `D·G·F / (4·n·l·n·v)` (Smith G, Schlick F with
//! `F0 = mix(0.04, base, metallic)`), anisotropic when `anisotropy ≠ 0`
//! (`α_x, α_y = roughness²·(1 ± anisotropy)`), lit with irradiance π so a
//! white Lambert surface facing the light has radiance 1 (the display peak).
//!
//! Amplitude of a coefficient (interpretation): an SH coefficient `c_lm`
//! oscillates by at most `|c_lm|·√((2l+1)/4π)` (the largest value of
//! `Y_l^m`); a Fourier term `X_n` by `|X_n|/N` (twice that for one side of
//! a two-sided pair). Units: JND.

use super::color::opponent;
use super::gbrdf::{self, BasisMaterial};
use super::sh_transform::{degree_order, hemisphere_samples, HemisphereTransform};
use std::f64::consts::PI;

/// A glTF-style metallic-roughness material.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Material {
    /// Linear RGB, 0…1.
    pub base_colour: [f64; 3],
    pub metallic: f64,
    /// Perceptual roughness, 0…1.
    pub roughness: f64,
    /// −1…1; 0 is isotropic.
    pub anisotropy: f64,
}

impl Material {
    /// Mid grey, dielectric, roughness 0.5.
    pub const DEFAULT: Material = Material { base_colour: [0.5; 3], metallic: 0.0, roughness: 0.5, anisotropy: 0.0 };
}

impl Default for Material {
    fn default() -> Self {
        Material::DEFAULT
    }
}

/// What a surface is made of, shaded with a colour: glTF
/// metallic-roughness (the colour multiplies its base colour) or a g-BRDF
/// basis material (the colour is its c_d).
#[derive(Debug, Clone, Copy)]
pub enum Shading<'a> {
    MetallicRoughness(&'a Material),
    DBrdf(&'a BasisMaterial),
}

impl Shading<'_> {
    /// The diffuse albedo under `colour`, linear RGB.
    pub fn albedo(&self, colour: [f64; 3]) -> [f64; 3] {
        match self {
            Shading::MetallicRoughness(m) => [0, 1, 2].map(|k| m.base_colour[k] * colour[k]),
            Shading::DBrdf(_) => colour,
        }
    }

    /// One sample in the view frame ([`shade`], [`gbrdf::shade`]).
    pub fn shade(&self, colour: [f64; 3], n: [f64; 3], t: [f64; 3], l: [f64; 3]) -> [f64; 3] {
        match self {
            Shading::MetallicRoughness(m) => shade(&Material { base_colour: self.albedo(colour), ..**m }, n, t, l),
            Shading::DBrdf(b) => gbrdf::shade(b, colour, n, t, l),
        }
    }
}

/// The hemispherical sampling: `tangential²` normals, `normal` turns about
/// the normal, `light` light angles; SH up to `degree`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sampling {
    pub tangential: usize,
    pub normal: usize,
    pub light: usize,
    pub degree: usize,
}

impl Sampling {
    /// jnd's default (`[perceptual]` in jnd.toml): 12 × 12 normals, 8 turns,
    /// 8 light angles, SH to degree 11.
    pub const DEFAULT: Sampling = Sampling { tangential: 12, normal: 8, light: 8, degree: 11 };
    /// The thesis' resolution, 16 × 16 × 32 × 16 (ch. 10 §4).
    pub const THESIS: Sampling = Sampling { tangential: 16, normal: 32, light: 16, degree: 15 };
    /// Fourier frequencies kept along α_n: 0 … normal/2.
    pub fn normal_frequencies(&self) -> usize {
        self.normal / 2 + 1
    }
    /// Frequency triples per light angle and channel.
    pub fn terms(&self) -> usize {
        (self.degree + 1) * (self.degree + 1) * self.normal_frequencies()
    }
    /// `(ω_t, ω_b, ω_n)` of every term (radians per radian), term
    /// `k = coefficient · normal_frequencies + n`.
    pub fn omegas(&self) -> Vec<[f32; 3]> {
        let nf = self.normal_frequencies();
        (0..self.terms())
            .map(|k| {
                let (l, m) = degree_order(k / nf);
                let ll = (l * (l + 1)) as f64;
                [m.unsigned_abs() as f32, (ll - (m * m) as f64).max(0.0).sqrt() as f32, (k % nf) as f32]
            })
            .collect()
    }
}

/// Ambient light, a fraction of the display peak reflected by albedo plus
/// F0: the surround that keeps a shadow's edge from being a step down to
/// black (the thesis' user study had a lit room, ITU-R BT.500).
pub const AMBIENT: f64 = 0.03;

/// GGX shading of one sample in the view frame (view = +z): linear RGB
/// radiance relative to the display peak.
pub fn shade(mat: &Material, n: [f64; 3], t: [f64; 3], l: [f64; 3]) -> [f64; 3] {
    let v = [0.0, 0.0, 1.0];
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let (nl, nv) = (dot(n, l), dot(n, v));
    let ambient = [0, 1, 2].map(|c| AMBIENT * (mat.base_colour[c] * (1.0 - mat.metallic) + (0.04 * (1.0 - mat.metallic) + mat.base_colour[c] * mat.metallic)));
    if nl <= 0.0 || nv <= 0.0 {
        return ambient;
    }
    let b = [n[1] * t[2] - n[2] * t[1], n[2] * t[0] - n[0] * t[2], n[0] * t[1] - n[1] * t[0]];
    let h = [l[0] + v[0], l[1] + v[1], l[2] + v[2]];
    let hl = dot(h, h).sqrt().max(1e-12);
    let h = h.map(|x| x / hl);
    let a = (mat.roughness * mat.roughness).max(0.002);
    let (ax, ay) = ((a * (1.0 + mat.anisotropy)).max(0.002), (a * (1.0 - mat.anisotropy)).max(0.002));
    let (ht, hb, hn) = (dot(h, t) / ax, dot(h, b) / ay, dot(h, n));
    let den = ht * ht + hb * hb + hn * hn;
    let d = 1.0 / (PI * ax * ay * den * den);
    let g1 = |x: f64| 2.0 * x / (x + (a * a + (1.0 - a * a) * x * x).sqrt());
    let g = g1(nl) * g1(nv);
    let fw = (1.0 - dot(v, h)).clamp(0.0, 1.0).powi(5);
    let mut out = [0.0; 3];
    for c in 0..3 {
        let f0 = 0.04 * (1.0 - mat.metallic) + mat.base_colour[c] * mat.metallic;
        let f = f0 + (1.0 - f0) * fw;
        let spec = d * g * f / (4.0 * nl * nv);
        let diffuse = (1.0 - mat.metallic) * mat.base_colour[c] / PI;
        out[c] = ((diffuse + spec) * PI * nl).min(1e3) + ambient[c];
    }
    out
}

/// A material's spectrum: amplitudes `per_light[(θ·terms + k)·3 + channel]`
/// and their largest over light angles `max[k·3 + channel]`, JND.
#[derive(Debug, Clone, PartialEq)]
pub struct Spectrum {
    pub per_light: Vec<f32>,
    pub max: Vec<f32>,
}

/// Shade, transform and take amplitudes (see the module header).
pub fn spectrum(mat: &Material, sampling: &Sampling, transform: &HemisphereTransform, peak_luminance: f64) -> Spectrum {
    spectrum_of(&|n, t, l| shade(mat, n, t, l), sampling, transform, peak_luminance)
}

/// [`spectrum`] of any shading `shade(n, t, l)` in the view frame (view =
/// +z; linear RGB radiance relative to the display peak), such as a g-BRDF
/// material's (`gbrdf::shade`).
pub fn spectrum_of(shade: &dyn Fn([f64; 3], [f64; 3], [f64; 3]) -> [f64; 3], sampling: &Sampling, transform: &HemisphereTransform, peak_luminance: f64) -> Spectrum {
    assert_eq!((transform.degree, transform.res), (sampling.degree, sampling.tangential), "transform for this sampling");
    let normals = hemisphere_samples(sampling.tangential);
    let ns = normals.len();
    let nc = transform.coefficients();
    let (nn, nf, nl) = (sampling.normal, sampling.normal_frequencies(), sampling.light);
    let terms = sampling.terms();
    let mut per_light = vec![0f32; nl * terms * 3];
    // coefficient[k_n][ch][i] for one light angle.
    let mut coeff = vec![0f32; nn * 3 * nc];
    let mut signal = vec![0f32; ns];
    let mut resp = vec![[0f32; 3]; ns];
    for j in 0..nl {
        let th = (j as f64 + 0.5) * PI / 2.0 / nl as f64;
        let light = [th.sin(), 0.0, th.cos()];
        for kn in 0..nn {
            let turn = 2.0 * PI * kn as f64 / nn as f64;
            for (s, (n, _)) in normals.iter().enumerate() {
                // The x axis tilted into the tangent plane, turned by α_n.
                let t0 = [1.0 - n[0] * n[0], -n[0] * n[1], -n[0] * n[2]];
                let len = (t0[0] * t0[0] + t0[1] * t0[1] + t0[2] * t0[2]).sqrt().max(1e-12);
                let t0 = t0.map(|x| x / len);
                let b0 = [n[1] * t0[2] - n[2] * t0[1], n[2] * t0[0] - n[0] * t0[2], n[0] * t0[1] - n[1] * t0[0]];
                let t = [0, 1, 2].map(|c| turn.cos() * t0[c] + turn.sin() * b0[c]);
                let o = opponent(shade(*n, t, light), peak_luminance);
                resp[s] = o.map(|x| x as f32);
            }
            for ch in 0..3 {
                for (s, r) in resp.iter().enumerate() {
                    signal[s] = r[ch];
                }
                let at = (kn * 3 + ch) * nc;
                transform.apply(&signal, &mut coeff[at..at + nc]);
            }
        }
        for i in 0..nc {
            let (l, _) = degree_order(i);
            let y_max = ((2 * l + 1) as f64 / (4.0 * PI)).sqrt();
            for ch in 0..3 {
                for n in 0..nf {
                    let (mut re, mut im) = (0f64, 0f64);
                    for kn in 0..nn {
                        let c = coeff[(kn * 3 + ch) * nc + i] as f64;
                        let ang = -2.0 * PI * (n * kn) as f64 / nn as f64;
                        re += c * ang.cos();
                        im += c * ang.sin();
                    }
                    let two_sided = if n == 0 || 2 * n == nn { 1.0 } else { 2.0 };
                    let amp = (re * re + im * im).sqrt() / nn as f64 * two_sided * y_max;
                    per_light[(j * terms + i * nf + n) * 3 + ch] = amp as f32;
                }
            }
        }
    }
    let mut max = vec![0f32; terms * 3];
    for j in 0..nl {
        for (m, &a) in max.iter_mut().zip(&per_light[j * terms * 3..(j + 1) * terms * 3]) {
            *m = m.max(a);
        }
    }
    Spectrum { per_light, max }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SMALL: Sampling = Sampling { tangential: 12, normal: 8, light: 6, degree: 9 };

    fn spec(m: Material) -> Spectrum {
        spectrum(&m, &SMALL, &HemisphereTransform::new(SMALL.degree, SMALL.tangential), 1000.0)
    }

    /// The largest W-K amplitude at SH degree `l` (any m, n).
    fn at_degree(s: &Spectrum, l: usize) -> f32 {
        let nf = SMALL.normal_frequencies();
        s.max.chunks(3).enumerate().filter(|(k, _)| degree_order(k / nf).0 == l).map(|(_, c)| c[0]).fold(0.0, f32::max)
    }

    #[test]
    fn shading_by_hand() {
        // White Lambert facing the light head-on: radiance 1 (the display peak).
        let m = Material { base_colour: [1.0; 3], metallic: 0.0, roughness: 1.0, anisotropy: 0.0 };
        let r = shade(&Material { roughness: 1.0, ..m }, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]);
        // Diffuse 1, plus GGX at α = 1: D = 1/π, G = 1, F = 0.04 → 0.04·π/(4π)·... small.
        let spec = (1.0 / PI) * 0.04 / 4.0 * PI;
        // Ambient: AMBIENT · (albedo 1 + F0 0.04).
        let ambient = AMBIENT * 1.04;
        assert!((r[0] - (1.0 + spec + ambient)).abs() < 1e-9, "{r:?}");
        assert!(shade(&m, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]).iter().all(|&c| (c - ambient).abs() < 1e-12));
    }

    #[test]
    fn a_sharp_highlight_keeps_its_high_frequencies_where_diffuse_falls_off() {
        let diffuse = spec(Material { metallic: 0.0, roughness: 1.0, ..Default::default() });
        let glossy = spec(Material { metallic: 1.0, roughness: 0.15, base_colour: [0.9; 3], ..Default::default() });
        let top = SMALL.degree;
        let falloff = |s: &Spectrum| at_degree(s, top).max(at_degree(s, top - 1)) / at_degree(s, 1);
        assert!(falloff(&glossy) > 4.0 * falloff(&diffuse), "{} vs {}", falloff(&glossy), falloff(&diffuse));
    }

    #[test]
    fn only_anisotropic_materials_vary_with_the_turn_about_the_normal() {
        let nf = SMALL.normal_frequencies();
        let turn_energy = |s: &Spectrum| s.max.chunks(3).enumerate().filter(|(k, _)| k % nf != 0).map(|(_, c)| c[0]).fold(0.0, f32::max);
        let iso = spec(Material { metallic: 1.0, roughness: 0.3, ..Default::default() });
        let aniso = spec(Material { metallic: 1.0, roughness: 0.3, anisotropy: 0.8, ..Default::default() });
        assert!(turn_energy(&iso) < 1e-2, "{}", turn_energy(&iso));
        assert!(turn_energy(&aniso) > 1.0, "{}", turn_energy(&aniso));
    }
}
