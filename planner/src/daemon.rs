//! The planner daemon (issue 6; DESIGN "Time, segments and the atomic swap", "Planner details"):
//! command text → phrase → `vision/query`; `vision/object_pose` → [`PoseFilter`] → [`Task`] →
//! IK → trajectory optimiser → `controller/segment`, with replies and state on `planner/status`
//! and gripper actions on `gripper/command`; the driver's `gripper/state` on the latest command
//! (closed on nothing → the task re-opens and approaches again) when a driver publishes it.
//!
//! Timing (all on the controller's clock, [`RobotNs`], mapped from host time with the latest
//! `controller/state` pair `(t, monotonic)`):
//! - the chain: plan n+1 starts at `t0_{n+1} = t0_n + h` from plan n's sample there (the
//!   optimiser does that from its current plan);
//! - *advance*: as soon as the pending segment has become active (controller time ≥ its t0),
//!   the next one is planned and published, so it is out nearly a whole period before its t0;
//! - *re-solve*: while a segment is still pending and more than `publish_lead_s` ahead, a new
//!   motion goal (re-target after the object moved) is planned again for the same t0 from the
//!   same base (optimiser snapshot/restore) and replaces it — this is what makes pose → segment
//!   latency a solve time, not a period;
//! - *re-base*: if the next t0 is already closer than `publish_lead_s` (the daemon was late),
//!   the start moves forward on the active segment's sample grid to the first sample at least
//!   `publish_lead_s` ahead; the splice there is exact because the optimiser starts from the
//!   active plan's own sample.
//!
//! [`Core`] is the whole logic without IPC (unit-testable with fakes); [`run`] wires it to
//! iceoryx2 through [`crate::ipc`].

use crate::filter::{FilterConfig, MonoNs, PoseFilter, UpdateOutcome};
use crate::ipc::{Bus, IpcError, Prefix};
use crate::language::{self, Command};
use crate::task::{
    FailReason, GripperAction, GripperFeedback, Kinematics, Place, Task, TaskConfig, TaskInput,
};
use lbrgrasp_shared::model::JointVector;
use lbrgrasp_shared::msg::{
    self, ControllerState, FailureCode, GripperCommand, ObjectPose, Phrase, PlannerCommand,
    PlannerStatus, SegmentMsg, StatusText, VisionQuery,
};
use lbrgrasp_shared::traj::Segment;
use nalgebra::{UnitQuaternion, Vector3};
use std::collections::BTreeMap;
use std::time::Duration;

/// `supervisor_flags` bit of `controller/state` set while a fault is latched (the controller's
/// `supervisor::flags::FAULTED`).
const FAULTED_FLAG: u32 = 1 << 31;

/// Controller trajectory time in ns (robot clock).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Default)]
pub struct RobotNs(pub u64);

/// What one optimiser step produced.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepOut {
    /// The plan as a segment (id and t0 are set by the daemon / optimiser).
    pub segment: Segment,
    /// Wall time of the solve in s.
    pub solve_time_s: f64,
    /// Horizon N.
    pub n: usize,
    /// Split N_s (waypoint index + 1), if the waypoint box is imposed.
    pub n_s: Option<usize>,
}

/// The trajectory optimiser as the daemon drives it (MP-TrajOpt in production, fakes in tests).
pub trait Optimizer {
    /// Opaque saved state (plan, clock, horizon bookkeeping).
    type Snapshot;
    /// Sample spacing h in ns.
    fn h_ns(&self) -> u64;
    /// At rest at `q` (rad); the first plan starts at `t0` (controller clock).
    fn reset(&mut self, q: &JointVector, t0: RobotNs) -> Result<(), String>;
    /// New waypoint/goal (rad); resets N_s and N. `motion`: how they move on (a moving object).
    fn set_targets(
        &mut self,
        waypoint: Option<&JointVector>,
        goal: &JointVector,
        motion: Option<&crate::mpc::TargetMotion>,
    ) -> Result<(), String>;
    /// Controller time at which the next plan starts.
    fn next_t0(&self) -> RobotNs;
    /// Moves the next start forward to `t0` (must be on the current plan's sample grid).
    /// `Err` if the optimiser cannot re-base.
    fn rebase(&mut self, t0: RobotNs) -> Result<(), String>;
    /// Saves the state; `None` if the optimiser cannot rewind (then no same-t0 re-solve).
    fn snapshot(&self) -> Option<Self::Snapshot>;
    /// Restores a saved state.
    fn restore(&mut self, s: &Self::Snapshot);
    /// Plans from the current plan at `next_t0`, advances `next_t0` by h.
    fn step(&mut self) -> Result<StepOut, String>;
    /// The joint position (rad) the next plan starts from.
    fn next_q(&self) -> JointVector;
    /// Controller time at which the current plan ends (at rest from then on).
    fn plan_end(&self) -> RobotNs;
}

/// Daemon timing and supervision (config section `[daemon]`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct DaemonConfig {
    /// Replanning period in s; must equal the optimiser's h (default 0.1 s as in the seed).
    pub replan_period_s: f64,
    /// A segment must be published at least this long (s) before its t0; closer means late.
    pub publish_lead_s: f64,
    /// Period of the unsolicited `planner/status` in s.
    pub status_period_s: f64,
    /// The task fails (ControllerLost) after this long (s) without `controller/state`.
    pub controller_timeout_s: f64,
    /// Joint distance (rad, max over joints) of the reference to the goal that counts as arrived.
    pub at_goal_tol_rad: f64,
    /// Reference joint speed (rad/s, max over joints) below which the robot counts as at rest.
    pub at_rest_tol_rad_s: f64,
    /// Consecutive optimiser failures after which the task fails (a failed solve is retried
    /// half a period later, so 3 span about 0.1 s at the default period).
    pub max_solve_failures: u32,
    /// Idle sleep of the loop in s (poll interval of the subscribers).
    pub poll_s: f64,
    /// Distance in rad that IK solutions and plans keep from every joint limit. Must exceed
    /// the controller's `supervisor.position_margin_deg` (2° = 0.035 rad), where it faults.
    #[serde(default = "default_joint_limit_margin_rad")]
    pub joint_limit_margin_rad: f64,
    /// Lowest height in m (base frame) of the TCP point in every plan: the table top plus a
    /// clearance (MP-TrajOpt's linearised table plane, `mpc::Table`).
    #[serde(default = "default_table_tcp_z_min_m")]
    pub table_tcp_z_min_m: f64,
    /// The table rows are added to a plan whose TCP comes within this distance in m of
    /// `table_tcp_z_min_m` (coupled solve; farther away the plane cannot be active).
    #[serde(default = "default_table_activation_margin_m")]
    pub table_activation_margin_m: f64,
    /// While the object is needed (Searching, Approach) and no pose has been accepted for this
    /// long in s, since the query or since the track was lost, the phrase is sent to
    /// `vision/query` again (a new query id). Recovers a detector that missed the object in
    /// one view (the seed's OWLv2 found it in 46 of 50 trials), a tracker that lost it (the
    /// seed cannot re-identify the object then), a query sent before the vision node was up, and
    /// a vision node that restarted. Must exceed the detector's grounding time (OWLv2:
    /// 0.2–0.6 s): a re-query restarts it. 0 = off (one query per task).
    #[serde(default = "default_vision_requery_s")]
    pub vision_requery_s: f64,
}

