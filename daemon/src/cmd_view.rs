//! `jnd view SRC --eye x,y,z --target x,y,z`: refine a `.jpm` from a file
//! or a `jnd serve` URL for one camera, fetching only what it needs
//! (`jnd-client`), and report what was fetched; `-o` writes the refined
//! mesh, or with `.png` renders it (`jnd_gpu::render`: the wgpu kernel, or
//! its CPU twin without an adapter or with `--gpu off`).

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use serde_json::{json, Value};

#[derive(Args)]
pub struct ViewArgs {
    /// A .jpm path or an http:// URL (e.g. from `jnd serve`).
    pub source: String,
    /// Eye position, object units.
    #[arg(long, value_parser = parse_point, allow_hyphen_values = true)]
    pub eye: [f64; 3],
    /// The point looked at.
    #[arg(long, value_parser = parse_point, allow_hyphen_values = true)]
    pub target: [f64; 3],
    /// Vertical field of view, degrees.
    #[arg(long, default_value_t = 60.0)]
    pub fov: f64,
    /// Viewport WxH in pixels.
    #[arg(long, default_value = "1024x768", value_parser = crate::cmd_lightfield::parse_size)]
    pub size: (usize, usize),
    /// Write the refined mesh (.ply, .obj, .off or .glb), or render it (.png).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// A turntable of N frames about the vertical axis through the target,
    /// refining and coarsening between them; outputs get `_000`, `_001`, ….
    #[arg(long, default_value_t = 0)]
    pub orbit: usize,
    /// Rendering: auto, off (CPU) or require [default: gpu of the config].
    #[arg(long, value_parser = ["auto", "off", "require"])]
    pub gpu: Option<String>,
    #[arg(long)]
    pub json: bool,
}

/// `x,y,z` → three finite numbers.
pub fn parse_point(s: &str) -> Result<[f64; 3], String> {
    let v: Vec<f64> = s.split(',').map(|x| x.trim().parse::<f64>()).collect::<Result<_, _>>().map_err(|e| format!("{s}: {e}"))?;
    match v.as_slice() {
        [x, y, z] if v.iter().all(|c| c.is_finite()) => Ok([*x, *y, *z]),
        _ => Err(format!("{s}: expected three finite numbers x,y,z")),
    }
}

