//! A progressive mesh refined for views, holding only the pages it fetched.
//!
//! Opening reads the prefix of the file — header, page index, base mesh —
//! in one request (two if it is longer than [`FIRST_READ`]). `refine`
//! fetches the pages whose bounding sphere a camera wants (their largest
//! split distance reaches the eye, their sphere meets the view cone; runs
//! of adjacent pages in one request), takes from them the splits it wants,
//! closes that set under what each split needs (`jnd_storage::jpm::Closure`,
//! fetching the pages that hold them), undoes the applied splits outside
//! it (latest first) and applies the new ones in file order. The mesh is valid after every refine, whatever was fetched (see
//! docs/jpm.md); a page that does not decode is an error naming it, and
//! the mesh stays as it was.
//! Positions and triangles only; attributes stay in the file for now.
//! [`LodMesh::refine_with_geomorphs`] also returns the geomorphs from the
//! old mesh to the new one; [`LodMesh::refine_prioritized`] and
//! [`LodMesh::refine_streaming`] refine to what has arrived, fetching a
//! few pages a step or on the background thread of `fetcher.rs`.

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

use jnd_storage::jpm::{page_of_split, Closure, JpmError, JpmReader, PageEntry, Split};

use crate::fetcher::{Arrival, Fetcher};
use crate::source::Source;
use crate::view::{Region, View};
use crate::ClientError;

/// How a refine step gets its pages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Fetching {
    /// Every page the view and the closure need, before applying.
    All,
    /// At most this many, then what has arrived.
    Budget(usize),
    /// None now: the fetch thread brings them for later steps.
    Background,
}

/// Bytes asked for first, hoping header, index and base mesh fit.
pub const FIRST_READ: u64 = 64 << 10;

/// A decoded page and the file id of the first triangle of each split.
pub(crate) struct Page {
    splits: Vec<Split>,
    first_triangle: Vec<u32>,
}

pub struct LodMesh {
    source: Arc<dyn Source>,
    prefix: Arc<Vec<u8>>,
    /// What the first read brought beyond the prefix (the first pages, in
    /// a small file): used instead of asking again.
    head: Arc<Vec<u8>>,
    cache: HashMap<usize, Page>,
    /// The page index and base vertex count, parsed once.
    index: Vec<PageEntry>,
    base_vertices: u32,
    applied: Vec<bool>,
    positions: Vec<[f32; 3]>,
    base_positions: Vec<[f32; 3]>,
    has_vertex: Vec<bool>,
    triangles: Vec<[u32; 3]>,
    has_triangle: Vec<bool>,
    /// Pages the last prioritized step found its splits needed, not held.
    pending: Vec<usize>,
    /// `refine_streaming`: the fetch thread (started by its first call)
    /// and the pages that failed, with why (never asked for again).
    fetcher: Option<Fetcher>,
    failed: HashMap<usize, String>,
}

/// A smooth transition between two meshes of the hierarchy: fixed
/// triangles over vertices that move linearly from `from` to `to`.
#[derive(Debug, Clone, PartialEq)]
pub struct Geomorph {
    pub triangles: Vec<[u32; 3]>,
    pub from: Vec<[f32; 3]>,
    pub to: Vec<[f32; 3]>,
}

impl Geomorph {
    /// Over `triangles` (file ids), compacted, with each vertex's ends.
    fn over(triangles: &[[u32; 3]], from: impl Fn(u32) -> [f32; 3], to: impl Fn(u32) -> [f32; 3]) -> Geomorph {
        let mut id: HashMap<u32, u32> = HashMap::new();
        let mut g = Geomorph { triangles: Vec::with_capacity(triangles.len()), from: Vec::new(), to: Vec::new() };
        for t in triangles {
            let c = t.map(|v| {
                *id.entry(v).or_insert_with(|| {
                    g.from.push(from(v));
                    g.to.push(to(v));
                    (g.from.len() - 1) as u32
                })
            });
            g.triangles.push(c);
        }
        g
    }

    /// Vertex positions at `t` (0: `from`, 1: `to`, exactly).
    pub fn positions(&self, t: f32) -> Vec<[f32; 3]> {
        if t >= 1.0 {
            return self.to.clone();
        }
        if t <= 0.0 {
            return self.from.clone();
        }
        self.from.iter().zip(&self.to).map(|(a, b)| [0, 1, 2].map(|k| a[k] + t * (b[k] - a[k]))).collect()
    }
}

