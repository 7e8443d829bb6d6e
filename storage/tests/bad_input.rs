//! Bad input: every error is typed, names the file and the place, and
//! nothing panics, allocates from an unchecked count, or is left behind.

use std::path::{Path, PathBuf};

use jnd_storage::{import_mesh, ImportError, ImportErrorKind, Location, MeshStore};

fn try_import(dir: &Path, name: &str, bytes: &[u8], budget: u64) -> Result<(), ImportError> {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    let dest = dir.join("out.store");
    let r = import_mesh(&p, &dest, budget).map(|_| ());
    if r.is_err() {
        assert!(!dest.exists(), "{name}: a failed import left {}", dest.display());
        let leftovers: Vec<PathBuf> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()).filter(|p| p.file_name().unwrap().to_str().unwrap().starts_with(".out.store")).collect();
        assert!(leftovers.is_empty(), "{name}: temporary files left: {leftovers:?}");
    } else {
        std::fs::remove_dir_all(&dest).unwrap();
    }
    r
}

fn err(dir: &Path, name: &str, bytes: &[u8]) -> ImportError {
    try_import(dir, name, bytes, 1 << 30).expect_err(name)
}

const PLY_HEADER: &str = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n";

fn binary_ply() -> Vec<u8> {
    let mut b = b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 2\nproperty list uchar uint vertex_indices\nend_header\n".to_vec();
    for v in [0.0f32, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0] {
        b.extend_from_slice(&v.to_le_bytes());
    }
    for f in [[0u32, 1, 2], [2, 1, 0]] {
        b.push(3);
        for i in f {
            b.extend_from_slice(&i.to_le_bytes());
        }
    }
    b
}

const OFF: &[u8] = b"OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n3 0 1 2\n3 1 3 2\n";
const OBJ: &[u8] = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvn 0 0 1\nf 1/1/1 2/1/1 3/1/1\n";

#[test]
fn every_truncation_of_a_binary_ply_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let full = binary_ply();
    for len in 0..full.len() {
        let e = err(dir.path(), "t.ply", &full[..len]);
        assert!(
            matches!(e.kind, ImportErrorKind::Truncated(_) | ImportErrorKind::CountExceedsFile { .. } | ImportErrorKind::Syntax(_)),
            "length {len}: {e}"
        );
    }
    try_import(dir.path(), "t.ply", &full, 1 << 30).unwrap();
}

#[test]
fn every_truncation_of_text_formats_is_handled() {
    let dir = tempfile::tempdir().unwrap();
    let ply = format!("{PLY_HEADER}0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n");
    for (name, full) in [("t.ply", ply.as_bytes()), ("t.off", OFF), ("t.obj", OBJ)] {
        for len in 0..full.len() {
            // Ok only for prefixes that are whole meshes themselves.
            if let Err(e) = try_import(dir.path(), name, &full[..len], 1 << 30) {
                assert_eq!(e.path, dir.path().join(name));
            }
        }
    }
}

/// Deterministic mutation fuzzing of valid files: byte flips, insertions,
/// deletions. Any panic fails with the input saved beside the test output.
#[test]
fn mutated_inputs_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let ply_ascii = format!("{PLY_HEADER}0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n").into_bytes();
    let seeds: Vec<(&str, Vec<u8>)> = vec![
        ("m.ply", binary_ply()),
        ("a.ply", ply_ascii),
        ("m.off", OFF.to_vec()),
        ("m.obj", OBJ.to_vec()),
    ];
    let mut state = 0x2545F4914F6CDD1Du64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    for (name, seed) in &seeds {
        for round in 0..400 {
            let mut m = seed.clone();
            for _ in 0..1 + next() % 4 {
                let pos = (next() % m.len().max(1) as u64) as usize;
                match next() % 4 {
                    0 if !m.is_empty() => m[pos] = next() as u8,
                    1 => m.insert(pos.min(m.len()), b"0123456789 -\n\xff"[(next() % 14) as usize]),
                    2 if !m.is_empty() => {
                        m.remove(pos.min(m.len() - 1));
                    }
                    _ if !m.is_empty() => m[pos] ^= 0x80,
                    _ => {}
                }
            }
            let d = dir.path().to_path_buf();
            let n = name.to_string();
            let bytes = m.clone();
            let r = std::panic::catch_unwind(move || {
                let _ = try_import(&d, &n, &bytes, 1 << 26);
            });
            if r.is_err() {
                let keep = std::env::temp_dir().join(format!("jnd-crash-{round}-{name}"));
                std::fs::write(&keep, &m).unwrap();
                panic!("importer panicked on a mutation of {name}; input saved to {}", keep.display());
            }
        }
    }
}

