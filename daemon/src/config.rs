//! Configuration: the embedded `config/jnd.toml`, an optional `--config`
//! file on top, then `JND_*` environment variables, then flags (applied by
//! the commands). Unknown keys are errors, so a typo is never ignored.

use std::path::Path;

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};

pub const DEFAULT_CONFIG: &str = include_str!("../../config/jnd.toml");

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    pub memory_budget: String,
    pub gpu: String,
    pub import: ImportConfig,
    pub spectral: SpectralConfig,
    pub simplify: SimplifyConfig,
    pub perceptual: PerceptualConfig,
    pub lightfield: LightfieldConfig,
    pub btf: BtfConfig,
    pub watch: WatchConfig,
    pub serve: ServeConfig,
}

/// `jnd serve`.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ServeConfig {
    pub addr: String,
    pub cors_origin: String,
}

/// What the pipeline (`jnd watch`, `jnd process`) asks of `jnd simplify`.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SimplifyConfig {
    /// Symmetric Hausdorff bound, a fraction of the bbox diagonal; 0: none.
    pub error: f64,
    /// Base-mesh floor in triangles; 0: as far as topology allows.
    pub triangles: usize,
    /// Keep normals, uv and colours (seams, merged values).
    pub attributes: bool,
    /// Let a boundary loop shrunk to three edges close
    /// (`SimplifyOptions::close_holes`).
    pub close_holes: bool,
    /// "perceptual" or "geometric".
    pub metric: String,
}

