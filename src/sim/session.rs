//! Simulation of a calibration session: the robot drives the planned runs (true motion with
//! exact arcs and non-systematic noise, model::execute), and the sensors sample the true
//! motion at their own rates. Pure and deterministic for a seed; everything stays in memory.

use super::script::{Event, EventKind, Run, RunKind, Script, ScriptSegment};
use super::spec::SessionSpec;
use crate::model::execute::Robot;
use crate::model::odometry::wrap_angle;
use crate::model::path::{back_and_forth, commanded_end, polygon};
use crate::model::{Direction, Pose2, Segment};
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use rand_pcg::Pcg64Mcg;
use std::f64::consts::TAU;

/// Joint names on /joint_states.
pub const LEFT_JOINT: &str = "left_wheel_joint";
pub const RIGHT_JOINT: &str = "right_wheel_joint";

/// A point of the true trajectory. Between consecutive knots the wheels turn and the robot
/// rotates at constant rates (exact for the simulated increments).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Knot {
    /// Seconds since the session start.
    pub t: f64,
    /// True pose in `map`, θ unwrapped.
    pub pose: Pose2,
    /// Accumulated commanded (= encoder) wheel rotations, rad.
    pub phi_r: f64,
    pub phi_l: f64,
}

/// One /joint_states message.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointSample {
    pub stamp_ns: u64,
    pub log_time_ns: u64,
    /// After a publisher restart the right joint is listed first.
    pub right_first: bool,
    /// Unwrapped tick counts (left, right), including rocking.
    pub ticks: [i64; 2],
    /// Published positions (left, right), rad: wrapped counter × 2π/ticks_per_rev.
    pub position: [f64; 2],
    /// Published velocities (left, right), rad/s: the true wheels' mean rate over the sample
    /// period ending at this sample (what a driver differentiating its counter publishes,
    /// without the quantisation; the first sample's is the rate at its time).
    pub velocity: [f64; 2],
}

/// One /imu message.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuSample {
    pub stamp_ns: u64,
    pub log_time_ns: u64,
    /// Measured z rate, rad/s (true + bias + noise).
    pub yaw_rate: f64,
    /// True z rate averaged over the sample interval ending at this sample, rad/s:
    /// (θ(t_k) − θ(t_{k−1}))·rate, so that Σ rate⁻¹·z telescopes to the true heading change
    /// (an IMU's anti-aliased output; θ(t_{−1}) = θ(0)).
    pub true_yaw_rate: f64,
    /// Per-sample noise standard deviation, rad/s.
    pub noise_sd: f64,
    /// The robot's measured x and y rates (noise and bias only: it turns about z), rad/s;
    /// written only for a mounted IMU ([`super::spec::MountingSpec::imu_rpy_deg`]).
    pub body_xy: [f64; 2],
}

/// One /stargazer/pose message.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseSample {
    pub stamp_ns: u64,
    pub log_time_ns: u64,
    /// Measured pose in `map`, θ wrapped to (−π, π].
    pub pose: Pose2,
    /// Whether this sample is a gross outlier.
    pub outlier: bool,
}

/// A simulated session: the script plus every sensor message, in memory.
#[derive(Clone, Debug)]
pub struct Session {
    pub script: Script,
    /// The true trajectory.
    pub knots: Vec<Knot>,
    pub joints: Vec<JointSample>,
    pub imu: Vec<ImuSample>,
    pub ground_truth: Vec<PoseSample>,
}

/// Independent random streams, so that e.g. changing the ground-truth noise does not change
/// the driven motion.
#[derive(Clone, Copy)]
enum Stream {
    Motion = 1,
    Encoder = 2,
    Gyro = 3,
    GroundTruth = 4,
    JointTiming = 5,
    ImuTiming = 6,
    PoseTiming = 7,
    JointField = 8,
    ImuField = 9,
    PoseField = 10,
    Placement = 11,
    Operator = 12,
    GyroAxes = 13,
}

