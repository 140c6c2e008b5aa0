//! The hardware-in-the-loop rig: one grasp-and-place trial with the real `lbr-controller` and
//! `lbr-planner run` processes against the in-process mock robot, world, gripper and camera
//! (issue 7 "lbr-hil run"; DESIGN.md "Processes and data flow").
//!
//! One trial ([`run_trial`]):
//! 1. writes the run's own `controller.toml` / `planner.toml` into the report folder (the
//!    shipped files with the run's iceoryx2 prefix, and the planner's place set to the scene's
//!    place box), so every run is reproducible from its folder;
//! 2. starts the [`MockRobot`] on loopback (free ports), then the controller (pointed at the
//!    mock, `--rt try`) and the planner, their output captured to `<name>.{stdout,stderr}.log`;
//! 3. waits for MONITORING_READY, starts the FRI overlay, waits for COMMANDING_ACTIVE and for
//!    the first `controller/state` and `planner/status`;
//! 4. starts scene time and the vision stand-in, sends "Please grasp the <object>" on
//!    `planner/command`, and runs the world loop every [`WORLD_PERIOD`]: TCP pose = FK of the
//!    mock's measured q times the planner's TCP offset, gripper commands from the planner, the
//!    gripper's grasp/place physics, the grasped object's mass onto the simulated robot, and the
//!    trace for the report;
//! 5. ends on planner Done/Failed, a safety stop, an FRI session loss, a child exiting, the
//!    timeout or an external stop request, stops the children (SIGTERM, wait, SIGKILL), and
//!    writes the report folder.
//!
//! Success is judged by the world, not by the planner: grasped and placed are the gripper's
//! events, and a trial with a safety stop or a session loss is a failure even if the object
//! ended in the box.

pub mod bus;
pub mod children;
pub mod controller_exit;
pub mod host;
pub mod report;

use std::collections::HashMap;
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use lbrgrasp_shared::fri::{SafetyState, SessionState};
use lbrgrasp_shared::msg::{self, FailureCode, PlannerCommand, TaskStateCode};
use lbrgrasp_shared::{dynamics, JointVector, Model};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use self::bus::RigBus;
use self::children::{ChildProc, StopOutcome};
use self::report::{ReportFiles, RunEvent, RunRecord, Sample};
use crate::robot::recorder::Direction;
use crate::robot::{Counters, HilConfig, MockRobot, MockRobotHandle, RobotState};
use crate::world::gripper::{Gripper, GripperCommand, GripperEventKind};
use crate::world::scene::{MotionKind, ObjectKind, ObjectMotion, Scene};
use crate::world::vision::{spawn_ipc, SceneClock, VisionIpcStats, VisionSim};
use crate::world::SceneFileConfig;

/// Period of the world loop (gripper, payload, trace): 2 ms, well above the gripper's 100 Hz.
pub const WORLD_PERIOD: Duration = Duration::from_millis(2);
/// Period in s of the `gripper/state` reports (a gripper driver's status rate).
const GRIPPER_STATE_PERIOD_S: f64 = 0.02;
/// Trace sample period in s.
const SAMPLE_PERIOD_S: f64 = 0.01;
/// Period in s of draining the mock robot's recorder for reply latencies.
const LATENCY_PERIOD_S: f64 = 0.1;
/// Longest wait for the controller to bring the session to MONITORING_READY and then
/// COMMANDING_ACTIVE, and for the first planner status.
const STARTUP_TIMEOUT: Duration = Duration::from_secs(20);
/// SIGTERM → SIGKILL grace of the children (the controller brings the arm to rest first).
const CHILD_GRACE: Duration = Duration::from_secs(5);

/// Where the rig finds the binaries and configuration files.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RigPaths {
    /// Folder holding `lbr-controller` and `lbr-planner` (normally target/<profile>/).
    pub bin_dir: PathBuf,
    /// Folder holding `controller.toml`, `planner.toml`, `scene.toml` and `hil.toml`.
    pub config_dir: PathBuf,
}

impl RigPaths {
    /// Resolves the folders: explicit values win; otherwise the binaries are next to the
    /// current executable (one level up when it runs from `target/<profile>/deps/`, as test
    /// binaries do), and the configuration is `./config`, else `<bin_dir>/../../config` (the
    /// repository's `config/` seen from `target/<profile>/`).
    pub fn locate(bin_dir: Option<PathBuf>, config_dir: Option<PathBuf>) -> Result<Self, String> {
        let bin_dir = match bin_dir {
            Some(d) => d,
            None => {
                let exe = std::env::current_exe()
                    .map_err(|e| format!("cannot locate the current executable: {e}"))?;
                let dir = exe
                    .parent()
                    .map(Path::to_path_buf)
                    .ok_or("current executable has no folder")?;
                if dir.file_name().is_some_and(|n| n == "deps") {
                    dir.parent().map(Path::to_path_buf).unwrap_or(dir)
                } else {
                    dir
                }
            }
        };
        let config_dir = match config_dir {
            Some(d) => d,
            None => {
                let here = PathBuf::from("config");
                let from_bin = bin_dir.join("../../config");
                if here.join("scene.toml").is_file() {
                    here
                } else if from_bin.join("scene.toml").is_file() {
                    from_bin
                } else {
                    return Err("cannot find the config folder (tried ./config and \
                                <bin_dir>/../../config); pass --config-dir"
                        .into());
                }
            }
        };
        Ok(Self {
            bin_dir,
            config_dir,
        })
    }

    /// Path of binary `name` in [`RigPaths::bin_dir`], checked to exist.
    pub fn binary(&self, name: &str) -> Result<PathBuf, String> {
        let p = self.bin_dir.join(name);
        if p.is_file() {
            Ok(p)
        } else {
            Err(format!(
                "{} not found (build it: cargo build --release -p {})",
                p.display(),
                match name {
                    "lbr-controller" => "lbrgrasp-controller",
                    _ => "lbrgrasp-planner",
                }
            ))
        }
    }
}

/// One trial to run.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialSpec {
    /// Run name (folder name, part of the IPC prefix).
    pub name: String,
    /// Target object.
    pub object: ObjectKind,
    /// How it moves.
    pub motion: MotionKind,
    /// Speed override in m/s (`None` = drawn from the scene config's range).
    pub speed_mps: Option<f64>,
    /// Factor applied to the (drawn or given) speed, dimensionless.
    pub speed_scale: f64,
    /// Seed of the scene motion and the vision stand-in.
    pub seed: u64,
    /// Longest trial time in s from the command to Done.
    pub timeout_s: f64,
    /// Report folder.
    pub out_dir: PathBuf,
    /// SCHED_FIFO priority of the mock robot thread (`None` = normal priority).
    pub robot_priority: Option<i32>,
    /// Override of the mock robot's quality window in ms (`None` = `config/hil.toml`). A longer
    /// window tolerates longer host stalls before the robot ends commanding on quality.
    pub quality_window_ms: Option<u32>,
}

