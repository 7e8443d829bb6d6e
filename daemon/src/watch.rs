//! `jnd watch`: the watch-folder daemon (DESIGN §2, §7).
//!
//! The inbox is scanned on every file-system event (`notify`) and at least
//! every `poll_ms` (files and folders at its top level;
//! temporary names are ignored: dot-files, `*.tmp`, `*.part`, `.~*`,
//! `*.!sync`). An entry counts as arrived once its signature — size and
//! modification time, summed over a folder's files — has not changed for
//! `settle_ms`. Then its content is hashed (BLAKE3) and submitted to the job
//! queue (`jobs.rs`) with the settings hash, so an identical re-drop is
//! skipped as done and a changed file is processed again. Each claimed job
//! has its input staged (hard-linked, or copied across file
//! systems) under `OUTBOX/.jnd/staging/`, checked against its hash, and run
//! through the same pipeline as `jnd process` (`cmd::process_asset`), whose
//! output is renamed into place whole. A failing input is retried with
//! backoff; after `max_attempts` it moves to `OUTBOX/failed/` beside
//! `NAME.error.txt`. SIGINT / SIGTERM let the running jobs finish, then the
//! daemon exits 0. A `kill -9` loses nothing: staging is cleared on start
//! and interrupted jobs run again (`JobQueue::recover`). Everything it does
//! is a `tracing` event at info level or above, with the input and event as
//! fields: text lines by default, one JSON object per line with
//! `--log-format json`.
//!
//! A sidecar `NAME.jnd.json` in the inbox makes the files it lists one
//! asset with its own settings (`asset_sidecar`); it settles, is hashed,
//! staged and failed as a whole, and its files are not assets of their own.
//!
//! Claimed jobs go through the stages of `scheduler` (prepare, then up to
//! `watch.jobs` builds at once, each with an equal share of the memory
//! budget); only the main loop touches the queue. On a terminal, a line
//! per running job and a summary line show progress (`progress`).
//!

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::Args;
use serde_json::{json, Value};

use crate::config::Config;
use crate::jobs::{JobQueue, Submitted};

#[derive(Args)]
pub struct WatchArgs {
    /// Folder to watch [default: watch.inbox of the config].
    #[arg(long)]
    pub inbox: Option<PathBuf>,
    /// Folder to write to [default: watch.outbox of the config].
    #[arg(long)]
    pub outbox: Option<PathBuf>,
    /// Quiet time after which an input counts as arrived [default: watch.settle_ms].
    #[arg(long)]
    pub settle_ms: Option<u64>,
    /// Exit once everything in the inbox is processed (for automation and tests).
    #[arg(long)]
    pub exit_when_idle: bool,
    #[arg(long)]
    pub json: bool,
}

#[derive(Args)]
pub struct StatusArgs {
    /// The daemon's outbox [default: watch.outbox of the config].
    #[arg(long)]
    pub outbox: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
}

/// Names a writer uses while a file is incomplete, and hidden files.
pub fn ignored(name: &str) -> bool {
    name.starts_with('.') || name.ends_with(".tmp") || name.ends_with(".part") || name.ends_with(".!sync") || name.ends_with(".crdownload")
}

/// (files, bytes, newest modification in ns) of a file or of a folder's files.
fn signature(path: &Path) -> std::io::Result<(u64, u64, u128)> {
    let meta = std::fs::metadata(path)?;
    let mtime = |m: &std::fs::Metadata| m.modified().ok().and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok()).map_or(0, |d| d.as_nanos());
    if meta.is_file() {
        return Ok((1, meta.len(), mtime(&meta)));
    }
    let mut sig = (0u64, 0u64, mtime(&meta));
    for e in std::fs::read_dir(path)? {
        let e = e?;
        let s = signature(&e.path())?;
        sig = (sig.0 + s.0, sig.1 + s.1, sig.2.max(s.2));
    }
    Ok(sig)
}

