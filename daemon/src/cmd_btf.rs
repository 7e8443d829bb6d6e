//! g-BRDF bundles on the command line (docs/gbrdf.md): `jnd btf` (BTF
//! folder → bundle), `jnd render` (a bundle under a light and a view),
//! `jnd gbrdf-check` (validate an edited bundle and re-render it) and
//! `jnd gen btf` (a BTF rendered from a generated bundle with known truth).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Args;
use serde_json::{json, Value};

use jnd_material::btf_data::BtfData;
use jnd_material::decompose::{decompose, DecomposeSettings};
use jnd_material::directions::{bonn_angles, direction};
use jnd_material::render_gpu::Renderer;
use jnd_storage::btf_input::{bonn_name, scan_btf};
use jnd_storage::gbrdf_bundle::{read_bundle, write_bundle, GBrdf};
use jnd_storage::gbrdf_gltf::{gltf_files, MaterialLobe};
use jnd_storage::hdr_image::{read_rgb_mapped, write_exr, write_png_rgb8, ExrPrecision};
use jnd_texture::tonemap;

use crate::config::{parse_bytes, Config};
use crate::rss::peak_rss_bytes;

#[derive(Args)]
pub struct BtfArgs {
    /// Folder (or .zip) of BTF images: Bonn names `tl<θ> pl<φ> tv<θ>
    /// pv<φ>.{jpg,png,exr}` or any names listed in a *.jnd.json sidecar.
    pub input: PathBuf,
    /// Bundle folder to create (NAME.gbrdf; replaced atomically).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Deepest meso-structure hypothesis, texels below the top [default:
    /// btf.max_depth of the config].
    #[arg(long)]
    pub max_depth: Option<f64>,
    /// Most basis materials to consider [default: btf.max_materials].
    #[arg(long)]
    pub max_materials: Option<usize>,
    /// L_i of the capture: the radiance a white diffuse texel lit head-on
    /// reflects is L_i/π [default: btf.irradiance].
    #[arg(long)]
    pub irradiance: Option<f64>,
    #[arg(long)]
    pub memory_budget: Option<String>,
    /// GPU use for the error report's renders [default: gpu of the config].
    #[arg(long, value_parser = ["auto", "off", "require"])]
    pub gpu: Option<String>,
    #[arg(long)]
    pub json: bool,
}

fn angles_arg(s: &str) -> Result<(f64, f64), String> {
    let (t, p) = s.split_once(',').ok_or_else(|| format!("{s}: expected θ,φ in degrees"))?;
    let t: f64 = t.trim().parse().map_err(|e| format!("{s}: {e}"))?;
    let p: f64 = p.trim().parse().map_err(|e| format!("{s}: {e}"))?;
    if !(0.0..90.0).contains(&t) || !p.is_finite() {
        return Err(format!("{s}: θ must lie in [0, 90)"));
    }
    Ok((t, p))
}

#[derive(Args)]
pub struct RenderArgs {
    /// A g-BRDF bundle folder.
    pub bundle: PathBuf,
    /// Light direction θ,φ in degrees (θ from the normal).
    #[arg(long, value_parser = angles_arg, default_value = "45,0")]
    pub light: (f64, f64),
    /// View direction θ,φ in degrees.
    #[arg(long, value_parser = angles_arg, default_value = "0,0")]
    pub view: (f64, f64),
    /// .png (tone-mapped) or .exr (radiance).
    #[arg(short, long)]
    pub output: PathBuf,
    /// GPU use [default: gpu of the config].
    #[arg(long, value_parser = ["auto", "off", "require"])]
    pub gpu: Option<String>,
    #[arg(long)]
    pub json: bool,
}

#[derive(Args)]
pub struct CheckArgs {
    /// A g-BRDF bundle folder (an edited one, say).
    pub bundle: PathBuf,
    /// Also re-render the preview to this .png.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
}

/// The device g-BRDF renders run on: `flag` (else the config's `gpu`);
/// `auto` leaves out software adapters, on which the CPU twin is faster
/// (docs/gbrdf.md).
pub fn render_device(flag: Option<&str>, cfg: &Config) -> Result<Option<jnd_gpu::GpuContext>> {
    Ok(jnd_gpu::GpuContext::for_mode_hardware(gpu_mode(flag, cfg))?)
}

