//! Measured Hausdorff distance between two triangle meshes, by dense
//! sampling (the independent check of simplification error).
//!
//! `A → B`: the largest distance from a sample of A to the closest point of
//! B's triangles. Samples of A: every vertex, and every triangle's
//! barycentric grid of `SAMPLES_PER_EDGE` steps per edge, edges included,
//! corners excluded ((n+1)(n+2)/2 − 3 = 25 points per triangle for n = 6). The symmetric distance is
//! the larger of both directions; mean and RMS are over the samples of both.
//! Closest points are found through a uniform grid over B's triangle
//! bounding boxes, searched in growing shells until the best distance found
//! is smaller than the next shell's distance, so the result is exact for the
//! samples taken. Guarantee: a deviation narrower than the sample spacing
//! (edge length / `SAMPLES_PER_EDGE`) can be missed.

use crate::vec3::{dot, sub};
use rayon::prelude::*;

pub const SAMPLES_PER_EDGE: usize = 6;

#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct Distance {
    pub max: f64,
    pub mean: f64,
    pub rms: f64,
    pub samples: u64,
}


/// Squared distance from `p` to triangle `t` (Ericson, Real-Time Collision
/// Detection, §5.1.5).
pub fn point_triangle_sq(p: [f64; 3], t: [[f64; 3]; 3]) -> f64 {
    point_triangle_closest(p, t).1
}

/// The closest point of triangle `t` to `p` as barycentric weights of its
/// corners, and the squared distance (Ericson §5.1.5).
pub fn point_triangle_closest(p: [f64; 3], t: [[f64; 3]; 3]) -> ([f64; 3], f64) {
    let (a, b, c) = (t[0], t[1], t[2]);
    let ab = sub(b, a);
    let ac = sub(c, a);
    let ap = sub(p, a);
    let d1 = dot(ab, ap);
    let d2 = dot(ac, ap);
    let at = |w: [f64; 3]| {
        let q = [0, 1, 2].map(|k| w[0] * a[k] + w[1] * b[k] + w[2] * c[k]);
        let d = sub(p, q);
        (w, dot(d, d))
    };
    if d1 <= 0.0 && d2 <= 0.0 {
        return at([1.0, 0.0, 0.0]);
    }
    let bp = sub(p, b);
    let d3 = dot(ab, bp);
    let d4 = dot(ac, bp);
    if d3 >= 0.0 && d4 <= d3 {
        return at([0.0, 1.0, 0.0]);
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return at([1.0 - v, v, 0.0]);
    }
    let cp = sub(p, c);
    let d5 = dot(ab, cp);
    let d6 = dot(ac, cp);
    if d6 >= 0.0 && d5 <= d6 {
        return at([0.0, 0.0, 1.0]);
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return at([1.0 - w, 0.0, w]);
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return at([0.0, 1.0 - w, w]);
    }
    let denom = 1.0 / (va + vb + vc);
    let v = vb * denom;
    let w = vc * denom;
    at([1.0 - v - w, v, w])
}

/// Triangles of one mesh in a uniform grid of their bounding boxes.
pub struct Grid {
    lo: [f64; 3],
    cell: f64,
    dims: [usize; 3],
    start: Vec<u32>,
    items: Vec<u32>,
    tris: Vec<[[f64; 3]; 3]>,
}

impl Grid {
    pub fn new(pos: &[[f32; 3]], tris: &[[u32; 3]]) -> Grid {
        Grid::from_triangles(tris.iter().map(|t| t.map(|v| pos[v as usize].map(|c| c as f64))).collect())
    }

