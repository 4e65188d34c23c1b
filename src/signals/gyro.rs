//! Gyro yaw rate: bias pooled over standstill windows, and heading by integration over the
//! message timestamps.

use super::{lower_bound, GyroTrack};
use serde::Serialize;

/// Gyro bias pooled over all accepted standstill windows.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct BiasEstimate {
    /// Mean rate at standstill, rad/s; subtract it from every sample.
    pub bias: f64,
    /// Standard error of the bias, rad/s (per-sample sd / √n).
    pub std_error: f64,
    /// Per-sample noise sd at standstill, rad/s.
    pub noise_sd: f64,
    pub samples: usize,
    pub windows_used: usize,
    /// Windows rejected because the gyro saw the robot being turned (e.g. by hand).
    pub windows_rejected: usize,
}

/// Integral of (rate − bias) over [from, to] by the trapezoid rule on the message stamps,
/// with the rate linearly interpolated at the window ends.
pub fn integrate(g: &GyroTrack, bias: f64, from: i64, to: i64) -> f64 {
    if g.t_ns.len() < 2 || to <= from {
        return 0.0;
    }
    let at = |t: i64| -> f64 { interpolate(g, t) - bias };
    let a = lower_bound(&g.t_ns, from);
    let b = lower_bound(&g.t_ns, to);
    let mut sum = 0.0;
    let mut prev_t = from;
    let mut prev_v = at(from);
    for i in a..b {
        let t = g.t_ns[i];
        if t <= from {
            continue;
        }
        let v = g.rate[i] - bias;
        sum += 0.5 * (prev_v + v) * (t - prev_t) as f64 * 1e-9;
        prev_t = t;
        prev_v = v;
    }
    let v = at(to);
    sum += 0.5 * (prev_v + v) * (to - prev_t) as f64 * 1e-9;
    sum
}

/// Linear interpolation of the rate at `t` (clamped at the ends).
pub fn interpolate(g: &GyroTrack, t: i64) -> f64 {
    let i = lower_bound(&g.t_ns, t);
    if i == 0 {
        return g.rate[0];
    }
    if i >= g.t_ns.len() {
        return *g.rate.last().unwrap();
    }
    let (t0, t1) = (g.t_ns[i - 1], g.t_ns[i]);
    let f = if t1 > t0 {
        (t - t0) as f64 / (t1 - t0) as f64
    } else {
        0.0
    };
    g.rate[i - 1] + f * (g.rate[i] - g.rate[i - 1])
}

/// Sample gaps longer than this do not count towards a standstill window's turn.
const MAX_BIAS_GAP_NS: i64 = 1_000_000_000;

/// Pools the gyro rate over standstill windows (where the wheels did not move). A window in
/// which the integrated rate exceeds `max_turn_rad` (the robot was turned by hand, or lifted)
/// is rejected. Returns `None` if no samples remain.
pub fn estimate_bias(
    g: &GyroTrack,
    windows: &[(i64, i64)],
    max_turn_rad: f64,
) -> Option<BiasEstimate> {
    let (mut n, mut sum, mut sum2) = (0usize, 0.0, 0.0);
    let (mut used, mut rejected) = (0, 0);
    for &(a, b) in windows {
        let i = lower_bound(&g.t_ns, a);
        let j = lower_bound(&g.t_ns, b);
        if j <= i + 1 {
            continue;
        }
        // Turn within the window from its own samples; a data gap (e.g. between pooled
        // recordings) contributes nothing instead of a rate extrapolated across it.
        let turn: f64 = (i + 1..j)
            .filter(|&k| g.t_ns[k] - g.t_ns[k - 1] <= MAX_BIAS_GAP_NS)
            .map(|k| 0.5 * (g.rate[k] + g.rate[k - 1]) * (g.t_ns[k] - g.t_ns[k - 1]) as f64 * 1e-9)
            .sum();
        if turn.abs() > max_turn_rad {
            rejected += 1;
            continue;
        }
        used += 1;
        for &r in &g.rate[i..j] {
            n += 1;
            sum += r;
            sum2 += r * r;
        }
    }
    if n < 2 {
        return None;
    }
    let mean = sum / n as f64;
    let var = ((sum2 - n as f64 * mean * mean) / (n as f64 - 1.0)).max(0.0);
    Some(BiasEstimate {
        bias: mean,
        std_error: (var / n as f64).sqrt(),
        noise_sd: var.sqrt(),
        samples: n,
        windows_used: used,
        windows_rejected: rejected,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn track(rate: impl Fn(f64) -> f64, hz: f64, secs: f64) -> GyroTrack {
        let n = (hz * secs) as usize + 1;
        let t_ns: Vec<i64> = (0..n).map(|i| (i as f64 / hz * 1e9) as i64).collect();
        let rate = t_ns.iter().map(|&t| rate(t as f64 * 1e-9)).collect();
        GyroTrack { t_ns, rate }
    }

    #[test]
    fn integrates_a_linear_rate_exactly() {
        // rate = 0.2 t → ∫_1^3 = 0.1 (9 − 1) = 0.8; trapezoid is exact for linear rates.
        let g = track(|t| 0.2 * t, 100.0, 5.0);
        let v = integrate(&g, 0.0, 1_000_000_000, 3_000_000_000);
        assert!((v - 0.8).abs() < 1e-12, "{v}");
        // Window ends between samples are interpolated.
        let v = integrate(&g, 0.0, 1_005_000_000, 2_995_000_000);
        let want = 0.1 * (2.995f64.powi(2) - 1.005f64.powi(2));
        assert!((v - want).abs() < 1e-12);
        // Bias removal.
        let v = integrate(&g, 0.1, 1_000_000_000, 3_000_000_000);
        assert!((v - 0.6).abs() < 1e-12);
    }

    #[test]
    fn bias_pools_windows_and_rejects_hand_turns() {
        let g = track(
            |t| {
                if (10.0..12.0).contains(&t) {
                    0.5
                } else {
                    0.001
                }
            },
            100.0,
            20.0,
        );
        let w = [
            (0, 5_000_000_000),
            (9_000_000_000, 13_000_000_000),
            (15_000_000_000, 19_000_000_000),
        ];
        let b = estimate_bias(&g, &w, 0.05).unwrap();
        assert_eq!(b.windows_used, 2);
        assert_eq!(b.windows_rejected, 1);
        assert!((b.bias - 0.001).abs() < 1e-12);
    }
}
