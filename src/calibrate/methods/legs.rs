//! The non-systematic constants k_r, k_l and the distance scale E_s in the pipeline: from
//! the straight legs with ground truth at both ends ([`crate::estimate::legs`]), else k from
//! the back-and-forth runs ([`crate::estimate::nonsys`]); both about the calibrated odometry.
//! Also the k that model-based intervals use ([`model_k`]).

use super::ci;
use crate::calibrate::measure::LegMeasure;
use crate::calibrate::measurements::Measurements;
use crate::calibrate::pipeline::Options;
use crate::diagnosis::{warn, Code, Diagnosis};
use crate::estimate::legs::{fit_legs, LegFit, LegObs};
use crate::estimate::nonsys::{estimate_k, ml, Identifiability, KEstimate, ALL};
use crate::estimate::uncertainty::Interval;
use crate::model::covariance::Cov3;
use crate::model::execute::NoiseConstants;
use crate::model::odometry::wrap_angle;
use crate::model::{Protocol, WheelParams};
use crate::segment::{RunKind, Segmentation};
use serde::Serialize;

/// Estimated non-systematic constants.
#[derive(Clone, Debug, Serialize)]
pub struct Nonsystematic {
    /// What the errors came from: "straight_legs" (every straight leg with ground truth at
    /// both ends) or "back_and_forth_runs" (whole runs, when their far end has no stop).
    pub source: &'static str,
    pub runs_used: usize,
    /// Straight legs used (source "straight_legs").
    pub legs_used: usize,
    /// Protocol of the back-and-forth runs used (None for legs from mixed runs).
    pub protocol: Option<Protocol>,
    /// Mean line (or leg) length, m.
    pub line_m: f64,
    pub k_r: f64,
    pub k_l: f64,
    pub k_r_ci95: [f64; 2],
    pub k_l_ci95: [f64; 2],
    pub separately_identifiable: bool,
    /// Fisher-information identifiability of k_r, k_l from the data actually used.
    pub identifiability: Option<Identifiability>,
    pub detail: KEstimate,
}

/// The distance scale E_s: from straight legs with ground truth at both ends
/// (`source: "ground_truth"`) or from a GPS track (`"gps"`, [`crate::calibrate::gps_method`]).
#[derive(Clone, Debug, Serialize)]
pub struct ScaleEstimate {
    /// E_s = true mean wheel radius / the radius the odometry used (with E_b, E_d applied).
    pub e_s: f64,
    pub e_s_ci95: [f64; 2],
    /// "ground_truth" (straight legs), "gps" or "reference".
    pub source: &'static str,
    /// Straight legs used (0 for a GPS scale).
    pub legs_used: usize,
    /// Residual heading drift on straight legs after the calibration, rad/m (≈ 0 when E_d
    /// is right); null for a GPS scale.
    pub residual_drift_rad_per_m: Option<f64>,
    /// How the interval was made, and whether it is approximate.
    pub uncertainty: String,
    /// What the GPS fit found (null for other sources).
    pub gps: Option<crate::calibrate::gps_method::GpsDetail>,
}

/// k_r, k_l (and E_s from straight legs) about the odometry with `reference` parameters.
pub fn estimate(
    m: &Measurements,
    opt: &Options,
    reference: &WheelParams,
    warnings: &mut Vec<Diagnosis>,
) -> (Option<Nonsystematic>, Option<ScaleEstimate>) {
    let leg_fit = fit_straight_legs(m, opt, reference, warnings);
    let scale = leg_fit.as_ref().map(|f| ScaleEstimate {
        e_s: f.e_s.estimate,
        e_s_ci95: ci(&f.e_s),
        source: "ground_truth",
        legs_used: f.legs,
        residual_drift_rad_per_m: Some(f.drift_rad_per_m.estimate),
        uncertainty: "generalised least squares at the REML k, Wald, with the mean's design taken along each recorded leg (coverage 0.92-0.94 in docs/coverage.md)".to_string(),
        gps: None,
    });
    let nonsystematic = match &leg_fit {
        Some(f) => Some(nonsys_from_legs(f, &m.legs, &m.segmentation)),
        None => from_back_and_forth(m, opt, reference, warnings),
    };
    (nonsystematic, scale)
}

