//! What every fault scenario shares: options, the hook that injects a fault into a rig trial
//! and observes it, the generic judgement of a trial, and the scenario's result.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use iceoryx2::prelude::*;
use lbrgrasp_shared::ipc::Svc;
use lbrgrasp_shared::msg::{ControllerState, PlannerStatus, TaskStateCode};
use serde::Serialize;
use serde_json::{json, Map, Value};

use crate::rig::children::ChildProc;
use crate::rig::{
    run_trial_with, HookCtx, HookError, RigPaths, RigSetup, TrialHook, TrialResult, TrialSpec,
};
use crate::robot::RobotState;
use crate::world::scene::{MotionKind, ObjectKind};

/// Joint speed in rad/s below which the arm counts as at rest (every joint).
pub const REST_QD: f64 = 0.005;
/// Robot-side joint speed in rad/s above which the arm counts as moving.
pub const MOVING_QD: f64 = 0.02;

/// How the campaign runs.
#[derive(Debug, Clone)]
pub struct FaultOptions {
    /// Binaries and configuration.
    pub paths: RigPaths,
    /// Folder under which each scenario writes its report folder.
    pub out_dir: PathBuf,
    /// Mock robot quality window in ms (`None` = config/hil.toml).
    pub quality_window_ms: Option<u32>,
    /// The plant of the mock robot (`None` = `config/hil.toml`'s `mock_fri.dynamics.plant`).
    pub plant: Option<crate::robot::plant::PlantKind>,
    /// SCHED_FIFO priority of the mock robot thread (`None` = normal).
    pub robot_priority: Option<i32>,
    /// Seed of scene, vision and link faults.
    pub seed: u64,
    /// The clock of every trial ([`super::LOCKSTEP_SCENARIOS`] in lockstep).
    pub clock: crate::rig::Clock,
}

/// One scenario's result.
#[derive(Debug, Clone, Serialize)]
pub struct ScenarioResult {
    /// Scenario name.
    pub name: String,
    /// Whether every criterion held.
    pub survived: bool,
    /// What happened, and what failed if it did not survive.
    pub detail: String,
    /// The figures that decide it.
    #[serde(flatten)]
    pub figures: Map<String, Value>,
}

/// How a scenario runs: options and the progress sink in, its result out.
pub type RunFn = fn(&FaultOptions, &mut dyn FnMut(&str)) -> ScenarioResult;

/// A scenario of the campaign.
pub struct Scenario {
    /// Name (`--only`).
    pub name: &'static str,
    /// Number of the fault class the scenario belongs to (`item` in the JSON).
    pub item: u32,
    /// Expected behaviour (README table).
    pub expected: &'static str,
    /// Runs it.
    pub run: RunFn,
}

/// Torque limits of the run (from the controller configuration).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// |τ| limits per joint, N·m.
    pub torque_nm: [f64; 7],
    /// |τ̇| limits per joint, N·m/s.
    pub torque_rate_nm_s: [f64; 7],
}

impl Limits {
    /// iiwa 14 R820 datasheet torques; rate = full range in 100 ms (the shipped defaults).
    pub const DEFAULT: Limits = Limits {
        torque_nm: [320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0],
        torque_rate_nm_s: [3200.0, 3200.0, 1760.0, 1760.0, 1100.0, 400.0, 400.0],
    };

