//! Test-track design (paper §3.3–3.4, §4; math.md §5): the per-leg orientation error budget
//! (Fig. 3), its relative size (Fig. 4/8) and the design rule, and the Monte Carlo study of
//! calibration-square size (Fig. 5, Table 1) with SPSS-style t-tests and a recommendation.

use crate::estimate::heading::polygon_closed_form;
use crate::estimate::umbmark::umbmark;
use crate::estimate::uncertainty::mix_seed;
use crate::model::execute::{Motion, NoiseConstants};
use crate::model::path::{commanded_end, commanded_totals, polygon, wheel_rotations};
use crate::model::{Direction, ErrorFactors, Geometry, Pose2, Segment, WheelParams};
use crate::stats::{self, SpssTTest};
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use rayon::prelude::*;
use serde::Serialize;
use std::f64::consts::TAU;

// ---------------------------------------------------------------------------------------------
// Per-leg error budget (math.md §5.1, §5.2)

/// Orientation error of one straight leg of a square.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LegError {
    pub side_m: f64,
    /// |θ_sys| = 2|γ|L/(E_b b_n), degrees.
    pub systematic_deg: f64,
    /// σ_θ = √((k_r + k_l)L)/b_n, degrees.
    pub nonsystematic_sd_deg: f64,
    /// |θ_sys| + 1σ, degrees (the paper's "3.43° at 4 m").
    pub total_deg: f64,
    /// ρ = |θ_sys|/(|θ_sys| + σ_θ) (Fig. 4).
    pub relative_size: f64,
}

/// Per-leg error budget for side `side_m` (math.md §5.1–5.2), with the nominal wheelbase `b_n`.
pub fn leg_error(side_m: f64, f: ErrorFactors, k: NoiseConstants, b_n: f64) -> LegError {
    let sys = 2.0 * f.gamma().abs() * side_m / (f.e_b * b_n);
    let sd = ((k.k_r + k.k_l) * side_m).sqrt() / b_n;
    let total = sys + sd;
    LegError {
        side_m,
        systematic_deg: sys.to_degrees(),
        nonsystematic_sd_deg: sd.to_degrees(),
        total_deg: total.to_degrees(),
        relative_size: if total > 0.0 { sys / total } else { f64::NAN },
    }
}

/// Design rule (math.md §5.2): the smallest side with ρ ≥ ρ*,
/// L* = [√k_s E_b ρ*/(2|γ|(1 − ρ*))]². `None` when ρ* ∉ (0, 1) or γ = 0 (no diameter error:
/// ρ = 0 for every L).
pub fn design_rule_side(target_ratio: f64, f: ErrorFactors, k: NoiseConstants) -> Option<f64> {
    let g = f.gamma().abs();
    if !(target_ratio > 0.0 && target_ratio < 1.0) || g == 0.0 {
        return None;
    }
    let ks = k.k_r + k.k_l;
    Some((ks.sqrt() * f.e_b * target_ratio / (2.0 * g * (1.0 - target_ratio))).powi(2))
}

// ---------------------------------------------------------------------------------------------
// Fast simulation kernel

/// A segment compiled for the fast kernel: per-increment commanded rotations, true wheel
/// displacements and their noise sds (paper eq. 10).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FastSeg {
    pub steps: usize,
    pub ds_r0: f64,
    pub ds_l0: f64,
    pub sd_r: f64,
    pub sd_l: f64,
}

/// Compiles a path for [`drive_fast`] exactly as [`crate::model::execute::Robot::drive`]
/// discretises it.
pub fn compile(
    path: &[Segment],
    belief: &WheelParams,
    truth: &WheelParams,
    k: NoiseConstants,
    motion: &Motion,
    out: &mut Vec<FastSeg>,
) {
    out.clear();
    for seg in path {
        let n = motion.steps(seg);
        let (pr, pl) = wheel_rotations(seg, belief);
        let ds_r0 = truth.r_right * pr / n as f64;
        let ds_l0 = truth.r_left * pl / n as f64;
        out.push(FastSeg {
            steps: n,
            ds_r0,
            ds_l0,
            sd_r: (k.k_r * ds_r0.abs()).sqrt(),
            sd_l: (k.k_l * ds_l0.abs()).sqrt(),
        });
    }
}

