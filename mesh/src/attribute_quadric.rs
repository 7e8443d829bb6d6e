//! Attribute quadrics per wedge (Hoppe, "New Quadric Metric for Simplifying
//! Meshes with Appearance Attributes", 1999, in the memory-lean form that
//! keeps one gradient per attribute component).
//!
//! On a face, each scaled attribute component `j` is the linear function
//! `s_j(p) = g_j·p + d_j` that interpolates its corners (`g_j` in the face
//! plane). A wedge stores, summed over the faces of its corners with the
//! face area `w` as weight: `W = Σ w`, the quadric `Q = Σ w Σ_j (g_j·p +
//! d_j)²`, and per component `G_j = Σ w g_j`, `D_j = Σ w d_j`. The best value
//! at `p` is `s_j = (G_j·p + D_j) / W` and the error of the merged faces is
//! `E(p) = Q(p) − Σ_j (G_j·p + D_j)² / W`: how far the attributes of the
//! faces deviate from one value at `p`. Merging wedges adds their records.
//!
//! Units: positions in the unit cube (`quadric::Normalizer`), attributes
//! multiplied by a weight per kind (unit-cube lengths per attribute unit),
//! so `E` is a squared length like the geometric quadric error and the two
//! add. Record: `11 + 4 k` f64 for `k` components, in a scratch file.

use jnd_storage::jpm::AttributeLayout;
use jnd_storage::scratch::ScratchVec;
use jnd_storage::StoreError;

use crate::quadric::Quadric;
use crate::vec3::{cross, dot, sub};
use crate::wedges::Wedges;

/// Largest record: 11 + 4 × 9 components.
const MAX_STRIDE: usize = 11 + 4 * 9;

/// Attribute weights, unit-cube lengths per unit of attribute: an error of
/// 1 in a normal component counts like a distance of `normal` (the mesh's
/// largest extent is 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttributeWeights {
    pub normal: f64,
    pub uv: f64,
    pub color: f64,
}

impl Default for AttributeWeights {
    fn default() -> Self {
        AttributeWeights { normal: 0.02, uv: 0.1, color: 0.02 }
    }
}

pub struct AttributeQuadrics {
    layout: AttributeLayout,
    /// Weight of each component.
    scale: Vec<f64>,
    stride: usize,
    data: ScratchVec<f64>,
}

impl AttributeQuadrics {
    /// One record per wedge of `wedges`, over `unit` positions.
    pub fn build(unit: &[[f64; 3]], tris: &[[u32; 3]], wedges: &Wedges, weights: AttributeWeights, scratch: &std::path::Path) -> Result<AttributeQuadrics, StoreError> {
        let layout = wedges.layout;
        let k = layout.components();
        let mut scale = vec![0.0; k];
        for (at, n, w) in [(layout.normal_at(), 3, weights.normal), (layout.uv_at(), 2, weights.uv), (layout.color_at(), 4, weights.color)] {
            if let Some(a) = at {
                scale[a..a + n].iter_mut().for_each(|s| *s = w);
            }
        }
        let stride = 11 + 4 * k;
        let mut data = ScratchVec::filled(scratch, "attribute_quadrics.f64", wedges.count() * stride, 0.0f64)?;
        let mut face = [0.0f64; MAX_STRIDE];
        for (t, tri) in tris.iter().enumerate() {
            let p = tri.map(|v| unit[v as usize]);
            let n = cross(sub(p[1], p[0]), sub(p[2], p[0]));
            let nn = dot(n, n);
            if !(nn > 0.0 && nn.is_finite()) {
                continue;
            }
            let area = nn.sqrt() / 2.0;
            let (e1, e2) = (sub(p[1], p[0]), sub(p[2], p[0]));
            // g·e1 = Δ1, g·e2 = Δ2, g·n = 0.
            let (b1, b2) = (cross(e2, n), cross(n, e1));
            let mut q = Quadric::default();
            face[..stride].fill(0.0);
            for j in 0..k {
                let a = [0, 1, 2].map(|c| wedges.value(wedges.corners[t][c])[j] as f64 * scale[j]);
                let (d1, d2) = (a[1] - a[0], a[2] - a[0]);
                let g = [0, 1, 2].map(|i| (d1 * b1[i] + d2 * b2[i]) / nn);
                let d = a[0] - dot(g, p[0]);
                q.add(&Quadric::plane(g, d, area));
                face[11 + 4 * j..11 + 4 * j + 4].copy_from_slice(&[g[0] * area, g[1] * area, g[2] * area, d * area]);
            }
            q.set_weight(area);
            face[..11].copy_from_slice(bytemuck::cast_slice(std::slice::from_ref(&q)));
            for &w in &wedges.corners[t] {
                let r = &mut data[w as usize * stride..(w as usize + 1) * stride];
                r.iter_mut().zip(&face[..stride]).for_each(|(x, y)| *x += y);
            }
        }
        Ok(AttributeQuadrics { layout, scale, stride, data })
    }

    pub fn layout(&self) -> AttributeLayout {
        self.layout
    }

    fn record(&self, w: u32) -> &[f64] {
        &self.data[w as usize * self.stride..(w as usize + 1) * self.stride]
    }

