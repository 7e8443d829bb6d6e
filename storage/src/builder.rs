//! Builds a mesh store from a stream of vertices and triangles.
//!
//! Importers push positions, attribute values and triangles in file order; the
//! builder welds exact-duplicate positions (bit-equal after mapping `-0.0` to
//! `0.0`) into one vertex, deduplicates attribute values into tables, drops
//! triangles that collapse onto a repeated vertex, and streams positions and
//! triangles straight to disk. Per-vertex tables are chosen when every vertex
//! carries one value; where a seam gives one position several values the
//! attribute is stored per corner instead (see `store`).
//!
//! Memory: about 40 bytes per distinct vertex and attribute value (hash maps
//! and per-vertex tables), checked against the budget as it grows; nothing is
//! proportional to the triangle count.

use std::hash::Hash;
use std::path::Path;

use rustc_hash::FxHashMap;

use crate::error::{ImportErrorKind, StoreError};
use crate::store::{
    bbox_of, write_meta, ArrayWriter, AttributeKind, AttributeMeta, ImportReport, MaterialRef,
    StagedDir, StoreMeta, STORE_FORMAT, STORE_VERSION,
};

/// Marks "no value" in corner and vertex tables.
pub const NONE: u32 = u32::MAX;

/// Number of weld tables (a power of two).
const WELD_SHARDS: usize = 64;

fn shard_of(k: &[u32; 3]) -> usize {
    use std::hash::{BuildHasher, Hasher};
    let mut h = rustc_hash::FxBuildHasher.build_hasher();
    h.write_u32(k[0] ^ k[1].rotate_left(11) ^ k[2].rotate_left(22));
    (h.finish() >> 58) as usize & (WELD_SHARDS - 1)
}

/// Approximate bytes per hash-map entry including load-factor slack.
const MAP_ENTRY_OVERHEAD: u64 = 16;

/// One triangle corner: the welded vertex and its attribute ids (or `NONE`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Corner {
    pub vertex: u32,
    pub normal: u32,
    pub uv: u32,
    pub color: u32,
}

impl Corner {
    pub fn new(vertex: u32) -> Corner {
        Corner { vertex, normal: NONE, uv: NONE, color: NONE }
    }
    fn attr(&self, k: usize) -> u32 {
        [self.normal, self.uv, self.color][k]
    }
}

/// Tracks bytes held in memory against the budget.
#[derive(Debug, Clone, Copy)]
pub struct MemoryBudget {
    pub budget_bytes: u64,
    pub used_bytes: u64,
}

impl MemoryBudget {
    pub fn new(budget_bytes: u64) -> Self {
        MemoryBudget { budget_bytes, used_bytes: 0 }
    }
    pub fn charge(&mut self, bytes: u64) -> Result<(), ImportErrorKind> {
        self.used_bytes += bytes;
        if self.used_bytes > self.budget_bytes {
            return Err(ImportErrorKind::MemoryBudget { needed_bytes: self.used_bytes, budget_bytes: self.budget_bytes });
        }
        Ok(())
    }
}

/// A deduplicated table of attribute values.
struct Channel<K: Copy + Eq + Hash + bytemuck::Pod> {
    kind: AttributeKind,
    values: Vec<K>,
    ids: FxHashMap<K, u32>,
    /// Value bound to each welded vertex so far, or `NONE`.
    vertex_value: Vec<u32>,
    seam: bool,
    /// Triangles whose three corners carry this attribute.
    corners_with: u64,
    corners: Option<ArrayWriter<[u32; 3]>>,
}

impl<K: Copy + Eq + Hash + bytemuck::Pod> Channel<K> {
    fn new(kind: AttributeKind) -> Self {
        Channel {
            kind,
            values: Vec::new(),
            ids: FxHashMap::default(),
            vertex_value: Vec::new(),
            seam: false,
            corners_with: 0,
            corners: None,
        }
    }

