//! The culprit, named (issue 23, item 6): ground truth against wheels against gyro on
//! simulated test-track sessions through the command line. An upside-down IMU read through a
//! configured `[gyro] rate = "angular_velocity.z"` while `/tf_static` declares it upside down:
//! the configured rate against tf is a typed error naming both, the gyro (not the wheels) is
//! blamed because the ground truth agrees with the wheels, and the heading method falls back to
//! the ground truth's headings and covers the truth. A gyro scale error beyond ±5 % is a
//! diagnosis, never a correction; within it, a correction as before. Swapped wheels (the gyro
//! and the ground truth agree) are still the wheels' fault.

mod common;

use common::RunOk;
use serde_json::Value;
use std::path::Path;

/// `simulate` a short test-track session (2 squares per direction, 4 back-and-forth lines)
/// with `args`; returns the true (E_b, E_d) relative to the belief.
fn session(out: &Path, args: &[&str]) -> (f64, f64) {
    let truth = out.with_extension("json");
    common::odocal()
        .args([
            "simulate",
            "--squares",
            "2",
            "--back-and-forth",
            "4",
            "--force",
        ])
        .args(args)
        .arg("--out")
        .arg(out)
        .arg("--truth")
        .arg(&truth)
        .run_ok();
    let t: Value = serde_json::from_str(&std::fs::read_to_string(truth).unwrap()).unwrap();
    let f = &t["factors_relative_to_belief"];
    (f["e_b"].as_f64().unwrap(), f["e_d"].as_f64().unwrap())
}

fn calibrate(rec: &Path, config: Option<&str>) -> Value {
    let mut cmd = common::odocal();
    cmd.arg("calibrate").arg(rec).args(["--quiet", "--json"]);
    let dir = common::tempdir();
    if let Some(text) = config {
        let cfg = dir.path().join("odocal.toml");
        std::fs::write(&cfg, text).unwrap();
        cmd.arg("--config").arg(&cfg);
    }
    serde_json::from_slice(&cmd.run_ok().stdout).unwrap()
}

fn message<'a>(v: &'a Value, code: &str) -> &'a str {
    v["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .find(|w| w["code"] == code)
        .unwrap_or_else(|| panic!("no {code} in {:?}", common::codes(v)))["message"]
        .as_str()
        .unwrap()
}

/// The number after `before` in a message ("... turned -0.99 times ...").
fn ratio(m: &str, before: &str) -> f64 {
    let rest = &m[m.find(before).unwrap_or_else(|| panic!("{before}: {m}")) + before.len()..];
    rest.split_whitespace().next().unwrap().parse().unwrap()
}

fn covers(ci: &Value, x: f64) -> bool {
    ci[0].as_f64().unwrap() <= x && x <= ci[1].as_f64().unwrap()
}

const Z_RATE: &str = "[gyro]\nrate = \"angular_velocity.z\"\n";

#[test]
fn an_upside_down_imu_read_through_its_z_rate_blames_the_gyro_not_the_wheels() {
    let dir = common::tempdir();
    for (seed, e_b, e_d) in [("2", "0.98", "0.992"), ("9", "1.012", "1.004")] {
        let rec = dir.path().join(format!("s{seed}.mcap"));
        let (tb, td) = session(
            &rec,
            &[
                "--seed",
                seed,
                "--e-b",
                e_b,
                "--e-d",
                e_d,
                "--imu-rpy-deg",
                "180,0,0",
            ],
        );
        let v = calibrate(&rec, Some(Z_RATE));
        let c = common::codes(&v);
        for bad in [
            "wheels-swapped",
            "gyro-scale-corrected",
            "geometry-mismatch",
        ] {
            assert!(!c.iter().any(|x| x == bad), "seed {seed}: {bad} in {c:?}");
        }
        let tf = message(&v, "gyro-rate-contradicts-tf");
        for both in ["angular_velocity.z", "+z", "/tf_static", "-z", "180"] {
            assert!(tf.contains(both), "{both}: {tf}");
        }
        let blame = message(&v, "gyro-contradicts-ground-truth");
        assert!(blame.contains("the gyro is at fault"), "{blame}");
        let r = ratio(blame, "the gyro turned ");
        assert!((r + 1.0).abs() < 0.1, "an inverted gyro: {blame}");
        assert!(v["methods"]["gyro"].is_null(), "seed {seed}");
        // The heading method from the ground truth's headings covers the truth, and gives the
        // parameters.
        let h = &v["methods"]["heading"];
        assert!(covers(&h["e_b_ci95"], tb), "seed {seed}: E_b {h:#} vs {tb}");
        assert!(covers(&h["e_d_ci95"], td), "seed {seed}: E_d {h:#} vs {td}");
        assert_eq!(v["parameters"]["method"], "heading", "seed {seed}");
        // Read through its declared mounting, the same IMU is fine: no blame, the gyro used.
        let v = calibrate(&rec, None);
        let c = common::codes(&v);
        for bad in [
            "gyro-rate-contradicts-tf",
            "gyro-contradicts-ground-truth",
            "gyro-scale-implausible",
            "wheels-swapped",
        ] {
            assert!(!c.iter().any(|x| x == bad), "seed {seed}: {bad} in {c:?}");
        }
        assert!(v["methods"]["gyro"].is_object());
        assert!(
            covers(&v["methods"]["heading"]["e_b_ci95"], tb),
            "seed {seed}"
        );
    }
}

