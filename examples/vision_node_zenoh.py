#!/usr/bin/env python3
"""lbrgrasp vision node over zenoh (example), for a vision host without ROS installed.

It answers the robot host's vision query and publishes detections, on the wire exactly as a
ROS 2 node on rmw_zenoh (Jazzy) would (docs/zenoh-and-ros2.md):

- in:  `/lbr/vision_query`, `std_msgs/msg/String`: the phrase to track ("orange drill"); an
       empty phrase means stop. The robot host repeats the current query every second.
- out: `/lbr/detections`, `vision_msgs/msg/Detection3DArray`: per detection one hypothesis
       with `class_id` = the phrase, `score`, the pose in `lbr_link_0`, and the header stamp =
       the image capture time in UTC (keep this host's clock synchronised: chrony or PTP).

This is where a real OWLv2 + FoundationPose pipeline plugs in: replace `PoseEstimator` (its
`ground` turns the phrase into a mask with OWLv2; its `track` returns FoundationPose's pose of
the current frame). The estimator shipped here is a stand-in that reads the hardware-in-the-loop
rig's world (the truth feed the rig writes to this program's stdin, one JSON line per 10 ms,
`hil/src/world/vision/truth.rs`) and reports the queried object's pose, so the rig can run this
node in place of its own stand-in: `lbr-hil run … --vision-transport zenoh
--vision-program "python3 examples/vision_node_zenoh.py"`.

Libraries: `eclipse-zenoh` 1.10.2 (the release of the Rust crate `zenoh` the bridge uses) and
`rosbags` (CDR and the RIHS01 type hashes, an implementation independent of ours); `make
python-setup` installs both. Key expressions are made from rosbags' own type hashes.

Arguments are those the rig gives `lbr-hil vision` (`--connect`, `--tls-ca/--tls-cert/--tls-key`,
`--object`, `--domain-id`, `--detections-topic`, …); the ones this node has no use for are
accepted and ignored.
"""

import argparse
import hashlib
import signal
import json
import struct
import sys
import threading
import time

try:
    import zenoh
    from ros2_types import dds_name, topic_key, typestore
except ImportError:  # pragma: no cover - depends on the machine
    sys.stderr.write(
        "vision_node_zenoh.py: needs eclipse-zenoh==1.10.2 and rosbags "
        "(`make python-setup`) and ros2_types.py beside it\n"
    )
    sys.exit(3)

DETECTIONS = "vision_msgs/msg/Detection3DArray"
STRING = "std_msgs/msg/String"
RATE_HZ = 30.0
MAX_QUERY_BYTES = 4096


def liveliness_key(store, domain, zid, entity, kind, topic, ros_type):
    """The graph token of a node (kind NN) or endpoint (MP, MS), as rmw_zenoh declares it."""
    node = f"@ros2_lv/{domain}/{zid}/0/{entity}/{kind}/%/%/lbr_vision_py"
    if kind == "NN":
        return node
    mangled = topic.replace("/", "%")
    return (f"{node}/{mangled}/{dds_name(ros_type)}/{store.hash_rihs01(ros_type)}"
            f"/::,10:,:,:,,")


class Attachment:
    """rmw_zenoh's attachment: sequence number, source time stamp, 16-byte GID."""

    def __init__(self, token_key):
        self.gid = hashlib.sha256(token_key.encode()).digest()[:16]
        self.seq = 0

    def next(self):
        self.seq += 1
        return struct.pack("<qq", self.seq, time.time_ns()) + bytes([16]) + self.gid


class TruthFeed:
    """The rig's world, read from stdin on a thread; the latest line wins. Bad lines are
    counted and dropped."""

    def __init__(self, read_stdin=True):
        self.latest = None
        self.bad = 0
        self.closed = False
        if read_stdin:
            threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for raw in sys.stdin:
            if len(raw) > 16384:
                self.bad += 1
                continue
            try:
                line = json.loads(raw)
                objects = line["objects"]
                int(line["monotonic_ns"])
            except (ValueError, KeyError, TypeError):
                self.bad += 1
                continue
            if not isinstance(objects, list):
                self.bad += 1
                continue
            self.latest = line
        self.closed = True


class PoseEstimator:
    """Stand-in for OWLv2 (`ground`) + FoundationPose (`track`).

    Replace both with the real pipeline: `ground(phrase)` runs OWLv2 on the current image and
    returns whether the phrase was found (and sets up FoundationPose's mask); `track()` returns
    `(capture_utc_ns, position xyz, quaternion xyzw, score)` of the latest frame, or None.
    """

    def __init__(self, feed):
        self.feed = feed
        self.phrase = None
        # CLOCK_REALTIME - CLOCK_MONOTONIC: the rig stamps its world in monotonic time.
        self.offset_ns = time.time_ns() - time.monotonic_ns()

    def ground(self, phrase):
        self.phrase = phrase
        return True

    def track(self):
        line = self.feed.latest
        if line is None or self.phrase is None:
            return None
        for o in line["objects"]:
            if o.get("label") != self.phrase:
                continue
            try:
                p = [float(v) for v in o["position_m"]]
                w, x, y, z = [float(v) for v in o["orientation_wxyz"]]
            except (KeyError, TypeError, ValueError):
                return None
            return (int(line["monotonic_ns"]) + self.offset_ns, p, (x, y, z, w), 0.9)
        return None


