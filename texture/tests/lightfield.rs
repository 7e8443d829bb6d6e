//! End-to-end light-field packs on generated reflectance fields: build,
//! read back, relight on the CPU and the GPU, and bad input.

use std::path::Path;

use jnd_storage::hdr_image::{write_exr, write_png_rgb8, ExrPrecision};
use jnd_storage::lightfield_input::scan_folder;
use jnd_storage::lightfield_pack::{term_file, Pack};
use jnd_texture::pack::{build, BuildOptions, TermCount};
use jnd_texture::reflectance_gen::{hemisphere_lights, Scene};
use jnd_texture::relight::{relight, relight_cpu, WeightSource};
use jnd_texture::{tonemap, Transform};

const W: usize = 48;
const H: usize = 40;

/// A generated set of `n` lights in `dir` (half-float EXRs and a sidecar).
fn write_set(dir: &Path, n: usize) -> Scene {
    std::fs::create_dir_all(dir).unwrap();
    let scene = Scene::new(W, H, 7);
    let mut entries = Vec::new();
    for (j, d) in hemisphere_lights(n).iter().enumerate() {
        let file = format!("l{j:03}.exr");
        write_exr(&dir.join(&file), W as u32, H as u32, &scene.render(*d), ExrPrecision::Half).unwrap();
        entries.push(serde_json::json!({"file": file, "direction": d}));
    }
    std::fs::write(dir.join("set.jnd.json"), serde_json::json!({ "lights": entries }).to_string()).unwrap();
    scene
}

fn opts(k: usize, transform: Transform) -> BuildOptions {
    BuildOptions { terms: TermCount::Fixed(k), transform, error_lights: 8, ..BuildOptions::default() }
}

fn quiet(_: &str, _: usize, _: usize) {}

#[test]
fn relight_reproduces_captured_lights_within_the_reported_error() {
    let tmp = tempfile::tempdir().unwrap();
    let input = tmp.path().join("in");
    write_set(&input, 24);
    let lights = scan_folder(&input).unwrap();
    let out = tmp.path().join("a.lightfield");
    let meta = build(&lights, &out, &opts(6, Transform::Log { delta: 1e-4 }), &quiet).unwrap();
    let pack = Pack::read(&out).unwrap();
    let mut written = meta.clone();
    written.seconds.remove("write");
    assert_eq!(pack.meta, written);
    assert_eq!(pack.terms.len(), 6);
    // No scratch left beside the output.
    let names: Vec<String> = std::fs::read_dir(tmp.path()).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
    assert_eq!(names.len(), 2, "{names:?}");

    // Every captured light the report sampled, relit through the pack's
    // files, gives the reported pooled tone-mapped RMS.
    let (mut se, mut count) = (0f64, 0usize);
    for &j in &meta.error.sampled_lights {
        let (img, source) = relight_cpu(&pack, lights[j].direction);
        assert_eq!(source, WeightSource::Captured(j));
        let (_, reference, _) = jnd_storage::hdr_image::read_rgb(&lights[j].path).unwrap();
        let (s, c) = tonemap::squared_error(&reference, &img, tonemap::exposure(&reference));
        assert!((s / c as f64).sqrt() <= meta.error.tonemapped_rms_max * 1.001 + 1e-9);
        se += s;
        count += c;
    }
    let rms = (se / count as f64).sqrt();
    assert!((rms - meta.error.tonemapped_rms).abs() <= 0.01 * meta.error.tonemapped_rms + 1e-9, "relit {rms} reported {}", meta.error.tonemapped_rms);

    // The files parse with the ktx2 crate and decode with an independent BC1 decoder.
    let bytes = std::fs::read(out.join(term_file(0))).unwrap();
    let r = ktx2::Reader::new(&bytes[..]).unwrap();
    assert_eq!(r.header().format, Some(ktx2::Format::BC1_RGB_UNORM_BLOCK));
    let level = r.levels().next().unwrap().data;
    let bw = W.div_ceil(4);
    let ours = jnd_texture::bc1::decode(level, W, H);
    let mut theirs = vec![0u8; bw * 4 * H.div_ceil(4) * 4 * 4];
    for (i, b) in level.chunks_exact(8).enumerate() {
        let (bx, by) = (i % bw, i / bw);
        bcdec_rs::bc1(b, &mut theirs[(by * 4 * bw * 4 + bx * 4) * 4..], bw * 4 * 4);
    }
    let theirs = jnd_texture::bc1::rgb_of_rgba(&theirs, bw * 4, W, H);
    assert!(ours.iter().zip(&theirs).all(|(&a, &b)| (a as i32 - b as i32).abs() <= 1));
    for name in ["weights.ktx2", "weights_cube.ktx2"] {
        let b = std::fs::read(out.join(name)).unwrap();
        assert_eq!(ktx2::Reader::new(&b[..]).unwrap().header().format, Some(ktx2::Format::R8_UNORM));
    }

    // A direction between captured ones comes from the cube map, finite and
    // near the ground truth (the scene rendered there).
    let d = [0.3f32, -0.2, 0.93];
    let (img, source) = relight_cpu(&pack, d);
    assert_eq!(source, WeightSource::Cube);
    assert!(img.iter().all(|v| v.is_finite() && *v >= 0.0));
    let truth = Scene::new(W, H, 7).render(d);
    let e = tonemap::rms(&truth, &img);
    assert!(e < 2.0 * meta.error.tonemapped_rms_max, "between lights: {e} against captured max {}", meta.error.tonemapped_rms_max);

    // GPU kernel against its CPU twin, at a captured and an interpolated direction.
    match jnd_gpu::GpuContext::new() {
        Ok(ctx) => {
            for d in [lights[3].direction, d] {
                let gpu = relight(&pack, d, Some(&ctx)).unwrap();
                let (cpu, _) = relight_cpu(&pack, d);
                for (i, (a, b)) in cpu.iter().zip(&gpu.rgb).enumerate() {
                    assert!((a - b).abs() <= 1e-4 * (1.0 + a.abs()), "sample {i}: cpu {a} gpu {b} on {}", gpu.device);
                }
            }
        }
        Err(e) => {
            if std::env::var_os("CI").is_some() || std::env::var_os("JND_REQUIRE_GPU").is_some() {
                panic!("GPU test required but no adapter: {e}");
            }
            eprintln!("SKIPPED relight GPU comparison: {e}");
        }
    }
}

