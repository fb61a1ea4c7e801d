#![no_main]
//! `icaps::fuzz::Target::MeshPly` under libFuzzer.

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    icaps::fuzz::run(icaps::fuzz::Target::MeshPly, data);
});
