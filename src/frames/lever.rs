//! The pose sensor's lever arm: where the ground-truth (or reference) sensor sits off the
//! axle midpoint, in base_link's x–y plane, estimated from the spot turns, and the track
//! moved to the axle midpoint by it.
//!
//! During a spot turn the axle midpoint stays put (up to what the wheels' odometry says it
//! moved) while the sensor traces a circle of radius |l| about it: every sample satisfies
//! `p_i = c_j + R(θ_i)·l + R(α_j)·d_i` with `c_j` the turn's centre, `θ_i` the sensor's
//! heading, `d_i` the odometry's axle displacement since the window's start and `α_j` the
//! odometry frame's heading in the map. Centring each turn removes `c_j`; `l` is the least
//! squares solution over all turns, its covariance clustered by turn (sandwich), so noise
//! correlated within a turn does not make the interval too narrow.
//!
//! A wheel-diameter ratio E_d ≠ 1 makes a spot turn rotate about a point
//! b/2·(1 − E_d)/(1 + E_d) to the right of the axle midpoint (the wheels travel unequal
//! distances; the axle midpoint moves along the heading at (r_R − r_L)/2 per radian of wheel
//! turn), which the belief's odometry cannot see: it appears in the estimate as that much
//! lateral lever arm (+0.8 mm at E_d = 0.992 on a 0.385 m wheelbase), the same in CW and
//! CCW turns. The y interval allows for it as a systematic error of up to
//! b/2·0.02/2.02 (|E_d − 1| ≤ 2 %), added in quadrature.

use crate::model::odometry::{odometry_step, wrap_angle};
use crate::model::{Pose2, WheelParams};
use crate::segment::{LegKind, Segmentation};
use crate::signals::{lower_bound, PoseTrack, WheelTrack};
use nalgebra::{Matrix2, Vector2};

/// One spot turn with the stop time around it: the sensor's samples in
/// [`start_ns`, `end_ns`] belong to one centre.
#[derive(Clone, Debug, PartialEq)]
pub struct TurnWindow {
    pub start_ns: i64,
    pub end_ns: i64,
    /// The axle midpoint by the belief's odometry at the wheel samples of the window, in the
    /// frame of its start: (t_ns, x, y, θ).
    pub axle: Vec<(i64, f64, f64, f64)>,
}

/// This much of the stop on each side of a spot turn is used, ns.
const STOP_PART_NS: i64 = 2_000_000_000;

/// The spot-turn legs of a segmentation as windows, each with the stop time next to it
/// (up to 2 s a side, left out where a hand move happened in that stop).
pub fn turn_windows(
    seg: &Segmentation,
    wheels: &WheelTrack,
    belief: &WheelParams,
) -> Vec<TurnWindow> {
    let mut out = Vec::new();
    for leg in seg.runs.iter().flat_map(|r| &r.legs) {
        if leg.kind != LegKind::SpotTurn {
            continue;
        }
        let usable = |s: Option<(i64, i64)>| s.filter(|s| seg.hand_move_in(*s).is_none());
        let start_ns =
            usable(leg.stop_before).map_or(leg.start_ns, |s| s.0.max(leg.start_ns - STOP_PART_NS));
        let end_ns =
            usable(leg.stop_after).map_or(leg.end_ns, |s| s.1.min(leg.end_ns + STOP_PART_NS));
        let i0 = lower_bound(&wheels.t_ns, start_ns).min(wheels.len().saturating_sub(1));
        let i1 = lower_bound(&wheels.t_ns, end_ns.saturating_add(1))
            .saturating_sub(1)
            .max(i0);
        let mut p = Pose2::ORIGIN;
        let mut axle = vec![(wheels.t_ns[i0], 0.0, 0.0, 0.0)];
        for i in i0..i1 {
            let ds_r = belief.r_right * (wheels.right_rad[i + 1] - wheels.right_rad[i]);
            let ds_l = belief.r_left * (wheels.left_rad[i + 1] - wheels.left_rad[i]);
            p = odometry_step(p, ds_r, ds_l, belief.wheelbase);
            axle.push((wheels.t_ns[i + 1], p.x, p.y, p.theta));
        }
        out.push(TurnWindow {
            start_ns,
            end_ns,
            axle,
        });
    }
    out
}

