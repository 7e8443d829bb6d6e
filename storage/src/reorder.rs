//! Rewrite a store in a new vertex and triangle order.
//!
//! `vertex_order[new] = old` and `triangle_order[new] = old` are permutations
//! (checked). Positions and per-vertex tables follow the vertex order;
//! triangles, their corner files and materials follow the triangle order, and
//! triangle indices are renamed. Attribute tables of per-corner attributes
//! are copied unchanged. The result replaces `dest` atomically.

use std::path::Path;

use crate::error::StoreError;
use crate::store::{write_meta, ArrayWriter, MeshStore, StagedDir};

fn check_permutation(p: &[u32], n: usize, what: &str, dir: &Path) -> Result<Vec<u32>, StoreError> {
    if p.len() != n {
        return Err(StoreError::invalid(dir, format!("{what} order has {} entries for {n} items", p.len())));
    }
    let mut inverse = vec![u32::MAX; n];
    for (new, &old) in p.iter().enumerate() {
        let slot = inverse.get_mut(old as usize).ok_or_else(|| StoreError::invalid(dir, format!("{what} order names {old}, out of range")))?;
        if *slot != u32::MAX {
            return Err(StoreError::invalid(dir, format!("{what} order names {old} twice")));
        }
        *slot = new as u32;
    }
    Ok(inverse)
}

pub fn write_reordered(
    store: &MeshStore,
    vertex_order: &[u32],
    triangle_order: &[u32],
    order_name: &str,
    dest: &Path,
) -> Result<(), StoreError> {
    let pos = store.positions();
    let tris = store.triangles();
    let rank = check_permutation(vertex_order, pos.len(), "vertex", &store.dir)?;
    check_permutation(triangle_order, tris.len(), "triangle", &store.dir)?;
    let staged = StagedDir::new(dest)?;
    let mut w = ArrayWriter::<[f32; 3]>::create(staged.path("positions.f32"))?;
    for &old in vertex_order {
        w.push(&pos[old as usize])?;
    }
    w.finish()?;
    let mut w = ArrayWriter::<[u32; 3]>::create(staged.path("triangles.u32"))?;
    for &t in triangle_order {
        let tri = tris[t as usize];
        w.push(&tri.map(|v| rank[v as usize]))?;
    }
    w.finish()?;
    if let Some(m) = store.triangle_materials() {
        let mut w = ArrayWriter::<u32>::create(staged.path("materials.u32"))?;
        for &t in triangle_order {
            w.push(&m[t as usize])?;
        }
        w.finish()?;
    }
    for a in store.attributes() {
        let kind = a.meta.kind;
        let bytes = a.table_bytes();
        let eb = kind.element_bytes();
        let mut w = ArrayWriter::<u8>::create(staged.path(kind.file_name()))?;
        match a.corners() {
            Some(c) => {
                w.extend(bytes)?;
                let mut cw = ArrayWriter::<[u32; 3]>::create(staged.path(kind.corners_file_name()))?;
                for &t in triangle_order {
                    cw.push(&c[t as usize])?;
                }
                cw.finish()?;
            }
            None => {
                for &old in vertex_order {
                    let o = old as usize * eb;
                    w.extend(&bytes[o..o + eb])?;
                }
            }
        }
        w.finish()?;
    }
    let mut meta = store.meta.clone();
    meta.order = order_name.to_string();
    write_meta(&staged.tmp, &meta)?;
    staged.commit()?;
    Ok(())
}
