//! Light-field packs on the command line: `jnd lightfield`, `jnd relight`
//! and `jnd gen reflectance-field` (docs/lightfield.md).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Args;
use serde_json::{json, Value};

use jnd_storage::hdr_image::{write_exr, write_png_rgb8, ExrPrecision};
use jnd_storage::lightfield_input::scan_folder;
use jnd_storage::lightfield_pack::Pack;
use jnd_texture::pack::{build, BuildOptions, TermCount};
use jnd_texture::reflectance_gen::{hemisphere_lights, Scene};
use jnd_texture::relight::WeightSource;
use jnd_texture::{tonemap, Transform};

use crate::config::{parse_bytes, Config};
use crate::rss::peak_rss_bytes;

#[derive(Args)]
pub struct LightfieldArgs {
    /// Folder of directional HDR images (.exr, .hdr, .png) with a *.jnd.json
    /// sidecar or NAME_t<θ>_p<φ> file names.
    pub input: PathBuf,
    /// Pack folder to create (NAME.lightfield; replaced atomically).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Number of terms (eigenimages) [default: lightfield.terms of the config].
    #[arg(long, conflicts_with = "rms")]
    pub terms: Option<usize>,
    /// Fewest terms whose PCA RMS in log space (≈ relative radiance error) is at most this.
    #[arg(long)]
    pub rms: Option<f64>,
    /// Compress radiance itself instead of its logarithm (for comparison).
    #[arg(long)]
    pub linear: bool,
    /// δ of ln(δ + m) [default: lightfield.delta of the config].
    #[arg(long)]
    pub delta: Option<f64>,
    /// Face size of the weight cube map [default: lightfield.cube_size].
    #[arg(long)]
    pub cube_size: Option<u32>,
    #[arg(long)]
    pub memory_budget: Option<String>,
    #[arg(long)]
    pub json: bool,
}

pub fn build_options(cfg: &Config, linear: bool, delta: Option<f64>, terms: Option<usize>, rms: Option<f64>, cube: Option<u32>, budget: u64) -> Result<BuildOptions> {
    let delta = delta.unwrap_or(cfg.lightfield.delta);
    if !(delta > 0.0 && delta.is_finite()) {
        bail!("--delta must be a positive number, got {delta}");
    }
    let transform = if linear || cfg.lightfield.transform == "linear" { Transform::Linear } else { Transform::Log { delta: delta as f32 } };
    let terms = match (terms, rms) {
        (_, Some(e)) if !(e > 0.0 && e.is_finite()) => bail!("--rms must be a positive number, got {e}"),
        (_, Some(e)) => TermCount::Rms(e),
        (Some(0), _) => bail!("--terms must be at least 1"),
        (Some(k), None) => TermCount::Fixed(k),
        (None, None) => TermCount::Fixed(cfg.lightfield.terms),
    };
    let cube_size = cube.unwrap_or(cfg.lightfield.cube_size);
    if cube_size == 0 || cube_size > 4096 {
        bail!("--cube-size must be between 1 and 4096");
    }
    Ok(BuildOptions { transform, terms, cube_size, memory_budget: Some(budget), error_lights: cfg.lightfield.error_lights })
}

pub fn lightfield(a: &LightfieldArgs, cfg: &Config) -> Result<Value> {
    let budget = match &a.memory_budget {
        Some(s) => parse_bytes(s)?,
        None => cfg.memory_budget_bytes()?,
    };
    let opts = build_options(cfg, a.linear, a.delta, a.terms, a.rms, a.cube_size, budget)?;
    let t = Instant::now();
    if !a.input.is_dir() {
        bail!("{}: not a folder of images", a.input.display());
    }
    let lights = scan_folder(&a.input)?;
    let task = crate::progress::Task::new(&a.input.display().to_string());
    let meta = build(&lights, &a.output, &opts, &task.counter())?;
    drop(task);
    let seconds = t.elapsed().as_secs_f64();
    for w in &meta.warnings {
        eprintln!("warning: {w}");
    }
    let input_bytes = lights.len() as u64 * meta.width as u64 * meta.height as u64 * 6;
    let output_bytes = dir_bytes(&a.output);
    eprintln!(
        "{} images {}×{} → {} terms in {:.2} s: tone-mapped RMS {:.2} (max {:.2}) levels, {} RMS {:.4}; {} bytes (1:{:.1} against 48 bpp) → {}",
        lights.len(), meta.width, meta.height, meta.terms, seconds, meta.error.tonemapped_rms, meta.error.tonemapped_rms_max,
        meta.transform, meta.error.decoded_rms, output_bytes, input_bytes as f64 / output_bytes.max(1) as f64, a.output.display()
    );
    Ok(json!({
        "images": lights.len(),
        "width": meta.width,
        "height": meta.height,
        "terms": meta.terms,
        "transform": meta.transform,
        "delta": meta.delta,
        "error": meta.error,
        "seconds": seconds,
        "stage_seconds": meta.seconds,
        "peak_rss_bytes": peak_rss_bytes(),
        "bytes": output_bytes,
        "compression_ratio_48bpp": input_bytes as f64 / output_bytes.max(1) as f64,
        "warnings": meta.warnings,
        "output": a.output,
    }))
}

