//! What to simulate: robot, noise, motion, the list of runs, sensors, timing and field
//! conditions. Every field has a default that follows the paper (see [`SessionSpec::paper`]).

use crate::model::execute::{Motion, NoiseConstants};
use crate::model::{ErrorFactors, Geometry, Pose2, Protocol, WheelParams};
use serde::{Deserialize, Serialize};

/// Incremental wheel encoders, published as `sensor_msgs/JointState` positions in rad.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EncoderSpec {
    /// Publishing rate in Hz.
    pub rate_hz: f64,
    /// Width of the tick counter in bits (16, 32 or 64). The counter is two's-complement
    /// signed and wraps; the published position is `wrapped_ticks · 2π / ticks_per_rev`.
    pub counter_bits: u32,
    /// How the encoders are published (default: one JointState with both wheels).
    #[serde(default, skip_serializing_if = "EncoderLayout::is_joint_state")]
    pub layout: EncoderLayout,
}

/// How the simulator publishes the wheel encoders: the same samples, the message layouts
/// robots use.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EncoderLayout {
    /// `/joint_states`: sensor_msgs/JointState with both wheels' positions and velocities.
    #[default]
    JointState,
    /// `/wheel_left/joint_states` and `/wheel_right/joint_states`: a JointState per wheel,
    /// each with its one joint, stamped alike.
    TwoTopics,
    /// `/lwheel` and `/rwheel`: std_msgs/Int16 tick counters (no header, wrapping every
    /// 65 536 ticks), the right's message recorded 1 ms after the left's.
    Int16Wrap,
    /// `/joint_states` with velocities only (no positions).
    Velocity,
    /// `/joint_states` with the left wheel's position and velocity negated (its encoder
    /// mounted mirrored).
    MirroredLeft,
    /// `/sensor_state`: turtlebot3_msgs/SensorState, int32 `left_encoder`/`right_encoder`.
    Turtlebot3,
    /// `/mobile_base/sensors/core`: kobuki_msgs/SensorState, uint16 counters that wrap.
    Kobuki,
}

impl EncoderLayout {
    pub fn is_joint_state(&self) -> bool {
        *self == EncoderLayout::JointState
    }

    /// The encoder topics written, as the summary names them.
    pub fn topics(self) -> &'static str {
        match self {
            EncoderLayout::JointState | EncoderLayout::Velocity | EncoderLayout::MirroredLeft => {
                "/joint_states"
            }
            EncoderLayout::TwoTopics => "/wheel_left/joint_states + /wheel_right/joint_states",
            EncoderLayout::Int16Wrap => "/lwheel + /rwheel",
            EncoderLayout::Turtlebot3 => "/sensor_state",
            EncoderLayout::Kobuki => "/mobile_base/sensors/core",
        }
    }
}

/// Rate gyro about +z, published as `sensor_msgs/Imu` `angular_velocity.z`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GyroSpec {
    pub rate_hz: f64,
    /// White rate noise density in rad/s/√Hz; the per-sample standard deviation is
    /// `density · √rate_hz`.
    pub noise_density: f64,
    /// Constant bias in rad/s.
    pub bias_radps: f64,
    /// Scale-factor error: the gyro reports (1 + scale_error) × the true rate (MEMS gyros:
    /// 10⁻³ to 10⁻²). 0 by default.
    #[serde(default)]
    pub scale_error: f64,
    /// The IMU's clock minus the encoders', s: its header stamps are this much later than
    /// the sample's time (0 by default). Each rate is the average over the sample period
    /// ending at the sample, so the IMU's effective offset is this plus half a period.
    #[serde(default)]
    pub time_offset_s: f64,
}

