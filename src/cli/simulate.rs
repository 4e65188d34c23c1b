//! `odocal simulate`: simulate a calibration session and write it as a ROS 2 MCAP recording,
//! optionally with its ground-truth script as JSON.

use super::Outcome;
use crate::model::execute::NoiseConstants;
use crate::model::{ErrorFactors, Protocol};
use crate::sim::SessionSpec;
use anyhow::Result;
use std::path::PathBuf;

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

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Output MCAP file (with --fleet: the fleet's directory).
    #[arg(short, long)]
    pub out: PathBuf,
    /// Show the simulated session (ground truth, nominal odometry, runs) in Rerun or plots.
    #[command(flatten)]
    pub viz: super::viz::VizArgs,
    /// Also write the ground-truth script and true parameters as JSON.
    #[arg(long)]
    pub truth: Option<PathBuf>,
    /// Overwrite existing output files.
    #[arg(long)]
    pub force: bool,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    pub json: bool,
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
    pub free_drive: Box<super::free_drive::FreeDriveArgs>,
    /// A fleet of robots over days (OUT is then a directory).
    #[command(flatten)]
    pub fleet: super::fleet_sim::FleetArgs,
}

/// The less common `simulate` settings (boxed to keep [`Args`] small).
#[derive(clap::Args, Debug)]
pub struct MoreArgs {
    /// Nominal wheel diameter, m.
    #[arg(long, default_value_t = 0.150)]
    pub wheel_diameter: f64,
    /// Nominal wheelbase, m.
    #[arg(long, default_value_t = 0.385)]
    pub wheelbase: f64,
    /// Encoder ticks per wheel revolution.
    #[arg(long, default_value_t = 4096)]
    pub ticks_per_rev: u32,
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

impl Args {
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
    /// The paper's session with these settings applied.
    fn spec(&self) -> SessionSpec {
        let mut s = SessionSpec::paper();
        s.geometry.wheel_diameter_m = self.wheel_diameter;
        s.geometry.wheelbase_m = self.wheelbase;
        s.geometry.ticks_per_rev = self.ticks_per_rev;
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
        let g = &mut s.ground_truth;
        g.rate_hz = self.gt_rate;
        g.position_sd_m = self.gt_pos_sd;
        g.heading_sd_rad = self.gt_heading_sd_deg.to_radians();
        g.dropout_prob = self.gt_dropout;
        g.outlier_prob = self.gt_outlier;
        g.outlier_jump_m = self.gt_outlier_m;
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

pub fn run(args: &Args) -> Result<Outcome> {
    if let Some(robots) = args.fleet.fleet {
        return super::fleet_sim::run(args, robots);
    }
    if args.free_drive.free_drive {
        return super::free_drive::run(args);
    }
    let spec = args.spec();
    let (summary, session) = crate::sim::files::simulate_to_files_with_session(
        &spec,
        &args.out,
        args.truth.as_deref(),
        args.force,
    )?;
    let counts = summary.messages;
    let file_bytes = summary.file_bytes;
    if args.viz.wanted() {
        let signals = session.signals();
        let mut opt = crate::calibrate::pipeline::Options::new(spec.geometry);
        opt.belief = session.script.belief;
        opt.estimate = false;
        let c = crate::calibrate::pipeline::calibrate(&signals, &opt);
        let scene = crate::calibrate::scene::build(
            &c,
            &signals,
            &opt.belief,
            &args.out.display().to_string(),
        );
        args.viz.emit(&scene, args.force)?;
    }
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        outln!(
            "wrote {} ({:.1} MB): {:.1} s, {} runs, {} {}, /imu {}, /stargazer/pose {} messages ({:.1} s)",
            args.out.display(),
            file_bytes as f64 / 1e6,
            summary.duration_s,
            summary.runs,
            spec.encoder.layout.topics(),
            counts.joint_states,
            counts.imu,
            counts.stargazer_pose,
            summary.elapsed_s
        );
        if let Some(t) = &args.truth {
            outln!("wrote {}", t.display());
        }
    }
    Ok(Outcome::Clean)
}
