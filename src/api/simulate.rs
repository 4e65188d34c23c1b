//! `simulate`: a calibration session, free driving or a fleet written as ROS 2 MCAP
//! recordings, with their options (a clap struct the command and the Python binding parse
//! with) and the input checks, returning the summary document `simulate --json` prints.

use std::path::PathBuf;

use anyhow::{Context, Result};
use rayon::prelude::*;

use crate::model::execute::NoiseConstants;
use crate::model::{ErrorFactors, Pose2, Protocol};
use crate::signals::intervals::IntervalOptions;
use crate::sim::fleet::{short_session, Change, FleetSpec};
use crate::sim::free_drive::{simulate_free_drive, FreeDriveSpec, SkidSlip, REFERENCE_TOPIC};
use crate::sim::spec::GyroSpec;
use crate::sim::SessionSpec;
use crate::{Error, ErrorKind};

/// Return protocol of the back-and-forth runs.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProtocolArg {
    /// Forward, spot turn of 180°, forward back.
    TurnAround,
    /// Forward, then backward in reverse.
    Reverse,
    /// Forward, turned 180° by hand (wheels still), forward back.
    HandTurn,
}

/// How `simulate` publishes the wheel encoders ([`crate::sim::EncoderLayout`]).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum EncoderLayoutArg {
    JointState,
    TwoTopics,
    Int16Wrap,
    Velocity,
    MirroredLeft,
    Turtlebot3,
    Kobuki,
}

impl EncoderLayoutArg {
    pub fn layout(self) -> crate::sim::EncoderLayout {
        use crate::sim::EncoderLayout as L;
        match self {
            EncoderLayoutArg::JointState => L::JointState,
            EncoderLayoutArg::TwoTopics => L::TwoTopics,
            EncoderLayoutArg::Int16Wrap => L::Int16Wrap,
            EncoderLayoutArg::Velocity => L::Velocity,
            EncoderLayoutArg::MirroredLeft => L::MirroredLeft,
            EncoderLayoutArg::Turtlebot3 => L::Turtlebot3,
            EncoderLayoutArg::Kobuki => L::Kobuki,
        }
    }
}

/// A sensor whose mounting is left out of `/tf_static`.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum UndeclaredArg {
    Imu,
    GroundTruth,
    Gps,
}

fn parse_floats<const N: usize>(s: &str) -> Result<[f64; N], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>().map_err(|e| format!("`{p}`: {e}")))
        .collect::<Result<_, _>>()?;
    v.try_into()
        .map_err(|v: Vec<f64>| format!("{N} comma-separated numbers expected, got {}", v.len()))
}

fn parse_rpy(s: &str) -> Result<[f64; 3], String> {
    parse_floats::<3>(s)
}

fn parse_xy(s: &str) -> Result<[f64; 2], String> {
    parse_floats::<2>(s)
}

/// `odocal simulate`'s options without the outputs of the command alone (`--json`, Rerun,
/// plots): what the command and the Python binding parse, so names, defaults and checks
/// exist once.
#[derive(clap::Args, Debug)]
pub struct SimulateOptions {
    /// Output MCAP file (with --fleet: the fleet's directory).
    #[arg(short, long)]
    pub out: PathBuf,
    /// Also write the ground-truth script and true parameters as JSON.
    #[arg(long)]
    pub truth: Option<PathBuf>,
    /// Overwrite existing output files.
    #[arg(long)]
    pub force: bool,
    /// Random seed (the session is deterministic for a seed).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// True wheelbase factor E_b = b_actual / b_nominal.
    #[arg(long, default_value_t = 0.980)]
    pub e_b: f64,
    /// True diameter factor E_d = D_R / D_L.
    #[arg(long, default_value_t = 0.992)]
    pub e_d: f64,
    /// Non-systematic constant of the right wheel, m (variance m² per m; √k 0.0013 ⇒ 1.69e-6).
    #[arg(long, default_value_t = 1.69e-6)]
    pub k_r: f64,
    /// Non-systematic constant of the left wheel, m.
    #[arg(long, default_value_t = 1.69e-6)]
    pub k_l: f64,
    /// True distance scale E_s = true mean wheel radius / nominal (worn or mis-specified tyres).
    #[arg(long, default_value_t = 1.0)]
    pub e_s: f64,
    /// Switch off every random effect (floor and sensor noise, bias, dropouts, outliers, jitter).
    #[arg(long)]
    pub noise_free: bool,
    /// Robot, track, sensor and field-condition settings.
    #[command(flatten)]
    pub more: Box<MoreArgs>,
    /// Free driving with a moving pose reference (trajectory method).
    #[command(flatten)]
    pub free_drive: Box<FreeDriveArgs>,
    /// A fleet of robots over days (OUT is then a directory).
    #[command(flatten)]
    pub fleet: FleetArgs,
}

