//! `jnd gen btf`, `jnd btf`, `jnd render` and `jnd gbrdf-check` end to end,
//! and the BTF folder's bad input.

use jnd_tests::{jnd, json_of};

#[test]
fn a_generated_btf_becomes_a_bundle_that_renders_and_checks() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let out = jnd(&["gen", "btf", "-o", &d("btf"), "--size", "32x32", "--max-theta", "30", "--json"], &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(json_of(&out)["images"], 19 * 19);
    let out = jnd(&["btf", &d("btf"), "-o", &d("s.gbrdf"), "--json"], &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j = json_of(&out);
    assert_eq!(j["input"]["images"], 361);
    assert!(j["report"]["materials"].as_u64().unwrap() >= 1);
    assert!(j["report"]["rms_jnd"].as_f64().unwrap().is_finite());
    for f in ["bundle.json", "depth.exr", "orientation.png", "diffuse_fresnel.png", "clusters_0.png", "ndf_0.exr", "preview.png", "material.gltf", "gltf_normal.png", "gltf_orm.png", "gltf_anisotropy.png"] {
        assert!(dir.path().join("s.gbrdf").join(f).is_file(), "{f}");
    }
    // The glTF parses and validates, with its extensions and textures.
    let gltf = gltf::Gltf::from_slice(&std::fs::read(dir.path().join("s.gbrdf").join("material.gltf")).unwrap()).unwrap();
    assert_eq!(gltf.materials().count(), 1);
    assert!(gltf.extensions_used().any(|e| e == "KHR_materials_anisotropy"));
    assert_eq!(gltf.textures().count(), 4);
    let quad = gltf.meshes().next().unwrap().primitives().next().unwrap();
    assert!(quad.get(&gltf::Semantic::Tangents).is_some() && quad.get(&gltf::Semantic::TexCoords(0)).is_some());
    // The pipeline plans a BTF folder as a g-BRDF bundle.
    let out = jnd(&["process", &d("btf"), "--outbox", &d("outbox"), "--json"], &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j = json_of(&out);
    let entry = if j["assets"].is_array() { j["assets"][0].clone() } else { j.clone() };
    assert_eq!(entry["plan"], "gbrdf", "{j}");
    assert!(dir.path().join("outbox").join("btf").join("btf.gbrdf").join("bundle.json").is_file(), "{j}");
    let out = jnd(&["render", &d("s.gbrdf"), "--light", "60,90", "--view", "15,0", "-o", &d("r.png"), "--json"], &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let png = image::open(dir.path().join("r.png")).unwrap();
    assert_eq!((png.width(), png.height()), (32, 32));
    let out = jnd(&["gbrdf-check", &d("s.gbrdf"), "--json"], &[]);
    assert!(out.status.success());
    assert_eq!(json_of(&out)["valid"], true);
    // An edit that breaks energy conservation is named, texel and all.
    let df = dir.path().join("s.gbrdf").join("diffuse_fresnel.png");
    let mut img = image::open(&df).unwrap().to_rgba8();
    img.put_pixel(3, 2, image::Rgba([255, 255, 255, 0]));
    img.save(&df).unwrap();
    let out = jnd(&["gbrdf-check", &d("s.gbrdf")], &[]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("texel (3, 2)") && err.contains("energy"), "{err}");
}

#[test]
fn bad_btf_folders_are_named_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let png = |name: &str, w: u32| image::RgbImage::new(w, 4).save(d.join(name)).unwrap();
    // No reciprocal pair.
    png("tl000 pl000 tv030 pv000.png", 4);
    png("tl030 pl090 tv000 pv000.png", 4);
    let out = jnd(&["btf", d.to_str().unwrap(), "-o", d.join("x.gbrdf").to_str().unwrap()], &[]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("reciprocal"), "{err}");
    // Mixed sizes.
    png("tl030 pl000 tv000 pv000.png", 5);
    let out = jnd(&["btf", d.to_str().unwrap(), "-o", d.join("x.gbrdf").to_str().unwrap()], &[]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("tl030 pl000 tv000 pv000.png") && err.contains("5×4"), "{err}");
    assert!(!d.join("x.gbrdf").exists(), "nothing written");
    // Over the memory budget: refused before decoding.
    std::fs::remove_file(d.join("tl030 pl000 tv000 pv000.png")).unwrap();
    png("tl030 pl000 tv000 pv000.png", 4);
    let out = jnd(&["btf", d.to_str().unwrap(), "-o", d.join("x.gbrdf").to_str().unwrap(), "--memory-budget", "100"], &[]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("memory budget"));
}
