//! Asynchronous refinement (`LodMesh::refine_streaming`): a step never
//! waits for the network, the mesh is valid after every step whatever has
//! arrived, a moved camera's stale wishes do not hold it back, it ends on
//! exactly the mesh one blocking `refine` gives, and a corrupt page is
//! reported once and skipped.

use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

mod common;

use common::{assert_valid, write_jpm};
use jnd_client::source::FileSource;
use jnd_client::{Camera, ClientError, LodMesh, Source};
use jnd_mesh::stats::triangle_shapes;

/// A file whose reads past `open_below` wait until the gate opens, and
/// whose bytes in `corrupt` read as 0xFF.
struct GatedSource {
    file: FileSource,
    open_below: u64,
    gate: Arc<(Mutex<bool>, Condvar)>,
    corrupt: Option<std::ops::Range<u64>>,
}

impl Source for GatedSource {
    fn name(&self) -> &str {
        self.file.name()
    }
    fn len(&self) -> u64 {
        self.file.len()
    }
    fn read(&self, start: u64, len: u64) -> Result<Vec<u8>, ClientError> {
        if start >= self.open_below {
            let (lock, wake) = &*self.gate;
            let mut open = lock.lock().unwrap();
            while !*open {
                open = wake.wait(open).unwrap();
            }
        }
        let mut b = self.file.read(start, len)?;
        if let Some(c) = &self.corrupt {
            for (i, x) in b.iter_mut().enumerate() {
                if c.contains(&(start + i as u64)) {
                    *x = 0xFF;
                }
            }
        }
        Ok(b)
    }
    fn fetched(&self) -> (u64, u64) {
        self.file.fetched()
    }
}

fn gated(path: &std::path::Path, corrupt: Option<std::ops::Range<u64>>) -> (LodMesh, Arc<(Mutex<bool>, Condvar)>) {
    let gate = Arc::new((Mutex::new(false), Condvar::new()));
    // Everything the open reads (the first 64 KiB) passes the gate.
    let source = GatedSource { file: FileSource::open(path.to_path_buf()).unwrap(), open_below: jnd_client::lod::FIRST_READ, gate: gate.clone(), corrupt };
    (LodMesh::open(Box::new(source)).unwrap(), gate)
}

fn open_gate(gate: &(Mutex<bool>, Condvar)) {
    *gate.0.lock().unwrap() = true;
    gate.1.notify_all();
}

/// Step until nothing is missing (or 60 s pass: then the test fails).
fn stream_until_done(lod: &mut LodMesh, cam: &Camera) -> (usize, Vec<String>) {
    let start = Instant::now();
    let (mut steps, mut failed, mut last) = (0, Vec::new(), 0);
    loop {
        let st = lod.refine_streaming(cam).unwrap();
        steps += 1;
        failed.extend(st.pages_failed);
        assert_valid(lod, &format!("step {steps}"));
        assert!(st.triangles >= last, "the view stays: a step only adds detail");
        last = st.triangles;
        if st.pages_missing == 0 {
            return (steps, failed);
        }
        assert!(start.elapsed() < Duration::from_secs(60), "still {} pages missing after {steps} steps", st.pages_missing);
        std::thread::sleep(Duration::from_millis(2));
    }
}

fn shape(lod: &LodMesh) -> Vec<[[u32; 3]; 3]> {
    let (p, t) = lod.mesh();
    triangle_shapes(&p, &t)
}

#[test]
fn streaming_steps_never_wait_and_end_on_the_blocking_refine() {
    let (_dir, path, bbox) = write_jpm(40_000, 8 << 10);
    let center = [0, 1, 2].map(|k| (bbox[0][k] + bbox[1][k]) as f64 / 2.0);
    let radius = jnd_storage::store::bbox_diagonal(bbox) / 2.0;
    let first = Camera::new([center[0], center[1], center[2] + 1.3 * radius], center, 60.0, (1024, 768));
    let second = Camera::new([center[0] + 1.3 * radius, center[1], center[2]], center, 60.0, (1024, 768));
    let mut want = LodMesh::open(jnd_client::open_source(path.to_str().unwrap()).unwrap()).unwrap();
    want.refine(&second).unwrap();

    let (mut lod, gate) = gated(&path, None);
    let base = shape(&lod);
    // The gate is shut: steps return at once, with what is held (the
    // pages the first read brought, at most), and say what is missing.
    let a = lod.refine_streaming(&first).unwrap();
    let b = lod.refine_streaming(&second).unwrap();
    assert!(a.pages_missing > 0 && b.pages_missing > 0, "{a:?}\n{b:?}");
    assert_valid(&lod, "gate shut");
    assert!(shape(&lod).len() <= want.mesh().1.len());
    // The camera moved before anything arrived; the first view's wishes
    // were replaced. Open the gate: it ends on what `refine` gives.
    open_gate(&gate);
    let (steps, failed) = stream_until_done(&mut lod, &second);
    assert!(failed.is_empty(), "{failed:?}");
    assert_eq!(shape(&lod), shape(&want), "after {steps} steps");
    assert_ne!(shape(&lod), base);
    eprintln!("{steps} steps to the full refine, {} pages held against {}", lod.pages_held().len(), want.pages_held().len());
}

#[test]
fn a_corrupt_page_is_reported_once_and_skipped() {
    let (_dir, path, bbox) = write_jpm(40_000, 8 << 10);
    let center = [0, 1, 2].map(|k| (bbox[0][k] + bbox[1][k]) as f64 / 2.0);
    let radius = jnd_storage::store::bbox_diagonal(bbox) / 2.0;
    let cam = Camera::new([center[0] + 1.3 * radius, center[1], center[2]], center, 60.0, (1024, 768));
    let mut want = LodMesh::open(jnd_client::open_source(path.to_str().unwrap()).unwrap()).unwrap();
    want.refine(&cam).unwrap();
    // Corrupt the first record of the last page holding a split the view wants.
    let bytes = std::fs::read(&path).unwrap();
    let full = jnd_storage::jpm::JpmReader::new(&bytes).unwrap();
    let last = *want.pages_held().iter().rev().find(|&&p| full.page_alone(p).unwrap().iter().any(|s| cam.wants(&jnd_client::Region::of_split(s)))).unwrap();
    let e = full.pages[last];
    assert!(e.offset >= jnd_client::lod::FIRST_READ, "past the first read");
    let (mut lod, gate) = gated(&path, Some(e.offset..e.offset + 4));
    open_gate(&gate);
    let (_, failed) = stream_until_done(&mut lod, &cam);
    assert_eq!(failed.len(), 1, "{failed:?}");
    assert!(failed[0].contains(&format!("page {last}")) && failed[0].contains("scan.jpm"), "{failed:?}");
    assert!(!lod.pages_held().contains(&last));
    assert!(lod.mesh().1.len() < want.mesh().1.len(), "the splits needing it are left out");
    // Later steps do not ask for it again, nor report it again.
    let st = lod.refine_streaming(&cam).unwrap();
    assert!(st.pages_failed.is_empty() && st.pages_missing == 0, "{st:?}");
}
