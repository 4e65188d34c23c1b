//! Clock offset between two recorders (e.g. the robot and a motion-capture host) from the
//! motion both saw. Pure functions, no I/O.
//!
//! Both recorders give a planar track (the robot's by dead reckoning from its encoders, the
//! other's measured). Two motion features are compared: yaw rate and speed, each the central
//! difference over about ±`half_window_s` (a box-filtered derivative, the same filter on both
//! sides, so noise of a 10 Hz ground truth is averaged and the scale of either track does not
//! matter). They are taken at the samples of the sparser track (t_{i−k}, t_{i+k}) and at the
//! same instants, shifted by the offset, of the linearly interpolated denser track; so only
//! the denser sampling is interpolated (interpolating a 10 Hz track across the start of a leg
//! would shift its features by milliseconds, the same way at every start). The offset
//! τ (the other clock minus the reference clock: an event at reference time t is stamped
//! t + τ by the other) maximises the sum of the Pearson correlations of the two features
//! between reference(t) and other(t + τ): a coarse scan over ±`max_lag_s`, then a
//! golden-section search between the neighbours of the best step (sub-sample). Turns (yaw
//! rate) and starts and stops (speed) both carry the timing.
//!
//! Uncertainty: the grid is cut into `blocks` contiguous blocks; the offset is re-estimated
//! in every block with motion in it, and the 95 % interval half-width is
//! t₀.₉₇₅(n−1)·sd/√n of those block estimates (blocks long against the motion's correlation
//! time are nearly independent). An optimum at the edge of the search (the whole track's, or
//! a block's within its ±2 coarse steps of it) gives no interval: the offset may lie beyond.
//!
//! A gyro has no positions: [`OffsetOptions::yaw_rate_only`] compares the yaw rates alone
//! (its integrated heading against the wheels' dead reckoning) and counts only the blocks
//! where the robot turned ([`OffsetOptions::min_block_yaw_rate_sd`]); a constant gyro bias
//! does not move the estimate (a Pearson correlation ignores a constant added to a feature).

use super::PoseTrack;
use crate::estimate::uncertainty::student_quantile;

/// Search settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OffsetOptions {
    /// Offsets searched: ±this, s.
    pub max_lag_s: f64,
    /// Half-width of the derivative window, s.
    pub half_window_s: f64,
    /// Step of the coarse scan, s (must be below the window width).
    pub coarse_step_s: f64,
    /// Number of blocks for the uncertainty.
    pub blocks: usize,
    /// Compare the yaw rates only (the other track's positions are not measured, e.g. a
    /// gyro's integrated heading); blocks count when the robot turned in them.
    pub yaw_rate_only: bool,
    /// A block counts only when the sd of its yaw-rate feature is at least this, rad/s (and
    /// 5 % of the whole track's, the rule for either feature).
    pub min_block_yaw_rate_sd: f64,
    /// At most this many sample pairs are compared, taken evenly over the whole track (a long
    /// recording's cost stays bounded).
    pub max_pairs: usize,
}

impl Default for OffsetOptions {
    fn default() -> Self {
        OffsetOptions {
            max_lag_s: 5.0,
            half_window_s: 0.1,
            coarse_step_s: 0.02,
            blocks: 10,
            yaw_rate_only: false,
            min_block_yaw_rate_sd: 0.0,
            max_pairs: usize::MAX,
        }
    }
}

/// An estimated clock offset.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct OffsetEstimate {
    /// Other clock minus reference clock, s.
    pub offset_s: f64,
    /// Half-width of the 95 % interval, s (`None` with fewer than 3 blocks with motion, or
    /// an optimum at the edge of the search).
    pub ci95_s: Option<f64>,
    /// Correlation at the optimum (sum over the two features, at most 2).
    pub score: f64,
    /// Blocks that gave an estimate.
    pub blocks_used: usize,
    /// The optimum lies at the edge of the search range: the true offset may be beyond it.
    pub at_search_limit: bool,
}

/// Why no offset could be estimated.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum OffsetError {
    #[error("the two tracks share less than {0} s of time (after the search margin)")]
    TooShort(u32),
    #[error("the robot does not move in the time both tracks cover")]
    NoMotion,
}

