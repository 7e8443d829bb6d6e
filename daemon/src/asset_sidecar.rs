//! Asset sidecars: `NAME.jnd.json` says which files form one asset and
//! which settings it takes (DESIGN §2, docs/watch.md).
//!
//! ```json
//! {"files": ["scan.obj", "scan.mtl", "albedo.png"],
//!  "settings": {"simplify": {"error": 0.005}, "lightfield": {"terms": 12}}}
//! ```
//!
//! Beside loose files (in the inbox, or given to `jnd process`), the
//! sidecar gathers its `files` (names in the same folder) into the asset
//! `NAME`; without `files`, its `lights` (a light-field sidecar,
//! `jnd_storage::lightfield_input`) or else the files whose stem is `NAME`.
//! Inside a folder asset, the folder's one `*.jnd.json` gives the folder's
//! settings. `settings` holds config sections (`Config::PER_ASSET_SECTIONS`)
//! merged over the daemon's configuration, checked like a config file.
//! Errors name the sidecar and the key.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde::Deserialize;

use crate::cmd::BadInput;
use crate::config::Config;

/// Return a [`BadInput`] from the enclosing function.
macro_rules! bad {
    ($($t:tt)*) => { return Err(BadInput(format!($($t)*)).into()) };
}

pub const SUFFIX: &str = ".jnd.json";

/// Larger than any sidecar a person writes; a claim beyond it is refused
/// before it is read.
const MAX_SIDECAR_BYTES: u64 = 16 << 20;

#[derive(Deserialize, Default)]
pub struct AssetSidecar {
    pub files: Option<Vec<String>>,
    #[serde(default)]
    pub settings: serde_json::Map<String, serde_json::Value>,
    lights: Option<Vec<Light>>,
}

#[derive(Deserialize)]
struct Light {
    file: String,
}

pub fn is_sidecar(name: &str) -> bool {
    name.len() > SUFFIX.len() && name.ends_with(SUFFIX)
}

/// The asset a sidecar names: `scan.jnd.json` → `scan`.
pub fn asset_stem(name: &str) -> &str {
    name.strip_suffix(SUFFIX).unwrap_or(name)
}

pub fn read(path: &Path) -> Result<AssetSidecar> {
    let len = std::fs::metadata(path).with_context(|| format!("reading {}", path.display()))?.len();
    if len > MAX_SIDECAR_BYTES {
        bad!("{}: {len} bytes, more than a sidecar's {} MiB", path.display(), MAX_SIDECAR_BYTES >> 20);
    }
    let text = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_slice(&text).map_err(|e| BadInput(format!("{}: line {}, column {}: {e}", path.display(), e.line(), e.column())).into())
}

impl AssetSidecar {
    /// Names (in the sidecar's folder) of the files of the asset `stem`:
    /// `files`, else the lights' files, else the entries `stem.*` listed
    /// in `entries`. Every name is a plain file name, not the sidecar.
    pub fn members(&self, sidecar: &Path, stem: &str, entries: &[String]) -> Result<Vec<String>> {
        let own = format!("{stem}{SUFFIX}");
        let names: Vec<String> = match (&self.files, &self.lights) {
            (Some(f), _) => f.clone(),
            (None, Some(l)) => l.iter().map(|l| l.file.clone()).collect(),
            (None, None) => entries.iter().filter(|e| **e != own && Path::new(e.as_str()).file_stem().and_then(|s| s.to_str()) == Some(stem)).cloned().collect(),
        };
        if names.is_empty() {
            bad!("{}: lists no files (give \"files\": [\"NAME.obj\", …], or drop it beside files named {stem}.*)", sidecar.display());
        }
        for (i, n) in names.iter().enumerate() {
            if n.is_empty() || n.contains('/') || n.contains('\\') || n == "." || n == ".." || *n == own {
                bad!("{}: files[{i}] = {n:?}: give a file name in the same folder (no paths, not the sidecar)", sidecar.display());
            }
            if names[..i].contains(n) {
                bad!("{}: files[{i}] = {n:?} is listed twice", sidecar.display());
            }
        }
        Ok(names)
    }
}

/// The settings of a folder asset's sidecar, if it has one.
pub fn folder_settings(dir: &Path) -> Result<Option<(PathBuf, serde_json::Map<String, serde_json::Value>)>> {
    let mut found = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_str().is_some_and(is_sidecar) && e.path().is_file())
        .map(|e| e.path());
    let Some(path) = found.next() else { return Ok(None) };
    if let Some(other) = found.next() {
        bad!("{}: more than one sidecar ({} and {})", dir.display(), path.display(), other.display());
    }
    let s = read(&path)?;
    Ok((!s.settings.is_empty()).then_some((path, s.settings)))
}

