//! `jnd serve DIR`: the outbox over HTTP for viewers and the streaming
//! client (DESIGN §3, docs/serve.md).
//!
//! `GET`/`HEAD /PATH` sends the file `DIR/PATH` with byte ranges
//! (`Range: bytes=…`, RFC 9110 §14: one range → 206 with `Content-Range`;
//! several → `multipart/byteranges`, up to [`MAX_PARTS`] parts and
//! [`MAX_MULTIPART_BYTES`] in all, else the whole file; none satisfiable →
//! 416), validators (`ETag` from inode, size and modification time;
//! `Last-Modified`), the conditionals `If-None-Match`, `If-Modified-Since`
//! and `If-Range`, and CORS for browser viewers. `GET /` lists the assets
//! (folders with a `manifest.json`) as JSON.
//!
//! Only files under DIR are served: the percent-decoded path may not hold
//! `..`, `.` or hidden (`.name`) components, backslashes or NUL, and its
//! canonical form must stay under DIR's, so a symlink cannot lead out.
//! Anything else is 404 (400 for a path that does not decode). Bodies are
//! streamed from the file; only multipart answers are assembled in memory,
//! within their cap. Binds 127.0.0.1 by default; SIGINT/SIGTERM stop it.

use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use axum::body::Body;
use axum::extract::{Request, State};
use axum::http::{header, HeaderMap, HeaderValue, Method, StatusCode};
use axum::response::{IntoResponse, Response};
use clap::Args;
use serde_json::{json, Value};
use tokio::io::{AsyncReadExt, AsyncSeekExt};

use crate::config::Config;

/// Most parts of one multipart/byteranges answer.
pub const MAX_PARTS: usize = 64;
/// Most bytes one multipart answer holds (it is assembled in memory).
pub const MAX_MULTIPART_BYTES: u64 = 16 << 20;

#[derive(Args)]
pub struct ServeArgs {
    /// Folder to serve (an outbox).
    pub dir: PathBuf,
    /// Address to listen on [default: serve.addr of the config]; port 0 picks a free one.
    #[arg(long)]
    pub addr: Option<String>,
    #[arg(long)]
    pub json: bool,
}

struct Served {
    root: PathBuf,
    requests: AtomicU64,
    bytes: AtomicU64,
}

pub fn serve(a: &ServeArgs, cfg: &Config) -> Result<Value> {
    let root = a.dir.canonicalize().with_context(|| format!("{}: no such folder", a.dir.display()))?;
    if !root.is_dir() {
        bail!("{}: not a folder", a.dir.display());
    }
    let addr = a.addr.clone().unwrap_or_else(|| cfg.serve.addr.clone());
    let cors = cors_layer(&cfg.serve.cors_origin)?;
    let runtime = tokio::runtime::Builder::new_multi_thread().enable_all().build().context("starting the HTTP runtime")?;
    let state = Arc::new(Served { root: root.clone(), requests: AtomicU64::new(0), bytes: AtomicU64::new(0) });
    let bound = runtime.block_on(async {
        let listener = tokio::net::TcpListener::bind(&addr).await.with_context(|| format!("listening on {addr}"))?;
        let bound = listener.local_addr()?;
        if !bound.ip().is_loopback() {
            tracing::warn!(addr = %bound, "serving on {bound}, reachable beyond this machine: every file under {} is readable there", root.display());
        }
        tracing::info!(addr = %bound, dir = %root.display(), "serving {} on http://{bound}/", root.display());
        eprintln!("jnd serve: {} on http://{bound}/ (Ctrl-C stops)", root.display());
        let app = axum::Router::new().fallback(handle).with_state(Arc::clone(&state)).layer(cors);
        axum::serve(listener, app).with_graceful_shutdown(stop_signal()).await.context("serving")?;
        anyhow::Ok(bound)
    })?;
    let (requests, bytes) = (state.requests.load(Ordering::Relaxed), state.bytes.load(Ordering::Relaxed));
    tracing::info!(requests, bytes, "stopped after {requests} requests, {bytes} body bytes");
    Ok(json!({"dir": root, "addr": bound.to_string(), "requests": requests, "bytes": bytes}))
}