fn default_vision_requery_s() -> f64 {
    2.0
}

fn default_table_tcp_z_min_m() -> f64 {
    0.003
}
fn default_table_activation_margin_m() -> f64 {
    0.02
}

fn default_joint_limit_margin_rad() -> f64 {
    0.05
}

impl Default for DaemonConfig {
    fn default() -> Self {
        Self {
            replan_period_s: 0.1,
            publish_lead_s: 0.01,
            status_period_s: 0.2,
            controller_timeout_s: 0.5,
            at_goal_tol_rad: 2e-3,
            at_rest_tol_rad_s: 0.01,
            max_solve_failures: 3,
            poll_s: 0.0005,
            joint_limit_margin_rad: default_joint_limit_margin_rad(),
            table_tcp_z_min_m: default_table_tcp_z_min_m(),
            table_activation_margin_m: default_table_activation_margin_m(),
            vision_requery_s: default_vision_requery_s(),
        }
    }
}

/// TCP in the flange frame (config section `[tcp]`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct TcpConfig {
    /// TCP position in the flange frame in m.
    pub position: [f64; 3],
    /// TCP rotation about the flange z axis in rad.
    pub yaw: f64,
}

impl Default for TcpConfig {
    fn default() -> Self {
        Self {
            position: [0.0, 0.0, 0.15],
            yaw: 0.0,
        }
    }
}

/// The whole `config/planner.toml`.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerConfig {
    /// Service prefix (overridden by `--prefix`).
    #[serde(default = "default_prefix")]
    pub prefix: String,
    /// Timing.
    #[serde(default)]
    pub daemon: DaemonConfig,
    /// Pose filter.
    #[serde(default)]
    pub filter: FilterConfig,
    /// Task.
    #[serde(default)]
    pub task: TaskConfig,
    /// TCP.
    #[serde(default)]
    pub tcp: TcpConfig,
    /// Name of the place used when the command names none.
    pub default_place: String,
    /// Named places ("box", "tray", …).
    pub places: BTreeMap<String, Place>,
}

fn default_prefix() -> String {
    msg::DEFAULT_PREFIX.to_string()
}

/// Invalid configuration.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// File unreadable.
    #[error("cannot read {path}: {why}")]
    Read {
        /// Path.
        path: String,
        /// OS reason.
        why: String,
    },
    /// TOML invalid or fields wrong.
    #[error("config: {0}")]
    Parse(String),
    /// A value is out of range.
    #[error("config: {0}")]
    Invalid(String),
}

impl PlannerConfig {
    /// The MP-TrajOpt parameters the daemon runs with: the paper's on the iiwa 14 limits, with
    /// this config's period, joint-limit margin and table plane.
    pub fn mpc_params(&self) -> crate::mpc::Params {
        let mut p = crate::mpc::Params::iiwa14();
        p.h_s = self.daemon.replan_period_s;
        p.q_margin = self.daemon.joint_limit_margin_rad;
        p.table = Some(crate::mpc::Table {
            z_min: self.daemon.table_tcp_z_min_m,
            tcp_offset: Vector3::from(self.tcp.position),
            activation_margin: self.daemon.table_activation_margin_m,
            slack_weight: 1e4,
        });
        p
    }

    /// Parses and validates TOML text.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let c: PlannerConfig =
            toml::from_str(text).map_err(|e| ConfigError::Parse(e.to_string()))?;
        c.validate()?;
        Ok(c)
    }

    /// Reads and validates a file.
    pub fn load(path: &str) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Read {
            path: path.to_string(),
            why: e.to_string(),
        })?;
        Self::from_toml(&text)
    }

    fn validate(&self) -> Result<(), ConfigError> {
        let d = &self.daemon;
        let pos = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ConfigError::Invalid(format!("{name} must be positive")))
            }
        };
        pos("daemon.replan_period_s", d.replan_period_s)?;
        pos("daemon.publish_lead_s", d.publish_lead_s)?;
        pos("daemon.status_period_s", d.status_period_s)?;
        pos("daemon.controller_timeout_s", d.controller_timeout_s)?;
        pos("daemon.at_goal_tol_rad", d.at_goal_tol_rad)?;
        pos("daemon.at_rest_tol_rad_s", d.at_rest_tol_rad_s)?;
        pos("daemon.poll_s", d.poll_s)?;
        pos("daemon.joint_limit_margin_rad", d.joint_limit_margin_rad)?;
        pos(
            "daemon.table_activation_margin_m",
            d.table_activation_margin_m,
        )?;
        if !(d.vision_requery_s.is_finite() && d.vision_requery_s >= 0.0) {
            return Err(ConfigError::Invalid(
                "daemon.vision_requery_s must be finite and >= 0 (0 = off)".into(),
            ));
        }
        if !d.table_tcp_z_min_m.is_finite() {
            return Err(ConfigError::Invalid(
                "daemon.table_tcp_z_min_m must be finite".into(),
            ));
        }
        if d.joint_limit_margin_rad > 0.5 {
            return Err(ConfigError::Invalid(
                "daemon.joint_limit_margin_rad must be at most 0.5 rad".into(),
            ));
        }
        if d.publish_lead_s >= d.replan_period_s {
            return Err(ConfigError::Invalid(
                "daemon.publish_lead_s must be below replan_period_s".into(),
            ));
        }
        PoseFilter::new(self.filter).map_err(|e| ConfigError::Invalid(e.to_string()))?;
        self.task.validate().map_err(ConfigError::Invalid)?;
        if !self.places.contains_key(&self.default_place) {
            return Err(ConfigError::Invalid(format!(
                "default_place \"{}\" is not in [places]",
                self.default_place
            )));
        }
        for (name, p) in &self.places {
            if !(p.position.iter().all(|v| v.is_finite()) && p.yaw.is_finite()) {
                return Err(ConfigError::Invalid(format!("place \"{name}\" not finite")));
            }
        }
        Prefix::new(&self.prefix).map_err(|e| ConfigError::Invalid(e.to_string()))?;
        Ok(())
    }
}

