//! The trajectory method in the pipeline: intervals (measured from a recording's moving
//! reference, or read from a tuple file) → [`crate::estimate::trajectory::calibrate`] → the
//! report's `methods.trajectory`.

use crate::calibrate::measurements::{Measurements, TrajectoryInput};
use crate::diagnosis::{warn, Code, Diagnosis};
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

/// `methods.trajectory` in the JSON report (the serialised keys: `e_b`, `e_d`, `e_b_ci95`,
/// `e_d_ci95` as every method has, and the physical parameters); the rest is for the text
/// report, the scene and the agreement check.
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
    /// E_b, E_d intervals from the covariance (delta method, normal quantile).
    pub e_b_ci95: [f64; 2],
    pub e_d_ci95: [f64; 2],
    pub ci95: Ci95,
    /// Order r_left, r_right, wheelbase, sensor_x, sensor_y, sensor_theta.
    pub covariance: [[f64; 6]; 6],
    pub intervals_used: usize,
    pub intervals_rejected: usize,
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

/// Why the trajectory method gave no estimate from the intervals of `input` (a topic or a
/// tuple file).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("trajectory method ({input}): {err}")]
pub struct TrajectoryError {
    pub input: String,
    pub err: crate::estimate::EstimateError,
}

/// Calibrates from intervals; the error says why not.
pub fn estimate(
    iv: &[Interval],
    g: &Geometry,
    source: &str,
) -> Result<TrajectoryEstimate, TrajectoryError> {
    let o = Options::default();
    let fit = calibrate(iv, &o).map_err(|err| TrajectoryError {
        input: source.to_string(),
        err,
    })?;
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

/// The trajectory method on the measured intervals (None, with a diagnosis, when there are
/// none or the fit fails; None without one when it was not asked for).
pub fn estimate_measured(
    m: &Measurements,
    opt: &crate::calibrate::pipeline::Options,
    warnings: &mut Vec<Diagnosis>,
) -> Option<TrajectoryEstimate> {
    let (set, source, io) = match &m.trajectory {
        TrajectoryInput::NotRequested => return None,
        TrajectoryInput::Unavailable(why) => {
            warnings.push(warn(Code::TrajectoryUnestimated, *why));
            return None;
        }
        TrajectoryInput::Intervals {
            set,
            source,
            options,
        } => (set, *source, options),
    };
    match estimate(&set.intervals, &opt.geometry, source) {
        Ok(mut t) => {
            t.source = format!(
                "{source}: {} intervals of ≥ {} s ({} stops, {} hand moves, {} gaps left out)",
                set.intervals.len(),
                io.length_s,
                set.stops,
                set.hand_moves,
                set.gaps
            );
            t.spans_ns = set.spans_ns.clone();
            t.chain_starts_ns = set.chain_starts_ns();
            t.on_ground_truth = source == "ground truth";
            Some(t)
        }
        Err(e) => {
            warnings.push(warn(
                Code::TrajectoryUnestimated,
                format!(
                    "trajectory method not estimated from the {source} ({} intervals): {e}",
                    set.intervals.len()
                ),
            ));
            None
        }
    }
}
