//! Boykov–Kolmogorov max-flow / min-cut (Boykov & Kolmogorov 2004, "An
//! Experimental Comparison of Min-Cut/Max-Flow Algorithms for Energy
//! Minimization in Vision"), for the graph-cut depth reconstruction of
//! g-BRDF decomposition (thesis ch. 6 §4.1).
//!
//! Two search trees grow from the source (S) and the sink (T) through
//! non-saturated arcs; where they touch, the path is augmented by its
//! bottleneck; nodes cut off from their tree's root become orphans and
//! are re-adopted through another arc of the same tree, or freed. Trees
//! are reused between augmentations, which is what makes the algorithm
//! fast on the grid graphs of vision.
//!
//! Capacities are f64 and must be finite and non-negative. Terminal
//! capacities are kept as one signed value per node (source minus sink;
//! the common part flows at once). Invariants: an S node's parent arc
//! (from it toward its parent) has residual capacity in the parent → node
//! direction; a T node's in the node → parent direction; every node in a
//! tree reaches its terminal through parent arcs, except orphans while
//! they are adopted.

use std::collections::VecDeque;

const NONE: u32 = u32::MAX;
const TERMINAL: u32 = u32::MAX - 1;
const ORPHAN: u32 = u32::MAX - 2;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Tree {
    Free,
    Source,
    Sink,
}

/// Which side of the minimum cut a node is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Segment {
    Source,
    Sink,
}

#[derive(Debug, Clone, Default)]
pub struct Graph {
    // Per node.
    first: Vec<u32>,
    tr_cap: Vec<f64>,
    parent: Vec<u32>,
    tree: Vec<Tree>,
    active: Vec<bool>,
    // Per arc; arcs come in pairs a, a ^ 1.
    head: Vec<u32>,
    next: Vec<u32>,
    r_cap: Vec<f64>,
    flow: f64,
}

impl Graph {
    pub fn new(nodes: usize) -> Graph {
        Graph { first: vec![NONE; nodes], tr_cap: vec![0.0; nodes], parent: vec![NONE; nodes], tree: vec![Tree::Free; nodes], active: vec![false; nodes], ..Default::default() }
    }

    pub fn nodes(&self) -> usize {
        self.first.len()
    }

    /// An edge i → j of capacity `cap` and j → i of `rev_cap`.
    pub fn add_edge(&mut self, i: usize, j: usize, cap: f64, rev_cap: f64) {
        debug_assert!(cap >= 0.0 && rev_cap >= 0.0 && i != j);
        let a = self.head.len() as u32;
        self.head.push(j as u32);
        self.next.push(self.first[i]);
        self.r_cap.push(cap);
        self.first[i] = a;
        self.head.push(i as u32);
        self.next.push(self.first[j]);
        self.r_cap.push(rev_cap);
        self.first[j] = a + 1;
    }

    /// Terminal edges: source → i of `source`, i → sink of `sink`, added
    /// to what i has.
    pub fn add_terminal(&mut self, i: usize, source: f64, sink: f64) {
        debug_assert!(source >= 0.0 && sink >= 0.0);
        let (mut s, mut t) = (source, sink);
        let d = self.tr_cap[i];
        if d > 0.0 {
            s += d;
        } else {
            t -= d;
        }
        self.flow += s.min(t);
        self.tr_cap[i] = s - t;
    }

    fn tail(&self, a: u32) -> u32 {
        self.head[(a ^ 1) as usize]
    }

    /// Whether node i of `tree` can hang from the neighbour at the end of
    /// its arc `a`: flow from it into an S node (the reverse arc), out of a
    /// T node into it (the arc).
    fn open(&self, tree: Tree, a: u32) -> bool {
        match tree {
            Tree::Source => self.r_cap[(a ^ 1) as usize] > 0.0,
            _ => self.r_cap[a as usize] > 0.0,
        }
    }

