//! The reflectance-field matrix (thesis ch. 4 §2; rows `3·pixel + channel`,
//! one column per image, every value transformed) read as bands of rows,
//! for the passes that stream over it ([`crate::sketched_pca`]).
//!
//! Two sources:
//! - [`ImageBands`]: straight from the images, every image's pixel rows
//!   `y0..y1` decoded at once (OpenEXR chunks overlapping the band only,
//!   `jnd_storage::exr_rows`), so the whole matrix (3 GB for 253 × 1 MP)
//!   is never stored anywhere; one band of every image is in memory.
//! - [`FieldMatrix`]: a matrix already decoded into its scratch file (any
//!   other input format, tests), whose bands are views.
//!
//! A band always covers whole [`RowBands::granule`]s of rows (for images,
//! whole chunks of every file, so no chunk is decoded twice per pass).

use std::path::PathBuf;

use faer::MatRef;
use rayon::prelude::*;

use jnd_storage::exr_rows::{read_rows_mapped, row_layout};
use jnd_storage::hdr_image::{ImageFormat, ImageInfo};

use crate::field_matrix::{FieldError, FieldMatrix};
use crate::Transform;

/// Bands of rows of a reflectance-field matrix.
pub trait RowBands: Sync {
    fn rows(&self) -> usize;
    fn cols(&self) -> usize;
    /// Bands start and end at multiples of this many rows (or at the end).
    fn granule(&self) -> usize;
    /// Call `f` with rows `r0..r1` (granule-aligned) of every column as a
    /// column-major `(r1 − r0) × cols` view; `buffer` may be used to hold
    /// it. Returns `f`'s result and the number of negative samples clamped.
    fn with_rows<R>(&self, r0: usize, r1: usize, buffer: &mut Vec<f32>, f: impl FnOnce(MatRef<'_, f32>) -> R) -> Result<(R, u64), FieldError>;
    /// Called after each band: give back resident memory when the process
    /// is over `budget` (a stored matrix drops its mapped pages).
    fn relieve(&self, _budget: Option<u64>) {}
}

impl RowBands for FieldMatrix {
    fn rows(&self) -> usize {
        self.rows
    }
    fn cols(&self) -> usize {
        self.cols
    }
    fn granule(&self) -> usize {
        crate::gram_pca::BLOCK_ROWS
    }
    fn with_rows<R>(&self, r0: usize, r1: usize, _: &mut Vec<f32>, f: impl FnOnce(MatRef<'_, f32>) -> R) -> Result<(R, u64), FieldError> {
        Ok((f(self.block(r0, r1)), 0))
    }
    fn relieve(&self, budget: Option<u64>) {
        if jnd_storage::scratch::over_budget(budget) {
            self.release();
        }
    }
}

/// The matrix of a set of OpenEXR images, decoded band by band.
pub struct ImageBands {
    images: Vec<(PathBuf, ImageInfo)>,
    transform: Transform,
    width: usize,
    height: usize,
    /// Pixel rows per granule: a multiple of every file's chunk height.
    granule_lines: usize,
}

/// Chunk heights whose least common multiple exceeds this are read whole.
const MAX_GRANULE_LINES: usize = 256;

impl ImageBands {
    /// The band reader for `images` (all of one size, as probed), or `None`
    /// when some image cannot be read by rows (not OpenEXR, or an unusual
    /// layout); the caller then decodes whole images into a [`FieldMatrix`].
    pub fn new(images: &[(PathBuf, ImageInfo)], transform: Transform) -> Result<Option<ImageBands>, FieldError> {
        let Some((_, first)) = images.first() else {
            return Ok(None);
        };
        let mut granule_lines = 1usize;
        for (path, info) in images {
            if info.format != ImageFormat::Exr {
                return Ok(None);
            }
            let Some(lines) = row_layout(path)? else {
                return Ok(None);
            };
            granule_lines = lcm(granule_lines, lines.max(1));
            if granule_lines > MAX_GRANULE_LINES {
                return Ok(None);
            }
        }
        Ok(Some(ImageBands { images: images.to_vec(), transform, width: first.width as usize, height: first.height as usize, granule_lines }))
    }
}

fn lcm(a: usize, b: usize) -> usize {
    a / crate::sketched_pca::gcd(a, b) * b
}

impl RowBands for ImageBands {
    fn rows(&self) -> usize {
        self.width * self.height * 3
    }
    fn cols(&self) -> usize {
        self.images.len()
    }
    fn granule(&self) -> usize {
        self.granule_lines * self.width * 3
    }
    fn with_rows<R>(&self, r0: usize, r1: usize, buffer: &mut Vec<f32>, f: impl FnOnce(MatRef<'_, f32>) -> R) -> Result<(R, u64), FieldError> {
        let line = self.width * 3;
        assert!(r0 % line == 0 && (r1 % line == 0 || r1 == self.rows()) && r0 <= r1, "bands cover whole pixel rows");
        let (y0, y1) = (r0 / line, r1.div_ceil(line));
        let n = r1 - r0;
        buffer.resize(n * self.images.len(), 0.0);
        let t = self.transform;
        let clamped: Result<Vec<u64>, jnd_storage::ImportError> = self
            .images
            .par_iter()
            .zip(buffer.par_chunks_mut(n.max(1)))
            .map(|((path, info), column)| {
                crate::simd_state::clear_upper();
                Ok(read_rows_mapped(path, info, y0, y1, column, move |v| t.forward(v))?.clamped_negative)
            })
            .collect();
        let clamped = clamped?.iter().sum();
        Ok((f(MatRef::from_column_major_slice(&buffer[..n * self.images.len()], n, self.images.len())), clamped))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use jnd_storage::hdr_image::{probe_image, write_exr, ExrPrecision};

    /// Every band of the image reader equals the same rows of the matrix
    /// decoded whole.
    #[test]
    fn image_bands_equal_the_decoded_matrix() {
        let dir = tempfile::tempdir().unwrap();
        let (w, h) = (19, 40);
        let mut images = Vec::new();
        for j in 0..5 {
            let px: Vec<f32> = (0..w * h * 3).map(|i| ((i * (j + 3)) % 97) as f32 * 0.21).collect();
            let path = dir.path().join(format!("l{j}.exr"));
            write_exr(&path, w as u32, h as u32, &px, ExrPrecision::Half).unwrap();
            let info = probe_image(&path).unwrap();
            images.push((path, info));
        }
        let t = Transform::Log { delta: 1e-4 };
        let bands = ImageBands::new(&images, t).unwrap().expect("EXR files read by rows");
        let (m, _) = FieldMatrix::from_images(dir.path(), &images, t, None, &|_, _| {}).unwrap();
        assert_eq!((bands.rows(), bands.cols()), (m.rows, m.cols));
        let g = bands.granule();
        let mut buffer = Vec::new();
        let mut r0 = 0;
        while r0 < m.rows {
            let r1 = (r0 + g).min(m.rows);
            let (same, _) = bands.with_rows(r0, r1, &mut buffer, |b| (0..m.cols).all(|j| (0..r1 - r0).all(|r| b[(r, j)] == m.column(j)[r0 + r]))).unwrap();
            assert!(same, "rows {r0}..{r1}");
            r0 = r1;
        }
    }
}
