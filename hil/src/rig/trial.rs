//! One trial as its phases: prepare the run's configuration, start the mock robot and the
//! children, bring the session up, run the world loop, stop everything in dependency order, judge
//! the outcome and write the report.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use lbrgrasp_shared::fri::SessionState;
use lbrgrasp_shared::Model;

use crate::rig::bus::RigBus;
use crate::rig::children::{first_exit, ChildProc, StopOutcome};
use crate::rig::controller_exit::parse_controller_exit;
use crate::rig::error::RigError;
use crate::rig::hook::{HookError, NoHook, RigSetup, TrialHook};
use crate::rig::host::host_steal_ms;
use crate::rig::hub::Hub;
use crate::rig::paths::RigPaths;
use crate::rig::report::{self, RunEvent, RunRecord};
use crate::rig::run_configs::{
    free_udp_port, ipc_prefix, robot_config, write_run_configs, RunConfigs,
};
use crate::rig::spec::{Clock, TrialResult, TrialSpec};
use crate::rig::torque::TorqueTracker;
use crate::rig::world_loop::{drain_latencies, world_loop, End, Trial, WorldIo, WORLD_PERIOD};
use crate::rig::zenoh_vision::{
    VisionRunning, VisionTransport, ZenohVision, ZenohVisionError, ZenohVisionRun,
};
use crate::robot::lockstep::{LockstepClock, Pacer, Participant, Phase, TimeSource};
use crate::robot::{MockFriConfig, MockRobot, MockRobotHandle, RobotState};
use crate::world::gripper::Gripper;
use crate::world::post::ContactWatch;
use crate::world::scene::{ObjectMotion, Scene};
use crate::world::vision::{spawn_ipc, DetectionFailure, SceneClock, VisionIpcStats, VisionSim};
use crate::world::SceneFileConfig;

/// Longest wait for the controller to bring the session to MONITORING_READY and then
/// COMMANDING_ACTIVE, and for the first planner status.
const STARTUP_TIMEOUT: Duration = Duration::from_secs(20);
/// SIGTERM → SIGKILL grace of the children (the controller brings the arm to rest first).
const CHILD_GRACE: Duration = Duration::from_secs(5);

/// Runs one trial; see the module documentation of [`crate::rig`]. `Err` only for set-up
/// problems that make the trial meaningless (missing binary or config); everything that goes
/// wrong once the rig runs is a failed trial with its reason in `record.outcome.failure`.
pub fn run_trial(
    paths: &RigPaths,
    spec: &TrialSpec,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&str),
) -> Result<TrialResult, RigError> {
    run_trial_with(paths, spec, stop, progress, &mut NoHook)
}

/// [`run_trial`] with a scenario's [`TrialHook`] (the fault campaign).
pub fn run_trial_with(
    paths: &RigPaths,
    spec: &TrialSpec,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&str),
    hook: &mut dyn TrialHook,
) -> Result<TrialResult, RigError> {
    if spec.clock == Clock::Lockstep && matches!(spec.vision, VisionTransport::Zenoh(_)) {
        return Err(RigError::Config(ZenohVisionError::Lockstep.to_string()));
    }
    let wall = Instant::now();
    let steal_at_start = host_steal_ms();
    let prep = prepare(paths, spec, hook)?;
    let scene = build_scene(&prep.scene_cfg, spec);
    let mut trial = new_trial(spec, &prep, &scene, progress);
    let mut kids = start_children(&prep, spec, hook, &mut trial, progress)?;
    let (end, vision, injected) = run_world(
        &prep, spec, stop, hook, &scene, &mut kids, &mut trial, progress,
    );
    // Scene time of the trial's end, before the stop (which runs on the wall clock).
    let sim_s = trial.end_s.unwrap_or_else(|| trial.t());
    let stopped = stop_all(&mut kids, vision, hook, &mut trial);
    judge(&mut trial, end, &stopped, injected);
    Ok(finish(
        trial,
        spec,
        kids,
        stopped,
        (wall, sim_s),
        steal_at_start,
    ))
}

