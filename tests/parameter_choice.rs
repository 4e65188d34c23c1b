//! Which method writes the parameters (issue 23, item 2): by default the first usable method
//! in the evidence order heading > umbmark > trajectory > gyro (README "Which method writes
//! the parameters"), `--method` forcing one. Through the command line: an outdoor drive with
//! wheels, an IMU and a GPS and no ground truth writes the gyro method's parameters (what
//! `--method gyro` writes), the demo session the heading method's although the gyro method
//! is usable there too, and a recording where no method is usable writes nothing and says
//! why for each method.

mod common;

use common::RunOk;
use serde_json::Value;
use std::path::Path;

fn schema_errors(v: &Value) -> Vec<String> {
    let schema: Value = serde_json::from_str(
        &std::fs::read_to_string(common::root().join("docs/report.schema.json")).unwrap(),
    )
    .unwrap();
    let val = jsonschema::validator_for(&schema).unwrap();
    val.iter_errors(v)
        .map(|e| format!("{e} at {}", e.instance_path))
        .collect()
}

/// `calibrate REC --json --ros2-control YAML [args]`: the document and the file's text.
fn calibrate(rec: &Path, yaml: &Path, args: &[&str]) -> (Value, String) {
    let out = common::odocal()
        .arg("calibrate")
        .arg(rec)
        .args(["--quiet", "--json", "--force", "--ros2-control"])
        .arg(yaml)
        .args(args)
        .run_ok();
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let errs = schema_errors(&v);
    assert!(errs.is_empty(), "{errs:#?}");
    (v, std::fs::read_to_string(yaml).unwrap())
}

/// The parameter file without its comments (the header says how the method was chosen).
fn keys(yaml: &str) -> Vec<&str> {
    yaml.lines().filter(|l| !l.starts_with('#')).collect()
}

/// The numbers of `parameters` (everything but how the method was chosen).
fn numbers(p: &Value) -> Value {
    let mut p = p.clone();
    let o = p.as_object_mut().unwrap();
    o.remove("selection");
    o.remove("why");
    p
}

fn candidate<'a>(v: &'a Value, method: &str) -> &'a Value {
    v["parameter_choice"]["methods"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["method"] == method)
        .unwrap_or_else(|| panic!("{method} in parameter_choice.methods"))
}

#[test]
fn an_outdoor_imu_drive_without_ground_truth_writes_the_gyro_methods_parameters() {
    let dir = common::tempdir();
    // Robots, drives and GPS scales varied: the choice must not depend on the numbers.
    for (seed, e_b, e_d, e_s, duration) in [
        ("3", "0.98", "0.992", "1.0", "600"),
        ("8", "1.01", "0.996", "0.99", "900"),
    ] {
        let rec = dir.path().join(format!("drive{seed}.mcap"));
        common::odocal()
            .args(["simulate", "--free-drive", "--imu", "--no-reference"])
            .args([
                "--outdoor",
                "--gps",
                "--seed",
                seed,
                "--e-b",
                e_b,
                "--e-d",
                e_d,
            ])
            .args(["--e-s", e_s, "--duration-s", duration, "--force", "--out"])
            .arg(&rec)
            .run_ok();
        let (auto, auto_yaml) = calibrate(&rec, &dir.path().join("auto.yaml"), &[]);
        let (gyro, gyro_yaml) =
            calibrate(&rec, &dir.path().join("gyro.yaml"), &["--method", "gyro"]);
        let p = &auto["parameters"];
        assert_eq!(
            p["method"], "gyro",
            "seed {seed}: {:#}",
            auto["parameter_choice"]
        );
        assert_eq!(p["selection"], "automatic");
        assert_eq!(gyro["parameters"]["selection"], "forced");
        assert_eq!(numbers(p), numbers(&gyro["parameters"]), "seed {seed}");
        assert_eq!(keys(&auto_yaml), keys(&gyro_yaml), "seed {seed}");
        // The written separation is the gyro method's E_b applied to the belief, with GPS E_s.
        let m = &auto["methods"]["gyro"];
        assert!(auto["scale"]["source"] == "gps", "seed {seed}");
        let e_s_gps = auto["scale"]["e_s"].as_f64().unwrap();
        let b = auto["belief"]["wheelbase"].as_f64().unwrap();
        let sep = p["wheel_separation"].as_f64().unwrap()
            * p["wheel_separation_multiplier"].as_f64().unwrap();
        let want = b * m["e_b"].as_f64().unwrap() * e_s_gps;
        assert!(
            (sep / want - 1.0).abs() < 1e-9,
            "seed {seed}: {sep} vs {want}"
        );
        // Why the earlier methods were passed over, by code, in the sentence and the file.
        let why = p["why"].as_str().unwrap();
        assert!(
            why.starts_with("the gyro method: the first usable"),
            "{why}"
        );
        for (name, code) in [
            ("heading", "one-direction-only"),
            ("umbmark", "no-ground-truth"),
            ("trajectory", "trajectory-unestimated"),
        ] {
            let c = candidate(&auto, name);
            assert_eq!(c["usable"], false, "{name}");
            assert!(
                c["codes"].as_array().unwrap().iter().any(|x| x == code),
                "{name}: {c:#}"
            );
            assert!(why.contains(&format!("{name}: not estimated [")), "{why}");
        }
        assert_eq!(candidate(&auto, "gyro")["usable"], true);
        assert!(auto_yaml.contains("# (parameters from the gyro method: the first usable"));
        assert!(gyro_yaml.contains("forced by --method"));
    }
}