/// BLAKE3 of an asset's entries (inbox names, in order): each name, then
/// a file's content, or a folder's relative file names and contents in
/// name order.
pub(crate) fn content_hash(inbox: &Path, entries: &[String]) -> Result<String> {
    let mut h = blake3::Hasher::new();
    fn add(h: &mut blake3::Hasher, root: &Path, path: &Path) -> Result<()> {
        if path.is_file() {
            h.update(path.strip_prefix(root).unwrap_or(path).to_string_lossy().as_bytes());
            h.update(&[0]);
            let mut f = std::fs::File::open(path).with_context(|| format!("reading {}", path.display()))?;
            std::io::copy(&mut f, h)?;
            return Ok(());
        }
        let mut names: Vec<PathBuf> = std::fs::read_dir(path)?.filter_map(|e| e.ok().map(|e| e.path())).collect();
        names.sort();
        for n in names {
            add(h, root, &n)?;
        }
        Ok(())
    }
    for e in entries {
        h.update(e.as_bytes());
        h.update(&[0]);
        add(&mut h, &inbox.join(e), &inbox.join(e))?;
    }
    Ok(h.finalize().to_hex().to_string())
}

/// The inbox entries of the asset `name`: itself, and for a sidecar
/// `NAME.jnd.json` the files it lists (`asset_sidecar`).
pub(crate) fn asset_entries(inbox: &Path, name: &str) -> Result<Vec<String>> {
    let mut entries = vec![name.to_string()];
    if crate::asset_sidecar::is_sidecar(name) {
        let path = inbox.join(name);
        let listed: Vec<String> = std::fs::read_dir(inbox)?.filter_map(|e| e.ok()?.file_name().into_string().ok()).collect();
        let members = crate::asset_sidecar::read(&path)?.members(&path, crate::asset_sidecar::asset_stem(name), &listed)?;
        entries.extend(members);
    }
    Ok(entries)
}

/// Hard-link (or copy) `src` — a file or a folder tree — to `dst`.
pub(crate) fn stage(src: &Path, dst: &Path) -> Result<()> {
    if src.is_file() {
        return crate::asset_sidecar::link_or_copy(src, dst);
    }
    std::fs::create_dir_all(dst)?;
    for e in std::fs::read_dir(src)? {
        let e = e?;
        stage(&e.path(), &dst.join(e.file_name()))?;
    }
    Ok(())
}

/// What wakes the loop: a file-system event, or a job that finished.
pub(crate) enum Msg {
    Wake,
    /// An entry renamed into the inbox's top level: whole at once (a
    /// writer's temp-then-rename), so it need not wait out `settle_ms`.
    RenamedIn(String),
    Finished(crate::jobs::Job, Result<String, crate::scheduler::JobError>, Duration),
}

