//! Field extraction speed per message (a benchmark, run on demand):
//! `cargo bench --no-default-features --bench msg_speed`
//!
//! Baseline in the same run: the full decoder (`msg::Decoder`, every field into a `Value`) on
//! the same payloads. Target (exit status 1 on a miss): the field-path extractor at least
//! [`TARGET_RATIO`] × as fast as the full decode, for Imu (2 fields) and JointState (2 wheels
//! by name + stamp), CDR and ROS1.

use std::time::Instant;

use odocal::msg::{Decoder, Dialect, Extractor, FieldPath, MsgDefs, Scalar, Wire};

/// Extractor rate / full-decode rate, at least.
const TARGET_RATIO: f64 = 2.0;

fn fixture(rel: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(rel)
}

/// Full decodes per second (the baseline).
fn decode_rate(defs: &MsgDefs, wire: Wire, raw: &[u8]) -> f64 {
    let d = Decoder::new(defs, wire).unwrap();
    let n = 300_000;
    let t = Instant::now();
    for _ in 0..n {
        std::hint::black_box(d.decode(std::hint::black_box(raw)).unwrap());
    }
    n as f64 / t.elapsed().as_secs_f64()
}

fn golden_payload(file: &str, pick: impl Fn(&serde_json::Value) -> bool) -> Vec<u8> {
    let p = fixture(&format!("ingest/golden/{file}"));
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

fn main() {
    let mut missed = 0;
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
        let (b1, b2) = (
            decode_rate(&imu_defs, wire, &imu),
            decode_rate(&js_defs, wire, &js),
        );
        for (what, r, b, len) in [
            ("Imu gyro z + stamp", r1, b1, imu.len()),
            ("JointState 2 wheels by name + stamp", r2, b2, js.len()),
        ] {
            let ok = r / b >= TARGET_RATIO;
            missed += !ok as u32;
            println!(
                "{wire:?} {what} ({len} B): extract {:.2} M msg/s, full decode {:.2} M msg/s, ratio {:.1}× (target ≥ {TARGET_RATIO}×) {}",
                r / 1e6,
                b / 1e6,
                r / b,
                if ok { "ok" } else { "MISSED" }
            );
        }
    }
    if missed > 0 {
        eprintln!("{missed} target(s) missed");
        std::process::exit(1);
    }
}
