#![no_main]
//! `icaps::fuzz::Target::Png` under libFuzzer.

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    icaps::fuzz::run(icaps::fuzz::Target::Png, data);
});
