//! Progressive meshes on the command line: `jnd simplify`, `jnd extract`,
//! and the `.jpm` part of `jnd stats`.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Args;
use serde_json::{json, Value};

use jnd_mesh::hausdorff;
use jnd_mesh::perceptual::global_masking::{global_masking, SurfaceColour};
use jnd_mesh::perceptual::texture::Texture;
use jnd_mesh::perceptual::gbrdf::GBrdfMaterials;
use jnd_mesh::perceptual::reflectance::{Material, Shading};
use jnd_mesh::perceptual::PerceptualModel;
use jnd_mesh::simplify::{simplify as run_simplify, SimplifyOptions};
use jnd_mesh::wedges::Wedges;
use jnd_storage::jpm::{AttributeLayout, JpmReader, ProgressiveMesh, Refined, DEFAULT_PAGE_BYTES};
use jnd_storage::store::bbox_diagonal;
use jnd_storage::MeshStore;

use crate::cmd::{open_or_import, write_mesh_file, BadInput};
use crate::config::{parse_bytes, Config};
use crate::rss::peak_rss_bytes;

#[derive(Args)]
pub struct SimplifyArgs {
    /// Mesh file or store directory.
    pub input: PathBuf,
    /// Output .jpm.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Keep the symmetric Hausdorff distance within E × bounding-box
    /// diagonal (tracked over dense samples; see docs/simplification.md).
    #[arg(long)]
    pub error: Option<f64>,
    /// Stop at this many base triangles.
    #[arg(long)]
    pub triangles: Option<usize>,
    /// What orders collapses and fills each split's distance: "perceptual"
    /// (just-noticeable distance from material and local frames, or the
    /// geometric-projection bound when larger) or "geometric" (the
    /// deviation's 1/30° distance). Default: `simplify.metric` of the config.
    #[arg(long, value_parser = ["perceptual", "geometric"])]
    pub metric: Option<String>,
    /// Also measure the symmetric Hausdorff distance between input and base
    /// mesh by dense sampling (slow on very large meshes).
    #[arg(long)]
    pub measure: bool,
    /// Simplify positions only: drop normals, uv and colours instead of
    /// keeping their seams and merging their values.
    #[arg(long)]
    pub no_attributes: bool,
    /// Keep every boundary loop open, down to three edges each, instead of
    /// letting one shrunk to three edges close (the Euler characteristic
    /// of every piece is kept). Default: `simplify.close_holes` of the
    /// config.
    #[arg(long)]
    pub keep_holes: bool,
    /// A g-BRDF bundle folder (`jnd btf`) the mesh is made of, laid over
    /// it by its texture coordinates, for the perceptual metric. Default:
    /// `perceptual.gbrdf` of the config.
    #[arg(long)]
    pub gbrdf: Option<PathBuf>,
    #[arg(long)]
    pub memory_budget: Option<String>,
    #[arg(long)]
    pub json: bool,
}