/// What the trial runs with, prepared before anything starts.
struct Prepared {
    paths: RigPaths,
    controller_bin: PathBuf,
    planner_bin: PathBuf,
    scene_cfg: SceneFileConfig,
    prefix: String,
    cfgs: RunConfigs,
    controller_port: u16,
    setup: RigSetup,
    period_ns: u64,
}

/// Finds the binaries, loads the scene, writes the run's configuration files and lets the hook
/// adjust the set-up.
fn prepare(
    paths: &RigPaths,
    spec: &TrialSpec,
    hook: &mut dyn TrialHook,
) -> Result<Prepared, RigError> {
    let controller_bin = paths.binary("lbr-controller")?;
    let planner_bin = paths.binary("lbr-planner")?;
    let mut scene_cfg = SceneFileConfig::load(&paths.config_dir.join("scene.toml"))?;
    if spec.obstacle_post && scene_cfg.scene.post.is_none() {
        scene_cfg.scene.post = Some(crate::world::post::PostConfig::DEFAULT);
    }
    if !spec.obstacle_post {
        scene_cfg.scene.post = None;
    }
    std::fs::create_dir_all(&spec.out_dir).map_err(RigError::io(&spec.out_dir))?;
    let prefix = ipc_prefix(&spec.name);
    let cfgs = write_run_configs(paths, &spec.out_dir, &prefix, &scene_cfg, spec.object)?;
    let controller_port = free_udp_port()?;
    let robot_cfg = robot_config(paths, controller_port, spec.quality_window_ms, spec.plant)?;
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
            .map_err(RigError::io(&cfgs.controller_toml))?;
        text.push('\n');
        text.push_str(&setup.controller_toml_extra);
        report::write_atomic(&cfgs.controller_toml, text.as_bytes())?;
    }
    let period_ns = u64::from(setup.robot.session.send_period_ms) * 1_000_000;
    Ok(Prepared {
        paths: paths.clone(),
        controller_bin,
        planner_bin,
        scene_cfg,
        prefix,
        cfgs,
        controller_port,
        setup,
        period_ns,
    })
}

/// The scene: the drawn speed times the scale (an explicit speed replaces the drawn one).
fn build_scene(scene_cfg: &SceneFileConfig, spec: &TrialSpec) -> Arc<Mutex<Scene>> {
    Arc::new(Mutex::new(Scene::single(
        &scene_cfg.scene,
        spec.object,
        spec.motion,
        scene_speed(scene_cfg, spec),
        spec.seed,
    )))
}

/// The speed the scene is built with: `None` (drawn from the seed) unless scaled or given.
fn scene_speed(scene_cfg: &SceneFileConfig, spec: &TrialSpec) -> Option<f64> {
    let drawn = ObjectMotion::new(
        &scene_cfg.scene,
        spec.object.spec(),
        spec.motion,
        spec.speed_mps,
        spec.seed,
    )
    .speed_mps();
    (spec.speed_scale != 1.0 || spec.speed_mps.is_some()).then_some(drawn * spec.speed_scale)
}

/// The trial's bookkeeping, and its start event.
fn new_trial(
    spec: &TrialSpec,
    prep: &Prepared,
    scene: &Mutex<Scene>,
    progress: &mut dyn FnMut(&str),
) -> Trial {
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
        end_s: None,
        judged: None,
        last_state: None,
        last_message: String::new(),
        last_target: None,
        retarget_m: prep.cfgs.retarget_m,
        last_segment: 0,
        q_d: None,
        controller_cycle_max_ns: 0,
        controller_rejections: 0,
        supervisor_flags: 0,
        sent_ns: Default::default(),
        miss: None,
        placed_error: None,
        torque: TorqueTracker::new(prep.period_ns),
        pose_to_segment_s: Vec::new(),
        last_trigger_ns: 0,
        plant: prep.setup.robot.dynamics.plant,
        contact: scene
            .lock()
            .ok()
            .and_then(|s| s.post())
            .map(ContactWatch::new),
    };
    trial.event(
        progress,
        "start",
        format!(
            "{} {} at {speed_now:.3} m/s, seed {}, {} plant, prefix {}",
            spec.object.phrase(),
            spec.motion.name(),
            spec.seed,
            prep.setup.robot.dynamics.plant,
            prep.prefix
        ),
    );
    trial
}

