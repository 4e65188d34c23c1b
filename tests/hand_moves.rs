//! Hand moves and carrying (issue 23 item 3): a robot turned, lifted or carried by hand is
//! left out of the gyro method's intervals and of the IMU's axis detection. Through the
//! command line, on the test-track session whose back-and-forth runs return by a hand turn
//! (30 hand turns at the far ends) with the ground truth left out of the recording and the
//! IMU's mounting undeclared: the gyro method was refused there (`gyro-unmatched`,
//! correlation 0.54 over 463 intervals) and the axis detection gave up (z +0.53).

mod common;

use common::RunOk;
use serde_json::Value;

/// `simulate --protocol hand-turn --no-ground-truth --undeclared imu --seed SEED`, calibrated
/// with `calibrate --json`: the report.
fn hand_turn_session(seed: u64, dir: &std::path::Path) -> Value {
    let rec = dir.join(format!("hand-turn-{seed}.mcap"));
    common::odocal()
        .args(["simulate", "--protocol", "hand-turn", "--no-ground-truth"])
        .args(["--undeclared", "imu", "--seed", &seed.to_string(), "-o"])
        .arg(&rec)
        .run_ok();
    let out = common::odocal()
        .args(["calibrate", "--json"])
        .arg(&rec)
        .run_ok();
    serde_json::from_slice(&out.stdout).expect("JSON on stdout")
}

/// The reports of seeds 1..=3, simulated and calibrated two at a time.
fn reports(seeds: &[u64]) -> Vec<(u64, Value)> {
    let dir = common::tempdir();
    std::thread::scope(|sc| {
        let hs: Vec<_> = seeds
            .iter()
            .map(|&s| {
                let d = dir.path();
                sc.spawn(move || (s, hand_turn_session(s, d)))
            })
            .collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    })
}

#[test]
fn hand_turns_are_left_out_of_the_axis_detection_and_the_gyro_method() {
    for (seed, v) in reports(&[1, 2, 3]) {
        // The axis is found from the data despite the hand turns.
        let f = &v["frames"]["gyro"];
        assert_eq!(f["source"], "detected", "seed {seed}: {f}");
        assert_eq!(f["axis"], "+z", "seed {seed}: {f}");
        assert!(f["correlations"]["z"].as_f64().unwrap() > 0.95, "{f}");
        // The gyro method is estimated, every hand turn left out of its intervals (the
        // segmentation finds all 30).
        let g = &v["methods"]["gyro"];
        assert!(
            g.is_object(),
            "seed {seed}: no gyro method: {}",
            v["warnings"]
        );
        let n = g["handling_excluded"].as_u64().unwrap();
        assert!(n >= 30, "seed {seed}: {n} handled stretches");
        assert!(g["handling_excluded_s"].as_f64().unwrap() > 30.0 * 2.0);
        assert!(g["residual_check"]["correlation"].as_f64().unwrap() > 0.99);
        let c = common::codes(&v);
        for bad in ["gyro-unmatched", "gyro-axis-unclear"] {
            assert!(!c.iter().any(|x| x == bad), "seed {seed}: {c:?}");
        }
    }
}

/// The acceptance. The IMU clock offset comes from the whole recording (extraction's
/// clock step): read off the first 5 minutes, which in this session hold straight runs and
/// hand turns only, it came out +0.15 to +0.28 s against a true ≈ 0 for seeds 2, 4, 5 and 6
/// (E_b then 1.04-1.09).
#[test]
fn hand_turn_sessions_without_ground_truth_give_the_gyro_method_at_the_truth() {
    // The simulator's default robot: E_b 0.980, E_d 0.992; its gyro has no scale error.
    for (seed, v) in reports(&[1, 2, 3, 4]) {
        let g = &v["methods"]["gyro"];
        assert!(
            g.is_object(),
            "seed {seed}: no gyro method: {}",
            v["warnings"]
        );
        let num = |k: &str| g[k].as_f64().unwrap();
        assert!(
            (num("e_d") - 0.992).abs() < 5e-4,
            "seed {seed}: E_d {}",
            num("e_d")
        );
        assert!(
            (num("e_b") - 0.980).abs() < 3e-3,
            "seed {seed}: E_b {}",
            num("e_b")
        );
        let n = g["handling_excluded"].as_u64().unwrap();
        assert!((30..=32).contains(&n), "seed {seed}: {n} handled stretches");
        let c = common::codes(&v);
        assert!(!c.iter().any(|x| x == "multiplier-absorbs-slip"), "{c:?}");
    }
}

#[test]
fn a_free_drive_with_hand_moves_and_carrying_calibrates_through_the_cli() {
    // One drive (a check of the path, not a coverage claim: tests/gyro_method.rs's coverage
    // test draws hand moves and carrying into 200 drives): 10 min, 6 hand moves, 3 carries.
    let dir = common::tempdir();
    let rec = dir.path().join("handled.mcap");
    let truth = dir.path().join("handled.json");
    common::odocal()
        .args(["simulate", "--free-drive", "--imu", "--no-reference"])
        .args([
            "--duration-s",
            "600",
            "--free-hand-moves",
            "6",
            "--free-carries",
            "3",
        ])
        .args(["--e-b", "1.02", "--e-d", "0.995", "--seed", "11", "--truth"])
        .arg(&truth)
        .arg("-o")
        .arg(&rec)
        .run_ok();
    let t: Value = serde_json::from_str(&std::fs::read_to_string(&truth).unwrap()).unwrap();
    assert_eq!(
        t["carried_s"].as_array().unwrap().len(),
        3,
        "{}",
        t["carried_s"]
    );
    let out = common::odocal()
        .args(["calibrate", "--json"])
        .arg(&rec)
        .run_ok();
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let g = &v["methods"]["gyro"];
    let num = |k: &str| g[k].as_f64().unwrap();
    assert!((num("e_d") - 0.995).abs() < 1e-3, "{g}");
    assert!((num("e_b") - 1.02).abs() < 2e-3, "{g}");
    // The carries (4-10 s each) and the hand moves that turned the robot are left out.
    assert!(g["handling_excluded"].as_u64().unwrap() >= 3, "{g}");
    assert!(num("handling_excluded_s") > 12.0, "{g}");
    let text = common::odocal().arg("calibrate").arg(&rec).run_ok();
    let text = String::from_utf8(text.stdout).unwrap();
    assert!(text.contains("handled: "), "{text}");
}
