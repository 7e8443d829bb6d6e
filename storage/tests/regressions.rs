//! Inputs that once crashed an importer, one named test each (found by the
//! cargo-fuzz targets in `fuzz/`). Each must now give a typed error.

use std::path::Path;

use jnd_storage::{import_mesh, ImportErrorKind};

fn regression(name: &str) -> jnd_storage::ImportError {
    let input = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/regressions").join(name);
    let dir = tempfile::tempdir().unwrap();
    import_mesh(&input, &dir.path().join("store"), 64 << 20).expect_err(name)
}

/// A GLB whose primitive names POSITION accessor 5 of 3: the `gltf`
/// validator indexed its accessor list without a bounds check and panicked.
#[test]
fn fuzz_glb_01_position_accessor_out_of_range() {
    let e = regression("fuzz_glb_01_position_accessor_out_of_range.glb");
    assert!(matches!(&e.kind, ImportErrorKind::Syntax(m) if m.contains("accessor 5")), "{e}");
}
