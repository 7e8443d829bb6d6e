//! What the client tests share: a progressive mesh of a generated closed
//! scan, and the check that a refined mesh is valid.

use jnd_client::LodMesh;
use jnd_mesh::generate::noisy_scan;
use jnd_mesh::simplify::{simplify, SimplifyOptions};

/// A `.jpm` of a noisy closed scan of about `triangles` triangles, in
/// pages of `page_bytes`; (its folder, its path, its bounding box).
pub fn write_jpm(triangles: usize, page_bytes: usize) -> (tempfile::TempDir, std::path::PathBuf, [[f32; 3]; 2]) {
    let m = noisy_scan(triangles);
    let dir = tempfile::tempdir().unwrap();
    let bbox = jnd_storage::store::bbox_of(m.positions.iter().copied());
    let r = simplify(&m.positions, &m.triangles, bbox, &SimplifyOptions::default(), None, dir.path()).unwrap();
    let pm = jnd_mesh::progressive::build(&m.positions, &m.triangles, &r, bbox, dir.path()).unwrap();
    let path = dir.path().join("scan.jpm");
    std::fs::write(&path, pm.to_bytes(page_bytes)).unwrap();
    (dir, path, bbox)
}

/// Closed, manifold, Euler characteristic 2: the scan's topology.
pub fn assert_valid(lod: &LodMesh, what: &str) {
    let (pos, tris) = lod.mesh();
    let st = jnd_mesh::stats::mesh_stats(&pos, &tris, jnd_storage::store::bbox_of(pos.iter().copied()));
    assert_eq!((st.boundary_edges, st.non_manifold_edges, st.degenerate_triangles, st.duplicate_triangles), (0, 0, 0, 0), "{what}");
    assert_eq!(st.vertices as i64 - st.edges as i64 + st.triangles as i64, 2, "{what}: Euler characteristic");
}
