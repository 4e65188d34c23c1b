//! Segmentation of a recording into stops, legs and runs.
//!
//! 1. *Motion* (encoders): a sample interval is moving when, over a window centred on it,
//!    either wheel moves faster than `min_speed_mps` (net displacement, so ±1-tick rocking at
//!    a stop is not motion); inside what is left, also when one wheel travels at least
//!    `slow_min_m` the same way within `slow_half_s` before it and within `slow_half_s` after
//!    it without leaving the stop (slow sustained motion: a spot turn at a few hundredths of a
//!    rad/s, a creep; rocking goes back and forth, and a stop's edge has one still side), and
//!    a stop shorter than the window through which a wheel kept ticking is the test's flicker
//!    on motion near its threshold. These two only for counting encoders: wheels integrated
//!    from speeds or odometry creep by their offset while still. Everything else is a stop.
//! 2. *Hand moves* (gyro, ground truth): a stop in which the gyro or the ground truth sees the
//!    robot turn or move although the wheels are still is a hand repositioning (lifted,
//!    pushed, turned). Its time span is found so that the poses before and after it can be
//!    measured apart; it is never integrated into odometry.
//! 3. *Legs*: each interval of motion is classed straight / spot turn / other from the
//!    belief odometry; runs of one class shorter than `min_leg_s` are merged into their
//!    neighbours, a straight that reverses direction is split; a leg's kind is then decided
//!    from its totals (a straight also turns less than `straight_max_turn_rad`).
//! 4. *Runs* by pattern, not by pause length: the leg sequence is parsed into closed polygons
//!    (N straight legs of similar length, turns of 2π/N all in one sense), back-and-forth runs
//!    (forth, then back in reverse, after a driven spot turn of π, or after a hand turn of π),
//!    lone straight lines, partial runs (a polygon stopped early, a line cut short) and other
//!    motion (joystick transits: curved legs). Stops of any length may separate the legs of a
//!    run; a hand move ends a run unless it is the turn of a back-and-forth.
//!
//! Side lengths and turn angles are measured (belief odometry), never assumed.

use crate::model::odometry::wrap_angle;
use crate::model::{Protocol, WheelParams};
use crate::signals::truth::median;
use crate::signals::{lower_bound, GyroTrack, PoseTrack, WheelTrack};
use serde::Serialize;
use std::f64::consts::{PI, TAU};

/// Thresholds of the segmentation; defaults suit indoor robots at 0.1–1 m/s.
#[derive(Clone, Debug, PartialEq)]
pub struct SegmentConfig {
    /// Window for the motion test, s.
    pub window_s: f64,
    /// Wheel speed above which the robot moves, m/s.
    pub min_speed_mps: f64,
    /// Slow motion inside a stop: a wheel that travels at least `slow_min_m` the same way
    /// within `slow_half_s` on each side of an instant, inside the stop, moves there (s, m).
    pub slow_half_s: f64,
    pub slow_min_m: f64,
    /// Class runs shorter than this are merged into neighbours, s.
    pub min_leg_s: f64,
    /// Optional override: a stop at least this long always separates runs, s. By default
    /// (None) runs are found by their pattern whatever the pauses.
    pub run_gap_s: Option<f64>,
    /// |Δθ·b/2| / |Δs| below this: straight; |Δs| / |Δθ·b/2| below this: spot turn.
    pub class_ratio: f64,
    /// A straight leg turns less than this in all, rad.
    pub straight_max_turn_rad: f64,
    /// Relative tolerance on equal leg lengths in a polygon or back-and-forth run.
    pub length_tol: f64,
    /// Tolerance on turn angles, rad.
    pub angle_tol_rad: f64,
    /// Legs shorter than this and turning less than `ignore_turn_rad` are ignored (creep).
    pub ignore_length_m: f64,
    pub ignore_turn_rad: f64,
    /// Straight legs shorter than this do not start a run, m.
    pub min_line_m: f64,
    /// A lone straight shorter than this fraction of the session's typical line is a line cut
    /// short (partial).
    pub cut_short_ratio: f64,
    /// A stop in which the gyro or ground truth turns more than this is a hand move, rad.
    pub hand_turn_rad: f64,
    /// A stop in which the ground truth moves more than this (and more than 6 standard errors
    /// of its noise) is a hand move, m.
    pub hand_shift_m: f64,
}

impl Default for SegmentConfig {
    fn default() -> Self {
        SegmentConfig {
            window_s: 0.4,
            min_speed_mps: 0.01,
            slow_half_s: 3.0,
            slow_min_m: 0.001,
            min_leg_s: 0.3,
            run_gap_s: None,
            class_ratio: 0.25,
            straight_max_turn_rad: 0.2,
            length_tol: 0.15,
            angle_tol_rad: 0.35,
            ignore_length_m: 0.03,
            ignore_turn_rad: 0.05,
            min_line_m: 0.5,
            cut_short_ratio: 0.8,
            hand_turn_rad: 3f64.to_radians(),
            hand_shift_m: 0.05,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LegKind {
    Straight,
    SpotTurn,
    Other,
}

/// One leg: a stretch of one kind of motion.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Leg {
    pub kind: LegKind,
    pub start_ns: i64,
    pub end_ns: i64,
    /// Sample indices into the wheel track: the leg spans samples i0..=i1.
    #[serde(skip)]
    pub i0: usize,
    #[serde(skip)]
    pub i1: usize,
    /// Signed travel of the axle centre by belief odometry, m (negative: reverse).
    pub length_m: f64,
    /// Heading change by belief odometry, rad (CCW positive).
    pub turn_rad: f64,
    /// The stop right before / after the leg, (start_ns, end_ns); None when the motion goes
    /// on into another leg without stopping.
    pub stop_before: Option<(i64, i64)>,
    pub stop_after: Option<(i64, i64)>,
}

pub use crate::model::RunKind;

/// A hand repositioning found in a stop: the wheels were still while the gyro or the ground
/// truth saw the robot move.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct HandMove {
    /// Time span of the move itself (inside the stop), ns.
    pub start_ns: i64,
    pub end_ns: i64,
    /// The stop it happened in.
    pub stop: (i64, i64),
    /// Heading change (gyro if present, else ground truth), rad.
    pub turn_rad: f64,
    /// Ground-truth displacement, m (None without ground truth).
    pub shift_m: Option<f64>,
}

/// A run: a sequence of legs recognised as one test (or left over as other motion).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Run {
    pub kind: RunKind,
    /// Number of sides of a polygon run (or of the polygon a partial run started).
    pub sides: Option<usize>,
    /// Mean measured side (polygon) or line length (back-and-forth, straight), m.
    pub side_m: Option<f64>,
    pub protocol: Option<Protocol>,
    pub start_ns: i64,
    pub end_ns: i64,
    /// The stop before and after the run: (start_ns, end_ns).
    pub stop_before: (i64, i64),
    pub stop_after: (i64, i64),
    pub legs: Vec<Leg>,
    /// Hand moves inside the run (the hand turn of a back-and-forth run).
    pub hand_moves: Vec<HandMove>,
    /// For partial runs: what is missing.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub missing: Option<String>,
    /// For other runs: why the legs are not a calibration run.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

impl Run {
    /// Whether the run feeds the estimates (not partial, not other).
    pub fn is_calibration_run(&self) -> bool {
        !matches!(self.kind, RunKind::Partial | RunKind::Other)
    }
}

/// Stops, hand moves and runs of a recording.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Segmentation {
    /// Every standstill interval (start_ns, end_ns), in order.
    pub stops: Vec<(i64, i64)>,
    /// Hand repositionings found in the stops, in order.
    pub hand_moves: Vec<HandMove>,
    pub runs: Vec<Run>,
}

impl Segmentation {
    /// The hand move inside a stop, if any.
    pub fn hand_move_in(&self, stop: (i64, i64)) -> Option<&HandMove> {
        self.hand_moves.iter().find(|h| h.stop == stop)
    }

