//! Global visual masking (thesis ch. 10 §2.4): the object is rendered from
//! view and light directions spread over the sphere; each image goes to
//! JND-scaled W-K responses and is split into frequency bands; every
//! vertex visible in an image takes, per band, the largest band amplitude
//! around its pixel; the largest over all images is its masking amplitude
//! `a_q(f)`.
//!
//! Interpretations and simplifications, each stated in docs/perceptual.md:
//! the cortex transform (orientation-selective bands) is replaced by an
//! isotropic Laplacian pyramid — band `b` is level `b` minus its blurred
//! self (binomial 1-4-6-4-1), centred near `1/(4·2^b)` cycles per pixel —
//! so the largest amplitude over orientations becomes the band's magnitude;
//! the W-K channel masks all three channels; renders are orthographic over
//! the bounding sphere with the model's material and its vertex colours or
//! diffuse textures sampled per pixel (no shadows), `views` of them (Fibonacci directions; the light of view `k`
//! is the `k`-th direction of a second, turned spiral, flipped to the
//! viewer's side); a vertex counts in a view only when it faces the viewer
//! within 60° (the thesis' "maximal masking with maximal difference"
//! fails edge-on, where a region crowds beside a silhouette).
//!
//! Units: amplitudes in JND; band frequencies in cycles per object unit
//! (`MaskingField::band_frequencies`, coarsest first). Memory: 16 bytes
//! per vertex plus a few images of `resolution²`.

use rayon::prelude::*;

use super::color::opponent;
use super::frame::normalize;
use super::reflectance::Shading;
use super::texture::Texture;
use crate::vec3::{cross, dot, sub};
use jnd_gpu::visual_distance::MASK_BANDS;

/// A vertex counts in a view only when `|n·w|` is at least this (60° from the view axis).
pub const MIN_FACING: f64 = 0.5;

/// Per vertex, the masking amplitude of each band.
#[derive(Debug, Clone, PartialEq)]
pub struct MaskingField {
    /// `amplitude[v][b]`, JND; band 0 is the coarsest.
    pub amplitude: Vec<[f32; MASK_BANDS]>,
    /// Centre frequency of each band, cycles per object unit (ascending).
    pub band_frequencies: [f32; MASK_BANDS],
}

impl MaskingField {
    /// Upper band edges for the kernel: between neighbouring centres, and
    /// one octave above the finest (beyond it nothing masks).
    pub fn band_edges(&self) -> [f32; MASK_BANDS] {
        let f = self.band_frequencies;
        let mut e = [0f32; MASK_BANDS];
        for b in 0..MASK_BANDS - 1 {
            e[b] = (f[b] * f[b + 1]).sqrt();
        }
        e[MASK_BANDS - 1] = 2.0 * f[MASK_BANDS - 1];
        e
    }
}

/// Points spread evenly over the sphere (Fibonacci spiral), turned by `turn` radians.
pub fn sphere_directions(count: usize, turn: f64) -> Vec<[f64; 3]> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..count)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / count as f64;
            let r = (1.0 - z * z).max(0.0).sqrt();
            let a = golden * i as f64 + turn;
            [r * a.cos(), r * a.sin(), z]
        })
        .collect()
}

/// What colours the rendered surface (`Shading::shade`'s colour).
#[derive(Clone, Copy)]
pub enum SurfaceColour<'a> {
    White,
    /// Linear RGB per vertex, interpolated.
    PerVertex(&'a [[f32; 3]]),
    /// Per triangle corner a texture coordinate; triangle `t` samples
    /// `textures[material[t]]` (or `textures[0]` without materials; `None`:
    /// untextured), times the per-vertex tint.
    Textured { uv: &'a [[[f32; 2]; 3]], material: Option<&'a [u32]>, textures: &'a [Option<Texture>], tint: &'a [[f32; 3]] },
}

