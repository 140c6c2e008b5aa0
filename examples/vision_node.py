#!/usr/bin/env python3
"""lbrgrasp vision node (example): answers `vision/query` with `vision/object_pose` samples.

This is the place where the real perception pipeline plugs in: OWLv2 turns the query phrase
("orange drill") into a 2D detection / mask, FoundationPose turns mask + CAD model into a 6D pose
and tracks it at ~30 Hz (seed paper, "Object pose localization"). Replace `PoseSource.estimate`
with that pipeline; everything else (IPC, payload layout, timing) stays as it is.

Here the poses come from a simple generator (`--motion static|line|circle`) or from a file of
JSON lines `{"t": s, "position": [x, y, z], "yaw": rad}` (`--file`), with optional noise,
latency and dropouts, so the planner daemon can be exercised without a camera.

IPC: official iceoryx2 Python bindings (`pip install iceoryx2==0.10.0`, the same release as the
Rust crate). Services live under `<prefix>/` (default "lbrgrasp"). The ctypes payloads below
mirror `lbrgrasp_shared::msg` byte for byte (layout pinned by shared/tests/msg.rs) and carry the
same stable type names; the service QoS mirrors `msg::SERVICE_VISION_QUERY` / `SERVICE_OBJECT_POSE`.

Times: `capture_ns` is CLOCK_MONOTONIC (`time.monotonic_ns()`) of this host at image capture; a
node on another host must map its clock onto the planner host's.
"""

import argparse
import ctypes
import json
import math
import random
import sys
import time

try:
    import iceoryx2 as iox2
except ImportError:  # pragma: no cover - depends on the machine
    sys.stderr.write(
        "vision_node.py: the iceoryx2 Python bindings are missing; "
        "install them with `make python-setup` (pip install iceoryx2==0.10.0)\n"
    )
    sys.exit(3)

PHRASE_CAP = 64  # bytes incl. the terminating NUL (msg::PHRASE_MAX + 1)


class Phrase(ctypes.Structure):
    """msg::FixedStr<64>: UTF-8 bytes, zero-padded, plus length."""

    _fields_ = [("bytes", ctypes.c_uint8 * PHRASE_CAP), ("len", ctypes.c_uint32)]

    def text(self):
        n = min(self.len, PHRASE_CAP - 1)
        return bytes(self.bytes[:n]).decode("utf-8", errors="replace")

    @staticmethod
    def of(text):
        raw = text.encode("utf-8")[: PHRASE_CAP - 1]
        p = Phrase()
        for i, b in enumerate(raw):
            p.bytes[i] = b
        p.len = len(raw)
        return p


class VisionQuery(ctypes.Structure):
    """msg::VisionQuery (88 bytes)."""

    _fields_ = [
        ("query_id", ctypes.c_uint64),
        ("action", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("phrase", Phrase),
    ]

    @staticmethod
    def type_name():
        return "lbrgrasp::VisionQuery"


class ObjectPose(ctypes.Structure):
    """msg::ObjectPose (152 bytes)."""

    _fields_ = [
        ("query_id", ctypes.c_uint64),
        ("capture_ns", ctypes.c_uint64),
        ("position", ctypes.c_double * 3),
        ("orientation", ctypes.c_double * 4),
        ("confidence", ctypes.c_double),
        ("label", Phrase),
    ]

    @staticmethod
    def type_name():
        return "lbrgrasp::ObjectPose"


ACTION_STOP = 0
ACTION_TRACK = 1


class PoseSource:
    """Stand-in for OWLv2 + FoundationPose: the pose of `phrase` at time `t` (s), or None."""

    def __init__(self, args):
        self.args = args
        self.track = None
        if args.file:
            with open(args.file, encoding="utf-8") as f:
                self.track = [json.loads(line) for line in f if line.strip()]
            if not self.track:
                raise SystemExit(f"vision_node.py: {args.file} has no poses")

    def estimate(self, phrase, t):
        """Returns (position [m], yaw [rad]) in the robot base frame, or None when not seen."""
        a = self.args
        if self.track is not None:
            # Last recorded pose at or before t (the file is sorted by t).
            seen = [p for p in self.track if p["t"] <= t]
            if not seen:
                return None
            p = seen[-1]
            return list(p["position"]), float(p["yaw"])
        x, y, z = a.position
        if a.motion == "line" and t > a.move_after:
            y += a.speed * (t - a.move_after)
        elif a.motion == "circle" and t > a.move_after:
            w = a.speed / a.radius
            x += a.radius * (math.cos(w * (t - a.move_after)) - 1.0)
            y += a.radius * math.sin(w * (t - a.move_after))
        return [x, y, z], a.yaw


def quat_from_yaw(yaw):
    """Unit quaternion (w, x, y, z) of a rotation by yaw about z."""
    return [math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)]