/// What a [`Core`] call asks the IPC side to publish.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Outbox {
    /// Segment for `controller/segment`.
    pub segment: Option<Segment>,
    /// Query for `vision/query`.
    pub query: Option<VisionQuery>,
    /// Command for `gripper/command`.
    pub gripper: Option<GripperCommand>,
    /// Status messages for `planner/status`.
    pub status: Vec<PlannerStatus>,
}

/// Counters for diagnostics and tests.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    /// Segments published.
    pub segments: u64,
    /// Of which re-solves for a still-pending t0.
    pub resolves: u64,
    /// Of which re-based after being late.
    pub rebased: u64,
    /// Optimiser failures.
    pub solve_failures: u64,
    /// Invalid samples dropped (any service).
    pub invalid_input: u64,
    /// Poses gated out by the filter.
    pub poses_rejected: u64,
    /// Poses with another label or query id.
    pub poses_ignored: u64,
    /// Re-solves dropped because they finished too close to their t0.
    pub late_dropped: u64,
    /// Segments the controller reported as rejected.
    pub controller_rejections: u64,
    /// Queries sent again because no pose came (`daemon.vision_requery_s`).
    pub requeries: u64,
}

/// The pending segment (published, not yet active).
#[derive(Clone, Copy, Debug)]
struct Pending<S> {
    /// Start of the pending segment on the controller clock.
    t0: RobotNs,
    /// Optimiser state before that segment was planned (for re-solves).
    base: Option<S>,
    /// Goal version the optimiser had in `base`.
    base_version: u64,
    /// Goal version the pending segment plans to.
    planned_version: u64,
    /// Optimiser state right after planning it (restored when a re-solve fails).
    after: Option<S>,
}

/// The daemon logic without IPC.
pub struct Core<O: Optimizer, K: Kinematics> {
    cfg: PlannerConfig,
    opt: O,
    kin: K,
    filter: PoseFilter,
    task: Task,
    /// Latest controller state and the host time it was received.
    ctrl: Option<ControllerState>,
    ctrl_rx: MonoNs,
    started: bool,
    /// The optimiser's plan is not what the controller runs (rejected, no rewind).
    resync: bool,
    pending: Option<Pending<O::Snapshot>>,
    /// Goal version the optimiser currently has.
    opt_version: u64,
    next_id: u64,
    query_id: u64,
    status_seq: u64,
    gripper_seq: u64,
    /// Latest `gripper/state` (none on a gripper without feedback).
    gripper_state: Option<msg::GripperState>,
    last_status: MonoNs,
    last_solve_s: f64,
    horizon: (u32, u32),
    solve_failures: u32,
    /// After a failed solve, no new attempt before this host time (one half period later): a
    /// failure under load (MaxTime) is not retried at once, so `max_solve_failures` spans time
    /// rather than a burst of ticks.
    retry_after: Option<MonoNs>,
    segment_id: u64,
    /// Capture time of the latest accepted pose, and of the one behind the current goal.
    last_pose_capture: u64,
    /// Host time of the last query, and since when no track is held (re-query).
    query_sent: MonoNs,
    untracked_since: Option<MonoNs>,
    /// An accepted pose arrived since the last tick.
    fresh_pose: bool,
    /// When the current tick started (wall clock, for the lateness check).
    tick_started: std::time::Instant,
    /// Whether the wall time spent in a tick counts in the lateness check (see
    /// [`Core::set_simulated_time`]).
    wall_time_counts: bool,
    goal_capture: u64,
    segment_capture: u64,
    counters: Counters,
}

fn gripper_msg(seq: u64, a: GripperAction) -> GripperCommand {
    match a {
        GripperAction::Open { width_m } => GripperCommand {
            seq,
            action: GripperCommand::OPEN,
            reserved: 0,
            width_m,
            force_n: 0.0,
        },
        GripperAction::Close { force_n } => GripperCommand {
            seq,
            action: GripperCommand::CLOSE,
            reserved: 0,
            width_m: 0.0,
            force_n,
        },
    }
}

impl<O: Optimizer, K: Kinematics> Core<O, K> {
    /// A daemon core; the optimiser's h must equal `daemon.replan_period_s`.
    pub fn new(cfg: PlannerConfig, opt: O, kin: K) -> Result<Self, ConfigError> {
        cfg.validate()?;
        let h_s = opt.h_ns() as f64 * 1e-9;
        if (h_s - cfg.daemon.replan_period_s).abs() > 1e-9 {
            return Err(ConfigError::Invalid(format!(
                "daemon.replan_period_s = {} s differs from the optimiser's h = {h_s} s",
                cfg.daemon.replan_period_s
            )));
        }
        let filter =
            PoseFilter::new(cfg.filter).map_err(|e| ConfigError::Invalid(e.to_string()))?;
        let place = cfg
            .places
            .get(&cfg.default_place)
            .copied()
            .ok_or_else(|| ConfigError::Invalid("default place missing".into()))?;
        Ok(Self {
            task: Task::new(cfg.task, place),
            cfg,
            opt,
            kin,
            filter,
            ctrl: None,
            ctrl_rx: MonoNs(0),
            started: false,
            resync: false,
            pending: None,
            opt_version: 0,
            next_id: 1,
            query_id: 0,
            status_seq: 0,
            gripper_seq: 0,
            gripper_state: None,
            last_status: MonoNs(0),
            last_solve_s: 0.0,
            horizon: (0, 0),
            solve_failures: 0,
            retry_after: None,
            segment_id: 0,
            last_pose_capture: 0,
            query_sent: MonoNs(0),
            untracked_since: None,
            fresh_pose: false,
            tick_started: std::time::Instant::now(),
            wall_time_counts: true,
            goal_capture: 0,
            segment_capture: 0,
            counters: Counters::default(),
        })
    }

