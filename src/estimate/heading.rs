//! The exact heading method (math.md §3): the final heading error of any run of straight legs
//! and spot turns is e = S·u + Φ·w (eq. H) with u = 2γ*/(E_b* b̂), w = 1/E_b* − 1, for
//! belief-relative factors. Closed form for the bidirectional polygon, least squares over any
//! runs (optionally with a gyro-bias column), and the encoder-sum form.

use super::uncertainty::{normal_quantile, Interval};
use super::{gt, lt, require_finite, EstimateError, Result};
use crate::model::path::{commanded_totals, Segment};
use crate::model::{ErrorFactors, WheelParams};
use nalgebra::{DMatrix, DVector};
use serde::Serialize;

/// One run as the heading method sees it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct HeadingRun {
    /// Signed total straight length S (reverse driving negative), m.
    pub straight_m: f64,
    /// Signed total commanded turning Φ, rad (CCW positive).
    pub turning_rad: f64,
    /// Final heading error θ_true − θ_cmd (unwrapped), rad.
    pub heading_error_rad: f64,
    /// Run duration, s (only used with the gyro-bias column).
    pub duration_s: f64,
    /// Belief wheel travel Σ|Δs_R|, Σ|Δs_L| (m), for the analytic noise model; see
    /// [`wheel_travel`].
    pub travel_r_m: f64,
    pub travel_l_m: f64,
}

impl HeadingRun {
    /// A run along a commanded `path` with the given heading error and duration.
    pub fn from_path(
        path: &[Segment],
        belief: &WheelParams,
        heading_error_rad: f64,
        duration_s: f64,
    ) -> Self {
        let (s, phi) = commanded_totals(path);
        let (tr, tl) = wheel_travel(path, belief);
        HeadingRun {
            straight_m: s,
            turning_rad: phi,
            heading_error_rad,
            duration_s,
            travel_r_m: tr,
            travel_l_m: tl,
        }
    }
}

/// Belief wheel travel (Σ|Δs_R|, Σ|Δs_L|) of a path: |ℓ| per leg plus |φ|·b̂/2 per turn.
pub fn wheel_travel(path: &[Segment], belief: &WheelParams) -> (f64, f64) {
    let t: f64 = path
        .iter()
        .map(|s| match *s {
            Segment::Straight { length_m } => length_m.abs(),
            Segment::SpotTurn { angle_rad } => angle_rad.abs() * belief.wheelbase / 2.0,
            Segment::Arc {
                length_m,
                angle_rad,
            } => length_m.abs().max(angle_rad.abs() * belief.wheelbase / 2.0),
            Segment::Hand { .. } => 0.0,
        })
        .sum();
    (t, t)
}

/// Factors from the model coefficients (u, w) of eq. H: E_b* = 1/(1+w), γ* = u·E_b*·b̂/2.
pub fn factors_from_uw(u: f64, w: f64, b_belief: f64) -> Result<ErrorFactors> {
    if !gt(1.0 + w, 0.0) {
        return Err(EstimateError::Degenerate(format!(
            "turning coefficient w = {w} gives no positive E_b"
        )));
    }
    let e_b = 1.0 / (1.0 + w);
    let gamma = u * e_b * b_belief / 2.0;
    if !lt(gamma.abs(), 1.0) {
        return Err(EstimateError::Degenerate(format!(
            "diameter coefficient gives |γ| = {} ≥ 1",
            gamma.abs()
        )));
    }
    Ok(ErrorFactors {
        e_b,
        e_d: ErrorFactors::e_d_from_gamma(gamma),
    })
}

