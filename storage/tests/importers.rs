//! Every importer on every variant it claims, round trips, welding and seams.

use std::path::{Path, PathBuf};

use jnd_storage::{export_mesh, import_mesh, AttributeKind, MeshStore, StoreMeta};

const BUDGET: u64 = 1 << 30;

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn import(p: &Path, dir: &Path) -> (StoreMeta, MeshStore) {
    let dest = dir.join(format!("{}.store", p.file_name().unwrap().to_str().unwrap()));
    let meta = import_mesh(p, &dest, BUDGET).unwrap_or_else(|e| panic!("{e}"));
    (meta, MeshStore::open(&dest).unwrap())
}

/// A unit square as two triangles plus a separate triangle, with normals,
/// uv and colours per vertex.
const SQUARE: [[f32; 3]; 5] = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0], [0.5, 0.5, 2.0]];

#[derive(Clone, Copy)]
enum Enc {
    Ascii,
    Le,
    Be,
}

/// A PLY of SQUARE: a quad face and a triangle, with a `camera` element in
/// front, properties in a shuffled order and assorted scalar types.
fn ply_bytes(enc: Enc) -> Vec<u8> {
    let fmt = match enc {
        Enc::Ascii => "ascii",
        Enc::Le => "binary_little_endian",
        Enc::Be => "binary_big_endian",
    };
    let mut h = format!("ply\nformat {fmt} 1.0\ncomment test\nobj_info scanner x\n");
    h += "element camera 1\nproperty float view_px\nproperty list uchar int junk\n";
    h += "element vertex 5\nproperty uchar red\nproperty double z\nproperty float x\nproperty float nx\nproperty float ny\nproperty float nz\nproperty float y\nproperty uchar green\nproperty uchar blue\nproperty float s\nproperty float t\n";
    h += "element face 2\nproperty uchar flags\nproperty list uchar ushort vertex_indices\nend_header\n";
    let mut out = h.into_bytes();
    let be = matches!(enc, Enc::Be);
    let f32b = |v: f32, o: &mut Vec<u8>| o.extend_from_slice(&if be { v.to_be_bytes() } else { v.to_le_bytes() });
    let f64b = |v: f64, o: &mut Vec<u8>| o.extend_from_slice(&if be { v.to_be_bytes() } else { v.to_le_bytes() });
    let i32b = |v: i32, o: &mut Vec<u8>| o.extend_from_slice(&if be { v.to_be_bytes() } else { v.to_le_bytes() });
    let u16b = |v: u16, o: &mut Vec<u8>| o.extend_from_slice(&if be { v.to_be_bytes() } else { v.to_le_bytes() });
    match enc {
        Enc::Ascii => {
            out.extend_from_slice(b"0.5 2 7 9\n");
            for (i, p) in SQUARE.iter().enumerate() {
                out.extend_from_slice(
                    format!("{} {} {} 0 0 1 {} {} {} {} {}\n", 10 * i, p[2], p[0], p[1], 20 * i, 30 * i, p[0], p[1]).as_bytes(),
                );
            }
            out.extend_from_slice(b"0 4 0 1 2 3\n1 3 0 1 4\n");
        }
        _ => {
            f32b(0.5, &mut out);
            out.push(2);
            i32b(7, &mut out);
            i32b(9, &mut out);
            for (i, p) in SQUARE.iter().enumerate() {
                out.push(10 * i as u8);
                f64b(p[2] as f64, &mut out);
                f32b(p[0], &mut out);
                for n in [0.0, 0.0, 1.0] {
                    f32b(n, &mut out);
                }
                f32b(p[1], &mut out);
                out.push(20 * i as u8);
                out.push(30 * i as u8);
                f32b(p[0], &mut out);
                f32b(p[1], &mut out);
            }
            out.push(0);
            out.push(4);
            for i in [0u16, 1, 2, 3] {
                u16b(i, &mut out);
            }
            out.push(1);
            out.push(3);
            for i in [0u16, 1, 4] {
                u16b(i, &mut out);
            }
        }
    }
    out
}

