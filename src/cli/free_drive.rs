//! `odocal simulate --free-drive`: random smooth driving with an off-centre pose sensor
//! (for the trajectory method) and optionally an IMU (for the gyro method; `--imu
//! --no-reference` gives ordinary driving with wheels and IMU only), written as MCAP plus,
//! optionally, the tuple file (options and checks: `api::simulate`).

use super::simulate::Args;
use super::Outcome;
use crate::sim::free_drive::{GPS_FRAME, GPS_TOPIC, REFERENCE_TOPIC};
use anyhow::Result;

pub fn run(args: &Args) -> Result<Outcome> {
    let a = &args.options;
    let summary = crate::api::simulate::document(a)?;
    let spec = a.free_drive.spec(a);
    let truth = spec.truth();
    let f = &a.free_drive;
    let joints = &summary["messages"]["joint_states"];
    let refs = &summary["messages"]["reference"];
    let imu = &summary["messages"]["imu"];
    let intervals = &summary["intervals"];
    if args.json {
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
            outln!(
                "calibrate with: odocal calibrate {} (the reference on {REFERENCE_TOPIC} is found by its name)",
                a.out.display()
            );
        } else {
            outln!(
                "truth: E_b {:.5}, E_d {:.5}; calibrate with: odocal calibrate {} (the gyro method is chosen when nothing else can be)",
                spec.factors.e_b,
                spec.factors.e_d,
                a.out.display()
            );
        }
    }
    Ok(Outcome::Clean)
}