/// `cfg` with the settings of `sidecar` merged over it; the error names the sidecar.
pub fn apply(cfg: &Config, sidecar: &Path, settings: &serde_json::Map<String, serde_json::Value>) -> Result<Config> {
    // On one line: a TOML error spans several.
    cfg.with_overrides(settings).map_err(|e| BadInput(format!("{}: {}", sidecar.display(), format!("{e:#}").split_whitespace().collect::<Vec<_>>().join(" "))).into())
}

/// Gather a loose sidecar's files into the folder `dest/STEM/` (hard
/// links, or copies across file systems), with the sidecar itself; that
/// folder is then an ordinary folder asset.
pub fn gather(sidecar: &Path, dest: &Path) -> Result<PathBuf> {
    let name = sidecar.file_name().and_then(|n| n.to_str()).context("sidecar name")?;
    let stem = asset_stem(name);
    let dir = jnd_storage::store::parent_dir(sidecar);
    let entries: Vec<String> = std::fs::read_dir(&dir)?.filter_map(|e| e.ok()?.file_name().into_string().ok()).collect();
    let s = read(sidecar)?;
    let members = s.members(sidecar, stem, &entries)?;
    let folder = dest.join(stem);
    std::fs::create_dir_all(&folder).with_context(|| format!("creating {}", folder.display()))?;
    for m in members.iter().map(String::as_str).chain([name]) {
        let src = dir.join(m);
        if !src.is_file() {
            bad!("{}: lists {m}, which is not a file beside it", sidecar.display());
        }
        link_or_copy(&src, &folder.join(m))?;
    }
    Ok(folder)
}

/// Hard-link `src` to `dst`, or copy it where no link can be made.
pub fn link_or_copy(src: &Path, dst: &Path) -> Result<()> {
    if std::fs::hard_link(src, dst).is_err() {
        std::fs::copy(src, dst).with_context(|| format!("copying {} to {}", src.display(), dst.display()))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sidecar(json: &str) -> AssetSidecar {
        serde_json::from_str(json).unwrap()
    }

    #[test]
    fn members_from_files_lights_or_stem() {
        let p = Path::new("in/scan.jnd.json");
        let entries: Vec<String> = ["scan.obj", "scan.mtl", "scan.jnd.json", "scanner.ply", "other.ply"].map(String::from).to_vec();
        assert_eq!(sidecar(r#"{"files": ["a.obj", "b.png"]}"#).members(p, "scan", &entries).unwrap(), ["a.obj", "b.png"]);
        assert_eq!(sidecar(r#"{"lights": [{"file": "l0.exr", "theta": 0, "phi": 0}]}"#).members(p, "scan", &entries).unwrap(), ["l0.exr"]);
        let mut by_stem = sidecar("{}").members(p, "scan", &entries).unwrap();
        by_stem.sort();
        assert_eq!(by_stem, ["scan.mtl", "scan.obj"]);
        for bad in [r#"{"files": []}"#, r#"{"files": ["../x.obj"]}"#, r#"{"files": ["a/b.obj"]}"#, r#"{"files": ["scan.jnd.json"]}"#, r#"{"files": ["a", "a"]}"#] {
            let e = sidecar(bad).members(p, "scan", &entries).unwrap_err().to_string();
            assert!(e.contains("scan.jnd.json"), "{bad}: {e}");
        }
        assert!(sidecar("{}").members(p, "none", &entries).is_err());
    }

    #[test]
    fn settings_merge_and_are_checked() {
        let cfg = Config::load(None).unwrap();
        let s = sidecar(r#"{"settings": {"simplify": {"error": 0, "triangles": 500}, "lightfield": {"terms": 12}}}"#);
        let c = cfg.with_overrides(&s.settings).unwrap();
        assert_eq!((c.simplify.error, c.simplify.triangles, c.lightfield.terms), (0.0, 500, 12));
        assert_eq!(c.memory_budget, cfg.memory_budget);
        for bad in [
            r#"{"settings": {"watch": {"inbox": "x"}}}"#,
            r#"{"settings": {"simplify": {"eror": 0.1}}}"#,
            r#"{"settings": {"simplify": {"error": -1}}}"#,
            r#"{"settings": {"simplify": 3}}"#,
            r#"{"settings": {"memory_budget": "1GiB"}}"#,
        ] {
            assert!(cfg.with_overrides(&sidecar(bad).settings).is_err(), "{bad}");
        }
    }
}
