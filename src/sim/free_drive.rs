//! Free driving for the trajectory method and the gyro method: random smooth paths (mixed
//! speed and turn rate, spot turns, reversing, stops, optional hand moves and carried
//! stretches) of a robot whose
//! true wheels differ from the nominal ones, sampled by wheel encoders, by a pose sensor
//! mounted off-centre (pose ℓ on the robot, white noise per sample, rate, stamp latency; can
//! be left out) and optionally by a gyro (rate, white noise density, bias, scale error).
//! Written as a ROS 2 MCAP (`/joint_states`, `/reference/pose`, `/imu`); its tuple file comes
//! from the same samples through [`crate::signals::intervals::build`], so both paths see
//! identical data.
//!
//! Skid-steer slip (optional): the robot turns as if its wheelbase were
//! b_eff = b·(base + per_radps·|ω|), ω the turn rate the wheels command, so a skid-steer's
//! effective track width rises with the turn rate; the along-track motion is unchanged.
//!
//! Motion: the commanded (v, ω) jumps to a new random target at exponential intervals (mean
//! `mean_segment_s`); the wheels follow it through a first-order lag (`smoothing_s`), so
//! the wheel rates are continuous. Within one integration step the wheel rates are constant
//! and the true pose moves on the exact arc, with floor noise of variance k·|Δs| on each
//! wheel's travel (paper eq. 10). The reference pose is (robot ⊕ ℓ) + N(0, σ) per sample,
//! stamped `latency_s` late.
//!
//! Handling: a hand move happens in a stop (wheels still; the robot pushed 0.2–0.5 m and turned
//! up to ±1 rad over 30 % of the stop). A carried stretch (`carries`) lifts the robot at an
//! evenly spaced time, whatever it is doing, and carries it 2–6 m over 4–10 s, turned up to
//! ±180° on the way (a smooth velocity profile); lifted while driving, its wheels spin freely
//! and run down (each with its own time constant, 0.3–1.5 s), lifted at a stop they stay still.
//! It is set down and stands for 1 s before driving on.

use super::mcap_out::{joint_state, pose_stamped, write_atomically};
use super::ros;
use super::session::{ticks_of, wrap_counter, ImuSample, JointSample, PoseSample};
use super::spec::{GyroSpec, SpecError};
use crate::estimate::trajectory::Params;
use crate::model::execute::NoiseConstants;
use crate::model::odometry::{exact_arc_step, wrap_angle};
use crate::model::{ErrorFactors, Geometry, Pose2, WheelParams};
use crate::signals::intervals::{build, IntervalOptions, IntervalSet};
use crate::signals::{PoseTrack, WheelTrack};
use anyhow::{Context, Result};
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use rand_pcg::Pcg64Mcg;
use serde::Serialize;
use std::f64::consts::TAU;
use std::io::{Seek, Write};
use std::path::Path;

/// Topic and frame of the GPS receiver.
pub const GPS_TOPIC: &str = "/gps/fix";
pub const GPS_FRAME: &str = "gps";
pub const GPS_TYPE: &str = "sensor_msgs/msg/NavSatFix";

/// A GPS receiver on the robot: `sensor_msgs/NavSatFix` on [`GPS_TOPIC`]. The simulated
/// world's x, y are east, north of `origin`; the antenna's error is white (per axis and fix)
/// plus a first-order Gauss–Markov term per axis (multipath: a wander over tens of seconds).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct GpsSpec {
    pub rate_hz: f64,
    /// White noise sd per axis, m.
    pub white_sd_m: f64,
    /// Gauss–Markov sd per axis, m, and its correlation time, s.
    pub markov_sd_m: f64,
    pub markov_tau_s: f64,
    /// Antenna position on the robot (x forward, y left), m.
    pub antenna_m: [f64; 2],
    /// Probability that a fix is not published.
    pub dropout_prob: f64,
    /// Latitude, longitude (degrees) and ellipsoidal height (m) of the world origin.
    pub origin: [f64; 3],
    /// Publish `position_covariance` (type DIAGONAL_KNOWN: white + correlated variance);
    /// false: type UNKNOWN, zeros.
    pub covariance: bool,
    pub fault: GpsFault,
}

/// Receiver faults for the bad-input tests.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum GpsFault {
    None,
    /// Status −1 (no fix) in every message, latitude and longitude NaN.
    NoFix,
    /// Every `n`th fix has NaN latitude and longitude (status still "fix").
    NanEvery(u32),
    /// The position never moves from the first fix.
    Frozen,
}

impl Default for GpsSpec {
    fn default() -> Self {
        GpsSpec {
            rate_hz: 5.0,
            white_sd_m: 0.8,
            markov_sd_m: 0.7,
            markov_tau_s: 60.0,
            antenna_m: [0.0, 0.0],
            dropout_prob: 0.01,
            origin: [48.137_154, 11.576_124, 520.0],
            covariance: true,
            fault: GpsFault::None,
        }
    }
}

/// One NavSatFix as published.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GpsSample {
    pub stamp_ns: u64,
    pub log_time_ns: u64,
    pub status: i8,
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_m: f64,
    pub covariance: [f64; 9],
    pub covariance_type: u8,
    /// True antenna position (east, north), m.
    pub true_enu: [f64; 2],
}

/// Topic of the reference sensor.
pub const REFERENCE_TOPIC: &str = "/reference/pose";
pub const REFERENCE_FRAME: &str = "odom";

/// What to simulate.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct FreeDriveSpec {
    pub geometry: Geometry,
    /// True systematic factors (Borenstein's parameterisation around the nominal geometry).
    pub factors: ErrorFactors,
    pub noise: NoiseConstants,
    pub duration_s: f64,
    pub max_speed_mps: f64,
    /// Targets of driving segments have speeds uniform in [this, 1]·`max_speed_mps`
    /// (negative: reversing sometimes; default −0.3).
    pub min_speed_frac: f64,
    pub max_turn_radps: f64,
    /// Mean time between new (v, ω) targets, s.
    pub mean_segment_s: f64,
    /// Time constant of the wheels following the target, s.
    pub smoothing_s: f64,
    /// Probability that a new target is a stop (v = ω = 0).
    pub stop_prob: f64,
    /// Probability that a new target is a spot turn (v = 0).
    pub spot_turn_prob: f64,
    /// Number of stops during which the robot is moved by hand (wheels still).
    pub hand_moves: usize,
    /// Number of times the robot is lifted and carried a few metres (see the module doc).
    pub carries: usize,
    /// Sensor pose on the robot (x forward, y left, θ CCW).
    pub sensor: Pose2,
    pub sensor_rate_hz: f64,
    pub sensor_pos_sd_m: f64,
    pub sensor_heading_sd_rad: f64,
    /// Header stamps of the sensor are this late, s.
    pub sensor_latency_s: f64,
    pub encoder_rate_hz: f64,
    pub counter_bits: u32,
    /// Integration rate of the true motion, Hz.
    pub rate_hz: f64,
    pub start_time_ns: u64,
    pub seed: u64,
    /// A gyro on `/imu` (None: no IMU).
    pub gyro: Option<GyroSpec>,
    /// The IMU's mounting: imu_link's roll, pitch, yaw in base_link, degrees (tf's
    /// convention); its three rates are the robot's rotation seen in that frame, x and y with
    /// their own noise and bias (as [`super::MountingSpec::imu_rpy_deg`]). `None`: z up, only
    /// the z rate published.
    pub imu_rpy_deg: Option<[f64; 3]>,
    /// Declare base_link → imu_link (with `imu_rpy_deg`) in `/tf_static`.
    pub declare_imu: bool,
    /// Declare base_link → the GPS antenna's frame (at `gps.antenna_m`) in `/tf_static`.
    pub declare_gps: bool,
    /// Write the pose reference (false: wheels and IMU only).
    pub reference: bool,
    /// Standstill at the start, s.
    pub initial_standstill_s: f64,
    /// Skid-steer slip (None: the wheels roll without lateral slip).
    pub skid: Option<SkidSlip>,
    /// A controller deadband: when stopping, the wheels come to rest once both are slower
    /// than 1 cm/s (false: the first-order lag decays until 1e-4, a creep of seconds).
    pub deadband: bool,
    /// True distance scale E_s: both true radii are the Borenstein radii × this (the
    /// wheelbase kept). 1 = no scale error.
    pub e_s: f64,
    /// A GPS receiver on `/gps/fix` (None: none).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gps: Option<GpsSpec>,
}