/// The track's yaw unwrapped (no jumps of 2π).
fn unwrapped(yaw: &[f64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(yaw.len());
    let mut prev = 0.0;
    for (k, &a) in yaw.iter().enumerate() {
        let u = if k == 0 {
            a
        } else {
            prev + crate::model::odometry::wrap_angle(a - prev)
        };
        out.push(u);
        prev = u;
    }
    out
}

/// A track with unwrapped yaw, interpolated with a moving cursor.
struct Interp<'a> {
    t: &'a [i64],
    x: &'a [f64],
    y: &'a [f64],
    yaw: &'a [f64],
    i: usize,
}

impl<'a> Interp<'a> {
    fn new(track: &'a PoseTrack, yaw: &'a [f64]) -> Self {
        Interp {
            t: &track.t_ns,
            x: &track.x,
            y: &track.y,
            yaw,
            i: 0,
        }
    }

    /// (x, y, yaw) at time `t` (ns, fractional), clamped to the ends.
    fn at(&mut self, t: f64) -> (f64, f64, f64) {
        let n = self.t.len();
        if self.i + 16 < n && (self.t[self.i + 16] as f64) < t {
            // A far jump (sparse pairs of a long track): binary search.
            self.i += self.t[self.i..]
                .partition_point(|&v| (v as f64) < t)
                .saturating_sub(1);
        }
        while self.i + 2 < n && (self.t[self.i + 1] as f64) < t {
            self.i += 1;
        }
        while self.i > 0 && (self.t[self.i] as f64) > t {
            self.i -= 1;
        }
        let (a, b) = (self.i, (self.i + 1).min(n - 1));
        let (ta, tb) = (self.t[a] as f64, self.t[b] as f64);
        let w = if tb > ta {
            ((t - ta) / (tb - ta)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let l = |v: &[f64]| v[a] + w * (v[b] - v[a]);
        (l(self.x), l(self.y), l(self.yaw))
    }
}

/// Population standard deviation (0 for an empty series).
fn sd(v: &[f64]) -> f64 {
    let n = v.len().max(1) as f64;
    let m = v.iter().sum::<f64>() / n;
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n).sqrt()
}

/// Pearson correlation of two equally long series (0 when either is constant).
fn pearson(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    if a.len() < 2 {
        return 0.0;
    }
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        let (dx, dy) = (x - ma, y - mb);
        sab += dx * dy;
        saa += dx * dx;
        sbb += dy * dy;
    }
    if saa <= 0.0 || sbb <= 0.0 {
        0.0
    } else {
        sab / (saa * sbb).sqrt()
    }
}

/// The sparser track's own features at its samples, and the denser track to interpolate.
struct Problem<'a> {
    /// Sample time pairs (t − h, t + h) of the sparser track, ns.
    pairs: Vec<(f64, f64)>,
    sparse_w: Vec<f64>,
    sparse_v: Vec<f64>,
    dense: &'a PoseTrack,
    /// The dense track's yaw, unwrapped.
    dense_yaw: Vec<f64>,
    /// +1 when the sparse track is the reference (dense time = t + τ), −1 otherwise.
    sign: f64,
    yaw_rate_only: bool,
}

impl Problem<'_> {
    /// Correlation score of offset `tau_s` over the pairs in `range`.
    fn score(&self, tau_s: f64, range: std::ops::Range<usize>) -> f64 {
        let mut it = Interp::new(self.dense, &self.dense_yaw);
        let shift = self.sign * tau_s * 1e9;
        let mut w = Vec::with_capacity(range.len());
        let mut v = Vec::with_capacity(range.len());
        for &(ta, tb) in &self.pairs[range.clone()] {
            let (xa, ya, aa) = it.at(ta + shift);
            let (xb, yb, ab) = it.at(tb + shift);
            let d = (tb - ta) * 1e-9;
            w.push((ab - aa) / d);
            if !self.yaw_rate_only {
                v.push((xb - xa).hypot(yb - ya) / d);
            }
        }
        let yaw = pearson(&self.sparse_w[range.clone()], &w);
        if self.yaw_rate_only {
            yaw
        } else {
            yaw + pearson(&self.sparse_v[range], &v)
        }
    }

    /// The best offset in [lo, hi]: a scan at `step`, then golden section around the best.
    /// Returns (offset, score).
    fn best(&self, lo: f64, hi: f64, step: f64, range: std::ops::Range<usize>) -> (f64, f64) {
        let n = ((hi - lo) / step).round().max(1.0) as usize;
        let mut best = (f64::NEG_INFINITY, lo);
        for k in 0..=n {
            let tau = lo + (hi - lo) * k as f64 / n as f64;
            let s = self.score(tau, range.clone());
            if s > best.0 {
                best = (s, tau);
            }
        }
        let (mut a, mut b) = ((best.1 - step).max(lo), (best.1 + step).min(hi));
        let g = (5f64.sqrt() - 1.0) / 2.0;
        let (mut c, mut d) = (b - g * (b - a), a + g * (b - a));
        let (mut fc, mut fd) = (self.score(c, range.clone()), self.score(d, range.clone()));
        while b - a > 1e-5 {
            if fc > fd {
                b = d;
                d = c;
                fd = fc;
                c = b - g * (b - a);
                fc = self.score(c, range.clone());
            } else {
                a = c;
                c = d;
                fc = fd;
                d = a + g * (b - a);
                fd = self.score(d, range.clone());
            }
        }
        let tau = (a + b) / 2.0;
        let s = self.score(tau, range);
        if s >= best.0 {
            (tau, s)
        } else {
            (best.1, best.0)
        }
    }
}

