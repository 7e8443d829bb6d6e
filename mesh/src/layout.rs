//! Stream-layout figures of a triangle order (Isenburg & Lindstrom,
//! "Streaming Meshes", 2005), computed in one pass over the triangles.
//!
//! A vertex is *active* from the triangle that first references it to the
//! triangle that last references it, inclusive. With triangles taken in
//! stream order `t = 0, 1, …`:
//! * **front width** — the most vertices active at once (how many a
//!   streaming consumer must hold);
//! * **front span** — the largest `max − min + 1` over the indices of the
//!   vertices active at once (how far back in the vertex array it reaches);
//! * **vertex span** — the largest `max − min + 1` over the three vertex
//!   indices of one triangle;
//! * **triangle span** — the largest `last − first + 1` triangle positions of
//!   one vertex (how long it stays active);
//! * **ACMR** — vertex-cache misses per triangle for a FIFO cache of
//!   `ACMR_CACHE` entries (0.5 is ideal for large meshes, 3 the worst).
//!
//! Vertices no triangle references are never active. Memory: 12 bytes per
//! vertex plus two heaps of at most the front size.

use serde::Serialize;
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// FIFO vertex cache entries for ACMR.
pub const ACMR_CACHE: usize = 32;

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Layout {
    pub front_width: u64,
    pub front_span: u64,
    pub vertex_span: u64,
    pub triangle_span: u64,
    pub acmr: f64,
}

pub fn layout(n: usize, tris: &[[u32; 3]]) -> Layout {
    let mut first = vec![u32::MAX; n];
    let mut last = vec![0u32; n];
    let mut vertex_span = 0u64;
    for (t, tri) in tris.iter().enumerate() {
        for &v in tri {
            let v = v as usize;
            if first[v] == u32::MAX {
                first[v] = t as u32;
            }
            last[v] = t as u32;
        }
        let hi = tri[0].max(tri[1]).max(tri[2]);
        let lo = tri[0].min(tri[1]).min(tri[2]);
        vertex_span = vertex_span.max((hi - lo) as u64 + 1);
    }
    let triangle_span = (0..n).filter(|&v| first[v] != u32::MAX).map(|v| (last[v] - first[v]) as u64 + 1).max().unwrap_or(0);
    // Sweep: a vertex enters at its first triangle and leaves after its last.
    let mut active = 0u64;
    let mut front_width = 0u64;
    let mut front_span = 0u64;
    let mut max_heap: BinaryHeap<u32> = BinaryHeap::new();
    let mut min_heap: BinaryHeap<Reverse<u32>> = BinaryHeap::new();
    for (t, tri) in tris.iter().enumerate() {
        let t = t as u32;
        for (k, &v) in tri.iter().enumerate() {
            // A vertex repeated in the triangle enters once.
            if first[v as usize] == t && !tri[..k].contains(&v) {
                active += 1;
                max_heap.push(v);
                min_heap.push(Reverse(v));
            }
        }
        front_width = front_width.max(active);
        while let Some(&v) = max_heap.peek() {
            if last[v as usize] < t { max_heap.pop(); } else { break; }
        }
        while let Some(&Reverse(v)) = min_heap.peek() {
            if last[v as usize] < t { min_heap.pop(); } else { break; }
        }
        if let (Some(&hi), Some(&Reverse(lo))) = (max_heap.peek(), min_heap.peek()) {
            front_span = front_span.max((hi - lo) as u64 + 1);
        }
        for (k, &v) in tri.iter().enumerate() {
            if last[v as usize] == t && !tri[..k].contains(&v) {
                active -= 1;
            }
        }
    }
    Layout { front_width, front_span, vertex_span, triangle_span, acmr: acmr_fifo(n, tris, ACMR_CACHE) }
}

/// Average cache misses per triangle of a FIFO cache of `size` entries.
pub fn acmr_fifo(n: usize, tris: &[[u32; 3]], size: usize) -> f64 {
    if tris.is_empty() {
        return 0.0;
    }
    // Time stamp of each vertex's last load; a vertex is cached while fewer
    // than `size` loads happened since.
    let mut loaded_at = vec![u64::MAX; n];
    let mut loads = 0u64;
    for tri in tris {
        for &v in tri {
            let s = loaded_at[v as usize];
            if s == u64::MAX || loads - s > size as u64 {
                loaded_at[v as usize] = loads;
                loads += 1;
            }
        }
    }
    loads as f64 / tris.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strip_figures() {
        // A strip 0-1-2, 1-3-2, 2-3-4 …: every vertex lives three triangles.
        let tris: Vec<[u32; 3]> = (0..8u32).map(|i| [i, i + 1, i + 2]).collect();
        let l = layout(10, &tris);
        assert_eq!(l.vertex_span, 3);
        assert_eq!(l.front_width, 3);
        assert_eq!(l.front_span, 3);
        assert_eq!(l.triangle_span, 3);
        assert!((l.acmr - 10.0 / 8.0).abs() < 1e-12);
    }

    #[test]
    fn reversed_reference_widens_the_front() {
        // Triangle 0 uses vertices 0 and 9; vertex 0 is used again at the end.
        let tris = vec![[0, 9, 1], [1, 2, 3], [3, 4, 5], [5, 6, 0]];
        let l = layout(10, &tris);
        assert_eq!(l.vertex_span, 10);
        assert_eq!(l.triangle_span, 4);
        assert!(l.front_span >= 7);
    }

    #[test]
    fn fifo_cache_evicts() {
        let tris = vec![[0, 1, 2], [3, 4, 5], [0, 1, 2]];
        assert_eq!(acmr_fifo(6, &tris, 3), 3.0);
        assert_eq!(acmr_fifo(6, &tris, 6), 2.0);
    }
}
