//! Calibration on simulated sessions: runs found match the script, estimates are accurate,
//! 95 % intervals cover the truth, field conditions are survived, missing pieces diagnosed.

mod common;

use common::RunOk;

use odocal::calibrate::pipeline::{calibrate, Calibration, Options};
use odocal::calibrate::session::from_simulation;
use odocal::diagnosis::{Code, Diagnoses};
use odocal::model::{ErrorFactors, Protocol};
use odocal::segment::RunKind;
use odocal::sim::{simulate, RunKind as SimKind, Session, SessionSpec};

fn spec(seed: u64, e_b: f64, e_d: f64) -> SessionSpec {
    let mut s = SessionSpec::paper();
    s.seed = seed;
    s.factors = ErrorFactors { e_b, e_d };
    // Lighter sensors keep the test fast; the protocol is the paper's.
    s.encoder.rate_hz = 25.0;
    s.gyro.rate_hz = 50.0;
    s.ground_truth.rate_hz = 10.0;
    s
}

fn run(sess: &Session) -> Calibration {
    run_with_signals(sess).0
}

fn run_with_signals(sess: &Session) -> (Calibration, odocal::calibrate::measure::Signals) {
    let sig = from_simulation(sess);
    let mut o = Options::new(sess.script.spec.geometry);
    o.belief = sess.script.belief;
    o.seed = sess.script.spec.seed;
    (calibrate(&sig, &o), sig)
}

fn kind_of(k: SimKind) -> Option<RunKind> {
    Some(match k {
        SimKind::BackAndForth => RunKind::BackAndForth,
        SimKind::SquareCw => RunKind::SquareCw,
        SimKind::SquareCcw => RunKind::SquareCcw,
        SimKind::PolygonCw => RunKind::PolygonCw,
        SimKind::PolygonCcw => RunKind::PolygonCcw,
        _ => return None,
    })
}

fn check_runs_match_script(sess: &Session, c: &Calibration) {
    let want: Vec<RunKind> = sess
        .script
        .runs
        .iter()
        .filter_map(|r| kind_of(r.kind))
        .collect();
    let got: Vec<RunKind> = c.segmentation.runs.iter().map(|r| r.kind).collect();
    assert_eq!(got, want, "runs found differ from the script");
    let scripted: Vec<&odocal::sim::Run> = sess
        .script
        .runs
        .iter()
        .filter(|r| kind_of(r.kind).is_some())
        .collect();
    for (r, s) in c.segmentation.runs.iter().zip(scripted) {
        assert!(
            (r.side_m.unwrap() - s.size_m).abs() < 0.01 * s.size_m,
            "size {:?} vs {}",
            r.side_m,
            s.size_m
        );
        assert!((r.start_ns - s.start_ns as i64).abs() < 1_000_000_000);
    }
}