/// Effective wheelbase of a skid-steer robot: b_eff = b·(base + per_radps·|ω|).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SkidSlip {
    pub base: f64,
    pub per_radps: f64,
}

impl SkidSlip {
    /// b_eff / b at the commanded turn rate ω.
    pub fn factor(&self, turn_rate_radps: f64) -> f64 {
        self.base + self.per_radps * turn_rate_radps.abs()
    }
}

impl Default for FreeDriveSpec {
    fn default() -> Self {
        FreeDriveSpec {
            geometry: Geometry::PAPER,
            factors: ErrorFactors {
                e_b: 0.980,
                e_d: 0.992,
            },
            noise: NoiseConstants::equal(1.69e-6),
            duration_s: 900.0,
            max_speed_mps: 0.4,
            min_speed_frac: -0.3,
            max_turn_radps: 0.8,
            mean_segment_s: 3.0,
            smoothing_s: 0.6,
            stop_prob: 0.1,
            spot_turn_prob: 0.1,
            hand_moves: 0,
            carries: 0,
            sensor: Pose2::new(0.2, -0.1, 20f64.to_radians()),
            sensor_rate_hz: 20.0,
            sensor_pos_sd_m: 0.0005,
            sensor_heading_sd_rad: 0.05f64.to_radians(),
            sensor_latency_s: 0.0,
            encoder_rate_hz: 50.0,
            counter_bits: 32,
            rate_hz: 200.0,
            start_time_ns: 1_765_584_000_000_000_000,
            seed: 1,
            gyro: None,
            imu_rpy_deg: None,
            declare_imu: false,
            declare_gps: false,
            reference: true,
            initial_standstill_s: 1.0,
            skid: None,
            deadband: false,
            e_s: 1.0,
            gps: None,
        }
    }
}

impl FreeDriveSpec {
    /// Outdoor driving (`simulate --free-drive --outdoor`): forward at 0.45–1.5 m/s, turns
    /// and spot turns ≤ 0.1 rad/s, targets every 15 s, few stops and spot turns.
    pub fn outdoor(self) -> Self {
        FreeDriveSpec {
            max_speed_mps: 1.5,
            min_speed_frac: 0.3,
            max_turn_radps: 0.1,
            mean_segment_s: 15.0,
            stop_prob: 0.05,
            spot_turn_prob: 0.05,
            ..self
        }
    }

    pub fn truth_wheels(&self) -> WheelParams {
        let t = WheelParams::from_factors(&self.geometry, self.factors);
        WheelParams {
            r_right: t.r_right * self.e_s,
            r_left: t.r_left * self.e_s,
            ..t
        }
    }

    /// The IMU's mounting as the session writers take it (no ground-truth lever arm: the
    /// free drive's pose sensor is [`FreeDriveSpec::sensor`]).
    pub fn mounting(&self) -> super::MountingSpec {
        super::MountingSpec {
            imu_rpy_deg: self.imu_rpy_deg,
            declare_imu: self.declare_imu,
            gps_antenna_m: self
                .gps
                .as_ref()
                .filter(|_| self.declare_gps)
                .map(|g| g.antenna_m),
            ..Default::default()
        }
    }

    /// The true parameters the trajectory method estimates.
    pub fn truth(&self) -> Params {
        let w = self.truth_wheels();
        Params {
            r_left: w.r_left,
            r_right: w.r_right,
            wheelbase: w.wheelbase,
            sensor_x: self.sensor.x,
            sensor_y: self.sensor.y,
            sensor_theta: wrap_angle(self.sensor.theta),
        }
    }

    pub fn validate(&self) -> Result<(), SpecError> {
        self.validate_motion()?;
        self.validate_sampling()?;
        self.validate_imu()?;
        super::spec::positive(self.e_s, "E_s")?;
        if let Some(g) = &self.gps {
            validate_gps(g)?;
        }
        self.validate_hardware()
    }

    /// The geometry, the true factors, the duration and the driving.
    fn validate_motion(&self) -> Result<(), SpecError> {
        self.geometry.validate()?;
        use super::spec::{non_negative as nonneg, positive as pos};
        pos(self.factors.e_b, "E_b")?;
        pos(self.factors.e_d, "E_d")?;
        pos(self.duration_s, "duration")?;
        if self.duration_s > 86_400.0 {
            return Err(SpecError::Duration(self.duration_s));
        }
        pos(self.max_speed_mps, "speed")?;
        if !(self.min_speed_frac >= -1.0 && self.min_speed_frac < 1.0) {
            return Err(SpecError::Invalid(
                "the least speed fraction must be in [-1, 1)",
            ));
        }
        pos(self.max_turn_radps, "turn rate")?;
        pos(self.mean_segment_s, "segment time")?;
        nonneg(self.smoothing_s, "smoothing")?;
        if self.carries as f64 * 20.0 > self.duration_s {
            return Err(SpecError::Invalid(
                "at most one carried stretch per 20 s of driving",
            ));
        }
        Ok(())
    }