/// Closed form for the bidirectional polygon (math.md §3.3): N legs of length L and total
/// commanded turning ±Φ per run (Φ = 2π for a square with 4 turns; (N−1)·2π/N without the final
/// turn). `e_ccw`, `e_cw` are the (mean) heading errors; `b_belief` the believed wheelbase.
/// E_b = 2Φ/(2Φ + e_ccw − e_cw), γ = (e_ccw + e_cw)·E_b·b/(4NL).
pub fn polygon_closed_form(
    e_ccw: f64,
    e_cw: f64,
    legs: usize,
    side_m: f64,
    total_turn_rad: f64,
    b_belief: f64,
) -> Result<ErrorFactors> {
    require_finite(
        "heading errors",
        &[e_ccw, e_cw, side_m, total_turn_rad, b_belief],
    )?;
    if legs == 0 || !gt(side_m, 0.0) || !gt(total_turn_rad, 0.0) || !gt(b_belief, 0.0) {
        return Err(EstimateError::InvalidInput(format!(
            "polygon needs legs ≥ 1, side > 0, total turning > 0 and wheelbase > 0 (got {legs}, {side_m}, {total_turn_rad}, {b_belief})"
        )));
    }
    let phi = total_turn_rad;
    let denom = 2.0 * phi + e_ccw - e_cw;
    if !gt(denom, 0.0) {
        return Err(EstimateError::Degenerate(format!(
            "2Φ + e_ccw − e_cw = {denom} ≤ 0: are the CW/CCW errors swapped or wrapped?"
        )));
    }
    let e_b = 2.0 * phi / denom;
    let gamma = (e_ccw + e_cw) * e_b * b_belief / (4.0 * legs as f64 * side_m);
    if !lt(gamma.abs(), 1.0) {
        return Err(EstimateError::Degenerate(format!(
            "|γ| = {} ≥ 1",
            gamma.abs()
        )));
    }
    Ok(ErrorFactors {
        e_b,
        e_d: ErrorFactors::e_d_from_gamma(gamma),
    })
}

/// UMBmark-language view of the heading estimate (math.md §3.3): per-turn error
/// α = (π/2)(1 − 1/E_b) and per-leg curvature β = 2γL/(E_b b̂).
pub fn alpha_beta(f: ErrorFactors, side_m: f64, b_belief: f64, turn_rad: f64) -> (f64, f64) {
    (
        turn_rad * (1.0 - 1.0 / f.e_b),
        2.0 * f.gamma() * side_m / (f.e_b * b_belief),
    )
}

/// One spot-turn leg, for the turn-leg estimate of E_b: the commanded turning Φ (belief
/// odometry) and the error e = Δθ_measured − Φ of the heading change over the leg alone, rad.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TurnLeg {
    pub turning_rad: f64,
    pub heading_error_rad: f64,
    /// Span the heading change was integrated over, s (for the gyro-bias propagation).
    pub duration_s: f64,
}

/// The turning coefficient w of eq. H (w = 1/E_b* − 1) from spot-turn legs alone.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TurnFit {
    pub w: f64,
    /// Standard error of w (residual variance, weights 1/|Φ|).
    pub w_se: f64,
    /// Residual degrees of freedom (legs − 1).
    pub dof: usize,
}

/// Fits e_j = Φ_j w + ε_j over spot-turn legs by weighted least squares with Var ε_j ∝ |Φ_j|
/// (a spot turn's slip grows with its wheel travel |Φ|b/2): w = Σ sgn(Φ_j) e_j / Σ|Φ_j|.
/// A leg is free of the straight-leg term S·u, so w is not blurred by the heading random
/// walk of the straights that dominates whole-run heading errors (about 5× tighter on the
/// paper's protocol).
pub fn turn_legs_fit(legs: &[TurnLeg]) -> Result<TurnFit> {
    if legs.len() < 2 {
        return Err(EstimateError::NotEnoughData(format!(
            "the turn-leg fit needs at least 2 spot turns (got {})",
            legs.len()
        )));
    }
    let mut sum_abs = 0.0;
    let mut num = 0.0;
    for l in legs {
        require_finite("turn leg", &[l.turning_rad, l.heading_error_rad])?;
        if !gt(l.turning_rad.abs(), 1e-3) {
            return Err(EstimateError::InvalidInput(format!(
                "spot-turn leg with no turning ({} rad)",
                l.turning_rad
            )));
        }
        sum_abs += l.turning_rad.abs();
        num += l.turning_rad.signum() * l.heading_error_rad;
    }
    let w = num / sum_abs;
    let dof = legs.len() - 1;
    let ss: f64 = legs
        .iter()
        .map(|l| (l.heading_error_rad - l.turning_rad * w).powi(2) / l.turning_rad.abs())
        .sum();
    let w_se = (ss / dof as f64 / sum_abs).sqrt();
    Ok(TurnFit { w, w_se, dof })
}

