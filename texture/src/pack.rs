//! Building a light-field pack from a folder's images (thesis ch. 4 §1–§5).
//!
//! Stages, each timed in `pack.json`: probe every image (sizes must agree)
//! → one pass over the transformed matrix (`sketched_pca`: pilot, sketch
//! products, Rayleigh–Ritz, choosing k, eigenimages), read band by band
//! from OpenEXR images (`field_bands`) or, for other formats, from the
//! matrix decoded into a scratch file first (`field_matrix`) →
//! quantization and BC1 per term → 8-bit weights and the RBF cube map →
//! the error report, measured on the decoded pack exactly as `jnd relight`
//! reconstructs it → the folder, written atomically.
//!
//! Scratch files (the matrix, when one is stored) live in a hidden folder
//! beside the output and are removed when the build ends, whatever happens.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;

use jnd_storage::hdr_image::{probe_image, read_rgb_into, ImageInfo};
use jnd_storage::ktx2_file::{Ktx2Format, Ktx2Texture};
use jnd_storage::lightfield_input::LightImage;
use jnd_storage::lightfield_pack::{ErrorReport, Light, Pack, PackMeta, PACK_FORMAT, PACK_VERSION};
use jnd_storage::{ImportError, ImportErrorKind, Location, StoreError};

use crate::bc1;
use crate::field_bands::ImageBands;
use crate::field_matrix::{FieldError, FieldMatrix};
use crate::gram_pca::Pca;
use crate::quantize::{quantize_rgb_padded, rgb_ranges, Range};
use crate::rbf_cube::{resample, Rbf};
use crate::relight::reconstruction_errors;
use crate::sketched_pca::one_pass_pca;
use crate::tonemap;
use crate::transform::Transform;

/// How many terms to keep.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TermCount {
    Fixed(usize),
    /// The fewest terms whose PCA RMS in the transformed domain is at most
    /// this (for the log transform ≈ the relative radiance error).
    Rms(f64),
}

#[derive(Debug, Clone)]
pub struct BuildOptions {
    pub transform: Transform,
    pub terms: TermCount,
    pub cube_size: u32,
    pub memory_budget: Option<u64>,
    /// Lights the decoded error is measured on (evenly spread; all when fewer).
    pub error_lights: usize,
}