/// The GPU mode `flag` names, else the config's.
fn gpu_mode(flag: Option<&str>, cfg: &Config) -> jnd_gpu::GpuMode {
    jnd_gpu::GpuMode::parse(flag.unwrap_or(&cfg.gpu)).unwrap_or(jnd_gpu::GpuMode::Auto)
}

/// A renderer of `g` on `gpu`, falling back to the CPU twin (with a
/// warning) when the bundle does not fit the device, unless the GPU is
/// required.
fn renderer<'a>(g: &'a GBrdf, gpu: Option<&'a jnd_gpu::GpuContext>, required: bool) -> Result<Renderer<'a>> {
    if required {
        return Ok(Renderer::new(g, gpu)?);
    }
    let (r, refused) = Renderer::new_or_cpu(g, gpu);
    if let Some(e) = refused {
        tracing::warn!("rendering on the CPU: {e}");
    }
    Ok(r)
}

/// Linear HDR image of the bundle for (light, view), tone-mapped to sRGB 8 bits.
fn preview(r: &Renderer, light: (f64, f64), view: (f64, f64)) -> Result<(Vec<f32>, Vec<u8>)> {
    let img = r.render(direction(light.0, light.1), direction(view.0, view.1))?;
    let png = tonemap::to_srgb8(&img, tonemap::exposure(&img));
    Ok((img, png))
}

fn png_bytes(w: u32, h: u32, rgb: Vec<u8>) -> Result<Vec<u8>> {
    let img = image::RgbImage::from_raw(w, h, rgb).context("preview size")?;
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).context("encoding the preview")?;
    Ok(out.into_inner())
}

/// Write `g` as the bundle `dir` with its `preview.png` and its glTF
/// approximation (`material.gltf` and textures).
pub fn write_with_preview(dir: &Path, g: &GBrdf) -> Result<()> {
    let (_, png) = preview(&Renderer::new(g, None)?, (45.0, 0.0), (0.0, 0.0))?;
    let mut extra = vec![("preview.png".to_string(), png_bytes(g.width, g.height, png)?)];
    let normals = jnd_material::render::sobel_normals(g.width as usize, g.height as usize, |k| g.height_at(k) as f64);
    let lobes: Vec<MaterialLobe> = g
        .ndfs
        .iter()
        .map(|v| {
            let ndf = jnd_material::parabolic_ndf::ParabolicNdf { size: g.ndf_size as usize, values: v.iter().map(|c| c.map(|x| x as f64)).collect() };
            let l = jnd_material::gltf_approximation::approximate(&ndf, g.ndf_measured_deg as f64);
            MaterialLobe { roughness: l.roughness as f32, anisotropy: l.anisotropy as f32, direction: l.direction as f32 }
        })
        .collect();
    extra.extend(gltf_files(g, &normals, &lobes)?);
    write_bundle(dir, g, &extra)?;
    Ok(())
}

