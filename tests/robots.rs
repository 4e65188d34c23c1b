//! Standard robots without a config: a session simulated with a platform's published geometry
//! and its own encoder message calibrates from the message types alone (Kobuki) or from
//! `[robot] model` alone (TurtleBot3, whose message does not say Burger or Waffle), and the
//! report says where each nominal number came from.

mod common;
#[allow(dead_code)]
#[path = "support/layouts.rs"]
mod layouts;

use odocal::api::{self, CalibrateOptions};
use odocal::calibrate::config::Config;
use odocal::model::platforms;
use odocal::model::WheelParams;
use odocal::sim::mcap_out::write_mcap_file;
use odocal::sim::{simulate, EncoderLayout, SessionSpec};

/// The layouts' session on platform `id`'s nominal geometry (the robot's belief).
fn on_platform(seed: u64, layout: EncoderLayout, id: &str) -> SessionSpec {
    let mut s = layouts::spec(seed, layout);
    s.geometry = platforms::find(id).unwrap().geometry(4096.0);
    s.belief = WheelParams::nominal(&s.geometry);
    s
}

/// The `calibrate --json` document of the session written to a file, with config `cfg`.
fn document(s: &SessionSpec, cfg: &str) -> serde_json::Value {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.mcap");
    write_mcap_file(&simulate(s), &path, false).unwrap();
    let o = CalibrateOptions {
        config: Config::parse(cfg).unwrap(),
        seed: s.seed,
        ..Default::default()
    };
    api::calibrate(&[path], &o).unwrap().json().unwrap()
}

/// The heading method's (E_b, E_d) and whether their 95 % intervals hold the truth.
fn heading(doc: &serde_json::Value, s: &SessionSpec) -> ([f64; 2], bool) {
    let h = &doc["methods"]["heading"];
    let f = |k: &str| h[k].as_f64().unwrap_or(f64::NAN);
    let ci = |k: &str, v: f64| {
        let c = &h[k];
        c[0].as_f64().unwrap() <= v && v <= c[1].as_f64().unwrap()
    };
    let holds = ci("e_b_ci95", s.factors.e_b) && ci("e_d_ci95", s.factors.e_d);
    ([f("e_b"), f("e_d")], holds)
}

#[test]
fn a_kobuki_calibrates_with_no_config_at_its_fractional_ticks_per_rev() {
    for seed in [41, 42] {
        let s = on_platform(seed, EncoderLayout::Kobuki, "kobuki");
        assert!(s.geometry.ticks_per_rev.fract() != 0.0);
        let doc = document(&s, "");
        let r = &doc["robot"];
        assert_eq!(r["model"], "kobuki");
        assert_eq!(r["model_from"], "detected from kobuki_msgs/SensorState");
        for k in ["wheel_diameter_m", "wheelbase_m", "ticks_per_rev"] {
            assert_eq!(r[k]["from"], "model", "{k}");
        }
        assert_eq!(r["ticks_per_rev"]["value"], s.geometry.ticks_per_rev);
        let notes = doc["notes"].to_string();
        assert!(notes.contains("2578.33 ticks/rev"), "{notes}");
        let (e, holds) = heading(&doc, &s);
        assert!(holds, "seed {seed}: heading {e:?}, truth {:?}", s.factors);
        // The same numbers written in the config give the same estimate, to the bit.
        let g = s.geometry;
        let explicit = format!(
            "[robot]\nwheel_diameter_m = {}\nwheelbase_m = {}\nticks_per_rev = {}\n",
            g.wheel_diameter_m, g.wheelbase_m, g.ticks_per_rev
        );
        let d2 = document(&s, &explicit);
        assert_eq!(heading(&d2, &s).0, e);
        for k in ["wheel_diameter_m", "wheelbase_m", "ticks_per_rev"] {
            assert_eq!(d2["robot"][k]["from"], "config", "{k}");
        }
        // The paper's 4096 ticks/rev on a Kobuki's counters is 59 % off the wheels' turning:
        // the estimate moves far outside the truth (the model's ticks are what made it right).
        let d3 = document(&s, "[robot]\nticks_per_rev = 4096\n");
        assert_eq!(d3["robot"]["model"], "kobuki");
        assert_eq!(d3["robot"]["ticks_per_rev"]["from"], "config");
        let (e3, holds3) = heading(&d3, &s);
        assert!(!holds3 && (e3[0] - s.factors.e_b).abs() > 0.05, "{e3:?}");
    }
}

#[test]
fn a_turtlebot3_needs_only_its_model() {
    for (seed, id) in [(43, "turtlebot3_burger"), (44, "turtlebot3_waffle")] {
        let s = on_platform(seed, EncoderLayout::Turtlebot3, id);
        // Its SensorState does not say Burger or Waffle: named, not guessed.
        let doc = document(&s, "");
        assert!(common::codes(&doc).contains(&"robot-model-ambiguous".to_string()));
        let r = &doc["robot"];
        assert!(r["model"].is_null());
        assert_eq!(r["candidates"][0], "turtlebot3_burger");
        assert_eq!(r["candidates"][1], "turtlebot3_waffle");
        assert_eq!(r["wheel_diameter_m"]["from"], "model");
        assert_eq!(r["wheelbase_m"]["from"], "default");
        // With the model alone it calibrates, and the YAML's wheelbase is the robot's.
        let doc = document(&s, &format!("[robot]\nmodel = \"{id}\"\n"));
        assert!(!common::codes(&doc).contains(&"robot-model-ambiguous".to_string()));
        assert_eq!(doc["robot"]["model_from"], "config [robot] model");
        let (e, holds) = heading(&doc, &s);
        assert!(holds, "{id}: heading {e:?}, truth {:?}", s.factors);
        let p = &doc["parameters"];
        let b = p["wheel_separation"].as_f64().unwrap()
            * p["wheel_separation_multiplier"].as_f64().unwrap();
        let truth = s.factors.e_b * s.geometry.wheelbase_m;
        assert!(
            (b / truth - 1.0).abs() < 0.01,
            "{id}: wheel_separation {b}, truth {truth}"
        );
    }
}

