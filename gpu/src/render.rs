//! Headless rendering of a triangle mesh to RGB8: flat shading under a
//! headlight (`shaders/render_mesh.wgsl`), a depth buffer, a fixed
//! background. The GPU path draws into an offscreen texture and reads it
//! back; `render_cpu` is its twin (same projection, same shading, pixel
//! centres sampled by edge functions), used without an adapter and to
//! check the kernel. Units: object units; clip depth in [0, 1] (wgpu).

use crate::device::{GpuContext, GpuError};

/// Background colour, RGB8.
pub const BACKGROUND: [u8; 3] = [28, 30, 34];
const BASE: [f32; 3] = [0.85, 0.80, 0.72];

/// A camera's view-projection (column-major, wgpu clip space) and view
/// direction, for an image of `width × height` pixels.
#[derive(Debug, Clone, Copy)]
pub struct Frame {
    pub view_proj: [[f32; 4]; 4],
    pub forward: [f32; 3],
    pub width: u32,
    pub height: u32,
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn unit(a: [f64; 3]) -> [f64; 3] {
    let n = dot(a, a).sqrt().max(1e-300);
    a.map(|c| c / n)
}

impl Frame {
    /// Look from `eye` at `target` (up is +y, or +z when looking along y)
    /// with a vertical field of view of `fov_deg`; `near`/`far` bound the
    /// depth range (object units, 0 < near < far).
    pub fn look_at(eye: [f64; 3], target: [f64; 3], fov_deg: f64, width: u32, height: u32, near: f64, far: f64) -> Frame {
        let f = unit(sub(target, eye));
        let up = if f[1].abs() > 0.99 { [0.0, 0.0, 1.0] } else { [0.0, 1.0, 0.0] };
        let s = unit(cross(f, up));
        let u = cross(s, f);
        let t = 1.0 / (fov_deg.to_radians() / 2.0).tan();
        let aspect = width.max(1) as f64 / height.max(1) as f64;
        let (a, b) = (far / (near - far), near * far / (near - far));
        // Rows of P·V; P maps view z ∈ [−near, −far] to depth [0, 1].
        let rows = [
            [t / aspect * s[0], t / aspect * s[1], t / aspect * s[2], -t / aspect * dot(s, eye)],
            [t * u[0], t * u[1], t * u[2], -t * dot(u, eye)],
            [-a * f[0], -a * f[1], -a * f[2], a * dot(f, eye) + b],
            [f[0], f[1], f[2], -dot(f, eye)],
        ];
        let mut view_proj = [[0f32; 4]; 4];
        for (c, col) in view_proj.iter_mut().enumerate() {
            for (r, v) in col.iter_mut().enumerate() {
                *v = rows[r][c] as f32;
            }
        }
        Frame { view_proj, forward: f.map(|c| c as f32), width, height }
    }

