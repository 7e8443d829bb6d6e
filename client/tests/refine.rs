//! View-dependent refinement from a local file: what is fetched for far and
//! close views, that the mesh stays valid through any sequence of views,
//! and that a corrupt page is an error that leaves the mesh alone.

mod common;

use common::{assert_valid, write_jpm};
use jnd_client::{Camera, LodMesh};
use jnd_mesh::stats::triangle_shapes;

fn open(path: &std::path::Path) -> LodMesh {
    LodMesh::open(jnd_client::open_source(path.to_str().unwrap()).unwrap()).unwrap()
}

fn camera(eye: [f64; 3], target: [f64; 3]) -> Camera {
    Camera::new(eye, target, 60.0, (1024, 768))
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
    let wide = Camera { cull_back_faces: false, ..Camera::new(center, [center[0] + 1.0, center[1], center[2]], 170.0, (1024, 1024)) };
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
    // From the centre, inside the closed scan: nothing culled.
    let inside = Camera { cull_back_faces: false, ..camera(center, [center[0] + radius, center[1], center[2]]) };
    let last = *reader.pages.iter().rev().find(|e| inside.wants(&jnd_client::Region::of_page(e))).unwrap();
    let base = reader.base_counts();
    drop(reader);
    // The last wanted page's first record names a vertex that does not exist yet.
    bytes[last.offset as usize..last.offset as usize + 4].copy_from_slice(&u32::MAX.to_le_bytes());
    std::fs::write(&path, &bytes).unwrap();
    let mut lod = open(&path);
    let before = lod.mesh();
    assert_eq!(before.1.len() as u64, base.triangles);
    let err = lod.refine(&inside).unwrap_err().to_string();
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
    // Uniform distances cull nothing, so the nearer one only adds splits.
    let far = jnd_client::UniformDistance(10.0 * radius);
    let near = jnd_client::UniformDistance(0.3 * radius);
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
    lod.refine(&camera([center[0] + 1.3 * radius, center[1], center[2]], center)).unwrap();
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

/// Back-face culling leaves out what faces away and nothing a viewer sees:
/// the triangles the culled splits change (replayed in full, in file order)
/// face away from the eye but for a few at the rim of a culled region
/// (cones bound the normals of the mesh each split was made in; a full
/// replay can place a neighbour elsewhere), the culled camera fetches fewer
/// pages and splits than without culling, and the two meshes render to
/// nearly the same image.
#[test]
fn culling_leaves_out_back_faces_and_keeps_the_image() {
    let (_dir, path, bbox) = write_jpm(40_000, 16 << 10);
    let center = [0, 1, 2].map(|k| (bbox[0][k] + bbox[1][k]) as f64 / 2.0);
    let radius = jnd_storage::store::bbox_diagonal(bbox) / 2.0;
    let bytes = std::fs::read(&path).unwrap();
    let reader = jnd_storage::jpm::JpmReader::new(&bytes).unwrap();
    let pm = reader.read_all().unwrap();
    let with_cones = pm.splits.iter().filter(|s| !s.normals.is_all()).count();
    assert!(with_cones * 10 > pm.splits.len() * 9, "a closed scan has cones: {with_cones} of {}", pm.splits.len());
    let eyes = [[center[0] + 2.0 * radius, center[1], center[2]], [center[0], center[1] - 1.5 * radius, center[2] + 1.5 * radius]];
    for eye in eyes {
        let cam = camera(eye, center);
        // Whether a triangle faces the eye from any of its corners.
        let faces_eye = |tri: [u32; 3], pos: &[[f32; 3]]| {
            let p = tri.map(|v| pos[v as usize].map(|c| c as f64));
            let (a, b) = ([0, 1, 2].map(|k| p[1][k] - p[0][k]), [0, 1, 2].map(|k| p[2][k] - p[0][k]));
            let n = [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
            p.iter().any(|q| (0..3).map(|k| (q[k] - eye[k]) * n[k]).sum::<f64>() < 0.0)
        };
        let mut level = pm.base();
        let (mut culled, mut changed, mut facing) = (0usize, 0usize, 0usize);
        for (j, s) in pm.splits.iter().enumerate() {
            let new = (reader.base_vertices as usize + j) as u32;
            let coarse: Vec<[u32; 3]> = level.triangles.iter().copied().filter(|t| t.contains(&s.vertex)).collect();
            let coarse_pos = level.positions.clone();
            level.apply(s);
            if !cam.faces_away(&jnd_client::Region::of_split(s)) {
                continue;
            }
            culled += 1;
            let fine = level.triangles.iter().copied().filter(|t| t.contains(&s.vertex) || t.contains(&new));
            for (t, pos) in coarse.into_iter().map(|t| (t, &coarse_pos)).chain(fine.map(|t| (t, &level.positions))) {
                changed += 1;
                facing += faces_eye(t, pos) as usize;
            }
        }
        assert!(culled * 5 > pm.splits.len(), "{culled} of {} splits face away from {eye:?}", pm.splits.len());
        assert!(facing * 1000 <= changed, "{facing} of the {changed} triangles culled splits change face the eye");
        // The same camera without culling wants more.
        let (mut with, mut without) = (open(&path), open(&path));
        let a = with.refine(&cam).unwrap();
        let b = without.refine(&Camera { cull_back_faces: false, ..cam }).unwrap();
        assert!(a.pages <= b.pages && a.splits_applied_total < b.splits_applied_total, "culled {a:?}\nnot culled {b:?}");
        assert_valid(&with, "culled");
        // And renders (flat shading, depth-tested) to nearly the same image.
        let (w, h) = (512u32, 384u32);
        let frame = jnd_gpu::render::Frame::look_at(eye, center, cam.fov_deg, w, h, 0.2 * radius, 4.0 * radius);
        let render = |lod: &LodMesh| {
            let (p, t) = lod.mesh();
            jnd_gpu::render::render_cpu(&p, &t, &frame)
        };
        let (ia, ib) = (render(&with), render(&without));
        let differ = ia.chunks_exact(3).zip(ib.chunks_exact(3)).filter(|(x, y)| x.iter().zip(y.iter()).any(|(a, b)| a.abs_diff(*b) > 24)).count();
        let object = ib.chunks_exact(3).filter(|x| *x != &ib[..3]).count(); // the corner pixel is background
        assert!(differ * 100 <= object, "{differ} of {object} object pixels differ");
        eprintln!(
            "eye {eye:?}: {culled} of {} splits face away ({facing} of {changed} of their triangles face the eye); pages {} against {} unculled, bytes {} against {}, splits {} against {}; {differ} of {object} pixels differ",
            pm.splits.len(), a.pages, b.pages, a.bytes_fetched, b.bytes_fetched, a.splits_applied_total, b.splits_applied_total
        );
    }
}