/// Half-angle terms (sin h / h, cos h) for the exact-arc step: Taylor series for |h| < 0.05
/// (error < 1e-20), libm otherwise.
#[inline(always)]
fn half_angle(h: f64) -> (f64, f64) {
    if h.abs() < 0.05 {
        let h2 = h * h;
        let sinc = 1.0 - h2 / 6.0 * (1.0 - h2 / 20.0 * (1.0 - h2 / 42.0 * (1.0 - h2 / 72.0)));
        let cos = 1.0 - h2 / 2.0 * (1.0 - h2 / 12.0 * (1.0 - h2 / 30.0 * (1.0 - h2 / 56.0)));
        (sinc, cos)
    } else {
        let (s, c) = h.sin_cos();
        (s / h, c)
    }
}

/// Drives compiled segments from the origin with noise, integrating the truth with exact arcs
/// (math.md §1.2) like `Robot::drive` (same random-number order: right, then left wheel), but
/// without allocation and with the heading's cosine/sine advanced by rotation. Returns the
/// final true pose (heading unwrapped) and adds the number of increments to `steps`.
#[inline]
pub fn drive_fast<R: Rng + ?Sized>(
    segs: &[FastSeg],
    b_true: f64,
    noisy: bool,
    rng: &mut R,
    steps: &mut u64,
) -> Pose2 {
    let inv_b = 1.0 / b_true;
    let (mut x, mut y, mut th) = (0.0f64, 0.0f64, 0.0f64);
    for seg in segs {
        let (mut s, mut c) = th.sin_cos();
        let mut dth_sum = 0.0;
        for _ in 0..seg.steps {
            let (dr, dl) = if noisy {
                let zr: f64 = rng.sample(StandardNormal);
                let zl: f64 = rng.sample(StandardNormal);
                (seg.ds_r0 + seg.sd_r * zr, seg.ds_l0 + seg.sd_l * zl)
            } else {
                (seg.ds_r0, seg.ds_l0)
            };
            let ds = 0.5 * (dr + dl);
            let dth = (dr - dl) * inv_b;
            let h = 0.5 * dth;
            let (sinc, ch) = half_angle(h);
            let sh = h * sinc;
            let cm = c * ch - s * sh;
            let sm = s * ch + c * sh;
            let chord = ds * sinc;
            x += chord * cm;
            y += chord * sm;
            c = cm * ch - sm * sh;
            s = sm * ch + cm * sh;
            dth_sum += dth;
        }
        th += dth_sum;
        *steps += seg.steps as u64;
    }
    Pose2 { x, y, theta: th }
}

/// Noise-free final true pose of a path: one exact arc per segment (exact for constant wheel
/// speeds, so independent of the increment count).
pub fn drive_exact_noise_free(
    path: &[Segment],
    belief: &WheelParams,
    truth: &WheelParams,
) -> Pose2 {
    let mut p = Pose2::ORIGIN;
    for seg in path {
        let (pr, pl) = wheel_rotations(seg, belief);
        p = crate::model::odometry::exact_arc_step(
            p,
            truth.r_right * pr,
            truth.r_left * pl,
            truth.wheelbase,
        );
    }
    p
}

// ---------------------------------------------------------------------------------------------
// Monte Carlo (math.md §5.3)

/// Calibration method used in the Monte Carlo.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum CalMethod {
    /// Exact heading method (§3.3), from the final heading errors.
    Heading,
    /// UMBmark, averaged xy form (§2), from the final position errors.
    Umbmark,
}

/// Monte Carlo variants of math.md §5.3.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
pub enum Variant {
    /// 1 + 1 calibration runs, noise-free evaluation.
    A,
    /// 5 + 5 calibration runs, noise-free evaluation (default).
    B,
    /// 1 + 1 calibration runs, noisy evaluation.
    C,
    /// 5 + 5 calibration runs, noisy evaluation.
    D,
}

