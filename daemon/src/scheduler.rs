//! The watch daemon's job pipeline: claimed jobs flow through two stages
//! connected by crossbeam channels.
//!
//! ```text
//! main loop ──claim──▶ prepare (1 thread: stage the inputs, check the hash)
//!                        ──bounded(1)──▶ build (`pool` threads: the planner's stages)
//!                                          ──▶ main loop (done / failed)
//! ```
//!
//! `prepare` hard-links (or copies) an asset's entries under
//! `OUTBOX/.jnd/staging/in-ID/` and checks them against the hash the job was
//! queued with; that read of the whole input overlaps the build of the
//! jobs before it. The bounded channel keeps at most one prepared job
//! waiting, so [`Scheduler::capacity`] (`pool + 1`) jobs are claimed at
//! once. Every outcome, from either stage, reaches the main loop as
//! `Msg::Finished`; only the main loop touches the queue. A staged copy is
//! removed when its job ends, whatever the outcome.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Result};
use crossbeam_channel::{bounded, unbounded, Receiver, Sender};
use serde_json::json;

use crate::config::Config;
use crate::jobs::Job;
use crate::watch::Msg;

/// What every job shares: the folders, the settings hash and the
/// configuration (with each job's share of the memory budget).
pub struct JobContext {
    pub inbox: PathBuf,
    pub outbox: PathBuf,
    pub staging: PathBuf,
    pub settings_hash: String,
    pub cfg: Config,
}

/// A job's failure: the message (naming the inbox file) and whether the
/// input itself is at fault (see [`crate::cmd::is_bad_input`]).
pub struct JobError {
    pub message: String,
    pub bad_input: bool,
}

/// A job whose inputs are staged and checked.
struct Prepared {
    job: Job,
    started: Instant,
    dir: PathBuf,
}

pub struct Scheduler {
    claimed: Sender<Job>,
    pool: usize,
    memory_each: String,
}

impl Scheduler {
    /// Start the stage threads; they end when the scheduler is dropped
    /// and their channels drain.
    pub fn start(pool: usize, ctx: Arc<JobContext>, finished: mpsc::Sender<Msg>) -> Scheduler {
        let (claimed, claimed_rx) = unbounded::<Job>();
        let (prepared, prepared_rx) = bounded::<Prepared>(1);
        {
            let (ctx, finished) = (Arc::clone(&ctx), finished.clone());
            std::thread::Builder::new().name("jnd-prepare".into()).spawn(move || prepare_stage(&ctx, claimed_rx, prepared, finished)).expect("spawning the prepare stage");
        }
        for i in 0..pool {
            let (ctx, rx, finished) = (Arc::clone(&ctx), prepared_rx.clone(), finished.clone());
            std::thread::Builder::new().name(format!("jnd-build-{i}")).spawn(move || build_stage(&ctx, rx, finished)).expect("spawning a build stage");
        }
        Scheduler { claimed, pool, memory_each: ctx.cfg.memory_budget.clone() }
    }

    /// Jobs to hold claimed at once: one per build thread and one being prepared.
    pub fn capacity(&self) -> usize {
        self.pool + 1
    }

    pub fn memory_each(&self) -> &str {
        &self.memory_each
    }

    pub fn submit(&self, job: Job) {
        // The stage threads live as long as the scheduler.
        let _ = self.claimed.send(job);
    }
}

fn prepare_stage(ctx: &JobContext, claimed: Receiver<Job>, prepared: Sender<Prepared>, finished: mpsc::Sender<Msg>) {
    for job in claimed {
        let started = Instant::now();
        let dir = ctx.staging.join(format!("in-{}", job.id));
        match prepare(&job, &ctx.inbox, &dir) {
            Ok(()) => {
                if let Err(back) = prepared.send(Prepared { job, started, dir }) {
                    let p = back.into_inner();
                    let _ = std::fs::remove_dir_all(&p.dir);
                    return;
                }
            }
            Err(e) => {
                let _ = std::fs::remove_dir_all(&dir);
                let _ = finished.send(Msg::Finished(job, Err(job_error(&e, &dir, &ctx.inbox)), started.elapsed()));
            }
        }
    }
}

fn build_stage(ctx: &JobContext, prepared: Receiver<Prepared>, finished: mpsc::Sender<Msg>) {
    for p in prepared {
        let result = build(&p.job, &p.dir, ctx).map_err(|e| job_error(&e, &p.dir, &ctx.inbox));
        let _ = std::fs::remove_dir_all(&p.dir);
        let _ = finished.send(Msg::Finished(p.job, result, p.started.elapsed()));
    }
}

/// Stage the asset's entries into `dir` and check them against the hash
/// the job was queued with.
fn prepare(job: &Job, inbox: &Path, dir: &Path) -> Result<()> {
    if !inbox.join(&job.input).exists() {
        bail!("{} is no longer in the inbox", job.input);
    }
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir)?;
    let entries = crate::watch::asset_entries(inbox, &job.input)?;
    for e in &entries {
        crate::watch::stage(&inbox.join(e), &dir.join(e))?;
    }
    if crate::watch::content_hash(dir, &entries)? != job.content_hash {
        bail!("{} changed after it settled; its new content is queued when it settles again", job.input);
    }
    Ok(())
}

/// Run the staged asset through the pipeline; the output folder it made.
fn build(job: &Job, dir: &Path, ctx: &JobContext) -> Result<String> {
    let src = ctx.inbox.join(&job.input);
    let mut extra = serde_json::Map::new();
    extra.insert("content_hash".into(), json!(job.content_hash));
    extra.insert("settings_hash".into(), json!(ctx.settings_hash));
    crate::cmd::process_asset(&dir.join(&job.input), &src, &ctx.outbox, &ctx.staging, &ctx.cfg, extra)?;
    Ok(ctx.outbox.join(crate::cmd::asset_name(&src)).display().to_string())
}

/// Errors name the inbox files, not their staged copies.
fn job_error(e: &anyhow::Error, dir: &Path, inbox: &Path) -> JobError {
    JobError { message: format!("{e:#}").replace(&dir.display().to_string(), &inbox.display().to_string()), bad_input: crate::cmd::is_bad_input(e) }
}