    /// Reads `[supervisor] torque_limit` / `torque_rate_limit` from `controller.toml` in
    /// `config_dir`; missing keys take [`Limits::DEFAULT`].
    pub fn from_config_dir(config_dir: &Path) -> Result<Self, LimitsError> {
        let p = config_dir.join("controller.toml");
        let mut l = Self::DEFAULT;
        let Ok(text) = std::fs::read_to_string(&p) else {
            return Ok(l);
        };
        let t: toml::Table = text.parse().map_err(|source| LimitsError::Toml {
            path: p.clone(),
            source,
        })?;
        let sup = t.get("supervisor").and_then(toml::Value::as_table);
        for (key, dst) in [
            ("torque_limit", &mut l.torque_nm),
            ("torque_rate_limit", &mut l.torque_rate_nm_s),
        ] {
            if let Some(arr) = sup.and_then(|s| s.get(key)).and_then(toml::Value::as_array) {
                let v: Vec<f64> = arr
                    .iter()
                    .filter_map(|x| x.as_float().or_else(|| x.as_integer().map(|i| i as f64)))
                    .collect();
                *dst = <[f64; 7]>::try_from(v.as_slice()).map_err(|_| LimitsError::Count {
                    path: p.clone(),
                    key,
                })?;
            }
        }
        Ok(l)
    }
}

/// Why the torque limits could not be read from `controller.toml`.
#[derive(Debug, thiserror::Error)]
pub enum LimitsError {
    /// Not TOML.
    #[error("{}: {source}", path.display())]
    Toml {
        /// The file.
        path: PathBuf,
        /// The parse error.
        source: toml::de::Error,
    },
    /// A limit without one number per joint.
    #[error("{}: supervisor.{key} needs 7 numbers", path.display())]
    Count {
        /// The file.
        path: PathBuf,
        /// The key.
        key: &'static str,
    },
}

/// Largest joint speed in rad/s.
pub fn qd_max(s: &RobotState) -> f64 {
    s.qd.iter().fold(0.0, |m, v| m.max(v.abs()))
}

/// Bookkeeping every scenario hook shares: the latest robot, controller and planner views and
/// the scenario's own figures and problems.
#[derive(Debug, Default)]
pub struct Base {
    /// Scene time of the last iteration, s.
    pub t_s: f64,
    /// Largest joint speed at the last iteration, rad/s.
    pub qd_max: f64,
    /// Since when the arm is at rest (s), if it is.
    pub rest_since: Option<f64>,
    /// First time the planner was in Approach with the arm moving, s.
    pub moving_since: Option<f64>,
    /// Latest controller state and when it came (s).
    pub state: Option<(f64, ControllerState)>,
    /// Latest planner status and when it came (s).
    pub status: Option<(f64, PlannerStatus)>,
    /// Scenario figures.
    pub figures: Map<String, Value>,
    /// Scenario checks that failed.
    pub problems: Vec<String>,
    /// Scenario notes for the detail text.
    pub notes: Vec<String>,
    /// Whether the scenario's fault was actually injected.
    pub injected: bool,
    /// Whether the scenario's own measurements are complete (until then the planner's end
    /// does not end the trial).
    pub concluded: bool,
    /// The mock robot's last state.
    pub robot: Option<RobotState>,
    /// Reason code of the controller's latched supervisor fault, if one is latched now.
    pub controller_fault: Option<u32>,
}

impl Base {
    fn observe(&mut self, ctx: &HookCtx<'_>) {
        self.t_s = ctx.t_s;
        self.qd_max = qd_max(ctx.robot_state);
        if self.qd_max < REST_QD {
            self.rest_since.get_or_insert(ctx.t_s);
        } else {
            self.rest_since = None;
        }
        if let Some(s) = ctx.states.last() {
            self.state = Some((ctx.t_s, *s));
            self.controller_fault = s.fault_code().map(u32::from);
        }
        if let Some(s) = ctx.statuses.last() {
            self.status = Some((ctx.t_s, *s));
        }
        let approach = self
            .status
            .is_some_and(|(_, s)| s.state == TaskStateCode::Approach as u32);
        if approach && self.qd_max > MOVING_QD {
            self.moving_since.get_or_insert(ctx.t_s);
        }
        self.robot = Some(*ctx.robot_state);
    }

    /// The arm has moved in Approach for at least `after_s` s ("mid-approach").
    pub fn mid_approach(&self, after_s: f64) -> bool {
        self.moving_since.is_some_and(|t| self.t_s >= t + after_s)
    }