/// Median sample interval, ns.
fn median_dt(t: &[i64]) -> f64 {
    let mut d: Vec<i64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    if d.is_empty() {
        return 0.0;
    }
    let m = d.len() / 2;
    *d.select_nth_unstable(m).1 as f64
}

/// Estimates the clock offset of `other` against `reference` (see the module docs).
pub fn estimate_offset(
    reference: &PoseTrack,
    other: &PoseTrack,
    o: &OffsetOptions,
) -> Result<OffsetEstimate, OffsetError> {
    const MIN_SPAN_S: u32 = 10;
    if reference.len() < 3 || other.len() < 3 {
        return Err(OffsetError::TooShort(MIN_SPAN_S));
    }
    let p = Problem::new(reference, other, o);
    let pairs = &p.pairs;
    let span = pairs.last().map_or(0.0, |p| p.1) - pairs.first().map_or(0.0, |p| p.0);
    if pairs.len() < 20 || span < f64::from(MIN_SPAN_S) * 1e9 {
        return Err(OffsetError::TooShort(MIN_SPAN_S));
    }
    let n = pairs.len();
    let (sw, sv) = (sd(&p.sparse_w), sd(&p.sparse_v));
    if sw < 1e-6 && (sv < 1e-6 || o.yaw_rate_only) {
        return Err(OffsetError::NoMotion);
    }
    let step = o.coarse_step_s;
    let (tau, score) = p.best(-o.max_lag_s, o.max_lag_s, step, 0..n);
    let at_search_limit = tau.abs() > o.max_lag_s - step;
    let (est, block_at_edge) = p.block_offsets(tau, step, o, (sw, sv));
    let ci95_s = (est.len() >= 3 && !at_search_limit && !block_at_edge).then(|| {
        let m = est.iter().sum::<f64>() / est.len() as f64;
        let var = est.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (est.len() - 1) as f64;
        student_quantile(0.975, (est.len() - 1) as f64) * (var / est.len() as f64).sqrt()
    });
    Ok(OffsetEstimate {
        offset_s: tau,
        ci95_s,
        score,
        blocks_used: est.len(),
        at_search_limit,
    })
}

