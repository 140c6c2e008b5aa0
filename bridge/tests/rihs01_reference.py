#!/usr/bin/env python3
"""Independent RIHS01 (REP 2011) type hashes for the bridge's message types.

Uses only the standard library. It starts from the `.msg` field lines (Jazzy's
builtin_interfaces, std_msgs, sensor_msgs, geometry_msgs and vision_msgs 4.x, comments dropped),
parses them, builds each type description as a Python dict and hashes `json.dumps` of it with the
separators REP 2011 fixes. The Rust tests run this and compare its output with the crate's own
hashes, which are built from hand-written field tables instead of `.msg` text.

Output: one line per type, `<package/msg/Name> RIHS01_<hex>`.
"""

import hashlib
import json
import re

MSGS = {
    "builtin_interfaces/msg/Time": """
        int32 sec
        uint32 nanosec
    """,
    "std_msgs/msg/Header": """
        builtin_interfaces/Time stamp
        string frame_id
    """,
    "std_msgs/msg/String": """
        string data
    """,
    "sensor_msgs/msg/JointState": """
        std_msgs/Header header
        string[] name
        float64[] position
        float64[] velocity
        float64[] effort
    """,
    "geometry_msgs/msg/Point": """
        float64 x
        float64 y
        float64 z
    """,
    "geometry_msgs/msg/Vector3": """
        float64 x
        float64 y
        float64 z
    """,
    "geometry_msgs/msg/Quaternion": """
        float64 x 0
        float64 y 0
        float64 z 0
        float64 w 1
    """,
    "geometry_msgs/msg/Pose": """
        Point position
        Quaternion orientation
    """,
    "geometry_msgs/msg/PoseStamped": """
        std_msgs/Header header
        Pose pose
    """,
    "geometry_msgs/msg/PoseWithCovariance": """
        Pose pose
        float64[36] covariance
    """,
    "vision_msgs/msg/ObjectHypothesis": """
        string class_id
        float64 score
    """,
    "vision_msgs/msg/ObjectHypothesisWithPose": """
        ObjectHypothesis hypothesis
        geometry_msgs/PoseWithCovariance pose
    """,
    "vision_msgs/msg/BoundingBox3D": """
        geometry_msgs/Pose center
        geometry_msgs/Vector3 size
    """,
    "vision_msgs/msg/Detection3D": """
        std_msgs/Header header
        ObjectHypothesisWithPose[] results
        BoundingBox3D bbox
        string id
    """,
    "vision_msgs/msg/Detection3DArray": """
        std_msgs/Header header
        Detection3D[] detections
    """,
}

# type_description_interfaces/msg/FieldType numbers of the base types.
BASE_IDS = {
    "int8": 2, "uint8": 3, "int16": 4, "uint16": 5, "int32": 6, "uint32": 7,
    "int64": 8, "uint64": 9, "float32": 10, "float64": 11, "char": 13,
    "bool": 15, "byte": 16, "string": 17,
}
NESTED_ID = 1
ARRAY_OFFSET = 48
UNBOUNDED_SEQUENCE_OFFSET = 144

FIELD_RE = re.compile(r"^(?P<type>[\w/]+)(?P<array>\[(?P<size>\d*)\])?\s+(?P<name>\w+)")


def field_type(package, type_text, array, size):
    if type_text in BASE_IDS:
        type_id, nested = BASE_IDS[type_text], ""
    else:
        if "/" in type_text:
            pkg, name = type_text.split("/")
        else:
            pkg, name = package, type_text
        type_id, nested = NESTED_ID, f"{pkg}/msg/{name}"
    capacity = 0
    if array and size:
        type_id += ARRAY_OFFSET
        capacity = int(size)
    elif array:
        type_id += UNBOUNDED_SEQUENCE_OFFSET
    return {
        "type_id": type_id,
        "capacity": capacity,
        "string_capacity": 0,
        "nested_type_name": nested,
    }


def individual(type_name):
    package = type_name.split("/")[0]
    fields = []
    for line in MSGS[type_name].strip().splitlines():
        m = FIELD_RE.match(line.strip())
        fields.append({
            "name": m["name"],
            "type": field_type(package, m["type"], m["array"], m["size"]),
        })
    return {"type_name": type_name, "fields": fields}


def references(type_name):
    seen, queue = set(), [type_name]
    while queue:
        for field in individual(queue.pop())["fields"]:
            nested = field["type"]["nested_type_name"]
            if nested and nested not in seen:
                seen.add(nested)
                queue.append(nested)
    return sorted(seen)


def rihs01(type_name):
    description = {
        "type_description": individual(type_name),
        "referenced_type_descriptions": [individual(t) for t in references(type_name)],
    }
    text = json.dumps(description, ensure_ascii=True, separators=(", ", ": "))
    return "RIHS01_" + hashlib.sha256(text.encode("utf-8")).hexdigest()


if __name__ == "__main__":
    for name in MSGS:
        print(name, rihs01(name))