#[test]
fn paper_protocol_accuracy_and_coverage_over_seeds() {
    // E_b above and below 1, E_d above and below 1.
    let truths = [
        (0.980, 0.992),
        (1.015, 1.004),
        (0.990, 0.996),
        (1.008, 0.994),
    ];
    let (mut n, mut cover_eb, mut cover_ed, mut cover_k) = (0u64, 0u64, 0u64, 0u64);
    // Widths and estimation errors, for the width bounds (k relative to its truth).
    let (mut w_eb, mut w_ed, mut w_k) = (Vec::new(), Vec::new(), Vec::new());
    let (mut d_eb, mut d_ed, mut d_k) = (Vec::new(), Vec::new(), Vec::new());
    let mut worst = (0.0f64, 0.0f64);
    let (mut err_heading, mut err_true) = (0.0, 0.0);
    for seed in 0..16u64 {
        let (e_b, e_d) = truths[seed as usize % truths.len()];
        let sess = simulate(&spec(100 + seed, e_b, e_d));
        let (c, sig) = run_with_signals(&sess);
        check_runs_match_script(&sess, &c);
        let h = c.heading.as_ref().expect("heading estimate");
        let truth = sess.script.factors_relative_to_belief;
        worst.0 = worst.0.max((h.e_b - truth.e_b).abs());
        worst.1 = worst.1.max((h.e_d - truth.e_d).abs());
        n += 1;
        cover_eb += (h.e_b_ci95[0] <= truth.e_b && truth.e_b <= h.e_b_ci95[1]) as u64;
        cover_ed += (h.e_d_ci95[0] <= truth.e_d && truth.e_d <= h.e_d_ci95[1]) as u64;
        w_eb.push(h.e_b_ci95[1] - h.e_b_ci95[0]);
        w_ed.push(h.e_d_ci95[1] - h.e_d_ci95[0]);
        d_eb.push(h.e_b - truth.e_b);
        d_ed.push(h.e_d - truth.e_d);
        // k_r and k_l from the straight legs (separately identifiable).
        let k = c.nonsystematic.as_ref().expect("k estimate");
        assert!(k.separately_identifiable);
        for (ci, est, kt) in [
            (k.k_r_ci95, k.k_r, sess.script.spec.noise.k_r),
            (k.k_l_ci95, k.k_l, sess.script.spec.noise.k_l),
        ] {
            cover_k += (ci[0] <= kt && kt <= ci[1]) as u64;
            w_k.push((ci[1] - ci[0]) / kt);
            d_k.push(est / kt - 1.0);
        }
        // Verification: the heading parameters are as good as the truth's within 1.2×
        // (held-out triangle), and much better than nominal.
        let v: Vec<_> = c
            .verification
            .iter()
            .filter(|r| !r.used_for_calibration)
            .collect();
        assert!(!v.is_empty());
        for r in &v {
            assert!(r.heading_m.unwrap() < r.nominal_m);
            // Odometry with the true parameters on the same run.
            let m = &c.measures[r.run];
            let t = m.truth_relative().unwrap();
            let e = odocal::calibrate::measure::replay(
                &sig.wheels,
                &sess.script.truth,
                m.i0,
                m.i1,
                odocal::model::Pose2::ORIGIN,
                |_, _| {},
            );
            err_true += (t.x - e.x).hypot(t.y - e.y);
            err_heading += r.heading_m.unwrap();
        }
    }
    eprintln!("worst |ΔE_b| {:.5}, |ΔE_d| {:.6}; coverage E_b {cover_eb}/{n}, E_d {cover_ed}/{n}, k_r+k_l {cover_k}/{}", worst.0, worst.1, 2 * n);
    eprintln!("held-out mean error: heading {err_heading:.4} m, true parameters {err_true:.4} m (sums over seeds)");
    assert!(
        err_heading <= 1.2 * err_true,
        "heading {err_heading} vs true {err_true}"
    );
    assert!(worst.0 < 0.003, "|ΔE_b| = {}", worst.0);
    assert!(worst.1 < 0.0005, "|ΔE_d| = {}", worst.1);
    // Two-sided binomial checks per parameter and over all 3n intervals, and widths that
    // match the scatter of the estimates over the seeds.
    common::assert_coverage("heading E_b", cover_eb, n, 0.95);
    common::assert_coverage("heading E_d", cover_ed, n, 0.95);
    common::assert_coverage("k_r and k_l", cover_k, 2 * n, 0.95);
    common::assert_coverage(
        "E_b, E_d, k_r and k_l together",
        cover_eb + cover_ed + cover_k,
        4 * n,
        0.95,
    );
    // With 16 seeds the rms error itself is uncertain by about ±35 % (95 %), hence the wide
    // band; the coverage study (docs/coverage.md) measures the widths precisely.
    for (name, w, d) in [
        ("heading E_b", &w_eb, &d_eb),
        ("heading E_d", &w_ed, &d_ed),
        ("k_r, k_l (relative)", &w_k, &d_k),
    ] {
        let r = common::width_ratio(name, w, d, 0.95);
        common::assert_width(name, r, 0.5..=2.0);
    }
}

#[test]
fn reverse_protocol_separates_k_r_and_k_l() {
    let (mut cover_r, mut cover_l) = (0u64, 0u64);
    let (mut widths, mut errors) = (Vec::new(), Vec::new());
    let n = 10;
    for seed in 0..n {
        let mut s = spec(200 + seed, 0.985, 1.006);
        s.protocols.protocol = Protocol::Reverse;
        s.noise.k_r = 2.5e-6;
        s.noise.k_l = 0.9e-6;
        let sess = simulate(&s);
        let c = run(&sess);
        check_runs_match_script(&sess, &c);
        let k = c.nonsystematic.as_ref().unwrap();
        assert!(k.separately_identifiable);
        assert_eq!(k.protocol, Some(Protocol::Reverse));
        cover_r += (k.k_r_ci95[0] <= 2.5e-6 && 2.5e-6 <= k.k_r_ci95[1]) as u64;
        cover_l += (k.k_l_ci95[0] <= 0.9e-6 && 0.9e-6 <= k.k_l_ci95[1]) as u64;
        for (ci, est, truth) in [(k.k_r_ci95, k.k_r, 2.5e-6), (k.k_l_ci95, k.k_l, 0.9e-6)] {
            widths.push((ci[1] - ci[0]) / truth);
            errors.push(est / truth - 1.0);
        }
    }
    common::assert_coverage("reverse k_r", cover_r, n, 0.95);
    common::assert_coverage("reverse k_l", cover_l, n, 0.95);
    common::assert_coverage("reverse k_r and k_l", cover_r + cover_l, 2 * n, 0.95);
    let r = common::width_ratio("reverse k_r, k_l (relative)", &widths, &errors, 0.95);
    common::assert_width("reverse k_r, k_l (relative)", r, 0.5..=2.0);
}

