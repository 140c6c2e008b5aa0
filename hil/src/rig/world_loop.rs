//! The rig's world loop: every [`WORLD_PERIOD`] the grasp command, the rig's checks, the
//! controller's states, the gripper at the TCP (forward kinematics of the mock robot's measured
//! q), the held object's mass onto the simulated robot, the planner's statuses, the scenario
//! hook and the trace for the report.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::Duration;

use lbrgrasp_shared::fri::{SafetyState, SessionState};
use lbrgrasp_shared::msg::{self, FailureCode, PlannerCommand, TaskStateCode};
use lbrgrasp_shared::{dynamics, JointVector, Model};
use nalgebra::{Isometry3, Point3, Vector3};

use crate::rig::bus::RigBus;
use crate::rig::children::{first_exit, ChildProc};
use crate::rig::hook::{HookCtx, RigSetup, TrialHook};
use crate::rig::report::{ContactRecord, RunEvent, RunRecord, Sample};
use crate::rig::torque::TorqueTracker;
use crate::robot::lockstep::Pacer;
use crate::robot::recorder::Direction;
use crate::robot::{MockRobotHandle, RobotState};
use crate::world::gripper::{GraspCheck, Gripper, GripperCommand, GripperEventKind, Payload};
use crate::world::post::ContactWatch;
use crate::world::scene::Scene;
use crate::world::vision::SceneClock;

/// Period of the world loop (gripper, payload, trace): 2 ms, well above the gripper's 100 Hz.
pub const WORLD_PERIOD: Duration = Duration::from_millis(2);
/// Period in s of the `gripper/state` reports (a gripper driver's status rate).
const GRIPPER_STATE_PERIOD_S: f64 = 0.02;
/// Trace sample period in s.
const SAMPLE_PERIOD_S: f64 = 0.01;
/// Period in s of draining the mock robot's recorder for reply latencies.
const LATENCY_PERIOD_S: f64 = 0.1;

fn state_name(code: u32) -> String {
    TaskStateCode::try_from(code).map_or_else(|_| format!("state {code}"), |s| format!("{s:?}"))
}

/// Mutable bookkeeping of the world loop.
pub(crate) struct Trial {
    pub(crate) record: RunRecord,
    pub(crate) scene_clock: Option<SceneClock>,
    /// Scene time at which the world loop ended (read in its last pass).
    pub(crate) end_s: Option<f64>,
    /// The robot's state in the world loop's last pass (what the trial is judged on).
    pub(crate) judged: Option<RobotState>,
    pub(crate) last_state: Option<u32>,
    /// The planner's last status message shown in the progress.
    pub(crate) last_message: String,
    /// Approach target at the last counted replan.
    pub(crate) last_target: Option<[f64; 3]>,
    /// Target step in m that counts as a replan.
    pub(crate) retarget_m: f64,
    pub(crate) last_segment: u64,
    pub(crate) q_d: Option<[f64; 7]>,
    pub(crate) controller_cycle_max_ns: u64,
    pub(crate) controller_rejections: u64,
    pub(crate) supervisor_flags: u32,
    pub(crate) sent_ns: HashMap<u32, u64>,
    pub(crate) miss: Option<String>,
    pub(crate) placed_error: Option<String>,
    pub(crate) torque: TorqueTracker,
    /// Pose → segment latencies in s (status time minus the trigger pose's capture time).
    pub(crate) pose_to_segment_s: Vec<f64>,
    /// Capture time of the pose of the last latency recorded.
    pub(crate) last_trigger_ns: u64,
    /// The mock robot's plant.
    pub(crate) plant: crate::robot::plant::PlantKind,
    /// Contact with the scene's post, if it has one.
    pub(crate) contact: Option<ContactWatch>,
}

impl Trial {
    /// Scene time in s (0 before the scene clock starts).
    pub(crate) fn t(&self) -> f64 {
        self.scene_clock.as_ref().map_or(0.0, SceneClock::now_s)
    }

