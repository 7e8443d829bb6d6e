//! A buffered, position-tracking reader shared by the streaming importers.
//!
//! It holds at most one chunk of the file (`CHUNK_BYTES`) plus the bytes of the
//! token or record being read, whatever the file size. It knows the byte
//! offset and (for text) the 1-based line of what it returns, so errors can say
//! where they happened. Text is handled as bytes; tokens are checked for UTF-8
//! only where they are turned into strings.

use std::io::Read;

use crate::error::{ImportErrorKind, Location};

/// Bytes read from the file per refill: 1 MiB.
const CHUNK_BYTES: usize = 1 << 20;

pub struct ByteStream<R: Read> {
    inner: R,
    buf: Vec<u8>,
    /// `pos <= len <= buf.len()`; bytes `pos..len` are unread.
    pos: usize,
    len: usize,
    /// File offset of `buf[0]`.
    base: u64,
    /// 1-based line of the byte at `pos` (counted only by the text methods).
    line: u64,
    eof: bool,
}

impl<R: Read> ByteStream<R> {
    pub fn new(inner: R) -> Self {
        ByteStream { inner, buf: vec![0; CHUNK_BYTES], pos: 0, len: 0, base: 0, line: 1, eof: false }
    }

    /// Byte offset of the next unread byte.
    pub fn offset(&self) -> u64 {
        self.base + self.pos as u64
    }

    pub fn line(&self) -> u64 {
        self.line
    }

    pub fn byte_location(&self) -> Location {
        Location::Byte(self.offset())
    }

    pub fn line_location(&self) -> Location {
        Location::Line(self.line)
    }

    /// Make at least `n` unread bytes available if the file has them;
    /// returns how many are available (less than `n` only at end of file).
    fn fill(&mut self, n: usize) -> Result<usize, ImportErrorKind> {
        if self.len - self.pos >= n || self.eof {
            return Ok(self.len - self.pos);
        }
        // Move the unread tail to the front, grow only if one record is larger than a chunk.
        self.buf.copy_within(self.pos..self.len, 0);
        self.base += self.pos as u64;
        self.len -= self.pos;
        self.pos = 0;
        if self.buf.len() < n {
            self.buf.resize(n, 0);
        }
        while self.len < n && !self.eof {
            match self.inner.read(&mut self.buf[self.len..]) {
                Ok(0) => self.eof = true,
                Ok(k) => self.len += k,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(ImportErrorKind::Io(e.to_string())),
            }
        }
        Ok(self.len - self.pos)
    }

