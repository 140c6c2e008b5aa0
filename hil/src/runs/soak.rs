//! Soak (`lbr-hil soak`): grasp after grasp on the full rig ([`rig::run_trial`], real
//! `lbr-controller` and `lbr-planner` processes) for a wall-time budget, with faults drawn at
//! random for every trial, and the counts that decide whether the system survives long runs.
//!
//! Trial `i` uses object `i mod 10` and motion `(⌊i / 10⌋ + i) mod m` of the soak's `m` motions
//! (with the five motions of [`MOTION_ORDER`] exactly [`crate::runs::campaign::trial_plan`]) and seed
//! `seed + i`; its faults ([`TrialFaults`]) are drawn from a ChaCha8 stream seeded with the same
//! value, so any trial can be re-run alone. Faults per trial (uniform within [`FaultRanges`]):
//! FRI datagram loss in both directions and delay jitter of the monitoring datagrams (the mock
//! robot's [`crate::robot::link_faults::FaultConfig`], `[mock_fri.faults]` of hil.toml) and vision outliers and
//! dropout bursts (the vision stand-in's [`crate::world::vision::VisionConfig`], `[vision]` of
//! scene.toml). They reach the rig through a per-trial configuration folder
//! (`<dir>/<trial>/config/`: the shipped files with those keys replaced, validated by the same
//! loaders the rig uses), so the rig runs unchanged.
//!
//! Counted over the soak ([`SoakSummary`]): trials, grasped, placed, succeeded, failures by
//! reason, safety stops of the mock robot, FRI session losses, process crashes (a child that
//! exited before the rig stopped it, ignored SIGTERM, or has no exit summary), datagrams the
//! controller dropped (decode errors + foreign source, from its exit summary), segments it
//! rejected, and the largest joint tracking error `max |q − q_d|` in rad seen in any trace
//! sample; per trial also the mock robot's worst quality window (and its window at a session
//! loss), the controller's longest RT cycle and the host's steal time, the evidence when a
//! session is lost. The soak is *healthy* ([`SoakSummary::healthy`]) when no safety stop, no
//! session loss and no crash happened; grasp failures alone do not make it unhealthy.
//!
//! A new trial starts while the elapsed wall time is below the budget, so a soak overruns its
//! budget by at most one trial (≤ the trial timeout plus set-up); `max_trials` caps the count.
//! The summary is rewritten (atomically) after every trial to `<dir>/soak.json`, so an
//! interrupted soak leaves its counts.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::rig::controller_exit::{parse_controller_exit, ControllerExit};
use crate::rig::report::ReportError;
use crate::rig::report::{self, RunEvent};
use crate::rig::{self, RigError, RigPaths, TrialResult, TrialSpec};
use crate::robot::quality::{RunFollowUp, WindowBreakdown};
use crate::robot::HilConfig;
use crate::runs::campaign::{self, MOTION_ORDER};
use crate::world::scene::{MotionKind, ObjectKind};
use crate::world::SceneFileConfig;

/// Ranges the per-trial faults are drawn from (uniform).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FaultRanges {
    /// Largest FRI datagram loss in %, drawn separately for each direction (0..=this).
    pub loss_pct_max: f64,
    /// Largest uniform delay jitter of the robot's monitoring datagrams in ms (0..=this).
    pub jitter_ms_max: f64,
    /// Probability per vision frame of an outlier, `[min, max]`.
    pub outlier_probability: [f64; 2],
    /// Probability per vision frame that a dropout burst starts, `[min, max]`.
    pub dropout_probability: [f64; 2],
    /// Longest dropout burst in frames (bursts are 1..=drawn length); at 30 Hz 15 frames are 0.5 s,
    /// the planner filter's `lost_after_s`.
    pub dropout_frames_max: [u32; 2],
}

impl Default for FaultRanges {
    /// The soak's ranges: loss 0–2 %, jitter up to 0.5 ms (the fri-jitter scenario's ±0.5 ms), vision outliers
    /// and dropouts from the shipped rates (0.005, 0.01 per frame) up to ten and four times them,
    /// bursts up to 5–15 frames.
    fn default() -> Self {
        Self {
            loss_pct_max: 2.0,
            jitter_ms_max: 0.5,
            outlier_probability: [0.005, 0.05],
            dropout_probability: [0.01, 0.04],
            dropout_frames_max: [5, 15],
        }
    }
}

