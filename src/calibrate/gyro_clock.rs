//! The IMU's clock against the encoders', decided once, at extraction: estimated from the
//! yaw rates both saw (the gyro's integrated heading against the wheels' dead reckoning,
//! [`crate::signals::clock::estimate_offset`] with the yaw rates only, ±0.3 s), and the
//! gyro's stamps moved onto the encoders' clock when the offset is clearly there (its 95 %
//! interval excludes 0 and it is at least 1 ms). Every later step (segmentation, the gyro
//! bias, the heading method's turns, the gyro scale check, the gyro method, the GPS heading,
//! the scene) reads the corrected rates. Reported in `clock_offsets` (`sensor: "gyro"`).
//!
//! What it measures is the IMU's effective time: header stamps late or early against the
//! encoders', and an IMU's filter delay (a rate averaged over its sample period and stamped at
//! the period's end is half a period late).
//!
//! Only the stretches where the robot turned carry the timing: the interval comes from the
//! blocks whose yaw rate varies by at least [`MIN_BLOCK_TURN_RADPS`]; with fewer than three
//! such blocks, or an optimum at the edge of the search, there is no interval and nothing is
//! corrected. The gyro's bias need not be removed first: a Pearson correlation ignores a
//! constant added to the gyro's rate.

use super::extract::ClockOffset;
use crate::model::WheelParams;
use crate::signals::clock::{
    dead_reckon, estimate_offset, OffsetError, OffsetEstimate, OffsetOptions,
};
use crate::signals::{GyroTrack, PoseTrack, WheelTrack};

/// Offsets searched: ±this, s.
pub const MAX_LAG_S: f64 = 0.3;

/// Smallest offset corrected, s.
pub const MIN_CORRECTION_S: f64 = 0.001;

/// A block counts towards the interval when the sd of its yaw rate (over ±0.1 s) is at least
/// this, rad/s: turns of a few tenths of a rad/s starting and stopping (spot turns, curves
/// taken and left); slow steering alone gives no interval.
pub const MIN_BLOCK_TURN_RADPS: f64 = 0.1;

/// Nothing is corrected when the yaw rates correlate less than this at the optimum: the
/// gyro does not follow the wheels (its sign, axis or topic is wrong; the diagnoses of the
/// mounting and of the gyro method say which), so the optimum times nothing.
pub const MIN_CORRELATION: f64 = 0.5;

/// The search settings.
pub fn options() -> OffsetOptions {
    OffsetOptions {
        max_lag_s: MAX_LAG_S,
        yaw_rate_only: true,
        min_block_yaw_rate_sd: MIN_BLOCK_TURN_RADPS,
        max_pairs: 200_000,
        ..OffsetOptions::default()
    }
}

/// The gyro's heading (integrated by the trapezoid rule over its stamps) as a track without
/// positions.
fn heading_track(g: &GyroTrack) -> PoseTrack {
    let n = g.t_ns.len();
    let mut yaw = Vec::with_capacity(n);
    let mut acc = 0.0;
    for k in 0..n {
        if k > 0 {
            acc += 0.5 * (g.rate[k] + g.rate[k - 1]) * (g.t_ns[k] - g.t_ns[k - 1]) as f64 * 1e-9;
        }
        yaw.push(acc);
    }
    PoseTrack {
        t_ns: g.t_ns.clone(),
        x: vec![0.0; n],
        y: vec![0.0; n],
        yaw,
    }
}

/// The gyro's clock minus the encoders' (s): the IMU stamps an event at encoder time t as
/// t + offset.
pub fn estimate(
    w: &WheelTrack,
    g: &GyroTrack,
    belief: &WheelParams,
) -> Result<OffsetEstimate, OffsetError> {
    let robot = dead_reckon(w, belief.r_left, belief.r_right, belief.wheelbase);
    estimate_offset(&robot, &heading_track(g), &options())
}

/// Whether an estimate is corrected: an interval that excludes 0, at least 1 ms, and yaw
/// rates that follow each other.
pub fn worth_applying(e: &OffsetEstimate) -> bool {
    match e.ci95_s {
        Some(h) => {
            !e.at_search_limit
                && e.score >= MIN_CORRELATION
                && e.offset_s.abs() > h
                && e.offset_s.abs() >= MIN_CORRECTION_S
        }
        None => false,
    }
}

/// Moves the gyro's stamps back by `offset_s` (onto the encoders' clock).
pub fn shift(g: &mut GyroTrack, offset_s: f64) {
    let d = (offset_s * 1e9).round() as i64;
    for t in &mut g.t_ns {
        *t -= d;
    }
}

