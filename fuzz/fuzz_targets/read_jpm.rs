//! Fuzz the `.jpm` reader: any bytes must be read whole or refused with a
//! `JpmError`, never a panic or an allocation beyond the bytes present.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(r) = jnd_storage::jpm::JpmReader::new(data) {
        if let Ok(pm) = r.read_all() {
            // Refinement of a checked file never indexes out of range.
            let _ = pm.refine(pm.splits.len());
        }
        // What a view-dependent client does: pages alone, and the closure
        // of the last split.
        if r.splits > 0 {
            let mut closure = jnd_storage::jpm::Closure::new(&r);
            let _ = closure.of([r.splits - 1], &mut |p| r.page_alone(p));
        }
    }
});
