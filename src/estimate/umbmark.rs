//! UMBmark (Borenstein & Feng 1996) in the canonical convention of math.md §2: both squares
//! start at the origin heading +x, the CCW square lies in y ≥ 0, the CW square in y ≤ 0, errors
//! are true (absolute) − calculated. Also the exact position-based alternative: Gauss–Newton on
//! the four c.g. coordinates through the model's noise-free forward simulation.

use super::uncertainty::{mix_seed, percentile_interval, Interval};
use super::{gt, require_finite, EstimateError, Result};
use crate::model::execute::{Motion, NoiseConstants, Robot};
use crate::model::path::{commanded_end, polygon};
use crate::model::{Direction, ErrorFactors, Pose2, WheelParams};
use rand::{Rng, SeedableRng};
use serde::Serialize;
use std::f64::consts::FRAC_PI_2;

/// Expresses one run's return error in the run's own start frame (math.md §2, §9.1).
///
/// `start_true`/`end_true` are the externally measured poses, `start_calc`/`end_calc` the
/// odometry's. Each end is taken relative to its own start, so the run may start anywhere in
/// any heading; the error (true − calculated) is expressed in the true start frame.
/// `mirrored = true` flips a left-handed recording frame (y right, θ clockwise) into the
/// canonical right-handed one (y left, θ CCW).
pub fn canonical_error(
    start_true: Pose2,
    end_true: Pose2,
    start_calc: Pose2,
    end_calc: Pose2,
    mirrored: bool,
) -> Pose2 {
    let t = end_true.relative_to(&start_true);
    let c = end_calc.relative_to(&start_calc);
    let s = if mirrored { -1.0 } else { 1.0 };
    Pose2 {
        x: t.x - c.x,
        y: s * (t.y - c.y),
        theta: s * (t.theta - c.theta),
    }
}

/// α, β and the derived factors of one UMBmark form (x, y or averaged).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct UmbmarkForm {
    /// Type-A (wheelbase) per-turn error, rad; α > 0 means the robot under-turns.
    pub alpha: f64,
    /// Type-B (diameter) per-leg curvature, rad, CCW positive.
    pub beta: f64,
    /// Radius of the leg arc, R = (L/2)/sin(β/2) (infinite for β = 0).
    pub radius_m: f64,
    pub e_b: f64,
    pub e_d: f64,
}

impl UmbmarkForm {
    /// Belief-relative error factors.
    pub fn factors(&self) -> ErrorFactors {
        ErrorFactors {
            e_b: self.e_b,
            e_d: self.e_d,
        }
    }
}

/// Full UMBmark result.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Umbmark {
    pub cg_cw: [f64; 2],
    pub cg_ccw: [f64; 2],
    pub r_cw: f64,
    pub r_ccw: f64,
    /// E_max,syst = max(r_cg,cw, r_cg,ccw).
    pub e_max_syst: f64,
    pub x: UmbmarkForm,
    pub y: UmbmarkForm,
    /// Least-squares (averaged) form; use this one.
    pub xy: UmbmarkForm,
}

/// Turns (α, β) into (R, E_b, E_d) with Borenstein's formulas and the **nominal** (believed)
/// wheelbase `b` (math.md §2): u = b·sin(β/2)/L, E_d = (1+u)/(1−u), E_b = (π/2)/(π/2 − α).
pub fn form_from_angles(alpha: f64, beta: f64, side_m: f64, b: f64) -> UmbmarkForm {
    let sb = (beta / 2.0).sin();
    let u = b * sb / side_m;
    UmbmarkForm {
        alpha,
        beta,
        radius_m: if sb == 0.0 {
            f64::INFINITY
        } else {
            side_m / 2.0 / sb
        },
        e_b: FRAC_PI_2 / (FRAC_PI_2 - alpha),
        e_d: (1.0 + u) / (1.0 - u),
    }
}

fn centroid(e: &[[f64; 2]]) -> [f64; 2] {
    let n = e.len() as f64;
    [
        e.iter().map(|v| v[0]).sum::<f64>() / n,
        e.iter().map(|v| v[1]).sum::<f64>() / n,
    ]
}

