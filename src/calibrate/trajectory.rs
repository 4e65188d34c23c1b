//! The trajectory method in the pipeline: intervals (from a recording's reference track or a
//! tuple file) → [`crate::estimate::trajectory::calibrate`] → the report's
//! `methods.trajectory`, plus the agreement check against the heading method and UMBmark.

use super::pipeline::{Calibration, MethodEstimate};
use crate::estimate::trajectory::{calibrate, factors, residual, Fit, Interval, Options};
use crate::estimate::uncertainty::normal_quantile;
use crate::model::{Geometry, WheelParams};
use serde::Serialize;

/// 95 % intervals of the six parameters (JSON `ci95`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Ci95 {
    pub r_left_m: [f64; 2],
    pub r_right_m: [f64; 2],
    pub wheelbase_m: [f64; 2],
    pub sensor_x_m: [f64; 2],
    pub sensor_y_m: [f64; 2],
    pub sensor_theta_rad: [f64; 2],
}

/// `methods.trajectory` in the JSON report (exactly these keys); the rest is for the text
/// report and the agreement check.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TrajectoryEstimate {
    pub r_left_m: f64,
    pub r_right_m: f64,
    pub wheelbase_m: f64,
    pub sensor_x_m: f64,
    pub sensor_y_m: f64,
    pub sensor_theta_rad: f64,
    pub e_b: f64,
    pub e_d: f64,
    pub ci95: Ci95,
    /// Order r_left, r_right, wheelbase, sensor_x, sensor_y, sensor_theta.
    pub covariance: [[f64; 6]; 6],
    pub intervals_used: usize,
    pub intervals_rejected: usize,
    #[serde(skip)]
    pub e_b_ci95: [f64; 2],
    #[serde(skip)]
    pub e_d_ci95: [f64; 2],
    #[serde(skip)]
    pub fit: Fit,
    /// Where the intervals came from (a topic or a tuple file).
    #[serde(skip)]
    pub source: String,
    /// Residual (x, y, θ) of every input interval at the final parameters (sensor frame, m,
    /// m, rad), inliers and rejected alike; [`Fit::inlier`] says which.
    #[serde(skip)]
    pub residuals: Vec<[f64; 3]>,
    /// (start, end) of every input interval, ns: recording time, or from 0 by the
    /// intervals' durations for a tuple file.
    #[serde(skip)]
    pub spans_ns: Vec<(i64, i64)>,
    /// Starts (ns) of the chains of intervals the wheel odometry can be integrated over
    /// without a break (the first, and after each hand move or gap).
    #[serde(skip)]
    pub chain_starts_ns: Vec<i64>,
    /// The intervals came from the ground truth track (not a separate `[reference]`).
    #[serde(skip)]
    pub on_ground_truth: bool,
}

impl TrajectoryEstimate {
    pub fn wheels(&self) -> WheelParams {
        self.fit.params.wheels()
    }
}

/// Calibrates from intervals; the error says why not.
pub fn estimate(iv: &[Interval], g: &Geometry, source: &str) -> Result<TrajectoryEstimate, String> {
    let o = Options::default();
    let fit = calibrate(iv, &o).map_err(|e| format!("trajectory method ({source}): {e}"))?;
    let (f, sd) = factors(&fit.params, &fit.covariance, g);
    let z = normal_quantile(0.5 + o.level / 2.0);
    let p = fit.params;
    let residuals = iv.iter().map(|i| residual(&p, i)).collect();
    let mut t_ns = 0i64;
    let spans_ns = iv
        .iter()
        .map(|i| {
            let a = t_ns;
            t_ns += (i.t * 1e9).round() as i64;
            (a, t_ns)
        })
        .collect();
    Ok(TrajectoryEstimate {
        r_left_m: p.r_left,
        r_right_m: p.r_right,
        wheelbase_m: p.wheelbase,
        sensor_x_m: p.sensor_x,
        sensor_y_m: p.sensor_y,
        sensor_theta_rad: p.sensor_theta,
        e_b: f.e_b,
        e_d: f.e_d,
        ci95: Ci95 {
            r_left_m: fit.ci[0],
            r_right_m: fit.ci[1],
            wheelbase_m: fit.ci[2],
            sensor_x_m: fit.ci[3],
            sensor_y_m: fit.ci[4],
            sensor_theta_rad: fit.ci[5],
        },
        covariance: fit.covariance,
        intervals_used: fit.intervals_used,
        intervals_rejected: fit.intervals_rejected,
        e_b_ci95: [f.e_b - z * sd[0], f.e_b + z * sd[0]],
        e_d_ci95: [f.e_d - z * sd[1], f.e_d + z * sd[1]],
        fit,
        source: source.to_string(),
        residuals,
        spans_ns,
        chain_starts_ns: vec![0],
        on_ground_truth: false,
    })
}

/// One pairwise comparison of E_b or E_d between two methods.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Agreement {
    pub a: &'static str,
    pub b: &'static str,
    pub quantity: &'static str,
    pub difference: f64,
    /// 95 % limit of the difference: 1.96·√(sd_a² + sd_b²), sds from the 95 % intervals.
    pub limit: f64,
    pub agree: bool,
}

fn sd_of(ci: [f64; 2]) -> f64 {
    (ci[1] - ci[0]) / (2.0 * normal_quantile(0.975))
}

/// (method, E_b, its 95 % CI, E_d, its 95 % CI).
type Row = (&'static str, f64, [f64; 2], f64, [f64; 2]);

/// Pairwise agreement of E_b and E_d between the methods that produced an estimate (the
/// difference within its 95 % limit, independent estimates assumed).
pub fn agreement(c: &Calibration) -> Vec<Agreement> {
    let mut list: Vec<Row> = Vec::new();
    if let Some(t) = &c.trajectory {
        list.push(("trajectory", t.e_b, t.e_b_ci95, t.e_d, t.e_d_ci95));
    }
    let mut add = |name: &'static str, m: &Option<MethodEstimate>| {
        if let Some(m) = m {
            list.push((name, m.e_b, m.e_b_ci95, m.e_d, m.e_d_ci95));
        }
    };
    add("heading", &c.heading);
    add("umbmark", &c.umbmark);
    let z = normal_quantile(0.975);
    let mut out = Vec::new();
    for i in 0..list.len() {
        for j in i + 1..list.len() {
            let (a, b) = (&list[i], &list[j]);
            for (q, va, ca, vb, cb) in [("e_b", a.1, a.2, b.1, b.2), ("e_d", a.3, a.4, b.3, b.4)] {
                let (sa, sb) = (sd_of(ca), sd_of(cb));
                if !(sa.is_finite() && sb.is_finite()) {
                    continue;
                }
                let limit = z * (sa * sa + sb * sb).sqrt();
                let difference = va - vb;
                out.push(Agreement {
                    a: a.0,
                    b: b.0,
                    quantity: q,
                    difference,
                    limit,
                    agree: difference.abs() <= limit,
                });
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sd_from_interval() {
        let z = normal_quantile(0.975);
        assert!((sd_of([1.0 - 2.0 * z, 1.0 + 2.0 * z]) - 2.0).abs() < 1e-12);
    }
}
