//! g-BRDF rendering on the GPU (`shaders/pom_render.wgsl`): parallax
//! occlusion mapping with a shadow ray and the d-BRDF, one pixel per
//! texel. The scene's maps are uploaded once ([`PomScene::upload`]); each
//! (light, view) pair is then one dispatch ([`PomScene::render`]). Its CPU
//! twin is `jnd_material::render::Scene` (the material crate owns the
//! model); `jnd-material`'s tests compare the two.
//!
//! Units: heights in texels, directions unit vectors in the sample's frame
//! (z up), radiance in the bundle's units; f32 throughout.

use crate::device::{compute_pipeline, dispatch_f32, groups_2d, storage_buffer, uniform_buffer, GpuContext, GpuError};

const WORKGROUP: u32 = 64;

/// The maps of one g-BRDF, flattened for upload; per-texel arrays are
/// row-major from the top row.
pub struct PomInputs<'a> {
    pub width: u32,
    pub height: u32,
    /// Height per texel, texels.
    pub heights: &'a [f32],
    /// The lowest height a view ray marches to (the bundle's depth range
    /// may reach below the lowest texel).
    pub bottom: f32,
    /// Unit normal per texel.
    pub normals: &'a [[f32; 3]],
    /// Tangent angle ψ per texel, radians.
    pub orientation: &'a [f32],
    /// c_d per texel.
    pub diffuse: &'a [[f32; 3]],
    /// r0 per texel.
    pub fresnel: &'a [f32],
    /// texels × materials.
    pub weights: &'a [f32],
    /// c_s per material.
    pub specular: &'a [f32],
    pub ndf_size: u32,
    /// Per material, ndf_size² RGB values.
    pub ndfs: &'a [Vec<[f32; 3]>],
    pub irradiance: f32,
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    width: u32,
    height: u32,
    ndf_size: u32,
    materials: u32,
    top: f32,
    bottom: f32,
    irradiance: f32,
    row_pitch: u32,
    k1: [f32; 4],
    k2: [f32; 4],
}

/// A g-BRDF on the device, ready to render under any light and view.
pub struct PomScene {
    pipeline: wgpu::ComputePipeline,
    buffers: [wgpu::Buffer; 5],
    params: Params,
    groups: (u32, u32),
}

impl PomScene {
    /// Upload the maps of `s` (sizes are checked: a mismatch is a caller's
    /// bug and panics).
    pub fn upload(ctx: &GpuContext, s: &PomInputs) -> Result<PomScene, GpuError> {
        let n = s.width as usize * s.height as usize;
        let m = s.ndfs.len();
        let cells = s.ndf_size as usize * s.ndf_size as usize;
        assert!(n > 0 && m > 0, "a scene has texels and materials");
        assert!(s.heights.len() == n && s.normals.len() == n && s.orientation.len() == n && s.diffuse.len() == n && s.fresnel.len() == n);
        assert!(s.weights.len() == n * m && s.specular.len() == m && s.ndfs.iter().all(|v| v.len() == cells));
        let texels: Vec<f32> = (0..n)
            .flat_map(|k| {
                let (nv, cd) = (s.normals[k], s.diffuse[k]);
                [nv[0], nv[1], nv[2], s.orientation[k], cd[0], cd[1], cd[2], s.fresnel[k]]
            })
            .collect();
        let ndfs: Vec<f32> = s.ndfs.iter().flat_map(|v| v.iter().flat_map(|c| [c[0], c[1], c[2], 0.0])).collect();
        let limit = ctx.limits.max_storage_buffer_binding_size as u64;
        for bytes in [texels.len() as u64 * 4, n as u64 * m as u64 * 4, ndfs.len() as u64 * 4, n as u64 * 12] {
            if bytes > limit {
                return Err(GpuError::TooLarge { bytes, limit });
            }
        }
        let top = s.heights.iter().copied().fold(f32::MIN, f32::max);
        let bottom = s.bottom.min(top);
        let (gx, gy, row_pitch) = groups_2d(n as u32, WORKGROUP);
        let params = Params {
            width: s.width,
            height: s.height,
            ndf_size: s.ndf_size,
            materials: m as u32,
            top,
            bottom,
            irradiance: s.irradiance,
            row_pitch,
            k1: [0.0; 4],
            k2: [0.0; 4],
        };
        let buffers = [
            storage_buffer(ctx, "pom heights", bytemuck::cast_slice(s.heights)),
            storage_buffer(ctx, "pom texels", bytemuck::cast_slice(&texels)),
            storage_buffer(ctx, "pom weights", bytemuck::cast_slice(s.weights)),
            storage_buffer(ctx, "pom specular", bytemuck::cast_slice(s.specular)),
            storage_buffer(ctx, "pom ndfs", bytemuck::cast_slice(&ndfs)),
        ];
        let pipeline = compute_pipeline(ctx, "pom_render", include_str!("../../shaders/pom_render.wgsl"));
        Ok(PomScene { pipeline, buffers, params, groups: (gx, gy) })
    }

    /// The image seen along `k2` under light `k1` (unit vectors, `k2.z >
    /// 0`): RGB f32 per texel, rows from the top.
    pub fn render(&self, ctx: &GpuContext, k1: [f32; 3], k2: [f32; 3]) -> Result<Vec<f32>, GpuError> {
        let mut p = self.params;
        p.k1 = [k1[0], k1[1], k1[2], 0.0];
        p.k2 = [k2[0], k2[1], k2[2], 0.0];
        let uniform = uniform_buffer(ctx, "pom params", bytemuck::bytes_of(&p));
        let mut inputs = vec![&uniform];
        inputs.extend(self.buffers.iter());
        let out_bytes = p.width as u64 * p.height as u64 * 12;
        dispatch_f32(ctx, &self.pipeline, "pom_render", &inputs, out_bytes, self.groups)
    }
}
