//! The heading method in the pipeline: E_b, E_d from the heading errors (gyro, else ground
//! truth) of the closed runs and back-and-forth runs ([`crate::estimate::heading`]), E_b from
//! the spot-turn legs when there are enough, intervals from the residuals widened by the
//! gyro bias's and the gyro scale's standard errors, or model-based ones when the runs are
//! too few.

use super::legs::ModelK;
use super::{calibration_track, ci, IntervalBasis, MethodEstimate};
use crate::calibrate::measurements::{Measurements, MIN_TURN_LEGS};
use crate::calibrate::pipeline::Options;
use crate::diagnosis::{warn, Code, Diagnosis};
use crate::estimate::heading::{heading_uncertainty, least_squares, HeadingRun, TurnLeg};
use crate::estimate::uncertainty::{normal_quantile, Interval};
use crate::model::ErrorFactors;
use crate::segment::{RunKind, Segmentation};

/// The heading method's E_b, E_d with their intervals (none yet when the runs are too few
/// for the residuals).
pub fn estimate(
    m: &Measurements,
    opt: &Options,
    warnings: &mut Vec<Diagnosis>,
) -> Option<MethodEstimate> {
    let mut h = fit(m, opt, warnings)?;
    if let Some(g) = m.gyro_scale.as_ref().filter(|g| g.applied) {
        // The corrected gyro still carries the scale estimate's error δs, which moves every
        // measured turn by δs·Φ and so w by δs: E_b = 1/(1+w) moves by E_b²·δs.
        let z = normal_quantile(0.5 + opt.level / 2.0);
        let d = z * g.sd * h.e_b * h.e_b;
        h.e_b_ci95 = [
            h.e_b - (h.e_b - h.e_b_ci95[0]).hypot(d),
            h.e_b + (h.e_b_ci95[1] - h.e_b).hypot(d),
        ];
        h.uncertainty = format!(
            "{}, combined with the gyro scale's standard error {:.1e}",
            h.uncertainty, g.sd
        );
    }
    Some(h)
}

/// The gyro bias's standard error when the heading errors come from the gyro, else 0.
fn bias_se(m: &Measurements, used_gyro: bool) -> f64 {
    if used_gyro {
        m.gyro_bias.as_ref().map(|b| b.std_error).unwrap_or(0.0)
    } else {
        0.0
    }
}

/// The least-squares fit over whole runs, or E_b from the spot-turn legs when there are
/// enough of them.
fn fit(m: &Measurements, opt: &Options, warnings: &mut Vec<Diagnosis>) -> Option<MethodEstimate> {
    let seg = &m.segmentation;
    let closed = calibration_track(seg);
    // Back-and-forth runs are closed runs too (S = 2L, Φ = π or 0): in the least squares
    // they pin the straight-leg term u and so E_d (math.md §3.4).
    let (runs, used_gyro) = heading_runs(m);
    let cw = closed
        .iter()
        .filter(|&&i| !seg.runs[i].kind.is_ccw())
        .count();
    if runs.len() < 2 || cw == 0 || cw == closed.len() {
        warnings.push(warn(Code::OneDirectionOnly, format!(
            "heading method not estimated: it needs closed polygon runs in both directions with a gyro or ground-truth heading (found {} CW, {} CCW)",
            cw,
            closed.len() - cw
        )));
        return None;
    }
    let b = opt.belief.wheelbase;
    let fit = match least_squares(&runs, b, false) {
        Ok(f) => f,
        Err(e) => {
            warnings.push(warn(
                Code::HeadingFailed,
                format!("heading method failed: {e}"),
            ));
            return None;
        }
    };
    let bias_se = bias_se(m, used_gyro);
    let (eb, ed, how, basis) =
        match heading_interval(&runs, b, None, bias_se, opt.level, &fit.factors) {
            Ok((eb, ed, how)) => (eb, ed, how, IntervalBasis::Residuals),
            // Too few runs for the residual variance: a model-based interval is made once k is
            // known.
            Err(e) => (
                [f64::NAN; 2],
                [f64::NAN; 2],
                format!("none: {e}"),
                IntervalBasis::None,
            ),
        };
    if used_gyro && basis == IntervalBasis::Residuals {
        if let Some(est) = turn_leg_fit(m, &runs, opt, bias_se, warnings) {
            return Some(est);
        }
    }
    Some(MethodEstimate {
        e_b: fit.factors.e_b,
        e_d: fit.factors.e_d,
        e_b_ci95: eb,
        e_d_ci95: ed,
        runs_used: runs.len(),
        params: opt.belief.corrected(fit.factors),
        uncertainty: how,
        interval_basis: basis,
    })
}

/// E_b from the spot-turn legs and E_d from the runs with E_b fixed, when the fitted runs
/// have at least [`MIN_TURN_LEGS`] legs; None (with a diagnosis when the fit fails)
/// otherwise.
fn turn_leg_fit(
    m: &Measurements,
    runs: &[HeadingRun],
    opt: &Options,
    bias_se: f64,
    warnings: &mut Vec<Diagnosis>,
) -> Option<MethodEstimate> {
    let turns: Vec<TurnLeg> = heading_run_indices(&m.segmentation)
        .into_iter()
        .flat_map(|i| m.runs[i].turn_legs.iter().map(|t| t.leg))
        .collect();
    if turns.len() < MIN_TURN_LEGS || runs.len() < 3 {
        return None;
    }
    let b = opt.belief.wheelbase;
    match crate::estimate::heading::turn_leg_estimate(&turns, runs, b, bias_se, opt.level) {
        Ok(est) => Some(MethodEstimate {
            runs_used: runs.len(),
            params: opt.belief.corrected(est.factors),
            e_b: est.factors.e_b,
            e_d: est.factors.e_d,
            e_b_ci95: est.e_b_ci95,
            e_d_ci95: est.e_d_ci95,
            uncertainty: est.how,
            interval_basis: IntervalBasis::Residuals,
        }),
        Err(e) => {
            warnings.push(warn(
                Code::HeadingFailed,
                format!(
                    "heading method: the turn-leg fit failed ({e}); E_b, E_d come from whole runs"
                ),
            ));
            None
        }
    }
}

