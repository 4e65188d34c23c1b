//! Builds the format-neutral [`Scene`] (for Rerun, plots and trajectory files) from a
//! calibration: ground truth, per-run replays with each parameter set started at the
//! measured start pose, run markers with final errors and eq. 9 ellipses, legs, and time
//! series (wheel speeds, gyro rate, heading error).

use super::measure::{replay, sensitivity_along, Signals};
use super::methods::trajectory::TrajectoryEstimate;
use super::pipeline::{run_label, Calibration};
use crate::model::{Pose2, WheelParams};
use crate::output::{
    LegSpan, MethodEnd, Residuals, RunMarker, Scene, Series, Trajectory, ODOMETRY_AFTER,
    ODOMETRY_BEFORE,
};
use crate::signals::{lower_bound, PoseTrack};

/// Parameter sets to replay: (method name, wheel parameters).
pub fn methods(c: &Calibration, belief: &WheelParams) -> Vec<(&'static str, WheelParams)> {
    let mut m = vec![("nominal", *belief)];
    if let Some(u) = &c.umbmark {
        m.push(("umbmark", u.params));
    }
    if let Some(h) = &c.heading {
        m.push(("heading", h.params));
    }
    if let Some(t) = &c.trajectory {
        m.push((
            "trajectory",
            WheelParams {
                r_right: t.r_right_m,
                r_left: t.r_left_m,
                wheelbase: t.wheelbase_m,
            },
        ));
    }
    m
}

/// The moving pose reference of the trajectory method, as recorded (sensor frame, mounting
/// unknown), when it is not the ground truth itself.
fn reference_trajectory(s: &Signals) -> Option<Trajectory> {
    let r = s.reference.as_ref()?;
    if s.truth
        .as_ref()
        .is_some_and(|t| t.t_ns == r.t_ns && t.x == r.x)
    {
        return None;
    }
    Some(Trajectory {
        method: "reference".into(),
        t_ns: r.t_ns.clone(),
        x: r.x.clone(),
        y: r.y.clone(),
        yaw: r.yaw.clone(),
        run: vec![-1; r.len()],
        leg: vec![-1; r.len()],
    })
}

/// The trajectory method's residuals at the midpoints of its intervals.
pub fn trajectory_residuals(t: &TrajectoryEstimate) -> Residuals {
    let n = t.residuals.len().min(t.spans_ns.len());
    let mut r = Residuals::default();
    for k in 0..n {
        let (a, b) = t.spans_ns[k];
        r.t_ns.push(a + (b - a) / 2);
        r.x_m.push(t.residuals[k][0]);
        r.y_m.push(t.residuals[k][1]);
        r.theta_rad.push(t.residuals[k][2]);
        r.inlier.push(t.fit.inlier.get(k).copied().unwrap_or(true));
    }
    r
}

/// The pose of `track` at `t` (linear, the heading by the shorter way), None outside.
fn pose_at(track: &PoseTrack, t: i64) -> Option<Pose2> {
    let n = track.t_ns.len();
    if n == 0 || t < track.t_ns[0] || t > track.t_ns[n - 1] {
        return None;
    }
    let b = lower_bound(&track.t_ns, t).min(n - 1);
    if track.t_ns[b] == t || b == 0 {
        return Some(Pose2::new(track.x[b], track.y[b], track.yaw[b]));
    }
    let a = b - 1;
    let f = (t - track.t_ns[a]) as f64 / (track.t_ns[b] - track.t_ns[a]) as f64;
    let dyaw = crate::model::odometry::wrap_angle(track.yaw[b] - track.yaw[a]);
    Some(Pose2::new(
        track.x[a] + f * (track.x[b] - track.x[a]),
        track.y[a] + f * (track.y[b] - track.y[a]),
        track.yaw[a] + f * dyaw,
    ))
}

/// The inverse of a rigid transform: `p.compose(&inverse(p))` is the identity.
fn inverse(p: &Pose2) -> Pose2 {
    let (s, c) = p.theta.sin_cos();
    Pose2::new(-(c * p.x + s * p.y), s * p.x - c * p.y, -p.theta)
}

