//! The reflectance-field matrix of thesis ch. 4 §2: one column per image
//! (direction), one row per pixel and channel (`row = 3·pixel + channel`,
//! pixels row-major from the top left), every value already transformed
//! (`ln(δ + m)` or identity).
//!
//! Stored column-major in a memory-mapped scratch file (`jnd-storage`'s
//! `ScratchVec`), so a field larger than memory (253 × 1 MP × 3 × 4 bytes
//! = 3 GB) is built and read in bounded memory: images are decoded straight
//! into their column, a batch of images in parallel, and the resident pages
//! are released whenever the process passes its memory budget. A block of
//! rows across all columns is a strided view, no copy.

use std::path::{Path, PathBuf};

use faer::MatRef;
use rayon::prelude::*;

use jnd_storage::hdr_image::{read_rgb_mapped, ImageInfo};
use jnd_storage::scratch::{over_budget, ScratchVec};
use jnd_storage::{ImportError, StoreError};

use crate::Transform;

pub struct FieldMatrix {
    pub rows: usize,
    pub cols: usize,
    data: ScratchVec<f32>,
}

/// What decoding the images repaired, summed over all of them.
#[derive(Debug, Clone, Copy, Default)]
pub struct DecodeReport {
    pub clamped_negative: u64,
    pub seconds: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum FieldError {
    #[error(transparent)]
    Image(#[from] ImportError),
    #[error(transparent)]
    Store(#[from] StoreError),
}

impl FieldMatrix {
    /// A zeroed `rows × cols` matrix in a scratch file under `dir`.
    pub fn zeroed(dir: &Path, rows: usize, cols: usize) -> Result<FieldMatrix, StoreError> {
        let len = rows.checked_mul(cols).ok_or_else(|| StoreError::invalid(dir, "reflectance field size overflows"))?;
        Ok(FieldMatrix { rows, cols, data: ScratchVec::filled(dir, "field.f32", len, 0.0)? })
    }

    /// Build from a matrix given column by column (tests, generated sets).
    pub fn from_columns(dir: &Path, columns: &[Vec<f32>], t: Transform) -> Result<FieldMatrix, StoreError> {
        let rows = columns.first().map_or(0, |c| c.len());
        let mut m = FieldMatrix::zeroed(dir, rows, columns.len())?;
        for (j, c) in columns.iter().enumerate() {
            assert_eq!(c.len(), rows, "columns of equal length");
            for (d, &v) in m.column_mut(j).iter_mut().zip(c) {
                *d = t.forward(v);
            }
        }
        Ok(m)
    }

    /// Decode every image into its column and transform it in place. All
    /// images must have the size `info` gives (the caller probed them).
    pub fn from_images(
        dir: &Path,
        images: &[(PathBuf, ImageInfo)],
        t: Transform,
        budget: Option<u64>,
        progress: &(dyn Fn(usize, usize) + Sync),
    ) -> Result<(FieldMatrix, DecodeReport), FieldError> {
        let start = std::time::Instant::now();
        let rows = images.first().map_or(0, |(_, i)| i.samples());
        let mut m = FieldMatrix::zeroed(dir, rows, images.len())?;
        let batch = rayon::current_num_threads().max(1) * 2;
        let mut report = DecodeReport::default();
        let mut done = 0;
        for (b, group) in images.chunks(batch).enumerate() {
            let cols: Vec<&mut [f32]> = m.data[b * batch * rows..].chunks_mut(rows.max(1)).take(group.len()).collect();
            let clamped: Result<Vec<u64>, ImportError> = group
                .par_iter()
                .zip(cols)
                .map(|((path, info), col)| {
                    crate::simd_state::clear_upper();
                    let r = read_rgb_mapped(path, info, col, move |v| t.forward(v))?;
                    Ok(r.clamped_negative)
                })
                .collect();
            report.clamped_negative += clamped?.iter().sum::<u64>();
            done += group.len();
            progress(done, images.len());
            if over_budget(budget) {
                m.release();
            }
        }
        report.seconds = start.elapsed().as_secs_f64();
        Ok((m, report))
    }

    pub fn column(&self, j: usize) -> &[f32] {
        &self.data[j * self.rows..(j + 1) * self.rows]
    }

    pub fn column_mut(&mut self, j: usize) -> &mut [f32] {
        let r = self.rows;
        &mut self.data[j * r..(j + 1) * r]
    }

    /// Rows `r0..r1` of every column, as a strided `(r1 − r0) × cols` view.
    pub fn block(&self, r0: usize, r1: usize) -> MatRef<'_, f32> {
        assert!(r0 <= r1 && r1 <= self.rows);
        if self.cols == 0 || r0 == r1 {
            return MatRef::from_column_major_slice(&[], r1 - r0, if r0 == r1 { self.cols } else { 0 });
        }
        let end = (self.cols - 1) * self.rows + r1;
        MatRef::from_column_major_slice_with_stride(&self.data[r0..end], r1 - r0, self.cols, self.rows)
    }

    /// Drop the matrix's pages from the resident set (values stay).
    pub fn release(&self) {
        self.data.release();
    }
}
