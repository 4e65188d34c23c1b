//! The gyro method in the pipeline: calibration from ordinary driving with wheels and a gyro,
//! no runs and no ground truth needed. The driving between standstills is cut into intervals
//! (at the standstills, and long stretches at their calmest instants), each interval's wheel
//! rotations and bias-free gyro heading change go to [`crate::estimate::gyro::fit`], and the
//! result becomes `methods.gyro` in the report (with `slip` when the wheels' yaw rate and the
//! gyro's disagree by far more than a geometry error, or depend on the turn rate).
//!
//! The gyro is the scale: a gyro scale-factor error s enters E_b one to one (E_b comes out as
//! E_b·(1 + s)). Where ground-truth turns measured it (the pipeline's gyro scale check), the
//! gyro is corrected by it and its standard error goes into the E_b interval; without ground
//! truth the report says that the interval does not contain it.

use super::measure::Signals;
use super::measurements::GyroScale;
use super::methods::legs::ScaleEstimate;
use super::pipeline::Options;
use crate::diagnosis::{warn, Code, Diagnosis};
use crate::estimate::gyro::{self, GyroError, GyroFit, GyroInterval, RateCurve, ResidualModel};
use crate::model::WheelParams;
use crate::segment::Segmentation;
use crate::signals::gyro::{integrate, BiasEstimate};
use crate::signals::{largest_gap_s, lower_bound, GyroTrack, WheelTrack};
use serde::Serialize;

/// Target length of the intervals the calibration is fitted on, s: stretches of driving
/// between standstills longer than 1.5× this are split. Shorter recordings get shorter
/// intervals (down to [`MIN_INTERVAL_S`]) so that there are about [`TARGET_INTERVALS`].
pub const INTERVAL_S: f64 = 10.0;
pub const MIN_INTERVAL_S: f64 = 2.0;
pub const TARGET_INTERVALS: f64 = 40.0;

/// Length of the short intervals the turn-rate curve is made from, s.
pub const RATE_INTERVAL_S: f64 = 1.0;

/// An interval is left out when the gyro (or the wheels) has a gap longer than this inside it.
const MAX_GAP_S: f64 = 0.25;

/// Intervals turning slower than this (rad/s) carry little on the wheelbase and are left out
/// of the turn-rate curve.
const MIN_TURN_RATE: f64 = 0.05;

/// A turn-rate dependence of the effective wheelbase is reported when it changes by more
/// than this fraction over the rates driven.
const MIN_SLIP_CHANGE: f64 = 0.02;

/// A wheelbase factor this far from 1 is no geometry error: the wheels slip (skid-steer).
const SLIP_FACTOR: f64 = 0.25;

/// `methods.gyro` in the JSON report.
#[derive(Clone, Debug, Serialize)]
pub struct GyroEstimate {
    /// Wheelbase factor relative to the belief at the distance scale `e_s_assumed` (what the
    /// gyro sees is E_b/E_s).
    pub e_b: f64,
    pub e_d: f64,
    pub e_b_ci95: [f64; 2],
    pub e_d_ci95: [f64; 2],
    /// Distance scale the parameters use: 1, or E_s from straight legs against ground truth
    /// or from GPS (`scale.source`).
    pub e_s_assumed: f64,
    pub intervals_used: usize,
    /// Intervals left out: outliers of the fit and intervals with a data gap.
    pub intervals_rejected: usize,
    /// Stretches where the robot was handled (hand moves in stops, stretches where the gyro
    /// turned faster than the wheels allow: turned, lifted or carried), left out of every
    /// interval, and their total time, s.
    pub handling_excluded: usize,
    pub handling_excluded_s: f64,
    /// How the intervals were made, in words (including what they do not contain).
    pub uncertainty: String,
    /// The residuals against their model.
    pub residual_check: ResidualCheck,
    /// The corrected wheel parameters (belief with the estimate applied).
    #[serde(skip)]
    pub params: WheelParams,
    #[serde(skip)]
    pub fit: GyroFit,
    /// (start, end) ns of every interval given to the fit, in order (`fit.inlier` says which
    /// were used).
    #[serde(skip)]
    pub spans_ns: Vec<(i64, i64)>,
    /// The effective wheelbase by turn rate, when it applies (top-level `slip` in the JSON).
    #[serde(skip)]
    pub slip: Option<Slip>,
    /// Median speed and turn rate while moving (for the controller's covariances).
    #[serde(skip)]
    pub driving: DrivingStats,
}

