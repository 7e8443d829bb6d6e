//! `jnd bench perceptual`: the perceptual collapse test against geometric
//! simplification (issue 4's benchmark), three tables:
//!
//! 1. test throughput — 100 000 random comparisons (two per collapse) on the
//!    CPU twin (ranked terms, the path simplification takes, and every term,
//!    as the kernel) and on the GPU kernel when an adapter opens (llvmpipe
//!    counts, labelled);
//! 2. per input (stanford-bunny when present, generated noisy scans of
//!    `--sizes`): geometric and perceptual simplification time to the
//!    coarsest base (the faster of two runs each, alternating), their
//!    ratio, collapse tests and comparisons, and the comparisons per second
//!    inside simplification;
//! 3. on the bunny, for viewers at 1, 3 and 10 diagonals: triangles a viewer
//!    needs (`extract --distance`) with diffuse, glossy, textured (low-
//!    and high-frequency colours, as global masking sees them) and g-BRDF
//!    (the generated bundle, planar uv, four tiles across) materials,
//!    against geometric-only at the error that maps to the same distance
//!    (1/30° rule), and each level's rendered difference from the input
//!    (flat-shaded CPU renders, 512², 30° field of view: mean |ΔRGB| over
//!    the object's pixels and the share of pixels differing by more than 8),
//!    and the geometric-only triangles whose render differs as much
//!    (`equal_difference`, from 32 finer geometric levels per distance).

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use anyhow::Result;
use serde_json::{json, Value};

use jnd_mesh::perceptual::frame::{normalize, Look};
use jnd_mesh::perceptual::gbrdf::GBrdfMaterials;
use jnd_mesh::perceptual::global_masking::{global_masking, SurfaceColour};
use jnd_mesh::perceptual::reflectance::{Material, Shading};
use jnd_mesh::perceptual::{CollapseLooks, PerceptualModel, PerceptualSettings};
use jnd_mesh::simplify::SimplifyOptions;
use jnd_storage::jpm::JpmReader;

use crate::bench::{machine, print_table, BenchArgs};
use crate::config::Config;
use crate::rss::{peak_rss_bytes, reset_peak_rss};

const DIFFUSE: Material = Material { base_colour: [0.6; 3], metallic: 0.0, roughness: 1.0, anisotropy: 0.0 };
const GLOSSY: Material = Material { base_colour: [0.9; 3], metallic: 1.0, roughness: 0.15, anisotropy: 0.0 };

/// The config's perceptual settings with `material`.
fn settings(cfg: &Config, material: Material) -> PerceptualSettings {
    cfg.perceptual_settings(vec![material])
}

/// SplitMix64 in [0, 1).
fn rng(state: &mut u64) -> f64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
}

fn throughput(cfg: &Config) -> (String, Value) {
    let mut s = 11u64;
    let look = |s: &mut u64, base: [f64; 3]| {
        let n = normalize([base[0] + 0.05 * (rng(s) - 0.5), base[1] + 0.05 * (rng(s) - 0.5), base[2]]);
        let k = 10f64.powf(2.0 * rng(s) - 1.0);
        Look { normal: n, kappa_lo: k * rng(s), kappa_hi: k, torsion: 0.5 * k * rng(s), colour: [0.5 + 0.1 * rng(s) as f32; 3], material: 0 }
    };
    let collapses: Vec<CollapseLooks> = (0..50_000)
        .map(|_| {
            let base = normalize([rng(&mut s) - 0.5, rng(&mut s) - 0.5, 1.0]);
            CollapseLooks { source: 0, target: 0, original: look(&mut s, base), previous: look(&mut s, base), new: look(&mut s, base), radius: 10f64.powf(-3.0 * rng(&mut s)) }
        })
        .collect();
    let cpu = PerceptualModel::new(settings(cfg, DIFFUSE), Vec::new(), None);
    let comparisons: Vec<_> = collapses.iter().flat_map(|c| cpu.comparisons_of(c)).collect();
    cpu.distances_cpu(&comparisons[..2]); // spectra computed outside the timing
    let time = |f: &dyn Fn() -> Vec<f32>| {
        let t = Instant::now();
        let d = f();
        (t.elapsed().as_secs_f64(), d)
    };
    let (ranked_s, ranked) = time(&|| cpu.distances_cpu(&comparisons));
    let (all_s, _) = time(&|| cpu.distances_cpu_all_terms(&comparisons));
    let n = comparisons.len() as f64;
    let mut table = format!("{:<44} {:>12} {:>14}\n", "path (random comparisons)", "seconds", "tests/s");
    table += &format!("{:<44} {:>12.3} {:>14.0}\n", "CPU twin, ranked terms (simplify's path)", ranked_s, n / ranked_s);
    table += &format!("{:<44} {:>12.3} {:>14.0}\n", "CPU twin, every term (as the kernel)", all_s, n / all_s);
    let mut rows = vec![json!({"path": "cpu_ranked", "comparisons": n, "seconds": ranked_s}), json!({"path": "cpu_all_terms", "comparisons": n, "seconds": all_s})];
    match jnd_gpu::GpuContext::new() {
        Ok(ctx) => {
            let device = ctx.describe();
            let gpu = PerceptualModel::new(settings(cfg, DIFFUSE), Vec::new(), Some(ctx));
            let _ = gpu.distances_gpu(&comparisons[..64]);
            let t = Instant::now();
            match gpu.distances_gpu(&comparisons) {
                Some(Ok(d)) => {
                    let s = t.elapsed().as_secs_f64();
                    let worst = d.iter().zip(&ranked).map(|(a, b)| ((a - b).abs() / b.abs().max(1e-6)) as f64).fold(0.0, f64::max);
                    table += &format!("{:<44} {:>12.3} {:>14.0}   worst relative difference to the CPU {worst:.1e}\n", "GPU kernel", s, n / s);
                    table += &format!("  (on {device})\n");
                    rows.push(json!({"path": "gpu", "device": device, "comparisons": n, "seconds": s, "worst_relative_difference": worst}));
                }
                Some(Err(e)) => table += &format!("GPU kernel on {device}: {e}\n"),
                None => {}
            }
        }
        Err(e) => table += &format!("GPU kernel: no adapter ({e})\n"),
    }
    (table, json!(rows))
}

