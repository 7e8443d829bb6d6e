//! Edge-collapse simplification driven by the on-disk collapse queue
//! (thesis ch. 10 §3.1; Garland & Heckbert 1997; Hoppe 1996).
//!
//! Every edge gets one record `{priority, target, source, generation}`: the
//! quadric error over its weight (a mean squared distance) of merging `source` into `target` at the best placement
//! (`quadric::Quadric::placement`; an interior vertex next to a boundary
//! is merged onto the boundary vertex, and a boundary edge collapses onto
//! one of its endpoints). Blocks of the lowest `block` records (fewer on a
//! small live mesh, `block_size`) are taken from the queue, sorted by
//! target vertex (cache-local after spectral sequencing) and tested in
//! parallel against the current mesh (the test only reads). Records are re-priced lazily, as the thesis postpones: a
//! record whose edge changed since it was written goes back with its actual
//! error unless that still falls within the block. The accepted collapses
//! are applied in priority order; one whose neighbourhood an earlier
//! collapse of the block changed is postponed (its edge is priced again and
//! goes back). A collapse adds records only for the edges its target gains;
//! an edge found invalid for now is queued again when its 1-ring changes.
//! Applying is sequential and every order total, so the same input and
//! settings give the same collapses. With the perceptual test
//! (`SimplifyOptions::visual`, `perceptual`) priorities are split
//! distances, every edge is tested as its record is written (in vertex
//! order, `Mesh::first_tests`), and a collapse whose tested distance
//! exceeds the block is postponed with it (thesis ch. 10 §1.1). Its
//! blocks are double-buffered on a large live mesh: the next block's
//! split distances are found while the current one is applied
//! (`BlockRun`).
//!
//! A collapse is valid when it keeps the mesh manifold where it was
//! (link condition: the endpoints share exactly the one or two vertices
//! opposite their edge), collapses boundaries and seams only along
//! themselves, flips no triangle (normals turn by less than
//! `MAX_NORMAL_TURN_COS`), and creates no sliver (`quality ≥ MIN_QUALITY` or
//! no worse than before). Geometric metric: an interior edge whose place
//! flips or slivers is tried again with the survivor where it is
//! (`Mesh::placed_elsewhere`). A closed piece stops at a tetrahedron; an
//! open one may shrink to nothing, but the mesh keeps its last triangle.
//! A boundary loop shrunk to three edges may close
//! (`SimplifyOptions::close_holes`, `Mesh::closes_hole`): the one change of
//! topology allowed, which removes the loop and keeps the mesh manifold;
//! its two other vertices leave the boundary unless on another loop.
//!
//! Attributes (`wedges`): each corner names a wedge; a collapse merges the
//! source's wedges into the target's across the removed triangles, and
//! each merged wedge gets the value its attribute quadric
//! (`attribute_quadric`) gives at the new place; the attribute error adds
//! to the priority. A seam vertex (two or more wedges) keeps its place
//! like a boundary vertex: a non-seam neighbour merges onto it, and two
//! seam vertices merge only along the seam (every source wedge pairs with
//! exactly one target wedge and none is left over); a vertex where three
//! or more wedges meet never goes away.
//!
//! Output: the sequence of [`Collapse`]es, from which `progressive` builds
//! the base mesh and vertex splits. Memory: the mesh state (147 bytes per
//! vertex and 88 more per boundary vertex, 24 per triangle), the log (136
//! bytes per collapse plus its lists) and the queue are memory-mapped
//! scratch files; under a memory budget the queue is cut into spatial
//! windows (`collapse_windows`) and the mapped pages are released whenever
//! the resident set passes 75 % of the budget. `--error` adds the
//! in-memory samples of `error_bound`.

use rayon::prelude::*;
use smallvec::SmallVec;

use crate::attribute_quadric::{AttributeQuadrics, AttributeWeights};
use crate::hausdorff::point_triangle_closest;
use crate::perceptual::frame::{curvatures, Look};
use crate::perceptual::{CollapseLooks, PerceptualModel};
use crate::progressive::geometric_split_distance;
use crate::error_bound::ErrorBound;
use crate::wedges::Wedges;
use crate::vec3::{cross, dot, norm, sub};
use crate::quadric::{vertex_quadrics, Normalizer, Quadric};
use jnd_storage::collapse_queue::CollapseRecord;
use jnd_storage::normal_cone::NormalCone;

use crate::collapse_windows::{window_count, WindowedQueue};
use jnd_storage::scratch::{over_budget, ScratchVec};
use jnd_storage::StoreError;

/// Normals may turn by at most ~45° (cos = 0.7) in one collapse.
pub const MAX_NORMAL_TURN_COS: f64 = 0.7;
/// Triangle quality `4√3·A / Σl²` (1 for equilateral) below which a new
/// triangle counts as a sliver.
pub const MIN_QUALITY: f64 = 0.02;
/// Share of an endpoint's own mean squared distance a collapse's priority
/// is at least (`Mesh::priced`): the merged mean alone lets a large, flat
/// region dilute the error of a small one moved far (a thin tip). Chosen
/// by `jnd bench simplify` among 0.3–1 (docs/simplification.md).
pub const OWN_REGION_SHARE: f64 = 0.5;

#[derive(Debug, Clone, Copy)]
pub struct SimplifyOptions<'a> {
    /// Stop when this many triangles remain (0: as far as topology allows).
    pub target_triangles: usize,
    /// Symmetric Hausdorff limit in object units, enforced over the samples
    /// of `error_bound` (`f64::INFINITY`: no limit, and the error recorded
    /// per collapse is the quadric estimate).
    pub max_error: f64,
    /// Records taken from the queue per block, at most (`block_size`).
    pub block: usize,
    /// Resident-set budget in bytes: the collapse queue is cut into spatial
    /// windows when the state does not fit (`collapse_windows`), and when
    /// the resident set passes 75 % of the budget between setup steps or
    /// after a block, the mapped working state is released
    /// (`jnd_storage::scratch`). `None`: one window, never released.
    pub memory_budget: Option<u64>,
    /// Spatial windows of the collapse queue (`collapse_windows`); 0: as
    /// many as the budget needs (1 when the state fits).
    pub windows: usize,
    /// How attribute deviations weigh against distances.
    pub attribute_weights: AttributeWeights,
    /// The perceptual test (`--metric perceptual`): collapses are ordered
    /// and postponed by their split distance, the larger of the visual
    /// distance and the geometric-projection bound; `None`: geometric.
    pub visual: Option<&'a PerceptualModel>,
    /// Perceptual, one window, no tracked bound: take and test the next
    /// block before the current one is applied, and find its split
    /// distances while it is (`BlockRun`); `false`: one block at a time.
    pub double_buffered: bool,
    /// A boundary loop of three edges may close, by a collapse along one of
    /// them (`Mesh::closes_hole`); `false`: every boundary loop stays
    /// (the Euler characteristic of every piece is kept).
    pub close_holes: bool,
}

/// A block takes at most one record per `BLOCK_SHARE` live triangles (and
/// at least `MIN_BLOCK`): a block applies every collapse of it whose
/// neighbourhood no cheaper one changed, so a block that is a large part of
/// the queue applies collapses far above the greedy order's next one.
/// Measured (`jnd bench simplify --sizes 100000`, max % of the diagonal,
/// 16 384-record blocks → this): fandisk at 50 % 0.19 → 0.011 (meshopt
/// 0.035), bunny10k_textured at 10 % 1.54 → 0.67 (0.78). Not with the
/// tracked bound or the perceptual test, whose cost grows with the near-
/// greedy order (`jnd simplify`, same machine: fandisk `--error 0.01`
/// 3.3 → 11.6 s, the same number of bound tests, each over the larger
/// triangles a greedy order makes in flat regions first; stanford-bunny
/// `--metric perceptual` 11.7 / 9.8 → 21.4 / 20.4 s).
const BLOCK_SHARE: usize = 32;
const MIN_BLOCK: usize = 64;

/// Blocks are double-buffered (`BlockRun`) while more than this many
/// blocks' worth of triangles are live. On a small live mesh the
/// neighbourhoods of one block's collapses cover much of it, so most of
/// the next block would go back untested, and applying out of the greedy
/// order raises split distances: on the 1.31 M noisy scan, double-buffered
/// to the end, the level for a viewer at 110 units had 17 888 triangles
/// instead of 14 872 (11 and 37 units: +0.01 %, +0.25 %); with 32 and 8
/// here, 14 866 and 14 758.
const DOUBLE_BUFFER_SHARE: usize = 8;

/// Perceptual metric: an edge found invalid for now (a flip, the link
/// condition) that a change of its 1-ring revives comes back no nearer
/// than this many times the block's threshold, so the ring has time to
/// change further before it is checked again; it is tested when it comes
/// up. Revived at its hint or floor it came back in the next block and
/// was mostly still invalid. Measured on the 1.31 M-triangle noisy scan
/// (`jnd simplify --metric perceptual`), 1 → 1.2: checks failing so 913 k
/// → 393 k, records taken from the queue 7.54 M → 6.52 M, perceptual tests
/// 4.51 M → 4.26 M; triangles for viewers at 11 and 37 units (3 and 10
/// diagonals) +0.01 % and +0.16 %. 1.5 and 2 saved 3 % and 5 % more tests
/// at +0.9 % and +2.8 % triangles at 37 units. With the estimates per
/// star radius (`HINT_SHARE`) it matters less: 1 / 1.2 / 1.5 gave 3.17 /
/// 3.16 / 3.15 M tests, 182 k / 116 k / 99 k checks failing for now, and
/// 136 632 / 136 732 / 137 630 triangles at 37 units.
const REVIVE_BACKOFF: f32 = 1.2;

/// Perceptual metric: an edge whose neighbourhood changed is queued (and a
/// stale record of it sent back) at this share of its estimate, the split
/// distance per star radius it was last tested at times its star's radius
/// now (`Mesh::edge_hints`), so that it comes up no later than its
/// distance nearly always. Measured on the 1.31 M-triangle noisy scan
/// (`jnd simplify --metric perceptual`) against the tested distance itself
/// as the estimate of a new edge and the floor as a stale record's (4.26 M
/// perceptual tests; triangles for viewers at 11 / 37 / 110 units 895 152 /
/// 137 234 / 14 914): share 0.8 3.61 M tests, 897 300 / 133 666 / 14 294;
/// 0.9 3.16 M, 900 542 / 136 732 / 14 872; 1 2.87 M, 903 856 / 144 204 /
/// 15 474.
const HINT_SHARE: f64 = 0.9;

/// A record at priority `least` or above (an edge hint, `REVIVE_BACKOFF`);
/// raised, it holds the complement of the edge's generation `now`, so the
/// loop tests it when it comes up instead of trusting the priority as a
/// tested distance.
fn backed_off(mut r: CollapseRecord, least: f32, now: u32) -> CollapseRecord {
    if r.priority < least {
        r.priority = least;
        r.generation = !now;
    }
    r
}

/// A split distance per unit of its star's radius, the edge hint a test
/// leaves (0, no hint, for a star of no extent).
fn per_radius(split: f64, radius: f64) -> f32 {
    if radius > 0.0 { (split / radius) as f32 } else { 0.0 }
}

/// The split distance to queue an edge at from its hint (a distance per
/// star radius) and its star's radius now.
fn estimate_from_hint(per_radius: f32, radius: f64) -> f64 {
    HINT_SHARE * per_radius as f64 * radius
}

/// Records to take in the next block: `most`, or fewer on a small live mesh.
fn block_size(most: usize, live_triangles: usize) -> usize {
    most.min((live_triangles / BLOCK_SHARE).max(MIN_BLOCK))
}

impl Default for SimplifyOptions<'_> {
    fn default() -> Self {
        SimplifyOptions { target_triangles: 0, max_error: f64::INFINITY, block: 16384, memory_budget: None, windows: 0, attribute_weights: AttributeWeights::default(), visual: None, double_buffered: true, close_holes: true }
    }
}

/// One applied collapse: `source` merged into `target`, which moved from
/// `target_from` to `target_to`. The triangles that contained both are
/// removed ([`Collapse::removed`]); those whose `source` corner became
/// `target` are listed by [`SimplifyResult::moved`].
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Collapse {
    /// Local surface deviation, object units: the larger of this
    /// collapse's own (with an error limit the tracked Hausdorff distance
    /// of its star's samples, else the geometric estimate
    /// `sqrt(quadric error / weight)`) and the errors of the collapses
    /// merged into its two vertices before. The largest over all collapses
    /// is the whole result's.
    pub error: f64,
    /// Largest distance from `target_to` to a vertex of the changed triangles.
    pub radius: f64,
    /// Split distance, object units: closer than this the step shows. The
    /// larger of this collapse's own and those merged into its vertices
    /// before (local, like `error`). Geometric metric:
    /// `progressive::geometric_split_distance(error)`; perceptual: the
    /// larger of the visual distance and the geometric-projection bound.
    pub distance: f64,
    moved_start: u64,
    pub source: u32,
    pub target: u32,
    moved_len: u32,
    ring_len: u32,
    removed: [u32; 2],
    /// Corners of the removed triangles at the time of the collapse.
    removed_tris: [[u32; 3]; 2],
    /// Their corners' wedges (with attributes).
    removed_wedges: [[u32; 3]; 2],
    removed_len: u32,
    pub source_at: [f32; 3],
    pub target_from: [f32; 3],
    pub target_to: [f32; 3],
    /// Cone of the unit normals of the changed triangles, before and after
    /// (axis, half-angle in radians; π: any direction).
    normal_axis: [f32; 3],
    normal_half_angle: f32,
}