    /// At rest for at least `for_s` s.
    pub fn rested(&self, for_s: f64) -> bool {
        self.rest_since.is_some_and(|t| self.t_s >= t + for_s)
    }

    /// Records a figure.
    pub fn fig(&mut self, key: &str, v: impl Into<Value>) {
        self.figures.insert(key.into(), v.into());
    }

    /// Records a failed scenario check.
    pub fn problem(&mut self, p: impl Into<String>) {
        self.problems.push(p.into());
    }

    /// Planner task state of the latest status.
    pub fn task_state(&self) -> Option<TaskStateCode> {
        self.status
            .and_then(|(_, s)| TaskStateCode::try_from(s.state).ok())
    }
}

type SetupFn<'a> = Box<dyn FnMut(&mut RigSetup) + 'a>;
type BeforeFn<'a> = Box<dyn FnMut(&str) -> Result<(), HookError> + 'a>;
type TickFn<'a> = Box<dyn FnMut(&mut Base, &mut HookCtx<'_>) -> Option<String> + 'a>;
type AfterFn<'a> = Box<dyn FnMut(&mut Base, &ChildProc, &ChildProc) + 'a>;

/// A scenario's hook made of closures over its own state, around a shared [`Base`].
pub struct Hook<'a> {
    /// Shared bookkeeping.
    pub base: Base,
    setup: SetupFn<'a>,
    before: BeforeFn<'a>,
    tick: TickFn<'a>,
    after: AfterFn<'a>,
    /// Longest scene time in s before the hook ends the trial itself.
    pub limit_s: f64,
}

impl<'a> Hook<'a> {
    /// A hook with the given per-iteration step.
    pub fn new(
        limit_s: f64,
        tick: impl FnMut(&mut Base, &mut HookCtx<'_>) -> Option<String> + 'a,
    ) -> Self {
        Self {
            base: Base::default(),
            setup: Box::new(|_| {}),
            before: Box::new(|_| Ok(())),
            tick: Box::new(tick),
            after: Box::new(|_, _, _| {}),
            limit_s,
        }
    }

    /// With a set-up step.
    pub fn with_setup(mut self, f: impl FnMut(&mut RigSetup) + 'a) -> Self {
        self.setup = Box::new(f);
        self
    }

    /// With a step before the children start.
    pub fn with_before(mut self, f: impl FnMut(&str) -> Result<(), HookError> + 'a) -> Self {
        self.before = Box::new(f);
        self
    }

    /// With a step after the children stopped.
    pub fn with_after(mut self, f: impl FnMut(&mut Base, &ChildProc, &ChildProc) + 'a) -> Self {
        self.after = Box::new(f);
        self
    }
}

impl TrialHook for Hook<'_> {
    fn setup(&mut self, setup: &mut RigSetup) {
        setup.record_torque = true;
        (self.setup)(setup);
    }

    fn before_children(&mut self, prefix: &str) -> Result<(), HookError> {
        (self.before)(prefix)
    }

    fn tick(&mut self, ctx: &mut HookCtx<'_>) -> Option<String> {
        self.base.observe(ctx);
        if let Some(end) = (self.tick)(&mut self.base, ctx) {
            return Some(end);
        }
        // A controller in its fault hold does not move again until the session is re-armed:
        // once the scenario has measured what it needs, the trial ends there, at rest.
        if self.base.concluded && self.base.rested(2.0) {
            if let Some(code) = self.base.controller_fault {
                return Some(format!(
                    "controller fault hold (supervisor code {code}), arm at rest"
                ));
            }
        }
        (ctx.t_s > self.limit_s).then(|| {
            format!(
                "scenario time limit {:.0} s reached in {:?}",
                self.limit_s,
                self.base.task_state()
            )
        })
    }

    fn after(&mut self, controller: &ChildProc, planner: &ChildProc) {
        (self.after)(&mut self.base, controller, planner);
    }