/// What one `refine` did and what the client holds after it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RefineStats {
    pub wanted: usize,
    pub applied: usize,
    /// Splits undone because the view no longer wants them (coarsening).
    pub undone: usize,
    pub splits_applied_total: usize,
    pub triangles: usize,
    pub pages_fetched: usize,
    pub pages: usize,
    pub requests: u64,
    pub bytes_fetched: u64,
    pub file_bytes: u64,
    pub refine_seconds: f64,
    /// Of which undoing and applying splits (no fetching, no closure).
    pub apply_seconds: f64,
    /// `refine_prioritized` and `refine_streaming`: pages still to fetch
    /// for this view (0 after `refine`).
    pub pages_missing: usize,
    /// `refine_streaming`: pages that failed to arrive since the last step,
    /// each with its error; they are skipped, with every split needing them.
    pub pages_failed: Vec<String>,
}

fn jpm(what: &str) -> impl Fn(JpmError) -> ClientError + '_ {
    move |source| ClientError::Jpm { what: what.to_string(), error: source }
}

impl LodMesh {
    pub fn open(source: Box<dyn Source>) -> Result<LodMesh, ClientError> {
        let source: Arc<dyn Source> = Arc::from(source);
        let name = source.name().to_string();
        let mut prefix = source.read(0, FIRST_READ.min(source.len()))?;
        let need = JpmReader::prefix_len(&prefix).map_err(jpm(&name))?;
        if need > source.len() {
            return Err(ClientError::Jpm { what: name, error: JpmError::Invalid(format!("its base mesh ends at byte {need}, past the end")) });
        }
        if need > prefix.len() as u64 {
            let rest = source.read(prefix.len() as u64, need - prefix.len() as u64)?;
            prefix.extend_from_slice(&rest);
        }
        let head = prefix.split_off(need as usize);
        let r = JpmReader::new(&prefix).map_err(jpm(&name))?;
        let (positions, triangles) = r.base_mesh().map_err(jpm(&name))?;
        let splits = r.splits as usize;
        let (index, base_vertices) = (r.pages.clone(), r.base_vertices);
        drop(r);
        Ok(LodMesh {
            source,
            prefix: Arc::new(prefix),
            head: Arc::new(head),
            cache: HashMap::new(),
            index,
            base_vertices,
            applied: vec![false; splits],
            has_vertex: vec![true; positions.len()],
            base_positions: positions.clone(),
            has_triangle: vec![true; triangles.len()],
            positions,
            triangles,
            pending: Vec::new(),
            fetcher: None,
            failed: HashMap::new(),
        })
    }

