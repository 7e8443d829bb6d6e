//! Spectral mesh sequencing: the Fiedler vector of the vertex-adjacency graph.
//!
//! Sources: Isenburg & Lindstrom, "Streaming Meshes" (Vis 2005), which orders
//! vertices by the Fiedler vector (Juvan & Mohar's spectral sequencing);
//! Menzel 2011, ch. 10 §3.1, which sorts the mesh this way before out-of-core
//! simplification; Barnard & Simon, "A fast multilevel implementation of
//! recursive spectral bisection" (1993) for the multilevel scheme; Knyazev,
//! "Toward the optimal preconditioned eigensolver: LOBPCG" (2001).
//!
//! The Fiedler vector is the eigenvector of the second-smallest eigenvalue of
//! the graph Laplacian `L = D − W` of a connected graph. Multilevel solve:
//! 1. coarsen by heavy-edge matching until at most `coarse_size` vertices
//!    remain; the coarse Laplacian `Pᵀ L P` (summed edge weights) with mass
//!    matrix `M = Pᵀ P` (cluster sizes) is the exact Galerkin restriction for
//!    piecewise-constant prolongation `P`, so each level solves
//!    `L x = λ M x` with `x ⊥_M 1`;
//! 2. solve the coarsest level densely (`faer` self-adjoint eigensolver on
//!    `M^{-1/2} L M^{-1/2}`);
//! 3. prolong to each finer level and smooth with single-vector LOBPCG
//!    (Jacobi preconditioner, `M`-orthogonal deflation of the constant
//!    vector) until the relative residual `‖Lx − λMx‖ / (λ‖x‖_M)` falls below
//!    `tolerance` or `max_iterations` is spent.
//!
//! All arithmetic is f64; reductions use fixed-size chunks summed in order, so
//! the result is the same for any thread count (byte-identical stores).

use faer::{Mat, Side};
use rayon::prelude::*;

use crate::graph::{group_by_key, Graph};

/// Parallel reductions split vectors into chunks of this many entries.
const REDUCE_CHUNK: usize = 1 << 14;

#[derive(Debug, Clone, Copy)]
pub struct SpectralOptions {
    /// Levels at or below this many vertices are solved densely.
    pub coarse_size: usize,
    /// LOBPCG iterations allowed per level.
    pub max_iterations: usize,
    /// Relative residual at which a level counts as converged.
    pub tolerance: f64,
}

impl Default for SpectralOptions {
    fn default() -> Self {
        SpectralOptions { coarse_size: 128, max_iterations: 40, tolerance: 1e-3 }
    }
}

/// What the solver did, for benchmarks and tests.
#[derive(Debug, Clone, Default)]
pub struct SpectralReport {
    pub levels: usize,
    pub coarsest_vertices: usize,
    /// LOBPCG iterations summed over the levels.
    pub iterations: usize,
    /// Generalized Rayleigh quotient `xᵀLx / xᵀMx` of the returned vector.
    pub eigenvalue: f64,
    /// Relative residual on the finest level.
    pub residual: f64,
}

fn dot_m(a: &[f64], b: &[f64], m: &[f64]) -> f64 {
    let parts: Vec<f64> = a
        .par_chunks(REDUCE_CHUNK)
        .zip(b.par_chunks(REDUCE_CHUNK))
        .zip(m.par_chunks(REDUCE_CHUNK))
        .map(|((a, b), m)| a.iter().zip(b).zip(m).map(|((x, y), w)| x * y * w).sum::<f64>())
        .collect();
    parts.iter().sum()
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    let parts: Vec<f64> = a
        .par_chunks(REDUCE_CHUNK)
        .zip(b.par_chunks(REDUCE_CHUNK))
        .map(|(a, b)| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>())
        .collect();
    parts.iter().sum()
}

/// `y += s * x`
fn axpy(s: f64, x: &[f64], y: &mut [f64]) {
    y.par_iter_mut().zip(x.par_iter()).with_min_len(4096).for_each(|(y, x)| *y += s * x);
}

fn scale(s: f64, x: &mut [f64]) {
    x.par_iter_mut().with_min_len(4096).for_each(|x| *x *= s);
}

/// Remove the `M`-weighted mean: make `x ⊥_M 1`.
fn deflate(x: &mut [f64], m: &[f64], total_mass: f64) {
    let ones_dot: f64 = {
        let parts: Vec<f64> = x
            .par_chunks(REDUCE_CHUNK)
            .zip(m.par_chunks(REDUCE_CHUNK))
            .map(|(x, m)| x.iter().zip(m).map(|(a, b)| a * b).sum::<f64>())
            .collect();
        parts.iter().sum()
    };
    let mean = ones_dot / total_mass;
    x.par_iter_mut().with_min_len(4096).for_each(|v| *v -= mean);
}