/// Figures of one trial beyond the [`RunRecord`].
#[derive(Debug, Clone, PartialEq)]
pub struct TrialResult {
    /// Everything the report shows.
    pub record: RunRecord,
    /// The files written (absent if writing the report failed; see `report_error`).
    pub report: Option<ReportFiles>,
    /// Why the report could not be written.
    pub report_error: Option<String>,
    /// Mock robot counters at the end.
    pub robot: Counters,
    /// Whether the mock robot went into a safety stop.
    pub safety_stop: bool,
    /// Times commanding ended for a reason other than the rig's own stop (FRI session loss).
    pub session_losses: u64,
    /// Vision stand-in counters.
    pub vision: VisionIpcStats,
    /// Largest controller cycle compute time in ns reported on `controller/state`.
    pub controller_cycle_max_ns: u64,
    /// Segments the controller rejected.
    pub controller_rejections: u64,
    /// Wall time of the trial in s, set-up and report included.
    pub wall_s: f64,
    /// CPU time the hypervisor took from this machine during the trial (steal summed over
    /// CPUs, /proc/stat), in ms; `None` where not readable. Hundreds of ms go with stalls of
    /// the real-time threads that no priority prevents (and with FRI session losses).
    pub host_steal_ms: Option<u64>,
    /// The controller's largest |τ_ext| per joint while commanding without a fault (its exit
    /// summary), N·m: how close the trial came to the contact limits. `None` if the controller
    /// did not end with a summary.
    pub max_external_torque_nm: Option<[f64; 7]>,
    /// Commanded torques as the mock robot received them (only with
    /// [`RigSetup::record_torque`]; all zero otherwise).
    pub torque: TorqueFigures,
}

/// Commanded joint torques seen at the robot: the torque of every command the mock robot
/// received and accepted in COMMANDING_ACTIVE, decoded from its recorder (so it is what went
/// over the wire, not what the controller reports about itself).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TorqueFigures {
    /// Accepted COMMANDING_ACTIVE commands with a torque.
    pub commands: u64,
    /// Largest |τ| per joint in N·m.
    pub peak_abs_nm: [f64; 7],
    /// Largest |Δτ| / Δt per joint in N·m/s between consecutive commands, Δt being the robot
    /// time between the monitoring messages they answer (`reflectedSequenceCounter` × send
    /// period): the rate of the command stream the controller produced. The first command
    /// after COMMANDING_WAIT counts against zero (the robot applied no overlay torque before).
    pub peak_rate_nm_s: [f64; 7],
    /// Largest |Δτ| / Δt per joint in N·m/s of the torque the robot applied (the last command
    /// received in each robot cycle, Δt = robot time between those cycles). Above
    /// `peak_rate_nm_s` only when host stalls bunch several replies into one robot cycle.
    pub peak_applied_rate_nm_s: [f64; 7],
}

/// Robot-side torque bookkeeping (see [`TorqueFigures`]).
#[derive(Debug, Clone, Default)]
struct TorqueTracker {
    figures: TorqueFigures,
    /// Send period of the robot in ns.
    period_ns: u64,
    /// Last accepted ACTIVE command: answered sequence counter and torque (`None` after a
    /// non-active command: the next one counts against zero torque).
    last_cmd: Option<(u32, [f64; 7])>,
    /// Whether the previous command was outside COMMANDING_ACTIVE.
    from_zero: bool,
    /// Applied torque of the previous robot cycle (sim ns, τ) and of the current one.
    prev_tick: Option<(u64, [f64; 7])>,
    cur_tick: Option<(u64, [f64; 7])>,
}

fn max_rate(peak: &mut [f64; 7], a: &[f64; 7], b: &[f64; 7], dt_s: f64) {
    if dt_s > 0.0 {
        for ((p, x), y) in peak.iter_mut().zip(a).zip(b) {
            *p = p.max((x - y).abs() / dt_s);
        }
    }
}

impl TorqueTracker {
    fn new(period_ns: u64) -> Self {
        Self {
            period_ns: period_ns.max(1),
            from_zero: true,
            ..Self::default()
        }
    }

    fn finish_tick(&mut self) {
        if let Some((t, tau)) = self.cur_tick.take() {
            if let Some((t0, tau0)) = self.prev_tick {
                let dt = t.saturating_sub(t0).max(self.period_ns) as f64 * 1e-9;
                max_rate(&mut self.figures.peak_applied_rate_nm_s, &tau, &tau0, dt);
            }
            self.prev_tick = Some((t, tau));
        }
    }

    /// One recorded received datagram.
    fn on_received(&mut self, e: &crate::robot::recorder::Event) {
        if e.bytes.is_empty() || e.error_code.is_some() {
            return;
        }
        let Ok(cmd) = lbrgrasp_shared::fri::decode_command(&e.bytes) else {
            return;
        };
        if e.session != SessionState::CommandingActive {
            // The robot applies no overlay torque outside COMMANDING_ACTIVE.
            self.finish_tick();
            self.prev_tick = Some((e.sim_ns, [0.0; 7]));
            self.last_cmd = None;
            self.from_zero = true;
            return;
        }
        let Some(tau) = cmd.joint_torque else {
            return;
        };
        let f = &mut self.figures;
        f.commands += 1;
        for (p, t) in f.peak_abs_nm.iter_mut().zip(&tau) {
            *p = p.max(t.abs());
        }
        let refl = cmd.reflected_sequence_counter;
        match self.last_cmd {
            Some((r0, tau0)) => {
                let d = refl.wrapping_sub(r0);
                // d = 0: a second answer to the same message; d ≥ 2^31: reordered.
                if d > 0 && d < (1 << 31) {
                    let dt = f64::from(d) * self.period_ns as f64 * 1e-9;
                    max_rate(&mut f.peak_rate_nm_s, &tau, &tau0, dt);
                }
            }
            None if self.from_zero => {
                let dt = self.period_ns as f64 * 1e-9;
                max_rate(&mut f.peak_rate_nm_s, &tau, &[0.0; 7], dt);
            }
            None => {}
        }
        self.from_zero = false;
        self.last_cmd = Some((refl, tau));
        match self.cur_tick {
            Some((t, _)) if t == e.sim_ns => self.cur_tick = Some((t, tau)),
            _ => {
                self.finish_tick();
                self.cur_tick = Some((e.sim_ns, tau));
            }
        }
    }
}

/// What a fault scenario (issue 8, `lbr-hil faults`) may change about a trial before it
/// starts. [`run_trial`] uses the defaults, which are the plain trial.
#[derive(Debug, Clone)]
pub struct RigSetup {
    /// The mock robot's settings (faults, quality window, recorder).
    pub robot: crate::robot::MockFriConfig,
    /// `--robot` of the controller (default: the mock robot's exact address); e.g.
    /// `127.0.0.1:0` makes the controller accept datagrams from any port of that IP.
    pub controller_robot: Option<String>,
    /// Extra lines appended to the run's `controller.toml` (TOML text).
    pub controller_toml_extra: String,
    /// Keep going when commanding ends (the scenario is about it); otherwise it ends the trial.
    pub tolerate_session_loss: bool,
    /// Keep going when a child exits (the scenario kills or restarts it).
    pub tolerate_child_exit: bool,
    /// Decode every received command for [`TorqueFigures`] (keeps the datagram bytes in the
    /// robot's recorder).
    pub record_torque: bool,
}

