//! Progressive-mesh builder: turns a collapse sequence into the base mesh
//! and the vertex splits of a `.jpm` (Hoppe, "Progressive Meshes", 1996).
//!
//! Split order ([`split_order`]): coarse to fine by bands, spatially sorted
//! inside each band with every dependency first, so pages are compact.
//! Numbering (see `jnd_storage::jpm`): vertices that survive every collapse
//! come first, in input order, then each split's new vertex (the source of
//! its collapse) in file order. Triangles alive at the end come first, in
//! input order, then the ones each split restores. Applying all splits
//! to the base mesh gives the input exactly (bit-identical positions, the
//! same triangles with the same corner order, every corner's attributes);
//! the orders map back. Wedges are numbered base first (in base-triangle
//! corner order), then in the order the splits first name them.
//!
//! Split distance: the collapse's (`Collapse::distance`). With the
//! geometric metric that is the distance at which the split's geometric
//! error subtends 1/30° of visual angle, `error / tan(1/30°)` (a split of
//! zero error is never noticeable: 0); with the perceptual metric, the
//! larger of the visual distance and the geometric-projection bound
//! (`perceptual`).

use std::path::Path;

use jnd_storage::jpm::{write_jpm_file, AttributeLayout, JpmParts, ProgressiveMesh, Split, SplitSource};
use jnd_storage::scratch::{Residency, ScratchVec};
use jnd_storage::StoreError;

use crate::simplify::SimplifyResult;

/// Visual angle of one just-noticeable geometric step: 1/30 degree.
pub const JND_ANGLE_DEG: f64 = 1.0 / 30.0;

/// Distance (object units) closer than which a deviation of `error` object
/// units subtends more than `JND_ANGLE_DEG`.
pub fn geometric_split_distance(error: f64) -> f64 {
    error / JND_ANGLE_DEG.to_radians().tan()
}

const NONE: u32 = u32::MAX;

/// A band of the file ends where the triangle count has grown this much.
/// Measured on a 1.3M-triangle scan (64 KiB pages, median page radius over
/// half the diagonal): coarse-to-fine order 0.643, bands ×2 0.193, ×4
/// 0.134, ×16 0.143.
pub const BAND_GROWTH: usize = 4;

