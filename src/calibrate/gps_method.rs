//! The distance scale E_s from GPS in the pipeline (docs/gps.md): the NavSatFix fixes to
//! local east-north coordinates on the WGS-84 tangent plane at the first good fix, the
//! wheels' dead-reckoned track (distance from the wheels at the radii the robot used,
//! heading from the gyro with the standstill bias removed, else from the wheels), and
//! [`crate::estimate::gps::fit`] (E_s jointly with a wandering heading correction, GLS under
//! a white + Gauss–Markov error model estimated by REML). Bad input — no fix, NaN fixes, a
//! GPS that never moves, too little driving — gives a typed diagnosis, never a number.
//!
//! The antenna's lever arm comes from `[gps] lever_arm_m` ([`GpsOptions::lever_arm_m`]) when
//! set, else from what the recording declares (tf from base_link to the fixes' frame,
//! [`GpsTrack::declared_antenna`]), else the antenna is taken at the axle midpoint.

use super::measure::Signals;
use super::methods::legs::ScaleEstimate;
use super::pipeline::Options;
use crate::diagnosis::{warn, Code, Diagnosis, Severity};
use crate::estimate::gps::{self, DeadReckoning, Fix, GpsError, NoiseModel};
use crate::model::geodesy::{EnuFrame, Geodetic};
use crate::segment::Segmentation;
use crate::signals::gyro::BiasEstimate;
use crate::signals::{GpsTrack, GyroTrack, WheelTrack};
use serde::Serialize;

/// How the pipeline uses a GPS.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GpsOptions {
    /// Antenna position on the robot relative to the axle centre (x forward, y left), m;
    /// `None`: the recording's declaration (tf), else the axle midpoint.
    pub lever_arm_m: Option<[f64; 2]>,
    /// Position sd assumed for fixes without a covariance, m (None: the median weight).
    pub sigma_m: Option<f64>,
    /// Knot spacing of the heading correction, s (None: [`KNOT_S_GYRO`] with the gyro's
    /// heading, [`KNOT_S_WHEELS`] with the wheels').
    pub heading_knot_s: Option<f64>,
}

/// Knot spacing with the gyro's heading, s: the piecewise-linear correction follows the
/// gyro's random walk to a few centimetres of track at 1 m/s (its Brownian bridge between
/// knots, σ√h/2 ≈ 1e-3 rad for σ = 3e-4 rad/√s, over a lever of v·h/4); the prior on the
/// steps keeps the knots from absorbing the GPS's own errors.
pub const KNOT_S_GYRO: f64 = 60.0;

/// The heading's random walk in motion is taken as this many times the gyro's white noise at
/// standstill (vibration, temperature).
pub const RW_ALLOWANCE: f64 = 1.5;
/// Knot spacing with the wheels' heading (it random-walks with the floor), s.
pub const KNOT_S_WHEELS: f64 = 20.0;
/// E_s outside this range is no scale error but a mismatch (wrong units, other robot).
pub const PLAUSIBLE_E_S: (f64, f64) = (0.8, 1.25);

/// `scale.gps` in the JSON: what the GPS fit used and found.
#[derive(Clone, Debug, Serialize)]
pub struct GpsDetail {
    pub topic: String,
    /// Messages on the topic, fixes used, and dropped: no fix, non-finite, gross outliers.
    pub messages: usize,
    pub fixes_used: usize,
    pub dropped_no_fix: usize,
    pub dropped_non_finite: usize,
    /// Fixes outside the wheels' time span, and second fixes with a stamp already used.
    pub dropped_outside_wheels: usize,
    pub dropped_duplicate_stamps: usize,
    pub rejected_outliers: usize,
    /// GPS time span and wheel travel over it.
    pub span_s: f64,
    pub travel_m: f64,
    /// "gyro" or "wheels".
    pub heading_source: &'static str,
    pub heading_knot_s: f64,
    /// Mean slope of the heading correction, rad/s (minus a gyro bias left over from the
    /// standstills, with the gyro's heading).
    pub heading_drift_radps: f64,
    /// The GPS error model estimated (REML).
    pub noise: NoiseModel,
    pub residual_rms_m: f64,
    /// Share of whitened residuals beyond 1.96 sd (≈ 0.05 when the error model holds).
    pub beyond_1_96: f64,
    pub lever_arm_m: [f64; 2],
    /// Where the lever arm came from: `config`, `tf_static`, `tf`, `frame_id` (the fixes'
    /// frame is base_link) or `none` (nothing declared: the axle midpoint).
    pub lever_arm_source: &'static str,
    /// The fixes' `header.frame_id`.
    pub frame: Option<String>,
    /// The tangent plane's origin: the first good fix (latitude, longitude in degrees,
    /// height in m).
    pub origin: [f64; 3],
}