/// External ground truth (STARGAZER-like), published as `geometry_msgs/PoseStamped` in `map`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GroundTruthSpec {
    pub rate_hz: f64,
    /// Standard deviation of each position coordinate, m.
    pub position_sd_m: f64,
    /// Standard deviation of the heading, rad.
    pub heading_sd_rad: f64,
    /// Probability that a sample is missing.
    pub dropout_prob: f64,
    /// Probability that a sample is a gross outlier.
    pub outlier_prob: f64,
    /// Size of an outlier's position jump, m (random direction).
    pub outlier_jump_m: f64,
    /// Write the ground truth (false: a session of wheels and IMU only, `simulate
    /// --no-ground-truth`; the motion and the other sensors are the same).
    #[serde(default = "published_default")]
    pub published: bool,
}

fn published_default() -> bool {
    true
}

/// Timestamps: header stamps jitter around the true sample time; the log time (MCAP
/// log_time = publish_time) is later than the stamp by a latency.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TimingSpec {
    /// Recording start (time of the first sample) in ns since the Unix epoch.
    pub start_time_ns: u64,
    /// Standard deviation of the header stamp around the true sample time, s.
    pub stamp_jitter_s: f64,
    /// log_time = header stamp + latency + |N(0, stamp_jitter)|, s (always after the stamp).
    pub latency_s: f64,
}

/// How the IMU and the ground-truth sensor sit on the robot, and whether `/tf_static` says
/// so. The default is the paper's robot as the simulator always wrote it: a z-up IMU that
/// publishes only its z rate, the ground truth at the axle midpoint, no `/tf_static`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MountingSpec {
    /// The IMU frame's orientation in base_link (roll, pitch, yaw in degrees, tf's
    /// convention): its three rates are the robot's rotation seen in that frame, each axis
    /// with its own noise and bias. `None`: z up, only the z rate published.
    pub imu_rpy_deg: Option<[f64; 3]>,
    /// The ground-truth sensor's position in base_link (x forward, y left), m: the published
    /// pose is the sensor's. `None`: at the axle midpoint.
    pub gt_lever_arm_m: Option<[f64; 2]>,
    /// Declare base_link → imu_link (when `imu_rpy_deg` is set) in `/tf_static`.
    pub declare_imu: bool,
    /// Declare base_link → stargazer_link (when `gt_lever_arm_m` is set) in `/tf_static`.
    pub declare_ground_truth: bool,
    /// A wrong declaration: what `/tf_static` says instead of `imu_rpy_deg` (tests of the
    /// disagreement between tf and the data).
    #[serde(default)]
    pub imu_declared_rpy_deg: Option<[f64; 3]>,
    /// A wrong declaration: what `/tf_static` says instead of `gt_lever_arm_m`.
    #[serde(default)]
    pub gt_declared_lever_arm_m: Option<[f64; 2]>,
    /// Declare base_link → the GPS antenna's frame at this position (x forward, y left, m)
    /// in `/tf_static` (free driving with a GPS).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gps_antenna_m: Option<[f64; 2]>,
}

impl MountingSpec {
    /// Whether the recording has a `/tf_static` topic.
    pub fn writes_tf_static(&self) -> bool {
        (self.declare_imu && self.imu_rpy_deg.is_some())
            || (self.declare_ground_truth && self.gt_lever_arm_m.is_some())
            || self.gps_antenna_m.is_some()
    }
}

/// Field conditions for robustness tests; all off by default.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FieldConditions {
    /// Between runs the robot is lifted and carried back to the home pose (with placement
    /// noise) during the inter-run stop: gyro and ground truth see the motion, wheels do not.
    pub carried_between_runs: bool,
    /// During stops longer than 2 s each encoder reading rocks by −1, 0 or +1 tick.
    pub rocking: bool,
    /// The JointState publisher restarts in the stop before the middle run: 2 s without
    /// messages, after which the joints are listed in the other order.
    pub publisher_restart: bool,
    /// Probability that any message on any topic is dropped.
    pub drop_prob: f64,
    /// In every stop between runs the robot is pushed and turned by hand (0.2–0.5 m, 10–40°,
    /// wheels still) instead of staying where the run ended.
    #[serde(default)]
    pub hand_moves: bool,
    /// Between runs the operator drives the robot with a joystick along a curve (arcs
    /// without stops), then stops.
    #[serde(default)]
    pub transits: bool,
    /// Number of aborted attempts, alternately a square stopped after 2 sides and a line cut
    /// short at 40 %; each is followed by a carry back to where it started.
    #[serde(default)]
    pub aborted_runs: usize,
}

