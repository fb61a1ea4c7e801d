#![no_main]
//! `icaps::fuzz::Target::LabelModel` under libFuzzer.

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    icaps::fuzz::run(icaps::fuzz::Target::LabelModel, data);
});