    /// The rates, the sensor's noise and latency, the floor noise, the target probabilities
    /// and the initial standstill.
    fn validate_sampling(&self) -> Result<(), SpecError> {
        use super::spec::{non_negative as nonneg, positive as pos, probability};
        pos(self.sensor_rate_hz, "sensor rate")?;
        pos(self.encoder_rate_hz, "encoder rate")?;
        pos(self.rate_hz, "integration rate")?;
        if self.sensor_rate_hz > 1000.0 || self.encoder_rate_hz > 1000.0 || self.rate_hz > 5000.0 {
            return Err(SpecError::Rates);
        }
        nonneg(self.sensor_pos_sd_m, "sensor position sd")?;
        nonneg(self.sensor_heading_sd_rad, "sensor heading sd")?;
        nonneg(self.sensor_latency_s, "sensor latency")?;
        nonneg(self.noise.k_r, "k_r")?;
        nonneg(self.noise.k_l, "k_l")?;
        probability(self.stop_prob, "stop probability")?;
        probability(self.spot_turn_prob, "spot-turn probability")?;
        nonneg(self.initial_standstill_s, "initial standstill")?;
        Ok(())
    }

    /// The IMU's mounting, the initial standstill within the duration, the gyro.
    fn validate_imu(&self) -> Result<(), SpecError> {
        use super::spec::{non_negative as nonneg, positive as pos};
        if let Some(r) = self.imu_rpy_deg {
            if !r.iter().all(|v| v.is_finite() && v.abs() <= 360.0) {
                return Err(SpecError::ImuRpy(r));
            }
        }
        if self.initial_standstill_s >= self.duration_s {
            return Err(SpecError::Invalid(
                "the initial standstill must be shorter than the duration",
            ));
        }
        if let Some(g) = &self.gyro {
            pos(g.rate_hz, "IMU rate")?;
            if g.rate_hz > 2000.0 {
                return Err(SpecError::Invalid("IMU rate must be ≤ 2 kHz"));
            }
            nonneg(g.noise_density, "gyro noise density")?;
            if !g.time_offset_s.is_finite() || g.time_offset_s.abs() > 1.0 {
                return Err(SpecError::Invalid(
                    "the IMU's time offset must be finite and within ±1 s",
                ));
            }
            if !g.bias_radps.is_finite() || !g.scale_error.is_finite() || g.scale_error <= -1.0 {
                return Err(SpecError::Invalid(
                    "gyro bias must be finite and the scale error above -1",
                ));
            }
        }
        Ok(())
    }

    /// The skid-steer slip, the counter width and the sensor's pose.
    fn validate_hardware(&self) -> Result<(), SpecError> {
        use super::spec::{non_negative as nonneg, positive as pos};
        if let Some(k) = &self.skid {
            pos(k.base, "skid base factor")?;
            nonneg(k.per_radps, "skid factor per rad/s")?;
        }
        if ![16, 32, 64].contains(&self.counter_bits) {
            return Err(SpecError::CounterBits(self.counter_bits));
        }
        if !(self.sensor.x.is_finite()
            && self.sensor.y.is_finite()
            && self.sensor.theta.is_finite())
        {
            return Err(SpecError::SensorPose);
        }
        Ok(())
    }
}

/// The GPS receiver's rate, noise, dropout probability, antenna and origin.
fn validate_gps(g: &GpsSpec) -> Result<(), SpecError> {
    use super::spec::{non_negative as nonneg, positive as pos, probability};
    pos(g.rate_hz, "GPS rate")?;
    if g.rate_hz > 100.0 {
        return Err(SpecError::Invalid("GPS rate must be ≤ 100 Hz"));
    }
    nonneg(g.white_sd_m, "GPS white noise")?;
    nonneg(g.markov_sd_m, "GPS correlated noise")?;
    pos(g.markov_tau_s, "GPS correlation time")?;
    probability(g.dropout_prob, "GPS dropout probability")?;
    if !(g.antenna_m.iter().all(|v| v.is_finite())
        && g.origin[0].abs() < 89.0
        && g.origin[1].abs() <= 180.0
        && g.origin[2].is_finite())
    {
        return Err(SpecError::Invalid(
            "GPS antenna must be finite and the origin a latitude within ±89°, a longitude within ±180°",
        ));
    }
    Ok(())
}

/// A simulated free-driving session.
#[derive(Clone, Debug)]
pub struct FreeDrive {
    pub spec: FreeDriveSpec,
    pub joints: Vec<JointSample>,
    /// Reference sensor samples (pose of the sensor in `odom`).
    pub reference: Vec<PoseSample>,
    /// True robot pose at every reference sample (for plots and checks).
    pub true_robot: Vec<Pose2>,
    /// Gyro samples (empty without `spec.gyro`).
    pub imu: Vec<ImuSample>,
    /// (start, end) of each hand move, s since the start.
    pub hand_moves_s: Vec<(f64, f64)>,
    /// (start, end) of each carried stretch, s since the start.
    pub carries_s: Vec<(f64, f64)>,
    /// GPS fixes (empty without `spec.gps`).
    pub gps: Vec<GpsSample>,
}

fn gauss<R: Rng>(rng: &mut R, sd: f64) -> f64 {
    if sd == 0.0 {
        0.0
    } else {
        sd * rng.sample::<f64, _>(StandardNormal)
    }
}

/// The NavSatFix message of one simulated fix (frame `GPS_FRAME`).
fn nav_sat_fix(s: &GpsSample) -> ros::NavSatFix {
    ros::NavSatFix {
        header: ros::Header {
            stamp: ros::Time::from_ns(s.stamp_ns),
            frame_id: GPS_FRAME.into(),
        },
        status: ros::NavSatStatus {
            status: s.status,
            service: 1,
        },
        latitude: s.lat_deg,
        longitude: s.lon_deg,
        altitude: s.alt_m,
        position_covariance: s.covariance,
        position_covariance_type: s.covariance_type,
    }
}

/// The random streams of a free drive, one per purpose, each drawn in its own order.
struct Streams {
    motion: Pcg64Mcg,
    floor: Pcg64Mcg,
    sensor: Pcg64Mcg,
    gyro: Pcg64Mcg,
    gps: Pcg64Mcg,
    /// The x and y axes' own noise and bias, drawn only for a mounted IMU (its own stream:
    /// the z samples stay those of an unmounted IMU).
    gyro_axes: Pcg64Mcg,
}

impl Streams {
    /// The streams of `seed`, and the two encoders' tick offsets (their own stream).
    fn new(seed: u64) -> (Self, [f64; 2]) {
        let mut enc = Pcg64Mcg::seed_from_u64(seed ^ 0xE1C0_0003);
        let offsets: [f64; 2] = [enc.random(), enc.random()];
        let streams = Streams {
            motion: Pcg64Mcg::seed_from_u64(seed ^ 0x5EED_F00D),
            floor: Pcg64Mcg::seed_from_u64(seed ^ 0xF100_0001),
            sensor: Pcg64Mcg::seed_from_u64(seed ^ 0x5E05_0002),
            gyro: Pcg64Mcg::seed_from_u64(seed ^ 0x6170_0004),
            gps: Pcg64Mcg::seed_from_u64(seed ^ 0x6B50_0005),
            gyro_axes: Pcg64Mcg::seed_from_u64(seed ^ 0x6170_0005),
        };
        (streams, offsets)
    }
}

