//! File sinks checked by independent readers: TUM by evo, Parquet/CSV/JSON by Python polars,
//! SVG figures by Python's XML parser; overwrite protection.

mod common;

#[path = "support/demo.rs"]
mod demo;
use demo::synthetic_scene;
use odocal::output::{write_plots, write_trajectory, Trajectory, TrajectoryFormat};

fn nominal() -> Trajectory {
    let s = synthetic_scene(2, 50);
    s.trajectories
        .into_iter()
        .find(|t| t.method == "nominal")
        .unwrap()
}

#[test]
fn tum_is_read_by_evo() {
    let traj = nominal();
    let dir = common::tempdir();
    let path = dir.path().join("nominal.tum");
    write_trajectory(&traj, &path, TrajectoryFormat::Tum, false).unwrap();
    let script = r#"
import json, sys
import numpy as np
from evo.tools import file_interface
t = file_interface.read_tum_trajectory_file(sys.argv[1])
q = t.orientations_quat_wxyz
yaw = 2 * np.arctan2(q[:, 3], q[:, 0])
print(json.dumps({
    "num_poses": int(t.num_poses),
    "t": t.timestamps.tolist(),
    "x": t.positions_xyz[:, 0].tolist(),
    "y": t.positions_xyz[:, 1].tolist(),
    "z": t.positions_xyz[:, 2].tolist(),
    "yaw": yaw.tolist(),
}))
"#;
    let out = common::run_python(script, &[&path]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["num_poses"].as_u64().unwrap() as usize, traj.t_ns.len());
    let col = |k: &str| -> Vec<f64> {
        v[k].as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let (t, x, y, z, yaw) = (col("t"), col("x"), col("y"), col("z"), col("yaw"));
    for i in 0..traj.t_ns.len() {
        // float64 seconds near 1.7e9 resolve ~2.4e-7 s; the file itself has exact ns.
        let want = traj.t_ns[i] as f64 * 1e-9;
        assert!((t[i] - want).abs() <= 5e-7, "t[{i}]: {} vs {want}", t[i]);
        assert!((x[i] - traj.x[i]).abs() < 1e-12);
        assert!((y[i] - traj.y[i]).abs() < 1e-12);
        assert_eq!(z[i], 0.0);
        let d = odocal::model::odometry::wrap_angle(yaw[i] - traj.yaw[i]);
        assert!(d.abs() < 1e-9, "yaw[{i}]");
    }
    // The file's own text is exact to the nanosecond.
    let text = std::fs::read_to_string(&path).unwrap();
    let first = text.lines().find(|l| !l.starts_with('#')).unwrap();
    let stamp = first.split(' ').next().unwrap();
    let (s, ns) = stamp.split_once('.').unwrap();
    assert_eq!(
        s.parse::<i64>().unwrap() * 1_000_000_000 + ns.parse::<i64>().unwrap(),
        traj.t_ns[0]
    );
}

#[test]
fn json_is_read_by_polars() {
    let traj = nominal();
    let dir = common::tempdir();
    let path = dir.path().join("nominal.json");
    write_trajectory(&traj, &path, TrajectoryFormat::Json, false).unwrap();
    let script = r#"
import json, sys
import polars as pl
doc = json.load(open(sys.argv[1]))
df = pl.DataFrame(doc["columns"])
print(json.dumps({"method": doc["method"], "rows": df.height, "columns": df.columns,
                  "t_ns0": int(df["t_ns"][0]), "leg_max": int(df["leg"].max())}))
"#;
    let v: serde_json::Value = serde_json::from_str(&common::run_python(script, &[&path])).unwrap();
    assert_eq!(v["method"], "nominal");
    assert_eq!(v["rows"].as_u64().unwrap() as usize, traj.t_ns.len());
    assert_eq!(
        v["columns"],
        serde_json::json!(["t_ns", "t_s", "x_m", "y_m", "yaw_rad", "run", "leg"])
    );
    assert_eq!(v["t_ns0"].as_i64().unwrap(), traj.t_ns[0]);
    assert_eq!(v["leg_max"], 7);
}

#[cfg(feature = "tables")]
fn read_table_with_polars(path: &std::path::Path, kind: &str) -> serde_json::Value {
    let script = r#"
import json, sys
import polars as pl
df = pl.read_parquet(sys.argv[1]) if sys.argv[2] == "parquet" else pl.read_csv(sys.argv[1])
print(json.dumps({"rows": df.height, "columns": df.columns,
                  "dtypes": [str(d) for d in df.dtypes],
                  "t_ns": df["t_ns"].to_list(), "x_m": df["x_m"].to_list(),
                  "run": df["run"].to_list()}))
"#;
    serde_json::from_str(&common::run_python(script, &[&path, &kind])).unwrap()
}

#[cfg(feature = "tables")]
#[test]
fn parquet_and_csv_are_read_by_polars() {
    let traj = nominal();
    let dir = common::tempdir();
    for (format, name) in [
        (TrajectoryFormat::Parquet, "parquet"),
        (TrajectoryFormat::Csv, "csv"),
    ] {
        let path = dir.path().join(format!("nominal.{name}"));
        write_trajectory(&traj, &path, format, false).unwrap();
        let v = read_table_with_polars(&path, name);
        assert_eq!(
            v["rows"].as_u64().unwrap() as usize,
            traj.t_ns.len(),
            "{name}"
        );
        assert_eq!(
            v["columns"],
            serde_json::json!(["t_ns", "t_s", "x_m", "y_m", "yaw_rad", "run", "leg"]),
            "{name}"
        );
        assert_eq!(
            v["dtypes"],
            serde_json::json!([
                "Int64", "Float64", "Float64", "Float64", "Float64", "Int64", "Int64"
            ]),
            "{name}"
        );
        let t: Vec<i64> = serde_json::from_value(v["t_ns"].clone()).unwrap();
        assert_eq!(t, traj.t_ns, "{name}");
        let x: Vec<f64> = serde_json::from_value(v["x_m"].clone()).unwrap();
        for (a, b) in x.iter().zip(&traj.x) {
            assert!(
                (a - b).abs() <= 1e-12 * b.abs().max(1.0),
                "{name}: {a} vs {b}"
            );
        }
        let run: Vec<i64> = serde_json::from_value(v["run"].clone()).unwrap();
        assert_eq!(run, traj.run, "{name}");
    }
}

#[cfg(not(feature = "tables"))]
#[test]
fn parquet_without_tables_feature_is_a_clear_error() {
    let dir = common::tempdir();
    let path = dir.path().join("n.parquet");
    let e = write_trajectory(&nominal(), &path, TrajectoryFormat::Parquet, false).unwrap_err();
    assert!(e.to_string().contains("--features full"), "{e}");
    assert!(!path.exists());
}

#[test]
fn overwrite_is_refused_without_force() {
    let traj = nominal();
    let dir = common::tempdir();
    let path = dir.path().join("n.tum");
    std::fs::write(&path, "keep me").unwrap();
    let e = write_trajectory(&traj, &path, TrajectoryFormat::Tum, false).unwrap_err();
    let msg = format!("{e:#}");
    assert!(msg.contains("exists; pass --force to overwrite"), "{msg}");
    assert!(msg.contains("n.tum"), "{msg}");
    assert_eq!(std::fs::read_to_string(&path).unwrap(), "keep me");
    write_trajectory(&traj, &path, TrajectoryFormat::Tum, true).unwrap();
    assert!(std::fs::read_to_string(&path).unwrap().lines().count() > 100);

    let scene = synthetic_scene(2, 20);
    let plots = dir.path().join("plots");
    write_plots(&scene, &plots, false).unwrap();
    let e = write_plots(&scene, &plots, false).unwrap_err();
    assert!(format!("{e:#}").contains("--force"));
    write_plots(&scene, &plots, true).unwrap();
    // No temporary files left behind.
    for entry in std::fs::read_dir(&plots).unwrap() {
        let name = entry.unwrap().file_name().to_string_lossy().into_owned();
        assert!(name.ends_with(".svg") && !name.starts_with('.'), "{name}");
    }
}

#[test]
fn plots_are_valid_svg_figures() {
    let scene = synthetic_scene(4, 200);
    let dir = common::tempdir();
    let files = write_plots(&scene, dir.path(), false).unwrap();
    let names: Vec<String> = files
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names,
        [
            "run_00_square_ccw.svg",
            "run_01_square_cw.svg",
            "run_02_square_ccw.svg",
            "run_03_square_cw.svg",
            "segmentation.svg",
            "final_errors.svg",
            "back_and_forth_spread.svg"
        ]
    );
    let script = r#"
import json, sys
import xml.etree.ElementTree as ET
out = {}
for p in sys.argv[1:]:
    root = ET.parse(p).getroot()
    tags = {}
    for el in root.iter():
        t = el.tag.split('}')[-1]
        tags[t] = tags.get(t, 0) + 1
    texts = [el.text or "" for el in root.iter() if el.tag.split('}')[-1] == "text"]
    out[p.split('/')[-1]] = {"root": root.tag.split('}')[-1], "width": root.get("width"),
                             "tags": tags, "texts": texts}
print(json.dumps(out))
"#;
    let args: Vec<&dyn AsRef<std::ffi::OsStr>> = files
        .iter()
        .map(|p| p as &dyn AsRef<std::ffi::OsStr>)
        .collect();
    let v: serde_json::Value = serde_json::from_str(&common::run_python(script, &args)).unwrap();
    for f in &files {
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        let size = std::fs::metadata(f).unwrap().len();
        assert!(size > 5_000 && size < 5_000_000, "{name}: {size} bytes");
        let e = &v[&name];
        assert_eq!(e["root"], "svg", "{name}");
        let texts = e["texts"].as_array().unwrap();
        let has = |s: &str| texts.iter().any(|t| t.as_str().unwrap().contains(s));
        assert!(has("synthetic.mcap"), "{name}: title");
        let tag = |t: &str| e["tags"][t].as_u64().unwrap_or(0);
        if name.starts_with("run_") {
            // Axis labels with units, legend, one polyline per trajectory + ellipse.
            assert!(has("x [m]") && has("y [m]"), "{name}");
            assert!(has("ground_truth") && has("umbmark"), "{name}");
            assert!(tag("polyline") >= 5, "{name}: {}", e["tags"]);
        }
        if name == "final_errors.svg" {
            assert!(has("final position error [mm]") && has("nominal") && has("heading"));
            assert!(tag("circle") >= 12, "{}", e["tags"]);
        }
        if name == "back_and_forth_spread.svg" {
            assert!(has("x error [mm]") && has("θ error [deg]") && has("2σ"));
            assert!(tag("circle") >= 20, "{}", e["tags"]);
        }
    }
    assert!(std::fs::read_to_string(&files[0])
        .unwrap()
        .starts_with("<svg"));
}

#[test]
fn demo_scene_sizes_and_consistency() {
    let s = synthetic_scene(2, 10);
    assert_eq!(s.trajectories.len(), 4);
    for t in &s.trajectories {
        assert_eq!(t.t_ns.len(), 2 * (8 * 10 + demo::STOP_SAMPLES));
        assert_eq!(t.x.len(), t.t_ns.len());
        assert!(t.t_ns.windows(2).all(|w| w[0] < w[1]));
    }
    assert_eq!(s.runs.len(), 2);
    assert_eq!(s.legs.len(), 16);
    let truth_end = s.runs[0].end_truth.unwrap();
    // A closed square returns to its start.
    assert!(truth_end.x.hypot(truth_end.y) < 1e-9);
    let nominal = s.runs[0].ends[0].error_m.unwrap();
    let umbmark = s.runs[0].ends[1].error_m.unwrap();
    assert!(nominal > umbmark && umbmark > 0.0, "{nominal} {umbmark}");
}