/// Render `views` images of `resolution²` and gather the masking field;
/// `shading` is the surface's material.
pub fn global_masking(positions: &[[f32; 3]], tris: &[[u32; 3]], colour: SurfaceColour, shading: Shading, peak_luminance: f64, views: usize, resolution: usize) -> MaskingField {
    let n = positions.len();
    let p = |v: u32| positions[v as usize].map(|x| x as f64);
    // Bounding sphere (box centre, farthest vertex).
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for q in positions {
        for k in 0..3 {
            lo[k] = lo[k].min(q[k] as f64);
            hi[k] = hi[k].max(q[k] as f64);
        }
    }
    let centre = [0, 1, 2].map(|k| if n > 0 { 0.5 * (lo[k] + hi[k]) } else { 0.0 });
    let radius = positions.iter().map(|q| { let d = sub(q.map(|x| x as f64), centre); dot(d, d).sqrt() }).fold(0.0, f64::max).max(1e-30);
    let pixel = 2.0 * radius / resolution as f64;
    let band_frequencies: [f32; MASK_BANDS] = std::array::from_fn(|i| {
        let b = MASK_BANDS - 1 - i;
        (1.0 / (4.0 * (1u32 << b) as f64) / pixel) as f32
    });
    let mut normals = vec![[0.0f64; 3]; n];
    for t in tris {
        let x = cross(sub(p(t[1]), p(t[0])), sub(p(t[2]), p(t[0])));
        for &v in t {
            let m = &mut normals[v as usize];
            *m = [m[0] + x[0], m[1] + x[1], m[2] + x[2]];
        }
    }
    let normals: Vec<[f64; 3]> = normals.into_iter().map(normalize).collect();
    let lights = sphere_directions(views, 1.0);
    let per_view: Vec<Vec<[f32; MASK_BANDS]>> = sphere_directions(views, 0.0)
        .into_par_iter()
        .zip(lights.into_par_iter())
        .map(|(w, l)| {
            let l = if dot(l, w) < 0.0 { l.map(|x| -x) } else { l };
            render_view(positions, tris, &normals, colour, shading, peak_luminance, centre, radius, w, l, resolution)
        })
        .collect();
    let mut amplitude = vec![[0f32; MASK_BANDS]; n];
    for view in per_view {
        for (a, b) in amplitude.iter_mut().zip(view) {
            for k in 0..MASK_BANDS {
                a[k] = a[k].max(b[k]);
            }
        }
    }
    MaskingField { amplitude, band_frequencies }
}