    /// The stops with their hand moves cut out: the parts where the robot was really still,
    /// in order.
    pub fn still_parts(&self) -> Vec<(i64, i64)> {
        let mut out = Vec::new();
        for &st in &self.stops {
            match self.hand_move_in(st) {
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
}

/// Per-interval motion flags: `moving[i]` is about the interval between samples i and i+1.
pub fn motion_flags(w: &WheelTrack, belief: &WheelParams, cfg: &SegmentConfig) -> Vec<bool> {
    let n = w.len();
    if n < 2 {
        return Vec::new();
    }
    let half = (cfg.window_s * 0.5 * 1e9) as i64;
    let at = |v: &[f64], t: i64| interp(&w.t_ns, v, t);
    (0..n - 1)
        .map(|i| {
            let mid = w.t_ns[i] + (w.t_ns[i + 1] - w.t_ns[i]) / 2;
            let (a, b) = (mid - half, mid + half);
            let dr = belief.r_right * (at(&w.right_rad, b) - at(&w.right_rad, a));
            let dl = belief.r_left * (at(&w.left_rad, b) - at(&w.left_rad, a));
            let secs = (b - a) as f64 * 1e-9;
            dr.abs().max(dl.abs()) / secs > cfg.min_speed_mps
        })
        .collect()
}

/// The encoder's step, rad: the smallest non-zero change between samples of either wheel (a
/// tick for counting encoders; tiny for integrated speeds).
fn wheel_quantum(w: &WheelTrack) -> f64 {
    let step = |v: &[f64]| {
        v.windows(2)
            .map(|p| (p[1] - p[0]).abs())
            .filter(|d| *d > 0.0)
            .fold(f64::INFINITY, f64::min)
    };
    step(&w.right_rad).min(step(&w.left_rad))
}

/// Whether the wheels count ticks: every change between samples is a whole number of the
/// step `q` (rad; to 1e-6 of a step, or 1e-9 rad), as counters are and integrated speeds or
/// odometry are not.
fn counted(w: &WheelTrack, q: f64) -> bool {
    if !(q.is_finite() && q > 0.0) {
        return false;
    }
    [&w.right_rad, &w.left_rad].iter().all(|v| {
        v.windows(2).all(|p| {
            let k = (p[1] - p[0]) / q;
            (k - k.round()).abs() * q <= (1e-6 * q).max(1e-9)
        })
    })
}

/// Slow sustained motion inside the stops of `moving` (module doc, step 1), for counting
/// encoders ([`counted`]): an interval of a
/// stop moves when one wheel travels at least `slow_min_m` (and 2.5 encoder steps, so that
/// rocking by a tick never does) the same way within `slow_half_s` before and within
/// `slow_half_s` after its middle without leaving the stop. Clipped to the stop, the motion on
/// either side of a short stop cannot make it moving.
fn slow_motion(w: &WheelTrack, belief: &WheelParams, cfg: &SegmentConfig, moving: &mut [bool]) {
    let n = moving.len();
    if cfg.slow_half_s <= 0.0 {
        return;
    }
    let half = (cfg.slow_half_s * 1e9) as i64;
    let q = wheel_quantum(w);
    // Only counted ticks: wheels integrated from speeds or odometry creep by their offset
    // at a standstill (a controller's odometry reports mm/s while still).
    if !counted(w, q) {
        return;
    }
    let at = |v: &[f64], t: i64| interp(&w.t_ns, v, t);
    let sustained = |v: &[f64], r: f64, a: i64, m: i64, b: i64| {
        let thr = cfg.slow_min_m.max(2.5 * q * r);
        let (d0, d1) = (r * (at(v, m) - at(v, a)), r * (at(v, b) - at(v, m)));
        d0 * d1 > 0.0 && d0.abs().min(d1.abs()) >= thr
    };
    let mut i = 0;
    while i < n {
        if moving[i] {
            i += 1;
            continue;
        }
        let s = i;
        while i < n && !moving[i] {
            i += 1;
        }
        let (t0, t1) = (w.t_ns[s], w.t_ns[i]);
        if ticking_through(w, cfg, (s, i), q) {
            moving[s..i].fill(true);
            continue;
        }
        for (k, m) in moving.iter_mut().enumerate().take(i).skip(s) {
            let mid = w.t_ns[k] + (w.t_ns[k + 1] - w.t_ns[k]) / 2;
            let (a, b) = ((mid - half).max(t0), (mid + half).min(t1));
            *m = sustained(&w.right_rad, belief.r_right, a, mid, b)
                || sustained(&w.left_rad, belief.r_left, a, mid, b);
        }
        widen_slow(w, half, (s, i), moving);
    }
}

/// Whether the stop of intervals `stop` (a range) is no stop but a flicker of the motion test
/// on slow motion near its threshold: shorter than the test's window, between motion on both
/// sides, and a wheel moved across it by an encoder step (`q`, rad) the way it moved around it.
fn ticking_through(w: &WheelTrack, cfg: &SegmentConfig, (s, e): (usize, usize), q: f64) -> bool {
    let n = w.t_ns.len();
    if s == 0 || e + 1 >= n || (w.t_ns[e] - w.t_ns[s]) as f64 * 1e-9 >= cfg.window_s {
        return false;
    }
    let (a, b) = (s.saturating_sub(10), (e + 10).min(n - 1));
    [&w.right_rad, &w.left_rad].iter().any(|v| {
        let around = v[b] - v[a];
        let across = v[e] - v[s];
        across * around > 0.0 && across.abs() >= 0.5 * q
    })
}

/// Widens each slow-motion block found in the stop of intervals `stop` (a range) to the
/// wheels' last progress: the detected edges lie up to `slow_min_m` inside the motion, so
/// each block's end moves on to the last sample within `half` ns (and the stop) at which a
/// wheel reaches a new extreme in the direction it moved over the block, and its start back
/// likewise.
fn widen_slow(w: &WheelTrack, half: i64, stop: (usize, usize), moving: &mut [bool]) {
    let (s, e) = stop;
    let wheels = [&w.right_rad, &w.left_rad];
    let mut k = s;
    while k < e {
        if !moving[k] {
            k += 1;
            continue;
        }
        let a = k;
        while k < e && moving[k] {
            k += 1;
        }
        // Block of intervals a..k: samples a..=k.
        let dir: Vec<f64> = wheels.iter().map(|v| (v[k] - v[a]).signum()).collect();
        let progress = |from: usize, to: usize| {
            let mut last = from;
            let mut best: Vec<f64> = wheels.iter().map(|v| v[from]).collect();
            let step: isize = if to > from { 1 } else { -1 };
            let mut j = from as isize;
            while j != to as isize && (w.t_ns[j as usize] - w.t_ns[from]).abs() <= half {
                j += step;
                let ju = j as usize;
                for (q, v) in wheels.iter().enumerate() {
                    let d = dir[q] * (step as f64);
                    if dir[q] != 0.0 && d * (v[ju] - best[q]) > 0.0 {
                        best[q] = v[ju];
                        last = ju;
                    }
                }
            }
            last
        };
        let end = progress(k, e);
        let start = progress(a, s);
        moving[start..end].fill(true);
        k = end.max(k + 1);
    }
}

fn interp(t: &[i64], v: &[f64], at: i64) -> f64 {
    let i = lower_bound(t, at);
    if i == 0 {
        return v[0];
    }
    if i >= t.len() {
        return v[v.len() - 1];
    }
    let (t0, t1) = (t[i - 1], t[i]);
    let f = if t1 > t0 {
        (at - t0) as f64 / (t1 - t0) as f64
    } else {
        0.0
    };
    v[i - 1] + f * (v[i] - v[i - 1])
}

/// Odometry totals (Δs, Δθ) over samples i0..=i1 with the belief.
pub fn odometry_totals(w: &WheelTrack, belief: &WheelParams, i0: usize, i1: usize) -> (f64, f64) {
    let dr = belief.r_right * (w.right_rad[i1] - w.right_rad[i0]);
    let dl = belief.r_left * (w.left_rad[i1] - w.left_rad[i0]);
    (0.5 * (dr + dl), (dr - dl) / belief.wheelbase)
}

fn class_of(ds: f64, dth: f64, b: f64, ratio: f64) -> LegKind {
    let arc = (dth * b / 2.0).abs();
    if arc <= ratio * ds.abs() {
        LegKind::Straight
    } else if ds.abs() <= ratio * arc {
        LegKind::SpotTurn
    } else {
        LegKind::Other
    }
}

/// The kind of a whole leg from its totals: as [`class_of`], and a straight must also turn
/// less than `straight_max_turn_rad` (a gentle curve is not a straight line).
fn leg_kind(ds: f64, dth: f64, excursion: f64, b: f64, cfg: &SegmentConfig) -> LegKind {
    match class_of(ds, dth, b, cfg.class_ratio) {
        LegKind::Straight
            if dth.abs() > cfg.straight_max_turn_rad || excursion > cfg.straight_max_turn_rad =>
        {
            LegKind::Other
        }
        k => k,
    }
}

/// Largest heading excursion |θ(t) − θ(s)| over samples s..=e by belief odometry (an S-curve
/// ends at its start heading but is no straight line).
fn heading_excursion(w: &WheelTrack, belief: &WheelParams, s: usize, e: usize) -> f64 {
    let (r0, l0) = (w.right_rad[s], w.left_rad[s]);
    (s..=e)
        .map(|i| {
            ((belief.r_right * (w.right_rad[i] - r0) - belief.r_left * (w.left_rad[i] - l0))
                / belief.wheelbase)
                .abs()
        })
        .fold(0.0, f64::max)
}

/// Moves the edges of each motion block in to where the wheels really turn: the windowed test
/// widens motion by half a window on each side, which would eat short stops. An interval at a
/// block's edge whose own wheel travel is below `min_speed_mps` is still.
fn sharpen(
    w: &WheelTrack,
    belief: &WheelParams,
    cfg: &SegmentConfig,
    mut moving: Vec<bool>,
) -> Vec<bool> {
    let still = |i: usize| {
        let dt = (w.t_ns[i + 1] - w.t_ns[i]) as f64 * 1e-9;
        let dr = (belief.r_right * (w.right_rad[i + 1] - w.right_rad[i])).abs();
        let dl = (belief.r_left * (w.left_rad[i + 1] - w.left_rad[i])).abs();
        dr.max(dl) <= cfg.min_speed_mps * dt
    };
    let n = moving.len();
    let mut i = 0;
    while i < n {
        if !moving[i] {
            i += 1;
            continue;
        }
        let a = i;
        while i < n && moving[i] {
            i += 1;
        }
        let b = i;
        let (mut x, mut y) = (a, b);
        while x < y && still(x) {
            x += 1;
        }
        while y > x && still(y - 1) {
            y -= 1;
        }
        for m in &mut moving[a..x] {
            *m = false;
        }
        for m in &mut moving[y..b] {
            *m = false;
        }
    }
    moving
}

/// Motion blocks as interval ranges [a, b) (interval i spans samples i..i+1) and the stops
/// between them.
/// Interval ranges of motion blocks and (start_ns, end_ns) of stops.
type BlocksAndStops = (Vec<(usize, usize)>, Vec<(i64, i64)>);

fn blocks_and_stops(w: &WheelTrack, moving: &[bool]) -> BlocksAndStops {
    let mut blocks: Vec<(usize, usize)> = Vec::new();
    let mut i = 0;
    while i < moving.len() {
        if moving[i] {
            let a = i;
            while i < moving.len() && moving[i] {
                i += 1;
            }
            blocks.push((a, i));
        } else {
            i += 1;
        }
    }
    let mut stops = Vec::new();
    let first = w.t_ns[0];
    let last = *w.t_ns.last().expect("non-empty");
    let mut prev_end = first;
    for &(a, b) in &blocks {
        if w.t_ns[a] > prev_end {
            stops.push((prev_end, w.t_ns[a]));
        }
        prev_end = w.t_ns[b];
    }
    if last > prev_end {
        stops.push((prev_end, last));
    }
    (blocks, stops)
}

/// Auxiliary signals that reveal hand moves (wheels still, robot moving).
#[derive(Clone, Copy, Debug, Default)]
pub struct Witnesses<'a> {
    pub gyro: Option<&'a GyroTrack>,
    pub truth: Option<&'a PoseTrack>,
}

/// Splits the recording into stops and runs from the encoders alone (no hand-move detection).
pub fn segment(w: &WheelTrack, belief: &WheelParams, cfg: &SegmentConfig) -> Segmentation {
    segment_with(w, Witnesses::default(), belief, cfg)
}

/// Splits the recording into stops, hand moves and runs.
pub fn segment_with(
    w: &WheelTrack,
    wit: Witnesses,
    belief: &WheelParams,
    cfg: &SegmentConfig,
) -> Segmentation {
    let moving = motion_flags(w, belief, cfg);
    if moving.is_empty() {
        return Segmentation::default();
    }
    let mut moving = sharpen(w, belief, cfg, moving);
    slow_motion(w, belief, cfg, &mut moving);
    let (blocks, stops) = blocks_and_stops(w, &moving);
    let hand_moves = find_hand_moves(&stops, wit, cfg);

    // Legs within each motion block, with the block index.
    let mut legs: Vec<Leg> = Vec::new();
    let mut block_of: Vec<usize> = Vec::new();
    for (bi, &(a, b)) in blocks.iter().enumerate() {
        let before = stops.iter().find(|s| s.1 == w.t_ns[a]).copied();
        let after = stops.iter().find(|s| s.0 == w.t_ns[b]).copied();
        let spans = class_spans(w, belief, cfg, a, b);
        let n0 = legs.len();
        for (s, e) in spans {
            let (ds, dth) = odometry_totals(w, belief, s, e);
            if ds.abs() < cfg.ignore_length_m && dth.abs() < cfg.ignore_turn_rad {
                continue;
            }
            let exc = heading_excursion(w, belief, s, e);
            legs.push(Leg {
                kind: leg_kind(ds, dth, exc, belief.wheelbase, cfg),
                start_ns: w.t_ns[s],
                end_ns: w.t_ns[e],
                i0: s,
                i1: e,
                length_m: ds,
                turn_rad: dth,
                stop_before: None,
                stop_after: None,
            });
            block_of.push(bi);
        }
        if legs.len() > n0 {
            legs[n0].stop_before = before;
            let last = legs.len() - 1;
            legs[last].stop_after = after;
        }
    }
    let runs = group_runs(&legs, &block_of, &stops, &hand_moves, cfg);
    Segmentation {
        stops,
        hand_moves,
        runs,
    }
}

/// Sample spans (s, e) of constant motion class inside motion block [a, b) of intervals;
/// straight motion that changes direction is split where it does.
fn class_spans(
    w: &WheelTrack,
    belief: &WheelParams,
    cfg: &SegmentConfig,
    a: usize,
    b: usize,
) -> Vec<(usize, usize)> {
    #[derive(Clone, Copy, PartialEq, Eq)]
    enum C {
        Fwd,
        Rev,
        Turn,
        Other,
    }
    let classes: Vec<C> = (a..b)
        .map(|i| {
            let (ds, dth) = odometry_totals(w, belief, i, i + 1);
            match class_of(ds, dth, belief.wheelbase, cfg.class_ratio) {
                LegKind::Straight if ds >= 0.0 => C::Fwd,
                LegKind::Straight => C::Rev,
                LegKind::SpotTurn => C::Turn,
                LegKind::Other => C::Other,
            }
        })
        .collect();
    let mut spans: Vec<(C, usize, usize)> = Vec::new();
    for (k, &c) in classes.iter().enumerate() {
        let i = a + k;
        match spans.last_mut() {
            Some(last) if last.0 == c => last.2 = i + 1,
            _ => spans.push((c, i, i + 1)),
        }
    }
    // Merge short spans into the previous one (or the next, for the first).
    let min_ns = (cfg.min_leg_s * 1e9) as i64;
    let dur = |s: &(C, usize, usize)| w.t_ns[s.2] - w.t_ns[s.1];
    let mut merged: Vec<(C, usize, usize)> = Vec::new();
    for s in spans {
        if let Some(last) = merged.last_mut() {
            if dur(&s) < min_ns {
                last.2 = s.2;
                continue;
            }
            if dur(last) < min_ns {
                *last = (s.0, last.1, s.2);
                continue;
            }
            if last.0 == s.0 {
                last.2 = s.2;
                continue;
            }
        }
        merged.push(s);
    }
    merged.into_iter().map(|(_, s, e)| (s, e)).collect()
}

/// Edge zone of a stop that belongs to the motion before or after it (gyro vibration), ns.
const EDGE_NS: i64 = 250_000_000;

/// Robust location and scale (median, 1.4826·MAD) of a sample.
fn location_scale(v: &[f64]) -> Option<(f64, f64)> {
    let m = median(&mut v.to_vec())?;
    let mut dev: Vec<f64> = v.iter().map(|x| (x - m).abs()).collect();
    let mad = median(&mut dev)?;
    Some((m, 1.4826 * mad))
}

/// Finds hand moves in the stops: the gyro (bias removed: the median rate over all stops)
/// integrates to more than `hand_turn_rad`, or the ground truth moves between the start and
/// the end of the stop by more than `hand_shift_m` and 6 standard errors.
pub fn find_hand_moves(stops: &[(i64, i64)], wit: Witnesses, cfg: &SegmentConfig) -> Vec<HandMove> {
    let gyro_ref = wit.gyro.and_then(|g| gyro_reference(g, stops));
    let floor = wit.truth.map(|t| truth_noise_floor(t, stops));
    let mut out = Vec::new();
    for &stop in stops {
        let (a, b) = stop;
        if b - a < 200_000_000 {
            continue;
        }
        let (mut turn, mut span) = match (wit.gyro, gyro_ref) {
            (Some(g), Some(reference)) => gyro_turn(g, stop, reference, cfg),
            _ => (None, None),
        };
        let mut shift = None;
        if let Some(t) = wit.truth {
            if let Some((t0, t1, d, dth)) = truth_jump(t, stop, floor.unwrap_or((0.0, 0.0)), cfg) {
                shift = Some(d);
                // The gyro times a turn well but does not see a shift without a turn (a
                // robot carried straight): the move spans whatever either witness saw.
                span = Some(match span {
                    Some((s0, s1)) => (s0.min(t0), s1.max(t1)),
                    None => (t0, t1),
                });
                turn.get_or_insert(dth);
            }
        }
        if let Some((s, e)) = span {
            // Margins: the operator's hands arrive before and leave after the motion.
            let m = 200_000_000;
            out.push(HandMove {
                start_ns: (s - m).max(a),
                end_ns: (e + m).min(b),
                stop,
                turn_rad: turn.unwrap_or(0.0),
                shift_m: shift.or_else(|| {
                    wit.truth
                        .and_then(|t| truth_jump_size(t, stop))
                        .map(|(d, _)| d)
                }),
            });
        }
    }
    out
}

/// Bins over which the gyro's turn is compared with what the wheels allow, ns.
const HANDLED_BIN_NS: i64 = 250_000_000;
/// The wheels allow a turn of at most this times their travel over the wheelbase …
const HANDLED_WHEEL_FACTOR: f64 = 1.5;
/// … plus this rate, rad/s (a hand turns a robot at 0.5–2 rad/s).
const HANDLED_RATE: f64 = 0.2;
/// Flagged bins closer than this are one stretch, and each stretch is widened by half of it
/// on either side (hands arrive before and leave after the turn), ns.
const HANDLED_JOIN_NS: i64 = 1_000_000_000;
/// When more than this share of the recording is flagged, the gyro does not follow the wheels
/// at all (a wrong axis, a unit, another robot): that is not handling, and nothing is flagged.
const HANDLED_MAX_SHARE: f64 = 0.2;

/// Stretches where the robot was handled — turned, lifted, carried — whether or not the
/// wheels were still: the gyro (bias removed) turns faster than the wheels allow, i.e. by
/// more than 1.5× their travel (|Δs_R| + |Δs_L| over the believed wheelbase, the turn of the
/// tightest spin they could make) plus 0.2 rad/s, and beyond 6 sd of the gyro's noise
/// (`noise_sd` per sample), over bins of 0.25 s; flagged bins within 1 s of each other
/// joined and widened by 0.5 s. A skid-steer's or a worn robot's wheels allow more turning
/// than the gyro sees, never less, so driving is not flagged; a gyro that exceeds them over
/// more than 20 % of the recording is not following these wheels at all and nothing is
/// flagged (the gyro method's fit refuses it). (start, end) ns, in order.
pub fn handled_stretches(
    w: &WheelTrack,
    g: &GyroTrack,
    belief: &WheelParams,
    bias: f64,
    noise_sd: f64,
) -> Vec<(i64, i64)> {
    let (Some(&w0), Some(&w1), Some(&g0), Some(&g1)) =
        (w.t_ns.first(), w.t_ns.last(), g.t_ns.first(), g.t_ns.last())
    else {
        return Vec::new();
    };
    let (t0, t1) = (w0.max(g0), w1.min(g1));
    if t1 - t0 < HANDLED_BIN_NS {
        return Vec::new();
    }
    let wheels_at = |t: i64| -> (f64, f64) {
        let i = lower_bound(&w.t_ns, t).clamp(1, w.t_ns.len() - 1);
        let (a, b) = (w.t_ns[i - 1], w.t_ns[i]);
        let f = if b > a {
            ((t - a) as f64 / (b - a) as f64).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (
            w.right_rad[i - 1] + f * (w.right_rad[i] - w.right_rad[i - 1]),
            w.left_rad[i - 1] + f * (w.left_rad[i] - w.left_rad[i - 1]),
        )
    };
    let bin_s = HANDLED_BIN_NS as f64 * 1e-9;
    let mut flagged: Vec<(i64, i64)> = Vec::new();
    let mut a = t0;
    while a + HANDLED_BIN_NS <= t1 {
        let b = a + HANDLED_BIN_NS;
        let (r0, l0) = wheels_at(a);
        let (r1, l1) = wheels_at(b);
        let travel = belief.r_right * (r1 - r0).abs() + belief.r_left * (l1 - l0).abs();
        let n = (lower_bound(&g.t_ns, b) - lower_bound(&g.t_ns, a)).max(1) as f64;
        let noise = 6.0 * noise_sd.max(0.0) * (bin_s * bin_s / n).sqrt();
        let allowed =
            HANDLED_WHEEL_FACTOR * travel / belief.wheelbase + (HANDLED_RATE * bin_s).max(noise);
        let turn = crate::signals::gyro::integrate(g, bias, a, b);
        if turn.abs() > allowed {
            match flagged.last_mut() {
                Some(last) if a - last.1 <= HANDLED_JOIN_NS => last.1 = b,
                _ => flagged.push((a, b)),
            }
        }
        a = b;
    }
    let share = flagged.iter().map(|f| f.1 - f.0).sum::<i64>() as f64 / (t1 - t0) as f64;
    if share > HANDLED_MAX_SHARE {
        return Vec::new();
    }
    let m = HANDLED_JOIN_NS / 2;
    let mut out: Vec<(i64, i64)> = Vec::new();
    for (a, b) in flagged {
        let (a, b) = ((a - m).max(t0), (b + m).min(t1));
        match out.last_mut() {
            Some(last) if a <= last.1 => last.1 = last.1.max(b),
            _ => out.push((a, b)),
        }
    }
    out
}

/// Gyro bias and noise (median, robust sd) from every stop sample (robust to the moves
/// themselves).
fn gyro_reference(g: &GyroTrack, stops: &[(i64, i64)]) -> Option<(f64, f64)> {
    let mut v = Vec::new();
    for &(a, b) in stops {
        let (i, j) = (lower_bound(&g.t_ns, a), lower_bound(&g.t_ns, b));
        v.extend_from_slice(&g.rate[i..j]);
    }
    location_scale(&v)
}

/// Ground-truth noise of the session (position, heading: medians over stops of at least
/// 1 s): a floor for a short stop's own noise estimate, which a few samples can make
/// absurdly small.
fn truth_noise_floor(t: &PoseTrack, stops: &[(i64, i64)]) -> (f64, f64) {
    let (mut ps, mut ts) = (Vec::new(), Vec::new());
    for &(a, b) in stops {
        if b - a >= 1_000_000_000 {
            if let Some(c) = cluster(t, a, b) {
                ps.push(c.pos_sd);
                ts.push(c.theta_sd);
            }
        }
    }
    (
        median(&mut ps).unwrap_or(0.0),
        median(&mut ts).unwrap_or(0.0),
    )
}

/// The gyro's turn during a stop beyond `hand_turn_rad` (bias removed) and the span of its
/// fast samples away from the stop's edges: (turn rad, span), each None when not seen.
fn gyro_turn(
    g: &GyroTrack,
    stop: (i64, i64),
    (bias, sd): (f64, f64),
    cfg: &SegmentConfig,
) -> (Option<f64>, Option<(i64, i64)>) {
    let (a, b) = stop;
    let (i, j) = (lower_bound(&g.t_ns, a), lower_bound(&g.t_ns, b));
    if j <= i + 1 {
        return (None, None);
    }
    let mut total = 0.0;
    let thr = (6.0 * sd).max(0.03);
    // The first and last 0.25 s of a stop carry the vibration of the motion that ends or
    // starts there: they count for the turn, not for the move's span.
    let (ea, eb) = (a + EDGE_NS, b - EDGE_NS);
    let (mut first, mut last) = (None, None);
    for k in i..j - 1 {
        let dt = (g.t_ns[k + 1] - g.t_ns[k]) as f64 * 1e-9;
        let r = g.rate[k] - bias;
        total += r * dt;
        if r.abs() > thr && g.t_ns[k] >= ea && g.t_ns[k] <= eb {
            first.get_or_insert(g.t_ns[k]);
            last = Some(g.t_ns[k + 1]);
        }
    }
    if total.abs() > cfg.hand_turn_rad {
        (Some(total), first.zip(last))
    } else {
        (None, None)
    }
}

/// Robust pose of ground truth in [a, b): medians of x, y and of the heading (about the
/// first sample), with robust scales.
#[derive(Clone, Copy, Debug)]
struct Cluster {
    x: f64,
    y: f64,
    theta: f64,
    pos_sd: f64,
    theta_sd: f64,
    n: usize,
}

fn cluster(t: &PoseTrack, a: i64, b: i64) -> Option<Cluster> {
    let (i, j) = (lower_bound(&t.t_ns, a), lower_bound(&t.t_ns, b));
    if j < i + 3 {
        return None;
    }
    let (mx, sx) = location_scale(&t.x[i..j])?;
    let (my, sy) = location_scale(&t.y[i..j])?;
    let r = t.yaw[i];
    let th: Vec<f64> = t.yaw[i..j].iter().map(|y| wrap_angle(y - r)).collect();
    let (mt, st) = location_scale(&th)?;
    Some(Cluster {
        x: mx,
        y: my,
        theta: wrap_angle(r + mt),
        pos_sd: (0.5 * (sx * sx + sy * sy)).sqrt(),
        theta_sd: st,
        n: j - i,
    })
}

/// Ground-truth displacement between the first and last second of a stop: (m, rad).
fn truth_jump_size(t: &PoseTrack, stop: (i64, i64)) -> Option<(f64, f64)> {
    let (a, b) = stop;
    let w = 1_000_000_000i64.min((b - a) / 3);
    let p = cluster(t, a, a + w)?;
    let q = cluster(t, b - w, b)?;
    Some(((q.x - p.x).hypot(q.y - p.y), wrap_angle(q.theta - p.theta)))
}

/// A ground-truth jump inside a stop: (move start, move end, shift m, turn rad), when the
/// pose at the end differs from the pose at the start beyond the noise.
fn truth_jump(
    t: &PoseTrack,
    stop: (i64, i64),
    floor: (f64, f64),
    cfg: &SegmentConfig,
) -> Option<(i64, i64, f64, f64)> {
    let (a, b) = stop;
    let jump = Jump::detect(t, stop, floor, cfg)?;
    let (s, e) = jump.band_exits(t, stop);
    let ext_ns = jump.extension_ns(s, e);
    Some(((s - ext_ns).max(a), (e + ext_ns).min(b), jump.d, jump.dth))
}

/// The poses at the start and the end of a stop that differ beyond the noise.
struct Jump {
    /// Poses of the stop's first and last second (or third), noise floored.
    p: Cluster,
    q: Cluster,
    /// Shift (m) and turn (rad) from `p` to `q`.
    d: f64,
    dth: f64,
    /// The shift, the turn is beyond the noise.
    shifted: bool,
    turned: bool,
}

impl Jump {
    /// The jump inside `stop`, if its end pose differs from its start pose beyond the noise
    /// (each pose's noise at least `floor`).
    fn detect(
        t: &PoseTrack,
        stop: (i64, i64),
        floor: (f64, f64),
        cfg: &SegmentConfig,
    ) -> Option<Jump> {
        let (a, b) = stop;
        let w = 1_000_000_000i64.min((b - a) / 3);
        let floored = |mut c: Cluster| {
            c.pos_sd = c.pos_sd.max(floor.0);
            c.theta_sd = c.theta_sd.max(floor.1);
            c
        };
        let p = floored(cluster(t, a, a + w)?);
        let q = floored(cluster(t, b - w, b)?);
        let d = (q.x - p.x).hypot(q.y - p.y);
        let dth = wrap_angle(q.theta - p.theta);
        let inv_n = (1.0 / p.n as f64 + 1.0 / q.n as f64).sqrt();
        let shifted = d > cfg.hand_shift_m && d > 6.0 * p.pos_sd.max(q.pos_sd) * inv_n;
        let turned = dth.abs() > 4.0 * cfg.hand_turn_rad
            && dth.abs() > 6.0 * p.theta_sd.max(q.theta_sd) * inv_n;
        (shifted || turned).then_some(Jump {
            p,
            q,
            d,
            dth,
            shifted,
            turned,
        })
    }

    /// The position band about `c`, m: 4 noise sd, not less than 2.5 sd, not more than half
    /// the move (a slow move, a robot carried at walking pace over a few seconds, leaves the
    /// noise band early).
    fn pos_thr(&self, c: &Cluster) -> f64 {
        (4.0 * c.pos_sd).min(0.5 * self.d).max(2.5 * c.pos_sd)
    }

    /// The heading band about `c`, rad (as [`Jump::pos_thr`]).
    fn th_thr(&self, c: &Cluster) -> f64 {
        (4.0 * c.theta_sd)
            .min(0.5 * self.dth.abs())
            .max(2.5 * c.theta_sd)
    }

    /// Whether sample `k` of `t` is within the band about `c` (in what moved).
    fn near(&self, t: &PoseTrack, k: usize, c: &Cluster) -> bool {
        let pos_ok = !self.shifted || (t.x[k] - c.x).hypot(t.y[k] - c.y) <= self.pos_thr(c);
        let th_ok = !self.turned || wrap_angle(t.yaw[k] - c.theta).abs() <= self.th_thr(c);
        pos_ok && th_ok
    }

    /// The move's (start, end) ns: from the last sample near the start pose before three
    /// consecutive samples away from it, to the first sample after which three are near the
    /// end pose.
    fn band_exits(&self, t: &PoseTrack, (a, b): (i64, i64)) -> (i64, i64) {
        let (i, j) = (lower_bound(&t.t_ns, a), lower_bound(&t.t_ns, b));
        let (p, q) = (&self.p, &self.q);
        let mut s = t.t_ns[i];
        for k in i..j.saturating_sub(2) {
            if !self.near(t, k, p) && !self.near(t, k + 1, p) && !self.near(t, k + 2, p) {
                s = t.t_ns[k];
                break;
            }
        }
        let mut e = t.t_ns[j - 1];
        for k in (i + 2..j).rev() {
            if !self.near(t, k, q) && !self.near(t, k - 1, q) && !self.near(t, k - 2, q) {
                e = t.t_ns[k];
                break;
            }
        }
        if e < s {
            std::mem::swap(&mut s, &mut e);
        }
        (s, e)
    }

    /// How much earlier and later (ns) the move began and ended than the samples left and
    /// entered the bands: the time the move's mean speed takes to cover a band.
    fn extension_ns(&self, s: i64, e: i64) -> i64 {
        let (p, q) = (&self.p, &self.q);
        let dur = (e - s) as f64 * 1e-9;
        let mut ext: f64 = 0.0;
        if dur > 0.0 {
            let thr = self.pos_thr(p).max(self.pos_thr(q));
            if self.shifted && self.d > 2.0 * thr {
                ext = ext.max(thr * dur / (self.d - 2.0 * thr));
            }
            let thr = self.th_thr(p).max(self.th_thr(q));
            if self.turned && self.dth.abs() > 2.0 * thr {
                ext = ext.max(thr * dur / (self.dth.abs() - 2.0 * thr));
            }
        }
        (ext.min(dur.max(1.0)) * 1e9) as i64
    }
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs())
}

/// What a run pattern matched at some leg: kind, number of legs, extra fields.
struct Match {
    kind: RunKind,
    n_legs: usize,
    sides: Option<usize>,
    side_m: Option<f64>,
    protocol: Option<Protocol>,
    hand: Vec<HandMove>,
    missing: Option<String>,
}

/// Groups legs into runs by their sequence and geometry.
fn group_runs(
    legs: &[Leg],
    block_of: &[usize],
    stops: &[(i64, i64)],
    hands: &[HandMove],
    cfg: &SegmentConfig,
) -> Vec<Run> {
    let g = Grouper::new(legs, block_of, stops, hands, cfg);
    let mut runs: Vec<Run> = Vec::new();
    let mut pending: Vec<usize> = Vec::new();
    let mut i = 0;
    while i < legs.len() {
        if g.in_transit(i) {
            // The whole transit block is one piece of other motion.
            let b = block_of[i];
            if pending.iter().any(|&k| block_of[k] != b) {
                g.flush(&mut pending, &mut runs);
            }
            while i < legs.len() && block_of[i] == b {
                pending.push(i);
                i += 1;
            }
            g.flush(&mut pending, &mut runs);
            continue;
        }
        let m = g
            .try_back_and_forth(i)
            .or_else(|| g.try_polygon(i))
            .or_else(|| g.try_straight(i));
        match m {
            Some(m) => {
                g.flush(&mut pending, &mut runs);
                let ix: Vec<usize> = (i..i + m.n_legs).collect();
                runs.push(g.make(&ix, Some(&m), None));
                i += m.n_legs;
            }
            None => {
                pending.push(i);
                if !g.joined(i) {
                    g.flush(&mut pending, &mut runs);
                }
                i += 1;
            }
        }
    }
    g.flush(&mut pending, &mut runs);
    mark_cut_short(&mut runs, cfg);
    runs
}

/// Lone straights much shorter than the session's lines are lines cut short.
fn mark_cut_short(runs: &mut [Run], cfg: &SegmentConfig) {
    let mut lines: Vec<f64> = runs
        .iter()
        .filter(|r| matches!(r.kind, RunKind::BackAndForth | RunKind::Straight))
        .filter_map(|r| r.side_m)
        .collect();
    if let Some(typical) = median(&mut lines) {
        for r in runs.iter_mut().filter(|r| r.kind == RunKind::Straight) {
            let l = r.side_m.unwrap_or(0.0);
            if l < cfg.cut_short_ratio * typical {
                r.kind = RunKind::Partial;
                r.missing = Some(format!(
                    "line cut short: {l:.2} m against the session's {typical:.2} m lines"
                ));
            }
        }
    }
}

/// The legs being grouped and what separates them: [`group_runs`]'s pattern matchers.
struct Grouper<'a> {
    legs: &'a [Leg],
    block_of: &'a [usize],
    stops: &'a [(i64, i64)],
    hands: &'a [HandMove],
    cfg: &'a SegmentConfig,
    /// Motion blocks with a curved leg: transits (joystick) as a whole.
    transit_block: std::collections::HashSet<usize>,
}

impl<'a> Grouper<'a> {
    fn new(
        legs: &'a [Leg],
        block_of: &'a [usize],
        stops: &'a [(i64, i64)],
        hands: &'a [HandMove],
        cfg: &'a SegmentConfig,
    ) -> Self {
        let transit_block = legs
            .iter()
            .zip(block_of)
            .filter(|(l, _)| l.kind == LegKind::Other)
            .map(|(_, &b)| b)
            .collect();
        Grouper {
            legs,
            block_of,
            stops,
            hands,
            cfg,
            transit_block,
        }
    }

