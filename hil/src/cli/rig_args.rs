//! What the rig subcommands share: the rig's and the trial's arguments and the stop flag that
//! Ctrl-C sets.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use crate::rig::{Clock, RigError, RigPaths};
use crate::world::scene::{MotionKind, ObjectKind};

/// One trial's object and its motion: the arguments `run` and `vision` share (the rig passes
/// them on to the vision stand-in by these names).
#[derive(Debug, Clone, clap::Args)]
pub struct SceneArgs {
    /// Object phrase, e.g. "orange drill".
    #[arg(long)]
    pub object: String,
    /// Motion: static, linear, circular, random_walk, moved_once.
    #[arg(long, default_value = "linear")]
    pub motion: String,
    /// Object speed in m/s (default: drawn from the seed in config/scene.toml's range).
    #[arg(long)]
    pub speed: Option<f64>,
    /// Seed of the scene motion and the vision stand-in.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

impl SceneArgs {
    /// The object and motion, or the message of the first bad argument (an unknown object or
    /// motion, a negative or non-finite speed).
    pub fn parse(&self) -> Result<(ObjectKind, MotionKind), String> {
        let Some(object) = ObjectKind::from_phrase(&self.object) else {
            let known: Vec<&str> = ObjectKind::ALL.iter().map(|o| o.phrase()).collect();
            return Err(format!(
                "unknown object \"{}\" (known: {})",
                self.object,
                known.join(", ")
            ));
        };
        let motion: MotionKind = self.motion.parse().map_err(|e| format!("--motion: {e}"))?;
        if self.speed.is_some_and(|s| !(s.is_finite() && s >= 0.0)) {
            return Err("--speed must be ≥ 0 m/s".into());
        }
        Ok((object, motion))
    }
}

/// The rig's binaries, configuration and robot thread: the arguments `run`, `campaign`,
/// `faults` and `soak` share.
#[derive(Debug, Clone, clap::Args)]
pub struct RigArgs {
    /// SCHED_FIFO priority of the mock robot thread (0 = normal priority); below the
    /// controller's default 80 so the controller preempts the robot, not the other way round.
    #[arg(long, default_value_t = 70)]
    pub robot_priority: i32,
    /// Folder of lbr-controller and lbr-planner (default: next to this executable).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// Folder of the configuration files (default: ./config).
    #[arg(long)]
    pub config_dir: Option<PathBuf>,
}

impl RigArgs {
    /// The binaries and configuration files, checked to exist.
    pub fn paths(&self) -> Result<RigPaths, RigError> {
        RigPaths::locate(self.bin_dir.clone(), self.config_dir.clone())
    }

    /// The robot thread's SCHED_FIFO priority (`None`: normal priority).
    pub fn robot_priority(&self) -> Option<i32> {
        (self.robot_priority > 0).then_some(self.robot_priority)
    }
}

/// The trial settings and the rig arguments `run`, `campaign` and `soak` share.
#[derive(Debug, Clone, clap::Args)]
pub struct TrialArgs {
    /// Longest time in s of one trial, from the command to Done.
    #[arg(long, default_value_t = 90.0)]
    pub timeout_s: f64,
    /// Mock robot quality window in ms (default: config/hil.toml's `mock_fri.quality.window_ms`);
    /// longer tolerates longer host stalls before the robot ends commanding.
    #[arg(long)]
    pub quality_window_ms: Option<u32>,
    /// The clock: `realtime` (every process on the wall clock, as on the cell) or `lockstep`
    /// (simulated time conducted by the mock robot: deterministic, as fast as the host allows).
    #[arg(long, value_enum, default_value_t = Clock::Realtime)]
    pub clock: Clock,
    /// The mock robot's plant: `ideal` (the controller's own model, exact sensors), `realistic`
    /// (a second published parameter set, motor inertia, friction, sensor errors) or `harsh`
    /// (the far end of every bracket). Default: config/hil.toml's `mock_fri.dynamics.plant`
    /// (realistic as shipped).
    #[arg(long, value_enum)]
    pub plant: Option<crate::robot::plant::PlantKind>,
    /// Binaries, configuration, robot thread.
    #[command(flatten)]
    pub rig: RigArgs,
    /// The vision stand-in's transport.
    #[command(flatten)]
    pub vision: VisionArgs,
}

/// How the vision stand-in reaches the planner.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum VisionTransportArg {
    /// In the rig's process, on iceoryx2.
    #[default]
    Ipc,
    /// Its own process (`lbr-hil vision`) on zenoh, through `lbr-bridge` (wall clock only).
    Zenoh,
}

