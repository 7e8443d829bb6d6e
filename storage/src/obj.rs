//! Wavefront OBJ reader and writer.
//!
//! The geometry is read line by line in one pass, never holding the text:
//! `v x y z [w]` (also `v x y z r g b [a]` vertex colours, 0–1),
//! `vt u [v [w]]`, `vn x y z`, and `f` with `v`, `v/vt`, `v//vn`, `v/vt/vn`
//! corners, negative (relative) indices included; polygons are
//! fan-triangulated. `usemtl` selects a material from the `mtllib` files,
//! which are parsed with `tobj` (missing libraries are reported, not fatal).
//! `o`, `g`, `s` are ignored; `l`, `p` and free-form geometry are skipped and
//! reported. Departure from DESIGN's "OBJ via tobj": `tobj` builds whole models
//! in memory and reports no line numbers, so only the MTL part uses it.

use std::fs::File;
use std::io::{BufReader, BufWriter, Write};
use std::path::Path;

use rustc_hash::FxHashMap;

use crate::builder::{Corner, MeshBuilder};
use crate::byte_stream::{parse_f32, parse_i64, ByteStream};
use crate::error::{ImportError, ImportErrorKind, Location, StoreError};
use crate::ply::add_polygon;
use crate::store::{AttributeKind, MaterialRef, MeshStore};

fn words(line: &[u8]) -> impl Iterator<Item = &[u8]> {
    line.split(|b| b.is_ascii_whitespace()).filter(|t| !t.is_empty())
}

fn floats<'a>(it: impl Iterator<Item = &'a [u8]>, out: &mut Vec<f32>) -> Result<(), ImportErrorKind> {
    out.clear();
    for t in it {
        out.push(parse_f32(t).ok_or_else(|| ImportErrorKind::Syntax(format!("`{}` is not a number", String::from_utf8_lossy(t))))?);
    }
    Ok(())
}

/// Resolve a 1-based or negative OBJ index against `len` entries.
fn resolve(tok: &[u8], len: usize, what: &str) -> Result<u32, ImportErrorKind> {
    let i = parse_i64(tok).ok_or_else(|| ImportErrorKind::Syntax(format!("bad {what} index `{}`", String::from_utf8_lossy(tok))))?;
    let idx = if i > 0 { i - 1 } else { len as i64 + i };
    if i == 0 || idx < 0 || idx >= len as i64 {
        return Err(ImportErrorKind::IndexOutOfRange { index: i, vertices: len as u64 });
    }
    Ok(idx as u32)
}

fn load_mtllib(obj: &Path, name: &str, b: &mut MeshBuilder, by_name: &mut FxHashMap<String, u32>) {
    let path = obj.parent().unwrap_or(Path::new(".")).join(name);
    let loaded = File::open(&path).map_err(|e| e.to_string()).and_then(|f| tobj::load_mtl_buf(&mut BufReader::new(f)).map_err(|e| e.to_string()));
    match loaded {
        Ok((mats, _)) => {
            for m in mats {
                let r = MaterialRef {
                    name: m.name.clone(),
                    base_color: m.diffuse.map(|d| [d[0], d[1], d[2], m.dissolve.unwrap_or(1.0)]),
                    diffuse_texture: m.diffuse_texture.clone(),
                    metallic: None,
                    roughness: None,
                };
                let id = b.push_material(r);
                by_name.entry(m.name).or_insert(id);
            }
        }
        Err(e) => b.report.warnings.push(format!("material library {}: {e}; materials left undefined", path.display())),
    }
}

