//! The lockstep clock of the test rig: simulated time handed from the rig to the controller and
//! the planner, so that the real binaries run deterministically and as fast as the host allows.
//!
//! In lockstep the mock robot is the only clock. It advances simulated time by one FRI send
//! period when the controller has answered the previous datagram, and at the times a
//! participant asked for it hands that participant a [`Tick`]: "simulated time is now
//! `now_ns`; do what is due and answer". The participant answers [`Done`] with the next time it
//! wants to be woken and a count the rig checks (segments the planner has published, segments
//! the controller's IPC bridge has put into its slot). Until the answer arrives simulated time
//! stands still, however long the host takes.
//!
//! Time domain: in lockstep every "monotonic" stamp in the system (vision capture times,
//! `ControllerState::monotonic_ns`, planner status times) is [`LOCKSTEP_EPOCH_NS`] plus simulated
//! ns, which is also the robot's FRI time stamp and hence the controller's [`RobotTime`]. The
//! epoch is fixed so that two runs see the same numbers, not merely the same differences.
//!
//! Wire: one UDP datagram of [`LEN`] bytes per message on loopback (the rig is one host): magic
//! `LBLS`, version, kind, role, a reserved byte, then three little-endian u64. [`Message::decode`]
//! returns a typed [`LockstepError`] for anything else. The codec is `no_std`; the participant's
//! socket ([`Participant`]) needs `std`.
//!
//! This protocol exists for the test rig only: a participant enters lockstep only when asked
//! explicitly on its command line, and says so at start.
//!
//! [`RobotTime`]: crate::time::RobotTime

/// FRI time stamp (ns since the Unix epoch) of simulated time 0 in lockstep:
/// 2026-01-01T00:00:00Z.
pub const LOCKSTEP_EPOCH_NS: u64 = 1_767_225_600_000_000_000;

/// Length of every lockstep datagram in bytes.
pub const LEN: usize = 32;

/// First four bytes of every lockstep datagram.
pub const MAGIC: [u8; 4] = *b"LBLS";

/// Protocol version.
pub const VERSION: u8 = 1;

/// Who takes part in lockstep besides the rig.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Role {
    /// `lbr-controller`: its IPC side (segments into the slot, state out).
    Controller,
    /// `lbr-planner`: its daemon loop.
    Planner,
}

impl Role {
    const fn code(self) -> u8 {
        match self {
            Self::Controller => 1,
            Self::Planner => 2,
        }
    }

    fn from_code(c: u8) -> Result<Self, LockstepError> {
        match c {
            1 => Ok(Self::Controller),
            2 => Ok(Self::Planner),
            other => Err(LockstepError::Role(other)),
        }
    }

    /// Lower-case name for messages.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Controller => "controller",
            Self::Planner => "planner",
        }
    }
}

/// The rig's hand-over of simulated time to one participant.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tick {
    /// Increasing per participant; the answer carries it back.
    pub seq: u64,
    /// Simulated time now, in ns of the lockstep time domain (module doc).
    pub now_ns: u64,
}

/// A participant's answer to a [`Tick`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Done {
    /// The `seq` of the tick answered.
    pub seq: u64,
    /// When to be woken next, in ns of the lockstep time domain.
    pub next_wake_ns: u64,
    /// Planner: segments published so far. Controller: segments put into the slot so far.
    pub count: u64,
}

/// One lockstep datagram.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Message {
    /// Participant → rig: "I am `role`, send my ticks to this address".
    Hello(Role),
    /// Rig → participant.
    Tick(Tick),
    /// Participant → rig.
    Done(Role, Done),
    /// Participant → rig: leaving (the rig stops waking it).
    Bye(Role),
}

/// Why a datagram is not a lockstep message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "std", derive(thiserror::Error))]
pub enum LockstepError {
    /// Not [`LEN`] bytes.
    #[cfg_attr(feature = "std", error("lockstep datagram of {0} bytes, expected 32"))]
    Length(usize),
    /// Does not start with [`MAGIC`].
    #[cfg_attr(feature = "std", error("not a lockstep datagram (bad magic)"))]
    Magic,
    /// Another protocol version.
    #[cfg_attr(feature = "std", error("lockstep protocol version {0}, expected 1"))]
    Version(u8),
    /// Unknown message kind.
    #[cfg_attr(feature = "std", error("unknown lockstep message kind {0}"))]
    Kind(u8),
    /// Unknown role.
    #[cfg_attr(feature = "std", error("unknown lockstep role {0}"))]
    Role(u8),
}

const KIND_HELLO: u8 = 1;
const KIND_TICK: u8 = 2;
const KIND_DONE: u8 = 3;
const KIND_BYE: u8 = 4;