/// A lever-arm estimate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LeverEstimate {
    /// The sensor's position in base_link (x forward, y left), m.
    pub lever_arm_m: [f64; 2],
    /// Covariance of `lever_arm_m`, m² (clustered by turn).
    pub cov: [[f64; 2]; 2],
    /// Per-component intervals at the requested level, m.
    pub ci: [[f64; 2]; 2],
    /// `lᵀ·cov⁻¹·l`: how far from zero the estimate is (χ² with 2 degrees of freedom).
    pub distance_from_zero: f64,
    pub turns_used: usize,
    pub samples_used: usize,
    /// Samples left out as outliers.
    pub samples_rejected: usize,
    /// Robust standard deviation of the residuals per coordinate, m.
    pub residual_sd_m: f64,
}

/// The `level` confidence region of a lever-arm estimate from `turns` spot turns, as a bound
/// on `distance_to`/`distance_from_zero`: Hotelling's T² for a covariance clustered over
/// `turns` (ν = turns − 1 degrees of freedom), 2ν/(ν − 1)·F(2, ν − 1), the same small-sample
/// basis as the per-component Student intervals. χ²₂ (its limit for many turns) is too small
/// for few: at 3 turns the 99.9 % bound is ≈ 2000, not 13.8. Infinite below 3 turns.
pub fn region_bound(turns: usize, level: f64) -> f64 {
    use statrs::distribution::{ContinuousCDF, FisherSnedecor};
    let nu = turns as f64 - 1.0;
    match FisherSnedecor::new(2.0, nu - 1.0) {
        Ok(f) if nu > 1.0 => 2.0 * nu / (nu - 1.0) * f.inverse_cdf(level),
        _ => f64::INFINITY,
    }
}

impl LeverEstimate {
    /// Whether `other` lies outside the estimate's `level` region ([`region_bound`]).
    pub fn outside_region(&self, other: [f64; 2], level: f64) -> bool {
        self.distance_to(other) > region_bound(self.turns_used, level)
    }

    /// `lᵀ·cov⁻¹·l` of `other − self`: how far `other` lies from the estimate.
    pub fn distance_to(&self, other: [f64; 2]) -> f64 {
        let d = Vector2::new(
            other[0] - self.lever_arm_m[0],
            other[1] - self.lever_arm_m[1],
        );
        let c = Matrix2::new(
            self.cov[0][0],
            self.cov[0][1],
            self.cov[1][0],
            self.cov[1][1],
        );
        c.try_inverse()
            .map_or(f64::INFINITY, |ci| (d.transpose() * ci * d)[(0, 0)])
    }
}

/// Why no lever arm could be estimated.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum LeverError {
    #[error("{turns} spot turn(s) with enough pose samples (at least {min} needed)")]
    TooFewTurns { turns: usize, min: usize },
    #[error("the spot turns do not determine both coordinates (singular fit)")]
    Singular,
}

/// Turns needed for an estimate with an interval.
pub const MIN_TURNS: usize = 3;
/// A turn needs this many sensor samples and this much heading change.
const MIN_SAMPLES: usize = 8;
const MIN_TURN_RAD: f64 = 0.5;
/// Residuals beyond this many robust standard deviations are outliers.
const REJECT_SD: f64 = 5.0;
/// The largest |E_d − 1| the y interval allows for (see the module doc).
pub const MAX_E_D_ERROR: f64 = 0.02;

struct Sample {
    turn: usize,
    /// R(θ_i) columns: l ↦ (c·lx − s·ly, s·lx + c·ly).
    cos: f64,
    sin: f64,
    /// p_i − R(α)·d_i.
    q: [f64; 2],
}

fn interpolate_axle(axle: &[(i64, f64, f64, f64)], t: i64) -> (f64, f64, f64) {
    let j = axle.partition_point(|a| a.0 < t);
    if j == 0 {
        let a = axle[0];
        return (a.1, a.2, a.3);
    }
    if j >= axle.len() {
        let a = axle[axle.len() - 1];
        return (a.1, a.2, a.3);
    }
    let (a, b) = (axle[j - 1], axle[j]);
    let f = if b.0 > a.0 {
        (t - a.0) as f64 / (b.0 - a.0) as f64
    } else {
        0.0
    };
    (
        a.1 + f * (b.1 - a.1),
        a.2 + f * (b.2 - a.2),
        a.3 + f * (b.3 - a.3),
    )
}

