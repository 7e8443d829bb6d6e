//! `jnd bench`: run-time-versus-quality tables (DESIGN §8).
//!
//! `jnd bench import` measures, side by side in one run and for each input
//! (the shared scans when present, and generated terrains of the requested
//! sizes written as binary PLY): import throughput (MB/s of file, triangles
//! per second; the best of three imports) and peak RSS; Morton and spectral sequencing time and peak
//! RSS; and the stream-layout figures of input, Morton and spectral order.
//! Peak RSS is reset before each measured step (Linux `clear_refs`). The
//! peer comparison for PLY reading is `storage/examples/ply_peer.rs`;
//! `jnd bench simplify` is `bench_simplify.rs`, `jnd bench client`
//! `bench_client.rs`, `jnd bench perceptual` `bench_perceptual.rs`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Args;
use serde_json::{json, Value};

use jnd_mesh::layout::{layout, Layout};
use jnd_mesh::{compute_order, OrderKind};
use jnd_storage::{import_mesh, MeshStore};

use crate::config::Config;
use crate::rss::{peak_rss_bytes, reset_peak_rss};

#[derive(Args)]
pub struct BenchArgs {
    /// Stage to measure: import, simplify (side by side with meshopt),
    /// lightfield (pack stages, RMS against terms, BC1 encoders), client
    /// (view-dependent fetching and refinement), perceptual (the
    /// perceptual test against geometric simplification) or btf (g-BRDF
    /// decomposition of generated BTFs).
    #[arg(value_parser = ["import", "simplify", "lightfield", "client", "perceptual", "btf"])]
    pub stage: String,
    /// Generated terrain sizes in triangles, comma-separated [default:
    /// 1000000 for import; 1000000,4000000,16000000 for simplify].
    #[arg(long, value_delimiter = ',')]
    pub sizes: Option<Vec<usize>>,
    /// Folder of real scans [default: ../shared/data/meshes when present].
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Skip the real scans.
    #[arg(long)]
    pub no_scans: bool,
    /// simplify: run jnd under this resident-set budget (e.g. 1GiB), the
    /// mesh state in scratch files released when over it.
    #[arg(long)]
    pub memory_budget: Option<String>,
    /// lightfield: a folder of directional images instead of a generated set.
    #[arg(long)]
    pub input: Option<PathBuf>,
    /// lightfield: lights of the generated set.
    #[arg(long, default_value_t = 253)]
    pub lights: usize,
    /// lightfield: image size of the generated set, WxH.
    #[arg(long, default_value = "1024x1024", value_parser = crate::cmd_lightfield::parse_size)]
    pub size: (usize, usize),
    /// btf: texel sizes of the generated BTFs, WxH, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "64x64", value_parser = crate::cmd_lightfield::parse_size)]
    pub texels: Vec<(usize, usize)>,
    /// btf: largest θ of the Bonn directions, degrees, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "45")]
    pub max_theta: Vec<f64>,
    /// lightfield: terms of the measured pack [default: 16].
    #[arg(long)]
    pub terms: Option<usize>,
    #[arg(long)]
    pub json: bool,
}

/// Imports per input; the table shows the fastest.
const IMPORT_RUNS: usize = 3;

pub fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| s.lines().find_map(|l| l.strip_prefix("model name").map(|v| v.trim_start_matches([' ', '\t', ':']).to_string())))
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    format!("{cpu}, {cores} threads")
}

struct Row {
    name: String,
    file_bytes: u64,
    vertices: u64,
    triangles: u64,
    import_s: f64,
    import_rss: u64,
    morton_s: f64,
    spectral_s: f64,
    spectral_rss: u64,
    layouts: [Layout; 3],
    lambda: f64,
}

fn measure(path: &Path, name: &str, cfg: &Config, work: &Path) -> Result<Row> {
    let file_bytes = std::fs::metadata(path)?.len();
    let store_dir = work.join(format!("{name}.store"));
    reset_peak_rss();
    let base = peak_rss_bytes();
    // Best of three: single runs on shared machines vary by ±30 %.
    let mut import_s = f64::INFINITY;
    let mut meta = None;
    for _ in 0..IMPORT_RUNS {
        let t = Instant::now();
        meta = Some(import_mesh(path, &store_dir, cfg.memory_budget_bytes()?)?);
        import_s = import_s.min(t.elapsed().as_secs_f64());
    }
    let meta = meta.expect("at least one run");
    let import_rss = peak_rss_bytes().saturating_sub(base);
    let store = MeshStore::open(&store_dir)?;
    let (pos, tris) = (store.positions(), store.triangles());
    let opts = cfg.spectral_options();
    let t = Instant::now();
    let morton = compute_order(OrderKind::Morton, pos, tris, meta.bbox, &opts);
    let morton_s = t.elapsed().as_secs_f64();
    reset_peak_rss();
    let base = peak_rss_bytes();
    let t = Instant::now();
    let spectral = compute_order(OrderKind::Spectral, pos, tris, meta.bbox, &opts);
    let spectral_s = t.elapsed().as_secs_f64();
    let spectral_rss = peak_rss_bytes().saturating_sub(base);
    let layouts = [layout(pos.len(), tris), layout(pos.len(), &morton.reorder_triangles(tris)), layout(pos.len(), &spectral.reorder_triangles(tris))];
    let lambda = spectral.spectral.iter().map(|r| r.eigenvalue).next().unwrap_or(0.0);
    drop(store);
    let _ = std::fs::remove_dir_all(&store_dir);
    Ok(Row { name: name.into(), file_bytes, vertices: meta.vertices, triangles: meta.triangles, import_s, import_rss, morton_s, spectral_s, spectral_rss, layouts, lambda })
}

