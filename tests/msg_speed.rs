//! Extraction speed (ignored by default; a measurement, not a gate):
//! `cargo test --release --no-default-features --test msg_speed -- --ignored --nocapture`

mod common;

use std::time::Instant;

use odocal::msg::{Dialect, Extractor, FieldPath, MsgDefs, Scalar, Wire};

fn golden_payload(file: &str, pick: impl Fn(&serde_json::Value) -> bool) -> Vec<u8> {
    let p = common::fixture(&format!("ingest/golden/{file}"));
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap();
    let m = j["messages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| pick(m))
        .unwrap();
    let h = m["hex"].as_str().unwrap();
    (0..h.len() / 2)
        .map(|i| u8::from_str_radix(&h[2 * i..2 * i + 2], 16).unwrap())
        .collect()
}

fn rate(defs: &MsgDefs, wire: Wire, paths: &[&str], raw: &[u8]) -> f64 {
    let paths: Vec<FieldPath> = paths.iter().map(|p| p.parse().unwrap()).collect();
    let ex = Extractor::compile(defs, wire, &paths).unwrap();
    let mut out = [Scalar::Missing; 4];
    let n = 2_000_000;
    let mut acc = 0.0;
    let t = Instant::now();
    for _ in 0..n {
        ex.extract(std::hint::black_box(raw), &mut out).unwrap();
        acc += out[0].as_f64().unwrap_or(0.0);
    }
    let dt = t.elapsed().as_secs_f64();
    std::hint::black_box(acc);
    n as f64 / dt
}

#[test]
#[ignore]
fn extraction_speed() {
    let imu_raw = golden_payload("sensor_msgs.imu.cdr_le.json", |_| true);
    let js_raw = golden_payload("sensor_msgs.jointstate.cdr_le.json", |m| {
        m["value"].to_string().contains("wheel_left_joint")
    });
    for (dialect, wire, imu, js) in [
        (Dialect::Ros2, Wire::Cdr, imu_raw.clone(), js_raw.clone()),
        (
            Dialect::Ros1,
            Wire::Ros1,
            golden_payload("sensor_msgs.imu.ros1.json", |_| true),
            golden_payload("sensor_msgs.jointstate.ros1.json", |m| {
                m["value"].to_string().contains("wheel_left_joint")
            }),
        ),
    ] {
        let imu_defs = MsgDefs::builtin("sensor_msgs/Imu", dialect).unwrap();
        let js_defs = MsgDefs::builtin("sensor_msgs/JointState", dialect).unwrap();
        let r1 = rate(
            &imu_defs,
            wire,
            &["angular_velocity.z", "header.stamp"],
            &imu,
        );
        let r2 = rate(
            &js_defs,
            wire,
            &[
                "position[name=wheel_left_joint]",
                "position[name=wheel_right_joint]",
                "header.stamp",
            ],
            &js,
        );
        println!(
            "{wire:?}: Imu gyro z + stamp: {:.2} M msg/s ({} B); JointState 2 wheels by name + stamp: {:.2} M msg/s ({} B)",
            r1 / 1e6,
            imu.len(),
            r2 / 1e6,
            js.len()
        );
    }
}
