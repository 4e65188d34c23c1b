//! The Rerun sink: a synthetic scene saved as `.rrd` and read back with the Python
//! `rerun-sdk` of the same version (`rerun.experimental.RrdReader`).
#![cfg(feature = "viz")]

mod common;

#[path = "support/demo.rs"]
mod demo;
use demo::synthetic_scene;
use odocal::output::{log_scene, RerunTarget};
use serde_json::Value;
use std::collections::BTreeMap;

/// Summarises every chunk of the first recording: per entity the rows (temporal and
/// static), timelines, component columns, the number of line-strip points and the
/// `ros_time` range; plus the store kinds in the file.
const READER: &str = r#"
import json, sys
import pyarrow as pa
import pyarrow.compute as pc
from rerun.experimental import RrdReader
r = RrdReader(sys.argv[1])
out = {"recordings": len(r.recordings()), "blueprints": len(r.blueprints()), "entities": {}}
for c in r.stream().to_chunks():
    e = out["entities"].setdefault(c.entity_path, {
        "rows": 0, "static_rows": 0, "timelines": [], "columns": [], "strip_points": 0,
        "t_min": None, "t_max": None, "labels": [], "positions": [], "show_labels": []})
    e["static_rows" if c.is_static else "rows"] += c.num_rows
    for t in c.timeline_names:
        if t not in e["timelines"]:
            e["timelines"].append(t)
    rb = c.to_record_batch()
    for name in rb.schema.names:
        if name not in e["columns"]:
            e["columns"].append(name)
        col = rb.column(name)
        if name == "ros_time":
            ts = col.cast(pa.int64())
            lo, hi = pc.min(ts).as_py(), pc.max(ts).as_py()
            e["t_min"] = lo if e["t_min"] is None else min(lo, e["t_min"])
            e["t_max"] = hi if e["t_max"] is None else max(hi, e["t_max"])
        if name.endswith(":strips"):
            # list<list<fixed_size_list<float>[3]>> per row
            strips = pc.list_flatten(col)
            e["strip_points"] += len(pc.list_flatten(strips))
        if name.endswith(":labels"):
            e["labels"] += [s for row in col.to_pylist() if row for s in row]
        if name == "Points3D:positions":
            e["positions"] += [p for row in col.to_pylist() if row for p in row]
        if name.endswith(":show_labels"):
            e["show_labels"] += [s for row in col.to_pylist() if row for s in row]
print(json.dumps(out))
"#;

fn read(path: &std::path::Path) -> Value {
    serde_json::from_str(&common::run_python(READER, &[&path])).unwrap()
}

fn entity<'a>(v: &'a Value, path: &str) -> &'a Value {
    let e = &v["entities"][path];
    assert!(
        !e.is_null(),
        "missing entity {path}; have {:?}",
        v["entities"]
            .as_object()
            .unwrap()
            .keys()
            .collect::<Vec<_>>()
    );
    e
}

fn rows(e: &Value) -> u64 {
    e["rows"].as_u64().unwrap()
}

