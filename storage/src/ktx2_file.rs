//! KTX 2.0 files (Khronos KTX File Format Specification 2.0): the writer of
//! the light-field pack's textures and a checked reader for the subset it
//! writes.
//!
//! Subset: one mip level, no supercompression, 2D textures, optionally cube
//! maps (`faceCount = 6`) and arrays (`layerCount > 0`), in two formats:
//! `VK_FORMAT_BC1_RGB_UNORM_BLOCK` (131, the eigenimages) and
//! `VK_FORMAT_R8_UNORM` (9, the weights). Each file carries the basic data
//! format descriptor of its format and key/value pairs sorted by key, the
//! first being `KTXwriter`; jnd's own keys start with `jnd`.
//!
//! Layout written (all little-endian): identifier (12 bytes), header (36),
//! index (32), level index (24), DFD, key/value data, padding to the level
//! alignment (8 for BC1, 4 for R8), level data. Level data is ordered layer
//! by layer, face by face (+X, −X, +Y, −Y, +Z, −Z), rows top to bottom.
//!
//! The reader refuses everything else with an error naming the file and the
//! byte offset; it checks every offset and length against the file size and
//! the level size against the one the header implies before copying.

use std::path::Path;

use crate::error::{ImportError, ImportErrorKind, Location, StoreError};

pub const IDENTIFIER: [u8; 12] = [0xAB, 0x4B, 0x54, 0x58, 0x20, 0x32, 0x30, 0xBB, 0x0D, 0x0A, 0x1A, 0x0A];
const HEADER_BYTES: usize = 80;
const LEVEL_INDEX_BYTES: usize = 24;
/// Textures larger than this on a side are refused by the reader.
pub const MAX_SIDE: u32 = 1 << 16;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ktx2Format {
    /// BC1 (DXT1) RGB, 8 bytes per 4×4 block.
    Bc1Rgb,
    /// One unsigned normalized byte per texel.
    R8,
}

impl Ktx2Format {
    pub fn vk_format(self) -> u32 {
        match self {
            Ktx2Format::Bc1Rgb => 131,
            Ktx2Format::R8 => 9,
        }
    }
    fn from_vk(v: u32) -> Option<Ktx2Format> {
        match v {
            131 => Some(Ktx2Format::Bc1Rgb),
            9 => Some(Ktx2Format::R8),
            _ => None,
        }
    }
    /// Bytes of one face of one layer.
    pub fn face_bytes(self, width: u32, height: u32) -> Option<u64> {
        match self {
            Ktx2Format::Bc1Rgb => (width.div_ceil(4) as u64).checked_mul(height.div_ceil(4) as u64)?.checked_mul(8),
            Ktx2Format::R8 => (width as u64).checked_mul(height as u64),
        }
    }
    fn alignment(self) -> usize {
        match self {
            Ktx2Format::Bc1Rgb => 8,
            Ktx2Format::R8 => 4,
        }
    }
    /// The basic data format descriptor (dfdTotalSize word included).
    fn dfd(self) -> Vec<u8> {
        // (colorModel, texelBlockDimension − 1, bytesPlane0, bitLength − 1, sampleUpper)
        let (model, block, bytes, bits, upper) = match self {
            Ktx2Format::Bc1Rgb => (128u8, 3u8, 8u8, 63u8, u32::MAX),
            Ktx2Format::R8 => (1, 0, 1, 7, 255),
        };
        let block_size: u32 = 24 + 16;
        let mut d = Vec::with_capacity(4 + block_size as usize);
        d.extend_from_slice(&(4 + block_size).to_le_bytes());
        d.extend_from_slice(&0u32.to_le_bytes()); // vendorId 0 (Khronos), descriptorType 0 (basic)
        d.extend_from_slice(&(2u32 | (block_size << 16)).to_le_bytes()); // versionNumber 2, descriptorBlockSize
        d.extend_from_slice(&[model, 1, 1, 0]); // model, BT.709 primaries, linear transfer, straight alpha
        d.extend_from_slice(&[block, block, 0, 0]);
        d.extend_from_slice(&[bytes, 0, 0, 0, 0, 0, 0, 0]);
        // One sample: bit offset 0, bit length, channel 0 (BC1 colour / red), position 0.
        d.extend_from_slice(&0u16.to_le_bytes());
        d.extend_from_slice(&[bits, 0]);
        d.extend_from_slice(&[0, 0, 0, 0]);
        d.extend_from_slice(&0u32.to_le_bytes());
        d.extend_from_slice(&upper.to_le_bytes());
        d
    }
}