impl Message {
    /// The datagram of this message.
    pub fn encode(&self) -> [u8; LEN] {
        let (kind, role, words) = match *self {
            Self::Hello(r) => (KIND_HELLO, r.code(), [0; 3]),
            Self::Tick(t) => (KIND_TICK, 0, [t.seq, t.now_ns, 0]),
            Self::Done(r, d) => (KIND_DONE, r.code(), [d.seq, d.next_wake_ns, d.count]),
            Self::Bye(r) => (KIND_BYE, r.code(), [0; 3]),
        };
        let mut out = [0u8; LEN];
        let (head, body) = out.split_at_mut(8);
        head.copy_from_slice(&[
            MAGIC[0], MAGIC[1], MAGIC[2], MAGIC[3], VERSION, kind, role, 0,
        ]);
        for (chunk, w) in body.chunks_exact_mut(8).zip(words) {
            chunk.copy_from_slice(&w.to_le_bytes());
        }
        out
    }

    /// Decodes one datagram.
    pub fn decode(bytes: &[u8]) -> Result<Self, LockstepError> {
        let Ok(b) = <&[u8; LEN]>::try_from(bytes) else {
            return Err(LockstepError::Length(bytes.len()));
        };
        let [m0, m1, m2, m3, version, kind, role, _, rest @ ..] = *b;
        if [m0, m1, m2, m3] != MAGIC {
            return Err(LockstepError::Magic);
        }
        if version != VERSION {
            return Err(LockstepError::Version(version));
        }
        let mut words = [0u64; 3];
        for (w, chunk) in words.iter_mut().zip(rest.chunks_exact(8)) {
            let mut a = [0u8; 8];
            a.copy_from_slice(chunk);
            *w = u64::from_le_bytes(a);
        }
        let [w0, w1, w2] = words;
        match kind {
            KIND_HELLO => Ok(Self::Hello(Role::from_code(role)?)),
            KIND_TICK => Ok(Self::Tick(Tick {
                seq: w0,
                now_ns: w1,
            })),
            KIND_DONE => Ok(Self::Done(
                Role::from_code(role)?,
                Done {
                    seq: w0,
                    next_wake_ns: w1,
                    count: w2,
                },
            )),
            KIND_BYE => Ok(Self::Bye(Role::from_code(role)?)),
            other => Err(LockstepError::Kind(other)),
        }
    }
}

#[cfg(feature = "std")]
pub use self::participant::{Participant, ParticipantError};

#[cfg(feature = "std")]
mod participant {
    use super::{Done, Message, Role, Tick};
    use std::io;
    use std::net::{SocketAddr, UdpSocket};
    use std::time::Duration;

    /// Why a participant cannot take part in lockstep.
    #[derive(Debug, thiserror::Error)]
    pub enum ParticipantError {
        /// The rig's address is not on loopback (lockstep is a one-host test protocol).
        #[error("lockstep rig address {0} is not a loopback address")]
        NotLoopback(SocketAddr),
        /// The socket failed.
        #[error("lockstep socket: {0}")]
        Io(#[from] io::Error),
    }

    /// A participant's end of the lockstep clock: a loopback UDP socket that says hello to the
    /// rig, waits for ticks (blocking, with a wall-clock bound so a caller can look at its stop
    /// flag) and answers them.
    #[derive(Debug)]
    pub struct Participant {
        sock: UdpSocket,
        rig: SocketAddr,
        role: Role,
        /// Datagrams that were not ticks from the rig (ignored, counted).
        pub ignored: u64,
    }

    impl Participant {
        /// Binds an ephemeral loopback port and says hello to the rig at `rig`.
        pub fn connect(rig: SocketAddr, role: Role) -> Result<Self, ParticipantError> {
            if !rig.ip().is_loopback() {
                return Err(ParticipantError::NotLoopback(rig));
            }
            let any: SocketAddr = match rig {
                SocketAddr::V4(_) => SocketAddr::from(([127, 0, 0, 1], 0)),
                SocketAddr::V6(_) => SocketAddr::from((std::net::Ipv6Addr::LOCALHOST, 0)),
            };
            let sock = UdpSocket::bind(any)?;
            let p = Self {
                sock,
                rig,
                role,
                ignored: 0,
            };
            p.hello()?;
            Ok(p)
        }

        /// Says hello (again); the rig ignores repeats.
        pub fn hello(&self) -> io::Result<()> {
            self.sock
                .send_to(&Message::Hello(self.role).encode(), self.rig)
                .map(|_| ())
        }