/// The straight-leg coefficient u of eq. H from whole runs with the turning coefficient w
/// fixed: e_i − Φ_i w = S_i u + ε_i, ordinary least squares. Returns (u, standard error, dof);
/// the standard error includes the uncertainty of w (`w_se`) propagated through the fit.
pub fn straight_coefficient(runs: &[HeadingRun], w: f64, w_se: f64) -> Result<(f64, f64, usize)> {
    if runs.len() < 2 {
        return Err(EstimateError::NotEnoughData(format!(
            "the straight-leg coefficient needs at least 2 runs (got {})",
            runs.len()
        )));
    }
    let (mut ss, mut sy, mut sp) = (0.0, 0.0, 0.0);
    for r in runs {
        require_finite(
            "heading run",
            &[r.straight_m, r.turning_rad, r.heading_error_rad],
        )?;
        ss += r.straight_m * r.straight_m;
        sy += r.straight_m * (r.heading_error_rad - r.turning_rad * w);
        sp += r.straight_m * r.turning_rad;
    }
    if !gt(ss, 0.0) {
        return Err(EstimateError::Degenerate(
            "no run has straight legs: E_d is not observable".into(),
        ));
    }
    let u = sy / ss;
    let dof = runs.len() - 1;
    let rss: f64 = runs
        .iter()
        .map(|r| (r.heading_error_rad - r.turning_rad * w - r.straight_m * u).powi(2))
        .sum();
    let var = rss / dof as f64 / ss + (sp / ss).powi(2) * w_se * w_se;
    Ok((u, var.sqrt(), dof))
}

/// A run's heading change seen by the gyro (bias removed) and by the ground truth, rad, and
/// the time the gyro was integrated over, s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TurnPair {
    pub gyro_rad: f64,
    pub truth_rad: f64,
    pub duration_s: f64,
}

/// The gyro's scale-factor error s (the gyro reports (1 + s) × the true rate) from runs seen
/// by both: gyro − truth = s·truth + ε, least squares through the origin, Student-t interval
/// from the residuals, widened by the bias estimate's standard error `bias_se` (rad/s): an
/// error δb in the bias adds δb·T to every turn, the same in every turn and so not in the
/// residuals, and moves s by δb·Σ truth·T / Σ truth² (as large as the residuals' part when
/// the turns all go one way: without it, 3 runs of one direction covered 66 of 80,
/// docs/coverage.md). Needs 3 runs and at least a quarter turn of total rotation.
pub fn gyro_scale_error(pairs: &[TurnPair], bias_se: f64, level: f64) -> Result<Interval> {
    if pairs.len() < 3 {
        return Err(EstimateError::NotEnoughData(format!(
            "the gyro scale needs at least 3 runs with gyro and ground truth (got {})",
            pairs.len()
        )));
    }
    let (mut tt, mut td, mut t_dur) = (0.0, 0.0, 0.0);
    for p in pairs {
        require_finite("turn pair", &[p.gyro_rad, p.truth_rad, p.duration_s])?;
        tt += p.truth_rad * p.truth_rad;
        td += p.truth_rad * (p.gyro_rad - p.truth_rad);
        t_dur += p.truth_rad * p.duration_s;
    }
    require_finite("gyro bias standard error", &[bias_se])?;
    if !gt(tt, std::f64::consts::FRAC_PI_2.powi(2)) {
        return Err(EstimateError::Degenerate(
            "the runs turn too little to measure the gyro scale".into(),
        ));
    }
    let s = td / tt;
    let dof = pairs.len() - 1;
    let rss: f64 = pairs
        .iter()
        .map(|p| (p.gyro_rad - p.truth_rad - s * p.truth_rad).powi(2))
        .sum();
    // The residuals' part on Student's t; the bias's (from many standstill samples) normal.
    let (sd_res, sd_bias) = ((rss / dof as f64 / tt).sqrt(), (t_dur / tt * bias_se).abs());
    let sd = sd_res.hypot(sd_bias);
    let h = (super::uncertainty::student_quantile(0.5 + level / 2.0, dof as f64) * sd_res)
        .hypot(super::uncertainty::normal_quantile(0.5 + level / 2.0) * sd_bias);
    Ok(Interval {
        estimate: s,
        sd,
        lo: s - h,
        hi: s + h,
        level,
    })
}

/// The heading method from legs and runs: E_b from the spot-turn legs' gyro heading changes
/// (w of eq. H, free of the straights' heading random walk), E_d from the whole runs with w
/// fixed (u of eq. H). Student-t intervals from each fit's residuals, the uncertainty of w
/// carried into u, both widened by the gyro-bias standard error.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TurnLegEstimate {
    pub factors: ErrorFactors,
    pub e_b_ci95: [f64; 2],
    pub e_d_ci95: [f64; 2],
    /// How the intervals were made (for the report).
    pub how: String,
}