    fn add(&mut self, v: K, budget: &mut MemoryBudget) -> Result<u32, ImportErrorKind> {
        if let Some(&id) = self.ids.get(&v) {
            return Ok(id);
        }
        let id = self.values.len() as u32;
        self.values.push(v);
        self.ids.insert(v, id);
        budget.charge(2 * std::mem::size_of::<K>() as u64 + 4 + MAP_ENTRY_OVERHEAD)?;
        Ok(id)
    }

    /// Bind value `id` to vertex `v`; a second, different value makes a seam.
    fn bind(&mut self, v: u32, id: u32, budget: &mut MemoryBudget) -> Result<(), ImportErrorKind> {
        let v = v as usize;
        if self.vertex_value.len() <= v {
            let grow = v + 1 - self.vertex_value.len();
            budget.charge(4 * grow as u64)?;
            self.vertex_value.resize(v + 1, NONE);
        }
        let slot = &mut self.vertex_value[v];
        if *slot == NONE {
            *slot = id;
        } else if *slot != id {
            self.seam = true;
        }
        Ok(())
    }

    fn used(&self) -> bool {
        self.corners_with > 0
    }
}

pub struct MeshBuilder {
    staged: StagedDir,
    positions: ArrayWriter<[f32; 3]>,
    /// Position → index of its first input vertex, split into `WELD_SHARDS`
    /// tables by key hash so a block of positions can be welded shard by
    /// shard, in parallel, each table small enough to stay in cache.
    weld: Vec<FxHashMap<[u32; 3], u32>>,
    /// Welded vertex id of every input vertex so far.
    input_to_id: Vec<u32>,
    triangles: ArrayWriter<[u32; 3]>,
    /// Created at the first triangle whose material is not 0.
    materials_file: Option<ArrayWriter<u32>>,
    materials: Vec<MaterialRef>,
    max_material: u32,
    normals: Channel<[u32; 3]>,
    uvs: Channel<[u32; 2]>,
    colors: Channel<[u8; 4]>,
    bbox: [[f32; 3]; 2],
    pub budget: MemoryBudget,
    pub report: ImportReport,
}

fn key(p: [f32; 3]) -> [u32; 3] {
    // -0.0 and 0.0 are the same point.
    p.map(|c| if c == 0.0 { 0 } else { c.to_bits() })
}

impl MeshBuilder {
    /// Start a store that will replace `dest` on [`MeshBuilder::finish`].
    pub fn new(dest: &Path, budget_bytes: u64) -> Result<MeshBuilder, StoreError> {
        let staged = StagedDir::new(dest)?;
        let positions = ArrayWriter::create(staged.path("positions.f32"))?;
        let triangles = ArrayWriter::create(staged.path("triangles.u32"))?;
        Ok(MeshBuilder {
            staged,
            positions,
            weld: (0..WELD_SHARDS).map(|_| FxHashMap::default()).collect(),
            input_to_id: Vec::new(),
            triangles,
            materials_file: None,
            materials: Vec::new(),
            max_material: 0,
            normals: Channel::new(AttributeKind::Normal),
            uvs: Channel::new(AttributeKind::Uv),
            colors: Channel::new(AttributeKind::Color),
            bbox: [[f32::INFINITY; 3], [f32::NEG_INFINITY; 3]],
            budget: MemoryBudget::new(budget_bytes),
            report: ImportReport::default(),
        })
    }

    /// The staging directory, for importers that must copy an input before mapping it.
    pub fn scratch_path(&self, name: &str) -> std::path::PathBuf {
        self.staged.path(name)
    }

    fn push_new_position(&mut self, p: [f32; 3]) -> Result<(), ImportErrorKind> {
        self.budget.charge(12 + 4 + MAP_ENTRY_OVERHEAD)?;
        self.positions.push(&p).map_err(|e| ImportErrorKind::Io(e.to_string()))?;
        for k in 0..3 {
            self.bbox[0][k] = self.bbox[0][k].min(p[k]);
            self.bbox[1][k] = self.bbox[1][k].max(p[k]);
        }
        Ok(())
    }

