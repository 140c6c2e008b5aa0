//! The bridge process: one thread that owns the iceoryx2 ports (single-threaded by design) and
//! the zenoh endpoints, and every millisecond moves what has arrived across.
//!
//! Out: the newest `controller/state` of each `1 / joint_state_hz` slot of its monotonic time
//! becomes a joint state and a TCP pose; every periodic `planner/status` becomes a status text
//! and every answer to a command that came through the bridge an answer text; every new
//! `vision/query` is sent at once and again every `query_repeat_s`. In: commands become
//! `planner/command` samples with sequence numbers of the bridge's own; detections become
//! `vision/object_pose` samples (see [`crate::inbound`]). Whatever fails a check is dropped and
//! counted ([`Counters`]).

use std::collections::VecDeque;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::Node;
use lbrgrasp_shared::ipc::{self, IpcError, OpenService, Payload, Svc};
use lbrgrasp_shared::msg::{
    ControllerState, ObjectPose, PlannerCommand, PlannerStatus, ServiceSpec, VisionQuery,
    SERVICE_CONTROLLER_STATE, SERVICE_OBJECT_POSE, SERVICE_PLANNER_COMMAND, SERVICE_PLANNER_STATUS,
    SERVICE_VISION_QUERY,
};
use lbrgrasp_shared::time::MonoNs;
use lbrgrasp_shared::urdf::{UrdfError, DEFAULT_BASE_LINK, DEFAULT_TIP_LINK};
use lbrgrasp_shared::Model;
use nalgebra::Isometry3;

use crate::clock::UtcClock;
use crate::config::BridgeConfig;
use crate::counters::{Counters, In, Out};
use crate::inbound::{self, DetectionContext};
use crate::ros2::msg::geometry_msgs::PoseStamped;
use crate::ros2::msg::sensor_msgs::JointState;
use crate::ros2::msg::std_msgs::StringMsg;
use crate::ros2::msg::vision_msgs::Detection3DArray;
use crate::services::is_bridged;
use crate::telemetry;
use crate::zenoh_ros::{RosNode, RosPublisher, Subscription, ZenohError};

/// Commands remembered while their answer is awaited (the oldest is forgotten first).
const PENDING_COMMANDS: usize = 32;

