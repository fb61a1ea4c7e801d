#![no_main]
//! `icaps::fuzz::Target::CdrImage` under libFuzzer.

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    icaps::fuzz::run(icaps::fuzz::Target::CdrImage, data);
});