/// The faults of one trial.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TrialFaults {
    /// Seed of the mock robot's fault stream.
    pub seed: u64,
    /// Monitoring (robot → controller) datagram loss in %.
    pub loss_pct: f64,
    /// Command (controller → robot) datagram loss in %.
    pub incoming_loss_pct: f64,
    /// Uniform extra delay 0..jitter of every monitoring datagram in ms.
    pub jitter_ms: f64,
    /// Probability per vision frame of an outlier.
    pub outlier_probability: f64,
    /// Probability per vision frame that a dropout burst starts.
    pub dropout_probability: f64,
    /// Dropout burst length in frames, `[min, max]`.
    pub dropout_frames: [u32; 2],
}

/// Draws the faults of the trial with `seed` (reproducible).
pub fn draw_faults(r: &FaultRanges, seed: u64) -> TrialFaults {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x50a4_f417);
    let mut uniform = |lo: f64, hi: f64| {
        if hi > lo {
            rng.random_range(lo..=hi)
        } else {
            lo
        }
    };
    let loss_pct = uniform(0.0, r.loss_pct_max);
    let incoming_loss_pct = uniform(0.0, r.loss_pct_max);
    let jitter_ms = uniform(0.0, r.jitter_ms_max);
    let outlier_probability = uniform(r.outlier_probability[0], r.outlier_probability[1]);
    let dropout_probability = uniform(r.dropout_probability[0], r.dropout_probability[1]);
    let frames = uniform(
        f64::from(r.dropout_frames_max[0]),
        f64::from(r.dropout_frames_max[1]),
    );
    TrialFaults {
        seed,
        loss_pct,
        incoming_loss_pct,
        jitter_ms,
        outlier_probability,
        dropout_probability,
        // Rounded to whole frames; at least one.
        dropout_frames: [1, (frames.round() as u32).max(1)],
    }
}

/// Object and motion of soak trial `i` over `motions` (see the module documentation).
pub fn trial_plan(i: usize, motions: &[MotionKind]) -> (ObjectKind, MotionKind) {
    if motions == MOTION_ORDER {
        return campaign::trial_plan(i);
    }
    let n = ObjectKind::ALL.len();
    let object = ObjectKind::ALL
        .get(i % n)
        .copied()
        .unwrap_or(ObjectKind::ALL[0]);
    let motion = motions
        .get((i / n + i) % motions.len().max(1))
        .copied()
        .unwrap_or(MotionKind::Static);
    (object, motion)
}

/// Writes the trial's configuration folder `dir`: the shipped `controller.toml` and
/// `planner.toml` as they are, `hil.toml` with `[mock_fri.faults]` and `scene.toml` with the
/// vision fault keys replaced; each is validated by its loader before it is written. Returns the
/// rig paths pointing at it.
pub fn write_trial_config(
    paths: &RigPaths,
    dir: &Path,
    faults: &TrialFaults,
) -> Result<RigPaths, SoakError> {
    std::fs::create_dir_all(dir).map_err(SoakError::io(dir))?;
    for name in ["controller.toml", "planner.toml"] {
        let src = paths.config_dir.join(name);
        if src.is_file() {
            let bytes = std::fs::read(&src).map_err(SoakError::io(&src))?;
            report::write_atomic(&dir.join(name), &bytes)?;
        }
    }

    let hil_src = paths.config_dir.join("hil.toml");
    let mut hil = if hil_src.is_file() {
        let text = std::fs::read_to_string(&hil_src).map_err(SoakError::io(&hil_src))?;
        HilConfig::from_toml(&text)
            .map_err(|e| SoakError::Config(format!("{}: {e}", hil_src.display())))?
    } else {
        HilConfig::default()
    };
    let f = &mut hil.mock_fri.faults;
    f.seed = faults.seed;
    f.loss_pct = faults.loss_pct;
    f.incoming_loss_pct = faults.incoming_loss_pct;
    f.jitter_ms = faults.jitter_ms;
    let hil_text =
        toml::to_string(&hil).map_err(|e| SoakError::Config(format!("hil.toml: {e}")))?;
    HilConfig::from_toml(&hil_text)
        .map_err(|e| SoakError::Config(format!("soak hil.toml: {e}")))?;
    report::write_atomic(&dir.join("hil.toml"), hil_text.as_bytes())?;

    let mut scene = SceneFileConfig::load(&paths.config_dir.join("scene.toml"))?;
    scene.vision.outlier_probability = faults.outlier_probability;
    scene.vision.dropout_probability = faults.dropout_probability;
    scene.vision.dropout_frames = faults.dropout_frames;
    let scene_text =
        toml::to_string(&scene).map_err(|e| SoakError::Config(format!("scene.toml: {e}")))?;
    SceneFileConfig::from_toml_str(&scene_text)
        .map_err(|e| SoakError::Config(format!("soak scene.toml: {e}")))?;
    report::write_atomic(&dir.join("scene.toml"), scene_text.as_bytes())?;
    Ok(RigPaths {
        bin_dir: paths.bin_dir.clone(),
        config_dir: dir.to_path_buf(),
    })
}

