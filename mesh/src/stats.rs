//! Mesh statistics: counts, bounds, connected components, and the defects a
//! scan typically has (non-manifold and boundary edges, degenerate and
//! duplicate triangles, isolated vertices), and [`triangle_shapes`], a form
//! of a mesh free of its numbering for comparing two.
//!
//! Degenerate means zero area up to rounding: `|(b−a)×(c−a)| ≤ 1e-12 · d²`
//! with `d` the bounding-box diagonal (the epsilon scales with the data).
//! Edges are counted by sorting the `3T` undirected edge keys (8 bytes each).

use rayon::prelude::*;
use serde::Serialize;

use crate::graph::Graph;

#[derive(Debug, Clone, Default, Serialize)]
pub struct MeshStats {
    pub vertices: u64,
    pub triangles: u64,
    pub components: u64,
    pub bbox: [[f32; 3]; 2],
    /// Bounding-box diagonal, object units.
    pub diagonal: f64,
    pub edges: u64,
    pub boundary_edges: u64,
    /// Edges shared by more than two triangles.
    pub non_manifold_edges: u64,
    pub degenerate_triangles: u64,
    /// Triangles with the same three vertices as an earlier one (any order).
    pub duplicate_triangles: u64,
    /// Vertices no triangle references.
    pub isolated_vertices: u64,
}

pub fn mesh_stats(positions: &[[f32; 3]], tris: &[[u32; 3]], bbox: [[f32; 3]; 2]) -> MeshStats {
    let n = positions.len();
    let diagonal = jnd_storage::store::bbox_diagonal(bbox);
    let eps = 1e-12 * diagonal * diagonal;
    let degenerate = tris
        .par_iter()
        .filter(|t| {
            let p = t.map(|v| positions[v as usize].map(|c| c as f64));
            let u = [p[1][0] - p[0][0], p[1][1] - p[0][1], p[1][2] - p[0][2]];
            let w = [p[2][0] - p[0][0], p[2][1] - p[0][1], p[2][2] - p[0][2]];
            let c = [u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]];
            (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt() <= eps || t[0] == t[1] || t[1] == t[2] || t[0] == t[2]
        })
        .count() as u64;
    let mut keys: Vec<u64> = tris
        .par_iter()
        .flat_map_iter(|t| (0..3).map(move |k| {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            (a.min(b) as u64) << 32 | a.max(b) as u64
        }))
        .collect();
    keys.par_sort_unstable();
    let (mut edges, mut boundary, mut nonmanifold) = (0u64, 0u64, 0u64);
    let mut i = 0;
    while i < keys.len() {
        let mut j = i + 1;
        while j < keys.len() && keys[j] == keys[i] {
            j += 1;
        }
        edges += 1;
        match j - i {
            1 => boundary += 1,
            2 => {}
            _ => nonmanifold += 1,
        }
        i = j;
    }
    drop(keys);
    let mut sorted: Vec<[u32; 3]> = tris
        .par_iter()
        .map(|t| {
            let mut s = *t;
            s.sort_unstable();
            s
        })
        .collect();
    sorted.par_sort_unstable();
    let duplicates = sorted.windows(2).filter(|w| w[0] == w[1]).count() as u64;
    drop(sorted);
    let mut used = vec![false; n];
    for t in tris {
        for &v in t {
            used[v as usize] = true;
        }
    }
    let isolated = used.iter().filter(|u| !**u).count() as u64;
    let g = Graph::from_triangles(n, tris);
    let (_, components) = g.components();
    MeshStats {
        vertices: n as u64,
        triangles: tris.len() as u64,
        // Isolated vertices are not components of the surface.
        components: components as u64 - isolated,
        bbox,
        diagonal,
        edges,
        boundary_edges: boundary,
        non_manifold_edges: nonmanifold,
        degenerate_triangles: degenerate,
        duplicate_triangles: duplicates,
        isolated_vertices: isolated,
    }
}

/// A mesh's triangles as their corner positions' bits, each rotated so its
/// smallest corner leads (orientation kept), sorted: two meshes that differ
/// only in numbering give the same list.
pub fn triangle_shapes(pos: &[[f32; 3]], tris: &[[u32; 3]]) -> Vec<[[u32; 3]; 3]> {
    let mut out: Vec<[[u32; 3]; 3]> = tris
        .iter()
        .map(|t| {
            let mut c = t.map(|v| pos[v as usize].map(f32::to_bits));
            let k = (0..3).min_by_key(|&k| c[k]).unwrap_or(0);
            c.rotate_left(k);
            c
        })
        .collect();
    out.sort_unstable();
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tetrahedron_and_defects() {
        let p = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [5.0, 5.0, 5.0], [2.0, 0.0, 0.0]];
        let mut t = vec![[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]];
        let s = mesh_stats(&p, &t, [[0.0; 3], [5.0; 3]]);
        assert_eq!((s.edges, s.boundary_edges, s.non_manifold_edges), (6, 0, 0));
        assert_eq!((s.components, s.isolated_vertices, s.degenerate_triangles), (1, 2, 0));
        t.push([0, 1, 5]); // collinear: degenerate, and edge 0-1 now has three triangles
        t.push([2, 1, 0]); // duplicate of the first
        let s = mesh_stats(&p, &t, [[0.0; 3], [5.0; 3]]);
        assert_eq!(s.degenerate_triangles, 1);
        assert_eq!(s.duplicate_triangles, 1);
        assert_eq!(s.non_manifold_edges, 3); // 0-1 (four triangles), 1-2 and 0-2 (three each)
        assert_eq!(s.isolated_vertices, 1);
    }
}
