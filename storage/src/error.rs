//! Typed errors of the storage layer.
//!
//! Every importer error names the file and the place in it (a 1-based line for
//! text formats, a byte offset for binary ones) and says what was wrong, so an
//! operator can open the file at that spot. Nothing here panics on bad input.

use std::fmt;
use std::path::PathBuf;

/// Where in an input file something went wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Location {
    /// 1-based line number of a text file.
    Line(u64),
    /// Byte offset from the start of the file.
    Byte(u64),
    /// The whole file (e.g. it is empty or unreadable).
    File,
    /// A pixel of an image, 0-based column and row from the top left.
    Pixel { x: u32, y: u32 },
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::Line(l) => write!(f, "line {l}"),
            Location::Byte(b) => write!(f, "byte {b}"),
            Location::File => write!(f, "file"),
            Location::Pixel { x, y } => write!(f, "pixel ({x}, {y})"),
        }
    }
}

/// What was wrong with an input file.
#[derive(Debug, Clone, PartialEq)]
pub enum ImportErrorKind {
    /// The file ended before the data its header or structure promised.
    Truncated(String),
    /// A header claims more data than the file can hold.
    CountExceedsFile { what: String, claimed: u64, file_bytes: u64 },
    /// A face refers to a vertex that does not exist.
    IndexOutOfRange { index: i64, vertices: u64 },
    /// A coordinate is NaN or infinite.
    NonFinite { vertex: u64 },
    /// A normal or texture coordinate is NaN or infinite.
    NonFiniteAttribute { attribute: &'static str },
    /// An image sample is NaN or infinite.
    NonFinitePixel { channel: &'static str },
    /// The text is not valid UTF-8 where text was expected.
    NotUtf8,
    /// A malformed token, keyword or header line.
    Syntax(String),
    /// A feature of the format that jnd does not read.
    Unsupported(String),
    /// The mesh has no triangles left after import.
    Empty,
    /// Import would need more memory than the configured budget.
    MemoryBudget { needed_bytes: u64, budget_bytes: u64 },
    /// The extension and the content match no importer.
    UnknownFormat,
    /// An operating-system error while reading or writing.
    Io(String),
}

impl fmt::Display for ImportErrorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use ImportErrorKind::*;
        match self {
            Truncated(what) => write!(f, "file ends early: {what}"),
            CountExceedsFile { what, claimed, file_bytes } => write!(
                f,
                "header claims {claimed} {what}, more than a {file_bytes}-byte file can hold"
            ),
            IndexOutOfRange { index, vertices } => {
                write!(f, "vertex index {index} out of range (mesh has {vertices} vertices)")
            }
            NonFinite { vertex } => write!(f, "vertex {vertex} has a NaN or infinite coordinate"),
            NonFiniteAttribute { attribute } => write!(f, "a {attribute} has a NaN or infinite component"),
            NonFinitePixel { channel } => write!(f, "the {channel} sample is NaN or infinite"),
            NotUtf8 => write!(f, "text is not valid UTF-8"),
            Syntax(msg) => write!(f, "{msg}"),
            Unsupported(msg) => write!(f, "unsupported: {msg}"),
            Empty => write!(f, "the mesh has no triangles"),
            MemoryBudget { needed_bytes, budget_bytes } => write!(
                f,
                "import needs about {} MiB but the memory budget is {} MiB; raise --memory-budget",
                needed_bytes >> 20,
                budget_bytes >> 20
            ),
            UnknownFormat => write!(f, "unknown mesh format (expected .ply, .obj, .off, .gltf or .glb)"),
            Io(msg) => write!(f, "{msg}"),
        }
    }
}

/// An import failure: which file, where in it, and what.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportError {
    pub path: PathBuf,
    pub location: Location,
    pub kind: ImportErrorKind,
}

impl ImportError {
    pub fn new(path: impl Into<PathBuf>, location: Location, kind: ImportErrorKind) -> Self {
        ImportError { path: path.into(), location, kind }
    }
}

impl fmt::Display for ImportError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.location {
            Location::File => write!(f, "{}: {}", self.path.display(), self.kind),
            loc => write!(f, "{}: {}: {}", self.path.display(), loc, self.kind),
        }
    }
}

impl std::error::Error for ImportError {}

/// A failure reading or writing a mesh store or an exported file.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The I/O error is in the message, not a source: printed with its
    /// chain, it would repeat.
    #[error("{path}: {error}")]
    Io { path: PathBuf, error: std::io::Error },
    #[error("{path}: invalid store: {msg}")]
    Invalid { path: PathBuf, msg: String },
}

impl StoreError {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        StoreError::Io { path: path.into(), error: source }
    }
    pub fn invalid(path: impl Into<PathBuf>, msg: impl Into<String>) -> Self {
        StoreError::Invalid { path: path.into(), msg: msg.into() }
    }
}
