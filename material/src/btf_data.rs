//! A BTF in memory: one linear RGB value per (texel, light and view pair),
//! all images of one size, with the directions as unit vectors (z = the
//! sample's normal, φ from +x toward +y, the texel rows). Sampling is
//! bilinear and wraps (BTF samples tile). Values are f32; the caller checks
//! the size against its memory budget before loading
//! ([`BtfData::bytes_for`]).
//!
//! Layout: texel-major. Texel p's values for all images lie together
//! (image i of texel p at `(p · images + i) · 3`), so gathering one texel's
//! samples over every image (the decomposition's inner loop) reads a few
//! runs of memory in order instead of one cache line per image. Images
//! arrive in batches ([`BtfData::from_images`]) and are scattered in.
//!
//! Out of core: a BTF larger than the memory budget keeps its values in
//! a memory-mapped scratch file ([`BtfData::from_images_mapped`]); its
//! pages leave the resident set whenever the process passes
//! `scratch::RELEASE_AT` of the budget ([`BtfData::trim`], called as the
//! decomposition finishes each texel or batch). The decomposition walks
//! texels in raster order, so what it touches between trims is the texel
//! rows in flight and their parallax neighbourhood.
//!
//! Images are held view-major (sorted by view, then light; `source` maps
//! back to the order they were given), so the images that share a
//! parallax shift, and so the texels they blend, are adjacent in memory.
//!
//! Directions: each image's light and view are also numbered among the
//! BTF's distinct directions (`direction_index`; the Bonn sampling has 81
//! for 6 561 images), so per-direction work (visibility over the height
//! field) is done once per direction, not once per image.

use std::collections::HashMap;
use std::ops::{Deref, DerefMut};
use std::path::Path;

use jnd_storage::error::StoreError;
use jnd_storage::scratch::{over_budget, ScratchVec};
use rayon::prelude::*;

/// Where a BTF's values live: in memory, or in a mapped scratch file whose
/// pages are released past a budget (bytes).
enum Values {
    Memory(Vec<f32>),
    Mapped { values: ScratchVec<f32>, budget: u64 },
}

impl Deref for Values {
    type Target = [f32];
    fn deref(&self) -> &[f32] {
        match self {
            Values::Memory(v) => v,
            Values::Mapped { values, .. } => values,
        }
    }
}

impl DerefMut for Values {
    fn deref_mut(&mut self) -> &mut [f32] {
        match self {
            Values::Memory(v) => v,
            Values::Mapped { values, .. } => values,
        }
    }
}

impl std::fmt::Debug for Values {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Values::Memory(v) => write!(f, "{} values in memory", v.len()),
            Values::Mapped { values, budget } => write!(f, "{} values mapped, budget {budget} bytes", values.len()),
        }
    }
}

#[derive(Debug)]
pub struct BtfData {
    pub width: usize,
    pub height: usize,
    /// (toward the light, toward the viewer) per image.
    pub dirs: Vec<([f64; 3], [f64; 3])>,
    /// For each image, its reciprocal (light and view swapped), if any.
    pub reciprocal: Vec<Option<usize>>,
    /// The distinct directions among all lights and views.
    pub directions: Vec<[f64; 3]>,
    /// Per image, the indices into `directions` of its light and its view.
    pub direction_index: Vec<[u32; 2]>,
    /// Per image, its index in the order the images were given (they are
    /// held view-major).
    pub source: Vec<usize>,
    /// Texel-major RGB: image i of texel p at (p · images + i) · 3.
    values: Values,
}

/// Images decoded (and scattered in) together: enough for both cores and
/// for runs of 64 values per texel, little memory beside the BTF.
const BATCH: usize = 64;

impl BtfData {
    /// Memory the images of a `width`×`height` BTF of `n` images take.
    pub fn bytes_for(width: usize, height: usize, n: usize) -> u64 {
        (width * height * 3 * 4) as u64 * n as u64
    }

