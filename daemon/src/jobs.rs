//! The crash-safe job queue of `jnd watch`: one SQLite database
//! (`OUTBOX/.jnd/jobs.sqlite`, WAL, `synchronous = FULL`).
//!
//! A job is an input (its path relative to the inbox), the hash of its
//! content and the hash of the settings it runs with; the three together
//! are unique, so submitting the same input unchanged is a no-op and a
//! changed input (or changed settings) is a new job. States: `pending` →
//! `running` → `done` | `failed`; a failure before `max_attempts` goes back
//! to `pending` with an exponential backoff. Every transition is one
//! transaction, so a `kill -9` leaves the database at a transition; on
//! start-up `recover` turns `running` jobs (those a killed daemon was
//! working on) back into `pending`, and they run again. Outputs are renamed
//! into place whole before a job is marked done, so a job whose output is
//! visible but not marked runs again and replaces it with identical bytes.
//! A write that finds the disk full waits for space for up to
//! `FULL_DISK_WAIT` (a failed job's staging is being removed) before it
//! fails.

use std::path::Path;

use anyhow::{Context, Result};
use rusqlite::{params, Connection, OptionalExtension};

pub struct JobQueue {
    conn: Connection,
}

#[derive(Debug, Clone)]
pub struct Job {
    pub id: i64,
    pub input: String,
    pub content_hash: String,
    pub attempts: i64,
}

/// What `submit` did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Submitted {
    New,
    /// The same input, content and settings are already queued, running, done or failed.
    Known(&'static str),
}

/// How long a write waits out a full disk before it fails: the space a
/// failed job's staging held comes back as it is removed.
const FULL_DISK_WAIT: std::time::Duration = std::time::Duration::from_secs(3);

/// Run a write, retrying while SQLite reports the disk full (up to
/// `FULL_DISK_WAIT`); other errors, and a disk still full, are returned.
fn while_full<T>(mut write: impl FnMut() -> rusqlite::Result<T>) -> rusqlite::Result<T> {
    let start = std::time::Instant::now();
    loop {
        match write() {
            Err(rusqlite::Error::SqliteFailure(e, _)) if e.code == rusqlite::ErrorCode::DiskFull && start.elapsed() < FULL_DISK_WAIT => {
                std::thread::sleep(std::time::Duration::from_millis(50));
            }
            other => return other,
        }
    }
}

fn now() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}