/// Jobs run at once: `watch.jobs`, or with 0 the cores, at most one per
/// 256 MiB of `memory_budget`, at least one. Each job gets an equal share
/// of the budget.
fn pool_size(cfg: &Config) -> usize {
    if cfg.watch.jobs > 0 {
        return cfg.watch.jobs;
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let by_memory = (cfg.memory_budget_bytes().unwrap_or(0) / (256 << 20)) as usize;
    cores.min(by_memory).max(1)
}

struct Seen {
    sig: (u64, u64, u128),
    since: Instant,
    submitted: Option<(u64, u64, u128)>,
    /// Renamed in, unchanged since: arrived without settling.
    renamed: bool,
}

/// What a sidecar in the inbox claims, cached by the sidecar's own
/// signature: its entries (itself first), or why they cannot be known
/// (the asset is then submitted alone and fails with that reason).
struct Claim {
    sig: (u64, u64, u128),
    entries: Result<Vec<String>, String>,
}

/// The inbox entries of `name`: a sidecar's claim, or the entry alone.
fn entries_of(claims: &HashMap<String, Claim>, name: &str) -> Vec<String> {
    match claims.get(name) {
        Some(Claim { entries: Ok(e), .. }) => e.clone(),
        _ => vec![name.to_string()],
    }
}

/// (files, bytes, newest mtime) summed over an asset's entries; `None`
/// while one is missing (a sidecar's files still on their way).
fn asset_signature(inbox: &Path, entries: &[String]) -> Option<(u64, u64, u128)> {
    let mut sig = (0u64, 0u64, 0u128);
    for e in entries {
        let s = signature(&inbox.join(e)).ok()?;
        sig = (sig.0 + s.0, sig.1 + s.1, sig.2.max(s.2));
    }
    Some(sig)
}

pub fn watch(a: &WatchArgs, cfg: &Config) -> Result<Value> {
    let inbox = a.inbox.clone().unwrap_or_else(|| PathBuf::from(&cfg.watch.inbox));
    let outbox = a.outbox.clone().unwrap_or_else(|| PathBuf::from(&cfg.watch.outbox));
    let settle = Duration::from_millis(a.settle_ms.unwrap_or(cfg.watch.settle_ms));
    let poll = Duration::from_millis(cfg.watch.poll_ms);
    std::fs::create_dir_all(&inbox).with_context(|| format!("creating inbox {}", inbox.display()))?;
    std::fs::create_dir_all(&outbox).with_context(|| format!("creating outbox {}", outbox.display()))?;
    if inbox.canonicalize()?.starts_with(outbox.canonicalize()?) || outbox.canonicalize()?.starts_with(inbox.canonicalize()?) {
        bail!("inbox {} and outbox {} must not contain each other", inbox.display(), outbox.display());
    }
    let state_dir = outbox.join(".jnd");
    let staging = state_dir.join("staging");
    // What a killed daemon left half-built is never part of the outbox.
    let _ = std::fs::remove_dir_all(&staging);
    std::fs::create_dir_all(&staging)?;
    let mut queue = JobQueue::open(&state_dir.join("jobs.sqlite"))?;
    let recovered = queue.recover()?;
    // What shapes the outputs: the version and the stage settings (not the
    // folders, timings, memory budget or GPU choice, which change no byte).
    let settings_hash =
        blake3::hash(format!("jnd {} {:?} {:?} {:?} {:?} {:?} {:?}", env!("CARGO_PKG_VERSION"), cfg.import, cfg.spectral, cfg.simplify, cfg.perceptual, cfg.lightfield, cfg.btf).as_bytes()).to_hex().to_string();
    let gpu = resolve_gpu(&cfg.gpu)?;
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop)).context("installing signal handlers")?;
    }
    tracing::info!(
        inbox = %inbox.display(), outbox = %outbox.display(), settle_ms = settle.as_millis() as u64, poll_ms = poll.as_millis() as u64, gpu = %gpu, resumed = recovered,
        "watching {} → {} (settle {} ms, poll {} ms, gpu {gpu}, {} interrupted job(s) resumed)",
        inbox.display(), outbox.display(), settle.as_millis(), poll.as_millis(), recovered
    );
    let metrics = Arc::new(crate::metrics::Metrics::default());
    if !cfg.watch.metrics_addr.is_empty() {
        let at = crate::metrics::serve(&cfg.watch.metrics_addr, Arc::clone(&metrics))?;
        tracing::info!(metrics = %at, "metrics on http://{at}/metrics, liveness on http://{at}/healthz");
    }
    // File-system events wake the loop at once; the scan every `poll_ms`
    // stays, for settling, for events a watcher misses (queue overflow,
    // network file systems) and where no watcher can be had.
    let (tx, rx) = std::sync::mpsc::channel::<Msg>();
    let wake_tx = tx.clone();
    let inbox_abs = inbox.canonicalize()?;
    let _watcher = if !cfg.watch.events {
        tracing::info!("watch.events = false: polling {} every {} ms", inbox.display(), poll.as_millis());
        None
    } else {
        use notify::Watcher;
        let made = notify::recommended_watcher(move |event: notify::Result<notify::Event>| {
            // Not on reads or metadata changes: the scan itself opens the
            // folder and its files, and staging hard-links inputs.
            let quiet = matches!(
                &event,
                Ok(notify::Event { kind: notify::EventKind::Access(_) | notify::EventKind::Modify(notify::event::ModifyKind::Metadata(_)), .. })
            );
            if quiet {
                return;
            }
            if let Ok(notify::Event { kind: notify::EventKind::Modify(notify::event::ModifyKind::Name(notify::event::RenameMode::To | notify::event::RenameMode::Both)), paths, .. }) = &event {
                let to = paths.last().filter(|p| p.parent().and_then(|d| d.canonicalize().ok()).as_deref() == Some(inbox_abs.as_path()));
                if let Some(name) = to.and_then(|p| p.file_name()?.to_str()).filter(|n| !ignored(n)) {
                    let _ = wake_tx.send(Msg::RenamedIn(name.to_string()));
                    return;
                }
            }
            let _ = wake_tx.send(Msg::Wake);
        })
        .and_then(|mut w| w.watch(&inbox, notify::RecursiveMode::Recursive).map(|_| w));
        match made {
            Ok(w) => Some(w),
            Err(e) => {
                tracing::warn!(error = %e, "no file-system events for {} ({e}); polling every {} ms", inbox.display(), poll.as_millis());
                None
            }
        }
    };
    let mut seen: HashMap<String, Seen> = HashMap::new();
    let mut claims: HashMap<String, Claim> = HashMap::new();
    let mut waiting = std::collections::HashSet::new();
    let mut renamed_in = std::collections::HashSet::new();
    let (mut processed, mut failed, mut skipped) = (0u64, 0u64, 0u64);
    let pool = pool_size(cfg);
    let mut job_cfg = cfg.clone();
    job_cfg.memory_budget = format!("{}", (cfg.memory_budget_bytes()? / pool as u64).max(1));
    let scheduler = crate::scheduler::Scheduler::start(
        pool,
        Arc::new(crate::scheduler::JobContext { inbox: inbox.clone(), outbox: outbox.clone(), staging: staging.clone(), settings_hash: settings_hash.clone(), cfg: job_cfg }),
        tx.clone(),
    );
    tracing::info!(jobs = pool, "up to {pool} job(s) at a time, {} of memory each", scheduler.memory_each());
    let mut running = 0usize;
    let summary = crate::progress::Task::new("watch");
    // Scan on an event, on the poll, or when a waiting entry settles; not
    // after every finished job (a 1 000-file inbox costs 1 000 stats a scan).
    let (mut scan_due, mut last_scan, mut settle_at) = (true, Instant::now(), None::<Instant>);
    loop {
        let stopping = stop.load(Ordering::SeqCst);
        if stopping && running == 0 {
            break;
        }
        let now = Instant::now();
        if !stopping && (scan_due || now.duration_since(last_scan) >= poll || settle_at.is_some_and(|t| now >= t)) {
            scan_due = false;
            last_scan = now;
            let mut names = Vec::new();
            for e in std::fs::read_dir(&inbox).with_context(|| format!("scanning {}", inbox.display()))? {
                let Ok(e) = e else { continue };
                let Ok(name) = e.file_name().into_string() else { continue };
                if !ignored(&name) {
                    names.push(name);
                }
            }
            // Sidecars first: the files they list are theirs, not assets of their own.
            let mut claimed = std::collections::HashSet::new();
            claims.retain(|name, _| names.contains(name));
            for name in names.iter().filter(|n| crate::asset_sidecar::is_sidecar(n)) {
                let Ok(sig) = signature(&inbox.join(name)) else { continue };
                if claims.get(name).is_none_or(|c| c.sig != sig) {
                    claims.insert(name.clone(), Claim { sig, entries: asset_entries(&inbox, name).map_err(|e| format!("{e:#}")) });
                }
                if let Some(Claim { entries: Ok(entries), .. }) = claims.get(name) {
                    claimed.extend(entries[1..].iter().cloned());
                }
            }
            let mut present = std::collections::HashSet::new();
            for name in names.into_iter().filter(|n| !claimed.contains(n)) {
                let entries = entries_of(&claims, &name);
                let Some(sig) = asset_signature(&inbox, &entries) else {
                    if waiting.insert(name.clone()) {
                        let missing: Vec<&String> = entries.iter().filter(|e| !inbox.join(e).exists()).collect();
                        tracing::info!(input = %name, event = "waiting", "{name}: waiting for {missing:?}");
                    }
                    continue;
                };
                waiting.remove(&name);
                present.insert(name.clone());
                // (Not a sidecar's group: its other files may still be arriving.)
                let renamed = renamed_in.remove(&name) && entries.len() == 1;
                let s = seen.entry(name).or_insert(Seen { sig, since: now, submitted: None, renamed });
                if s.sig != sig {
                    s.sig = sig;
                    s.since = now;
                    s.renamed = renamed;
                } else if renamed {
                    s.renamed = true;
                }
            }
            seen.retain(|name, _| present.contains(name));
            for (name, s) in seen.iter_mut() {
                if s.submitted == Some(s.sig) || (now.duration_since(s.since) < settle && !s.renamed) {
                    continue;
                }
                let entries = entries_of(&claims, name);
                let hash = match content_hash(&inbox, &entries) {
                    Ok(h) => h,
                    Err(e) => {
                        tracing::warn!(input = %name, error = %format!("{e:#}"), "{name}: {e:#} (will look again)");
                        continue;
                    }
                };
                match queue.submit(name, &hash, &settings_hash)? {
                    Submitted::New => {
                        metrics.queued.fetch_add(1, Ordering::Relaxed);
                        tracing::info!(input = %name, event = "queued", "{name}: queued")
                    }
                    Submitted::Known("done") => {
                        skipped += 1;
                        metrics.skipped.fetch_add(1, Ordering::Relaxed);
                        tracing::info!(input = %name, event = "skipped", "{name}: unchanged since it was processed; skipped")
                    }
                    Submitted::Known(_) => {}
                }
                s.submitted = Some(s.sig);
            }
        }
        while !stop.load(Ordering::SeqCst) && running < scheduler.capacity() {
            let Some(job) = queue.claim()? else { break };
            running += 1;
            scheduler.submit(job);
        }
        // (An entry past its settle time but not submitted — its hash could
        // not be read — is looked at again on the next poll.)
        let unsettled = seen
            .values()
            .filter(|s| s.submitted != Some(s.sig))
            .map(|s| Some(settle.saturating_sub(now.duration_since(s.since))).filter(|d| !d.is_zero() && !s.renamed).unwrap_or(poll))
            .min();
        settle_at = unsettled.map(|u| now + u);
        if a.exit_when_idle && unsettled.is_none() && running == 0 && !queue.busy()? {
            break;
        }
        summary.set_message(format!(
            "{}: {running} running, {} queued, {processed} done, {failed} failed, {skipped} skipped",
            inbox.display(),
            metrics.queued.load(Ordering::Relaxed).saturating_sub(running as u64)
        ));
        // Sleep until an event, the next poll, or the moment the first
        // waiting entry would have settled, whichever comes first.
        let nap = unsettled.map_or(poll, |u| u.min(poll)).max(Duration::from_millis(1));
        let mut next = rx.recv_timeout(nap).ok();
        // Events come in bursts (one write is several); take them all.
        while let Some(msg) = next.take().or_else(|| rx.try_recv().ok()) {
            let (job, result, elapsed) = match msg {
                Msg::Finished(job, result, elapsed) => (job, result, elapsed),
                Msg::RenamedIn(name) => {
                    renamed_in.insert(name);
                    scan_due = true;
                    continue;
                }
                Msg::Wake => {
                    scan_due = true;
                    continue;
                }
            };
            running -= 1;
            metrics.job_micros.fetch_add(elapsed.as_micros() as u64, Ordering::Relaxed);
            match result {
                Ok(out) => {
                    queue.done(job.id, &out)?;
                    processed += 1;
                    metrics.processed.fetch_add(1, Ordering::Relaxed);
                    let _ = metrics.queued.fetch_update(Ordering::Relaxed, Ordering::Relaxed, |q| q.checked_sub(1));
                    tracing::info!(input = %job.input, event = "done", seconds = elapsed.as_secs_f64(), output = %out, "{}: done in {:.2} s → {out}", job.input, elapsed.as_secs_f64());
                }
                Err(e) => {
                    let msg = e.message;
                    // A file that does not parse will not parse on a retry.
                    let attempts = if e.bad_input { 1 } else { cfg.watch.max_attempts };
                    let final_failure = queue.fail(job.id, &msg, attempts, cfg.watch.retry_backoff_s)?;
                    if final_failure {
                        failed += 1;
                        metrics.failed.fetch_add(1, Ordering::Relaxed);
                        let _ = metrics.queued.fetch_update(Ordering::Relaxed, Ordering::Relaxed, |q| q.checked_sub(1));
                        let report = move_to_failed(&inbox, &outbox, &job.input, &msg, job.attempts + 1);
                        tracing::error!(input = %job.input, event = "failed", error = %msg, "{}: failed for good ({msg}); {report}", job.input);
                    } else {
                        tracing::warn!(input = %job.input, event = "retry", attempt = job.attempts + 1, error = %msg, "{}: attempt {} failed ({msg}); will retry", job.input, job.attempts + 1);
                    }
                }
            }
        }
    }
    let _ = std::fs::remove_dir_all(&staging);
    let reason = if stop.load(Ordering::SeqCst) { "signal" } else { "idle" };
    tracing::info!(
        event = "stopped",
        reason,
        processed,
        failed,
        skipped,
        "stopping ({reason}): {processed} processed, {failed} failed, {skipped} skipped as unchanged"
    );
    Ok(json!({"processed": processed, "failed": failed, "skipped": skipped, "stopped_by": reason, "outbox": outbox, "gpu": gpu}))
}

