//! Writes a simulated [`Session`] as a ROS 2 MCAP recording: profile `ros2`, zstd chunks,
//! `ros2msg` schemas with the full concatenated definitions, `cdr` channels, messages in
//! log-time order. The file appears atomically (temporary file in the same directory, then
//! rename).

use super::ros::{
    self, Header, Imu, JointState, Pose, PoseStamped, Quaternion, TfMessage, Time,
    TransformStamped, Vector3,
};
use super::session::{ImuSample, JointSample, PoseSample, Session, LEFT_JOINT, RIGHT_JOINT};
use super::spec::{EncoderLayout, MountingSpec};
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
pub const TF_STATIC_TOPIC: &str = "/tf_static";
pub const TF_TYPE: &str = "tf2_msgs/msg/TFMessage";
/// Frame ids.
pub const BASE_FRAME: &str = "base_link";
pub const IMU_FRAME: &str = "imu_link";
pub const MAP_FRAME: &str = "map";
pub const GROUND_TRUTH_FRAME: &str = "stargazer_link";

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

/// The topics, types and definitions of an encoder layout's channels: one, or the left
/// wheel's and the right's.
pub fn encoder_channels(layout: EncoderLayout) -> Vec<(&'static str, &'static str, String)> {
    let js = || (JOINT_TYPE, ros::joint_state_definition());
    let one = |topic, (ty, def): (&'static str, String)| vec![(topic, ty, def)];
    match layout {
        EncoderLayout::JointState | EncoderLayout::Velocity | EncoderLayout::MirroredLeft => {
            one(JOINT_TOPIC, js())
        }
        EncoderLayout::TwoTopics => vec![
            (
                "/wheel_left/joint_states",
                JOINT_TYPE,
                ros::joint_state_definition(),
            ),
            (
                "/wheel_right/joint_states",
                JOINT_TYPE,
                ros::joint_state_definition(),
            ),
        ],
        EncoderLayout::Int16Wrap => vec![
            ("/lwheel", "std_msgs/msg/Int16", ros::int16_definition()),
            ("/rwheel", "std_msgs/msg/Int16", ros::int16_definition()),
        ],
        EncoderLayout::Turtlebot3 => one(
            "/sensor_state",
            (
                "turtlebot3_msgs/msg/SensorState",
                ros::turtlebot3_sensor_state_definition(),
            ),
        ),
        EncoderLayout::Kobuki => one(
            "/mobile_base/sensors/core",
            (
                "kobuki_msgs/msg/SensorState",
                ros::kobuki_sensor_state_definition(),
            ),
        ),
    }
}

/// How much later than the left wheel's message the right's is recorded in a layout with
/// one topic per wheel, ns (`None`: one topic).
fn right_delay_ns(layout: EncoderLayout) -> Option<u64> {
    match layout {
        EncoderLayout::TwoTopics => Some(0),
        EncoderLayout::Int16Wrap => Some(1_000_000),
        _ => None,
    }
}

/// Writes one encoder sample in `layout` on `channels` at `log_time`: both wheels (`side`
/// `None`) or one wheel's topic (`Some(0)` left, `Some(1)` right).
fn write_encoder<W: Write + Seek>(
    w: &mut Ros2Writer<W>,
    (layout, channels): (EncoderLayout, &[u16]),
    s: &JointSample,
    side: Option<usize>,
    log_time: u64,
) -> Result<()> {
    use super::session::wrap_counter;
    let header = Header {
        stamp: Time::from_ns(s.stamp_ns),
        frame_id: BASE_FRAME.into(),
    };
    let ch = channels[side.unwrap_or(0)];
    match (layout, side) {
        (EncoderLayout::TwoTopics, Some(k)) => {
            let msg = JointState {
                header,
                name: vec![[LEFT_JOINT, RIGHT_JOINT][k].to_string()],
                position: vec![s.position[k]],
                velocity: vec![s.velocity[k]],
                effort: vec![],
            };
            w.write(ch, log_time, &msg)
        }
        (EncoderLayout::Int16Wrap, Some(k)) => w.write(
            ch,
            log_time,
            &ros::Int16 {
                data: wrap_counter(s.ticks[k], 16) as i16,
            },
        ),
        (EncoderLayout::Velocity, _) => {
            let mut msg = joint_state(s);
            msg.position.clear();
            w.write(ch, log_time, &msg)
        }
        (EncoderLayout::MirroredLeft, _) => {
            let mut m = *s;
            m.position[0] = -m.position[0];
            m.velocity[0] = -m.velocity[0];
            w.write(ch, log_time, &joint_state(&m))
        }
        (EncoderLayout::Turtlebot3, _) => w.write(ch, log_time, &turtlebot3_state(s, header)),
        (EncoderLayout::Kobuki, _) => w.write(ch, log_time, &kobuki_state(s, header)),
        _ => w.write(ch, log_time, &joint_state(s)),
    }
}

/// The TurtleBot3 SensorState of a sample: int32 counters, the rest idle.
fn turtlebot3_state(s: &JointSample, header: Header) -> ros::Turtlebot3SensorState {
    let c = |k: usize| super::session::wrap_counter(s.ticks[k], 32) as i32;
    ros::Turtlebot3SensorState {
        header,
        bumper: 0,
        cliff: 0.0,
        sonar: 0.0,
        illumination: 0.0,
        led: 0,
        button: 0,
        torque: true,
        left_encoder: c(0),
        right_encoder: c(1),
        battery: 12.1,
    }
}

/// The Kobuki SensorState of a sample: uint16 counters (they wrap every 65 536), the rest
/// idle.
fn kobuki_state(s: &JointSample, header: Header) -> ros::KobukiSensorState {
    ros::KobukiSensorState {
        header,
        time_stamp: ((s.stamp_ns / 1_000_000) % 65_536) as u16,
        bumper: 0,
        wheel_drop: 0,
        cliff: 0,
        left_encoder: s.ticks[0] as u16,
        right_encoder: s.ticks[1] as u16,
        left_pwm: 0,
        right_pwm: 0,
        buttons: 0,
        charger: 0,
        battery: 160,
        bottom: vec![0, 0, 0],
        current: vec![0, 0],
        over_current: 0,
        digital_input: 0,
        analog_input: vec![0, 0, 0, 0],
    }
}

/// The Imu message of a sample from an IMU mounted as `m` says: with a mounting, the robot's
/// rates (x, y from the sample's own noise, z its yaw rate) rotated into imu_link,
/// `ω_imu = Rᵀ·ω_base`; without one, [`imu`].
pub fn imu_mounted(s: &ImuSample, m: &MountingSpec) -> Imu {
    let mut msg = imu(s);
    if let Some(rpy) = m.imu_rpy_deg {
        let r = crate::frames::rotation_from_rpy_deg(rpy);
        let w = r.inverse() * nalgebra::Vector3::new(s.body_xy[0], s.body_xy[1], s.yaw_rate);
        msg.angular_velocity = Vector3 {
            x: w.x,
            y: w.y,
            z: w.z,
        };
        let g = r.inverse() * nalgebra::Vector3::new(0.0, 0.0, 9.80665);
        msg.linear_acceleration = Vector3 {
            x: g.x,
            y: g.y,
            z: g.z,
        };
    }
    msg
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

/// The simulator's one MCAP writer: profile `ros2`, zstd chunks, `ros2msg` schemas, `cdr`
/// channels, a sequence number per channel. Both session writers ([`write_mcap`] and
/// [`super::free_drive::FreeDrive::write_mcap`]) go through it.
pub struct Ros2Writer<W: Write + Seek> {
    w: mcap::Writer<W>,
    seq: BTreeMap<u16, u32>,
}

impl<W: Write + Seek> Ros2Writer<W> {
    pub fn new(sink: W) -> Result<Self> {
        let w = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("odocal ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .create(sink)
            .context("starting the MCAP writer")?;
        Ok(Ros2Writer {
            w,
            seq: BTreeMap::new(),
        })
    }

    /// A channel for `topic` of type `ty` (`pkg/msg/Type`) with its full definition text.
    pub fn channel(&mut self, ty: &str, definition: &str, topic: &str) -> Result<u16> {
        let schema = self.w.add_schema(ty, "ros2msg", definition.as_bytes())?;
        let id = self.w.add_channel(schema, topic, "cdr", &BTreeMap::new())?;
        self.seq.insert(id, 0);
        Ok(id)
    }

    /// Writes one message (CDR-encoded) at `log_time` (also its publish time).
    pub fn write<T: serde::Serialize>(
        &mut self,
        channel: u16,
        log_time: u64,
        msg: &T,
    ) -> Result<()> {
        let data = ros::encode(msg).context("CDR encoding")?;
        let s = self.seq.entry(channel).or_insert(0);
        *s += 1;
        self.w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: channel,
                sequence: *s,
                log_time,
                publish_time: log_time,
            },
            &data,
        )?;
        Ok(())
    }

    /// Writes `/tf_static` with the given transforms (parent, child, translation, rotation),
    /// one message at `log_time`.
    pub fn tf_static(
        &mut self,
        log_time: u64,
        transforms: &[(&str, &str, Vector3, Quaternion)],
    ) -> Result<()> {
        let ch = self.channel(TF_TYPE, &ros::tf_message_definition(), TF_STATIC_TOPIC)?;
        let msg = TfMessage {
            transforms: transforms
                .iter()
                .map(|(parent, child, t, q)| TransformStamped {
                    header: Header {
                        stamp: Time::from_ns(log_time),
                        frame_id: parent.to_string(),
                    },
                    child_frame_id: child.to_string(),
                    transform: ros::Transform {
                        translation: *t,
                        rotation: *q,
                    },
                })
                .collect(),
        };
        self.write(ch, log_time, &msg)
    }

    pub fn finish(mut self) -> Result<()> {
        self.w.finish().context("finishing the MCAP file")?;
        Ok(())
    }
}

/// Where the simulator puts the IMU on base_link (translation only; its rotation is the
/// session's mounting).
pub const IMU_OFFSET_M: [f64; 3] = [0.05, 0.0, 0.12];

/// The `/tf_static` transforms the session declares (empty when it declares none).
pub fn static_transforms(
    m: &MountingSpec,
) -> Vec<(&'static str, &'static str, Vector3, Quaternion)> {
    let mut out = Vec::new();
    if let (true, Some(rpy)) = (m.declare_imu, m.imu_rpy_deg) {
        let q = crate::frames::rotation_from_rpy_deg(m.imu_declared_rpy_deg.unwrap_or(rpy));
        let [x, y, z] = IMU_OFFSET_M;
        out.push((
            BASE_FRAME,
            IMU_FRAME,
            Vector3 { x, y, z },
            Quaternion {
                x: q.i,
                y: q.j,
                z: q.k,
                w: q.w,
            },
        ));
    }
    if let (true, Some(l)) = (m.declare_ground_truth, m.gt_lever_arm_m) {
        let [x, y] = m.gt_declared_lever_arm_m.unwrap_or(l);
        out.push((
            BASE_FRAME,
            GROUND_TRUTH_FRAME,
            Vector3 { x, y, z: 0.4 },
            Quaternion::from_yaw(0.0),
        ));
    }
    if let Some([x, y]) = m.gps_antenna_m {
        out.push((
            BASE_FRAME,
            super::free_drive::GPS_FRAME,
            Vector3 { x, y, z: 0.6 },
            Quaternion::from_yaw(0.0),
        ));
    }
    out
}

/// Writes the session as MCAP into any seekable sink and returns the counts.
pub fn write_mcap<W: Write + Seek>(session: &Session, sink: W) -> Result<Counts> {
    let mut w = Ros2Writer::new(sink)?;
    let layout = session.script.spec.encoder.layout;
    let ch_enc: Vec<u16> = encoder_channels(layout)
        .iter()
        .map(|(topic, ty, def)| w.channel(ty, def, topic))
        .collect::<Result<_>>()?;
    let ch_imu = w.channel(IMU_TYPE, &ros::imu_definition(), IMU_TOPIC)?;
    // Without ground truth (`--no-ground-truth`) its topic is not in the file at all; the id
    // is then never written (the session has no ground-truth samples).
    let ch_pose = if session.script.spec.ground_truth.published {
        w.channel(POSE_TYPE, &ros::pose_stamped_definition(), POSE_TOPIC)?
    } else {
        u16::MAX
    };
    let mounting = session.script.spec.mounting;
    let tf = static_transforms(&mounting);
    if !tf.is_empty() {
        // Latched: one message before everything else.
        let first = [
            session.joints.first().map(|s| s.log_time_ns),
            session.imu.first().map(|s| s.log_time_ns),
            session.ground_truth.first().map(|s| s.log_time_ns),
        ]
        .into_iter()
        .flatten()
        .min()
        .unwrap_or(session.script.start_ns);
        w.tf_static(first, &tf)?;
    }

    write_messages(&mut w, session, (&ch_enc, [ch_imu, ch_pose]))?;
    w.finish()?;
    Ok(Counts {
        joint_states: session.joints.len(),
        imu: session.imu.len(),
        stargazer_pose: session.ground_truth.len(),
    })
}

/// The session's messages in log-time order: (log time, stream 0 encoders (the left wheel's
/// when each has its topic) / 1 IMU / 2 ground truth / 3 the right wheel's, index in the
/// stream); the sorted-by-sample-time streams merged by log time.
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
    if let Some(d) = right_delay_ns(session.script.spec.encoder.layout) {
        order.extend((session.joints.iter().enumerate()).map(|(i, s)| (s.log_time_ns + d, 3, i)));
    }
    order.sort_unstable();
    order
}

