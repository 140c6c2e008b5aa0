//! What-if previews: the plans of the next steps from the current state, without changing it.

use super::*;

/// Result of [`Planner::preview`]: the receding-horizon loop run offline under ideal tracking.
#[derive(Clone, Debug, PartialEq)]
pub struct Preview {
    /// Whether a plan started at rest inside the goal box within the step limit.
    pub reached: bool,
    /// Time in s from the first plan's start to the start of the first plan at the goal.
    pub duration_s: f64,
    /// Every successful plan's segment, in order (consecutive ones splice at `t0 + h`).
    pub segments: Vec<Segment>,
    /// Per step: its report or the error (a failed step keeps the previous plan running).
    pub steps: Vec<Result<StepReport, MpcError>>,
}

impl Preview {
    /// The executed reference at time `t_ns` (ns): the latest segment that has started.
    pub fn eval(&self, t_ns: u64) -> Option<lbrgrasp_shared::traj::Reference> {
        let seg = self
            .segments
            .iter()
            .rev()
            .find(|s| s.t0_ns <= t_ns)
            .or(self.segments.first())?;
        Some(seg.eval(t_ns))
    }
}

impl Planner {
    /// Runs `step` until a plan starts at rest in the goal box or `max_steps` steps have run,
    /// assuming ideal tracking (each plan starts where the previous one is after h).
    pub fn preview(&mut self, max_steps: usize) -> Preview {
        let t_start = self.next_t0_ns;
        let mut out = Preview {
            reached: false,
            duration_s: 0.0,
            segments: Vec::new(),
            steps: Vec::new(),
        };
        for _ in 0..max_steps {
            let r = self.step();
            let done = matches!(r, Ok(rep) if rep.at_goal);
            if r.is_ok() {
                out.segments.push(self.plan.segment);
            }
            out.steps.push(r);
            if done {
                out.reached = true;
                out.duration_s = self.plan.segment.t0_ns.saturating_sub(t_start) as f64 / 1e9;
                break;
            }
        }
        if !out.reached {
            out.duration_s = self.next_t0_ns.saturating_sub(t_start) as f64 / 1e9;
        }
        out
    }
}
