//! The perceptual metric end to end in the collapse loop (issue: behaviour
//! tests): a uniformly coloured diffuse plane is limited by geometry only;
//! a sharp specular highlight resists simplification more than a diffuse
//! surface of the same shape; a high-frequency texture (global masking)
//! allows more collapses than a smooth one; a g-BRDF's glossy basis
//! material resists more than its broad one, and its diffuse colour is
//! seen where it changes. "More collapses at distance D"
//! is counted as the splits a viewer at D still needs (split distance ≥ D).

use std::sync::Arc;

use jnd_mesh::generate::{sphere, terrain, GeneratedMesh};
use jnd_material::synthetic::lobe_on;
use jnd_mesh::perceptual::gbrdf::{BasisMaterial, GBrdfMaterials};
use jnd_mesh::perceptual::global_masking::{global_masking, SurfaceColour};
use jnd_mesh::perceptual::reflectance::{Material, Shading};
use jnd_mesh::perceptual::{PerceptualModel, PerceptualSettings};
use jnd_mesh::simplify::{simplify, SimplifyOptions, SimplifyResult};

fn run(m: &GeneratedMesh, model: &PerceptualModel) -> SimplifyResult {
    let dir = tempfile::tempdir().unwrap();
    let bbox = jnd_storage::store::bbox_of(m.positions.iter().copied());
    simplify(&m.positions, &m.triangles, bbox, &SimplifyOptions { visual: Some(model), ..Default::default() }, None, dir.path()).unwrap()
}

fn model(material: Material) -> PerceptualModel {
    PerceptualModel::new(PerceptualSettings { materials: vec![material], ..Default::default() }, Vec::new(), None)
}

/// Splits a viewer at `d` still needs.
fn needed(r: &SimplifyResult, d: f64) -> usize {
    r.collapses.iter().filter(|c| c.distance >= d).count()
}

/// Of viewers at 0.5, 1, 2, 4 and 8 diagonals of the generated sphere,
/// how many need more splits of run `a` than of run `b`.
fn more_on_the_sphere(a: (&str, &SimplifyResult), b: (&str, &SimplifyResult)) -> usize {
    let diag = 2.0 * 3f64.sqrt();
    let mut more = 0;
    for d in [0.5, 1.0, 2.0, 4.0, 8.0].map(|x| x * diag) {
        let (na, nb) = (needed(a.1, d), needed(b.1, d));
        eprintln!("D = {d:.2}: {} {na} splits, {} {nb}", a.0, b.0);
        more += usize::from(na > nb);
    }
    more
}

const DIFFUSE: Material = Material { base_colour: [0.6; 3], metallic: 0.0, roughness: 1.0, anisotropy: 0.0 };
const GLOSSY: Material = Material { base_colour: [0.9; 3], metallic: 1.0, roughness: 0.15, anisotropy: 0.0 };

#[test]
fn a_uniform_diffuse_plane_is_limited_by_geometry_only() {
    let mut m = terrain(5_000);
    m.positions.iter_mut().for_each(|p| p[2] = 0.0);
    let model = model(DIFFUSE);
    let r = run(&m, &model);
    let k = model.distance_per_deviation();
    assert!(r.collapses.len() > 2_000, "{}", r.collapses.len());
    // Every split distance is the geometric bound of its (local) deviation.
    for c in r.collapses.iter() {
        assert!(c.distance <= k * c.error * (1.0 + 1e-6) + 1e-12, "visual distance {} beyond the geometric bound {}", c.distance, k * c.error);
    }
    assert!(model.counts().comparisons > 0, "the test ran");
}

#[test]
fn a_sharp_highlight_resists_simplification_more_than_a_diffuse_surface() {
    let m = sphere(8_000);
    let (diffuse, glossy) = (run(&m, &model(DIFFUSE)), run(&m, &model(GLOSSY)));
    assert!(more_on_the_sphere(("glossy", &glossy), ("diffuse", &diffuse)) >= 4, "the glossy surface needs more splits at most distances");
}

#[test]
fn a_high_frequency_texture_allows_more_collapses_than_a_smooth_one() {
    // A gently rolling square; its colours only appear in the renders that
    // give global masking (as a uv-mapped texture, which simplification
    // keeps), so both runs simplify the same geometry.
    let mut m = terrain(20_000);
    m.positions.iter_mut().for_each(|p| p[2] *= 0.3);
    let smooth: Vec<[f32; 3]> = m.positions.iter().map(|p| [0.3 + 0.4 * p[0]; 3]).collect();
    let busy: Vec<[f32; 3]> = m.positions.iter().map(|p| if ((p[0] * 50.0) as i32 + (p[1] * 50.0) as i32) % 2 == 0 { [0.15; 3] } else { [0.85; 3] }).collect();
    let with_masking = |colours: &[[f32; 3]]| {
        let mut model = model(DIFFUSE);
        model.set_masking(global_masking(&m.positions, &m.triangles, SurfaceColour::PerVertex(colours), Shading::MetallicRoughness(&DIFFUSE), 1000.0, 8, 256));
        model
    };
    let (a, b) = (with_masking(&smooth), with_masking(&busy));
    let (rs, rb) = (run(&m, &a), run(&m, &b));
    let mut fewer = 0;
    // Nearer than 1 a viewer needs nearly every split of both (10 190 of
    // about 10 200), and the two differ by a few splits either way.
    for d in [1.0, 2.0, 4.0, 8.0, 16.0] {
        let (ns, nb) = (needed(&rs, d), needed(&rb, d));
        eprintln!("D = {d}: smooth {ns} splits, busy {nb}");
        fewer += usize::from(nb < ns);
    }
    assert!(fewer >= 4, "the busy texture masks: fewer splits needed at most distances");
}

