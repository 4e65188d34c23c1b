//! Builds the format-neutral [`Scene`] (for Rerun, plots and trajectory files) from a
//! calibration: ground truth, per-run replays with each parameter set started at the
//! measured start pose, run markers with final errors and eq. 9 ellipses, legs, and time
//! series (wheel speeds, gyro rate, heading error).

use super::measure::{replay, sensitivity_along, Signals};
use super::pipeline::{run_label, Calibration};
use crate::model::{Pose2, WheelParams};
use crate::output::{LegSpan, MethodEnd, RunMarker, Scene, Series, Trajectory};
use crate::signals::lower_bound;

/// Parameter sets to replay: (method name, wheel parameters).
pub fn methods(c: &Calibration, belief: &WheelParams) -> Vec<(&'static str, WheelParams)> {
    let mut m = vec![("nominal", *belief)];
    if let Some(u) = &c.umbmark {
        m.push(("umbmark", u.params));
    }
    if let Some(h) = &c.heading {
        m.push(("heading", h.params));
    }
    if let Some(t) = &c.trajectory {
        m.push((
            "trajectory",
            WheelParams {
                r_right: t.r_right_m,
                r_left: t.r_left_m,
                wheelbase: t.wheelbase_m,
            },
        ));
    }
    m
}

/// The moving pose reference of the trajectory method, as recorded (sensor frame, mounting
/// unknown), when it is not the ground truth itself.
fn reference_trajectory(s: &Signals) -> Option<Trajectory> {
    let r = s.reference.as_ref()?;
    if s.truth
        .as_ref()
        .is_some_and(|t| t.t_ns == r.t_ns && t.x == r.x)
    {
        return None;
    }
    Some(Trajectory {
        method: "reference".into(),
        t_ns: r.t_ns.clone(),
        x: r.x.clone(),
        y: r.y.clone(),
        yaw: r.yaw.clone(),
        run: vec![-1; r.len()],
        leg: vec![-1; r.len()],
    })
}

/// Run and leg index of every wheel sample (−1 outside).
fn run_leg_ids(c: &Calibration, n: usize) -> (Vec<i64>, Vec<i64>) {
    let mut run = vec![-1i64; n];
    let mut leg = vec![-1i64; n];
    for (ri, r) in c.segmentation.runs.iter().enumerate() {
        for (li, l) in r.legs.iter().enumerate() {
            for i in l.i0..=l.i1.min(n.saturating_sub(1)) {
                run[i] = ri as i64;
                leg[i] = li as i64;
            }
        }
        if let (Some(f), Some(l)) = (r.legs.first(), r.legs.last()) {
            for v in run.iter_mut().take(l.i1 + 1).skip(f.i0) {
                *v = ri as i64;
            }
        }
    }
    (run, leg)
}

/// The trajectory of one parameter set: every run replayed from its measured start pose.
pub fn method_trajectory(
    c: &Calibration,
    s: &Signals,
    name: &str,
    params: &WheelParams,
) -> Trajectory {
    let w = &s.wheels;
    let mut t = Trajectory {
        method: name.to_string(),
        ..Default::default()
    };
    let (_, legs) = run_leg_ids(c, w.len());
    for (ri, m) in c.measures.iter().enumerate() {
        let start = m.truth_start.map(|p| p.pose).unwrap_or(Pose2::ORIGIN);
        replay(w, params, m.i0, m.i1, start, |i, p| {
            t.t_ns.push(w.t_ns[i]);
            t.x.push(p.x);
            t.y.push(p.y);
            t.yaw.push(p.theta);
            t.run.push(ri as i64);
            t.leg.push(legs[i]);
        });
    }
    t
}

/// The ground-truth trajectory, with run/leg ids from the wheel samples' time spans.
pub fn truth_trajectory(c: &Calibration, s: &Signals) -> Option<Trajectory> {
    let g = s.truth.as_ref()?;
    let mut t = Trajectory {
        method: "ground_truth".into(),
        t_ns: g.t_ns.clone(),
        x: g.x.clone(),
        y: g.y.clone(),
        yaw: g.yaw.clone(),
        run: vec![-1; g.len()],
        leg: vec![-1; g.len()],
    };
    for (ri, r) in c.segmentation.runs.iter().enumerate() {
        for (li, l) in r.legs.iter().enumerate() {
            let a = lower_bound(&g.t_ns, l.start_ns);
            let b = lower_bound(&g.t_ns, l.end_ns);
            for i in a..b {
                t.run[i] = ri as i64;
                t.leg[i] = li as i64;
            }
        }
    }
    Some(t)
}

/// Builds the scene with the calibration's own parameter sets (nominal, UMBmark, heading).
pub fn build(c: &Calibration, s: &Signals, belief: &WheelParams, recording: &str) -> Scene {
    build_with(c, s, belief, &methods(c, belief), recording)
}