fn check_inputs(cw: &[[f64; 2]], ccw: &[[f64; 2]], side_m: f64, b: f64) -> Result<()> {
    if cw.is_empty() || ccw.is_empty() {
        return Err(EstimateError::NotEnoughData(format!(
            "UMBmark needs at least one CW and one CCW run (got {} CW, {} CCW); 5 + 5 is the protocol",
            cw.len(),
            ccw.len()
        )));
    }
    if !(side_m > 0.0 && side_m.is_finite() && b > 0.0 && b.is_finite()) {
        return Err(EstimateError::InvalidInput(format!(
            "side length {side_m} m and wheelbase {b} m must be positive"
        )));
    }
    let flat: Vec<f64> = cw.iter().chain(ccw).flatten().copied().collect();
    require_finite("UMBmark return errors", &flat)
}

/// UMBmark from the CW and CCW return errors [ε_x, ε_y] (canonical convention, see
/// [`canonical_error`]) of an L×L square, with the wheelbase `b` believed during the test
/// (math.md §2).
pub fn umbmark(cw: &[[f64; 2]], ccw: &[[f64; 2]], side_m: f64, b: f64) -> Result<Umbmark> {
    check_inputs(cw, ccw, side_m, b)?;
    let (c, w) = (centroid(cw), centroid(ccw));
    let l4 = -4.0 * side_m;
    let ax = (c[0] + w[0]) / l4;
    let bx = (c[0] - w[0]) / l4;
    let ay = (c[1] - w[1]) / l4;
    let by = (c[1] + w[1]) / l4;
    let r_cw = c[0].hypot(c[1]);
    let r_ccw = w[0].hypot(w[1]);
    Ok(Umbmark {
        cg_cw: c,
        cg_ccw: w,
        r_cw,
        r_ccw,
        e_max_syst: r_cw.max(r_ccw),
        x: form_from_angles(ax, bx, side_m, b),
        y: form_from_angles(ay, by, side_m, b),
        xy: form_from_angles(0.5 * (ax + ay), 0.5 * (bx + by), side_m, b),
    })
}

/// The noise-free return errors [x_cw, y_cw, x_ccw, y_ccw] of the two squares predicted by the
/// model for belief-relative factors `f` (truth = belief.corrected(f)).
pub fn predicted_cg(
    f: ErrorFactors,
    side_m: f64,
    belief: &WheelParams,
    motion: &Motion,
) -> [f64; 4] {
    let robot = Robot {
        belief: *belief,
        truth: belief.corrected(f),
        noise: NoiseConstants::ZERO,
        motion: *motion,
    };
    let mut out = [0.0; 4];
    for (i, dir) in [Direction::Cw, Direction::Ccw].into_iter().enumerate() {
        let path = polygon(4, side_m, dir, true);
        let end = robot.drive_noise_free(&path);
        let cmd = commanded_end(&path);
        out[2 * i] = end.x - cmd.x;
        out[2 * i + 1] = end.y - cmd.y;
    }
    out
}

/// Result of the exact position-based fit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ExactFit {
    pub factors: ErrorFactors,
    pub iterations: usize,
    /// RMS of the four c.g. residuals, m.
    pub residual_rms_m: f64,
}

