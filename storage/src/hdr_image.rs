//! Reading and writing the images of a reflectance field: OpenEXR, Radiance
//! HDR and PNG (16-bit treated as linear HDR, 8-bit as sRGB LDR).
//!
//! Every image comes back as linear RGB in f32, row-major from the top left,
//! three samples per pixel. [`probe_image`] reads only the header, so a set of
//! images can be checked for equal sizes and the memory it needs can be
//! bounded before any pixel is decoded; [`read_rgb_into`] then decodes into a
//! caller-owned slice of exactly `width × height × 3` values.
//!
//! Bad samples: NaN or infinite values are an error naming the file and the
//! pixel; negative values (possible in EXR) are clamped to 0 and counted.
//! 8-bit PNGs are linearized with the sRGB transfer function and reported as
//! LDR, so the caller can warn.

use std::path::Path;

use crate::error::{ImportError, ImportErrorKind, Location, StoreError};

/// Images larger than this many pixels are refused before decoding.
pub const MAX_IMAGE_PIXELS: u64 = 1 << 28;

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ImageFormat {
    Exr,
    Hdr,
    Png,
    Jpeg,
}

impl ImageFormat {
    /// The format an extension names (`.exr`, `.hdr`/`.pic`, `.png`,
    /// `.jpg`/`.jpeg`).
    pub fn from_path(path: &Path) -> Option<ImageFormat> {
        match path.extension()?.to_str()?.to_ascii_lowercase().as_str() {
            "exr" => Some(ImageFormat::Exr),
            "hdr" | "pic" => Some(ImageFormat::Hdr),
            "png" => Some(ImageFormat::Png),
            "jpg" | "jpeg" => Some(ImageFormat::Jpeg),
            _ => None,
        }
    }
}

/// What the header of an image says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImageInfo {
    pub width: u32,
    pub height: u32,
    pub format: ImageFormat,
    /// False for 8-bit PNG and JPEG (display-referred, linearized on reading).
    pub hdr: bool,
}

impl ImageInfo {
    pub fn samples(&self) -> usize {
        self.width as usize * self.height as usize * 3
    }
}

/// What reading one image repaired.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReadReport {
    /// Negative samples set to 0.
    pub clamped_negative: u64,
}

fn err(path: &Path, location: Location, kind: ImportErrorKind) -> ImportError {
    ImportError::new(path, location, kind)
}

fn io_kind(e: impl std::fmt::Display) -> ImportErrorKind {
    ImportErrorKind::Io(e.to_string())
}

fn check_size(path: &Path, width: u64, height: u64) -> Result<(u32, u32), ImportError> {
    if width == 0 || height == 0 {
        return Err(err(path, Location::File, ImportErrorKind::Syntax(format!("image is {width} × {height} pixels"))));
    }
    if width * height > MAX_IMAGE_PIXELS || width > u32::MAX as u64 || height > u32::MAX as u64 {
        return Err(err(
            path,
            Location::File,
            ImportErrorKind::Unsupported(format!("image of {width} × {height} pixels (at most {MAX_IMAGE_PIXELS} pixels)")),
        ));
    }
    Ok((width as u32, height as u32))
}

fn image_reader(path: &Path) -> Result<image::ImageReader<std::io::BufReader<std::fs::File>>, ImportError> {
    let mut r = image::ImageReader::open(path)
        .map_err(|e| err(path, Location::File, io_kind(e)))?
        .with_guessed_format()
        .map_err(|e| err(path, Location::File, io_kind(e)))?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(1 << 20);
    limits.max_image_height = Some(1 << 20);
    limits.max_alloc = Some(MAX_IMAGE_PIXELS * 16);
    r.limits(limits);
    Ok(r)
}