/// The mock robot, the rig's IPC ports and the two child processes; in lockstep also the hub
/// that wakes the children and the world loop's membership of the robot's clock.
struct Children {
    robot: MockRobotHandle,
    bus: RigBus,
    controller: ChildProc,
    planner: ChildProc,
    hub: Option<Hub>,
    world: Option<Participant>,
}

/// Starts the mock robot on the trial's clock: in lockstep as the conductor of a new clock,
/// with the world loop's membership (joined first, so it has its turns from the first cycle)
/// and the hub (whose address the children get).
fn spawn_robot(
    prep: &Prepared,
    spec: &TrialSpec,
    trial: &mut Trial,
    progress: &mut dyn FnMut(&str),
) -> Result<(MockRobotHandle, Option<Hub>, Option<Participant>), RigError> {
    match spec.clock {
        Clock::Realtime => Ok((
            spawn_robot_rt(
                prep.setup.robot.clone(),
                spec.robot_priority,
                trial,
                progress,
            )?,
            None,
            None,
        )),
        Clock::Lockstep => {
            let clock = LockstepClock::new();
            let robot =
                MockRobot::spawn_lockstep(prep.setup.robot.clone(), None, Arc::clone(&clock))?;
            let world = clock.join("world", Phase::BeforeSend, 0);
            let hub = Hub::spawn(&clock).map_err(|e| RigError::Lockstep(e.to_string()))?;
            trial.event(
                progress,
                "rig",
                format!(
                    "lockstep clock: the mock robot conducts simulated time; hub at {}",
                    hub.addr()
                ),
            );
            Ok((robot, Some(hub), Some(world)))
        }
    }
}

/// Starts the mock robot, opens the rig's ports, then starts the controller (pointed at the
/// mock) and the planner.
fn start_children(
    prep: &Prepared,
    spec: &TrialSpec,
    hook: &mut dyn TrialHook,
    trial: &mut Trial,
    progress: &mut dyn FnMut(&str),
) -> Result<Children, RigError> {
    let (robot, hub, world) = spawn_robot(prep, spec, trial, progress)?;
    let lockstep: Vec<String> = hub
        .as_ref()
        .map(|h| vec!["--lockstep".into(), h.addr().to_string()])
        .unwrap_or_default();
    let bus = RigBus::open(&prep.prefix)?;
    hook.before_children(&prep.prefix)
        .map_err(|HookError(why)| RigError::Hook(why))?;
    let robot_addr = robot.local_addr();
    let controller_robot = prep
        .setup
        .controller_robot
        .clone()
        .unwrap_or_else(|| robot_addr.to_string());
    let controller = ChildProc::spawn(
        "controller",
        &prep.controller_bin,
        &[
            "--robot".into(),
            controller_robot,
            "--port".into(),
            prep.controller_port.to_string(),
            "--bind".into(),
            "127.0.0.1".into(),
            "--rt".into(),
            "try".into(),
            "--config".into(),
            prep.cfgs.controller_toml.display().to_string(),
            "--ipc-prefix".into(),
            prep.prefix.clone(),
        ]
        .into_iter()
        .chain(lockstep.iter().cloned())
        .collect::<Vec<_>>(),
        &spec.out_dir,
        CHILD_GRACE,
    )?;
    let planner = ChildProc::spawn(
        "planner",
        &prep.planner_bin,
        &[
            "run".into(),
            "--config".into(),
            prep.cfgs.planner_toml.display().to_string(),
            "--prefix".into(),
            prep.prefix.clone(),
        ]
        .into_iter()
        .chain(lockstep)
        .collect::<Vec<_>>(),
        &spec.out_dir,
        CHILD_GRACE,
    )?;
    Ok(Children {
        robot,
        bus,
        controller,
        planner,
        hub,
        world,
    })
}