/// A robot whose wheel diameters differ drives its "straight" lines as arcs, and the
/// calibrated odometry replays those arcs. The straight-leg fit must then take its residual
/// heading drift along the recorded arc: on a straight-line design a drift error of the
/// calibrated E_d turns into an along-track error (−κ β_θ L³/3 for curvature κ), which went
/// into the distance scale (rms error 2.1e-5 over these 8 sessions before, 2.9e-6 now).
/// Nearly noise-free sessions, reverse protocol (10 m lines), E_d up to 1 % off.
#[test]
fn the_distance_scale_is_exact_on_curved_lines() {
    let mut sq = 0.0;
    let n = 8;
    for seed in 0..n {
        let e_d = [0.99, 0.994, 1.006, 1.01][seed as usize % 4];
        let mut s = spec(300 + seed, 0.99 + 0.003 * seed as f64, e_d);
        s.protocols.protocol = Protocol::Reverse;
        s.protocols.back_and_forth = 10;
        s.protocols.squares = 3;
        s.e_s = 1.004;
        s.noise.k_r = 1e-12;
        s.noise.k_l = 1e-12;
        s.ground_truth.position_sd_m = 1e-6;
        s.ground_truth.heading_sd_rad = 1e-7;
        let sess = simulate(&s);
        let c = run(&sess);
        let got = c.scale.as_ref().expect("E_s from the straight legs").e_s;
        let err = got - sess.script.scale_relative_to_belief;
        eprintln!("seed {seed}: E_d {e_d}, E_s error {err:+.2e}");
        sq += err * err;
    }
    let rms = (sq / n as f64).sqrt();
    assert!(
        rms < 8e-6,
        "E_s rms error {rms:.2e} on noise-free curved lines"
    );
}

/// A spot turn is short in wheel travel, so the creep at its edges that the motion threshold
/// leaves out of the leg matters: the turn's encoder heading must span the gyro's window (the
/// leg and 0.25 s of each stop). Taken from the leg alone it biased E_b by −1.0·10⁻⁴ on the
/// paper's protocol (half its sd; docs/coverage.md). Noise-free sessions.
#[test]
fn spot_turns_give_e_b_without_bias() {
    let mut worst: f64 = 0.0;
    for seed in 0..4u64 {
        let e_b = [0.97, 0.99, 1.01, 1.03][seed as usize];
        let s = spec(400 + seed, e_b, 1.004).noise_free();
        let sess = simulate(&s);
        let c = run(&sess);
        let h = c.heading.as_ref().expect("heading method");
        let err = h.e_b - sess.script.factors_relative_to_belief.e_b;
        eprintln!("E_b {e_b}: error {err:+.2e}");
        worst = worst.max(err.abs());
    }
    assert!(
        worst < 2e-5,
        "E_b error up to {worst:.2e} on noise-free sessions"
    );
}

#[test]
fn field_conditions_are_survived() {
    let mut s = spec(7, 0.98, 0.992);
    s.field.carried_between_runs = true;
    s.field.rocking = true;
    s.field.publisher_restart = true;
    s.field.drop_prob = 0.02;
    s.ground_truth.dropout_prob = 0.05;
    s.ground_truth.outlier_prob = 0.02;
    let sess = simulate(&s);
    let c = run(&sess);
    check_runs_match_script(&sess, &c);
    let h = c.heading.as_ref().unwrap();
    assert!(
        (h.e_b - 0.98).abs() < 0.003 && (h.e_d - 0.992).abs() < 0.0005,
        "{} {}",
        h.e_b,
        h.e_d
    );
    let u = c.umbmark.as_ref().unwrap();
    assert!((u.e_b - 0.98).abs() < 0.01, "{}", u.e_b);
}

