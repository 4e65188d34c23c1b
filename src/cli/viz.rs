//! Flags shared by the commands that can show their result in Rerun or as plots.

use crate::output::Scene;
use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Args, Debug, Default, Clone)]
pub struct VizArgs {
    /// Start a Rerun viewer and stream the result to it (needs `rerun` on PATH:
    /// `pip install rerun-sdk==0.36.3`).
    #[arg(long)]
    pub rerun_spawn: bool,
    /// Stream to a running Rerun viewer (default rerun+http://127.0.0.1:9876/proxy).
    #[arg(long, value_name = "URL", num_args = 0..=1, default_missing_value = "")]
    pub rerun_connect: Option<String>,
    /// Save the Rerun recording to an .rrd file.
    #[arg(long, value_name = "FILE.rrd")]
    pub rerun_save: Option<PathBuf>,
    /// Write SVG figures into this directory.
    #[arg(long, value_name = "DIR")]
    pub plot: Option<PathBuf>,
}

impl VizArgs {
    pub fn wanted(&self) -> bool {
        self.rerun_spawn
            || self.rerun_connect.is_some()
            || self.rerun_save.is_some()
            || self.plot.is_some()
    }

    /// Sends the scene wherever the flags say.
    pub fn emit(&self, scene: &Scene, force: bool) -> Result<()> {
        if let Some(dir) = &self.plot {
            let files = crate::output::plots::write_plots(scene, dir, force)?;
            eprintln!("wrote {} figure(s) to {}", files.len(), dir.display());
        }
        let rerun = self.rerun_spawn || self.rerun_connect.is_some() || self.rerun_save.is_some();
        if !rerun {
            return Ok(());
        }
        #[cfg(feature = "viz")]
        {
            use crate::output::rerun_log::{log_scene, RerunTarget};
            if let Some(p) = &self.rerun_save {
                log_scene(scene, &RerunTarget::Save(p.clone()), force)?;
                eprintln!("wrote {}", p.display());
            }
            if let Some(url) = &self.rerun_connect {
                let url = (!url.is_empty()).then(|| url.clone());
                log_scene(scene, &RerunTarget::Connect(url), force)?;
            }
            if self.rerun_spawn {
                log_scene(scene, &RerunTarget::Spawn, force)?;
            }
            Ok(())
        }
        #[cfg(not(feature = "viz"))]
        {
            anyhow::bail!(
                "{} (the viewer itself: `pip install rerun-sdk==0.36.3`)",
                crate::features::missing(
                    "Rerun logging (--rerun-spawn, --rerun-connect, --rerun-save)",
                    "viz"
                )
            )
        }
    }
}