pub fn import_obj(path: &Path, b: &mut MeshBuilder) -> Result<(), ImportError> {
    let file = File::open(path).map_err(|e| ImportError::new(path, Location::File, ImportErrorKind::Io(e.to_string())))?;
    let mut s = ByteStream::new(file);
    b.report.format = "obj".into();
    let mut positions: Vec<Corner> = Vec::new();
    let mut uvs: Vec<u32> = Vec::new();
    let mut normals: Vec<u32> = Vec::new();
    let mut by_name: FxHashMap<String, u32> = FxHashMap::default();
    let mut material = 0u32;
    let mut vals = Vec::with_capacity(8);
    let mut poly: Vec<Corner> = Vec::new();
    let mut skipped: FxHashMap<String, u64> = FxHashMap::default();
    loop {
        let Some((ln, line)) = s.next_numbered_line().map_err(|k| ImportError::new(path, Location::File, k))? else { break };
        let at = |k| ImportError::new(path, Location::Line(ln), k);
        let mut w = words(line);
        let Some(kw) = w.next() else { continue };
        if kw[0] == b'#' {
            continue;
        }
        match kw {
            b"v" => {
                floats(w, &mut vals).map_err(at)?;
                if vals.len() < 3 {
                    return Err(at(ImportErrorKind::Syntax(format!("`v` needs 3 coordinates, got {}", vals.len()))));
                }
                let p = [vals[0], vals[1], vals[2]];
                if !p.iter().all(|c| c.is_finite()) {
                    return Err(at(ImportErrorKind::NonFinite { vertex: positions.len() as u64 }));
                }
                b.budget.charge(16).map_err(at)?;
                let mut c = Corner::new(b.add_position(p).map_err(at)?);
                if vals.len() >= 6 {
                    let to8 = |v: f32| (v * 255.0).round().clamp(0.0, 255.0) as u8;
                    let a = vals.get(6).map_or(255, |&a| to8(a));
                    c.color = b.add_color([to8(vals[3]), to8(vals[4]), to8(vals[5]), a]).map_err(at)?;
                    b.bind_vertex(c).map_err(at)?;
                }
                positions.push(c);
            }
            b"vt" => {
                floats(w, &mut vals).map_err(at)?;
                if vals.is_empty() {
                    return Err(at(ImportErrorKind::Syntax("`vt` needs a coordinate".into())));
                }
                b.budget.charge(4).map_err(at)?;
                uvs.push(b.add_uv([vals[0], vals.get(1).copied().unwrap_or(0.0)]).map_err(at)?);
            }
            b"vn" => {
                floats(w, &mut vals).map_err(at)?;
                if vals.len() < 3 {
                    return Err(at(ImportErrorKind::Syntax("`vn` needs 3 components".into())));
                }
                b.budget.charge(4).map_err(at)?;
                normals.push(b.add_normal([vals[0], vals[1], vals[2]]).map_err(at)?);
            }
            b"f" => {
                b.report.input_faces += 1;
                poly.clear();
                for corner in w {
                    let mut parts = corner.split(|&c| c == b'/');
                    let vt = parts.next().unwrap_or(b"");
                    let mut c = positions[resolve(vt, positions.len(), "vertex").map_err(at)? as usize];
                    if let Some(t) = parts.next().filter(|t| !t.is_empty()) {
                        c.uv = uvs[resolve(t, uvs.len(), "texture").map_err(at)? as usize];
                    }
                    if let Some(n) = parts.next().filter(|t| !t.is_empty()) {
                        c.normal = normals[resolve(n, normals.len(), "normal").map_err(at)? as usize];
                    }
                    poly.push(c);
                }
                add_polygon(b, &poly, material).map_err(at)?;
            }
            b"usemtl" => {
                let name = String::from_utf8_lossy(line[6..].trim_ascii()).into_owned();
                material = match by_name.get(&name) {
                    Some(&id) => id,
                    None => {
                        b.report.warnings.push(format!("line {ln}: material `{name}` is not in any material library"));
                        let id = b.push_material(MaterialRef { name: name.clone(), ..Default::default() });
                        by_name.insert(name, id);
                        id
                    }
                };
            }
            b"mtllib" => {
                let rest = String::from_utf8_lossy(line[6..].trim_ascii()).into_owned();
                // File names with spaces are common; try the whole rest first.
                if Path::new(path).parent().unwrap_or(Path::new(".")).join(&rest).exists() {
                    load_mtllib(path, &rest, b, &mut by_name);
                } else {
                    for n in rest.split_whitespace() {
                        load_mtllib(path, n, b, &mut by_name);
                    }
                }
            }
            b"o" | b"g" | b"s" | b"vp" => {}
            other => *skipped.entry(String::from_utf8_lossy(other).into_owned()).or_default() += 1,
        }
    }
    let mut skipped: Vec<_> = skipped.into_iter().collect();
    skipped.sort();
    for (k, n) in skipped {
        b.report.skipped.push(format!("`{k}` statements ({n})"));
    }
    Ok(())
}

/// Write a store as OBJ: `v` (with colours when per vertex), `vt`, `vn`
/// tables in store order, `f` corners with their per-corner indices, and
/// `usemtl` runs when triangles carry materials (named after the store's
/// material list; no `.mtl` is written). Floats use the shortest round-trip
/// form, so re-importing is exact.
pub fn export_obj(store: &MeshStore, path: &Path) -> Result<(), StoreError> {
    let io = |e: std::io::Error| StoreError::io(path, e);
    let mut w = BufWriter::with_capacity(1 << 20, File::create(path).map_err(io)?);
    writeln!(w, "# written by jnd").map_err(io)?;
    let colors = store.attribute(AttributeKind::Color).filter(|a| !a.meta.per_corner).and_then(|a| a.colors());
    for (v, p) in store.positions().iter().enumerate() {
        write!(w, "v {} {} {}", p[0], p[1], p[2]).map_err(io)?;
        if let Some(c) = colors {
            let c = c[v];
            let f = |x: u8| x as f32 / 255.0;
            write!(w, " {} {} {}", f(c[0]), f(c[1]), f(c[2])).map_err(io)?;
            if c[3] != 255 {
                write!(w, " {}", f(c[3])).map_err(io)?;
            }
        }
        writeln!(w).map_err(io)?;
    }
    let uv = store.attribute(AttributeKind::Uv);
    if let Some(t) = uv.and_then(|a| a.uvs()) {
        for x in t {
            writeln!(w, "vt {} {}", x[0], x[1]).map_err(io)?;
        }
    }
    let nrm = store.attribute(AttributeKind::Normal);
    if let Some(n) = nrm.and_then(|a| a.normals()) {
        for x in n {
            writeln!(w, "vn {} {} {}", x[0], x[1], x[2]).map_err(io)?;
        }
    }
    let mats = store.triangle_materials();
    let mut current = u32::MAX;
    for (t, tri) in store.triangles().iter().enumerate() {
        if let Some(m) = mats {
            if m[t] != current {
                current = m[t];
                writeln!(w, "usemtl {}", store.meta.materials[current as usize].name).map_err(io)?;
            }
        }
        w.write_all(b"f").map_err(io)?;
        for k in 0..3 {
            let v = tri[k];
            write!(w, " {}", v + 1).map_err(io)?;
            match (uv.map(|a| a.index(t, k, v)), nrm.map(|a| a.index(t, k, v))) {
                (None, None) => {}
                (Some(u), None) => write!(w, "/{}", u + 1).map_err(io)?,
                (None, Some(n)) => write!(w, "//{}", n + 1).map_err(io)?,
                (Some(u), Some(n)) => write!(w, "/{}/{}", u + 1, n + 1).map_err(io)?,
            }
        }
        writeln!(w).map_err(io)?;
    }
    w.into_inner().map_err(|e| io(e.into_error()))?.sync_all().map_err(io)
}