/// Read only the header of an image.
pub fn probe_image(path: &Path) -> Result<ImageInfo, ImportError> {
    let format = ImageFormat::from_path(path).ok_or_else(|| {
        err(path, Location::File, ImportErrorKind::Unsupported("image format (expected .exr, .hdr, .png or .jpg)".into()))
    })?;
    match format {
        ImageFormat::Exr => {
            let meta = exr::meta::MetaData::read_from_file(path, false)
                .map_err(|e| err(path, Location::File, ImportErrorKind::Syntax(format!("not a readable OpenEXR file: {e}"))))?;
            let header = meta
                .headers
                .first()
                .ok_or_else(|| err(path, Location::File, ImportErrorKind::Syntax("OpenEXR file has no layer".into())))?;
            let names: Vec<String> = header.channels.list.iter().map(|c| c.name.to_string()).collect();
            for want in ["R", "G", "B"] {
                if !names.iter().any(|n| n == want) {
                    return Err(err(
                        path,
                        Location::File,
                        ImportErrorKind::Unsupported(format!("OpenEXR without an {want} channel (channels: {})", names.join(", "))),
                    ));
                }
            }
            let (width, height) = check_size(path, header.layer_size.0 as u64, header.layer_size.1 as u64)?;
            Ok(ImageInfo { width, height, format, hdr: true })
        }
        ImageFormat::Hdr | ImageFormat::Png | ImageFormat::Jpeg => {
            let decoder = image_reader(path)?
                .into_decoder()
                .map_err(|e| err(path, Location::File, ImportErrorKind::Syntax(format!("not a readable image: {e}"))))?;
            use image::ImageDecoder;
            let (w, h) = decoder.dimensions();
            let (width, height) = check_size(path, w as u64, h as u64)?;
            let bits = decoder.color_type().bits_per_pixel() / decoder.color_type().channel_count() as u16;
            let hdr = format == ImageFormat::Hdr || bits > 8;
            Ok(ImageInfo { width, height, format, hdr })
        }
    }
}

/// The sRGB transfer function's inverse: display value in [0, 1] → linear.
pub fn srgb_to_linear(v: f32) -> f32 {
    if v <= 0.04045 {
        v / 12.92
    } else {
        ((v + 0.055) / 1.055).powf(2.4)
    }
}

/// The sRGB transfer function: linear in [0, 1] → 8-bit display value.
pub fn linear_to_srgb8(v: f32) -> u8 {
    let v = v.clamp(0.0, 1.0);
    let e = if v <= 0.003_130_8 { 12.92 * v } else { 1.055 * v.powf(1.0 / 2.4) - 0.055 };
    (e * 255.0).round() as u8
}

/// Decode `path` (whose header [`probe_image`] returned `info`) into `out`,
/// which holds exactly `info.samples()` values.
pub fn read_rgb_into(path: &Path, info: &ImageInfo, out: &mut [f32]) -> Result<ReadReport, ImportError> {
    read_rgb_mapped(path, info, out, |v| v)
}

thread_local! {
    /// One decoding buffer per thread, reused from image to image (a fresh
    /// 12 MB buffer per megapixel image costs its page faults every time).
    static EXR_BUFFER: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// [`read_rgb_into`], storing `map(v)` for every checked, clamped sample `v`
/// (one pass over the decoded data, e.g. a log transform).
pub fn read_rgb_mapped(path: &Path, info: &ImageInfo, out: &mut [f32], map: impl Fn(f32) -> f32) -> Result<ReadReport, ImportError> {
    assert_eq!(out.len(), info.samples(), "output slice must hold width × height × 3 samples");
    let (w, h) = (info.width as usize, info.height as usize);
    match info.format {
        ImageFormat::Exr => {
            use exr::prelude::*;
            // The reader's callbacks must own their state: decode into this
            // thread's buffer (sized from the file's own header), then map.
            let buffer = EXR_BUFFER.with(|b| std::mem::take(&mut *b.borrow_mut()));
            let cell = std::cell::Cell::new(Some(buffer));
            let image = read()
                .no_deep_data()
                .largest_resolution_level()
                .rgb_channels(
                    |resolution, _| {
                        let mut v = cell.take().unwrap_or_default();
                        v.clear();
                        v.resize(resolution.width() * resolution.height() * 3, 0.0);
                        (resolution.width(), v)
                    },
                    |px: &mut (usize, Vec<f32>), pos, (r, g, b): (f32, f32, f32)| {
                        let i = (pos.y() * px.0 + pos.x()) * 3;
                        px.1[i..i + 3].copy_from_slice(&[r, g, b]);
                    },
                )
                .first_valid_layer()
                .all_attributes()
                .non_parallel()
                .from_file(path)
                .map_err(|e| err(path, Location::File, ImportErrorKind::Syntax(format!("OpenEXR decoding failed: {e}"))))?;
            let (_, pixels) = image.layer_data.channel_data.pixels;
            let result = if pixels.len() != out.len() {
                Err(err(path, Location::File, ImportErrorKind::Syntax("OpenEXR layer size changed between reads".into())))
            } else {
                finish(path, info, &pixels, out, map)
            };
            EXR_BUFFER.with(|b| *b.borrow_mut() = pixels);
            result
        }
        ImageFormat::Hdr | ImageFormat::Png | ImageFormat::Jpeg => {
            let img = image_reader(path)?
                .decode()
                .map_err(|e| err(path, Location::File, ImportErrorKind::Syntax(format!("image decoding failed: {e}"))))?;
            if img.width() as usize != w || img.height() as usize != h {
                return Err(err(path, Location::File, ImportErrorKind::Syntax("image size changed between reads".into())));
            }
            let rgb = img.to_rgb32f();
            if info.hdr {
                finish(path, info, rgb.as_raw(), out, map)
            } else {
                finish(path, info, rgb.as_raw(), out, |v| map(srgb_to_linear(v)))
            }
        }
    }
}

fn finish(path: &Path, info: &ImageInfo, src: &[f32], out: &mut [f32], map: impl Fn(f32) -> f32) -> Result<ReadReport, ImportError> {
    check_and_map(path, info, 0, src, out, map)
}

/// Check, clamp and map decoded samples into `out`, a chunk at a time (the
/// checks are branch-free reductions, so the common case vectorizes).
/// `src[0]` is sample `first` of the whole image (errors name its pixel).
pub(crate) fn check_and_map(
    path: &Path,
    info: &ImageInfo,
    first: usize,
    src: &[f32],
    out: &mut [f32],
    map: impl Fn(f32) -> f32,
) -> Result<ReadReport, ImportError> {
    const CHUNK: usize = 3 * 1024;
    // The negative samples, or the first chunk holding a non-finite one.
    // `move`: the map's captures become the closure's own values, which
    // LLVM keeps in registers instead of reloading them past every store.
    let checked = crate::wide_simd::wide(#[inline(always)] move || {
        let mut negative = 0u64;
        for (c, (s, d)) in src.chunks(CHUNK).zip(out.chunks_mut(CHUNK)).enumerate() {
            let finite = s.iter().fold(true, |ok, v| ok & v.is_finite());
            if !finite {
                return Err(c);
            }
            negative += s.iter().fold(0u32, |n, &v| n + (v < 0.0) as u32) as u64;
            for (d, &v) in d.iter_mut().zip(s) {
                *d = map(v.max(0.0));
            }
        }
        Ok(negative)
    });
    match checked {
        Ok(clamped_negative) => Ok(ReadReport { clamped_negative }),
        Err(c) => {
            let s = &src[c * CHUNK..];
            let i = first + c * CHUNK + s.iter().position(|v| !v.is_finite()).unwrap_or(0);
            let p = (i / 3) as u32;
            let channel = ["red", "green", "blue"][i % 3];
            Err(err(path, Location::Pixel { x: p % info.width, y: p / info.width }, ImportErrorKind::NonFinitePixel { channel }))
        }
    }
}