    fn in_transit(&self, i: usize) -> bool {
        self.transit_block.contains(&self.block_of[i])
    }

    /// The stop between leg i and leg i + 1.
    fn stop_between(&self, i: usize) -> Option<(i64, i64)> {
        self.legs[i]
            .stop_after
            .filter(|s| Some(*s) == self.legs[i + 1].stop_before)
    }

    /// A hand move in the stop between leg i and leg i + 1.
    fn hand_between(&self, i: usize) -> Option<HandMove> {
        let s = self.stop_between(i)?;
        self.hands.iter().find(|h| h.stop == s).copied()
    }

    /// A break: legs i and i + 1 cannot be in one run (other than a back-and-forth hand turn).
    fn gap_forced(&self, i: usize) -> bool {
        match (self.cfg.run_gap_s, self.stop_between(i)) {
            (Some(g), Some(s)) => (s.1 - s.0) as f64 * 1e-9 >= g,
            _ => false,
        }
    }

    fn joined(&self, i: usize) -> bool {
        i + 1 < self.legs.len()
            && !self.in_transit(i)
            && !self.in_transit(i + 1)
            && self.hand_between(i).is_none()
            && !self.gap_forced(i)
    }

    fn is_line(&self, l: &Leg) -> bool {
        l.kind == LegKind::Straight && l.length_m.abs() >= self.cfg.min_line_m
    }