/// The order splits go into the file (`order[i]` = index into the
/// coarse-to-fine split sequence, i.e. the collapses reversed). The
/// sequence is cut into bands in which the triangle count grows
/// `BAND_GROWTH`-fold; bands
/// stay in order (coarse first), and inside a band the splits are
/// topologically sorted with the Morton code of the new vertex as the
/// tie-break, so consecutive splits — and so pages — cover compact regions.
///
/// A split depends on the splits that created its vertex, the triangles it
/// moves, the rest of its vertex's ring and the vertices of its new
/// triangles, and on the earlier splits of its vertex. With those first,
/// its vertex has the same ring as in the coarse-to-fine sequence, so
/// every prefix of the file is a mesh the sequence could reach locally.
pub fn split_order(result: &SimplifyResult, n_vertices: usize, n_tris: usize, base_tris: usize, bbox: [[f32; 3]; 2], scratch: &Path, budget: Option<u64>) -> Result<ScratchVec<u32>, StoreError> {
    let guard = Residency::new(budget);
    let cs = &result.collapses;
    let count = cs.len();
    let col = |j: usize| &cs[count - 1 - j];
    let mut vertex_creator = ScratchVec::filled(scratch, "order.vertex_creator", n_vertices, NONE)?;
    let mut tri_creator = ScratchVec::filled(scratch, "order.tri_creator", n_tris, NONE)?;
    for j in 0..count {
        let c = col(j);
        vertex_creator[c.source as usize] = j as u32;
        for &f in c.removed() {
            tri_creator[f as usize] = j as u32;
        }
        // This sweep reads the whole collapse log (136 bytes a collapse).
        guard.tick(|| {
            result.release();
            vertex_creator.release();
            tri_creator.release();
        });
    }
    // Dependencies, CSR by split (all point to earlier splits).
    let mut dep_start: ScratchVec<u64> = ScratchVec::new(scratch, "order.dep_start")?;
    let mut deps: ScratchVec<u32> = ScratchVec::new(scratch, "order.deps")?;
    let mut last_split = ScratchVec::filled(scratch, "order.last_split", n_vertices, NONE)?;
    dep_start.push(0)?;
    let mut mine: Vec<u32> = Vec::new();
    for j in 0..count {
        let c = col(j);
        mine.clear();
        mine.push(vertex_creator[c.target as usize]);
        mine.push(last_split[c.target as usize]);
        last_split[c.target as usize] = j as u32;
        for &f in result.moved(c).iter().chain(result.ring(c)) {
            mine.push(tri_creator[f as usize]);
        }
        for t in c.removed_tris() {
            for &v in t {
                if v != c.source && v != c.target {
                    mine.push(vertex_creator[v as usize]);
                }
            }
        }
        mine.sort_unstable();
        mine.dedup();
        mine.retain(|&d| d != NONE);
        deps.extend_from_slice(&mine)?;
        dep_start.push(deps.len() as u64)?;
        guard.tick(|| {
            result.release();
            vertex_creator.release();
            tri_creator.release();
            last_split.release();
            deps.release();
            dep_start.release();
        });
    }
    drop((vertex_creator, tri_creator, last_split));
    let extent = (0..3).map(|k| bbox[1][k] as f64 - bbox[0][k] as f64).fold(0.0, f64::max);
    let inv = if extent > 0.0 { 1.0 / extent } else { 0.0 };
    let key = |j: usize| crate::morton::morton_key(col(j).source_at, bbox[0], inv);
    let mut order: ScratchVec<u32> = ScratchVec::new(scratch, "order.u32")?;
    order.reserve(count)?;
    let mut indegree = ScratchVec::filled(scratch, "order.indegree", count, 0u32)?;
    // Dependents inside the band, CSR: `dep_of[first[j]..first[j + 1]]`.
    let mut first = ScratchVec::filled(scratch, "order.first", count + 1, 0u64)?;
    let mut dep_of = ScratchVec::filled(scratch, "order.dependents", deps.len(), 0u32)?;
    let deps_of = |j: usize| &deps[dep_start[j] as usize..dep_start[j + 1] as usize];
    let mut start = 0;
    let mut tris = base_tris.max(1);
    while start < count {
        // The band: until the triangle count has grown BAND_GROWTH-fold.
        let goal = BAND_GROWTH * tris;
        let mut end = start;
        while end < count && (tris < goal || end == start) {
            tris += col(end).removed().len();
            end += 1;
            guard.tick(|| result.release());
        }
        // Under a budget, shed pages now and then (a macro: the closure
        // must not outlive the writes between calls).
        macro_rules! shed {
            () => {
                guard.tick(|| {
                    result.release();
                    deps.release();
                    dep_start.release();
                    indegree.release();
                    first.release();
                    dep_of.release();
                    order.release();
                })
            };
        }
        for j in start..end {
            for &d in deps_of(j).iter().filter(|&&d| d as usize >= start) {
                first[d as usize + 1] += 1;
                indegree[j] += 1;
            }
            shed!();
        }
        first[start] = dep_start[start];
        for j in start..end {
            first[j + 1] += first[j];
        }
        let mut fill: Vec<u64> = first[start..end].to_vec();
        for j in start..end {
            for &d in deps_of(j).iter().filter(|&&d| d as usize >= start) {
                let at = &mut fill[d as usize - start];
                dep_of[*at as usize] = j as u32;
                *at += 1;
            }
            shed!();
        }
        let mut ready = std::collections::BinaryHeap::new();
        for j in start..end {
            if indegree[j] == 0 {
                ready.push(std::cmp::Reverse((key(j), j as u32)));
            }
        }
        while let Some(std::cmp::Reverse((_, j))) = ready.pop() {
            order.push(j)?;
            shed!();
            for i in first[j as usize]..first[j as usize + 1] {
                let d = dep_of[i as usize] as usize;
                indegree[d] -= 1;
                if indegree[d] == 0 {
                    ready.push(std::cmp::Reverse((key(d), d as u32)));
                }
            }
        }
        start = end;
    }
    debug_assert_eq!(order.len(), count);
    Ok(order)
}