/// Everything a [`TrialHook`] may touch in one world-loop iteration.
pub struct HookCtx<'a> {
    /// Scene time in s (0 = the command was about to be sent).
    pub t_s: f64,
    /// The mock robot.
    pub robot: &'a MockRobotHandle,
    /// The robot's state read this iteration.
    pub robot_state: &'a RobotState,
    /// The controller process.
    pub controller: &'a mut ChildProc,
    /// The planner process.
    pub planner: &'a mut ChildProc,
    /// The rig's IPC ports (planner/command publisher among them).
    pub bus: &'a mut RigBus,
    /// The world (objects can be moved or hidden from the camera).
    pub scene: &'a Mutex<Scene>,
    /// Controller states received this iteration, oldest first.
    pub states: &'a [msg::ControllerState],
    /// Planner statuses received this iteration, oldest first.
    pub statuses: &'a [msg::PlannerStatus],
    /// The controller's FRI address (its UDP port on loopback).
    pub controller_addr: std::net::SocketAddr,
    /// Progress lines (the trial's log).
    pub progress: &'a mut dyn FnMut(&str),
}

/// A fault scenario's hooks into one trial. Every method has a do-nothing default.
pub trait TrialHook {
    /// Adjusts the set-up before anything starts.
    fn setup(&mut self, _setup: &mut RigSetup) {}
    /// Called once the run's IPC prefix is known and before the children start (services the
    /// scenario creates here get its QoS, e.g. a second segment publisher).
    fn before_children(&mut self, _prefix: &str) -> Result<(), String> {
        Ok(())
    }
    /// Called every world-loop iteration ([`WORLD_PERIOD`]) after the rig's own checks;
    /// `Some(reason)` ends the trial (counted as not done, with that reason).
    fn tick(&mut self, _ctx: &mut HookCtx<'_>) -> Option<String> {
        None
    }
    /// While `true`, the planner's Done/Failed does not end the trial yet (the scenario is
    /// still measuring); the trial then ends with the planner's outcome once it turns `false`,
    /// or with the reason [`TrialHook::tick`] returns.
    fn busy(&self) -> bool {
        false
    }
    /// Called after the children were stopped, before the report is written; the controller
    /// and planner stderr logs are complete.
    fn after(&mut self, _controller: &ChildProc, _planner: &ChildProc) {}
}

/// The plain trial: no hooks.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoHook;

impl TrialHook for NoHook {}

impl TrialResult {
    /// Grasped, placed, no safety stop and no session loss.
    pub fn succeeded(&self) -> bool {
        self.record.succeeded() && !self.safety_stop && self.session_losses == 0
    }
}

/// A run-unique iceoryx2 prefix (≤ 64 characters of `[A-Za-z0-9_.-]`).
pub fn ipc_prefix(name: &str) -> String {
    let clean: String = name
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
        .collect();
    let mut p = format!("lbrhil-{}-{clean}", std::process::id());
    p.truncate(64);
    p.trim_end_matches('-').to_string()
}

/// A loopback UDP port that is free right now (bound and released; the small race with other
/// processes is acceptable on a test host).
fn free_udp_port() -> Result<u16, String> {
    let s = UdpSocket::bind("127.0.0.1:0").map_err(|e| format!("no free UDP port: {e}"))?;
    s.local_addr()
        .map(|a| a.port())
        .map_err(|e| format!("no free UDP port: {e}"))
}

fn read_table(path: &Path) -> Result<toml::Table, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    text.parse::<toml::Table>()
        .map_err(|e| format!("{}: {e}", path.display()))
}

fn sub_table<'a>(t: &'a mut toml::Table, key: &str) -> Result<&'a mut toml::Table, String> {
    let v = t
        .entry(key.to_string())
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    v.as_table_mut()
        .ok_or_else(|| format!("`{key}` must be a table"))
}

fn floats(v: Option<&toml::Value>) -> Option<Vec<f64>> {
    v?.as_array()?
        .iter()
        .map(|x| x.as_float().or_else(|| x.as_integer().map(|i| i as f64)))
        .collect()
}

/// The run's configuration files and what the rig needs from them.
struct RunConfigs {
    controller_toml: PathBuf,
    planner_toml: PathBuf,
    /// TCP in the flange frame (the planner's `[tcp]`).
    flange_t_tcp: Isometry3<f64>,
    /// The planner's re-target distance in m (`task.retarget_position_m`): a target step at
    /// least this large during the approach is one closed-loop replan.
    retarget_m: f64,
}

/// Writes the run's `controller.toml` and `planner.toml` into `dir`.
/// The place a run's planner puts `object` at (object origin, m, base frame): the scene's place
/// box, 2 cm above its floor — released, not pressed into it (a wrist that sags under the load
/// brings the object lower than planned).
pub fn run_place_m(scene: &SceneFileConfig, object: ObjectKind) -> [f64; 3] {
    let [cx, cy, cz] = scene.scene.place.center_m;
    [cx, cy, cz + 0.5 * object.spec().size_m[2] + 0.02]
}

/// The grasp height above the object origin (m) a run's planner gets for `object`. It comes
/// from the object's model (FoundationPose needs the CAD model anyway; its grasp annotation
/// travels with it). The planner has no per-object horizontal grasp offset, so that part of the
/// grasp frame stays unknown to it.
pub fn run_grasp_height_m(object: ObjectKind) -> f64 {
    object.spec().grasp.offset_m[2]
}

fn write_run_configs(
    paths: &RigPaths,
    dir: &Path,
    prefix: &str,
    scene: &SceneFileConfig,
    object: ObjectKind,
) -> Result<RunConfigs, String> {
    // Controller: the shipped file (all keys optional) with the run's prefix.
    let shipped = paths.config_dir.join("controller.toml");
    let mut ctrl = if shipped.is_file() {
        read_table(&shipped)?
    } else {
        toml::Table::new()
    };
    sub_table(&mut ctrl, "ipc")?.insert("prefix".into(), prefix.into());
    let controller_toml = dir.join("controller.toml");
    report::write_atomic(&controller_toml, ctrl.to_string().as_bytes())
        .map_err(|e| e.to_string())?;

    // Planner: prefix, and the place box of this scene as the default place (object origin
    // just above the box floor, so the release height is within the box's drop tolerance).
    let mut plan = read_table(&paths.config_dir.join("planner.toml"))?;
    plan.insert("prefix".into(), prefix.into());
    let default_place = plan
        .get("default_place")
        .and_then(toml::Value::as_str)
        .ok_or("planner.toml: `default_place` missing")?
        .to_string();
    let [cx, cy, z] = run_place_m(scene, object);
    let places = sub_table(&mut plan, "places")?;
    let place = sub_table(places, &default_place)?;
    place.insert(
        "position".into(),
        toml::Value::Array(vec![cx.into(), cy.into(), z.into()]),
    );
    place.insert("yaw".into(), 0.0.into());
    let grasp_z = run_grasp_height_m(object);
    sub_table(&mut plan, "task")?.insert("grasp_height_m".into(), grasp_z.into());
    let tcp = plan.get("tcp").and_then(toml::Value::as_table);
    let pos = floats(tcp.and_then(|t| t.get("position"))).unwrap_or(vec![0.0, 0.0, 0.15]);
    let yaw = tcp
        .and_then(|t| t.get("yaw"))
        .and_then(toml::Value::as_float)
        .unwrap_or(0.0);
    let [px, py, pz] = <[f64; 3]>::try_from(pos.as_slice())
        .map_err(|_| "planner.toml: tcp.position needs 3 numbers")?;
    let retarget_m = plan
        .get("task")
        .and_then(|t| t.get("retarget_position_m"))
        .and_then(toml::Value::as_float)
        .unwrap_or(0.01);
    let planner_toml = dir.join("planner.toml");
    report::write_atomic(&planner_toml, plan.to_string().as_bytes()).map_err(|e| e.to_string())?;
    Ok(RunConfigs {
        controller_toml,
        planner_toml,
        flange_t_tcp: Isometry3::from_parts(
            Translation3::new(px, py, pz),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
        ),
        retarget_m,
    })
}

