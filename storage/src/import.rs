//! Import dispatch: pick the reader by extension (or content), stream the
//! file into a new store, and return what was built.

use std::path::Path;

use crate::builder::MeshBuilder;
use crate::error::{ImportError, ImportErrorKind, Location};
use crate::store::StoreMeta;

/// Default memory budget: 2 GiB.
pub const DEFAULT_MEMORY_BUDGET_BYTES: u64 = 2 << 30;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MeshFormat {
    Ply,
    Obj,
    Off,
    Gltf,
}

impl MeshFormat {
    /// The format of `path`, by extension, else by its first bytes.
    pub fn detect(path: &Path) -> Option<MeshFormat> {
        let ext = path.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase());
        match ext.as_deref() {
            Some("ply") => return Some(MeshFormat::Ply),
            Some("obj") => return Some(MeshFormat::Obj),
            Some("off") => return Some(MeshFormat::Off),
            Some("gltf") | Some("glb") => return Some(MeshFormat::Gltf),
            _ => {}
        }
        let mut head = [0u8; 4];
        let n = std::fs::File::open(path).and_then(|mut f| std::io::Read::read(&mut f, &mut head)).ok()?;
        match &head[..n] {
            b"ply\n" | b"ply\r" => Some(MeshFormat::Ply),
            b"glTF" => Some(MeshFormat::Gltf),
            h if h.ends_with(b"OFF") || h.starts_with(b"OFF") => Some(MeshFormat::Off),
            _ => None,
        }
    }
}

/// Stream `input` into a new store at `dest` (replacing it atomically) in
/// input order. Nothing is left at `dest` or beside it on failure.
pub fn import_mesh(input: &Path, dest: &Path, memory_budget_bytes: u64) -> Result<StoreMeta, ImportError> {
    let format = MeshFormat::detect(input).ok_or_else(|| ImportError::new(input, Location::File, ImportErrorKind::UnknownFormat))?;
    let mut b = MeshBuilder::new(dest, memory_budget_bytes)
        .map_err(|e| ImportError::new(dest, Location::File, ImportErrorKind::Io(e.to_string())))?;
    match format {
        MeshFormat::Ply => crate::ply::import_ply(input, &mut b)?,
        MeshFormat::Obj => crate::obj::import_obj(input, &mut b)?,
        MeshFormat::Off => crate::off::import_off(input, &mut b)?,
        MeshFormat::Gltf => crate::gltf_import::import_gltf(input, &mut b)?,
    }
    b.finish(&input.display().to_string()).map_err(|k| ImportError::new(input, Location::File, k))
}
