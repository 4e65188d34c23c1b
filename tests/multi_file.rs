//! Several files of one session: the robot's topics in one file and the ground truth in another
//! recorded on a machine whose clock is off by 0.25 s calibrate like the single-file session,
//! with the offset found from the motion; overlapping files export as one stream merged by
//! (log time, file order); files far apart stay separate recordings.

mod common;

use common::RunOk;
use odocal::sim::{mcap_out::write_mcap_file, simulate, Session, SessionSpec};

/// A short paper-protocol session (a few minutes of robot time).
fn session() -> Session {
    let mut s = SessionSpec::paper();
    s.seed = 7;
    s.protocols.standstill_s = 10.0;
    s.protocols.back_and_forth = 4;
    s.protocols.line_m = 3.0;
    s.protocols.squares = 3;
    s.protocols.side_m = 2.0;
    s.protocols.verification = 0;
    s.encoder.rate_hz = 25.0;
    s.gyro.rate_hz = 50.0;
    s.ground_truth.rate_hz = 10.0;
    simulate(&s)
}

fn calibrate_json(recs: &[&std::path::Path]) -> serde_json::Value {
    let mut cmd = common::odocal();
    cmd.args(["calibrate", "--json", "--quiet"]);
    for r in recs {
        cmd.arg(r);
    }
    let out = cmd.run_ok();
    serde_json::from_slice(&out.stdout).unwrap()
}

fn factors(v: &serde_json::Value, method: &str) -> (f64, f64) {
    let m = &v["methods"][method];
    (m["e_b"].as_f64().unwrap(), m["e_d"].as_f64().unwrap())
}

#[test]
fn ground_truth_from_another_machine_calibrates_like_one_file_and_reports_the_offset() {
    const SHIFT_NS: u64 = 250_000_000;
    let sess = session();
    let dir = common::tempdir();
    let one = dir.path().join("session.mcap");
    write_mcap_file(&sess, &one, false).unwrap();

    let mut robot = sess.clone();
    robot.ground_truth.clear();
    let robot_path = dir.path().join("robot.mcap");
    write_mcap_file(&robot, &robot_path, false).unwrap();
    let mut gt = sess.clone();
    gt.joints.clear();
    gt.imu.clear();
    for p in &mut gt.ground_truth {
        p.stamp_ns += SHIFT_NS;
        p.log_time_ns += SHIFT_NS;
    }
    let gt_path = dir.path().join("mocap.mcap");
    write_mcap_file(&gt, &gt_path, false).unwrap();

    let reference = calibrate_json(&[&one]);
    let two = calibrate_json(&[&robot_path, &gt_path]);
    // Of one file, only the IMU's clock against the encoders' (the same in both analyses).
    let sensors = |v: &serde_json::Value| -> Vec<String> {
        v["clock_offsets"]
            .as_array()
            .unwrap()
            .iter()
            .map(|o| o["sensor"].as_str().unwrap().to_string())
            .collect()
    };
    assert_eq!(sensors(&reference), ["gyro"]);
    for k in ["offset_s", "ci95", "applied"] {
        assert_eq!(
            reference["clock_offsets"][0][k], two["clock_offsets"][1][k],
            "{k}"
        );
    }
    for method in ["heading", "umbmark"] {
        let (rb, rd) = factors(&reference, method);
        let (b, d) = factors(&two, method);
        eprintln!("{method}: one file E_b {rb} E_d {rd}; two files E_b {b} E_d {d}");
        assert!(
            (rb - b).abs() < 1e-4 && (rd - d).abs() < 1e-4,
            "{method}: single file E_b {rb} E_d {rd}, two files E_b {b} E_d {d}"
        );
    }
    assert_eq!(sensors(&two), ["ground_truth", "gyro"]);
    let o = &two["clock_offsets"][0];
    assert!(o["file"].as_str().unwrap().ends_with("mocap.mcap"), "{o}");
    let est = o["offset_s"].as_f64().unwrap();
    eprintln!("clock offset {o}");
    assert!((est - 0.25).abs() < 0.010, "offset {est}");
    let ci = o["ci95"].as_array().unwrap();
    let (lo, hi) = (ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap());
    assert!(lo < est && est < hi && hi - lo < 0.05, "ci [{lo}, {hi}]");
    assert_eq!(o["applied"], true);
    let g = &two["grouping"];
    assert_eq!(g[0]["joined"], "overlapping", "{g}");
    assert_eq!(g[0]["paths"].as_array().unwrap().len(), 2);

    // The text report says it too.
    let out = common::odocal()
        .args(["calibrate", "--quiet"])
        .arg(&robot_path)
        .arg(&gt_path)
        .run_ok();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("ground truth from another file"), "{text}");
    assert!(text.contains("overlapping in time"), "{text}");

    // A configured offset overrides the estimate.
    let cfg = dir.path().join("offset.toml");
    std::fs::write(&cfg, "[time]\nground_truth_offset_s = 0.25\n").unwrap();
    let out = common::odocal()
        .args(["calibrate", "--json", "--quiet", "--config"])
        .arg(&cfg)
        .arg(&robot_path)
        .arg(&gt_path)
        .run_ok();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["clock_offsets"][0]["sensor"], "ground_truth");
    assert_eq!(v["clock_offsets"][0]["source"], "config");
    assert_eq!(v["clock_offsets"][0]["offset_s"], 0.25);
    for method in ["heading", "umbmark"] {
        let (rb, rd) = factors(&reference, method);
        let (b, d) = factors(&v, method);
        assert!((rb - b).abs() < 1e-4 && (rd - d).abs() < 1e-4, "{method}");
    }
}