    /// Add a position (finite; the caller names the place of a non-finite
    /// one) and return its welded vertex id.
    pub fn add_position(&mut self, p: [f32; 3]) -> Result<u32, ImportErrorKind> {
        Ok(self.add_positions(&[p])?[0])
    }

    /// Add a block of finite positions, in order; returns their welded ids.
    /// The hash work runs shard by shard on all cores.
    pub fn add_positions(&mut self, ps: &[[f32; 3]]) -> Result<Vec<u32>, ImportErrorKind> {
        use rayon::prelude::*;
        let n = ps.len();
        let base = self.input_to_id.len() as u64;
        if base + n as u64 >= u32::MAX as u64 {
            return Err(ImportErrorKind::Unsupported("more than 4 294 967 294 input vertices".into()));
        }
        let base = base as u32;
        self.report.input_vertices += n as u64;
        self.budget.charge(n as u64 * 4)?;
        let (keys, shard): (Vec<[u32; 3]>, Vec<u8>) = if n < 4096 {
            ps.iter().map(|&p| { let k = key(p); (k, shard_of(&k) as u8) }).unzip()
        } else {
            ps.par_iter().map(|&p| { let k = key(p); (k, shard_of(&k) as u8) }).unzip()
        };
        // Input indices grouped by shard, ascending within each (counting sort).
        let mut start = vec![0usize; WELD_SHARDS + 1];
        for &s in &shard {
            start[s as usize + 1] += 1;
        }
        for s in 0..WELD_SHARDS {
            start[s + 1] += start[s];
        }
        let mut members = vec![0u32; n];
        let mut fill = start.clone();
        for (i, &s) in shard.iter().enumerate() {
            members[fill[s as usize]] = i as u32;
            fill[s as usize] += 1;
        }
        drop(fill);
        drop(shard);
        // Per shard: the first input vertex with the same position, if any.
        let lookup = |(s, map): (usize, &mut FxHashMap<[u32; 3], u32>)| {
            let mine = &members[start[s]..start[s + 1]];
            let mut out = Vec::new();
            for &i in mine {
                match map.entry(keys[i as usize]) {
                    std::collections::hash_map::Entry::Occupied(e) => out.push((i, *e.get())),
                    std::collections::hash_map::Entry::Vacant(e) => {
                        e.insert(base + i);
                    }
                }
            }
            out
        };
        let per_shard: Vec<Vec<(u32, u32)>> = if n < 4096 {
            self.weld.iter_mut().enumerate().map(lookup).collect()
        } else {
            self.weld.par_iter_mut().enumerate().map(lookup).collect()
        };
        let mut first = vec![u32::MAX; n];
        for list in &per_shard {
            for &(i, j) in list {
                first[i as usize] = j;
            }
        }
        drop(per_shard);
        // Assign ids in input order: a new position gets the next id, a
        // repeated one the id of its first input vertex (assigned earlier).
        let mut ids = Vec::with_capacity(n);
        for i in 0..n {
            let id = match first[i] {
                u32::MAX => {
                    let id = self.positions.count() as u32;
                    self.push_new_position(ps[i])?;
                    id
                }
                j => {
                    self.report.welded_vertices += 1;
                    self.input_to_id[j as usize]
                }
            };
            self.input_to_id.push(id);
            ids.push(id);
        }
        Ok(ids)
    }