/// One orthographic render from direction `w` (towards the viewer), lit
/// from `l`; per vertex the band amplitudes around its pixel (0 if hidden).
#[allow(clippy::too_many_arguments)]
fn render_view(positions: &[[f32; 3]], tris: &[[u32; 3]], normals: &[[f64; 3]], surface: SurfaceColour, shading: Shading, peak: f64, centre: [f64; 3], radius: f64, w: [f64; 3], l: [f64; 3], res: usize) -> Vec<[f32; MASK_BANDS]> {
    let u = normalize(cross(if w[2].abs() < 0.9 { [0.0, 0.0, 1.0] } else { [1.0, 0.0, 0.0] }, w));
    let v = cross(w, u);
    let to_view = |q: [f64; 3]| [dot(q, u), dot(q, v), dot(q, w)];
    let project = |q: [f32; 3]| {
        let d = sub(q.map(|x| x as f64), centre);
        let s = res as f64 / (2.0 * radius);
        [(dot(d, u) + radius) * s, (dot(d, v) + radius) * s, dot(d, w)]
    };
    let mut depth = vec![f64::NEG_INFINITY; res * res];
    let mut normal = vec![[0.0f64; 3]; res * res];
    let mut colour = vec![[0.0f32; 3]; res * res];
    let white = [1.0f32; 3];
    for (f, t) in tris.iter().enumerate() {
        let q = t.map(|i| project(positions[i as usize]));
        let (x0, x1) = (q.iter().map(|a| a[0]).fold(f64::INFINITY, f64::min).floor().max(0.0) as usize, q.iter().map(|a| a[0]).fold(f64::NEG_INFINITY, f64::max).ceil().min(res as f64) as usize);
        let (y0, y1) = (q.iter().map(|a| a[1]).fold(f64::INFINITY, f64::min).floor().max(0.0) as usize, q.iter().map(|a| a[1]).fold(f64::NEG_INFINITY, f64::max).ceil().min(res as f64) as usize);
        let area = (q[1][0] - q[0][0]) * (q[2][1] - q[0][1]) - (q[2][0] - q[0][0]) * (q[1][1] - q[0][1]);
        if area.abs() < 1e-12 {
            continue;
        }
        for y in y0..y1 {
            for x in x0..x1 {
                let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
                let e = |a: [f64; 3], b: [f64; 3]| (b[0] - a[0]) * (py - a[1]) - (b[1] - a[1]) * (px - a[0]);
                let (b0, b1, b2) = (e(q[1], q[2]) / area, e(q[2], q[0]) / area, e(q[0], q[1]) / area);
                if b0 < 0.0 || b1 < 0.0 || b2 < 0.0 {
                    continue;
                }
                let z = b0 * q[0][2] + b1 * q[1][2] + b2 * q[2][2];
                let i = y * res + x;
                if z > depth[i] {
                    depth[i] = z;
                    let nn = [0, 1, 2].map(|k| b0 * normals[t[0] as usize][k] + b1 * normals[t[1] as usize][k] + b2 * normals[t[2] as usize][k]);
                    normal[i] = nn;
                    let w = [b0 as f32, b1 as f32, b2 as f32];
                    let mix = |c: &[[f32; 3]]| [0, 1, 2].map(|k| w[0] * c[t[0] as usize][k] + w[1] * c[t[1] as usize][k] + w[2] * c[t[2] as usize][k]);
                    colour[i] = match surface {
                        SurfaceColour::White => white,
                        SurfaceColour::PerVertex(c) => mix(c),
                        SurfaceColour::Textured { uv, material, textures, tint } => {
                            let m = material.map_or(0, |m| m[f] as usize);
                            let tinted = mix(tint);
                            match textures.get(m).and_then(Option::as_ref) {
                                Some(tex) => {
                                    let c = uv[f];
                                    let at = [0, 1].map(|k| w[0] * c[0][k] + w[1] * c[1][k] + w[2] * c[2][k]);
                                    let s = tex.sample(at);
                                    [0, 1, 2].map(|k| s[k] * tinted[k])
                                }
                                None => tinted,
                            }
                        }
                    };
                }
            }
        }
    }
    let lv = to_view(l);
    let background = opponent([0.0; 3], peak)[0] as f32;
    let image: Vec<f32> = (0..res * res)
        .map(|i| {
            if depth[i] == f64::NEG_INFINITY {
                return background;
            }
            let nv = normalize(to_view(normal[i]));
            let nv = if nv[2] < 0.0 { nv.map(|x| -x) } else { nv };
            let t = super::frame::reference_tangent(nv);
            opponent(shading.shade(colour[i].map(f64::from), nv, t, lv), peak)[0] as f32
        })
        .collect();
    let bands = laplacian_pyramid(&image, res);
    // Per vertex: seen when its depth is within two pixels of the
    // z-buffer and it faces the viewer (|n·w| ≥ MIN_FACING; edge-on, a
    // whole region crowds into a few pixels beside a silhouette).
    let tolerance = 2.0 * 2.0 * radius / res as f64;
    positions
        .iter()
        .zip(normals)
        .map(|(&q, nv)| {
            let [x, y, z] = project(q);
            let (xi, yi) = (x.floor() as i64, y.floor() as i64);
            if xi < 0 || yi < 0 || xi >= res as i64 || yi >= res as i64 || depth[yi as usize * res + xi as usize] > z + tolerance || dot(*nv, w).abs() < MIN_FACING {
                return [0.0; MASK_BANDS];
            }
            std::array::from_fn(|i| {
                let b = MASK_BANDS - 1 - i;
                let (img, r) = &bands[b];
                let (bx, by) = (xi >> b, yi >> b);
                let mut m = 0f32;
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        let (sx, sy) = (bx + dx, by + dy);
                        if sx >= 0 && sy >= 0 && (sx as usize) < *r && (sy as usize) < *r {
                            m = m.max(img[sy as usize * r + sx as usize].abs());
                        }
                    }
                }
                m
            })
        })
        .collect()
}

/// Binomial 1-4-6-4-1 blur of a square image, edges clamped.
fn blur(img: &[f32], res: usize) -> Vec<f32> {
    const K: [f32; 5] = [1.0 / 16.0, 4.0 / 16.0, 6.0 / 16.0, 4.0 / 16.0, 1.0 / 16.0];
    let at = |x: i64| x.clamp(0, res as i64 - 1) as usize;
    let mut tmp = vec![0f32; res * res];
    for y in 0..res {
        for x in 0..res {
            tmp[y * res + x] = (0..5).map(|k| K[k] * img[y * res + at(x as i64 + k as i64 - 2)]).sum();
        }
    }
    let mut out = vec![0f32; res * res];
    for y in 0..res {
        for x in 0..res {
            out[y * res + x] = (0..5).map(|k| K[k] * tmp[at(y as i64 + k as i64 - 2) * res + x]).sum();
        }
    }
    out
}

