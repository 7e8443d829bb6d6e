//! The light-field pack `NAME.lightfield/` (DESIGN §4): `pack.json`,
//! `term_NNN.ktx2` (BC1 RGB eigenimages), `weights.ktx2` (R8, one column per
//! light, one row per term) and `weights_cube.ktx2` (R8 cube-map array, one
//! layer per term). Layout and meaning: `docs/lightfield.md`.
//!
//! The writer stages the folder and renames it into place whole. The reader
//! checks every texture against `pack.json` (sizes, formats, counts, finite
//! ranges) before anything uses it.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{ImportError, ImportErrorKind, Location, StoreError};
use crate::ktx2_file::{Ktx2Format, Ktx2Texture};
use crate::store::StagedDir;

pub const PACK_FORMAT: &str = "jnd-lightfield";
pub const PACK_VERSION: u32 = 1;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Light {
    /// The input image, relative to the input folder.
    pub file: String,
    /// Unit direction towards the light (or view), object space.
    pub direction: [f32; 3],
}

/// Errors measured when the pack was built.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ErrorReport {
    /// RMS in the transformed domain of the unquantized rank-k
    /// approximation the pack stores, `√((‖M̃‖² − Σ_{i≤k} σ_i²) / entries)`
    /// (exact for both solvers).
    pub pca_rms: f64,
    /// RMS in the transformed domain of the decoded pack (PCA + 8 bits + BC1), on the sampled lights.
    pub decoded_rms: f64,
    /// Tone-mapped RMS (8-bit display levels, adaptive exposure + gamma 2.2) of the decoded pack, on the sampled lights.
    pub tonemapped_rms: f64,
    /// The worst sampled light's tone-mapped RMS.
    pub tonemapped_rms_max: f64,
    /// Indices of the lights the decoded errors were measured on.
    pub sampled_lights: Vec<usize>,
    /// PSNR in dB of each BC1 eigenimage against its 8-bit quantization.
    pub bc1_psnr: Vec<f64>,
    /// How the components were found: "ritz" (one pass, Rayleigh–Ritz in a
    /// pilot-directed sketch of `sketch_columns` directions) or "gram" (the
    /// exact eigenpairs of the Gram matrix). Empty in older packs.
    #[serde(default)]
    pub pca_solver: String,
    #[serde(default)]
    pub sketch_columns: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PackMeta {
    pub format: String,
    pub version: u32,
    pub width: u32,
    pub height: u32,
    /// "log" (`ln(δ + m)`) or "linear".
    pub transform: String,
    pub delta: f32,
    pub terms: usize,
    /// Per term, per channel (R, G, B): `[min, max]` of the eigenimage.
    pub term_ranges: Vec<[[f32; 2]; 3]>,
    /// Per term: `[min, max]` of its weights over the lights.
    pub weight_ranges: Vec<[f32; 2]>,
    /// Cube face size of `weights_cube.ktx2`.
    pub cube_size: u32,
    /// Per term: `[min, max]` of its cube-map values.
    pub cube_ranges: Vec<[f32; 2]>,
    /// Width of the Gaussian radial basis functions (chord length).
    pub rbf_sigma: f64,
    pub lights: Vec<Light>,
    pub error: ErrorReport,
    /// Seconds per build stage.
    pub seconds: BTreeMap<String, f64>,
    /// Facts worth knowing about the input (LDR images linearized, negative samples clamped).
    #[serde(default)]
    pub warnings: Vec<String>,
}

/// A pack in memory.
#[derive(Debug, Clone, PartialEq)]
pub struct Pack {
    pub meta: PackMeta,
    pub terms: Vec<Ktx2Texture>,
    pub weights: Ktx2Texture,
    pub cube: Ktx2Texture,
}

pub fn term_file(i: usize) -> String {
    format!("term_{i:03}.ktx2")
}

impl Pack {
    /// Write the folder `dir` atomically (replacing an existing one).
    pub fn write(&self, dir: &Path) -> Result<(), StoreError> {
        let staged = StagedDir::new(dir)?;
        for (i, t) in self.terms.iter().enumerate() {
            t.write(&staged.path(&term_file(i)))?;
        }
        self.weights.write(&staged.path("weights.ktx2"))?;
        self.cube.write(&staged.path("weights_cube.ktx2"))?;
        let json = serde_json::to_vec_pretty(&self.meta).map_err(|e| StoreError::invalid(dir, e.to_string()))?;
        crate::store::write_file_atomic(&staged.path("pack.json"), &json)?;
        staged.commit()?;
        Ok(())
    }

