//! The memory-mapped mesh store (DESIGN §4).
//!
//! A store is a directory of flat little-endian arrays, one file each, plus
//! `meta.json`:
//!
//! | file | element | count |
//! |---|---|---|
//! | `positions.f32` | `[f32; 3]` xyz, object units | `vertices` |
//! | `triangles.u32` | `[u32; 3]` vertex indices, counter-clockwise | `triangles` |
//! | `normals.f32` / `uv.f32` / `colors.u8` | `[f32;3]` / `[f32;2]` / `[u8;4]` RGBA | per attribute |
//! | `NAME.corners.u32` | `[u32; 3]` per triangle: index into the attribute table | `triangles` |
//! | `materials.u32` | `u32` material of each triangle | `triangles` |
//!
//! An attribute is *per vertex* (its table has `vertices` entries, no corner
//! file) unless a seam gives one vertex several values; then it is *per
//! corner*: a table of distinct values and a corner file indexing it.
//!
//! Invariants checked by [`MeshStore::open`]: every file has exactly the size
//! its count says, every triangle and corner index is in range. Writers write
//! into a temporary directory beside the destination and rename it into place,
//! so a reader never sees a half-written store. Stores are only ever mapped
//! from files jnd wrote itself, never from user inputs (a mapped file that
//! shrinks would kill the process with SIGBUS).

use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::marker::PhantomData;
use std::path::{Path, PathBuf};

use memmap2::Mmap;
use serde::{Deserialize, Serialize};

use crate::error::StoreError;

#[cfg(not(target_endian = "little"))]
compile_error!("the mesh store maps little-endian arrays directly; big-endian hosts are not supported");

pub const STORE_FORMAT: &str = "jnd-store";
pub const STORE_VERSION: u32 = 1;

/// Which vertex attribute a table holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AttributeKind {
    /// Unit normals, `[f32; 3]`.
    Normal,
    /// Texture coordinates, `[f32; 2]`, OBJ/PLY convention (v up).
    Uv,
    /// RGBA colours, `[u8; 4]`, sRGB-encoded as in the source file.
    Color,
}

impl AttributeKind {
    pub const ALL: [AttributeKind; 3] = [AttributeKind::Normal, AttributeKind::Uv, AttributeKind::Color];

