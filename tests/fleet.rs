//! The fleet path (docs/fleet.md): results table, simulated fleets, history and its change
//! test. End to end over a small simulated fleet (12 short recordings of 3 robots, one E_d
//! step halfway, plus two bad recordings); the change test's false-alarm rate and power on
//! many fleets simulated from the interval model (per-recording estimates drawn with the
//! standard errors their intervals state).

mod common;
use common::{binomial_range, odocal, tempdir, RunOk, COVERAGE_ALPHA};
use odocal::fleet::changepoint::Test;
use odocal::fleet::history::{self, MethodChoice, Options};
use odocal::fleet::results::{self, Kind, Row, COLUMNS, STATUS_OK};
use odocal::fleet::time;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use std::path::Path;

#[test]
fn the_results_schema_is_documented_in_order() {
    let doc = std::fs::read_to_string(common::root().join("docs/fleet.md")).unwrap();
    let schema = doc
        .split("### Schema")
        .nth(1)
        .expect("docs/fleet.md has a Schema section");
    let documented: Vec<(String, String)> = schema
        .lines()
        .filter(|l| l.starts_with("| `"))
        .map(|l| {
            let cells: Vec<&str> = l.split('|').map(str::trim).collect();
            (cells[1].trim_matches('`').to_string(), cells[2].to_string())
        })
        .collect();
    let actual: Vec<(String, String)> = COLUMNS
        .iter()
        .map(|c| (c.name.to_string(), c.kind.as_str().to_string()))
        .collect();
    assert_eq!(
        documented, actual,
        "docs/fleet.md's schema table against COLUMNS"
    );
    assert!(COLUMNS.iter().any(|c| c.kind == Kind::Bool));
}

fn read_rows(p: &Path) -> Vec<Row> {
    results::read(p).unwrap()
}