/// Builds the scene replaying the given parameter sets.
pub fn build_with(
    c: &Calibration,
    s: &Signals,
    belief: &WheelParams,
    ms: &[(&'static str, WheelParams)],
    recording: &str,
) -> Scene {
    let mut scene = Scene {
        recording: recording.to_string(),
        ..Default::default()
    };
    if let Some(t) = truth_trajectory(c, s) {
        scene.trajectories.push(t);
    }
    if let Some(t) = reference_trajectory(s) {
        scene.trajectories.push(t);
    }
    for (name, p) in ms {
        scene.trajectories.push(method_trajectory(c, s, name, p));
    }
    let cov_params = c.heading.as_ref().map(|h| h.params).unwrap_or(*belief);
    let mut ordinal = std::collections::HashMap::new();
    for (ri, (r, m)) in c.segmentation.runs.iter().zip(&c.measures).enumerate() {
        let n = ordinal.entry(r.kind).or_insert(0usize);
        *n += 1;
        let start = m.truth_start.map(|p| p.pose).unwrap_or(Pose2::ORIGIN);
        let end_truth = m.truth_end.map(|p| p.pose);
        let ends = ms
            .iter()
            .map(|(name, p)| {
                let end = replay(&s.wheels, p, m.i0, m.i1, start, |_, _| {});
                MethodEnd {
                    method: name.to_string(),
                    end,
                    error_m: end_truth.map(|e| (e.x - end.x).hypot(e.y - end.y)),
                }
            })
            .collect();
        let covariance_xy = c.nonsystematic.as_ref().map(|k| {
            let (a_r, a_l) = sensitivity_along(&s.wheels, &cov_params, m.i0, m.i1);
            let p = a_r * k.k_r + a_l * k.k_l;
            let (sn, cs) = start.theta.sin_cos();
            let (xx, xy, yy) = (p[(0, 0)], p[(0, 1)], p[(1, 1)]);
            // Rotate the start-frame covariance into the world frame.
            let wxx = cs * cs * xx - 2.0 * sn * cs * xy + sn * sn * yy;
            let wyy = sn * sn * xx + 2.0 * sn * cs * xy + cs * cs * yy;
            let wxy = sn * cs * (xx - yy) + (cs * cs - sn * sn) * xy;
            [[wxx, wxy], [wxy, wyy]]
        });
        scene.runs.push(RunMarker {
            id: ri,
            kind: r.kind.label().into(),
            label: run_label(r.kind, *n, r.side_m),
            start_ns: r.start_ns,
            end_ns: r.end_ns,
            start,
            end_truth,
            ends,
            covariance_xy,
        });
        for (li, l) in r.legs.iter().enumerate() {
            scene.legs.push(LegSpan {
                run: ri,
                index: li,
                kind: match l.kind {
                    crate::segment::LegKind::Straight => "straight",
                    crate::segment::LegKind::SpotTurn => "spot_turn",
                    crate::segment::LegKind::Other => "other",
                }
                .into(),
                start_ns: l.start_ns,
                end_ns: l.end_ns,
            });
        }
        if r.kind == crate::segment::RunKind::BackAndForth {
            if let Some(e) = m.error() {
                scene.back_and_forth_errors.push(e);
            }
        }
    }
    scene.series = series(c, s, belief);
    let t0 = s.wheels.t_ns.first().copied().unwrap_or(0);
    scene.warnings = c.warnings.iter().map(|w| (t0, w.to_string())).collect();
    scene
}

/// Wheel speeds, gyro rate and the heading error (gyro − nominal odometry) within runs.
fn series(c: &Calibration, s: &Signals, belief: &WheelParams) -> Vec<Series> {
    let w = &s.wheels;
    let mut left = Series {
        name: "wheels/left_speed_mps".into(),
        ..Default::default()
    };
    let mut right = Series {
        name: "wheels/right_speed_mps".into(),
        ..Default::default()
    };
    for i in 1..w.len() {
        let dt = (w.t_ns[i] - w.t_ns[i - 1]) as f64 * 1e-9;
        if dt <= 0.0 {
            continue;
        }
        left.t_ns.push(w.t_ns[i]);
        left.v
            .push(belief.r_left * (w.left_rad[i] - w.left_rad[i - 1]) / dt);
        right.t_ns.push(w.t_ns[i]);
        right
            .v
            .push(belief.r_right * (w.right_rad[i] - w.right_rad[i - 1]) / dt);
    }
    let mut out = vec![left, right];
    if let Some(g) = &s.gyro {
        let bias = c.gyro_bias.as_ref().map(|b| b.bias).unwrap_or(0.0);
        out.push(Series {
            name: "gyro/rate_radps".into(),
            t_ns: g.t_ns.clone(),
            v: g.rate.iter().map(|r| r - bias).collect(),
        });
        let mut he = Series {
            name: "heading_error/nominal_deg".into(),
            ..Default::default()
        };
        for m in &c.measures {
            let (mut prev, mut g_turn) = (w.t_ns[m.i0], 0.0);
            replay(w, belief, m.i0, m.i1, Pose2::ORIGIN, |i, p| {
                if i % 5 == 0 || i == m.i1 {
                    g_turn += crate::signals::gyro::integrate(g, bias, prev, w.t_ns[i]);
                    prev = w.t_ns[i];
                    he.t_ns.push(w.t_ns[i]);
                    he.v.push((g_turn - p.theta).to_degrees());
                }
            });
        }
        out.push(he);
    }
    out
}