def open_service(node, prefix, name, payload, history, buffer, pubs, subs):
    svc_name = iox2.ServiceName.new(f"{prefix}/{name}")
    return (
        node.service_builder(svc_name)
        .publish_subscribe(payload)
        .history_size(history)
        .subscriber_max_buffer_size(buffer)
        .max_publishers(pubs)
        .max_subscribers(subs)
        .enable_safe_overflow(True)
        .open_or_create()
    )


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--prefix", default="lbrgrasp", help="iceoryx2 service prefix")
    ap.add_argument("--rate", type=float, default=30.0, help="pose rate in Hz")
    ap.add_argument("--duration", type=float, default=0.0, help="stop after s (0 = run forever)")
    ap.add_argument("--motion", choices=["static", "line", "circle"], default="static")
    ap.add_argument("--position", type=float, nargs=3, default=[0.55, 0.05, 0.10], help="m")
    ap.add_argument("--yaw", type=float, default=0.3, help="rad")
    ap.add_argument("--speed", type=float, default=0.05, help="m/s of line/circle motion")
    ap.add_argument("--radius", type=float, default=0.05, help="m, circle radius")
    ap.add_argument("--move-after", type=float, default=1.0, help="s before the motion starts")
    ap.add_argument("--noise", type=float, default=0.001, help="m, position noise (std)")
    ap.add_argument("--latency-ms", type=float, default=0.0, help="simulated pipeline latency")
    ap.add_argument("--dropout", type=float, default=0.0, help="probability a frame is missed")
    ap.add_argument("--file", help="JSON lines of {t, position, yaw} instead of the generator")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    rng = random.Random(args.seed)

    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)
    # QoS as msg::SERVICE_VISION_QUERY and msg::SERVICE_OBJECT_POSE.
    q_svc = open_service(node, args.prefix, "vision/query", VisionQuery, 1, 4, 1, 4)
    p_svc = open_service(node, args.prefix, "vision/object_pose", ObjectPose, 0, 16, 2, 4)
    queries = q_svc.subscriber_builder().create()
    poses = p_svc.publisher_builder().create()
    source = PoseSource(args)

    query = None
    start = time.monotonic()
    period = 1.0 / args.rate
    next_frame = start
    sent = 0
    sys.stderr.write(f"vision_node.py: listening on {args.prefix}/vision/query\n")
    while args.duration <= 0.0 or time.monotonic() - start < args.duration:
        while True:
            s = queries.receive()
            if s is None:
                break
            q = s.payload().contents
            query = (q.query_id, q.action, q.phrase.text())
            s.delete()
            sys.stderr.write(f"vision_node.py: query {query}\n")
        if query is not None and query[1] == ACTION_TRACK and rng.random() >= args.dropout:
            capture_ns = time.monotonic_ns() - int(args.latency_ms * 1e6)
            est = source.estimate(query[2], time.monotonic() - start)
            if est is not None:
                pos, yaw = est
                pos = [c + rng.gauss(0.0, args.noise) for c in pos]
                sample = poses.loan_uninit()
                sample = sample.write_payload(
                    ObjectPose(
                        query_id=query[0],
                        capture_ns=capture_ns,
                        position=(ctypes.c_double * 3)(*pos),
                        orientation=(ctypes.c_double * 4)(*quat_from_yaw(yaw)),
                        confidence=0.9,
                        label=Phrase.of(query[2]),
                    )
                )
                sample.send()
                sent += 1
        next_frame += period
        delay = next_frame - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    sys.stderr.write(f"vision_node.py: sent {sent} poses\n")


if __name__ == "__main__":
    main()
