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
    /// left_wheel_radius_multiplier, right_wheel_radius_multiplier). The replay drives what the
    /// controller would: the file's wheel_radius and wheel_separation times its multipliers
    /// (for a key the file lacks, the recording's robot as calibrate uses it: the config's
    /// `[robot]`, or the model its message types tell).
    #[arg(long)]
    pub params: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub viz: VizArgs,
    #[arg(long)]
    pub force: bool,
}

/// What a parameter file makes `diff_drive_controller` drive: its `wheel_radius` and
/// `wheel_separation` (the config's `[robot]` geometry for a key the file lacks) times its
/// three multipliers.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ReplayParams {
    pub file: PathBuf,
    pub wheel_radius_m: f64,
    pub wheel_separation_m: f64,
    /// Where `wheel_radius_m` and `wheel_separation_m` came from: `"file"`, `"model"` (the
    /// robot model configured or detected from the message types) or `"config"` (`[robot]`).
    pub geometry_from: [&'static str; 2],
    pub wheel_separation_multiplier: f64,
    pub left_wheel_radius_multiplier: f64,
    pub right_wheel_radius_multiplier: f64,
    /// The resulting wheels: radii and separation the replay integrates with.
    pub r_left_m: f64,
    pub r_right_m: f64,
    pub wheelbase_m: f64,
}

impl ReplayParams {
    pub fn wheels(&self) -> WheelParams {
        WheelParams {
            r_right: self.r_right_m,
            r_left: self.r_left_m,
            wheelbase: self.wheelbase_m,
        }
    }
}

/// A diff_drive_controller parameter file as read: its three multipliers (checked to lie in
/// 0.5–1.5) and its absolute geometry where it has one.
#[derive(Clone, Debug)]
pub struct ParamsFile {
    pub file: PathBuf,
    pub wheel_radius_m: Option<f64>,
    pub wheel_separation_m: Option<f64>,
    pub wheel_separation_multiplier: f64,
    pub left_wheel_radius_multiplier: f64,
    pub right_wheel_radius_multiplier: f64,
}

/// Reads a diff_drive_controller parameter file (ROS 2 or ROS 1 keys, YAML or JSON).
pub fn read_params(path: &Path) -> Result<ParamsFile> {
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
    Ok(ParamsFile {
        file: path.to_path_buf(),
        wheel_radius_m: find(&v, "wheel_radius"),
        wheel_separation_m: find(&v, "wheel_separation"),
        wheel_separation_multiplier: ws,
        left_wheel_radius_multiplier: l,
        right_wheel_radius_multiplier: r,
    })
}

impl ParamsFile {
    /// The wheels the controller would drive with this file on the robot of geometry `g`
    /// (the recording's robot: the config's `[robot]`, or the model its message types tell),
    /// which stands in for `wheel_radius` / `wheel_separation` when the file lacks them and
    /// checks them when it has them.
    pub fn on(&self, g: &Geometry, model: Option<&str>) -> Result<ReplayParams> {
        let path = &self.file;
        let (robot, fallback) = match model {
            Some(m) => (format!("robot model {m:?}"), "model"),
            None => ("config's [robot] value".to_string(), "config"),
        };
        let absolute = |key: &str, x: Option<f64>, nominal: f64| -> Result<(f64, &'static str)> {
            let Some(x) = x else {
                return Ok((nominal, fallback));
            };
            if !(x.is_finite() && x > 0.0 && (0.5..=1.5).contains(&(x / nominal))) {
                anyhow::bail!(
                    "{}: {key} = {x} m is not within 0.5–1.5× the {robot}'s {nominal} m; \
                     is this file for this robot (or is the config's [robot] section missing)?",
                    path.display()
                );
            }
            Ok((x, "file"))
        };
        let (radius, radius_from) = absolute(
            "wheel_radius",
            self.wheel_radius_m,
            g.wheel_diameter_m / 2.0,
        )?;
        let (separation, separation_from) =
            absolute("wheel_separation", self.wheel_separation_m, g.wheelbase_m)?;
        let (ws, l, r) = (
            self.wheel_separation_multiplier,
            self.left_wheel_radius_multiplier,
            self.right_wheel_radius_multiplier,
        );
        Ok(ReplayParams {
            file: path.to_path_buf(),
            wheel_radius_m: radius,
            wheel_separation_m: separation,
            geometry_from: [radius_from, separation_from],
            wheel_separation_multiplier: ws,
            left_wheel_radius_multiplier: l,
            right_wheel_radius_multiplier: r,
            r_left_m: l * radius,
            r_right_m: r * radius,
            wheelbase_m: ws * separation,
        })
    }
}

pub fn run(a: &Args) -> Result<Outcome> {
    let cfg = a.input.config()?;
    // The file read (and its multipliers checked) before the recordings are; its geometry is
    // resolved against each recording's robot below.
    let file = a.params.as_ref().map(|p| read_params(p)).transpose()?;
    let mut loss = false;
    let mut json = Vec::new();
    for l in a.input.load(&cfg)? {
        loss |= l.data_loss;
        // The robot these recordings' message types told (as calibrate uses it): its belief
        // and the geometry a parameter file's missing keys fall back on.
        let rcfg = l.config(&cfg);
        let params = (file.as_ref())
            .map(|f| f.on(&rcfg.robot.geometry(), rcfg.robot.model.as_deref()))
            .transpose()?;
        let mut opt = options(&rcfg);
        opt.estimate = false;
        let c = calibrate(&l.signals, &opt);
        let mut methods = vec![("nominal", opt.belief)];
        if let Some(p) = &params {
            methods.push(("params", p.wheels()));
        }
        let scene = build_with(&c, &l.signals, &opt.belief, &methods, &l.names.join(", "));
        if a.json {
            json.push(serde_json::json!({"recordings": l.names, "robot": rcfg.robot.report(), "params": params, "runs": scene.runs, "warnings": c.warnings}));
        } else {
            print_replay(&l.names, &scene, &methods, params.as_ref());
        }
        a.viz.emit(&scene, a.force)?;
    }
    if a.json {
        let v = if json.len() == 1 {
            json.remove(0)
        } else {
            serde_json::Value::Array(json)
        };
        outln!("{}", serde_json::to_string_pretty(&v)?);
    }
    Ok(if loss {
        Outcome::DataLoss
    } else {
        Outcome::Clean
    })
}

/// Prints the text report of one replay: the methods, the parameters replayed and each run's
/// final errors.
fn print_replay(
    names: &[String],
    scene: &crate::output::Scene,
    methods: &[(&str, WheelParams)],
    params: Option<&ReplayParams>,
) {
    outln!(
        "{}: {} runs replayed with {}",
        names.join(", "),
        scene.runs.len(),
        methods.iter().map(|m| m.0).collect::<Vec<_>>().join(", ")
    );
    if let Some(p) = params {
        outln!(
            "  params: {} — wheel_radius {} m ({}), wheel_separation {} m ({}), multipliers {}/{}/{} (separation/left/right): r_left {:.6} m, r_right {:.6} m, wheelbase {:.6} m",
            p.file.display(),
            p.wheel_radius_m,
            p.geometry_from[0],
            p.wheel_separation_m,
            p.geometry_from[1],
            p.wheel_separation_multiplier,
            p.left_wheel_radius_multiplier,
            p.right_wheel_radius_multiplier,
            p.r_left_m,
            p.r_right_m,
            p.wheelbase_m
        );
    }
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
        outln!("  {:<28} {}", r.label, errs.join("   "));
    }
}
