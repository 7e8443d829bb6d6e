//! Simplification with attributes: seams stay where they are and collapse
//! only along themselves, every corner's attributes come back exactly from
//! the progressive mesh, and merged attributes stay close to the truth.

use jnd_mesh::generate::{sphere, terrain, GeneratedMesh};
use jnd_mesh::progressive::build;
use jnd_mesh::simplify::{simplify, SimplifyOptions};
use jnd_mesh::wedges::Wedges;
use jnd_storage::jpm::{AttributeLayout, JpmReader, ProgressiveMesh};

/// A unit sphere with smooth normals and a longitude/latitude uv whose
/// seam runs along longitude 0 (u = 0 on one side, 1 on the other).
fn uv_sphere(triangles: usize) -> (GeneratedMesh, Wedges) {
    let m = sphere(triangles);
    let layout = AttributeLayout(AttributeLayout::NORMAL | AttributeLayout::UV);
    let mut values = Vec::new();
    for t in &m.triangles {
        let p = t.map(|v| m.positions[v as usize]);
        let mut u = p.map(|p| (p[1] as f64).atan2(p[0] as f64).rem_euclid(std::f64::consts::TAU) / std::f64::consts::TAU);
        // At a pole u is undefined: take the triangle's other corners' mean.
        let pole = |p: [f32; 3]| p[0] == 0.0 && p[1] == 0.0;
        let (lo, hi) = (u.iter().cloned().fold(f64::INFINITY, f64::min), u.iter().cloned().fold(0.0, f64::max));
        if hi - lo > 0.5 {
            u.iter_mut().filter(|x| **x < 0.5).for_each(|x| *x += 1.0);
        }
        for k in 0..3 {
            if pole(p[k]) {
                let others: Vec<f64> = (0..3).filter(|&j| !pole(p[j])).map(|j| u[j]).collect();
                u[k] = others.iter().sum::<f64>() / others.len() as f64;
            }
        }
        for k in 0..3 {
            let n = p[k];
            let len = n.iter().map(|c| c * c).sum::<f32>().sqrt();
            values.extend(n.map(|c| c / len));
            values.push(u[k] as f32);
            values.push(((n[2] as f64).clamp(-1.0, 1.0).acos() / std::f64::consts::PI) as f32);
        }
    }
    let w = Wedges::from_corner_values(m.positions.len(), &m.triangles, layout, &values);
    (m, w)
}

fn simplified(m: &GeneratedMesh, w: &Wedges, target: usize) -> ProgressiveMesh {
    let dir = tempfile::tempdir().unwrap();
    let bbox = jnd_storage::store::bbox_of(m.positions.iter().copied());
    let r = simplify(&m.positions, &m.triangles, bbox, &SimplifyOptions { target_triangles: target, ..Default::default() }, Some(w), dir.path()).unwrap();
    build(&m.positions, &m.triangles, &r, bbox, dir.path()).unwrap()
}

/// All of `pm`'s splits applied give every corner of the input the
/// attributes `w` gave it, bit for bit.
fn every_corner_exact(pm: &ProgressiveMesh, w: &Wedges) {
    let full = pm.refined(pm.splits.len());
    for (ft, &it) in pm.triangle_order.iter().enumerate() {
        for k in 0..3 {
            let want = w.value(w.corners[it as usize][k]);
            assert_eq!(full.corner(ft, k).iter().map(|x| x.to_bits()).collect::<Vec<_>>(), want.iter().map(|x| x.to_bits()).collect::<Vec<_>>(), "triangle {it} corner {k}");
        }
    }
}

#[test]
fn every_corner_comes_back_exactly() {
    let (m, w) = uv_sphere(4_000);
    let pm = simplified(&m, &w, 400);
    assert!(pm.base_triangles.len() <= 400, "{}", pm.base_triangles.len());
    let back = JpmReader::new(&pm.to_bytes(4096)).unwrap().read_all().unwrap();
    assert_eq!(back, pm, "through the file format");
    every_corner_exact(&pm, &w);
}

