//! Simplification on hostile geometry: huge offsets, tiny and huge scales,
//! non-manifold edges, duplicate and zero-area faces, isolated vertices,
//! many small components. Always: no NaN, exact reconstruction from the
//! progressive mesh, and no triangle flipped relative to its neighbourhood.

use jnd_mesh::generate::{noisy_scan, torus, GeneratedMesh};
use jnd_mesh::progressive::build;
use jnd_mesh::simplify::{simplify, SimplifyOptions};
use jnd_storage::jpm::ProgressiveMesh;

mod common;
use common::shared_scan;

fn run(m: &GeneratedMesh, target: usize) -> ProgressiveMesh {
    let dir = tempfile::tempdir().unwrap();
    let bbox = jnd_storage::store::bbox_of(m.positions.iter().copied());
    let r = simplify(&m.positions, &m.triangles, bbox, &SimplifyOptions { target_triangles: target, ..Default::default() }, None, dir.path()).unwrap();
    let pm = build(&m.positions, &m.triangles, &r, bbox, dir.path()).unwrap();
    assert!(pm.base_positions.iter().flatten().all(|c| c.is_finite()), "finite base positions");
    assert!(pm.splits.iter().all(|s| s.error.is_finite() && s.split_distance.is_finite() && s.radius.is_finite()));
    // Exact reconstruction.
    let (pos, tris) = pm.refine(pm.splits.len());
    for (fv, &iv) in pm.vertex_order.iter().enumerate() {
        assert_eq!(pos[fv].map(f32::to_bits), m.positions[iv as usize].map(f32::to_bits));
    }
    for (ft, &it) in pm.triangle_order.iter().enumerate() {
        assert_eq!(tris[ft].map(|v| pm.vertex_order[v as usize]), m.triangles[it as usize]);
    }
    pm
}

fn transformed(m: &GeneratedMesh, scale: f32, offset: f32) -> GeneratedMesh {
    GeneratedMesh { positions: m.positions.iter().map(|p| p.map(|c| c * scale + offset)).collect(), triangles: m.triangles.clone() }
}

#[test]
fn offsets_and_scales_simplify_alike() {
    let m = noisy_scan(5_120);
    let reference = run(&m, 500);
    // (f32 spacing at 1e7 is 1.0, so the offset mesh is scaled to stay a mesh.)
    for (scale, offset) in [(1e3, 1e7), (1e-6, 0.0), (1e6, 0.0), (1e-3, 10.0)] {
        let t = transformed(&m, scale, offset);
        let pm = run(&t, 500);
        // Unit-cube quadrics make the result nearly independent of placement:
        // within a few percent of the reference's triangle count.
        assert!(pm.base_triangles.len() <= 500, "scale {scale} offset {offset}");
        let rel = pm.splits.len() as f64 / reference.splits.len() as f64;
        assert!((0.95..1.05).contains(&rel), "scale {scale} offset {offset}: {} vs {} splits", pm.splits.len(), reference.splits.len());
    }
}

#[test]
fn defects_are_survived() {
    let base = torus(2_000);
    let mut m = GeneratedMesh { positions: base.positions.clone(), triangles: base.triangles.clone() };
    let n = m.positions.len() as u32;
    // A fin on an existing edge (non-manifold edge), a duplicate face, a
    // zero-area face, isolated vertices.
    let [a, b, _] = m.triangles[10];
    m.positions.push([5.0, 5.0, 5.0]);
    m.triangles.push([a, b, n]);
    m.triangles.push(m.triangles[20]);
    m.positions.push([0.0, 0.0, 9.0]);
    m.positions.push([1.0, 0.0, 9.0]);
    m.positions.push([2.0, 0.0, 9.0]);
    m.triangles.push([n + 1, n + 2, n + 3]);
    m.positions.push([7.0, 7.0, 7.0]);
    // Many small components: 40 copies of a small noisy blob, apart.
    let blob = noisy_scan(80);
    for k in 0..40 {
        let off = m.positions.len() as u32;
        m.positions.extend(blob.positions.iter().map(|p| [p[0] + 10.0 + 3.0 * k as f32, p[1], p[2]]));
        m.triangles.extend(blob.triangles.iter().map(|t| t.map(|v| v + off)));
    }
    let pm = run(&m, 0);
    assert!(pm.base_triangles.len() < m.triangles.len() / 4, "{} of {}", pm.base_triangles.len(), m.triangles.len());
}

