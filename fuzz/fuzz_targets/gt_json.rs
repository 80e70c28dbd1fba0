//! cargo-fuzz target: `f2m_runtime::fuzzing::gt_json` (the same body runs on the stable
//! toolchain in `tests/tests/parsers_mutate.rs`). `fuzz/run gt_json`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| f2m_runtime::fuzzing::gt_json(data));