#[test]
fn missing_pieces_are_diagnosed_not_guessed() {
    let mut s = spec(9, 0.98, 0.992);
    s.protocols.back_and_forth = 3;
    let sess = simulate(&s);
    // No ground truth: no UMBmark, no k, heading from the gyro.
    let mut sig = from_simulation(&sess);
    sig.truth = None;
    let mut o = Options::new(sess.script.spec.geometry);
    o.belief = sess.script.belief;
    let c = calibrate(&sig, &o);
    assert!(c.umbmark.is_none() && c.nonsystematic.is_none() && c.heading.is_some());
    assert!(
        c.warnings.has(Code::NoGroundTruth),
        "{:?}",
        c.warnings.codes()
    );
    // No gyro: heading method from the ground-truth heading.
    let mut sig = from_simulation(&sess);
    sig.gyro = None;
    let c = calibrate(&sig, &o);
    assert!(c.heading.is_some());
    assert!(c.warnings.has(Code::NoGyro), "{:?}", c.warnings.codes());
    // k_r, k_l come from the straight legs of the 3 back-and-forth runs and the squares.
    assert!(c.nonsystematic.is_some(), "{:?}", c.warnings.codes());
    assert!(!c.warnings.has(Code::WheelsSwapped), "{:?}", c.warnings);
    // Swapped wheels: the encoders turn the other way than the gyro.
    let mut sig = from_simulation(&sess);
    std::mem::swap(&mut sig.wheels.left_rad, &mut sig.wheels.right_rad);
    let c = calibrate(&sig, &o);
    assert!(
        c.warnings.has(Code::WheelsSwapped),
        "{:?}",
        c.warnings.codes()
    );
    // A log too short: nothing but a standstill.
    let mut sig = from_simulation(&sess);
    let cut = sig
        .wheels
        .t_ns
        .iter()
        .position(|&t| t > sig.wheels.t_ns[0] + 5_000_000_000)
        .unwrap();
    sig.wheels.t_ns.truncate(cut);
    sig.wheels.left_rad.truncate(cut);
    sig.wheels.right_rad.truncate(cut);
    let c = calibrate(&sig, &o);
    assert!(c.segmentation.runs.is_empty() && c.heading.is_none());
    assert!(c.warnings.has(Code::NoRuns), "{:?}", c.warnings.codes());
}

