//! What a new user meets on damaged or mistaken input (issue 27): damage reported as damage,
//! the data loss in the report, a time window or a directory that holds no recording said as
//! such, errors that carry their file and topic, sessions that overlap diagnosed, and the free
//! drive's reference found without a config.

mod common;

use common::RunOk;
use odocal::api::{self, CalibrateOptions, Input};
use odocal::ErrorKind;
use std::path::{Path, PathBuf};

fn demo() -> PathBuf {
    common::fixture("demo/session.mcap")
}

fn calibrate(paths: &[&Path], o: &CalibrateOptions) -> api::Result<serde_json::Value> {
    let ins: Vec<Input<'_>> = paths.iter().map(|p| Input::Path(p)).collect();
    api::calibrate_document(&ins, o)
}

/// A valid MCAP magic and then garbage (of several lengths and contents): a damaged file,
/// named, not "no wheel encoder topic found".
#[test]
fn garbage_after_the_magic_is_damage() {
    let dir = common::tempdir();
    for (i, len) in [0usize, 7, 300, 20_000].into_iter().enumerate() {
        let p = dir.path().join(format!("g{i}.mcap"));
        let mut bytes = b"\x89MCAP0\r\n".to_vec();
        let mut x = 0x9e37_79b9_7f4a_7c15_u64 ^ i as u64;
        bytes.extend((0..len).map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 24) as u8
        }));
        std::fs::write(&p, &bytes).unwrap();
        let e = calibrate(&[&p], &CalibrateOptions::default()).unwrap_err();
        let msg = e.to_string();
        assert_eq!(e.kind(), ErrorKind::Damaged, "{len} bytes: {msg}");
        assert!(!msg.contains("no wheel encoder topic"), "{msg}");
        assert!(msg.contains("is damaged"), "{msg}");
        assert_eq!(e.file(), Some(p.as_path()), "{msg}");
        let out = common::odocal().arg("calibrate").arg(&p).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{err}");
        assert!(
            err.contains("is damaged: not one message could be read"),
            "{err}"
        );
    }
}

/// `data_loss` is in the report (docs/python.md promises it): true for the demo cut at two
/// places, false for the intact file.
#[test]
fn the_report_says_whether_data_was_lost() {
    let dir = common::tempdir();
    let whole = std::fs::read(demo()).unwrap();
    let doc = calibrate(&[&demo()], &CalibrateOptions::default()).unwrap();
    assert_eq!(doc["data_loss"], serde_json::json!(false));
    for frac in [0.6, 0.85] {
        let p = dir.path().join(format!("cut{frac}.mcap"));
        std::fs::write(&p, &whole[..(whole.len() as f64 * frac) as usize]).unwrap();
        let doc = calibrate(&[&p], &CalibrateOptions::default()).unwrap();
        assert_eq!(doc["data_loss"], serde_json::json!(true), "{frac}");
        let out = common::odocal()
            .args(["calibrate", "--json", "--quiet"])
            .arg(&p)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(3));
        let cli: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(cli["data_loss"], serde_json::json!(true));
    }
}

/// A window outside the recording (the demo spans 1886.4 s): a bad-input error saying so and
/// giving the span, for a start past the end and an absolute end before the first message.
#[test]
fn a_window_outside_the_recording_says_so() {
    for (start, end) in [
        (Some("1887"), None),
        (Some("100000"), None),
        (None, Some("1000000000000000000")),
    ] {
        let o = CalibrateOptions {
            window: odocal::ingest::WindowSpec {
                start: start.map(|s| s.parse().unwrap()),
                end: end.map(|s| s.parse().unwrap()),
            },
            ..Default::default()
        };
        let e = calibrate(&[&demo()], &o).unwrap_err();
        let msg = e.to_string();
        assert_eq!(e.kind(), ErrorKind::BadInput, "{msg}");
        assert!(
            msg.contains("holds no message") && msg.contains("spans 0 to 1886.4 s"),
            "{msg}"
        );
    }
    // Inside it, the same recording calibrates.
    let o = CalibrateOptions {
        window: odocal::ingest::WindowSpec {
            start: Some("600".parse().unwrap()),
            end: None,
        },
        ..Default::default()
    };
    assert!(calibrate(&[&demo()], &o).is_ok());
}

/// A folder of files is not a recording: refused naming what to give instead. A directory
/// without metadata.yaml whose storage file is named as rosbag2 names them (its recorder
/// stopped before writing metadata.yaml) is still read.
#[test]
fn a_folder_is_not_a_recording() {
    let dir = common::tempdir();
    let folder = dir.path().join("sessions");
    std::fs::create_dir(&folder).unwrap();
    std::fs::copy(demo(), folder.join("monday.mcap")).unwrap();
    std::fs::write(folder.join("notes.mcap"), b"\x89MCAP0\r\nnot really").unwrap();
    let e = calibrate(&[&folder], &CalibrateOptions::default()).unwrap_err();
    let msg = e.to_string();
    assert_eq!(e.kind(), ErrorKind::BadInput, "{msg}");
    assert!(
        msg.contains("a directory without metadata.yaml is not a recording")
            && msg.contains("monday.mcap")
            && msg.contains("give them as recordings"),
        "{msg}"
    );
    let bag = dir.path().join("run7");
    std::fs::create_dir(&bag).unwrap();
    std::fs::copy(demo(), bag.join("run7_0.mcap")).unwrap();
    let doc = calibrate(&[&bag], &CalibrateOptions::default()).unwrap();
    let want = calibrate(&[&demo()], &CalibrateOptions::default()).unwrap();
    assert_eq!(doc["methods"]["heading"], want["methods"]["heading"]);
}