/// Load a scanned BTF folder (or zip), linearized, within `budget` bytes;
/// 8-bit images are taken as linear when `linear_ldr` and no sidecar says
/// otherwise. A zip is unpacked into a scratch folder under `scratch`
/// (beside the output, not a RAM-backed /tmp), removed afterwards.
pub fn load_btf(path: &Path, budget: u64, linear_ldr: bool, scratch: &Path) -> Result<(BtfData, Value)> {
    // At most the budget's bytes are unpacked: the images decode to more
    // than they take packed. Errors name the archive's entries.
    let unpacked = if jnd_storage::btf_zip::is_zip(path) {
        std::fs::create_dir_all(scratch).with_context(|| format!("creating {}", scratch.display()))?;
        let t = tempfile::Builder::new().prefix(".jnd-btf-").tempdir_in(scratch).with_context(|| format!("a scratch folder for the zip's images in {}", scratch.display()))?;
        jnd_storage::btf_zip::unpack_btf_zip(path, t.path(), budget)?;
        Some(t)
    } else {
        None
    };
    let dir = unpacked.as_ref().map_or(path, |t| t.path());
    let named = |e: jnd_storage::error::ImportError| match &unpacked {
        Some(t) => jnd_storage::btf_zip::named_in_archive(path, t.path(), e),
        None => e,
    };
    let input = scan_btf(dir).map_err(named)?;
    let (w, h) = (input.width as usize, input.height as usize);
    let need = BtfData::bytes_for(w, h, input.images.len());
    if input.reciprocal_pairs() == 0 {
        bail!("{}: no reciprocal pairs (an image whose light and view are another's view and light); the meso-structure needs them", path.display());
    }
    let dirs: Vec<([f64; 3], [f64; 3])> = input.images.iter().map(|im| (direction(im.light.0, im.light.1), direction(im.view.0, im.view.1))).collect();
    let linear = input.linear.unwrap_or(linear_ldr);
    // Decoded in batches straight into the texel-major BTF: in memory when
    // it takes at most half the budget (the rest is the decomposition's),
    // else in a mapped scratch file beside the output, its pages released
    // as the resident set nears the budget.
    let decode = |i: usize| -> Result<Vec<f32>, jnd_storage::error::ImportError> {
        let im = &input.images[i];
        let info = jnd_storage::hdr_image::probe_image(&im.path)?;
        if info.samples() != w * h * 3 {
            use jnd_storage::error::{ImportError, ImportErrorKind, Location};
            return Err(ImportError::new(&im.path, Location::File, ImportErrorKind::Syntax(format!("{}×{} pixels, the others {w}×{h}", info.width, info.height))));
        }
        let mut out = vec![0f32; info.samples()];
        // 8-bit images are linearized by the reader; "linear": true in the
        // sidecar undoes that (the values are linear already).
        if !info.hdr && linear {
            read_rgb_mapped(&im.path, &info, &mut out, linear_again)?;
        } else {
            read_rgb_mapped(&im.path, &info, &mut out, |v| v)?;
        }
        Ok(out)
    };
    let btf = if need <= budget / 2 {
        BtfData::from_images(w, h, dirs, decode).map_err(named)?
    } else {
        std::fs::create_dir_all(scratch).with_context(|| format!("creating {}", scratch.display()))?;
        tracing::info!("{}: {} MiB decoded, over half the memory budget of {} MiB: decomposing out of core from a mapped file in {}", path.display(), need >> 20, budget >> 20, scratch.display());
        BtfData::from_images_mapped(w, h, dirs, scratch, budget, |i| decode(i).map_err(|e| anyhow::Error::from(named(e))))?
    };
    let summary = json!({"images": input.images.len(), "width": w, "height": h, "ldr": input.ldr, "linear": linear, "reciprocal_images": input.reciprocal_pairs()});
    Ok((btf, summary))
}

/// The sRGB encoding again (for 8-bit images declared linear).
fn linear_again(v: f32) -> f32 {
    if v <= 0.003_130_8 { 12.92 * v } else { 1.055 * v.powf(1.0 / 2.4) - 0.055 }
}

pub fn btf(a: &BtfArgs, cfg: &Config) -> Result<Value> {
    let t = Instant::now();
    let budget = match &a.memory_budget {
        Some(s) => parse_bytes(s)?,
        None => cfg.memory_budget_bytes()?,
    };
    let mut b = cfg.btf.clone();
    b.max_depth = a.max_depth.unwrap_or(b.max_depth);
    b.max_materials = a.max_materials.unwrap_or(b.max_materials);
    b.irradiance = a.irradiance.unwrap_or(b.irradiance);
    b.check().context("--max-depth, --max-materials, --irradiance")?;
    let gpu = render_device(a.gpu.as_deref(), cfg)?;
    let scratch = a.output.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let (data, summary) = load_btf(&a.input, budget, b.linear_ldr, scratch)?;
    let read_s = t.elapsed().as_secs_f64();
    let task = crate::progress::Task::new(&a.input.display().to_string());
    let stage = task.counter();
    let (g, report) = decompose(&data, &decompose_settings(&b), b.irradiance, gpu.as_ref(), &|what| stage(what, 0, 1))?;
    drop(task);
    write_with_preview(&a.output, &g)?;
    eprintln!(
        "{}: {} images {}×{} → {} ({} materials, RMS ΔE00 {:.2} JND) in {:.1} s",
        a.input.display(), data.images(), g.width, g.height, a.output.display(), report.materials, report.rms_jnd, t.elapsed().as_secs_f64()
    );
    Ok(json!({"input": summary, "output": a.output, "read_seconds": read_s, "report": report, "seconds": t.elapsed().as_secs_f64(), "peak_rss_bytes": peak_rss_bytes()}))
}

