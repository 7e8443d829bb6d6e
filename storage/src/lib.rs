//! jnd-storage: files and formats.
//!
//! Owns every byte jnd reads or writes: the memory-mapped mesh store
//! ([`store`]), the streaming importers ([`ply`], [`obj`], [`off`],
//! [`gltf_import`]) that fill it through the welding [`builder`], the exporters,
//! and permuted rewrites of a store ([`reorder`]). Nothing here knows about
//! jobs, folders or configuration; nothing here does geometry beyond welding.
//! Images ([`hdr_image`]: EXR, Radiance HDR, PNG) and KTX2 textures
//! ([`ktx2_file`]) are read and written here too.
//!
//! Architecture invariant: no reader allocates from a count it has not first
//! checked against the bytes that can back it.

pub mod btf_input;
pub mod btf_zip;
pub mod builder;
pub mod collapse_queue;
pub mod byte_stream;
pub mod error;
pub mod exr_rows;
pub mod gbrdf_bundle;
pub mod gbrdf_gltf;
pub mod glb_export;
pub mod gltf_import;
pub mod hdr_image;
pub mod import;
pub mod jpm;
pub mod ktx2_file;
pub mod lightfield_input;
pub mod lightfield_pack;
pub mod normal_cone;
pub mod obj;
pub mod off;
pub mod ply;
pub mod reorder;
pub mod scratch;
pub mod store;
pub mod wide_simd;

pub use error::{ImportError, ImportErrorKind, Location, StoreError};
pub use import::{import_mesh, MeshFormat, DEFAULT_MEMORY_BUDGET_BYTES};
pub use store::{AttributeKind, MeshStore, StoreMeta};

/// Export a store to `path`; the format follows the extension (ply, obj, off, glb).
pub fn export_mesh(store: &MeshStore, path: &std::path::Path) -> Result<(), StoreError> {
    match path.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase()).as_deref() {
        Some("ply") => ply::export_ply(store, path),
        Some("obj") => obj::export_obj(store, path),
        Some("off") => off::export_off(store, path),
        Some("glb") => glb_export::export_glb(store, path),
        _ => Err(StoreError::invalid(path, "unknown export format (use .ply, .obj, .off or .glb)")),
    }
}
