//! GLB (binary glTF 2.0) writer: one mesh, one primitive, under one node.
//!
//! Writes POSITION (with the min/max glTF requires), NORMAL, TEXCOORD_0
//! (v flipped to glTF's downward axis) and COLOR_0 when given, and u32
//! indices; the file opens in Blender and three.js. glTF's triangles are
//! counter-clockwise like the store's. Layout: 12-byte header, JSON chunk
//! (space-padded to 4 bytes), BIN chunk (zero-padded).

use std::fs::File;
use std::io::Write;
use std::path::Path;

use crate::error::StoreError;
use crate::ply::MeshArrays;

pub fn write_glb(path: &Path, m: &MeshArrays<'_>) -> Result<(), StoreError> {
    let (positions, triangles) = (m.positions, m.triangles);
    let n = positions.len();
    let mut bin: Vec<u8> = Vec::with_capacity(n * 40 + triangles.len() * 12);
    let bbox = crate::store::bbox_of(positions.iter().copied());
    let f = |v: f32| if v.is_finite() { format!("{v}") } else { "0".into() };
    let mut attributes = String::new();
    let mut accessors = String::new();
    let mut views = String::new();
    let mut next = 0;
    // One buffer view and accessor per vertex attribute.
    let mut add = |bin: &mut Vec<u8>, name: &str, bytes: &[u8], accessor: String| {
        if next > 0 {
            attributes.push(',');
            accessors.push(',');
            views.push(',');
        }
        attributes += &format!("\"{name}\":{next}");
        accessors += &format!(r#"{{"bufferView":{next},{accessor}}}"#);
        views += &format!(r#"{{"buffer":0,"byteOffset":{},"byteLength":{},"target":34962}}"#, bin.len(), bytes.len());
        bin.extend_from_slice(bytes);
        next += 1;
    };
    add(&mut bin, "POSITION", bytemuck::cast_slice(positions), format!(
        r#""componentType":5126,"count":{n},"type":"VEC3","min":[{},{},{}],"max":[{},{},{}]"#,
        f(bbox[0][0]), f(bbox[0][1]), f(bbox[0][2]), f(bbox[1][0]), f(bbox[1][1]), f(bbox[1][2])
    ));
    if let Some(nr) = m.normals {
        add(&mut bin, "NORMAL", bytemuck::cast_slice(nr), format!(r#""componentType":5126,"count":{n},"type":"VEC3""#));
    }
    if let Some(uv) = m.uvs {
        // glTF's v runs down the image; the store's (OBJ, PLY) up.
        let flipped: Vec<[f32; 2]> = uv.iter().map(|t| [t[0], 1.0 - t[1]]).collect();
        add(&mut bin, "TEXCOORD_0", bytemuck::cast_slice(&flipped), format!(r#""componentType":5126,"count":{n},"type":"VEC2""#));
    }
    if let Some(c) = m.colors {
        add(&mut bin, "COLOR_0", bytemuck::cast_slice(c), format!(r#""componentType":5121,"normalized":true,"count":{n},"type":"VEC4""#));
    }
    let indices_offset = bin.len();
    bin.extend_from_slice(bytemuck::cast_slice(triangles));
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    accessors += &format!(r#",{{"bufferView":{next},"componentType":5125,"count":{},"type":"SCALAR"}}"#, triangles.len() * 3);
    views += &format!(r#",{{"buffer":0,"byteOffset":{indices_offset},"byteLength":{},"target":34963}}"#, triangles.len() * 12);
    let json = format!(
        r#"{{"asset":{{"version":"2.0","generator":"jnd"}},"scene":0,"scenes":[{{"nodes":[0]}}],"nodes":[{{"mesh":0}}],"meshes":[{{"primitives":[{{"attributes":{{{attributes}}},"indices":{next},"mode":4}}]}}],"accessors":[{accessors}],"bufferViews":[{views}],"buffers":[{{"byteLength":{}}}]}}"#,
        bin.len()
    );
    let mut j = json.into_bytes();
    while j.len() % 4 != 0 {
        j.push(b' ');
    }
    let total = 12 + 8 + j.len() + 8 + bin.len();
    let io = |e: std::io::Error| StoreError::io(path, e);
    if total > u32::MAX as usize {
        return Err(StoreError::invalid(path, format!("{total} bytes is too large for GLB (4 GiB at most)")));
    }
    let mut out = std::io::BufWriter::new(File::create(path).map_err(io)?);
    out.write_all(b"glTF").map_err(io)?;
    out.write_all(&2u32.to_le_bytes()).map_err(io)?;
    out.write_all(&(total as u32).to_le_bytes()).map_err(io)?;
    out.write_all(&(j.len() as u32).to_le_bytes()).map_err(io)?;
    out.write_all(&0x4E4F_534Au32.to_le_bytes()).map_err(io)?;
    out.write_all(&j).map_err(io)?;
    out.write_all(&(bin.len() as u32).to_le_bytes()).map_err(io)?;
    out.write_all(&0x004E_4942u32.to_le_bytes()).map_err(io)?;
    out.write_all(&bin).map_err(io)?;
    out.into_inner().map_err(|e| io(e.into_error()))?.sync_all().map_err(io)
}

/// A store as GLB: positions, per-vertex normals if the store has them
/// (per-corner normals are left out), triangles.
pub fn export_glb(store: &crate::store::MeshStore, path: &Path) -> Result<(), StoreError> {
    let normals = store.attribute(crate::store::AttributeKind::Normal).filter(|a| !a.meta.per_corner).and_then(|a| a.normals());
    write_glb(path, &MeshArrays { positions: store.positions(), normals, uvs: None, colors: None, triangles: store.triangles() })
}
