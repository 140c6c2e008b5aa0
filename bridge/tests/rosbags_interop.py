#!/usr/bin/env python3
"""Reads CDR payloads with rosbags, an independent ROS 2 CDR implementation, and writes them back.

Input on stdin: lines `<package/msg/Name> <hex payload>`. Output: one line per input,
`<package/msg/Name> <hex of rosbags' own serialisation of what it decoded> <rosbags' RIHS01 hash
of the type>`. Exits with status 3
when rosbags is not installed, so the caller can skip.
"""

import sys

try:
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg
except ImportError:
    sys.exit(3)

# vision_msgs 4.x (Jazzy) is not in rosbags' stores; its field lines, comments dropped.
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


def main():
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for name, text in VISION_MSGS.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    for line in sys.stdin:
        type_name, payload = line.split()
        msg = store.deserialize_cdr(bytes.fromhex(payload), type_name)
        rewritten = bytes(store.serialize_cdr(msg, type_name)).hex()
        print(type_name, rewritten, store.hash_rihs01(type_name))


if __name__ == "__main__":
    main()
