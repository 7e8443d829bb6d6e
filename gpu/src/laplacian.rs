//! The graph-Laplacian product `y = (D − W) x` on the GPU, and its CPU twin.
//!
//! Inputs are a CSR graph in f32 (`offsets` has `rows + 1` entries, `adj` and
//! `weight` one per directed edge) and `x` with one value per row. The GPU
//! kernel is `shaders/laplacian_mul.wgsl`; [`laplacian_mul_cpu`] performs the
//! same f32 operations in the same order. Used by spectral sequencing's
//! smoothing steps and as the end-to-end proof that the GPU path works.

use crate::device::{compute_pipeline, dispatch_f32, groups_2d, storage_buffer, uniform_buffer, GpuContext, GpuError};

const WORKGROUP: u32 = 64;

/// A graph in CSR form, f32 weights.
#[derive(Debug, Clone)]
pub struct CsrGraph {
    pub offsets: Vec<u32>,
    pub adj: Vec<u32>,
    pub weight: Vec<f32>,
}

impl CsrGraph {
    pub fn rows(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }
}

/// CPU twin of `laplacian_mul.wgsl`.
pub fn laplacian_mul_cpu(g: &CsrGraph, x: &[f32]) -> Vec<f32> {
    (0..g.rows())
        .map(|v| {
            let (a, b) = (g.offsets[v] as usize, g.offsets[v + 1] as usize);
            let mut sum = 0.0f32;
            let mut degree = 0.0f32;
            for k in a..b {
                let w = g.weight[k];
                degree += w;
                sum += w * x[g.adj[k] as usize];
            }
            degree * x[v] - sum
        })
        .collect()
}

/// The compiled pipeline; build once per device, run many times.
pub struct LaplacianKernel {
    pipeline: wgpu::ComputePipeline,
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    rows: u32,
    row_pitch: u32,
}

impl LaplacianKernel {
    pub fn new(ctx: &GpuContext) -> LaplacianKernel {
        let pipeline = compute_pipeline(ctx, "laplacian_mul", include_str!("../../shaders/laplacian_mul.wgsl"));
        LaplacianKernel { pipeline }
    }

    /// `y = L x` on the device.
    pub fn run(&self, ctx: &GpuContext, g: &CsrGraph, x: &[f32]) -> Result<Vec<f32>, GpuError> {
        let rows = g.rows();
        assert_eq!(x.len(), rows, "x must have one value per row");
        let limit = ctx.limits.max_storage_buffer_binding_size as u64;
        for bytes in [g.offsets.len() * 4, g.adj.len() * 4, g.weight.len() * 4, rows * 4] {
            if bytes as u64 > limit {
                return Err(GpuError::TooLarge { bytes: bytes as u64, limit });
            }
        }
        if rows == 0 {
            return Ok(Vec::new());
        }
        let (gx, gy, row_pitch) = groups_2d(rows as u32, WORKGROUP);
        let params = Params { rows: rows as u32, row_pitch };
        let buffers = [
            uniform_buffer(ctx, "params", bytemuck::bytes_of(&params)),
            storage_buffer(ctx, "offsets", bytemuck::cast_slice(&g.offsets)),
            storage_buffer(ctx, "adj", bytemuck::cast_slice(&g.adj)),
            storage_buffer(ctx, "weight", bytemuck::cast_slice(&g.weight)),
            storage_buffer(ctx, "x", bytemuck::cast_slice(x)),
        ];
        dispatch_f32(ctx, &self.pipeline, "laplacian_mul", &buffers.iter().collect::<Vec<_>>(), (rows * 4) as u64, (gx, gy))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A ring of `n` vertices, each also linked to the vertex `n/3` ahead.
    fn ring(n: usize) -> CsrGraph {
        let mut offsets = vec![0u32];
        let mut adj = Vec::new();
        let mut weight = Vec::new();
        for v in 0..n {
            let mut nb = vec![(v + 1) % n, (v + n - 1) % n, (v + n / 3) % n, (v + n - n / 3) % n];
            nb.sort();
            nb.dedup();
            for u in nb {
                adj.push(u as u32);
                weight.push(1.0 + (u % 5) as f32 * 0.25);
            }
            offsets.push(adj.len() as u32);
        }
        CsrGraph { offsets, adj, weight }
    }

    #[test]
    fn cpu_twin_annihilates_constants() {
        let g = ring(100);
        let y = laplacian_mul_cpu(&g, &vec![3.0; 100]);
        assert!(y.iter().all(|v| v.abs() < 1e-4));
    }

    /// GPU and CPU agree. Runs on llvmpipe in CI; on a machine without any
    /// Vulkan driver it says so loudly, and fails when `CI` or
    /// `JND_REQUIRE_GPU` is set, so it is never skipped silently there.
    #[test]
    fn gpu_matches_cpu_twin() {
        let ctx = match GpuContext::new() {
            Ok(c) => c,
            Err(e) => {
                if std::env::var_os("CI").is_some() || std::env::var_os("JND_REQUIRE_GPU").is_some() {
                    panic!("GPU test required but no adapter: {e}");
                }
                eprintln!("SKIPPED gpu_matches_cpu_twin: {e}");
                return;
            }
        };
        eprintln!("gpu_matches_cpu_twin on {}", ctx.describe());
        let kernel = LaplacianKernel::new(&ctx);
        for n in [1usize, 63, 64, 65, 10_000, 200_003] {
            let g = ring(n.max(3));
            let rows = g.rows();
            let x: Vec<f32> = (0..rows).map(|i| ((i * 2654435761usize) % 1000) as f32 / 1000.0 - 0.5).collect();
            let cpu = laplacian_mul_cpu(&g, &x);
            let gpu = kernel.run(&ctx, &g, &x).expect("kernel runs");
            assert_eq!(cpu.len(), gpu.len());
            for (i, (a, b)) in cpu.iter().zip(&gpu).enumerate() {
                assert!((a - b).abs() <= 1e-5 * (1.0 + a.abs()), "row {i} of {rows}: cpu {a} gpu {b}");
            }
        }
    }
}
