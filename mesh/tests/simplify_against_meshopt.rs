//! Simplification quality beside `meshopt::simplify` at equal triangle
//! counts (issue goal: max error ≤ 1.1× meshopt's), measured by the same
//! symmetric sampler (`hausdorff::symmetric`). Generated meshes always;
//! the shared scans where present.

use jnd_mesh::generate::{sphere, torus, GeneratedMesh};
use jnd_mesh::hausdorff::symmetric;
use jnd_mesh::progressive::build;
use jnd_mesh::simplify::{simplify, SimplifyOptions};

mod common;
use common::shared_scan;

/// Max and RMS symmetric distance (fractions of the diagonal) of jnd's and
/// of meshopt's result at `ratio` of the triangles.
fn both(m: &GeneratedMesh, ratio: f64) -> ([f64; 2], [f64; 2], usize) {
    let bbox = jnd_storage::store::bbox_of(m.positions.iter().copied());
    let diag = jnd_storage::store::bbox_diagonal(bbox);
    let target = (m.triangles.len() as f64 * ratio) as usize;
    let dir = tempfile::tempdir().unwrap();
    let r = simplify(&m.positions, &m.triangles, bbox, &SimplifyOptions { target_triangles: target, ..Default::default() }, None, dir.path()).unwrap();
    let pm = build(&m.positions, &m.triangles, &r, bbox, dir.path()).unwrap();
    let ours = symmetric(&m.positions, &m.triangles, &pm.base_positions, &pm.base_triangles);
    let flat: Vec<u32> = m.triangles.iter().flatten().copied().collect();
    let adapter = meshopt::VertexDataAdapter::new(meshopt::typed_to_bytes(&m.positions), 12, 0).unwrap();
    let theirs: Vec<[u32; 3]> = meshopt::simplify(&flat, &adapter, target * 3, f32::MAX, meshopt::SimplifyOptions::None, None)
        .chunks_exact(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    let theirs = symmetric(&m.positions, &m.triangles, &m.positions, &theirs);
    ([ours.max / diag, ours.rms / diag], [theirs.max / diag, theirs.rms / diag], pm.base_triangles.len())
}

/// Where jnd meets the goal today: max ≤ 1.1× and RMS ≤ meshopt's. Before
/// blocks shrank with the live mesh (`simplify::block_size`), fandisk at
/// 50 % had 5.5× meshopt's max and bunny10k at 10 % 2.0×; before the
/// boundary weight came down to 1 (`quadric::BOUNDARY_WEIGHT`), wuson at
/// 10 % had 1.15× meshopt's RMS; before a collapse's priority held a share
/// of either endpoint's own error (`simplify::OWN_REGION_SHARE`),
/// bunny10k_textured at 2 % had 1.24× meshopt's max and
/// chinese-dragon-10kv at 2 % 1.14×; before open pieces could vanish,
/// wuson at 2 % had 1.52× meshopt's RMS; before holes shrunk to three
/// edges could close (`SimplifyOptions::close_holes`),
/// two-cylinder-engine at 10 % had 1.56× meshopt's max and 1.41× its RMS
/// (its 1 045 boundary loops held it above 10 182 triangles). At 2 % it
/// stops short of the target, as meshopt does.
#[test]
fn max_and_rms_error_are_within_meshopts_at_equal_triangles() {
    let mut cases: Vec<(String, GeneratedMesh, Vec<f64>)> =
        vec![("sphere".into(), sphere(10_000), vec![0.5, 0.1]), ("torus".into(), torus(10_000), vec![0.5, 0.1])];
    for (name, ratios) in [("fandisk.off", vec![0.5, 0.1, 0.02]), ("bunny10k_textured.obj", vec![0.5, 0.1, 0.02]), ("chinese-dragon-10kv.off", vec![0.5, 0.1, 0.02]), ("wuson.ply", vec![0.5, 0.1, 0.02]), ("two-cylinder-engine.glb", vec![0.5, 0.1])] {
        if let Some(m) = shared_scan(name) {
            cases.push((name.into(), m, ratios));
        }
    }
    let mut failed = Vec::new();
    for (name, m, ratios) in &cases {
        for &ratio in ratios {
            let (ours, theirs, triangles) = both(m, ratio);
            eprintln!(
                "{name} at {:.0} % ({triangles} triangles): max {:.4} % (meshopt {:.4} %), RMS {:.4} % ({:.4} %)",
                ratio * 100.0, ours[0] * 100.0, theirs[0] * 100.0, ours[1] * 100.0, theirs[1] * 100.0
            );
            if ours[0] > 1.1 * theirs[0] || ours[1] > theirs[1] {
                failed.push(format!("{name} at {:.0} %", ratio * 100.0));
            }
        }
    }
    assert!(failed.is_empty(), "{failed:?}");
}
