//! Which images of a folder form a reflectance field, and their directions.
//!
//! Directions come from a sidecar `*.jnd.json` in the folder:
//! `{"lights": [{"file": "a.exr", "direction": [x, y, z]}, …]}` (or
//! `"theta"`/`"phi"` in degrees instead of `"direction"`); without one, from
//! file names ending in `_t<θ>_p<φ>` before the extension (degrees; θ from
//! +z, φ from +x towards +y), e.g. `knight_t045_p090.exr` (also when the
//! sidecar has no `"lights"`, only an asset's settings). Images are `.exr`,
//! `.hdr` or `.png`; other files are ignored.
//!
//! Errors name the file: an image with no direction, a listed file that is
//! missing, a zero or non-finite direction, two images with the same
//! direction (within 0.01°), more than one sidecar, no image at all.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::error::{ImportError, ImportErrorKind, Location};
use crate::hdr_image::ImageFormat;

#[derive(Debug, Clone, PartialEq)]
pub struct LightImage {
    pub path: PathBuf,
    /// File name relative to the folder.
    pub file: String,
    /// Unit direction.
    pub direction: [f32; 3],
}

/// The folder's `*.jnd.json`: its lights, when the names do not carry
/// them; other keys (an asset's `settings`) are the daemon's.
#[derive(Deserialize)]
struct Sidecar {
    lights: Option<Vec<SidecarLight>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SidecarLight {
    file: String,
    direction: Option<[f64; 3]>,
    theta: Option<f64>,
    phi: Option<f64>,
}

fn syntax(path: &Path, location: Location, msg: String) -> ImportError {
    ImportError::new(path, location, ImportErrorKind::Syntax(msg))
}

/// Unit direction of polar angle θ and azimuth φ, in degrees.
pub fn direction_from_angles(theta_deg: f64, phi_deg: f64) -> [f64; 3] {
    let (t, p) = (theta_deg.to_radians(), phi_deg.to_radians());
    [t.sin() * p.cos(), t.sin() * p.sin(), t.cos()]
}

/// θ and φ of `NAME_t<θ>_p<φ>`.
fn angles_in_name(stem: &str) -> Option<(f64, f64)> {
    let (rest, phi) = stem.rsplit_once("_p")?;
    let (_, theta) = rest.rsplit_once("_t")?;
    Some((theta.parse().ok()?, phi.parse().ok()?))
}

fn unit(path: &Path, d: [f64; 3]) -> Result<[f32; 3], ImportError> {
    let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    if !n.is_finite() || n < 1e-12 {
        return Err(syntax(path, Location::File, format!("direction {d:?} is zero or not finite")));
    }
    Ok([(d[0] / n) as f32, (d[1] / n) as f32, (d[2] / n) as f32])
}

/// The names of the plain files of `dir`, sorted (for the folder inputs:
/// light fields and BTFs).
pub fn sorted_file_names(dir: &Path) -> Result<Vec<String>, ImportError> {
    let io = |e: std::io::Error| ImportError::new(dir, Location::File, ImportErrorKind::Io(e.to_string()));
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .map_err(io)?
        .filter_map(|e| e.ok())
        .filter(|e| e.file_type().map(|t| t.is_file()).unwrap_or(false))
        .filter_map(|e| e.file_name().into_string().ok())
        .collect();
    names.sort();
    Ok(names)
}

/// The images of `dir` and their directions, sorted by file name.
pub fn scan_folder(dir: &Path) -> Result<Vec<LightImage>, ImportError> {
    let names = sorted_file_names(dir)?;
    let sidecars: Vec<&String> = names.iter().filter(|n| n.ends_with(".jnd.json")).collect();
    let mut lights = Vec::new();
    let listed = match sidecars.as_slice() {
        [] => None,
        [one] => {
            let sidecar = dir.join(one);
            let text = std::fs::read(&sidecar).map_err(|e| ImportError::new(&sidecar, Location::File, ImportErrorKind::Io(e.to_string())))?;
            let s: Sidecar = serde_json::from_slice(&text).map_err(|e| syntax(&sidecar, Location::Line(e.line() as u64), e.to_string()))?;
            s.lights.map(|l| (sidecar, l))
        }
        _ => {
            return Err(syntax(dir, Location::File, format!("more than one sidecar: {}", sidecars.iter().map(|s| s.as_str()).collect::<Vec<_>>().join(", "))));
        }
    };
    match listed {
        None => {
            for name in names.iter().filter(|n| !n.starts_with('.') && ImageFormat::from_path(Path::new(n)).is_some()) {
                let path = dir.join(name);
                let stem = Path::new(name).file_stem().and_then(|s| s.to_str()).unwrap_or("");
                let (t, p) = angles_in_name(stem).ok_or_else(|| {
                    syntax(&path, Location::File, "no light direction: name it NAME_t<θ>_p<φ> (degrees) or list it in a *.jnd.json sidecar".into())
                })?;
                lights.push(LightImage { direction: unit(&path, direction_from_angles(t, p))?, path, file: name.clone() });
            }
        }
        Some((sidecar, listed)) => {
            for (i, l) in listed.iter().enumerate() {
                let at = format!("lights[{i}] ({})", l.file);
                let d = match (l.direction, l.theta, l.phi) {
                    (Some(d), None, None) => d,
                    (None, Some(t), Some(p)) => direction_from_angles(t, p),
                    _ => return Err(syntax(&sidecar, Location::File, format!("{at}: give either \"direction\" or both \"theta\" and \"phi\""))),
                };
                let path = dir.join(&l.file);
                if l.file.contains("..") || Path::new(&l.file).is_absolute() || !path.is_file() {
                    return Err(syntax(&sidecar, Location::File, format!("{at}: no such image in the folder")));
                }
                lights.push(LightImage { direction: unit(&sidecar, d)?, path, file: l.file.clone() });
            }
        }
    }
    if lights.is_empty() {
        return Err(ImportError::new(dir, Location::File, ImportErrorKind::Empty));
    }
    for i in 0..lights.len() {
        for j in i + 1..lights.len() {
            let (a, b) = (lights[i].direction, lights[j].direction);
            let dot = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) as f64;
            if dot > (0.01f64).to_radians().cos() {
                return Err(syntax(&lights[j].path, Location::File, format!("same light direction as {}", lights[i].file)));
            }
        }
    }
    Ok(lights)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_sidecar_and_errors() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        for n in ["a_t000_p000.exr", "b_t090_p090.exr", "notes.txt"] {
            std::fs::write(d.join(n), b"x").unwrap();
        }
        let l = scan_folder(d).unwrap();
        assert_eq!(l.len(), 2);
        assert!((l[0].direction[2] - 1.0).abs() < 1e-6 && (l[1].direction[1] - 1.0).abs() < 1e-6);

