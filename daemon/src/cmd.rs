//! The commands that ingest, describe, generate and export meshes.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Args;
use serde_json::{json, Value};

use jnd_mesh::layout::layout;
use jnd_mesh::stats::mesh_stats;
use jnd_mesh::OrderKind;
use jnd_storage::MeshStore;

use crate::config::{parse_bytes, Config};
use crate::pipeline::ingest;
use crate::rss::peak_rss_bytes;

#[derive(Args)]
pub struct ImportArgs {
    /// Mesh file (.ply, .obj, .off, .gltf, .glb).
    pub input: PathBuf,
    /// Store directory to create (replaced atomically if it exists).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Vertex and triangle order [default: import.order of the config].
    #[arg(long, value_parser = ["spectral", "morton", "input"])]
    pub order: Option<String>,
    /// Memory budget, e.g. 512MiB [default: memory_budget of the config].
    #[arg(long)]
    pub memory_budget: Option<String>,
    #[arg(long)]
    pub json: bool,
}

fn budget(flag: &Option<String>, cfg: &Config) -> Result<u64> {
    match flag {
        Some(s) => parse_bytes(s),
        None => cfg.memory_budget_bytes(),
    }
}

fn order_of(flag: &Option<String>, cfg: &Config) -> OrderKind {
    // Both were validated (clap's value parser, Config::load).
    OrderKind::parse(flag.as_deref().unwrap_or(&cfg.import.order)).unwrap_or(OrderKind::Spectral)
}

pub fn import(a: &ImportArgs, cfg: &Config) -> Result<Value> {
    let order = order_of(&a.order, cfg);
    let t = Instant::now();
    let r = ingest(&a.input, &a.output, order, budget(&a.memory_budget, cfg)?, &cfg.spectral_options())?;
    let seconds = t.elapsed().as_secs_f64();
    let m = &r.meta;
    eprintln!(
        "imported {}: {} vertices, {} triangles ({} welded, {} degenerate dropped) in {:.2} s (import {:.2} s, {} order {:.2} s) → {}",
        a.input.display(), m.vertices, m.triangles, m.report.welded_vertices, m.report.dropped_degenerate,
        seconds, r.import_seconds, order.name(), r.order_seconds, a.output.display()
    );
    for w in &m.report.warnings {
        eprintln!("warning: {w}");
    }
    Ok(json!({
        "vertices": m.vertices,
        "triangles": m.triangles,
        "seconds": seconds,
        "import_seconds": r.import_seconds,
        "order_seconds": r.order_seconds,
        "peak_rss_bytes": peak_rss_bytes(),
        "order": order.name(),
        "components": r.components,
        "attributes": m.attributes,
        "materials": m.materials.len(),
        "report": m.report,
        "store": a.output,
    }))
}

#[derive(Args)]
pub struct StatsArgs {
    /// A mesh file or a store directory.
    pub input: PathBuf,
    #[arg(long)]
    pub memory_budget: Option<String>,
    #[arg(long)]
    pub json: bool,
}

/// Open `input` as a store, importing it (input order) into a temporary one
/// when it is a mesh file. The temporary directory lives as long as the result.
pub fn open_or_import(input: &Path, budget_bytes: u64) -> Result<(MeshStore, Option<tempfile::TempDir>)> {
    if input.join("meta.json").is_file() {
        return Ok((MeshStore::open(input)?, None));
    }
    if !input.exists() {
        bail!("{}: no such file or store", input.display());
    }
    let tmp = tempfile::Builder::new().prefix("jnd-stats-").tempdir().context("temporary directory")?;
    let dest = tmp.path().join("store");
    jnd_storage::import_mesh(input, &dest, budget_bytes)?;
    Ok((MeshStore::open(&dest)?, Some(tmp)))
}

