//! Progressive-mesh builder: turns a collapse sequence into the base mesh
//! and the vertex splits of a `.jpm` (Hoppe, "Progressive Meshes", 1996).
//!
//! Split order ([`split_order`]): coarse to fine by bands, spatially sorted
//! inside each band with every dependency first, so pages are compact.
//! Numbering (see `jnd_storage::jpm`): vertices that survive every collapse
//! come first, in input order, then each split's new vertex (the source of
//! its collapse) in file order. Triangles alive at the end come first, in
//! input order, then the ones each split restores. Applying all splits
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

const NONE: u32 = u32::MAX;

/// A band of the file ends where the triangle count has grown this much.
/// Measured on a 1.3M-triangle scan (64 KiB pages, median page radius over
/// half the diagonal): coarse-to-fine order 0.643, bands ×2 0.193, ×4
/// 0.134, ×16 0.143.
pub const BAND_GROWTH: usize = 4;

/// The order splits go into the file (`order[i]` = index into the
/// coarse-to-fine split sequence, i.e. the collapses reversed). The
/// sequence is cut into bands in which the triangle count grows
/// `BAND_GROWTH`-fold; bands
/// stay in order (coarse first), and inside a band the splits are
/// topologically sorted with the Morton code of the new vertex as the
/// tie-break, so consecutive splits — and so pages — cover compact regions.
///
/// A split depends on the splits that created its vertex, the triangles it
/// moves, the rest of its vertex's ring and the vertices of its new
/// triangles, and on the earlier splits of its vertex. With those first,
/// its vertex has the same ring as in the coarse-to-fine sequence, so
/// every prefix of the file is a mesh the sequence could reach locally.
pub fn split_order(result: &SimplifyResult, n_vertices: usize, n_tris: usize, base_tris: usize, bbox: [[f32; 3]; 2]) -> Vec<u32> {
    let cs = &result.collapses;
    let count = cs.len();
    let col = |j: usize| &cs[count - 1 - j];
    let mut vertex_creator = vec![NONE; n_vertices];
    let mut tri_creator = vec![NONE; n_tris];
    for j in 0..count {
        let c = col(j);
        vertex_creator[c.source as usize] = j as u32;
        for &f in c.removed() {
            tri_creator[f as usize] = j as u32;
        }
    }
    // Dependencies, CSR by split (all point to earlier splits).
    let mut dep_start = Vec::with_capacity(count + 1);
    let mut deps: Vec<u32> = Vec::new();
    let mut last_split = vec![NONE; n_vertices];
    dep_start.push(0u32);
    for j in 0..count {
        let c = col(j);
        let from = deps.len();
        deps.push(vertex_creator[c.target as usize]);
        deps.push(last_split[c.target as usize]);
        last_split[c.target as usize] = j as u32;
        for &f in result.moved(c).iter().chain(result.ring(c)) {
            deps.push(tri_creator[f as usize]);
        }
        for t in c.removed_tris() {
            for &v in t {
                if v != c.source && v != c.target {
                    deps.push(vertex_creator[v as usize]);
                }
            }
        }
        let mine = &mut deps[from..];
        mine.sort_unstable();
        let mut k = from;
        for i in from..deps.len() {
            if deps[i] != NONE && (k == from || deps[k - 1] != deps[i]) {
                deps[k] = deps[i];
                k += 1;
            }
        }
        deps.truncate(k);
        dep_start.push(deps.len() as u32);
    }
    let extent = (0..3).map(|k| bbox[1][k] as f64 - bbox[0][k] as f64).fold(0.0, f64::max);
    let inv = if extent > 0.0 { 1.0 / extent } else { 0.0 };
    let key = |j: usize| crate::morton::morton_key(col(j).source_at, bbox[0], inv);
    let mut order = Vec::with_capacity(count);
    let mut indegree = vec![0u32; count];
    let mut dependents: Vec<Vec<u32>> = Vec::new();
    let mut start = 0;
    let mut tris = base_tris.max(1);
    while start < count {
        // The band: until the triangle count has grown BAND_GROWTH-fold.
        let goal = BAND_GROWTH * tris;
        let mut end = start;
        while end < count && (tris < goal || end == start) {
            tris += col(end).removed().len();
            end += 1;
        }
        dependents.clear();
        dependents.resize(end - start, Vec::new());
        let mut ready = std::collections::BinaryHeap::new();
        for j in start..end {
            let inside = deps[dep_start[j] as usize..dep_start[j + 1] as usize].iter().filter(|&&d| d as usize >= start);
            let mut k = 0;
            for &d in inside {
                dependents[d as usize - start].push(j as u32);
                k += 1;
            }
            indegree[j] = k;
            if k == 0 {
                ready.push(std::cmp::Reverse((key(j), j as u32)));
            }
        }
        while let Some(std::cmp::Reverse((_, j))) = ready.pop() {
            order.push(j);
            for &d in &dependents[j as usize - start] {
                indegree[d as usize] -= 1;
                if indegree[d as usize] == 0 {
                    ready.push(std::cmp::Reverse((key(d as usize), d)));
                }
            }
        }
        start = end;
    }
    debug_assert_eq!(order.len(), count);
    order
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
    let base_tri_count = removed_tri.iter().filter(|&&r| !r).count();
    let order = split_order(result, n, tris.len(), base_tri_count, bbox);
    let in_file = || order.iter().map(|&j| &collapses[collapses.len() - 1 - j as usize]);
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
    for c in in_file() {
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
    for c in in_file() {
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
    let splits = in_file()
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
            let bbox = jnd_storage::store::bbox_of(pos.iter().copied());
            let st = crate::stats::mesh_stats(&pos, &tris, bbox);
            assert_eq!((st.boundary_edges, st.non_manifold_edges, st.degenerate_triangles), (0, 0, 0), "after split {k}");
            assert_eq!(st.vertices as i64 - st.edges as i64 + st.triangles as i64, 2, "Euler characteristic after split {k}");
        }
    }

    #[test]
    fn every_prefix_of_an_open_surface_is_manifold_with_one_boundary_loop_count() {
        let t = terrain(2_000);
        let pm = pm_of(&t, SimplifyOptions::default());
        let mut pos = pm.base_positions.clone();
        let mut tris = pm.base_triangles.clone();
        for (k, s) in pm.splits.iter().enumerate() {
            jnd_storage::jpm::apply_split(&mut pos, &mut tris, s);
            let bbox = jnd_storage::store::bbox_of(pos.iter().copied());
            let st = crate::stats::mesh_stats(&pos, &tris, bbox);
            assert_eq!(st.non_manifold_edges, 0, "after split {k}");
            // A disc: χ = 1 throughout.
            assert_eq!(st.vertices as i64 - st.edges as i64 + st.triangles as i64, 1, "Euler characteristic after split {k}");
        }
    }

    #[test]
    fn pages_are_spatially_coherent() {
        let scan = noisy_scan(80_000);
        let pm = pm_of(&scan, SimplifyOptions { target_triangles: 200, ..Default::default() });
        let bytes = pm.to_bytes(8 << 10);
        let r = jnd_storage::jpm::JpmReader::new(&bytes).unwrap();
        let half_diag = jnd_storage::store::bbox_diagonal(pm.bbox) / 2.0;
        let mut radii: Vec<f64> = r.pages.iter().map(|p| p.radius as f64 / half_diag).collect();
        radii.sort_unstable_by(f64::total_cmp);
        let median = radii[radii.len() / 2];
        // Coarse-to-fine order alone gives pages spanning most of the object
        // (about 0.6 here); the spatial order keeps them local.
        assert!(radii.len() > 50 && median < 0.3, "{} pages, median radius {median:.3} of half the diagonal", radii.len());
    }
}