/// The k for model-based intervals, and how it was obtained in words.
#[derive(Clone, Debug)]
pub struct ModelK {
    pub k: NoiseConstants,
    /// e.g. "k_r = 1.69e-6, k_l = 1.69e-6 m estimated from 12 straight legs".
    pub label: String,
}

/// k estimated from the recording, else the configured k, else [`super::DEFAULT_K`].
pub fn model_k(nonsys: Option<&Nonsystematic>, prior: Option<NoiseConstants>) -> ModelK {
    let (k, source) = match (nonsys, prior) {
        (Some(n), _) => (
            NoiseConstants {
                k_r: n.k_r,
                k_l: n.k_l,
            },
            if n.source == "straight_legs" {
                format!("estimated from {} straight legs", n.legs_used)
            } else {
                format!("estimated from {} back-and-forth runs", n.runs_used)
            },
        ),
        (None, Some(k)) => (k, "from the config [noise]".to_string()),
        (None, None) => (
            NoiseConstants::equal(super::DEFAULT_K),
            "ASSUMED (the paper's robot; set [noise] k_r, k_l in the config or drive back-and-forth runs)"
                .to_string(),
        ),
    };
    let label = format!("k_r = {:.2e}, k_l = {:.2e} m {source}", k.k_r, k.k_l);
    ModelK { k, label }
}

/// Straight legs with ground truth at both ends → k_r, k_l, E_s (estimate::legs), about the
/// calibrated odometry. None (with a diagnosis) when too few legs were measured.
fn fit_straight_legs(
    m: &Measurements,
    opt: &Options,
    params: &WheelParams,
    warnings: &mut Vec<Diagnosis>,
) -> Option<LegFit> {
    if !m.has_truth {
        return None;
    }
    const MIN_LEGS: usize = 6;
    let legs = &m.legs;
    if legs.len() < MIN_LEGS {
        warnings.push(warn(
            Code::TooFewLegs,
            format!(
                "distance scale E_s not estimated and k_r, k_l not taken from straight legs: {} straight leg(s) with ground truth at both ends, at least {MIN_LEGS} needed (stop at the far end of each line)",
                legs.len()
            ),
        ));
        return None;
    }
    let obs: Vec<LegObs> = legs
        .iter()
        .filter_map(|l| {
            let t = l.piece.truth_relative()?;
            let (i0, i1) = (l.piece.i0, l.piece.i1);
            let o = m.replay_end(params, i0, i1);
            let (a_r, a_l) = m.sensitivity(params, i0, i1);
            Some(LegObs {
                error: [t.x - o.x, t.y - o.y, wrap_angle(t.theta - o.theta)],
                length_m: l.length_m,
                design: m.mean_design(params, i0, i1),
                a_r,
                a_l,
                noise: l.piece.truth_noise()?,
            })
        })
        .collect();
    match fit_legs(&obs, opt.level) {
        Ok(f) => Some(f),
        Err(e) => {
            warnings.push(warn(
                Code::LegFitFailed,
                format!("k_r, k_l and E_s from straight legs failed: {e}"),
            ));
            None
        }
    }
}

