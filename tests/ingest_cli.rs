//! `odocal inspect` and `odocal export` from the command line: output, JSON keys, exit codes
//! (0 clean, 1 error, 2 usage, 3 data loss) and no overwrite without `--force`.

mod common;

fn jackal() -> std::path::PathBuf {
    common::third_party("jackal_odom_imu.bag")
}

#[test]
fn inspect_table_and_json() {
    let out = common::odocal()
        .arg("inspect")
        .arg(jackal())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("ROS1 bag v2.0") && text.contains("/imu/data") && text.contains("embedded"),
        "{text}"
    );

    let out = common::odocal()
        .arg("inspect")
        .arg("--json")
        .arg(jackal())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for k in [
        "format",
        "start_ns",
        "end_ns",
        "topics",
        "compression",
        "duration_s",
    ] {
        assert!(v.get(k).is_some(), "missing key {k}");
    }
    let topics = v["topics"].as_array().unwrap();
    let imu = topics.iter().find(|t| t["name"] == "/imu/data").unwrap();
    assert_eq!(imu["type"], "sensor_msgs/Imu");
    assert_eq!(imu["count"], 3061);
    assert_eq!(v["start_ns"], 47_580_000_000u64);
}

#[test]
fn exit_codes() {
    let dir = common::tempdir();
    // usage
    let out = common::odocal().arg("inspect").output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    // error: not a recording
    let junk = dir.path().join("junk.bag");
    std::fs::write(&junk, b"hello world").unwrap();
    let out = common::odocal().arg("inspect").arg(&junk).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("junk.bag"));
    // data loss: a truncated bag
    let bytes = std::fs::read(jackal()).unwrap();
    let cut = dir.path().join("cut.bag");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let out = common::odocal().arg("inspect").arg(&cut).output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("truncated"));
    let o = dir.path().join("cut.jsonl");
    let out = common::odocal()
        .args([
            "export",
            "--topic",
            "/imu/data",
            "--format",
            "jsonl",
            "--out",
        ])
        .arg(&o)
        .arg(&cut)
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(std::fs::read_to_string(&o).unwrap().lines().count() > 100);
}

#[test]
fn export_jsonl_fields_and_no_overwrite() {
    let dir = common::tempdir();
    let o = dir.path().join("imu.jsonl");
    let run = |force: bool| {
        let mut c = common::odocal();
        c.args([
            "export",
            "--topic",
            "/imu/data",
            "--fields",
            "angular_velocity.z,linear_acceleration.x",
            "--format",
            "jsonl",
            "--out",
        ])
        .arg(&o)
        .arg(jackal());
        if force {
            c.arg("--force");
        }
        c.output().unwrap()
    };
    let out = run(false);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&o).unwrap();
    assert_eq!(text.lines().count(), 3061);
    let first: serde_json::Value = serde_json::from_str(text.lines().next().unwrap()).unwrap();
    for k in [
        "log_time_ns",
        "stamp_ns",
        "angular_velocity.z",
        "linear_acceleration.x",
    ] {
        assert!(first.get(k).is_some(), "missing {k}: {first}");
    }
    assert_eq!(first["stamp_ns"], 47_580_000_000u64);
    // existing file: refused, untouched
    std::fs::write(&o, "keep").unwrap();
    let out = run(false);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--force"));
    assert_eq!(std::fs::read_to_string(&o).unwrap(), "keep");
    let out = run(true);
    assert_eq!(out.status.code(), Some(0));
    assert_eq!(std::fs::read_to_string(&o).unwrap().lines().count(), 3061);
}

#[test]
fn export_refuses_unknown_topic_and_field() {
    let dir = common::tempdir();
    let o = dir.path().join("x.jsonl");
    for extra in [
        vec!["--topic", "/nope"],
        vec!["--topic", "/imu/data", "--fields", "no_such_field"],
    ] {
        let out = common::odocal()
            .arg("export")
            .args(&extra)
            .args(["--format", "jsonl", "--out"])
            .arg(&o)
            .arg(jackal())
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(1), "{extra:?}");
        assert!(!o.exists());
    }
}

