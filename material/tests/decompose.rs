//! Decomposition of generated BTFs against the bundle they came from: a
//! 64 × 64 two-material sample with 2 texels of relief, rendered for every
//! pair of the 37 Bonn directions up to θ = 45°.

use jnd_material::directions::bonn_angles;
use jnd_material::meso_structure::{meso_structure, MesoSettings};
use jnd_material::render::sobel_normals;
use jnd_material::render_gpu::Renderer;
use jnd_material::synthetic::{synthetic_gbrdf, RELIEF};

#[test]
fn meso_structure_depth_and_normals_match_the_generated_relief() {
    let sz = 64u32;
    let g = synthetic_gbrdf(sz, sz, 3);
    let angles: Vec<(f64, f64)> = bonn_angles().into_iter().filter(|a| a.0 <= 45.0).collect();
    let btf = Renderer::new(&g, None).unwrap().render_btf(&angles).unwrap();
    let m = meso_structure(&btf, &MesoSettings::default());
    let truth: Vec<f64> = (0..g.texels()).map(|k| (RELIEF - g.height_at(k)) as f64).collect();
    let rms = |d: &[f64]| (d.iter().zip(&truth).map(|(a, b)| (a - b).powi(2)).sum::<f64>() / truth.len() as f64).sqrt();
    let true_normals = sobel_normals(sz as usize, sz as usize, |k| g.height_at(k) as f64);
    let mut errors: Vec<f64> = m.normals.iter().zip(&true_normals).map(|(a, b)| (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]).clamp(-1.0, 1.0).acos().to_degrees()).collect();
    errors.sort_by(f64::total_cmp);
    let median = errors[errors.len() / 2];
    eprintln!(
        "{} pairs; depth RMS: graph cut {:.3}, fused {:.3} texels ({:.1} % of the relief); normals: median error {median:.2}°, 90th percentile {:.2}°",
        m.pairs_used, rms(&m.layered_depth), rms(&m.depth), 100.0 * rms(&m.depth) / RELIEF as f64, errors[errors.len() * 9 / 10]
    );
    assert!(rms(&m.depth) <= 0.05 * RELIEF as f64, "depth RMS {} texels against a relief of {RELIEF}", rms(&m.depth));
    assert!(median <= 5.0, "median normal error {median}°");
}

#[test]
fn a_generated_btf_decomposes_into_its_materials() {
    use jnd_material::decompose::{decompose, DecomposeSettings};
    let g = synthetic_gbrdf(64, 64, 5);
    let angles: Vec<(f64, f64)> = bonn_angles().into_iter().filter(|a| a.0 <= 45.0).collect();
    let btf = Renderer::new(&g, None).unwrap().render_btf(&angles).unwrap();
    let t = std::time::Instant::now();
    let (out, report) = decompose(&btf, &DecomposeSettings::default(), g.irradiance as f64, None, &|stage| eprintln!("{stage}")).unwrap();
    eprintln!("{:.1} s: {report:?}", t.elapsed().as_secs_f64());
    out.validate().unwrap();
    // Clusters: the best matching of found materials to the two true ones.
    let m = out.materials();
    let label = |gb: &jnd_storage::gbrdf_bundle::GBrdf, k: usize| (0..gb.materials()).max_by(|&a, &b| gb.weights[k * gb.materials() + a].total_cmp(&gb.weights[k * gb.materials() + b])).unwrap();
    let mut right = 0;
    for k in 0..g.texels() {
        // Majority true label among texels of this found label.
        let found = label(&out, k);
        let votes: Vec<usize> = (0..2).map(|t| (0..g.texels()).filter(|&q| label(&out, q) == found && label(&g, q) == t).count()).collect();
        let mapped = if votes[0] >= votes[1] { 0 } else { 1 };
        right += (mapped == label(&g, k)) as usize;
    }
    let share = right as f64 / g.texels() as f64;
    eprintln!("{m} materials; {:.1} % of texels in the right cluster; RMS ΔE00 {:.2} JND", 100.0 * share, report.rms_jnd);
    assert!(share >= 0.95, "{share}");
    // The goal: rendered against the input, at most 3 JND.
    assert!(report.rms_jnd <= 3.0, "{} JND", report.rms_jnd);
    // Orientations of the anisotropic material (true material 0, whose
    // tiles alternate at ±0.5 rad): within each found material, against the
    // truth up to that material's own constant turn (its frame is its own),
    // modulo a half turn (the lobe is symmetric under it).
    let half = std::f64::consts::PI;
    let mut deviations = Vec::new();
    for j in 0..m {
        let members: Vec<usize> = (0..g.texels()).filter(|&k| label(&out, k) == j && label(&g, k) == 0).collect();
        let (mut c, mut s) = (0.0, 0.0);
        for &k in &members {
            let d = 2.0 * (out.orientation[k] - g.orientation[k]) as f64;
            (c, s) = (c + d.cos(), s + d.sin());
        }
        let offset = s.atan2(c) / 2.0;
        deviations.extend(members.iter().map(|&k| ((out.orientation[k] - g.orientation[k]) as f64 - offset + half / 2.0).rem_euclid(half) - half / 2.0).map(|d| d.abs().to_degrees()));
    }
    deviations.sort_by(f64::total_cmp);
    let median = deviations[deviations.len() / 2];
    eprintln!("orientation of the anisotropic material: median error {median:.1}°, 90th percentile {:.1}°", deviations[deviations.len() * 9 / 10]);
    assert!(median <= 15.0, "median orientation error {median}° (the tiles differ by 57°)");
}

