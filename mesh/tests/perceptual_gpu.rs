//! The perceptual kernel (`shaders/visual_distance.wgsl`) against its CPU
//! twin on 10 000 random collapses: within 1e-3 relative (DESIGN §6); and
//! double-buffered simplification with the kernel. Runs on llvmpipe in CI;
//! without any Vulkan driver it says so, and fails when `CI` or
//! `JND_REQUIRE_GPU` is set.

use jnd_gpu::GpuContext;
use jnd_mesh::perceptual::frame::{normalize, Look};
use jnd_mesh::perceptual::reflectance::Material;
use jnd_mesh::perceptual::{CollapseLooks, PerceptualModel, PerceptualSettings};

/// A deterministic generator (SplitMix64).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn random_look(r: &mut Rng, near: [f64; 3], turn: f64) -> Look {
    let n = normalize([near[0] + turn * (r.next() - 0.5), near[1] + turn * (r.next() - 0.5), near[2]]);
    let k = 10f64.powf(2.0 * r.next() - 1.0);
    Look {
        normal: n,
        kappa_lo: k * r.next(),
        kappa_hi: k,
        torsion: k * r.next() * 0.5,
        colour: [r.next() as f32, r.next() as f32, r.next() as f32],
        material: 0,
    }
}

#[test]
fn gpu_kernel_matches_the_cpu_twin_on_random_collapses() {
    let ctx = match GpuContext::new() {
        Ok(c) => c,
        Err(e) => {
            if std::env::var_os("CI").is_some() || std::env::var_os("JND_REQUIRE_GPU").is_some() {
                panic!("GPU test required but no adapter: {e}");
            }
            eprintln!("SKIPPED perceptual GPU comparison: {e}");
            return;
        }
    };
    eprintln!("perceptual kernel on {}", ctx.describe());
    let materials = vec![Material::default(), Material { metallic: 1.0, roughness: 0.2, base_colour: [0.9, 0.7, 0.4], anisotropy: 0.5 }];
    // Few colour levels: many comparisons share classes, some do not.
    let settings = PerceptualSettings { materials, colour_levels: 3, ..Default::default() };
    let vertex_material: Vec<u32> = (0..64).map(|v| v % 2).collect();
    let model = PerceptualModel::new(settings, vertex_material, Some(ctx));
    let mut r = Rng(7);
    let collapses: Vec<CollapseLooks> = (0..10_000)
        .map(|i| {
            let base = normalize([r.next() - 0.5, r.next() - 0.5, 1.0]);
            let turn = 0.2 * r.next() * r.next();
            let radius = 10f64.powf(-3.0 * r.next());
            let (source, target) = ((i % 64) as u32, ((i / 64) % 64) as u32);
            if i % 4 == 0 {
                // A flat, unchanged patch of one material: never visible.
                let l = Look { kappa_lo: 0.0, kappa_hi: 0.0, torsion: 0.0, ..random_look(&mut r, base, 0.0) };
                return CollapseLooks { source, target: source, original: l, previous: l, new: l, radius };
            }
            CollapseLooks {
                source,
                target,
                original: random_look(&mut r, base, turn),
                previous: random_look(&mut r, base, turn),
                new: random_look(&mut r, base, turn),
                radius,
            }
        })
        .collect();
    let comparisons: Vec<_> = collapses.iter().flat_map(|c| model.comparisons_of(c)).collect();
    let cpu = model.distances_cpu_all_terms(&comparisons);
    // The ranked twin skips terms that cannot win: the same values.
    assert_eq!(cpu, model.distances_cpu(&comparisons), "ranked and full CPU twins agree");
    let gpu = model.distances_gpu(&comparisons).expect("a device").expect("the kernel runs");
    assert_eq!(cpu.len(), gpu.len());
    let (mut visible, mut worst) = (0, 0f32);
    for (i, (a, b)) in cpu.iter().zip(&gpu).enumerate() {
        let rel = (a - b).abs() / a.abs().max(1e-6);
        worst = worst.max(if *a == 0.0 && *b == 0.0 { 0.0 } else { rel });
        assert!(rel <= 1e-3 || (a - b).abs() < 1e-6, "comparison {i}: cpu {a} gpu {b}");
        visible += usize::from(*a > 0.0);
    }
    eprintln!("{} comparisons, {visible} visible, worst relative difference {worst:.2e}", cpu.len());
    assert!(visible > cpu.len() / 10 && visible < cpu.len(), "a mix of visible and invisible comparisons: {visible}");
}

/// Double-buffered blocks with the kernel (`BlockRun`): the next block's
/// distances come from the device while the current one is applied. Small
/// blocks, so that most of the run is double-buffered.
#[test]
fn double_buffered_simplification_runs_the_kernel_beside_the_apply() {
    let Ok(ctx) = GpuContext::new() else {
        if std::env::var_os("CI").is_some() || std::env::var_os("JND_REQUIRE_GPU").is_some() {
            panic!("GPU test required but no adapter");
        }
        eprintln!("SKIPPED double-buffered GPU simplification: no adapter");
        return;
    };
    let model = PerceptualModel::new(PerceptualSettings::default(), vec![], Some(ctx));
    let m = jnd_mesh::generate::noisy_scan(5_120);
    let bbox = jnd_storage::store::bbox_of(m.positions.iter().copied());
    let once = |double_buffered| {
        let dir = tempfile::tempdir().unwrap();
        let before = model.counts().collapses;
        let opts = jnd_mesh::simplify::SimplifyOptions { visual: Some(&model), block: 64, double_buffered, ..Default::default() };
        let r = jnd_mesh::simplify::simplify(&m.positions, &m.triangles, bbox, &opts, None, dir.path()).unwrap();
        let log: Vec<_> = r.collapses.iter().copied().collect();
        (log, r.remaining_triangles, model.counts().collapses - before)
    };
    let (one, one_left, one_tests) = once(false);
    let (two, two_left, two_tests) = once(true);
    let (again, _, _) = once(true);
    assert_ne!(model.device(), "CPU", "the distances came from the device");
    assert_eq!(two, again, "the same input gives the same collapses");
    assert_ne!(two, one, "the order is not one block at a time");
    assert_eq!(two_left, one_left);
    assert!(two_tests as f64 <= 1.05 * one_tests as f64, "{two_tests} tests against {one_tests}");
}
