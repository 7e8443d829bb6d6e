//! The g-BRDF bundle `NAME.gbrdf/` (DESIGN §4; thesis ch. 6 §1): the maps
//! of a decomposed BTF, each an ordinary image a designer can edit.
//!
//! | file | holds |
//! |---|---|
//! | `bundle.json` | version, size, depth range, irradiance, materials (name, c_s, NDF file), NDF size, the measured part of the NDFs (`ndf_measured_deg`), cluster files, error report |
//! | `depth.exr` | height above the base, 0…1 of the depth range (R = G = B, f32) |
//! | `orientation.png` | tangent angle ψ as R = (sin ψ + 1)/2, G = (cos ψ + 1)/2 (8 bits) |
//! | `diffuse_fresnel.png` | RGB c_d (sRGB-encoded 8 bits), A r0 (linear 8 bits) |
//! | `clusters_K.png` | RGBA: weights of materials 4K … 4K + 3 (8 bits, sum 1 per texel) |
//! | `ndf_K.exr` | material K's NDF on a parabolic map (RGB f32, 1/sr) |
//!
//! Heights are in texel units: height = min + depth·(max − min). Row 0 is
//! the image's top. The folder is staged and renamed whole; the reader
//! checks every file against `bundle.json` and names the file and the
//! texel of what is wrong.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::StoreError;
use crate::hdr_image::{linear_to_srgb8, read_rgb, srgb_to_linear, write_exr, ExrPrecision};
use crate::store::{write_file_atomic, StagedDir};

pub const BUNDLE_VERSION: u32 = 1;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BundleMaterial {
    pub name: String,
    /// c_s, the material's specular intensity.
    pub specular: f32,
    /// The file of its NDF (`ndf_K.exr`), in the bundle.
    pub ndf: String,
}

/// `bundle.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BundleMeta {
    pub version: u32,
    pub width: u32,
    pub height: u32,
    /// Heights (texel units) at depth 0 and 1.
    pub depth_range: [f32; 2],
    /// L_i of the capture the parameters were fitted for.
    pub irradiance: f32,
    pub ndf_size: u32,
    /// The largest angle (degrees) between a half vector the capture
    /// measured and the normal: NDF texels further out were filled in,
    /// not measured. 90 (the default, for bundles that predate it) when
    /// the whole hemisphere was.
    #[serde(default = "whole_hemisphere")]
    pub ndf_measured_deg: f32,
    pub materials: Vec<BundleMaterial>,
    pub clusters: Vec<String>,
    #[serde(default)]
    pub report: serde_json::Value,
}

fn whole_hemisphere() -> f32 {
    90.0
}

/// A g-BRDF in memory; per-texel arrays are row-major from the top row.
#[derive(Debug, Clone, PartialEq)]
pub struct GBrdf {
    pub width: u32,
    pub height: u32,
    /// 0…1 of `depth_range`.
    pub depth: Vec<f32>,
    pub depth_range: [f32; 2],
    /// Tangent angle ψ, radians.
    pub orientation: Vec<f32>,
    /// c_d, linear RGB in 0…1.
    pub diffuse: Vec<[f32; 3]>,
    /// r0 in 0…1.
    pub fresnel: Vec<f32>,
    /// texels × materials, each texel's summing to 1.
    pub weights: Vec<f32>,
    pub specular: Vec<f32>,
    pub names: Vec<String>,
    pub ndf_size: u32,
    /// Per material, ndf_size² RGB values (row-major, t then s).
    pub ndfs: Vec<Vec<[f32; 3]>>,
    /// Half vectors up to this angle from the normal (degrees) were
    /// measured; beyond it the NDFs are filled ([`BundleMeta::ndf_measured_deg`]).
    pub ndf_measured_deg: f32,
    pub irradiance: f32,
    pub report: serde_json::Value,
}

