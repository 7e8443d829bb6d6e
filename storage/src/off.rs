//! OFF reader and writer (Geomview Object File Format).
//!
//! Accepts the ASCII variants `[ST][C][N]OFF`: optional per-vertex texture
//! coordinates, colours (RGBA as four 0–1 floats or 0–255 integers) and
//! normals, in the order Geomview defines (x y z [nx ny nz] [r g b a] [s t]).
//! Faces are `n i0 … i(n-1)` followed by an optional face colour, which is
//! ignored; polygons are fan-triangulated. `#` starts a comment. The counts
//! line may share the line of the keyword. Binary OFF and `4OFF`/`nOFF`
//! (higher dimensions) are rejected with a clear error.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use crate::builder::{Corner, MeshBuilder};
use crate::byte_stream::{parse_f32, parse_i64, ByteStream};
use crate::error::{ImportError, ImportErrorKind, Location, StoreError};
use crate::ply::add_polygon;
use crate::store::{AttributeKind, MeshStore};

/// Fewest bytes a vertex line (`0 0 0\n`) or face line (`3 0 0 0\n`…) takes.
const MIN_VERTEX_BYTES: u64 = 6;
const MIN_FACE_BYTES: u64 = 2;

fn tokens(line: &[u8]) -> impl Iterator<Item = &[u8]> {
    let line = match line.iter().position(|&b| b == b'#') {
        Some(i) => &line[..i],
        None => line,
    };
    line.split(|b| b.is_ascii_whitespace()).filter(|t| !t.is_empty())
}