/// `MASK_BANDS` band images, finest first: level `b` minus its blur, then
/// the blur halved for the next level; each with its resolution.
fn laplacian_pyramid(image: &[f32], res: usize) -> Vec<(Vec<f32>, usize)> {
    let mut level = image.to_vec();
    let mut r = res;
    let mut out = Vec::with_capacity(MASK_BANDS);
    for _ in 0..MASK_BANDS {
        let b = blur(&level, r);
        out.push((level.iter().zip(&b).map(|(a, c)| a - c).collect(), r));
        let h = (r / 2).max(1);
        level = (0..h * h).map(|i| b[(2 * (i / h)).min(r - 1) * r + (2 * (i % h)).min(r - 1)]).collect();
        r = h;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate::terrain;
    use crate::perceptual::reflectance::Material;

    #[test]
    fn a_high_frequency_texture_masks_more_than_a_smooth_one() {
        // A flat square: shading is uniform, only the colours differ.
        let mut m = terrain(20_000);
        m.positions.iter_mut().for_each(|p| p[2] = 0.0);
        let smooth: Vec<[f32; 3]> = m.positions.iter().map(|p| [0.3 + 0.4 * p[0]; 3]).collect();
        // A checkerboard a few vertices wide.
        let busy: Vec<[f32; 3]> = m.positions.iter().map(|p| if ((p[0] * 40.0) as i32 + (p[1] * 40.0) as i32) % 2 == 0 { [0.2; 3] } else { [0.8; 3] }).collect();
        let mat = Material { roughness: 1.0, ..Default::default() };
        let a = global_masking(&m.positions, &m.triangles, SurfaceColour::PerVertex(&smooth), Shading::MetallicRoughness(&mat), 1000.0, 6, 128);
        let b = global_masking(&m.positions, &m.triangles, SurfaceColour::PerVertex(&busy), Shading::MetallicRoughness(&mat), 1000.0, 6, 128);
        // Away from the square's edge (a silhouette against the background).
        let inner: Vec<usize> = (0..m.positions.len()).filter(|&v| m.positions[v][..2].iter().all(|&x| (0.15..=0.85).contains(&x))).collect();
        let mean = |f: &MaskingField, band: usize| inner.iter().map(|&v| f.amplitude[v][band] as f64).sum::<f64>() / inner.len() as f64;
        // The checkers' period (0.05) is ~20 cycles per unit: the two
        // finest bands (centres ≈ 11 and 23 at 128² over a 1.41 diameter);
        // the coarse ones see the square's edge in both.
        assert!((a.band_frequencies[3] - 22.7).abs() < 0.5, "{:?}", a.band_frequencies);
        for band in [2, 3] {
            assert!(mean(&b, band) > 10.0 * mean(&a, band) && mean(&b, band) > 5.0, "band {band}: busy {} smooth {}", mean(&b, band), mean(&a, band));
        }
        assert!(a.band_frequencies.windows(2).all(|w| w[0] < w[1]));
        assert!(b.amplitude.iter().filter(|a| a.iter().any(|&x| x > 0.0)).count() > m.positions.len() / 2, "most vertices seen");
    }

    #[test]
    fn a_texture_finer_than_the_vertices_masks_when_sampled_per_pixel() {
        let mut m = terrain(5_000);
        m.positions.iter_mut().for_each(|p| p[2] = 0.0);
        // uv = xy; checkers of 1/128, finer than the 1/50 vertex spacing.
        let uv: Vec<[[f32; 2]; 3]> = m.triangles.iter().map(|t| t.map(|v| [m.positions[v as usize][0], m.positions[v as usize][1]])).collect();
        let n = 512;
        let checker = Texture { width: n, height: n, rgb: (0..n * n).flat_map(|i| if ((i % n) / 4 + (i / n) / 4) % 2 == 0 { [0.15; 3] } else { [0.85; 3] }).collect() };
        let flat = Texture { width: 1, height: 1, rgb: vec![0.5; 3] };
        let tint = vec![[1.0f32; 3]; m.positions.len()];
        let mat = Material { roughness: 1.0, ..Default::default() };
        let field = |t: Texture| {
            let textures = [Some(t)];
            global_masking(&m.positions, &m.triangles, SurfaceColour::Textured { uv: &uv, material: None, textures: &textures, tint: &tint }, Shading::MetallicRoughness(&mat), 1000.0, 6, 256)
        };
        let (busy, plain) = (field(checker), field(flat));
        let inner: Vec<usize> = (0..m.positions.len()).filter(|&v| m.positions[v][..2].iter().all(|&x| (0.15..=0.85).contains(&x))).collect();
        let mean = |f: &MaskingField| inner.iter().map(|&v| f.amplitude[v][MASK_BANDS - 1] as f64).sum::<f64>() / inner.len() as f64;
        assert!(mean(&busy) > 10.0 * mean(&plain).max(0.1), "finest band: checkers {} plain {}", mean(&busy), mean(&plain));
    }
}
