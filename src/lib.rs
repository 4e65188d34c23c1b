//! odocal: offline odometry calibration of two-wheel differential-drive robots from ROS
//! recordings (MCAP, ROS1 bag, rosbag2). See ARCHITECTURE.md for the pipeline and code map.

pub mod calibrate;
pub mod cli;
pub mod design;
pub mod diagnosis;
pub mod estimate;
pub mod fleet;
pub mod gps_study;
pub mod gyro_study;
pub mod ingest;
pub mod model;
pub mod msg;
pub mod output;
pub mod segment;
pub mod signals;
pub mod sim;
pub mod stats;
