//! `--start/--end`: exactly the messages in the window are exported and counted, relative
//! times count from the recording's first message, absolute ones are ns, and chunks outside
//! the window are not read at all (a damaged chunk before the window goes unnoticed, while a
//! read of the whole file reports the loss); `inspect --check` finds that damage, which the
//! summary-only `inspect` cannot.

mod common;

use common::RunOk;
use odocal::sim::{mcap_out::write_mcap_file, simulate, SessionSpec};

fn log_times(jsonl: &std::path::Path) -> Vec<u64> {
    std::fs::read_to_string(jsonl)
        .unwrap()
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            v["log_time_ns"].as_u64().unwrap()
        })
        .collect()
}

#[test]
fn window_exports_counts_and_skips_chunks_outside() {
    let mut spec = SessionSpec::paper();
    spec.protocols.back_and_forth = 2;
    spec.protocols.line_m = 3.0;
    spec.protocols.squares = 0;
    spec.protocols.side_m = 2.0;
    spec.protocols.verification = 0;
    spec.gyro.rate_hz = 200.0;
    let sess = simulate(&spec);
    let dir = common::tempdir();
    let rec = dir.path().join("s.mcap");
    write_mcap_file(&sess, &rec, false).unwrap();

    let all = dir.path().join("all.jsonl");
    common::odocal()
        .args([
            "export", "--quiet", "--topic", "/imu", "--format", "jsonl", "--out",
        ])
        .arg(&all)
        .arg(&rec)
        .run_ok();
    let all = log_times(&all);
    let bytes = std::fs::read(&rec).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let t0 = summary.stats.as_ref().unwrap().message_start_time;

    // Relative window.
    let win = dir.path().join("win.jsonl");
    common::odocal()
        .args(["export", "--quiet", "--topic", "/imu", "--format", "jsonl"])
        .args(["--start", "20", "--end", "40.5", "--out"])
        .arg(&win)
        .arg(&rec)
        .run_ok();
    let (a, b) = (t0 + 20_000_000_000, t0 + 40_500_000_000);
    let want: Vec<u64> = all.iter().copied().filter(|&t| a <= t && t <= b).collect();
    assert!(want.len() > 1000);
    assert_eq!(log_times(&win), want);

    // Absolute window, same messages; inspect counts them.
    let abs = dir.path().join("abs.jsonl");
    common::odocal()
        .args(["export", "--quiet", "--topic", "/imu", "--format", "jsonl"])
        .arg("--start")
        .arg(a.to_string())
        .arg("--end")
        .arg(b.to_string())
        .arg("--out")
        .arg(&abs)
        .arg(&rec)
        .run_ok();
    assert_eq!(log_times(&abs), want);
    let out = common::odocal()
        .args(["inspect", "--json", "--start", "20", "--end", "40.5"])
        .arg(&rec)
        .run_ok();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let imu = v["topics"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["name"] == "/imu")
        .unwrap();
    assert_eq!(imu["count"].as_u64().unwrap() as usize, want.len());

    // Damage the first chunk: a whole read loses data (exit 3); a window after that chunk
    // never reads it (exit 0).
    let mut chunks = summary.chunk_indexes.clone();
    chunks.sort_by_key(|c| c.message_start_time);
    assert!(chunks.len() >= 3, "{} chunks", chunks.len());
    let c = &chunks[0];
    let mut damaged = bytes.clone();
    let mid = (c.chunk_start_offset + c.chunk_length / 2) as usize;
    for b in &mut damaged[mid..mid + 64] {
        *b ^= 0x5a;
    }
    let bad = dir.path().join("bad.mcap");
    std::fs::write(&bad, &damaged).unwrap();
    let out = common::odocal()
        .args([
            "export", "--quiet", "--topic", "/imu", "--format", "jsonl", "--out",
        ])
        .arg(dir.path().join("bad_all.jsonl"))
        .arg(&bad)
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let after = ((c.message_end_time - t0) as f64 * 1e-9 + 0.001).to_string();
    let out = common::odocal()
        .args([
            "export", "--quiet", "--topic", "/imu", "--format", "jsonl", "--start",
        ])
        .arg(&after)
        .arg("--out")
        .arg(dir.path().join("bad_win.jsonl"))
        .arg(&bad)
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    // inspect reads only the summary: the damage passes it; --check reads every chunk and
    // reports the lost time range and topics (exit 3); the intact file checks clean.
    let out = common::odocal().arg("inspect").arg(&bad).output().unwrap();
    assert_eq!(out.status.code(), Some(0));
    let out = common::odocal()
        .args(["inspect", "--check", "--json"])
        .arg(&bad)
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let check = &v["check"];
    assert_eq!(check["ok"], false);
    let lost = check["lost"].as_array().unwrap();
    assert_eq!(lost.len(), 1, "{check}");
    assert_eq!(lost[0]["start_ns"].as_u64(), Some(c.message_start_time));
    assert_eq!(lost[0]["end_ns"].as_u64(), Some(c.message_end_time));
    let mut topics: Vec<String> = summary
        .channels
        .values()
        .filter(|ch| c.message_index_offsets.contains_key(&ch.id))
        .map(|ch| ch.topic.clone())
        .collect();
    topics.sort();
    assert_eq!(lost[0]["topics"], serde_json::json!(topics));
    assert!(!check["count_mismatches"].as_array().unwrap().is_empty());
    let out = common::odocal()
        .args(["inspect", "--check"])
        .arg(&rec)
        .run_ok();
    assert!(String::from_utf8_lossy(&out.stdout).contains("result: intact"));

    // Errors: an empty window and a malformed time.
    let out = common::odocal()
        .args(["export", "--quiet", "--topic", "/imu", "--format", "jsonl"])
        .args(["--start", "60", "--end", "30", "--out"])
        .arg(dir.path().join("x.jsonl"))
        .arg(&rec)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("before it starts"));
    let out = common::odocal()
        .args(["inspect", "--start", "ten"])
        .arg(&rec)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
}

