//! The IMU's clock against the encoders' (issue 23, item 1): decided once at extraction from
//! the yaw rates, reported in `clock_offsets` beside the ground truth's with its 95 %
//! interval, and corrected (the gyro's stamps moved) when the interval excludes 0 and the
//! offset is at least 1 ms, so every method reads the same corrected rates. Checked on the
//! demo, on simulated sessions with the IMU's stamps shifted by a known offset (through the
//! command line, and the interval's coverage over 200 sessions), and on outdoor drives whose
//! slow steering cannot time it.
//!
//! The simulator's gyro reports the rate averaged over the sample period ending at its stamp,
//! so its effective offset is the stamps' offset plus half a period (5 ms at 100 Hz; the
//! demo's 20 Hz IMU is 25 ms late).

mod common;

use common::{assert_coverage, assert_width, width_ratio, RunOk};
use serde_json::Value;

fn calibrate_json(path: &std::path::Path) -> Value {
    let out = common::odocal()
        .args(["calibrate", "--json", "--quiet"])
        .arg(path)
        .run_ok();
    serde_json::from_slice(&out.stdout).expect("JSON on stdout")
}

/// The `clock_offsets` entry of the gyro.
fn gyro_entry(v: &Value) -> &Value {
    let all = v["clock_offsets"].as_array().expect("clock_offsets");
    let g: Vec<&Value> = all.iter().filter(|o| o["sensor"] == "gyro").collect();
    assert_eq!(g.len(), 1, "{all:?}");
    g[0]
}

fn ci(o: &Value) -> Option<(f64, f64)> {
    let c = o["ci95"].as_array()?;
    Some((c[0].as_f64().unwrap(), c[1].as_f64().unwrap()))
}

#[test]
fn the_demo_reports_its_imu_offset_with_an_interval_and_corrects_it() {
    let demo = common::fixture("demo/session.mcap");
    let v = calibrate_json(&demo);
    let g = gyro_entry(&v);
    let est = g["offset_s"].as_f64().unwrap();
    let (lo, hi) = ci(g).expect("an interval");
    // 20 Hz rates averaged over the period ending at the stamp: 25 ms late.
    assert!(lo <= 0.025 && 0.025 <= hi, "{g}");
    assert!((est - 0.025).abs() < 1e-3 && hi - lo < 2e-3, "{g}");
    assert_eq!(g["applied"], true, "{g}");
    assert_eq!(g["source"], "estimated");
    assert!(g["file"].as_str().unwrap().ends_with("session.mcap"), "{g}");
    // The gyro method no longer estimates its own: what is left of the offset after the
    // correction is below the 1 ms the rule corrects.
    assert!(v["methods"]["gyro"]["residual_check"]
        .get("gyro_clock_offset_s")
        .is_none());
    let notes: Vec<&str> = (v["notes"].as_array().unwrap().iter())
        .filter_map(|n| n.as_str())
        .filter(|n| n.starts_with("gyro clock:"))
        .collect();
    assert_eq!(notes.len(), 1, "{notes:?}");
    assert!(
        notes[0].contains("moved onto the encoders' clock"),
        "{}",
        notes[0]
    );
    let out = common::odocal()
        .args(["calibrate", "--quiet"])
        .arg(&demo)
        .run_ok();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains(&format!("  {}\n", notes[0])), "{text}");
}

/// E_b and E_d of a method in a report.
fn factors(v: &Value, method: &str) -> (f64, f64, [f64; 2]) {
    let m = &v["methods"][method];
    let ci = m["e_b_ci95"].as_array().unwrap();
    (
        m["e_b"].as_f64().unwrap(),
        m["e_d"].as_f64().unwrap(),
        [ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap()],
    )
}