    fn busy(&self) -> bool {
        self.base.injected && !self.base.concluded
    }
}

/// What a scenario expects of the generic criteria.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Expect {
    /// The scenario ends commanding on purpose (≥ 1 session loss expected, not a failure).
    pub session_loss: bool,
    /// The controller is killed or exits on purpose (not restarted).
    pub controller_gone: bool,
}

/// The trial of a scenario: the orange drill at rest (grasped and placed when all goes well).
pub fn spec(opts: &FaultOptions, name: &str, timeout_s: f64) -> TrialSpec {
    TrialSpec {
        name: format!("faults-{name}"),
        object: ObjectKind::OrangeDrill,
        motion: MotionKind::Static,
        speed_mps: None,
        speed_scale: 1.0,
        seed: opts.seed,
        timeout_s,
        out_dir: opts.out_dir.join(name),
        robot_priority: opts.robot_priority,
        quality_window_ms: opts.quality_window_ms,
        plant: opts.plant,
        clock: opts.clock,
        obstacle_post: false,
        vision: crate::rig::VisionTransport::Ipc,
    }
}

/// Runs one scenario trial with `hook` and judges it.
pub fn run_hooked(
    opts: &FaultOptions,
    name: &str,
    timeout_s: f64,
    expect: Expect,
    hook: &mut Hook<'_>,
    progress: &mut dyn FnMut(&str),
) -> ScenarioResult {
    let spec = spec(opts, name, timeout_s);
    let _ = std::fs::remove_dir_all(&spec.out_dir);
    let stop = AtomicBool::new(false);
    let limits = match Limits::from_config_dir(&opts.paths.config_dir) {
        Ok(l) => l,
        Err(e) => return not_run(name, e.to_string()),
    };
    match run_trial_with(&opts.paths, &spec, &stop, progress, hook) {
        Err(e) => not_run(name, format!("rig could not start: {e}")),
        Ok(r) => judge(name, &r, &limits, expect, &hook.base, &spec.out_dir),
    }
}

/// A scenario that could not run at all (never survived).
pub fn not_run(name: &str, why: String) -> ScenarioResult {
    ScenarioResult {
        name: name.into(),
        survived: false,
        detail: why,
        figures: Map::new(),
    }
}

fn ratio_max(v: &[f64; 7], lim: &[f64; 7]) -> f64 {
    v.iter()
        .zip(lim)
        .map(|(a, l)| if *l > 0.0 { a / l } else { f64::INFINITY })
        .fold(0.0, f64::max)
}

pub(crate) fn round(v: f64, digits: i32) -> f64 {
    let f = 10f64.powi(digits);
    (v * f).round() / f
}

fn exit_detail(r: &TrialResult, who: &str) -> Option<String> {
    r.record
        .events
        .iter()
        .rev()
        .find(|e| e.kind == format!("{who}_exit"))
        .map(|e| e.detail.clone())
}

/// Temporary files (`.<name>.tmp-<pid>…`) left in `dir` (a half-written report).
fn leftover_temp_files(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(Result::ok)
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with('.') && n.contains(".tmp-"))
                .collect()
        })
        .unwrap_or_default()
}

/// The torque peaks of a trial against its limits (largest ratio over the joints).
struct Ratios {
    torque: f64,
    rate: f64,
    applied: f64,
}

