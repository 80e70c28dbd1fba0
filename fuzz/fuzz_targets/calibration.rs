//! cargo-fuzz target: `f2m_runtime::fuzzing::calibration` (the same body runs on the stable
//! toolchain in `tests/tests/parsers_mutate.rs`). `fuzz/run calibration`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| f2m_runtime::fuzzing::calibration(data));
