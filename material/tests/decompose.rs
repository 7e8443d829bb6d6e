//! Decomposition of generated BTFs against the bundle they came from.

use jnd_material::directions::bonn_angles;
use jnd_material::meso_structure::{meso_structure, MesoSettings};
use jnd_material::render::{render_btf, sobel_normals};
use jnd_material::synthetic::{synthetic_gbrdf, RELIEF};

#[test]
fn meso_structure_depth_and_normals_match_the_generated_relief() {
    let g = synthetic_gbrdf(64, 64, 3);
    let angles: Vec<(f64, f64)> = bonn_angles().into_iter().filter(|a| a.0 <= 45.0).collect();
    let btf = render_btf(&g, &angles);
    let m = meso_structure(&btf, &MesoSettings::default());
    let truth: Vec<f64> = (0..g.texels()).map(|k| (RELIEF - g.height_at(k)) as f64).collect();
    let rms = |d: &[f64]| (d.iter().zip(&truth).map(|(a, b)| (a - b).powi(2)).sum::<f64>() / truth.len() as f64).sqrt();
    let bias = m.depth.iter().zip(&truth).map(|(a, b)| a - b).sum::<f64>() / truth.len() as f64;
    let unbiased = (m.depth.iter().zip(&truth).map(|(a, b)| (a - b - bias).powi(2)).sum::<f64>() / truth.len() as f64).sqrt();
    eprintln!("mean depth error {bias:.3}, RMS without it {unbiased:.3}");
    let true_normals = sobel_normals(64, 64, |k| g.height_at(k) as f64);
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