impl<'a> Problem<'a> {
    /// The features of the sparser of the two tracks at its own samples (no interpolation
    /// there; the denser one is interpolated, so interpolation errors are those of the finer
    /// sampling), where the denser track covers them at every offset up to the largest lag.
    fn new(reference: &'a PoseTrack, other: &'a PoseTrack, o: &OffsetOptions) -> Self {
        let (dr, dg) = (median_dt(&reference.t_ns), median_dt(&other.t_ns));
        let stride = (reference.len().min(other.len()) / o.max_pairs.max(1)).max(1);
        let (sparse, dense, sign) = if dg >= dr {
            (other, reference, -1.0)
        } else {
            (reference, other, 1.0)
        };
        let dt = median_dt(&sparse.t_ns).max(1.0);
        let k = ((o.half_window_s * 1e9 / dt).round() as usize).max(1);
        let lag = o.max_lag_s * 1e9;
        let (d0, d1) = (dense.t_ns[0] as f64, dense.t_ns[dense.len() - 1] as f64);
        let yaw = unwrapped(&sparse.yaw);
        let (mut pairs, mut sparse_w, mut sparse_v) = (Vec::new(), Vec::new(), Vec::new());
        for i in (k..sparse.len().saturating_sub(k)).step_by(stride) {
            let (a, b) = (i - k, i + k);
            let (ta, tb) = (sparse.t_ns[a] as f64, sparse.t_ns[b] as f64);
            if ta - lag < d0 || tb + lag > d1 || tb - ta > 3.0 * (2 * k) as f64 * dt || tb <= ta {
                continue; // outside what the dense track covers at every offset, or a gap
            }
            let d = (tb - ta) * 1e-9;
            pairs.push((ta, tb));
            sparse_w.push((yaw[b] - yaw[a]) / d);
            sparse_v.push((sparse.x[b] - sparse.x[a]).hypot(sparse.y[b] - sparse.y[a]) / d);
        }
        Problem {
            pairs,
            sparse_w,
            sparse_v,
            dense_yaw: unwrapped(&dense.yaw),
            dense,
            sign,
            yaw_rate_only: o.yaw_rate_only,
        }
    }

    /// The best offset within two coarse steps of `tau` in each of `o.blocks` blocks of the
    /// pairs that has enough pairs and motion (`sd_all`: the features' sd over all pairs),
    /// and whether one of them lies at the edge of that search.
    fn block_offsets(
        &self,
        tau: f64,
        step: f64,
        o: &OffsetOptions,
        sd_all: (f64, f64),
    ) -> (Vec<f64>, bool) {
        let (sw, sv) = sd_all;
        let (n, blocks) = (self.pairs.len(), o.blocks.max(1));
        let (mut est, mut at_edge) = (Vec::new(), false);
        for k in 0..blocks {
            let r = (k * n / blocks)..((k + 1) * n / blocks);
            if r.len() < 10 {
                continue;
            }
            let bw = sd(&self.sparse_w[r.clone()]);
            let turned = bw >= 0.05 * sw && bw >= o.min_block_yaw_rate_sd;
            let moved = !o.yaw_rate_only && sd(&self.sparse_v[r.clone()]) >= 0.05 * sv;
            if !turned && !moved {
                continue; // no motion in this block (no turning, for yaw rates only)
            }
            let (lo, hi) = (tau - 2.0 * step, tau + 2.0 * step);
            let (t, _) = self.best(lo, hi, step / 4.0, r);
            at_edge |= t - lo < 0.02 * step || hi - t < 0.02 * step;
            est.push(t);
        }
        (est, at_edge)
    }
}