pub fn turn_leg_estimate(
    turns: &[TurnLeg],
    runs: &[HeadingRun],
    b: f64,
    bias_se: f64,
    level: f64,
) -> Result<TurnLegEstimate> {
    use super::uncertainty::student_quantile;
    let tf = turn_legs_fit(turns)?;
    let (u, u_se, u_dof) = straight_coefficient(runs, tf.w, tf.w_se)?;
    let factors = factors_from_uw(u, tf.w, b)?;
    // The bias estimate's error δb adds δb·T to every heading change: refit with the errors
    // shifted by one standard error, add the change in quadrature.
    let (dw, du) = if bias_se > 0.0 {
        let st: Vec<TurnLeg> = turns
            .iter()
            .map(|l| TurnLeg {
                heading_error_rad: l.heading_error_rad + bias_se * l.duration_s,
                ..*l
            })
            .collect();
        let sr = bias_shifted(runs, bias_se);
        let w2 = turn_legs_fit(&st)?.w;
        let (u2, _, _) = straight_coefficient(&sr, w2, tf.w_se)?;
        ((w2 - tf.w).abs(), (u2 - u).abs())
    } else {
        (0.0, 0.0)
    };
    let p = 0.5 + level / 2.0;
    let hw = (student_quantile(p, tf.dof as f64) * tf.w_se).hypot(normal_quantile(p) * dw);
    let hu = (student_quantile(p, u_dof as f64) * u_se).hypot(normal_quantile(p) * du);
    let e_b_at = |w: f64| 1.0 / (1.0 + w);
    let e_d_at = |u: f64| factors_from_uw(u, tf.w, b).map(|f| f.e_d);
    let (d_lo, d_hi) = (e_d_at(u - hu)?, e_d_at(u + hu)?);
    Ok(TurnLegEstimate {
        factors,
        e_b_ci95: [e_b_at(tf.w + hw), e_b_at(tf.w - hw)],
        e_d_ci95: [d_lo.min(d_hi), d_lo.max(d_hi)],
        how: format!(
            "E_b from {} spot-turn legs (gyro, weighted least squares, Student t with {} dof), E_d from {} runs with E_b fixed (Student t with {} dof){}",
            turns.len(),
            tf.dof,
            runs.len(),
            u_dof,
            if bias_se > 0.0 {
                format!(", both combined with the gyro-bias standard error {bias_se:.1e} rad/s")
            } else {
                String::new()
            }
        ),
    })
}

/// The runs with every heading error shifted by `bias_se`·T: how a gyro-bias error of one
/// standard error moves them (the bias estimate is common to every run, so the residuals
/// cannot show it; the fits are redone on the shifted errors and the change added in
/// quadrature).
pub fn bias_shifted(runs: &[HeadingRun], bias_se: f64) -> Vec<HeadingRun> {
    runs.iter()
        .map(|r| HeadingRun {
            heading_error_rad: r.heading_error_rad + bias_se * r.duration_s,
            ..*r
        })
        .collect()
}

/// Least-squares heading fit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HeadingFit {
    pub factors: ErrorFactors,
    pub u: f64,
    pub w: f64,
    /// Gyro bias b_g in rad/s (only with the bias column).
    pub gyro_bias_radps: Option<f64>,
    /// Residual standard deviation of the heading errors, rad (NaN when there are no residual
    /// degrees of freedom).
    pub residual_sd_rad: f64,
    /// Residual degrees of freedom (runs − coefficients).
    pub dof: usize,
}

/// Least squares over any set of runs (math.md §3.4): e_i = S_i u + Φ_i w (+ T_i b_g).
/// Needs runs with turning in both directions (or different S/Φ ratios), and one more run
/// for the bias column.
pub fn least_squares(runs: &[HeadingRun], b_belief: f64, gyro_bias: bool) -> Result<HeadingFit> {
    let p = if gyro_bias { 3 } else { 2 };
    if runs.len() < p {
        return Err(EstimateError::NotEnoughData(format!(
            "the heading least squares needs at least {p} runs (got {}); drive CW and CCW",
            runs.len()
        )));
    }
    let mut x = DMatrix::<f64>::zeros(runs.len(), p);
    let mut y = DVector::<f64>::zeros(runs.len());
    for (i, r) in runs.iter().enumerate() {
        require_finite(
            "heading run",
            &[
                r.straight_m,
                r.turning_rad,
                r.heading_error_rad,
                r.duration_s,
            ],
        )?;
        x[(i, 0)] = r.straight_m;
        x[(i, 1)] = r.turning_rad;
        if gyro_bias {
            x[(i, 2)] = r.duration_s;
        }
        y[i] = r.heading_error_rad;
    }
    let coef = solve_ls(&x, &y)?;
    let resid = &y - &x * &coef;
    let dof = runs.len() - p;
    let residual_sd_rad = if dof > 0 {
        (resid.norm_squared() / dof as f64).sqrt()
    } else {
        f64::NAN
    };
    Ok(HeadingFit {
        factors: factors_from_uw(coef[0], coef[1], b_belief)?,
        u: coef[0],
        w: coef[1],
        gyro_bias_radps: gyro_bias.then(|| coef[2]),
        residual_sd_rad,
        dof,
    })
}

