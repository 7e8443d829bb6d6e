//! The tracked Hausdorff bound of simplification (issue: `--error E`
//! guarantees the symmetric Hausdorff distance stays ≤ E × diagonal).
//!
//! Samples of the original surface — every vertex and the barycentric grid
//! of `hausdorff::SAMPLES_PER_EDGE` steps per edge of every triangle, the
//! same pattern `hausdorff::symmetric` measures with — are each owned by
//! one current triangle. A collapse replaces the triangles around its edge
//! (the *star*) by the surviving ones with the moved vertex; it is allowed
//! only if
//! * forward: every sample owned by the star is within the limit of one of
//!   the new triangles (then it is re-owned by the nearest), and
//! * reverse: every sample of every new triangle (same pattern, corners
//!   included) is within the limit of the original surface (exact
//!   closest-point query through a grid).
//!
//! Triangles outside the star do not change, so by induction every
//! original sample is within the limit of the simplified surface and every
//! sample of the simplified surface is within the limit of the original:
//! the symmetric Hausdorff distance *over these samples* is bounded.
//! What a sample spacing of edge/6 cannot see — a spike narrower than it —
//! is not bounded.
//!
//! All coordinates are unit-cube (see `quadric::Normalizer`); the limit is
//! in the same units. Memory: 24 bytes per sample, 25 samples per
//! triangle plus one per vertex.

use crate::hausdorff::{point_triangle_sq, triangle_samples, Grid};

pub struct ErrorBound {
    samples: Vec<[f64; 3]>,
    /// Samples owned by each triangle (input numbering).
    owned: Vec<Vec<u32>>,
    original: Grid,
    /// Largest allowed distance, unit-cube units.
    pub limit: f64,
}

impl ErrorBound {
    pub fn new(unit: &[[f64; 3]], tris: &[[u32; 3]], limit: f64) -> ErrorBound {
        let mut samples: Vec<[f64; 3]> = Vec::new();
        let mut owned: Vec<Vec<u32>> = vec![Vec::new(); tris.len()];
        let mut vertex_owner = vec![u32::MAX; unit.len()];
        let mut buf = Vec::new();
        for (f, t) in tris.iter().enumerate() {
            buf.clear();
            triangle_samples(t.map(|v| unit[v as usize]), &mut buf);
            for &v in t {
                if vertex_owner[v as usize] == u32::MAX {
                    vertex_owner[v as usize] = f as u32;
                    buf.push(unit[v as usize]);
                }
            }
            for &p in &buf {
                owned[f].push(samples.len() as u32);
                samples.push(p);
            }
        }
        let original = Grid::from_triangles(tris.iter().map(|t| t.map(|v| unit[v as usize])).collect());
        ErrorBound { samples, owned, original, limit }
    }

    /// The largest sample distance if triangles `star` become `new_tris`
    /// (geometry of the survivors, in order), or `None` if it exceeds the limit.
    pub fn check(&self, star: &[u32], new_tris: &[[[f64; 3]; 3]]) -> Option<f64> {
        if new_tris.is_empty() {
            return None;
        }
        let lim2 = self.limit * self.limit;
        let mut worst2: f64 = 0.0;
        for &f in star {
            for &s in &self.owned[f as usize] {
                let p = self.samples[s as usize];
                // Only the largest nearest distance matters: stop at the first
                // triangle no farther than the worst so far.
                let mut d2 = f64::INFINITY;
                for t in new_tris {
                    d2 = d2.min(point_triangle_sq(p, *t));
                    if d2 <= worst2 {
                        break;
                    }
                }
                if d2 > lim2 {
                    return None;
                }
                worst2 = worst2.max(d2);
            }
        }
        let mut worst = worst2.sqrt();
        let mut buf = Vec::new();
        for t in new_tris {
            buf.clear();
            triangle_samples(*t, &mut buf);
            buf.extend_from_slice(t);
            for &p in &buf {
                let d = self.original.closest(p);
                if d > self.limit {
                    return None;
                }
                worst = worst.max(d);
            }
        }
        Some(worst)
    }

    /// After the collapse: hand the star's samples to the nearest survivor.
    /// `survivors` are the surviving triangles' ids, `new_tris` their geometry.
    pub fn commit(&mut self, star: &[u32], survivors: &[u32], new_tris: &[[[f64; 3]; 3]]) {
        let mut moving = Vec::new();
        for &f in star {
            moving.append(&mut self.owned[f as usize]);
        }
        for s in moving {
            let p = self.samples[s as usize];
            let (best, _) = new_tris
                .iter()
                .enumerate()
                .map(|(i, t)| (i, point_triangle_sq(p, *t)))
                .fold((0, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
            self.owned[survivors[best] as usize].push(s);
        }
    }
}
