//! The verify step of `calibrate`: every closed run replayed with the wheels each method's
//! parameter file makes the controller drive (corrected wheels times E_s) against its ground
//! truth, t-tests between the methods' final errors, the agreement of the
//! methods' E_b and E_d, and the track advice from the estimated constants. It reads the
//! measurements and the estimates only.

use super::measure::RunMeasure;
use super::measurements::Measurements;
use super::methods::trajectory::TrajectoryEstimate;
use super::methods::{calibration_track, Estimates, MethodEstimate};
use super::pipeline::{run_label, Options};
use crate::design::{design_rule_side, leg_error, LegError};
use crate::estimate::uncertainty::normal_quantile;
use crate::model::execute::NoiseConstants;
use crate::model::{ErrorFactors, WheelParams};
use crate::stats::{spss_ttest, SpssTTest};
use serde::Serialize;

/// Final position error of every method on one run.
#[derive(Clone, Debug, Serialize)]
pub struct VerificationRow {
    pub run: usize,
    pub kind: &'static str,
    pub label: String,
    /// True if the run was used to estimate E_b/E_d (in-sample).
    pub used_for_calibration: bool,
    pub nominal_m: f64,
    pub umbmark_m: Option<f64>,
    pub heading_m: Option<f64>,
}

/// The wheels each verification column replays with: the belief, and each method's corrected
/// wheels times the distance scale E_s (1 when E_s was not measured), i.e. what
/// diff_drive_controller drives with the `--ros2-control` file.
#[derive(Clone, Debug, Serialize)]
pub struct VerificationWheels {
    pub nominal: WheelParams,
    pub umbmark: Option<WheelParams>,
    pub heading: Option<WheelParams>,
    pub e_s_applied: f64,
}

/// A t-test between two methods' verification errors.
#[derive(Clone, Debug, Serialize)]
pub struct Comparison {
    pub a: &'static str,
    pub b: &'static str,
    pub runs: usize,
    pub in_sample: bool,
    pub mean_a_m: f64,
    pub mean_b_m: f64,
    pub test: SpssTTest,
}

/// Track design from the estimated constants.
#[derive(Clone, Debug, Serialize)]
pub struct TrackAdvice {
    pub legs: Vec<LegError>,
    /// Smallest side with relative size ρ ≥ 0.9 (math.md §5.2).
    pub side_for_90_percent_m: Option<f64>,
}

/// What the verify step found.
#[derive(Clone, Debug, Default)]
pub struct Verification {
    pub rows: Vec<VerificationRow>,
    /// The wheels the rows replay with (None when the estimate step did not run).
    pub wheels: Option<VerificationWheels>,
    pub comparisons: Vec<Comparison>,
    pub track: Option<TrackAdvice>,
    /// Pairwise agreement of the methods (computed when the trajectory method was asked for).
    pub agreement: Vec<Agreement>,
}

/// Verifies the estimates on the measured runs.
pub fn verify(m: &Measurements, e: &Estimates, opt: &Options) -> Verification {
    // Verify what the controller will drive: the corrected wheels times E_s, as
    // `--ros2-control` writes them (wheel_radius and wheel_separation carry E_s).
    let e_s = e.scale.as_ref().map_or(1.0, |s| s.e_s);
    let wheels = VerificationWheels {
        nominal: opt.belief,
        umbmark: e.umbmark.as_ref().map(|u| u.params.scaled(e_s)),
        heading: e.heading.as_ref().map(|h| h.params.scaled(e_s)),
        e_s_applied: e_s,
    };
    let rows = replay_rows(m, &wheels);
    let comparisons = compare(&rows);
    let agreement = match m.trajectory {
        super::measurements::TrajectoryInput::Intervals { .. } => agreement(
            e.trajectory.as_ref(),
            e.heading.as_ref(),
            e.umbmark.as_ref(),
        ),
        _ => Vec::new(),
    };
    Verification {
        rows,
        wheels: Some(wheels),
        comparisons,
        track: track_advice(e, opt),
        agreement,
    }
}

/// Final position error of a replay with `params` against ground truth, in the start frame.
fn replay_error(m: &Measurements, run: &RunMeasure, params: &WheelParams) -> Option<f64> {
    let t = run.truth_relative()?;
    let end = m.replay_end(params, run.i0, run.i1);
    Some((t.x - end.x).hypot(t.y - end.y))
}

