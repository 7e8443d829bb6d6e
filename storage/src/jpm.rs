//! The `.jpm` progressive-mesh file (DESIGN §4, `docs/jpm.md`): writer,
//! bounds-checked reader, and refinement (applying vertex splits).
//!
//! A progressive mesh is a base mesh plus vertex splits ordered coarse to
//! fine (Hoppe 1996). Vertices are numbered base first, then one new vertex
//! per split; triangles likewise (base first, then those each split adds).
//! Split `j` splits vertex `vertex` (which must already exist): `vertex`
//! moves back to `vertex_at`, a new vertex `base_vertices + j` appears at
//! `new_at`, each triangle in `moved` has its `vertex` corner renamed to the
//! new vertex, and `new_triangles` are appended. Applying all splits gives
//! the input mesh exactly; `vertex_order` and `triangle_order` map file
//! numbering back to the input's.
//!
//! Attributes (normals, uv, colours) live in *wedges*: a wedge is one
//! vertex's attribute tuple on one side of its seams, and every triangle
//! corner names one. Wedges are numbered base first, then in the order
//! splits first name them; a split lists the wedges it introduces, the
//! target's other triangles (its `ring`), and the wedge of every corner it
//! changes: the new-vertex corner of each moved triangle, the `vertex`
//! corner of each ring triangle and all corners of its new triangles.
//!
//! Every count and offset is checked against the bytes present before it is
//! used or allocated; a truncated or corrupt file gives a [`JpmError`], never
//! a panic. The reader works on a byte slice (a memory map, or the prefix a
//! streaming client fetched, with pages decoded from their own bytes);
//! [`Closure`] finds what a set of splits needs, so a client can apply
//! only some of them.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use rayon::prelude::*;

use crate::error::StoreError;
pub use crate::normal_cone::NormalCone;

pub const MAGIC: [u8; 8] = *b"JNDPM\0\r\n";
pub const VERSION: u32 = 4;
pub const HEADER_BYTES: usize = 136;
pub const PAGE_ENTRY_BYTES: usize = 64;
/// Default page size: 64 KiB of split records.
pub const DEFAULT_PAGE_BYTES: usize = 64 << 10;
/// Fixed part of a split record: vertex, four counts, two positions,
/// error, distance, radius, previous split, normal cone.
pub const SPLIT_FIXED_BYTES: usize = PREVIOUS_AT + 4 + 8;
/// Where `previous` sits in a split record: after the vertex, the four
/// counts, two positions, error, distance and radius.
const PREVIOUS_AT: usize = 4 + 2 + 2 + 2 + 2 + 12 + 12 + 4 + 4 + 4;

/// `previous` of a split record for a vertex not split before.
const NO_SPLIT: u32 = u32::MAX;

/// The previous split of each vertex, along the file's split order.
pub struct PreviousSplits {
    last: Vec<Option<u32>>,
}

impl PreviousSplits {
    pub fn new(base_vertices: usize) -> PreviousSplits {
        PreviousSplits { last: vec![None; base_vertices] }
    }

    /// Split `j` splits `vertex`: its previous split of that vertex
    /// (`None` for an unknown vertex, which the reader rejects anyway).
    pub fn next(&mut self, j: u32, vertex: u32) -> Option<u32> {
        let p = self.last.get_mut(vertex as usize).and_then(|l| l.replace(j));
        self.last.push(None);
        p
    }
}

/// Fill every split's `previous` (an in-memory progressive mesh).
pub fn link_previous(splits: &mut [Split], base_vertices: usize) {
    let mut prev = PreviousSplits::new(base_vertices);
    for (j, s) in splits.iter_mut().enumerate() {
        s.previous = prev.next(j as u32, s.vertex);
    }
}

/// The attributes a wedge carries, as bit flags; a wedge's values are f32,
/// in this order: normal xyz, uv, colour RGBA in 0…1.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct AttributeLayout(pub u32);

impl AttributeLayout {
    pub const NORMAL: u32 = 1;
    pub const UV: u32 = 2;
    pub const COLOR: u32 = 4;
    pub fn has(self, flag: u32) -> bool {
        self.0 & flag != 0
    }
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }
    /// f32 values per wedge.
    pub fn components(self) -> usize {
        3 * self.has(Self::NORMAL) as usize + 2 * self.has(Self::UV) as usize + 4 * self.has(Self::COLOR) as usize
    }
    /// Where the normal, uv and colour start inside a wedge.
    pub fn normal_at(self) -> Option<usize> {
        self.has(Self::NORMAL).then_some(0)
    }
    pub fn uv_at(self) -> Option<usize> {
        self.has(Self::UV).then(|| 3 * self.has(Self::NORMAL) as usize)
    }
    pub fn color_at(self) -> Option<usize> {
        self.has(Self::COLOR).then(|| 3 * self.has(Self::NORMAL) as usize + 2 * self.has(Self::UV) as usize)
    }
}

/// One vertex split.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Split {
    pub vertex: u32,
    pub vertex_at: [f32; 3],
    pub new_at: [f32; 3],
    /// Triangles whose `vertex` corner becomes the new vertex.
    pub moved: Vec<u32>,
    pub new_triangles: Vec<[u32; 3]>,
    /// Geometric error of the mesh before this split, object units.
    pub error: f32,
    /// Closer than this (object units) the split must be applied to stay
    /// under 1 JND; `+inf` = always.
    pub split_distance: f32,
    /// Radius of the region the split changes, around `vertex_at`: every
    /// vertex of the triangles it changes, before and after it, lies within.
    pub radius: f32,
    /// Bounds the normals of those triangles, before and after the split
    /// ([`NormalCone::ALL`] in a file of an open surface, whose back sides
    /// can be seen).
    pub normals: NormalCone,
    /// The previous split of `vertex` (file index), if any. The writer
    /// fills it from the order it writes; with the split that created
    /// `vertex`, the triangles it moves and keeps and the vertices of its
    /// new triangles, it is all this split depends on (see
    /// [`JpmReader::dependencies`]).
    pub previous: Option<u32>,
    /// With attributes: the target's other triangles, which keep `vertex`.
    pub ring: Vec<u32>,
    /// Values of the wedges this split introduces (components × count).
    pub new_wedges: Vec<f32>,
    /// Wedge of each moved triangle's new-vertex corner.
    pub moved_wedges: Vec<u32>,
    /// Wedge of each ring triangle's `vertex` corner.
    pub ring_wedges: Vec<u32>,
    /// Wedges of the new triangles' corners.
    pub new_triangle_wedges: Vec<[u32; 3]>,
}

impl Split {
    fn bytes(&self) -> usize {
        let lists = 4 * self.moved.len() + 12 * self.new_triangles.len() + 4 * self.ring.len() + 4 * self.new_wedges.len();
        SPLIT_FIXED_BYTES + lists + 4 * self.moved_wedges.len() + 4 * self.ring_wedges.len() + 12 * self.new_triangle_wedges.len()
    }
}

/// Per page: where its records are and what they cover.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PageEntry {
    pub offset: u64,
    pub bytes: u32,
    pub first_split: u32,
    pub splits: u32,
    pub center: [f32; 3],
    pub radius: f32,
    pub max_split_distance: f32,
    pub max_error: f32,
    /// Bounds its splits' normal cones.
    pub normals: NormalCone,
    /// File id of the first triangle and first wedge its splits add, so a
    /// page can be applied without the pages before it.
    pub first_triangle: u32,
    pub first_wedge: u32,
}