/// 3 robots × 4 days, r1's E_d stepped by +0.003 (0.3 %) from day 3; among them a file that
/// is not a recording, one cut after its first 4 kB (damaged) and a standstill (nothing
/// estimable).
#[test]
fn a_fleet_with_one_e_d_step_flags_that_change_and_nothing_else() {
    let dir = tempdir();
    let fleet = dir.path().join("fleet");
    odocal()
        .args([
            "simulate", "--fleet", "3", "--days", "4", "--seed", "11", "--out",
        ])
        .arg(&fleet)
        .args(["--change", "r1:3:E_d:+0.003"])
        .run_ok();
    let truth: serde_json::Value =
        serde_json::from_slice(&std::fs::read(fleet.join("fleet_truth.json")).unwrap()).unwrap();
    assert_eq!(truth["changes"][0]["date"], "2026-11-03");
    std::fs::write(fleet.join("r0/2026-11-05.mcap"), b"not a recording\n").unwrap();
    let whole = std::fs::read(fleet.join("r1/2026-11-04.mcap")).unwrap();
    std::fs::write(fleet.join("r1/2026-11-05.mcap"), &whole[..4096]).unwrap();
    odocal()
        .args([
            "simulate",
            "--back-and-forth",
            "0",
            "--squares",
            "0",
            "--verification",
            "0",
        ])
        .args(["--standstill-s", "10", "--out"])
        .arg(fleet.join("r2/2026-11-05.mcap"))
        .run_ok();
    let mut recs: Vec<_> = ["r0", "r1", "r2"]
        .iter()
        .flat_map(|r| {
            std::fs::read_dir(fleet.join(r))
                .unwrap()
                .map(|e| e.unwrap().path())
        })
        .collect();
    recs.sort();
    assert_eq!(recs.len(), 15);
    let table = dir.path().join("results.csv");
    let calibrate = |recs: &[std::path::PathBuf]| {
        odocal()
            .args(["calibrate", "--each", "--quiet", "--results"])
            .arg(&table)
            .args(["--robot-id-from", "{robot}/{date}.mcap"])
            .args(recs)
            .output()
            .unwrap()
    };
    let out = calibrate(&recs);
    let stderr = String::from_utf8_lossy(&out.stderr);
    // Finished, with two recordings lost: exit 3, and the run went past them.
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    assert!(
        stderr.contains("15 row(s) added") && stderr.contains("3 of 15"),
        "{stderr}"
    );
    let rows = read_rows(&table);
    assert_eq!(rows.len(), 15);
    let bad: Vec<&Row> = rows.iter().filter(|r| r.status != STATUS_OK).collect();
    assert_eq!(bad.len(), 3, "{bad:#?}");
    let junk = rows
        .iter()
        .find(|r| r.path.ends_with("r0/2026-11-05.mcap"))
        .unwrap();
    assert_eq!(
        (junk.status.as_str(), junk.codes()),
        ("failed", vec!["recording-unreadable"])
    );
    assert!(junk.error.contains("r0/2026-11-05.mcap"), "{}", junk.error);
    let cut = rows
        .iter()
        .find(|r| r.path.ends_with("r2/2026-11-05.mcap"))
        .unwrap();
    assert_eq!(cut.status, "nothing-estimated", "{cut:#?}");
    assert!(cut.codes().contains(&"nothing-estimated") && cut.codes().len() > 1);
    for r in rows.iter().filter(|r| r.status == STATUS_OK) {
        assert!(
            r.heading_e_d.is_some() && r.e_s.is_some() && r.k_r.is_some(),
            "{r:#?}"
        );
        assert_eq!(r.date, r.path.rsplit('/').next().unwrap()[..10]);
        assert_eq!(time::date(r.start_ns.unwrap()), r.date);
        assert!(r.key.ends_with(&r.path) && r.key.starts_with(&r.content_sha256[..16]));
    }
    // The same recording given as bytes (what a Ray task gets) gives the same row.
    let one = rows
        .iter()
        .find(|r| r.path.ends_with("r1/2026-11-02.mcap"))
        .unwrap();
    let opts = results::RowOptions {
        robot_id_from: Some(odocal::fleet::pattern::Pattern::parse("{robot}/{date}.mcap").unwrap()),
        seed: 1,
        ..Default::default()
    };
    let cfg = odocal::calibrate::config::Config::default();
    let data = std::fs::read(&one.path).unwrap();
    assert_eq!(
        &results::calibrate_bytes(&data, &one.path, &cfg, &opts),
        one
    );
    // Idempotent: r0 again replaces its rows, byte for byte the same table.
    let before = std::fs::read(&table).unwrap();
    let r0: Vec<_> = recs
        .iter()
        .filter(|p| p.to_string_lossy().contains("/r0/"))
        .cloned()
        .collect();
    let out = calibrate(&r0);
    assert!(String::from_utf8_lossy(&out.stderr).contains("0 row(s) added, 5 replaced, 10 kept"));
    assert_eq!(std::fs::read(&table).unwrap(), before);

    let plots = dir.path().join("plots");
    let out = odocal()
        .arg("history")
        .arg(&table)
        .arg("--json")
        .arg("--plot")
        .arg(&plots)
        .run_ok();
    let h: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let robots = h["robots"].as_array().unwrap();
    let ids: Vec<&str> = robots.iter().map(|r| r["id"].as_str().unwrap()).collect();
    assert_eq!(ids, ["r0", "r1", "r2"]);
    for r in robots {
        let changes = r["changes"].as_array().unwrap();
        if r["id"] != "r1" {
            assert!(changes.is_empty(), "false alarm: {r:#}");
            assert_eq!(r["failures"].as_array().unwrap().len(), 1);
            continue;
        }
        assert_eq!(r["failures"].as_array().unwrap().len(), 1);
        assert_eq!(changes.len(), 1, "{changes:#?}");
        let c = &changes[0];
        assert_eq!(c["parameter"], "E_d");
        assert!(
            c["t_from"].as_str().unwrap().starts_with("2026-11-02"),
            "{c}"
        );
        assert!(c["t_to"].as_str().unwrap().starts_with("2026-11-03"), "{c}");
        let step = c["after"].as_f64().unwrap() - c["before"].as_f64().unwrap();
        let sds: Vec<f64> = r["parameters"]["E_d"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| {
                history::sd_of([
                    e["ci95"][0].as_f64().unwrap(),
                    e["ci95"][1].as_f64().unwrap(),
                ])
            })
            .collect();
        eprintln!(
            "r1: E_d step {step:.5} (true 0.003), z {}, per-recording E_d sd {sds:?}",
            c["statistic"]
        );
        assert!((step - 0.003).abs() < 0.0008, "step {step}");
        let true_before = truth["robots"][1]["days"][0]["E_d"].as_f64().unwrap();
        assert!((c["before"].as_f64().unwrap() - true_before).abs() < 0.0008);
    }
    for r in ["r0", "r1", "r2"] {
        let svg = std::fs::read_to_string(plots.join(format!("history_{r}.svg"))).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("E_d"));
    }
    // The text report, as the issue words it.
    let text = odocal().arg("history").arg(&table).run_ok();
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(
        text.contains("robot r1: E_d ")
            && text.contains(" between 2026-11-02 and 2026-11-03 (z = "),
        "{text}"
    );
}