        std::fs::write(d.join("c_t090.00_p90.0.exr"), b"x").unwrap();
        assert!(scan_folder(d).unwrap_err().to_string().contains("same light direction as b_t090_p090.exr"));
        std::fs::remove_file(d.join("c_t090.00_p90.0.exr")).unwrap();
        std::fs::write(d.join("nodir.exr"), b"x").unwrap();
        assert!(scan_folder(d).unwrap_err().to_string().contains("nodir.exr"));

        std::fs::write(d.join("set.jnd.json"), br#"{"lights": [{"file": "nodir.exr", "direction": [0, 0, 2]}, {"file": "a_t000_p000.exr", "theta": 90, "phi": 0}]}"#).unwrap();
        let l = scan_folder(d).unwrap();
        assert_eq!(l.iter().map(|l| l.file.as_str()).collect::<Vec<_>>(), ["nodir.exr", "a_t000_p000.exr"]);
        assert_eq!(l[0].direction, [0.0, 0.0, 1.0]);
        std::fs::write(d.join("set.jnd.json"), br#"{"lights": [{"file": "gone.exr", "direction": [0, 0, 1]}]}"#).unwrap();
        assert!(scan_folder(d).unwrap_err().to_string().contains("gone.exr"));
        std::fs::write(d.join("set.jnd.json"), br#"{"lights": [{"file": "a_t000_p000.exr", "direction": [0, 0, 0]}]}"#).unwrap();
        assert!(scan_folder(d).unwrap_err().to_string().contains("zero"));
    }
}