/// A whole progressive mesh in memory.
#[derive(Debug, Clone, PartialEq)]
pub struct ProgressiveMesh {
    pub base_positions: Vec<[f32; 3]>,
    pub base_triangles: Vec<[u32; 3]>,
    pub splits: Vec<Split>,
    /// File vertex → input vertex.
    pub vertex_order: Vec<u32>,
    /// File triangle → input triangle.
    pub triangle_order: Vec<u32>,
    pub bbox: [[f32; 3]; 2],
    pub layout: AttributeLayout,
    /// Base wedge values (`layout.components()` each).
    pub base_wedges: Vec<f32>,
    /// Per base triangle, the wedge of each corner (empty without attributes).
    pub base_corner_wedges: Vec<[u32; 3]>,
}

#[derive(Debug, thiserror::Error)]
pub enum JpmError {
    #[error("not a .jpm file (bad magic)")]
    Magic,
    #[error(".jpm version {0}; this jnd reads version {VERSION}")]
    Version(u32),
    #[error("{what} at byte {offset} ({len} bytes) lies outside the {file} bytes present")]
    OutOfBounds { what: &'static str, offset: u64, len: u64, file: u64 },
    #[error("split {split}: {msg}")]
    BadSplit { split: u64, msg: String },
    #[error("{0}")]
    Invalid(String),
}

fn put_u32(w: &mut Vec<u8>, v: u32) {
    w.extend_from_slice(&v.to_le_bytes());
}
fn put_u64(w: &mut Vec<u8>, v: u64) {
    w.extend_from_slice(&v.to_le_bytes());
}
fn put_f32(w: &mut Vec<u8>, v: f32) {
    w.extend_from_slice(&v.to_le_bytes());
}

/// Where a writer takes split records from, in file order.
/// `Sync`: the writer reads splits from several threads at once.
pub trait SplitSource: Sync {
    fn len(&self) -> usize;
    /// Split `i`, written into `out` (its lists reused).
    fn split(&self, i: usize, out: &mut Split);
}

impl SplitSource for Vec<Split> {
    fn len(&self) -> usize {
        Vec::len(self)
    }
    fn split(&self, i: usize, out: &mut Split) {
        out.clone_from(&self[i]);
    }
}

/// Everything of a `.jpm` but its splits.
pub struct JpmParts<'a> {
    pub base_positions: &'a [[f32; 3]],
    pub base_triangles: &'a [[u32; 3]],
    pub vertex_order: &'a [u32],
    pub triangle_order: &'a [u32],
    pub bbox: [[f32; 3]; 2],
    pub layout: AttributeLayout,
    pub base_wedges: &'a [f32],
    pub base_corner_wedges: &'a [[u32; 3]],
}

/// What the page index pass finds.
struct Index {
    entries: Vec<PageEntry>,
    wedge_values: u64,
}

/// Pages of at most `page_bytes` of split records (a split larger than a
/// page gets a page of its own), in order, so a split depends only on
/// splits of earlier pages or of its own page; with each page's bounding
/// sphere (around the mean of its splits' `vertex_at`, enclosing each
/// split's region), largest distance and error, and the ids of the first
/// triangle and wedge its splits add. One pass over the splits; memory:
/// one page, and what `in_chunks` holds of one chunk.
fn page_index(splits: &dyn SplitSource, page_bytes: usize, base_triangles: u64, base_wedges: u64, k: usize) -> Index {
    let mut entries: Vec<PageEntry> = Vec::new();
    let mut page: Vec<([f32; 3], f32, NormalCone)> = Vec::new();
    let (mut start, mut size, mut offset) = (0usize, 0usize, 0u64);
    let mut max_d: f32 = 0.0;
    let mut max_e: f32 = 0.0;
    let mut wedge_values = 0u64;
    let (mut tris, mut wedges) = (base_triangles, base_wedges);
    let mut first = (tris, wedges);
    let mut close = |start: usize, page: &mut Vec<([f32; 3], f32, NormalCone)>, size: usize, max_d: f32, max_e: f32, offset: &mut u64, first: (u64, u64)| {
        let n = page.len() as f64;
        let mut c = [0f64; 3];
        for (p, _, _) in page.iter() {
            for k in 0..3 {
                c[k] += p[k] as f64 / n;
            }
        }
        let r = page.iter().map(|(p, r, _)| (0..3).map(|k| (p[k] as f64 - c[k]).powi(2)).sum::<f64>().sqrt() as f32 + r).fold(0.0f32, f32::max);
        entries.push(PageEntry {
            offset: *offset,
            bytes: size as u32,
            first_split: start as u32,
            splits: page.len() as u32,
            center: c.map(|v| v as f32),
            radius: r,
            max_split_distance: max_d,
            max_error: max_e,
            normals: NormalCone::union(page.iter().map(|x| x.2)),
            first_triangle: first.0 as u32,
            first_wedge: first.1 as u32,
        });
        *offset += size as u64;
        page.clear();
    };
    let meta = |s: &Split| PageMeta { bytes: s.bytes(), new_triangles: s.new_triangles.len(), new_wedge_values: s.new_wedges.len(), split_distance: s.split_distance, error: s.error, vertex_at: s.vertex_at, radius: s.radius, normals: s.normals };
    for (i, s) in in_chunks(splits, meta).enumerate() {
        let b = s.bytes;
        if size > 0 && size + b > page_bytes {
            close(start, &mut page, size, max_d, max_e, &mut offset, first);
            start = i;
            size = 0;
            max_d = 0.0;
            max_e = 0.0;
            first = (tris, wedges);
        }
        tris += s.new_triangles as u64;
        if k > 0 {
            wedges += (s.new_wedge_values / k) as u64;
        }
        size += b;
        max_d = max_d.max(s.split_distance);
        max_e = max_e.max(s.error);
        wedge_values += s.new_wedge_values as u64;
        page.push((s.vertex_at, s.radius, s.normals));
    }
    if !page.is_empty() {
        close(start, &mut page, size, max_d, max_e, &mut offset, first);
    }
    Index { entries, wedge_values }
}

/// What the page index needs of a split.
struct PageMeta {
    bytes: usize,
    new_triangles: usize,
    new_wedge_values: usize,
    split_distance: f32,
    error: f32,
    vertex_at: [f32; 3],
    radius: f32,
    normals: NormalCone,
}

/// Splits read this many at a time, in parallel, by the writer's passes:
/// what it holds at once (a chunk's records) stays bounded.
const WRITE_CHUNK: usize = 4096;

/// `f` of every split, in order: each chunk of `WRITE_CHUNK` splits read
/// and mapped in parallel (one `Split` buffer per thread), then yielded.
fn in_chunks<'a, T: Send + 'a>(splits: &'a dyn SplitSource, f: impl Fn(&Split) -> T + Sync + 'a) -> impl Iterator<Item = T> + 'a {
    (0..splits.len()).step_by(WRITE_CHUNK).flat_map(move |start| {
        let end = (start + WRITE_CHUNK).min(splits.len());
        let chunk: Vec<T> = (start..end)
            .into_par_iter()
            .map_init(Split::default, |s, i| {
                splits.split(i, s);
                f(s)
            })
            .collect();
        chunk
    })
}

fn u16_count(n: usize, what: &str) -> std::io::Result<[u8; 2]> {
    u16::try_from(n).map(u16::to_le_bytes).map_err(|_| std::io::Error::new(std::io::ErrorKind::InvalidData, format!("a split with {n} {what} (at most {} fit a record)", u16::MAX)))
}