/// Everything the pipeline knows that the GPS method uses.
pub struct Inputs<'a> {
    pub signals: &'a Signals,
    pub segmentation: &'a Segmentation,
    pub bias: Option<&'a BiasEstimate>,
    /// The gyro's scale error when it was measured and corrected.
    pub gyro_scale_error: f64,
    /// The measure step found the gyro at fault against the ground truth: the heading comes
    /// from the wheels.
    pub gyro_excluded: bool,
}

fn heading_from_gyro(w: &WheelTrack, g: &GyroTrack, bias: f64, scale: f64) -> Vec<f64> {
    // Cumulative heading at the gyro samples (trapezoid), then at the wheel samples.
    let mut cum = Vec::with_capacity(g.t_ns.len());
    let mut acc = 0.0;
    cum.push(0.0);
    for k in 1..g.t_ns.len() {
        let dt = (g.t_ns[k] - g.t_ns[k - 1]) as f64 * 1e-9;
        acc += 0.5 * (g.rate[k] + g.rate[k - 1] - 2.0 * bias) * dt / (1.0 + scale);
        cum.push(acc);
    }
    w.t_ns
        .iter()
        .map(|&t| {
            let i = g.t_ns.partition_point(|&x| x < t);
            if i == 0 {
                cum[0]
            } else if i >= g.t_ns.len() {
                cum[cum.len() - 1]
            } else {
                let (a, b) = (g.t_ns[i - 1], g.t_ns[i]);
                let f = (t - a) as f64 / (b - a).max(1) as f64;
                cum[i - 1] + f * (cum[i] - cum[i - 1])
            }
        })
        .collect()
}

/// The dead-reckoned track at the wheel samples (times relative to `t0`).
fn dead_reckoning(
    w: &WheelTrack,
    gyro: Option<(&GyroTrack, f64, f64)>,
    opt: &Options,
    t0: i64,
) -> DeadReckoning {
    let b = &opt.belief;
    let n = w.len();
    let mut ds = vec![0.0; n];
    let mut wheel_heading = vec![0.0; n];
    for k in 1..n {
        let dr = b.r_right * (w.right_rad[k] - w.right_rad[k - 1]);
        let dl = b.r_left * (w.left_rad[k] - w.left_rad[k - 1]);
        ds[k] = 0.5 * (dr + dl);
        wheel_heading[k] = wheel_heading[k - 1] + (dr - dl) / b.wheelbase;
    }
    DeadReckoning {
        t_s: w.t_ns.iter().map(|t| (t - t0) as f64 * 1e-9).collect(),
        ds_m: ds,
        heading_rad: match gyro {
            Some((g, bias, s)) => heading_from_gyro(w, g, bias, s),
            None => wheel_heading,
        },
    }
}

/// Diagnoses about what the GPS topic delivered; false when nothing usable is left.
fn input_diagnoses(g: &GpsTrack, warnings: &mut Vec<Diagnosis>) -> bool {
    let what = format!("GPS topic {} ({})", g.topic, g.files);
    if g.messages > 0 && g.no_fix == g.messages {
        warnings.push(warn(
            Code::GpsNoFix,
            format!(
                "{what}: all {} messages have status -1 (no fix); no E_s from GPS. Check the antenna's view of the sky and the receiver's configuration, or record where it gets a fix",
                g.messages
            ),
        ));
        return false;
    }
    if g.messages == 0 {
        warnings.push(warn(
            Code::GpsUnestimated,
            format!("{what}: no messages could be read; no E_s from GPS"),
        ));
        return false;
    }
    if g.non_finite > 0 {
        let none_left = g.is_empty();
        let mut d = warn(
            Code::GpsNonFinite,
            format!(
                "{what}: {} of {} fixes have a NaN, infinite or out-of-range latitude, longitude or altitude and were dropped{}",
                g.non_finite,
                g.messages,
                if none_left {
                    "; none is left, so no E_s from GPS. Check the receiver's driver (a NaN position with status 0 is a driver bug)"
                } else {
                    ""
                }
            ),
        );
        if none_left {
            d = d.with_severity(Severity::Error);
        }
        warnings.push(d);
    }
    if g.no_fix > 0 {
        warnings.push(warn(
            Code::GpsFixesDropped,
            format!(
                "{what}: {} of {} messages without a fix (status -1) were dropped",
                g.no_fix, g.messages
            ),
        ));
    }
    !g.is_empty()
}

