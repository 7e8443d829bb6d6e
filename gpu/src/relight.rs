//! Light-field reconstruction on the GPU (`shaders/relight.wgsl`): BC1
//! eigenimages, dequantization ranges and one weight per term in, linear
//! RGB out. Its CPU twin is `jnd_texture::relight::reconstruct` (the texture
//! crate owns the BC1 format); `jnd-texture`'s tests compare the two.
//!
//! Units: whatever the pack's radiance units are; f32 throughout.

use wgpu::util::DeviceExt;

use crate::device::{GpuContext, GpuError};

const WORKGROUP: u32 = 64;
const MAX_GROUPS_PER_DIM: u32 = 65_535;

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
        let module = ctx.device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("relight.wgsl"),
            source: wgpu::ShaderSource::Wgsl(include_str!("../../shaders/relight.wgsl").into()),
        });
        let pipeline = ctx.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some("relight"),
            layout: None,
            module: &module,
            entry_point: Some("relight"),
            compilation_options: Default::default(),
            cache: None,
        });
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
        let dev = &ctx.device;
        let groups = (pixels as u32).div_ceil(WORKGROUP);
        let gx = groups.min(MAX_GROUPS_PER_DIM);
        let gy = groups.div_ceil(gx);
        let params = Params {
            width,
            height,
            terms: terms.len() as u32,
            blocks_per_term: blocks_per_term as u32,
            log_transform: delta.is_some() as u32,
            delta: delta.unwrap_or(0.0),
            row_pitch: gx * WORKGROUP,
            _pad: 0,
        };
        let term_data: Vec<f32> = terms.iter().flat_map(|t| [t.min[0], t.min[1], t.min[2], t.weight, t.step[0], t.step[1], t.step[2], 0.0]).collect();
        let storage = |label, data: &[u8]| {
            let contents: &[u8] = if data.is_empty() { &[0u8; 32] } else { data };
            dev.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: Some(label), contents, usage: wgpu::BufferUsages::STORAGE })
        };
        let params_buf = dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("relight params"),
            contents: bytemuck::bytes_of(&params),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let blocks_buf = storage("bc1 blocks", blocks);
        let terms_buf = storage("terms", bytemuck::cast_slice(&term_data));
        let out = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("relit"),
            size: out_bytes,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let staging = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("relit staging"),
            size: out_bytes,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let layout = self.pipeline.get_bind_group_layout(0);
        let bind = dev.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("relight"),
            layout: &layout,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: params_buf.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 1, resource: blocks_buf.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 2, resource: terms_buf.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 3, resource: out.as_entire_binding() },
            ],
        });
        let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("relight") });
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("relight"), timestamp_writes: None });
            pass.set_pipeline(&self.pipeline);
            pass.set_bind_group(0, &bind, &[]);
            pass.dispatch_workgroups(gx, gy, 1);
        }
        enc.copy_buffer_to_buffer(&out, 0, &staging, 0, out_bytes);
        ctx.queue.submit([enc.finish()]);
        crate::device::read_back(ctx, &staging)
    }
}