    /// Counters.
    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// For a caller that drives `now` in simulated time in which a solve takes none (the
    /// offline trials): the lateness check then ignores the wall time spent in a tick, so a
    /// run depends only on its inputs, not on how fast the host solves. The daemon never calls
    /// it; there a segment that would arrive after its t0 must be dropped.
    pub fn set_simulated_time(&mut self) {
        self.wall_time_counts = false;
    }

    /// The configuration it runs with.
    pub fn config(&self) -> &PlannerConfig {
        &self.cfg
    }

    /// The task.
    pub fn task(&self) -> &Task {
        &self.task
    }

    /// The pose filter (diagnostics: the estimate the task works with).
    pub fn filter(&self) -> &PoseFilter {
        &self.filter
    }

    /// Controller time at host time `now`, from the latest controller state.
    pub fn robot_now(&self, now: MonoNs) -> Option<RobotNs> {
        let c = self.ctrl.as_ref()?;
        let dt = i128::from(now.0) - i128::from(c.monotonic_ns);
        let t = i128::from(c.t_ns) + dt;
        Some(RobotNs(u64::try_from(t.max(0)).unwrap_or(0)))
    }

    fn status(
        &mut self,
        now: MonoNs,
        in_reply_to: u64,
        failure: FailureCode,
        text: &str,
    ) -> PlannerStatus {
        self.status_seq += 1;
        let (pos, yaw) = self
            .task
            .target()
            .map(|(p, y)| ([p.x, p.y, p.z], y))
            .unwrap_or(([0.0; 3], 0.0));
        let state = self.task.state();
        let failure = match (failure, state) {
            (FailureCode::None, crate::task::TaskState::Failed(r)) => r.code(),
            (f, _) => f,
        };
        let text = if text.is_empty() {
            match state {
                crate::task::TaskState::Failed(r) => r.to_string(),
                s if self.task.hovering() => format!("{:?}: object lost, hovering", s.code()),
                s if !self.task.note().is_empty() => {
                    format!("{:?}: {}", s.code(), self.task.note())
                }
                s => format!("{:?}", s.code()),
            }
        } else {
            text.to_string()
        };
        PlannerStatus {
            seq: self.status_seq,
            in_reply_to,
            monotonic_ns: now.0,
            state: state.code() as u32,
            failure: failure as u32,
            segment_id: self.segment_id,
            trigger_capture_ns: self.segment_capture,
            target_position: pos,
            target_yaw: yaw,
            last_solve_s: self.last_solve_s,
            horizon_n: self.horizon.0,
            horizon_ns: self.horizon.1,
            target: Phrase::new_truncated(self.task.object()),
            message: StatusText::new_truncated(&text),
        }
    }

    /// A command from `planner/command`; the reply goes to `out.status`.
    pub fn on_command(&mut self, cmd: &PlannerCommand, now: MonoNs, out: &mut Outbox) {
        let text = match cmd.validate() {
            Ok(t) => t.to_string(),
            Err(e) => {
                self.counters.invalid_input += 1;
                let s = self.status(
                    now,
                    cmd.seq,
                    FailureCode::NotUnderstood,
                    &format!("invalid command: {e}"),
                );
                out.status.push(s);
                return;
            }
        };
        let reply = match language::parse(&text) {
            Err(e) => self.status(now, cmd.seq, FailureCode::NotUnderstood, &e.to_string()),
            Ok(Command::Stop) => {
                let q = self.hold_q();
                self.task.stop(&q, now);
                self.query_id += 1;
                out.query = Some(VisionQuery {
                    query_id: self.query_id,
                    action: VisionQuery::ACTION_STOP,
                    reserved: 0,
                    phrase: Phrase::empty(),
                });
                self.status(now, cmd.seq, FailureCode::Cancelled, "stopped; holding")
            }
            Ok(Command::Grasp { object, place }) => {
                let place_name = place.unwrap_or_else(|| self.cfg.default_place.clone());
                match self.cfg.places.get(&place_name).copied() {
                    None => {
                        let known: Vec<&str> = self.cfg.places.keys().map(String::as_str).collect();
                        self.status(
                            now,
                            cmd.seq,
                            FailureCode::NotUnderstood,
                            &format!(
                                "unknown place \"{place_name}\"; known: {}",
                                known.join(", ")
                            ),
                        )
                    }
                    Some(p) => {
                        match self.task.start(&object, p, now) {
                            Err(e) => self.status(now, cmd.seq, FailureCode::Rejected, &e),
                            Ok(()) => match self.next_track_query(&object, now) {
                                Err(e) => self.status(
                                    now,
                                    cmd.seq,
                                    FailureCode::NotUnderstood,
                                    &e.to_string(),
                                ),
                                Ok(q) => {
                                    self.filter.reset();
                                    self.untracked_since = None;
                                    out.query = Some(q);
                                    self.status(
                                    now,
                                    cmd.seq,
                                    FailureCode::None,
                                    &format!("ok: grasping \"{object}\", placing at \"{place_name}\""),
                                )
                                }
                            },
                        }
                    }
                }
            }
        };
        out.status.push(reply);
    }

    /// A pose from `vision/object_pose`.
    pub fn on_pose(&mut self, pose: &ObjectPose) {
        if pose.validate().is_err() {
            self.counters.invalid_input += 1;
            return;
        }
        let label_ok = pose.label.as_str().is_ok_and(|l| l == self.task.object());
        let query_ok = pose.query_id == 0 || pose.query_id == self.query_id;
        if !label_ok || !query_ok || self.task.state().is_terminal() {
            self.counters.poses_ignored += 1;
            return;
        }
        let [w, x, y, z] = pose.orientation;
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
        match self
            .filter
            .update(MonoNs(pose.capture_ns), &Vector3::from(pose.position), &q)
        {
            Ok(UpdateOutcome::Rejected { .. }) => self.counters.poses_rejected += 1,
            Ok(_) => {
                self.last_pose_capture = pose.capture_ns;
                self.fresh_pose = true;
            }
            Err(_) => self.counters.invalid_input += 1,
        }
    }

