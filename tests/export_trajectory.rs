//! `export --trajectory` on the demo recording: TUM read back by `evo`, JSON columns, and
//! refusals (no overwrite without --force, a trajectory that cannot exist).

mod common;

fn export(args: &[&str], out: &std::path::Path) -> std::process::Output {
    common::odocal()
        .arg("export")
        .arg(common::fixture("demo/session.mcap"))
        .args(args)
        .arg("--quiet")
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

#[test]
fn heading_trajectory_as_tum_reads_in_evo() {
    let dir = common::tempdir();
    let tum = dir.path().join("heading.tum");
    let out = export(&["--trajectory", "heading", "--format", "tum"], &tum);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines = std::fs::read_to_string(&tum)
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#'))
        .count();
    assert!(lines > 10_000, "{lines} poses");
    let n = common::run_python(
        "import sys\nfrom evo.tools import file_interface\nt = file_interface.read_tum_trajectory_file(sys.argv[1])\nprint(t.num_poses)",
        &[&tum],
    );
    assert_eq!(n.trim().parse::<usize>().unwrap(), lines);
    // Not overwritten without --force.
    let again = export(&["--trajectory", "heading", "--format", "tum"], &tum);
    assert_eq!(again.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&again.stderr).contains("--force"));
}

#[test]
fn ground_truth_json_and_bad_combinations() {
    let dir = common::tempdir();
    let js = dir.path().join("gt.json");
    let out = export(&["--trajectory", "ground-truth", "--format", "json"], &js);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&js).unwrap()).unwrap();
    assert!(
        v.to_string().contains("x_m") || v.to_string().contains("\"x\""),
        "{}",
        &v.to_string()[..200.min(v.to_string().len())]
    );
    // A message format for a trajectory-only format is refused, and so is a missing mode.
    let bad = export(
        &["--topic", "/imu", "--format", "tum"],
        &dir.path().join("x.tum"),
    );
    assert_eq!(bad.status.code(), Some(1));
    let usage = export(&["--format", "jsonl"], &dir.path().join("x.jsonl"));
    assert_eq!(usage.status.code(), Some(2));
}
