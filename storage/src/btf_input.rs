//! Which images of a folder form a BTF, and their light and view
//! directions (thesis ch. 6; issue: the Bonn layout or a sidecar).
//!
//! Directions come from the Bonn file names — `tl{θl} pl{φl} tv{θv}
//! pv{φv}` before the extension, degrees, separated by spaces, underscores
//! or nothing (`tl015 pl060 tv000 pv000.jpg`) — or from a `*.jnd.json`
//! sidecar: `{"btf": [{"file": "a.exr", "light": [θ, φ], "view": [θ, φ]},
//! …], "linear": false}` (degrees). θ is from the normal (+z), φ from +x
//! toward +y (the texel rows). Images are `.exr`, `.hdr`, `.png` or
//! `.jpg`; 8-bit ones are display-encoded and linearized (sRGB curve)
//! unless the sidecar says `"linear": true` (or, without a sidecar
//! saying either, the caller's configuration does). Other files are ignored.
//!
//! Errors name the file: no directions in its name, a listed file that is
//! missing, angles outside θ ∈ [0°, 90°), two images of the same pair of
//! directions (within 0.01°), images of different sizes, no image.
//! Pairs without their reciprocal (light and view swapped) are counted in
//! [`BtfInput::reciprocal_pairs`]; the decomposition needs some.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::error::{ImportError, ImportErrorKind, Location};
use crate::hdr_image::{probe_image, ImageFormat, ImageInfo};
use crate::lightfield_input::{direction_from_angles, sorted_file_names};

#[derive(Debug, Clone, PartialEq)]
pub struct BtfImage {
    pub path: PathBuf,
    pub file: String,
    /// (θ, φ) of the light and of the view, degrees.
    pub light: (f64, f64),
    pub view: (f64, f64),
}

#[derive(Debug, Clone, PartialEq)]
pub struct BtfInput {
    pub images: Vec<BtfImage>,
    pub width: u32,
    pub height: u32,
    /// Whether 8-bit images hold linear values already, as the sidecar
    /// says; `None` when it does not (the caller's configuration decides).
    pub linear: Option<bool>,
    /// True if any image is 8-bit (display-referred).
    pub ldr: bool,
    /// For each image, the index of its reciprocal, if present.
    pub reciprocal: Vec<Option<usize>>,
}

impl BtfInput {
    pub fn reciprocal_pairs(&self) -> usize {
        self.reciprocal.iter().filter(|r| r.is_some()).count()
    }
}

#[derive(Deserialize)]
struct Sidecar {
    btf: Option<Vec<SidecarImage>>,
    #[serde(default)]
    linear: Option<bool>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SidecarImage {
    file: String,
    light: [f64; 2],
    view: [f64; 2],
}

fn syntax(path: &Path, msg: String) -> ImportError {
    ImportError::new(path, Location::File, ImportErrorKind::Syntax(msg))
}

/// The number after `key` in `s` (digits, one point), and the rest.
fn number_after<'a>(s: &'a str, key: &str) -> Option<(f64, &'a str)> {
    let at = s.find(key)? + key.len();
    let rest = &s[at..];
    let end = rest.find(|c: char| !(c.is_ascii_digit() || c == '.')).unwrap_or(rest.len());
    Some((rest[..end].parse().ok()?, &rest[end..]))
}

/// (light, view) of a Bonn name `tl… pl… tv… pv…`.
pub fn bonn_angles_in_name(stem: &str) -> Option<((f64, f64), (f64, f64))> {
    let (tl, rest) = number_after(stem, "tl")?;
    let (pl, rest) = number_after(rest, "pl")?;
    let (tv, rest) = number_after(rest, "tv")?;
    let (pv, _) = number_after(rest, "pv")?;
    Some(((tl, pl), (tv, pv)))
}

/// The Bonn-layout file name of a pair of directions.
pub fn bonn_name(light: (f64, f64), view: (f64, f64), ext: &str) -> String {
    format!("tl{:03} pl{:03} tv{:03} pv{:03}.{ext}", light.0.round() as i64, light.1.round() as i64, view.0.round() as i64, view.1.round() as i64)
}

fn angle_distance_deg(a: (f64, f64), b: (f64, f64)) -> f64 {
    let (x, y) = (direction_from_angles(a.0, a.1), direction_from_angles(b.0, b.1));
    (x[0] * y[0] + x[1] * y[1] + x[2] * y[2]).clamp(-1.0, 1.0).acos().to_degrees()
}