impl Collapse {
    /// Bounds the normals of the triangles this collapse changes, before
    /// and after it (a split's cone, Hoppe 1997).
    pub fn normals(&self) -> NormalCone {
        NormalCone { axis: self.normal_axis, half_angle: self.normal_half_angle }
    }
    /// The triangles that contained both endpoints (one on a boundary, else two).
    pub fn removed(&self) -> &[u32] {
        &self.removed[..self.removed_len as usize]
    }
    /// Their corners when the collapse happened.
    pub fn removed_tris(&self) -> &[[u32; 3]] {
        &self.removed_tris[..self.removed_len as usize]
    }
    /// Their corners' wedges then (with attributes).
    pub fn removed_wedges(&self) -> &[[u32; 3]] {
        &self.removed_wedges[..self.removed_len as usize]
    }
}

/// The attribute side of a simplification: wedges before each collapse and
/// every wedge's value.
pub struct WedgeLog {
    pub layout: jnd_storage::jpm::AttributeLayout,
    /// Parallel to the moved and ring lists: the wedge each listed
    /// triangle's corner had before the collapse.
    pool: ScratchVec<u32>,
    /// Values of the input wedges, then of each merged one.
    values: ScratchVec<f32>,
    /// Per corner of the input triangles, its wedge at the end.
    corners: ScratchVec<u32>,
}

impl WedgeLog {
    pub fn value(&self, w: u32) -> &[f32] {
        let k = self.layout.components();
        &self.values[w as usize * k..(w as usize + 1) * k]
    }
    /// All wedges, input and merged.
    pub fn count(&self) -> usize {
        self.values.len() / self.layout.components()
    }
    /// The wedge of corner `k` of input triangle `t` when simplification ended.
    pub fn final_wedge(&self, t: usize, k: usize) -> u32 {
        self.corners[3 * t + k]
    }
    fn release(&self) {
        self.pool.release();
        self.values.release();
        self.corners.release();
    }
}

/// The collapses in the order they were applied; the moved-triangle and
/// ring lists share one pool so a collapse costs no allocation of its own.
/// Both live in scratch files (`jnd_storage::scratch`).
pub struct SimplifyResult {
    pub collapses: ScratchVec<Collapse>,
    moved: ScratchVec<u32>,
    /// Triangles alive at the end (input indices).
    pub remaining_triangles: usize,
    /// The largest error of any collapse (object units, as `Collapse::error`):
    /// kept so that reporting it need not read the whole log back.
    pub largest_error: f64,
    pub wedges: Option<WedgeLog>,
    /// No boundary edge in the input: its back sides cannot be seen from
    /// outside, so back-facing regions need no detail.
    pub closed: bool,
}

impl PartialEq for SimplifyResult {
    fn eq(&self, o: &Self) -> bool {
        let wedges = match (&self.wedges, &o.wedges) {
            (None, None) => true,
            (Some(a), Some(b)) => a.pool[..] == b.pool[..] && a.values[..] == b.values[..] && a.corners[..] == b.corners[..],
            _ => false,
        };
        self.collapses[..] == o.collapses[..] && self.moved[..] == o.moved[..] && self.remaining_triangles == o.remaining_triangles && wedges
    }
}

impl std::fmt::Debug for SimplifyResult {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "SimplifyResult({} collapses, {} triangles left)", self.collapses.len(), self.remaining_triangles)
    }
}

impl SimplifyResult {
    /// Triangles whose `source` corner `c` renamed to its `target`, ascending.
    pub fn moved(&self, c: &Collapse) -> &[u32] {
        let a = c.moved_start as usize;
        &self.moved[a..a + c.moved_len as usize]
    }

    /// The target's other triangles after `c`: with [`Self::moved`], its
    /// whole ring (what a vertex split needs present to be applied).
    pub fn ring(&self, c: &Collapse) -> &[u32] {
        let a = c.moved_start as usize + c.moved_len as usize;
        &self.moved[a..a + c.ring_len as usize]
    }

    /// Wedges the moved triangles' source corners had before `c`.
    pub fn moved_wedges(&self, c: &Collapse) -> &[u32] {
        let w = self.wedges.as_ref().expect("a simplification with attributes");
        let a = c.moved_start as usize;
        &w.pool[a..a + c.moved_len as usize]
    }

    /// Wedges the ring triangles' target corners had before `c`.
    pub fn ring_wedges(&self, c: &Collapse) -> &[u32] {
        let w = self.wedges.as_ref().expect("a simplification with attributes");
        let a = c.moved_start as usize + c.moved_len as usize;
        &w.pool[a..a + c.ring_len as usize]
    }

    /// Drop the log's pages from the resident set (the values stay).
    pub fn release(&self) {
        self.collapses.release();
        self.moved.release();
        if let Some(w) = &self.wedges {
            w.release();
        }
    }
}

/// End of a corner list.
const NONE: u32 = u32::MAX;
/// Vertex rings on the stack up to this valence.
type Ring = SmallVec<[u32; 32]>;

/// The mesh while it is being simplified. Triangles around a vertex are a
/// linked list of corners (`c = 3 t + k`, `head[v]`, `next[c]`), 4 bytes per
/// corner; `apply` keeps every list to live triangles only.
/// Every array is a scratch file (`jnd_storage::scratch`); flags are u8.
struct Mesh {
    unit: ScratchVec<[f64; 3]>,
    pos: ScratchVec<[f32; 3]>,
    tris: ScratchVec<[u32; 3]>,
    head: ScratchVec<u32>,
    next: ScratchVec<u32>,
    alive: ScratchVec<u8>,
    quadric: ScratchVec<Quadric>,
    /// Per vertex, its slot in `lines` (`NONE` off the boundary).
    line_slot: ScratchVec<u32>,
    /// Per boundary vertex, its boundary constraint planes with their
    /// weight (`Quadric::boundary_line`), what the error a collapse
    /// records measures the boundary's deviation by.
    lines: ScratchVec<Quadric>,
    generation: ScratchVec<u32>,
    /// `BOUNDARY` for vertices on a boundary edge, `SEAM` for those on two
    /// or more sides of seams (classes of alike wedges). Valid collapses
    /// never set them: a boundary (seam) vertex only merges along a
    /// boundary (seam) into another. A closed hole clears the boundary flag
    /// of the vertices it leaves on no boundary edge, and their edges are
    /// queued afresh (`Mesh::left_the_boundary`).
    flags: ScratchVec<u8>,
    /// `SimplifyOptions::close_holes`.
    close_holes: bool,
    norm: Normalizer,
    attrs: Option<Attrs>,
    /// The original triangles within two rings of a boundary (unit cube),
    /// the drift-free reference of [`Mesh::flap_error`]; None when there is
    /// no boundary or the rim exceeds [`MAX_RIM_TRIANGLES`].
    rim: Option<crate::hausdorff::Grid>,
    /// Perceptual metric: record priorities are split distances, this
    /// many object units per unit of geometric deviation (§1.1 bound).
    distance_factor: Option<f64>,
    /// Perceptual metric: every live vertex's [`Mesh::look_now`], brought
    /// up to date after each block for the vertices whose 1-ring it
    /// changed (the block's stamped vertices), so a test reads its
    /// corners' looks instead of computing them.
    current_looks: Option<ScratchVec<Look>>,
    /// Perceptual metric: each original vertex's colour factor in its looks
    /// (`PerceptualModel::vertex_tint`, a g-BRDF's c_d; empty: white).
    tint: std::sync::Arc<[[f32; 3]]>,
    /// Perceptual metric: per corner `3 f + k`, the split distance last
    /// tested for the edge from that corner to the next of its triangle,
    /// per unit of that collapse's star radius (0 before any test; a split
    /// distance grows with the star it is seen over, `docs/perceptual.md`).
    /// A collapse renames the source in its surviving triangles, so an edge
    /// the target gains from the source inherits the ratio of the edge it
    /// continues.
    edge_hints: Option<ScratchVec<f32>>,
}

/// The corners `3 f + k` that name a tested edge (see `Mesh::edge_hints`).
type EdgeCorners = SmallVec<[usize; 2]>;

/// The input surface as the perceptual test reads it: every vertex's look
/// before any collapse and its triangles (CSR), in scratch files.
struct OriginalSurface<'a> {
    positions: &'a [[f32; 3]],
    tris: &'a [[u32; 3]],
    looks: ScratchVec<Look>,
    first: ScratchVec<u32>,
    corner_tri: ScratchVec<u32>,
}

impl OriginalSurface<'_> {
    /// The original look at the closest point of the original triangles
    /// around `near` to `p` (unit coordinates); of equally close triangles
    /// the first in index order, as [`Mesh::looks`] chooses on the star.
    fn look_at(&self, p: [f64; 3], near: [u32; 2], norm: &Normalizer) -> Look {
        // The triangles, then their corners, read before any is measured:
        // the reads of one step do not wait for each other.
        let mut around: SmallVec<[(u32, [u32; 3]); 24]> = SmallVec::new();
        for (i, v) in near.into_iter().enumerate() {
            for &f in &self.corner_tri[self.first[v as usize] as usize..self.first[v as usize + 1] as usize] {
                let tri = self.tris[f as usize];
                // A triangle around both was measured with the first.
                if i == 0 || !tri.contains(&near[0]) {
                    around.push((f, tri));
                }
            }
        }
        let at: SmallVec<[[[f32; 3]; 3]; 24]> = around.iter().map(|(_, tri)| tri.map(|u| self.positions[u as usize])).collect();
        let mut best = (f64::INFINITY, u32::MAX, [0u32; 3], [1.0, 0.0, 0.0]);
        for (&(f, tri), q) in around.iter().zip(&at) {
            let (w, d) = point_triangle_closest(p, q.map(|x| norm.to_unit(x)));
            if d < best.0 || (d == best.0 && f < best.1) {
                best = (d, f, tri, w);
            }
        }
        let l = best.2.map(|u| &self.looks[u as usize]);
        Look::blend(l, best.3)
    }

    fn release(&self) {
        self.looks.release();
        self.first.release();
        self.corner_tri.release();
    }
}

/// Rims larger than this many triangles are not kept (72 bytes each plus
/// the grid); flap errors are then not measured.
pub const MAX_RIM_TRIANGLES: usize = 1 << 20;

const BOUNDARY: u8 = 1;
const SEAM: u8 = 2;

/// The attribute state while simplifying.
struct Attrs {
    quadrics: AttributeQuadrics,
    /// Per corner (`3 t + k`), its wedge.
    wedge: ScratchVec<u32>,
    /// Values per wedge: the input's, then each merged wedge's.
    values: ScratchVec<f32>,
    /// The log's wedge pool (see `WedgeLog`).
    pool: ScratchVec<u32>,
}

/// How a collapse merges wedges: classes of the endpoints' wedges, joined
/// across the removed triangles and where values are alike (`alike`).
struct WedgeMerge {
    classes: SmallVec<[SmallVec<[u32; 4]>; 4]>,
    valid: bool,
    /// A source on three or more sides of seams never merges.
    locked: bool,
}

/// Corners whose normals differ by less than this (and whose other
/// attributes agree) are one side of a seam: faceted normals merge, hard
/// edges stay. Degrees.
pub const CREASE_ANGLE_DEG: f64 = 30.0;

/// Whether two wedges' values may merge: normals within the crease angle,
/// uv and colours equal (to 1e-5 and half a colour step).
fn alike(layout: jnd_storage::jpm::AttributeLayout, a: &[f32], b: &[f32]) -> bool {
    let mut ok = true;
    if let Some(o) = layout.normal_at() {
        let dot = |x: &[f32], y: &[f32]| (0..3).map(|j| x[o + j] as f64 * y[o + j] as f64).sum::<f64>();
        // Input normals need not be unit length.
        ok &= dot(a, b) >= CREASE_ANGLE_DEG.to_radians().cos() * (dot(a, a) * dot(b, b)).sqrt();
    }
    if let Some(o) = layout.uv_at() {
        ok &= (0..2).all(|j| (a[o + j] - b[o + j]).abs() <= 1e-5 * a[o + j].abs().max(1.0));
    }
    if let Some(o) = layout.color_at() {
        ok &= (0..4).all(|j| (a[o + j] - b[o + j]).abs() <= 0.5 / 255.0);
    }
    ok
}

/// A triangle's unit normal; none when it has no area.
fn unit_normal(p: [[f64; 3]; 3]) -> Option<[f64; 3]> {
    let n = cross(sub(p[1], p[0]), sub(p[2], p[0]));
    let l = norm(n);
    (l > 1e-300).then(|| n.map(|c| c / l))
}

/// The corner `k` of `tri` whose edge to the next corner is `a`–`b`.
fn edge_corner(tri: [u32; 3], a: u32, b: u32) -> Option<usize> {
    (0..3).find(|&k| (tri[k] == a && tri[(k + 1) % 3] == b) || (tri[k] == b && tri[(k + 1) % 3] == a))
}

/// The shape of triangle `p` given twice its area: 1 equilateral, 0 flat.
fn quality(p: [[f64; 3]; 3], area2: f64) -> f64 {
    let l: f64 = (0..3).map(|k| { let e = sub(p[(k + 1) % 3], p[k]); dot(e, e) }).sum();
    if l <= 0.0 { 0.0 } else { 2.0 * 3f64.sqrt() * area2 / l }
}

/// The rim of [`Mesh::rim`]: original triangles touching a vertex within
/// one edge of a boundary vertex.
fn rim_grid(m: &Mesh, tris: &[[u32; 3]]) -> Option<crate::hausdorff::Grid> {
    let n = m.flags.len();
    let mut near = vec![false; n];
    for (v, near_v) in near.iter_mut().enumerate() {
        *near_v = m.is_boundary_vertex(v as u32);
    }
    if !near.iter().any(|&b| b) {
        return None;
    }
    let ring: Vec<u32> = tris.iter().filter(|t| t.iter().any(|&v| near[v as usize])).flatten().copied().collect();
    for v in ring {
        near[v as usize] = true;
    }
    let rim: Vec<[[f64; 3]; 3]> = tris.iter().filter(|t| t.iter().any(|&v| near[v as usize])).map(|t| t.map(|v| m.unit[v as usize])).collect();
    (rim.len() <= MAX_RIM_TRIANGLES).then(|| crate::hausdorff::Grid::from_triangles(rim))
}