/// A row with each parameter's estimate and its 95 % interval from a standard error (of
/// ln k for k).
fn model_row(robot: usize, day: usize, values: [f64; 4], sds: [f64; 4]) -> Row {
    let ci = |i: usize| {
        let h = 1.959_963_984_540_054 * sds[i];
        (Some(values[i]), Some(values[i] - h), Some(values[i] + h))
    };
    let mut r = Row {
        key: format!("r{robot}/{day}"),
        robot_id: format!("r{robot}"),
        status: STATUS_OK.into(),
        start_ns: Some(time::parse_date("2026-11-01").unwrap() + day as i64 * time::DAY_NS),
        ..Row::default()
    };
    (r.heading_e_b, r.heading_e_b_lo, r.heading_e_b_hi) = ci(0);
    (r.heading_e_d, r.heading_e_d_lo, r.heading_e_d_hi) = ci(1);
    (r.e_s, r.e_s_lo, r.e_s_hi) = ci(2);
    // k on the log scale (history's model): sds[3] is ln k's.
    let f = (1.959_963_984_540_054 * sds[3]).exp();
    (r.k_r, r.k_r_lo, r.k_r_hi) = (Some(values[3]), Some(values[3] / f), Some(values[3] * f));
    (r.k_l, r.k_l_lo, r.k_l_hi) = (r.k_r, r.k_r_lo, r.k_r_hi);
    r
}

/// Typical standard errors of one short simulated session (E_b, E_d, E_s, ln k), as the
/// end-to-end fleet measures them; each recording's is this times a factor in [0.6, 1.6].
const SD: [f64; 4] = [3.5e-4, 1.9e-4, 5.0e-5, 0.24];

/// Fleets from the interval model: `robots` robots × `days` recordings, each estimate the
/// robot's value plus its standard error times N(0, 1); `step` is added to robot 0's E_d
/// from day `days / 2` on. Returns the history.
fn model_fleet(
    seed: u64,
    robots: usize,
    days: usize,
    step: f64,
    sd_scale: f64,
    alpha: f64,
) -> history::History {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let mut n = || -> f64 { StandardNormal.sample(&mut rng) };
    let mut rows = Vec::new();
    for r in 0..robots {
        let base = [
            0.98 + 0.005 * n(),
            0.992 + 0.002 * n(),
            1.0 + 0.002 * n(),
            1.7e-6,
        ];
        for d in 0..days {
            let f = 0.6 + (n().abs() * 0.5).min(1.0);
            let sds = SD.map(|s| s * f * sd_scale);
            let mut v = [0.0; 4];
            for i in 0..3 {
                v[i] = base[i] + sds[i] * n();
            }
            v[3] = base[3] * (sds[3] * n()).exp();
            if r == 0 && d >= days / 2 {
                v[1] += step;
            }
            rows.push(model_row(r, d, v, sds));
        }
    }
    let o = Options {
        method: MethodChoice::Heading,
        test: Test {
            alpha,
            seed: seed ^ 0x5eed,
            ..Test::default()
        },
    };
    history::build(&rows, &o)
}

