//! The measure step of `calibrate`: one pass over the conditioned signals that finds the
//! runs and stops (segmentation), pools the gyro bias over the standstills, measures every
//! run (stop poses, odometry, gyro turns, spot-turn legs), checks the gyro's scale against
//! the ground truth, measures the straight legs and builds the trajectory method's intervals.
//! Everything the estimators read is in [`Measurements`]; nothing after this step goes back
//! to the signals.

use super::measure::{
    bias_windows, mean_design_along, measure_legs, measure_run, replay, sensitivity_along,
    LegMeasure, RunMeasure, Signals,
};
use super::pipeline::{Options, TrajectoryReference};
use crate::diagnosis::{warn, Code, Diagnosis};
use crate::model::covariance::Cov3;
use crate::model::{Pose2, WheelParams};
use crate::segment::{segment_with, RunKind, Segmentation, Witnesses};
use crate::signals::gyro::{estimate_bias, BiasEstimate};
use crate::signals::intervals::{build, IntervalOptions, IntervalSet};
use crate::signals::WheelTrack;
use serde::Serialize;

/// The largest gyro scale-factor error taken for a scale error and corrected (a MEMS gyro is
/// off by 0.1–1 %, a poor one a few %); beyond it the gyro is at fault (sign, axis, config).
pub const MAX_GYRO_SCALE_ERROR: f64 = 0.05;

/// Spot-turn legs the heading method needs before it takes E_b from the legs (and the gyro
/// scale check before it measures the scale on legs rather than whole runs).
pub const MIN_TURN_LEGS: usize = 6;

/// What one pass over the signals measured.
#[derive(Clone, Debug)]
pub struct Measurements<'s> {
    /// The recorded wheel angles. The methods replay their increments through the odometry
    /// model (eq. 8, eq. 9) with the parameters they test ([`Measurements::replay_end`]);
    /// they never read the other signals.
    pub wheels: &'s WheelTrack,
    /// Whether the recording has ground truth.
    pub has_truth: bool,
    pub segmentation: Segmentation,
    /// One measurement per run of `segmentation.runs` (gyro turns corrected by the gyro
    /// scale when `gyro_scale.applied`).
    pub runs: Vec<RunMeasure>,
    /// Straight legs of the calibration runs with ground truth at both ends.
    pub legs: Vec<LegMeasure>,
    pub gyro_bias: Option<BiasEstimate>,
    pub gyro_scale: Option<GyroScale>,
    /// Whether the gyro was found at fault against the ground truth (`gyro-contradicts-ground-
    /// truth`, `gyro-scale-implausible`): the runs are measured without it and the gyro method
    /// is not run.
    pub gyro_excluded: bool,
    /// The trajectory method's intervals (when [`Options::trajectory`] asks for them).
    pub trajectory: TrajectoryInput,
    /// Diagnoses of the measure step, in the order they were found.
    pub warnings: Vec<Diagnosis>,
}

/// The trajectory method's input as measured.
#[derive(Clone, Debug)]
pub enum TrajectoryInput {
    /// Not asked for ([`Options::trajectory`] is `None`).
    NotRequested,
    /// No moving reference to build intervals from; the diagnosis message says why.
    Unavailable(&'static str),
    /// Intervals from a moving reference track.
    Intervals {
        set: IntervalSet,
        /// "reference" or "ground truth".
        source: &'static str,
        options: IntervalOptions,
    },
}

/// The gyro's scale-factor error s (it reports (1 + s) × the true rate), measured from the
/// heading change of every calibration run seen by both the gyro and the ground truth.
#[derive(Clone, Debug, Serialize)]
pub struct GyroScale {
    pub scale_error: f64,
    /// Standard error of `scale_error`.
    pub sd: f64,
    pub ci95: [f64; 2],
    /// Spot-turn legs (or whole runs, when fewer than 6 legs have ground truth on both sides)
    /// the scale was measured from.
    pub turns_used: usize,
    /// Whether the gyro turns were divided by 1 + s before the heading method (when s is
    /// beyond 3 standard errors and 3·10⁻⁴).
    pub applied: bool,
}

impl Measurements<'_> {
    /// End pose of wheel samples i0..=i1 replayed with `params` from the origin.
    pub fn replay_end(&self, params: &WheelParams, i0: usize, i1: usize) -> Pose2 {
        replay(self.wheels, params, i0, i1, Pose2::ORIGIN, |_, _| {})
    }