/// Exact position-based alternative to UMBmark (math.md §2): Gauss–Newton over (E_b, E_d) on
/// the four c.g. coordinates, with the model's exact forward simulation and central-difference
/// Jacobians; starts from the averaged UMBmark form.
pub fn exact_position_fit(
    cw: &[[f64; 2]],
    ccw: &[[f64; 2]],
    side_m: f64,
    belief: &WheelParams,
    motion: &Motion,
) -> Result<ExactFit> {
    let u = umbmark(cw, ccw, side_m, belief.wheelbase)?;
    let target = [u.cg_cw[0], u.cg_cw[1], u.cg_ccw[0], u.cg_ccw[1]];
    let mut p = [u.xy.e_b, u.xy.e_d];
    let resid = |p: [f64; 2]| {
        let m = predicted_cg(
            ErrorFactors {
                e_b: p[0],
                e_d: p[1],
            },
            side_m,
            belief,
            motion,
        );
        [
            m[0] - target[0],
            m[1] - target[1],
            m[2] - target[2],
            m[3] - target[3],
        ]
    };
    let rms = |r: &[f64; 4]| (r.iter().map(|v| v * v).sum::<f64>() / 4.0).sqrt();
    let mut r = resid(p);
    for it in 0..50 {
        let h = 1e-6;
        let mut jac = [[0.0; 2]; 4];
        for k in 0..2 {
            let mut pp = p;
            let mut pm = p;
            pp[k] += h;
            pm[k] -= h;
            let (rp, rm) = (resid(pp), resid(pm));
            for i in 0..4 {
                jac[i][k] = (rp[i] - rm[i]) / (2.0 * h);
            }
        }
        // Normal equations JᵀJ δ = −Jᵀ r.
        let mut a = [[0.0; 2]; 2];
        let mut g = [0.0; 2];
        for i in 0..4 {
            for k in 0..2 {
                g[k] += jac[i][k] * r[i];
                for l in 0..2 {
                    a[k][l] += jac[i][k] * jac[i][l];
                }
            }
        }
        let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
        if !gt(det.abs(), 0.0) || !det.is_finite() {
            return Err(EstimateError::Degenerate(
                "the c.g. coordinates do not determine (E_b, E_d) (singular Jacobian)".into(),
            ));
        }
        let d0 = -(a[1][1] * g[0] - a[0][1] * g[1]) / det;
        let d1 = -(-a[1][0] * g[0] + a[0][0] * g[1]) / det;
        p = [p[0] + d0, p[1] + d1];
        r = resid(p);
        if d0.abs() < 1e-14 && d1.abs() < 1e-14 {
            return Ok(ExactFit {
                factors: ErrorFactors {
                    e_b: p[0],
                    e_d: p[1],
                },
                iterations: it + 1,
                residual_rms_m: rms(&r),
            });
        }
        if !(p[0] > 0.0 && p[1] > 0.0) {
            return Err(EstimateError::NoConvergence(format!(
                "Gauss–Newton left the physical range (E_b {}, E_d {})",
                p[0], p[1]
            )));
        }
    }
    Ok(ExactFit {
        factors: ErrorFactors {
            e_b: p[0],
            e_d: p[1],
        },
        iterations: 50,
        residual_rms_m: rms(&r),
    })
}

/// How an interval is drawn: `reps` resamples from `seed`, percentile interval of `level`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Resampling {
    pub reps: usize,
    pub seed: u64,
    pub level: f64,
}

/// Bootstrap uncertainty of the averaged UMBmark form: runs are resampled with replacement
/// within each direction (needs ≥ 2 runs per direction). Returns (E_b, E_d) intervals.
pub fn umbmark_bootstrap(
    cw: &[[f64; 2]],
    ccw: &[[f64; 2]],
    side_m: f64,
    b: f64,
    r: &Resampling,
) -> Result<(Interval, Interval)> {
    let Resampling { reps, seed, level } = *r;
    let est = umbmark(cw, ccw, side_m, b)?;
    if cw.len() < 2 || ccw.len() < 2 {
        return Err(EstimateError::NotEnoughData(
            "the run bootstrap needs at least 2 CW and 2 CCW runs".into(),
        ));
    }
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(mix_seed(seed, 17, 0));
    let mut eb = Vec::with_capacity(reps);
    let mut ed = Vec::with_capacity(reps);
    let mut bc = vec![[0.0; 2]; cw.len()];
    let mut bw = vec![[0.0; 2]; ccw.len()];
    for _ in 0..reps {
        for v in bc.iter_mut() {
            *v = cw[rng.random_range(0..cw.len())];
        }
        for v in bw.iter_mut() {
            *v = ccw[rng.random_range(0..ccw.len())];
        }
        let u = umbmark(&bc, &bw, side_m, b)?;
        eb.push(u.xy.e_b);
        ed.push(u.xy.e_d);
    }
    Ok((
        percentile_interval(est.xy.e_b, &mut eb, level),
        percentile_interval(est.xy.e_d, &mut ed, level),
    ))
}

