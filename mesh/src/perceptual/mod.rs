//! The perception-based collapse test (thesis ch. 10 §2–§3, DESIGN §5):
//! for a candidate collapse, the distance beyond which no observer sees
//! its change, from the material's reflectance spectrum and the local
//! frames and curvatures before and after.
//!
//! One file per step: `color` (sRGB → XYZ → LMS → JND → opponent), `csf`
//! (table 10.1), `masking` (Daly), `sh_transform` (hemisphere SH with the
//! regularized pseudo-inverse), `reflectance` (material spectra),
//! `frame` (normals, curvatures, rotation angles), `visual_distance` (the
//! per-term distance, CPU twin of `shaders/visual_distance.wgsl`),
//! `global_masking` (renders over the sphere) and `geometric_bound` (§1.1). `docs/perceptual.md` lists every formula.
//!
//! [`PerceptualModel`] holds what is precomputed once: the SH
//! pseudo-inverse, the term frequencies, and one spectrum per material
//! class — a store material with a vertex colour quantized to
//! `colour_levels` steps per sRGB-encoded channel — computed the first
//! time a class is met (`(lights + 1)·terms·3` f32 each; 41 KiB at the
//! default sampling). Each collapse is compared twice at its new vertex
//! (thesis §1.1: "the mesh before and after the current simplification
//! operation", against popping, and "the difference to the original model
//! additionally"): against the original surface at the closest point, and
//! against the mesh before the collapse at the closest point; the thesis
//! "checks three vertices" per operation, the third (the removed vertex)
//! being covered here by the star's radius in `f_pos`. The
//! comparisons of a block go to the GPU kernel in one dispatch when a
//! device is open, else to the CPU twin on all cores.

pub mod color;
pub mod csf;
pub mod frame;
pub mod gbrdf;
pub mod geometric_bound;
pub mod global_masking;
pub mod masking;
pub mod reflectance;
pub mod sh_transform;
pub mod texture;
pub mod visual_distance;

use std::sync::{Arc, OnceLock};

use rayon::prelude::*;

use frame::{carry_tangent, reference_tangent, rotation_angles, Look};
use jnd_gpu::visual_distance::{VisualComparison, VisualDistanceKernel, VisualParams, MASK_BANDS};
use jnd_gpu::GpuContext;
use gbrdf::GBrdfMaterials;
use reflectance::{spectrum_of, Material, Sampling, Shading};
use sh_transform::HemisphereTransform;
use visual_distance::VisualDistance;

/// The model's settings (`[perceptual]` in jnd.toml).
#[derive(Debug, Clone, PartialEq)]
pub struct PerceptualSettings {
    pub sampling: Sampling,
    /// Display peak luminance, cd/m².
    pub peak_luminance: f64,
    /// Quantization of vertex colours into material classes, per channel.
    pub colour_levels: usize,
    /// The store's materials (index = the material a vertex takes from its
    /// first triangle); one default when the store has none.
    pub materials: Vec<Material>,
    /// A g-BRDF bundle laid over the mesh: when set, a vertex's material
    /// indexes its basis materials (shaded by the d-BRDF) instead of
    /// `materials`, and its colour is the c_d at its uv (`gbrdf`).
    pub gbrdf: Option<Arc<GBrdfMaterials>>,
}

impl Default for PerceptualSettings {
    fn default() -> Self {
        PerceptualSettings { sampling: Sampling::DEFAULT, peak_luminance: 1000.0, colour_levels: 8, materials: vec![Material::default()], gbrdf: None }
    }
}

/// Comparisons per collapse.
pub const COMPARISONS: usize = 2;

/// One collapse as the test sees it: at the new vertex's place, the look of
/// the original surface and of the mesh before the collapse (each at the
/// closest point, interpolated), and the new vertex's own, with the star's
/// radius (object units). Materials are the target's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CollapseLooks {
    pub source: u32,
    pub target: u32,
    pub original: Look,
    pub previous: Look,
    pub new: Look,
    pub radius: f64,
}