/// A crash of a rig child as the rig's exit events tell it (`<name>_exit` events); `None` when
/// the child ran until the rig stopped it and then exited by itself.
pub fn child_crash(events: &[RunEvent]) -> Option<String> {
    events
        .iter()
        .filter(|e| e.kind.ends_with("_exit"))
        .find_map(|e| {
            let name = e.kind.trim_end_matches("_exit");
            if e.detail.starts_with("had exited") {
                Some(format!("{name} {}", e.detail))
            } else if e.detail.contains("killed") {
                Some(format!("{name} {} (hung on SIGTERM)", e.detail))
            } else if e.detail == "stopped (ended by a signal)" {
                Some(format!("{name} died by a signal after SIGTERM"))
            } else {
                None
            }
        })
}

/// Groups a failure text into a reason: the text before the first `;`, `[`, `):` or second
/// `:`, with numbers replaced by `#` (so "timeout after 90 s in Approach" and the same at 60 s
/// group, "grasp missed (TooFast): position error …" keeps its kind, and "FRI session lost:
/// MonitoringWait (Some(Quality))" the robot's reason).
pub fn failure_reason(failure: &str) -> String {
    let mut colons = 0;
    let mut prev = ' ';
    let head: String = failure
        .chars()
        .take_while(|c| {
            if *c == ':' {
                colons += 1;
            }
            let end = matches!(c, ';' | '[') || colons >= 2 || (*c == ':' && prev == ')');
            prev = *c;
            !end
        })
        .collect();
    let mut out = String::new();
    let mut in_number = false;
    for c in head.trim().trim_end_matches(':').chars() {
        if c.is_ascii_digit() || (in_number && c == '.') {
            if !in_number {
                out.push('#');
            }
            in_number = true;
        } else {
            in_number = false;
            out.push(c);
        }
    }
    out.chars().take(100).collect()
}

/// One soak trial in the summary.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SoakTrial {
    /// Trial index from 0.
    pub index: usize,
    /// Trial folder name.
    pub name: String,
    /// Object phrase.
    pub object: String,
    /// Motion name.
    pub motion: String,
    /// Seed of the scene, the vision stand-in and the faults.
    pub seed: u64,
    /// Faults injected.
    pub faults: TrialFaults,
    /// The gripper grasped the object.
    pub grasped: bool,
    /// The object ended in the place box.
    pub placed: bool,
    /// Grasped, placed, no safety stop, no session loss.
    pub succeeded: bool,
    /// Why it failed.
    pub failure: Option<String>,
    /// The mock robot went into a safety stop.
    pub safety_stop: bool,
    /// FRI session losses.
    pub session_losses: u64,
    /// The mock robot's quality window when commanding last ended on quality: the evidence of
    /// a session loss (late vs unanswered replies, the longest untimely run, stalls).
    pub quality_loss: Option<WindowBreakdown>,
    /// What became of the longest untimely run of that window shortly after.
    pub quality_loss_follow_up: Option<RunFollowUp>,
    /// The robot's quality window with the lowest timely fraction while commanding.
    pub worst_window: Option<WindowBreakdown>,
    /// What became of its longest untimely run shortly after.
    pub worst_window_follow_up: Option<RunFollowUp>,
    /// A child process crash or hang.
    pub crash: Option<String>,
    /// Controller exit summary (absent if it had none).
    pub controller: Option<ControllerExit>,
    /// Segments the controller rejected (its exit summary, else its last state).
    pub segments_rejected: u64,
    /// First supervisor flags the controller reported during the run (rig `supervisor` event).
    pub supervisor_during_run: Option<String>,
    /// Commands the mock robot found invalid.
    pub robot_invalid_commands: u64,
    /// Largest `max_i |q_i − q_d,i|` over the trace in rad.
    pub max_tracking_error_rad: f64,
    /// Wall time of the trial in s.
    pub wall_s: f64,
    /// Trial time in s (simulated in lockstep, elapsed in real time).
    pub sim_s: f64,
    /// CPU time the hypervisor took from this machine's CPUs during the trial (steal, summed
    /// over CPUs, /proc/stat), in ms; `None` where not readable. Tens of ms in one trial go with
    /// stalls of real-time threads that no priority prevents.
    pub host_steal_ms: Option<u64>,
}

