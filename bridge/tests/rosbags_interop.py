#!/usr/bin/env python3
"""Reads CDR payloads with rosbags, an independent ROS 2 CDR implementation, and writes them back.

Input on stdin: lines `<package/msg/Name> <hex payload>`. Output: one line per input,
`<package/msg/Name> <hex of rosbags' own serialisation of what it decoded> <rosbags' RIHS01 hash
of the type>`. Exits with status 3
when rosbags is not installed, so the caller can skip.
"""

import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "examples"))
try:
    from ros2_types import typestore
except ImportError:
    sys.exit(3)


def main():
    store = typestore()
    for line in sys.stdin:
        type_name, payload = line.split()
        msg = store.deserialize_cdr(bytes.fromhex(payload), type_name)
        rewritten = bytes(store.serialize_cdr(msg, type_name)).hex()
        print(type_name, rewritten, store.hash_rihs01(type_name))


if __name__ == "__main__":
    main()