/// The samples of each usable turn.
fn samples(track: &PoseTrack, windows: &[TurnWindow]) -> (Vec<Sample>, usize) {
    let mut out = Vec::new();
    let mut turns = 0;
    for w in windows {
        let a = lower_bound(&track.t_ns, w.start_ns);
        let b = lower_bound(&track.t_ns, w.end_ns.saturating_add(1));
        if b < a + MIN_SAMPLES || w.axle.is_empty() {
            continue;
        }
        let odo: Vec<(f64, f64, f64)> = (a..b)
            .map(|i| interpolate_axle(&w.axle, track.t_ns[i]))
            .collect();
        // The odometry frame's heading in the map: circular mean of sensor − odometry.
        let (mut sx, mut sy) = (0.0, 0.0);
        for (k, i) in (a..b).enumerate() {
            let d = track.yaw[i] - odo[k].2;
            sx += d.cos();
            sy += d.sin();
        }
        let alpha = sy.atan2(sx);
        let span = (a..b)
            .map(|i| wrap_angle(track.yaw[i] - track.yaw[a]).abs())
            .fold(0.0, f64::max);
        if span < MIN_TURN_RAD {
            continue;
        }
        let (sa, ca) = alpha.sin_cos();
        for (k, i) in (a..b).enumerate() {
            let (dx, dy, _) = odo[k];
            let (s, c) = track.yaw[i].sin_cos();
            out.push(Sample {
                turn: turns,
                cos: c,
                sin: s,
                q: [
                    track.x[i] - (ca * dx - sa * dy),
                    track.y[i] - (sa * dx + ca * dy),
                ],
            });
        }
        turns += 1;
    }
    (out, turns)
}

/// Centred design rows and observations of the kept samples, per turn.
fn centred(samples: &[Sample], keep: &[bool]) -> Vec<(usize, Matrix2<f64>, Vector2<f64>)> {
    let n_turns = samples.last().map_or(0, |s| s.turn + 1);
    let mut mean_a = vec![Matrix2::zeros(); n_turns];
    let mut mean_q = vec![Vector2::zeros(); n_turns];
    let mut n = vec![0usize; n_turns];
    let rows: Vec<(usize, Matrix2<f64>, Vector2<f64>)> = samples
        .iter()
        .zip(keep)
        .filter(|(_, k)| **k)
        .map(|(s, _)| {
            (
                s.turn,
                Matrix2::new(s.cos, -s.sin, s.sin, s.cos),
                Vector2::new(s.q[0], s.q[1]),
            )
        })
        .collect();
    for (j, a, q) in &rows {
        mean_a[*j] += a;
        mean_q[*j] += q;
        n[*j] += 1;
    }
    rows.into_iter()
        .map(|(j, a, q)| {
            let k = n[j] as f64;
            (j, a - mean_a[j] / k, q - mean_q[j] / k)
        })
        .collect()
}

/// The least-squares fit of the lever arm with outliers left out: its estimate, (AᵀA)⁻¹, the
/// centred rows used and the residual scale (median-based).
struct LeverFit {
    l: Vector2<f64>,
    b_inv: Matrix2<f64>,
    rows: Vec<(usize, Matrix2<f64>, Vector2<f64>)>,
    sd: f64,
}

/// The least-squares lever arm from centred rows and (AᵀA)⁻¹.
fn least_squares(
    rows: &[(usize, Matrix2<f64>, Vector2<f64>)],
) -> Result<(Vector2<f64>, Matrix2<f64>), LeverError> {
    let mut b = Matrix2::zeros();
    let mut g = Vector2::zeros();
    for (_, a, q) in rows {
        b += a.transpose() * a;
        g += a.transpose() * q;
    }
    let b_inv = b.try_inverse().ok_or(LeverError::Singular)?;
    Ok((b_inv * g, b_inv))
}

