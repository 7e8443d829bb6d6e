//! `jnd-material`: the g-BRDF (thesis ch. 6; DESIGN §4's bundle) — the
//! d-BRDF model ([`dbrdf`], Ashikhmin 2006 with Schlick's Fresnel), NDFs on
//! a parabolic map ([`parabolic_ndf`]), per-texel and per-material
//! least-squares fits ([`als_fit`]), BTF decomposition ([`decompose`]:
//! meso-structure by [`depth_graph_cut`] on the [`max_flow`],
//! [`reciprocity_normals`] and [`depth_normal_fusion`]; materials by
//! [`ndf_clustering`]), rendering ([`render`] on the CPU, [`render_gpu`] on the device or
//! the CPU), the error in JND
//! ([`ciede2000`]), the glTF approximation ([`gltf_approximation`]) and
//! generated bundles for tests ([`synthetic`]).
//!
//! Conventions: directions are unit vectors in the local frame of a
//! texel, z along its normal; `k1` points to the light, `k2` to the
//! viewer; radiances are linear, in the units of the input.

pub mod als_fit;
pub mod banded_cholesky;
pub mod btf_data;
pub mod ciede2000;
pub mod conjugate_gradients;
pub mod dbrdf;
pub mod decompose;
pub mod depth_graph_cut;
pub mod depth_normal_fusion;
pub mod directions;
pub mod gltf_approximation;
pub mod height_field;
pub mod max_flow;
pub mod meso_structure;
pub mod ndf_clustering;
pub mod orientation_search;
pub mod parabolic_ndf;
pub mod reciprocity_normals;
pub mod render;
pub mod render_gpu;
pub mod synthetic;
pub mod texel_views;
pub mod wrap_bilinear;
