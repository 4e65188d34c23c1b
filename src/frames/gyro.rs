//! The gyro's mounting: the rotation base_link ← IMU frame, and the robot's yaw rate from
//! the IMU's three rates (the body-z component of `R · ω`, tilts included); and the
//! mounting's yaw axis and sign found from the data, each IMU axis against the wheels' yaw
//! rate, with a typed refusal when no axis is clear.
//!
//! Convention: the mounting is the rotation base_link ← IMU frame, as `/tf_static` declares
//! it (base_link → imu_link) and as `[gyro] rotation_rpy_deg` gives it; `axis` names the IMU
//! axis that points up.

use nalgebra::{UnitQuaternion, Vector3};
use std::fmt;

/// An IMU axis with a sign: the IMU direction that points up along the robot's yaw axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SignedAxis {
    /// 0 = x, 1 = y, 2 = z.
    pub index: usize,
    pub positive: bool,
}

impl SignedAxis {
    pub const PLUS_Z: SignedAxis = SignedAxis {
        index: 2,
        positive: true,
    };

    /// `"+y"`, `"y"`, `"-z"`, … (case-insensitive).
    pub fn parse(s: &str) -> Result<SignedAxis, String> {
        let t = s.trim().to_ascii_lowercase();
        let (positive, name) = match t.strip_prefix('-') {
            Some(n) => (false, n),
            None => (true, t.strip_prefix('+').unwrap_or(&t)),
        };
        let index = match name {
            "x" => 0,
            "y" => 1,
            "z" => 2,
            _ => {
                return Err(format!(
                    "axis `{s}`: give the IMU axis that points up, one of +x, -x, +y, -y, +z, -z"
                ))
            }
        };
        Ok(SignedAxis { index, positive })
    }

    pub fn vector(self) -> Vector3<f64> {
        let mut v = Vector3::zeros();
        v[self.index] = if self.positive { 1.0 } else { -1.0 };
        v
    }

    /// The signed axis closest to `v`.
    pub fn nearest(v: &Vector3<f64>) -> SignedAxis {
        let index = v.iamax();
        SignedAxis {
            index,
            positive: v[index] >= 0.0,
        }
    }

    /// The usual rotation base_link ← IMU for this axis pointing up (as a
    /// static_transform_publisher would declare it): +z none, −z roll 180°, +y roll 90°,
    /// −y roll −90°, +x pitch −90°, −x pitch 90°.
    pub fn rotation(self) -> UnitQuaternion<f64> {
        let rpy = match (self.index, self.positive) {
            (2, true) => [0.0, 0.0, 0.0],
            (2, false) => [180.0, 0.0, 0.0],
            (1, true) => [90.0, 0.0, 0.0],
            (1, false) => [-90.0, 0.0, 0.0],
            (_, true) => [0.0, -90.0, 0.0],
            (_, false) => [0.0, 90.0, 0.0],
        };
        super::rotation_from_rpy_deg(rpy)
    }
}

impl fmt::Display for SignedAxis {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let sign = if self.positive { '+' } else { '-' };
        write!(f, "{sign}{}", ['x', 'y', 'z'][self.index])
    }
}

/// The gyro's mounting on the robot as far as yaw is concerned.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mounting {
    /// base_link ← IMU frame (`ω_base = R · ω_imu`).
    pub base_from_imu: UnitQuaternion<f64>,
}

impl Mounting {
    pub fn from_axis(a: SignedAxis) -> Mounting {
        Mounting {
            base_from_imu: a.rotation(),
        }
    }

    /// The mounting whose up direction, in IMU coordinates, is `up` (normalised): the axis
    /// rotation of the nearest signed axis followed by the smallest rotation that tilts it
    /// onto `up` (a rotation about the yaw axis does not change the yaw rate).
    pub fn from_up(up: &Vector3<f64>) -> Mounting {
        let axis = SignedAxis::nearest(up);
        let r_axis = axis.rotation();
        let u = r_axis * up.normalize();
        let tilt = UnitQuaternion::rotation_between(&u, &Vector3::z())
            .unwrap_or_else(UnitQuaternion::identity);
        Mounting {
            base_from_imu: tilt * r_axis,
        }
    }

    /// The robot's up (yaw) axis in IMU coordinates: `Rᵀ · ẑ`.
    pub fn up_in_imu(&self) -> Vector3<f64> {
        self.base_from_imu.inverse() * Vector3::z()
    }

