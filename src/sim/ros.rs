//! The ROS 2 messages the simulator writes, as serde structs that the `cdr` crate encodes the
//! way ROS 2 does (XCDR1, little-endian, 4-byte encapsulation header `00 01 00 00`, every
//! primitive aligned to its size relative to the end of that header), and their `ros2msg`
//! definition texts in the concatenated form rosbag2/rosbags store in MCAP schemas.

use serde::Serialize;

/// builtin_interfaces/msg/Time.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// Splits nanoseconds since the epoch into (sec, nanosec). Saturates at i32::MAX seconds.
    pub fn from_ns(ns: u64) -> Time {
        let sec = (ns / 1_000_000_000).min(i32::MAX as u64) as i32;
        Time {
            sec,
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }
}

/// std_msgs/msg/Header.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// sensor_msgs/msg/JointState.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

/// std_msgs/msg/Int16 (no header: stamped by log time).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Int16 {
    pub data: i16,
}

/// turtlebot3_msgs/msg/SensorState (its constants are not on the wire).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Turtlebot3SensorState {
    pub header: Header,
    pub bumper: u8,
    pub cliff: f32,
    pub sonar: f32,
    pub illumination: f32,
    pub led: u8,
    pub button: u8,
    pub torque: bool,
    pub left_encoder: i32,
    pub right_encoder: i32,
    pub battery: f32,
}

/// kobuki_msgs/msg/SensorState (its constants are not on the wire).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct KobukiSensorState {
    pub header: Header,
    pub time_stamp: u16,
    pub bumper: u8,
    pub wheel_drop: u8,
    pub cliff: u8,
    pub left_encoder: u16,
    pub right_encoder: u16,
    pub left_pwm: i8,
    pub right_pwm: i8,
    pub buttons: u8,
    pub charger: u8,
    pub battery: u8,
    pub bottom: Vec<u16>,
    pub current: Vec<u8>,
    pub over_current: u8,
    pub digital_input: u16,
    pub analog_input: Vec<u16>,
}

/// geometry_msgs/msg/Quaternion.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Quaternion {
    /// Rotation by `yaw` rad about +z.
    pub fn from_yaw(yaw: f64) -> Quaternion {
        let (s, c) = (0.5 * yaw).sin_cos();
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: s,
            w: c,
        }
    }
}

/// geometry_msgs/msg/Vector3 (also used for geometry_msgs/msg/Point, same layout).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// sensor_msgs/msg/Imu.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Imu {
    pub header: Header,
    pub orientation: Quaternion,
    pub orientation_covariance: [f64; 9],
    pub angular_velocity: Vector3,
    pub angular_velocity_covariance: [f64; 9],
    pub linear_acceleration: Vector3,
    pub linear_acceleration_covariance: [f64; 9],
}

/// geometry_msgs/msg/Pose.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

/// geometry_msgs/msg/PoseStamped.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PoseStamped {
    pub header: Header,
    pub pose: Pose,
}

/// sensor_msgs/msg/NavSatStatus.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct NavSatStatus {
    pub status: i8,
    pub service: u16,
}

/// sensor_msgs/msg/NavSatFix.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NavSatFix {
    pub header: Header,
    pub status: NavSatStatus,
    pub latitude: f64,
    pub longitude: f64,
    pub altitude: f64,
    pub position_covariance: [f64; 9],
    pub position_covariance_type: u8,
}

/// geometry_msgs/msg/Transform.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Transform {
    pub translation: Vector3,
    pub rotation: Quaternion,
}

/// geometry_msgs/msg/TransformStamped.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub transform: Transform,
}

/// tf2_msgs/msg/TFMessage.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TfMessage {
    pub transforms: Vec<TransformStamped>,
}

/// Encodes a message as a ROS 2 CDR payload (with the `00 01 00 00` header).
pub fn encode<T: Serialize>(msg: &T) -> Result<Vec<u8>, cdr::Error> {
    cdr::serialize::<_, _, cdr::CdrLe>(msg, cdr::Infinite)
}

