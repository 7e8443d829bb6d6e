//! Light-field reconstruction on the GPU (`shaders/relight.wgsl`): BC1
//! eigenimages, dequantization ranges and one weight per term in, linear
//! RGB out. Its CPU twin is `jnd_texture::relight::reconstruct` (the texture
//! crate owns the BC1 format); `jnd-texture`'s tests compare the two.
//!
//! Units: whatever the pack's radiance units are; f32 throughout.

use crate::device::{compute_pipeline, dispatch_f32, groups_2d, storage_buffer, uniform_buffer, GpuContext, GpuError};

const WORKGROUP: u32 = 64;

/// One term: dequantization `min + q · step` per channel, and its weight.
#[derive(Debug, Clone, Copy)]
pub struct TermParams {
    pub min: [f32; 3],
    pub step: [f32; 3],
    pub weight: f32,
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    width: u32,
    height: u32,
    terms: u32,
    blocks_per_term: u32,
    log_transform: u32,
    delta: f32,
    row_pitch: u32,
    _pad: u32,
}

pub struct RelightKernel {
    pipeline: wgpu::ComputePipeline,
}

impl RelightKernel {
    pub fn new(ctx: &GpuContext) -> RelightKernel {
        let pipeline = compute_pipeline(ctx, "relight", include_str!("../../shaders/relight.wgsl"));
        RelightKernel { pipeline }
    }

    /// Reconstruct a `width × height` image. `blocks` holds every term's BC1
    /// blocks, term after term; `delta` is `Some(δ)` for the log transform,
    /// `None` for the linear one.
    pub fn run(&self, ctx: &GpuContext, width: u32, height: u32, blocks: &[u8], terms: &[TermParams], delta: Option<f32>) -> Result<Vec<f32>, GpuError> {
        let pixels = width as u64 * height as u64;
        let blocks_per_term = width.div_ceil(4) as u64 * height.div_ceil(4) as u64;
        assert_eq!(blocks.len() as u64, blocks_per_term * 8 * terms.len() as u64, "BC1 blocks of every term");
        let out_bytes = pixels * 12;
        let limit = ctx.limits.max_storage_buffer_binding_size as u64;
        for bytes in [blocks.len() as u64, out_bytes, terms.len() as u64 * 32] {
            if bytes > limit {
                return Err(GpuError::TooLarge { bytes, limit });
            }
        }
        if pixels == 0 {
            return Ok(Vec::new());
        }
        let (gx, gy, row_pitch) = groups_2d(pixels as u32, WORKGROUP);
        let params = Params {
            width,
            height,
            terms: terms.len() as u32,
            blocks_per_term: blocks_per_term as u32,
            log_transform: delta.is_some() as u32,
            delta: delta.unwrap_or(0.0),
            row_pitch,
            _pad: 0,
        };
        let term_data: Vec<f32> = terms.iter().flat_map(|t| [t.min[0], t.min[1], t.min[2], t.weight, t.step[0], t.step[1], t.step[2], 0.0]).collect();
        let buffers = [
            uniform_buffer(ctx, "relight params", bytemuck::bytes_of(&params)),
            storage_buffer(ctx, "bc1 blocks", blocks),
            storage_buffer(ctx, "terms", bytemuck::cast_slice(&term_data)),
        ];
        dispatch_f32(ctx, &self.pipeline, "relight", &buffers.iter().collect::<Vec<_>>(), out_bytes, (gx, gy))
    }
}