    /// The robot's yaw rate from the IMU's rates: the z component of `R · ω`.
    pub fn yaw_rate(&self, w_imu: [f64; 3]) -> f64 {
        self.up_in_imu().dot(&Vector3::from(w_imu))
    }

    /// The IMU axis closest to the robot's up axis.
    pub fn axis(&self) -> SignedAxis {
        SignedAxis::nearest(&self.up_in_imu())
    }

    /// Angle between the robot's up axis and the nearest IMU axis, degrees.
    pub fn tilt_deg(&self) -> f64 {
        let u = self.up_in_imu();
        u.angle(&self.axis().vector()).to_degrees()
    }

    pub fn rpy_deg(&self) -> [f64; 3] {
        super::rpy_deg(&self.base_from_imu)
    }
}

/// Correlation of each IMU axis's rate with the wheels' yaw rate.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Correlations {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

impl Correlations {
    pub fn as_array(&self) -> [f64; 3] {
        [self.x, self.y, self.z]
    }
}

impl fmt::Display for Correlations {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "x {:+.2}, y {:+.2}, z {:+.2}", self.x, self.y, self.z)
    }
}

/// What the data say about the gyro's yaw axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DataAxis {
    pub correlations: Correlations,
    /// Time bins compared and the wheels' total turning over them, rad.
    pub bins: usize,
    pub turned_rad: f64,
    /// Bins left out because the gyro turned faster than the wheels allow (the robot turned,
    /// lifted or carried by hand: [`handled`]).
    pub bins_handled: usize,
    /// The axis that matches, and the mounting the data support: the axis, tilted onto the
    /// direction of the axes' covariances with the wheels' yaw rate when that tilt exceeds
    /// 0.5° (else the axis exactly).
    pub axis: SignedAxis,
    pub mounting: Mounting,
}

/// Why the data name no yaw axis.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum AxisError {
    #[error("the gyro and the wheels overlap in time for only {bins} bins of {bin_s} s")]
    NoOverlap { bins: usize, bin_s: f64 },
    #[error("the wheels turned only {turned_deg:.0}° in all while the gyro recorded (at least {min_deg:.0}° needed to tell its axis; correlations with the wheels' yaw rate: {correlations})")]
    TooLittleTurning {
        turned_deg: f64,
        min_deg: f64,
        correlations: Correlations,
    },
    #[error("the gyro does not follow the wheels' yaw rate (correlations {correlations}; the best combination of its axes correlates {combined:+.2}, at least {min_r} needed)")]
    NoMatch {
        correlations: Correlations,
        combined: f64,
        min_r: f64,
    },
    #[error("the robot's yaw axis lies between the gyro's axes (correlations {correlations}; it points {tilt_deg:.0}° off the nearest axis {nearest}, at most {max_tilt_deg}° allowed without a declared mounting)")]
    BetweenAxes {
        correlations: Correlations,
        nearest: SignedAxis,
        tilt_deg: f64,
        max_tilt_deg: f64,
    },
}

impl AxisError {
    pub fn correlations(&self) -> Option<Correlations> {
        match *self {
            AxisError::NoOverlap { .. } => None,
            AxisError::TooLittleTurning { correlations, .. }
            | AxisError::NoMatch { correlations, .. }
            | AxisError::BetweenAxes { correlations, .. } => Some(correlations),
        }
    }
}

/// Bins over which the rates are compared, s.
pub const BIN_S: f64 = 0.2;
/// The gyro (its axes combined along the robot's yaw axis) must correlate at least this well
/// with the wheels' yaw rate …
pub const MIN_CORRELATION: f64 = 0.6;
/// … and that axis may lie at most this far from one of the gyro's axes, degrees.
pub const MAX_TILT_DEG: f64 = 20.0;
/// Total turning of the wheels over the compared bins needed, rad.
pub const MIN_TURNING_RAD: f64 = std::f64::consts::PI;
/// Wheel samples further apart than this do not give a rate, s.
const MAX_WHEEL_GAP_S: f64 = 0.5;
/// A tilt of the yaw axis off the matched axis below this is taken as none (the yaw rate's
/// scale moves by less than 4·10⁻⁵), degrees.
const MIN_TILT_DEG: f64 = 0.5;

/// The wheels allow a turn rate of at most this times their turn capacity's rate …
pub const HANDLED_WHEEL_FACTOR: f64 = 1.5;
/// … plus this, rad/s: the IMU's rate (all three axes) beyond it is the robot handled.
pub const HANDLED_RATE: f64 = 0.2;
/// Bins handled are left out only while they are at most this share of all.
pub const HANDLED_MAX_SHARE: f64 = 0.2;