/// Read a whole image (probe + decode).
pub fn read_rgb(path: &Path) -> Result<(ImageInfo, Vec<f32>, ReadReport), ImportError> {
    let info = probe_image(path)?;
    let mut data = vec![0.0f32; info.samples()];
    let report = read_rgb_into(path, &info, &mut data)?;
    Ok((info, data, report))
}

/// Sample precision of a written OpenEXR file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExrPrecision {
    /// 32-bit float samples, uncompressed (exact; relit outputs).
    Float,
    /// 16-bit half samples, ZIP-compressed (48 bits per pixel, the usual
    /// capture format; generated test sets).
    Half,
}

/// Write linear RGB as an OpenEXR file, atomically (a temporary name in the
/// same folder, fsynced, renamed).
pub fn write_exr_rgb(path: &Path, width: u32, height: u32, rgb: &[f32]) -> Result<(), StoreError> {
    write_exr(path, width, height, rgb, ExrPrecision::Float)
}

pub fn write_exr(path: &Path, width: u32, height: u32, rgb: &[f32], precision: ExrPrecision) -> Result<(), StoreError> {
    use exr::prelude::*;
    assert_eq!(rgb.len(), width as usize * height as usize * 3);
    let w = width as usize;
    let tmp = crate::store::temp_sibling(path);
    let size = (width as usize, height as usize);
    let result = match precision {
        ExrPrecision::Float => {
            let pixels = SpecificChannels::rgb(|pos: Vec2<usize>| {
                let i = (pos.y() * w + pos.x()) * 3;
                (rgb[i], rgb[i + 1], rgb[i + 2])
            });
            Image::from_encoded_channels(size, Encoding::UNCOMPRESSED, pixels).write().non_parallel().to_file(&tmp)
        }
        ExrPrecision::Half => {
            let pixels = SpecificChannels::rgb(|pos: Vec2<usize>| {
                let i = (pos.y() * w + pos.x()) * 3;
                (f16::from_f32(rgb[i]), f16::from_f32(rgb[i + 1]), f16::from_f32(rgb[i + 2]))
            });
            Image::from_encoded_channels(size, Encoding::SMALL_LOSSLESS, pixels).write().non_parallel().to_file(&tmp)
        }
    };
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(StoreError::invalid(path, format!("writing OpenEXR failed: {e}")));
    }
    crate::store::commit_file(&tmp, path)
}

