//! The gyro method (issue 17, item 3 and 5): calibration from ordinary driving with wheels and
//! an IMU only, checked against the simulator's truth. Coverage of the E_b, E_d intervals over
//! robots and gyros drawn from the range users meet, accuracy at the default noise, the whole
//! CLI path on a wheels + IMU recording (which used to give "nothing could be estimated"),
//! bad input (no motion, a gyro axis that sees nothing, an inverted gyro), and skid-steer slip
//! reported as a curve.

mod common;

use common::{assert_coverage, assert_width, width_ratio, RunOk};
use odocal::calibrate::pipeline::{calibrate, Options};
use odocal::diagnosis::{Code, Diagnoses};
#[path = "support/study.rs"]
#[allow(dead_code)]
mod study;

#[path = "support/gyro_study.rs"]
mod gyro_study;
use gyro_study::{default_spec, outdoor_spec, random_spec, run, run_recording, skid_spec, Trial};
use odocal::sim::free_drive::simulate_free_drive;
use serde_json::Value;

/// Trials over seeds on two threads (the simulations dominate).
fn trials(
    seeds: std::ops::RangeInclusive<u64>,
    make: fn(u64) -> odocal::sim::free_drive::FreeDriveSpec,
) -> Vec<Trial> {
    let seeds: Vec<u64> = seeds.collect();
    let (a, b) = seeds.split_at(seeds.len() / 2);
    let go = |s: &[u64]| -> Vec<Trial> {
        s.iter()
            .map(|&seed| {
                run(&make(seed))
                    .1
                    .unwrap_or_else(|| panic!("seed {seed}: no gyro estimate"))
            })
            .collect()
    };
    std::thread::scope(|sc| {
        let h = sc.spawn(|| go(a));
        let mut out = go(b);
        out.extend(h.join().unwrap());
        out
    })
}

#[test]
fn intervals_cover_e_b_and_e_d_over_robots_and_gyros_users_meet() {
    // 200 seeds of 10 min: the central 99 % range for 95 % is 181..=197, which intervals with
    // 85 % coverage pass with probability 0.015 (tests/common); the width check catches
    // intervals that cover only by being too wide.
    let t = trials(1..=200, |s| random_spec(s, 600.0));
    let n = t.len() as u64;
    assert_coverage(
        "E_b",
        t.iter().filter(|t| t.covers_e_b()).count() as u64,
        n,
        0.95,
    );
    assert_coverage(
        "E_d",
        t.iter().filter(|t| t.covers_e_d()).count() as u64,
        n,
        0.95,
    );
    let rb = width_ratio(
        "E_b",
        &t.iter()
            .map(|t| t.e_b_ci95[1] - t.e_b_ci95[0])
            .collect::<Vec<_>>(),
        &t.iter().map(|t| t.e_b - t.truth.e_b).collect::<Vec<_>>(),
        0.95,
    );
    assert_width("E_b", rb, common::WIDTH_RANGE);
    let rd = width_ratio(
        "E_d",
        &t.iter()
            .map(|t| t.e_d_ci95[1] - t.e_d_ci95[0])
            .collect::<Vec<_>>(),
        &t.iter().map(|t| t.e_d - t.truth.e_d).collect::<Vec<_>>(),
        0.95,
    );
    assert_width("E_d", rd, common::WIDTH_RANGE);
}

#[test]
fn outdoor_drives_cover_at_the_nominal_rate_without_false_slip_alarms() {
    // Outdoor driving (0.45-1.5 m/s, turns and spot turns ≤ 0.1 rad/s, few stops): slow spot
    // turns below the 1 cm/s motion test used to be taken for standstills, their turning for
    // the gyro's bias, and E_d came out 0.004-0.019 off with an interval a few 1e-4 wide and
    // a false `multiplier-absorbs-slip`. 200 drives of 10 min with the robot, E_s and the gyro
    // drawn (tests/support/gyro_study.rs); no GPS, so the E_b the gyro sees is E_b/E_s.
    let t = trials(1..=200, |s| outdoor_spec(s, 600.0));
    let n = t.len() as u64;
    let hits = |f: fn(&Trial) -> bool| t.iter().filter(|t| f(t)).count() as u64;
    assert_coverage("outdoor E_b/E_s", hits(Trial::covers_e_b), n, 0.95);
    assert_coverage("outdoor E_d", hits(Trial::covers_e_d), n, 0.95);
    let slips = hits(|t| t.slip);
    assert!(
        slips <= 2,
        "{slips} false slip alarms in {n} drives that do not slip"
    );
}