fn cors_layer(origin: &str) -> Result<tower_http::cors::CorsLayer> {
    use tower_http::cors::{AllowOrigin, CorsLayer};
    let allow = match origin {
        "*" => AllowOrigin::any(),
        o => AllowOrigin::exact(HeaderValue::from_str(o).with_context(|| format!("serve.cors_origin = {o:?} is not a header value"))?),
    };
    Ok(CorsLayer::new()
        .allow_origin(allow)
        .allow_methods([Method::GET, Method::HEAD])
        .allow_headers([header::RANGE, header::IF_NONE_MATCH, header::IF_MODIFIED_SINCE, header::IF_RANGE])
        .expose_headers([header::CONTENT_RANGE, header::ACCEPT_RANGES, header::CONTENT_LENGTH, header::ETAG, header::LAST_MODIFIED]))
}

async fn stop_signal() {
    use tokio::signal::unix::{signal, SignalKind};
    let (Ok(mut int), Ok(mut term)) = (signal(SignalKind::interrupt()), signal(SignalKind::terminate())) else {
        return std::future::pending().await;
    };
    tokio::select! {
        _ = int.recv() => {}
        _ = term.recv() => {}
    }
}

fn status(code: StatusCode, msg: &str) -> Response {
    (code, [(header::CONTENT_TYPE, "text/plain; charset=utf-8")], format!("{msg}\n")).into_response()
}

async fn handle(State(s): State<Arc<Served>>, req: Request) -> Response {
    s.requests.fetch_add(1, Ordering::Relaxed);
    let head = req.method() == Method::HEAD;
    if req.method() != Method::GET && !head {
        let mut r = status(StatusCode::METHOD_NOT_ALLOWED, "only GET and HEAD");
        r.headers_mut().insert(header::ALLOW, HeaderValue::from_static("GET, HEAD"));
        return r;
    }
    let raw = req.uri().path().to_string();
    if raw == "/" {
        let root = s.root.clone();
        return match tokio::task::spawn_blocking(move || list_assets(&root)).await {
            Ok(Ok(v)) => ([(header::CONTENT_TYPE, "application/json")], v.to_string()).into_response(),
            _ => status(StatusCode::INTERNAL_SERVER_ERROR, "could not list the assets"),
        };
    }
    let path = match resolve(&s.root, &raw) {
        Ok(p) => p,
        Err(Refused::BadPath) => return status(StatusCode::BAD_REQUEST, "the path does not decode"),
        Err(Refused::NotFound) => return status(StatusCode::NOT_FOUND, "not found"),
    };
    let r = send_file(&path, req.headers(), head).await;
    if let Some(n) = r.headers().get(header::CONTENT_LENGTH).and_then(|v| v.to_str().ok()?.parse::<u64>().ok()) {
        if !head {
            s.bytes.fetch_add(n, Ordering::Relaxed);
        }
    }
    tracing::debug!(path = %raw, status = r.status().as_u16(), "{} {raw} → {}", req.method(), r.status());
    r
}

#[derive(Debug, PartialEq)]
enum Refused {
    BadPath,
    NotFound,
}

/// The file a request path names under `root` (canonical), or why not.
fn resolve(root: &Path, raw: &str) -> Result<PathBuf, Refused> {
    let decoded = percent_decode(raw).ok_or(Refused::BadPath)?;
    let text = String::from_utf8(decoded).map_err(|_| Refused::BadPath)?;
    if text.contains('\0') || text.contains('\\') {
        return Err(Refused::NotFound);
    }
    let mut p = root.to_path_buf();
    for c in text.split('/').filter(|c| !c.is_empty()) {
        if c == "." || c == ".." || c.starts_with('.') {
            return Err(Refused::NotFound);
        }
        p.push(c);
    }
    let real = p.canonicalize().map_err(|_| Refused::NotFound)?;
    if !real.starts_with(root) || !real.is_file() {
        return Err(Refused::NotFound);
    }
    Ok(real)
}

fn percent_decode(s: &str) -> Option<Vec<u8>> {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' {
            let hex = std::str::from_utf8(b.get(i + 1..i + 3)?).ok()?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            i += 3;
        } else {
            out.push(b[i]);
            i += 1;
        }
    }
    Some(out)
}