impl Variant {
    /// (runs per direction, noisy evaluation).
    pub fn settings(self) -> (usize, bool) {
        match self {
            Variant::A => (1, false),
            Variant::B => (5, false),
            Variant::C => (1, true),
            Variant::D => (5, true),
        }
    }
}

/// Monte Carlo configuration.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct McConfig {
    pub geometry: Geometry,
    pub truth: ErrorFactors,
    pub noise: NoiseConstants,
    pub motion: Motion,
    pub sides_m: Vec<f64>,
    /// Side whose errors the others are t-tested against (4 m).
    pub reference_side_m: f64,
    /// Side of the CCW evaluation square (4 m).
    pub eval_side_m: f64,
    pub reps: usize,
    pub runs_per_direction: usize,
    pub noisy_eval: bool,
    pub method: CalMethod,
    pub seed: u64,
    /// Significance level of the Levene choice and of "significantly worse".
    pub alpha: f64,
}

impl Default for McConfig {
    /// Variant B of math.md §5.3.
    fn default() -> Self {
        McConfig {
            geometry: Geometry::PAPER,
            truth: ErrorFactors {
                e_b: 0.975,
                e_d: 0.992,
            },
            noise: NoiseConstants::equal(1e-6),
            motion: Motion::default(),
            sides_m: vec![0.5, 1.0, 2.0, 3.0, 4.0, 8.0],
            reference_side_m: 4.0,
            eval_side_m: 4.0,
            reps: 20,
            runs_per_direction: 5,
            noisy_eval: false,
            method: CalMethod::Heading,
            seed: 1,
            alpha: 0.05,
        }
    }
}

/// Monte Carlo outcome for one side length.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct McSide {
    pub side_m: f64,
    /// Final position error of the evaluation square per repetition, m.
    pub errors_m: Vec<f64>,
    pub mean_error_m: f64,
    pub sd_error_m: f64,
    /// Test of this side vs the reference side (None for the reference itself).
    pub test: Option<SpssTTest>,
}

/// Whole Monte Carlo result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct McResult {
    pub sides: Vec<McSide>,
    /// Odometry increments simulated.
    pub steps: u64,
}

/// Errors of the Monte Carlo set-up.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DesignError {
    #[error("invalid design input: {0}")]
    Invalid(String),
    #[error(transparent)]
    Estimate(#[from] crate::estimate::EstimateError),
    #[error(transparent)]
    Stats(#[from] crate::stats::StatsError),
}

/// Final heading and position errors of one calibration run.
fn calibration_errors(
    cfg: &McConfig,
    side: f64,
    dir: Direction,
    (belief, truth): (&WheelParams, &WheelParams),
    rng: &mut impl Rng,
    buf: &mut Vec<FastSeg>,
    steps: &mut u64,
) -> (f64, [f64; 2]) {
    let path = polygon(4, side, dir, true);
    compile(&path, belief, truth, cfg.noise, &cfg.motion, buf);
    let noisy = cfg.noise.k_r > 0.0 || cfg.noise.k_l > 0.0;
    let end = drive_fast(buf, truth.wheelbase, noisy, rng, steps);
    let (_, phi) = commanded_totals(&path);
    let cmd = commanded_end(&path);
    (end.theta - phi, [end.x - cmd.x, end.y - cmd.y])
}

/// One repetition for one side: calibrate, correct, evaluate. Returns the evaluation error.
pub fn one_repetition(
    cfg: &McConfig,
    side: f64,
    rng: &mut impl Rng,
    steps: &mut u64,
) -> Result<f64, DesignError> {
    let belief = WheelParams::nominal(&cfg.geometry);
    let truth = WheelParams::from_factors(&cfg.geometry, cfg.truth);
    let n = cfg.runs_per_direction;
    let mut buf = Vec::with_capacity(8);
    let (mut hcw, mut hccw) = (0.0, 0.0);
    let mut pcw = Vec::with_capacity(n);
    let mut pccw = Vec::with_capacity(n);
    for _ in 0..n {
        let (h, p) = calibration_errors(
            cfg,
            side,
            Direction::Cw,
            (&belief, &truth),
            rng,
            &mut buf,
            steps,
        );
        hcw += h / n as f64;
        pcw.push(p);
        let (h, p) = calibration_errors(
            cfg,
            side,
            Direction::Ccw,
            (&belief, &truth),
            rng,
            &mut buf,
            steps,
        );
        hccw += h / n as f64;
        pccw.push(p);
    }
    let f = match cfg.method {
        CalMethod::Heading => polygon_closed_form(hccw, hcw, 4, side, TAU, belief.wheelbase)?,
        CalMethod::Umbmark => umbmark(&pcw, &pccw, side, belief.wheelbase)?.xy.factors(),
    };
    let corrected = belief.corrected(f);
    let eval = polygon(4, cfg.eval_side_m, Direction::Ccw, true);
    let cmd = commanded_end(&eval);
    let end = if cfg.noisy_eval {
        compile(&eval, &corrected, &truth, cfg.noise, &cfg.motion, &mut buf);
        drive_fast(&buf, truth.wheelbase, true, rng, steps)
    } else {
        drive_exact_noise_free(&eval, &corrected, &truth)
    };
    Ok((end.x - cmd.x).hypot(end.y - cmd.y))
}

fn validate(cfg: &McConfig) -> Result<(), DesignError> {
    let bad = |m: String| Err(DesignError::Invalid(m));
    if cfg.sides_m.is_empty() || cfg.sides_m.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
        return bad("side lengths must be positive".into());
    }
    if cfg.reps < 2 {
        return bad(format!(
            "need at least 2 repetitions for the t-tests (got {})",
            cfg.reps
        ));
    }
    if cfg.runs_per_direction < 1 {
        return bad("need at least 1 calibration run per direction".into());
    }
    if !(cfg.noise.k_r >= 0.0 && cfg.noise.k_l >= 0.0) {
        return bad("k_r and k_l must be ≥ 0".into());
    }
    if !(cfg.truth.e_b > 0.0 && cfg.truth.e_d > 0.0) {
        return bad("E_b and E_d must be positive".into());
    }
    if !(cfg.eval_side_m > 0.0 && cfg.reference_side_m > 0.0) {
        return bad("evaluation and reference sides must be positive".into());
    }
    Ok(())
}

