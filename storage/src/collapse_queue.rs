//! The on-disk collapse queue (DESIGN §4; thesis ch. 10 §3.1).
//!
//! Fixed-size records `{priority: f32, target: u32, source: u32,
//! generation: u32}` (16 bytes, little-endian on the machines jnd runs on)
//! live in one memory-mapped scratch array (`scratch::ScratchVec`) as
//! *sorted runs*: each [`CollapseQueue::push`] sorts its batch and appends
//! it as a run, at most `run_records` long. [`CollapseQueue::pop_block`]
//! merges the heads of the runs through a heap and returns the `n`
//! lowest-priority records, reading only those (and one head per run).
//!
//! Runs (logarithmic method): after a push, the two newest runs are merged
//! into one appended to the array while the newer holds at least half as
//! many live records as the one before it, so live runs roughly halve from
//! the oldest to the newest and a record is merged about log₂ of the live
//! count times, each a sequential two-way merge. More than `MAX_RUNS` live
//! runs (pops can drain older runs below newer ones) are merged the same
//! way. When consumed and merged-away records make up more than
//! `GARBAGE_FACTOR` times the live ones, the live parts of the runs are
//! moved, as they are, to the front of the array, so what it holds stays
//! proportional to the live records.
//!
//! Order: ascending `priority`, then `target`, `source`, `generation` — a
//! total order, so the same pushes give the same pops (determinism).
//! Staleness is otherwise the caller's: a record whose `generation` no
//! longer matches its vertex is skipped, not searched for.
//!
//! Memory: the batch being sorted, the heap of run heads (one per live
//! run) and the block returned; the array's pages are the page cache's
//! (`release`).

use std::cmp::Ordering;
use std::collections::BinaryHeap;
use std::path::{Path, PathBuf};

use crate::error::StoreError;
use crate::scratch::ScratchVec;

/// One candidate collapse: merge `source` into `target`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct CollapseRecord {
    /// Lower collapses first (e.g. quadric error, later visual distance).
    pub priority: f32,
    pub target: u32,
    pub source: u32,
    /// The target's generation when the record was made.
    pub generation: u32,
}

impl CollapseRecord {
    /// The order as two integers: `priority` mapped to order-preserving
    /// bits (IEEE total order) then `target`; then `source`, `generation`.
    fn key(&self) -> (u64, u64) {
        let b = self.priority.to_bits();
        let ordered = if b >> 31 == 1 { !b } else { b | 1 << 31 };
        ((ordered as u64) << 32 | self.target as u64, (self.source as u64) << 32 | self.generation as u64)
    }

    fn key_cmp(&self, o: &Self) -> Ordering {
        self.key().cmp(&o.key())
    }
}

/// Live runs beyond this are merged.
const MAX_RUNS: usize = 64;
/// The array is compacted when it holds more than this many times the
/// live records (plus one run).
const GARBAGE_FACTOR: u64 = 2;
/// Records a shedding merge or compaction handles between releases (1 MiB).
const SHED_CHUNK: usize = 1 << 16;

#[derive(Debug, Clone, Copy)]
struct Run {
    /// First unread record (index into the array).
    next: u64,
    /// One past the last record.
    end: u64,
}

impl Run {
    fn left(&self) -> u64 {
        self.end - self.next
    }
}

/// Heap entry: a run's current head, with its key cached.
struct Head {
    key: (u64, u64),
    rec: CollapseRecord,
    run: usize,
}

impl Head {
    fn new(rec: CollapseRecord, run: usize) -> Head {
        Head { key: rec.key(), rec, run }
    }
}

impl PartialEq for Head {
    fn eq(&self, o: &Self) -> bool {
        self.key == o.key && self.run == o.run
    }
}
impl Eq for Head {}
impl PartialOrd for Head {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Head {
    // Reversed: BinaryHeap is a max-heap; the lowest record must come out first.
    fn cmp(&self, o: &Self) -> Ordering {
        o.key.cmp(&self.key).then(o.run.cmp(&self.run))
    }
}

pub struct CollapseQueue {
    path: PathBuf,
    /// Every run, consumed parts and merged-away runs included.
    records: ScratchVec<CollapseRecord>,
    /// Live runs, oldest (lowest in the array) first.
    runs: Vec<Run>,
    heap: BinaryHeap<Head>,
    run_records: usize,
    live: u64,
    /// Drop the pages a merge or compaction passes over from the resident
    /// set as it goes (under a memory budget).
    shed: bool,
}

impl CollapseQueue {
    /// A new, empty queue in `path` (replaced if it exists). Batches are
    /// split into runs of at most `run_records` records (≥ 1).
    pub fn create(path: impl Into<PathBuf>, run_records: usize) -> Result<CollapseQueue, StoreError> {
        let path = path.into();
        let (dir, name) = match (path.parent(), path.file_name().and_then(|n| n.to_str())) {
            (Some(d), Some(n)) => (d, n),
            _ => return Err(StoreError::invalid(&path, "a collapse queue needs a file name in a folder")),
        };
        let records = ScratchVec::new(if dir.as_os_str().is_empty() { Path::new(".") } else { dir }, name)?;
        Ok(CollapseQueue { path, records, runs: Vec::new(), heap: BinaryHeap::new(), run_records: run_records.max(1), live: 0, shed: false })
    }