pub fn stats(a: &StatsArgs, cfg: &Config) -> Result<Value> {
    if a.input.extension().is_some_and(|e| e.eq_ignore_ascii_case("jpm")) {
        return crate::cmd_pm::jpm_stats(&a.input);
    }
    let (store, _tmp) = open_or_import(&a.input, budget(&a.memory_budget, cfg)?)?;
    let s = mesh_stats(store.positions(), store.triangles(), store.meta.bbox);
    let l = layout(store.positions().len(), store.triangles());
    let m = &store.meta;
    eprintln!("{}", a.input.display());
    eprintln!("  vertices {}  triangles {}  components {}  order {}", s.vertices, s.triangles, s.components, m.order);
    eprintln!("  bbox {:?} – {:?} (diagonal {:.6})", s.bbox[0], s.bbox[1], s.diagonal);
    eprintln!(
        "  edges {}  boundary {}  non-manifold {}  degenerate triangles {}  duplicate triangles {}  isolated vertices {}",
        s.edges, s.boundary_edges, s.non_manifold_edges, s.degenerate_triangles, s.duplicate_triangles, s.isolated_vertices
    );
    eprintln!(
        "  front width {}  front span {}  vertex span {}  triangle span {}  ACMR(FIFO {}) {:.3}",
        l.front_width, l.front_span, l.vertex_span, l.triangle_span, jnd_mesh::layout::ACMR_CACHE, l.acmr
    );
    let attrs: Vec<String> = m.attributes.iter().map(|x| format!("{}{}", x.kind.name(), if x.per_corner { " (per corner)" } else { "" })).collect();
    if !attrs.is_empty() {
        eprintln!("  attributes {}", attrs.join(", "));
    }
    let mut v = serde_json::to_value(&s)?;
    let o = v.as_object_mut().expect("stats serialize to an object");
    for (k, x) in serde_json::to_value(l)?.as_object().expect("layout is an object") {
        o.insert(k.clone(), x.clone());
    }
    o.insert("order".into(), json!(m.order));
    o.insert("attributes".into(), json!(m.attributes));
    o.insert("materials".into(), json!(m.materials));
    Ok(v)
}

#[derive(Args)]
pub struct GenArgs {
    /// sphere, torus, terrain, noisy-scan (meshes), reflectance-field (a
    /// folder of HDR images under N lights, with a sidecar) or btf (a BTF
    /// folder in the Bonn layout rendered from a generated g-BRDF).
    #[arg(value_parser = gen_kinds())]
    pub kind: String,
    /// Triangles wanted (the generator's grid rounds it).
    #[arg(long, default_value_t = 100_000)]
    pub triangles: usize,
    /// Output file: .ply (binary), .obj, .off or .glb; a folder for reflectance-field.
    #[arg(short, long)]
    pub output: PathBuf,
    /// reflectance-field: number of light directions (upper hemisphere).
    #[arg(long, default_value_t = 64)]
    pub lights: usize,
    /// btf: largest θ of the Bonn directions used, degrees.
    #[arg(long, default_value_t = 75.0)]
    pub max_theta: f64,
    /// reflectance-field and btf: image size WxH.
    #[arg(long, default_value = "256x256", value_parser = crate::cmd_lightfield::parse_size)]
    pub size: (usize, usize),
    /// reflectance-field: scene seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[arg(long)]
    pub json: bool,
}

fn gen_kinds() -> clap::builder::PossibleValuesParser {
    let mut kinds: Vec<&'static str> = jnd_mesh::generate::KINDS.to_vec();
    kinds.push("reflectance-field");
    kinds.push("btf");
    clap::builder::PossibleValuesParser::new(kinds)
}

pub fn gen(a: &GenArgs, cfg: &Config) -> Result<Value> {
    if a.kind == "btf" {
        return crate::cmd_btf::gen_btf(&a.output, a.size, a.seed, a.max_theta, cfg);
    }
    if a.kind == "reflectance-field" {
        return crate::cmd_lightfield::gen_reflectance_field(&a.output, a.lights, a.size, a.seed);
    }
    if a.triangles == 0 || a.triangles > 1 << 31 {
        bail!("--triangles must be between 1 and 2^31");
    }
    let m = jnd_mesh::generate::generate(&a.kind, a.triangles).context("unknown kind")?;
    if let Some(dir) = a.output.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    write_mesh_file(&a.output, &jnd_storage::ply::MeshArrays { positions: &m.positions, normals: None, uvs: None, colors: None, triangles: &m.triangles })?;
    eprintln!("wrote {} ({} vertices, {} triangles)", a.output.display(), m.positions.len(), m.triangles.len());
    Ok(json!({"kind": a.kind, "vertices": m.positions.len(), "triangles": m.triangles.len(), "output": a.output}))
}

