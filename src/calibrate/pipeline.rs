//! From conditioned signals to estimates and verification: segmentation, per-run
//! measurements, k_r/k_l from back-and-forth runs, E_b/E_d by UMBmark and by the heading
//! method, replay with each parameter set, t-tests between methods, and a track-size
//! recommendation. Missing pieces give a diagnosis (in `warnings`/`diagnoses`), not a number.

use super::measure::{
    bias_windows, mean_design_along, measure_legs, measure_run, replay, sensitivity_along,
    LegMeasure, RunMeasure, Signals,
};
use crate::design::{design_rule_side, leg_error, LegError};
use crate::diagnosis::{warn, Code, Diagnosis};
use crate::estimate::heading::{heading_uncertainty, least_squares, HeadingRun, TurnLeg};
use crate::estimate::legs::{fit_legs, LegFit, LegObs};
use crate::estimate::nonsys::{estimate_k, ml, Identifiability, KEstimate, ALL};
use crate::estimate::umbmark::{umbmark, umbmark_bootstrap, umbmark_parametric, Umbmark};
use crate::estimate::uncertainty::Interval;
use crate::model::execute::NoiseConstants;
use crate::model::{ErrorFactors, Geometry, Pose2, Protocol, WheelParams};
use crate::segment::{segment_with, RunKind, SegmentConfig, Segmentation, Witnesses};
use crate::signals::gyro::{estimate_bias, BiasEstimate};
use crate::stats::{spss_ttest, SpssTTest};
use serde::Serialize;

/// Which estimate the calibrated parameters come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    Heading,
    Umbmark,
    Trajectory,
    /// Wheels against the gyro over ordinary driving (`methods.gyro`).
    Gyro,
}

#[derive(Clone, Debug)]
pub struct Options {
    /// Nominal geometry (data sheet) the multipliers are relative to.
    pub geometry: Geometry,
    /// The geometry the robot used while recording.
    pub belief: WheelParams,
    pub segment: SegmentConfig,
    pub level: f64,
    pub seed: u64,
    /// Time ranges to ignore, absolute ns.
    pub exclude: Vec<(i64, i64)>,
    /// Estimate k_r/k_l and E_b/E_d (false: segment and measure only, for `replay`).
    pub estimate: bool,
    /// k_r, k_l to use for model-based intervals when the recording has too few runs for
    /// data-based ones and no back-and-forth runs to estimate k (config `[noise]`); `None`:
    /// [`DEFAULT_K`] is assumed and said so.
    pub prior_k: Option<NoiseConstants>,
}

/// k assumed for model-based intervals when neither the recording nor the config gives one:
/// the paper's robot (√k = 0.0013 m^½).
pub const DEFAULT_K: f64 = 1.69e-6;

/// What the UMBmark interval text says about its coverage (measured in docs/coverage.md).
pub const UMBMARK_APPROXIMATE: &str = "APPROXIMATE: covers the truth in only 55-79 % of simulated sessions with the run bootstrap (86-91 % model-based), because UMBmark's small-angle formulas bias E_b by about +0.0015 at 1-3 % errors and a bootstrap over 2-5 runs per direction is too narrow (docs/coverage.md); prefer the heading method's interval";

/// Where an interval comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum IntervalBasis {
    /// From the scatter of the runs about the fit (residual variance, Student t).
    Residuals,
    /// Bootstrap over runs.
    Bootstrap,
    /// From the noise model (eq. 9/10) with a k that was estimated, configured or assumed
    /// (see `uncertainty`): used when the runs are too few for the above.
    Model,
    /// No interval (reported as null; a diagnosis says why).
    None,
}

impl Options {
    pub fn new(geometry: Geometry) -> Self {
        Options {
            geometry,
            belief: WheelParams::nominal(&geometry),
            segment: SegmentConfig::default(),
            level: 0.95,
            seed: 1,
            exclude: Vec::new(),
            estimate: true,
            prior_k: None,
        }
    }
}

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

