//! Helpers of the loopback tests: a bridge on its own thread with its own iceoryx2 prefix and
//! zenoh port, a zenoh session of the test's own connected to it, and a bounded wait.

#![allow(dead_code)] // Each test binary uses a part of the helpers.
use std::net::TcpListener;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use lbrgrasp_bridge::bridge::Bridge;
use lbrgrasp_bridge::config::BridgeConfig;
use lbrgrasp_bridge::counters::Counters;
use lbrgrasp_bridge::ros2::msg::builtin_interfaces::Time;
use lbrgrasp_bridge::ros2::msg::geometry_msgs::{Point, Pose, PoseWithCovariance, Quaternion};
use lbrgrasp_bridge::ros2::msg::std_msgs::Header;
use lbrgrasp_bridge::ros2::msg::vision_msgs::{
    Detection3D, Detection3DArray, ObjectHypothesis, ObjectHypothesisWithPose,
};
use zenoh::Wait;

/// How long any test waits for an event before it fails: generous, the machine may be loaded.
pub const PATIENCE: Duration = Duration::from_secs(90);

/// A free TCP port on loopback (the kernel's choice; closed again before use).
pub fn free_port() -> u16 {
    let l = TcpListener::bind("127.0.0.1:0").unwrap();
    l.local_addr().unwrap().port()
}

/// An iceoryx2 prefix of this test alone.
pub fn prefix(name: &str) -> String {
    format!("bridge-test-{}-{name}", std::process::id())
}

/// The default configuration with the test's prefix, listening on loopback `port`.
pub fn config(name: &str, port: u16) -> BridgeConfig {
    BridgeConfig::from_toml(&format!(
        "prefix = \"{}\"\n[zenoh]\nlisten = [\"tcp/127.0.0.1:{port}\"]\n\
         [limits]\nstatus_line_period_s = 0.0\n",
        prefix(name)
    ))
    .unwrap()
}

/// A bridge running on its own thread (iceoryx2 ports stay on the thread that made them).
pub struct Running {
    pub counters: Arc<Counters>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Running {
    pub fn start(cfg: BridgeConfig) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let (tx, rx) = mpsc::channel();
        let flag = Arc::clone(&stop);
        let thread = std::thread::spawn(move || match Bridge::open(cfg) {
            Ok(mut b) => {
                tx.send(Ok(b.counters())).unwrap();
                b.run(&flag);
            }
            Err(e) => tx.send(Err(e.to_string())).unwrap(),
        });
        let counters = rx.recv_timeout(PATIENCE).unwrap().unwrap();
        Self {
            counters,
            stop,
            thread: Some(thread),
        }
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// A zenoh peer of the test's own, connected to the bridge on `port`, listening nowhere.
pub fn session(port: u16) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").unwrap();
    c.insert_json5("listen/endpoints", "[]").unwrap();
    c.insert_json5("connect/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]"))
        .unwrap();
    c.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    zenoh::open(c).wait().unwrap()
}

/// Calls `step` until it returns `Some`, for at most [`PATIENCE`]; panics with `what` then.
pub fn wait_for<T>(what: &str, mut step: impl FnMut() -> Option<T>) -> T {
    let start = Instant::now();
    while start.elapsed() < PATIENCE {
        if let Some(v) = step() {
            return v;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    panic!("gave up waiting for {what}");
}

/// One detection of the orange drill at `(x, 0.1, 0.05)` m in the base frame, score 0.8.
pub fn detections(x: f64, stamp: Time) -> Detection3DArray {
    Detection3DArray {
        header: Header {
            stamp,
            frame_id: "lbr_link_0".into(),
        },
        detections: vec![Detection3D {
            results: vec![ObjectHypothesisWithPose {
                hypothesis: ObjectHypothesis {
                    class_id: "orange drill".into(),
                    score: 0.8,
                },
                pose: PoseWithCovariance {
                    pose: Pose {
                        position: Point { x, y: 0.1, z: 0.05 },
                        orientation: Quaternion::default(),
                    },
                    covariance: [0.0; 36],
                },
            }],
            ..Detection3D::default()
        }],
    }
}

/// The system clock now as a ROS 2 stamp.
pub fn utc_now() -> Time {
    let ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos();
    Time::from_nanos(i64::try_from(ns).unwrap()).unwrap()
}
