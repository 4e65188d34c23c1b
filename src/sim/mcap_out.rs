//! Writes a simulated [`Session`] as a ROS 2 MCAP recording: profile `ros2`, zstd chunks,
//! `ros2msg` schemas with the full concatenated definitions, `cdr` channels, messages in
//! log-time order. The file appears atomically (temporary file in the same directory, then
//! rename).

use super::ros::{self, Header, Imu, JointState, Pose, PoseStamped, Quaternion, Time, Vector3};
use super::session::{ImuSample, JointSample, PoseSample, Session, LEFT_JOINT, RIGHT_JOINT};
use anyhow::{Context, Result};
use std::collections::BTreeMap;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;

/// Topic names and types written by the simulator.
pub const JOINT_TOPIC: &str = "/joint_states";
pub const IMU_TOPIC: &str = "/imu";
pub const POSE_TOPIC: &str = "/stargazer/pose";
pub const JOINT_TYPE: &str = "sensor_msgs/msg/JointState";
pub const IMU_TYPE: &str = "sensor_msgs/msg/Imu";
pub const POSE_TYPE: &str = "geometry_msgs/msg/PoseStamped";
/// Frame ids.
pub const BASE_FRAME: &str = "base_link";
pub const IMU_FRAME: &str = "imu_link";
pub const MAP_FRAME: &str = "map";

/// Message counts per topic of a written file.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct Counts {
    pub joint_states: usize,
    pub imu: usize,
    pub stargazer_pose: usize,
}

/// The JointState message of a sample.
pub fn joint_state(s: &JointSample) -> JointState {
    let (order, idx) = if s.right_first {
        ([RIGHT_JOINT, LEFT_JOINT], [1, 0])
    } else {
        ([LEFT_JOINT, RIGHT_JOINT], [0, 1])
    };
    JointState {
        header: Header {
            stamp: Time::from_ns(s.stamp_ns),
            frame_id: BASE_FRAME.into(),
        },
        name: order.iter().map(|n| n.to_string()).collect(),
        position: idx.iter().map(|&i| s.position[i]).collect(),
        velocity: idx.iter().map(|&i| s.velocity[i]).collect(),
        effort: vec![],
    }
}

/// The Imu message of a sample: no orientation (`orientation_covariance[0] = -1`), z rate with its
/// variance, gravity on z.
pub fn imu(s: &ImuSample) -> Imu {
    let mut orientation_covariance = [0.0; 9];
    orientation_covariance[0] = -1.0;
    let var = (s.noise_sd * s.noise_sd).max(1e-12);
    let mut angular_velocity_covariance = [0.0; 9];
    angular_velocity_covariance[0] = var;
    angular_velocity_covariance[4] = var;
    angular_velocity_covariance[8] = var;
    // Gravity only; covariance 0 = "unknown" in sensor_msgs/Imu.
    let linear_acceleration_covariance = [0.0; 9];
    Imu {
        header: Header {
            stamp: Time::from_ns(s.stamp_ns),
            frame_id: IMU_FRAME.into(),
        },
        orientation: Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        },
        orientation_covariance,
        angular_velocity: Vector3 {
            x: 0.0,
            y: 0.0,
            z: s.yaw_rate,
        },
        angular_velocity_covariance,
        linear_acceleration: Vector3 {
            x: 0.0,
            y: 0.0,
            z: 9.80665,
        },
        linear_acceleration_covariance,
    }
}

/// The PoseStamped message of a ground-truth sample (frame `map`, z = 0).
pub fn pose_stamped(s: &PoseSample) -> PoseStamped {
    PoseStamped {
        header: Header {
            stamp: Time::from_ns(s.stamp_ns),
            frame_id: MAP_FRAME.into(),
        },
        pose: Pose {
            position: Vector3 {
                x: s.pose.x,
                y: s.pose.y,
                z: 0.0,
            },
            orientation: Quaternion::from_yaw(s.pose.theta),
        },
    }
}

/// Writes the session as MCAP into any seekable sink and returns the counts.
pub fn write_mcap<W: Write + Seek>(session: &Session, sink: W) -> Result<Counts> {
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .library(concat!("odocal ", env!("CARGO_PKG_VERSION")))
        .compression(Some(mcap::Compression::Zstd))
        .create(sink)
        .context("starting the MCAP writer")?;
    let meta = BTreeMap::new();
    let mut channel = |ty: &str, def: String, topic: &str| -> Result<u16> {
        let schema = w.add_schema(ty, "ros2msg", def.as_bytes())?;
        Ok(w.add_channel(schema, topic, "cdr", &meta)?)
    };
    let ch_joint = channel(JOINT_TYPE, ros::joint_state_definition(), JOINT_TOPIC)?;
    let ch_imu = channel(IMU_TYPE, ros::imu_definition(), IMU_TOPIC)?;
    let ch_pose = channel(POSE_TYPE, ros::pose_stamped_definition(), POSE_TOPIC)?;

    write_messages(&mut w, session, [ch_joint, ch_imu, ch_pose])?;
    w.finish().context("finishing the MCAP file")?;
    Ok(Counts {
        joint_states: session.joints.len(),
        imu: session.imu.len(),
        stargazer_pose: session.ground_truth.len(),
    })
}

