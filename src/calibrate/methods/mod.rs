//! The estimate step of `calibrate`: every method is a function of the [`Measurements`]
//! (and of the estimates it builds on), in its own module:
//!
//! - [`umbmark`]: E_b, E_d from the end errors of CW and CCW squares (Borenstein);
//! - [`heading`]: E_b, E_d from the heading errors of closed runs and spot-turn legs;
//! - [`legs`]: k_r, k_l and the distance scale E_s from straight legs (or k from
//!   back-and-forth runs), about the odometry the two methods above calibrated;
//! - [`trajectory`]: wheel radii, wheelbase and sensor pose from the intervals of a moving
//!   reference (Censi et al. 2013).
//!
//! Model-based intervals for the first two need k, so they are filled in after [`legs`]. A
//! new method is one more module and one more line in [`estimate`].

pub mod heading;
pub mod legs;
pub mod trajectory;
pub mod umbmark;

use super::measurements::Measurements;
use super::pipeline::Options;
use crate::diagnosis::Diagnosis;
use crate::estimate::umbmark::Umbmark;
use crate::estimate::uncertainty::Interval;
use crate::model::WheelParams;
use crate::segment::{RunKind, Segmentation};
use legs::{Nonsystematic, ScaleEstimate};
use serde::Serialize;
use trajectory::TrajectoryEstimate;

/// k assumed for model-based intervals when neither the recording nor the config gives one:
/// the paper's robot (√k = 0.0013 m^½).
pub const DEFAULT_K: f64 = 1.69e-6;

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

/// What the methods estimated.
#[derive(Clone, Debug, Default)]
pub struct Estimates {
    pub umbmark: Option<MethodEstimate>,
    pub umbmark_detail: Option<Umbmark>,
    pub heading: Option<MethodEstimate>,
    pub nonsystematic: Option<Nonsystematic>,
    pub scale: Option<ScaleEstimate>,
    pub trajectory: Option<TrajectoryEstimate>,
    /// The gyro method (run by `pipeline::calibrate` on the tracks).
    pub gyro: Option<super::gyro_method::GyroEstimate>,
    /// Diagnoses of the methods, in the order they ran.
    pub warnings: Vec<Diagnosis>,
}

/// Runs every method on the measurements.
pub fn estimate(m: &Measurements, opt: &Options) -> Estimates {
    let mut warnings = Vec::new();
    let (mut umb, umbmark_detail) = umbmark::estimate(m, opt, &mut warnings);
    let mut heading = heading::estimate(m, opt, &mut warnings);
    // Non-systematic errors are measured about the calibrated odometry: with large
    // systematic errors the true path leaves the believed one and eq. 9 linearised along the
    // belief would mix heading noise into the along-track error.
    let reference = heading
        .as_ref()
        .or(umb.as_ref())
        .map(|e| e.params)
        .unwrap_or(opt.belief);
    let (nonsystematic, scale) = legs::estimate(m, opt, &reference, &mut warnings);
    let k = legs::model_k(nonsystematic.as_ref(), opt.prior_k);
    if let Some(h) = heading.as_mut() {
        heading::model_interval(h, m, opt, &k, &mut warnings);
    }
    if let Some(u) = umb.as_mut() {
        umbmark::model_interval(u, m, opt, &k, &mut warnings);
    }
    let trajectory = trajectory::estimate_measured(m, opt, &mut warnings);
    Estimates {
        umbmark: umb,
        umbmark_detail,
        heading,
        nonsystematic,
        scale,
        trajectory,
        gyro: None,
        warnings,
    }
}

pub(crate) fn ci(i: &Interval) -> [f64; 2] {
    [i.lo, i.hi]
}

/// The calibration track: the CW and CCW squares when both directions were driven (other
/// polygons then verify), otherwise every closed polygon.
pub fn calibration_track(seg: &Segmentation) -> Vec<usize> {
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