fn check_square(meta: &StoreMeta, s: &MeshStore) {
    assert_eq!(meta.vertices, 5);
    assert_eq!(meta.triangles, 3);
    assert_eq!(s.positions(), &SQUARE);
    assert_eq!(s.triangles(), &[[0, 1, 2], [0, 2, 3], [0, 1, 4]]);
    assert_eq!(meta.report.triangulated_polygons, 1);
    let n = s.attribute(AttributeKind::Normal).unwrap();
    assert!(!n.meta.per_corner);
    assert_eq!(n.normals().unwrap()[3], [0.0, 0.0, 1.0]);
    let uv = s.attribute(AttributeKind::Uv).unwrap();
    assert_eq!(uv.uvs().unwrap()[2], [1.0, 1.0]);
    let c = s.attribute(AttributeKind::Color).unwrap();
    assert_eq!(c.colors().unwrap()[4], [40, 80, 120, 255]);
    assert!(meta.report.skipped.iter().any(|x| x.contains("camera")));
}

#[test]
fn ply_ascii_and_both_binary_byte_orders() {
    let dir = tempfile::tempdir().unwrap();
    for (enc, name) in [(Enc::Ascii, "a.ply"), (Enc::Le, "le.ply"), (Enc::Be, "be.ply")] {
        let p = write(dir.path(), name, &ply_bytes(enc));
        let (meta, s) = import(&p, dir.path());
        check_square(&meta, &s);
    }
}

#[test]
fn ply_float_colours_and_int_indices() {
    let dir = tempfile::tempdir().unwrap();
    let text = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nproperty float red\nproperty float green\nproperty float blue\nproperty float alpha\nelement face 1\nproperty list int int vertex_index\nend_header\n0 0 0 1 0.5 0 1\n1 0 0 1 0.5 0 1\n0 1 0 1 0.5 0 0.5\n3 0 1 2\n";
    let p = write(dir.path(), "c.ply", text.as_bytes());
    let (_, s) = import(&p, dir.path());
    let c = s.attribute(AttributeKind::Color).unwrap().colors().unwrap().to_vec();
    assert_eq!(c, vec![[255, 128, 0, 255], [255, 128, 0, 255], [255, 128, 0, 128]]);
}

#[test]
fn off_variants() {
    let dir = tempfile::tempdir().unwrap();
    // Counts on the keyword line, comments, a quad, a face colour to ignore.
    let p = write(dir.path(), "a.off", b"OFF 5 2 0\n# comment\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n0.5 0.5 2 # apex\n4 0 1 2 3 255 0 0\n3 0 1 4\n");
    let (m, s) = import(&p, dir.path());
    assert_eq!((m.vertices, m.triangles), (5, 3));
    assert_eq!(s.positions(), &SQUARE);
    let p = write(dir.path(), "n.off", b"NOFF\n3 1 0\n0 0 0 0 0 1\n1 0 0 0 0 1\n0 1 0 0 0 1\n3 0 1 2\n");
    let (_, s) = import(&p, dir.path());
    assert_eq!(s.attribute(AttributeKind::Normal).unwrap().normals().unwrap()[1], [0.0, 0.0, 1.0]);
    let p = write(dir.path(), "c.off", b"COFF\n3 1 0\n0 0 0 255 0 0 255\n1 0 0 0 255 0 255\n0 1 0 0 0 255 255\n3 0 1 2\n");
    let (_, s) = import(&p, dir.path());
    assert_eq!(s.attribute(AttributeKind::Color).unwrap().colors().unwrap()[2], [0, 0, 255, 255]);
    let p = write(dir.path(), "st.off", b"STOFF\n3 1 0\n0 0 0 0 0\n1 0 0 1 0\n0 1 0 0 1\n3 0 1 2\n");
    let (_, s) = import(&p, dir.path());
    assert_eq!(s.attribute(AttributeKind::Uv).unwrap().uvs().unwrap()[2], [0.0, 1.0]);
}

#[test]
fn obj_corner_forms_negative_indices_materials() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "m.mtl", b"newmtl red\nKd 1 0 0\nmap_Kd red.png\nnewmtl blue\nKd 0 0 1\n");
    let obj = "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0.5 0.5 2\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\n\
               usemtl red\nf 1/1/1 2/2/1 3/3/1 4/4/1\nusemtl blue\nf -5/-3/-1 -4/-2/-1 -1/-1/-1\n";
    let p = write(dir.path(), "a.obj", obj.as_bytes());
    let (m, s) = import(&p, dir.path());
    assert_eq!((m.vertices, m.triangles), (5, 3));
    assert_eq!(s.positions(), &SQUARE);
    assert_eq!(m.materials.len(), 2);
    assert_eq!(m.materials[0].diffuse_texture.as_deref(), Some("red.png"));
    assert_eq!(s.triangle_materials().unwrap(), &[0, 0, 1]);
    // Vertex 0 has uv (0,0); the apex triangle gives vertex 0 uv (1,0): a seam.
    let uv = s.attribute(AttributeKind::Uv).unwrap();
    assert!(uv.meta.per_corner);
    assert_eq!(uv.corners().unwrap()[2], [1, 2, 3]);
    // Missing material library and `v//vn` corners.
    let p = write(dir.path(), "b.obj", b"mtllib nowhere.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\nl 1 2\n");
    let (m, s) = import(&p, dir.path());
    assert!(m.report.warnings.iter().any(|w| w.contains("nowhere.mtl")));
    assert!(m.report.skipped.iter().any(|w| w.contains("`l`")));
    assert_eq!(s.attribute(AttributeKind::Normal).unwrap().normals().unwrap()[2], [0.0, 0.0, 1.0]);
}

