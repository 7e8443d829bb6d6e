//! The perceptual collapse test on the GPU (`shaders/visual_distance.wgsl`):
//! for each comparison of two vertex looks, the largest distance (object
//! units) at which any term of their reflectance spectra shows a visible
//! difference — thesis ch. 10 §2–§3, "the distance computation is
//! performed in parallel on each transformed coefficient". One workgroup
//! per comparison, its threads over the spectrum's terms, a max-reduction.
//!
//! Its CPU twin, the reference the kernel must match, is
//! `jnd_mesh::perceptual::visual_distance` (the mesh crate owns the model);
//! the buffer layouts are defined here so both read the same bytes.

use crate::device::{compute_pipeline, dispatch_f32, storage_buffer, uniform_buffer, GpuContext, GpuError};

/// Global-masking frequency bands per comparison.
pub const MASK_BANDS: usize = 4;

/// One comparison, 64 bytes.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct VisualComparison {
    /// Rotation angles α_t, α_b, α_n between the two frames, radians.
    pub alpha: [f32; 3],
    /// Lowest spatial frequency of the change, cycles per unit (half a
    /// cycle over the collapse's star).
    pub f_pos: f32,
    /// κ_lo, κ_hi (per unit) and the torsion rate (radians per unit).
    pub kappa: [f32; 3],
    /// Spectrum slot of the first look.
    pub class_a: u32,
    /// Exact difference of the two colours' opponent responses, JND.
    pub dc_diff: [f32; 3],
    /// Spectrum slot of the second look.
    pub class_b: u32,
    /// Global masking amplitude per frequency band, JND.
    pub global_mask: [f32; MASK_BANDS],
}

/// A contrast sensitivity function padded to three Gaussians.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct CsfParams {
    pub weights: [f32; 4],
    pub sigmas: [f32; 4],
    /// peak frequency, peak value, bound weight, bound sigma.
    pub peak: [f32; 4],
}

/// What every comparison shares.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct VisualParams {
    pub achromatic: CsfParams,
    pub chromatic: CsfParams,
    /// Upper edges of the masking bands, cycles per unit (the last is ∞).
    pub band_edges: [f32; MASK_BANDS],
    /// Terms per light angle and channel.
    pub terms: u32,
    /// Light angles.
    pub lights: u32,
    /// f32 per spectrum slot: `(lights + 1) · terms · 3` (per-light
    /// amplitudes, then their maximum).
    pub class_stride: u32,
    pub comparisons: u32,
    /// Daly's k1, Newton steps, and padding.
    pub k1: f32,
    pub newton_steps: u32,
    pub _pad: [u32; 2],
}


pub struct VisualDistanceKernel {
    pipeline: wgpu::ComputePipeline,
}

impl VisualDistanceKernel {
    pub fn new(ctx: &GpuContext) -> VisualDistanceKernel {
        VisualDistanceKernel { pipeline: compute_pipeline(ctx, "visual_distance", include_str!("../../shaders/visual_distance.wgsl")) }
    }

    /// The distance of every comparison. `spectra`: every slot,
    /// `params.class_stride` f32 each; `omegas`: `(ω_t, ω_b, ω_n, 0)` per term.
    pub fn run(&self, ctx: &GpuContext, params: &VisualParams, spectra: &[f32], omegas: &[[f32; 4]], comparisons: &[VisualComparison]) -> Result<Vec<f32>, GpuError> {
        if comparisons.is_empty() {
            return Ok(Vec::new());
        }
        let limit = ctx.limits.max_storage_buffer_binding_size;
        for bytes in [spectra.len() as u64 * 4, comparisons.len() as u64 * 64] {
            if bytes > limit {
                return Err(GpuError::TooLarge { bytes, limit });
            }
        }
        let mut p = *params;
        p.comparisons = comparisons.len() as u32;
        let gx = (comparisons.len() as u32).min(65_535);
        let gy = (comparisons.len() as u32).div_ceil(gx);
        let buffers = [
            uniform_buffer(ctx, "visual params", bytemuck::bytes_of(&p)),
            storage_buffer(ctx, "spectra", bytemuck::cast_slice(spectra)),
            storage_buffer(ctx, "omegas", bytemuck::cast_slice(omegas)),
            storage_buffer(ctx, "comparisons", bytemuck::cast_slice(comparisons)),
        ];
        dispatch_f32(ctx, &self.pipeline, "visual_distance", &buffers.iter().collect::<Vec<_>>(), comparisons.len() as u64 * 4, (gx, gy))
    }
}
