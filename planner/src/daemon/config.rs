//! The daemon's configuration: the whole `config/planner.toml` (daemon timing, filter, task,
//! TCP, places, the known objects' grasp geometry, the test rig's lockstep clock, collision
//! avoidance and the cell's obstacles), its defaults and its validation.

pub use super::collision_config::{
    CollisionConfig, ObstacleConfig, ObstacleConfigError, ObstacleKind,
};
use crate::filter::{FilterConfig, PoseFilter};
use crate::ipc::Prefix;
use crate::task::{ObjectGrip, Place, TaskConfig};
use lbrgrasp_shared::msg::{self};
use nalgebra::Vector3;
use std::collections::BTreeMap;

/// Daemon timing and supervision (config section `[daemon]`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct DaemonConfig {
    /// Replanning period in s: a new plan starts this long after the previous one, at any
    /// controller time (not only on the previous plan's samples). At most `sample_period_s`.
    pub replan_period_s: f64,
    /// MP-TrajOpt's sample time h in s (default 0.1 s as in the seed); the horizon spans
    /// `N_max · h` whatever the replanning period.
    #[serde(default = "default_sample_period_s")]
    pub sample_period_s: f64,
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

fn default_sample_period_s() -> f64 {
    0.1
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
            sample_period_s: default_sample_period_s(),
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

/// MP-TrajOpt's aggressiveness (config section `[mpc]`): the weights of the tracking costs are
/// `σ / max(distance, d_min)` (mp-trajopt.md §1.2); the other parameters are the paper's.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct MpcConfig {
    /// σ for still targets (the paper: 20 on its lab robot, 2000 near time-optimal).
    #[serde(default = "default_sigma")]
    pub sigma: f64,
    /// σ while the targets move (a moving object): higher, so that the plan follows it rather
    /// than trailing it.
    #[serde(default = "default_sigma_moving")]
    pub sigma_moving: f64,
    /// The solver of the per-joint problems: `"banded"` (the banded interior-point solver,
    /// Clarabel as its fallback; the default) or `"clarabel"`. Any other value is a parse error.
    #[serde(default)]
    pub joint_solver: JointSolverConfig,
}

/// `[mpc] joint_solver` ([`crate::mpc::JointSolver`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum JointSolverConfig {
    /// [`crate::mpc::JointSolver::Banded`].
    #[default]
    Banded,
    /// [`crate::mpc::JointSolver::Clarabel`].
    Clarabel,
}

fn default_sigma() -> f64 {
    20.0
}

fn default_sigma_moving() -> f64 {
    20.0
}

