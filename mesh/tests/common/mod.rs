//! Helpers shared by the integration tests.

use jnd_mesh::generate::GeneratedMesh;

/// One of the shared scans in `../shared/data/meshes/`, imported; `None`
/// (with a `SKIPPED` line) when the folder or file is absent.
pub fn shared_scan(name: &str) -> Option<GeneratedMesh> {
    let data = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/meshes").join(name);
    if !data.is_file() {
        eprintln!("{name} case SKIPPED: {} not present", data.display());
        return None;
    }
    let dir = tempfile::tempdir().unwrap();
    jnd_storage::import_mesh(&data, &dir.path().join("s"), 1 << 30).unwrap();
    let s = jnd_storage::MeshStore::open(dir.path().join("s")).unwrap();
    Some(GeneratedMesh { positions: s.positions().to_vec(), triangles: s.triangles().to_vec() })
}
