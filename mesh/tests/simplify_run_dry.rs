//! A simplification run dry (no target) leaves no interior edge whose
//! collapse would pass the validity check with the survivor left in
//! place: where an edge's optimal place flips or slivers a triangle, the
//! loop falls back to that place (`simplify::Mesh::placed_elsewhere`).
//! The final mesh is rebuilt here from the collapse log, and the check
//! is this file's own, with margins over the loop's bounds.

use jnd_mesh::generate::{noisy_scan, GeneratedMesh};
use jnd_mesh::simplify::{simplify, SimplifyOptions, MAX_NORMAL_TURN_COS, MIN_QUALITY};
use jnd_mesh::vec3::{cross, dot, sub};

mod common;
use common::shared_scan;

/// Interior edges of the run-dry mesh whose collapse, the higher index
/// into the lower at the lower's place, clearly passes the check; and the
/// triangles left.
fn valid_collapses_left(m: &GeneratedMesh) -> (Vec<(u32, u32)>, usize) {
    let dir = tempfile::tempdir().unwrap();
    let bbox = jnd_storage::store::bbox_of(m.positions.iter().copied());
    let r = simplify(&m.positions, &m.triangles, bbox, &SimplifyOptions { target_triangles: 0, ..Default::default() }, None, dir.path()).unwrap();
    // Replay the log: each vertex's triangles, the source's handed to the target.
    let mut pos: Vec<[f64; 3]> = m.positions.iter().map(|p| p.map(f64::from)).collect();
    let mut tris: Vec<Option<[u32; 3]>> = m.triangles.iter().copied().map(Some).collect();
    let mut around: Vec<Vec<u32>> = vec![Vec::new(); pos.len()];
    for (f, t) in m.triangles.iter().enumerate() {
        for &v in t {
            around[v as usize].push(f as u32);
        }
    }
    for c in r.collapses.iter() {
        pos[c.target as usize] = c.target_to.map(f64::from);
        for &f in c.removed() {
            tris[f as usize] = None;
        }
        for f in std::mem::take(&mut around[c.source as usize]) {
            if let Some(t) = tris[f as usize].as_mut() {
                t.iter_mut().filter(|v| **v == c.source).for_each(|v| *v = c.target);
                around[c.target as usize].push(f);
            }
        }
        around[c.target as usize].retain(|&f| tris[f as usize].is_some());
        around[c.target as usize].sort_unstable();
        around[c.target as usize].dedup();
    }
    let live = tris.iter().flatten().count();
    assert_eq!(live, r.remaining_triangles);
    let star = |v: u32| around[v as usize].iter().filter_map(|&f| tris[f as usize]);
    let ring = |v: u32| {
        let mut r: Vec<u32> = star(v).flatten().filter(|&u| u != v).collect();
        r.sort_unstable();
        r.dedup();
        r
    };
    let edge_tris = |a: u32, b: u32| star(a).filter(|t| t.contains(&b)).count();
    let boundary = |v: u32| ring(v).into_iter().any(|u| edge_tris(v, u) == 1);
    let clearly_valid = |s: u32, t: u32| {
        if boundary(s) || boundary(t) || edge_tris(s, t) != 2 {
            return false;
        }
        let (ns, nt) = (ring(s), ring(t));
        // Link condition, and more than a tetrahedron's worth left.
        if ns.iter().filter(|u| nt.contains(u)).count() != 2 || ns.len() <= 3 || nt.len() <= 3 {
            return false;
        }
        star(s).chain(star(t)).filter(|tri| !(tri.contains(&s) && tri.contains(&t))).all(|tri| {
            let before = tri.map(|u| pos[u as usize]);
            let after = tri.map(|u| if u == s { pos[t as usize] } else { pos[u as usize] });
            let n0 = cross(sub(before[1], before[0]), sub(before[2], before[0]));
            let n1 = cross(sub(after[1], after[0]), sub(after[2], after[0]));
            let (l0, l1) = (dot(n0, n0).sqrt(), dot(n1, n1).sqrt());
            let lengths: f64 = (0..3).map(|k| { let e = sub(after[(k + 1) % 3], after[k]); dot(e, e) }).sum();
            let quality = 2.0 * 3f64.sqrt() * l1 / lengths;
            l1 > 1e-9 * l0 && dot(n0, n1) > (MAX_NORMAL_TURN_COS + 0.05) * l0 * l1 && quality > 1.5 * MIN_QUALITY
        })
    };
    let mut edges: Vec<(u32, u32)> = tris.iter().flatten().flat_map(|t| [0, 1, 2].map(|k| (t[k].max(t[(k + 1) % 3]), t[k].min(t[(k + 1) % 3])))).collect();
    edges.sort_unstable();
    edges.dedup();
    (edges.into_iter().filter(|&(s, t)| clearly_valid(s, t)).collect(), live)
}

#[test]
fn a_run_dry_leaves_no_collapse_that_keeps_its_survivor_in_place() {
    let mut cases = vec![("noisy-scan".to_string(), noisy_scan(5_120))];
    for name in ["two-cylinder-engine.glb", "fandisk.off", "chinese-dragon-10kv.off"] {
        if let Some(m) = shared_scan(name) {
            cases.push((name.into(), m));
        }
    }
    for (name, m) in &cases {
        let (left, live) = valid_collapses_left(m);
        eprintln!("{name}: {live} of {} triangles left, {} valid collapses among them", m.triangles.len(), left.len());
        assert!(left.is_empty(), "{name}: {:?}", &left[..left.len().min(8)]);
    }
}
