//! `jnd serve` end to end: the real binary, a real HTTP client (ureq), and
//! raw requests for what a client would normalize away.

use std::io::{BufRead, Read, Write};
use std::path::Path;
use std::process::{Child, Command, Stdio};

use jnd_tests::{jnd, jnd_bin, json_of};

/// A running `jnd serve DIR` on a free port; stopped (SIGTERM) on drop.
struct Server {
    child: Child,
    base: String,
}

impl Server {
    fn start(dir: &Path) -> Server {
        let mut child = Command::new(jnd_bin())
            .args(["serve", dir.to_str().unwrap(), "--addr", "127.0.0.1:0", "--json"])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut lines = std::io::BufReader::new(child.stderr.take().unwrap()).lines();
        let line = lines.by_ref().map_while(Result::ok).find(|l| l.starts_with("jnd serve:")).expect("the server says where it listens");
        std::thread::spawn(move || lines.for_each(drop));
        let at = line.find("http://").unwrap();
        let base = line[at..].split_whitespace().next().unwrap().trim_end_matches('/').to_string();
        Server { child, base }
    }

    fn stop(mut self) -> serde_json::Value {
        let _ = Command::new("kill").args(["-TERM", &self.child.id().to_string()]).status();
        let mut out = String::new();
        self.child.stdout.take().unwrap().read_to_string(&mut out).unwrap();
        assert!(self.child.wait().unwrap().success(), "exits 0 on SIGTERM");
        serde_json::from_str(out.trim()).unwrap()
    }

    /// The status line and body of a request sent byte for byte.
    fn raw(&self, request_line: &str) -> (String, Vec<u8>) {
        let addr = self.base.trim_start_matches("http://");
        let mut s = std::net::TcpStream::connect(addr).unwrap();
        write!(s, "{request_line}\r\nHost: {addr}\r\nConnection: close\r\n\r\n").unwrap();
        let mut all = Vec::new();
        s.read_to_end(&mut all).unwrap();
        let split = all.windows(4).position(|w| w == b"\r\n\r\n").unwrap();
        let head = String::from_utf8_lossy(&all[..split]).to_string();
        (head.lines().next().unwrap().to_string(), all[split + 4..].to_vec())
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
    }
}

fn agent() -> ureq::Agent {
    ureq::Agent::config_builder().http_status_as_error(false).build().into()
}

fn get(url: &str, headers: &[(&str, &str)]) -> (u16, ureq::http::HeaderMap, Vec<u8>) {
    let mut req = agent().get(url);
    for (k, v) in headers {
        req = req.header(*k, *v);
    }
    let mut r = req.call().unwrap();
    let body = r.body_mut().with_config().limit(64 << 20).read_to_vec().unwrap();
    (r.status().as_u16(), r.headers().clone(), body)
}

fn header<'a>(h: &'a ureq::http::HeaderMap, k: &str) -> &'a str {
    h.get(k).and_then(|v| v.to_str().ok()).unwrap_or("")
}

