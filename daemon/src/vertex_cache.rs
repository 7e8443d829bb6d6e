//! Index and vertex order of extracted meshes for the GPU: triangles in
//! vertex-cache order (`meshopt::optimize_vertex_cache`, Forsyth-style), then
//! vertices in first-use order (`meshopt::optimize_vertex_fetch`), so a
//! renderer transforms each vertex about once and fetches memory in order.
//! The mesh is the same: the same triangles (as position triples, corner
//! order and so winding kept), vertices no triangle uses dropped.
//! ACMR (average cache miss ratio, FIFO of 32, `jnd_mesh::layout`) is
//! reported before and after.

use jnd_mesh::layout::{acmr_fifo, ACMR_CACHE};

pub struct Optimized<V> {
    /// Vertices (positions, or positions with attributes) in fetch order.
    pub positions: Vec<V>,
    pub triangles: Vec<[u32; 3]>,
    pub acmr_before: f64,
    pub acmr_after: f64,
}

pub fn optimize<V: Clone + Default>(vertices: &[V], triangles: &[[u32; 3]]) -> Optimized<V> {
    let acmr_before = acmr_fifo(vertices.len(), triangles, ACMR_CACHE);
    let flat: Vec<u32> = triangles.iter().flatten().copied().collect();
    let mut indices = meshopt::optimize_vertex_cache(&flat, vertices.len());
    let mut positions = meshopt::optimize_vertex_fetch(&mut indices, vertices);
    let triangles: Vec<[u32; 3]> = indices.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    let used = triangles.iter().flatten().map(|&v| v as usize + 1).max().unwrap_or(0);
    positions.truncate(used);
    let acmr_after = acmr_fifo(positions.len(), &triangles, ACMR_CACHE);
    Optimized { positions, triangles, acmr_before, acmr_after }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_triangles_fewer_cache_misses() {
        let m = jnd_mesh::generate::noisy_scan(20_000);
        // A scrambled index order, the worst case for a vertex cache.
        let mut tris = m.triangles.clone();
        let n = tris.len();
        for i in 0..n {
            tris.swap(i, (i * 7919 + 13) % n);
        }
        let o = optimize(&m.positions, &tris);
        let key = |p: &[[f32; 3]], t: &[u32; 3]| {
            let c = t.map(|v| p[v as usize].map(f32::to_bits));
            // Rotate so the smallest corner leads: same triangle, same winding.
            let k = (0..3).min_by_key(|&k| c[k]).unwrap();
            [c[k], c[(k + 1) % 3], c[(k + 2) % 3]]
        };
        let mut a: Vec<_> = tris.iter().map(|t| key(&m.positions, t)).collect();
        let mut b: Vec<_> = o.triangles.iter().map(|t| key(&o.positions, t)).collect();
        a.sort_unstable();
        b.sort_unstable();
        assert_eq!(a, b);
        assert!(o.acmr_after < 0.8 && o.acmr_after < o.acmr_before / 2.0, "{} → {}", o.acmr_before, o.acmr_after);
    }
}