    /// The records of `ids` summed.
    fn sum(&self, ids: &[u32]) -> [f64; MAX_STRIDE] {
        let mut s = [0.0f64; MAX_STRIDE];
        for &w in ids {
            s.iter_mut().zip(self.record(w)).for_each(|(x, y)| *x += y);
        }
        s
    }

    /// `E(p)` of the wedges `ids` merged (never negative).
    pub fn error(&self, ids: &[u32], p: [f64; 3]) -> f64 {
        let r = self.sum(ids);
        let q: &Quadric = bytemuck::from_bytes(bytemuck::cast_slice(&r[..11]));
        let w = r[10];
        if w <= 0.0 {
            return 0.0;
        }
        let mut e = q.error(p);
        for j in 0..self.scale.len() {
            let o = 11 + 4 * j;
            let s = r[o] * p[0] + r[o + 1] * p[1] + r[o + 2] * p[2] + r[o + 3];
            e -= s * s / w;
        }
        e.max(0.0)
    }

    /// Merge the wedges `ids` into a new record; its id.
    pub fn push_merged(&mut self, ids: &[u32]) -> Result<u32, StoreError> {
        let r = self.sum(ids);
        let id = (self.data.len() / self.stride) as u32;
        self.data.extend_from_slice(&r[..self.stride])?;
        Ok(id)
    }

    /// The attribute values of record `w` at `p`, unscaled: normals unit
    /// length, colours clamped to 0…1. A record without weight keeps
    /// `fallback`.
    pub fn value(&self, w: u32, p: [f64; 3], fallback: &[f32], out: &mut Vec<f32>) {
        let r = self.record(w);
        if r[10] <= 0.0 {
            out.extend_from_slice(fallback);
            return;
        }
        let start = out.len();
        for j in 0..self.scale.len() {
            let o = 11 + 4 * j;
            let s = (r[o] * p[0] + r[o + 1] * p[1] + r[o + 2] * p[2] + r[o + 3]) / r[10];
            out.push((s / self.scale[j]) as f32);
        }
        let v = &mut out[start..];
        if let Some(a) = self.layout.normal_at() {
            let n = &mut v[a..a + 3];
            let len = n.iter().map(|x| x * x).sum::<f32>().sqrt();
            if len > 0.0 && len.is_finite() {
                n.iter_mut().for_each(|x| *x /= len);
            } else {
                n.copy_from_slice(&fallback[a..a + 3]);
            }
        }
        if let Some(a) = self.layout.color_at() {
            v[a..a + 4].iter_mut().for_each(|x| *x = x.clamp(0.0, 1.0));
        }
        for (x, f) in v.iter_mut().zip(fallback) {
            if !x.is_finite() {
                *x = *f;
            }
        }
    }

    pub fn release(&self) {
        self.data.release();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quad_with_uv(uv_of: impl Fn([f64; 3]) -> [f32; 2]) -> (Vec<[f64; 3]>, Vec<[u32; 3]>, Wedges) {
        let unit = vec![[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.0, 0.5, 0.0], [0.5, 0.5, 0.0], [0.25, 0.25, 0.0]];
        let tris = vec![[0, 1, 4], [1, 3, 4], [3, 2, 4], [2, 0, 4]];
        let values: Vec<f32> = tris.iter().flat_map(|t| t.iter().flat_map(|&v| uv_of(unit[v as usize]))).collect();
        let w = Wedges::from_corner_values(5, &tris, AttributeLayout(AttributeLayout::UV), &values);
        (unit, tris, w)
    }

    #[test]
    fn linear_attributes_merge_without_error_and_evaluate_exactly() {
        let (unit, tris, w) = quad_with_uv(|p| [(2.0 * p[0]) as f32, (p[0] + p[1]) as f32]);
        let dir = tempfile::tempdir().unwrap();
        let mut aq = AttributeQuadrics::build(&unit, &tris, &w, AttributeWeights::default(), dir.path()).unwrap();
        let centre = w.corners[0][2];
        let corner = w.corners[0][0];
        // uv is linear over the plane: merging any wedges costs nothing.
        assert!(aq.error(&[centre, corner], [0.1, 0.2, 0.0]) < 1e-15);
        let m = aq.push_merged(&[centre, corner]).unwrap();
        let mut out = Vec::new();
        aq.value(m, [0.1, 0.2, 0.0], &[0.0, 0.0], &mut out);
        assert!((out[0] - 0.2).abs() < 1e-6 && (out[1] - 0.3).abs() < 1e-6, "{out:?}");
    }

    #[test]
    fn a_bump_in_an_attribute_costs_error() {
        let (unit, tris, w) = quad_with_uv(|p| if p[0] == 0.25 { [1.0, 0.0] } else { [0.0, 0.0] });
        let dir = tempfile::tempdir().unwrap();
        let aq = AttributeQuadrics::build(&unit, &tris, &w, AttributeWeights::default(), dir.path()).unwrap();
        let (centre, corner) = (w.corners[0][2], w.corners[0][0]);
        let e = aq.error(&[centre, corner], [0.0, 0.0, 0.0]);
        assert!(e > 1e-4, "{e}");
        // Alone at its own place a wedge has no error.
        assert!(aq.error(&[centre], unit[4]) < 1e-12);
    }
}
