//! The seven one-joint solves of a step on the calling thread plus `threads − 1` persistent
//! worker threads (mp-trajopt.md §6: the problem separates per joint).
//!
//! No thread is spawned per step: the workers are started once with the planner and sleep on a
//! condition variable between steps. All threads claim joints one at a time from a shared list
//! ordered longest-first by each joint's last iteration count, so the work balances itself and
//! a worker that is slow to be scheduled on a loaded machine simply gets fewer joints. The
//! caller always works too, so a step never waits for a worker to start. More than one thread
//! per joint has nothing to do, so at most `DOF − 1` workers are started
//! ([`Params::threads`](super::Params::threads) is validated to `1..=DOF`). Which thread solves
//! a joint does not change its result (every joint has its own solvers and data), so the plans
//! do not depend on the thread count.
//!
//! Each joint is solved by the banded interior-point solver (module `ipm`) when selected
//! ([`JointSolver::Banded`](super::JointSolver)), and by Clarabel when that does not report
//! `Solved` (counted as a fallback) or when Clarabel is selected.
//!
//! Guarantees: every solver is used by one thread at a time (its mutex); a claimed job is always
//! reported, and if a worker thread has died the caller reports its unfinished joints as
//! errors instead of waiting, and solves every joint itself from then on. The hand-off has a
//! deadline: once the caller has solved what it could claim, it waits at most the hand-off
//! timeout for the workers' joints in flight, and a joint not reported by then is
//! [`SetupError::HandoffTimeout`] (the step fails with a typed error; the worker finishes that
//! solve on its own and the next step waits for its solver, again no longer than the timeout).
//! Nothing here panics on a poisoned lock (the data behind every lock is valid between
//! statements).

use super::ipm::{BandedSolver, BandedStatus};
use super::problem::{
    fill_rhs, joint_values, JointData, SetupError, SolverSettings, StructuredSolver,
};
use super::Outcome;
use lbrgrasp_shared::model::DOF;
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError, TryLockError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Longest single wait on the condition variable: the caller re-checks the worker's liveness and
/// the deadline at least this often.
const POLL: Duration = Duration::from_millis(5);

/// One joint's solution: outcome, `(q, q̇, q̈, u)` per sample, interior-point iterations.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct JointResult {
    pub outcome: Outcome,
    pub rows: Vec<[f64; 4]>,
    pub iterations: u32,
    /// The banded solver was asked first and did not report `Solved`; this is Clarabel's.
    pub fallback: bool,
}

/// A joint's solvers and its per-step data buffers (allocated once, reused every step): the
/// banded solver (module `ipm`, if selected and the structure allows it) and Clarabel, the
/// reference and fallback.
struct Slot {
    solver: StructuredSolver,
    banded: Option<BandedSolver>,
    /// Whether this step's data was loaded into `banded`.
    loaded: bool,
    /// This step's data, for Clarabel's `q`, `b` (written only when Clarabel solves).
    data: Option<JointData>,
    h: f64,
    gamma: f64,
    q: Vec<f64>,
    b: Vec<f64>,
    result: Option<Result<JointResult, SetupError>>,
}

/// `dst ← src` reusing `dst`'s allocations.
fn copy_joint(dst: &mut Option<JointData>, src: &JointData) {
    let Some(d) = dst else {
        *dst = Some(src.clone());
        return;
    };
    d.x0 = src.x0;
    d.u0 = src.u0;
    d.q_box = src.q_box;
    d.v_max = src.v_max;
    d.a_max = src.a_max;
    d.j_max = src.j_max;
    for (v, s) in [
        (&mut d.q_lo, &src.q_lo),
        (&mut d.q_hi, &src.q_hi),
        (&mut d.target, &src.target),
        (&mut d.weight, &src.weight),
    ] {
        v.clear();
        v.extend_from_slice(s);
    }
}

