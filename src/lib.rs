//! odocal: offline odometry calibration of two-wheel differential-drive robots from ROS
//! recordings (MCAP, ROS1 bag, rosbag2). See ARCHITECTURE.md for the pipeline and code map.

pub mod api;
pub mod calibrate;
mod cli;
pub mod design;
pub mod diagnosis;
pub mod error;
pub mod estimate;
pub mod export;
pub mod features;
pub mod fleet;
pub mod frames;
pub mod ingest;
pub mod model;
pub mod msg;
pub mod output;
pub mod segment;
pub mod signals;
pub mod sim;
pub mod stats;

pub use error::{Error, ErrorKind};

/// Runs odocal's command line on `args` (the program name first) and returns the exit code:
/// what the `odocal` binary and the Python package's `odocal` command run. The command line
/// itself is private; libraries and the binding call [`api`]:
///
/// ```compile_fail
/// let _ = odocal::cli::main::<[&str; 1], &str>;
/// ```
pub fn run_cli<I, T>(args: I) -> i32
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    cli::main(args)
}