/// The BTF images of `dir`, sorted by file name, with their sizes checked.
pub fn scan_btf(dir: &Path) -> Result<BtfInput, ImportError> {
    let names = sorted_file_names(dir)?;
    let sidecars: Vec<&String> = names.iter().filter(|n| n.ends_with(".jnd.json")).collect();
    let (listed, linear) = match sidecars.as_slice() {
        [] => (None, None),
        [one] => {
            let p = dir.join(one);
            let text = std::fs::read(&p).map_err(|e| ImportError::new(&p, Location::File, ImportErrorKind::Io(e.to_string())))?;
            let s: Sidecar = serde_json::from_slice(&text).map_err(|e| ImportError::new(&p, Location::Line(e.line() as u64), ImportErrorKind::Syntax(e.to_string())))?;
            (s.btf.map(|l| (p, l)), s.linear)
        }
        _ => return Err(syntax(dir, format!("more than one sidecar: {}", sidecars.iter().map(|s| s.as_str()).collect::<Vec<_>>().join(", ")))),
    };
    let mut images = Vec::new();
    match listed {
        None => {
            for name in names.iter().filter(|n| !n.starts_with('.') && ImageFormat::from_path(Path::new(n)).is_some()) {
                let path = dir.join(name);
                let stem = Path::new(name).file_stem().and_then(|s| s.to_str()).unwrap_or("");
                let (light, view) = bonn_angles_in_name(stem)
                    .ok_or_else(|| syntax(&path, "no directions: name it `tl<θ> pl<φ> tv<θ> pv<φ>` (degrees) or list it in a *.jnd.json sidecar".into()))?;
                images.push(BtfImage { path, file: name.clone(), light, view });
            }
        }
        Some((sidecar, list)) => {
            for (i, l) in list.iter().enumerate() {
                let path = dir.join(&l.file);
                if l.file.contains("..") || Path::new(&l.file).is_absolute() || !path.is_file() {
                    return Err(syntax(&sidecar, format!("btf[{i}] ({}): no such image in the folder", l.file)));
                }
                images.push(BtfImage { path, file: l.file.clone(), light: (l.light[0], l.light[1]), view: (l.view[0], l.view[1]) });
            }
        }
    }
    if images.is_empty() {
        return Err(ImportError::new(dir, Location::File, ImportErrorKind::Empty));
    }
    for im in &images {
        for (what, (t, p)) in [("light", im.light), ("view", im.view)] {
            if !(0.0..90.0).contains(&t) || !p.is_finite() {
                return Err(syntax(&im.path, format!("{what} θ = {t}°, φ = {p}° (θ must lie in [0°, 90°))")));
            }
        }
    }
    // Duplicates and reciprocals: pairs sorted by their directions.
    let mut reciprocal = vec![None; images.len()];
    for i in 0..images.len() {
        for j in 0..images.len() {
            if i == j {
                continue;
            }
            let (a, b) = (&images[i], &images[j]);
            if j > i && angle_distance_deg(a.light, b.light) < 0.01 && angle_distance_deg(a.view, b.view) < 0.01 {
                return Err(syntax(&b.path, format!("same light and view as {}", a.file)));
            }
            if reciprocal[i].is_none() && angle_distance_deg(a.light, b.view) < 0.01 && angle_distance_deg(a.view, b.light) < 0.01 {
                reciprocal[i] = Some(j);
            }
        }
    }
    let infos: Vec<ImageInfo> = images.iter().map(|im| probe_image(&im.path)).collect::<Result<_, _>>()?;
    let (width, height) = (infos[0].width, infos[0].height);
    if let Some((im, info)) = images.iter().zip(&infos).find(|(_, i)| (i.width, i.height) != (width, height)) {
        return Err(syntax(&im.path, format!("{}×{} pixels, {} has {width}×{height}", info.width, info.height, images[0].file)));
    }
    let ldr = infos.iter().any(|i| !i.hdr);
    Ok(BtfInput { images, width, height, linear, ldr, reciprocal })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn png(path: &Path, w: u32, h: u32) {
        image::RgbImage::new(w, h).save(path).unwrap();
    }

    #[test]
    fn bonn_names_sidecars_and_their_errors() {
        assert_eq!(bonn_angles_in_name("tl015 pl060 tv000 pv000"), Some(((15.0, 60.0), (0.0, 0.0))));
        assert_eq!(bonn_angles_in_name("tl15_pl60.5_tv30_pv120"), Some(((15.0, 60.5), (30.0, 120.0))));
        assert_eq!(bonn_angles_in_name("tl015 pl060"), None);
        assert_eq!(bonn_name((15.0, 60.0), (0.0, 0.0), "png"), "tl015 pl060 tv000 pv000.png");
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        for (l, v) in [((15.0, 60.0), (30.0, 0.0)), ((30.0, 0.0), (15.0, 60.0)), ((0.0, 0.0), (45.0, 90.0))] {
            png(&d.join(bonn_name(l, v, "png")), 4, 3);
        }
        std::fs::write(d.join("notes.txt"), b"x").unwrap();
        let b = scan_btf(d).unwrap();
        assert_eq!((b.images.len(), b.width, b.height, b.ldr, b.reciprocal_pairs()), (3, 4, 3, true, 2));
        png(&d.join("tl0_pl0_tv45_pv90.png"), 4, 3);
        let e = scan_btf(d).unwrap_err().to_string();
        assert!(e.contains("same light and view"), "{e}");
        std::fs::remove_file(d.join("tl0_pl0_tv45_pv90.png")).unwrap();
        png(&d.join("tl075 pl000 tv000 pv000.png"), 5, 3);
        let e = scan_btf(d).unwrap_err().to_string();
        assert!(e.contains("tl075") && e.contains("5×3"), "{e}");
        std::fs::remove_file(d.join("tl075 pl000 tv000 pv000.png")).unwrap();
        png(&d.join("tl095 pl000 tv000 pv000.png"), 4, 3);
        assert!(scan_btf(d).unwrap_err().to_string().contains("θ must lie"));
        std::fs::remove_file(d.join("tl095 pl000 tv000 pv000.png")).unwrap();
        png(&d.join("other.png"), 4, 3);
        assert!(scan_btf(d).unwrap_err().to_string().contains("other.png"));
        std::fs::write(d.join("btf.jnd.json"), br#"{"btf": [{"file": "other.png", "light": [10, 0], "view": [20, 0]}], "linear": true}"#).unwrap();
        let b = scan_btf(d).unwrap();
        assert_eq!((b.images.len(), b.linear, b.images[0].light), (1, Some(true), (10.0, 0.0)));
    }
}
