//! Intervals for the trajectory method from a recording: wheel angles interpolated at the
//! reference sensor's stamps, the sensor's own displacement between two of its samples, stops
//! and hand moves left out. Pure.
//!
//! Construction: from reference sample i, the interval ends at the first sample j with
//! t_j − t_i ≥ `length_s`; the next interval starts at sample j + 1, so no sample is shared
//! and independent per-sample sensor noise gives independent intervals (sharing the end
//! sample would correlate neighbours by −½). An interval is skipped when a reference or wheel
//! gap inside it exceeds `max_gap_s`, when the wheels do not cover it, or when both wheels
//! turn less than `still_rad`.
//!
//! Still intervals in a row (not separated by a kept interval or a gap) form one *still
//! stretch*: a stop, or a hand move when the reference moved while the wheels did not (the
//! robot was carried, pushed or turned). The test is noise-aware, as the segmentation's
//! (`segment::find_hand_moves`): the robust reference poses
//! ([`super::truth::robust_pose`]) over the first and the last second of the stretch must
//! differ by more than `hand_move_m` (`hand_move_rad`) *and* by more than 6 standard errors
//! of that difference, the noise being the larger of the stretch's own robust scale and the
//! recording's noise floor (the median scale over its still stretches of at least 1 s). A
//! per-interval threshold alone calls every stop of a reference with a few cm of noise a hand
//! move.

use super::{PoseTrack, WheelTrack};
use crate::estimate::trajectory::Interval;
use crate::model::odometry::wrap_angle;
use crate::model::Pose2;

/// How intervals are cut.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IntervalOptions {
    /// Minimum interval duration, s.
    pub length_s: f64,
    /// Largest spacing between reference samples, or between wheel samples, inside an
    /// interval, s.
    pub max_gap_s: f64,
    /// Both wheels turning less than this (rad) make the interval a stop.
    pub still_rad: f64,
    /// Reference motion over a still-wheels interval beyond which it counts as a hand move.
    pub hand_move_m: f64,
    pub hand_move_rad: f64,
    /// The reference stamps are this late (the pose describes the robot at stamp − latency), s.
    pub latency_s: f64,
}

impl Default for IntervalOptions {
    fn default() -> Self {
        IntervalOptions {
            length_s: 0.5,
            max_gap_s: 0.5,
            still_rad: 0.01,
            hand_move_m: 0.01,
            hand_move_rad: 0.5f64.to_radians(),
            latency_s: 0.0,
        }
    }
}

/// Why a stretch of the reference was left out.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LeftOut {
    Stop,
    HandMove,
    Gap,
}

/// Built intervals with their time spans and what was left out.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct IntervalSet {
    pub intervals: Vec<Interval>,
    /// (start, end) of each interval on the wheel time base, ns.
    pub spans_ns: Vec<(i64, i64)>,
    /// Still stretches without (`stops`) and with (`hand_moves`) a move of the reference.
    pub stops: usize,
    pub hand_moves: usize,
    /// Skipped for a gap in the reference or the wheels, or for lying outside the wheel data.
    pub gaps: usize,
    /// (start, end, why) of every stretch left out, on the wheel time base, ns, in time order:
    /// one entry per still stretch (a stop or a hand move) and per gap.
    pub left_out: Vec<(i64, i64, LeftOut)>,
}

impl IntervalSet {
    /// Starts (ns) of the chains of kept intervals that the wheel odometry cannot bridge:
    /// the first interval and the first one after every hand move or gap (stops do not
    /// break a chain: the wheels are still).
    pub fn chain_starts_ns(&self) -> Vec<i64> {
        let mut out = Vec::new();
        let mut k = 0;
        let mut broken = true;
        for &(a, _) in &self.spans_ns {
            while k < self.left_out.len() && self.left_out[k].0 < a {
                broken |= self.left_out[k].2 != LeftOut::Stop;
                k += 1;
            }
            if broken {
                out.push(a);
                broken = false;
            }
        }
        out
    }

    /// (start, end) of every still stretch classified as a hand move, ns.
    pub fn hand_move_spans_ns(&self) -> Vec<(i64, i64)> {
        self.left_out
            .iter()
            .filter(|l| l.2 == LeftOut::HandMove)
            .map(|l| (l.0, l.1))
            .collect()
    }
}