/// The reference sensor's path as the wheel odometry with `params` predicts it, the sensor
/// mounted where the trajectory method found it: each chain of intervals (see
/// [`TrajectoryEstimate::chain_starts_ns`]) starts on the reference's pose and is integrated
/// over the wheel samples to the chain's last interval; chains are separated by a NaN pose.
/// Every wheel sample's pose is integrated; the poses of every `every`-th sample of a chain
/// and its last are kept (1: all of them).
pub fn odometry_on_reference(
    s: &Signals,
    t: &TrajectoryEstimate,
    name: &str,
    params: &WheelParams,
    every: usize,
) -> Option<Trajectory> {
    let track = if t.on_ground_truth {
        s.truth.as_ref()?
    } else {
        s.reference.as_ref()?
    };
    let w = &s.wheels;
    if w.len() < 2 || t.spans_ns.is_empty() {
        return None;
    }
    let f = &t.fit.params;
    let mount = Pose2::new(f.sensor_x, f.sensor_y, f.sensor_theta);
    let unmount = inverse(&mount);
    let mut out = Trajectory {
        method: name.to_string(),
        ..Default::default()
    };
    let push = |out: &mut Trajectory, t_ns: i64, p: Pose2| {
        out.t_ns.push(t_ns);
        out.x.push(p.x);
        out.y.push(p.y);
        out.yaw.push(p.theta);
        out.run.push(-1);
        out.leg.push(-1);
    };
    for (k, &a) in t.chain_starts_ns.iter().enumerate() {
        let next = t.chain_starts_ns.get(k + 1).copied().unwrap_or(i64::MAX);
        let end = t
            .spans_ns
            .iter()
            .filter(|sp| sp.0 >= a && sp.0 < next)
            .map(|sp| sp.1)
            .max();
        let (Some(end), Some(sensor0)) = (end, pose_at(track, a)) else {
            continue;
        };
        let i0 = lower_bound(&w.t_ns, a).min(w.len() - 1);
        let i1 = lower_bound(&w.t_ns, end).min(w.len() - 1);
        if i1 <= i0 {
            continue;
        }
        if let Some(&last) = out.t_ns.last() {
            push(&mut out, last, Pose2::new(f64::NAN, f64::NAN, f64::NAN));
        }
        let robot0 = sensor0.compose(&unmount);
        let every = every.max(1);
        replay(w, params, i0, i1, robot0, |i, p| {
            if (i - i0).is_multiple_of(every) || i == i1 {
                push(&mut out, w.t_ns[i], p.compose(&mount));
            }
        });
    }
    (!out.t_ns.is_empty()).then_some(out)
}

/// Run and leg index of every wheel sample (−1 outside).
fn run_leg_ids(c: &Calibration, n: usize) -> (Vec<i64>, Vec<i64>) {
    let mut run = vec![-1i64; n];
    let mut leg = vec![-1i64; n];
    for (ri, r) in c.segmentation.runs.iter().enumerate() {
        for (li, l) in r.legs.iter().enumerate() {
            for i in l.i0..=l.i1.min(n.saturating_sub(1)) {
                run[i] = ri as i64;
                leg[i] = li as i64;
            }
        }
        if let (Some(f), Some(l)) = (r.legs.first(), r.legs.last()) {
            for v in run.iter_mut().take(l.i1 + 1).skip(f.i0) {
                *v = ri as i64;
            }
        }
    }
    (run, leg)
}

/// The trajectory of one parameter set: every run replayed from its measured start pose.
pub fn method_trajectory(
    c: &Calibration,
    s: &Signals,
    name: &str,
    params: &WheelParams,
) -> Trajectory {
    let w = &s.wheels;
    let mut t = Trajectory {
        method: name.to_string(),
        ..Default::default()
    };
    let (_, legs) = run_leg_ids(c, w.len());
    for (ri, m) in c.measures.iter().enumerate() {
        replay_run(w, params, m, |i, p| {
            t.t_ns.push(w.t_ns[i]);
            t.x.push(p.x);
            t.y.push(p.y);
            t.yaw.push(p.theta);
            t.run.push(ri as i64);
            t.leg.push(if p.x.is_finite() { legs[i] } else { -1 });
        });
    }
    t
}

