//! The vision stand-in as its own process that talks only zenoh (`lbr-hil vision`), where a
//! vision host's OWLv2 + FoundationPose node would run.
//!
//! It answers the vision query (`/lbr/vision_query`, `std_msgs/msg/String`, the phrase; empty =
//! stop) and publishes `vision_msgs/msg/Detection3DArray` on `/lbr/detections`, both as ROS 2
//! (rmw_zenoh, Jazzy) endpoints of a node `lbr_vision` (crate `lbrgrasp-bridge`). What it
//! observes is the same [`VisionSim`] over the same [`Scene`] as the in-process stand-in: the
//! scene is rebuilt from the rig's seed, a free object's motion computed here at each capture
//! time, and the state of objects the gripper touched read from the rig's [`truth`] feed on
//! stdin. Scene time is CLOCK_MONOTONIC since the rig's origin (one host, network namespaces
//! share the clock); header stamps are the capture time in UTC, as the bridge expects.
//!
//! The query is answered when its phrase changes (the bridge repeats the current query every
//! second for late joiners; a repeat does not restart the track). A query that is not valid CDR
//! or not valid UTF-8 is dropped and counted. `--flood-hz` adds arrays of detections with a
//! label nobody asked for at that rate (a misbehaving vision host), for the flood test.

use std::io::{BufRead, Read};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, TryRecvError};
use std::time::{Duration, Instant};

use lbrgrasp_bridge::clock::UtcClock;
use lbrgrasp_bridge::ros2::cdr::Limits;
use lbrgrasp_bridge::ros2::msg::builtin_interfaces::Time;
use lbrgrasp_bridge::ros2::msg::decode;
use lbrgrasp_bridge::ros2::msg::geometry_msgs::{
    Point, Pose, PoseWithCovariance, Quaternion, Vector3,
};
use lbrgrasp_bridge::ros2::msg::std_msgs::{Header, StringMsg};
use lbrgrasp_bridge::ros2::msg::vision_msgs::{
    BoundingBox3D, Detection3D, Detection3DArray, ObjectHypothesis, ObjectHypothesisWithPose,
};
use lbrgrasp_bridge::zenoh_ros::{RosNode, RosPublisher, Subscription, ZenohError};
use lbrgrasp_shared::time::MonoNs;
use serde::Serialize;
use zenoh::Wait;

use crate::world::scene::Scene;
use crate::world::vision::ipc::SceneClock;
use crate::world::vision::sim::{PoseObservation, QueryOutcome, VisionSim};
use crate::world::vision::truth::{self, TruthError};

/// Where and how the stand-in joins zenoh.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ZenohLink {
    /// Endpoints to connect to (the bridge's listen endpoint), e.g. `tcp/127.0.0.1:7447`.
    pub connect: Vec<String>,
    /// TLS files (CA, this host's certificate, its key), for `tls/` endpoints.
    pub tls: Option<[std::path::PathBuf; 3]>,
}

/// ROS 2 names the stand-in uses.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RosNames {
    /// ROS_DOMAIN_ID.
    pub domain_id: u32,
    /// The query topic (in).
    pub query_topic: String,
    /// The detections topic (out).
    pub detections_topic: String,
    /// `frame_id` of every detection.
    pub base_frame: String,
}

impl Default for RosNames {
    fn default() -> Self {
        Self {
            domain_id: 0,
            query_topic: "/lbr/vision_query".into(),
            detections_topic: "/lbr/detections".into(),
            base_frame: "lbr_link_0".into(),
        }
    }
}

/// Extra arrays of unasked-for detections (a flood).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Flood {
    /// Arrays per second (0 = none).
    pub hz: f64,
    /// Detections per array.
    pub detections: usize,
}

/// Why the stand-in could not start.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// zenoh refused the session or an endpoint.
    #[error(transparent)]
    Zenoh(#[from] ZenohError),
}