    pub fn reader(&self) -> JpmReader<'_> {
        JpmReader::new(&self.prefix).expect("checked when opened")
    }

    /// Refine and coarsen for `camera` (or any [`View`]): afterwards
    /// exactly the splits it wants and what they need are applied.
    pub fn refine(&mut self, camera: &impl View) -> Result<RefineStats, ClientError> {
        self.refine_step(camera, false, Fetching::All).map(|(st, _)| st)
    }

    /// One step of prioritized, incremental refinement: fetch at most
    /// `pages` pages not held yet — first those the last step found its
    /// splits needed, then the view's by importance (`View::importance`) —
    /// and refine to what has arrived: every wanted split in a held page
    /// whose needs all lie in held pages. The mesh is valid after every
    /// step; `pages_missing` in the stats says how many pages are still to
    /// come (0: the mesh is what `refine` gives). Call again (e.g. once a
    /// frame) until it is 0.
    pub fn refine_prioritized(&mut self, camera: &impl View, pages: usize) -> Result<RefineStats, ClientError> {
        self.refine_step(camera, false, Fetching::Budget(pages)).map(|(st, _)| st)
    }

    /// One step of asynchronous refinement, for a render loop: it never
    /// waits for the network. It takes the pages a background thread has
    /// brought since the last step, refines to them as
    /// [`LodMesh::refine_prioritized`] does, and hands the thread the new
    /// wish list — the pages the held splits need first, then the view's
    /// by importance — replacing the last one, so a moving camera's stale
    /// wishes are dropped. A page that fails to arrive or decode is
    /// reported once in `pages_failed` and skipped with every split that
    /// needs it. `pages_missing` 0: the mesh is what `refine` gives (less
    /// what needs failed pages).
    pub fn refine_streaming(&mut self, camera: &impl View) -> Result<RefineStats, ClientError> {
        self.refine_step(camera, false, Fetching::Background).map(|(st, _)| st)
    }

    /// [`LodMesh::refine`], and the geomorphs that take the mesh there
    /// smoothly (Hoppe 1996 §5): first, when it coarsens, one over the mesh
    /// as it was, whose undone vertices slide into the vertices they merge
    /// with; then, when it refines, one over the new mesh, whose new
    /// vertices slide out of the vertices they split from. Played in order
    /// from `t = 0` to `t = 1`, each starts where the last ended; the client
    /// is already in the final state.
    pub fn refine_with_geomorphs(&mut self, camera: &impl View) -> Result<(RefineStats, Vec<Geomorph>), ClientError> {
        self.refine_step(camera, true, Fetching::All)
    }

    /// The pages to ask for next: `first` (not held), then the view's
    /// candidates not held by importance, none that failed.
    fn wish_list(&self, r: &JpmReader, camera: &impl View, first: &[usize], candidates: &[usize]) -> Vec<usize> {
        let skip = |p: &usize| self.cache.contains_key(p) || self.failed.contains_key(p);
        let mut order: Vec<usize> = first.iter().copied().filter(|p| !skip(p)).collect();
        let mut rest: Vec<(f64, usize)> =
            candidates.iter().copied().filter(|p| !skip(p) && !first.contains(p)).map(|p| (camera.importance(&Region::of_page(&r.pages[p])), p)).collect();
        rest.sort_unstable_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        order.extend(rest.into_iter().map(|(_, p)| p));
        order
    }

    fn refine_step(&mut self, camera: &impl View, morph: bool, fetching: Fetching) -> Result<(RefineStats, Vec<Geomorph>), ClientError> {
        let t = Instant::now();
        let before_pages = self.cache.len();
        let mut pages_failed = Vec::new();
        if let (Fetching::Background, Some(f)) = (fetching, &self.fetcher) {
            for a in f.arrived() {
                match a {
                    Arrival::Page(p, page) => {
                        self.cache.insert(p, page);
                    }
                    Arrival::Failed(p, msg) => {
                        pages_failed.push(msg.clone());
                        self.failed.insert(p, msg);
                    }
                }
            }
        }
        let prefix = self.prefix.clone();
        let r = JpmReader::new(&prefix).expect("checked when opened");
        let candidates: Vec<usize> = (0..r.pages.len()).filter(|&p| camera.wants(&Region::of_page(&r.pages[p]))).collect();
        match fetching {
            Fetching::All => fetch_pages(&r, &*self.source, &self.head, &mut self.cache, &candidates)?,
            Fetching::Budget(n) => {
                let mut order = self.wish_list(&r, camera, &self.pending, &candidates);
                order.truncate(n);
                fetch_pages(&r, &*self.source, &self.head, &mut self.cache, &order)?;
            }
            Fetching::Background => {}
        }
        let mut wanted = Vec::new();
        for &p in candidates.iter().filter(|p| self.cache.contains_key(p)) {
            let first = r.pages[p].first_split;
            for (k, s) in self.cache[&p].splits.iter().enumerate() {
                let j = first + k as u32;
                if camera.wants(&Region::of_split(s)) {
                    wanted.push(j);
                }
            }
        }
        // What the wanted splits need, fetching the pages that hold it — or,
        // step by step, only from the pages held.
        if fetching != Fetching::All {
            let cache = &self.cache;
            let (chosen, missing) = Closure::new(&r)
                .of_available(wanted.iter().copied(), &|p| cache.contains_key(&p), &mut |p| Ok(cache[&p].splits.clone()))
                .map_err(jpm(self.source.name()))?;
            let missing: Vec<usize> = missing.into_iter().filter(|p| !self.failed.contains_key(p)).collect();
            let wishes = self.wish_list(&r, camera, &missing, &candidates);
            let pages_missing = wishes.len();
            if fetching == Fetching::Background {
                let f = self.fetcher.get_or_insert_with(|| Fetcher::start(self.source.clone(), self.prefix.clone(), self.head.clone()));
                f.wish(wishes);
            }
            self.pending = missing;
            drop(r);
            let (mut st, morphs) = self.move_to(chosen, morph, wanted.len(), t, before_pages);
            st.pages_missing = pages_missing;
            st.pages_failed = pages_failed;
            return Ok((st, morphs));
        }
        let (source, head, cache) = (&*self.source, &self.head, &mut self.cache);
        let mut failed = None;
        let chosen = Closure::new(&r).of(wanted.iter().copied(), &mut |p| {
            if let Err(e) = fetch_pages(&r, source, head, cache, &[p]) {
                let msg = e.to_string();
                failed = Some(e);
                return Err(JpmError::Invalid(msg));
            }
            Ok(cache[&p].splits.clone())
        });
        let chosen = match (chosen, failed) {
            (_, Some(e)) => return Err(e),
            (Err(e), None) => return Err(ClientError::Jpm { what: source.name().to_string(), error: e }),
            (Ok(c), None) => c,
        };
        drop(r);
        Ok(self.move_to(chosen, morph, wanted.len(), t, before_pages))
    }

    /// Undo and apply splits until exactly `chosen` (closed) is applied,
    /// with the geomorphs when asked.
    fn move_to(&mut self, chosen: Vec<u32>, morph: bool, wanted: usize, t: Instant, before_pages: usize) -> (RefineStats, Vec<Geomorph>) {
        // Coarsen: undo what the view no longer needs, latest first (no
        // split still applied needs them, or they would be in `chosen`),
        // then refine: apply what it needs, in file order. Independent
        // splits commute, so the mesh depends on `chosen` alone.
        let t_apply = Instant::now();
        let mut keep = vec![false; self.applied.len()];
        for &j in &chosen {
            keep[j as usize] = true;
        }
        let mut morphs = Vec::new();
        let undo: Vec<u32> = (0..self.applied.len() as u32).rev().filter(|&j| self.applied[j as usize] && !keep[j as usize]).collect();
        let before = (morph && !undo.is_empty()).then(|| (self.positions.clone(), self.alive_triangles()));
        // A vertex an undo removes merges into its split's vertex.
        let mut merged_into: HashMap<u32, u32> = HashMap::new();
        for &j in &undo {
            if morph {
                merged_into.insert(self.base_vertices + j, self.split_record(j).vertex);
            }
            self.undo(j);
        }
        if let Some((from, triangles)) = before {
            let to = |v: u32| {
                let mut v = v;
                while let Some(&u) = merged_into.get(&v) {
                    v = u;
                }
                self.positions[v as usize]
            };
            morphs.push(Geomorph::over(&triangles, |v| from[v as usize], to));
        }
        let apply: Vec<u32> = chosen.into_iter().filter(|&j| !self.applied[j as usize]).collect();
        // Where each vertex starts: where it is now; a new one where the
        // vertex it splits from starts.
        let mut start: Option<Vec<[f32; 3]>> = (morph && !apply.is_empty()).then(|| self.positions.clone());
        for &j in &apply {
            if let Some(st) = start.as_mut() {
                let v = self.split_record(j).vertex as usize;
                let new = (self.base_vertices + j) as usize;
                if st.len() <= new {
                    st.resize(new + 1, [0.0; 3]);
                }
                st[new] = st[v];
            }
            self.apply(j);
        }
        if let Some(st) = start {
            morphs.push(Geomorph::over(&self.alive_triangles(), |v| st[v as usize], |v| self.positions[v as usize]));
        }
        let (applied, undone) = (apply.len(), undo.len());
        let apply_seconds = t_apply.elapsed().as_secs_f64();
        let (requests, bytes_fetched) = self.source.fetched();
        (
            RefineStats {
                wanted,
                applied,
                undone,
                splits_applied_total: self.applied.iter().filter(|&&a| a).count(),
                triangles: self.has_triangle.iter().filter(|&&h| h).count(),
                pages_fetched: self.cache.len() - before_pages,
                pages: self.cache.len(),
                requests,
                bytes_fetched,
                file_bytes: self.source.len(),
                refine_seconds: t.elapsed().as_secs_f64(),
                apply_seconds,
                pages_missing: 0,
                pages_failed: Vec::new(),
            },
            morphs,
        )
    }

    /// Split `j`'s record (its page is held).
    fn split_record(&self, j: u32) -> &Split {
        let p = page_of_split(&self.index, j);
        &self.cache[&p].splits[(j - self.index[p].first_split) as usize]
    }

    /// The live triangles, in file ids.
    fn alive_triangles(&self) -> Vec<[u32; 3]> {
        self.triangles.iter().zip(&self.has_triangle).filter(|(_, &h)| h).map(|(t, _)| *t).collect()
    }

    /// Apply split `j`, whose page is held and whose needs are applied.
    fn apply(&mut self, j: u32) {
        let p = page_of_split(&self.index, j);
        let k = (j - self.index[p].first_split) as usize;
        let new = (self.base_vertices + j) as usize;
        let page = &self.cache[&p];
        let s = &page.splits[k];
        let grow = |n: usize, v: &mut Vec<[f32; 3]>, h: &mut Vec<bool>| {
            if v.len() < n {
                v.resize(n, [0.0; 3]);
                h.resize(n, false);
            }
        };
        grow(new + 1, &mut self.positions, &mut self.has_vertex);
        self.positions[s.vertex as usize] = s.vertex_at;
        self.positions[new] = s.new_at;
        self.has_vertex[new] = true;
        for &m in &s.moved {
            for c in self.triangles[m as usize].iter_mut().filter(|c| **c == s.vertex) {
                *c = new as u32;
            }
        }
        let first = page.first_triangle[k] as usize;
        let end = first + s.new_triangles.len();
        if self.triangles.len() < end {
            self.triangles.resize(end, [0; 3]);
            self.has_triangle.resize(end, false);
        }
        for (i, t) in s.new_triangles.iter().enumerate() {
            self.triangles[first + i] = *t;
            self.has_triangle[first + i] = true;
        }
        self.applied[j as usize] = true;
    }

    /// Undo split `j`, applied, with no applied split needing it.
    fn undo(&mut self, j: u32) {
        let (index, b) = (&self.index, self.base_vertices);
        let record = |cache: &HashMap<usize, Page>, i: u32| -> Split {
            let p = page_of_split(index, i);
            cache[&p].splits[(i - index[p].first_split) as usize].clone()
        };
        let s = record(&self.cache, j);
        let new = b + j;
        // Where its vertex was before: as its previous split left it, as
        // the split that created it placed it, or as in the base mesh.
        let before = match s.previous {
            Some(p) => record(&self.cache, p).vertex_at,
            None if s.vertex >= b => record(&self.cache, s.vertex - b).new_at,
            None => self.base_positions[s.vertex as usize],
        };
        self.positions[s.vertex as usize] = before;
        for &m in &s.moved {
            for c in self.triangles[m as usize].iter_mut().filter(|c| **c == new) {
                *c = s.vertex;
            }
        }
        let p = page_of_split(&self.index, j);
        let first = self.cache[&p].first_triangle[(j - self.index[p].first_split) as usize] as usize;
        self.has_triangle[first..first + s.new_triangles.len()].fill(false);
        self.has_vertex[new as usize] = false;
        self.applied[j as usize] = false;
    }

    /// Pages held (fetched), sorted.
    pub fn pages_held(&self) -> Vec<usize> {
        let mut p: Vec<usize> = self.cache.keys().copied().collect();
        p.sort_unstable();
        p
    }

    /// The current mesh, compacted: (positions, triangles).
    pub fn mesh(&self) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
        let mut id = vec![u32::MAX; self.positions.len()];
        let mut pos = Vec::new();
        for (v, p) in self.positions.iter().enumerate() {
            if self.has_vertex[v] {
                id[v] = pos.len() as u32;
                pos.push(*p);
            }
        }
        let tris = self.triangles.iter().zip(&self.has_triangle).filter(|(_, &h)| h).map(|(t, _)| t.map(|v| id[v as usize])).collect();
        (pos, tris)
    }
}