    /// A report from `gripper/state`; an invalid one is counted and dropped.
    pub fn on_gripper_state(&mut self, g: &msg::GripperState) {
        if g.validate().is_err() {
            self.counters.invalid_input += 1;
            return;
        }
        // An older report than the one we have (a restarted driver starts again at 1: taken).
        if self
            .gripper_state
            .is_some_and(|p| g.seq <= p.seq && g.seq > 1)
        {
            return;
        }
        self.gripper_state = Some(*g);
    }

    /// A state from `controller/state`, received at host time `now`.
    pub fn on_controller_state(&mut self, s: &ControllerState, now: MonoNs) {
        if s.validate().is_err() {
            self.counters.invalid_input += 1;
            return;
        }
        if self.ctrl.is_some_and(|c| s.t_ns < c.t_ns) {
            // Out of order or a restarted controller: take it, but re-plan from scratch.
            self.started = false;
            self.pending = None;
        }
        if let Some(prev) = self.ctrl.filter(|c| s.rejections > c.rejections) {
            self.counters.controller_rejections = self
                .counters
                .controller_rejections
                .saturating_add(s.rejections - prev.rejections);
            // A rejection while the controller holds our last segment (pending or active) was
            // someone else's segment: ours stands, nothing to rewind.
            let ours_accepted = self.segment_id != 0
                && (s.pending_segment_id == self.segment_id
                    || s.active_segment_id == self.segment_id);
            // Otherwise the controller refused our pending segment and runs on with the active
            // one: plan that t0 again from the state before the rejected plan, if the
            // optimiser can rewind.
            if let Some(p) = self.pending.take_if(|_| !ours_accepted) {
                match p.base {
                    Some(b) => {
                        self.opt.restore(&b);
                        self.opt_version = p.base_version;
                    }
                    None => self.resync = true,
                }
            }
        }
        let newly_faulted = s.supervisor_flags & FAULTED_FLAG != 0
            && self
                .ctrl
                .is_none_or(|c| c.supervisor_flags & FAULTED_FLAG == 0);
        // Segment ids must exceed every id the controller has seen: a restarted planner (or a
        // restarted chain) continues above the controller's, never from 1.
        let seen = s.active_segment_id.max(s.pending_segment_id);
        if seen >= self.next_id {
            self.next_id = seen.saturating_add(1);
        }
        self.ctrl = Some(*s);
        self.ctrl_rx = now;
        if newly_faulted && !self.task.state().is_terminal() {
            // The controller holds where the fault caught it and refuses nothing, but the task
            // cannot go on: say so now instead of waiting for a motion that will not happen.
            let q = JointVector::from(s.q_d);
            self.task
                .fail(FailReason::ControllerFault(s.supervisor_flags), &q, now);
        }
    }

    /// Where to hold: the start of the next plan if planning, else the controller's reference.
    fn hold_q(&self) -> JointVector {
        if self.started {
            self.opt.next_q()
        } else {
            self.ctrl
                .map(|c| JointVector::from(c.q_d))
                .unwrap_or_else(JointVector::zeros)
        }
    }

    fn at_goal(&self) -> bool {
        let (Some(c), Some(g)) = (self.ctrl.as_ref(), self.task.goal()) else {
            return false;
        };
        let d = &self.cfg.daemon;
        let close = c
            .q_d
            .iter()
            .zip(g.goal.iter())
            .all(|(a, b)| (a - b).abs() <= d.at_goal_tol_rad);
        let rest = c.qd_d.iter().all(|v| v.abs() <= d.at_rest_tol_rad_s);
        close && rest
    }

    fn fail_task(&mut self, reason: FailReason, now: MonoNs, out: &mut Outbox) {
        let q = self.hold_q();
        self.task.fail(reason, &q, now);
        let s = self.status(now, 0, FailureCode::None, "");
        out.status.push(s);
    }

