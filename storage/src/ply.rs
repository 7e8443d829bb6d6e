//! PLY reader (ASCII, binary little- and big-endian) and binary writer.
//!
//! Source: Greg Turk, "The PLY Polygon File Format" (1994). Any property order
//! and any scalar type are accepted; the `vertex` element supplies x/y/z and
//! optionally nx/ny/nz, red/green/blue/alpha (integers as is, floats × 255)
//! and u/v (also s/t, texture_u/texture_v); the `face` element's
//! `vertex_indices` (or `vertex_index`) list is fan-triangulated. Other
//! elements (range-scan `camera`, `edge`, …) are read past and reported.
//!
//! Bounds: before anything is allocated, the element counts of the header are
//! checked against the bytes the file has left (a binary vertex needs its
//! stride, an ASCII value at least two bytes), so a 1 KB file cannot claim
//! 4 billion vertices. Memory is the builder's per-vertex tables plus a
//! 16-byte remap entry per input vertex, charged to the budget.

use std::fs::File;
use std::io::{BufWriter, Read, Write};
use std::path::Path;

use crate::builder::{Corner, MeshBuilder};
use crate::byte_stream::{parse_f64, ByteStream};
use crate::error::{ImportError, ImportErrorKind, Location, StoreError};
use crate::store::{AttributeKind, MeshStore};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Encoding {
    Ascii,
    BinaryLe,
    BinaryBe,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(s: &str) -> Option<Scalar> {
        Some(match s {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }
    /// Decode an integer value (indices), without going through f64.
    #[inline]
    fn decode_index(self, b: &[u8], enc: Encoding) -> i64 {
        let be = enc == Encoding::BinaryBe;
        match self {
            Scalar::I8 => b[0] as i8 as i64,
            Scalar::U8 => b[0] as i64,
            Scalar::I16 => { let a = [b[0], b[1]]; (if be { i16::from_be_bytes(a) } else { i16::from_le_bytes(a) }) as i64 }
            Scalar::U16 => { let a = [b[0], b[1]]; (if be { u16::from_be_bytes(a) } else { u16::from_le_bytes(a) }) as i64 }
            Scalar::I32 => { let a = [b[0], b[1], b[2], b[3]]; (if be { i32::from_be_bytes(a) } else { i32::from_le_bytes(a) }) as i64 }
            Scalar::U32 => { let a = [b[0], b[1], b[2], b[3]]; (if be { u32::from_be_bytes(a) } else { u32::from_le_bytes(a) }) as i64 }
            // Float index types are rejected before faces are read.
            Scalar::F32 | Scalar::F64 => -1,
        }
    }
    fn is_float(self) -> bool {
        matches!(self, Scalar::F32 | Scalar::F64)
    }
    /// Decode one value of this type from `b` (exactly `size()` bytes).
    #[inline]
    fn decode(self, b: &[u8], enc: Encoding) -> f64 {
        macro_rules! rd {
            ($t:ty, $n:expr) => {{
                let mut a = [0u8; $n];
                a.copy_from_slice(&b[..$n]);
                if enc == Encoding::BinaryBe { <$t>::from_be_bytes(a) as f64 } else { <$t>::from_le_bytes(a) as f64 }
            }};
        }
        match self {
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::U8 => b[0] as f64,
            Scalar::I16 => rd!(i16, 2),
            Scalar::U16 => rd!(u16, 2),
            Scalar::I32 => rd!(i32, 4),
            Scalar::U32 => rd!(u32, 4),
            Scalar::F32 => rd!(f32, 4),
            Scalar::F64 => rd!(f64, 8),
        }
    }
}

#[derive(Debug, Clone)]
struct Property {
    name: String,
    /// `Some(count type)` for a list property.
    list: Option<Scalar>,
    ty: Scalar,
}

#[derive(Debug, Clone)]
struct Element {
    name: String,
    count: u64,
    props: Vec<Property>,
}

impl Element {
    /// Fewest bytes one instance can take in the file.
    fn min_bytes(&self, enc: Encoding) -> u64 {
        self.props
            .iter()
            .map(|p| match (enc, p.list) {
                (Encoding::Ascii, _) => 2,
                (_, Some(c)) => c.size() as u64,
                (_, None) => p.ty.size() as u64,
            })
            .sum()
    }
    fn find(&self, names: &[&str]) -> Option<usize> {
        self.props.iter().position(|p| p.list.is_none() && names.contains(&p.name.as_str()))
    }
}

struct Header {
    encoding: Encoding,
    elements: Vec<Element>,
    /// Header lines that are not PLY keywords, read as comments.
    warnings: Vec<String>,
}

fn parse_header<R: Read>(s: &mut ByteStream<R>, file_bytes: u64) -> Result<Header, ImportErrorKind> {
    let syntax = |m: String| ImportErrorKind::Syntax(m);
    let first = s.next_line()?.ok_or_else(|| ImportErrorKind::Truncated("empty file".into()))?;
    if first != b"ply" {
        return Err(syntax("not a PLY file: the first line must be `ply`".into()));
    }
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    let mut warnings = Vec::new();
    loop {
        let line_no = s.line();
        let line = s.next_line()?.ok_or_else(|| ImportErrorKind::Truncated("header has no end_header".into()))?;
        let line = std::str::from_utf8(line).map_err(|_| ImportErrorKind::NotUtf8)?;
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.first().copied() {
            None | Some("comment") | Some("obj_info") => {}
            Some("format") => {
                encoding = Some(match (words.get(1).copied(), words.get(2).copied()) {
                    (Some("ascii"), Some("1.0")) => Encoding::Ascii,
                    (Some("binary_little_endian"), Some("1.0")) => Encoding::BinaryLe,
                    (Some("binary_big_endian"), Some("1.0")) => Encoding::BinaryBe,
                    _ => return Err(syntax(format!("unknown format line `{line}`"))),
                })
            }
            Some("element") => {
                let (Some(name), Some(count), None) = (words.get(1), words.get(2), words.get(3)) else {
                    return Err(syntax(format!("bad element line `{line}`")));
                };
                let count: u64 = count.parse().map_err(|_| syntax(format!("bad element count `{count}`")))?;
                elements.push(Element { name: name.to_string(), count, props: Vec::new() });
            }
            Some("property") => {
                let el = elements.last_mut().ok_or_else(|| syntax("property before any element".into()))?;
                let prop = match words.get(1).copied() {
                    Some("list") => {
                        let (Some(c), Some(t), Some(n), None) = (words.get(2), words.get(3), words.get(4), words.get(5)) else {
                            return Err(syntax(format!("bad list property `{line}`")));
                        };
                        let c = Scalar::parse(c).ok_or_else(|| syntax(format!("unknown type `{c}`")))?;
                        if c.is_float() {
                            return Err(syntax(format!("list count type must be an integer in `{line}`")));
                        }
                        let t = Scalar::parse(t).ok_or_else(|| syntax(format!("unknown type `{t}`")))?;
                        Property { name: n.to_string(), list: Some(c), ty: t }
                    }
                    Some(t) => {
                        let (Some(n), None) = (words.get(2), words.get(3)) else {
                            return Err(syntax(format!("bad property line `{line}`")));
                        };
                        let t = Scalar::parse(t).ok_or_else(|| syntax(format!("unknown type `{t}`")))?;
                        Property { name: n.to_string(), list: None, ty: t }
                    }
                    None => return Err(syntax("empty property line".into())),
                };
                el.props.push(prop);
            }
            Some("end_header") => break,
            // Some exporters write free text without `comment` (Blender 2.4x).
            Some(w) => warnings.push(format!("header line {line_no}: unknown keyword `{w}` read as a comment")),
        }
    }
    let encoding = encoding.ok_or_else(|| syntax("header has no format line".into()))?;
    // Counts against the file size, before anything is allocated.
    let left = file_bytes.saturating_sub(s.offset());
    let mut need: u64 = 0;
    for e in &elements {
        let b = e.count.saturating_mul(e.min_bytes(encoding));
        need = need.saturating_add(b);
        if need > left {
            return Err(ImportErrorKind::CountExceedsFile { what: format!("`{}` elements", e.name), claimed: e.count, file_bytes });
        }
    }
    Ok(Header { encoding, elements, warnings })
}

/// Reads one element instance's values into `vals` (scalars) and `lists`.
struct RecordReader {
    encoding: Encoding,
}

impl RecordReader {
    /// Read one scalar.
    #[inline]
    fn scalar<R: Read>(&self, s: &mut ByteStream<R>, ty: Scalar) -> Result<f64, ImportErrorKind> {
        match self.encoding {
            Encoding::Ascii => {
                let tok = s.next_token()?.ok_or_else(|| ImportErrorKind::Truncated("missing value".into()))?;
                let v = parse_f64(tok).ok_or_else(|| {
                    ImportErrorKind::Syntax(format!("`{}` is not a number", String::from_utf8_lossy(tok)))
                })?;
                if !ty.is_float() && v.fract() != 0.0 {
                    return Err(ImportErrorKind::Syntax(format!("`{v}` is not an integer")));
                }
                Ok(v)
            }
            enc => Ok(ty.decode(s.take(ty.size(), "a property value")?, enc)),
        }
    }

    /// Read a list count, checked to fit in what the file still has.
    fn list_len<R: Read>(&self, s: &mut ByteStream<R>, p: &Property) -> Result<u64, ImportErrorKind> {
        let c = self.scalar(s, p.list.unwrap())?;
        if c < 0.0 || c > u32::MAX as f64 {
            return Err(ImportErrorKind::Syntax(format!("list `{}` has a bad length {c}", p.name)));
        }
        Ok(c as u64)
    }
}

/// Where the next record starts: its line (ASCII) or byte offset (binary).
fn loc<R: Read>(s: &mut ByteStream<R>, enc: Encoding) -> Location {
    if enc == Encoding::Ascii {
        // Errors here surface when the record itself is read.
        let _ = s.skip_whitespace();
        s.line_location()
    } else {
        s.byte_location()
    }
}

/// Import a PLY file into `b`.
pub fn import_ply(path: &Path, b: &mut MeshBuilder) -> Result<(), ImportError> {
    let file = File::open(path).map_err(|e| ImportError::new(path, Location::File, ImportErrorKind::Io(e.to_string())))?;
    let file_bytes = file.metadata().map(|m| m.len()).unwrap_or(0);
    let mut s = ByteStream::new(file);
    let header = parse_header(&mut s, file_bytes).map_err(|k| ImportError::new(path, s.line_location(), k))?;
    let enc = header.encoding;
    b.report.warnings.extend(header.warnings.iter().cloned());
    b.report.format = format!("ply ({})", match enc { Encoding::Ascii => "ascii", Encoding::BinaryLe => "binary little-endian", Encoding::BinaryBe => "binary big-endian" });
    let rr = RecordReader { encoding: enc };
    // Input vertex -> welded corner.
    let mut remap: Vec<Corner> = Vec::new();
    let mut seen_vertex = false;
    for el in &header.elements {
        let at = |s: &ByteStream<File>, k| ImportError::new(path, if enc == Encoding::Ascii { s.line_location() } else { s.byte_location() }, k);
        match el.name.as_str() {
            "vertex" => {
                seen_vertex = true;
                let xyz = [el.find(&["x"]), el.find(&["y"]), el.find(&["z"])];
                let [Some(x), Some(y), Some(z)] = xyz else {
                    return Err(ImportError::new(path, Location::File, ImportErrorKind::Syntax("vertex element lacks x, y or z".into())));
                };
                let n = [el.find(&["nx"]), el.find(&["ny"]), el.find(&["nz"])];
                let normal = if let [Some(a), Some(bb), Some(c)] = n { Some([a, bb, c]) } else { None };
                let uvp = [
                    el.find(&["u", "s", "texture_u", "texture_s"]),
                    el.find(&["v", "t", "texture_v", "texture_t"]),
                ];
                let uv = if let [Some(a), Some(bb)] = uvp { Some([a, bb]) } else { None };
                let cp = [
                    el.find(&["red", "r", "diffuse_red"]),
                    el.find(&["green", "g", "diffuse_green"]),
                    el.find(&["blue", "b", "diffuse_blue"]),
                ];
                let alpha = el.find(&["alpha", "a", "diffuse_alpha"]);
                let color = if let [Some(a), Some(bb), Some(c)] = cp { Some([a, bb, c]) } else { None };
                b.budget.charge(el.count * 16).map_err(|k| at(&s, k))?;
                // The count was checked against the file size, so this is bounded.
                remap.reserve_exact(el.count as usize);
                let mut block: Vec<[f32; 3]> = Vec::with_capacity(el.count as usize);
                let mut vals = vec![0f64; el.props.len()];
                // Byte offset of each property when the record has a fixed size.
                let fixed: Option<Vec<usize>> = (enc != Encoding::Ascii && el.props.iter().all(|p| p.list.is_none())).then(|| {
                    el.props.iter().scan(0, |o, p| { let here = *o; *o += p.ty.size(); Some(here) }).collect()
                });
                let stride: usize = el.props.iter().map(|p| p.ty.size()).sum();
                for i in 0..el.count {
                    let here = loc(&mut s, enc);
                    if let Some(offsets) = &fixed {
                        // Binary record of scalars only: one read, decode in place.
                        let rec = s.take(stride, "a vertex record").map_err(|k| ImportError::new(path, here, k))?;
                        for (j, p) in el.props.iter().enumerate() {
                            vals[j] = p.ty.decode(&rec[offsets[j]..], enc);
                        }
                    } else {
                        for (j, p) in el.props.iter().enumerate() {
                            if p.list.is_some() {
                                let n = rr.list_len(&mut s, p).map_err(|k| at(&s, k))?;
                                for _ in 0..n {
                                    rr.scalar(&mut s, p.ty).map_err(|k| at(&s, k))?;
                                }
                            } else {
                                vals[j] = rr.scalar(&mut s, p.ty).map_err(|k| at(&s, k))?;
                            }
                        }
                    }
                    let p = [vals[x] as f32, vals[y] as f32, vals[z] as f32];
                    if !p.iter().all(|c| c.is_finite()) {
                        return Err(ImportError::new(path, here, ImportErrorKind::NonFinite { vertex: i }));
                    }
                    block.push(p);
                    // The vertex id is filled in once the block is welded.
                    let mut c = Corner::new(u32::MAX);
                    if let Some(n) = normal {
                        let nv = n.map(|k| vals[k] as f32);
                        if nv.iter().all(|c| c.is_finite()) {
                            c.normal = b.add_normal(nv).map_err(|k| ImportError::new(path, here, k))?;
                        }
                    }
                    if let Some(t) = uv {
                        c.uv = b.add_uv(t.map(|k| vals[k] as f32)).map_err(|k| ImportError::new(path, here, k))?;
                    }
                    if let Some(cc) = color {
                        let to8 = |k: usize| {
                            let v = vals[k];
                            let v = if el.props[k].ty.is_float() { v * 255.0 } else { v };
                            v.round().clamp(0.0, 255.0) as u8
                        };
                        let a = alpha.map(to8).unwrap_or(255);
                        c.color = b.add_color([to8(cc[0]), to8(cc[1]), to8(cc[2]), a]).map_err(|k| ImportError::new(path, here, k))?;
                    }
                    remap.push(c);
                }
                let ids = b.add_positions(&block).map_err(|k| at(&s, k))?;
                for (c, id) in remap.iter_mut().zip(ids) {
                    c.vertex = id;
                    b.bind_vertex(*c).map_err(|k| at(&s, k))?;
                }
            }
            "face" => {
                if !seen_vertex {
                    return Err(ImportError::new(path, loc(&mut s, enc), ImportErrorKind::Unsupported("face element before the vertex element".into())));
                }
                let idx = el
                    .props
                    .iter()
                    .position(|p| p.list.is_some() && (p.name == "vertex_indices" || p.name == "vertex_index"))
                    .ok_or_else(|| ImportError::new(path, Location::File, ImportErrorKind::Syntax("face element has no vertex_indices list".into())))?;
                if el.props[idx].ty.is_float() {
                    return Err(ImportError::new(path, Location::File, ImportErrorKind::Syntax("vertex_indices must be integers".into())));
                }
                let nverts = remap.len() as u64;
                let mut poly: Vec<Corner> = Vec::new();
                // The common binary layout (one index list, one-byte count):
                // two reads per face, no per-property dispatch.
                let p0 = &el.props[0];
                if enc != Encoding::Ascii && el.props.len() == 1 && p0.list == Some(Scalar::U8) {
                    let sz = p0.ty.size();
                    for _ in 0..el.count {
                        b.report.input_faces += 1;
                        let here = Location::Byte(s.offset());
                        let n = s.take(1, "a face's vertex count").map_err(|k| ImportError::new(path, here, k))?[0] as usize;
                        let list = s.take(n * sz, "a face's vertex indices").map_err(|k| ImportError::new(path, here, k))?;
                        binary_corners(list, p0.ty, enc, &remap, &mut poly).map_err(|k| ImportError::new(path, here, k))?;
                        add_polygon(b, &poly, 0).map_err(|k| ImportError::new(path, here, k))?;
                    }
                    continue;
                }
                for _ in 0..el.count {
                    b.report.input_faces += 1;
                    let here = loc(&mut s, enc);
                    for (j, p) in el.props.iter().enumerate() {
                        if p.list.is_none() {
                            rr.scalar(&mut s, p.ty).map_err(|k| at(&s, k))?;
                            continue;
                        }
                        let n = rr.list_len(&mut s, p).map_err(|k| at(&s, k))?;
                        if j != idx {
                            for _ in 0..n {
                                rr.scalar(&mut s, p.ty).map_err(|k| at(&s, k))?;
                            }
                            continue;
                        }
                        poly.clear();
                        if enc == Encoding::Ascii {
                            for _ in 0..n {
                                let v = rr.scalar(&mut s, p.ty).map_err(|k| at(&s, k))?;
                                if v < 0.0 || v >= nverts as f64 {
                                    return Err(ImportError::new(path, here, ImportErrorKind::IndexOutOfRange { index: v as i64, vertices: nverts }));
                                }
                                poly.push(remap[v as usize]);
                            }
                        } else {
                            // The whole index list in one read.
                            let list = s.take(n as usize * p.ty.size(), "a face's vertex indices").map_err(|k| ImportError::new(path, here, k))?;
                            binary_corners(list, p.ty, enc, &remap, &mut poly).map_err(|k| ImportError::new(path, here, k))?;
                        }
                    }
                    add_polygon(b, &poly, 0).map_err(|k| ImportError::new(path, here, k))?;
                }
            }
            other => {
                b.report.skipped.push(format!("element `{other}` ({} records)", el.count));
                for _ in 0..el.count {
                    for p in &el.props {
                        let n = if p.list.is_some() { rr.list_len(&mut s, p).map_err(|k| at(&s, k))? } else { 1 };
                        match enc {
                            Encoding::Ascii => {
                                for _ in 0..n {
                                    rr.scalar(&mut s, p.ty).map_err(|k| at(&s, k))?;
                                }
                            }
                            _ => s.skip(n * p.ty.size() as u64, "a skipped element").map_err(|k| at(&s, k))?,
                        }
                    }
                }
            }
        }
    }
    Ok(())
}

/// Decode a binary vertex-index list into `poly` (cleared first), checking
/// every index against the vertices read.
fn binary_corners(list: &[u8], ty: Scalar, enc: Encoding, remap: &[Corner], poly: &mut Vec<Corner>) -> Result<(), ImportErrorKind> {
    poly.clear();
    for c in list.chunks_exact(ty.size()) {
        let v = ty.decode_index(c, enc);
        if v < 0 || v as u64 >= remap.len() as u64 {
            return Err(ImportErrorKind::IndexOutOfRange { index: v, vertices: remap.len() as u64 });
        }
        poly.push(remap[v as usize]);
    }
    Ok(())
}

/// Fan-triangulate a polygon (shared by the PLY, OFF and OBJ readers).
pub(crate) fn add_polygon(b: &mut MeshBuilder, poly: &[Corner], material: u32) -> Result<(), ImportErrorKind> {
    if poly.len() < 3 {
        b.report.dropped_degenerate += 1;
        return Ok(());
    }
    if poly.len() > 3 {
        b.report.triangulated_polygons += 1;
    }
    for i in 1..poly.len() - 1 {
        b.add_triangle([poly[0], poly[i], poly[i + 1]], material)?;
    }
    Ok(())
}

/// Per-vertex arrays to write as binary little-endian PLY.
pub struct MeshArrays<'a> {
    pub positions: &'a [[f32; 3]],
    pub normals: Option<&'a [[f32; 3]]>,
    pub uvs: Option<&'a [[f32; 2]]>,
    pub colors: Option<&'a [[u8; 4]]>,
    pub triangles: &'a [[u32; 3]],
}

/// Write per-vertex arrays as binary little-endian PLY (fsynced).
pub fn write_ply(path: &Path, m: &MeshArrays<'_>) -> Result<(), StoreError> {
    let io = |e: std::io::Error| StoreError::io(path, e);
    let mut w = BufWriter::with_capacity(1 << 20, File::create(path).map_err(io)?);
    let mut h = String::from("ply\nformat binary_little_endian 1.0\ncomment written by jnd\n");
    h += &format!("element vertex {}\nproperty float x\nproperty float y\nproperty float z\n", m.positions.len());
    if m.normals.is_some() {
        h += "property float nx\nproperty float ny\nproperty float nz\n";
    }
    if m.uvs.is_some() {
        h += "property float u\nproperty float v\n";
    }
    if m.colors.is_some() {
        h += "property uchar red\nproperty uchar green\nproperty uchar blue\nproperty uchar alpha\n";
    }
    h += &format!("element face {}\nproperty list uchar uint vertex_indices\nend_header\n", m.triangles.len());
    w.write_all(h.as_bytes()).map_err(io)?;
    let mut rec = Vec::with_capacity(40);
    for v in 0..m.positions.len() {
        rec.clear();
        rec.extend_from_slice(bytemuck::cast_slice(&m.positions[v]));
        if let Some(n) = m.normals {
            rec.extend_from_slice(bytemuck::cast_slice(&n[v]));
        }
        if let Some(u) = m.uvs {
            rec.extend_from_slice(bytemuck::cast_slice(&u[v]));
        }
        if let Some(c) = m.colors {
            rec.extend_from_slice(&c[v]);
        }
        w.write_all(&rec).map_err(io)?;
    }
    for t in m.triangles {
        let mut r = [3u8; 13];
        r[1..].copy_from_slice(bytemuck::cast_slice(t));
        w.write_all(&r).map_err(io)?;
    }
    w.into_inner().map_err(|e| io(e.into_error()))?.sync_all().map_err(io)
}

/// Write a store as binary little-endian PLY: positions, per-vertex normals,
/// uv and colours. Per-corner attributes are written by splitting each vertex
/// once per distinct attribute combination (the extra copies follow the
/// originals, so re-importing welds them back into the same vertex order).
pub fn export_ply(store: &MeshStore, path: &Path) -> Result<(), StoreError> {
    let pos = store.positions();
    let tris = store.triangles();
    let normals = store.attribute(AttributeKind::Normal);
    let uvs = store.attribute(AttributeKind::Uv);
    let colors = store.attribute(AttributeKind::Color);
    // Output vertices: (position index, attribute indices).
    let mut out_vertices: Vec<(u32, [u32; 3])> = (0..pos.len() as u32).map(|v| (v, [v, v, v])).collect();
    let mut out_tris: Vec<[u32; 3]> = tris.to_vec();
    if store.attributes().iter().any(|a| a.meta.per_corner) {
        let mut first: Vec<Option<[u32; 3]>> = vec![None; pos.len()];
        let mut split: rustc_hash::FxHashMap<(u32, [u32; 3]), u32> = Default::default();
        for (t, tri) in tris.iter().enumerate() {
            for k in 0..3 {
                let v = tri[k];
                let ids = [
                    normals.map_or(0, |a| a.index(t, k, v)),
                    uvs.map_or(0, |a| a.index(t, k, v)),
                    colors.map_or(0, |a| a.index(t, k, v)),
                ];
                let slot = &mut first[v as usize];
                out_tris[t][k] = match slot {
                    None => {
                        *slot = Some(ids);
                        out_vertices[v as usize].1 = ids;
                        v
                    }
                    Some(f) if *f == ids => v,
                    Some(_) => *split.entry((v, ids)).or_insert_with(|| {
                        out_vertices.push((v, ids));
                        out_vertices.len() as u32 - 1
                    }),
                };
            }
        }
    }
    let positions: Vec<[f32; 3]> = out_vertices.iter().map(|&(v, _)| pos[v as usize]).collect();
    let n: Option<Vec<[f32; 3]>> = normals.and_then(|a| a.normals()).map(|t| out_vertices.iter().map(|&(_, i)| t[i[0] as usize]).collect());
    let u: Option<Vec<[f32; 2]>> = uvs.and_then(|a| a.uvs()).map(|t| out_vertices.iter().map(|&(_, i)| t[i[1] as usize]).collect());
    let c: Option<Vec<[u8; 4]>> = colors.and_then(|a| a.colors()).map(|t| out_vertices.iter().map(|&(_, i)| t[i[2] as usize]).collect());
    write_ply(path, &MeshArrays { positions: &positions, normals: n.as_deref(), uvs: u.as_deref(), colors: c.as_deref(), triangles: &out_tris })
}
