//! Wedges: a vertex's attribute tuple (normal, uv, colour) on one side of
//! its seams (Hoppe 1999). Every triangle corner names one wedge; a vertex
//! whose corners name two or more wedges lies on a seam.
//!
//! Wedges are found by value: two corners of one vertex share a wedge when
//! all their attribute values are bit-identical. Numbering is by vertex,
//! then by first corner in triangle order, so it depends only on the mesh.
//! Values are f32 in the order of `AttributeLayout` (normal xyz, uv,
//! colour RGBA scaled to 0…1). Memory: 12 bytes per triangle for the corner
//! wedges plus the values, in RAM.

use jnd_storage::jpm::AttributeLayout;
use jnd_storage::store::{AttributeKind, MeshStore};

#[derive(Debug, Clone, PartialEq)]
pub struct Wedges {
    pub layout: AttributeLayout,
    /// Per triangle, the wedge of each corner.
    pub corners: Vec<[u32; 3]>,
    /// `layout.components()` values per wedge.
    pub values: Vec<f32>,
}

impl Wedges {
    pub fn count(&self) -> usize {
        self.values.len() / self.layout.components().max(1)
    }

    pub fn value(&self, w: u32) -> &[f32] {
        let k = self.layout.components();
        &self.values[w as usize * k..(w as usize + 1) * k]
    }

    /// Group per-corner values (`layout.components()` per corner, corner
    /// `3 t + k`) into wedges.
    pub fn from_corner_values(n_vertices: usize, tris: &[[u32; 3]], layout: AttributeLayout, corner_values: &[f32]) -> Wedges {
        let k = layout.components();
        assert_eq!(corner_values.len(), 3 * tris.len() * k, "one value tuple per corner");
        // Corners by vertex (CSR, triangle order inside a vertex).
        let mut start = vec![0u32; n_vertices + 1];
        for t in tris {
            for &v in t {
                start[v as usize + 1] += 1;
            }
        }
        for v in 0..n_vertices {
            start[v + 1] += start[v];
        }
        let mut fill = start.clone();
        let mut by_vertex = vec![0u32; 3 * tris.len()];
        for (t, tri) in tris.iter().enumerate() {
            for (j, &v) in tri.iter().enumerate() {
                by_vertex[fill[v as usize] as usize] = (3 * t + j) as u32;
                fill[v as usize] += 1;
            }
        }
        let value = |c: u32| &corner_values[c as usize * k..(c as usize + 1) * k];
        let same = |a: &[f32], b: &[f32]| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
        let mut corners = vec![[0u32; 3]; tris.len()];
        let mut values = Vec::new();
        let mut mine: Vec<u32> = Vec::new();
        for v in 0..n_vertices {
            mine.clear();
            for &c in &by_vertex[start[v] as usize..start[v + 1] as usize] {
                let here = value(c);
                let w = match mine.iter().find(|&&w| same(&values[w as usize * k..(w as usize + 1) * k], here)) {
                    Some(&w) => w,
                    None => {
                        let w = (values.len() / k.max(1)) as u32;
                        values.extend_from_slice(here);
                        mine.push(w);
                        w
                    }
                };
                corners[(c / 3) as usize][(c % 3) as usize] = w;
            }
        }
        Wedges { layout, corners, values }
    }

    /// The wedges of a store's attributes; `None` when it has none.
    pub fn from_store(store: &MeshStore) -> Option<Wedges> {
        let mut layout = AttributeLayout::default();
        for (kind, flag) in [(AttributeKind::Normal, AttributeLayout::NORMAL), (AttributeKind::Uv, AttributeLayout::UV), (AttributeKind::Color, AttributeLayout::COLOR)] {
            if store.attribute(kind).is_some() {
                layout.0 |= flag;
            }
        }
        if layout.is_empty() {
            return None;
        }
        let tris = store.triangles();
        let k = layout.components();
        let mut corner_values = Vec::with_capacity(3 * tris.len() * k);
        for (t, tri) in tris.iter().enumerate() {
            for (j, &v) in tri.iter().enumerate() {
                if let Some(a) = store.attribute(AttributeKind::Normal) {
                    let n = a.normals().expect("normal table")[a.index(t, j, v) as usize];
                    corner_values.extend_from_slice(&n);
                }
                if let Some(a) = store.attribute(AttributeKind::Uv) {
                    corner_values.extend_from_slice(&a.uvs().expect("uv table")[a.index(t, j, v) as usize]);
                }
                if let Some(a) = store.attribute(AttributeKind::Color) {
                    let c = a.colors().expect("colour table")[a.index(t, j, v) as usize];
                    corner_values.extend(c.map(|x| x as f32 / 255.0));
                }
            }
        }
        Some(Wedges::from_corner_values(store.positions().len(), tris, layout, &corner_values))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn corners_with_equal_values_share_a_wedge_and_seams_split() {
        // Two triangles sharing edge 1–2; vertex 2 has a uv seam.
        let tris = [[0, 1, 2], [2, 1, 3]];
        let uv = [0.0, 0.0, 1.0, 0.0, 0.0, 1.0, /* second */ 0.5, 1.0, 1.0, 0.0, 1.0, 1.0];
        let w = Wedges::from_corner_values(4, &tris, AttributeLayout(AttributeLayout::UV), &uv);
        assert_eq!(w.count(), 5);
        assert_eq!(w.corners[0][1], w.corners[1][1], "vertex 1 has one wedge");
        assert_ne!(w.corners[0][2], w.corners[1][0], "vertex 2 has two");
        assert_eq!(w.value(w.corners[1][0]), &[0.5, 1.0]);
    }
}
