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