/// `gpu` resolved once, at start: "cpu" or the adapter's description;
/// `require` without an adapter is an error before any job is taken. The
/// device is opened in a child process (`jnd gpu-probe`): a Vulkan driver
/// left loaded in the daemon would hold ~55 MB of an otherwise 8 MB idle
/// resident set, and no stage of the watch pipeline uses the device yet.
fn resolve_gpu(mode: &str) -> Result<String> {
    if mode == "off" {
        return Ok("cpu (gpu = \"off\")".into());
    }
    let exe = std::env::current_exe().context("locating the jnd binary")?;
    let out = std::process::Command::new(exe).args(["gpu-probe"]).stderr(std::process::Stdio::null()).output().context("probing the GPU")?;
    let found = out.status.success().then(|| String::from_utf8_lossy(&out.stdout).trim().to_string()).filter(|s| !s.is_empty());
    match (found, mode) {
        (Some(d), _) => Ok(d),
        (None, "require") => bail!("gpu = \"require\" but no GPU adapter was found (install a Vulkan driver, e.g. mesa-vulkan-drivers, or set gpu = \"auto\")"),
        (None, _) => Ok("cpu (no adapter)".into()),
    }
}

/// `jnd gpu-probe`: print the adapter's description, exit 1 without one.
pub fn gpu_probe() -> Result<Value> {
    let ctx = jnd_gpu::GpuContext::new()?;
    println!("{}", ctx.describe());
    Ok(Value::Null)
}

