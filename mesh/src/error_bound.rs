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
//! Cost: a collapse's check must not visit every sample its star owns
//! (late in a simplification a star owns thousands). A survivor is the image
//! of its old triangle under a map moving every point by at most `moved`
//! (the larger move of the edge's two vertices, barycentric coordinates
//! kept), so a sample within `d` of its owner is within `d + moved` of
//! the new surface; a triangle whose farthest sample cannot raise the
//! largest distance found so far is skipped whole, and so is a sample.
//! The reverse direction only asks the original surface for distances
//! above that largest one (`Grid::closest_or_below`). The result is the
//! same maximum an exhaustive check finds.
//!
//! All coordinates are unit-cube (see `quadric::Normalizer`); the limit is
//! in the same units. Memory: 32 bytes per sample, stored with its owner, 25 samples per
//! triangle plus one per vertex.

use crate::hausdorff::{point_triangle_sq, triangle_samples, Grid};

/// A sample of the original surface and its distance to the current
/// triangle that owns it (exact when that triangle was last changed).
#[derive(Clone, Copy)]
struct Sample {
    p: [f64; 3],
    d: f64,
}

pub struct ErrorBound {
    /// Samples owned by each triangle (input numbering).
    owned: Vec<Vec<Sample>>,
    /// The largest `d` among each triangle's samples.
    farthest: Vec<f64>,
    original: Grid,
    /// Largest allowed distance, unit-cube units.
    pub limit: f64,
}

impl ErrorBound {
    pub fn new(unit: &[[f64; 3]], tris: &[[u32; 3]], limit: f64) -> ErrorBound {
        let mut owned: Vec<Vec<Sample>> = vec![Vec::new(); tris.len()];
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
            owned[f].extend(buf.iter().map(|&p| Sample { p, d: 0.0 }));
        }
        let original = Grid::from_triangles(tris.iter().map(|t| t.map(|v| unit[v as usize])).collect());
        ErrorBound { farthest: vec![0.0; tris.len()], owned, original, limit }
    }

    /// The largest sample distance if triangles `star` become the
    /// `survivors` with geometry `new_tris` (in order), the collapse moving
    /// its two vertices by at most `moved`; `None` if it exceeds the limit.
    pub fn check(&self, star: &[u32], survivors: &[u32], new_tris: &[[[f64; 3]; 3]], moved: f64) -> Option<f64> {
        if new_tris.is_empty() {
            return None;
        }
        let lim2 = self.limit * self.limit;
        let mut worst2: f64 = 0.0;
        // Farthest first: its distance then lets the others be skipped.
        let mut order: Vec<(u32, Option<usize>)> = star.iter().map(|&f| (f, survivors.iter().position(|&x| x == f))).collect();
        order.sort_by(|a, b| self.farthest[b.0 as usize].total_cmp(&self.farthest[a.0 as usize]));
        for (f, own) in order {
            // (Samples of a removed triangle are always tested.)
            let reach = |d: f64| if own.is_some() { let r = d + moved; r * r } else { f64::INFINITY };
            if reach(self.farthest[f as usize]) <= worst2 {
                continue;
            }
            for s in &self.owned[f as usize] {
                if reach(s.d) <= worst2 {
                    continue;
                }
                // Only the largest nearest distance matters: stop at the first
                // triangle no farther than the worst so far; its own first.
                let mut d2 = own.map_or(f64::INFINITY, |i| point_triangle_sq(s.p, new_tris[i]));
                if d2 > worst2 {
                    for t in new_tris {
                        d2 = d2.min(point_triangle_sq(s.p, *t));
                        if d2 <= worst2 {
                            break;
                        }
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
                // Only a distance above the worst so far can change it.
                let d = self.original.closest_or_below(p, worst);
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
            // Taken, not drained: an emptied list would keep its capacity.
            moving.extend(std::mem::take(&mut self.owned[f as usize]));
            self.farthest[f as usize] = 0.0;
        }
        let mut to: Vec<usize> = Vec::with_capacity(moving.len());
        let mut count = vec![0usize; survivors.len()];
        for s in moving.iter_mut() {
            let (best, d2) = new_tris
                .iter()
                .enumerate()
                .map(|(i, t)| (i, point_triangle_sq(s.p, *t)))
                .fold((0, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
            s.d = d2.sqrt();
            to.push(best);
            count[best] += 1;
        }
        // Exactly as large as needed: samples are most of this state.
        for (i, &n) in count.iter().enumerate() {
            self.owned[survivors[i] as usize].reserve_exact(n);
        }
        for (s, best) in moving.into_iter().zip(to) {
            let f = survivors[best] as usize;
            self.farthest[f] = self.farthest[f].max(s.d);
            self.owned[f].push(s);
        }
    }
}
