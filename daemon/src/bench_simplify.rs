//! `jnd bench simplify`: jnd's simplifier side by side with
//! `meshopt::simplify` in the same run (DESIGN §8), at 50 %, 10 % and 2 %
//! of the triangles of each input (the shared scans when present, and
//! generated terrains of the requested sizes).
//!
//! jnd's time covers the whole `jnd simplify` path after import: collapse
//! queue, progressive mesh, and the `.jpm` written to disk. meshopt's covers
//! its simplify call (index buffer in, index buffer out). Both results are
//! measured by the same sampler (`jnd_mesh::hausdorff`, symmetric, over
//! vertices and a barycentric grid of `per_edge` steps per triangle edge:
//! 6 up to 2 M input triangles, 2 above, so that 16 M stays tractable) and
//! reported as % of the bounding-box diagonal. Peak RSS is reset before
//! each run (Linux `clear_refs`) and reported above what was resident
//! before it (the input arrays themselves are already resident). Each
//! result's non-manifold edges and duplicate triangles are counted
//! (`jnd_mesh::stats`): jnd keeps a manifold input manifold, meshopt
//! does not promise to, which is what its coarsest results spend.

use std::path::Path;
use std::time::Instant;

use anyhow::Result;
use serde_json::{json, Value};

use jnd_mesh::hausdorff::{symmetric_with, Distance, SAMPLES_PER_EDGE};
use jnd_mesh::simplify::SimplifyOptions;

use crate::bench::{machine, print_table, BenchArgs};
use crate::cmd_pm::simplify_to_jpm;
use crate::rss::{peak_rss_bytes, reset_peak_rss};

/// Fractions of the input's triangles each tool is asked for.
pub const RATIOS: [f64; 3] = [0.5, 0.1, 0.02];

struct Row {
    input: String,
    input_triangles: usize,
    ratio: f64,
    tool: &'static str,
    triangles: usize,
    seconds: f64,
    rss: u64,
    d: Distance,
    per_edge: usize,
    diag: f64,
    /// Non-manifold edges and duplicate triangles of the result.
    defects: (u64, u64),
}

fn sampling_for(triangles: usize) -> usize {
    if triangles <= 2_000_000 { SAMPLES_PER_EDGE } else { 2 }
}

fn measure(name: &str, pos: &[[f32; 3]], tris: &[[u32; 3]], work: &Path, memory_budget: Option<u64>, rows: &mut Vec<Row>) -> Result<()> {
    let bbox = jnd_storage::store::bbox_of(pos.iter().copied());
    let diag = jnd_storage::store::bbox_diagonal(bbox);
    let per_edge = sampling_for(tris.len());
    let flat: Vec<u32> = tris.iter().flatten().copied().collect();
    let adapter = meshopt::VertexDataAdapter::new(meshopt::typed_to_bytes(pos), 12, 0)?;
    for ratio in RATIOS {
        let target = ((tris.len() as f64 * ratio) as usize).max(4);
        eprintln!("bench: {name} → {:.0} % …", ratio * 100.0);
        reset_peak_rss();
        let base = peak_rss_bytes();
        let t = Instant::now();
        let out = work.join("bench.jpm");
        let pm = simplify_to_jpm(pos, tris, bbox, &SimplifyOptions { target_triangles: target, memory_budget, ..Default::default() }, None, &out, None)?;
        let seconds = t.elapsed().as_secs_f64();
        let rss = peak_rss_bytes().saturating_sub(base);
        let (bp, bt) = (pm.base_positions, pm.base_triangles);
        let _ = std::fs::remove_file(&out);
        let d = symmetric_with(pos, tris, &bp, &bt, per_edge);
        let defects = |p: &[[f32; 3]], t: &[[u32; 3]]| {
            let st = jnd_mesh::stats::mesh_stats(p, t, bbox);
            (st.non_manifold_edges, st.duplicate_triangles)
        };
        let row = |tool, triangles, seconds, rss, d, defects| Row { input: name.into(), input_triangles: tris.len(), ratio, tool, triangles, seconds, rss, d, per_edge, diag, defects };
        rows.push(row("jnd", bt.len(), seconds, rss, d, defects(&bp, &bt)));
        drop((bp, bt));
        reset_peak_rss();
        let base = peak_rss_bytes();
        let t = Instant::now();
        let simplified = meshopt::simplify(&flat, &adapter, target * 3, f32::MAX, meshopt::SimplifyOptions::None, None);
        let seconds = t.elapsed().as_secs_f64();
        let rss = peak_rss_bytes().saturating_sub(base);
        let mt: Vec<[u32; 3]> = simplified.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        let d = symmetric_with(pos, tris, pos, &mt, per_edge);
        rows.push(row("meshopt", mt.len(), seconds, rss, d, defects(pos, &mt)));
    }
    Ok(())
}

