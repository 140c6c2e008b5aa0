//! Trial campaigns (`lbr-hil campaign`): N rig trials over the seed's ten objects and the five
//! motions, like the seed's 10 objects × 5 trials, summarised as the campaign JSON
//! ([`crate::rig::report::CampaignSummary`]).
//!
//! Trial `i = 10 a + b` uses object `b` and motion `(a + b) mod 5` of [`MOTION_ORDER`], so 50
//! trials cover every object × motion pair exactly once, and any 10 consecutive trials cover all
//! ten objects and every motion twice. Trial `i` has seed `seed + i`, so a campaign is
//! reproducible and any single trial can be re-run with `lbr-hil run … --seed`.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use crate::rig::report::{self, CampaignSummary, TrialSummary};
use crate::rig::{self, RigPaths, TrialResult, TrialSpec};
use crate::world::scene::{MotionKind, ObjectKind};

/// Motion order of the campaign: moving motions first, so short campaigns move.
pub const MOTION_ORDER: [MotionKind; 5] = [
    MotionKind::Linear,
    MotionKind::Circular,
    MotionKind::RandomWalk,
    MotionKind::MovedOnce,
    MotionKind::Static,
];

/// Object and motion of trial `i` (see the module documentation).
pub fn trial_plan(i: usize) -> (ObjectKind, MotionKind) {
    let b = i % ObjectKind::ALL.len();
    let a = i / ObjectKind::ALL.len();
    let object = ObjectKind::ALL
        .get(b)
        .copied()
        .unwrap_or(ObjectKind::ALL[0]);
    let motion = MOTION_ORDER
        .get((a + b) % MOTION_ORDER.len())
        .copied()
        .unwrap_or(MotionKind::Linear);
    (object, motion)
}

/// Campaign settings.
#[derive(Debug, Clone, PartialEq)]
pub struct CampaignSpec {
    /// Index of the first trial of the plan ([`trial_plan`]); 0 = the whole campaign from the
    /// start. A later start re-runs a part (CI's short campaign, a failed trial).
    pub first: usize,
    /// Number of trials.
    pub trials: usize,
    /// Seed of trial 0.
    pub seed: u64,
    /// Factor on every trial's drawn speed, dimensionless.
    pub speed_scale: f64,
    /// Longest time in s of one trial.
    pub timeout_s: f64,
    /// Campaign folder; trial `i` writes `<dir>/<i>-<object>-<motion>/`.
    pub dir: PathBuf,
    /// SCHED_FIFO priority of the mock robot thread (`None` = normal priority).
    pub robot_priority: Option<i32>,
    /// Override of the mock robot's quality window in ms.
    pub quality_window_ms: Option<u32>,
    /// The plant of the mock robot (`None` = `config/hil.toml`'s `mock_fri.dynamics.plant`).
    pub plant: Option<crate::robot::plant::PlantKind>,
    /// The clock of every trial.
    pub clock: crate::rig::Clock,
    /// How every trial's vision stand-in reaches the planner.
    pub vision: crate::rig::VisionTransport,
}

/// A campaign's per-trial results and its summary.
#[derive(Debug, Clone, PartialEq)]
pub struct CampaignResult {
    /// The campaign JSON's content.
    pub summary: CampaignSummary,
    /// Rig figures per trial (absent where the rig could not start the trial).
    pub results: Vec<Option<TrialResult>>,
}

/// Folder-friendly trial name.
pub fn trial_name(i: usize, object: ObjectKind, motion: MotionKind) -> String {
    format!(
        "{i:02}-{}-{}",
        object.phrase().replace(' ', "-"),
        motion.name().replace(' ', "-")
    )
}

/// The campaign summary of one trial, with the rig's own failures (safety stop, session loss)
/// overriding a success the record alone would show.
pub fn summarise(r: &TrialResult) -> TrialSummary {
    let mut s = r.record.trial_summary();
    s.host_steal_ms = r.host_steal_ms;
    s.max_external_torque_nm = r.max_external_torque_nm;
    s.clock = Some(r.clock.name().into());
    s.plant = Some(r.plant.name().into());
    s.sim_s = Some(r.sim_s);
    s.wall_s = Some(r.wall_s);
    s.lockstep_stalls = (r.clock == rig::Clock::Lockstep).then_some(r.lockstep_stalls);
    if s.failure.is_none() && !r.succeeded() {
        s.failure = Some(if r.safety_stop {
            "safety stop of the robot".into()
        } else {
            "FRI session lost".into()
        });
    }
    s
}