    /// The BTF of the images `decode(i)` (width × height × RGB each, rows
    /// from the top) under `dirs`, in memory, decoded in parallel batches;
    /// the first error stops it. An image of the wrong length is the
    /// caller's bug.
    pub fn from_images<E: Send>(width: usize, height: usize, dirs: Vec<([f64; 3], [f64; 3])>, decode: impl Fn(usize) -> Result<Vec<f32>, E> + Sync) -> Result<BtfData, E> {
        let values = Values::Memory(vec![0f32; width * height * dirs.len() * 3]);
        Self::scatter(width, height, dirs, values, BATCH, decode)
    }

    /// As [`BtfData::from_images`], the values in a memory-mapped file in
    /// `scratch` (removed when the BTF is dropped), with the resident set
    /// kept near `budget` bytes while loading and decomposing.
    pub fn from_images_mapped<E: Send + From<StoreError>>(width: usize, height: usize, dirs: Vec<([f64; 3], [f64; 3])>, scratch: &Path, budget: u64, decode: impl Fn(usize) -> Result<Vec<f32>, E> + Sync) -> Result<BtfData, E> {
        // One name per BTF: the pipeline may load several into one
        // staging folder at once.
        static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let name = format!(".jnd-btf-{}-{}.f32", std::process::id(), NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed));
        let values = ScratchVec::filled(scratch, &name, width * height * dirs.len() * 3, 0f32)?;
        // The batch's decoded images take at most an eighth of the budget.
        let image_bytes = Self::bytes_for(width, height, 1).max(1);
        let batch = ((budget / 8 / image_bytes) as usize).clamp(2, 1024);
        Self::scatter(width, height, dirs, Values::Mapped { values, budget }, batch, decode)
    }

    fn scatter<E: Send>(width: usize, height: usize, input: Vec<([f64; 3], [f64; 3])>, mut values: Values, batch: usize, decode: impl Fn(usize) -> Result<Vec<f32>, E> + Sync) -> Result<BtfData, E> {
        let n = input.len();
        let texels = width * height;
        // View-major: the images of one view (one parallax shift, so the
        // same texels to blend) lie next to each other within a texel.
        let (directions, index) = distinct_directions(&input);
        let mut source: Vec<usize> = (0..n).collect();
        source.sort_by_key(|&i| (index[i][1], index[i][0], i));
        let dirs: Vec<([f64; 3], [f64; 3])> = source.iter().map(|&i| input[i]).collect();
        let direction_index: Vec<[u32; 2]> = source.iter().map(|&i| index[i]).collect();
        for first in (0..n).step_by(batch) {
            let decoded: Vec<Vec<f32>> = (first..(first + batch).min(n)).into_par_iter().map(|i| decode(source[i])).collect::<Result<_, E>>()?;
            for img in &decoded {
                assert_eq!(img.len(), texels * 3, "an image of the wrong size");
            }
            values.par_chunks_mut(n * 3).enumerate().for_each(|(p, texel)| {
                for (b, img) in decoded.iter().enumerate() {
                    texel[3 * (first + b)..3 * (first + b) + 3].copy_from_slice(&img[3 * p..3 * p + 3]);
                }
            });
            trim_values(&values);
        }
        let reciprocal = Self::find_reciprocals(&dirs);
        Ok(BtfData { width, height, dirs, reciprocal, directions, direction_index, source, values })
    }

    /// Whether the values live in a mapped file (the BTF exceeded the
    /// memory budget).
    pub fn is_mapped(&self) -> bool {
        matches!(self.values, Values::Mapped { .. })
    }

    /// Out of core: release the mapped values' pages if the process has
    /// passed `RELEASE_AT` of the budget (a no-op in memory).
    pub fn trim(&self) {
        trim_values(&self.values);
    }

    /// Images `which` whole (as [`BtfData::image`]), gathered in one pass
    /// over the texels.
    pub fn images_of(&self, which: &[usize]) -> Vec<Vec<f32>> {
        let mut out: Vec<Vec<f32>> = which.iter().map(|_| Vec::with_capacity(self.width * self.height * 3)).collect();
        for p in 0..self.width * self.height {
            for (o, &i) in out.iter_mut().zip(which) {
                o.extend_from_slice(&self.at(i, p));
            }
            if p % 256 == 255 {
                self.trim();
            }
        }
        out
    }

    /// Number of images ((light, view) pairs).
    pub fn images(&self) -> usize {
        self.dirs.len()
    }

    /// Image `i` at texel `p` (row-major texel index).
    pub fn at(&self, i: usize, p: usize) -> [f32; 3] {
        let o = (p * self.dirs.len() + i) * 3;
        [self.values[o], self.values[o + 1], self.values[o + 2]]
    }

    /// Image `i` whole: width × height × RGB, rows from the top.
    pub fn image(&self, i: usize) -> Vec<f32> {
        (0..self.width * self.height).flat_map(|p| self.at(i, p)).collect()
    }

    /// The largest angle (degrees) between the normal (+z) and the half
    /// vector of an image's light and view directions: how far out the
    /// capture measures an NDF.
    pub fn half_vector_extent_deg(&self) -> f64 {
        let widest = self
            .dirs
            .iter()
            .filter_map(|(l, v)| {
                let h = [l[0] + v[0], l[1] + v[1], l[2] + v[2]];
                let len = (h[0] * h[0] + h[1] * h[1] + h[2] * h[2]).sqrt();
                (len > 1e-9).then(|| (h[2] / len).clamp(-1.0, 1.0).acos())
            })
            .fold(0.0, f64::max);
        widest.to_degrees().clamp(1.0, 90.0)
    }

    /// Per image, the mean over its texels of (R + G + B) / 3 (sums in
    /// fixed chunks of texels, added in order: the same on any thread count).
    pub fn mean_luminances(&self) -> Vec<f64> {
        let n = self.dirs.len();
        let texels = self.width * self.height;
        let parts: Vec<Vec<f64>> = self
            .values
            .par_chunks(n * 3 * 256)
            .map(|chunk| {
                let mut sums = vec![0.0; n];
                for texel in chunk.chunks_exact(n * 3) {
                    for (s, c) in sums.iter_mut().zip(texel.chunks_exact(3)) {
                        *s += (c[0] as f64 + c[1] as f64 + c[2] as f64) / 3.0;
                    }
                }
                self.trim();
                sums
            })
            .collect();
        let mut means = vec![0.0; n];
        for part in &parts {
            for (m, s) in means.iter_mut().zip(part) {
                *m += s;
            }
        }
        means.iter().map(|s| s / texels.max(1) as f64).collect()
    }

    /// Image `i` at (x, y) in texel units (pixel centres at +½), bilinear,
    /// wrapping.
    pub fn sample(&self, i: usize, x: f64, y: f64) -> [f32; 3] {
        self.blend(i, crate::wrap_bilinear::corners(self.width, self.height, x, y))
    }

    /// Image `i` blended over the texels and fractions of
    /// [`crate::wrap_bilinear::corners`] (computed once for many images).
    pub fn blend(&self, i: usize, (k, ax, ay): ([usize; 4], f64, f64)) -> [f32; 3] {
        let (ax, ay) = (ax as f32, ay as f32);
        let (p, q, s, t) = (self.at(i, k[0]), self.at(i, k[1]), self.at(i, k[2]), self.at(i, k[3]));
        [0, 1, 2].map(|k| (1.0 - ay) * ((1.0 - ax) * p[k] + ax * q[k]) + ay * ((1.0 - ax) * s[k] + ax * t[k]))
    }

    /// Pair up reciprocal images (directions within 0.01°).
    pub fn find_reciprocals(dirs: &[([f64; 3], [f64; 3])]) -> Vec<Option<usize>> {
        let close = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2] > (0.01f64).to_radians().cos();
        (0..dirs.len()).map(|i| (0..dirs.len()).find(|&j| j != i && close(dirs[i].0, dirs[j].1) && close(dirs[i].1, dirs[j].0))).collect()
    }
}

