//! The lockstep clock inside the rig process: simulated time owned by the mock robot, and the
//! participants that must have their turn at given simulated times before it moves on.
//!
//! In lockstep the robot thread is the conductor. Each cycle it advances the arm by one send
//! period, then gives every participant that is due a *turn*, one after the other in the order
//! they joined, and waits for each to end it ([`Participant::done`], naming when it wants its
//! next turn). Participants of [`Phase::BeforeSend`] (the world loop, the vision stand-in) run
//! before the robot sends the cycle's datagram; those of [`Phase::AfterReply`] (the hub that
//! wakes the controller's and the planner's lockstep sides) after the controller has answered
//! it. Nothing here reads the wall clock except bounded waits that notice a stopped rig; so
//! every participant sees the same simulated times in the same order on every run, however
//! slowly the host runs.
//!
//! Waiting is on a condition variable (an event), never by sleeping and looking again.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use lbrgrasp_shared::lockstep::LOCKSTEP_EPOCH_NS;

/// When in a cycle a participant has its turn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// After the arm moved, before the cycle's datagram goes out.
    BeforeSend,
    /// After the controller answered the cycle's datagram.
    AfterReply,
}

#[derive(Debug)]
struct Member {
    id: u64,
    name: &'static str,
    phase: Phase,
    next_due_ns: u64,
}

#[derive(Debug, Default)]
struct Inner {
    members: Vec<Member>,
    next_id: u64,
    /// The member whose turn it is.
    turn: Option<u64>,
    /// Simulated time may start (every participant that must be there from the start is).
    open: bool,
    /// The rig is stopping: nobody waits any more.
    stopped: bool,
}

/// Simulated time and its participants (shared by the robot thread and the participants).
#[derive(Debug, Default)]
pub struct LockstepClock {
    /// Simulated ns since the robot started (the robot's `sim_time_ns`).
    now_ns: AtomicU64,
    inner: Mutex<Inner>,
    cv: Condvar,
}

/// How long a wait sleeps before it looks at the stop flag again (wall clock; only a stopping
/// rig is noticed this way, turns are handed over by notification).
const STOP_POLL: Duration = Duration::from_millis(100);

impl LockstepClock {
    /// A clock at simulated time 0, not yet open.
    pub fn new() -> Arc<Self> {
        Arc::new(Self::default())
    }

    fn lock(&self) -> MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Simulated ns since the robot started.
    pub fn now_ns(&self) -> u64 {
        self.now_ns.load(Ordering::Acquire)
    }

    /// Simulated time now in the lockstep time domain (`shared::lockstep`): the robot's FRI time
    /// stamp, the controller's clock and every monotonic stamp of a lockstep run.
    pub fn mono_ns(&self) -> u64 {
        LOCKSTEP_EPOCH_NS.saturating_add(self.now_ns())
    }

    /// Joins as a participant whose first turn is at simulated ns `first_due_ns` (since the robot
    /// started) or the first cycle after it. Joining during another participant's turn is
    /// deterministic: the newcomer's first turn is in a later cycle.
    pub fn join(
        self: &Arc<Self>,
        name: &'static str,
        phase: Phase,
        first_due_ns: u64,
    ) -> Participant {
        let mut g = self.lock();
        let id = g.next_id;
        g.next_id += 1;
        g.members.push(Member {
            id,
            name,
            phase,
            next_due_ns: first_due_ns,
        });
        Participant {
            clock: Arc::clone(self),
            id,
        }
    }

    /// Lets simulated time start.
    pub fn open(&self) {
        self.lock().open = true;
        self.cv.notify_all();
    }

    /// Stops the clock: every wait returns, no more turns are given.
    pub fn stop(&self) {
        self.lock().stopped = true;
        self.cv.notify_all();
    }

    /// Whether [`stop`](Self::stop) was called.
    pub fn is_stopped(&self) -> bool {
        self.lock().stopped
    }