/// A texture in the subset above. `layers` is 0 for a non-array texture;
/// `faces` is 1 or 6. `data` holds `max(layers, 1) × faces` faces.
#[derive(Debug, Clone, PartialEq)]
pub struct Ktx2Texture {
    pub format: Ktx2Format,
    pub width: u32,
    pub height: u32,
    pub layers: u32,
    pub faces: u32,
    pub data: Vec<u8>,
    /// Key/value pairs besides `KTXwriter` (written sorted by key).
    pub key_values: Vec<(String, String)>,
}

impl Ktx2Texture {
    /// Bytes the level must hold, or None when that overflows.
    pub fn level_bytes(format: Ktx2Format, width: u32, height: u32, layers: u32, faces: u32) -> Option<u64> {
        format.face_bytes(width, height)?.checked_mul(layers.max(1) as u64)?.checked_mul(faces as u64)
    }

    /// One face of one layer.
    pub fn face(&self, layer: u32, face: u32) -> &[u8] {
        let n = self.format.face_bytes(self.width, self.height).unwrap_or(0) as usize;
        let i = (layer * self.faces + face) as usize;
        &self.data[i * n..(i + 1) * n]
    }

    /// The value of a key/value pair.
    pub fn value(&self, key: &str) -> Option<&str> {
        self.key_values.iter().find(|(k, _)| k == key).map(|(_, v)| v.as_str())
    }