/// The world loop's SCHED_FIFO priority. It shares the robot's state and recorder mutexes with
/// the FIFO robot thread; at normal priority it could be preempted while holding one and stall
/// the robot for tens of ms (priority inversion). So it runs FIFO too, just below the robot; the
/// children are already started (they would inherit it) and the vision thread is spawned at
/// normal priority. In lockstep nothing has a deadline: every thread at normal priority.
fn world_priority(spec: &TrialSpec) -> Option<i32> {
    spec.robot_priority
        .filter(|_| spec.clock == Clock::Realtime)
        .map(|p| (p - 10).max(1))
}

/// A start-up failure, with the lockstep hub's reason if it stopped early.
fn with_hub_error(why: String, hub: Option<&Hub>) -> String {
    match hub.and_then(|h| h.stats().error) {
        Some(e) => format!("{why} (lockstep: {e})"),
        None => why,
    }
}

/// The trial's time source and the world loop's pacer: the robot's lockstep clock and the
/// world's membership of it, or the host clock and wall-clock periods.
fn clock_of(kids: &mut Children) -> (TimeSource, Pacer) {
    let source = kids
        .robot
        .lockstep_clock()
        .map_or(TimeSource::Host, |c| TimeSource::Lockstep(Arc::clone(c)));
    let pacer = match kids.world.take() {
        Some(member) => Pacer::lockstep(member, WORLD_PERIOD),
        None => Pacer::wall(WORLD_PERIOD),
    };
    (source, pacer)
}

/// Brings the session up, starts scene time and the vision stand-in, and runs the world loop.
/// Returns why it ended, the vision stand-in (if it started) and the seeded detection failure.
#[allow(clippy::too_many_arguments)]
fn run_world(
    prep: &Prepared,
    spec: &TrialSpec,
    stop: &AtomicBool,
    hook: &mut dyn TrialHook,
    scene: &Arc<Mutex<Scene>>,
    kids: &mut Children,
    trial: &mut Trial,
    progress: &mut dyn FnMut(&str),
) -> (End, Option<VisionRunning>, Option<DetectionFailure>) {
    let model = Model::iiwa14();
    let world_priority = world_priority(spec);
    let world_fifo = world_priority.is_some_and(|p| set_thread_fifo(Some(p)));
    let (source, mut pacer) = clock_of(kids);
    let Children {
        robot,
        bus,
        controller,
        planner,
        hub,
        ..
    } = kids;
    let mut vision = None;
    let mut injected = None;
    let up = startup(
        robot,
        bus,
        &mut [&mut *controller, &mut *planner],
        stop,
        &mut pacer,
        &source,
    )
    .map_err(|why| with_hub_error(why, hub.as_ref()));
    let end = match up {
        Err(why) => End::Failed(why),
        Ok(()) => {
            trial.event(
                progress,
                "rig",
                "COMMANDING_ACTIVE, controller and planner up".into(),
            );
            let clock = SceneClock::start(source);
            trial.scene_clock = Some(clock.clone());
            let spawned = start_vision(
                prep,
                spec,
                scene,
                clock,
                world_fifo,
                world_priority,
                trial,
                progress,
            );
            injected = spawned.1;
            match spawned.0 {
                Err(e) => End::Failed(e),
                Ok(v) => {
                    vision = Some(v);
                    world_loop(
                        &mut WorldIo {
                            robot,
                            bus,
                            children: [controller, planner],
                            scene,
                            gripper: Gripper::new(prep.scene_cfg.gripper),
                            model: &model,
                            flange_t_tcp: prep.cfgs.flange_t_tcp,
                            stop,
                            timeout_s: spec.timeout_s,
                            hook: &mut *hook,
                            setup: &prep.setup,
                            controller_addr: std::net::SocketAddr::from((
                                [127, 0, 0, 1],
                                prep.controller_port,
                            )),
                            pacer: &mut pacer,
                        },
                        trial,
                        progress,
                    )
                }
            }
        }
    };
    // The world loop is over: in lockstep it leaves the clock here, so time goes on without it.
    drop(pacer);
    if world_fifo {
        set_thread_fifo(None);
    }
    (end, vision, injected)
}