const SEP: &str =
    "================================================================================\n";

const TIME: &str = "int32 sec\nuint32 nanosec\n";
const HEADER: &str = "builtin_interfaces/Time stamp\nstring frame_id\n";
const QUATERNION: &str = "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n";
const VECTOR3: &str = "float64 x\nfloat64 y\nfloat64 z\n";

/// Joins a top-level definition with its dependencies (`(type, text)` in order), as rosbags'
/// `generate_msgdef(…, ros_version=2)` and rosbag2 do: each dependency follows a line of 80
/// `=` and a `MSG: pkg/Type` line.
fn concat(top: &str, deps: &[(&str, &str)]) -> String {
    let mut s = String::from(top);
    for (name, text) in deps {
        s.push_str(SEP);
        s.push_str("MSG: ");
        s.push_str(name);
        s.push('\n');
        s.push_str(text);
    }
    s
}

/// Full `ros2msg` schema text of sensor_msgs/msg/JointState.
pub fn joint_state_definition() -> String {
    concat(
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
        &[
            ("std_msgs/Header", HEADER),
            ("builtin_interfaces/Time", TIME),
        ],
    )
}

/// Full `ros2msg` schema text of std_msgs/msg/Int16.
pub fn int16_definition() -> String {
    "int16 data\n".to_string()
}

/// Full `ros2msg` schema text of turtlebot3_msgs/msg/SensorState (constants left out).
pub fn turtlebot3_sensor_state_definition() -> String {
    concat(
        "std_msgs/Header header\nuint8 bumper\nfloat32 cliff\nfloat32 sonar\nfloat32 illumination\n\
         uint8 led\nuint8 button\nbool torque\nint32 left_encoder\nint32 right_encoder\nfloat32 battery\n",
        &[
            ("std_msgs/Header", HEADER),
            ("builtin_interfaces/Time", TIME),
        ],
    )
}

/// Full `ros2msg` schema text of kobuki_msgs/msg/SensorState (constants left out).
pub fn kobuki_sensor_state_definition() -> String {
    concat(
        "std_msgs/Header header\nuint16 time_stamp\nuint8 bumper\nuint8 wheel_drop\nuint8 cliff\n\
         uint16 left_encoder\nuint16 right_encoder\nint8 left_pwm\nint8 right_pwm\nuint8 buttons\n\
         uint8 charger\nuint8 battery\nuint16[] bottom\nuint8[] current\nuint8 over_current\n\
         uint16 digital_input\nuint16[] analog_input\n",
        &[
            ("std_msgs/Header", HEADER),
            ("builtin_interfaces/Time", TIME),
        ],
    )
}

/// Full `ros2msg` schema text of sensor_msgs/msg/Imu.
pub fn imu_definition() -> String {
    concat(
        "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\n\
         geometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\n\
         geometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n",
        &[
            ("std_msgs/Header", HEADER),
            ("builtin_interfaces/Time", TIME),
            ("geometry_msgs/Quaternion", QUATERNION),
            ("geometry_msgs/Vector3", VECTOR3),
        ],
    )
}

/// Full `ros2msg` schema text of sensor_msgs/msg/NavSatFix (with its constants, as the
/// upstream definition has them).
pub fn nav_sat_fix_definition() -> String {
    concat(
        "std_msgs/Header header\nsensor_msgs/NavSatStatus status\nfloat64 latitude\nfloat64 longitude\n\
         float64 altitude\nfloat64[9] position_covariance\nuint8 COVARIANCE_TYPE_UNKNOWN=0\n\
         uint8 COVARIANCE_TYPE_APPROXIMATED=1\nuint8 COVARIANCE_TYPE_DIAGONAL_KNOWN=2\n\
         uint8 COVARIANCE_TYPE_KNOWN=3\nuint8 position_covariance_type\n",
        &[
            ("std_msgs/Header", HEADER),
            ("builtin_interfaces/Time", TIME),
            (
                "sensor_msgs/NavSatStatus",
                "int8 STATUS_NO_FIX=-1\nint8 STATUS_FIX=0\nint8 STATUS_SBAS_FIX=1\nint8 STATUS_GBAS_FIX=2\n\
                 int8 status\nuint16 SERVICE_GPS=1\nuint16 SERVICE_GLONASS=2\nuint16 SERVICE_COMPASS=4\n\
                 uint16 SERVICE_GALILEO=8\nuint16 service\n",
            ),
        ],
    )
}

