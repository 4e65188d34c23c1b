//! A fleet over time: the results table (one row per recording, `calibrate --each
//! --results`), robot ids from paths, and the history with its change-point test (`odocal
//! history`). See docs/fleet.md.
//!
//! Invariant: `changepoint` and `time` are pure (no I/O); nothing here imports the simulator.

pub mod changepoint;
pub mod history;
pub mod parquet;
pub mod pattern;
pub mod results;
pub mod time;