/// The residuals against the model they were weighted by.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct ResidualCheck {
    /// Gyro white-noise density from the standstills, rad/s/√Hz.
    pub gyro_noise_density: f64,
    /// The standstill bias removed (the measure step's,
    /// [`crate::signals::gyro::estimate_bias`]), rad/s.
    pub gyro_bias: f64,
    /// Its standard error, rad/s (with the windows' extra scatter when the bias wanders).
    pub gyro_bias_se: f64,
    /// Standstill windows used and left out (not still).
    pub bias_windows_used: usize,
    pub bias_windows_rejected: usize,
    /// Heading variance per metre of wheel travel beyond the gyro's noise (floor slip), rad²/m.
    pub slip_var_per_m: f64,
    /// k = κ·b², m (eq. 10 with k_r = k_l).
    pub k_equal_m: f64,
    /// Share of used intervals beyond 1.96 model sd (≈ 0.05 when the model holds).
    pub beyond_1_96: f64,
    /// Mean squared normalised residual where the gyro's noise dominates and where the floor's
    /// does (both ≈ 1 when the split is right).
    pub z2_gyro_dominated: f64,
    pub z2_travel_dominated: f64,
    /// Correlation between the gyro's and the wheels' heading changes.
    pub correlation: f64,
}

/// Top-level `slip` in the JSON: the effective wheelbase by turn rate.
#[derive(Clone, Debug, Serialize)]
pub struct Slip {
    pub effective_wheelbase_by_turn_rate: Vec<RatePoint>,
    /// The best single wheel_separation_multiplier for the driven mix (the gyro method's).
    pub best_multiplier: f64,
    /// Slope of the effective wheelbase against the turn rate, m per rad/s, with its 95 % CI.
    pub slope_m_per_radps: f64,
    pub slope_ci95: [f64; 2],
    /// Probability of the bins' spread if the wheelbase did not depend on the turn rate.
    pub p_value: f64,
    /// Why it is reported: "far-from-geometry", "turn-rate-dependent" or both.
    pub reasons: Vec<&'static str>,
}

#[derive(Clone, Copy, Debug, Serialize)]
pub struct RatePoint {
    pub turn_rate_radps: f64,
    pub wheelbase_m: f64,
    pub ci95: [f64; 2],
    pub intervals: usize,
}

/// Typical motion while driving.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct DrivingStats {
    /// Median |v| over the moving intervals, m/s.
    pub speed_mps: f64,
    /// Median |ω| over the moving intervals, rad/s.
    pub turn_rate_radps: f64,
    /// Median wheel sample period, s.
    pub wheel_period_s: f64,
}

/// Wheel angles at `t` (linear interpolation, clamped).
fn wheels_at(w: &WheelTrack, t: i64) -> (f64, f64) {
    let i = lower_bound(&w.t_ns, t);
    if i == 0 {
        return (w.right_rad[0], w.left_rad[0]);
    }
    if i >= w.t_ns.len() {
        let k = w.t_ns.len() - 1;
        return (w.right_rad[k], w.left_rad[k]);
    }
    let (t0, t1) = (w.t_ns[i - 1], w.t_ns[i]);
    let f = if t1 > t0 {
        (t - t0) as f64 / (t1 - t0) as f64
    } else {
        0.0
    };
    (
        w.right_rad[i - 1] + f * (w.right_rad[i] - w.right_rad[i - 1]),
        w.left_rad[i - 1] + f * (w.left_rad[i] - w.left_rad[i - 1]),
    )
}