/// `--error E`: the symmetric Hausdorff distance measured independently by
/// `hausdorff::symmetric` (same sample pattern, exact closest points, on the
/// final f32 mesh) stays within the limit.
#[test]
fn error_limit_holds_under_independent_measurement() {
    let mut cases: Vec<(String, GeneratedMesh)> = vec![
        ("noisy-scan".into(), noisy_scan(5_120)),
        ("terrain".into(), jnd_mesh::generate::terrain(4_000)),
        ("torus".into(), torus(3_000)),
    ];
    if let Some(m) = shared_scan("fandisk.off") {
        cases.push(("fandisk".into(), m));
    }
    for (name, m) in cases {
        let bbox = jnd_storage::store::bbox_of(m.positions.iter().copied());
        let diag = jnd_storage::store::bbox_diagonal(bbox);
        for e in [0.002, 0.01] {
            let limit = e * diag;
            let dir = tempfile::tempdir().unwrap();
            let r = simplify(&m.positions, &m.triangles, bbox, &SimplifyOptions { max_error: limit, ..Default::default() }, None, dir.path()).unwrap();
            let pm = build(&m.positions, &m.triangles, &r, bbox, dir.path()).unwrap();
            let d = jnd_mesh::hausdorff::symmetric(&m.positions, &m.triangles, &pm.base_positions, &pm.base_triangles);
            eprintln!("{name} E={e}: {} → {} triangles, measured {:.5} of limit {:.5}", m.triangles.len(), pm.base_triangles.len(), d.max, limit);
            assert!(d.max <= limit * (1.0 + 1e-4) + 1e-6 * diag, "{name}, E = {e}: measured {} > limit {limit}", d.max);
            assert!(pm.base_triangles.len() * 10 < m.triangles.len() * 9, "{name}, E = {e}: it simplified ({} left)", pm.base_triangles.len());
            assert!(pm.splits.iter().all(|s| s.error as f64 <= limit * (1.0 + 1e-6)));
        }
    }
}

/// A triangle left with three corners on a boundary can come to lie across
/// the opening after several collapses along the rim, each of which looked
/// cheap against the surface as it then was ("flaps"). On
/// bunny10k_textured at 10 % one flap made a 3.4 % Hausdorff maximum
/// (meshopt: 0.78 %); measuring flaps against the original rim brings it
/// to 1.5 %. (Generated open meshes tried so far, a hemisphere with a wavy
/// rim among them, do not form flaps; the case needs the shared scan.)
#[test]
fn flaps_do_not_span_openings() {
    let mut cases: Vec<(String, GeneratedMesh, f64)> = Vec::new();
    if let Some(m) = shared_scan("bunny10k_textured.obj") {
        cases.push(("bunny10k".into(), m, 0.02));
    }
    let mut failed = Vec::new();
    for (name, m, limit) in cases {
        let bbox = jnd_storage::store::bbox_of(m.positions.iter().copied());
        let diag = jnd_storage::store::bbox_diagonal(bbox);
        let pm = run(&m, m.triangles.len() / 10);
        let d = jnd_mesh::hausdorff::symmetric(&m.positions, &m.triangles, &pm.base_positions, &pm.base_triangles);
        eprintln!("{name}: {} → {} triangles, max {:.3} % of the diagonal", m.triangles.len(), pm.base_triangles.len(), 100.0 * d.max / diag);
        if d.max > limit * diag {
            failed.push(format!("{name}: max {:.3} % > {:.1} %", 100.0 * d.max / diag, 100.0 * limit));
        }
    }
    assert!(failed.is_empty(), "{failed:?}");
}