#[test]
fn header_claiming_billions_of_vertices_is_rejected_before_allocating() {
    let dir = tempfile::tempdir().unwrap();
    let mut f = b"ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n".to_vec();
    f.resize(1024, 0);
    let e = err(dir.path(), "huge.ply", &f);
    assert!(matches!(e.kind, ImportErrorKind::CountExceedsFile { claimed: 4_000_000_000, .. }), "{e}");
    let mut a = PLY_HEADER.replace("vertex 3", "vertex 4000000000").into_bytes();
    a.resize(1024, b' ');
    let e = err(dir.path(), "huge_ascii.ply", &a);
    assert!(matches!(e.kind, ImportErrorKind::CountExceedsFile { .. }), "{e}");
    let e = err(dir.path(), "huge.off", b"OFF\n4000000000 1 0\n0 0 0\n");
    assert!(matches!(e.kind, ImportErrorKind::CountExceedsFile { .. }), "{e}");
    let e = err(dir.path(), "faces.off", b"OFF\n3 4000000000 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n");
    assert!(matches!(e.kind, ImportErrorKind::CountExceedsFile { .. }), "{e}");
}

#[test]
fn wrong_counts_and_out_of_range_indices_name_the_place() {
    let dir = tempfile::tempdir().unwrap();
    // Binary: a vertex fewer than claimed fails the size check up front.
    let mut b = binary_ply();
    b.truncate(b.len() - 26 - 4);
    let e = err(dir.path(), "short.ply", &b);
    assert!(matches!(e.kind, ImportErrorKind::CountExceedsFile { claimed: 3, .. }), "{e}");
    // A face more than present: found missing while reading, at its byte offset.
    let b = String::from_utf8_lossy(&binary_ply()).replace("element face 2", "element face 3");
    let mut b2 = binary_ply();
    let at = b.find("element face 3").unwrap();
    b2[at..at + 14].copy_from_slice(b"element face 3");
    let e = err(dir.path(), "short2.ply", &b2);
    assert_eq!(e.location, Location::Byte(b2.len() as u64), "{e}");
    assert!(matches!(e.kind, ImportErrorKind::Truncated(_)), "{e}");
    // ASCII face index 7 of 3 vertices, on line 14.
    let text = format!("{PLY_HEADER}0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n");
    let e = err(dir.path(), "idx.ply", text.as_bytes());
    assert_eq!(e.kind, ImportErrorKind::IndexOutOfRange { index: 7, vertices: 3 });
    assert_eq!(e.location, Location::Line(13));
    assert!(e.to_string().contains("idx.ply: line 13: vertex index 7 out of range"), "{e}");
    let e = err(dir.path(), "idx.off", b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n");
    assert_eq!(e.kind, ImportErrorKind::IndexOutOfRange { index: 3, vertices: 3 });
    assert_eq!(e.location, Location::Line(6));
    let e = err(dir.path(), "idx.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n");
    assert_eq!(e.location, Location::Line(4));
    assert!(matches!(e.kind, ImportErrorKind::IndexOutOfRange { index: 4, .. }));
    let e = err(dir.path(), "zero.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n");
    assert!(matches!(e.kind, ImportErrorKind::IndexOutOfRange { index: 0, .. }), "OBJ indices start at 1: {e}");
    let e = err(dir.path(), "few.off", b"OFF\n4 1 0\n0.00 0.00 0.00\n1.00 0.00 0.00\n0.00 1.00 0.00\n");
    assert!(matches!(e.kind, ImportErrorKind::Truncated(_)), "{e}");
}

#[test]
fn nan_and_inf_coordinates_are_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let text = format!("{PLY_HEADER}0 0 0\nnan 0 0\n0 1 0\n3 0 1 2\n");
    let e = err(dir.path(), "nan.ply", text.as_bytes());
    assert_eq!(e.kind, ImportErrorKind::NonFinite { vertex: 1 });
    assert_eq!(e.location, Location::Line(11));
    let mut b = binary_ply();
    let at = b.len() - 26 - 36 + 12; // x of vertex 1
    b[at..at + 4].copy_from_slice(&f32::INFINITY.to_le_bytes());
    let e = err(dir.path(), "inf.ply", &b);
    assert_eq!(e.kind, ImportErrorKind::NonFinite { vertex: 1 });
    assert!(matches!(e.location, Location::Byte(_)));
    let e = err(dir.path(), "inf.obj", b"v 0 0 0\nv inf 0 0\nv 0 1 0\nf 1 2 3\n");
    assert_eq!(e.location, Location::Line(2));
    let e = err(dir.path(), "nan.off", b"OFF\n3 1 0\n0 0 0\n1 NaN 0\n0 1 0\n3 0 1 2\n");
    assert_eq!(e.kind, ImportErrorKind::NonFinite { vertex: 1 });
    // A coordinate that overflows f32 is infinite too.
    let e = err(dir.path(), "big.obj", b"v 0 0 0\nv 1e39 0 0\nv 0 1 0\nf 1 2 3\n");
    assert!(matches!(e.kind, ImportErrorKind::NonFinite { .. }), "{e}");
    // Normals and uv are carried through simplification into the .jpm,
    // whose reader refuses non-finite values: refused here, with the place.
    let e = err(dir.path(), "nan_normal.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 nan 1\nf 1//1 2//1 3//1\n");
    assert_eq!(e.kind, ImportErrorKind::NonFiniteAttribute { attribute: "normal" });
    assert_eq!(e.location, Location::Line(4));
    let e = err(dir.path(), "inf_uv.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvt inf 0\nf 1/1 2/1 3/1\n");
    assert_eq!(e.kind, ImportErrorKind::NonFiniteAttribute { attribute: "texture coordinate" });
    // PLY and glTF skip a non-finite normal instead; a normal some corners
    // lack is dropped as a whole, so none reaches simplification.
    let text = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nproperty float nx\nproperty float ny\nproperty float nz\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0 0 0 1\n1 0 0 nan 0 1\n0 1 0 0 0 1\n3 0 1 2\n";
    std::fs::write(dir.path().join("nan_normal.ply"), text).unwrap();
    jnd_storage::import_mesh(&dir.path().join("nan_normal.ply"), &dir.path().join("nn.store"), u64::MAX).unwrap();
    let store = jnd_storage::store::MeshStore::open(dir.path().join("nn.store")).unwrap();
    assert!(store.attribute(jnd_storage::store::AttributeKind::Normal).is_none());
}

