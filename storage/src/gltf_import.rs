//! glTF 2.0 / GLB reader.
//!
//! Every triangle primitive of every mesh instance in the default scene (or
//! the first scene; all meshes when there is none) is imported under its
//! accumulated node transform: positions by the world matrix, normals by its
//! inverse transpose, winding flipped where the determinant is negative.
//! POSITION, NORMAL, TEXCOORD_0 (flipped to v-up like OBJ/PLY) and COLOR_0
//! (linear, to 8 bits) are read; material references (name, base colour,
//! base-colour texture, metallic, roughness) are recorded. Lines and points
//! are skipped and reported; sparse accessors are rejected.
//!
//! The JSON is parsed and validated by the `gltf` crate; accessor data is read
//! here with every offset, stride and count checked against the real buffer
//! length (a file's declared `byteLength` is not trusted). GLB files and
//! external buffers are copied into the staging directory before they are
//! memory-mapped, so a user editing the input cannot crash the import.

use std::fs::{self, File};
use std::path::Path;

use base64::Engine;
use gltf::accessor::{DataType, Dimensions};
use gltf::mesh::{Mode, Semantic};
use memmap2::Mmap;

use crate::builder::{Corner, MeshBuilder};
use crate::error::{ImportError, ImportErrorKind, Location};
use crate::store::MaterialRef;

const GLB_MAGIC: &[u8; 4] = b"glTF";
const CHUNK_JSON: u32 = 0x4E4F_534A;
const CHUNK_BIN: u32 = 0x004E_4942;

enum BufferData {
    Mapped(Mmap),
    Owned(Vec<u8>),
    Range(usize, usize),
}

struct Source {
    /// Backing map of a GLB (JSON + BIN chunks).
    glb: Option<Mmap>,
    buffers: Vec<BufferData>,
}

impl Source {
    fn buffer(&self, i: usize) -> &[u8] {
        match &self.buffers[i] {
            BufferData::Mapped(m) => &m[..],
            BufferData::Owned(v) => v,
            BufferData::Range(a, b) => &self.glb.as_ref().map(|m| &m[*a..*b]).unwrap_or(&[]),
        }
    }
}

/// Files copied into the staging directory, deleted on drop.
struct ScratchFiles(Vec<std::path::PathBuf>);

impl ScratchFiles {
    fn add(&mut self, p: std::path::PathBuf) -> std::path::PathBuf {
        self.0.push(p.clone());
        p
    }
}

impl Drop for ScratchFiles {
    fn drop(&mut self) {
        for p in &self.0 {
            let _ = fs::remove_file(p);
        }
    }
}

fn err(path: &Path, loc: Location, k: ImportErrorKind) -> ImportError {
    ImportError::new(path, loc, k)
}

fn copy_and_map(src: &Path, scratch: &Path) -> Result<Mmap, ImportErrorKind> {
    fs::copy(src, scratch).map_err(|e| ImportErrorKind::Io(format!("copying {}: {e}", src.display())))?;
    let f = File::open(scratch).map_err(|e| ImportErrorKind::Io(e.to_string()))?;
    // SAFETY: the copy lives in jnd's staging directory; nobody else writes it.
    unsafe { Mmap::map(&f) }.map_err(|e| ImportErrorKind::Io(e.to_string()))
}

/// Split a GLB container into its JSON and BIN chunk ranges.
fn glb_chunks(data: &[u8]) -> Result<(std::ops::Range<usize>, Option<std::ops::Range<usize>>), (u64, ImportErrorKind)> {
    let u32_at = |o: usize| -> Result<u32, (u64, ImportErrorKind)> {
        data.get(o..o + 4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .ok_or((o as u64, ImportErrorKind::Truncated("GLB header or chunk header".into())))
    };
    if data.len() < 12 || &data[0..4] != GLB_MAGIC {
        return Err((0, ImportErrorKind::Syntax("not a GLB file (magic `glTF` missing)".into())));
    }
    let version = u32_at(4)?;
    if version != 2 {
        return Err((4, ImportErrorKind::Unsupported(format!("GLB version {version} (only 2)"))));
    }
    let total = u32_at(8)? as usize;
    if total > data.len() {
        return Err((8, ImportErrorKind::CountExceedsFile { what: "GLB bytes".into(), claimed: total as u64, file_bytes: data.len() as u64 }));
    }
    let mut at = 12;
    let mut json = None;
    let mut bin = None;
    while at + 8 <= total {
        let len = u32_at(at)? as usize;
        let ty = u32_at(at + 4)?;
        let start = at + 8;
        let end = start.checked_add(len).filter(|&e| e <= total).ok_or((
            at as u64,
            ImportErrorKind::CountExceedsFile { what: "chunk bytes".into(), claimed: len as u64, file_bytes: total as u64 },
        ))?;
        match ty {
            CHUNK_JSON if json.is_none() => json = Some(start..end),
            CHUNK_BIN if bin.is_none() => bin = Some(start..end),
            _ => {}
        }
        at = (end + 3) & !3;
    }
    let json = json.ok_or((12, ImportErrorKind::Syntax("GLB has no JSON chunk".into())))?;
    Ok((json, bin))
}

/// A bounds-checked view of one accessor.
struct AccessorView<'a> {
    data: &'a [u8],
    start: usize,
    stride: usize,
    count: usize,
    comps: usize,
    ty: DataType,
    normalized: bool,
}

