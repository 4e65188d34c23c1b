//! Built-in definitions of the standard messages odocal reads, for files that carry no
//! definition (Foxy–Humble rosbag2 `.db3` bags) or lack a dependency. Each entry is the
//! type's own `.msg` text (comments stripped); dependencies are looked up here as well.

use super::parse::Dialect;

const TIME: &str = "int32 sec\nuint32 nanosec\n";
const HEADER_ROS1: &str = "uint32 seq\ntime stamp\nstring frame_id\n";
const HEADER_ROS2: &str = "builtin_interfaces/Time stamp\nstring frame_id\n";
const XYZ: &str = "float64 x\nfloat64 y\nfloat64 z\n";
const QUAT_ROS1: &str = "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n";
const QUAT_ROS2: &str = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n";
const POSE: &str = "Point position\nQuaternion orientation\n";
const POSE_STAMPED: &str = "std_msgs/Header header\nPose pose\n";
const POSE_COV: &str = "Pose pose\nfloat64[36] covariance\n";
const POSE_COV_STAMPED: &str = "std_msgs/Header header\nPoseWithCovariance pose\n";
const TWIST: &str = "Vector3 linear\nVector3 angular\n";
const TWIST_STAMPED: &str = "std_msgs/Header header\nTwist twist\n";
const TWIST_COV: &str = "Twist twist\nfloat64[36] covariance\n";
const TRANSFORM: &str = "Vector3 translation\nQuaternion rotation\n";
const TRANSFORM_STAMPED: &str =
    "std_msgs/Header header\nstring child_frame_id\nTransform transform\n";
const JOINT_STATE: &str = "std_msgs/Header header\nstring[] name\nfloat64[] position\n\
                           float64[] velocity\nfloat64[] effort\n";
const IMU: &str = "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\n\
                   float64[9] orientation_covariance\ngeometry_msgs/Vector3 angular_velocity\n\
                   float64[9] angular_velocity_covariance\n\
                   geometry_msgs/Vector3 linear_acceleration\n\
                   float64[9] linear_acceleration_covariance\n";
const ODOMETRY: &str = "std_msgs/Header header\nstring child_frame_id\n\
                        geometry_msgs/PoseWithCovariance pose\n\
                        geometry_msgs/TwistWithCovariance twist\n";
const NAV_SAT_STATUS: &str = "int8 STATUS_NO_FIX=-1\nint8 STATUS_FIX=0\nint8 STATUS_SBAS_FIX=1\n\
                              int8 STATUS_GBAS_FIX=2\nint8 status\nuint16 SERVICE_GPS=1\n\
                              uint16 SERVICE_GLONASS=2\nuint16 SERVICE_COMPASS=4\n\
                              uint16 SERVICE_GALILEO=8\nuint16 service\n";
const NAV_SAT_FIX: &str = "std_msgs/Header header\nsensor_msgs/NavSatStatus status\n\
                           float64 latitude\nfloat64 longitude\nfloat64 altitude\n\
                           float64[9] position_covariance\n\
                           uint8 COVARIANCE_TYPE_UNKNOWN=0\nuint8 COVARIANCE_TYPE_APPROXIMATED=1\n\
                           uint8 COVARIANCE_TYPE_DIAGONAL_KNOWN=2\nuint8 COVARIANCE_TYPE_KNOWN=3\n\
                           uint8 position_covariance_type\n";
/// turtlebot3_msgs/SensorState (constants left out: they are not on the wire).
const TURTLEBOT3_SENSOR_STATE: &str = "std_msgs/Header header\nuint8 bumper\nfloat32 cliff\n\
                                       float32 sonar\nfloat32 illumination\nuint8 led\n\
                                       uint8 button\nbool torque\nint32 left_encoder\n\
                                       int32 right_encoder\nfloat32 battery\n";
/// kobuki_msgs/SensorState (constants left out).
const KOBUKI_SENSOR_STATE: &str = "std_msgs/Header header\nuint16 time_stamp\nuint8 bumper\n\
                                   uint8 wheel_drop\nuint8 cliff\nuint16 left_encoder\n\
                                   uint16 right_encoder\nint8 left_pwm\nint8 right_pwm\n\
                                   uint8 buttons\nuint8 charger\nuint8 battery\n\
                                   uint16[] bottom\nuint8[] current\nuint8 over_current\n\
                                   uint16 digital_input\nuint16[] analog_input\n";
const TF_MESSAGE: &str = "geometry_msgs/TransformStamped[] transforms\n";