#[test]
fn rrd_round_trip_has_entities_timeline_and_points() {
    let scene = synthetic_scene(2, 25);
    let dir = common::tempdir();
    let path = dir.path().join("scene.rrd");
    log_scene(&scene, &RerunTarget::Save(path.clone()), false).unwrap();
    let v = read(&path);
    assert_eq!(v["recordings"], 1);
    assert_eq!(v["blueprints"], 1, "the blueprint is stored in the file");

    let n_poses = scene.trajectories[0].t_ns.len() as u64;
    for t in &scene.trajectories {
        let base = format!("/map/{}", t.method);
        let path_e = entity(&v, &format!("{base}/path"));
        assert_eq!(path_e["strip_points"].as_u64().unwrap(), n_poses, "{base}");
        assert_eq!(path_e["static_rows"], 1);
        let pose = entity(&v, &format!("{base}/pose"));
        assert_eq!(rows(pose), n_poses, "{base}/pose");
        assert_eq!(pose["timelines"], serde_json::json!(["ros_time"]));
        assert_eq!(pose["t_min"].as_i64().unwrap(), t.t_ns[0]);
        assert_eq!(pose["t_max"].as_i64().unwrap(), *t.t_ns.last().unwrap());
        let cols = pose["columns"].as_array().unwrap();
        assert!(cols.iter().any(|c| c == "Arrows3D:origins"), "{cols:?}");
        assert!(cols.iter().any(|c| c == "Arrows3D:vectors"), "{cols:?}");
    }
    // Legs of the ground truth, coloured by kind: every pose inside a leg.
    let legs = entity(&v, "/map/legs");
    let in_legs = scene.trajectories[0]
        .leg
        .iter()
        .filter(|&&l| l >= 0)
        .count() as u64;
    assert_eq!(legs["strip_points"].as_u64().unwrap(), in_legs);

    for run in &scene.runs {
        let base = format!("/map/runs/{}", run.id);
        // The start point from the run's start, cleared at its end.
        let start = entity(&v, &format!("{base}/start"));
        assert_eq!(rows(start), 2);
        assert_eq!(start["t_min"].as_i64().unwrap(), run.start_ns);
        assert_eq!(start["t_max"].as_i64().unwrap(), run.end_ns);
        assert_eq!(start["labels"][0], run.label.as_str());
        let ends = entity(&v, &format!("{base}/ends"));
        assert_eq!(ends["t_min"].as_i64().unwrap(), run.end_ns);
        let labels: Vec<String> = serde_json::from_value(ends["labels"].clone()).unwrap();
        assert_eq!(labels.len(), 3);
        // Each method's end labelled on hover only; the measured end's label is drawn.
        assert_eq!(ends["show_labels"], serde_json::json!([false]));
        let measured = entity(&v, &format!("{base}/measured_end"));
        assert_eq!(measured["labels"][0], format!("{} end", run.label).as_str());
        assert_eq!(measured["show_labels"], serde_json::json!([true]));
        assert!(
            labels[1].contains("umbmark") && labels[1].ends_with(" mm"),
            "{labels:?}"
        );
        let cov = entity(&v, &format!("{base}/covariance"));
        assert_eq!(cov["strip_points"], 73, "closed 72-gon");
        entity(&v, &format!("{base}/measured_end"));
    }
    for s in &scene.series {
        let e = entity(&v, &format!("/plots/{}", s.name));
        assert_eq!(rows(e), s.t_ns.len() as u64, "{}", s.name);
        assert!(e["columns"]
            .as_array()
            .unwrap()
            .iter()
            .any(|c| c == "Scalars:scalars"));
    }
    assert_eq!(rows(entity(&v, "/plots/final_error_mm/umbmark")), 2);
    let w = entity(&v, "/log/warnings");
    assert_eq!(rows(w), scene.warnings.len() as u64);
    // Only the recording-time timeline: no wall-clock log_time, no log_tick.
    for (name, e) in v["entities"].as_object().unwrap() {
        for t in e["timelines"].as_array().unwrap() {
            assert_eq!(t, "ros_time", "{name} has timeline {t}");
        }
    }
}

#[test]
fn save_refuses_to_overwrite_and_leaves_no_temp_file() {
    let scene = synthetic_scene(1, 5);
    let dir = common::tempdir();
    let path = dir.path().join("x.rrd");
    std::fs::write(&path, b"old").unwrap();
    let e = log_scene(&scene, &RerunTarget::Save(path.clone()), false).unwrap_err();
    assert!(format!("{e:#}").contains("exists; pass --force"), "{e:#}");
    assert_eq!(std::fs::read(&path).unwrap(), b"old");
    log_scene(&scene, &RerunTarget::Save(path.clone()), true).unwrap();
    assert!(std::fs::metadata(&path).unwrap().len() > 1000);
    let names: BTreeMap<String, u64> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            (
                e.file_name().to_string_lossy().into_owned(),
                e.metadata().unwrap().len(),
            )
        })
        .collect();
    assert_eq!(names.keys().collect::<Vec<_>>(), ["x.rrd"]);
}