/// Write a `.jpm` (layout in `docs/jpm.md`) to `w`: two passes over the
/// splits (page index, then records), so no split list is held.
pub fn write_jpm(w: &mut impl Write, parts: &JpmParts, splits: &dyn SplitSource, page_bytes: usize) -> std::io::Result<()> {
    let k = parts.layout.components();
    let base_wedges = if k == 0 { 0 } else { parts.base_wedges.len() / k };
    let Index { mut entries, wedge_values } = page_index(splits, page_bytes.max(SPLIT_FIXED_BYTES), parts.base_triangles.len() as u64, base_wedges as u64, k);
    let full_wedges = if k == 0 { 0 } else { base_wedges as u64 + wedge_values / k as u64 };
    let invalid = |m: String| std::io::Error::new(std::io::ErrorKind::InvalidData, m);
    if full_wedges > u32::MAX as u64 {
        return Err(invalid(format!("{full_wedges} wedges do not fit a .jpm")));
    }
    let index_bytes = entries.len() * PAGE_ENTRY_BYTES;
    let base_pos_off = (HEADER_BYTES + index_bytes) as u64;
    let base_tri_off = base_pos_off + 12 * parts.base_positions.len() as u64;
    let base_wedge_off = base_tri_off + 12 * parts.base_triangles.len() as u64;
    let base_corner_off = base_wedge_off + 4 * parts.base_wedges.len() as u64;
    let vorder_off = base_corner_off + 12 * parts.base_corner_wedges.len() as u64;
    let torder_off = vorder_off + 4 * parts.vertex_order.len() as u64;
    let pages_off = torder_off + 4 * parts.triangle_order.len() as u64;
    for e in entries.iter_mut() {
        e.offset += pages_off;
    }
    let mut h = Vec::with_capacity(HEADER_BYTES + index_bytes);
    h.extend_from_slice(&MAGIC);
    put_u32(&mut h, VERSION);
    put_u32(&mut h, HEADER_BYTES as u32);
    put_u32(&mut h, parts.base_positions.len() as u32);
    put_u32(&mut h, parts.base_triangles.len() as u32);
    put_u32(&mut h, splits.len() as u32);
    put_u32(&mut h, entries.len() as u32);
    for k in 0..3 {
        put_f32(&mut h, parts.bbox[0][k]);
    }
    for k in 0..3 {
        put_f32(&mut h, parts.bbox[1][k]);
    }
    put_u64(&mut h, base_pos_off);
    put_u64(&mut h, base_tri_off);
    put_u64(&mut h, vorder_off);
    put_u64(&mut h, torder_off);
    put_u64(&mut h, pages_off);
    put_u32(&mut h, parts.vertex_order.len() as u32);
    put_u32(&mut h, parts.triangle_order.len() as u32);
    put_u32(&mut h, parts.layout.0);
    put_u32(&mut h, base_wedges as u32);
    put_u32(&mut h, full_wedges as u32);
    put_u32(&mut h, 0);
    put_u64(&mut h, base_wedge_off);
    put_u64(&mut h, base_corner_off);
    debug_assert_eq!(h.len(), HEADER_BYTES);
    for e in &entries {
        put_u64(&mut h, e.offset);
        put_u32(&mut h, e.bytes);
        put_u32(&mut h, e.first_split);
        put_u32(&mut h, e.splits);
        for v in e.center {
            put_f32(&mut h, v);
        }
        put_f32(&mut h, e.radius);
        put_f32(&mut h, e.max_split_distance);
        put_f32(&mut h, e.max_error);
        put_u32(&mut h, 0);
        put_u32(&mut h, e.first_triangle);
        put_u32(&mut h, e.first_wedge);
        h.extend_from_slice(&e.normals.to_bytes());
    }
    w.write_all(&h)?;
    w.write_all(bytemuck::cast_slice(parts.base_positions))?;
    w.write_all(bytemuck::cast_slice(parts.base_triangles))?;
    w.write_all(bytemuck::cast_slice(parts.base_wedges))?;
    w.write_all(bytemuck::cast_slice(parts.base_corner_wedges))?;
    w.write_all(bytemuck::cast_slice(parts.vertex_order))?;
    w.write_all(bytemuck::cast_slice(parts.triangle_order))?;
    // Records are encoded in parallel, `previous` left open; it follows
    // from the order and is filled in as they are written.
    let encode = |s: &Split| -> Result<(u32, Vec<u8>), String> {
        let mut body = Vec::with_capacity(s.bytes());
        put_u32(&mut body, s.vertex);
        for (n, what) in [(s.moved.len(), "moved triangles"), (s.new_triangles.len(), "new triangles"), (s.ring.len(), "ring triangles"), (if k == 0 { 0 } else { s.new_wedges.len() / k }, "new wedges")] {
            body.extend_from_slice(&u16_count(n, what).map_err(|e| e.to_string())?);
        }
        for v in s.vertex_at.iter().chain(s.new_at.iter()) {
            put_f32(&mut body, *v);
        }
        put_f32(&mut body, s.error);
        put_f32(&mut body, s.split_distance);
        put_f32(&mut body, s.radius);
        debug_assert_eq!(body.len(), PREVIOUS_AT);
        put_u32(&mut body, NO_SPLIT);
        body.extend_from_slice(&s.normals.to_bytes());
        let with_wedges = k > 0;
        let consistent = if with_wedges {
            s.new_wedges.len() % k == 0 && s.moved_wedges.len() == s.moved.len() && s.ring_wedges.len() == s.ring.len() && s.new_triangle_wedges.len() == s.new_triangles.len()
        } else {
            s.new_wedges.is_empty() && s.moved_wedges.is_empty() && s.ring_wedges.is_empty() && s.new_triangle_wedges.is_empty()
        };
        if !consistent {
            return Err("its wedge lists do not match its triangle lists and the layout".into());
        }
        let lists = s.moved.iter().chain(s.new_triangles.iter().flatten()).chain(s.ring.iter());
        for &v in lists {
            put_u32(&mut body, v);
        }
        for &v in &s.new_wedges {
            put_f32(&mut body, v);
        }
        for &v in s.moved_wedges.iter().chain(s.ring_wedges.iter()).chain(s.new_triangle_wedges.iter().flatten()) {
            put_u32(&mut body, v);
        }
        debug_assert_eq!(body.len(), s.bytes());
        Ok((s.vertex, body))
    };
    let mut prev = PreviousSplits::new(parts.base_positions.len());
    for (i, record) in in_chunks(splits, encode).enumerate() {
        let (vertex, mut body) = record.map_err(|m| invalid(format!("split {i}: {m}")))?;
        let previous = prev.next(i as u32, vertex).unwrap_or(NO_SPLIT);
        body[PREVIOUS_AT..PREVIOUS_AT + 4].copy_from_slice(&previous.to_le_bytes());
        w.write_all(&body)?;
    }
    Ok(())
}