/// Mock robot settings of a run: the shipped `[mock_fri]` on free loopback ports, overlay
/// started by the rig, recorder without bytes (latencies only).
fn robot_config(
    paths: &RigPaths,
    controller_port: u16,
    quality_window_ms: Option<u32>,
) -> Result<HilConfig, String> {
    let p = paths.config_dir.join("hil.toml");
    let mut cfg = if p.is_file() {
        let text = std::fs::read_to_string(&p).map_err(|e| format!("{}: {e}", p.display()))?;
        HilConfig::from_toml(&text).map_err(|e| format!("{}: {e}", p.display()))?
    } else {
        HilConfig::default()
    };
    let m = &mut cfg.mock_fri;
    m.listen = "127.0.0.1:0".into();
    m.client = format!("127.0.0.1:{controller_port}");
    m.session.auto_overlay_after_ms = None;
    m.recorder.keep_bytes = false;
    m.recorder.capacity = 200_000;
    if let Some(w) = quality_window_ms {
        m.quality.window_ms = w;
    }
    m.validate()?;
    Ok(cfg)
}

fn state_name(code: u32) -> String {
    TaskStateCode::try_from(code).map_or_else(|_| format!("state {code}"), |s| format!("{s:?}"))
}

/// Mutable bookkeeping of the world loop.
struct Trial {
    record: RunRecord,
    scene_clock: Option<SceneClock>,
    last_state: Option<u32>,
    /// The planner's last status message shown in the progress.
    last_message: String,
    /// Approach target at the last counted replan.
    last_target: Option<[f64; 3]>,
    /// Target step in m that counts as a replan.
    retarget_m: f64,
    last_segment: u64,
    q_d: Option<[f64; 7]>,
    controller_cycle_max_ns: u64,
    controller_rejections: u64,
    supervisor_flags: u32,
    sent_ns: HashMap<u32, u64>,
    miss: Option<String>,
    placed_error: Option<String>,
    torque: TorqueTracker,
}

impl Trial {
    fn t(&self) -> f64 {
        self.scene_clock.map_or(0.0, |c| c.now_s())
    }

    fn event(&mut self, progress: &mut dyn FnMut(&str), kind: &str, detail: String) {
        let t_s = self.t();
        progress(&format!("[{t_s:7.2} s] {kind}: {detail}"));
        self.record.events.push(RunEvent {
            t_s,
            kind: kind.into(),
            detail,
        });
    }
}

/// Why the world loop ended.
enum End {
    Done,
    Failed(String),
}

/// Runs one trial; see the module documentation. `Err` only for set-up problems that make the
/// trial meaningless (missing binary or config); everything that goes wrong once the rig runs is
/// a failed trial with its reason in `record.outcome.failure`.
pub fn run_trial(
    paths: &RigPaths,
    spec: &TrialSpec,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&str),
) -> Result<TrialResult, String> {
    run_trial_with(paths, spec, stop, progress, &mut NoHook)
}