#[test]
fn the_seam_stays_on_its_line_and_no_triangle_spans_it() {
    let (m, w) = uv_sphere(4_000);
    let pm = simplified(&m, &w, 400);
    let checked_levels = [0, pm.splits.len() / 4, pm.splits.len() / 2];
    for k in checked_levels {
        let r = pm.refined(k);
        let uv = |t: usize, c: usize| r.corner(t, c)[3];
        for t in 0..r.triangles.len() {
            let us = [uv(t, 0), uv(t, 1), uv(t, 2)];
            let span = us.iter().cloned().fold(f32::MIN, f32::max) - us.iter().cloned().fold(f32::MAX, f32::min);
            // A triangle stretched across the seam would interpolate u over
            // most of the texture.
            assert!(span < 0.5, "level {k}: triangle {t} spans u {us:?}");
        }
        // Seam vertices (u = 0 and u = 1 at one vertex) stay on longitude 0.
        let mut u_of: Vec<Vec<f32>> = vec![Vec::new(); r.positions.len()];
        for (t, tri) in r.triangles.iter().enumerate() {
            for c in 0..3 {
                u_of[tri[c] as usize].push(uv(t, c));
            }
        }
        for (v, us) in u_of.iter().enumerate() {
            let span = us.iter().cloned().fold(f32::MIN, f32::max) - us.iter().cloned().fold(f32::MAX, f32::min);
            let p = r.positions[v];
            let pole = p[0].abs() < 1e-6 && p[1].abs() < 1e-6;
            if span > 0.5 && !pole {
                assert!(p[1].abs() < 1e-6 && p[0] > 0.0, "level {k}: seam vertex {v} left longitude 0: {p:?}");
            }
        }
    }
}

#[test]
fn merged_normals_stay_unit_and_close_to_the_surface_normal() {
    let (m, w) = uv_sphere(4_000);
    let pm = simplified(&m, &w, 300);
    let r = pm.refined(0);
    let mut worst: f32 = 1.0;
    for (t, tri) in r.triangles.iter().enumerate() {
        for c in 0..3 {
            let n = &r.corner(t, c)[..3];
            let len = n.iter().map(|x| x * x).sum::<f32>().sqrt();
            assert!((len - 1.0).abs() < 1e-5, "unit normals: {len}");
            let p = r.positions[tri[c] as usize];
            let pl = p.iter().map(|x| x * x).sum::<f32>().sqrt();
            worst = worst.min(n.iter().zip(p).map(|(a, b)| a * b / pl).sum());
        }
    }
    // 300 triangles on a sphere: facets ~20° across; a merged normal stays
    // within that of the radial direction at its vertex.
    assert!(worst > 0.9, "worst cosine to the radial direction {worst}");
}