impl Default for MpcConfig {
    fn default() -> Self {
        Self {
            sigma: default_sigma(),
            sigma_moving: default_sigma_moving(),
            joint_solver: JointSolverConfig::default(),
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

/// The daemon loop in the test rig's lockstep clock (config section `[lockstep]`; used only by
/// `lbr-planner run --lockstep`, see [`crate::daemon::run_lockstep`]). Times are simulated time.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct LockstepConfig {
    /// Period in s of the daemon loop in simulated time (the real loop polls every
    /// `daemon.poll_s`). Adds at most this much to the pose → plan latency; a longer one makes
    /// lockstep faster.
    #[serde(default = "default_lockstep_tick_s")]
    pub tick_s: f64,
    /// Simulated time in s that a tick which ran the optimiser takes: its outputs are published
    /// this much later, and the lateness check counts it as the solve's duration.
    #[serde(default = "default_lockstep_solve_s")]
    pub solve_s: f64,
}

fn default_lockstep_tick_s() -> f64 {
    0.002
}

fn default_lockstep_solve_s() -> f64 {
    0.015
}

impl Default for LockstepConfig {
    fn default() -> Self {
        Self {
            tick_s: default_lockstep_tick_s(),
            solve_s: default_lockstep_solve_s(),
        }
    }
}

impl LockstepConfig {
    /// [`Self::tick_s`] in ns (validated: positive and below the replanning period).
    pub fn tick_ns(&self) -> u64 {
        secs_to_ns(self.tick_s)
    }

    /// [`Self::solve_s`] in ns (validated: positive and below the replanning period).
    pub fn solve_ns(&self) -> u64 {
        secs_to_ns(self.solve_s)
    }

    /// Checks both times against the replanning period and the publish lead (s).
    pub fn validate(
        &self,
        replan_period_s: f64,
        publish_lead_s: f64,
    ) -> Result<(), LockstepConfigError> {
        let t = self.tick_s;
        if !(t.is_finite() && t > 0.0) {
            return Err(LockstepConfigError::TickNotPositive(t));
        }
        if t >= replan_period_s {
            return Err(LockstepConfigError::TickNotBelowPeriod {
                tick_s: t,
                replan_period_s,
            });
        }
        let s = self.solve_s;
        if !(s.is_finite() && s > 0.0) {
            return Err(LockstepConfigError::SolveNotPositive(s));
        }
        let budget_s = replan_period_s - publish_lead_s;
        if s >= budget_s {
            return Err(LockstepConfigError::SolveBeyondBudget {
                solve_s: s,
                budget_s,
            });
        }
        Ok(())
    }
}

/// Whole ns of a validated, positive time in s (rounded; saturates far beyond any period).
fn secs_to_ns(s: f64) -> u64 {
    let ns = (s * 1e9).round();
    if ns >= u64::MAX as f64 {
        u64::MAX
    } else if ns > 0.0 {
        ns as u64
    } else {
        0
    }
}

/// An invalid `[lockstep]` section.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum LockstepConfigError {
    /// `tick_s` is not a positive number of seconds.
    #[error("lockstep.tick_s = {0} must be a positive number of s")]
    TickNotPositive(f64),
    /// `tick_s` is not below the replanning period.
    #[error(
        "lockstep.tick_s = {tick_s} s must be below daemon.replan_period_s = {replan_period_s} s"
    )]
    TickNotBelowPeriod {
        /// The configured loop period in s.
        tick_s: f64,
        /// `daemon.replan_period_s`.
        replan_period_s: f64,
    },
    /// `solve_s` is not a positive number of seconds.
    #[error("lockstep.solve_s = {0} must be a positive number of s")]
    SolveNotPositive(f64),
    /// `solve_s` leaves no time to publish a segment before its t0: every advance would be late.
    #[error(
        "lockstep.solve_s = {solve_s} s must be below daemon.replan_period_s - publish_lead_s = \
         {budget_s} s"
    )]
    SolveBeyondBudget {
        /// The configured solve time in s.
        solve_s: f64,
        /// `daemon.replan_period_s - daemon.publish_lead_s` in s.
        budget_s: f64,
    },
}