    /// Plans and publishes: a re-solve of the pending t0 from its base when a segment is pending,
    /// else the next segment of the chain (re-based if late).
    fn plan(
        &mut self,
        goal: crate::task::MotionGoal,
        t_ctrl: RobotNs,
        lead: u64,
        h: u64,
        now: MonoNs,
        out: &mut Outbox,
    ) {
        let started_at = self.tick_started;
        let previous = self.pending.take();
        let resolving = previous.is_some();
        let mut prev_state = None;
        let (base, base_version) = match previous {
            Some(p) => {
                // Only reached with a base (see `tick`): rewind to before the pending plan.
                if let Some(b) = &p.base {
                    self.opt.restore(b);
                }
                self.opt_version = p.base_version;
                prev_state = Some((p.t0, p.after, p.planned_version));
                (p.base, p.base_version)
            }
            None => {
                let next = self.opt.next_t0();
                if next.0 < t_ctrl.0 + lead {
                    let k = (t_ctrl.0 + lead - next.0).div_ceil(h);
                    let t0 = RobotNs(next.0 + k * h);
                    let rebased = if self.opt.plan_end() <= next {
                        // The plan has ended at rest: any later start is continuous with it.
                        let q = self.opt.next_q();
                        self.opt_version = 0;
                        self.opt.reset(&q, t0)
                    } else {
                        self.opt.rebase(t0)
                    };
                    if let Err(e) = rebased {
                        self.fail_task(
                            FailReason::PlannerError(format!("late and cannot re-base: {e}")),
                            now,
                            out,
                        );
                        return;
                    }
                    self.counters.rebased += 1;
                }
                (self.opt.snapshot(), self.opt_version)
            }
        };
        if goal.version != self.opt_version {
            // A moving goal's reference time on the controller clock (no clock yet: still).
            let motion = goal
                .motion
                .and_then(|m| self.robot_now(m.stamp).map(|t| m.to_target_motion(t.0)));
            if let Err(e) =
                self.opt
                    .set_targets(goal.waypoint.as_ref(), &goal.goal, motion.as_ref())
            {
                self.fail_task(FailReason::Unreachable(e), now, out);
                return;
            }
            self.opt_version = goal.version;
        }
        let t0 = self.opt.next_t0();
        let result = self.opt.step();
        // A segment that would reach the controller after (or too close to) its t0 is rejected
        // there; never publish one. `lead / 2` leaves room for the IPC hop.
        // `now` plus the wall time spent since: the same clock in the daemon and in tests.
        let spent = if self.wall_time_counts {
            u64::try_from(started_at.elapsed().as_nanos()).unwrap_or(u64::MAX)
        } else {
            0
        };
        let late = self
            .robot_now(MonoNs(now.0.saturating_add(spent)))
            .is_some_and(|t| t0.0 < t.0 + lead / 2);
        let result = match result {
            Ok(_) if late => Err(format!("plan for t0 = {} ns finished too late", t0.0)),
            r => r,
        };
        if late && resolving {
            // Dropped re-solve: the published pending plan stays; continue after it.
            self.counters.late_dropped += 1;
            if let Some((t0_prev, after, planned)) = prev_state {
                if let Some(a) = &after {
                    self.opt.restore(a);
                    self.opt_version = planned;
                }
                self.pending = Some(Pending {
                    t0: t0_prev,
                    base,
                    base_version,
                    // Marked as planned for the current goal so the next tick does not retry a
                    // re-solve that cannot make it; the next advance plans to the new goal.
                    planned_version: goal.version,
                    after,
                });
            }
            return;
        }
        match result {
            Ok(s) => {
                self.solve_failures = 0;
                let mut seg = s.segment;
                seg.id = self.next_id;
                seg.t0_ns = t0.0;
                self.next_id += 1;
                self.segment_id = seg.id;
                // The pose behind this segment's goal, if one is waiting to be served.
                self.segment_capture = std::mem::take(&mut self.goal_capture);
                self.last_solve_s = s.solve_time_s;
                self.horizon = (
                    u32::try_from(s.n).unwrap_or(u32::MAX),
                    u32::try_from(s.n_s.unwrap_or(0)).unwrap_or(u32::MAX),
                );
                self.counters.segments += 1;
                if resolving {
                    self.counters.resolves += 1;
                }
                out.segment = Some(seg);
                self.pending = Some(Pending {
                    t0,
                    base,
                    base_version,
                    planned_version: goal.version,
                    after: self.opt.snapshot(),
                });
                // A status per segment carries the latency stamp.
                let st = self.status(now, 0, FailureCode::None, "");
                out.status.push(st);
                self.last_status = now;
            }
            Err(e) if late => {
                // Unpublished advance: rewind so the chain continues from what the controller
                // runs; an optimiser that cannot rewind has lost the chain.
                self.counters.late_dropped += 1;
                match &base {
                    Some(b) => {
                        self.opt.restore(b);
                        self.opt_version = base_version;
                    }
                    None => self.fail_task(FailReason::PlannerError(e), now, out),
                }
            }
            Err(e) => {
                self.counters.solve_failures += 1;
                self.retry_after = Some(MonoNs(now.0.saturating_add(h / 2)));
                // At rest at the goal the kept plan already holds there: a failed step there
                // changes nothing (it is counted, not fatal).
                if !self.at_goal() {
                    self.solve_failures += 1;
                }
                if let Some((t0_prev, after, planned)) = prev_state {
                    // The published pending plan stays valid: go back to the state after it,
                    // so the chain continues from what the controller will run.
                    if let Some(a) = &after {
                        self.opt.restore(a);
                        self.opt_version = planned;
                    }
                    self.pending = Some(Pending {
                        t0: t0_prev,
                        base,
                        base_version,
                        planned_version: planned,
                        after,
                    });
                }
                if self.solve_failures >= self.cfg.daemon.max_solve_failures {
                    self.fail_task(FailReason::PlannerError(e), now, out);
                }
            }
        }
    }

    /// One loop iteration at host time `now`: task, planning, periodic status.
    pub fn tick(&mut self, now: MonoNs, out: &mut Outbox) {
        // Wall time spent in this tick counts against the deadline (IK, solves).
        self.tick_started = std::time::Instant::now();
        let Some(t_ctrl) = self.robot_now(now) else {
            return;
        };
        let lead = (self.cfg.daemon.publish_lead_s * 1e9) as u64;
        let h = self.opt.h_ns().max(1);
        if now.secs_since(self.ctrl_rx) > self.cfg.daemon.controller_timeout_s {
            if !self.task.state().is_terminal() {
                let q = self.hold_q();
                self.task.fail(FailReason::ControllerLost, &q, now);
                out.status.push(self.status(now, 0, FailureCode::None, ""));
            }
            // Nothing can be planned on a clock we no longer see.
            self.started = false;
            self.pending = None;
            return;
        }
        if self.resync {
            self.resync = false;
            if !self.task.state().is_terminal() {
                self.fail_task(
                    FailReason::PlannerError("controller rejected a segment".into()),
                    now,
                    out,
                );
            }
            // Re-start the chain from the controller's reference (the active segment runs to
            // its end at rest; the new chain starts after it).
            self.started = false;
        }
        if !self.started {
            let Some(c) = self.ctrl else { return };
            if c.qd_d
                .iter()
                .any(|v| v.abs() > self.cfg.daemon.at_rest_tol_rad_s)
            {
                // A chain can only start from rest: wait until the active segment has ended.
                return;
            }
            let q = JointVector::from(c.q_d);
            // First plan one full period (at least the lead) ahead.
            let t0 = RobotNs(t_ctrl.0 + lead + h);
            match self.opt.reset(&q, t0) {
                Ok(()) => {
                    self.started = true;
                    self.opt_version = 0;
                    self.pending = None;
                }
                Err(e) => {
                    self.task.fail(FailReason::PlannerError(e), &q, now);
                    return;
                }
            }
        }

        // Task.
        let est = if self.filter.is_tracking(now) {
            self.filter.estimate_at(now)
        } else {
            None
        };
        self.requery_if_untracked(est.is_some(), now, out);
        let input = TaskInput {
            now,
            object: est.as_ref(),
            fresh: self.fresh_pose,
            q: self.opt.next_q(),
            at_goal: self.at_goal(),
            q_ref: self
                .ctrl
                .map(|c| JointVector::from(c.q_d))
                .unwrap_or_else(|| self.opt.next_q()),
            qd_ref: self
                .ctrl
                .map(|c| JointVector::from(c.qd_d))
                .unwrap_or_else(JointVector::zeros),
            // Only a report on our latest command says anything about it.
            gripper: self
                .gripper_state
                .filter(|g| g.command_seq == self.gripper_seq && self.gripper_seq != 0)
                .and_then(|g| GripperFeedback::from_status(g.status)),
        };
        let step = self.task.step(&mut self.kin, &input);
        if let Some(a) = step.gripper {
            self.gripper_seq += 1;
            out.gripper = Some(gripper_msg(self.gripper_seq, a));
        }
        if step.goal_changed {
            // Attributed to a pose only if that pose arrived since the last tick; a re-target
            // from the prediction alone (the object keeps moving between frames) has none.
            // The oldest such pose not yet served is kept, so a wait is never hidden.
            if self.fresh_pose && self.goal_capture == 0 {
                self.goal_capture = self.last_pose_capture;
            }
        }
        self.fresh_pose = false;
        if step.state_changed {
            out.status.push(self.status(now, 0, FailureCode::None, ""));
        }

        // Planning.
        if let Some(goal) = self.task.goal().copied() {
            // The pending segment became active: the next one can be planned.
            if self.pending.as_ref().is_some_and(|p| t_ctrl >= p.t0) {
                self.pending = None;
            }
            let backing_off = self.retry_after.is_some_and(|t| now < t);
            let plan_now = match &self.pending {
                None => !backing_off,
                Some(p) => {
                    !backing_off
                        && goal.version != p.planned_version
                        && p.base.is_some()
                        && p.t0.0 > t_ctrl.0 + lead
                }
            };
            if plan_now {
                self.plan(goal, t_ctrl, lead, h, now, out);
            }
        }
        if now.secs_since(self.last_status) >= self.cfg.daemon.status_period_s {
            self.last_status = now;
            out.status.push(self.status(now, 0, FailureCode::None, ""));
        }
    }
}