/// Dense generalized solve for small graphs.
fn dense_fiedler(g: &Graph) -> Vec<f64> {
    let n = g.len();
    if n <= 1 {
        return vec![0.0; n];
    }
    let deg = g.degrees();
    let s: Vec<f64> = g.mass.iter().map(|m| 1.0 / m.sqrt()).collect();
    let mut a = Mat::<f64>::zeros(n, n);
    for v in 0..n {
        a[(v, v)] = deg[v] * s[v] * s[v];
        for (&u, &w) in g.neighbors(v).iter().zip(g.weights(v)) {
            a[(v, u as usize)] = -w * s[v] * s[u as usize];
        }
    }
    match a.self_adjoint_eigen(Side::Lower) {
        Ok(e) => (0..n).map(|i| e.U()[(i, 1)] * s[i]).collect(),
        // The solver did not converge (never seen on Laplacians): fall back
        // to the vertex index, which LOBPCG then refines.
        Err(_) => (0..n).map(|i| i as f64).collect(),
    }
}

/// Smallest eigenvalue and eigenvector of a symmetric 3×3 (or smaller) matrix
/// by cyclic Jacobi rotations.
fn small_min_eigen(a: &mut [[f64; 3]; 3], k: usize) -> (f64, [f64; 3]) {
    let mut v = [[0.0; 3]; 3];
    for i in 0..3 {
        v[i][i] = 1.0;
    }
    for _sweep in 0..50 {
        let off: f64 = (0..k).flat_map(|i| (0..k).filter(move |&j| j != i).map(move |j| (i, j))).map(|(i, j)| a[i][j] * a[i][j]).sum();
        if off < 1e-30 {
            break;
        }
        for p in 0..k {
            for q in p + 1..k {
                if a[p][q].abs() < 1e-300 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for r in 0..k {
                    let (arp, arq) = (a[r][p], a[r][q]);
                    a[r][p] = c * arp - s * arq;
                    a[r][q] = s * arp + c * arq;
                }
                for r in 0..k {
                    let (apr, aqr) = (a[p][r], a[q][r]);
                    a[p][r] = c * apr - s * aqr;
                    a[q][r] = s * apr + c * aqr;
                }
                for r in 0..k {
                    let (vrp, vrq) = (v[r][p], v[r][q]);
                    v[r][p] = c * vrp - s * vrq;
                    v[r][q] = s * vrp + c * vrq;
                }
            }
        }
    }
    let mut best = 0;
    for i in 1..k {
        if a[i][i] < a[best][best] {
            best = i;
        }
    }
    (a[best][best], [v[0][best], v[1][best], v[2][best]])
}