impl GBrdf {
    pub fn texels(&self) -> usize {
        self.width as usize * self.height as usize
    }
    pub fn materials(&self) -> usize {
        self.ndfs.len()
    }
    /// Height of texel `k` in texel units.
    pub fn height_at(&self, k: usize) -> f32 {
        self.depth_range[0] + self.depth[k] * (self.depth_range[1] - self.depth_range[0])
    }

    /// Check sizes, ranges and energy (what `jnd gbrdf-check` reports).
    pub fn validate(&self) -> Result<(), String> {
        let n = self.texels();
        let m = self.materials();
        if n == 0 || m == 0 {
            return Err(format!("{}×{} texels and {m} materials", self.width, self.height));
        }
        if self.depth.len() != n || self.orientation.len() != n || self.diffuse.len() != n || self.fresnel.len() != n || self.weights.len() != n * m {
            return Err("map sizes do not match the bundle's size".into());
        }
        if self.specular.len() != m || self.names.len() != m || self.ndfs.iter().any(|v| v.len() != (self.ndf_size * self.ndf_size) as usize) {
            return Err("material lists do not match".into());
        }
        if !(self.ndf_measured_deg > 0.0 && self.ndf_measured_deg <= 90.0) {
            return Err(format!("ndf_measured_deg {} outside (0, 90]", self.ndf_measured_deg));
        }
        let texel = |k: usize| format!("texel ({}, {})", k % self.width as usize, k / self.width as usize);
        for k in 0..n {
            if !(0.0..=1.0).contains(&self.depth[k]) {
                return Err(format!("{}: depth {} outside 0…1", texel(k), self.depth[k]));
            }
            if !self.diffuse[k].iter().chain(std::iter::once(&self.fresnel[k])).all(|v| (0.0..=1.0).contains(v)) {
                return Err(format!("{}: diffuse or Fresnel outside 0…1", texel(k)));
            }
            let w = &self.weights[k * m..(k + 1) * m];
            if w.iter().any(|v| !(0.0..=1.0).contains(v)) || (w.iter().sum::<f32>() - 1.0).abs() > 0.02 {
                return Err(format!("{}: material weights {w:?} do not sum to 1", texel(k)));
            }
            // Energy: diffuse plus the specular of its materials at most 1.
            let cs: f32 = (0..m).map(|j| w[j] * self.specular[j]).sum();
            let cd = self.diffuse[k].iter().fold(0.0f32, |a, &b| a.max(b));
            if cd + cs > 1.0 + 1e-3 {
                return Err(format!("{}: c_d {cd} + c_s {cs} exceeds 1 (energy conservation)", texel(k)));
            }
        }
        if !(self.depth_range[1] >= self.depth_range[0]) || !self.depth_range.iter().all(|v| v.is_finite()) {
            return Err(format!("depth range {:?}", self.depth_range));
        }
        Ok(())
    }
}

fn png_rgba(path: &Path, w: u32, h: u32, px: Vec<u8>) -> Result<(), StoreError> {
    let tmp = crate::store::temp_sibling(path);
    let img = image::RgbaImage::from_raw(w, h, px).ok_or_else(|| StoreError::invalid(path, "pixel count does not match the size"))?;
    img.save_with_format(&tmp, image::ImageFormat::Png).map_err(|e| StoreError::invalid(path, format!("writing PNG failed: {e}")))?;
    crate::store::commit_file(&tmp, path)
}