/// What the stand-in did (printed as JSON at exit, read back by the rig).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct NodeStats {
    /// Query samples received and understood.
    pub queries: u64,
    /// Query samples dropped (bad CDR, bad text).
    pub bad_queries: u64,
    /// Queries for phrases the detector does not know or the scene lacks.
    pub unknown_phrases: u64,
    /// Queries for an object the detector misses in this trial.
    pub not_detected: u64,
    /// Detection arrays published with the tracked object.
    pub published: u64,
    /// Observations not published (failed `ObjectPose`-style checks before encoding).
    pub invalid_poses: u64,
    /// Truth lines applied.
    pub truth_lines: u64,
    /// Truth lines dropped (bad text or another scene).
    pub bad_truth_lines: u64,
    /// Flood arrays published.
    pub flood_published: u64,
    /// Failed puts.
    pub transfer_errors: u64,
}

/// A line from the truth feed, or its end.
enum Feed {
    Line(Result<truth::TruthLine, TruthError>),
    Closed,
}

/// Reads stdin on its own thread: one checked [`truth::TruthLine`] per line, then `Closed` at
/// end of file (the rig has gone: the stand-in stops). A line over [`truth::MAX_LINE`] is read
/// in bounded pieces and refused.
fn spawn_truth_reader() -> Receiver<Feed> {
    let (tx, rx) = mpsc::sync_channel(256);
    let _ = std::thread::Builder::new()
        .name("truth-feed".into())
        .spawn(move || {
            let stdin = std::io::stdin();
            let mut lock = stdin.lock();
            let mut buf = Vec::with_capacity(1024);
            loop {
                buf.clear();
                let limit = u64::try_from(truth::MAX_LINE + 1).unwrap_or(u64::MAX);
                match (&mut lock).take(limit).read_until(b'\n', &mut buf) {
                    Ok(0) | Err(_) => break,
                    Ok(_) => {}
                }
                if buf.last() != Some(&b'\n') && buf.len() > truth::MAX_LINE {
                    // Skip the rest of an over-long line.
                    let mut rest = Vec::new();
                    let _ = lock.read_until(b'\n', &mut rest);
                    let _ = tx.send(Feed::Line(Err(TruthError::TooLong(buf.len() + rest.len()))));
                    continue;
                }
                let text = String::from_utf8_lossy(&buf);
                if tx
                    .send(Feed::Line(truth::decode_line(text.trim())))
                    .is_err()
                {
                    return;
                }
            }
            let _ = tx.send(Feed::Closed);
        });
    rx
}

/// zenoh configuration of the stand-in: a peer that connects to `link.connect`, listens
/// nowhere and announces nothing; TLS with its certificate when given.
fn zenoh_config(link: &ZenohLink) -> Result<zenoh::Config, ZenohError> {
    let mut c = zenoh::Config::default();
    let mut entries = vec![
        ("mode".to_string(), "\"peer\"".to_string()),
        ("listen/endpoints".into(), "[]".into()),
        ("connect/endpoints".into(), json(&link.connect)),
        ("scouting/multicast/enabled".into(), "false".into()),
    ];
    if let Some([ca, cert, key]) = &link.tls {
        let tls = "transport/link/tls";
        let p = |p: &std::path::Path| json(&p.to_string_lossy().into_owned());
        entries.push((format!("{tls}/root_ca_certificate"), p(ca)));
        entries.push((format!("{tls}/connect_certificate"), p(cert)));
        entries.push((format!("{tls}/connect_private_key"), p(key)));
        entries.push((format!("{tls}/enable_mtls"), "true".into()));
    }
    for (k, v) in entries {
        c.insert_json5(&k, &v).map_err(|e| ZenohError::Zenoh {
            what: format!("configuration key {k}"),
            why: e.to_string(),
        })?;
    }
    Ok(c)
}

/// JSON text of a value, for zenoh's configuration keys.
fn json(v: &impl Serialize) -> String {
    serde_json::to_string(v).unwrap_or_default()
}