/// The commanded motion: the target (v, ω), when the next one is due, and the hand moves.
struct Planner {
    tv: f64,
    tw: f64,
    next_target: f64,
    /// Hand moves: during the first `hand_moves` stops long enough, from 25 % to 75 % of it.
    hand_left: usize,
    /// (start, end, world velocity) of the last hand move.
    hand: Option<(f64, f64, Pose2)>,
    hand_moves_s: Vec<(f64, f64)>,
    /// Carried stretches: the times they are due, the one under way (start, end, mean
    /// world velocity: displacement and turn over the duration) and those done.
    carry_due: Vec<f64>,
    carry: Option<(f64, f64, Pose2)>,
    carries_s: Vec<(f64, f64)>,
}

impl Planner {
    /// The standstill at the start.
    fn new(spec: &FreeDriveSpec) -> Self {
        Planner {
            tv: 0.0,
            tw: 0.0,
            next_target: spec.initial_standstill_s.max(1.0),
            hand_left: spec.hand_moves,
            hand: None,
            hand_moves_s: Vec::new(),
            carry_due: (0..spec.carries)
                .rev()
                .map(|i| spec.duration_s * (i as f64 + 0.5) / spec.carries as f64)
                .collect(),
            carry: None,
            carries_s: Vec::new(),
        }
    }

    /// A carried stretch from t0 when one is due and none is under way (true when one
    /// starts): the displacement, the turn and the duration drawn from `motion`; the target
    /// is a stop until 1 s after it ends.
    fn start_carry(&mut self, t0: f64, motion: &mut Pcg64Mcg) -> bool {
        let due = self.carry_due.last().is_some_and(|&t| t0 >= t);
        if !due || self.carry.is_some_and(|c| t0 < c.1) || self.hand_velocity(t0).is_some() {
            return false;
        }
        self.carry_due.pop();
        let len = motion.random_range(4.0..10.0);
        let d = motion.random_range(2.0..6.0);
        let dir: f64 = motion.random_range(0.0..TAU);
        let rot = motion.random_range(-1.0..1.0) * std::f64::consts::PI;
        let (a, b) = (t0, t0 + len);
        self.carry = Some((
            a,
            b,
            Pose2::new(d * dir.cos() / len, d * dir.sin() / len, rot / len),
        ));
        self.carries_s.push((a, b));
        self.tv = 0.0;
        self.tw = 0.0;
        self.next_target = b + 1.0;
        true
    }

    /// Whether a carried stretch is under way at t0.
    fn carried(&self, t0: f64) -> bool {
        self.carry.is_some_and(|(a, b, _)| t0 >= a && t0 < b)
    }

    /// At a step starting at t0, a new target when one is due: a stop, a spot turn or
    /// driving, for a segment of random length (drawn from `motion`).
    fn update(&mut self, spec: &FreeDriveSpec, t0: f64, motion: &mut Pcg64Mcg) {
        if t0 >= self.next_target {
            self.draw_target(spec, t0, motion);
        }
    }

    /// A new target at t0 (drawn from `motion`): see [`Planner::update`].
    fn draw_target(&mut self, spec: &FreeDriveSpec, t0: f64, motion: &mut Pcg64Mcg) {
        let u: f64 = motion.random();
        let seg = -spec.mean_segment_s * (1.0 - motion.random::<f64>()).ln();
        let seg = seg.clamp(0.3, 5.0 * spec.mean_segment_s);
        if u < spec.stop_prob {
            self.stop(t0, seg, motion);
        } else if u < spec.stop_prob + spec.spot_turn_prob {
            self.tv = 0.0;
            self.tw = motion.random_range(-1.0..1.0) * spec.max_turn_radps;
            self.next_target = t0 + seg;
        } else {
            self.tv = motion.random_range(spec.min_speed_frac..1.0) * spec.max_speed_mps;
            self.tw = motion.random_range(-1.0..1.0) * spec.max_turn_radps;
            self.next_target = t0 + seg;
        }
    }

    /// A stop from t0 (at least `seg`), with a hand move in it while any are left.
    fn stop(&mut self, t0: f64, seg: f64, motion: &mut Pcg64Mcg) {
        self.tv = 0.0;
        self.tw = 0.0;
        let stop = seg.max(if self.hand_left > 0 { 5.0 } else { 1.0 });
        if self.hand_left > 0 {
            self.hand_left -= 1;
            let (a, b) = (t0 + 0.5 * stop, t0 + 0.8 * stop);
            let d = motion.random_range(0.2..0.5);
            let dir: f64 = motion.random_range(0.0..TAU);
            let rot = motion.random_range(-1.0..1.0);
            let len = b - a;
            self.hand = Some((
                a,
                b,
                Pose2::new(d * dir.cos() / len, d * dir.sin() / len, rot / len),
            ));
            self.hand_moves_s.push((a, b));
        }
        self.next_target = t0 + stop;
    }

    /// The world velocity of a hand move or a carried stretch under way at t0 (a carry's
    /// mean velocity shaped by 1 − cos, so that it starts and ends at rest).
    fn hand_velocity(&self, t0: f64) -> Option<Pose2> {
        let hand = self
            .hand
            .filter(|(a, b, _)| t0 >= *a && t0 < *b)
            .map(|h| h.2);
        hand.or_else(|| {
            self.carry
                .filter(|(a, b, _)| t0 >= *a && t0 < *b)
                .map(|(a, b, v)| {
                    let f = 1.0 - (TAU * (t0 - a) / (b - a)).cos();
                    Pose2::new(v.x * f, v.y * f, v.theta * f)
                })
        })
    }
}

/// One integration step from its start state: the wheels' angle increments and the true
/// travel (with floor noise) on the effective wheelbase, or a hand move's velocity.
struct Step {
    t0: f64,
    dt: f64,
    pose: Pose2,
    phi_l: f64,
    phi_r: f64,
    dphi_l: f64,
    dphi_r: f64,
    /// True travel with floor noise of each wheel over the step, m.
    s_r: f64,
    s_l: f64,
    b_eff: f64,
    hand_vel: Option<Pose2>,
    /// Commanded wheel rates, rad/s.
    rate_l: f64,
    rate_r: f64,
}

impl Step {
    /// True pose and wheel angles (left, right) at the fraction f of the step.
    fn state_at(&self, f: f64) -> (Pose2, f64, f64) {
        let (pose, dt) = (self.pose, self.dt);
        let p = match self.hand_vel {
            Some(hv) => Pose2::new(
                pose.x + hv.x * f * dt,
                pose.y + hv.y * f * dt,
                pose.theta + hv.theta * f * dt,
            ),
            None => exact_arc_step(pose, f * self.s_r, f * self.s_l, self.b_eff),
        };
        (
            p,
            self.phi_l + f * self.dphi_l,
            self.phi_r + f * self.dphi_r,
        )
    }

    /// The fraction of the step at time ts (clamped to it).
    fn fraction(&self, ts: f64) -> f64 {
        ((ts - self.t0) / self.dt).clamp(0.0, 1.0)
    }
}