#[test]
fn the_demo_gives_the_heading_methods_parameters_though_the_gyro_method_is_usable_too() {
    let dir = common::tempdir();
    let demo = common::fixture("demo/session.mcap");
    let (auto, auto_yaml) = calibrate(&demo, &dir.path().join("auto.yaml"), &[]);
    let (heading, heading_yaml) = calibrate(
        &demo,
        &dir.path().join("heading.yaml"),
        &["--method", "heading"],
    );
    assert_eq!(auto["parameters"]["method"], "heading");
    assert_eq!(auto["parameters"]["selection"], "automatic");
    assert_eq!(
        numbers(&auto["parameters"]),
        numbers(&heading["parameters"])
    );
    assert_eq!(keys(&auto_yaml), keys(&heading_yaml));
    // Every method is usable on the demo; the order, not the interval width, decides: the
    // gyro method's E_d interval is about as narrow as the heading method's.
    for m in ["heading", "umbmark", "trajectory", "gyro"] {
        assert_eq!(candidate(&auto, m)["usable"], true, "{m}");
    }
    let half = |m: &str| {
        let ci = &auto["methods"][m]["e_d_ci95"];
        (ci[1].as_f64().unwrap() - ci[0].as_f64().unwrap()) / 2.0
    };
    assert!(
        half("gyro") < 2.0 * half("heading"),
        "{} {}",
        half("gyro"),
        half("heading")
    );
    // Forcing another method writes that method's numbers.
    let (gyro, _) = calibrate(&demo, &dir.path().join("gyro.yaml"), &["--method", "gyro"]);
    assert_eq!(gyro["parameters"]["method"], "gyro");
    assert_ne!(
        gyro["parameters"]["wheel_separation_multiplier"],
        auto["parameters"]["wheel_separation_multiplier"]
    );
    // The text report says which method and why.
    let out = common::odocal()
        .args(["calibrate", "--quiet"])
        .arg(&demo)
        .run_ok();
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("\nParameters: the heading method: the first in the evidence order heading > umbmark > trajectory > gyro, and usable"),
        "{text}"
    );
}

#[test]
fn when_no_method_is_usable_nothing_is_written_and_each_method_says_why() {
    let dir = common::tempdir();
    let demo = common::fixture("demo/session.mcap");
    // A wheel diameter 1.5 times the robot's: the encoders turn 1.5 times the gyro on every
    // run (geometry-mismatch, an error against every method), though the methods estimate.
    let cfg = dir.path().join("odocal.toml");
    std::fs::write(&cfg, "[robot]\nwheel_diameter_m = 0.225\n").unwrap();
    let yaml = dir.path().join("ddc.yaml");
    let out = common::odocal()
        .arg("calibrate")
        .arg(&demo)
        .arg("--config")
        .arg(&cfg)
        .args(["--quiet", "--ros2-control"])
        .arg(&yaml)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(!yaml.exists());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no parameter file was written"), "{err}");
    assert!(err.contains("no method is usable"), "{err}");
    for name in ["heading", "umbmark", "trajectory", "gyro"] {
        assert!(
            err.contains(&format!("; {name}: ")) || err.contains(&format!(": {name}: ")),
            "{name}: {err}"
        );
    }
    assert!(err.contains("[geometry-mismatch] (and "), "{err}");
    // The document says the same: no parameters, every method unusable with its codes.
    let out = common::odocal()
        .arg("calibrate")
        .arg(&demo)
        .arg("--config")
        .arg(&cfg)
        .args(["--quiet", "--json"])
        .run_ok();
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(schema_errors(&v).is_empty());
    assert!(v["parameters"].is_null());
    assert!(v["parameter_choice"]["method"].is_null());
    assert!(
        v["methods"]["heading"].is_object(),
        "the heading method estimated"
    );
    for name in ["heading", "umbmark", "trajectory", "gyro"] {
        let c = candidate(&v, name);
        assert_eq!(c["usable"], false, "{name}");
        assert!(
            c["codes"]
                .as_array()
                .unwrap()
                .iter()
                .any(|x| x == "geometry-mismatch"),
            "{name}: {c:#}"
        );
    }
    // Forcing a method that estimated still writes it, saying the rule would not.
    let (forced, text) = calibrate(
        &demo,
        &yaml,
        &["--config", cfg.to_str().unwrap(), "--method", "heading"],
    );
    assert_eq!(forced["parameters"]["method"], "heading");
    assert!(
        text.contains("the automatic rule would not use it"),
        "{text}"
    );
}
