//! Synthetic meshes with known structure, for tests and benchmarks
//! (`jnd gen`). Every generator is deterministic and returns a closed or
//! simply bounded manifold whose triangle count is as close to the request as
//! its grid allows.
//!
//! * `sphere` — latitude/longitude sphere of radius 1 (closed, genus 0);
//! * `torus` — radii 1 and 0.3 (closed, genus 1);
//! * `terrain` — height field over [0, 1]², fractal sum of sines, one boundary;
//! * `noisy_scan` — subdivided icosahedron (20·4^k triangles), radially
//!   displaced by smooth bumps plus 0.2 % uniform jitter like scanner noise.

use std::f64::consts::PI;

pub struct GeneratedMesh {
    pub positions: Vec<[f32; 3]>,
    pub triangles: Vec<[u32; 3]>,
}

/// splitmix64: a deterministic hash for noise.
fn hash(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9e3779b97f4a7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58476d1ce4e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d049bb133111eb);
    x ^ (x >> 31)
}

fn unit(x: u64) -> f64 {
    (hash(x) >> 11) as f64 / (1u64 << 53) as f64
}

/// Quads of a `w × h` vertex grid, split into two triangles each; `wrap_u`
/// joins the last column to the first, `wrap_v` the last row to the first.
fn grid_triangles(w: usize, h: usize, wrap_u: bool, wrap_v: bool) -> Vec<[u32; 3]> {
    let cols = if wrap_u { w } else { w - 1 };
    let rows = if wrap_v { h } else { h - 1 };
    let mut t = Vec::with_capacity(2 * cols * rows);
    for y in 0..rows {
        for x in 0..cols {
            let (x1, y1) = ((x + 1) % w, (y + 1) % h);
            let a = (y * w + x) as u32;
            let b = (y * w + x1) as u32;
            let c = (y1 * w + x) as u32;
            let d = (y1 * w + x1) as u32;
            t.push([a, b, d]);
            t.push([a, d, c]);
        }
    }
    t
}

pub fn torus(triangles: usize) -> GeneratedMesh {
    // 2·u·v triangles with u = 3v (the tube is a third of the ring).
    let v = ((triangles as f64 / 6.0).sqrt().round() as usize).max(3);
    let u = (triangles / (2 * v)).max(3);
    let mut positions = Vec::with_capacity(u * v);
    for j in 0..v {
        let phi = 2.0 * PI * j as f64 / v as f64;
        for i in 0..u {
            let th = 2.0 * PI * i as f64 / u as f64;
            let r = 1.0 + 0.3 * phi.cos();
            positions.push([(r * th.cos()) as f32, (r * th.sin()) as f32, (0.3 * phi.sin()) as f32]);
        }
    }
    GeneratedMesh { positions, triangles: grid_triangles(u, v, true, true) }
}

pub fn sphere(triangles: usize) -> GeneratedMesh {
    // 2·c·(r − 1) triangles with c = 2r longitudes and r − 1 rings of quads.
    let r = (((triangles as f64) / 4.0).sqrt().round() as usize).max(3);
    let c = 2 * r;
    let mut positions = vec![[0.0, 0.0, 1.0]];
    for ring in 1..r {
        let th = PI * ring as f64 / r as f64;
        for k in 0..c {
            let ph = 2.0 * PI * k as f64 / c as f64;
            positions.push([(th.sin() * ph.cos()) as f32, (th.sin() * ph.sin()) as f32, th.cos() as f32]);
        }
    }
    positions.push([0.0, 0.0, -1.0]);
    let south = positions.len() as u32 - 1;
    let at = |ring: usize, k: usize| (1 + (ring - 1) * c + k % c) as u32;
    let mut t = Vec::new();
    for k in 0..c {
        t.push([0, at(1, k), at(1, k + 1)]);
    }
    for ring in 1..r - 1 {
        for k in 0..c {
            let (a, b, cc, d) = (at(ring, k), at(ring, k + 1), at(ring + 1, k), at(ring + 1, k + 1));
            t.push([a, cc, d]);
            t.push([a, d, b]);
        }
    }
    for k in 0..c {
        t.push([at(r - 1, k), south, at(r - 1, k + 1)]);
    }
    GeneratedMesh { positions, triangles: t }
}

pub fn terrain(triangles: usize) -> GeneratedMesh {
    let side = (((triangles as f64) / 2.0).sqrt().round() as usize + 1).max(2);
    let mut positions = Vec::with_capacity(side * side);
    for y in 0..side {
        for x in 0..side {
            let (u, v) = (x as f64 / (side - 1) as f64, y as f64 / (side - 1) as f64);
            let mut h = 0.0;
            let mut amp = 0.08;
            let mut freq = 2.0;
            for octave in 0..6u64 {
                let ph = unit(octave) * 2.0 * PI;
                h += amp * ((freq * u * 2.0 * PI + ph).sin() * (freq * v * 2.0 * PI + 1.3 * ph).cos());
                amp *= 0.5;
                freq *= 2.03;
            }
            positions.push([u as f32, v as f32, h as f32]);
        }
    }
    GeneratedMesh { positions, triangles: grid_triangles(side, side, false, false) }
}