fn unit8(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// Write `g` as the bundle folder `dir`, plus `extra` files (name, bytes)
/// such as `preview.png` and `material.gltf`, all at once.
pub fn write_bundle(dir: &Path, g: &GBrdf, extra: &[(String, Vec<u8>)]) -> Result<(), StoreError> {
    g.validate().map_err(|m| StoreError::invalid(dir, m))?;
    let staged = StagedDir::new(dir)?;
    let (w, h, n, m) = (g.width, g.height, g.texels(), g.materials());
    let depth: Vec<f32> = g.depth.iter().flat_map(|&d| [d, d, d]).collect();
    write_exr(&staged.path("depth.exr"), w, h, &depth, ExrPrecision::Float)?;
    let orient: Vec<u8> = g.orientation.iter().flat_map(|&a| [unit8((a.sin() + 1.0) / 2.0), unit8((a.cos() + 1.0) / 2.0), 0, 255]).collect();
    png_rgba(&staged.path("orientation.png"), w, h, orient)?;
    // 8-bit c_d rounds to the nearest code, but never above what energy
    // conservation leaves beside the texel's c_s (so the bundle reads back valid).
    let df: Vec<u8> = (0..n)
        .flat_map(|k| {
            let cs: f32 = (0..m).map(|j| g.weights[k * m + j] * g.specular[j]).sum();
            let cap = 1.0 - cs;
            let code = |v: f32| {
                let mut c = linear_to_srgb8(v);
                while c > 0 && srgb_to_linear(c as f32 / 255.0) > cap {
                    c -= 1;
                }
                c
            };
            let c = g.diffuse[k];
            [code(c[0]), code(c[1]), code(c[2]), unit8(g.fresnel[k])]
        })
        .collect();
    png_rgba(&staged.path("diffuse_fresnel.png"), w, h, df)?;
    let mut clusters = Vec::new();
    for group in 0..m.div_ceil(4) {
        let px: Vec<u8> = (0..n).flat_map(|k| [0, 1, 2, 3].map(|c| { let j = 4 * group + c; if j < m { unit8(g.weights[k * m + j]) } else { 0 } })).collect();
        let name = format!("clusters_{group}.png");
        png_rgba(&staged.path(&name), w, h, px)?;
        clusters.push(name);
    }
    let mut materials = Vec::new();
    for j in 0..m {
        let name = format!("ndf_{j}.exr");
        let flat: Vec<f32> = g.ndfs[j].iter().flatten().copied().collect();
        write_exr(&staged.path(&name), g.ndf_size, g.ndf_size, &flat, ExrPrecision::Float)?;
        materials.push(BundleMaterial { name: g.names[j].clone(), specular: g.specular[j], ndf: name });
    }
    let meta = BundleMeta { version: BUNDLE_VERSION, width: w, height: h, depth_range: g.depth_range, irradiance: g.irradiance, ndf_size: g.ndf_size, ndf_measured_deg: g.ndf_measured_deg, materials, clusters, report: g.report.clone() };
    let json = serde_json::to_vec_pretty(&meta).map_err(|e| StoreError::invalid(dir, e.to_string()))?;
    write_file_atomic(&staged.path("bundle.json"), &json)?;
    for (name, bytes) in extra {
        write_file_atomic(&staged.path(name), bytes)?;
    }
    staged.commit()?;
    Ok(())
}

fn read_rgba8(path: &Path, w: u32, h: u32) -> Result<Vec<u8>, StoreError> {
    let img = image::open(path).map_err(|e| StoreError::invalid(path, format!("not a readable image: {e}")))?;
    if img.width() != w || img.height() != h {
        return Err(StoreError::invalid(path, format!("{}×{}, the bundle is {w}×{h}", img.width(), img.height())));
    }
    Ok(img.to_rgba8().into_raw())
}

fn read_exr(path: &Path, w: u32, h: u32) -> Result<Vec<f32>, StoreError> {
    let (info, rgb, _) = read_rgb(path).map_err(|e| StoreError::invalid(path, e.to_string()))?;
    if info.width != w || info.height != h {
        return Err(StoreError::invalid(path, format!("{}×{}, expected {w}×{h}", info.width, info.height)));
    }
    Ok(rgb)
}

/// Read and check a bundle folder (an edited one too).
pub fn read_bundle(dir: &Path) -> Result<GBrdf, StoreError> {
    let jp = dir.join("bundle.json");
    let bytes = std::fs::read(&jp).map_err(|e| StoreError::io(&jp, e))?;
    let meta: BundleMeta = serde_json::from_slice(&bytes).map_err(|e| StoreError::invalid(&jp, e.to_string()))?;
    if meta.version != BUNDLE_VERSION {
        return Err(StoreError::invalid(&jp, format!("bundle version {}; this jnd reads {BUNDLE_VERSION}", meta.version)));
    }
    let (w, h) = (meta.width, meta.height);
    if w == 0 || h == 0 || w > 1 << 15 || h > 1 << 15 || meta.ndf_size == 0 || meta.ndf_size > 1024 || meta.materials.is_empty() || meta.materials.len() > 64 {
        return Err(StoreError::invalid(&jp, format!("size {w}×{h}, NDF size {}, {} materials", meta.ndf_size, meta.materials.len())));
    }
    if meta.clusters.len() != meta.materials.len().div_ceil(4) {
        return Err(StoreError::invalid(&jp, format!("{} cluster files for {} materials", meta.clusters.len(), meta.materials.len())));
    }
    let n = (w * h) as usize;
    let m = meta.materials.len();
    let depth: Vec<f32> = read_exr(&dir.join("depth.exr"), w, h)?.chunks_exact(3).map(|c| c[0]).collect();
    let orientation: Vec<f32> = read_rgba8(&dir.join("orientation.png"), w, h)?.chunks_exact(4).map(|c| (c[0] as f32 / 127.5 - 1.0).atan2(c[1] as f32 / 127.5 - 1.0)).collect();
    let df = read_rgba8(&dir.join("diffuse_fresnel.png"), w, h)?;
    let diffuse: Vec<[f32; 3]> = df.chunks_exact(4).map(|c| [0, 1, 2].map(|k| srgb_to_linear(c[k] as f32 / 255.0))).collect();
    let fresnel: Vec<f32> = df.chunks_exact(4).map(|c| c[3] as f32 / 255.0).collect();
    let mut weights = vec![0.0f32; n * m];
    for (group, name) in meta.clusters.iter().enumerate() {
        let px = read_rgba8(&dir.join(name), w, h)?;
        for k in 0..n {
            for c in 0..4 {
                let j = 4 * group + c;
                if j < m {
                    weights[k * m + j] = px[4 * k + c] as f32 / 255.0;
                }
            }
        }
    }
    // 8-bit weights are renormalized (an edit may leave them off by a little).
    for k in 0..n {
        let s: f32 = weights[k * m..(k + 1) * m].iter().sum();
        if s > 0.0 {
            weights[k * m..(k + 1) * m].iter_mut().for_each(|v| *v /= s);
        }
    }
    let mut ndfs = Vec::new();
    for mat in &meta.materials {
        let v = read_exr(&dir.join(&mat.ndf), meta.ndf_size, meta.ndf_size)?;
        ndfs.push(v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect());
    }
    let g = GBrdf {
        width: w,
        height: h,
        depth,
        depth_range: meta.depth_range,
        orientation,
        diffuse,
        fresnel,
        weights,
        specular: meta.materials.iter().map(|m| m.specular).collect(),
        names: meta.materials.iter().map(|m| m.name.clone()).collect(),
        ndf_size: meta.ndf_size,
        ndfs,
        ndf_measured_deg: meta.ndf_measured_deg,
        irradiance: meta.irradiance,
        report: meta.report,
    };
    g.validate().map_err(|msg| StoreError::invalid(dir, msg))?;
    Ok(g)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(w: u32, h: u32, m: usize) -> GBrdf {
        let n = (w * h) as usize;
        let size = 8u32;
        GBrdf {
            width: w,
            height: h,
            depth: (0..n).map(|k| (k % 7) as f32 / 6.0).collect(),
            depth_range: [0.0, 2.5],
            orientation: (0..n).map(|k| (k as f32 * 0.3) % 6.0 - 3.0).collect(),
            diffuse: (0..n).map(|k| [0.2, 0.4 * (k % 2) as f32, 0.05]).collect(),
            fresnel: vec![0.2; n],
            weights: (0..n).flat_map(|k| (0..m).map(move |j| if j == k % m { 1.0 } else { 0.0 })).collect(),
            specular: (0..m).map(|j| 0.1 + 0.1 * j as f32).collect(),
            names: (0..m).map(|j| format!("m{j}")).collect(),
            ndf_size: size,
            ndfs: (0..m).map(|j| (0..size * size).map(|i| [i as f32 * 0.01, j as f32, 0.5]).collect()).collect(),
            ndf_measured_deg: 45.0,
            irradiance: 3.0,
            report: serde_json::json!({"rms_jnd": 1.5}),
        }
    }

    #[test]
    fn a_bundle_round_trips_within_its_8_bit_maps() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.gbrdf");
        let g = sample(9, 5, 5);
        write_bundle(&p, &g, &[("preview.png".into(), vec![1, 2, 3])]).unwrap();
        let back = read_bundle(&p).unwrap();
        assert_eq!((back.width, back.height, back.depth_range, back.ndf_size, back.irradiance), (9, 5, [0.0, 2.5], 8, 3.0));
        assert_eq!(back.depth, g.depth, "f32 EXR is exact");
        assert_eq!((&back.ndfs, back.ndf_measured_deg), (&g.ndfs, 45.0));
        assert_eq!((back.specular.clone(), back.names.clone(), back.weights.clone()), (g.specular.clone(), g.names.clone(), g.weights.clone()));
        for k in 0..g.texels() {
            let d = (back.orientation[k] - g.orientation[k]).abs();
            assert!(d.min(std::f32::consts::TAU - d) < 0.01, "orientation {k}");
            assert!((back.fresnel[k] - g.fresnel[k]).abs() <= 0.5 / 255.0 + 1e-6);
            for c in 0..3 {
                assert!((back.diffuse[k][c] - g.diffuse[k][c]).abs() < 0.005, "diffuse {k}");
            }
        }
        assert_eq!(std::fs::read(p.join("preview.png")).unwrap(), vec![1, 2, 3]);
        assert_eq!(back.report["rms_jnd"], 1.5);
    }

    #[test]
    fn a_broken_bundle_names_its_file_and_texel() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.gbrdf");
        let mut g = sample(4, 4, 2);
        g.diffuse[5] = [0.95, 0.1, 0.1];
        g.specular[1] = 0.3;
        g.weights[5 * 2] = 0.0;
        g.weights[5 * 2 + 1] = 1.0;
        let err = write_bundle(&p, &g, &[]).unwrap_err().to_string();
        assert!(err.contains("texel (1, 1)") && err.contains("energy"), "{err}");
        assert!(!p.exists(), "nothing written");
        let g = sample(4, 4, 2);
        write_bundle(&p, &g, &[]).unwrap();
        image::RgbaImage::new(3, 4).save(p.join("orientation.png")).unwrap();
        let err = read_bundle(&p).unwrap_err().to_string();
        assert!(err.contains("orientation.png") && err.contains("3×4"), "{err}");
        std::fs::write(p.join("bundle.json"), b"{\"version\": 1}").unwrap();
        assert!(read_bundle(&p).unwrap_err().to_string().contains("bundle.json"));
        // An edited measured extent outside (0, 90] is named.
        let q = dir.path().join("b.gbrdf");
        write_bundle(&q, &sample(4, 4, 2), &[]).unwrap();
        let json = std::fs::read_to_string(q.join("bundle.json")).unwrap().replace("\"ndf_measured_deg\": 45.0", "\"ndf_measured_deg\": 120.0");
        std::fs::write(q.join("bundle.json"), json).unwrap();
        let err = read_bundle(&q).unwrap_err().to_string();
        assert!(err.contains("ndf_measured_deg 120"), "{err}");
        // A bundle written before the field reads as measured everywhere.
        let json = std::fs::read_to_string(q.join("bundle.json")).unwrap().replace("\"ndf_measured_deg\": 120.0,", "");
        std::fs::write(q.join("bundle.json"), json).unwrap();
        assert_eq!(read_bundle(&q).unwrap().ndf_measured_deg, 90.0);
    }
}
