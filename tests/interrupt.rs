//! An interrupted write leaves nothing behind: the binary is stopped (by the debug-build test
//! hook `ODOCAL_TEST_STALL_WRITE`) after it has filled its temporary file and before the
//! rename, then sent SIGTERM or SIGINT; neither the target nor the temporary file remains and
//! the exit code says which signal ended it.

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

fn entries(d: &std::path::Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(d)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// Runs `cmd` until it stalls inside a write, checks that its temporary file exists, sends
/// `signal` and returns the exit code.
fn interrupt(mut cmd: Command, out_dir: &std::path::Path, signal: &str) -> Option<i32> {
    let before = entries(out_dir);
    let mut child = cmd
        .env("ODOCAL_TEST_STALL_WRITE", "1")
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let mut lines = BufReader::new(stderr).lines();
    let mut seen = Vec::new();
    loop {
        match lines.next() {
            Some(Ok(l)) if l.contains("stalling for the test") => break,
            Some(Ok(l)) => seen.push(l),
            _ => panic!("the command ended without reaching the write: {seen:?}"),
        }
    }
    let during = entries(out_dir);
    let temps: Vec<&String> = during.iter().filter(|e| !before.contains(e)).collect();
    assert_eq!(
        temps.len(),
        1,
        "one temporary file while writing: {during:?}"
    );
    assert!(temps[0].ends_with(".tmp"), "{temps:?}");
    let status = Command::new("kill")
        .arg(format!("-{signal}"))
        .arg(child.id().to_string())
        .status()
        .unwrap();
    assert!(status.success());
    let code = child.wait().unwrap().code();
    assert_eq!(entries(out_dir), before, "something was left behind");
    code
}

#[test]
fn sigterm_during_export_and_sigint_during_simulate_leave_nothing() {
    let dir = common::tempdir();
    let rec = common::fixture("demo/session.mcap");
    let out = dir.path().join("imu.jsonl");
    let mut cmd = common::odocal();
    cmd.args([
        "export", "--quiet", "--topic", "/imu", "--format", "jsonl", "--out",
    ])
    .arg(&out)
    .arg(&rec);
    assert_eq!(interrupt(cmd, dir.path(), "TERM"), Some(143));
    assert!(!out.exists());

    let sim = dir.path().join("sim.mcap");
    let mut cmd = common::odocal();
    cmd.args([
        "simulate",
        "--back-and-forth",
        "1",
        "--squares",
        "0",
        "--verification",
        "0",
        "--out",
    ])
    .arg(&sim);
    assert_eq!(interrupt(cmd, dir.path(), "INT"), Some(130));
    assert!(!sim.exists());

    // Without the hook the same export completes and leaves only its target.
    common::odocal()
        .args([
            "export", "--quiet", "--topic", "/imu", "--format", "jsonl", "--out",
        ])
        .arg(&out)
        .arg(&rec)
        .output()
        .unwrap();
    assert_eq!(entries(dir.path()), vec!["imu.jsonl"]);
}
