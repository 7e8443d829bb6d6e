//! Reading a band of pixel rows of an OpenEXR image, decoding only the
//! chunks (scan-line blocks or tiles) that overlap it.
//!
//! A reflectance field read band by band (every image's rows `y0..y1` at
//! once) never needs more than one band of every image in memory; this is
//! the reader that makes it cost one decode of each chunk, not one of each
//! image per band. Values come back exactly as [`crate::hdr_image`] gives
//! them (linear RGB in f32, three per pixel, row-major), with the same
//! checks: NaN or infinite samples are an error naming the file and the
//! pixel, negative ones are clamped to 0 and counted.
//!
//! Only the common layout is read this way ([`row_layout`]): one layer, one
//! resolution level, R, G and B sampled at every pixel, as f16 or f32. Any
//! other file is read whole by `hdr_image`.

use std::path::Path;

use exr::block::reader::ChunksReader;
use exr::math::Vec2;
use exr::meta::attribute::SampleType;

use crate::error::{ImportError, ImportErrorKind, Location};
use crate::hdr_image::{check_and_map, ImageInfo, ReadReport};

fn err(path: &Path, location: Location, kind: ImportErrorKind) -> ImportError {
    ImportError::new(path, location, kind)
}

fn exr_err(path: &Path, e: exr::error::Error) -> ImportError {
    err(path, Location::File, ImportErrorKind::Syntax(format!("OpenEXR decoding failed: {e}")))
}

/// How a file's channels map to R, G, B, with their sample types.
struct Channels {
    index: [usize; 3],
    kind: [SampleType; 3],
}

fn channels_of(header: &exr::meta::header::Header) -> Option<Channels> {
    let list = &header.channels.list;
    let mut index = [0; 3];
    let mut kind = [SampleType::F32; 3];
    for (c, name) in ["R", "G", "B"].iter().enumerate() {
        let i = list.iter().position(|d| d.name.to_string() == *name)?;
        if list[i].sampling != Vec2(1, 1) || list[i].sample_type == SampleType::U32 {
            return None;
        }
        index[c] = i;
        kind[c] = list[i].sample_type;
    }
    Some(Channels { index, kind })
}

/// The height in pixel rows of the file's chunks, when it can be read by
/// rows (see the module comment); `None` when it must be read whole.
pub fn row_layout(path: &Path) -> Result<Option<usize>, ImportError> {
    let meta = exr::meta::MetaData::read_from_file(path, false)
        .map_err(|e| err(path, Location::File, ImportErrorKind::Syntax(format!("not a readable OpenEXR file: {e}"))))?;
    let [header] = meta.headers.as_slice() else {
        return Ok(None);
    };
    if channels_of(header).is_none() {
        return Ok(None);
    }
    Ok(match header.blocks {
        exr::meta::BlockDescription::ScanLines => Some(header.compression.scan_lines_per_block()),
        exr::meta::BlockDescription::Tiles(t) if t.level_mode == exr::meta::attribute::LevelMode::Singular => Some(t.tile_size.height()),
        exr::meta::BlockDescription::Tiles(_) => None,
    })
}