#[test]
fn outdoor_recordings_calibrate_as_the_drives_do() {
    // Through the file a user has (MCAP written, read back, the IMU's axis found from the
    // data): the two drives (seed 916 with E_s 1.0186 for 20 min, which gave E_d
    // 1.0109 [1.0097, 1.0121] against 0.992; seed 17 with E_s 1.012 for 15 min and a GPS, which gave
    // `gps-mismatch` and E_b 0.947 against 0.98) and ten more outdoor drives: each E_d within
    // 5e-4 of the truth, no false slip or GPS diagnosis, and with the GPS's E_s, E_b within its
    // interval.
    let dir = tempfile::tempdir().unwrap();
    let mut specs = vec![
        gyro_study::outdoor_cli_spec(916, 1200.0, 1.0186),
        odocal::sim::free_drive::FreeDriveSpec {
            gps: Some(Default::default()),
            ..gyro_study::outdoor_cli_spec(17, 900.0, 1.012)
        },
    ];
    specs.extend((301..=310).map(|s| outdoor_spec(s, 900.0)));
    for spec in &specs {
        let (trial, codes) = run_recording(spec, dir.path());
        let t = trial.unwrap_or_else(|| panic!("seed {}: no gyro estimate ({codes:?})", spec.seed));
        assert!(
            (t.e_d - t.truth.e_d).abs() < 5e-4,
            "seed {}: E_d {} vs {}",
            spec.seed,
            t.e_d,
            t.truth.e_d
        );
        if spec.gps.is_some() {
            assert!(t.covers_e_b(), "seed {}: {t:?}", spec.seed);
        }
        for bad in ["multiplier-absorbs-slip", "gps-mismatch"] {
            assert!(
                !codes.iter().any(|c| c == bad),
                "seed {}: {codes:?}",
                spec.seed
            );
        }
    }
}

#[test]
fn twenty_minutes_at_default_noise_give_e_d_within_5e_4() {
    let t = trials(101..=120, |s| default_spec(s, 1200.0));
    for (k, t) in t.iter().enumerate() {
        let de = t.e_d - t.truth.e_d;
        assert!(
            de.abs() < 5e-4,
            "trial {k}: E_d {} vs {} ({de:+.2e})",
            t.e_d,
            t.truth.e_d
        );
        assert!(
            (t.e_b - t.truth.e_b).abs() < 1e-3,
            "trial {k}: E_b {}",
            t.e_b
        );
        assert!(
            t.intervals_used >= 60,
            "trial {k}: {} intervals",
            t.intervals_used
        );
    }
    // Ordinary driving at the default noise is no skid-steer: no slip report.
    let (c, _) = run(&default_spec(101, 1200.0));
    assert!(c.gyro.as_ref().unwrap().slip.is_none());
    assert!(
        !c.warnings.has(Code::MultiplierAbsorbsSlip),
        "{:?}",
        c.warnings.codes()
    );
}

fn json(out: &std::process::Output) -> Value {
    serde_json::from_slice(&out.stdout).expect("JSON on stdout")
}