impl JobQueue {
    pub fn open(path: &Path) -> Result<JobQueue> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        let conn = Connection::open(path).with_context(|| format!("opening job queue {}", path.display()))?;
        conn.busy_timeout(std::time::Duration::from_secs(10))?;
        conn.pragma_update(None, "journal_mode", "WAL")?;
        conn.pragma_update(None, "synchronous", "FULL")?;
        conn.execute_batch(
            "CREATE TABLE IF NOT EXISTS jobs (
                id INTEGER PRIMARY KEY,
                input TEXT NOT NULL,
                content_hash TEXT NOT NULL,
                settings_hash TEXT NOT NULL,
                state TEXT NOT NULL CHECK (state IN ('pending', 'running', 'done', 'failed')),
                attempts INTEGER NOT NULL DEFAULT 0,
                not_before REAL NOT NULL DEFAULT 0,
                error TEXT,
                output TEXT,
                created REAL NOT NULL,
                updated REAL NOT NULL,
                UNIQUE (input, content_hash, settings_hash)
            );
            CREATE INDEX IF NOT EXISTS jobs_state ON jobs (state, not_before, id);",
        )
        .context("creating the jobs table")?;
        Ok(JobQueue { conn })
    }

    /// Jobs a killed daemon left `running` go back to `pending`. Returns how many.
    pub fn recover(&self) -> Result<usize> {
        Ok(while_full(|| self.conn.execute("UPDATE jobs SET state = 'pending', updated = ?1 WHERE state = 'running'", params![now()]))?)
    }

    pub fn submit(&self, input: &str, content_hash: &str, settings_hash: &str) -> Result<Submitted> {
        let t = now();
        let n = while_full(|| {
            self.conn.execute(
                "INSERT OR IGNORE INTO jobs (input, content_hash, settings_hash, state, created, updated) VALUES (?1, ?2, ?3, 'pending', ?4, ?4)",
                params![input, content_hash, settings_hash, t],
            )
        })?;
        if n == 1 {
            return Ok(Submitted::New);
        }
        let state: String = self.conn.query_row(
            "SELECT state FROM jobs WHERE input = ?1 AND content_hash = ?2 AND settings_hash = ?3",
            params![input, content_hash, settings_hash],
            |r| r.get(0),
        )?;
        Ok(Submitted::Known(match state.as_str() {
            "done" => "done",
            "failed" => "failed",
            "running" => "running",
            _ => "pending",
        }))
    }

    /// The oldest pending job whose backoff has passed, now `running`.
    pub fn claim(&mut self) -> Result<Option<Job>> {
        Ok(while_full(|| Self::claim_once(&mut self.conn))?)
    }

    fn claim_once(conn: &mut Connection) -> rusqlite::Result<Option<Job>> {
        let tx = conn.transaction()?;
        let job = tx
            .query_row(
                "SELECT id, input, content_hash, attempts FROM jobs WHERE state = 'pending' AND not_before <= ?1 ORDER BY id LIMIT 1",
                params![now()],
                |r| Ok(Job { id: r.get(0)?, input: r.get(1)?, content_hash: r.get(2)?, attempts: r.get(3)? }),
            )
            .optional()?;
        if let Some(j) = &job {
            tx.execute("UPDATE jobs SET state = 'running', updated = ?2 WHERE id = ?1", params![j.id, now()])?;
        }
        tx.commit()?;
        Ok(job)
    }

    pub fn done(&self, id: i64, output: &str) -> Result<()> {
        while_full(|| self.conn.execute("UPDATE jobs SET state = 'done', output = ?2, error = NULL, updated = ?3 WHERE id = ?1", params![id, output, now()]))?;
        Ok(())
    }

    /// Record a failure: back to `pending` after `backoff_s · 2^(attempts − 1)`
    /// seconds, or `failed` once `max_attempts` are used. Returns true when
    /// the job failed for good.
    pub fn fail(&self, id: i64, error: &str, max_attempts: i64, backoff_s: f64) -> Result<bool> {
        let attempts = self.conn.query_row("SELECT attempts FROM jobs WHERE id = ?1", params![id], |r| r.get::<_, i64>(0))? + 1;
        let final_failure = attempts >= max_attempts;
        let state = if final_failure { "failed" } else { "pending" };
        let not_before = now() + backoff_s * 2f64.powi((attempts - 1).clamp(0, 16) as i32);
        while_full(|| {
            self.conn.execute(
                "UPDATE jobs SET state = ?2, attempts = ?3, error = ?4, not_before = ?5, updated = ?6 WHERE id = ?1",
                params![id, state, attempts, error, not_before, now()],
            )
        })?;
        Ok(final_failure)
    }

    /// Whether any job is pending (claimable now or after its backoff) or running.
    pub fn busy(&self) -> Result<bool> {
        Ok(self.conn.query_row("SELECT EXISTS (SELECT 1 FROM jobs WHERE state IN ('pending', 'running'))", [], |r| r.get(0))?)
    }

    /// Jobs per state.
    pub fn counts(&self) -> Result<Vec<(String, i64)>> {
        let mut st = self.conn.prepare("SELECT state, COUNT(*) FROM jobs GROUP BY state ORDER BY state")?;
        let rows = st.query_map([], |r| Ok((r.get(0)?, r.get(1)?)))?;
        Ok(rows.collect::<Result<_, _>>()?)
    }

    /// The most recent jobs: (input, state, attempts, error, output).
    pub fn recent(&self, limit: i64) -> Result<Vec<(String, String, i64, Option<String>, Option<String>)>> {
        let mut st = self.conn.prepare("SELECT input, state, attempts, error, output FROM jobs ORDER BY updated DESC, id DESC LIMIT ?1")?;
        let rows = st.query_map(params![limit], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?, r.get(4)?)))?;
        Ok(rows.collect::<Result<_, _>>()?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transitions_dedup_backoff_and_recovery() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("q.sqlite");
        let mut q = JobQueue::open(&p).unwrap();
        assert_eq!(q.submit("a.ply", "h1", "s").unwrap(), Submitted::New);
        assert_eq!(q.submit("a.ply", "h1", "s").unwrap(), Submitted::Known("pending"));
        assert_eq!(q.submit("a.ply", "h2", "s").unwrap(), Submitted::New, "changed content is a new job");
        let j = q.claim().unwrap().unwrap();
        assert_eq!((j.input.as_str(), j.content_hash.as_str()), ("a.ply", "h1"));
        q.done(j.id, "out/a").unwrap();
        assert_eq!(q.submit("a.ply", "h1", "s").unwrap(), Submitted::Known("done"));
        let j2 = q.claim().unwrap().unwrap();
        assert!(!q.fail(j2.id, "boom", 2, 3600.0).unwrap());
        assert!(q.claim().unwrap().is_none(), "backoff holds the retry");
        drop(q);
        // A daemon killed while running a job: the job comes back.
        let mut q = JobQueue::open(&p).unwrap();
        q.conn.execute("UPDATE jobs SET not_before = 0", []).unwrap();
        let j3 = q.claim().unwrap().unwrap();
        assert_eq!(j3.id, j2.id);
        drop(q);
        let mut q = JobQueue::open(&p).unwrap();
        assert_eq!(q.recover().unwrap(), 1);
        let j4 = q.claim().unwrap().unwrap();
        assert!(q.fail(j4.id, "boom again", 2, 0.0).unwrap(), "second attempt of two fails for good");
        assert!(!q.busy().unwrap());
        assert_eq!(q.counts().unwrap(), vec![("done".to_string(), 1), ("failed".to_string(), 1)]);
    }
}
