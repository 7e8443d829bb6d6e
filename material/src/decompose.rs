//! BTF → g-BRDF (thesis ch. 6 §4): the meso-structure (depth, normals),
//! then per texel the d-BRDF fitted to its visible and lit samples in its
//! local frame, the NDFs clustered into basis materials with an
//! orientation per texel, each material's NDF and c_s from its aligned
//! members, and every texel's c_d and r0 fitted again under its
//! material's lobe; in each of the first rounds, each texel's orientation
//! is searched again under that lobe (`orientation_search`). The error
//! report renders the result for every input pair and compares it in
//! CIEDE2000 (RMS, in JND), on the GPU when one is given.
//!
//! Samples of texel x: in image (k1, k2), the mean of the pixels whose
//! ray along −k2 meets the reconstructed height field inside x
//! (`texel_views`: the renderer's image formation, so no sample blends in
//! a neighbour's normal or colour), kept when x sees k1 over the
//! reconstructed surface, some pixel shows it, and it is not darker than
//! 2 % of the texel's median (a shadow the reconstruction missed).

use std::time::Instant;

use jnd_storage::gbrdf_bundle::GBrdf;
use rayon::prelude::*;

use crate::als_fit::{fit_texel, fit_with_lobe, turned_samples, FitSettings, MaterialLobe, Sample};
use crate::btf_data::BtfData;
use crate::ciede2000::{delta_e00, lab};
use crate::depth_graph_cut::sees;
use crate::meso_structure::{meso_structure, Meso, MesoSettings};
use crate::ndf_clustering::{cluster, ClusterSettings};
use crate::orientation_search::best_orientation;
use crate::parabolic_ndf::ParabolicNdf;
use crate::height_field::HeightField;
use crate::render::tangent_frame;
use crate::texel_views::TexelViews;
use crate::render_gpu::Renderer;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecomposeSettings {
    pub meso: MesoSettings,
    pub fit: FitSettings,
    pub clusters: ClusterSettings,
    /// Rounds of (each material's lobe from its texels, then each texel's
    /// c_d and r0 under it).
    pub material_rounds: usize,
    /// Of those rounds, how many first search each texel's orientation
    /// under its material's lobe (`orientation_search`).
    pub orientation_rounds: usize,
}

