//! `odocal simulate` end to end: write a small session with the binary, read it back with the
//! independent Python `mcap` + `mcap_ros2` readers and `rosbags` (its CDR codec on the raw
//! payloads, and `AnyReader` on the file), and compare with the same session simulated
//! in-process.

mod common;

use common::RunOk;

use clap::Parser;
use odocal::sim::{simulate, Script};

/// Flags of a small session (≈ 110 s): 2 back-and-forth runs on 3 m, 1 CW + 1 CCW square of
/// 2 m, one 2 m triangle, 16-bit counters, the publisher-restart field condition.
const SMALL: &[&str] = &[
    "--back-and-forth",
    "2",
    "--line-m",
    "3",
    "--squares",
    "1",
    "--side-m",
    "2",
    "--verification-side-m",
    "2",
    "--standstill-s",
    "5",
    "--run-stop-s",
    "3",
    "--counter-bits",
    "16",
    "--publisher-restart",
    "--seed",
    "7",
];

#[derive(Parser)]
struct Wrap {
    #[command(flatten)]
    args: odocal::api::simulate::SimulateOptions,
}

const READ_BACK: &str = r#"
import json, sys
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.typesys import get_typestore, Stores

ts = get_typestore(Stores.ROS2_HUMBLE)
out = {"topics": {}, "schemas": {}, "reserialized_equal": True, "log_time_sorted": True,
       "log_after_stamp": True}
with open(sys.argv[1], "rb") as f:
    r = make_reader(f, decoder_factories=[DecoderFactory()])
    out["profile"] = r.get_header().profile
    s = r.get_summary()
    for cid, c in s.channels.items():
        sc = s.schemas[c.schema_id]
        out["topics"][c.topic] = {"type": sc.name, "encoding": c.message_encoding,
                                  "schema_encoding": sc.encoding,
                                  "count": s.statistics.channel_message_counts[cid]}
        want, _ = ts.generate_msgdef(sc.name, ros_version=2)
        out["schemas"][sc.name] = sc.data.decode() == want
    out["compression"] = sorted({ci.compression for ci in s.chunk_indexes})
    last = 0
    firsts, lasts, imu = {}, {}, []
    for schema, channel, msg, dec in r.iter_decoded_messages():
        raw = ts.deserialize_cdr(msg.data, schema.name)
        if ts.serialize_cdr(raw, schema.name) != msg.data:
            out["reserialized_equal"] = False
        if msg.log_time < last:
            out["log_time_sorted"] = False
        last = msg.log_time
        st = raw.header.stamp
        stamp = st.sec * 1_000_000_000 + st.nanosec
        if msg.log_time < stamp or msg.publish_time != msg.log_time:
            out["log_after_stamp"] = False
        t = channel.topic
        if t == "/joint_states":
            rec = {"stamp": stamp, "name": list(dec.name), "position": list(raw.position),
                   "velocity": list(raw.velocity)}
        elif t == "/imu":
            assert dec.angular_velocity.z == raw.angular_velocity.z
            rec = {"stamp": stamp, "z": raw.angular_velocity.z,
                   "ocov0": raw.orientation_covariance[0], "frame": raw.header.frame_id}
            if len(imu) < 500:
                imu.append(raw.angular_velocity.z)
        else:
            p = raw.pose
            rec = {"stamp": stamp, "x": p.position.x, "y": p.position.y,
                   "qz": p.orientation.z, "qw": p.orientation.w, "frame": dec.header.frame_id}
        firsts.setdefault(t, rec)
        lasts[t] = rec
    out["first"] = firsts
    out["last"] = lasts
    out["imu_z_first500"] = imu

# rosbags' AnyReader opens the MCAP file directly and decodes with the file's own schemas.
from pathlib import Path
from rosbags.highlevel import AnyReader
with AnyReader([Path(sys.argv[1])]) as ar:
    out["anyreader_counts"] = {c.topic: c.msgcount for c in ar.connections}
    decoded = {}
    for con, t, raw in ar.messages():
        m = ar.deserialize(raw, con.msgtype)
        decoded[con.topic] = decoded.get(con.topic, 0) + 1
        if con.topic == "/joint_states":
            out["anyreader_last_names"] = list(m.name)
    out["anyreader_decoded"] = decoded
print(json.dumps(out))
"#;

