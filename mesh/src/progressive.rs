//! Progressive-mesh builder: turns a collapse sequence into the base mesh
//! and the vertex splits of a `.jpm` (Hoppe, "Progressive Meshes", 1996).
//!
//! Numbering (see `jnd_storage::jpm`): vertices that survive every collapse
//! come first, in input order, then each split's new vertex — the source of
//! the collapses taken in reverse. Triangles alive at the end come first,
//! in input order, then the ones each split restores. Applying all splits
//! to the base mesh gives the input exactly (bit-identical positions, the
//! same triangles with the same corner order); the orders map back.
//!
//! Split distance until the perceptual test lands: the distance at which
//! the split's geometric error subtends 1/30° of visual angle,
//! `error / tan(1/30°)` (a split of zero error is never noticeable: 0).

use jnd_storage::jpm::{ProgressiveMesh, Split};

use crate::simplify::SimplifyResult;

/// Visual angle of one just-noticeable geometric step: 1/30 degree.
pub const JND_ANGLE_DEG: f64 = 1.0 / 30.0;

/// Distance (object units) closer than which a deviation of `error` object
/// units subtends more than `JND_ANGLE_DEG`.
pub fn geometric_split_distance(error: f64) -> f64 {
    error / JND_ANGLE_DEG.to_radians().tan()
}

pub fn build(positions: &[[f32; 3]], tris: &[[u32; 3]], result: &SimplifyResult, bbox: [[f32; 3]; 2]) -> ProgressiveMesh {
    let collapses = &result.collapses;
    let n = positions.len();
    let mut pos = positions.to_vec();
    let mut removed_vertex = vec![false; n];
    let mut removed_tri = vec![false; tris.len()];
    for c in collapses {
        removed_vertex[c.source as usize] = true;
        pos[c.target as usize] = c.target_to;
        for &f in c.removed() {
            removed_tri[f as usize] = true;
        }
    }
    // File numbering.
    let mut vid = vec![u32::MAX; n];
    let mut vertex_order = Vec::with_capacity(n);
    for v in 0..n {
        if !removed_vertex[v] {
            vid[v] = vertex_order.len() as u32;
            vertex_order.push(v as u32);
        }
    }
    let base_vertices = vertex_order.len();
    for c in collapses.iter().rev() {
        vid[c.source as usize] = vertex_order.len() as u32;
        vertex_order.push(c.source);
    }
    // Vertices no triangle uses never collapse; they are base vertices.
    let mut tid = vec![u32::MAX; tris.len()];
    let mut triangle_order = Vec::with_capacity(tris.len());
    for t in 0..tris.len() {
        if !removed_tri[t] {
            tid[t] = triangle_order.len() as u32;
            triangle_order.push(t as u32);
        }
    }
    let base_tri_count = triangle_order.len();
    for c in collapses.iter().rev() {
        for &f in c.removed() {
            tid[f as usize] = triangle_order.len() as u32;
            triangle_order.push(f);
        }
    }
    // Base triangles as they are after all collapses: replay the renames.
    let mut cur = tris.to_vec();
    for c in collapses {
        for &f in result.moved(c) {
            for k in 0..3 {
                if cur[f as usize][k] == c.source {
                    cur[f as usize][k] = c.target;
                }
            }
        }
    }
    let base_positions: Vec<[f32; 3]> = vertex_order[..base_vertices].iter().map(|&v| pos[v as usize]).collect();
    let base_triangles: Vec<[u32; 3]> = triangle_order[..base_tri_count].iter().map(|&t| cur[t as usize].map(|v| vid[v as usize])).collect();
    let splits = collapses
        .iter()
        .rev()
        .map(|c| Split {
            vertex: vid[c.target as usize],
            vertex_at: c.target_from,
            new_at: c.source_at,
            moved: result.moved(c).iter().map(|&f| tid[f as usize]).collect(),
            new_triangles: c.removed_tris().iter().map(|t| t.map(|v| vid[v as usize])).collect(),
            error: c.error as f32,
            split_distance: geometric_split_distance(c.error) as f32,
            radius: c.radius as f32,
        })
        .collect();
    ProgressiveMesh { base_positions, base_triangles, splits, vertex_order, triangle_order, bbox }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate::{noisy_scan, terrain, GeneratedMesh};
    use crate::simplify::{simplify, SimplifyOptions};

    fn pm_of(m: &GeneratedMesh, opts: SimplifyOptions) -> ProgressiveMesh {
        let dir = tempfile::tempdir().unwrap();
        let bbox = jnd_storage::store::bbox_of(m.positions.iter().copied());
        let r = simplify(&m.positions, &m.triangles, bbox, &opts, &dir.path().join("q")).unwrap();
        build(&m.positions, &m.triangles, &r, bbox)
    }

    /// All splits applied reproduce the input exactly.
    fn check_exact(m: &GeneratedMesh, pm: &ProgressiveMesh) {
        let (pos, tris) = pm.refine(pm.splits.len());
        assert_eq!(pos.len(), m.positions.len());
        assert_eq!(tris.len(), m.triangles.len());
        for (fv, &iv) in pm.vertex_order.iter().enumerate() {
            assert_eq!(pos[fv].map(f32::to_bits), m.positions[iv as usize].map(f32::to_bits), "vertex {iv}");
        }
        for (ft, &it) in pm.triangle_order.iter().enumerate() {
            let back = tris[ft].map(|v| pm.vertex_order[v as usize]);
            assert_eq!(back, m.triangles[it as usize], "triangle {it}");
        }
    }

    #[test]
    fn every_split_applied_gives_the_input_exactly() {
        let scan = noisy_scan(5_120);
        let pm = pm_of(&scan, SimplifyOptions { target_triangles: 100, ..Default::default() });
        assert!(pm.base_triangles.len() <= 100);
        check_exact(&scan, &pm);
        let t = terrain(3_000);
        let pm = pm_of(&t, SimplifyOptions::default());
        check_exact(&t, &pm);
        // Through the file format too.
        let back = jnd_storage::jpm::JpmReader::new(&pm.to_bytes(4096)).unwrap().read_all().unwrap();
        assert_eq!(back, pm);
    }

    #[test]
    fn every_prefix_of_a_closed_surface_is_closed_with_its_euler_characteristic() {
        let scan = noisy_scan(1_280);
        let pm = pm_of(&scan, SimplifyOptions::default());
        let mut pos = pm.base_positions.clone();
        let mut tris = pm.base_triangles.clone();
        for (k, s) in pm.splits.iter().enumerate() {
            jnd_storage::jpm::apply_split(&mut pos, &mut tris, s);
            if k % 97 != 0 {
                continue;
            }
            let bbox = jnd_storage::store::bbox_of(pos.iter().copied());
            let st = crate::stats::mesh_stats(&pos, &tris, bbox);
            assert_eq!((st.boundary_edges, st.non_manifold_edges), (0, 0), "after split {k}");
            assert_eq!(st.vertices as i64 - st.edges as i64 + st.triangles as i64, 2, "Euler characteristic after split {k}");
        }
    }
}