/// Counts and sizes of the calibration runs, in driving order: standstill, back-and-forth
/// runs, alternating CW/CCW squares, verification polygons (CCW).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Protocols {
    /// Initial standstill, s (gyro bias, ground-truth noise).
    pub standstill_s: f64,
    /// Number of back-and-forth runs and the line length, m.
    pub back_and_forth: usize,
    pub line_m: f64,
    pub protocol: Protocol,
    /// Number of square runs *per direction* and the side, m.
    pub squares: usize,
    pub side_m: f64,
    /// Number of verification polygon runs, their number of sides and side length, m.
    pub verification: usize,
    pub verification_sides: usize,
    pub verification_side_m: f64,
    /// Stop after every leg or turn, s.
    pub leg_stop_s: f64,
    /// Stop after every run, s.
    pub run_stop_s: f64,
    /// Stop at the far end of a back-and-forth line (between forth and back), s; the leg
    /// stop when unset.
    #[serde(default)]
    pub far_end_stop_s: Option<f64>,
    /// Measurement pause at every corner of a polygon, s; the leg stop when unset.
    #[serde(default)]
    pub corner_stop_s: Option<f64>,
    /// Number of lone straight runs (forth only, then the robot is carried back), driven
    /// after the back-and-forth runs, on the line length.
    #[serde(default)]
    pub straight_runs: usize,
}

/// Everything needed to simulate a calibration session, deterministically for a seed.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SessionSpec {
    pub geometry: Geometry,
    /// True systematic factors (Borenstein's parameterisation around the nominal geometry).
    pub factors: ErrorFactors,
    /// What the robot believes about itself (commands and integrates with it).
    pub belief: WheelParams,
    pub noise: NoiseConstants,
    /// Speeds; `rate_hz` is the internal integration rate of the true motion.
    pub motion: Motion,
    pub protocols: Protocols,
    /// Home pose of the robot in the `map` frame (start of the session).
    pub start_pose: Pose2,
    /// Placement noise when the robot is carried back (field condition): sd of x/y (m) and
    /// heading (rad).
    pub placement_sd_m: f64,
    pub placement_sd_rad: f64,
    pub encoder: EncoderSpec,
    pub gyro: GyroSpec,
    pub ground_truth: GroundTruthSpec,
    pub timing: TimingSpec,
    pub field: FieldConditions,
    pub seed: u64,
    /// True distance scale E_s: true mean wheel radius / nominal (both wheels, and the
    /// wheelbase kept, so turns scale too). 1 = no scale error.
    #[serde(default = "one")]
    pub e_s: f64,
    /// Sensor mountings and their declaration in `/tf_static`.
    #[serde(default)]
    pub mounting: MountingSpec,
}

fn one() -> f64 {
    1.0
}

