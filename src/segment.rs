//! Segmentation of a recording into stops, legs and runs from the wheel encoders.
//!
//! 1. *Motion*: a sample interval is moving when, over a window centred on it, either wheel
//!    moves faster than `min_speed_mps` (net displacement, so ±1-tick rocking at a stop is
//!    not motion).
//! 2. *Legs*: each interval of motion is classed straight / spot turn / other from the
//!    belief odometry (Δs against the wheel-arc of the heading change Δθ·b/2); runs of one
//!    class shorter than `min_leg_s` are merged into their neighbours; a leg's kind is then
//!    decided from its totals.
//! 3. *Runs*: legs separated by stops shorter than `run_gap_s` form a run; a run is a closed
//!    polygon (N straight legs of similar length, turns of 2π/N all in one sense), a straight
//!    back-and-forth (forward, spot turn of π, forward; or forward then reverse), or other.
//!
//! Side lengths and turn angles are measured (belief odometry), never assumed.

use crate::model::{Protocol, WheelParams};
use crate::signals::{lower_bound, WheelTrack};
use serde::Serialize;
use std::f64::consts::{PI, TAU};

/// Thresholds of the segmentation; defaults suit indoor robots at 0.1–1 m/s.
#[derive(Clone, Debug, PartialEq)]
pub struct SegmentConfig {
    /// Window for the motion test, s.
    pub window_s: f64,
    /// Wheel speed above which the robot moves, m/s.
    pub min_speed_mps: f64,
    /// Class runs shorter than this are merged into neighbours, s.
    pub min_leg_s: f64,
    /// A stop at least this long separates runs, s.
    pub run_gap_s: f64,
    /// |Δθ·b/2| / |Δs| below this: straight; |Δs| / |Δθ·b/2| below this: spot turn.
    pub class_ratio: f64,
    /// Relative tolerance on equal leg lengths in a polygon or back-and-forth run.
    pub length_tol: f64,
    /// Tolerance on turn angles, rad.
    pub angle_tol_rad: f64,
    /// Legs shorter than this and turning less than `ignore_turn_rad` are ignored (creep).
    pub ignore_length_m: f64,
    pub ignore_turn_rad: f64,
}

impl Default for SegmentConfig {
    fn default() -> Self {
        SegmentConfig {
            window_s: 0.4,
            min_speed_mps: 0.01,
            min_leg_s: 0.3,
            run_gap_s: 3.0,
            class_ratio: 0.25,
            length_tol: 0.15,
            angle_tol_rad: 0.35,
            ignore_length_m: 0.03,
            ignore_turn_rad: 0.05,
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
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RunKind {
    SquareCw,
    SquareCcw,
    PolygonCw,
    PolygonCcw,
    BackAndForth,
    Other,
}

impl RunKind {
    pub fn is_closed_polygon(self) -> bool {
        matches!(
            self,
            RunKind::SquareCw | RunKind::SquareCcw | RunKind::PolygonCw | RunKind::PolygonCcw
        )
    }
    pub fn is_ccw(self) -> bool {
        matches!(self, RunKind::SquareCcw | RunKind::PolygonCcw)
    }
    pub fn label(self) -> &'static str {
        match self {
            RunKind::SquareCw => "square_cw",
            RunKind::SquareCcw => "square_ccw",
            RunKind::PolygonCw => "polygon_cw",
            RunKind::PolygonCcw => "polygon_ccw",
            RunKind::BackAndForth => "back_and_forth",
            RunKind::Other => "other",
        }
    }
}

/// A run between long stops.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Run {
    pub kind: RunKind,
    /// Number of sides of a polygon run.
    pub sides: Option<usize>,
    /// Mean measured side (polygon) or line length (back-and-forth), m.
    pub side_m: Option<f64>,
    pub protocol: Option<Protocol>,
    pub start_ns: i64,
    pub end_ns: i64,
    /// The stop before and after the run: (start_ns, end_ns).
    pub stop_before: (i64, i64),
    pub stop_after: (i64, i64),
    pub legs: Vec<Leg>,
}

/// Stops and runs of a recording.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Segmentation {
    /// Every standstill interval (start_ns, end_ns), in order.
    pub stops: Vec<(i64, i64)>,
    pub runs: Vec<Run>,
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

/// Splits the recording into stops and runs.
pub fn segment(w: &WheelTrack, belief: &WheelParams, cfg: &SegmentConfig) -> Segmentation {
    let moving = motion_flags(w, belief, cfg);
    if moving.is_empty() {
        return Segmentation::default();
    }
    // Motion blocks as interval ranges [a, b) (interval i spans samples i..i+1).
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
    let last = *w.t_ns.last().unwrap();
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

    // Legs within each motion block.
    let mut legs: Vec<Leg> = Vec::new();
    for &(a, b) in &blocks {
        for (s, e) in class_spans(w, belief, cfg, a, b) {
            let (ds, dth) = odometry_totals(w, belief, s, e);
            if ds.abs() < cfg.ignore_length_m && dth.abs() < cfg.ignore_turn_rad {
                continue;
            }
            legs.push(Leg {
                kind: class_of(ds, dth, belief.wheelbase, cfg.class_ratio),
                start_ns: w.t_ns[s],
                end_ns: w.t_ns[e],
                i0: s,
                i1: e,
                length_m: ds,
                turn_rad: dth,
            });
        }
    }

    // Runs: legs separated by stops shorter than run_gap_s.
    let gap = (cfg.run_gap_s * 1e9) as i64;
    let mut runs = Vec::new();
    let mut k = 0;
    while k < legs.len() {
        let mut j = k + 1;
        while j < legs.len() && legs[j].start_ns - legs[j - 1].end_ns < gap {
            j += 1;
        }
        let run_legs = legs[k..j].to_vec();
        let start = run_legs[0].start_ns;
        let end = run_legs.last().unwrap().end_ns;
        let before = stops
            .iter()
            .rev()
            .find(|s| s.1 <= start)
            .copied()
            .unwrap_or((start, start));
        let after = stops
            .iter()
            .find(|s| s.0 >= end)
            .copied()
            .unwrap_or((end, end));
        let (kind, sides, side_m, protocol) = classify(&run_legs, cfg);
        runs.push(Run {
            kind,
            sides,
            side_m,
            protocol,
            start_ns: start,
            end_ns: end,
            stop_before: before,
            stop_after: after,
            legs: run_legs,
        });
        k = j;
    }
    Segmentation { stops, runs }
}

/// Sample spans (s, e) of constant motion class inside motion block [a, b) of intervals.
fn class_spans(
    w: &WheelTrack,
    belief: &WheelParams,
    cfg: &SegmentConfig,
    a: usize,
    b: usize,
) -> Vec<(usize, usize)> {
    // Per-interval class.
    let classes: Vec<LegKind> = (a..b)
        .map(|i| {
            let (ds, dth) = odometry_totals(w, belief, i, i + 1);
            class_of(ds, dth, belief.wheelbase, cfg.class_ratio)
        })
        .collect();
    // Runs of equal class, as (class, first interval, last interval + 1).
    let mut spans: Vec<(LegKind, usize, usize)> = Vec::new();
    for (k, &c) in classes.iter().enumerate() {
        let i = a + k;
        match spans.last_mut() {
            Some(last) if last.0 == c => last.2 = i + 1,
            _ => spans.push((c, i, i + 1)),
        }
    }
    // Merge short spans into the previous one (or the next, for the first).
    let min_ns = (cfg.min_leg_s * 1e9) as i64;
    let dur = |s: &(LegKind, usize, usize)| w.t_ns[s.2] - w.t_ns[s.1];
    let mut merged: Vec<(LegKind, usize, usize)> = Vec::new();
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

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs())
}

