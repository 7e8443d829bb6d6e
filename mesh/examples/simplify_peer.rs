//! Side-by-side simplification: jnd (collapse queue + progressive mesh, the
//! `.jpm` bytes included) against `meshopt::simplify` on the same mesh, at
//! 50 %, 10 % and 2 % of the triangles, both measured by the same sampler
//! (`jnd_mesh::hausdorff`, symmetric, % of the bounding-box diagonal).
//!
//! `cargo run --release -p jnd-mesh --example simplify_peer -- MESH… [--gen N]`
//! (`--gen N` adds a generated noisy scan of about N triangles.)

use std::time::Instant;

use jnd_mesh::hausdorff::{symmetric, Distance};
use jnd_mesh::simplify::{simplify, SimplifyOptions};

struct Row {
    name: String,
    ratio: f64,
    tool: &'static str,
    seconds: f64,
    triangles: usize,
    d: Distance,
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut inputs: Vec<(String, Vec<[f32; 3]>, Vec<[u32; 3]>)> = Vec::new();
    let dir = tempfile::tempdir().expect("temporary directory");
    let mut i = 0;
    while i < args.len() {
        if args[i] == "--gen" {
            let n: usize = args.get(i + 1).and_then(|s| s.parse().ok()).expect("--gen N");
            let m = jnd_mesh::generate::noisy_scan(n);
            inputs.push((format!("noisy-scan {}", m.triangles.len()), m.positions, m.triangles));
            i += 2;
            continue;
        }
        let path = std::path::Path::new(&args[i]);
        let dest = dir.path().join(format!("s{i}"));
        jnd_storage::import_mesh(path, &dest, 8 << 30).unwrap_or_else(|e| panic!("{e}"));
        let s = jnd_storage::MeshStore::open(&dest).expect("store");
        inputs.push((path.file_name().unwrap().to_string_lossy().into_owned(), s.positions().to_vec(), s.triangles().to_vec()));
        i += 1;
    }
    let mut rows = Vec::new();
    for (name, pos, tris) in &inputs {
        let bbox = jnd_storage::store::bbox_of(pos.iter().copied());
        for ratio in [0.5, 0.1, 0.02] {
            let target = ((tris.len() as f64 * ratio) as usize).max(4);
            // jnd: simplify, build the progressive mesh, serialize it.
            let t = Instant::now();
            let r = simplify(pos, tris, bbox, &SimplifyOptions { target_triangles: target, ..Default::default() }, &dir.path().join("q")).expect("simplify");
            let pm = jnd_mesh::progressive::build(pos, tris, &r, bbox);
            let bytes = pm.to_bytes(jnd_storage::jpm::DEFAULT_PAGE_BYTES);
            let seconds = t.elapsed().as_secs_f64();
            std::hint::black_box(bytes);
            let d = symmetric(pos, tris, &pm.base_positions, &pm.base_triangles);
            rows.push(Row { name: name.clone(), ratio, tool: "jnd", seconds, triangles: pm.base_triangles.len(), d });
            // meshopt: same target, no error limit.
            let flat: Vec<u32> = tris.iter().flatten().copied().collect();
            let adapter = meshopt::VertexDataAdapter::new(meshopt::typed_to_bytes(pos), 12, 0).expect("adapter");
            let t = Instant::now();
            let out = meshopt::simplify(&flat, &adapter, target * 3, f32::MAX, meshopt::SimplifyOptions::None, None);
            let seconds = t.elapsed().as_secs_f64();
            let mt: Vec<[u32; 3]> = out.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
            let d = symmetric(pos, tris, pos, &mt);
            rows.push(Row { name: name.clone(), ratio, tool: "meshopt", seconds, triangles: mt.len(), d });
        }
    }
    println!("simplification side by side — symmetric Hausdorff by jnd's sampler, % of bbox diagonal");
    println!("{:<28} {:>6} {:<8} {:>10} {:>10} {:>12} {:>9} {:>9} {:>9}", "input", "target", "tool", "triangles", "seconds", "Mtri/s in", "max %", "mean %", "RMS %");
    for r in &rows {
        let (_, pos, tris) = inputs.iter().find(|x| x.0 == r.name).expect("input");
        let bbox = jnd_storage::store::bbox_of(pos.iter().copied());
        let diag = jnd_storage::store::bbox_diagonal(bbox);
        println!(
            "{:<28} {:>5.0}% {:<8} {:>10} {:>10.3} {:>12.2} {:>9.4} {:>9.4} {:>9.4}",
            r.name, r.ratio * 100.0, r.tool, r.triangles, r.seconds, tris.len() as f64 / 1e6 / r.seconds,
            100.0 * r.d.max / diag, 100.0 * r.d.mean / diag, 100.0 * r.d.rms / diag
        );
    }
}
