//! Per-run measurements: where ground truth says the robot started and stopped, what the
//! belief odometry says, how far the gyro turned, and the encoder sums — everything the
//! estimators need, taken from the segmented signals.

use crate::model::covariance::{propagate_step, Cov3};
use crate::model::odometry::odometry_step;
use crate::model::{Pose2, WheelParams};
use crate::segment::{LegKind, Run};
use crate::signals::gyro::{self, BiasEstimate};
use crate::signals::truth::{average_pose, StopPose};
use crate::signals::{lower_bound, GyroTrack, PoseTrack, WheelTrack};

/// The conditioned signals of one recording.
#[derive(Clone, Debug, Default)]
pub struct Signals {
    pub wheels: WheelTrack,
    pub gyro: Option<GyroTrack>,
    /// Ground truth after outlier rejection.
    pub truth: Option<PoseTrack>,
    /// A moving pose reference for the trajectory method (mounting unknown), in time order.
    pub reference: Option<PoseTrack>,
}

/// How long a stop window next to a run is averaged for ground truth, s.
pub const STOP_AVERAGE_S: f64 = 3.0;
/// Ground-truth samples farther than this from the stop's median are dropped, m.
pub const STOP_INLIER_M: f64 = 0.05;

/// Measurements of one run.
#[derive(Clone, Debug)]
pub struct RunMeasure {
    /// Wheel sample span of the run (i0..=i1).
    pub i0: usize,
    pub i1: usize,
    pub truth_start: Option<StopPose>,
    pub truth_end: Option<StopPose>,
    /// Belief odometry end pose in the run's start frame.
    pub odo_end: Pose2,
    /// Integrated gyro heading change over the run, bias removed (unwrapped), rad.
    pub gyro_turn: Option<f64>,
    /// Total wheel rotations ΣΔφ_R, ΣΔφ_L (rad) and belief wheel travel Σ|Δs| (m).
    pub sum_dphi_r: f64,
    pub sum_dphi_l: f64,
    pub travel_r_m: f64,
    pub travel_l_m: f64,
    /// Signed straight length S (straight legs) and commanded turning Φ (spot-turn legs),
    /// by belief odometry.
    pub straight_m: f64,
    pub turning_rad: f64,
    pub duration_s: f64,
}

impl RunMeasure {
    /// Ground-truth end pose in the start frame.
    pub fn truth_relative(&self) -> Option<Pose2> {
        match (&self.truth_start, &self.truth_end) {
            (Some(s), Some(e)) => {
                let mut r = e.pose.relative_to(&s.pose);
                r.theta = crate::model::odometry::wrap_angle(r.theta);
                Some(r)
            }
            _ => None,
        }
    }

    /// Final error (true − odometry) in the start frame, heading unwrapped against the
    /// odometry's (ground truth heading is absolute and wrapped; the error is small).
    pub fn error(&self) -> Option<Pose2> {
        let t = self.truth_relative()?;
        let dth = crate::model::odometry::wrap_angle(t.theta - self.odo_end.theta);
        Some(Pose2::new(t.x - self.odo_end.x, t.y - self.odo_end.y, dth))
    }

    /// Heading error from the gyro: gyro turn − odometry turn.
    pub fn gyro_heading_error(&self) -> Option<f64> {
        self.gyro_turn.map(|g| g - self.odo_end.theta)
    }
}

/// Replays the wheel samples i0..=i1 through eq. 8 with `params`, from `start`; calls
/// `visit(index, pose)` for every sample (including i0 at `start`). Returns the end pose.
pub fn replay(
    w: &WheelTrack,
    params: &WheelParams,
    i0: usize,
    i1: usize,
    start: Pose2,
    mut visit: impl FnMut(usize, Pose2),
) -> Pose2 {
    let mut p = start;
    visit(i0, p);
    for i in i0..i1 {
        let ds_r = params.r_right * (w.right_rad[i + 1] - w.right_rad[i]);
        let ds_l = params.r_left * (w.left_rad[i + 1] - w.left_rad[i]);
        p = odometry_step(p, ds_r, ds_l, params.wheelbase);
        visit(i + 1, p);
    }
    p
}