/// A tested candidate.
#[derive(Clone, Copy)]
struct Candidate {
    source: u32,
    target: u32,
    place: [f64; 3],
    /// The priority: geometric and attribute error over the weight.
    error: f64,
    /// Its geometric part alone (what a split records as its error).
    geometric: f64,
    /// Perceptual: the split distance its record carries from an earlier
    /// test, the edge's generation unchanged since (not tested again).
    known_split: Option<f32>,
    /// Once found valid in a block: what its split records of the star
    /// (`Mesh::star_shape`), found in the block's parallel test.
    shape: Option<StarShape>,
}

/// The cone of the normals a collapse changes, before and after it, and
/// its star's radius about the target's old place (object units).
#[derive(Clone, Copy)]
struct StarShape {
    cone: NormalCone,
    radius: f64,
}

/// The verdict on a collapse.
#[derive(Clone, Copy, PartialEq, Debug)]
enum Check {
    Valid,
    /// Invalid now; a collapse nearby may change that.
    Retry,
    /// Its place flips or slivers a triangle; another place may not
    /// (`Mesh::placed_elsewhere`), else as `Retry`.
    Placement,
    /// Invalid for good (a boundary rule, a closed piece at its minimum).
    Never,
}

/// What a popped record turned into.
enum Popped {
    /// An endpoint is gone: the edge no longer exists (or has a newer record).
    Gone,
    /// Its edge changed since and now costs more than this block covers:
    /// back into the queue with its actual priority.
    Back(CollapseRecord),
    /// Tested now: the current record, the candidate, and the verdict.
    Tested(CollapseRecord, Candidate, Result<f64, Check>),
}

/// The corners of one vertex's list.
struct Corners<'a> {
    next: &'a [u32],
    at: u32,
}

impl Iterator for Corners<'_> {
    type Item = u32;
    fn next(&mut self) -> Option<u32> {
        (self.at != NONE).then(|| {
            let c = self.at;
            self.at = self.next[c as usize];
            c
        })
    }
}