fn solve_ls(x: &DMatrix<f64>, y: &DVector<f64>) -> Result<DVector<f64>> {
    // Column scaling keeps the SVD rank test meaningful for mixed units (m, rad, s).
    let scale: Vec<f64> = (0..x.ncols())
        .map(|j| x.column(j).norm().max(f64::MIN_POSITIVE))
        .collect();
    let mut xs = x.clone();
    for (j, s) in scale.iter().enumerate() {
        xs.column_mut(j).scale_mut(1.0 / s);
    }
    let svd = xs.clone().svd(true, true);
    let smax = svd.singular_values.max();
    let smin = svd.singular_values.min();
    if !gt(smin, 1e-10 * smax) {
        return Err(EstimateError::Degenerate(
            "runs do not separate the straight-leg and turning effects; drive both CW and CCW \
             (or vary the ratio of straight length to turning)"
                .into(),
        ));
    }
    let c = svd
        .solve(y, 1e-12 * smax)
        .map_err(|e| EstimateError::Degenerate(e.to_string()))?;
    Ok(DVector::from_iterator(
        c.len(),
        c.iter().zip(&scale).map(|(v, s)| v / s),
    ))
}

/// One run for the encoder-sum form: total commanded wheel rotations and the true heading
/// change (gyro or external), all unwrapped.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EncoderRun {
    pub sum_dphi_r: f64,
    pub sum_dphi_l: f64,
    pub dtheta_true_rad: f64,
    pub duration_s: f64,
}

/// Encoder-sum fit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EncoderFit {
    /// c_R = r_R/b, c_L = r_L/b (1/1 units: rad of heading per rad of wheel).
    pub c_r: f64,
    pub c_l: f64,
    pub gyro_bias_radps: Option<f64>,
    pub factors: ErrorFactors,
}

/// Directly from encoder sums (math.md §3.4, Antonelli's orientation step):
/// Δθ_i = c_R ΣΔφ_R,i − c_L ΣΔφ_L,i (+ T_i b_g). Belief-relative factors, assuming the mean
/// ratio (r_R/r̂_R + r_L/r̂_L)/2 = 1 (scale is unobservable):
/// E_d* = (c_R r̂_L)/(c_L r̂_R), E_b* = 2/(b̂ (c_R/r̂_R + c_L/r̂_L)).
pub fn from_encoder_sums(
    runs: &[EncoderRun],
    belief: &WheelParams,
    gyro_bias: bool,
) -> Result<EncoderFit> {
    let p = if gyro_bias { 3 } else { 2 };
    if runs.len() < p {
        return Err(EstimateError::NotEnoughData(format!(
            "the encoder-sum fit needs at least {p} runs with turning in both directions (got {})",
            runs.len()
        )));
    }
    let mut x = DMatrix::<f64>::zeros(runs.len(), p);
    let mut y = DVector::<f64>::zeros(runs.len());
    for (i, r) in runs.iter().enumerate() {
        require_finite(
            "encoder run",
            &[r.sum_dphi_r, r.sum_dphi_l, r.dtheta_true_rad, r.duration_s],
        )?;
        x[(i, 0)] = r.sum_dphi_r;
        x[(i, 1)] = -r.sum_dphi_l;
        if gyro_bias {
            x[(i, 2)] = r.duration_s;
        }
        y[i] = r.dtheta_true_rad;
    }
    let c = solve_ls(&x, &y)?;
    let (c_r, c_l) = (c[0], c[1]);
    if !(c_r > 0.0 && c_l > 0.0) {
        return Err(EstimateError::Degenerate(format!(
            "non-positive wheel coefficients c_R = {c_r}, c_L = {c_l}"
        )));
    }
    let (rr, rl, b) = (belief.r_right, belief.r_left, belief.wheelbase);
    Ok(EncoderFit {
        c_r,
        c_l,
        gyro_bias_radps: gyro_bias.then(|| c[2]),
        factors: ErrorFactors {
            e_b: 2.0 / (b * (c_r / rr + c_l / rl)),
            e_d: (c_r * rl) / (c_l * rr),
        },
    })
}