/// The session's messages in log-time order: (log time, stream 0 joints / 1 IMU / 2 ground
/// truth, index in the stream); the three sorted-by-sample-time streams merged by log time.
fn log_order(session: &Session) -> Vec<(u64, u8, usize)> {
    let mut order: Vec<(u64, u8, usize)> =
        Vec::with_capacity(session.joints.len() + session.imu.len() + session.ground_truth.len());
    order.extend(
        session
            .joints
            .iter()
            .enumerate()
            .map(|(i, s)| (s.log_time_ns, 0, i)),
    );
    order.extend(
        session
            .imu
            .iter()
            .enumerate()
            .map(|(i, s)| (s.log_time_ns, 1, i)),
    );
    order.extend(
        session
            .ground_truth
            .iter()
            .enumerate()
            .map(|(i, s)| (s.log_time_ns, 2, i)),
    );
    order.sort_unstable();
    order
}

/// Writes every message of the session, in log-time order, to its channel (`channels`: joint
/// states, IMU, ground truth).
fn write_messages<W: Write + Seek>(
    w: &mut mcap::Writer<W>,
    session: &Session,
    channels: [u16; 3],
) -> Result<()> {
    let [ch_joint, ch_imu, ch_pose] = channels;
    let mut seq = [0u32; 3];
    for (log_time, topic, i) in log_order(session) {
        let (channel_id, data) = match topic {
            0 => (ch_joint, ros::encode(&joint_state(&session.joints[i]))),
            1 => (ch_imu, ros::encode(&imu(&session.imu[i]))),
            _ => (
                ch_pose,
                ros::encode(&pose_stamped(&session.ground_truth[i])),
            ),
        };
        let data = data.context("CDR encoding")?;
        let s = &mut seq[topic as usize];
        *s += 1;
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id,
                sequence: *s,
                log_time,
                publish_time: log_time,
            },
            &data,
        )?;
    }
    Ok(())
}

/// Writes `path` atomically through [`crate::output::atomic::write_atomic`] (temporary file
/// in the same directory, renamed on success, removed on failure; no overwrite without
/// `force`), returning what `fill` returns.
pub fn write_atomically<T>(
    path: &Path,
    force: bool,
    fill: impl FnOnce(&mut BufWriter<std::fs::File>) -> Result<T>,
) -> Result<T> {
    let mut value = None;
    crate::output::atomic::write_atomic(path, force, |w| {
        value = Some(fill(w)?);
        Ok(())
    })?;
    value.ok_or_else(|| anyhow::anyhow!("{}: nothing was written", path.display()))
}

/// Writes the session to an MCAP file atomically.
pub fn write_mcap_file(session: &Session, path: &Path, force: bool) -> Result<Counts> {
    write_atomically(path, force, |w| write_mcap(session, w))
        .with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::{simulate, SessionSpec};

    #[test]
    fn written_file_reads_back_in_log_time_order() {
        let mut spec = SessionSpec::paper();
        spec.protocols.back_and_forth = 1;
        spec.protocols.line_m = 1.0;
        spec.protocols.squares = 0;
        spec.protocols.verification = 0;
        spec.protocols.standstill_s = 2.0;
        let s = simulate(&spec);
        let mut buf = std::io::Cursor::new(Vec::new());
        let counts = write_mcap(&s, &mut buf).unwrap();
        let bytes = buf.into_inner();
        let mut last = 0;
        let mut n = [0usize; 3];
        let mut first_joint = None;
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            assert!(m.log_time >= last);
            last = m.log_time;
            let schema = m.channel.schema.as_ref().unwrap();
            assert_eq!(schema.encoding, "ros2msg");
            assert_eq!(m.channel.message_encoding, "cdr");
            match m.channel.topic.as_str() {
                JOINT_TOPIC => {
                    n[0] += 1;
                    first_joint.get_or_insert(m.data.into_owned());
                }
                IMU_TOPIC => n[1] += 1,
                POSE_TOPIC => n[2] += 1,
                t => panic!("unexpected topic {t}"),
            }
        }
        assert_eq!(n, [counts.joint_states, counts.imu, counts.stargazer_pose]);
        assert_eq!(n[0], s.joints.len());
        // Decoded by the dynamic decoder from the schema text written into the file (tested
        // byte for byte against rosbags), not by re-encoding: the encoder is checked, not
        // compared with itself.
        let first = first_joint.unwrap();
        let schema = mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| m.unwrap())
            .find(|m| m.channel.topic == JOINT_TOPIC)
            .and_then(|m| m.channel.schema.clone())
            .unwrap();
        let defs = crate::msg::MsgDefs::parse(
            &schema.name,
            std::str::from_utf8(&schema.data).unwrap(),
            crate::msg::Dialect::from_schema_encoding(&schema.encoding).unwrap(),
        )
        .unwrap();
        let v = crate::msg::Decoder::new(&defs, crate::msg::Wire::Cdr)
            .unwrap()
            .decode(&first)
            .unwrap();
        let j = &s.joints[0];
        let stamp = v.get("header").and_then(|h| h.get("stamp")).unwrap();
        let int = |f: &str| stamp.get(f).and_then(|x| x.as_f64()).unwrap() as u64;
        assert_eq!(int("sec") * 1_000_000_000 + int("nanosec"), j.stamp_ns);
        let nums = |f: &str| -> Vec<f64> {
            match v.get(f) {
                Some(crate::msg::Value::Array(a)) => {
                    a.iter().map(|x| x.as_f64().unwrap()).collect()
                }
                other => panic!("{f}: {other:?}"),
            }
        };
        assert_eq!(nums("position"), j.position.to_vec());
        assert_eq!(nums("velocity"), j.velocity.to_vec());
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert_eq!(
            summary.stats.unwrap().message_count as usize,
            n.iter().sum::<usize>()
        );
    }
}