/// A glTF with one triangle mesh used by two nodes: one translated, one
/// mirrored (negative scale, so its winding must flip), as .gltf with a
/// data URI and as .glb.
fn gltf_json(uri: Option<&str>, byte_len: usize) -> String {
    let buffer = match uri {
        Some(u) => format!(r#"{{"byteLength":{byte_len},"uri":"{u}"}}"#),
        None => format!(r#"{{"byteLength":{byte_len}}}"#),
    };
    format!(
        r#"{{"asset":{{"version":"2.0"}},"scene":0,"scenes":[{{"nodes":[0,1]}}],
"nodes":[{{"mesh":0,"translation":[10,0,0]}},{{"mesh":0,"scale":[-1,1,1]}}],
"meshes":[{{"primitives":[{{"attributes":{{"POSITION":0,"NORMAL":1}},"indices":2,"material":0}}]}}],
"materials":[{{"name":"steel","pbrMetallicRoughness":{{"baseColorFactor":[0.5,0.5,0.5,1],"metallicFactor":1,"roughnessFactor":0.3}}}}],
"accessors":[{{"bufferView":0,"componentType":5126,"count":3,"type":"VEC3","min":[0,0,0],"max":[1,1,0]}},
{{"bufferView":0,"byteOffset":36,"componentType":5126,"count":3,"type":"VEC3"}},
{{"bufferView":1,"componentType":5123,"count":3,"type":"SCALAR"}}],
"bufferViews":[{{"buffer":0,"byteOffset":0,"byteLength":72}},{{"buffer":0,"byteOffset":72,"byteLength":6}}],
"buffers":[{buffer}]}}"#
    )
}

fn gltf_bin() -> Vec<u8> {
    let mut b = Vec::new();
    for v in [0.0f32, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0] {
        b.extend_from_slice(&v.to_le_bytes());
    }
    for _ in 0..3 {
        for v in [0.0f32, 0.0, 1.0] {
            b.extend_from_slice(&v.to_le_bytes());
        }
    }
    for i in [0u16, 1, 2] {
        b.extend_from_slice(&i.to_le_bytes());
    }
    b
}

fn glb(json: &str, bin: &[u8]) -> Vec<u8> {
    let mut j = json.as_bytes().to_vec();
    while j.len() % 4 != 0 {
        j.push(b' ');
    }
    let mut b = bin.to_vec();
    while b.len() % 4 != 0 {
        b.push(0);
    }
    let total = 12 + 8 + j.len() + 8 + b.len();
    let mut out = Vec::new();
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(j.len() as u32).to_le_bytes());
    out.extend_from_slice(&0x4E4F534Au32.to_le_bytes());
    out.extend_from_slice(&j);
    out.extend_from_slice(&(b.len() as u32).to_le_bytes());
    out.extend_from_slice(&0x004E4942u32.to_le_bytes());
    out.extend_from_slice(&b);
    out
}

