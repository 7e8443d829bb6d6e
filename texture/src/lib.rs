//! jnd-texture: light-field texture packs (thesis ch. 4).
//!
//! A reflectance field of N images (one per light or view direction) is
//! unrolled into a matrix with one column per image ([`field_matrix`]),
//! mapped into log space `ln(δ + m)` ([`transform`]), approximated by a
//! truncated PCA ([`gram_pca`]), quantized to 8 bits per eigenimage channel
//! and per weight ([`quantize`]), compressed to BC1 ([`bc1`]) and its weights
//! resampled onto a cube map by radial basis functions ([`rbf_cube`]), so any
//! direction can be relit ([`relight`]). [`pack`] runs the whole build;
//! [`reflectance_gen`] renders test sets with a known ground truth;
//! [`tonemap`] is the error measure of the thesis (adaptive exposure, gamma 2.2).
//!
//! Formats and files (KTX2, pack.json, images) live in `jnd-storage`;
//! this crate holds the algorithms.

pub mod bc1;
pub mod field_bands;
pub mod field_matrix;
pub mod gram_pca;
pub mod lanczos;
pub mod pack;
pub mod quantize;
pub mod rbf_cube;
pub mod reflectance_gen;
pub mod rms_curve;
pub mod simd_state;
pub mod sketched_pca;
pub mod relight;
pub mod tonemap;
pub mod transform;

pub use transform::Transform;