/// Move a failed input to `OUTBOX/failed/` and write `NAME.error.txt`; says what it did.
fn move_to_failed(inbox: &Path, outbox: &Path, input: &str, error: &str, attempts: i64) -> String {
    let failed = outbox.join("failed");
    // A sidecar's files go with it (only the sidecar when they cannot be known).
    let entries = asset_entries(inbox, input).unwrap_or_else(|_| vec![input.to_string()]);
    let report = format!(
        "input: {}\nattempts: {attempts}\nerror: {error}\n\nWhat to do: fix the input (the error names the file and the place in it), then drop it into the inbox again; an unchanged file is not retried.\n",
        entries.iter().map(|e| inbox.join(e).display().to_string()).collect::<Vec<_>>().join(", ")
    );
    let moved = std::fs::create_dir_all(&failed).is_ok()
        && entries.iter().fold(true, |ok, e| {
            let (src, dst) = (inbox.join(e), failed.join(e));
            let _ = std::fs::remove_dir_all(&dst);
            let _ = std::fs::remove_file(&dst);
            // Across file systems a rename fails: copy a file, then remove it.
            let r = std::fs::rename(&src, &dst).or_else(|e| if src.is_file() { std::fs::copy(&src, &dst).and_then(|_| std::fs::remove_file(&src)) } else { Err(e) });
            ok && r.is_ok()
        });
    let _ = crate::cmd::write_atomic(&failed.join(format!("{input}.error.txt")), report.as_bytes());
    if moved {
        format!("moved to {}", failed.join(input).display())
    } else {
        format!("left in the inbox (could not move it); report in {}", failed.join(format!("{input}.error.txt")).display())
    }
}