/// The soak's counts, also its JSON.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct SoakSummary {
    /// Wall-time budget in minutes.
    pub minutes: f64,
    /// Seed of trial 0.
    pub seed: u64,
    /// Wall time spent in s.
    pub elapsed_s: f64,
    /// Trials run.
    pub trials: usize,
    /// Trials in which the object was grasped.
    pub grasped: usize,
    /// Trials in which it was placed.
    pub placed: usize,
    /// Trials that succeeded.
    pub succeeded: usize,
    /// Failed trials by reason ([`failure_reason`]).
    pub failures_by_reason: BTreeMap<String, usize>,
    /// Trials with a safety stop of the robot.
    pub safety_stops: usize,
    /// FRI session losses over all trials.
    pub session_losses: u64,
    /// Trials with a crashed or hung process.
    pub process_crashes: usize,
    /// Datagrams the controller dropped (decode errors, foreign source, NaN, out of order).
    pub controller_rejected_datagrams: u64,
    /// Segments the controller rejected.
    pub controller_rejected_segments: u64,
    /// Commands the mock robot found invalid.
    pub robot_invalid_commands: u64,
    /// Largest tracking error in rad of any trial.
    pub max_tracking_error_rad: f64,
    /// Trials in which the controller reported supervisor flags during the run (the rig's
    /// `supervisor` events from `controller/state`, before the rig stopped anything).
    pub supervisor_fault_trials: usize,
    /// Fault ranges drawn from.
    pub fault_ranges: Option<FaultRanges>,
    /// Per trial.
    pub per_trial: Vec<SoakTrial>,
}

impl SoakSummary {
    /// No safety stop, no session loss, no process crash.
    pub fn healthy(&self) -> bool {
        self.safety_stops == 0 && self.session_losses == 0 && self.process_crashes == 0
    }

    /// Adds one trial to the counts.
    pub fn add(&mut self, t: SoakTrial) {
        self.trials += 1;
        self.grasped += usize::from(t.grasped);
        self.placed += usize::from(t.placed);
        self.succeeded += usize::from(t.succeeded);
        if let Some(f) = &t.failure {
            *self
                .failures_by_reason
                .entry(failure_reason(f))
                .or_default() += 1;
        }
        self.safety_stops += usize::from(t.safety_stop);
        self.session_losses += t.session_losses;
        self.process_crashes += usize::from(t.crash.is_some());
        if let Some(c) = t.controller {
            self.controller_rejected_datagrams += c.datagrams_dropped();
        }
        self.supervisor_fault_trials += usize::from(t.supervisor_during_run.is_some());
        self.controller_rejected_segments += t.segments_rejected;
        self.robot_invalid_commands += t.robot_invalid_commands;
        self.max_tracking_error_rad = self.max_tracking_error_rad.max(t.max_tracking_error_rad);
        self.per_trial.push(t);
    }

    /// Pretty JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_else(|e| format!("{{\"error\":\"{e}\"}}"))
    }

    /// The counts as text lines.
    pub fn text(&self) -> String {
        let mut s = format!(
            "soak: {} trials in {:.1} min (budget {} min, seed {}): grasped {}, placed {}, \
             succeeded {}\n  safety stops {}, FRI session losses {}, process crashes {}\n  \
             controller rejected datagrams {}, rejected segments {}, robot invalid commands {}\n  \
             trials with supervisor flags during the run {}, max tracking error {:.4} rad\n",
            self.trials,
            self.elapsed_s / 60.0,
            self.minutes,
            self.seed,
            self.grasped,
            self.placed,
            self.succeeded,
            self.safety_stops,
            self.session_losses,
            self.process_crashes,
            self.controller_rejected_datagrams,
            self.controller_rejected_segments,
            self.robot_invalid_commands,
            self.supervisor_fault_trials,
            self.max_tracking_error_rad
        );
        if self.failures_by_reason.is_empty() {
            s.push_str("  failures: none\n");
        } else {
            s.push_str("  failures by reason:\n");
            for (why, n) in &self.failures_by_reason {
                s.push_str(&format!("    {n:4}  {why}\n"));
            }
        }
        s.push_str(if self.healthy() {
            "  verdict: healthy (no safety stop, no session loss, no crash)\n"
        } else {
            "  verdict: UNHEALTHY\n"
        });
        s
    }
}