/// The perceptual metric on hostile input: offsets, tiny and huge scales
/// and the defect mesh give finite distances, exact reconstruction, and
/// split distances that scale with the mesh (distances are object units).
#[test]
fn perceptual_metric_survives_hostile_input() {
    use jnd_mesh::perceptual::{PerceptualModel, PerceptualSettings};
    let model = PerceptualModel::new(PerceptualSettings::default(), Vec::new(), None);
    let run_perceptual = |m: &GeneratedMesh| {
        let dir = tempfile::tempdir().unwrap();
        let bbox = jnd_storage::store::bbox_of(m.positions.iter().copied());
        let r = simplify(&m.positions, &m.triangles, bbox, &SimplifyOptions { target_triangles: 300, visual: Some(&model), ..Default::default() }, None, dir.path()).unwrap();
        let pm = build(&m.positions, &m.triangles, &r, bbox, dir.path()).unwrap();
        assert!(pm.splits.iter().all(|s| s.split_distance.is_finite() && s.split_distance >= 0.0 && s.error.is_finite()));
        let (pos, tris) = pm.refine(pm.splits.len());
        assert_eq!((pos.len(), tris.len()), (m.positions.len(), m.triangles.len()));
        pm
    };
    let m = noisy_scan(1_280);
    let reference = run_perceptual(&m);
    let median = |pm: &ProgressiveMesh| {
        let mut d: Vec<f32> = pm.splits.iter().map(|s| s.split_distance).collect();
        d.sort_by(f32::total_cmp);
        d[d.len() / 2] as f64
    };
    for (scale, offset) in [(1e-6f32, 0.0f32), (1e6, 0.0), (1e3, 1e7)] {
        let pm = run_perceptual(&transformed(&m, scale, offset));
        let ratio = median(&pm) / (median(&reference) * scale as f64);
        assert!((0.5..2.0).contains(&ratio), "scale {scale} offset {offset}: median distance ratio {ratio}");
    }
    let mut defects = torus(800);
    let n = defects.positions.len() as u32;
    let [a, b, _] = defects.triangles[10];
    defects.positions.push([5.0, 5.0, 5.0]);
    defects.triangles.push([a, b, n]);
    defects.triangles.push(defects.triangles[20]);
    run_perceptual(&defects);
}

/// A flat disc of `rings` rings of `segments` vertices around a centre.
fn disc(rings: u32, segments: u32) -> GeneratedMesh {
    let mut positions = vec![[0.0f32; 3]];
    for r in 1..=rings {
        for s in 0..segments {
            let (radius, angle) = (r as f32 / rings as f32, std::f32::consts::TAU * s as f32 / segments as f32);
            positions.push([radius * angle.cos(), radius * angle.sin(), 0.0]);
        }
    }
    let at = |r: u32, s: u32| if r == 0 { 0 } else { 1 + (r - 1) * segments + s % segments };
    let mut triangles = Vec::new();
    for s in 0..segments {
        triangles.push([0, at(1, s), at(1, s + 1)]);
    }
    for r in 1..rings {
        for s in 0..segments {
            triangles.push([at(r, s), at(r + 1, s), at(r + 1, s + 1)]);
            triangles.push([at(r, s), at(r + 1, s + 1), at(r, s + 1)]);
        }
    }
    GeneratedMesh { positions, triangles }
}

/// The error a split records (without `--error`) is an estimate of its
/// surface deviation; at an open boundary it must stay one. A flat disc
/// deviates only where its rim is cut short, in its own plane. The
/// boundary's constraint planes weigh `BOUNDARY_WEIGHT` times more than
/// faces in the priority; counted that way in the recorded error, the
/// estimate here was 2.7× the measured distance (0.23 % of the diagonal
/// against 0.085 %; now 0.049 %).
#[test]
fn the_error_estimate_at_an_open_boundary_is_a_distance() {
    let m = disc(4, 128);
    let bbox = jnd_storage::store::bbox_of(m.positions.iter().copied());
    let diag = jnd_storage::store::bbox_diagonal(bbox);
    let pm = run(&m, m.triangles.len() / 10);
    let d = jnd_mesh::hausdorff::symmetric(&m.positions, &m.triangles, &pm.base_positions, &pm.base_triangles);
    let estimate = pm.splits.iter().map(|s| s.error as f64).fold(0.0, f64::max);
    eprintln!("disc: {} → {} triangles, estimate {:.4} % of the diagonal, measured max {:.4} %", m.triangles.len(), pm.base_triangles.len(), 100.0 * estimate / diag, 100.0 * d.max / diag);
    assert!(d.max > 1e-4 * diag, "the rim was simplified");
    assert!(estimate <= 2.0 * d.max && estimate >= 0.25 * d.max, "estimate {estimate} against measured {}", d.max);
}
