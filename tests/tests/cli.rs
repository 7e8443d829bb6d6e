//! The command-line contract (DESIGN §3) end to end: JSON keys, exit codes,
//! error messages that name file and place, atomic outputs.

use jnd_tests::{jnd, json_of};

#[test]
fn gen_import_stats_export_round() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    for kind in ["sphere", "torus", "terrain", "noisy-scan"] {
        let out = jnd(&["gen", kind, "--triangles", "5000", "-o", &d(&format!("{kind}.ply")), "--json"], &[]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let j = json_of(&out);
        assert!(j["triangles"].as_u64().unwrap() > 4000);
    }
    let out = jnd(&["import", &d("torus.ply"), "-o", &d("torus.store"), "--json"], &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j = json_of(&out);
    for key in ["vertices", "triangles", "seconds", "peak_rss_bytes", "order"] {
        assert!(!j[key].is_null(), "import --json lacks {key}: {j}");
    }
    assert_eq!(j["order"], "spectral");
    assert!(j["peak_rss_bytes"].as_u64().unwrap() > 0);
    let out = jnd(&["stats", &d("torus.store"), "--json"], &[]);
    assert!(out.status.success());
    let s = json_of(&out);
    for key in ["vertices", "triangles", "components", "bbox", "front_width", "front_span", "vertex_span"] {
        assert!(!s[key].is_null(), "stats --json lacks {key}: {s}");
    }
    assert_eq!(s["components"], 1);
    assert_eq!(s["boundary_edges"], 0);
    assert_eq!(s["triangles"], j["triangles"]);
    // Export and read back: same counts from the file.
    let out = jnd(&["export", &d("torus.store"), "-o", &d("torus.obj"), "--json"], &[]);
    assert!(out.status.success());
    let out = jnd(&["stats", &d("torus.obj"), "--json"], &[]);
    let s2 = json_of(&out);
    assert_eq!(s2["vertices"], s["vertices"]);
    assert_eq!(s2["triangles"], s["triangles"]);
    // Spectral order narrows the front of a torus compared with its input order.
    let out = jnd(&["stats", &d("torus.ply"), "--json"], &[]);
    let s_in = json_of(&out);
    assert!(s["front_width"].as_u64().unwrap() <= s_in["front_width"].as_u64().unwrap());
}

#[test]
fn exit_codes_and_error_messages() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.off");
    std::fs::write(&bad, "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 9\n").unwrap();
    let store = dir.path().join("bad.store");
    let out = jnd(&["import", bad.to_str().unwrap(), "-o", store.to_str().unwrap()], &[]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.off: line 6: vertex index 9 out of range"), "{err}");
    assert!(out.stdout.is_empty(), "no stdout without --json");
    assert!(!store.exists(), "no partial output");
    let out = jnd(&["import", bad.to_str().unwrap(), "-o", store.to_str().unwrap(), "--json"], &[]);
    assert_eq!(out.status.code(), Some(1));
    assert!(json_of(&out)["error"].as_str().unwrap().contains("line 6"));
    // Bad usage: exit 2.
    assert_eq!(jnd(&["import", bad.to_str().unwrap()], &[]).status.code(), Some(2));
    assert_eq!(jnd(&["frobnicate"], &[]).status.code(), Some(2));
    assert_eq!(jnd(&["import", "x.ply", "-o", "y", "--order", "random"], &[]).status.code(), Some(2));
    // Bad configuration is a setup problem: exit 2 with the reason.
    let cfg = dir.path().join("jnd.toml");
    std::fs::write(&cfg, "memry_budget = \"1GiB\"\n").unwrap();
    let out = jnd(&["--config", cfg.to_str().unwrap(), "stats", bad.to_str().unwrap()], &[]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("memry_budget"));
    let out = jnd(&["stats", bad.to_str().unwrap()], &[("JND_MEMORY_BUDGET", "lots")]);
    assert_eq!(out.status.code(), Some(2));
    // Missing input.
    let out = jnd(&["stats", dir.path().join("nothing.ply").to_str().unwrap()], &[]);
    assert_eq!(out.status.code(), Some(1));
}

#[test]
fn environment_overrides_configuration() {
    let dir = tempfile::tempdir().unwrap();
    let ply = dir.path().join("s.ply");
    assert!(jnd(&["gen", "sphere", "--triangles", "2000", "-o", ply.to_str().unwrap()], &[]).status.success());
    let store = dir.path().join("s.store");
    let out = jnd(&["import", ply.to_str().unwrap(), "-o", store.to_str().unwrap(), "--json"], &[("JND_IMPORT_ORDER", "morton")]);
    assert_eq!(json_of(&out)["order"], "morton");
    // The flag wins over the environment.
    let out = jnd(&["import", ply.to_str().unwrap(), "-o", store.to_str().unwrap(), "--json", "--order", "input"], &[("JND_IMPORT_ORDER", "morton")]);
    assert_eq!(json_of(&out)["order"], "input");
    let out = jnd(&["import", ply.to_str().unwrap(), "-o", store.to_str().unwrap(), "--memory-budget", "4KiB"], &[]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("memory budget"));
    // Enough to import, not enough to sequence spectrally: a clear error naming the way out.
    let out = jnd(&["import", ply.to_str().unwrap(), "-o", store.to_str().unwrap(), "--memory-budget", "200KiB"], &[]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("spectral order needs") && err.contains("--order morton"), "{err}");
    let out = jnd(&["import", ply.to_str().unwrap(), "-o", store.to_str().unwrap(), "--memory-budget", "200KiB", "--order", "morton"], &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn process_reports_every_asset_and_fails_only_the_bad_one() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.ply");
    let bad = dir.path().join("bad.ply");
    assert!(jnd(&["gen", "noisy-scan", "--triangles", "5000", "-o", good.to_str().unwrap()], &[]).status.success());
    std::fs::write(&bad, b"ply\nformat ascii 1.0\nelement vertex 4000000000\nproperty float x\nend_header\n").unwrap();
    let outbox = dir.path().join("outbox");
    let out = jnd(&["process", good.to_str().unwrap(), bad.to_str().unwrap(), "--outbox", outbox.to_str().unwrap(), "--json"], &[]);
    assert_eq!(out.status.code(), Some(1));
    let j = json_of(&out);
    let assets = j["assets"].as_array().unwrap();
    assert_eq!(assets.len(), 2);
    assert!(assets[0]["error"].is_null());
    assert_eq!(assets[0]["skipped"]["texture"], "no textures");
    assert!(assets[1]["error"].as_str().unwrap().contains("bad.ply"));
    let manifest: serde_json::Value = serde_json::from_slice(&std::fs::read(outbox.join("good/manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["triangles"], 5120);
    assert!(outbox.join("good/store/meta.json").is_file());
    assert!(!outbox.join("bad").exists(), "nothing written for the failed asset");
}

#[test]
fn simplify_extract_and_jpm_stats() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    assert!(jnd(&["gen", "noisy-scan", "--triangles", "5000", "-o", &d("scan.ply")], &[]).status.success());
    let out = jnd(&["simplify", &d("scan.ply"), "-o", &d("scan.jpm"), "--triangles", "500", "--measure", "--json"], &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j = json_of(&out);
    for key in ["input_triangles", "output_triangles", "seconds", "peak_rss_bytes", "hausdorff_bound"] {
        assert!(j.get(key).is_some(), "simplify --json lacks {key}: {j}");
    }
    assert_eq!(j["input_triangles"], 5120);
    assert!(j["output_triangles"].as_u64().unwrap() <= 500);
    let measured = j["hausdorff_measured"]["max_fraction_of_diagonal"].as_f64().unwrap();
    assert!(measured > 0.0 && measured < 0.05, "{j}");
    let s = json_of(&jnd(&["stats", &d("scan.jpm"), "--json"], &[]));
    assert_eq!(s["triangles"], 5120);
    assert_eq!(s["base_triangles"], j["output_triangles"]);
    assert!(s["pages"].as_u64().unwrap() >= 1);
    // Every level on request; the full level is the input again.
    let e = json_of(&jnd(&["extract", &d("scan.jpm"), "-o", &d("mid.ply"), "--triangles", "2000", "--json"], &[]));
    assert!(e["triangles"].as_u64().unwrap() >= 2000 && e["triangles"].as_u64().unwrap() < 2100);
    // Index buffers come out in vertex-cache order.
    assert!(e["acmr"].as_f64().unwrap() < 0.8 && e["acmr"].as_f64() < e["acmr_before"].as_f64(), "{e}");
    let e = json_of(&jnd(&["extract", &d("scan.jpm"), "-o", &d("full.ply"), "--json"], &[]));
    assert_eq!(e["triangles"], 5120);
    let a = json_of(&jnd(&["stats", &d("scan.ply"), "--json"], &[]));
    let b = json_of(&jnd(&["stats", &d("full.ply"), "--json"], &[]));
    for key in ["vertices", "triangles", "edges", "bbox", "components"] {
        assert_eq!(a[key], b[key], "{key}");
    }
    // With --error the bound is reported and holds under measurement.
    let out = jnd(&["simplify", &d("scan.ply"), "-o", &d("scan_e.jpm"), "--error", "0.005", "--measure", "--json"], &[]);
    let j = json_of(&out);
    let bound = j["hausdorff_bound"].as_f64().expect("a bound with --error");
    let diag = j["hausdorff_measured"]["max"].as_f64().unwrap() / j["hausdorff_measured"]["max_fraction_of_diagonal"].as_f64().unwrap();
    assert!(bound <= 0.005 * diag * (1.0 + 1e-6), "{j}");
    assert!(j["hausdorff_measured"]["max"].as_f64().unwrap() <= 0.005 * diag * (1.0 + 1e-4), "{j}");
    // GLB out, read back by the glTF importer.
    let e = json_of(&jnd(&["extract", &d("scan.jpm"), "-o", &d("mid.glb"), "--triangles", "1000", "--json"], &[]));
    let g = json_of(&jnd(&["stats", &d("mid.glb"), "--json"], &[]));
    assert_eq!(g["triangles"], e["triangles"]);
    // A coarser error limit gives fewer triangles.
    let e1 = json_of(&jnd(&["extract", &d("scan.jpm"), "-o", &d("e1.ply"), "--error", "0.001", "--json"], &[]));
    let e2 = json_of(&jnd(&["extract", &d("scan.jpm"), "-o", &d("e2.ply"), "--error", "0.01", "--json"], &[]));
    assert!(e2["triangles"].as_u64() < e1["triangles"].as_u64());
    // A truncated .jpm is a clear error.
    let bytes = std::fs::read(d("scan.jpm")).unwrap();
    std::fs::write(d("cut.jpm"), &bytes[..bytes.len() / 2]).unwrap();
    let out = jnd(&["extract", &d("cut.jpm"), "-o", &d("x.ply")], &[]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("cut.jpm") && err.contains("outside"), "{err}");
    assert!(!dir.path().join("x.ply").exists());
}

/// `--metric perceptual` end to end: the test runs and is reported, split
/// distances order the levels `extract --distance` gives (farther, fewer
/// triangles), every level is a closed manifold mesh, and a viewer at 0
/// gets the input back.
#[test]
fn perceptual_metric_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    assert!(jnd(&["gen", "sphere", "--triangles", "3000", "-o", &d("ball.ply")], &[]).status.success());
    let out = jnd(&["simplify", &d("ball.ply"), "-o", &d("ball.jpm"), "--metric", "perceptual", "--json"], &[("JND_GPU", "off")]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j = json_of(&out);
    assert_eq!(j["metric"], "perceptual");
    assert_eq!(j["perceptual_device"], "CPU");
    let tests = &j["perceptual_tests"];
    assert!(tests["comparisons"].as_u64().unwrap() >= 2 * tests["collapses"].as_u64().unwrap() && tests["collapses"].as_u64().unwrap() > 0, "{j}");
    let input = j["input_triangles"].as_u64().unwrap();
    let mut last = u64::MAX;
    for dist in [0.0, 1.0, 10.0, 100.0, 1e9] {
        let e = json_of(&jnd(&["extract", &d("ball.jpm"), "-o", &d("level.ply"), "--distance", &dist.to_string(), "--json"], &[]));
        let t = e["triangles"].as_u64().unwrap();
        assert!(t <= last, "farther, no more triangles: {t} at {dist} after {last}");
        if dist == 0.0 {
            assert_eq!(t, input);
        }
        let s = json_of(&jnd(&["stats", &d("level.ply"), "--json"], &[]));
        assert_eq!((s["boundary_edges"].as_u64(), s["non_manifold_edges"].as_u64()), (Some(0), Some(0)), "level at {dist}: {s}");
        last = t;
    }
    assert!(last < input / 10, "from very far the base mesh: {last}");
    // `jnd stats` gives the same levels by viewing distance.
    let s = json_of(&jnd(&["stats", &d("ball.jpm"), "--json"], &[]));
    for c in s["distance_curve"].as_array().expect("a distance curve") {
        let dist = c["distance"].as_f64().unwrap().to_string();
        let e = json_of(&jnd(&["extract", &d("ball.jpm"), "-o", &d("level.ply"), "--distance", &dist, "--json"], &[]));
        assert_eq!(e["triangles"], c["triangles"], "stats and extract at {dist}");
    }
    // The kernel in the loop (llvmpipe in CI) gives the same levels.
    let out = jnd(&["simplify", &d("ball.ply"), "-o", &d("ball_gpu.jpm"), "--metric", "perceptual", "--json"], &[("JND_GPU", "require")]);
    if out.status.success() {
        assert_ne!(json_of(&out)["perceptual_device"], "CPU");
        for dist in ["1", "10", "100"] {
            let t = |f: &str| json_of(&jnd(&["extract", &d(f), "-o", &d("level.ply"), "--distance", dist, "--json"], &[]))["triangles"].clone();
            assert_eq!(t("ball.jpm"), t("ball_gpu.jpm"), "GPU and CPU levels at {dist}");
        }
    } else if std::env::var_os("CI").is_some() || std::env::var_os("JND_REQUIRE_GPU").is_some() {
        panic!("GPU required: {}", String::from_utf8_lossy(&out.stderr));
    } else {
        eprintln!("SKIPPED perceptual kernel in the loop: {}", String::from_utf8_lossy(&out.stderr));
    }
    // A bad metric is a configuration error (exit 2) naming the key.
    let out = jnd(&["simplify", &d("ball.ply"), "-o", &d("x.jpm")], &[("JND_SIMPLIFY_METRIC", "visual")]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("simplify.metric"), "{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn attributes_survive_simplify_and_extract() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    // A 24 × 24 grid whose uv has a seam down the middle: the right half's
    // chart is shifted by 2 in u, so its vertices on x = 12 carry two uvs.
    let n = 24;
    let mut obj = String::new();
    for y in 0..=n {
        for x in 0..=n {
            obj += &format!("v {x} {y} {}\n", ((x * 7 + y * 3) % 5) as f32 * 0.01);
        }
    }
    for y in 0..=n {
        for x in 0..=n {
            obj += &format!("vt {} {}\n", x as f32 / n as f32, y as f32 / n as f32);
        }
    }
    for y in 0..=n {
        for x in 0..=n {
            obj += &format!("vt {} {}\n", 2.0 + x as f32 / n as f32, y as f32 / n as f32);
        }
    }
    let id = |x: usize, y: usize| y * (n + 1) + x + 1;
    for y in 0..n {
        for x in 0..n {
            let shift = if x >= n / 2 { (n + 1) * (n + 1) } else { 0 };
            let c = |x: usize, y: usize| format!("{}/{}", id(x, y), id(x, y) + shift);
            obj += &format!("f {} {} {}\nf {} {} {}\n", c(x, y), c(x + 1, y), c(x + 1, y + 1), c(x, y), c(x + 1, y + 1), c(x, y + 1));
        }
    }
    std::fs::write(d("grid.obj"), obj).unwrap();
    let j = json_of(&jnd(&["simplify", &d("grid.obj"), "-o", &d("grid.jpm"), "--triangles", "200", "--json"], &[]));
    assert_eq!(j["attributes"], serde_json::json!(["uv"]), "{j}");
    assert!(j["output_triangles"].as_u64().unwrap() <= 400, "{j}");
    // The full level has one vertex per (position, uv): 25 × 25 plus the seam's 25.
    let e = json_of(&jnd(&["extract", &d("grid.jpm"), "-o", &d("full.ply"), "--json"], &[]));
    assert_eq!(e["vertices"], 25 * 25 + 25, "{e}");
    // The coarse level keeps the seam and comes out as GLB with TEXCOORD_0.
    let e = json_of(&jnd(&["extract", &d("grid.jpm"), "-o", &d("base.glb"), "--triangles", "0", "--json"], &[]));
    assert_eq!(e["attributes"], serde_json::json!(["uv"]));
    let g = json_of(&jnd(&["import", &d("base.glb"), "-o", &d("base.store"), "--json"], &[]));
    assert_eq!(g["attributes"][0]["kind"], "uv", "{g}");
    // Positions only on request.
    let j = json_of(&jnd(&["simplify", &d("grid.obj"), "-o", &d("plain.jpm"), "--triangles", "200", "--no-attributes", "--json"], &[]));
    assert_eq!(j["attributes"], serde_json::json!([]));
}

/// A generated reflectance field through `jnd lightfield`, `jnd relight`
/// (HDR and tone-mapped, captured and interpolated directions) and
/// `jnd process` of the folder; bad usage and bad input fail clearly.
#[test]
fn lightfield_pack_relight_and_process() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let out = jnd(&["gen", "reflectance-field", "--lights", "20", "--size", "40x32", "-o", &d("field"), "--json"], &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let g = json_of(&out);
    assert!(g["max"].as_f64().unwrap() / g["min"].as_f64().unwrap() > 1e4, "HDR range {g}");

    let out = jnd(&["lightfield", &d("field"), "-o", &d("f.lightfield"), "--terms", "5", "--json"], &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j = json_of(&out);
    assert_eq!((j["images"].as_u64(), j["terms"].as_u64(), j["transform"].as_str()), (Some(20), Some(5), Some("log")));
    assert!(j["error"]["tonemapped_rms"].as_f64().unwrap().is_finite());
    assert!(j["compression_ratio_48bpp"].as_f64().unwrap() > 1.0);
    for f in ["pack.json", "term_000.ktx2", "term_004.ktx2", "weights.ktx2", "weights_cube.ktx2"] {
        assert!(dir.path().join("f.lightfield").join(f).is_file(), "{f}");
    }
    let out = jnd(&["lightfield", &d("field"), "-o", &d("r.lightfield"), "--rms", "10", "--json"], &[]);
    assert_eq!(json_of(&out)["terms"], 1, "a loose --rms keeps one term");

    let sidecar: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.path().join("field/lights.jnd.json")).unwrap()).unwrap();
    let l = &sidecar["lights"][7]["direction"];
    let light = format!("{},{},{}", l[0], l[1], l[2]);
    let out = jnd(&["relight", &d("f.lightfield"), &format!("--light={light}"), "-o", &d("r.exr"), "--gpu", "off", "--json"], &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(json_of(&out)["weights"]["captured"], "light_0007.exr");
    let (info, rgb, _) = jnd_storage::hdr_image::read_rgb(&dir.path().join("r.exr")).unwrap();
    assert_eq!((info.width, info.height), (40, 32));
    assert!(rgb.iter().all(|v| v.is_finite() && *v >= 0.0));
    let out = jnd(&["relight", &d("f.lightfield"), "--light=0.1,0.2,0.9", "-o", &d("r.png"), "--gpu", "off", "--json"], &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(json_of(&out)["weights"], "cube map");
    assert!(dir.path().join("r.png").is_file());

    let out = jnd(&["relight", &d("f.lightfield"), "--light=0,0,0", "-o", &d("z.exr")], &[]);
    assert_eq!(out.status.code(), Some(2), "a zero direction is bad usage");
    let out = jnd(&["lightfield", &d("field"), "-o", &d("x.lightfield"), "--terms", "21"], &[]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("21 terms asked for 20 images"));
    assert!(!dir.path().join("x.lightfield").exists());
    std::fs::write(dir.path().join("f.lightfield/weights.ktx2"), b"not ktx2").unwrap();
    let out = jnd(&["relight", &d("f.lightfield"), "--light=0,0,1", "-o", &d("y.exr")], &[]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("weights.ktx2: byte 0: not a KTX 2.0 file"), "{}", String::from_utf8_lossy(&out.stderr));

    // The planner takes a folder of directional images as a light field.
    let out = jnd(&["process", &d("field"), "--outbox", &d("outbox"), "--json"], &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let a = &json_of(&out)["assets"][0];
    assert_eq!(a["plan"], "lightfield");
    assert_eq!(a["skipped"]["mesh"], "a folder of directional images, no mesh");
    assert!(dir.path().join("outbox/field/field.lightfield/pack.json").is_file());
    assert!(dir.path().join("outbox/field/manifest.json").is_file());
}

/// A wavy square of `n × n` quads with texture coordinates, as OBJ text.
fn uv_grid_obj(n: usize) -> String {
    let mut s = String::new();
    for j in 0..=n {
        for i in 0..=n {
            let (x, y) = (i as f64 / n as f64, j as f64 / n as f64);
            s += &format!("v {x} {y} {}\nvt {x} {y}\n", 0.05 * (7.0 * x).sin() * (5.0 * y).cos());
        }
    }
    let at = |i: usize, j: usize| j * (n + 1) + i + 1;
    for j in 0..n {
        for i in 0..n {
            let (a, b, c, d) = (at(i, j), at(i + 1, j), at(i + 1, j + 1), at(i, j + 1));
            s += &format!("f {a}/{a} {b}/{b} {c}/{c}\nf {a}/{a} {c}/{c} {d}/{d}\n");
        }
    }
    s
}

#[test]
fn simplify_lays_a_gbrdf_bundle_over_the_mesh_by_its_uv() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let out = jnd(&["gen", "btf", "-o", &d("btf"), "--size", "32x32", "--max-theta", "15"], &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let bundle = d("btf/truth.gbrdf");
    std::fs::write(d("grid.obj"), uv_grid_obj(40)).unwrap();
    let simplify = |mesh: &str, out: &str, extra: &[&str]| {
        let mut args = vec!["simplify", mesh, "-o", out, "--triangles", "400", "--json"];
        args.extend_from_slice(extra);
        jnd(&args, &[("JND_LOG", "info")])
    };
    let out = simplify(&d("grid.obj"), &d("grid.jpm"), &["--metric", "perceptual", "--gbrdf", &bundle]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("g-BRDF") && err.contains("truth.gbrdf") && err.contains("lacquer, felt"), "the bundle is named in the log: {err}");
    assert!(err.contains("with the g-BRDF's diffuse map"), "{err}");
    let j = json_of(&out);
    assert!(j["output_triangles"].as_u64().unwrap() <= 400, "{j}");
    assert!(j["perceptual_gbrdf"].as_str().unwrap().ends_with("btf/truth.gbrdf"), "{j}");
    assert!(std::path::Path::new(&d("grid.jpm")).is_file());
    // The config's key, relative to the mesh's folder, does the same.
    std::fs::write(d("jnd.toml"), "[perceptual]\ngbrdf = \"btf/truth.gbrdf\"\n").unwrap();
    let out = jnd(&["simplify", &d("grid.obj"), "-o", &d("by_config.jpm"), "--triangles", "400", "--metric", "perceptual", "--config", &d("jnd.toml")], &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(std::fs::read(d("by_config.jpm")).unwrap(), std::fs::read(d("grid.jpm")).unwrap(), "same bundle, same file");
    // A folder asset whose sidecar names the bundle inside it.
    let asset = dir.path().join("chair");
    std::fs::create_dir(&asset).unwrap();
    std::fs::rename(d("grid.obj"), asset.join("chair.obj")).unwrap();
    std::fs::rename(&bundle, asset.join("cloth.gbrdf")).unwrap();
    std::fs::write(asset.join("chair.jnd.json"), r#"{"settings": {"simplify": {"metric": "perceptual"}, "perceptual": {"gbrdf": "cloth.gbrdf", "gbrdf_uv_scale": 4}}}"#).unwrap();
    let out = jnd(&["process", asset.to_str().unwrap(), "--outbox", &d("out"), "--json"], &[("JND_LOG", "info")]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("chair/cloth.gbrdf") && err.contains("laid over the mesh"), "{err}");
    let j = json_of(&out);
    assert_eq!(j["assets"][0]["metric"], "perceptual");
    assert!(j["assets"][0]["perceptual_gbrdf"].as_str().unwrap().ends_with("chair/cloth.gbrdf"), "{j}");
    assert!(std::path::Path::new(&d("out/chair/chair.jpm")).is_file());
    std::fs::rename(asset.join("chair.obj"), d("grid.obj")).unwrap();
    std::fs::rename(asset.join("cloth.gbrdf"), &bundle).unwrap();
    // Without texture coordinates, a bundle that is not there, or the
    // geometric metric: a clear error and no output.
    let out = jnd(&["gen", "sphere", "--triangles", "2000", "-o", &d("sphere.ply")], &[]);
    assert!(out.status.success());
    for (mesh, extra, says) in [
        (d("sphere.ply"), vec!["--metric", "perceptual", "--gbrdf", bundle.as_str()], vec!["sphere.ply", "truth.gbrdf", "texture coordinates"]),
        (d("grid.obj"), vec!["--metric", "perceptual", "--gbrdf", "no/such.gbrdf"], vec!["such.gbrdf"]),
        (d("grid.obj"), vec!["--metric", "geometric", "--gbrdf", bundle.as_str()], vec!["--gbrdf", "perceptual metric only"]),
    ] {
        let out = simplify(&mesh, &d("failed.jpm"), &extra);
        assert_eq!(out.status.code(), Some(1), "{extra:?}");
        let e = json_of(&out)["error"].as_str().unwrap().to_string();
        assert!(says.iter().all(|s| e.contains(s)), "{extra:?}: {e}");
        assert!(e.matches("os error").count() <= 1, "the cause once: {e}");
        assert!(!std::path::Path::new(&d("failed.jpm")).exists(), "no partial output");
    }
}