/// The less common `simulate` settings (boxed to keep [`SimulateOptions`] small).
#[derive(clap::Args, Debug)]
pub struct MoreArgs {
    /// Nominal wheel diameter, m (default 0.150; with --encoder-layout turtlebot3 or kobuki
    /// a TurtleBot3 Burger's or a Kobuki's, docs/robots.md).
    #[arg(long)]
    pub wheel_diameter: Option<f64>,
    /// Nominal wheelbase, m (default 0.385, or the layout's platform's).
    #[arg(long)]
    pub wheelbase: Option<f64>,
    /// Encoder ticks per wheel revolution, a fraction where a gearbox makes it one (default
    /// 4096, or the layout's platform's: a Kobuki's 2578.33).
    #[arg(long)]
    pub ticks_per_rev: Option<f64>,
    /// Encoder counter width in bits (16, 32, 64); the counter wraps.
    #[arg(long, default_value_t = 32)]
    pub counter_bits: u32,
    /// How the encoders are published: one JointState (joint-state), a JointState per wheel
    /// (two-topics), std_msgs/Int16 counters per wheel that wrap (int16-wrap), JointState
    /// velocities only (velocity), the left encoder counting backwards (mirrored-left),
    /// turtlebot3_msgs/SensorState (turtlebot3), kobuki_msgs/SensorState (kobuki).
    #[arg(long, value_enum, default_value_t = EncoderLayoutArg::JointState)]
    pub encoder_layout: EncoderLayoutArg,

    /// Initial standstill, s.
    #[arg(long, default_value_t = 20.0)]
    pub standstill_s: f64,
    /// Number of back-and-forth runs.
    #[arg(long, default_value_t = 30)]
    pub back_and_forth: usize,
    /// Length of the back-and-forth line, m.
    #[arg(long, default_value_t = 10.0)]
    pub line_m: f64,
    /// Return protocol of the back-and-forth runs.
    #[arg(long, value_enum, default_value_t = ProtocolArg::TurnAround)]
    pub protocol: ProtocolArg,
    /// Number of square runs per direction (CW, then CCW).
    #[arg(long, default_value_t = 5)]
    pub squares: usize,
    /// Side of the square, m.
    #[arg(long, default_value_t = 4.0)]
    pub side_m: f64,
    /// Number of verification polygon runs (CCW).
    #[arg(long, default_value_t = 1)]
    pub verification: usize,
    /// Sides of the verification polygon.
    #[arg(long, default_value_t = 3)]
    pub verification_sides: usize,
    /// Side of the verification polygon, m.
    #[arg(long, default_value_t = 5.0)]
    pub verification_side_m: f64,
    /// Stop after each leg or turn, s.
    #[arg(long, default_value_t = 1.5)]
    pub leg_stop_s: f64,
    /// Stop after each run, s.
    #[arg(long, default_value_t = 5.0)]
    pub run_stop_s: f64,
    /// Stop at the far end of each back-and-forth line, s (default: the leg stop).
    #[arg(long)]
    pub far_end_stop_s: Option<f64>,
    /// Measurement pause at each polygon corner, s (default: the leg stop).
    #[arg(long)]
    pub corner_stop_s: Option<f64>,
    /// Lone straight lines (forth only, the robot carried back), after the back-and-forth runs.
    #[arg(long, default_value_t = 0)]
    pub straight_runs: usize,
    /// Straight-line speed, m/s.
    #[arg(long, default_value_t = 0.2)]
    pub speed: f64,
    /// Spot-turn rate, rad/s.
    #[arg(long, default_value_t = 0.5)]
    pub turn_rate: f64,