    /// Leg i starts a run: a line driven forward, outside a transit.
    fn starts_forward_line(&self, i: usize) -> bool {
        let l0 = &self.legs[i];
        self.is_line(l0) && l0.length_m > 0.0 && !self.in_transit(i)
    }

    /// A back-and-forth run (or one cut short) starting at leg i.
    fn try_back_and_forth(&self, i: usize) -> Option<Match> {
        if !self.starts_forward_line(i) {
            return None;
        }
        let legs = self.legs;
        let tol = self.cfg.angle_tol_rad;
        // Forth, spot turn of π, forth back.
        if self.joined(i) && i + 2 < legs.len() && self.joined(i + 1) {
            let (t, l2) = (&legs[i + 1], &legs[i + 2]);
            if t.kind == LegKind::SpotTurn
                && (t.turn_rad.abs() - PI).abs() < tol
                && l2.kind == LegKind::Straight
                && l2.length_m > 0.0
            {
                return self.back_and_forth(i, 3, l2.length_m, Protocol::TurnAround, vec![]);
            }
        }
        if i + 1 < legs.len() && !self.in_transit(i + 1) && !self.gap_forced(i) {
            let l2 = &legs[i + 1];
            // Forth, back in reverse.
            if self.hand_between(i).is_none() && l2.kind == LegKind::Straight && l2.length_m < 0.0 {
                return self.back_and_forth(i, 2, -l2.length_m, Protocol::Reverse, vec![]);
            }
            // Forth, turned by hand, forth back.
            if let Some(h) = self.hand_between(i) {
                if l2.kind == LegKind::Straight
                    && l2.length_m > 0.0
                    && (h.turn_rad.abs() - PI).abs() < tol
                {
                    return self.back_and_forth(i, 2, l2.length_m, Protocol::HandTurn, vec![h]);
                }
            }
        }
        None
    }