    pub fn file_name(self) -> &'static str {
        match self {
            AttributeKind::Normal => "normals.f32",
            AttributeKind::Uv => "uv.f32",
            AttributeKind::Color => "colors.u8",
        }
    }
    pub fn corners_file_name(self) -> &'static str {
        match self {
            AttributeKind::Normal => "normals.corners.u32",
            AttributeKind::Uv => "uv.corners.u32",
            AttributeKind::Color => "colors.corners.u32",
        }
    }
    /// Bytes per table entry.
    pub fn element_bytes(self) -> usize {
        match self {
            AttributeKind::Normal => 12,
            AttributeKind::Uv => 8,
            AttributeKind::Color => 4,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            AttributeKind::Normal => "normal",
            AttributeKind::Uv => "uv",
            AttributeKind::Color => "color",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AttributeMeta {
    pub kind: AttributeKind,
    /// Entries in the attribute table.
    pub count: u64,
    /// True when a corner file maps each triangle corner to a table entry.
    pub per_corner: bool,
}

/// A material referenced by triangles (index = value in `materials.u32`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct MaterialRef {
    pub name: String,
    /// Linear RGBA base colour factor.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base_color: Option<[f32; 4]>,
    /// Diffuse / base-colour texture, as written in the source (relative to it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diffuse_texture: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub metallic: Option<f32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub roughness: Option<f32>,
}

/// What the importer did to the input, for the user and the manifest.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ImportReport {
    pub format: String,
    pub input_vertices: u64,
    pub input_faces: u64,
    /// Input vertices merged into an earlier one with the same position.
    pub welded_vertices: u64,
    /// Polygons with more than three corners, fan-triangulated.
    pub triangulated_polygons: u64,
    /// Triangles dropped because two corners are the same vertex after welding,
    /// and faces with fewer than three corners.
    pub dropped_degenerate: u64,
    /// Elements or primitives skipped (e.g. a range-scan `camera`, glTF lines).
    pub skipped: Vec<String>,
    pub warnings: Vec<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StoreMeta {
    pub format: String,
    pub version: u32,
    pub vertices: u64,
    pub triangles: u64,
    /// Axis-aligned bounds of all vertices, object units: `[min, max]`.
    pub bbox: [[f32; 3]; 2],
    /// `input`, `morton` or `spectral`.
    pub order: String,
    pub source: String,
    pub attributes: Vec<AttributeMeta>,
    pub materials: Vec<MaterialRef>,
    /// True when `materials.u32` exists.
    pub triangle_materials: bool,
    pub report: ImportReport,
}

impl StoreMeta {
    pub fn attribute(&self, kind: AttributeKind) -> Option<&AttributeMeta> {
        self.attributes.iter().find(|a| a.kind == kind)
    }
}

/// Streams `T` records into a file; nothing is kept in memory but the buffer.
pub struct ArrayWriter<T: bytemuck::Pod> {
    path: PathBuf,
    out: BufWriter<File>,
    count: u64,
    _t: PhantomData<T>,
}

impl<T: bytemuck::Pod> ArrayWriter<T> {
    pub fn create(path: impl Into<PathBuf>) -> Result<Self, StoreError> {
        let path = path.into();
        let f = File::create(&path).map_err(|e| StoreError::io(&path, e))?;
        Ok(ArrayWriter { out: BufWriter::with_capacity(1 << 20, f), path, count: 0, _t: PhantomData })
    }
    #[inline]
    pub fn push(&mut self, v: &T) -> Result<(), StoreError> {
        self.count += 1;
        self.out.write_all(bytemuck::bytes_of(v)).map_err(|e| StoreError::io(&self.path, e))
    }
    pub fn extend(&mut self, vs: &[T]) -> Result<(), StoreError> {
        self.count += vs.len() as u64;
        self.out.write_all(bytemuck::cast_slice(vs)).map_err(|e| StoreError::io(&self.path, e))
    }
    pub fn count(&self) -> u64 {
        self.count
    }
    pub fn path(&self) -> &Path {
        &self.path
    }
    /// Flush and fsync; returns the number of records written.
    pub fn finish(self) -> Result<u64, StoreError> {
        let path = self.path;
        let f = self.out.into_inner().map_err(|e| StoreError::io(&path, e.into_error()))?;
        f.sync_all().map_err(|e| StoreError::io(&path, e))?;
        Ok(self.count)
    }
}

/// A read-only mapped array of `T`. Empty files are not mapped.
pub struct MappedArray<T: bytemuck::Pod> {
    map: Option<Mmap>,
    _t: PhantomData<T>,
}

impl<T: bytemuck::Pod> MappedArray<T> {
    /// Map `path`, which must hold exactly `count` records.
    pub fn open(path: &Path, count: u64) -> Result<Self, StoreError> {
        let f = File::open(path).map_err(|e| StoreError::io(path, e))?;
        let len = f.metadata().map_err(|e| StoreError::io(path, e))?.len();
        let want = count.checked_mul(std::mem::size_of::<T>() as u64);
        if want != Some(len) {
            return Err(StoreError::invalid(
                path,
                format!("file has {len} bytes, meta.json says {count} records of {} bytes", std::mem::size_of::<T>()),
            ));
        }
        if len == 0 {
            return Ok(MappedArray { map: None, _t: PhantomData });
        }
        // SAFETY: the file belongs to a store jnd wrote; nobody else truncates it
        // while it is mapped (see module docs).
        let map = unsafe { Mmap::map(&f) }.map_err(|e| StoreError::io(path, e))?;
        Ok(MappedArray { map: Some(map), _t: PhantomData })
    }
    /// Drop the mapped pages from the resident set; they are read back
    /// from the file on the next access.
    pub fn release(&self) {
        if let Some(m) = &self.map {
            // SAFETY: a read-only file mapping; nothing is lost.
            let _ = unsafe { m.unchecked_advise(memmap2::UncheckedAdvice::DontNeed) };
        }
    }

    pub fn as_slice(&self) -> &[T] {
        match &self.map {
            // Page-aligned map of an exact multiple of size_of::<T>(): the cast cannot fail.
            Some(m) => bytemuck::cast_slice(&m[..]),
            None => &[],
        }
    }
}

/// An attribute of an opened store.
pub struct AttributeData {
    pub meta: AttributeMeta,
    /// Raw table bytes: `count * kind.element_bytes()`.
    table: MappedArray<u8>,
    corners: Option<MappedArray<[u32; 3]>>,
}

impl AttributeData {
    pub fn table_bytes(&self) -> &[u8] {
        self.table.as_slice()
    }
    pub fn normals(&self) -> Option<&[[f32; 3]]> {
        (self.meta.kind == AttributeKind::Normal).then(|| bytemuck::cast_slice(self.table.as_slice()))
    }
    pub fn uvs(&self) -> Option<&[[f32; 2]]> {
        (self.meta.kind == AttributeKind::Uv).then(|| bytemuck::cast_slice(self.table.as_slice()))
    }
    pub fn colors(&self) -> Option<&[[u8; 4]]> {
        (self.meta.kind == AttributeKind::Color).then(|| bytemuck::cast_slice(self.table.as_slice()))
    }
    /// Per-corner indices into the table, when the attribute is per corner.
    pub fn corners(&self) -> Option<&[[u32; 3]]> {
        self.corners.as_ref().map(|c| c.as_slice())
    }
    /// Table index of corner `k` of triangle `t` whose vertex is `v`.
    pub fn index(&self, t: usize, k: usize, v: u32) -> u32 {
        match self.corners() {
            Some(c) => c[t][k],
            None => v,
        }
    }
}

/// An opened, validated mesh store.
pub struct MeshStore {
    pub dir: PathBuf,
    pub meta: StoreMeta,
    positions: MappedArray<[f32; 3]>,
    triangles: MappedArray<[u32; 3]>,
    materials: Option<MappedArray<u32>>,
    attributes: Vec<AttributeData>,
}

impl MeshStore {
    pub fn open(dir: impl AsRef<Path>) -> Result<MeshStore, StoreError> {
        let dir = dir.as_ref().to_path_buf();
        let meta_path = dir.join("meta.json");
        let text = fs::read_to_string(&meta_path).map_err(|e| StoreError::io(&meta_path, e))?;
        let meta: StoreMeta =
            serde_json::from_str(&text).map_err(|e| StoreError::invalid(&meta_path, e.to_string()))?;
        if meta.format != STORE_FORMAT || meta.version != STORE_VERSION {
            return Err(StoreError::invalid(
                &meta_path,
                format!("format {} version {} (this jnd reads {STORE_FORMAT} version {STORE_VERSION})", meta.format, meta.version),
            ));
        }
        let positions = MappedArray::open(&dir.join("positions.f32"), meta.vertices)?;
        let triangles = MappedArray::<[u32; 3]>::open(&dir.join("triangles.u32"), meta.triangles)?;
        check_indices(&dir.join("triangles.u32"), triangles.as_slice(), meta.vertices)?;
        let materials = if meta.triangle_materials {
            let p = dir.join("materials.u32");
            let m = MappedArray::<u32>::open(&p, meta.triangles)?;
            if let Some(bad) = m.as_slice().iter().find(|&&i| i as usize >= meta.materials.len()) {
                return Err(StoreError::invalid(p, format!("material index {bad} out of range")));
            }
            Some(m)
        } else {
            None
        };
        let mut attributes = Vec::new();
        for a in &meta.attributes {
            let table_path = dir.join(a.kind.file_name());
            let table = MappedArray::<u8>::open(
                &table_path,
                a.count.checked_mul(a.kind.element_bytes() as u64).unwrap_or(u64::MAX),
            )?;
            let corners = if a.per_corner {
                let p = dir.join(a.kind.corners_file_name());
                let c = MappedArray::<[u32; 3]>::open(&p, meta.triangles)?;
                check_indices(&p, c.as_slice(), a.count)?;
                Some(c)
            } else {
                if a.count != meta.vertices {
                    return Err(StoreError::invalid(&table_path, "per-vertex attribute count differs from vertex count"));
                }
                None
            };
            attributes.push(AttributeData { meta: a.clone(), table, corners });
        }
        Ok(MeshStore { dir, meta, positions, triangles, materials, attributes })
    }

    /// Drop the positions' and triangles' mapped pages from the resident set.
    pub fn release(&self) {
        self.positions.release();
        self.triangles.release();
    }

    pub fn positions(&self) -> &[[f32; 3]] {
        self.positions.as_slice()
    }
    pub fn triangles(&self) -> &[[u32; 3]] {
        self.triangles.as_slice()
    }
    pub fn triangle_materials(&self) -> Option<&[u32]> {
        self.materials.as_ref().map(|m| m.as_slice())
    }
    pub fn attribute(&self, kind: AttributeKind) -> Option<&AttributeData> {
        self.attributes.iter().find(|a| a.meta.kind == kind)
    }
    pub fn attributes(&self) -> &[AttributeData] {
        &self.attributes
    }
}

fn check_indices(path: &Path, tris: &[[u32; 3]], bound: u64) -> Result<(), StoreError> {
    if let Some((t, tri)) = tris.iter().enumerate().find(|(_, t)| t.iter().any(|&i| i as u64 >= bound)) {
        return Err(StoreError::invalid(path, format!("triangle {t} has index {tri:?} out of range (< {bound})")));
    }
    Ok(())
}

/// A directory being written; [`StagedDir::commit`] renames it into place.
pub struct StagedDir {
    pub tmp: PathBuf,
    pub dest: PathBuf,
    committed: bool,
}

impl StagedDir {
    /// A fresh temporary directory beside `dest` (same file system, so the
    /// final rename is atomic).
    pub fn new(dest: impl Into<PathBuf>) -> Result<StagedDir, StoreError> {
        let dest: PathBuf = dest.into();
        let parent = match dest.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        fs::create_dir_all(&parent).map_err(|e| StoreError::io(&parent, e))?;
        let name = dest.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "store".into());
        for attempt in 0..1000u32 {
            let tmp = parent.join(format!(".{name}.tmp-{}-{attempt}", std::process::id()));
            match fs::create_dir(&tmp) {
                Ok(()) => return Ok(StagedDir { tmp, dest, committed: false }),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
                Err(e) => return Err(StoreError::io(&tmp, e)),
            }
        }
        Err(StoreError::invalid(&parent, "could not create a temporary directory"))
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.tmp.join(name)
    }

    /// Replace `dest` by the staged directory; fsyncs the parent.
    pub fn commit(mut self) -> Result<PathBuf, StoreError> {
        sync_dir(&self.tmp)?;
        if self.dest.exists() {
            let old = self.tmp.with_extension("old");
            fs::rename(&self.dest, &old).map_err(|e| StoreError::io(&self.dest, e))?;
            fs::rename(&self.tmp, &self.dest).map_err(|e| StoreError::io(&self.dest, e))?;
            let _ = fs::remove_dir_all(&old);
        } else {
            fs::rename(&self.tmp, &self.dest).map_err(|e| StoreError::io(&self.dest, e))?;
        }
        if let Some(parent) = self.dest.parent() {
            if !parent.as_os_str().is_empty() {
                sync_dir(parent)?;
            }
        }
        self.committed = true;
        Ok(self.dest.clone())
    }
}

