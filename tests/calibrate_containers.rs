//! The same simulated session, re-written by the independent Python `rosbags` library as a
//! ROS1 bag (lz4 chunks) and a rosbag2 sqlite3 bag with custom message types — 16-bit wheel
//! tick counters that wrap, and a StarGazer pose in cm/deg — calibrates to the same result as
//! the original MCAP, through a config file that maps the custom fields.

mod common;

use common::RunOk;

fn calibrate_json(rec: &std::path::Path, config: Option<&std::path::Path>) -> serde_json::Value {
    let mut cmd = common::odocal();
    cmd.args(["calibrate", "--json", "--quiet"]);
    if let Some(c) = config {
        cmd.arg("--config").arg(c);
    }
    let out = cmd.arg(rec).output().unwrap();
    assert!(
        out.status.success(),
        "{}: {}",
        rec.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn ros1_bag_and_rosbag2_with_custom_types_calibrate_like_the_mcap() {
    let dir = common::tempdir();
    let mcap = dir.path().join("s.mcap");
    common::odocal()
        .args([
            "simulate",
            "--seed",
            "11",
            "--e-b",
            "1.01",
            "--e-d",
            "1.004",
            "--back-and-forth",
            "5",
        ])
        .args([
            "--joint-rate",
            "10",
            "--imu-rate",
            "10",
            "--gt-rate",
            "5",
            "--out",
        ])
        .arg(&mcap)
        .run_ok();
    let script = common::root().join("tests/data/convert_session.py");
    let conv = dir.path().join("conv");
    std::process::Command::new(common::python())
        .arg(&script)
        .arg(&mcap)
        .arg(&conv)
        .run_ok();
    let cfg = dir.path().join("custom.toml");
    std::fs::write(
        &cfg,
        r#"
[encoder]
topic = "/wheel_encoder"
left = "left_ticks"
right = "right_ticks"
unit = "ticks"
counter_bits = 16
[ground_truth]
topic = "/stargazer"
x = "x_cm"
y = "y_cm"
yaw = "angle_deg"
yaw_unit = "deg"
position_scale = 0.01
"#,
    )
    .unwrap();
    let reference = calibrate_json(&mcap, None);
    let kinds = |v: &serde_json::Value| -> Vec<String> {
        v["runs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r["kind"].as_str().unwrap().to_string())
            .collect()
    };
    assert_eq!(kinds(&reference).len(), 5 + 10 + 1);
    for rec in [conv.join("session.bag"), conv.join("session_db3")] {
        let v = calibrate_json(&rec, Some(&cfg));
        assert_eq!(kinds(&v), kinds(&reference), "{}", rec.display());
        for (m, k) in [
            ("heading", "e_b"),
            ("heading", "e_d"),
            ("umbmark", "e_b"),
            ("umbmark", "e_d"),
        ] {
            let a = v["methods"][m][k].as_f64().unwrap();
            let b = reference["methods"][m][k].as_f64().unwrap();
            assert!(
                (a - b).abs() < 1e-6,
                "{} {m}.{k}: {a} vs {b}",
                rec.display()
            );
        }
        let (a, b) = (
            v["nonsystematic"]["k_r"].as_f64().unwrap(),
            reference["nonsystematic"]["k_r"].as_f64().unwrap(),
        );
        assert!((a / b - 1.0).abs() < 1e-3, "k_r {a} vs {b}");
    }
    // The truth is recovered from the custom-type bags too.
    let v = calibrate_json(&conv.join("session.bag"), Some(&cfg));
    assert!((v["methods"]["heading"]["e_b"].as_f64().unwrap() - 1.01).abs() < 0.004);
    assert!((v["methods"]["heading"]["e_d"].as_f64().unwrap() - 1.004).abs() < 0.001);
}

/// A real bag whose JointState joints have no wheel names: the error names the file, lists
/// the joints and gives an `[encoder]` section built from them (exit 1, nothing written).
#[test]
fn unnamed_wheel_joints_get_a_config_to_start_from() {
    let o = common::odocal()
        .args(["calibrate", "--quiet"])
        .arg(common::third_party("fake_joint_state.bag"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("fake_joint_state.bag: no wheel encoder topic found"),
        "{err}"
    );
    assert!(
        err.contains("/fake_joints_state (sensor_msgs/JointState; joints joint_0, joint_1"),
        "{err}"
    );
    assert!(err.contains("left = \"position[name=joint_0]\""), "{err}");
}