pub fn simplify(a: &SimplifyArgs, cfg: &Config) -> Result<Value> {
    if let Some(e) = a.error {
        if !(e >= 0.0 && e.is_finite()) {
            bail!("--error must be a non-negative fraction of the bounding-box diagonal, got {e}");
        }
    }
    let budget = match &a.memory_budget {
        Some(s) => parse_bytes(s)?,
        None => cfg.memory_budget_bytes()?,
    };
    let metric = a.metric.clone().unwrap_or_else(|| cfg.simplify.metric.clone());
    let with_bundle;
    let cfg = match &a.gbrdf {
        Some(_) if metric != "perceptual" => bail!("--gbrdf is read by the perceptual metric only (--metric {metric} was chosen)"),
        Some(dir) => {
            let dir = std::path::absolute(dir).with_context(|| format!("--gbrdf {}", dir.display()))?;
            let mut c = cfg.clone();
            c.perceptual.gbrdf = dir.to_str().with_context(|| format!("--gbrdf {}: not a UTF-8 path", dir.display()))?.to_string();
            with_bundle = c;
            &with_bundle
        }
        None => cfg,
    };
    let t = Instant::now();
    let (store, _tmp) = open_or_import(&a.input, budget)?;
    let (pos, tris) = (store.positions(), store.triangles());
    let diag = bbox_diagonal(store.meta.bbox);
    let request = SimplifyRequest { error: a.error, triangles: a.triangles.unwrap_or(0), attributes: !a.no_attributes, perceptual: metric == "perceptual", close_holes: cfg.simplify.close_holes && !a.keep_holes };
    let (pm, attributes) = simplify_store(&store, &request, cfg, budget, &a.output)?;
    let seconds = t.elapsed().as_secs_f64();
    let error_bound = pm.error;
    let measured = a.measure.then(|| {
        let d = hausdorff::symmetric(pos, tris, &pm.base_positions, &pm.base_triangles);
        json!({"max": d.max, "mean": d.mean, "rms": d.rms, "max_fraction_of_diagonal": d.max / diag, "samples": d.samples})
    });
    eprintln!(
        "simplified {}: {} → {} base triangles, {} splits, {} {:.3e} ({:.4} % of the diagonal) in {:.2} s → {}",
        a.input.display(), tris.len(), pm.base_triangles.len(), pm.collapses,
        if a.error.is_some() { "Hausdorff bound" } else { "error estimate" },
        error_bound, 100.0 * error_bound / diag.max(1e-300), seconds, a.output.display()
    );
    Ok(json!({
        "input_triangles": tris.len(),
        "output_triangles": pm.base_triangles.len(),
        "splits": pm.collapses,
        "seconds": seconds,
        "peak_rss_bytes": peak_rss_bytes(),
        // With --error the tracked bound (docs/simplification.md) holds over
        // the samples; without it only the quadric estimate exists.
        "hausdorff_bound": if a.error.is_some() { json!(error_bound) } else { Value::Null },
        "error_estimate": if a.error.is_some() { Value::Null } else { json!(error_bound) },
        "hausdorff_measured": measured,
        "metric": metric,
        "perceptual_device": pm.perceptual_device,
        "perceptual_tests": pm.perceptual_counts,
        "perceptual_gbrdf": pm.perceptual_gbrdf,
        "attributes": attributes,
        "output": a.output,
    }))
}

fn attribute_names(layout: AttributeLayout) -> Vec<&'static str> {
    [(AttributeLayout::NORMAL, "normal"), (AttributeLayout::UV, "uv"), (AttributeLayout::COLOR, "color")].into_iter().filter(|&(f, _)| layout.has(f)).map(|(_, n)| n).collect()
}

/// What to make of a store.
pub struct SimplifyRequest {
    /// The Hausdorff bound, a fraction of the diagonal; `None`: the estimate only.
    pub error: Option<f64>,
    /// Stop at this many base triangles (0: as far as topology allows; at
    /// or above the input's, no splits).
    pub triangles: usize,
    /// Keep attributes when present.
    pub attributes: bool,
    /// The perceptual metric (`[perceptual]` of the config), else geometric.
    pub perceptual: bool,
    /// Boundary loops shrunk to three edges may close.
    pub close_holes: bool,
}