/// Linear interpolation of the wheel angles at `t`, None outside the track or over a gap.
pub fn wheels_at(w: &WheelTrack, t: i64, max_gap_ns: i64) -> Option<(f64, f64)> {
    let n = w.t_ns.len();
    if n == 0 || t < w.t_ns[0] || t > w.t_ns[n - 1] {
        return None;
    }
    let k = w.t_ns.partition_point(|&x| x <= t);
    if k == n {
        return Some((w.left_rad[n - 1], w.right_rad[n - 1]));
    }
    let (a, b) = (k - 1, k);
    let (ta, tb) = (w.t_ns[a], w.t_ns[b]);
    if tb - ta > max_gap_ns {
        return None;
    }
    let f = if tb == ta {
        0.0
    } else {
        (t - ta) as f64 / (tb - ta) as f64
    };
    Some((
        w.left_rad[a] + f * (w.left_rad[b] - w.left_rad[a]),
        w.right_rad[a] + f * (w.right_rad[b] - w.right_rad[a]),
    ))
}

fn wheel_gap_between(w: &WheelTrack, a: i64, b: i64, max_gap_ns: i64) -> bool {
    let i0 = w.t_ns.partition_point(|&x| x < a).saturating_sub(1);
    let i1 = w.t_ns.partition_point(|&x| x <= b).min(w.t_ns.len());
    w.t_ns[i0..i1].windows(2).any(|p| p[1] - p[0] > max_gap_ns)
}

/// Cuts `reference` (sorted by time) into intervals against `wheels`.
pub fn build(wheels: &WheelTrack, reference: &PoseTrack, o: &IntervalOptions) -> IntervalSet {
    let mut out = IntervalSet::default();
    let c = Cutter {
        wheels,
        reference,
        o,
        lat: (o.latency_s * 1e9).round() as i64,
        len_ns: (o.length_s * 1e9).round() as i64,
        gap_ns: (o.max_gap_s * 1e9).round() as i64,
    };
    // Still stretches, classified once all are known (the noise floor needs them all).
    let mut still: Vec<Still> = Vec::new();
    let close = |v: &mut Vec<Still>| {
        if let Some(st) = v.last_mut() {
            st.open = false;
        }
    };
    let mut i = 0;
    while i + 1 < reference.t_ns.len() {
        let Some((j, gap)) = c.span_end(i) else {
            break;
        };
        let (ta, tb) = (c.t(i), c.t(j));
        match c.piece(i, j, gap) {
            Piece::Gap { next } => {
                close(&mut still);
                out.gaps += 1;
                out.left_out.push((ta, tb, LeftOut::Gap));
                i = next;
            }
            Piece::Still => {
                match still.last_mut() {
                    Some(st) if st.open => st.end = tb,
                    _ => still.push(Still {
                        start: ta,
                        end: tb,
                        open: true,
                        at: out.left_out.len(),
                    }),
                }
                i = j + 1;
            }
            Piece::Moving(iv) => {
                close(&mut still);
                out.intervals.push(iv);
                out.spans_ns.push((ta, tb));
                i = j + 1;
            }
        }
    }
    classify_still(&mut out, &still, reference, c.lat, o);
    out
}

/// What the reference between two samples is.
enum Piece {
    /// A gap in the reference or the wheels; the cutting goes on at sample `next`.
    Gap { next: usize },
    /// The wheels stood still.
    Still,
    /// An interval of motion.
    Moving(Interval),
}

/// The tracks and settings [`build`] cuts with (times in ns).
struct Cutter<'a> {
    wheels: &'a WheelTrack,
    reference: &'a PoseTrack,
    o: &'a IntervalOptions,
    /// Reference latency, interval length and largest gap.
    lat: i64,
    len_ns: i64,
    gap_ns: i64,
}

impl Cutter<'_> {
    /// Time of reference sample `k` on the wheel time base.
    fn t(&self, k: usize) -> i64 {
        self.reference.t_ns[k] - self.lat
    }

    /// The sample ending the interval that starts at sample `i` (the first one at least
    /// the interval length later, or the one after a gap) and whether a gap ended it; None
    /// at the end of the reference.
    fn span_end(&self, i: usize) -> Option<(usize, bool)> {
        let m = self.reference.t_ns.len();
        let mut j = i + 1;
        let mut gap = false;
        while j < m && self.t(j) - self.t(i) < self.len_ns {
            if self.t(j) - self.t(j - 1) > self.gap_ns {
                gap = true;
                break;
            }
            j += 1;
        }
        (j < m).then_some((j, gap))
    }

    /// What the reference from sample `i` to sample `j` is (`gap`: a gap ended it).
    fn piece(&self, i: usize, j: usize, gap: bool) -> Piece {
        let (wheels, gap_ns) = (self.wheels, self.gap_ns);
        if gap || self.t(j) - self.t(j - 1) > gap_ns {
            return Piece::Gap { next: j };
        }
        let (ta, tb) = (self.t(i), self.t(j));
        let (Some(wa), Some(wb)) = (wheels_at(wheels, ta, gap_ns), wheels_at(wheels, tb, gap_ns))
        else {
            return Piece::Gap { next: j + 1 };
        };
        if wheel_gap_between(wheels, ta, tb, gap_ns) {
            return Piece::Gap { next: j + 1 };
        }
        let r = self.reference;
        let pose = |k: usize| Pose2::new(r.x[k], r.y[k], r.yaw[k]);
        let rel = pose(j).relative_to(&pose(i));
        let sm = [rel.x, rel.y, wrap_angle(rel.theta)];
        let (dl, dr) = (wb.0 - wa.0, wb.1 - wa.1);
        if dl.abs() < self.o.still_rad && dr.abs() < self.o.still_rad {
            return Piece::Still;
        }
        let dt = (tb - ta) as f64 * 1e-9;
        Piece::Moving(Interval {
            t: dt,
            phi_l: dl / dt,
            phi_r: dr / dt,
            sm,
        })
    }
}

