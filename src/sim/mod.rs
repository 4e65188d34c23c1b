//! Simulator of calibration sessions: a seeded session model ([`session::simulate`]) that
//! drives the paper's runs with a robot whose truth differs from its belief, samples wheel
//! encoders, a gyro and an external ground-truth sensor, and a ROS 2 MCAP writer
//! ([`mcap_out`]) for the result. The [`script::Script`] is the ground truth of what was driven.

pub mod mcap_out;
pub mod ros;
pub mod script;
pub mod session;
pub mod spec;

pub use script::{Event, EventKind, Run, RunKind, Script, ScriptSegment};
pub use session::{simulate, Session};
pub use spec::SessionSpec;