    /// The match of a back-and-forth run of `n_legs` from leg i, `l2` m back: complete when
    /// the lengths agree, partial when it came back short.
    fn back_and_forth(
        &self,
        i: usize,
        n_legs: usize,
        l2: f64,
        protocol: Protocol,
        hand: Vec<HandMove>,
    ) -> Option<Match> {
        let l1 = self.legs[i].length_m;
        if close(l1, l2, self.cfg.length_tol) {
            Some(Match {
                kind: RunKind::BackAndForth,
                n_legs,
                sides: None,
                side_m: Some(0.5 * (l1 + l2)),
                protocol: Some(protocol),
                hand,
                missing: None,
            })
        } else if l2 < l1 {
            Some(Match {
                kind: RunKind::Partial,
                n_legs,
                sides: None,
                side_m: Some(l1),
                protocol: Some(protocol),
                hand,
                missing: Some(format!("line cut short: back {l2:.2} m of {l1:.2} m forth")),
            })
        } else {
            None
        }
    }

    /// A polygon (or an aborted one) starting at leg i.
    fn try_polygon(&self, i: usize) -> Option<Match> {
        if !self.starts_forward_line(i) {
            return None;
        }
        if !self.joined(i) || self.legs[i + 1].kind != LegKind::SpotTurn {
            return None;
        }
        let t1 = self.legs[i + 1].turn_rad;
        let n = (TAU / t1.abs()).round() as usize;
        if !(3..=8).contains(&n) {
            return None;
        }
        let (sides, end) = self.walk_polygon(i, n, t1);
        if sides.len() < 2 {
            return None;
        }
        Some(polygon_match(&sides, n, t1 > 0.0, end - i + 1, self.cfg))
    }