/// Each interval reaches this far into the standstills on either side, ns (at most half of
/// the standstill): a stop's detected edge can lie in the last few centimetres of motion,
/// where a clock offset between the gyro and the wheels would cost heading.
const STOP_PAD_NS: i64 = 300_000_000;

/// Where the robot was handled (turned, lifted, pushed or carried by hand), left out of
/// every interval: the segmentation's hand moves in stops and the stretches where the gyro
/// turned faster than the wheels allow ([`crate::segment::handled_stretches`]: a hand move
/// the stops do not show, a carried stretch whose wheels spin), merged, (start, end) ns.
#[derive(Clone, Debug, Default)]
pub struct Handling {
    pub spans: Vec<(i64, i64)>,
}

impl Handling {
    fn new(
        w: &WheelTrack,
        g: &GyroTrack,
        seg: &Segmentation,
        belief: &WheelParams,
        bias: &BiasEstimate,
    ) -> Handling {
        let mut spans: Vec<(i64, i64)> = seg
            .hand_moves
            .iter()
            .map(|h| (h.start_ns, h.end_ns))
            .chain(crate::segment::handled_stretches(
                w,
                g,
                belief,
                bias.bias,
                bias.noise_sd,
            ))
            .collect();
        spans.sort_unstable();
        let mut merged: Vec<(i64, i64)> = Vec::new();
        for (a, b) in spans {
            match merged.last_mut() {
                Some(last) if a <= last.1 => last.1 = last.1.max(b),
                _ => merged.push((a, b)),
            }
        }
        Handling { spans: merged }
    }

    /// Total time handled, s.
    fn seconds(&self) -> f64 {
        (self.spans.iter()).fold(0.0, |acc, s| acc + (s.1 - s.0) as f64 * 1e-9)
    }
}

/// The stretches of driving between standstills, (start, end) ns, reaching into the
/// standstills by [`STOP_PAD_NS`] (not into a hand move's span), with the handled spans cut
/// out.
fn moving_stretches(w: &WheelTrack, seg: &Segmentation, handled: &Handling) -> Vec<(i64, i64)> {
    let (Some(&first), Some(&last)) = (w.t_ns.first(), w.t_ns.last()) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    let mut from = first;
    for &(a, b) in &seg.stops {
        // A hand move splits the stop into its still parts: the pads reach into those only.
        let (pad_a, pad_b) = match seg.hand_move_in((a, b)) {
            Some(h) => (
                STOP_PAD_NS.min((h.start_ns - a) / 2).max(0),
                STOP_PAD_NS.min((b - h.end_ns) / 2).max(0),
            ),
            None => {
                let p = STOP_PAD_NS.min((b - a) / 2);
                (p, p)
            }
        };
        if a > from {
            out.push((from, (a + pad_a).min(last)));
        }
        from = from.max(b - pad_b);
    }
    if last > from {
        out.push((from, last));
    }
    let mut cut = Vec::with_capacity(out.len());
    for (mut a, b) in out {
        for &(h0, h1) in &handled.spans {
            if h1 <= a || h0 >= b {
                continue;
            }
            if h0 > a {
                cut.push((a, h0));
            }
            a = a.max(h1);
        }
        if b > a {
            cut.push((a, b));
        }
    }
    cut.retain(|s| s.1 - s.0 >= 200_000_000);
    cut
}