/// Up to three rounds of the fit, each leaving out the samples beyond `REJECT_SD` robust sd
/// of the previous one (rejected samples may come back).
fn robust_fit(samples: &[Sample]) -> Result<LeverFit, LeverError> {
    let mut keep = vec![true; samples.len()];
    let mut fit = None;
    for _round in 0..3 {
        let rows = centred(samples, &keep);
        let (l, b_inv) = least_squares(&rows)?;
        // Residuals of every sample (rejected ones too, so that they may come back).
        let all = centred(samples, &vec![true; samples.len()]);
        let res: Vec<f64> = all.iter().map(|(_, a, q)| (q - a * l).norm()).collect();
        let mut kept: Vec<f64> = res
            .iter()
            .zip(&keep)
            .filter(|(_, k)| **k)
            .map(|(r, _)| *r)
            .collect();
        kept.sort_by(f64::total_cmp);
        // The norm of a 2-D normal residual has median σ·√(2 ln 2).
        let sd = kept[kept.len() / 2] / (2.0 * std::f64::consts::LN_2).sqrt();
        fit = Some(LeverFit { l, b_inv, rows, sd });
        let next: Vec<bool> = res.iter().map(|r| *r <= REJECT_SD * sd.max(1e-9)).collect();
        if next == keep {
            break;
        }
        keep = next;
    }
    Ok(fit.expect("at least one round"))
}

/// The clustered (sandwich) covariance over the `turns` turns, without the small-sample
/// factor, and the number of turns with samples in the fit (too few refused).
fn clustered_meat(fit: &LeverFit, turns: usize) -> Result<(Matrix2<f64>, usize), LeverError> {
    let l = fit.l;
    let mut score = vec![Vector2::zeros(); turns];
    let mut used = vec![false; turns];
    for (j, a, q) in &fit.rows {
        score[*j] += a.transpose() * (q - a * l);
        used[*j] = true;
    }
    let j_used = used.iter().filter(|u| **u).count();
    if j_used < MIN_TURNS {
        return Err(LeverError::TooFewTurns {
            turns: j_used,
            min: MIN_TURNS,
        });
    }
    let meat: Matrix2<f64> = score.iter().map(|s| s * s.transpose()).sum();
    Ok((meat, j_used))
}

/// Estimates the lever arm from the sensor's `track` (headings of base_link) during the
/// spot turns `windows` of a robot with wheelbase `wheelbase_m`, with per-component
/// intervals at `level`.
pub fn estimate(
    track: &PoseTrack,
    windows: &[TurnWindow],
    wheelbase_m: f64,
    level: f64,
) -> Result<LeverEstimate, LeverError> {
    let (samples, turns) = samples(track, windows);
    if turns < MIN_TURNS {
        return Err(LeverError::TooFewTurns {
            turns,
            min: MIN_TURNS,
        });
    }
    let fit = robust_fit(&samples)?;
    // Clustered (sandwich) covariance over turns, with the J/(J−1) small-sample factor.
    let (meat, j_used) = clustered_meat(&fit, turns)?;
    let LeverFit { l, b_inv, rows, sd } = fit;
    let jf = j_used as f64;
    let t = crate::estimate::uncertainty::student_quantile(0.5 + level / 2.0, jf - 1.0);
    // The turn centre's offset by E_d, as a systematic error whose bound is the interval's
    // half-width (variance (bound/t)²).
    let bound = 0.5 * wheelbase_m * MAX_E_D_ERROR / (2.0 + MAX_E_D_ERROR);
    let mut cov = b_inv * meat * b_inv * (jf / (jf - 1.0));
    cov[(1, 1)] += (bound / t).powi(2);
    let ci = [0, 1].map(|k| {
        let h = t * cov[(k, k)].max(0.0).sqrt();
        [l[k] - h, l[k] + h]
    });
    let est = LeverEstimate {
        lever_arm_m: [l[0], l[1]],
        cov: [[cov[(0, 0)], cov[(0, 1)]], [cov[(1, 0)], cov[(1, 1)]]],
        ci,
        distance_from_zero: 0.0,
        turns_used: j_used,
        samples_used: rows.len(),
        samples_rejected: samples.len() - rows.len(),
        residual_sd_m: sd / std::f64::consts::SQRT_2,
    };
    Ok(LeverEstimate {
        distance_from_zero: est.distance_to([0.0, 0.0]),
        ..est
    })
}