impl SessionSpec {
    /// The paper's robot and experimental values (E_b 0.980, E_d 0.992, √k = 0.0013 m^½) and
    /// calibration session: 20 s standstill, 30 back-and-forth runs on 10 m (turn-around),
    /// 5 CW + 5 CCW runs on a 4 m square, one 5 m CCW triangle for verification.
    pub fn paper() -> SessionSpec {
        let geometry = Geometry::PAPER;
        SessionSpec {
            geometry,
            factors: ErrorFactors {
                e_b: 0.980,
                e_d: 0.992,
            },
            belief: WheelParams::nominal(&geometry),
            noise: NoiseConstants::equal(1.69e-6),
            motion: Motion {
                speed_mps: 0.2,
                turn_rate_radps: 0.5,
                rate_hz: 100.0,
            },
            protocols: Protocols {
                standstill_s: 20.0,
                back_and_forth: 30,
                line_m: 10.0,
                protocol: Protocol::TurnAround,
                squares: 5,
                side_m: 4.0,
                verification: 1,
                verification_sides: 3,
                verification_side_m: 5.0,
                leg_stop_s: 1.5,
                run_stop_s: 5.0,
                far_end_stop_s: None,
                corner_stop_s: None,
                straight_runs: 0,
            },
            start_pose: Pose2::new(2.0, 1.0, 0.25),
            placement_sd_m: 0.005,
            placement_sd_rad: 0.5f64.to_radians(),
            encoder: EncoderSpec {
                rate_hz: 50.0,
                counter_bits: 32,
                layout: EncoderLayout::JointState,
            },
            gyro: GyroSpec {
                rate_hz: 100.0,
                noise_density: 0.0003,
                bias_radps: 1e-4,
                scale_error: 0.0,
                time_offset_s: 0.0,
            },
            ground_truth: GroundTruthSpec {
                rate_hz: 10.0,
                position_sd_m: 0.005,
                heading_sd_rad: 0.2f64.to_radians(),
                dropout_prob: 0.01,
                outlier_prob: 0.002,
                outlier_jump_m: 0.5,
                published: true,
            },
            timing: TimingSpec {
                start_time_ns: 1_765_584_000_000_000_000, // 2025-12-13T00:00:00Z
                stamp_jitter_s: 0.001,
                latency_s: 0.002,
            },
            field: FieldConditions::default(),
            seed: 1,
            e_s: 1.0,
            mounting: MountingSpec::default(),
        }
    }

    /// The same session with every random effect switched off: no floor noise, no sensor
    /// noise, bias, dropouts, outliers or jitter. Encoders still quantise.
    pub fn noise_free(mut self) -> SessionSpec {
        self.noise = NoiseConstants::ZERO;
        self.gyro.noise_density = 0.0;
        self.gyro.bias_radps = 0.0;
        self.ground_truth.position_sd_m = 0.0;
        self.ground_truth.heading_sd_rad = 0.0;
        self.ground_truth.dropout_prob = 0.0;
        self.ground_truth.outlier_prob = 0.0;
        self.timing.stamp_jitter_s = 0.0;
        self.placement_sd_m = 0.0;
        self.placement_sd_rad = 0.0;
        self.field.drop_prob = 0.0;
        self
    }

    /// True wheel parameters from the geometry and factors.
    pub fn truth(&self) -> WheelParams {
        let t = WheelParams::from_factors(&self.geometry, self.factors);
        WheelParams {
            r_right: t.r_right * self.e_s,
            r_left: t.r_left * self.e_s,
            ..t
        }
    }

