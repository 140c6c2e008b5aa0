#!/usr/bin/env python3
"""Reads the robot host's telemetry over zenoh as a ROS 2 (rmw_zenoh, Jazzy) subscriber would,
with no code of lbrgrasp: an independent check of `lbr-bridge`'s wire format.

- `/lbr/joint_states`, `sensor_msgs/msg/JointState`
- `/lbr/tcp_pose`, `geometry_msgs/msg/PoseStamped`

The key expressions `<domain>/<topic>/<DDS type>/<RIHS01 hash>` are built here from rosbags'
own type hashes, and the payloads are decoded with rosbags' CDR deserialiser.

The listener connects to `--connect` as a zenoh client (retrying until `--connect-timeout-s`),
listens until its stdin closes, SIGTERM/SIGINT, or `--duration-s`, and then prints one JSON
object on stdout: counts, the key expressions, the joint names, the first and last joint
positions and their per-joint range, the last efforts (measured torques), the last TCP position and the TCP's bounding box, the
first and last header stamps, and the number of payloads that did not decode. `--each` also
prints one JSON line per message before it. Exits with status 3 when eclipse-zenoh or rosbags
is missing, so a caller can skip.
"""

import argparse
import json
import math
import pathlib
import signal
import sys
import threading
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "examples"))
try:
    import zenoh
    from ros2_types import topic_key, typestore
except ImportError:  # pragma: no cover - depends on the machine
    sys.stderr.write("telemetry_listener.py: needs eclipse-zenoh and rosbags\n")
    sys.exit(3)

JOINT_STATE = "sensor_msgs/msg/JointState"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"


def stamp_s(header):
    return header.stamp.sec + header.stamp.nanosec * 1e-9


class Tally:
    """What arrived, under a lock (zenoh calls back on its own threads)."""

    def __init__(self, each):
        self.lock = threading.Lock()
        self.each = each
        self.joint_states = 0
        self.tcp_poses = 0
        self.bad = {"joint_states": 0, "tcp_pose": 0}
        self.with_attachment = 0
        self.names = None
        self.names_changed = 0
        self.first_q = None
        self.last_q = None
        self.last_effort = None
        self.q_min = None
        self.q_max = None
        self.non_finite = 0
        self.js_stamps = [None, None]
        self.stamps_backwards = 0
        self.last_tcp = None
        self.tcp_min = None
        self.tcp_max = None
        self.frame_id = None
        self.tcp_stamps = [None, None]

    def _line(self, obj):
        if self.each:
            print(json.dumps(obj), flush=True)

    def joint_state(self, msg, attached):
        q = [float(v) for v in msg.position]
        effort = [float(v) for v in msg.effort]
        names = list(msg.name)
        t = stamp_s(msg.header)
        with self.lock:
            self.joint_states += 1
            self.with_attachment += attached
            if self.names is not None and names != self.names:
                self.names_changed += 1
            self.names = names
            if not all(math.isfinite(v) for v in q + effort):
                self.non_finite += 1
            self.last_effort = effort
            if self.first_q is None:
                self.first_q = q
                self.q_min = list(q)
                self.q_max = list(q)
            if len(q) == len(self.q_min):
                self.q_min = [min(a, b) for a, b in zip(self.q_min, q)]
                self.q_max = [max(a, b) for a, b in zip(self.q_max, q)]
            self.last_q = q
            if self.js_stamps[1] is not None and t < self.js_stamps[1]:
                self.stamps_backwards += 1
            if self.js_stamps[0] is None:
                self.js_stamps[0] = t
            self.js_stamps[1] = t
            self._line({"topic": "/lbr/joint_states", "stamp": t, "name": names, "position": q})

    def tcp_pose(self, msg, attached):
        p = msg.pose.position
        xyz = [float(p.x), float(p.y), float(p.z)]
        t = stamp_s(msg.header)
        with self.lock:
            self.tcp_poses += 1
            self.with_attachment += attached
            if not all(math.isfinite(v) for v in xyz):
                self.non_finite += 1
            self.tcp_min = xyz if self.tcp_min is None else [
                min(a, b) for a, b in zip(self.tcp_min, xyz)]
            self.tcp_max = xyz if self.tcp_max is None else [
                max(a, b) for a, b in zip(self.tcp_max, xyz)]
            self.last_tcp = xyz
            self.frame_id = msg.header.frame_id
            if self.tcp_stamps[0] is None:
                self.tcp_stamps[0] = t
            self.tcp_stamps[1] = t
            self._line({"topic": "/lbr/tcp_pose", "stamp": t, "frame_id": msg.header.frame_id,
                        "position": xyz})

    def failed(self, topic):
        with self.lock:
            self.bad[topic] += 1

    def summary(self, keys):
        with self.lock:
            return {
                "keys": keys,
                "joint_states": self.joint_states,
                "tcp_poses": self.tcp_poses,
                "undecodable": self.bad,
                "with_attachment": self.with_attachment,
                "names": self.names,
                "names_changed": self.names_changed,
                "non_finite": self.non_finite,
                "first_positions": self.first_q,
                "last_positions": self.last_q,
                "last_effort": self.last_effort,
                "position_min": self.q_min,
                "position_max": self.q_max,
                "joint_state_stamps": self.js_stamps,
                "stamps_backwards": self.stamps_backwards,
                "last_tcp": self.last_tcp,
                "tcp_min": self.tcp_min,
                "tcp_max": self.tcp_max,
                "frame_id": self.frame_id,
                "tcp_pose_stamps": self.tcp_stamps,
            }