fn nonsys_from_legs(f: &LegFit, legs: &[LegMeasure], seg: &Segmentation) -> Nonsystematic {
    let runs: std::collections::BTreeSet<usize> = legs.iter().map(|l| l.run).collect();
    // The back-and-forth protocol when all the back-and-forth runs used share one.
    let protocols: Vec<Protocol> = runs.iter().filter_map(|&r| seg.runs[r].protocol).collect();
    let protocol = protocols
        .first()
        .copied()
        .filter(|p| protocols.iter().all(|q| q == p));
    let line_m = legs.iter().map(|l| l.length_m.abs()).sum::<f64>() / legs.len() as f64;
    let sep = f.identifiability.is_some_and(|i| i.separable()) && !f.at_boundary;
    let detail = leg_k_detail(f, sep);
    // Not separable: k = k_s/2 as the estimate of both, but each interval is still the
    // profile-likelihood one over every split of k_s (and holds the estimate), not k_s/2's.
    let split = |p: &Interval, k: &Interval| Interval {
        estimate: k.estimate,
        lo: p.lo.min(k.estimate),
        hi: p.hi.max(k.estimate),
        ..*p
    };
    let (k_r, k_l) = match &detail {
        KEstimate::Separate { k_r, k_l, .. } => (*k_r, *k_l),
        KEstimate::NotSeparatelyIdentifiable { k, .. } => (split(&f.k_r, k), split(&f.k_l, k)),
    };
    Nonsystematic {
        source: "straight_legs",
        runs_used: runs.len(),
        legs_used: f.legs,
        protocol,
        line_m,
        k_r: k_r.estimate,
        k_l: k_l.estimate,
        k_r_ci95: ci(&k_r),
        k_l_ci95: ci(&k_l),
        separately_identifiable: sep,
        identifiability: f.identifiability,
        detail,
    }
}

/// The straight-leg fit's k as reported: k_r and k_l when they are separable (`sep`), else
/// k = k_s/2 with the reason.
fn leg_k_detail(f: &LegFit, sep: bool) -> KEstimate {
    let method = format!(
        "straight legs: restricted maximum likelihood of the (x, y, θ) errors of {} legs with eq. 9 along each recorded leg plus the ground-truth noise of its two stop poses; residual scale and heading drift profiled out; k_r, k_l intervals by profile likelihood (REML deviance within χ²₁ of its minimum, the other k minimised out), k_s Wald on log k from the Fisher information",
        f.legs
    );
    if sep {
        return KEstimate::Separate {
            k_r: f.k_r,
            k_l: f.k_l,
            k_s: f.k_s,
            method,
        };
    }
    let half = Interval {
        estimate: f.k_s.estimate / 2.0,
        sd: f.k_s.sd / 2.0,
        lo: f.k_s.lo / 2.0,
        hi: f.k_s.hi / 2.0,
        level: f.k_s.level,
    };
    KEstimate::NotSeparatelyIdentifiable {
        k: half,
        k_s: f.k_s,
        reason: format!(
            "{method}. These legs do not separate k_r from k_l (Fisher correlation {:.3}); k = k_s/2 reported as both, with the profile-likelihood interval of each",
            f.identifiability.map_or(f64::NAN, |i| i.corr)
        ),
    }
}

/// The back-and-forth runs of the prevailing protocol with ground truth at both ends; None
/// (with a diagnosis) when there are fewer than 5.
fn back_and_forth_runs(
    m: &Measurements,
    warnings: &mut Vec<Diagnosis>,
) -> Option<(Vec<usize>, Protocol)> {
    let seg = &m.segmentation;
    let bnf = m.runs_with_error(RunKind::BackAndForth);
    if bnf.is_empty() {
        warnings.push(warn(Code::NoBackAndForth, "k_r, k_l not estimated: no back-and-forth runs with ground truth (the paper drives 30 on a 10 m line)"));
        return None;
    }
    let turn = bnf
        .iter()
        .filter(|&&i| seg.runs[i].protocol == Some(Protocol::TurnAround))
        .count();
    let protocol = if 2 * turn >= bnf.len() {
        Protocol::TurnAround
    } else {
        Protocol::Reverse
    };
    let used: Vec<usize> = bnf
        .into_iter()
        .filter(|&i| seg.runs[i].protocol == Some(protocol))
        .collect();
    if used.len() < 5 {
        warnings.push(warn(Code::TooFewRuns, format!(
            "k_r, k_l not estimated: {} back-and-forth run(s) found; at least 5 are needed (30 recommended)",
            used.len()
        )));
        return None;
    }
    Some((used, protocol))
}