    /// Names of the current participants, in turn order.
    pub fn participants(&self) -> Vec<&'static str> {
        self.lock().members.iter().map(|m| m.name).collect()
    }

    /// Conductor: waits until the clock is open; `false` if it was stopped first.
    pub(crate) fn wait_open(&self) -> bool {
        let mut g = self.lock();
        while !g.open && !g.stopped {
            g = self
                .cv
                .wait_timeout(g, STOP_POLL)
                .map_or_else(|e| e.into_inner().0, |r| r.0);
        }
        !g.stopped
    }

    /// Conductor: sets simulated time.
    pub(crate) fn set_now(&self, ns: u64) {
        self.now_ns.store(ns, Ordering::Release);
    }

    /// Conductor: gives every member of `phase` that is due at `now_ns` its turn, in joining
    /// order, each after the previous one has ended its turn (or left). Returns early only when
    /// the clock is stopped.
    pub(crate) fn run_phase(&self, phase: Phase, now_ns: u64) {
        let due: Vec<u64> = self
            .lock()
            .members
            .iter()
            .filter(|m| m.phase == phase && m.next_due_ns <= now_ns)
            .map(|m| m.id)
            .collect();
        for id in due {
            let mut g = self.lock();
            if g.stopped {
                return;
            }
            if !g.members.iter().any(|m| m.id == id) {
                continue;
            }
            g.turn = Some(id);
            self.cv.notify_all();
            while g.turn == Some(id) && !g.stopped {
                g = self
                    .cv
                    .wait_timeout(g, STOP_POLL)
                    .map_or_else(|e| e.into_inner().0, |r| r.0);
            }
        }
    }
}

/// Where the rig reads "now" in the lockstep time domain's units (ns of host CLOCK_MONOTONIC in
/// real time, [`LockstepClock::mono_ns`] in lockstep).
#[derive(Clone, Debug, Default)]
pub enum TimeSource {
    /// CLOCK_MONOTONIC of this host (real time).
    #[default]
    Host,
    /// Simulated time of a lockstep run.
    Lockstep(Arc<LockstepClock>),
}

impl TimeSource {
    /// Now, in ns.
    pub fn now_ns(&self) -> u64 {
        match self {
            Self::Host => lbrgrasp_shared::time::MonoNs::now().as_nanos(),
            Self::Lockstep(c) => c.mono_ns(),
        }
    }

    /// The lockstep clock, if any.
    pub fn lockstep(&self) -> Option<&Arc<LockstepClock>> {
        match self {
            Self::Host => None,
            Self::Lockstep(c) => Some(c),
        }
    }
}

/// One participant's membership; leaving (drop) ends a turn in progress.
#[derive(Debug)]
pub struct Participant {
    clock: Arc<LockstepClock>,
    id: u64,
}

impl Participant {
    /// Blocks until this participant's turn; the simulated ns since the robot started, or `None`
    /// once the clock is stopped.
    pub fn wait_turn(&self) -> Option<u64> {
        let mut g = self.clock.lock();
        loop {
            if g.stopped {
                return None;
            }
            if g.turn == Some(self.id) {
                return Some(self.clock.now_ns());
            }
            g = self
                .clock
                .cv
                .wait_timeout(g, STOP_POLL)
                .map_or_else(|e| e.into_inner().0, |r| r.0);
        }
    }

    /// Ends the turn; the next one is at `next_due_ns` (simulated ns since the robot started) or
    /// the first cycle after it.
    pub fn done(&self, next_due_ns: u64) {
        let mut g = self.clock.lock();
        if let Some(m) = g.members.iter_mut().find(|m| m.id == self.id) {
            m.next_due_ns = next_due_ns;
        }
        if g.turn == Some(self.id) {
            g.turn = None;
        }
        drop(g);
        self.clock.cv.notify_all();
    }

    /// The clock this participant belongs to.
    pub fn clock(&self) -> &Arc<LockstepClock> {
        &self.clock
    }
}

impl Drop for Participant {
    fn drop(&mut self) {
        let mut g = self.clock.lock();
        g.members.retain(|m| m.id != self.id);
        if g.turn == Some(self.id) {
            g.turn = None;
        }
        drop(g);
        self.clock.cv.notify_all();
    }
}

/// The period of a rig loop (world loop, vision stand-in): by the wall clock in real time, as a
/// participant's turns in lockstep.
#[derive(Debug)]
pub enum Pacer {
    /// Absolute deadlines `start + k·period` on the host clock (a late loop skips, never bursts).
    Wall {
        /// Period.
        period: Duration,
        /// Next deadline.
        next: Instant,
    },
    /// A turn every `period` of simulated time.
    Lockstep {
        /// The membership.
        member: Participant,
        /// Period in ns.
        period_ns: u64,
        /// Simulated ns of the current turn.
        turn_ns: u64,
    },
}

