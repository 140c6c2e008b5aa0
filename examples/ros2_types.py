"""ROS 2 names and types as rmw_zenoh puts them on the wire, from rosbags' own type store.

Shared by `vision_node_zenoh.py` (copy both files to a vision host) and the repository's
interoperability tests. Needs `rosbags` (`make python-setup`); importing this module raises
ImportError without it.
"""

from rosbags.typesys import Stores, get_typestore, get_types_from_msg

# vision_msgs 4.x (Jazzy) is not among rosbags' stores: its field lines, comments dropped.
VISION_MSGS = {
    "vision_msgs/msg/ObjectHypothesis": "string class_id\nfloat64 score\n",
    "vision_msgs/msg/ObjectHypothesisWithPose":
        "ObjectHypothesis hypothesis\ngeometry_msgs/PoseWithCovariance pose\n",
    "vision_msgs/msg/BoundingBox3D": "geometry_msgs/Pose center\ngeometry_msgs/Vector3 size\n",
    "vision_msgs/msg/Detection3D":
        "std_msgs/Header header\nObjectHypothesisWithPose[] results\nBoundingBox3D bbox\n"
        "string id\n",
    "vision_msgs/msg/Detection3DArray": "std_msgs/Header header\nDetection3D[] detections\n",
}


def typestore():
    """rosbags' ROS 2 Jazzy store with vision_msgs registered."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for name, text in VISION_MSGS.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


def dds_name(ros_type):
    """`pkg/msg/Name` -> `pkg::msg::dds_::Name_` (rmw_zenoh's type name)."""
    pkg, sub, name = ros_type.split("/")
    return f"{pkg}::{sub}::dds_::{name}_"


def topic_key(store, domain, topic, ros_type):
    """rmw_zenoh's key expression `<domain>/<topic>/<DDS type>/<RIHS01 hash>`."""
    return f"{domain}/{topic.strip('/')}/{dds_name(ros_type)}/{store.hash_rihs01(ros_type)}"
