//! Weighted vertex-adjacency graphs in CSR form, built from triangles.
//!
//! `offsets` has `n + 1` entries; the neighbours of `v` are
//! `adj[offsets[v]..offsets[v + 1]]`, sorted, without `v` itself and without
//! repeats, with `weight[k]` the weight of edge `k` (1 for a mesh edge; sums
//! of fine edges on coarse levels). `mass[v]` is the number of original
//! vertices `v` stands for (1 on the finest level). Memory: 12 bytes per
//! directed edge plus 16 per vertex.

use rayon::prelude::*;

#[derive(Debug, Clone)]
pub struct Graph {
    pub offsets: Vec<usize>,
    pub adj: Vec<u32>,
    pub weight: Vec<f64>,
    pub mass: Vec<f64>,
}

impl Graph {
    pub fn len(&self) -> usize {
        self.offsets.len() - 1
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    pub fn neighbors(&self, v: usize) -> &[u32] {
        &self.adj[self.offsets[v]..self.offsets[v + 1]]
    }
    pub fn weights(&self, v: usize) -> &[f64] {
        &self.weight[self.offsets[v]..self.offsets[v + 1]]
    }
    /// Weighted degree of each vertex: the diagonal of the Laplacian.
    pub fn degrees(&self) -> Vec<f64> {
        (0..self.len()).into_par_iter().map(|v| self.weights(v).iter().sum()).collect()
    }

    /// The vertex-adjacency graph of a triangle list over `n` vertices.
    pub fn from_triangles(n: usize, tris: &[[u32; 3]]) -> Graph {
        let mut count = vec![0usize; n + 1];
        for t in tris {
            for &v in t {
                count[v as usize] += 2;
            }
        }
        let mut offsets = vec![0usize; n + 1];
        for v in 0..n {
            offsets[v + 1] = offsets[v] + count[v];
        }
        let mut fill = offsets.clone();
        let mut adj = vec![0u32; offsets[n]];
        for t in tris {
            for k in 0..3 {
                let (a, b, c) = (t[k] as usize, t[(k + 1) % 3], t[(k + 2) % 3]);
                adj[fill[a]] = b;
                adj[fill[a] + 1] = c;
                fill[a] += 2;
            }
        }
        drop(fill);
        // Sort and deduplicate each row in parallel, then compact.
        let mut rows: Vec<&mut [u32]> = Vec::with_capacity(n);
        {
            let mut rest: &mut [u32] = &mut adj;
            for v in 0..n {
                let (row, tail) = rest.split_at_mut(offsets[v + 1] - offsets[v]);
                rows.push(row);
                rest = tail;
            }
        }
        let kept: Vec<usize> = rows
            .par_iter_mut()
            .enumerate()
            .map(|(v, row)| {
                row.sort_unstable();
                let mut k = 0;
                for i in 0..row.len() {
                    if row[i] as usize != v && (k == 0 || row[k - 1] != row[i]) {
                        row[k] = row[i];
                        k += 1;
                    }
                }
                k
            })
            .collect();
        drop(rows);
        let mut out_offsets = vec![0usize; n + 1];
        let mut w = 0;
        for v in 0..n {
            let start = offsets[v];
            adj.copy_within(start..start + kept[v], w);
            w += kept[v];
            out_offsets[v + 1] = w;
        }
        adj.truncate(w);
        adj.shrink_to_fit();
        let weight = vec![1.0; w];
        Graph { offsets: out_offsets, adj, weight, mass: vec![1.0; n] }
    }

    /// Connected components: `(component of each vertex, component count)`,
    /// numbered in order of their smallest vertex.
    pub fn components(&self) -> (Vec<u32>, usize) {
        let n = self.len();
        let mut comp = vec![u32::MAX; n];
        let mut stack = Vec::new();
        let mut count = 0u32;
        for s in 0..n {
            if comp[s] != u32::MAX {
                continue;
            }
            comp[s] = count;
            stack.push(s as u32);
            while let Some(v) = stack.pop() {
                for &u in self.neighbors(v as usize) {
                    if comp[u as usize] == u32::MAX {
                        comp[u as usize] = count;
                        stack.push(u);
                    }
                }
            }
            count += 1;
        }
        (comp, count as usize)
    }

    /// The subgraph on `vertices` (ascending), renumbered 0..k.
    pub fn subgraph(&self, vertices: &[u32], local: &mut [u32]) -> Graph {
        for (i, &v) in vertices.iter().enumerate() {
            local[v as usize] = i as u32;
        }
        let mut offsets = Vec::with_capacity(vertices.len() + 1);
        offsets.push(0);
        let mut adj = Vec::new();
        let mut weight = Vec::new();
        for &v in vertices {
            for (&u, &w) in self.neighbors(v as usize).iter().zip(self.weights(v as usize)) {
                adj.push(local[u as usize]);
                weight.push(w);
            }
            offsets.push(adj.len());
        }
        let mass = vertices.iter().map(|&v| self.mass[v as usize]).collect();
        Graph { offsets, adj, weight, mass }
    }

    /// `y = L x` for the weighted Laplacian `L = D - W`.
    pub fn laplacian_mul(&self, x: &[f64], y: &mut [f64]) {
        y.par_iter_mut().enumerate().with_min_len(4096).for_each(|(v, yv)| {
            let (a, b) = (self.offsets[v], self.offsets[v + 1]);
            let mut s = 0.0;
            let mut d = 0.0;
            for k in a..b {
                let w = self.weight[k];
                d += w;
                s += w * x[self.adj[k] as usize];
            }
            *yv = d * x[v] - s;
        });
    }
}

/// Group items by key (a counting sort): `(start, members)` where the items
/// with key `k` are `members[start[k]..start[k + 1]]`, ascending.
/// Every key must be below `keys_count`.
pub fn group_by_key(keys: &[u32], keys_count: usize) -> (Vec<usize>, Vec<u32>) {
    let mut start = vec![0usize; keys_count + 1];
    for &k in keys {
        start[k as usize + 1] += 1;
    }
    for k in 0..keys_count {
        start[k + 1] += start[k];
    }
    let mut members = vec![0u32; keys.len()];
    let mut fill = start.clone();
    for (i, &k) in keys.iter().enumerate() {
        members[fill[k as usize]] = i as u32;
        fill[k as usize] += 1;
    }
    (start, members)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grouping_by_key_keeps_items_ascending() {
        let (start, members) = group_by_key(&[2, 0, 2, 1, 0], 3);
        assert_eq!(start, vec![0, 2, 3, 5]);
        assert_eq!(members, vec![1, 4, 3, 0, 2]);
    }

    #[test]
    fn csr_of_two_triangles() {
        let g = Graph::from_triangles(4, &[[0, 1, 2], [2, 1, 3]]);
        assert_eq!(g.neighbors(0), &[1, 2]);
        assert_eq!(g.neighbors(1), &[0, 2, 3]);
        assert_eq!(g.neighbors(3), &[1, 2]);
        let (_, c) = g.components();
        assert_eq!(c, 1);
        let mut y = vec![0.0; 4];
        g.laplacian_mul(&[1.0; 4], &mut y);
        assert!(y.iter().all(|v| v.abs() < 1e-12), "constant vector is in the null space");
    }

    #[test]
    fn components_in_order_of_first_vertex() {
        let g = Graph::from_triangles(7, &[[3, 4, 5], [0, 1, 2]]);
        let (c, n) = g.components();
        assert_eq!(n, 3); // {0,1,2}, {3,4,5}, {6}
        assert_eq!(c, vec![0, 0, 0, 1, 1, 1, 2]);
    }
}