impl<'a> AccessorView<'a> {
    fn new(acc: &gltf::Accessor<'_>, src: &'a Source, what: &str) -> Result<AccessorView<'a>, ImportErrorKind> {
        if acc.sparse().is_some() {
            return Err(ImportErrorKind::Unsupported(format!("sparse accessor for {what}")));
        }
        let view = acc.view().ok_or_else(|| ImportErrorKind::Unsupported(format!("accessor for {what} without a buffer view")))?;
        let data = src.buffer(view.buffer().index());
        let comps = acc.dimensions().multiplicity();
        let elem = acc.data_type().size() * comps;
        let stride = view.stride().unwrap_or(elem);
        let view_end = view.offset().checked_add(view.length()).filter(|&e| e <= data.len()).ok_or_else(|| {
            ImportErrorKind::Truncated(format!("buffer view {} of {what} ends past its buffer ({} bytes)", view.index(), data.len()))
        })?;
        let start = view.offset() + acc.offset();
        let count = acc.count();
        if count > 0 {
            let last_end = stride
                .checked_mul(count - 1)
                .and_then(|x| x.checked_add(start))
                .and_then(|x| x.checked_add(elem))
                .filter(|&e| e <= view_end && stride >= elem);
            if last_end.is_none() {
                return Err(ImportErrorKind::Truncated(format!("accessor {} of {what} ({count} elements) overruns its buffer view", acc.index())));
            }
        }
        Ok(AccessorView { data, start, stride, count, comps, ty: acc.data_type(), normalized: acc.normalized() })
    }

    /// Component `c` of element `i` as f32 (normalized integers mapped to 0–1 / −1–1).
    #[inline]
    fn get(&self, i: usize, c: usize) -> f32 {
        let o = self.start + i * self.stride + c * self.ty.size();
        let b = &self.data[o..o + self.ty.size()];
        let n = self.normalized;
        match self.ty {
            DataType::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
            DataType::U8 => if n { b[0] as f32 / 255.0 } else { b[0] as f32 },
            DataType::I8 => if n { (b[0] as i8 as f32 / 127.0).max(-1.0) } else { b[0] as i8 as f32 },
            DataType::U16 => { let v = u16::from_le_bytes([b[0], b[1]]) as f32; if n { v / 65535.0 } else { v } }
            DataType::I16 => { let v = i16::from_le_bytes([b[0], b[1]]) as f32; if n { (v / 32767.0).max(-1.0) } else { v } }
            DataType::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f32,
        }
    }

    /// Element `i` as an integer index.
    #[inline]
    fn index(&self, i: usize) -> u64 {
        let o = self.start + i * self.stride;
        let b = &self.data[o..o + self.ty.size()];
        match self.ty {
            DataType::U8 => b[0] as u64,
            DataType::U16 => u16::from_le_bytes([b[0], b[1]]) as u64,
            DataType::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as u64,
            _ => u64::MAX,
        }
    }
}

type Mat4 = [[f64; 4]; 4];

fn mul(a: &Mat4, b: &Mat4) -> Mat4 {
    let mut r = [[0.0; 4]; 4];
    for c in 0..4 {
        for row in 0..4 {
            r[c][row] = (0..4).map(|k| a[k][row] * b[c][k]).sum();
        }
    }
    r
}

fn det3(m: &Mat4) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[2][1] * m[1][2]) - m[1][0] * (m[0][1] * m[2][2] - m[2][1] * m[0][2])
        + m[2][0] * (m[0][1] * m[1][2] - m[1][1] * m[0][2])
}

