//! The on-disk collapse queue (DESIGN §4; thesis ch. 10 §3.1).
//!
//! Fixed-size little-endian records `{priority: f32, target: u32, source:
//! u32, generation: u32}` (16 bytes) live in one file as *sorted runs*: each
//! [`CollapseQueue::push`] sorts its batch and appends it as a run, at most
//! `run_records` long. [`CollapseQueue::pop_block`] merges the heads of the
//! runs through a heap and returns the `n` lowest-priority records, reading
//! only those (and one head per run) from the memory-mapped file.
//!
//! Order: ascending `priority`, then `target`, `source`, `generation` — a
//! total order, so the same pushes give the same pops (determinism).
//! Staleness is the caller's: a record whose `generation` no longer matches
//! its vertex is skipped, not searched for. When more than `MAX_RUNS` runs
//! are live they are merged into one, so a pop touches a bounded number of
//! runs; the file is rewritten compactly at that point, so its size stays
//! proportional to the live records.
//!
//! Memory: `16 × run_records` for the batch being sorted, plus the heap of
//! run heads (`MAX_RUNS` entries) and the block returned.

use std::cmp::Ordering;
use std::collections::BinaryHeap;
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use memmap2::Mmap;

use crate::error::StoreError;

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

const RECORD_BYTES: u64 = 16;
/// Live runs beyond this are merged into one.
const MAX_RUNS: usize = 64;

#[derive(Debug, Clone, Copy)]
struct Run {
    /// First unread record (index into the file).
    next: u64,
    /// One past the last record.
    end: u64,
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
        self.cmp(o) == Ordering::Equal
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
    file: File,
    /// Records in the file, live or consumed.
    written: u64,
    map: Option<Mmap>,
    /// Records the map covers.
    mapped: u64,
    runs: Vec<Run>,
    heap: BinaryHeap<Head>,
    run_records: usize,
    live: u64,
}

