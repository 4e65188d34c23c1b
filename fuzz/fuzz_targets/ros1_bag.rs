#![no_main]
//! Fuzz target `ros1_bag` (body in common.rs, shared with the CI mutation smoke).
mod common;
libfuzzer_sys::fuzz_target!(|data: &[u8]| common::ros1_bag(data));