fn simplify_once(cfg: &Config, pos: &[[f32; 3]], tris: &[[u32; 3]], model: Option<&PerceptualModel>, out: &Path) -> Result<f64> {
    let bbox = jnd_storage::store::bbox_of(pos.iter().copied());
    let t = Instant::now();
    let opts = SimplifyOptions { visual: model, double_buffered: cfg.perceptual.double_buffer, ..Default::default() };
    crate::cmd_pm::simplify_to_jpm(pos, tris, bbox, &opts, None, out, None)?;
    Ok(t.elapsed().as_secs_f64())
}

/// Geometric and perceptual simplification of one mesh, each run twice,
/// alternating, and the faster run of each kept (the machines are shared
/// and their speed drifts); counts are of one perceptual run.
fn timing(cfg: &Config, name: &str, pos: &[[f32; 3]], tris: &[[u32; 3]], work: &Path) -> Result<Value> {
    eprintln!("bench: {name}: geometric and perceptual simplification of {} triangles, twice each …", tris.len());
    let mut model = PerceptualModel::new(settings(cfg, DIFFUSE), Vec::new(), None);
    let t = Instant::now();
    if cfg.perceptual.masking_views > 0 {
        model.set_masking(global_masking(pos, tris, SurfaceColour::White, Shading::MetallicRoughness(&DIFFUSE), cfg.perceptual.peak_luminance, cfg.perceptual.masking_views, cfg.perceptual.masking_resolution));
    }
    let masking = t.elapsed().as_secs_f64();
    let (mut geometric, mut perceptual) = (f64::INFINITY, f64::INFINITY);
    let (mut g_rss, mut p_rss, mut counts) = (0, 0, None);
    for _ in 0..2 {
        reset_peak_rss();
        geometric = geometric.min(simplify_once(cfg, pos, tris, None, &work.join("g.jpm"))?);
        g_rss = g_rss.max(peak_rss_bytes());
        reset_peak_rss();
        perceptual = perceptual.min(simplify_once(cfg, pos, tris, Some(&model), &work.join("p.jpm"))? + masking);
        p_rss = p_rss.max(peak_rss_bytes());
        counts.get_or_insert(model.counts());
    }
    let c = counts.unwrap_or_else(|| model.counts());
    Ok(json!({
        "input": name, "triangles": tris.len(), "geometric_seconds": geometric, "perceptual_seconds": perceptual,
        "masking_seconds": masking, "ratio": perceptual / geometric, "collapse_tests": c.collapses, "comparisons": c.comparisons,
        "test_seconds": c.seconds, "geometric_peak_rss_bytes": g_rss, "perceptual_peak_rss_bytes": p_rss,
    }))
}