/// The robot's own planar track by dead reckoning (eq. 8) from its wheel rotations, in its
/// odometry frame; for [`estimate_offset`] only the motion matters, not the frame.
pub fn dead_reckon(
    wheels: &super::WheelTrack,
    r_left: f64,
    r_right: f64,
    wheelbase: f64,
) -> PoseTrack {
    use crate::model::odometry::{odometry_step, Pose2};
    let mut p = Pose2::new(0.0, 0.0, 0.0);
    let mut out = PoseTrack::default();
    for i in 0..wheels.len() {
        if i > 0 {
            let dr = (wheels.right_rad[i] - wheels.right_rad[i - 1]) * r_right;
            let dl = (wheels.left_rad[i] - wheels.left_rad[i - 1]) * r_left;
            p = odometry_step(p, dr, dl, wheelbase);
        }
        out.t_ns.push(wheels.t_ns[i]);
        out.x.push(p.x);
        out.y.push(p.y);
        out.yaw.push(p.theta);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A robot that drives straight legs and turns on the spot with smooth (cosine) speed
    /// profiles, sampled at `hz` in its own clock, with the other clock ahead by `offset_s`.
    fn track(hz: f64, offset_s: f64, noise: f64, seed: u64) -> PoseTrack {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
        let dt = 0.001;
        let (mut x, mut y, mut a) = (0.0f64, 0.0f64, 0.0f64);
        let mut truth = Vec::new();
        let period = 7.0; // 3 s straight, 1 s stop, 2 s turn, 1 s stop
        let steps = (120.0 / dt) as usize;
        for k in 0..steps {
            let t = k as f64 * dt;
            let ph = t % period;
            let bump = |u: f64, len: f64| 0.5 - 0.5 * (2.0 * std::f64::consts::PI * u / len).cos();
            let (v, w) = if ph < 3.0 {
                (0.3 * bump(ph, 3.0), 0.0)
            } else if (4.0..6.0).contains(&ph) {
                let sign = if ((t / period) as i64) % 2 == 0 {
                    1.0
                } else {
                    -1.0
                };
                (0.0, sign * 1.2 * bump(ph - 4.0, 2.0))
            } else {
                (0.0, 0.0)
            };
            x += v * a.cos() * dt;
            y += v * a.sin() * dt;
            a += w * dt;
            truth.push((t, x, y, a));
        }
        let every = (1.0 / hz / dt).round() as usize;
        let mut out = PoseTrack::default();
        for s in truth.iter().step_by(every) {
            let n = |rng: &mut rand_pcg::Pcg64Mcg| noise * (rng.random::<f64>() - 0.5) * 3.46;
            out.t_ns
                .push(((s.0 + offset_s) * 1e9).round() as i64 + 1_000_000_000_000);
            out.x.push(s.1 + n(&mut rng));
            out.y.push(s.2 + n(&mut rng));
            out.yaw
                .push(crate::model::odometry::wrap_angle(s.3 + n(&mut rng)));
        }
        out
    }

    #[test]
    fn recovers_a_known_offset_with_noise_and_a_coarse_ground_truth() {
        let reference = track(50.0, 0.0, 0.0, 1);
        for (offset, seed) in [(0.25, 2), (-1.337, 3), (0.0, 4), (0.0123, 5)] {
            let other = track(10.0, offset, 0.005, seed);
            let e = estimate_offset(&reference, &other, &OffsetOptions::default()).unwrap();
            assert!(
                (e.offset_s - offset).abs() < 0.002,
                "{offset}: got {}",
                e.offset_s
            );
            // Errors seen are below 1 ms with ±3.5-6 ms intervals (5 mm, 0.3° noise at 10 Hz).
            let ci = e.ci95_s.unwrap();
            assert!(ci > 0.001 && ci < 0.01, "ci {ci}");
            assert!((e.offset_s - offset).abs() < ci, "{e:?}");
            assert!(!e.at_search_limit);
            assert!(e.score > 1.8, "score {}", e.score);
        }
    }

    #[test]
    fn offsets_beyond_the_range_and_no_motion_are_reported() {
        let reference = track(50.0, 0.0, 0.0, 1);
        let other = track(10.0, 3.0, 0.0, 2);
        let o = OffsetOptions {
            max_lag_s: 1.0,
            ..OffsetOptions::default()
        };
        let e = estimate_offset(&reference, &other, &o).unwrap();
        assert!(e.at_search_limit, "{e:?}");
        let still = PoseTrack {
            t_ns: (0..3000).map(|k| k * 10_000_000).collect(),
            x: vec![1.0; 3000],
            y: vec![2.0; 3000],
            yaw: vec![0.5; 3000],
        };
        assert_eq!(
            estimate_offset(&still, &still, &OffsetOptions::default()),
            Err(OffsetError::NoMotion)
        );
        let short = PoseTrack {
            t_ns: vec![0, 1_000_000_000],
            x: vec![0.0, 1.0],
            y: vec![0.0; 2],
            yaw: vec![0.0; 2],
        };
        assert!(matches!(
            estimate_offset(&short, &short, &OffsetOptions::default()),
            Err(OffsetError::TooShort(_))
        ));
    }

    #[test]
    fn dead_reckoning_of_a_spot_turn_and_a_straight_line() {
        use crate::signals::WheelTrack;
        // Straight 1 rad on both wheels of radius 0.1: 0.1 m forward; then the right wheel
        // +1 rad, left −1 rad on a 0.5 m base: a turn of 0.4 rad on the spot.
        let w = WheelTrack {
            t_ns: vec![0, 1, 2],
            left_rad: vec![0.0, 1.0, 0.0],
            right_rad: vec![0.0, 1.0, 2.0],
        };
        let p = dead_reckon(&w, 0.1, 0.1, 0.5);
        assert!((p.x[1] - 0.1).abs() < 1e-12 && p.y[1].abs() < 1e-12);
        assert!((p.yaw[2] - 0.4).abs() < 1e-12 && (p.x[2] - 0.1).abs() < 1e-12);
    }
}