/// The stamp of time t (s since `start_ns`), ns.
fn stamp_ns(start_ns: u64, t: f64) -> u64 {
    start_ns + (t * 1e9).round() as u64
}

/// A receiver fault applied to a fix (the `published`-th, from 1): (status, lat, lon).
fn apply_fault(
    fault: GpsFault,
    published: u64,
    frozen: &mut Option<(f64, f64, f64)>,
    (lat, lon, alt): (f64, f64, f64),
) -> (i8, f64, f64) {
    match fault {
        GpsFault::None => (0, lat, lon),
        GpsFault::NoFix => (-1, f64::NAN, f64::NAN),
        GpsFault::NanEvery(k) => {
            if k > 0 && published.is_multiple_of(k as u64) {
                (0, f64::NAN, f64::NAN)
            } else {
                (0, lat, lon)
            }
        }
        GpsFault::Frozen => {
            let fz = *frozen.get_or_insert((lat, lon, alt));
            (0, fz.0, fz.1)
        }
    }
}

/// The published covariance and its type: diagonal white + correlated variance (4× up), or
/// unknown zeros.
fn gps_covariance(g: &GpsSpec) -> ([f64; 9], u8) {
    let var = g.white_sd_m.powi(2) + g.markov_sd_m.powi(2);
    if g.covariance {
        ([var, 0.0, 0.0, 0.0, var, 0.0, 0.0, 0.0, 4.0 * var], 2)
    } else {
        ([0.0; 9], 0)
    }
}

/// The GPS receiver's state: the world's geodetic frame, the next fix, the Gauss–Markov
/// error per axis and a frozen position.
struct GpsState {
    spec: GpsSpec,
    frame: crate::model::geodesy::EnuFrame,
    next: u64,
    gm: [f64; 2],
    frozen: Option<(f64, f64, f64)>,
}

impl GpsState {
    /// The receiver at the start, its Gauss–Markov state drawn from its stationary
    /// distribution.
    fn new(g: GpsSpec, rng: &mut Pcg64Mcg) -> Self {
        let frame = crate::model::geodesy::EnuFrame::new(crate::model::geodesy::Geodetic::new(
            g.origin[0],
            g.origin[1],
            g.origin[2],
        ));
        let gm = [gauss(rng, g.markov_sd_m), gauss(rng, g.markov_sd_m)];
        GpsState {
            spec: g,
            frame,
            next: 0,
            gm,
            frozen: None,
        }
    }

    /// The fixes due in the step up to t1 (stamped from `start_ns`), appended to `out`.
    fn sample(
        &mut self,
        st: &Step,
        t1: f64,
        rng: &mut Pcg64Mcg,
        start_ns: u64,
        out: &mut Vec<GpsSample>,
    ) {
        let g = self.spec;
        let phi = (-1.0 / (g.rate_hz * g.markov_tau_s)).exp();
        while (self.next as f64) / g.rate_hz <= t1 + 1e-12 {
            let ts = self.next as f64 / g.rate_hz;
            self.next += 1;
            let (p, _, _) = st.state_at(st.fraction(ts));
            let a = p.compose(&Pose2::new(g.antenna_m[0], g.antenna_m[1], 0.0));
            if ts > 0.0 {
                let innov = (1.0 - phi * phi).sqrt() * g.markov_sd_m;
                self.gm = [
                    phi * self.gm[0] + gauss(rng, innov),
                    phi * self.gm[1] + gauss(rng, innov),
                ];
            }
            let e = a.x + self.gm[0] + gauss(rng, g.white_sd_m);
            let n = a.y + self.gm[1] + gauss(rng, g.white_sd_m);
            if rng.random::<f64>() < g.dropout_prob {
                continue;
            }
            let geo = self.frame.geodetic([e, n, 0.0]);
            let alt = geo.alt_m;
            let published = out.len() as u64 + 1;
            let (status, lat, lon) = apply_fault(
                g.fault,
                published,
                &mut self.frozen,
                (geo.lat_deg, geo.lon_deg, alt),
            );
            let (covariance, covariance_type) = gps_covariance(&g);
            let stamp = stamp_ns(start_ns, ts);
            out.push(GpsSample {
                stamp_ns: stamp,
                log_time_ns: stamp + 3_000_000,
                status,
                lat_deg: lat,
                lon_deg: lon,
                alt_m: alt,
                covariance,
                covariance_type,
                true_enu: [a.x, a.y],
            });
        }
    }
}

/// A free drive under way: the streams, the state at the current step and the samples so far.
struct Sim<'a> {
    spec: &'a FreeDriveSpec,
    rng: Streams,
    belief: WheelParams,
    truth: WheelParams,
    offsets: [f64; 2],
    tick: f64,
    dt: f64,
    lag: f64,
    planner: Planner,
    pose: Pose2,
    /// The wheels' (v, ω).
    v: f64,
    w: f64,
    /// Lifted: the wheels' free rates (left, right, rad/s) and their run-down time constants.
    spin: Option<[f64; 4]>,
    phi_l: f64,
    phi_r: f64,
    next_joint: u64,
    next_ref: u64,
    next_imu: u64,
    imu_theta: f64,
    gps_state: Option<GpsState>,
    joints: Vec<JointSample>,
    reference: Vec<PoseSample>,
    true_robot: Vec<Pose2>,
    imu: Vec<ImuSample>,
    gps: Vec<GpsSample>,
}

impl<'a> Sim<'a> {
    /// The drive at its start (streams seeded, the GPS's correlated error drawn).
    fn new(spec: &'a FreeDriveSpec) -> Self {
        let (mut rng, offsets) = Streams::new(spec.seed);
        let gps_state = spec.gps.map(|g| GpsState::new(g, &mut rng.gps));
        let dt = 1.0 / spec.rate_hz;
        let pose = Pose2::new(1.0, -2.0, 0.3);
        Sim {
            spec,
            rng,
            belief: WheelParams::nominal(&spec.geometry),
            truth: spec.truth_wheels(),
            offsets,
            tick: TAU / spec.geometry.ticks_per_rev,
            dt,
            lag: if spec.smoothing_s > 0.0 {
                1.0 - (-dt / spec.smoothing_s).exp()
            } else {
                1.0
            },
            planner: Planner::new(spec),
            pose,
            v: 0.0,
            w: 0.0,
            spin: None,
            phi_l: 0.0,
            phi_r: 0.0,
            next_joint: 0,
            next_ref: 0,
            next_imu: 0,
            imu_theta: pose.theta,
            gps_state,
            joints: Vec::new(),
            reference: Vec::new(),
            true_robot: Vec::new(),
            imu: Vec::new(),
            gps: Vec::new(),
        }
    }

    /// The stamp of time t (s since the start), ns.
    fn to_ns(&self, t: f64) -> u64 {
        stamp_ns(self.spec.start_time_ns, t)
    }

