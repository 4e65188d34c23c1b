//! `calibrate`: roles → signals → segmentation → per-run measurements → estimation →
//! verification → report.

pub mod config;
pub mod roles;