    /// Walks S (T S)* from leg i as far as the pattern of an n-gon turning like `t1` goes (at
    /// most n sides): the side lengths and the index of the run's last leg.
    fn walk_polygon(&self, i: usize, n: usize, t1: f64) -> (Vec<f64>, usize) {
        let legs = self.legs;
        let want = TAU / n as f64;
        let turn_ok = |l: &Leg| {
            l.kind == LegKind::SpotTurn
                && l.turn_rad.signum() == t1.signum()
                && (l.turn_rad.abs() - want).abs() < self.cfg.angle_tol_rad
        };
        let mut sides = vec![legs[i].length_m];
        let mut k = i; // index of the last straight
        while sides.len() < n
            && k + 2 < legs.len()
            && self.joined(k)
            && self.joined(k + 1)
            && turn_ok(&legs[k + 1])
            && legs[k + 2].kind == LegKind::Straight
            && legs[k + 2].length_m > 0.0
        {
            sides.push(legs[k + 2].length_m);
            k += 2;
        }
        let mut end = k; // last leg of the run
        if k + 1 < legs.len() && self.joined(k) && turn_ok(&legs[k + 1]) {
            end = k + 1;
        }
        (sides, end)
    }

    /// A lone straight line with a stop at both ends, from leg i.
    fn try_straight(&self, i: usize) -> Option<Match> {
        let l0 = &self.legs[i];
        (self.is_line(l0)
            && !self.in_transit(i)
            && l0.stop_before.is_some()
            && l0.stop_after.is_some())
        .then(|| Match {
            kind: RunKind::Straight,
            n_legs: 1,
            sides: None,
            side_m: Some(l0.length_m.abs()),
            protocol: None,
            hand: vec![],
            missing: None,
        })
    }

    /// The run of legs `legs_ix`, as matched (or other motion, with the reason).
    fn make(&self, legs_ix: &[usize], m: Option<&Match>, reason: Option<String>) -> Run {
        let rl: Vec<Leg> = legs_ix.iter().map(|&k| self.legs[k].clone()).collect();
        let start = rl[0].start_ns;
        let end = rl.last().expect("non-empty").end_ns;
        let before = self
            .stops
            .iter()
            .rev()
            .find(|s| s.1 <= start)
            .copied()
            .unwrap_or((start, start));
        let after = self
            .stops
            .iter()
            .find(|s| s.0 >= end)
            .copied()
            .unwrap_or((end, end));
        Run {
            kind: m.map_or(RunKind::Other, |m| m.kind),
            sides: m.and_then(|m| m.sides),
            side_m: m.and_then(|m| m.side_m),
            protocol: m.and_then(|m| m.protocol),
            start_ns: start,
            end_ns: end,
            stop_before: before,
            stop_after: after,
            legs: rl,
            hand_moves: m.map(|m| m.hand.clone()).unwrap_or_default(),
            missing: m.and_then(|m| m.missing.clone()),
            reason,
        }
    }

