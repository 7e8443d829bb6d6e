//! Byte ranges of a `.jpm`, from a local file or an HTTP server that
//! honours `Range` (206 with `Content-Range`; `jnd serve` does). Every
//! source counts its requests and the bytes it fetched. Sources are shared
//! with the background fetch thread (`lod::LodMesh::refine_streaming`),
//! so they are `Send + Sync` and count atomically.

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::ClientError;

pub trait Source: Send + Sync {
    /// What the source is called in messages (path or URL).
    fn name(&self) -> &str;
    /// The file's length in bytes.
    fn len(&self) -> u64;
    /// `len` bytes from `start` (exactly; short answers are errors).
    fn read(&self, start: u64, len: u64) -> Result<Vec<u8>, ClientError>;
    /// (requests, bytes) fetched so far.
    fn fetched(&self) -> (u64, u64);
}

/// Requests and bytes fetched, counted from any thread.
#[derive(Debug, Default)]
pub struct Counts {
    requests: AtomicU64,
    bytes: AtomicU64,
}

impl Counts {
    fn with_requests(requests: u64) -> Counts {
        Counts { requests: AtomicU64::new(requests), bytes: AtomicU64::new(0) }
    }
    /// Count one request of `bytes`.
    pub fn add(&self, bytes: u64) {
        self.requests.fetch_add(1, Ordering::Relaxed);
        self.bytes.fetch_add(bytes, Ordering::Relaxed);
    }
    pub fn get(&self) -> (u64, u64) {
        (self.requests.load(Ordering::Relaxed), self.bytes.load(Ordering::Relaxed))
    }
}

/// A path, or an `http://` URL.
pub fn open_source(at: &str) -> Result<Box<dyn Source>, ClientError> {
    if at.starts_with("http://") || at.starts_with("https://") {
        Ok(Box::new(HttpSource::open(at)?))
    } else {
        Ok(Box::new(FileSource::open(PathBuf::from(at))?))
    }
}

pub struct FileSource {
    name: String,
    file: std::fs::File,
    len: u64,
    counts: Counts,
}

impl FileSource {
    pub fn open(path: PathBuf) -> Result<FileSource, ClientError> {
        let name = path.display().to_string();
        let io = |e: std::io::Error| ClientError::Io { what: name.clone(), msg: e.to_string() };
        let file = std::fs::File::open(&path).map_err(io)?;
        let len = file.metadata().map_err(io)?.len();
        Ok(FileSource { name, file, len, counts: Counts::default() })
    }
}

impl Source for FileSource {
    fn name(&self) -> &str {
        &self.name
    }
    fn len(&self) -> u64 {
        self.len
    }
    fn read(&self, start: u64, len: u64) -> Result<Vec<u8>, ClientError> {
        use std::os::unix::fs::FileExt;
        if start.checked_add(len).is_none_or(|e| e > self.len) {
            return Err(ClientError::Io { what: self.name.clone(), msg: format!("bytes {start}+{len} lie past its {} bytes", self.len) });
        }
        let mut buf = vec![0u8; len as usize];
        self.file.read_exact_at(&mut buf, start).map_err(|e| ClientError::Io { what: self.name.clone(), msg: e.to_string() })?;
        self.counts.add(len);
        Ok(buf)
    }
    fn fetched(&self) -> (u64, u64) {
        self.counts.get()
    }
}

pub struct HttpSource {
    url: String,
    agent: ureq::Agent,
    len: u64,
    counts: Counts,
}

impl HttpSource {
    /// Learns the length from a `HEAD` request.
    pub fn open(url: &str) -> Result<HttpSource, ClientError> {
        let agent: ureq::Agent = ureq::Agent::config_builder().http_status_as_error(false).build().into();
        let err = |msg: String| ClientError::Http { url: url.to_string(), msg };
        let r = agent.head(url).call().map_err(|e| err(e.to_string()))?;
        if r.status() != 200 {
            return Err(err(format!("HEAD answered {}", r.status())));
        }
        let len = r.headers().get("content-length").and_then(|v| v.to_str().ok()?.parse().ok()).ok_or_else(|| err("no Content-Length".into()))?;
        Ok(HttpSource { url: url.to_string(), agent, len, counts: Counts::with_requests(1) })
    }
}

impl Source for HttpSource {
    fn name(&self) -> &str {
        &self.url
    }
    fn len(&self) -> u64 {
        self.len
    }
    fn read(&self, start: u64, len: u64) -> Result<Vec<u8>, ClientError> {
        let err = |msg: String| ClientError::Http { url: self.url.clone(), msg };
        if len == 0 {
            return Ok(Vec::new());
        }
        let range = format!("bytes={start}-{}", start + len - 1);
        let mut r = self.agent.get(&self.url).header("Range", &range).call().map_err(|e| err(e.to_string()))?;
        if r.status() != 206 {
            return Err(err(format!("{range} answered {} (a server with byte ranges is needed)", r.status())));
        }
        let expect = format!("bytes {start}-{}/", start + len - 1);
        let cr = r.headers().get("content-range").and_then(|v| v.to_str().ok()).unwrap_or("").to_string();
        if !cr.starts_with(&expect) {
            return Err(err(format!("asked {range}, got Content-Range {cr:?}")));
        }
        let body = r.body_mut().with_config().limit(len + 1).read_to_vec().map_err(|e| err(e.to_string()))?;
        if body.len() as u64 != len {
            return Err(err(format!("{range}: {} bytes arrived", body.len())));
        }
        self.counts.add(len);
        Ok(body)
    }
    fn fetched(&self) -> (u64, u64) {
        self.counts.get()
    }
}