/// Analytic uncertainty of the heading least squares (math.md §3.5).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct HeadingUncertainty {
    pub e_b: Interval,
    pub e_d: Interval,
    /// Correlation of the E_b and E_d estimates.
    pub corr: f64,
    /// "known k (exact Gaussian)" or "residual variance (Student t)".
    pub method: &'static str,
}

/// Uncertainty of the heading LS (no bias column). With `k = Some((k_r, k_l))` the per-run
/// heading variance σ_i² = (k_r Σ|Δs_R| + k_l Σ|Δs_L|)/b̂² is known and the (u, w) estimate is
/// exactly Gaussian (weighted LS covariance; the E_b interval maps the exact w interval
/// through the monotone 1/(1+w), E_d uses the delta method). With `k = None` the residual
/// variance is used with Student-t quantiles (needs more runs than 2).
pub fn heading_uncertainty(
    runs: &[HeadingRun],
    b_belief: f64,
    k: Option<(f64, f64)>,
    level: f64,
) -> Result<HeadingUncertainty> {
    if runs.len() < 2 {
        return Err(EstimateError::NotEnoughData(
            "uncertainty needs at least 2 runs".into(),
        ));
    }
    let (a, g) = weighted_normal_equations(runs, b_belief, k)?;
    let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
    if !gt(det, 0.0) {
        return Err(EstimateError::Degenerate(
            "runs do not separate straight and turning effects".into(),
        ));
    }
    let mut cov = [
        [a[1][1] / det, -a[0][1] / det],
        [-a[1][0] / det, a[0][0] / det],
    ];
    let u = cov[0][0] * g[0] + cov[0][1] * g[1];
    let w = cov[1][0] * g[0] + cov[1][1] * g[1];
    let (quant, method) = match k {
        Some(_) => (
            normal_quantile(0.5 + level / 2.0),
            "known k (exact Gaussian)",
        ),
        None => residual_scaled(runs, u, w, &mut cov, level)?,
    };
    let f = factors_from_uw(u, w, b_belief)?;
    let (e_b, e_d, cov_be) = factor_intervals(f, u, w, b_belief, &cov, quant, level);
    let (eb_sd, ed_sd) = (e_b.sd, e_d.sd);
    Ok(HeadingUncertainty {
        e_b,
        e_d,
        corr: if eb_sd > 0.0 && ed_sd > 0.0 {
            cov_be / (eb_sd * ed_sd)
        } else {
            0.0
        },
        method,
    })
}

/// The weighted normal equations (A, g) for (u, w): weights 1/σ_i² with known `k`, else 1.
fn weighted_normal_equations(
    runs: &[HeadingRun],
    b_belief: f64,
    k: Option<(f64, f64)>,
) -> Result<([[f64; 2]; 2], [f64; 2])> {
    let var_i = |r: &HeadingRun| match k {
        Some((kr, kl)) => (kr * r.travel_r_m + kl * r.travel_l_m) / (b_belief * b_belief),
        None => 1.0,
    };
    let (mut a, mut g) = ([[0.0; 2]; 2], [0.0; 2]);
    for r in runs {
        let v = var_i(r);
        if !gt(v, 0.0) {
            return Err(EstimateError::InvalidInput(
                "known-k uncertainty needs k_r, k_l and wheel travel > 0".into(),
            ));
        }
        let xr = [r.straight_m, r.turning_rad];
        for i in 0..2 {
            g[i] += xr[i] * r.heading_error_rad / v;
            for j in 0..2 {
                a[i][j] += xr[i] * xr[j] / v;
            }
        }
    }
    Ok((a, g))
}

/// Scales `cov` by the residual variance of (u, w); returns the Student-t quantile and the
/// method's name.
fn residual_scaled(
    runs: &[HeadingRun],
    u: f64,
    w: f64,
    cov: &mut [[f64; 2]; 2],
    level: f64,
) -> Result<(f64, &'static str)> {
    let dof = runs.len() as f64 - 2.0;
    if dof < 1.0 {
        return Err(EstimateError::NotEnoughData(
            "without k the residual variance needs at least 3 runs".into(),
        ));
    }
    let rss: f64 = runs
        .iter()
        .map(|r| (r.heading_error_rad - r.straight_m * u - r.turning_rad * w).powi(2))
        .sum();
    let s2 = rss / dof;
    for row in cov.iter_mut() {
        for c in row.iter_mut() {
            *c *= s2;
        }
    }
    Ok((
        super::uncertainty::student_quantile(0.5 + level / 2.0, dof),
        "residual variance (Student t)",
    ))
}

