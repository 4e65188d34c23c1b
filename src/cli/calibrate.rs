//! `odocal calibrate REC...`: find the runs, estimate k_r/k_l and E_b/E_d (UMBmark and the
//! heading method) with 95 % intervals, verify by replay, and write parameters.

use super::Outcome;
use crate::calibrate::methods::trajectory::estimate;
use crate::calibrate::pipeline::{Calibration, Method};
use crate::calibrate::report::{controller_params, json_report, ros2_control_yaml, text_report};
use crate::calibrate::session::{self, Loaded};
use crate::calibrate::verify::agreement;
use anyhow::Result;
use std::io::Write;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub input: super::input::InputArgs,
    /// Trajectory-method intervals from a tuple file (stream of JSON objects `{"T", "phi_l",
    /// "phi_r", "sm": [dx, dy, dθ]}`); REC is optional then. With recordings too, the
    /// trajectory estimate comes from this file.
    #[arg(long, value_name = "FILE")]
    pub tuples: Option<PathBuf>,
    /// Print the report as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// Which estimate the written parameters come from.
    #[arg(long, value_enum, default_value = "heading")]
    pub method: MethodArg,
    /// Write a diff_drive_controller parameter file (YAML) for ros2_control.
    #[arg(long, value_name = "FILE.yaml")]
    pub ros2_control: Option<PathBuf>,
    /// Also write the ROS 1 diff_drive_controller keys into the --ros2-control file.
    #[arg(long)]
    pub ros1_keys: bool,
    /// Controller name in the parameter file.
    #[arg(long, default_value = "diff_drive_controller")]
    pub controller: String,
    /// Overwrite existing output files.
    #[arg(long)]
    pub force: bool,
    /// Seed for bootstrap intervals.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[command(flatten)]
    pub viz: super::viz::VizArgs,
    #[command(flatten)]
    pub fleet: super::results::ResultsArgs,
}

/// `--method`: the command line's names for [`Method`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum MethodArg {
    Heading,
    Umbmark,
    Trajectory,
    /// Wheels against the gyro over ordinary driving (no runs, no ground truth).
    Gyro,
}

impl From<MethodArg> for Method {
    fn from(m: MethodArg) -> Method {
        match m {
            MethodArg::Heading => Method::Heading,
            MethodArg::Umbmark => Method::Umbmark,
            MethodArg::Trajectory => Method::Trajectory,
            MethodArg::Gyro => Method::Gyro,
        }
    }
}