/// Writes every message of the session, in log-time order, to its channel (`channels`: the
/// encoders' (one, or left and right), IMU as mounted, ground truth).
fn write_messages<W: Write + Seek>(
    w: &mut Ros2Writer<W>,
    session: &Session,
    (ch_enc, channels): (&[u16], [u16; 2]),
) -> Result<()> {
    let [ch_imu, ch_pose] = channels;
    let mounting = session.script.spec.mounting;
    let layout = session.script.spec.encoder.layout;
    let per_side = ch_enc.len() == 2;
    for (log_time, topic, i) in log_order(session) {
        let enc = (layout, ch_enc);
        match topic {
            0 => write_encoder(w, enc, &session.joints[i], per_side.then_some(0), log_time)?,
            3 => write_encoder(w, enc, &session.joints[i], Some(1), log_time)?,
            1 => w.write(ch_imu, log_time, &imu_mounted(&session.imu[i], &mounting))?,
            _ => w.write(ch_pose, log_time, &pose_stamped(&session.ground_truth[i]))?,
        }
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

    #[test]
    fn a_mounted_imu_and_an_offset_sensor_are_written_and_declared() {
        use crate::sim::MountingSpec;
        let mut spec = SessionSpec::paper();
        spec.protocols.back_and_forth = 1;
        spec.protocols.line_m = 1.0;
        spec.protocols.squares = 0;
        spec.protocols.verification = 0;
        spec.protocols.standstill_s = 2.0;
        spec.ground_truth.position_sd_m = 0.0;
        spec.ground_truth.heading_sd_rad = 0.0;
        spec.ground_truth.outlier_prob = 0.0;
        let plain = simulate(&spec);
        spec.mounting = MountingSpec {
            imu_rpy_deg: Some([90.0, 0.0, 0.0]),
            gt_lever_arm_m: Some([0.2, -0.1]),
            declare_imu: true,
            declare_ground_truth: true,
            ..Default::default()
        };
        let s = simulate(&spec);
        // The motion and the z samples are those of the unmounted session.
        assert_eq!(s.joints, plain.joints);
        let k = s.imu.len() / 2;
        assert_eq!(s.imu[k].yaw_rate, plain.imu[k].yaw_rate);
        // Roll 90°: the robot's z is the IMU's y, its y the IMU's −z.
        let m = imu_mounted(&s.imu[k], &spec.mounting);
        assert!((m.angular_velocity.y - s.imu[k].yaw_rate).abs() < 1e-15);
        assert!((m.angular_velocity.z + s.imu[k].body_xy[1]).abs() < 1e-15);
        assert!((m.linear_acceleration.y - 9.80665).abs() < 1e-12);
        // The ground truth is the sensor's pose: axle + R(θ)·l.
        let g = &s.ground_truth[s.ground_truth.len() / 2];
        let p = s.true_pose_at(g.stamp_ns);
        let (sn, c) = p.theta.sin_cos();
        let axle = (
            g.pose.x - (0.2 * c + 0.1 * sn),
            g.pose.y - (0.2 * sn - 0.1 * c),
        );
        assert!(
            (axle.0 - p.x).abs() < 1e-3 && (axle.1 - p.y).abs() < 1e-3,
            "{axle:?} vs {p:?}"
        );
        let mut buf = std::io::Cursor::new(Vec::new());
        write_mcap(&s, &mut buf).unwrap();
        let bytes = buf.into_inner();
        let tf: Vec<_> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| m.unwrap())
            .filter(|m| m.channel.topic == TF_STATIC_TOPIC)
            .collect();
        assert_eq!(tf.len(), 1);
        let schema = tf[0].channel.schema.clone().unwrap();
        let defs = crate::msg::MsgDefs::parse(
            &schema.name,
            std::str::from_utf8(&schema.data).unwrap(),
            crate::msg::Dialect::from_schema_encoding(&schema.encoding).unwrap(),
        )
        .unwrap();
        let v = crate::msg::Decoder::new(&defs, crate::msg::Wire::Cdr)
            .unwrap()
            .decode(&tf[0].data)
            .unwrap();
        let Some(crate::msg::Value::Array(list)) = v.get("transforms") else {
            panic!("{v:?}");
        };
        let field = |t: &crate::msg::Value, path: &[&str]| -> crate::msg::Value {
            path.iter().try_fold(t, |v, k| v.get(k)).cloned().unwrap()
        };
        let num = |t: &crate::msg::Value, path: &[&str]| field(t, path).as_f64().unwrap();
        let child = |t: &crate::msg::Value| match field(t, &["child_frame_id"]) {
            crate::msg::Value::String(s) => s,
            other => panic!("{other:?}"),
        };
        assert_eq!(list.len(), 2);
        assert_eq!(
            [child(&list[0]), child(&list[1])],
            [IMU_FRAME, GROUND_TRUTH_FRAME]
        );
        let q = ["x", "y", "z", "w"].map(|k| num(&list[0], &["transform", "rotation", k]));
        let r = crate::frames::Transform::from_tf([0.0; 3], q)
            .unwrap()
            .rotation;
        assert_eq!(crate::frames::rpy_deg(&r), [90.0, 0.0, 0.0]);
        let t = ["x", "y"].map(|k| num(&list[1], &["transform", "translation", k]));
        assert_eq!(t, [0.2, -0.1]);
        // Undeclared: no /tf_static.
        spec.mounting.declare_imu = false;
        spec.mounting.declare_ground_truth = false;
        assert!(static_transforms(&spec.mounting).is_empty());
    }
}