/// Write 8-bit sRGB RGB as PNG, atomically. `rgb` holds display values in [0, 255].
pub fn write_png_rgb8(path: &Path, width: u32, height: u32, rgb: Vec<u8>) -> Result<(), StoreError> {
    let tmp = crate::store::temp_sibling(path);
    let img = image::RgbImage::from_raw(width, height, rgb).ok_or_else(|| StoreError::invalid(path, "pixel count does not match the size"))?;
    img.save_with_format(&tmp, image::ImageFormat::Png).map_err(|e| StoreError::invalid(path, format!("writing PNG failed: {e}")))?;
    crate::store::commit_file(&tmp, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exr_round_trip_is_exact_and_nan_is_placed() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.exr");
        let (w, h) = (7u32, 5u32);
        let rgb: Vec<f32> = (0..w * h * 3).map(|i| (i as f32 * 0.37).exp() * 1e-3).collect();
        write_exr_rgb(&p, w, h, &rgb).unwrap();
        let (info, back, rep) = read_rgb(&p).unwrap();
        assert_eq!((info.width, info.height, info.hdr), (w, h, true));
        assert_eq!(back, rgb);
        assert_eq!(rep.clamped_negative, 0);

        let mut bad = rgb.clone();
        bad[(2 * w as usize + 3) * 3 + 1] = f32::NAN;
        bad[0] = -1.0;
        write_exr_rgb(&p, w, h, &bad).unwrap();
        let e = read_rgb(&p).unwrap_err();
        assert_eq!(e.location, Location::Pixel { x: 3, y: 2 });
        assert!(e.to_string().contains("green"), "{e}");
    }

    #[test]
    fn ldr_png_is_linearized_and_negative_exr_clamped() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.png");
        write_png_rgb8(&p, 2, 1, vec![0, 128, 255, 255, 255, 255]).unwrap();
        let (info, v, _) = read_rgb(&p).unwrap();
        assert!(!info.hdr);
        assert!((v[1] - srgb_to_linear(128.0 / 255.0)).abs() < 1e-6 && v[2] == 1.0);

        let e = dir.path().join("n.exr");
        write_exr_rgb(&e, 1, 1, &[-0.5, 1.0, 2.0]).unwrap();
        let (_, v, rep) = read_rgb(&e).unwrap();
        assert_eq!((v, rep.clamped_negative), (vec![0.0, 1.0, 2.0], 1));
    }

    #[test]
    fn radiance_hdr_and_16_bit_png_read_as_linear_hdr() {
        let dir = tempfile::tempdir().unwrap();
        // Radiance RGBE: 8-bit mantissas with a shared exponent (~1 % steps).
        let p = dir.path().join("a.hdr");
        let values = [0.001f32, 0.5, 1.0, 250.0, 7.0, 0.02];
        let pixels: Vec<image::Rgb<f32>> = values.chunks(3).map(|c| image::Rgb([c[0], c[1], c[2]])).collect();
        image::codecs::hdr::HdrEncoder::new(std::fs::File::create(&p).unwrap()).encode(&pixels, 2, 1).unwrap();
        let (info, v, _) = read_rgb(&p).unwrap();
        assert_eq!((info.width, info.height, info.format, info.hdr), (2, 1, ImageFormat::Hdr, true));
        // Each pixel's largest channel keeps 8 significant bits; smaller ones lose more.
        for (px, want) in v.chunks(3).zip(values.chunks(3)) {
            let big = want.iter().cloned().fold(0.0, f32::max);
            for (a, b) in px.iter().zip(want) {
                assert!((a - b).abs() <= big / 128.0, "{a} vs {b}");
            }
        }
        // 16-bit PNG: value / 65535, no transfer curve.
        let q = dir.path().join("b.png");
        let img = image::ImageBuffer::<image::Rgb<u16>, _>::from_raw(1, 1, vec![0u16, 32768, 65535]).unwrap();
        img.save(&q).unwrap();
        let (info, v, _) = read_rgb(&q).unwrap();
        assert!(info.hdr);
        assert_eq!(v, vec![0.0, 32768.0 / 65535.0, 1.0]);
    }

    #[test]
    fn garbage_is_a_file_error() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.exr");
        std::fs::write(&p, b"v/1\x01 not an exr").unwrap();
        assert!(probe_image(&p).is_err());
        let q = dir.path().join("x.txt");
        std::fs::write(&q, b"hello").unwrap();
        assert!(probe_image(&q).unwrap_err().to_string().contains("image format"));
    }
}
