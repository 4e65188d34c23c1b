//! Per-run measurements: where ground truth says the robot started and stopped, what the
//! belief odometry says, how far the gyro turned, and the encoder sums — everything the
//! estimators need, taken from the segmented signals.

use crate::estimate::heading::TurnLeg;
use crate::model::covariance::{propagate_step, Cov3};
use crate::model::odometry::{odometry_step, odometry_step_tangent};
use crate::model::{Pose2, WheelParams};
use crate::segment::{HandMove, LegKind, Run, Segmentation};
use crate::signals::gyro::{self, BiasEstimate};
use crate::signals::truth::{robust_pose, StopPose};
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
    /// GPS fixes (`[gps]`, or the only NavSatFix topic).
    pub gps: Option<crate::signals::GpsTrack>,
}

/// The gyro is integrated this far into the stops around a run, ns.
const GYRO_PAD_NS: i64 = 250_000_000;

/// At most this much of a stop next to a run is averaged for ground truth, s.
pub const STOP_AVERAGE_S: f64 = 10.0;
/// Ground-truth samples this close to the motion edge of a stop are not averaged, s.
pub const STOP_EDGE_TRIM_S: f64 = 0.15;

/// Ground truth at both ends of one piece of a run (a piece ends at a hand move or at the
/// end of the run), and the wheel samples it spans.
#[derive(Clone, Copy, Debug)]
pub struct Piece {
    pub i0: usize,
    pub i1: usize,
    pub truth_start: Option<StopPose>,
    pub truth_end: Option<StopPose>,
}

impl Piece {
    /// Ground-truth end pose in the piece's start frame.
    pub fn truth_relative(&self) -> Option<Pose2> {
        let (s, e) = (self.truth_start?, self.truth_end?);
        let mut r = e.pose.relative_to(&s.pose);
        r.theta = crate::model::odometry::wrap_angle(r.theta);
        Some(r)
    }

    /// Covariance of the measurement noise of [`Piece::truth_relative`] (both stop poses'
    /// averaging noise; the start heading's noise swings the end position about the start).
    pub fn truth_noise(&self) -> Option<Cov3> {
        let (s, e) = (self.truth_start?, self.truth_end?);
        let rel = self.truth_relative()?;
        let vp = 0.5 * (s.var_mean[0] + s.var_mean[1] + e.var_mean[0] + e.var_mean[1]);
        let vt0 = s.var_mean[2];
        let j = [-rel.y, rel.x];
        let mut r = Cov3::zeros();
        r[(0, 0)] = vp + vt0 * j[0] * j[0];
        r[(1, 1)] = vp + vt0 * j[1] * j[1];
        r[(0, 1)] = vt0 * j[0] * j[1];
        r[(1, 0)] = r[(0, 1)];
        r[(2, 2)] = vt0 + e.var_mean[2];
        for k in 0..2 {
            r[(k, 2)] = vt0 * j[k];
            r[(2, k)] = r[(k, 2)];
        }
        Some(r)
    }
}

/// Measurements of one straight leg with ground truth at both ends.
#[derive(Clone, Copy, Debug)]
pub struct LegMeasure {
    /// Index of the run and of the leg in it.
    pub run: usize,
    pub leg: usize,
    pub piece: Piece,
    /// Signed length by belief odometry, m.
    pub length_m: f64,
}