    /// Checks the values a user can set and says what is wrong.
    pub fn validate(&self) -> Result<(), SpecError> {
        self.geometry.validate()?;
        let (pos, nonneg, prob) = (positive, non_negative, probability);
        pos(self.factors.e_b, "E_b")?;
        pos(self.factors.e_d, "E_d")?;
        pos(self.e_s, "E_s")?;
        if let Some(v) = self.protocols.far_end_stop_s {
            nonneg(v, "far-end stop")?;
        }
        if let Some(v) = self.protocols.corner_stop_s {
            nonneg(v, "corner stop")?;
        }
        nonneg(self.noise.k_r, "k_r")?;
        nonneg(self.noise.k_l, "k_l")?;
        pos(self.motion.speed_mps, "speed")?;
        pos(self.motion.turn_rate_radps, "turn rate")?;
        pos(self.motion.rate_hz, "integration rate")?;
        pos(self.encoder.rate_hz, "encoder rate")?;
        pos(self.gyro.rate_hz, "gyro rate")?;
        pos(self.ground_truth.rate_hz, "ground-truth rate")?;
        let p = &self.protocols;
        nonneg(p.standstill_s, "standstill")?;
        nonneg(p.leg_stop_s, "leg stop")?;
        nonneg(p.run_stop_s, "run stop")?;
        if p.back_and_forth > 0 {
            pos(p.line_m, "line length")?;
        }
        if p.squares > 0 {
            pos(p.side_m, "square side")?;
        }
        if p.verification > 0 {
            pos(p.verification_side_m, "verification side")?;
            if p.verification_sides < 3 {
                return Err(SpecError::VerificationSides(p.verification_sides));
            }
        }
        if ![16, 32, 64].contains(&self.encoder.counter_bits) {
            return Err(SpecError::CounterBits(self.encoder.counter_bits));
        }
        nonneg(self.gyro.noise_density, "gyro noise density")?;
        if !self.gyro.time_offset_s.is_finite() || self.gyro.time_offset_s.abs() > 1.0 {
            return Err(SpecError::Invalid(
                "the IMU's time offset must be finite and within ±1 s",
            ));
        }
        if self.gyro.scale_error.is_nan() || self.gyro.scale_error.abs() >= 0.5 {
            return Err(SpecError::GyroScale(self.gyro.scale_error));
        }
        nonneg(self.ground_truth.position_sd_m, "ground-truth position sd")?;
        nonneg(self.ground_truth.heading_sd_rad, "ground-truth heading sd")?;
        prob(
            self.ground_truth.dropout_prob,
            "ground-truth dropout probability",
        )?;
        prob(
            self.ground_truth.outlier_prob,
            "ground-truth outlier probability",
        )?;
        prob(self.field.drop_prob, "message drop probability")?;
        if let Some(r) = self.mounting.imu_rpy_deg {
            if !r.iter().all(|v| v.is_finite() && v.abs() <= 360.0) {
                return Err(SpecError::ImuRpy(r));
            }
        }
        if let Some(l) = self.mounting.gt_lever_arm_m {
            if !l.iter().all(|v| v.is_finite() && v.abs() <= 5.0) {
                return Err(SpecError::LeverArm(l));
            }
        }
        nonneg(self.timing.stamp_jitter_s, "stamp jitter")?;
        nonneg(self.timing.latency_s, "latency")?;
        Ok(())
    }
}

/// A simulation setting out of range; the message names the setting and the value.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SpecError {
    #[error(transparent)]
    Geometry(#[from] crate::model::GeometryError),
    #[error("{what} must be > 0 (got {value})")]
    NotPositive { what: &'static str, value: f64 },
    #[error("{what} must be ≥ 0 (got {value})")]
    Negative { what: &'static str, value: f64 },
    #[error("{what} must be in [0, 1) (got {value})")]
    NotProbability { what: &'static str, value: f64 },
    #[error("a verification polygon needs at least 3 sides (got {0})")]
    VerificationSides(usize),
    #[error("encoder counter width must be 16, 32 or 64 bits (got {0})")]
    CounterBits(u32),
    #[error("gyro scale error must be finite and within ±0.5 (got {0})")]
    GyroScale(f64),
    #[error("duration must be at most one day (got {0} s)")]
    Duration(f64),
    #[error("sensor and encoder rates must be ≤ 1 kHz, integration ≤ 5 kHz")]
    Rates,
    #[error("sensor pose must be finite")]
    SensorPose,
    #[error("IMU roll, pitch, yaw must be finite degrees within ±360 (got {0:?})")]
    ImuRpy([f64; 3]),
    #[error("ground-truth lever arm must be within ±5 m (got {0:?})")]
    LeverArm([f64; 2]),
    /// A setting that breaks a rule of its own, said in the message.
    #[error("{0}")]
    Invalid(&'static str),
}

/// `v` is finite and > 0, else an error naming `what`.
pub(crate) fn positive(v: f64, what: &'static str) -> Result<(), SpecError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(SpecError::NotPositive { what, value: v })
    }
}

/// `v` is finite and ≥ 0, else an error naming `what`.
pub(crate) fn non_negative(v: f64, what: &'static str) -> Result<(), SpecError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(SpecError::Negative { what, value: v })
    }
}

/// `v` is a probability in [0, 1), else an error naming `what`.
pub(crate) fn probability(v: f64, what: &'static str) -> Result<(), SpecError> {
    if (0.0..1.0).contains(&v) {
        Ok(())
    } else {
        Err(SpecError::NotProbability { what, value: v })
    }
}

impl Default for SessionSpec {
    fn default() -> Self {
        SessionSpec::paper()
    }
}