    /// (A_r, A_l) of eq. 9 along the recorded increments of samples i0..=i1.
    pub fn sensitivity(&self, params: &WheelParams, i0: usize, i1: usize) -> (Cov3, Cov3) {
        sensitivity_along(self.wheels, params, i0, i1)
    }

    /// The straight-leg fit's design along samples i0..=i1
    /// ([`super::measure::mean_design_along`]).
    pub fn mean_design(&self, params: &WheelParams, i0: usize, i1: usize) -> [[f64; 2]; 3] {
        mean_design_along(self.wheels, params, i0, i1)
    }

    /// Indices of the runs of `kind` whose final error is measured (ground truth at both
    /// ends).
    pub fn runs_with_error(&self, kind: RunKind) -> Vec<usize> {
        (0..self.segmentation.runs.len())
            .filter(|&i| self.segmentation.runs[i].kind == kind && self.runs[i].error().is_some())
            .collect()
    }
}

/// The measure step: segmentation, gyro bias, runs, gyro scale, legs and intervals.
pub fn measure<'s>(s: &'s Signals, opt: &Options) -> Measurements<'s> {
    let mut warnings = Vec::new();
    let seg = segmentation(s, opt, &mut warnings);
    let gyro_bias = gyro_bias(s, &seg, &mut warnings);
    role_warnings(s, &mut warnings);
    let measure_runs = |s: &Signals| -> Vec<RunMeasure> {
        let m = |r| measure_run(s, &seg, r, &opt.belief, gyro_bias.as_ref());
        seg.runs.iter().map(m).collect()
    };
    let mut runs = measure_runs(s);
    let mut gyro_scale = None;
    let verdict = turn_arbitration(&seg, &runs, &mut warnings);
    let mut gyro_excluded = verdict == Culprit::Gyro;
    if verdict == Culprit::None {
        let bias_se = gyro_bias.as_ref().map_or(0.0, |b| b.std_error);
        gyro_scale = gyro_scale_check(&seg, &mut runs, bias_se, opt.level, &mut warnings);
        gyro_excluded = gyro_scale
            .as_ref()
            .is_some_and(|g| g.scale_error.abs() > MAX_GYRO_SCALE_ERROR);
    }
    if gyro_excluded {
        // The gyro is at fault and ground truth is there: the runs are measured without it,
        // so the heading method takes its headings from the ground truth.
        let without = Signals {
            gyro: None,
            ..s.clone()
        };
        runs = measure_runs(&without);
    }
    truth_at_stops(s, &seg, &runs, &mut warnings);
    swap_and_sign_checks(&seg, &runs, &mut warnings);
    let legs = measure_legs(s, &seg);
    Measurements {
        wheels: &s.wheels,
        has_truth: s.truth.is_some(),
        segmentation: seg,
        runs,
        legs,
        gyro_bias,
        gyro_scale,
        gyro_excluded,
        trajectory: trajectory_input(s, opt.trajectory.as_ref()),
        warnings,
    }
}

/// Runs and stops, with the config's exclusions applied, and the diagnoses about them.
fn segmentation(s: &Signals, opt: &Options, warnings: &mut Vec<Diagnosis>) -> Segmentation {
    let wit = Witnesses {
        gyro: s.gyro.as_ref(),
        truth: s.truth.as_ref(),
    };
    let mut seg = segment_with(&s.wheels, wit, &opt.belief, &opt.segment);
    if !opt.exclude.is_empty() {
        let before = seg.runs.len();
        seg.runs.retain(|r| {
            !opt.exclude
                .iter()
                .any(|&(a, b)| r.start_ns < b && r.end_ns > a)
        });
        if seg.runs.len() < before {
            warnings.push(warn(
                Code::RunsExcluded,
                format!("{} run(s) excluded by the config", before - seg.runs.len()),
            ));
        }
    }
    for (i, r) in seg.runs.iter().enumerate() {
        if r.kind == RunKind::Partial {
            warnings.push(warn(
                Code::PartialRun,
                format!(
                    "run {i} is partial ({}); left out of the estimates",
                    r.missing.as_deref().unwrap_or("incomplete")
                ),
            ));
        }
    }
    if !seg.hand_moves.is_empty() {
        warnings.push(warn(
            Code::HandMove,
            format!(
                "{} hand repositioning(s) found at stops (wheels still, robot moved); poses are measured on each side of them",
                seg.hand_moves.len()
            ),
        ));
    }
    if seg.runs.is_empty() {
        warnings.push(warn(Code::NoRuns, format!(
            "no runs found: the wheels never moved faster than {} m/s for a leg ({} wheel samples); check the encoder topic and unit",
            opt.segment.min_speed_mps,
            s.wheels.len()
        )));
    }
    seg
}

