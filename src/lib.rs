//! odocal: offline odometry calibration of two-wheel differential-drive robots from ROS
//! recordings (MCAP, ROS1 bag, rosbag2). See ARCHITECTURE.md for the pipeline and code map.

pub mod api;
pub mod calibrate;
pub mod cli;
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