/// Runs the Monte Carlo in parallel (rayon over side × repetition). Each task has its own
/// random stream seeded from (seed, side, repetition), so results do not depend on the thread
/// count. The reference side is added when missing. Each side is t-tested against the
/// reference side (a = side, b = reference, math.md §6).
pub fn monte_carlo(cfg: &McConfig) -> Result<McResult, DesignError> {
    validate(cfg)?;
    let mut sides = cfg.sides_m.clone();
    if !sides
        .iter()
        .any(|s| (s - cfg.reference_side_m).abs() < 1e-12)
    {
        sides.push(cfg.reference_side_m);
    }
    sides.sort_by(|a, b| a.total_cmp(b));
    sides.dedup();
    let tasks: Vec<(usize, usize)> = (0..sides.len())
        .flat_map(|i| (0..cfg.reps).map(move |r| (i, r)))
        .collect();
    let out: Vec<Result<(f64, u64), DesignError>> = tasks
        .par_iter()
        .map(|&(i, r)| {
            let mut rng =
                rand_pcg::Pcg64Mcg::seed_from_u64(mix_seed(cfg.seed, sides[i].to_bits(), r as u64));
            let mut steps = 0;
            one_repetition(cfg, sides[i], &mut rng, &mut steps).map(|e| (e, steps))
        })
        .collect();
    let mut errors = vec![Vec::with_capacity(cfg.reps); sides.len()];
    let mut steps = 0;
    for (&(i, _), o) in tasks.iter().zip(out) {
        let (e, s) = o?;
        errors[i].push(e);
        steps += s;
    }
    let ref_idx = sides
        .iter()
        .position(|s| (s - cfg.reference_side_m).abs() < 1e-12)
        .expect("reference side added above");
    let reference = errors[ref_idx].clone();
    let mut result = Vec::with_capacity(sides.len());
    for (i, (side, e)) in sides.iter().zip(errors).enumerate() {
        let test = if i == ref_idx {
            None
        } else {
            Some(stats::spss_ttest(&e, &reference, cfg.alpha)?)
        };
        result.push(McSide {
            side_m: *side,
            mean_error_m: stats::mean(&e),
            sd_error_m: stats::sd(&e),
            errors_m: e,
            test,
        });
    }
    Ok(McResult {
        sides: result,
        steps,
    })
}