impl<O: Optimizer, K: Kinematics> Core<O, K> {
    /// A track query for `object` with the next query id, sent at `now` (the id and the time
    /// advance only for a valid query).
    fn next_track_query(
        &mut self,
        object: &str,
        now: MonoNs,
    ) -> Result<VisionQuery, msg::MsgError> {
        let q = VisionQuery::track(self.query_id + 1, object)?;
        self.query_id += 1;
        self.query_sent = now;
        Ok(q)
    }

    /// Sends the task's phrase to `vision/query` again (new query id) once the object has been
    /// needed and untracked for `daemon.vision_requery_s`, counted from the later of the last
    /// query and the loss of the track.
    fn requery_if_untracked(&mut self, tracking: bool, now: MonoNs, out: &mut Outbox) {
        let period = self.cfg.daemon.vision_requery_s;
        let needed = matches!(
            self.task.state(),
            crate::task::TaskState::Searching | crate::task::TaskState::Approach
        );
        if tracking || !needed || period <= 0.0 {
            self.untracked_since = None;
            return;
        }
        let since = *self.untracked_since.get_or_insert(now);
        let from = MonoNs(since.0.max(self.query_sent.0));
        if now.secs_since(from) < period {
            return;
        }
        let object = self.task.object().to_string();
        let Ok(q) = self.next_track_query(&object, now) else {
            return;
        };
        self.counters.requeries += 1;
        out.query = Some(q);
        let note = format!(
            "no pose of \"{object}\" for {:.1} s: asked vision again (query {})",
            now.secs_since(since),
            self.query_id
        );
        out.status
            .push(self.status(now, 0, FailureCode::None, &note));
    }
}

/// iceoryx2 ports of the daemon.
pub struct Ports {
    query: crate::ipc::Pub<VisionQuery>,
    segment: crate::ipc::Pub<SegmentMsg>,
    status: crate::ipc::Pub<PlannerStatus>,
    gripper: crate::ipc::Pub<GripperCommand>,
    command: crate::ipc::Sub<PlannerCommand>,
    pose: crate::ipc::Sub<ObjectPose>,
    state: crate::ipc::Sub<ControllerState>,
    gripper_state: crate::ipc::Sub<msg::GripperState>,
}

impl Ports {
    /// Opens every service of the daemon.
    pub fn open(bus: &Bus) -> Result<Self, IpcError> {
        Ok(Self {
            query: bus.publisher(&msg::SERVICE_VISION_QUERY)?,
            segment: bus.publisher(&msg::SERVICE_SEGMENT)?,
            status: bus.publisher(&msg::SERVICE_PLANNER_STATUS)?,
            gripper: bus.publisher(&msg::SERVICE_GRIPPER_COMMAND)?,
            command: bus.subscriber(&msg::SERVICE_PLANNER_COMMAND)?,
            pose: bus.subscriber(&msg::SERVICE_OBJECT_POSE)?,
            state: bus.subscriber(&msg::SERVICE_CONTROLLER_STATE)?,
            gripper_state: bus.subscriber(&msg::SERVICE_GRIPPER_STATE)?,
        })
    }

    fn publish(&self, out: &mut Outbox) -> Result<(), IpcError> {
        // Late joiners of the history services (query, status, segment, gripper).
        self.query.update_connections()?;
        self.status.update_connections()?;
        self.segment.update_connections()?;
        self.gripper.update_connections()?;
        if let Some(s) = out.segment.take() {
            self.segment.send(SegmentMsg { segment: s })?;
        }
        if let Some(q) = out.query.take() {
            self.query.send(q)?;
        }
        if let Some(g) = out.gripper.take() {
            self.gripper.send(g)?;
        }
        for s in out.status.drain(..) {
            self.status.send(s)?;
        }
        Ok(())
    }
}