#[test]
fn overlapping_files_export_as_one_stream_merged_by_log_time_then_file_order() {
    let sess = session();
    let dir = common::tempdir();
    // /imu split between two files: even messages in a, odd ones in b, and every 10th message
    // of a duplicated into b at the same log time (a tie: a's comes first, a given first).
    let mut a = sess.clone();
    let mut b = sess.clone();
    a.joints.clear();
    a.ground_truth.clear();
    b.joints.clear();
    b.ground_truth.clear();
    a.imu = sess.imu.iter().step_by(2).copied().collect();
    b.imu = sess
        .imu
        .iter()
        .enumerate()
        .filter(|(i, _)| i % 2 == 1 || i % 20 == 0)
        .map(|(i, s)| {
            let mut s = *s;
            if i % 20 == 0 {
                s.yaw_rate = 1000.0 + i as f64; // marks b's copy of a tie
            }
            s
        })
        .collect();
    let (pa, pb) = (dir.path().join("a.mcap"), dir.path().join("b.mcap"));
    write_mcap_file(&a, &pa, false).unwrap();
    write_mcap_file(&b, &pb, false).unwrap();
    let out = dir.path().join("imu.jsonl");
    common::odocal()
        .args([
            "export", "--quiet", "--topic", "/imu", "--format", "jsonl", "--fields",
        ])
        .arg("angular_velocity.z")
        .arg("--out")
        .arg(&out)
        .arg(&pa)
        .arg(&pb)
        .run_ok();
    let got: Vec<(u64, f64)> = std::fs::read_to_string(&out)
        .unwrap()
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            (
                v["log_time_ns"].as_u64().unwrap(),
                v["angular_velocity.z"].as_f64().unwrap(),
            )
        })
        .collect();
    // Independent expectation: both files' messages, stably sorted by (log time, file).
    let mut want: Vec<(u64, usize, f64)> = a
        .imu
        .iter()
        .map(|s| (s.log_time_ns, 0, s.yaw_rate))
        .chain(b.imu.iter().map(|s| (s.log_time_ns, 1, s.yaw_rate)))
        .collect();
    want.sort_by_key(|w| (w.0, w.1));
    let want: Vec<(u64, f64)> = want.into_iter().map(|w| (w.0, w.2)).collect();
    assert_eq!(got.len(), want.len());
    assert_eq!(got, want);
    let ties = got.windows(2).filter(|w| w[0].0 == w[1].0).count();
    assert!(ties >= 10, "only {ties} ties exercised");
}

#[test]
fn files_far_apart_are_separate_recordings_and_inspect_says_how_files_were_grouped() {
    let sess = session();
    let dir = common::tempdir();
    let (pa, pb) = (dir.path().join("a.mcap"), dir.path().join("b.mcap"));
    write_mcap_file(&sess, &pa, false).unwrap();
    let mut late = sess.clone();
    let day = 86_400_000_000_000u64;
    for j in &mut late.joints {
        j.stamp_ns += day;
        j.log_time_ns += day;
    }
    for j in &mut late.imu {
        j.stamp_ns += day;
        j.log_time_ns += day;
    }
    for j in &mut late.ground_truth {
        j.stamp_ns += day;
        j.log_time_ns += day;
    }
    write_mcap_file(&late, &pb, false).unwrap();
    let out = common::odocal()
        .args(["inspect", "--json"])
        .arg(&pa)
        .arg(&pb)
        .run_ok();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let recs = v["recordings"].as_array().unwrap();
    assert_eq!(recs.len(), 2);
    assert_eq!(recs[0]["joined"], "single");
    let out = common::odocal()
        .args(["calibrate", "--json", "--quiet", "--each"])
        .arg(&pa)
        .arg(&pb)
        .run_ok();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v.as_array().unwrap().len(), 2);
    let out = common::odocal()
        .args(["calibrate", "--json", "--quiet"])
        .arg(&pa)
        .arg(&pb)
        .run_ok();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["grouping"].as_array().unwrap().len(), 2, "pooled");
}