#[test]
fn serves_ranges_exactly_and_nothing_outside() {
    let dir = tempfile::tempdir().unwrap();
    let (inbox, outbox) = (dir.path().join("in"), dir.path().join("out"));
    std::fs::create_dir_all(&inbox).unwrap();
    let out = jnd(&["gen", "torus", "--triangles", "20000", "-o", inbox.join("torus.ply").to_str().unwrap()], &[]);
    assert!(out.status.success());
    let out = jnd(&["process", inbox.join("torus.ply").to_str().unwrap(), "--outbox", outbox.to_str().unwrap(), "--json"], &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    std::fs::write(dir.path().join("secret.txt"), b"outside").unwrap();
    std::os::unix::fs::symlink(dir.path().join("secret.txt"), outbox.join("torus/leak.txt")).unwrap();
    let file = std::fs::read(outbox.join("torus/torus.jpm")).unwrap();
    let len = file.len();
    let server = Server::start(&outbox);
    let url = format!("{}/torus/torus.jpm", server.base);

    // The listing names the asset and its .jpm.
    let (code, _, body) = get(&format!("{}/", server.base), &[]);
    let list: serde_json::Value = serde_json::from_slice(&body).unwrap();
    assert_eq!(code, 200);
    assert_eq!(list["assets"][0]["name"], "torus");
    assert!(list["assets"][0]["files"].as_array().unwrap().iter().any(|f| f["path"] == "/torus/torus.jpm" && f["bytes"] == len), "{list}");

    // Whole file, then ranges, byte for byte.
    let (code, h, body) = get(&url, &[]);
    assert_eq!((code, body.as_slice(), header(&h, "accept-ranges")), (200, file.as_slice(), "bytes"));
    let etag = header(&h, "etag").to_string();
    let modified = header(&h, "last-modified").to_string();
    for (range, a, b) in [("bytes=0-135", 0, 135), ("bytes=100-", 100, len - 1), ("bytes=-500", len - 500, len - 1), (&format!("bytes={}-{}", len - 10, len + 1000) as &str, len - 10, len - 1)] {
        let (code, h, body) = get(&url, &[("Range", range)]);
        assert_eq!(code, 206, "{range}");
        assert_eq!(header(&h, "content-range"), format!("bytes {a}-{b}/{len}"), "{range}");
        assert_eq!(body, file[a..=b], "{range}");
    }
    let (code, h, _) = get(&url, &[("Range", &format!("bytes={len}-"))]);
    assert_eq!((code, header(&h, "content-range")), (416, format!("bytes */{len}").as_str()));
    let (code, _, body) = get(&url, &[("Range", "pages=1-2")]);
    assert_eq!((code, body.len()), (200, len), "a range that is not bytes is ignored");

    // Several ranges: multipart/byteranges with each part exact.
    let (code, h, body) = get(&url, &[("Range", "bytes=0-9, 1000-1099, -16")]);
    assert_eq!(code, 206);
    let ct = header(&h, "content-type");
    let boundary = ct.strip_prefix("multipart/byteranges; boundary=").expect(ct);
    let text = body.clone();
    let mut parts = Vec::new();
    let sep = format!("--{boundary}\r\n");
    let mut at = 0;
    while let Some(p) = text[at..].windows(sep.len()).position(|w| w == sep.as_bytes()) {
        let start = at + p + sep.len();
        let head_end = start + text[start..].windows(4).position(|w| w == b"\r\n\r\n").unwrap();
        let head = String::from_utf8_lossy(&text[start..head_end]).to_string();
        let cr = head.lines().find_map(|l| l.strip_prefix("Content-Range: bytes ")).unwrap().to_string();
        let (span, total) = cr.split_once('/').unwrap();
        let (a, b) = span.split_once('-').unwrap();
        let (a, b): (usize, usize) = (a.parse().unwrap(), b.parse().unwrap());
        assert_eq!(total.parse::<usize>().unwrap(), len);
        assert_eq!(text[head_end + 4..head_end + 4 + b - a + 1], file[a..=b]);
        parts.push((a, b));
        at = head_end + 4 + b - a + 1;
    }
    assert_eq!(parts, [(0, 9), (1000, 1099), (len - 16, len - 1)]);
    assert!(body.ends_with(format!("--{boundary}--\r\n").as_bytes()));

    // Validators.
    let (code, _, body) = get(&url, &[("If-None-Match", &etag)]);
    assert_eq!((code, body.len()), (304, 0));
    let (code, _, _) = get(&url, &[("If-Modified-Since", &modified)]);
    assert_eq!(code, 304);
    let (code, _, body) = get(&url, &[("Range", "bytes=0-9"), ("If-Range", "\"stale\"")]);
    assert_eq!((code, body.len()), (200, len), "a stale If-Range gets the whole file");
    let (code, _, body) = get(&url, &[("Range", "bytes=0-9"), ("If-Range", &etag)]);
    assert_eq!((code, body.len()), (206, 10));

    // CORS preflight for a range request from a browser viewer.
    let mut r = agent()
        .options(&url)
        .header("Origin", "http://viewer.test")
        .header("Access-Control-Request-Method", "GET")
        .header("Access-Control-Request-Headers", "range")
        .call()
        .unwrap();
    let _ = r.body_mut().read_to_vec();
    assert_eq!(header(r.headers(), "access-control-allow-origin"), "*");
    assert!(header(r.headers(), "access-control-allow-headers").contains("range"));
    let (_, h, _) = get(&url, &[("Origin", "http://viewer.test")]);
    assert!(header(&h, "access-control-expose-headers").contains("content-range"));

    // Nothing outside DIR, nothing hidden, no symlink out.
    for path in ["/../secret.txt", "/torus/../../secret.txt", "/%2e%2e/secret.txt", "/torus/%2E%2E/%2e%2e/secret.txt", "/.jnd/jobs.sqlite", "/torus/leak.txt", "/torus", "/nope.jpm"] {
        let (status, body) = server.raw(&format!("GET {path} HTTP/1.1"));
        assert!(status.contains(" 404 ") || status.contains(" 400 "), "{path}: {status}");
        assert!(!String::from_utf8_lossy(&body).contains("outside"), "{path}");
    }
    let (status, _) = server.raw("DELETE /torus/torus.jpm HTTP/1.1");
    assert!(status.contains(" 405 "), "{status}");
    let (status, body) = server.raw("HEAD /torus/torus.jpm HTTP/1.1");
    assert!(status.contains(" 200 ") && body.is_empty(), "{status}");

    let summary = server.stop();
    assert!(summary["requests"].as_u64().unwrap() >= 20, "{summary}");
}

#[test]
fn bad_folder_and_address_are_errors() {
    let out = jnd(&["serve", "/no/such/folder", "--json"], &[]);
    assert_eq!(out.status.code(), Some(1));
    assert!(json_of(&out)["error"].as_str().unwrap().contains("/no/such/folder"));
    let dir = tempfile::tempdir().unwrap();
    let out = jnd(&["serve", dir.path().to_str().unwrap(), "--addr", "not-an-address"], &[]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not-an-address"));
}

/// `jnd view` over HTTP from `jnd serve` fetches exactly what it fetches
/// from the file, a far view only a small part of it, and writes a mesh.
#[test]
fn view_over_http_matches_the_file_and_fetches_little_from_afar() {
    let dir = tempfile::tempdir().unwrap();
    let (inbox, outbox) = (dir.path().join("in"), dir.path().join("out"));
    std::fs::create_dir_all(&inbox).unwrap();
    assert!(jnd(&["gen", "noisy-scan", "--triangles", "60000", "-o", inbox.join("scan.ply").to_str().unwrap()], &[]).status.success());
    let out = jnd(&["process", inbox.join("scan.ply").to_str().unwrap(), "--outbox", outbox.to_str().unwrap()], &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let file = outbox.join("scan/scan.jpm");
    let stats = json_of(&jnd(&["stats", file.to_str().unwrap(), "--json"], &[]));
    let b = &stats["bbox"];
    let c: Vec<f64> = (0..3).map(|k| (b[0][k].as_f64().unwrap() + b[1][k].as_f64().unwrap()) / 2.0).collect();
    let radius = (0..3).map(|k| (b[1][k].as_f64().unwrap() - b[0][k].as_f64().unwrap()).powi(2)).sum::<f64>().sqrt() / 2.0;
    let server = Server::start(&outbox);
    let url = format!("{}/scan/scan.jpm", server.base);
    let target = format!("{},{},{}", c[0], c[1], c[2]);
    for dist in [10.0, 1.5] {
        let eye = format!("{},{},{}", c[0], c[1], c[2] + dist * radius);
        let view = |src: &str, extra: &[&str]| {
            let mut args = vec!["view", src, "--eye", &eye, "--target", &target, "--json"];
            args.extend_from_slice(extra);
            let out = jnd(&args, &[]);
            assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
            json_of(&out)
        };
        let mesh_out = dir.path().join(format!("view{dist}.ply"));
        let http = view(&url, &["-o", mesh_out.to_str().unwrap()]);
        let local = view(file.to_str().unwrap(), &[]);
        for key in ["triangles", "splits_applied", "pages_fetched", "bytes_fetched"] {
            assert_eq!(http[key], local[key], "{key} at {dist} radii: {http} / {local}");
        }
        let (fetched, total) = (http["bytes_fetched"].as_u64().unwrap(), http["file_bytes"].as_u64().unwrap());
        if dist == 10.0 {
            assert!(fetched * 20 <= total, "from 10 radii: {fetched} of {total} bytes");
        }
        let written = json_of(&jnd(&["stats", mesh_out.to_str().unwrap(), "--json"], &[]));
        assert_eq!(written["triangles"], http["triangles"]);
        assert_eq!((written["boundary_edges"].as_u64(), written["non_manifold_edges"].as_u64()), (Some(0), Some(0)), "{written}");
        eprintln!("{dist} radii: {http}");
    }
    // Rendered headless (the CPU twin here; the kernel is checked against
    // it in jnd-gpu): a PNG of the asked size.
    let png = dir.path().join("view.png");
    let eye = format!("{},{},{}", c[0] + radius, c[1] + radius, c[2] + 2.0 * radius);
    let out = jnd(&["view", &url, "--eye", &eye, "--target", &target, "--size", "320x200", "--gpu", "off", "-o", png.to_str().unwrap(), "--json"], &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(json_of(&out)["rendered_by"], "cpu");
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
    assert_eq!((u32::from_be_bytes(bytes[16..20].try_into().unwrap()), u32::from_be_bytes(bytes[20..24].try_into().unwrap())), (320, 200));
    // A turntable: three frames, refining and coarsening between them.
    let orbit = dir.path().join("orbit.png");
    let out = jnd(&["view", &url, "--eye", &eye, "--target", &target, "--size", "64x48", "--gpu", "off", "--orbit", "3", "-o", orbit.to_str().unwrap(), "--json"], &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let frames = json_of(&out)["frames"].as_array().unwrap().clone();
    assert_eq!(frames.len(), 3);
    assert!(frames[1]["undone"].as_u64().unwrap() + frames[2]["undone"].as_u64().unwrap() > 0, "turning coarsens what leaves the view: {frames:?}");
    for i in 0..3 {
        assert!(dir.path().join(format!("orbit_{i:03}.png")).is_file());
    }
    let bad = jnd(&["view", &format!("{}/scan/none.jpm", server.base), "--eye", "0,0,5", "--target", "0,0,0"], &[]);
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("404"));
    drop(server);
}