#[test]
fn a_wheels_and_imu_recording_gives_a_gyro_calibration_through_the_cli() {
    let dir = common::tempdir();
    let rec = dir.path().join("drive.mcap");
    common::odocal()
        .args([
            "simulate",
            "--free-drive",
            "--imu",
            "--no-reference",
            "--duration-s",
            "600",
        ])
        .args(["--e-b", "1.02", "--e-d", "0.995", "--seed", "7", "-o"])
        .arg(&rec)
        .run_ok();
    let yaml = dir.path().join("ddc.yaml");
    let out = common::odocal()
        .args(["calibrate", "--json", "--method", "gyro", "--ros2-control"])
        .arg(&yaml)
        .arg(&rec)
        .run_ok();
    let v = json(&out);
    let g = &v["methods"]["gyro"];
    let (e_b, e_d) = (g["e_b"].as_f64().unwrap(), g["e_d"].as_f64().unwrap());
    let ci = |k: &str| -> [f64; 2] { [g[k][0].as_f64().unwrap(), g[k][1].as_f64().unwrap()] };
    assert!(
        (e_b - 1.02).abs() < 2e-3 && (e_d - 0.995).abs() < 1e-3,
        "{g}"
    );
    // The intervals hold the truth (a fixed seed: this is one draw, checked, not a coverage
    // claim: the coverage studies measure that) and are not vacuously wide: this 10-min drive's
    // are 1.2e-3 (E_b) and 1.3e-3 (E_d) wide, twice that fails.
    let (b_ci, d_ci) = (ci("e_b_ci95"), ci("e_d_ci95"));
    assert!(b_ci[0] < 1.02 && 1.02 < b_ci[1], "E_b {b_ci:?}");
    assert!(d_ci[0] < 0.995 && 0.995 < d_ci[1], "E_d {d_ci:?}");
    assert!(
        b_ci[1] - b_ci[0] < 2.5e-3 && d_ci[1] - d_ci[0] < 2.5e-3,
        "{b_ci:?} {d_ci:?}"
    );
    assert_eq!(g["e_s_assumed"].as_f64(), Some(1.0));
    assert!(g["intervals_used"].as_u64().unwrap() >= 30);
    let codes: Vec<&str> = v["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w["code"].as_str().unwrap())
        .collect();
    assert!(codes.contains(&"gyro-scale-unmeasured"), "{codes:?}");
    assert!(g["uncertainty"].as_str().unwrap().contains("one to one"));
    // The JSON follows the documented schema.
    let schema: Value = serde_json::from_str(
        &std::fs::read_to_string(common::root().join("docs/report.schema.json")).unwrap(),
    )
    .unwrap();
    let val = jsonschema::validator_for(&schema).unwrap();
    let errs: Vec<String> = val
        .iter_errors(&v)
        .map(|e| format!("{e} at {}", e.instance_path))
        .collect();
    assert!(errs.is_empty(), "{errs:#?}");
    // The parameter file: the separation multiplier is E_b, the radius multipliers keep the
    // mean radius and have the ratio E_d (hand formulas, math.md §1.3); the covariances are
    // there with their assumptions.
    let text = std::fs::read_to_string(&yaml).unwrap();
    let y: serde_yaml::Value = serde_yaml::from_str(&text).unwrap();
    let p = &y["diff_drive_controller"]["ros__parameters"];
    let f = |k: &str| p[k].as_f64().unwrap_or_else(|| panic!("{k} in {text}"));
    assert!((f("wheel_separation_multiplier") - e_b).abs() < 1e-5);
    let (l, r) = (
        f("left_wheel_radius_multiplier"),
        f("right_wheel_radius_multiplier"),
    );
    assert!((r / l - e_d).abs() < 1e-5 && ((l + r) / 2.0 - 1.0).abs() < 1e-5);
    let pose: Vec<f64> = p["pose_covariance_diagonal"]
        .as_sequence()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let twist: Vec<f64> = p["twist_covariance_diagonal"]
        .as_sequence()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert_eq!((pose.len(), twist.len()), (6, 6));
    assert!(pose.iter().chain(&twist).all(|v| *v > 0.0));
    assert!(
        text.contains("# pose_covariance_diagonal / twist_covariance_diagonal: floor noise only")
    );
    // The text report names the method.
    let out = common::odocal()
        .args(["calibrate", "--method", "gyro"])
        .arg(&rec)
        .run_ok();
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(
        s.contains("Gyro method (wheels against the gyro over"),
        "{s}"
    );
}

/// The gyro method reads the gyro's yaw rate through its mounting (issue 17, items 1 and 3):
/// an upside-down or y-up IMU, declared in `/tf_static` or found from ordinary driving (no
/// runs), gives the z-up IMU's E_b and E_d within their intervals. The control: the same
/// upside-down recording read as `angular_velocity.z` as it stands is refused as a gyro that
/// turns the other way, so the check can fail.
#[test]
fn an_upside_down_or_y_up_imu_gives_the_z_up_estimate_under_the_gyro_method() {
    let dir = common::tempdir();
    let record = |name: &str, mounting: &[&str]| -> std::path::PathBuf {
        let rec = dir.path().join(format!("{name}.mcap"));
        common::odocal()
            .args(["simulate", "--free-drive", "--imu", "--no-reference"])
            .args(["--duration-s", "600", "--e-b", "1.02", "--e-d", "0.995"])
            .args(["--seed", "17"])
            .args(mounting)
            .arg("-o")
            .arg(&rec)
            .run_ok();
        rec
    };
    let calibrate = |rec: &std::path::Path, config: Option<&std::path::Path>| -> Value {
        let mut cmd = common::odocal();
        cmd.args(["calibrate", "--json", "--method", "gyro"]);
        if let Some(c) = config {
            cmd.arg("--config").arg(c);
        }
        json(&cmd.arg(rec).output().unwrap())
    };
    let codes = |v: &Value| -> Vec<String> {
        v["warnings"]
            .as_array()
            .unwrap()
            .iter()
            .map(|w| w["code"].as_str().unwrap().to_string())
            .collect()
    };
    let estimate = |v: &Value| -> ([f64; 2], [f64; 2], [f64; 2]) {
        let g = &v["methods"]["gyro"];
        assert!(g.is_object(), "no gyro estimate: {:?}", codes(v));
        let ci = |k: &str| [g[k][0].as_f64().unwrap(), g[k][1].as_f64().unwrap()];
        (
            [g["e_b"].as_f64().unwrap(), g["e_d"].as_f64().unwrap()],
            ci("e_b_ci95"),
            ci("e_d_ci95"),
        )
    };
    let zup = calibrate(&record("zup", &["--imu-rpy-deg", "0,0,0"]), None);
    assert_eq!(zup["frames"]["gyro"]["source"], "tf_static");
    let (e0, b_ci, d_ci) = estimate(&zup);
    assert!(b_ci[0] <= 1.02 && 1.02 <= b_ci[1], "E_b {e0:?} {b_ci:?}");
    assert!(d_ci[0] <= 0.995 && 0.995 <= d_ci[1], "E_d {e0:?} {d_ci:?}");
    let half = |ci: [f64; 2]| 0.5 * (ci[1] - ci[0]);
    let upside_down = record("down", &["--imu-rpy-deg", "180,0,0", "--no-tf-static"]);
    for (name, rec, axis, source) in [
        (
            "upside down, undeclared",
            upside_down.clone(),
            "-z",
            "detected",
        ),
        (
            "y up, undeclared",
            record("yup", &["--imu-rpy-deg", "90,0,0", "--no-tf-static"]),
            "+y",
            "detected",
        ),
        (
            "y up, in /tf_static",
            record("yup_tf", &["--imu-rpy-deg", "90,0,0"]),
            "+y",
            "tf_static",
        ),
    ] {
        let v = calibrate(&rec, None);
        let f = &v["frames"]["gyro"];
        assert_eq!(
            (f["axis"].as_str(), f["source"].as_str()),
            (Some(axis), Some(source)),
            "{name}: {f}"
        );
        assert_eq!(
            codes(&v).contains(&"gyro-axis-detected".to_string()),
            source == "detected",
            "{name}: {:?}",
            codes(&v)
        );
        let (e, _, d) = estimate(&v);
        eprintln!(
            "{name}: E_b {:.6}, E_d {:.6} (z up {:.6}, {:.6})",
            e[0], e[1], e0[0], e0[1]
        );
        assert!(
            (e[1] - e0[1]).abs() < half(d_ci),
            "{name}: E_d {} vs z up {}",
            e[1],
            e0[1]
        );
        assert!(
            (e[0] - e0[0]).abs() < half(b_ci),
            "{name}: E_b {} vs z up {}",
            e[0],
            e0[0]
        );
        assert!(d[0] <= 0.995 && 0.995 <= d[1], "{name}: E_d {e:?} {d:?}");
    }
    // The control: the upside-down IMU's z rate taken as it stands.
    let cfg = dir.path().join("z.toml");
    std::fs::write(
        &cfg,
        "[gyro]\ntopic = \"/imu\"\nrate = \"angular_velocity.z\"\n",
    )
    .unwrap();
    let v = calibrate(&upside_down, Some(&cfg));
    assert!(v["methods"]["gyro"].is_null(), "{}", v["methods"]["gyro"]);
    assert!(
        codes(&v).contains(&"gyro-opposite".to_string()),
        "{:?}",
        codes(&v)
    );
}

#[test]
fn covariance_diagonals_follow_the_floor_noise_by_hand() {
    // k_r = k_l = 1e-6 m, v = 0.5 m/s, ω = 0, b = 0.4 m: each wheel 0.5 m/s, K = 1e-6 m/s.
    // twist over dt = 0.02 s: var(vx) = K/(4 dt) = 1.25e-5, var(wz) = K/(b² dt) = 3.125e-4;
    // pose over 1 s: var(x) = K/4 = 2.5e-7, var(yaw) = K/b² = 6.25e-6,
    // var(y) = K·(0.5)²/(3 b²) = 5.208e-7.
    let c = odocal::calibrate::report::controller_covariance(
        1e-6,
        1e-6,
        "straight_legs",
        0.5,
        0.0,
        0.4,
    )
    .unwrap();
    let near = |a: f64, b: f64| (a - b).abs() < 1e-9 * b.abs().max(1e-12);
    assert!(near(c.twist_covariance_diagonal[0], 1.25e-5));
    assert!(near(c.twist_covariance_diagonal[5], 3.125e-4));
    assert!(near(c.pose_covariance_diagonal[0], 2.5e-7));
    assert!(near(c.pose_covariance_diagonal[5], 6.25e-6));
    assert!(near(
        c.pose_covariance_diagonal[1],
        1e-6 * 0.25 / (3.0 * 0.16)
    ));
    assert!(
        odocal::calibrate::report::controller_covariance(f64::NAN, 1e-6, "x", 0.5, 0.0, 0.4)
            .is_none()
    );
}

#[test]
fn no_motion_gives_a_typed_diagnosis_and_no_number() {
    // The first 100 s of a session that stands still for 110 s: wheels and gyro, no motion.
    let mut spec = default_spec(3, 120.0);
    spec.initial_standstill_s = 110.0;
    let d = simulate_free_drive(&spec);
    let mut s = d.signals();
    let end = s.wheels.t_ns[0] + 100_000_000_000;
    let keep = s.wheels.t_ns.partition_point(|&t| t < end);
    s.wheels.t_ns.truncate(keep);
    s.wheels.left_rad.truncate(keep);
    s.wheels.right_rad.truncate(keep);
    let g = s.gyro.as_mut().unwrap();
    let keep = g.t_ns.partition_point(|&t| t < end);
    g.t_ns.truncate(keep);
    g.rate.truncate(keep);
    let c = calibrate(&s, &Options::new(spec.geometry));
    assert!(c.gyro.is_none());
    assert!(c.warnings.has(Code::NoRuns), "{:?}", c.warnings.codes());
    assert!(
        c.warnings.has(Code::GyroMethodUnestimated),
        "{:?}",
        c.warnings.codes()
    );
}

#[test]
fn a_gyro_that_matches_nothing_or_turns_the_other_way_gives_no_number() {
    let spec = default_spec(5, 300.0);
    let d = simulate_free_drive(&spec);
    let opt = Options::new(spec.geometry);
    // A gyro axis that only sees noise (the IMU's x axis of a flat robot).
    let mut s = d.signals();
    let g = s.gyro.as_mut().unwrap();
    for (k, r) in g.rate.iter_mut().enumerate() {
        *r = 3e-3 * ((k * 7919) % 101) as f64 / 101.0 - 1.5e-3;
    }
    let c = calibrate(&s, &opt);
    assert!(c.gyro.is_none());
    assert!(
        c.warnings.has(Code::GyroUnmatched),
        "{:?}",
        c.warnings.codes()
    );
    // Upside down.
    let mut s = d.signals();
    s.gyro
        .as_mut()
        .unwrap()
        .rate
        .iter_mut()
        .for_each(|r| *r = -*r);
    let c = calibrate(&s, &opt);
    assert!(c.gyro.is_none());
    assert!(
        c.warnings.has(Code::GyroOpposite),
        "{:?}",
        c.warnings.codes()
    );
}

#[test]
fn a_gyro_axis_that_sees_nothing_is_refused_through_the_cli() {
    let dir = common::tempdir();
    let rec = dir.path().join("drive.mcap");
    common::odocal()
        .args([
            "simulate",
            "--free-drive",
            "--imu",
            "--no-reference",
            "--duration-s",
            "300",
            "-o",
        ])
        .arg(&rec)
        .run_ok();
    let cfg = dir.path().join("odocal.toml");
    std::fs::write(
        &cfg,
        "[gyro]\ntopic = \"/imu\"\nrate = \"angular_velocity.x\"\n",
    )
    .unwrap();
    let out = common::odocal()
        .args(["calibrate", "--json", "--config"])
        .arg(&cfg)
        .arg(&rec)
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("nothing could be estimated"));
    let v = json(&out);
    assert!(v["methods"]["gyro"].is_null());
    let w = v["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .find(|w| w["code"] == "gyro-unmatched")
        .unwrap_or_else(|| panic!("{}", v["warnings"]));
    assert_eq!(w["severity"], "error");
    assert!(w["message"].as_str().unwrap().contains("correlation"));
}

#[test]
fn skid_steer_slip_is_reported_as_a_curve_with_the_best_single_multiplier() {
    // b_eff = b·(1.3 + 0.4·|ω|) with ω the wheels' turn rate on the true wheelbase.
    let spec = skid_spec(11, 1200.0);
    let (c, _) = run(&spec);
    let g = c.gyro.as_ref().expect("gyro estimate");
    let slip = g.slip.as_ref().expect("slip reported");
    assert!(c.warnings.has(Code::MultiplierAbsorbsSlip));
    assert!(
        slip.reasons.contains(&"far-from-geometry")
            && slip.reasons.contains(&"turn-rate-dependent"),
        "{:?}",
        slip.reasons
    );
    assert!(slip.slope_ci95[0] > 0.0);
    let pts = &slip.effective_wheelbase_by_turn_rate;
    assert!(pts.len() >= 4);
    let b = spec.truth_wheels().wheelbase;
    for p in pts {
        // The gyro's rate ω_g = ω_w / (1.3 + 0.4 ω_w): the wheels' rate is
        // ω_w = 1.3 ω_g / (1 − 0.4 ω_g), and the truth there b·(1.3 + 0.4 ω_w). The bin's
        // rate is a mean over a spread of rates, so allow 3 %.
        let w_g = p.turn_rate_radps;
        let w_w = 1.3 * w_g / (1.0 - 0.4 * w_g);
        let truth = b * (1.3 + 0.4 * w_w);
        assert!(
            (p.wheelbase_m / truth - 1.0).abs() < 0.03,
            "{p:?} vs {truth}"
        );
    }
    // The best single multiplier lies within the curve's range.
    let lo = pts
        .iter()
        .map(|p| p.wheelbase_m)
        .fold(f64::INFINITY, f64::min);
    let hi = pts.iter().map(|p| p.wheelbase_m).fold(0.0, f64::max);
    let best = slip.best_multiplier * spec.geometry.wheelbase_m;
    assert!(lo <= best && best <= hi, "{best} not in {lo}..{hi}");
}

/// The public Jackal bag (skid-steer, wheels as the controller's Odometry, an IMU; 61 s,
/// 84 m): the wheel odometry says the robot turned 35.6 rad, the IMU (its rate and its own
/// orientation alike) 4.8 rad; heading changes over 2 s correlate 0.73 and the gyro sees
/// about 0.15× the wheels' turning. No wheelbase, slip or floor noise explains that, so no
/// number is given: a typed error diagnosis with the correlation and the ratio.
#[test]
fn the_public_jackal_bag_is_refused_as_a_gyro_that_does_not_follow_the_wheels() {
    let out = common::odocal()
        .args(["calibrate", "--json", "--method", "gyro"])
        .arg(common::fixture("third_party/jackal_odom_imu.bag"))
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = json(&out);
    assert!(v["methods"]["gyro"].is_null());
    let w = v["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .find(|w| w["code"] == "gyro-unmatched")
        .unwrap_or_else(|| panic!("{}", v["warnings"]));
    let m = w["message"].as_str().unwrap();
    let num_after = |key: &str| -> f64 {
        let i = m.find(key).unwrap_or_else(|| panic!("{key} in {m}")) + key.len();
        m[i..]
            .trim_start()
            .split(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-'))
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    let corr = num_after("correlation");
    let ratio = num_after("the gyro turns");
    assert!((0.5..0.9).contains(&corr), "{m}");
    assert!((0.05..0.25).contains(&ratio), "{m}");
}

/// Where ground-truth turns exist, the gyro method uses the measured gyro scale: a gyro that
/// reads 0.6 % high would put E_b 0.6 % low (one to one, ≈ 6e-3, many interval widths), but
/// the pipeline's gyro scale check corrects it and the E_b interval carries its error.
#[test]
fn a_gyro_scale_error_measured_against_ground_truth_is_taken_out_of_e_b() {
    let mut spec = odocal::sim::SessionSpec::paper();
    spec.seed = 21;
    spec.gyro.scale_error = 0.006;
    let (_, c) = study::calibrate_spec(&spec);
    let s = c.gyro_scale.as_ref().expect("gyro scale measured");
    assert!(s.applied && (s.scale_error - 0.006).abs() < 1e-3, "{s:?}");
    let g = c.gyro.as_ref().expect("gyro method");
    let truth = spec.factors.e_b;
    assert!(
        g.e_b_ci95[0] <= truth && truth <= g.e_b_ci95[1],
        "E_b {} {:?} vs {truth}",
        g.e_b,
        g.e_b_ci95
    );
    assert!((g.e_b - truth).abs() < 1e-3, "E_b {} vs {truth}", g.e_b);
    assert!(g.uncertainty.contains("corrected"), "{}", g.uncertainty);
    assert!(!c.warnings.has(Code::GyroScaleUnmeasured));
}

/// An IMU whose stamps run 30 ms late against the encoders' (common on real robots): the
/// extraction's clock step (`calibrate::gyro_clock`, applied here to the simulator's signals
/// as a recording's extraction does) moves them back, so E_b and E_d move by much less than
/// their interval (uncorrected, E_b moved by 3.0e-4, more than a quarter of its half-width).
#[test]
fn a_clock_offset_between_imu_and_encoders_costs_little() {
    use odocal::calibrate::gyro_clock::decide;
    let spec = default_spec(31, 900.0);
    let d = simulate_free_drive(&spec);
    let opt = Options::new(spec.geometry);
    let mut notes = Vec::new();
    let mut s0 = d.signals();
    decide(
        String::new(),
        &s0.wheels,
        s0.gyro.as_mut().unwrap(),
        &opt.belief,
        &mut notes,
    );
    let c0 = calibrate(&s0, &opt);
    let mut s = d.signals();
    s.gyro
        .as_mut()
        .unwrap()
        .t_ns
        .iter_mut()
        .for_each(|t| *t += 30_000_000);
    let g = s.gyro.as_mut().unwrap();
    let clock = decide(String::new(), &s.wheels, g, &opt.belief, &mut notes).unwrap();
    assert!(
        clock.applied && (clock.offset_s - 0.035).abs() < 1e-3,
        "{clock:?}"
    );
    let c1 = calibrate(&s, &opt);
    let (g0, g1) = (c0.gyro.unwrap(), c1.gyro.unwrap());
    let half = |ci: [f64; 2]| 0.5 * (ci[1] - ci[0]);
    assert!(
        (g1.e_b - g0.e_b).abs() < 0.25 * half(g0.e_b_ci95),
        "E_b {} vs {}",
        g1.e_b,
        g0.e_b
    );
    assert!(
        (g1.e_d - g0.e_d).abs() < 0.25 * half(g0.e_d_ci95),
        "E_d {} vs {}",
        g1.e_d,
        g0.e_d
    );
}

/// The effective-wheelbase curve finds no slope on a robot that does not slip: over 400
/// simulated no-slip drives (1-s intervals of random speeds and turn rates; gyro noise
/// 0.005–0.03 rad/s/√Hz, rates to 0.3–2 rad/s drawn per drive), the slope's 95 % interval
/// holds 0 at the nominal rate (two-sided binomial range). The curve bins by the wheels'
/// yaw rate; binning by the gyro's own rate, the response, put the intervals whose noise ran
/// high into the fast bins.
#[test]
fn the_turn_rate_curve_finds_no_slope_on_a_robot_that_does_not_slip() {
    use odocal::estimate::gyro::{by_turn_rate, fit, wheel_turn_rate, GyroInterval, ResidualModel};
    use rand::{Rng, SeedableRng};
    use rand_distr::{Distribution, Normal};
    let belief = odocal::model::WheelParams {
        r_right: 0.075,
        r_left: 0.075,
        wheelbase: 0.385,
    };
    let n = 400u64;
    let (mut holds_zero, mut bins, mut bins_cover) = (0, 0, 0);
    for seed in 0..n {
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(0x51ee_0000 + seed);
        let density = rng.random_range(0.005..0.03);
        let max_rate = rng.random_range(0.3..2.0);
        let noise = Normal::new(0.0, density).unwrap();
        let data: Vec<GyroInterval> = (0..300)
            .map(|_| {
                let (v, w): (f64, f64) = (
                    rng.random_range(0.0..0.5),
                    rng.random_range(-max_rate..max_rate),
                );
                let half = w * belief.wheelbase / 2.0;
                GyroInterval {
                    right_rad: (v + half) / belief.r_right,
                    left_rad: (v - half) / belief.r_left,
                    gyro_rad: w + noise.sample(&mut rng),
                    duration_s: 1.0,
                }
            })
            .collect();
        let model = ResidualModel {
            gyro_density: density,
            bias_se: 0.0,
            tick_rad: 0.0,
            scale_sd: 0.0,
        };
        let f = fit(&data, &belief, &model, &Default::default()).expect("a no-slip drive fits");
        // Six equal-count bins by the wheels' rate over the intervals turning faster than
        // 0.05 rad/s, as the gyro method makes them.
        let mut rates: Vec<f64> = data
            .iter()
            .map(|i| wheel_turn_rate(i, &f))
            .filter(|r| *r >= 0.05)
            .collect();
        rates.sort_by(f64::total_cmp);
        let mut edges = vec![0.05];
        edges.extend((1..6).map(|k| rates[k * rates.len() / 6]));
        edges.push(f64::INFINITY);
        let curve = by_turn_rate(&data, &f, &belief, &model, &edges, 10, 0.95).expect("six bins");
        let s = curve.slope_m_per_radps;
        if s.lo <= 0.0 && 0.0 <= s.hi {
            holds_zero += 1;
        }
        bins += curve.bins.len() as u64;
        bins_cover += curve
            .bins
            .iter()
            .filter(|b| {
                b.wheelbase_m.lo <= belief.wheelbase && belief.wheelbase <= b.wheelbase_m.hi
            })
            .count() as u64;
    }
    assert_coverage("turn-rate slope of a no-slip robot", holds_zero, n, 0.95);
    // Each bin's wheelbase holds the true one (bins of one drive share the fit's E_d: the
    // count is not quite binomial, and the check is at that count's range).
    assert_coverage("effective wheelbase per bin", bins_cover, bins, 0.95);
}