/// A store to a `.jpm` at `output` within `budget`. Also the names of the
/// attributes kept.
pub fn simplify_store(store: &MeshStore, request: &SimplifyRequest, cfg: &Config, budget: u64, output: &Path) -> Result<(Simplified, Vec<&'static str>)> {
    let wedges = if request.attributes { Wedges::from_store(store) } else { None };
    let model = if request.perceptual { Some(perceptual_model(store, wedges.as_ref(), cfg)?) } else { None };
    let opts = SimplifyOptions {
        target_triangles: request.triangles,
        max_error: request.error.map_or(f64::INFINITY, |e| e * bbox_diagonal(store.meta.bbox)),
        memory_budget: Some(budget),
        visual: model.as_ref(),
        double_buffered: cfg.perceptual.double_buffer,
        close_holes: request.close_holes,
        ..SimplifyOptions::default()
    };
    let names = wedges.as_ref().map_or(vec![], |w| attribute_names(w.layout));
    let mut pm = simplify_to_jpm(store.positions(), store.triangles(), store.meta.bbox, &opts, wedges.as_ref(), output, Some(&|| store.release()))?;
    pm.perceptual_device = model.as_ref().map(|m| m.device());
    pm.perceptual_counts = model.as_ref().map(|m| m.counts());
    pm.perceptual_gbrdf = model.as_ref().and_then(|_| gbrdf_dir(store, cfg));
    Ok((pm, names))
}

/// The perceptual model for a store: the config's sampling and display,
/// the store's materials (glTF metallic-roughness factors), or the
/// g-BRDF bundle of `perceptual.gbrdf` laid over the mesh by its uv
/// (`load_gbrdf`), global masking from renders with the vertex colours of
/// `wedges` and the diffuse textures (the bundle's c_d map with a bundle),
/// and the GPU when `gpu` allows one that is not a software rasterizer (on
/// llvmpipe the CPU twin is faster).
pub fn perceptual_model(store: &MeshStore, wedges: Option<&Wedges>, cfg: &Config) -> Result<PerceptualModel> {
    let p = &cfg.perceptual;
    let fallback = Material { base_colour: [1.0; 3], metallic: p.metallic, roughness: p.roughness, anisotropy: 0.0 };
    let mut materials: Vec<Material> = store
        .meta
        .materials
        .iter()
        .map(|m| Material {
            base_colour: m.base_color.map_or([1.0; 3], |c| [c[0] as f64, c[1] as f64, c[2] as f64]),
            metallic: m.metallic.map_or(p.metallic, f64::from),
            roughness: m.roughness.map_or(p.roughness, f64::from),
            anisotropy: 0.0,
        })
        .collect();
    if materials.is_empty() {
        materials.push(fallback);
    }
    // The bundle reads texture coordinates even where the output drops them.
    let own_wedges = match (wedges, p.gbrdf.is_empty()) {
        (None, false) => Wedges::from_store(store),
        _ => None,
    };
    let wedges = wedges.or(own_wedges.as_ref());
    // Diffuse textures, sampled per pixel in the masking renders where the
    // mesh has uv (without a bundle, whose c_d map takes their place).
    let textures = if p.masking_views > 0 && p.gbrdf.is_empty() { diffuse_textures(store) } else { Vec::new() };
    let uv_at = wedges.and_then(|w| w.layout.uv_at().map(|at| (w, at)));
    let corner_uv: Vec<[[f32; 2]; 3]> = match uv_at {
        Some((w, at)) if !p.gbrdf.is_empty() || textures.iter().any(Option::is_some) => w.corners.iter().map(|c| c.map(|x| { let v = w.value(x); [v[at], v[at + 1]] })).collect(),
        _ => Vec::new(),
    };
    let gbrdf = load_gbrdf(store, &corner_uv, cfg)?;
    // A vertex takes the material of its first triangle (of its first
    // corner's texel with a bundle, and that texel's c_d as its tint).
    let vertex_material = match (&gbrdf, store.triangle_materials()) {
        (Some((_, vm, _)), _) => vm.clone(),
        (None, Some(tm)) if materials.len() > 1 => {
            let mut vm = vec![u32::MAX; store.positions().len()];
            for (t, tri) in store.triangles().iter().enumerate() {
                for &v in tri {
                    if vm[v as usize] == u32::MAX {
                        vm[v as usize] = tm[t];
                    }
                }
            }
            vm.iter_mut().filter(|m| **m == u32::MAX).for_each(|m| *m = 0);
            vm
        }
        _ => Vec::new(),
    };
    let mode = jnd_gpu::GpuMode::parse(&cfg.gpu).unwrap_or(jnd_gpu::GpuMode::Auto);
    let gpu = jnd_gpu::GpuContext::for_mode_hardware(mode)?;
    let mut settings = cfg.perceptual_settings(materials);
    settings.gbrdf = gbrdf.as_ref().map(|(g, _, _)| g.clone());
    let mut model = PerceptualModel::new(settings, vertex_material.clone(), gpu);
    if let Some((_, _, tint)) = &gbrdf {
        model.set_tint(tint.clone());
    }
    if p.masking_views > 0 {
        let t = Instant::now();
        // Per-vertex colour (of its first corner's wedge) times its
        // material's base colour (a bundle's c_d comes by texture).
        let colour_at = wedges.and_then(|w| w.layout.color_at().map(|at| (w, at)));
        // The first material's reflectance, white: the colours carry its base.
        let surface = Material { base_colour: [1.0; 3], ..model.settings.materials[0] };
        let mut colours = vec![[1.0f32; 3]; store.positions().len()];
        if let Some((w, at)) = colour_at {
            for (t, tri) in store.triangles().iter().enumerate().rev() {
                for (k, &v) in tri.iter().enumerate() {
                    let x = w.value(w.corners[t][k]);
                    colours[v as usize] = [x[at], x[at + 1], x[at + 2]];
                }
            }
        }
        let (shading, textures, corner_uv) = match &gbrdf {
            Some((g, _, _)) => {
                let scaled = corner_uv.iter().map(|c| c.map(|uv| uv.map(|x| (x as f64 * g.uv_scale) as f32))).collect();
                (model.shading(g.most_common()), vec![Some(g.diffuse_texture())], scaled)
            }
            None => {
                for (v, c) in colours.iter_mut().enumerate() {
                    let base = model.settings.materials[vertex_material.get(v).copied().unwrap_or(0) as usize].base_colour;
                    *c = [0, 1, 2].map(|k| c[k] * base[k] as f32);
                }
                (Shading::MetallicRoughness(&surface), textures, corner_uv)
            }
        };
        let colour = if corner_uv.is_empty() {
            SurfaceColour::PerVertex(&colours)
        } else {
            SurfaceColour::Textured { uv: &corner_uv, material: if gbrdf.is_some() { None } else { store.triangle_materials() }, textures: &textures, tint: &colours }
        };
        let field = global_masking(store.positions(), store.triangles(), colour, shading, p.peak_luminance, p.masking_views, p.masking_resolution);
        crate::progress::stage(format_args!(
            "perceptual: global masking from {} renders of {}²{} in {:.2} s",
            p.masking_views, p.masking_resolution, if corner_uv.is_empty() { "" } else if gbrdf.is_some() { " with the g-BRDF's diffuse map" } else { " with diffuse textures" }, t.elapsed().as_secs_f64()
        ));
        model.set_masking(field);
    }
    Ok(model)
}

