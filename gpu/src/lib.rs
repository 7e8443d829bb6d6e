//! jnd-gpu: the headless wgpu device and compute kernels.
//!
//! Knows buffers, not meshes. Getting a device ([`device::GpuContext`]) is
//! separate from the work ([`laplacian::LaplacianKernel`],
//! [`relight::RelightKernel`], [`render::MeshRenderer`],
//! [`visual_distance::VisualDistanceKernel`]); pipelines are
//! built once and reused. Every kernel has a CPU twin (in the same module,
//! or, for relight, beside the format it decodes in `jnd-texture`), and
//! tests compare the two. WGSL sources live in the workspace `shaders/`
//! folder, one kernel per file.

pub mod device;
pub mod laplacian;
pub mod relight;
pub mod render;
pub mod visual_distance;

pub use device::{GpuContext, GpuError, GpuMode};
