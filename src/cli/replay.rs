//! `odocal replay REC... [--params FILE]`: reconstruct every run's trajectory with given
//! parameters (and the nominal ones), report final errors against ground truth, and stream or
//! save the trajectories — without estimating anything.

use super::viz::VizArgs;
use super::Outcome;
use crate::calibrate::pipeline::calibrate;
use crate::calibrate::scene::build_with;
use crate::calibrate::session::options;
use crate::model::{Geometry, WheelParams};
use anyhow::{anyhow, Context, Result};
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub input: super::input::InputArgs,
    /// Parameters to replay: a diff_drive_controller YAML written by `calibrate
    /// --ros2-control` (or any YAML/JSON with wheel_separation_multiplier,
    /// left_wheel_radius_multiplier, right_wheel_radius_multiplier), relative to the config's `[robot]`.
    #[arg(long)]
    pub params: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub viz: VizArgs,
    #[arg(long)]
    pub force: bool,
}

/// Reads multipliers from a parameter file and applies them to the nominal geometry.
pub fn load_params(path: &Path, g: &Geometry) -> Result<WheelParams> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    // A YAML stream may hold several documents (ROS 2 and ROS 1 keys): use the first.
    let first = text.split("\n---").next().unwrap_or("");
    let v: serde_yaml::Value = serde_yaml::from_str(first)
        .with_context(|| format!("{} is not YAML/JSON", path.display()))?;
    fn find(v: &serde_yaml::Value, key: &str) -> Option<f64> {
        match v {
            serde_yaml::Value::Mapping(m) => m.iter().find_map(|(k, val)| {
                if k.as_str() == Some(key) {
                    val.as_f64()
                } else {
                    find(val, key)
                }
            }),
            _ => None,
        }
    }
    let get = |k: &str| find(&v, k).ok_or_else(|| anyhow!("{}: no `{k}`", path.display()));
    let (ws, l, r) = (
        get("wheel_separation_multiplier")?,
        get("left_wheel_radius_multiplier")?,
        get("right_wheel_radius_multiplier")?,
    );
    for (k, m) in [
        ("wheel_separation_multiplier", ws),
        ("left_wheel_radius_multiplier", l),
        ("right_wheel_radius_multiplier", r),
    ] {
        if !(0.5..=1.5).contains(&m) {
            anyhow::bail!(
                "{}: {k} = {m} is outside 0.5–1.5; is this the right file?",
                path.display()
            );
        }
    }
    let rad = g.wheel_diameter_m / 2.0;
    Ok(WheelParams {
        r_right: r * rad,
        r_left: l * rad,
        wheelbase: ws * g.wheelbase_m,
    })
}

pub fn run(a: &Args) -> Result<Outcome> {
    let cfg = a.input.config()?;
    let g = cfg.robot.geometry();
    let mut opt = options(&cfg);
    opt.estimate = false;
    let params = a.params.as_ref().map(|p| load_params(p, &g)).transpose()?;
    let mut loss = false;
    let mut json = Vec::new();
    for l in a.input.load(&cfg)? {
        loss |= l.data_loss;
        let c = calibrate(&l.signals, &opt);
        let mut methods = vec![("nominal", opt.belief)];
        if let Some(p) = params {
            methods.push(("params", p));
        }
        let scene = build_with(&c, &l.signals, &opt.belief, &methods, &l.names.join(", "));
        if a.json {
            json.push(serde_json::json!({"recordings": l.names, "runs": scene.runs, "warnings": c.warnings}));
        } else {
            println!(
                "{}: {} runs replayed with {}",
                l.names.join(", "),
                scene.runs.len(),
                methods.iter().map(|m| m.0).collect::<Vec<_>>().join(", ")
            );
            for r in &scene.runs {
                let errs: Vec<String> = r
                    .ends
                    .iter()
                    .map(|e| {
                        format!(
                            "{} {}",
                            e.method,
                            e.error_m
                                .map(|v| format!("{v:.4} m"))
                                .unwrap_or_else(|| "-".into())
                        )
                    })
                    .collect();
                println!("  {:<28} {}", r.label, errs.join("   "));
            }
        }
        a.viz.emit(&scene, a.force)?;
    }
    if a.json {
        let v = if json.len() == 1 {
            json.remove(0)
        } else {
            serde_json::Value::Array(json)
        };
        println!("{}", serde_json::to_string_pretty(&v)?);
    }
    Ok(if loss {
        Outcome::DataLoss
    } else {
        Outcome::Clean
    })
}
