//! The collapse queue cut into spatial windows, so that simplifying a mesh
//! whose working state exceeds the memory budget touches one region at a
//! time instead of the whole mesh every block.
//!
//! Vertices are cut into `k` windows of consecutive ids (after spectral
//! sequencing a run of ids is a compact surface region); a record lives in
//! the queue of its target's window. [`WindowedQueue::next_block`] sweeps
//! the windows in order, taking from each the blocks of priority at most a
//! level τ, then raises τ (×[`LEVEL_STEP`], at least to the lowest
//! priority queued) and sweeps again. With one window τ is infinite and
//! this is the plain global queue, so a mesh that fits its budget is
//! simplified exactly as without windows. With several, greedy order holds
//! inside a window and level; across windows a collapse may go up to one
//! level step (1.5× in mean squared distance) before a cheaper one
//! elsewhere. Deterministic: the window count depends only on the mesh size
//! and the budget.

use std::path::Path;

use jnd_storage::collapse_queue::{CollapseQueue, CollapseRecord};
use jnd_storage::StoreError;

/// Scratch bytes of the collapse loop's mesh state per vertex and per
/// triangle (`simplify::Mesh` and the loop's per-vertex marks).
pub const STATE_BYTES_PER_VERTEX: u64 = 147;
pub const STATE_BYTES_PER_TRIANGLE: u64 = 24;
/// Factor between successive levels of a sweep.
pub const LEVEL_STEP: f32 = 1.5;

/// One window when the state fits half the budget (or there is none);
/// else enough windows that one holds about a quarter of the budget.
pub fn window_count(vertices: usize, triangles: usize, budget: Option<u64>) -> usize {
    let state = STATE_BYTES_PER_VERTEX * vertices as u64 + STATE_BYTES_PER_TRIANGLE * triangles as u64;
    match budget {
        Some(b) if state > b / 2 => (state.saturating_mul(4).div_ceil(b.max(1))).clamp(2, 1024) as usize,
        _ => 1,
    }
}

pub struct WindowedQueue {
    queues: Vec<CollapseQueue>,
    /// Vertices per window.
    width: usize,
    /// The window being taken from; `queues.len()` before a sweep starts.
    current: usize,
    level: f32,
    buckets: Vec<Vec<CollapseRecord>>,
}

impl WindowedQueue {
    pub fn create(dir: &Path, windows: usize, vertices: usize) -> Result<WindowedQueue, StoreError> {
        let windows = windows.max(1);
        let queues = (0..windows).map(|k| CollapseQueue::create(dir.join(format!("collapse.{k}.queue")), 1 << 20)).collect::<Result<Vec<_>, _>>()?;
        Ok(WindowedQueue { queues, width: vertices.div_ceil(windows).max(1), current: windows, level: f32::NEG_INFINITY, buckets: vec![Vec::new(); windows] })
    }

    /// Under a memory budget: merges drop the pages they pass over as they
    /// go (`CollapseQueue::shed_as_it_goes`).
    pub fn shed_as_it_goes(&mut self, shed: bool) {
        self.queues.iter_mut().for_each(|q| q.shed_as_it_goes(shed));
    }

    fn window_of(&self, v: u32) -> usize {
        (v as usize / self.width).min(self.queues.len() - 1)
    }

    /// Queue records, each in its target's window.
    pub fn push(&mut self, records: &mut Vec<CollapseRecord>) -> Result<(), StoreError> {
        if self.queues.len() == 1 {
            return self.queues[0].push(records);
        }
        for r in records.drain(..) {
            let k = self.window_of(r.target);
            self.buckets[k].push(r);
        }
        for k in 0..self.queues.len() {
            if !self.buckets[k].is_empty() {
                self.queues[k].push(&mut self.buckets[k])?;
                self.buckets[k].clear();
            }
        }
        Ok(())
    }

    /// The next block of at most `n` records: `Some(empty)` when the
    /// current window is done at this level (the caller may shed pages),
    /// `None` when every queue is empty.
    pub fn next_block(&mut self, n: usize) -> Result<Option<Vec<CollapseRecord>>, StoreError> {
        if self.current == self.queues.len() {
            let Some(lowest) = self.queues.iter().filter_map(|q| q.peek_priority()).min_by(f32::total_cmp) else { return Ok(None) };
            self.level = if self.queues.len() == 1 {
                f32::INFINITY
            } else if self.level > 0.0 {
                (self.level * LEVEL_STEP).max(lowest)
            } else {
                lowest
            };
            self.current = 0;
        }
        let block = self.queues[self.current].pop_block_below(n, self.level)?;
        if block.is_empty() {
            self.current += 1;
        }
        Ok(Some(block))
    }

    /// Drop every queue's mapped pages from the resident set.
    pub fn release(&self) {
        for q in &self.queues {
            q.release();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(p: f32, t: u32) -> CollapseRecord {
        CollapseRecord { priority: p, target: t, source: t + 1, generation: 0 }
    }

    #[test]
    fn one_window_is_the_global_queue_and_windows_sweep_by_level() {
        assert_eq!(window_count(1_000, 2_000, None), 1);
        assert_eq!(window_count(1_000, 2_000, Some(1 << 30)), 1);
        assert!(window_count(8_000_000, 16_000_000, Some(1 << 30)) >= 4);
        let dir = tempfile::tempdir().unwrap();
        // One window: everything in priority order.
        let mut q = WindowedQueue::create(dir.path(), 1, 100).unwrap();
        q.push(&mut vec![rec(3.0, 90), rec(1.0, 10), rec(2.0, 50)]).unwrap();
        let b = q.next_block(10).unwrap().unwrap();
        assert_eq!(b.iter().map(|r| r.priority).collect::<Vec<_>>(), [1.0, 2.0, 3.0]);
        // Two windows of 50 vertices: the first level is the lowest
        // priority; window 0 gives what is within it, then window 1.
        let mut q = WindowedQueue::create(dir.path(), 2, 100).unwrap();
        q.push(&mut vec![rec(1.0, 10), rec(1.0, 60), rec(1.2, 20), rec(4.0, 70)]).unwrap();
        let b = q.next_block(10).unwrap().unwrap();
        assert_eq!(b.iter().map(|r| r.target).collect::<Vec<_>>(), [10]);
        assert!(q.next_block(10).unwrap().unwrap().is_empty(), "window 0 done at level 1");
        assert_eq!(q.next_block(10).unwrap().unwrap().iter().map(|r| r.target).collect::<Vec<_>>(), [60]);
        assert!(q.next_block(10).unwrap().unwrap().is_empty());
        // Next level 1.5: window 0 has 1.2; window 1's 4.0 waits.
        assert_eq!(q.next_block(10).unwrap().unwrap().iter().map(|r| r.target).collect::<Vec<_>>(), [20]);
        assert!(q.next_block(10).unwrap().unwrap().is_empty());
        assert!(q.next_block(10).unwrap().unwrap().is_empty());
        // Then the level jumps to the lowest left (window 0 has nothing).
        assert!(q.next_block(10).unwrap().unwrap().is_empty());
        assert_eq!(q.next_block(10).unwrap().unwrap().iter().map(|r| r.target).collect::<Vec<_>>(), [70]);
        assert!(q.next_block(10).unwrap().unwrap().is_empty());
        assert!(q.next_block(10).unwrap().is_none());
    }
}
