//! Ground-truth poses: yaw from quaternions, gross-outlier rejection, and the pose at a stop
//! averaged over the standstill window.

use super::{lower_bound, PoseTrack};
use crate::model::odometry::wrap_angle;
use crate::model::Pose2;

/// Yaw (rotation about z) of a unit quaternion (x, y, z, w).
pub fn yaw_from_quaternion(x: f64, y: f64, z: f64, w: f64) -> f64 {
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

/// Median of a slice (NaN-free input); `None` if empty.
pub fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

/// Marks gross outliers: a sample farther than `max_jump_m` + `max_speed_mps`·|Δt| from the
/// median of its `half_window` neighbours on each side (itself excluded) is an outlier (a
/// jump beyond what the robot can do). Δt is the offset of the neighbours' median time from
/// the sample's (zero inside a regular stream, non-zero at the ends and around gaps), so a
/// robot moving steadily is never flagged. Returns a keep-mask.
pub fn reject_outliers(
    track: &PoseTrack,
    half_window: usize,
    max_jump_m: f64,
    max_speed_mps: f64,
) -> Vec<bool> {
    let n = track.len();
    let mut keep = vec![true; n];
    let mut xs = Vec::with_capacity(2 * half_window);
    let mut ys = Vec::with_capacity(2 * half_window);
    let mut ts = Vec::with_capacity(2 * half_window);
    for (i, kept) in keep.iter_mut().enumerate() {
        xs.clear();
        ys.clear();
        ts.clear();
        let a = i.saturating_sub(half_window);
        let b = (i + half_window + 1).min(n);
        for j in a..b {
            if j != i {
                xs.push(track.x[j]);
                ys.push(track.y[j]);
                ts.push((track.t_ns[j] - track.t_ns[i]) as f64 * 1e-9);
            }
        }
        if xs.len() < 2 {
            continue;
        }
        let mx = median(&mut xs).unwrap();
        let my = median(&mut ys).unwrap();
        let dt = median(&mut ts).unwrap().abs();
        let d = (track.x[i] - mx).hypot(track.y[i] - my);
        if d > max_jump_m + max_speed_mps * dt {
            *kept = false;
        }
    }
    keep
}

/// Keeps only the samples whose mask entry is true.
pub fn filter(track: &PoseTrack, keep: &[bool]) -> PoseTrack {
    let mut out = PoseTrack::default();
    for (i, _) in keep.iter().enumerate().filter(|(_, k)| **k) {
        {
            out.t_ns.push(track.t_ns[i]);
            out.x.push(track.x[i]);
            out.y.push(track.y[i]);
            out.yaw.push(track.yaw[i]);
        }
    }
    out
}

/// A pose averaged over a standstill window.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StopPose {
    pub pose: Pose2,
    pub samples: usize,
    /// Sample standard deviation of the position about the mean (m), for the report.
    pub position_sd: f64,
    /// Variances of the averaged x, y (m²) and heading (rad²): the measurement noise of this
    /// stop pose (zero when the window had a single sample or no spread).
    pub var_mean: [f64; 3],
}

/// Robust average of the poses in [from, to): the centre is the median (heading: median of
/// the deviations from the first sample, wrapped), the noise scale is 1.4826·MAD measured in
/// this window, samples beyond 3.5 scales (with a floor of 1 mm / 0.05°) are gross outliers;
/// the inliers are averaged (heading as a mean of wrapped deviations). The variance of the
/// mean is the inliers' sample variance / n. `None` with fewer than `min_samples` inliers.
pub fn robust_pose(track: &PoseTrack, from: i64, to: i64, min_samples: usize) -> Option<StopPose> {
    let a = lower_bound(&track.t_ns, from);
    let b = lower_bound(&track.t_ns, to);
    if b <= a || b - a < min_samples.max(1) {
        return None;
    }
    let scale = |v: &[f64]| -> Option<(f64, f64)> {
        let m = median(&mut v.to_vec())?;
        let mut d: Vec<f64> = v.iter().map(|x| (x - m).abs()).collect();
        Some((m, 1.4826 * median(&mut d)?))
    };
    let r = track.yaw[a];
    let th: Vec<f64> = track.yaw[a..b].iter().map(|y| wrap_angle(y - r)).collect();
    let (mx, sx) = scale(&track.x[a..b])?;
    let (my, sy) = scale(&track.y[a..b])?;
    let (mt, st) = scale(&th)?;
    let lim_p = 3.5 * sx.max(sy).max(1e-3);
    let lim_t = 3.5 * st.max(0.05f64.to_radians());
    let inl: Vec<usize> = (a..b)
        .filter(|&i| {
            (track.x[i] - mx).abs() <= lim_p
                && (track.y[i] - my).abs() <= lim_p
                && (th[i - a] - mt).abs() <= lim_t
        })
        .collect();
    let n = inl.len();
    if n < min_samples.max(1) {
        return None;
    }
    let nf = n as f64;
    let x = inl.iter().map(|&i| track.x[i]).sum::<f64>() / nf;
    let y = inl.iter().map(|&i| track.y[i]).sum::<f64>() / nf;
    let t = inl.iter().map(|&i| th[i - a]).sum::<f64>() / nf;
    let var = |f: &dyn Fn(usize) -> f64, m: f64| {
        if n > 1 {
            inl.iter().map(|&i| (f(i) - m).powi(2)).sum::<f64>() / (nf - 1.0)
        } else {
            0.0
        }
    };
    let (vx, vy, vt) = (
        var(&|i| track.x[i], x),
        var(&|i| track.y[i], y),
        var(&|i| th[i - a], t),
    );
    Some(StopPose {
        pose: Pose2::new(x, y, wrap_angle(r + t)),
        samples: n,
        position_sd: (vx + vy).sqrt(),
        var_mean: [vx / nf, vy / nf, vt / nf],
    })
}