/// A progressive mesh in file numbering, its splits made on demand from the
/// collapse log (so writing one holds no split list in memory).
pub struct Numbered<'a> {
    result: &'a SimplifyResult,
    order: ScratchVec<u32>,
    vid: ScratchVec<u32>,
    tid: ScratchVec<u32>,
    pub base_positions: Vec<[f32; 3]>,
    pub base_triangles: Vec<[u32; 3]>,
    pub vertex_order: ScratchVec<u32>,
    pub triangle_order: ScratchVec<u32>,
    pub bbox: [[f32; 3]; 2],
    pub wedges: Option<NumberedWedges>,
    guard: Residency,
}

/// Wedges in file numbering.
pub struct NumberedWedges {
    pub layout: AttributeLayout,
    /// Simplification wedge → file wedge.
    fid: ScratchVec<u32>,
    /// File wedge → simplification wedge.
    order: ScratchVec<u32>,
    /// The wedges split `i` introduces: file ids `start[i] .. start[i + 1]`.
    start: ScratchVec<u32>,
    pub base_wedges: Vec<f32>,
    pub base_corner_wedges: Vec<[u32; 3]>,
}

impl NumberedWedges {
    fn release(&self) {
        self.fid.release();
        self.order.release();
        self.start.release();
    }
}

/// Number the result of `simplify` for the file: base vertices and
/// triangles in input order, then splits in [`split_order`]. Scratch
/// arrays live in `scratch`.
/// Under `budget` the scratch pages are released whenever the resident set
/// passes it.
pub fn number<'a>(positions: &[[f32; 3]], tris: &[[u32; 3]], result: &'a SimplifyResult, bbox: [[f32; 3]; 2], scratch: &Path, budget: Option<u64>) -> Result<Numbered<'a>, StoreError> {
    let guard = Residency::new(budget);
    let collapses = &result.collapses;
    let n = positions.len();
    // parent[v]: the vertex v merged into (NONE for survivors); position
    // of each survivor after every collapse.
    let mut parent = ScratchVec::filled(scratch, "number.parent", n, NONE)?;
    let mut removed_tri = ScratchVec::filled(scratch, "number.removed_tri", tris.len(), 0u8)?;
    let mut pos = ScratchVec::from_slice(scratch, "number.positions", positions)?;
    for c in collapses.iter() {
        parent[c.source as usize] = c.target;
        pos[c.target as usize] = c.target_to;
        for &f in c.removed() {
            removed_tri[f as usize] = 1;
        }
        guard.tick(|| {
            result.release();
            parent.release();
            pos.release();
            removed_tri.release();
        });
    }
    let base_tri_count = removed_tri.iter().filter(|&&r| r == 0).count();
    let order = split_order(result, n, tris.len(), base_tri_count, bbox, scratch, budget)?;
    let collapse_at = |i: usize| &collapses[collapses.len() - 1 - order[i] as usize];
    let mut vid = ScratchVec::filled(scratch, "number.vid", n, NONE)?;
    let mut vertex_order: ScratchVec<u32> = ScratchVec::new(scratch, "number.vertex_order")?;
    vertex_order.reserve(n)?;
    let mut base_positions = Vec::new();
    for v in 0..n {
        if parent[v] == NONE {
            vid[v] = vertex_order.len() as u32;
            vertex_order.push(v as u32)?;
            base_positions.push(pos[v]);
        }
    }
    drop(pos);
    for i in 0..order.len() {
        let c = collapse_at(i);
        vid[c.source as usize] = vertex_order.len() as u32;
        vertex_order.push(c.source)?;
        guard.tick(|| {
            result.release();
            order.release();
            vid.release();
            vertex_order.release();
        });
    }
    // Vertices no triangle uses never collapse; they are base vertices.
    let mut tid = ScratchVec::filled(scratch, "number.tid", tris.len(), NONE)?;
    let mut triangle_order: ScratchVec<u32> = ScratchVec::new(scratch, "number.triangle_order")?;
    triangle_order.reserve(tris.len())?;
    let mut base_triangles = Vec::with_capacity(base_tri_count);
    // A base triangle's corners after every collapse: follow each corner's
    // merges to the survivor (with path halving).
    let mut root = |mut v: u32| {
        while parent[v as usize] != NONE {
            let p = parent[v as usize];
            let gp = parent[p as usize];
            if gp != NONE {
                parent[v as usize] = gp;
            }
            v = p;
        }
        v
    };
    for t in 0..tris.len() {
        if removed_tri[t] == 0 {
            tid[t] = triangle_order.len() as u32;
            triangle_order.push(t as u32)?;
            base_triangles.push(tris[t].map(&mut root));
        }
    }
    for tri in base_triangles.iter_mut() {
        *tri = tri.map(|v| vid[v as usize]);
    }
    for i in 0..order.len() {
        for &f in collapse_at(i).removed() {
            tid[f as usize] = triangle_order.len() as u32;
            triangle_order.push(f)?;
        }
        guard.tick(|| {
            result.release();
            order.release();
            tid.release();
            triangle_order.release();
        });
    }
    let wedges = match &result.wedges {
        None => None,
        Some(log) => {
            let mut fid = ScratchVec::filled(scratch, "number.wedge_fid", log.count(), NONE)?;
            let mut worder: ScratchVec<u32> = ScratchVec::new(scratch, "number.wedge_order")?;
            // A wedge's file id: the next one when first named.
            fn assign(w: u32, fid: &mut ScratchVec<u32>, worder: &mut ScratchVec<u32>) -> Result<u32, StoreError> {
                if fid[w as usize] == NONE {
                    fid[w as usize] = worder.len() as u32;
                    worder.push(w)?;
                }
                Ok(fid[w as usize])
            }
            let mut base_corner_wedges = Vec::with_capacity(base_triangles.len());
            for t in (0..tris.len()).filter(|&t| removed_tri[t] == 0) {
                let mut c = [0u32; 3];
                for k in 0..3 {
                    c[k] = assign(log.final_wedge(t, k), &mut fid, &mut worder)?;
                }
                base_corner_wedges.push(c);
            }
            let mut start: ScratchVec<u32> = ScratchVec::new(scratch, "number.wedge_start")?;
            start.reserve(order.len() + 1)?;
            let base_count = worder.len();
            start.push(base_count as u32)?;
            for i in 0..order.len() {
                let c = collapse_at(i);
                let named = result.moved_wedges(c).iter().chain(result.ring_wedges(c)).chain(c.removed_wedges().iter().flatten());
                for &w in named {
                    assign(w, &mut fid, &mut worder)?;
                }
                start.push(worder.len() as u32)?;
                guard.tick(|| {
                    result.release();
                    order.release();
                    fid.release();
                    worder.release();
                    start.release();
                });
            }
            let base_wedges = worder[..base_count].iter().flat_map(|&w| log.value(w).iter().copied()).collect();
            Some(NumberedWedges { layout: log.layout, fid, order: worder, start, base_wedges, base_corner_wedges })
        }
    };
    Ok(Numbered { result, order, vid, tid, base_positions, base_triangles, vertex_order, triangle_order, bbox, wedges, guard })
}