/// Runs (kind, start, end) of a `segment --json` or `calibrate --json` output.
fn runs_of(v: &serde_json::Value) -> Vec<(String, i64, i64)> {
    v["runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            (
                r["kind"].as_str().unwrap().to_string(),
                r["start_ns"].as_i64().unwrap(),
                r["end_ns"].as_i64().unwrap(),
            )
        })
        .collect()
}

/// `segment` and `calibrate` with `--start/--end` (absolute and relative): exactly the runs of
/// the whole recording that lie in the window are found, at the same times, and the
/// calibration uses only those; a window without runs is an error.
#[test]
fn segment_and_calibrate_see_only_the_runs_in_the_window() {
    let mut spec = SessionSpec::paper();
    spec.protocols.back_and_forth = 4;
    spec.protocols.line_m = 3.0;
    spec.protocols.squares = 2;
    spec.protocols.side_m = 2.0;
    spec.protocols.verification = 0;
    let sess = simulate(&spec);
    let dir = common::tempdir();
    let rec = dir.path().join("s.mcap");
    write_mcap_file(&sess, &rec, false).unwrap();
    let json = |args: &[&str]| -> serde_json::Value {
        let out = common::odocal().args(args).arg(&rec).run_ok();
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let full = json(&["segment", "--json", "--quiet"]);
    let runs = runs_of(&full);
    assert!(runs.len() >= 6, "{runs:?}");
    let stops: Vec<(i64, i64)> = full["runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            let s = &r["stop_before"];
            (s[0].as_i64().unwrap(), s[1].as_i64().unwrap())
        })
        .collect();
    let after: Vec<(i64, i64)> = full["runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            let s = &r["stop_after"];
            (s[0].as_i64().unwrap(), s[1].as_i64().unwrap())
        })
        .collect();
    // From the middle of the stop before the second run to the middle of the stop after the
    // last but one.
    let (k, m) = (1, runs.len() - 2);
    let a = (stops[k].0 + stops[k].1) / 2;
    let b = (after[m].0 + after[m].1) / 2;
    let want = &runs[k..=m];
    let (sa, sb) = (a.to_string(), b.to_string());
    let win = json(&["segment", "--json", "--quiet", "--start", &sa, "--end", &sb]);
    let got = runs_of(&win);
    assert_eq!(got.len(), want.len(), "{got:?}\n{want:?}");
    for (g, w) in got.iter().zip(want) {
        assert_eq!(g.0, w.0, "{got:?}\n{want:?}");
        // Same samples, so the same boundaries (one 20 ms encoder period of slack).
        assert!((g.1 - w.1).abs() <= 20_000_000 && (g.2 - w.2).abs() <= 20_000_000);
        assert!(g.1 >= a && g.2 <= b);
    }
    // The same window in seconds from the recording start.
    let t0 = {
        let bytes = std::fs::read(&rec).unwrap();
        let s = mcap::Summary::read(&bytes).unwrap().unwrap();
        s.stats.unwrap().message_start_time as i64
    };
    let rel = |t: i64| format!("{:.3}", (t - t0) as f64 * 1e-9);
    let win_rel = json(&[
        "segment",
        "--json",
        "--quiet",
        "--start",
        &rel(a),
        "--end",
        &rel(b),
    ]);
    assert_eq!(
        runs_of(&win_rel).iter().map(|r| &r.0).collect::<Vec<_>>(),
        want.iter().map(|r| &r.0).collect::<Vec<_>>()
    );

    // calibrate: the report lists the window's runs only, and its estimate is made from them
    // (fewer runs than the whole recording's).
    let cal_full = json(&["calibrate", "--json", "--quiet"]);
    let cal_win = json(&[
        "calibrate",
        "--json",
        "--quiet",
        "--start",
        &sa,
        "--end",
        &sb,
    ]);
    assert_eq!(runs_of(&cal_win).len(), want.len());
    assert_eq!(runs_of(&cal_full).len(), runs.len());
    let used = |v: &serde_json::Value| v["methods"]["heading"]["runs_used"].as_u64();
    let (uf, uw) = (used(&cal_full), used(&cal_win));
    assert!(uf.is_some() && uw.is_some(), "{}", cal_win["methods"]);
    assert!(uw < uf, "{uw:?} {uf:?}");
    let e_b = cal_win["methods"]["heading"]["e_b"].as_f64().unwrap();
    assert!((e_b - spec.factors.e_b).abs() < 0.02, "{e_b}");

    // A window inside one stop holds no run: nothing to calibrate from (exit 1).
    let (s0, s1) = stops[k];
    let out = common::odocal()
        .args(["calibrate", "--quiet", "--start"])
        .arg((s0 + 100_000_000).to_string())
        .arg("--end")
        .arg((s1 - 100_000_000).to_string())
        .arg(&rec)
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