/// The stand-in's ports and state.
struct Node {
    _node: RosNode,
    queries: Subscription,
    detections: RosPublisher<Detection3DArray>,
    sim: VisionSim,
    scene: Scene,
    clock: SceneClock,
    utc: UtcClock,
    names: RosNames,
    phrase: Option<String>,
    query_id: u64,
    stats: NodeStats,
}

/// Everything the stand-in process runs with.
pub struct NodeSetup {
    /// The generator (seeded as the rig's).
    pub sim: VisionSim,
    /// The scene, rebuilt from the rig's seed.
    pub scene: Scene,
    /// CLOCK_MONOTONIC in ns at scene time 0.
    pub origin_ns: u64,
    /// Where to connect.
    pub link: ZenohLink,
    /// ROS 2 names.
    pub names: RosNames,
    /// Extra unasked-for detections.
    pub flood: Flood,
    /// Read the rig's truth feed on stdin (and stop when it closes).
    pub read_stdin: bool,
}

/// Runs the stand-in until `stop` is set or the truth feed (stdin, when `read_stdin`) closes;
/// returns its counters.
///
/// # Errors
/// [`NodeError`] if the session or an endpoint cannot be opened.
pub fn run_node(setup: NodeSetup, stop: &AtomicBool) -> Result<NodeStats, NodeError> {
    let NodeSetup {
        sim,
        scene,
        origin_ns,
        link,
        names,
        flood,
        read_stdin,
    } = setup;
    let link = &link;
    let session = zenoh::open(zenoh_config(link)?)
        .wait()
        .map_err(|e| ZenohError::Zenoh {
            what: format!("opening the session (connect {:?})", link.connect),
            why: e.to_string(),
        })?;
    let mut ros = RosNode::new(session, names.domain_id, "/", "lbr_vision")?;
    let queries = ros.subscription::<StringMsg>(&names.query_topic, 16)?;
    let detections = ros.publisher::<Detection3DArray>(&names.detections_topic)?;
    eprintln!(
        "lbr-hil vision: query on {}, detections on {}",
        queries.key(),
        detections.key()
    );
    let mut node = Node {
        _node: ros,
        queries,
        detections,
        sim,
        scene,
        clock: SceneClock::host_at(origin_ns),
        utc: UtcClock::measure(),
        names,
        phrase: None,
        query_id: 0,
        stats: NodeStats::default(),
    };
    // Without a feed the channel stays open and empty: free objects only.
    let (_keep, idle) = mpsc::sync_channel(1);
    let feed = if read_stdin {
        spawn_truth_reader()
    } else {
        idle
    };
    let flood_period = (flood.hz > 0.0 && flood.detections > 0)
        .then(|| Duration::from_secs_f64(1.0 / flood.hz.min(100_000.0)));
    let mut next_flood = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        if !node.read_truth(&feed) {
            break;
        }
        let now = node.clock.now_s();
        node.read_queries(now);
        node.publish_due(now);
        if let Some(p) = flood_period {
            while Instant::now() >= next_flood {
                node.publish_flood(flood.detections);
                next_flood += p;
            }
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    Ok(node.stats)
}

impl Node {
    /// Applies every waiting truth line; `false` once the feed has closed.
    fn read_truth(&mut self, feed: &Receiver<Feed>) -> bool {
        loop {
            match feed.try_recv() {
                Ok(Feed::Line(Ok(line))) => match truth::apply(&mut self.scene, &line) {
                    Ok(()) => self.stats.truth_lines += 1,
                    Err(_) => self.stats.bad_truth_lines += 1,
                },
                Ok(Feed::Line(Err(_))) => self.stats.bad_truth_lines += 1,
                Ok(Feed::Closed) | Err(TryRecvError::Disconnected) => return false,
                Err(TryRecvError::Empty) => return true,
            }
        }
    }

    /// Handles every waiting query sample: a new phrase starts a track, an empty one stops it.
    fn read_queries(&mut self, now: f64) {
        let limits = Limits {
            max_sequence_len: 0,
            max_string_len: 255,
        };
        while let Some(bytes) = self.queries.try_next() {
            let Ok(msg) = decode::<StringMsg>(&bytes, limits) else {
                self.stats.bad_queries += 1;
                continue;
            };
            self.stats.queries += 1;
            let phrase = msg.data.trim().to_string();
            if phrase.is_empty() {
                self.sim.cancel();
                self.phrase = None;
                continue;
            }
            if self.phrase.as_deref() == Some(phrase.as_str()) {
                continue;
            }
            self.query_id += 1;
            match self.sim.query(now, &phrase, self.query_id, &self.scene) {
                QueryOutcome::Tracking { .. } => {}
                QueryOutcome::UnknownPhrase | QueryOutcome::NotInView => {
                    self.stats.unknown_phrases += 1
                }
                QueryOutcome::NotDetected => self.stats.not_detected += 1,
            }
            self.phrase = Some(phrase);
        }
    }

    /// Publishes every observation whose time has come.
    fn publish_due(&mut self, now: f64) {
        while let Some(o) = self.sim.poll(now, &self.scene) {
            let Some(array) = self.array_of(&o) else {
                self.stats.invalid_poses += 1;
                continue;
            };
            match self.detections.publish(&array) {
                Ok(()) => self.stats.published += 1,
                Err(_) => self.stats.transfer_errors += 1,
            }
        }
    }

    /// The capture time of scene time `t_s` as a UTC stamp.
    fn stamp(&self, t_s: f64) -> Time {
        self.utc.stamp(MonoNs(self.clock.to_monotonic_ns(t_s)))
    }

    fn header(&self, stamp: Time) -> Header {
        Header {
            stamp,
            frame_id: self.names.base_frame.clone(),
        }
    }

    /// One observation as an array of one detection; `None` when it is not a finite pose.
    fn array_of(&self, o: &PoseObservation) -> Option<Detection3DArray> {
        let q = o.orientation.quaternion();
        let p = o.position_m;
        let values = [p.x, p.y, p.z, q.w, q.i, q.j, q.k, f64::from(o.confidence)];
        if !values.iter().all(|v| v.is_finite()) {
            return None;
        }
        let pose = Pose {
            position: Point {
                x: p.x,
                y: p.y,
                z: p.z,
            },
            orientation: Quaternion {
                x: q.i,
                y: q.j,
                z: q.k,
                w: q.w,
            },
        };
        let size = self
            .scene
            .find(&o.label)
            .and_then(|i| self.scene.objects.get(i))
            .map_or([0.0; 3], |obj| obj.spec.size_m);
        let header = self.header(self.stamp(o.capture_time_s));
        Some(Detection3DArray {
            header: header.clone(),
            detections: vec![Detection3D {
                header,
                results: vec![ObjectHypothesisWithPose {
                    hypothesis: ObjectHypothesis {
                        class_id: o.label.clone(),
                        score: f64::from(o.confidence),
                    },
                    pose: PoseWithCovariance {
                        pose,
                        covariance: [0.0; 36],
                    },
                }],
                bbox: BoundingBox3D {
                    center: pose,
                    size: Vector3 {
                        x: size[0],
                        y: size[1],
                        z: size[2],
                    },
                },
                id: format!("{}", o.query_id),
            }],
        })
    }

    /// One array of `n` detections of an object nobody asked for, stamped now.
    fn publish_flood(&mut self, n: usize) {
        let header = self.header(self.stamp(self.clock.now_s()));
        let detection = Detection3D {
            header: header.clone(),
            results: vec![ObjectHypothesisWithPose {
                hypothesis: ObjectHypothesis {
                    class_id: "flood".into(),
                    score: 0.9,
                },
                pose: PoseWithCovariance::default(),
            }],
            ..Detection3D::default()
        };
        let array = Detection3DArray {
            header,
            detections: vec![detection; n],
        };
        match self.detections.publish(&array) {
            Ok(()) => self.stats.flood_published += 1,
            Err(_) => self.stats.transfer_errors += 1,
        }
    }
}