fn trim_values(v: &Values) {
    if let Values::Mapped { values, budget } = v {
        if over_budget(Some(*budget)) {
            values.release();
        }
    }
}

/// The distinct directions of `dirs` (bit-identical vectors are one) and
/// each image's (light, view) indices among them.
fn distinct_directions(dirs: &[([f64; 3], [f64; 3])]) -> (Vec<[f64; 3]>, Vec<[u32; 2]>) {
    let mut seen: HashMap<[u64; 3], u32> = HashMap::new();
    let mut directions = Vec::new();
    let mut id = |v: [f64; 3]| {
        *seen.entry(v.map(f64::to_bits)).or_insert_with(|| {
            directions.push(v);
            (directions.len() - 1) as u32
        })
    };
    let index = dirs.iter().map(|&(l, v)| [id(l), id(v)]).collect();
    (directions, index)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn images_come_back_as_they_went_in_and_directions_are_numbered_once() {
        let (w, h) = (5, 3);
        let a = [0.0, 0.0, 1.0];
        let b = [0.6, 0.0, 0.8];
        let dirs: Vec<_> = (0..150).map(|i| if i % 3 == 0 { (a, b) } else if i % 3 == 1 { (b, a) } else { (a, a) }).collect();
        let img = |i: usize| -> Vec<f32> { (0..w * h * 3).map(|j| (i * 1000 + j) as f32).collect() };
        let btf = BtfData::from_images(w, h, dirs, |i| Ok::<_, ()>(img(i))).unwrap();
        for i in [0, 63, 64, 65, 149] {
            assert_eq!(btf.image(i), img(btf.source[i]));
        }
        let i = btf.source.iter().position(|&s| s == 70).unwrap();
        assert_eq!(btf.at(i, 7), [70_021.0, 70_022.0, 70_023.0]);
        // View-major: the 100 images viewed along a come first (lit from a,
        // then from b), then the 50 viewed along b, each in the order given.
        assert_eq!(&btf.source[..3], &[2, 5, 8]);
        assert_eq!(&btf.source[50..52], &[1, 4]);
        assert_eq!(btf.source[100], 0);
        assert!(btf.dirs.iter().zip(&btf.source).all(|(d, &s)| *d == if s % 3 == 0 { (a, b) } else if s % 3 == 1 { (b, a) } else { (a, a) }));
        assert_eq!(btf.directions.len(), 2);
        let r = btf.reciprocal[i].unwrap();
        assert_eq!((btf.dirs[r].0, btf.dirs[r].1), (btf.dirs[i].1, btf.dirs[i].0));
    }

    #[test]
    fn a_mapped_btf_holds_what_a_btf_in_memory_holds() {
        let dir = tempfile::tempdir().unwrap();
        let (w, h) = (4, 3);
        let dirs: Vec<_> = (0..40).map(|i| ([0.0, 0.0, 1.0], [0.1 * (i % 5) as f64, 0.0, 1.0])).collect();
        let img = |i: usize| -> Vec<f32> { (0..w * h * 3).map(|j| (i * 7 + j) as f32 * 0.5).collect() };
        // A budget of one image: batches of 2, released after each. Two at
        // once in one folder keep their own files.
        let mapped = BtfData::from_images_mapped(w, h, dirs.clone(), dir.path(), BtfData::bytes_for(w, h, 1), |i| Ok::<_, StoreError>(img(i))).unwrap();
        let other = BtfData::from_images_mapped(w, h, dirs.clone(), dir.path(), BtfData::bytes_for(w, h, 1), |i| Ok::<_, StoreError>(img(i).iter().map(|v| v + 1.0).collect())).unwrap();
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
        assert_eq!(other.image(0), img(other.source[0]).iter().map(|v| v + 1.0).collect::<Vec<f32>>());
        drop(other);
        let memory = BtfData::from_images(w, h, dirs, |i| Ok::<_, ()>(img(i))).unwrap();
        assert!(mapped.is_mapped() && !memory.is_mapped());
        for i in 0..40 {
            assert_eq!(mapped.image(i), memory.image(i));
        }
        assert_eq!(mapped.images_of(&[3, 17]), vec![img(mapped.source[3]), img(mapped.source[17])]);
        assert_eq!(mapped.mean_luminances(), memory.mean_luminances());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        drop(mapped);
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0, "the scratch file goes with the BTF");
    }

    #[test]
    fn a_failing_image_stops_the_load() {
        let dirs = vec![([0.0, 0.0, 1.0], [0.0, 0.0, 1.0]); 100];
        let r = BtfData::from_images(2, 2, dirs, |i| if i == 70 { Err(i) } else { Ok(vec![0.0; 12]) });
        assert_eq!(r.err(), Some(70));
    }
}
