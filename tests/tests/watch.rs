//! `jnd watch` end to end: the real binary on a real inbox.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use jnd_tests::{jnd, jnd_bin, json_of};

fn watch_until_idle(inbox: &Path, outbox: &Path, settle_ms: &str) -> serde_json::Value {
    let out = jnd(&["watch", "--inbox", inbox.to_str().unwrap(), "--outbox", outbox.to_str().unwrap(), "--settle-ms", settle_ms, "--exit-when-idle", "--json"], &[("JND_WATCH_POLL_MS", "50")]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    json_of(&out)
}

fn status(outbox: &Path) -> serde_json::Value {
    let out = jnd(&["status", "--outbox", outbox.to_str().unwrap(), "--json"], &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    json_of(&out)
}

/// The `manifest.json` of asset `name` in the outbox.
fn manifest_of(outbox: &Path, name: &str) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(outbox.join(name).join("manifest.json")).unwrap()).unwrap()
}

fn gen(kind: &str, triangles: &str, path: &Path) {
    let out = jnd(&["gen", kind, "--triangles", triangles, "-o", path.to_str().unwrap()], &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

/// Visible entries of the outbox: each a whole asset (manifest and store or
/// pack) or the failed/ folder.
fn assert_outbox_whole(outbox: &Path) {
    for e in std::fs::read_dir(outbox).unwrap() {
        let e = e.unwrap();
        let name = e.file_name().into_string().unwrap();
        if name.starts_with('.') || name == "failed" {
            continue;
        }
        let manifest: serde_json::Value = serde_json::from_slice(&std::fs::read(e.path().join("manifest.json")).unwrap_or_else(|_| panic!("{name} has no manifest"))).unwrap();
        for o in manifest["outputs"].as_array().unwrap() {
            let p = Path::new(o.as_str().unwrap());
            assert!(p.exists(), "{name}: output {} missing", p.display());
            if p.join("meta.json").is_file() {
                jnd_storage::MeshStore::open(p).unwrap_or_else(|err| panic!("{name}: store does not open: {err}"));
            }
            if p.extension().is_some_and(|e| e == "jpm") {
                let bytes = std::fs::read(p).unwrap();
                let r = jnd_storage::jpm::JpmReader::new(&bytes).unwrap_or_else(|err| panic!("{name}: .jpm does not read: {err}"));
                assert_eq!(Some(r.full_counts().1 as u64), manifest["triangles"].as_u64(), "{name}: the .jpm refines to the whole input");
                assert_eq!(Some(r.base_counts().triangles as u64), manifest["base_triangles"].as_u64(), "{name}");
            }
        }
    }
}

#[test]
fn processes_skips_unchanged_redoes_changed_and_fails_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let (inbox, outbox) = (dir.path().join("in"), dir.path().join("out"));
    std::fs::create_dir_all(&inbox).unwrap();
    gen("torus", "2000", &inbox.join("torus.ply"));
    std::fs::write(inbox.join("bad.off"), "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 9\n").unwrap();
    for temp in ["half.ply.part", "x.ply.tmp", ".hidden.ply", "y.ply.!sync"] {
        std::fs::write(inbox.join(temp), b"ply\n").unwrap();
    }
    let j = watch_until_idle(&inbox, &outbox, "100");
    assert_eq!((j["processed"].as_u64(), j["failed"].as_u64()), (Some(1), Some(1)), "{j}");
    let manifest = manifest_of(&outbox, "torus");
    assert_eq!(manifest["plan"], "mesh");
    assert!(manifest["content_hash"].as_str().unwrap().len() == 64 && manifest["settings_hash"].is_string());
    assert!(manifest["input"].as_str().unwrap().ends_with("in/torus.ply"), "the manifest names the inbox file: {manifest}");
    let report = std::fs::read_to_string(outbox.join("failed/bad.off.error.txt")).unwrap();
    assert!(report.contains("bad.off: line 6: vertex index 9 out of range") && report.contains("What to do"), "{report}");
    assert!(!report.contains(".jnd"), "the report names the inbox file, not the staged copy: {report}");
    assert!(outbox.join("failed/bad.off").is_file() && !inbox.join("bad.off").exists());
    assert!(inbox.join("half.ply.part").exists() && !outbox.join("half.ply").exists());
    assert_outbox_whole(&outbox);

    // Unchanged: skipped. Changed: processed again.
    let j = watch_until_idle(&inbox, &outbox, "100");
    assert_eq!((j["processed"].as_u64(), j["skipped"].as_u64()), (Some(0), Some(1)), "{j}");
    gen("torus", "4000", &inbox.join("torus.ply"));
    let j = watch_until_idle(&inbox, &outbox, "100");
    assert_eq!(j["processed"], 1, "{j}");
    let manifest = manifest_of(&outbox, "torus");
    assert!(manifest["triangles"].as_u64().unwrap() > 3000);
    let s = status(&outbox);
    assert_eq!((s["jobs"]["done"].as_i64(), s["jobs"]["failed"].as_i64()), (Some(2), Some(1)), "{s}");
}

/// A file written slowly for 30 s (pauses shorter than the settle time)
/// is taken once, whole.
#[test]
fn a_file_still_being_written_waits_until_it_settles() {
    let dir = tempfile::tempdir().unwrap();
    let (inbox, outbox) = (dir.path().join("in"), dir.path().join("out"));
    std::fs::create_dir_all(&inbox).unwrap();
    gen("sphere", "20000", &dir.path().join("full.ply"));
    let bytes = std::fs::read(dir.path().join("full.ply")).unwrap();
    let target = inbox.join("slow.ply");
    let writer = {
        let target = target.clone();
        std::thread::spawn(move || {
            use std::io::Write;
            let mut f = std::fs::File::create(&target).unwrap();
            for chunk in bytes.chunks(bytes.len() / 60 + 1) {
                f.write_all(chunk).unwrap();
                f.flush().unwrap();
                std::thread::sleep(Duration::from_millis(500));
            }
        })
    };
    std::thread::sleep(Duration::from_millis(50));
    let t = Instant::now();
    let j = watch_until_idle(&inbox, &outbox, "1500");
    writer.join().unwrap();
    assert!(t.elapsed() > Duration::from_secs(30), "it waited for the writer");
    assert_eq!((j["processed"].as_u64(), j["failed"].as_u64()), (Some(1), Some(0)), "{j}");
    let manifest = manifest_of(&outbox, "slow");
    let full = json_of(&jnd(&["stats", dir.path().join("full.ply").to_str().unwrap(), "--json"], &[]));
    assert_eq!(manifest["triangles"], full["triangles"], "processed whole");
    assert_eq!(status(&outbox)["jobs"]["done"], 1);
}

/// `kill -9` at random moments, 20 times: no partial output ever visible,
/// and after a final run every input is done exactly once.
#[test]
fn kill_9_loses_nothing_and_leaves_nothing_partial() {
    let dir = tempfile::tempdir().unwrap();
    let (inbox, outbox) = (dir.path().join("in"), dir.path().join("out"));
    std::fs::create_dir_all(&inbox).unwrap();
    for i in 0..6 {
        gen("noisy-scan", "100000", &inbox.join(format!("scan{i}.ply")));
    }
    let mut seed = 0x2545_F491_4F6C_DD1Du64;
    let mut interrupted = 0;
    for _ in 0..20 {
        let mut child = Command::new(jnd_bin())
            .args(["watch", "--inbox", inbox.to_str().unwrap(), "--outbox", outbox.to_str().unwrap(), "--settle-ms", "0"])
            .env("JND_WATCH_POLL_MS", "20")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        std::thread::sleep(Duration::from_millis(30 + seed % 400));
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
        if outbox.exists() {
            assert_outbox_whole(&outbox);
        }
        if outbox.join(".jnd/jobs.sqlite").is_file() && !status(&outbox)["jobs"]["running"].is_null() {
            interrupted += 1;
        }
    }
    eprintln!("{interrupted} of 20 kills landed while a job was running");
    assert!(interrupted > 0, "at least one kill landed while a job was running");
    let j = watch_until_idle(&inbox, &outbox, "0");
    assert_eq!(j["failed"], 0, "{j}");
    assert_outbox_whole(&outbox);
    let s = status(&outbox);
    assert_eq!(s["jobs"]["done"], 6, "every input done exactly once: {s}");
    assert!(s["jobs"]["pending"].is_null() && s["jobs"]["running"].is_null(), "{s}");
    for i in 0..6 {
        assert!(outbox.join(format!("scan{i}/manifest.json")).is_file());
    }
    let staging = outbox.join(".jnd/staging");
    assert!(!staging.exists() || std::fs::read_dir(&staging).unwrap().next().is_none(), "staging cleared");
}

/// SIGTERM lets the daemon finish and exit 0, saying why it stopped.
#[test]
fn sigterm_stops_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let (inbox, outbox) = (dir.path().join("in"), dir.path().join("out"));
    std::fs::create_dir_all(&inbox).unwrap();
    let child = Command::new(jnd_bin())
        .args(["watch", "--inbox", inbox.to_str().unwrap(), "--outbox", outbox.to_str().unwrap(), "--json"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let sent = Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap();
    assert!(sent.success());
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "exit {:?}", out.status);
    assert_eq!(json_of(&out)["stopped_by"], "signal");
}

/// A folder holding one mesh and its companions is that mesh; two meshes
/// in one folder are a clear error.
#[test]
fn a_folder_with_one_mesh_is_that_mesh() {
    let dir = tempfile::tempdir().unwrap();
    let (inbox, outbox) = (dir.path().join("in"), dir.path().join("out"));
    std::fs::create_dir_all(inbox.join("cube")).unwrap();
    std::fs::write(inbox.join("cube/cube.obj"), "mtllib cube.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nusemtl red\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n").unwrap();
    std::fs::write(inbox.join("cube/cube.mtl"), "newmtl red\nKd 1 0 0\n").unwrap();
    std::fs::create_dir_all(inbox.join("two")).unwrap();
    gen("sphere", "500", &inbox.join("two/a.ply"));
    gen("sphere", "500", &inbox.join("two/b.ply"));
    let j = watch_until_idle(&inbox, &outbox, "100");
    assert_eq!((j["processed"].as_u64(), j["failed"].as_u64()), (Some(1), Some(1)), "{j}");
    let manifest = manifest_of(&outbox, "cube");
    assert_eq!((manifest["plan"].as_str(), manifest["triangles"].as_u64()), (Some("mesh"), Some(4)));
    let report = std::fs::read_to_string(outbox.join("failed/two.error.txt")).unwrap();
    assert!(report.contains("a folder asset holds one mesh, this one has 2: a.ply, b.ply"), "{report}");
}

/// 1 000 small files dropped at once: each processed exactly once.
#[test]
fn a_burst_of_a_thousand_files() {
    let dir = tempfile::tempdir().unwrap();
    let (inbox, outbox) = (dir.path().join("in"), dir.path().join("out"));
    std::fs::create_dir_all(&inbox).unwrap();
    for i in 0..1000 {
        std::fs::write(inbox.join(format!("t{i:04}.off")), format!("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 {}\n3 0 1 2\n", i + 1)).unwrap();
    }
    let t = Instant::now();
    let j = watch_until_idle(&inbox, &outbox, "0");
    eprintln!("1000 files in {:.2} s", t.elapsed().as_secs_f64());
    assert_eq!((j["processed"].as_u64(), j["failed"].as_u64()), (Some(1000), Some(0)), "{j}");
    assert_eq!(status(&outbox)["jobs"]["done"], 1000);
    assert_eq!(std::fs::read_dir(&outbox).unwrap().filter(|e| !e.as_ref().unwrap().file_name().to_string_lossy().starts_with('.')).count(), 1000);
}

/// An outbox on a full file system (a 3 MB tmpfs): the large job fails
/// cleanly, nothing partial is left, the small one is still processed.
/// Needs permission to mount; says SKIPPED where there is none.
#[test]
fn a_full_disk_fails_the_job_not_the_daemon() {
    let dir = tempfile::tempdir().unwrap();
    let (inbox, outbox) = (dir.path().join("in"), dir.path().join("out"));
    std::fs::create_dir_all(&inbox).unwrap();
    std::fs::create_dir_all(&outbox).unwrap();
    let mounted = Command::new("mount").args(["-t", "tmpfs", "-o", "size=3m", "tmpfs", outbox.to_str().unwrap()]).stderr(Stdio::null()).status().map(|s| s.success()).unwrap_or(false);
    if !mounted {
        eprintln!("SKIPPED a_full_disk_fails_the_job_not_the_daemon: cannot mount a tmpfs here");
        return;
    }
    struct Unmount(std::path::PathBuf);
    impl Drop for Unmount {
        fn drop(&mut self) {
            let _ = Command::new("umount").arg(&self.0).status();
        }
    }
    let _guard = Unmount(outbox.clone());
    gen("noisy-scan", "100000", &inbox.join("big.ply"));
    gen("torus", "500", &inbox.join("small.ply"));
    let out = jnd(
        &["watch", "--inbox", inbox.to_str().unwrap(), "--outbox", outbox.to_str().unwrap(), "--settle-ms", "0", "--exit-when-idle", "--json"],
        &[("JND_WATCH_POLL_MS", "20"), ("JND_WATCH_RETRY_BACKOFF_S", "0.05"), ("JND_WATCH_MAX_ATTEMPTS", "2")],
    );
    assert!(out.status.success(), "the daemon survives: {}", String::from_utf8_lossy(&out.stderr));
    let j = json_of(&out);
    assert_eq!((j["processed"].as_u64(), j["failed"].as_u64()), (Some(1), Some(1)), "{j}");
    assert!(outbox.join("small/manifest.json").is_file());
    assert!(!outbox.join("big").exists(), "no partial output");
    let report = std::fs::read_to_string(outbox.join("failed/big.ply.error.txt")).unwrap();
    assert!(report.contains("No space left on device"), "{report}");
    assert_outbox_whole(&outbox);
}

/// The metrics endpoint (off by default): Prometheus counters and /healthz.
#[test]
fn metrics_and_healthz() {
    use std::io::{BufRead, BufReader, Read, Write};
    let dir = tempfile::tempdir().unwrap();
    let (inbox, outbox) = (dir.path().join("in"), dir.path().join("out"));
    std::fs::create_dir_all(&inbox).unwrap();
    gen("torus", "500", &inbox.join("t.ply"));
    let mut child = Command::new(jnd_bin())
        .args(["watch", "--inbox", inbox.to_str().unwrap(), "--outbox", outbox.to_str().unwrap(), "--settle-ms", "0"])
        .env("JND_WATCH_METRICS_ADDR", "127.0.0.1:0")
        .env("JND_WATCH_POLL_MS", "20")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let addr = loop {
        let line = lines.next().expect("the daemon announces its metrics address").unwrap();
        if let Some(rest) = line.split("metrics on http://").nth(1) {
            break rest.split('/').next().unwrap().to_string();
        }
    };
    let get = |req: &str| {
        let mut s = std::net::TcpStream::connect(&addr).unwrap();
        s.write_all(req.as_bytes()).unwrap();
        let mut body = String::new();
        s.read_to_string(&mut body).unwrap();
        body
    };
    let t = Instant::now();
    loop {
        let m = get("GET /metrics HTTP/1.1\r\nHost: x\r\n\r\n");
        if m.contains("jnd_jobs_processed_total 1") {
            assert!(m.starts_with("HTTP/1.1 200") && m.contains("jnd_up 1") && m.contains("jnd_jobs_failed_total 0"), "{m}");
            break;
        }
        assert!(t.elapsed() < Duration::from_secs(60), "the job did not show up in the metrics: {m}");
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(get("GET /healthz HTTP/1.1\r\n\r\n").ends_with("\r\n\r\nok\n"));
    assert!(get("GET /nope HTTP/1.1\r\n\r\n").starts_with("HTTP/1.1 404"));
    assert!(get("POST /metrics HTTP/1.1\r\n\r\n").starts_with("HTTP/1.1 405"));
    Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap();
    assert!(child.wait().unwrap().success());
}

/// `--log-format json`: every log line is one JSON object with its fields.
#[test]
fn json_logs() {
    let dir = tempfile::tempdir().unwrap();
    let (inbox, outbox) = (dir.path().join("in"), dir.path().join("out"));
    std::fs::create_dir_all(&inbox).unwrap();
    gen("torus", "500", &inbox.join("t.ply"));
    let out = jnd(&["watch", "--inbox", inbox.to_str().unwrap(), "--outbox", outbox.to_str().unwrap(), "--settle-ms", "0", "--exit-when-idle", "--log-format", "json"], &[("JND_WATCH_POLL_MS", "20"), ("JND_GPU", "off")]);
    assert!(out.status.success());
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stderr).lines().map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON ({e}): {l}"))).collect();
    let done = lines.iter().find(|l| l["event"] == "done").expect("a done event");
    assert_eq!(done["input"], "t.ply");
    assert!(done["seconds"].as_f64().unwrap() >= 0.0 && done["level"] == "INFO");
    assert!(lines.iter().any(|l| l["event"] == "stopped" && l["processed"] == 1));
}

/// Sidecars: the files a `NAME.jnd.json` lists are one asset `NAME` with
/// the sidecar's settings, and none of them is an asset of its own; a
/// sidecar waits for its files; a bad sidecar fails at once, with its files.
#[test]
fn sidecars_group_files_and_set_settings() {
    let dir = tempfile::tempdir().unwrap();
    let (inbox, outbox) = (dir.path().join("in"), dir.path().join("out"));
    std::fs::create_dir_all(&inbox).unwrap();
    gen("torus", "4000", &inbox.join("part.obj"));
    std::fs::write(inbox.join("notes.txt"), "scanned 2026-12-01\n").unwrap();
    std::fs::write(inbox.join("grp.jnd.json"), r#"{"files": ["part.obj", "notes.txt"], "settings": {"simplify": {"triangles": 200}}}"#).unwrap();
    gen("sphere", "2000", &inbox.join("ball.ply"));
    std::fs::write(inbox.join("ball.jnd.json"), r#"{"settings": {"simplify": {"triangles": 1000000}}}"#).unwrap();
    gen("sphere", "500", &inbox.join("odd.ply"));
    std::fs::write(inbox.join("odd.jnd.json"), r#"{"settings": {"simplify": {"trinagles": 10}}}"#).unwrap();
    std::fs::write(inbox.join("late.jnd.json"), r#"{"files": ["late.ply"]}"#).unwrap();
    let j = watch_until_idle(&inbox, &outbox, "100");
    assert_eq!((j["processed"].as_u64(), j["failed"].as_u64()), (Some(2), Some(1)), "{j}");
    let grp = manifest_of(&outbox, "grp");
    assert_eq!(grp["settings"]["simplify"]["triangles"], 200, "{grp}");
    let base = grp["base_triangles"].as_u64().unwrap();
    assert!((150..=200).contains(&base), "simplify.triangles of the sidecar: {grp}");
    assert!(grp["input"].as_str().unwrap().ends_with("in/grp.jnd.json"));
    assert!(!outbox.join("part").exists() && !outbox.join("notes").exists(), "listed files are not assets of their own");
    let ball = manifest_of(&outbox, "ball");
    assert_eq!((ball["splits"].as_u64(), ball["base_triangles"].as_u64()), (Some(0), ball["triangles"].as_u64()), "at or below the target: {ball}");
    assert!(ball["skipped"]["simplify"].is_string(), "{ball}");
    let report = std::fs::read_to_string(outbox.join("failed/odd.jnd.json.error.txt")).unwrap();
    assert!(report.contains("in/odd.jnd.json") && report.contains("trinagles") && report.contains("attempts: 1"), "{report}");
    assert!(outbox.join("failed/odd.ply").is_file() && !inbox.join("odd.ply").exists(), "the sidecar's file fails with it");
    assert!(!outbox.join("late").exists() && inbox.join("late.jnd.json").exists(), "waits for its file");
    assert_outbox_whole(&outbox);

    // The late file arrives: the asset is processed; editing only the
    // sidecar's settings processes it again.
    gen("torus", "1000", &inbox.join("late.ply"));
    let j = watch_until_idle(&inbox, &outbox, "100");
    assert_eq!((j["processed"].as_u64(), j["skipped"].as_u64()), (Some(1), Some(2)), "{j}");
    assert!(outbox.join("late/late.jpm").is_file());
    std::fs::write(inbox.join("grp.jnd.json"), r#"{"files": ["part.obj", "notes.txt"], "settings": {"simplify": {"triangles": 400}}}"#).unwrap();
    let j = watch_until_idle(&inbox, &outbox, "100");
    assert_eq!(j["processed"], 1, "{j}");
    let grp = manifest_of(&outbox, "grp");
    assert!(grp["base_triangles"].as_u64().unwrap() > 300, "{grp}");
    assert_outbox_whole(&outbox);
}

/// A file renamed into the inbox (a writer's temp-then-rename) is whole
/// at once: it is taken without waiting out `settle_ms`.
#[test]
fn a_file_renamed_in_does_not_wait_to_settle() {
    use std::io::BufRead;
    let dir = tempfile::tempdir().unwrap();
    let (inbox, outbox) = (dir.path().join("in"), dir.path().join("out"));
    std::fs::create_dir_all(&inbox).unwrap();
    gen("torus", "2000", &dir.path().join("t.ply"));
    let mut child = Command::new(jnd_bin())
        .args(["watch", "--inbox", inbox.to_str().unwrap(), "--outbox", outbox.to_str().unwrap(), "--settle-ms", "20000"])
        .env("JND_GPU", "off")
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = std::io::BufReader::new(child.stderr.take().unwrap()).lines();
    assert!(lines.by_ref().map_while(Result::ok).any(|l| l.contains("job(s) at a time")), "the daemon started");
    std::thread::spawn(move || lines.for_each(drop));
    std::thread::sleep(Duration::from_millis(300));
    let t = Instant::now();
    std::fs::rename(dir.path().join("t.ply"), inbox.join("t.ply")).unwrap();
    while !outbox.join("t/manifest.json").exists() && t.elapsed() < Duration::from_secs(15) {
        std::thread::sleep(Duration::from_millis(10));
    }
    let took = t.elapsed();
    let _ = Command::new("kill").args(["-TERM", &child.id().to_string()]).status();
    assert!(child.wait().unwrap().success());
    assert!(took < Duration::from_secs(10), "renamed in: processed in {took:?}, not after the 20 s settle time");
    assert_outbox_whole(&outbox);
}