/// Model-based (parametric bootstrap) uncertainty of the averaged UMBmark form, for when
/// there are too few runs to resample: each run's end error is redrawn as
/// `e_i + L_i z` with `L_i L_iᵀ = cov_i` (its (x, y) covariance from the noise model, eq. 9
/// with k) and the estimate recomputed. Percentile intervals. Measurement noise of the
/// reference is not in `cov_i` (add it there if known).
pub fn umbmark_parametric(
    cw: &[[f64; 2]],
    ccw: &[[f64; 2]],
    cov_cw: &[[[f64; 2]; 2]],
    cov_ccw: &[[[f64; 2]; 2]],
    side_m: f64,
    b: f64,
    r: &Resampling,
) -> Result<(Interval, Interval)> {
    let Resampling { reps, seed, level } = *r;
    let est = umbmark(cw, ccw, side_m, b)?;
    if cov_cw.len() != cw.len() || cov_ccw.len() != ccw.len() {
        return Err(EstimateError::InvalidInput(
            "one covariance per run is needed".into(),
        ));
    }
    // Cholesky factors of the 2×2 covariances.
    let chol = |c: &[[f64; 2]; 2]| -> Result<[f64; 3]> {
        let l00 = c[0][0].max(0.0).sqrt();
        if !gt(l00, 0.0) || !c[0][1].is_finite() || !c[1][1].is_finite() {
            return Err(EstimateError::InvalidInput(
                "run covariance is not positive definite".into(),
            ));
        }
        let l10 = c[1][0] / l00;
        let l11 = (c[1][1] - l10 * l10).max(0.0).sqrt();
        Ok([l00, l10, l11])
    };
    let lc: Vec<[f64; 3]> = cov_cw.iter().map(chol).collect::<Result<_>>()?;
    let lw: Vec<[f64; 3]> = cov_ccw.iter().map(chol).collect::<Result<_>>()?;
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(mix_seed(seed, 23, 0));
    let normal = rand_distr::StandardNormal;
    let draw = |e: &[f64; 2], l: &[f64; 3], rng: &mut rand_pcg::Pcg64Mcg| -> [f64; 2] {
        let z0: f64 = rng.sample(normal);
        let z1: f64 = rng.sample(normal);
        [e[0] + l[0] * z0, e[1] + l[1] * z0 + l[2] * z1]
    };
    let (mut eb, mut ed) = (Vec::with_capacity(reps), Vec::with_capacity(reps));
    let mut bc = cw.to_vec();
    let mut bw = ccw.to_vec();
    for _ in 0..reps {
        for (v, (e, l)) in bc.iter_mut().zip(cw.iter().zip(&lc)) {
            *v = draw(e, l, &mut rng);
        }
        for (v, (e, l)) in bw.iter_mut().zip(ccw.iter().zip(&lw)) {
            *v = draw(e, l, &mut rng);
        }
        let u = umbmark(&bc, &bw, side_m, b)?;
        eb.push(u.xy.e_b);
        ed.push(u.xy.e_d);
    }
    Ok((
        percentile_interval(est.xy.e_b, &mut eb, level),
        percentile_interval(est.xy.e_d, &mut ed, level),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// First-order return errors (math.md §2) are inverted exactly by both forms.
    #[test]
    fn inverts_first_order_errors_by_hand() {
        let (l, a, b) = (4.0, 0.01, -0.02);
        let ccw = [2.0 * l * (b - a), 2.0 * l * (a - b)];
        let cw = [-2.0 * l * (a + b), -2.0 * l * (a + b)];
        let u = umbmark(&[cw, cw], &[ccw], l, 0.385).unwrap();
        for form in [u.x, u.y, u.xy] {
            assert!((form.alpha - a).abs() < 1e-15 && (form.beta - b).abs() < 1e-15);
        }
        assert!((u.xy.e_b - FRAC_PI_2 / (FRAC_PI_2 - 0.01)).abs() < 1e-15);
        let uu = 0.385 * (-0.01f64).sin() / 4.0;
        assert!((u.xy.e_d - (1.0 + uu) / (1.0 - uu)).abs() < 1e-15);
        assert!((u.r_ccw - (ccw[0].hypot(ccw[1]))).abs() < 1e-15);
        assert!((u.xy.radius_m - 2.0 / (-0.01f64).sin()).abs() < 1e-9);
        // β = 0: infinite radius, E_d = 1.
        let z = form_from_angles(0.0, 0.0, 4.0, 0.385);
        assert!(z.radius_m.is_infinite() && z.e_d == 1.0 && z.e_b == 1.0);
    }
}
