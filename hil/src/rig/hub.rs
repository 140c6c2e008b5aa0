//! The rig's end of the lockstep clock protocol (`shared::lockstep`): one loopback UDP socket
//! that the controller and the planner say hello to, and a participant of the robot's
//! [`LockstepClock`] that wakes them in turn.
//!
//! Start: the hub waits (wall clock, [`HELLO_WAIT`]) until both have said hello, then opens
//! the clock: simulated time starts only when both are there, so the first datagram already
//! finds the controller listening. Then, in its turn after the controller answered the cycle's
//! datagram, whenever simulated time has reached the planner's next wake-up:
//! 1. the controller's lockstep side takes the segments waiting on `controller/segment` into its
//!    slot and publishes the state of this cycle;
//! 2. the planner runs its loop at this time and says when it wants to be woken next and how
//!    many segments it has published;
//! 3. if it published one, the controller takes it into its slot before the robot moves on, so
//!    a segment reaches the slot at the same simulated time on every run.
//!
//! Every wait is a blocking receive (an event) with a wall-clock bound ([`ANSWER_WAIT`]); a
//! participant that does not answer within it, or says bye, is no longer woken, and the stall is
//! counted ([`HubStats`]): such a run is not deterministic any more, and its report says so.

use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use lbrgrasp_shared::lockstep::{Done, Message, Role, Tick, LOCKSTEP_EPOCH_NS};

use crate::robot::lockstep::{LockstepClock, Participant, Phase};

/// Longest wait for both hellos after the children were started.
pub const HELLO_WAIT: Duration = Duration::from_secs(30);
/// Longest wait for one answer to a tick.
pub const ANSWER_WAIT: Duration = Duration::from_secs(10);

/// What the hub did.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct HubStats {
    /// Ticks answered by the controller.
    pub controller_ticks: u64,
    /// Ticks answered by the planner.
    pub planner_ticks: u64,
    /// Answers not received within [`ANSWER_WAIT`] (0 in a deterministic run).
    pub stalls: u64,
    /// Segments the planner published that the controller had not taken into its slot after
    /// the second wake-up (0 in a healthy run).
    pub segments_not_slotted: u64,
    /// Datagrams that were not lockstep messages of a participant.
    pub ignored: u64,
    /// Why the hub stopped early, if it did.
    pub error: Option<String>,
}

impl HubStats {
    /// The figures in words.
    pub fn text(&self) -> String {
        let mut s = format!(
            "{} controller and {} planner ticks, {} stalls, {} segments not slotted, {} foreign \
             datagrams",
            self.controller_ticks,
            self.planner_ticks,
            self.stalls,
            self.segments_not_slotted,
            self.ignored
        );
        if let Some(e) = &self.error {
            s.push_str(&format!("; stopped: {e}"));
        }
        s
    }
}

/// A running hub; [`Hub::stop`] ends it.
#[derive(Debug)]
pub struct Hub {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    stats: Arc<Mutex<HubStats>>,
    thread: Option<JoinHandle<()>>,
}

impl Hub {
    /// Binds the hub's socket on loopback and joins `clock` (its turns come after the
    /// controller's reply); the clock opens once both participants said hello.
    pub fn spawn(clock: &Arc<LockstepClock>) -> io::Result<Self> {
        let sock = UdpSocket::bind("127.0.0.1:0")?;
        let addr = sock.local_addr()?;
        let member = clock.join("hub", Phase::AfterReply, 0);
        let stop = Arc::new(AtomicBool::new(false));
        let stats = Arc::new(Mutex::new(HubStats::default()));
        let (s, st) = (Arc::clone(&stop), Arc::clone(&stats));
        let thread = std::thread::Builder::new()
            .name("lockstep-hub".into())
            .spawn(move || {
                let mut w = Wakers::new(sock, member, st);
                w.run(&s);
            })?;
        Ok(Self {
            addr,
            stop,
            stats,
            thread: Some(thread),
        })
    }

    /// The address the children get as `--lockstep`.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The figures so far.
    pub fn stats(&self) -> HubStats {
        self.stats.lock().map(|s| s.clone()).unwrap_or_default()
    }

    /// Stops waking the children (at the hub's next turn) and leaves the clock.
    pub fn stop(&mut self) -> HubStats {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        self.stats()
    }
}

impl Drop for Hub {
    fn drop(&mut self) {
        self.stop();
    }
}

/// One participant as the hub sees it.
#[derive(Debug, Default)]
struct Peer {
    addr: Option<SocketAddr>,
    seq: u64,
    /// Its count of the last answer.
    count: u64,
    /// Said bye or stalled: not woken any more.
    gone: bool,
}

/// The hub thread's state.
struct Wakers {
    sock: UdpSocket,
    member: Participant,
    stats: Arc<Mutex<HubStats>>,
    controller: Peer,
    planner: Peer,
    /// The planner's next wake-up, in the lockstep time domain.
    planner_wake_ns: u64,
}

