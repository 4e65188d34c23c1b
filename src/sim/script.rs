//! The script: the ground-truth list of what was driven, when, and with which true parameters.
//! It is written beside a simulated recording (`--truth FILE.json`) and used by tests of the
//! analysis pipeline.

use super::spec::SessionSpec;
use crate::model::{ErrorFactors, Pose2, Protocol, Segment, WheelParams};
use serde::{Deserialize, Serialize};

pub use crate::model::RunKind;

/// One commanded segment of a run and when it was driven (ns since the Unix epoch, the same
/// clock as the recording's true sample times; header stamps jitter around it).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScriptSegment {
    pub segment: Segment,
    pub start_ns: u64,
    pub end_ns: u64,
}

/// One run. The robot starts every run where the previous one ended (unless the
/// `carried_between_runs` field condition is on); the path is commanded relative to the
/// run's start pose, so errors must be evaluated relative to `true_start`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Run {
    pub index: usize,
    pub kind: RunKind,
    /// Number of polygon sides (4 for squares, 0 otherwise).
    pub sides: usize,
    /// Side length of a polygon or length of the back-and-forth line, m (0 for standstill).
    pub size_m: f64,
    /// Return protocol of back-and-forth runs.
    pub protocol: Option<Protocol>,
    /// Start of the first segment's motion and end of the last one's (for a standstill: the
    /// whole standstill). The robot is at rest at both instants.
    pub start_ns: u64,
    pub end_ns: u64,
    pub segments: Vec<ScriptSegment>,
    /// True pose in `map` at start and end (noise-free).
    pub true_start: Pose2,
    pub true_end: Pose2,
    /// Commanded end pose relative to the start pose (what the belief's odometry reports).
    pub commanded_end: Pose2,
    /// True end pose relative to the true start pose; minus `commanded_end` it is the run's
    /// error (θ unwrapped).
    pub true_relative_end: Pose2,
}

/// Something that happened outside the runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    /// The robot was lifted and carried back to the home pose (wheels still).
    Carried,
    /// The JointState publisher restarted (no messages in between; joint order swapped after).
    PublisherRestart,
    /// The robot was pushed or turned by hand at a stop (wheels still).
    HandMove,
    /// A joystick transit between runs (driven, not a calibration run).
    Transit,
}

/// An event with its time span (ns since the Unix epoch).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Event {
    pub kind: EventKind,
    pub start_ns: u64,
    pub end_ns: u64,
}

fn one() -> f64 {
    1.0
}

/// Ground truth of a simulated session.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Script {
    /// Time of the first and last true sample, ns since the Unix epoch.
    pub start_ns: u64,
    pub end_ns: u64,
    /// True wheel parameters and the belief the robot used.
    pub truth: WheelParams,
    pub belief: WheelParams,
    /// True factors relative to the belief (what a calibration should find).
    pub factors_relative_to_belief: ErrorFactors,
    /// True distance scale relative to the belief: true mean wheel radius / believed.
    #[serde(default = "one")]
    pub scale_relative_to_belief: f64,
    /// Joint names used on /joint_states.
    pub left_joint: String,
    pub right_joint: String,
    pub runs: Vec<Run>,
    pub events: Vec<Event>,
    /// The full specification (includes seed, noise constants, gyro bias, sensor settings).
    pub spec: SessionSpec,
}

impl Script {
    /// Runs of one kind, in driving order.
    pub fn runs_of(&self, kind: RunKind) -> impl Iterator<Item = &Run> {
        self.runs.iter().filter(move |r| r.kind == kind)
    }
}