pub fn run_cmd(a: &Args) -> Result<Outcome> {
    if a.fleet.results.is_some() {
        return super::results::run(a);
    }
    let cfg = a.input.config()?;
    let g = cfg.robot.geometry();
    let tuples = match &a.tuples {
        Some(p) => Some((crate::calibrate::tuples::read(p)?, p.display().to_string())),
        None => None,
    };
    let sets = if a.input.rec.is_empty() && tuples.is_some() {
        Vec::new()
    } else {
        a.input.load(&cfg)?
    };
    // One analysis per recording set, or one from the tuple file alone.
    let mut analyses: Vec<(Calibration, Option<&Loaded>)> = Vec::new();
    for l in &sets {
        analyses.push((session::run(l, &cfg, a.seed), Some(l)));
    }
    if analyses.is_empty() {
        analyses.push((Calibration::empty(), None));
    }
    if let Some((iv, name)) = &tuples {
        for (c, _) in &mut analyses {
            c.trajectory = None;
            c.warnings
                .retain(|w| w.code != crate::diagnosis::Code::TrajectoryUnestimated);
            match estimate(iv, &g, name) {
                Ok(mut t) => {
                    t.source = format!("tuple file {name}: {} intervals", iv.len());
                    c.trajectory = Some(t);
                }
                Err(e) => c.warnings.push(crate::diagnosis::warn(
                    crate::diagnosis::Code::TrajectoryUnestimated,
                    e.to_string(),
                )),
            }
            c.agreement = agreement(
                c.trajectory.as_ref(),
                c.heading.as_ref(),
                c.umbmark.as_ref(),
            );
        }
    }
    let mut data_loss = false;
    let mut nothing = Vec::new();
    let mut json_out = Vec::new();
    for (c, l) in &analyses {
        let names: Vec<String> = match l {
            Some(l) => l.names.clone(),
            None => vec![a
                .tuples
                .as_ref()
                .map(|p| p.display().to_string())
                .unwrap_or_default()],
        };
        let (notes, warnings): (&[String], &[crate::diagnosis::Diagnosis]) = match l {
            Some(l) => (&l.notes, &l.warnings),
            None => (&[], &[]),
        };
        data_loss |= l.is_some_and(|l| l.data_loss);
        if c.heading.is_none()
            && c.umbmark.is_none()
            && c.nonsystematic.is_none()
            && c.trajectory.is_none()
            && c.gyro.is_none()
        {
            nothing.push(names.join(", "));
        }
        let params = controller_params(c, a.method.into(), &g);
        if let Some(path) = &a.ros2_control {
            match &params {
                Some(p) => {
                    let path = if analyses.len() > 1 {
                        suffixed(path, &names[0])
                    } else {
                        path.clone()
                    };
                    let text = ros2_control_yaml(p, &a.controller, a.ros1_keys);
                    crate::output::atomic::write_atomic(&path, a.force, |w| {
                        w.write_all(text.as_bytes()).map_err(Into::into)
                    })?;
                    eprintln!("wrote {}", path.display());
                }
                None => anyhow::bail!(
                    "no {:?} estimate, so no parameter file was written: {}",
                    a.method,
                    crate::diagnosis::Diagnoses::joined(&c.warnings)
                ),
            }
        }
        let opts = crate::calibrate::session::options(&cfg);
        if a.viz.wanted() {
            match l {
                Some(l) => {
                    let scene = crate::calibrate::scene::build(
                        c,
                        &l.signals,
                        &opts.belief,
                        &l.names.join(", "),
                    );
                    a.viz.emit(&scene, a.force)?;
                }
                None => {
                    // A tuple file alone: only the trajectory method's residuals to show.
                    let scene = crate::calibrate::scene::tuples_only(c, &names.join(", "));
                    a.viz.emit(&scene, a.force)?;
                }
            }
        }
        if a.json {
            let mut v = json_report(c, &names, notes, warnings, params.as_ref(), &opts.belief);
            if let Some(l) = l {
                v["clock_offsets"] = serde_json::to_value(&l.clock_offsets)?;
                v["frames"] = l.frames_json();
                v["grouping"] = serde_json::to_value(&l.grouping)?;
            }
            json_out.push(v);
        } else {
            out!(
                "{}",
                text_report(c, &names, notes, warnings, params.as_ref())
            );
        }
    }
    if a.json {
        let v = if json_out.len() == 1 {
            json_out.remove(0)
        } else {
            serde_json::Value::Array(json_out)
        };
        outln!("{}", serde_json::to_string_pretty(&v)?);
    }
    if !nothing.is_empty() {
        anyhow::bail!(
            "nothing could be estimated from {} (see the warnings in the report for what was found and what each method needs)",
            nothing.join("; ")
        );
    }
    Ok(if data_loss {
        Outcome::DataLoss
    } else {
        Outcome::Clean
    })
}

/// `out.yaml` + `rec.bag` → `out.rec.yaml` (one file per recording with --each).
fn suffixed(path: &std::path::Path, rec: &str) -> PathBuf {
    let stem = std::path::Path::new(rec)
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("rec");
    let mut p = path.to_path_buf();
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("yaml")
        .to_string();
    p.set_extension(format!("{stem}.{ext}"));
    p
}

pub fn run(a: &Args) -> Result<Outcome> {
    run_cmd(a)
}
