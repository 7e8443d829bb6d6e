//! jnd-gpu: the headless wgpu device and compute kernels.
//!
//! Knows buffers, not meshes. Getting a device ([`device::GpuContext`]) is
//! separate from the work ([`laplacian::LaplacianKernel`],
//! [`relight::RelightKernel`], [`render::MeshRenderer`],
//! [`pom_render::PomScene`],
//! [`visual_distance::VisualDistanceKernel`]); pipelines are
//! built once and reused. Every kernel has a CPU twin (in the same module,
//! or, for relight and the g-BRDF renderer, in the crate that owns the
//! format: `jnd-texture`, `jnd-material`), and
//! tests compare the two. WGSL sources live in the workspace `shaders/`
//! folder, one kernel per file.

pub mod device;
pub mod laplacian;
pub mod pom_render;
pub mod relight;
pub mod render;
pub mod visual_distance;

pub use device::{GpuContext, GpuError, GpuMode};
