//! `odocal simulate --free-drive`: random smooth driving with an off-centre pose sensor
//! (for the trajectory method) and optionally an IMU (for the gyro method; `--imu
//! --no-reference` gives ordinary driving with wheels and IMU only), written as MCAP plus,
//! optionally, the tuple file.

use super::simulate::Args;
use super::Outcome;
use crate::model::execute::NoiseConstants;
use crate::model::{ErrorFactors, Pose2};
use crate::signals::intervals::IntervalOptions;
use crate::sim::free_drive::{
    simulate_free_drive, FreeDriveSpec, SkidSlip, GPS_FRAME, GPS_TOPIC, REFERENCE_TOPIC,
};
use crate::sim::spec::GyroSpec;
use anyhow::Result;
use std::path::PathBuf;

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
    pub fn spec(&self, a: &Args) -> FreeDriveSpec {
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
            encoder_rate_hz: a.more.joint_rate,
            counter_bits: a.more.counter_bits,
            seed: a.seed,
            gyro: self.imu.then_some(GyroSpec {
                rate_hz: a.more.imu_rate,
                noise_density: a.more.gyro_noise,
                bias_radps: a.more.gyro_bias,
                scale_error: a.more.gyro_scale_error,
            }),
            imu_rpy_deg: a.more.imu_rpy_deg,
            declare_imu: !a.more.no_tf_static
                && !a
                    .more
                    .undeclared
                    .contains(&super::simulate::UndeclaredArg::Imu),
            declare_gps: !a.more.no_tf_static
                && !a
                    .more
                    .undeclared
                    .contains(&super::simulate::UndeclaredArg::Gps),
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
            outdoor(&mut s);
        }
        if self.gps {
            s.gps = Some(self.gps_spec());
        }
        s.geometry.wheel_diameter_m = a.more.wheel_diameter;
        s.geometry.wheelbase_m = a.more.wheelbase;
        s.geometry.ticks_per_rev = a.more.ticks_per_rev;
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

/// Outdoor driving, as the GPS study drives: forward at 0.45-1.5 m/s, turns ≤ 0.1 rad/s,
/// targets every 15 s, few stops.
fn outdoor(s: &mut FreeDriveSpec) {
    s.max_speed_mps = 1.5;
    s.min_speed_frac = 0.3;
    s.max_turn_radps = 0.1;
    s.mean_segment_s = 15.0;
    s.stop_prob = 0.05;
    s.spot_turn_prob = 0.05;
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

/// Simulates free driving into `a.out` (and the tuple and truth files asked for); returns the
/// summary document (`simulate --free-drive --json`). Also what the Python binding calls.
pub fn write_free_drive(a: &Args) -> Result<serde_json::Value> {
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

pub fn run(a: &Args) -> Result<Outcome> {
    let summary = write_free_drive(a)?;
    let spec = a.free_drive.spec(a);
    let truth = spec.truth();
    let f = &a.free_drive;
    let joints = &summary["messages"]["joint_states"];
    let refs = &summary["messages"]["reference"];
    let imu = &summary["messages"]["imu"];
    let intervals = &summary["intervals"];
    if a.json {
        outln!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        outln!(
            "wrote {} ({joints} joint states, {refs} reference poses on {REFERENCE_TOPIC}, {} IMU samples, {:.0} s of free driving)",
            a.out.display(),
            imu,
            spec.duration_s
        );
        if let Some(p) = &f.tuples {
            outln!("wrote {} ({intervals} intervals)", p.display());
        }
        outln!(
            "truth: r_left {:.6} m, r_right {:.6} m, wheelbase {:.5} m, sensor ({:.3}, {:.3}) m {:.2}°",
            truth.r_left,
            truth.r_right,
            truth.wheelbase,
            truth.sensor_x,
            truth.sensor_y,
            truth.sensor_theta.to_degrees()
        );
        if let Some(g) = &spec.gps {
            outln!(
                "GPS: {} fixes on {GPS_TOPIC} at {} Hz (antenna at ({}, {}) m, {}); true E_s {}",
                summary["messages"]["gps"],
                g.rate_hz,
                g.antenna_m[0],
                g.antenna_m[1],
                if spec.declare_gps {
                    format!("declared in /tf_static as base_link → {GPS_FRAME}")
                } else {
                    format!(
                        "not declared: calibrate with [gps] lever_arm_m = [{}, {}]",
                        g.antenna_m[0], g.antenna_m[1]
                    )
                },
                spec.e_s
            );
        }
        if spec.reference {
            outln!("calibrate with: odocal calibrate {} --config CONFIG  (CONFIG: [reference] topic = \"{REFERENCE_TOPIC}\")", a.out.display());
        } else {
            outln!(
                "truth: E_b {:.5}, E_d {:.5}; calibrate with: odocal calibrate {} --method gyro",
                spec.factors.e_b,
                spec.factors.e_d,
                a.out.display()
            );
        }
    }
    Ok(Outcome::Clean)
}
