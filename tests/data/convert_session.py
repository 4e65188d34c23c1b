"""Re-writes an `odocal simulate` MCAP as a ROS1 bag and a rosbag2 sqlite3 bag with custom
message types, using the Python `rosbags` library (an independent writer):

- wheel encoders as `odocal_test_msgs/WheelTicks` (Header, int16 left_ticks, int16 right_ticks:
  16-bit counters that wrap), from the JointState positions (4096 ticks/rev);
- ground truth as `stargazer/StarGazerPose` (Header, string marker_id, float64 x_cm,
  float64 y_cm, float64 angle_deg);
- the Imu unchanged (standard type).

usage: convert_session.py IN.mcap OUT_DIR
"""
import math
import sys
from pathlib import Path

from mcap.reader import make_reader
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

TICKS = """std_msgs/Header header
int16 left_ticks
int16 right_ticks
"""
STARGAZER = """std_msgs/Header header
string marker_id
float64 x_cm
float64 y_cm
float64 angle_deg
"""


def wrap16(v):
    return ((v + 32768) % 65536) - 32768


def main(src, out_dir):
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for store_name, kind in ((Stores.ROS1_NOETIC, "ros1"), (Stores.ROS2_HUMBLE, "ros2")):
        ts = get_typestore(store_name)
        add = {}
        add.update(get_types_from_msg(TICKS, "odocal_test_msgs/msg/WheelTicks"))
        add.update(get_types_from_msg(STARGAZER, "stargazer/msg/StarGazerPose"))
        ts.register(add)
        ros2 = get_typestore(Stores.ROS2_HUMBLE)
        Ticks = ts.types["odocal_test_msgs/msg/WheelTicks"]
        Star = ts.types["stargazer/msg/StarGazerPose"]
        Header = ts.types["std_msgs/msg/Header"]
        Time = ts.types["builtin_interfaces/msg/Time"]

        def header(stamp, frame):
            t = Time(sec=stamp.sec, nanosec=stamp.nanosec)
            if kind == "ros1":
                return Header(seq=0, stamp=t, frame_id=frame)
            return Header(stamp=t, frame_id=frame)

        if kind == "ros1":
            path = out / "session.bag"
            w = Writer1(path)
            w.set_compression(Writer1.CompressionFormat.LZ4)
        else:
            path = out / "session_db3"
            w = Writer2(path, version=8)
        w.open()
        if kind == "ros1":
            c_enc = w.add_connection("/wheel_encoder", Ticks.__msgtype__, typestore=ts)
            c_imu = w.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=ts)
            c_gt = w.add_connection("/stargazer", Star.__msgtype__, typestore=ts)
        else:
            c_enc = w.add_connection("/wheel_encoder", Ticks.__msgtype__, typestore=ts)
            c_imu = w.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=ts)
            c_gt = w.add_connection("/stargazer", Star.__msgtype__, typestore=ts)
        ser = ts.serialize_ros1 if kind == "ros1" else ts.serialize_cdr
        counts = {"enc": 0, "imu": 0, "gt": 0}
        with open(src, "rb") as f:
            reader = make_reader(f)
            for schema, channel, message in reader.iter_messages():
                msg = ros2.deserialize_cdr(message.data, schema.name)
                t = message.log_time
                if channel.topic == "/joint_states":
                    names = list(msg.name)
                    li, ri = names.index("left_wheel_joint"), names.index("right_wheel_joint")
                    k = 4096 / (2 * math.pi)
                    m = Ticks(
                        header=header(msg.header.stamp, "base_link"),
                        left_ticks=wrap16(round(msg.position[li] * k)),
                        right_ticks=wrap16(round(msg.position[ri] * k)),
                    )
                    w.write(c_enc, t, ser(m, Ticks.__msgtype__))
                    counts["enc"] += 1
                elif channel.topic == "/imu":
                    Imu = ts.types["sensor_msgs/msg/Imu"]
                    Q = ts.types["geometry_msgs/msg/Quaternion"]
                    V = ts.types["geometry_msgs/msg/Vector3"]
                    m = Imu(
                        header=header(msg.header.stamp, msg.header.frame_id),
                        orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0),
                        orientation_covariance=msg.orientation_covariance,
                        angular_velocity=V(x=0.0, y=0.0, z=msg.angular_velocity.z),
                        angular_velocity_covariance=msg.angular_velocity_covariance,
                        linear_acceleration=V(x=0.0, y=0.0, z=0.0),
                        linear_acceleration_covariance=msg.linear_acceleration_covariance,
                    )
                    w.write(c_imu, t, ser(m, "sensor_msgs/msg/Imu"))
                    counts["imu"] += 1
                elif channel.topic == "/stargazer/pose":
                    q = msg.pose.orientation
                    yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
                    m = Star(
                        header=header(msg.header.stamp, "map"),
                        marker_id="17",
                        x_cm=msg.pose.position.x * 100.0,
                        y_cm=msg.pose.position.y * 100.0,
                        angle_deg=math.degrees(yaw),
                    )
                    w.write(c_gt, t, ser(m, Star.__msgtype__))
                    counts["gt"] += 1
        w.close()
        print(kind, path, counts)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