/// The E_b and E_d intervals from the (u, w) covariance, and the covariance of E_b and E_d.
fn factor_intervals(
    f: ErrorFactors,
    u: f64,
    w: f64,
    b_belief: f64,
    cov: &[[f64; 2]; 2],
    quant: f64,
    level: f64,
) -> (Interval, Interval, f64) {
    let sd_w = cov[1][1].sqrt();
    // E_b = 1/(1+w): exact interval by monotone mapping.
    let eb_sd = f.e_b * f.e_b * sd_w;
    let (w_lo, w_hi) = (w - quant * sd_w, w + quant * sd_w);
    let e_b = Interval {
        estimate: f.e_b,
        sd: eb_sd,
        lo: 1.0 / (1.0 + w_hi),
        hi: 1.0 / (1.0 + w_lo),
        level,
    };
    // γ = u E_b b/2 = u b / (2(1+w)); E_d = (1+γ)/(1−γ). Delta method.
    let gamma = f.gamma();
    let dg_du = b_belief / (2.0 * (1.0 + w));
    let dg_dw = -u * b_belief / (2.0 * (1.0 + w).powi(2));
    let ded_dg = 2.0 / (1.0 - gamma).powi(2);
    let j_ed = [ded_dg * dg_du, ded_dg * dg_dw];
    let j_eb = [0.0, -f.e_b * f.e_b];
    let q = |x: [f64; 2], y: [f64; 2]| {
        x[0] * (cov[0][0] * y[0] + cov[0][1] * y[1]) + x[1] * (cov[1][0] * y[0] + cov[1][1] * y[1])
    };
    let var_ed = q(j_ed, j_ed);
    let cov_be = q(j_eb, j_ed);
    let ed_sd = var_ed.sqrt();
    let e_d = Interval {
        estimate: f.e_d,
        sd: ed_sd,
        lo: f.e_d - quant * ed_sd,
        hi: f.e_d + quant * ed_sd,
        level,
    };
    (e_b, e_d, cov_be)
}

#[cfg(test)]
mod tests {

    #[test]
    fn gyro_scale_error_by_hand() {
        // truth 2π, −2π, π; gyro reads 1.004×truth plus 0.001, −0.002, 0.0005.
        let tau = std::f64::consts::TAU;
        let t = [tau, -tau, 0.5 * tau];
        let noise = [0.001, -0.002, 0.0005];
        let pairs: Vec<TurnPair> = t
            .iter()
            .zip(&noise)
            .map(|(&t, &n)| TurnPair {
                gyro_rad: 1.004 * t + n,
                truth_rad: t,
                duration_s: 10.0 * t.abs(),
            })
            .collect();
        let iv = gyro_scale_error(&pairs, 0.0, 0.95).unwrap();
        let tt = 2.25 * tau * tau;
        let s = 0.004 + (tau * 0.001 + tau * 0.002 + 0.5 * tau * 0.0005) / tt;
        assert!((iv.estimate - s).abs() < 1e-15, "{}", iv.estimate);
        let rss: f64 = t
            .iter()
            .zip(&noise)
            .map(|(t, n)| (0.004 * t + n - s * t).powi(2))
            .sum();
        let sd = (rss / 2.0 / tt).sqrt();
        assert!((iv.sd - sd).abs() < 1e-15);
        // Student t, 2 dof, 97.5 %: 4.302653.
        assert!(((iv.hi - iv.estimate) / sd - 4.302653).abs() < 1e-5);
        // A bias error δb moves s by δb·Σ truth·T / Σ truth²: here 10·(2π·2π − 2π·2π + π·π)/tt.
        let b_se = 1e-4;
        let with_bias = gyro_scale_error(&pairs, b_se, 0.95).unwrap();
        let ds = 10.0 * (0.5 * tau).powi(2) / tt * b_se;
        assert_eq!(with_bias.estimate, iv.estimate);
        assert!((with_bias.sd - (sd * sd + ds * ds).sqrt()).abs() < 1e-15);
        assert!(gyro_scale_error(&pairs[..2], 0.0, 0.95).is_err());
        let small: Vec<TurnPair> = pairs
            .iter()
            .map(|p| TurnPair {
                gyro_rad: p.gyro_rad * 0.1,
                truth_rad: p.truth_rad * 0.1,
                ..*p
            })
            .collect();
        assert!(gyro_scale_error(&small, 0.0, 0.95).is_err());
    }