/// The repository's `config/planner.toml`, built in ([`PlannerConfig::embedded`]).
pub const EMBEDDED_TOML: &str = include_str!("../../../config/planner.toml");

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
    /// The test rig's lockstep clock (only with `lbr-planner run --lockstep`).
    #[serde(default)]
    pub lockstep: LockstepConfig,
    /// MP-TrajOpt's cost weights.
    #[serde(default)]
    pub mpc: MpcConfig,
    /// Name of the place used when the command names none.
    pub default_place: String,
    /// Named places ("box", "tray", …).
    pub places: BTreeMap<String, Place>,
    /// Grasp geometry of the objects the detector knows, by phrase ("orange drill", …);
    /// objects not listed close with the `[task]` tolerances alone.
    #[serde(default)]
    pub objects: BTreeMap<String, ObjectGrip>,
    /// Collision avoidance.
    #[serde(default)]
    pub collision: CollisionConfig,
    /// The cell's static obstacles.
    #[serde(default)]
    pub obstacles: Vec<ObstacleConfig>,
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
    /// A `[task]` value is out of range.
    #[error("config: {0}")]
    Task(#[from] crate::task::TaskConfigError),
    /// A `[lockstep]` value is out of range.
    #[error("config: {0}")]
    Lockstep(#[from] LockstepConfigError),
    /// A `[collision]` value or an `[[obstacles]]` entry is invalid.
    #[error("config: {0}")]
    Obstacle(#[from] ObstacleConfigError),
}

impl PlannerConfig {
    /// The MP-TrajOpt parameters the daemon runs with: the paper's on the iiwa 14 limits, with
    /// this config's period, joint-limit margin and table plane.
    pub fn mpc_params(&self) -> crate::mpc::Params {
        let mut p = crate::mpc::Params::iiwa14();
        p.h_s = self.daemon.sample_period_s;
        p.replan_s = self.daemon.replan_period_s;
        p.sigma = self.mpc.sigma;
        p.sigma_moving = self.mpc.sigma_moving;
        p.joint_solver = match self.mpc.joint_solver {
            JointSolverConfig::Banded => crate::mpc::JointSolver::Banded,
            JointSolverConfig::Clarabel => crate::mpc::JointSolver::Clarabel,
        };
        p.q_margin = self.daemon.joint_limit_margin_rad;
        p.table = Some(crate::mpc::Table {
            z_min: self.daemon.table_tcp_z_min_m,
            tcp_offset: Vector3::from(self.tcp.position),
            activation_margin: self.daemon.table_activation_margin_m,
            slack_weight: 1e4,
            // A plan may dip 2 mm into the clearance (the plane is a penalised, linearised
            // constraint at the samples) but is refused before publishing below that.
            check_margin: 2e-3,
        });
        // Validated with the configuration: an invalid section never gets here.
        p.collision = self.collision_params().ok().flatten();
        p
    }

    /// The collision parameters of `[collision]` and `[[obstacles]]` (`None` = off).
    pub fn collision_params(&self) -> Result<Option<crate::mpc::Collision>, ObstacleConfigError> {
        self.collision
            .collision(&Vector3::from(self.tcp.position), &self.obstacles)
    }

    /// The default configuration, built into the binary: the repository's
    /// `config/planner.toml` at build time.
    pub fn embedded() -> Result<Self, ConfigError> {
        Self::from_toml(EMBEDDED_TOML)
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

    /// The default place is listed, every place is finite, every object fits the gripper.
    fn validate_places_and_objects(&self) -> Result<(), ConfigError> {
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
        for (name, g) in &self.objects {
            g.validate(name, self.task.gripper_open_width_m)
                .map_err(ConfigError::Invalid)?;
        }
        Ok(())
    }

    pub(super) fn validate(&self) -> Result<(), ConfigError> {
        let d = &self.daemon;
        let pos = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ConfigError::Invalid(format!("{name} must be positive")))
            }
        };
        pos("daemon.replan_period_s", d.replan_period_s)?;
        pos("daemon.sample_period_s", d.sample_period_s)?;
        if d.replan_period_s > d.sample_period_s + 1e-12 || d.replan_period_s < 1e-3 {
            return Err(ConfigError::Invalid(format!(
                "daemon.replan_period_s = {} s must be in [0.001, sample_period_s = {} s]",
                d.replan_period_s, d.sample_period_s
            )));
        }
        for (name, v) in [
            ("mpc.sigma", self.mpc.sigma),
            ("mpc.sigma_moving", self.mpc.sigma_moving),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 1e5) {
                return Err(ConfigError::Invalid(format!(
                    "{name} = {v} must be in (0, 1e5]"
                )));
            }
        }
        if d.sample_period_s >= 10.0 {
            return Err(ConfigError::Invalid(
                "daemon.sample_period_s must be below 10 s".into(),
            ));
        }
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
        self.task.validate()?;
        self.lockstep
            .validate(d.replan_period_s, d.publish_lead_s)?;
        self.validate_places_and_objects()?;
        Prefix::new(&self.prefix).map_err(|e| ConfigError::Invalid(e.to_string()))?;
        self.collision_params()?;
        Ok(())
    }
}