pub fn run(a: &BenchArgs, inputs: &[(std::path::PathBuf, String)], work: &Path, budget: u64) -> Result<Value> {
    let memory_budget = a.memory_budget.as_deref().map(crate::config::parse_bytes).transpose()?;
    let mut rows = Vec::new();
    for (path, name) in inputs {
        let store_dir = work.join("input.store");
        let result = jnd_storage::import_mesh(path, &store_dir, budget).map_err(anyhow::Error::from).and_then(|_| {
            let s = jnd_storage::MeshStore::open(&store_dir)?;
            measure(name, s.positions(), s.triangles(), work, memory_budget, &mut rows)
        });
        if let Err(e) = result {
            eprintln!("bench: {name}: {e:#}");
        }
        let _ = std::fs::remove_dir_all(&store_dir);
    }
    for &n in a.sizes.as_deref().unwrap_or(&[1_000_000, 4_000_000, 16_000_000]) {
        let m = jnd_mesh::generate::terrain(n);
        measure(&format!("terrain {}", m.triangles.len()), &m.positions, &m.triangles, work, memory_budget, &mut rows)?;
    }
    let mib = |b: u64| b as f64 / (1 << 20) as f64;
    let mut table = format!(
        "jnd bench simplify — {} — jnd memory budget {} — symmetric Hausdorff by jnd's sampler, % of bbox diagonal\n\n",
        machine(), a.memory_budget.as_deref().unwrap_or("none")
    );
    table += &format!(
        "{:<30} {:>6} {:<8} {:>10} {:>9} {:>10} {:>9} {:>9} {:>9} {:>9} {:>5} {:>9} {:>9}\n",
        "input", "target", "tool", "triangles", "seconds", "Mtri/s in", "RSS MiB", "max %", "mean %", "RMS %", "grid", "non-man.", "dup. tri"
    );
    for r in &rows {
        table += &format!(
            "{:<30} {:>5.0}% {:<8} {:>10} {:>9.3} {:>10.2} {:>9.1} {:>9.4} {:>9.4} {:>9.4} {:>5} {:>9} {:>9}\n",
            r.input, r.ratio * 100.0, r.tool, r.triangles, r.seconds, r.input_triangles as f64 / 1e6 / r.seconds, mib(r.rss),
            100.0 * r.d.max / r.diag, 100.0 * r.d.mean / r.diag, 100.0 * r.d.rms / r.diag, r.per_edge, r.defects.0, r.defects.1
        );
    }
    print_table(a.json, &table);
    Ok(json!({
        "machine": machine(),
        "rows": rows.iter().map(|r| json!({
            "input": r.input, "input_triangles": r.input_triangles, "ratio": r.ratio, "tool": r.tool,
            "triangles": r.triangles, "seconds": r.seconds, "input_triangles_per_second": r.input_triangles as f64 / r.seconds,
            "peak_rss_bytes": r.rss, "samples_per_edge": r.per_edge, "samples": r.d.samples,
            "hausdorff_max_fraction": r.d.max / r.diag, "hausdorff_mean_fraction": r.d.mean / r.diag, "hausdorff_rms_fraction": r.d.rms / r.diag,
            "non_manifold_edges": r.defects.0, "duplicate_triangles": r.defects.1,
        })).collect::<Vec<_>>(),
    }))
}