/// [`write_jpm`] to `path` atomically: temporary name, fsync, rename,
/// fsync the folder.
pub fn write_jpm_file(path: &Path, parts: &JpmParts, splits: &dyn SplitSource, page_bytes: usize) -> Result<(), StoreError> {
    let tmp = crate::store::temp_sibling(path);
    let written = (|| {
        let mut w = BufWriter::with_capacity(1 << 20, File::create(&tmp)?);
        write_jpm(&mut w, parts, splits, page_bytes)?;
        w.into_inner().map_err(|e| e.into_error()).map(drop)
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(StoreError::io(path, e));
    }
    crate::store::commit_file(&tmp, path)
}

impl ProgressiveMesh {
    fn parts(&self) -> JpmParts<'_> {
        JpmParts {
            base_positions: &self.base_positions,
            base_triangles: &self.base_triangles,
            vertex_order: &self.vertex_order,
            triangle_order: &self.triangle_order,
            bbox: self.bbox,
            layout: self.layout,
            base_wedges: &self.base_wedges,
            base_corner_wedges: &self.base_corner_wedges,
        }
    }

    /// Serialize (layout in `docs/jpm.md`).
    pub fn to_bytes(&self, page_bytes: usize) -> Vec<u8> {
        let mut out = Vec::new();
        write_jpm(&mut out, &self.parts(), &self.splits, page_bytes).expect("writing to memory");
        out
    }

    /// Write atomically: temporary name, fsync, rename, fsync the folder.
    pub fn write(&self, path: &Path, page_bytes: usize) -> Result<(), StoreError> {
        write_jpm_file(path, &self.parts(), &self.splits, page_bytes)
    }

    /// The base mesh with its attributes.
    pub fn base(&self) -> Refined {
        Refined {
            positions: self.base_positions.clone(),
            triangles: self.base_triangles.clone(),
            layout: self.layout,
            wedges: self.base_wedges.clone(),
            corner_wedges: self.base_corner_wedges.clone(),
        }
    }

    /// The mesh after the first `k` splits, with its attributes.
    pub fn refined(&self, k: usize) -> Refined {
        let mut m = self.base();
        for s in &self.splits[..k.min(self.splits.len())] {
            m.apply(s);
        }
        m
    }

    /// `wanted` and every split it needs (`Closure::of`), from these splits
    /// (read whole) and `reader`'s page index of the same file.
    pub fn closure(&self, reader: &JpmReader, wanted: impl IntoIterator<Item = u32>) -> Result<Vec<u32>, JpmError> {
        Closure::new(reader).of(wanted, &mut |p| {
            let e = reader.pages[p];
            Ok(self.splits[e.first_split as usize..(e.first_split + e.splits) as usize].to_vec())
        })
    }

    /// The mesh after the splits `chosen` (ascending ids of a set closed
    /// under what each needs, `Closure::of`), applied in file order on the
    /// file's own numbering and then compacted: live triangles in file
    /// order, the vertices and wedges they use in first-use order.
    pub fn refined_subset(&self, chosen: &[u32]) -> Refined {
        const NONE: u32 = u32::MAX;
        let comps = self.layout.components();
        let attrs = !self.layout.is_empty();
        // Where each split's new triangles and wedges start in the file's numbering.
        let (mut first_tri, mut first_wedge) = (Vec::with_capacity(self.splits.len()), Vec::with_capacity(self.splits.len()));
        let (mut t, mut w) = (self.base_triangles.len(), self.base_wedges.len() / comps.max(1));
        for sp in &self.splits {
            first_tri.push(t);
            first_wedge.push(w);
            t += sp.new_triangles.len();
            w += sp.new_wedges.len().checked_div(comps).unwrap_or(0);
        }
        let base_v = self.base_positions.len();
        let mut positions = self.base_positions.clone();
        positions.resize(base_v + self.splits.len(), [0.0; 3]);
        let mut triangles = self.base_triangles.clone();
        triangles.resize(t, [NONE; 3]);
        let mut corner_wedges = self.base_corner_wedges.clone();
        let mut wedges = self.base_wedges.clone();
        if attrs {
            corner_wedges.resize(t, [NONE; 3]);
            wedges.resize(w * comps, 0.0);
        }
        for &j in chosen {
            let sp = &self.splits[j as usize];
            let new = (base_v + j as usize) as u32;
            positions[sp.vertex as usize] = sp.vertex_at;
            positions[new as usize] = sp.new_at;
            for (i, &m) in sp.moved.iter().enumerate() {
                for k in 0..3 {
                    if triangles[m as usize][k] == sp.vertex {
                        triangles[m as usize][k] = new;
                        if attrs {
                            corner_wedges[m as usize][k] = sp.moved_wedges[i];
                        }
                    }
                }
            }
            let at = first_tri[j as usize];
            triangles[at..at + sp.new_triangles.len()].copy_from_slice(&sp.new_triangles);
            if attrs {
                for (i, &r) in sp.ring.iter().enumerate() {
                    for k in 0..3 {
                        if triangles[r as usize][k] == sp.vertex {
                            corner_wedges[r as usize][k] = sp.ring_wedges[i];
                        }
                    }
                }
                corner_wedges[at..at + sp.new_triangles.len()].copy_from_slice(&sp.new_triangle_wedges);
                let wa = first_wedge[j as usize] * comps;
                wedges[wa..wa + sp.new_wedges.len()].copy_from_slice(&sp.new_wedges);
            }
        }
        // Compact.
        let mut vmap = vec![NONE; positions.len()];
        let mut wmap = vec![NONE; if attrs { w } else { 0 }];
        let mut out = Refined { positions: Vec::new(), triangles: Vec::new(), layout: self.layout, wedges: Vec::new(), corner_wedges: Vec::new() };
        for (f, tri) in triangles.iter().enumerate() {
            if tri[0] == NONE {
                continue;
            }
            out.triangles.push(tri.map(|v| {
                if vmap[v as usize] == NONE {
                    vmap[v as usize] = out.positions.len() as u32;
                    out.positions.push(positions[v as usize]);
                }
                vmap[v as usize]
            }));
            if attrs {
                out.corner_wedges.push(corner_wedges[f].map(|x| {
                    if wmap[x as usize] == NONE {
                        wmap[x as usize] = (out.wedges.len() / comps) as u32;
                        out.wedges.extend_from_slice(&wedges[x as usize * comps..(x as usize + 1) * comps]);
                    }
                    wmap[x as usize]
                }));
            }
        }
        out
    }

    /// The mesh after the first `k` splits: (positions, triangles).
    pub fn refine(&self, k: usize) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
        let m = self.refined(k);
        (m.positions, m.triangles)
    }
}

/// A mesh at some level of a progressive mesh. Corner `k` of triangle `t`
/// has the attributes `wedges[c·w .. (c+1)·w]` with `c = corner_wedges[t][k]`
/// and `w = layout.components()`.
#[derive(Debug, Clone, PartialEq)]
pub struct Refined {
    pub positions: Vec<[f32; 3]>,
    pub triangles: Vec<[u32; 3]>,
    pub layout: AttributeLayout,
    pub wedges: Vec<f32>,
    pub corner_wedges: Vec<[u32; 3]>,
}

impl Refined {
    /// Apply one split (validated by the reader): a corner it names that
    /// is not at its vertex is left alone, never indexed out of range.
    pub fn apply(&mut self, s: &Split) {
        let new = self.positions.len() as u32;
        let attrs = !self.layout.is_empty();
        self.positions[s.vertex as usize] = s.vertex_at;
        self.positions.push(s.new_at);
        for (i, &m) in s.moved.iter().enumerate() {
            for k in 0..3 {
                if self.triangles[m as usize][k] == s.vertex {
                    self.triangles[m as usize][k] = new;
                    if attrs {
                        self.corner_wedges[m as usize][k] = s.moved_wedges[i];
                    }
                }
            }
        }
        if attrs {
            for (i, &r) in s.ring.iter().enumerate() {
                for k in 0..3 {
                    if self.triangles[r as usize][k] == s.vertex {
                        self.corner_wedges[r as usize][k] = s.ring_wedges[i];
                    }
                }
            }
            self.corner_wedges.extend_from_slice(&s.new_triangle_wedges);
            self.wedges.extend_from_slice(&s.new_wedges);
        }
        self.triangles.extend_from_slice(&s.new_triangles);
    }

    /// Attributes of corner `k` of triangle `t`.
    pub fn corner(&self, t: usize, k: usize) -> &[f32] {
        let w = self.layout.components();
        let c = self.corner_wedges[t][k] as usize;
        &self.wedges[c * w..(c + 1) * w]
    }
}

/// How far a refinement has come: the sizes a split is checked against.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MeshCounts {
    pub vertices: u64,
    pub triangles: u64,
    pub wedges: u64,
}

