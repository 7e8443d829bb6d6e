//! Edge-collapse simplification driven by the on-disk collapse queue
//! (thesis ch. 10 §3.1; Garland & Heckbert 1997; Hoppe 1996).
//!
//! Every edge gets one record `{priority, target, source, generation}`: the
//! quadric error of merging `source` into `target` at the best placement
//! (`quadric::Quadric::placement`; an interior vertex next to a boundary
//! is merged onto the boundary vertex, and a boundary edge collapses onto
//! one of its endpoints). Blocks of the lowest `block` records
//! are taken from the queue, sorted by target vertex (cache-local after
//! spectral sequencing), tested in parallel against the current mesh (the
//! test only reads), and applied in priority order unless an earlier
//! collapse of the same block changed their neighbourhood (then they are
//! tested again when their edge is re-queued). Applying is sequential, so the
//! same input and settings give the same collapses.
//!
//! A collapse is valid when it keeps the mesh manifold where it was
//! (link condition: the endpoints share exactly the one or two vertices
//! opposite their edge), collapses boundaries only along themselves, flips
//! no triangle (normals turn by less than `MAX_NORMAL_TURN_COS`), and
//! creates no sliver (`quality ≥ MIN_QUALITY` or no worse than before).
//!
//! Output: the sequence of [`Collapse`]es, from which `progressive` builds
//! the base mesh and vertex splits. Memory today: the whole mesh in memory
//! (about 100 bytes per vertex); the queue itself is on disk.

use rayon::prelude::*;

use crate::error_bound::ErrorBound;
use crate::vec3::{cross, dot, sub};
use crate::quadric::{vertex_quadrics, Normalizer, Quadric};
use jnd_storage::collapse_queue::{CollapseQueue, CollapseRecord};

/// Normals may turn by at most ~45° (cos = 0.7) in one collapse.
pub const MAX_NORMAL_TURN_COS: f64 = 0.7;
/// Triangle quality `4√3·A / Σl²` (1 for equilateral) below which a new
/// triangle counts as a sliver.
pub const MIN_QUALITY: f64 = 0.02;

#[derive(Debug, Clone, Copy)]
pub struct SimplifyOptions {
    /// Stop when this many triangles remain (0: as far as topology allows).
    pub target_triangles: usize,
    /// Symmetric Hausdorff limit in object units, enforced over the samples
    /// of `error_bound` (`f64::INFINITY`: no limit, and the error recorded
    /// per collapse is the quadric estimate).
    pub max_error: f64,
    /// Records taken from the queue per block.
    pub block: usize,
}

impl Default for SimplifyOptions {
    fn default() -> Self {
        SimplifyOptions { target_triangles: 0, max_error: f64::INFINITY, block: 4096 }
    }
}

/// One applied collapse: `source` merged into `target`, which moved from
/// `target_from` to `target_to`. `removed` are the triangles that contained
/// both, `moved` the triangles whose `source` corner became `target`.
#[derive(Debug, Clone, PartialEq)]
pub struct Collapse {
    pub source: u32,
    pub target: u32,
    pub source_at: [f32; 3],
    pub target_from: [f32; 3],
    pub target_to: [f32; 3],
    pub removed: Vec<u32>,
    /// Corners of the removed triangles at the time of the collapse.
    pub removed_tris: Vec<[u32; 3]>,
    pub moved: Vec<u32>,
    /// Surface deviation so far, object units: with an error limit the
    /// tracked Hausdorff bound (running maximum), else the running maximum
    /// of the estimate `sqrt(quadric error / area)`.
    pub error: f64,
    /// Largest distance from `target_to` to a vertex of the changed triangles.
    pub radius: f64,
}

pub struct SimplifyResult {
    pub collapses: Vec<Collapse>,
    /// Triangles alive at the end (input indices).
    pub remaining_triangles: usize,
}

struct Mesh {
    unit: Vec<[f64; 3]>,
    pos: Vec<[f32; 3]>,
    tris: Vec<[u32; 3]>,
    tri_alive: Vec<bool>,
    /// Live triangles around each vertex.
    vtris: Vec<Vec<u32>>,
    alive: Vec<bool>,
    quadric: Vec<Quadric>,
    /// Total face area each vertex's quadric stands for (unit space), for
    /// turning quadric error into a distance.
    area: Vec<f64>,
    generation: Vec<u32>,
    /// Vertices on a boundary edge. Valid collapses never change it: a
    /// boundary vertex only merges along a boundary edge into another.
    boundary: Vec<bool>,
    norm: Normalizer,
}

