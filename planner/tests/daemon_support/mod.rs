//! Shared fixtures of the daemon tests: a trajectory optimiser with snapshot/restore.

use lbrgrasp_planner::daemon::{Optimizer, RobotTime, StepOut};
use lbrgrasp_shared::model::{JointVector, DOF};
use lbrgrasp_shared::traj::{Sample, Segment};

/// Why a test double refuses.
#[derive(Debug, thiserror::Error)]
pub enum FakeError {
    /// A failure the test asked for (`fail_next`).
    #[error("injected failure (MaxTime)")]
    Injected,
    /// The double's own plan is not a valid segment.
    #[error("segment: {0:?}")]
    Segment(lbrgrasp_shared::traj::SegmentError),
}

/// Sample spacing of [`TestOptimizer`] in ns (0.1 s, the seed's h).
pub const H_NS: u64 = 100_000_000;
/// Start configuration of the stub robot (rad): elbow up, flange pointing down.
pub const Q0: [f64; DOF] = [0.0, 0.5, 0.0, -1.4, 0.0, 1.2, 0.0];

/// Jerk feedback law `u = −p³ e − 3p² q̇ − 3p q̈` on the FOH model, with snapshot/restore.
#[derive(Clone)]
#[allow(dead_code)]
pub struct TestOptimizer {
    plan: Segment,
    next_t0: u64,
    goal: JointVector,
    /// Steps still to fail (shared by every snapshot, so a restore does not undo it).
    pub fail_next: std::sync::Arc<std::sync::atomic::AtomicU32>,
    /// Wall time in ms each step sleeps (a slow solve), shared like `fail_next`.
    pub step_sleep_ms: std::sync::Arc<std::sync::atomic::AtomicU64>,
}

impl TestOptimizer {
    /// At rest at [`Q0`].
    pub fn new() -> Self {
        Self {
            plan: Segment::hold(1, 0, Q0),
            next_t0: 0,
            goal: JointVector::from(Q0),
            fail_next: Default::default(),
            step_sleep_ms: Default::default(),
        }
    }
}

impl Optimizer for TestOptimizer {
    type Error = FakeError;
    type Snapshot = TestOptimizer;
    fn h_ns(&self) -> u64 {
        H_NS
    }
    fn reset(&mut self, q: &JointVector, t0: RobotTime) -> Result<(), FakeError> {
        let mut rest = Sample::default();
        rest.q.copy_from_slice(q.as_slice());
        self.plan = Segment::from_samples(1, t0.as_nanos() - H_NS, H_NS, &[rest, rest])
            .map_err(FakeError::Segment)?;
        self.next_t0 = t0.as_nanos();
        self.goal = *q;
        Ok(())
    }
    fn set_targets(
        &mut self,
        _w: Option<&JointVector>,
        g: &JointVector,
        _m: Option<&lbrgrasp_planner::mpc::TargetMotion>,
    ) -> Result<(), FakeError> {
        self.goal = *g;
        Ok(())
    }
    fn next_t0(&self) -> RobotTime {
        RobotTime::from_nanos(self.next_t0)
    }
    fn rebase(&mut self, t0: RobotTime) -> Result<(), FakeError> {
        self.next_t0 = t0.as_nanos();
        Ok(())
    }
    fn snapshot(&self) -> Option<Self> {
        Some(self.clone())
    }
    fn restore(&mut self, s: &Self) {
        *self = s.clone();
    }
    fn step(&mut self) -> Result<StepOut, FakeError> {
        use std::sync::atomic::Ordering;
        if self
            .fail_next
            .fetch_update(Ordering::Relaxed, Ordering::Relaxed, |n| n.checked_sub(1))
            .is_ok()
        {
            return Err(FakeError::Injected);
        }
        let t = std::time::Instant::now();
        std::thread::sleep(std::time::Duration::from_millis(
            self.step_sleep_ms.load(Ordering::Relaxed),
        ));
        let x0 = self.plan.eval(self.next_t0);
        let p = 3.0_f64;
        let mut jerks = vec![x0.jerk];
        let mut x = x0;
        for _ in 1..20 {
            let mut u = [0.0; DOF];
            for (j, uj) in u.iter_mut().enumerate() {
                let e = x.q[j] - self.goal[j];
                *uj = (-(p.powi(3) * e + 3.0 * p * p * x.qd[j] + 3.0 * p * x.qdd[j]))
                    .clamp(-50.0, 50.0);
            }
            let seg =
                Segment::integrate(0, 0, H_NS, &x, &[x.jerk, u]).map_err(FakeError::Segment)?;
            x = seg.samples[1];
            jerks.push(u);
        }
        let seg =
            Segment::integrate(0, self.next_t0, H_NS, &x0, &jerks).map_err(FakeError::Segment)?;
        self.plan = seg;
        self.next_t0 += H_NS;
        Ok(StepOut {
            segment: seg,
            solve_time_s: t.elapsed().as_secs_f64(),
            n: 20,
            n_s: None,
        })
    }
    fn next_q(&self) -> JointVector {
        JointVector::from(self.plan.eval(self.next_t0).q)
    }
    fn plan_end(&self) -> RobotTime {
        RobotTime::from_nanos(self.plan.end_ns())
    }
}