    /// JointState rate, Hz.
    #[arg(long, default_value_t = 50.0)]
    pub joint_rate: f64,
    /// Imu rate, Hz.
    #[arg(long, default_value_t = 100.0)]
    pub imu_rate: f64,
    /// Gyro rate noise density, rad/s/√Hz.
    #[arg(long, default_value_t = 0.0003)]
    pub gyro_noise: f64,
    /// Gyro bias, rad/s.
    #[arg(long, default_value_t = 1e-4)]
    pub gyro_bias: f64,
    /// Gyro scale-factor error: the gyro reports (1 + this) × the true rate.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub gyro_scale_error: f64,
    /// The IMU's clock minus the encoders', ms: its stamps are this much late (negative:
    /// early); odocal estimates it from the yaw rates (`clock_offsets`).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub imu_offset_ms: f64,
    /// Ground-truth rate, Hz.
    #[arg(long, default_value_t = 10.0)]
    pub gt_rate: f64,
    /// Ground-truth position noise (sd per axis), m.
    #[arg(long, default_value_t = 0.005)]
    pub gt_pos_sd: f64,
    /// Ground-truth heading noise (sd), degrees.
    #[arg(long, default_value_t = 0.2)]
    pub gt_heading_sd_deg: f64,
    /// Probability of a missing ground-truth sample.
    #[arg(long, default_value_t = 0.01)]
    pub gt_dropout: f64,
    /// Probability of a gross ground-truth outlier.
    #[arg(long, default_value_t = 0.002)]
    pub gt_outlier: f64,
    /// Size of a ground-truth outlier jump, m.
    #[arg(long, default_value_t = 0.5)]
    pub gt_outlier_m: f64,
    /// No ground truth in the recording (wheels and IMU only; the same motion and sensors).
    #[arg(long)]
    pub no_ground_truth: bool,
    /// Header stamp jitter (sd), ms.
    #[arg(long, default_value_t = 1.0)]
    pub jitter_ms: f64,
    /// Recording latency (log time − sample time), ms.
    #[arg(long, default_value_t = 2.0)]
    pub latency_ms: f64,

    /// IMU mounting: imu_link's roll, pitch, yaw in base_link, degrees (tf's convention;
    /// 180,0,0 is upside down, 90,0,0 has its y axis up); its three rates are written and the
    /// mounting declared in /tf_static (see --no-tf-static, --undeclared); also the IMU of
    /// --free-drive --imu.
    #[arg(long, value_name = "R,P,Y", value_parser = parse_rpy, allow_hyphen_values = true)]
    pub imu_rpy_deg: Option<[f64; 3]>,
    /// Ground-truth sensor (stargazer_link) position on the robot, x forward and y left of the
    /// axle midpoint, m; the published poses are the sensor's, declared in /tf_static.
    #[arg(long, value_name = "X,Y", value_parser = parse_xy, allow_hyphen_values = true)]
    pub gt_lever_arm: Option<[f64; 2]>,
    /// Write no /tf_static: the mountings are left for odocal to find from the data.
    #[arg(long)]
    pub no_tf_static: bool,
    /// Leave one mounting out of /tf_static (repeatable).
    #[arg(long, value_enum, value_name = "SENSOR")]
    pub undeclared: Vec<UndeclaredArg>,

    /// Field condition: the robot is carried back home between runs (wheels still).
    #[arg(long)]
    pub carried: bool,
    /// Field condition: encoders rock by ±1 tick during long stops.
    #[arg(long)]
    pub rocking: bool,
    /// Field condition: the JointState publisher restarts mid-session (joint order swaps).
    #[arg(long)]
    pub publisher_restart: bool,
    /// Field condition: probability of dropping any message.
    #[arg(long, default_value_t = 0.0)]
    pub drop_prob: f64,
    /// Field condition: at every stop between runs the robot is pushed and turned by hand.
    #[arg(long)]
    pub hand_moves: bool,
    /// Field condition: joystick transits (curves, no stops) between runs.
    #[arg(long)]
    pub transits: bool,
    /// Field condition: aborted attempts (a square stopped after 2 sides, a line cut short).
    #[arg(long, default_value_t = 0)]
    pub aborted_runs: usize,
}

impl SimulateOptions {
    /// The session specification these arguments describe.
    pub fn spec(&self) -> SessionSpec {
        let mut s = self.more.spec();
        s.factors = ErrorFactors {
            e_b: self.e_b,
            e_d: self.e_d,
        };
        s.noise = NoiseConstants {
            k_r: self.k_r,
            k_l: self.k_l,
        };
        s.seed = self.seed;
        s.e_s = self.e_s;
        if self.noise_free {
            s = s.noise_free();
        }
        s
    }
}

impl MoreArgs {
    /// The nominal geometry: the options given, else the encoder layout's platform's (a
    /// TurtleBot3 Burger for `turtlebot3`, a Kobuki for `kobuki`), else the paper's robot.
    pub fn geometry(&self) -> crate::model::Geometry {
        let platform = match self.encoder_layout {
            EncoderLayoutArg::Turtlebot3 => Some("turtlebot3_burger"),
            EncoderLayoutArg::Kobuki => Some("kobuki"),
            _ => None,
        };
        let base = platform
            .and_then(crate::model::platforms::find)
            .map_or(crate::model::Geometry::PAPER, |p| p.geometry(4096.0));
        crate::model::Geometry {
            wheel_diameter_m: self.wheel_diameter.unwrap_or(base.wheel_diameter_m),
            wheelbase_m: self.wheelbase.unwrap_or(base.wheelbase_m),
            ticks_per_rev: self.ticks_per_rev.unwrap_or(base.ticks_per_rev),
        }
    }