impl Slot {
    /// Solves this step's data: the banded solver first, Clarabel if it does not report
    /// `Solved`.
    fn solve(&mut self, settings: &SolverSettings) -> Result<JointResult, SetupError> {
        let mut fallback = false;
        if let (Some(b), true) = (self.banded.as_mut(), self.loaded) {
            if b.solve(settings) == BandedStatus::Solved {
                return Ok(JointResult {
                    outcome: Outcome::Solved,
                    rows: b.rows(),
                    iterations: b.iterations(),
                    fallback: false,
                });
            }
            fallback = true;
        }
        let Slot {
            solver,
            data,
            h,
            gamma,
            q,
            b,
            ..
        } = self;
        if let Some(d) = data {
            fill_rhs(solver.structure, std::slice::from_ref(d), *h, *gamma, q, b);
        }
        solver.update_rhs_and_solve(q, b).map(|st| JointResult {
            outcome: Outcome::of(st),
            rows: joint_values(solver.structure, &solver.solver.solution.x, 0),
            iterations: solver.solver.solution.iterations,
            fallback,
        })
    }
}

/// The job of the current step, guarded by one mutex.
struct Control {
    generation: u64,
    /// Horizon N of this step's joints.
    n: usize,
    /// Joints to solve, longest expected first; `order[..count]` is used.
    order: [usize; DOF],
    count: usize,
    /// Next entry of `order` to claim.
    next: usize,
    /// Entries whose result has been written.
    finished: usize,
    /// Whether the worker threads claim joints (cleared for good once one has died).
    workers: bool,
    shutdown: bool,
}

struct Shared {
    /// `slots[n − 2][j]`: the solver of horizon n for joint j.
    slots: Vec<Vec<Mutex<Slot>>>,
    control: Mutex<Control>,
    /// The worker waits here for a new generation.
    wake: Condvar,
    /// The caller waits here for `finished == count`, or for a busy solver to be released.
    done: Condvar,
    settings: SolverSettings,
}

/// `now + timeout`, or `None` for no deadline (an infinite or unrepresentable timeout).
fn deadline_after(timeout: Option<Duration>) -> Option<Instant> {
    timeout.and_then(|t| Instant::now().checked_add(t))
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

impl Shared {
    /// Claims and solves joints of `generation` until none is left (`worker`: called by a
    /// worker thread, which stops claiming once the workers are switched off).
    fn work(&self, generation: u64, worker: bool) {
        loop {
            let (n, j) = {
                let mut c = lock(&self.control);
                if c.generation != generation || c.next >= c.count || (worker && !c.workers) {
                    return;
                }
                let j = c.order.get(c.next).copied().unwrap_or(0);
                c.next += 1;
                (c.n, j)
            };
            if let Some(m) = n
                .checked_sub(2)
                .and_then(|i| self.slots.get(i))
                .and_then(|row| row.get(j))
            {
                let mut slot = lock(m);
                if lock(&self.control).generation != generation {
                    // The caller gave up on this step (hand-off timeout): its data is gone.
                    drop(slot);
                    self.done.notify_all();
                    return;
                }
                let r = slot.solve(&self.settings);
                slot.result = Some(r);
            }
            let mut c = lock(&self.control);
            if c.generation == generation {
                c.finished += 1;
            }
            // Also wakes a caller waiting for this solver after a hand-off timeout.
            self.done.notify_all();
        }
    }

    /// Locks a solver slot, waiting for the worker to release it until `deadline`; `None` if it
    /// is still busy then.
    fn lock_by<'a>(
        &'a self,
        m: &'a Mutex<Slot>,
        deadline: Option<Instant>,
    ) -> Option<MutexGuard<'a, Slot>> {
        let mut c = lock(&self.control);
        loop {
            match m.try_lock() {
                Ok(g) => return Some(g),
                Err(TryLockError::Poisoned(e)) => return Some(e.into_inner()),
                Err(TryLockError::WouldBlock) => {}
            }
            let wait = match deadline {
                Some(d) => match d.checked_duration_since(Instant::now()) {
                    Some(left) if !left.is_zero() => left.min(POLL),
                    _ => return None,
                },
                None => POLL,
            };
            c = self
                .done
                .wait_timeout(c, wait)
                .map(|(g, _)| g)
                .unwrap_or_else(|e| e.into_inner().0);
        }
    }
}

