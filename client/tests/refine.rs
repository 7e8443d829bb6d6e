//! View-dependent refinement from a local file: what is fetched for far and
//! close views, that the mesh stays valid through any sequence of views,
//! and that a corrupt page is an error that leaves the mesh alone.

use jnd_client::{Camera, LodMesh};
use jnd_mesh::generate::noisy_scan;
use jnd_mesh::stats::triangle_shapes;
use jnd_mesh::simplify::{simplify, SimplifyOptions};

fn write_jpm(triangles: usize, page_bytes: usize) -> (tempfile::TempDir, std::path::PathBuf, [[f32; 3]; 2]) {
    let m = noisy_scan(triangles);
    let dir = tempfile::tempdir().unwrap();
    let bbox = jnd_storage::store::bbox_of(m.positions.iter().copied());
    let r = simplify(&m.positions, &m.triangles, bbox, &SimplifyOptions::default(), None, dir.path()).unwrap();
    let pm = jnd_mesh::progressive::build(&m.positions, &m.triangles, &r, bbox, dir.path()).unwrap();
    let path = dir.path().join("scan.jpm");
    std::fs::write(&path, pm.to_bytes(page_bytes)).unwrap();
    (dir, path, bbox)
}

fn open(path: &std::path::Path) -> LodMesh {
    LodMesh::open(jnd_client::open_source(path.to_str().unwrap()).unwrap()).unwrap()
}

fn camera(eye: [f64; 3], target: [f64; 3]) -> Camera {
    Camera { eye, target, fov_deg: 60.0, viewport: (1024, 768) }
}

/// Closed, manifold, Euler characteristic 2: the scan's topology.
fn assert_valid(lod: &LodMesh, what: &str) {
    let (pos, tris) = lod.mesh();
    let st = jnd_mesh::stats::mesh_stats(&pos, &tris, jnd_storage::store::bbox_of(pos.iter().copied()));
    assert_eq!((st.boundary_edges, st.non_manifold_edges, st.degenerate_triangles, st.duplicate_triangles), (0, 0, 0, 0), "{what}");
    assert_eq!(st.vertices as i64 - st.edges as i64 + st.triangles as i64, 2, "{what}: Euler characteristic");
}

#[test]
fn far_views_fetch_little_and_close_views_fetch_their_side() {
    let (_dir, path, bbox) = write_jpm(80_000, 16 << 10);
    let file_bytes = std::fs::metadata(&path).unwrap().len();
    let center = [0, 1, 2].map(|k| (bbox[0][k] + bbox[1][k]) as f64 / 2.0);
    let radius = jnd_storage::store::bbox_diagonal(bbox) / 2.0;
    let n = open(&path).reader().pages.len();
    assert!(n >= 40, "{n} pages");

    // Ten bounding radii away: the header, index, base and a few pages.
    let mut far = open(&path);
    let st = far.refine(&camera([center[0], center[1], center[2] + 10.0 * radius], center)).unwrap();
    assert!(st.bytes_fetched * 20 <= file_bytes, "far view fetched {} of {file_bytes} bytes", st.bytes_fetched);
    assert!(st.pages * 10 <= n, "far view fetched {} of {n} pages", st.pages);
    assert_valid(&far, "far");

    // Close to the +x side, looking at it: the pages fetched lie on that side.
    let mut near = open(&path);
    let eye = [center[0] + 1.2 * radius, center[1], center[2]];
    let st = near.refine(&camera(eye, center)).unwrap();
    let r = near.reader();
    let held = near.pages_held();
    let plus = held.iter().filter(|&&p| r.pages[p].center[0] as f64 > center[0]).count();
    assert!(st.pages > far.pages_held().len(), "closer fetches more");
    assert!(plus * 10 >= held.len() * 6, "{plus} of {} fetched pages on the +x side", held.len());
    // Issue 8's goal: a close view of one half fetches at most 60 % of the pages.
    assert!(held.len() * 10 <= n * 6, "close view of one side fetched {} of {n} pages", held.len());
    assert!(held.len() < n, "not every page");
    assert_valid(&near, "near +x");
    eprintln!("far: {} of {n} pages, near +x: {} pages ({plus} on +x)", far.pages_held().len(), held.len());
}