/// Flat-shaded render of a mesh seen from `d` along +z.
fn render(pos: &[[f32; 3]], tris: &[[u32; 3]], centre: [f64; 3], d: f64) -> Vec<u8> {
    let eye = [centre[0], centre[1], centre[2] + d];
    let frame = jnd_gpu::render::Frame::look_at(eye, centre, 30.0, 512, 512, d * 0.01, d * 10.0);
    jnd_gpu::render::render_cpu(pos, tris, &frame)
}

/// Mean |ΔRGB| over pixels either image covers, and the share differing by more than 8.
fn difference(a: &[u8], b: &[u8], background: &[u8]) -> (f64, f64) {
    let (mut sum, mut n, mut over) = (0f64, 0usize, 0usize);
    for ((pa, pb), bg) in a.chunks(3).zip(b.chunks(3)).zip(background.chunks(3)) {
        if pa == bg && pb == bg {
            continue;
        }
        let d = pa.iter().zip(pb).map(|(x, y)| (*x as f64 - *y as f64).abs()).sum::<f64>() / 3.0;
        sum += d;
        n += 1;
        over += usize::from(d > 8.0);
    }
    (sum / n.max(1) as f64, over as f64 / n.max(1) as f64)
}

/// Triangles at mean |ΔRGB| `want` on a curve of (triangles, mean |ΔRGB|)
/// levels, coarse to fine (the difference falling to 0 at the input):
/// linear between the two levels around it; the coarsest level's count
/// when even it differs by no more.
fn equal_difference(curve: &[(usize, f64)], want: f64) -> f64 {
    match curve.windows(2).find(|w| w[0].1 > want && w[1].1 <= want) {
        Some(w) => {
            let ((t0, d0), (t1, d1)) = (w[0], w[1]);
            t0 as f64 + (t1 as f64 - t0 as f64) * (d0 - want) / (d0 - d1)
        }
        None => curve.first().map_or(0.0, |c| c.0 as f64),
    }
}

