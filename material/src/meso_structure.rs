//! The whole meso-structure step of BTF decomposition (thesis ch. 6
//! §4.1): graph-cut depth over discrete layers, normals from reciprocity
//! at those depths, the two fused (Nehab), and the normals found again at
//! the fused depths. Depths are texel units below the top plane.

use crate::btf_data::BtfData;
use crate::depth_graph_cut::{reconstruct_depth, DepthSettings};
use crate::depth_normal_fusion::fuse;
use crate::reciprocity_normals::{normal_from_gradient, reciprocity_gradients, NormalSettings};
use crate::render::sobel_normals;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MesoSettings {
    pub depth: DepthSettings,
    pub normals: NormalSettings,
    /// Weight of the graph-cut depths against the normals (thesis: 0.2;
    /// here 0.02: the reciprocity normals are the more accurate, see
    /// docs/gbrdf.md).
    pub depth_weight: f64,
    /// Rounds of normals-then-fusion.
    pub rounds: usize,
}

impl Default for MesoSettings {
    fn default() -> Self {
        MesoSettings { depth: DepthSettings::default(), normals: NormalSettings::default(), depth_weight: 0.02, rounds: 2 }
    }
}

#[derive(Debug, Clone)]
pub struct Meso {
    /// Depth below the top plane per texel, ≥ 0 (0 at the 2nd percentile).
    pub depth: Vec<f64>,
    pub normals: Vec<[f64; 3]>,
    /// The graph cut's depths, before fusion.
    pub layered_depth: Vec<f64>,
    pub pairs_used: usize,
}

pub fn meso_structure(btf: &BtfData, s: &MesoSettings) -> Meso {
    let (w, h) = (btf.width, btf.height);
    let layered = reconstruct_depth(btf, &s.depth);
    let mut depth = layered.depth.clone();
    let sobel = |d: &[f64]| -> Vec<[f64; 2]> {
        sobel_normals(w, h, |k| -d[k]).into_iter().map(|n| [-n[0] / n[2], -n[1] / n[2]]).collect()
    };
    let mut gradients = sobel(&depth);
    for _ in 0..s.rounds.max(1) {
        gradients = reciprocity_gradients(btf, &depth, &gradients, &s.normals);
        depth = fuse(&depth, &gradients, w, h, s.depth_weight);
    }
    // The top plane: the 2nd percentile of the depths (robust to the odd
    // texel that fusion pushes above the rest).
    let mut sorted = depth.clone();
    sorted.sort_by(f64::total_cmp);
    let top = sorted[sorted.len() / 50];
    depth.iter_mut().for_each(|d| *d = (*d - top).max(0.0));
    let normals = gradients.iter().map(|&g| normal_from_gradient(g)).collect();
    Meso { depth, normals, layered_depth: layered.depth, pairs_used: layered.pairs_used }
}