    /// The wheels' (v, ω) following the target through the lag: still during a hand move,
    /// at rest once slow enough when stopping.
    fn follow(&mut self, hand: bool) {
        let (spec, tv, tw) = (self.spec, self.planner.tv, self.planner.tw);
        self.v += self.lag * (tv - self.v);
        self.w += self.lag * (tw - self.w);
        if hand {
            self.v = 0.0;
            self.w = 0.0;
        }
        let (v, w) = (self.v, self.w);
        let resting = if spec.deadband {
            v.abs() + 0.5 * w.abs() * self.belief.wheelbase < 0.01
        } else {
            v.abs() < 1e-4 && w.abs() < 1e-4
        };
        if tv == 0.0 && tw == 0.0 && resting {
            self.v = 0.0;
            self.w = 0.0;
        }
    }

    /// The step from t0: commanded wheel rates through the belief (nominal) geometry, the
    /// true travel with floor noise, the skid-steer's effective wheelbase.
    fn integrate(&mut self, t0: f64, hand_vel: Option<Pose2>) -> Step {
        let (spec, belief, truth, dt) = (self.spec, &self.belief, &self.truth, self.dt);
        let (v, w) = (self.v, self.w);
        let (rate_r, rate_l) = match &mut self.spin {
            // Lifted: each wheel runs down freely (exactly over the step).
            Some([l, r, tau_l, tau_r]) => {
                let (r0, l0) = (*r, *l);
                // Friction stops a free wheel once it is slow.
                let run_down = |w: f64, tau: f64| {
                    let w = w * (-dt / tau).exp();
                    if w.abs() < 0.05 {
                        0.0
                    } else {
                        w
                    }
                };
                *r = run_down(*r, *tau_r);
                *l = run_down(*l, *tau_l);
                ((r0 - *r) * *tau_r / dt, (l0 - *l) * *tau_l / dt)
            }
            None => (
                (v + 0.5 * w * belief.wheelbase) / belief.r_right,
                (v - 0.5 * w * belief.wheelbase) / belief.r_left,
            ),
        };
        let (dphi_r, dphi_l) = (rate_r * dt, rate_l * dt);
        let ds_r = truth.r_right * dphi_r;
        let ds_l = truth.r_left * dphi_l;
        let ns_r = gauss(&mut self.rng.floor, (spec.noise.k_r * ds_r.abs()).sqrt());
        let ns_l = gauss(&mut self.rng.floor, (spec.noise.k_l * ds_l.abs()).sqrt());
        // Skid-steer: the robot turns as if on the wider effective wheelbase.
        let b_eff = match &spec.skid {
            Some(k) => truth.wheelbase * k.factor((ds_r - ds_l) / truth.wheelbase / dt),
            None => truth.wheelbase,
        };
        Step {
            t0,
            dt,
            pose: self.pose,
            phi_l: self.phi_l,
            phi_r: self.phi_r,
            dphi_l,
            dphi_r,
            s_r: ds_r + ns_r,
            s_l: ds_l + ns_l,
            b_eff,
            hand_vel,
            rate_l,
            rate_r,
        }
    }

    /// The joint states due in the step up to t1 (wheels are still during a hand move: the
    /// target is a stop then).
    fn sample_joints(&mut self, st: &Step, t1: f64) {
        let spec = self.spec;
        let n_ticks = spec.geometry.ticks_per_rev;
        while (self.next_joint as f64) / spec.encoder_rate_hz <= t1 + 1e-12 {
            let ts = self.next_joint as f64 / spec.encoder_rate_hz;
            let (_, pl, pr) = st.state_at(st.fraction(ts));
            let ticks = [
                ticks_of(pl, n_ticks, self.offsets[0]),
                ticks_of(pr, n_ticks, self.offsets[1]),
            ];
            let stamp = self.to_ns(ts);
            let tick = self.tick;
            self.joints.push(JointSample {
                stamp_ns: stamp,
                log_time_ns: stamp + 1_000_000,
                right_first: false,
                ticks,
                position: ticks.map(|t| wrap_counter(t, spec.counter_bits) as f64 * tick),
                velocity: [st.rate_l, st.rate_r],
            });
            self.next_joint += 1;
        }
    }

    /// The reference poses due in the step up to t1 (the sensor's pose with white noise,
    /// stamped late by the latency), and the true robot poses at them.
    fn sample_reference(&mut self, st: &Step, t1: f64) {
        let spec = self.spec;
        while spec.reference && (self.next_ref as f64) / spec.sensor_rate_hz <= t1 + 1e-12 {
            let ts = self.next_ref as f64 / spec.sensor_rate_hz;
            let (p, _, _) = st.state_at(st.fraction(ts));
            let s = p.compose(&spec.sensor);
            let sensor = &mut self.rng.sensor;
            let meas = Pose2::new(
                s.x + gauss(sensor, spec.sensor_pos_sd_m),
                s.y + gauss(sensor, spec.sensor_pos_sd_m),
                wrap_angle(s.theta + gauss(sensor, spec.sensor_heading_sd_rad)),
            );
            let stamp = self.to_ns(ts + spec.sensor_latency_s);
            self.reference.push(PoseSample {
                stamp_ns: stamp,
                log_time_ns: stamp + 2_000_000,
                pose: meas,
                outlier: false,
            });
            self.true_robot.push(p);
            self.next_ref += 1;
        }
    }

    /// The GPS fixes due in the step up to t1.
    fn sample_gps(&mut self, st: &Step, t1: f64) {
        if let Some(g) = &mut self.gps_state {
            let start_ns = self.spec.start_time_ns;
            g.sample(st, t1, &mut self.rng.gps, start_ns, &mut self.gps);
        }
    }

    /// The gyro samples due in the step up to t1: the rate averaged over the sample period
    /// ending at the sample (an IMU's anti-aliased output), so Σ z / rate telescopes to the
    /// true heading change.
    fn sample_imu(&mut self, st: &Step, t1: f64) {
        let spec = self.spec;
        let Some(g) = &spec.gyro else {
            return;
        };
        let sd = g.noise_density * g.rate_hz.sqrt();
        while (self.next_imu as f64) / g.rate_hz <= t1 + 1e-12 {
            let ts = self.next_imu as f64 / g.rate_hz;
            let (p, _, _) = st.state_at(st.fraction(ts));
            let rate = (p.theta - self.imu_theta) * g.rate_hz;
            self.imu_theta = p.theta;
            let stamp = self.to_ns(ts + g.time_offset_s);
            let yaw_rate =
                (1.0 + g.scale_error) * rate + g.bias_radps + gauss(&mut self.rng.gyro, sd);
            let body_xy = if spec.imu_rpy_deg.is_some() {
                let axes = &mut self.rng.gyro_axes;
                [
                    0.6 * g.bias_radps + gauss(axes, sd),
                    -0.4 * g.bias_radps + gauss(axes, sd),
                ]
            } else {
                [0.0; 2]
            };
            self.imu.push(ImuSample {
                stamp_ns: stamp,
                log_time_ns: stamp + 1_500_000,
                yaw_rate,
                true_yaw_rate: rate,
                noise_sd: sd,
                body_xy,
            });
            self.next_imu += 1;
        }
    }

