//! The daemon loop in the test rig's lockstep clock (`lbr-planner run --lockstep ADDR`; never
//! on a real robot): the rig hands over simulated time in ticks
//! ([`lbrgrasp_shared::lockstep`]), and the loop does at each tick what [`run`](super::run) does
//! in one poll, with the tick's time as `now`.
//!
//! A tick that ran the optimiser takes `lockstep.solve_s` of simulated time: its outputs
//! (segment, statuses, queries, gripper command) are held and published at the first tick at
//! or after `now + solve_s`, and until then the daemon is busy: it answers ticks without looking
//! at its inputs, which wait in their subscriber queues. Any other tick publishes at once and
//! asks to be woken `lockstep.tick_s` later. The core counts `solve_s`, not the wall time, in
//! its lateness check ([`Core::set_simulated_solve_time`]), so a run depends on its inputs
//! alone, not on how fast the host solves.

use super::{Core, Optimizer, Outbox, Ports};
use crate::filter::MonoNs;
use crate::ipc::{Bus, IpcError};
use crate::task::Kinematics;
use lbrgrasp_shared::lockstep::{Done, Participant, ParticipantError, Role};
use std::net::SocketAddr;
use std::time::{Duration, Instant};

/// Wall-clock bound of one wait for a tick (the stop flag and signals are looked at between).
const TICK_WAIT: Duration = Duration::from_millis(100);
/// Wall-clock interval of the repeated hello until the first tick arrives.
const HELLO_EVERY: Duration = Duration::from_secs(1);

/// Why the lockstep loop stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum LockstepRunError {
    /// An iceoryx2 port failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The lockstep socket could not be set up (or the rig is not on loopback).
    #[error(transparent)]
    Participant(#[from] ParticipantError),
    /// Receiving a tick or answering one failed.
    #[error("lockstep socket: {0}")]
    Io(#[from] std::io::Error),
}

/// The loop's state between ticks: the ports, a solving tick's held outputs and the count of
/// segments published.
struct Stepper {
    ports: Ports,
    out: Outbox,
    /// Outputs of a solving tick and the simulated time from which they may go out.
    held: Option<(Outbox, MonoNs)>,
    /// Segments published so far (not counting a held one).
    published: u64,
    tick_ns: u64,
    solve_ns: u64,
}

impl Stepper {
    fn publish(&mut self, out: &mut Outbox) -> Result<(), IpcError> {
        let segment = out.segment.is_some();
        self.ports.publish(out)?;
        if segment {
            self.published += 1;
        }
        Ok(())
    }

    /// One tick at simulated time `now`; returns when to be woken next (ns, lockstep domain).
    fn on_tick<O: Optimizer, K: Kinematics>(
        &mut self,
        core: &mut Core<O, K>,
        now: MonoNs,
    ) -> Result<u64, IpcError> {
        if let Some((mut held, release)) = self.held.take() {
            if now < release {
                // Still solving: the inputs wait in their queues.
                self.held = Some((held, release));
                return Ok(release.0);
            }
            self.publish(&mut held)?;
        }
        let mut out = std::mem::take(&mut self.out);
        self.ports.drain(core, now, &mut out)?;
        let solves = core.counters().solves;
        core.tick(now, &mut out);
        let next = if core.counters().solves > solves {
            let release = MonoNs(now.0.saturating_add(self.solve_ns));
            self.held = Some((out, release));
            release.0
        } else {
            self.publish(&mut out)?;
            // Reuse the emptied outbox (its status buffer keeps its capacity).
            self.out = out;
            now.0.saturating_add(self.tick_ns)
        };
        Ok(next)
    }
}

/// Runs the daemon loop in the rig's lockstep clock at `rig` (a loopback address) until
/// `stop()` returns true or a termination signal arrives; says bye to the rig on the way out.
///
/// Sets [`Core::set_simulated_solve_time`] to the core's `lockstep.solve_s`; the loop period
/// is its `lockstep.tick_s`. Build the core's optimiser without a wall-clock time limit so
/// that results do not depend on the host.
pub fn run_lockstep<O: Optimizer, K: Kinematics>(
    bus: &Bus,
    core: &mut Core<O, K>,
    rig: SocketAddr,
    mut stop: impl FnMut(&Core<O, K>) -> bool,
) -> Result<(), LockstepRunError> {
    let ports = Ports::open(bus)?;
    let lockstep = core.config().lockstep;
    core.set_simulated_solve_time(lockstep.solve_ns());
    let mut part = Participant::connect(rig, Role::Planner)?;
    let mut stepper = Stepper {
        ports,
        out: Outbox::default(),
        held: None,
        published: 0,
        tick_ns: lockstep.tick_ns().max(1),
        solve_ns: lockstep.solve_ns(),
    };
    let result = serve(bus, core, &mut part, &mut stepper, &mut stop);
    // The rig stops waking a participant that left; a rig already gone does not matter.
    let _ = part.bye();
    result
}

/// Answers ticks until stopped or terminated.
fn serve<O: Optimizer, K: Kinematics>(
    bus: &Bus,
    core: &mut Core<O, K>,
    part: &mut Participant,
    stepper: &mut Stepper,
    stop: &mut impl FnMut(&Core<O, K>) -> bool,
) -> Result<(), LockstepRunError> {
    let mut ticked = false;
    let mut hello_at = Instant::now();
    while !stop(core) {
        match bus.wait(Duration::ZERO) {
            Ok(()) => {}
            Err(IpcError::Terminated) => return Ok(()),
            Err(e) => return Err(e.into()),
        }
        let Some(tick) = part.next_tick(TICK_WAIT)? else {
            if !ticked && hello_at.elapsed() >= HELLO_EVERY {
                // The rig may not have been listening yet: say hello again.
                part.hello()?;
                hello_at = Instant::now();
            }
            continue;
        };
        ticked = true;
        let next_wake_ns = stepper.on_tick(core, MonoNs(tick.now_ns))?;
        part.done(Done {
            seq: tick.seq,
            next_wake_ns,
            count: stepper.published,
        })?;
    }
    Ok(())
}
