//! Fuzz the off importer: any bytes must give a store or a typed error, never
//! a panic, a hang or an allocation beyond what the file can hold.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = tempfile::tempdir().expect("temporary directory");
    let input = dir.path().join("input.off");
    std::fs::write(&input, data).expect("write input");
    // A small budget keeps the fuzzer's memory bounded, as a user's would.
    let _ = jnd_storage::import_mesh(&input, &dir.path().join("store"), 64 << 20);
});
