//! Reconstruction of a light-field pack under any light direction (thesis
//! ch. 4 §4): `m = T⁻¹(Σ_i w_i · E_i)`, with `E_i` the BC1-decoded,
//! dequantized eigenimage and `w_i` the term's weight for that direction.
//!
//! Weights: for a captured direction (within [`CAPTURED_COS`]) the 8-bit
//! weights of that light; otherwise the bilinear lookup of the RBF cube map.
//! [`reconstruct`] is the CPU twin of `shaders/relight.wgsl`: per pixel and
//! channel, `acc += w_i · (min_ic + q · step_ic)` over the terms in order,
//! then the inverse transform, all in f32.

use rayon::prelude::*;

use jnd_storage::wide_simd::{lane_sum, wide};

use jnd_storage::lightfield_pack::Pack;

use crate::quantize::Range;
use crate::rbf_cube::{normalize, sample};
use crate::transform::Transform;

/// cos of 0.05°: a requested direction this close to a captured one uses its weights.
pub const CAPTURED_COS: f64 = 0.999_999_62;

/// Where the weights for a direction came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WeightSource {
    /// The weights of captured light `j`.
    Captured(usize),
    /// The RBF cube map.
    Cube,
}

pub fn transform_of(pack: &Pack) -> Transform {
    if pack.meta.transform == "log" {
        Transform::Log { delta: pack.meta.delta }
    } else {
        Transform::Linear
    }
}

/// Per term and channel, the dequantization range.
pub fn term_ranges(pack: &Pack) -> Vec<[Range; 3]> {
    pack.meta.term_ranges.iter().map(|t| t.map(|[min, max]| Range { min, max })).collect()
}

/// The weight of every term for light direction `d`.
pub fn weights_for(pack: &Pack, d: [f32; 3]) -> (Vec<f32>, WeightSource) {
    let d = normalize(d);
    let k = pack.meta.terms;
    let nearest = pack
        .meta
        .lights
        .iter()
        .enumerate()
        .map(|(j, l)| {
            let c = normalize(l.direction);
            (j, c[0] * d[0] + c[1] * d[1] + c[2] * d[2])
        })
        .fold((0, f64::NEG_INFINITY), |b, x| if x.1 > b.1 { x } else { b });
    if nearest.1 >= CAPTURED_COS {
        let j = nearest.0;
        let n = pack.meta.lights.len();
        let w = (0..k)
            .map(|i| {
                let [min, max] = pack.meta.weight_ranges[i];
                Range { min, max }.dequantize(pack.weights.data[i * n + j])
            })
            .collect();
        return (w, WeightSource::Captured(j));
    }
    let size = pack.meta.cube_size as usize;
    let w = (0..k)
        .map(|i| {
            let [min, max] = pack.meta.cube_ranges[i];
            let r = Range { min, max };
            let layer: Vec<f32> = (0..6).flat_map(|f| pack.cube.face(i as u32, f).iter().map(|&q| r.dequantize(q))).collect();
            sample(&layer, size, d)
        })
        .collect();
    (w, WeightSource::Cube)
}

/// `T⁻¹(Σ_i w_i E_i)` for a `width × height` image from BC1 blocks per term.
pub fn reconstruct(width: usize, height: usize, blocks: &[&[u8]], ranges: &[[Range; 3]], weights: &[f32], t: Transform) -> Vec<f32> {
    let texels: Vec<Vec<u8>> = blocks.par_iter().map(|b| crate::bc1::decode(b, width, height)).collect();
    reconstruct_decoded(&texels, ranges, weights, t)
}

/// [`reconstruct`] from BC1-decoded RGB8 texels per term (decode once,
/// relight many times).
pub fn reconstruct_decoded(texels: &[Vec<u8>], ranges: &[[Range; 3]], weights: &[f32], t: Transform) -> Vec<f32> {
    let mut out = vec![0f32; texels.first().map_or(0, |x| x.len())];
    reconstruct_decoded_into(texels, ranges, weights, t, &mut out);
    out
}

/// [`reconstruct_decoded`] into a caller's buffer (reused across lights:
/// freeing and re-faulting 12 MB per image costs more than the arithmetic).
pub fn reconstruct_decoded_into(texels: &[Vec<u8>], ranges: &[[Range; 3]], weights: &[f32], t: Transform, out: &mut [f32]) {
    out.par_chunks_mut(CHUNK).enumerate().for_each(|(c, acc)| {
        wide(
            #[inline(always)]
            move || {
                weighted_sum(texels, ranges, weights, c * CHUNK, acc);
                let mut back = [0f32; CHUNK];
                let back = &mut back[..acc.len()];
                t.inverse_slice(acc, back);
                acc.copy_from_slice(back);
            },
        )
    });
}

/// Samples per chunk of the reconstruction loops (whole pixels).
const CHUNK: usize = 3 * 4096;

