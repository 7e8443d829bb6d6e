//! `jnd`: the command line (DESIGN §3).
//!
//! Every command: `--json` prints exactly one JSON object on stdout, human
//! text goes to stderr; exit code 0 on success, 1 when the work failed, 2 on
//! bad usage. Only this crate knows about files-as-jobs, folders and
//! configuration; the work itself lives in the library crates.

mod asset_sidecar;
mod bench;
mod bench_btf;
mod bench_client;
mod bench_perceptual;
mod bench_lightfield;
mod bench_simplify;
mod cmd;
mod cmd_btf;
mod cmd_lightfield;
mod cmd_pm;
mod cmd_view;
mod config;
mod jobs;
mod metrics;
mod pipeline;
mod progress;
mod rss;
mod scheduler;
mod serve;
mod vertex_cache;
mod watch;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "jnd", version, about = "Streaming, out-of-core mesh and texture processing")]
struct Cli {
    /// Configuration file layered over the embedded defaults.
    #[arg(long, global = true)]
    config: Option<PathBuf>,
    /// Log lines as text (human) or one JSON object per line (json), on stderr.
    #[arg(long, global = true, default_value = "human", value_parser = ["human", "json"])]
    log_format: String,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Ingest a mesh into a memory-mapped store, reordered.
    Import(cmd::ImportArgs),
    /// Counts, bounds, components, defects and stream layout of a mesh or store.
    Stats(cmd::StatsArgs),
    /// Write a synthetic mesh (sphere, torus, terrain, noisy-scan).
    Gen(cmd::GenArgs),
    /// Watch a folder and process what arrives in it (the daemon).
    Watch(watch::WatchArgs),
    /// Serve a folder (an outbox) over HTTP with byte ranges.
    Serve(serve::ServeArgs),
    /// Jobs of a watch daemon's outbox: counts per state and the latest.
    Status(watch::StatusArgs),
    /// Print the GPU adapter jnd would use (exit 1 when there is none).
    #[command(hide = true)]
    GpuProbe,
    /// Run the pipeline once on files, writing results to the outbox.
    Process(cmd::ProcessArgs),
    /// Export a store to PLY, OBJ, OFF or GLB.
    Export(cmd::ExportArgs),
    /// Build a progressive mesh (.jpm) by edge collapse.
    Simplify(cmd_pm::SimplifyArgs),
    /// Write one level of a .jpm as a mesh file.
    Extract(cmd_pm::ExtractArgs),
    /// Build a light-field pack from a folder of directional HDR images.
    Lightfield(cmd_lightfield::LightfieldArgs),
    /// Reconstruct a light-field pack under a light direction.
    Relight(cmd_lightfield::RelightArgs),
    /// Decompose a BTF folder into a g-BRDF bundle.
    Btf(cmd_btf::BtfArgs),
    /// Render a g-BRDF bundle under a light and a view.
    Render(cmd_btf::RenderArgs),
    /// Validate a (possibly edited) g-BRDF bundle and re-render its preview.
    #[command(name = "gbrdf-check")]
    GbrdfCheck(cmd_btf::CheckArgs),
    /// Refine a .jpm (file or URL) for one camera, fetching only what it needs.
    View(cmd_view::ViewArgs),
    /// Run-time-versus-quality tables for a stage.
    Bench(bench::BenchArgs),
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    // The daemon logs what it does at info level; one-shot commands only warnings
    // (their results are the output). JND_LOG overrides either.
    let default_level = if matches!(cli.command, Command::Watch(_) | Command::Serve(_)) { "info" } else { "warn" };
    let filter = tracing_subscriber::EnvFilter::try_from_env("JND_LOG").unwrap_or_else(|_| default_level.into());
    use std::io::IsTerminal;
    let logs = tracing_subscriber::fmt().with_writer(progress::LogWriter).with_env_filter(filter).with_ansi(std::io::stderr().is_terminal());
    if cli.log_format == "json" {
        logs.json().flatten_event(true).with_current_span(false).init();
    } else {
        logs.with_target(false).init();
    }
    let cfg = match config::Config::load(cli.config.as_deref()) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("jnd: {e:#}");
            return ExitCode::from(2);
        }
    };
    let (json, result) = match &cli.command {
        Command::Import(a) => (a.json, cmd::import(a, &cfg)),
        Command::Stats(a) => (a.json, cmd::stats(a, &cfg)),
        Command::Gen(a) => (a.json, cmd::gen(a, &cfg)),
        Command::Process(a) => (a.json, cmd::process(a, &cfg)),
        Command::Watch(a) => (a.json, watch::watch(a, &cfg)),
        Command::Status(a) => (a.json, watch::status(a, &cfg)),
        Command::Serve(a) => (a.json, serve::serve(a, &cfg)),
        Command::GpuProbe => (false, watch::gpu_probe()),
        Command::Export(a) => (a.json, cmd::export(a)),
        Command::Simplify(a) => (a.json, cmd_pm::simplify(a, &cfg)),
        Command::Extract(a) => (a.json, cmd_pm::extract(a)),
        Command::Lightfield(a) => (a.json, cmd_lightfield::lightfield(a, &cfg)),
        Command::Relight(a) => (a.json, cmd_lightfield::relight(a, &cfg)),
        Command::View(a) => (a.json, cmd_view::view(a, &cfg)),
        Command::Btf(a) => (a.json, cmd_btf::btf(a, &cfg)),
        Command::Render(a) => (a.json, cmd_btf::render(a, &cfg)),
        Command::GbrdfCheck(a) => (a.json, cmd_btf::check(a)),
        Command::Bench(a) => (a.json, bench::run(a, &cfg)),
    };
    match result {
        Ok(out) => {
            if json {
                println!("{out}");
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("jnd: error: {e:#}");
            if json {
                match e.downcast_ref::<cmd::PartialFailure>() {
                    Some(p) => println!("{}", p.json),
                    None => println!("{}", serde_json::json!({ "error": format!("{e:#}") })),
                }
            }
            ExitCode::from(1)
        }
    }
}