/// Cuts a stretch into pieces of about `len_s`, each cut at the wheel sample with the
/// smallest believed yaw rate within a quarter piece of the even cut (so that a clock offset
/// between gyro and wheels costs little).
fn split(w: &WheelTrack, belief: &WheelParams, (a, b): (i64, i64), len_s: f64) -> Vec<(i64, i64)> {
    let dur = (b - a) as f64 * 1e-9;
    let m = (dur / len_s).round().max(1.0) as usize;
    if m == 1 || dur < 1.5 * len_s {
        return vec![(a, b)];
    }
    let piece = (b - a) / m as i64;
    let yaw_rate = |k: usize| -> f64 {
        if k == 0 || k >= w.t_ns.len() {
            return f64::INFINITY;
        }
        let dt = (w.t_ns[k] - w.t_ns[k - 1]) as f64 * 1e-9;
        if dt <= 0.0 {
            return f64::INFINITY;
        }
        ((belief.r_right * (w.right_rad[k] - w.right_rad[k - 1])
            - belief.r_left * (w.left_rad[k] - w.left_rad[k - 1]))
            / belief.wheelbase
            / dt)
            .abs()
    };
    let mut cuts = vec![a];
    for j in 1..m {
        let even = a + j as i64 * piece;
        let lo = lower_bound(&w.t_ns, even - piece / 4);
        let hi = lower_bound(&w.t_ns, even + piece / 4);
        let best = (lo..hi)
            .filter(|&k| w.t_ns[k] > *cuts.last().unwrap_or(&a))
            .min_by(|&x, &y| yaw_rate(x).total_cmp(&yaw_rate(y)))
            .map_or(even, |k| w.t_ns[k]);
        cuts.push(best);
    }
    cuts.push(b);
    cuts.windows(2)
        .filter(|c| c[1] > c[0])
        .map(|c| (c[0], c[1]))
        .collect()
}

/// What the gyro method's intervals are cut from: the tracks, the segmentation and the
/// handled spans, the belief, and the gyro's bias (rad/s) and scale error.
#[derive(Clone, Copy)]
pub struct Driving<'a> {
    pub w: &'a WheelTrack,
    pub g: &'a GyroTrack,
    pub seg: &'a Segmentation,
    pub handled: &'a Handling,
    pub belief: &'a WheelParams,
    pub bias: f64,
    pub gyro_scale: f64,
}

/// Intervals of driving of about `len_s`, none across a handled span: (spans, intervals,
/// left out for data gaps).
pub fn intervals(d: &Driving, len_s: f64) -> (Vec<(i64, i64)>, Vec<GyroInterval>, usize) {
    let Driving {
        w,
        g,
        seg,
        handled,
        belief,
        bias,
        gyro_scale,
    } = *d;
    let (mut spans, mut out, mut gaps) = (Vec::new(), Vec::new(), 0);
    let (Some(&g0), Some(&g1)) = (g.t_ns.first(), g.t_ns.last()) else {
        return (spans, out, 0);
    };
    for st in moving_stretches(w, seg, handled) {
        for (a, b) in split(w, belief, st, len_s) {
            if a < g0 || b > g1 {
                gaps += 1;
                continue;
            }
            if largest_gap_s(&g.t_ns, a, b) > MAX_GAP_S
                || largest_gap_s(&w.t_ns, a, b) > 2.0 * MAX_GAP_S
            {
                gaps += 1;
                continue;
            }
            let (r0, l0) = wheels_at(w, a);
            let (r1, l1) = wheels_at(w, b);
            spans.push((a, b));
            out.push(GyroInterval {
                right_rad: r1 - r0,
                left_rad: l1 - l0,
                gyro_rad: integrate(g, bias, a, b) / (1.0 + gyro_scale),
                duration_s: (b - a) as f64 * 1e-9,
            });
        }
    }
    (spans, out, gaps)
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Everything the pipeline knows that the gyro method uses.
pub struct Inputs<'a> {
    pub signals: &'a Signals,
    pub segmentation: &'a Segmentation,
    pub bias: Option<&'a BiasEstimate>,
    pub gyro_scale: Option<&'a GyroScale>,
    pub scale: Option<&'a ScaleEstimate>,
}

/// The intervals' target length, s: about [`TARGET_INTERVALS`] over the driving, within
/// [`MIN_INTERVAL_S`]..[`INTERVAL_S`].
fn interval_length(w: &WheelTrack, seg: &Segmentation, handled: &Handling) -> f64 {
    let moving_s: f64 = moving_stretches(w, seg, handled)
        .iter()
        .map(|s| (s.1 - s.0) as f64 * 1e-9)
        .sum();
    (moving_s / TARGET_INTERVALS).clamp(MIN_INTERVAL_S, INTERVAL_S)
}