/// The gyro bias pooled over every standstill.
fn gyro_bias(
    s: &Signals,
    seg: &Segmentation,
    warnings: &mut Vec<Diagnosis>,
) -> Option<BiasEstimate> {
    let gyro_bias = s.gyro.as_ref().and_then(|g| {
        let b = estimate_bias(g, &bias_windows(&seg.still_parts()), 2f64.to_radians());
        if b.is_none() {
            warnings.push(warn(
                Code::GyroBiasUnestimated,
                "gyro bias not estimated: no standstill of at least 1 s with gyro data",
            ));
        }
        b
    });
    if let Some(b) = &gyro_bias {
        if b.windows_rejected > 0 {
            warnings.push(warn(Code::GyroBiasWindowsRejected, format!(
                "{} standstill window(s) left out of the gyro bias: the gyro turned more than 2° while the wheels were still, or its mean rate was off the other standstills' beyond its noise (robot moved by hand?)",
                b.windows_rejected
            )));
        }
    }
    gyro_bias
}

/// Diagnoses of a missing gyro or ground truth.
fn role_warnings(s: &Signals, warnings: &mut Vec<Diagnosis>) {
    if s.gyro.is_none() {
        warnings.push(warn(
            Code::NoGyro,
            "no gyro: the heading method uses the ground-truth heading instead",
        ));
    }
    if s.truth.is_none() {
        warnings.push(warn(Code::NoGroundTruth, "no ground truth: UMBmark, k_r/k_l and verification need an external pose reference (STARGAZER, motion capture); only the gyro heading method can run"));
    }
}

/// Calibration runs without ground truth at a stop (dropouts).
fn truth_at_stops(
    s: &Signals,
    seg: &Segmentation,
    runs: &[RunMeasure],
    warnings: &mut Vec<Diagnosis>,
) {
    for (i, (r, m)) in seg.runs.iter().zip(runs).enumerate() {
        if r.is_calibration_run()
            && s.truth.is_some()
            && (m.truth_start.is_none() || m.truth_end.is_none())
        {
            warnings.push(warn(Code::TruthMissingAtStop, format!(
                "run {i} ({}) has no ground truth at its {} stop (dropout?); it is left out of position-based estimates",
                r.kind.label(),
                if m.truth_start.is_none() { "start" } else { "end" }
            )));
        }
    }
}

/// Measures the gyro's scale-factor error against the ground truth over the calibration runs
/// and, when it is significant, divides every gyro turn (runs and spot-turn legs) by 1 + s:
/// the heading method takes E_b from gyro turns, so an uncorrected scale error of s would
/// bias E_b by about −s.
fn gyro_scale_check(
    seg: &Segmentation,
    m: &mut [RunMeasure],
    bias_se: f64,
    level: f64,
    warnings: &mut Vec<Diagnosis>,
) -> Option<GyroScale> {
    use crate::estimate::heading::gyro_scale_error;
    let (pairs, what) = turn_pairs(seg, m);
    let iv = gyro_scale_error(&pairs, bias_se, level).ok()?;
    if iv.estimate.abs() > MAX_GYRO_SCALE_ERROR {
        warnings.push(warn(
            Code::GyroScaleImplausible,
            format!(
                "the gyro reads {:+.1} % off the ground truth's turns over {} {what} (95 % CI [{:+.1}, {:+.1}] %), beyond the ±{:.0} % a gyro's scale factor can be off: not corrected; the gyro is at fault (its sign or axis, or the config's [gyro] rate/axis, /tf_static base_link → IMU) and is left out: the heading method uses the ground truth's headings, the gyro method is not run",
                100.0 * iv.estimate,
                pairs.len(),
                100.0 * iv.lo,
                100.0 * iv.hi,
                100.0 * MAX_GYRO_SCALE_ERROR
            ),
        ));
    }
    let applied = iv.estimate.abs() > 3.0 * iv.sd
        && iv.estimate.abs() > 3e-4
        && iv.estimate.abs() <= MAX_GYRO_SCALE_ERROR;
    if applied {
        let f = 1.0 + iv.estimate;
        for mm in m.iter_mut() {
            mm.gyro_turn = mm.gyro_turn.map(|g| g / f);
            for t in &mut mm.turn_legs {
                let l = &mut t.leg;
                l.heading_error_rad = (l.heading_error_rad + l.turning_rad) / f - l.turning_rad;
            }
        }
        warnings.push(warn(
            Code::GyroScaleCorrected,
            format!(
                "the gyro reads {:+.2} % off the ground truth's turns over {} {what} (95 % CI [{:+.2}, {:+.2}] %); gyro turns were divided by {:.5} before the heading method",
                100.0 * iv.estimate,
                pairs.len(),
                100.0 * iv.lo,
                100.0 * iv.hi,
                f
            ),
        ));
    }
    Some(GyroScale {
        scale_error: iv.estimate,
        sd: iv.sd,
        ci95: [iv.lo, iv.hi],
        turns_used: pairs.len(),
        applied,
    })
}

