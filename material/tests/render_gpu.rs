//! The g-BRDF renderer's wgpu kernel (`shaders/pom_render.wgsl`) against
//! its CPU twin (`render::Scene`) on a generated two-material bundle with
//! real relief, for views from the normal to 75° and lights to 80°. f32
//! against f64: a pixel whose ray or shadow ray crosses a texel edge or a
//! shadow boundary on one side only may differ whole, so the test bounds
//! the share of such pixels (at most 0.5 %) and requires every other pixel
//! to agree within 1e-4 of the image's largest value (llvmpipe: 2.1e-7, and
//! no pixel off). Runs on llvmpipe in CI; without any
//! Vulkan driver it says so, and fails when `CI` or `JND_REQUIRE_GPU` is set.

use jnd_gpu::GpuContext;
use jnd_material::directions::direction;
use jnd_material::render_gpu::Renderer;
use jnd_material::synthetic::synthetic_gbrdf;

#[test]
fn gpu_renderer_matches_the_cpu_twin() {
    let ctx = match GpuContext::new() {
        Ok(c) => c,
        Err(e) => {
            if std::env::var_os("CI").is_some() || std::env::var_os("JND_REQUIRE_GPU").is_some() {
                panic!("GPU test required but no adapter: {e}");
            }
            eprintln!("SKIPPED g-BRDF GPU renderer comparison: {e}");
            return;
        }
    };
    let g = synthetic_gbrdf(64, 48, 3);
    let cpu = Renderer::new(&g, None).unwrap();
    let gpu = Renderer::new(&g, Some(&ctx)).unwrap();
    eprintln!("g-BRDF renderer on {}", gpu.device());
    let pairs = [((0.0, 0.0), (0.0, 0.0)), ((45.0, 0.0), (0.0, 0.0)), ((30.0, 90.0), (30.0, 270.0)), ((60.0, 30.0), (45.0, 200.0)), ((80.0, 300.0), (15.0, 120.0)), ((20.0, 10.0), (75.0, 160.0))];
    let (mut pixels, mut far, mut lit) = (0usize, 0usize, 0usize);
    for (l, v) in pairs {
        let (k1, k2) = (direction(l.0, l.1), direction(v.0, v.1));
        let a = cpu.render(k1, k2).unwrap();
        let b = gpu.render(k1, k2).unwrap();
        assert_eq!(a.len(), b.len());
        let max = a.iter().copied().fold(0f32, f32::max);
        assert!(max > 0.0, "light {l:?} view {v:?}: a black image tests nothing");
        let mut off = 0;
        let mut worst = 0f32;
        for (p, q) in a.chunks(3).zip(b.chunks(3)) {
            let d = (0..3).map(|c| (p[c] - q[c]).abs()).fold(0f32, f32::max);
            assert!(q.iter().all(|x| x.is_finite()), "light {l:?} view {v:?}: non-finite GPU pixel");
            if d > 1e-4 * max {
                off += 1;
            } else {
                worst = worst.max(d / max);
            }
            lit += (p[0] > 0.0) as usize;
        }
        eprintln!("light {l:?} view {v:?}: {off} of {} pixels differ by more than 1e-4 of the largest value; the rest within {worst:.2e}", a.len() / 3);
        pixels += a.len() / 3;
        far += off;
    }
    assert!(lit > pixels / 2, "most pixels are lit ({lit} of {pixels})");
    assert!(far * 200 <= pixels, "{far} of {pixels} pixels differ by more than 1e-4 of the image's largest value (bound: 0.5 %)");
}

#[test]
fn a_bundle_over_the_device_limit_renders_on_the_cpu_twin() {
    let Ok(mut ctx) = GpuContext::new() else {
        assert!(std::env::var_os("CI").is_none(), "GPU test required in CI");
        eprintln!("SKIPPED: no GPU adapter");
        return;
    };
    // jnd checks its buffers against these limits before it allocates.
    ctx.limits.max_storage_buffer_binding_size = 1024;
    let g = synthetic_gbrdf(64, 48, 3);
    assert!(matches!(Renderer::new(&g, Some(&ctx)), Err(jnd_gpu::GpuError::TooLarge { limit: 1024, .. })));
    let (r, refused) = Renderer::new_or_cpu(&g, Some(&ctx));
    assert_eq!(r.device(), "cpu");
    assert!(matches!(refused, Some(jnd_gpu::GpuError::TooLarge { .. })));
    let k = direction(30.0, 0.0);
    assert_eq!(r.render(k, k).unwrap(), Renderer::new(&g, None).unwrap().render(k, k).unwrap());
}