fn dir_bytes(dir: &Path) -> u64 {
    std::fs::read_dir(dir).map(|r| r.filter_map(|e| e.ok()?.metadata().ok()).map(|m| m.len()).sum()).unwrap_or(0)
}

#[derive(Args)]
pub struct RelightArgs {
    /// A light-field pack folder.
    pub pack: PathBuf,
    /// Light direction x,y,z (need not be unit length).
    #[arg(long, value_parser = parse_direction)]
    pub light: [f32; 3],
    /// Output: .exr (linear HDR) or .png (tone-mapped: adaptive exposure, gamma 2.2).
    #[arg(short, long)]
    pub output: PathBuf,
    /// GPU use for the reconstruction [default: gpu of the config].
    #[arg(long, value_parser = ["auto", "off", "require"])]
    pub gpu: Option<String>,
    #[arg(long)]
    pub json: bool,
}

fn parse_direction(s: &str) -> Result<[f32; 3], String> {
    let [x, y, z] = crate::cmd_view::parse_point(s)?.map(|c| c as f32);
    if !([x, y, z].iter().all(|c| c.is_finite()) && x * x + y * y + z * z > 1e-12) {
        return Err(format!("{s}: expected three finite numbers x,y,z, not all zero"));
    }
    Ok([x, y, z])
}

pub fn relight(a: &RelightArgs, cfg: &Config) -> Result<Value> {
    let ext = a.output.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    if ext != "exr" && ext != "png" {
        bail!("{}: use .exr (HDR) or .png (tone-mapped)", a.output.display());
    }
    let t = Instant::now();
    let pack = Pack::read(&a.pack)?;
    let mode = jnd_gpu::GpuMode::parse(a.gpu.as_deref().unwrap_or(&cfg.gpu)).unwrap_or(jnd_gpu::GpuMode::Auto);
    let gpu = jnd_gpu::GpuContext::for_mode(mode)?;
    let r = jnd_texture::relight::relight(&pack, a.light, gpu.as_ref())?;
    let (w, h) = (pack.meta.width, pack.meta.height);
    if let Some(dir) = a.output.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    if ext == "exr" {
        write_exr(&a.output, w, h, &r.rgb, ExrPrecision::Float)?;
    } else {
        write_png_rgb8(&a.output, w, h, tonemap::to_srgb8(&r.rgb, tonemap::exposure(&r.rgb)))?;
    }
    let source = match r.source {
        WeightSource::Captured(j) => json!({"captured": pack.meta.lights[j].file}),
        WeightSource::Cube => json!("cube map"),
    };
    eprintln!(
        "relit {} ({} terms, {}×{}) for light {:?} on {} (weights from {}) in {:.3} s → {}",
        a.pack.display(), pack.meta.terms, w, h, a.light, r.device, source, t.elapsed().as_secs_f64(), a.output.display()
    );
    Ok(json!({"pack": a.pack, "light": a.light, "weights": source, "device": r.device, "seconds": t.elapsed().as_secs_f64(), "output": a.output}))
}

/// `jnd gen reflectance-field`: `lights` half-float EXRs and a sidecar.
pub fn gen_reflectance_field(output: &Path, lights: usize, size: (usize, usize), seed: u64) -> Result<Value> {
    if lights == 0 || lights > 100_000 {
        bail!("--lights must be between 1 and 100000");
    }
    let (w, h) = size;
    if w == 0 || h == 0 || (w * h) as u64 > jnd_storage::hdr_image::MAX_IMAGE_PIXELS {
        bail!("--size must be positive and at most {} pixels", jnd_storage::hdr_image::MAX_IMAGE_PIXELS);
    }
    let staged = jnd_storage::store::StagedDir::new(output)?;
    let scene = Scene::new(w, h, seed);
    let dirs = hemisphere_lights(lights);
    let task = crate::progress::Task::new(&output.display().to_string());
    let count = task.counter();
    let mut entries = Vec::with_capacity(lights);
    let (mut lo, mut hi) = (f32::INFINITY, 0f32);
    for (j, d) in dirs.iter().enumerate() {
        let img = scene.render(*d);
        for &v in &img {
            lo = lo.min(v);
            hi = hi.max(v);
        }
        let file = format!("light_{j:04}.exr");
        write_exr(&staged.path(&file), w as u32, h as u32, &img, ExrPrecision::Half)?;
        entries.push(json!({"file": file, "direction": d}));
        count("render", j + 1, lights);
    }
    let sidecar = json!({"lights": entries});
    jnd_storage::store::write_file_atomic(&staged.path("lights.jnd.json"), serde_json::to_string_pretty(&sidecar)?.as_bytes())?;
    staged.commit()?;
    drop(task);
    eprintln!("wrote {} ({lights} lights, {w}×{h}, radiance {lo:.2e} … {hi:.2e}, range {:.0}:1)", output.display(), hi / lo.max(f32::MIN_POSITIVE));
    Ok(json!({"kind": "reflectance-field", "lights": lights, "width": w, "height": h, "min": lo, "max": hi, "output": output}))
}

pub fn parse_size(s: &str) -> Result<(usize, usize), String> {
    let (a, b) = s.split_once(['x', 'X']).ok_or_else(|| format!("{s}: expected WxH"))?;
    Ok((a.trim().parse().map_err(|e| format!("{s}: {e}"))?, b.trim().parse().map_err(|e| format!("{s}: {e}"))?))
}