/// Which sensor the ground truth's turns contradict (see [`turn_arbitration`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Culprit {
    None,
    Gyro,
    Wheels,
}

/// Ground truth against wheels against gyro over the spot turns of 20–150° with ground truth
/// on both sides (a half turn's wrapped heading change cannot tell a sign; at least 3 turns).
/// When at least two thirds have the ground truth's turn within 30 % of the wheels' and at most
/// a third the gyro's, the gyro is at fault (`gyro-contradicts-ground-truth`, not the wheels);
/// when at most a third agree with the wheels, the wheels (or their config) are: opposite turns
/// give `wheels-swapped`, others `geometry-mismatch`, whatever the gyro says (its axis may have
/// been found from those wheels).
fn turn_arbitration(
    seg: &Segmentation,
    m: &[RunMeasure],
    warnings: &mut Vec<Diagnosis>,
) -> Culprit {
    use crate::model::odometry::wrap_angle;
    let calib = seg
        .runs
        .iter()
        .zip(m)
        .filter(|(r, _)| r.is_calibration_run());
    let turns: Vec<(f64, f64, f64)> = calib
        .flat_map(|(_, mm)| mm.turn_legs.iter())
        .filter_map(|t| {
            let wheels = t.leg.turning_rad;
            let size = wheels.abs().to_degrees();
            let gyro = t.leg.heading_error_rad + wheels;
            ((20.0..=150.0).contains(&size)).then_some((wheels, gyro, t.truth_turn_rad?))
        })
        .collect();
    let n = turns.len();
    let near = |a: f64, b: f64, w: f64| wrap_angle(a - b).abs() <= 0.3 * w.abs();
    let count = |f: &dyn Fn(&(f64, f64, f64)) -> bool| turns.iter().filter(|x| f(x)).count();
    let wheels_ok = count(&|(w, _, t)| near(*t, *w, *w));
    let gyro_ok = count(&|(w, g, t)| near(*t, *g, *w));
    let opposite = count(&|(w, _, t)| near(*t, -*w, *w));
    if n < 3 {
        return Culprit::None;
    }
    let median = |f: &dyn Fn(&(f64, f64, f64)) -> f64| {
        let mut v: Vec<f64> = turns.iter().map(f).collect();
        v.sort_by(f64::total_cmp);
        v[n / 2]
    };
    if 3 * wheels_ok <= n {
        let (code, what) = if 3 * opposite >= 2 * n {
            (Code::WheelsSwapped, "turned the other way: left and right wheels are swapped or one encoder's sign is inverted; fix [encoder] left/right (or negate) in the config")
        } else {
            (
                Code::GeometryMismatch,
                "disagree by more than 30 %: wheel diameter, wheelbase or encoder units look wrong",
            )
        };
        warnings.push(warn(code, format!(
            "over {n} spot turns the ground truth's turn agrees with the wheels' in only {wheels_ok} (within 30 %): the ground truth turned {:+.2} times the wheels (median), so the encoders {what}; the gyro's scale is not checked",
            median(&|(w, _, t)| wrap_angle(*t) / w)
        )));
        return Culprit::Wheels;
    }
    if 3 * wheels_ok < 2 * n || 3 * gyro_ok > n {
        return Culprit::None;
    }
    warnings.push(warn(
        Code::GyroContradictsGroundTruth,
        format!(
            "over {n} spot turns the ground truth's turn agrees with the wheels' in {wheels_ok} (within 30 %) and with the gyro's in {gyro_ok}: the gyro turned {:+.2} times the wheels (median), so the gyro is at fault, not the wheels: its sign or axis, or the config's [gyro] rate/axis, /tf_static base_link → IMU. The gyro is left out: the heading method uses the ground truth's headings, the gyro method is not run",
            median(&|(w, g, _)| g / w)
        ),
    ));
    Culprit::Gyro
}