/// Runs the daemon loop until `stop()` returns true or a termination signal arrives.
pub fn run<O: Optimizer, K: Kinematics>(
    bus: &Bus,
    core: &mut Core<O, K>,
    mut stop: impl FnMut(&Core<O, K>) -> bool,
) -> Result<(), IpcError> {
    let ports = Ports::open(bus)?;
    let poll = Duration::from_secs_f64(core.cfg.daemon.poll_s);
    let mut out = Outbox::default();
    while !stop(core) {
        let now = MonoNs::now();
        while let Some(s) = ports.state.recv()? {
            core.on_controller_state(&s, now);
        }
        while let Some(c) = ports.command.recv()? {
            core.on_command(&c, now, &mut out);
        }
        while let Some(p) = ports.pose.recv()? {
            core.on_pose(&p);
        }
        while let Some(g) = ports.gripper_state.recv()? {
            core.on_gripper_state(&g);
        }
        // The tick right after the poses: a re-target is planned and published in this pass.
        core.tick(MonoNs::now(), &mut out);
        ports.publish(&mut out)?;
        match bus.wait(poll) {
            Ok(()) => {}
            Err(IpcError::Terminated) => return Ok(()),
            Err(e) => return Err(e),
        }
    }
    Ok(())
}

/// The analytic IK of `crate::ik` as the task's [`Kinematics`], with the configured TCP;
/// solutions closer than the margin to a joint limit are refused (out of reach for the task).
pub struct AnalyticIk {
    tcp: nalgebra::Isometry3<f64>,
    margin_rad: f64,
}

impl AnalyticIk {
    /// IK for a TCP in the flange frame, keeping `margin_rad` (rad) from every joint limit.
    pub fn new(tcp: &TcpConfig, margin_rad: f64) -> Self {
        Self {
            margin_rad,
            tcp: nalgebra::Isometry3::from_parts(
                nalgebra::Translation3::from(Vector3::from(tcp.position)),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), tcp.yaw),
            ),
        }
    }
}

impl Kinematics for AnalyticIk {
    fn ik(
        &mut self,
        tcp_pose: &nalgebra::Isometry3<f64>,
        q_near: &JointVector,
    ) -> Result<JointVector, String> {
        let q = crate::ik::nearest(tcp_pose, &self.tcp, q_near)
            .map(|s| s.q)
            .map_err(|e| e.to_string())?;
        self.off_the_limits(q)
    }

    fn ik_along(
        &mut self,
        tcp_pose: &nalgebra::Isometry3<f64>,
        q_prev: &JointVector,
    ) -> Result<JointVector, String> {
        // The branch and arm angle of `q_prev`: one analytic solve (~1 µs against ~0.4 ms for
        // the nearest-solution search), continuous along a path. A singular `q_prev` (no arm
        // angle) falls back to the search.
        let q = match crate::ik::arm_angle(q_prev) {
            Ok((gc, psi)) => {
                crate::ik::solve(tcp_pose, &self.tcp, gc, psi).map_err(|e| e.to_string())?
            }
            Err(_) => return self.ik(tcp_pose, q_prev),
        };
        self.off_the_limits(q)
    }

    fn fk(&mut self, q: &JointVector) -> nalgebra::Isometry3<f64> {
        crate::ik::fk(q) * self.tcp
    }
}

impl AnalyticIk {
    fn off_the_limits(&self, q: JointVector) -> Result<JointVector, String> {
        // The optimiser keeps the same margin off the limits (and the controller faults
        // inside its own, smaller one): a solution closer to a limit counts as out of reach.
        let m = lbrgrasp_shared::model::Model::iiwa14();
        let (lo, hi) = (m.position_lower(), m.position_upper());
        let margin = self.margin_rad;
        let near_limit = q
            .iter()
            .zip(lo.iter().zip(hi.iter()))
            .position(|(v, (l, h))| *v < l + margin || *v > h - margin);
        match near_limit {
            Some(j) => Err(format!(
                "joint A{} at {:.3} rad is within {margin} rad of its limit",
                j + 1,
                q.get(j).copied().unwrap_or(f64::NAN)
            )),
            None => Ok(q),
        }
    }
}

/// MP-TrajOpt (`crate::mpc::Planner`) as the daemon's [`Optimizer`]; snapshots are
/// `mpc::PlannerState` (plan, clock, horizon bookkeeping), so same-t0 re-solves replay exactly.
///
/// A daemon late by more than the lead re-bases: the next plan starts at a later t0 on the
/// running plan's grid, from that plan's state there (`mpc::Planner::rebase`); a late start
/// after the plan has ended at rest is re-based by a reset.
pub struct MpcOptimizer {
    planner: crate::mpc::Planner,
}

impl MpcOptimizer {
    /// Builds the planner (all solver structures) from its parameters.
    pub fn new(params: crate::mpc::Params) -> Result<Self, String> {
        crate::mpc::Planner::new(params)
            .map(|planner| Self { planner })
            .map_err(|e| e.to_string())
    }
}

impl Optimizer for MpcOptimizer {
    type Snapshot = crate::mpc::PlannerState;

    fn h_ns(&self) -> u64 {
        (self.planner.params().h_s * 1e9).round() as u64
    }
    fn reset(&mut self, q: &JointVector, t0: RobotNs) -> Result<(), String> {
        self.planner.reset(q, t0.0).map_err(|e| e.to_string())
    }
    fn set_targets(
        &mut self,
        waypoint: Option<&JointVector>,
        goal: &JointVector,
        motion: Option<&crate::mpc::TargetMotion>,
    ) -> Result<(), String> {
        self.planner
            .set_targets(waypoint, goal)
            .and_then(|()| self.planner.set_target_motion(motion.copied()))
            .map_err(|e| e.to_string())
    }
    fn next_t0(&self) -> RobotNs {
        RobotNs(self.planner.next_t0_ns())
    }
    fn rebase(&mut self, t0: RobotNs) -> Result<(), String> {
        self.planner.rebase(t0.0).map_err(|e| e.to_string())
    }
    fn snapshot(&self) -> Option<crate::mpc::PlannerState> {
        Some(self.planner.state())
    }
    fn restore(&mut self, s: &crate::mpc::PlannerState) {
        self.planner.set_state(s);
    }
    fn step(&mut self) -> Result<StepOut, String> {
        let r = self.planner.step().map_err(|e| e.to_string())?;
        Ok(StepOut {
            segment: self.planner.plan().segment,
            solve_time_s: r.solve_time_s,
            n: r.n,
            n_s: r.waypoint_index.map(|k| k + 1),
        })
    }
    fn next_q(&self) -> JointVector {
        JointVector::from(self.planner.next_initial_state().q)
    }
    fn plan_end(&self) -> RobotNs {
        RobotNs(self.planner.plan().segment.end_ns())
    }
}