impl SplitSource for Numbered<'_> {
    fn len(&self) -> usize {
        self.order.len()
    }

    fn split(&self, i: usize, out: &mut Split) {
        let cs = &self.result.collapses;
        let c = &cs[cs.len() - 1 - self.order[i] as usize];
        out.vertex = self.vid[c.target as usize];
        out.vertex_at = c.target_from;
        out.new_at = c.source_at;
        out.moved.clear();
        out.moved.extend(self.result.moved(c).iter().map(|&f| self.tid[f as usize]));
        out.new_triangles.clear();
        out.new_triangles.extend(c.removed_tris().iter().map(|t| t.map(|v| self.vid[v as usize])));
        out.error = c.error as f32;
        out.split_distance = c.distance as f32;
        out.radius = c.radius as f32;
        out.normals = if self.result.closed { c.normals() } else { jnd_storage::jpm::NormalCone::ALL };
        out.ring.clear();
        out.new_wedges.clear();
        out.moved_wedges.clear();
        out.ring_wedges.clear();
        out.new_triangle_wedges.clear();
        if let (Some(w), Some(log)) = (&self.wedges, &self.result.wedges) {
            let fid = |x: u32| w.fid[x as usize];
            out.ring.extend(self.result.ring(c).iter().map(|&f| self.tid[f as usize]));
            out.moved_wedges.extend(self.result.moved_wedges(c).iter().map(|&x| fid(x)));
            out.ring_wedges.extend(self.result.ring_wedges(c).iter().map(|&x| fid(x)));
            out.new_triangle_wedges.extend(c.removed_wedges().iter().map(|t| t.map(fid)));
            for &x in &w.order[w.start[i] as usize..w.start[i + 1] as usize] {
                out.new_wedges.extend_from_slice(log.value(x));
            }
        }
        self.guard.tick(|| {
            self.result.release();
            self.release();
        });
    }
}