    /// Whether node i of `tree` can grow its tree along its arc `a`: flow
    /// out of an S node (the arc), into a T node (the reverse arc).
    fn grows(&self, tree: Tree, a: u32) -> bool {
        match tree {
            Tree::Source => self.r_cap[a as usize] > 0.0,
            _ => self.r_cap[(a ^ 1) as usize] > 0.0,
        }
    }

    fn activate(&mut self, queue: &mut VecDeque<u32>, i: u32) {
        if !self.active[i as usize] {
            self.active[i as usize] = true;
            queue.push_back(i);
        }
    }

    /// Run to the maximum flow and return its value.
    pub fn max_flow(&mut self) -> f64 {
        let mut queue = VecDeque::new();
        for i in 0..self.nodes() {
            self.parent[i] = NONE;
            self.tree[i] = Tree::Free;
            self.active[i] = false;
            if self.tr_cap[i] != 0.0 {
                self.tree[i] = if self.tr_cap[i] > 0.0 { Tree::Source } else { Tree::Sink };
                self.parent[i] = TERMINAL;
                self.activate(&mut queue, i as u32);
            }
        }
        let mut orphans: VecDeque<u32> = VecDeque::new();
        while let Some(i) = queue.pop_front() {
            self.active[i as usize] = false;
            if self.parent[i as usize] == NONE {
                continue;
            }
            // Grow the tree of i until it touches the other.
            let t = self.tree[i as usize];
            let mut meet = None;
            let mut a = self.first[i as usize];
            while a != NONE {
                if self.grows(t, a) {
                    let j = self.head[a as usize];
                    match self.tree[j as usize] {
                        Tree::Free => {
                            self.tree[j as usize] = t;
                            self.parent[j as usize] = a ^ 1;
                            self.activate(&mut queue, j);
                        }
                        other if other != t => {
                            // The arc from the S side to the T side.
                            meet = Some(if t == Tree::Source { a } else { a ^ 1 });
                            break;
                        }
                        _ => {}
                    }
                }
                a = self.next[a as usize];
            }
            let Some(mid) = meet else { continue };
            // i may have more to grow: it stays first in line.
            self.active[i as usize] = true;
            queue.push_front(i);
            self.augment(mid, &mut orphans);
            self.adopt(&mut orphans, &mut queue);
        }
        self.flow
    }

    fn augment(&mut self, mid: u32, orphans: &mut VecDeque<u32>) {
        let mut b = self.r_cap[mid as usize];
        // Bottleneck on the S side (flow runs parent → child along a ^ 1)...
        let mut i = self.tail(mid);
        while self.parent[i as usize] != TERMINAL {
            let p = self.parent[i as usize];
            b = b.min(self.r_cap[(p ^ 1) as usize]);
            i = self.head[p as usize];
        }
        b = b.min(self.tr_cap[i as usize]);
        // ... and on the T side (child → parent along the arc).
        let mut i = self.head[mid as usize];
        while self.parent[i as usize] != TERMINAL {
            let p = self.parent[i as usize];
            b = b.min(self.r_cap[p as usize]);
            i = self.head[p as usize];
        }
        b = b.min(-self.tr_cap[i as usize]);
        self.r_cap[mid as usize] -= b;
        self.r_cap[(mid ^ 1) as usize] += b;
        let mut i = self.tail(mid);
        while self.parent[i as usize] != TERMINAL {
            let p = self.parent[i as usize];
            self.r_cap[p as usize] += b;
            self.r_cap[(p ^ 1) as usize] -= b;
            if self.r_cap[(p ^ 1) as usize] <= 0.0 {
                self.parent[i as usize] = ORPHAN;
                orphans.push_back(i);
            }
            i = self.head[p as usize];
        }
        self.tr_cap[i as usize] -= b;
        if self.tr_cap[i as usize] <= 0.0 {
            self.parent[i as usize] = ORPHAN;
            orphans.push_back(i);
        }
        let mut i = self.head[mid as usize];
        while self.parent[i as usize] != TERMINAL {
            let p = self.parent[i as usize];
            self.r_cap[(p ^ 1) as usize] += b;
            self.r_cap[p as usize] -= b;
            if self.r_cap[p as usize] <= 0.0 {
                self.parent[i as usize] = ORPHAN;
                orphans.push_back(i);
            }
            i = self.head[p as usize];
        }
        self.tr_cap[i as usize] += b;
        if self.tr_cap[i as usize] >= 0.0 {
            self.parent[i as usize] = ORPHAN;
            orphans.push_back(i);
        }
        self.flow += b;
    }