pub fn view(a: &ViewArgs, cfg: &crate::config::Config) -> Result<Value> {
    if !(a.fov > 0.0 && a.fov < 180.0) {
        anyhow::bail!("--fov must be between 0 and 180 degrees");
    }
    let mut lod = jnd_client::LodMesh::open(jnd_client::open_source(&a.source)?)?;
    let (total_pages, bbox) = (lod.reader().pages.len(), lod.reader().bbox);
    let (w, h) = (a.size.0 as u32, a.size.1 as u32);
    let png = a.output.as_ref().is_some_and(|o| o.extension().is_some_and(|e| e.eq_ignore_ascii_case("png")));
    // The device is opened once, for every frame.
    let gpu = if png { jnd_gpu::GpuContext::for_mode(jnd_gpu::GpuMode::parse(a.gpu.as_deref().unwrap_or(&cfg.gpu)).unwrap_or(jnd_gpu::GpuMode::Auto))? } else { None };
    let renderer = gpu.as_ref().map(|ctx| (ctx, jnd_gpu::render::MeshRenderer::new(ctx)));
    let rendered_by = if png { json!(gpu.as_ref().map_or("cpu".to_string(), |c| c.describe())) } else { Value::Null };
    let n = a.orbit.max(1);
    let mut frames = Vec::new();
    let mut last = None;
    for i in 0..n {
        // A turntable: the eye turns about the vertical (+y) axis through the target.
        let angle = std::f64::consts::TAU * i as f64 / n as f64;
        let rel = [0, 1, 2].map(|k| a.eye[k] - a.target[k]);
        let eye = [a.target[0] + rel[0] * angle.cos() + rel[2] * angle.sin(), a.eye[1], a.target[2] - rel[0] * angle.sin() + rel[2] * angle.cos()];
        // Back faces are culled from an eye outside the bounding box; from
        // inside it may be inside a closed surface, seeing only back faces.
        let outside = (0..3).any(|k| eye[k] < bbox[0][k] as f64 || eye[k] > bbox[1][k] as f64);
        let camera = jnd_client::Camera { cull_back_faces: outside, ..jnd_client::Camera::new(eye, a.target, a.fov, (w, h)) };
        let st = lod.refine(&camera)?;
        eprintln!(
            "{}{}: {} triangles after {} splits (+{} −{}); fetched {} of {} pages, {} of {} bytes in {} requests; refined in {:.3} s",
            a.source, if n > 1 { format!(" frame {i}") } else { String::new() },
            st.triangles, st.splits_applied_total, st.applied, st.undone, st.pages, total_pages, st.bytes_fetched, st.file_bytes, st.requests, st.refine_seconds
        );
        if let Some(out) = &a.output {
            let out = if n > 1 { numbered(out, i) } else { out.clone() };
            let (positions, triangles) = lod.mesh();
            if png {
                let t = std::time::Instant::now();
                let frame = frame_for(&positions, &camera, w, h);
                let rgb = match &renderer {
                    Some((ctx, r)) => r.render(ctx, &positions, &triangles, &frame)?,
                    None => jnd_gpu::render::render_cpu(&positions, &triangles, &frame),
                };
                jnd_storage::hdr_image::write_png_rgb8(&out, w, h, rgb)?;
                eprintln!("rendered {} triangles in {:.3} s → {}", triangles.len(), t.elapsed().as_secs_f64(), out.display());
            } else {
                crate::cmd::write_mesh_file(&out, &jnd_storage::ply::MeshArrays { positions: &positions, normals: None, uvs: None, colors: None, triangles: &triangles })?;
                eprintln!("wrote {}", out.display());
            }
        }
        frames.push(json!({"triangles": st.triangles, "applied": st.applied, "undone": st.undone, "pages_fetched": st.pages, "bytes_fetched": st.bytes_fetched, "refine_seconds": st.refine_seconds}));
        last = Some(st);
    }
    let st = last.expect("at least one frame");
    Ok(json!({
        "triangles": st.triangles,
        "splits_applied": st.splits_applied_total,
        "pages_fetched": st.pages,
        "pages": total_pages,
        "bytes_fetched": st.bytes_fetched,
        "file_bytes": st.file_bytes,
        "requests": st.requests,
        "refine_seconds": st.refine_seconds,
        "output": a.output,
        "rendered_by": rendered_by,
        "frames": if n > 1 { json!(frames) } else { Value::Null },
    }))
}

/// `out.png` → `out_007.png`.
fn numbered(out: &std::path::Path, i: usize) -> PathBuf {
    let stem = out.file_stem().and_then(|s| s.to_str()).unwrap_or("frame");
    let ext = out.extension().and_then(|e| e.to_str()).unwrap_or("png");
    out.with_file_name(format!("{stem}_{i:03}.{ext}"))
}

/// The render frame of a camera, its depth range fitted to the mesh.
fn frame_for(positions: &[[f32; 3]], camera: &jnd_client::Camera, w: u32, h: u32) -> jnd_gpu::render::Frame {
    let bbox = jnd_storage::store::bbox_of(positions.iter().copied());
    let c = [0, 1, 2].map(|k| (bbox[0][k] + bbox[1][k]) as f64 / 2.0);
    let r = (jnd_storage::store::bbox_diagonal(bbox) / 2.0).max(1e-9);
    let d = (0..3).map(|k| (camera.eye[k] - c[k]).powi(2)).sum::<f64>().sqrt();
    let (near, far) = ((d - r).max(r * 1e-3) * 0.99, (d + r) * 1.01);
    jnd_gpu::render::Frame::look_at(camera.eye, camera.target, camera.fov_deg, w, h, near, far)
}