fn rng_for(seed: u64, stream: Stream) -> Pcg64Mcg {
    Pcg64Mcg::seed_from_u64(seed ^ (stream as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

fn gauss<R: Rng>(rng: &mut R, sd: f64) -> f64 {
    if sd == 0.0 {
        0.0
    } else {
        sd * rng.sample::<f64, _>(StandardNormal)
    }
}

/// A run to drive: its kind and commanded path.
#[derive(Clone, Debug)]
pub struct PlannedRun {
    pub kind: RunKind,
    pub sides: usize,
    pub size_m: f64,
    pub protocol: Option<crate::model::Protocol>,
    pub path: Vec<Segment>,
    /// After the run the crew carries the robot back to where the run started (lone straight
    /// lines and aborted attempts).
    pub carry_back: bool,
}

fn aborted(k: usize, p: &super::spec::Protocols) -> PlannedRun {
    if k.is_multiple_of(2) {
        PlannedRun {
            kind: RunKind::Partial,
            sides: 0,
            size_m: 0.4 * p.line_m,
            protocol: None,
            path: vec![Segment::Straight {
                length_m: 0.4 * p.line_m,
            }],
            carry_back: true,
        }
    } else {
        let mut path = polygon(4, p.side_m, Direction::Cw, true);
        path.truncate(3);
        PlannedRun {
            kind: RunKind::Partial,
            sides: 4,
            size_m: p.side_m,
            protocol: None,
            path,
            carry_back: true,
        }
    }
}

/// The driving order of a spec: back-and-forth runs, lone straight lines, then CW squares,
/// CCW squares, then the CCW verification polygons (the initial standstill is not included).
/// Aborted attempts (field condition) come before the first back-and-forth run, before the
/// first square, and then before every following run group.
pub fn plan(spec: &SessionSpec) -> Vec<PlannedRun> {
    let p = &spec.protocols;
    let groups = [
        line_runs(p),
        square_runs(p, Direction::Cw, RunKind::SquareCw),
        square_runs(p, Direction::Ccw, RunKind::SquareCcw),
        verification_runs(p),
    ];
    let mut out = Vec::new();
    let mut left = spec.field.aborted_runs;
    let mut k = 0;
    for g in groups {
        if left > 0 && !g.is_empty() {
            out.push(aborted(k, p));
            k += 1;
            left -= 1;
        }
        out.extend(g);
    }
    while left > 0 {
        out.push(aborted(k, p));
        k += 1;
        left -= 1;
    }
    out
}

/// The back-and-forth runs, then the lone straight lines.
fn line_runs(p: &super::spec::Protocols) -> Vec<PlannedRun> {
    let mut g = Vec::new();
    for _ in 0..p.back_and_forth {
        g.push(PlannedRun {
            kind: RunKind::BackAndForth,
            sides: 0,
            size_m: p.line_m,
            protocol: Some(p.protocol),
            path: back_and_forth(p.line_m, p.protocol),
            carry_back: false,
        });
    }
    for _ in 0..p.straight_runs {
        g.push(PlannedRun {
            kind: RunKind::Straight,
            sides: 0,
            size_m: p.line_m,
            protocol: None,
            path: vec![Segment::Straight { length_m: p.line_m }],
            carry_back: true,
        });
    }
    g
}

/// The square runs in direction `dir` (of run kind `kind`).
fn square_runs(p: &super::spec::Protocols, dir: Direction, kind: RunKind) -> Vec<PlannedRun> {
    let mut g = Vec::new();
    for _ in 0..p.squares {
        g.push(PlannedRun {
            kind,
            sides: 4,
            size_m: p.side_m,
            protocol: None,
            path: polygon(4, p.side_m, dir, true),
            carry_back: false,
        });
    }
    g
}

/// The CCW verification polygon runs.
fn verification_runs(p: &super::spec::Protocols) -> Vec<PlannedRun> {
    let mut g = Vec::new();
    for _ in 0..p.verification {
        g.push(PlannedRun {
            kind: RunKind::PolygonCcw,
            sides: p.verification_sides,
            size_m: p.verification_side_m,
            protocol: None,
            path: polygon(
                p.verification_sides,
                p.verification_side_m,
                Direction::Ccw,
                true,
            ),
            carry_back: false,
        });
    }
    g
}

/// Converts session seconds to ns since the epoch.
fn to_ns(spec: &SessionSpec, t: f64) -> u64 {
    let off = (t * 1e9).round();
    (spec.timing.start_time_ns as i128 + off as i128).max(0) as u64
}

/// Heading θ0 + 2πm closest to `theta`.
fn nearest_equivalent(theta0: f64, theta: f64) -> f64 {
    theta0 + TAU * ((theta - theta0) / TAU).round()
}

/// The true motion: knots, script runs, stop intervals (s) and events.
struct Drive {
    knots: Vec<Knot>,
    runs: Vec<Run>,
    stops: Vec<(f64, f64)>,
    events: Vec<Event>,
}

/// Stop after segment `j` of a run (between `seg` and `next`).
fn stop_after(spec: &SessionSpec, pr: &PlannedRun, seg: &Segment, next: &Segment) -> f64 {
    let p = &spec.protocols;
    let base = match pr.kind {
        RunKind::BackAndForth => p.far_end_stop_s.unwrap_or(p.leg_stop_s),
        RunKind::SquareCw | RunKind::SquareCcw | RunKind::PolygonCw | RunKind::PolygonCcw => {
            p.corner_stop_s.unwrap_or(p.leg_stop_s)
        }
        _ => p.leg_stop_s,
    };
    if matches!(seg, Segment::Hand { .. }) || matches!(next, Segment::Hand { .. }) {
        base.max(1.0)
    } else {
        base
    }
}

/// A joystick transit: two to three arcs driven without stopping.
fn transit<R: Rng>(rng: &mut R) -> Vec<Segment> {
    let n = rng.random_range(2..=3);
    (0..n)
        .map(|_| {
            let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
            Segment::Arc {
                length_m: rng.random_range(0.8..2.0),
                angle_rad: sign * rng.random_range(0.8..1.6),
            }
        })
        .collect()
}

/// A hand repositioning: pushed 0.2–0.5 m in a random direction and turned 10–40°.
fn hand_move<R: Rng>(rng: &mut R) -> Segment {
    let d = rng.random_range(0.2..0.5);
    let dir = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
    let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
    Segment::Hand {
        dx_m: d * dir.cos(),
        dy_m: d * dir.sin(),
        dtheta_rad: sign * rng.random_range(10f64..40.0).to_radians(),
    }
}

fn drive(spec: &SessionSpec) -> Drive {
    let mut d = Driver::new(spec);
    let p = &spec.protocols;
    if p.standstill_s > 0.0 {
        d.rest(p.standstill_s);
        d.out.runs.push(Run {
            index: 0,
            kind: RunKind::Standstill,
            sides: 0,
            size_m: 0.0,
            protocol: None,
            start_ns: to_ns(spec, 0.0),
            end_ns: to_ns(spec, p.standstill_s),
            segments: vec![],
            true_start: spec.start_pose,
            true_end: spec.start_pose,
            commanded_end: Pose2::ORIGIN,
            true_relative_end: Pose2::ORIGIN,
        });
    }
    let planned = plan(spec);
    let n_planned = planned.len();
    for (i, pr) in planned.into_iter().enumerate() {
        let (start, end) = d.run(&pr);
        d.after_run(&pr, start, end, i + 1 == n_planned);
    }
    d.out
}

/// The state of [`drive`]: the robot, the random streams, and what was driven so far.
struct Driver<'a> {
    spec: &'a SessionSpec,
    robot: Robot,
    /// Motion noise.
    rng: Pcg64Mcg,
    /// Where the robot is put down when carried home between runs.
    placement: Pcg64Mcg,
    /// The operator's hand moves, transits and carries back.
    operator: Pcg64Mcg,
    out: Drive,
}

impl<'a> Driver<'a> {
    fn new(spec: &'a SessionSpec) -> Self {
        Driver {
            spec,
            robot: Robot {
                belief: spec.belief,
                truth: spec.truth(),
                noise: spec.noise,
                motion: spec.motion,
            },
            rng: rng_for(spec.seed, Stream::Motion),
            placement: rng_for(spec.seed, Stream::Placement),
            operator: rng_for(spec.seed, Stream::Operator),
            out: Drive {
                knots: vec![Knot {
                    t: 0.0,
                    pose: spec.start_pose,
                    phi_r: 0.0,
                    phi_l: 0.0,
                }],
                runs: Vec::new(),
                stops: Vec::new(),
                events: Vec::new(),
            },
        }
    }

    fn last(&self) -> Knot {
        *self.out.knots.last().expect("knots start non-empty")
    }

    /// Stands still for `dur` s.
    fn rest(&mut self, dur: f64) {
        let mut k = self.last();
        let t0 = k.t;
        k.t += dur;
        if dur > 0.0 {
            self.out.knots.push(k);
        }
        self.out.stops.push((t0, k.t));
    }

    /// Drives one segment from the last knot; returns the end time.
    fn go(&mut self, seg: &Segment) -> f64 {
        let base = self.last();
        let (mut t, mut phi_r, mut phi_l) = (base.t, base.phi_r, base.phi_l);
        let knots = &mut self.out.knots;
        self.robot
            .drive(std::slice::from_ref(seg), base.pose, &mut self.rng, |inc| {
                t += inc.dt;
                phi_r += inc.dphi_r;
                phi_l += inc.dphi_l;
                knots.push(Knot {
                    t,
                    pose: inc.pose,
                    phi_r,
                    phi_l,
                });
            });
        t
    }

    fn event(&mut self, kind: EventKind, t0: f64, t1: f64) {
        self.out.events.push(Event {
            kind,
            start_ns: to_ns(self.spec, t0),
            end_ns: to_ns(self.spec, t1),
        });
    }

    /// Carries the robot (wheels still) to `target` in the middle 60 % of a stop of `stop` s.
    fn carry(&mut self, target: Pose2, stop: f64) {
        let k0 = self.last();
        let (a, b) = (k0.t + 0.2 * stop, k0.t + 0.8 * stop);
        let knots = &mut self.out.knots;
        knots.push(Knot { t: a, ..k0 });
        knots.push(Knot {
            t: b,
            pose: target,
            ..k0
        });
        knots.push(Knot {
            t: k0.t + stop,
            pose: target,
            ..k0
        });
        self.out.stops.push((k0.t, a));
        self.out.stops.push((b, k0.t + stop));
        self.event(EventKind::Carried, a, b);
    }

    /// Drives one planned run with its stops between segments and records it in the
    /// script; returns the knots it started and ended at.
    fn run(&mut self, pr: &PlannedRun) -> (Knot, Knot) {
        let spec = self.spec;
        let start = self.last();
        let mut segments = Vec::with_capacity(pr.path.len());
        for (j, seg) in pr.path.iter().enumerate() {
            let t_seg = self.last().t;
            let t = self.go(seg);
            segments.push(ScriptSegment {
                segment: *seg,
                start_ns: to_ns(spec, t_seg),
                end_ns: to_ns(spec, t),
            });
            if matches!(seg, Segment::Hand { .. }) {
                self.event(EventKind::HandMove, t_seg, t);
            }
            if j + 1 < pr.path.len() {
                self.rest(stop_after(spec, pr, seg, &pr.path[j + 1]));
            }
        }
        let end = self.last();
        self.out.runs.push(Run {
            index: self.out.runs.len(),
            kind: pr.kind,
            sides: pr.sides,
            size_m: pr.size_m,
            protocol: pr.protocol,
            start_ns: to_ns(spec, start.t),
            end_ns: to_ns(spec, end.t),
            segments,
            true_start: start.pose,
            true_end: end.pose,
            commanded_end: commanded_end(&pr.path),
            true_relative_end: end.pose.relative_to(&start.pose),
        });
        (start, end)
    }

    /// The stop after a run, possibly with a carry (back home, or back to this run's
    /// start), a hand repositioning or a joystick transit in it.
    fn after_run(&mut self, pr: &PlannedRun, start: Knot, end: Knot, last: bool) {
        let spec = self.spec;
        let stop = spec.protocols.run_stop_s;
        if pr.carry_back && !last && stop > 0.0 {
            let op = &mut self.operator;
            let target = Pose2 {
                x: start.pose.x + gauss(op, spec.placement_sd_m),
                y: start.pose.y + gauss(op, spec.placement_sd_m),
                theta: nearest_equivalent(start.pose.theta, end.pose.theta)
                    + gauss(op, spec.placement_sd_rad),
            };
            self.carry(target, stop.max(2.0));
        } else if spec.field.carried_between_runs && !last && stop > 0.0 {
            let (home, pl) = (spec.start_pose, &mut self.placement);
            let target = Pose2 {
                x: home.x + gauss(pl, spec.placement_sd_m),
                y: home.y + gauss(pl, spec.placement_sd_m),
                theta: nearest_equivalent(home.theta, end.pose.theta)
                    + gauss(pl, spec.placement_sd_rad),
            };
            self.carry(target, stop);
        } else if !last && (spec.field.hand_moves || spec.field.transits) {
            self.operator_between_runs(stop);
        } else {
            self.rest(stop);
        }
    }

    /// Still, (hand move, still,) (transit, still) in a stop of `stop` s: each still part at
    /// least 1 s.
    fn operator_between_runs(&mut self, stop: f64) {
        let field = &self.spec.field;
        let (hand_moves, transits) = (field.hand_moves, field.transits);
        let part = (stop / 3.0).max(1.0);
        self.rest(part);
        if hand_moves {
            let seg = hand_move(&mut self.operator);
            let t0 = self.last().t;
            let t1 = self.go(&seg);
            self.event(EventKind::HandMove, t0, t1);
            self.rest(part);
        }
        if transits {
            let t0 = self.last().t;
            let mut t1 = t0;
            for seg in transit(&mut self.operator) {
                t1 = self.go(&seg);
            }
            self.event(EventKind::Transit, t0, t1);
            self.rest(part);
        }
    }
}

/// Walks the knots for monotonically increasing query times.
struct Track<'a> {
    knots: &'a [Knot],
    i: usize,
}

/// The true state at a time: pose, wheel rotations and their rates.
#[derive(Clone, Copy, Debug)]
struct State {
    pose: Pose2,
    phi_r: f64,
    phi_l: f64,
    rate_r: f64,
    rate_l: f64,
}

impl<'a> Track<'a> {
    fn new(knots: &'a [Knot]) -> Self {
        Track { knots, i: 0 }
    }

    fn at(&mut self, t: f64) -> State {
        let k = self.knots;
        while self.i + 1 < k.len() && k[self.i + 1].t <= t {
            self.i += 1;
        }
        let a = k[self.i];
        let Some(b) = k.get(self.i + 1) else {
            return State {
                pose: a.pose,
                phi_r: a.phi_r,
                phi_l: a.phi_l,
                rate_r: 0.0,
                rate_l: 0.0,
            };
        };
        let dt = b.t - a.t;
        let u = ((t - a.t) / dt).clamp(0.0, 1.0);
        let lerp = |x: f64, y: f64| x + u * (y - x);
        State {
            pose: Pose2 {
                x: lerp(a.pose.x, b.pose.x),
                y: lerp(a.pose.y, b.pose.y),
                theta: lerp(a.pose.theta, b.pose.theta),
            },
            phi_r: lerp(a.phi_r, b.phi_r),
            phi_l: lerp(a.phi_l, b.phi_l),
            rate_r: (b.phi_r - a.phi_r) / dt,
            rate_l: (b.phi_l - a.phi_l) / dt,
        }
    }
}

/// Sample times k/rate for k = 0.. while ≤ `end`.
fn sample_times(rate_hz: f64, end: f64) -> impl Iterator<Item = f64> {
    (0u64..)
        .map(move |k| k as f64 / rate_hz)
        .take_while(move |&t| t <= end + 1e-12)
}

/// Two's-complement wrap of an unbounded counter to `bits` bits (64 = no wrap).
pub fn wrap_counter(ticks: i64, bits: u32) -> i64 {
    if bits >= 64 {
        return ticks;
    }
    let shift = 64 - bits;
    (ticks << shift) >> shift
}

/// Ticks counted by an incremental encoder after `phi` rad, with the index at fractional
/// offset `offset` ∈ [0, 1) of a tick.
pub fn ticks_of(phi: f64, ticks_per_rev: f64, offset: f64) -> i64 {
    (phi * ticks_per_rev / TAU + offset).floor() as i64
}

/// Header stamp and log time of a sample taken at true time `t`.
fn stamps<R: Rng>(spec: &SessionSpec, rng: &mut R, t: f64) -> (u64, u64) {
    let j = spec.timing.stamp_jitter_s;
    let stamp = t + gauss(rng, j);
    let log = stamp + spec.timing.latency_s + gauss(rng, j).abs();
    (to_ns(spec, stamp), to_ns(spec, log))
}

fn in_long_stop(stops: &[(f64, f64)], t: f64) -> bool {
    stops.iter().any(|&(a, b)| b - a > 2.0 && t > a && t < b)
}

/// The publisher-restart gap: 2 s (at most half the stop) in the stop before the middle
/// driving run.
fn restart_gap(spec: &SessionSpec, runs: &[Run]) -> Option<(f64, f64)> {
    let driving: Vec<&Run> = runs
        .iter()
        .filter(|r| r.kind != RunKind::Standstill)
        .collect();
    let mid = driving.get(driving.len() / 2)?;
    let start = (mid.start_ns - spec.timing.start_time_ns) as f64 * 1e-9;
    let len = spec.protocols.run_stop_s;
    let gap = 2.0f64.min(0.5 * len);
    if gap <= 0.0 {
        return None;
    }
    Some((start - 0.25 * len - gap, start - 0.25 * len))
}

fn sample_joints(spec: &SessionSpec, d: &Drive, gap: Option<(f64, f64)>) -> Vec<JointSample> {
    let mut rng = rng_for(spec.seed, Stream::Encoder);
    let mut timing = rng_for(spec.seed, Stream::JointTiming);
    let mut field = rng_for(spec.seed, Stream::JointField);
    let n = spec.geometry.ticks_per_rev;
    let offsets: [f64; 2] = [rng.random(), rng.random()];
    let tick = TAU / n;
    let end = d.knots.last().map_or(0.0, |k| k.t);
    let mut track = Track::new(&d.knots);
    let mut out = Vec::new();
    // The wheels at the previous sample time, for the published velocity.
    let mut prev: Option<(f64, [f64; 2])> = None;
    for t in sample_times(spec.encoder.rate_hz, end) {
        let s = track.at(t);
        let velocity = match prev {
            Some((t0, [l0, r0])) if t > t0 => {
                [(s.phi_l - l0) / (t - t0), (s.phi_r - r0) / (t - t0)]
            }
            _ => [s.rate_l, s.rate_r],
        };
        prev = Some((t, [s.phi_l, s.phi_r]));
        let (stamp_ns, log_time_ns) = stamps(spec, &mut timing, t);
        if gap.is_some_and(|(a, b)| t >= a && t < b) {
            continue;
        }
        if spec.field.drop_prob > 0.0 && field.random::<f64>() < spec.field.drop_prob {
            continue;
        }
        let mut ticks = [
            ticks_of(s.phi_l, n, offsets[0]),
            ticks_of(s.phi_r, n, offsets[1]),
        ];
        if spec.field.rocking && in_long_stop(&d.stops, t) {
            for tk in &mut ticks {
                *tk += field.random_range(-1i64..=1);
            }
        }
        let bits = spec.encoder.counter_bits;
        out.push(JointSample {
            stamp_ns,
            log_time_ns,
            right_first: gap.is_some_and(|(_, b)| t >= b),
            ticks,
            position: ticks.map(|k| wrap_counter(k, bits) as f64 * tick),
            velocity,
        });
    }
    out
}

fn sample_imu(spec: &SessionSpec, d: &Drive) -> Vec<ImuSample> {
    let mut rng = rng_for(spec.seed, Stream::Gyro);
    let mut timing = rng_for(spec.seed, Stream::ImuTiming);
    let mut field = rng_for(spec.seed, Stream::ImuField);
    let g = &spec.gyro;
    let sd = g.noise_density * g.rate_hz.sqrt();
    let end = d.knots.last().map_or(0.0, |k| k.t);
    let mut track = Track::new(&d.knots);
    let mut out = Vec::new();
    let mut prev_theta = d.knots.first().map_or(0.0, |k| k.pose.theta);
    // The x and y axes' own noise and bias (their own stream: the z samples stay those of an
    // unmounted IMU).
    let mut axes = rng_for(spec.seed, Stream::GyroAxes);
    let mounted = spec.mounting.imu_rpy_deg.is_some();
    for t in sample_times(g.rate_hz, end) {
        let theta = track.at(t).pose.theta;
        let rate = (theta - prev_theta) * g.rate_hz;
        prev_theta = theta;
        let (stamp_ns, log_time_ns) = stamps(spec, &mut timing, t + g.time_offset_s);
        let noise = gauss(&mut rng, sd);
        let body_xy = if mounted {
            [
                0.6 * g.bias_radps + gauss(&mut axes, sd),
                -0.4 * g.bias_radps + gauss(&mut axes, sd),
            ]
        } else {
            [0.0; 2]
        };
        if spec.field.drop_prob > 0.0 && field.random::<f64>() < spec.field.drop_prob {
            continue;
        }
        out.push(ImuSample {
            stamp_ns,
            log_time_ns,
            yaw_rate: (1.0 + g.scale_error) * rate + g.bias_radps + noise,
            true_yaw_rate: rate,
            noise_sd: sd,
            body_xy,
        });
    }
    out
}

fn sample_ground_truth(spec: &SessionSpec, d: &Drive) -> Vec<PoseSample> {
    let mut rng = rng_for(spec.seed, Stream::GroundTruth);
    let mut timing = rng_for(spec.seed, Stream::PoseTiming);
    let mut field = rng_for(spec.seed, Stream::PoseField);
    let g = &spec.ground_truth;
    let end = d.knots.last().map_or(0.0, |k| k.t);
    let mut track = Track::new(&d.knots);
    let mut out = Vec::new();
    let [lx, ly] = spec.mounting.gt_lever_arm_m.unwrap_or([0.0; 2]);
    for t in sample_times(g.rate_hz, end) {
        let s = track.at(t);
        let (stamp_ns, log_time_ns) = stamps(spec, &mut timing, t);
        // The sensor at its lever arm: p + R(θ)·l.
        let (sn, cs) = s.pose.theta.sin_cos();
        let mut pose = Pose2 {
            x: s.pose.x + cs * lx - sn * ly + gauss(&mut rng, g.position_sd_m),
            y: s.pose.y + sn * lx + cs * ly + gauss(&mut rng, g.position_sd_m),
            theta: s.pose.theta + gauss(&mut rng, g.heading_sd_rad),
        };
        let dropped = g.dropout_prob > 0.0 && rng.random::<f64>() < g.dropout_prob;
        let outlier = g.outlier_prob > 0.0 && rng.random::<f64>() < g.outlier_prob;
        if outlier {
            let dir: f64 = rng.random_range(0.0..TAU);
            pose.x += g.outlier_jump_m * dir.cos();
            pose.y += g.outlier_jump_m * dir.sin();
        }
        if dropped || (spec.field.drop_prob > 0.0 && field.random::<f64>() < spec.field.drop_prob) {
            continue;
        }
        pose.theta = wrap_angle(pose.theta);
        out.push(PoseSample {
            stamp_ns,
            log_time_ns,
            pose,
            outlier,
        });
    }
    out
}

/// Simulates a session. Call [`SessionSpec::validate`] first for user-supplied specs.
pub fn simulate(spec: &SessionSpec) -> Session {
    let mut d = drive(spec);
    let gap = if spec.field.publisher_restart {
        restart_gap(spec, &d.runs)
    } else {
        None
    };
    if let Some((a, b)) = gap {
        d.events.push(Event {
            kind: EventKind::PublisherRestart,
            start_ns: to_ns(spec, a),
            end_ns: to_ns(spec, b),
        });
    }
    let joints = sample_joints(spec, &d, gap);
    let imu = sample_imu(spec, &d);
    let mut ground_truth = sample_ground_truth(spec, &d);
    if !spec.ground_truth.published {
        // Sampled all the same, so that every other stream is that of the published session.
        ground_truth.clear();
    }
    let end = d.knots.last().map_or(0.0, |k| k.t);
    let truth = spec.truth();
    let script = Script {
        start_ns: to_ns(spec, 0.0),
        end_ns: to_ns(spec, end),
        truth,
        belief: spec.belief,
        factors_relative_to_belief: truth.factors_relative_to(&spec.belief),
        scale_relative_to_belief: truth.mean_radius() / spec.belief.mean_radius(),
        left_joint: LEFT_JOINT.into(),
        right_joint: RIGHT_JOINT.into(),
        runs: d.runs,
        events: d.events,
        spec: *spec,
    };
    Session {
        script,
        knots: d.knots,
        joints,
        imu,
        ground_truth,
    }
}

impl Session {
    /// Duration from the first to the last true sample, s.
    pub fn duration_s(&self) -> f64 {
        (self.script.end_ns - self.script.start_ns) as f64 * 1e-9
    }

    /// The true pose in `map` (θ unwrapped) at `ns` since the epoch, interpolated between knots
    /// (linear in x, y, θ; exact for θ, within micrometres of the arc for x, y).
    pub fn true_pose_at(&self, ns: u64) -> Pose2 {
        let t = (ns as i128 - self.script.start_ns as i128) as f64 * 1e-9;
        let i = self.knots.partition_point(|k| k.t <= t).saturating_sub(1);
        Track {
            knots: &self.knots,
            i,
        }
        .at(t)
        .pose
    }

    /// Knots whose time lies in [start_ns, end_ns] (ns since the epoch).
    pub fn knots_between(&self, start_ns: u64, end_ns: u64) -> &[Knot] {
        let t = |ns: u64| (ns as i128 - self.script.start_ns as i128) as f64 * 1e-9;
        let (a, b) = (t(start_ns) - 1e-9, t(end_ns) + 1e-9);
        let lo = self.knots.partition_point(|k| k.t < a);
        let hi = self.knots.partition_point(|k| k.t <= b);
        &self.knots[lo..hi]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::odometry::odometry_step;
    use crate::model::path::commanded_end;

    /// A small session: 2 back-and-forth runs on 3 m, 1 CW + 1 CCW square of 2 m, one 2 m
    /// triangle, short stops.
    fn small() -> SessionSpec {
        let mut s = SessionSpec::paper();
        let p = &mut s.protocols;
        p.standstill_s = 3.0;
        p.back_and_forth = 2;
        p.line_m = 3.0;
        p.squares = 1;
        p.side_m = 2.0;
        p.verification_side_m = 2.0;
        p.run_stop_s = 3.0;
        p.leg_stop_s = 0.5;
        s
    }

    fn path_of(run: &Run) -> Vec<Segment> {
        run.segments.iter().map(|s| s.segment).collect()
    }

    #[test]
    fn noise_free_encoder_totals_close_the_commanded_path() {
        for protocol in [
            crate::model::Protocol::TurnAround,
            crate::model::Protocol::Reverse,
        ] {
            let mut spec = small().noise_free();
            spec.protocols.protocol = protocol;
            closes(&spec);
        }
    }

    fn closes(spec: &SessionSpec) {
        let s = simulate(spec);
        let b = spec.belief;
        let baf = s.script.runs_of(RunKind::BackAndForth).next().unwrap();
        assert_eq!(baf.protocol, Some(spec.protocols.protocol));
        for run in s
            .script
            .runs
            .iter()
            .filter(|r| r.kind != RunKind::Standstill)
        {
            let k = s.knots_between(run.start_ns, run.end_ns);
            let mut odo = Pose2::ORIGIN;
            for w in k.windows(2) {
                let dr = b.r_right * (w[1].phi_r - w[0].phi_r);
                let dl = b.r_left * (w[1].phi_l - w[0].phi_l);
                odo = odometry_step(odo, dr, dl, b.wheelbase);
            }
            let want = commanded_end(&path_of(run));
            assert_eq!(want, run.commanded_end);
            assert!(
                (odo.x - want.x).abs() < 1e-9
                    && (odo.y - want.y).abs() < 1e-9
                    && (odo.theta - want.theta).abs() < 1e-9,
                "{:?}: {odo:?} vs {want:?}",
                run.kind
            );
        }
    }

    #[test]
    fn noise_free_truth_matches_the_model() {
        let spec = small().noise_free();
        let s = simulate(&spec);
        let robot = Robot {
            belief: spec.belief,
            truth: spec.truth(),
            noise: spec.noise,
            motion: spec.motion,
        };
        for run in s
            .script
            .runs
            .iter()
            .filter(|r| r.kind != RunKind::Standstill)
        {
            let want = robot.drive_noise_free(&path_of(run));
            let got = run.true_relative_end;
            assert!((got.x - want.x).abs() < 1e-9 && (got.y - want.y).abs() < 1e-9);
            assert!((got.theta - want.theta).abs() < 1e-12);
        }
    }

    /// Odometry from the *published* (quantised) JointState positions of each run closes the
    /// commanded path to the quantisation level: with 2^24 ticks/rev one tick is 2.8e-8 m of
    /// wheel travel, so 1e-5 m / 1e-6 rad is generous.
    #[test]
    fn quantised_joint_states_close_the_commanded_path() {
        let mut spec = small().noise_free();
        spec.geometry.ticks_per_rev = 16_777_216.0;
        spec.encoder.counter_bits = 64;
        let s = simulate(&spec);
        let b = spec.belief;
        for run in s
            .script
            .runs
            .iter()
            .filter(|r| r.kind != RunKind::Standstill)
        {
            // Samples at rest just before the start and just after the end.
            let j: Vec<&JointSample> = s
                .joints
                .iter()
                .filter(|j| {
                    j.stamp_ns + 30_000_000 >= run.start_ns && j.stamp_ns <= run.end_ns + 30_000_000
                })
                .collect();
            let mut odo = Pose2::ORIGIN;
            for w in j.windows(2) {
                let dl = b.r_left * (w[1].position[0] - w[0].position[0]);
                let dr = b.r_right * (w[1].position[1] - w[0].position[1]);
                odo = odometry_step(odo, dr, dl, b.wheelbase);
            }
            let want = run.commanded_end;
            assert!(
                (odo.x - want.x).abs() < 1e-5
                    && (odo.y - want.y).abs() < 1e-5
                    && (odo.theta - want.theta).abs() < 1e-6,
                "{:?}: {odo:?} vs {want:?}",
                run.kind
            );
        }
    }

    #[test]
    fn counter_wraps_like_int16() {
        assert_eq!(wrap_counter(32767, 16), 32767);
        assert_eq!(wrap_counter(32768, 16), -32768);
        assert_eq!(wrap_counter(-32769, 16), 32767);
        assert_eq!(wrap_counter(65536 + 5, 16), 5);
        assert_eq!(wrap_counter(1 << 40, 32), 0);
        assert_eq!(wrap_counter(i64::MAX, 64), i64::MAX);
        assert_eq!(ticks_of(TAU, 4096.0, 0.0), 4096);
        assert_eq!(ticks_of(-1e-9, 4096.0, 0.0), -1);
    }

    #[test]
    fn sixteen_bit_positions_unwrap_to_the_tick_counts() {
        let mut spec = small();
        spec.encoder.counter_bits = 16;
        let s = simulate(&spec);
        let tick = TAU / spec.geometry.ticks_per_rev;
        let max = s.joints.iter().map(|j| j.ticks[0].abs()).max().unwrap();
        assert!(max > 40_000, "no wrap happened (max {max} ticks)");
        for w in 0..2 {
            let mut acc = s.joints[0].ticks[w];
            for pair in s.joints.windows(2) {
                let a = (pair[0].position[w] / tick).round() as i64;
                let b = (pair[1].position[w] / tick).round() as i64;
                acc += wrap_counter(b - a, 16);
                assert_eq!(acc, pair[1].ticks[w]);
                assert!(pair[1].position[w].abs() <= 32768.0 * tick);
            }
        }
    }

    #[test]
    fn deterministic_for_a_seed() {
        let spec = small();
        let a = simulate(&spec);
        let b = simulate(&spec);
        assert_eq!(a.joints, b.joints);
        assert_eq!(a.imu, b.imu);
        assert_eq!(a.ground_truth, b.ground_truth);
        assert_eq!(a.script, b.script);
        let c = simulate(&SessionSpec { seed: 2, ..spec });
        assert_ne!(a.imu, c.imu);
        assert_ne!(a.script.runs[1].true_end, c.script.runs[1].true_end);
    }

    #[test]
    fn script_matches_what_was_driven() {
        let spec = small();
        let s = simulate(&spec);
        let kinds: Vec<RunKind> = s.script.runs.iter().map(|r| r.kind).collect();
        use RunKind::*;
        assert_eq!(
            kinds,
            [
                Standstill,
                BackAndForth,
                BackAndForth,
                SquareCw,
                SquareCcw,
                PolygonCcw
            ]
        );
        let m = spec.motion;
        let mut last_end = 0;
        for (i, run) in s.script.runs.iter().enumerate() {
            assert_eq!(run.index, i);
            assert!(run.start_ns >= last_end && run.end_ns >= run.start_ns);
            last_end = run.end_ns;
            let expect_segments = match run.kind {
                Standstill => 0,
                BackAndForth => 3,
                SquareCw | SquareCcw => 8,
                _ => 6,
            };
            assert_eq!(run.segments.len(), expect_segments);
            for (j, seg) in run.segments.iter().enumerate() {
                let dur = (seg.end_ns - seg.start_ns) as f64 * 1e-9;
                assert!((dur - m.duration_s(&seg.segment)).abs() < 1e-6);
                if j > 0 {
                    let gap = (seg.start_ns - run.segments[j - 1].end_ns) as f64 * 1e-9;
                    assert!((gap - spec.protocols.leg_stop_s).abs() < 1e-6);
                }
            }
            // The true pose at the run's start/end instants is the recorded one.
            let k = s.knots_between(run.start_ns, run.end_ns);
            assert_eq!(k.first().unwrap().pose, run.true_start);
            assert_eq!(k.last().unwrap().pose, run.true_end);
        }
        // Runs follow each other: each starts where the previous ended.
        for w in s.script.runs.windows(2) {
            assert_eq!(w[0].true_end, w[1].true_start);
        }
        let end = s.script.end_ns;
        let gap = (s.script.runs.last().unwrap().end_ns as f64 - end as f64).abs() * 1e-9;
        assert!((gap - spec.protocols.run_stop_s).abs() < 1e-6);
        assert!((s.script.factors_relative_to_belief.e_b - 0.98).abs() < 1e-12);
    }

    #[test]
    fn sensor_counts_and_standstill_gyro() {
        let mut spec = small().noise_free();
        spec.gyro.bias_radps = 1e-3;
        let s = simulate(&spec);
        let dur = s.duration_s();
        assert_eq!(s.joints.len(), (dur * 50.0).floor() as usize + 1);
        assert_eq!(s.imu.len(), (dur * 100.0).floor() as usize + 1);
        assert_eq!(s.ground_truth.len(), (dur * 10.0).floor() as usize + 1);
        // During the standstill the gyro reads exactly its bias and GT the home pose.
        for i in &s.imu[..250] {
            assert_eq!(i.yaw_rate, 1e-3);
        }
        let g = s.ground_truth[5].pose;
        assert!((g.x - 2.0).abs() < 1e-12 && (g.theta - 0.25).abs() < 1e-12);
    }

    #[test]
    fn field_conditions() {
        let mut spec = small();
        spec.field = crate::sim::spec::FieldConditions {
            carried_between_runs: true,
            rocking: true,
            publisher_restart: true,
            drop_prob: 0.05,
            ..Default::default()
        };
        let s = simulate(&spec);
        let carried = s
            .script
            .events
            .iter()
            .filter(|e| e.kind == EventKind::Carried)
            .count();
        assert_eq!(carried, 4);
        for r in s.script.runs.iter().skip(2) {
            let d = (r.true_start.x - 2.0).hypot(r.true_start.y - 1.0);
            assert!(d < 0.05, "run {} starts {d} m from home", r.index);
        }
        let restart = s
            .script
            .events
            .iter()
            .find(|e| e.kind == EventKind::PublisherRestart)
            .unwrap();
        assert!(s
            .joints
            .iter()
            .all(|j| j.stamp_ns < restart.start_ns + 5_000_000
                || j.stamp_ns > restart.end_ns - 5_000_000));
        assert!(s.joints.iter().any(|j| j.right_first));
        assert!(!s.joints[0].right_first);
        // Rocking: the counts change during the initial standstill.
        let first: Vec<i64> = s.joints[..100].iter().map(|j| j.ticks[0]).collect();
        assert!(first.iter().any(|&t| t != first[0]));
        // Drops: about 5 % fewer messages.
        let full = (s.duration_s() * 100.0) as usize;
        assert!(s.imu.len() < full * 97 / 100 && s.imu.len() > full * 90 / 100);
    }

    /// The true end headings of many back-and-forth runs scatter with the variance of
    /// math.md §3.5: σ² = (k_r Σ|Δs_R| + k_l Σ|Δs_L|)/b², here with Σ|Δs| ≈ 2L + πb̂/2 per wheel.
    #[test]
    fn heading_scatter_matches_the_noise_model() {
        let mut spec = small();
        spec.protocols.back_and_forth = 300;
        spec.protocols.squares = 0;
        spec.protocols.verification = 0;
        spec.noise = crate::model::execute::NoiseConstants {
            k_r: 4e-6,
            k_l: 1e-6,
        };
        spec.encoder.rate_hz = 1.0;
        spec.gyro.rate_hz = 1.0;
        spec.ground_truth.rate_hz = 1.0;
        let s = simulate(&spec);
        let e: Vec<f64> = s
            .script
            .runs_of(RunKind::BackAndForth)
            .map(|r| r.true_relative_end.theta - r.commanded_end.theta)
            .collect();
        let n = e.len() as f64;
        let mean = e.iter().sum::<f64>() / n;
        let var = e.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
        let t = spec.truth();
        let travel =
            |r: f64| 2.0 * 3.0 * r / 0.075 + std::f64::consts::PI * 0.385 / 2.0 * r / 0.075;
        let want = (4e-6 * travel(t.r_right) + 1e-6 * travel(t.r_left)) / t.wheelbase.powi(2);
        // n = 300: the sample variance has a relative sd of √(2/299) ≈ 8 %.
        assert!((var / want - 1.0).abs() < 0.25, "var {var:e} vs {want:e}");
    }

    #[test]
    fn ground_truth_dropouts_and_outliers() {
        let mut spec = small();
        spec.ground_truth.dropout_prob = 0.2;
        spec.ground_truth.outlier_prob = 0.05;
        let s = simulate(&spec);
        let full = s.duration_s() * spec.ground_truth.rate_hz;
        let n = s.ground_truth.len() as f64;
        assert!((n / full - 0.8).abs() < 0.05, "kept {n} of {full}");
        let out = s.ground_truth.iter().filter(|g| g.outlier).count() as f64;
        assert!(out > 0.02 * n && out < 0.09 * n, "{out} outliers of {n}");
        // An outlier is 0.5 m away from the true pose.
        let mut track = Track::new(&s.knots);
        for g in s.ground_truth.iter().filter(|g| g.outlier).take(5) {
            let t = (g.stamp_ns as f64 - s.script.start_ns as f64) * 1e-9;
            let p = track.at(t).pose;
            let d = (g.pose.x - p.x).hypot(g.pose.y - p.y);
            assert!((d - 0.5).abs() < 0.05, "outlier {d} m off");
        }
    }

    /// Noise-free gyro: Σ z/rate over a run's samples is the true heading change (the samples
    /// are interval averages, so the sum telescopes), to 1e-9 rad.
    #[test]
    fn integrated_gyro_is_the_true_heading_change() {
        let spec = small().noise_free();
        let s = simulate(&spec);
        let dt = 1.0 / spec.gyro.rate_hz;
        for run in s
            .script
            .runs
            .iter()
            .filter(|r| r.kind != RunKind::Standstill)
        {
            // Samples from just after the start instant to just after the end (at rest).
            let sum: f64 = s
                .imu
                .iter()
                .filter(|i| i.stamp_ns > run.start_ns && i.stamp_ns <= run.end_ns + 20_000_000)
                .map(|i| i.yaw_rate * dt)
                .sum();
            let want = run.true_end.theta - run.true_start.theta;
            assert!((sum - want).abs() < 1e-9, "{:?}: {sum} vs {want}", run.kind);
        }
    }
}