/// Through the command line: `simulate --encoder-layout kobuki` writes a Kobuki (its
/// geometry and 2578.33 ticks/rev), and `calibrate` with no config reads it as one.
#[test]
fn the_command_line_simulates_a_kobuki_and_calibrates_it_without_a_config() {
    let dir = common::tempdir();
    let rec = dir.path().join("kobuki.mcap");
    let o = common::odocal()
        .args(["simulate", "--encoder-layout", "kobuki", "--seed", "45"])
        .args(["--back-and-forth", "2", "--line-m", "4", "--squares", "2"])
        .arg("-o")
        .arg(&rec)
        .arg("--truth")
        .arg(dir.path().join("kobuki.truth.json"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let truth: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("kobuki.truth.json")).unwrap())
            .unwrap();
    let v = common::json_of(
        common::odocal()
            .args(["calibrate", "--quiet", "--json"])
            .arg(&rec),
    );
    assert_eq!(v["robot"]["model"], "kobuki");
    assert_eq!(v["robot"]["wheelbase_m"]["value"], 0.23);
    let h = &v["methods"]["heading"];
    let e_b = truth["factors_relative_to_belief"]["e_b"].as_f64().unwrap();
    let ci = &h["e_b_ci95"];
    assert!(
        ci[0].as_f64().unwrap() <= e_b && e_b <= ci[1].as_f64().unwrap(),
        "E_b {} {ci}, truth {e_b}",
        h["e_b"]
    );
}

/// Issue 24's leftover: `replay --params` drives the robot the recording's message types
/// tell, as `calibrate` does, not the config's default robot. On a Kobuki (0.23 m wheelbase,
/// 0.035 m wheel radius) with no config, the `--ros2-control` file `calibrate` writes
/// replays (before, its wheel_radius was checked against the default robot's and refused),
/// with the file's geometry; a file with only the multipliers takes the Kobuki's geometry,
/// and both end the runs nearer the truth than the nominal parameters.
#[test]
fn replay_uses_the_robot_the_message_types_tell() {
    let dir = common::tempdir();
    let rec = dir.path().join("kobuki.mcap");
    common::odocal()
        .args(["simulate", "--encoder-layout", "kobuki", "--seed", "46"])
        .args(["--back-and-forth", "2", "--line-m", "4", "--squares", "2"])
        .args(["--e-b", "1.02", "--e-d", "0.99"])
        .arg("-o")
        .arg(&rec)
        .output()
        .unwrap();
    let yaml = dir.path().join("ddc.yaml");
    let c = common::json_of(
        common::odocal()
            .args(["calibrate", "--quiet", "--json", "--ros2-control"])
            .arg(&yaml)
            .arg(&rec),
    );
    assert_eq!(c["robot"]["model"], "kobuki");
    let text = std::fs::read_to_string(&yaml).unwrap();
    let only_multipliers: String = text
        .lines()
        .filter(|l| !l.contains("wheel_radius:") && !l.contains("wheel_separation:"))
        .map(|l| format!("{l}\n"))
        .collect();
    let yaml_m = dir.path().join("multipliers.yaml");
    std::fs::write(&yaml_m, only_multipliers).unwrap();
    for (file, from) in [(&yaml, "file"), (&yaml_m, "model")] {
        let o = common::odocal()
            .args(["replay", "--json", "--params"])
            .arg(file)
            .arg(&rec)
            .output()
            .unwrap();
        assert!(
            o.status.code().is_some_and(|c| c == 0 || c == 2),
            "{}: {}",
            file.display(),
            String::from_utf8_lossy(&o.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(v["robot"]["model"], "kobuki");
        let p = &v["params"];
        assert_eq!(p["geometry_from"], serde_json::json!([from, from]), "{p}");
        let ws = p["wheel_separation_multiplier"].as_f64().unwrap();
        let sep = p["wheel_separation_m"].as_f64().unwrap();
        let b = p["wheelbase_m"].as_f64().unwrap();
        assert!((b - ws * sep).abs() < 1e-12, "{p}");
        // The Kobuki's 0.23 m, not the default robot's 0.385 m.
        assert!((sep - 0.23).abs() < 0.23 * 0.03, "{p}");
        assert!(
            (p["wheel_radius_m"].as_f64().unwrap() - 0.035).abs() < 0.035 * 0.03,
            "{p}"
        );
        // The calibrated parameters end the calibration runs nearer the truth than nominal.
        let total = |method: &str| -> f64 {
            v["runs"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|r| r["kind"] == "square_cw" || r["kind"] == "square_ccw")
                .map(|r| {
                    r["ends"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .find(|e| e["method"] == method)
                        .and_then(|e| e["error_m"].as_f64())
                        .unwrap()
                })
                .sum()
        };
        let (nominal, params) = (total("nominal"), total("params"));
        assert!(
            nominal > 0.0 && params < 0.5 * nominal,
            "{nominal} {params}"
        );
    }
}