/// The perceptual collapse test (`simplify.metric = "perceptual"`).
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PerceptualConfig {
    /// Display peak luminance, cd/m².
    pub peak_luminance: f64,
    /// Hemispherical sampling: normals per tilt axis, turns about the
    /// normal, light angles.
    pub sampling: [usize; 3],
    /// Spherical-harmonics degree over the tilt angles.
    pub sh_degree: usize,
    /// Vertex-colour steps per channel of the material classes.
    pub colour_levels: usize,
    /// The material of meshes that name none.
    pub metallic: f64,
    pub roughness: f64,
    /// Global masking: renders over the sphere (0: off) and their size.
    pub masking_views: usize,
    pub masking_resolution: usize,
    /// Test the next block of the collapse queue while the current one is
    /// applied (`SimplifyOptions::double_buffered`).
    pub double_buffer: bool,
    /// A g-BRDF bundle folder the mesh is made of, laid over it by its
    /// texture coordinates ("": none); relative to the mesh's folder.
    pub gbrdf: String,
    /// Bundle tiles per unit of texture coordinate.
    pub gbrdf_uv_scale: f64,
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct WatchConfig {
    pub inbox: String,
    pub outbox: String,
    pub settle_ms: u64,
    pub poll_ms: u64,
    pub events: bool,
    pub max_attempts: i64,
    pub retry_backoff_s: f64,
    pub metrics_addr: String,
    pub jobs: usize,
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct LightfieldConfig {
    pub terms: usize,
    pub transform: String,
    pub delta: f64,
    pub cube_size: u32,
    pub error_lights: usize,
}

/// g-BRDF decomposition of BTFs (`jnd btf`, the pipeline).
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct BtfConfig {
    /// Deepest meso-structure hypothesis, texels below the top.
    pub max_depth: f64,
    /// Most basis materials considered.
    pub max_materials: usize,
    /// L_i of the capture.
    pub irradiance: f64,
    /// 8-bit images hold linear values already (unless a sidecar says).
    pub linear_ldr: bool,
}

impl BtfConfig {
    /// The ranges `[btf]` and `jnd btf`'s flags must keep.
    pub fn check(&self) -> Result<()> {
        if !(self.max_depth > 0.0 && self.max_depth <= 64.0) || !(1..=16).contains(&self.max_materials) || !(self.irradiance > 0.0 && self.irradiance.is_finite()) {
            bail!("max_depth must lie in (0, 64] texels, max_materials in 1…16 and irradiance be > 0, got {}, {} and {}", self.max_depth, self.max_materials, self.irradiance);
        }
        Ok(())
    }
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ImportConfig {
    pub order: String,
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SpectralConfig {
    pub coarse_size: usize,
    pub max_iterations: usize,
    pub tolerance: f64,
}

/// Merge `over` into `base`, table by table.
fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            // `error = 0` where the default is a float: a number is a number.
            (Some(toml::Value::Float(_)), toml::Value::Integer(i)) => {
                base.insert(k, toml::Value::Float(i as f64));
            }
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

impl Config {
    pub fn load(file: Option<&Path>) -> Result<Config> {
        let mut table: toml::Table = DEFAULT_CONFIG.parse().context("embedded config/jnd.toml")?;
        if let Some(f) = file {
            let text = std::fs::read_to_string(f).with_context(|| format!("reading config {}", f.display()))?;
            let over: toml::Table = text.parse().with_context(|| format!("parsing config {}", f.display()))?;
            merge(&mut table, over);
        }
        // Environment: JND_MEMORY_BUDGET, JND_IMPORT_ORDER, JND_SPECTRAL_TOLERANCE, …
        let keys: Vec<(Option<String>, String)> = table
            .iter()
            .flat_map(|(k, v)| match v {
                toml::Value::Table(t) => t.keys().map(|s| (Some(k.clone()), s.clone())).collect::<Vec<_>>(),
                _ => vec![(None, k.clone())],
            })
            .collect();
        for (section, key) in keys {
            let name = match &section {
                Some(s) => format!("JND_{}_{}", s.to_uppercase(), key.to_uppercase()),
                None => format!("JND_{}", key.to_uppercase()),
            };
            let Ok(val) = std::env::var(&name) else { continue };
            let slot = match &section {
                Some(s) => table.get_mut(s).and_then(|t| t.as_table_mut()).and_then(|t| t.get_mut(&key)),
                None => table.get_mut(&key),
            };
            if let Some(slot) = slot {
                *slot = match slot {
                    toml::Value::Integer(_) => toml::Value::Integer(val.parse().with_context(|| format!("{name}={val} is not an integer"))?),
                    toml::Value::Float(_) => toml::Value::Float(val.parse().with_context(|| format!("{name}={val} is not a number"))?),
                    toml::Value::Boolean(_) => toml::Value::Boolean(val.parse().with_context(|| format!("{name}={val} is not true or false"))?),
                    _ => toml::Value::String(val),
                };
            }
        }
        Config::from_table(table)
    }

    /// The sections an asset sidecar may set (`settings` of `*.jnd.json`):
    /// those that shape a stage's output. The rest (memory, GPU, folders)
    /// belong to the daemon.
    pub const PER_ASSET_SECTIONS: [&'static str; 6] = ["import", "spectral", "simplify", "perceptual", "lightfield", "btf"];

    /// This configuration with an asset's `settings` (a JSON object of
    /// config sections) merged over it, checked like a config file.
    pub fn with_overrides(&self, settings: &serde_json::Map<String, serde_json::Value>) -> Result<Config> {
        for (k, v) in settings {
            if !Self::PER_ASSET_SECTIONS.contains(&k.as_str()) {
                bail!("settings.{k}: not a per-asset section (one of {})", Self::PER_ASSET_SECTIONS.join(", "));
            }
            if !v.is_object() {
                bail!("settings.{k}: expected an object of keys, as in config/jnd.toml's [{k}]");
            }
        }
        let mut table = toml::Table::try_from(self).context("configuration")?;
        let over = toml::Table::try_from(settings).context("settings")?;
        merge(&mut table, over);
        Config::from_table(table).context("settings")
    }

    fn from_table(table: toml::Table) -> Result<Config> {
        let cfg: Config = table.try_into().context("configuration")?;
        cfg.memory_budget_bytes()?;
        if jnd_gpu::GpuMode::parse(&cfg.gpu).is_none() {
            bail!("gpu = \"{}\": expected \"auto\", \"off\" or \"require\"", cfg.gpu);
        }
        if jnd_mesh::OrderKind::parse(&cfg.import.order).is_none() {
            bail!("import.order = \"{}\": expected \"spectral\", \"morton\" or \"input\"", cfg.import.order);
        }
        if cfg.watch.max_attempts < 1 || cfg.watch.poll_ms == 0 || !(cfg.watch.retry_backoff_s >= 0.0) {
            bail!("watch: max_attempts must be ≥ 1, poll_ms ≥ 1 and retry_backoff_s ≥ 0");
        }
        if !(cfg.simplify.error >= 0.0 && cfg.simplify.error.is_finite()) {
            bail!("simplify.error = {}: expected a fraction of the bounding-box diagonal ≥ 0 (0: no bound)", cfg.simplify.error);
        }
        if !matches!(cfg.simplify.metric.as_str(), "perceptual" | "geometric") {
            bail!("simplify.metric = \"{}\": expected \"perceptual\" or \"geometric\"", cfg.simplify.metric);
        }
        let p = &cfg.perceptual;
        let [tilt, turns, lights] = p.sampling;
        if !(p.peak_luminance > 0.0 && p.peak_luminance.is_finite()) || !(2..=64).contains(&tilt) || !(1..=64).contains(&turns) || !(1..=64).contains(&lights) {
            bail!("perceptual: peak_luminance must be > 0 cd/m² and sampling = [2…64, 1…64, 1…64], got {} and {:?}", p.peak_luminance, p.sampling);
        }
        if p.sh_degree > 31 || (p.sh_degree + 1) * (p.sh_degree + 1) > 4 * tilt * tilt || !(2..=32).contains(&p.colour_levels) {
            bail!("perceptual: sh_degree must be ≤ 31 with (sh_degree + 1)² ≤ 4 × sampling[0]², colour_levels in 2…32");
        }
        if !(0.0..=1.0).contains(&p.metallic) || !(0.0..=1.0).contains(&p.roughness) {
            bail!("perceptual: metallic and roughness must lie in 0…1");
        }
        if p.masking_views > 1024 || (p.masking_views > 0 && !(16..=4096).contains(&p.masking_resolution)) {
            bail!("perceptual: masking_views must be ≤ 1024 and masking_resolution in 16…4096");
        }
        if !(p.gbrdf_uv_scale > 0.0 && p.gbrdf_uv_scale.is_finite()) {
            bail!("perceptual.gbrdf_uv_scale = {}: expected bundle tiles per unit of uv, > 0", p.gbrdf_uv_scale);
        }
        if !matches!(cfg.lightfield.transform.as_str(), "log" | "linear") {
            bail!("lightfield.transform = \"{}\": expected \"log\" or \"linear\"", cfg.lightfield.transform);
        }
        if !(cfg.lightfield.delta > 0.0 && cfg.lightfield.delta.is_finite()) || cfg.lightfield.terms == 0 || cfg.lightfield.cube_size == 0 || cfg.lightfield.cube_size > 4096 {
            bail!("lightfield: delta must be > 0, terms ≥ 1 and cube_size in 1..=4096");
        }
        cfg.btf.check().context("btf")?;
        Ok(cfg)
    }

    pub fn memory_budget_bytes(&self) -> Result<u64> {
        parse_bytes(&self.memory_budget)
    }

    /// The perceptual model's settings from `[perceptual]`, with `materials`.
    pub fn perceptual_settings(&self, materials: Vec<jnd_mesh::perceptual::reflectance::Material>) -> jnd_mesh::perceptual::PerceptualSettings {
        let p = &self.perceptual;
        let [tangential, normal, light] = p.sampling;
        jnd_mesh::perceptual::PerceptualSettings {
            sampling: jnd_mesh::perceptual::reflectance::Sampling { tangential, normal, light, degree: p.sh_degree },
            peak_luminance: p.peak_luminance,
            colour_levels: p.colour_levels,
            materials,
            gbrdf: None,
        }
    }

    pub fn spectral_options(&self) -> jnd_mesh::spectral::SpectralOptions {
        jnd_mesh::spectral::SpectralOptions {
            coarse_size: self.spectral.coarse_size,
            max_iterations: self.spectral.max_iterations,
            tolerance: self.spectral.tolerance,
        }
    }
}

/// "2GiB", "512 MiB", "1.5GB", "1000000" → bytes.
pub fn parse_bytes(s: &str) -> Result<u64> {
    let t = s.trim();
    let split = t.find(|c: char| !(c.is_ascii_digit() || c == '.')).unwrap_or(t.len());
    let (num, unit) = t.split_at(split);
    let n: f64 = num.parse().with_context(|| format!("`{s}` is not a size (e.g. 2GiB)"))?;
    let mul = match unit.trim().to_ascii_lowercase().as_str() {
        "" | "b" => 1u64,
        "k" | "kb" | "kib" => 1 << 10,
        "m" | "mb" | "mib" => 1 << 20,
        "g" | "gb" | "gib" => 1 << 30,
        "t" | "tb" | "tib" => 1 << 40,
        u => bail!("`{s}`: unknown size unit `{u}` (use KiB, MiB or GiB)"),
    };
    Ok((n * mul as f64) as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_defaults_parse() {
        let c = Config::load(None).unwrap();
        assert_eq!(c.memory_budget_bytes().unwrap(), 2 << 30);
        assert_eq!(c.import.order, "spectral");
    }

    #[test]
    fn btf_section_is_read_checked_and_set_per_asset() {
        let c = Config::load(None).unwrap();
        assert_eq!((c.btf.max_depth, c.btf.max_materials, c.btf.irradiance, c.btf.linear_ldr), (3.0, 4, 3.0, false));
        let set = |v: serde_json::Value| c.with_overrides(v.as_object().unwrap());
        let own = set(serde_json::json!({"btf": {"linear_ldr": true, "max_materials": 2}})).unwrap();
        assert_eq!((own.btf.linear_ldr, own.btf.max_materials, own.btf.max_depth), (true, 2, 3.0));
        let bad = set(serde_json::json!({"btf": {"max_materials": 0}})).unwrap_err();
        assert!(format!("{bad:#}").contains("max_materials in 1…16"), "{bad:#}");
        let typo = set(serde_json::json!({"btf": {"max_depht": 2.0}})).unwrap_err();
        assert!(format!("{typo:#}").contains("max_depht"), "{typo:#}");
    }

    #[test]
    fn sizes() {
        assert_eq!(parse_bytes("512MiB").unwrap(), 512 << 20);
        assert_eq!(parse_bytes("1000").unwrap(), 1000);
        assert!(parse_bytes("lots").is_err());
        assert!(parse_bytes("3 parsecs").is_err());
    }
}