#[test]
fn collapses_never_merge_two_charts() {
    // A grid cut into one-cell-wide uv charts: every vertical grid line is
    // a seam, so every inner vertex has two wedges and may only collapse
    // along its line; chart c has u = 10 c + x. Flat, so uv is linear
    // over the surface.
    let mut m = terrain(2_000);
    m.positions.iter_mut().for_each(|p| p[2] = 0.0);
    let xs: Vec<f32> = m.positions.iter().map(|p| p[0]).collect();
    let cols = { let mut v = xs.clone(); v.sort_by(f32::total_cmp); v.dedup(); v.len() - 1 };
    let mut values = Vec::new();
    for t in &m.triangles {
        let cx = t.iter().map(|&v| xs[v as usize]).sum::<f32>() / 3.0;
        let chart = (cx * cols as f32).floor();
        for &v in t {
            values.extend([10.0 * chart + xs[v as usize], m.positions[v as usize][1]]);
        }
    }
    let w = Wedges::from_corner_values(m.positions.len(), &m.triangles, AttributeLayout(AttributeLayout::UV), &values);
    let pm = simplified(&m, &w, 500);
    assert!(pm.base_triangles.len() < 1_500, "collapses along the seams still happen: {}", pm.base_triangles.len());
    let r = pm.refined(0);
    for (t, tri) in r.triangles.iter().enumerate() {
        let charts: Vec<f32> = (0..3).map(|c| (r.corner(t, c)[0] / 10.0).round()).collect();
        assert!(charts.iter().all(|&c| c == charts[0]), "triangle {t} mixes charts {charts:?}");
        // uv is linear in position inside a chart, so merged wedges must
        // still map each corner to where its vertex is.
        for c in 0..3 {
            let (uv, p) = (r.corner(t, c), r.positions[tri[c] as usize]);
            let local = [uv[0] - 10.0 * charts[0], uv[1]];
            assert!((local[0] - p[0]).abs() < 1e-5 && (local[1] - p[1]).abs() < 1e-5, "triangle {t} corner {c}: uv {local:?} at {p:?}");
        }
    }
}

/// Holes that close (`SimplifyOptions::close_holes`) on a mesh with a uv
/// seam: a terrain with 30 one-triangle holes, some of them beside the
/// seam down its middle (u jumps by 1 across x = ½), simplified to 1 000
/// triangles and as far as it goes. The holes close (the base's Euler characteristic rises above
/// the input's), the base mesh is manifold, no base triangle spans the
/// seam, and every corner's uv still comes back exactly from the file.
#[test]
fn closed_holes_beside_a_seam_give_every_corner_back_exactly() {
    let mut m = terrain(6_000);
    for k in (0..30).rev() {
        m.triangles.remove(m.triangles.len() / 2 + 61 * k);
    }
    let (lo, hi) = {
        let b = jnd_storage::store::bbox_of(m.positions.iter().copied());
        (b[0], b[1])
    };
    let mid = (lo[0] + hi[0]) / 2.0;
    let mut values = Vec::new();
    for t in &m.triangles {
        let cx = t.iter().map(|&v| m.positions[v as usize][0]).sum::<f32>() / 3.0;
        let chart = if cx > mid { 1.0 } else { 0.0 };
        for &v in t {
            let p = m.positions[v as usize];
            values.extend([chart + (p[0] - lo[0]) / (hi[0] - lo[0]), (p[1] - lo[1]) / (hi[1] - lo[1])]);
        }
    }
    let w = Wedges::from_corner_values(m.positions.len(), &m.triangles, AttributeLayout(AttributeLayout::UV), &values);
    for target in [1_000, 0] {
        let pm = simplified(&m, &w, target);
        let bbox = pm.bbox;
        let euler = |pos: &[[f32; 3]], tris: &[[u32; 3]]| {
            let st = jnd_mesh::stats::mesh_stats(pos, tris, bbox);
            assert_eq!((st.non_manifold_edges, st.duplicate_triangles), (0, 0));
            (st.vertices - st.isolated_vertices) as i64 - st.edges as i64 + st.triangles as i64
        };
        let (input, base) = (euler(&m.positions, &m.triangles), euler(&pm.base_positions, &pm.base_triangles));
        assert!(base > input, "{target}: holes closed: χ {input} → {base}");
        // No base triangle spans the seam (chart 0 has u ≤ ½, chart 1 u ≥ 1½).
        let coarse = pm.refined(0);
        for t in 0..coarse.triangles.len() {
            let charts: Vec<bool> = (0..3).map(|c| coarse.corner(t, c)[0] >= 1.0).collect();
            assert!(charts.iter().all(|&c| c == charts[0]), "{target}: base triangle {t} spans the seam");
        }
        let back = JpmReader::new(&pm.to_bytes(4096)).unwrap().read_all().unwrap();
        assert_eq!(back, pm, "through the file format");
        every_corner_exact(&pm, &w);
    }
}
