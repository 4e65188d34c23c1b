//! `design`: the paper's §3.4 and §4 (math.md §5) as a report: per-leg error budget over
//! side lengths (Fig. 3, 4, 8), Monte Carlo calibration on squares of several sides evaluated
//! on a reference square with t-tests (Fig. 5, Table 1), and a recommended side length.

use crate::design::{
    self, CalMethod, LegError, McConfig, McResult, McSide, Recommendation, Variant,
};
use crate::model::execute::{Motion, NoiseConstants};
use crate::model::{ErrorFactors, Geometry};
use anyhow::Context;
use serde::Serialize;

/// Defaults are the paper's simulation: per-leg part E_b 0.990, E_d 0.995, √k 0.001 m^½;
/// Monte Carlo variant B of math.md §5.3 (E_b 0.975, E_d 0.992).
#[derive(clap::Args, Debug, Clone)]
pub struct DesignOptions {
    /// Wheelbase error factor E_b (both parts; default 0.990 per-leg, 0.975 Monte Carlo).
    #[arg(long)]
    pub e_b: Option<f64>,
    /// Diameter error factor E_d = D_R/D_L (both parts; default 0.995 per-leg, 0.992 Monte Carlo).
    #[arg(long)]
    pub e_d: Option<f64>,
    /// Right-wheel non-systematic constant k_r in m (variance m² per m of travel; √k 0.001 ⇒ 1e-6).
    #[arg(long, default_value_t = 1e-6)]
    pub k_r: f64,
    /// Left-wheel non-systematic constant k_l in m.
    #[arg(long, default_value_t = 1e-6)]
    pub k_l: f64,
    /// Nominal wheel diameter, m.
    #[arg(long, default_value_t = Geometry::PAPER.wheel_diameter_m)]
    pub wheel_diameter_m: f64,
    /// Nominal wheelbase, m.
    #[arg(long, default_value_t = Geometry::PAPER.wheelbase_m)]
    pub wheelbase_m: f64,
    /// Side lengths of the calibration squares, m (comma-separated).
    #[arg(long, value_delimiter = ',', num_args = 1.., default_values_t = vec![0.5, 1.0, 2.0, 3.0, 4.0, 8.0])]
    pub sides: Vec<f64>,
    /// Largest square side that fits in the space available, m.
    #[arg(long)]
    pub max_side_m: Option<f64>,
    /// Target per-leg relative size ρ* (0..1): the design-rule side and a constraint on the
    /// recommendation.
    #[arg(long)]
    pub target_ratio: Option<f64>,
    /// Monte Carlo options (boxed: keeps the subcommand enum small).
    #[command(flatten)]
    pub mc: Box<McArgs>,
}

/// Options of the Monte Carlo part (math.md §5.3).
#[derive(clap::Args, Debug, Clone)]
#[command(next_help_heading = "Monte Carlo")]
pub struct McArgs {
    /// Monte Carlo E_b (overrides --e-b there).
    #[arg(long)]
    pub mc_e_b: Option<f64>,
    /// Monte Carlo E_d (overrides --e-d there).
    #[arg(long)]
    pub mc_e_d: Option<f64>,
    /// Side the others are t-tested against, m.
    #[arg(long, default_value_t = 4.0)]
    pub reference_side_m: f64,
    /// Side of the CCW evaluation square, m.
    #[arg(long, default_value_t = 4.0)]
    pub eval_side_m: f64,
    /// Monte Carlo repetitions per side.
    #[arg(long, default_value_t = 20)]
    pub reps: usize,
    /// Calibration runs per direction (default from the variant: A/C 1, B/D 5).
    #[arg(long)]
    pub runs_per_direction: Option<usize>,
    /// Monte Carlo variant (math.md §5.3): A 1+1 runs noise-free evaluation, B 5+5 noise-free,
    /// C 1+1 noisy evaluation, D 5+5 noisy.
    #[arg(long, value_enum, ignore_case = true, default_value_t = Variant::B)]
    pub variant: Variant,
    /// Calibration method in the Monte Carlo.
    #[arg(long, value_enum, ignore_case = true, default_value_t = CalMethod::Heading)]
    pub method: CalMethod,
    /// Random seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Skip the Monte Carlo (per-leg budget only).
    #[arg(long)]
    pub no_monte_carlo: bool,
}

/// One Monte Carlo row of the report.
#[derive(Debug, Clone, Serialize)]
pub struct McRow {
    pub side_m: f64,
    pub mean_error_m: f64,
    pub sd_error_m: f64,
    /// Reported (Levene-chosen) row vs the reference side; null for the reference.
    pub t: Option<f64>,
    pub df: Option<f64>,
    pub p: Option<f64>,
    pub mean_difference_m: Option<f64>,
    pub reported_row: Option<crate::stats::Row>,
    pub student: Option<crate::stats::TTest>,
    pub welch: Option<crate::stats::TTest>,
    pub levene: Option<crate::stats::Levene>,
}

/// The whole report (`--json`).
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub leg_factors: ErrorFactors,
    pub noise: NoiseConstants,
    pub geometry: Geometry,
    pub legs: Vec<LegError>,
    pub design_rule_side_m: Option<f64>,
    pub target_ratio: Option<f64>,
    pub monte_carlo_config: Option<McConfig>,
    pub monte_carlo: Vec<McRow>,
    pub monte_carlo_steps: u64,
    pub recommended_side_m: Option<f64>,
    pub recommendation: Option<Recommendation>,
}