/// Averages the poses in [from, to]: the robust centre is the median, samples farther than
/// `inlier_m` from it are dropped (outliers inside the stop), the rest are averaged (yaw as a
/// circular mean). `None` if fewer than `min_samples` remain.
pub fn average_pose(
    track: &PoseTrack,
    from: i64,
    to: i64,
    inlier_m: f64,
    min_samples: usize,
) -> Option<StopPose> {
    let a = lower_bound(&track.t_ns, from);
    let b = lower_bound(&track.t_ns, to.saturating_add(1));
    if b <= a {
        return None;
    }
    let mx = median(&mut track.x[a..b].to_vec())?;
    let my = median(&mut track.y[a..b].to_vec())?;
    let (mut n, mut sx, mut sy, mut ss, mut sc) = (0usize, 0.0, 0.0, 0.0, 0.0);
    for i in a..b {
        if (track.x[i] - mx).hypot(track.y[i] - my) <= inlier_m {
            n += 1;
            sx += track.x[i];
            sy += track.y[i];
            ss += track.yaw[i].sin();
            sc += track.yaw[i].cos();
        }
    }
    if n < min_samples.max(1) {
        return None;
    }
    let (x, y) = (sx / n as f64, sy / n as f64);
    let mut var = 0.0;
    for i in a..b {
        let d2 = (track.x[i] - x).powi(2) + (track.y[i] - y).powi(2);
        if d2.sqrt() <= inlier_m {
            var += d2;
        }
    }
    let position_sd = if n > 1 {
        (var / (n - 1) as f64).sqrt()
    } else {
        0.0
    };
    Some(StopPose {
        pose: Pose2::new(x, y, wrap_angle(ss.atan2(sc))),
        samples: n,
        position_sd,
        var_mean: {
            let v = position_sd.powi(2) / (2.0 * n as f64);
            [v, v, 0.0]
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_of_quaternions() {
        let h = 0.7f64;
        assert!(
            (yaw_from_quaternion(0.0, 0.0, (h / 2.0).sin(), (h / 2.0).cos()) - h).abs() < 1e-15
        );
        assert!(yaw_from_quaternion(0.0, 0.0, 0.0, 1.0).abs() < 1e-15);
        // 180° about z.
        assert!(
            (yaw_from_quaternion(0.0, 0.0, 1.0, 0.0).abs() - std::f64::consts::PI).abs() < 1e-12
        );
    }

    fn still(n: usize) -> PoseTrack {
        PoseTrack {
            t_ns: (0..n as i64).map(|i| i * 100_000_000).collect(),
            x: (0..n)
                .map(|i| 1.0 + 0.001 * ((i % 3) as f64 - 1.0))
                .collect(),
            y: vec![2.0; n],
            yaw: (0..n)
                .map(|i| if i % 2 == 0 { 3.1 } else { -3.1 })
                .collect(),
        }
    }

    #[test]
    fn outlier_inside_a_stop_is_rejected_and_average_is_robust() {
        let mut t = still(30);
        t.x[10] += 0.5;
        let keep = reject_outliers(&t, 5, 0.1, 1.5);
        assert!(!keep[10]);
        assert_eq!(keep.iter().filter(|k| !**k).count(), 1);
        let p = average_pose(&t, 0, 3_000_000_000, 0.05, 5).unwrap();
        assert_eq!(p.samples, 29);
        assert!((p.pose.x - 1.0).abs() < 1e-3 && (p.pose.y - 2.0).abs() < 1e-12);
        // Circular mean of ±3.1 is π, not 0.
        assert!(p.pose.theta.abs() > 3.1);
    }

    #[test]
    fn moving_robot_is_not_an_outlier() {
        let n = 100;
        let t = PoseTrack {
            t_ns: (0..n as i64).map(|i| i * 100_000_000).collect(),
            x: (0..n).map(|i| 0.02 * i as f64).collect(),
            y: vec![0.0; n],
            yaw: vec![0.0; n],
        };
        assert!(reject_outliers(&t, 5, 0.1, 1.5).iter().all(|k| *k));
    }
}