/// Measurements of one run.
#[derive(Clone, Debug)]
pub struct RunMeasure {
    /// Wheel sample span of the run (i0..=i1).
    pub i0: usize,
    pub i1: usize,
    pub truth_start: Option<StopPose>,
    pub truth_end: Option<StopPose>,
    /// The run's pieces between hand moves (one piece when there is none).
    pub pieces: Vec<Piece>,
    /// Belief odometry end pose in the run's start frame.
    pub odo_end: Pose2,
    /// Integrated gyro heading change over the run, bias removed (unwrapped), hand moves
    /// inside the run left out, rad.
    pub gyro_turn: Option<f64>,
    /// The spot-turn legs with their gyro heading errors (empty without a gyro or its bias).
    pub turn_legs: Vec<TurnLegMeasure>,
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
    /// Ground-truth end pose in the start frame, as the wheels drove it: the pieces' relative
    /// motions composed, so that a hand move inside the run (the hand turn of a
    /// back-and-forth) is left out.
    pub fn truth_relative(&self) -> Option<Pose2> {
        if self.pieces.is_empty() {
            return None;
        }
        let mut p = Pose2::ORIGIN;
        for piece in &self.pieces {
            p = p.compose(&piece.truth_relative()?);
        }
        p.theta = crate::model::odometry::wrap_angle(p.theta);
        Some(p)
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

/// Sensitivity of the end pose of samples i0..=i1 (odometry with `params`, from the origin)
/// to the two residual errors the straight-leg fit allows for: columns (β_s, β_θ), a scale
/// error of every increment (Δs and Δθ by 1 + β_s) and a heading drift per metre (Δθ by
/// β_θ·Δs, a residual E_d error). On a perfectly straight leg of signed length L this is
/// ((L, 0), (0, L²/2), (0, L)); a leg that curves (the robot drives an arc when its wheels'
/// true diameters differ) also turns a drift error into an along-track one, −κ β_θ L³/3
/// for curvature κ, which a straight-line design would put into the scale.
pub fn mean_design_along(
    w: &WheelTrack,
    params: &WheelParams,
    i0: usize,
    i1: usize,
) -> [[f64; 2]; 3] {
    let (mut d_s, mut d_th) = ([0.0; 3], [0.0; 3]);
    let mut p = Pose2::ORIGIN;
    for i in i0..i1 {
        let ds_r = params.r_right * (w.right_rad[i + 1] - w.right_rad[i]);
        let ds_l = params.r_left * (w.left_rad[i + 1] - w.left_rad[i]);
        let ds = 0.5 * (ds_r + ds_l);
        let dth = (ds_r - ds_l) / params.wheelbase;
        d_s = odometry_step_tangent(p, ds, dth, d_s, ds, dth);
        d_th = odometry_step_tangent(p, ds, dth, d_th, 0.0, ds);
        p = odometry_step(p, ds_r, ds_l, params.wheelbase);
    }
    [[d_s[0], d_th[0]], [d_s[1], d_th[1]], [d_s[2], d_th[2]]]
}

/// Ground truth at a stop next to motion: the robust average
/// ([`crate::signals::truth::robust_pose`]) of the part of the stop on the side of `edge` (the
/// motion edge: `before = true` when the stop precedes the motion), at most
/// [`STOP_AVERAGE_S`] long, trimmed by [`STOP_EDGE_TRIM_S`] at the edge, and never across a
/// hand move in the stop (the pose after the move starts the next motion; the pose before it
/// ends the previous one).
pub fn stop_pose(
    truth: &PoseTrack,
    stop: (i64, i64),
    edge: i64,
    before: bool,
    hand: Option<&HandMove>,
) -> Option<StopPose> {
    let (mut a, mut b) = stop;
    if let Some(h) = hand {
        if before {
            a = a.max(h.end_ns);
        } else {
            b = b.min(h.start_ns);
        }
    }
    let len = (STOP_AVERAGE_S * 1e9) as i64;
    let trim = ((STOP_EDGE_TRIM_S * 1e9) as i64).min((b - a).max(0) / 3);
    let (a, b) = if before {
        (a.max(edge - len), b.min(edge) - trim)
    } else {
        (a.max(edge) + trim, b.min(edge + len))
    };
    if b <= a {
        return None;
    }
    robust_pose(truth, a, b.saturating_add(1), 3)
}

/// The hand move inside a stop, if the segmentation found one.
fn hand_in(seg: &Segmentation, stop: Option<(i64, i64)>) -> Option<&HandMove> {
    stop.and_then(|s| seg.hand_move_in(s))
}

/// Pieces of a run: legs between hand moves, with ground truth at their ends.
fn pieces(s: &Signals, seg: &Segmentation, run: &Run) -> Vec<Piece> {
    let mut out = Vec::new();
    let mut start_leg = 0;
    for k in 0..run.legs.len() {
        let last = k + 1 == run.legs.len();
        let hand_after = !last
            && run.legs[k]
                .stop_after
                .is_some_and(|st| run.hand_moves.iter().any(|h| h.stop == st));
        if !(last || hand_after) {
            continue;
        }
        let (l0, l1) = (&run.legs[start_leg], &run.legs[k]);
        let stop_b = if start_leg == 0 {
            Some(l0.stop_before.unwrap_or(run.stop_before))
        } else {
            l0.stop_before
        };
        let stop_a = if last {
            Some(l1.stop_after.unwrap_or(run.stop_after))
        } else {
            l1.stop_after
        };
        let (ts, te) = match &s.truth {
            Some(t) => (
                stop_b.and_then(|st| stop_pose(t, st, l0.start_ns, true, hand_in(seg, Some(st)))),
                stop_a.and_then(|st| stop_pose(t, st, l1.end_ns, false, hand_in(seg, Some(st)))),
            ),
            None => (None, None),
        };
        out.push(Piece {
            i0: l0.i0,
            i1: l1.i1,
            truth_start: ts,
            truth_end: te,
        });
        start_leg = k + 1;
    }
    out
}

/// Straight legs of the calibration runs with ground truth at both ends (a stop before and
/// after the leg), for k_r, k_l and the distance scale.
pub fn measure_legs(s: &Signals, seg: &Segmentation) -> Vec<LegMeasure> {
    let Some(t) = &s.truth else {
        return Vec::new();
    };
    let straight = || {
        seg.runs
            .iter()
            .enumerate()
            .filter(|(_, run)| run.is_calibration_run())
            .flat_map(|(ri, run)| run.legs.iter().enumerate().map(move |(li, l)| (ri, li, l)))
            .filter(|(_, _, l)| l.kind == LegKind::Straight)
    };
    // A stop that ends one straight leg and starts another (the far end of a reverse run, the
    // start of the next run) is split at its middle between the two: the same ground-truth
    // samples in both legs would correlate their errors (in opposite directions along a
    // reverse run, so that they add up in the distance scale), which the fit takes as
    // independent. Two independent half averages carry the same information.
    let ends: std::collections::HashSet<(i64, i64)> =
        straight().filter_map(|(_, _, l)| l.stop_after).collect();
    let starts: std::collections::HashSet<(i64, i64)> =
        straight().filter_map(|(_, _, l)| l.stop_before).collect();
    let shared = |st: (i64, i64)| {
        ends.contains(&st) && starts.contains(&st) && hand_in(seg, Some(st)).is_none()
    };
    let mid = |st: (i64, i64)| st.0 + (st.1 - st.0) / 2;
    let mut out = Vec::new();
    for (ri, li, leg) in straight() {
        let (Some(sb), Some(sa)) = (leg.stop_before, leg.stop_after) else {
            continue;
        };
        let sb_own = if shared(sb) { (mid(sb), sb.1) } else { sb };
        let sa_own = if shared(sa) { (sa.0, mid(sa)) } else { sa };
        let ts = stop_pose(t, sb_own, leg.start_ns, true, hand_in(seg, Some(sb)));
        let te = stop_pose(t, sa_own, leg.end_ns, false, hand_in(seg, Some(sa)));
        if ts.is_none() || te.is_none() {
            continue;
        }
        out.push(LegMeasure {
            run: ri,
            leg: li,
            piece: Piece {
                i0: leg.i0,
                i1: leg.i1,
                truth_start: ts,
                truth_end: te,
            },
            length_m: leg.length_m,
        });
    }
    pool_noise(&mut out);
    out
}

/// Prior weight (degrees of freedom) of the session's pooled ground-truth noise against one
/// stop's own estimate.
const POOLED_NOISE_DF: f64 = 20.0;

/// Shrinks each stop pose's noise estimate towards the session's pooled one. A stop of a few
/// samples estimates its own variance badly, and a too-small variance in the denominator of
/// the leg likelihood would inflate k; stops that really are noisier keep most of theirs.
fn pool_noise(legs: &mut [LegMeasure]) {
    let mut num = [0.0; 3];
    let mut den = 0.0;
    for l in legs.iter() {
        for p in [l.piece.truth_start, l.piece.truth_end]
            .into_iter()
            .flatten()
        {
            let n = p.samples as f64;
            if p.samples >= 2 {
                for (acc, v) in num.iter_mut().zip(p.var_mean) {
                    *acc += v * n * (n - 1.0);
                }
                den += n - 1.0;
            }
        }
    }
    if den <= 0.0 {
        return;
    }
    let pooled = num.map(|v| v / den);
    for l in legs.iter_mut() {
        for p in [&mut l.piece.truth_start, &mut l.piece.truth_end]
            .into_iter()
            .flatten()
        {
            let n = p.samples as f64;
            let df = (n - 1.0).max(0.0);
            for (v, pool) in p.var_mean.iter_mut().zip(pooled) {
                let own = *v * n;
                *v = (df * own + POOLED_NOISE_DF * pool) / (df + POOLED_NOISE_DF) / n;
            }
        }
    }
}

/// Measures one run.
pub fn measure_run(
    s: &Signals,
    seg: &Segmentation,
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
    let pad = |stop: (i64, i64), before: bool| gyro_pad(seg, stop, before);
    let (g0, g1) = (
        t0 - pad(run.stop_before, true),
        t1 + pad(run.stop_after, false),
    );
    let gyro_turn = s.gyro.as_ref().and_then(|g| {
        let (t0, t1) = (g0, g1);
        let covered = lower_bound(&g.t_ns, t0) > 0 && lower_bound(&g.t_ns, t1) < g.t_ns.len();
        let b = bias.map(|b| b.bias).unwrap_or(0.0);
        covered.then(|| {
            let hands: f64 = run
                .hand_moves
                .iter()
                .map(|h| gyro::integrate(g, b, h.start_ns.max(t0), h.end_ns.min(t1)))
                .sum();
            gyro::integrate(g, b, t0, t1) - hands
        })
    });
    let turn_legs = match (&s.gyro, bias) {
        (Some(g), Some(b)) => turn_legs(g, &s.wheels, belief, s.truth.as_ref(), b.bias, seg, run),
        _ => Vec::new(),
    };
    let pieces = pieces(s, seg, run);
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
        truth_start: pieces.first().and_then(|p| p.truth_start),
        truth_end: pieces.last().and_then(|p| p.truth_end),
        pieces,
        odo_end,
        gyro_turn,
        turn_legs,
        sum_dphi_r: w.right_rad[i1] - w.right_rad[i0],
        sum_dphi_l: w.left_rad[i1] - w.left_rad[i0],
        travel_r_m: travel_r,
        travel_l_m: travel_l,
        straight_m,
        turning_rad,
        duration_s: (t1 - t0) as f64 * 1e-9,
    }
}

/// How far the gyro is integrated into a stop next to motion: [`GYRO_PAD_NS`] (a turn's last
/// rate samples can lie just past the encoders' motion edge), at most half the stop, never
/// into a hand move in it.
fn gyro_pad(seg: &Segmentation, stop: (i64, i64), before: bool) -> i64 {
    let mut room = (stop.1 - stop.0) / 2;
    if let Some(h) = seg.hand_move_in(stop) {
        room = room.min(if before {
            stop.1 - h.end_ns
        } else {
            h.start_ns - stop.0
        });
    }
    room.clamp(0, GYRO_PAD_NS)
}

/// A spot-turn leg as measured: its gyro heading change error, and the ground truth's heading
/// change across it when both its stops have ground truth.
#[derive(Clone, Copy, Debug)]
pub struct TurnLegMeasure {
    pub leg: TurnLeg,
    pub truth_turn_rad: Option<f64>,
}

/// The gyro heading change error of each spot-turn leg of a run (bias removed): integrated
/// into the stop on either side of the leg as for whole runs, and exactly over the leg where
/// the motion goes on into the next leg without a stop.
fn turn_legs(
    g: &GyroTrack,
    w: &WheelTrack,
    belief: &WheelParams,
    truth: Option<&PoseTrack>,
    bias: f64,
    seg: &Segmentation,
    run: &Run,
) -> Vec<TurnLegMeasure> {
    let covers = |t: i64| lower_bound(&g.t_ns, t) > 0 && lower_bound(&g.t_ns, t) < g.t_ns.len();
    run.legs
        .iter()
        .filter(|l| l.kind == LegKind::SpotTurn)
        .filter_map(|l| {
            let a = l.start_ns - l.stop_before.map_or(0, |st| gyro_pad(seg, st, true));
            let b = l.end_ns + l.stop_after.map_or(0, |st| gyro_pad(seg, st, false));
            let gyro_turn = gyro::integrate(g, bias, a, b);
            // The encoders over the same window as the gyro: the leg itself leaves out the
            // creep at its edges below the motion threshold, which the gyro sees; on the short
            // wheel travel of a spot turn that biased E_b by about −5·10⁻⁵ (docs/coverage.md).
            let ia = lower_bound(&w.t_ns, a.saturating_add(1))
                .saturating_sub(1)
                .min(l.i0);
            let ib = lower_bound(&w.t_ns, b).min(w.t_ns.len() - 1).max(l.i1);
            let turning_rad = crate::segment::odometry_totals(w, belief, ia, ib).1;
            let truth_turn_rad = match (truth, l.stop_before, l.stop_after) {
                (Some(t), Some(sb), Some(sa)) => {
                    let p0 = stop_pose(t, sb, l.start_ns, true, seg.hand_move_in(sb));
                    let p1 = stop_pose(t, sa, l.end_ns, false, seg.hand_move_in(sa));
                    p0.zip(p1).map(|(p0, p1)| {
                        let d = crate::model::odometry::wrap_angle(p1.pose.theta - p0.pose.theta);
                        gyro_turn + crate::model::odometry::wrap_angle(d - gyro_turn)
                    })
                }
                _ => None,
            };
            (covers(a) && covers(b)).then_some(TurnLegMeasure {
                leg: TurnLeg {
                    turning_rad,
                    heading_error_rad: gyro_turn - turning_rad,
                    duration_s: (b - a) as f64 * 1e-9,
                },
                truth_turn_rad,
            })
        })
        .collect()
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Wheel angles of a leg driven with wheel rates (ω_r, ω_l) rad per sample, 500 samples.
    fn track(w_r: f64, w_l: f64) -> WheelTrack {
        let n = 500;
        WheelTrack {
            t_ns: (0..=n).map(|i| i * 40_000_000).collect(),
            right_rad: (0..=n).map(|i| w_r * i as f64).collect(),
            left_rad: (0..=n).map(|i| w_l * i as f64).collect(),
        }
    }

    /// End pose with every increment's Δs scaled by 1 + s and Δθ by 1 + s plus t·Δs:
    /// a replay of its own, for the derivative by central differences.
    fn perturbed_end(w: &WheelTrack, p: &WheelParams, s: f64, t: f64) -> Pose2 {
        let mut pose = Pose2::ORIGIN;
        for i in 0..w.t_ns.len() - 1 {
            let dr = p.r_right * (w.right_rad[i + 1] - w.right_rad[i]);
            let dl = p.r_left * (w.left_rad[i + 1] - w.left_rad[i]);
            let ds = 0.5 * (dr + dl) * (1.0 + s);
            let dth = (dr - dl) / p.wheelbase * (1.0 + s) + t * 0.5 * (dr + dl);
            let half = 0.5 * p.wheelbase * dth;
            pose = odometry_step(pose, ds + half, ds - half, p.wheelbase);
        }
        pose
    }

    #[test]
    fn mean_design_is_the_derivative_of_the_replay() {
        let p = WheelParams {
            r_right: 0.0991,
            r_left: 0.1003,
            wheelbase: 0.385,
        };
        // A straight leg forward and backward: the closed form.
        for sign in [1.0, -1.0] {
            let w = track(sign * 0.2, sign * 0.2 * p.r_right / p.r_left);
            let d = mean_design_along(&w, &p, 0, 500);
            let l = sign * 0.2 * p.r_right * 500.0;
            let want = crate::estimate::legs::LegObs::straight_design(l);
            for (a, b) in d.iter().flatten().zip(want.iter().flatten()) {
                assert!((a - b).abs() < 1e-9 * l * l, "{d:?} vs {want:?}");
            }
        }
        // Arcs (the wheels' true diameters differ) and a tight curve, both directions: central
        // differences of an independent replay.
        for (w_r, w_l) in [(0.2, 0.19), (-0.2, -0.19), (0.2, 0.1), (0.1, -0.05)] {
            let w = track(w_r, w_l);
            let d = mean_design_along(&w, &p, 0, 500);
            let h = 1e-6;
            for (col, (ds, dt)) in [(h, 0.0), (0.0, h)].into_iter().enumerate() {
                let a = perturbed_end(&w, &p, ds, dt);
                let b = perturbed_end(&w, &p, -ds, -dt);
                let num = [
                    (a.x - b.x) / (2.0 * h),
                    (a.y - b.y) / (2.0 * h),
                    (a.theta - b.theta) / (2.0 * h),
                ];
                for r in 0..3 {
                    let tol = 1e-6 * (1.0 + num[r].abs());
                    assert!(
                        (d[r][col] - num[r]).abs() < tol,
                        "wheels ({w_r}, {w_l}), row {r} col {col}: {} vs {}",
                        d[r][col],
                        num[r]
                    );
                }
            }
            // On an arc a heading drift also moves the end along the chord.
            if w_r * w_l > 0.0 && w_r != w_l {
                assert!(d[0][1].abs() > 1e-3, "{d:?}");
            }
        }
    }
}