/// The antenna's lever arm used and where it came from: the config, else the recording's
/// declaration, else the axle midpoint.
fn antenna(g: &GpsTrack, o: &GpsOptions) -> ([f64; 2], &'static str) {
    match (o.lever_arm_m, &g.declared_antenna) {
        (Some(l), _) => (l, "config"),
        (None, Some(d)) => (d.lever_arm_m, d.source),
        (None, None) => ([0.0; 2], "none"),
    }
}

/// The fixes in local east-north coordinates of `frame`, times relative to `t0`; a fix
/// without a covariance gets the assumed variance `sigma_var` (NaN: none assumed).
fn local_fixes(g: &GpsTrack, frame: &EnuFrame, t0: i64, sigma_var: Option<f64>) -> Vec<Fix> {
    (0..g.len())
        .map(|i| {
            let enu = frame.enu(&Geodetic::new(g.lat_deg[i], g.lon_deg[i], g.alt_m[i]));
            let or_assumed = |v: f64| {
                if v.is_finite() {
                    v
                } else {
                    sigma_var.unwrap_or(f64::NAN)
                }
            };
            Fix {
                t_s: (g.t_ns[i] - t0) as f64 * 1e-9,
                east_m: enu[0],
                north_m: enu[1],
                rel_var_east: or_assumed(g.var_east[i]),
                rel_var_north: or_assumed(g.var_north[i]),
            }
        })
        .collect()
}

