//! Spectral sequencing against a dense eigensolver, and order quality.

use faer::{Mat, Side};
use jnd_mesh::generate::{noisy_scan, sphere, terrain, torus, GeneratedMesh};
use jnd_mesh::graph::Graph;
use jnd_mesh::layout::layout;
use jnd_mesh::spectral::{fiedler_vector, SpectralOptions};
use jnd_mesh::{compute_order, OrderKind, Ordering};

/// λ₂ of the combinatorial Laplacian, by a dense faer eigensolve.
fn dense_lambda2(g: &Graph) -> f64 {
    let n = g.len();
    let deg = g.degrees();
    let mut a = Mat::<f64>::zeros(n, n);
    for v in 0..n {
        a[(v, v)] = deg[v];
        for &u in g.neighbors(v) {
            a[(v, u as usize)] = -1.0;
        }
    }
    let e = a.self_adjoint_eigen(Side::Lower).unwrap();
    e.S().column_vector()[1]
}

fn rayleigh(g: &Graph, x: &[f64]) -> f64 {
    let mean = x.iter().sum::<f64>() / x.len() as f64;
    let x: Vec<f64> = x.iter().map(|v| v - mean).collect();
    let mut lx = vec![0.0; x.len()];
    g.laplacian_mul(&x, &mut lx);
    x.iter().zip(&lx).map(|(a, b)| a * b).sum::<f64>() / x.iter().map(|a| a * a).sum::<f64>()
}

#[test]
fn fiedler_matches_dense_solve_within_one_percent() {
    let meshes: Vec<(&str, GeneratedMesh)> = vec![
        ("sphere", sphere(2_000)),
        ("torus", torus(4_000)),
        ("noisy-scan", noisy_scan(5_120)),
        ("terrain", terrain(5_000)),
    ];
    for (name, m) in meshes {
        let g = Graph::from_triangles(m.positions.len(), &m.triangles);
        assert!(g.len() <= 3_000, "{name}: {} vertices", g.len());
        let l2 = dense_lambda2(&g);
        // Default options, and a forced multilevel run with a tiny coarse level.
        for opts in [
            SpectralOptions::default(),
            SpectralOptions { tolerance: 1e-4, max_iterations: 400, ..SpectralOptions::default() },
            SpectralOptions { coarse_size: 40, max_iterations: 400, tolerance: 1e-4 },
        ] {
            let (x, report) = fiedler_vector(&g, &opts);
            let rq = rayleigh(&g, &x);
            assert!(rq >= l2 * (1.0 - 1e-9), "{name}: Rayleigh quotient {rq} below λ₂ {l2}");
            assert!(rq <= l2 * 1.01, "{name} (coarse {}): Rayleigh quotient {rq} vs λ₂ {l2}, {} levels", opts.coarse_size, report.levels);
            if opts.coarse_size == 40 {
                assert!(report.levels > 3, "{name}: multilevel path taken ({} levels)", report.levels);
            }
        }
    }
}

fn check_permutation(o: &Ordering, n: usize, t: usize) {
    let mut seen = vec![false; n];
    for &v in &o.vertex_order {
        assert!(!seen[v as usize]);
        seen[v as usize] = true;
    }
    assert_eq!(o.vertex_order.len(), n);
    let mut seen = vec![false; t];
    for &v in &o.triangle_order {
        assert!(!seen[v as usize]);
        seen[v as usize] = true;
    }
}

fn reordered(m: &GeneratedMesh, o: &Ordering) -> Vec<[u32; 3]> {
    o.reorder_triangles(&m.triangles)
}

#[test]
fn orders_are_permutations_components_concatenate_and_results_repeat() {
    // Two tori side by side, one shifted, plus an unused vertex.
    let a = torus(3_000);
    let mut m = GeneratedMesh { positions: a.positions.clone(), triangles: a.triangles.clone() };
    let off = m.positions.len() as u32;
    m.positions.extend(a.positions.iter().map(|p| [p[0] + 5.0, p[1], p[2]]));
    m.triangles.extend(a.triangles.iter().map(|t| t.map(|v| v + off)));
    m.positions.push([9.0, 9.0, 9.0]);
    let bbox = jnd_storage::store::bbox_of(m.positions.iter().copied());
    let opts = SpectralOptions::default();
    for kind in [OrderKind::Input, OrderKind::Morton, OrderKind::Spectral] {
        let o = compute_order(kind, &m.positions, &m.triangles, bbox, &opts);
        check_permutation(&o, m.positions.len(), m.triangles.len());
    }
    let o = compute_order(OrderKind::Spectral, &m.positions, &m.triangles, bbox, &opts);
    assert_eq!(o.components, 3);
    // The first torus' vertices come first, then the second's, then the loose one.
    assert!(o.vertex_order[..off as usize].iter().all(|&v| v < off));
    assert_eq!(*o.vertex_order.last().unwrap(), m.positions.len() as u32 - 1);
    // Deterministic: the same order twice.
    let o2 = compute_order(OrderKind::Spectral, &m.positions, &m.triangles, bbox, &opts);
    assert_eq!(o.vertex_order, o2.vertex_order);
    assert_eq!(o.triangle_order, o2.triangle_order);
}

#[test]
fn spectral_front_is_narrower_than_morton_and_input() {
    let m = noisy_scan(20_000);
    let bbox = jnd_storage::store::bbox_of(m.positions.iter().copied());
    let opts = SpectralOptions::default();
    let n = m.positions.len();
    let s = layout(n, &reordered(&m, &compute_order(OrderKind::Spectral, &m.positions, &m.triangles, bbox, &opts)));
    let z = layout(n, &reordered(&m, &compute_order(OrderKind::Morton, &m.positions, &m.triangles, bbox, &opts)));
    let i = layout(n, &m.triangles);
    assert!(s.front_width <= z.front_width, "spectral {s:?} vs morton {z:?}");
    assert!(s.front_width < i.front_width, "spectral {s:?} vs input {i:?}");
    // A sphere sequenced along its Fiedler vector sweeps it like a scan line:
    // the front is a ring, about sqrt(n) vertices, not a fraction of n.
    assert!((s.front_width as f64) < 8.0 * (n as f64).sqrt(), "{s:?} for {n} vertices");
}

/// The goal of the foundation issue: spectral front width ≤ Morton front
/// width on every real scan (skips when the shared data is absent).
#[test]
fn spectral_beats_morton_on_real_scans() {
    let data = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/meshes");
    if !data.is_dir() {
        eprintln!("SKIPPED spectral_beats_morton_on_real_scans: {} not present", data.display());
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    for name in ["stanford-bunny.off", "chinese-dragon-10kv.off", "fandisk.off", "wuson.ply", "bunny10k_textured.obj", "two-cylinder-engine.glb"] {
        let dest = dir.path().join(name);
        let meta = jnd_storage::import_mesh(&data.join(name), &dest, 1 << 30).unwrap();
        let store = jnd_storage::MeshStore::open(&dest).unwrap();
        let m = GeneratedMesh { positions: store.positions().to_vec(), triangles: store.triangles().to_vec() };
        let opts = SpectralOptions::default();
        let n = m.positions.len();
        let s = layout(n, &reordered(&m, &compute_order(OrderKind::Spectral, &m.positions, &m.triangles, meta.bbox, &opts)));
        let z = layout(n, &reordered(&m, &compute_order(OrderKind::Morton, &m.positions, &m.triangles, meta.bbox, &opts)));
        eprintln!("{name}: spectral front width {} / morton {}", s.front_width, z.front_width);
        assert!(s.front_width <= z.front_width, "{name}: spectral {s:?} vs morton {z:?}");
    }
}