impl Numbered<'_> {
    fn parts(&self) -> JpmParts<'_> {
        let w = self.wedges.as_ref();
        JpmParts {
            base_positions: &self.base_positions,
            base_triangles: &self.base_triangles,
            vertex_order: &self.vertex_order,
            triangle_order: &self.triangle_order,
            bbox: self.bbox,
            layout: w.map_or(AttributeLayout::default(), |w| w.layout),
            base_wedges: w.map_or(&[], |w| &w.base_wedges),
            base_corner_wedges: w.map_or(&[], |w| &w.base_corner_wedges),
        }
    }

    /// Write the `.jpm` (atomically) without holding its splits in memory.
    pub fn write(&self, path: &Path, page_bytes: usize) -> Result<(), StoreError> {
        write_jpm_file(path, &self.parts(), self, page_bytes)
    }

    /// Drop the scratch arrays' pages from the resident set.
    pub fn release(&self) {
        self.order.release();
        self.vid.release();
        self.tid.release();
        self.vertex_order.release();
        self.triangle_order.release();
        if let Some(w) = &self.wedges {
            w.release();
        }
    }
}

/// The whole progressive mesh in memory (tests, small meshes).
pub fn build(positions: &[[f32; 3]], tris: &[[u32; 3]], result: &SimplifyResult, bbox: [[f32; 3]; 2], scratch: &Path) -> Result<ProgressiveMesh, StoreError> {
    let nb = number(positions, tris, result, bbox, scratch, None)?;
    let mut splits: Vec<Split> = (0..nb.len())
        .map(|i| {
            let mut s = Split::default();
            nb.split(i, &mut s);
            s
        })
        .collect();
    jnd_storage::jpm::link_previous(&mut splits, nb.base_positions.len());
    let parts = nb.parts();
    Ok(ProgressiveMesh {
        base_positions: nb.base_positions.clone(),
        base_triangles: nb.base_triangles.clone(),
        splits,
        vertex_order: nb.vertex_order.to_vec(),
        triangle_order: nb.triangle_order.to_vec(),
        bbox,
        layout: parts.layout,
        base_wedges: parts.base_wedges.to_vec(),
        base_corner_wedges: parts.base_corner_wedges.to_vec(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate::{noisy_scan, terrain, GeneratedMesh};
    use crate::simplify::{simplify, SimplifyOptions};

    fn pm_of(m: &GeneratedMesh, opts: SimplifyOptions) -> ProgressiveMesh {
        let dir = tempfile::tempdir().unwrap();
        let bbox = jnd_storage::store::bbox_of(m.positions.iter().copied());
        let r = simplify(&m.positions, &m.triangles, bbox, &opts, None, dir.path()).unwrap();
        build(&m.positions, &m.triangles, &r, bbox, dir.path()).unwrap()
    }

    /// All splits applied reproduce the input exactly.
    fn check_exact(m: &GeneratedMesh, pm: &ProgressiveMesh) {
        let (pos, tris) = pm.refine(pm.splits.len());
        assert_eq!(pos.len(), m.positions.len());
        assert_eq!(tris.len(), m.triangles.len());
        for (fv, &iv) in pm.vertex_order.iter().enumerate() {
            assert_eq!(pos[fv].map(f32::to_bits), m.positions[iv as usize].map(f32::to_bits), "vertex {iv}");
        }
        for (ft, &it) in pm.triangle_order.iter().enumerate() {
            let back = tris[ft].map(|v| pm.vertex_order[v as usize]);
            assert_eq!(back, m.triangles[it as usize], "triangle {it}");
        }
    }

    #[test]
    fn a_closed_subset_of_splits_gives_the_mesh_a_prefix_does() {
        let scan = noisy_scan(5_120);
        let pm = pm_of(&scan, SimplifyOptions { target_triangles: 50, ..Default::default() });
        for k in [0, 1, 17, pm.splits.len() / 3, pm.splits.len()] {
            // A prefix is closed under what its splits need.
            let chosen: Vec<u32> = (0..k as u32).collect();
            let sub = pm.refined_subset(&chosen);
            let (pos, tris) = pm.refine(k);
            assert_eq!(crate::stats::triangle_shapes(&sub.positions, &sub.triangles), crate::stats::triangle_shapes(&pos, &tris), "prefix of {k}");
        }
    }

    #[test]
    fn every_split_applied_gives_the_input_exactly() {
        let scan = noisy_scan(5_120);
        let pm = pm_of(&scan, SimplifyOptions { target_triangles: 100, ..Default::default() });
        assert!(pm.base_triangles.len() <= 100);
        check_exact(&scan, &pm);
        let t = terrain(3_000);
        let pm = pm_of(&t, SimplifyOptions::default());
        check_exact(&t, &pm);
        // Through the file format too.
        let back = jnd_storage::jpm::JpmReader::new(&pm.to_bytes(4096)).unwrap().read_all().unwrap();
        assert_eq!(back, pm);
        // Small open pieces beside it vanish (their vertices stay in the
        // base, without triangles) and come back exactly.
        let mut pieces = terrain(500);
        for k in 0..5u32 {
            let n = pieces.positions.len() as u32;
            let (x, s) = (2.0 + k as f32, 0.01 * (k + 1) as f32);
            pieces.positions.extend([[x, 0.0, 0.0], [x + s, 0.0, 0.0], [x, s, 0.0], [x + s, s, 0.3 * s]]);
            pieces.triangles.extend([[n, n + 1, n + 2], [n + 1, n + 3, n + 2]]);
        }
        let pm = pm_of(&pieces, SimplifyOptions::default());
        assert_eq!(pm.base_triangles.len(), 1);
        check_exact(&pieces, &pm);
        let back = jnd_storage::jpm::JpmReader::new(&pm.to_bytes(4096)).unwrap().read_all().unwrap();
        assert_eq!(back, pm);
    }

    /// Apply the splits one by one, checking the stats of every prefix.
    fn each_prefix(pm: &ProgressiveMesh, check: impl Fn(usize, &crate::stats::MeshStats)) {
        let mut m = pm.base();
        for (k, s) in pm.splits.iter().enumerate() {
            m.apply(s);
            let bbox = jnd_storage::store::bbox_of(m.positions.iter().copied());
            check(k, &crate::stats::mesh_stats(&m.positions, &m.triangles, bbox));
        }
    }

    #[test]
    fn every_prefix_of_a_closed_surface_is_closed_with_its_euler_characteristic() {
        let pm = pm_of(&noisy_scan(1_280), SimplifyOptions::default());
        each_prefix(&pm, |k, st| {
            assert_eq!((st.boundary_edges, st.non_manifold_edges, st.degenerate_triangles), (0, 0, 0), "after split {k}");
            assert_eq!(st.vertices as i64 - st.edges as i64 + st.triangles as i64, 2, "Euler characteristic after split {k}");
        });
    }

    #[test]
    fn every_prefix_of_an_open_surface_is_manifold_with_one_boundary_loop_count() {
        let pm = pm_of(&terrain(2_000), SimplifyOptions { close_holes: false, ..Default::default() });
        // A disc: χ = 1 throughout.
        each_prefix(&pm, |k, st| {
            assert_eq!(st.non_manifold_edges, 0, "after split {k}");
            assert_eq!(st.vertices as i64 - st.edges as i64 + st.triangles as i64, 1, "Euler characteristic after split {k}");
        });
    }

    #[test]
    fn a_hole_shrunk_to_three_edges_closes_and_every_prefix_stays_manifold() {
        // A disc with a hole of one triangle in the middle: χ = 0.
        let mut m = terrain(2_000);
        m.triangles.remove(m.triangles.len() / 2 + 16);
        let euler = |st: &crate::stats::MeshStats| (st.vertices - st.isolated_vertices) as i64 - st.edges as i64 + st.triangles as i64;
        let bbox = jnd_storage::store::bbox_of(m.positions.iter().copied());
        assert_eq!(euler(&crate::stats::mesh_stats(&m.positions, &m.triangles, bbox)), 0);
        let pm = pm_of(&m, SimplifyOptions::default());
        check_exact(&m, &pm);
        // Coarse to fine, a split reopens at most one loop, and every
        // prefix is manifold.
        let base = crate::stats::mesh_stats(&pm.base_positions, &pm.base_triangles, bbox);
        assert!(euler(&base) >= 1, "the hole closed: χ {}", euler(&base));
        let last = std::cell::Cell::new(euler(&base));
        each_prefix(&pm, |k, st| {
            assert_eq!((st.non_manifold_edges, st.degenerate_triangles, st.duplicate_triangles), (0, 0, 0), "after split {k}");
            let chi = euler(st);
            assert!(chi == last.get() || chi == last.get() - 1, "Euler characteristic {chi} after split {k}, {} before", last.get());
            last.set(chi);
        });
        assert_eq!(last.get(), 0);
        // Without it the hole stays open: χ = 0 throughout.
        let kept = pm_of(&m, SimplifyOptions { close_holes: false, ..Default::default() });
        each_prefix(&kept, |k, st| assert_eq!(euler(st), 0, "after split {k}"));
    }

    /// Apply the splits `chosen` (file order) to the base mesh as a
    /// view-dependent client does: in file numbering, with the vertices and
    /// triangles of the splits not applied absent. Every vertex and triangle
    /// a split names must be present. Returns the present mesh, compacted.
    fn apply_splits(r: &jnd_storage::jpm::JpmReader, chosen: &[u32]) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
        let (bp, bt) = r.base_mesh().unwrap();
        let (nv, nt) = r.full_counts();
        let (mut pos, mut tris) = (vec![[0f32; 3]; nv as usize], vec![[0u32; 3]; nt as usize]);
        let (mut has_v, mut has_t) = (vec![false; nv as usize], vec![false; nt as usize]);
        pos[..bp.len()].copy_from_slice(&bp);
        tris[..bt.len()].copy_from_slice(&bt);
        has_v[..bp.len()].fill(true);
        has_t[..bt.len()].fill(true);
        let mut page = usize::MAX;
        let mut splits = Vec::new();
        for &j in chosen {
            if r.page_of_split(j) != page {
                page = r.page_of_split(j);
                splits = r.page_alone(page).unwrap();
            }
            let e = r.pages[page];
            let k = (j - e.first_split) as usize;
            let s = &splits[k];
            let mut tri_id = e.first_triangle as usize + splits[..k].iter().map(|s| s.new_triangles.len()).sum::<usize>();
            let new = r.base_vertices + j;
            assert!(has_v[s.vertex as usize], "split {j} of an absent vertex");
            assert!(s.moved.iter().chain(&s.ring).all(|&t| has_t[t as usize]), "split {j}: a moved or ring triangle is absent");
            pos[s.vertex as usize] = s.vertex_at;
            pos[new as usize] = s.new_at;
            has_v[new as usize] = true;
            for &m in &s.moved {
                for c in tris[m as usize].iter_mut().filter(|c| **c == s.vertex) {
                    *c = new;
                }
            }
            for t in &s.new_triangles {
                assert!(t.iter().all(|&v| has_v[v as usize]), "split {j}: a new triangle names an absent vertex");
                tris[tri_id] = *t;
                has_t[tri_id] = true;
                tri_id += 1;
            }
        }
        let mut id = vec![u32::MAX; nv as usize];
        let mut out_pos = Vec::new();
        for v in 0..nv as usize {
            if has_v[v] {
                id[v] = out_pos.len() as u32;
                out_pos.push(pos[v]);
            }
        }
        let out_tris = (0..nt as usize).filter(|&t| has_t[t]).map(|t| tris[t].map(|v| id[v as usize])).collect();
        (out_pos, out_tris)
    }

    /// A view-dependent client applies only the splits a view wants and
    /// those they need (`jpm::Closure`): that must be a valid mesh of the
    /// same topology however they are chosen, and need far from every page.
    #[test]
    fn wanted_splits_with_what_they_need_give_a_valid_mesh() {
        // The third, a terrain with 40 holes of one triangle: the holes
        // that closed reopen with the splits that need it, so χ lies
        // between the base's and the input's.
        let mut holed = terrain(12_000);
        for k in (0..40).rev() {
            holed.triangles.remove(holed.triangles.len() / 2 + 97 * k);
        }
        let euler_of = |pos: &[[f32; 3]], tris: &[[u32; 3]]| {
            let st = crate::stats::mesh_stats(pos, tris, jnd_storage::store::bbox_of(pos.iter().copied()));
            (st.vertices - st.isolated_vertices) as i64 - st.edges as i64 + st.triangles as i64
        };
        for mesh in [noisy_scan(20_000), terrain(12_000), holed] {
            let pm = pm_of(&mesh, SimplifyOptions::default());
            let (input, base) = (euler_of(&mesh.positions, &mesh.triangles), euler_of(&pm.base_positions, &pm.base_triangles));
            let bytes = pm.to_bytes(2 << 10);
            let r = jnd_storage::jpm::JpmReader::new(&bytes).unwrap();
            let n = r.pages.len();
            assert!(n >= 50, "{n} pages");
            let mid = (pm.bbox[0][0] + pm.bbox[1][0]) / 2.0;
            let mut rng = 0x9e37_79b9_7f4a_7c15u64;
            let mut random = || {
                rng ^= rng << 13;
                rng ^= rng >> 7;
                rng ^= rng << 17;
                rng
            };
            let splits_of = |pages: Vec<usize>| -> Vec<u32> { pages.iter().flat_map(|&p| r.pages[p].first_split..r.pages[p].first_split + r.pages[p].splits).collect() };
            let choices: Vec<(&str, Vec<u32>)> = vec![
                ("one side", splits_of((0..n).filter(|&p| r.pages[p].center[0] < mid).collect())),
                ("last page", splits_of(vec![n - 1])),
                ("one split", vec![r.splits - 1]),
                ("random tenth of the splits", (0..r.splits).filter(|_| random() % 10 == 0).collect()),
            ];
            for (what, wanted) in choices {
                let mut closure = jnd_storage::jpm::Closure::new(&r);
                let chosen = closure.of(wanted.iter().copied(), &mut |p| r.page_alone(p)).unwrap();
                assert!(wanted.iter().all(|j| chosen.binary_search(j).is_ok()));
                let pages = closure.loaded().count();
                let (pos, tris) = apply_splits(&r, &chosen);
                let st = crate::stats::mesh_stats(&pos, &tris, jnd_storage::store::bbox_of(pos.iter().copied()));
                assert_eq!((st.non_manifold_edges, st.degenerate_triangles, st.duplicate_triangles), (0, 0, 0), "{what}");
                let euler = euler_of(&pos, &tris);
                assert!((input.min(base)..=input.max(base)).contains(&euler), "{what}: Euler characteristic {euler}, input {input}, base {base}");
                if input == 2 {
                    assert_eq!(st.boundary_edges, 0, "{what}: closed");
                }
                eprintln!("{what}: {} wanted, {} splits of {} needed, on {pages} of {n} pages, χ {euler} (input {input}, base {base})", wanted.len(), chosen.len(), r.splits);
                if what == "one split" {
                    assert!(pages * 4 < n, "one split needs {pages} of {n} pages");
                }
            }
        }
    }

    #[test]
    fn pages_are_spatially_coherent() {
        let scan = noisy_scan(80_000);
        let pm = pm_of(&scan, SimplifyOptions { target_triangles: 200, ..Default::default() });
        let bytes = pm.to_bytes(8 << 10);
        let r = jnd_storage::jpm::JpmReader::new(&bytes).unwrap();
        let half_diag = jnd_storage::store::bbox_diagonal(pm.bbox) / 2.0;
        let mut radii: Vec<f64> = r.pages.iter().map(|p| p.radius as f64 / half_diag).collect();
        radii.sort_unstable_by(f64::total_cmp);
        let median = radii[radii.len() / 2];
        // Coarse-to-fine order alone gives pages spanning most of the object
        // (about 0.6 here); the spatial order keeps them local.
        assert!(radii.len() > 50 && median < 0.3, "{} pages, median radius {median:.3} of half the diagonal", radii.len());
    }
}