/// A run of still intervals, [start, end] on the wheel time base; `at`: where its entry goes
/// in `left_out` (gaps are pushed as they come).
#[derive(Clone, Copy, Debug)]
struct Still {
    start: i64,
    end: i64,
    open: bool,
    at: usize,
}

/// Robust scale of the reference in [a, b) (wheel time base): (per-axis position sd m,
/// heading sd rad, samples), from [`super::truth::robust_pose`].
fn still_noise(reference: &PoseTrack, lat: i64, a: i64, b: i64) -> Option<(f64, f64, usize)> {
    let p = super::truth::robust_pose(reference, a + lat, b + lat, 2)?;
    let n = p.samples as f64;
    Some((
        (0.5 * n * (p.var_mean[0] + p.var_mean[1])).sqrt(),
        (n * p.var_mean[2]).sqrt(),
        p.samples,
    ))
}

/// Classifies the still stretches as stops or hand moves (see the module notes) and inserts
/// them into `out.left_out` in time order.
fn classify_still(
    out: &mut IntervalSet,
    still: &[Still],
    reference: &PoseTrack,
    lat: i64,
    o: &IntervalOptions,
) {
    const SECOND: i64 = 1_000_000_000;
    // The recording's noise floor: the median robust scale over still stretches ≥ 1 s.
    let (mut ps, mut ts) = (Vec::new(), Vec::new());
    for st in still.iter().filter(|st| st.end - st.start >= SECOND) {
        if let Some((p, t, _)) = still_noise(reference, lat, st.start, st.end) {
            ps.push(p);
            ts.push(t);
        }
    }
    let floor_p = super::truth::median(&mut ps).unwrap_or(0.0);
    let floor_t = super::truth::median(&mut ts).unwrap_or(0.0);
    let mut entries: Vec<(usize, (i64, i64, LeftOut))> = Vec::new();
    for st in still {
        let w = SECOND.min((st.end - st.start) / 3).max(1);
        let ends = (
            super::truth::robust_pose(reference, st.start + lat, st.start + w + lat, 1),
            super::truth::robust_pose(reference, st.end - w + lat, st.end + lat + 1, 1),
        );
        let moved = match ends {
            (Some(p), Some(q)) => {
                let (np, nq) = (p.samples as f64, q.samples as f64);
                let sd_p = |v: &super::truth::StopPose, n: f64| {
                    (0.5 * n * (v.var_mean[0] + v.var_mean[1])).sqrt()
                };
                let sp = sd_p(&p, np).max(sd_p(&q, nq)).max(floor_p);
                let sth = (np * p.var_mean[2])
                    .sqrt()
                    .max((nq * q.var_mean[2]).sqrt())
                    .max(floor_t);
                let inv_n = (1.0 / np + 1.0 / nq).sqrt();
                let d = (q.pose.x - p.pose.x).hypot(q.pose.y - p.pose.y);
                let dth = wrap_angle(q.pose.theta - p.pose.theta).abs();
                (d > o.hand_move_m && d > 6.0 * sp * inv_n)
                    || (dth > o.hand_move_rad && dth > 6.0 * sth * inv_n)
            }
            _ => false,
        };
        let why = if moved {
            out.hand_moves += 1;
            LeftOut::HandMove
        } else {
            out.stops += 1;
            LeftOut::Stop
        };
        entries.push((st.at, (st.start, st.end, why)));
    }
    // Insert in time order among the gaps (`at` counts the gaps pushed before the stretch).
    for (k, (at, e)) in entries.into_iter().enumerate() {
        out.left_out.insert(at + k, e);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn track(ts: &[i64], l: &[f64], r: &[f64]) -> WheelTrack {
        WheelTrack {
            t_ns: ts.to_vec(),
            left_rad: l.to_vec(),
            right_rad: r.to_vec(),
        }
    }

    #[test]
    fn interpolation_by_hand() {
        let w = track(&[0, 100, 200], &[0.0, 1.0, 3.0], &[0.0, -1.0, -1.0]);
        assert_eq!(wheels_at(&w, 50, 1000), Some((0.5, -0.5)));
        assert_eq!(wheels_at(&w, 150, 1000), Some((2.0, -1.0)));
        assert_eq!(wheels_at(&w, 200, 1000), Some((3.0, -1.0)));
        assert_eq!(wheels_at(&w, 201, 1000), None);
        assert_eq!(wheels_at(&w, 150, 50), None);
    }

    #[test]
    fn intervals_stops_hand_moves_and_gaps() {
        // Wheels: 10 ms samples over 10 s; both wheels turn at 1 rad/s for t < 4 s, still
        // from 4 s on.
        let ts: Vec<i64> = (0..=1000).map(|k| k * 10_000_000).collect();
        let ang: Vec<f64> = ts.iter().map(|&t| (t as f64 * 1e-9).min(4.0)).collect();
        let w = track(&ts, &ang, &ang);
        // Reference at 10 Hz: moves along x at 0.1 m/s until 4 s; still until 6 s; moved by
        // hand from 6 s to 7 s (wheels still); a sample gap 8.0–8.9 s.
        let mut r = PoseTrack::default();
        for k in 0..=100 {
            let tk = k as f64 * 0.1;
            if tk > 8.05 && tk < 8.85 {
                continue;
            }
            let x = 0.1 * tk.min(4.0) + 0.2 * (tk - 6.0).clamp(0.0, 1.0);
            r.t_ns.push((tk * 1e9).round() as i64);
            r.x.push(x);
            r.y.push(0.0);
            r.yaw.push(0.0);
        }
        let o = IntervalOptions::default();
        let s = build(&w, &r, &o);
        // Moving: samples 0..=40 → intervals [0,5], [6,11], [12,17], [18,23], [24,29],
        // [30,35], [36,41] (the last one ends after the stop begins but the wheels moved).
        let moving: Vec<&Interval> = s.intervals.iter().collect();
        assert_eq!(moving.len(), 7, "{:?}", s);
        let i0 = moving[0];
        assert!((i0.t - 0.5).abs() < 1e-12);
        assert!((i0.phi_l - 1.0).abs() < 1e-9 && (i0.phi_r - 1.0).abs() < 1e-9);
        assert!((i0.sm[0] - 0.05).abs() < 1e-12 && i0.sm[1] == 0.0);
        assert_eq!(s.spans_ns[1], (600_000_000, 1_100_000_000));
        // 4.2–7.7 s: one still stretch in which the reference moves 0.2 m (a hand move);
        // 7.8–8.9: the gap; 8.9–10.0: a still stretch without motion (a stop).
        assert_eq!((s.stops, s.hand_moves, s.gaps), (1, 1, 1), "{s:?}");
        let ms = 1_000_000;
        assert_eq!(
            s.left_out,
            vec![
                (4200 * ms, 7700 * ms, LeftOut::HandMove),
                (7800 * ms, 8900 * ms, LeftOut::Gap),
                (8900 * ms, 10_000 * ms, LeftOut::Stop),
            ]
        );
        assert_eq!(s.hand_move_spans_ns(), vec![(4200 * ms, 7700 * ms)]);
        // The odometry restarts after the hand move only (nothing is kept after it here).
        assert_eq!(s.chain_starts_ns(), vec![0]);
    }

    #[test]
    fn rotated_reference_gives_displacement_in_its_own_frame() {
        let ts: Vec<i64> = (0..=100).map(|k| k * 10_000_000).collect();
        let ang: Vec<f64> = ts.iter().map(|&t| t as f64 * 1e-9).collect();
        let w = track(&ts, &ang, &ang);
        // Sensor facing +y in the world while moving along +x: displacement (0, −d) in its frame.
        let mut r = PoseTrack::default();
        for k in 0..=10 {
            r.t_ns.push(k * 100_000_000);
            r.x.push(0.1 * k as f64 * 0.1);
            r.y.push(0.0);
            r.yaw.push(std::f64::consts::FRAC_PI_2);
        }
        let s = build(&w, &r, &IntervalOptions::default());
        assert!(!s.intervals.is_empty());
        let sm = s.intervals[0].sm;
        assert!(
            sm[0].abs() < 1e-12 && (sm[1] + 0.05).abs() < 1e-12,
            "{sm:?}"
        );
    }
}