/// Replays one run: a run without hand moves from its measured start pose; a run with hand
/// moves inside (the hand turn of a back-and-forth, a repositioning between legs) piece by
/// piece ([`RunMeasure::pieces`](super::measure::RunMeasure)), each piece from its own
/// measured start pose, the ground truth after the hand move (or, without one, where the
/// previous piece ended), so the odometry never integrates across the hand move. Between two
/// pieces `visit` gets one NaN pose (at the previous piece's last sample) to break the line.
/// Returns the end pose of the last piece.
pub fn replay_run(
    w: &crate::signals::WheelTrack,
    params: &WheelParams,
    m: &super::measure::RunMeasure,
    mut visit: impl FnMut(usize, Pose2),
) -> Pose2 {
    let start = m.truth_start.map(|p| p.pose).unwrap_or(Pose2::ORIGIN);
    if m.pieces.len() <= 1 {
        return replay(w, params, m.i0, m.i1, start, visit);
    }
    let mut end = start;
    for (k, pc) in m.pieces.iter().enumerate() {
        let from = match (k, pc.truth_start) {
            (_, Some(t)) => t.pose,
            (0, None) => start,
            (_, None) => end,
        };
        if k > 0 {
            let prev = m.pieces[k - 1].i1;
            visit(prev, Pose2::new(f64::NAN, f64::NAN, f64::NAN));
        }
        end = replay(w, params, pc.i0, pc.i1, from, &mut visit);
    }
    end
}

/// The end pose of one run replayed with each of `params`, as [`replay_run`] returns it
/// (the same steps, bit for bit), in one pass over the wheel samples: each increment read
/// once for all the parameter sets.
fn run_ends(
    w: &crate::signals::WheelTrack,
    params: &[WheelParams],
    m: &super::measure::RunMeasure,
) -> Vec<Pose2> {
    use crate::model::odometry::odometry_step;
    let start = m.truth_start.map(|p| p.pose).unwrap_or(Pose2::ORIGIN);
    let whole = [(m.i0, m.i1, m.truth_start)];
    let pieces: Vec<(usize, usize, Option<crate::signals::truth::StopPose>)> =
        if m.pieces.len() <= 1 {
            whole.to_vec()
        } else {
            m.pieces
                .iter()
                .map(|p| (p.i0, p.i1, p.truth_start))
                .collect()
        };
    let mut ends = vec![start; params.len()];
    for (k, &(i0, i1, truth_start)) in pieces.iter().enumerate() {
        for e in &mut ends {
            *e = match (k, truth_start) {
                (_, Some(t)) => t.pose,
                (0, None) => start,
                (_, None) => *e,
            };
        }
        // A while loop: the dev build (opt-level 1) calls `Range::next` out of line.
        let mut i = i0;
        while i < i1 {
            let (dr, dl) = (
                w.right_rad[i + 1] - w.right_rad[i],
                w.left_rad[i + 1] - w.left_rad[i],
            );
            for (e, p) in ends.iter_mut().zip(params) {
                *e = odometry_step(*e, p.r_right * dr, p.r_left * dl, p.wheelbase);
            }
            i += 1;
        }
    }
    ends
}

/// The ground-truth trajectory, with run/leg ids from the wheel samples' time spans.
pub fn truth_trajectory(c: &Calibration, s: &Signals) -> Option<Trajectory> {
    let g = s.truth.as_ref()?;
    let mut t = Trajectory {
        method: "ground_truth".into(),
        t_ns: g.t_ns.clone(),
        x: g.x.clone(),
        y: g.y.clone(),
        yaw: g.yaw.clone(),
        run: vec![-1; g.len()],
        leg: vec![-1; g.len()],
    };
    for (ri, r) in c.segmentation.runs.iter().enumerate() {
        for (li, l) in r.legs.iter().enumerate() {
            let a = lower_bound(&g.t_ns, l.start_ns);
            let b = lower_bound(&g.t_ns, l.end_ns);
            for i in a..b {
                t.run[i] = ri as i64;
                t.leg[i] = li as i64;
            }
        }
    }
    Some(t)
}

/// The scene of an analysis without a recording (a tuple file): the trajectory method's
/// residuals on a time base that starts at 0 and adds up the intervals' durations.
pub fn tuples_only(c: &Calibration, name: &str) -> Scene {
    Scene {
        recording: name.to_string(),
        trajectory_residuals: c.trajectory.as_ref().map(trajectory_residuals),
        warnings: c.warnings.iter().map(|w| (0, w.to_string())).collect(),
        ..Default::default()
    }
}

/// Builds the scene with the calibration's own parameter sets (nominal, UMBmark, heading).
pub fn build(c: &Calibration, s: &Signals, belief: &WheelParams, recording: &str) -> Scene {
    build_with(c, s, belief, &methods(c, belief), recording)
}