/// 60 change-free fleets of 3 robots × 12 days = 720 series (4 parameters): the share of
/// series flagged is α, within the two-sided binomial range, at α = 5 % and 1 %.
#[test]
fn change_free_fleets_are_flagged_at_the_stated_false_alarm_rate() {
    for alpha in [0.05, 0.01] {
        let mut flagged = 0u64;
        let mut series = 0u64;
        for seed in 0..60 {
            let h = model_fleet(1000 + seed, 3, 12, 0.0, 1.0, alpha);
            for r in &h.robots {
                for (p, _) in &r.parameters {
                    series += 1;
                    flagged += u64::from(r.changes.iter().any(|c| c.parameter == *p));
                }
            }
        }
        let (lo, hi) = binomial_range(series, alpha, COVERAGE_ALPHA);
        eprintln!(
            "alpha {alpha}: {flagged}/{series} change-free series flagged (accepted {lo}..={hi})"
        );
        assert!(
            (lo..=hi).contains(&flagged),
            "false alarms {flagged}/{series} at alpha {alpha}, accepted {lo}..={hi}"
        );
    }
}

/// Power at a 0.3 % E_d step halfway through 12 days: with the standard errors of a short
/// session every fleet flags it, between the right days. (The power with intervals 10× wider,
/// a much noisier or shorter session, is printed for docs/fleet.md.)
#[test]
fn a_0_3_percent_e_d_step_is_detected_between_the_right_days() {
    for scale in [1.0, 10.0] {
        let (mut hits, mut placed, n) = (0, 0, 50);
        for seed in 0..n {
            let h = model_fleet(5000 + seed, 1, 12, 0.003, scale, 0.01);
            let c: Vec<_> = h.robots[0]
                .changes
                .iter()
                .filter(|c| c.parameter == "E_d")
                .collect();
            if !c.is_empty() {
                hits += 1;
                let day = |t: i64| (t - time::parse_date("2026-11-01").unwrap()) / time::DAY_NS;
                placed += usize::from(
                    c.iter()
                        .any(|c| day(c.t_from_ns) == 5 && day(c.t_to_ns) == 6),
                );
            }
        }
        let power = hits as f64 / n as f64;
        eprintln!("0.3 % E_d step, E_d sd {:.1e} per recording: power {power:.2} ({hits}/{n}), placed right {placed}/{hits}", SD[1] * scale);
        if scale == 1.0 {
            assert!(power >= 0.99, "power {power} at the short session's E_d sd");
            assert_eq!(placed, hits);
        }
    }
}

/// What the user had is never replaced: a file that is not a results table, and a Parquet
/// FILE (without --features full) or another extension, stop the command before anything is calibrated; --results needs
/// --each.
#[test]
fn results_refuse_foreign_files_parquet_and_pooling_before_any_work() {
    let dir = tempdir();
    let rec = dir.path().join("r0.mcap");
    std::fs::write(&rec, b"never read\n").unwrap();
    let mine = dir.path().join("mine.csv");
    std::fs::write(&mine, "name,score\nada,3\n").unwrap();
    let run = |args: &[&std::ffi::OsStr]| {
        let out = odocal()
            .arg("calibrate")
            .args(args)
            .arg(&rec)
            .output()
            .unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).to_string(),
        )
    };
    let (code, err) = run(&["--each".as_ref(), "--results".as_ref(), mine.as_os_str()]);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("not an odocal results table") && err.contains("left as it is"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_to_string(&mine).unwrap(),
        "name,score\nada,3\n"
    );
    let pq = dir.path().join("t.parquet");
    if !cfg!(feature = "tables") {
        // The core build refuses Parquet tables before any work, naming the complete build.
        let (code, err) = run(&["--each".as_ref(), "--results".as_ref(), pq.as_os_str()]);
        assert_eq!(code, Some(1));
        assert!(
            err.contains("--features full") && err.contains(".csv") && !pq.exists(),
            "{err}"
        );
        let h = odocal().arg("history").arg(&pq).output().unwrap();
        let err = String::from_utf8_lossy(&h.stderr);
        assert_eq!(h.status.code(), Some(1));
        assert!(err.contains("--features full"), "{err}");
    }
    let other = dir.path().join("t.json");
    let (code, err) = run(&["--each".as_ref(), "--results".as_ref(), other.as_os_str()]);
    assert_eq!(code, Some(1));
    assert!(err.contains(".csv or .parquet") && !other.exists(), "{err}");
    let csv = dir.path().join("t.csv");
    let (code, err) = run(&["--results".as_ref(), csv.as_os_str()]);
    assert_eq!(code, Some(1));
    assert!(err.contains("add --each") && !csv.exists(), "{err}");
    let (code, err) = run(&[
        "--each".as_ref(),
        "--results".as_ref(),
        csv.as_os_str(),
        "--robot-id-from".as_ref(),
        "{robot}/{date}.mcap".as_ref(),
    ]);
    assert_eq!(code, Some(1));
    assert!(
        err.contains("does not match --robot-id-from") && !csv.exists(),
        "{err}"
    );
}

