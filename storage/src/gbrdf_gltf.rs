//! `material.gltf` of a g-BRDF bundle: a unit quad (the sample, uv 0…1,
//! normal +z, tangent +x) with a glTF metallic-roughness material that
//! approximates the bundle for tools that know no g-BRDF (Blender,
//! three.js): base colour `diffuse_fresnel.png` (its alpha, r0, is ignored
//! under `OPAQUE`), `gltf_normal.png` (tangent-space normals of the depth
//! map), `gltf_orm.png` (G roughness, B metallic 0, blended per texel by
//! the material weights), `KHR_materials_anisotropy` with
//! `gltf_anisotropy.png` (RG direction, B strength) and
//! `KHR_materials_specular` (specular colour r0/0.04, the bundle's median
//! r0 over the dielectric 0.04 glTF assumes). The geometry is embedded as a
//! base64 buffer.

use base64::Engine;
use serde_json::json;

use crate::error::StoreError;
use crate::gbrdf_bundle::GBrdf;

/// A basis material's glTF lobe: roughness, anisotropy strength and the
/// wide axis's angle from the tangent (radians).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MaterialLobe {
    pub roughness: f32,
    pub anisotropy: f32,
    pub direction: f32,
}

fn png(w: u32, h: u32, rgba: Vec<u8>) -> Result<Vec<u8>, StoreError> {
    let img = image::RgbaImage::from_raw(w, h, rgba).ok_or_else(|| StoreError::invalid("material.gltf", "texture size"))?;
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).map_err(|e| StoreError::invalid("material.gltf", e.to_string()))?;
    Ok(out.into_inner())
}

fn unit8(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// The files (name, bytes) of `material.gltf` and its textures, for
/// `normals` (unit, per texel, z up) and one lobe per material.
pub fn gltf_files(g: &GBrdf, normals: &[[f64; 3]], lobes: &[MaterialLobe]) -> Result<Vec<(String, Vec<u8>)>, StoreError> {
    let (w, h, n, m) = (g.width, g.height, g.texels(), g.materials());
    if normals.len() != n || lobes.len() != m {
        return Err(StoreError::invalid("material.gltf", "normals or lobes do not match the bundle"));
    }
    let normal: Vec<u8> = normals.iter().flat_map(|v| [unit8((v[0] as f32 + 1.0) / 2.0), unit8((v[1] as f32 + 1.0) / 2.0), unit8((v[2] as f32 + 1.0) / 2.0), 255]).collect();
    let (mut orm, mut aniso) = (Vec::with_capacity(4 * n), Vec::with_capacity(4 * n));
    for k in 0..n {
        let wts = &g.weights[k * m..(k + 1) * m];
        let rough: f32 = (0..m).map(|j| wts[j] * lobes[j].roughness).sum();
        let strength: f32 = (0..m).map(|j| wts[j] * lobes[j].anisotropy).sum();
        let j = (0..m).max_by(|&a, &b| wts[a].total_cmp(&wts[b])).unwrap_or(0);
        let dir = g.orientation[k] + lobes[j].direction;
        orm.extend([255, unit8(rough), 0, 255]);
        aniso.extend([unit8((dir.cos() + 1.0) / 2.0), unit8((dir.sin() + 1.0) / 2.0), unit8(strength), 255]);
    }
    let mut r0: Vec<f32> = g.fresnel.clone();
    r0.sort_by(f32::total_cmp);
    let specular = (r0[r0.len() / 2] / 0.04).clamp(0.0, 25.0);
    // The quad: positions, normals, tangents, uvs (f32), then u16 indices.
    let pos = [[0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]];
    let uv = [[0f32, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]];
    let mut buf: Vec<u8> = Vec::new();
    for p in pos {
        p.iter().for_each(|v| buf.extend(v.to_le_bytes()));
    }
    for _ in 0..4 {
        [0f32, 0.0, 1.0].iter().for_each(|v| buf.extend(v.to_le_bytes()));
    }
    for _ in 0..4 {
        [1f32, 0.0, 0.0, 1.0].iter().for_each(|v| buf.extend(v.to_le_bytes()));
    }
    for t in uv {
        t.iter().for_each(|v| buf.extend(v.to_le_bytes()));
    }
    for i in [0u16, 1, 2, 0, 2, 3] {
        buf.extend(i.to_le_bytes());
    }
    let uri = format!("data:application/octet-stream;base64,{}", base64::engine::general_purpose::STANDARD.encode(&buf));
    let doc = json!({
        "asset": {"version": "2.0", "generator": "jnd g-BRDF bundle"},
        "extensionsUsed": ["KHR_materials_anisotropy", "KHR_materials_specular"],
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": "g-BRDF sample"}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "NORMAL": 1, "TANGENT": 2, "TEXCOORD_0": 3}, "indices": 4, "material": 0}]}],
        "buffers": [{"byteLength": buf.len(), "uri": uri}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 48, "target": 34962},
            {"buffer": 0, "byteOffset": 48, "byteLength": 48, "target": 34962},
            {"buffer": 0, "byteOffset": 96, "byteLength": 64, "target": 34962},
            {"buffer": 0, "byteOffset": 160, "byteLength": 32, "target": 34962},
            {"buffer": 0, "byteOffset": 192, "byteLength": 12, "target": 34963}
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3", "min": [0, 0, 0], "max": [1, 1, 0]},
            {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC3"},
            {"bufferView": 2, "componentType": 5126, "count": 4, "type": "VEC4"},
            {"bufferView": 3, "componentType": 5126, "count": 4, "type": "VEC2"},
            {"bufferView": 4, "componentType": 5123, "count": 6, "type": "SCALAR"}
        ],
        "images": [{"uri": "diffuse_fresnel.png"}, {"uri": "gltf_normal.png"}, {"uri": "gltf_orm.png"}, {"uri": "gltf_anisotropy.png"}],
        "samplers": [{"magFilter": 9729, "minFilter": 9987, "wrapS": 10497, "wrapT": 10497}],
        "textures": [{"source": 0, "sampler": 0}, {"source": 1, "sampler": 0}, {"source": 2, "sampler": 0}, {"source": 3, "sampler": 0}],
        "materials": [{
            "name": g.names.join(" + "),
            "pbrMetallicRoughness": {"baseColorTexture": {"index": 0}, "metallicFactor": 1.0, "roughnessFactor": 1.0, "metallicRoughnessTexture": {"index": 2}},
            "normalTexture": {"index": 1},
            "alphaMode": "OPAQUE",
            "extensions": {
                "KHR_materials_anisotropy": {"anisotropyStrength": 1.0, "anisotropyTexture": {"index": 3}},
                "KHR_materials_specular": {"specularFactor": 1.0, "specularColorFactor": [specular, specular, specular]}
            }
        }]
    });
    let gltf = serde_json::to_vec_pretty(&doc).map_err(|e| StoreError::invalid("material.gltf", e.to_string()))?;
    Ok(vec![
        ("material.gltf".into(), gltf),
        ("gltf_normal.png".into(), png(w, h, normal)?),
        ("gltf_orm.png".into(), png(w, h, orm)?),
        ("gltf_anisotropy.png".into(), png(w, h, aniso)?),
    ])
}