    /// The paper's session with these settings applied.
    fn spec(&self) -> SessionSpec {
        let mut s = SessionSpec::paper();
        s.geometry = self.geometry();
        s.belief = crate::model::WheelParams::nominal(&s.geometry);
        s.motion.speed_mps = self.speed;
        s.motion.turn_rate_radps = self.turn_rate;
        let p = &mut s.protocols;
        p.standstill_s = self.standstill_s;
        p.back_and_forth = self.back_and_forth;
        p.line_m = self.line_m;
        p.protocol = match self.protocol {
            ProtocolArg::TurnAround => Protocol::TurnAround,
            ProtocolArg::Reverse => Protocol::Reverse,
            ProtocolArg::HandTurn => Protocol::HandTurn,
        };
        p.squares = self.squares;
        p.side_m = self.side_m;
        p.verification = self.verification;
        p.verification_sides = self.verification_sides;
        p.verification_side_m = self.verification_side_m;
        p.leg_stop_s = self.leg_stop_s;
        p.run_stop_s = self.run_stop_s;
        p.far_end_stop_s = self.far_end_stop_s;
        p.corner_stop_s = self.corner_stop_s;
        p.straight_runs = self.straight_runs;
        s.encoder.rate_hz = self.joint_rate;
        s.encoder.counter_bits = self.counter_bits;
        s.encoder.layout = self.encoder_layout.layout();
        s.gyro.rate_hz = self.imu_rate;
        s.gyro.noise_density = self.gyro_noise;
        s.gyro.bias_radps = self.gyro_bias;
        s.gyro.scale_error = self.gyro_scale_error;
        s.gyro.time_offset_s = self.imu_offset_ms * 1e-3;
        let g = &mut s.ground_truth;
        g.rate_hz = self.gt_rate;
        g.position_sd_m = self.gt_pos_sd;
        g.heading_sd_rad = self.gt_heading_sd_deg.to_radians();
        g.dropout_prob = self.gt_dropout;
        g.outlier_prob = self.gt_outlier;
        g.outlier_jump_m = self.gt_outlier_m;
        g.published = !self.no_ground_truth;
        s.timing.stamp_jitter_s = self.jitter_ms * 1e-3;
        s.timing.latency_s = self.latency_ms * 1e-3;
        s.field.carried_between_runs = self.carried;
        s.field.rocking = self.rocking;
        s.field.publisher_restart = self.publisher_restart;
        s.field.drop_prob = self.drop_prob;
        s.field.hand_moves = self.hand_moves;
        s.field.transits = self.transits;
        s.field.aborted_runs = self.aborted_runs;
        s.mounting = crate::sim::MountingSpec {
            imu_rpy_deg: self.imu_rpy_deg,
            gt_lever_arm_m: self.gt_lever_arm,
            declare_imu: !self.no_tf_static && !self.undeclared.contains(&UndeclaredArg::Imu),
            declare_ground_truth: !self.no_tf_static
                && !self.undeclared.contains(&UndeclaredArg::GroundTruth),
            ..Default::default()
        };
        s
    }
}

