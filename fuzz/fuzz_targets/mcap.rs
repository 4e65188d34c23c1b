#![no_main]
//! Container reader fuzz target: mcap.
mod common;
libfuzzer_sys::fuzz_target!(|data: &[u8]| common::read_container("x.mcap", data));