/// The residual model: the gyro's noise density (the standstill noise at the median sample
/// period), the bias's standard error, the encoder tick and the gyro scale's sd.
fn residual_model(
    g: &GyroTrack,
    bias: &BiasEstimate,
    opt: &Options,
    gyro_scale: Option<&GyroScale>,
) -> ResidualModel {
    let period = median(
        g.t_ns
            .windows(2)
            .map(|p| (p[1] - p[0]) as f64 * 1e-9)
            .collect(),
    );
    ResidualModel {
        gyro_density: bias.noise_sd * period.max(0.0).sqrt(),
        bias_se: bias.std_error,
        tick_rad: std::f64::consts::TAU / opt.geometry.ticks_per_rev,
        scale_sd: gyro_scale.map_or(0.0, |s| s.sd),
    }
}

/// The fit, or a diagnosis saying why not (and what to check).
fn fit_or_warn(
    iv: &[GyroInterval],
    belief: &WheelParams,
    model: &ResidualModel,
    level: f64,
    warnings: &mut Vec<Diagnosis>,
) -> Option<GyroFit> {
    let o = gyro::Options {
        level,
        ..gyro::Options::default()
    };
    match gyro::fit(iv, belief, model, &o) {
        Ok(f) => Some(f),
        Err(e) => {
            let (code, what) = match &e {
                GyroError::Unmatched { .. } => (
                    Code::GyroUnmatched,
                    "check [gyro] topic and the IMU's mounting (/tf_static base_link → its frame, [gyro] axis, or a configured [gyro] rate: the yaw axis may be x or y), or the IMU is not on this robot",
                ),
                GyroError::Opposite { .. } => (
                    Code::GyroOpposite,
                    "the IMU's mounting is declared upside down (or a configured [gyro] rate is an upside-down IMU's: set [gyro] axis = \"-z\" instead), or the wheels are swapped or one encoder's sign is inverted",
                ),
                _ => (Code::GyroMethodUnestimated, "drive curves, straight lines and turns both ways, with standstills now and then"),
            };
            warnings.push(warn(
                code,
                format!(
                    "gyro method not estimated from {} intervals of driving: {e}; {what}",
                    iv.len()
                ),
            ));
            None
        }
    }
}

/// How the intervals were made, in words: the residual model, the bias, the gyro scale (a
/// warning when no ground truth measured it) and the distance scale.
fn uncertainty_text(
    fit: &GyroFit,
    model: &ResidualModel,
    len_s: f64,
    x: &Inputs,
    warnings: &mut Vec<Diagnosis>,
) -> String {
    let e_s = x.scale.map_or(1.0, |s| s.e_s);
    let mut how = format!(
        "Wald from the weighted least squares over {} intervals of about {len_s:.0} s (residual model: gyro noise {:.1e} rad/s/√Hz × √T, floor slip {:.2e} rad²/m of wheel travel, ±½ tick quantisation at both ends) combined with the standstill bias's standard error {:.1e} rad/s",
        fit.intervals_used, model.gyro_density, fit.slip_var_per_m, model.bias_se
    );
    match x.gyro_scale {
        Some(s) => how.push_str(&format!(
            " and the gyro scale's standard error {:.1e} (measured against {} ground-truth turns{})",
            s.sd,
            s.turns_used,
            if s.applied { ", corrected" } else { ", not significant" }
        )),
        None => {
            how.push_str("; a gyro scale-factor error s enters E_b one to one (E_b comes out as E_b·(1 + s)) and is NOT in the interval: no ground truth measured it");
            warnings.push(warn(
                Code::GyroScaleUnmeasured,
                "gyro method: a gyro scale-factor error enters E_b one to one (MEMS gyros: 0.1-1 %) and no ground-truth turns measured it; the E_b interval does not contain it",
            ));
        }
    }
    match x.scale {
        Some(s) if s.source == "gps" => how.push_str(&format!(
            "; E_s = {:.5} from the GPS track (the gyro sees E_b/E_s; E_s's own interval is in `scale`)",
            s.e_s
        )),
        _ if e_s == 1.0 => how.push_str("; E_s = 1 assumed (the gyro sees E_b/E_s)"),
        _ => {}
    }
    how
}