/// The gyro method's effective wheelbase by turn rate, when it reported one.
fn slip_curve(c: &Calibration, belief: &WheelParams) -> Option<crate::output::SlipCurve> {
    c.gyro.as_ref().and_then(|g| g.slip.as_ref()).map(|sl| {
        let pts = &sl.effective_wheelbase_by_turn_rate;
        crate::output::SlipCurve {
            turn_rate_radps: pts.iter().map(|p| p.turn_rate_radps).collect(),
            wheelbase_m: pts.iter().map(|p| p.wheelbase_m).collect(),
            ci95: pts.iter().map(|p| p.ci95).collect(),
            nominal_m: belief.wheelbase,
            best_m: g_best(c, belief),
        }
    })
}

/// The trajectories: ground truth, the moving reference, each parameter set's replay, and
/// the odometry before and after on the trajectory method's reference (the pose of every
/// `every`-th wheel sample, see [`odometry_on_reference`]).
fn trajectories(
    c: &Calibration,
    s: &Signals,
    belief: &WheelParams,
    ms: &[(&'static str, WheelParams)],
    every: usize,
) -> Vec<Trajectory> {
    let mut out = Vec::new();
    if let Some(t) = truth_trajectory(c, s) {
        out.push(t);
    }
    if let Some(t) = reference_trajectory(s) {
        out.push(t);
    }
    for (name, p) in ms {
        out.push(method_trajectory(c, s, name, p));
    }
    if let Some(t) = &c.trajectory {
        for (name, p) in [(ODOMETRY_BEFORE, *belief), (ODOMETRY_AFTER, t.wheels())] {
            if let Some(tr) = odometry_on_reference(s, t, name, &p, every) {
                out.push(tr);
            }
        }
    }
    out
}

/// Eq. 9's covariance of a run's end position with the wheel parameters `p`, rotated from
/// the start frame (heading `theta`) into the world frame.
fn run_covariance(
    k: &super::methods::legs::Nonsystematic,
    s: &Signals,
    p: &WheelParams,
    m: &super::measure::RunMeasure,
    theta: f64,
) -> [[f64; 2]; 2] {
    let (a_r, a_l) = sensitivity_along(&s.wheels, p, m.i0, m.i1);
    let p = a_r * k.k_r + a_l * k.k_l;
    let (sn, cs) = theta.sin_cos();
    let (xx, xy, yy) = (p[(0, 0)], p[(0, 1)], p[(1, 1)]);
    // Rotate the start-frame covariance into the world frame.
    let wxx = cs * cs * xx - 2.0 * sn * cs * xy + sn * sn * yy;
    let wyy = sn * sn * xx + 2.0 * sn * cs * xy + cs * cs * yy;
    let wxy = sn * cs * (xx - yy) + (cs * cs - sn * sn) * xy;
    [[wxx, wxy], [wxy, wyy]]
}

/// The span of leg `li` of run `ri`, labelled with its kind and size.
fn leg_span(ri: usize, li: usize, l: &crate::segment::Leg) -> LegSpan {
    use crate::segment::LegKind;
    let label = match l.kind {
        LegKind::Straight => format!("run {ri} leg {li}: straight {:.2} m", l.length_m),
        LegKind::SpotTurn => {
            format!("run {ri} leg {li}: turn {:.0}°", l.turn_rad.to_degrees())
        }
        LegKind::Other => format!(
            "run {ri} leg {li}: other {:.2} m, {:.0}°",
            l.length_m,
            l.turn_rad.to_degrees()
        ),
    };
    LegSpan {
        run: ri,
        index: li,
        kind: match l.kind {
            LegKind::Straight => "straight",
            LegKind::SpotTurn => "spot_turn",
            LegKind::Other => "other",
        }
        .into(),
        start_ns: l.start_ns,
        end_ns: l.end_ns,
        label,
    }
}

/// Run markers (each parameter set's end against the truth, eq. 9's ellipse), leg spans and
/// the back-and-forth errors of every run.
fn add_runs(
    scene: &mut Scene,
    c: &Calibration,
    s: &Signals,
    belief: &WheelParams,
    ms: &[(&'static str, WheelParams)],
    ellipses: bool,
) {
    let cov_params = c.heading.as_ref().map(|h| h.params).unwrap_or(*belief);
    let mut ordinal = std::collections::HashMap::new();
    for (ri, (r, m)) in c.segmentation.runs.iter().zip(&c.measures).enumerate() {
        let n = ordinal.entry(r.kind).or_insert(0usize);
        *n += 1;
        let start = m.truth_start.map(|p| p.pose).unwrap_or(Pose2::ORIGIN);
        let end_truth = m.truth_end.map(|p| p.pose);
        let params: Vec<WheelParams> = ms.iter().map(|(_, p)| *p).collect();
        let ends = ms
            .iter()
            .zip(run_ends(&s.wheels, &params, m))
            .map(|((name, _), end)| MethodEnd {
                method: name.to_string(),
                end,
                error_m: end_truth.map(|e| (e.x - end.x).hypot(e.y - end.y)),
            })
            .collect();
        let covariance_xy = c
            .nonsystematic
            .as_ref()
            .filter(|_| ellipses)
            .map(|k| run_covariance(k, s, &cov_params, m, start.theta));
        scene.runs.push(RunMarker {
            id: ri,
            kind: r.kind.label().into(),
            label: run_label(r.kind, *n, r.side_m),
            start_ns: r.start_ns,
            end_ns: r.end_ns,
            start,
            end_truth,
            ends,
            covariance_xy,
        });
        for (li, l) in r.legs.iter().enumerate() {
            scene.legs.push(leg_span(ri, li, l));
        }
        if r.kind == crate::segment::RunKind::BackAndForth {
            if let Some(e) = m.error() {
                scene.back_and_forth_errors.push(e);
            }
        }
    }
}

/// The scene the HTML report's figures draw from (`output::html::wants_figure`): the map's
/// trajectories (ground truth, reference, odometry before and after), the runs with each
/// parameter set's end, stops and hand moves; without the per-method whole-recording
/// replays, eq. 9's end ellipses and the time series, which only the per-run figures and
/// Rerun show (a third of the full scene's cost on the demo). The odometry before and after
/// keeps the poses of every k-th wheel sample, k such that the whole recording gives at most
/// the figures' [`MAX_LINE_POINTS`](crate::output::plots::MAX_LINE_POINTS) vertices a line
/// (they would thin a longer line to that; every sample is still integrated).
/// The map's trajectories are replayed on a second thread while the runs are.
pub fn for_report(c: &Calibration, s: &Signals, belief: &WheelParams, recording: &str) -> Scene {
    let mut scene = Scene {
        recording: recording.to_string(),
        slip: slip_curve(c, belief),
        ..Default::default()
    };
    let every = s
        .wheels
        .len()
        .div_ceil(crate::output::plots::MAX_LINE_POINTS);
    scene.trajectories = std::thread::scope(|sc| {
        let map = sc.spawn(|| trajectories(c, s, belief, &[], every));
        add_runs(&mut scene, c, s, belief, &methods(c, belief), false);
        map.join().unwrap_or_else(|e| std::panic::resume_unwind(e))
    });
    // Stops fall back to the map trajectory's poses: after it.
    stops_and_hand_moves(&mut scene, c, s);
    scene
}

/// Builds the scene replaying the given parameter sets.
pub fn build_with(
    c: &Calibration,
    s: &Signals,
    belief: &WheelParams,
    ms: &[(&'static str, WheelParams)],
    recording: &str,
) -> Scene {
    let mut scene = Scene {
        recording: recording.to_string(),
        slip: slip_curve(c, belief),
        trajectories: trajectories(c, s, belief, ms, 1),
        ..Default::default()
    };
    if let Some(t) = &c.trajectory {
        scene.trajectory_residuals = Some(trajectory_residuals(t));
    }
    add_runs(&mut scene, c, s, belief, ms, true);
    stops_and_hand_moves(&mut scene, c, s);
    scene.series = series(c, s, belief);
    let t0 = s.wheels.t_ns.first().copied().unwrap_or(0);
    scene.warnings = c.warnings.iter().map(|w| (t0, w.to_string())).collect();
    scene
}

/// The pose of the map's trajectory (ground truth, else the first) nearest to `t`.
fn map_pose_at(scene: &Scene, t: i64) -> Option<Pose2> {
    let tr = scene.ground_truth().or(scene.trajectories.first())?;
    let n = tr.t_ns.len();
    let k = lower_bound(&tr.t_ns, t);
    [k.checked_sub(1), (k < n).then_some(k)]
        .into_iter()
        .flatten()
        .filter(|&i| tr.x[i].is_finite() && tr.y[i].is_finite())
        .min_by_key(|&i| (tr.t_ns[i] - t).abs())
        .map(|i| Pose2::new(tr.x[i], tr.y[i], tr.yaw[i]))
}

/// Stop and hand-move markers: poses from robust ground-truth averages over the stop (for a
/// hand move, over the stop before and after the move), else from the map trajectory.
fn stops_and_hand_moves(scene: &mut Scene, c: &Calibration, s: &Signals) {
    use crate::output::{HandMoveMarker, StopMarker};
    use crate::signals::truth::robust_pose;
    let robust = |a: i64, b: i64| {
        s.truth
            .as_ref()
            .and_then(|t| robust_pose(t, a, b, 1))
            .map(|p| p.pose)
    };
    let seg = &c.segmentation;
    let t0 = s.wheels.t_ns.first().copied().unwrap_or(0);
    let secs = |t: i64| (t - t0) as f64 * 1e-9;
    let mut stops = Vec::new();
    for &(a, b) in &seg.stops {
        // A stop with a hand move: the pose before the move.
        let b_still = seg.hand_move_in((a, b)).map(|h| h.start_ns).unwrap_or(b);
        let pose = robust(a, b_still).or_else(|| map_pose_at(scene, a));
        stops.push(StopMarker {
            start_ns: a,
            end_ns: b,
            pose,
            label: format!("stop {:.1} s at {:.1} s", (b - a) as f64 * 1e-9, secs(a)),
        });
    }
    let mut hands = Vec::new();
    for h in &seg.hand_moves {
        let from = robust(h.stop.0, h.start_ns).or_else(|| map_pose_at(scene, h.start_ns));
        let to = robust(h.end_ns, h.stop.1).or_else(|| map_pose_at(scene, h.end_ns));
        let what = match h.shift_m {
            Some(d) => format!(
                "hand move {:.1}–{:.1} s: {d:.2} m, {:.0}°",
                secs(h.start_ns),
                secs(h.end_ns),
                h.turn_rad.to_degrees()
            ),
            None => format!(
                "hand move {:.1}–{:.1} s: turned {:.0}°",
                secs(h.start_ns),
                secs(h.end_ns),
                h.turn_rad.to_degrees()
            ),
        };
        hands.push(HandMoveMarker {
            start_ns: h.start_ns,
            end_ns: h.end_ns,
            from,
            to,
            turn_rad: h.turn_rad,
            shift_m: h.shift_m,
            label: what,
        });
    }
    scene.stops = stops;
    scene.hand_moves = hands;
}

/// Wheel speeds, gyro rate and the heading error (gyro − nominal odometry) within runs.
fn series(c: &Calibration, s: &Signals, belief: &WheelParams) -> Vec<Series> {
    let w = &s.wheels;
    let mut left = Series {
        name: "wheels/left_speed_mps".into(),
        ..Default::default()
    };
    let mut right = Series {
        name: "wheels/right_speed_mps".into(),
        ..Default::default()
    };
    for i in 1..w.len() {
        let dt = (w.t_ns[i] - w.t_ns[i - 1]) as f64 * 1e-9;
        if dt <= 0.0 {
            continue;
        }
        left.t_ns.push(w.t_ns[i]);
        left.v
            .push(belief.r_left * (w.left_rad[i] - w.left_rad[i - 1]) / dt);
        right.t_ns.push(w.t_ns[i]);
        right
            .v
            .push(belief.r_right * (w.right_rad[i] - w.right_rad[i - 1]) / dt);
    }
    let mut out = vec![left, right];
    if let Some(g) = &s.gyro {
        let bias = c.gyro_bias.as_ref().map(|b| b.bias).unwrap_or(0.0);
        out.push(Series {
            name: "gyro/rate_radps".into(),
            t_ns: g.t_ns.clone(),
            v: g.rate.iter().map(|r| r - bias).collect(),
        });
        let mut he = Series {
            name: "heading_error/nominal_deg".into(),
            ..Default::default()
        };
        for m in &c.measures {
            let (mut prev, mut g_turn) = (w.t_ns[m.i0], 0.0);
            replay(w, belief, m.i0, m.i1, Pose2::ORIGIN, |i, p| {
                if i % 5 == 0 || i == m.i1 {
                    g_turn += crate::signals::gyro::integrate(g, bias, prev, w.t_ns[i]);
                    prev = w.t_ns[i];
                    he.t_ns.push(w.t_ns[i]);
                    he.v.push((g_turn - p.theta).to_degrees());
                }
            });
        }
        out.push(he);
    }
    out
}

/// The gyro method's wheelbase (the best single value for the driving recorded), m.
fn g_best(c: &Calibration, belief: &WheelParams) -> f64 {
    c.gyro
        .as_ref()
        .map_or(belief.wheelbase, |g| g.params.wheelbase * g.e_s_assumed)
}
