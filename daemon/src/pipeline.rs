//! The planner (which stages an input needs) and ingest (import a mesh file
//! into a store and put it in the configured order). Shared by `jnd import`
//! and `jnd process`.
//!
//! The input-order store is built in a temporary directory beside the
//! destination, reordered into the destination, and removed; the destination
//! only ever appears whole (see `jnd_storage::store::StagedDir`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use jnd_mesh::{compute_order, order_memory_estimate_bytes, OrderKind};
use jnd_storage::{import_mesh, MeshStore, StoreMeta};

/// What an input is, and so which stages it gets.
pub enum Plan {
    /// A mesh file (the input, or the one mesh of a folder whose other files
    /// are its companions: MTL, textures, glTF buffers): import, order.
    Mesh(PathBuf),
    /// A folder of directional images: a light-field pack, no mesh stages.
    Lightfield(Vec<jnd_storage::lightfield_input::LightImage>),
    /// A folder of BTF images (light and view per image, reciprocal pairs
    /// among them): a g-BRDF bundle.
    Btf(PathBuf),
}

/// Inspect an input without processing it: a file is a mesh; a folder
/// with one mesh file (by extension: .ply .obj .off .gltf .glb) is that
/// mesh with its companion files; a folder without one is a BTF when its
/// images carry a light and a view each (Bonn names or a `"btf"` sidecar)
/// with reciprocal pairs among them, else a reflectance field (its images
/// and directions must be complete, or this says why not).
pub fn plan(input: &Path) -> Result<Plan> {
    if input.is_dir() {
        let mut meshes: Vec<PathBuf> = std::fs::read_dir(input)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_file() && matches!(p.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase()).as_deref(), Some("ply" | "obj" | "off" | "gltf" | "glb")))
            .collect();
        meshes.sort();
        match meshes.len() {
            0 => {
                if jnd_storage::btf_input::scan_btf(input).is_ok_and(|b| b.reciprocal_pairs() > 0) {
                    return Ok(Plan::Btf(input.to_path_buf()));
                }
                let lights = jnd_storage::lightfield_input::scan_folder(input)
                    .context("a folder without a mesh file is taken as a reflectance field (directional HDR images)")?;
                return Ok(Plan::Lightfield(lights));
            }
            1 => return Ok(Plan::Mesh(meshes.remove(0))),
            _ => bail!(
                "a folder asset holds one mesh, this one has {}: {}",
                meshes.len(),
                meshes.iter().filter_map(|p| p.file_name()?.to_str()).collect::<Vec<_>>().join(", ")
            ),
        }
    }
    if !input.is_file() {
        bail!("no such file or folder");
    }
    if jnd_storage::btf_zip::is_zip(input) {
        if jnd_storage::btf_zip::bonn_images(input)? > 0 {
            return Ok(Plan::Btf(input.to_path_buf()));
        }
        bail!("a zip archive is read as a BTF, and this one holds no images with Bonn names (tl<θ> pl<φ> tv<θ> pv<φ>)");
    }
    Ok(Plan::Mesh(input.to_path_buf()))
}

pub struct Ingested {
    pub meta: StoreMeta,
    pub import_seconds: f64,
    pub order_seconds: f64,
    pub components: usize,
}

pub fn ingest(input: &Path, dest: &Path, order: OrderKind, budget_bytes: u64, opts: &jnd_mesh::spectral::SpectralOptions) -> Result<Ingested> {
    let t0 = Instant::now();
    crate::progress::stage(format_args!("importing {}", input.display()));
    if order == OrderKind::Input {
        let meta = import_mesh(input, dest, budget_bytes)?;
        return Ok(Ingested { meta, import_seconds: t0.elapsed().as_secs_f64(), order_seconds: 0.0, components: 0 });
    }
    let parent = match dest.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&parent).with_context(|| format!("creating {}", parent.display()))?;
    let scratch = tempfile::Builder::new().prefix(".jnd-import-").tempdir_in(&parent).with_context(|| format!("temporary directory in {}", parent.display()))?;
    let staged = scratch.path().join("input-order");
    import_mesh(input, &staged, budget_bytes)?;
    let import_seconds = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let store = MeshStore::open(&staged)?;
    let need = order_memory_estimate_bytes(order, store.meta.vertices, store.meta.triangles);
    if need > budget_bytes {
        bail!(
            "{}: {} order needs about {} MiB for {} triangles but the memory budget is {} MiB; raise --memory-budget or use --order morton",
            input.display(), order.name(), need >> 20, store.meta.triangles, budget_bytes >> 20
        );
    }
    crate::progress::stage(format_args!(
        "imported {} vertices, {} triangles in {:.2} s; computing {} order",
        store.meta.vertices, store.meta.triangles, import_seconds, order.name()
    ));
    let ordering = compute_order(order, store.positions(), store.triangles(), store.meta.bbox, opts);
    crate::progress::stage(format_args!("{} order in {:.2} s; writing {}", order.name(), t1.elapsed().as_secs_f64(), dest.display()));
    jnd_storage::reorder::write_reordered(&store, &ordering.vertex_order, &ordering.triangle_order, order.name(), dest)?;
    let meta = MeshStore::open(dest)?.meta;
    Ok(Ingested { meta, import_seconds, order_seconds: t1.elapsed().as_secs_f64(), components: ordering.components })
}