    #[test]
    fn turn_legs_fit_by_hand() {
        // Φ = +π/2, −π/2, +π; e = 0.01, −0.012, 0.021.
        let h = std::f64::consts::FRAC_PI_2;
        let legs = [
            TurnLeg {
                turning_rad: h,
                heading_error_rad: 0.01,
                duration_s: 3.0,
            },
            TurnLeg {
                turning_rad: -h,
                heading_error_rad: -0.012,
                duration_s: 3.0,
            },
            TurnLeg {
                turning_rad: 2.0 * h,
                heading_error_rad: 0.021,
                duration_s: 5.0,
            },
        ];
        let f = turn_legs_fit(&legs).unwrap();
        // w = (0.01 + 0.012 + 0.021) / (2π) = 0.043 / 6.283185307
        let w = 0.043 / std::f64::consts::TAU;
        assert!((f.w - w).abs() < 1e-15, "{}", f.w);
        // residuals 0.01 − h w, −0.012 + h w, 0.021 − 2h w; weights 1/h, 1/h, 1/(2h)
        let r = [0.01 - h * w, -0.012 + h * w, 0.021 - 2.0 * h * w];
        let ss = r[0] * r[0] / h + r[1] * r[1] / h + r[2] * r[2] / (2.0 * h);
        let se = (ss / 2.0 / (4.0 * h)).sqrt();
        assert!((f.w_se - se).abs() < 1e-15, "{} vs {se}", f.w_se);
        assert_eq!(f.dof, 2);
        assert!(turn_legs_fit(&legs[..1]).is_err());
        let flat = [
            legs[0],
            TurnLeg {
                turning_rad: 0.0,
                ..legs[1]
            },
        ];
        assert!(turn_legs_fit(&flat).is_err());
    }

    #[test]
    fn straight_coefficient_by_hand() {
        let run = |s: f64, phi: f64, e: f64| HeadingRun {
            straight_m: s,
            turning_rad: phi,
            heading_error_rad: e,
            duration_s: 100.0,
            travel_r_m: s.abs(),
            travel_l_m: s.abs(),
        };
        // w = 0.002: e − Φw = 0.0100 − 0.002π, 0.0110 + 0.004π, 0.0205 − 0.004π with S = 10, 10, 20.
        let pi = std::f64::consts::PI;
        let runs = [
            run(10.0, pi, 0.0100),
            run(10.0, -2.0 * pi, 0.0110),
            run(20.0, 2.0 * pi, 0.0205),
        ];
        let (u, se, dof) = straight_coefficient(&runs, 0.002, 0.0).unwrap();
        let y = [
            0.0100 - 0.002 * pi,
            0.0110 + 0.004 * pi,
            0.0205 - 0.004 * pi,
        ];
        let want = (10.0 * y[0] + 10.0 * y[1] + 20.0 * y[2]) / 600.0;
        assert!((u - want).abs() < 1e-15);
        let rss: f64 = [10.0, 10.0, 20.0]
            .iter()
            .zip(&y)
            .map(|(s, y)| (y - s * want).powi(2))
            .sum();
        assert!((se - (rss / 2.0 / 600.0).sqrt()).abs() < 1e-15);
        assert_eq!(dof, 2);
        // The uncertainty of w adds (ΣSΦ/ΣS²)² var(w): ΣSΦ = 10π − 20π + 40π = 30π.
        let (_, se2, _) = straight_coefficient(&runs, 0.002, 1e-3).unwrap();
        let extra = (30.0 * pi / 600.0 * 1e-3).powi(2);
        assert!((se2 * se2 - se * se - extra).abs() < 1e-15);
    }
    use super::*;
    use std::f64::consts::{PI, TAU};

    #[test]
    fn closed_form_by_hand() {
        let f = polygon_closed_form(0.1, -0.2, 4, 4.0, TAU, 0.4).unwrap();
        let e_b = 4.0 * PI / (4.0 * PI + 0.3);
        assert!((f.e_b - e_b).abs() < 1e-15);
        let gamma = -0.1 * e_b * 0.4 / 64.0;
        assert!((f.gamma() - gamma).abs() < 1e-15);
        // LS over the two runs agrees; u, w by hand.
        let run = |phi: f64, e: f64| HeadingRun {
            straight_m: 16.0,
            turning_rad: phi,
            heading_error_rad: e,
            duration_s: 0.0,
            travel_r_m: 16.0,
            travel_l_m: 16.0,
        };
        let ls = least_squares(&[run(TAU, 0.1), run(-TAU, -0.2)], 0.4, false).unwrap();
        assert!((ls.u - (-0.1 / 32.0)).abs() < 1e-15 && (ls.w - 0.3 / (2.0 * TAU)).abs() < 1e-15);
        assert!((ls.factors.e_b - e_b).abs() < 1e-14);
    }
}