/// Whether a bin is the robot handled: the IMU's rate vector (whatever its mounting) is
/// larger than 1.5× the turn rate the wheels could make (`capacity_rate`: |Δs_R| + |Δs_L|
/// over the wheelbase, per s — a spin on the spot) plus 0.2 rad/s. A hand turn, a lift or a
/// carry while the wheels are still (or nearly) is; no driving is, whatever the geometry
/// error or skid.
pub fn handled(w_imu: [f64; 3], capacity_rate: f64) -> bool {
    Vector3::from(w_imu).norm() > HANDLED_WHEEL_FACTOR * capacity_rate.abs() + HANDLED_RATE
}

/// Linear interpolation of `v` at `t` between samples no further apart than `max_gap_ns`.
fn interpolate(t_ns: &[i64], v: &[f64], t: i64, max_gap_ns: i64) -> Option<f64> {
    let j = t_ns.partition_point(|&x| x < t);
    if j < t_ns.len() && t_ns[j] == t {
        return Some(v[j]);
    }
    if j == 0 || j >= t_ns.len() || t_ns[j] - t_ns[j - 1] > max_gap_ns {
        return None;
    }
    let f = (t - t_ns[j - 1]) as f64 / (t_ns[j] - t_ns[j - 1]) as f64;
    Some(v[j - 1] + f * (v[j] - v[j - 1]))
}

/// The wheels as the axis detection compares them: the heading by the belief and the turn
/// capacity (cumulative (r_R·|Δφ_R| + r_L·|Δφ_L|)/b), rad, at `t_ns`.
#[derive(Clone, Copy, Debug)]
pub struct WheelYaw<'a> {
    pub t_ns: &'a [i64],
    pub heading: &'a [f64],
    pub capacity: &'a [f64],
}

/// Pairs (IMU rate vector, wheels' yaw rate) over bins of [`BIN_S`]: the mean of the IMU
/// samples in a bin against the wheels' heading change across it; bins where the robot was
/// handled ([`handled`]) left out and counted.
fn binned(gyro_t: &[i64], gyro_w: &[[f64; 3]], wheels: WheelYaw) -> (Vec<([f64; 3], f64)>, usize) {
    let (wheel_t, wheel_heading) = (wheels.t_ns, wheels.heading);
    let (Some(&g0), Some(&g1), Some(&w0), Some(&w1)) = (
        gyro_t.first(),
        gyro_t.last(),
        wheel_t.first(),
        wheel_t.last(),
    ) else {
        return (Vec::new(), 0);
    };
    let (t0, t1) = (g0.max(w0), g1.min(w1));
    if t1 <= t0 {
        return (Vec::new(), 0);
    }
    let bin_ns = (BIN_S * 1e9) as i64;
    let n = ((t1 - t0) / bin_ns) as usize;
    let mut sum = vec![[0.0f64; 3]; n];
    let mut count = vec![0u32; n];
    for (t, w) in gyro_t.iter().zip(gyro_w) {
        if *t < t0 || !w.iter().all(|v| v.is_finite()) {
            continue;
        }
        let k = ((t - t0) / bin_ns) as usize;
        if k < n {
            for a in 0..3 {
                sum[k][a] += w[a];
            }
            count[k] += 1;
        }
    }
    let gap = (MAX_WHEEL_GAP_S * 1e9) as i64;
    let mut out = Vec::new();
    let mut prev: Option<(usize, f64)> = None;
    for k in 0..n {
        if count[k] == 0 {
            prev = None;
            continue;
        }
        let a = t0 + k as i64 * bin_ns;
        let h0 = match prev {
            Some((pk, h)) if pk == k => Some(h),
            _ => interpolate(wheel_t, wheel_heading, a, gap),
        };
        let h1 = interpolate(wheel_t, wheel_heading, a + bin_ns, gap);
        if let Some(h1) = h1 {
            prev = Some((k + 1, h1));
        }
        if let (Some(h0), Some(h1)) = (h0, h1) {
            let c = count[k] as f64;
            let rate = sum[k].map(|s| s / c);
            let cap = |t| interpolate(wheel_t, wheels.capacity, t, gap);
            let capacity = match (cap(a), cap(a + bin_ns)) {
                (Some(c0), Some(c1)) => (c1 - c0) / BIN_S,
                _ => f64::INFINITY,
            };
            out.push((rate, (h1 - h0) / BIN_S, handled(rate, capacity)));
        }
    }
    let handled_bins = out.iter().filter(|p| p.2).count();
    // A gyro beyond the wheels in more than a fifth of the bins is not the robot handled but a
    // gyro that does not follow them (another unit, another robot): the correlations say so.
    let drop = handled_bins as f64 <= HANDLED_MAX_SHARE * out.len() as f64;
    let kept = out
        .into_iter()
        .filter(|p| !(drop && p.2))
        .map(|p| (p.0, p.1))
        .collect();
    (kept, if drop { handled_bins } else { 0 })
}