/// (A_r, A_l) of eq. 9 along the recorded increments of samples i0..=i1 (belief odometry).
pub fn sensitivity_along(
    w: &WheelTrack,
    belief: &WheelParams,
    i0: usize,
    i1: usize,
) -> (Cov3, Cov3) {
    let (mut a_r, mut a_l) = (Cov3::zeros(), Cov3::zeros());
    let mut p = Pose2::ORIGIN;
    for i in i0..i1 {
        let ds_r = belief.r_right * (w.right_rad[i + 1] - w.right_rad[i]);
        let ds_l = belief.r_left * (w.left_rad[i + 1] - w.left_rad[i]);
        a_r = propagate_step(&a_r, &p, ds_r, ds_l, belief.wheelbase, 1.0, 0.0);
        a_l = propagate_step(&a_l, &p, ds_r, ds_l, belief.wheelbase, 0.0, 1.0);
        p = odometry_step(p, ds_r, ds_l, belief.wheelbase);
    }
    (a_r, a_l)
}

/// Ground truth averaged over the part of a stop next to a run: the last
/// [`STOP_AVERAGE_S`] before it (`before = true`) or the first after it. A window is accepted
/// when at least 80 % of its samples agree with its median (within [`STOP_INLIER_M`]) and
/// their spread is below 2 cm; otherwise the robot was moved in it (carried, pushed) and a
/// shorter window next to the run is tried (1 s, then 0.5 s). Outliers and dropouts inside
/// the window are tolerated by the same rule.
pub fn stop_pose(truth: &PoseTrack, stop: (i64, i64), edge: i64, before: bool) -> Option<StopPose> {
    for secs in [STOP_AVERAGE_S, 1.0, 0.5] {
        let len = (secs * 1e9) as i64;
        let (a, b) = if before {
            ((edge - len).max(stop.0), edge)
        } else {
            (edge, (edge + len).min(stop.1))
        };
        let total = lower_bound(&truth.t_ns, b.saturating_add(1)) - lower_bound(&truth.t_ns, a);
        if let Some(p) = average_pose(truth, a, b, STOP_INLIER_M, 2) {
            if p.samples * 5 >= total * 4 && p.position_sd <= 0.02 {
                return Some(p);
            }
        }
    }
    None
}

/// Measures one run.
pub fn measure_run(
    s: &Signals,
    run: &Run,
    belief: &WheelParams,
    bias: Option<&BiasEstimate>,
) -> RunMeasure {
    let w = &s.wheels;
    let i0 = run.legs.first().map(|l| l.i0).unwrap_or(0);
    let i1 = run.legs.last().map(|l| l.i1).unwrap_or(i0);
    let odo_end = replay(w, belief, i0, i1, Pose2::ORIGIN, |_, _| {});
    let (mut travel_r, mut travel_l) = (0.0, 0.0);
    for i in i0..i1 {
        travel_r += (belief.r_right * (w.right_rad[i + 1] - w.right_rad[i])).abs();
        travel_l += (belief.r_left * (w.left_rad[i + 1] - w.left_rad[i])).abs();
    }
    let (t0, t1) = (w.t_ns[i0], w.t_ns[i1]);
    let gyro_turn = s.gyro.as_ref().and_then(|g| {
        let covered = lower_bound(&g.t_ns, t0) > 0 && lower_bound(&g.t_ns, t1) < g.t_ns.len();
        covered.then(|| gyro::integrate(g, bias.map(|b| b.bias).unwrap_or(0.0), t0, t1))
    });
    let (truth_start, truth_end) = match &s.truth {
        Some(t) => (
            stop_pose(t, run.stop_before, run.start_ns, true),
            stop_pose(t, run.stop_after, run.end_ns, false),
        ),
        None => (None, None),
    };
    let straight_m = run
        .legs
        .iter()
        .filter(|l| l.kind == LegKind::Straight)
        .map(|l| l.length_m)
        .sum();
    let turning_rad = run
        .legs
        .iter()
        .filter(|l| l.kind == LegKind::SpotTurn)
        .map(|l| l.turn_rad)
        .sum();
    RunMeasure {
        i0,
        i1,
        truth_start,
        truth_end,
        odo_end,
        gyro_turn,
        sum_dphi_r: w.right_rad[i1] - w.right_rad[i0],
        sum_dphi_l: w.left_rad[i1] - w.left_rad[i0],
        travel_r_m: travel_r,
        travel_l_m: travel_l,
        straight_m,
        turning_rad,
        duration_s: (t1 - t0) as f64 * 1e-9,
    }
}

/// Standstill windows for the gyro bias: every stop of at least 1 s, trimmed by 0.3 s at
/// both ends (motion edges).
pub fn bias_windows(stops: &[(i64, i64)]) -> Vec<(i64, i64)> {
    let trim = 300_000_000;
    stops
        .iter()
        .filter(|s| s.1 - s.0 >= 1_000_000_000)
        .map(|s| (s.0 + trim, s.1 - trim))
        .collect()
}