/// `--results T.parquet` (the complete tool): the same rows as `--results T.csv` from the same
/// recordings, a failure among them; pyarrow reads the file with the documented column types
/// and the same values; `history` reads both (and a directory of Parquet tables) alike.
#[cfg(feature = "tables")]
#[test]
fn parquet_results_are_the_csv_rows_and_pyarrow_reads_them() {
    let dir = tempdir();
    let fleet = dir.path().join("fleet");
    odocal()
        .args([
            "simulate", "--fleet", "2", "--days", "2", "--seed", "5", "--out",
        ])
        .arg(&fleet)
        .run_ok();
    std::fs::write(fleet.join("r1/2026-11-03.mcap"), b"not a recording\n").unwrap();
    let mut recs: Vec<_> = ["r0", "r1"]
        .iter()
        .flat_map(|r| {
            std::fs::read_dir(fleet.join(r))
                .unwrap()
                .map(|e| e.unwrap().path())
        })
        .collect();
    recs.sort();
    assert_eq!(recs.len(), 5);
    let write = |table: &Path, recs: &[std::path::PathBuf]| {
        let out = odocal()
            .args(["calibrate", "--each", "--quiet", "--results"])
            .arg(table)
            .args(["--robot-id-from", "{robot}/{date}.mcap"])
            .args(recs)
            .output()
            .unwrap();
        // 3: finished, with a recording that gave no row of estimates (the junk file).
        let want = if recs.iter().any(|p| p.ends_with("r1/2026-11-03.mcap")) {
            3
        } else {
            0
        };
        let err = String::from_utf8_lossy(&out.stderr).to_string();
        assert_eq!(out.status.code(), Some(want), "{err}");
        err
    };
    let csv = dir.path().join("t.csv");
    let pq = dir.path().join("t.parquet");
    write(&csv, &recs);
    write(&pq, &recs[..3]);
    let err = write(&pq, &recs[2..]);
    assert!(err.contains("2 row(s) added, 1 replaced, 2 kept"), "{err}");
    let (from_csv, from_pq) = (read_rows(&csv), read_rows(&pq));
    assert_eq!(from_csv.len(), 5);
    assert_eq!(from_pq, from_csv);
    assert_eq!(
        from_pq.iter().filter(|r| r.status == "failed").count(),
        1,
        "{from_pq:#?}"
    );

    // pyarrow: the schema's names and types, and every cell equal to the CSV's.
    let script = r#"
import json, sys
import pyarrow.parquet as pq
t = pq.read_table(sys.argv[1])
print(json.dumps({"schema": [[f.name, str(f.type)] for f in t.schema], "rows": t.to_pylist()}))
"#;
    let got: serde_json::Value = serde_json::from_str(&common::run_python(script, &[&pq])).unwrap();
    let names = |k: Kind| match k {
        Kind::Str => "string",
        Kind::Int => "int64",
        Kind::Float => "double",
        Kind::Bool => "bool",
    };
    let want_schema: Vec<serde_json::Value> = COLUMNS
        .iter()
        .map(|c| serde_json::json!([c.name, names(c.kind)]))
        .collect();
    assert_eq!(got["schema"].as_array().unwrap(), &want_schema);
    let py_rows: Vec<Row> = serde_json::from_value(got["rows"].clone()).unwrap();
    assert_eq!(py_rows, from_csv);

    // history: the same document from either table, and from a directory holding the Parquet
    // table (a dataset).
    let history = |p: &Path| {
        let out = odocal().arg("history").arg(p).arg("--json").run_ok();
        serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap()
    };
    let ds = dir.path().join("dataset/r0");
    std::fs::create_dir_all(&ds).unwrap();
    std::fs::copy(&pq, ds.join("all.parquet")).unwrap();
    let h = history(&csv);
    assert_eq!(h["robots"].as_array().unwrap().len(), 2);
    assert_eq!(history(&pq), h);
    assert_eq!(history(&dir.path().join("dataset")), h);
    // A Parquet file that is not a results table is refused and left alone.
    let foreign = dir.path().join("foreign.parquet");
    common::run_python(
        "import sys, pyarrow as pa, pyarrow.parquet as pq; pq.write_table(pa.table({'a': [1]}), sys.argv[1])",
        &[&foreign],
    );
    let before = std::fs::read(&foreign).unwrap();
    let out = odocal()
        .args(["calibrate", "--each", "--results"])
        .arg(&foreign)
        .arg(&recs[0])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("not an odocal results table") && err.contains("unknown: [a]"),
        "{err}"
    );
    assert_eq!(std::fs::read(&foreign).unwrap(), before);
}