// ---------------------------------------------------------------------------------------------
// Recommendation

/// A recommended calibration side length and why.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Recommendation {
    pub side_m: Option<f64>,
    /// Side with the smallest mean Monte Carlo error among those that fit.
    pub best_side_m: Option<f64>,
    pub rule: String,
    pub note: String,
}

/// Recommends a side length (the rule is in `rule`): among the Monte Carlo sides that fit
/// (≤ `max_side_m`), take the best (smallest mean error); recommend the **smallest** side whose
/// errors are not significantly worse than the best (its SPSS-chosen t-test vs the best has
/// p ≥ α, or its mean is not larger) **and** whose per-leg relative size ρ (from `ratio_at`)
/// reaches `target_ratio` when one is given. If no side meets the ratio target, the best side
/// that fits is recommended and the note says so.
pub fn recommend(
    mc: &[McSide],
    max_side_m: Option<f64>,
    target_ratio: Option<f64>,
    ratio_at: impl Fn(f64) -> f64,
    alpha: f64,
) -> Recommendation {
    let rule = format!(
        "smallest side ≤ the space available whose Monte Carlo errors are not significantly \
         worse (two-sided t-test, Levene-chosen row, α = {alpha}) than the best side that fits{}",
        match target_ratio {
            Some(t) => format!(" and whose per-leg relative size ρ ≥ {t}"),
            None => String::new(),
        }
    );
    let fits: Vec<&McSide> = mc
        .iter()
        .filter(|s| max_side_m.is_none_or(|m| s.side_m <= m + 1e-12))
        .collect();
    let Some(best) = fits
        .iter()
        .min_by(|a, b| a.mean_error_m.total_cmp(&b.mean_error_m))
        .copied()
    else {
        return Recommendation {
            side_m: None,
            best_side_m: None,
            rule,
            note: "no simulated side fits in the space available".into(),
        };
    };
    let not_worse = |s: &McSide| {
        if std::ptr::eq(s, best) || s.mean_error_m <= best.mean_error_m {
            return true;
        }
        match stats::spss_ttest(&s.errors_m, &best.errors_m, alpha) {
            Ok(t) => t.reported_row().p >= alpha,
            Err(_) => false,
        }
    };
    let ratio_ok = |s: &McSide| target_ratio.is_none_or(|t| ratio_at(s.side_m) >= t);
    let mut sorted = fits.clone();
    sorted.sort_by(|a, b| a.side_m.total_cmp(&b.side_m));
    match sorted.iter().find(|s| not_worse(s) && ratio_ok(s)) {
        Some(s) => Recommendation {
            side_m: Some(s.side_m),
            best_side_m: Some(best.side_m),
            rule,
            note: format!(
                "best simulated side that fits: {} m (mean error {:.4} m)",
                best.side_m, best.mean_error_m
            ),
        },
        None => Recommendation {
            side_m: Some(best.side_m),
            best_side_m: Some(best.side_m),
            rule,
            note: "no side that fits reaches the relative-size target; recommending the best \
                   side that fits"
                .into(),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::execute::Robot;

    #[test]
    fn paper_leg_budget_at_4m() {
        let f = ErrorFactors {
            e_b: 0.990,
            e_d: 0.995,
        };
        let l = leg_error(4.0, f, NoiseConstants::equal(1e-6), 0.385);
        assert!((l.systematic_deg - 3.014).abs() < 5e-4, "{l:?}");
        assert!((l.nonsystematic_sd_deg - 0.421).abs() < 5e-4);
        assert!((l.total_deg - 3.435).abs() < 5e-4);
        assert!((l.relative_size - 0.878).abs() < 1e-3);
        let f8 = ErrorFactors {
            e_b: 0.98,
            e_d: 0.992,
        };
        let l8 = leg_error(4.0, f8, NoiseConstants::equal(0.0013f64.powi(2)), 0.385);
        assert!((l8.relative_size - 0.899).abs() < 1e-3, "{l8:?}");
    }

    #[test]
    fn design_rule_inverts_relative_size() {
        let f = ErrorFactors {
            e_b: 0.990,
            e_d: 0.995,
        };
        let k = NoiseConstants::equal(1e-6);
        let l = design_rule_side(0.878, f, k).unwrap();
        assert!((leg_error(l, f, k, 0.385).relative_size - 0.878).abs() < 1e-12);
        assert!(design_rule_side(1.0, f, k).is_none());
        assert!(design_rule_side(0.9, ErrorFactors::IDENTITY, k).is_none());
    }

    #[test]
    fn fast_kernel_matches_robot_drive() {
        let g = Geometry::PAPER;
        let belief = WheelParams::nominal(&g);
        let truth = WheelParams::from_factors(
            &g,
            ErrorFactors {
                e_b: 0.975,
                e_d: 0.992,
            },
        );
        let robot = Robot {
            belief,
            truth,
            noise: NoiseConstants::equal(1e-6),
            motion: Motion::default(),
        };
        let path = polygon(4, 2.0, Direction::Cw, true);
        let mut buf = Vec::new();
        compile(&path, &belief, &truth, robot.noise, &robot.motion, &mut buf);
        let mut r1 = rand_pcg::Pcg64Mcg::seed_from_u64(5);
        let mut r2 = rand_pcg::Pcg64Mcg::seed_from_u64(5);
        let mut steps = 0;
        let a = drive_fast(&buf, truth.wheelbase, true, &mut r1, &mut steps);
        let b = robot.drive(&path, Pose2::ORIGIN, &mut r2, |_| {});
        assert!(
            (a.x - b.x).abs() < 1e-12 && (a.y - b.y).abs() < 1e-12,
            "{a:?} {b:?}"
        );
        assert!((a.theta - b.theta).abs() < 1e-12);
        let c = drive_exact_noise_free(&path, &belief, &truth);
        let d = robot.drive_noise_free(&path);
        assert!(
            (c.x - d.x).abs() < 1e-12
                && (c.y - d.y).abs() < 1e-12
                && (c.theta - d.theta).abs() < 1e-12
        );
        assert_eq!(
            steps as usize,
            path.iter().map(|s| robot.motion.steps(s)).sum::<usize>()
        );
    }

    #[test]
    fn degenerate_config_is_an_error() {
        let cfg = McConfig {
            reps: 1,
            ..McConfig::default()
        };
        assert!(matches!(monte_carlo(&cfg), Err(DesignError::Invalid(_))));
    }

    fn side(side_m: f64, errors_m: Vec<f64>) -> McSide {
        McSide {
            side_m,
            mean_error_m: stats::mean(&errors_m),
            sd_error_m: stats::sd(&errors_m),
            errors_m,
            test: None,
        }
    }

    #[test]
    fn recommendation_rule() {
        let mc = vec![
            side(0.5, vec![0.9, 1.1, 1.0, 0.95, 1.05]),
            side(2.0, vec![0.21, 0.19, 0.2, 0.22, 0.18]),
            side(4.0, vec![0.2, 0.18, 0.19, 0.21, 0.17]),
            side(8.0, vec![0.15, 0.16, 0.14, 0.15, 0.155]),
        ];
        // Best that fits in 4 m is 4 m; 2 m is not significantly worse; 0.5 m is.
        let r = recommend(&mc, Some(4.0), None, |_| 1.0, 0.05);
        assert_eq!((r.side_m, r.best_side_m), (Some(2.0), Some(4.0)));
        // A relative-size target excludes 2 m.
        let r = recommend(
            &mc,
            Some(4.0),
            Some(0.9),
            |s| if s >= 3.0 { 0.95 } else { 0.8 },
            0.05,
        );
        assert_eq!(r.side_m, Some(4.0));
        // With all the space, 8 m is clearly best.
        assert_eq!(recommend(&mc, None, None, |_| 1.0, 0.05).side_m, Some(8.0));
        assert_eq!(recommend(&mc, Some(0.1), None, |_| 1.0, 0.05).side_m, None);
    }
}