/// The gyro for the heading (its track, the standstill bias, the scale error) when there is
/// one with a bias, and its white-noise density at the median sample period (NaN without).
fn gyro_for_heading<'a>(x: &Inputs<'a>) -> (Option<(&'a GyroTrack, f64, f64)>, f64) {
    let mut density = f64::NAN;
    let gyro = x
        .signals
        .gyro
        .as_ref()
        .filter(|_| !x.gyro_excluded)
        .and_then(|gt| {
            let b = x.bias?;
            let mut periods: Vec<f64> = gt
                .t_ns
                .windows(2)
                .map(|p| (p[1] - p[0]) as f64 * 1e-9)
                .collect();
            periods.sort_by(f64::total_cmp);
            density = b.noise_sd
                * periods
                    .get(periods.len() / 2)
                    .copied()
                    .unwrap_or(0.01)
                    .sqrt();
            Some((gt, b.bias, x.gyro_scale_error))
        });
    (gyro, density)
}

/// The GPS fit, or a diagnosis (about `what`) saying why not and what to check.
fn fit_or_warn(
    dr: &DeadReckoning,
    fixes: &[Fix],
    o: &gps::Options,
    what: &str,
    warnings: &mut Vec<Diagnosis>,
) -> Option<gps::GpsFit> {
    match gps::fit(dr, fixes, o) {
        Ok(f) => Some(f),
        Err(e) => {
            let (code, todo) = match &e {
                GpsError::TooShort(_) => (Code::GpsTooShort, "record at least a few minutes (better 20-30) of driving outdoors with a GPS fix, with straight stretches of tens of metres"),
                GpsError::Static { .. } => (Code::GpsStatic, "the receiver may be frozen (a driver repeating its last fix), or the GPS is not on this robot; check the topic with odocal export"),
                GpsError::Degenerate(_) => (Code::GpsMismatch, "check [robot] wheel_diameter_m and the encoder unit, and that the GPS is on this robot"),
                GpsError::InvalidInput(_) => (Code::GpsUnestimated, "check the wheel and GPS stamps"),
            };
            warnings.push(warn(code, format!("{what}: no E_s from GPS: {e}; {todo}")));
            None
        }
    }
}

/// A fit whose scale is implausible although the two tracks first aligned at a plausible
/// one (or whose Gauss–Newton did not converge) failed on its own: the GPS noise is too
/// large for the track, and the configuration is not to blame (`gps-unestimated`, naming
/// the noise, the span and what to do). None when the tracks themselves disagree.
fn unsettled(fit: &gps::GpsFit, what: &str) -> Option<Diagnosis> {
    let plausible = |v: f64| v > PLAUSIBLE_E_S.0 && v < PLAUSIBLE_E_S.1;
    if !plausible(fit.start_e_s) && fit.converged {
        return None;
    }
    let n = &fit.noise;
    let how = if fit.converged {
        "ended"
    } else {
        "did not converge and stopped"
    };
    Some(warn(
        Code::GpsUnestimated,
        format!(
            "{what}: no E_s from GPS: the fit {how} at a scale of {:.3} although the wheels' and the GPS tracks first align at {:.3}: the GPS noise ({:.2} m white + {:.2} m correlated over {:.0} s) is too large for {:.0} s and {:.0} m of driving to fix the scale, and the robot's configuration is not what failed; record a longer drive (20-30 min, covering more ground) or with a better GPS fix",
            fit.e_s.estimate,
            fit.start_e_s,
            n.white_sd_m,
            n.correlated_sd_m,
            n.correlation_time_s,
            fit.span_s,
            fit.travel_m
        ),
    ))
}

/// Fixes the fit left out before it started (outside the wheels' time span, a stamp used
/// twice), said once (`gps-fixes-dropped`, info).
fn dropped_warning(d: &gps::FixesDropped, what: &str, warnings: &mut Vec<Diagnosis>) {
    let mut parts = Vec::new();
    if d.outside_wheels > 0 {
        parts.push(format!(
            "{} outside the wheels' time span (no dead reckoning there)",
            d.outside_wheels
        ));
    }
    if d.duplicate_stamps > 0 {
        parts.push(format!(
            "{} with a stamp another fix already has (the first kept)",
            d.duplicate_stamps
        ));
    }
    if !parts.is_empty() {
        warnings.push(warn(
            Code::GpsFixesDropped,
            format!("{what}: fixes left out: {}", parts.join("; ")),
        ));
    }
}

/// What the fit used and found, for `scale.gps`.
fn gps_detail(
    g: &GpsTrack,
    fit: &gps::GpsFit,
    heading_source: &'static str,
    knot_s: f64,
    (lever_arm_m, lever_arm_source): ([f64; 2], &'static str),
    origin: &Geodetic,
) -> GpsDetail {
    GpsDetail {
        topic: g.topic.clone(),
        messages: g.messages,
        fixes_used: fit.fixes_used,
        dropped_no_fix: g.no_fix,
        dropped_non_finite: g.non_finite,
        dropped_outside_wheels: fit.dropped.outside_wheels,
        dropped_duplicate_stamps: fit.dropped.duplicate_stamps,
        rejected_outliers: fit.fixes_rejected,
        span_s: fit.span_s,
        travel_m: fit.travel_m,
        heading_source,
        heading_knot_s: knot_s,
        heading_drift_radps: fit.heading_drift_radps,
        noise: fit.noise,
        residual_rms_m: fit.residual_rms_m,
        beyond_1_96: fit.beyond_1_96,
        lever_arm_m,
        lever_arm_source,
        frame: g.frame.clone(),
        origin: [origin.lat_deg, origin.lon_deg, origin.alt_m],
    }
}

/// E_s from the GPS; `None` (with a diagnosis saying why) when there is none.
pub fn estimate(x: &Inputs, opt: &Options, warnings: &mut Vec<Diagnosis>) -> Option<ScaleEstimate> {
    let g = x.signals.gps.as_ref()?;
    if !input_diagnoses(g, warnings) {
        return None;
    }
    let w = &x.signals.wheels;
    if w.len() < 2 {
        return None;
    }
    let what = format!("GPS topic {} ({})", g.topic, g.files);
    let origin = Geodetic::new(g.lat_deg[0], g.lon_deg[0], g.alt_m[0]);
    let frame = EnuFrame::new(origin);
    let t0 = w.t_ns[0];
    let fixes = local_fixes(g, &frame, t0, opt.gps.sigma_m.map(|s| s * s));
    let (gyro, density) = gyro_for_heading(x);
    let heading_source = if gyro.is_some() { "gyro" } else { "wheels" };
    let dr = dead_reckoning(w, gyro, opt, t0);
    let knot_s = opt.gps.heading_knot_s.unwrap_or(if gyro.is_some() {
        KNOT_S_GYRO
    } else {
        KNOT_S_WHEELS
    });
    let (lever_arm_m, lever_arm_source) = antenna(g, &opt.gps);
    let o = gps::Options {
        level: opt.level,
        lever_arm_m,
        knot_s,
        heading_rw_density: (gyro.is_some() && density.is_finite() && density > 0.0)
            .then_some(RW_ALLOWANCE * density),
        ..gps::Options::default()
    };
    let fit = fit_or_warn(&dr, &fixes, &o, &what, warnings)?;
    dropped_warning(&fit.dropped, &what, warnings);
    let e = fit.e_s;
    if !(e.estimate > PLAUSIBLE_E_S.0 && e.estimate < PLAUSIBLE_E_S.1 && e.sd.is_finite()) {
        if let Some(d) = unsettled(&fit, &what) {
            warnings.push(d);
            return None;
        }
        warnings.push(warn(
            Code::GpsMismatch,
            format!(
                "{what}: the GPS track and the wheels' disagree by a scale of {:.3}, beyond any wheel-radius error ({}-{}); no E_s from GPS. Check [robot] wheel_diameter_m, the encoder unit, and that the GPS is on this robot",
                e.estimate, PLAUSIBLE_E_S.0, PLAUSIBLE_E_S.1
            ),
        ));
        return None;
    }
    let n = &fit.noise;
    let uncertainty = format!(
        "Wald from generalised least squares of the wheels' track (heading from the {heading_source}, corrected by a piecewise-linear drift with knots every {knot_s:.0} s) against {} GPS fixes over {:.0} s and {:.0} m of driving, under a white ({:.2} m) + Gauss-Markov ({:.2} m, {:.0} s) error model estimated by REML (docs/gps.md); a lever arm error, an error that is not Gauss-Markov (jumps between multipath states) or a wheel scale that changes along the way are not in it",
        fit.fixes_used, fit.span_s, fit.travel_m, n.white_sd_m, n.correlated_sd_m, n.correlation_time_s
    );
    Some(ScaleEstimate {
        e_s: e.estimate,
        e_s_ci95: [e.lo, e.hi],
        source: "gps",
        legs_used: 0,
        residual_drift_rad_per_m: None,
        uncertainty,
        gps: Some(gps_detail(
            g,
            &fit,
            heading_source,
            knot_s,
            (lever_arm_m, lever_arm_source),
            &origin,
        )),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::uncertainty::Interval;

    fn fit(start: f64, end: f64, converged: bool) -> gps::GpsFit {
        gps::GpsFit {
            e_s: Interval::wald(end, 0.01, 0.95),
            noise: NoiseModel {
                white_sd_m: 1.9,
                correlated_sd_m: 0.4,
                correlation_time_s: 60.0,
            },
            knots_rad: vec![0.0; 2],
            knot_t_s: vec![0.0, 600.0],
            heading_drift_radps: 0.0,
            fixes_used: 3000,
            thinned_to_s: None,
            start_e_s: start,
            converged,
            fixes_rejected: 0,
            dropped: gps::FixesDropped::default(),
            travel_m: 600.0,
            span_s: 600.0,
            residual_rms_m: 2.0,
            beyond_1_96: 0.05,
        }
    }

    #[test]
    fn a_fit_that_failed_on_noisy_data_is_not_blamed_on_the_configuration() {
        // The sweep's failures at ~2 m white noise: the tracks align at 1.01, the fit ends at
        // −0.33. The diagnosis names the noise and the span, not the wheel radius.
        let d = unsettled(&fit(1.01, -0.33, true), "GPS topic /fix").expect("a diagnosis");
        assert_eq!(d.code, Code::GpsUnestimated);
        assert!(d.message.contains("too large for 600 s"), "{}", d.message);
        assert!(d.message.contains("configuration is not what failed"));
        assert!(!d.message.contains("wheel_diameter_m"));
        // Not converged at all: the same cause, said so.
        let d = unsettled(&fit(0.6, 0.3, false), "GPS topic /fix").expect("a diagnosis");
        assert!(d.message.contains("did not converge"), "{}", d.message);
        // Tracks that disagree from the start (wrong units, another robot) and a fit that
        // settled there: the configuration's mismatch, not this.
        assert!(unsettled(&fit(0.6, 0.61, true), "GPS topic /fix").is_none());
    }
}