/// Starts the vision stand-in at normal priority with this trial's seeded detection failure.
#[allow(clippy::too_many_arguments)]
fn start_vision(
    prep: &Prepared,
    spec: &TrialSpec,
    scene: &Arc<Mutex<Scene>>,
    clock: SceneClock,
    world_fifo: bool,
    world_priority: Option<i32>,
    trial: &mut Trial,
    progress: &mut dyn FnMut(&str),
) -> (Result<VisionRunning, String>, Option<DetectionFailure>) {
    if world_fifo {
        set_thread_fifo(None);
    }
    let sim = VisionSim::new(prep.scene_cfg.vision, spec.seed);
    let injected = sim.detection_failure();
    if let Some(f) = injected {
        // Evaluation only: the planner learns nothing of it.
        trial.event(
            progress,
            "vision",
            format!("seeded detection failure this trial: {f}"),
        );
    }
    let spawned = match &spec.vision {
        VisionTransport::Ipc => spawn_ipc(&prep.prefix, sim, Arc::clone(scene), clock)
            .map(VisionRunning::Ipc)
            .map_err(|e| e.to_string()),
        VisionTransport::Zenoh(z) => {
            let run = ZenohVisionRun {
                paths: &prep.paths,
                spec: z,
                prefix: &prep.prefix,
                out_dir: &spec.out_dir,
                scene_config: prep.paths.config_dir.join("scene.toml"),
                object: spec.object,
                motion: spec.motion,
                speed_mps: scene_speed(&prep.scene_cfg, spec),
                seed: spec.seed,
            };
            trial.event(
                progress,
                "vision",
                format!(
                    "stand-in on zenoh: lbr-bridge listening on {}{}{}",
                    z.endpoint,
                    if z.tls_dir.is_some() {
                        " (TLS, access control)"
                    } else {
                        ""
                    },
                    z.netns.as_ref().map_or(String::new(), |n| format!(
                        ", stand-in in network namespace {n}"
                    ))
                ),
            );
            ZenohVision::start(&run, Arc::clone(scene), clock)
                .map(|z| VisionRunning::Zenoh(Box::new(z)))
                .map_err(|e| e.to_string())
        }
    };
    if world_fifo {
        set_thread_fifo(world_priority);
    }
    (spawned, injected)
}

/// The robot's state when the trial was judged and at the end, and the camera's counters.
struct Stopped {
    judged: RobotState,
    final_state: RobotState,
    vision_stats: VisionIpcStats,
}

/// Judges the robot, ends the overlay the way a robot application does, then stops the
/// planner, the controller, the camera and the robot in dependency order.
fn stop_all(
    kids: &mut Children,
    vision: Option<VisionRunning>,
    hook: &mut dyn TrialHook,
    trial: &mut Trial,
) -> Stopped {
    let robot = &mut kids.robot;
    // Judge the robot before the rig ends the session itself, then end the overlay the way a
    // robot application does (the arm holds under the robot's own position control), so that
    // stopping the controller is not counted as a session loss.
    let judged = trial.judged.unwrap_or_else(|| robot.state());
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
    let (vision_stats, vision_words) = vision.map_or((VisionIpcStats::default(), None), |v| {
        let (stats, words) = v.stop();
        (stats.unwrap_or_default(), words)
    });
    if let Some(words) = vision_words {
        trial.record.events.push(RunEvent {
            t_s: trial.t(),
            kind: "vision".into(),
            detail: words,
        });
    }
    // Lockstep: no more wake-ups, and no more waiting for a controller that is being stopped.
    if let Some(h) = kids.hub.as_mut() {
        h.stop();
    }
    robot.release_controller();
    for c in [&mut kids.planner, &mut kids.controller] {
        let how = c.stop();
        let detail = match how {
            Some(StopOutcome::Terminated(code)) => format!("stopped ({})", exit_words(code)),
            Some(StopOutcome::AlreadyExited(code)) => {
                format!("had exited ({})", exit_words(code))
            }
            Some(StopOutcome::Killed) => "ignored SIGTERM, killed".into(),
            None => "not running".into(),
        };
        trial.record.events.push(RunEvent {
            t_s: trial.t(),
            kind: format!("{}_exit", c.name()),
            detail,
        });
    }
    drain_latencies(robot, trial);
    trial.torque.finish_tick();
    hook.after(&kids.controller, &kids.planner);
    let final_state = robot.state();
    robot.stop();
    Stopped {
        judged,
        final_state,
        vision_stats,
    }
}