/// Write positions and triangles as .ply (binary), .obj, .off or .glb, by way of
/// a temporary name, so a reader never sees half a file.
pub fn write_mesh_file(path: &Path, arrays: &jnd_storage::ply::MeshArrays<'_>) -> Result<()> {
    if let Some(dir) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    let tmp = path.with_file_name(format!(".{}.tmp", path.file_name().and_then(|n| n.to_str()).unwrap_or("mesh")));
    match ext.as_str() {
        "ply" => jnd_storage::ply::write_ply(&tmp, arrays)?,
        "glb" => jnd_storage::glb_export::write_glb(&tmp, arrays)?,
        "obj" | "off" => {
            // Through a store, so the text writers stay the only ones.
            let dir = tempfile::tempdir()?;
            let ply = dir.path().join("m.ply");
            jnd_storage::ply::write_ply(&ply, arrays)?;
            let store_dir = dir.path().join("s");
            jnd_storage::import_mesh(&ply, &store_dir, u64::MAX)?;
            jnd_storage::export_mesh(&MeshStore::open(&store_dir)?, &tmp.with_extension(&ext))?;
            std::fs::rename(tmp.with_extension(&ext), &tmp)?;
        }
        _ => bail!("{}: use .ply, .obj, .off or .glb", path.display()),
    }
    std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

#[derive(Args)]
pub struct ExportArgs {
    /// Store directory or mesh file.
    pub input: PathBuf,
    /// Output .ply, .obj, .off or .glb.
    #[arg(short, long)]
    pub output: PathBuf,
    #[arg(long)]
    pub json: bool,
}

pub fn export(a: &ExportArgs) -> Result<Value> {
    let (store, _tmp) = open_or_import(&a.input, u64::MAX)?;
    jnd_storage::export_mesh(&store, &a.output)?;
    eprintln!("wrote {}", a.output.display());
    Ok(json!({"vertices": store.meta.vertices, "triangles": store.meta.triangles, "output": a.output}))
}

#[derive(Args)]
pub struct ProcessArgs {
    /// Mesh files, or folders of directional HDR images (reflectance fields).
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    #[arg(long, default_value = "outbox")]
    pub outbox: PathBuf,
    #[arg(long)]
    pub json: bool,
}

/// One asset: `outbox/<stem>/store/` (the ordered mesh store) and
/// `outbox/<stem>/manifest.json`, built in a temporary folder of the outbox
/// and renamed into place whole. One bad asset is reported and the others
/// still run; the exit code says whether any failed.
pub fn process(a: &ProcessArgs, cfg: &Config) -> Result<Value> {
    std::fs::create_dir_all(&a.outbox).with_context(|| format!("creating outbox {}", a.outbox.display()))?;
    let mut assets = Vec::new();
    let mut failed = 0;
    for input in &a.inputs {
        let t = Instant::now();
        match process_asset(input, input, &a.outbox, &a.outbox, cfg, serde_json::Map::new()) {
            Ok(entry) => {
                eprintln!("processed {} → {}", input.display(), a.outbox.join(asset_name(input)).display());
                assets.push(entry);
            }
            Err(e) => {
                failed += 1;
                eprintln!("jnd: {}: {e:#}", input.display());
                assets.push(json!({"input": input, "outputs": [], "skipped": {}, "seconds": t.elapsed().as_secs_f64(), "error": format!("{e:#}")}));
            }
        }
    }
    let out = json!({ "assets": assets });
    if failed > 0 {
        // The JSON still lists every asset; the exit code says something failed.
        return Err(PartialFailure { json: out, failed }.into());
    }
    Ok(out)
}

/// The outbox folder name of an input: its file stem (`NAME` of a
/// sidecar `NAME.jnd.json`).
pub fn asset_name(input: &Path) -> String {
    match input.file_name().and_then(|n| n.to_str()) {
        Some(n) if crate::asset_sidecar::is_sidecar(n) => crate::asset_sidecar::asset_stem(n).to_string(),
        _ => input.file_stem().and_then(|s| s.to_str()).unwrap_or("asset").to_string(),
    }
}

/// One asset: the planner's stages into `outbox/<stem>/` with its
/// `manifest.json` (naming `reported` as the input, plus `extra` fields),
/// built in a temporary folder under `staging_root` (same file system) and
/// renamed into place whole.
/// A sidecar `NAME.jnd.json` (beside loose files) makes the asset the
/// folder of the files it lists; a folder's own sidecar gives settings
/// (`asset_sidecar`).
pub fn process_asset(input: &Path, reported: &Path, outbox: &Path, staging_root: &Path, cfg: &Config, extra: serde_json::Map<String, Value>) -> Result<Value> {
    std::fs::create_dir_all(staging_root).with_context(|| format!("creating {}", staging_root.display()))?;
    let stem = asset_name(input);
    if !(input.is_file() && input.file_name().and_then(|n| n.to_str()).is_some_and(crate::asset_sidecar::is_sidecar)) {
        return build_asset(input, &stem, reported, outbox, staging_root, cfg, extra);
    }
    let gathered = tempfile::Builder::new().prefix(&format!(".{stem}.in.")).tempdir_in(staging_root)?;
    let folder = crate::asset_sidecar::gather(input, gathered.path())?;
    // Errors name the files beside the sidecar, not their gathered links.
    build_asset(&folder, &stem, reported, outbox, staging_root, cfg, extra).map_err(|e| {
        let msg = format!("{e:#}").replace(&folder.display().to_string(), &jnd_storage::store::parent_dir(input).display().to_string());
        if is_bad_input(&e) {
            BadInput(msg).into()
        } else {
            anyhow::anyhow!(msg)
        }
    })
}

/// Whether a failure is the input's own fault (a placed import error, a
/// bad image, an unusable sidecar), not the machine's (I/O, memory): the
/// daemon does not retry such inputs.
pub fn is_bad_input(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<jnd_storage::ImportError>().is_some()
            || c.downcast_ref::<BadInput>().is_some()
            || matches!(c.downcast_ref::<jnd_texture::pack::PackError>(), Some(jnd_texture::pack::PackError::Image(_)))
    })
}