impl Mesh {
    fn corners(&self, v: u32) -> Corners<'_> {
        Corners { next: &self.next, at: self.head[v as usize] }
    }

    /// Live triangles around `v`.
    fn tris_around(&self, v: u32) -> impl Iterator<Item = u32> + '_ {
        self.corners(v).map(|c| c / 3)
    }

    /// The other two vertices of corner `c`'s triangle, in its order.
    fn others(&self, c: u32) -> [u32; 2] {
        let (tri, k) = (self.tris[(c / 3) as usize], (c % 3) as usize);
        [tri[(k + 1) % 3], tri[(k + 2) % 3]]
    }

    /// Vertices sharing a triangle with `v`, ascending.
    fn neighbors(&self, v: u32) -> Ring {
        let mut n = Ring::new();
        for c in self.corners(v) {
            // Rings are small: a linear scan beats sorting duplicates away.
            for u in self.others(c) {
                if !n.contains(&u) {
                    n.push(u);
                }
            }
        }
        n.sort_unstable();
        n
    }

    /// Triangles around `v` that use edge `v`–`u`.
    fn edge_tris(&self, v: u32, u: u32) -> impl Iterator<Item = u32> + '_ {
        self.tris_around(v).filter(move |&t| self.tris[t as usize].contains(&u))
    }

    fn is_boundary_edge(&self, a: u32, b: u32) -> bool {
        self.edge_tris(a, b).count() == 1
    }

    fn is_boundary_vertex(&self, v: u32) -> bool {
        self.flags[v as usize] & BOUNDARY != 0
    }

    fn is_seam_vertex(&self, v: u32) -> bool {
        self.flags[v as usize] & SEAM != 0
    }

    /// The distinct wedges of `v`'s corners.
    fn wedges_of(&self, a: &Attrs, v: u32) -> SmallVec<[u32; 4]> {
        let mut w = SmallVec::new();
        for c in self.corners(v) {
            let x = a.wedge[c as usize];
            if !w.contains(&x) {
                w.push(x);
            }
        }
        w
    }

    /// The wedge of `v`'s corner in triangle `f`.
    fn wedge_at(&self, a: &Attrs, f: u32, v: u32) -> u32 {
        let k = self.tris[f as usize].iter().position(|&u| u == v).expect("vertex of its triangle");
        a.wedge[3 * f as usize + k]
    }

    /// The values of wedge `w`.
    fn wedge_value<'a>(&self, a: &'a Attrs, w: u32) -> &'a [f32] {
        let k = a.quadrics.layout().components();
        &a.values[w as usize * k..(w as usize + 1) * k]
    }

    /// How many sides of seams `v`'s wedges make (classes of alike wedges).
    fn seam_sides(&self, a: &Attrs, v: u32) -> usize {
        let w = self.wedges_of(a, v);
        let layout = a.quadrics.layout();
        let mut root: SmallVec<[usize; 8]> = (0..w.len()).collect();
        for i in 0..w.len() {
            for j in 0..i {
                if alike(layout, self.wedge_value(a, w[i]), self.wedge_value(a, w[j])) {
                    root[i] = root[j];
                    break;
                }
            }
        }
        (0..w.len()).filter(|&i| root[i] == i).count()
    }

    /// Which wedges collapsing `s` into `t` merges. Valid when every
    /// source wedge joins a target wedge and two wedges of one vertex join
    /// only where they are alike, so no seam is crossed.
    fn wedge_merge(&self, a: &Attrs, s: u32, t: u32) -> WedgeMerge {
        let layout = a.quadrics.layout();
        let tw = self.wedges_of(a, t);
        let nt = tw.len();
        let mut nodes: SmallVec<[u32; 8]> = tw.into_iter().collect();
        nodes.extend(self.wedges_of(a, s));
        let mut root: SmallVec<[usize; 8]> = (0..nodes.len()).collect();
        fn find(root: &mut [usize], mut i: usize) -> usize {
            while root[i] != i {
                root[i] = root[root[i]];
                i = root[i];
            }
            i
        }
        let join = |root: &mut SmallVec<[usize; 8]>, i: usize, j: usize| {
            let (ri, rj) = (find(root, i), find(root, j));
            if ri != rj {
                root[ri.max(rj)] = ri.min(rj);
            }
        };
        for f in self.edge_tris(s, t) {
            let (ws, wt) = (self.wedge_at(a, f, s), self.wedge_at(a, f, t));
            let i = nodes.iter().position(|&w| w == wt).expect("target wedge");
            let j = nt + nodes[nt..].iter().position(|&w| w == ws).expect("source wedge");
            join(&mut root, i, j);
        }
        for i in 0..nodes.len() {
            for j in 0..i {
                if alike(layout, self.wedge_value(a, nodes[i]), self.wedge_value(a, nodes[j])) {
                    join(&mut root, i, j);
                }
            }
        }
        let mut valid = true;
        let mut classes: SmallVec<[SmallVec<[u32; 4]>; 4]> = SmallVec::new();
        for r in 0..nodes.len() {
            if find(&mut root, r) != r {
                continue;
            }
            let members: SmallVec<[usize; 4]> = (0..nodes.len()).filter(|&i| find(&mut root, i) == r).collect();
            // A source-only class would move a seam; two unlike wedges of
            // one vertex joined would erase one.
            valid &= members.iter().any(|&i| i < nt);
            for (x, &i) in members.iter().enumerate() {
                for &j in &members[..x] {
                    if (i < nt) == (j < nt) && !alike(layout, self.wedge_value(a, nodes[i]), self.wedge_value(a, nodes[j])) {
                        valid = false;
                    }
                }
            }
            classes.push(members.iter().map(|&i| nodes[i]).collect());
        }
        WedgeMerge { classes, valid, locked: self.seam_sides(a, s) >= 3 }
    }

    /// Attribute error of collapsing `s` into `t` at `p`.
    fn attribute_error(&self, s: u32, t: u32, p: [f64; 3]) -> f64 {
        let Some(a) = &self.attrs else { return 0.0 };
        self.wedge_merge(a, s, t).classes.iter().map(|c| a.quadrics.error(c, p)).sum()
    }

    /// The best collapse of edge `a`–`b` and its error, without validity checks.
    fn price(&self, a: u32, b: u32) -> Candidate {
        let q = self.quadric[a as usize].sum(&self.quadric[b as usize]);
        let (ba, bb) = (self.is_boundary_vertex(a), self.is_boundary_vertex(b));
        let (sa, sb) = (self.is_seam_vertex(a), self.is_seam_vertex(b));
        let (pa, pb) = (self.unit[a as usize], self.unit[b as usize]);
        // The higher index goes away unless one endpoint must stay: a
        // boundary vertex, else a seam vertex, keeps its place.
        let (hi, lo) = if a > b { (a, b) } else { (b, a) };
        let attr = |s: u32, t: u32, p: [f64; 3]| self.attribute_error(s, t, p);
        // (source, target, place, attribute error at the place)
        let (source, target, place, attr_error) = if ba != bb || sa != sb {
            let keep_a = if ba != bb { ba } else { sa };
            let (s, t, p) = if keep_a { (b, a, pa) } else { (a, b, pb) };
            (s, t, p, attr(s, t, p))
        } else if (ba && self.is_boundary_edge(a, b)) || sa {
            // Along a boundary or seam the survivor takes one endpoint's
            // place, so such vertices never leave their original polyline
            // and corners (zero error for their own planes) stay put.
            let (at_lo, at_hi) = (if lo == a { pa } else { pb }, if hi == a { pa } else { pb });
            let (e_lo, e_hi) = (attr(hi, lo, at_lo), attr(lo, hi, at_hi));
            // Keep the lower index where both places cost the same.
            if q.error(at_lo) + e_lo <= q.error(at_hi) + e_hi { (hi, lo, at_lo, e_lo) } else { (lo, hi, at_hi, e_hi) }
        } else {
            let p = q.placement(pa, pb).0;
            (hi, lo, p, attr(hi, lo, p))
        };
        self.priced(&q, source, target, place, attr_error)
    }

    /// The candidate merging `source` into `target` at `place`, `q` their
    /// quadric sum and `attr_error` the attribute error there.
    fn priced(&self, q: &Quadric, source: u32, target: u32, place: [f64; 3], attr_error: f64) -> Candidate {
        // A mean squared distance (quadric error over its weight), so
        // small and large triangles compete on distance; and at least a
        // share of either endpoint's own, so a large region merged in does
        // not hide a small one moved far.
        let e = q.error(place);
        let (error, geometric) = if q.w() > 0.0 {
            let own = self.own_error(source, place).max(self.own_error(target, place));
            (((e + attr_error) / q.w()).max(OWN_REGION_SHARE * own + attr_error / q.w()), self.deviation(e, q.w(), source, target, place))
        } else {
            (0.0, 0.0)
        };
        let flap = self.flap_error(source, target, place, error);
        Candidate { source, target, place, error: error.max(flap), geometric: geometric.max(flap), known_split: None, shape: None }
    }

    /// The mean squared distance (unit cube) from `p` to the face planes
    /// merged into `v` alone, its boundary lines' constraints left out
    /// (they have no area; 0 for a vertex with none).
    fn own_error(&self, v: u32, p: [f64; 3]) -> f64 {
        let q = &self.quadric[v as usize];
        if q.w() <= 0.0 {
            return 0.0;
        }
        let slot = self.line_slot[v as usize];
        let along = if slot == NONE { 0.0 } else { self.lines[slot as usize].error(p) };
        (q.error(p) - along).max(0.0) / q.w()
    }

    /// Where `c`'s optimal place flips or slivers a triangle
    /// (`Check::Placement`): the collapse of an interior edge with the
    /// survivor left where it is, if that passes the check. (Of the
    /// fallbacks measured on the shared scans, docs/simplification.md, the
    /// only one that made no row miss a goal it had met.) Edges onto or
    /// along a boundary or seam already sit at an endpoint.
    fn placed_elsewhere(&self, c: &Candidate) -> Option<Candidate> {
        let (s, t) = (c.source, c.target);
        let fixed = self.is_boundary_vertex(s) || self.is_boundary_vertex(t) || self.is_seam_vertex(s) || self.is_seam_vertex(t);
        let place = self.unit[t as usize];
        if fixed || place == c.place {
            return None;
        }
        let q = self.quadric[s as usize].sum(&self.quadric[t as usize]);
        let other = self.priced(&q, s, t, place, self.attribute_error(s, t, place));
        (self.check(&other) == Check::Valid).then_some(other)
    }

    /// The mean squared deviation (unit cube) merging `a` and `b` at `p`
    /// stands for, `error` and `weight` their quadric sum's (error at `p`,
    /// face area): over the faces' planes, plus over
    /// the boundary lines' constraint planes with their own weight where an
    /// end is on a boundary. In the priority the constraints count error but
    /// no area, to hold boundaries in place; reported as an error, that
    /// would overstate a boundary collapse (two-cylinder-engine, with the
    /// constraints 100 times heavier then: several times).
    fn deviation(&self, error: f64, weight: f64, a: u32, b: u32, p: [f64; 3]) -> f64 {
        let (sa, sb) = (self.line_slot[a as usize], self.line_slot[b as usize]);
        if sa == NONE && sb == NONE {
            return error / weight;
        }
        let mut lines = Quadric::default();
        for slot in [sa, sb] {
            if slot != NONE {
                lines.add(&self.lines[slot as usize]);
            }
        }
        if lines.w() <= 0.0 {
            return error / weight;
        }
        let along = lines.error(p);
        (error - along).max(0.0) / weight + along / lines.w()
    }

    /// Squared distance (unit cube) from the original surface to the
    /// centroid of each triangle the collapse leaves with all three corners
    /// on a boundary, the largest of them (0 when there is none).
    ///
    /// Vertex quadrics cannot see such a *flap*: its corners stay on their
    /// boundary, so their error is small, while over several collapses along
    /// a rim the triangle can come to lie across the opening. Measured
    /// against the current surface each step looks small (the surface drifts
    /// with it), so the reference is the original rim. On
    /// bunny10k_textured at 10 % one flap made the whole 3.4 % Hausdorff
    /// maximum. The rim holds the original triangles within two rings of a
    /// boundary; a distance to part of the surface is never smaller than to
    /// all of it, so this can only overstate.
    ///
    /// Distances up to `floor` (squared) are not resolved: they do not
    /// change the priority, and the search stops at the first one.
    fn flap_error(&self, source: u32, target: u32, place: [f64; 3], floor: f64) -> f64 {
        let Some(rim) = &self.rim else { return 0.0 };
        if !self.is_boundary_vertex(target) {
            return 0.0;
        }
        let mut worst = 0.0f64;
        for f in self.tris_around(source) {
            let tri = self.tris[f as usize];
            if tri.contains(&target) || !tri.iter().all(|&u| u == source || self.is_boundary_vertex(u)) {
                continue;
            }
            let corners = tri.map(|u| if u == source { place } else { self.unit[u as usize] });
            let c = [0, 1, 2].map(|k| (corners[0][k] + corners[1][k] + corners[2][k]) / 3.0);
            // Below 1e−6 of the unit cube nothing is worth resolving.
            worst = worst.max(rim.closest_or_below(c, floor.max(worst).max(1e-12).sqrt()).powi(2));
        }
        worst
    }

    /// Whether `c` may be applied to the current mesh, and if not, whether
    /// a change nearby could make it valid later.
    fn check(&self, c: &Candidate) -> Check {
        let (s, t) = (c.source, c.target);
        if self.alive[s as usize] == 0 || self.alive[t as usize] == 0 {
            return Check::Never;
        }
        // Each end's triangles and neighbours, read once.
        let star_of = |v: u32| {
            let mut tris: SmallVec<[(u32, [u32; 3]); 16]> = SmallVec::new();
            let mut ring = Ring::new();
            for c in self.corners(v) {
                tris.push((c / 3, self.tris[(c / 3) as usize]));
                for u in self.others(c) {
                    if !ring.contains(&u) {
                        ring.push(u);
                    }
                }
            }
            (tris, ring)
        };
        let ((ts, ns), (tt, nt)) = (star_of(s), star_of(t));
        let shared: SmallVec<[u32; 4]> = ts.iter().filter(|(_, tri)| tri.contains(&t)).map(|&(f, _)| f).take(3).collect();
        if shared.is_empty() || shared.len() > 2 {
            return Check::Retry;
        }
        // Link condition: the endpoints' only common neighbours are the
        // vertices opposite their edge (or, closing a hole, that and the
        // hole's third vertex).
        let common = ns.iter().filter(|u| nt.contains(u)).count();
        if common != shared.len() && !(common == 2 && shared.len() == 1 && self.closes_hole(s, t, c.place, shared[0], (&ts, &ns), (&tt, &nt))) {
            return Check::Retry;
        }
        // Seams only along themselves (seam flags never change either).
        if let Some(a) = &self.attrs {
            let m = self.wedge_merge(a, s, t);
            if !m.valid {
                let settled = m.locked || (self.is_seam_vertex(s) && !self.is_seam_vertex(t));
                return if settled { Check::Never } else { Check::Retry };
            }
        }
        // Boundaries only along themselves.
        let boundary_edge = shared.len() == 1;
        // (A boundary flag is only ever cleared, and then the vertex's
        // edges are queued afresh, so this verdict stands.)
        if !boundary_edge && self.is_boundary_vertex(s) {
            return Check::Never;
        }
        // A tetrahedron or smaller closed piece must not collapse further.
        // (A boundary vertex with two neighbours is an ear: collapsing it
        // along the boundary removes its triangle. An open piece can so
        // shrink to nothing, its lone triangle's collapse leaving two
        // vertices without triangles; the mesh's last triangle stays,
        // `BlockRun::apply_block`. Two ends of three neighbours each make a
        // tetrahedron only off the boundary: an interior vertex of three
        // triangles merges into a boundary one, leaving one triangle.)
        let tetrahedron = ns.len() == 3 && nt.len() == 3 && !self.is_boundary_vertex(t);
        let too_small = !boundary_edge && (ns.len() <= 2 || nt.len() <= 2 || tetrahedron);
        if too_small {
            return Check::Never;
        }
        // No flips, no new slivers.
        for &(f, tri) in ts.iter().chain(&tt) {
            if shared.contains(&f) {
                continue;
            }
            let before = tri.map(|u| self.unit[u as usize]);
            let after = [0, 1, 2].map(|k| if tri[k] == s || tri[k] == t { c.place } else { before[k] });
            let n0 = cross(sub(before[1], before[0]), sub(before[2], before[0]));
            let n1 = cross(sub(after[1], after[0]), sub(after[2], after[0]));
            let (l0, l1) = (dot(n0, n0).sqrt(), dot(n1, n1).sqrt());
            if l1 <= 1e-14 * (1.0 + l0) {
                return Check::Placement;
            }
            if l0 > 0.0 && dot(n0, n1) < MAX_NORMAL_TURN_COS * l0 * l1 {
                return Check::Placement;
            }
            // (`l0`, `l1` are twice the areas; the old shape only matters
            // for a new sliver.)
            let q1 = quality(after, l1);
            if q1 < MIN_QUALITY && q1 < quality(before, l0) {
                return Check::Placement;
            }
        }
        Check::Valid
    }

    /// Whether the boundary edge `s`–`t` (its triangle `shared`) closes a
    /// hole: with a third vertex `c` it makes a boundary loop of three
    /// edges, `s` and `t` are on no other boundary edge, no two triangles
    /// after the collapse (to `place`) have the same corners, and the two
    /// that come to share the new edge do not fold onto each other. Then
    /// `s`–`c` and `t`–`c` become one interior edge, the loop is gone and
    /// the mesh stays manifold (a tube's end, shrunk to a triangle, closes
    /// into a cap; the Euler characteristic rises by one). The stars are
    /// each end's triangles and neighbours, as `check` read them.
    fn closes_hole(&self, s: u32, t: u32, place: [f64; 3], shared: u32, (ts, ns): (&[(u32, [u32; 3])], &[u32]), (tt, nt): (&[(u32, [u32; 3])], &[u32])) -> bool {
        if !self.close_holes {
            return false;
        }
        let opposite = self.tris[shared as usize].into_iter().find(|&v| v != s && v != t);
        let Some(&c) = ns.iter().find(|&&u| Some(u) != opposite && nt.contains(&u)) else { return false };
        let boundary_edges = |v: u32, ring: &[u32]| ring.iter().filter(|&&u| self.is_boundary_edge(v, u)).count();
        if !self.is_boundary_edge(s, c) || !self.is_boundary_edge(t, c) || boundary_edges(s, ns) != 2 || boundary_edges(t, nt) != 2 {
            return false;
        }
        // A duplicate would fold a piece flat onto itself (a fan of three
        // triangles round the hole closes into two back to back).
        let mut after: SmallVec<[[u32; 3]; 32]> = ts
            .iter()
            .chain(tt.iter().filter(|(_, tri)| !tri.contains(&s)))
            .filter(|&&(f, _)| f != shared)
            .map(|&(_, tri)| {
                let mut k = tri.map(|v| if v == s { t } else { v });
                k.sort_unstable();
                k
            })
            .collect();
        let n = after.len();
        after.sort_unstable();
        after.dedup();
        if after.len() != n {
            return false;
        }
        // The triangles on `s`–`c` and `t`–`c`, with `t` at `place`: their
        // normals may not turn towards each other by more than a flip
        // allows (a flat disc closed would lie on itself).
        let normal_on = |star: &[(u32, [u32; 3])], v: u32| {
            star.iter().find(|(_, tri)| tri.contains(&v) && tri.contains(&c)).map(|&(_, tri)| {
                let p = tri.map(|u| if u == s || u == t { place } else { self.unit[u as usize] });
                cross(sub(p[1], p[0]), sub(p[2], p[0]))
            })
        };
        match (normal_on(ts, s), normal_on(tt, t)) {
            (Some(a), Some(b)) => dot(a, b) >= -MAX_NORMAL_TURN_COS * dot(a, a).sqrt() * dot(b, b).sqrt(),
            _ => false,
        }
    }

    /// After a collapse into `t` along a boundary: `t` and those of its
    /// neighbours on no boundary edge any more (a hole closed) lose their
    /// boundary flag and are returned, their edges to be queued afresh
    /// (their verdicts and places depended on the flag).
    fn left_the_boundary(&mut self, t: u32) -> SmallVec<[u32; 4]> {
        let mut left = SmallVec::new();
        let mut near = self.neighbors(t);
        near.push(t);
        for v in near {
            if self.is_boundary_vertex(v) && !self.neighbors(v).into_iter().any(|u| self.is_boundary_edge(v, u)) {
                self.flags[v as usize] &= !BOUNDARY;
                left.push(v);
            }
        }
        left
    }

    /// `c`'s [`StarShape`], read from the mesh before the collapse: the
    /// normals of the triangles around either end, then of the target's
    /// after it (the source's first, as `apply` splices them), and the
    /// farthest of their corners. A collapse applied before it in its block
    /// leaves both as they are: it changes nothing within one ring of `c`'s
    /// ends (`keep_independent`, the stamps of `BlockRun::apply_block`,
    /// the marks a double-buffered block avoids).
    fn star_shape(&self, c: &Candidate) -> StarShape {
        let (s, t) = (c.source, c.target);
        let from = self.unit[t as usize];
        let mut normals: SmallVec<[[f64; 3]; 32]> = SmallVec::new();
        let mut radius: f64 = 0.0;
        for after in [false, true] {
            for f in self.tris_around(s).chain(self.tris_around(t)) {
                let tri = self.tris[f as usize];
                if after && tri.contains(&s) && tri.contains(&t) {
                    continue;
                }
                let p = tri.map(|v| if after && (v == s || v == t) { c.place } else { self.unit[v as usize] });
                normals.extend(unit_normal(p));
                for q in p {
                    radius = radius.max(dot(sub(q, from), sub(q, from)));
                }
            }
        }
        StarShape { cone: NormalCone::bounding(&normals), radius: radius.sqrt() / self.norm.scale }
    }

    /// The triangles around `s` or `t`, ascending (one around `t` that
    /// holds `s` is also around `s`).
    fn star_tris(&self, s: u32, t: u32) -> Ring {
        let mut all: Ring = self.tris_around(s).collect();
        all.extend(self.tris_around(t).filter(|&f| !self.tris[f as usize].contains(&s)));
        all.sort_unstable();
        all
    }

    /// The triangles around the edge, the survivors, and the survivors'
    /// geometry once the collapse has moved its vertex to `c.place`.
    fn star(&self, c: &Candidate) -> (Ring, Ring, SmallVec<[[[f64; 3]; 3]; 32]>) {
        let (s, t) = (c.source, c.target);
        let all = self.star_tris(s, t);
        let survivors: Ring = all.iter().copied().filter(|&f| { let tri = self.tris[f as usize]; !(tri.contains(&s) && tri.contains(&t)) }).collect();
        let geom = survivors
            .iter()
            .map(|&f| self.tris[f as usize].map(|u| if u == s || u == t { c.place } else { self.unit[u as usize] }))
            .collect();
        (all, survivors, geom)
    }

    /// The tracked bound's distance for this (valid) collapse, or `None`
    /// beyond its limit.
    fn within_bound(&self, c: &Candidate, b: &ErrorBound) -> Option<f64> {
        let (all, survivors, geom) = self.star(c);
        let moved = norm(sub(self.unit[c.source as usize], c.place)).max(norm(sub(self.unit[c.target as usize], c.place)));
        b.check(&all, &survivors, &geom, moved)
    }

    fn generation_of(&self, s: u32, t: u32) -> u32 {
        self.generation[s as usize].wrapping_add(self.generation[t as usize])
    }

    /// The corners `3 f + k` whose edge to the next corner is `a`–`b`.
    fn edge_corners(&self, a: u32, b: u32) -> impl Iterator<Item = usize> + '_ {
        self.edge_tris(a, b).filter_map(move |f| edge_corner(self.tris[f as usize], a, b).map(|k| 3 * f as usize + k))
    }

    /// The largest distance from `place` to a neighbour of `s` or `t`
    /// (their collapse's star radius), object units.
    fn star_radius(&self, s: u32, t: u32, place: [f64; 3]) -> f64 {
        // The largest squared distance, one root (the same value).
        let mut r2: f64 = 0.0;
        for v in [s, t] {
            for c in self.corners(v) {
                for u in self.others(c) {
                    if u != s && u != t {
                        let d = sub(self.unit[u as usize], place);
                        r2 = r2.max(dot(d, d));
                    }
                }
            }
        }
        r2.sqrt() / self.norm.scale
    }

    /// The smaller tested split distance per star radius its triangles
    /// hold for edge `a`–`b` (0 when one holds none).
    fn edge_hint(&self, hints: &[f32], a: u32, b: u32) -> f32 {
        self.edge_corners(a, b).map(|c| hints[c]).reduce(f32::min).unwrap_or(0.0)
    }

    /// The record to queue for edge `a`–`b` (see `hinted`).
    fn fresh_record(&self, a: u32, b: u32) -> CollapseRecord {
        let c = self.price(a, b);
        self.hinted(self.record(&c), &c)
    }

    /// Record `r` of candidate `c`, priced now. Perceptual metric: where
    /// the edge's triangles hold a tested distance, and its estimate from
    /// it (`HINT_SHARE`) lies above the geometric floor, the record carries
    /// the estimate and the complement of the edge's generation, so it is
    /// tested when it comes up, not trusted (the estimate is no bound:
    /// like a record whose edge changed, it may come up late).
    fn hinted(&self, r: CollapseRecord, c: &Candidate) -> CollapseRecord {
        match &self.edge_hints {
            Some(h) => {
                let hint = self.edge_hint(h, c.source, c.target);
                let estimate = if hint > 0.0 { estimate_from_hint(hint, self.star_radius(c.source, c.target, c.place)) } else { 0.0 };
                backed_off(r, estimate as f32, r.generation)
            }
            None => r,
        }
    }

    fn record(&self, c: &Candidate) -> CollapseRecord {
        let priority = match self.distance_factor {
            Some(k) => k * self.distance_bound(c),
            None => c.error,
        };
        CollapseRecord { priority: priority as f32, target: c.target, source: c.source, generation: self.generation_of(c.source, c.target) }
    }

    /// Perceptual metric: the records of edges not yet collapsed, each
    /// tested on the spot (`candidates` in vertex order, so the tests' reads
    /// of the mesh stay in cache, where the loop's blocks read scattered
    /// vertices). A valid collapse's record carries its split distance and
    /// the edge's generation, so it stands until the edge changes; an
    /// invalid one (or one beyond the tracked bound) keeps its geometric
    /// floor and is checked again when it comes up. The split distances go
    /// into the edge hints, as the loop's tests do.
    fn first_tests(&mut self, candidates: Vec<Candidate>, visual: &PerceptualModel, original: &OriginalSurface, bound: Option<&ErrorBound>, stamp: &[u32]) -> Vec<CollapseRecord> {
        let k = self.distance_factor.expect("the perceptual metric has a distance factor");
        let this = &*self;
        let mut records: Vec<CollapseRecord> = candidates.par_iter().map(|c| this.record(c)).collect();
        let (tests, looks): (Vec<(usize, f64, EdgeCorners)>, Vec<CollapseLooks>) = candidates
            .par_iter()
            .enumerate()
            .filter_map(|(i, c)| {
                if this.check(c) != Check::Valid {
                    return None;
                }
                let deviation = match bound {
                    Some(b) => this.within_bound(c, b)? / this.norm.scale,
                    None => this.distance_bound(c),
                };
                let (looks, corners) = this.looks(c, original, stamp);
                Some(((i, k * deviation, corners), looks))
            })
            .unzip();
        let floors: Vec<f64> = tests.iter().map(|t| t.1).collect();
        let splits = visual.collapse_distances(&looks, &floors);
        let mut found = Vec::with_capacity(tests.len());
        for (((i, _, corners), split), l) in tests.into_iter().zip(splits).zip(&looks) {
            records[i].priority = split as f32;
            found.push((corners, per_radius(split, l.radius)));
        }
        self.note_splits(found);
        records
    }

    /// Perceptual metric: each tested edge's split distance per star
    /// radius into the corners that name it (see `edge_hints`).
    fn note_splits(&mut self, found: Vec<(EdgeCorners, f32)>) {
        if let Some(hints) = self.edge_hints.as_mut() {
            for (at, ratio) in found {
                for corner in at {
                    hints[corner] = ratio;
                }
            }
        }
    }

    /// The look of live vertex `v` now (curvatures per object unit): the
    /// area-weighted normal of its live triangles, and each neighbour once
    /// per triangle it shares with `v` (curvatures are extremes over the
    /// ring, which repeats leave alone), in one walk of its corners.
    fn look_now(&self, v: u32) -> Look {
        let at = self.unit[v as usize];
        let mut n = [0.0; 3];
        let mut ring: SmallVec<[[f64; 3]; 64]> = SmallVec::new();
        for c in self.corners(v) {
            let (tri, k) = (self.tris[(c / 3) as usize], (c % 3) as usize);
            let mut p = [at; 3];
            for j in [(k + 1) % 3, (k + 2) % 3] {
                p[j] = self.unit[tri[j] as usize];
                ring.push(p[j]);
            }
            let x = cross(sub(p[1], p[0]), sub(p[2], p[0]));
            n = [n[0] + x[0], n[1] + x[1], n[2] + x[2]];
        }
        let n = crate::perceptual::frame::normalize(n);
        let (lo, hi, tors) = curvatures(at, n, &ring);
        let k = self.norm.scale;
        Look { normal: n, kappa_lo: lo * k, kappa_hi: hi * k, torsion: tors * k, colour: self.colour_now(v), material: 0 }
    }

    /// What the perceptual test compares for a (valid) collapse: at the
    /// new vertex, the original surface's look at the closest point of the
    /// original triangles around the endpoints (`original`), the current
    /// mesh's at the closest point of the star, and its own on the new
    /// star (colour interpolated along the edge); with them the corners
    /// of the edge's triangles whose edge to the next corner is the
    /// collapsed one (see `edge_hints`).
    ///
    /// `stamp` is non-zero for vertices whose 1-ring a collapse changed:
    /// where neither end's is, the star is the original surface there, and
    /// where the closest triangle's corners' are not either, their looks
    /// are the original ones, so the two looks are the same and the
    /// original one is not searched for (both searches take the first of
    /// equally close triangles in index order).
    fn looks(&self, c: &Candidate, original: &OriginalSurface, stamp: &[u32]) -> (CollapseLooks, EdgeCorners) {
        let (s, t) = (c.source, c.target);
        // One pass over the star: the new star's normal and ring, and the
        // closest point of the old star.
        let all = self.star_tris(s, t);
        let mut n = [0.0; 3];
        let mut ring: SmallVec<[[f64; 3]; 64]> = SmallVec::new();
        let mut best = (f64::INFINITY, [0u32; 3], [0.0; 3]);
        let mut corners = SmallVec::new();
        // (Read first, measured after, as in `look_at`.)
        let geometry: SmallVec<[([u32; 3], [[f64; 3]; 3]); 24]> = all
            .iter()
            .map(|&f| {
                let tri = self.tris[f as usize];
                (tri, tri.map(|v| self.unit[v as usize]))
            })
            .collect();
        for (&f, &(tri, before)) in all.iter().zip(&geometry) {
            let (w, d) = point_triangle_closest(c.place, before);
            if d < best.0 {
                best = (d, tri, w);
            }
            if let Some(k) = edge_corner(tri, s, t) {
                corners.push(3 * f as usize + k);
                continue;
            }
            let after = [0, 1, 2].map(|k| if tri[k] == s || tri[k] == t { c.place } else { before[k] });
            let x = cross(sub(after[1], after[0]), sub(after[2], after[0]));
            n = [n[0] + x[0], n[1] + x[1], n[2] + x[2]];
            // Repeats stay: curvatures and the radius are extremes.
            for p in after {
                if p != c.place {
                    ring.push(p);
                }
            }
        }
        let n = crate::perceptual::frame::normalize(n);
        let (lo, hi, tors) = curvatures(c.place, n, &ring);
        let radius = ring.iter().map(|&p| norm(sub(p, c.place))).fold(0.0, f64::max) / self.norm.scale;
        let (ds, dt) = (norm(sub(c.place, self.unit[s as usize])), norm(sub(c.place, self.unit[t as usize])));
        let w = if ds + dt > 0.0 { (ds / (ds + dt)) as f32 } else { 0.5 };
        let (cs, ct) = (self.colour_now(s), self.colour_now(t));
        let colour = [0, 1, 2].map(|k| w * ct[k] + (1.0 - w) * cs[k]);
        let k = self.norm.scale;
        let new = Look { normal: n, kappa_lo: lo * k, kappa_hi: hi * k, torsion: tors * k, colour, material: 0 };
        // The mesh before the collapse, at the closest point of its star.
        let looks = self.current_looks.as_ref().expect("the perceptual metric keeps current looks");
        let previous = Look::blend(best.1.map(|v| &looks[v as usize]), best.2);
        let untouched = stamp[s as usize] == 0 && stamp[t as usize] == 0 && best.1.iter().all(|&v| stamp[v as usize] == 0);
        let original = if untouched { previous } else { original.look_at(c.place, [s, t], &self.norm) };
        (CollapseLooks { source: s, target: t, original, previous, new, radius }, corners)
    }

    /// Linear RGB of `v`'s first corner's wedge (white without colours)
    /// times `v`'s tint.
    fn colour_now(&self, v: u32) -> [f32; 3] {
        let tint = self.tint.get(v as usize).copied().unwrap_or([1.0; 3]);
        let Some(a) = &self.attrs else { return tint };
        let Some(at) = a.quadrics.layout().color_at() else { return tint };
        match self.corners(v).next() {
            Some(c) => {
                let w = self.wedge_value(a, a.wedge[c as usize]);
                [w[at] * tint[0], w[at + 1] * tint[1], w[at + 2] * tint[2]]
            }
            None => tint,
        }
    }

    /// The RMS distance the candidate's error stands for, object units.
    /// The estimated surface deviation of a collapse, object units: its
    /// geometric error alone (attribute deviations order collapses but
    /// are not distances).
    fn distance_bound(&self, c: &Candidate) -> f64 {
        c.geometric.sqrt() / self.norm.scale
    }

    /// Drop the corners of triangles `dead` from `v`'s list (the lists hold
    /// live triangles only, so the just-removed ones are all there is to
    /// drop, and no flag needs reading).
    fn prune(&mut self, v: u32, dead: &[u32]) {
        let mut prev = NONE;
        let mut c = self.head[v as usize];
        while c != NONE {
            let n = self.next[c as usize];
            if !dead.contains(&(c / 3)) {
                if prev == NONE {
                    self.head[v as usize] = c;
                } else {
                    self.next[prev as usize] = c;
                }
                prev = c;
            }
            c = n;
        }
        if prev == NONE {
            self.head[v as usize] = NONE;
        } else {
            self.next[prev as usize] = NONE;
        }
    }

    /// Apply `c`; its moved triangles, then the rest of the target's ring,
    /// are appended to `moved_pool`.
    fn apply(&mut self, c: &Candidate, error: f64, distance: f64, moved_pool: &mut ScratchVec<u32>) -> Result<Collapse, StoreError> {
        let (s, t) = (c.source, c.target);
        let shape = c.shape.unwrap_or_else(|| self.star_shape(c));
        let mut removed = [NONE; 2];
        let mut removed_tris = [[NONE; 3]; 2];
        let mut removed_wedges = [[NONE; 3]; 2];
        let mut removed_len = 0u8;
        for f in self.edge_tris(s, t).take(2) {
            removed[removed_len as usize] = f;
            removed_tris[removed_len as usize] = self.tris[f as usize];
            if let Some(a) = &self.attrs {
                removed_wedges[removed_len as usize] = [0, 1, 2].map(|k| a.wedge[3 * f as usize + k]);
            }
            removed_len += 1;
        }
        let merge = self.attrs.as_ref().map(|a| self.wedge_merge(a, s, t));
        // Each vertex of the removed triangles once (the edge's ends are in both).
        let mut pruned: SmallVec<[u32; 4]> = SmallVec::new();
        for v in removed_tris[..removed_len as usize].iter().flatten() {
            if !pruned.contains(v) {
                pruned.push(*v);
                self.prune(*v, &removed[..removed_len as usize]);
            }
        }
        // Rename the source's corners and splice its list onto the target's;
        // log the moved triangles (ascending), then the target's own that
        // stay, each with its corner's wedge so far.
        let moved_start = moved_pool.len();
        let mut listed: SmallVec<[(u32, u32); 32]> = SmallVec::new();
        let wedge_of = |m: &Mesh, c: u32| m.attrs.as_ref().map_or(NONE, |a| a.wedge[c as usize]);
        let mut c_at = self.head[s as usize];
        let mut tail = NONE;
        while c_at != NONE {
            let f = c_at / 3;
            self.tris[f as usize][(c_at % 3) as usize] = t;
            listed.push((f, wedge_of(self, c_at)));
            tail = c_at;
            c_at = self.next[c_at as usize];
        }
        listed.sort_unstable();
        let moved_len = listed.len();
        let mut c_at = self.head[t as usize];
        while c_at != NONE {
            listed.push((c_at / 3, wedge_of(self, c_at)));
            c_at = self.next[c_at as usize];
        }
        let ring_len = listed.len() - moved_len;
        for &(f, w) in &listed {
            moved_pool.push(f)?;
            if let Some(a) = &mut self.attrs {
                a.pool.push(w)?;
            }
        }
        if tail != NONE {
            self.next[tail as usize] = self.head[t as usize];
            self.head[t as usize] = self.head[s as usize];
        }
        self.head[s as usize] = NONE;
        let target_from = self.pos[t as usize];
        let target_to = self.norm.from_unit(c.place);
        let source_at = self.pos[s as usize];
        self.unit[t as usize] = c.place;
        self.pos[t as usize] = target_to;
        self.alive[s as usize] = 0;
        if let (Some(a), Some(merge)) = (&mut self.attrs, merge) {
            // Each target wedge and its partner become one new wedge, valued
            // by their merged quadric at the new place.
            let mut renamed: SmallVec<[(u32, u32); 8]> = SmallVec::new();
            for ids in &merge.classes {
                let x = ids[0];
                let id = a.quadrics.push_merged(ids)?;
                let k = a.quadrics.layout().components();
                let fallback: SmallVec<[f32; 9]> = a.values[x as usize * k..(x as usize + 1) * k].iter().copied().collect();
                let mut v: Vec<f32> = Vec::with_capacity(k);
                a.quadrics.value(id, c.place, &fallback, &mut v);
                a.values.extend_from_slice(&v)?;
                renamed.extend(ids.iter().map(|&w| (w, id)));
            }
            let mut c_at = self.head[t as usize];
            while c_at != NONE {
                let w = &mut a.wedge[c_at as usize];
                if let Some(&(_, id)) = renamed.iter().find(|r| r.0 == *w) {
                    *w = id;
                }
                c_at = self.next[c_at as usize];
            }
        }
        let qs = self.quadric[s as usize];
        self.quadric[t as usize].add(&qs);
        // A boundary source merges only into a boundary target.
        let (ls, lt) = (self.line_slot[s as usize], self.line_slot[t as usize]);
        if ls != NONE && lt != NONE {
            let l = self.lines[ls as usize];
            self.lines[lt as usize].add(&l);
        }
        self.generation[s as usize] = self.generation[s as usize].wrapping_add(1);
        self.generation[t as usize] = self.generation[t as usize].wrapping_add(1);
        Ok(Collapse {
            source: s,
            target: t,
            source_at,
            target_from,
            target_to,
            removed,
            removed_tris,
            removed_wedges,
            removed_len: removed_len as u32,
            moved_start: moved_start as u64,
            moved_len: moved_len as u32,
            ring_len: ring_len as u32,
            error,
            radius: shape.radius,
            distance,
            normal_axis: shape.cone.axis,
            normal_half_angle: shape.cone.half_angle,
        })
    }

    /// Drop every array's pages from the resident set (the values stay).
    fn release(&self) {
        self.unit.release();
        self.pos.release();
        self.tris.release();
        self.head.release();
        self.next.release();
        self.alive.release();
        self.quadric.release();
        self.line_slot.release();
        self.lines.release();
        self.generation.release();
        self.flags.release();
        if let Some(l) = &self.current_looks {
            l.release();
        }
        if let Some(h) = &self.edge_hints {
            h.release();
        }
        if let Some(a) = &self.attrs {
            a.quadrics.release();
            a.wedge.release();
            a.values.release();
            a.pool.release();
        }
    }
}