/// [`run_trial`] with a scenario's [`TrialHook`] (issue 8 fault campaign).
pub fn run_trial_with(
    paths: &RigPaths,
    spec: &TrialSpec,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&str),
    hook: &mut dyn TrialHook,
) -> Result<TrialResult, String> {
    let wall = Instant::now();
    let steal_at_start = host::host_steal_ms();
    let controller_bin = paths.binary("lbr-controller")?;
    let planner_bin = paths.binary("lbr-planner")?;
    let scene_cfg =
        SceneFileConfig::load(&paths.config_dir.join("scene.toml")).map_err(|e| e.to_string())?;
    std::fs::create_dir_all(&spec.out_dir)
        .map_err(|e| format!("{}: {e}", spec.out_dir.display()))?;
    let prefix = ipc_prefix(&spec.name);
    let cfgs = write_run_configs(paths, &spec.out_dir, &prefix, &scene_cfg, spec.object)?;
    let controller_port = free_udp_port()?;
    let robot_cfg = robot_config(paths, controller_port, spec.quality_window_ms)?;
    let mut setup = RigSetup {
        robot: robot_cfg.mock_fri,
        controller_robot: None,
        controller_toml_extra: String::new(),
        tolerate_session_loss: false,
        tolerate_child_exit: false,
        record_torque: false,
    };
    hook.setup(&mut setup);
    if setup.record_torque {
        setup.robot.recorder.keep_bytes = true;
    }
    if !setup.controller_toml_extra.is_empty() {
        let mut text = std::fs::read_to_string(&cfgs.controller_toml)
            .map_err(|e| format!("{}: {e}", cfgs.controller_toml.display()))?;
        text.push('\n');
        text.push_str(&setup.controller_toml_extra);
        report::write_atomic(&cfgs.controller_toml, text.as_bytes()).map_err(|e| e.to_string())?;
    }
    let period_ns = u64::from(setup.robot.session.send_period_ms) * 1_000_000;

    // The scene: the drawn speed times the scale (an explicit speed replaces the drawn one).
    let drawn = ObjectMotion::new(
        &scene_cfg.scene,
        spec.object.spec(),
        spec.motion,
        spec.speed_mps,
        spec.seed,
    )
    .speed_mps();
    let speed =
        (spec.speed_scale != 1.0 || spec.speed_mps.is_some()).then_some(drawn * spec.speed_scale);
    let scene = Arc::new(Mutex::new(Scene::single(
        &scene_cfg.scene,
        spec.object,
        spec.motion,
        speed,
        spec.seed,
    )));
    let speed_now = scene
        .lock()
        .map(|s| s.objects.first().map_or(0.0, |o| o.motion.speed_mps()))
        .unwrap_or(0.0);

    let mut trial = Trial {
        record: RunRecord {
            name: spec.name.clone(),
            object: spec.object.phrase().to_string(),
            motion: spec.motion.name().to_string(),
            seed: spec.seed,
            ..RunRecord::default()
        },
        scene_clock: None,
        last_state: None,
        last_message: String::new(),
        last_target: None,
        retarget_m: cfgs.retarget_m,
        last_segment: 0,
        q_d: None,
        controller_cycle_max_ns: 0,
        controller_rejections: 0,
        supervisor_flags: 0,
        sent_ns: HashMap::new(),
        miss: None,
        placed_error: None,
        torque: TorqueTracker::new(period_ns),
    };
    trial.event(
        progress,
        "start",
        format!(
            "{} {} at {speed_now:.3} m/s, seed {}, prefix {prefix}",
            spec.object.phrase(),
            spec.motion.name(),
            spec.seed
        ),
    );

    let mut robot = spawn_robot_rt(
        setup.robot.clone(),
        spec.robot_priority,
        &mut trial,
        progress,
    )?;
    let mut bus = RigBus::open(&prefix)?;
    hook.before_children(&prefix)?;
    let robot_addr = robot.local_addr();
    let controller_robot = setup
        .controller_robot
        .clone()
        .unwrap_or_else(|| robot_addr.to_string());
    let mut controller = ChildProc::spawn(
        "controller",
        &controller_bin,
        &[
            "--robot".into(),
            controller_robot,
            "--port".into(),
            controller_port.to_string(),
            "--bind".into(),
            "127.0.0.1".into(),
            "--rt".into(),
            "try".into(),
            "--config".into(),
            cfgs.controller_toml.display().to_string(),
            "--ipc-prefix".into(),
            prefix.clone(),
        ],
        &spec.out_dir,
        CHILD_GRACE,
    )?;
    let mut planner = ChildProc::spawn(
        "planner",
        &planner_bin,
        &[
            "run".into(),
            "--config".into(),
            cfgs.planner_toml.display().to_string(),
            "--prefix".into(),
            prefix.clone(),
        ],
        &spec.out_dir,
        CHILD_GRACE,
    )?;

    let model = Model::iiwa14();
    let mut vision = None;
    let mut injected = None;
    // The world loop shares the robot's state and recorder mutexes with the FIFO robot thread;
    // at normal priority it could be preempted while holding one and stall the robot for tens
    // of ms (priority inversion). So it runs FIFO too, just below the robot; the children are
    // already started (they would inherit it) and the vision thread is spawned at normal
    // priority.
    let world_priority = spec.robot_priority.map(|p| (p - 10).max(1));
    let world_fifo = world_priority.is_some_and(|p| set_thread_fifo(Some(p)));
    let end = match startup(&robot, &mut bus, &mut [&mut controller, &mut planner], stop) {
        Err(why) => End::Failed(why),
        Ok(()) => {
            trial.event(
                progress,
                "rig",
                "COMMANDING_ACTIVE, controller and planner up".into(),
            );
            let clock = SceneClock::start_now();
            trial.scene_clock = Some(clock);
            if world_fifo {
                set_thread_fifo(None);
            }
            let sim = VisionSim::new(scene_cfg.vision, spec.seed);
            injected = sim.detection_failure();
            if let Some(f) = injected {
                // Evaluation only: the planner learns nothing of it.
                trial.event(
                    progress,
                    "vision",
                    format!("seeded detection failure this trial: {f}"),
                );
            }
            let spawned = spawn_ipc(&prefix, sim, Arc::clone(&scene), clock);
            if world_fifo {
                set_thread_fifo(world_priority);
            }
            match spawned {
                Err(e) => End::Failed(e.to_string()),
                Ok(v) => {
                    vision = Some(v);
                    world_loop(
                        &mut WorldIo {
                            robot: &robot,
                            bus: &mut bus,
                            children: [&mut controller, &mut planner],
                            scene: &scene,
                            gripper: Gripper::new(scene_cfg.gripper),
                            model: &model,
                            flange_t_tcp: cfgs.flange_t_tcp,
                            stop,
                            timeout_s: spec.timeout_s,
                            hook: &mut *hook,
                            setup: &setup,
                            controller_addr: std::net::SocketAddr::from((
                                [127, 0, 0, 1],
                                controller_port,
                            )),
                        },
                        &mut trial,
                        progress,
                    )
                }
            }
        }
    };

    if world_fifo {
        set_thread_fifo(None);
    }
    // Judge the robot before the rig ends the session itself, then end the overlay the way a
    // robot application does (the arm holds under the robot's own position control), so that
    // stopping the controller is not counted as a session loss.
    let judged = robot.state();
    if judged.session == SessionState::CommandingActive {
        robot.stop_overlay();
        let _ = robot.wait_for(Duration::from_millis(500), |s| {
            !matches!(
                s.session,
                SessionState::CommandingActive | SessionState::CommandingWait
            )
        });
    }
    // Stop in dependency order: the planner (no new segments), the controller (damped stop
    // while the robot still answers), the camera, then the robot.
    let vision_stats = vision
        .map(|v| v.stop().unwrap_or_default())
        .unwrap_or_default();
    for c in [&mut planner, &mut controller] {
        let how = c.stop();
        let detail = match how {
            Some(StopOutcome::Terminated(code)) => format!("stopped (exit {code:?})"),
            Some(StopOutcome::AlreadyExited(code)) => format!("had exited (exit {code:?})"),
            Some(StopOutcome::Killed) => "ignored SIGTERM, killed".into(),
            None => "not running".into(),
        };
        trial.record.events.push(RunEvent {
            t_s: trial.t(),
            kind: format!("{}_exit", c.name()),
            detail,
        });
    }
    drain_latencies(&robot, &mut trial);
    trial.torque.finish_tick();
    hook.after(&controller, &planner);
    let final_state = robot.state();
    robot.stop();

    let safety_stop = final_state.counters.safety_stops > 0;
    let session_losses = judged.counters.commanding_aborts;
    let outcome = &mut trial.record.outcome;
    outcome.failure = match end {
        End::Failed(why) => Some(why),
        End::Done => None,
    };
    if outcome.failure.is_none() {
        outcome.failure = if safety_stop {
            Some(format!(
                "safety stop of the robot ({:?})",
                final_state.last_abort
            ))
        } else if session_losses > 0 {
            Some(format!("FRI session lost ({:?})", judged.last_abort))
        } else if !outcome.grasped {
            Some(
                trial
                    .miss
                    .clone()
                    .unwrap_or_else(|| "planner done but nothing grasped".into()),
            )
        } else if !outcome.placed {
            Some(
                trial
                    .placed_error
                    .clone()
                    .unwrap_or_else(|| "planner done but object not released".into()),
            )
        } else {
            None
        };
    }
    if let (Some(why), Some(f)) = (outcome.failure.as_mut(), injected) {
        why.push_str(&format!(" (vision stand-in: {f})"));
    }
    trial.record.events.push(RunEvent {
        t_s: trial.t(),
        kind: "rig".into(),
        detail: format!(
            "robot counters {:?}; vision {:?}; bus {:?}",
            final_state.counters, vision_stats, bus.counters
        ),
    });
    let (report, report_error) = match report::write_report(&trial.record, &spec.out_dir) {
        Ok(f) => (Some(f), None),
        Err(e) => (None, Some(e.to_string())),
    };
    Ok(TrialResult {
        record: trial.record,
        report,
        report_error,
        robot: final_state.counters,
        safety_stop,
        session_losses,
        vision: vision_stats,
        controller_cycle_max_ns: trial.controller_cycle_max_ns,
        controller_rejections: trial.controller_rejections,
        wall_s: wall.elapsed().as_secs_f64(),
        max_external_torque_nm: std::fs::read_to_string(controller.stderr_path())
            .ok()
            .and_then(|t| controller_exit::parse_controller_exit(&t))
            .and_then(|c| c.max_external_torque_nm),
        host_steal_ms: steal_at_start
            .zip(host::host_steal_ms())
            .map(|(a, b)| b.saturating_sub(a)),
        torque: trial.torque.figures,
    })
}

