//! Helpers for the workspace-level end-to-end tests: they run the real `jnd`
//! binary, built once per test run by the same cargo.

use std::path::PathBuf;
use std::process::{Command, Output};
use std::sync::OnceLock;

/// The workspace root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).parent().expect("tests/ sits in the workspace").to_path_buf()
}

/// Path of the `jnd` binary (debug profile), built on first use.
pub fn jnd_bin() -> PathBuf {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        let status = Command::new(env!("CARGO"))
            .args(["build", "--quiet", "-p", "jnd"])
            .current_dir(root())
            .status()
            .expect("running cargo build -p jnd");
        assert!(status.success(), "cargo build -p jnd failed");
        let target = std::env::var_os("CARGO_TARGET_DIR").map(PathBuf::from).unwrap_or_else(|| root().join("target"));
        let bin = target.join("debug").join("jnd");
        assert!(bin.is_file(), "{} missing after build", bin.display());
        bin
    })
    .clone()
}

/// Run `jnd ARGS…` with extra environment variables.
pub fn jnd(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut c = Command::new(jnd_bin());
    c.args(args);
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().expect("running jnd")
}

/// The single JSON object a `--json` command printed on stdout.
pub fn json_of(out: &Output) -> serde_json::Value {
    let text = String::from_utf8_lossy(&out.stdout);
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "expected exactly one JSON line on stdout, got: {text}");
    serde_json::from_str(lines[0]).unwrap_or_else(|e| panic!("stdout is not JSON ({e}): {text}"))
}