/// Keep the collapses of `tested` (in its order) whose neighbourhoods no
/// earlier kept one changes, assuming each kept one is applied; returns the
/// others. `mark` holds per-vertex stamps, `mark_no` the last one used.
fn keep_independent(m: &Mesh, tested: &mut Vec<(CollapseRecord, Candidate, f64)>, mark: &mut [u32], mark_no: &mut u32) -> Vec<(CollapseRecord, Candidate)> {
    *mark_no += 1;
    let selected_no = *mark_no;
    let mut others = Vec::new();
    tested.retain(|(r, c, _)| {
        if mark[c.source as usize] == selected_no || mark[c.target as usize] == selected_no {
            others.push((*r, *c));
            return false;
        }
        for v in [c.source, c.target] {
            mark[v as usize] = selected_no;
            for u in m.neighbors(v) {
                mark[u as usize] = selected_no;
            }
        }
        true
    });
    others
}

/// Simplify `tris` over `positions`, keeping the seams of `wedges` and
/// merging their attributes. The collapse queue, the mesh state and the
/// collapse log live in scratch files in `scratch` (removed with the queue
/// and the returned log).
pub fn simplify(
    positions: &[[f32; 3]],
    tris: &[[u32; 3]],
    bbox: [[f32; 3]; 2],
    opts: &SimplifyOptions,
    wedges: Option<&Wedges>,
    scratch: &std::path::Path,
) -> Result<SimplifyResult, StoreError> {
    let norm = Normalizer::new(bbox);
    let n = positions.len();
    let mut unit = ScratchVec::filled(scratch, "unit.f64x3", n, [0.0; 3])?;
    unit.par_iter_mut().zip(positions.par_iter()).for_each(|(u, &p)| *u = norm.to_unit(p));
    let mut head = ScratchVec::filled(scratch, "head.u32", n, NONE)?;
    let mut next = ScratchVec::filled(scratch, "next.u32", 3 * tris.len(), NONE)?;
    let over_budget = || over_budget(opts.memory_budget);
    // Setup walks every array once; it sheds pages a chunk at a time.
    const CHUNK: usize = 1 << 20;
    for (i, t) in tris.iter().enumerate().rev() {
        for (k, &v) in t.iter().enumerate() {
            let c = 3 * i as u32 + k as u32;
            next[c as usize] = head[v as usize];
            head[v as usize] = c;
        }
        if i % CHUNK == 0 && over_budget() {
            head.release();
            next.release();
            unit.release();
        }
    }
    let mut m = Mesh {
        unit,
        pos: ScratchVec::from_slice(scratch, "pos.f32x3", positions)?,
        tris: ScratchVec::from_slice(scratch, "tris.u32x3", tris)?,
        head,
        next,
        alive: ScratchVec::filled(scratch, "alive.u8", n, 1)?,
        quadric: ScratchVec::filled(scratch, "quadric.f64x11", n, Quadric::default())?,
        line_slot: ScratchVec::filled(scratch, "line_slot.u32", n, NONE)?,
        lines: ScratchVec::new(scratch, "lines.f64x11")?,
        generation: ScratchVec::filled(scratch, "generation.u32", n, 0)?,
        flags: ScratchVec::filled(scratch, "flags.u8", n, 0)?,
        norm,
        close_holes: opts.close_holes,
        attrs: None,
        rim: None,
        distance_factor: opts.visual.map(|v| v.distance_per_deviation()),
        current_looks: None,
        tint: opts.visual.map_or_else(|| std::sync::Arc::new([]) as std::sync::Arc<[[f32; 3]]>, |v| v.vertex_tint()),
        edge_hints: None,
    };
    if over_budget() {
        m.release();
    }
    for lo in (0..n).step_by(CHUNK) {
        let hi = (lo + CHUNK).min(n);
        let flags: Vec<u8> = (lo as u32..hi as u32).into_par_iter().map(|v| if m.neighbors(v).into_iter().any(|u| m.is_boundary_edge(v, u)) { BOUNDARY } else { 0 }).collect();
        m.flags[lo..hi].copy_from_slice(&flags);
        if over_budget() {
            m.release();
        }
    }
    let closed = !m.flags.iter().any(|&f| f & BOUNDARY != 0);
    m.rim = rim_grid(&m, tris);
    if let Some(w) = wedges {
        let a = Attrs {
            quadrics: AttributeQuadrics::build(&m.unit, tris, w, opts.attribute_weights, scratch)?,
            wedge: ScratchVec::from_slice(scratch, "wedge.u32", bytemuck::cast_slice(&w.corners))?,
            values: ScratchVec::from_slice(scratch, "wedge_values.f32", &w.values)?,
            pool: ScratchVec::new(scratch, "wedge_pool.u32")?,
        };
        for v in 0..n as u32 {
            if m.seam_sides(&a, v) >= 2 {
                m.flags[v as usize] |= SEAM;
            }
        }
        m.attrs = Some(a);
    }
    // The perceptual test compares against the original surface: every
    // vertex's look before any collapse.
    let original_surface = match opts.visual {
        Some(_) => {
            let mut looks = ScratchVec::filled(scratch, "original_look", n, <Look as bytemuck::Zeroable>::zeroed())?;
            for lo in (0..n).step_by(CHUNK) {
                let hi = (lo + CHUNK).min(n);
                let l: Vec<Look> = (lo as u32..hi as u32).into_par_iter().map(|v| m.look_now(v)).collect();
                looks[lo..hi].copy_from_slice(&l);
                if over_budget() {
                    m.release();
                    looks.release();
                }
            }
            let mut first = ScratchVec::filled(scratch, "original_first.u32", n + 1, 0u32)?;
            for t in tris {
                for &v in t {
                    first[v as usize + 1] += 1;
                }
            }
            for v in 0..n {
                first[v + 1] += first[v];
            }
            let mut fill = ScratchVec::from_slice(scratch, "original_fill.u32", &first[..n])?;
            let mut corner_tri = ScratchVec::filled(scratch, "original_corner_tri.u32", 3 * tris.len(), 0u32)?;
            for (f, t) in tris.iter().enumerate() {
                for &v in t {
                    corner_tri[fill[v as usize] as usize] = f as u32;
                    fill[v as usize] += 1;
                }
            }
            drop(fill);
            m.current_looks = Some(ScratchVec::from_slice(scratch, "current_look", &looks)?);
            m.edge_hints = Some(ScratchVec::filled(scratch, "edge_hint.f32", 3 * tris.len(), 0f32)?);
            Some(OriginalSurface { positions, tris, looks, first, corner_tri })
        }
        None => None,
    };
    let mut quadric = std::mem::replace(&mut m.quadric, ScratchVec::new(scratch, "quadric.swap")?);
    let mut line_slot = std::mem::replace(&mut m.line_slot, ScratchVec::new(scratch, "line_slot.swap")?);
    let mut lines = std::mem::replace(&mut m.lines, ScratchVec::new(scratch, "lines.swap")?);
    for v in 0..n {
        if m.flags[v] & BOUNDARY != 0 {
            line_slot[v] = lines.len() as u32;
            lines.push(Quadric::default())?;
        }
    }
    for chunk in tris.chunks(CHUNK) {
        vertex_quadrics(&mut quadric, positions, chunk, &norm, |a, b| m.is_boundary_edge(a, b), |v, line| lines[line_slot[v as usize] as usize].add(line));
        if over_budget() {
            m.release();
            quadric.release();
            lines.release();
        }
    }
    m.quadric = quadric;
    m.line_slot = line_slot;
    m.lines = lines;
    // One record per edge: the edges each vertex has to higher neighbours,
    // pushed a range of vertices at a time.
    let windows = if opts.windows > 0 { opts.windows } else { window_count(n, tris.len(), opts.memory_budget) };
    let mut queue = WindowedQueue::create(scratch, windows, n)?;
    queue.shed_as_it_goes(opts.memory_budget.is_some());
    // With an error limit, the tracked Hausdorff bound decides what may collapse.
    let bound = opts.max_error.is_finite().then(|| ErrorBound::new(&m.unit, tris, opts.max_error * m.norm.scale));
    // Vertices whose 1-ring changed in block `stamp[v]`.
    let stamp = ScratchVec::filled(scratch, "stamp.u32", n, 0u32)?;
    // The perceptual metric tests each edge as its record is written, in
    // smaller ranges (a test's looks take 200 bytes).
    let range = if opts.visual.is_some() { 1 << 14 } else { 1 << 18 };
    for lo in (0..n).step_by(range) {
        let hi = (lo + range).min(n);
        let edges = (lo as u32..hi as u32).into_par_iter().flat_map_iter(|a| {
            let m = &m;
            m.neighbors(a).into_iter().filter(move |&b| b > a).map(move |b| m.price(a, b))
        });
        let mut initial: Vec<CollapseRecord> = match (opts.visual, original_surface.as_ref()) {
            (Some(visual), Some(original)) => m.first_tests(edges.collect(), visual, original, bound.as_ref(), &stamp),
            _ => edges.map(|c| m.record(&c)).collect(),
        };
        queue.push(&mut initial)?;
        if over_budget() {
            m.release();
            queue.release();
        }
    }
    // With the perceptual test and one window (no tracked bound), blocks
    // are double-buffered (`BlockRun`).
    let double_buffered = opts.double_buffered && opts.visual.is_some() && bound.is_none() && windows == 1;
    let mut run = BlockRun {
        live_tris: tris.len(),
        collapses: ScratchVec::new(scratch, "collapses.log")?,
        moved_pool: ScratchVec::new(scratch, "moved.u32")?,
        error_so_far: 0.0,
        vertex_error: ScratchVec::filled(scratch, "vertex_error.f64", n, 0f64)?,
        vertex_distance: ScratchVec::filled(scratch, "vertex_distance.f64", n, 0f64)?,
        block_no: 0,
        parked: ScratchVec::filled(scratch, "parked.u8", n, 0u8)?,
        pairs: Vec::new(),
        touched: Vec::new(),
        revived: Vec::new(),
        mark: ScratchVec::filled(scratch, "mark.u32", n, 0u32)?,
        mark_no: 0,
        m,
        opts: *opts,
        original: original_surface,
        bound,
        queue,
        stamp,
    };
    // A block tested (and, perceptual, its split distances) while the one
    // before it is applied.
    let mut ahead: Option<(TestedBlock, Vec<f64>)> = None;
    while run.live_tris > opts.target_triangles {
        let (mut current, seen) = match ahead.take() {
            Some(x) => x,
            None => match run.take_block(None)? {
                Taken::QueueEmpty => break,
                Taken::WindowDone => {
                    // A window is done at this level: a chance to shed its pages.
                    run.shed_if_over_budget();
                    continue;
                }
                Taken::Block(b) => {
                    let seen = b.distances(run.opts.visual);
                    (b, seen)
                }
            },
        };
        let selected = run.select(&mut current, seen);
        let next = match double_buffered && run.live_tris > DOUBLE_BUFFER_SHARE * opts.block {
            true => match run.take_block(Some(selected))? {
                Taken::Block(b) => Some(b),
                _ => None,
            },
            false => None,
        };
        let reached = match next {
            None => run.apply_block(current)?,
            Some(next) => {
                let visual = run.opts.visual;
                let (seen_next, reached) = rayon::join(|| next.distances(visual), || run.apply_block(current));
                ahead = Some((next, seen_next));
                reached?
            }
        };
        if reached {
            break;
        }
    }
    let BlockRun { mut m, collapses, moved_pool, live_tris, error_so_far, .. } = run;
    let wedges = m.attrs.take().map(|a| WedgeLog { layout: a.quadrics.layout(), pool: a.pool, values: a.values, corners: a.wedge });
    Ok(SimplifyResult { collapses, moved: moved_pool, remaining_triangles: live_tris, largest_error: error_so_far, wedges, closed })
}