/// Soak settings.
#[derive(Debug, Clone, PartialEq)]
pub struct SoakSpec {
    /// Wall-time budget in minutes (a trial starts while the elapsed time is below it).
    pub minutes: f64,
    /// Largest number of trials (`None` = only the budget limits).
    pub max_trials: Option<usize>,
    /// Seed of trial 0.
    pub seed: u64,
    /// Motions cycled through (non-empty).
    pub motions: Vec<MotionKind>,
    /// Fault ranges.
    pub faults: FaultRanges,
    /// Longest time in s of one trial.
    pub timeout_s: f64,
    /// Soak folder; trial `i` writes `<dir>/<i>-<object>-<motion>/`.
    pub dir: PathBuf,
    /// SCHED_FIFO priority of the mock robot thread (`None` = normal priority).
    pub robot_priority: Option<i32>,
    /// Override of the mock robot's quality window in ms.
    pub quality_window_ms: Option<u32>,
    /// The plant of the mock robot (`None` = `config/hil.toml`'s `mock_fri.dynamics.plant`).
    pub plant: Option<crate::robot::plant::PlantKind>,
    /// The clock of every trial.
    pub clock: crate::rig::Clock,
}

/// The soak figures of one rig trial.
pub fn soak_trial(
    index: usize,
    name: &str,
    faults: TrialFaults,
    r: &TrialResult,
    out_dir: &Path,
) -> SoakTrial {
    let summary = campaign::summarise(r);
    let controller = std::fs::read_to_string(out_dir.join("controller.stderr.log"))
        .ok()
        .and_then(|t| parse_controller_exit(&t));
    let crash = child_crash(&r.record.events).or_else(|| {
        controller
            .is_none()
            .then(|| "controller ended without its exit summary".to_string())
    });
    SoakTrial {
        index,
        name: name.to_string(),
        object: r.record.object.clone(),
        motion: r.record.motion.clone(),
        seed: r.record.seed,
        faults,
        grasped: r.record.outcome.grasped,
        placed: r.record.outcome.placed,
        succeeded: r.succeeded(),
        failure: summary.failure,
        safety_stop: r.safety_stop,
        session_losses: r.session_losses,
        quality_loss: r.robot.last_quality_loss,
        quality_loss_follow_up: r.robot.last_quality_loss_follow_up,
        worst_window: r.robot.worst_window,
        worst_window_follow_up: r.robot.worst_window_follow_up,
        crash,
        controller,
        segments_rejected: controller.map_or(r.controller_rejections, |c| {
            c.rejections.max(r.controller_rejections)
        }),
        supervisor_during_run: r
            .record
            .events
            .iter()
            .find(|e| e.kind == "supervisor")
            .map(|e| e.detail.clone()),
        robot_invalid_commands: r.robot.invalid_commands,
        max_tracking_error_rad: r
            .record
            .samples
            .iter()
            .map(report::Sample::tracking_error_rad)
            .fold(0.0, f64::max),
        wall_s: r.wall_s,
        sim_s: r.sim_s,
        host_steal_ms: None,
    }
}

