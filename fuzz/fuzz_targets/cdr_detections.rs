#![no_main]
//! `icaps::fuzz::Target::CdrDetections` under libFuzzer.

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    icaps::fuzz::run(icaps::fuzz::Target::CdrDetections, data);
});