    fn clip(&self, p: [f32; 3]) -> [f32; 4] {
        let m = &self.view_proj;
        [0, 1, 2, 3].map(|r| m[0][r] * p[0] + m[1][r] * p[1] + m[2][r] * p[2] + m[3][r])
    }
}

/// Each triangle's corners with its unit face normal: 6 floats a vertex.
fn vertex_stream(positions: &[[f32; 3]], triangles: &[[u32; 3]]) -> Vec<f32> {
    let mut out = Vec::with_capacity(triangles.len() * 18);
    for t in triangles {
        let [a, b, c] = t.map(|v| positions[v as usize].map(|x| x as f64));
        let n = unit(cross(sub(b, a), sub(c, a))).map(|x| x as f32);
        for p in [a, b, c] {
            out.extend(p.map(|x| x as f32));
            out.extend(n);
        }
    }
    out
}

fn shade(n: [f32; 3], forward: [f32; 3]) -> [u8; 3] {
    let s = 0.2 + 0.8 * (n[0] * forward[0] + n[1] * forward[1] + n[2] * forward[2]).abs();
    BASE.map(|c| (c * s * 255.0 + 0.5).clamp(0.0, 255.0) as u8)
}

/// The CPU twin: RGB8, rows from the top.
pub fn render_cpu(positions: &[[f32; 3]], triangles: &[[u32; 3]], frame: &Frame) -> Vec<u8> {
    let (w, h) = (frame.width as usize, frame.height as usize);
    let mut rgb: Vec<u8> = BACKGROUND.iter().copied().cycle().take(w * h * 3).collect();
    let mut depth = vec![1.0f32; w * h];
    let stream = vertex_stream(positions, triangles);
    for tri in stream.chunks_exact(18) {
        let corner = |k: usize| [tri[6 * k], tri[6 * k + 1], tri[6 * k + 2]];
        let clip = [0, 1, 2].map(|k| frame.clip(corner(k)));
        // Triangles crossing the near plane are left out (the GPU clips
        // them; a viewer inside the mesh sees the difference only there).
        if clip.iter().any(|c| c[3] <= 1e-9 || c[2] < 0.0) {
            continue;
        }
        let screen = clip.map(|c| [(c[0] / c[3] * 0.5 + 0.5) * w as f32, (0.5 - c[1] / c[3] * 0.5) * h as f32, c[2] / c[3]]);
        let color = shade([tri[3], tri[4], tri[5]], frame.forward);
        let area = (screen[1][0] - screen[0][0]) * (screen[2][1] - screen[0][1]) - (screen[2][0] - screen[0][0]) * (screen[1][1] - screen[0][1]);
        if area.abs() < 1e-12 {
            continue;
        }
        let (x0, x1) = (screen.iter().map(|s| s[0]).fold(f32::INFINITY, f32::min).floor().max(0.0) as usize, screen.iter().map(|s| s[0]).fold(f32::NEG_INFINITY, f32::max).ceil().min(w as f32) as usize);
        let (y0, y1) = (screen.iter().map(|s| s[1]).fold(f32::INFINITY, f32::min).floor().max(0.0) as usize, screen.iter().map(|s| s[1]).fold(f32::NEG_INFINITY, f32::max).ceil().min(h as f32) as usize);
        for y in y0..y1 {
            for x in x0..x1 {
                let (px, py) = (x as f32 + 0.5, y as f32 + 0.5);
                let e = |a: [f32; 3], b: [f32; 3]| (b[0] - a[0]) * (py - a[1]) - (b[1] - a[1]) * (px - a[0]);
                let (w0, w1, w2) = (e(screen[1], screen[2]) / area, e(screen[2], screen[0]) / area, e(screen[0], screen[1]) / area);
                if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                    continue;
                }
                let z = w0 * screen[0][2] + w1 * screen[1][2] + w2 * screen[2][2];
                let i = y * w + x;
                if z < depth[i] && z <= 1.0 {
                    depth[i] = z;
                    rgb[3 * i..3 * i + 3].copy_from_slice(&color);
                }
            }
        }
    }
    rgb
}

/// Draws meshes into an offscreen image; the pipeline is built once.
pub struct MeshRenderer {
    pipeline: wgpu::RenderPipeline,
}

const COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