/// The folder `perceptual.gbrdf` names for `store` (relative to the mesh's
/// folder); `None` when it names none.
fn gbrdf_dir(store: &MeshStore, cfg: &Config) -> Option<PathBuf> {
    let g = &cfg.perceptual.gbrdf;
    (!g.is_empty()).then(|| source_folder(store).join(g))
}

/// The folder of the mesh file a store was imported from, where the files
/// its materials and settings name are looked up.
fn source_folder(store: &MeshStore) -> PathBuf {
    Path::new(&store.meta.source).parent().map(Path::to_path_buf).unwrap_or_default()
}

/// The bundle of `perceptual.gbrdf` (relative to the mesh's folder) laid
/// over the mesh by `corner_uv`, with each vertex's basis material and
/// tint (c_d) from its first corner's texel; `None` when no bundle is set.
/// A bundle that does not read, or a mesh without texture coordinates, is
/// an error naming both.
fn load_gbrdf(store: &MeshStore, corner_uv: &[[[f32; 2]; 3]], cfg: &Config) -> Result<Option<(Arc<GBrdfMaterials>, Vec<u32>, Vec<[f32; 3]>)>> {
    let p = &cfg.perceptual;
    let Some(dir) = gbrdf_dir(store, cfg) else { return Ok(None) };
    if corner_uv.is_empty() {
        return Err(BadInput(format!("{}: the g-BRDF bundle {} is laid over the mesh by its texture coordinates, and the mesh has none", store.meta.source, dir.display())).into());
    }
    let t = Instant::now();
    let bundle = jnd_storage::gbrdf_bundle::read_bundle(&dir).with_context(|| format!("reading the g-BRDF bundle for {}", store.meta.source))?;
    let g = GBrdfMaterials::from_bundle(&bundle, p.gbrdf_uv_scale);
    let n = store.positions().len();
    let (mut material, mut tint) = (vec![0u32; n], vec![[1.0f32; 3]; n]);
    for (tri, uv) in store.triangles().iter().zip(corner_uv).rev() {
        for (&v, &c) in tri.iter().zip(uv) {
            (material[v as usize], tint[v as usize]) = g.at(c);
        }
    }
    crate::progress::stage(format_args!(
        "perceptual: g-BRDF {} ({}×{} texels, materials {}) laid over the mesh in {:.2} s",
        dir.display(), g.width, g.height, g.basis.iter().map(|b| b.name.as_str()).collect::<Vec<_>>().join(", "), t.elapsed().as_secs_f64()
    ));
    Ok(Some((Arc::new(g), material, tint)))
}

