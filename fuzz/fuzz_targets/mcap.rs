#![no_main]
//! Fuzz target `mcap` (body in common.rs, shared with the CI mutation smoke).
mod common;
libfuzzer_sys::fuzz_target!(|data: &[u8]| common::mcap(data));
