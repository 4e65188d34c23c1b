//! `calibrate`: roles → signals → segmentation → per-run measurements → estimation →
//! verification → report.

pub mod config;
pub mod extract;
pub mod gyro_method;
pub mod measure;
pub mod pipeline;
pub mod report;
pub mod roles;
pub mod scene;
pub mod session;
pub mod trajectory;
pub mod tuples;