/// Full `ros2msg` schema text of geometry_msgs/msg/PoseStamped.
pub fn pose_stamped_definition() -> String {
    concat(
        "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
        &[
            ("std_msgs/Header", HEADER),
            ("builtin_interfaces/Time", TIME),
            (
                "geometry_msgs/Pose",
                "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
            ),
            ("geometry_msgs/Point", VECTOR3),
            ("geometry_msgs/Quaternion", QUATERNION),
        ],
    )
}

/// Full `ros2msg` schema text of tf2_msgs/msg/TFMessage.
pub fn tf_message_definition() -> String {
    concat(
        "geometry_msgs/TransformStamped[] transforms\n",
        &[
            (
                "geometry_msgs/TransformStamped",
                "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n",
            ),
            ("std_msgs/Header", HEADER),
            ("builtin_interfaces/Time", TIME),
            (
                "geometry_msgs/Transform",
                "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n",
            ),
            ("geometry_msgs/Vector3", VECTOR3),
            ("geometry_msgs/Quaternion", QUATERNION),
        ],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_and_alignment_by_hand() {
        let h = Header {
            stamp: Time { sec: 1, nanosec: 2 },
            frame_id: "map".into(),
        };
        let p = PoseStamped {
            header: h,
            pose: Pose {
                position: Vector3 {
                    x: 1.0,
                    y: 0.0,
                    z: 0.0,
                },
                orientation: Quaternion::from_yaw(0.0),
            },
        };
        let b = encode(&p).unwrap();
        assert_eq!(&b[..4], &[0, 1, 0, 0]);
        // sec, nanosec, strlen 4, "map\0" → 16 bytes, already 8-aligned; then x = 1.0.
        assert_eq!(&b[4..8], &1i32.to_le_bytes());
        assert_eq!(&b[12..16], &4u32.to_le_bytes());
        assert_eq!(&b[16..20], b"map\0");
        assert_eq!(&b[20..28], &1.0f64.to_le_bytes());
        assert_eq!(b.len(), 4 + 16 + 7 * 8);
    }

    #[test]
    fn odd_frame_id_is_padded_to_eight() {
        let h = Header {
            stamp: Time::from_ns(1_500_000_000),
            frame_id: "imu".into(),
        };
        let j = JointState {
            header: h,
            name: vec!["a".into()],
            position: vec![2.0],
            velocity: vec![],
            effort: vec![],
        };
        let b = encode(&j).unwrap();
        // 16 (header) + 4 (count) + 4 (len) + 2 ("a\0") = 26 → pad to 28 for the position
        // count, then 32 is 8-aligned for the f64.
        assert_eq!(&b[4 + 26..4 + 28], &[0, 0]);
        assert_eq!(&b[4 + 28..4 + 32], &1u32.to_le_bytes());
        assert_eq!(&b[4 + 32..4 + 40], &2.0f64.to_le_bytes());
    }

    #[test]
    fn definitions_have_rosbags_layout() {
        let d = joint_state_definition();
        assert!(d.starts_with("std_msgs/Header header\n"));
        assert!(d.contains(&format!(
            "\n{}MSG: std_msgs/Header\n",
            "=".repeat(80) + "\n"
        )));
        assert!(d.ends_with("uint32 nanosec\n"));
    }
}