/// The trajectory method's residuals, the stops and hand moves, and the top-down blueprint:
/// entity row counts and labels as logged, and the blueprint store laid out as the Python
/// SDK lays out `Spatial3DView(eye_controls=EyeControls3D(...))` (`view/<id>/EyeControls3D`).
#[test]
fn rrd_has_residuals_stops_hand_moves_and_a_top_down_eye() {
    use odocal::model::Pose2;
    use odocal::output::{HandMoveMarker, Residuals, StopMarker};
    let mut scene = synthetic_scene(2, 25);
    let t0 = scene.trajectories[0].t_ns[0];
    let n = 30usize;
    let inlier: Vec<bool> = (0..n).map(|k| k % 7 != 3).collect();
    scene.trajectory_residuals = Some(Residuals {
        t_ns: (0..n as i64).map(|k| t0 + k * 500_000_000).collect(),
        x_m: (0..n).map(|k| 1e-3 * k as f64).collect(),
        y_m: vec![0.0; n],
        theta_rad: vec![0.001; n],
        inlier: inlier.clone(),
    });
    scene.stops = (0..4)
        .map(|k| StopMarker {
            start_ns: t0 + k,
            end_ns: t0 + k + 1,
            pose: Some(Pose2::new(k as f64, 0.0, 0.0)),
            label: format!("stop {k}"),
        })
        .collect();
    scene.hand_moves = vec![HandMoveMarker {
        start_ns: t0,
        end_ns: t0 + 1,
        from: Some(Pose2::new(0.0, 0.0, 0.0)),
        to: Some(Pose2::new(0.3, 0.1, 3.0)),
        turn_rad: 3.0,
        shift_m: Some(0.316),
        label: "hand move 0.0–1.0 s: 0.32 m, 172°".into(),
    }];
    let dir = common::tempdir();
    let path = dir.path().join("scene.rrd");
    log_scene(&scene, &RerunTarget::Save(path.clone()), false).unwrap();
    let v = read(&path);
    let rejected = inlier.iter().filter(|&&k| !k).count() as u64;
    for c in ["x_mm", "y_mm", "theta_deg"] {
        let base = format!("/plots/trajectory_residuals/{c}");
        assert_eq!(
            rows(entity(&v, &format!("{base}/used"))),
            n as u64 - rejected
        );
        assert_eq!(rows(entity(&v, &format!("{base}/rejected"))), rejected);
    }
    let labels = |p: &str| -> Vec<String> {
        serde_json::from_value(entity(&v, p)["labels"].clone()).unwrap()
    };
    assert_eq!(
        labels("/map/stops"),
        ["stop 0", "stop 1", "stop 2", "stop 3"]
    );
    assert_eq!(labels("/map/hand_moves/points").len(), 1);
    entity(&v, "/map/hand_moves/arrows");
    assert_eq!(labels("/map/legs/labels").len(), scene.legs.len());
    for r in &scene.runs {
        entity(&v, &format!("/map/runs/{}/path", r.id));
    }

    // The blueprint store.
    let bp = &blueprint(&path);
    let eye = odocal::output::rerun_log::top_down_eye(&scene).unwrap();
    let maps: Vec<&String> = bp
        .iter()
        .filter(|(_, e)| e["ViewBlueprint:class_identifier"][0] == "3D")
        .map(|(k, _)| k)
        .collect();
    assert_eq!(maps.len(), 1, "one 3-D view: {bp:?}");
    assert_eq!(bp[maps[0]]["ViewBlueprint:space_origin"][0], "/map");
    let e = &bp[&format!("{}/EyeControls3D", maps[0])];
    assert_eq!(
        e["EyeControls3D:kind"],
        serde_json::json!([2]),
        "orbital: {e}"
    );
    let f = |k: &str| -> Vec<f32> { serde_json::from_value(e[k][0].clone()).unwrap() };
    assert_eq!(f("EyeControls3D:position"), eye.position);
    assert_eq!(f("EyeControls3D:look_target"), eye.look_target);
    assert_eq!(f("EyeControls3D:eye_up"), vec![0.0, 1.0, 0.0]);
    // Looking straight down from above the centre.
    assert_eq!(eye.position[..2], eye.look_target[..2]);
    assert!(eye.position[2] > 1.0 && eye.look_target[2] == 0.0);
    // The viewport's root container and everything it contains are in the store.
    let root = &bp["/viewport"]["ViewportBlueprint:root_container"];
    assert!(!root.is_null(), "{bp:?}");
    let mut views = 0;
    for (k, e) in bp {
        if let Some(items) = e["ContainerBlueprint:contents"].as_array() {
            for p in items {
                let p = format!("/{}", p.as_str().unwrap().trim_start_matches('/'));
                assert!(bp.contains_key(&p), "{k} contains missing {p}");
                views += p.starts_with("/view/") as usize;
            }
        }
    }
    // Map, one view per plot group, three residual views, warnings.
    assert!(views >= 5, "{views} views");
}