/// Inverse transpose of the upper 3×3 (columns), for normals.
fn normal_matrix(m: &Mat4) -> [[f64; 3]; 3] {
    let d = det3(m);
    let d = if d.abs() < 1e-300 { 1.0 } else { d };
    let a = |c: usize, r: usize| m[c][r];
    // Cofactor matrix / det = inverse transpose.
    let mut n = [[0.0; 3]; 3];
    for c in 0..3 {
        for r in 0..3 {
            let (c1, c2) = ((c + 1) % 3, (c + 2) % 3);
            let (r1, r2) = ((r + 1) % 3, (r + 2) % 3);
            n[c][r] = (a(c1, r1) * a(c2, r2) - a(c1, r2) * a(c2, r1)) / d;
        }
    }
    n
}

pub fn import_gltf(path: &Path, b: &mut MeshBuilder) -> Result<(), ImportError> {
    let whole = |k| err(path, Location::File, k);
    let head = {
        let mut f = File::open(path).map_err(|e| whole(ImportErrorKind::Io(e.to_string())))?;
        let mut h = [0u8; 4];
        let n = std::io::Read::read(&mut f, &mut h).map_err(|e| whole(ImportErrorKind::Io(e.to_string())))?;
        h[..n].to_vec()
    };
    // Copies made for mapping are removed when the import ends (declared
    // before `src`, so they outlive its maps).
    let mut scratch = ScratchFiles(Vec::new());
    let mut src = Source { glb: None, buffers: Vec::new() };
    let json_owned;
    let json_range;
    if head == GLB_MAGIC {
        b.report.format = "glb".into();
        let copy = scratch.add(b.scratch_path("input.glb"));
        let map = copy_and_map(path, &copy).map_err(whole)?;
        let (j, bin) = glb_chunks(&map).map_err(|(o, k)| err(path, Location::Byte(o), k))?;
        json_range = Some((j, bin));
        src.glb = Some(map);
        json_owned = None;
    } else {
        b.report.format = "gltf".into();
        let text = fs::read(path).map_err(|e| whole(ImportErrorKind::Io(e.to_string())))?;
        b.budget.charge(text.len() as u64).map_err(whole)?;
        json_owned = Some(text);
        json_range = None;
    }
    let json_bytes: &[u8] = match (&json_owned, &json_range, &src.glb) {
        (Some(t), _, _) => t,
        (None, Some((j, _)), Some(m)) => &m[j.clone()],
        _ => unreachable!("either JSON text or a GLB map is present"),
    };
    let root = gltf::json::Root::from_slice(json_bytes).map_err(|e| whole(ImportErrorKind::Syntax(format!("glTF JSON: {e}"))))?;
    check_primitive_references(&root).map_err(whole)?;
    // `gltf`'s validator has indexed out of range on hostile files before
    // (regressions.rs); treat any panic inside it as an invalid file.
    let validated = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| gltf::Document::from_json(root)))
        .map_err(|_| whole(ImportErrorKind::Syntax("invalid glTF: the validator rejected the document".into())))?;
    let doc = validated.map_err(|e| whole(ImportErrorKind::Syntax(format!("invalid glTF: {e}"))))?;
    let bin_range = json_range.and_then(|(_, bin)| bin);
    for (i, buf) in doc.buffers().enumerate() {
        let data = match buf.source() {
            gltf::buffer::Source::Bin => {
                let r = bin_range.clone().ok_or_else(|| whole(ImportErrorKind::Syntax("buffer refers to a missing GLB BIN chunk".into())))?;
                BufferData::Range(r.start, r.end)
            }
            gltf::buffer::Source::Uri(uri) if uri.starts_with("data:") => {
                let comma = uri.find(',').ok_or_else(|| whole(ImportErrorKind::Syntax(format!("buffer {i}: malformed data URI"))))?;
                if !uri[..comma].ends_with(";base64") {
                    return Err(whole(ImportErrorKind::Unsupported(format!("buffer {i}: data URI that is not base64"))));
                }
                let bytes = base64::engine::general_purpose::STANDARD
                    .decode(&uri[comma + 1..])
                    .map_err(|e| whole(ImportErrorKind::Syntax(format!("buffer {i}: bad base64: {e}"))))?;
                b.budget.charge(bytes.len() as u64).map_err(whole)?;
                BufferData::Owned(bytes)
            }
            gltf::buffer::Source::Uri(uri) => {
                if uri.contains("://") {
                    return Err(whole(ImportErrorKind::Unsupported(format!("buffer {i}: remote URI `{uri}`"))));
                }
                let rel = percent_decode(uri);
                let ext = path.parent().unwrap_or(Path::new(".")).join(&rel);
                let copy = scratch.add(b.scratch_path(&format!("buffer{i}.bin")));
                let map = copy_and_map(&ext, &copy).map_err(whole)?;
                BufferData::Mapped(map)
            }
        };
        src.buffers.push(data);
    }

    // Materials, indexed like the document's; one default for primitives without.
    let mut materials: Vec<MaterialRef> = doc
        .materials()
        .map(|m| {
            let pbr = m.pbr_metallic_roughness();
            let tex = pbr.base_color_texture().map(|t| match t.texture().source().source() {
                gltf::image::Source::Uri { uri, .. } => uri.to_string(),
                gltf::image::Source::View { view, mime_type } => format!("buffer view {} ({mime_type})", view.index()),
            });
            MaterialRef {
                name: m.name().map(str::to_string).unwrap_or_else(|| format!("material {}", m.index().unwrap_or(0))),
                base_color: Some(pbr.base_color_factor()),
                diffuse_texture: tex,
                metallic: Some(pbr.metallic_factor()),
                roughness: Some(pbr.roughness_factor()),
            }
        })
        .collect();
    let default_material = materials.len() as u32;
    materials.push(MaterialRef { name: "default".into(), ..Default::default() });
    b.set_materials(materials);

    // Mesh instances with their world matrices.
    let identity: Mat4 = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]];
    let mut instances: Vec<(gltf::Mesh, Mat4)> = Vec::new();
    match doc.default_scene().or_else(|| doc.scenes().next()) {
        Some(scene) => {
            let mut stack: Vec<(gltf::Node, Mat4)> = scene.nodes().map(|n| (n, identity)).collect();
            let mut visited = 0usize;
            while let Some((node, parent)) = stack.pop() {
                visited += 1;
                if visited > doc.nodes().len() * 64 + 1024 {
                    return Err(whole(ImportErrorKind::Syntax("node hierarchy has a cycle".into())));
                }
                let local = node.transform().matrix().map(|c| c.map(|x| x as f64));
                let world = mul(&parent, &local);
                if let Some(mesh) = node.mesh() {
                    instances.push((mesh, world));
                }
                for child in node.children() {
                    stack.push((child, world));
                }
            }
            instances.reverse();
        }
        None => instances.extend(doc.meshes().map(|m| (m, identity))),
    }

    for (mesh, world) in &instances {
        let flip = det3(world) < 0.0;
        let nm = normal_matrix(world);
        for prim in mesh.primitives() {
            let here = format!("mesh {} primitive {}", mesh.index(), prim.index());
            let perr = |k: ImportErrorKind| whole(ImportErrorKind::Syntax(format!("{here}: {k}")));
            match prim.mode() {
                Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan => {}
                m => {
                    b.report.skipped.push(format!("{here} ({m:?})"));
                    continue;
                }
            }
            let pos_acc = prim.get(&Semantic::Positions).ok_or_else(|| perr(ImportErrorKind::Syntax("no POSITION".into())))?;
            let pos = AccessorView::new(&pos_acc, &src, "POSITION").map_err(perr)?;
            if pos.comps != 3 || pos.ty != DataType::F32 && !matches!(pos_acc.dimensions(), Dimensions::Vec3) {
                return Err(perr(ImportErrorKind::Syntax("POSITION must be VEC3".into())));
            }
            let nrm = prim.get(&Semantic::Normals).map(|a| AccessorView::new(&a, &src, "NORMAL")).transpose().map_err(perr)?;
            let uv = prim.get(&Semantic::TexCoords(0)).map(|a| AccessorView::new(&a, &src, "TEXCOORD_0")).transpose().map_err(perr)?;
            let col = prim.get(&Semantic::Colors(0)).map(|a| AccessorView::new(&a, &src, "COLOR_0")).transpose().map_err(perr)?;
            for (a, name, want) in [(&nrm, "NORMAL", 3), (&uv, "TEXCOORD_0", 2)] {
                if let Some(a) = a {
                    if a.comps != want || a.count != pos.count {
                        return Err(perr(ImportErrorKind::Syntax(format!("{name} has {} components × {} (POSITION has {})", a.comps, a.count, pos.count))));
                    }
                }
            }
            if let Some(c) = &col {
                if c.comps < 3 || c.count != pos.count {
                    return Err(perr(ImportErrorKind::Syntax("COLOR_0 must be VEC3/VEC4 with one entry per vertex".into())));
                }
            }
            b.budget.charge(pos.count as u64 * 16).map_err(|k| perr(k))?;
            let mut remap: Vec<Corner> = Vec::with_capacity(pos.count);
            for i in 0..pos.count {
                let p = [pos.get(i, 0) as f64, pos.get(i, 1) as f64, pos.get(i, 2) as f64];
                let w = |r: usize| world[0][r] * p[0] + world[1][r] * p[1] + world[2][r] * p[2] + world[3][r];
                let wp = [w(0) as f32, w(1) as f32, w(2) as f32];
                if !wp.iter().all(|c| c.is_finite()) {
                    return Err(perr(ImportErrorKind::NonFinite { vertex: i as u64 }));
                }
                let mut c = Corner::new(b.add_position(wp).map_err(perr)?);
                if let Some(n) = &nrm {
                    let v = [n.get(i, 0) as f64, n.get(i, 1) as f64, n.get(i, 2) as f64];
                    let t = |r: usize| nm[0][r] * v[0] + nm[1][r] * v[1] + nm[2][r] * v[2];
                    let t = [t(0), t(1), t(2)];
                    let len = (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt();
                    if len > 0.0 && len.is_finite() {
                        c.normal = b.add_normal(t.map(|x| (x / len) as f32)).map_err(perr)?;
                    }
                }
                if let Some(t) = &uv {
                    c.uv = b.add_uv([t.get(i, 0), 1.0 - t.get(i, 1)]).map_err(perr)?;
                }
                if let Some(k) = &col {
                    let to8 = |x: f32| (x * 255.0).round().clamp(0.0, 255.0) as u8;
                    let a = if k.comps == 4 { to8(k.get(i, 3)) } else { 255 };
                    c.color = b.add_color([to8(k.get(i, 0)), to8(k.get(i, 1)), to8(k.get(i, 2)), a]).map_err(perr)?;
                }
                b.bind_vertex(c).map_err(perr)?;
                remap.push(c);
            }
            // Index list (implicit 0..n when absent).
            let idx = prim.indices().map(|a| AccessorView::new(&a, &src, "indices")).transpose().map_err(perr)?;
            let n_idx = idx.as_ref().map_or(pos.count, |a| a.count);
            let get = |k: usize| -> Result<Corner, ImportError> {
                let v = idx.as_ref().map_or(k as u64, |a| a.index(k));
                remap.get(v as usize).copied().ok_or_else(|| perr(ImportErrorKind::IndexOutOfRange { index: v as i64, vertices: remap.len() as u64 }))
            };
            let material = prim.material().index().map_or(default_material, |m| m as u32);
            let emit = |a: Corner, bb: Corner, c: Corner, b: &mut MeshBuilder| -> Result<(), ImportError> {
                b.report.input_faces += 1;
                let tri = if flip { [a, c, bb] } else { [a, bb, c] };
                b.add_triangle(tri, material).map_err(perr)?;
                Ok(())
            };
            match prim.mode() {
                Mode::Triangles => {
                    for t in 0..n_idx / 3 {
                        emit(get(3 * t)?, get(3 * t + 1)?, get(3 * t + 2)?, b)?;
                    }
                }
                Mode::TriangleStrip => {
                    for t in 0..n_idx.saturating_sub(2) {
                        let (x, y) = if t % 2 == 0 { (t + 1, t + 2) } else { (t + 2, t + 1) };
                        emit(get(t)?, get(x)?, get(y)?, b)?;
                    }
                }
                _ => {
                    for t in 1..n_idx.saturating_sub(1) {
                        emit(get(0)?, get(t)?, get(t + 1)?, b)?;
                    }
                }
            }
        }
    }
    Ok(())
}

/// The `gltf` validator follows a primitive's POSITION accessor index
/// without checking it; check every accessor a primitive names first.
fn check_primitive_references(root: &gltf::json::Root) -> Result<(), ImportErrorKind> {
    let n = root.accessors.len();
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, prim) in mesh.primitives.iter().enumerate() {
            let attrs = prim.attributes.values().map(|i| i.value());
            let targets = prim.targets.iter().flatten().flat_map(|t| [t.positions, t.normals, t.tangents]).flatten().map(|i| i.value());
            if let Some(bad) = attrs.chain(prim.indices.map(|i| i.value())).chain(targets).find(|&i| i >= n) {
                return Err(ImportErrorKind::Syntax(format!("mesh {m} primitive {p} names accessor {bad}, but there are {n}")));
            }
        }
    }
    Ok(())
}

fn percent_decode(s: &str) -> String {
    let bytes = s.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' && i + 2 < bytes.len() && s.is_char_boundary(i + 1) && s.is_char_boundary(i + 3) {
            if let Ok(v) = u8::from_str_radix(&s[i + 1..i + 3], 16) {
                out.push(v);
                i += 3;
                continue;
            }
        }
        out.push(bytes[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}