/// An error that names a topic carries it, and the file, as fields (what Python's `e.topic`
/// and `e.file` are).
#[test]
fn topic_errors_carry_file_and_topic() {
    let cfg = api::config_from_toml("[gyro]\ntopic = \"/imu/nope\"\n").unwrap();
    let o = CalibrateOptions {
        config: cfg,
        ..Default::default()
    };
    let e = calibrate(&[&demo()], &o).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::BadInput);
    assert_eq!(e.topic(), Some("/imu/nope"), "{e}");
    assert_eq!(e.file(), Some(demo().as_path()), "{e}");
    #[cfg(feature = "arrow")]
    {
        let e = api::export(Input::Path(&demo()), "/nope", &[], &Default::default()).unwrap_err();
        assert_eq!(
            (e.topic(), e.file()),
            (Some("/nope"), Some(demo().as_path()))
        );
    }
}

fn sim(out: &Path, flags: &[&str]) {
    common::odocal()
        .args(["simulate", "--out"])
        .arg(out)
        .args(flags)
        .run_ok();
}

/// Two simulated sessions with the same start time given together are two sessions, not one
/// recording: `overlapping-sessions` names both files. One session (the demo, or a session
/// beside a file of its ground truth alone) has no such warning.
#[test]
fn overlapping_sessions_are_diagnosed() {
    let dir = common::tempdir();
    let small = [
        "--back-and-forth",
        "2",
        "--squares",
        "1",
        "--standstill-s",
        "5",
    ];
    let (a, b) = (dir.path().join("a.mcap"), dir.path().join("b.mcap"));
    sim(&a, &[&small[..], &["--seed", "1"]].concat());
    sim(
        &b,
        &[&small[..], &["--seed", "2", "--e-b", "0.99"]].concat(),
    );
    let doc = calibrate(&[&a, &b], &CalibrateOptions::default());
    let doc = match doc {
        Ok(d) => d,
        Err(e) => e.report().cloned().expect("a report"),
    };
    let w = doc["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .find(|w| w["code"] == "overlapping-sessions")
        .unwrap_or_else(|| panic!("{:?}", common::codes(&doc)));
    let m = w["message"].as_str().unwrap();
    assert!(m.contains("a.mcap") && m.contains("b.mcap"), "{m}");
    let one = calibrate(&[&a], &CalibrateOptions::default());
    let one = one.unwrap_or_else(|e| e.report().cloned().unwrap());
    assert!(!common::codes(&one).contains(&"overlapping-sessions".to_string()));
    let demo_doc = calibrate(&[&demo()], &CalibrateOptions::default()).unwrap();
    assert!(!common::codes(&demo_doc).contains(&"overlapping-sessions".to_string()));
}

/// `simulate --free-drive`'s `/reference/pose` is found by `calibrate` without a config: the
/// trajectory method's estimate is the one with `[reference] topic = "/reference/pose"`, and
/// its sensor pose the simulated one, for two mountings.
#[test]
fn the_free_drive_reference_needs_no_config() {
    let dir = common::tempdir();
    for (i, (x, y, deg)) in [(0.2f64, -0.1f64, 20.0f64), (-0.15, 0.05, -35.0)]
        .into_iter()
        .enumerate()
    {
        let p = dir.path().join(format!("fd{i}.mcap"));
        let (xs, ys, ds) = (x.to_string(), y.to_string(), deg.to_string());
        sim(
            &p,
            &[
                "--free-drive",
                "--duration-s",
                "240",
                "--seed",
                &(3 + i).to_string(),
                "--sensor-x",
                &xs,
                "--sensor-y",
                &ys,
                "--sensor-theta-deg",
                &ds,
            ],
        );
        let auto = calibrate(&[&p], &CalibrateOptions::default()).unwrap();
        let cfg = api::config_from_toml("[reference]\ntopic = \"/reference/pose\"\n").unwrap();
        let configured = calibrate(
            &[&p],
            &CalibrateOptions {
                config: cfg,
                ..Default::default()
            },
        )
        .unwrap();
        let t = &auto["methods"]["trajectory"];
        assert!(
            t.is_object(),
            "no trajectory estimate: {:?}",
            common::codes(&auto)
        );
        assert_eq!(t, &configured["methods"]["trajectory"]);
        let close = |k: &str, want: f64, tol: f64| {
            let v = t[k].as_f64().unwrap();
            assert!((v - want).abs() < tol, "{k} {v} vs {want}");
        };
        close("sensor_x_m", x, 0.01);
        close("sensor_y_m", y, 0.01);
        close("sensor_theta_rad", deg.to_radians(), 0.01);
    }
}