/// `acc = Σ_i w_i E_i` over samples `at..at + acc.len()`, in the
/// transformed domain (inlined into its callers' [`wide`] loops).
#[inline(always)]
fn weighted_sum(texels: &[Vec<u8>], ranges: &[[Range; 3]], weights: &[f32], at: usize, acc: &mut [f32]) {
    // Runs of PERIOD samples (whole pixels, whole vectors) against the
    // channel constants repeated as long, so the loop has no stride 3.
    const PERIOD: usize = 48;
    acc.fill(0.0);
    let len = acc.len();
    for (i, term) in texels.iter().enumerate() {
        let (w, r) = (weights[i], &ranges[i]);
        let min: [f32; PERIOD] = std::array::from_fn(|j| r[j % 3].min);
        let step: [f32; PERIOD] = std::array::from_fn(|j| r[j % 3].step());
        let q = &term[at..at + len];
        let mut runs = acc.chunks_exact_mut(PERIOD).zip(q.chunks_exact(PERIOD));
        for (a, q) in &mut runs {
            for j in 0..PERIOD {
                a[j] += w * (min[j] + q[j] as f32 * step[j]);
            }
        }
        let done = len / PERIOD * PERIOD;
        for (j, (a, &q)) in acc[done..].iter_mut().zip(&q[done..]).enumerate() {
            *a += w * (min[j] + q as f32 * step[j]);
        }
    }
}

/// The squared errors of [`reconstruct_decoded`] against the captured
/// image `reference` (linear, checked), without storing the
/// reconstruction: `(Σ (T(rec) − T(ref))², Σ (D(rec) − D(ref))²)` with T
/// the transform and D the tone mapping at `exposure`
/// ([`crate::tonemap::display`]). `T(rec)` is the weighted sum clamped as
/// the inverse transform clamps (`T(T⁻¹(x)) = max(x, T(0))`). Chunks are
/// summed in order: the same result for any thread count.
pub fn reconstruction_errors(texels: &[Vec<u8>], ranges: &[[Range; 3]], weights: &[f32], t: Transform, reference: &[f32], exposure: f32) -> (f64, f64) {
    let floor = t.forward(0.0);
    let partial: Vec<(f64, f64)> = reference
        .par_chunks(CHUNK)
        .enumerate()
        .map(|(c, r)| {
            wide(
                #[inline(always)]
                move || {
                    let (mut acc, mut x, mut y) = ([0f32; CHUNK], [0f32; CHUNK], [0f32; CHUNK]);
                    let (acc, x, y) = (&mut acc[..r.len()], &mut x[..r.len()], &mut y[..r.len()]);
                    weighted_sum(texels, ranges, weights, c * CHUNK, acc);
                    t.forward_slice(r, y);
                    for (x, (&a, &y)) in x.iter_mut().zip(acc.iter().zip(y.iter())) {
                        *x = a.max(floor) - y;
                    }
                    let se_t = lane_sum(x, |v| (v as f64) * (v as f64));
                    t.inverse_slice(acc, y);
                    crate::tonemap::display_slice(y, exposure, x);
                    crate::tonemap::display_slice(r, exposure, y);
                    for (x, &y) in x.iter_mut().zip(y.iter()) {
                        *x -= y;
                    }
                    (se_t, lane_sum(x, |v| (v as f64) * (v as f64)))
                },
            )
        })
        .collect();
    partial.iter().fold((0.0, 0.0), |(a, b), &(x, y)| (a + x, b + y))
}

/// Relight a pack on the CPU: the image for light direction `d`.
pub fn relight_cpu(pack: &Pack, d: [f32; 3]) -> (Vec<f32>, WeightSource) {
    let (w, source) = weights_for(pack, d);
    let blocks: Vec<&[u8]> = pack.terms.iter().map(|t| t.data.as_slice()).collect();
    (reconstruct(pack.meta.width as usize, pack.meta.height as usize, &blocks, &term_ranges(pack), &w, transform_of(pack)), source)
}

/// A relit image and how it was made.
#[derive(Debug, Clone)]
pub struct Relit {
    pub rgb: Vec<f32>,
    pub source: WeightSource,
    /// "cpu" or the GPU adapter's description.
    pub device: String,
}

/// The GPU kernel's inputs for a pack and weights.
pub fn gpu_terms(pack: &Pack, weights: &[f32]) -> (Vec<u8>, Vec<jnd_gpu::relight::TermParams>) {
    let blocks: Vec<u8> = pack.terms.iter().flat_map(|t| t.data.iter().copied()).collect();
    let params = term_ranges(pack)
        .iter()
        .zip(weights)
        .map(|(r, &weight)| jnd_gpu::relight::TermParams { min: r.map(|c| c.min), step: r.map(|c| c.step()), weight })
        .collect();
    (blocks, params)
}

/// Relight on the GPU when a context is given, else on the CPU.
pub fn relight(pack: &Pack, d: [f32; 3], gpu: Option<&jnd_gpu::GpuContext>) -> Result<Relit, jnd_gpu::GpuError> {
    let Some(ctx) = gpu else {
        let (rgb, source) = relight_cpu(pack, d);
        return Ok(Relit { rgb, source, device: "cpu".into() });
    };
    let (w, source) = weights_for(pack, d);
    let (blocks, params) = gpu_terms(pack, &w);
    let delta = match transform_of(pack) {
        Transform::Log { delta } => Some(delta),
        Transform::Linear => None,
    };
    let kernel = jnd_gpu::relight::RelightKernel::new(ctx);
    let rgb = kernel.run(ctx, pack.meta.width, pack.meta.height, &blocks, &params, delta)?;
    Ok(Relit { rgb, source, device: ctx.describe() })
}