#[test]
fn calibrate_cli_on_a_simulated_recording() {
    let dir = common::tempdir();
    let rec = dir.path().join("s.mcap");
    common::odocal()
        .args([
            "simulate",
            "--seed",
            "5",
            "--e-b",
            "1.012",
            "--e-d",
            "0.995",
            "--back-and-forth",
            "8",
            "-o",
        ])
        .arg(&rec)
        .run_ok();
    let yaml = dir.path().join("ddc.yaml");
    let out = common::odocal()
        .args(["calibrate", "--json", "--quiet", "--ros2-control"])
        .arg(&yaml)
        .arg(&rec)
        .run_ok();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for key in [
        "runs",
        "nonsystematic",
        "methods",
        "verification",
        "warnings",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    for key in [
        "k_r",
        "k_l",
        "k_r_ci95",
        "k_l_ci95",
        "separately_identifiable",
    ] {
        assert!(
            v["nonsystematic"].get(key).is_some(),
            "missing nonsystematic.{key}"
        );
    }
    for m in ["umbmark", "heading"] {
        for key in ["e_b", "e_d", "e_b_ci95", "e_d_ci95"] {
            assert!(
                v["methods"][m].get(key).is_some(),
                "missing methods.{m}.{key}"
            );
        }
    }
    let e_b = v["methods"]["heading"]["e_b"].as_f64().unwrap();
    assert!((e_b - 1.012).abs() < 0.004, "{e_b}");
    let text = std::fs::read_to_string(&yaml).unwrap();
    assert!(text.contains("wheel_separation_multiplier") && text.contains("ros__parameters"));
    // The parameter file is not overwritten without --force.
    let again = common::odocal()
        .args(["calibrate", "--quiet", "--ros2-control"])
        .arg(&yaml)
        .arg(&rec)
        .output()
        .unwrap();
    assert_eq!(again.status.code(), Some(1));
    // Human report and segment.
    let seg = common::odocal()
        .args(["segment", "--json", "--quiet"])
        .arg(&rec)
        .output()
        .unwrap();
    let s: serde_json::Value = serde_json::from_slice(&seg.stdout).unwrap();
    let kinds: Vec<&str> = s["runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["kind"].as_str().unwrap())
        .collect();
    assert_eq!(kinds.iter().filter(|k| **k == "square_cw").count(), 5);
    assert_eq!(kinds.iter().filter(|k| **k == "back_and_forth").count(), 8);
}

#[test]
fn absurd_geometry_in_config_is_an_error() {
    let dir = common::tempdir();
    let cfg = dir.path().join("c.toml");
    std::fs::write(&cfg, "[robot]\nwheel_diameter_m = 150\n").unwrap();
    let out = common::odocal()
        .args(["calibrate", "--config"])
        .arg(&cfg)
        .arg(common::fixture("demo/session.mcap"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("mm") && err.contains("c.toml"), "{err}");
}

/// `replay --params` drives what diff_drive_controller drives with the file: its
/// wheel_radius and wheel_separation (which carry E_s) times its multipliers, and calibrate's
/// verification does the same. On a session with E_s = 1.01, the lone straight lines (where
/// the distance scale shows) end nearer the truth with the file's geometry than with its
/// multipliers applied to the nominal geometry (what replay did before).
#[test]
fn replay_drives_the_parameter_files_geometry() {
    let dir = common::tempdir();
    let rec = dir.path().join("s.mcap");
    common::odocal()
        .args([
            "simulate",
            "--seed",
            "7",
            "--e-s",
            "1.01",
            "--e-b",
            "1.01",
            "--e-d",
            "0.996",
            "--back-and-forth",
            "6",
            "--straight-runs",
            "4",
            "-o",
        ])
        .arg(&rec)
        .run_ok();
    let yaml = dir.path().join("ddc.yaml");
    let out = common::odocal()
        .args(["calibrate", "--json", "--quiet", "--ros2-control"])
        .arg(&yaml)
        .arg(&rec)
        .run_ok();
    let c: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let e_s = c["scale"]["e_s"].as_f64().unwrap();
    assert!((e_s - 1.01).abs() < 0.002, "{e_s}");
    let w = &c["verification_wheels"];
    assert_eq!(w["e_s_applied"].as_f64(), Some(e_s));
    // The heading column replays the corrected wheels times E_s.
    let h = &c["methods"]["heading"]["params"];
    for k in ["r_left", "r_right", "wheelbase"] {
        let (want, got) = (
            h[k].as_f64().unwrap() * e_s,
            w["heading"][k].as_f64().unwrap(),
        );
        assert!((want - got).abs() < 1e-12, "{k}: {want} {got}");
    }
    // The same multipliers without the file's geometry.
    let text = std::fs::read_to_string(&yaml).unwrap();
    let only_multipliers: String = text
        .lines()
        .filter(|l| !l.contains("wheel_radius:") && !l.contains("wheel_separation:"))
        .map(|l| format!("{l}\n"))
        .collect();
    let yaml_m = dir.path().join("multipliers.yaml");
    std::fs::write(&yaml_m, only_multipliers).unwrap();
    let straight_errors = |params: &std::path::Path| -> (serde_json::Value, Vec<f64>) {
        let out = common::odocal()
            .args(["replay", "--json", "--params"])
            .arg(params)
            .arg(&rec)
            .run_ok();
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let errs = v["runs"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|r| r["kind"] == "straight")
            .map(|r| {
                r["ends"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .find(|e| e["method"] == "params")
                    .and_then(|e| e["error_m"].as_f64())
                    .unwrap()
            })
            .collect();
        (v["params"].clone(), errs)
    };
    let (p, file) = straight_errors(&yaml);
    assert_eq!(p["geometry_from"], serde_json::json!(["file", "file"]));
    let radius = p["wheel_radius_m"].as_f64().unwrap();
    assert!((radius - 0.075 * e_s).abs() < 1e-9, "{radius}");
    let r_left = p["r_left_m"].as_f64().unwrap();
    let l = p["left_wheel_radius_multiplier"].as_f64().unwrap();
    assert!((r_left - l * radius).abs() < 1e-12);
    let (p_m, nominal_geometry) = straight_errors(&yaml_m);
    assert_eq!(
        p_m["geometry_from"],
        serde_json::json!(["config", "config"])
    );
    assert_eq!(file.len(), 4);
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    // E_s = 1.01 over 10 m is 0.10 m along the line; heading noise adds a few cm either way.
    assert!(
        mean(&file) < 0.75 * mean(&nominal_geometry),
        "file geometry {file:?}, multipliers on the nominal geometry {nominal_geometry:?}"
    );
}