/// Distance scale from straight legs with ground truth at both ends.
#[derive(Clone, Debug, Serialize)]
pub struct ScaleEstimate {
    /// E_s = true mean wheel radius / the radius the odometry used (with E_b, E_d applied).
    pub e_s: f64,
    pub e_s_ci95: [f64; 2],
    pub legs_used: usize,
    /// Residual heading drift on straight legs after the calibration, rad/m (≈ 0 when E_d
    /// is right).
    pub residual_drift_rad_per_m: f64,
    /// How the interval was made, and whether it is approximate.
    pub uncertainty: String,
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

/// A systematic estimate by one method.
#[derive(Clone, Debug, Serialize)]
pub struct MethodEstimate {
    pub e_b: f64,
    pub e_d: f64,
    pub e_b_ci95: [f64; 2],
    pub e_d_ci95: [f64; 2],
    pub runs_used: usize,
    /// The corrected wheel parameters (belief with the estimate applied).
    pub params: WheelParams,
    /// How the intervals were made, in words.
    pub uncertainty: String,
    pub interval_basis: IntervalBasis,
}

/// Final position error of every method on one run.
#[derive(Clone, Debug, Serialize)]
pub struct VerificationRow {
    pub run: usize,
    pub kind: &'static str,
    pub label: String,
    /// True if the run was used to estimate E_b/E_d (in-sample).
    pub used_for_calibration: bool,
    pub nominal_m: f64,
    pub umbmark_m: Option<f64>,
    pub heading_m: Option<f64>,
}

/// The wheels each verification column replays with: the belief, and each method's corrected
/// wheels times the distance scale E_s (1 when E_s was not measured), i.e. what
/// diff_drive_controller drives with the `--ros2-control` file.
#[derive(Clone, Debug, Serialize)]
pub struct VerificationWheels {
    pub nominal: WheelParams,
    pub umbmark: Option<WheelParams>,
    pub heading: Option<WheelParams>,
    pub e_s_applied: f64,
}

/// A t-test between two methods' verification errors.
#[derive(Clone, Debug, Serialize)]
pub struct Comparison {
    pub a: &'static str,
    pub b: &'static str,
    pub runs: usize,
    pub in_sample: bool,
    pub mean_a_m: f64,
    pub mean_b_m: f64,
    pub test: SpssTTest,
}

/// Track design from the estimated constants.
#[derive(Clone, Debug, Serialize)]
pub struct TrackAdvice {
    pub legs: Vec<LegError>,
    /// Smallest side with relative size ρ ≥ 0.9 (math.md §5.2).
    pub side_for_90_percent_m: Option<f64>,
}

/// Everything `calibrate` found.
#[derive(Clone, Debug, Serialize)]
pub struct Calibration {
    pub segmentation: Segmentation,
    #[serde(skip)]
    pub measures: Vec<RunMeasure>,
    pub gyro_bias: Option<BiasEstimate>,
    /// The gyro's scale-factor error measured against the ground truth (None without both).
    pub gyro_scale: Option<GyroScale>,
    pub nonsystematic: Option<Nonsystematic>,
    pub umbmark: Option<MethodEstimate>,
    #[serde(skip)]
    pub umbmark_detail: Option<Umbmark>,
    pub heading: Option<MethodEstimate>,
    pub verification: Vec<VerificationRow>,
    /// The wheels each verification column replays with (None when nothing was verified).
    pub verification_wheels: Option<VerificationWheels>,
    pub comparisons: Vec<Comparison>,
    pub track: Option<TrackAdvice>,
    /// The trajectory method (moving reference or tuple file).
    pub trajectory: Option<super::trajectory::TrajectoryEstimate>,
    /// Pairwise E_b/E_d agreement of the methods that produced estimates.
    pub agreement: Vec<super::trajectory::Agreement>,
    /// Distance scale E_s (None without straight legs measured at both ends).
    pub scale: Option<ScaleEstimate>,
    /// The gyro method: wheels against the gyro over any driving (None without a gyro).
    pub gyro: Option<super::gyro_method::GyroEstimate>,
    pub warnings: Vec<Diagnosis>,
}

impl Calibration {
    /// A calibration with nothing estimated (e.g. `--tuples` without a recording).
    pub fn empty() -> Calibration {
        Calibration {
            segmentation: Segmentation::default(),
            measures: Vec::new(),
            gyro_bias: None,
            gyro_scale: None,
            nonsystematic: None,
            umbmark: None,
            umbmark_detail: None,
            heading: None,
            verification: Vec::new(),
            verification_wheels: None,
            comparisons: Vec::new(),
            track: None,
            trajectory: None,
            agreement: Vec::new(),
            scale: None,
            gyro: None,
            warnings: Vec::new(),
        }
    }
}

fn ci(i: &Interval) -> [f64; 2] {
    [i.lo, i.hi]
}

/// Run label as shown to users, e.g. "CCW #3, 4.00 m".
pub fn run_label(kind: RunKind, ordinal: usize, side: Option<f64>) -> String {
    let name = match kind {
        RunKind::SquareCw => "CW square",
        RunKind::SquareCcw => "CCW square",
        RunKind::PolygonCw => "CW polygon",
        RunKind::PolygonCcw => "CCW polygon",
        RunKind::BackAndForth => "back-and-forth",
        RunKind::Straight => "straight",
        RunKind::Partial => "partial",
        RunKind::Other => "other",
    };
    match side {
        Some(s) => format!("{name} #{ordinal}, {s:.2} m"),
        None => format!("{name} #{ordinal}"),
    }
}

/// Runs the whole analysis on one set of signals.
pub fn calibrate(s: &Signals, opt: &Options) -> Calibration {
    let mut warnings = Vec::new();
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

    // Gyro bias pooled over every standstill.
    let gyro_bias = s.gyro.as_ref().and_then(|g| {
        let b = estimate_bias(g, &bias_windows(&still_parts(&seg)), 2f64.to_radians());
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
                "{} standstill window(s) left out of the gyro bias: the gyro turned more than 2° while the wheels were still (robot moved by hand?)",
                b.windows_rejected
            )));
        }
    }
    if s.gyro.is_none() {
        warnings.push(warn(
            Code::NoGyro,
            "no gyro: the heading method uses the ground-truth heading instead",
        ));
    }
    if s.truth.is_none() {
        warnings.push(warn(Code::NoGroundTruth, "no ground truth: UMBmark, k_r/k_l and verification need an external pose reference (STARGAZER, motion capture); only the gyro heading method can run"));
    }

    let mut measures: Vec<RunMeasure> = seg
        .runs
        .iter()
        .map(|r| measure_run(s, &seg, r, &opt.belief, gyro_bias.as_ref()))
        .collect();
    let gyro_scale = gyro_scale_check(&seg, &mut measures, opt.level, &mut warnings);
    for (i, (r, m)) in seg.runs.iter().zip(&measures).enumerate() {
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
    swap_and_sign_checks(&seg, &measures, &mut warnings);
    if !opt.estimate {
        return Calibration {
            segmentation: seg,
            measures,
            gyro_bias,
            gyro_scale,
            warnings,
            ..Calibration::empty()
        };
    }

    let (umb, umbmark_detail) = estimate_umbmark(&seg, &measures, opt, &mut warnings);
    let bias_se = gyro_bias.as_ref().map(|b| b.std_error).unwrap_or(0.0);
    let mut heading = estimate_heading(&seg, &measures, opt, bias_se, &mut warnings);
    if let (Some(h), Some(g)) = (heading.as_mut(), gyro_scale.as_ref().filter(|g| g.applied)) {
        // The corrected gyro still carries the scale estimate's error δs, which moves every
        // measured turn by δs·Φ and so w by δs: E_b = 1/(1+w) moves by E_b²·δs.
        let z = crate::estimate::uncertainty::normal_quantile(0.5 + opt.level / 2.0);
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
    // Non-systematic errors are measured about the calibrated odometry: with large
    // systematic errors the true path leaves the believed one and eq. 9 linearised along the
    // belief would mix heading noise into the along-track error.
    let reference = heading
        .as_ref()
        .or(umb.as_ref())
        .map(|m| m.params)
        .unwrap_or(opt.belief);
    let legs = measure_legs(s, &seg);
    let leg_fit = fit_straight_legs(s, &legs, opt, &reference, &mut warnings);
    let scale = leg_fit.as_ref().map(|f| ScaleEstimate {
        e_s: f.e_s.estimate,
        e_s_ci95: ci(&f.e_s),
        legs_used: f.legs,
        residual_drift_rad_per_m: f.drift_rad_per_m.estimate,
        uncertainty: "generalised least squares at the REML k, Wald, with the mean's design taken along each recorded leg (coverage 0.92-0.94 in docs/coverage.md)".to_string(),
    });
    let nonsystematic = match &leg_fit {
        Some(f) => Some(nonsys_from_legs(f, &legs, &seg)),
        None => estimate_nonsys(s, &seg, &measures, opt, &reference, &mut warnings),
    };
    let gyro = super::gyro_method::estimate(
        &super::gyro_method::Inputs {
            signals: s,
            segmentation: &seg,
            bias: gyro_bias.as_ref(),
            gyro_scale: gyro_scale.as_ref(),
            scale: scale.as_ref(),
        },
        opt,
        &mut warnings,
    );
    let (mut umb, mut heading) = (umb, heading);
    model_based_intervals(
        s,
        &seg,
        &measures,
        opt,
        nonsystematic.as_ref(),
        bias_se,
        umb.as_mut(),
        heading.as_mut(),
        &mut warnings,
    );

    // Verify what the controller will drive: the corrected wheels times E_s, as
    // `--ros2-control` writes them (wheel_radius and wheel_separation carry E_s).
    let e_s = scale.as_ref().map_or(1.0, |s| s.e_s);
    let verification_wheels = VerificationWheels {
        nominal: opt.belief,
        umbmark: umb.as_ref().map(|u| u.params.scaled(e_s)),
        heading: heading.as_ref().map(|h| h.params.scaled(e_s)),
        e_s_applied: e_s,
    };
    let (verification, comparisons) = verify(s, &seg, &measures, &verification_wheels);

    let track = match (&heading, &nonsystematic) {
        (Some(h), Some(n)) => {
            let f = ErrorFactors {
                e_b: h.e_b,
                e_d: h.e_d,
            };
            let k = NoiseConstants {
                k_r: n.k_r,
                k_l: n.k_l,
            };
            Some(TrackAdvice {
                legs: [0.5, 1.0, 2.0, 3.0, 4.0, 8.0]
                    .iter()
                    .map(|&l| leg_error(l, f, k, opt.geometry.wheelbase_m))
                    .collect(),
                side_for_90_percent_m: design_rule_side(0.9, f, k),
            })
        }
        _ => None,
    };

    Calibration {
        segmentation: seg,
        measures,
        gyro_bias,
        gyro_scale,
        nonsystematic,
        umbmark: umb,
        umbmark_detail,
        heading,
        verification,
        verification_wheels: Some(verification_wheels),
        comparisons,
        track,
        trajectory: None,
        agreement: Vec::new(),
        scale,
        gyro,
        warnings,
    }
}

/// Stops with their hand moves cut out: the parts where the robot was really still.
fn still_parts(seg: &Segmentation) -> Vec<(i64, i64)> {
    let mut out = Vec::new();
    for &st in &seg.stops {
        match seg.hand_move_in(st) {
            Some(h) => {
                out.push((st.0, h.start_ns));
                out.push((h.end_ns, st.1));
            }
            None => out.push(st),
        }
    }
    out.retain(|s| s.1 > s.0);
    out
}

/// Straight legs with ground truth at both ends → k_r, k_l, E_s (estimate::legs), about the
/// calibrated odometry. None (with a diagnosis) when too few legs were measured.
fn fit_straight_legs(
    s: &Signals,
    legs: &[LegMeasure],
    opt: &Options,
    params: &WheelParams,
    warnings: &mut Vec<Diagnosis>,
) -> Option<LegFit> {
    s.truth.as_ref()?;
    const MIN_LEGS: usize = 6;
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
            let o = replay(
                &s.wheels,
                params,
                l.piece.i0,
                l.piece.i1,
                Pose2::ORIGIN,
                |_, _| {},
            );
            let (a_r, a_l) = sensitivity_along(&s.wheels, params, l.piece.i0, l.piece.i1);
            Some(LegObs {
                error: [
                    t.x - o.x,
                    t.y - o.y,
                    crate::model::odometry::wrap_angle(t.theta - o.theta),
                ],
                length_m: l.length_m,
                design: mean_design_along(&s.wheels, params, l.piece.i0, l.piece.i1),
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
    let method = format!(
        "straight legs: restricted maximum likelihood of the (x, y, θ) errors of {} legs with eq. 9 along each recorded leg plus the ground-truth noise of its two stop poses; residual scale and heading drift profiled out; k_r, k_l intervals by profile likelihood (REML deviance within χ²₁ of its minimum, the other k minimised out), k_s Wald on log k from the Fisher information",
        f.legs
    );
    let detail = if sep {
        KEstimate::Separate {
            k_r: f.k_r,
            k_l: f.k_l,
            k_s: f.k_s,
            method,
        }
    } else {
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
    };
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
                "run {i} ({}): the encoders say the robot turned {:.0}° but the gyro says {:.0}°: left and right wheels are swapped or one encoder's sign is inverted; fix [encoder] left/right (or negate) in the config",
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

fn estimate_nonsys(
    s: &Signals,
    seg: &Segmentation,
    m: &[RunMeasure],
    opt: &Options,
    params: &WheelParams,
    warnings: &mut Vec<Diagnosis>,
) -> Option<Nonsystematic> {
    let bnf: Vec<usize> = (0..seg.runs.len())
        .filter(|&i| seg.runs[i].kind == RunKind::BackAndForth && m[i].error().is_some())
        .collect();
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
    let errors: Vec<[f64; 3]> = used
        .iter()
        .map(|&i| {
            let t = m[i].truth_relative().unwrap();
            let o = replay(
                &s.wheels,
                params,
                m[i].i0,
                m[i].i1,
                Pose2::ORIGIN,
                |_, _| {},
            );
            let dth = crate::model::odometry::wrap_angle(t.theta - o.theta);
            [t.x - o.x, t.y - o.y, dth]
        })
        .collect();
    let (mut a_r, mut a_l) = (
        crate::model::covariance::Cov3::zeros(),
        crate::model::covariance::Cov3::zeros(),
    );
    for &i in &used {
        let (r, l) = sensitivity_along(&s.wheels, params, m[i].i0, m[i].i1);
        a_r += r;
        a_l += l;
    }
    a_r /= used.len() as f64;
    a_l /= used.len() as f64;
    let line_m = used.iter().filter_map(|&i| seg.runs[i].side_m).sum::<f64>() / used.len() as f64;
    // The reverse protocol separates k_r and k_l through the x–θ correlation; the closed
    // form k_d = k_s·ρ holds only on a straight true path, so use maximum likelihood with
    // A_r, A_l propagated along the (calibrated) recorded path instead.
    let result = match protocol {
        Protocol::Reverse => ml(&errors, &ALL, &a_r, &a_l, opt.level).map(|f| KEstimate::Separate {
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
            estimate_k(&errors, &a_r, &a_l, protocol, opt.level, opt.seed)
        }
    };
    match result {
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

fn estimate_umbmark(
    seg: &Segmentation,
    m: &[RunMeasure],
    opt: &Options,
    warnings: &mut Vec<Diagnosis>,
) -> (Option<MethodEstimate>, Option<Umbmark>) {
    let pick = |k: RunKind| -> Vec<usize> {
        (0..seg.runs.len())
            .filter(|&i| seg.runs[i].kind == k && m[i].error().is_some())
            .collect()
    };
    let (cw, ccw) = (pick(RunKind::SquareCw), pick(RunKind::SquareCcw));
    if cw.is_empty() || ccw.is_empty() {
        warnings.push(warn(Code::OneDirectionOnly, format!(
            "UMBmark not estimated: it needs CW and CCW square runs with ground truth (found {} CW, {} CCW)",
            cw.len(),
            ccw.len()
        )));
        return (None, None);
    }
    let xy = |v: &[usize]| -> Vec<[f64; 2]> {
        v.iter()
            .map(|&i| {
                let e = m[i].error().unwrap();
                [e.x, e.y]
            })
            .collect()
    };
    let sides: Vec<f64> = cw
        .iter()
        .chain(&ccw)
        .filter_map(|&i| seg.runs[i].side_m)
        .collect();
    let side = sides.iter().sum::<f64>() / sides.len() as f64;
    if sides.iter().any(|s| (s / side - 1.0).abs() > 0.05) {
        warnings.push(warn(
            Code::SquareSizesDiffer,
            "UMBmark: the squares differ in size by more than 5 %; their mean side is used",
        ));
    }
    let (ecw, eccw) = (xy(&cw), xy(&ccw));
    let b = opt.belief.wheelbase;
    let est = match umbmark(&ecw, &eccw, side, b) {
        Ok(u) => u,
        Err(e) => {
            warnings.push(warn(Code::UmbmarkFailed, format!("UMBmark failed: {e}")));
            return (None, None);
        }
    };
    let f = est.xy.factors();
    let (eb, ed, how, basis) =
        match umbmark_bootstrap(&ecw, &eccw, side, b, 2000, opt.seed, opt.level) {
            Ok((eb, ed)) => (
                ci(&eb),
                ci(&ed),
                format!(
                    "bootstrap over runs (2000 resamples), 95 % percentile; {UMBMARK_APPROXIMATE}"
                ),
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

/// The calibration track: the CW and CCW squares when both directions were driven (other
/// polygons then verify), otherwise every closed polygon.
fn calibration_track(seg: &Segmentation) -> Vec<usize> {
    let kinds = |pred: &dyn Fn(RunKind) -> bool| -> Vec<usize> {
        (0..seg.runs.len())
            .filter(|&i| pred(seg.runs[i].kind))
            .collect()
    };
    let squares = kinds(&|k| matches!(k, RunKind::SquareCw | RunKind::SquareCcw));
    let both = squares
        .iter()
        .any(|&i| seg.runs[i].kind == RunKind::SquareCw)
        && squares
            .iter()
            .any(|&i| seg.runs[i].kind == RunKind::SquareCcw);
    if both {
        squares
    } else {
        kinds(&|k| k.is_closed_polygon())
    }
}

fn estimate_heading(
    seg: &Segmentation,
    m: &[RunMeasure],
    opt: &Options,
    gyro_bias_se: f64,
    warnings: &mut Vec<Diagnosis>,
) -> Option<MethodEstimate> {
    let closed = calibration_track(seg);
    // Back-and-forth runs are closed runs too (S = 2L, Φ = π or 0): in the least squares
    // they pin the straight-leg term u and so E_d (math.md §3.4).
    let (runs, used_gyro) = heading_runs(seg, m);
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
    let bias_se = if used_gyro { gyro_bias_se } else { 0.0 };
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
        let turns: Vec<TurnLeg> = heading_run_indices(seg)
            .into_iter()
            .flat_map(|i| m[i].turn_legs.iter().map(|t| t.leg))
            .collect();
        if turns.len() >= MIN_TURN_LEGS && runs.len() >= 3 {
            match crate::estimate::heading::turn_leg_estimate(&turns, &runs, b, bias_se, opt.level)
            {
                Ok(est) => {
                    return Some(MethodEstimate {
                        runs_used: runs.len(),
                        params: opt.belief.corrected(est.factors),
                        e_b: est.factors.e_b,
                        e_d: est.factors.e_d,
                        e_b_ci95: est.e_b_ci95,
                        e_d_ci95: est.e_d_ci95,
                        uncertainty: est.how,
                        interval_basis: IntervalBasis::Residuals,
                    })
                }
                Err(e) => warnings.push(warn(
                    Code::HeadingFailed,
                    format!("heading method: the turn-leg fit failed ({e}); E_b, E_d come from whole runs"),
                )),
            }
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

/// Measures the gyro's scale-factor error against the ground truth over the calibration runs
/// and, when it is significant, divides every gyro turn (runs and spot-turn legs) by 1 + s:
/// the heading method takes E_b from gyro turns, so an uncorrected scale error of s would
/// bias E_b by about −s.
fn gyro_scale_check(
    seg: &Segmentation,
    m: &mut [RunMeasure],
    level: f64,
    warnings: &mut Vec<Diagnosis>,
) -> Option<GyroScale> {
    use crate::estimate::heading::{gyro_scale_error, TurnPair};
    use crate::model::odometry::wrap_angle;
    let calib = || {
        seg.runs
            .iter()
            .zip(m.iter())
            .filter(|(r, _)| r.is_calibration_run())
            .map(|(_, mm)| mm)
    };
    // The spot-turn legs with ground truth on both sides (their stops lie inside the runs,
    // away from the hand moves between runs), else whole runs.
    let legs: Vec<TurnPair> = calib()
        .flat_map(|mm| mm.turn_legs.iter())
        .filter_map(|t| {
            Some(TurnPair {
                gyro_rad: t.leg.heading_error_rad + t.leg.turning_rad,
                truth_rad: t.truth_turn_rad?,
            })
        })
        .collect();
    let runs: Vec<TurnPair> = calib()
        .filter_map(|mm| {
            let g = mm.gyro_turn?;
            let t = mm.truth_relative()?;
            Some(TurnPair {
                gyro_rad: g,
                truth_rad: g + wrap_angle(t.theta - g),
            })
        })
        .collect();
    let (pairs, what) = if legs.len() >= MIN_TURN_LEGS {
        (legs, "spot turns")
    } else {
        (runs, "runs")
    };
    let iv = gyro_scale_error(&pairs, level).ok()?;
    let applied = iv.estimate.abs() > 3.0 * iv.sd && iv.estimate.abs() > 3e-4;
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

/// Spot-turn legs the heading method needs before it takes E_b from the legs.
const MIN_TURN_LEGS: usize = 6;

/// The closed runs and back-and-forth runs the heading method fits, as `HeadingRun`s (gyro
/// heading errors when every run has one, else ground truth), and whether the gyro was used.
fn heading_runs(seg: &Segmentation, m: &[RunMeasure]) -> (Vec<HeadingRun>, bool) {
    let fitted = heading_run_indices(seg);
    let used_gyro = fitted.iter().all(|&i| m[i].gyro_turn.is_some());
    let runs = fitted
        .iter()
        .filter_map(|&i| {
            let mm = &m[i];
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
    let z = crate::estimate::uncertainty::normal_quantile(0.5 + level / 2.0);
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

/// Fills in model-based intervals where the runs were too few for data-based ones, with k
/// estimated from the back-and-forth runs, else the configured k, else [`DEFAULT_K`]; each
/// such interval gets an `interval-model-based` diagnosis, and an interval that cannot be
/// made at all an `interval-unavailable` one.
#[allow(clippy::too_many_arguments)]
fn model_based_intervals(
    s: &Signals,
    seg: &Segmentation,
    m: &[RunMeasure],
    opt: &Options,
    nonsys: Option<&Nonsystematic>,
    gyro_bias_se: f64,
    umb: Option<&mut MethodEstimate>,
    heading: Option<&mut MethodEstimate>,
    warnings: &mut Vec<Diagnosis>,
) {
    let (k, source) = match (nonsys, opt.prior_k) {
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
            NoiseConstants::equal(DEFAULT_K),
            "ASSUMED (the paper's robot; set [noise] k_r, k_l in the config or drive back-and-forth runs)"
                .to_string(),
        ),
    };
    let label = format!("k_r = {:.2e}, k_l = {:.2e} m {source}", k.k_r, k.k_l);
    let b = opt.belief.wheelbase;
    if let Some(h) = heading.filter(|h| h.interval_basis == IntervalBasis::None) {
        let (runs, used_gyro) = heading_runs(seg, m);
        let bias_se = if used_gyro { gyro_bias_se } else { 0.0 };
        let fit = ErrorFactors {
            e_b: h.e_b,
            e_d: h.e_d,
        };
        match heading_interval(&runs, b, Some((k.k_r, k.k_l)), bias_se, opt.level, &fit) {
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
    if let Some(u) = umb.filter(|u| u.interval_basis == IntervalBasis::None) {
        let pick = |k: RunKind| -> Vec<usize> {
            (0..seg.runs.len())
                .filter(|&i| seg.runs[i].kind == k && m[i].error().is_some())
                .collect()
        };
        let (cw, ccw) = (pick(RunKind::SquareCw), pick(RunKind::SquareCcw));
        let side = cw
            .iter()
            .chain(&ccw)
            .filter_map(|&i| seg.runs[i].side_m)
            .sum::<f64>()
            / (cw.len() + ccw.len()) as f64;
        let xy = |v: &[usize]| -> Vec<[f64; 2]> {
            v.iter()
                .map(|&i| {
                    let e = m[i].error().unwrap();
                    [e.x, e.y]
                })
                .collect()
        };
        // Eq. 9 along each recorded run with the UMBmark-corrected parameters.
        let cov = |v: &[usize]| -> Vec<[[f64; 2]; 2]> {
            v.iter()
                .map(|&i| {
                    let (a_r, a_l) = sensitivity_along(&s.wheels, &u.params, m[i].i0, m[i].i1);
                    let c = a_r * k.k_r + a_l * k.k_l;
                    [[c[(0, 0)], c[(0, 1)]], [c[(1, 0)], c[(1, 1)]]]
                })
                .collect()
        };
        match umbmark_parametric(
            &xy(&cw),
            &xy(&ccw),
            &cov(&cw),
            &cov(&ccw),
            side,
            b,
            2000,
            opt.seed,
            opt.level,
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
}

/// Final position error of a replay with `params` against ground truth, in the start frame.
fn replay_error(s: &Signals, m: &RunMeasure, params: &WheelParams) -> Option<f64> {
    let t = m.truth_relative()?;
    let end = replay(&s.wheels, params, m.i0, m.i1, Pose2::ORIGIN, |_, _| {});
    Some((t.x - end.x).hypot(t.y - end.y))
}

fn verify(
    s: &Signals,
    seg: &Segmentation,
    m: &[RunMeasure],
    wheels: &VerificationWheels,
) -> (Vec<VerificationRow>, Vec<Comparison>) {
    let track = calibration_track(seg);
    let mut rows = Vec::new();
    let mut ordinal = std::collections::HashMap::new();
    for (i, (r, mm)) in seg.runs.iter().zip(m).enumerate() {
        let n = ordinal.entry(r.kind.label()).or_insert(0usize);
        *n += 1;
        if !r.kind.is_closed_polygon() {
            continue;
        }
        let Some(nominal) = replay_error(s, mm, &wheels.nominal) else {
            continue;
        };
        rows.push(VerificationRow {
            run: i,
            kind: r.kind.label(),
            label: run_label(r.kind, *n, r.side_m),
            used_for_calibration: track.contains(&i),
            nominal_m: nominal,
            umbmark_m: wheels.umbmark.and_then(|p| replay_error(s, mm, &p)),
            heading_m: wheels.heading.and_then(|p| replay_error(s, mm, &p)),
        });
    }
    let held_out: Vec<&VerificationRow> = rows.iter().filter(|r| !r.used_for_calibration).collect();
    let (set, in_sample): (Vec<&VerificationRow>, bool) = if held_out.len() >= 2 {
        (held_out, false)
    } else {
        (rows.iter().collect(), true)
    };
    let col = |f: &dyn Fn(&VerificationRow) -> Option<f64>| -> Option<Vec<f64>> {
        set.iter().map(|r| f(r)).collect()
    };
    let nominal = col(&|r| Some(r.nominal_m));
    let um = col(&|r| r.umbmark_m);
    let hd = col(&|r| r.heading_m);
    let mut comps = Vec::new();
    let mut add =
        |a: &'static str, va: &Option<Vec<f64>>, b: &'static str, vb: &Option<Vec<f64>>| {
            if let (Some(x), Some(y)) = (va, vb) {
                if let Ok(t) = spss_ttest(x, y, 0.05) {
                    comps.push(Comparison {
                        a,
                        b,
                        runs: x.len(),
                        in_sample,
                        mean_a_m: crate::stats::mean(x),
                        mean_b_m: crate::stats::mean(y),
                        test: t,
                    });
                }
            }
        };
    add("heading", &hd, "nominal", &nominal);
    add("umbmark", &um, "nominal", &nominal);
    add("heading", &hd, "umbmark", &um);
    (rows, comps)
}
