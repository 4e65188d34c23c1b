//! `calibrate`: roles → signals → segmentation → per-run measurements → estimation →
//! verification → report.

pub mod config;
pub mod measure;
pub mod pipeline;
pub mod roles;