/// A block taken from the queue and tested against the mesh, to be applied
/// by [`BlockRun::apply_block`].
#[derive(Default)]
struct TestedBlock {
    /// The block's last priority: what it covers.
    threshold: f32,
    /// Its valid collapses: the record now, the candidate, and the tracked
    /// bound's distance (0 without the bound).
    tested: Vec<(CollapseRecord, Candidate, f64)>,
    /// Records going back untested (changed edges beyond the block).
    requeue: Vec<CollapseRecord>,
    /// Perceptual: what the test compares for each tested collapse without
    /// a known split distance (in `tested` order), the corners of its edge
    /// and its geometric floor.
    looks: Vec<CollapseLooks>,
    corners: Vec<EdgeCorners>,
    floors: Vec<f64>,
}

impl TestedBlock {
    /// The perceptual test's split distances of its looks (empty with the
    /// geometric metric); reads neither the mesh nor the queue.
    fn distances(&self, visual: Option<&PerceptualModel>) -> Vec<f64> {
        visual.map_or_else(Vec::new, |v| v.collapse_distances(&self.looks, &self.floors))
    }
}

/// What taking a block gave.
enum Taken {
    QueueEmpty,
    /// The current window is done at this level (`WindowedQueue::next_block`).
    WindowDone,
    Block(TestedBlock),
}