/// An exit status in words: its code, or the signal that ended the process.
fn exit_words(code: Option<i32>) -> String {
    code.map_or("ended by a signal".into(), |c| format!("exit code {c}"))
}

/// The outcome: the world loop's reason, else a safety stop, a session loss, a miss or a drop.
fn judge(trial: &mut Trial, end: End, stopped: &Stopped, injected: Option<DetectionFailure>) {
    let safety_stop = stopped.final_state.counters.safety_stops > 0;
    let session_losses = stopped.judged.counters.commanding_aborts;
    let outcome = &mut trial.record.outcome;
    outcome.failure = match end {
        End::Failed(why) => Some(why),
        End::Done => None,
    };
    if outcome.failure.is_none() {
        outcome.failure = if safety_stop {
            Some(format!(
                "safety stop of the robot ({:?})",
                stopped.final_state.last_abort
            ))
        } else if session_losses > 0 {
            Some(format!(
                "FRI session lost ({:?})",
                stopped.judged.last_abort
            ))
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
}

/// Writes the report and gathers the trial's figures.
fn finish(
    mut trial: Trial,
    spec: &TrialSpec,
    mut kids: Children,
    stopped: Stopped,
    (wall, sim_s): (Instant, f64),
    steal_at_start: Option<u64>,
) -> TrialResult {
    let Stopped {
        judged,
        final_state,
        vision_stats,
    } = stopped;
    trial.record.events.push(RunEvent {
        t_s: trial.t(),
        kind: "rig".into(),
        detail: format!(
            "mock robot: {}; vision stand-in: {}; rig bus: {}",
            final_state.counters.text(),
            vision_stats.text(),
            kids.bus.counters.text()
        ),
    });
    let hub = kids.hub.as_mut().map(Hub::stop);
    if let Some(h) = &hub {
        trial.record.events.push(RunEvent {
            t_s: trial.t(),
            kind: "rig".into(),
            detail: format!(
                "lockstep: hub {}; robot waits past the bound {}",
                h.text(),
                kids.robot.lockstep_stalls()
            ),
        });
    }
    write_latencies(&trial.pose_to_segment_s, spec);
    let (report, report_error) = match report::write_report(&trial.record, &spec.out_dir) {
        Ok(f) => (Some(f), None),
        Err(e) => (None, Some(e.to_string())),
    };
    TrialResult {
        record: trial.record,
        report,
        report_error,
        robot: final_state.counters,
        safety_stop: final_state.counters.safety_stops > 0,
        session_losses: judged.counters.commanding_aborts,
        vision: vision_stats,
        controller_cycle_max_ns: trial.controller_cycle_max_ns,
        controller_rejections: trial.controller_rejections,
        wall_s: wall.elapsed().as_secs_f64(),
        max_external_torque_nm: std::fs::read_to_string(kids.controller.stderr_path())
            .ok()
            .and_then(|t| parse_controller_exit(&t))
            .and_then(|c| c.max_external_torque_nm),
        host_steal_ms: steal_at_start
            .zip(host_steal_ms())
            .map(|(a, b)| b.saturating_sub(a)),
        torque: trial.torque.figures,
        pose_to_segment_s: trial.pose_to_segment_s,
        clock: spec.clock,
        plant: trial.plant,
        sim_s,
        lockstep_stalls: kids.robot.lockstep_stalls() + hub.as_ref().map_or(0, |h| h.stalls),
        lockstep_hub: hub.map(|h| h.text()).unwrap_or_default(),
    }
}

/// `pose_to_segment.json` in the report folder: the vision transport and every pose → segment
/// latency in ms (read by the transport comparison; a failure to write it is not the trial's).
fn write_latencies(latencies_s: &[f64], spec: &TrialSpec) {
    let ms: Vec<f64> = latencies_s.iter().map(|s| s * 1e3).collect();
    let json = serde_json::json!({
        "vision_transport": spec.vision.name(),
        "pose_to_segment_ms": ms,
    });
    let _ = report::write_atomic(
        &spec.out_dir.join("pose_to_segment.json"),
        json.to_string().as_bytes(),
    );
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
    cfg: MockFriConfig,
    priority: Option<i32>,
    trial: &mut Trial,
    progress: &mut dyn FnMut(&str),
) -> Result<MockRobotHandle, RigError> {
    let Some(prio) = priority else {
        return Ok(MockRobot::spawn(cfg)?);
    };
    let raised = set_thread_fifo(Some(prio));
    let robot = MockRobot::spawn(cfg).map_err(RigError::from);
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

/// What start-up has seen so far.
#[derive(Default)]
struct Seen {
    overlay_requested: bool,
    state: bool,
    status: bool,
}

/// Brings the FRI session to COMMANDING_ACTIVE and waits until both children talk, one look per
/// pass of `pacer` (in lockstep: one per world-loop turn, so everything it does happens at the
/// same simulated time on every run); the time limit is on `source`. On success the pass (the
/// turn) is not ended: the caller starts scene time and the vision stand-in in it, so that both
/// start at the same simulated time on every run, and the world loop's first pass continues it.
fn startup(
    robot: &MockRobotHandle,
    bus: &mut RigBus,
    children: &mut [&mut ChildProc],
    stop: &AtomicBool,
    pacer: &mut Pacer,
    source: &TimeSource,
) -> Result<(), String> {
    let t0 = source.now_ns();
    let mut seen = Seen::default();
    loop {
        if !pacer.begin() {
            return Err("the lockstep clock stopped during start-up".into());
        }
        let elapsed = Duration::from_nanos(source.now_ns().saturating_sub(t0));
        let r = startup_look(robot, bus, children, stop, &mut seen, elapsed);
        if !matches!(r, Some(Ok(()))) {
            pacer.end();
        }
        if let Some(r) = r {
            return r;
        }
    }
}

/// One look of [`startup`]: `Some` when it is over.
fn startup_look(
    robot: &MockRobotHandle,
    bus: &mut RigBus,
    children: &mut [&mut ChildProc],
    stop: &AtomicBool,
    seen: &mut Seen,
    elapsed: Duration,
) -> Option<Result<(), String>> {
    if let Some(why) = first_exit(children) {
        return Some(Err(format!("during start-up: {why}")));
    }
    if stop.load(Ordering::Acquire) {
        return Some(Err("interrupted during start-up".into()));
    }
    let s = robot.state();
    if s.session == SessionState::MonitoringReady && !seen.overlay_requested {
        robot.start_overlay();
        seen.overlay_requested = true;
    }
    seen.state |= bus.next_state().is_some();
    while bus.next_status().is_some() {
        seen.status = true;
    }
    if s.session == SessionState::CommandingActive && seen.state && seen.status {
        return Some(Ok(()));
    }
    if elapsed > STARTUP_TIMEOUT {
        return Some(Err(format!(
            "start-up timeout after {} s: session {:?}, quality {:?}, controller state {}, \
             planner status {}",
            STARTUP_TIMEOUT.as_secs(),
            s.session,
            s.quality.quality,
            if seen.state { "seen" } else { "never seen" },
            if seen.status { "seen" } else { "never seen" },
        )));
    }
    None
}
