//! `jnd bench btf`: BTF decomposition time per stage, peak RSS, bundle
//! size and the error of the bundle (CIEDE2000 RMS in JND against the
//! input; depth, normal and cluster errors against the generated truth),
//! for BTFs rendered from the generated two-material bundle
//! (`jnd_material::synthetic`) at the requested sizes and sampling.

use std::time::Instant;

use anyhow::Result;
use serde_json::{json, Value};

use jnd_material::btf_data::BtfData;
use jnd_material::decompose::{decompose, rms_delta_e, DecomposeSettings};
use jnd_material::directions::bonn_angles;
use jnd_material::render::sobel_normals;
use jnd_material::render_gpu::Renderer;
use jnd_material::synthetic::{synthetic_gbrdf, RELIEF};
use jnd_storage::gbrdf_bundle::{write_bundle, GBrdf};

use crate::bench::machine;
use crate::rss::{peak_rss_bytes, reset_peak_rss};

fn dominant(g: &GBrdf, k: usize) -> usize {
    let m = g.materials();
    (0..m).max_by(|&a, &b| g.weights[k * m + a].total_cmp(&g.weights[k * m + b])).unwrap_or(0)
}

/// Share of texels whose found material's majority truth is their own.
fn cluster_accuracy(found: &GBrdf, truth: &GBrdf) -> f64 {
    let n = truth.texels();
    let mut votes = vec![vec![0usize; truth.materials()]; found.materials()];
    for k in 0..n {
        votes[dominant(found, k)][dominant(truth, k)] += 1;
    }
    let right: usize = votes.iter().map(|v| v.iter().copied().max().unwrap_or(0)).sum();
    right as f64 / n as f64
}

/// Seconds to render the BTF for `angles` on `r`, and the share of pixels
/// differing from `reference` by more than 1e-4 of their image's largest
/// value (as `material/tests/render_gpu.rs` counts them).
fn timed_render(r: &Renderer, angles: &[(f64, f64)], reference: &BtfData) -> Result<(f64, f64)> {
    let t = Instant::now();
    let btf = r.render_btf(angles)?;
    let s = t.elapsed().as_secs_f64();
    let (mut off, mut pixels) = (0usize, 0usize);
    for i in 0..reference.images() {
        let (a, b) = (btf.image(i), reference.image(i));
        let max = b.iter().copied().fold(0f32, f32::max);
        off += a.chunks(3).zip(b.chunks(3)).filter(|(p, q)| (0..3).any(|c| (p[c] - q[c]).abs() > 1e-4 * max)).count();
        pixels += b.len() / 3;
    }
    Ok((s, off as f64 / pixels.max(1) as f64))
}