#[test]
fn any_sequence_of_views_keeps_a_valid_mesh() {
    let (_dir, path, bbox) = write_jpm(20_000, 4 << 10);
    let center = [0, 1, 2].map(|k| (bbox[0][k] + bbox[1][k]) as f64 / 2.0);
    let radius = jnd_storage::store::bbox_diagonal(bbox) / 2.0;
    let mut lod = open(&path);
    let mut last = 0;
    for (i, (dir, dist)) in [([0.0, 0.0, 1.0], 20.0), ([1.0, 0.0, 0.0], 3.0), ([-1.0, 0.0, 0.0], 1.5), ([0.0, 1.0, 0.0], 1.1), ([0.0, 0.0, -1.0], 0.9)].into_iter().enumerate() {
        let eye = [0, 1, 2].map(|k| center[k] + dir[k] * dist * radius);
        let st = lod.refine(&camera(eye, center)).unwrap();
        assert!(st.splits_applied_total > 0 && st.splits_applied_total != last, "view {i} changes the mesh");
        last = st.splits_applied_total;
        assert_valid(&lod, &format!("view {i}"));
    }
    // From the centre, with a field of view of almost a half-sphere:
    // everything there within its split distance of the eye, valid too.
    let (_, full_tris) = lod.reader().full_counts();
    let wide = Camera { eye: center, target: [center[0] + 1.0, center[1], center[2]], fov_deg: 170.0, viewport: (1024, 1024) };
    let st = lod.refine(&wide).unwrap();
    assert_valid(&lod, "from inside");
    assert!(st.triangles as u32 * 4 >= full_tris && (st.triangles as u32) < full_tris, "{} of {full_tris} triangles from inside", st.triangles);
}

/// Moving away coarsens; coming back gives the very same mesh, and a
/// fresh client for that view agrees.
#[test]
fn refine_and_coarsen_back_and_forth_return_to_the_same_mesh() {
    let (_dir, path, bbox) = write_jpm(20_000, 4 << 10);
    let center = [0, 1, 2].map(|k| (bbox[0][k] + bbox[1][k]) as f64 / 2.0);
    let radius = jnd_storage::store::bbox_diagonal(bbox) / 2.0;
    let close = camera([center[0] + 1.3 * radius, center[1], center[2]], center);
    let other = camera([center[0], center[1] - 1.3 * radius, center[2]], center);
    let far = camera([center[0], center[1], center[2] + 30.0 * radius], center);
    let mut fresh = open(&path);
    fresh.refine(&close).unwrap();
    let expected = fresh.mesh();
    let mut lod = open(&path);
    let base = lod.mesh();
    let first = lod.refine(&close).unwrap();
    assert_eq!(lod.mesh(), expected);
    for round in 0..3 {
        let st = lod.refine(&far).unwrap();
        assert!(st.undone > 0 && st.triangles < first.triangles, "round {round}: moving away coarsens");
        assert_valid(&lod, "far");
        lod.refine(&other).unwrap();
        assert_valid(&lod, "other side");
        let st = lod.refine(&close).unwrap();
        assert_eq!(lod.mesh(), expected, "round {round}: back to the same mesh");
        assert_eq!(st.triangles, first.triangles);
    }
    // Out of every view: the base mesh again.
    let nowhere = camera([center[0], center[1], center[2] + 1e6 * radius], [center[0], center[1], center[2] + 2e6 * radius]);
    lod.refine(&nowhere).unwrap();
    assert_eq!(lod.mesh(), base);
}

/// A page index larger than the first read (thousands of pages): the
/// client learns the prefix length from the header and reads the rest.
#[test]
fn an_index_larger_than_the_first_read_is_fetched_whole() {
    let (_dir, path, bbox) = write_jpm(20_000, 64);
    let r_bytes = std::fs::read(&path).unwrap();
    let r = jnd_storage::jpm::JpmReader::new(&r_bytes).unwrap();
    assert!(r.header_and_index_bytes() > jnd_client::lod::FIRST_READ, "{} index bytes", r.header_and_index_bytes());
    let center = [0, 1, 2].map(|k| (bbox[0][k] + bbox[1][k]) as f64 / 2.0);
    let radius = jnd_storage::store::bbox_diagonal(bbox) / 2.0;
    let mut lod = open(&path);
    let st = lod.refine(&camera([center[0], center[1], center[2] + 2.0 * radius], center)).unwrap();
    assert!(st.triangles > r.base_counts().triangles as usize && st.requests >= 2);
    assert_valid(&lod, "many pages");
}