fn materials(cfg: &Config, pos: &[[f32; 3]], tris: &[[u32; 3]], work: &Path) -> Result<(String, Vec<Value>)> {
    let bbox = jnd_storage::store::bbox_of(pos.iter().copied());
    let diag = jnd_storage::store::bbox_diagonal(bbox);
    let centre = [0, 1, 2].map(|k| (bbox[0][k] + bbox[1][k]) as f64 / 2.0);
    let lo = bbox[0];
    let extent = (0..3).map(|k| bbox[1][k] - bbox[0][k]).fold(0f32, f32::max).max(1e-30);
    // Low frequency: a gradient over the object; high: a checkerboard of 1/40 of it.
    let smooth: Vec<[f32; 3]> = pos.iter().map(|p| [0.3 + 0.4 * (p[0] - lo[0]) / extent; 3]).collect();
    let busy: Vec<[f32; 3]> = pos.iter().map(|p| if ((((p[0] - lo[0]) / extent) * 40.0) as i32 + (((p[1] - lo[1]) / extent) * 40.0) as i32) % 2 == 0 { [0.15; 3] } else { [0.85; 3] }).collect();
    let p = &cfg.perceptual;
    let variants: Vec<(&str, Material, Option<&[[f32; 3]]>)> = vec![("diffuse", DIFFUSE, None), ("glossy", GLOSSY, None), ("textured, low frequency", DIFFUSE, Some(&smooth)), ("textured, high frequency", DIFFUSE, Some(&busy))];
    let distances = [1.0, 3.0, 10.0];
    let original: Vec<Vec<u8>> = distances.iter().map(|&k| render(pos, tris, centre, k * diag)).collect();
    let background = render(&[], &[], centre, diag);
    let mut rows = Vec::new();
    let level_at = |file: &Path, wanted: &dyn Fn(&jnd_storage::jpm::Split) -> bool| -> Result<(Vec<[f32; 3]>, Vec<[u32; 3]>)> {
        let bytes = std::fs::read(file)?;
        let reader = JpmReader::new(&bytes)?;
        let pm = reader.read_all()?;
        let want: Vec<u32> = pm.splits.iter().enumerate().filter(|(_, s)| wanted(s)).map(|(j, _)| j as u32).collect();
        let (level, _) = crate::cmd_pm::closed_level(&reader, &pm, want)?;
        Ok((level.positions, level.triangles))
    };
    let measure = |label: &str, file: &Path, rows: &mut Vec<Value>, by_error: bool| -> Result<()> {
        for (i, &k) in distances.iter().enumerate() {
            let d = k * diag;
            let e = d * jnd_mesh::progressive::JND_ANGLE_DEG.to_radians().tan();
            let (lp, lt) = if by_error { level_at(file, &|s| s.error as f64 > e)? } else { level_at(file, &|s| s.split_distance as f64 >= d)? };
            let (mean, share) = difference(&original[i], &render(&lp, &lt, centre, d), &background);
            rows.push(json!({"material": label, "diagonals": k, "distance": d, "triangles": lt.len(), "image_mean_abs_difference": mean, "image_share_over_8": share}));
        }
        Ok(())
    };
    for (label, mat, colours) in &variants {
        eprintln!("bench: bunny, {label} …");
        let mut model = PerceptualModel::new(settings(cfg, *mat), Vec::new(), None);
        if p.masking_views > 0 {
            model.set_masking(global_masking(pos, tris, colours.map_or(SurfaceColour::White, SurfaceColour::PerVertex), Shading::MetallicRoughness(mat), p.peak_luminance, p.masking_views, p.masking_resolution));
        }
        let file = work.join("m.jpm");
        simplify_once(cfg, pos, tris, Some(&model), &file)?;
        measure(label, &file, &mut rows, false)?;
    }
    // The generated g-BRDF (glossy lacquer tiles in grooves of felt, as
    // `jnd gen btf` renders it), four tiles across the object's x–y extent.
    eprintln!("bench: bunny, g-BRDF …");
    let g = GBrdfMaterials::from_bundle(&jnd_material::synthetic::synthetic_gbrdf(64, 64, 1), 4.0);
    let uv: Vec<[f32; 2]> = pos.iter().map(|p| [(p[0] - lo[0]) / extent, (p[1] - lo[1]) / extent]).collect();
    let (vertex_material, tint): (Vec<u32>, Vec<[f32; 3]>) = uv.iter().map(|&c| g.at(c)).unzip();
    let corner_uv: Vec<[[f32; 2]; 3]> = tris.iter().map(|t| t.map(|v| uv[v as usize].map(|x| x * g.uv_scale as f32))).collect();
    let mut model = PerceptualModel::new(PerceptualSettings { gbrdf: Some(Arc::new(g.clone())), ..settings(cfg, DIFFUSE) }, vertex_material, None);
    model.set_tint(tint);
    if p.masking_views > 0 {
        let white = vec![[1.0f32; 3]; pos.len()];
        let textures = [Some(g.diffuse_texture())];
        let colour = SurfaceColour::Textured { uv: &corner_uv, material: None, textures: &textures, tint: &white };
        model.set_masking(global_masking(pos, tris, colour, model.shading(g.most_common()), p.peak_luminance, p.masking_views, p.masking_resolution));
    }
    let file = work.join("m.jpm");
    simplify_once(cfg, pos, tris, Some(&model), &file)?;
    measure("g-BRDF (generated lacquer and felt)", &file, &mut rows, false)?;
    let file = work.join("g.jpm");
    simplify_once(cfg, pos, tris, None, &file)?;
    measure("geometric only (error = D·tan 1/30°)", &file, &mut rows, true)?;
    // Geometric-only levels at errors from D·tan 1/30° down by steps of
    // 2^¼ (to 1/256 of it) and the input, rendered at each D: for every
    // row, the geometric triangles whose image differs as much as the
    // row's (its mean |ΔRGB|), interpolated between the two levels around
    // it, and the row's triangles over those.
    const LEVELS: usize = 32;
    eprintln!("bench: bunny, geometric levels at matched image difference …");
    let mut curves: Vec<Vec<(usize, f64)>> = Vec::new();
    for (i, &k) in distances.iter().enumerate() {
        let e_d = k * diag * jnd_mesh::progressive::JND_ANGLE_DEG.to_radians().tan();
        let mut curve = Vec::new();
        for step in 0..=LEVELS {
            // The last: every split, the input itself.
            let e = if step == LEVELS { -1.0 } else { e_d * 0.5f64.powf(step as f64 / 4.0) };
            let (lp, lt) = level_at(&file, &|s| s.error as f64 > e)?;
            curve.push((lt.len(), difference(&original[i], &render(&lp, &lt, centre, k * diag), &background).0));
        }
        curves.push(curve);
    }
    for r in rows.iter_mut() {
        let i = distances.iter().position(|&k| Some(k) == r["diagonals"].as_f64()).unwrap_or(0);
        let want = r["image_mean_abs_difference"].as_f64().unwrap_or(0.0);
        let matched = equal_difference(&curves[i], want);
        r["geometric_triangles_at_equal_difference"] = json!(matched.round());
        r["triangles_over_matched_geometric"] = json!(r["triangles"].as_f64().unwrap_or(0.0) / matched.max(1.0));
    }
    let mut table = format!("{:<40} {:>10} {:>10} {:>12} {:>14} {:>14} {:>7}\n", "bunny, viewer at D", "diagonals", "triangles", "mean |ΔRGB|", "pixels Δ > 8", "geom. at = Δ", "ratio");
    for r in &rows {
        let matched = r["geometric_triangles_at_equal_difference"].as_f64().unwrap_or(0.0);
        let ratio = r["triangles_over_matched_geometric"].as_f64().unwrap_or(0.0);
        table += &format!(
            "{:<40} {:>10} {:>10} {:>12.2} {:>13.1}% {:>14.0} {:>7.2}\n",
            r["material"].as_str().unwrap_or(""), r["diagonals"].as_f64().unwrap_or(0.0), r["triangles"].as_u64().unwrap_or(0), r["image_mean_abs_difference"].as_f64().unwrap_or(0.0), 100.0 * r["image_share_over_8"].as_f64().unwrap_or(0.0), matched, ratio
        );
    }
    Ok((table, rows))
}