pub fn import_off(path: &Path, b: &mut MeshBuilder) -> Result<(), ImportError> {
    let file = File::open(path).map_err(|e| ImportError::new(path, Location::File, ImportErrorKind::Io(e.to_string())))?;
    let file_bytes = file.metadata().map(|m| m.len()).unwrap_or(0);
    let mut s = ByteStream::new(file);
    let err = |s: &ByteStream<File>, k| ImportError::new(path, Location::Line(s.line()), k);
    let at = |ln: u64, k| ImportError::new(path, Location::Line(ln), k);
    b.report.format = "off".into();

    // Keyword line, maybe with the counts after it.
    let mut pending: Vec<Vec<u8>> = Vec::new();
    let (has_st, has_c, has_n);
    loop {
        let Some((ln, line)) = s.next_numbered_line().map_err(|k| ImportError::new(path, Location::File, k))? else {
            return Err(err(&s, ImportErrorKind::Truncated("no OFF header".into())));
        };
        let mut t = tokens(line);
        let Some(kw) = t.next() else { continue };
        let kw = std::str::from_utf8(kw).map_err(|_| at(ln, ImportErrorKind::NotUtf8))?;
        let Some(prefix) = kw.strip_suffix("OFF") else {
            return Err(at(ln, ImportErrorKind::Syntax(format!("not an OFF file: first keyword is `{kw}`"))));
        };
        let mut rest = prefix;
        has_st = rest.starts_with("ST");
        if has_st {
            rest = &rest[2..];
        }
        has_c = rest.starts_with('C');
        if has_c {
            rest = &rest[1..];
        }
        has_n = rest.starts_with('N');
        if has_n {
            rest = &rest[1..];
        }
        if !rest.is_empty() {
            return Err(at(ln, ImportErrorKind::Unsupported(format!("`{kw}` (only [ST][C][N]OFF in three dimensions)"))));
        }
        pending.extend(t.map(|x| x.to_vec()));
        if pending.first().map(|x| x.as_slice()) == Some(b"BINARY") {
            return Err(at(ln, ImportErrorKind::Unsupported("binary OFF".into())));
        }
        break;
    }
    while pending.len() < 2 {
        let Some(line) = s.next_line().map_err(|k| ImportError::new(path, Location::File, k))? else {
            return Err(err(&s, ImportErrorKind::Truncated("no vertex and face counts".into())));
        };
        pending.extend(tokens(line).map(|x| x.to_vec()));
    }
    let count = |t: &[u8], what: &str| {
        parse_i64(t).filter(|&n| n >= 0).map(|n| n as u64).ok_or_else(|| ImportErrorKind::Syntax(format!("bad {what} count `{}`", String::from_utf8_lossy(t))))
    };
    let nv = count(&pending[0], "vertex").map_err(|k| err(&s, k))?;
    let nf = count(&pending[1], "face").map_err(|k| err(&s, k))?;
    let left = file_bytes.saturating_sub(s.offset());
    if nv.saturating_mul(MIN_VERTEX_BYTES) > left {
        return Err(ImportError::new(path, Location::File, ImportErrorKind::CountExceedsFile { what: "vertices".into(), claimed: nv, file_bytes }));
    }
    if nv.saturating_mul(MIN_VERTEX_BYTES).saturating_add(nf.saturating_mul(MIN_FACE_BYTES)) > left {
        return Err(ImportError::new(path, Location::File, ImportErrorKind::CountExceedsFile { what: "faces".into(), claimed: nf, file_bytes }));
    }
    b.budget.charge(nv * 16).map_err(|k| err(&s, k))?;
    let mut remap: Vec<Corner> = Vec::with_capacity(nv as usize);
    let mut vals: Vec<f32> = Vec::with_capacity(16);
    let mut i = 0u64;
    while i < nv {
        let Some((ln, line)) = s.next_numbered_line().map_err(|k| ImportError::new(path, Location::File, k))? else {
            return Err(err(&s, ImportErrorKind::Truncated(format!("{i} of {nv} vertices read"))));
        };
        vals.clear();
        for t in tokens(line) {
            vals.push(parse_f32(t).ok_or_else(|| at(ln, ImportErrorKind::Syntax(format!("`{}` is not a number", String::from_utf8_lossy(t)))))?);
        }
        if vals.is_empty() {
            continue;
        }
        let need = 3 + if has_n { 3 } else { 0 } + if has_c { 3 } else { 0 } + if has_st { 2 } else { 0 };
        if vals.len() < need {
            return Err(at(ln, ImportErrorKind::Syntax(format!("vertex {i} has {} values, expected {need}", vals.len()))));
        }
        let p = [vals[0], vals[1], vals[2]];
        if !p.iter().all(|c| c.is_finite()) {
            return Err(at(ln, ImportErrorKind::NonFinite { vertex: i }));
        }
        let vid = b.add_position(p).map_err(|k| at(ln, k))?;
        let mut c = Corner::new(vid);
        let mut col = 3;
        if has_n {
            c.normal = b.add_normal([vals[3], vals[4], vals[5]]).map_err(|k| at(ln, k))?;
            col = 6;
        }
        if has_c {
            // RGB or RGBA; four extra values before st only when alpha is present.
            let extra = vals.len() - need;
            let n = if extra >= 1 { 4 } else { 3 };
            let rgba: Vec<f32> = vals[col..col + n].to_vec();
            let ints = rgba.iter().any(|&v| v > 1.0);
            let to8 = |v: f32| if ints { v.round().clamp(0.0, 255.0) as u8 } else { (v * 255.0).round().clamp(0.0, 255.0) as u8 };
            let a = if n == 4 { to8(rgba[3]) } else { 255 };
            c.color = b.add_color([to8(rgba[0]), to8(rgba[1]), to8(rgba[2]), a]).map_err(|k| at(ln, k))?;
            col += n;
        }
        if has_st {
            c.uv = b.add_uv([vals[col], vals[col + 1]]).map_err(|k| at(ln, k))?;
        }
        b.bind_vertex(c).map_err(|k| at(ln, k))?;
        remap.push(c);
        i += 1;
    }
    let mut poly = Vec::new();
    let mut f = 0u64;
    while f < nf {
        let Some((ln, line)) = s.next_numbered_line().map_err(|k| ImportError::new(path, Location::File, k))? else {
            return Err(err(&s, ImportErrorKind::Truncated(format!("{f} of {nf} faces read"))));
        };
        let mut t = tokens(line);
        let Some(n) = t.next() else { continue };
        b.report.input_faces += 1;
        let n = parse_i64(n).filter(|&n| n >= 0).ok_or_else(|| at(ln, ImportErrorKind::Syntax(format!("bad face size `{}`", String::from_utf8_lossy(n)))))?;
        poly.clear();
        for _ in 0..n {
            let tok = t.next().ok_or_else(|| at(ln, ImportErrorKind::Syntax(format!("face {f} has fewer than {n} indices"))))?;
            let idx = parse_i64(tok).ok_or_else(|| at(ln, ImportErrorKind::Syntax(format!("`{}` is not an index", String::from_utf8_lossy(tok)))))?;
            if idx < 0 || idx as u64 >= remap.len() as u64 {
                return Err(at(ln, ImportErrorKind::IndexOutOfRange { index: idx, vertices: remap.len() as u64 }));
            }
            poly.push(remap[idx as usize]);
        }
        add_polygon(b, &poly, 0).map_err(|k| at(ln, k))?;
        f += 1;
    }
    Ok(())
}

/// Write a store as ASCII OFF (positions and triangles; `NOFF` with
/// per-vertex normals). Floats use Rust's shortest round-trip form, so
/// re-importing gives bit-identical positions.
pub fn export_off(store: &MeshStore, path: &Path) -> Result<(), StoreError> {
    let io = |e: std::io::Error| StoreError::io(path, e);
    let mut w = BufWriter::with_capacity(1 << 20, File::create(path).map_err(io)?);
    let normals = store.attribute(AttributeKind::Normal).filter(|a| !a.meta.per_corner).and_then(|a| a.normals());
    writeln!(w, "{}OFF", if normals.is_some() { "N" } else { "" }).map_err(io)?;
    writeln!(w, "{} {} 0", store.meta.vertices, store.meta.triangles).map_err(io)?;
    for (v, p) in store.positions().iter().enumerate() {
        write!(w, "{} {} {}", p[0], p[1], p[2]).map_err(io)?;
        if let Some(n) = normals {
            write!(w, " {} {} {}", n[v][0], n[v][1], n[v][2]).map_err(io)?;
        }
        writeln!(w).map_err(io)?;
    }
    for t in store.triangles() {
        writeln!(w, "3 {} {} {}", t[0], t[1], t[2]).map_err(io)?;
    }
    w.into_inner().map_err(|e| io(e.into_error()))?.sync_all().map_err(io)
}