/// The residuals against their model, with the bias.
fn residual_check(
    fit: &GyroFit,
    model: &ResidualModel,
    bias: &BiasEstimate,
    belief: &WheelParams,
) -> ResidualCheck {
    ResidualCheck {
        gyro_noise_density: model.gyro_density,
        gyro_bias: bias.bias,
        gyro_bias_se: model.bias_se,
        bias_windows_used: bias.windows_used,
        bias_windows_rejected: bias.windows_rejected,
        slip_var_per_m: fit.slip_var_per_m,
        k_equal_m: fit.slip_var_per_m * (fit.factors.e_b * belief.wheelbase).powi(2),
        beyond_1_96: fit.beyond_1_96,
        z2_gyro_dominated: fit.z2_gyro_dominated,
        z2_travel_dominated: fit.z2_travel_dominated,
        correlation: fit.correlation,
    }
}

/// The gyro method; `None` (with a diagnosis saying why) when it cannot be made.
pub fn estimate(x: &Inputs, opt: &Options, warnings: &mut Vec<Diagnosis>) -> Option<GyroEstimate> {
    let g = x.signals.gyro.as_ref()?;
    let w = &x.signals.wheels;
    if w.len() < 2 {
        return None;
    }
    let Some(pipeline_bias) = x.bias else {
        warnings.push(warn(
            Code::GyroMethodUnestimated,
            "gyro method not estimated: it needs the gyro bias from standstills (stop for a few seconds now and then while recording)",
        ));
        return None;
    };
    let bias = pipeline_bias;
    let belief = &opt.belief;
    // The gyro is on the encoders' clock already (its offset decided at extraction,
    // `super::gyro_clock`).
    let applied = x.gyro_scale.filter(|s| s.applied);
    let s_corr = applied.map_or(0.0, |s| s.scale_error);
    let handled = Handling::new(w, g, x.segmentation, belief, bias);
    let len_s = interval_length(w, x.segmentation, &handled);
    let seg = x.segmentation;
    let cut = Driving {
        w,
        g,
        seg,
        handled: &handled,
        belief,
        bias: bias.bias,
        gyro_scale: s_corr,
    };
    let (spans, iv, gaps) = intervals(&cut, len_s);
    let model = residual_model(g, bias, opt, x.gyro_scale);
    if iv.is_empty() {
        warnings.push(warn(
            Code::GyroMethodUnestimated,
            format!(
                "gyro method not estimated: no driving with gyro data between the standstills ({} wheel samples, {} stretch(es) left out for gaps)",
                w.len(),
                gaps
            ),
        ));
        return None;
    }
    let fit = fit_or_warn(&iv, belief, &model, opt.level, warnings)?;
    let params = belief.corrected(fit.factors);
    let ci = |i: &crate::estimate::Interval| [i.lo, i.hi];
    let how = uncertainty_text(&fit, &model, len_s, x, warnings);
    let check = residual_check(&fit, &model, bias, belief);
    residual_warnings(&fit, warnings);
    let driving = driving_stats(&iv, &fit, belief, w);
    let mut est = GyroEstimate {
        e_b: fit.factors.e_b,
        e_d: fit.factors.e_d,
        e_b_ci95: ci(&fit.e_b),
        e_d_ci95: ci(&fit.e_d),
        e_s_assumed: x.scale.map_or(1.0, |s| s.e_s),
        intervals_used: fit.intervals_used,
        intervals_rejected: fit.intervals_rejected + gaps,
        handling_excluded: handled.spans.len(),
        handling_excluded_s: handled.seconds(),
        uncertainty: how,
        residual_check: check,
        params,
        fit,
        spans_ns: spans,
        slip: None,
        driving,
    };
    let (_, short, _) = intervals(&cut, RATE_INTERVAL_S);
    est.slip = slip(&short, &est, belief, &model, opt, warnings);
    Some(est)
}