fn check_gltf(m: &StoreMeta, s: &MeshStore) {
    assert_eq!((m.vertices, m.triangles), (6, 2));
    assert_eq!(s.positions()[0..3], [[10.0, 0.0, 0.0], [11.0, 0.0, 0.0], [10.0, 1.0, 0.0]]);
    assert_eq!(s.positions()[3..6], [[0.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]);
    // Mirrored instance: winding flipped so its normal still points +z.
    let t = s.triangles()[1];
    let p = t.map(|v| s.positions()[v as usize]);
    let cross_z = (p[1][0] - p[0][0]) * (p[2][1] - p[0][1]) - (p[1][1] - p[0][1]) * (p[2][0] - p[0][0]);
    assert!(cross_z > 0.0, "winding of the mirrored instance");
    assert_eq!(m.materials[0].name, "steel");
    assert_eq!(m.materials[0].roughness, Some(0.3));
}

#[test]
fn gltf_data_uri_and_glb_with_node_transforms() {
    use base64::Engine;
    let dir = tempfile::tempdir().unwrap();
    let bin = gltf_bin();
    let uri = format!("data:application/octet-stream;base64,{}", base64::engine::general_purpose::STANDARD.encode(&bin));
    let p = write(dir.path(), "a.gltf", gltf_json(Some(&uri), bin.len()).as_bytes());
    let (m, s) = import(&p, dir.path());
    check_gltf(&m, &s);
    let p = write(dir.path(), "b.glb", &glb(&gltf_json(None, bin.len()), &bin));
    let (m, s) = import(&p, dir.path());
    check_gltf(&m, &s);
    // The copy made for mapping is not left in the store.
    let mut files: Vec<String> = std::fs::read_dir(&s.dir).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
    files.sort();
    assert_eq!(files, ["materials.u32", "meta.json", "normals.f32", "positions.f32", "triangles.u32"]);
    // External buffer file.
    write(dir.path(), "c.bin", &bin);
    let p = write(dir.path(), "c.gltf", gltf_json(Some("c.bin"), bin.len()).as_bytes());
    let (m, s) = import(&p, dir.path());
    check_gltf(&m, &s);
}

#[test]
fn welding_merges_duplicates_and_keeps_seams_per_corner() {
    let dir = tempfile::tempdir().unwrap();
    // Two triangles sharing an edge, written as six separate vertices; the
    // shared edge has different uv on each side (a seam), normals agree.
    let text = "ply\nformat ascii 1.0\nelement vertex 6\nproperty float x\nproperty float y\nproperty float z\nproperty float nx\nproperty float ny\nproperty float nz\nproperty float u\nproperty float v\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n\
0 0 0 0 0 1 0 0\n1 0 0 0 0 1 1 0\n0 1 0 0 0 1 0 1\n1 0 0 0 0 1 0.5 0.5\n1 1 0 0 0 1 1 1\n0 1 0 0 0 1 0.5 0.6\n3 0 1 2\n3 3 4 5\n";
    let p = write(dir.path(), "w.ply", text.as_bytes());
    let (m, s) = import(&p, dir.path());
    assert_eq!(m.vertices, 4);
    assert_eq!(m.report.welded_vertices, 2);
    assert_eq!(s.triangles(), &[[0, 1, 2], [1, 3, 2]]);
    assert!(!s.attribute(AttributeKind::Normal).unwrap().meta.per_corner, "normals agree: per vertex");
    let uv = s.attribute(AttributeKind::Uv).unwrap();
    assert!(uv.meta.per_corner, "uv differ across the seam: per corner");
    let t = uv.uvs().unwrap();
    let c = uv.corners().unwrap();
    assert_eq!(t[c[1][0] as usize], [0.5, 0.5]);
    assert_eq!(t[c[0][1] as usize], [1.0, 0.0]);
}

fn assert_same_store(a: &MeshStore, b: &MeshStore) {
    assert_eq!(a.positions(), b.positions());
    assert_eq!(a.triangles(), b.triangles());
    assert_eq!(a.meta.attributes, b.meta.attributes);
    for x in a.attributes() {
        let y = b.attribute(x.meta.kind).unwrap();
        assert_eq!(x.table_bytes(), y.table_bytes(), "{:?} table", x.meta.kind);
        assert_eq!(x.corners(), y.corners(), "{:?} corners", x.meta.kind);
    }
}

#[test]
fn round_trips_are_exact() {
    let dir = tempfile::tempdir().unwrap();
    // Per-vertex attributes through PLY; odd floats to catch printing loss.
    let mut text = String::from("ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nproperty float nx\nproperty float ny\nproperty float nz\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n");
    for (i, v) in [[0.1f32, 1e-7, 3.4e6], [-0.3333333, 2.5, 1e-30], [7.0, -0.0, 0.7], [1.0, 1.0, 1.0]].iter().enumerate() {
        text += &format!("{} {} {} 0.6 0.8 0 {} 7 9\n", v[0], v[1], v[2], i * 50);
    }
    text += "3 0 1 2\n3 0 2 3\n";
    let p = write(dir.path(), "r.ply", text.as_bytes());
    let (_, a) = import(&p, dir.path());
    for ext in ["ply", "obj", "off", "glb"] {
        let out = dir.path().join(format!("out.{ext}"));
        export_mesh(&a, &out).unwrap();
        let (_, b) = import(&out, dir.path());
        assert_eq!(a.positions(), b.positions(), "{ext}");
        assert_eq!(a.triangles(), b.triangles(), "{ext}");
        if ext == "ply" {
            assert_same_store(&a, &b);
        }
    }
    // Per-corner seams through OBJ.
    let obj = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvt 0.25 0.5\nvn 0 0 1\nvn 0 0.6 0.8\nf 1/1/1 2/2/1 3/3/2\nf 1/5/1 3/3/2 4/4/2\n";
    let p = write(dir.path(), "s.obj", obj.as_bytes());
    let (_, a) = import(&p, dir.path());
    assert!(a.attribute(AttributeKind::Uv).unwrap().meta.per_corner);
    let out = dir.path().join("s2.obj");
    export_mesh(&a, &out).unwrap();
    let (_, b) = import(&out, dir.path());
    assert_same_store(&a, &b);
    // And through PLY the seam comes back as the same geometry and values.
    let out = dir.path().join("s3.ply");
    export_mesh(&a, &out).unwrap();
    let (_, c) = import(&out, dir.path());
    assert_eq!(a.positions(), c.positions());
    assert_eq!(a.triangles(), c.triangles());
    let (ua, uc) = (a.attribute(AttributeKind::Uv).unwrap(), c.attribute(AttributeKind::Uv).unwrap());
    for t in 0..2 {
        for k in 0..3 {
            let v = a.triangles()[t][k];
            assert_eq!(ua.uvs().unwrap()[ua.index(t, k, v) as usize], uc.uvs().unwrap()[uc.index(t, k, v) as usize]);
        }
    }
}

#[test]
fn reordered_store_keeps_the_mesh() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "o.obj", b"v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvt 0.5 0.5\nf 1/1 2/2 3/3\nf 1/5 3/3 4/4\n");
    let (_, a) = import(&p, dir.path());
    let dest = dir.path().join("re.store");
    jnd_storage::reorder::write_reordered(&a, &[3, 1, 0, 2], &[1, 0], "test", &dest).unwrap();
    let b = MeshStore::open(&dest).unwrap();
    assert_eq!(b.meta.order, "test");
    let (ua, ub) = (a.attribute(AttributeKind::Uv).unwrap(), b.attribute(AttributeKind::Uv).unwrap());
    for (tb, &ta) in [1usize, 0].iter().enumerate() {
        for k in 0..3 {
            let pa = a.positions()[a.triangles()[ta][k] as usize];
            let pb = b.positions()[b.triangles()[tb][k] as usize];
            assert_eq!(pa, pb);
            let va = ua.uvs().unwrap()[ua.index(ta, k, a.triangles()[ta][k]) as usize];
            let vb = ub.uvs().unwrap()[ub.index(tb, k, b.triangles()[tb][k]) as usize];
            assert_eq!(va, vb);
        }
    }
    assert!(jnd_storage::reorder::write_reordered(&a, &[0, 0, 1, 2], &[0, 1], "x", &dest).is_err(), "not a permutation");
}