    /// Read and check a pack folder.
    pub fn read(dir: &Path) -> Result<Pack, ImportError> {
        let json_path = dir.join("pack.json");
        let bad = |path: &Path, msg: String| ImportError::new(path, Location::File, ImportErrorKind::Syntax(msg));
        let text = std::fs::read(&json_path).map_err(|e| ImportError::new(&json_path, Location::File, ImportErrorKind::Io(e.to_string())))?;
        let meta: PackMeta = serde_json::from_slice(&text).map_err(|e| {
            ImportError::new(&json_path, Location::Line(e.line() as u64), ImportErrorKind::Syntax(format!("pack.json: {e}")))
        })?;
        if meta.format != PACK_FORMAT || meta.version != PACK_VERSION {
            return Err(bad(&json_path, format!("format {} version {} (jnd reads {PACK_FORMAT} version {PACK_VERSION})", meta.format, meta.version)));
        }
        let n = meta.lights.len();
        let k = meta.terms;
        if k == 0 || k > n || meta.term_ranges.len() != k || meta.weight_ranges.len() != k || meta.cube_ranges.len() != k {
            return Err(bad(&json_path, format!("{k} terms for {n} lights with {} / {} / {} ranges", meta.term_ranges.len(), meta.weight_ranges.len(), meta.cube_ranges.len())));
        }
        let finite = meta.term_ranges.iter().flatten().flatten().chain(meta.weight_ranges.iter().flatten()).chain(meta.cube_ranges.iter().flatten()).all(|v| v.is_finite());
        if !finite || !meta.delta.is_finite() || meta.delta < 0.0 || !matches!(meta.transform.as_str(), "log" | "linear") {
            return Err(bad(&json_path, "a range, δ or the transform is invalid".into()));
        }
        if meta.lights.iter().any(|l| l.direction.iter().any(|c| !c.is_finite()) || l.direction.iter().all(|&c| c == 0.0)) {
            return Err(bad(&json_path, "a light direction is zero or not finite".into()));
        }
        let read = |name: &str, format: Ktx2Format, w: u32, h: u32, layers: u32, faces: u32| -> Result<Ktx2Texture, ImportError> {
            let p = dir.join(name);
            let t = Ktx2Texture::read(&p)?;
            if (t.format, t.width, t.height, t.layers, t.faces) != (format, w, h, layers, faces) {
                return Err(bad(
                    &p,
                    format!("{:?} {}×{} with {} layers and {} faces; pack.json implies {format:?} {w}×{h}, {layers}, {faces}", t.format, t.width, t.height, t.layers, t.faces),
                ));
            }
            Ok(t)
        };
        let terms = (0..k).map(|i| read(&term_file(i), Ktx2Format::Bc1Rgb, meta.width, meta.height, 0, 1)).collect::<Result<Vec<_>, _>>()?;
        let weights = read("weights.ktx2", Ktx2Format::R8, n as u32, k as u32, 0, 1)?;
        let cube = read("weights_cube.ktx2", Ktx2Format::R8, meta.cube_size, meta.cube_size, k as u32, 6)?;
        Ok(Pack { meta, terms, weights, cube })
    }
}

#[cfg(test)]
mod tests {
    /// `pack.json` numbers read back to the same bits (serde_json's
    /// `float_roundtrip`): the metadata written equals the metadata read,
    /// timings included.
    #[test]
    fn json_floats_read_back_to_the_same_bits() {
        let mut seed = 0x9E37_79B9_7F4A_7C15u64;
        let mut values = vec![0.003_800_357_000_000_000_3f64, 1e-300, 5e-324, 1.0 / 3.0];
        for _ in 0..10_000 {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            values.push(f64::from_bits(seed >> 2) * 1e-3);
        }
        for v in values.into_iter().filter(|v| v.is_finite()) {
            let back: f64 = serde_json::from_str(&serde_json::to_string(&v).unwrap()).unwrap();
            assert_eq!(back.to_bits(), v.to_bits(), "{v:e}");
        }
    }
}
