"""Message definitions the tool writes or tests with that the standard type stores lack."""

from __future__ import annotations

from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.msg import get_types_from_msg
from rosbags.typesys.store import Typestore

EXTRA_MSG_DEFINITIONS: dict[str, str] = {
    "ackermann_msgs/msg/AckermannDrive": (
        "float32 steering_angle\nfloat32 steering_angle_velocity\nfloat32 speed\n"
        "float32 acceleration\nfloat32 jerk\n"
    ),
    "ackermann_msgs/msg/AckermannDriveStamped": (
        "std_msgs/Header header\nackermann_msgs/AckermannDrive drive\n"
    ),
    # Udacity-style drive-by-wire report (dataspeed dbw_mkz_msgs), trimmed to plain fields.
    "dbw_mkz_msgs/msg/SteeringReport": (
        "std_msgs/Header header\nfloat32 steering_wheel_angle\nfloat32 steering_wheel_cmd\n"
        "float32 steering_wheel_torque\nfloat32 speed\nbool enabled\nbool override\n"
        "bool driver\nbool fault_wdc\nbool fault_bus1\nbool fault_bus2\nbool fault_calibration\n"
        "bool fault_connector\n"
    ),
}


def typestore_for(ros_version: int) -> Typestore:
    """The standard ROS 1 (Noetic) or ROS 2 (latest) types plus :data:`EXTRA_MSG_DEFINITIONS`."""
    store = get_typestore(Stores.ROS1_NOETIC if ros_version == 1 else Stores.LATEST)
    types = {}
    for name, text in EXTRA_MSG_DEFINITIONS.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store