/// k_r, k_l from the end errors of whole back-and-forth runs (when the straight legs are too
/// few), about the odometry with `params`.
fn from_back_and_forth(
    m: &Measurements,
    opt: &Options,
    params: &WheelParams,
    warnings: &mut Vec<Diagnosis>,
) -> Option<Nonsystematic> {
    let (used, protocol) = back_and_forth_runs(m, warnings)?;
    let errors: Vec<[f64; 3]> = used
        .iter()
        .filter_map(|&i| {
            let t = m.runs[i].truth_relative()?;
            let o = m.replay_end(params, m.runs[i].i0, m.runs[i].i1);
            Some([t.x - o.x, t.y - o.y, wrap_angle(t.theta - o.theta)])
        })
        .collect();
    let (mut a_r, mut a_l) = (Cov3::zeros(), Cov3::zeros());
    for &i in &used {
        let (r, l) = m.sensitivity(params, m.runs[i].i0, m.runs[i].i1);
        a_r += r;
        a_l += l;
    }
    a_r /= used.len() as f64;
    a_l /= used.len() as f64;
    let seg = &m.segmentation;
    let line_m = used.iter().filter_map(|&i| seg.runs[i].side_m).sum::<f64>() / used.len() as f64;
    match k_from_errors(&errors, &a_r, &a_l, protocol, opt) {
        Ok(est) => {
            let (k_r, k_l, sep) = match &est {
                KEstimate::Separate { k_r, k_l, .. } => (*k_r, *k_l, true),
                KEstimate::NotSeparatelyIdentifiable { k, .. } => (*k, *k, false),
            };
            let identifiability = crate::estimate::nonsys::identifiability(
                k_r.estimate.max(1e-15),
                k_l.estimate.max(1e-15),
                &a_r,
                &a_l,
                &ALL,
                used.len(),
            );
            Some(Nonsystematic {
                source: "back_and_forth_runs",
                runs_used: used.len(),
                legs_used: 0,
                protocol: Some(protocol),
                line_m,
                k_r: k_r.estimate,
                k_l: k_l.estimate,
                k_r_ci95: ci(&k_r),
                k_l_ci95: ci(&k_l),
                separately_identifiable: sep,
                identifiability,
                detail: est,
            })
        }
        Err(e) => {
            warnings.push(warn(
                Code::KEstimationFailed,
                format!("k_r, k_l not estimated: {e}"),
            ));
            None
        }
    }
}

/// k from back-and-forth end errors with the mean sensitivities `a_r`, `a_l` along the runs.
fn k_from_errors(
    errors: &[[f64; 3]],
    a_r: &Cov3,
    a_l: &Cov3,
    protocol: Protocol,
    opt: &Options,
) -> Result<KEstimate, crate::estimate::EstimateError> {
    // The reverse protocol separates k_r and k_l through the x–θ correlation; the closed
    // form k_d = k_s·ρ holds only on a straight true path, so use maximum likelihood with
    // A_r, A_l propagated along the (calibrated) recorded path instead.
    match protocol {
        Protocol::Reverse => ml(errors, &ALL, a_r, a_l, opt.level).map(|f| KEstimate::Separate {
            k_s: Interval::wald(
                f.k_r.estimate + f.k_l.estimate,
                (f.k_r.sd.powi(2) + f.k_l.sd.powi(2) + 2.0 * f.corr * f.k_r.sd * f.k_l.sd).max(0.0).sqrt(),
                opt.level,
            ),
            k_r: f.k_r,
            k_l: f.k_l,
            method: "reverse protocol: Gaussian maximum likelihood of (x, y, θ) end errors with eq. 9 along the recorded path; profile-likelihood intervals".into(),
        }),
        Protocol::TurnAround | Protocol::HandTurn => {
            estimate_k(errors, a_r, a_l, protocol, opt.level, opt.seed)
        }
    }
}
