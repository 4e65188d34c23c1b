#![no_main]
//! Fuzz target `msg_definition` (body in common.rs, shared with the CI mutation smoke).
mod common;
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    common::msg_definition(data);
});