#[test]
fn a_known_imu_offset_is_recovered_and_every_method_reads_corrected_rates() {
    // Sessions of the paper's protocol (6 back-and-forth runs, 5 squares each way, a 100 Hz
    // IMU) with the IMU's stamps shifted by 0, ±20 and ±80 ms: each offset found within
    // 1 ms of the truth (the interval's coverage is the next test's), corrected, and the
    // heading and gyro methods' E_b and E_d those of the same session without the shift.
    let dir = common::tempdir();
    for seed in [1u64, 2] {
        let mut base: Option<Value> = None;
        for off_ms in [0.0, 20.0, -20.0, 80.0, -80.0] {
            let path = dir.path().join(format!("s{seed}_{off_ms}.mcap"));
            common::odocal()
                .args(["simulate", "--force", "--back-and-forth", "6"])
                .args(["--seed", &seed.to_string()])
                .args(["--imu-offset-ms", &off_ms.to_string()])
                .arg("--out")
                .arg(&path)
                .run_ok();
            let v = calibrate_json(&path);
            let g = gyro_entry(&v);
            let truth = off_ms * 1e-3 + 0.005;
            let est = g["offset_s"].as_f64().unwrap();
            let (lo, hi) = ci(g).expect("an interval");
            eprintln!("seed {seed} offset {off_ms} ms: {est:.5} [{lo:.5}, {hi:.5}]");
            assert!((est - truth).abs() < 1e-3, "seed {seed}, {off_ms} ms: {g}");
            assert!(hi - lo < 2e-3, "seed {seed}, {off_ms} ms: {g}");
            assert_eq!(g["applied"], true, "seed {seed}, {off_ms} ms: {g}");
            match &base {
                None => base = Some(v),
                Some(b) => {
                    for method in ["heading", "gyro"] {
                        let (b0, d0, ci0) = factors(b, method);
                        let (b1, d1, _) = factors(&v, method);
                        let tol = 0.02 * (ci0[1] - ci0[0]);
                        assert!(
                            (b1 - b0).abs() < tol && (d1 - d0).abs() < tol,
                            "seed {seed}, {off_ms} ms, {method}: E_b {b1} vs {b0}, E_d {d1} vs {d0}"
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn imu_offset_intervals_cover_at_the_nominal_rate() {
    // 200 short sessions (2 back-and-forth runs, 2 squares each way, one polygon), the IMU at
    // 50, 100 or 200 Hz with its stamps 0, ±20 or ±80 ms off, gyro noise and jitter as the
    // simulator's defaults: the 95 % interval covers the effective offset at the nominal rate
    // (two-sided binomial range) and is as wide as the estimates scatter.
    use odocal::calibrate::gyro_clock::estimate;
    use odocal::sim::{simulate, SessionSpec};
    let trial = |seed: u64| -> (f64, f64, f64) {
        let mut spec = SessionSpec::paper();
        spec.seed = seed;
        spec.protocols.back_and_forth = 2;
        spec.protocols.squares = 2;
        spec.gyro.rate_hz = [50.0, 100.0, 200.0][(seed % 3) as usize];
        spec.gyro.time_offset_s = [-0.08, -0.02, 0.0, 0.02, 0.08][((seed / 3) % 5) as usize];
        let truth = spec.gyro.time_offset_s + 0.5 / spec.gyro.rate_hz;
        let s = simulate(&spec).signals();
        let e = estimate(&s.wheels, s.gyro.as_ref().unwrap(), &spec.belief).unwrap();
        let h = e
            .ci95_s
            .unwrap_or_else(|| panic!("seed {seed}: no interval {e:?}"));
        (e.offset_s, h, truth)
    };
    let seeds: Vec<u64> = (1..=200).collect();
    let (a, b) = seeds.split_at(100);
    let run = |s: &[u64]| s.iter().map(|&k| trial(k)).collect::<Vec<_>>();
    let t: Vec<(f64, f64, f64)> = std::thread::scope(|sc| {
        let h = sc.spawn(|| run(a));
        let mut out = run(b);
        out.extend(h.join().unwrap());
        out
    });
    let hits = t.iter().filter(|(e, h, tr)| (e - tr).abs() <= *h).count() as u64;
    assert_coverage("IMU clock offset", hits, t.len() as u64, 0.95);
    let widths: Vec<f64> = t.iter().map(|(_, h, _)| 2.0 * h).collect();
    let errors: Vec<f64> = t.iter().map(|(e, _, tr)| e - tr).collect();
    let r = width_ratio("IMU clock offset", &widths, &errors, 0.95);
    assert_width("IMU clock offset", r, common::WIDTH_RANGE);
}

#[test]
fn an_outdoor_drive_without_turns_gives_no_interval_and_is_not_applied() {
    // Outdoor driving steers at most 0.1 rad/s: no stretch turns enough to time the IMU
    // (seed 2's optimum lies 20 ms off the truth), so there is no interval and the stamps are
    // used as they are; the indoor drive of the same seed is timed and corrected.
    let dir = common::tempdir();
    for seed in [1u64, 2] {
        for outdoor in [true, false] {
            let path = dir.path().join(format!("d{seed}_{outdoor}.mcap"));
            let mut cmd = common::odocal();
            cmd.args(["simulate", "--force", "--free-drive", "--imu"])
                .args(["--no-reference", "--duration-s", "600", "--seed"])
                .arg(seed.to_string())
                .arg("--out")
                .arg(&path);
            if outdoor {
                cmd.arg("--outdoor");
            }
            cmd.run_ok();
            let v = calibrate_json(&path);
            let g = gyro_entry(&v);
            if outdoor {
                assert!(g["ci95"].is_null(), "seed {seed}: {g}");
                assert_eq!(g["applied"], false, "seed {seed}: {g}");
                let note = v["notes"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .filter_map(|n| n.as_str());
                assert!(
                    note.clone()
                        .any(|n| n.starts_with("gyro clock:") && n.contains("no interval")),
                    "{:?}",
                    note.collect::<Vec<_>>()
                );
            } else {
                let (lo, hi) = ci(g).expect("an interval indoors");
                assert!(lo <= 0.005 && 0.005 <= hi, "seed {seed}: {g}");
                assert_eq!(g["applied"], true, "seed {seed}: {g}");
            }
        }
    }
}
