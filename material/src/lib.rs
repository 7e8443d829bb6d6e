//! `jnd-material`: the pieces of the g-BRDF (thesis ch. 6; DESIGN §4's
//! bundle) that do not touch files: the d-BRDF model
//! ([`dbrdf`], Ashikhmin 2006 with Schlick's Fresnel), the normal
//! distribution on a parabolic map ([`parabolic_ndf`]), the per-texel
//! alternating least-squares fit of its parameters ([`als_fit`]), the BTF
//! direction sampling ([`directions`]) and the Boykov–Kolmogorov max-flow
//! ([`max_flow`]) that the graph-cut depth reconstruction runs on.
//!
//! Conventions: directions are unit vectors in the local frame of a
//! texel, z along its normal; `k1` points to the light, `k2` to the
//! viewer; radiances are linear, in the units of the input.

pub mod als_fit;
pub mod btf_data;
pub mod ciede2000;
pub mod conjugate_gradients;
pub mod dbrdf;
pub mod decompose;
pub mod depth_graph_cut;
pub mod depth_normal_fusion;
pub mod directions;
pub mod gltf_approximation;
pub mod max_flow;
pub mod meso_structure;
pub mod ndf_clustering;
pub mod parabolic_ndf;
pub mod reciprocity_normals;
pub mod render;
pub mod synthetic;