#[test]
fn a_corrupt_page_is_an_error_and_the_mesh_stays() {
    let (_dir, path, bbox) = write_jpm(20_000, 4 << 10);
    let center = [0, 1, 2].map(|k| (bbox[0][k] + bbox[1][k]) as f64 / 2.0);
    let radius = jnd_storage::store::bbox_diagonal(bbox) / 2.0;
    let mut bytes = std::fs::read(&path).unwrap();
    let reader = jnd_storage::jpm::JpmReader::new(&bytes).unwrap();
    let last = *reader.pages.last().unwrap();
    let base = reader.base_counts();
    drop(reader);
    // The last page's first record names a vertex that does not exist yet.
    bytes[last.offset as usize..last.offset as usize + 4].copy_from_slice(&u32::MAX.to_le_bytes());
    std::fs::write(&path, &bytes).unwrap();
    let mut lod = open(&path);
    let before = lod.mesh();
    assert_eq!(before.1.len() as u64, base.triangles);
    let err = lod.refine(&camera(center, [center[0] + radius, center[1], center[2]])).unwrap_err().to_string();
    assert!(err.contains("page") && err.contains("scan.jpm"), "{err}");
    assert_eq!(lod.mesh(), before, "nothing applied");
    // A truncated file: the open fails, naming it.
    std::fs::write(&path, &bytes[..100]).unwrap();
    let err = LodMesh::open(jnd_client::open_source(path.to_str().unwrap()).unwrap()).err().unwrap().to_string();
    assert!(err.contains("scan.jpm"), "{err}");
}

#[test]
fn a_uniform_distance_gives_the_level_extract_writes() {
    let (_dir, path, bbox) = write_jpm(20_000, 16 << 10);
    let bytes = std::fs::read(&path).unwrap();
    let reader = jnd_storage::jpm::JpmReader::new(&bytes).unwrap();
    let pm = reader.read_all().unwrap();
    let diag = jnd_storage::store::bbox_diagonal(bbox);
    let mut lod = open(&path);
    // Back and forth: each level is the one `jnd extract --distance` writes
    // (the wanted splits and their closure, applied in file order).
    for k in [30.0, 1.0, 0.1, 3.0, 30.0, 0.0] {
        let d = k * diag;
        lod.refine(&jnd_client::UniformDistance(d)).unwrap();
        let wanted: Vec<u32> = pm.splits.iter().enumerate().filter(|(_, s)| s.split_distance as f64 >= d).map(|(j, _)| j as u32).collect();
        let chosen = pm.closure(&reader, wanted).unwrap();
        let level = pm.refined_subset(&chosen);
        let (pos, tris) = lod.mesh();
        assert_eq!(triangle_shapes(&pos, &tris), triangle_shapes(&level.positions, &level.triangles), "at {k} diagonals");
        assert_valid(&lod, &format!("uniform {k}"));
    }
    assert_eq!(lod.mesh().1.len(), 20_480, "at 0 the whole mesh");
}

/// A morph mesh's triangles that are not collapsed to a line or point.
fn solid(g: &jnd_client::Geomorph, t: f32) -> Vec<[[u32; 3]; 3]> {
    let pos = g.positions(t);
    let tris: Vec<[u32; 3]> = g.triangles.iter().copied().filter(|t| { let p = t.map(|v| pos[v as usize]); p[0] != p[1] && p[1] != p[2] && p[0] != p[2] }).collect();
    triangle_shapes(&pos, &tris)
}