/// The store's materials' diffuse textures, decoded (PNG, EXR or HDR files
/// beside the source, as its materials name them); one that is missing or
/// does not decode is left out with a warning, never an error.
fn diffuse_textures(store: &MeshStore) -> Vec<Option<Texture>> {
    let dir = source_folder(store);
    store
        .meta
        .materials
        .iter()
        .map(|m| {
            let name = m.diffuse_texture.as_ref()?;
            let path = dir.join(name);
            match jnd_storage::hdr_image::read_rgb(&path) {
                Ok((info, rgb, _)) => Some(Texture { width: info.width as usize, height: info.height as usize, rgb }),
                Err(e) => {
                    crate::progress::stage(format_args!("perceptual: texture {} of material {:?} not used: {e}", path.display(), m.name));
                    None
                }
            }
        })
        .collect()
}

/// What `simplify_to_jpm` made.
pub struct Simplified {
    pub collapses: usize,
    /// The largest error of any collapse (0 without collapses): the bound,
    /// or estimate, for the base mesh.
    pub error: f64,
    pub base_positions: Vec<[f32; 3]>,
    pub base_triangles: Vec<[u32; 3]>,
    /// Where the perceptual test ran ("CPU" or the adapter); `None`: geometric.
    pub perceptual_device: Option<String>,
    pub perceptual_counts: Option<jnd_mesh::perceptual::PerceptualCounts>,
    /// The g-BRDF bundle the perceptual test read, if any.
    pub perceptual_gbrdf: Option<PathBuf>,
}

