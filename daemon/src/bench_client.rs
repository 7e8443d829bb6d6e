//! `jnd bench client`: what the view-dependent client fetches and how fast
//! it refines (issue 8's benchmark). For each input (the shared scans when
//! present, and generated noisy scans of `--sizes` triangles), simplified to
//! a `.jpm` with the default settings and read from that file:
//! * for eyes at 30, 10, 3, 1.5 and 1.1 bounding radii on +z, looking at the
//!   centre, a fresh client's pages and bytes fetched (against the file),
//!   triangles and refine time;
//! * time from the first byte to the first refined mesh (open + the 10-radii
//!   refine) and to the first frame drawn from it (the renderer's CPU twin,
//!   1024 × 768);
//! * splits applied per second (the apply loop alone, one thread), for the
//!   1.1-radii refine.

use std::path::Path;
use std::time::Instant;

use anyhow::Result;
use serde_json::{json, Value};

use crate::bench::{machine, print_table, BenchArgs};

const DISTANCES: [f64; 5] = [30.0, 10.0, 3.0, 1.5, 1.1];

fn camera(c: [f64; 3], eye: [f64; 3]) -> jnd_client::Camera {
    jnd_client::Camera::new(eye, c, 60.0, (1024, 768))
}

fn measure(name: &str, pos: &[[f32; 3]], tris: &[[u32; 3]], work: &Path, rows: &mut Vec<Value>) -> Result<()> {
    let bbox = jnd_storage::store::bbox_of(pos.iter().copied());
    let jpm = work.join("bench.jpm");
    eprintln!("bench: {name}: simplifying {} triangles …", tris.len());
    crate::cmd_pm::simplify_to_jpm(pos, tris, bbox, &jnd_mesh::simplify::SimplifyOptions::default(), None, &jpm, None)?;
    let c = [0, 1, 2].map(|k| (bbox[0][k] + bbox[1][k]) as f64 / 2.0);
    let radius = jnd_storage::store::bbox_diagonal(bbox) / 2.0;
    let open = || jnd_client::open_source(jpm.to_str().unwrap_or_default()).and_then(jnd_client::LodMesh::open);
    // First byte to first mesh, and to the first frame drawn from it (the
    // renderer's CPU twin, 1024 × 768, as `jnd view -o` without a GPU).
    let t = Instant::now();
    let mut first = open()?;
    let eye = [c[0], c[1], c[2] + 10.0 * radius];
    first.refine(&camera(c, eye))?;
    let first_mesh = t.elapsed().as_secs_f64();
    let (fp, ft) = first.mesh();
    let frame = jnd_gpu::render::Frame::look_at(eye, c, 60.0, 1024, 768, 0.01 * radius, 100.0 * radius);
    let image = jnd_gpu::render::render_cpu(&fp, &ft, &frame);
    let first_frame = t.elapsed().as_secs_f64();
    anyhow::ensure!(image.len() == 1024 * 768 * 3, "a whole frame");
    for d in DISTANCES {
        let mut lod = open()?;
        let pages = lod.reader().pages.len();
        let st = lod.refine(&camera(c, [c[0], c[1], c[2] + d * radius]))?;
        rows.push(json!({
            "input": name, "input_triangles": tris.len(), "radii": d, "pages": pages, "pages_fetched": st.pages,
            "bytes_fetched": st.bytes_fetched, "file_bytes": st.file_bytes, "triangles": st.triangles,
            "refine_seconds": st.refine_seconds, "splits_applied": st.applied, "apply_seconds": st.apply_seconds,
            "first_mesh_seconds": first_mesh, "first_frame_seconds": first_frame,
        }));
    }
    Ok(())
}

pub fn run(a: &BenchArgs, inputs: &[(std::path::PathBuf, String)], work: &Path, budget: u64) -> Result<Value> {
    let mut rows = Vec::new();
    for (path, name) in inputs {
        let store_dir = work.join("input.store");
        let result = jnd_storage::import_mesh(path, &store_dir, budget).map_err(anyhow::Error::from).and_then(|_| {
            let s = jnd_storage::MeshStore::open(&store_dir)?;
            measure(name, s.positions(), s.triangles(), work, &mut rows)
        });
        if let Err(e) = result {
            eprintln!("bench: {name}: {e:#}");
        }
        let _ = std::fs::remove_dir_all(&store_dir);
    }
    for &n in a.sizes.as_deref().unwrap_or(&[1_000_000]) {
        let m = jnd_mesh::generate::noisy_scan(n);
        measure(&format!("noisy-scan {}", m.triangles.len()), &m.positions, &m.triangles, work, &mut rows)?;
    }
    let mut table = format!("jnd bench client — {} — fresh client per row, from the .jpm file; eye on +z looking at the centre\n\n", machine());
    table += &format!(
        "{:<30} {:>6} {:>11} {:>9} {:>8} {:>10} {:>10} {:>12} {:>12} {:>13}\n",
        "input", "radii", "pages", "bytes %", "MB", "triangles", "refine s", "Msplits/s", "first mesh s", "first frame s"
    );
    for r in &rows {
        let f = |k: &str| r[k].as_f64().unwrap_or(0.0);
        let rate = if f("apply_seconds") > 0.0 { f("splits_applied") / f("apply_seconds") / 1e6 } else { 0.0 };
        table += &format!(
            "{:<30} {:>6} {:>5}/{:<5} {:>9.2} {:>8.2} {:>10} {:>10.4} {:>12.2} {:>12.4} {:>13.4}\n",
            r["input"].as_str().unwrap_or(""), f("radii"), f("pages_fetched"), f("pages"), 100.0 * f("bytes_fetched") / f("file_bytes").max(1.0),
            f("bytes_fetched") / 1e6, f("triangles"), f("refine_seconds"), rate, f("first_mesh_seconds"), f("first_frame_seconds")
        );
    }
    print_table(a.json, &table);
    Ok(json!({"machine": machine(), "rows": rows}))
}