fn check_args(a: &DesignOptions) -> anyhow::Result<Geometry> {
    let g = Geometry {
        wheel_diameter_m: a.wheel_diameter_m,
        wheelbase_m: a.wheelbase_m,
        ..Geometry::PAPER
    };
    g.validate().map_err(anyhow::Error::msg)?;
    for (name, v) in [("--k-r", a.k_r), ("--k-l", a.k_l)] {
        anyhow::ensure!(v.is_finite() && v >= 0.0, "{name} must be ≥ 0 (got {v})");
        anyhow::ensure!(
            v < 1e-2,
            "{name} = {v} m is implausibly large (√k 0.001 m^½ is 1e-6)"
        );
    }
    for (name, v) in [
        ("--e-b", a.e_b),
        ("--e-d", a.e_d),
        ("--mc-e-b", a.mc.mc_e_b),
        ("--mc-e-d", a.mc.mc_e_d),
    ] {
        if let Some(v) = v {
            anyhow::ensure!(
                v > 0.5 && v < 2.0,
                "{name} = {v} is not a plausible factor (≈ 1)"
            );
        }
    }
    anyhow::ensure!(
        !a.sides.is_empty() && a.sides.iter().all(|s| s.is_finite() && *s > 0.0),
        "--sides must be positive lengths in m"
    );
    if let Some(t) = a.target_ratio {
        anyhow::ensure!(t > 0.0 && t < 1.0, "--target-ratio must be in (0, 1)");
    }
    Ok(g)
}

/// Builds the report (no printing).
pub fn build_report(a: &DesignOptions) -> anyhow::Result<(Report, Option<McResult>)> {
    let g = check_args(a)?;
    let f = ErrorFactors {
        e_b: a.e_b.unwrap_or(0.990),
        e_d: a.e_d.unwrap_or(0.995),
    };
    let k = NoiseConstants {
        k_r: a.k_r,
        k_l: a.k_l,
    };
    let legs: Vec<LegError> = a
        .sides
        .iter()
        .map(|&s| design::leg_error(s, f, k, g.wheelbase_m))
        .collect();
    let design_rule_side_m = a
        .target_ratio
        .and_then(|t| design::design_rule_side(t, f, k));
    let mut report = Report {
        leg_factors: f,
        noise: k,
        geometry: g,
        legs,
        design_rule_side_m,
        target_ratio: a.target_ratio,
        monte_carlo_config: None,
        monte_carlo: Vec::new(),
        monte_carlo_steps: 0,
        recommended_side_m: None,
        recommendation: None,
    };
    if a.mc.no_monte_carlo {
        return Ok((report, None));
    }
    let cfg = mc_config(a, g, k);
    let mc = design::monte_carlo(&cfg).context("Monte Carlo")?;
    report.monte_carlo = mc.sides.iter().map(mc_row).collect();
    let rec = design::recommend(
        &mc.sides,
        a.max_side_m,
        a.target_ratio,
        |s| design::leg_error(s, f, k, g.wheelbase_m).relative_size,
        cfg.alpha,
    );
    report.recommended_side_m = rec.side_m;
    report.recommendation = Some(rec);
    report.monte_carlo_steps = mc.steps;
    report.monte_carlo_config = Some(cfg);
    Ok((report, Some(mc)))
}

/// The Monte Carlo's configuration from the options (its E_b, E_d overriding the per-leg
/// ones, variant B's by default).
fn mc_config(a: &DesignOptions, g: Geometry, k: NoiseConstants) -> McConfig {
    let (runs, noisy_eval) = a.mc.variant.settings();
    McConfig {
        geometry: g,
        truth: ErrorFactors {
            e_b: a.mc.mc_e_b.or(a.e_b).unwrap_or(0.975),
            e_d: a.mc.mc_e_d.or(a.e_d).unwrap_or(0.992),
        },
        noise: k,
        motion: Motion::default(),
        sides_m: a.sides.clone(),
        reference_side_m: a.mc.reference_side_m,
        eval_side_m: a.mc.eval_side_m,
        reps: a.mc.reps,
        runs_per_direction: a.mc.runs_per_direction.unwrap_or(runs),
        noisy_eval,
        method: a.mc.method,
        seed: a.mc.seed,
        alpha: 0.05,
    }
}

/// One side's row of the Monte Carlo table, with its test against the reference side.
fn mc_row(s: &McSide) -> McRow {
    let r = s.test.as_ref().map(|t| *t.reported_row());
    McRow {
        side_m: s.side_m,
        mean_error_m: s.mean_error_m,
        sd_error_m: s.sd_error_m,
        t: r.map(|r| r.t),
        df: r.map(|r| r.df),
        p: r.map(|r| r.p),
        mean_difference_m: r.map(|r| r.mean_difference),
        reported_row: s.test.as_ref().map(|t| t.reported),
        student: s.test.as_ref().map(|t| t.student),
        welch: s.test.as_ref().map(|t| t.welch),
        levene: s.test.as_ref().map(|t| t.levene),
    }
}

/// `design --json`'s document.
pub fn design_document(o: &DesignOptions) -> super::Result<serde_json::Value> {
    let (report, _) =
        build_report(o).map_err(|e| super::Error::classify(&e, super::ErrorKind::BadInput))?;
    serde_json::to_value(&report).map_err(super::internal)
}