    /// Step k: a new target when due, the wheels following it, the motion over the step and
    /// the samples whose time falls in (t0, t0 + dt] given the step's start state.
    fn step(&mut self, k: u64) {
        let t0 = k as f64 * self.dt;
        self.planner.update(self.spec, t0, &mut self.rng.motion);
        if self.planner.start_carry(t0, &mut self.rng.motion) {
            // Lifted: the wheels spin on at their rates and run down (still when they were).
            let b = self.belief.wheelbase;
            let m = &mut self.rng.motion;
            self.spin = Some([
                (self.v - 0.5 * self.w * b) / self.belief.r_left,
                (self.v + 0.5 * self.w * b) / self.belief.r_right,
                m.random_range(0.3..1.5),
                m.random_range(0.3..1.5),
            ]);
            self.v = 0.0;
            self.w = 0.0;
        }
        if !self.planner.carried(t0) {
            self.spin = None;
        }
        let hand_vel = self.planner.hand_velocity(t0);
        self.follow(hand_vel.is_some());
        let st = self.integrate(t0, hand_vel);
        let t1 = t0 + self.dt;
        self.sample_joints(&st, t1);
        self.sample_reference(&st, t1);
        self.sample_gps(&st, t1);
        self.sample_imu(&st, t1);
        let (p, pl, pr) = st.state_at(1.0);
        self.pose = p;
        self.phi_l = pl;
        self.phi_r = pr;
    }

    /// The session simulated.
    fn finish(self) -> FreeDrive {
        FreeDrive {
            spec: *self.spec,
            joints: self.joints,
            reference: self.reference,
            true_robot: self.true_robot,
            imu: self.imu,
            hand_moves_s: self.planner.hand_moves_s,
            carries_s: self.planner.carries_s,
            gps: self.gps,
        }
    }
}

/// Runs the simulation (deterministic for `spec.seed`).
pub fn simulate_free_drive(spec: &FreeDriveSpec) -> FreeDrive {
    let mut sim = Sim::new(spec);
    let steps = (spec.duration_s * spec.rate_hz).ceil() as u64;
    for k in 0..steps {
        sim.step(k);
    }
    sim.finish()
}

impl FreeDrive {
    /// The wheel and reference tracks as a recording's extraction gives them (positions
    /// unwrapped back from the wrapped counter; reference yaw as published).
    pub fn tracks(&self) -> (WheelTrack, PoseTrack) {
        let tick = TAU / self.spec.geometry.ticks_per_rev;
        let unwrap = |k: usize| -> Vec<f64> {
            let raw: Vec<i64> = self.joints.iter().map(|j| j.ticks[k]).collect();
            raw.iter().map(|&t| t as f64 * tick).collect()
        };
        let wheels = WheelTrack {
            t_ns: self.joints.iter().map(|j| j.stamp_ns as i64).collect(),
            left_rad: unwrap(0),
            right_rad: unwrap(1),
        };
        let r = PoseTrack {
            t_ns: self.reference.iter().map(|s| s.stamp_ns as i64).collect(),
            x: self.reference.iter().map(|s| s.pose.x).collect(),
            y: self.reference.iter().map(|s| s.pose.y).collect(),
            yaw: self.reference.iter().map(|s| s.pose.theta).collect(),
        };
        (wheels, r)
    }

    /// The signals a recording of this session gives (wheels, the gyro if any; the reference
    /// as the trajectory method's moving reference if written; no ground truth).
    pub fn signals(&self) -> crate::calibrate::measure::Signals {
        let (wheels, reference) = self.tracks();
        let gyro = (!self.imu.is_empty()).then(|| crate::signals::GyroTrack {
            t_ns: self.imu.iter().map(|s| s.stamp_ns as i64).collect(),
            rate: self.imu.iter().map(|s| s.yaw_rate).collect(),
        });
        crate::calibrate::measure::Signals {
            wheels,
            gyro,
            truth: None,
            reference: (!reference.is_empty()).then_some(reference),
            gps: self.gps_track(),
        }
    }

    /// The GPS as a recording's extraction gives it (fixes without a fix or with NaN
    /// coordinates dropped and counted; None without a GPS).
    pub fn gps_track(&self) -> Option<crate::signals::GpsTrack> {
        self.spec.gps?;
        let mut t = crate::signals::GpsTrack {
            topic: GPS_TOPIC.into(),
            files: "(simulated)".into(),
            messages: self.gps.len(),
            ..Default::default()
        };
        for s in &self.gps {
            if s.status < 0 {
                t.no_fix += 1;
                continue;
            }
            if !crate::model::geodesy::Geodetic::new(s.lat_deg, s.lon_deg, s.alt_m).is_valid() {
                t.non_finite += 1;
                continue;
            }
            let known = s.covariance_type > 0;
            let var = |x: f64| if known && x > 0.0 { x } else { f64::NAN };
            t.t_ns.push(s.stamp_ns as i64);
            t.lat_deg.push(s.lat_deg);
            t.lon_deg.push(s.lon_deg);
            t.alt_m.push(s.alt_m);
            t.var_east.push(var(s.covariance[0]));
            t.var_north.push(var(s.covariance[4]));
        }
        Some(t)
    }

    /// Intervals as the recording path builds them (latency taken as known: `o.latency_s`).
    pub fn intervals(&self, o: &IntervalOptions) -> IntervalSet {
        let (w, r) = self.tracks();
        build(&w, &r, o)
    }

    /// Log time of the latched static transforms: that of the first joint state, IMU sample,
    /// reference pose or GPS fix (the start without any), so they come before every message.
    fn first_log_time(&self) -> u64 {
        [
            self.joints.first().map(|s| s.log_time_ns),
            self.imu.first().map(|s| s.log_time_ns),
            self.reference.first().map(|s| s.log_time_ns),
            self.gps.first().map(|s| s.log_time_ns),
        ]
        .into_iter()
        .flatten()
        .min()
        .unwrap_or(self.spec.start_time_ns)
    }

    /// All messages in log-time order: (log time, topic: 0 joints, 1 reference, 2 IMU,
    /// 3 GPS; index in its samples).
    fn message_order(&self) -> Vec<(u64, u8, usize)> {
        let mut order: Vec<(u64, u8, usize)> = Vec::new();
        order.extend(
            self.joints
                .iter()
                .enumerate()
                .map(|(i, s)| (s.log_time_ns, 0, i)),
        );
        order.extend(
            self.reference
                .iter()
                .enumerate()
                .map(|(i, s)| (s.log_time_ns, 1, i)),
        );
        order.extend(
            self.imu
                .iter()
                .enumerate()
                .map(|(i, s)| (s.log_time_ns, 2, i)),
        );
        order.extend(
            self.gps
                .iter()
                .enumerate()
                .map(|(i, s)| (s.log_time_ns, 3, i)),
        );
        order.sort_unstable();
        order
    }