/// Free-driving settings of `simulate` (used with --free-drive).
#[derive(clap::Args, Debug)]
pub struct FreeDriveArgs {
    /// Simulate free driving with a moving pose reference instead of the test-track session.
    #[arg(long)]
    pub free_drive: bool,
    /// Free driving: duration, s.
    #[arg(long, default_value_t = 900.0)]
    pub duration_s: f64,
    /// Free driving: sensor mounting x (forward), m.
    #[arg(long, default_value_t = 0.2, allow_hyphen_values = true)]
    pub sensor_x: f64,
    /// Free driving: sensor mounting y (left), m.
    #[arg(long, default_value_t = -0.1, allow_hyphen_values = true)]
    pub sensor_y: f64,
    /// Free driving: sensor mounting yaw, degrees (CCW).
    #[arg(long, default_value_t = 20.0, allow_hyphen_values = true)]
    pub sensor_theta_deg: f64,
    /// Free driving: sensor position noise (sd per axis and sample), m.
    #[arg(long, default_value_t = 0.0005)]
    pub sensor_pos_sd: f64,
    /// Free driving: sensor heading noise (sd per sample), degrees.
    #[arg(long, default_value_t = 0.05)]
    pub sensor_heading_sd_deg: f64,
    /// Free driving: sensor rate, Hz.
    #[arg(long, default_value_t = 20.0)]
    pub sensor_rate: f64,
    /// Free driving: sensor stamps are this late, ms.
    #[arg(long, default_value_t = 0.0)]
    pub sensor_latency_ms: f64,
    /// Free driving: number of stops during which the robot is moved by hand.
    #[arg(long = "free-hand-moves", default_value_t = 0)]
    pub free_hand_moves: usize,
    /// Free driving: number of times the robot is lifted and carried 2-6 m (turned up to
    /// ±180° on the way, evenly spread over the drive; its wheels spin down freely when lifted
    /// while driving, stay still when lifted at a stop).
    #[arg(long = "free-carries", default_value_t = 0)]
    pub free_carries: usize,
    /// Free driving: also write the tuple file (intervals as `calibrate --tuples` reads them).
    #[arg(long, value_name = "FILE")]
    pub tuples: Option<PathBuf>,
    /// Free driving: interval length of the tuple file, s.
    #[arg(long, default_value_t = 0.5)]
    pub interval_s: f64,
    /// Free driving: also an IMU on /imu (--imu-rate, --gyro-noise, --gyro-bias,
    /// --gyro-scale-error), and a controller deadband so that stops are standstills.
    #[arg(long)]
    pub imu: bool,
    /// Free driving: no pose reference (wheels, and the IMU with --imu, only).
    #[arg(long)]
    pub no_reference: bool,
    /// Free driving: standstill at the start, s.
    #[arg(long, default_value_t = 1.0)]
    pub free_standstill_s: f64,
    /// Free driving: skid-steer slip, effective wheelbase b·(BASE + PER·|ω|) (this is BASE).
    #[arg(long)]
    pub skid_base: Option<f64>,
    /// Free driving: skid-steer slip, the rise of b_eff/b per rad/s of turn rate (PER).
    #[arg(long, default_value_t = 0.0)]
    pub skid_per_radps: f64,
    /// Free driving: outdoor driving (forward at 0.45-1.5 m/s, turns ≤ 0.1 rad/s, targets
    /// every 15 s, few stops), as the GPS study drives.
    #[arg(long)]
    pub outdoor: bool,
    /// Free driving: a GPS receiver (sensor_msgs/NavSatFix on /gps/fix; --gps-rate,
    /// --gps-white-sd, --gps-markov-sd, --gps-markov-tau-s, --gps-antenna-x/-y, --gps-origin).
    #[arg(long)]
    pub gps: bool,
    /// GPS: fix rate, Hz.
    #[arg(long, default_value_t = 5.0)]
    pub gps_rate: f64,
    /// GPS: white noise sd per axis, m.
    #[arg(long, default_value_t = 0.8)]
    pub gps_white_sd: f64,
    /// GPS: correlated (Gauss-Markov) noise sd per axis, m.
    #[arg(long, default_value_t = 0.7)]
    pub gps_markov_sd: f64,
    /// GPS: correlation time of the Gauss-Markov noise, s.
    #[arg(long, default_value_t = 60.0)]
    pub gps_markov_tau_s: f64,
    /// GPS: antenna x on the robot (forward), m.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub gps_antenna_x: f64,
    /// GPS: antenna y on the robot (left), m.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub gps_antenna_y: f64,
    /// GPS: probability that a fix is not published.
    #[arg(long, default_value_t = 0.01)]
    pub gps_dropout: f64,
    /// GPS: latitude,longitude,height of the world origin (degrees, degrees, m).
    #[arg(long, value_delimiter = ',', num_args = 3, allow_hyphen_values = true,
          default_values_t = [48.137_154, 11.576_124, 520.0])]
    pub gps_origin: Vec<f64>,
    /// GPS: publish no position_covariance (type UNKNOWN).
    #[arg(long)]
    pub gps_no_covariance: bool,
    /// GPS: a receiver fault for testing: none, no-fix (status -1 throughout), nan (every
    /// 10th fix NaN), frozen (the first fix repeated).
    #[arg(long, default_value = "none")]
    pub gps_fault: String,
}