    /// Whether `j` reaches its terminal through parent arcs.
    fn rooted(&self, mut j: u32) -> bool {
        loop {
            match self.parent[j as usize] {
                TERMINAL => return true,
                ORPHAN | NONE => return false,
                p => j = self.head[p as usize],
            }
        }
    }

    fn adopt(&mut self, orphans: &mut VecDeque<u32>, queue: &mut VecDeque<u32>) {
        while let Some(i) = orphans.pop_front() {
            let t = self.tree[i as usize];
            // A new parent in the same tree, through an open arc, rooted.
            let mut a = self.first[i as usize];
            let mut found = NONE;
            while a != NONE {
                let j = self.head[a as usize];
                if self.tree[j as usize] == t && self.open(t, a) && self.rooted(j) {
                    found = a;
                    break;
                }
                a = self.next[a as usize];
            }
            if found != NONE {
                self.parent[i as usize] = found;
                continue;
            }
            // None: i leaves its tree; its children become orphans, and
            // its tree's neighbours that could reach it become active.
            let mut a = self.first[i as usize];
            while a != NONE {
                let j = self.head[a as usize];
                if self.tree[j as usize] == t {
                    let p = self.parent[j as usize];
                    if p != TERMINAL && p != ORPHAN && p != NONE && self.head[p as usize] == i {
                        self.parent[j as usize] = ORPHAN;
                        orphans.push_back(j);
                    }
                    if self.open(t, a) {
                        self.activate(queue, j);
                    }
                }
                a = self.next[a as usize];
            }
            self.tree[i as usize] = Tree::Free;
            self.parent[i as usize] = NONE;
        }
    }

    /// After [`Graph::max_flow`]: the side of the minimum cut node `i` is on
    /// (nodes the source tree holds; the rest with the sink).
    pub fn segment(&self, i: usize) -> Segment {
        if self.tree[i] == Tree::Source && self.parent[i] != NONE {
            Segment::Source
        } else {
            Segment::Sink
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Edmonds–Karp on a dense capacity matrix; node n is the source, n + 1 the sink.
    fn reference_max_flow(n: usize, cap: &[Vec<f64>]) -> f64 {
        let (s, t) = (n, n + 1);
        let mut r: Vec<Vec<f64>> = cap.to_vec();
        let mut flow = 0.0;
        loop {
            let mut prev = vec![usize::MAX; n + 2];
            prev[s] = s;
            let mut q = VecDeque::from([s]);
            while let Some(u) = q.pop_front() {
                for v in 0..n + 2 {
                    if prev[v] == usize::MAX && r[u][v] > 0.0 {
                        prev[v] = u;
                        q.push_back(v);
                    }
                }
            }
            if prev[t] == usize::MAX {
                return flow;
            }
            let mut b = f64::INFINITY;
            let mut v = t;
            while v != s {
                b = b.min(r[prev[v]][v]);
                v = prev[v];
            }
            let mut v = t;
            while v != s {
                r[prev[v]][v] -= b;
                r[v][prev[v]] += b;
                v = prev[v];
            }
            flow += b;
        }
    }

    /// A small deterministic generator (xorshift).
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            self.0
        }
    }