pub fn noisy_scan(triangles: usize) -> GeneratedMesh {
    // Subdivision level with 20·4^k closest to the request.
    let mut k = 0;
    while 20 * 4usize.pow(k + 1) <= triangles.max(20) * 2 && k < 12 {
        if (20 * 4usize.pow(k + 1)).abs_diff(triangles) < (20 * 4usize.pow(k)).abs_diff(triangles) {
            k += 1;
        } else {
            break;
        }
    }
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let mut pos: Vec<[f64; 3]> = vec![
        [-1.0, t, 0.0], [1.0, t, 0.0], [-1.0, -t, 0.0], [1.0, -t, 0.0],
        [0.0, -1.0, t], [0.0, 1.0, t], [0.0, -1.0, -t], [0.0, 1.0, -t],
        [t, 0.0, -1.0], [t, 0.0, 1.0], [-t, 0.0, -1.0], [-t, 0.0, 1.0],
    ];
    let mut tris: Vec<[u32; 3]> = vec![
        [0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8],
        [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1],
    ];
    for _ in 0..k {
        let mut mid = rustc_hash::FxHashMap::<(u32, u32), u32>::default();
        let mut next = Vec::with_capacity(tris.len() * 4);
        for tri in &tris {
            let mut m = [0u32; 3];
            for e in 0..3 {
                let (a, b) = (tri[e], tri[(e + 1) % 3]);
                let key = (a.min(b), a.max(b));
                m[e] = *mid.entry(key).or_insert_with(|| {
                    let (pa, pb) = (pos[a as usize], pos[b as usize]);
                    pos.push([(pa[0] + pb[0]) / 2.0, (pa[1] + pb[1]) / 2.0, (pa[2] + pb[2]) / 2.0]);
                    pos.len() as u32 - 1
                });
            }
            next.push([tri[0], m[0], m[2]]);
            next.push([tri[1], m[1], m[0]]);
            next.push([tri[2], m[2], m[1]]);
            next.push([m[0], m[1], m[2]]);
        }
        tris = next;
    }
    let positions = pos
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let l = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            let d = [p[0] / l, p[1] / l, p[2] / l];
            let bumps = 0.1 * (3.0 * d[0]).sin() * (4.0 * d[1]).cos() + 0.05 * (7.0 * d[2] + 1.0).sin();
            let jitter = 0.002 * (unit(i as u64) - 0.5);
            let r = 1.0 + bumps + jitter;
            [(d[0] * r) as f32, (d[1] * r) as f32, (d[2] * r) as f32]
        })
        .collect();
    GeneratedMesh { positions, triangles: tris }
}

/// Generator by name, as `jnd gen KIND` spells it.
pub fn generate(kind: &str, triangles: usize) -> Option<GeneratedMesh> {
    Some(match kind {
        "sphere" => sphere(triangles),
        "torus" => torus(triangles),
        "terrain" => terrain(triangles),
        "noisy-scan" => noisy_scan(triangles),
        _ => return None,
    })
}

pub const KINDS: [&str; 4] = ["sphere", "torus", "terrain", "noisy-scan"];

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stats::mesh_stats;

    fn check_closed(m: &GeneratedMesh) {
        let bbox = jnd_storage::store::bbox_of(m.positions.iter().copied());
        let s = mesh_stats(&m.positions, &m.triangles, bbox);
        assert_eq!(s.boundary_edges, 0);
        assert_eq!(s.non_manifold_edges, 0);
        assert_eq!(s.degenerate_triangles, 0);
        assert_eq!(s.components, 1);
    }

    #[test]
    fn generators_hit_their_counts_and_topology() {
        let t = torus(10_000);
        assert!(t.triangles.len().abs_diff(10_000) < 300);
        check_closed(&t);
        // Euler characteristic of a torus is 0.
        assert_eq!(t.positions.len() as i64 - 3 * t.triangles.len() as i64 / 2 + t.triangles.len() as i64, 0);
        let s = sphere(10_000);
        check_closed(&s);
        assert!(s.triangles.len().abs_diff(10_000) < 500);
        let n = noisy_scan(5_000);
        check_closed(&n);
        assert_eq!(n.triangles.len(), 5_120);
        let g = terrain(20_000);
        assert!(g.triangles.len().abs_diff(20_000) < 600);
    }
}
