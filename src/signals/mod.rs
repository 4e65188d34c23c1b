//! Signals by role, in SI units on one time base (ns): wheel rotation (accumulated, unwrapped),
//! gyro yaw rate, and ground-truth poses. Conditioning is done by small pure functions:
//! tick unwrapping, wheel motion from odometry, gyro bias and integration, ground-truth
//! outlier rejection and standstill averaging.

pub mod clock;
pub mod gyro;
pub mod intervals;
pub mod truth;
pub mod wheels;

use serde::Serialize;

/// Accumulated wheel rotation in radians (unwrapped), sorted by time.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct WheelTrack {
    pub t_ns: Vec<i64>,
    pub left_rad: Vec<f64>,
    pub right_rad: Vec<f64>,
}

/// Gyro yaw rate about the vertical axis in rad/s (CCW positive), sorted by time.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GyroTrack {
    pub t_ns: Vec<i64>,
    pub rate: Vec<f64>,
}

/// Planar poses from an external reference (STARGAZER, motion capture), sorted by time.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PoseTrack {
    pub t_ns: Vec<i64>,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub yaw: Vec<f64>,
}

/// GPS fixes (`sensor_msgs/NavSatFix`) with a fix and finite coordinates, sorted by time,
/// and what was dropped.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GpsTrack {
    pub t_ns: Vec<i64>,
    pub lat_deg: Vec<f64>,
    pub lon_deg: Vec<f64>,
    pub alt_m: Vec<f64>,
    /// The fix's own east and north variance, m² (NaN when the receiver gives none).
    pub var_east: Vec<f64>,
    pub var_north: Vec<f64>,
    /// The topic and the file(s) it came from (for messages).
    pub topic: String,
    pub files: String,
    /// Messages read from the topic.
    pub messages: usize,
    /// Dropped: status < 0 (no fix).
    pub no_fix: usize,
    /// Dropped: a latitude, longitude or altitude that is NaN, infinite or out of range.
    pub non_finite: usize,
    /// The fixes' `header.frame_id` (the antenna's tf frame).
    pub frame: Option<String>,
    /// The antenna's position on the robot as the recording declares it (tf from base_link
    /// to `frame`, or `frame` being base_link); `None` when it declares none.
    pub declared_antenna: Option<DeclaredAntenna>,
}

/// Where a recording says the GPS antenna sits on the robot.
#[derive(Clone, Debug, PartialEq)]
pub struct DeclaredAntenna {
    /// x forward, y left in base_link, m.
    pub lever_arm_m: [f64; 2],
    /// `tf_static`, `tf` (transforms that never changed) or `frame_id` (the fixes' frame is
    /// base_link).
    pub source: &'static str,
    /// How it was found, for the notes (`/tf_static base_link → gps`).
    pub how: String,
}

impl GpsTrack {
    pub fn len(&self) -> usize {
        self.t_ns.len()
    }
    pub fn is_empty(&self) -> bool {
        self.t_ns.is_empty()
    }
}

impl WheelTrack {
    pub fn len(&self) -> usize {
        self.t_ns.len()
    }
    pub fn is_empty(&self) -> bool {
        self.t_ns.is_empty()
    }
}

impl PoseTrack {
    pub fn len(&self) -> usize {
        self.t_ns.len()
    }
    pub fn is_empty(&self) -> bool {
        self.t_ns.is_empty()
    }
}

/// What the signal stage did to the data, for the report.
#[derive(Clone, Debug, Default, Serialize)]
pub struct SignalNotes {
    pub notes: Vec<String>,
    pub warnings: Vec<String>,
}

/// Sorts samples by time (stable) and drops exact duplicate stamps. Returns the permutation
/// applied and the number of backwards steps seen (clock jumps or out-of-order delivery).
pub fn sort_by_time(t_ns: &[i64]) -> (Vec<usize>, usize) {
    let backwards = t_ns.windows(2).filter(|w| w[1] < w[0]).count();
    let mut idx: Vec<usize> = (0..t_ns.len()).collect();
    idx.sort_by_key(|&i| t_ns[i]);
    idx.dedup_by_key(|i| t_ns[*i]);
    (idx, backwards)
}

/// Index of the first sample with time ≥ `t`.
pub fn lower_bound(t_ns: &[i64], t: i64) -> usize {
    t_ns.partition_point(|&x| x < t)
}

/// Largest gap between consecutive stamps inside [from, to], in seconds.
pub fn largest_gap_s(t_ns: &[i64], from: i64, to: i64) -> f64 {
    let a = lower_bound(t_ns, from);
    let b = lower_bound(t_ns, to.saturating_add(1));
    t_ns[a..b]
        .windows(2)
        .map(|w| (w[1] - w[0]) as f64 * 1e-9)
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sorting_and_gaps() {
        let t = [5, 1, 3, 3, 9];
        let (idx, back) = sort_by_time(&t);
        assert_eq!(back, 1);
        let sorted: Vec<i64> = idx.iter().map(|&i| t[i]).collect();
        assert_eq!(sorted, vec![1, 3, 5, 9]);
        assert_eq!(lower_bound(&sorted, 4), 2);
        assert!(
            (largest_gap_s(&[0, 1_000_000_000, 4_000_000_000], 0, 5_000_000_000) - 3.0).abs()
                < 1e-12
        );
    }
}