impl FreeDriveArgs {
    pub fn spec(&self, a: &SimulateOptions) -> FreeDriveSpec {
        let mut s = FreeDriveSpec {
            factors: ErrorFactors {
                e_b: a.e_b,
                e_d: a.e_d,
            },
            noise: NoiseConstants {
                k_r: a.k_r,
                k_l: a.k_l,
            },
            duration_s: self.duration_s,
            sensor: Pose2::new(
                self.sensor_x,
                self.sensor_y,
                self.sensor_theta_deg.to_radians(),
            ),
            sensor_rate_hz: self.sensor_rate,
            sensor_pos_sd_m: self.sensor_pos_sd,
            sensor_heading_sd_rad: self.sensor_heading_sd_deg.to_radians(),
            sensor_latency_s: self.sensor_latency_ms * 1e-3,
            hand_moves: self.free_hand_moves,
            carries: self.free_carries,
            encoder_rate_hz: a.more.joint_rate,
            counter_bits: a.more.counter_bits,
            seed: a.seed,
            gyro: self.imu.then_some(GyroSpec {
                rate_hz: a.more.imu_rate,
                noise_density: a.more.gyro_noise,
                bias_radps: a.more.gyro_bias,
                scale_error: a.more.gyro_scale_error,
                time_offset_s: a.more.imu_offset_ms * 1e-3,
            }),
            imu_rpy_deg: a.more.imu_rpy_deg,
            declare_imu: !a.more.no_tf_static && !a.more.undeclared.contains(&UndeclaredArg::Imu),
            declare_gps: !a.more.no_tf_static && !a.more.undeclared.contains(&UndeclaredArg::Gps),
            reference: !self.no_reference,
            deadband: self.imu,
            initial_standstill_s: self.free_standstill_s,
            skid: self.skid_base.map(|base| SkidSlip {
                base,
                per_radps: self.skid_per_radps,
            }),
            ..FreeDriveSpec::default()
        };
        s.e_s = a.e_s;
        if self.outdoor {
            s = s.outdoor();
        }
        if self.gps {
            s.gps = Some(self.gps_spec());
        }
        s.geometry = a.more.geometry();
        if a.noise_free {
            noise_free(&mut s);
        }
        s
    }

    /// The GPS receiver these arguments describe.
    fn gps_spec(&self) -> crate::sim::free_drive::GpsSpec {
        use crate::sim::free_drive::{GpsFault, GpsSpec};
        GpsSpec {
            rate_hz: self.gps_rate,
            white_sd_m: self.gps_white_sd,
            markov_sd_m: self.gps_markov_sd,
            markov_tau_s: self.gps_markov_tau_s,
            antenna_m: [self.gps_antenna_x, self.gps_antenna_y],
            dropout_prob: self.gps_dropout,
            origin: [
                self.gps_origin.first().copied().unwrap_or(f64::NAN),
                self.gps_origin.get(1).copied().unwrap_or(f64::NAN),
                self.gps_origin.get(2).copied().unwrap_or(f64::NAN),
            ],
            covariance: !self.gps_no_covariance,
            fault: match self.gps_fault.as_str() {
                "no-fix" => GpsFault::NoFix,
                "nan" => GpsFault::NanEvery(10),
                "frozen" => GpsFault::Frozen,
                _ => GpsFault::None,
            },
        }
    }
}

/// Every random effect off: floor, sensor, gyro noise and bias, GPS noise and dropouts.
fn noise_free(s: &mut FreeDriveSpec) {
    s.noise = NoiseConstants::ZERO;
    s.sensor_pos_sd_m = 0.0;
    s.sensor_heading_sd_rad = 0.0;
    if let Some(g) = &mut s.gyro {
        g.noise_density = 0.0;
        g.bias_radps = 0.0;
    }
    if let Some(g) = &mut s.gps {
        g.white_sd_m = 0.0;
        g.markov_sd_m = 0.0;
        g.dropout_prob = 0.0;
    }
}

/// The free-drive flags every free drive checks (one or a fleet's).
fn check_free_drive_flags(a: &SimulateOptions) -> Result<()> {
    let f = &a.free_drive;
    if !["none", "no-fix", "nan", "frozen"].contains(&f.gps_fault.as_str()) {
        anyhow::bail!(
            "--gps-fault {}: one of none, no-fix, nan, frozen",
            f.gps_fault
        );
    }
    if a.more.imu_rpy_deg.is_some() && !f.imu {
        anyhow::bail!("--imu-rpy-deg mounts the IMU of --imu: add --imu");
    }
    Ok(())
}