    /// Writes the session as a ROS 2 MCAP into a seekable sink: (joint states, reference
    /// poses) written (and the IMU samples, `self.imu.len()`).
    pub fn write_mcap<W: Write + Seek>(&self, sink: W) -> Result<(usize, usize)> {
        use super::mcap_out::{
            Ros2Writer, IMU_TOPIC, IMU_TYPE, JOINT_TOPIC, JOINT_TYPE, POSE_TYPE,
        };
        let mut w = Ros2Writer::new(sink)?;
        let ch_joint = w.channel(JOINT_TYPE, &ros::joint_state_definition(), JOINT_TOPIC)?;
        let ch_ref = if self.spec.reference {
            Some(w.channel(POSE_TYPE, &ros::pose_stamped_definition(), REFERENCE_TOPIC)?)
        } else {
            None
        };
        let ch_imu = if self.imu.is_empty() {
            None
        } else {
            Some(w.channel(IMU_TYPE, &ros::imu_definition(), IMU_TOPIC)?)
        };
        let ch_gps = if self.gps.is_empty() {
            None
        } else {
            Some(w.channel(GPS_TYPE, &ros::nav_sat_fix_definition(), GPS_TOPIC)?)
        };
        let mounting = self.spec.mounting();
        let tf = super::mcap_out::static_transforms(&mounting);
        if !tf.is_empty() {
            // Latched: one message before everything else.
            w.tf_static(self.first_log_time(), &tf)?;
        }
        for (log_time, topic, i) in self.message_order() {
            match (topic, ch_ref, ch_imu) {
                (0, _, _) => w.write(ch_joint, log_time, &joint_state(&self.joints[i]))?,
                (1, Some(ch), _) => {
                    let mut m = pose_stamped(&self.reference[i]);
                    m.header.frame_id = REFERENCE_FRAME.into();
                    w.write(ch, log_time, &m)?;
                }
                (2, _, Some(ch)) => w.write(
                    ch,
                    log_time,
                    &super::mcap_out::imu_mounted(&self.imu[i], &mounting),
                )?,
                (3, _, _) => {
                    if let Some(ch) = ch_gps {
                        w.write(ch, log_time, &nav_sat_fix(&self.gps[i]))?;
                    }
                }
                _ => continue,
            }
        }
        w.finish()?;
        Ok((self.joints.len(), self.reference.len()))
    }

    /// Writes the MCAP file atomically.
    pub fn write_mcap_file(&self, path: &Path, force: bool) -> Result<(usize, usize)> {
        write_atomically(path, force, |w| self.write_mcap(w))
            .with_context(|| format!("writing {}", path.display()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_free_reference_is_the_mounted_sensor_and_wheels_are_consistent() {
        let spec = FreeDriveSpec {
            duration_s: 60.0,
            noise: NoiseConstants::ZERO,
            sensor_pos_sd_m: 0.0,
            sensor_heading_sd_rad: 0.0,
            ..FreeDriveSpec::default()
        };
        let d = simulate_free_drive(&spec);
        assert_eq!(d.reference.len(), 1201);
        assert_eq!(d.joints.len(), 3001);
        for (s, p) in d.reference.iter().zip(&d.true_robot) {
            let back = s.pose.relative_to(p);
            assert!((back.x - spec.sensor.x).abs() < 1e-9);
            assert!((back.y - spec.sensor.y).abs() < 1e-9);
            assert!(wrap_angle(back.theta - spec.sensor.theta).abs() < 1e-9);
        }
        // Mixed motion: some turning, some straight, some stops.
        let set = d.intervals(&IntervalOptions::default());
        assert!(set.intervals.len() > 50, "{}", set.intervals.len());
        let turning = set
            .intervals
            .iter()
            .filter(|i| i.sm[2].abs() > 0.05)
            .count();
        assert!(turning > 10 && turning < set.intervals.len());
    }

    #[test]
    fn carried_stretches_move_the_robot_metres_with_the_wheels_spinning_down() {
        let spec = FreeDriveSpec {
            duration_s: 300.0,
            carries: 4,
            gyro: Some(GyroSpec {
                rate_hz: 100.0,
                noise_density: 0.0,
                bias_radps: 0.0,
                scale_error: 0.0,
                time_offset_s: 0.0,
            }),
            ..FreeDriveSpec::default()
        };
        let d = simulate_free_drive(&spec);
        assert_eq!(d.carries_s.len(), 4);
        let wheels = |t: f64| {
            let k = d
                .joints
                .partition_point(|j| j.stamp_ns < stamp_ns(spec.start_time_ns, t));
            d.joints[k].position
        };
        let pose = |t: f64| d.true_robot[(t * spec.sensor_rate_hz).round() as usize];
        let mut spun = 0;
        for (k, &(a, b)) in d.carries_s.iter().enumerate() {
            // Evenly spread, 4-10 s long.
            assert!((a - 75.0 * (k as f64 + 0.5)).abs() < 0.01, "{a}");
            assert!((4.0..=10.0).contains(&(b - a)), "{a}..{b}");
            // Carried 2-6 m; the wheels run down (or never spun): less in the second half than
            // in the first, still at the end.
            let (p, q) = (pose(a), pose(b));
            let dist = (q.x - p.x).hypot(q.y - p.y);
            assert!((1.99..6.01).contains(&dist), "carried {dist} m");
            let mid = 0.5 * (a + b);
            let (w0, w1, w2) = (wheels(a), wheels(mid), wheels(b - 0.05));
            for i in 0..2 {
                let (first, second) = ((w1[i] - w0[i]).abs(), (w2[i] - w1[i]).abs());
                assert!(second <= 0.5 * first + 1e-3, "{first} then {second}");
            }
            let w3 = wheels(b + 0.9);
            assert!((w3[0] - w2[0]).abs() < 0.05 && (w3[1] - w2[1]).abs() < 0.05);
            if (w1[0] - w0[0]).abs() > 0.05 {
                spun += 1;
            }
            // The gyro sees the carry's turn.
            let turn: f64 = d
                .imu
                .iter()
                .filter(|s| {
                    let t = (s.stamp_ns - spec.start_time_ns) as f64 * 1e-9;
                    t > a && t <= b + 0.01
                })
                .map(|s| s.true_yaw_rate / 100.0)
                .sum();
            assert!((turn - wrap_angle(q.theta - p.theta)).abs() < 0.05 || turn.abs() > 3.0);
        }
        // Lifted while driving (the robot drives 80 % of the time): its wheels ran on.
        assert!(spun >= 1, "no carry started while driving");
    }

    #[test]
    fn hand_moves_are_seen_by_the_reference_only() {
        let spec = FreeDriveSpec {
            duration_s: 300.0,
            hand_moves: 3,
            stop_prob: 0.3,
            ..FreeDriveSpec::default()
        };
        let d = simulate_free_drive(&spec);
        assert_eq!(d.hand_moves_s.len(), 3);
        let set = d.intervals(&IntervalOptions::default());
        assert_eq!(set.hand_moves, 3, "{:?}", set.left_out);
        assert!(set.stops > 0);
    }
}