fn worker_main(shared: Arc<Shared>) {
    let mut seen = 0;
    loop {
        let generation = {
            let mut c = lock(&shared.control);
            while c.generation == seen && !c.shutdown {
                c = shared.wake.wait(c).unwrap_or_else(PoisonError::into_inner);
            }
            if c.shutdown {
                return;
            }
            c.generation
        };
        seen = generation;
        shared.work(generation, true);
    }
}

/// The per-joint solvers of every horizon and the worker threads.
pub(crate) struct JointPool {
    shared: Arc<Shared>,
    workers: Vec<JoinHandle<()>>,
    /// A worker thread has died: the caller solves every joint from then on.
    degraded: bool,
    /// Iterations of each joint's last solve (longest-first ordering).
    last_iterations: [u32; DOF],
    /// Hand-off deadline after the caller's own work; `None` = none.
    timeout: Option<Duration>,
}

/// A joint's solvers: Clarabel and, if selected, the banded solver.
pub(crate) type JointSolvers = (StructuredSolver, Option<BandedSolver>);

impl JointPool {
    /// Takes `solvers[n − 2][j]` and starts `threads − 1` workers (at most one per joint besides
    /// the caller); `timeout_s` is the hand-off deadline in s (`f64::INFINITY`: none); the
    /// banded solves use `settings`.
    pub fn new(
        solvers: Vec<Vec<JointSolvers>>,
        threads: usize,
        timeout_s: f64,
        settings: SolverSettings,
    ) -> Result<JointPool, SetupError> {
        let slots = solvers
            .into_iter()
            .map(|row| {
                row.into_iter()
                    .map(|(solver, banded)| {
                        Mutex::new(Slot {
                            solver,
                            banded,
                            loaded: false,
                            data: None,
                            h: 0.0,
                            gamma: 0.0,
                            q: Vec::new(),
                            b: Vec::new(),
                            result: None,
                        })
                    })
                    .collect()
            })
            .collect();
        let shared = Arc::new(Shared {
            slots,
            control: Mutex::new(Control {
                generation: 0,
                n: 2,
                order: [0; DOF],
                count: 0,
                next: 0,
                finished: 0,
                workers: true,
                shutdown: false,
            }),
            wake: Condvar::new(),
            done: Condvar::new(),
            settings,
        });
        let mut pool = JointPool {
            shared,
            workers: Vec::new(),
            degraded: false,
            last_iterations: [0; DOF],
            timeout: Duration::try_from_secs_f64(timeout_s).ok(),
        };
        for i in 1..threads.min(DOF) {
            let s = Arc::clone(&pool.shared);
            let w = std::thread::Builder::new()
                .name(format!("mpc-joint-solver-{i}"))
                .spawn(move || worker_main(s))
                .map_err(|e| SetupError::Thread(e.to_string()))?;
            pool.workers.push(w);
        }
        Ok(pool)
    }

    /// Whether the workers share this step's joints: there are some and none has died (once one
    /// has, the caller solves every joint from then on).
    fn workers_usable(&mut self) -> bool {
        if self.workers.iter().any(JoinHandle::is_finished) {
            self.degraded = true;
        }
        !self.degraded && !self.workers.is_empty()
    }