/// Why a campaign could not run (a failed trial is counted, not an error).
#[derive(Debug, thiserror::Error)]
pub enum CampaignError {
    /// The campaign folder could not be created.
    #[error("{}: {source}", path.display())]
    Io {
        /// The folder.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A trial could not be set up (a missing binary or config fails every trial alike).
    #[error("trial {trial} (plan index {index}): {source}")]
    Trial {
        /// The trial's number from 1.
        trial: usize,
        /// Its index in the campaign's plan.
        index: usize,
        /// Why.
        source: Box<crate::rig::RigError>,
    },
    /// The summary could not be written.
    #[error(transparent)]
    Write(#[from] crate::rig::report::ReportError),
}

/// Runs the campaign; `progress` gets one line per trial event and one result line per trial.
pub fn run_campaign(
    paths: &RigPaths,
    spec: &CampaignSpec,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&str),
) -> Result<CampaignResult, CampaignError> {
    std::fs::create_dir_all(&spec.dir).map_err(|source| CampaignError::Io {
        path: spec.dir.clone(),
        source,
    })?;
    let mut trials = Vec::with_capacity(spec.trials);
    let mut results = Vec::with_capacity(spec.trials);
    for (n, i) in (spec.first..spec.first.saturating_add(spec.trials)).enumerate() {
        if stop.load(std::sync::atomic::Ordering::Acquire) {
            progress("campaign interrupted");
            break;
        }
        let (object, motion) = trial_plan(i);
        let name = trial_name(i, object, motion);
        let t = TrialSpec {
            name: name.clone(),
            object,
            motion,
            speed_mps: None,
            speed_scale: spec.speed_scale,
            seed: spec.seed.wrapping_add(i as u64),
            timeout_s: spec.timeout_s,
            out_dir: spec.dir.join(&name),
            robot_priority: spec.robot_priority,
            quality_window_ms: spec.quality_window_ms,
            plant: spec.plant,
            clock: spec.clock,
            obstacle_post: false,
            vision: spec.vision.clone(),
        };
        progress(&format!(
            "trial {}/{}: {} {} (seed {})",
            n + 1,
            spec.trials,
            object.phrase(),
            motion.name(),
            t.seed
        ));
        let mut sub = |line: &str| progress(&format!("  {line}"));
        match rig::run_trial(paths, &t, stop, &mut sub) {
            Ok(r) => {
                let s = summarise(&r);
                progress(&format!(
                    "trial {}/{}: {} grasped={} placed={} time_to_grasp={} replans={} \
                     wall={:.1}s sim={:.1}s ({:.1}x real time) host_steal={}{}{}",
                    n + 1,
                    spec.trials,
                    if s.succeeded() { "OK  " } else { "FAIL" },
                    yes(s.grasped),
                    yes(s.placed),
                    s.time_to_grasp_s.map_or("-".into(), |v| format!("{v:.2}s")),
                    s.replans,
                    r.wall_s,
                    r.sim_s,
                    r.sim_s / r.wall_s.max(1e-9),
                    r.host_steal_ms.map_or("?".into(), |ms| format!("{ms}ms")),
                    if r.lockstep_stalls > 0 {
                        format!(" lockstep_stalls={} (not deterministic)", r.lockstep_stalls)
                    } else {
                        String::new()
                    },
                    s.failure
                        .as_deref()
                        .map_or(String::new(), |f| format!(" failure: {f}"))
                ));
                trials.push(s);
                results.push(Some(r));
            }
            Err(e) => {
                // A set-up error (missing binary or config) would fail every trial the same way.
                return Err(CampaignError::Trial {
                    trial: n + 1,
                    index: i,
                    source: Box::new(e),
                });
            }
        }
    }
    let summary = CampaignSummary::from_trials(trials);
    report::write_campaign(&summary, &spec.dir)?;
    Ok(CampaignResult { summary, results })
}

/// "yes" / "no".
pub fn yes(b: bool) -> &'static str {
    if b {
        "yes"
    } else {
        "no"
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashSet;

    #[test]
    fn fifty_trials_cover_every_pair_once() {
        let pairs: HashSet<_> = (0..50).map(trial_plan).collect();
        assert_eq!(pairs.len(), 50);
        for i in 0..10 {
            let (o, _) = trial_plan(i);
            assert_eq!(o, ObjectKind::ALL[i]);
        }
        // Ten consecutive trials use every motion twice.
        let motions: Vec<_> = (10..20).map(|i| trial_plan(i).1).collect();
        for m in MOTION_ORDER {
            assert_eq!(motions.iter().filter(|x| **x == m).count(), 2);
        }
        assert_eq!(trial_plan(0).1, MotionKind::Linear);
    }
}