fn quality(p: [[f64; 3]; 3]) -> f64 {
    let a = cross(sub(p[1], p[0]), sub(p[2], p[0]));
    let area2 = dot(a, a).sqrt();
    let l: f64 = (0..3).map(|k| { let e = sub(p[(k + 1) % 3], p[k]); dot(e, e) }).sum();
    if l <= 0.0 { 0.0 } else { 2.0 * 3f64.sqrt() * area2 / l }
}

/// A tested candidate.
#[derive(Clone, Copy)]
struct Candidate {
    source: u32,
    target: u32,
    place: [f64; 3],
    error: f64,
}

impl Mesh {
    fn neighbors(&self, v: u32) -> Vec<u32> {
        let mut n: Vec<u32> = self.vtris[v as usize].iter().flat_map(|&t| self.tris[t as usize]).filter(|&u| u != v).collect();
        n.sort_unstable();
        n.dedup();
        n
    }

    /// Triangles around `v` that use edge `v`–`u`.
    fn edge_tris(&self, v: u32, u: u32) -> impl Iterator<Item = u32> + '_ {
        self.vtris[v as usize].iter().copied().filter(move |&t| self.tris[t as usize].contains(&u))
    }

    fn is_boundary_edge(&self, a: u32, b: u32) -> bool {
        self.edge_tris(a, b).count() == 1
    }

    fn is_boundary_vertex(&self, v: u32) -> bool {
        self.boundary[v as usize]
    }

    /// The best collapse of edge `a`–`b` and its error, without validity checks.
    fn price(&self, a: u32, b: u32) -> Candidate {
        let q = self.quadric[a as usize].sum(&self.quadric[b as usize]);
        let (ba, bb) = (self.is_boundary_vertex(a), self.is_boundary_vertex(b));
        let (pa, pb) = (self.unit[a as usize], self.unit[b as usize]);
        let (source, target, place) = if ba && !bb {
            (b, a, pa)
        } else if bb && !ba {
            (a, b, pb)
        } else {
            // Along a boundary the survivor takes one endpoint's place, so
            // boundary vertices never leave the original boundary polyline
            // and corners (zero error for their own two planes) stay put.
            let (p, _) = if ba && bb && self.is_boundary_edge(a, b) {
                let (ea, eb) = (q.error(pa), q.error(pb));
                if ea <= eb { (pa, ea) } else { (pb, eb) }
            } else {
                q.placement(pa, pb)
            };
            // The higher index goes away; ties cannot happen (a ≠ b).
            if a > b { (a, b, p) } else { (b, a, p) }
        };
        Candidate { source, target, place, error: q.error(place) }
    }

    /// Whether `c` may be applied to the current mesh.
    fn valid(&self, c: &Candidate) -> bool {
        let (s, t) = (c.source, c.target);
        if !self.alive[s as usize] || !self.alive[t as usize] {
            return false;
        }
        let shared: Vec<u32> = self.edge_tris(s, t).collect();
        if shared.is_empty() || shared.len() > 2 {
            return false;
        }
        // Link condition.
        let opposite: Vec<u32> = {
            let mut o: Vec<u32> = shared.iter().flat_map(|&f| self.tris[f as usize]).filter(|&v| v != s && v != t).collect();
            o.sort_unstable();
            o
        };
        let ns = self.neighbors(s);
        let nt = self.neighbors(t);
        let common = ns.iter().filter(|v| nt.binary_search(v).is_ok()).count();
        if common != opposite.len() {
            return false;
        }
        // Boundaries only along themselves.
        let boundary_edge = shared.len() == 1;
        if !boundary_edge && (self.is_boundary_vertex(s) && self.is_boundary_vertex(t)) {
            return false;
        }
        if !boundary_edge && self.is_boundary_vertex(s) {
            return false;
        }
        // A tetrahedron or smaller closed piece must not collapse further.
        if ns.len() <= 2 || nt.len() <= 2 || (ns.len() == 3 && nt.len() == 3 && !boundary_edge) {
            return false;
        }
        // No flips, no new slivers.
        for v in [s, t] {
            for &f in &self.vtris[v as usize] {
                if shared.contains(&f) {
                    continue;
                }
                let tri = self.tris[f as usize];
                let before = tri.map(|u| self.unit[u as usize]);
                let after = tri.map(|u| if u == s || u == t { c.place } else { self.unit[u as usize] });
                let n0 = cross(sub(before[1], before[0]), sub(before[2], before[0]));
                let n1 = cross(sub(after[1], after[0]), sub(after[2], after[0]));
                let (l0, l1) = (dot(n0, n0).sqrt(), dot(n1, n1).sqrt());
                if l1 <= 1e-14 * (1.0 + l0) {
                    return false;
                }
                if l0 > 0.0 && dot(n0, n1) < MAX_NORMAL_TURN_COS * l0 * l1 {
                    return false;
                }
                let (q0, q1) = (quality(before), quality(after));
                if q1 < MIN_QUALITY && q1 < q0 {
                    return false;
                }
            }
        }
        true
    }

    /// The triangles around the edge, the survivors, and the survivors'
    /// geometry once the collapse has moved its vertex to `c.place`.
    fn star(&self, c: &Candidate) -> (Vec<u32>, Vec<u32>, Vec<[[f64; 3]; 3]>) {
        let (s, t) = (c.source, c.target);
        let mut all: Vec<u32> = self.vtris[s as usize].iter().chain(self.vtris[t as usize].iter()).copied().collect();
        all.sort_unstable();
        all.dedup();
        let survivors: Vec<u32> = all.iter().copied().filter(|&f| { let tri = self.tris[f as usize]; !(tri.contains(&s) && tri.contains(&t)) }).collect();
        let geom = survivors
            .iter()
            .map(|&f| self.tris[f as usize].map(|u| if u == s || u == t { c.place } else { self.unit[u as usize] }))
            .collect();
        (all, survivors, geom)
    }

    /// Valid, and within the tracked bound when there is one: the bound's
    /// distance for this collapse (0 without a bound).
    fn acceptable(&self, c: &Candidate, bound: Option<&ErrorBound>) -> Option<f64> {
        if !self.valid(c) {
            return None;
        }
        match bound {
            None => Some(0.0),
            Some(b) => {
                let (all, _, geom) = self.star(c);
                b.check(&all, &geom)
            }
        }
    }

    fn generation_of(&self, s: u32, t: u32) -> u32 {
        self.generation[s as usize].wrapping_add(self.generation[t as usize])
    }

    fn record(&self, c: &Candidate) -> CollapseRecord {
        CollapseRecord { priority: c.error as f32, target: c.target, source: c.source, generation: self.generation_of(c.source, c.target) }
    }

    fn distance_bound(&self, c: &Candidate) -> f64 {
        let area = self.area[c.source as usize] + self.area[c.target as usize];
        let unit = if area > 0.0 { (c.error / area).sqrt() } else { 0.0 };
        unit / self.norm.scale
    }

    fn apply(&mut self, c: &Candidate, error: f64) -> Collapse {
        let (s, t) = (c.source, c.target);
        let removed: Vec<u32> = self.edge_tris(s, t).collect();
        let removed_tris: Vec<[u32; 3]> = removed.iter().map(|&f| self.tris[f as usize]).collect();
        let mut moved = Vec::new();
        for f in std::mem::take(&mut self.vtris[s as usize]) {
            if removed.contains(&f) {
                continue;
            }
            for k in 0..3 {
                if self.tris[f as usize][k] == s {
                    self.tris[f as usize][k] = t;
                }
            }
            moved.push(f);
            self.vtris[t as usize].push(f);
        }
        for &f in &removed {
            self.tri_alive[f as usize] = false;
            for &v in &self.tris[f as usize] {
                self.vtris[v as usize].retain(|&x| x != f);
            }
        }
        let target_from = self.pos[t as usize];
        let target_to = self.norm.from_unit(c.place);
        let source_at = self.pos[s as usize];
        self.unit[t as usize] = c.place;
        self.pos[t as usize] = target_to;
        self.alive[s as usize] = false;
        let qs = self.quadric[s as usize];
        self.quadric[t as usize].add(&qs);
        self.area[t as usize] += self.area[s as usize];
        self.generation[s as usize] = self.generation[s as usize].wrapping_add(1);
        self.generation[t as usize] = self.generation[t as usize].wrapping_add(1);
        let mut radius: f64 = 0.0;
        for &f in self.vtris[t as usize].iter().chain(removed.iter()) {
            for &v in &self.tris[f as usize] {
                let d = sub(self.unit[v as usize], c.place);
                radius = radius.max(dot(d, d).sqrt() / self.norm.scale);
            }
        }
        moved.sort_unstable();
        Collapse { source: s, target: t, source_at, target_from, target_to, removed, removed_tris, moved, error, radius }
    }
}

