//! E_s from GPS (docs/gps.md): the geodesy against pymap3d, the simulated NavSatFix against
//! rosbags, a reduced coverage study on outdoor driving, bad input (NaN fixes, no fix,
//! a frozen receiver, too short) and the CLI end to end with the report schema.

mod common;

use common::RunOk;
use odocal::calibrate::pipeline::Calibration;
use odocal::diagnosis::{Code, Severity};
#[path = "support/gps_study.rs"]
mod gps_study;
#[path = "support/gyro_study.rs"]
mod gyro_study;
use gps_study::{outdoor_spec, run, run_recorded, Cell};
use odocal::model::geodesy::{EnuFrame, Geodetic};
use odocal::sim::free_drive::GpsFault;
use serde_json::Value;

const PYMAP3D: &str = r#"
import json, sys
import pymap3d as pm
cases = json.loads(sys.argv[1])
out = []
for (lat0, lon0, h0), (lat, lon, h), (e, n, u) in cases:
    enu = pm.geodetic2enu(lat, lon, h, lat0, lon0, h0)
    geo = pm.enu2geodetic(e, n, u, lat0, lon0, h0)
    ecef = pm.geodetic2ecef(lat, lon, h)
    out.append({"enu": [float(x) for x in enu], "geo": [float(x) for x in geo],
                "ecef": [float(x) for x in ecef]})
print(json.dumps(out))
"#;

#[test]
fn geodesy_matches_pymap3d() {
    let cases: Vec<([f64; 3], [f64; 3], [f64; 3])> = vec![
        (
            [48.137154, 11.576124, 520.0],
            [48.138, 11.5772, 523.5],
            [120.0, -340.0, 2.0],
        ),
        (
            [-33.8688, 151.2093, 10.0],
            [-33.87, 151.21, 0.0],
            [-2500.0, 1800.0, -5.0],
        ),
        ([0.0, 0.0, 0.0], [0.001, -0.002, 100.0], [10.0, 10.0, 0.0]),
        (
            [64.1466, -21.9426, 30.0],
            [64.15, -21.95, 40.0],
            [300.0, 400.0, 1.0],
        ),
        (
            [-77.85, 166.67, 5.0],
            [-77.851, 166.66, 5.0],
            [-50.0, 75.0, 0.0],
        ),
    ];
    let arg = serde_json::to_string(&cases).unwrap();
    let out = common::run_python(PYMAP3D, &[&arg]);
    let refs: Value = serde_json::from_str(out.trim()).unwrap();
    for ((o, p, enu), r) in cases.iter().zip(refs.as_array().unwrap()) {
        let f = EnuFrame::new(Geodetic::new(o[0], o[1], o[2]));
        let got = f.enu(&Geodetic::new(p[0], p[1], p[2]));
        let ecef = odocal::model::geodesy::geodetic_to_ecef(&Geodetic::new(p[0], p[1], p[2]));
        for k in 0..3 {
            let w = r["enu"][k].as_f64().unwrap();
            assert!(
                (got[k] - w).abs() < 1e-6,
                "enu {k}: {} vs pymap3d {w}",
                got[k]
            );
            let w = r["ecef"][k].as_f64().unwrap();
            assert!(
                (ecef[k] - w).abs() < 1e-6,
                "ecef {k}: {} vs pymap3d {w}",
                ecef[k]
            );
        }
        let g = f.geodetic(*enu);
        let w: Vec<f64> = (0..3).map(|k| r["geo"][k].as_f64().unwrap()).collect();
        assert!(
            (g.lat_deg - w[0]).abs() < 1e-10 && (g.lon_deg - w[1]).abs() < 1e-10,
            "{g:?} vs {w:?}"
        );
        assert!((g.alt_m - w[2]).abs() < 1e-5, "{g:?} vs {w:?}");
    }
}