/// The vision transport's arguments (`run`, `campaign`).
#[derive(Debug, Clone, clap::Args)]
pub struct VisionArgs {
    /// `ipc` (in process, iceoryx2) or `zenoh` (the stand-in as its own zenoh-only process and
    /// `lbr-bridge` started with the other children; needs `--clock realtime` and binaries
    /// built with `--features zenoh`: lbr-bridge and lbr-hil).
    #[arg(long, value_enum, default_value_t = VisionTransportArg::Ipc)]
    pub vision_transport: VisionTransportArg,
    /// zenoh: the endpoint the bridge listens on and the stand-in connects to. Off loopback it
    /// must be `tls/…` with --zenoh-tls-dir.
    #[arg(long, default_value = crate::rig::zenoh_vision::DEFAULT_ENDPOINT)]
    pub zenoh_endpoint: String,
    /// zenoh: folder with ca.pem, bridge.pem/.key and vision.pem/.key (deploy/bridge-certificates.md):
    /// mutual TLS and access control on the bridge.
    #[arg(long)]
    pub zenoh_tls_dir: Option<PathBuf>,
    /// zenoh: run the stand-in inside this network namespace (`ip netns exec`).
    #[arg(long)]
    pub vision_netns: Option<String>,
    /// zenoh: another stand-in program with its first arguments, split at spaces (e.g.
    /// "python3 examples/vision_node_zenoh.py"); the rig's arguments follow.
    #[arg(long)]
    pub vision_program: Option<String>,
    /// zenoh: the stand-in also floods this many arrays of unasked-for detections per second.
    #[arg(long, default_value_t = 0.0)]
    pub vision_flood_hz: f64,
}

impl VisionArgs {
    /// The transport for a trial on `clock`; zenoh on the lockstep clock is refused.
    pub fn transport(&self, clock: Clock) -> Result<crate::rig::VisionTransport, String> {
        use crate::rig::{VisionTransport, ZenohVisionSpec};
        match self.vision_transport {
            VisionTransportArg::Ipc => Ok(VisionTransport::Ipc),
            VisionTransportArg::Zenoh => {
                if clock == Clock::Lockstep {
                    return Err(crate::rig::zenoh_vision::ZenohVisionError::Lockstep.to_string());
                }
                if !(self.vision_flood_hz.is_finite() && self.vision_flood_hz >= 0.0) {
                    return Err("--vision-flood-hz must be ≥ 0".into());
                }
                Ok(VisionTransport::Zenoh(ZenohVisionSpec {
                    endpoint: self.zenoh_endpoint.clone(),
                    tls_dir: self.zenoh_tls_dir.clone(),
                    netns: self.vision_netns.clone(),
                    program: self
                        .vision_program
                        .as_ref()
                        .map(|p| p.split_whitespace().map(str::to_string).collect()),
                    flood_hz: self.vision_flood_hz,
                }))
            }
        }
    }
}

impl TrialArgs {
    /// Whether `--timeout-s` is a usable time limit (finite and > 0).
    pub fn timeout_ok(&self) -> bool {
        self.timeout_s.is_finite() && self.timeout_s > 0.0
    }
}

/// Seconds since the Unix epoch (0 before it): the stamp in default report folder names.
pub fn unix_secs() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
}

/// The `--out` folder, or `target/hil/<kind>-<unix seconds>` without one.
pub fn out_dir(out: Option<PathBuf>, kind: &str) -> PathBuf {
    out.unwrap_or_else(|| PathBuf::from("target/hil").join(format!("{kind}-{}", unix_secs())))
}

/// Installs SIGINT/SIGTERM handlers that set the returned flag (the rig then stops its children
/// and writes what it has).
pub fn stop_flag() -> Arc<AtomicBool> {
    let flag = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        let _ = signal_hook::flag::register(sig, Arc::clone(&flag));
    }
    flag
}