/// Estimates the IMU's clock offset of the gyro track `g` (from the files `file`), corrects
/// its stamps when worth it, and says so in `notes` (one line); the `clock_offsets` entry, or
/// `None` when it could not be estimated.
pub fn decide(
    file: String,
    w: &WheelTrack,
    g: &mut GyroTrack,
    belief: &WheelParams,
    notes: &mut Vec<String>,
) -> Option<ClockOffset> {
    let e = match estimate(w, g, belief) {
        Ok(e) => e,
        Err(err) => {
            notes.push(format!(
                "gyro clock: its offset against the encoders' could not be estimated ({err}); used as stamped"
            ));
            return None;
        }
    };
    let applied = worth_applying(&e);
    let ms = |v: f64| v * 1e3;
    let interval = match e.ci95_s {
        Some(h) => format!(
            "95 % [{:+.1}, {:+.1}] ms from the yaw rates over {} stretch(es) with turns",
            ms(e.offset_s - h),
            ms(e.offset_s + h),
            e.blocks_used
        ),
        None if e.at_search_limit => {
            format!("at the edge of the ±{:.1} s search: no interval", MAX_LAG_S)
        }
        None => "no interval: too few stretches with turns to time it".into(),
    };
    let verdict = if applied {
        "the gyro's stamps were moved onto the encoders' clock".to_string()
    } else if e.score < MIN_CORRELATION {
        format!(
            "not corrected: the yaw rates correlate {:+.2} at best (the gyro does not follow the wheels)",
            e.score
        )
    } else if e.ci95_s.is_some_and(|h| e.offset_s.abs() <= h) {
        "not corrected: its interval holds 0".to_string()
    } else if e.ci95_s.is_some() {
        "not corrected: below 1 ms".to_string()
    } else {
        "not corrected".to_string()
    };
    notes.push(format!(
        "gyro clock: the IMU's stamps are {:+.1} ms against the encoders' ({interval}); {verdict}",
        ms(e.offset_s)
    ));
    if applied {
        shift(g, e.offset_s);
    }
    Some(ClockOffset {
        sensor: "gyro",
        file,
        offset_s: e.offset_s,
        ci95: e.ci95_s.map(|h| [e.offset_s - h, e.offset_s + h]),
        source: "estimated",
        applied,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Wheels (50 Hz) and a gyro (100 Hz, rates averaged over the period ending at the
    /// stamp) of a robot that drives and turns on the spot, the gyro's stamps `offset_s` late,
    /// with a bias of `bias` rad/s.
    fn drive(offset_s: f64, bias: f64, turn: f64) -> (WheelTrack, GyroTrack, WheelParams) {
        let belief = WheelParams {
            r_right: 0.075,
            r_left: 0.075,
            wheelbase: 0.385,
        };
        let dt = 0.001;
        let period = 8.0;
        let rate = |t: f64| -> (f64, f64) {
            let ph = t % period;
            let bump = |u: f64, len: f64| 0.5 - 0.5 * (std::f64::consts::TAU * u / len).cos();
            if ph < 3.0 {
                (0.3 * bump(ph, 3.0), 0.0)
            } else if (4.0..7.0).contains(&ph) {
                let s = if ((t / period) as i64) % 2 == 0 {
                    1.0
                } else {
                    -1.0
                };
                (0.0, s * turn * bump(ph - 4.0, 3.0))
            } else {
                (0.0, 0.0)
            }
        };
        let (mut l, mut r, mut th) = (0.0, 0.0, 0.0);
        let (mut w, mut g) = (WheelTrack::default(), GyroTrack::default());
        let mut th_prev = 0.0;
        let steps = (240.0 / dt) as usize;
        for k in 0..=steps {
            let t = k as f64 * dt;
            if k % 20 == 0 {
                w.t_ns.push((t * 1e9).round() as i64);
                w.left_rad.push(l);
                w.right_rad.push(r);
            }
            if k % 10 == 0 && k > 0 {
                g.t_ns.push(((t + offset_s) * 1e9).round() as i64);
                g.rate.push((th - th_prev) / 0.01 + bias);
                th_prev = th;
            }
            let (v, om) = rate(t);
            r += (v + om * belief.wheelbase / 2.0) / belief.r_right * dt;
            l += (v - om * belief.wheelbase / 2.0) / belief.r_left * dt;
            th += om * dt;
        }
        (w, g, belief)
    }

    #[test]
    fn a_known_offset_is_recovered_within_its_interval_whatever_the_bias() {
        for off in [-0.08, -0.02, 0.0, 0.02, 0.08] {
            let (w, g, b) = drive(off, 0.0, 0.6);
            let e = estimate(&w, &g, &b).unwrap();
            // The rate averaged over the 10-ms period is 5 ms late on top of the stamps.
            let truth = off + 0.005;
            let h = e.ci95_s.unwrap();
            assert!((e.offset_s - truth).abs() <= h.max(2e-4), "{off}: {e:?}");
            assert!((e.offset_s - truth).abs() < 1e-3, "{off}: {e:?}");
            // A constant bias does not move it (Pearson correlation).
            let (w, g, b) = drive(off, 0.02, 0.6);
            let e2 = estimate(&w, &g, &b).unwrap();
            assert!((e2.offset_s - e.offset_s).abs() < 1e-9, "{e:?} {e2:?}");
        }
    }

    #[test]
    fn without_turns_there_is_no_interval_and_nothing_is_applied() {
        let (w, mut g, b) = drive(0.05, 0.0, 0.05);
        let before = g.t_ns.clone();
        let mut notes = Vec::new();
        let c = decide("f".into(), &w, &mut g, &b, &mut notes).unwrap();
        assert!(c.ci95.is_none() && !c.applied, "{c:?}");
        assert_eq!(g.t_ns, before);
        assert!(notes[0].contains("no interval"), "{notes:?}");
        let (w, mut g, b) = drive(0.05, 0.0, 0.6);
        let c = decide("f".into(), &w, &mut g, &b, &mut notes).unwrap();
        assert!(c.applied && c.sensor == "gyro", "{c:?}");
        assert_eq!(g.t_ns[0], before[0] - (c.offset_s * 1e9).round() as i64);
        // A gyro turning the other way times nothing.
        let (w, mut g, b) = drive(0.05, 0.0, 0.6);
        g.rate.iter_mut().for_each(|r| *r = -*r);
        let before = g.t_ns.clone();
        let c = decide("f".into(), &w, &mut g, &b, &mut notes).unwrap();
        assert!(!c.applied && g.t_ns == before, "{c:?}");
        assert!(
            notes.last().unwrap().contains("does not follow"),
            "{notes:?}"
        );
    }
}