/// What an IMU-only fleet is simulated with, and the step injected into one robot's E_d.
struct ImuFleet {
    seed: u64,
    robots: usize,
    days: usize,
    /// The centre's E_b, E_d and the gyro's noise density.
    centre: [&'static str; 3],
    /// (robot, day, step).
    step: (usize, usize, f64),
}

/// An IMU-only fleet end to end: `simulate --fleet --free-drive --imu --no-reference`,
/// `calibrate --each --results`, `history --method gyro`: the stepped robot's E_d change is
/// flagged between the right days with about the true size, and no other series of any
/// robot is; every row records the gyro method and its basis, and no heading estimate.
fn imu_only_fleet_flags_the_step(f: &ImuFleet) {
    let dir = tempdir();
    let fleet = dir.path().join("fleet");
    let (robots, days) = (f.robots.to_string(), f.days.to_string());
    let change = format!("r{}:{}:E_d:{:+}", f.step.0, f.step.1, f.step.2);
    odocal()
        .args([
            "simulate",
            "--fleet",
            &robots,
            "--days",
            &days,
            "--free-drive",
        ])
        .args(["--imu", "--no-reference", "--duration-s", "400"])
        .args(["--seed", &f.seed.to_string(), "--change", &change])
        .args([
            "--e-b",
            f.centre[0],
            "--e-d",
            f.centre[1],
            "--gyro-noise",
            f.centre[2],
        ])
        .arg("--out")
        .arg(&fleet)
        .run_ok();
    let truth: serde_json::Value =
        serde_json::from_slice(&std::fs::read(fleet.join("fleet_truth.json")).unwrap()).unwrap();
    assert_eq!(truth["recordings"], "free_drive");
    let mut recs: Vec<_> = (0..f.robots)
        .flat_map(|r| {
            std::fs::read_dir(fleet.join(format!("r{r}")))
                .unwrap()
                .map(|e| e.unwrap().path())
        })
        .collect();
    recs.sort();
    let table = dir.path().join("results.csv");
    odocal()
        .args(["calibrate", "--each", "--quiet", "--results"])
        .arg(&table)
        .args(["--robot-id-from", "{robot}/{date}.mcap"])
        .args(&recs)
        .run_ok();
    let rows = read_rows(&table);
    assert_eq!(rows.len(), f.robots * f.days);
    for r in &rows {
        let day = truth["robots"][&r.robot_id[1..].parse::<usize>().unwrap()]["days"]
            .as_array()
            .unwrap()
            .iter()
            .find(|d| r.path.ends_with(d["path"].as_str().unwrap()))
            .unwrap();
        let (e_d, lo, hi) = (
            r.gyro_e_d.unwrap(),
            r.gyro_e_d_lo.unwrap(),
            r.gyro_e_d_hi.unwrap(),
        );
        let sd = history::sd_of([lo, hi]);
        let err = e_d - day["E_d"].as_f64().unwrap();
        // Every row, those whose residuals the gyro method says do not follow their model
        // (`gyro-residuals-unexplained`) too: with 3× the gyro noise, seed 71's r2 day 5 was
        // 6 sd off (a bias of 3.2e-3 rad/s against a true 1e-4) before the bias estimate was
        // made robust; it is now 1.7 sd (issue 23).
        assert!(
            err.abs() < 5.0 * sd,
            "{}: E_d off by {err:.5}, sd {sd:.5} ({:.1} sd; {})",
            r.path,
            err / sd,
            r.codes().join(", ")
        );
        assert_eq!(
            (
                r.status.as_str(),
                r.parameters_method.as_str(),
                r.gyro_basis.as_str()
            ),
            ("ok", "gyro", "data"),
            "{r:#?}"
        );
        assert!(r.heading_e_d.is_none() && r.heading_basis.is_empty() && r.e_s.is_none());
        assert_eq!(r.gyro_e_s_assumed, Some(1.0));
    }
    let out = odocal()
        .args(["history", "--method", "gyro", "--json"])
        .arg(&table)
        .run_ok();
    let h: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(h["method"], "gyro");
    for (i, r) in h["robots"].as_array().unwrap().iter().enumerate() {
        let changes = r["changes"].as_array().unwrap();
        let e_d = r["parameters"]["E_d"].as_array().unwrap();
        assert_eq!(e_d.len(), f.days);
        if i != f.step.0 {
            assert!(changes.is_empty(), "false alarm on r{i}: {changes:#?}");
            continue;
        }
        assert_eq!(changes.len(), 1, "{changes:#?}");
        let c = &changes[0];
        let date = |d: usize| format!("2026-11-{d:02}");
        assert_eq!(c["parameter"], "E_d");
        assert!(
            c["t_from"]
                .as_str()
                .unwrap()
                .starts_with(&date(f.step.1 - 1)),
            "{c}"
        );
        assert!(
            c["t_to"].as_str().unwrap().starts_with(&date(f.step.1)),
            "{c}"
        );
        let step = c["after"].as_f64().unwrap() - c["before"].as_f64().unwrap();
        // The weighted means' difference has sd √(1/W_A + 1/W_B) = step / z.
        let sd = step.abs() / c["statistic"].as_f64().unwrap().abs();
        eprintln!(
            "r{i}: E_d step {step:.5} (true {}), z {}",
            f.step.2, c["statistic"]
        );
        assert!((step - f.step.2).abs() < 4.0 * sd, "step {step}, sd {sd}");
    }
    // The heading method has nothing to follow in these rows.
    let out = odocal().args(["history", "--json"]).arg(&table).run_ok();
    let h: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(h["robots"][0]["parameters"]["E_d"]
        .as_array()
        .unwrap()
        .is_empty());
}

#[test]
fn an_imu_only_fleet_flags_the_e_d_step_of_one_robot_with_history_method_gyro() {
    imu_only_fleet_flags_the_step(&ImuFleet {
        seed: 23,
        robots: 3,
        days: 6,
        centre: ["0.98", "0.992", "0.0003"],
        step: (1, 4, 0.004),
    });
}

/// Another fleet: wheels off the other way, a noisier gyro (3×), a smaller negative step on
/// the last of four robots.
#[test]
fn an_imu_only_fleet_flags_a_negative_step_with_a_noisier_gyro() {
    imu_only_fleet_flags_the_step(&ImuFleet {
        seed: 71,
        robots: 4,
        days: 7,
        centre: ["1.015", "1.006", "0.0009"],
        step: (3, 4, -0.003),
    });
}