impl Default for DecomposeSettings {
    fn default() -> Self {
        DecomposeSettings { meso: MesoSettings::default(), fit: FitSettings::default(), clusters: ClusterSettings::default(), material_rounds: 2, orientation_rounds: 2 }
    }
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct DecomposeReport {
    pub seconds: Vec<(String, f64)>,
    pub reciprocal_pairs: usize,
    pub materials: usize,
    pub separation_index: Vec<(usize, f64)>,
    /// RMS ΔE00 of the rendered bundle against the input, over all
    /// samples of all images (white: a white diffuse texel lit head-on).
    pub rms_jnd: f64,
    /// Median over texels of the first fit's log-radiance RMS.
    pub median_fit_log_rms: f64,
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Texel `k`'s samples in its local frame (tangent turned by `psi`).
fn samples_of(btf: &BtfData, meso: &Meso, views: &TexelViews, k: usize, psi: f64) -> Vec<Sample> {
    let (w, h) = (btf.width, btf.height);
    let (x, y) = ((k % w) as f64 + 0.5, (k / w) as f64 + 0.5);
    let d = meso.depth[k];
    let f = tangent_frame(meso.normals[k], psi);
    let local = |v: [f64; 3]| [dot(v, f[0]), dot(v, f[1]), dot(v, f[2])];
    // Per distinct direction (81 for the Bonn sampling), not per image:
    // whether the point sees it and the direction in the local frame.
    let per_direction: Vec<(bool, [f64; 3])> = btf.directions.iter().map(|&v| (sees(&meso.depth, w, h, x, y, d, v), local(v))).collect();
    let mut out = Vec::with_capacity(btf.dirs.len());
    for i in 0..btf.images() {
        let [a, b] = btf.direction_index[i];
        let ((lit, l1), (_, l2)) = (&per_direction[a as usize], &per_direction[b as usize]);
        let pixels = views.pixels(b as usize, k);
        if *lit && !pixels.is_empty() && l1[2] > 0.0 && l2[2] > 0.0 {
            let mut sum = [0.0; 3];
            for &p in pixels {
                let v = btf.at(i, p as usize);
                for c in 0..3 {
                    sum[c] += v[c] as f64;
                }
            }
            out.push(Sample { k1: *l1, k2: *l2, radiance: sum.map(|v| v / pixels.len() as f64) });
        }
    }
    // Samples far darker than the texel's median are shadows or occlusions
    // the reconstructed surface missed; under log-error weights (1/L²) a
    // few of them would outweigh everything else.
    let lum = |s: &Sample| (s.radiance[0] + s.radiance[1] + s.radiance[2]) / 3.0;
    btf.trim();
    let mut l: Vec<f64> = out.iter().map(lum).collect();
    l.sort_by(f64::total_cmp);
    let median = l.get(l.len() / 2).copied().unwrap_or(0.0);
    out.retain(|s| lum(s) >= DARK * median);
    out
}

/// Texels per chunk of the material-lobe pass (a fixed order of sums).
const LOBE_CHUNK: usize = 256;

/// A sample below this fraction of its texel's median luminance is left out
/// as an unmodelled shadow.
pub const DARK: f64 = 0.02;

/// `n` turned by `psi` about the normal: out(h) = n(R(−ψ)·h).
fn turned(n: &ParabolicNdf, psi: f64) -> ParabolicNdf {
    let (s, c) = psi.sin_cos();
    ParabolicNdf::from_fn(n.size, |h| n.lookup([c * h[0] + s * h[1], -s * h[0] + c * h[1], h[2]]))
}

/// A material's lobe q = c_s·p split into (p, c_s) under the energy
/// constraints: c_s the largest channel's ∫q dω, at most 1 − the median
/// largest c_d of its texels (`cds`).
fn split_lobe(mut q: ParabolicNdf, cds: impl Iterator<Item = [f64; 3]>) -> (ParabolicNdf, f64) {
    let mut cds: Vec<f64> = cds.map(|c| c.into_iter().fold(0.0, f64::max)).collect();
    cds.sort_by(f64::total_cmp);
    let cd = cds.get(cds.len() * 99 / 100).copied().unwrap_or(0.0);
    let total = q.integral().into_iter().fold(0.0, f64::max);
    let cs = total.min(1.0 - cd).max(0.0);
    if total > 0.0 {
        for v in q.values.iter_mut() {
            *v = v.map(|x| x / total);
        }
    }
    q.conserve_energy();
    (q, cs)
}

/// Decompose `btf`, lit with irradiance L_i = `irradiance`; the error
/// report renders on `gpu` when given, else on the CPU.
pub fn decompose(btf: &BtfData, s: &DecomposeSettings, irradiance: f64, gpu: Option<&jnd_gpu::GpuContext>, progress: &(dyn Fn(&str) + Sync)) -> Result<(GBrdf, DecomposeReport), jnd_gpu::GpuError> {
    let t = Instant::now();
    progress("meso-structure: depth layers, graph cut, reciprocity normals");
    let meso = meso_structure(btf, &s.meso);
    let meso_seconds = t.elapsed().as_secs_f64();
    let (g, mut report) = decompose_over(btf, &meso, s, irradiance, gpu, progress)?;
    report.seconds.insert(0, ("meso-structure".to_string(), meso_seconds));
    Ok((g, report))
}

/// The micro-structure of `btf` over a given meso-structure: `decompose`
/// after its first step. Given a known meso-structure it measures the rest
/// alone (docs/gbrdf.md's error attribution).
pub fn decompose_over(btf: &BtfData, meso: &Meso, s: &DecomposeSettings, irradiance: f64, gpu: Option<&jnd_gpu::GpuContext>, progress: &(dyn Fn(&str) + Sync)) -> Result<(GBrdf, DecomposeReport), jnd_gpu::GpuError> {
    let (w, h) = (btf.width, btf.height);
    let n = w * h;
    let mut seconds = Vec::new();

    let t = Instant::now();
    progress("per-texel d-BRDF fit");
    let max_depth = meso.depth.iter().copied().fold(0.0, f64::max).max(1e-6);
    let field = HeightField::new(w, h, meso.depth.iter().map(|d| max_depth - d).collect(), 0.0);
    let mut used = vec![false; btf.directions.len()];
    btf.direction_index.iter().for_each(|&[_, b]| used[b as usize] = true);
    let views = TexelViews::new(&field, &btf.directions, &used);
    let fit = FitSettings { irradiance, ..s.fit };
    let first = FitSettings { enforce_energy: false, rounds: fit.rounds.min(12), ..fit };
    let fits: Vec<_> = (0..n).into_par_iter().map(|k| fit_texel(&samples_of(btf, meso, &views, k, 0.0), &first)).collect();
    seconds.push(("texel fit".to_string(), t.elapsed().as_secs_f64()));

    let t = Instant::now();
    progress("clustering NDFs into materials");
    let ndfs: Vec<ParabolicNdf> = fits.iter().map(|f| f.ndf.clone()).collect();
    let fit_error: Vec<f64> = fits.iter().map(|f| f.rms_log).collect();
    let cl = cluster(&ndfs, &fit_error, w, h, &ClusterSettings { max_theta_deg: s.clusters.max_theta_deg.min(btf.half_vector_extent_deg()), ..s.clusters });
    let m = cl.centers.len();
    // Each material: its members' lobes q = c_s·p turned back into its
    // frame and averaged, then split into c_s and p under the energy
    // constraints (c_s at most 1 − the members' median largest c_d).
    let size = fit.ndf_size;
    let mut materials = Vec::new();
    for j in 0..m {
        let members: Vec<usize> = (0..n).filter(|&k| cl.labels[k] == j).collect();
        let mut acc = ParabolicNdf::zeros(size);
        for &k in &members {
            let back = turned(&fits[k].ndf, -cl.orientation[k]);
            let cs = fits[k].brdf.c_s;
            for (a, v) in acc.values.iter_mut().zip(&back.values) {
                for c in 0..3 {
                    a[c] += cs * v[c] / members.len().max(1) as f64;
                }
            }
        }
        materials.push(split_lobe(acc, members.iter().map(|&k| fits[k].brdf.c_d)));
    }
    let mut materials = materials;
    seconds.push(("clustering".to_string(), t.elapsed().as_secs_f64()));

    let t = Instant::now();
    progress("per-texel c_d and r0 under the materials, and each material's lobe from all its texels");
    let mut orientation = cl.orientation.clone();
    for round in 0..s.material_rounds {
        // One pass over each texel's samples: its c_d and r0 under its
        // material's lobe, its orientation searched under that lobe in the
        // first rounds, then its samples in that frame added to its
        // material's next lobe. Texels go in fixed chunks whose sums are
        // added in chunk order, so the lobes do not depend on how the
        // threads split the work.
        let search = round < s.orientation_rounds;
        let parts: Vec<(Vec<(f64, ([f64; 3], f64))>, Vec<MaterialLobe>)> = (0..n.div_ceil(LOBE_CHUNK))
            .into_par_iter()
            .map(|chunk| {
                let mut lobes: Vec<MaterialLobe> = (0..m).map(|_| MaterialLobe::new(&fit)).collect();
                let mut texels = Vec::new();
                for k in chunk * LOBE_CHUNK..((chunk + 1) * LOBE_CHUNK).min(n) {
                    let j = cl.labels[k];
                    let (p, cs) = &materials[j];
                    let lobe = |hv: [f64; 3]| p.lookup(hv).map(|v| v * cs);
                    let unturned = samples_of(btf, meso, &views, k, 0.0);
                    let (cd, r0) = fit_with_lobe(&turned_samples(&unturned, orientation[k]), &fit, &lobe);
                    let psi = if search { best_orientation(&unturned, &fit, p, *cs, r0, orientation[k]) } else { orientation[k] };
                    lobes[j].add(&turned_samples(&unturned, psi), cd, r0);
                    texels.push((psi, (cd, r0)));
                }
                (texels, lobes)
            })
            .collect();
        orientation = parts.iter().flat_map(|p| p.0.iter().map(|t| t.0)).collect();
        let refits: Vec<([f64; 3], f64)> = parts.iter().flat_map(|p| p.0.iter().map(|t| t.1)).collect();
        let mut lobes: Vec<MaterialLobe> = (0..m).map(|_| MaterialLobe::new(&fit)).collect();
        for (_, part) in &parts {
            for (all, some) in lobes.iter_mut().zip(part) {
                all.merge(some);
            }
        }
        materials = lobes.iter().enumerate().map(|(j, l)| split_lobe(l.solve(), (0..n).filter(|&k| cl.labels[k] == j).map(|k| refits[k].0))).collect();
    }
    // c_d and r0 under the final lobes and orientations.
    let refits: Vec<([f64; 3], f64)> = (0..n)
        .into_par_iter()
        .map(|k| {
            let (p, cs) = &materials[cl.labels[k]];
            fit_with_lobe(&samples_of(btf, meso, &views, k, orientation[k]), &fit, &|hv| p.lookup(hv).map(|v| v * cs))
        })
        .collect();
    seconds.push(("material fit".to_string(), t.elapsed().as_secs_f64()));

    let mut g = GBrdf {
        width: w as u32,
        height: h as u32,
        depth: meso.depth.iter().map(|&d| (1.0 - d / max_depth) as f32).collect(),
        depth_range: [0.0, max_depth as f32],
        orientation: orientation.iter().map(|&a| a as f32).collect(),
        diffuse: vec![[0.0; 3]; n],
        fresnel: refits.iter().map(|r| r.1 as f32).collect(),
        weights: cl.labels.iter().flat_map(|&l| (0..m).map(move |j| if l == j { 1.0 } else { 0.0 })).collect(),
        specular: materials.iter().map(|(_, cs)| *cs as f32).collect(),
        names: (0..m).map(|j| format!("material_{j}")).collect(),
        ndf_size: size as u32,
        ndfs: materials.iter().map(|(p, _)| p.values.iter().map(|v| v.map(|x| x as f32)).collect()).collect(),
        ndf_measured_deg: btf.half_vector_extent_deg() as f32,
        irradiance: irradiance as f32,
        report: serde_json::Value::Null,
    };
    // Energy: c_d no larger than 1 − c_s of the texel's material.
    for k in 0..n {
        let cap = (1.0 - g.specular[cl.labels[k]]).max(0.0);
        g.diffuse[k] = refits[k].0.map(|v| (v as f32).min(cap));
    }

    let t = Instant::now();
    progress("error report: rendering every input pair");
    let (renderer, refused) = Renderer::new_or_cpu(&g, gpu);
    if let Some(e) = refused {
        progress(&format!("error report on the CPU: {e}"));
    }
    let rms_jnd = rms_delta_e(&renderer, btf)?;
    seconds.push(("error report".to_string(), t.elapsed().as_secs_f64()));
    let mut logs: Vec<f64> = fits.iter().map(|f| f.rms_log).collect();
    logs.sort_by(f64::total_cmp);
    let report = DecomposeReport {
        seconds,
        reciprocal_pairs: meso.pairs_used,
        materials: m,
        separation_index: cl.separation.clone(),
        rms_jnd,
        median_fit_log_rms: logs[logs.len() / 2],
    };
    g.report = serde_json::to_value(&report).unwrap_or(serde_json::Value::Null);
    Ok((g, report))
}

/// RMS ΔE00 of the bundle `r` renders, for every image of `btf`, against it.
/// Images are rendered in batches and compared texel by texel (each
/// texel's values for a batch lie together in the BTF); the sums go in
/// fixed chunks of texels, added in order.
pub fn rms_delta_e(r: &Renderer, btf: &BtfData) -> Result<f64, jnd_gpu::GpuError> {
    const BATCH: usize = 32;
    const CHUNK: usize = 256;
    let g = r.bundle();
    // White: a white diffuse surface lit along its normal reflects L_i/π.
    let white = g.irradiance as f64 / std::f64::consts::PI;
    let texels = btf.width * btf.height;
    let mut sum = 0.0;
    for first in (0..btf.images()).step_by(BATCH) {
        let batch = first..(first + BATCH).min(btf.images());
        let renders: Vec<Vec<f32>> = batch.clone().into_par_iter().map(|i| r.render(btf.dirs[i].0, btf.dirs[i].1)).collect::<Result<_, _>>()?;
        let parts: Vec<f64> = (0..texels.div_ceil(CHUNK))
            .into_par_iter()
            .map(|chunk| {
                let mut s = 0.0;
                for p in chunk * CHUNK..((chunk + 1) * CHUNK).min(texels) {
                    for (img, i) in renders.iter().zip(batch.clone()) {
                        let (a, b) = (&img[3 * p..3 * p + 3], btf.at(i, p));
                        let la = lab([a[0] as f64 / white, a[1] as f64 / white, a[2] as f64 / white]);
                        let lb = lab([b[0] as f64 / white, b[1] as f64 / white, b[2] as f64 / white]);
                        s += delta_e00(la, lb).powi(2);
                    }
                }
                // Out of core, each chunk's pages go (a page fault maps
                // its neighbours too: up to 64 kB per texel touched).
                btf.trim();
                s
            })
            .collect();
        sum += parts.iter().sum::<f64>();
        btf.trim();
    }
    Ok((sum / (texels * btf.images()).max(1) as f64).sqrt())
}