/// Simplify `tris` over `positions`; `queue_path` is where the collapse
/// queue lives while it runs (removed afterwards).
pub fn simplify(
    positions: &[[f32; 3]],
    tris: &[[u32; 3]],
    bbox: [[f32; 3]; 2],
    opts: &SimplifyOptions,
    queue_path: &std::path::Path,
) -> Result<SimplifyResult, jnd_storage::StoreError> {
    let norm = Normalizer::new(bbox);
    let n = positions.len();
    let unit: Vec<[f64; 3]> = positions.iter().map(|&p| norm.to_unit(p)).collect();
    let quadric = vertex_quadrics(positions, tris, &norm);
    let mut area = vec![0.0; n];
    let mut vtris = vec![Vec::new(); n];
    for (i, t) in tris.iter().enumerate() {
        let p = t.map(|v| unit[v as usize]);
        let a = dot(cross(sub(p[1], p[0]), sub(p[2], p[0])), cross(sub(p[1], p[0]), sub(p[2], p[0]))).sqrt() / 2.0;
        for &v in t {
            vtris[v as usize].push(i as u32);
            area[v as usize] += a / 3.0;
        }
    }
    let mut m = Mesh {
        unit,
        pos: positions.to_vec(),
        tris: tris.to_vec(),
        tri_alive: vec![true; tris.len()],
        vtris,
        alive: (0..n).map(|_| true).collect(),
        quadric,
        area,
        generation: vec![0; n],
        boundary: vec![false; n],
        norm,
    };
    m.boundary = (0..n as u32).into_par_iter().map(|v| m.neighbors(v).into_iter().any(|u| m.is_boundary_edge(v, u))).collect();
    // One record per edge.
    let mut edges: Vec<(u32, u32)> = tris.iter().flat_map(|t| (0..3).map(move |k| (t[k].min(t[(k + 1) % 3]), t[k].max(t[(k + 1) % 3])))).collect();
    edges.par_sort_unstable();
    edges.dedup();
    let mut queue = CollapseQueue::create(queue_path, 1 << 20)?;
    let mut initial: Vec<CollapseRecord> = edges.par_iter().map(|&(a, b)| m.record(&m.price(a, b))).collect();
    drop(edges);
    queue.push(&mut initial)?;
    drop(initial);
    let mut live_tris = tris.len();
    let mut collapses = Vec::new();
    let mut error_so_far: f64 = 0.0;
    // With an error limit, the tracked Hausdorff bound decides what may collapse.
    let mut bound = opts.max_error.is_finite().then(|| ErrorBound::new(&m.unit, tris, opts.max_error * m.norm.scale));
    // Vertices whose 1-ring changed in block `stamp[v]`.
    let mut stamp = vec![0u32; n];
    let mut block_no = 0u32;
    'outer: while !queue.is_empty() && live_tris > opts.target_triangles {
        let mut block = queue.pop_block(opts.block)?;
        // Test against the mesh as it is now, in parallel, in target order.
        block.sort_by_key(|r| (r.target, r.source));
        let mut tested: Vec<(CollapseRecord, Option<(Candidate, f64)>)> = block
            .par_iter()
            .map(|r| {
                let fresh = m.alive[r.source as usize] && m.alive[r.target as usize] && m.generation_of(r.source, r.target) == r.generation;
                let c = fresh.then(|| m.price(r.source, r.target)).and_then(|c| m.acceptable(&c, bound.as_ref()).map(|d| (c, d)));
                (*r, c)
            })
            .collect();
        // Apply accepted ones by priority.
        tested.sort_by(|a, b| a.0.priority.total_cmp(&b.0.priority).then(a.0.target.cmp(&b.0.target)).then(a.0.source.cmp(&b.0.source)));
        let mut requeue: Vec<CollapseRecord> = Vec::new();
        block_no += 1;
        for (r, c) in tested {
            let Some((c, d)) = c else { continue };
            if live_tris <= opts.target_triangles {
                break 'outer;
            }
            // An earlier collapse of this block may have changed the
            // neighbourhood: then one of the endpoints is in its 1-ring.
            let unchanged = m.generation_of(r.source, r.target) == r.generation
                && stamp[c.source as usize] != block_no
                && stamp[c.target as usize] != block_no;
            let (c, d) = if unchanged {
                (c, d)
            } else {
                let again = m.price(c.source, c.target);
                if !m.alive[again.source as usize] || !m.alive[again.target as usize] {
                    continue;
                }
                match m.acceptable(&again, bound.as_ref()) {
                    Some(d) => (again, d),
                    None => continue,
                }
            };
            let step = match &mut bound {
                // The tracked bound decides; the collapse is within it.
                Some(b) => {
                    let (all, survivors, geom) = m.star(&c);
                    b.commit(&all, &survivors, &geom);
                    d / m.norm.scale
                }
                None => {
                    let estimate = m.distance_bound(&c);
                    if estimate.max(error_so_far) > opts.max_error {
                        break 'outer;
                    }
                    estimate
                }
            };
            error_so_far = error_so_far.max(step);
            let col = m.apply(&c, error_so_far);
            live_tris -= col.removed.len();
            stamp[col.source as usize] = block_no;
            stamp[col.target as usize] = block_no;
            for &f in &m.vtris[col.target as usize] {
                for &v in &m.tris[f as usize] {
                    stamp[v as usize] = block_no;
                }
            }
            // New records for the edges around the moved vertex.
            for u in m.neighbors(col.target) {
                requeue.push(m.record(&m.price(col.target, u)));
            }
            collapses.push(col);
        }
        queue.push(&mut requeue)?;
    }
    Ok(SimplifyResult { collapses, remaining_triangles: live_tris })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate::{noisy_scan, terrain};

    fn run(positions: &[[f32; 3]], tris: &[[u32; 3]], opts: SimplifyOptions) -> SimplifyResult {
        let dir = tempfile::tempdir().unwrap();
        let bbox = jnd_storage::store::bbox_of(positions.iter().copied());
        simplify(positions, tris, bbox, &opts, &dir.path().join("queue")).unwrap()
    }

    #[test]
    fn closed_surface_reaches_target_and_keeps_genus() {
        let m = noisy_scan(5_120);
        let r = run(&m.positions, &m.triangles, SimplifyOptions { target_triangles: 500, ..Default::default() });
        assert!(r.remaining_triangles <= 500 && r.remaining_triangles > 400, "{}", r.remaining_triangles);
        // A closed genus-0 surface loses two triangles per collapse.
        assert!(r.collapses.iter().all(|c| c.removed.len() == 2));
        let errors: Vec<f64> = r.collapses.iter().map(|c| c.error).collect();
        assert!(errors.windows(2).all(|w| w[0] <= w[1]), "error bound is a running maximum");
    }

    #[test]
    fn boundaries_stay_on_their_lines() {
        let m = terrain(2_000);
        let r = run(&m.positions, &m.triangles, SimplifyOptions { target_triangles: 200, ..Default::default() });
        assert!(r.remaining_triangles <= 200);
        for c in &r.collapses {
            // A vertex on the square's border never leaves the border.
            let on = |p: [f32; 3]| p[0] == 0.0 || p[0] == 1.0 || p[1] == 0.0 || p[1] == 1.0;
            if on(c.target_from) {
                assert!(on(c.target_to), "{c:?}");
            }
        }
    }

    #[test]
    fn error_limit_stops_early_and_runs_repeat() {
        let m = noisy_scan(5_120);
        let a = run(&m.positions, &m.triangles, SimplifyOptions { max_error: 0.01, ..Default::default() });
        assert!(a.collapses.iter().all(|c| c.error <= 0.01));
        assert!(a.remaining_triangles > 100 && a.remaining_triangles < 5_120);
        let b = run(&m.positions, &m.triangles, SimplifyOptions { max_error: 0.01, ..Default::default() });
        assert_eq!(a.collapses, b.collapses, "deterministic");
    }
}