    /// The file's bytes. Panics when `data` does not match the header fields
    /// (a programming error, not bad input).
    pub fn to_bytes(&self) -> Vec<u8> {
        let level = Self::level_bytes(self.format, self.width, self.height, self.layers, self.faces).expect("texture size fits u64");
        assert_eq!(level, self.data.len() as u64, "level data does not match the texture's size");
        assert!(self.faces == 1 || (self.faces == 6 && self.width == self.height), "cube faces must be square");
        let dfd = self.format.dfd();
        let mut kv: Vec<(String, String)> = vec![("KTXwriter".into(), format!("jnd {}", env!("CARGO_PKG_VERSION")))];
        kv.extend(self.key_values.iter().cloned());
        kv.sort_by(|a, b| a.0.as_bytes().cmp(b.0.as_bytes()));
        let mut kvd = Vec::new();
        for (k, v) in &kv {
            let len = (k.len() + 1 + v.len() + 1) as u32;
            kvd.extend_from_slice(&len.to_le_bytes());
            kvd.extend_from_slice(k.as_bytes());
            kvd.push(0);
            kvd.extend_from_slice(v.as_bytes());
            kvd.push(0);
            while kvd.len() % 4 != 0 {
                kvd.push(0);
            }
        }
        let dfd_offset = HEADER_BYTES + LEVEL_INDEX_BYTES;
        let kvd_offset = dfd_offset + dfd.len();
        let data_offset = (kvd_offset + kvd.len()).next_multiple_of(self.format.alignment());
        let mut out = Vec::with_capacity(data_offset + self.data.len());
        out.extend_from_slice(&IDENTIFIER);
        for v in [self.format.vk_format(), 1, self.width, self.height, 0, self.layers, self.faces, 1, 0] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        for v in [dfd_offset as u32, dfd.len() as u32, kvd_offset as u32, kvd.len() as u32] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&0u64.to_le_bytes()); // no supercompression global data
        out.extend_from_slice(&0u64.to_le_bytes());
        for v in [data_offset as u64, level, level] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&dfd);
        out.extend_from_slice(&kvd);
        out.resize(data_offset, 0);
        out.extend_from_slice(&self.data);
        out
    }

    /// Write atomically.
    pub fn write(&self, path: &Path) -> Result<(), StoreError> {
        crate::store::write_file_atomic(path, &self.to_bytes())
    }

    /// Read and check a file of the subset.
    pub fn read(path: &Path) -> Result<Ktx2Texture, ImportError> {
        let bytes = std::fs::read(path).map_err(|e| ImportError::new(path, Location::File, ImportErrorKind::Io(e.to_string())))?;
        Self::parse(&bytes).map_err(|(at, kind)| ImportError::new(path, Location::Byte(at as u64), kind))
    }

    /// Parse bytes; the error carries the byte offset of the field at fault.
    pub fn parse(b: &[u8]) -> Result<Ktx2Texture, (usize, ImportErrorKind)> {
        use ImportErrorKind::{Syntax, Truncated, Unsupported};
        let u32_at = |at: usize| -> Result<u32, (usize, ImportErrorKind)> {
            b.get(at..at + 4).map(|s| u32::from_le_bytes(s.try_into().unwrap())).ok_or((at, Truncated("KTX2 header".into())))
        };
        let u64_at = |at: usize| -> Result<u64, (usize, ImportErrorKind)> {
            b.get(at..at + 8).map(|s| u64::from_le_bytes(s.try_into().unwrap())).ok_or((at, Truncated("KTX2 header".into())))
        };
        if b.len() < 12 || b[..12] != IDENTIFIER {
            return Err((0, Syntax("not a KTX 2.0 file (identifier)".into())));
        }
        let format = Ktx2Format::from_vk(u32_at(12)?).ok_or((12, Unsupported(format!("vkFormat {} (jnd reads BC1 RGB and R8)", u32_at(12).unwrap_or(0)))))?;
        let (width, height, depth, layers, faces, levels, scheme) =
            (u32_at(20)?, u32_at(24)?, u32_at(28)?, u32_at(32)?, u32_at(36)?, u32_at(40)?, u32_at(44)?);
        if width == 0 || height == 0 || width > MAX_SIDE || height > MAX_SIDE || depth != 0 {
            return Err((20, Unsupported(format!("texture of {width} × {height} × {depth} texels"))));
        }
        if layers > MAX_SIDE {
            return Err((32, Unsupported(format!("{layers} array layers"))));
        }
        if !(faces == 1 || faces == 6 && width == height) {
            return Err((36, Syntax(format!("faceCount {faces} for a {width} × {height} texture"))));
        }
        if levels != 1 {
            return Err((40, Unsupported(format!("{levels} mip levels (jnd writes one)"))));
        }
        if scheme != 0 {
            return Err((44, Unsupported(format!("supercompression scheme {scheme}"))));
        }
        let (kvd_offset, kvd_len) = (u32_at(56)? as usize, u32_at(60)? as usize);
        let (offset, len) = (u64_at(HEADER_BYTES)?, u64_at(HEADER_BYTES + 8)?);
        let expected = Self::level_bytes(format, width, height, layers, faces).ok_or((20, Unsupported("texture size".into())))?;
        if len != expected {
            return Err((HEADER_BYTES + 8, Syntax(format!("level holds {len} bytes, the header implies {expected}"))));
        }
        let end = offset.checked_add(len).filter(|&e| e <= b.len() as u64).ok_or((HEADER_BYTES, Truncated(format!("level data of {len} bytes at {offset}"))))?;
        let kvd = b.get(kvd_offset..kvd_offset.saturating_add(kvd_len)).ok_or((56, Truncated("key/value data".into())))?;
        let mut key_values = Vec::new();
        let mut at = 0usize;
        while at + 4 <= kvd.len() {
            let n = u32::from_le_bytes(kvd[at..at + 4].try_into().unwrap()) as usize;
            let entry = kvd.get(at + 4..at + 4 + n).ok_or((kvd_offset + at, Truncated("key/value entry".into())))?;
            let text = entry.strip_suffix(&[0]).unwrap_or(entry);
            let split = text.iter().position(|&c| c == 0).ok_or((kvd_offset + at, Syntax("key/value entry without a NUL after the key".into())))?;
            let key = std::str::from_utf8(&text[..split]).map_err(|_| (kvd_offset + at, Syntax("key is not UTF-8".into())))?;
            let value = String::from_utf8_lossy(&text[split + 1..]).into_owned();
            if key != "KTXwriter" {
                key_values.push((key.to_string(), value));
            }
            at = (at + 4 + n).next_multiple_of(4);
        }
        Ok(Ktx2Texture { format, width, height, layers, faces, data: b[offset as usize..end as usize].to_vec(), key_values })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(format: Ktx2Format, w: u32, h: u32, layers: u32, faces: u32) -> Ktx2Texture {
        let n = Ktx2Texture::level_bytes(format, w, h, layers, faces).unwrap() as usize;
        Ktx2Texture {
            format,
            width: w,
            height: h,
            layers,
            faces,
            data: (0..n).map(|i| (i * 7 % 251) as u8).collect(),
            key_values: vec![("jndMin".into(), "-1.5 0 2".into()), ("jndTerm".into(), "3".into())],
        }
    }

    #[test]
    fn round_trip_and_independent_parser() {
        for t in [sample(Ktx2Format::Bc1Rgb, 13, 6, 0, 1), sample(Ktx2Format::R8, 253, 8, 0, 1), sample(Ktx2Format::R8, 16, 16, 5, 6)] {
            let bytes = t.to_bytes();
            assert_eq!(Ktx2Texture::parse(&bytes).unwrap(), t);
            let r = ktx2::Reader::new(&bytes[..]).expect("the ktx2 crate parses it");
            let h = r.header();
            assert_eq!(h.format.map(|f| f.value()), Some(t.format.vk_format()));
            assert_eq!((h.pixel_width, h.pixel_height, h.layer_count, h.face_count, h.level_count), (t.width, t.height, t.layers, t.faces, 1));
            let level = r.levels().next().unwrap();
            assert_eq!(level.data, &t.data[..]);
            let keys: Vec<String> = r.key_value_data().map(|(k, _)| k.to_string()).collect();
            assert_eq!(keys, ["KTXwriter", "jndMin", "jndTerm"]);
            let dfd = r.dfd_blocks().next().expect("a DFD block");
            let basic = ktx2::DfdBlockBasic::parse(dfd.data).unwrap();
            let bc1 = t.format == Ktx2Format::Bc1Rgb;
            assert_eq!(basic.header.color_model.map(|m| m.value()), Some(if bc1 { 128 } else { 1 }));
            assert_eq!(basic.header.bytes_planes[0], if bc1 { 8 } else { 1 });
        }
    }

    #[test]
    fn every_truncation_and_bad_field_is_an_error() {
        let bytes = sample(Ktx2Format::Bc1Rgb, 8, 8, 0, 1).to_bytes();
        for n in 0..bytes.len() {
            assert!(Ktx2Texture::parse(&bytes[..n]).is_err(), "truncated to {n} bytes");
        }
        for (at, v) in [(12usize, 37u32), (20, 0), (36, 5), (40, 2), (44, 1), (88, 9999)] {
            let mut b = bytes.clone();
            b[at..at + 4].copy_from_slice(&v.to_le_bytes());
            let e = Ktx2Texture::parse(&b).unwrap_err();
            assert!(e.0 == at || e.0 == at - 8, "field at {at} blamed byte {}", e.0);
        }
    }
}