pub fn run(a: &BenchArgs, cfg: &Config) -> Result<Value> {
    let work = tempfile::Builder::new().prefix("jnd-bench-").tempdir().context("temporary directory")?;
    if a.stage == "lightfield" {
        let budget = match &a.memory_budget {
            Some(s) => Some(crate::config::parse_bytes(s)?),
            None => Some(cfg.memory_budget_bytes()?),
        };
        return crate::bench_lightfield::run(a, work.path(), budget);
    }
    let mut inputs: Vec<(PathBuf, String)> = Vec::new();
    if !a.no_scans {
        let dir = a.data.clone().unwrap_or_else(|| PathBuf::from("../shared/data/meshes"));
        if dir.is_dir() {
            let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)?.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| jnd_storage::MeshFormat::detect(p).is_some() && p.extension().is_some()).collect();
            files.sort();
            for f in files {
                let n = f.file_name().and_then(|n| n.to_str()).unwrap_or("scan").to_string();
                inputs.push((f, n));
            }
        } else {
            eprintln!("bench: {} not found; real scans skipped", dir.display());
        }
    }
    if a.stage == "simplify" {
        return crate::bench_simplify::run(a, &inputs, work.path(), cfg.memory_budget_bytes()?);
    }
    if a.stage == "client" {
        return crate::bench_client::run(a, &inputs, work.path(), cfg.memory_budget_bytes()?);
    }
    if a.stage == "btf" {
        let gpu = jnd_gpu::GpuMode::parse(&cfg.gpu).unwrap_or(jnd_gpu::GpuMode::Auto);
        return crate::bench_btf::run(&a.texels, &a.max_theta, gpu);
    }
    if a.stage == "perceptual" {
        return crate::bench_perceptual::run(a, cfg, &inputs, work.path(), cfg.memory_budget_bytes()?);
    }
    if a.stage != "import" {
        bail!("unknown bench stage {}", a.stage);
    }
    for &n in a.sizes.as_deref().unwrap_or(&[1_000_000]) {
        let m = jnd_mesh::generate::terrain(n);
        let p = work.path().join(format!("terrain-{n}.ply"));
        jnd_storage::ply::write_ply(&p, &jnd_storage::ply::MeshArrays { positions: &m.positions, normals: None, uvs: None, colors: None, triangles: &m.triangles })?;
        inputs.push((p, format!("terrain {} (binary ply)", m.triangles.len())));
    }
    let mut rows = Vec::new();
    for (p, name) in &inputs {
        eprintln!("bench: {name} …");
        match measure(p, &name.replace([' ', '(', ')'], "_"), cfg, work.path()) {
            Ok(mut r) => {
                r.name = name.clone();
                rows.push(r);
            }
            Err(e) => eprintln!("bench: {name}: {e:#}"),
        }
    }
    let mib = |b: u64| b as f64 / (1 << 20) as f64;
    let mut table = format!("jnd bench import — {} — budget {}\n\n", machine(), cfg.memory_budget);
    table += &format!(
        "{:<36} {:>9} {:>9} {:>8} {:>8} {:>9} {:>9} {:>8} {:>9} {:>9}\n",
        "input", "triangles", "file MiB", "import s", "MB/s", "Mtri/s", "RSS MiB", "morton s", "spectral s", "RSS MiB"
    );
    for r in &rows {
        table += &format!(
            "{:<36} {:>9} {:>9.1} {:>8.3} {:>8.1} {:>9.2} {:>9.1} {:>8.3} {:>9.3} {:>9.1}\n",
            r.name, r.triangles, mib(r.file_bytes), r.import_s, r.file_bytes as f64 / 1e6 / r.import_s,
            r.triangles as f64 / 1e6 / r.import_s, mib(r.import_rss), r.morton_s, r.spectral_s, mib(r.spectral_rss)
        );
    }
    table += &format!(
        "\n{:<36} {:>26} {:>26} {:>26} {:>20}\n{:<36} {:>26} {:>26} {:>26} {:>20}\n",
        "stream layout", "front width", "front span", "vertex span", "ACMR (FIFO 32)",
        "", "input/morton/spectral", "input/morton/spectral", "input/morton/spectral", "in/mor/spec"
    );
    for r in &rows {
        let f = |g: fn(&Layout) -> u64| format!("{}/{}/{}", g(&r.layouts[0]), g(&r.layouts[1]), g(&r.layouts[2]));
        table += &format!(
            "{:<36} {:>26} {:>26} {:>26} {:>20}\n",
            r.name, f(|l| l.front_width), f(|l| l.front_span), f(|l| l.vertex_span),
            format!("{:.2}/{:.2}/{:.2}", r.layouts[0].acmr, r.layouts[1].acmr, r.layouts[2].acmr)
        );
    }
    let gpu = gpu_row(cfg, a.sizes.as_deref().and_then(|s| s.iter().copied().max()).unwrap_or(1_000_000));
    table += &format!("\n{}\n", gpu.0);
    print_table(a.json, &table);
    Ok(json!({
        "machine": machine(),
        "gpu_laplacian": gpu.1,
        "rows": rows.iter().map(|r| json!({
            "input": r.name, "vertices": r.vertices, "triangles": r.triangles, "file_bytes": r.file_bytes,
            "import_seconds": r.import_s, "import_mb_per_s": r.file_bytes as f64 / 1e6 / r.import_s,
            "import_peak_rss_bytes": r.import_rss, "morton_seconds": r.morton_s,
            "spectral_seconds": r.spectral_s, "spectral_peak_rss_bytes": r.spectral_rss, "fiedler_eigenvalue": r.lambda,
            "layout": {"input": r.layouts[0], "morton": r.layouts[1], "spectral": r.layouts[2]},
        })).collect::<Vec<_>>(),
    }))
}