/// Simulates free driving into `a.out` (and the tuple and truth files asked for); returns the
/// summary document (`simulate --free-drive --json`).
fn write_free_drive(a: &SimulateOptions) -> Result<serde_json::Value> {
    let f = &a.free_drive;
    check_free_drive_flags(a)?;
    if a.more.gt_lever_arm.is_some() {
        anyhow::bail!(
            "--gt-lever-arm is the test-track session's; free driving places its pose sensor with --sensor-x, --sensor-y"
        );
    }
    let spec = f.spec(a);
    spec.validate()
        .map_err(|e| anyhow::anyhow!("invalid simulation settings: {e}"))?;
    if !(f.interval_s.is_finite() && f.interval_s > 0.0 && f.interval_s < 3600.0) {
        anyhow::bail!("--interval-s must be > 0 and < 3600");
    }
    for p in [Some(&a.out), f.tuples.as_ref(), a.truth.as_ref()]
        .into_iter()
        .flatten()
    {
        if p.exists() && !a.force {
            anyhow::bail!("{} already exists (use --force to overwrite)", p.display());
        }
    }
    let d = simulate_free_drive(&spec);
    let (joints, refs) = d.write_mcap_file(&a.out, a.force)?;
    let io = IntervalOptions {
        length_s: f.interval_s,
        latency_s: spec.sensor_latency_s,
        ..IntervalOptions::default()
    };
    let set = d.intervals(&io);
    if let Some(p) = &f.tuples {
        crate::output::atomic::write_atomic(p, a.force, |w| {
            crate::calibrate::tuples::write(w, &set.intervals)
        })?;
    }
    let truth = spec.truth();
    let summary = serde_json::json!({
        "out": a.out,
        "tuples": f.tuples,
        "seed": spec.seed,
        "duration_s": spec.duration_s,
        "reference_topic": REFERENCE_TOPIC,
        "messages": {"joint_states": joints, "reference": refs, "imu": d.imu.len(), "gps": d.gps.len()},
        "factors": spec.factors,
        "intervals": set.intervals.len(),
        "stops": set.stops,
        "hand_moves": set.hand_moves,
        "carried_s": d.carries_s,
        "truth": truth,
        "spec": spec,
    });
    if let Some(p) = &a.truth {
        crate::output::atomic::write_atomic(p, a.force, |w| {
            serde_json::to_writer_pretty(&mut *w, &summary)?;
            Ok(())
        })?;
    }
    Ok(summary)
}

/// The fleet options of `simulate`.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct FleetArgs {
    /// Simulate a fleet of this many robots (r0, r1, …): one short session per robot and day
    /// into OUT/{robot}/{date}.mcap, with OUT/fleet_truth.json. The robots' parameters are
    /// drawn around --e-b, --e-d, --e-s and --k-r. With --free-drive, each day is free
    /// driving of --duration-s with the free-drive options (--imu --no-reference: robots with
    /// wheels and an IMU only).
    #[arg(long, value_name = "ROBOTS", value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub fleet: Option<u32>,
    /// Days of the fleet (one session per robot and day).
    #[arg(long, value_name = "D", default_value_t = 7, value_parser = clap::value_parser!(u32).range(1..=3650))]
    pub days: u32,
    /// Date of day 1 (YYYY-MM-DD, UTC); sessions start at 08:00 plus 20 min per robot.
    #[arg(long, value_name = "DATE", default_value = "2026-11-01")]
    pub start_date: String,
    /// A change from a day on: r1:3:E_d:+0.004 steps r1's E_d by +0.004 from day 3 (days
    /// count from 1); an unsigned VALUE sets it; PARAM E_b, E_d, E_s, E_s_per_day (wear:
    /// E_s drifts by VALUE per day) or k. Repeatable, or comma-separated.
    #[arg(
        long,
        value_name = "ROBOT:DAY:PARAM:VALUE",
        allow_hyphen_values = true,
        value_delimiter = ','
    )]
    pub change: Vec<String>,
}

/// The fleet these arguments describe: `robots` robots over `--days` days from
/// `--start-date`, with the `--change`s, each day a short session around the centre's
/// factors, distance scale and noise.
fn fleet_spec(args: &SimulateOptions, robots: usize) -> Result<FleetSpec> {
    let f = &args.fleet;
    let days = f.days as usize;
    let first_day_ns = crate::fleet::time::parse_date(&f.start_date).ok_or_else(|| {
        anyhow::anyhow!("--start-date '{}' is not a YYYY-MM-DD date", f.start_date)
    })?;
    let changes = f
        .change
        .iter()
        .map(|c| Change::parse(c, robots, days))
        .collect::<Result<Vec<_>, _>>()
        .map_err(anyhow::Error::msg)?;
    let mut session = short_session();
    let centre = args.spec();
    session.factors = centre.factors;
    session.e_s = centre.e_s;
    session.noise = centre.noise;
    if args.noise_free {
        session = session.noise_free();
    }
    Ok(FleetSpec {
        robots,
        days,
        first_day_ns,
        seed: args.seed,
        session,
        free_drive: fleet_free_drive(args)?,
        changes,
    })
}