impl MeshRenderer {
    pub fn new(ctx: &GpuContext) -> MeshRenderer {
        let module = ctx.device.create_shader_module(wgpu::ShaderModuleDescriptor { label: Some("render_mesh"), source: wgpu::ShaderSource::Wgsl(include_str!("../../shaders/render_mesh.wgsl").into()) });
        let attributes = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3];
        let pipeline = ctx.device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("render_mesh"),
            layout: None,
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vs"),
                compilation_options: Default::default(),
                buffers: &[Some(wgpu::VertexBufferLayout { array_stride: 24, step_mode: wgpu::VertexStepMode::Vertex, attributes: &attributes })],
            },
            primitive: wgpu::PrimitiveState { cull_mode: None, ..Default::default() },
            depth_stencil: Some(wgpu::DepthStencilState {
                format: DEPTH_FORMAT,
                depth_write_enabled: Some(true),
                depth_compare: Some(wgpu::CompareFunction::Less),
                stencil: Default::default(),
                bias: Default::default(),
            }),
            multisample: Default::default(),
            fragment: Some(wgpu::FragmentState {
                module: &module,
                entry_point: Some("fs"),
                compilation_options: Default::default(),
                targets: &[Some(wgpu::ColorTargetState { format: COLOR_FORMAT, blend: None, write_mask: wgpu::ColorWrites::ALL })],
            }),
            multiview_mask: None,
            cache: None,
        });
        MeshRenderer { pipeline }
    }

    /// RGB8, rows from the top.
    pub fn render(&self, ctx: &GpuContext, positions: &[[f32; 3]], triangles: &[[u32; 3]], frame: &Frame) -> Result<Vec<u8>, GpuError> {
        use wgpu::util::DeviceExt;
        let dev = &ctx.device;
        let (w, h) = (frame.width.max(1), frame.height.max(1));
        let stream = vertex_stream(positions, triangles);
        let vertices = dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("render vertices"),
            contents: if stream.is_empty() { &[0u8; 24] } else { bytemuck::cast_slice(&stream) },
            usage: wgpu::BufferUsages::VERTEX,
        });
        let mut uniform = Vec::with_capacity(20);
        uniform.extend(frame.view_proj.iter().flatten());
        uniform.extend(frame.forward);
        uniform.push(0.0);
        let frame_buf = crate::device::uniform_buffer(ctx, "render frame", bytemuck::cast_slice(&uniform));
        let extent = wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 };
        let target = |format, usage, label| dev.create_texture(&wgpu::TextureDescriptor { label: Some(label), size: extent, mip_level_count: 1, sample_count: 1, dimension: wgpu::TextureDimension::D2, format, usage, view_formats: &[] });
        let color = target(COLOR_FORMAT, wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC, "render color");
        let depth = target(DEPTH_FORMAT, wgpu::TextureUsages::RENDER_ATTACHMENT, "render depth");
        let (color_view, depth_view) = (color.create_view(&Default::default()), depth.create_view(&Default::default()));
        let bind = dev.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("render"),
            layout: &self.pipeline.get_bind_group_layout(0),
            entries: &[wgpu::BindGroupEntry { binding: 0, resource: frame_buf.as_entire_binding() }],
        });
        let row = (4 * w).div_ceil(256) * 256;
        let staging = dev.create_buffer(&wgpu::BufferDescriptor { label: Some("render readback"), size: (row * h) as u64, usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST, mapped_at_creation: false });
        let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("render") });
        {
            let bg = BACKGROUND.map(|c| c as f64 / 255.0);
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("render"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &color_view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations { load: wgpu::LoadOp::Clear(wgpu::Color { r: bg[0], g: bg[1], b: bg[2], a: 1.0 }), store: wgpu::StoreOp::Store },
                })],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &depth_view,
                    depth_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Clear(1.0), store: wgpu::StoreOp::Store }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_pipeline(&self.pipeline);
            pass.set_bind_group(0, &bind, &[]);
            pass.set_vertex_buffer(0, vertices.slice(..));
            pass.draw(0..(stream.len() / 6) as u32, 0..1);
        }
        enc.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo { texture: &color, mip_level: 0, origin: wgpu::Origin3d::ZERO, aspect: wgpu::TextureAspect::All },
            wgpu::TexelCopyBufferInfo { buffer: &staging, layout: wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(row), rows_per_image: Some(h) } },
            extent,
        );
        ctx.queue.submit([enc.finish()]);
        let bytes = crate::device::read_back_bytes(ctx, &staging)?;
        let mut rgb = Vec::with_capacity((w * h * 3) as usize);
        for y in 0..h as usize {
            for px in bytes[y * row as usize..][..4 * w as usize].chunks_exact(4) {
                rgb.extend_from_slice(&px[..3]);
            }
        }
        Ok(rgb)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A unit cube centred on the origin, 12 triangles.
    fn cube() -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
        let p: Vec<[f32; 3]> = (0..8).map(|i| [(i & 1) as f32 - 0.5, ((i >> 1) & 1) as f32 - 0.5, ((i >> 2) & 1) as f32 - 0.5]).collect();
        let quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]];
        let t = quads.iter().flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]).collect();
        (p, t)
    }

    fn frame() -> Frame {
        Frame::look_at([1.6, 1.2, 2.0], [0.0, 0.0, 0.0], 45.0, 96, 64, 0.5, 10.0)
    }

    #[test]
    fn cpu_twin_draws_the_cube_in_the_middle_on_the_background() {
        let (p, t) = cube();
        let f = frame();
        let img = render_cpu(&p, &t, &f);
        let at = |x: usize, y: usize| &img[3 * (y * 96 + x)..3 * (y * 96 + x) + 3];
        assert_eq!(at(0, 0), BACKGROUND);
        assert_eq!(at(95, 63), BACKGROUND);
        assert_ne!(at(48, 32), BACKGROUND, "the cube covers the centre");
        // Three faces are seen, each flat: three distinct shades.
        let mut shades: Vec<[u8; 3]> = img.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).filter(|c| *c != BACKGROUND).collect();
        shades.sort_unstable();
        shades.dedup();
        assert_eq!(shades.len(), 3, "{shades:?}");
    }

    /// The GPU kernel against its CPU twin (skipped without an adapter):
    /// the same pixels, up to rasterization at triangle edges.
    #[test]
    fn gpu_matches_the_cpu_twin() {
        let Ok(ctx) = GpuContext::new() else {
            eprintln!("no GPU adapter: skipped");
            return;
        };
        let (p, t) = cube();
        let f = frame();
        let gpu = MeshRenderer::new(&ctx).render(&ctx, &p, &t, &f).unwrap();
        let cpu = render_cpu(&p, &t, &f);
        assert_eq!(gpu.len(), cpu.len());
        let off = gpu.chunks_exact(3).zip(cpu.chunks_exact(3)).filter(|(a, b)| a.iter().zip(b.iter()).any(|(x, y)| x.abs_diff(*y) > 2)).count();
        assert!(off * 100 <= 96 * 64, "{off} of {} pixels differ", 96 * 64);
    }
}