/// Puts the calling thread under SCHED_FIFO at `priority`, or back to SCHED_OTHER for `None`;
/// `false` if not permitted.
fn set_thread_fifo(priority: Option<i32>) -> bool {
    let (policy, prio) = match priority {
        Some(p) => (libc::SCHED_FIFO, p),
        None => (libc::SCHED_OTHER, 0),
    };
    let param = libc::sched_param {
        sched_priority: prio,
    };
    // SAFETY: pthread_self() is always a valid handle of the calling thread and `param` lives
    // for the duration of the call; the call only changes scheduling.
    unsafe { libc::pthread_setschedparam(libc::pthread_self(), policy, &param) == 0 }
}

/// Starts the mock robot with its thread under SCHED_FIFO at `priority` (the Sunrise side of
/// FRI is a hard-real-time controller too; a normal-priority robot thread on a loaded 2-core
/// host stalls for tens of ms and ends commanding on quality, which would be the rig's fault,
/// not the controller's). Threads inherit the policy of the thread that creates them, so the
/// calling thread is FIFO only around the spawn. Without permission the robot runs at normal
/// priority and the run says so.
fn spawn_robot_rt(
    cfg: crate::robot::MockFriConfig,
    priority: Option<i32>,
    trial: &mut Trial,
    progress: &mut dyn FnMut(&str),
) -> Result<MockRobotHandle, String> {
    let Some(prio) = priority else {
        return MockRobot::spawn(cfg).map_err(|e| e.to_string());
    };
    let raised = set_thread_fifo(Some(prio));
    let robot = MockRobot::spawn(cfg).map_err(|e| e.to_string());
    if raised {
        set_thread_fifo(None);
    }
    trial.event(
        progress,
        "rig",
        if raised {
            format!("mock robot thread SCHED_FIFO {prio}")
        } else {
            "mock robot thread at normal priority (SCHED_FIFO not permitted)".into()
        },
    );
    robot
}

fn child_failure(children: &mut [&mut ChildProc]) -> Option<String> {
    children.iter_mut().find_map(|c| {
        c.exited()
            .map(|code| format!("{} exited (code {code:?}): {}", c.name(), c.stderr_tail(3)))
    })
}