/// The collapse loop's state: the mesh, the queue and what the blocks
/// write. Each block is taken and tested (`take_block`, reading the mesh),
/// its split distances found (`TestedBlock::distances`), the
/// collapses to apply chosen (`select`) and applied (`apply_block`).
///
/// Double-buffered (the issue's "CPU applies block k while the GPU tests
/// block k+1"): once block k's collapses are chosen, block k+1 is taken and
/// tested, then its distances are found while block k is applied. A record
/// of block k+1 with a vertex of its star in the neighbourhood of a
/// collapse chosen in block k goes back untested (`take_block`'s `avoid`):
/// the others' stars, looks and validity are what they are after block k,
/// so their tests are those the sequential order would make. What changes
/// is the order: block k's postponed records enter the queue after block
/// k+1 is taken, and the ones sent back come up a block or two later.
struct BlockRun<'v, 'o> {
    m: Mesh,
    opts: SimplifyOptions<'v>,
    original: Option<OriginalSurface<'o>>,
    bound: Option<ErrorBound>,
    queue: WindowedQueue,
    live_tris: usize,
    collapses: ScratchVec<Collapse>,
    moved_pool: ScratchVec<u32>,
    error_so_far: f64,
    /// Per vertex, the largest deviation of the collapses merged into it:
    /// a collapse records the larger of its own and its two vertices', so
    /// errors are local (a far, flat region keeps small ones however large
    /// they are elsewhere) and never smaller than those of the collapses
    /// beneath them.
    vertex_error: ScratchVec<f64>,
    /// The same for split distances.
    vertex_distance: ScratchVec<f64>,
    /// Vertices whose 1-ring changed in block `stamp[v]`.
    stamp: ScratchVec<u32>,
    block_no: u32,
    /// Vertices with an edge found invalid that a change nearby may revive:
    /// their edges are queued again when their 1-ring changes.
    parked: ScratchVec<u8>,
    /// Edges to price at the end of the block.
    pairs: Vec<(u32, u32)>,
    touched: Vec<u32>,
    /// Perceptual: revived edges not among `pairs` (`REVIVE_BACKOFF`).
    revived: Vec<(u32, u32)>,
    /// Scratch marks for the target's ring (`mark[v] == mark_no`).
    mark: ScratchVec<u32>,
    mark_no: u32,
}

impl BlockRun<'_, '_> {
    /// Under a budget, drop every mapped page of the loop's state.
    fn shed_if_over_budget(&self) {
        if over_budget(self.opts.memory_budget) {
            self.m.release();
            self.queue.release();
            self.collapses.release();
            self.moved_pool.release();
            self.stamp.release();
            self.vertex_error.release();
            self.vertex_distance.release();
            if let Some(o) = &self.original {
                o.release();
            }
            self.parked.release();
            self.mark.release();
        }
    }

    /// Take the next block and test it against the mesh (which this only
    /// reads, but for `parked`): records are re-priced lazily (thesis ch. 10
    /// §3.1): one whose edge changed since goes back with its actual error
    /// (perceptual: its estimate) unless that still falls within this
    /// block. Tested in parallel, in target order; then the tracked bound,
    /// and the perceptual test's looks.
    ///
    /// `avoid`: the mark (`mark`) of the neighbourhoods of the collapses a
    /// block about to be applied chose; a record with an end or a
    /// neighbour of an end so marked goes back as it is.
    fn take_block(&mut self, avoid: Option<u32>) -> Result<Taken, StoreError> {
        let (m, opts, mark) = (&self.m, &self.opts, &self.mark);
        // The tracked bound and the perceptual test keep whole blocks (see
        // `block_size`).
        let costly_test = self.bound.is_some() || opts.visual.is_some();
        let Some(mut block) = self.queue.next_block(if costly_test { opts.block } else { block_size(opts.block, self.live_tris) })? else { return Ok(Taken::QueueEmpty) };
        if block.is_empty() {
            return Ok(Taken::WindowDone);
        }
        let threshold = block.last().map_or(f32::INFINITY, |r| r.priority);
        block.sort_unstable_by_key(|r| (r.target, r.source));
        let popped: Vec<Popped> = block
            .par_iter()
            .map(|r| {
                if m.alive[r.source as usize] == 0 || m.alive[r.target as usize] == 0 {
                    return Popped::Gone;
                }
                if let Some(no) = avoid {
                    let near = |v: u32| mark[v as usize] == no || m.corners(v).any(|c| m.others(c).iter().any(|&u| mark[u as usize] == no));
                    if near(r.source) || near(r.target) {
                        return Popped::Back(*r);
                    }
                }
                let mut c = m.price(r.source, r.target);
                let mut now = m.record(&c);
                if now.generation != r.generation {
                    let later = m.hinted(now, &c);
                    if later.priority > threshold {
                        return Popped::Back(later);
                    }
                }
                // Perceptual: a record above its geometric floor carries the
                // split distance a test found; while the edge's generation
                // is unchanged it stands.
                if opts.visual.is_some() && now.generation == r.generation && r.priority > now.priority {
                    now.priority = r.priority;
                    c.known_split = Some(r.priority);
                }
                // The bound is tested later (geometric metric: only for
                // collapses that can be applied).
                let verdict = match m.check(&c) {
                    Check::Placement if opts.visual.is_none() => match m.placed_elsewhere(&c) {
                        Some(other) => {
                            // Dearer than its record said: back unless
                            // still within the block.
                            let r = m.record(&other);
                            if r.priority > threshold {
                                return Popped::Back(r);
                            }
                            (c, now) = (other, r);
                            Check::Valid
                        }
                        None => Check::Retry,
                    },
                    Check::Placement => Check::Retry,
                    v => v,
                };
                if verdict == Check::Valid {
                    c.shape = Some(m.star_shape(&c));
                }
                Popped::Tested(now, c, match verdict {
                    Check::Valid => Ok(0.0),
                    no => Err(no),
                })
            })
            .collect();
        let mut b = TestedBlock { threshold, tested: Vec::with_capacity(popped.len()), ..TestedBlock::default() };
        for p in popped {
            match p {
                Popped::Gone => {}
                Popped::Back(r) => b.requeue.push(r),
                Popped::Tested(r, c, Ok(d)) => b.tested.push((r, c, d)),
                Popped::Tested(r, _, Err(Check::Retry)) => {
                    self.parked[r.source as usize] = 1;
                    self.parked[r.target as usize] = 1;
                }
                Popped::Tested(_, _, Err(_)) => {}
            }
        }
        // Apply accepted ones by priority. The perceptual test sorts them
        // once it has their distances; until then they stay in target
        // order, which keeps its reads of the mesh local.
        if opts.visual.is_none() {
            b.tested.sort_unstable_by(by_priority);
        }
        if self.bound.is_some() && opts.visual.is_none() {
            // The tracked bound costs far more than the checks above, so it
            // is paid only where the collapse could be applied: the
            // collapses of this block whose neighbourhoods no earlier one
            // (in priority order, assuming each is applied) would change.
            // The others are postponed, as `apply_block` would postpone them;
            // they are priced again at the end of the block.
            self.pairs.extend(keep_independent(m, &mut b.tested, &mut self.mark, &mut self.mark_no).into_iter().map(|(_, c)| (c.source, c.target)));
        }
        if let Some(bound) = self.bound.as_ref() {
            let distances: Vec<Option<f64>> = b.tested.par_iter().map(|(_, c, _)| m.within_bound(c, bound)).collect();
            let mut kept = distances.iter();
            let parked = &mut self.parked;
            b.tested.retain_mut(|(r, _, d)| match kept.next().copied().flatten() {
                Some(dist) => {
                    *d = dist;
                    true
                }
                None => {
                    parked[r.source as usize] = 1;
                    parked[r.target as usize] = 1;
                    false
                }
            });
        }
        // Each perceptual test's looks, and the corners of its edge (for
        // the hints).
        if let (Some(original), Some(k)) = (self.original.as_ref(), m.distance_factor) {
            let stamp = &self.stamp;
            (b.looks, b.corners) = b.tested.par_iter().filter(|(_, c, _)| c.known_split.is_none()).map(|(_, c, _)| m.looks(c, original, stamp)).unzip();
            b.floors = b.tested.iter().filter(|(_, c, _)| c.known_split.is_none()).map(|(_, c, d)| k * self.deviation(c, *d)).collect();
        }
        Ok(Taken::Block(b))
    }

    /// The deviation a perceptual floor is made of, object units: the
    /// tracked bound's distance `d` when there is one, else the geometric
    /// bound of the collapse.
    fn deviation(&self, c: &Candidate, d: f64) -> f64 {
        if self.bound.is_some() {
            d / self.m.norm.scale
        } else {
            self.m.distance_bound(c)
        }
    }

    /// Choose the collapses of tested block `b` to apply, given its split
    /// distances `seen` (perceptual; the geometric metric applies all it
    /// tested, in priority order). Returns the mark (`mark`) of their
    /// neighbourhoods (perceptual; 0 otherwise).
    fn select(&mut self, b: &mut TestedBlock, seen: Vec<f64>) -> u32 {
        let opts = self.opts;
        let (threshold, tested, requeue) = (b.threshold, &mut b.tested, &mut b.requeue);
        // The perceptual test (thesis ch. 10 §1.1): a collapse whose split
        // distance — the larger of its visual distance and the geometric
        // bound of its deviation — exceeds what this block covers is
        // postponed with that distance; the others are applied nearest
        // first. `d` becomes the split distance. Every valid collapse of
        // the block is tested, not only those that could be applied now:
        // the geometric floor a record is queued with lies far below its
        // split distance, so most tests postpone, and a postponed record
        // must come back with its distance, not its floor, or it returns
        // in the next block to be tested again.
        if let Some(k) = self.m.distance_factor.filter(|_| opts.visual.is_some()) {
            let looks = std::mem::take(&mut b.looks);
            let (mut seen, mut corners, mut radii) = (seen.into_iter(), std::mem::take(&mut b.corners).into_iter(), looks.iter().map(|l| l.radius));
            let mut found: Vec<(EdgeCorners, f32)> = Vec::with_capacity(looks.len());
            let this = &*self;
            tested.retain_mut(|(r, c, d)| {
                let split = match c.known_split {
                    // The tracked bound's distance may have grown since
                    // (without it, a known split lies above the floor).
                    Some(s) => (s as f64).max(k * this.deviation(c, *d)),
                    None => {
                        let split = seen.next().unwrap_or(0.0);
                        found.push((corners.next().unwrap_or_default(), per_radius(split, radii.next().unwrap_or(0.0))));
                        split
                    }
                };
                if split as f32 > threshold {
                    requeue.push(CollapseRecord { priority: split as f32, ..*r });
                    return false;
                }
                r.priority = split as f32;
                c.error = split;
                true
            });
            self.m.note_splits(found);
            tested.sort_unstable_by(by_priority);
            // Those whose neighbourhood a nearer one changes go back with
            // their split distance.
            requeue.extend(keep_independent(&self.m, tested, &mut self.mark, &mut self.mark_no).into_iter().map(|(r, _)| r));
            return self.mark_no;
        }
        0
    }

