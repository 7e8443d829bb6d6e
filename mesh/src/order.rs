//! Vertex and triangle orders for a mesh store: input, Morton, spectral.
//!
//! Whatever the vertex order, triangles are sorted by the rank of their
//! last-arriving vertex, then the first (a triangle follows its vertices in
//! the stream, as in Isenburg & Lindstrom's pre-order streams), ties by input
//! position. For spectral order each connected component is sequenced on its
//! own and components are concatenated in order of their first vertex;
//! vertices no triangle uses come in that order as single components.

use rayon::prelude::*;

use crate::graph::{group_by_key, Graph};
use crate::morton::morton_order;
use crate::spectral::{fiedler_vector, SpectralOptions, SpectralReport};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OrderKind {
    Input,
    Morton,
    Spectral,
}

impl OrderKind {
    pub fn parse(s: &str) -> Option<OrderKind> {
        match s {
            "input" => Some(OrderKind::Input),
            "morton" => Some(OrderKind::Morton),
            "spectral" => Some(OrderKind::Spectral),
            _ => None,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            OrderKind::Input => "input",
            OrderKind::Morton => "morton",
            OrderKind::Spectral => "spectral",
        }
    }
}

/// `vertex_order[new] = old`, `triangle_order[new] = old`.
#[derive(Debug, Clone)]
pub struct Ordering {
    pub vertex_order: Vec<u32>,
    pub triangle_order: Vec<u32>,
    pub components: usize,
    pub spectral: Vec<SpectralReport>,
}

impl Ordering {
    /// `tris` in this order, with vertices renamed to their new indices.
    pub fn reorder_triangles(&self, tris: &[[u32; 3]]) -> Vec<[u32; 3]> {
        let rank = inverse(&self.vertex_order);
        self.triangle_order.iter().map(|&t| tris[t as usize].map(|v| rank[v as usize])).collect()
    }
}

/// Triangles sorted by (max rank, min rank, input index).
pub fn triangle_order_by_rank(tris: &[[u32; 3]], rank: &[u32]) -> Vec<u32> {
    let mut keyed: Vec<(u64, u32)> = tris
        .par_iter()
        .enumerate()
        .map(|(t, tri)| {
            let r = tri.map(|v| rank[v as usize]);
            let hi = r[0].max(r[1]).max(r[2]) as u64;
            let lo = r[0].min(r[1]).min(r[2]) as u64;
            (hi << 32 | lo, t as u32)
        })
        .collect();
    keyed.par_sort_unstable();
    keyed.into_iter().map(|(_, t)| t).collect()
}

fn inverse(order: &[u32]) -> Vec<u32> {
    let mut rank = vec![0u32; order.len()];
    for (new, &old) in order.iter().enumerate() {
        rank[old as usize] = new as u32;
    }
    rank
}

/// Spectral vertex order, component by component.
pub fn spectral_vertex_order(n: usize, tris: &[[u32; 3]], opts: &SpectralOptions) -> (Vec<u32>, usize, Vec<SpectralReport>) {
    let g = Graph::from_triangles(n, tris);
    let (comp, ncomp) = g.components();
    let mut reports = Vec::new();
    // Vertices of each component, ascending.
    let (start, members) = group_by_key(&comp, ncomp);
    let mut order = Vec::with_capacity(n);
    let mut local = if ncomp > 1 { vec![0u32; n] } else { Vec::new() };
    for c in 0..ncomp {
        let vs = &members[start[c]..start[c + 1]];
        if vs.len() <= 2 {
            order.extend_from_slice(vs);
            continue;
        }
        let sub;
        let gc = if ncomp == 1 { &g } else {
            sub = g.subgraph(vs, &mut local);
            &sub
        };
        let (mut x, report) = fiedler_vector(gc, opts);
        reports.push(report);
        // Fix the sign: the order should run with the input where it can.
        let k = vs.len() as f64;
        let mean_i = (k - 1.0) / 2.0;
        let corr: f64 = x.iter().enumerate().map(|(i, v)| v * (i as f64 - mean_i)).sum();
        if corr < 0.0 {
            x.iter_mut().for_each(|v| *v = -*v);
        }
        let mut idx: Vec<u32> = (0..vs.len() as u32).collect();
        idx.par_sort_unstable_by(|&a, &b| x[a as usize].total_cmp(&x[b as usize]).then(a.cmp(&b)));
        order.extend(idx.into_iter().map(|i| vs[i as usize]));
    }
    (order, ncomp, reports)
}

/// Upper estimate of the bytes computing `kind` holds for a mesh of
/// `vertices` and `triangles`, so callers can check it against their memory
/// budget first. Spectral: the CSR build (24 bytes per triangle before
/// deduplication, 12 per directed edge after), the multilevel hierarchy
/// (about twice the finest graph) and LOBPCG's eight f64 vectors per vertex;
/// measured at 90 bytes per triangle on a 10M-triangle terrain, estimated at
/// 96 per triangle plus 64 per vertex. Morton and input: the key and order
/// arrays.
pub fn order_memory_estimate_bytes(kind: OrderKind, vertices: u64, triangles: u64) -> u64 {
    match kind {
        OrderKind::Input => 0,
        OrderKind::Morton => 16 * vertices + 16 * triangles,
        OrderKind::Spectral => 96 * triangles + 64 * vertices,
    }
}

/// The full ordering of a mesh.
pub fn compute_order(kind: OrderKind, positions: &[[f32; 3]], tris: &[[u32; 3]], bbox: [[f32; 3]; 2], opts: &SpectralOptions) -> Ordering {
    let n = positions.len();
    let (vertex_order, components, spectral) = match kind {
        OrderKind::Input => ((0..n as u32).collect(), 0, Vec::new()),
        OrderKind::Morton => (morton_order(positions, bbox), 0, Vec::new()),
        OrderKind::Spectral => spectral_vertex_order(n, tris, opts),
    };
    let triangle_order = match kind {
        OrderKind::Input => (0..tris.len() as u32).collect(),
        _ => triangle_order_by_rank(tris, &inverse(&vertex_order)),
    };
    Ordering { vertex_order, triangle_order, components, spectral }
}
