//! A BTF delivered as a zip archive (the Bonn database ships its BTFs so):
//! the archive's images and sidecar are unpacked, flat, into a folder that
//! [`crate::btf_input::scan_btf`] then reads like any BTF folder.
//!
//! Entries may sit in sub-folders (an archive usually holds one folder of
//! images); only their file names are kept. Directories, hidden entries
//! (`.…`, `__MACOSX/…`) and files that are neither images nor a `*.jnd.json`
//! sidecar are skipped. Bounded: the bytes written stop at `max_bytes`
//! whatever the entries' headers claim, so a zip bomb is an error, not a
//! full disk. Errors name the archive and the entry: a damaged archive,
//! an encrypted or unsupported entry, an unsafe name (`..`, absolute), two
//! entries of the same file name, an archive over the limit.

use std::io::{Read, Write};
use std::path::Path;

use crate::error::{ImportError, ImportErrorKind, Location};
use crate::hdr_image::ImageFormat;

fn error(zip: &Path, entry: Option<&str>, kind: ImportErrorKind) -> ImportError {
    let path = match entry {
        Some(e) => zip.join(e),
        None => zip.to_path_buf(),
    };
    ImportError::new(path, Location::File, kind)
}

/// The archive `zip`, its central directory read.
fn open(zip: &Path) -> Result<zip::ZipArchive<std::io::BufReader<std::fs::File>>, ImportError> {
    let file = std::fs::File::open(zip).map_err(|e| error(zip, None, ImportErrorKind::Io(e.to_string())))?;
    zip::ZipArchive::new(std::io::BufReader::new(file)).map_err(|e| error(zip, None, ImportErrorKind::Syntax(format!("not a readable zip archive: {e}"))))
}

/// Whether `path` names a zip archive (by extension).
pub fn is_zip(path: &Path) -> bool {
    path.is_file() && path.extension().and_then(|e| e.to_str()).is_some_and(|e| e.eq_ignore_ascii_case("zip"))
}

/// Whether the file `name` belongs to a BTF (an image or a sidecar).
fn wanted(name: &str) -> bool {
    !name.starts_with('.') && (name.ends_with(".jnd.json") || ImageFormat::from_path(Path::new(name)).is_some())
}

/// How many of the archive's images carry Bonn names (`tl… pl… tv… pv…`):
/// whether a dropped zip is a BTF. Reads the central directory only.
pub fn bonn_images(zip: &Path) -> Result<usize, ImportError> {
    let archive = open(zip)?;
    let bonn = |n: &str| {
        let name = n.rsplit('/').next().unwrap_or("");
        let stem = Path::new(name).file_stem().and_then(|s| s.to_str()).unwrap_or("");
        wanted(name) && !name.ends_with(".jnd.json") && crate::btf_input::bonn_angles_in_name(stem).is_some()
    };
    Ok(archive.file_names().filter(|n| n.as_deref().is_ok_and(bonn)).count())
}

/// An error about a file of the folder `unpacked` (where `zip` was
/// unpacked) named as the entry of the archive instead.
pub fn named_in_archive(zip: &Path, unpacked: &Path, mut e: ImportError) -> ImportError {
    if let Ok(rest) = e.path.strip_prefix(unpacked) {
        e.path = zip.join(rest);
    }
    e
}

/// Unpack the BTF files of the archive `zip` into the folder `into`
/// (existing, empty), writing at most `max_bytes`; returns the files
/// written.
pub fn unpack_btf_zip(zip: &Path, into: &Path, max_bytes: u64) -> Result<usize, ImportError> {
    let mut archive = open(zip)?;
    let mut written = 0u64;
    let mut names = std::collections::HashMap::<String, String>::new();
    for i in 0..archive.len() {
        let mut entry = archive.by_index(i).map_err(|e| error(zip, None, ImportErrorKind::Unsupported(format!("entry {i}: {e}"))))?;
        let full = entry.name().map_err(|e| error(zip, None, ImportErrorKind::Syntax(format!("entry {i}: a name that is not text: {e}"))))?.to_string();
        if entry.is_dir() || full.split('/').any(|part| part.starts_with('.') || part == "__MACOSX") {
            continue;
        }
        let Some(safe) = entry.enclosed_name() else {
            return Err(error(zip, Some(&full), ImportErrorKind::Syntax("an entry name that leaves the archive's folder (`..` or absolute)".into())));
        };
        let Some(name) = safe.file_name().and_then(|n| n.to_str()).map(str::to_string) else { continue };
        if !wanted(&name) {
            continue;
        }
        if let Some(other) = names.insert(name.clone(), full.clone()) {
            return Err(error(zip, Some(&full), ImportErrorKind::Syntax(format!("the same file name as {other}: a BTF's images lie in one folder"))));
        }
        let out_path = into.join(&name);
        let mut out = std::fs::File::create(&out_path).map_err(|e| error(&out_path, None, ImportErrorKind::Io(e.to_string())))?;
        // Copy at most what is left of the limit, plus one byte to tell
        // "exactly at the limit" from "over it".
        let left = max_bytes - written;
        let mut limited = (&mut entry).take(left + 1);
        let mut buf = vec![0u8; 1 << 16];
        let mut copied = 0u64;
        loop {
            let n = limited.read(&mut buf).map_err(|e| error(zip, Some(&full), ImportErrorKind::Truncated(format!("the entry does not decompress: {e}"))))?;
            if n == 0 {
                break;
            }
            copied += n as u64;
            if copied > left {
                return Err(error(zip, Some(&full), ImportErrorKind::MemoryBudget { needed_bytes: written + copied, budget_bytes: max_bytes }));
            }
            out.write_all(&buf[..n]).map_err(|e| error(&out_path, None, ImportErrorKind::Io(e.to_string())))?;
        }
        written += copied;
    }
    Ok(names.len())
}

