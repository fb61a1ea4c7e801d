#![no_main]
//! `icaps::fuzz::Target::Specs` under libFuzzer.

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    icaps::fuzz::run(icaps::fuzz::Target::Specs, data);
});