impl Pacer {
    /// By the wall clock; the first pass starts at once.
    pub fn wall(period: Duration) -> Self {
        Self::Wall {
            period,
            next: Instant::now(),
        }
    }

    /// As turns of `member` every `period` of simulated time.
    pub fn lockstep(member: Participant, period: Duration) -> Self {
        Self::Lockstep {
            member,
            period_ns: period.as_nanos() as u64,
            turn_ns: 0,
        }
    }

    /// Starts the next pass (lockstep: waits for the turn); `false` once the clock stopped.
    pub fn begin(&mut self) -> bool {
        match self {
            Self::Wall { .. } => true,
            Self::Lockstep {
                member, turn_ns, ..
            } => match member.wait_turn() {
                Some(t) => {
                    *turn_ns = t;
                    true
                }
                None => false,
            },
        }
    }

    /// Ends the pass: sleeps to the next deadline, or ends the turn.
    pub fn end(&mut self) {
        match self {
            Self::Wall { period, next } => {
                *next += *period;
                let now = Instant::now();
                if *next > now {
                    std::thread::sleep(*next - now);
                } else {
                    *next = now;
                }
            }
            Self::Lockstep {
                member,
                period_ns,
                turn_ns,
            } => member.done(turn_ns.saturating_add(*period_ns)),
        }
    }

    /// Whether this pacer follows simulated time.
    pub fn is_lockstep(&self) -> bool {
        matches!(self, Self::Lockstep { .. })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A conductor on a thread, running `cycles` cycles of 1 ms.
    fn conduct(clock: &Arc<LockstepClock>, cycles: u64) -> std::thread::JoinHandle<()> {
        let c = Arc::clone(clock);
        std::thread::spawn(move || {
            assert!(c.wait_open());
            for k in 1..=cycles {
                c.set_now(k * 1_000_000);
                c.run_phase(Phase::BeforeSend, k * 1_000_000);
                c.run_phase(Phase::AfterReply, k * 1_000_000);
            }
            c.stop();
        })
    }

    #[test]
    fn turns_come_in_order_at_the_asked_times() {
        let clock = LockstepClock::new();
        let log = Arc::new(Mutex::new(Vec::new()));
        let mut threads = Vec::new();
        for (name, phase, period) in [
            ("after", Phase::AfterReply, 2_000_000),
            ("before", Phase::BeforeSend, 3_000_000),
        ] {
            let p = clock.join(name, phase, 0);
            let log = Arc::clone(&log);
            threads.push(std::thread::spawn(move || {
                while let Some(t) = p.wait_turn() {
                    // Slow participants do not change what happens when.
                    std::thread::sleep(Duration::from_micros(200));
                    log.lock().unwrap().push((t / 1_000_000, name));
                    p.done(t + period);
                }
            }));
        }
        clock.open();
        conduct(&clock, 9).join().unwrap();
        for t in threads {
            t.join().unwrap();
        }
        let got = log.lock().unwrap().clone();
        assert_eq!(
            got,
            vec![
                (1, "before"),
                (1, "after"),
                (3, "after"),
                (4, "before"),
                (5, "after"),
                (7, "before"),
                (7, "after"),
                (9, "after"),
            ]
        );
    }

    #[test]
    fn leaving_ends_a_turn_and_stop_releases_everyone() {
        let clock = LockstepClock::new();
        let p = clock.join("leaver", Phase::BeforeSend, 0);
        let c = Arc::clone(&clock);
        let waiter = std::thread::spawn(move || {
            let t = p.wait_turn();
            drop(p); // leaves in its turn without `done`
            t
        });
        clock.open();
        let conductor = conduct(&clock, 3);
        assert_eq!(waiter.join().unwrap(), Some(1_000_000));
        conductor.join().unwrap();
        assert!(c.participants().is_empty());
        let late = clock.join("late", Phase::BeforeSend, 0);
        assert_eq!(late.wait_turn(), None);
    }
}