/// Why the bridge could not start or had to stop.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// iceoryx2 set-up.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// zenoh set-up.
    #[error(transparent)]
    Zenoh(#[from] ZenohError),
    /// The robot model could not be loaded.
    #[error("robot model: {0}")]
    Model(#[from] UrdfError),
    /// A service outside [`crate::services::BRIDGED`] was asked for.
    #[error("service {0} is not bridged")]
    NotBridged(&'static str),
}

/// One iceoryx2 port with the service that keeps it alive (dropped after the port).
struct Port<T: Payload, P> {
    port: P,
    _service: OpenService<T>,
}

fn service<T: Payload>(
    node: &Node<Svc>,
    prefix: &str,
    spec: &ServiceSpec,
) -> Result<OpenService<T>, BridgeError> {
    if !is_bridged(spec) {
        return Err(BridgeError::NotBridged(spec.name));
    }
    Ok(ipc::open_service::<T>(node, prefix, spec)?)
}

fn subscriber<T: Payload>(
    node: &Node<Svc>,
    prefix: &str,
    spec: &ServiceSpec,
) -> Result<Port<T, Subscriber<Svc, T, ()>>, BridgeError> {
    let s = service::<T>(node, prefix, spec)?;
    let port = s.subscriber()?;
    Ok(Port { port, _service: s })
}

fn publisher<T: Payload>(
    node: &Node<Svc>,
    prefix: &str,
    spec: &ServiceSpec,
) -> Result<Port<T, Publisher<Svc, T, ()>>, BridgeError> {
    let s = service::<T>(node, prefix, spec)?;
    let port = s.publisher()?;
    Ok(Port { port, _service: s })
}

/// The next sample waiting on `sub`; a failed receive is counted and ends the drain.
fn next<T: Payload>(sub: &Subscriber<Svc, T, ()>, counters: &Counters) -> Option<T> {
    match sub.receive() {
        Ok(sample) => sample.map(|s| *s.payload()),
        Err(_) => {
            counters.error();
            None
        }
    }
}

/// The iceoryx2 side.
struct Local {
    state: Port<ControllerState, Subscriber<Svc, ControllerState, ()>>,
    status: Port<PlannerStatus, Subscriber<Svc, PlannerStatus, ()>>,
    query: Port<VisionQuery, Subscriber<Svc, VisionQuery, ()>>,
    command: Port<PlannerCommand, Publisher<Svc, PlannerCommand, ()>>,
    pose: Port<ObjectPose, Publisher<Svc, ObjectPose, ()>>,
    // Declared last: dropped after the ports.
    node: Node<Svc>,
}

impl Local {
    fn open(prefix: &str) -> Result<Self, BridgeError> {
        let node = ipc::node(Some("lbr-bridge"))?;
        Ok(Self {
            state: subscriber(&node, prefix, &SERVICE_CONTROLLER_STATE)?,
            status: subscriber(&node, prefix, &SERVICE_PLANNER_STATUS)?,
            query: subscriber(&node, prefix, &SERVICE_VISION_QUERY)?,
            command: publisher(&node, prefix, &SERVICE_PLANNER_COMMAND)?,
            pose: publisher(&node, prefix, &SERVICE_OBJECT_POSE)?,
            node,
        })
    }
}

/// The zenoh side.
struct Remote {
    joint_states: RosPublisher<JointState>,
    tcp_pose: RosPublisher<PoseStamped>,
    status: RosPublisher<StringMsg>,
    vision_query: RosPublisher<StringMsg>,
    command_answer: RosPublisher<StringMsg>,
    command: Subscription,
    detections: Subscription,
    // Declared last: its tokens go after the endpoints'.
    _node: RosNode,
}

impl Remote {
    fn open(cfg: &BridgeConfig) -> Result<Self, BridgeError> {
        let session = crate::session::open(cfg)?;
        let mut node = RosNode::new(
            session,
            cfg.ros.domain_id,
            &cfg.ros.namespace,
            &cfg.ros.node_name,
        )?;
        let t = &cfg.topics;
        let q = cfg.limits.queue;
        Ok(Self {
            joint_states: node.publisher(&t.joint_states)?,
            tcp_pose: node.publisher(&t.tcp_pose)?,
            status: node.publisher(&t.status)?,
            vision_query: node.publisher(&t.vision_query)?,
            command_answer: node.publisher(&t.command_answer)?,
            command: node.subscription::<StringMsg>(&t.command, q)?,
            detections: node.subscription::<Detection3DArray>(&t.detections, q)?,
            _node: node,
        })
    }
}

/// The running bridge.
pub struct Bridge {
    cfg: BridgeConfig,
    clock: UtcClock,
    model: Model,
    tcp: Isometry3<f64>,
    counters: Arc<Counters>,
    remote: Remote,
    local: Local,
    query: Option<VisionQuery>,
    query_sent: Option<MonoNs>,
    pending: VecDeque<(u64, String)>,
    next_seq: u64,
    last_slot: Option<u64>,
}

impl Bridge {
    /// Opens both sides: the iceoryx2 services of [`crate::services::BRIDGED`] under the
    /// configured prefix and the zenoh session with its ROS 2 endpoints. The UTC mapping is
    /// measured here.
    ///
    /// # Errors
    /// [`BridgeError`] when a side cannot be opened or the model cannot be loaded.
    pub fn open(cfg: BridgeConfig) -> Result<Self, BridgeError> {
        let urdf = (!cfg.urdf.as_os_str().is_empty()).then_some(cfg.urdf.as_path());
        let model = load_model(urdf)?;
        let local = Local::open(&cfg.prefix)?;
        let remote = Remote::open(&cfg)?;
        // Sequence numbers of the bridge's commands: pid in the high half, so that they differ
        // from other senders' and from a restarted bridge's.
        let next_seq =
            (u64::from(std::process::id()) << 32) | ((MonoNs::now().as_nanos() & 0xFFFF) << 16);
        Ok(Self {
            clock: UtcClock::measure(),
            tcp: telemetry::tcp_isometry(&cfg.tcp),
            model,
            counters: Arc::new(Counters::default()),
            remote,
            local,
            query: None,
            query_sent: None,
            pending: VecDeque::new(),
            next_seq,
            last_slot: None,
            cfg,
        })
    }

    /// The counters, shared (they can be read from another thread while the bridge runs).
    #[must_use]
    pub fn counters(&self) -> Arc<Counters> {
        Arc::clone(&self.counters)
    }

    /// The key expression joint states are put on.
    #[must_use]
    pub fn joint_states_key(&self) -> &str {
        self.remote.joint_states.key()
    }

    /// Runs until SIGINT/SIGTERM or until `stop` is set, printing the counters line every
    /// `limits.status_line_period_s` to stderr.
    pub fn run(&mut self, stop: &AtomicBool) {
        let period = self.cfg.limits.status_line_period_s;
        let mut last_line = MonoNs::now();
        while !stop.load(Ordering::Relaxed) {
            let now = MonoNs::now();
            self.step(now);
            if period > 0.0 && now.secs_since(last_line) >= period {
                eprintln!("lbr-bridge: {}", self.counters.line());
                last_line = now;
            }
            match self.local.node.wait(Duration::from_millis(1)) {
                Ok(()) | Err(iceoryx2::node::NodeWaitFailure::Interrupt) => {}
                Err(_) => break,
            }
        }
    }

    /// Moves everything that has arrived, once.
    pub fn step(&mut self, now: MonoNs) {
        self.states_out();
        self.statuses_out();
        self.queries_out(now);
        self.commands_in();
        self.detections_in(now);
    }

    fn count_publish<M: crate::ros2::msg::Message>(
        counters: &Counters,
        topic: Out,
        publisher: &mut RosPublisher<M>,
        msg: &M,
    ) {
        match publisher.publish(msg) {
            Ok(()) => counters.sent(topic),
            Err(_) => counters.error(),
        }
    }

    fn states_out(&mut self) {
        let period_ns = (1e9 / self.cfg.ros.joint_state_hz).round().max(1.0) as u64;
        while let Some(s) = next(&self.local.state.port, &self.counters) {
            if s.validate().is_err() {
                self.counters.invalid_local();
                continue;
            }
            let slot = s.monotonic_ns / period_ns;
            if self.last_slot == Some(slot) {
                continue;
            }
            self.last_slot = Some(slot);
            let stamp = self.clock.stamp(MonoNs(s.monotonic_ns));
            let js = telemetry::joint_state(&s, stamp);
            let frame = &self.cfg.ros.base_frame;
            let pose = telemetry::tcp_pose(&self.model, &self.tcp, &s, stamp, frame);
            let (c, r) = (&self.counters, &mut self.remote);
            Self::count_publish(c, Out::JointStates, &mut r.joint_states, &js);
            Self::count_publish(c, Out::TcpPose, &mut r.tcp_pose, &pose);
        }
    }

    fn statuses_out(&mut self) {
        while let Some(s) = next(&self.local.status.port, &self.counters) {
            let (c, r) = (&self.counters, &mut self.remote);
            if s.in_reply_to == 0 {
                match telemetry::status_json(&s) {
                    Some(data) => {
                        Self::count_publish(c, Out::Status, &mut r.status, &StringMsg { data });
                    }
                    None => c.invalid_local(),
                }
                continue;
            }
            let Some(i) = self
                .pending
                .iter()
                .position(|(seq, _)| *seq == s.in_reply_to)
            else {
                continue;
            };
            let Some((_, command)) = self.pending.remove(i) else {
                continue;
            };
            match telemetry::answer_json(&command, &s) {
                Some(data) => Self::count_publish(
                    c,
                    Out::CommandAnswer,
                    &mut r.command_answer,
                    &StringMsg { data },
                ),
                None => c.invalid_local(),
            }
        }
    }

    fn queries_out(&mut self, now: MonoNs) {
        while let Some(q) = next(&self.local.query.port, &self.counters) {
            if q.validate().is_ok() {
                self.query = Some(q);
                self.query_sent = None;
            } else {
                self.counters.invalid_local();
            }
        }
        let due = self
            .query_sent
            .is_none_or(|t| now.secs_since(t) >= self.cfg.ros.query_repeat_s);
        if let (true, Some(q)) = (due, self.query.as_ref()) {
            if let Some(data) = telemetry::query_text(q) {
                let (c, r) = (&self.counters, &mut self.remote);
                Self::count_publish(
                    c,
                    Out::VisionQuery,
                    &mut r.vision_query,
                    &StringMsg { data },
                );
            }
            self.query_sent = Some(now);
        }
    }

    fn commands_in(&mut self) {
        while let Some(bytes) = self.remote.command.try_next() {
            let text = match inbound::command_text(&bytes) {
                Ok(t) => t,
                Err(reason) => {
                    self.counters.dropped(In::Command, reason);
                    continue;
                }
            };
            self.next_seq = self.next_seq.wrapping_add(1).max(1);
            let Ok(cmd) = PlannerCommand::new(self.next_seq, &text) else {
                continue;
            };
            match self.local.command.port.send_copy(cmd) {
                Ok(_) => {
                    self.counters.forwarded(In::Command);
                    if self.pending.len() == PENDING_COMMANDS {
                        self.pending.pop_front();
                    }
                    self.pending.push_back((self.next_seq, text));
                }
                Err(_) => self.counters.error(),
            }
        }
        let n = self.remote.command.overflowed();
        self.counters.set_queue_full(In::Command, n);
    }

    fn detections_in(&mut self, now: MonoNs) {
        let l = &self.cfg.limits;
        let ctx = DetectionContext {
            query: self.query.as_ref(),
            base_frame: &self.cfg.ros.base_frame,
            clock: &self.clock,
            now,
            max_lead_ns: (l.max_stamp_lead_s * 1e9) as u64,
            max_age_ns: (l.max_stamp_age_s * 1e9) as u64,
            max_detections: l.max_detections,
        };
        while let Some(bytes) = self.remote.detections.try_next() {
            let array = match inbound::decode_detections(&bytes, ctx.max_detections) {
                Ok(a) => a,
                Err(reason) => {
                    self.counters.dropped(In::Detections, reason);
                    continue;
                }
            };
            let (poses, drops) = inbound::detections_to_poses(&array, &ctx);
            for reason in drops {
                self.counters.dropped(In::Detections, reason);
            }
            for pose in poses {
                match self.local.pose.port.send_copy(pose) {
                    Ok(_) => self.counters.forwarded(In::Detections),
                    Err(_) => self.counters.error(),
                }
            }
        }
        let n = self.remote.detections.overflowed();
        self.counters.set_queue_full(In::Detections, n);
    }
}

fn load_model(urdf: Option<&Path>) -> Result<Model, BridgeError> {
    Ok(lbrgrasp_shared::model::load(
        urdf,
        DEFAULT_BASE_LINK,
        DEFAULT_TIP_LINK,
    )?)
}