/// A free TCP port on the loopback interface.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The rerun-sdk wheel's `rerun` executable (not the Python launcher in .venv/bin).
fn rerun_exe() -> std::path::PathBuf {
    let out = std::process::Command::new(common::python())
        .args([
            "-c",
            "import os, rerun_cli; print(os.path.join(os.path.dirname(rerun_cli.__file__), 'rerun'))",
        ])
        .output()
        .unwrap();
    let p = std::path::PathBuf::from(String::from_utf8(out.stdout).unwrap().trim());
    assert!(p.exists(), "no rerun executable at {}", p.display());
    p
}

/// Waits until `path` holds data that stops growing (at most 60 s); its size.
fn settled_size(path: &std::path::Path) -> u64 {
    let mut last = 0;
    for _ in 0..120 {
        std::thread::sleep(std::time::Duration::from_millis(500));
        let n = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
        if n > 0 && n == last {
            return n;
        }
        last = n;
    }
    last
}

/// `--rerun-connect` through `re_sdk`'s gRPC client: the rerun-sdk wheel's `rerun` listens on
/// a local port and saves what it receives (`--save`), and the saved recording holds the
/// scene.
#[test]
fn connect_streams_the_scene_to_a_running_rerun() {
    let dir = common::tempdir();
    let saved = dir.path().join("received.rrd");
    let port = free_port();
    let mut server = std::process::Command::new(rerun_exe())
        .args(["--bind", "127.0.0.1", "--port", &port.to_string(), "--save"])
        .arg(&saved)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let up = (0..300).any(|_| {
        std::thread::sleep(std::time::Duration::from_millis(100));
        std::net::TcpStream::connect(("127.0.0.1", port)).is_ok()
    });
    let scene = synthetic_scene(2, 20);
    let url = format!("rerun+http://127.0.0.1:{port}/proxy");
    let sent = up.then(|| log_scene(&scene, &RerunTarget::Connect(Some(url)), false));
    let size = settled_size(&saved);
    let _ = server.kill();
    let _ = server.wait();
    assert!(up, "rerun did not listen on port {port}");
    sent.unwrap().unwrap();
    assert!(size > 0, "nothing received");
    let v = read(&saved);
    for t in &scene.trajectories {
        let pose = entity(&v, &format!("/map/{}/pose", t.method));
        assert_eq!(rows(pose), t.t_ns.len() as u64, "{}", t.method);
    }
}

