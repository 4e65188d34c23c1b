//! `calibrate`: roles → signals (`extract`) → measure (`measurements`: segmentation,
//! per-run and per-leg measurements) → estimate (`methods`, one module per method) → verify
//! → report and scene.

pub mod choice;
pub mod config;
pub mod extract;
pub mod frames;
pub mod gps_method;
pub mod gyro_clock;
pub mod gyro_method;
pub mod measure;
pub mod measurements;
pub mod methods;
pub mod pipeline;
pub mod report;
pub mod roles;
pub mod scene;
pub mod session;
pub mod tuples;
pub mod verify;