/// Brings the FRI session to COMMANDING_ACTIVE and waits until both children talk.
fn startup(
    robot: &MockRobotHandle,
    bus: &mut RigBus,
    children: &mut [&mut ChildProc],
    stop: &AtomicBool,
) -> Result<(), String> {
    let deadline = Instant::now() + STARTUP_TIMEOUT;
    let mut overlay_requested = false;
    let mut have_state = false;
    let mut have_status = false;
    loop {
        if let Some(why) = child_failure(children) {
            return Err(format!("during start-up: {why}"));
        }
        if stop.load(Ordering::Acquire) {
            return Err("interrupted during start-up".into());
        }
        let s = robot.state();
        if s.session == SessionState::MonitoringReady && !overlay_requested {
            robot.start_overlay();
            overlay_requested = true;
        }
        have_state |= bus.next_state().is_some();
        while bus.next_status().is_some() {
            have_status = true;
        }
        if s.session == SessionState::CommandingActive && have_state && have_status {
            return Ok(());
        }
        if Instant::now() > deadline {
            return Err(format!(
                "start-up timeout after {} s: session {:?}, quality {:?}, controller state {}, \
                 planner status {}",
                STARTUP_TIMEOUT.as_secs(),
                s.session,
                s.quality.quality,
                if have_state { "seen" } else { "never seen" },
                if have_status { "seen" } else { "never seen" },
            ));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Everything the world loop drives.
struct WorldIo<'a> {
    robot: &'a MockRobotHandle,
    bus: &'a mut RigBus,
    children: [&'a mut ChildProc; 2],
    scene: &'a Mutex<Scene>,
    gripper: Gripper,
    model: &'a Model,
    flange_t_tcp: Isometry3<f64>,
    stop: &'a AtomicBool,
    timeout_s: f64,
    hook: &'a mut dyn TrialHook,
    setup: &'a RigSetup,
    controller_addr: std::net::SocketAddr,
}

fn tcp_pose(model: &Model, flange_t_tcp: &Isometry3<f64>, q: &[f64; 7]) -> Isometry3<f64> {
    dynamics::flange_pose(model, &JointVector::from(*q)) * flange_t_tcp
}

/// Reply latencies (robot send → matching client reply, both stamped by the robot thread) from
/// the recorder since the last call.
fn drain_latencies(robot: &MockRobotHandle, trial: &mut Trial) {
    let mut newest = 0;
    for e in robot.take_events() {
        newest = newest.max(e.host_ns);
        match e.direction {
            Direction::Sent => {
                if let Some(s) = e.sequence_counter {
                    trial.sent_ns.insert(s, e.host_ns);
                }
            }
            Direction::Received => {
                trial.torque.on_received(&e);
                if let Some(sent) = e
                    .reflected_sequence_counter
                    .and_then(|r| trial.sent_ns.remove(&r))
                {
                    trial
                        .record
                        .cycle_latency_s
                        .push(e.host_ns.saturating_sub(sent) as f64 * 1e-9);
                }
            }
        }
    }
    // Messages never answered within a second will not be: forget them.
    trial
        .sent_ns
        .retain(|_, t| newest.saturating_sub(*t) < 1_000_000_000);
}

fn world_loop(io: &mut WorldIo<'_>, trial: &mut Trial, progress: &mut dyn FnMut(&str)) -> End {
    let phrase = trial.record.object.clone();
    let text = format!("Please grasp the {phrase}");
    let command = match PlannerCommand::new(1, &text) {
        Ok(c) => c,
        Err(e) => return End::Failed(format!("command text: {e:?}")),
    };
    let mut command_sent = false;
    let mut next_sample = 0.0;
    let mut next_latency = 0.0;
    let mut payload_object: Option<usize> = None;
    let mut gripper_command_seq = 0;
    let mut gripper_state_seq = 0;
    let mut last_gripper_report = (0, u32::MAX);
    let mut next_gripper_report = 0.0;
    let mut next_tick = Instant::now();
    let commanding_entries = io.robot.state().counters.commanding_entries;
    // The planner's Done/Failed while the scenario hook is still measuring.
    let mut planner_end: Option<End> = None;
    loop {
        next_tick += WORLD_PERIOD;
        let t = trial.t();
        if !command_sent {
            if io.bus.send_command(command) > 0 {
                command_sent = true;
                trial.event(progress, "command", format!("\"{text}\""));
            } else if t > 5.0 {
                return End::Failed("the planner never subscribed to planner/command".into());
            }
        }
        let s: RobotState = io.robot.state();
        if s.safety != SafetyState::NormalOperation || s.counters.safety_stops > 0 {
            return End::Failed(format!("safety stop of the robot ({:?})", s.last_abort));
        }
        if !io.setup.tolerate_session_loss
            && (s.session != SessionState::CommandingActive
                || s.counters.commanding_entries != commanding_entries)
        {
            return End::Failed(format!(
                "FRI session lost: {:?} ({:?})",
                s.session, s.last_abort
            ));
        }
        if !io.setup.tolerate_child_exit {
            if let Some(why) = child_failure(&mut io.children) {
                return End::Failed(why);
            }
        }
        if io.stop.load(Ordering::Acquire) {
            return End::Failed("interrupted".into());
        }
        if t > io.timeout_s {
            return End::Failed(format!(
                "timeout after {:.0} s in {}",
                io.timeout_s,
                trial.last_state.map_or("no state".into(), state_name)
            ));
        }

        let mut states = Vec::new();
        while let Some(c) = io.bus.next_state() {
            states.push(c);
            trial.q_d = Some(c.q_d);
            trial.controller_cycle_max_ns = trial.controller_cycle_max_ns.max(c.cycle_max_ns);
            trial.controller_rejections = c.rejections;
            if c.supervisor_flags != 0 && c.supervisor_flags != trial.supervisor_flags {
                trial.event(
                    progress,
                    "supervisor",
                    format!("fault flags {:#x}", c.supervisor_flags),
                );
            }
            trial.supervisor_flags = c.supervisor_flags;
        }

        // The gripper: commands from the planner, physics at the TCP.
        let tcp = tcp_pose(io.model, &io.flange_t_tcp, &s.q);
        while let Some(g) = io.bus.next_gripper() {
            gripper_command_seq = g.seq;
            let cmd = if g.action == msg::GripperCommand::CLOSE {
                trial.record.outcome.grasp_attempts += 1;
                GripperCommand::Close { force_n: g.force_n }
            } else {
                GripperCommand::Open
            };
            io.gripper.command(cmd);
            trial.event(progress, "gripper_command", format!("{cmd:?}"));
        }
        let (gripper_event, payload, object_m) = {
            let mut scene = io.scene.lock().unwrap_or_else(|p| p.into_inner());
            let ev = io.gripper.step(t, &tcp, &mut scene);
            let payload = io.gripper.payload(&scene);
            let object_m = scene
                .object_pose(0, t)
                .map(|p| [p.translation.x, p.translation.y, p.translation.z]);
            (ev, payload, object_m)
        };
        if let Some(ev) = gripper_event {
            on_gripper_event(trial, progress, &ev.kind, ev.t_s);
        }
        // The driver's report: at 50 Hz, and at once when it changes.
        let report = (gripper_command_seq, io.gripper.status());
        if report != last_gripper_report || t >= next_gripper_report {
            last_gripper_report = report;
            next_gripper_report = t + GRIPPER_STATE_PERIOD_S;
            gripper_state_seq += 1;
            io.bus.send_gripper_state(msg::GripperState {
                seq: gripper_state_seq,
                command_seq: report.0,
                status: report.1,
                reserved: 0,
                width_m: io.gripper.width_m(),
            });
        }
        if payload.map(|p| p.object) != payload_object {
            match payload {
                Some(p) => {
                    let com = io
                        .flange_t_tcp
                        .transform_point(&Point3::from(p.com_in_tcp_m));
                    io.robot.set_payload(p.mass_kg, [com.x, com.y, com.z]);
                    trial.event(
                        progress,
                        "payload",
                        format!("{:.2} kg on the flange", p.mass_kg),
                    );
                }
                None => {
                    io.robot.set_payload(0.0, [0.0; 3]);
                    trial.event(progress, "payload", "removed".into());
                }
            }
            payload_object = payload.map(|p| p.object);
        }

        // The planner's story.
        let mut statuses = Vec::new();
        while let Some(st) = io.bus.next_status() {
            statuses.push(st);
            if let Some(end) = on_status(trial, progress, &st) {
                if !io.hook.busy() {
                    return end;
                }
                planner_end.get_or_insert(end);
            }
        }
        {
            let [controller, planner] = &mut io.children;
            let mut ctx = HookCtx {
                t_s: t,
                robot: io.robot,
                robot_state: &s,
                controller,
                planner,
                bus: io.bus,
                scene: io.scene,
                states: &states,
                statuses: &statuses,
                controller_addr: io.controller_addr,
                progress: &mut *progress,
            };
            if let Some(why) = io.hook.tick(&mut ctx) {
                return End::Failed(match planner_end {
                    Some(End::Failed(p)) => format!("{why} (after {p})"),
                    _ => why,
                });
            }
        }
        if !io.hook.busy() {
            if let Some(end) = planner_end.take() {
                return end;
            }
        }

        if t >= next_sample {
            next_sample = t + SAMPLE_PERIOD_S;
            trial.record.samples.push(Sample {
                t_s: t,
                q_rad: s.q,
                q_d_rad: trial.q_d.unwrap_or(s.q),
                tcp_m: [tcp.translation.x, tcp.translation.y, tcp.translation.z],
                object_m,
                fri_quality: s.quality.quality.to_wire() as u8,
            });
        }
        if t >= next_latency {
            next_latency = t + LATENCY_PERIOD_S;
            drain_latencies(io.robot, trial);
        }
        let now = Instant::now();
        if next_tick > now {
            std::thread::sleep(next_tick - now);
        } else {
            next_tick = now;
        }
    }
}

fn on_gripper_event(
    trial: &mut Trial,
    progress: &mut dyn FnMut(&str),
    kind: &GripperEventKind,
    t_s: f64,
) {
    let detail = match kind {
        GripperEventKind::Grasped { check, .. } => {
            trial.record.outcome.grasped = true;
            trial.record.outcome.time_to_grasp_s.get_or_insert(t_s);
            format!(
                "grasped: position error {:.1} mm, yaw error {:.3} rad, relative speed {:.3} m/s",
                check.position_error_m * 1e3,
                check.yaw_error_rad,
                check.relative_speed_mps
            )
        }
        GripperEventKind::Missed { reason, check, .. } => {
            let why = match check {
                Some(c) => format!(
                    "grasp missed ({reason:?}): position error {:.1} mm, yaw error {:.3} rad, \
                     tilt {:.3} rad, relative speed {:.3} m/s",
                    c.position_error_m * 1e3,
                    c.yaw_error_rad,
                    c.tilt_rad,
                    c.relative_speed_mps
                ),
                None => format!("grasp missed ({reason:?})"),
            };
            trial.miss.get_or_insert(why.clone());
            why
        }
        GripperEventKind::Slipped {
            force_n,
            required_n,
            ..
        } => {
            let why = format!("object slipped: grip {force_n:.0} N < {required_n:.0} N needed");
            trial.miss.get_or_insert(why.clone());
            why
        }
        GripperEventKind::Placed { error_m, .. } => {
            trial.record.outcome.placed = true;
            format!("placed {:.1} mm from the place centre", error_m * 1e3)
        }
        GripperEventKind::Dropped {
            error_m,
            drop_height_m,
            ..
        } => {
            let why = format!(
                "dropped outside the place tolerance: {:.1} mm from the centre, {:.1} mm high",
                error_m * 1e3,
                drop_height_m * 1e3
            );
            trial.placed_error.get_or_insert(why.clone());
            why
        }
    };
    trial.event(progress, "gripper", detail);
}

/// Handles one planner status; `Some` ends the trial.
fn on_status(
    trial: &mut Trial,
    progress: &mut dyn FnMut(&str),
    st: &msg::PlannerStatus,
) -> Option<End> {
    let message = st.message.as_str().unwrap_or("").to_string();
    if st.segment_id != trial.last_segment {
        trial.last_segment = st.segment_id;
        if st.last_solve_s.is_finite() && st.last_solve_s > 0.0 {
            trial.record.solve_times_s.push(st.last_solve_s);
        }
    }
    let approach = st.state == TaskStateCode::Approach as u32;
    if approach && st.target_position.iter().any(|v| *v != 0.0) {
        match trial.last_target {
            None => trial.last_target = Some(st.target_position),
            Some(prev) => {
                let step = Vector3::from(st.target_position) - Vector3::from(prev);
                // Counted against the last counted target, as the planner's own re-target
                // test does, so slow drift adds up and noise below the threshold does not.
                if step.norm() >= trial.retarget_m * 0.999 {
                    trial.record.outcome.replans += 1;
                    trial.last_target = Some(st.target_position);
                }
            }
        }
    }
    // Within a state: what the planner says it does (a re-query, a miss, hovering); the bare
    // state name of the periodic status is not news.
    if trial.last_state == Some(st.state)
        && message != trial.last_message
        && message != state_name(st.state)
    {
        trial.event(progress, "planner", message.clone());
    }
    trial.last_message.clone_from(&message);
    if trial.last_state != Some(st.state) {
        trial.last_state = Some(st.state);
        let p = st.target_position;
        trial.event(
            progress,
            "planner",
            format!(
                "{} (target [{:.3}, {:.3}, {:.3}] m) {message}",
                state_name(st.state),
                p[0],
                p[1],
                p[2]
            ),
        );
    }
    if st.in_reply_to == 1 && st.failure != FailureCode::None as u32 {
        return Some(End::Failed(format!(
            "planner refused the command: {message}"
        )));
    }
    match TaskStateCode::try_from(st.state) {
        Ok(TaskStateCode::Done) => Some(End::Done),
        Ok(TaskStateCode::Failed) => Some(End::Failed(format!("planner failed: {message}"))),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("lbrhil-rig-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("temp dir");
        d
    }

    #[test]
    fn prefixes_are_valid_service_names_and_unique_per_run() {
        let p = ipc_prefix("orange drill/linear s1 ÄÖ");
        assert!(p.len() <= 64);
        assert!(p
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c)));
        assert!(p.contains(&std::process::id().to_string()));
        assert_ne!(ipc_prefix("a"), ipc_prefix("b"));
        let long = ipc_prefix(&"x".repeat(200));
        assert!(long.len() <= 64 && !long.ends_with('-'));
    }

    #[test]
    fn run_configs_carry_prefix_place_grasp_height_and_tcp() {
        let cfg = temp_dir("cfg");
        let out = temp_dir("out");
        std::fs::write(
            cfg.join("planner.toml"),
            "prefix = \"lbrgrasp\"\ndefault_place = \"box\"\n[task]\nretarget_position_m = 0.02\n\
             [tcp]\nposition = [0.0, 0.01, 0.2]\nyaw = 0.5\n\
             [places.box]\nposition = [0.3, -0.4, 0.1]\nyaw = 0.0\n",
        )
        .expect("write");
        std::fs::write(cfg.join("controller.toml"), "[gains]\nzeta = 1.0\n").expect("write");
        let paths = RigPaths {
            bin_dir: cfg.clone(),
            config_dir: cfg.clone(),
        };
        let scene = SceneFileConfig::from_toml_str(include_str!("../../../config/scene.toml"))
            .expect("shipped scene config");
        let r = write_run_configs(&paths, &out, "lbrhil-1-x", &scene, ObjectKind::OrangeDrill)
            .expect("configs");
        let plan = read_table(&r.planner_toml).expect("planner.toml");
        assert_eq!(plan["prefix"].as_str(), Some("lbrhil-1-x"));
        let place = floats(Some(&plan["places"]["box"]["position"])).expect("place");
        let [cx, cy, cz] = scene.scene.place.center_m;
        assert_eq!(place[0], cx);
        assert_eq!(place[1], cy);
        assert!(place[2] > cz);
        assert_eq!(
            plan["task"]["grasp_height_m"].as_float(),
            Some(ObjectKind::OrangeDrill.spec().grasp.offset_m[2])
        );
        // Keys the rig does not own are kept.
        assert_eq!(plan["task"]["retarget_position_m"].as_float(), Some(0.02));
        assert_eq!(r.retarget_m, 0.02);
        let t = r.flange_t_tcp;
        assert!((t.translation.vector - Vector3::new(0.0, 0.01, 0.2)).norm() < 1e-12);
        assert!((t.rotation.angle() - 0.5).abs() < 1e-12);
        let ctrl = read_table(&r.controller_toml).expect("controller.toml");
        assert_eq!(ctrl["ipc"]["prefix"].as_str(), Some("lbrhil-1-x"));
        assert_eq!(ctrl["gains"]["zeta"].as_float(), Some(1.0));
        // A planner config without a default place is refused with a message.
        std::fs::write(cfg.join("planner.toml"), "prefix = \"x\"\n").expect("write");
        let e = write_run_configs(&paths, &out, "p", &scene, ObjectKind::Plier)
            .err()
            .expect("refused");
        assert!(e.contains("default_place"), "{e}");
    }

    #[test]
    fn missing_binaries_are_named_with_the_build_command() {
        let d = temp_dir("bin");
        let paths = RigPaths {
            bin_dir: d.clone(),
            config_dir: d,
        };
        let e = paths.binary("lbr-controller").expect_err("missing");
        assert!(
            e.contains("lbr-controller") && e.contains("-p lbrgrasp-controller"),
            "{e}"
        );
    }

    #[test]
    fn child_is_terminated_then_reaped() {
        let d = temp_dir("child");
        let mut c = ChildProc::spawn(
            "sleeper",
            Path::new("/bin/sh"),
            &["-c".into(), "echo hello >&2; exec sleep 30".into()],
            &d,
            Duration::from_secs(2),
        )
        .expect("spawn");
        std::thread::sleep(Duration::from_millis(200));
        assert_eq!(c.exited(), None);
        assert_eq!(c.stop(), Some(StopOutcome::Terminated(None)));
        assert!(c.stderr_tail(1).contains("hello"));
        // One that ignores SIGTERM is killed after the grace period.
        let mut stubborn = ChildProc::spawn(
            "stubborn",
            Path::new("/bin/sh"),
            &["-c".into(), "trap '' TERM; sleep 30".into()],
            &d,
            Duration::from_millis(300),
        )
        .expect("spawn");
        std::thread::sleep(Duration::from_millis(200));
        assert_eq!(stubborn.stop(), Some(StopOutcome::Killed));
    }
}