/// Refine `x` towards the Fiedler vector of `g`; returns (λ, residual, iterations).
pub fn lobpcg(g: &Graph, x: &mut Vec<f64>, max_iterations: usize, tolerance: f64) -> (f64, f64, usize) {
    let n = g.len();
    let m = &g.mass;
    let total_mass: f64 = m.iter().sum();
    let diag: Vec<f64> = g.degrees().iter().map(|d| if *d > 0.0 { *d } else { 1.0 }).collect();
    deflate(x, m, total_mass);
    let nx = dot_m(x, x, m).sqrt();
    if nx == 0.0 || !nx.is_finite() {
        // Degenerate start: use the vertex index.
        for (i, v) in x.iter_mut().enumerate() {
            *v = i as f64;
        }
        deflate(x, m, total_mass);
    }
    let nx = dot_m(x, x, m).sqrt();
    scale(1.0 / nx, x);
    let mut ax = vec![0.0; n];
    g.laplacian_mul(x, &mut ax);
    let mut lambda = dot(x, &ax);
    let mut p: Option<(Vec<f64>, Vec<f64>)> = None;
    let mut w = vec![0.0; n];
    let mut aw = vec![0.0; n];
    let mut residual = f64::INFINITY;
    let mut it = 0;
    while it < max_iterations {
        // Residual and preconditioned direction.
        w.par_iter_mut().enumerate().with_min_len(4096).for_each(|(i, wi)| *wi = ax[i] - lambda * m[i] * x[i]);
        let rnorm = {
            let parts: Vec<f64> = w
                .par_chunks(REDUCE_CHUNK)
                .zip(m.par_chunks(REDUCE_CHUNK))
                .map(|(r, m)| r.iter().zip(m).map(|(r, m)| r * r / m).sum::<f64>())
                .collect();
            parts.iter().sum::<f64>().sqrt()
        };
        residual = rnorm / lambda.abs().max(1e-300);
        if residual < tolerance {
            break;
        }
        it += 1;
        w.par_iter_mut().zip(diag.par_iter()).with_min_len(4096).for_each(|(w, d)| *w /= d);
        deflate(&mut w, m, total_mass);
        g.laplacian_mul(&w, &mut aw);
        // M-orthonormal basis [x, w, p] with A-images carried along.
        let mut basis: Vec<(Vec<f64>, Vec<f64>)> = Vec::with_capacity(3);
        let mut cand: Vec<(Vec<f64>, Vec<f64>)> = vec![(std::mem::take(&mut w), std::mem::take(&mut aw))];
        if let Some(pp) = p.take() {
            cand.push(pp);
        }
        for (mut v, mut av) in cand {
            let n0 = dot_m(&v, &v, m).sqrt();
            for _pass in 0..2 {
                let c = dot_m(x, &v, m);
                axpy(-c, x, &mut v);
                axpy(-c, &ax, &mut av);
                for (b, ab) in &basis {
                    let c = dot_m(b, &v, m);
                    axpy(-c, b, &mut v);
                    axpy(-c, ab, &mut av);
                }
            }
            let nv = dot_m(&v, &v, m).sqrt();
            if nv > 1e-10 * n0 && nv.is_finite() {
                scale(1.0 / nv, &mut v);
                scale(1.0 / nv, &mut av);
                basis.push((v, av));
            }
        }
        if basis.is_empty() {
            break;
        }
        let k = basis.len() + 1;
        let mut gram = [[0.0; 3]; 3];
        gram[0][0] = dot(x, &ax);
        for (i, (b, ab)) in basis.iter().enumerate() {
            gram[0][i + 1] = dot(x, ab);
            gram[i + 1][0] = gram[0][i + 1];
            for (j, (b2, _)) in basis.iter().enumerate() {
                gram[i + 1][j + 1] = 0.5 * (dot(b2, ab) + dot(b, &basis[j].1));
            }
        }
        let (theta, y) = small_min_eigen(&mut gram, k);
        // New search direction p = Σ_{i≥1} y_i b_i; x ← y_0 x + p.
        let mut pv = vec![0.0; n];
        let mut apv = vec![0.0; n];
        for (i, (b, ab)) in basis.iter().enumerate() {
            axpy(y[i + 1], b, &mut pv);
            axpy(y[i + 1], ab, &mut apv);
        }
        scale(y[0], x);
        scale(y[0], &mut ax);
        axpy(1.0, &pv, x);
        axpy(1.0, &apv, &mut ax);
        let nx = dot_m(x, x, m).sqrt();
        scale(1.0 / nx, x);
        scale(1.0 / nx, &mut ax);
        lambda = theta;
        p = Some((pv, apv));
        // Reuse the two vectors taken above.
        let (b0, ab0) = basis.swap_remove(0);
        w = b0;
        aw = ab0;
    }
    // Recompute λ exactly from the final vector.
    lambda = dot(x, &ax) / dot_m(x, x, m);
    (lambda, residual, it)
}

/// Heavy-edge matching: `(fine → coarse map, coarse count)`. Each vertex is
/// paired with its unmatched neighbour of largest `w / (m_u + m_v)` (heavy
/// edges, light clusters), visited in index order.
fn match_heavy_edges(g: &Graph) -> (Vec<u32>, usize) {
    let n = g.len();
    let mut map = vec![u32::MAX; n];
    let mut nc = 0u32;
    for v in 0..n {
        if map[v] != u32::MAX {
            continue;
        }
        let mut best = None;
        let mut best_score = 0.0;
        for (&u, &w) in g.neighbors(v).iter().zip(g.weights(v)) {
            if map[u as usize] == u32::MAX {
                let s = w / (g.mass[v] + g.mass[u as usize]);
                if s > best_score {
                    best_score = s;
                    best = Some(u);
                }
            }
        }
        map[v] = nc;
        if let Some(u) = best {
            map[u as usize] = nc;
        }
        nc += 1;
    }
    (map, nc as usize)
}