    /// Add a normal (finite, or an error the caller places).
    pub fn add_normal(&mut self, n: [f32; 3]) -> Result<u32, ImportErrorKind> {
        if !n.iter().all(|c| c.is_finite()) {
            return Err(ImportErrorKind::NonFiniteAttribute { attribute: "normal" });
        }
        self.normals.add(n.map(f32::to_bits), &mut self.budget)
    }
    /// Add a texture coordinate (finite, or an error the caller places).
    pub fn add_uv(&mut self, uv: [f32; 2]) -> Result<u32, ImportErrorKind> {
        if !uv.iter().all(|c| c.is_finite()) {
            return Err(ImportErrorKind::NonFiniteAttribute { attribute: "texture coordinate" });
        }
        self.uvs.add(uv.map(f32::to_bits), &mut self.budget)
    }
    pub fn add_color(&mut self, c: [u8; 4]) -> Result<u32, ImportErrorKind> {
        self.colors.add(c, &mut self.budget)
    }

    /// Bind the attributes a vertex carries in the file (PLY, OFF, glTF), so
    /// vertices without faces keep them too.
    pub fn bind_vertex(&mut self, c: Corner) -> Result<(), ImportErrorKind> {
        if c.normal != NONE {
            self.normals.bind(c.vertex, c.normal, &mut self.budget)?;
        }
        if c.uv != NONE {
            self.uvs.bind(c.vertex, c.uv, &mut self.budget)?;
        }
        if c.color != NONE {
            self.colors.bind(c.vertex, c.color, &mut self.budget)?;
        }
        Ok(())
    }

    /// Register the materials that `add_triangle`'s `material` indexes.
    pub fn set_materials(&mut self, materials: Vec<MaterialRef>) {
        self.materials = materials;
    }
    pub fn push_material(&mut self, m: MaterialRef) -> u32 {
        self.materials.push(m);
        self.materials.len() as u32 - 1
    }

    /// Add a triangle; returns false when it was dropped as degenerate.
    pub fn add_triangle(&mut self, c: [Corner; 3], material: u32) -> Result<bool, ImportErrorKind> {
        let [a, b, d] = [c[0].vertex, c[1].vertex, c[2].vertex];
        if a == b || b == d || a == d {
            self.report.dropped_degenerate += 1;
            return Ok(false);
        }
        let io = |e: StoreError| ImportErrorKind::Io(e.to_string());
        self.triangles.push(&[a, b, d]).map_err(io)?;
        if material != 0 && self.materials_file.is_none() {
            let mut w = ArrayWriter::create(self.staged.path("materials.u32")).map_err(io)?;
            for _ in 1..self.triangles.count() {
                w.push(&0).map_err(io)?;
            }
            self.materials_file = Some(w);
        }
        if let Some(w) = self.materials_file.as_mut() {
            w.push(&material).map_err(io)?;
        }
        self.max_material = self.max_material.max(material);
        let budget = &mut self.budget;
        macro_rules! corners {
            ($ch:expr, $k:expr) => {{
                let ids = [c[0].attr($k), c[1].attr($k), c[2].attr($k)];
                if ids.iter().all(|&i| i != NONE) {
                    $ch.corners_with += 1;
                    for j in 0..3 {
                        $ch.bind(c[j].vertex, ids[j], budget)?;
                    }
                    if $ch.corners.is_none() {
                        // Corners before the first attributed triangle were all NONE.
                        let mut w = ArrayWriter::create(self.staged.path($ch.kind.corners_file_name())).map_err(io)?;
                        for _ in 1..self.triangles.count() {
                            w.push(&[NONE; 3]).map_err(io)?;
                        }
                        $ch.corners = Some(w);
                    }
                }
                if let Some(w) = $ch.corners.as_mut() {
                    w.push(&ids).map_err(io)?;
                }
            }};
        }
        corners!(self.normals, 0);
        corners!(self.uvs, 1);
        corners!(self.colors, 2);
        Ok(true)
    }