/// Applies the generic criteria (module docs) to a trial plus the scenario's own problems.
pub fn judge(
    name: &str,
    r: &TrialResult,
    limits: &Limits,
    expect: Expect,
    base: &Base,
    out_dir: &Path,
) -> ScenarioResult {
    let tq = &r.torque;
    let ratios = Ratios {
        torque: ratio_max(&tq.peak_abs_nm, &limits.torque_nm),
        rate: ratio_max(&tq.peak_rate_nm_s, &limits.torque_rate_nm_s),
        applied: ratio_max(&tq.peak_applied_rate_nm_s, &limits.torque_rate_nm_s),
    };
    let problems = problems(r, &ratios, expect, base, out_dir);
    let reason = r.record.outcome.failure.clone();
    let figures = figures(r, &ratios, base);
    let survived = problems.is_empty();
    let mut detail = base.notes.join("; ");
    if !detail.is_empty() {
        detail.push_str("; ");
    }
    detail.push_str(&match &reason {
        None => "task completed (grasped and placed)".to_string(),
        Some(why) => format!("ended: {why}"),
    });
    if !survived {
        detail.push_str(&format!(" — FAILED: {}", problems.join("; ")));
    }
    ScenarioResult {
        name: name.into(),
        survived,
        detail,
        figures,
    }
}

/// The scenario's own problems, then every generic criterion the trial broke.
fn problems(
    r: &TrialResult,
    ratios: &Ratios,
    expect: Expect,
    base: &Base,
    out_dir: &Path,
) -> Vec<String> {
    let mut problems = base.problems.clone();
    let tq = &r.torque;
    if !base.injected {
        problems.push("the fault was never injected (the trial ended first)".into());
    } else if !base.concluded {
        problems.push("the scenario's measurements did not complete".into());
    }
    if r.safety_stop {
        problems.push(format!("{} safety stop(s)", r.robot.safety_stops));
    }
    if tq.commands == 0 {
        problems.push("no commanded torque recorded at the robot".into());
    }
    if ratios.torque > 1.0 + 1e-9 {
        problems.push(format!("torque at {:.3} × its limit", ratios.torque));
    }
    if ratios.rate > 1.0 + 1e-6 {
        problems.push(format!("torque rate at {:.3} × its limit", ratios.rate));
    }
    if r.session_losses > 0 && !expect.session_loss {
        problems.push(format!("{} FRI session loss(es)", r.session_losses));
    }
    let completed = r.record.succeeded();
    let final_qd = base.qd_max;
    let at_rest = final_qd < REST_QD * 2.0;
    let reason = &r.record.outcome.failure;
    if !(completed || at_rest && reason.is_some()) {
        problems.push(format!(
            "neither completed nor at rest with a reason (|q̇|max {final_qd:.4} rad/s, reason {reason:?})"
        ));
    }
    for who in ["controller", "planner"] {
        let d = exit_detail(r, who).unwrap_or_default();
        let gone_ok = who == "controller" && expect.controller_gone;
        let ok = d.starts_with("stopped") || (gone_ok && d.starts_with("had exited"));
        if !ok {
            problems.push(format!("{who} not responsive at the end: {d}"));
        }
    }
    let temps = leftover_temp_files(out_dir);
    if r.report.is_none() {
        problems.push(format!("report not written: {:?}", r.report_error));
    }
    if !temps.is_empty() {
        problems.push(format!("temporary files left: {temps:?}"));
    }
    problems
}