/// A checked view of a `.jpm` held in memory (or mapped).
pub struct JpmReader<'a> {
    data: &'a [u8],
    pub base_vertices: u32,
    pub base_triangles: u32,
    pub splits: u32,
    pub pages: Vec<PageEntry>,
    pub bbox: [[f32; 3]; 2],
    pub layout: AttributeLayout,
    pub base_wedges: u32,
    offsets: [u64; 7],
    /// Vertices, triangles and wedges of the full mesh.
    full: [u32; 3],
}

fn u32_at(d: &[u8], o: usize) -> u32 {
    u32::from_le_bytes([d[o], d[o + 1], d[o + 2], d[o + 3]])
}
fn u64_at(d: &[u8], o: usize) -> u64 {
    u64::from_le_bytes(d[o..o + 8].try_into().expect("8 bytes"))
}
fn f32_at(d: &[u8], o: usize) -> f32 {
    f32::from_bits(u32_at(d, o))
}

impl<'a> JpmReader<'a> {
    /// From the header alone (the first [`HEADER_BYTES`]): how many bytes
    /// the prefix — header, page index, base mesh — takes, so a client
    /// knows what to fetch before it can parse the index.
    pub fn prefix_len(data: &[u8]) -> Result<u64, JpmError> {
        if data.len() < HEADER_BYTES {
            return Err(JpmError::OutOfBounds { what: "header", offset: 0, len: HEADER_BYTES as u64, file: data.len() as u64 });
        }
        if data[0..8] != MAGIC {
            return Err(JpmError::Magic);
        }
        match u32_at(data, 8) {
            VERSION => Ok(u64_at(data, 72)),
            v => Err(JpmError::Version(v)),
        }
    }