/// An input that cannot be used as it is (see [`is_bad_input`]); the
/// message names the file and the place.
#[derive(Debug)]
pub struct BadInput(pub String);

impl std::fmt::Display for BadInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for BadInput {}

/// [`process_asset`] once the asset is a file or a folder.
fn build_asset(input: &Path, stem: &str, reported: &Path, outbox: &Path, staging_root: &Path, cfg: &Config, extra: serde_json::Map<String, Value>) -> Result<Value> {
    let t = Instant::now();
    let task = crate::progress::Task::new(stem);
    let dir = outbox.join(stem);
    let staging = tempfile::Builder::new().prefix(&format!(".{stem}.")).tempdir_in(staging_root)?;
    let own_cfg;
    let mut settings = Value::Null;
    let cfg = match input.is_dir().then(|| crate::asset_sidecar::folder_settings(input)).transpose()?.flatten() {
        Some((sidecar, s)) => {
            own_cfg = crate::asset_sidecar::apply(cfg, &sidecar, &s)?;
            settings = Value::Object(s);
            &own_cfg
        }
        None => cfg,
    };
    let order = order_of(&None, cfg);
    let budget = cfg.memory_budget_bytes()?;
    let entry = match crate::pipeline::plan(input)? {
        crate::pipeline::Plan::Lightfield(lights) => {
            let name = format!("{stem}.lightfield");
            let opts = crate::cmd_lightfield::build_options(cfg, false, None, None, None, None, budget)?;
            let meta = jnd_texture::pack::build(&lights, &staging.path().join(&name), &opts, &task.counter())?;
            json!({
                "input": input, "plan": "lightfield", "outputs": [dir.join(&name)],
                "skipped": {"mesh": "a folder of directional images, no mesh"},
                "seconds": t.elapsed().as_secs_f64(), "error": null,
                "stages": meta.seconds, "images": lights.len(), "terms": meta.terms,
                "tonemapped_rms": meta.error.tonemapped_rms, "warnings": meta.warnings,
            })
        }
        crate::pipeline::Plan::Btf(folder) => {
            let name = format!("{stem}.gbrdf");
            let (data, summary) = crate::cmd_btf::load_btf(&folder, budget, cfg.btf.linear_ldr, staging_root)?;
            let stage = task.counter();
            let gpu = crate::cmd_btf::render_device(None, cfg)?;
            let settings = crate::cmd_btf::decompose_settings(&cfg.btf);
            let (g, report) = jnd_material::decompose::decompose(&data, &settings, cfg.btf.irradiance, gpu.as_ref(), &|what| stage(what, 0, 1))?;
            crate::cmd_btf::write_with_preview(&staging.path().join(&name), &g)?;
            json!({
                "input": input, "plan": "gbrdf", "outputs": [dir.join(&name)],
                "skipped": {"mesh": "a BTF folder, no mesh", "lightfield": "images with a light and a view each: a BTF"},
                "seconds": t.elapsed().as_secs_f64(), "error": null,
                "stages": report.seconds.iter().map(|(k, v)| (k.clone(), json!(v))).collect::<serde_json::Map<_, _>>(),
                "btf": summary, "materials": report.materials, "rms_jnd": report.rms_jnd,
            })
        }
        crate::pipeline::Plan::Mesh(mesh) => {
            let r = ingest(&mesh, &staging.path().join("store"), order, budget, &cfg.spectral_options())?;
            let mut skipped = serde_json::Map::new();
            if r.meta.attributes.is_empty() && r.meta.materials.iter().all(|m| m.diffuse_texture.is_none()) {
                skipped.insert("texture".into(), json!("no textures"));
            }
            skipped.insert("lightfield".into(), json!("a mesh, not a folder of directional images"));
            let jpm_name = format!("{stem}.jpm");
            let lod = simplify_store(&staging.path().join("store"), &staging.path().join(&jpm_name), cfg, budget)?;
            if lod.splits == 0 {
                skipped.insert("simplify".into(), json!(format!("{} triangles, at or below simplify.triangles = {}: a .jpm without splits", r.meta.triangles, cfg.simplify.triangles)));
            }
            json!({
                "input": input, "plan": "mesh", "outputs": [dir.join("store"), dir.join(&jpm_name)], "skipped": skipped,
                "seconds": t.elapsed().as_secs_f64(), "error": null,
                "stages": {"import": r.import_seconds, "order": r.order_seconds, "simplify": lod.seconds},
                "order": order.name(), "vertices": r.meta.vertices, "triangles": r.meta.triangles,
                "base_triangles": lod.base_triangles, "splits": lod.splits,
                "hausdorff_bound": lod.hausdorff_bound, "error_estimate": lod.error_estimate,
                "metric": cfg.simplify.metric, "perceptual_tests": lod.perceptual_tests, "perceptual_gbrdf": lod.perceptual_gbrdf,
            })
        }
    };
    let mut entry = entry;
    let skipped: Vec<String> = entry["skipped"].as_object().map_or(vec![], |m| m.iter().map(|(k, v)| format!("{k} ({})", v.as_str().unwrap_or(""))).collect());
    let ran: Vec<&str> = entry["stages"].as_object().map_or(vec![], |m| m.keys().map(String::as_str).collect());
    tracing::info!(asset = %stem, plan = %entry["plan"].as_str().unwrap_or(""), "{stem}: plan {}: ran {}; skipped {}", entry["plan"].as_str().unwrap_or(""), ran.join(", "), skipped.join(", "));
    if let Some(obj) = entry.as_object_mut() {
        obj.insert("input".into(), json!(reported));
        obj.insert("settings".into(), settings);
        obj.extend(extra);
    }
    write_atomic(&staging.path().join("manifest.json"), serde_json::to_string_pretty(&entry)?.as_bytes())?;
    let staged = staging.keep();
    if dir.exists() {
        let old = staging_root.join(format!(".{stem}.old-{}", std::process::id()));
        std::fs::rename(&dir, &old)?;
        std::fs::rename(&staged, &dir)?;
        let _ = std::fs::remove_dir_all(&old);
    } else {
        std::fs::rename(&staged, &dir)?;
    }
    jnd_storage::store::sync_dir(outbox)?;
    Ok(entry)
}