fn driving_stats(
    iv: &[GyroInterval],
    fit: &GyroFit,
    belief: &WheelParams,
    w: &WheelTrack,
) -> DrivingStats {
    let used = || {
        iv.iter()
            .zip(&fit.inlier)
            .filter(|(_, &u)| u)
            .map(|(i, _)| i)
    };
    DrivingStats {
        speed_mps: median(
            used()
                .map(|i| {
                    (belief.r_right * i.right_rad + belief.r_left * i.left_rad).abs()
                        / (2.0 * i.duration_s)
                })
                .collect(),
        ),
        turn_rate_radps: median(used().map(|i| i.gyro_rad.abs() / i.duration_s).collect()),
        wheel_period_s: median(
            w.t_ns
                .windows(2)
                .map(|p| (p[1] - p[0]) as f64 * 1e-9)
                .collect(),
        ),
    }
}

/// A warning when the residuals do not look like the model they were weighted by.
fn residual_warnings(fit: &GyroFit, warnings: &mut Vec<Diagnosis>) {
    let n = fit.intervals_used as f64;
    // Under the model the share beyond 1.96 sd is Binomial(n, 0.05)/n: allow 4 sd of it.
    let limit = 0.05 + 4.0 * (0.05 * 0.95 / n).sqrt();
    let split = fit.z2_gyro_dominated.max(fit.z2_travel_dominated)
        / fit
            .z2_gyro_dominated
            .min(fit.z2_travel_dominated)
            .max(1e-12);
    if fit.beyond_1_96 > limit || split > 2.5 {
        warnings.push(warn(
            Code::GyroResidualsUnexplained,
            format!(
                "gyro method: the residuals do not follow their model ({:.1} % beyond 1.96 sd, at most {:.1} % expected; mean squared normalised residual {:.2} where the gyro's noise dominates, {:.2} where the floor's does): its intervals may be too narrow (heavy-tailed slip, a gyro that drifts, or a clock offset between gyro and wheels)",
                100.0 * fit.beyond_1_96,
                100.0 * limit,
                fit.z2_gyro_dominated,
                fit.z2_travel_dominated
            ),
        ));
    }
}

/// Bins of equal count for the turn-rate curve over the short intervals that turned at all
/// (by the wheels' yaw rate at the fit's factors, as `gyro::by_turn_rate` bins): the edges
/// (rad/s), None with too few such intervals.
fn turn_rate_edges(
    short: &[GyroInterval],
    fit: &gyro::GyroFit,
    bins: usize,
    min_per_bin: usize,
) -> Option<Vec<f64>> {
    let mut rates: Vec<f64> = short
        .iter()
        .map(|i| gyro::wheel_turn_rate(i, fit))
        .filter(|r| *r >= MIN_TURN_RATE)
        .collect();
    rates.sort_by(f64::total_cmp);
    if rates.len() < bins * min_per_bin {
        return None;
    }
    let mut edges = vec![MIN_TURN_RATE];
    for k in 1..bins {
        edges.push(rates[k * rates.len() / bins]);
    }
    edges.push(f64::INFINITY);
    edges.dedup();
    Some(edges)
}

/// Why the slip is reported: E_b far from any geometry error, and a turn-rate dependence
/// that is significant and large enough to matter.
fn slip_reasons(curve: &RateCurve, est: &GyroEstimate, belief: &WheelParams) -> Vec<&'static str> {
    let mut reasons = Vec::new();
    if (est.e_b - 1.0).abs() > SLIP_FACTOR {
        reasons.push("far-from-geometry");
    }
    let sl = curve.slope_m_per_radps;
    // Significant, and large enough to matter: over the rates driven the effective wheelbase
    // changes by more than 2 % (a skid-steer's changes by tens of per cent).
    let rates = curve.bins.iter().map(|b| b.turn_rate_radps);
    let spread =
        rates.clone().fold(f64::NEG_INFINITY, f64::max) - rates.fold(f64::INFINITY, f64::min);
    let b_fit = est.fit.factors.e_b * belief.wheelbase;
    if curve.p_value < 1e-3
        && (sl.lo > 0.0 || sl.hi < 0.0)
        && sl.estimate.abs() * spread > MIN_SLIP_CHANGE * b_fit
    {
        reasons.push("turn-rate-dependent");
    }
    reasons
}

