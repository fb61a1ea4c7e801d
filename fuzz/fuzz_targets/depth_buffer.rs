#![no_main]
//! `icaps::fuzz::Target::DepthBuffer` under libFuzzer.

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    icaps::fuzz::run(icaps::fuzz::Target::DepthBuffer, data);
});