/// What the pipeline's simplify stage made.
struct Lod {
    seconds: f64,
    base_triangles: usize,
    splits: usize,
    hausdorff_bound: Value,
    error_estimate: Value,
    /// With the perceptual metric, the collapses and comparisons tested.
    perceptual_tests: Value,
    /// The g-BRDF bundle the perceptual test read.
    perceptual_gbrdf: Option<std::path::PathBuf>,
}

/// The pipeline's simplify stage: the ordered store at `store` to a `.jpm`
/// at `output`, with the `[simplify]` settings (`cmd_pm::simplify_store`).
fn simplify_store(store: &Path, output: &Path, cfg: &Config, budget: u64) -> Result<Lod> {
    let t = Instant::now();
    let bounded = cfg.simplify.error > 0.0;
    let store = MeshStore::open(store)?;
    let request = crate::cmd_pm::SimplifyRequest { error: bounded.then_some(cfg.simplify.error), triangles: cfg.simplify.triangles, attributes: cfg.simplify.attributes, perceptual: cfg.simplify.metric == "perceptual", close_holes: cfg.simplify.close_holes };
    let (pm, _) = crate::cmd_pm::simplify_store(&store, &request, cfg, budget, output)?;
    Ok(Lod {
        seconds: t.elapsed().as_secs_f64(),
        base_triangles: pm.base_triangles.len(),
        splits: pm.collapses,
        hausdorff_bound: if bounded { json!(pm.error) } else { Value::Null },
        error_estimate: if bounded { Value::Null } else { json!(pm.error) },
        perceptual_tests: json!(pm.perceptual_counts),
        perceptual_gbrdf: pm.perceptual_gbrdf,
    })
}

/// Some of the work failed; `json` is still the command's full answer.
#[derive(Debug)]
pub struct PartialFailure {
    pub json: Value,
    pub failed: usize,
}

impl std::fmt::Display for PartialFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} of the inputs failed", self.failed)
    }
}

impl std::error::Error for PartialFailure {}

/// Write a file by temp name, fsync, rename, fsync the folder.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    std::fs::create_dir_all(jnd_storage::store::parent_dir(path))?;
    jnd_storage::store::write_file_atomic(path, bytes).with_context(|| format!("writing {}", path.display()))
}