/// The `multiplier-absorbs-slip` diagnosis: the effective wheelbase's range over the turn
/// rates (`points`), why, and the best single multiplier.
fn slip_warning(
    curve: &RateCurve,
    est: &GyroEstimate,
    points: &[RatePoint],
    reasons: &[&str],
    opt: &Options,
    best: f64,
) -> Diagnosis {
    let sl = curve.slope_m_per_radps;
    let range = |f: fn(&RatePoint) -> f64| {
        points
            .iter()
            .map(f)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(v), b.max(v))
            })
    };
    let (w_lo, w_hi) = range(|p| p.wheelbase_m);
    let (r_lo, r_hi) = range(|p| p.turn_rate_radps);
    warn(
        Code::MultiplierAbsorbsSlip,
        format!(
            "the wheels' yaw rate and the gyro's {}: the effective wheelbase is {:.3}-{:.3} m between {:.2} and {:.2} rad/s (nominal {:.3} m; table `slip`); the wheel_separation_multiplier {:.4} is the best single value for the driving recorded and absorbs wheel slip (skid-steer?), so it holds only for a similar mix of turn rates",
            match reasons {
                ["far-from-geometry"] => format!("disagree by far more than a geometry error (E_b {:.3})", est.e_b),
                ["turn-rate-dependent"] => format!("differ by a ratio that depends on the turn rate (slope {:+.3} m per rad/s, p = {:.1e})", sl.estimate, curve.p_value),
                _ => format!("disagree by far more than a geometry error (E_b {:.3}) and by a ratio that depends on the turn rate (slope {:+.3} m per rad/s, p = {:.1e})", est.e_b, sl.estimate, curve.p_value),
            },
            w_lo,
            w_hi,
            r_lo,
            r_hi,
            opt.geometry.wheelbase_m,
            best
        ),
    )
}

/// The effective wheelbase by turn rate from short intervals, reported (with a
/// `multiplier-absorbs-slip` diagnosis) when E_b is far from any geometry error or the
/// wheelbase depends on the turn rate.
fn slip(
    short: &[GyroInterval],
    est: &GyroEstimate,
    belief: &WheelParams,
    model: &ResidualModel,
    opt: &Options,
    warnings: &mut Vec<Diagnosis>,
) -> Option<Slip> {
    // Equal-count bins over the intervals that turned at all.
    const BINS: usize = 6;
    const MIN_PER_BIN: usize = 10;
    let edges = turn_rate_edges(short, &est.fit, BINS, MIN_PER_BIN)?;
    let curve: RateCurve = gyro::by_turn_rate(
        short,
        &est.fit,
        belief,
        model,
        &edges,
        MIN_PER_BIN,
        opt.level,
    )?;
    let reasons = slip_reasons(&curve, est, belief);
    if reasons.is_empty() {
        return None;
    }
    let sl = curve.slope_m_per_radps;
    let (best, _, _) = est.params.multipliers(&opt.geometry);
    let points: Vec<RatePoint> = curve
        .bins
        .iter()
        .map(|b| RatePoint {
            turn_rate_radps: b.turn_rate_radps,
            wheelbase_m: b.wheelbase_m.estimate * est.e_s_assumed,
            ci95: [
                b.wheelbase_m.lo * est.e_s_assumed,
                b.wheelbase_m.hi * est.e_s_assumed,
            ],
            intervals: b.intervals,
        })
        .collect();
    warnings.push(slip_warning(&curve, est, &points, &reasons, opt, best));
    Some(Slip {
        effective_wheelbase_by_turn_rate: points,
        best_multiplier: best,
        slope_m_per_radps: sl.estimate * est.e_s_assumed,
        slope_ci95: [sl.lo * est.e_s_assumed, sl.hi * est.e_s_assumed],
        p_value: curve.p_value,
        reasons,
    })
}