#[test]
fn a_gyro_scale_error_beyond_five_percent_is_a_diagnosis_not_a_correction() {
    let dir = common::tempdir();
    for (s, seed) in [(0.08, "5"), (-0.06, "6"), (0.03, "7")] {
        let rec = dir.path().join(format!("g{seed}.mcap"));
        let (tb, td) = session(
            &rec,
            &["--seed", seed, "--gyro-scale-error", &s.to_string()],
        );
        let v = calibrate(&rec, None);
        let c = common::codes(&v);
        let g = &v["gyro_scale"];
        let measured = g["scale_error"].as_f64().unwrap();
        assert!((measured - s).abs() < 0.002, "{measured} vs {s}");
        let h = &v["methods"]["heading"];
        assert!(covers(&h["e_b_ci95"], tb), "scale {s}: E_b {h:#} vs {tb}");
        assert!(covers(&h["e_d_ci95"], td), "scale {s}: E_d {h:#} vs {td}");
        assert_eq!(v["parameters"]["method"], "heading");
        if s.abs() > 0.05 {
            assert_eq!(g["applied"], false, "scale {s}");
            assert!(!c.iter().any(|x| x == "gyro-scale-corrected"), "{c:?}");
            let m = message(&v, "gyro-scale-implausible");
            assert!(m.contains("not corrected") && m.contains("±5 %"), "{m}");
            assert!(v["methods"]["gyro"].is_null());
            let gyro = v["parameter_choice"]["methods"][3].clone();
            assert_eq!(gyro["usable"], false);
        } else {
            assert_eq!(g["applied"], true, "scale {s}");
            assert!(c.iter().any(|x| x == "gyro-scale-corrected"), "{c:?}");
            assert!(!c.iter().any(|x| x == "gyro-scale-implausible"), "{c:?}");
            assert!(v["methods"]["gyro"].is_object());
        }
    }
}

#[test]
fn swapped_wheels_are_still_the_wheels_fault_when_the_gyro_agrees_with_the_ground_truth() {
    let dir = common::tempdir();
    let rec = dir.path().join("sw.mcap");
    session(&rec, &["--seed", "4"]);
    let swapped = "[encoder]\ntopic = \"/joint_states\"\nleft = \"position[name=right_wheel_joint]\"\nright = \"position[name=left_wheel_joint]\"\n";
    let v = calibrate(&rec, Some(swapped));
    let c = common::codes(&v);
    assert!(
        !c.iter()
            .any(|x| x.starts_with("gyro-contradicts") || x == "gyro-scale-implausible"),
        "{c:?}"
    );
    // Extraction's side check says it first, against the ground truth's heading: the wheels'
    // difference follows the turning with a gain of −1.
    let m = message(&v, "wheels-swapped");
    assert!(m.contains("ground truth"), "{m}");
    let r = ratio(m, "follows the turning with gain ");
    assert!((r + 1.0).abs() < 0.1, "opposite turns: {m}");
    assert!(
        v["parameters"].is_null(),
        "no parameters from swapped wheels"
    );
}