#[test]
fn export_full_rows_round_trip_floats_exactly() {
    let dir = common::tempdir();
    let o = dir.path().join("odom.jsonl");
    let out = common::odocal()
        .args([
            "export",
            "--topic",
            "/jackal_velocity_controller/odom",
            "--format",
            "jsonl",
            "--quiet",
            "--out",
        ])
        .arg(&o)
        .arg(jackal())
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Compare with rosbags' deserialization, bit for bit.
    let script = r#"
import sys, json
from pathlib import Path
from rosbags.rosbag1 import Reader
from rosbags.typesys import Stores, get_typestore
ts = get_typestore(Stores.ROS1_NOETIC)
rows = [json.loads(l) for l in open(sys.argv[2])]
with Reader(Path(sys.argv[1])) as r:
    msgs = [(t, ts.deserialize_ros1(raw, c.msgtype)) for c, t, raw in r.messages()
            if c.topic == '/jackal_velocity_controller/odom']
assert len(rows) == len(msgs), (len(rows), len(msgs))
for row, (t, m) in zip(rows, msgs):
    assert row['log_time_ns'] == t
    assert row['pose.pose.position.x'] == m.pose.pose.position.x
    assert row['twist.twist.angular.z'] == m.twist.twist.angular.z
    assert row['pose.covariance[35]'] == m.pose.covariance[35]
    assert row['child_frame_id'] == m.child_frame_id
print('ok')
"#;
    let res = common::run_python(script, &[&jackal(), &o]);
    assert_eq!(res.trim(), "ok");
}

#[test]
fn export_csv_parquet_or_clear_refusal() {
    let dir = common::tempdir();
    for fmt in ["csv", "parquet"] {
        let o = dir.path().join(format!("imu.{fmt}"));
        let out = common::odocal()
            .args(["export", "--topic", "/imu/data", "--format", fmt, "--out"])
            .arg(&o)
            .arg(jackal())
            .output()
            .unwrap();
        if fmt == "csv" || cfg!(feature = "tables") {
            assert_eq!(
                out.status.code(),
                Some(0),
                "{}",
                String::from_utf8_lossy(&out.stderr)
            );
            let script = r#"
import sys, polars as pl
df = pl.read_csv(sys.argv[1]) if sys.argv[1].endswith('.csv') else pl.read_parquet(sys.argv[1])
assert df.height == 3061, df.height
assert df['stamp_ns'][0] == 47_580_000_000
print(sorted(df.columns)[:3])
"#;
            common::run_python(script, &[&o]);
        } else {
            assert_eq!(out.status.code(), Some(1));
            assert!(String::from_utf8_lossy(&out.stderr).contains("--features full"));
            assert!(!o.exists());
        }
    }
}

/// `--threads N` changes nothing in what is exported; 0 is a usage error.
#[test]
fn threads_option_gives_the_same_export() {
    let dir = common::tempdir();
    for (i, (rec, topic)) in [
        (jackal(), "/imu/data"),
        (common::fixture("ingest/recordings/ros1_bz2.bag"), "/imu"),
        (common::fixture("demo/session.mcap"), "/imu"),
    ]
    .iter()
    .enumerate()
    {
        let mut texts = Vec::new();
        for n in ["1", "3"] {
            let out = dir.path().join(format!("{i}-{n}.jsonl"));
            let st = common::odocal()
                .args(["export", "--quiet", "--threads", n, "--topic", topic])
                .args(["--format", "jsonl", "--out"])
                .arg(&out)
                .arg(rec)
                .output()
                .unwrap();
            assert_eq!(
                st.status.code(),
                Some(0),
                "{}",
                String::from_utf8_lossy(&st.stderr)
            );
            texts.push(std::fs::read_to_string(&out).unwrap());
        }
        assert!(texts[0].lines().count() > 2, "{}", rec.display());
        assert_eq!(texts[0], texts[1], "{}", rec.display());
    }
    let out = common::odocal()
        .args(["inspect", "--threads", "0"])
        .arg(jackal())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
}

/// A reader that quits early (`odocal segment --json REC | head -c 10`) is ordinary use: the
/// command must finish quietly with its own exit code, not panic on the broken pipe. The read
/// end is closed before the command writes anything, so every write it makes fails with EPIPE
/// whatever the output's size (a pipe buffers 64 KiB).
#[test]
fn closed_stdout_is_not_an_error() {
    use std::process::Stdio;
    let demo = common::fixture("demo/session.mcap");
    let cases: [&[&str]; 5] = [
        &["segment", "--json"],
        &["segment"],
        &["replay", "--json"],
        &["inspect", "--check", "--json"],
        &["calibrate", "--json", "--quiet"],
    ];
    for args in cases {
        let mut child = common::odocal()
            .args(args)
            .arg(&demo)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        drop(child.stdout.take());
        let out = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !err.contains("panicked") && !err.contains("Broken pipe"),
            "{args:?}: {err}"
        );
        assert_eq!(out.status.code(), Some(0), "{args:?}: {err}");
    }
}