impl Default for BuildOptions {
    fn default() -> Self {
        BuildOptions {
            transform: Transform::Log { delta: crate::transform::DEFAULT_DELTA },
            terms: TermCount::Fixed(8),
            cube_size: 32,
            memory_budget: None,
            error_lights: 16,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum PackError {
    #[error(transparent)]
    Image(#[from] ImportError),
    #[error(transparent)]
    Store(#[from] StoreError),
}

impl From<FieldError> for PackError {
    fn from(e: FieldError) -> Self {
        match e {
            FieldError::Image(e) => PackError::Image(e),
            FieldError::Store(e) => PackError::Store(e),
        }
    }
}

/// Progress callback: stage name, done, total.
pub type Progress<'a> = &'a (dyn Fn(&str, usize, usize) + Sync);

/// Probe every image: all must have the size of the first.
pub fn probe_all(lights: &[LightImage]) -> Result<Vec<(PathBuf, ImageInfo)>, ImportError> {
    let mut out: Vec<(PathBuf, ImageInfo)> = Vec::with_capacity(lights.len());
    for l in lights {
        let info = probe_image(&l.path)?;
        if let Some((first, f)) = out.first() {
            if (f.width, f.height) != (info.width, info.height) {
                return Err(ImportError::new(
                    &l.path,
                    Location::File,
                    ImportErrorKind::Syntax(format!(
                        "image is {} × {} but {} is {} × {}; every image of a reflectance field must have one size",
                        info.width, info.height, first.display(), f.width, f.height
                    )),
                ));
            }
        }
        out.push((l.path.clone(), info));
    }
    Ok(out)
}

/// Evenly spread indices of `count` of `n` lights.
pub fn spread(n: usize, count: usize) -> Vec<usize> {
    if count >= n {
        return (0..n).collect();
    }
    if count <= 1 {
        return vec![0];
    }
    let mut v: Vec<usize> = (0..count).map(|i| (i * (n - 1) + (count - 1) / 2) / (count - 1)).collect();
    v.dedup();
    v
}

/// Build the pack for `lights` into the folder `out`.
pub fn build(lights: &[LightImage], out: &Path, opts: &BuildOptions, progress: Progress) -> Result<PackMeta, PackError> {
    let mut seconds = BTreeMap::new();
    let mut warnings = Vec::new();
    let t = Instant::now();
    let images = probe_all(lights)?;
    let first = images.first().map(|(_, i)| *i).ok_or_else(|| ImportError::new(out, Location::File, ImportErrorKind::Empty))?;
    let ldr = images.iter().filter(|(_, i)| !i.hdr).count();
    if ldr > 0 {
        warnings.push(format!("{ldr} of {} images are 8-bit (LDR): linearized from sRGB; their highlights are clipped at 1.0", images.len()));
    }
    if let TermCount::Fixed(k) = opts.terms {
        if k == 0 || k > images.len() {
            return Err(ImportError::new(
                &lights[0].path,
                Location::File,
                ImportErrorKind::Syntax(format!("{k} terms asked for {} images: the number of terms must be between 1 and the number of images", images.len())),
            )
            .into());
        }
    }
    seconds.insert("probe".to_string(), t.elapsed().as_secs_f64());

    let parent = jnd_storage::store::parent_dir(out);
    std::fs::create_dir_all(&parent).map_err(|e| StoreError::io(&parent, e))?;
    let scratch = tempfile::Builder::new().prefix(".jnd-lightfield-").tempdir_in(&parent).map_err(|e| StoreError::io(&parent, e))?;
    let (w, h) = (first.width as usize, first.height as usize);

    let choose = |p: &Pca| match opts.terms {
        TermCount::Fixed(k) => k,
        TermCount::Rms(e) => p.terms_for_rms(e),
    };
    let decode_progress = |d: usize, n: usize| progress("decode", d, n);
    let one = match ImageBands::new(&images, opts.transform)? {
        // OpenEXR: one pass over the images, band by band; no stored matrix.
        Some(bands) => one_pass_pca(&bands, choose, opts.memory_budget, &decode_progress)?,
        // Other formats decode whole: into the scratch matrix first.
        None => {
            let (m, decoded) = FieldMatrix::from_images(scratch.path(), &images, opts.transform, opts.memory_budget, &decode_progress)?;
            seconds.insert("decode".to_string(), decoded.seconds);
            let mut one = one_pass_pca(&m, choose, opts.memory_budget, &|_, _| {})?;
            one.clamped_negative += decoded.clamped_negative;
            one
        }
    };
    if one.clamped_negative > 0 {
        warnings.push(format!("{} negative samples clamped to 0", one.clamped_negative));
    }
    let r = &one.report;
    for (stage, s) in [
        ("pilot", r.pilot_seconds),
        ("decode", r.read_seconds),
        ("sketch_products", r.product_seconds),
        ("ritz", r.ritz_seconds),
        ("exact_fallback", r.fallback_seconds),
    ] {
        if s > 0.0 {
            *seconds.entry(stage.to_string()).or_insert(0.0) += s;
        }
    }
    let (pca, k, eig) = (one.pca, one.terms, one.eigenimages);
    let (pca_solver, sketch_columns) = if r.exact_fallback { ("gram", 0) } else { ("ritz", r.sketch_columns) };

    let t = Instant::now();
    let rows = w * h * 3;
    // Per term: ranges, BC1 blocks, PSNR, and the decoded texels (kept for
    // the error report, which reconstructs from exactly these).
    let encoded: Vec<([Range; 3], Vec<u8>, f64, Vec<u8>)> = (0..k)
        .into_par_iter()
        .map(|i| {
            let img = &eig[i * rows..(i + 1) * rows];
            let ranges = rgb_ranges(img);
            let (rgba, w4, h4) = quantize_rgb_padded(img, w, h, &ranges);
            let blocks = bc1::encode(&rgba, w4, h4);
            let decoded = bc1::decode(&blocks, w, h);
            let psnr = bc1::psnr(&bc1::rgb_of_rgba(&rgba, w4, w, h), &decoded);
            (ranges, blocks, psnr, decoded)
        })
        .collect();
    let mut term_ranges = Vec::with_capacity(k);
    let mut terms = Vec::with_capacity(k);
    let mut bc1_psnr = Vec::with_capacity(k);
    let mut texels = Vec::with_capacity(k);
    for (i, (ranges, blocks, psnr, decoded)) in encoded.into_iter().enumerate() {
        texels.push(decoded);
        bc1_psnr.push(psnr);
        term_ranges.push(ranges.map(|r| [r.min, r.max]));
        terms.push(Ktx2Texture {
            format: Ktx2Format::Bc1Rgb,
            width: first.width,
            height: first.height,
            layers: 0,
            faces: 1,
            data: blocks,
            key_values: vec![
                ("jndRange".into(), ranges.iter().map(|r| format!("{} {}", r.min, r.max)).collect::<Vec<_>>().join(" ")),
                ("jndTerm".into(), i.to_string()),
            ],
        });
    }
    progress("bc1", k, k);
    seconds.insert("quantize_bc1".to_string(), t.elapsed().as_secs_f64());
    drop(eig);

    let t = Instant::now();
    let n = images.len();
    let weights: Vec<Vec<f32>> = pca.vectors.iter().take(k).map(|v| v.iter().map(|&x| x as f32).collect()).collect();
    let weight_ranges: Vec<Range> = weights.iter().map(|v| Range::of(v.iter().copied())).collect();
    let mut weight_texels = Vec::with_capacity(k * n);
    for (v, r) in weights.iter().zip(&weight_ranges) {
        weight_texels.extend(v.iter().map(|&x| r.quantize(x)));
    }
    let directions: Vec<[f32; 3]> = lights.iter().map(|l| l.direction).collect();
    let rbf = Rbf::fit(&directions, &weights);
    crate::simd_state::clear_upper_everywhere();
    let size = opts.cube_size.max(1) as usize;
    let cube_values = resample(&rbf, size);
    let cube_ranges: Vec<Range> = cube_values.iter().map(|c| Range::of(c.iter().copied())).collect();
    let mut cube_texels = Vec::with_capacity(k * 6 * size * size);
    for (c, r) in cube_values.iter().zip(&cube_ranges) {
        cube_texels.extend(c.iter().map(|&x| r.quantize(x)));
    }
    seconds.insert("weights_rbf".to_string(), t.elapsed().as_secs_f64());

    // The error of what a reader reconstructs, on a spread of captured lights.
    let t = Instant::now();
    let sampled = spread(n, opts.error_lights);
    let ranges: Vec<[Range; 3]> = term_ranges.iter().map(|t| t.map(|[min, max]| Range { min, max })).collect();
    // Lights in parallel (each also parallel inside), summed in light order.
    let done = std::sync::atomic::AtomicUsize::new(0);
    let tr = opts.transform;
    let per_light: Result<Vec<(f64, f64, usize)>, ImportError> = sampled
        .par_iter()
        .map_init(
            || vec![0f32; rows],
            |reference, &j| {
                // The captured image again, checked and clamped as the pass read it.
                read_rgb_into(&images[j].0, &images[j].1, reference)?;
                let wj: Vec<f32> = (0..k).map(|i| weight_ranges[i].dequantize(weight_texels[i * n + j])).collect();
                let (se_log, se_tm) = reconstruction_errors(&texels, &ranges, &wj, tr, reference, tonemap::exposure(reference));
                progress("error", done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1, sampled.len());
                Ok((se_log, se_tm, rows))
            },
        )
        .collect();
    let (mut se_log, mut se_tm, mut count, mut worst) = (0f64, 0f64, 0usize, 0f64);
    for (l, tm, c) in per_light? {
        se_log += l;
        se_tm += tm;
        count += c;
        worst = worst.max((tm / c.max(1) as f64).sqrt());
    }
    let error = ErrorReport {
        pca_rms: pca.rms(k),
        decoded_rms: (se_log / count.max(1) as f64).sqrt(),
        tonemapped_rms: (se_tm / count.max(1) as f64).sqrt(),
        tonemapped_rms_max: worst,
        sampled_lights: sampled,
        bc1_psnr,
        pca_solver: pca_solver.into(),
        sketch_columns,
    };
    seconds.insert("error".to_string(), t.elapsed().as_secs_f64());

    let meta = PackMeta {
        format: PACK_FORMAT.into(),
        version: PACK_VERSION,
        width: first.width,
        height: first.height,
        transform: opts.transform.name().into(),
        delta: opts.transform.delta(),
        terms: k,
        term_ranges,
        weight_ranges: weight_ranges.iter().map(|r| [r.min, r.max]).collect(),
        cube_size: size as u32,
        cube_ranges: cube_ranges.iter().map(|r| [r.min, r.max]).collect(),
        rbf_sigma: rbf.sigma,
        lights: lights.iter().map(|l| Light { file: l.file.clone(), direction: l.direction }).collect(),
        error,
        seconds: BTreeMap::new(),
        warnings,
    };
    let t = Instant::now();
    let weights_tex = Ktx2Texture {
        format: Ktx2Format::R8,
        width: n as u32,
        height: k as u32,
        layers: 0,
        faces: 1,
        data: weight_texels,
        key_values: vec![("jndContent".into(), "weights: one column per light, one row per term".into())],
    };
    let cube_tex = Ktx2Texture {
        format: Ktx2Format::R8,
        width: size as u32,
        height: size as u32,
        layers: k as u32,
        faces: 6,
        data: cube_texels,
        key_values: vec![("jndContent".into(), "RBF-resampled weights: one cube-map layer per term".into())],
    };
    let mut pack = Pack { meta, terms, weights: weights_tex, cube: cube_tex };
    pack.meta.seconds = seconds;
    pack.write(out)?;
    // Known only once written: in the returned report, not in pack.json.
    pack.meta.seconds.insert("write".to_string(), t.elapsed().as_secs_f64());
    Ok(pack.meta)
}