/// One row per closed run with ground truth: its final error with the belief and with each
/// method's wheels.
fn replay_rows(m: &Measurements, wheels: &VerificationWheels) -> Vec<VerificationRow> {
    let seg = &m.segmentation;
    let track = calibration_track(seg);
    let mut rows = Vec::new();
    let mut ordinal = std::collections::HashMap::new();
    for (i, (r, mm)) in seg.runs.iter().zip(&m.runs).enumerate() {
        let n = ordinal.entry(r.kind.label()).or_insert(0usize);
        *n += 1;
        if !r.kind.is_closed_polygon() {
            continue;
        }
        let Some(nominal) = replay_error(m, mm, &wheels.nominal) else {
            continue;
        };
        rows.push(VerificationRow {
            run: i,
            kind: r.kind.label(),
            label: run_label(r.kind, *n, r.side_m),
            used_for_calibration: track.contains(&i),
            nominal_m: nominal,
            umbmark_m: wheels.umbmark.and_then(|p| replay_error(m, mm, &p)),
            heading_m: wheels.heading.and_then(|p| replay_error(m, mm, &p)),
        });
    }
    rows
}

/// t-tests between the methods' final errors on the held-out runs (all runs when fewer than
/// two were held out).
fn compare(rows: &[VerificationRow]) -> Vec<Comparison> {
    let held_out: Vec<&VerificationRow> = rows.iter().filter(|r| !r.used_for_calibration).collect();
    let (set, in_sample): (Vec<&VerificationRow>, bool) = if held_out.len() >= 2 {
        (held_out, false)
    } else {
        (rows.iter().collect(), true)
    };
    let col = |f: &dyn Fn(&VerificationRow) -> Option<f64>| -> Option<Vec<f64>> {
        set.iter().map(|r| f(r)).collect()
    };
    let nominal = col(&|r| Some(r.nominal_m));
    let um = col(&|r| r.umbmark_m);
    let hd = col(&|r| r.heading_m);
    let mut comps = Vec::new();
    let mut add =
        |a: &'static str, va: &Option<Vec<f64>>, b: &'static str, vb: &Option<Vec<f64>>| {
            if let (Some(x), Some(y)) = (va, vb) {
                if let Ok(t) = spss_ttest(x, y, 0.05) {
                    comps.push(Comparison {
                        a,
                        b,
                        runs: x.len(),
                        in_sample,
                        mean_a_m: crate::stats::mean(x),
                        mean_b_m: crate::stats::mean(y),
                        test: t,
                    });
                }
            }
        };
    add("heading", &hd, "nominal", &nominal);
    add("umbmark", &um, "nominal", &nominal);
    add("heading", &hd, "umbmark", &um);
    comps
}

/// Per-leg error budget and the design rule from the heading method's E_b, E_d and k.
fn track_advice(e: &Estimates, opt: &Options) -> Option<TrackAdvice> {
    let (h, n) = (e.heading.as_ref()?, e.nonsystematic.as_ref()?);
    let f = ErrorFactors {
        e_b: h.e_b,
        e_d: h.e_d,
    };
    let k = NoiseConstants {
        k_r: n.k_r,
        k_l: n.k_l,
    };
    Some(TrackAdvice {
        legs: [0.5, 1.0, 2.0, 3.0, 4.0, 8.0]
            .iter()
            .map(|&l| leg_error(l, f, k, opt.geometry.wheelbase_m))
            .collect(),
        side_for_90_percent_m: design_rule_side(0.9, f, k),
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
pub fn agreement(
    trajectory: Option<&TrajectoryEstimate>,
    heading: Option<&MethodEstimate>,
    umbmark: Option<&MethodEstimate>,
) -> Vec<Agreement> {
    let mut list: Vec<Row> = Vec::new();
    if let Some(t) = trajectory {
        list.push(("trajectory", t.e_b, t.e_b_ci95, t.e_d, t.e_d_ci95));
    }
    let mut add = |name: &'static str, m: Option<&MethodEstimate>| {
        if let Some(m) = m {
            list.push((name, m.e_b, m.e_b_ci95, m.e_d, m.e_d_ci95));
        }
    };
    add("heading", heading);
    add("umbmark", umbmark);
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