pub fn run(sizes: &[(usize, usize)], max_thetas: &[f64], gpu_mode: jnd_gpu::GpuMode) -> Result<Value> {
    let work = tempfile::Builder::new().prefix("jnd-bench-btf-").tempdir()?;
    let mut rows = Vec::new();
    // As `jnd btf --gpu`: `auto` leaves out a software adapter (llvmpipe
    // renders slower than the CPU twin); `require` times whatever there is.
    let gpu = jnd_gpu::GpuContext::for_mode_hardware(gpu_mode)?;
    println!("jnd bench btf — {} — generated two-material BTF (2 texels of relief), all pairs of the Bonn directions up to θmax", machine());
    println!("rendering: CPU twin, and {}", gpu.as_ref().map_or("no hardware GPU adapter (gpu = \"require\" in the config times a software one too)".to_string(), |c| format!("the wgpu kernel on {}", c.describe())));
    println!();
    println!("{:>9} {:>6} {:>7} {:>9} {:>9} {:>9} {:>8} {:>8} {:>8} {:>8} {:>9} {:>9} {:>9} {:>10} {:>8} {:>8} {:>9} {:>9} {:>8} {:>7}", "texels", "θmax", "images", "render s", "GPU s", "GPU diff", "meso s", "fit s", "cluster", "mat s", "decomp s", "error s", "total s", "peak RSS", "bundle", "JND", "meso JND", "c_d JND", "depth %", "normal°");
    for &(w, h) in sizes {
        for &theta in max_thetas {
            let truth = synthetic_gbrdf(w as u32, h as u32, 11);
            let angles: Vec<(f64, f64)> = bonn_angles().into_iter().filter(|a| a.0 <= theta).collect();
            let t = Instant::now();
            let btf = Renderer::new(&truth, None)?.render_btf(&angles)?;
            let render_s = t.elapsed().as_secs_f64();
            reset_peak_rss();
            let t = Instant::now();
            let (g, report) = decompose(&btf, &DecomposeSettings::default(), truth.irradiance as f64, None, &|_| {})?;
            let total = t.elapsed().as_secs_f64();
            let rss = peak_rss_bytes();
            // After the decomposition, so that its images do not count in
            // the decomposition's peak RSS.
            let on_gpu = match &gpu {
                Some(ctx) => Some(timed_render(&Renderer::new(&truth, Some(ctx))?, &angles, &btf)?),
                None => None,
            };
            let (gpu_s, gpu_diff) = on_gpu.map_or(("-".to_string(), "-".to_string()), |(s, d)| (format!("{s:.2}"), format!("{:.3}%", 100.0 * d)));
            let dir = work.path().join(format!("b{w}x{h}_{theta}.gbrdf"));
            write_bundle(&dir, &g, &[])?;
            let bytes: u64 = std::fs::read_dir(&dir)?.filter_map(|e| e.ok()?.metadata().ok()).map(|m| m.len()).sum();
            // Depth against the truth (both below the top), normals likewise.
            let depth_rms = {
                let d = |gb: &GBrdf, k: usize| (gb.depth_range[1] - gb.height_at(k)) as f64;
                ((0..g.texels()).map(|k| (d(&g, k) - (RELIEF - truth.height_at(k)) as f64).powi(2)).sum::<f64>() / g.texels() as f64).sqrt()
            };
            let (nf, nt) = (sobel_normals(w, h, |k| g.height_at(k) as f64), sobel_normals(w, h, |k| truth.height_at(k) as f64));
            let mut errs: Vec<f64> = nf.iter().zip(&nt).map(|(a, b)| (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]).clamp(-1.0, 1.0).acos().to_degrees()).collect();
            errs.sort_by(f64::total_cmp);
            // Where the error comes from: the true materials over the found
            // depth (the meso-structure's share), and the found bundle with
            // the true c_d (what the diffuse fit leaves).
            let score = |b: &GBrdf| -> Result<f64> { Ok(rms_delta_e(&Renderer::new(b, None)?, &btf)?) };
            let meso_jnd = score(&GBrdf { depth: g.depth.clone(), depth_range: g.depth_range, ..truth.clone() })?;
            let true_cd_jnd = score(&GBrdf { diffuse: truth.diffuse.clone(), ..g.clone() })?;
            let stage = |name: &str| report.seconds.iter().find(|s| s.0 == name).map_or(0.0, |s| s.1);
            let accuracy = cluster_accuracy(&g, &truth);
            println!(
                "{:>9} {:>6.0} {:>7} {:>9.2} {:>9} {:>9} {:>8.1} {:>8.1} {:>7.1}% {:>8.1} {:>9.1} {:>9.1} {:>9.1} {:>7.0} MB {:>5.0} kB {:>8.2} {:>9.2} {:>9.2} {:>8.2} {:>7.2}",
                format!("{w}x{h}"), theta, btf.images(), render_s, gpu_s, gpu_diff, stage("meso-structure"), stage("texel fit"), 100.0 * accuracy, stage("material fit"), total - stage("error report"), stage("error report"), total,
                rss as f64 / 1e6, bytes as f64 / 1e3, report.rms_jnd, meso_jnd, true_cd_jnd, 100.0 * depth_rms / RELIEF as f64, errs[errs.len() / 2]
            );
            rows.push(json!({"width": w, "height": h, "max_theta": theta, "images": btf.images(), "render_seconds": render_s, "gpu_render": on_gpu.map(|(s, d)| json!({"seconds": s, "share_of_pixels_off": d})), "report": report, "meso_only_jnd": meso_jnd, "with_true_diffuse_jnd": true_cd_jnd, "seconds": total, "decomposition_seconds": total - stage("error report"), "peak_rss_bytes": rss, "bundle_bytes": bytes, "cluster_accuracy": accuracy, "depth_rms_percent": 100.0 * depth_rms / RELIEF as f64, "median_normal_error_deg": errs[errs.len() / 2]}));
        }
    }
    println!();
    println!("render s: the input BTF rendered by the CPU twin; GPU s: the same on the wgpu kernel; GPU diff: its pixels off the CPU twin's by more than 1e-4 of the image's largest value (the decomposition's error report renders on the CPU)");
    println!("meso JND: the true materials over the found depth; c_d JND: the found bundle with the true diffuse colours (what the rest of the error owes to c_d)");
    println!("cluster: share of texels in the right material (after matching); depth %: RMS of the depth below the top against the truth, in % of the relief; normal°: median error of the depth map's normals");
    Ok(json!({"rows": rows}))
}