/// Simplify, number the progressive mesh and write it to `output`,
/// streaming; the scratch state (collapse queue, mesh, log) lives in a
/// folder beside the output while this runs.
/// `release_input` drops the input's mapped pages (under a memory budget).
pub fn simplify_to_jpm(pos: &[[f32; 3]], tris: &[[u32; 3]], bbox: [[f32; 3]; 2], opts: &SimplifyOptions, wedges: Option<&Wedges>, output: &Path, release_input: Option<&dyn Fn()>) -> Result<Simplified> {
    let out_dir = match output.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&out_dir).with_context(|| format!("creating {}", out_dir.display()))?;
    let scratch = tempfile::Builder::new().prefix(".jnd-simplify-").tempdir_in(&out_dir)?;
    crate::progress::stage(format_args!("simplifying {} triangles{}", tris.len(), if opts.max_error.is_finite() { " (tracking the Hausdorff bound)" } else { "" }));
    let t = Instant::now();
    let r = run_simplify(pos, tris, bbox, opts, wedges, scratch.path())?;
    let collapse_s = t.elapsed().as_secs_f64();
    if opts.memory_budget.is_some() {
        r.release();
        release_input.inspect(|f| f());
    }
    let t = Instant::now();
    let numbered = jnd_mesh::progressive::number(pos, tris, &r, bbox, scratch.path(), opts.memory_budget)?;
    let number_s = t.elapsed().as_secs_f64();
    if opts.memory_budget.is_some() {
        numbered.release();
    }
    let t = Instant::now();
    numbered.write(output, DEFAULT_PAGE_BYTES)?;
    let write_s = t.elapsed().as_secs_f64();
    crate::progress::stage(format_args!("simplify: {} collapses in {collapse_s:.2} s, split order and numbering {number_s:.2} s, .jpm written in {write_s:.2} s", r.collapses.len()));
    Ok(Simplified {
        collapses: r.collapses.len(),
        error: r.largest_error,
        base_positions: numbered.base_positions.clone(),
        base_triangles: numbered.base_triangles.clone(),
        perceptual_device: None,
        perceptual_counts: None,
        perceptual_gbrdf: None,
    })
}

#[derive(Args)]
pub struct ExtractArgs {
    /// A .jpm file.
    pub input: PathBuf,
    /// Output .ply, .obj, .off or .glb.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Refine until at least N triangles.
    #[arg(long, conflicts_with_all = ["error", "distance"])]
    pub triangles: Option<usize>,
    /// Refine until the error is at most E × bounding-box diagonal.
    #[arg(long, conflicts_with = "distance")]
    pub error: Option<f64>,
    /// Refine for a viewer at distance D (object units): every split whose
    /// split distance is at least D.
    #[arg(long)]
    pub distance: Option<f64>,
    #[arg(long)]
    pub json: bool,
}

pub fn extract(a: &ExtractArgs) -> Result<Value> {
    let bytes = std::fs::read(&a.input).with_context(|| format!("reading {}", a.input.display()))?;
    let reader = JpmReader::new(&bytes).with_context(|| format!("{}", a.input.display()))?;
    let pm = reader.read_all().with_context(|| format!("{}", a.input.display()))?;
    let diag = bbox_diagonal(pm.bbox);
    // By error or distance: the splits wanted and everything they need
    // (a closed set, applied in file order), as the streaming client
    // refines for a viewer at a uniform distance.
    let wanted: Option<Vec<u32>> = match (a.error, a.distance) {
        (Some(e), _) => Some(pm.splits.iter().enumerate().filter(|(_, s)| s.error as f64 > e * diag).map(|(j, _)| j as u32).collect()),
        (None, Some(d)) => Some(pm.splits.iter().enumerate().filter(|(_, s)| s.split_distance as f64 >= d).map(|(j, _)| j as u32).collect()),
        _ => None,
    };
    if let Some(wanted) = wanted {
        let (level, chosen) = closed_level(&reader, &pm, wanted).with_context(|| format!("{}", a.input.display()))?;
        let mut applied = vec![false; pm.splits.len()];
        for &j in &chosen {
            applied[j as usize] = true;
        }
        let left_out = || pm.splits.iter().zip(&applied).filter(|(_, &a)| !a).map(|(s, _)| s);
        return write_extracted(a, &level, chosen.len(), pm.splits.len(), left_out().map(|s| s.error).fold(0.0, f32::max), left_out().map(|s| s.split_distance).fold(0.0, f32::max));
    }
    let k = if let Some(n) = a.triangles {
        let mut tris = pm.base_triangles.len();
        let mut k = 0;
        while tris < n && k < pm.splits.len() {
            tris += pm.splits[k].new_triangles.len();
            k += 1;
        }
        k
    } else {
        pm.splits.len()
    };
    let level = pm.refined(k);
    // The level's error and distance: the largest over the splits left out.
    let error = pm.splits[k..].iter().map(|s| s.error).fold(0.0f32, f32::max);
    let distance = pm.splits[k..].iter().map(|s| s.split_distance).fold(0.0f32, f32::max);
    write_extracted(a, &level, k, pm.splits.len(), error, distance)
}

