//! The daemon's metrics endpoint: Prometheus text at `/metrics` and a
//! liveness answer at `/healthz`, on one address (config
//! `watch.metrics_addr`, empty = off; jnd's default binds nothing). A plain
//! HTTP/1.1 server on a background thread: one short request per
//! connection, `GET` only, anything else gets 404 or 405.
//!
//! Metrics (counters since start, gauges now): `jnd_jobs_processed_total`,
//! `jnd_jobs_failed_total`, `jnd_jobs_skipped_total`,
//! `jnd_job_seconds_total` (time spent in jobs), `jnd_jobs_queued`
//! (submitted, not yet finished), `jnd_up` (1).

use std::io::{BufRead, BufReader, Write};
use std::net::{SocketAddr, TcpListener};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use anyhow::{Context, Result};

#[derive(Default)]
pub struct Metrics {
    pub processed: AtomicU64,
    pub failed: AtomicU64,
    pub skipped: AtomicU64,
    /// Microseconds spent in jobs.
    pub job_micros: AtomicU64,
    pub queued: AtomicU64,
}

impl Metrics {
    pub fn render(&self) -> String {
        let g = |a: &AtomicU64| a.load(Ordering::Relaxed);
        format!(
            "# HELP jnd_up The daemon is running.\n# TYPE jnd_up gauge\njnd_up 1\n\
             # HELP jnd_jobs_processed_total Jobs done since start.\n# TYPE jnd_jobs_processed_total counter\njnd_jobs_processed_total {}\n\
             # HELP jnd_jobs_failed_total Jobs failed for good since start.\n# TYPE jnd_jobs_failed_total counter\njnd_jobs_failed_total {}\n\
             # HELP jnd_jobs_skipped_total Inputs skipped as already done since start.\n# TYPE jnd_jobs_skipped_total counter\njnd_jobs_skipped_total {}\n\
             # HELP jnd_job_seconds_total Seconds spent running jobs since start.\n# TYPE jnd_job_seconds_total counter\njnd_job_seconds_total {:.6}\n\
             # HELP jnd_jobs_queued Jobs this daemon submitted since start and has not finished.\n# TYPE jnd_jobs_queued gauge\njnd_jobs_queued {}\n",
            g(&self.processed),
            g(&self.failed),
            g(&self.skipped),
            g(&self.job_micros) as f64 / 1e6,
            g(&self.queued)
        )
    }
}

/// Bind `addr` and serve on a background thread; returns the bound address.
pub fn serve(addr: &str, metrics: Arc<Metrics>) -> Result<SocketAddr> {
    let listener = TcpListener::bind(addr).with_context(|| format!("binding the metrics endpoint to {addr}"))?;
    let bound = listener.local_addr()?;
    std::thread::Builder::new().name("jnd-metrics".into()).spawn(move || {
        for stream in listener.incoming() {
            let Ok(mut stream) = stream else { continue };
            let _ = stream.set_read_timeout(Some(std::time::Duration::from_secs(2)));
            let mut line = String::new();
            if BufReader::new(&stream).read_line(&mut line).is_err() {
                continue;
            }
            let mut parts = line.split_whitespace();
            let (method, path) = (parts.next().unwrap_or(""), parts.next().unwrap_or(""));
            let (status, ctype, body) = match (method, path) {
                ("GET", "/metrics") => ("200 OK", "text/plain; version=0.0.4", metrics.render()),
                ("GET", "/healthz") => ("200 OK", "text/plain", "ok\n".to_string()),
                ("GET", _) => ("404 Not Found", "text/plain", "not found\n".to_string()),
                _ => ("405 Method Not Allowed", "text/plain", "GET only\n".to_string()),
            };
            let _ = write!(stream, "HTTP/1.1 {status}\r\nContent-Type: {ctype}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}", body.len());
        }
    })?;
    Ok(bound)
}