/// The coarse graph `Pᵀ L P` for a fine → coarse map.
fn contract(g: &Graph, map: &[u32], nc: usize) -> Graph {
    let (start, members) = group_by_key(map, nc);
    let mut offsets = Vec::with_capacity(nc + 1);
    offsets.push(0usize);
    let mut adj = Vec::with_capacity(g.adj.len() / 2);
    let mut weight = Vec::with_capacity(g.adj.len() / 2);
    let mut mass = vec![0.0; nc];
    let mut slot = vec![usize::MAX; nc];
    for c in 0..nc {
        let row_start = adj.len();
        for &v in &members[start[c]..start[c + 1]] {
            mass[c] += g.mass[v as usize];
            for (&u, &w) in g.neighbors(v as usize).iter().zip(g.weights(v as usize)) {
                let cu = map[u as usize] as usize;
                if cu == c {
                    continue;
                }
                if slot[cu] == usize::MAX || slot[cu] < row_start {
                    slot[cu] = adj.len();
                    adj.push(cu as u32);
                    weight.push(w);
                } else {
                    weight[slot[cu]] += w;
                }
            }
        }
        offsets.push(adj.len());
    }
    Graph { offsets, adj, weight, mass }
}

/// The Fiedler vector of a connected graph (any sign; the caller fixes it).
pub fn fiedler_vector(g: &Graph, opts: &SpectralOptions) -> (Vec<f64>, SpectralReport) {
    let mut report = SpectralReport::default();
    let x = solve_level(g, opts, &mut report, true);
    (x, report)
}

fn solve_level(g: &Graph, opts: &SpectralOptions, report: &mut SpectralReport, finest: bool) -> Vec<f64> {
    report.levels += 1;
    let n = g.len();
    let mut x = if n <= opts.coarse_size.max(3) {
        report.coarsest_vertices = n;
        let x = dense_fiedler(g);
        if !finest {
            // The dense solution is exact on this level.
            return x;
        }
        x
    } else {
        let (map, nc) = match_heavy_edges(g);
        if nc * 10 > n * 9 {
            // Coarsening stalled (e.g. a star): refine from the vertex index.
            report.coarsest_vertices = n;
            (0..n).map(|i| i as f64).collect()
        } else {
            let coarse = contract(g, &map, nc);
            let xc = solve_level(&coarse, opts, report, false);
            drop(coarse);
            map.iter().map(|&c| xc[c as usize]).collect()
        }
    };
    let (lambda, residual, it) = lobpcg(g, &mut x, opts.max_iterations, opts.tolerance);
    report.iterations += it;
    if finest {
        report.eigenvalue = lambda;
        report.residual = residual;
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(w: usize, h: usize) -> Vec<[u32; 3]> {
        let mut t = Vec::new();
        for y in 0..h - 1 {
            for x in 0..w - 1 {
                let v = (y * w + x) as u32;
                let w = w as u32;
                t.push([v, v + 1, v + w]);
                t.push([v + 1, v + w + 1, v + w]);
            }
        }
        t
    }

    #[test]
    fn small_eigen_solver_finds_minimum() {
        let mut a = [[2.0, 1.0, 0.0], [1.0, 2.0, 0.0], [0.0, 0.0, 5.0]];
        let (l, v) = small_min_eigen(&mut a, 3);
        assert!((l - 1.0).abs() < 1e-12);
        assert!((v[0] + v[1]).abs() < 1e-9 && v[2].abs() < 1e-9);
    }

    #[test]
    fn path_graph_fiedler_is_monotone() {
        // A long strip: the Fiedler vector runs from one end to the other.
        let tris = grid(200, 2);
        let g = Graph::from_triangles(400, &tris);
        let opts = SpectralOptions { coarse_size: 16, max_iterations: 500, tolerance: 1e-8 };
        let (x, _) = fiedler_vector(&g, &opts);
        let col = |i: usize| x[i] + x[i + 200];
        let increasing = (0..199).all(|i| col(i + 1) > col(i));
        let decreasing = (0..199).all(|i| col(i + 1) < col(i));
        assert!(increasing || decreasing);
    }

    #[test]
    fn contraction_is_galerkin() {
        let tris = grid(7, 5);
        let g = Graph::from_triangles(35, &tris);
        let (map, nc) = match_heavy_edges(&g);
        let c = contract(&g, &map, nc);
        // xᵀ L x for a piecewise-constant x equals yᵀ L_c y.
        let y: Vec<f64> = (0..nc).map(|i| ((i * 7919) % 13) as f64).collect();
        let x: Vec<f64> = map.iter().map(|&k| y[k as usize]).collect();
        let mut lx = vec![0.0; g.len()];
        g.laplacian_mul(&x, &mut lx);
        let mut ly = vec![0.0; nc];
        c.laplacian_mul(&y, &mut ly);
        assert!((dot(&x, &lx) - dot(&y, &ly)).abs() < 1e-9);
        assert_eq!(c.mass.iter().sum::<f64>(), 35.0);
    }
}
