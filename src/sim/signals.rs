//! A simulated session's sensor samples as the signals `calibrate` analyses, with no file in
//! between, conditioned like a recording's (ground-truth outliers rejected): for tests,
//! benchmarks, studies and `simulate --viz`. The library's analysis never depends on the
//! simulator; this bridge goes the other way.

use super::Session;
use crate::calibrate::extract::condition_truth;
use crate::calibrate::measure::Signals;
use crate::model::odometry::wrap_angle;
use crate::signals::{GyroTrack, PoseTrack, WheelTrack};

impl Session {
    /// The session's wheel, gyro and ground-truth tracks. No frames are applied: the gyro is
    /// the robot's measured yaw rate and the ground truth the sensor's pose as sampled (at its
    /// lever arm, [`super::MountingSpec`]); recordings written to MCAP go through
    /// [`crate::calibrate::frames`] instead.
    pub fn signals(&self) -> Signals {
        let wheels = WheelTrack {
            t_ns: self.joints.iter().map(|j| j.stamp_ns as i64).collect(),
            left_rad: self.joints.iter().map(|j| j.position[0]).collect(),
            right_rad: self.joints.iter().map(|j| j.position[1]).collect(),
        };
        let gyro = (!self.imu.is_empty()).then(|| GyroTrack {
            t_ns: self.imu.iter().map(|s| s.stamp_ns as i64).collect(),
            rate: self.imu.iter().map(|s| s.yaw_rate).collect(),
        });
        let truth = (!self.ground_truth.is_empty()).then(|| {
            let g = &self.ground_truth;
            let raw = PoseTrack {
                t_ns: g.iter().map(|s| s.stamp_ns as i64).collect(),
                x: g.iter().map(|s| s.pose.x).collect(),
                y: g.iter().map(|s| s.pose.y).collect(),
                yaw: g.iter().map(|s| wrap_angle(s.pose.theta)).collect(),
            };
            condition_truth(&raw).0
        });
        Signals {
            wheels,
            gyro,
            truth,
            reference: None,
            gps: None,
        }
    }
}
