#![no_main]
//! `icaps::fuzz::Target::CdrPose` under libFuzzer.

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    icaps::fuzz::run(icaps::fuzz::Target::CdrPose, data);
});