    /// Let merges and compaction drop the pages they pass over from the
    /// resident set as they go (their records stay in the file): under a
    /// memory budget a merge of large runs then adds one chunk, not the
    /// runs, to the resident set.
    pub fn shed_as_it_goes(&mut self, shed: bool) {
        self.shed = shed;
    }

    /// Records not yet popped.
    pub fn len(&self) -> u64 {
        self.live
    }
    pub fn is_empty(&self) -> bool {
        self.live == 0
    }
    pub fn path(&self) -> &Path {
        &self.path
    }
    /// Drop the array's pages from the resident set (the records stay).
    pub fn release(&self) {
        self.records.release();
    }

    /// Live sorted runs (at most `MAX_RUNS` after a push).
    pub fn runs(&self) -> usize {
        self.runs.len()
    }

    /// Records the array holds, live or not (at most `GARBAGE_FACTOR`
    /// times the live ones plus one run after a push).
    pub fn stored(&self) -> usize {
        self.records.len()
    }

    /// Add records. NaN priorities are refused (they have no place in the order).
    pub fn push(&mut self, records: &mut [CollapseRecord]) -> Result<(), StoreError> {
        if let Some(r) = records.iter().find(|r| r.priority.is_nan()) {
            return Err(StoreError::invalid(&self.path, format!("collapse record {r:?} has a NaN priority")));
        }
        for batch in records.chunks_mut(self.run_records) {
            batch.sort_unstable_by(|a, b| a.key_cmp(b));
            let start = self.records.len() as u64;
            self.records.extend_from_slice(batch)?;
            self.runs.push(Run { next: start, end: start + batch.len() as u64 });
            self.live += batch.len() as u64;
        }
        self.runs.retain(|r| r.left() > 0);
        while self.runs.len() >= 2 {
            let k = self.runs.len();
            if 2 * self.runs[k - 1].left() < self.runs[k - 2].left() && k <= MAX_RUNS {
                break;
            }
            // Compacting first when the merged run would pass the limit.
            if self.records.len() as u64 + self.runs[k - 1].left() + self.runs[k - 2].left() > self.most_stored() {
                self.compact();
            }
            self.merge_newest()?;
        }
        if self.records.len() as u64 > self.most_stored() {
            self.compact();
        }
        // The heap holds one head per live run, by position.
        self.heap.clear();
        for (i, r) in self.runs.iter().enumerate() {
            self.heap.push(Head::new(self.records[r.next as usize], i));
        }
        Ok(())
    }

    /// The lowest priority queued, if any.
    pub fn peek_priority(&self) -> Option<f32> {
        self.heap.peek().map(|h| h.rec.priority)
    }

    /// The `n` lowest records, ascending (fewer when the queue holds fewer).
    pub fn pop_block(&mut self, n: usize) -> Result<Vec<CollapseRecord>, StoreError> {
        self.pop_block_below(n, f32::INFINITY)
    }

    /// The `n` lowest records of priority at most `limit`, ascending.
    pub fn pop_block_below(&mut self, n: usize, limit: f32) -> Result<Vec<CollapseRecord>, StoreError> {
        let mut out = Vec::with_capacity(n.min(self.live as usize));
        while out.len() < n {
            // Replace the top in place when its run goes on: one sift, not two.
            let Some(top) = self.heap.peek() else { break };
            if top.rec.priority > limit {
                break;
            }
            let run = top.run;
            out.push(top.rec);
            self.live -= 1;
            let r = &mut self.runs[run];
            r.next += 1;
            if r.next < r.end {
                let next = self.records[r.next as usize];
                let mut top = self.heap.peek_mut().expect("the heap has a top");
                *top = Head::new(next, run);
            } else {
                self.heap.pop();
            }
        }
        Ok(out)
    }

    /// What the array may hold before it is compacted.
    fn most_stored(&self) -> u64 {
        GARBAGE_FACTOR * self.live + self.run_records as u64
    }

    /// Merge the two newest runs into one appended to the array. With
    /// `shed`, the pages merged from and into leave the resident set a
    /// chunk at a time.
    fn merge_newest(&mut self) -> Result<(), StoreError> {
        let (b, a) = (self.runs.pop().expect("two runs"), self.runs.pop().expect("two runs"));
        let start = self.records.len();
        let n = (a.left() + b.left()) as usize;
        self.records.grow_unset(n)?;
        let (mut i, mut j) = (a.next as usize, b.next as usize);
        for lo in (start..start + n).step_by(SHED_CHUNK) {
            let hi = (lo + SHED_CHUNK).min(start + n);
            let (old, new) = self.records.split_at_mut(lo);
            for slot in &mut new[..hi - lo] {
                // Equal keys are equal records: either order gives the same bytes.
                if j == b.end as usize || (i < a.end as usize && old[i].key_cmp(&old[j]) != Ordering::Greater) {
                    *slot = old[i];
                    i += 1;
                } else {
                    *slot = old[j];
                    j += 1;
                }
            }
            if self.shed {
                self.records.release_range(a.next as usize..i);
                self.records.release_range(b.next as usize..j);
                self.records.release_range(lo..hi);
            }
        }
        self.runs.push(Run { next: start as u64, end: (start + n) as u64 });
        Ok(())
    }

