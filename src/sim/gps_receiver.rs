//! A GPS receiver's own filtering, applied to the fixes a free drive simulated
//! ([`super::free_drive::FreeDrive::gps`]): real receivers publish the output of a
//! constant-velocity filter, not the raw solution, and publish it late. Modelled as a
//! fading-memory (critically damped α–β) filter per axis with time constant `smoothing_s`
//! (α = 1 − λ², β = (1 − λ)², λ = exp(−Δt/τ)), its error thereby smoothed and lagging the
//! antenna's accelerations, and a fix stamped t carrying the filter's position at
//! t − `latency_s` (linear between filter outputs). Used by the GPS study to check E_s
//! against such receivers.

use super::free_drive::FreeDrive;
use crate::model::geodesy::{EnuFrame, Geodetic};

/// How the receiver filters and delays its fixes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReceiverFilter {
    /// The published position is the filter's at the stamp minus this, s.
    pub latency_s: f64,
    /// Time constant of the fading-memory filter, s (0: no filter).
    pub smoothing_s: f64,
}

/// The α–β filter's positions at the fix times `t` (s) for measurements `z` (one axis).
fn fading_memory(t: &[f64], z: &[f64], tau: f64) -> Vec<f64> {
    if tau <= 0.0 || z.is_empty() {
        return z.to_vec();
    }
    let (mut p, mut v) = (z[0], 0.0);
    let mut out = Vec::with_capacity(z.len());
    out.push(p);
    for k in 1..z.len() {
        let dt = (t[k] - t[k - 1]).max(1e-6);
        let lambda = (-dt / tau).exp();
        let (alpha, beta) = (1.0 - lambda * lambda, (1.0 - lambda).powi(2));
        p += v * dt;
        let r = z[k] - p;
        p += alpha * r;
        v += beta * r / dt;
        out.push(p);
    }
    out
}

/// `y` at time `at` from samples (t, y), linear between them, held at the ends.
fn at_time(t: &[f64], y: &[f64], at: f64) -> f64 {
    let i = t.partition_point(|&s| s <= at);
    if i == 0 {
        return y[0];
    }
    if i == t.len() {
        return y[t.len() - 1];
    }
    let w = (at - t[i - 1]) / (t[i] - t[i - 1]);
    y[i - 1] + w * (y[i] - y[i - 1])
}

/// What a receiver with `f` publishes on one axis for the raw solutions `z` at the fix times
/// `t` (s, increasing): the fading-memory filter's position at each t − latency.
pub fn filter_axis(t: &[f64], z: &[f64], f: &ReceiverFilter) -> Vec<f64> {
    if z.is_empty() {
        return Vec::new();
    }
    let p = fading_memory(t, z, f.smoothing_s);
    t.iter().map(|&s| at_time(t, &p, s - f.latency_s)).collect()
}

/// Replaces the drive's fixes by what a receiver with `f` publishes (same stamps, same
/// covariance fields; latitude and longitude filtered and delayed). Fixes without a fix or
/// with non-finite coordinates are left as they are and not fed to the filter.
pub fn apply(d: &mut FreeDrive, f: &ReceiverFilter) {
    let Some(spec) = d.spec.gps else {
        return;
    };
    let frame = EnuFrame::new(Geodetic::new(
        spec.origin[0],
        spec.origin[1],
        spec.origin[2],
    ));
    let good: Vec<usize> = (0..d.gps.len())
        .filter(|&i| {
            let s = &d.gps[i];
            s.status >= 0 && Geodetic::new(s.lat_deg, s.lon_deg, s.alt_m).is_valid()
        })
        .collect();
    if good.len() < 2 {
        return;
    }
    let t: Vec<f64> = good
        .iter()
        .map(|&i| d.gps[i].stamp_ns as f64 * 1e-9)
        .collect();
    let enu: Vec<[f64; 3]> = good
        .iter()
        .map(|&i| {
            let s = &d.gps[i];
            frame.enu(&Geodetic::new(s.lat_deg, s.lon_deg, s.alt_m))
        })
        .collect();
    let axis = |k: usize| -> Vec<f64> {
        let z: Vec<f64> = enu.iter().map(|p| p[k]).collect();
        filter_axis(&t, &z, f)
    };
    let (east, north) = (axis(0), axis(1));
    for (j, &i) in good.iter().enumerate() {
        let p = [east[j], north[j], enu[j][2]];
        let g = frame.geodetic(p);
        d.gps[i].lat_deg = g.lat_deg;
        d.gps[i].lon_deg = g.lon_deg;
        d.gps[i].alt_m = g.alt_m;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_filter_follows_constant_velocity_without_lag_and_smooths_noise() {
        // Constant velocity 1.2 m/s sampled at 5 Hz: a critically damped α–β filter tracks a
        // ramp with no steady-state error.
        let t: Vec<f64> = (0..500).map(|k| 0.2 * k as f64).collect();
        let z: Vec<f64> = t.iter().map(|s| 3.0 + 1.2 * s).collect();
        let p = fading_memory(&t, &z, 2.0);
        assert!((p[499] - z[499]).abs() < 1e-6, "{} vs {}", p[499], z[499]);
        // Alternating ±1 m noise about 0 is attenuated by the filter.
        let n: Vec<f64> = (0..500)
            .map(|k| if k % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        let q = fading_memory(&t, &n, 2.0);
        assert!(q[400..].iter().all(|v| v.abs() < 0.2), "{:?}", &q[400..410]);
        // No filter: the measurements themselves.
        assert_eq!(fading_memory(&t, &n, 0.0), n);
    }

    #[test]
    fn latency_reads_the_filter_earlier() {
        let t = [0.0, 1.0, 2.0, 3.0];
        let y = [0.0, 10.0, 20.0, 30.0];
        assert_eq!(at_time(&t, &y, 2.5), 25.0);
        assert_eq!(at_time(&t, &y, -1.0), 0.0);
        assert_eq!(at_time(&t, &y, 9.0), 30.0);
    }
}
