//! UMBmark (Borenstein & Feng 1996) in the pipeline: E_b, E_d from the end errors of the CW
//! and CCW squares ([`crate::estimate::umbmark`]), a bootstrap interval over the runs, or a
//! model-based one (eq. 9 along each recorded run) when the runs are too few to resample.

use super::legs::ModelK;
use super::{ci, IntervalBasis, MethodEstimate};
use crate::calibrate::measurements::Measurements;
use crate::calibrate::pipeline::Options;
use crate::diagnosis::{warn, Code, Diagnosis};
use crate::estimate::umbmark::{
    umbmark, umbmark_bootstrap, umbmark_parametric, Resampling, Umbmark,
};
use crate::segment::RunKind;

/// What the UMBmark interval text says about its coverage (measured in docs/coverage.md).
pub const UMBMARK_APPROXIMATE: &str = "APPROXIMATE: covers the truth in only 55-79 % of simulated sessions with the run bootstrap (86-91 % model-based), because UMBmark's small-angle formulas bias E_b by about +0.0015 at 1-3 % errors and a bootstrap over 2-5 runs per direction is too narrow (docs/coverage.md); prefer the heading method's interval";

/// Bootstrap resamples (and parametric draws) of the UMBmark intervals.
const DRAWS: usize = 2000;

/// The intervals' draws: [`DRAWS`] from the analysis's seed at its level.
fn resampling(opt: &Options) -> Resampling {
    Resampling {
        reps: DRAWS,
        seed: opt.seed,
        level: opt.level,
    }
}

/// The squares UMBmark uses: CW and CCW runs with a measured final error.
fn squares(m: &Measurements) -> (Vec<usize>, Vec<usize>) {
    (
        m.runs_with_error(RunKind::SquareCw),
        m.runs_with_error(RunKind::SquareCcw),
    )
}

/// Final (x, y) errors of the runs `v`.
fn end_errors(m: &Measurements, v: &[usize]) -> Vec<[f64; 2]> {
    v.iter()
        .filter_map(|&i| m.runs[i].error())
        .map(|e| [e.x, e.y])
        .collect()
}

/// Mean side of the squares `cw` and `ccw`, and every side.
fn sides(m: &Measurements, cw: &[usize], ccw: &[usize]) -> (f64, Vec<f64>) {
    let sides: Vec<f64> = cw
        .iter()
        .chain(ccw)
        .filter_map(|&i| m.segmentation.runs[i].side_m)
        .collect();
    let side = sides.iter().sum::<f64>() / sides.len() as f64;
    (side, sides)
}

/// UMBmark's E_b, E_d with a bootstrap interval (none yet when the runs are too few).
pub fn estimate(
    m: &Measurements,
    opt: &Options,
    warnings: &mut Vec<Diagnosis>,
) -> (Option<MethodEstimate>, Option<Umbmark>) {
    let (cw, ccw) = squares(m);
    if cw.is_empty() || ccw.is_empty() {
        warnings.push(warn(Code::OneDirectionOnly, format!(
            "UMBmark not estimated: it needs CW and CCW square runs with ground truth (found {} CW, {} CCW)",
            cw.len(),
            ccw.len()
        )));
        return (None, None);
    }
    let (side, all) = sides(m, &cw, &ccw);
    if all.iter().any(|s| (s / side - 1.0).abs() > 0.05) {
        warnings.push(warn(
            Code::SquareSizesDiffer,
            "UMBmark: the squares differ in size by more than 5 %; their mean side is used",
        ));
    }
    let (ecw, eccw) = (end_errors(m, &cw), end_errors(m, &ccw));
    let b = opt.belief.wheelbase;
    let est = match umbmark(&ecw, &eccw, side, b) {
        Ok(u) => u,
        Err(e) => {
            warnings.push(warn(Code::UmbmarkFailed, format!("UMBmark failed: {e}")));
            return (None, None);
        }
    };
    let f = est.xy.factors();
    let (eb, ed, how, basis) = match umbmark_bootstrap(&ecw, &eccw, side, b, &resampling(opt)) {
        Ok((eb, ed)) => (
            ci(&eb),
            ci(&ed),
            format!("bootstrap over runs (2000 resamples), 95 % percentile; {UMBMARK_APPROXIMATE}"),
            IntervalBasis::Bootstrap,
        ),
        // Too few runs to resample: a model-based interval is made once k is known.
        Err(e) => (
            [f64::NAN; 2],
            [f64::NAN; 2],
            format!("none: {e}"),
            IntervalBasis::None,
        ),
    };
    (
        Some(MethodEstimate {
            e_b: f.e_b,
            e_d: f.e_d,
            e_b_ci95: eb,
            e_d_ci95: ed,
            runs_used: cw.len() + ccw.len(),
            params: opt.belief.corrected(f),
            uncertainty: how,
            interval_basis: basis,
        }),
        Some(est),
    )
}

/// Fills in a model-based interval when the runs were too few to resample: a parametric
/// bootstrap of the end errors with eq. 9 along each recorded run (UMBmark-corrected
/// parameters) and the k of `k`.
pub fn model_interval(
    u: &mut MethodEstimate,
    m: &Measurements,
    opt: &Options,
    k: &ModelK,
    warnings: &mut Vec<Diagnosis>,
) {
    if u.interval_basis != IntervalBasis::None {
        return;
    }
    let (cw, ccw) = squares(m);
    let (_, all) = sides(m, &cw, &ccw);
    let side = all.iter().sum::<f64>() / (cw.len() + ccw.len()) as f64;
    // Eq. 9 along each recorded run with the UMBmark-corrected parameters.
    let cov = |v: &[usize]| -> Vec<[[f64; 2]; 2]> {
        v.iter()
            .map(|&i| {
                let (a_r, a_l) = m.sensitivity(&u.params, m.runs[i].i0, m.runs[i].i1);
                let c = a_r * k.k.k_r + a_l * k.k.k_l;
                [[c[(0, 0)], c[(0, 1)]], [c[(1, 0)], c[(1, 1)]]]
            })
            .collect()
    };
    let label = &k.label;
    match umbmark_parametric(
        &end_errors(m, &cw),
        &end_errors(m, &ccw),
        &cov(&cw),
        &cov(&ccw),
        side,
        opt.belief.wheelbase,
        &resampling(opt),
    ) {
        Ok((eb, ed)) => {
            u.e_b_ci95 = ci(&eb);
            u.e_d_ci95 = ci(&ed);
            u.uncertainty = format!(
                "model-based: parametric bootstrap of the end errors with eq. 9 (2000 draws, 95 % percentile), {label}; {UMBMARK_APPROXIMATE}"
            );
            u.interval_basis = IntervalBasis::Model;
            warnings.push(warn(
                Code::IntervalModelBased,
                format!(
                    "UMBmark: {} CW and {} CCW run(s) are too few to resample; the E_b, E_d intervals come from the noise model with {label}",
                    cw.len(),
                    ccw.len()
                ),
            ));
        }
        Err(e) => warnings.push(warn(
            Code::IntervalUnavailable,
            format!("UMBmark: no interval ({}; model-based: {e})", u.uncertainty),
        )),
    }
}
