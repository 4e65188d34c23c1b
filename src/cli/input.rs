//! Recording inputs shared by `calibrate`, `segment` and `replay`: paths, config, pooling.

use crate::calibrate::config::Config;
use crate::calibrate::session::Loaded;
use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Args, Debug, Clone)]
pub struct InputArgs {
    /// Recordings (MCAP, ROS1 bag, rosbag2 directory or storage file). Files whose time
    /// ranges overlap or follow each other are one recording; recordings far apart in time
    /// are pooled into one analysis unless --each is given. (`calibrate --tuples FILE`
    /// needs none.)
    pub rec: Vec<PathBuf>,
    /// Config file (TOML): geometry, role topics and field paths, segmentation overrides.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// One analysis per recording (files of one session still joined) instead of pooling.
    #[arg(long)]
    pub each: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    #[command(flatten)]
    pub window: WindowArgs,
}

/// How recordings are read: `--start S --end S` (a time window) and `--threads N`.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct WindowArgs {
    /// Read only from this time: seconds from the recording's first message (e.g. 120.5),
    /// or an absolute log time in ns since the epoch (13 digits or more). Chunks before it
    /// are not read.
    #[arg(long, value_name = "S")]
    pub start: Option<crate::ingest::TimePoint>,
    /// Read only up to this time (same forms as --start).
    #[arg(long, value_name = "S")]
    pub end: Option<crate::ingest::TimePoint>,
    /// Threads decompressing chunks, and formatting rows in `export` (default: all cores).
    /// Memory stays bounded (at most two decompressed chunks waiting per thread) and the
    /// messages are delivered in the same order whatever N.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=1024))]
    pub threads: Option<u32>,
}

impl WindowArgs {
    /// The time window as given.
    pub fn spec(&self) -> crate::ingest::WindowSpec {
        crate::ingest::WindowSpec {
            start: self.start,
            end: self.end,
        }
    }

    /// Sets the decompression threads of every later read (`--threads`; all cores without),
    /// and sizes the process's compute pool (export formatting) to the same number.
    pub fn set_threads(&self) {
        crate::ingest::set_default_threads(self.threads.map_or(0, |n| n as usize));
        if let Some(n) = self.threads {
            // Fails only when the pool already exists (a second call): then it keeps its size.
            let _ = rayon::ThreadPoolBuilder::new()
                .num_threads(n as usize)
                .build_global();
        }
    }

    /// Restricts a recording to the window (relative times from its own start) and sets
    /// its decompression threads.
    pub fn apply(&self, rec: &mut crate::ingest::Recording) -> Result<()> {
        self.set_threads();
        let w = self
            .spec()
            .resolve(rec.start_ns)
            .map_err(anyhow::Error::msg)?;
        rec.set_window(w);
        Ok(())
    }
}

impl InputArgs {
    pub fn config(&self) -> Result<Config> {
        load_config(&self.config)
    }

    /// Loads the recordings, pooled unless `each`.
    pub fn load(&self, cfg: &Config) -> Result<Vec<Loaded>> {
        if self.rec.is_empty() {
            anyhow::bail!("no recording given (REC...)");
        }
        self.window.set_threads();
        crate::calibrate::session::load_all_in(
            &self.rec,
            cfg,
            self.each,
            self.quiet,
            &self.window.spec(),
        )
    }
}

pub fn load_config(path: &Option<PathBuf>) -> Result<Config> {
    match path {
        Some(p) => Config::load(p),
        None => Ok(Config::default()),
    }
}
