//! `calibrate` from conditioned signals to results, in four steps: measure (segmentation,
//! per-run and per-leg measurements, gyro bias and scale, trajectory intervals:
//! [`super::measurements`]) → estimate (each method a function of the measurements:
//! [`super::methods`]) → verify (replays, t-tests, agreement, track advice:
//! [`super::verify`]) → [`Calibration`], which the report and the scene read. Missing pieces
//! give a diagnosis (in `warnings`), not a number.

use super::measure::{RunMeasure, Signals};
use super::measurements::{measure, GyroScale, Measurements};
use super::methods::legs::{Nonsystematic, ScaleEstimate};
use super::methods::trajectory::TrajectoryEstimate;
use super::methods::{estimate, Estimates, MethodEstimate};
use super::verify::{
    verify, Agreement, Comparison, TrackAdvice, Verification, VerificationRow, VerificationWheels,
};
use crate::diagnosis::Diagnosis;
use crate::estimate::umbmark::Umbmark;
use crate::model::execute::NoiseConstants;
use crate::model::{Geometry, WheelParams};
use crate::segment::{RunKind, SegmentConfig, Segmentation};
use crate::signals::gyro::BiasEstimate;
use crate::signals::intervals::IntervalOptions;
use serde::Serialize;

/// Which estimate the calibrated parameters come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    Heading,
    Umbmark,
    Trajectory,
    /// Wheels against the gyro over ordinary driving (`methods.gyro`).
    Gyro,
}

impl Method {
    /// Every method, in the order the report lists them.
    pub const ALL: [Method; 4] = [
        Method::Heading,
        Method::Umbmark,
        Method::Trajectory,
        Method::Gyro,
    ];

    /// The name the command line, the JSON report (`methods.NAME`) and the Python binding use.
    pub fn name(self) -> &'static str {
        match self {
            Method::Heading => "heading",
            Method::Umbmark => "umbmark",
            Method::Trajectory => "trajectory",
            Method::Gyro => "gyro",
        }
    }
}

impl std::str::FromStr for Method {
    type Err = String;

    /// A method by its [`Method::name`], case-insensitive.
    fn from_str(s: &str) -> Result<Self, String> {
        Method::ALL
            .into_iter()
            .find(|m| m.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| {
                let names: Vec<String> = Method::ALL
                    .iter()
                    .map(|m| format!("{:?}", m.name()))
                    .collect();
                format!("method {s:?}: expected one of {}", names.join(", "))
            })
    }
}

/// Where the trajectory method's intervals come from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TrajectoryReference {
    /// No `[reference]` configured: the ground truth, when the recording has one, is the
    /// moving reference (default interval options).
    GroundTruth,
    /// The recording's `[reference]` track, cut with these options.
    Reference(IntervalOptions),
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
    /// [`super::methods::DEFAULT_K`] is assumed and said so.
    pub prior_k: Option<NoiseConstants>,
    /// The trajectory method's reference (None: the method is not run).
    pub trajectory: Option<TrajectoryReference>,
    /// How a GPS is used for E_s (antenna lever arm, weights, heading knots).
    pub gps: super::gps_method::GpsOptions,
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
            trajectory: None,
            gps: Default::default(),
        }
    }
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
    pub trajectory: Option<TrajectoryEstimate>,
    /// Pairwise E_b/E_d agreement of the methods that produced estimates.
    pub agreement: Vec<Agreement>,
    /// Distance scale E_s: from straight legs against ground truth, else from GPS (None
    /// without either).
    pub scale: Option<ScaleEstimate>,
    /// E_s from GPS when a GPS track gave one (also when ground truth's legs are `scale`).
    pub gps_scale: Option<ScaleEstimate>,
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
            gps_scale: None,
            gyro: None,
            warnings: Vec::new(),
        }
    }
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
        RunKind::Standstill => "standstill",
    };
    match side {
        Some(s) => format!("{name} #{ordinal}, {s:.2} m"),
        None => format!("{name} #{ordinal}"),
    }
}

/// Runs the whole analysis on one set of signals: measure → estimate → verify.
pub fn calibrate(s: &Signals, opt: &Options) -> Calibration {
    let m = measure(s, opt);
    if !opt.estimate {
        return Calibration::assemble(m, Estimates::default(), Verification::default());
    }
    let mut e = estimate(&m, opt);
    // E_s from GPS (with the gyro's heading and the standstill bias): the scale when no
    // straight legs against ground truth measured one. Before the gyro method, whose
    // parameters carry E_s.
    let gps_scale = super::gps_method::estimate(
        &super::gps_method::Inputs {
            signals: s,
            segmentation: &m.segmentation,
            bias: m.gyro_bias.as_ref(),
            gyro_scale_error: m
                .gyro_scale
                .as_ref()
                .filter(|g| g.applied)
                .map_or(0.0, |g| g.scale_error),
            gyro_excluded: m.gyro_excluded,
        },
        opt,
        &mut e.warnings,
    );
    if e.scale.is_none() {
        e.scale = gps_scale.clone();
    }
    // The gyro method reads the gyro and wheel tracks over all driving (not only the runs),
    // with the bias and gyro scale the measure step found.
    // Not when the measure step found the gyro at fault against the ground truth.
    e.gyro = if m.gyro_excluded {
        None
    } else {
        super::gyro_method::estimate(
            &super::gyro_method::Inputs {
                signals: s,
                segmentation: &m.segmentation,
                bias: m.gyro_bias.as_ref(),
                gyro_scale: m.gyro_scale.as_ref(),
                scale: e.scale.as_ref(),
            },
            opt,
            &mut e.warnings,
        )
    };
    let v = verify(&m, &e, opt);
    let mut c = Calibration::assemble(m, e, v);
    c.gps_scale = gps_scale;
    c
}

impl Calibration {
    /// The results of the three steps in one value, diagnoses in the order they were found.
    fn assemble(m: Measurements, e: Estimates, v: Verification) -> Calibration {
        let mut warnings = m.warnings;
        warnings.extend(e.warnings);
        Calibration {
            segmentation: m.segmentation,
            measures: m.runs,
            gyro_bias: m.gyro_bias,
            gyro_scale: m.gyro_scale,
            nonsystematic: e.nonsystematic,
            umbmark: e.umbmark,
            umbmark_detail: e.umbmark_detail,
            heading: e.heading,
            verification: v.rows,
            verification_wheels: v.wheels,
            comparisons: v.comparisons,
            track: v.track,
            trajectory: e.trajectory,
            agreement: v.agreement,
            scale: e.scale,
            gps_scale: None,
            gyro: e.gyro,
            warnings,
        }
    }
}
