#![no_main]
//! Container reader fuzz target: ros1_bag.
mod common;
libfuzzer_sys::fuzz_target!(|data: &[u8]| common::read_container("x.bag", data));