thread_local! {
    /// One band's decoded RGB per thread, reused from band to band.
    static BAND_RGB: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Decode rows `y0..y1` of the OpenEXR image at `path` (whose header gave
/// `info`) and store `map(v)` of every checked, clamped sample into `out`,
/// which holds exactly `(y1 − y0) × width × 3` values.
pub fn read_rows_mapped(path: &Path, info: &ImageInfo, y0: usize, y1: usize, out: &mut [f32], map: impl Fn(f32) -> f32) -> Result<ReadReport, ImportError> {
    let w = info.width as usize;
    assert!(y0 <= y1 && y1 <= info.height as usize, "rows {y0}..{y1} outside the image");
    assert_eq!(out.len(), (y1 - y0) * w * 3, "output slice must hold the band's samples");
    let file = std::fs::File::open(path).map_err(|e| err(path, Location::File, ImportErrorKind::Io(e.to_string())))?;
    let reader = exr::block::read(std::io::BufReader::new(file), false).map_err(|e| exr_err(path, e))?;
    let header = reader.headers().first().ok_or_else(|| err(path, Location::File, ImportErrorKind::Syntax("OpenEXR file has no layer".into())))?;
    if reader.headers().len() != 1 || (header.layer_size.0, header.layer_size.1) != (w, info.height as usize) {
        return Err(err(path, Location::File, ImportErrorKind::Syntax("OpenEXR layout changed between reads".into())));
    }
    let ch = channels_of(header).ok_or_else(|| err(path, Location::File, ImportErrorKind::Syntax("OpenEXR channels changed between reads".into())))?;
    let channels = header.channels.clone();
    let chunks = reader
        .filter_chunks(false, |_, _, b| b.layer == 0 && b.level == Vec2(0, 0) && b.pixel_position.y() < y1 && b.pixel_position.y() + b.pixel_size.height() > y0)
        .map_err(|e| exr_err(path, e))?;
    let mut rgb = BAND_RGB.with(|b| std::mem::take(&mut *b.borrow_mut()));
    rgb.clear();
    rgb.resize(out.len(), 0.0);
    let mut halfs: Vec<half::f16> = Vec::new();
    let mut line = Vec::new();
    let mut decompressor = chunks.sequential_decompressor(false);
    let mut result = Ok(());
    let mut delivered = 0usize;
    while let Some(block) = decompressor.next() {
        let block = match block {
            Ok(b) => b,
            Err(e) => {
                result = Err(exr_err(path, e));
                break;
            }
        };
        for l in block.lines(&channels) {
            let (x, y, n) = (l.location.position.x(), l.location.position.y(), l.location.sample_count);
            let Some(c) = ch.index.iter().position(|&i| i == l.location.channel) else {
                continue;
            };
            if y < y0 || y >= y1 || x + n > w {
                continue;
            }
            delivered += n;
            line.resize(n, 0f32);
            match ch.kind[c] {
                SampleType::F16 => {
                    halfs.clear();
                    halfs.extend(l.value.chunks_exact(2).map(|b| half::f16::from_bits(u16::from_ne_bytes([b[0], b[1]]))));
                    half::slice::HalfFloatSliceExt::convert_to_f32_slice(&halfs[..], &mut line[..]);
                }
                _ => line.iter_mut().zip(l.value.chunks_exact(4)).for_each(|(d, b)| *d = f32::from_ne_bytes([b[0], b[1], b[2], b[3]])),
            }
            let row = &mut rgb[((y - y0) * w + x) * 3..];
            for (i, &v) in line.iter().enumerate() {
                row[i * 3 + c] = v;
            }
        }
    }
    if result.is_ok() && delivered != out.len() {
        result = Err(err(
            path,
            Location::File,
            ImportErrorKind::Syntax(format!("OpenEXR chunks of rows {y0}..{y1} are missing or damaged ({delivered} of {} samples)", out.len())),
        ));
    }
    let result = result.and_then(|()| check_and_map(path, info, y0 * w * 3, &rgb, out, map));
    BAND_RGB.with(|b| *b.borrow_mut() = rgb);
    result
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hdr_image::{probe_image, read_rgb, write_exr, ExrPrecision};

    fn image(w: usize, h: usize) -> Vec<f32> {
        (0..w * h * 3).map(|i| ((i * 37 % 1001) as f32 * 0.013).powi(2)).collect()
    }

    /// Any band of rows equals the same rows of the whole image, for half
    /// and full precision and bands that cut chunks in the middle.
    #[test]
    fn bands_equal_the_rows_of_the_whole_image() {
        let dir = tempfile::tempdir().unwrap();
        let (w, h) = (37, 53);
        for precision in [ExrPrecision::Half, ExrPrecision::Float] {
            let path = dir.path().join(format!("{precision:?}.exr"));
            write_exr(&path, w as u32, h as u32, &image(w, h), precision).unwrap();
            let info = probe_image(&path).unwrap();
            let lines = row_layout(&path).unwrap().expect("written files are readable by rows");
            assert!(lines >= 1);
            let (_, whole, _) = read_rgb(&path).unwrap();
            for (y0, y1) in [(0, h), (0, 1), (5, 21), (16, 32), (50, 53), (7, 7)] {
                let mut band = vec![0f32; (y1 - y0) * w * 3];
                read_rows_mapped(&path, &info, y0, y1, &mut band, |v| v).unwrap();
                assert_eq!(band, whole[y0 * w * 3..y1 * w * 3], "{precision:?} rows {y0}..{y1}");
            }
        }
    }

    #[test]
    fn a_bad_sample_is_named_by_its_pixel() {
        let dir = tempfile::tempdir().unwrap();
        let (w, h) = (8, 40);
        let mut px = image(w, h);
        px[(33 * w + 5) * 3 + 1] = f32::INFINITY;
        let path = dir.path().join("inf.exr");
        write_exr(&path, w as u32, h as u32, &px, ExrPrecision::Float).unwrap();
        let info = probe_image(&path).unwrap();
        let mut band = vec![0f32; 10 * w * 3];
        read_rows_mapped(&path, &info, 0, 10, &mut band, |v| v).expect("rows without the bad sample read");
        let e = read_rows_mapped(&path, &info, 30, 40, &mut band, |v| v).unwrap_err();
        assert!(matches!(e.location, Location::Pixel { x: 5, y: 33 }), "{e}");
    }

    #[test]
    fn a_truncated_file_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let (w, h) = (64, 64);
        let path = dir.path().join("cut.exr");
        write_exr(&path, w as u32, h as u32, &image(w, h), ExrPrecision::Half).unwrap();
        let info = probe_image(&path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() * 2 / 3]).unwrap();
        let mut band = vec![0f32; 16 * w * 3];
        assert!(read_rows_mapped(&path, &info, 48, 64, &mut band, |v| v).is_err());
    }
}