/// Byte ranges of a `Range` header for a body of `len` bytes: `None` when
/// the header is not a bytes range set (then it is ignored), else the
/// satisfiable ranges as inclusive `(first, last)` (empty: 416).
pub fn parse_ranges(value: &str, len: u64) -> Option<Vec<(u64, u64)>> {
    let set = value.trim().strip_prefix("bytes=")?;
    let mut out = Vec::new();
    for spec in set.split(',') {
        let (a, b) = spec.trim().split_once('-')?;
        let (a, b) = (a.trim(), b.trim());
        let range = if a.is_empty() {
            let n: u64 = b.parse().ok()?;
            (n > 0 && len > 0).then(|| (len.saturating_sub(n), len - 1))
        } else {
            let first: u64 = a.parse().ok()?;
            let last = if b.is_empty() { u64::MAX } else { b.parse().ok()? };
            if last < first {
                return None;
            }
            (first < len).then(|| (first, last.min(len - 1)))
        };
        out.extend(range);
    }
    Some(out)
}

struct Validators {
    etag: String,
    modified: i64,
}

fn validators(meta: &std::fs::Metadata) -> Validators {
    Validators { etag: format!("\"{:x}-{:x}-{:x}\"", meta.ino(), meta.len(), meta.mtime() as u64 * 1_000_000_000 + meta.mtime_nsec() as u64), modified: meta.mtime() }
}

/// `If-None-Match` (weak comparison, `*`) or, without it, `If-Modified-Since`.
fn not_modified(h: &HeaderMap, v: &Validators) -> bool {
    if let Some(inm) = h.get(header::IF_NONE_MATCH).and_then(|x| x.to_str().ok()) {
        return inm.split(',').map(|t| t.trim().trim_start_matches("W/")).any(|t| t == "*" || t == v.etag);
    }
    h.get(header::IF_MODIFIED_SINCE).and_then(|x| x.to_str().ok()).and_then(parse_http_date).is_some_and(|since| v.modified <= since)
}

/// `If-Range`: ranges count only while the file is the one the client had.
fn range_still_valid(h: &HeaderMap, v: &Validators) -> bool {
    match h.get(header::IF_RANGE).and_then(|x| x.to_str().ok()) {
        None => true,
        Some(t) if t.starts_with('"') => t == v.etag,
        Some(d) => parse_http_date(d).is_some_and(|date| date == v.modified),
    }
}

async fn send_file(path: &Path, h: &HeaderMap, head: bool) -> Response {
    let Ok(mut file) = tokio::fs::File::open(path).await else { return status(StatusCode::NOT_FOUND, "not found") };
    let Ok(meta) = file.metadata().await else { return status(StatusCode::NOT_FOUND, "not found") };
    let len = meta.len();
    let v = validators(&meta);
    let mut base = Response::builder()
        .header(header::ACCEPT_RANGES, "bytes")
        .header(header::ETAG, &v.etag)
        .header(header::LAST_MODIFIED, http_date(v.modified))
        .header(header::CACHE_CONTROL, "no-cache");
    if not_modified(h, &v) {
        return base.status(StatusCode::NOT_MODIFIED).body(Body::empty()).unwrap_or_else(|_| status(StatusCode::INTERNAL_SERVER_ERROR, "response"));
    }
    let ranges = h.get(header::RANGE).and_then(|x| x.to_str().ok()).filter(|_| range_still_valid(h, &v)).and_then(|r| parse_ranges(r, len));
    let content_type = content_type(path);
    let built = match ranges.as_deref() {
        Some([]) => base.status(StatusCode::RANGE_NOT_SATISFIABLE).header(header::CONTENT_RANGE, format!("bytes */{len}")).body(Body::empty()),
        Some([(a, b)]) => {
            let n = b - a + 1;
            base = base.status(StatusCode::PARTIAL_CONTENT).header(header::CONTENT_RANGE, format!("bytes {a}-{b}/{len}")).header(header::CONTENT_TYPE, content_type).header(header::CONTENT_LENGTH, n);
            if head {
                base.body(Body::empty())
            } else if file.seek(std::io::SeekFrom::Start(*a)).await.is_err() {
                return status(StatusCode::INTERNAL_SERVER_ERROR, "could not read the file");
            } else {
                base.body(Body::from_stream(tokio_util::io::ReaderStream::new(file.take(n))))
            }
        }
        Some(many) if many.len() <= MAX_PARTS && many.iter().map(|(a, b)| b - a + 1).sum::<u64>() <= MAX_MULTIPART_BYTES => {
            let boundary = format!("jnd-{}", &v.etag.trim_matches('"'));
            let mut body = Vec::new();
            for &(a, b) in many {
                body.extend_from_slice(format!("--{boundary}\r\nContent-Type: {content_type}\r\nContent-Range: bytes {a}-{b}/{len}\r\n\r\n").as_bytes());
                let at = body.len();
                body.resize(at + (b - a + 1) as usize, 0);
                if file.seek(std::io::SeekFrom::Start(a)).await.is_err() || file.read_exact(&mut body[at..]).await.is_err() {
                    return status(StatusCode::INTERNAL_SERVER_ERROR, "could not read the file");
                }
                body.extend_from_slice(b"\r\n");
            }
            body.extend_from_slice(format!("--{boundary}--\r\n").as_bytes());
            base = base
                .status(StatusCode::PARTIAL_CONTENT)
                .header(header::CONTENT_TYPE, format!("multipart/byteranges; boundary={boundary}"))
                .header(header::CONTENT_LENGTH, body.len());
            base.body(if head { Body::empty() } else { Body::from(body) })
        }
        // No range, an unreadable one, or more than a multipart answer holds: the whole file.
        _ => {
            base = base.status(StatusCode::OK).header(header::CONTENT_TYPE, content_type).header(header::CONTENT_LENGTH, len);
            base.body(if head { Body::empty() } else { Body::from_stream(tokio_util::io::ReaderStream::new(file)) })
        }
    };
    built.unwrap_or_else(|_| status(StatusCode::INTERNAL_SERVER_ERROR, "response"))
}

