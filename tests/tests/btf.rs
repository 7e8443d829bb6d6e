//! `jnd gen btf`, `jnd btf`, `jnd render` and `jnd gbrdf-check` end to end,
//! and the BTF folder's bad input.

use std::io::Write;
use std::path::Path;

use jnd_tests::{jnd, json_of};

/// A zip of the files of `dir`, inside a folder `inner/` as archives of
/// BTFs usually are.
fn zip_folder(dir: &Path, zip: &Path, inner: &str) {
    let mut w = zip::ZipWriter::new(std::fs::File::create(zip).unwrap());
    let mut names: Vec<_> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()).filter(|p| p.is_file()).collect();
    names.sort();
    for p in names {
        w.start_file(format!("{inner}/{}", p.file_name().unwrap().to_str().unwrap()), zip::write::SimpleFileOptions::default()).unwrap();
        w.write_all(&std::fs::read(&p).unwrap()).unwrap();
    }
    w.finish().unwrap();
}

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
    // And it loads where its users open it: three.js, Blender, the validator.
    jnd_tests::check_in_gltf_consumers(&dir.path().join("s.gbrdf").join("material.gltf"), &dir.path().join("blender.png"));
    // The pipeline plans a zipped BTF as a g-BRDF bundle, with the same
    // result as the folder (same images, same settings).
    zip_folder(&dir.path().join("btf"), &dir.path().join("fabric.zip"), "fabric");
    let out = jnd(&["process", &d("fabric.zip"), "--outbox", &d("outbox"), "--json"], &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j = json_of(&out);
    let entry = if j["assets"].is_array() { j["assets"][0].clone() } else { j.clone() };
    assert_eq!(entry["plan"], "gbrdf", "{j}");
    assert_eq!(entry["btf"]["images"], 361, "{j}");
    let bundle = dir.path().join("outbox").join("fabric").join("fabric.gbrdf");
    assert!(bundle.join("bundle.json").is_file(), "{j}");
    assert_eq!(std::fs::read(bundle.join("depth.exr")).unwrap(), std::fs::read(dir.path().join("s.gbrdf").join("depth.exr")).unwrap(), "the zip decomposes as the folder does");
    // Over half the memory budget (4.4 MB decoded against 1 MiB): out of
    // core from a mapped scratch file beside the output, the same bundle,
    // the scratch file gone afterwards.
    std::fs::create_dir_all(d("small")).unwrap();
    let out = jnd(&["btf", &d("btf"), "-o", &d("small/s.gbrdf"), "--memory-budget", "1MiB", "--json"], &[("JND_LOG", "info")]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("out of core"), "{err}");
    for f in ["depth.exr", "orientation.png", "diffuse_fresnel.png", "ndf_0.exr"] {
        assert_eq!(std::fs::read(dir.path().join("small/s.gbrdf").join(f)).unwrap(), std::fs::read(dir.path().join("s.gbrdf").join(f)).unwrap(), "{f}: out of core as in memory");
    }
    let names: Vec<String> = std::fs::read_dir(d("small")).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    assert_eq!(names, ["s.gbrdf"]);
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
    // The same, zipped: the error names the archive and the entry.
    let zips = tempfile::tempdir().unwrap();
    let z = zips.path().join("mixed.zip");
    zip_folder(d, &z, "mixed");
    let out = jnd(&["btf", z.to_str().unwrap(), "-o", d.join("x.gbrdf").to_str().unwrap()], &[]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("mixed.zip/tl030 pl000 tv000 pv000.png") && err.contains("5×4"), "{err}");
    // A zip without Bonn-named images is refused by the pipeline's planner.
    let z = zips.path().join("notes.zip");
    let mut w = zip::ZipWriter::new(std::fs::File::create(&z).unwrap());
    w.start_file("notes/readme.txt", zip::write::SimpleFileOptions::default()).unwrap();
    w.write_all(b"nothing here").unwrap();
    w.finish().unwrap();
    let out = jnd(&["process", z.to_str().unwrap(), "--outbox", zips.path().join("outbox").to_str().unwrap()], &[]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("no images with Bonn names"), "{err}");
}