/// Fetch and decode the pages `want` that `cache` lacks, adjacent ones in
/// one request.
pub(crate) fn fetch_pages(r: &JpmReader, source: &dyn Source, head: &[u8], cache: &mut HashMap<usize, Page>, want: &[usize]) -> Result<(), ClientError> {
    let mut missing: Vec<usize> = want.iter().copied().filter(|p| !cache.contains_key(p)).collect();
    missing.sort_unstable();
    missing.dedup();
    let mut i = 0;
    while i < missing.len() {
        let mut j = i + 1;
        while j < missing.len() && missing[j] == missing[j - 1] + 1 {
            j += 1;
        }
        let (first, last) = (r.pages[missing[i]], r.pages[missing[j - 1]]);
        let (start, end) = (first.offset, last.offset + last.bytes as u64);
        let held = r.prefix_bytes()..r.prefix_bytes() + head.len() as u64;
        // What the first read brought is not asked for again.
        let bytes = if held.contains(&start) {
            let mut b = head[(start - held.start) as usize..(end.min(held.end) - held.start) as usize].to_vec();
            if end > held.end {
                b.extend(source.read(held.end, end - held.end)?);
            }
            b
        } else {
            source.read(start, end - start)?
        };
        for &p in &missing[i..j] {
            let e = r.pages[p];
            let at = (e.offset - first.offset) as usize;
            let what = format!("{} page {p}", source.name());
            let slice = bytes.get(at..at + e.bytes as usize).ok_or_else(|| ClientError::Jpm { what: what.clone(), error: JpmError::Invalid("short read".into()) })?;
            let splits = r.decode_page(p, slice, &mut r.page_start(p)).map_err(jpm(&what))?;
            let mut first_triangle = Vec::with_capacity(splits.len());
            let mut t = e.first_triangle;
            for s in &splits {
                first_triangle.push(t);
                t += s.new_triangles.len() as u32;
            }
            cache.insert(p, Page { splits, first_triangle });
        }
        i = j;
    }
    Ok(())
}