/// Gyro and ground-truth turns of the calibration runs: the spot-turn legs with ground truth
/// on both sides (their stops lie inside the runs, away from the hand moves between runs)
/// when there are enough, else whole runs; and which of the two it is.
fn turn_pairs(
    seg: &Segmentation,
    m: &[RunMeasure],
) -> (Vec<crate::estimate::heading::TurnPair>, &'static str) {
    use crate::estimate::heading::TurnPair;
    use crate::model::odometry::wrap_angle;
    let calib = || {
        seg.runs
            .iter()
            .zip(m.iter())
            .filter(|(r, _)| r.is_calibration_run())
            .map(|(_, mm)| mm)
    };
    let legs: Vec<TurnPair> = calib()
        .flat_map(|mm| mm.turn_legs.iter())
        .filter_map(|t| {
            Some(TurnPair {
                gyro_rad: t.leg.heading_error_rad + t.leg.turning_rad,
                truth_rad: t.truth_turn_rad?,
                duration_s: t.leg.duration_s,
            })
        })
        .collect();
    if legs.len() >= MIN_TURN_LEGS {
        return (legs, "spot turns");
    }
    let runs: Vec<TurnPair> = calib()
        .filter_map(|mm| {
            let g = mm.gyro_turn?;
            let t = mm.truth_relative()?;
            Some(TurnPair {
                gyro_rad: g,
                truth_rad: g + wrap_angle(t.theta - g),
                duration_s: mm.duration_s,
            })
        })
        .collect();
    (runs, "runs")
}

/// Left/right swap and sign errors: a closed polygon that the wheels say turned one way
/// while the gyro (or ground truth) says the other way.
fn swap_and_sign_checks(seg: &Segmentation, m: &[RunMeasure], warnings: &mut Vec<Diagnosis>) {
    for (i, (r, mm)) in seg.runs.iter().zip(m).enumerate() {
        if !r.kind.is_closed_polygon() && r.kind != RunKind::BackAndForth {
            continue;
        }
        let Some(g) = mm.gyro_turn else { continue };
        let odo = mm.odo_end.theta;
        if odo.abs() > 1.0 && g * odo < 0.0 {
            warnings.push(warn(Code::WheelsSwapped, format!(
                "run {i} ({}): the encoders say the robot turned {:.0}° but the gyro says {:.0}°: left and right wheels are swapped, both encoders count backwards, or the gyro is mounted the other way up: swap the wheels' fields in [encoder] (`left` ↔ `right`, or `left_topic` ↔ `right_topic`), set `left_sign = -1` and `right_sign = -1` for encoders that count backwards, or fix the IMU's mounting (/tf_static or [gyro] axis)",
                r.kind.label(),
                odo.to_degrees(),
                g.to_degrees()
            )));
        } else if odo.abs() > 1.0 && (g / odo - 1.0).abs() > 0.3 {
            warnings.push(warn(Code::GeometryMismatch, format!(
                "run {i} ({}): encoders turned {:.0}°, gyro {:.0}°: wheel diameter, wheelbase or encoder units look wrong",
                r.kind.label(),
                odo.to_degrees(),
                g.to_degrees()
            )));
        }
    }
}

/// The trajectory method's intervals: from the recording's moving reference (`[reference]`),
/// or else from its ground truth when that is a moving track.
fn trajectory_input(s: &Signals, asked: Option<&TrajectoryReference>) -> TrajectoryInput {
    let Some(asked) = asked else {
        return TrajectoryInput::NotRequested;
    };
    let (track, source, options) = match (&s.reference, asked, &s.truth) {
        (Some(r), TrajectoryReference::Reference(io), _) => (r, "reference", *io),
        (None, TrajectoryReference::Reference(_), _) => {
            return TrajectoryInput::Unavailable(
                "trajectory method not estimated: the [reference] topic gave no poses",
            )
        }
        (_, TrajectoryReference::GroundTruth, Some(t)) => (t, "ground truth", Default::default()),
        _ => {
            return TrajectoryInput::Unavailable("trajectory method not estimated: no moving pose reference (name one in the config: [reference] topic = \"/your/pose\")")
        }
    };
    TrajectoryInput::Intervals {
        set: build(&s.wheels, track, &options),
        source,
        options,
    }
}