    /// Apply the chosen collapses of block `b`, queue what goes back and
    /// what the collapses changed. True when the target (or the error
    /// limit) is reached.
    fn apply_block(&mut self, b: TestedBlock) -> Result<bool, StoreError> {
        let TestedBlock { threshold, tested, mut requeue, .. } = b;
        let opts = self.opts;
        self.block_no += 1;
        let block_no = self.block_no;
        let m = &mut self.m;
        let (stamp, mark, pairs, touched) = (&mut self.stamp, &mut self.mark, &mut self.pairs, &mut self.touched);
        for (r, c, d) in tested {
            if self.live_tris <= opts.target_triangles {
                return Ok(true);
            }
            // An earlier collapse of this block may have changed the
            // neighbourhood: then one of the endpoints is in its 1-ring.
            let unchanged = m.generation_of(r.source, r.target) == r.generation
                && stamp[c.source as usize] != block_no
                && stamp[c.target as usize] != block_no;
            // Such a collapse is postponed: its edge goes back into the
            // queue, priced again once the block is done.
            if !unchanged {
                pairs.push((c.source, c.target));
                continue;
            }
            // A mesh never simplifies to nothing: the last triangle stays.
            if self.live_tris <= 1 {
                continue;
            }
            let step = match &mut self.bound {
                // The tracked bound decides; the collapse is within it.
                Some(b) => {
                    let (all, survivors, geom) = m.star(&c);
                    b.commit(&all, &survivors, &geom);
                    d / m.norm.scale
                }
                None => {
                    let estimate = m.distance_bound(&c);
                    if estimate.max(self.error_so_far) > opts.max_error {
                        return Ok(true);
                    }
                    estimate
                }
            };
            let (vertex_error, vertex_distance) = (&mut self.vertex_error, &mut self.vertex_distance);
            let local = step.max(vertex_error[c.source as usize]).max(vertex_error[c.target as usize]);
            vertex_error[c.target as usize] = local;
            self.error_so_far = self.error_so_far.max(local);
            // Perceptual: the split distance found above (in `c.error`).
            let own_distance = if opts.visual.is_some() { c.error } else { geometric_split_distance(step) };
            let distance = own_distance.max(vertex_distance[c.source as usize]).max(vertex_distance[c.target as usize]);
            vertex_distance[c.target as usize] = distance;
            // Edges the target gains from the source need records of their
            // own; the target's other edges keep theirs (re-priced lazily).
            self.mark_no += 1;
            let mark_no = self.mark_no;
            mark[c.target as usize] = mark_no;
            for f in m.tris_around(c.target) {
                for v in m.tris[f as usize] {
                    mark[v as usize] = mark_no;
                }
            }
            for f in m.tris_around(c.source) {
                for v in m.tris[f as usize] {
                    if mark[v as usize] != mark_no {
                        mark[v as usize] = mark_no;
                        pairs.push((c.target, v));
                    }
                }
            }
            let along_boundary = m.is_boundary_vertex(c.source);
            let col = m.apply(&c, local, distance, &mut self.moved_pool)?;
            self.live_tris -= col.removed_len as usize;
            if along_boundary && m.close_holes {
                for v in m.left_the_boundary(c.target) {
                    pairs.extend(m.neighbors(v).into_iter().map(|u| (v, u)));
                }
            }
            stamp[col.source as usize] = block_no;
            for c in m.corners(col.target) {
                for v in m.tris[(c / 3) as usize] {
                    if stamp[v as usize] != block_no {
                        stamp[v as usize] = block_no;
                        touched.push(v);
                    }
                }
            }
            self.collapses.push(col)?;
        }
        // Parked vertices whose 1-ring changed get their edges back. With
        // the perceptual test only those to parked neighbours: an invalid
        // edge parks both its ends, whichever end is revived first queues
        // it, and the others still have their records. Each new record is
        // a perceptual test (stanford-bunny: 444 532 valid collapses tested
        // instead of 820 518); the geometric metric re-prices them all, which keeps
        // their priorities fresh for little (fandisk at 2 %: max 0.33 %
        // of the diagonal, 0.47 % with the filter). Perceptual ones come
        // back later (`REVIVE_BACKOFF`).
        let (parked, revived) = (&mut self.parked, &mut self.revived);
        for &v in touched.iter() {
            if parked[v as usize] != 0 && m.alive[v as usize] != 0 {
                parked[v as usize] = 0;
                // Each neighbour once per shared triangle (`pairs` is
                // deduplicated below).
                for c in m.corners(v) {
                    for u in m.others(c) {
                        if opts.visual.is_none() {
                            pairs.push((v, u));
                        } else if parked[u as usize] != 0 {
                            revived.push((v.min(u), v.max(u)));
                        }
                    }
                }
            }
        }
        if let Some(mut looks) = m.current_looks.take() {
            touched.retain(|&v| m.alive[v as usize] != 0);
            let fresh: Vec<Look> = touched.par_iter().map(|&v| m.look_now(v)).collect();
            for (&v, l) in touched.iter().zip(fresh) {
                looks[v as usize] = l;
            }
            m.current_looks = Some(looks);
        }
        touched.clear();
        for p in pairs.iter_mut() {
            *p = (p.0.min(p.1), p.0.max(p.1));
        }
        pairs.sort_unstable();
        pairs.dedup();
        let m = &self.m;
        pairs.retain(|&(a, b)| m.alive[a as usize] != 0 && m.alive[b as usize] != 0);
        requeue.par_extend(pairs.par_iter().map(|&(a, b)| m.fresh_record(a, b)));
        revived.sort_unstable();
        revived.dedup();
        revived.retain(|&(a, b)| m.alive[a as usize] != 0 && m.alive[b as usize] != 0 && pairs.binary_search(&(a, b)).is_err());
        let least = threshold * REVIVE_BACKOFF;
        requeue.par_extend(revived.par_iter().map(|&(a, b)| backed_off(m.fresh_record(a, b), least, m.generation_of(a, b))));
        revived.clear();
        pairs.clear();
        self.queue.push(&mut requeue)?;
        self.shed_if_over_budget();
        Ok(false)
    }
}

/// The order accepted collapses are applied in: priority, then target and
/// source (a total order).
fn by_priority(a: &(CollapseRecord, Candidate, f64), b: &(CollapseRecord, Candidate, f64)) -> std::cmp::Ordering {
    a.0.priority.total_cmp(&b.0.priority).then(a.0.target.cmp(&b.0.target)).then(a.0.source.cmp(&b.0.source))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate::{noisy_scan, terrain};

    fn run(positions: &[[f32; 3]], tris: &[[u32; 3]], opts: SimplifyOptions) -> SimplifyResult {
        let dir = tempfile::tempdir().unwrap();
        let bbox = jnd_storage::store::bbox_of(positions.iter().copied());
        simplify(positions, tris, bbox, &opts, None, dir.path()).unwrap()
    }

    #[test]
    fn an_edge_hint_scales_with_the_star_and_comes_up_before_its_distance() {
        let (split, radius) = (3.0, 0.25);
        let hint = per_radius(split, radius);
        // The same star: queued nearer than the distance tested for it.
        let same = estimate_from_hint(hint, radius);
        assert!(same < split && same >= 0.85 * split, "{same}");
        // A star grown to twice its radius: twice as far.
        assert!((estimate_from_hint(hint, 2.0 * radius) - 2.0 * same).abs() < 1e-9);
        // A star of no extent leaves no hint.
        assert_eq!(per_radius(split, 0.0), 0.0);
    }

    #[test]
    fn a_revived_record_comes_back_later_and_is_tested_then() {
        let r = CollapseRecord { priority: 0.5, target: 1, source: 2, generation: 7 };
        let later = backed_off(r, 2.0, 7);
        assert_eq!(later.priority, 2.0);
        // The loop trusts a record's priority only while its generation
        // is the edge's.
        assert_ne!(later.generation, 7);
        // One already as far keeps its priority and generation.
        let far = CollapseRecord { priority: 3.0, ..r };
        assert_eq!(backed_off(far, 2.0, 7), far);
    }

    #[test]
    fn double_buffered_blocks_are_deterministic_and_test_as_many() {
        let m = noisy_scan(5_120);
        let model = PerceptualModel::new(crate::perceptual::PerceptualSettings::default(), vec![], None);
        // Small blocks, so that most of the run is double-buffered.
        let once = |double_buffered| {
            let before = model.counts().collapses;
            let r = run(&m.positions, &m.triangles, SimplifyOptions { visual: Some(&model), block: 64, double_buffered, ..Default::default() });
            (r, model.counts().collapses - before)
        };
        let (one, one_tests) = once(false);
        let (two, two_tests) = once(true);
        let (again, _) = once(true);
        assert!(two.collapses.iter().eq(again.collapses.iter()), "the same input gives the same collapses");
        assert!(two.collapses.iter().ne(one.collapses.iter()), "the order is not one block at a time");
        // The records sent back are tested once, later: no test is wasted.
        assert!(two_tests as f64 <= 1.05 * one_tests as f64, "{two_tests} tests against {one_tests}");
        // The same mesh at the end, and split distances that never fall
        // below those of the collapses merged into their vertices.
        assert_eq!(two.remaining_triangles, one.remaining_triangles);
        let mut beneath = vec![0f64; m.positions.len()];
        for c in two.collapses.iter() {
            assert!(c.distance >= beneath[c.source as usize] && c.distance >= beneath[c.target as usize]);
            beneath[c.target as usize] = c.distance;
        }
    }

    #[test]
    fn closed_surface_reaches_target_and_keeps_genus() {
        let m = noisy_scan(5_120);
        let r = run(&m.positions, &m.triangles, SimplifyOptions { target_triangles: 500, ..Default::default() });
        assert!(r.remaining_triangles <= 500 && r.remaining_triangles > 400, "{}", r.remaining_triangles);
        // A closed genus-0 surface loses two triangles per collapse.
        assert!(r.collapses.iter().all(|c| c.removed().len() == 2));
        // Errors are local, and never below those of the collapses merged
        // into a collapse's two vertices before it.
        let mut beneath = vec![0f64; m.positions.len()];
        let (mut running, mut below_running) = (0f64, 0);
        for c in r.collapses.iter() {
            assert!(c.error >= beneath[c.source as usize] && c.error >= beneath[c.target as usize]);
            beneath[c.target as usize] = c.error;
            below_running += usize::from(c.error < running);
            running = running.max(c.error);
        }
        // (A running maximum would have none below it; blocks near the
        // greedy order leave 13 % here.)
        assert!(below_running * 20 > r.collapses.len(), "local, not a running maximum: {below_running} of {}", r.collapses.len());
    }

    #[test]
    fn boundaries_stay_on_their_lines() {
        let m = terrain(2_000);
        let r = run(&m.positions, &m.triangles, SimplifyOptions { target_triangles: 200, ..Default::default() });
        assert!(r.remaining_triangles <= 200);
        for c in r.collapses.iter() {
            // A vertex on the square's border never leaves the border.
            let on = |p: [f32; 3]| p[0] == 0.0 || p[0] == 1.0 || p[1] == 0.0 || p[1] == 1.0;
            if on(c.target_from) {
                assert!(on(c.target_to), "{c:?}");
            }
        }
    }

    #[test]
    fn ears_collapse_open_pieces_vanish_and_the_last_triangle_stays() {
        // A flat strip of 20 triangles: every vertex is on the boundary, and
        // the two ends are ears (one triangle each). The strip goes down to
        // one triangle; a lone triangle, the mesh's last, is left alone.
        let positions: Vec<[f32; 3]> = (0..22).map(|i| [(i / 2) as f32, (i % 2) as f32, 0.0]).collect();
        let tris: Vec<[u32; 3]> = (0..20u32).map(|i| if i % 2 == 0 { [i, i + 1, i + 2] } else { [i, i + 2, i + 1] }).collect();
        let r = run(&positions, &tris, SimplifyOptions::default());
        assert_eq!(r.remaining_triangles, 1);
        let r = run(&positions[..3], &tris[..1], SimplifyOptions::default());
        assert_eq!((r.remaining_triangles, r.collapses.len()), (1, 0));
        // Two lone triangles: one goes away, the last stays.
        let two = [positions[0], positions[1], positions[2], [0.0, 5.0, 0.0], [1.0, 5.0, 0.0], [0.0, 6.0, 0.0]];
        let r = run(&two, &[[0, 1, 2], [3, 4, 5]], SimplifyOptions::default());
        assert_eq!((r.remaining_triangles, r.collapses.len()), (1, 1));
        // The strip beside a small open piece: both shrink, to one triangle.
        let mut more = positions.clone();
        more.extend([[0.0, 5.0, 0.0], [0.01, 5.0, 0.0], [0.0, 5.01, 0.0], [0.01, 5.01, 0.0]]);
        let mut with_piece = tris.clone();
        with_piece.extend([[22, 23, 24], [23, 25, 24]]);
        let r = run(&more, &with_piece, SimplifyOptions::default());
        assert_eq!(r.remaining_triangles, 1);
        // A fan of three triangles round an interior vertex (not a
        // tetrahedron, though both ends of an edge have three neighbours):
        // the centre merges into a corner, one triangle is left.
        let fan = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.3, 0.3, 0.05]];
        let r = run(&fan, &[[0, 1, 3], [1, 2, 3], [2, 0, 3]], SimplifyOptions::default());
        assert_eq!((r.remaining_triangles, r.collapses.len()), (1, 1));
    }

    #[test]
    fn releasing_the_state_under_a_budget_changes_nothing() {
        let m = noisy_scan(20_000);
        let free = run(&m.positions, &m.triangles, SimplifyOptions { target_triangles: 1_000, ..Default::default() });
        // A budget of one byte: every block releases every mapped page.
        let tight = run(&m.positions, &m.triangles, SimplifyOptions { target_triangles: 1_000, memory_budget: Some(1), windows: 1, ..Default::default() });
        assert_eq!(free, tight);
        assert!(tight.collapses.len() > 9_000);
    }

    #[test]
    fn spatial_windows_reach_the_target_at_a_comparable_error() {
        let m = noisy_scan(20_000);
        let one = run(&m.positions, &m.triangles, SimplifyOptions { target_triangles: 1_000, ..Default::default() });
        let four = run(&m.positions, &m.triangles, SimplifyOptions { target_triangles: 1_000, windows: 4, ..Default::default() });
        assert_eq!(four.remaining_triangles, one.remaining_triangles);
        let max = |r: &SimplifyResult| r.collapses.iter().map(|c| c.error).fold(0.0, f64::max);
        let (e1, e4) = (max(&one), max(&four));
        assert_eq!((one.largest_error, four.largest_error), (e1, e4), "the largest error kept is the log's");
        assert!(e4 <= 1.5 * e1, "windowed error estimate {e4} against {e1}");
        let again = run(&m.positions, &m.triangles, SimplifyOptions { target_triangles: 1_000, windows: 4, ..Default::default() });
        assert_eq!(four, again, "deterministic");
    }

    #[test]
    fn error_limit_stops_early_and_runs_repeat() {
        let m = noisy_scan(5_120);
        let a = run(&m.positions, &m.triangles, SimplifyOptions { max_error: 0.01, ..Default::default() });
        assert!(a.collapses.iter().all(|c| c.error <= 0.01));
        assert!(a.remaining_triangles > 100 && a.remaining_triangles < 5_120);
        let b = run(&m.positions, &m.triangles, SimplifyOptions { max_error: 0.01, ..Default::default() });
        assert_eq!(a, b, "deterministic");
    }
}