#[test]
fn simulate_writes_an_mcap_that_rosbags_and_mcap_read_back() {
    let dir = common::tempdir();
    let mcap = dir.path().join("s.mcap");
    let truth = dir.path().join("s.truth.json");
    let out = common::odocal()
        .arg("simulate")
        .arg("--out")
        .arg(&mcap)
        .arg("--truth")
        .arg(&truth)
        .arg("--json")
        .args(SMALL)
        .run_ok();
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();

    // The same session in-process.
    let wrap = Wrap::parse_from(
        ["x", "--out", "unused"]
            .iter()
            .copied()
            .chain(SMALL.iter().copied()),
    );
    let session = simulate(&wrap.args.spec());
    let script: Script = serde_json::from_slice(&std::fs::read(&truth).unwrap()).unwrap();
    assert_eq!(script, session.script);

    let py = common::run_python(READ_BACK, &[&mcap]);
    let rb: serde_json::Value = serde_json::from_str(&py).unwrap();
    assert_eq!(rb["profile"], "ros2");
    assert_eq!(rb["compression"], serde_json::json!(["zstd"]));
    assert_eq!(
        rb["reserialized_equal"], true,
        "rosbags re-encodes differently"
    );
    assert_eq!(rb["log_time_sorted"], true);
    assert_eq!(rb["log_after_stamp"], true);
    for (topic, ty, n, key) in [
        (
            "/joint_states",
            "sensor_msgs/msg/JointState",
            session.joints.len(),
            "joint_states",
        ),
        ("/imu", "sensor_msgs/msg/Imu", session.imu.len(), "imu"),
        (
            "/stargazer/pose",
            "geometry_msgs/msg/PoseStamped",
            session.ground_truth.len(),
            "stargazer_pose",
        ),
    ] {
        let t = &rb["topics"][topic];
        assert_eq!(t["type"], ty);
        assert_eq!(t["encoding"], "cdr");
        assert_eq!(t["schema_encoding"], "ros2msg");
        assert_eq!(t["count"], n as u64, "{topic}");
        assert_eq!(summary["messages"][key], n as u64, "{topic}");
        assert_eq!(
            rb["schemas"][ty], true,
            "schema text of {ty} differs from rosbags'"
        );
    }

    // JointState: names and order before/after the publisher restart, positions, last stamp.
    let first = &rb["first"]["/joint_states"];
    assert_eq!(
        first["name"],
        serde_json::json!(["left_wheel_joint", "right_wheel_joint"])
    );
    let last = &rb["last"]["/joint_states"];
    assert_eq!(
        last["name"],
        serde_json::json!(["right_wheel_joint", "left_wheel_joint"])
    );
    assert_eq!(rb["anyreader_last_names"], last["name"]);
    let lj = session.joints.last().unwrap();
    assert_eq!(last["stamp"], lj.stamp_ns);
    assert_eq!(last["position"][0].as_f64().unwrap(), lj.position[1]);
    assert_eq!(last["position"][1].as_f64().unwrap(), lj.position[0]);
    assert_eq!(last["velocity"][1].as_f64().unwrap(), lj.velocity[0]);

    // Imu: the first 500 z rates exactly, no orientation.
    let zs: Vec<f64> = rb["imu_z_first500"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let want: Vec<f64> = session.imu[..500].iter().map(|s| s.yaw_rate).collect();
    assert_eq!(zs, want);
    assert_eq!(rb["first"]["/imu"]["ocov0"], -1.0);
    assert_eq!(rb["first"]["/imu"]["frame"], "imu_link");
    assert_eq!(
        rb["last"]["/imu"]["stamp"],
        session.imu.last().unwrap().stamp_ns
    );

    // Ground truth: frame, pose of the last sample, quaternion from yaw.
    let g = &rb["last"]["/stargazer/pose"];
    let lg = session.ground_truth.last().unwrap();
    assert_eq!(g["frame"], "map");
    assert_eq!(g["x"].as_f64().unwrap(), lg.pose.x);
    assert_eq!(g["y"].as_f64().unwrap(), lg.pose.y);
    let yaw = 2.0 * g["qz"].as_f64().unwrap().atan2(g["qw"].as_f64().unwrap());
    assert!((yaw - lg.pose.theta).abs() < 1e-12);
    assert_eq!(g["stamp"], lg.stamp_ns);

    assert_eq!(summary["end_ns"], session.script.end_ns);
    let bytes = std::fs::metadata(&mcap).unwrap().len();
    assert_eq!(summary["file_bytes"], bytes);
}

#[test]
fn simulate_refuses_to_overwrite_without_force() {
    let dir = common::tempdir();
    let mcap = dir.path().join("s.mcap");
    std::fs::write(&mcap, b"keep me").unwrap();
    let small = [
        "--back-and-forth",
        "0",
        "--squares",
        "0",
        "--verification",
        "0",
    ];
    let out = common::odocal()
        .args(["simulate", "--out"])
        .arg(&mcap)
        .args(small)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--force"));
    assert_eq!(std::fs::read(&mcap).unwrap(), b"keep me");
    let out = common::odocal()
        .args(["simulate", "--force", "--out"])
        .arg(&mcap)
        .args(small)
        .output()
        .unwrap();
    assert!(out.status.success());
    assert_eq!(&std::fs::read(&mcap).unwrap()[..8], b"\x89MCAP0\r\n");
    // No temporary files left behind.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
}

#[test]
fn simulate_rejects_bad_settings() {
    let dir = common::tempdir();
    let out = common::odocal()
        .args(["simulate", "--counter-bits", "12", "--out"])
        .arg(dir.path().join("x.mcap"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("16, 32 or 64"));
    assert!(!dir.path().join("x.mcap").exists());
}

/// The committed demo fixture still matches what the simulator makes from its recorded spec
/// (run kinds and times exactly, poses to 1e-9 to allow for libm differences). If this fails
/// after a deliberate simulator change, regenerate the fixture (fixtures/README.md).
#[test]
fn demo_fixture_matches_the_simulator() {
    let text = std::fs::read(common::fixture("demo/session.truth.json")).unwrap();
    let script: Script = serde_json::from_slice(&text).unwrap();
    let again = simulate(&script.spec).script;
    assert_eq!(again.runs.len(), script.runs.len());
    assert_eq!(again.end_ns, script.end_ns);
    for (a, b) in again.runs.iter().zip(&script.runs) {
        assert_eq!(
            (a.kind, a.start_ns, a.end_ns),
            (b.kind, b.start_ns, b.end_ns)
        );
        for (p, q) in [
            (a.true_end, b.true_end),
            (a.true_relative_end, b.true_relative_end),
        ] {
            assert!((p.x - q.x).abs() < 1e-9 && (p.y - q.y).abs() < 1e-9);
            assert!((p.theta - q.theta).abs() < 1e-9);
        }
    }
    let size = std::fs::metadata(common::fixture("demo/session.mcap"))
        .unwrap()
        .len();
    assert!(size < 5_000_000, "demo fixture grew to {size} bytes");
}

/// The simulator's physics against an oracle written from the definitions (math.md §1.3),
/// not from the simulator: on a noise-free session, Python integrates the recorded wheel
/// angles with the true geometry the truth file states (E_d = D_R/D_L about the nominal mean
/// diameter, b = E_b·b_n, both radii × E_s; exact arcs between samples), integrates the
/// recorded gyro, and reads the recorded ground truth; every run's motion by each of the
/// three must equal the run's `true_relative_end` in the truth file.
const PHYSICS: &str = r#"
import json, math, sys
from mcap.reader import make_reader
from rosbags.typesys import get_typestore, Stores

ts = get_typestore(Stores.ROS2_HUMBLE)
script = json.load(open(sys.argv[2]))
spec = script["spec"]
g, f, es = spec["geometry"], spec["factors"], spec["e_s"]
d = g["wheel_diameter_m"]
r_r = es * 2 * f["e_d"] / (f["e_d"] + 1) * d / 2
r_l = es * 2 / (f["e_d"] + 1) * d / 2
b = f["e_b"] * g["wheelbase_m"]
joints, imu, gt = [], [], []
with open(sys.argv[1], "rb") as fh:
    for schema, channel, msg in make_reader(fh).iter_messages():
        m = ts.deserialize_cdr(msg.data, schema.name)
        st = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        if channel.topic == "/joint_states":
            pos = dict(zip(m.name, m.position))
            joints.append((st, pos["left_wheel_joint"], pos["right_wheel_joint"]))
        elif channel.topic == "/imu":
            imu.append((st, m.angular_velocity.z))
        else:
            q = m.pose.orientation
            gt.append((st, m.pose.position.x, m.pose.position.y, 2 * math.atan2(q.z, q.w)))
joints.sort(); imu.sort(); gt.sort()

def rel(a, c):
    dx, dy = c[0] - a[0], c[1] - a[1]
    ca, sa = math.cos(a[2]), math.sin(a[2])
    return (ca * dx + sa * dy, -sa * dx + ca * dy, c[2] - a[2])

out = []
for run in script["runs"]:
    if run["kind"] == "standstill":
        continue
    t0, t1 = run["start_ns"], run["end_ns"]
    js = [j for j in joints if t0 - 50_000_000 <= j[0] <= t1 + 50_000_000]
    x = y = th = 0.0
    for (_, l0, r0), (_, l1, r1) in zip(js, js[1:]):
        sr, sl = r_r * (r1 - r0), r_l * (l1 - l0)
        ds, dth = 0.5 * (sr + sl), (sr - sl) / b
        if abs(dth) > 1e-12:
            rad = ds / dth
            x += rad * (math.sin(th + dth) - math.sin(th))
            y -= rad * (math.cos(th + dth) - math.cos(th))
        else:
            x += ds * math.cos(th)
            y += ds * math.sin(th)
        th += dth
    gyro = 0.0
    ims = [s for s in imu if t0 - 50_000_000 <= s[0] <= t1 + 50_000_000]
    for (a, za), (c, zc) in zip(ims, ims[1:]):
        gyro += 0.5 * (za + zc) * (c - a) * 1e-9
    before = [p for p in gt if p[0] <= t0][-1]
    after = [p for p in gt if p[0] >= t1][0]
    gr = rel(before[1:], after[1:])
    out.append({"kind": run["kind"], "truth": run["true_relative_end"], "wheels": [x, y, th],
                "gyro": gyro, "gt": list(gr)})
print(json.dumps(out))
"#;

#[test]
fn noise_free_recording_agrees_with_its_truth_under_the_stated_geometry() {
    let dir = tempfile::tempdir().unwrap();
    let (mcap, truth) = (dir.path().join("s.mcap"), dir.path().join("s.json"));
    common::odocal()
        .args([
            "simulate",
            "--noise-free",
            "--back-and-forth",
            "2",
            "--line-m",
            "3",
        ])
        .args([
            "--squares",
            "1",
            "--side-m",
            "2",
            "--seed",
            "3",
            "--e-b",
            "0.98",
        ])
        .args(["--e-d", "0.992", "--e-s", "1.004", "--out"])
        .arg(&mcap)
        .arg("--truth")
        .arg(&truth)
        .run_ok();
    let py = common::run_python(PHYSICS, &[&mcap, &truth]);
    let runs: Vec<serde_json::Value> = serde_json::from_str(&py).unwrap();
    assert!(runs.len() >= 5, "{runs:?}");
    let wrap = |a: f64| {
        (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
    };
    for r in &runs {
        let t = &r["truth"];
        let (tx, ty, tth) = (
            t["x"].as_f64().unwrap(),
            t["y"].as_f64().unwrap(),
            t["theta"].as_f64().unwrap(),
        );
        let w: Vec<f64> = serde_json::from_value(r["wheels"].clone()).unwrap();
        let gt: Vec<f64> = serde_json::from_value(r["gt"].clone()).unwrap();
        let gyro = r["gyro"].as_f64().unwrap();
        // Wheels: exact arcs on 4096-tick encoders (quantisation ≈ 0.1 mm, 0.2 mrad).
        assert!(
            (w[0] - tx).abs() < 2e-3 && (w[1] - ty).abs() < 2e-3 && (w[2] - tth).abs() < 1e-3,
            "{}: wheels {w:?} vs truth ({tx}, {ty}, {tth})",
            r["kind"]
        );
        // Gyro: trapezoid over 100 Hz samples of piecewise-constant rates.
        assert!(
            wrap(gyro - tth).abs() < 2e-3,
            "{}: gyro {gyro} vs {tth}",
            r["kind"]
        );
        // Ground truth: noise-free poses at the stops.
        assert!(
            (gt[0] - tx).abs() < 1e-6
                && (gt[1] - ty).abs() < 1e-6
                && wrap(gt[2] - tth).abs() < 1e-6,
            "{}: ground truth {gt:?} vs ({tx}, {ty}, {tth})",
            r["kind"]
        );
    }
}

/// The checks of free driving and fleets are the library's (`api::simulate::document`, what the
/// Python binding calls too): a bad setting is a typed bad-input error naming the option, and
/// nothing is written.
#[test]
fn the_library_checks_free_drive_and_fleet_settings() {
    let dir = common::tempdir();
    let out = dir.path().join("o");
    let cases: [(&[&str], &str); 6] = [
        (
            &["--free-drive", "--gps-fault", "bogus"],
            "--gps-fault bogus",
        ),
        (
            &["--free-drive", "--gt-lever-arm", "0.1,0"],
            "--gt-lever-arm",
        ),
        (&["--free-drive", "--imu-rpy-deg", "0,0,90"], "add --imu"),
        (&["--free-drive", "--interval-s", "0"], "--interval-s"),
        (
            &["--fleet", "2", "--start-date", "2026-13-45"],
            "--start-date",
        ),
        (
            &["--fleet", "2", "--change", "r1:9:E_d:+0.1"],
            "--change 'r1:9:E_d:+0.1'",
        ),
    ];
    for (flags, want) in cases {
        let wrap = Wrap::parse_from(
            ["x", "--out", out.to_str().unwrap()]
                .iter()
                .chain(flags)
                .copied(),
        );
        let e = odocal::api::simulate::document(&wrap.args).unwrap_err();
        assert_eq!(e.kind(), odocal::ErrorKind::BadInput, "{flags:?}: {e}");
        assert!(e.to_string().contains(want), "{flags:?}: {e}");
        assert!(!out.exists(), "{flags:?} wrote {}", out.display());
    }
}