/// The level with the splits `wanted` and every split they need, and the
/// splits applied (ascending).
pub fn closed_level(reader: &JpmReader, pm: &ProgressiveMesh, wanted: Vec<u32>) -> Result<(Refined, Vec<u32>), jnd_storage::jpm::JpmError> {
    let chosen = pm.closure(reader, wanted)?;
    Ok((pm.refined_subset(&chosen), chosen))
}

/// Write a refined level in vertex-cache order and say what it is.
fn write_extracted(a: &ExtractArgs, level: &Refined, applied: usize, splits: usize, error: f32, distance: f32) -> Result<Value> {
    let (vertices, tris) = unweld(level);
    let o = crate::vertex_cache::optimize(&vertices, &tris);
    write_level(&a.output, level.layout, &o.positions, &o.triangles)?;
    eprintln!(
        "extracted {} splits of {}: {} vertices, {} triangles, ACMR {:.3} → {:.3} (vertex-cache order) → {}",
        applied, splits, o.positions.len(), o.triangles.len(), o.acmr_before, o.acmr_after, a.output.display()
    );
    Ok(json!({
        "vertices": o.positions.len(), "triangles": o.triangles.len(), "splits_applied": applied, "error": error, "distance": distance,
        "acmr_before": o.acmr_before, "acmr": o.acmr_after, "attributes": attribute_names(level.layout), "output": a.output,
    }))
}

/// An output vertex: position, then the wedge's values (up to 9).
type Vertex = [f32; 12];

/// One output vertex per (vertex, wedge) pair a corner uses, so seams
/// split vertices as renderers need.
fn unweld(m: &Refined) -> (Vec<Vertex>, Vec<[u32; 3]>) {
    let k = m.layout.components();
    if k == 0 {
        let v = m.positions.iter().map(|p| { let mut x = [0f32; 12]; x[..3].copy_from_slice(p); x }).collect();
        return (v, m.triangles.clone());
    }
    let mut id: std::collections::HashMap<(u32, u32), u32> = std::collections::HashMap::new();
    let mut vertices: Vec<Vertex> = Vec::new();
    let tris = m.triangles.iter().enumerate().map(|(t, tri)| {
        [0, 1, 2].map(|c| {
            let key = (tri[c], m.corner_wedges[t][c]);
            *id.entry(key).or_insert_with(|| {
                let mut x = [0f32; 12];
                x[..3].copy_from_slice(&m.positions[tri[c] as usize]);
                x[3..3 + k].copy_from_slice(m.corner(t, c));
                vertices.push(x);
                (vertices.len() - 1) as u32
            })
        })
    }).collect();
    (vertices, tris)
}

/// Write an extracted level with the attributes it carries.
fn write_level(path: &Path, layout: AttributeLayout, vertices: &[Vertex], tris: &[[u32; 3]]) -> Result<()> {
    let positions: Vec<[f32; 3]> = vertices.iter().map(|v| [v[0], v[1], v[2]]).collect();
    let at = |o: Option<usize>| o.map(|o| 3 + o);
    let normals: Option<Vec<[f32; 3]>> = at(layout.normal_at()).map(|o| vertices.iter().map(|v| [v[o], v[o + 1], v[o + 2]]).collect());
    let uvs: Option<Vec<[f32; 2]>> = at(layout.uv_at()).map(|o| vertices.iter().map(|v| [v[o], v[o + 1]]).collect());
    let colors: Option<Vec<[u8; 4]>> = at(layout.color_at()).map(|o| vertices.iter().map(|v| [0, 1, 2, 3].map(|j| (v[o + j] * 255.0).round().clamp(0.0, 255.0) as u8)).collect());
    let arrays = jnd_storage::ply::MeshArrays { positions: &positions, normals: normals.as_deref(), uvs: uvs.as_deref(), colors: colors.as_deref(), triangles: tris };
    write_mesh_file(path, &arrays)
}