/// The free driving of a `--fleet --free-drive` (its checks), None without `--free-drive`.
fn fleet_free_drive(a: &SimulateOptions) -> Result<Option<FreeDriveSpec>> {
    let f = &a.free_drive;
    if !f.free_drive {
        return Ok(None);
    }
    if f.tuples.is_some() || a.truth.is_some() {
        anyhow::bail!(
            "--tuples and --truth are a single free drive's; a fleet writes OUT/fleet_truth.json"
        );
    }
    check_free_drive_flags(a)?;
    let spec = f.spec(a);
    spec.validate()
        .map_err(|e| anyhow::anyhow!("invalid simulation settings: {e}"))?;
    Ok(Some(spec))
}

/// Simulates the (robot, day) recordings `jobs` into `dir` in parallel: the bytes written.
fn write_recordings(
    spec: &FleetSpec,
    jobs: &[(usize, usize)],
    dir: &std::path::Path,
    force: bool,
) -> Result<u64> {
    Ok(jobs
        .par_iter()
        .map(|&(r, d)| -> Result<u64> {
            let invalid = |e: crate::sim::spec::SpecError| {
                anyhow::anyhow!("invalid simulation settings for r{r} day {d}: {e}")
            };
            let path = dir.join(spec.relative_path(r, d));
            if let Some(f) = spec.free_drive_day(r, d) {
                f.validate().map_err(invalid)?;
                simulate_free_drive(&f).write_mcap_file(&path, force)?;
            } else {
                let s = spec.session(r, d);
                s.validate().map_err(invalid)?;
                let session = crate::sim::simulate(&s);
                crate::sim::mcap_out::write_mcap_file(&session, &path, force)?;
            }
            Ok(std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0))
        })
        .collect::<Result<Vec<u64>>>()?
        .into_iter()
        .sum())
}

/// Simulates the fleet into `args.out`; returns the summary document (`simulate --fleet
/// --json`): the directory, the recordings written, their bytes and the truth file.
fn write_fleet(args: &SimulateOptions, robots: u32) -> Result<serde_json::Value> {
    let (robots, days) = (robots as usize, args.fleet.days as usize);
    let spec = fleet_spec(args, robots)?;
    let dir = &args.out;
    let truth_path = dir.join("fleet_truth.json");
    if truth_path.exists() && !args.force {
        anyhow::bail!(
            "{} already exists (use --force to overwrite the fleet)",
            truth_path.display()
        );
    }
    for r in 0..robots {
        let d = dir.join(format!("r{r}"));
        std::fs::create_dir_all(&d).with_context(|| format!("cannot create {}", d.display()))?;
    }
    let jobs: Vec<(usize, usize)> = (0..robots)
        .flat_map(|r| (1..=days).map(move |d| (r, d)))
        .collect();
    let t0 = std::time::Instant::now();
    let bytes = write_recordings(&spec, &jobs, dir, args.force)?;
    crate::sim::mcap_out::write_atomically(&truth_path, args.force, |w| {
        serde_json::to_writer_pretty(&mut *w, &spec.truth_json())?;
        use std::io::Write;
        writeln!(w)?;
        Ok(())
    })
    .with_context(|| format!("writing {}", truth_path.display()))?;
    Ok(serde_json::json!({
        "out": dir,
        "robots": robots,
        "days": days,
        "recordings": jobs.iter().map(|&(r, d)| dir.join(spec.relative_path(r, d))).collect::<Vec<_>>(),
        "bytes": bytes,
        "truth": truth_path,
        "elapsed_s": t0.elapsed().as_secs_f64(),
    }))
}

/// Simulates what the options describe and returns the document `simulate --json` prints: a
/// calibration session into `out` (its script into `truth`), free driving (`free_drive`,
/// with the tuple file asked for) or a fleet (`fleet`: `out` is then a directory).
pub fn document(o: &SimulateOptions) -> crate::error::Result<serde_json::Value> {
    let classify = |e: anyhow::Error| Error::classify(&e, ErrorKind::BadInput);
    if let Some(robots) = o.fleet.fleet {
        return write_fleet(o, robots).map_err(classify);
    }
    if o.free_drive.free_drive {
        return write_free_drive(o).map_err(classify);
    }
    let s = super::simulate(&o.spec(), &o.out, o.truth.as_deref(), o.force)?;
    serde_json::to_value(&s).map_err(|e| Error::bad_input(format!("internal: {e}")))
}