    /// Solves the joints `j` with `solve[j]` of horizon `n` on `data[j]`; entry `j` of the result
    /// is `None` for the joints not asked for.
    pub fn solve(
        &mut self,
        n: usize,
        data: &[JointData],
        solve: &[bool; DOF],
        h: f64,
        gamma: f64,
    ) -> Result<[Option<Result<JointResult, SetupError>>; DOF], SetupError> {
        let shared = Arc::clone(&self.shared);
        let row = n
            .checked_sub(2)
            .and_then(|i| shared.slots.get(i))
            .ok_or(SetupError::HorizonOutOfRange)?;
        let mut out: [Option<Result<JointResult, SetupError>>; DOF] = Default::default();
        let (order, count) = self.fill(row, data, solve, h, gamma, &mut out);
        let usable = self.workers_usable();
        let generation = {
            let mut c = lock(&shared.control);
            c.generation = c.generation.wrapping_add(1);
            c.n = n;
            c.order = order;
            c.count = count;
            c.next = 0;
            c.finished = 0;
            c.workers = usable;
            c.generation
        };
        if usable && count > 1 {
            shared.wake.notify_all();
        }
        shared.work(generation, false);
        let timed_out = self.wait_for_worker();
        for (j, (o, m)) in out.iter_mut().zip(row).enumerate() {
            if !solve.get(j).copied().unwrap_or(false) || o.is_some() {
                continue;
            }
            let taken = match m.try_lock() {
                Ok(mut g) => g.result.take(),
                Err(TryLockError::Poisoned(e)) => e.into_inner().result.take(),
                // Still being solved by the worker: only after a timeout.
                Err(TryLockError::WouldBlock) => Some(Err(SetupError::HandoffTimeout)),
            };
            let r = taken.unwrap_or(Err(if timed_out {
                SetupError::HandoffTimeout
            } else {
                SetupError::ThreadStopped
            }));
            if let (Ok(jr), Some(it)) = (&r, self.last_iterations.get_mut(j)) {
                *it = jr.iterations;
            }
            *o = Some(r);
        }
        Ok(out)
    }

    /// Writes this step's data into the solvers of the joints to solve and returns them, longest
    /// expected first, and how many. A solver the worker still holds from a timed-out step past
    /// the deadline gets [`SetupError::HandoffTimeout`] in `out` instead.
    fn fill(
        &self,
        row: &[Mutex<Slot>],
        data: &[JointData],
        solve: &[bool; DOF],
        h: f64,
        gamma: f64,
        out: &mut [Option<Result<JointResult, SetupError>>; DOF],
    ) -> ([usize; DOF], usize) {
        let deadline = deadline_after(self.timeout);
        let mut order = [0; DOF];
        let mut count = 0;
        for (j, ((m, d), o)) in row.iter().zip(data).zip(out.iter_mut()).enumerate() {
            if !solve.get(j).copied().unwrap_or(false) {
                continue;
            }
            let Some(mut slot) = self.shared.lock_by(m, deadline) else {
                *o = Some(Err(SetupError::HandoffTimeout));
                continue;
            };
            copy_joint(&mut slot.data, d);
            (slot.h, slot.gamma) = (h, gamma);
            slot.loaded = slot.banded.as_mut().is_some_and(|s| s.load(d, h, gamma));
            slot.result = None;
            if let Some(o) = order.get_mut(count) {
                *o = j;
                count += 1;
            }
        }
        // Longest expected first: the last claims are the short ones, which balances the tail.
        let last = self.last_iterations;
        if let Some(active) = order.get_mut(..count) {
            active.sort_by_key(|j| std::cmp::Reverse(last.get(*j).copied().unwrap_or(0)));
        }
        (order, count)
    }

    /// After the caller's own work: waits for the worker's joints until the hand-off deadline.
    /// Returns whether the deadline passed first; then the step is given up (a new generation
    /// with nothing to claim), so the worker drops a joint it has claimed but not started.
    fn wait_for_worker(&self) -> bool {
        let deadline = deadline_after(self.timeout);
        let mut c = lock(&self.shared.control);
        while c.finished < c.count {
            if self.workers.is_empty() || self.workers.iter().any(JoinHandle::is_finished) {
                // A worker died holding a claimed joint: reported as missing by the caller.
                return false;
            }
            let wait = match deadline {
                Some(d) => match d.checked_duration_since(Instant::now()) {
                    Some(left) if !left.is_zero() => left.min(POLL),
                    _ => {
                        c.generation = c.generation.wrapping_add(1);
                        c.count = 0;
                        c.next = 0;
                        c.finished = 0;
                        return true;
                    }
                },
                None => POLL,
            };
            c = self
                .shared
                .done
                .wait_timeout(c, wait)
                .map(|(g, _)| g)
                .unwrap_or_else(|e| e.into_inner().0);
        }
        false
    }
}

impl Drop for JointPool {
    fn drop(&mut self) {
        lock(&self.shared.control).shutdown = true;
        self.shared.wake.notify_all();
        for w in self.workers.drain(..) {
            // A worker that panicked has nothing left to clean up.
            let _ = w.join();
        }
    }
}