pub fn run(a: &BenchArgs, cfg: &Config, inputs: &[(std::path::PathBuf, String)], work: &Path, budget: u64) -> Result<Value> {
    let (t1, throughput_rows) = throughput(cfg);
    let mut timings = Vec::new();
    let mut bunny: Option<(Vec<[f32; 3]>, Vec<[u32; 3]>)> = None;
    for (path, name) in inputs.iter().filter(|(_, n)| n.starts_with("stanford-bunny")) {
        let store_dir = work.join("input.store");
        jnd_storage::import_mesh(path, &store_dir, budget)?;
        let s = jnd_storage::MeshStore::open(&store_dir)?;
        let (pos, tris) = (s.positions().to_vec(), s.triangles().to_vec());
        drop(s);
        let _ = std::fs::remove_dir_all(&store_dir);
        timings.push(timing(cfg, name, &pos, &tris, work)?);
        bunny = Some((pos, tris));
    }
    for &n in a.sizes.as_deref().unwrap_or(&[1_000_000]) {
        let m = jnd_mesh::generate::noisy_scan(n);
        timings.push(timing(cfg, &format!("noisy-scan {}", m.triangles.len()), &m.positions, &m.triangles, work)?);
    }
    let mut table = format!("jnd bench perceptual — {} — sampling {:?}, SH degree {}, {} masking views of {}²\n\n", machine(), cfg.perceptual.sampling, cfg.perceptual.sh_degree, cfg.perceptual.masking_views, cfg.perceptual.masking_resolution);
    table += &t1;
    table += &format!("\n{:<24} {:>10} {:>11} {:>12} {:>7} {:>12} {:>12} {:>14}\n", "input", "triangles", "geometric s", "perceptual s", "ratio", "tests", "comparisons", "comparisons/s");
    for r in &timings {
        let f = |k: &str| r[k].as_f64().unwrap_or(0.0);
        table += &format!(
            "{:<24} {:>10} {:>11.2} {:>12.2} {:>7.1} {:>12} {:>12} {:>14.0}\n",
            r["input"].as_str().unwrap_or(""), r["triangles"].as_u64().unwrap_or(0), f("geometric_seconds"), f("perceptual_seconds"), f("ratio"), r["collapse_tests"].as_u64().unwrap_or(0), r["comparisons"].as_u64().unwrap_or(0), f("comparisons") / f("test_seconds").max(1e-9)
        );
    }
    let mut material_rows = Vec::new();
    if let Some((pos, tris)) = &bunny {
        let (t3, rows) = materials(cfg, pos, tris, work)?;
        table += "\n";
        table += &t3;
        material_rows = rows;
    }
    print_table(a.json, &table);
    Ok(json!({"machine": machine(), "throughput": throughput_rows, "timing": timings, "materials": material_rows}))
}

#[cfg(test)]
mod tests {
    use super::equal_difference;

    #[test]
    fn equal_difference_interpolates_between_the_levels_around_it() {
        let curve = [(100, 4.0), (200, 2.0), (300, 0.0)];
        assert_eq!(equal_difference(&curve, 3.0), 150.0);
        assert_eq!(equal_difference(&curve, 2.0), 200.0);
        assert_eq!(equal_difference(&curve, 0.5), 275.0);
        // No coarser level to compare with: the coarsest.
        assert_eq!(equal_difference(&curve, 9.0), 100.0);
    }
}