#[test]
fn log_pca_beats_linear_after_tone_mapping_from_four_terms() {
    let tmp = tempfile::tempdir().unwrap();
    let input = tmp.path().join("in");
    write_set(&input, 32);
    let lights = scan_folder(&input).unwrap();
    for k in [4, 8, 16] {
        let log = build(&lights, &tmp.path().join("log"), &opts(k, Transform::Log { delta: 1e-4 }), &quiet).unwrap();
        let lin = build(&lights, &tmp.path().join("lin"), &opts(k, Transform::Linear), &quiet).unwrap();
        assert!(log.error.tonemapped_rms < lin.error.tonemapped_rms, "k = {k}: log {} linear {}", log.error.tonemapped_rms, lin.error.tonemapped_rms);
    }
}

#[test]
fn same_input_same_textures() {
    let tmp = tempfile::tempdir().unwrap();
    let input = tmp.path().join("in");
    write_set(&input, 12);
    let lights = scan_folder(&input).unwrap();
    let a = tmp.path().join("a");
    let b = tmp.path().join("b");
    build(&lights, &a, &opts(4, Transform::Log { delta: 1e-4 }), &quiet).unwrap();
    rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap().install(|| build(&lights, &b, &opts(4, Transform::Log { delta: 1e-4 }), &quiet)).unwrap();
    for f in [term_file(0), term_file(3), "weights.ktx2".into(), "weights_cube.ktx2".into()] {
        assert_eq!(std::fs::read(a.join(&f)).unwrap(), std::fs::read(b.join(&f)).unwrap(), "{f}");
    }
    let terms = |p: &Path| Pack::read(p).unwrap().meta.term_ranges;
    assert_eq!(terms(&a), terms(&b));
}

#[test]
fn bad_input_is_a_clear_error_and_leaves_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let input = tmp.path().join("in");
    write_set(&input, 6);
    let out = tmp.path().join("x.lightfield");
    let lights = scan_folder(&input).unwrap();

    let e = build(&lights, &out, &opts(7, Transform::Log { delta: 1e-4 }), &quiet).unwrap_err().to_string();
    assert!(e.contains("7 terms asked for 6 images"), "{e}");

    write_exr(&input.join("l002.exr"), 8, 8, &vec![1.0; 8 * 8 * 3], ExrPrecision::Half).unwrap();
    let e = build(&lights, &out, &opts(2, Transform::Log { delta: 1e-4 }), &quiet).unwrap_err().to_string();
    assert!(e.contains("l002.exr") && e.contains("8 × 8") && e.contains("48 × 40"), "{e}");

    let mut nan = vec![0.5f32; W * H * 3];
    nan[(5 * W + 9) * 3 + 2] = f32::INFINITY;
    write_exr(&input.join("l002.exr"), W as u32, H as u32, &nan, ExrPrecision::Float).unwrap();
    let e = build(&lights, &out, &opts(2, Transform::Log { delta: 1e-4 }), &quiet).unwrap_err().to_string();
    assert!(e.contains("l002.exr") && e.contains("pixel (9, 5)") && e.contains("blue"), "{e}");
    assert!(!out.exists());
    assert_eq!(std::fs::read_dir(tmp.path()).unwrap().count(), 1, "no scratch or partial output left");

    // An 8-bit PNG is accepted, linearized and reported.
    std::fs::remove_file(input.join("l002.exr")).unwrap();
    write_png_rgb8(&input.join("l002.png"), W as u32, H as u32, vec![128; W * H * 3]).unwrap();
    let text = std::fs::read_to_string(input.join("set.jnd.json")).unwrap().replace("l002.exr", "l002.png");
    std::fs::write(input.join("set.jnd.json"), text).unwrap();
    let meta = build(&scan_folder(&input).unwrap(), &out, &opts(2, Transform::Log { delta: 1e-4 }), &quiet).unwrap();
    assert!(meta.warnings.iter().any(|w| w.contains("1 of 6 images are 8-bit")), "{:?}", meta.warnings);
    assert!(meta.error.tonemapped_rms.is_finite());
}

/// Negative samples are clamped and counted once each, although the
/// one-pass build reads its pilot rows twice.
#[test]
fn negative_samples_are_counted_once() {
    let tmp = tempfile::tempdir().unwrap();
    let input = tmp.path().join("in");
    write_set(&input, 12);
    let lights = scan_folder(&input).unwrap();
    let (info, mut px, _) = jnd_storage::hdr_image::read_rgb(&lights[3].path).unwrap();
    // Seven negative samples spread over the image's rows.
    for i in 0..7 {
        px[i * (W * H * 3 / 7)] = -0.5;
    }
    write_exr(&lights[3].path, info.width, info.height, &px, ExrPrecision::Half).unwrap();
    let meta = build(&lights, &tmp.path().join("n.lightfield"), &opts(3, Transform::Log { delta: 1e-4 }), &quiet).unwrap();
    assert!(meta.warnings.iter().any(|w| w == "7 negative samples clamped to 0"), "{:?}", meta.warnings);
}