/// Own `.msg` text of a built-in type (`pkg/msg/Type` or `pkg/Type`) for a dialect.
pub fn builtin(msgtype: &str, dialect: Dialect) -> Option<&'static str> {
    let name = super::parse::normalize_type_name(msgtype);
    let ros1 = dialect == Dialect::Ros1;
    Some(match name.as_str() {
        "builtin_interfaces/msg/Time" | "builtin_interfaces/msg/Duration" => TIME,
        "std_msgs/msg/Header" if ros1 => HEADER_ROS1,
        "std_msgs/msg/Header" => HEADER_ROS2,
        "std_msgs/msg/String" => "string data\n",
        "std_msgs/msg/Bool" => "bool data\n",
        "std_msgs/msg/Int8" => "int8 data\n",
        "std_msgs/msg/UInt8" => "uint8 data\n",
        "std_msgs/msg/Int16" => "int16 data\n",
        "std_msgs/msg/UInt16" => "uint16 data\n",
        "std_msgs/msg/Int32" => "int32 data\n",
        "std_msgs/msg/UInt32" => "uint32 data\n",
        "std_msgs/msg/Int64" => "int64 data\n",
        "std_msgs/msg/UInt64" => "uint64 data\n",
        "std_msgs/msg/Float32" => "float32 data\n",
        "std_msgs/msg/Float64" => "float64 data\n",
        "std_msgs/msg/Time" if ros1 => "time data\n",
        "std_msgs/msg/Duration" if ros1 => "duration data\n",
        "geometry_msgs/msg/Point" | "geometry_msgs/msg/Vector3" => XYZ,
        "geometry_msgs/msg/Quaternion" if ros1 => QUAT_ROS1,
        "geometry_msgs/msg/Quaternion" => QUAT_ROS2,
        "geometry_msgs/msg/Pose" => POSE,
        "geometry_msgs/msg/PoseStamped" => POSE_STAMPED,
        "geometry_msgs/msg/PoseWithCovariance" => POSE_COV,
        "geometry_msgs/msg/PoseWithCovarianceStamped" => POSE_COV_STAMPED,
        "geometry_msgs/msg/Twist" => TWIST,
        "geometry_msgs/msg/TwistStamped" => TWIST_STAMPED,
        "geometry_msgs/msg/TwistWithCovariance" => TWIST_COV,
        "geometry_msgs/msg/Transform" => TRANSFORM,
        "geometry_msgs/msg/TransformStamped" => TRANSFORM_STAMPED,
        "sensor_msgs/msg/JointState" => JOINT_STATE,
        "sensor_msgs/msg/Imu" => IMU,
        "turtlebot3_msgs/msg/SensorState" => TURTLEBOT3_SENSOR_STATE,
        "kobuki_msgs/msg/SensorState" => KOBUKI_SENSOR_STATE,
        "sensor_msgs/msg/NavSatStatus" => NAV_SAT_STATUS,
        "sensor_msgs/msg/NavSatFix" => NAV_SAT_FIX,
        "nav_msgs/msg/Odometry" => ODOMETRY,
        "tf2_msgs/msg/TFMessage" => TF_MESSAGE,
        _ => return None,
    })
}

/// Names of all built-in types (normalised), for listings and tests.
pub const BUILTIN_TYPES: &[&str] = &[
    "builtin_interfaces/msg/Time",
    "builtin_interfaces/msg/Duration",
    "std_msgs/msg/Header",
    "std_msgs/msg/String",
    "std_msgs/msg/Bool",
    "std_msgs/msg/Int8",
    "std_msgs/msg/UInt8",
    "std_msgs/msg/Int16",
    "std_msgs/msg/UInt16",
    "std_msgs/msg/Int32",
    "std_msgs/msg/UInt32",
    "std_msgs/msg/Int64",
    "std_msgs/msg/UInt64",
    "std_msgs/msg/Float32",
    "std_msgs/msg/Float64",
    "geometry_msgs/msg/Point",
    "geometry_msgs/msg/Vector3",
    "geometry_msgs/msg/Quaternion",
    "geometry_msgs/msg/Pose",
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovariance",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "geometry_msgs/msg/Twist",
    "geometry_msgs/msg/TwistStamped",
    "geometry_msgs/msg/TwistWithCovariance",
    "geometry_msgs/msg/Transform",
    "geometry_msgs/msg/TransformStamped",
    "sensor_msgs/msg/JointState",
    "sensor_msgs/msg/Imu",
    "turtlebot3_msgs/msg/SensorState",
    "kobuki_msgs/msg/SensorState",
    "sensor_msgs/msg/NavSatStatus",
    "sensor_msgs/msg/NavSatFix",
    "nav_msgs/msg/Odometry",
    "tf2_msgs/msg/TFMessage",
];