/// The decomposition's settings from `[btf]`.
pub fn decompose_settings(b: &crate::config::BtfConfig) -> DecomposeSettings {
    let mut s = DecomposeSettings::default();
    s.meso.depth.max_depth = b.max_depth;
    s.clusters.max_clusters = b.max_materials;
    s
}

pub fn render(a: &RenderArgs, cfg: &Config) -> Result<Value> {
    let ext = a.output.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    if ext != "exr" && ext != "png" {
        bail!("{}: use .png (tone-mapped) or .exr (radiance)", a.output.display());
    }
    let t = Instant::now();
    let g = read_bundle(&a.bundle)?;
    let gpu = render_device(a.gpu.as_deref(), cfg)?;
    let r = renderer(&g, gpu.as_ref(), gpu_mode(a.gpu.as_deref(), cfg) == jnd_gpu::GpuMode::Require)?;
    let (img, png) = preview(&r, a.light, a.view)?;
    if let Some(dir) = a.output.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    if ext == "exr" {
        write_exr(&a.output, g.width, g.height, &img, ExrPrecision::Float)?;
    } else {
        write_png_rgb8(&a.output, g.width, g.height, png)?;
    }
    eprintln!("rendered {} for light {:?}, view {:?} on {} in {:.3} s → {}", a.bundle.display(), a.light, a.view, r.device(), t.elapsed().as_secs_f64(), a.output.display());
    Ok(json!({"bundle": a.bundle, "light": a.light, "view": a.view, "output": a.output, "device": r.device(), "seconds": t.elapsed().as_secs_f64()}))
}

pub fn check(a: &CheckArgs) -> Result<Value> {
    let g = read_bundle(&a.bundle)?;
    let mut out = json!({"bundle": a.bundle, "valid": true, "width": g.width, "height": g.height, "materials": g.names, "depth_range": g.depth_range});
    if let Some(path) = &a.output {
        let (_, png) = preview(&Renderer::new(&g, None)?, (45.0, 0.0), (0.0, 0.0))?;
        write_png_rgb8(path, g.width, g.height, png)?;
        out["preview"] = json!(path);
    }
    eprintln!("{}: valid ({}×{}, {} materials)", a.bundle.display(), g.width, g.height, g.materials());
    Ok(out)
}

/// `jnd gen btf`: the Bonn-named half-float EXRs of a generated bundle for
/// every pair of the Bonn directions up to `max_theta`, and the bundle
/// itself as `truth.gbrdf/` beside them.
pub fn gen_btf(output: &Path, size: (usize, usize), seed: u64, max_theta: f64, cfg: &Config) -> Result<Value> {
    let (w, h) = size;
    if w < 8 || h < 8 || w * h > 1 << 22 {
        bail!("--size must be at least 8×8 and at most 4 Mpixel");
    }
    let g = jnd_material::synthetic::synthetic_gbrdf(w as u32, h as u32, seed);
    let angles: Vec<(f64, f64)> = bonn_angles().into_iter().filter(|a| a.0 <= max_theta).collect();
    let staged = jnd_storage::store::StagedDir::new(output)?;
    let gpu = render_device(None, cfg)?;
    let scene = renderer(&g, gpu.as_ref(), gpu_mode(None, cfg) == jnd_gpu::GpuMode::Require)?;
    let task = crate::progress::Task::new(&output.display().to_string());
    let count = task.counter();
    let total = angles.len() * angles.len();
    let mut done = 0;
    for &l in &angles {
        for &v in &angles {
            let img = scene.render(direction(l.0, l.1), direction(v.0, v.1))?;
            write_exr(&staged.path(&bonn_name(l, v, "exr")), w as u32, h as u32, &img, ExrPrecision::Half)?;
            done += 1;
            count("render", done, total);
        }
    }
    drop(task);
    write_bundle(&staged.path("truth.gbrdf"), &g, &[])?;
    staged.commit()?;
    eprintln!("wrote {} ({total} images of {w}×{h}, {} directions up to θ = {max_theta}°; truth in truth.gbrdf/)", output.display(), angles.len());
    Ok(json!({"kind": "btf", "images": total, "directions": angles.len(), "width": w, "height": h, "output": output}))
}
