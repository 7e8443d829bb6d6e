//! Scratch arrays: growable arrays of plain values in memory-mapped
//! temporary files, for working state larger than memory (thesis ch. 10
//! §3.1: "file accessing is done using memory map files").
//!
//! Each [`ScratchVec`] owns one file in a scratch folder (removed when the
//! array is dropped) and maps it shared. Its pages belong to the page cache,
//! not to the process: [`ScratchVec::release`] drops them from the resident
//! set (`madvise(MADV_DONTNEED)`; the contents stay in the file and come
//! back on the next access, from the page cache or from disk), so a caller
//! that releases its arrays when [`resident_bytes`] passes its budget keeps
//! its resident set within that budget whatever the array sizes.
//!
//! Invariants: the file is at least `capacity × size_of::<T>()` bytes, with
//! its blocks allocated (a full disk fails `reserve`, never a later write to
//! the mapping), and the first `len` values are initialized (files start
//! zeroed; `T: Pod`).

use std::fs::{File, OpenOptions};
use std::marker::PhantomData;
use std::ops::{Deref, DerefMut};
use std::path::{Path, PathBuf};

use memmap2::MmapMut;

use crate::error::StoreError;

/// Give `len` bytes from `offset` of `file` their disk blocks now, so a full
/// disk is an error here (ENOSPC) and not a SIGBUS when a mapped page is
/// first written (`set_len` alone makes a sparse file).
fn allocate(file: &File, offset: u64, len: u64) -> std::io::Result<()> {
    use std::os::fd::AsRawFd;
    if len == 0 {
        return Ok(());
    }
    // SAFETY: a plain system call on an open file descriptor.
    let err = unsafe { libc::posix_fallocate(file.as_raw_fd(), offset as libc::off_t, len as libc::off_t) };
    match err {
        0 => Ok(()),
        // File systems without allocation (some network ones) keep the old behaviour.
        libc::EOPNOTSUPP | libc::EINVAL => Ok(()),
        e => Err(std::io::Error::from_raw_os_error(e)),
    }
}

pub struct ScratchVec<T: bytemuck::Pod> {
    path: PathBuf,
    file: File,
    map: Option<MmapMut>,
    /// Start of the mapping (dangling while there is none), cached so an
    /// index costs what a `Vec`'s does.
    ptr: *mut T,
    len: usize,
    capacity: usize,
    _t: PhantomData<T>,
}

// SAFETY: a ScratchVec owns its mapping exclusively, like a Vec its buffer;
// shared access only reads, mutation needs `&mut`.
unsafe impl<T: bytemuck::Pod + Send> Send for ScratchVec<T> {}
unsafe impl<T: bytemuck::Pod + Sync> Sync for ScratchVec<T> {}

impl<T: bytemuck::Pod> ScratchVec<T> {
    /// An empty array in `dir/name` (replaced if present).
    pub fn new(dir: &Path, name: &str) -> Result<Self, StoreError> {
        let path = dir.join(name);
        let file = OpenOptions::new().read(true).write(true).create(true).truncate(true).open(&path).map_err(|e| StoreError::io(&path, e))?;
        Ok(ScratchVec { path, file, map: None, ptr: std::ptr::NonNull::dangling().as_ptr(), len: 0, capacity: 0, _t: PhantomData })
    }

    /// `len` copies of `value`.
    pub fn filled(dir: &Path, name: &str, len: usize, value: T) -> Result<Self, StoreError> {
        let mut v = Self::new(dir, name)?;
        v.reserve(len)?;
        v.len = len;
        if bytemuck::bytes_of(&value).iter().any(|&b| b != 0) {
            v.fill(value);
        }
        Ok(v)
    }

    /// A copy of `values`.
    pub fn from_slice(dir: &Path, name: &str, values: &[T]) -> Result<Self, StoreError> {
        let mut v = Self::new(dir, name)?;
        v.reserve(values.len())?;
        v.len = values.len();
        v.copy_from_slice(values);
        Ok(v)
    }