def zenoh_config(args):
    conf = {
        "mode": "peer",
        "listen": {"endpoints": []},
        "connect": {"endpoints": args.connect},
        "scouting": {"multicast": {"enabled": False}},
    }
    if args.tls_ca:
        conf["transport"] = {"link": {"tls": {
            "root_ca_certificate": args.tls_ca,
            "connect_certificate": args.tls_cert,
            "connect_private_key": args.tls_key,
            "enable_mtls": True,
        }}}
    return zenoh.Config.from_json5(json.dumps(conf))


def detection_array(store, t, pose, stamp_ns, frame):
    Time = store.types["builtin_interfaces/msg/Time"]
    Header = store.types["std_msgs/msg/Header"]
    Point = store.types["geometry_msgs/msg/Point"]
    Quaternion = store.types["geometry_msgs/msg/Quaternion"]
    Pose = store.types["geometry_msgs/msg/Pose"]
    PoseWithCovariance = store.types["geometry_msgs/msg/PoseWithCovariance"]
    Vector3 = store.types["geometry_msgs/msg/Vector3"]
    ObjectHypothesis = store.types["vision_msgs/msg/ObjectHypothesis"]
    WithPose = store.types["vision_msgs/msg/ObjectHypothesisWithPose"]
    BoundingBox3D = store.types["vision_msgs/msg/BoundingBox3D"]
    Detection3D = store.types["vision_msgs/msg/Detection3D"]
    Detection3DArray = store.types[DETECTIONS]
    import numpy as np

    capture_ns, p, q, score = pose
    header = Header(stamp=Time(sec=capture_ns // 1_000_000_000,
                               nanosec=capture_ns % 1_000_000_000), frame_id=frame)
    ros_pose = Pose(position=Point(x=p[0], y=p[1], z=p[2]),
                    orientation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]))
    det = Detection3D(
        header=header,
        results=[WithPose(hypothesis=ObjectHypothesis(class_id=t, score=score),
                          pose=PoseWithCovariance(pose=ros_pose,
                                                  covariance=np.zeros(36, dtype=np.float64)))],
        bbox=BoundingBox3D(center=ros_pose, size=Vector3(x=0.0, y=0.0, z=0.0)),
        id="",
    )
    return bytes(store.serialize_cdr(Detection3DArray(header=header, detections=[det]),
                                     DETECTIONS))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--connect", action="append", default=None)
    ap.add_argument("--tls-ca")
    ap.add_argument("--tls-cert")
    ap.add_argument("--tls-key")
    ap.add_argument("--domain-id", type=int, default=0)
    ap.add_argument("--detections-topic", default="/lbr/detections")
    ap.add_argument("--query-topic", default="/lbr/vision_query")
    ap.add_argument("--frame", default="lbr_link_0")
    ap.add_argument("--no-truth", action="store_true",
                    help="do not read the rig's world on stdin (a real pipeline; runs until "
                         "SIGTERM)")
    args, _ignored = ap.parse_known_args()
    args.connect = args.connect or ["tcp/127.0.0.1:7447"]
    # SIGTERM (the rig stopping the node) ends the loop like Ctrl-C, counters printed.
    signal.signal(signal.SIGTERM, signal.default_int_handler)

    store = typestore()
    session = zenoh.open(zenoh_config(args))
    zid = str(session.info.zid())
    det_key = topic_key(store, args.domain_id, args.detections_topic, DETECTIONS)
    query_key = topic_key(store, args.domain_id, args.query_topic, STRING)
    tokens = [session.liveliness().declare_token(
        liveliness_key(store, args.domain_id, zid, 0, "NN", "", ""))]
    pub_token = liveliness_key(store, args.domain_id, zid, 1, "MP", args.detections_topic,
                               DETECTIONS)
    tokens.append(session.liveliness().declare_token(pub_token))
    tokens.append(session.liveliness().declare_token(
        liveliness_key(store, args.domain_id, zid, 2, "MS", args.query_topic, STRING)))
    publisher = session.declare_publisher(det_key)
    attachment = Attachment(pub_token)

    feed = TruthFeed(read_stdin=not args.no_truth)
    estimator = PoseEstimator(feed)
    state = {"phrase": None, "bad_queries": 0, "queries": 0}
    lock = threading.Lock()

    def on_query(sample):
        raw = sample.payload.to_bytes()
        try:
            if len(raw) > MAX_QUERY_BYTES:
                raise ValueError("query too long")
            phrase = store.deserialize_cdr(raw, STRING).data.strip()
        except Exception:  # rosbags raises several types on bad CDR: count and drop
            with lock:
                state["bad_queries"] += 1
            return
        with lock:
            state["queries"] += 1
            state["phrase"] = phrase or None

    subscriber = session.declare_subscriber(query_key, on_query)
    sys.stderr.write(f"vision_node_zenoh.py: query on {query_key}, detections on {det_key}\n")
    published = 0
    grounded = None
    try:
        while not feed.closed:
            with lock:
                phrase = state["phrase"]
            if phrase != grounded:
                grounded = phrase if phrase and estimator.ground(phrase) else None
            pose = estimator.track() if grounded else None
            if pose is not None:
                publisher.put(detection_array(store, grounded, pose, pose[0], args.frame),
                              attachment=attachment.next())
                published += 1
            time.sleep(1.0 / RATE_HZ)
    except KeyboardInterrupt:
        pass
    finally:
        sys.stderr.write(
            f"vision_node_zenoh.py: exit counters: published={published} "
            f"queries={state['queries']} bad_queries={state['bad_queries']} "
            f"bad_truth_lines={feed.bad}\n")
        subscriber.undeclare()
        for t in tokens:
            t.undeclare()
        session.close()


if __name__ == "__main__":
    main()