    /// Move the live part of every run, in order, to the front of the
    /// array (a chunk at a time, shedding as `merge_newest` does).
    fn compact(&mut self) {
        let mut at = 0usize;
        for r in self.runs.iter_mut() {
            let left = r.left() as usize;
            for k in (0..left).step_by(SHED_CHUNK) {
                let m = SHED_CHUNK.min(left - k);
                let from = r.next as usize + k;
                self.records.copy_within(from..from + m, at + k);
                if self.shed {
                    self.records.release_range(from..from + m);
                    self.records.release_range(at + k..at + k + m);
                }
            }
            *r = Run { next: at as u64, end: (at + left) as u64 };
            at += left;
        }
        self.records.truncate(at);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeSet;

    fn rec(p: f32, t: u32) -> CollapseRecord {
        CollapseRecord { priority: p, target: t, source: t + 1, generation: 0 }
    }

    /// Total-order key for the reference model.
    fn key(r: &CollapseRecord) -> (u32, u32, u32, u32) {
        // Map f32 to an order-preserving u32 (positive priorities only here).
        (r.priority.to_bits(), r.target, r.source, r.generation)
    }

    #[test]
    fn pops_are_the_smallest_live_records_with_interleaved_pushes() {
        // Shedding pages as merges go changes no value.
        for shed in [false, true] {
            pops_in_order(shed);
        }
    }

    fn pops_in_order(shed: bool) {
        let dir = tempfile::tempdir().unwrap();
        let mut q = CollapseQueue::create(dir.path().join("q"), 37).unwrap();
        q.shed_as_it_goes(shed);
        let mut model: BTreeSet<(u32, u32, u32, u32)> = BTreeSet::new();
        let mut state = 12345u64;
        let mut rnd = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 33) as u32
        };
        let mut t = 0u32;
        for round in 0..200 {
            let mut batch: Vec<CollapseRecord> = (0..(rnd() % 300)).map(|_| { t += 2; rec((rnd() % 10_000) as f32 * 0.5, t) }).collect();
            for r in &batch {
                model.insert(key(r));
            }
            q.push(&mut batch).unwrap();
            assert!(q.runs() <= MAX_RUNS + 1);
            let n = (rnd() % 200) as usize;
            let got = q.pop_block(n).unwrap();
            let want: Vec<_> = model.iter().take(n).copied().collect();
            assert_eq!(got.iter().map(key).collect::<Vec<_>>(), want, "round {round}");
            for k in want {
                model.remove(&k);
            }
            assert_eq!(q.len(), model.len() as u64);
        }
        let rest = q.pop_block(usize::MAX).unwrap();
        assert_eq!(rest.len(), model.len());
        assert!(rest.windows(2).all(|w| w[0].key_cmp(&w[1]) != Ordering::Greater));
        assert!(q.is_empty());
    }

    #[test]
    fn compaction_keeps_the_array_proportional_to_live_records() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("q");
        let mut q = CollapseQueue::create(&p, 10).unwrap();
        for i in 0..(4 * MAX_RUNS as u32) {
            q.push(&mut (0..10).map(|k| rec((i * 10 + k) as f32, k)).collect::<Vec<_>>()).unwrap();
            // Checked after a push (pops only consume).
            assert!(q.stored() as u64 <= GARBAGE_FACTOR * q.len() + 10, "{} records held for {} live ones", q.stored(), q.len());
            q.pop_block(9).unwrap();
        }
        assert!(q.runs() <= MAX_RUNS);
        assert!(p.exists());
        drop(q);
        assert!(!p.exists(), "the queue file is removed with the queue");
    }

    #[test]
    fn runs_stay_logarithmic_in_the_live_records() {
        // Each push adds a run of 100; merging the newest two while the
        // newer is at least half the older leaves about log2 of them.
        let dir = tempfile::tempdir().unwrap();
        let mut q = CollapseQueue::create(dir.path().join("q"), 1000).unwrap();
        for i in 0..1000u32 {
            q.push(&mut (0..100).map(|k| rec(((k * 7919 + i * 104729) % 100_003) as f32, i * 100 + k)).collect::<Vec<_>>()).unwrap();
            let bound = (q.len() as f64 / 100.0).log2().floor() as usize + 2;
            assert!(q.runs() <= bound, "{} runs for {} live records", q.runs(), q.len());
        }
        let all = q.pop_block(usize::MAX).unwrap();
        assert_eq!(all.len(), 100_000);
        assert!(all.windows(2).all(|w| w[0].key_cmp(&w[1]) == Ordering::Less));
    }

    #[test]
    fn nan_priorities_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let mut q = CollapseQueue::create(dir.path().join("q"), 8).unwrap();
        assert!(q.push(&mut [rec(f32::NAN, 1)]).is_err());
        assert!(q.is_empty());
    }
}