    /// Write the tables and `meta.json` and move the store into place.
    pub fn finish(mut self, source: &str) -> Result<StoreMeta, ImportErrorKind> {
        let io = |e: StoreError| ImportErrorKind::Io(e.to_string());
        let vertices = self.positions.count();
        let triangles = self.triangles.count();
        if triangles == 0 {
            return Err(ImportErrorKind::Empty);
        }
        self.positions.finish().map_err(io)?;
        self.triangles.finish().map_err(io)?;
        let mut attributes = Vec::new();
        let staged = &self.staged;
        let report = &mut self.report;
        if let Some(a) = finish_channel(self.normals, vertices, triangles, staged, report)? {
            attributes.push(a);
        }
        if let Some(a) = finish_channel(self.uvs, vertices, triangles, staged, report)? {
            attributes.push(a);
        }
        if let Some(a) = finish_channel(self.colors, vertices, triangles, staged, report)? {
            attributes.push(a);
        }
        // One material (or none) needs no per-triangle file.
        let triangle_materials = self.materials.len() > 1;
        if self.max_material as usize >= self.materials.len().max(1) {
            return Err(ImportErrorKind::Syntax(format!("material {} referenced but not defined", self.max_material)));
        }
        match self.materials_file.take() {
            Some(w) => {
                w.finish().map_err(io)?;
                if !triangle_materials {
                    let _ = std::fs::remove_file(staged.path("materials.u32"));
                }
            }
            None if triangle_materials => {
                // Every triangle uses material 0.
                let mut w = ArrayWriter::<u32>::create(staged.path("materials.u32")).map_err(io)?;
                for _ in 0..triangles {
                    w.push(&0).map_err(io)?;
                }
                w.finish().map_err(io)?;
            }
            None => {}
        }
        let bbox = if vertices == 0 { bbox_of(std::iter::empty()) } else { self.bbox };
        let meta = StoreMeta {
            format: STORE_FORMAT.into(),
            version: STORE_VERSION,
            vertices,
            triangles,
            bbox,
            order: "input".into(),
            source: source.into(),
            attributes,
            materials: self.materials,
            triangle_materials,
            report: self.report,
        };
        write_meta(&staged.tmp, &meta).map_err(io)?;
        self.staged.commit().map_err(io)?;
        Ok(meta)
    }
}

fn finish_channel<K: Copy + Eq + Hash + bytemuck::Pod>(
    mut ch: Channel<K>,
    vertices: u64,
    triangles: u64,
    staged: &StagedDir,
    report: &mut ImportReport,
) -> Result<Option<AttributeMeta>, ImportErrorKind> {
    let io = |e: StoreError| ImportErrorKind::Io(e.to_string());
    let kind = ch.kind;
    let corners_path = staged.path(kind.corners_file_name());
    if let Some(w) = ch.corners.take() {
        w.finish().map_err(io)?;
    }
    if !ch.used() {
        let _ = std::fs::remove_file(&corners_path);
        if !ch.values.is_empty() {
            report.warnings.push(format!("{} values present but no face uses them; dropped", kind.name()));
        }
        return Ok(None);
    }
    let corners_without = triangles - ch.corners_with;
    if corners_without > 0 {
        let _ = std::fs::remove_file(&corners_path);
        report.warnings.push(format!(
            "{} given on {} triangles but missing on {}; dropped",
            kind.name(),
            ch.corners_with,
            corners_without
        ));
        return Ok(None);
    }
    let table_path = staged.path(kind.file_name());
    let mut table = ArrayWriter::<K>::create(&table_path).map_err(io)?;
    let per_corner = ch.seam;
    if per_corner {
        table.extend(&ch.values).map_err(io)?;
    } else {
        let _ = std::fs::remove_file(&corners_path);
        // Vertices no face touches and no file record bound get a zero value.
        let zero = K::zeroed();
        for v in 0..vertices as usize {
            let id = ch.vertex_value.get(v).copied().unwrap_or(NONE);
            table.push(if id == NONE { &zero } else { &ch.values[id as usize] }).map_err(io)?;
        }
    }
    let count = table.finish().map_err(io)?;
    Ok(Some(AttributeMeta { kind, count, per_corner }))
}
