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

/// Load a glTF file in the tools its users open it with, from
/// `tests/gltf_consumers/`: the Khronos validator and three.js's
/// GLTFLoader (Node, `npm ci` there), and Blender's glTF importer with a
/// Cycles render (`bpy` in `tests/gltf_consumers/.venv`, or the Python
/// named by `JND_BPY_PYTHON`). Each must succeed; a tool that is not
/// installed is skipped with a note, except under `CI`, where `.ci/run`
/// installs them all and a missing one fails. `render` is where Blender's
/// image goes.
pub fn check_in_gltf_consumers(gltf: &std::path::Path, render: &std::path::Path) {
    let dir = root().join("tests").join("gltf_consumers");
    let required = std::env::var_os("CI").is_some();
    let missing = |what: &str, how: &str| {
        assert!(!required, "{what} is not installed under CI ({how})");
        eprintln!("skipping {what}: not installed ({how})");
    };
    let run = |what: &str, mut c: Command| {
        let out = c.output().unwrap_or_else(|e| panic!("running {what}: {e}"));
        let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
        assert!(out.status.success(), "{what} rejected {}:\n{stdout}\n{stderr}", gltf.display());
        eprintln!("{what}: {}", stdout.lines().filter(|l| l.starts_with('{') || l.starts_with("BLENDER")).collect::<Vec<_>>().join(" "));
    };
    if dir.join("node_modules").join("three").is_dir() && dir.join("node_modules").join("gltf-validator").is_dir() {
        for (what, script) in [("the Khronos glTF validator", "validate.mjs"), ("three.js GLTFLoader", "three_load.mjs")] {
            let mut c = Command::new("node");
            c.arg(dir.join(script)).arg(gltf);
            run(what, c);
        }
    } else {
        missing("three.js and the glTF validator", "npm ci --prefix tests/gltf_consumers");
    }
    let python = std::env::var_os("JND_BPY_PYTHON").map(PathBuf::from).unwrap_or_else(|| dir.join(".venv").join("bin").join("python"));
    if python.is_file() {
        let mut c = Command::new(&python);
        c.arg(dir.join("blender_load.py")).arg(gltf).arg(render);
        run("Blender's glTF importer", c);
    } else {
        missing("Blender (bpy)", "python3 -m venv tests/gltf_consumers/.venv && tests/gltf_consumers/.venv/bin/pip install bpy==5.0.1");
    }
}
