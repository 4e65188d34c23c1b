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
    // Columns of equal length; the demo robot starts at (2, 1) m, heading 0.25 rad in `map`
    // (fixtures/README.md), ground truth σ = 5 mm / 0.2°.
    let n = v["num_poses"].as_u64().unwrap() as usize;
    assert!(n > 1000, "{n} poses");
    let col = |k: &str| -> Vec<f64> {
        v["columns"][k]
            .as_array()
            .unwrap_or_else(|| panic!("no column {k}"))
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let (x, y, yaw) = (col("x_m"), col("y_m"), col("yaw_rad"));
    assert_eq!((x.len(), y.len(), yaw.len()), (n, n, n));
    assert!(
        (x[0] - 2.0).abs() < 0.03 && (y[0] - 1.0).abs() < 0.03,
        "start ({}, {})",
        x[0],
        y[0]
    );
    assert!((yaw[0] - 0.25).abs() < 0.02, "start yaw {}", yaw[0]);
    // A message format for a trajectory-only format is refused, and so is a missing mode.
    let bad = export(
        &["--topic", "/imu", "--format", "tum"],
        &dir.path().join("x.tum"),
    );
    assert_eq!(bad.status.code(), Some(1));
    let usage = export(&["--format", "jsonl"], &dir.path().join("x.jsonl"));
    assert_eq!(usage.status.code(), Some(2));
}

/// The trajectory as CSV (written by odocal itself, no `tables` feature needed) holds the
/// same numbers as its JSON columns, read back by polars in Python.
#[test]
fn trajectory_csv_matches_its_json() {
    let dir = common::tempdir();
    let csv = dir.path().join("nominal.csv");
    let json = dir.path().join("nominal.json");
    for (fmt, out) in [("csv", &csv), ("json", &json)] {
        let o = export(&["--trajectory", "nominal", "--format", fmt], out);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let res = common::run_python(
        "import sys, json\nimport polars as pl\ndf = pl.read_csv(sys.argv[1])\ncols = json.load(open(sys.argv[2]))['columns']\nassert df.columns == ['t_ns', 't_s', 'x_m', 'y_m', 'yaw_rad', 'run', 'leg'], df.columns\nfor k in df.columns:\n    assert df[k].to_list() == cols[k], k\nprint(df.height)",
        &[&csv, &json],
    );
    assert!(res.trim().parse::<usize>().unwrap() > 10_000, "{res}");
}