#[test]
fn geomorphs_start_at_the_old_mesh_and_end_at_the_new() {
    let (_dir, path, bbox) = write_jpm(20_000, 16 << 10);
    let center = [0, 1, 2].map(|k| (bbox[0][k] + bbox[1][k]) as f64 / 2.0);
    let radius = jnd_storage::store::bbox_diagonal(bbox) / 2.0;
    let far = camera([center[0], center[1], center[2] + 10.0 * radius], center);
    let near = camera([center[0] + 1.3 * radius, center[1], center[2]], center);
    let mut lod = open(&path);
    lod.refine(&far).unwrap();
    let shape_now = |lod: &LodMesh| {
        let (p, t) = lod.mesh();
        triangle_shapes(&p, &t)
    };
    let coarse = shape_now(&lod);
    // Refining: one geomorph, from the coarse mesh (new vertices on their
    // parents, so the new triangles are slivers of no area) to the fine one.
    let (st, morphs) = lod.refine_with_geomorphs(&near).unwrap();
    assert!(st.applied > 100 && st.undone == 0, "{st:?}");
    assert_eq!(morphs.len(), 1);
    let fine = shape_now(&lod);
    assert_eq!(triangle_shapes(&morphs[0].positions(1.0), &morphs[0].triangles), fine);
    assert_eq!(solid(&morphs[0], 0.0), coarse);
    let half = morphs[0].positions(0.5);
    assert!(half.iter().flatten().all(|c| c.is_finite()));
    // Back: coarsening morphs over the fine mesh into the coarse one.
    let (st, morphs) = lod.refine_with_geomorphs(&far).unwrap();
    assert!(st.undone > 100 && st.applied == 0, "{st:?}");
    assert_eq!(morphs.len(), 1);
    assert_eq!(triangle_shapes(&morphs[0].positions(0.0), &morphs[0].triangles), fine);
    assert_eq!(solid(&morphs[0], 1.0), coarse);
    assert_eq!(shape_now(&lod), coarse);
    // A view that both coarsens one side and refines the other: two morphs,
    // the second starting where the first ends.
    lod.refine(&near).unwrap();
    let other = camera([center[0] - 1.3 * radius, center[1], center[2]], center);
    let before = shape_now(&lod);
    let (st, morphs) = lod.refine_with_geomorphs(&other).unwrap();
    assert!(st.undone > 0 && st.applied > 0, "{st:?}");
    assert_eq!(morphs.len(), 2);
    assert_eq!(triangle_shapes(&morphs[0].positions(0.0), &morphs[0].triangles), before);
    assert_eq!(solid(&morphs[0], 1.0), solid(&morphs[1], 0.0));
    assert_eq!(triangle_shapes(&morphs[1].positions(1.0), &morphs[1].triangles), shape_now(&lod));
    assert_valid(&lod, "after morphing");
}

#[test]
fn prioritized_steps_keep_the_mesh_valid_and_reach_the_full_refine() {
    let (_dir, path, bbox) = write_jpm(40_000, 16 << 10);
    let center = [0, 1, 2].map(|k| (bbox[0][k] + bbox[1][k]) as f64 / 2.0);
    let radius = jnd_storage::store::bbox_diagonal(bbox) / 2.0;
    let near = camera([center[0] + 1.3 * radius, center[1], center[2]], center);
    let mut full = open(&path);
    let want = full.refine(&near).unwrap();
    let (fp, ft) = full.mesh();
    let mut lod = open(&path);
    let (mut steps, mut last_triangles) = (0, 0);
    loop {
        let held = lod.pages_held().len();
        let st = lod.refine_prioritized(&near, 4).unwrap();
        steps += 1;
        assert!(lod.pages_held().len() - held <= 4, "at most 4 new pages a step");
        assert_valid(&lod, &format!("step {steps}"));
        assert!(st.triangles >= last_triangles, "a step only adds detail here: {} after {last_triangles}", st.triangles);
        last_triangles = st.triangles;
        if st.pages_missing == 0 {
            break;
        }
        assert!(steps < 1_000, "converges");
    }
    let (p, t) = lod.mesh();
    assert_eq!(triangle_shapes(&p, &t), triangle_shapes(&fp, &ft), "after {steps} steps the same mesh as one refine");
    assert!(steps > 3 && lod.pages_held().len() <= want.pages + 4, "{steps} steps, {} pages (one refine: {})", lod.pages_held().len(), want.pages);
}