/// The real scans, when `../shared/data/meshes` is present.
#[test]
fn shared_scans_import() {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/meshes");
    if !data.is_dir() {
        eprintln!("SKIPPED shared_scans_import: {} not present", data.display());
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let expect = [
        ("stanford-bunny.off", 37_706, 75_408),
        ("chinese-dragon-10kv.off", 10_000, 19_994),
        ("fandisk.off", 6_475, 12_946),
        ("bunny10k_textured.obj", 5_051, 9_999),
    ];
    for (name, v, t) in expect {
        let (m, _) = import(&data.join(name), dir.path());
        assert_eq!((m.vertices, m.triangles), (v, t), "{name}");
    }
    let (m, s) = import(&data.join("bunny10k_textured.obj"), dir.path());
    assert_eq!(m.materials[0].diffuse_texture.as_deref(), Some("TextureDouble_A.png"));
    assert!(s.attribute(AttributeKind::Uv).unwrap().meta.per_corner);
    let (m, s) = import(&data.join("wuson.ply"), dir.path());
    assert_eq!(m.report.input_vertices, 11_184);
    assert_eq!(m.triangles, 3_732);
    assert!(s.attribute(AttributeKind::Normal).is_some() && s.attribute(AttributeKind::Uv).is_some());
    let (m, _) = import(&data.join("two-cylinder-engine.glb"), dir.path());
    assert!(m.triangles > 100_000 && m.materials.len() > 2, "{} triangles, {} materials", m.triangles, m.materials.len());
}