fn content_type(path: &Path) -> &'static str {
    match path.extension().and_then(|e| e.to_str()).unwrap_or("") {
        "json" => "application/json",
        "png" => "image/png",
        "exr" => "image/x-exr",
        "ktx2" => "image/ktx2",
        "glb" => "model/gltf-binary",
        "gltf" => "model/gltf+json",
        "txt" => "text/plain; charset=utf-8",
        _ => "application/octet-stream",
    }
}

/// The assets under `root`: folders holding a `manifest.json`, with it and
/// their (non-hidden) files as URL paths and sizes.
fn list_assets(root: &Path) -> Result<Value> {
    fn files(root: &Path, dir: &Path, out: &mut Vec<Value>) -> Result<()> {
        let mut entries: Vec<_> = std::fs::read_dir(dir)?.filter_map(|e| e.ok()).filter(|e| !e.file_name().to_string_lossy().starts_with('.')).collect();
        entries.sort_by_key(|e| e.file_name());
        for e in entries {
            let (p, t) = (e.path(), e.file_type()?);
            if t.is_dir() {
                files(root, &p, out)?;
            } else if t.is_file() {
                let rel = p.strip_prefix(root).unwrap_or(&p).to_string_lossy().to_string();
                out.push(json!({"path": format!("/{rel}"), "bytes": e.metadata()?.len()}));
            }
        }
        Ok(())
    }
    let mut names: Vec<_> = std::fs::read_dir(root)?.filter_map(|e| e.ok()).filter(|e| !e.file_name().to_string_lossy().starts_with('.') && e.path().join("manifest.json").is_file()).collect();
    names.sort_by_key(|e| e.file_name());
    let mut assets = Vec::new();
    for e in names {
        let manifest: Value = std::fs::read(e.path().join("manifest.json")).ok().and_then(|b| serde_json::from_slice(&b).ok()).unwrap_or(Value::Null);
        let mut list = Vec::new();
        files(root, &e.path(), &mut list)?;
        assets.push(json!({"name": e.file_name().to_string_lossy(), "plan": manifest["plan"], "manifest": manifest, "files": list}));
    }
    Ok(json!({"assets": assets}))
}

const DAYS: [&str; 7] = ["Thu", "Fri", "Sat", "Sun", "Mon", "Tue", "Wed"];
const MONTHS: [&str; 12] = ["Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec"];

/// Civil date of a day count since 1970-01-01 (Hinnant's algorithm).
fn civil(days: i64) -> (i64, u32, u32) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (yoe + era * 400 + i64::from(m <= 2), m, d)
}

fn days_from_civil(y: i64, m: u32, d: u32) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y.rem_euclid(400);
    let mp = (m as i64 + 9) % 12;
    let doy = (153 * mp + 2) / 5 + d as i64 - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// IMF-fixdate (`Sun, 06 Nov 1994 08:49:37 GMT`) of Unix seconds.