    /// Make room for `additional` more values.
    pub fn reserve(&mut self, additional: usize) -> Result<(), StoreError> {
        let need = self.len.checked_add(additional).ok_or_else(|| StoreError::invalid(&self.path, "scratch array size overflows"))?;
        if need <= self.capacity {
            return Ok(());
        }
        let cap = need.max(self.capacity * 2).max(4096 / std::mem::size_of::<T>().max(1));
        let bytes = cap.checked_mul(std::mem::size_of::<T>()).ok_or_else(|| StoreError::invalid(&self.path, "scratch array size overflows"))?;
        self.map = None;
        self.ptr = std::ptr::NonNull::dangling().as_ptr();
        let old = (self.capacity * std::mem::size_of::<T>()) as u64;
        self.file.set_len(bytes as u64).map_err(|e| StoreError::io(&self.path, e))?;
        allocate(&self.file, old, bytes as u64 - old).map_err(|e| StoreError::io(&self.path, e))?;
        // SAFETY: the file is private to this array (created and truncated
        // here, removed on drop); nothing else resizes it while mapped.
        let mut map = unsafe { MmapMut::map_mut(&self.file) }.map_err(|e| StoreError::io(&self.path, e))?;
        // Page-aligned, so aligned for any Pod value.
        self.ptr = map.as_mut_ptr() as *mut T;
        self.map = Some(map);
        self.capacity = cap;
        Ok(())
    }

    pub fn push(&mut self, value: T) -> Result<(), StoreError> {
        if self.len == self.capacity {
            self.reserve(1)?;
        }
        self.len += 1;
        let i = self.len - 1;
        self[i] = value;
        Ok(())
    }

    pub fn extend_from_slice(&mut self, values: &[T]) -> Result<(), StoreError> {
        self.reserve(values.len())?;
        let at = self.len;
        self.len += values.len();
        self[at..].copy_from_slice(values);
        Ok(())
    }

    /// Keep the first `len` values. The file keeps its capacity; the
    /// whole pages past the values leave the resident set.
    pub fn truncate(&mut self, len: usize) {
        self.len = self.len.min(len);
        self.release_range(self.len..self.capacity);
    }

    /// `n` more values holding what the file holds there (zeros, or values
    /// from before a `truncate`), for a caller that overwrites them; no
    /// page is touched.
    pub fn grow_unset(&mut self, n: usize) -> Result<(), StoreError> {
        self.reserve(n)?;
        // Every bit pattern is a valid `T` (Pod) and the file covers them.
        self.len += n;
        Ok(())
    }

    /// Drop the whole pages of values `range` from the resident set (the
    /// values stay, as with `release`).
    pub fn release_range(&self, range: std::ops::Range<usize>) {
        let Some(m) = &self.map else { return };
        let page = 4096;
        let size = std::mem::size_of::<T>();
        let from = (range.start * size).div_ceil(page) * page;
        let to = (range.end.min(self.capacity) * size) / page * page;
        if from < to {
            // SAFETY: as in `release`.
            let _ = unsafe { m.unchecked_advise_range(memmap2::UncheckedAdvice::DontNeed, from, to - from) };
        }
    }

    /// Drop this array's pages from the resident set; the values stay.
    pub fn release(&self) {
        if let Some(m) = &self.map {
            // SAFETY: a shared file mapping: MADV_DONTNEED only unmaps the
            // pages; their contents remain in the file and page cache and
            // are read back on the next access.
            let _ = unsafe { m.unchecked_advise(memmap2::UncheckedAdvice::DontNeed) };
        }
    }
}

impl<T: bytemuck::Pod> Deref for ScratchVec<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        // SAFETY: `ptr` is the live mapping of at least `capacity ≥ len`
        // values (or dangling with `len == 0`), all initialized (Pod, zeroed
        // file), and lives as long as `self`.
        unsafe { std::slice::from_raw_parts(self.ptr, self.len) }
    }
}

impl<T: bytemuck::Pod> DerefMut for ScratchVec<T> {
    fn deref_mut(&mut self) -> &mut [T] {
        // SAFETY: as in `deref`, and `&mut self` makes the access exclusive.
        unsafe { std::slice::from_raw_parts_mut(self.ptr, self.len) }
    }
}