/// A bench table goes to stdout, or to stderr when stdout carries JSON.
pub fn print_table(json: bool, table: &str) {
    if json {
        eprint!("{table}");
    } else {
        print!("{table}");
    }
}

/// The first GPU kernel against its CPU twins on a terrain graph: the f32
/// twin (same arithmetic) and the f64 rayon product spectral sequencing uses.
/// GPU time includes upload and readback. Timings count only on real GPUs;
/// on llvmpipe they show that the path works, not how fast it is.
fn gpu_row(cfg: &Config, triangles: usize) -> (String, Value) {
    let mode = jnd_gpu::GpuMode::parse(&cfg.gpu).unwrap_or(jnd_gpu::GpuMode::Auto);
    let ctx = match jnd_gpu::GpuContext::for_mode(mode) {
        Ok(Some(c)) => c,
        Ok(None) => return (format!("GPU: gpu = \"{}\", no adapter used; CPU path only", cfg.gpu), Value::Null),
        Err(e) => return (format!("GPU: {e}"), Value::Null),
    };
    let m = jnd_mesh::generate::terrain(triangles);
    let g = jnd_mesh::graph::Graph::from_triangles(m.positions.len(), &m.triangles);
    let csr = jnd_gpu::laplacian::CsrGraph {
        offsets: g.offsets.iter().map(|&o| o as u32).collect(),
        adj: g.adj.clone(),
        weight: g.weight.iter().map(|&w| w as f32).collect(),
    };
    let x: Vec<f32> = (0..g.len()).map(|i| ((i * 2654435761usize) % 1000) as f32 / 1000.0).collect();
    let kernel = jnd_gpu::laplacian::LaplacianKernel::new(&ctx);
    let best = |f: &mut dyn FnMut()| (0..5).map(|_| { let t = Instant::now(); f(); t.elapsed().as_secs_f64() }).fold(f64::INFINITY, f64::min);
    let mut gpu_y = Vec::new();
    let gpu_s = best(&mut || gpu_y = kernel.run(&ctx, &csr, &x).unwrap_or_default());
    let mut cpu_y = Vec::new();
    let cpu_s = best(&mut || cpu_y = jnd_gpu::laplacian::laplacian_mul_cpu(&csr, &x));
    let x64: Vec<f64> = x.iter().map(|&v| v as f64).collect();
    let mut y64 = vec![0.0; g.len()];
    let f64_s = best(&mut || g.laplacian_mul(&x64, &mut y64));
    let diff = gpu_y.iter().zip(&cpu_y).map(|(a, b)| (a - b).abs() / (1.0 + b.abs())).fold(0.0f32, f32::max);
    let line = format!(
        "Laplacian product, {} rows: GPU {} {:.2} ms (incl. transfers) | CPU twin f32 {:.2} ms | CPU f64 rayon {:.2} ms | max rel. diff GPU vs twin {:.1e}",
        g.len(), ctx.describe(), gpu_s * 1e3, cpu_s * 1e3, f64_s * 1e3, diff
    );
    let v = json!({"rows": g.len(), "device": ctx.describe(), "gpu_seconds": gpu_s, "cpu_f32_seconds": cpu_s, "cpu_f64_seconds": f64_s, "max_rel_diff": diff});
    (line, v)
}