pub fn http_date(secs: i64) -> String {
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let (y, m, d) = civil(days);
    format!("{}, {d:02} {} {y} {:02}:{:02}:{:02} GMT", DAYS[days.rem_euclid(7) as usize], MONTHS[m as usize - 1], rem / 3600, rem / 60 % 60, rem % 60)
}

/// Unix seconds of an IMF-fixdate.
pub fn parse_http_date(s: &str) -> Option<i64> {
    let mut it = s.split_whitespace();
    let (_, d, mon, y, hms, gmt) = (it.next()?, it.next()?, it.next()?, it.next()?, it.next()?, it.next()?);
    if gmt != "GMT" || it.next().is_some() {
        return None;
    }
    let m = MONTHS.iter().position(|x| *x == mon)? as u32 + 1;
    let (d, y): (u32, i64) = (d.parse().ok()?, y.parse().ok()?);
    let t: Vec<i64> = hms.split(':').map(|x| x.parse().ok()).collect::<Option<_>>()?;
    if t.len() != 3 || !(1..=31).contains(&d) {
        return None;
    }
    Some(days_from_civil(y, m, d) * 86_400 + t[0] * 3600 + t[1] * 60 + t[2])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_follow_the_rfc() {
        assert_eq!(parse_ranges("bytes=0-99", 1000), Some(vec![(0, 99)]));
        assert_eq!(parse_ranges("bytes=900-", 1000), Some(vec![(900, 999)]));
        assert_eq!(parse_ranges("bytes=-100", 1000), Some(vec![(900, 999)]));
        assert_eq!(parse_ranges("bytes=-5000", 1000), Some(vec![(0, 999)]));
        assert_eq!(parse_ranges("bytes=990-2000", 1000), Some(vec![(990, 999)]));
        assert_eq!(parse_ranges("bytes=0-0, 10-19", 1000), Some(vec![(0, 0), (10, 19)]));
        assert_eq!(parse_ranges("bytes=1000-", 1000), Some(vec![]), "unsatisfiable");
        assert_eq!(parse_ranges("bytes=-0", 1000), Some(vec![]));
        for ignored in ["items=0-1", "bytes=5-1", "bytes=a-b", "bytes=", "bytes=1"] {
            assert_eq!(parse_ranges(ignored, 1000), None, "{ignored}");
        }
    }

    #[test]
    fn dates_round_trip() {
        assert_eq!(http_date(784_111_777), "Sun, 06 Nov 1994 08:49:37 GMT");
        assert_eq!(parse_http_date("Sun, 06 Nov 1994 08:49:37 GMT"), Some(784_111_777));
        for s in [0i64, 951_782_400, 1_797_292_800, 4_102_444_799] {
            assert_eq!(parse_http_date(&http_date(s)), Some(s));
        }
        assert_eq!(parse_http_date("Sunday, 06-Nov-94 08:49:37 GMT"), None);
    }

    #[test]
    fn paths_stay_under_the_root() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().canonicalize().unwrap();
        std::fs::create_dir_all(root.join("a/.hidden")).unwrap();
        std::fs::write(root.join("a/f.jpm"), b"x").unwrap();
        std::fs::write(root.join("a/.hidden/s"), b"x").unwrap();
        let outside = tempfile::tempdir().unwrap();
        std::fs::write(outside.path().join("secret"), b"x").unwrap();
        std::os::unix::fs::symlink(outside.path().join("secret"), root.join("a/link")).unwrap();
        assert_eq!(resolve(&root, "/a/f.jpm"), Ok(root.join("a/f.jpm")));
        assert_eq!(resolve(&root, "/a/%66.jpm"), Ok(root.join("a/f.jpm")));
        for bad in ["/../secret", "/a/../../secret", "/%2e%2e/secret", "/a/%2E%2E/%2e%2e/secret", "/a/.hidden/s", "/a/link", "/a", "/a/f.jpm%00", "/a%5cf.jpm", "/nothing"] {
            assert_eq!(resolve(&root, bad), Err(Refused::NotFound), "{bad}");
        }
        assert_eq!(resolve(&root, "/a/%zz"), Err(Refused::BadPath));
        assert_eq!(resolve(&root, "/a/%ff"), Err(Refused::BadPath));
    }
}