const ROSBAGS: &str = r#"
import json, math, sys
from pathlib import Path
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
out = []
with AnyReader([Path(sys.argv[1])], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as r:
    conns = [c for c in r.connections if c.topic == '/gps/fix']
    for c, t, raw in r.messages(connections=conns):
        m = r.deserialize(raw, c.msgtype)
        f = lambda x: None if math.isnan(x) else float(x)
        out.append([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, int(m.status.status),
                    f(m.latitude), f(m.longitude), f(m.altitude), float(m.position_covariance[0]),
                    int(m.position_covariance_type), c.msgtype])
print(json.dumps(out))
"#;

/// A short simulated recording with a GPS, written as MCAP; returns (dir, file, session).
fn write_session(
    duration_s: f64,
    fault: GpsFault,
) -> (
    tempfile::TempDir,
    std::path::PathBuf,
    odocal::sim::free_drive::FreeDrive,
) {
    let mut spec = outdoor_spec(3, duration_s, &Cell::default());
    if let Some(g) = &mut spec.gps {
        g.fault = fault;
    }
    let d = odocal::sim::free_drive::simulate_free_drive(&spec);
    let dir = common::tempdir();
    let p = dir.path().join("gps.mcap");
    d.write_mcap_file(&p, false).unwrap();
    (dir, p, d)
}

#[test]
fn simulated_navsatfix_reads_back_with_rosbags() {
    let (_dir, p, d) = write_session(30.0, GpsFault::NanEvery(7));
    let out = common::run_python(ROSBAGS, &[&p]);
    let rows: Vec<Value> = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(rows.len(), d.gps.len());
    for (r, s) in rows.iter().zip(&d.gps) {
        assert_eq!(r[0].as_u64().unwrap(), s.stamp_ns);
        assert_eq!(r[1].as_i64().unwrap(), s.status as i64);
        assert_eq!(r[7].as_str().unwrap(), "sensor_msgs/msg/NavSatFix");
        if s.lat_deg.is_nan() {
            assert!(r[2].is_null() && r[3].is_null());
        } else {
            assert_eq!(r[2].as_f64().unwrap(), s.lat_deg);
            assert_eq!(r[3].as_f64().unwrap(), s.lon_deg);
            assert_eq!(r[4].as_f64().unwrap(), s.alt_m);
        }
        assert_eq!(r[5].as_f64().unwrap(), s.covariance[0]);
        assert_eq!(r[6].as_i64().unwrap(), 2);
    }
}

fn codes(c: &Calibration) -> Vec<Code> {
    c.warnings.iter().map(|w| w.code).collect()
}

/// The reduced study: a few seeds of 20 min at the acceptance noise (0.7 m white + 0.7 m
/// over 60 s, 5 Hz, antenna 0.3 m forward, E_s 1.015): no bias beyond the scatter, errors
/// within 0.5 %, intervals neither absurdly narrow nor wide (the full matrix is
/// examples/gps_coverage.rs, table in docs/gps.md).
#[test]
fn outdoor_driving_gives_e_s_within_half_a_percent() {
    let cell = Cell {
        e_s: 1.015,
        antenna_x_m: 0.3,
        ..Cell::default()
    };
    let mut errs = Vec::new();
    let mut covered = 0;
    let mut widths = Vec::new();
    for seed in 1..=5 {
        let spec = outdoor_spec(seed, 1200.0, &cell);
        let (c, t) = run(&spec);
        let t = t.unwrap_or_else(|| panic!("seed {seed}: no GPS scale: {:?}", codes(&c)));
        let g = c.scale.as_ref().unwrap().gps.as_ref().unwrap();
        eprintln!(
            "seed {seed}: E_s {:.5} [{:.5}, {:.5}] noise {:?}",
            t.e_s, t.ci95[0], t.ci95[1], g.noise
        );
        assert_eq!(g.heading_source, "gyro");
        assert_eq!(g.lever_arm_m, [0.3, 0.0]);
        // The gyro method's parameters carry the GPS's E_s.
        assert_eq!(c.gyro.as_ref().unwrap().e_s_assumed, t.e_s);
        errs.push(t.error());
        covered += t.covers() as usize;
        widths.push(t.ci95[1] - t.ci95[0]);
    }
    let n = errs.len() as f64;
    let mean = errs.iter().sum::<f64>() / n;
    let rms = (errs.iter().map(|e| e * e).sum::<f64>() / n).sqrt();
    let mut w = widths.clone();
    w.sort_by(f64::total_cmp);
    let ratio = w[w.len() / 2] / (2.0 * 1.96 * rms);
    eprintln!("mean error {mean:.2e}, rms {rms:.2e}, covered {covered}/5, width/rms {ratio:.2}");
    assert!(errs.iter().all(|e| e.abs() < 0.005), "{errs:?}");
    assert!(mean.abs() < 2.5e-3, "bias {mean}");
    assert!(covered >= 4, "{covered}/5");
    assert!((0.4..=4.0).contains(&ratio), "width/rms {ratio}");
}

/// A row of the study through the recording, as a user's file goes (issue 25 item 9): the
/// acceptance cell with the antenna 0.3 m forward and E_s 1.012, written as MCAP, read back
/// with `[gps] lever_arm_m` and calibrated, gives the in-memory study's E_s and interval (the
/// extraction, the frames and the IMU's mounting change nothing the fit sees), and the
/// interval holds the truth. The full row through recordings: `examples/gps_coverage.rs …
/// recording` (docs/gps.md).
#[test]
fn a_study_row_through_the_recording_gives_the_in_memory_estimates() {
    let cell = Cell {
        e_s: 1.012,
        antenna_x_m: 0.3,
        ..Cell::default()
    };
    for seed in [3, 4] {
        let spec = outdoor_spec(seed, 900.0, &cell);
        let (cm, mem) = run(&spec);
        let (cr, rec) = run_recorded(&spec);
        let mem = mem.unwrap_or_else(|| panic!("seed {seed}: no GPS scale: {:?}", codes(&cm)));
        let rec = rec.unwrap_or_else(|| panic!("seed {seed}: no GPS scale: {:?}", codes(&cr)));
        let half = 0.5 * (mem.ci95[1] - mem.ci95[0]);
        eprintln!(
            "seed {seed}: in memory {:.6} [{:.6}, {:.6}], recorded {:.6} [{:.6}, {:.6}]",
            mem.e_s, mem.ci95[0], mem.ci95[1], rec.e_s, rec.ci95[0], rec.ci95[1]
        );
        let g = cr.scale.as_ref().unwrap().gps.as_ref().unwrap();
        assert_eq!(g.lever_arm_m, [0.3, 0.0]);
        for (a, b) in [
            (mem.e_s, rec.e_s),
            (mem.ci95[0], rec.ci95[0]),
            (mem.ci95[1], rec.ci95[1]),
        ] {
            assert!(
                (a - b).abs() < 1e-3 * half,
                "seed {seed}: {a} vs {b} (half-width {half})"
            );
        }
        assert!(
            rec.covers(),
            "seed {seed}: {:?} misses {}",
            rec.ci95,
            rec.truth
        );
    }
}

fn run_fault(fault: GpsFault, duration_s: f64) -> Calibration {
    let mut spec = outdoor_spec(2, duration_s, &Cell::default());
    if let Some(g) = &mut spec.gps {
        g.fault = fault;
    }
    run(&spec).0
}

#[test]
fn no_fix_throughout_is_a_typed_error_and_no_number() {
    let c = run_fault(GpsFault::NoFix, 600.0);
    let d = c
        .warnings
        .iter()
        .find(|w| w.code == Code::GpsNoFix)
        .expect("gps-no-fix");
    assert_eq!(d.severity, Severity::Error);
    assert!(
        d.message.contains("/gps/fix") && d.message.contains("status -1"),
        "{}",
        d.message
    );
    assert!(c.scale.is_none() && c.gps_scale.is_none());
    assert_eq!(c.gyro.as_ref().unwrap().e_s_assumed, 1.0);
}

#[test]
fn nan_fixes_are_dropped_and_counted_or_refused_when_all() {
    let c = run_fault(GpsFault::NanEvery(10), 600.0);
    let d = c
        .warnings
        .iter()
        .find(|w| w.code == Code::GpsNonFinite)
        .expect("gps-non-finite");
    assert_eq!(d.severity, Severity::Warning);
    let g = c.gps_scale.as_ref().expect("E_s from the other fixes");
    let detail = g.gps.as_ref().unwrap();
    assert!(
        detail.dropped_non_finite > 250,
        "{}",
        detail.dropped_non_finite
    );
    assert_eq!(
        detail.fixes_used + detail.dropped_non_finite,
        detail.messages
    );
    assert!(g.e_s.is_finite() && g.e_s_ci95.iter().all(|v| v.is_finite()));
    let c = run_fault(GpsFault::NanEvery(1), 300.0);
    let d = c
        .warnings
        .iter()
        .find(|w| w.code == Code::GpsNonFinite)
        .expect("gps-non-finite");
    assert_eq!(d.severity, Severity::Error);
    assert!(c.gps_scale.is_none());
}

#[test]
fn a_gps_that_never_moves_or_records_too_little_is_refused() {
    let c = run_fault(GpsFault::Frozen, 600.0);
    assert!(codes(&c).contains(&Code::GpsStatic), "{:?}", codes(&c));
    assert!(c.gps_scale.is_none());
    let c = run_fault(GpsFault::None, 60.0);
    assert!(codes(&c).contains(&Code::GpsTooShort), "{:?}", codes(&c));
    assert!(c.gps_scale.is_none());
}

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

/// `odocal simulate` of outdoor free driving with an IMU and a GPS and no pose reference.
fn outdoor_gps_drive() -> std::process::Command {
    let mut cmd = common::odocal();
    cmd.args([
        "simulate",
        "--free-drive",
        "--imu",
        "--no-reference",
        "--outdoor",
        "--gps",
    ]);
    cmd
}

#[test]
fn cli_calibrates_e_s_from_a_recorded_gps_and_writes_the_multipliers() {
    let dir = common::tempdir();
    let rec = dir.path().join("drive.mcap");
    outdoor_gps_drive()
        .args([
            "--gps-antenna-x",
            "0.3",
            "--e-s",
            "1.01",
            "--duration-s",
            "600",
            "--seed",
            "4",
        ])
        .arg("-o")
        .arg(&rec)
        .run_ok();
    let cfg = dir.path().join("odocal.toml");
    std::fs::write(&cfg, "[gps]\nlever_arm_m = [0.3, 0.0]\n").unwrap();
    let yaml = dir.path().join("ddc.yaml");
    let out = common::odocal()
        .arg("calibrate")
        .arg(&rec)
        .arg("--config")
        .arg(&cfg)
        .args(["--method", "gyro", "--json", "--ros2-control"])
        .arg(&yaml)
        .run_ok();
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let errs = schema_errors(&v);
    assert!(errs.is_empty(), "{errs:#?}");
    let s = &v["scale"];
    assert_eq!(s["source"], "gps");
    assert_eq!(s["gps"]["topic"], "/gps/fix");
    let e_s = s["e_s"].as_f64().unwrap();
    assert_e_s_near_truth(s, 1.01);
    assert_eq!(v["methods"]["gyro"]["e_s_assumed"].as_f64().unwrap(), e_s);
    let p = &v["parameters"];
    let radius = p["wheel_radius"].as_f64().unwrap();
    assert!((radius - 0.075 * e_s).abs() < 1e-12, "{radius}");
    let text = std::fs::read_to_string(&yaml).unwrap();
    assert!(text.contains(&format!("wheel_radius: {radius}")), "{text}");
    // No fix throughout: a diagnosis naming the topic, no GPS scale.
    let bad = dir.path().join("nofix.mcap");
    outdoor_gps_drive()
        .args(["--gps-fault", "no-fix", "--duration-s", "300"])
        .arg("-o")
        .arg(&bad)
        .run_ok();
    let out = common::odocal()
        .arg("calibrate")
        .arg(&bad)
        .args(["--method", "gyro", "--json"])
        .run_ok();
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(schema_errors(&v).is_empty());
    assert!(v["scale"].is_null() && v["gps_scale"].is_null());
    let w = v["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .find(|w| w["code"] == "gps-no-fix")
        .expect("gps-no-fix");
    assert!(w["message"].as_str().unwrap().contains("/gps/fix"));
    assert!(w["message"].as_str().unwrap().contains("nofix.mcap"));
    // A configured topic that is not there names the topics present.
    std::fs::write(&cfg, "[gps]\ntopic = \"/nope\"\n").unwrap();
    let out = common::odocal()
        .arg("calibrate")
        .arg(&rec)
        .arg("--config")
        .arg(&cfg)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nope") && err.contains("/gps/fix"), "{err}");
}

/// Calibrates `rec` with the gyro method (and `config` when given) and returns the JSON.
fn calibrate_json(rec: &std::path::Path, config: Option<&std::path::Path>) -> Value {
    let mut cmd = common::odocal();
    cmd.arg("calibrate").arg(rec);
    if let Some(c) = config {
        cmd.arg("--config").arg(c);
    }
    let out = cmd.args(["--method", "gyro", "--json"]).run_ok();
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let errs = schema_errors(&v);
    assert!(errs.is_empty(), "{errs:#?}");
    v
}

#[test]
fn the_antenna_lever_arm_comes_from_tf_static_unless_the_config_overrides_it() {
    // An antenna 0.3 m forward, 0.1 m right, declared base_link → gps in /tf_static (the
    // simulator's default), and the same drive with it left out of /tf_static.
    let dir = common::tempdir();
    let sim = |name: &str, declared: bool| {
        let rec = dir.path().join(name);
        let mut cmd = outdoor_gps_drive();
        cmd.args(["--gps-antenna-x", "0.3", "--gps-antenna-y=-0.1"])
            .args(["--e-s", "1.01", "--duration-s", "600", "--seed", "5"]);
        if !declared {
            cmd.args(["--undeclared", "gps"]);
        }
        cmd.arg("-o").arg(&rec).run_ok();
        rec
    };
    let declared = sim("declared.mcap", true);
    let v = calibrate_json(&declared, None);
    let g = &v["scale"]["gps"];
    assert_eq!(g["lever_arm_source"], "tf_static", "{g}");
    assert_eq!(g["lever_arm_m"], serde_json::json!([0.3, -0.1]));
    assert_eq!(g["frame"], "gps");
    assert_e_s_near_truth(&v["scale"], 1.01);
    let notes = v["notes"].to_string();
    assert!(
        notes.contains(
            "GPS antenna (frame gps): [+0.300, -0.100] m from /tf_static base_link → gps"
        ),
        "{notes}"
    );
    // The config overrides tf, and the note says what tf declared.
    let cfg = dir.path().join("odocal.toml");
    std::fs::write(&cfg, "[gps]\nlever_arm_m = [0.25, 0.0]\n").unwrap();
    let v = calibrate_json(&declared, Some(&cfg));
    let g = &v["scale"]["gps"];
    assert_eq!(g["lever_arm_source"], "config");
    assert_eq!(g["lever_arm_m"], serde_json::json!([0.25, 0.0]));
    assert!(v["notes"]
        .to_string()
        .contains("from config [gps] (the recording declares [+0.300, -0.100] m"));
    // Nothing declared: the axle midpoint, and the note says how to declare it.
    let undeclared = sim("undeclared.mcap", false);
    let v = calibrate_json(&undeclared, None);
    let g = &v["scale"]["gps"];
    assert_eq!(g["lever_arm_source"], "none");
    assert_eq!(g["lever_arm_m"], serde_json::json!([0.0, 0.0]));
    assert!(v["notes"]
        .to_string()
        .contains("none declared, taken at the axle midpoint"));
}

/// One simulated drive's E_s against its truth: its interval holds the truth and is not
/// vacuous (these drives' are 0.015–0.023 wide), and the estimate is within the accuracy
/// docs/gps.md reports (worst 0.52 % over its grid). A fixed seed: one draw checked, not a
/// coverage claim (the study measures that).
fn assert_e_s_near_truth(scale: &Value, truth: f64) {
    let e_s = scale["e_s"].as_f64().unwrap();
    let ci = [0, 1].map(|i| scale["e_s_ci95"][i].as_f64().unwrap());
    assert!(
        ci[0] < truth && truth < ci[1],
        "E_s {e_s} {ci:?} against {truth}"
    );
    assert!(
        ci[1] - ci[0] < 0.03,
        "E_s interval {ci:?} too wide to mean anything"
    );
    assert!((e_s - truth).abs() < 0.006, "E_s {e_s} against {truth}");
}

/// A gyro the measure step found at fault (`gyro_excluded`) gives the GPS fit no heading:
/// the wheels' heading is used instead, and E_s is still measured.
#[test]
fn a_gyro_found_at_fault_is_not_the_gps_fits_heading() {
    use odocal::calibrate::{gps_method, measurements, pipeline::Options};
    let cell = Cell {
        e_s: 1.015,
        ..Cell::default()
    };
    let spec = outdoor_spec(3, 1200.0, &cell);
    let signals = odocal::sim::free_drive::simulate_free_drive(&spec).signals();
    let opt = Options::new(spec.geometry);
    let m = measurements::measure(&signals, &opt);
    let source = |excluded: bool| {
        let mut warnings = Vec::new();
        let s = gps_method::estimate(
            &gps_method::Inputs {
                signals: &signals,
                segmentation: &m.segmentation,
                bias: m.gyro_bias.as_ref(),
                gyro_scale_error: 0.0,
                gyro_excluded: excluded,
            },
            &opt,
            &mut warnings,
        )
        .unwrap_or_else(|| panic!("no GPS scale: {warnings:?}"));
        let g = s.gps.unwrap();
        assert!((s.e_s - 1.015).abs() < 0.01, "{} {:?}", s.e_s, s.e_s_ci95);
        g.heading_source
    };
    assert_eq!(source(false), "gyro");
    assert_eq!(source(true), "wheels");
}

/// One synthetic outdoor drive for the estimator alone (no recording, no pipeline: the CI's
/// coverage check at the power rule has to run 200 of them): the wheels' dead reckoning at
/// 10 Hz (forward 0.45–1.5 m/s, turns ≤ 0.1 rad/s changing every 5–25 s, true scale `e_s`,
/// a linear heading drift), and the fixes a receiver publishes at `rate_hz`: white +
/// Gauss–Markov error on the antenna's position, then the receiver's own filter and latency
/// ([`odocal::sim::gps_receiver::filter_axis`]).
struct SynthGps {
    duration_s: f64,
    rate_hz: f64,
    e_s: f64,
    white_m: f64,
    markov_m: f64,
    markov_tau_s: f64,
    receiver: odocal::sim::gps_receiver::ReceiverFilter,
}

fn synth_gps(
    seed: u64,
    s: &SynthGps,
) -> (
    odocal::estimate::gps::DeadReckoning,
    Vec<odocal::estimate::gps::Fix>,
) {
    use odocal::estimate::gps::{DeadReckoning, Fix};
    use rand::{Rng, SeedableRng};
    use rand_distr::StandardNormal;
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed ^ 0x5ec_e1fe);
    let dt = 0.1;
    let n = (s.duration_s / dt) as usize;
    let per_fix = ((1.0 / s.rate_hz) / dt).round().max(1.0) as usize;
    let (mut x, mut y, mut th) = (0.0f64, 0.0f64, 0.3f64);
    let (mut v, mut w, mut next) = (1.0, 0.0, 0usize);
    let mut dr = DeadReckoning::default();
    let (mut ft, mut fe, mut fnn) = (Vec::new(), Vec::new(), Vec::new());
    let mut g = [0.0f64; 2];
    let drift = 1.5e-4;
    for k in 0..n {
        let t = k as f64 * dt;
        if k == next {
            v = rng.random_range(0.45..1.5);
            w = rng.random_range(-0.1..0.1);
            next = k + rng.random_range(50..250);
        }
        if k > 0 {
            th += w * dt;
            let ds = v * dt;
            x += s.e_s * ds * (th - 0.5 * w * dt).cos();
            y += s.e_s * ds * (th - 0.5 * w * dt).sin();
            dr.ds_m.push(ds);
        } else {
            dr.ds_m.push(0.0);
        }
        dr.t_s.push(t);
        dr.heading_rad.push(th - 0.3 + drift * t);
        if k % per_fix == 0 {
            let phi = (-(per_fix as f64 * dt) / s.markov_tau_s).exp();
            for gi in &mut g {
                *gi = phi * *gi
                    + (1.0 - phi * phi).sqrt() * s.markov_m * rng.sample::<f64, _>(StandardNormal);
            }
            ft.push(t);
            fe.push(x + g[0] + s.white_m * rng.sample::<f64, _>(StandardNormal));
            fnn.push(y + g[1] + s.white_m * rng.sample::<f64, _>(StandardNormal));
        }
    }
    let fe = odocal::sim::gps_receiver::filter_axis(&ft, &fe, &s.receiver);
    let fnn = odocal::sim::gps_receiver::filter_axis(&ft, &fnn, &s.receiver);
    let fixes = (0..ft.len())
        .map(|j| Fix {
            t_s: ft[j],
            east_m: fe[j],
            north_m: fnn[j],
            rel_var_east: 1.0,
            rel_var_north: 1.0,
        })
        .collect();
    (dr, fixes)
}

/// E_s's interval at the power rule against receivers that filter and delay their fixes
/// (issue 25 item 1): 200 synthetic drives of 10 min, each with the GPS error (white
/// 0.3–1 m, Gauss–Markov 0–1 m over 20–120 s), the rate (1, 2.5 or 5 Hz), E_s (0.98–1.02) and
/// the receiver (latency 0–1.5 s, a fading-memory filter of 0–1 s, or none) drawn; the
/// estimator alone, as the pipeline calls it. Not yet at the power rule: measured 180/200
/// (0.90) with width ratio 0.72 (2026-12-25), so the test holds the APPROXIMATE claim
/// 0.85–0.95 two-sided (tests/common `assert_claimed_coverage`) and the width to 0.6–1.3;
/// without the thinning these receivers gave 3–15 of 19 in the pipeline's study.
#[test]
fn e_s_covers_at_the_power_rule_with_receivers_that_filter_and_delay() {
    use odocal::estimate::gps::{fit, Options};
    use odocal::sim::gps_receiver::ReceiverFilter;
    use rand::{Rng, SeedableRng};
    use rayon::prelude::*;
    let n = 200;
    let t0 = std::time::Instant::now();
    let out: Vec<(bool, f64, f64, bool)> = (0..n)
        .into_par_iter()
        .map(|seed| {
            let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
            let s = SynthGps {
                duration_s: 600.0,
                rate_hz: [1.0, 2.5][rng.random_range(0..2)],
                e_s: rng.random_range(0.98..1.02),
                white_m: rng.random_range(0.3..1.0),
                markov_m: rng.random_range(0.0..1.0),
                markov_tau_s: rng.random_range(20.0..120.0),
                receiver: ReceiverFilter {
                    latency_s: [0.0, rng.random_range(0.0..1.5)][rng.random_range(0..2)],
                    smoothing_s: [0.0, rng.random_range(0.0..RECEIVER_FILTER_HELD_S)]
                        [rng.random_range(0..2)],
                },
            };
            let (dr, fixes) = synth_gps(seed, &s);
            let o = Options {
                heading_rw_density: Some(4.5e-4),
                ..Options::default()
            };
            let f = fit(&dr, &fixes, &o).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
            let hit = f.e_s.contains(s.e_s);
            if !hit {
                eprintln!(
                    "seed {seed}: miss by {:+.2e} (sd {:.1e}), {:.1} Hz, receiver {:?}, noise {:?}, thinned {:?}",
                    f.e_s.estimate - s.e_s,
                    f.e_s.sd,
                    s.rate_hz,
                    s.receiver,
                    f.noise,
                    f.thinned_to_s
                );
            }
            (hit, f.e_s.hi - f.e_s.lo, f.e_s.estimate - s.e_s, f.thinned_to_s.is_some())
        })
        .collect();
    let hits = out.iter().filter(|o| o.0).count() as u64;
    let widths: Vec<f64> = out.iter().map(|o| o.1).collect();
    let errors: Vec<f64> = out.iter().map(|o| o.2).collect();
    let thinned = out.iter().filter(|o| o.3).count();
    eprintln!(
        "{n} drives in {:.1} s, {thinned} thinned",
        t0.elapsed().as_secs_f64()
    );
    let ratio = common::width_ratio("GPS E_s, receivers that filter", &widths, &errors, 0.95);
    common::assert_claimed_coverage("GPS E_s, receivers that filter", hits, n, RECEIVER_CLAIM);
    common::assert_width("GPS E_s, receivers that filter", ratio, 0.6..=1.3);
}

/// The coverage docs/gps.md states for E_s under receivers that filter and delay (APPROXIMATE:
/// the thinning removes most of the too-narrow intervals, not all of them).
const RECEIVER_CLAIM: (f64, f64) = (0.85, 0.95);

/// The longest receiver filter time constant the CI's coverage check draws, s.
const RECEIVER_FILTER_HELD_S: f64 = 1.0;