    /// The next `n` bytes, or a `Truncated` error naming `what`.
    pub fn take(&mut self, n: usize, what: &str) -> Result<&[u8], ImportErrorKind> {
        if self.fill(n)? < n {
            return Err(ImportErrorKind::Truncated(format!("expected {n} more bytes for {what}")));
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    /// Skip `n` bytes.
    pub fn skip(&mut self, mut n: u64, what: &str) -> Result<(), ImportErrorKind> {
        while n > 0 {
            let avail = self.fill(1)?;
            if avail == 0 {
                return Err(ImportErrorKind::Truncated(format!("{n} bytes missing in {what}")));
            }
            let k = (avail as u64).min(n) as usize;
            self.pos += k;
            n -= k as u64;
        }
        Ok(())
    }

    /// The next line without its terminator (`\n` or `\r\n`), or `None` at end
    /// of file. Lines longer than a chunk are read whole.
    pub fn next_line(&mut self) -> Result<Option<&[u8]>, ImportErrorKind> {
        let mut scanned = 0;
        loop {
            let avail = self.fill(scanned + 1)?;
            if avail == 0 {
                return Ok(None);
            }
            let start = self.pos;
            let end = if avail == scanned {
                // End of file without a final newline.
                self.pos = self.len;
                self.len
            } else if let Some(i) = self.buf[start + scanned..start + avail].iter().position(|&b| b == b'\n') {
                self.pos = start + scanned + i + 1;
                self.line += 1;
                start + scanned + i
            } else {
                scanned = avail;
                continue;
            };
            let mut line = &self.buf[start..end];
            if line.last() == Some(&b'\r') {
                line = &line[..line.len() - 1];
            }
            return Ok(Some(line));
        }
    }

    /// Like [`ByteStream::next_line`], with the line's 1-based number.
    pub fn next_numbered_line(&mut self) -> Result<Option<(u64, &[u8])>, ImportErrorKind> {
        let n = self.line;
        Ok(self.next_line()?.map(|l| (n, l)))
    }

    /// Skip whitespace and line ends, so `line()` names the next token's line.
    /// Returns false at end of file.
    pub fn skip_whitespace(&mut self) -> Result<bool, ImportErrorKind> {
        loop {
            if self.fill(1)? == 0 {
                return Ok(false);
            }
            let b = self.buf[self.pos];
            if b == b'\n' {
                self.line += 1;
            } else if !b.is_ascii_whitespace() {
                return Ok(true);
            }
            self.pos += 1;
        }
    }

    /// The next whitespace-separated token, crossing line ends, or `None` at
    /// end of file. Used by formats whose records need not follow line breaks.
    pub fn next_token(&mut self) -> Result<Option<&[u8]>, ImportErrorKind> {
        if !self.skip_whitespace()? {
            return Ok(None);
        }
        let mut scanned = 0;
        loop {
            let avail = self.fill(scanned + 1)?;
            let start = self.pos;
            if avail == scanned {
                self.pos = self.len;
                return Ok(Some(&self.buf[start..self.len]));
            }
            if let Some(i) = self.buf[start + scanned..start + avail].iter().position(|b| b.is_ascii_whitespace()) {
                self.pos = start + scanned + i;
                return Ok(Some(&self.buf[start..self.pos]));
            }
            scanned = avail;
        }
    }
}

/// Parse an ASCII number token.
pub fn parse_f64(tok: &[u8]) -> Option<f64> {
    std::str::from_utf8(tok).ok()?.parse::<f64>().ok()
}

pub fn parse_f32(tok: &[u8]) -> Option<f32> {
    std::str::from_utf8(tok).ok()?.parse::<f32>().ok()
}

pub fn parse_i64(tok: &[u8]) -> Option<i64> {
    std::str::from_utf8(tok).ok()?.parse::<i64>().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_and_tokens_track_position() {
        let data = b"a b\r\nccc\n\n  d".to_vec();
        let mut s = ByteStream::new(&data[..]);
        assert_eq!(s.next_line().unwrap(), Some(&b"a b"[..]));
        assert_eq!(s.line(), 2);
        assert_eq!(s.next_token().unwrap(), Some(&b"ccc"[..]));
        assert_eq!(s.next_token().unwrap(), Some(&b"d"[..]));
        assert_eq!(s.line(), 4);
        assert_eq!(s.next_token().unwrap(), None);
    }

    #[test]
    fn take_reports_truncation() {
        let data = [1u8, 2, 3];
        let mut s = ByteStream::new(&data[..]);
        assert_eq!(s.take(2, "x").unwrap(), &[1, 2]);
        assert_eq!(s.offset(), 2);
        assert!(matches!(s.take(2, "x"), Err(ImportErrorKind::Truncated(_))));
    }

    #[test]
    fn long_lines_cross_chunks() {
        let mut data = vec![b'x'; CHUNK_BYTES + 10];
        data.extend_from_slice(b"\nend");
        let mut s = ByteStream::new(&data[..]);
        assert_eq!(s.next_line().unwrap().unwrap().len(), CHUNK_BYTES + 10);
        assert_eq!(s.next_line().unwrap(), Some(&b"end"[..]));
        assert_eq!(s.next_line().unwrap(), None);
    }
}