    /// The pending legs (no pattern) as one run of other motion.
    fn flush(&self, pending: &mut Vec<usize>, runs: &mut Vec<Run>) {
        if pending.is_empty() {
            return;
        }
        let transit = pending.iter().any(|&k| self.in_transit(k));
        let reason = if transit {
            "curved motion without stops (joystick transit)".to_string()
        } else {
            let kinds: Vec<&str> = pending
                .iter()
                .map(|&k| match self.legs[k].kind {
                    LegKind::Straight if self.legs[k].length_m.abs() < self.cfg.min_line_m => {
                        "short straight"
                    }
                    LegKind::Straight => "straight",
                    LegKind::SpotTurn => "spot turn",
                    LegKind::Other => "curve",
                })
                .collect();
            format!("legs that form no test pattern: {}", kinds.join(", "))
        };
        runs.push(self.make(pending, None, Some(reason)));
        pending.clear();
    }
}

/// The match of a polygon walked to `sides` of an n-gon (`ccw` or not), `n_legs` long:
/// a square or polygon when every side was driven at one length, else partial.
fn polygon_match(sides: &[f64], n: usize, ccw: bool, n_legs: usize, cfg: &SegmentConfig) -> Match {
    let mean = sides.iter().sum::<f64>() / sides.len() as f64;
    let lens_ok = sides.iter().all(|l| close(*l, mean, cfg.length_tol));
    if sides.len() == n && lens_ok {
        let kind = match (n, ccw) {
            (4, true) => RunKind::SquareCcw,
            (4, false) => RunKind::SquareCw,
            (_, true) => RunKind::PolygonCcw,
            (_, false) => RunKind::PolygonCw,
        };
        return Match {
            kind,
            n_legs,
            sides: Some(n),
            side_m: Some(mean),
            protocol: None,
            hand: vec![],
            missing: None,
        };
    }
    let what = if n == 4 { "square" } else { "polygon" };
    Match {
        kind: RunKind::Partial,
        n_legs,
        sides: Some(n),
        side_m: Some(mean),
        protocol: None,
        hand: vec![],
        missing: Some(if lens_ok {
            format!(
                "{} {what} stopped after {} of {n} sides",
                if ccw { "CCW" } else { "CW" },
                sides.len()
            )
        } else {
            format!(
                "{what} sides differ by more than {:.0} %",
                cfg.length_tol * 100.0
            )
        }),
    }
}

#[cfg(test)]
mod handled_tests {
    use super::*;
    use crate::model::Geometry;

    /// 60 s: spot turns at ±0.5 rad/s for 4 s every 10 s (wheels and gyro agree), and from
    /// 47 s to 49 s the robot turned by hand at 1 rad/s (wheels still); the gyro × `scale`.
    fn tracks(scale: f64) -> (WheelTrack, GyroTrack, WheelParams) {
        let belief = WheelParams::nominal(&Geometry::PAPER);
        let spin = |t: f64| -> f64 {
            let s = t % 10.0;
            let sign = if (t / 10.0) as i64 % 2 == 0 {
                1.0
            } else {
                -1.0
            };
            if (2.0..6.0).contains(&s) {
                0.5 * sign
            } else {
                0.0
            }
        };
        let hand = |t: f64| if (47.0..49.0).contains(&t) { 1.0 } else { 0.0 };
        let (mut w, mut g) = (WheelTrack::default(), GyroTrack::default());
        let (mut th, dt) = (0.0, 0.01);
        for k in 0..6000 {
            let t = k as f64 * dt;
            if k % 2 == 0 {
                // A spot turn of rate ω: each wheel ±ω·b/2 over its radius.
                let phi = th * 0.5 * belief.wheelbase / belief.r_right;
                w.t_ns.push((t * 1e9) as i64);
                w.right_rad.push(phi);
                w.left_rad.push(-phi);
            }
            g.t_ns.push((t * 1e9) as i64);
            g.rate.push(scale * (spin(t) + hand(t)));
            th += spin(t) * dt;
        }
        (w, g, belief)
    }