#[test]
fn non_utf8_text_and_garbage() {
    let dir = tempfile::tempdir().unwrap();
    let mut h = b"ply\nformat ascii 1.0\ncomment \xff\xfe\n".to_vec();
    h.extend_from_slice(&PLY_HEADER.as_bytes()[21..]);
    let e = err(dir.path(), "u.ply", &h);
    assert_eq!(e.kind, ImportErrorKind::NotUtf8);
    let e = err(dir.path(), "u.off", b"\xffOFF\n3 1 0\n");
    assert!(matches!(e.kind, ImportErrorKind::NotUtf8 | ImportErrorKind::Syntax(_)), "{e}");
    let e = err(dir.path(), "u.obj", b"v 0 0 \xff\n");
    assert!(matches!(e.kind, ImportErrorKind::Syntax(_)), "{e}");
    let e = err(dir.path(), "g.glb", b"glTF\x02\x00\x00\x00\xff\xff\xff\x7f");
    assert!(matches!(e.kind, ImportErrorKind::CountExceedsFile { .. }), "{e}");
    let e = err(dir.path(), "g.gltf", b"{\"asset\": 5}");
    assert!(matches!(e.kind, ImportErrorKind::Syntax(_)), "{e}");
    let e = err(dir.path(), "x.stl", b"solid x\n");
    assert_eq!(e.kind, ImportErrorKind::UnknownFormat);
}