fn pearson(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len() as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx) * (a - mx);
        syy += (b - my) * (b - my);
    }
    if sxx <= 0.0 || syy <= 0.0 {
        0.0
    } else {
        sxy / (sxx * syy).sqrt()
    }
}

/// Finds the gyro's yaw axis from the data: the IMU's rates (`gyro_w`, IMU frame, at
/// `gyro_t`) against the heading the wheels give (`wheels`), leaving out the bins where the
/// IMU turned faster than the wheels allow (the robot turned or carried by hand: a hand turn
/// correlates with nothing the wheels did, and 30 of them at a test track's far ends took
/// z's correlation down to 0.44).
///
/// Each IMU axis's covariance with the wheels' yaw rate is the robot's up axis (in IMU
/// coordinates) times the yaw rate's variance, whatever the noise of the axes: their
/// direction is the yaw axis, tilts included. Correlations alone cannot tell the axes
/// apart (a 5° tilt correlates ≈ 1 on two axes when the noise is small), but they are what a
/// user can check, and are reported.
pub fn detect(
    gyro_t: &[i64],
    gyro_w: &[[f64; 3]],
    wheels: WheelYaw,
) -> Result<DataAxis, AxisError> {
    let (pairs, bins_handled) = binned(gyro_t, gyro_w, wheels);
    if pairs.len() < 20 {
        return Err(AxisError::NoOverlap {
            bins: pairs.len(),
            bin_s: BIN_S,
        });
    }
    let y: Vec<f64> = pairs.iter().map(|p| p.1).collect();
    let col = |a: usize| -> Vec<f64> { pairs.iter().map(|p| p.0[a]).collect() };
    let r = [0, 1, 2].map(|a| pearson(&col(a), &y));
    let correlations = Correlations {
        x: r[0],
        y: r[1],
        z: r[2],
    };
    let turned_rad: f64 = y.iter().map(|v| v.abs() * BIN_S).sum();
    if turned_rad < MIN_TURNING_RAD {
        return Err(AxisError::TooLittleTurning {
            turned_deg: turned_rad.to_degrees(),
            min_deg: MIN_TURNING_RAD.to_degrees(),
            correlations,
        });
    }
    let n = y.len() as f64;
    let my = y.iter().sum::<f64>() / n;
    let cov = Vector3::from([0, 1, 2].map(|a| {
        let x = col(a);
        let mx = x.iter().sum::<f64>() / n;
        x.iter()
            .zip(&y)
            .map(|(x, y)| (x - mx) * (y - my))
            .sum::<f64>()
            / n
    }));
    let combined = if cov.norm() > 0.0 {
        let u = cov.normalize();
        let proj: Vec<f64> = pairs.iter().map(|p| u.dot(&Vector3::from(p.0))).collect();
        pearson(&proj, &y)
    } else {
        0.0
    };
    if combined < MIN_CORRELATION {
        return Err(AxisError::NoMatch {
            correlations,
            combined,
            min_r: MIN_CORRELATION,
        });
    }
    let up = cov.normalize();
    let axis = SignedAxis::nearest(&up);
    let tilt_deg = up.angle(&axis.vector()).to_degrees();
    if tilt_deg > MAX_TILT_DEG {
        return Err(AxisError::BetweenAxes {
            correlations,
            nearest: axis,
            tilt_deg,
            max_tilt_deg: MAX_TILT_DEG,
        });
    }
    let mounting = if tilt_deg > MIN_TILT_DEG {
        Mounting::from_up(&up)
    } else {
        Mounting::from_axis(axis)
    };
    Ok(DataAxis {
        correlations,
        bins: pairs.len(),
        turned_rad,
        bins_handled,
        axis,
        mounting,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frames::rotation_from_rpy_deg;
    use approx::assert_relative_eq;

    #[test]
    fn axes_parse_print_and_rotate_their_axis_up() {
        for s in ["+x", "-x", "+y", "-y", "+z", "-z"] {
            let a = SignedAxis::parse(s).unwrap();
            assert_eq!(a.to_string(), s);
            assert_relative_eq!(a.rotation() * a.vector(), Vector3::z(), epsilon = 1e-12);
            let m = Mounting::from_axis(a);
            assert_eq!(m.axis(), a);
            assert!(m.tilt_deg() < 1e-6);
        }
        assert_eq!(SignedAxis::parse("Y").unwrap().to_string(), "+y");
        assert!(SignedAxis::parse("up").unwrap_err().contains("+x, -x"));
    }

    #[test]
    fn yaw_rate_is_the_body_z_component_of_the_rotated_rate() {
        // An IMU tilted 5° in roll and yawed 90° on the robot: a pure robot yaw rate w shows
        // on the IMU as Rᵀ·(0, 0, w); the mounting gives w back.
        let r = rotation_from_rpy_deg([5.0, 0.0, 90.0]);
        let m = Mounting { base_from_imu: r };
        let w_imu = r.inverse() * Vector3::new(0.0, 0.0, 0.7);
        assert_relative_eq!(
            m.yaw_rate([w_imu.x, w_imu.y, w_imu.z]),
            0.7,
            epsilon = 1e-12
        );
        assert_eq!(m.axis(), SignedAxis::PLUS_Z);
        assert_relative_eq!(m.tilt_deg(), 5.0, epsilon = 1e-9);
        // from_up recovers the yaw axis (not the yaw about it, which does not matter).
        let back = Mounting::from_up(&m.up_in_imu());
        assert_relative_eq!(back.up_in_imu(), m.up_in_imu(), epsilon = 1e-12);
    }

    fn yaw<'a>(t_ns: &'a [i64], heading: &'a [f64], capacity: &'a [f64]) -> WheelYaw<'a> {
        WheelYaw {
            t_ns,
            heading,
            capacity,
        }
    }

    /// The turn capacity of wheels that only spin on the spot: the heading's total variation.
    fn cap(h: &[f64]) -> Vec<f64> {
        let mut acc = 0.0;
        let mut out = vec![0.0];
        for p in h.windows(2) {
            acc += (p[1] - p[0]).abs();
            out.push(acc);
        }
        out
    }

    /// Wheels turning ±0.5 rad/s in 90° turns with stops; the IMU sees Rᵀ·(0, 0, w) plus
    /// noise `sd` on every axis.
    fn session(r: UnitQuaternion<f64>, sd: f64) -> (Vec<i64>, Vec<[f64; 3]>, Vec<i64>, Vec<f64>) {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(3);
        let noise = Normal::new(0.0, sd.max(1e-300)).unwrap();
        let rate = |t: f64| -> f64 {
            // 12 s cycle: 4 s still, π s turning (CCW or CW every other cycle), rest still.
            let c = (t / 12.0).floor() as i64;
            let s = t - 12.0 * c as f64;
            let sign = if c % 2 == 0 { 1.0 } else { -1.0 };
            if (4.0..4.0 + std::f64::consts::PI).contains(&s) {
                0.5 * sign
            } else {
                0.0
            }
        };
        let (mut gt, mut gw, mut wt, mut wh) = (vec![], vec![], vec![], vec![]);
        let mut h = 0.0;
        for k in 0..(120 * 100) {
            let t = k as f64 / 100.0;
            let w = r.inverse() * Vector3::new(0.0, 0.0, rate(t));
            gt.push((t * 1e9) as i64);
            gw.push([0, 1, 2].map(|a| w[a] + noise.sample(&mut rng)));
            h += rate(t) * 0.01;
            if k % 2 == 0 {
                wt.push((t * 1e9) as i64);
                wh.push(h);
            }
        }
        (gt, gw, wt, wh)
    }

    #[test]
    fn the_axis_and_sign_are_found_for_every_mounting() {
        for (rpy, want) in [
            ([0.0, 0.0, 0.0], "+z"),
            ([180.0, 0.0, 0.0], "-z"),
            ([90.0, 0.0, 0.0], "+y"),
            ([0.0, -90.0, 0.0], "+x"),
            ([0.0, 0.0, 90.0], "+z"),
            ([-90.0, 0.0, 30.0], "-y"),
        ] {
            let r = rotation_from_rpy_deg(rpy);
            let (gt, gw, wt, wh) = session(r, 0.003);
            let d = detect(&gt, &gw, yaw(&wt, &wh, &cap(&wh))).unwrap();
            assert_eq!(d.axis.to_string(), want, "{rpy:?}: {}", d.correlations);
            let best = d.correlations.as_array()[d.axis.index].abs();
            assert!(best > 0.95, "{rpy:?}: {}", d.correlations);
            // Exactly on an axis: no tilt made up from the noise.
            assert!(d.mounting.tilt_deg() < MIN_TILT_DEG, "{rpy:?}");
        }
    }

    #[test]
    fn hand_turns_while_the_wheels_are_still_are_left_out() {
        // Every 12 s cycle: the wheels' turn, then a hand turn of π/2 at 1 rad/s in the
        // stop (the gyro turns, the wheels do not). Without the rule, z correlates 0.6 and
        // the tilt is made up from the hand turns' scatter.
        let r = rotation_from_rpy_deg([180.0, 0.0, 0.0]);
        let (gt, mut gw, wt, wh) = session(r, 0.003);
        let mut hand = 0;
        for (t, w) in gt.iter().zip(gw.iter_mut()) {
            let s = (*t as f64 * 1e-9) % 12.0;
            if (8.0..8.0 + std::f64::consts::FRAC_PI_2).contains(&s) {
                let v = r.inverse() * Vector3::new(0.0, 0.0, 1.0);
                for a in 0..3 {
                    w[a] += v[a];
                }
                hand += 1;
            }
        }
        let all = detect(
            &gt,
            &gw,
            yaw(&wt, &wh, &wh.iter().map(|_| 0.0).collect::<Vec<_>>()),
        );
        // With no capacity given the wheels allow no turn anywhere: every turning bin is
        // "handled", more than a fifth, so nothing is left out (and z correlates worse).
        let all = all.unwrap();
        assert_eq!(all.bins_handled, 0);
        let d = detect(&gt, &gw, yaw(&wt, &wh, &cap(&wh))).unwrap();
        assert_eq!(d.axis.to_string(), "-z", "{}", d.correlations);
        assert!(d.correlations.z < -0.95, "{}", d.correlations);
        assert!(all.correlations.z > -0.8, "{}", all.correlations);
        // 10 hand turns of π/2 s: about 7.85 bins each.
        let want = hand as f64 / 100.0 / BIN_S;
        assert!(
            (d.bins_handled as f64 - want).abs() < 20.0,
            "{} vs {want}",
            d.bins_handled
        );
        assert!(d.mounting.tilt_deg() < MIN_TILT_DEG);
    }

    #[test]
    fn a_tilt_is_measured_from_the_covariances() {
        let r = rotation_from_rpy_deg([5.0, -3.0, 40.0]);
        let (gt, gw, wt, wh) = session(r, 0.003);
        let d = detect(&gt, &gw, yaw(&wt, &wh, &cap(&wh))).unwrap();
        assert_eq!(d.axis, SignedAxis::PLUS_Z);
        let truth = Mounting { base_from_imu: r };
        let err = d
            .mounting
            .up_in_imu()
            .angle(&truth.up_in_imu())
            .to_degrees();
        assert!(err < 0.1, "tilt off by {err}°");
    }

    #[test]
    fn no_clear_axis_is_refused_with_the_correlations() {
        // Halfway between +y and +z: both correlate 0.7.
        let r = rotation_from_rpy_deg([45.0, 0.0, 0.0]);
        let (gt, gw, wt, wh) = session(r, 0.003);
        let e = detect(&gt, &gw, yaw(&wt, &wh, &cap(&wh))).unwrap_err();
        let c = e.correlations().unwrap();
        assert!(c.y > 0.9 && c.z > 0.9, "{c}");
        assert!(e.to_string().contains("45° off the nearest axis"), "{e}");
        // A gyro that sees nothing of the robot's turning.
        let (gt, mut gw, wt, wh) = session(UnitQuaternion::identity(), 0.003);
        gw.iter_mut().for_each(|w| w[2] = w[0]);
        let e = detect(&gt, &gw, yaw(&wt, &wh, &cap(&wh))).unwrap_err();
        assert!(matches!(e, AxisError::NoMatch { .. }), "{e}");
        // Wheels that never turn.
        let still = vec![0.0; wh.len()];
        assert!(matches!(
            detect(&gt, &gw, yaw(&wt, &still, &still)),
            Err(AxisError::TooLittleTurning { .. })
        ));
        assert!(matches!(
            detect(&gt[..10], &gw[..10], yaw(&wt, &wh, &cap(&wh))),
            Err(AxisError::NoOverlap { .. })
        ));
    }
}