        /// The next tick from the rig, or `None` if none came within `wait` (wall clock).
        /// Datagrams from elsewhere, or that are not ticks, are ignored and counted.
        pub fn next_tick(&mut self, wait: Duration) -> io::Result<Option<Tick>> {
            self.sock
                .set_read_timeout(Some(wait.max(Duration::from_micros(1))))?;
            let mut buf = [0u8; 64];
            loop {
                match self.sock.recv_from(&mut buf) {
                    Ok((n, from)) if from == self.rig => {
                        match Message::decode(buf.get(..n).unwrap_or_default()) {
                            Ok(Message::Tick(t)) => return Ok(Some(t)),
                            Ok(_) | Err(_) => self.ignored += 1,
                        }
                    }
                    Ok(_) => self.ignored += 1,
                    Err(e)
                        if matches!(
                            e.kind(),
                            io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                        ) =>
                    {
                        return Ok(None)
                    }
                    Err(e) if e.kind() == io::ErrorKind::Interrupted => return Ok(None),
                    // ICMP "port unreachable" of an earlier send to a rig not yet (or no
                    // longer) listening: reported on this receive; not a reason to stop.
                    Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => return Ok(None),
                    Err(e) => return Err(e),
                }
            }
        }

        /// Answers a tick.
        pub fn done(&self, d: Done) -> io::Result<()> {
            self.sock
                .send_to(&Message::Done(self.role, d).encode(), self.rig)
                .map(|_| ())
        }

        /// Tells the rig this participant leaves.
        pub fn bye(&self) -> io::Result<()> {
            self.sock
                .send_to(&Message::Bye(self.role).encode(), self.rig)
                .map(|_| ())
        }

        /// The participant's own address.
        pub fn local_addr(&self) -> io::Result<SocketAddr> {
            self.sock.local_addr()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_message_round_trips() {
        let msgs = [
            Message::Hello(Role::Controller),
            Message::Hello(Role::Planner),
            Message::Tick(Tick {
                seq: 7,
                now_ns: LOCKSTEP_EPOCH_NS + 1_000_000,
            }),
            Message::Done(
                Role::Planner,
                Done {
                    seq: 7,
                    next_wake_ns: u64::MAX,
                    count: 3,
                },
            ),
            Message::Bye(Role::Controller),
        ];
        for m in msgs {
            assert_eq!(Message::decode(&m.encode()), Ok(m));
        }
    }

    #[test]
    fn bad_datagrams_are_typed_errors() {
        let good = Message::Hello(Role::Planner).encode();
        assert_eq!(Message::decode(&good[..31]), Err(LockstepError::Length(31)));
        assert_eq!(Message::decode(&[]), Err(LockstepError::Length(0)));
        let mut b = good;
        b[0] = b'X';
        assert_eq!(Message::decode(&b), Err(LockstepError::Magic));
        let mut b = good;
        b[4] = 9;
        assert_eq!(Message::decode(&b), Err(LockstepError::Version(9)));
        let mut b = good;
        b[5] = 42;
        assert_eq!(Message::decode(&b), Err(LockstepError::Kind(42)));
        let mut b = good;
        b[6] = 0;
        assert_eq!(Message::decode(&b), Err(LockstepError::Role(0)));
    }

    #[cfg(feature = "std")]
    #[test]
    fn a_participant_says_hello_and_answers_ticks() {
        use std::net::UdpSocket;
        use std::time::Duration;
        let rig = UdpSocket::bind("127.0.0.1:0").unwrap();
        rig.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let mut p = Participant::connect(rig.local_addr().unwrap(), Role::Controller).unwrap();
        let mut buf = [0u8; 64];
        let (n, from) = rig.recv_from(&mut buf).unwrap();
        assert_eq!(
            Message::decode(&buf[..n]),
            Ok(Message::Hello(Role::Controller))
        );
        // Nothing yet: a bounded wait, no tick.
        assert_eq!(p.next_tick(Duration::from_millis(5)).unwrap(), None);
        // Garbage from the rig's address is ignored, the tick after it is taken.
        rig.send_to(b"garbage", from).unwrap();
        let t = Tick { seq: 1, now_ns: 5 };
        rig.send_to(&Message::Tick(t).encode(), from).unwrap();
        assert_eq!(p.next_tick(Duration::from_secs(5)).unwrap(), Some(t));
        assert_eq!(p.ignored, 1);
        let d = Done {
            seq: 1,
            next_wake_ns: 6,
            count: 0,
        };
        p.done(d).unwrap();
        let (n, _) = rig.recv_from(&mut buf).unwrap();
        assert_eq!(
            Message::decode(&buf[..n]),
            Ok(Message::Done(Role::Controller, d))
        );
        let far = "192.0.2.1:9".parse().unwrap();
        assert!(matches!(
            Participant::connect(far, Role::Planner),
            Err(ParticipantError::NotLoopback(_))
        ));
    }
}
