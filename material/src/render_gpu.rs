//! Rendering a g-BRDF on the GPU or on its CPU twin, one choice per scene.
//! The GPU path uploads the maps of a [`Scene`] once to
//! `jnd_gpu::pom_render` (the wgpu kernel `shaders/pom_render.wgsl`) and
//! renders each (light, view) pair as one dispatch; the CPU path is
//! [`Scene::render`]. Both take the same normals (the scene's Sobel normals)
//! and the same march, so they differ by f32 against f64 rounding, plus the
//! few pixels where that rounding moves a ray across a texel edge or a
//! shadow boundary (`tests/render_gpu.rs` bounds both).

use jnd_gpu::pom_render::{PomInputs, PomScene};
use jnd_gpu::{GpuContext, GpuError};
use jnd_storage::gbrdf_bundle::GBrdf;

use crate::btf_data::BtfData;
use crate::render::Scene;

/// A g-BRDF ready to render on the device or on the CPU.
pub enum Renderer<'a> {
    Cpu(Scene<'a>),
    Gpu { g: &'a GBrdf, ctx: &'a GpuContext, scene: PomScene },
}

impl<'a> Renderer<'a> {
    /// The GPU path when `gpu` is given, else the CPU twin.
    pub fn new(g: &'a GBrdf, gpu: Option<&'a GpuContext>) -> Result<Renderer<'a>, GpuError> {
        let scene = Scene::new(g);
        let Some(ctx) = gpu else {
            return Ok(Renderer::Cpu(scene));
        };
        let heights: Vec<f32> = (0..g.texels()).map(|k| g.height_at(k)).collect();
        let normals: Vec<[f32; 3]> = scene.normals.iter().map(|n| n.map(|c| c as f32)).collect();
        let inputs = PomInputs {
            width: g.width,
            height: g.height,
            heights: &heights,
            bottom: g.depth_range[0].min(g.depth_range[1]),
            normals: &normals,
            orientation: &g.orientation,
            diffuse: &g.diffuse,
            fresnel: &g.fresnel,
            weights: &g.weights,
            specular: &g.specular,
            ndf_size: g.ndf_size,
            ndfs: &g.ndfs,
            irradiance: g.irradiance,
        };
        Ok(Renderer::Gpu { g, ctx, scene: PomScene::upload(ctx, &inputs)? })
    }

    /// The GPU path when `gpu` is given and the bundle fits the device,
    /// else the CPU twin; the second value says why the GPU was not used
    /// when one was given (a buffer over the device's limit, say).
    pub fn new_or_cpu(g: &'a GBrdf, gpu: Option<&'a GpuContext>) -> (Renderer<'a>, Option<GpuError>) {
        match Renderer::new(g, gpu) {
            Ok(r) => (r, None),
            Err(e) => (Renderer::Cpu(Scene::new(g)), Some(e)),
        }
    }

    /// The image under light `k1` seen along `k2` (unit, world frame): RGB
    /// f32 per texel, rows from the top.
    pub fn render(&self, k1: [f64; 3], k2: [f64; 3]) -> Result<Vec<f32>, GpuError> {
        match self {
            Renderer::Cpu(scene) => Ok(scene.render(k1, k2)),
            Renderer::Gpu { ctx, scene, .. } => scene.render(ctx, k1.map(|c| c as f32), k2.map(|c| c as f32)),
        }
    }

    /// The bundle rendered.
    pub fn bundle(&self) -> &'a GBrdf {
        match self {
            Renderer::Cpu(s) => s.g,
            Renderer::Gpu { g, .. } => g,
        }
    }

    /// "cpu", or the adapter's description.
    pub fn device(&self) -> String {
        match self {
            Renderer::Cpu(_) => "cpu".to_string(),
            Renderer::Gpu { ctx, .. } => ctx.describe(),
        }
    }

    /// The BTF of the bundle: one image per (light, view) pair of `angles`
    /// ((θ, φ) in degrees), light-major.
    pub fn render_btf(&self, angles: &[(f64, f64)]) -> Result<BtfData, GpuError> {
        let g = self.bundle();
        let (width, height) = (g.width as usize, g.height as usize);
        let d: Vec<[f64; 3]> = angles.iter().map(|&(t, p)| crate::directions::direction(t, p)).collect();
        let dirs: Vec<([f64; 3], [f64; 3])> = d.iter().flat_map(|&l| d.iter().map(move |&v| (l, v))).collect();
        let pairs = dirs.clone();
        BtfData::from_images(width, height, dirs, |i| self.render(pairs[i].0, pairs[i].1))
    }
}