/// The closed runs and back-and-forth runs the heading method fits, as `HeadingRun`s (gyro
/// heading errors when every run has one, else ground truth), and whether the gyro was used.
fn heading_runs(m: &Measurements) -> (Vec<HeadingRun>, bool) {
    let fitted = heading_run_indices(&m.segmentation);
    let used_gyro = fitted.iter().all(|&i| m.runs[i].gyro_turn.is_some());
    let runs = fitted
        .iter()
        .filter_map(|&i| {
            let mm = &m.runs[i];
            let err = if used_gyro {
                mm.gyro_heading_error()
            } else {
                mm.error().map(|e| e.theta)
            }?;
            Some(HeadingRun {
                straight_m: mm.straight_m,
                turning_rad: mm.turning_rad,
                heading_error_rad: err,
                duration_s: mm.duration_s,
                travel_r_m: mm.travel_r_m,
                travel_l_m: mm.travel_l_m,
            })
        })
        .collect();
    (runs, used_gyro)
}

/// The runs the heading method fits: the calibration polygons, back-and-forth and straight
/// runs.
fn heading_run_indices(seg: &Segmentation) -> Vec<usize> {
    calibration_track(seg)
        .into_iter()
        .chain(
            (0..seg.runs.len())
                .filter(|&i| matches!(seg.runs[i].kind, RunKind::BackAndForth | RunKind::Straight)),
        )
        .collect()
}

/// Heading-method intervals: from the residuals (`k = None`) or the noise model (known k),
/// widened in quadrature by the effect of the gyro-bias standard error `bias_se`.
fn heading_interval(
    runs: &[HeadingRun],
    b: f64,
    k: Option<(f64, f64)>,
    bias_se: f64,
    level: f64,
    fit: &ErrorFactors,
) -> Result<([f64; 2], [f64; 2], String), crate::estimate::EstimateError> {
    let u = heading_uncertainty(runs, b, k, level)?;
    if bias_se <= 0.0 {
        return Ok((ci(&u.e_b), ci(&u.e_d), u.method.to_string()));
    }
    // The standstill bias estimate is common to every run: its error δb adds δb·T_i to each
    // heading error, which the residuals cannot show. Propagate it by refitting with the
    // errors shifted by one standard error and add in quadrature.
    let shifted = crate::estimate::heading::bias_shifted(runs, bias_se);
    let z = normal_quantile(0.5 + level / 2.0);
    let widen = |iv: &Interval, d: f64| -> [f64; 2] {
        let lo = iv.estimate - ((iv.estimate - iv.lo).powi(2) + (z * d).powi(2)).sqrt();
        let hi = iv.estimate + ((iv.hi - iv.estimate).powi(2) + (z * d).powi(2)).sqrt();
        [lo, hi]
    };
    Ok(match least_squares(&shifted, b, false) {
        Ok(f2) => (
            widen(&u.e_b, (f2.factors.e_b - fit.e_b).abs()),
            widen(&u.e_d, (f2.factors.e_d - fit.e_d).abs()),
            format!(
                "{} combined with the gyro-bias standard error {:.1e} rad/s",
                u.method, bias_se
            ),
        ),
        Err(_) => (ci(&u.e_b), ci(&u.e_d), u.method.to_string()),
    })
}

/// Fills in a model-based interval when the runs were too few for one from the residuals.
pub fn model_interval(
    h: &mut MethodEstimate,
    m: &Measurements,
    opt: &Options,
    k: &ModelK,
    warnings: &mut Vec<Diagnosis>,
) {
    if h.interval_basis != IntervalBasis::None {
        return;
    }
    let (runs, used_gyro) = heading_runs(m);
    let fit = ErrorFactors {
        e_b: h.e_b,
        e_d: h.e_d,
    };
    let (b, label) = (opt.belief.wheelbase, &k.label);
    let bias_se = bias_se(m, used_gyro);
    match heading_interval(&runs, b, Some((k.k.k_r, k.k.k_l)), bias_se, opt.level, &fit) {
        Ok((eb, ed, how)) => {
            h.e_b_ci95 = eb;
            h.e_d_ci95 = ed;
            h.uncertainty = format!("model-based: {how}, {label}");
            h.interval_basis = IntervalBasis::Model;
            warnings.push(warn(
                Code::IntervalModelBased,
                format!(
                    "heading method: {} run(s) are too few for an interval from the residuals; the E_b, E_d intervals come from the noise model with {label}",
                    runs.len()
                ),
            ));
        }
        Err(e) => warnings.push(warn(
            Code::IntervalUnavailable,
            format!(
                "heading method: no interval ({}; model-based: {e})",
                h.uncertainty
            ),
        )),
    }
}
