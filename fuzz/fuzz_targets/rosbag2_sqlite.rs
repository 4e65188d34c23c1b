#![no_main]
//! Fuzz target `rosbag2_sqlite` (body in common.rs, shared with the CI mutation smoke).
mod common;
libfuzzer_sys::fuzz_target!(|data: &[u8]| common::rosbag2_sqlite(data));