pub fn status(a: &StatusArgs, cfg: &Config) -> Result<Value> {
    let outbox = a.outbox.clone().unwrap_or_else(|| PathBuf::from(&cfg.watch.outbox));
    let db = outbox.join(".jnd").join("jobs.sqlite");
    if !db.is_file() {
        bail!("{}: no job queue (has `jnd watch` run with this outbox?)", db.display());
    }
    let q = JobQueue::open(&db)?;
    let counts = q.counts()?;
    let recent = q.recent(10)?;
    eprintln!("{}: {}", db.display(), counts.iter().map(|(s, n)| format!("{n} {s}")).collect::<Vec<_>>().join(", "));
    for (input, state, attempts, error, output) in &recent {
        eprintln!(
            "  {state:<8} {input} (attempts {attempts}){}{}",
            output.as_deref().map(|o| format!(" → {o}")).unwrap_or_default(),
            error.as_deref().map(|e| format!(": {e}")).unwrap_or_default()
        );
    }
    Ok(json!({
        "jobs": counts.iter().map(|(s, n)| (s.clone(), json!(n))).collect::<serde_json::Map<String, Value>>(),
        "recent": recent.iter().map(|(i, s, a, e, o)| json!({"input": i, "state": s, "attempts": a, "error": e, "output": o})).collect::<Vec<_>>(),
    }))
}
