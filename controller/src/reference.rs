//! Reference manager: active and pending trajectory segments and the atomic swap (DESIGN.md
//! "Time, segments and the atomic swap").
//!
//! A new segment is checked when it is offered — intrinsic validity (`Segment::validate`), order
//! and lateness (`check_timing`), and agreement with the active reference at its `t0`
//! (`check_splice`) — and then held as *pending*; it becomes active in the first cycle with
//! `t ≥ t0`. Up to two segments can wait. A new segment is spliced onto whichever segment will be
//! active at its `t0`: if it starts no later than the first pending one, onto the active segment
//! (it then replaces both pending ones); otherwise onto the first pending one (it then becomes,
//! or replaces, the second). A segment starting after the second pending one is refused with
//! [`Rejection::QueueFull`]. So a planner that publishes plan n+1 before plan n has started still
//! gets a continuous chain. With no segment the reference is a hold: the pose where commanding
//! began, or the last segment's final pose (a segment evaluates to its last sample at
//! rest after its end). Rejections are counted with the last [`Reason`], never applied.

use crate::time::RobotTime;
use crate::Joints;
use lbrgrasp_shared::reason::Reason;
use lbrgrasp_shared::traj::{Reference, Segment, SegmentError, SegmentLimits, SpliceTolerance};

/// Why [`ReferenceManager::offer`] refused a segment.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rejection {
    /// The segment itself is invalid, out of order, late or does not continue the reference.
    Segment(SegmentError),
    /// It starts after the second pending segment ([`Reason::QueueFull`]).
    QueueFull,
    /// The controller does not accept segments: not in COMMANDING_ACTIVE, in a fault hold, or
    /// stopping ([`Reason::NotAccepting`]).
    NotAccepting,
}

impl Rejection {
    /// The wire-stable reason.
    pub const fn reason(&self) -> Reason {
        match self {
            Self::Segment(e) => e.reason(),
            Self::QueueFull => Reason::QueueFull,
            Self::NotAccepting => Reason::NotAccepting,
        }
    }
}

impl From<SegmentError> for Rejection {
    fn from(e: SegmentError) -> Self {
        Self::Segment(e)
    }
}

impl core::fmt::Display for Rejection {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Segment(e) => write!(f, "{}: {e:?}", e.reason()),
            other => write!(f, "{}", other.reason()),
        }
    }
}

/// Where an accepted segment goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Place {
    Pending,
    Next,
}

/// The manager. Holds three segments (≈ 22 KB); never allocates.
#[derive(Clone, Debug)]
pub struct ReferenceManager {
    active: Segment,
    pending: Option<Segment>,
    next: Option<Segment>,
    last_id: u64,
    rejections: u64,
    last_rejection: Option<Reason>,
    limits: SegmentLimits,
    splice: SpliceTolerance,
}

impl ReferenceManager {
    /// Empty manager (holding at zero until [`hold_at`](Self::hold_at) is called).
    pub fn new(limits: SegmentLimits, splice: SpliceTolerance) -> Self {
        Self {
            active: Segment::hold(0, 0, [0.0; 7]),
            pending: None,
            next: None,
            last_id: 0,
            rejections: 0,
            last_rejection: None,
            limits,
            splice,
        }
    }

    /// Replaces everything with a hold at `q` (rad) from `now`; drops the pending segment.
    /// Segment ids keep their order (a later segment must still have a larger id).
    pub fn hold_at(&mut self, now: RobotTime, q: &Joints) {
        self.active = Segment::hold(0, now.as_nanos(), *q);
        self.pending = None;
        self.next = None;
    }

    /// Offers a segment at time `now`; `accepting = false` rejects it with
    /// [`Rejection::NotAccepting`]. Bounded cost (validation ≈ a few µs for a full segment).
    pub fn offer(
        &mut self,
        seg: &Segment,
        now: RobotTime,
        accepting: bool,
    ) -> Result<(), Rejection> {
        let r = if accepting {
            self.check(seg, now)
        } else {
            Err(Rejection::NotAccepting)
        };
        match r {
            Ok(place) => {
                self.last_id = seg.id;
                match place {
                    Place::Pending => {
                        self.pending = Some(*seg);
                        self.next = None;
                    }
                    Place::Next => self.next = Some(*seg),
                }
                Ok(())
            }
            Err(why) => {
                self.rejections += 1;
                self.last_rejection = Some(why.reason());
                Err(why)
            }
        }
    }

    fn check(&self, seg: &Segment, now: RobotTime) -> Result<Place, Rejection> {
        seg.validate(&self.limits)?;
        seg.check_timing(self.last_id, now.as_nanos())?;
        // The segment that will be active at `seg.t0`, and where the new one goes.
        let (base, place) = match (&self.pending, &self.next) {
            (Some(p), _) if seg.t0_ns <= p.t0_ns => (&self.active, Place::Pending),
            (Some(p), None) => (p, Place::Next),
            (Some(p), Some(n)) if seg.t0_ns <= n.t0_ns => (p, Place::Next),
            (Some(_), Some(_)) => return Err(Rejection::QueueFull),
            (None, _) => (&self.active, Place::Pending),
        };
        let at = base.eval(seg.t0_ns);
        seg.check_splice(&at, &self.splice)?;
        Ok(place)
    }

    /// Swaps the pending segment in if `now ≥ t0`, then evaluates the reference at `now`.
    pub fn reference(&mut self, now: RobotTime) -> Reference {
        while let Some(p) = self.pending.as_ref() {
            if now.as_nanos() < p.t0_ns {
                break;
            }
            self.active = *p;
            self.pending = self.next.take();
        }
        self.active.eval(now.as_nanos())
    }

    /// Id of the active segment (0 = hold).
    pub fn active_id(&self) -> u64 {
        self.active.id
    }

    /// Id of the pending segment (0 = none).
    pub fn pending_id(&self) -> u64 {
        self.pending.as_ref().map_or(0, |p| p.id)
    }

    /// Rejected offers so far.
    pub fn rejections(&self) -> u64 {
        self.rejections
    }

    /// Reason of the last rejection (`None` = none yet).
    pub fn last_rejection(&self) -> Option<Reason> {
        self.last_rejection
    }

    /// The active segment.
    pub fn active(&self) -> &Segment {
        &self.active
    }
}
