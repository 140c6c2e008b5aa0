//! The seven one-joint solves of a step on the calling thread plus one persistent worker thread
//! (mp-trajopt.md §6: the problem separates per joint).
//!
//! No thread is spawned per step: the worker is started once with the planner and sleeps on a
//! condition variable between steps. Both threads claim joints one at a time from a shared list
//! ordered longest-first by each joint's last iteration count, so the work balances itself (4 + 3
//! joints for equal joints, better when one joint needs more iterations) and a worker that is
//! slow to be scheduled on a loaded machine simply gets fewer joints. The caller always works
//! too, so a step never waits for the worker to start.
//!
//! Guarantees: every solver is used by one thread at a time (its mutex); a claimed job is always
//! reported, and if the worker thread has died the caller reports its unfinished joints as
//! errors instead of waiting, and solves every joint itself from then on. Nothing here panics on
//! a poisoned lock (the data behind every lock is valid between statements).

use super::problem::{fill_rhs, joint_values, JointData, SetupError, StructuredSolver};
use super::Outcome;
use lbrgrasp_shared::model::DOF;
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::Duration;

/// One joint's solution: outcome, `(q, q̇, q̈, u)` per sample, interior-point iterations.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct JointResult {
    pub outcome: Outcome,
    pub rows: Vec<[f64; 4]>,
    pub iterations: u32,
}

/// A solver and its per-step data buffers (allocated once, reused every step).
struct Slot {
    solver: StructuredSolver,
    q: Vec<f64>,
    b: Vec<f64>,
    result: Option<Result<JointResult, SetupError>>,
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
    shutdown: bool,
}

struct Shared {
    /// `slots[n − 2][j]`: the solver of horizon n for joint j.
    slots: Vec<Vec<Mutex<Slot>>>,
    control: Mutex<Control>,
    /// The worker waits here for a new generation.
    wake: Condvar,
    /// The caller waits here for `finished == count`.
    done: Condvar,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

impl Shared {
    /// Claims and solves joints of `generation` until none is left.
    fn work(&self, generation: u64) {
        loop {
            let (n, j) = {
                let mut c = lock(&self.control);
                if c.generation != generation || c.next >= c.count {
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
                let Slot {
                    solver,
                    q,
                    b,
                    result,
                } = &mut *slot;
                *result = Some(solver.update_rhs_and_solve(q, b).map(|st| JointResult {
                    outcome: Outcome::of(st),
                    rows: joint_values(solver.structure, &solver.solver.solution.x, 0),
                    iterations: solver.solver.solution.iterations,
                }));
            }
            let mut c = lock(&self.control);
            if c.generation == generation {
                c.finished += 1;
                if c.finished >= c.count {
                    self.done.notify_all();
                }
            }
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
        shared.work(generation);
    }
}

/// The per-joint solvers of every horizon and the worker thread.
pub(crate) struct JointPool {
    shared: Arc<Shared>,
    worker: Option<JoinHandle<()>>,
    /// Iterations of each joint's last solve (longest-first ordering).
    last_iterations: [u32; DOF],
}

impl JointPool {
    /// Takes `solvers[n − 2][j]` and starts the worker if `threads > 1`.
    pub fn new(
        solvers: Vec<Vec<StructuredSolver>>,
        threads: usize,
    ) -> Result<JointPool, SetupError> {
        let slots = solvers
            .into_iter()
            .map(|row| {
                row.into_iter()
                    .map(|solver| {
                        Mutex::new(Slot {
                            solver,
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
                shutdown: false,
            }),
            wake: Condvar::new(),
            done: Condvar::new(),
        });
        let worker = if threads > 1 {
            let s = Arc::clone(&shared);
            Some(
                std::thread::Builder::new()
                    .name("mpc-joint-solver".into())
                    .spawn(move || worker_main(s))
                    .map_err(|e| SetupError::Thread(e.to_string()))?,
            )
        } else {
            None
        };
        Ok(JointPool {
            shared,
            worker,
            last_iterations: [0; DOF],
        })
    }

    fn worker_alive(&self) -> bool {
        self.worker.as_ref().is_some_and(|w| !w.is_finished())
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
        let row = n
            .checked_sub(2)
            .and_then(|i| self.shared.slots.get(i))
            .ok_or(SetupError::HorizonOutOfRange)?;
        let mut order = [0; DOF];
        let mut count = 0;
        for (j, (m, d)) in row.iter().zip(data).enumerate() {
            if !solve.get(j).copied().unwrap_or(false) {
                continue;
            }
            let mut slot = lock(m);
            let Slot {
                solver,
                q,
                b,
                result,
            } = &mut *slot;
            fill_rhs(solver.structure, std::slice::from_ref(d), h, gamma, q, b);
            *result = None;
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
        let generation = {
            let mut c = lock(&self.shared.control);
            c.generation = c.generation.wrapping_add(1);
            c.n = n;
            c.order = order;
            c.count = count;
            c.next = 0;
            c.finished = 0;
            c.generation
        };
        let alive = self.worker_alive();
        if alive && count > 1 {
            self.shared.wake.notify_one();
        }
        self.shared.work(generation);
        {
            let mut c = lock(&self.shared.control);
            while c.finished < c.count {
                if !self.worker_alive() {
                    // The worker died holding a claimed joint: report it below as missing.
                    break;
                }
                c = self
                    .shared
                    .done
                    .wait_timeout(c, Duration::from_millis(5))
                    .map(|(g, _)| g)
                    .unwrap_or_else(|e| e.into_inner().0);
            }
        }
        let mut out: [Option<Result<JointResult, SetupError>>; DOF] = Default::default();
        for (j, (o, m)) in out.iter_mut().zip(row).enumerate() {
            if !solve.get(j).copied().unwrap_or(false) {
                continue;
            }
            let r = lock(m)
                .result
                .take()
                .unwrap_or(Err(SetupError::ThreadStopped));
            if let (Ok(jr), Some(it)) = (&r, self.last_iterations.get_mut(j)) {
                *it = jr.iterations;
            }
            *o = Some(r);
        }
        Ok(out)
    }
}

impl Drop for JointPool {
    fn drop(&mut self) {
        lock(&self.shared.control).shutdown = true;
        self.shared.wake.notify_all();
        if let Some(w) = self.worker.take() {
            // A worker that panicked has nothing left to clean up.
            let _ = w.join();
        }
    }
}