impl Wakers {
    fn new(sock: UdpSocket, member: Participant, stats: Arc<Mutex<HubStats>>) -> Self {
        Self {
            sock,
            member,
            stats,
            controller: Peer::default(),
            planner: Peer::default(),
            planner_wake_ns: 0,
        }
    }

    fn stat(&self, f: impl FnOnce(&mut HubStats)) {
        if let Ok(mut s) = self.stats.lock() {
            f(&mut s);
        }
    }

    fn peer(&mut self, r: Role) -> &mut Peer {
        match r {
            Role::Controller => &mut self.controller,
            Role::Planner => &mut self.planner,
        }
    }

    fn run(&mut self, stop: &AtomicBool) {
        if let Err(why) = self.wait_hellos(stop) {
            self.stat(|s| s.error = Some(why));
            // Nobody to run with: end the run rather than let time pass without them.
            self.member.clock().stop();
            return;
        }
        self.member.clock().open();
        while let Some(t) = self.member.wait_turn() {
            if stop.load(Ordering::Acquire) {
                break;
            }
            let now = LOCKSTEP_EPOCH_NS.saturating_add(t);
            if now >= self.planner_wake_ns {
                self.wake_all(now);
            }
            let next = self.planner_wake_ns.saturating_sub(LOCKSTEP_EPOCH_NS);
            self.member.done(next.max(t.saturating_add(1)));
        }
    }

    /// Waits until both participants said hello.
    fn wait_hellos(&mut self, stop: &AtomicBool) -> Result<(), String> {
        let deadline = Instant::now() + HELLO_WAIT;
        while self.controller.addr.is_none() || self.planner.addr.is_none() {
            if stop.load(Ordering::Acquire) {
                return Err("stopped before both participants were there".into());
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(format!(
                    "no lockstep hello within {} s from the {}",
                    HELLO_WAIT.as_secs(),
                    if self.controller.addr.is_none() {
                        "controller"
                    } else {
                        "planner"
                    }
                ));
            }
            let _ = self.recv(left.min(Duration::from_millis(100)));
        }
        Ok(())
    }

    /// One wake-up at `now`: the controller, the planner, and the controller again if the
    /// planner published a segment it has not taken yet.
    fn wake_all(&mut self, now: u64) {
        self.tick(Role::Controller, now);
        match self.tick(Role::Planner, now) {
            Some(d) => self.planner_wake_ns = d.next_wake_ns.max(now.saturating_add(1)),
            // Gone: nothing to wake for any more but the controller's state, once a period.
            None => self.planner_wake_ns = now.saturating_add(2_000_000),
        }
        if self.planner.count > self.controller.count && !self.controller.gone {
            self.tick(Role::Controller, now);
            if self.planner.count > self.controller.count {
                let missing = self.planner.count - self.controller.count;
                self.stat(|s| s.segments_not_slotted += missing);
            }
        }
    }

    /// Ticks `role` at `now` and waits for its answer (`None`: gone, or it stalled).
    fn tick(&mut self, role: Role, now: u64) -> Option<Done> {
        let p = self.peer(role);
        let addr = p.addr.filter(|_| !p.gone)?;
        p.seq += 1;
        let seq = p.seq;
        let _ = self
            .sock
            .send_to(&Message::Tick(Tick { seq, now_ns: now }).encode(), addr);
        let deadline = Instant::now() + ANSWER_WAIT;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                self.peer(role).gone = true;
                self.stat(|s| s.stalls += 1);
                return None;
            }
            match self.recv(left) {
                Some((r, d)) if r == role && d.seq == seq => {
                    self.peer(role).count = d.count;
                    self.stat(|s| match role {
                        Role::Controller => s.controller_ticks += 1,
                        Role::Planner => s.planner_ticks += 1,
                    });
                    return Some(d);
                }
                _ => {
                    if self.peer(role).gone {
                        return None;
                    }
                }
            }
        }
    }

    /// One datagram within `wait`: an answer is returned; hellos and byes are taken note of.
    fn recv(&mut self, wait: Duration) -> Option<(Role, Done)> {
        let _ = self
            .sock
            .set_read_timeout(Some(wait.max(Duration::from_micros(1))));
        let mut buf = [0u8; 64];
        let (n, from) = self.sock.recv_from(&mut buf).ok()?;
        match Message::decode(buf.get(..n).unwrap_or_default()) {
            Ok(Message::Hello(r)) => {
                let p = self.peer(r);
                if p.addr.is_none() {
                    p.addr = Some(from);
                }
                None
            }
            Ok(Message::Bye(r)) => {
                self.peer(r).gone = true;
                None
            }
            Ok(Message::Done(r, d)) if self.peer(r).addr == Some(from) => Some((r, d)),
            Ok(_) | Err(_) => {
                self.stat(|s| s.ignored += 1);
                None
            }
        }
    }
}
