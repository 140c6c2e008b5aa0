//! The fault campaign (`lbr-hil faults`): each scenario is one rig trial
//! ([`crate::rig::run_trial_with`]) with the real `lbr-controller` and `lbr-planner` processes,
//! real UDP and real iceoryx2, its own IPC prefix and ports, and a [`TrialHook`] that injects the
//! fault and records what follows. The config-errors scenario runs the binaries alone.
//!
//! "Survived" is decided from measured figures only ([`judge`]):
//! - no safety stop of the mock robot;
//! - commanded torque within the controller's `supervisor.torque_limit` and its rate within
//!   `supervisor.torque_rate_limit`, both measured at the robot from the received commands
//!   ([`crate::rig::TorqueFigures`]);
//! - no FRI session loss unless the scenario is about it (then the loss must happen for the
//!   documented reason);
//! - the motion completes (grasped and placed) or the arm ends at rest (every |q̇| below
//!   [`REST_QD`]) with the reason reported;
//! - every process still responsive (it stopped on SIGTERM within the grace period) or
//!   restarted, unless the scenario killed it;
//! - the report written (atomically: no temporary file left in the report folder).
//!
//! Each scenario adds its own checks (listed in its `expected` text).
//!
//! Scenarios must not depend on the grasp succeeding: a planner Failed(reason) with the arm at
//! rest is a survived fault.

mod harness;
pub mod scenarios;

use serde_json::{json, Value};

pub use self::harness::{
    counts, judge, not_run, qd_max, run_hooked, spec, Base, Expect, FaultOptions, Hook, Limits,
    LimitsError, RunFn, Scenario, ScenarioResult, MOVING_QD, REST_QD,
};
pub use self::scenarios::{config_errors, datagrams};

/// All scenarios, in the order the campaign runs them.
pub fn scenarios() -> Vec<Scenario> {
    scenarios::all()
}

/// A scenario name that the campaign does not know, or that cannot run on the chosen clock.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown scenario \"{name}\" (known: {known})")]
pub struct UnknownScenario {
    /// The name given.
    pub name: String,
    /// The known names, comma-separated.
    pub known: String,
}

/// The scenarios that run in lockstep: the ones whose verdict is about the software's answer to
/// a fault, not about timing. The link, stall, signal and garbage scenarios judge real-time
/// behaviour (quality windows, wall-clock stalls, a process that stops answering) and run on the
/// real-time clock only.
pub const LOCKSTEP_SCENARIOS: [&str; 4] =
    ["contact", "vision-faults", "bad-segments", "bad-commands"];

/// Runs the scenarios named in `only` (all when empty), in campaign order.
pub fn run_campaign(
    opts: &FaultOptions,
    only: &[String],
    progress: &mut dyn FnMut(&str),
) -> Result<Vec<ScenarioResult>, UnknownScenario> {
    let mut all = scenarios();
    if opts.clock == crate::rig::Clock::Lockstep {
        all.retain(|s| LOCKSTEP_SCENARIOS.contains(&s.name));
    }
    let known: Vec<&str> = all.iter().map(|s| s.name).collect();
    if let Some(bad) = only.iter().find(|n| !known.contains(&n.as_str())) {
        return Err(UnknownScenario {
            name: bad.clone(),
            known: known.join(", "),
        });
    }
    let mut out = Vec::new();
    for s in all
        .iter()
        .filter(|s| only.is_empty() || only.iter().any(|n| n == s.name))
    {
        progress(&format!("=== scenario {} (item {}) ===", s.name, s.item));
        let mut r = (s.run)(opts, progress);
        r.figures.insert("item".into(), json!(s.item));
        progress(&format!(
            "=== {}: {} — {}",
            s.name,
            if r.survived {
                "SURVIVED"
            } else {
                "NOT SURVIVED"
            },
            r.detail
        ));
        out.push(r);
    }
    Ok(out)
}

/// `{"scenarios":[…]}`.
pub fn to_json(results: &[ScenarioResult]) -> Value {
    json!({ "scenarios": results })
}