    #[test]
    fn matches_a_simple_max_flow_and_the_cut_equals_the_flow() {
        let mut rng = Rng(0x9E3779B97F4A7C15);
        for case in 0..400 {
            let n = 2 + (rng.next() % 11) as usize;
            let mut cap = vec![vec![0.0; n + 2]; n + 2];
            let mut g = Graph::new(n);
            for i in 0..n {
                let (s, t) = ((rng.next() % 4) as f64 * (rng.next() % 2) as f64, (rng.next() % 4) as f64 * (rng.next() % 2) as f64);
                g.add_terminal(i, s, t);
                cap[n][i] += s;
                cap[i][n + 1] += t;
                for j in i + 1..n {
                    if rng.next() % 3 == 0 {
                        let (a, b) = ((rng.next() % 5) as f64, (rng.next() % 5) as f64);
                        g.add_edge(i, j, a, b);
                        cap[i][j] += a;
                        cap[j][i] += b;
                    }
                }
            }
            let want = reference_max_flow(n, &cap);
            let got = g.max_flow();
            assert!((got - want).abs() < 1e-9, "case {case}: {got} against {want}");
            // The cut the segments define carries exactly the flow.
            let side = |v: usize| if v == n { Segment::Source } else if v == n + 1 { Segment::Sink } else { g.segment(v) };
            let mut cut = 0.0;
            for u in 0..n + 2 {
                for v in 0..n + 2 {
                    if side(u) == Segment::Source && side(v) == Segment::Sink {
                        cut += cap[u][v];
                    }
                }
            }
            assert!((cut - want).abs() < 1e-9, "case {case}: cut {cut}, flow {want}");
        }
    }

    #[test]
    fn matches_the_simple_max_flow_on_larger_sparse_graphs() {
        let mut rng = Rng(0x1234_5678_9ABC_DEF1);
        for case in 0..20 {
            let n = 60 + (rng.next() % 60) as usize;
            let mut cap = vec![vec![0.0; n + 2]; n + 2];
            let mut g = Graph::new(n);
            for i in 0..n {
                let (s, t) = ((rng.next() % 7) as f64 * (rng.next() % 3 == 0) as u8 as f64, (rng.next() % 7) as f64 * (rng.next() % 3 == 0) as u8 as f64);
                g.add_terminal(i, s, t);
                cap[n][i] += s;
                cap[i][n + 1] += t;
                for _ in 0..3 {
                    let j = (rng.next() % n as u64) as usize;
                    if j != i {
                        let (a, b) = ((rng.next() % 9) as f64 * 0.5, if rng.next() % 2 == 0 { 1e9 } else { (rng.next() % 9) as f64 * 0.5 });
                        g.add_edge(i, j, a, b);
                        cap[i][j] += a;
                        cap[j][i] += b;
                    }
                }
            }
            let want = reference_max_flow(n, &cap);
            let got = g.max_flow();
            assert!((got - want).abs() < 1e-6, "case {case}: {got} against {want}");
        }
    }

    #[test]
    fn a_grid_segments_along_its_weak_edges() {
        // 8 × 8 grid: the left half pulled to the source, the right half to
        // the sink, strong edges inside each half, weak across the middle.
        let (w, h) = (8, 8);
        let mut g = Graph::new(w * h);
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                if x == 0 {
                    g.add_terminal(i, 10.0, 0.0);
                }
                if x == w - 1 {
                    g.add_terminal(i, 0.0, 10.0);
                }
                if x + 1 < w {
                    let c = if x == 3 { 0.5 } else { 5.0 };
                    g.add_edge(i, i + 1, c, c);
                }
                if y + 1 < h {
                    g.add_edge(i, i + w, 5.0, 5.0);
                }
            }
        }
        assert!((g.max_flow() - 4.0).abs() < 1e-12);
        for y in 0..h {
            for x in 0..w {
                assert_eq!(g.segment(y * w + x), if x <= 3 { Segment::Source } else { Segment::Sink }, "({x}, {y})");
            }
        }
    }
}