    /// Logs an event to the progress sink and the record.
    pub(crate) fn event(&mut self, progress: &mut dyn FnMut(&str), kind: &str, detail: String) {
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
pub(crate) enum End {
    /// The planner reported Done.
    Done,
    /// Anything else, with its reason.
    Failed(String),
}

/// Everything the world loop drives.
pub(crate) struct WorldIo<'a> {
    pub(crate) robot: &'a MockRobotHandle,
    pub(crate) bus: &'a mut RigBus,
    pub(crate) children: [&'a mut ChildProc; 2],
    pub(crate) scene: &'a Mutex<Scene>,
    pub(crate) gripper: Gripper,
    pub(crate) model: &'a Model,
    pub(crate) flange_t_tcp: Isometry3<f64>,
    pub(crate) stop: &'a AtomicBool,
    pub(crate) timeout_s: f64,
    pub(crate) hook: &'a mut dyn TrialHook,
    pub(crate) setup: &'a RigSetup,
    pub(crate) controller_addr: std::net::SocketAddr,
    /// The loop's period: [`WORLD_PERIOD`] of wall time, or of simulated time in lockstep.
    pub(crate) pacer: &'a mut Pacer,
}

fn tcp_pose(model: &Model, flange_t_tcp: &Isometry3<f64>, q: &[f64; 7]) -> Isometry3<f64> {
    dynamics::flange_pose(model, &JointVector::from(*q)) * flange_t_tcp
}

/// Reply latencies (robot send → matching client reply, both stamped by the robot thread) from
/// the recorder since the last call.
pub(crate) fn drain_latencies(robot: &MockRobotHandle, trial: &mut Trial) {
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

/// The world loop's own counters and schedule.
struct LoopState {
    command_sent: bool,
    next_sample: f64,
    next_latency: f64,
    payload_object: Option<usize>,
    gripper_command_seq: u64,
    gripper_state_seq: u64,
    last_gripper_report: (u64, u32),
    next_gripper_report: f64,
    commanding_entries: u64,
    /// The planner's Done/Failed while the scenario hook is still measuring.
    planner_end: Option<End>,
}

/// Runs the world every [`WORLD_PERIOD`] (of wall time, or of simulated time in lockstep: one
/// turn per period) until the trial ends: the command, the rig's checks, the controller's
/// states, the gripper at the TCP, the planner's statuses and the scenario hook, and the trace.
pub(crate) fn world_loop(
    io: &mut WorldIo<'_>,
    trial: &mut Trial,
    progress: &mut dyn FnMut(&str),
) -> End {
    let phrase = trial.record.object.clone();
    let text = format!("Please grasp the {phrase}");
    let command = match PlannerCommand::new(1, &text) {
        Ok(c) => c,
        Err(e) => return End::Failed(format!("command text: {e:?}")),
    };
    let mut ls = LoopState {
        command_sent: false,
        next_sample: 0.0,
        next_latency: 0.0,
        payload_object: None,
        gripper_command_seq: 0,
        gripper_state_seq: 0,
        last_gripper_report: (0, u32::MAX),
        next_gripper_report: 0.0,
        commanding_entries: io.robot.state().counters.commanding_entries,
        planner_end: None,
    };
    loop {
        if !io.pacer.begin() {
            return End::Failed("the lockstep clock stopped".into());
        }
        let end = world_step(io, trial, progress, &mut ls, command, &text);
        if end.is_some() {
            // Read in the turn: in lockstep simulated time moves on once it ends.
            trial.end_s = Some(trial.t());
            trial.judged = Some(io.robot.state());
        }
        io.pacer.end();
        if let Some(end) = end {
            return end;
        }
    }
}

/// One pass of the world loop at scene time `trial.t()`; `Some` ends the trial.
fn world_step(
    io: &mut WorldIo<'_>,
    trial: &mut Trial,
    progress: &mut dyn FnMut(&str),
    ls: &mut LoopState,
    command: PlannerCommand,
    text: &str,
) -> Option<End> {
    let t = trial.t();
    if let Some(end) = send_command(io, trial, progress, ls, command, text, t) {
        return Some(end);
    }
    let s: RobotState = io.robot.state();
    if let Some(end) = rig_checks(io, trial, &s, ls.commanding_entries, t) {
        return Some(end);
    }
    let states = read_states(io, trial, progress);
    // The gripper: commands from the planner, physics at the TCP.
    let tcp = tcp_pose(io.model, &io.flange_t_tcp, &s.q);
    let object_m = drive_gripper(io, trial, progress, ls, t, &tcp);
    watch_post(io, trial, t, &s.q);
    if let Some(end) = follow_planner(io, trial, progress, ls, t, &s, &states) {
        return Some(end);
    }
    record_trace(io, trial, ls, t, &s, &tcp, object_m);
    None
}

/// The robot's bodies and the held object against the scene's post (if any): contacts and the
/// smallest clearance, into the record.
fn watch_post(io: &WorldIo<'_>, trial: &mut Trial, t: f64, q: &[f64; 7]) {
    let Some(watch) = trial.contact.as_mut() else {
        return;
    };
    let held = io
        .scene
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .held_object();
    watch.observe(t, q, &io.flange_t_tcp, held.as_ref().map(|(s, p)| (*s, p)));
    trial.record.contact = Some(ContactRecord {
        obstacle: "post".into(),
        contacts: watch.contacts,
        min_clearance_m: watch.min_clearance_m,
        min_at_s: watch.min_at_s,
    });
}

/// Sends the grasp command until the planner has subscribed to it.
fn send_command(
    io: &mut WorldIo<'_>,
    trial: &mut Trial,
    progress: &mut dyn FnMut(&str),
    ls: &mut LoopState,
    command: PlannerCommand,
    text: &str,
    t: f64,
) -> Option<End> {
    if !ls.command_sent {
        if io.bus.send_command(command) > 0 {
            ls.command_sent = true;
            trial.event(progress, "command", format!("\"{text}\""));
        } else if t > 5.0 {
            return Some(End::Failed(
                "the planner never subscribed to planner/command".into(),
            ));
        }
    }
    None
}

/// The rig's own reasons to end the trial: a safety stop, a session loss, a child exiting, an
/// external stop, the timeout.
fn rig_checks(
    io: &mut WorldIo<'_>,
    trial: &Trial,
    s: &RobotState,
    commanding_entries: u64,
    t: f64,
) -> Option<End> {
    if s.safety != SafetyState::NormalOperation || s.counters.safety_stops > 0 {
        return Some(End::Failed(format!(
            "safety stop of the robot ({:?})",
            s.last_abort
        )));
    }
    if !io.setup.tolerate_session_loss
        && (s.session != SessionState::CommandingActive
            || s.counters.commanding_entries != commanding_entries)
    {
        return Some(End::Failed(format!(
            "FRI session lost: {:?} ({:?})",
            s.session, s.last_abort
        )));
    }
    if !io.setup.tolerate_child_exit {
        if let Some(why) = first_exit(&mut io.children) {
            return Some(End::Failed(why));
        }
    }
    if io.stop.load(Ordering::Acquire) {
        return Some(End::Failed("interrupted".into()));
    }
    if t > io.timeout_s {
        return Some(End::Failed(format!(
            "timeout after {:.0} s in {}",
            io.timeout_s,
            trial.last_state.map_or("no state".into(), state_name)
        )));
    }
    None
}

/// Drains `controller/state`: the commanded position, cycle time, rejections and supervisor
/// flags.
fn read_states(
    io: &mut WorldIo<'_>,
    trial: &mut Trial,
    progress: &mut dyn FnMut(&str),
) -> Vec<msg::ControllerState> {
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
    states
}

/// The gripper's commands, its step at the TCP, its report on `gripper/state` and the payload
/// on the simulated robot; the object's position for the trace.
fn drive_gripper(
    io: &mut WorldIo<'_>,
    trial: &mut Trial,
    progress: &mut dyn FnMut(&str),
    ls: &mut LoopState,
    t: f64,
    tcp: &Isometry3<f64>,
) -> Option<[f64; 3]> {
    while let Some(g) = io.bus.next_gripper() {
        ls.gripper_command_seq = g.seq;
        let cmd = if g.action == msg::GripperCommand::CLOSE {
            trial.record.outcome.grasp_attempts += 1;
            GripperCommand::Close { force_n: g.force_n }
        } else {
            GripperCommand::Open
        };
        io.gripper.command(cmd);
        trial.event(progress, "gripper_command", cmd.to_string());
    }
    let (gripper_event, payload, object_m) = {
        let mut scene = io.scene.lock().unwrap_or_else(|p| p.into_inner());
        let ev = io.gripper.step(t, tcp, &mut scene);
        let payload = io.gripper.payload(&scene);
        let object_m = scene
            .object_pose(0, t)
            .map(|p| [p.translation.x, p.translation.y, p.translation.z]);
        (ev, payload, object_m)
    };
    if let Some(ev) = gripper_event {
        on_gripper_event(trial, progress, &ev.kind, ev.t_s);
    }
    report_gripper(io, ls, t);
    if payload.map(|p| p.object) != ls.payload_object {
        set_payload(io, trial, progress, payload);
        ls.payload_object = payload.map(|p| p.object);
    }
    object_m
}

/// The driver's report on `gripper/state`: at 50 Hz, and at once when it changes.
/// The TCP offset of a grasp check in the grasp frame against its allowances, in mm: "across
/// 4.1/15.0, closing 12.3/10.0, approach -5.0".
fn grasp_offsets(c: &GraspCheck) -> String {
    let [x, y, z] = c.offset_in_grasp_m;
    format!(
        "across {:.1}/{:.1}, closing {:.1}/{:.1}, approach {:.1} mm",
        x * 1e3,
        c.across_allowance_m * 1e3,
        y * 1e3,
        c.closing_allowance_m * 1e3,
        z * 1e3
    )
}

fn report_gripper(io: &mut WorldIo<'_>, ls: &mut LoopState, t: f64) {
    let report = (ls.gripper_command_seq, io.gripper.status());
    if report != ls.last_gripper_report || t >= ls.next_gripper_report {
        ls.last_gripper_report = report;
        ls.next_gripper_report = t + GRIPPER_STATE_PERIOD_S;
        ls.gripper_state_seq += 1;
        io.bus.send_gripper_state(msg::GripperState {
            seq: ls.gripper_state_seq,
            command_seq: report.0,
            status: report.1,
            reserved: 0,
            width_m: io.gripper.width_m(),
        });
    }
}

/// Loads the simulated robot with the held object (or unloads it).
fn set_payload(
    io: &mut WorldIo<'_>,
    trial: &mut Trial,
    progress: &mut dyn FnMut(&str),
    payload: Option<Payload>,
) {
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
}

/// The planner's story and the scenario hook; `Some` ends the trial.
fn follow_planner(
    io: &mut WorldIo<'_>,
    trial: &mut Trial,
    progress: &mut dyn FnMut(&str),
    ls: &mut LoopState,
    t: f64,
    s: &RobotState,
    states: &[msg::ControllerState],
) -> Option<End> {
    let mut statuses = Vec::new();
    while let Some(st) = io.bus.next_status() {
        statuses.push(st);
        if let Some(end) = on_status(trial, progress, &st) {
            if !io.hook.busy() {
                return Some(end);
            }
            ls.planner_end.get_or_insert(end);
        }
    }
    let [controller, planner] = &mut io.children;
    let mut ctx = HookCtx {
        t_s: t,
        robot: io.robot,
        robot_state: s,
        controller,
        planner,
        bus: io.bus,
        scene: io.scene,
        states,
        statuses: &statuses,
        controller_addr: io.controller_addr,
        progress: &mut *progress,
    };
    if let Some(why) = io.hook.tick(&mut ctx) {
        return Some(End::Failed(match ls.planner_end.take() {
            Some(End::Failed(p)) => format!("{why} (after {p})"),
            _ => why,
        }));
    }
    if !io.hook.busy() {
        if let Some(end) = ls.planner_end.take() {
            return Some(end);
        }
    }
    None
}

/// A trace sample every [`SAMPLE_PERIOD_S`] and the reply latencies every
/// [`LATENCY_PERIOD_S`].
fn record_trace(
    io: &WorldIo<'_>,
    trial: &mut Trial,
    ls: &mut LoopState,
    t: f64,
    s: &RobotState,
    tcp: &Isometry3<f64>,
    object_m: Option<[f64; 3]>,
) {
    if t >= ls.next_sample {
        ls.next_sample = t + SAMPLE_PERIOD_S;
        trial.record.samples.push(Sample {
            t_s: t,
            q_rad: s.q,
            q_d_rad: trial.q_d.unwrap_or(s.q),
            tcp_m: [tcp.translation.x, tcp.translation.y, tcp.translation.z],
            object_m,
            fri_quality: s.quality.quality.to_wire() as u8,
        });
    }
    if t >= ls.next_latency {
        ls.next_latency = t + LATENCY_PERIOD_S;
        drain_latencies(io.robot, trial);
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
                "grasped: position error {:.1} mm ({}), yaw error {:.3} rad, relative speed \
                 {:.3} m/s",
                check.position_error_m * 1e3,
                grasp_offsets(check),
                check.yaw_error_rad,
                check.relative_speed_mps
            )
        }
        GripperEventKind::Missed { reason, check, .. } => {
            let why = match check {
                Some(c) => format!(
                    "grasp missed ({reason:?}): position error {:.1} mm ({}), yaw error {:.3} \
                     rad, tilt {:.3} rad, relative speed {:.3} m/s",
                    c.position_error_m * 1e3,
                    grasp_offsets(c),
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
        // The first segment planned to each pose (later ones keep its capture time).
        let trigger = st.trigger_capture_ns;
        if trigger != 0 && trigger != trial.last_trigger_ns && st.monotonic_ns >= trigger {
            trial.last_trigger_ns = trigger;
            let lat = (st.monotonic_ns - trigger) as f64 * 1e-9;
            trial.pose_to_segment_s.push(lat);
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