def open_session(endpoints, timeout_s):
    """A client session to `endpoints`, retried until `timeout_s` (the bridge may start later)."""
    conf = zenoh.Config.from_json5(json.dumps({
        "mode": "client",
        "connect": {"endpoints": endpoints},
        "scouting": {"multicast": {"enabled": False}},
    }))
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return zenoh.open(conf)
        except Exception as e:  # zenoh raises its own error type when nobody answers
            if time.monotonic() > deadline:
                sys.stderr.write(f"telemetry_listener.py: no session to {endpoints}: {e}\n")
                sys.exit(2)
            time.sleep(0.2)


def wait_until_done(duration_s):
    """Until stdin closes, a signal arrives, or `duration_s` passes."""
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    signal.signal(signal.SIGINT, lambda *_: done.set())

    def read_stdin():
        for _ in sys.stdin:
            pass
        done.set()

    threading.Thread(target=read_stdin, daemon=True).start()
    done.wait(duration_s)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--connect", action="append", default=None)
    ap.add_argument("--domain-id", type=int, default=0)
    ap.add_argument("--joint-states-topic", default="/lbr/joint_states")
    ap.add_argument("--tcp-pose-topic", default="/lbr/tcp_pose")
    ap.add_argument("--duration-s", type=float, default=120.0)
    ap.add_argument("--connect-timeout-s", type=float, default=30.0)
    ap.add_argument("--each", action="store_true", help="one JSON line per message")
    args = ap.parse_args()
    endpoints = args.connect or ["tcp/127.0.0.1:7447"]

    store = typestore()
    keys = {
        "joint_states": topic_key(store, args.domain_id, args.joint_states_topic, JOINT_STATE),
        "tcp_pose": topic_key(store, args.domain_id, args.tcp_pose_topic, POSE_STAMPED),
    }
    tally = Tally(args.each)

    def handler(topic, ros_type, record):
        def on_sample(sample):
            try:
                msg = store.deserialize_cdr(sample.payload.to_bytes(), ros_type)
            except Exception:  # rosbags raises several types on bad CDR: count it
                tally.failed(topic)
                return
            record(msg, 1 if sample.attachment is not None else 0)
        return on_sample

    session = open_session(endpoints, args.connect_timeout_s)
    subs = [
        session.declare_subscriber(
            keys["joint_states"], handler("joint_states", JOINT_STATE, tally.joint_state)),
        session.declare_subscriber(
            keys["tcp_pose"], handler("tcp_pose", POSE_STAMPED, tally.tcp_pose)),
    ]
    sys.stderr.write(f"telemetry_listener.py: listening on {keys['joint_states']} and "
                     f"{keys['tcp_pose']}\n")
    wait_until_done(args.duration_s)
    for s in subs:
        s.undeclare()
    print(json.dumps(tally.summary(keys)), flush=True)
    session.close()


if __name__ == "__main__":
    main()