/// Why a soak could not run (a failed trial is counted, not an error).
#[derive(Debug, thiserror::Error)]
pub enum SoakError {
    /// The soak was given no motions.
    #[error("soak: no motions")]
    NoMotions,
    /// A file or folder could not be read or created.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A trial's configuration could not be made (the message names the file).
    #[error("{0}")]
    Config(String),
    /// The shipped `scene.toml` did not load.
    #[error(transparent)]
    Scene(#[from] crate::world::ConfigError),
    /// A trial could not be set up.
    #[error("soak trial {trial}: {source}")]
    Trial {
        /// The trial's number from 1.
        trial: usize,
        /// Why.
        source: Box<RigError>,
    },
    /// A file could not be written.
    #[error(transparent)]
    Write(#[from] ReportError),
}

impl SoakError {
    fn io(path: &Path) -> impl FnOnce(std::io::Error) -> SoakError + '_ {
        move |source| SoakError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// Runs the soak; `progress` gets the rig's lines (indented) and one result line per trial.
/// `Err` only when a trial cannot be set up at all (missing binary or config).
pub fn run_soak(
    paths: &RigPaths,
    spec: &SoakSpec,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&str),
) -> Result<SoakSummary, SoakError> {
    if spec.motions.is_empty() {
        return Err(SoakError::NoMotions);
    }
    std::fs::create_dir_all(&spec.dir).map_err(SoakError::io(&spec.dir))?;
    let started = Instant::now();
    let budget_s = spec.minutes * 60.0;
    let mut sum = SoakSummary {
        minutes: spec.minutes,
        seed: spec.seed,
        fault_ranges: Some(spec.faults),
        ..SoakSummary::default()
    };
    let mut i = 0;
    while started.elapsed().as_secs_f64() < budget_s && spec.max_trials.is_none_or(|m| i < m) {
        if stop.load(Ordering::Acquire) {
            progress("soak interrupted");
            break;
        }
        let st = run_one(paths, spec, i, started, stop, progress)?;
        print_trial(i, &st, progress);
        sum.add(st);
        sum.elapsed_s = started.elapsed().as_secs_f64();
        report::write_atomic(&spec.dir.join("soak.json"), sum.to_json().as_bytes())?;
        i += 1;
    }
    sum.elapsed_s = started.elapsed().as_secs_f64();
    report::write_atomic(&spec.dir.join("soak.json"), sum.to_json().as_bytes())?;
    report::write_atomic(&spec.dir.join("soak.txt"), sum.text().as_bytes())?;
    Ok(sum)
}

/// Trial `i` of the soak: its faults drawn, its configuration written, the rig run.
fn run_one(
    paths: &RigPaths,
    spec: &SoakSpec,
    i: usize,
    started: Instant,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&str),
) -> Result<SoakTrial, SoakError> {
    let (object, motion) = trial_plan(i, &spec.motions);
    let seed = spec.seed.wrapping_add(i as u64);
    let faults = draw_faults(&spec.faults, seed);
    let name = campaign::trial_name(i, object, motion);
    let out_dir = spec.dir.join(&name);
    let trial_paths = write_trial_config(paths, &out_dir.join("config"), &faults)?;
    progress(&format!(
        "soak trial {} [{:.1}/{} min]: {} {} seed {seed}; faults: FRI loss {:.2} % out / \
         {:.2} % in, jitter {:.2} ms, vision outliers {:.3}, dropouts {:.3} × ≤{} frames",
        i + 1,
        started.elapsed().as_secs_f64() / 60.0,
        spec.minutes,
        object.phrase(),
        motion.name(),
        faults.loss_pct,
        faults.incoming_loss_pct,
        faults.jitter_ms,
        faults.outlier_probability,
        faults.dropout_probability,
        faults.dropout_frames[1]
    ));
    let t = TrialSpec {
        name: name.clone(),
        object,
        motion,
        speed_mps: None,
        speed_scale: 1.0,
        seed,
        timeout_s: spec.timeout_s,
        out_dir: out_dir.clone(),
        robot_priority: spec.robot_priority,
        quality_window_ms: spec.quality_window_ms,
        plant: spec.plant,
        clock: spec.clock,
        obstacle_post: false,
        vision: crate::rig::VisionTransport::Ipc,
    };
    let mut sub = |line: &str| progress(&format!("  {line}"));
    let r = rig::run_trial(&trial_paths, &t, stop, &mut sub).map_err(|e| SoakError::Trial {
        trial: i + 1,
        source: Box::new(e),
    })?;
    let mut st = soak_trial(i, &name, faults, &r, &out_dir);
    // The rig measured it over the trial.
    st.host_steal_ms = r.host_steal_ms;
    Ok(st)
}

/// The result line of trial `i`, and its quality windows when it has them.
fn print_trial(i: usize, st: &SoakTrial, progress: &mut dyn FnMut(&str)) {
    progress(&format!(
        "soak trial {}: {} grasped={} placed={} safety_stop={} session_losses={} \
         crash={} datagrams_rejected={} segments_rejected={} supervisor={} \
         max_tracking={:.4} rad controller_cycle_max={} host_steal={} wall={:.1}s sim={:.1}s \
         ({:.1}x real time){}",
        i + 1,
        if st.succeeded { "OK  " } else { "FAIL" },
        campaign::yes(st.grasped),
        campaign::yes(st.placed),
        campaign::yes(st.safety_stop),
        st.session_losses,
        st.crash.as_deref().unwrap_or("no"),
        st.controller
            .map_or("?".into(), |c| c.datagrams_dropped().to_string()),
        st.segments_rejected,
        st.supervisor_during_run.as_deref().unwrap_or("none"),
        st.max_tracking_error_rad,
        st.controller.map_or("?".into(), |c| format!(
            "{:.1}ms",
            c.cycle_max_us as f64 * 1e-3
        )),
        st.host_steal_ms.map_or("?".into(), |ms| format!("{ms}ms")),
        st.wall_s,
        st.sim_s,
        st.sim_s / st.wall_s.max(1e-9),
        st.failure
            .as_deref()
            .map_or(String::new(), |f| format!(" failure: {f}"))
    ));
    if let Some(b) = st.worst_window {
        progress(&format!(
            "soak trial {}: worst quality window {}",
            i + 1,
            b.text()
        ));
        if let Some(f) = st.worst_window_follow_up {
            progress(&format!(
                "soak trial {}: worst window follow-up {}",
                i + 1,
                f.text()
            ));
        }
    }
    if let Some(b) = st.quality_loss {
        progress(&format!("soak trial {}: quality loss {}", i + 1, b.text()));
        if let Some(f) = st.quality_loss_follow_up {
            progress(&format!(
                "soak trial {}: quality loss follow-up {}",
                i + 1,
                f.text()
            ));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn faults_are_reproducible_and_within_ranges() {
        let r = FaultRanges::default();
        assert_eq!(draw_faults(&r, 7), draw_faults(&r, 7));
        assert_ne!(draw_faults(&r, 7), draw_faults(&r, 8));
        for seed in 0..200 {
            let f = draw_faults(&r, seed);
            assert!((0.0..=2.0).contains(&f.loss_pct), "{f:?}");
            assert!((0.0..=2.0).contains(&f.incoming_loss_pct), "{f:?}");
            assert!((0.0..=0.5).contains(&f.jitter_ms), "{f:?}");
            assert!((0.005..=0.05).contains(&f.outlier_probability), "{f:?}");
            assert!((0.01..=0.04).contains(&f.dropout_probability), "{f:?}");
            assert!((5..=15).contains(&f.dropout_frames[1]), "{f:?}");
            assert_eq!(f.seed, seed);
        }
    }

    #[test]
    fn plan_matches_the_campaign_and_cycles_restricted_motions() {
        for i in 0..50 {
            assert_eq!(trial_plan(i, &MOTION_ORDER), campaign::trial_plan(i));
        }
        let only = [MotionKind::Static];
        for i in 0..20 {
            let (o, m) = trial_plan(i, &only);
            assert_eq!(m, MotionKind::Static);
            assert_eq!(o, ObjectKind::ALL[i % 10]);
        }
        let two = [MotionKind::Static, MotionKind::MovedOnce];
        let moved = (0..20)
            .filter(|i| trial_plan(*i, &two).1 == MotionKind::MovedOnce)
            .count();
        assert_eq!(moved, 10);
    }

    #[test]
    fn trial_config_carries_the_faults_and_passes_the_loaders() {
        let dir = std::env::temp_dir().join(format!("lbrhil-soak-cfg-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let repo_config = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config");
        let paths = RigPaths {
            bin_dir: dir.clone(),
            config_dir: repo_config.clone(),
        };
        let f = draw_faults(&FaultRanges::default(), 3);
        let p = write_trial_config(&paths, &dir, &f).expect("trial config");
        assert_eq!(p.config_dir, dir);
        let hil = HilConfig::from_toml(&std::fs::read_to_string(dir.join("hil.toml")).unwrap())
            .expect("hil.toml");
        assert_eq!(hil.mock_fri.faults.loss_pct, f.loss_pct);
        assert_eq!(hil.mock_fri.faults.incoming_loss_pct, f.incoming_loss_pct);
        assert_eq!(hil.mock_fri.faults.jitter_ms, f.jitter_ms);
        assert_eq!(hil.mock_fri.faults.seed, 3);
        // Everything else as shipped.
        let shipped =
            HilConfig::from_toml(&std::fs::read_to_string(repo_config.join("hil.toml")).unwrap())
                .unwrap();
        assert_eq!(hil.mock_fri.quality, shipped.mock_fri.quality);
        let scene = SceneFileConfig::load(&dir.join("scene.toml")).expect("scene.toml");
        assert_eq!(scene.vision.outlier_probability, f.outlier_probability);
        assert_eq!(scene.vision.dropout_probability, f.dropout_probability);
        assert_eq!(scene.vision.dropout_frames, f.dropout_frames);
        let shipped_scene = SceneFileConfig::load(&repo_config.join("scene.toml")).unwrap();
        assert_eq!(scene.scene, shipped_scene.scene);
        assert_eq!(
            std::fs::read(dir.join("planner.toml")).unwrap(),
            std::fs::read(repo_config.join("planner.toml")).unwrap()
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn crashes_are_told_from_clean_stops() {
        let ev = |kind: &str, detail: &str| RunEvent {
            t_s: 1.0,
            kind: kind.into(),
            detail: detail.into(),
        };
        assert_eq!(
            child_crash(&[
                ev("planner_exit", "stopped (exit code 0)"),
                ev("controller_exit", "stopped (exit code 0)")
            ]),
            None
        );
        assert!(
            child_crash(&[ev("controller_exit", "had exited (exit code 101)")])
                .is_some_and(|c| c.starts_with("controller"))
        );
        assert!(child_crash(&[ev("planner_exit", "ignored SIGTERM, killed")]).is_some());
        assert!(child_crash(&[ev("planner_exit", "stopped (ended by a signal)")]).is_some());
    }

    #[test]
    fn failure_reasons_group_numbers_and_details() {
        assert_eq!(
            failure_reason("timeout after 90 s in Approach"),
            "timeout after # s in Approach"
        );
        assert_eq!(
            failure_reason("timeout after 60 s in Approach"),
            failure_reason("timeout after 90 s in Approach")
        );
        assert_eq!(
            failure_reason("grasp missed (TooFast): position error 12.0 mm"),
            "grasp missed (TooFast)"
        );
        assert_eq!(
            failure_reason("FRI session lost: MonitoringWait (Some(Quality))"),
            "FRI session lost: MonitoringWait (Some(Quality))"
        );
        assert_eq!(
            failure_reason("planner failed: unreachable: pre-grasp [0.405, 0.023, 0.059]: x"),
            "planner failed: unreachable"
        );
        assert_eq!(
            failure_reason("planner failed: object lost: no pose for 3.0 s"),
            "planner failed: object lost"
        );
    }

    #[test]
    fn summary_counts_and_health() {
        let faults = draw_faults(&FaultRanges::default(), 1);
        let trial = |ok: bool, stop: bool, failure: Option<&str>| SoakTrial {
            index: 0,
            name: "t".into(),
            object: "plier".into(),
            motion: "static".into(),
            seed: 1,
            faults,
            grasped: ok,
            placed: ok,
            succeeded: ok && !stop,
            failure: failure.map(String::from),
            safety_stop: stop,
            session_losses: 0,
            quality_loss: None,
            quality_loss_follow_up: None,
            worst_window: None,
            worst_window_follow_up: None,
            crash: None,
            controller: Some(ControllerExit {
                decode_errors: 2,
                foreign_dropped: 1,
                non_finite_dropped: 1,
                out_of_order_dropped: 0,
                rejections: 4,
                last_rejection: 12,
                supervisor_flags: 0x4,
                stopped_at_rest: true,
                cycle_max_us: 30,
                max_external_torque_nm: None,
            }),
            segments_rejected: 4,
            supervisor_during_run: stop.then(|| "fault flags 0x4".to_string()),
            robot_invalid_commands: 0,
            max_tracking_error_rad: if ok { 0.01 } else { 0.02 },
            wall_s: 10.0,
            sim_s: 10.0,
            host_steal_ms: Some(0),
        };
        let mut s = SoakSummary::default();
        s.add(trial(true, false, None));
        s.add(trial(false, false, Some("grasp missed (TooFast): 12 mm")));
        assert!(s.healthy());
        assert_eq!((s.trials, s.grasped, s.placed, s.succeeded), (2, 1, 1, 1));
        assert_eq!(s.failures_by_reason.get("grasp missed (TooFast)"), Some(&1));
        assert_eq!(s.controller_rejected_datagrams, 8);
        assert_eq!(s.controller_rejected_segments, 8);
        assert_eq!(s.max_tracking_error_rad, 0.02);
        assert_eq!(s.supervisor_fault_trials, 0);
        s.add(trial(false, true, Some("safety stop of the robot")));
        assert!(!s.healthy());
        assert_eq!(s.supervisor_fault_trials, 1);
        let j: serde_json::Value = serde_json::from_str(&s.to_json()).expect("json");
        assert_eq!(j["trials"], 3);
        assert_eq!(j["safety_stops"], 1);
        assert!(s.text().contains("UNHEALTHY"));
    }
}