/// `jnd stats FILE.jpm`.
pub fn jpm_stats(path: &Path) -> Result<Value> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let r = JpmReader::new(&bytes).with_context(|| format!("{}", path.display()))?;
    let pm = r.read_all().with_context(|| format!("{}", path.display()))?;
    let (v, t) = r.full_counts();
    let diag = bbox_diagonal(pm.bbox);
    // Error curve: triangles and error after 0, 1, 10, 50, 100 % of the splits.
    let mut curve = Vec::new();
    for pct in [0usize, 1, 10, 50, 100] {
        let k = pm.splits.len() * pct / 100;
        let tris = pm.base_triangles.len() + pm.splits[..k].iter().map(|s| s.new_triangles.len()).sum::<usize>();
        let e = pm.splits[k..].iter().map(|s| s.error as f64).fold(0.0, f64::max);
        curve.push(json!({"splits_percent": pct, "triangles": tris, "error": e, "error_fraction_of_diagonal": e / diag.max(1e-300)}));
    }
    // Distance curve: the triangles a viewer at D needs (every split of
    // distance ≥ D and what it needs), D in bounding-box diagonals.
    let mut distance_curve = Vec::new();
    for k in [0.3, 1.0, 3.0, 10.0, 30.0] {
        let d = k * diag;
        let wanted: Vec<u32> = pm.splits.iter().enumerate().filter(|(_, s)| s.split_distance as f64 >= d).map(|(j, _)| j as u32).collect();
        let chosen = pm.closure(&r, wanted).with_context(|| format!("{}", path.display()))?;
        let tris = pm.base_triangles.len() + chosen.iter().map(|&j| pm.splits[j as usize].new_triangles.len()).sum::<usize>();
        distance_curve.push(json!({"diagonals": k, "distance": d, "triangles": tris}));
    }
    // Spatial coherence: page bounding radii over half the bbox diagonal
    // (1 = a page spans the object; smaller = a view fetches less).
    let mut radii: Vec<f64> = r.pages.iter().map(|p| 2.0 * p.radius as f64 / diag.max(1e-300)).collect();
    radii.sort_unstable_by(f64::total_cmp);
    let median_radius = radii.get(radii.len() / 2).copied().unwrap_or(0.0);
    let mean_radius = radii.iter().sum::<f64>() / radii.len().max(1) as f64;
    eprintln!(
        "{}: base {} vertices / {} triangles, {} splits in {} pages (page radius / half diagonal: median {:.3}, mean {:.3}), full {} / {}",
        path.display(), pm.base_positions.len(), pm.base_triangles.len(), pm.splits.len(), r.pages.len(), median_radius, mean_radius, v, t
    );
    for c in &curve {
        eprintln!("  {:>3} % of splits: {:>9} triangles, error {:.3e}", c["splits_percent"], c["triangles"], c["error"].as_f64().unwrap_or(0.0));
    }
    for c in &distance_curve {
        eprintln!("  viewer at {:>4} diagonals: {:>9} triangles", c["diagonals"].as_f64().unwrap_or(0.0), c["triangles"]);
    }
    Ok(json!({
        "vertices": v, "triangles": t, "bbox": pm.bbox,
        "base_vertices": pm.base_positions.len(), "base_triangles": pm.base_triangles.len(),
        "splits": pm.splits.len(), "pages": r.pages.len(), "file_bytes": bytes.len(),
        "header_and_index_bytes": r.header_and_index_bytes(), "error_curve": curve, "distance_curve": distance_curve,
        "page_radius_median_fraction": median_radius, "page_radius_mean_fraction": mean_radius,
    }))
}
