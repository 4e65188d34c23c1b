#![no_main]
//! Container reader fuzz target: rosbag2_sqlite.
mod common;
libfuzzer_sys::fuzz_target!(|data: &[u8]| common::read_container("x.db3", data));
