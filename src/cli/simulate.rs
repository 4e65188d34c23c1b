//! `odocal simulate`: simulate a calibration session and write it as a ROS 2 MCAP recording,
//! optionally with its ground-truth script as JSON (options and checks: `api::simulate`).

use super::Outcome;
pub use crate::api::simulate::SimulateOptions;
use anyhow::Result;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub options: SimulateOptions,
    /// Show the simulated session (ground truth, nominal odometry, runs) in Rerun or plots.
    #[command(flatten)]
    pub viz: super::viz::VizArgs,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &Args) -> Result<Outcome> {
    let o = &args.options;
    if o.fleet.fleet.is_some() {
        return super::fleet_sim::run(args);
    }
    if o.free_drive.free_drive {
        return super::free_drive::run(args);
    }
    let spec = o.spec();
    let (summary, session) = crate::sim::files::simulate_to_files_with_session(
        &spec,
        &o.out,
        o.truth.as_deref(),
        o.force,
    )?;
    let counts = summary.messages;
    let file_bytes = summary.file_bytes;
    if args.viz.wanted() {
        let signals = session.signals();
        let mut opt = crate::calibrate::pipeline::Options::new(spec.geometry);
        opt.belief = session.script.belief;
        opt.estimate = false;
        let c = crate::calibrate::pipeline::calibrate(&signals, &opt);
        let scene =
            crate::calibrate::scene::build(&c, &signals, &opt.belief, &o.out.display().to_string());
        args.viz.emit(&scene, o.force)?;
    }
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        outln!(
            "wrote {} ({:.1} MB): {:.1} s, {} runs, {} {}, /imu {}, /stargazer/pose {} messages ({:.1} s)",
            o.out.display(),
            file_bytes as f64 / 1e6,
            summary.duration_s,
            summary.runs,
            spec.encoder.layout.topics(),
            counts.joint_states,
            counts.imu,
            counts.stargazer_pose,
            summary.elapsed_s
        );
        if let Some(t) = &o.truth {
            outln!("wrote {}", t.display());
        }
    }
    Ok(Outcome::Clean)
}