/// `--rerun-spawn` through `re_sdk`'s spawn: the `rerun` on PATH (here a wrapper around the
/// rerun-sdk wheel's that saves what it receives instead of opening a window, and notes its
/// process id) is started, and the scene reaches it.
#[test]
fn spawn_starts_the_rerun_on_path_and_streams_the_scene() {
    use std::os::unix::fs::PermissionsExt as _;
    let dir = common::tempdir();
    let saved = dir.path().join("spawned.rrd");
    let pid_file = dir.path().join("rerun.pid");
    let bin = dir.path().join("bin");
    std::fs::create_dir(&bin).unwrap();
    let wrapper = bin.join("rerun");
    std::fs::write(
        &wrapper,
        format!(
            "#!/bin/sh\necho $$ > '{}'\nexec '{}' \"$@\" --bind 127.0.0.1 --save '{}'\n",
            pid_file.display(),
            rerun_exe().display(),
            saved.display()
        ),
    )
    .unwrap();
    std::fs::set_permissions(&wrapper, std::fs::Permissions::from_mode(0o755)).unwrap();
    let path = format!(
        "{}:{}",
        bin.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    // Only this test starts a program by name (the others use absolute paths).
    std::env::set_var("PATH", path);
    let scene = synthetic_scene(1, 10);
    let sent = log_scene(&scene, &RerunTarget::Spawn, false);
    let size = settled_size(&saved);
    if let Ok(pid) = std::fs::read_to_string(&pid_file) {
        let _ = std::process::Command::new("kill").arg(pid.trim()).status();
    }
    sent.unwrap();
    assert!(size > 0, "the spawned rerun received nothing");
    let v = read(&saved);
    let t = &scene.trajectories[0];
    assert_eq!(
        rows(entity(&v, &format!("/map/{}/pose", t.method))),
        t.t_ns.len() as u64
    );
}

/// The first view a user opens: a legend naming every trajectory, run kind and leg kind
/// beside the map; leg labels drawn once per place ("#0–3.0": leg 0 of runs 0 to 3, which
/// share it), none covering another; each run's markers only until the next run ends; the
/// time series on the whole recording; side panels collapsed, the cursor following the end;
/// the recording named by its file.
#[test]
fn the_first_view_has_a_legend_labels_once_per_place_and_whole_time_axes() {
    use odocal::output::rerun_log::{legend, map_frame, time_span};
    let mut scene = synthetic_scene(4, 25);
    scene.recording = "/some/where/deep/synthetic.mcap".into();
    let dir = common::tempdir();
    let path = dir.path().join("scene.rrd");
    log_scene(&scene, &RerunTarget::Save(path.clone()), false).unwrap();
    let v = read(&path);
    let strings = |p: &str, k: &str| -> Vec<String> {
        serde_json::from_value(entity(&v, p)[k].clone()).unwrap()
    };

    // The legend, row by row: the four trajectories, the two run kinds, the legs' meaning.
    let rows = legend(&scene);
    let texts: Vec<&str> = rows.iter().map(|r| r.text.as_str()).collect();
    assert_eq!(
        texts,
        [
            "ground truth",
            "odometry, nominal",
            "odometry, umbmark",
            "odometry, heading",
            "run: square ccw",
            "run: square cw",
            "leg: straight",
            "#r.l: run r, leg l"
        ]
    );
    assert_eq!(strings("/map/legend/labels", "labels"), texts);
    // A swatch (two points) for each row with a colour.
    assert_eq!(entity(&v, "/map/legend/swatches")["strip_points"], 2 * 7);

    // Leg labels once per place: the four runs start on the same straight and corner.
    let places = strings("/map/legs/places", "labels");
    assert!(places.contains(&"#0–3.0".to_string()), "{places:?}");
    assert!(places.contains(&"#0–3.1".to_string()), "{places:?}");
    // Every leg is still labelled on hover, one point each.
    assert_eq!(
        strings("/map/legs/labels", "labels").len(),
        scene.legs.len()
    );
    assert_eq!(
        entity(&v, "/map/legs/labels")["show_labels"],
        serde_json::json!([false])
    );

    // No drawn label's box covers another's (the boxes the viewer draws, from the frame).
    let frame = map_frame(&scene).unwrap();
    let mut boxes = Vec::new();
    for p in ["/map/legend/labels", "/map/legs/places"] {
        let pos: Vec<[f64; 3]> =
            serde_json::from_value(entity(&v, p)["positions"].clone()).unwrap();
        for (at, text) in pos.iter().zip(strings(p, "labels")) {
            boxes.push((text.clone(), frame.label_box([at[0], at[1]], &text, 0.5)));
        }
    }
    for (i, (ta, a)) in boxes.iter().enumerate() {
        for (tb, b) in &boxes[i + 1..] {
            assert!(!a.overlaps(b), "{ta:?} covers {tb:?}");
        }
    }

    // A run's end markers last until the next run ends; the last run's stay.
    for (k, run) in scene.runs.iter().enumerate() {
        let ends = entity(&v, &format!("/map/runs/{}/ends", run.id));
        let until = scene.runs.get(k + 1).map_or(run.end_ns, |r| r.end_ns);
        assert_eq!(ends["t_max"].as_i64().unwrap(), until, "run {}", run.id);
    }

    // The recording is named by its file.
    let name = common::run_python(
        r#"
import sys
from rerun.experimental import RrdReader
r = RrdReader(sys.argv[1])
for c in r.stream().to_chunks():
    rb = c.to_record_batch()
    if "RecordingInfo:name" in rb.schema.names:
        print(rb.column("RecordingInfo:name").to_pylist()[-1][0])
"#,
        &[&path],
    );
    assert_eq!(name.trim(), "synthetic.mcap");

    // The blueprint: every time series on the whole recording, panels collapsed, the cursor
    // following the data, a light floor under the map.
    let bp = blueprint(&path);
    let (t0, t1) = time_span(&scene).unwrap();
    let series: Vec<&String> = bp
        .keys()
        .filter(|k| bp[*k]["ViewBlueprint:class_identifier"][0] == "TimeSeries")
        .collect();
    assert!(series.len() >= 4, "{series:?}");
    for view in series {
        let axis = &bp[&format!("{view}/TimeAxis")]["TimeAxis:view_range"];
        // (pyarrow gives a union's value, here the absolute times.)
        assert_eq!(axis[0]["start"], t0, "{view}: {axis}");
        assert_eq!(axis[0]["end"], t1, "{view}: {axis}");
    }
    for panel in ["/blueprint_panel", "/selection_panel"] {
        assert_eq!(
            bp[panel]["PanelBlueprint:state"],
            serde_json::json!([2]),
            "{panel}"
        );
    }
    assert_eq!(
        bp["/time_panel"]["TimePanelBlueprint:state"],
        serde_json::json!([2])
    );
    assert_eq!(
        bp["/time_panel"]["TimePanelBlueprint:play_state"],
        serde_json::json!([3])
    );
    assert_eq!(
        bp["/time_panel"]["TimePanelBlueprint:timeline"],
        serde_json::json!(["ros_time"])
    );
}

/// The blueprint store of an .rrd: per entity, the last value of each component.
fn blueprint(path: &std::path::Path) -> serde_json::Map<String, serde_json::Value> {
    let bp = common::run_python(
        r#"
import json, sys
from rerun.experimental import RrdReader
r = RrdReader(sys.argv[1])
out = {}
for c in r.stream(store=r.blueprints()[0]).to_chunks():
    rb = c.to_record_batch()
    e = out.setdefault(c.entity_path, {})
    for n in rb.schema.names:
        if ":" in n:
            e[n] = rb.column(n).to_pylist()[-1]
print(json.dumps(out))
"#,
        &[&path],
    );
    match serde_json::from_str(&bp).unwrap() {
        serde_json::Value::Object(m) => m,
        other => panic!("{other}"),
    }
}