impl Drop for StagedDir {
    fn drop(&mut self) {
        if !self.committed {
            let _ = fs::remove_dir_all(&self.tmp);
        }
    }
}

/// The folder a file lives in (`.` for a bare name).
pub fn parent_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// A hidden temporary name beside `path`, on the same file system, for
/// writing a file that [`commit_file`] then renames into place.
pub fn temp_sibling(path: &Path) -> PathBuf {
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("out");
    parent_dir(path).join(format!(".{name}.tmp-{}", std::process::id()))
}

/// fsync `tmp`, rename it to `path` and fsync the folder: a reader sees the
/// whole old file or the whole new one. `tmp` is removed on failure.
pub fn commit_file(tmp: &Path, path: &Path) -> Result<(), StoreError> {
    let done = File::open(tmp).and_then(|f| f.sync_all()).and_then(|_| fs::rename(tmp, path));
    if let Err(e) = done {
        let _ = fs::remove_file(tmp);
        return Err(StoreError::io(path, e));
    }
    sync_dir(&parent_dir(path))
}

/// Write `bytes` to `path` atomically ([`temp_sibling`] + [`commit_file`]).
pub fn write_file_atomic(path: &Path, bytes: &[u8]) -> Result<(), StoreError> {
    let tmp = temp_sibling(path);
    if let Err(e) = fs::write(&tmp, bytes) {
        let _ = fs::remove_file(&tmp);
        return Err(StoreError::io(path, e));
    }
    commit_file(&tmp, path)
}