impl CollapseQueue {
    /// A new, empty queue in `path` (replaced if it exists). Batches are
    /// split into runs of at most `run_records` records (≥ 1).
    pub fn create(path: impl Into<PathBuf>, run_records: usize) -> Result<CollapseQueue, StoreError> {
        let path = path.into();
        let file = OpenOptions::new().read(true).write(true).create(true).truncate(true).open(&path).map_err(|e| StoreError::io(&path, e))?;
        Ok(CollapseQueue { path, file, written: 0, map: None, mapped: 0, runs: Vec::new(), heap: BinaryHeap::new(), run_records: run_records.max(1), live: 0 })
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
    /// Drop the mapped file's pages from the resident set (the records
    /// stay in the file).
    pub fn release(&self) {
        if let Some(m) = &self.map {
            // SAFETY: a read-only file mapping: the pages are read back
            // from the file on the next access.
            let _ = unsafe { m.unchecked_advise(memmap2::UncheckedAdvice::DontNeed) };
        }
    }

    /// Live sorted runs (at most `MAX_RUNS` after a push).
    pub fn runs(&self) -> usize {
        self.runs.len()
    }

    /// Add records. NaN priorities are refused (they have no place in the order).
    pub fn push(&mut self, records: &mut [CollapseRecord]) -> Result<(), StoreError> {
        if let Some(r) = records.iter().find(|r| r.priority.is_nan()) {
            return Err(StoreError::invalid(&self.path, format!("collapse record {r:?} has a NaN priority")));
        }
        for batch in records.chunks_mut(self.run_records) {
            batch.sort_unstable_by(|a, b| a.key_cmp(b));
            let start = self.append(batch)?;
            self.add_run(Run { next: start, end: start + batch.len() as u64 })?;
        }
        if self.runs.len() > MAX_RUNS {
            self.compact()?;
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
            self.runs[run].next += 1;
            if self.runs[run].next < self.runs[run].end {
                let next = self.record(self.runs[run].next)?;
                let mut top = self.heap.peek_mut().expect("the heap has a top");
                *top = Head::new(next, run);
            } else {
                self.heap.pop();
            }
        }
        Ok(out)
    }

    fn append(&mut self, recs: &[CollapseRecord]) -> Result<u64, StoreError> {
        let start = self.written;
        self.file.seek(SeekFrom::Start(start * RECORD_BYTES)).map_err(|e| StoreError::io(&self.path, e))?;
        let mut w = BufWriter::with_capacity(1 << 20, &self.file);
        w.write_all(bytemuck::cast_slice(recs)).map_err(|e| StoreError::io(&self.path, e))?;
        w.flush().map_err(|e| StoreError::io(&self.path, e))?;
        self.written += recs.len() as u64;
        self.live += recs.len() as u64;
        Ok(start)
    }

    fn add_run(&mut self, run: Run) -> Result<(), StoreError> {
        if run.next < run.end {
            let idx = self.runs.len();
            self.runs.push(run);
            let head = self.record(run.next)?;
            self.heap.push(Head::new(head, idx));
        }
        Ok(())
    }

    /// Record `i` of the file, remapping when the file has grown.
    fn record(&mut self, i: u64) -> Result<CollapseRecord, StoreError> {
        if i >= self.mapped {
            // SAFETY: the queue file is private to this queue (created and
            // truncated by it); nothing else shrinks it while mapped.
            let map = unsafe { Mmap::map(&self.file) }.map_err(|e| StoreError::io(&self.path, e))?;
            self.mapped = map.len() as u64 / RECORD_BYTES;
            self.map = Some(map);
        }
        let map = self.map.as_ref().filter(|_| i < self.mapped).ok_or_else(|| StoreError::invalid(&self.path, format!("record {i} past the end of the queue file")))?;
        let o = (i * RECORD_BYTES) as usize;
        Ok(bytemuck::pod_read_unaligned(&map[o..o + RECORD_BYTES as usize]))
    }

    /// Merge every live run into one, rewriting the file compactly.
    fn compact(&mut self) -> Result<(), StoreError> {
        let tmp_path = self.path.with_extension("compact");
        {
            let tmp = File::create(&tmp_path).map_err(|e| StoreError::io(&tmp_path, e))?;
            let mut w = BufWriter::with_capacity(1 << 20, tmp);
            let mut n = 0u64;
            while let Some(Head { rec, run, .. }) = self.heap.pop() {
                w.write_all(bytemuck::bytes_of(&rec)).map_err(|e| StoreError::io(&tmp_path, e))?;
                n += 1;
                self.runs[run].next += 1;
                if self.runs[run].next < self.runs[run].end {
                    let next = self.record(self.runs[run].next)?;
                    self.heap.push(Head::new(next, run));
                }
            }
            w.flush().map_err(|e| StoreError::io(&tmp_path, e))?;
            debug_assert_eq!(n, self.live);
        }
        self.map = None;
        self.mapped = 0;
        std::fs::rename(&tmp_path, &self.path).map_err(|e| StoreError::io(&self.path, e))?;
        self.file = OpenOptions::new().read(true).write(true).open(&self.path).map_err(|e| StoreError::io(&self.path, e))?;
        self.written = self.live;
        self.runs.clear();
        self.heap.clear();
        let live = self.live;
        self.add_run(Run { next: 0, end: live })
    }
}

impl Drop for CollapseQueue {
    fn drop(&mut self) {
        self.map = None;
        let _ = std::fs::remove_file(&self.path);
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
        let dir = tempfile::tempdir().unwrap();
        let mut q = CollapseQueue::create(dir.path().join("q"), 37).unwrap();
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
    fn compaction_keeps_the_file_proportional_to_live_records() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("q");
        let mut q = CollapseQueue::create(&p, 10).unwrap();
        for i in 0..(MAX_RUNS as u32 + 5) {
            q.push(&mut (0..10).map(|k| rec((i * 10 + k) as f32, k)).collect::<Vec<_>>()).unwrap();
            q.pop_block(9).unwrap();
        }
        assert!(q.runs() <= MAX_RUNS);
        let bytes = std::fs::metadata(&p).unwrap().len();
        assert!(bytes <= (q.len() + 10 * MAX_RUNS as u64) * RECORD_BYTES, "{bytes} bytes for {} live records", q.len());
        drop(q);
        assert!(!p.exists(), "the queue file is removed with the queue");
    }

    #[test]
    fn nan_priorities_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let mut q = CollapseQueue::create(dir.path().join("q"), 8).unwrap();
        assert!(q.push(&mut [rec(f32::NAN, 1)]).is_err());
        assert!(q.is_empty());
    }
}