#[cfg(test)]
mod tests {
    use super::*;
    use zip::write::SimpleFileOptions;

    fn archive(path: &Path, entries: &[(&str, &[u8])]) {
        let mut w = zip::ZipWriter::new(std::fs::File::create(path).unwrap());
        for (name, data) in entries {
            if name.ends_with('/') {
                w.add_directory(*name, SimpleFileOptions::default()).unwrap();
            } else {
                w.start_file(*name, SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated)).unwrap();
                w.write_all(data).unwrap();
            }
        }
        w.finish().unwrap();
    }

    #[test]
    fn images_are_unpacked_flat_and_the_rest_skipped() {
        let d = tempfile::tempdir().unwrap();
        let z = d.path().join("fabric.zip");
        let png = [7u8; 3000];
        archive(&z, &[("fabric/", b""), ("fabric/tl000 pl000 tv000 pv000.png", &png), ("fabric/readme.txt", b"hi"), ("__MACOSX/fabric/._x.png", b"junk"), ("fabric/btf.jnd.json", b"{}")]);
        let out = d.path().join("out");
        std::fs::create_dir(&out).unwrap();
        assert_eq!(unpack_btf_zip(&z, &out, 1 << 20).unwrap(), 2);
        assert_eq!(std::fs::read(out.join("tl000 pl000 tv000 pv000.png")).unwrap(), png);
        assert!(out.join("btf.jnd.json").is_file() && !out.join("readme.txt").exists() && !out.join("._x.png").exists());
        assert_eq!(bonn_images(&z).unwrap(), 1);
        let e = ImportError::new(out.join("x.png"), Location::File, ImportErrorKind::Empty);
        assert_eq!(named_in_archive(&z, &out, e).path, z.join("x.png"));
    }

    #[test]
    fn bad_archives_are_named_errors() {
        let d = tempfile::tempdir().unwrap();
        let out = d.path().join("out");
        std::fs::create_dir(&out).unwrap();
        // Over the limit: stops at it, whatever the entry is.
        let z = d.path().join("big.zip");
        archive(&z, &[("a.png", &vec![0u8; 5000]), ("b.png", &vec![0u8; 5000])]);
        let e = unpack_btf_zip(&z, &out, 8000).unwrap_err();
        assert!(matches!(e.kind, ImportErrorKind::MemoryBudget { budget_bytes: 8000, .. }) && e.path.ends_with("big.zip/b.png"), "{e}");
        assert!(std::fs::metadata(out.join("b.png")).unwrap().len() <= 3000);
        // Two entries of one name in different folders.
        let z = d.path().join("twice.zip");
        archive(&z, &[("x/a.png", b"1"), ("y/a.png", b"2")]);
        let e = unpack_btf_zip(&z, &tempfile::tempdir().unwrap().path(), 1 << 20).unwrap_err();
        assert!(e.to_string().contains("the same file name as x/a.png"), "{e}");
        // Not an archive, and a truncated one.
        let z = d.path().join("no.zip");
        std::fs::write(&z, b"PK\x03\x04 not really").unwrap();
        let e = unpack_btf_zip(&z, &out, 1 << 20).unwrap_err();
        assert!(e.to_string().contains("no.zip") && e.to_string().contains("not a readable zip archive"), "{e}");
        let z = d.path().join("cut.zip");
        archive(&z, &[("a.png", &vec![1u8; 5000])]);
        let bytes = std::fs::read(&z).unwrap();
        std::fs::write(&z, &bytes[..bytes.len() / 2]).unwrap();
        assert!(unpack_btf_zip(&z, &out, 1 << 20).is_err());
    }
}