#[test]
fn gltf_accessors_past_the_buffer_are_errors() {
    use base64::Engine;
    let dir = tempfile::tempdir().unwrap();
    // byteLength claims 72 bytes, the data URI holds 12.
    let data = base64::engine::general_purpose::STANDARD.encode([0u8; 12]);
    let json = format!(
        r#"{{"asset":{{"version":"2.0"}},"meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}}}}]}}],
"accessors":[{{"bufferView":0,"componentType":5126,"count":6,"type":"VEC3","min":[0,0,0],"max":[0,0,0]}}],
"bufferViews":[{{"buffer":0,"byteLength":72}}],"buffers":[{{"byteLength":72,"uri":"data:application/octet-stream;base64,{data}"}}]}}"#
    );
    let e = err(dir.path(), "short.gltf", json.as_bytes());
    assert!(matches!(&e.kind, ImportErrorKind::Syntax(m) if m.contains("ends past its buffer")), "{e}");
}

#[test]
fn empty_meshes() {
    let dir = tempfile::tempdir().unwrap();
    assert_eq!(err(dir.path(), "e.ply", PLY_HEADER.replace("face 1", "face 0").replace("vertex 3", "vertex 0").as_bytes()).kind, ImportErrorKind::Empty);
    assert_eq!(err(dir.path(), "e.obj", b"v 0 0 0\n# no faces\n").kind, ImportErrorKind::Empty);
    assert_eq!(err(dir.path(), "d.off", b"OFF\n3 1 0\n0 0 0\n0 0 0\n0 0 0\n3 0 1 2\n").kind, ImportErrorKind::Empty, "all corners weld into one vertex");
    assert!(matches!(err(dir.path(), "z.ply", b"").kind, ImportErrorKind::Truncated(_)));
    assert!(matches!(err(dir.path(), "z.off", b"").kind, ImportErrorKind::Truncated(_)));
}

#[test]
fn memory_budget_is_respected() {
    let dir = tempfile::tempdir().unwrap();
    let mut text = String::from("ply\nformat ascii 1.0\nelement vertex 3000\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n");
    for i in 0..3000 {
        text += &format!("{i} 0 {}\n", i % 7);
    }
    text += "3 0 1 2\n";
    let e = try_import(dir.path(), "b.ply", text.as_bytes(), 16 << 10).unwrap_err();
    assert!(matches!(e.kind, ImportErrorKind::MemoryBudget { budget_bytes: 16384, .. }), "{e}");
    assert!(e.to_string().contains("--memory-budget"));
    try_import(dir.path(), "b.ply", text.as_bytes(), 1 << 20).unwrap();
}

#[test]
fn corrupt_stores_are_rejected_on_open() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("ok.off");
    std::fs::write(&p, OFF).unwrap();
    let s = dir.path().join("s.store");
    import_mesh(&p, &s, 1 << 30).unwrap();
    MeshStore::open(&s).unwrap();
    // Shrunk positions.
    let pos = s.join("positions.f32");
    let bytes = std::fs::read(&pos).unwrap();
    std::fs::write(&pos, &bytes[..bytes.len() - 4]).unwrap();
    assert!(MeshStore::open(&s).is_err());
    std::fs::write(&pos, &bytes).unwrap();
    // A triangle index out of range.
    let tri = s.join("triangles.u32");
    let mut t = std::fs::read(&tri).unwrap();
    t[0..4].copy_from_slice(&99u32.to_le_bytes());
    std::fs::write(&tri, &t).unwrap();
    let e = MeshStore::open(&s).err().expect("out-of-range index");
    assert!(e.to_string().contains("out of range"), "{e}");
    std::fs::write(s.join("meta.json"), "{").unwrap();
    assert!(MeshStore::open(&s).is_err());
}