    pub fn from_triangles(tris: Vec<[[f64; 3]; 3]>) -> Grid {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for t in &tris {
            for p in t {
                for k in 0..3 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k]);
                }
            }
        }
        let ext = (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max).max(1e-30);
        // About two triangles per cell along the longest side's scale.
        let cells_long = ((tris.len() as f64).cbrt() * 2.0).clamp(1.0, 256.0);
        let cell = ext / cells_long;
        let dims = [0, 1, 2].map(|k| (((hi[k] - lo[k]) / cell).floor() as usize + 1).min(512));
        let idx = |p: [f64; 3], k: usize| (((p[k] - lo[k]) / cell).floor().max(0.0) as usize).min(dims[k] - 1);
        let ncell = dims[0] * dims[1] * dims[2];
        let mut count = vec![0u32; ncell + 1];
        let ranges: Vec<[[usize; 2]; 3]> = tris
            .iter()
            .map(|t| [0, 1, 2].map(|k| {
                let a = t.iter().map(|p| idx(*p, k)).min().unwrap_or(0);
                let b = t.iter().map(|p| idx(*p, k)).max().unwrap_or(0);
                [a, b]
            }))
            .collect();
        let cell_of = |x: usize, y: usize, z: usize| (z * dims[1] + y) * dims[0] + x;
        for r in &ranges {
            for z in r[2][0]..=r[2][1] {
                for y in r[1][0]..=r[1][1] {
                    for x in r[0][0]..=r[0][1] {
                        count[cell_of(x, y, z) + 1] += 1;
                    }
                }
            }
        }
        for i in 0..ncell {
            count[i + 1] += count[i];
        }
        let mut fill = count.clone();
        let mut items = vec![0u32; count[ncell] as usize];
        for (t, r) in ranges.iter().enumerate() {
            for z in r[2][0]..=r[2][1] {
                for y in r[1][0]..=r[1][1] {
                    for x in r[0][0]..=r[0][1] {
                        let c = cell_of(x, y, z);
                        items[fill[c] as usize] = t as u32;
                        fill[c] += 1;
                    }
                }
            }
        }
        Grid { lo, cell, dims, start: count, items, tris }
    }

    /// Distance from `p` to the closest triangle.
    pub fn closest(&self, p: [f64; 3]) -> f64 {
        self.closest_or_below(p, 0.0)
    }

    /// [`Grid::closest`], except that the search may stop at any triangle
    /// within `floor`, returning that (smaller or equal) distance: for a
    /// caller that only needs the distance when it exceeds `floor`.
    pub fn closest_or_below(&self, p: [f64; 3], floor: f64) -> f64 {
        let floor_sq = floor * floor;
        let c = [0, 1, 2].map(|k| ((p[k] - self.lo[k]) / self.cell).floor() as i64);
        let mut best = f64::INFINITY;
        let max_r = self.dims.iter().copied().max().unwrap_or(1) as i64 + 1;
        // Distance from p to the nearest wall of its own cell.
        let wall = (0..3)
            .map(|k| {
                let lo = self.lo[k] + c[k] as f64 * self.cell;
                (p[k] - lo).min(lo + self.cell - p[k]).max(0.0)
            })
            .fold(f64::INFINITY, f64::min);
        for r in 0..=max_r {
            // Cells not searched yet lie beyond shell r − 1: at least
            // `wall + (r − 1)·cell` away. Stop once the best is closer.
            if r > 0 && best.sqrt() <= wall + (r - 1) as f64 * self.cell {
                break;
            }
            for z in c[2] - r..=c[2] + r {
                for y in c[1] - r..=c[1] + r {
                    for x in c[0] - r..=c[0] + r {
                        let on_shell = (x - c[0]).abs() == r || (y - c[1]).abs() == r || (z - c[2]).abs() == r;
                        if !on_shell || x < 0 || y < 0 || z < 0 {
                            continue;
                        }
                        let (x, y, z) = (x as usize, y as usize, z as usize);
                        if x >= self.dims[0] || y >= self.dims[1] || z >= self.dims[2] {
                            continue;
                        }
                        let cell = (z * self.dims[1] + y) * self.dims[0] + x;
                        for &t in &self.items[self.start[cell] as usize..self.start[cell + 1] as usize] {
                            best = best.min(point_triangle_sq(p, self.tris[t as usize]));
                            if best <= floor_sq {
                                return best.sqrt();
                            }
                        }
                    }
                }
            }
        }
        best.sqrt()
    }
}

/// The interior samples of one triangle: its barycentric grid of
/// `SAMPLES_PER_EDGE` steps per edge, corners excluded (they are vertex
/// samples). The same pattern serves measurement and tracking, so a bound
/// tracked on it holds for the measurement.
pub fn triangle_samples(p: [[f64; 3]; 3], out: &mut Vec<[f64; 3]>) {
    triangle_samples_with(p, SAMPLES_PER_EDGE, out)
}

/// The same grid with `n` steps per edge.
pub fn triangle_samples_with(p: [[f64; 3]; 3], n: usize, out: &mut Vec<[f64; 3]>) {
    for i in 0..n {
        for j in 0..=n - i {
            let k = n - i - j;
            if (i == n) as u8 + (j == n) as u8 + (k == n) as u8 == 1 {
                continue; // a corner
            }
            let (u, v) = (i as f64 / n as f64, j as f64 / n as f64);
            let w = 1.0 - u - v;
            out.push([0, 1, 2].map(|c| w * p[0][c] + u * p[1][c] + v * p[2][c]));
        }
    }
}

/// Triangles per chunk of samples: the samples of one chunk are all that is
/// held at a time.
const CHUNK_TRIANGLES: usize = 1 << 16;

/// Running max / sum / sum of squares over distances.
#[derive(Default)]
struct Accumulator {
    max: f64,
    sum: f64,
    sum_sq: f64,
    n: u64,
}

