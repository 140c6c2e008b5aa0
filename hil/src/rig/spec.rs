//! One trial to run, and the figures it leaves beyond its report.

use std::path::PathBuf;

use crate::rig::report::{ReportFiles, RunRecord};
use crate::rig::torque::TorqueFigures;
use crate::robot::Counters;
use crate::world::scene::{MotionKind, ObjectKind};
use crate::world::vision::VisionIpcStats;

/// Which clock a trial runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Clock {
    /// The wall clock: every process keeps its own time, as on the real cell (latency, the
    /// quality window and fault behaviour are real; results depend on the host's timing).
    #[default]
    Realtime,
    /// Simulated time conducted by the mock robot: the same binaries, sockets and services,
    /// each process woken at its simulated times; results depend on the seed alone, and the run
    /// is as fast as the host allows.
    Lockstep,
}

impl Clock {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Realtime => "realtime",
            Self::Lockstep => "lockstep",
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
    /// The plant of the mock robot (`None` = `config/hil.toml`'s `mock_fri.dynamics.plant`).
    pub plant: Option<crate::robot::plant::PlantKind>,
    /// The clock the trial runs on.
    pub clock: Clock,
    /// A post between the pick area and the place box (`config/scene.toml`'s `[scene.post]`, or
    /// [`PostConfig::DEFAULT`](crate::world::post::PostConfig::DEFAULT)): in the scene for
    /// contact, in the planner's configuration as an obstacle.
    pub obstacle_post: bool,
    /// How the vision stand-in reaches the planner (in process on iceoryx2, or its own
    /// process on zenoh through `lbr-bridge`; zenoh needs the wall clock).
    pub vision: crate::rig::zenoh_vision::VisionTransport,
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
    /// The clock the trial ran on.
    pub clock: Clock,
    /// The mock robot's plant.
    pub plant: crate::robot::plant::PlantKind,
    /// Simulated (lockstep) or elapsed (real time) trial time from the command to the end, s.
    pub sim_s: f64,
    /// Lockstep: answers not received within the wall-clock bound (the robot's and the hub's);
    /// 0 means the run was deterministic. Always 0 in real time.
    pub lockstep_stalls: u64,
    /// Lockstep: what the hub did, in words (empty in real time).
    pub lockstep_hub: String,
    /// Pose → segment latency in s of every new segment that planned to a fresh pose: the
    /// planner's status time of the segment minus the capture time of the pose it planned to
    /// (both CLOCK_MONOTONIC; includes the stand-in's modelled capture-to-publish latency).
    pub pose_to_segment_s: Vec<f64>,
    /// Commanded torques as the mock robot received them (only with
    /// [`RigSetup::record_torque`]; all zero otherwise).
    pub torque: TorqueFigures,
}

impl TrialResult {
    /// Grasped, placed, no safety stop and no session loss.
    pub fn succeeded(&self) -> bool {
        self.record.succeeded() && !self.safety_stop && self.session_losses == 0
    }
}