/// A look with its opponent colour (JND units) and class.
struct Lit {
    look: Look,
    opponent: [f64; 3],
    class: u32,
}

/// One material class's spectrum and its ranked terms.
struct Slot {
    data: Vec<f32>,
    rank: Vec<(u32, f32)>,
}

pub struct PerceptualModel {
    pub settings: PerceptualSettings,
    transform: HemisphereTransform,
    omegas: Vec<[f32; 4]>,
    params: VisualParams,
    slots: Vec<OnceLock<Slot>>,
    /// The material of each original vertex (empty: all 0).
    vertex_material: Vec<u32>,
    /// Each original vertex's colour factor, multiplying its vertex colour
    /// in every look the simplifier builds (empty: white).
    vertex_tint: Arc<[[f32; 3]]>,
    /// Global masking per original vertex (empty: none).
    masking: Vec<[f32; MASK_BANDS]>,
    gpu: Option<(GpuContext, VisualDistanceKernel)>,
    /// Collapses and comparisons tested, and the seconds spent (ns).
    tested: std::sync::atomic::AtomicU64,
    compared: std::sync::atomic::AtomicU64,
    nanos: std::sync::atomic::AtomicU64,
}

/// What the model has done so far.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct PerceptualCounts {
    /// Collapses tested (a postponed one is tested again when it returns).
    pub collapses: u64,
    /// Comparisons (vertex tests) evaluated.
    pub comparisons: u64,
    /// Wall seconds inside the test (building comparisons and distances).
    pub seconds: f64,
}

impl std::fmt::Debug for PerceptualModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "PerceptualModel({:?}, {} cd/m², on {})", self.settings.sampling, self.settings.peak_luminance, self.device())
    }
}

/// Materials the classes are made of (at least one).
fn material_count(s: &PerceptualSettings) -> usize {
    s.gbrdf.as_ref().map_or(s.materials.len(), |g| g.basis.len()).max(1)
}

impl PerceptualModel {
    /// Precompute the transform; `vertex_material` may be empty (one
    /// material); `gpu` runs the kernel when given.
    pub fn new(settings: PerceptualSettings, vertex_material: Vec<u32>, gpu: Option<GpuContext>) -> PerceptualModel {
        let s = settings.sampling;
        let transform = HemisphereTransform::new(s.degree, s.tangential);
        let omegas = s.omegas().into_iter().map(|w| [w[0], w[1], w[2], 0.0]).collect();
        let params = visual_distance::params(s.terms(), s.light, [f32::INFINITY; MASK_BANDS]);
        let levels = settings.colour_levels.max(2);
        let classes = material_count(&settings) * levels * levels * levels;
        let gpu = gpu.map(|ctx| {
            let k = VisualDistanceKernel::new(&ctx);
            (ctx, k)
        });
        PerceptualModel { settings, transform, omegas, params, slots: (0..classes).map(|_| OnceLock::new()).collect(), vertex_material, vertex_tint: Arc::new([]), masking: Vec::new(), gpu, tested: Default::default(), compared: Default::default(), nanos: Default::default() }
    }

    /// Tint each original vertex's colour (the g-BRDF's c_d at its uv).
    pub fn set_tint(&mut self, tint: Vec<[f32; 3]>) {
        self.vertex_tint = tint.into();
    }

    /// The colour factor of every original vertex (empty: white).
    pub fn vertex_tint(&self) -> Arc<[[f32; 3]]> {
        self.vertex_tint.clone()
    }

