//! `jnd-client`: view-dependent refinement of a progressive mesh (`.jpm`,
//! docs/jpm.md) that reads only what a camera needs (Hoppe 1997; DESIGN §3).
//!
//! [`source`] reads byte ranges from a file or over HTTP (`jnd serve`);
//! [`lod::LodMesh`] opens a `.jpm` with one request for the header, page
//! index and base mesh (two when they exceed the first guess), then for a
//! [`view::Camera`] fetches the pages whose splits the view wants (near
//! enough, in the view cone, not facing away) and the pages those splits
//! need, and applies them — all at once ([`LodMesh::refine`]), a few pages
//! a step, or without waiting while a background thread fetches
//! ([`LodMesh::refine_streaming`]).

mod fetcher;
pub mod lod;
pub mod source;
pub mod view;

pub use lod::{Geomorph, LodMesh, RefineStats};
pub use source::{open_source, Source};
pub use view::{Camera, Region, UniformDistance, View};

#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    #[error("{what}: {msg}")]
    Io { what: String, msg: String },
    #[error("{url}: {msg}")]
    Http { url: String, msg: String },
    // (The cause is in the message, not a `source()`, so a report of the
    // error chain does not say it twice.)
    #[error("{what}: {error}")]
    Jpm { what: String, error: jnd_storage::jpm::JpmError },
}