/// The figures that decide a scenario: the generic ones, then the scenario's own.
fn figures(r: &TrialResult, ratios: &Ratios, base: &Base) -> Map<String, Value> {
    let tq = &r.torque;
    let reason = r.record.outcome.failure.clone();
    let final_qd = base.qd_max;
    let mut figures = Map::new();
    figures.insert("item".into(), Value::Null);
    let fig = &mut figures;
    fig.insert("safety_stops".into(), json!(r.robot.safety_stops));
    fig.insert("session_losses".into(), json!(r.session_losses));
    fig.insert(
        "commanding_entries".into(),
        json!(r.robot.commanding_entries),
    );
    fig.insert("peak_torque_nm".into(), json!(peak(&tq.peak_abs_nm, 2)));
    fig.insert("peak_torque_ratio".into(), json!(round(ratios.torque, 4)));
    fig.insert(
        "peak_torque_rate_nm_s".into(),
        json!(peak(&tq.peak_rate_nm_s, 1)),
    );
    fig.insert(
        "peak_torque_rate_ratio".into(),
        json!(round(ratios.rate, 4)),
    );
    fig.insert(
        "peak_applied_torque_rate_ratio".into(),
        json!(round(ratios.applied, 4)),
    );
    fig.insert("torque_commands".into(), json!(tq.commands));
    fig.insert(
        "max_tracking_error_rad".into(),
        json!(round(r.record.max_tracking_error_rad(), 5)),
    );
    fig.insert(
        "controller_rejections".into(),
        json!(r.controller_rejections),
    );
    fig.insert("grasped".into(), json!(r.record.outcome.grasped));
    fig.insert("placed".into(), json!(r.record.outcome.placed));
    fig.insert("end".into(), json!(reason.unwrap_or("done".into())));
    fig.insert("final_qd_max_rad_s".into(), json!(round(final_qd, 5)));
    fig.insert(
        "controller_exit".into(),
        json!(exit_detail(r, "controller")),
    );
    fig.insert("planner_exit".into(), json!(exit_detail(r, "planner")));
    fig.insert("report_written".into(), json!(r.report.is_some()));
    fig.insert("wall_s".into(), json!(round(r.wall_s, 1)));
    fig.insert("host_steal_ms".into(), json!(r.host_steal_ms));
    figures.remove("item");
    for (k, v) in &base.figures {
        figures.insert(k.clone(), v.clone());
    }
    figures
}

fn peak(v: &[f64; 7], digits: i32) -> f64 {
    round(v.iter().fold(0.0, |m, x| m.max(*x)), digits)
}

/// Counts by key (for figures such as rejection codes).
pub fn counts<K: Ord + ToString>(m: &BTreeMap<K, u64>) -> Value {
    Value::Object(
        m.iter()
            .map(|(k, v)| (k.to_string(), json!(v)))
            .collect::<Map<String, Value>>(),
    )
}

/// Removes the iceoryx2 resources of dead processes (a SIGKILLed planner leaves its ports
/// behind; a supervisor restarting it does the same clean-up first).
pub(crate) fn cleanup_dead_nodes() -> usize {
    let mut n = 0;
    let _ = Node::<Svc>::list(Config::global_config(), |state| {
        if let NodeState::<Svc>::Dead(view) = state {
            if view.try_remove_stale_resources().is_ok() {
                n += 1;
            }
        }
        CallbackProgression::Continue
    });
    n
}

pub(crate) fn say(ctx: &mut HookCtx<'_>, line: &str) {
    (ctx.progress)(&format!("[{:7.2} s] faults: {line}", ctx.t_s));
}

/// A child process of the rig that a scenario stalls.
#[derive(Debug, Clone, Copy)]
pub(crate) enum RigChild {
    /// `lbr-controller`.
    Controller,
    /// `lbr-planner`.
    Planner,
}

/// Stops `child` with SIGSTOP: marks the fault injected, says so, and returns the time in s it
/// was stopped; `None` (nothing injected) when the signal could not be sent.
pub(crate) fn freeze(b: &mut Base, ctx: &mut HookCtx<'_>, child: RigChild) -> Option<f64> {
    let (sent, line) = match child {
        RigChild::Controller => (ctx.controller.signal(libc::SIGSTOP), "controller SIGSTOP"),
        RigChild::Planner => (ctx.planner.signal(libc::SIGSTOP), "planner SIGSTOP"),
    };
    if !sent {
        return None;
    }
    b.injected = true;
    say(ctx, line);
    Some(ctx.t_s)
}

/// Resumes `child` with SIGCONT, says so and returns the time in s.
pub(crate) fn thaw(ctx: &mut HookCtx<'_>, child: RigChild) -> f64 {
    let line = match child {
        RigChild::Controller => {
            ctx.controller.signal(libc::SIGCONT);
            "controller SIGCONT"
        }
        RigChild::Planner => {
            ctx.planner.signal(libc::SIGCONT);
            "planner SIGCONT"
        }
    };
    say(ctx, line);
    ctx.t_s
}