/// Classifies a run from its legs.
pub fn classify(
    legs: &[Leg],
    cfg: &SegmentConfig,
) -> (RunKind, Option<usize>, Option<f64>, Option<Protocol>) {
    use LegKind::*;
    let other = (RunKind::Other, None, None, None);
    if legs.iter().any(|l| l.kind == Other) {
        return other;
    }
    let kinds: Vec<LegKind> = legs.iter().map(|l| l.kind).collect();
    // Back-and-forth, turn-around protocol: S T(π) S, both forward.
    if kinds == [Straight, SpotTurn, Straight] {
        let (l1, l2) = (legs[0].length_m, legs[2].length_m);
        if l1 > 0.0
            && l2 > 0.0
            && close(l1, l2, cfg.length_tol)
            && (legs[1].turn_rad.abs() - PI).abs() < cfg.angle_tol_rad
        {
            return (
                RunKind::BackAndForth,
                None,
                Some(0.5 * (l1 + l2)),
                Some(Protocol::TurnAround),
            );
        }
    }
    // Back-and-forth, reverse protocol: S(+L) S(−L).
    if kinds == [Straight, Straight] {
        let (l1, l2) = (legs[0].length_m, legs[1].length_m);
        if l1 > 0.0 && l2 < 0.0 && close(l1, -l2, cfg.length_tol) {
            return (
                RunKind::BackAndForth,
                None,
                Some(0.5 * (l1 - l2)),
                Some(Protocol::Reverse),
            );
        }
    }
    // Closed polygon: S (T S)* [T], N ≥ 3 straights, turns of 2π/N of one sign.
    let n = kinds.iter().filter(|k| **k == Straight).count();
    let alternating = kinds
        .iter()
        .enumerate()
        .all(|(i, k)| (i % 2 == 0) == (*k == Straight));
    let turns: Vec<f64> = legs
        .iter()
        .filter(|l| l.kind == SpotTurn)
        .map(|l| l.turn_rad)
        .collect();
    if n >= 3 && alternating && (turns.len() == n || turns.len() + 1 == n) {
        let want = TAU / n as f64;
        let same_sign = turns.iter().all(|t| t.signum() == turns[0].signum());
        let angles_ok = turns
            .iter()
            .all(|t| (t.abs() - want).abs() < cfg.angle_tol_rad);
        let lens: Vec<f64> = legs
            .iter()
            .filter(|l| l.kind == Straight)
            .map(|l| l.length_m)
            .collect();
        let mean = lens.iter().sum::<f64>() / n as f64;
        let lens_ok = mean > 0.0 && lens.iter().all(|l| close(*l, mean, cfg.length_tol));
        if same_sign && angles_ok && lens_ok {
            let ccw = turns[0] > 0.0;
            let kind = match (n, ccw) {
                (4, true) => RunKind::SquareCcw,
                (4, false) => RunKind::SquareCw,
                (_, true) => RunKind::PolygonCcw,
                (_, false) => RunKind::PolygonCw,
            };
            return (kind, Some(n), Some(mean), None);
        }
    }
    other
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
                RunKind::Other
            ]
        );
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
        for r in &s.runs {
            assert!(r.stop_before.1 <= r.start_ns && r.stop_after.0 >= r.end_ns);
            assert!(r.stop_before.1 - r.stop_before.0 > 3_000_000_000);
        }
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
