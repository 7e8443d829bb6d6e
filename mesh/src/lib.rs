//! jnd-mesh: mesh algorithms.
//!
//! Graph construction ([`graph`]), spectral sequencing ([`spectral`]),
//! Morton order ([`morton`]), applying an order to triangles ([`order`]),
//! stream-layout figures ([`layout`]) and mesh statistics ([`stats`]).
//! Data comes in as slices (usually mapped from a `jnd-storage` store); no
//! file formats, folders or configuration are known here.

pub mod attribute_quadric;
pub mod collapse_windows;
pub mod error_bound;
pub mod generate;
pub mod graph;
pub mod hausdorff;
pub mod layout;
pub mod morton;
pub mod order;
pub mod perceptual;
pub mod progressive;
pub mod quadric;
pub mod simplify;
pub mod spectral;
pub mod stats;
pub mod vec3;
pub mod wedges;

pub use order::{compute_order, order_memory_estimate_bytes, OrderKind, Ordering};
