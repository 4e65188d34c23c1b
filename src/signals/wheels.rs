//! Encoder signals to accumulated wheel rotation: tick counters that wrap, JointState angles,
//! metres, or the robot's own wheel odometry (recovered through the nominal geometry).

use super::{PoseTrack, WheelTrack};
use crate::model::odometry::wrap_angle;

/// Unwraps a tick counter of `bits` width (8..=64): consecutive differences are taken modulo
/// 2^bits and mapped into [−2^(bits−1), 2^(bits−1)), so a counter that wraps from 65535 to 0
/// counts +1. Returns accumulated ticks relative to the first sample.
pub fn unwrap_ticks(raw: &[i64], bits: u32) -> Vec<i64> {
    let mut out = Vec::with_capacity(raw.len());
    let mut acc: i64 = 0;
    for (i, &r) in raw.iter().enumerate() {
        if i > 0 {
            acc = acc.wrapping_add(wrapped_diff(raw[i - 1], r, bits));
        }
        out.push(acc);
    }
    out
}

/// Signed difference `b − a` of two readings of a `bits`-wide counter.
pub fn wrapped_diff(a: i64, b: i64, bits: u32) -> i64 {
    let d = b.wrapping_sub(a);
    if bits >= 64 {
        return d;
    }
    let m = 1i64 << bits;
    let half = m >> 1;
    let r = d.rem_euclid(m);
    if r >= half {
        r - m
    } else {
        r
    }
}

/// Accumulated ticks to radians.
pub fn ticks_to_rad(ticks: &[i64], ticks_per_rev: u32) -> Vec<f64> {
    let k = std::f64::consts::TAU / ticks_per_rev as f64;
    ticks.iter().map(|&t| t as f64 * k).collect()
}

/// Recovers wheel rotation from wheel odometry (nav_msgs/Odometry published by the robot's
/// own controller) through the nominal geometry: each pose increment is split into the
/// along-heading displacement Δs and the heading change Δθ, then Δs_R = Δs + Δθ·b/2,
/// Δs_L = Δs − Δθ·b/2, Δφ = Δs/r.
pub fn from_odometry(odom: &PoseTrack, wheel_radius: f64, wheelbase: f64) -> WheelTrack {
    let n = odom.len();
    let mut out = WheelTrack {
        t_ns: odom.t_ns.clone(),
        left_rad: Vec::with_capacity(n),
        right_rad: Vec::with_capacity(n),
    };
    let (mut l, mut r) = (0.0, 0.0);
    for i in 0..n {
        if i > 0 {
            let dth = wrap_angle(odom.yaw[i] - odom.yaw[i - 1]);
            let mid = odom.yaw[i - 1] + 0.5 * dth;
            let dx = odom.x[i] - odom.x[i - 1];
            let dy = odom.y[i] - odom.y[i - 1];
            let ds = dx * mid.cos() + dy * mid.sin();
            r += (ds + dth * wheelbase / 2.0) / wheel_radius;
            l += (ds - dth * wheelbase / 2.0) / wheel_radius;
        }
        out.left_rad.push(l);
        out.right_rad.push(r);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::odometry::odometry_step;
    use crate::model::Pose2;

    #[test]
    fn sixteen_bit_counter_wraps_both_ways() {
        let raw = [65530, 65535, 3, 10, 2, 65534, 65533];
        let acc = unwrap_ticks(&raw, 16);
        assert_eq!(acc, vec![0, 5, 9, 16, 8, 4, 3]);
        assert_eq!(wrapped_diff(i64::MAX, i64::MIN, 64), 1);
        assert_eq!(wrapped_diff(2147483647, -2147483648, 32), 1);
        assert_eq!(wrapped_diff(0, 4294967295, 32), -1);
    }

    #[test]
    fn ticks_to_radians() {
        let r = ticks_to_rad(&[0, 1024, -4096], 4096);
        assert!((r[1] - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
        assert!((r[2] + std::f64::consts::TAU).abs() < 1e-15);
    }

    #[test]
    fn odometry_round_trips_to_wheel_motion() {
        // Integrate known wheel increments with eq. 8, then recover them.
        let (rad, b) = (0.075, 0.385);
        let incs: Vec<(f64, f64)> = (0..200)
            .map(|i| {
                let t = i as f64 * 0.05;
                (0.01 + 0.004 * t.sin(), 0.01 - 0.004 * (0.7 * t).cos())
            })
            .collect();
        let mut p = Pose2::ORIGIN;
        let mut track = PoseTrack::default();
        let (mut sr, mut sl) = (0.0, 0.0);
        track.t_ns.push(0);
        track.x.push(0.0);
        track.y.push(0.0);
        track.yaw.push(0.0);
        for (i, &(dr, dl)) in incs.iter().enumerate() {
            p = odometry_step(p, dr, dl, b);
            sr += dr;
            sl += dl;
            track.t_ns.push((i as i64 + 1) * 20_000_000);
            track.x.push(p.x);
            track.y.push(p.y);
            track.yaw.push(wrap_angle(p.theta));
        }
        let w = from_odometry(&track, rad, b);
        assert!((w.right_rad.last().unwrap() * rad - sr).abs() < 1e-9);
        assert!((w.left_rad.last().unwrap() * rad - sl).abs() < 1e-9);
    }
}