    #[test]
    fn a_hand_turn_is_flagged_and_driving_is_not() {
        let (w, g, belief) = tracks(1.0);
        let h = handled_stretches(&w, &g, &belief, 0.0, 0.001);
        assert_eq!(h.len(), 1, "{h:?}");
        let (a, b) = (h[0].0 as f64 * 1e-9, h[0].1 as f64 * 1e-9);
        // The move's bins, widened by 0.5 s.
        assert!(
            (46.2..=47.0).contains(&a) && (49.0..=49.8).contains(&b),
            "{a}..{b}"
        );
        // A gyro 57× too large (degrees) exceeds the wheels in every turn: more than a fifth
        // of the recording, so it is not handling and nothing is flagged.
        let (w, g, belief) = tracks(57.3);
        assert!(handled_stretches(&w, &g, &belief, 0.0, 0.001).is_empty());
        // A gyro that sees less turning than the wheels (a skid-steer's slip) is not flagged
        // in the spot turns; the hand turn (0.6 rad/s here) still is.
        let (w, g, belief) = tracks(0.6);
        let h = handled_stretches(&w, &g, &belief, 0.0, 0.001);
        assert_eq!(h.len(), 1, "{h:?}");
        assert!(
            h[0].0 >= 46_000_000_000 && h[0].1 <= 50_000_000_000,
            "{h:?}"
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::execute::{Motion, NoiseConstants, Robot};
    use crate::model::path::{back_and_forth, polygon};
    use crate::model::{Direction, ErrorFactors, Geometry, Pose2, Segment};
    use rand::SeedableRng;

    /// Drives paths with stops between legs and runs and records the encoders at 50 Hz,
    /// quantised to 4096 ticks/rev, with ±1-tick rocking during long stops.
    fn record(runs: &[Vec<Segment>], leg_stop_s: f64, run_stop_s: f64) -> WheelTrack {
        let g = Geometry::PAPER;
        let robot = Robot {
            belief: WheelParams::nominal(&g),
            truth: WheelParams::from_factors(
                &g,
                ErrorFactors {
                    e_b: 0.98,
                    e_d: 0.992,
                },
            ),
            noise: NoiseConstants::equal(1.69e-6),
            motion: Motion::default(),
        };
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(7);
        let tick = TAU / 4096.0;
        let mut w = WheelTrack::default();
        let (mut t, mut l, mut r) = (0i64, 0.0f64, 0.0f64);
        let dt = 20_000_000i64;
        let push = |w: &mut WheelTrack, t: i64, l: f64, r: f64| {
            w.t_ns.push(t);
            w.left_rad.push((l / tick).round() * tick);
            w.right_rad.push((r / tick).round() * tick);
        };
        let stop = |w: &mut WheelTrack, t: &mut i64, l: f64, r: f64, secs: f64, rock: bool| {
            for k in 0..(secs * 50.0) as usize {
                *t += dt;
                let wob = if rock && k % 7 == 3 { tick } else { 0.0 };
                push(w, *t, l + wob, r);
            }
        };
        stop(&mut w, &mut t, l, r, run_stop_s, true);
        for path in runs {
            for seg in path {
                robot.drive(std::slice::from_ref(seg), Pose2::ORIGIN, &mut rng, |inc| {
                    l += inc.dphi_l;
                    r += inc.dphi_r;
                    t += dt;
                    push(&mut w, t, l, r);
                });
                stop(&mut w, &mut t, l, r, leg_stop_s, false);
            }
            stop(&mut w, &mut t, l, r, run_stop_s, true);
        }
        w
    }

    #[test]
    fn finds_squares_triangles_and_back_and_forth() {
        let runs = vec![
            back_and_forth(10.0, Protocol::TurnAround),
            back_and_forth(3.0, Protocol::Reverse),
            polygon(4, 4.0, Direction::Cw, true),
            polygon(4, 2.0, Direction::Ccw, true),
            polygon(3, 5.0, Direction::Ccw, false),
            vec![
                Segment::Straight { length_m: 1.0 },
                Segment::SpotTurn { angle_rad: 0.4 },
            ],
        ];
        let w = record(&runs, 1.5, 6.0);
        let belief = WheelParams::nominal(&Geometry::PAPER);
        let s = segment(&w, &belief, &SegmentConfig::default());
        let kinds: Vec<RunKind> = s.runs.iter().map(|r| r.kind).collect();
        assert_eq!(
            kinds,
            vec![
                RunKind::BackAndForth,
                RunKind::BackAndForth,
                RunKind::SquareCw,
                RunKind::SquareCcw,
                RunKind::PolygonCcw,
                // A 1 m straight among 10 m and 3 m lines is a line cut short; the lone 0.4
                // rad turn after it is no test.
                RunKind::Partial,
                RunKind::Other
            ]
        );
        assert!(s.runs[5].missing.as_deref().unwrap().contains("cut short"));
        assert!(s.runs[6].reason.is_some());
        assert_eq!(s.runs[0].protocol, Some(Protocol::TurnAround));
        assert_eq!(s.runs[1].protocol, Some(Protocol::Reverse));
        // Measured sizes (belief odometry with tick quantisation).
        assert!((s.runs[0].side_m.unwrap() - 10.0).abs() < 0.01);
        assert!((s.runs[1].side_m.unwrap() - 3.0).abs() < 0.01);
        assert!((s.runs[2].side_m.unwrap() - 4.0).abs() < 0.01);
        assert!((s.runs[3].side_m.unwrap() - 2.0).abs() < 0.01);
        assert_eq!(s.runs[4].sides, Some(3));
        assert_eq!(s.runs[2].legs.len(), 8);
        // Every run has a stop before and after it.
        for r in &s.runs[..5] {
            assert!(r.stop_before.1 <= r.start_ns && r.stop_after.0 >= r.end_ns);
            assert!(r.stop_before.1 - r.stop_before.0 > 3_000_000_000);
        }
    }

    #[test]
    fn a_slow_spot_turn_is_motion_and_a_short_stop_between_legs_stays_a_stop() {
        // 50 Hz, 4096 ticks/rev. Still with ±1-tick rocking; a spot turn at 0.02 rad/s (each
        // wheel 3.9 mm/s, below the 1 cm/s motion test) for 20 s; still; two straights at
        // 0.3 m/s with a 0.6 s stop between them; still.
        let g = Geometry::PAPER;
        let belief = WheelParams::nominal(&g);
        let tick = TAU / 4096.0;
        let spin = 0.02 * 0.5 * belief.wheelbase / belief.r_right;
        let fwd = 0.3 / belief.r_right;
        let rate = |t: f64| -> (f64, f64) {
            match t {
                t if (5.0..25.0).contains(&t) => (spin, -spin),
                t if (30.0..32.0).contains(&t) || (32.6..34.6).contains(&t) => (fwd, fwd),
                _ => (0.0, 0.0),
            }
        };
        let mut w = WheelTrack::default();
        let (mut r, mut l) = (0.0, 0.0);
        for k in 0..2000 {
            let t = k as f64 * 0.02;
            let (wr, wl) = rate(t);
            r += wr * 0.02;
            l += wl * 0.02;
            let wob = if wr == 0.0 && k % 7 == 3 { tick } else { 0.0 };
            w.t_ns.push(k * 20_000_000);
            w.right_rad.push((r / tick).round() * tick + wob);
            w.left_rad.push((l / tick).round() * tick);
        }
        let s = segment(&w, &belief, &SegmentConfig::default());
        let secs = |(a, b): (i64, i64)| (a as f64 * 1e-9, b as f64 * 1e-9);
        let stops: Vec<(f64, f64)> = s.stops.iter().map(|&x| secs(x)).collect();
        // No stop inside the turn: its edges are found to the wheels' last tick.
        for &(a, b) in &stops {
            assert!(
                b <= 5.1 || a >= 24.9,
                "a stop inside the slow turn: {stops:?}"
            );
        }
        let has = |lo: f64, hi: f64, len: f64| {
            stops
                .iter()
                .any(|&(a, b)| a >= lo && b <= hi && b - a >= len)
        };
        assert!(has(0.0, 5.5, 4.5), "{stops:?}");
        assert!(has(24.5, 30.1, 4.5), "{stops:?}");
        assert!(has(31.9, 32.7, 0.4), "the 0.6 s stop is lost: {stops:?}");
        assert!(has(34.5, 40.0, 5.0), "{stops:?}");
        // A spot turn at the motion test's threshold (each wheel 1 cm/s) is one motion, not a
        // flicker of short stops.
        let mut w = WheelTrack::default();
        let edge = 0.01 / belief.r_right;
        for k in 0..1500 {
            let t = k as f64 * 0.02;
            let turn = if (5.0..25.0).contains(&t) {
                t - 5.0
            } else if t >= 25.0 {
                20.0
            } else {
                0.0
            };
            w.t_ns.push(k * 20_000_000);
            w.right_rad.push((edge * turn / tick).round() * tick);
            w.left_rad.push((-edge * turn / tick).round() * tick);
        }
        let s = segment(&w, &belief, &SegmentConfig::default());
        let stops: Vec<(f64, f64)> = s.stops.iter().map(|&x| secs(x)).collect();
        assert_eq!(stops.len(), 2, "{stops:?}");
    }

    #[test]
    fn legs_without_stops_between_them_are_split_by_motion_class() {
        let runs = vec![polygon(4, 1.0, Direction::Ccw, true)];
        let w = record(&runs, 0.0, 5.0);
        let belief = WheelParams::nominal(&Geometry::PAPER);
        let s = segment(&w, &belief, &SegmentConfig::default());
        assert_eq!(s.runs.len(), 1);
        assert_eq!(s.runs[0].kind, RunKind::SquareCcw);
        assert_eq!(s.runs[0].legs.len(), 8);
    }

    #[test]
    fn patterns_not_pauses_group_the_runs() {
        // Runs with no pause between them and legs with long pauses: the pattern decides.
        let runs = vec![
            polygon(4, 2.0, Direction::Cw, true),
            polygon(4, 2.0, Direction::Ccw, true),
            back_and_forth(5.0, Protocol::TurnAround),
        ];
        let belief = WheelParams::nominal(&Geometry::PAPER);
        for (leg_stop, run_stop) in [(6.0, 0.5), (0.5, 0.5), (20.0, 2.0)] {
            let w = record(&runs, leg_stop, run_stop);
            let s = segment(&w, &belief, &SegmentConfig::default());
            let kinds: Vec<RunKind> = s.runs.iter().map(|r| r.kind).collect();
            assert_eq!(
                kinds,
                vec![RunKind::SquareCw, RunKind::SquareCcw, RunKind::BackAndForth],
                "leg stop {leg_stop} s, run stop {run_stop} s"
            );
        }
    }

    #[test]
    fn reverse_without_a_stop_is_split_and_partial_runs_are_named() {
        let mut sq = polygon(4, 3.0, Direction::Ccw, true);
        sq.truncate(3);
        let runs = vec![back_and_forth(4.0, Protocol::Reverse), sq];
        let belief = WheelParams::nominal(&Geometry::PAPER);
        let w = record(&runs, 0.0, 4.0);
        let s = segment(&w, &belief, &SegmentConfig::default());
        let kinds: Vec<RunKind> = s.runs.iter().map(|r| r.kind).collect();
        assert_eq!(kinds, vec![RunKind::BackAndForth, RunKind::Partial]);
        assert_eq!(s.runs[0].protocol, Some(Protocol::Reverse));
        assert_eq!(
            s.runs[1].missing.as_deref(),
            Some("CCW square stopped after 2 of 4 sides")
        );
    }

    #[test]
    fn curves_are_transits_not_runs() {
        let runs = vec![
            vec![
                Segment::Arc {
                    length_m: 1.5,
                    angle_rad: 1.2,
                },
                Segment::Straight { length_m: 2.0 },
                Segment::Arc {
                    length_m: 1.0,
                    angle_rad: -1.0,
                },
            ],
            polygon(3, 2.0, Direction::Ccw, false),
        ];
        let belief = WheelParams::nominal(&Geometry::PAPER);
        let w = record(&runs, 0.0, 3.0);
        let s = segment(&w, &belief, &SegmentConfig::default());
        let kinds: Vec<RunKind> = s.runs.iter().map(|r| r.kind).collect();
        assert_eq!(kinds, vec![RunKind::Other, RunKind::PolygonCcw]);
        assert!(s.runs[0].reason.as_deref().unwrap().contains("transit"));
    }

    #[test]
    fn empty_and_still_recordings_have_no_runs() {
        let belief = WheelParams::nominal(&Geometry::PAPER);
        assert!(
            segment(&WheelTrack::default(), &belief, &SegmentConfig::default())
                .runs
                .is_empty()
        );
        let w = record(&[], 0.0, 10.0);
        let s = segment(&w, &belief, &SegmentConfig::default());
        assert!(s.runs.is_empty());
        assert_eq!(s.stops.len(), 1);
    }
}