pub fn sync_dir(dir: &Path) -> Result<(), StoreError> {
    File::open(dir).and_then(|d| d.sync_all()).map_err(|e| StoreError::io(dir, e))
}

pub fn write_meta(dir: &Path, meta: &StoreMeta) -> Result<(), StoreError> {
    let p = dir.join("meta.json");
    let text = serde_json::to_string_pretty(meta).map_err(|e| StoreError::invalid(&p, e.to_string()))?;
    let mut f = File::create(&p).map_err(|e| StoreError::io(&p, e))?;
    f.write_all(text.as_bytes()).and_then(|_| f.sync_all()).map_err(|e| StoreError::io(&p, e))
}

/// Length of a bounding box's diagonal, object units (f64).
pub fn bbox_diagonal(bbox: [[f32; 3]; 2]) -> f64 {
    (0..3).map(|k| (bbox[1][k] as f64 - bbox[0][k] as f64).powi(2)).sum::<f64>().sqrt()
}

/// Bounding box of a set of points; `[[0;3];2]` when empty.
pub fn bbox_of(points: impl Iterator<Item = [f32; 3]>) -> [[f32; 3]; 2] {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    let mut any = false;
    for p in points {
        any = true;
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    if any { [lo, hi] } else { [[0.0; 3]; 2] }
}