/// The track moved from the sensor to the axle midpoint: the heading less the sensor's yaw
/// on the robot, `θ = θ_s − ψ`, and the position `p = p_s − R(θ)·l`.
pub fn to_axle(track: &PoseTrack, lever_arm_m: [f64; 2], yaw_offset_rad: f64) -> PoseTrack {
    let [lx, ly] = lever_arm_m;
    let mut out = track.clone();
    for i in 0..track.len() {
        let th = wrap_angle(track.yaw[i] - yaw_offset_rad);
        let (s, c) = th.sin_cos();
        out.yaw[i] = th;
        out.x[i] = track.x[i] - (c * lx - s * ly);
        out.y[i] = track.y[i] - (s * lx + c * ly);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Spot turns of ±90° about centres that drift, the sensor at `l`, with noise `sd`.
    fn turns(l: [f64; 2], sd: f64, n: usize) -> (PoseTrack, Vec<TurnWindow>) {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(9);
        let noise = Normal::new(0.0, sd.max(1e-300)).unwrap();
        let mut track = PoseTrack::default();
        let mut windows = Vec::new();
        let mut th0: f64 = 0.3;
        for j in 0..n {
            let t0 = j as i64 * 20_000_000_000;
            let c = [j as f64 * 0.5, (j % 3) as f64];
            let dir = if j % 2 == 0 { 1.0 } else { -1.0 };
            // 2 s still, π s turning at 0.5 rad/s, 2 s still; 10 Hz.
            for k in 0..72 {
                let t = k as f64 * 0.1;
                let th = th0 + dir * 0.5 * (t - 2.0).clamp(0.0, std::f64::consts::PI);
                let (s, co) = th.sin_cos();
                track.t_ns.push(t0 + (t * 1e9) as i64);
                track
                    .x
                    .push(c[0] + co * l[0] - s * l[1] + noise.sample(&mut rng));
                track
                    .y
                    .push(c[1] + s * l[0] + co * l[1] + noise.sample(&mut rng));
                track.yaw.push(wrap_angle(th));
            }
            th0 += dir * std::f64::consts::FRAC_PI_2;
            windows.push(TurnWindow {
                start_ns: t0,
                end_ns: t0 + 7_200_000_000,
                axle: vec![(t0, 0.0, 0.0, 0.0), (t0 + 7_200_000_000, 0.0, 0.0, 0.0)],
            });
        }
        (track, windows)
    }

    #[test]
    fn noise_free_turns_give_the_lever_arm_exactly() {
        let (track, w) = turns([0.12, -0.07], 0.0, 4);
        let e = estimate(&track, &w, 0.0, 0.95).unwrap();
        assert!((e.lever_arm_m[0] - 0.12).abs() < 1e-9, "{e:?}");
        assert!((e.lever_arm_m[1] + 0.07).abs() < 1e-9, "{e:?}");
        // Moved to the axle, every turn's positions collapse onto its centre.
        let axle = to_axle(&track, e.lever_arm_m, 0.0);
        assert!((axle.x[40] - axle.x[0]).abs() < 1e-9 && (axle.y[40] - axle.y[0]).abs() < 1e-9);
    }

    #[test]
    fn noisy_turns_give_an_interval_that_covers() {
        let mut hits = 0;
        for (k, l) in [[0.15, 0.0], [0.0, 0.3], [-0.1, 0.05], [0.0, 0.0]]
            .iter()
            .enumerate()
        {
            let (mut track, w) = turns(*l, 0.01, 40);
            // A gross outlier is left out.
            track.x[5 + k] += 0.5;
            let e = estimate(&track, &w, 0.385, 0.95).unwrap();
            assert!(e.samples_rejected >= 1);
            for c in 0..2 {
                assert!((e.lever_arm_m[c] - l[c]).abs() < 0.005, "{l:?}: {e:?}");
                hits += (e.ci[c][0] <= l[c] && l[c] <= e.ci[c][1]) as usize;
            }
            assert_eq!(e.distance_from_zero > 13.8, l != &[0.0, 0.0], "{e:?}");
        }
        assert!(hits >= 7, "{hits}/8");
    }

    #[test]
    fn too_few_turns_are_an_error() {
        let (track, w) = turns([0.1, 0.0], 0.001, 2);
        assert_eq!(
            estimate(&track, &w, 0.385, 0.95),
            Err(LeverError::TooFewTurns { turns: 2, min: 3 })
        );
    }
}