#[test]
fn perceptual_simplification_is_the_same_on_one_thread_and_on_several() {
    // Estimates queued from edge hints, the untouched-neighbourhood
    // shortcut and the block's parallel tests must not make the result
    // depend on scheduling.
    let m = sphere(6_000);
    let on = |threads: usize| rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap().install(|| run(&m, &model(GLOSSY)));
    let (one, three) = (on(1), on(3));
    assert!(one.collapses.len() > 2_000, "{}", one.collapses.len());
    assert!(one == three, "one thread and three give different collapses");
}

#[test]
fn with_an_error_limit_the_bound_holds_and_no_split_is_nearer_than_its_deviation_allows() {
    // The first tests take the tracked bound's distance for their floor,
    // as the loop's tests do.
    let m = sphere(4_000);
    let dir = tempfile::tempdir().unwrap();
    let bbox = jnd_storage::store::bbox_of(m.positions.iter().copied());
    let limit = 0.01 * jnd_storage::store::bbox_diagonal(bbox) as f64;
    let model = model(DIFFUSE);
    let r = simplify(&m.positions, &m.triangles, bbox, &SimplifyOptions { visual: Some(&model), max_error: limit, ..Default::default() }, None, dir.path()).unwrap();
    assert!(r.collapses.len() > 500, "{} collapses", r.collapses.len());
    assert!(r.largest_error <= limit, "{} > {limit}", r.largest_error);
    let k = model.distance_per_deviation();
    for c in r.collapses.iter() {
        assert!(c.distance >= k * c.error * (1.0 - 1e-6), "split distance {} below {k} × deviation {}", c.distance, c.error);
    }
}

/// A model of two g-BRDF basis materials, 0 a sharp gloss (c_s 0.5, a lobe
/// of σ 0.05 on the parabolic map, about 6° of half vector), 1 a broad
/// "felt" (c_s 0.08, σ 0.45), every vertex of `material` with `tint` as c_d.
fn gbrdf_model(material: u32, tint: &dyn Fn(usize) -> [f32; 3], vertices: usize) -> PerceptualModel {
    let basis = vec![
        BasisMaterial { name: "gloss".into(), ndf: lobe_on(64, 0.05, 0.05, [1.0; 3]), c_s: 0.5, r0: 0.05 },
        BasisMaterial { name: "felt".into(), ndf: lobe_on(16, 0.45, 0.45, [1.0; 3]), c_s: 0.08, r0: 0.03 },
    ];
    let g = GBrdfMaterials { basis, width: 1, height: 1, dominant: vec![material], diffuse: vec![[0.3; 3]], uv_scale: 1.0 };
    let settings = PerceptualSettings { gbrdf: Some(Arc::new(g)), ..Default::default() };
    let mut model = PerceptualModel::new(settings, vec![material; vertices], None);
    model.set_tint((0..vertices).map(tint).collect());
    model
}

#[test]
fn a_glossy_gbrdf_material_resists_simplification_more_than_a_broad_one() {
    let m = sphere(8_000);
    let n = m.positions.len();
    let grey = |_: usize| [0.3f32; 3];
    let (gloss, felt) = (run(&m, &gbrdf_model(0, &grey, n)), run(&m, &gbrdf_model(1, &grey, n)));
    assert!(more_on_the_sphere(("gloss", &gloss), ("felt", &felt)) >= 4, "the glossy basis material needs more splits at most distances");
}

#[test]
fn a_gbrdf_diffuse_colour_that_changes_is_seen_where_a_uniform_one_is_not() {
    // A flat square of felt: uniform c_d is limited by geometry only (as
    // the diffuse plane above); stripes of c_d across it are seen beyond
    // the geometric bound, so the tint reaches the looks.
    let mut m = terrain(5_000);
    m.positions.iter_mut().for_each(|p| p[2] = 0.0);
    let n = m.positions.len();
    let uniform = gbrdf_model(1, &|_| [0.4; 3], n);
    let xs: Vec<f32> = m.positions.iter().map(|p| p[0]).collect();
    let striped = gbrdf_model(1, &|v| if (xs[v] * 10.0) as i32 % 2 == 0 { [0.2, 0.25, 0.5] } else { [0.5, 0.3, 0.1] }, n);
    let k = uniform.distance_per_deviation();
    let beyond = |r: &SimplifyResult| r.collapses.iter().filter(|c| c.distance > k * c.error * (1.0 + 1e-6) + 1e-12).count();
    let (ru, rs) = (run(&m, &uniform), run(&m, &striped));
    assert_eq!(beyond(&ru), 0, "uniform felt: geometry only");
    assert!(beyond(&rs) > 50, "striped c_d: {} of {} splits seen beyond their geometric bound", beyond(&rs), rs.collapses.len());
}