    /// How material `m`'s classes are shaded.
    pub fn shading(&self, m: u32) -> Shading<'_> {
        match self.settings.gbrdf.as_deref().filter(|g| !g.basis.is_empty()) {
            Some(g) => Shading::DBrdf(&g.basis[(m as usize).min(g.basis.len() - 1)]),
            None => Shading::MetallicRoughness(self.settings.materials.get(m as usize).or(self.settings.materials.last()).unwrap_or(&Material::DEFAULT)),
        }
    }

    /// Use a global masking field (one entry per original vertex).
    pub fn set_masking(&mut self, field: global_masking::MaskingField) {
        self.params.band_edges = field.band_edges();
        self.masking = field.amplitude;
    }

    /// The device the kernel runs on, or "CPU".
    pub fn device(&self) -> String {
        self.gpu.as_ref().map_or_else(|| "CPU".to_string(), |(c, _)| c.describe())
    }

    /// The geometric bound's distance per unit of deviation (§1.1).
    pub fn distance_per_deviation(&self) -> f64 {
        geometric_bound::distance_per_deviation(self.settings.peak_luminance)
    }

    fn material_of_vertex(&self, v: u32) -> u32 {
        self.vertex_material.get(v as usize).copied().unwrap_or(0)
    }

    /// The class of a look: its material and its colour quantized in sRGB encoding.
    pub fn class_of(&self, look: &Look) -> u32 {
        let l = self.settings.colour_levels.max(2);
        let q = |c: f32| {
            let enc = if c <= 0.003_130_8 { 12.92 * c } else { 1.055 * c.max(0.0).powf(1.0 / 2.4) - 0.055 };
            ((enc.clamp(0.0, 1.0) * (l - 1) as f32).round() as usize).min(l - 1)
        };
        let m = (look.material as usize).min(material_count(&self.settings) - 1);
        (((m * l + q(look.colour[0])) * l + q(look.colour[1])) * l + q(look.colour[2])) as u32
    }

    /// The spectrum slot of a class, computed on first use.
    pub fn slot(&self, class: u32) -> &[f32] {
        &self.slot_ranked(class).data
    }

    fn slot_ranked(&self, class: u32) -> &Slot {
        self.slots[class as usize].get_or_init(|| {
            let l = self.settings.colour_levels.max(2);
            let c = class as usize;
            let (m, rgb) = (c / (l * l * l), c % (l * l * l));
            let level = |i: usize| color::srgb_to_linear(i as f64 / (l - 1) as f64);
            let colour = [level(rgb / (l * l)), level(rgb / l % l), level(rgb % l)];
            let shading = self.shading(m as u32);
            let s = spectrum_of(&|n, t, l| shading.shade(colour, n, t, l), &self.settings.sampling, &self.transform, self.settings.peak_luminance);
            let mut data = s.per_light;
            data.extend_from_slice(&s.max);
            let rank = VisualDistance::new(self.params, &self.omegas).rank(&data);
            Slot { data, rank }
        })
    }

    /// The comparison of look `a` against look `b` over a star of `radius`.
    pub fn comparison(&self, a: &Look, b: &Look, radius: f64) -> VisualComparison {
        self.compare(&self.lit(a), &self.lit(b), radius)
    }

    /// What a look brings to each comparison it is in: its opponent
    /// colour under its material and its class.
    fn lit(&self, l: &Look) -> Lit {
        let opponent = color::opponent(self.shading(l.material).albedo(l.colour.map(f64::from)), self.settings.peak_luminance);
        Lit { look: *l, opponent, class: self.class_of(l) }
    }

    fn compare(&self, a: &Lit, b: &Lit, radius: f64) -> VisualComparison {
        let (la, lb) = (&a.look, &b.look);
        let ta = reference_tangent(la.normal);
        let tb = carry_tangent(ta, lb.normal);
        let alpha = rotation_angles(la.normal, ta, lb.normal, tb);
        VisualComparison {
            alpha: alpha.map(|x| x as f32),
            f_pos: (1.0 / (2.0 * radius.max(1e-30))) as f32,
            kappa: [la.kappa_lo.min(lb.kappa_lo) as f32, la.kappa_hi.min(lb.kappa_hi) as f32, la.torsion.min(lb.torsion) as f32],
            class_a: a.class,
            dc_diff: [0, 1, 2].map(|k| (a.opponent[k] - b.opponent[k]).abs() as f32),
            class_b: b.class,
            global_mask: [0.0; MASK_BANDS],
        }
    }

    /// The comparisons of a collapse (the target's material throughout);
    /// the new look is lit once, and where the mesh before the collapse is
    /// the original there (the same look) the second is a copy.
    pub fn comparisons_of(&self, c: &CollapseLooks) -> [VisualComparison; COMPARISONS] {
        let mt = self.material_of_vertex(c.target);
        let with = |l: &Look| self.lit(&Look { material: mt, ..*l });
        let new = with(&c.new);
        let first = self.compare(&with(&c.original), &new, c.radius);
        let second = if c.previous == c.original { first } else { self.compare(&with(&c.previous), &new, c.radius) };
        let mut out = [first, second];
        // The masking where both endpoints are masked (the smaller).
        if let (Some(a), Some(b)) = (self.masking.get(c.source as usize), self.masking.get(c.target as usize)) {
            let m: [f32; MASK_BANDS] = std::array::from_fn(|k| a[k].min(b[k]));
            out.iter_mut().for_each(|o| o.global_mask = m);
        }
        out
    }

    /// Distances of comparisons on the CPU twin (all cores), over ranked
    /// terms (the same values as every term, `distance_ranked`).
    pub fn distances_cpu(&self, comparisons: &[VisualComparison]) -> Vec<f32> {
        self.prepare_slots(comparisons);
        let vd = VisualDistance::new(self.params, &self.omegas);
        comparisons
            .par_iter()
            .map(|c| {
                let (a, b) = (self.slot_ranked(c.class_a), self.slot_ranked(c.class_b));
                vd.distance_ranked(c, &a.data, &b.data, &a.rank, &b.rank, 0.0)
            })
            .collect()
    }

    /// Distances of comparisons on the CPU twin, every term (as the kernel).
    pub fn distances_cpu_all_terms(&self, comparisons: &[VisualComparison]) -> Vec<f32> {
        self.prepare_slots(comparisons);
        let vd = VisualDistance::new(self.params, &self.omegas);
        comparisons.par_iter().map(|c| vd.distance(c, self.slot(c.class_a), self.slot(c.class_b))).collect()
    }

    /// Distances of comparisons on the GPU kernel, or `None` without a device.
    pub fn distances_gpu(&self, comparisons: &[VisualComparison]) -> Option<Result<Vec<f32>, jnd_gpu::GpuError>> {
        let (ctx, kernel) = self.gpu.as_ref()?;
        self.prepare_slots(comparisons);
        // Only the slots this batch uses, renumbered.
        let mut used: Vec<u32> = comparisons.iter().flat_map(|c| [c.class_a, c.class_b]).collect();
        used.sort_unstable();
        used.dedup();
        let spectra: Vec<f32> = used.iter().flat_map(|&c| self.slot(c).iter().copied()).collect();
        let local = |c: u32| used.binary_search(&c).unwrap_or(0) as u32;
        let renumbered: Vec<VisualComparison> = comparisons.iter().map(|c| VisualComparison { class_a: local(c.class_a), class_b: local(c.class_b), ..*c }).collect();
        Some(kernel.run(ctx, &self.params, &spectra, &self.omegas, &renumbered))
    }

    fn prepare_slots(&self, comparisons: &[VisualComparison]) {
        let mut classes: Vec<u32> = comparisons.iter().flat_map(|c| [c.class_a, c.class_b]).filter(|&c| self.slots[c as usize].get().is_none()).collect();
        classes.sort_unstable();
        classes.dedup();
        classes.par_iter().for_each(|&c| {
            self.slot(c);
        });
    }

    /// Per collapse, its split distance (object units): the larger of
    /// `floors[i]` (what the geometric bound of its deviation gives) and
    /// its comparisons' distances: the GPU when open (the CPU twin if it
    /// fails), else the CPU, which starts from the floor and so passes
    /// over the terms that cannot reach past it.
    pub fn collapse_distances(&self, collapses: &[CollapseLooks], floors: &[f64]) -> Vec<f64> {
        use std::sync::atomic::Ordering::Relaxed;
        assert_eq!(collapses.len(), floors.len(), "one floor per collapse");
        let t = std::time::Instant::now();
        let d = self.collapse_distances_timed(collapses, floors);
        self.tested.fetch_add(collapses.len() as u64, Relaxed);
        self.compared.fetch_add((COMPARISONS * collapses.len()) as u64, Relaxed);
        self.nanos.fetch_add(t.elapsed().as_nanos() as u64, Relaxed);
        d
    }

    /// Counts since the model was made.
    pub fn counts(&self) -> PerceptualCounts {
        use std::sync::atomic::Ordering::Relaxed;
        PerceptualCounts { collapses: self.tested.load(Relaxed), comparisons: self.compared.load(Relaxed), seconds: self.nanos.load(Relaxed) as f64 * 1e-9 }
    }

    fn collapse_distances_timed(&self, collapses: &[CollapseLooks], floors: &[f64]) -> Vec<f64> {
        if self.gpu.is_none() {
            return self.collapse_distances_cpu(collapses, floors);
        }
        let comparisons: Vec<VisualComparison> = collapses.par_iter().flat_map_iter(|c| self.comparisons_of(c)).collect();
        match self.distances_gpu(&comparisons) {
            Some(Ok(d)) => d.chunks(COMPARISONS).zip(floors).map(|(c, &floor)| (c.iter().copied().fold(0f32, f32::max) as f64).max(floor)).collect(),
            Some(Err(e)) => {
                eprintln!("jnd: perceptual kernel failed ({e}); using the CPU twin");
                self.collapse_distances_cpu(collapses, floors)
            }
            None => self.collapse_distances_cpu(collapses, floors),
        }
    }

    /// The CPU twin per collapse: its comparisons share the best distance
    /// so far, starting from the floor, so the later ones stop early, and
    /// one the same as the one before it (an untouched neighbourhood: the
    /// mesh before the collapse is the original there) is not evaluated
    /// again. Exact: `distance_ranked` gives the larger of its start and
    /// the comparison's distance, and it starts from the largest f32 not
    /// above the floor, so the result is the same as from 0. The
    /// comparisons are made where they are used, and a slot not yet
    /// computed on first use (on one thread: a spectrum uses no rayon,
    /// which inside `get_or_init` could re-enter it).
    fn collapse_distances_cpu(&self, collapses: &[CollapseLooks], floors: &[f64]) -> Vec<f64> {
        let vd = VisualDistance::new(self.params, &self.omegas);
        collapses
            .par_iter()
            .zip(floors)
            .map(|(collapse, &floor)| {
                let these = self.comparisons_of(collapse);
                let mut best = floor as f32;
                if best as f64 > floor {
                    best = best.next_down();
                }
                for (i, c) in these.iter().enumerate() {
                    if i > 0 && these[i - 1] == *c {
                        continue;
                    }
                    let (a, b) = (self.slot_ranked(c.class_a), self.slot_ranked(c.class_b));
                    best = vd.distance_ranked(c, &a.data, &b.data, &a.rank, &b.rank, best);
                }
                (best as f64).max(floor)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn look(normal: [f64; 3], kappa: f64, colour: [f32; 3]) -> Look {
        Look { normal: frame::normalize(normal), kappa_lo: kappa, kappa_hi: kappa, torsion: 0.0, colour, material: 0 }
    }

    fn collapse(model_normal: [f64; 3], new_normal: [f64; 3], colours: [[f32; 3]; 2], radius: f64) -> CollapseLooks {
        let a = look(model_normal, 1.0, colours[0]);
        let b = look(new_normal, 1.0, colours[1]);
        CollapseLooks { source: 0, target: 1, original: a, previous: a, new: b, radius }
    }

    #[test]
    fn a_uniform_diffuse_plane_is_limited_by_geometry_only() {
        let model = PerceptualModel::new(PerceptualSettings { materials: vec![Material { roughness: 1.0, ..Default::default() }], ..Default::default() }, vec![], None);
        // Flat (κ = 0), same colour, no turn: nothing to see.
        let mut c = collapse([0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [[0.4; 3]; 2], 0.01);
        for l in [&mut c.original, &mut c.previous, &mut c.new] {
            l.kappa_lo = 0.0;
            l.kappa_hi = 0.0;
        }
        assert_eq!(model.collapse_distances(&[c], &[0.0]), vec![0.0]);
    }

    #[test]
    fn a_sharp_highlight_resists_more_than_a_diffuse_surface() {
        let diffuse = PerceptualModel::new(PerceptualSettings { materials: vec![Material { roughness: 1.0, metallic: 0.0, ..Default::default() }], ..Default::default() }, vec![], None);
        let glossy = PerceptualModel::new(PerceptualSettings { materials: vec![Material { roughness: 0.15, metallic: 1.0, base_colour: [0.9; 3], anisotropy: 0.0 }], ..Default::default() }, vec![], None);
        // A small turn (0.004 rad): the highlight's difference is the larger.
        let c = collapse([0.0, 0.0, 1.0], [0.004, 0.0, 1.0], [[0.8; 3]; 2], 0.01);
        let (d, g) = (diffuse.collapse_distances(&[c], &[0.0])[0], glossy.collapse_distances(&[c], &[0.0])[0]);
        assert!(g > 1.3 * d && d > 0.0, "glossy {g} diffuse {d}");
    }

    #[test]
    fn a_gbrdf_vertex_is_shaded_by_its_basis_material_and_tinted_by_its_c_d() {
        use jnd_material::synthetic::synthetic_gbrdf;
        let g = gbrdf::GBrdfMaterials::from_bundle(&synthetic_gbrdf(32, 32, 1), 1.0);
        let settings = PerceptualSettings { gbrdf: Some(Arc::new(g.clone())), ..Default::default() };
        // Vertex 0 lacquer, vertex 1 felt; one store material only.
        let model = PerceptualModel::new(settings, vec![0, 1], None);
        let c = collapse([0.0, 0.0, 1.0], [0.05, 0.0, 1.0], [[0.4; 3]; 2], 0.01);
        let (lacquer, felt) = (model.comparisons_of(&CollapseLooks { target: 0, ..c }), model.comparisons_of(&CollapseLooks { target: 1, ..c }));
        assert_ne!(lacquer[0].class_a / 512, felt[0].class_a / 512, "the basis material picks the class");
        match (model.shading(0), model.shading(1)) {
            (Shading::DBrdf(a), Shading::DBrdf(b)) => assert_eq!((a.name.as_str(), b.name.as_str()), ("lacquer", "felt")),
            other => panic!("{other:?}"),
        }
        // The slot is the d-BRDF's spectrum of that material and colour.
        // 0.4 is 0.665 sRGB-encoded: level 5 of 0…7.
        let colour = [color::srgb_to_linear(5.0 / 7.0); 3];
        let want = reflectance::spectrum_of(&|n, t, l| gbrdf::shade(&g.basis[1], colour, n, t, l), &model.settings.sampling, &model.transform, 1000.0);
        assert_eq!(&model.slot(felt[0].class_a)[..want.per_light.len()], &want.per_light[..]);
        // The DC term compares c_d: a change of it is seen.
        let flat = CollapseLooks { target: 1, ..collapse([0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [[0.4; 3]; 2], 0.01) };
        let changed = CollapseLooks { new: Look { colour: [0.2, 0.25, 0.5], ..flat.new }, ..flat };
        let (d, same) = (model.collapse_distances(&[changed], &[0.0])[0], model.collapse_distances(&[flat], &[0.0])[0]);
        assert!(d > same, "{d} vs {same}");
    }

    #[test]
    fn split_distances_grow_with_the_deviation() {
        let model = PerceptualModel::new(PerceptualSettings::default(), vec![], None);
        let mut last = 0.0;
        for i in 0..12 {
            let t = 0.02 * i as f64;
            let d = model.collapse_distances(&[collapse([0.0, 0.0, 1.0], [t.sin(), 0.0, t.cos()], [[0.5; 3]; 2], 0.01)], &[0.0])[0];
            assert!(d >= last, "turn {t}: {d} < {last}");
            last = d;
        }
        assert!(last > 0.0);
        // A colour change is seen from farther than none.
        let same = model.collapse_distances(&[collapse([0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [[0.5; 3], [0.5; 3]], 0.01)], &[0.0])[0];
        let changed = model.collapse_distances(&[collapse([0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [[0.5; 3], [0.3, 0.5, 0.5]], 0.01)], &[0.0])[0];
        assert!(changed > same, "{changed} vs {same}");
    }

    #[test]
    fn ranked_terms_give_the_values_of_every_term() {
        // Turns from 1e-6 rad (where the f32 cosine rounds) to 0.5, two
        // materials, few colour levels (shared and different classes).
        let materials = vec![Material::default(), Material { metallic: 1.0, roughness: 0.2, base_colour: [0.9, 0.7, 0.4], anisotropy: 0.5 }];
        let model = PerceptualModel::new(PerceptualSettings { materials, colour_levels: 3, ..Default::default() }, (0..16).map(|v| v % 2).collect(), None);
        let mut state = 0x1234_5678_9abc_def0u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let random_look = |turn: f64, next: &mut dyn FnMut() -> f64| {
            let k = 10f64.powf(2.0 * next() - 1.0);
            let n = [turn * (next() - 0.5), turn * (next() - 0.5), 1.0];
            Look { kappa_lo: k * next(), torsion: 0.5 * k * next(), ..look(n, k, [next() as f32, next() as f32, next() as f32]) }
        };
        let collapses: Vec<CollapseLooks> = (0..4000u32)
            .map(|i| {
                let turn = 10f64.powf(-6.0 + 5.7 * next());
                let radius = 10f64.powf(-3.0 * next());
                let (original, previous, new) = (random_look(turn, &mut next), random_look(turn, &mut next), random_look(turn, &mut next));
                if i % 4 == 0 {
                    // A flat, unchanged patch: never visible.
                    let flat = Look { kappa_lo: 0.0, kappa_hi: 0.0, torsion: 0.0, ..original };
                    return CollapseLooks { source: i % 16, target: i % 16, original: flat, previous: flat, new: flat, radius };
                }
                CollapseLooks { source: i % 16, target: (i / 16) % 16, original, previous, new, radius }
            })
            .collect();
        let comparisons: Vec<VisualComparison> = collapses.iter().flat_map(|c| model.comparisons_of(c)).collect();
        let every = model.distances_cpu_all_terms(&comparisons);
        assert_eq!(model.distances_cpu(&comparisons), every);
        let per_collapse: Vec<f64> = every.chunks(COMPARISONS).map(|c| c.iter().copied().fold(0f32, f32::max) as f64).collect();
        assert_eq!(model.collapse_distances(&collapses, &vec![0.0; collapses.len()]), per_collapse);
        // Started from a floor, the CPU twin gives the larger of the floor
        // and the distance from 0 (floors around the distances, as f64
        // values between f32 steps).
        let floors: Vec<f64> = per_collapse.iter().enumerate().map(|(i, &d)| if i % 3 == 0 { 0.0 } else { d * (0.5 + next()) + 1e-9 * next() }).collect();
        let from_floors: Vec<f64> = per_collapse.iter().zip(&floors).map(|(&d, &f)| d.max(f)).collect();
        assert_eq!(model.collapse_distances(&collapses, &floors), from_floors);
        let visible = every.iter().filter(|&&d| d > 0.0).count();
        assert!(visible > every.len() / 10 && visible < every.len(), "a mix of visible and invisible: {visible}");
    }
}