    /// Parse and check the header and page index. `data` may be just the
    /// first `header_and_index_bytes()` bytes of the file as long as only
    /// the index is used.
    pub fn new(data: &'a [u8]) -> Result<JpmReader<'a>, JpmError> {
        let file = data.len() as u64;
        let need = |what, offset: u64, len: u64| {
            if offset.checked_add(len).is_some_and(|e| e <= file) { Ok(()) } else { Err(JpmError::OutOfBounds { what, offset, len, file }) }
        };
        need("header", 0, HEADER_BYTES as u64)?;
        if data[0..8] != MAGIC {
            return Err(JpmError::Magic);
        }
        let version = u32_at(data, 8);
        if version != VERSION {
            return Err(JpmError::Version(version));
        }
        if u32_at(data, 12) as usize != HEADER_BYTES {
            return Err(JpmError::Invalid(format!("header size {} (expected {HEADER_BYTES})", u32_at(data, 12))));
        }
        let base_vertices = u32_at(data, 16);
        let base_triangles = u32_at(data, 20);
        let splits = u32_at(data, 24);
        let pages = u32_at(data, 28);
        let bbox = [[f32_at(data, 32), f32_at(data, 36), f32_at(data, 40)], [f32_at(data, 44), f32_at(data, 48), f32_at(data, 52)]];
        let offsets = [u64_at(data, 56), u64_at(data, 64), u64_at(data, 72), u64_at(data, 80), u64_at(data, 88), u64_at(data, 120), u64_at(data, 128)];
        let full = [u32_at(data, 96), u32_at(data, 100), u32_at(data, 112)];
        let layout = AttributeLayout(u32_at(data, 104));
        if layout.0 & !(AttributeLayout::NORMAL | AttributeLayout::UV | AttributeLayout::COLOR) != 0 {
            return Err(JpmError::Invalid(format!("unknown attribute flags {:#x}", layout.0)));
        }
        let base_wedges = u32_at(data, 108);
        if layout.is_empty() && (base_wedges != 0 || full[2] != 0) {
            return Err(JpmError::Invalid("wedges without attributes".into()));
        }
        // The page index sits right after the header.
        need("page index", HEADER_BYTES as u64, pages as u64 * PAGE_ENTRY_BYTES as u64)?;
        let mut entries = Vec::with_capacity(pages as usize);
        let mut next_split = 0u64;
        let (mut tris, mut wedges) = (base_triangles, base_wedges);
        for i in 0..pages as usize {
            let o = HEADER_BYTES + i * PAGE_ENTRY_BYTES;
            let e = PageEntry {
                offset: u64_at(data, o),
                bytes: u32_at(data, o + 8),
                first_split: u32_at(data, o + 12),
                splits: u32_at(data, o + 16),
                center: [f32_at(data, o + 20), f32_at(data, o + 24), f32_at(data, o + 28)],
                radius: f32_at(data, o + 32),
                max_split_distance: f32_at(data, o + 36),
                max_error: f32_at(data, o + 40),
                normals: NormalCone::from_bytes(&data[o + 56..o + 64]).ok_or_else(|| JpmError::Invalid(format!("page {i}: its normal cone has a negative or NaN angle")))?,
                first_triangle: u32_at(data, o + 48),
                first_wedge: u32_at(data, o + 52),
            };
            if e.first_split as u64 != next_split || e.splits == 0 {
                return Err(JpmError::Invalid(format!("page {i} covers splits {}..+{}, expected to start at {next_split}", e.first_split, e.splits)));
            }
            if e.first_triangle < tris || e.first_triangle > full[1] || e.first_wedge < wedges || e.first_wedge > full[2].max(base_wedges) || (i == 0 && (e.first_triangle, e.first_wedge) != (base_triangles, base_wedges)) {
                return Err(JpmError::Invalid(format!("page {i} starts at triangle {} and wedge {}, out of order", e.first_triangle, e.first_wedge)));
            }
            (tris, wedges) = (e.first_triangle, e.first_wedge);
            next_split += e.splits as u64;
            entries.push(e);
        }
        if next_split != splits as u64 {
            return Err(JpmError::Invalid(format!("pages cover {next_split} splits, header says {splits}")));
        }
        Ok(JpmReader { data, base_vertices, base_triangles, splits, pages: entries, bbox, layout, base_wedges, offsets, full })
    }

    /// The page holding split `j`.
    pub fn page_of_split(&self, j: u32) -> usize {
        page_of_split(&self.pages, j)
    }

    /// The page whose splits add triangle `t` (`None` for a base triangle).
    pub fn page_of_triangle(&self, t: u32) -> Option<usize> {
        (t >= self.base_triangles).then(|| self.pages.partition_point(|e| e.first_triangle <= t).saturating_sub(1))
    }

    /// Page `i`'s splits, checked against the sizes the index gives.
    pub fn page_alone(&self, i: usize) -> Result<Vec<Split>, JpmError> {
        let mut at = self.page_start(i);
        self.page(i, &mut at)
    }

    /// The mesh sizes before page `i`'s first split, in file numbering.
    pub fn page_start(&self, i: usize) -> MeshCounts {
        let e = &self.pages[i];
        MeshCounts { vertices: self.base_vertices as u64 + e.first_split as u64, triangles: e.first_triangle as u64, wedges: e.first_wedge as u64 }
    }

    /// Vertices and triangles of the fully refined mesh, as the header says.
    pub fn full_counts(&self) -> (u32, u32) {
        (self.full[0], self.full[1])
    }

    /// The sizes the first split is checked against.
    pub fn base_counts(&self) -> MeshCounts {
        MeshCounts { vertices: self.base_vertices as u64, triangles: self.base_triangles as u64, wedges: self.base_wedges as u64 }
    }

    /// Bytes a client needs to read the header and page index.
    pub fn header_and_index_bytes(&self) -> u64 {
        (HEADER_BYTES + self.pages.len() * PAGE_ENTRY_BYTES) as u64
    }

    fn slice(&self, what: &'static str, offset: u64, len: u64) -> Result<&'a [u8], JpmError> {
        let file = self.data.len() as u64;
        match offset.checked_add(len) {
            Some(end) if end <= file => Ok(&self.data[offset as usize..end as usize]),
            _ => Err(JpmError::OutOfBounds { what, offset, len, file }),
        }
    }

    pub fn base_mesh(&self) -> Result<(Vec<[f32; 3]>, Vec<[u32; 3]>), JpmError> {
        let p = self.slice("base positions", self.offsets[0], 12 * self.base_vertices as u64)?;
        let t = self.slice("base triangles", self.offsets[1], 12 * self.base_triangles as u64)?;
        let pos: Vec<[f32; 3]> = p.chunks_exact(12).map(|c| [f32_at(c, 0), f32_at(c, 4), f32_at(c, 8)]).collect();
        let tris: Vec<[u32; 3]> = t.chunks_exact(12).map(|c| [u32_at(c, 0), u32_at(c, 4), u32_at(c, 8)]).collect();
        if let Some(bad) = tris.iter().position(|t| t.iter().any(|&v| v >= self.base_vertices)) {
            return Err(JpmError::Invalid(format!("base triangle {bad} names a vertex past the {} base vertices", self.base_vertices)));
        }
        Ok((pos, tris))
    }

    /// Base wedge values and each base triangle's corner wedges (empty
    /// without attributes).
    pub fn base_wedges(&self) -> Result<(Vec<f32>, Vec<[u32; 3]>), JpmError> {
        let k = self.layout.components() as u64;
        let w = self.slice("base wedges", self.offsets[5], 4 * k * self.base_wedges as u64)?;
        let corners = if k == 0 { 0 } else { self.base_triangles as u64 };
        let c = self.slice("base corner wedges", self.offsets[6], 12 * corners)?;
        let values: Vec<f32> = w.chunks_exact(4).map(|c| f32_at(c, 0)).collect();
        if !values.iter().all(|v| v.is_finite()) {
            return Err(JpmError::Invalid("a base wedge value is not finite".into()));
        }
        let corner_wedges: Vec<[u32; 3]> = c.chunks_exact(12).map(|c| [u32_at(c, 0), u32_at(c, 4), u32_at(c, 8)]).collect();
        if let Some(bad) = corner_wedges.iter().position(|t| t.iter().any(|&v| v >= self.base_wedges)) {
            return Err(JpmError::Invalid(format!("base triangle {bad} names a wedge past the {} base wedges", self.base_wedges)));
        }
        Ok((values, corner_wedges))
    }

    /// The input numbering of every vertex and triangle of the full mesh.
    pub fn orders(&self) -> Result<(Vec<u32>, Vec<u32>), JpmError> {
        let v = self.slice("vertex order", self.offsets[2], 4 * self.full[0] as u64)?;
        let t = self.slice("triangle order", self.offsets[3], 4 * self.full[1] as u64)?;
        Ok((v.chunks_exact(4).map(|c| u32_at(c, 0)).collect(), t.chunks_exact(4).map(|c| u32_at(c, 0)).collect()))
    }

    /// Decode page `i`'s splits, checking each against the mesh it
    /// applies to: `at` holds the sizes before the page's first split and
    /// is advanced past its last.
    pub fn page(&self, i: usize, at: &mut MeshCounts) -> Result<Vec<Split>, JpmError> {
        let e = self.pages.get(i).ok_or_else(|| JpmError::Invalid(format!("no page {i}")))?;
        let d = self.slice("page", e.offset, e.bytes as u64)?;
        self.decode_page(i, d, at)
    }

    /// Bytes before the first vertex-order byte: header, page index and
    /// base mesh — what a client reads before any page.
    pub fn prefix_bytes(&self) -> u64 {
        self.offsets[2]
    }

    /// Decode page `i` from its bytes `d` (fetched by a client that holds
    /// only some of the file), checked as [`JpmReader::page`] does.
    pub fn decode_page(&self, i: usize, d: &[u8], at: &mut MeshCounts) -> Result<Vec<Split>, JpmError> {
        let e = self.pages.get(i).ok_or_else(|| JpmError::Invalid(format!("no page {i}")))?;
        if *at != self.page_start(i) {
            return Err(JpmError::Invalid(format!("page {i} starts at {:?} by the index, not at {at:?}", self.page_start(i))));
        }
        if d.len() != e.bytes as usize {
            return Err(JpmError::Invalid(format!("page {i}: {} bytes, the index says {}", d.len(), e.bytes)));
        }
        let k = self.layout.components();
        let mut o = 0usize;
        let mut out = Vec::with_capacity((e.bytes as usize / SPLIT_FIXED_BYTES).min(e.splits as usize));
        let u16_at = |o: usize| u16::from_le_bytes([d[o], d[o + 1]]) as usize;
        for j in 0..e.splits as u64 {
            let split = e.first_split as u64 + j;
            let bad = |msg: String| JpmError::BadSplit { split, msg };
            if o + SPLIT_FIXED_BYTES > d.len() {
                return Err(bad(format!("record runs past its page ({} bytes)", d.len())));
            }
            let vertex = u32_at(d, o);
            let (nm, nt, nr, nw) = (u16_at(o + 4), u16_at(o + 6), u16_at(o + 8), u16_at(o + 10));
            let f = |i: usize| f32_at(d, o + 12 + 4 * i);
            let (vertex_at, new_at) = ([f(0), f(1), f(2)], [f(3), f(4), f(5)]);
            let (error, split_distance, radius) = (f(6), f(7), f(8));
            let previous = Some(u32_at(d, o + 48)).filter(|&p| p != NO_SPLIT);
            let normals = NormalCone::from_bytes(&d[o + 52..o + 60]).ok_or_else(|| bad("its normal cone has a negative or NaN angle".into()))?;
            if previous.is_some_and(|p| p as u64 >= split) {
                return Err(bad(format!("its previous split {} is not an earlier one", previous.unwrap_or(0))));
            }
            if k == 0 && (nr != 0 || nw != 0) {
                return Err(bad(format!("{nr} ring triangles and {nw} wedges in a file without attributes")));
            }
            let wedge_refs = if k == 0 { 0 } else { nm + nr + 3 * nt };
            let end = o + SPLIT_FIXED_BYTES + 4 * (nm + 3 * nt + nr + nw * k + wedge_refs);
            if end > d.len() {
                return Err(bad(format!("{nm} moved, {nt} new and {nr} ring triangles and {nw} wedges run past the page")));
            }
            let mut cur = o + SPLIT_FIXED_BYTES;
            let mut u32s = |n: usize| {
                let v: Vec<u32> = (0..n).map(|i| u32_at(d, cur + 4 * i)).collect();
                cur += 4 * n;
                v
            };
            let moved = u32s(nm);
            let new_flat = u32s(3 * nt);
            let ring = u32s(nr);
            let new_wedges: Vec<f32> = u32s(nw * k).into_iter().map(f32::from_bits).collect();
            let moved_wedges = u32s(if k == 0 { 0 } else { nm });
            let ring_wedges = u32s(if k == 0 { 0 } else { nr });
            let tri_wedges_flat = u32s(if k == 0 { 0 } else { 3 * nt });
            let triples = |v: Vec<u32>| -> Vec<[u32; 3]> { v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect() };
            let (new_triangles, new_triangle_wedges) = (triples(new_flat), triples(tri_wedges_flat));
            if vertex as u64 >= at.vertices {
                return Err(bad(format!("splits vertex {vertex} of {}", at.vertices)));
            }
            if let Some(m) = moved.iter().chain(ring.iter()).find(|&&m| m as u64 >= at.triangles) {
                return Err(bad(format!("names triangle {m} of {}", at.triangles)));
            }
            if let Some(t) = new_triangles.iter().find(|t| t.iter().any(|&v| v as u64 > at.vertices)) {
                return Err(bad(format!("new triangle {t:?} names a vertex past {}", at.vertices)));
            }
            let wedges_now = at.wedges + nw as u64;
            if let Some(w) = moved_wedges.iter().chain(ring_wedges.iter()).chain(new_triangle_wedges.iter().flatten()).find(|&&w| w as u64 >= wedges_now) {
                return Err(bad(format!("names wedge {w} of {wedges_now}")));
            }
            if ![vertex_at, new_at].iter().flatten().chain(new_wedges.iter()).all(|c| c.is_finite()) {
                return Err(bad("non-finite position or attribute".into()));
            }
            at.vertices += 1;
            at.triangles += nt as u64;
            at.wedges = wedges_now;
            out.push(Split { vertex, vertex_at, new_at, moved, new_triangles, error, split_distance, radius, normals, previous, ring, new_wedges, moved_wedges, ring_wedges, new_triangle_wedges });
            o = end;
        }
        if o != d.len() {
            return Err(JpmError::Invalid(format!("page {i} has {} bytes after its last split", d.len() - o)));
        }
        // The index's ids for the next page must be where this one ends
        // (a client numbers pages by them without reading the ones before).
        let next = if i + 1 < self.pages.len() { self.page_start(i + 1) } else { MeshCounts { vertices: self.full[0] as u64, triangles: self.full[1] as u64, wedges: (self.full[2] as u64).max(self.base_wedges as u64) } };
        if *at != next {
            return Err(JpmError::Invalid(format!("page {i} ends at {at:?}, but the index (or header) says {next:?}")));
        }
        Ok(out)
    }

    /// Everything, checked: the whole progressive mesh.
    pub fn read_all(&self) -> Result<ProgressiveMesh, JpmError> {
        let (base_positions, base_triangles) = self.base_mesh()?;
        let (base_wedges, base_corner_wedges) = self.base_wedges()?;
        let mut at = self.base_counts();
        let mut splits = Vec::with_capacity(self.splits.min(1 << 20) as usize);
        for i in 0..self.pages.len() {
            splits.extend(self.page(i, &mut at)?);
        }
        let mut prev = PreviousSplits::new(self.base_vertices as usize);
        for (j, s) in splits.iter().enumerate() {
            if prev.next(j as u32, s.vertex) != s.previous {
                return Err(JpmError::BadSplit { split: j as u64, msg: format!("names {:?} as the previous split of vertex {}", s.previous, s.vertex) });
            }
        }
        let full = MeshCounts { vertices: self.full[0] as u64, triangles: self.full[1] as u64, wedges: self.full[2] as u64 };
        if at != full {
            return Err(JpmError::Invalid(format!("splits give {at:?}, the header says {full:?}")));
        }
        let (vertex_order, triangle_order) = self.orders()?;
        Ok(ProgressiveMesh { base_positions, base_triangles, splits, vertex_order, triangle_order, bbox: self.bbox, layout: self.layout, base_wedges, base_corner_wedges })
    }
}

/// The page of `pages` (an index) holding split `j`.
pub fn page_of_split(pages: &[PageEntry], j: u32) -> usize {
    pages.partition_point(|e| e.first_split <= j).saturating_sub(1)
}

/// The splits a set of wanted splits needs, for a reader that has only
/// some pages (a view-dependent client): each split needs the split that
/// created its vertex, the previous split of that vertex, the splits that
/// created the triangles it moves and keeps, and those that created the
/// vertices of its new triangles. Applied in file order, a set closed under
/// this gives a valid mesh, each split meeting the vertex, triangles and
/// ring it was made for. Pages are loaded on demand, each once.
pub struct Closure<'r, 'a> {
    reader: &'r JpmReader<'a>,
    pages: std::collections::HashMap<usize, Vec<Split>>,
}

impl<'r, 'a> Closure<'r, 'a> {
    pub fn new(reader: &'r JpmReader<'a>) -> Self {
        Closure { reader, pages: Default::default() }
    }

    /// Pages loaded so far.
    pub fn loaded(&self) -> impl Iterator<Item = usize> + '_ {
        self.pages.keys().copied()
    }

    /// Split `j`, loading its page with `load` if needed.
    pub fn split(&mut self, j: u32, load: &mut dyn FnMut(usize) -> Result<Vec<Split>, JpmError>) -> Result<&Split, JpmError> {
        if j >= self.reader.splits {
            return Err(JpmError::Invalid(format!("no split {j}")));
        }
        let p = self.reader.page_of_split(j);
        if !self.pages.contains_key(&p) {
            let splits = load(p)?;
            if splits.len() != self.reader.pages[p].splits as usize {
                return Err(JpmError::Invalid(format!("page {p} gave {} splits, the index says {}", splits.len(), self.reader.pages[p].splits)));
            }
            self.pages.insert(p, splits);
        }
        Ok(&self.pages[&p][(j - self.reader.pages[p].first_split) as usize])
    }

    /// The split that created triangle `t` (`None`: a base triangle).
    fn creator_of_triangle(&mut self, t: u32, load: &mut dyn FnMut(usize) -> Result<Vec<Split>, JpmError>) -> Result<Option<u32>, JpmError> {
        let Some(p) = self.reader.page_of_triangle(t) else { return Ok(None) };
        let e = self.reader.pages[p];
        self.split(e.first_split, load)?;
        let mut id = e.first_triangle;
        for (i, s) in self.pages[&p].iter().enumerate() {
            id += s.new_triangles.len() as u32;
            if t < id {
                return Ok(Some(e.first_split + i as u32));
            }
        }
        Err(JpmError::Invalid(format!("triangle {t} is not added by page {p}, which the index names")))
    }

    /// The splits split `j` needs directly (all earlier in the file).
    fn needs(&mut self, j: u32, load: &mut dyn FnMut(usize) -> Result<Vec<Split>, JpmError>) -> Result<Vec<u32>, JpmError> {
        let b = self.reader.base_vertices;
        let s = self.split(j, load)?;
        let mut deps: Vec<u32> = s.previous.into_iter().collect();
        let new_vertex = b + j;
        let created = |v: u32| (v >= b && v != new_vertex).then(|| v - b);
        deps.extend(created(s.vertex));
        deps.extend(s.new_triangles.iter().flatten().filter(|&&u| u != s.vertex).filter_map(|&u| created(u)));
        let tris: Vec<u32> = s.moved.iter().chain(&s.ring).copied().collect();
        for t in tris {
            deps.extend(self.creator_of_triangle(t, load)?);
        }
        deps.retain(|&d| d < j);
        Ok(deps)
    }

    /// `wanted` and everything it needs, sorted (file order).
    pub fn of(&mut self, wanted: impl IntoIterator<Item = u32>, load: &mut dyn FnMut(usize) -> Result<Vec<Split>, JpmError>) -> Result<Vec<u32>, JpmError> {
        let n = self.reader.splits;
        let mut seen = vec![false; n as usize];
        let mut stack: Vec<u32> = wanted.into_iter().collect();
        while let Some(j) = stack.pop() {
            if j >= n || std::mem::replace(&mut seen[j as usize], true) {
                continue;
            }
            let deps = self.needs(j, load)?;
            stack.extend(deps);
        }
        Ok((0..n).filter(|&j| seen[j as usize]).collect())
    }

    /// Like [`Closure::of`], but only from the pages `available` says are
    /// there: a wanted split whose needs reach a missing page is left out
    /// (with everything only it needed). Returns the closed set, sorted,
    /// and the missing pages it met. `load` is only asked for available pages.
    pub fn of_available(&mut self, wanted: impl IntoIterator<Item = u32>, available: &dyn Fn(usize) -> bool, load: &mut dyn FnMut(usize) -> Result<Vec<Split>, JpmError>) -> Result<(Vec<u32>, Vec<usize>), JpmError> {
        const UNKNOWN: u8 = 0;
        const OPEN: u8 = 1;
        const OK: u8 = 2;
        const MISSING: u8 = 3;
        let n = self.reader.splits;
        let mut state = vec![UNKNOWN; n as usize];
        let mut deps_of: std::collections::HashMap<u32, Vec<u32>> = Default::default();
        let mut missing_pages: Vec<usize> = Vec::new();
        let wanted: Vec<u32> = wanted.into_iter().filter(|&j| j < n).collect();
        // Depth first, a split settled once all it needs is: (split, expanded).
        let mut stack: Vec<(u32, bool)> = wanted.iter().map(|&j| (j, false)).collect();
        while let Some((j, expanded)) = stack.pop() {
            let st = state[j as usize];
            if !expanded {
                if st != UNKNOWN {
                    continue;
                }
                let page = self.reader.page_of_split(j);
                if !available(page) {
                    state[j as usize] = MISSING;
                    missing_pages.push(page);
                    continue;
                }
                // The pages holding the triangles it moves must be there too.
                let reader = self.reader;
                let s = self.split(j, load)?;
                let tri_pages: Vec<usize> = s.moved.iter().chain(&s.ring).filter_map(|&t| reader.page_of_triangle(t)).collect();
                if let Some(&p) = tri_pages.iter().find(|&&p| !available(p)) {
                    state[j as usize] = MISSING;
                    missing_pages.push(p);
                    continue;
                }
                let deps = self.needs(j, load)?;
                state[j as usize] = OPEN;
                stack.push((j, true));
                stack.extend(deps.iter().map(|&d| (d, false)));
                deps_of.insert(j, deps);
            } else if st == OPEN {
                let ok = deps_of[&j].iter().all(|&d| state[d as usize] == OK);
                state[j as usize] = if ok { OK } else { MISSING };
            }
        }
        // Keep what the satisfiable wanted splits need.
        let mut keep = vec![false; n as usize];
        let mut stack: Vec<u32> = wanted.into_iter().filter(|&j| state[j as usize] == OK).collect();
        while let Some(j) = stack.pop() {
            if std::mem::replace(&mut keep[j as usize], true) {
                continue;
            }
            stack.extend(deps_of[&j].iter().copied());
        }
        missing_pages.sort_unstable();
        missing_pages.dedup();
        Ok(((0..n).filter(|&j| keep[j as usize]).collect(), missing_pages))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tetrahedron-free toy: one triangle, split twice into a fan of three.
    fn toy() -> ProgressiveMesh {
        ProgressiveMesh {
            base_positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            base_triangles: vec![[0, 1, 2]],
            splits: vec![
                Split { vertex: 0, vertex_at: [0.0, 0.0, 0.0], new_at: [0.5, 0.5, 0.0], new_triangles: vec![[1, 3, 2]], error: 0.5, split_distance: 800.0, radius: 1.0, ..Default::default() },
                Split { vertex: 3, vertex_at: [0.5, 0.5, 0.0], new_at: [1.0, 1.0, 0.0], moved: vec![1], new_triangles: vec![[1, 4, 3]], error: 0.2, split_distance: 300.0, radius: 0.7, ..Default::default() },
            ],
            vertex_order: vec![0, 1, 2, 3, 4],
            triangle_order: vec![0, 1, 2],
            bbox: [[0.0; 3], [1.0, 1.0, 0.0]],
            layout: AttributeLayout::default(),
            base_wedges: vec![],
            base_corner_wedges: vec![],
        }
    }

    /// The toy with a uv per corner: the second split re-wedges a ring
    /// corner, and the base triangle's corner at vertex 0 changes wedge.
    fn toy_with_uv() -> ProgressiveMesh {
        let mut pm = toy();
        pm.layout = AttributeLayout(AttributeLayout::UV);
        pm.base_wedges = vec![0.0, 0.0, 1.0, 0.0, 0.0, 1.0];
        pm.base_corner_wedges = vec![[0, 1, 2]];
        let s = &mut pm.splits[0];
        s.ring = vec![0];
        s.new_wedges = vec![0.1, 0.1, 0.5, 0.5];
        s.ring_wedges = vec![3];
        s.new_triangle_wedges = vec![[1, 4, 2]];
        let s = &mut pm.splits[1];
        s.new_wedges = vec![0.9, 0.9];
        s.moved_wedges = vec![5];
        s.new_triangle_wedges = vec![[1, 5, 4]];
        pm
    }

    #[test]
    fn attributes_round_trip_and_refine_per_corner() {
        let pm = toy_with_uv();
        for page in [1, 64 << 10] {
            let bytes = pm.to_bytes(page);
            assert_eq!(JpmReader::new(&bytes).unwrap().read_all().unwrap(), pm);
        }
        let m = pm.refined(2);
        assert_eq!(m.triangles, vec![[0, 1, 2], [1, 4, 2], [1, 4, 3]]);
        assert_eq!(m.corner(0, 0), &[0.1, 0.1]);
        assert_eq!(m.corner(1, 1), &[0.9, 0.9]);
        assert_eq!(m.corner(2, 2), &[0.5, 0.5]);
        // A wedge list that does not match the triangles is refused.
        let mut broken = pm.clone();
        broken.splits[1].moved_wedges.clear();
        assert!(write_jpm(&mut Vec::new(), &broken.parts(), &broken.splits, 1 << 16).is_err());
    }

    #[test]
    fn bytes_round_trip_and_pages_respect_their_size() {
        let pm = toy();
        for page in [1, 60, 64 << 10] {
            let bytes = pm.to_bytes(page);
            let r = JpmReader::new(&bytes).unwrap();
            assert_eq!(r.read_all().unwrap(), pm);
            assert_eq!(r.pages.len(), if page < 120 { 2 } else { 1 });
            assert_eq!(r.pages[0].max_split_distance, 800.0);
        }
        let (p, t) = pm.refine(2);
        assert_eq!(p.len(), 5);
        assert_eq!(t, vec![[0, 1, 2], [1, 4, 2], [1, 4, 3]]);
    }

    #[test]
    fn every_truncation_and_corruption_is_an_error() {
        for pm in [toy(), toy_with_uv()] {
            truncations_and_flips(&pm.to_bytes(60));
        }
    }

    fn truncations_and_flips(bytes: &[u8]) {
        let bytes = bytes.to_vec();
        for len in 0..bytes.len() {
            let cut = &bytes[..len];
            let ok = JpmReader::new(cut).and_then(|r| r.read_all());
            assert!(ok.is_err(), "a {len}-byte prefix of {} was accepted", bytes.len());
        }
        // Flip every byte once: an error or a different but checked mesh,
        // never a panic — also for a client that reads pages alone and
        // follows what a split needs.
        for i in 0..bytes.len() {
            let mut b = bytes.clone();
            b[i] ^= 0xA5;
            let _ = JpmReader::new(&b).and_then(|r| r.read_all());
            if let Ok(r) = JpmReader::new(&b) {
                for j in 0..r.splits {
                    let _ = Closure::new(&r).of([j], &mut |p| r.page_alone(p));
                }
            }
        }
        let mut b = bytes.clone();
        b[8] = 9;
        assert!(matches!(JpmReader::new(&b), Err(JpmError::Version(9))));
    }
}
