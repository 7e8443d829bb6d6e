//! Side-by-side binary/ASCII PLY reading: jnd's streaming import into a mesh
//! store against `ply-rs-bw` parsing the same file into typed structs in
//! memory (its fastest documented API). Best of `--runs` (default 5) each.
//!
//! `cargo run --release -p jnd-storage --example ply_peer -- FILE.ply [--runs N]`
//!
//! The two do different amounts of work: jnd also welds duplicate
//! vertices, streams the arrays to disk and fsyncs them; the peer only
//! builds `Vec`s. The table says MB/s of input file for both.

use std::time::Instant;

use ply_rs_bw::parser;
use ply_rs_bw::ply::{self, PropertyAccessResult};

struct Vertex([f32; 3]);
struct Face(Vec<u32>);

impl ply::PropertyAccess for Vertex {
    fn new() -> Self {
        Vertex([0.0; 3])
    }
    fn set_float(&mut self, key: &str, v: f32) -> PropertyAccessResult {
        match key {
            "x" => self.0[0] = v,
            "y" => self.0[1] = v,
            "z" => self.0[2] = v,
            _ => return PropertyAccessResult::Ignored,
        }
        PropertyAccessResult::Set
    }
}

impl ply::PropertyAccess for Face {
    fn new() -> Self {
        Face(Vec::new())
    }
    fn set_list_uint(&mut self, key: &str, v: Vec<u32>) -> PropertyAccessResult {
        if key == "vertex_indices" {
            self.0 = v;
        }
        PropertyAccessResult::Set
    }
    fn set_list_int(&mut self, key: &str, v: Vec<i32>) -> PropertyAccessResult {
        if key == "vertex_indices" {
            self.0 = v.into_iter().map(|i| i as u32).collect();
        }
        PropertyAccessResult::Set
    }
}

fn peer(path: &std::path::Path) -> (usize, usize) {
    let f = std::fs::File::open(path).expect("open");
    let mut r = parser::Reader::new(std::io::BufReader::with_capacity(1 << 20, f));
    let vp = parser::Parser::<Vertex>::new();
    let fp = parser::Parser::<Face>::new();
    let header = vp.read_header(&mut r).expect("header");
    let (mut nv, mut nf) = (0, 0);
    for (_, el) in &header.elements {
        match el.name.as_str() {
            "vertex" => nv = vp.read_payload_for_element(&mut r, el, &header).expect("vertices").len(),
            "face" => nf = fp.read_payload_for_element(&mut r, el, &header).expect("faces").len(),
            _ => {}
        }
    }
    (nv, nf)
}

fn best(runs: usize, mut f: impl FnMut()) -> f64 {
    (0..runs).map(|_| { let t = Instant::now(); f(); t.elapsed().as_secs_f64() }).fold(f64::INFINITY, f64::min)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let path = std::path::PathBuf::from(args.get(1).expect("usage: ply_peer FILE.ply [--runs N]"));
    let runs = args.iter().position(|a| a == "--runs").and_then(|i| args.get(i + 1)).and_then(|s| s.parse().ok()).unwrap_or(5);
    let bytes = std::fs::metadata(&path).expect("stat").len() as f64;
    let dir = tempfile::tempdir().expect("temporary directory");
    let dest = dir.path().join("store");
    let mut tris = 0;
    let jnd_s = best(runs, || tris = jnd_storage::import_mesh(&path, &dest, 8 << 30).expect("jnd import").triangles);
    let mut counts = (0, 0);
    let peer_s = best(runs, || counts = peer(&path));
    println!("{} — {:.1} MB, best of {runs}", path.display(), bytes / 1e6);
    println!("{:<44} {:>9} {:>9}", "reader", "seconds", "MB/s");
    println!("{:<44} {:>9.3} {:>9.1}", format!("jnd import → store ({tris} triangles)"), jnd_s, bytes / 1e6 / jnd_s);
    println!("{:<44} {:>9.3} {:>9.1}", format!("ply-rs-bw → Vec ({} vertices, {} faces)", counts.0, counts.1), peer_s, bytes / 1e6 / peer_s);
}