impl Accumulator {
    fn add_all(&mut self, grid: &Grid, pts: &[[f64; 3]]) {
        let (max, sum, sum_sq) = pts
            .par_iter()
            .map(|&p| { let d = grid.closest(p); (d, d, d * d) })
            .reduce(|| (0.0, 0.0, 0.0), |a, b| (a.0.max(b.0), a.1 + b.1, a.2 + b.2));
        self.max = self.max.max(max);
        self.sum += sum;
        self.sum_sq += sum_sq;
        self.n += pts.len() as u64;
    }

    fn distance(&self) -> Distance {
        let n = self.n.max(1) as f64;
        Distance { max: self.max, mean: self.sum / n, rms: (self.sum_sq / n).sqrt(), samples: self.n }
    }
}

/// One-sided distance from samples of (pa, ta) to the surface (pb, tb):
/// every vertex a triangle uses, and the barycentric grid of `per_edge`
/// steps per triangle edge (≥ 1; 1 samples the vertices only). Samples are made and measured a chunk of
/// triangles at a time, so memory stays bounded on any mesh.
pub fn one_sided_with(pa: &[[f32; 3]], ta: &[[u32; 3]], pb: &[[f32; 3]], tb: &[[u32; 3]], per_edge: usize) -> Distance {
    let grid = Grid::new(pb, tb);
    let mut acc = Accumulator::default();
    // Only vertices that a triangle uses are samples.
    let mut used = vec![false; pa.len()];
    for t in ta {
        for &v in t {
            used[v as usize] = true;
        }
    }
    let verts: Vec<[f64; 3]> = pa.iter().zip(&used).filter(|(_, &u)| u).map(|(p, _)| p.map(|c| c as f64)).collect();
    acc.add_all(&grid, &verts);
    drop(verts);
    let mut pts = Vec::new();
    for chunk in ta.chunks(CHUNK_TRIANGLES) {
        pts.clear();
        for t in chunk {
            triangle_samples_with(t.map(|v| pa[v as usize].map(|c| c as f64)), per_edge.max(1), &mut pts);
        }
        acc.add_all(&grid, &pts);
    }
    acc.distance()
}

/// Symmetric distance: the larger maximum, and mean / RMS over both sample sets.
pub fn symmetric(pa: &[[f32; 3]], ta: &[[u32; 3]], pb: &[[f32; 3]], tb: &[[u32; 3]]) -> Distance {
    symmetric_with(pa, ta, pb, tb, SAMPLES_PER_EDGE)
}

/// [`symmetric`] with `per_edge` grid steps per triangle edge.
pub fn symmetric_with(pa: &[[f32; 3]], ta: &[[u32; 3]], pb: &[[f32; 3]], tb: &[[u32; 3]], per_edge: usize) -> Distance {
    let ab = one_sided_with(pa, ta, pb, tb, per_edge);
    let ba = one_sided_with(pb, tb, pa, ta, per_edge);
    let n = (ab.samples + ba.samples).max(1) as f64;
    Distance {
        max: ab.max.max(ba.max),
        mean: (ab.mean * ab.samples as f64 + ba.mean * ba.samples as f64) / n,
        rms: ((ab.rms.powi(2) * ab.samples as f64 + ba.rms.powi(2) * ba.samples as f64) / n).sqrt(),
        samples: ab.samples + ba.samples,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn point_triangle_regions() {
        let t = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        assert!((point_triangle_sq([0.2, 0.2, 1.0], t) - 1.0).abs() < 1e-12);
        assert!((point_triangle_sq([-1.0, -1.0, 0.0], t) - 2.0).abs() < 1e-12);
        assert!((point_triangle_sq([1.0, 1.0, 0.0], t) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn offset_plane_is_at_its_offset_and_grid_search_matches_brute_force() {
        // A flat grid and the same grid lifted by 0.25: every sample is 0.25 away.
        let m = crate::generate::terrain(800);
        let flat: Vec<[f32; 3]> = m.positions.iter().map(|p| [p[0], p[1], 0.0]).collect();
        let lifted: Vec<[f32; 3]> = m.positions.iter().map(|p| [p[0], p[1], 0.25]).collect();
        let d = symmetric(&flat, &m.triangles, &lifted, &m.triangles);
        assert!((d.max - 0.25).abs() < 1e-6 && (d.mean - 0.25).abs() < 1e-6 && (d.rms - 0.25).abs() < 1e-6, "{d:?}");
        let s = crate::generate::noisy_scan(320);
        let g = Grid::new(&s.positions, &s.triangles);
        for i in 0..200 {
            let p = [((i * 37) % 100) as f64 / 40.0 - 1.25, ((i * 91) % 100) as f64 / 40.0 - 1.25, ((i * 53) % 100) as f64 / 40.0 - 1.25];
            let brute = g.tris.iter().map(|t| point_triangle_sq(p, *t)).fold(f64::INFINITY, f64::min).sqrt();
            assert!((g.closest(p) - brute).abs() < 1e-12, "point {p:?}");
        }
    }
}