impl<T: bytemuck::Pod> Drop for ScratchVec<T> {
    fn drop(&mut self) {
        self.map = None;
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Fraction of a budget at which pages are released.
pub const RELEASE_AT: f64 = 0.75;

/// Whether the resident set has passed `RELEASE_AT` of `budget`.
pub fn over_budget(budget: Option<u64>) -> bool {
    budget.is_some_and(|b| resident_bytes() as f64 > b as f64 * RELEASE_AT)
}

/// Current resident set of this process in bytes (`/proc/self/statm`), or 0
/// where the kernel does not report it.
pub fn resident_bytes() -> u64 {
    let Ok(s) = std::fs::read_to_string("/proc/self/statm") else { return 0 };
    s.split_whitespace().nth(1).and_then(|p| p.parse::<u64>().ok()).map_or(0, |pages| pages * 4096)
}

/// Releases pages when the resident set has passed a budget: call
/// [`Residency::tick`] in a loop; every `CHECK_EVERY` ticks it reads the
/// resident set and runs the release function when over. "Over" starts at
/// `RELEASE_AT` of the budget, leaving room for what a step touches before
/// the next check.
pub struct Residency {
    budget: Option<u64>,
    ticks: std::sync::atomic::AtomicU32,
}

impl Residency {
    pub const CHECK_EVERY: u32 = 1 << 12;

    pub fn new(budget: Option<u64>) -> Residency {
        Residency { budget, ticks: std::sync::atomic::AtomicU32::new(0) }
    }

    pub fn over(&self) -> bool {
        over_budget(self.budget)
    }

    pub fn tick(&self, release: impl FnOnce()) {
        if self.budget.is_none() {
            return;
        }
        let t = self.ticks.fetch_add(1, std::sync::atomic::Ordering::Relaxed).wrapping_add(1);
        if t % Self::CHECK_EVERY == 0 && self.over() {
            release();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grows_keeps_values_and_survives_release() {
        let dir = tempfile::tempdir().unwrap();
        let mut v: ScratchVec<u64> = ScratchVec::filled(dir.path(), "a", 10, 7).unwrap();
        for i in 0..100_000u64 {
            v.push(i).unwrap();
        }
        assert_eq!(v.len(), 100_010);
        assert!(v[..10].iter().all(|&x| x == 7));
        v.release();
        assert_eq!(v[10 + 54_321], 54_321, "released pages read back from the file");
        v[3] = 99;
        v.release();
        assert_eq!(v[3], 99, "a write before release survives it");
        let path = dir.path().join("a");
        assert!(path.exists());
        drop(v);
        assert!(!path.exists(), "the scratch file goes with the array");
    }

    #[test]
    fn release_lowers_the_resident_set() {
        let dir = tempfile::tempdir().unwrap();
        let mut v: ScratchVec<u8> = ScratchVec::filled(dir.path(), "b", 64 << 20, 1).unwrap();
        v[12345] = 2;
        let before = resident_bytes();
        v.release();
        let after = resident_bytes();
        assert!(before >= after + (48 << 20), "{before} → {after}");
        assert_eq!(v[12345], 2);
    }

    #[test]
    fn truncate_and_release_range_drop_pages_and_keep_values() {
        let dir = tempfile::tempdir().unwrap();
        let mut v: ScratchVec<u8> = ScratchVec::filled(dir.path(), "c", 64 << 20, 1).unwrap();
        v[4095] = 3;
        let before = resident_bytes();
        v.truncate(4096);
        let after = resident_bytes();
        assert!(before >= after + (48 << 20), "{before} → {after}");
        assert_eq!((v.len(), v[4095]), (4096, 3), "the kept values stay");
        v.grow_unset(32 << 20).unwrap();
        assert_eq!(v.len(), 4096 + (32 << 20));
        v[4096..].fill(5);
        let before = resident_bytes();
        v.release_range(4096..4096 + (32 << 20));
        let after = resident_bytes();
        assert!(before >= after + (24 << 20), "whole pages of the range leave: {before} → {after}");
        assert!(v[4096..].iter().all(|&x| x == 5) && v[4095] == 3, "released values read back");
    }
}
